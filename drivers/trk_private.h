/*
 * trk_private.h: what tracker backends share (not for users of tracker.h).
 *
 * A backend is a struct trk_ops in the registry of trk_core.c. Its state
 * embeds struct trk as its first member (container_of from the base). The
 * core owns the sample queue, the counters, the duplicate filter and the
 * time map; a backend's pump reads its descriptor and hands each decoded
 * frame to the core.
 */
#ifndef HE_TRK_PRIVATE_H
#define HE_TRK_PRIVATE_H

#include <stddef.h>

#include "drivers/dtrack.h"
#include "drivers/timemap.h"
#include "drivers/tracker.h"

#define TRK_QUEUE 256        /* samples buffered between pumps and trk_read */
#define TRK_DUP_WINDOW 1000u /* a frame counter this far back is a duplicate, farther a restart */
#define TRK_MM_PER_M 1000.0

#define trk_container_of(ptr, type, member) ((type *)((char *)(ptr)-offsetof(type, member)))

struct trk;

struct trk_ops {
	/* spec prefix, e.g. "dtrack" */
	const char *name;
	/* allocates the backend state (embedding struct trk), opens the device; *ret on success */
	int (*open)(const char *arg, const struct trk_config *cfg, struct trk **ret);
	/* the descriptor the caller polls */
	int (*fd)(const struct trk *t);
	/* reads available input without blocking while trk_room() allows; 0, or -errno if fatal */
	int (*pump)(struct trk *t);
	/* releases everything, including the struct (half-built states too) */
	void (*close)(struct trk *t);
};

struct trk {
	const struct trk_ops *ops;
	struct trk_config cfg;
	struct trk_stats st;
	struct tmap *map;
	struct tmap_unwrap unwrap;
	struct trk_sample queue[TRK_QUEUE];
	size_t q_head, q_n;
	int have_frame;
	uint32_t last_frame;
};

/* Fills the base: copies cfg (NULL: defaults), creates the time map. 0 or -ENOMEM. */
int trk_base_init(struct trk *t, const struct trk_ops *ops, const struct trk_config *cfg);

/* Frees what trk_base_init allocated (safe on a zeroed or half-built base). */
void trk_base_fini(struct trk *t);

/* Free queue slots: a backend pumps another frame only while this is >= DTRACK_MAX_BODIES. */
size_t trk_room(const struct trk *t);

/*
 * Frame-counter filter: 1 if frame is new (and remembers it), 0 for a
 * duplicate (counted). A jump back beyond TRK_DUP_WINDOW is a device restart.
 */
int trk_frame_is_new(struct trk *t, uint32_t frame);

/*
 * Device time handling: unwraps a seconds-of-day device time when day_wraps,
 * feeds the time map, and returns the unwrapped time and its mapping.
 */
void trk_map_time(struct trk *t, double dev_s, int day_wraps, int64_t mono_ns, double *ret_s,
                  int64_t *ret_mapped);

/* Appends a sample (the caller checked trk_room). */
void trk_push(struct trk *t, const struct trk_sample *s);

/*
 * Decodes one DTrack datagram received at mono_ns into samples (counting
 * bad, duplicate and body-less frames). Shared by the dtrack and pcap backends.
 */
void trk_dtrack_datagram(struct trk *t, const char *buf, size_t len, int64_t mono_ns);

/*
 * Reads datagrams from a non-blocking UDP socket into trk_dtrack_datagram
 * until it would block or the queue is full; buf has cap bytes. Stamps with
 * SO_TIMESTAMPNS (converted to CLOCK_MONOTONIC) when the kernel provides it.
 * 0, or -errno for a socket error other than EAGAIN/EINTR.
 */
int trk_dtrack_drain(struct trk *t, int fd, char *buf, size_t cap);

/* Opens the non-blocking UDP socket of the dtrack backend (port, group, address). */
int trk_dtrack_socket(const char *bind_addr, int port, const char *group, int *ret_fd);

extern const struct trk_ops trk_dtrack_ops;
extern const struct trk_ops trk_pcap_ops;
extern const struct trk_ops trk_ndi_ops;
extern const struct trk_ops trk_ndireplay_ops;

#endif

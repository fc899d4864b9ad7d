/*
 * tracker.h: optical trackers as timestamped pose samples (prefix trk_).
 *
 * One ops table per backend (drivers/trk_private.h, gpsd/chrony style),
 * chosen by name from a spec string "NAME[:ARG]":
 *
 *   dtrack            ART DTrack ASCII over UDP (cfg->port, cfg->mcast_group)
 *   pcap:PATH         a recorded tracker.pcap served on its recorded timeline
 *                     through a loopback UDP socket, read by the same code as
 *                     dtrack, so the caller cannot tell it from the device
 *   ndi:TTY           NDI Combined API (Polaris/Aurora) over a serial port
 *   ndireplay:PATH    a serial recording (tracker.ndi) answered by a fake
 *                     device on a pty (ndi_fake.h) that the ndi driver talks to
 *
 * The driver only stamps and decodes: no pairing, no interpolation. Each
 * sample carries the receive time (CLOCK_MONOTONIC, from SO_TIMESTAMPNS where
 * the socket provides it), the device's own time (unwrapped across midnight)
 * and that device time mapped to CLOCK_MONOTONIC by a robust running fit
 * (timemap.h). Untracked bodies produce no sample.
 *
 * Conventions: functions return 0 or a negative errno; outputs named ret_*
 * are untouched on failure. Memory is allocated in trk_open only. Not
 * thread-safe: one caller (the daemon's poll loop) per handle.
 */
#ifndef HE_TRACKER_H
#define HE_TRACKER_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#ifdef __cplusplus
extern "C" {
#endif

#define TRK_DEFAULT_PORT 5000 /* DTrack's usual output port */
#define TRK_DEFAULT_NDI_BAUD 115200
#define TRK_DEFAULT_NDI_HZ 60.0 /* Polaris Spectra/Vega frame rate */
#define TRK_ANY_BODY (-1)

struct trk_config {
	int port;                /* dtrack: UDP port; 0 selects TRK_DEFAULT_PORT */
	const char *mcast_group; /* dtrack: IPv4 multicast group to join, or NULL */
	const char *bind_addr;   /* dtrack: local address (NULL: any) */
	int body;                /* body id to report, TRK_ANY_BODY for all */
	int ndi_baud;            /* ndi: rate to switch to after reset; 0: default */
	double ndi_frame_hz;     /* ndi: frame rate, for frame number -> seconds; 0: default */
	const char *ndi_record; /* ndi: write the serial conversation here (tracker.ndi), or NULL */
	int ndi_bx;             /* ndi: poll with binary BX:0001 instead of TX:0001 */
	double replay_speed;    /* pcap: 1 = recorded timing; 0 selects 1 */
};

/* One pose of one body. */
struct trk_sample {
	int64_t mono_ns;        /* CLOCK_MONOTONIC at receipt of the frame */
	double tracker_ts;      /* device time, s (DTrack ts unwrapped; NDI frame / rate) */
	int64_t mapped_mono_ns; /* tracker_ts mapped to CLOCK_MONOTONIC (time map) */
	uint32_t frame;         /* device frame counter */
	int body;               /* body id (DTrack id; NDI port handle) */
	double quality;         /* 0..1 (DTrack quality; NDI: 1 / (1 + rms error mm)) */
	double p[3];            /* position, metres, tracker frame */
	double q[4];            /* orientation w, x, y, z (Hamilton, w >= 0): T_tracker_marker */
};

struct trk_stats {
	uint64_t datagrams;     /* datagrams or replies received */
	uint64_t frames;        /* frames accepted */
	uint64_t bad;           /* malformed datagrams/replies dropped (whole frame) */
	uint64_t unknown_lines; /* lines of unknown type skipped */
	uint64_t no_body;       /* frames without the configured body (cfg->body >= 0) */
	uint64_t duplicates;    /* frames whose counter repeated or went back a little: dropped */
	uint64_t samples;       /* samples delivered */
	uint64_t no_ts;         /* frames without a device time (mapped from receipt) */
	uint64_t map_resets;    /* time map resets (device clock stepped or restarted) */
	uint64_t device_resets; /* ndi: unsolicited device resets and reconnects after a hangup */
	double offset_s;        /* time map: receive - device * (1 + drift) */
	double drift_ppm;       /* time map: device clock rate error */
	int eof;                /* pcap: the recording has been served completely */
};

struct trk;

/*
 * Opens a tracker from spec (see above) and cfg (NULL: defaults). Returns 0
 * and *ret, -EINVAL for an unknown backend or bad arguments, or the errno of
 * the failing socket/file/serial call.
 */
int trk_open(const char *spec, const struct trk_config *cfg, struct trk **ret);

/* The descriptor to poll for POLLIN; trk_read when it is readable. */
int trk_fd(const struct trk *t);

/*
 * Reads what has arrived, without blocking, into out[0..cap): *ret_n samples
 * (0 if nothing is pending). Samples of a frame that do not fit wait for the
 * next call. Returns 0, or a negative errno if the device failed in a way the
 * driver could not recover from (-ENODEV); bad input is counted, not returned.
 */
int trk_read(struct trk *t, struct trk_sample *out, size_t cap, size_t *ret_n);

/* Copies the counters. */
void trk_stats(const struct trk *t, struct trk_stats *ret);

/* Closes (NULL is fine). */
void trk_close(struct trk *t);

/* Names of the backends, NULL-terminated (for help texts). */
const char *const *trk_backend_names(void);

/*
 * Sends the UDP payloads of the capture file path to the connected datagram
 * socket fd with their recorded spacing divided by speed (> 0), until the end
 * or until *stop becomes non-zero (checked at least every 50 ms). Returns the
 * number of datagrams sent in *ret_sent; 0, or -EIO / the errno of send.
 * Used by the pcap backend and `handeye replay`.
 */
int trk_replay(const char *path, int fd, double speed, const volatile int *stop,
               unsigned long *ret_sent);

/* What trk_decode found in a recording. */
struct trk_decode_summary {
	const char *format;           /* "pcap" (DTrack UDP) or "ndi" (serial conversation) */
	uint64_t datagrams;           /* UDP datagrams, or NDI replies to TX */
	uint64_t frames;              /* good frames (after duplicates) */
	uint64_t bad;                 /* malformed datagrams/replies (or bad CRC) dropped */
	uint64_t skipped_packets;     /* capture packets that were not IPv4/UDP */
	uint64_t unknown_lines;       /* DTrack lines of unknown type */
	uint64_t duplicates;          /* repeated frame counters dropped */
	uint64_t frames_without_body; /* frames where the chosen body was absent or untracked */
	uint64_t not_increasing;      /* poses dropped because the device time did not increase */
	uint64_t no_ts;               /* frames without a device time (not written) */
	uint64_t poses;               /* poses written */
	int body;                     /* the body decoded */
	int n_bodies;                 /* distinct bodies seen tracked (ids in bodies[]) */
	int bodies[64];
	int midnight_wraps;       /* days added by unwrapping ts */
	double first_ts, last_ts; /* device time of the first/last pose written (unwrapped) */
	int truncated; /* the file ended inside a record (a killed capture): read up to it */
};

/*
 * Decodes a tracker recording (tracker.pcap with DTrack datagrams, or an NDI
 * serial recording, told apart by content) into TUM lines
 * "ts tx ty tz qx qy qz qw" on tum (NULL: count only), in the device's clock
 * (DTrack ts unwrapped across midnight), metres. body < 0 picks the body
 * tracked in the most frames (lowest id on a tie). Returns 0 and *ret, or
 * -ENOENT/-EIO with a one-line message in err naming the file (and the
 * record) for unreadable input.
 */
int trk_decode(const char *path, int body, FILE *tum, struct trk_decode_summary *ret, char *err,
               size_t errlen);

/* One frame of a recording, as trk_decode_each() hands it over. */
struct trk_decode_frame {
	double capture_s;  /* pcap: the packet's capture time (s since the epoch, as in the
	                      file); NDI: the recording's host time of the reply */
	double tracker_ts; /* device time, s (DTrack ts unwrapped across midnight) */
	int has_pose;      /* 1: the body was tracked and its time increased; the pose
	                      below is valid and is what trk_decode writes to TUM */
	double p[3];       /* position, metres */
	double q[4];       /* unit quaternion w, x, y, z (w >= 0 for DTrack) */
	double quality;    /* DTrack 0..1; NDI 1 / (1 + RMS fit error in mm), as trk_read */
};

/* Called for each frame that has a device time, after the duplicate filter. */
typedef void (*trk_decode_fn)(void *ctx, const struct trk_decode_frame *f);

/*
 * trk_decode with the frames handed to fn (with ctx) instead of written:
 * every good frame with a device time, in file order, has_pose telling which
 * ones trk_decode would write (the others had the body absent or untracked,
 * or a device time that did not increase). fn may be NULL (count only). The
 * summary and the returns are trk_decode's. fn is called in the final pass
 * only (not while the busiest body is looked for); an NDI recording that
 * fails at a malformed line has shown fn the frames before it.
 */
int trk_decode_each(const char *path, int body, trk_decode_fn fn, void *ctx,
                    struct trk_decode_summary *ret, char *err, size_t errlen);

/* Rotation matrix (row-major) to a unit quaternion w, x, y, z with w >= 0. */
void trk_quat_from_R(const double R[9], double ret_q[4]);

#ifdef __cplusplus
}
#endif

#endif

/*
 * bgtrack.h: pipelined feature tracking (prefix bgt_; docs/pipeline.md).
 *
 * "Calibrate now" used to hand the worker a window of frames that it then
 * tracked one by one (KLT, re-detection, sharpness: most of the time after
 * the button). Here a thread of its own, below capture's priority
 * (nice +WORK_NICE, like the worker), follows the frame ring as frames are
 * kept and tracks each into a he_sfm of its own (he_sfm_add_frame), while
 * the scope moves. Its state is bounded: frames older than keep_s are
 * forgotten (he_sfm_forget_before) as the ring forgets them. At the button
 * the worker calls bgt_window(), which tracks what is left of the window
 * (the frames of the last moments), and takes the window's tracks
 * (he_sfm_window): the reconstruction, the solve and the adjustment remain.
 *
 * Still scope: a frame for which the tracker shows the marker within
 * still_deg and still_mm of where it was at the last frame tracked is not
 * tracked (nor decoded): it would add nothing but cost. The comparison is
 * of poses, not of speeds, so the tracker's noise does not add up. A frame
 * without a tracker pose (occluded, not yet switched on) is tracked.
 *
 * Capture is never made to wait: the main thread only wakes the thread
 * (an eventfd) and, per frame, copies the options under a lock of their own
 * that the thread holds for a copy only. The thread reads a frame under
 * reader pin 1 of the ring (ring.h); a frame it reaches only after the ring
 * overwrote it is counted lost (a machine too slow to track at the keep
 * rate), and the tracking goes on from the next one.
 *
 * Conventions: 0 or a negative errno; ret_* untouched on failure.
 */
#ifndef HE_DAEMON_BGTRACK_H
#define HE_DAEMON_BGTRACK_H

#include <pthread.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

#include "daemon/ring.h"
#include "daemon/turns.h"
#include "solver/handeye.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The ring reader the thread pins with (ring.h). */
#define BGT_READER 1

/* What to track with; set by the main thread with bgt_configure(). */
struct bgt_config {
	he_sfm_options sfm; /* max_frames is the thread's own (the ring's capacity) */
	he_camera camera;   /* intrinsics, if have_camera */
	int have_camera;
	double keep_s;    /* frames older than the newest by this much are forgotten */
	double still_deg; /* a frame whose marker turned less than this ... */
	double still_mm;  /* ... and moved less than this since the last tracked is skipped */
};

/* One window's share of the work (bgt_window). */
struct bgt_stats {
	int frames_tracked;      /* frames of the window tracked (by the thread or the call) */
	int frames_caught_up;    /* of those, tracked by bgt_window itself (the last moments) */
	int frames_still;        /* skipped: the scope was still */
	int frames_lost;         /* overwritten before the thread reached them */
	int frames_undecoded;    /* PAIR_JPEG frames that did not decode */
	int frames_decoded;      /* PAIR_JPEG frames decoded */
	double decode_ms;        /* their decoding time */
	double track_ms;         /* tracking time of the window's frames */
	double caught_up_ms;     /* decoding and tracking time spent in bgt_window */
	uint32_t undecoded_seq;  /* the first undecoded frame of the window: its sequence */
	char undecoded_why[120]; /* and the decoder's message */
};

/* Totals since bgt_new (bgt_totals). */
struct bgt_totals {
	uint64_t tracked, still, lost, undecoded, resets;
};

struct bgt;

/*
 * Starts the thread over the frame ring frames (its records: struct
 * pair_frame + payload of at most max_pixels gray bytes). It tracks nothing
 * until bgt_configure. turns (may be NULL, turns.h): taken while it decodes
 * and tracks a frame, shared with the live check (livecheck.h), so that the
 * two background computations take turns rather than run on both cores at
 * once, where they slow each other down (docs/pipeline.md). NULL on
 * ENOMEM or if the thread cannot start.
 */
struct bgt *bgt_new(struct ring *frames, size_t max_pixels, struct turns *turns);

/* Stops the thread and frees; NULL is fine. Before the ring is freed. */
void bgt_free(struct bgt *b);

/*
 * Main thread, per frame kept (after ring_commit): the options to track
 * with (a change restarts the tracking from the next frame) and a wake-up.
 */
void bgt_configure(struct bgt *b, const struct bgt_config *c);
void bgt_kick(struct bgt *b);

/*
 * Worker thread: the frames [first, end) of the ring (first pinned by the
 * caller), as a new he_sfm whose frame times are (mono_ns - base_ns) * 1e-9,
 * tracked with options o and camera cam (NULL: none) as far as they match
 * the thread's; the frames of the window the thread has not reached yet are
 * tracked here first. NULL if the thread's state does not cover the window
 * (other options, restarted inside the window, nothing tracked): the caller
 * then tracks the window itself. *cancel (may be NULL) set stops the
 * catching up between frames (NULL returned). *st is filled either way.
 */
he_sfm *bgt_window(struct bgt *b, uint64_t first, uint64_t end, int64_t base_ns,
                   const he_sfm_options *o, const he_camera *cam, const atomic_int *cancel,
                   struct bgt_stats *st);

/* Totals since bgt_new. */
void bgt_totals(struct bgt *b, struct bgt_totals *ret);

#ifdef __cplusplus
}
#endif

#endif

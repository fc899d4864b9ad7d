/*
 * work.h: the solver's worker thread (prefix work_).
 *
 * The main thread (the rings' producer) fills the worker's hand buffer with
 * the window's tracker poses, pins the first frame of the window in the
 * frame ring and submits; the worker decodes the frames kept as JPEG
 * (deferred decoding) into a buffer of its own, feeds them to he_sfm
 * (releasing each from the pin as it goes, so capture keeps the ring), reconstructs,
 * runs he_solve, and signals completion on an eventfd that the main loop
 * polls. The worker runs at a lower priority (nice +WORK_NICE) so that
 * capture on the main thread is never starved. One job at a time.
 *
 * Conventions: 0 or a negative errno; ret_* untouched on failure.
 */
#ifndef HE_DAEMON_WORK_H
#define HE_DAEMON_WORK_H

#include <stddef.h>
#include <stdint.h>

#include "daemon/bgtrack.h"
#include "daemon/ring.h"
#include "solver/handeye.h"

#ifdef __cplusplus
extern "C" {
#endif

#define WORK_NICE 10

/* What a job needs besides the hand poses. */
struct work_job {
	struct ring *frames; /* the frame ring (records: struct pair_frame + payload) */
	uint64_t first, end; /* frames [first, end), first pinned by the caller */
	int min_frames;      /* fewer frames decoded and accepted: failed, no SfM */
	int64_t base_ns;     /* time base of the hand poses and of the eye poses made */
	he_solve_options solve;
	he_sfm_options sfm;
	he_camera camera; /* intrinsics, if have_camera */
	int have_camera;
	struct bgt *bgt;       /* pipelined tracking to take the window's tracks from (or NULL) */
	int refine;            /* run he_sfm_refine after he_solve */
	char report_dir[4096]; /* write the calibration report there ("" : none) */
};

/* What a job produced. */
struct work_out {
	he_result result; /* status ok / rejected / failed, with reason */
	he_sfm_summary sfm;
	int frames_fed;          /* frames given to he_sfm_add_frame and accepted */
	int frames_refused;      /* frames he_sfm_add_frame refused (size, time) */
	int frames_undecoded;    /* PAIR_JPEG frames that did not decode, skipped */
	int frames_decoded;      /* PAIR_JPEG frames decoded (deferred decoding) */
	double decode_ms;        /* wall time spent decoding them */
	uint32_t undecoded_seq;  /* the first of those: its camera sequence number */
	char undecoded_why[120]; /* and the decoder's message */
	double elapsed_ms;       /* SfM + hand-eye wall time */
	int pipelined;           /* the window's tracks came from the pipelined tracker */
	struct bgt_stats bgt;    /* what it did for the window (bgt_window) */
	int segments_used;       /* reconstruction segments in the solve (he_sfm_solve) */
	int frames_solved;       /* eye poses in the solve, all segments */
	int report_written;      /* the report is in job.report_dir */
	char report_err[256];    /* else why not ("" if none was asked for) */
};

struct work;

/*
 * Starts the worker thread with room for hand_cap hand poses, eye_cap eye
 * poses and a decoded frame of max_pixels gray bytes, with its JPEG decoder
 * (all allocated now: decoding allocates nothing per frame). A PAIR_JPEG
 * frame larger than max_pixels delivered counts as undecoded. NULL on
 * ENOMEM or if the thread cannot start.
 */
struct work *work_new(size_t hand_cap, size_t eye_cap, size_t max_pixels);

/* Stops the thread (cancelling a job between frames) and frees; NULL is fine. */
void work_free(struct work *w);

/* The buffer for the next job's hand poses (capacity in *ret_cap). Idle only. */
he_pose *work_hand_buffer(struct work *w, size_t *ret_cap);

/* Submits a job over the first n_hand poses of the hand buffer; -EBUSY if one runs. */
int work_submit(struct work *w, const struct work_job *job, size_t n_hand);

/* The eventfd, readable when a job finished. */
int work_fd(const struct work *w);

/* 1 if a job is submitted and not yet collected. */
int work_busy(const struct work *w);

/*
 * After the eventfd fired: 1 and *ret for the finished job (the worker is
 * idle again, the frame ring unpinned), 0 if it is still running.
 */
int work_collect(struct work *w, struct work_out *ret);

#ifdef __cplusplus
}
#endif

#endif

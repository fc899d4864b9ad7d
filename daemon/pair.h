/*
 * pair.h: the records kept in the daemon's rings, the window snapshot, the
 * pairing of frames with interpolated tracker poses, and the motion
 * coverage of a window (prefix pair_).
 *
 * Time base: CLOCK_MONOTONIC. A pose is placed at its mapped_mono_ns (the
 * tracker's own timestamp mapped onto the host clock by the time map), a
 * frame at its mono_ns. The he_pose arrays made here use seconds relative to
 * a base time so that doubles keep sub-microsecond resolution.
 *
 * Conventions: 0 or a negative errno; ret_* untouched on failure.
 */
#ifndef HE_DAEMON_PAIR_H
#define HE_DAEMON_PAIR_H

#include <stddef.h>
#include <stdint.h>

#include "daemon/ring.h"
#include "solver/handeye.h"

#ifdef __cplusplus
extern "C" {
#endif

/* A tracker pose in the pose ring. */
struct pair_pose {
	int64_t mono_ns;    /* mapped_mono_ns: tracker time on the host clock (sort key) */
	int64_t rx_mono_ns; /* when it was received */
	double tracker_ts;  /* the tracker's own clock, s */
	double quality;     /* 0..1 */
	double p[3];        /* metres */
	double q[4];        /* [w, x, y, z] */
};

/* What follows a ring frame record's header. */
enum pair_format {
	PAIR_GRAY = 0, /* width * height gray bytes (stride == width) */
	PAIR_JPEG = 1, /* a JPEG of (width * scale) x (height * scale), payload_len
	                  bytes, to be decoded at scale (deferred decoding) */
};

/*
 * The header of a frame in the frame ring; payload_len bytes follow. The
 * timestamps are those of the capture whatever the format, so that status
 * and pairing never look at the payload.
 */
struct pair_frame {
	int64_t mono_ns; /* sort key */
	double cam_ts;   /* camera clock, s */
	uint32_t sequence;
	int width, height; /* delivered size (what SfM gets) */
	enum pair_format format;
	int scale;            /* PAIR_JPEG: the JPEG's downscale factor, else 1 */
	uint32_t payload_len; /* bytes after the header: width*height for PAIR_GRAY */
	/* the tracker's newest pose when the frame was kept (pipelined tracking
	   skips frames the marker did not move for, bgtrack.h) */
	int trk_known; /* 0: no pose within max_gap_s of the frame */
	double trk_p[3], trk_q[4];
};

/* Payload of a ring frame record (gray pixels or the JPEG). */
static inline const uint8_t *pair_frame_pixels(const struct pair_frame *f)
{
	return (const uint8_t *)(f + 1);
}

struct imgconv_jpeg;

/*
 * The gray pixels of ring frame f: its payload (PAIR_GRAY), or its JPEG
 * decoded with j into buf (cap bytes; deferred decoding). NULL if it does
 * not decode, with the reason in *ret_why. *ret_ms: the decoding's wall time.
 */
const uint8_t *pair_frame_gray(const struct pair_frame *f, struct imgconv_jpeg *j, uint8_t *buf,
                               size_t cap, const char **ret_why, double *ret_ms);

/*
 * Copies the poses of the pose ring with mono_ns in [t0_ns, t1_ns] and
 * quality >= min_quality into out (cap entries) as he_pose with
 * t = (mono_ns - base_ns) * 1e-9. Fills *ret_n and, if any, the tracker
 * clock times of the first and last copied pose, and (ret_clock_s) the
 * mean of (mono - base) - (tracker_ts - first tracker_ts) in seconds, which
 * relates the tracker's clock to the host's over the window. Called by the
 * ring's producer thread (the records cannot change under it). Any of the
 * ret_ts / ret_clock pointers may be NULL.
 */
int pair_collect_poses(const struct ring *poses, int64_t t0_ns, int64_t t1_ns, int64_t base_ns,
                       double min_quality, he_pose *out, size_t cap, size_t *ret_n,
                       double *ret_ts_first, double *ret_ts_last, double *ret_clock_s);

/*
 * Counts the frames with mono_ns in [t0_ns, t1_ns] that pair with a pose:
 * he_interp_pose() at the frame time succeeds (inside the poses, no gap
 * larger than max_gap_s). Fills the index range [*ret_first, *ret_end) of
 * those frames in the frame ring (first paired .. last paired) and the
 * number paired and in the window.
 */
int pair_frames(const struct ring *frames, int64_t t0_ns, int64_t t1_ns, int64_t base_ns,
                const he_pose *poses, size_t n_poses, double max_gap_s, uint64_t *ret_first,
                uint64_t *ret_end, size_t *ret_paired, size_t *ret_in_window);

/* Motion coverage of a pose sequence. */
struct pair_motion {
	double rot_deg;         /* largest rotation angle between two poses */
	double axis_spread_deg; /* largest angle between rotation axes of movements */
	double trans_mm;        /* largest distance between two positions */
};

/*
 * Motion coverage of n poses (time order): relative movements between poses
 * step_s apart that rotate by more than PAIR_MIN_AXIS_ROT_DEG contribute
 * their axes. Uses at most PAIR_MOTION_SAMPLES poses (evenly picked).
 */
void pair_motion(const he_pose *poses, size_t n, double step_s, struct pair_motion *ret);

#define PAIR_MIN_AXIS_ROT_DEG 3.0 /* a movement's axis is noise below this */
#define PAIR_MOTION_SAMPLES 240

#ifdef __cplusplus
}
#endif

#endif

/*
 * livecheck.h: the live consistency check of the current calibration (prefix
 * chk_; docs/check.md has the design and the derivation).
 *
 * Each sample compares the camera's rotation between two frames a fraction
 * of a second apart, measured from the images (he_check_rotation), with the
 * tracker's rotation over the same interval mapped through the calibration's
 * X: C_pred = R_X^T R_HA^T R_HB R_X. A turn of X by delta (camera frame)
 * since the calibration makes the residual r = log(C_pred^T C_meas) =
 * (I - C_pred^T) delta + noise. The window of the last samples estimates
 * delta by weighted least squares and tests delta = 0 with an F statistic
 * (the noise scale estimated from the window itself, so a misjudged
 * per-sample sigma changes the power, not the false-alarm rate) that also
 * allows for the calibration's own error (its sigma). The threshold is the
 * F quantile at alpha = false alarms per hour / tests per hour (a union
 * bound over every test of the hour).
 *
 * Threads: the image measurement runs in a thread of its own at nice
 * CHK_NICE; the main thread submits a pair of frames (copied) when the
 * thread is idle and collects the sample without blocking. The statistics
 * (chk_window_*) are plain functions, used by the main thread only.
 *
 * Conventions: 0 or a negative errno; ret_* untouched on failure.
 */
#ifndef HE_DAEMON_LIVECHECK_H
#define HE_DAEMON_LIVECHECK_H

#include <pthread.h>
#include <stddef.h>
#include <stdint.h>

#include "daemon/pair.h"
#include "solver/handeye.h"

#ifdef __cplusplus
extern "C" {
#endif

/* turns.h (not included: its C atomics are not C++, and bench_check includes this) */
struct turns;

#define CHK_NICE 19
#define CHK_WINDOW_MAX 64 /* samples a window can hold */

#define CHK_T_MAX_SIGMA_RAD (20.0 * 3.14159265358979 / 180) /* direction undetermined */
#define CHK_T_GROSS_RAD (30.0 * 3.14159265358979 / 180)     /* a failed measurement */
#define CHK_ROWS 5 /* rotation (3) + translation direction (2) */

/*
 * One sample: the residual, its Jacobian and its covariance (radians). Rows
 * 0-2: r = log(C_pred^T C_meas), J = I - C_pred^T. Rows 3-4 (rows = 5: the
 * translation direction was measured, not only a prior): the measured
 * direction minus the predicted one in the measurement's tangent basis,
 * J = B^T [t_pred]x (a turn delta of X turns the camera's translation
 * direction by -delta). rows 0 means 3 (samples filled before rows existed).
 */
struct chk_sample {
	int rows;
	double r[CHK_ROWS];
	double J[CHK_ROWS][3];        /* d r / d delta */
	double S[CHK_ROWS][CHK_ROWS]; /* covariance of r: image + tracker + time offset */
	double t_s;                   /* when (the second frame's CLOCK_MONOTONIC, s) */
	double rot_deg;               /* the predicted rotation between the frames */
	int inliers;
	double elapsed_ms;
};

/* The window's test. */
struct chk_verdict {
	int samples;      /* in the window */
	int dof;          /* directions of delta the window's motion observes (0-3) */
	double delta[3];  /* the estimated turn of X (camera frame), rad */
	double delta_deg; /* its norm, degrees */
	double sigma_deg; /* sqrt(trace) of its covariance (observed directions), degrees */
	double scale;     /* the noise scale the window finds (1: as predicted) */
	double statistic; /* delta^T (s^2 F^-1 + Sigma_cal)^-1 delta over observed directions */
	double threshold; /* dof * F^-1(1 - alpha; dof, 3n - dof) */
	int inconsistent; /* statistic > threshold */
};

/* A window of the last n samples (a ring). */
struct chk_window {
	struct chk_sample s[CHK_WINDOW_MAX];
	int cap, n, next;
};

/* Empties w and sets its capacity (clamped to [4, CHK_WINDOW_MAX]). */
void chk_window_init(struct chk_window *w, int cap);

/* Adds a sample (the oldest leaves a full window). */
void chk_window_add(struct chk_window *w, const struct chk_sample *s);

/*
 * Tests the window: the calibration's rotation sigma sigma_cal_deg (as
 * published: sqrt of the trace, spread evenly over three axes), per-test
 * false-alarm probability alpha. A window of fewer than min_samples, or
 * whose motion observes no direction, gives dof 0 and consistent.
 */
void chk_window_test(const struct chk_window *w, double sigma_cal_deg, double alpha,
                     int min_samples, struct chk_verdict *ret);

/* The upper quantile of the F distribution: x with P(F(d1, d2) > x) = alpha. */
double chk_f_quantile(double alpha, int d1, int d2);

/* P(F(d1, d2) > x). */
double chk_f_sf(double x, int d1, int d2);

/*
 * What the main thread hands over: the two frames (copied at submission),
 * the prediction through X and the tracker's noise.
 */
struct chk_job {
	const struct pair_frame *a, *b; /* ring records (header + payload) */
	double C_pred[3][3];            /* camera b in camera a, through X */
	double t_pred[3];               /* predicted translation direction, camera b */
	double t_sigma_rad;             /* its uncertainty as an angle */
	double S_trk[3][3];             /* covariance of r from the tracker and the offset */
	int t_measured;                 /* 1: t_pred is a prediction to test, not a prior */
	double S_t[3][3];               /* covariance of t_pred (unit vector), tracker + offset */
	double S_rt[3][3];              /* cross-covariance of the rotation rows and t_pred */
	double t_s, rot_deg;
};

/*
 * The sample of a measurement m of the job's pair: the rotation rows, and
 * the translation direction's when job->t_measured (m measured without a
 * prior) and m determines it (sigma below CHK_T_MAX_SIGMA_RAD; else rows
 * 3). 0, or 1 if m's direction is more than CHK_T_GROSS_RAD from the
 * prediction: a free fit that chose another decomposition (its rotation is
 * off too); the pair is then measured again with the prior and filled with
 * t_measured 0.
 */
int chk_fill_sample(const struct chk_job *job, const he_check_measure *m, struct chk_sample *s);

/*
 * The variance, per tangent axis, of a predicted translation direction over a
 * motion of length len (docs/check.md): the marker's positions at both ends
 * (pos_sigma), the tracker's rotation noise through the lever arm and in
 * camera b's frame (rot_sigma, radians; lever = |t_X|), the calibration's
 * translation error over the turn (cal, the same units as len). vf_rel,
 * vf_end: the tracker terms' variance factors of chk_smooth_pair (2 and 1 for
 * two interpolated poses).
 */
double chk_t_var(double pos_sigma, double rot_sigma, double lever, double cal, double len,
                 double vf_rel, double vf_end);

/*
 * The marker's poses at ta and tb (ta < tb) from a local quadratic fit in time
 * to the stream's samples within [ta - h, tb + h] (each sample's rotation as the
 * rotation vector from the sample nearest the middle, positions as they are;
 * docs/check.md): the tracker's white noise averaged over the samples instead
 * of taken at two instants. *vf_rel: the variance of the fitted difference
 * between the two ends per unit variance of one sample (sum (w_b - w_a)^2 of
 * the fit's weights; two samples, interpolation: 2 at most), *vf_end: that of
 * the fit at tb alone (sum w_b^2). 0, or -1 (then interpolate) with fewer than
 * CHK_SMOOTH_MIN samples in the span, a gap above max_gap_s in it, or no sample
 * at or before ta or at or after tb.
 */
#define CHK_SMOOTH_MIN 6
/* the fit's reach on either side of a pair, in multiples of the pair's span */
#define CHK_SMOOTH_SPANS 1.0
int chk_smooth_pair(const he_pose *p, size_t n, double ta, double tb, double h, double max_gap_s,
                    he_pose *ret_a, he_pose *ret_b, double *vf_rel, double *vf_end);

/*
 * The poses of a check pair at ta and tb: chk_smooth_pair over a reach of
 * CHK_SMOOTH_SPANS spans when fit, else (or where it refuses) interpolated
 * (he_interp_pose) with the factors 2 and 1. 1 fitted, 0 interpolated, -1 if
 * the stream does not cover ta and tb.
 */
int chk_pair_poses(const he_pose *p, size_t n, double ta, double tb, double max_gap_s, int fit,
                   he_pose *ret_a, he_pose *ret_b, double *vf_rel, double *vf_end);

struct chk;

/*
 * Starts the check thread for camera cam with room for frames of max_bytes
 * payload each. NULL on ENOMEM, a bad camera or a thread that cannot start.
 */
struct chk *chk_new(const he_camera *cam, size_t max_bytes);

/* Stops and frees (NULL is fine). */
void chk_free(struct chk *c);

/*
 * Turns (turns.h) the thread takes, first, while it measures (NULL: none),
 * shared with the pipelined tracker (bgtrack.h). Before the first chk_submit.
 */
void chk_set_turns(struct chk *c, struct turns *turns);

/* 1 if no measurement is pending or uncollected. */
int chk_idle(struct chk *c);

/* Copies the job's frames and starts the measurement; -EBUSY if not idle, -EINVAL too big. */
int chk_submit(struct chk *c, const struct chk_job *job);

/*
 * A finished measurement: 1 with *ret (the sample), 0 if none is finished,
 * -ENODATA if it failed (its reason in why), after which the checker is idle.
 */
int chk_collect(struct chk *c, struct chk_sample *ret, char *why, size_t why_len);

/* CPU seconds the check thread has used so far. */
double chk_cpu_s(struct chk *c);

#ifdef __cplusplus
}
#endif

#endif

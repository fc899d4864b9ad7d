/*
 * synth.h: a small C generator of synthetic hand and eye pose streams with a
 * known hand-eye transform, scale and time offset (test support of the
 * solver pipeline; deterministic for a seed).
 *
 * Model: the marker's pose T_tracker_marker(tau) at tracker time tau has a
 * rotation vector and a position that are sums of sinusoids (frequencies
 * 0.15-0.7 Hz); the camera is T_tracker_camera = T_tracker_marker X; the eye
 * stream is that camera pose seen in a similarity frame S (p_tracker =
 * scale * R_S p_world + t_S), i.e. T_world_camera in eye units, stamped in the
 * camera clock: an eye sample stamped t shows the motion at tau = t + d.
 * Gaussian noise (per axis) on both streams, optional outlier eye poses.
 */
#ifndef HE_TEST_SYNTH_H
#define HE_TEST_SYNTH_H

#include <stddef.h>

#include "handeye.h"

enum synth_motion {
	SYNTH_GENERAL = 0,  /* rotation about all three axes */
	SYNTH_ONE_AXIS = 1, /* rotation about one fixed axis of the marker only */
};

struct synth_opts {
	double duration_s;         /* tracker time covered by the hand stream; default 24 */
	double hand_hz, eye_hz;    /* rates; default 60, 25 */
	double offset_s;           /* d (INTERFACES.md sign); default 0 */
	double scale;              /* metres per eye unit; default 0.05 */
	int motion;                /* enum synth_motion; default SYNTH_GENERAL */
	double rot_amp_deg;        /* amplitude of each rotation component; default 25 */
	double pos_amp_m;          /* amplitude of each position component; default 0.05 */
	double hand_rot_noise_deg; /* per axis; default 0 */
	double hand_pos_noise_m;   /* per axis; default 0 */
	double eye_rot_noise_deg;  /* per axis; default 0 */
	double eye_pos_noise_m;    /* per axis, in metres (converted to eye units); default 0 */
	double outlier_frac;       /* eye poses replaced by gross errors; default 0 */
	unsigned seed;             /* default 1 */
	double X_q[4];             /* T_marker_camera rotation [w x y z]; default a fixed one */
	double X_t[3];             /* T_marker_camera translation, metres */
};

/* Fills o with the defaults above. */
void synth_defaults(struct synth_opts *o);

/*
 * Makes the streams: *ret_hand (tracker clock) and *ret_eye (camera clock,
 * only samples whose tau = t + d lies inside the hand stream with a margin),
 * both allocated with malloc (free()). 0 or -ENOMEM / -EINVAL.
 */
int synth_make(const struct synth_opts *o, he_pose **ret_hand, size_t *ret_nh, he_pose **ret_eye,
               size_t *ret_ne);

/* Angle in degrees between two unit quaternions [w x y z] (as rotations). */
double synth_quat_angle_deg(const double a[4], const double b[4]);

#endif

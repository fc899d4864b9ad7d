/*
 * test_guide.c: guidance while collecting (he_guide) driven through each of
 * its hints by simulated scope motion, and held to the quality gate it
 * mirrors: where it says "enough motion" a solve of the same window is not
 * refused for its motion, and where it names a motion criterion the solve's
 * gate refuses the window for that criterion.
 *
 * Motion model: the camera's pose T_tracker_camera(t) turns about its own
 * axes by sums of sinusoids (amplitude per camera axis) and its centre moves
 * by sinusoids; the marker is T_tracker_camera X^-1 with a fixed
 * T_marker_camera X. Check, fork mode.
 */
#include <check.h>
#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "handeye.h"

#define DEG (M_PI / 180)
#define HAND_HZ 100.0
#define KEEP_HZ 15.0

struct motion {
	double duration_s;
	double rot_amp_deg[3]; /* about the camera's x, y, z (z: optical axis) */
	double pos_amp_m;      /* of the camera centre, per axis */
};

static void quat_mul(const double a[4], const double b[4], double r[4])
{
	r[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
	r[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
	r[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
	r[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
}

static void quat_exp(const double v[3], double q[4])
{
	double a = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
	double s = a > 0 ? sin(a / 2) / a : 0.5;
	q[0] = cos(a / 2);
	q[1] = s * v[0];
	q[2] = s * v[1];
	q[3] = s * v[2];
}

/* v rotated by q */
static void quat_rotate(const double q[4], const double v[3], double r[3])
{
	double p[4] = {0, v[0], v[1], v[2]}, c[4] = {q[0], -q[1], -q[2], -q[3]}, t[4], u[4];
	quat_mul(q, p, t);
	quat_mul(t, c, u);
	r[0] = u[1];
	r[1] = u[2];
	r[2] = u[3];
}

/* The fixed T_marker_camera of these tests: 30 deg about (1,2,3), 20 mm off. */
static he_pose the_x(void)
{
	double ax[3] = {1, 2, 3}, n = sqrt(14.0), v[3];
	he_pose x = {.p = {0.01, -0.015, 0.12}};
	for (int i = 0; i < 3; i++) {
		v[i] = ax[i] / n * 30 * DEG;
	}
	quat_exp(v, x.q);
	return x;
}

/* T_tracker_camera(t) of the motion, and the marker's T = C X^-1. */
static void camera_at(const struct motion *m, double t, he_pose *cam)
{
	static const double f[3] = {0.21, 0.33, 0.47}, ph[3] = {0.3, 1.1, 2.0};
	double v[3], q0[4] = {0.9238795, 0, 0.3826834, 0}; /* a start 45 deg about y */
	double dq[4];
	for (int i = 0; i < 3; i++) {
		v[i] = m->rot_amp_deg[i] * DEG * sin(2 * M_PI * f[i] * t + ph[i]);
		cam->p[i] =
		    (i == 2 ? 0.3 : 0.0) + m->pos_amp_m * sin(2 * M_PI * f[2 - i] * t + ph[i]);
	}
	quat_exp(v, dq);
	quat_mul(q0, dq, cam->q); /* turning about the camera's own axes */
	cam->t = t;
}

static void marker_from_camera(const he_pose *cam, const he_pose *x, he_pose *h)
{
	/* H = C X^-1: R_H = R_C R_X^T, p_H = p_C - R_H p_X */
	double xc[4] = {x->q[0], -x->q[1], -x->q[2], -x->q[3]}, rp[3];
	quat_mul(cam->q, xc, h->q);
	quat_rotate(h->q, x->p, rp);
	for (int i = 0; i < 3; i++) {
		h->p[i] = cam->p[i] - rp[i];
	}
	h->t = cam->t;
}

/* The hand stream at HAND_HZ, and the camera's poses at KEEP_HZ (the eye). */
static void make(const struct motion *m, he_pose **hand, size_t *nh, he_pose **eye, size_t *ne)
{
	he_pose x = the_x(), c;
	*nh = (size_t)(m->duration_s * HAND_HZ) + 1;
	*ne = (size_t)(m->duration_s * KEEP_HZ) + 1;
	*hand = calloc(*nh, sizeof(he_pose));
	*eye = calloc(*ne, sizeof(he_pose));
	ck_assert(*hand && *eye);
	for (size_t k = 0; k < *nh; k++) {
		camera_at(m, k / HAND_HZ, &c);
		marker_from_camera(&c, &x, &(*hand)[k]);
	}
	for (size_t k = 0; k < *ne; k++) {
		/* the eye: the camera in the tracker frame, scale 1 (a perfect SfM) */
		camera_at(m, k / KEEP_HZ, &(*eye)[k]);
	}
}

static he_guidance guide(const struct motion *m, int with_x, double tracked)
{
	he_pose *hand, *eye, x = the_x();
	size_t nh, ne;
	he_guidance g;
	make(m, &hand, &nh, &eye, &ne);
	ck_assert_int_eq(
	    he_guide(hand, nh, KEEP_HZ, tracked, 0.5, 0.005, with_x ? &x : NULL, NULL, &g), 0);
	free(hand);
	free(eye);
	return g;
}

/* The solve's verdict on the same window (the eye a perfect SfM). */
static he_result solve(const struct motion *m)
{
	he_pose *hand, *eye;
	size_t nh, ne;
	he_result r;
	make(m, &hand, &nh, &eye, &ne);
	he_solver *s = he_solver_new(NULL);
	ck_assert_ptr_nonnull(s);
	ck_assert_int_eq(he_solve(s, hand, nh, eye, ne, &r), 0);
	he_solver_free(s);
	free(hand);
	free(eye);
	return r;
}

static const struct motion RICH = {20, {20, 20, 25}, 0.03};

START_TEST(test_enough)
{
	he_guidance g = guide(&RICH, 1, 1.0);
	ck_assert_msg(g.hint == HE_GUIDE_ENOUGH, "hint %d (%s), pairs %d, rot %.1f, axes %.1f",
	              g.hint, g.text, g.pairs, g.median_rot_deg, g.axis_spread_deg);
	ck_assert_double_eq(g.progress, 1.0);
	ck_assert_str_eq(g.text, "enough motion: calibrate now");
	/* the gate agrees: this window calibrates */
	he_result r = solve(&RICH);
	ck_assert_msg(r.status == HE_STATUS_OK, "gate: %s", r.reason);
	/* X is not needed to say so: the criteria are X-invariant but the own axis */
	ck_assert_int_eq(guide(&RICH, 0, 1.0).hint, HE_GUIDE_ENOUGH);
}
END_TEST

START_TEST(test_own_axis_only)
{
	/* turned about the optical axis only (a hand's wobble of 1.5 deg about the
	   others): tilt sideways */
	struct motion m = {20, {1.5, 1.5, 40}, 0.03};
	he_guidance g = guide(&m, 1, 1.0);
	ck_assert_msg(g.hint == HE_GUIDE_TILT_SIDEWAYS, "hint %d (%s) axes %.1f", g.hint, g.text,
	              g.axis_spread_deg);
	ck_assert_str_eq(g.text, "tilt the scope sideways");
	ck_assert(g.progress < 1);
	he_result r = solve(&m);
	ck_assert_int_ne(r.status, HE_STATUS_OK);
	ck_assert_msg(strstr(r.reason, "scope's own axis") != NULL, "gate: %s", r.reason);
	/* without X the axis cannot be named */
	ck_assert_int_eq(guide(&m, 0, 1.0).hint, HE_GUIDE_SECOND_AXIS);
}
END_TEST

START_TEST(test_one_other_axis)
{
	/* tilted about one sideways axis only: turn about the scope's own axis */
	struct motion m = {20, {40, 1.5, 1.5}, 0.03};
	he_guidance g = guide(&m, 1, 1.0);
	ck_assert_msg(g.hint == HE_GUIDE_OWN_AXIS, "hint %d (%s) axes %.1f", g.hint, g.text,
	              g.axis_spread_deg);
	ck_assert_str_eq(g.text, "rotate the scope about its own axis");
	he_result r = solve(&m);
	ck_assert_int_ne(r.status, HE_STATUS_OK);
	ck_assert_msg(strstr(r.reason, "rotation about one axis only") != NULL &&
	                  strstr(r.reason, "own axis;") == NULL,
	              "gate: %s", r.reason);
	ck_assert_str_eq(guide(&m, 0, 1.0).text, "rotate the scope about a second axis");
}
END_TEST

START_TEST(test_tilt_further)
{
	struct motion m = {20, {3, 3, 4}, 0.03};
	he_guidance g = guide(&m, 1, 1.0);
	ck_assert_msg(g.hint == HE_GUIDE_TILT_FURTHER, "hint %d (%s) rot %.1f axes %.1f", g.hint,
	              g.text, g.median_rot_deg, g.axis_spread_deg);
	ck_assert(g.progress > 0.1 && g.progress < 1);
	he_result r = solve(&m);
	ck_assert_int_ne(r.status, HE_STATUS_OK);
	ck_assert_msg(strstr(r.reason, "too little rotation") != NULL, "gate: %s", r.reason);
	/* more rotation, more progress */
	struct motion more = {20, {6, 6, 8}, 0.03};
	ck_assert(guide(&more, 1, 1.0).progress > g.progress);
}
END_TEST

START_TEST(test_move_sideways)
{
	/* rich rotation about the camera's centre, which does not move: no parallax */
	struct motion m = {20, {20, 20, 25}, 0.0};
	he_guidance g = guide(&m, 1, 1.0);
	ck_assert_msg(g.hint == HE_GUIDE_MOVE_SIDEWAYS, "hint %d (%s) baseline %.2f mm", g.hint,
	              g.text, g.baseline_mm);
	ck_assert(g.baseline_mm < 0.01);
	ck_assert_str_eq(g.text, "move the scope sideways");
}
END_TEST

START_TEST(test_keep_moving_and_tracked)
{
	/* a quarter of a second: too few movements to tell anything */
	struct motion m = {0.25, {20, 20, 25}, 0.03};
	he_guidance g = guide(&m, 1, 1.0);
	ck_assert_msg(g.hint == HE_GUIDE_KEEP_MOVING, "hint %d (%s) pairs %d", g.hint, g.text,
	              g.pairs);
	ck_assert(g.progress < 0.5);
	/* the rich window with the target mostly hidden */
	g = guide(&RICH, 1, 0.3);
	ck_assert_int_eq(g.hint, HE_GUIDE_KEEP_TRACKED);
	ck_assert_double_eq_tol(g.progress, 0.6, 1e-9);
	/* no poses */
	ck_assert_int_eq(he_guide(NULL, 0, KEEP_HZ, 0, 0.5, 0.005, NULL, NULL, &g), 0);
	ck_assert_int_eq(g.hint, HE_GUIDE_NO_POSES);
	ck_assert_double_eq(g.progress, 0);
}
END_TEST

START_TEST(test_bad_arguments)
{
	he_pose p[2] = {{.t = 1, .q = {1, 0, 0, 0}}, {.t = 1, .q = {1, 0, 0, 0}}};
	he_guidance g;
	ck_assert_int_eq(he_guide(p, 2, KEEP_HZ, 1, 0.5, 0.005, NULL, NULL, &g), -EINVAL);
	p[1].t = 2;
	ck_assert_int_eq(he_guide(p, 2, 0, 1, 0.5, 0.005, NULL, NULL, &g), -EINVAL);
	ck_assert_int_eq(he_guide(p, 2, NAN, 1, 0.5, 0.005, NULL, NULL, &g), -EINVAL);
	ck_assert_int_eq(he_guide(p, 2, 1e9, 1, 0.5, 0.005, NULL, NULL, &g), -EINVAL);
	ck_assert_int_eq(he_guide(p, 2, KEEP_HZ, 1, 0.5, -1, NULL, NULL, &g), -EINVAL);
	ck_assert_int_eq(he_guide(p, 2, KEEP_HZ, 1, 0.5, 0.005, NULL, NULL, NULL), -EINVAL);
	ck_assert_int_eq(he_guide(p, 2, KEEP_HZ, 1, 0.5, 0.005, NULL, NULL, &g), 0);
}
END_TEST

int main(void)
{
	Suite *s = suite_create("guide");
	TCase *tc = tcase_create("core");
	tcase_set_timeout(tc, 60);
	tcase_add_test(tc, test_enough);
	tcase_add_test(tc, test_own_axis_only);
	tcase_add_test(tc, test_one_other_axis);
	tcase_add_test(tc, test_tilt_further);
	tcase_add_test(tc, test_move_sideways);
	tcase_add_test(tc, test_keep_moving_and_tracked);
	tcase_add_test(tc, test_bad_arguments);
	suite_add_tcase(s, tc);
	SRunner *sr = srunner_create(s);
	srunner_run_all(sr, CK_NORMAL);
	int failed = srunner_ntests_failed(sr);
	srunner_free(sr);
	return failed ? EXIT_FAILURE : EXIT_SUCCESS;
}

/*
 * test_eth.c: the solve pipeline on the real ETH ASL streams (Vicon or robot
 * hand, target-based metric eye; asynchronous, unknown offset, five
 * non-increasing hand timestamps in prime_sense_1). No ground truth exists,
 * so what is checked is what real data can show (numbers in the README):
 *
 *  - metric run (--scale fixed, 1): the Sect. 5 residual is at the level of
 *    the data, and both pass the gate with the defaults (prime_sense_1, whose
 *    eye rotations scatter ~1.8 deg, is over the endoscope noise model's
 *    fixed 1.5 deg, but within what its own streams' noise predicts; with the
 *    data-derived part off it is rejected, with that reason, as before);
 *  - inconsistent data built from them are rejected with the defaults: the
 *    camera head slipped mid-recording, the eye of the other recording;
 *  - scale-equivariance: the eye translations multiplied by 0.037 and the
 *    scale estimated give exactly 1/0.037 times the scale of the unscaled
 *    eye with the scale estimated, the same X, offset and residuals;
 *  - consistency with the metric run: the estimated scale is 1/0.037 within
 *    the target-based eye's own scale accuracy (ETH_SCALE_TOL), the rotation
 *    within 3 sigma, the translation within 3 sigma plus the scale
 *    difference times the camera's distance from the target, the same
 *    offset within 3 sigma.
 */
#include <check.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "handeye.h"
#include "tests/support/synth.h"

#define ETH_DIR "tests/data/eth-asl-hand-eye"
#define EYE_FACTOR 0.037
/* Relative scale accuracy of a target-based metric eye: focal length and
 * target size errors of a few per mille, depth bias of a consumer RGB-D
 * camera's colour stream up to ~2 % (prime_sense_1 shows 1.7 %). */
#define ETH_SCALE_TOL 0.025
/* Rounding and solver tolerances only (Ceres stops at relative 1e-10..1e-6). */
#define EQUIV_TOL 1e-5
#define DEG (M_PI / 180)

struct eth {
	he_pose *hand, *eye;
	size_t nh, ne;
};

static void load(struct eth *e, const char *name)
{
	char path[256], err[256] = "";
	size_t dropped = 0;
	snprintf(path, sizeof(path), ETH_DIR "/%s_hand.tum", name);
	ck_assert_msg(he_tum_read(path, &e->hand, &e->nh, &dropped, err, sizeof(err)) == 0, "%s",
	              err);
	snprintf(path, sizeof(path), ETH_DIR "/%s_eye.tum", name);
	ck_assert_msg(he_tum_read(path, &e->eye, &e->ne, &dropped, err, sizeof(err)) == 0, "%s",
	              err);
}

static he_result run_opts(const struct eth *e, int scale_estimate, double factor,
                          const he_solve_options *base)
{
	he_pose *eye = malloc(e->ne * sizeof(*eye));
	ck_assert_ptr_nonnull(eye);
	for (size_t k = 0; k < e->ne; k++) {
		eye[k] = e->eye[k];
		for (int c = 0; c < 3; c++) {
			eye[k].p[c] *= factor;
		}
	}
	he_solve_options o;
	he_solve_options_init(&o);
	if (base) {
		o = *base;
	}
	o.scale_estimate = scale_estimate;
	he_solver *s = he_solver_new(&o);
	he_result r;
	ck_assert_msg(he_solve(s, e->hand, e->nh, eye, e->ne, &r) == 0, "%s", he_solver_errmsg(s));
	ck_assert_msg(r.status != HE_STATUS_FAILED, "failed: %s", r.reason);
	he_solver_free(s);
	free(eye);
	return r;
}

static he_result run(const struct eth *e, int scale_estimate, double factor)
{
	return run_opts(e, scale_estimate, factor, NULL);
}

static double tdiff_mm(const he_result *a, const he_result *b)
{
	double s = 0;
	for (int k = 0; k < 3; k++) {
		s += pow(a->t_marker_camera_m[k] - b->t_marker_camera_m[k], 2);
	}
	return sqrt(s) * 1e3;
}

/* RMS distance of the (metric) eye positions from the world origin, metres. */
static double eye_distance_m(const struct eth *e)
{
	double s = 0;
	for (size_t k = 0; k < e->ne; k++) {
		s += e->eye[k].p[0] * e->eye[k].p[0] + e->eye[k].p[1] * e->eye[k].p[1] +
		     e->eye[k].p[2] * e->eye[k].p[2];
	}
	return sqrt(s / e->ne);
}

static void check_dataset(const char *name, double max_res_rot_deg)
{
	struct eth e;
	load(&e, name);
	he_result fixed = run(&e, 0, 1);
	he_result est1 = run(&e, 1, 1);
	he_result est = run(&e, 1, EYE_FACTOR);
	fprintf(stderr,
	        "%s: fixed %s res %.3f deg %.3f (noise predicts %.3f deg %.3f; eye %.2f hand %.2f "
	        "deg per axis), d %.5f; x%.3f: scale*f %.5f (sigma %.5f) "
	        "rot diff %.4f deg (sigma %.4f), t diff %.2f mm (sigma %.2f), d %.5f\n",
	        name, fixed.method, fixed.residual_rot_deg, fixed.residual_trans_rel,
	        fixed.residual_pred_rot_deg, fixed.residual_pred_trans_rel, fixed.noise_eye_rot_deg,
	        fixed.noise_hand_rot_deg, fixed.time_offset_s, EYE_FACTOR,
	        est.scale_m_per_eye_unit * EYE_FACTOR, est.sigma_scale_rel,
	        synth_quat_angle_deg(fixed.q_marker_camera, est.q_marker_camera), est.sigma_rot_deg,
	        tdiff_mm(&fixed, &est), est.sigma_trans_mm, est.time_offset_s);

	/* the metric run: residual at the data's level, the gate's verdict */
	ck_assert_double_lt(fixed.residual_rot_deg, max_res_rot_deg);
	ck_assert_double_lt(fixed.residual_trans_rel, 0.2);
	ck_assert_msg(fixed.status == HE_STATUS_OK, "%s: %s", name, fixed.reason);
	/* the data-derived limit: the larger of the fixed one and the factor times
	 * what the streams' noise predicts */
	he_solve_options d;
	he_solve_options_init(&d);
	ck_assert_double_eq_tol(fixed.residual_limit_rot_deg,
	                        fmax(d.gate_max_residual_rot_deg,
	                             d.gate_residual_noise_factor * fixed.residual_pred_rot_deg),
	                        1e-9);

	/* scale-equivariance of the whole pipeline */
	ck_assert_double_eq_tol(est.scale_m_per_eye_unit * EYE_FACTOR, est1.scale_m_per_eye_unit,
	                        EQUIV_TOL * est1.scale_m_per_eye_unit);
	ck_assert_double_lt(synth_quat_angle_deg(est.q_marker_camera, est1.q_marker_camera),
	                    EQUIV_TOL / DEG);
	ck_assert_double_lt(tdiff_mm(&est, &est1), EQUIV_TOL * 1e3);
	ck_assert_double_eq_tol(est.time_offset_s, est1.time_offset_s, EQUIV_TOL);
	ck_assert_double_eq_tol(est.residual_rot_deg, est1.residual_rot_deg,
	                        EQUIV_TOL * 1e2 + 1e-3 * est1.residual_rot_deg);

	/* consistency of the estimated-scale run with the metric run */
	double ds = est.scale_m_per_eye_unit * EYE_FACTOR - 1;
	ck_assert_msg(fabs(ds) < ETH_SCALE_TOL, "%s: scale x f = %g", name, 1 + ds);
	double sr = sqrt(pow(fixed.sigma_rot_deg, 2) + pow(est.sigma_rot_deg, 2));
	ck_assert_double_lt(synth_quat_angle_deg(fixed.q_marker_camera, est.q_marker_camera),
	                    3 * sr);
	double st = sqrt(pow(fixed.sigma_trans_mm, 2) + pow(est.sigma_trans_mm, 2));
	ck_assert_double_lt(tdiff_mm(&fixed, &est), 3 * st + fabs(ds) * eye_distance_m(&e) * 1e3);
	double sd = sqrt(pow(fixed.sigma_time_offset_s, 2) + pow(est.sigma_time_offset_s, 2));
	ck_assert_double_lt(fabs(fixed.time_offset_s - est.time_offset_s), 3 * sd);
	/* the scale-free residuals do not depend on the scale */
	ck_assert_double_eq_tol(est.residual_rot_deg, fixed.residual_rot_deg,
	                        0.05 * fixed.residual_rot_deg);
	he_free(e.hand);
	he_free(e.eye);
}

START_TEST(test_prime_sense_1)
{
	/* eye rotations scatter ~1.8 deg (a consumer camera on a target 0.9 m away) */
	check_dataset("prime_sense_1", 2.5);
}
END_TEST

/* The eye poses from the middle on turned by deg about the camera's x axis:
 * the camera head slipped on its mount mid-recording. */
static void slip(struct eth *e, double deg)
{
	double h = 0.5 * deg * DEG, c = cos(h), sn = sin(h);
	for (size_t k = e->ne / 2; k < e->ne; k++) {
		double *q = e->eye[k].q, w = q[0], x = q[1], y = q[2], z = q[3];
		q[0] = w * c - x * sn;
		q[1] = w * sn + x * c;
		q[2] = y * c + z * sn;
		q[3] = z * c - y * sn;
	}
}

/* What the data-derived limit still rejects on the real streams: prime_sense_1
 * with the fixed limits only (as before), with its camera head slipped by
 * SLIP_DEG (several times its 1.8 deg scatter) mid-recording, and with
 * robot_arm_real's eye (another rig, another motion) in place of its own. */
#define SLIP_DEG 10
START_TEST(test_eth_inconsistent_rejected)
{
	struct eth e, other;
	load(&e, "prime_sense_1");
	he_solve_options o;
	he_solve_options_init(&o);
	o.gate_residual_noise_factor = 0;
	he_result r = run_opts(&e, 0, 1, &o);
	ck_assert_int_eq(r.status, HE_STATUS_REJECTED);
	ck_assert_msg(strstr(r.reason, "rotations disagree") != NULL, "%s", r.reason);
	slip(&e, SLIP_DEG);
	r = run(&e, 0, 1);
	fprintf(stderr, "prime_sense_1 slipped %d deg: %s res %.2f limit %.2f (pred %.2f)\n",
	        SLIP_DEG, r.reason, r.residual_rot_deg, r.residual_limit_rot_deg,
	        r.residual_pred_rot_deg);
	ck_assert_int_eq(r.status, HE_STATUS_REJECTED);
	ck_assert_msg(strstr(r.reason, "disagree") != NULL, "%s", r.reason);
	load(&other, "robot_arm_real");
	he_pose *own = e.eye;
	size_t n_own = e.ne;
	e.eye = other.eye;
	e.ne = other.ne;
	he_solver *s = he_solver_new(NULL);
	ck_assert_int_eq(he_solve(s, e.hand, e.nh, e.eye, e.ne, &r), 0);
	he_solver_free(s);
	ck_assert_msg(r.status != HE_STATUS_OK, "another rig's eye passed: res %.2f",
	              r.residual_rot_deg);
	e.eye = own;
	e.ne = n_own;
	he_free(e.hand);
	he_free(e.eye);
	he_free(other.hand);
	he_free(other.eye);
}
END_TEST

START_TEST(test_robot_arm_real)
{
	check_dataset("robot_arm_real", 1.0);
}
END_TEST

int main(void)
{
	Suite *s = suite_create("eth");
	TCase *tc = tcase_create("eth");
	tcase_set_timeout(tc, 120);
	tcase_add_test(tc, test_prime_sense_1);
	tcase_add_test(tc, test_robot_arm_real);
	tcase_add_test(tc, test_eth_inconsistent_rejected);
	suite_add_tcase(s, tc);
	SRunner *sr = srunner_create(s);
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int failed = srunner_ntests_failed(sr);
	srunner_free(sr);
	return failed ? 1 : 0;
}

/*
 * test_eth.c: the solve pipeline on the real ETH ASL streams (Vicon or robot
 * hand, target-based metric eye; asynchronous, unknown offset, five
 * non-increasing hand timestamps in prime_sense_1). No ground truth exists,
 * so what is checked is what real data can show (numbers in the README):
 *
 *  - metric run (--scale fixed, 1): the Sect. 5 residual is at the level of
 *    the data (robot_arm_real passes the gate; prime_sense_1, whose eye
 *    rotations scatter ~1.8 deg, is rejected by the residual limit of the
 *    endoscope noise model, with that reason);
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

static he_result run(const struct eth *e, int scale_estimate, double factor)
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
	o.scale_estimate = scale_estimate;
	he_solver *s = he_solver_new(&o);
	he_result r;
	ck_assert_msg(he_solve(s, e->hand, e->nh, eye, e->ne, &r) == 0, "%s", he_solver_errmsg(s));
	ck_assert_msg(r.status != HE_STATUS_FAILED, "failed: %s", r.reason);
	he_solver_free(s);
	free(eye);
	return r;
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

static void check_dataset(const char *name, double max_res_rot_deg, int gate_passes)
{
	struct eth e;
	load(&e, name);
	he_result fixed = run(&e, 0, 1);
	he_result est1 = run(&e, 1, 1);
	he_result est = run(&e, 1, EYE_FACTOR);
	fprintf(stderr,
	        "%s: fixed %s res %.3f deg %.3f, d %.5f; x%.3f: scale*f %.5f (sigma %.5f) "
	        "rot diff %.4f deg (sigma %.4f), t diff %.2f mm (sigma %.2f), d %.5f\n",
	        name, fixed.method, fixed.residual_rot_deg, fixed.residual_trans_rel,
	        fixed.time_offset_s, EYE_FACTOR, est.scale_m_per_eye_unit * EYE_FACTOR,
	        est.sigma_scale_rel,
	        synth_quat_angle_deg(fixed.q_marker_camera, est.q_marker_camera), est.sigma_rot_deg,
	        tdiff_mm(&fixed, &est), est.sigma_trans_mm, est.time_offset_s);

	/* the metric run: residual at the data's level, the gate's verdict */
	ck_assert_double_lt(fixed.residual_rot_deg, max_res_rot_deg);
	ck_assert_double_lt(fixed.residual_trans_rel, 0.2);
	if (gate_passes) {
		ck_assert_msg(fixed.status == HE_STATUS_OK, "%s", fixed.reason);
	} else {
		ck_assert_int_eq(fixed.status, HE_STATUS_REJECTED);
		ck_assert_ptr_nonnull(strstr(fixed.reason, "rotations disagree"));
	}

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
	check_dataset("prime_sense_1", 2.5, 0);
}
END_TEST

START_TEST(test_robot_arm_real)
{
	check_dataset("robot_arm_real", 1.0, 1);
}
END_TEST

int main(void)
{
	Suite *s = suite_create("eth");
	TCase *tc = tcase_create("eth");
	tcase_set_timeout(tc, 120);
	tcase_add_test(tc, test_prime_sense_1);
	tcase_add_test(tc, test_robot_arm_real);
	suite_add_tcase(s, tc);
	SRunner *sr = srunner_create(s);
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int failed = srunner_ntests_failed(sr);
	srunner_free(sr);
	return failed ? 1 : 0;
}

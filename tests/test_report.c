/*
 * test_report.c: the report's data (the diagnostics of handeye.h) and its
 * writer (report/report.h), through the C API only, on synthetic streams of
 * tests/support/synth.c with known X, scale and offset. Check, fork mode,
 * fixed seeds. The page's rendering in a browser is tests/e2e/report.sh.
 */
#include <check.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "handeye.h"
#include "report/report.h"
#include "tests/support/synth.h"

#define DEG (M_PI / 180)
/*
 * Noise-free streams still differ by the hand's linear interpolation between
 * 60 Hz samples: for a sinusoid of amplitude a and frequency f (synth: up to
 * 0.7 Hz, 25 deg and 0.05 m) the chord error is at most a (2 pi f dt)^2 / 8:
 * 6.7e-4 a, i.e. 0.017 deg and 0.034 mm per component. Bounds with margin
 * for three components and the lever arm of X (0.2 m x 0.017 deg = 0.06 mm):
 */
#define INTERP_ROT_DEG 0.05
#define INTERP_POS_MM 0.2
/* Noise of the noisy cases per axis (as test_solver.c): hand 0.05 deg /
 * 0.1 mm, eye 0.3 deg / 0.3 mm. */
#define NOISE_HAND_ROT_DEG 0.05
#define NOISE_HAND_POS_M 1e-4
#define NOISE_EYE_ROT_DEG 0.3
#define NOISE_EYE_POS_M 3e-4
/* A gross eye outlier: 10 deg is over 15 sigma of the eye's 0.3 deg x sqrt(3). */
#define OUTLIER_DEG 10.0
/* False outliers allowed at the 1e-4 rate over some 600 frames (expected
 * 0.06; the MAD sigma of 600 samples is 4 % off, which moves the rate to
 * at most 3e-4): 2 is a p < 1e-3 event. */
#define MAX_FALSE_OUTLIERS 2

struct streams {
	struct synth_opts so;
	he_pose *hand, *eye;
	size_t nh, ne;
};

static void make(struct streams *s, int noisy, unsigned seed, double offset, int motion)
{
	synth_defaults(&s->so);
	s->so.seed = seed;
	s->so.offset_s = offset;
	s->so.motion = motion;
	if (noisy) {
		s->so.hand_rot_noise_deg = NOISE_HAND_ROT_DEG;
		s->so.hand_pos_noise_m = NOISE_HAND_POS_M;
		s->so.eye_rot_noise_deg = NOISE_EYE_ROT_DEG;
		s->so.eye_pos_noise_m = NOISE_EYE_POS_M;
	}
	ck_assert_int_eq(synth_make(&s->so, &s->hand, &s->nh, &s->eye, &s->ne), 0);
}

static void release(struct streams *s)
{
	free(s->hand);
	free(s->eye);
}

/* The true result of the streams' generator. */
static he_result truth(const struct streams *s)
{
	he_result r;
	memset(&r, 0, sizeof(r));
	r.status = HE_STATUS_OK;
	memcpy(r.q_marker_camera, s->so.X_q, sizeof(r.q_marker_camera));
	memcpy(r.t_marker_camera_m, s->so.X_t, sizeof(r.t_marker_camera_m));
	r.scale_m_per_eye_unit = s->so.scale;
	r.time_offset_s = s->so.offset_s;
	r.residual_pairs = 1;
	return r;
}

/* q = q * exp(angle about x) for pose p. */
static void rotate_pose(he_pose *p, double angle_rad)
{
	double c = cos(angle_rad / 2), sn = sin(angle_rad / 2), *q = p->q;
	double w = q[0] * c - q[1] * sn, x = q[1] * c + q[0] * sn;
	double y = q[2] * c + q[3] * sn, z = q[3] * c - q[2] * sn;
	q[0] = w, q[1] = x, q[2] = y, q[3] = z;
}

START_TEST(test_frame_fits_noise_free)
{
	struct streams s;
	make(&s, 0, 3, 0.04, SYNTH_GENERAL);
	he_result r = truth(&s);
	he_frame_fit *f = calloc(s.ne, sizeof(*f));
	size_t outl = 99;
	ck_assert_int_eq(he_frame_fits(s.hand, s.nh, s.eye, s.ne, NULL, &r, 0.1, f, &outl), 0);
	ck_assert_uint_eq(outl, 0);
	for (size_t k = 0; k < s.ne; k++) {
		ck_assert_int_eq(f[k].cls, HE_FRAME_USED);
		ck_assert_double_eq(f[k].t, s.eye[k].t);
		ck_assert_double_lt(f[k].rot_deg, INTERP_ROT_DEG);
		ck_assert_double_lt(f[k].trans_mm, INTERP_POS_MM);
		double d2 = 0;
		for (int i = 0; i < 3; i++) {
			d2 += (f[k].p_hand[i] - f[k].p_eye[i]) * (f[k].p_hand[i] - f[k].p_eye[i]);
		}
		ck_assert_double_eq_tol(sqrt(d2) * 1e3, f[k].trans_mm, 1e-9);
	}
	/* A wrong X shows: 5 deg off in rotation moves every frame. */
	he_pose xq = {.q = {r.q_marker_camera[0], r.q_marker_camera[1], r.q_marker_camera[2],
	                    r.q_marker_camera[3]}};
	rotate_pose(&xq, 5 * DEG);
	memcpy(r.q_marker_camera, xq.q, sizeof(xq.q));
	ck_assert_int_eq(he_frame_fits(s.hand, s.nh, s.eye, s.ne, NULL, &r, 0.1, f, NULL), 0);
	double mean = 0;
	for (size_t k = 0; k < s.ne; k++) {
		mean += f[k].rot_deg / s.ne;
	}
	ck_assert_double_gt(mean, 1.0);
	/* A failed result has no X. */
	r.status = HE_STATUS_FAILED;
	ck_assert_int_eq(he_frame_fits(s.hand, s.nh, s.eye, s.ne, NULL, &r, 0.1, f, NULL), -EINVAL);
	free(f);
	release(&s);
}
END_TEST

START_TEST(test_frame_fits_outliers_and_gaps)
{
	struct streams s;
	make(&s, 1, 5, 0.0, SYNTH_GENERAL);
	he_result r = truth(&s);
	size_t bad[] = {40, 41, 200, 377};
	for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
		rotate_pose(&s.eye[bad[i]], OUTLIER_DEG * DEG);
	}
	/* a tracker gap of 0.5 s in the middle of the hand stream */
	size_t g0 = s.nh / 2, g1 = g0 + 30;
	memmove(&s.hand[g0], &s.hand[g1], (s.nh - g1) * sizeof(he_pose));
	s.nh -= g1 - g0;
	he_frame_fit *f = calloc(s.ne, sizeof(*f));
	size_t outl = 0;
	ck_assert_int_eq(he_frame_fits(s.hand, s.nh, s.eye, s.ne, NULL, &r, 0.1, f, &outl), 0);
	for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
		ck_assert_int_eq(f[bad[i]].cls, HE_FRAME_OUTLIER);
		ck_assert_double_gt(f[bad[i]].rot_deg, OUTLIER_DEG / 2);
	}
	size_t nohand = 0;
	for (size_t k = 0; k < s.ne; k++) {
		nohand += f[k].cls == HE_FRAME_NO_HAND;
		if (f[k].cls == HE_FRAME_NO_HAND) {
			ck_assert(f[k].t + r.time_offset_s > s.hand[g0 - 1].t &&
			          f[k].t + r.time_offset_s < s.hand[g0].t);
		}
	}
	ck_assert_uint_gt(nohand, 5);
	ck_assert_uint_le(outl, 4 + MAX_FALSE_OUTLIERS);
	free(f);
	release(&s);
}
END_TEST

START_TEST(test_frame_fits_segments)
{
	struct streams s;
	make(&s, 0, 7, 0.0, SYNTH_GENERAL);
	he_result r = truth(&s);
	int *seg = calloc(s.ne, sizeof(int));
	size_t half = s.ne / 2;
	/* the second segment in a frame of its own: rotated 90 deg about z,
	 * moved, and in a unit 3 times smaller */
	for (size_t k = half; k < s.ne; k++) {
		seg[k] = 1;
		he_pose *p = &s.eye[k];
		double x = p->p[0], y = p->p[1];
		p->p[0] = 3 * -y + 1, p->p[1] = 3 * x - 2, p->p[2] = 3 * p->p[2] + 0.5;
		double c = sqrt(0.5), w = p->q[0], qx = p->q[1], qy = p->q[2], qz = p->q[3];
		p->q[0] = c * w - c * qz, p->q[1] = c * qx - c * qy;
		p->q[2] = c * qy + c * qx, p->q[3] = c * qz + c * w;
	}
	he_frame_fit *f = calloc(s.ne, sizeof(*f));
	ck_assert_int_eq(he_frame_fits(s.hand, s.nh, s.eye, s.ne, seg, &r, 0.1, f, NULL), 0);
	for (size_t k = 0; k < s.ne; k++) {
		ck_assert_int_eq(f[k].segment, seg[k]);
		ck_assert_int_eq(f[k].cls, HE_FRAME_USED);
		ck_assert_double_lt(f[k].rot_deg, INTERP_ROT_DEG);
		ck_assert_double_lt(f[k].trans_mm, INTERP_POS_MM);
	}
	/* decreasing segment numbers are malformed */
	seg[0] = 2;
	ck_assert_int_eq(he_frame_fits(s.hand, s.nh, s.eye, s.ne, seg, &r, 0.1, f, NULL), -EINVAL);
	free(f);
	free(seg);
	release(&s);
}
END_TEST

START_TEST(test_offset_curve_peak)
{
	const double d = 0.07, range = 0.5, step = 0.005;
	struct streams s;
	make(&s, 1, 9, d, SYNTH_GENERAL);
	double lag[400], ncc[400];
	size_t n = 0;
	ck_assert_int_eq(he_offset_curve(s.hand, s.nh, s.eye, s.ne, NULL, 0, range, step, 0.1, lag,
	                                 ncc, 400, &n),
	                 0);
	ck_assert_uint_eq(n, (size_t)(2 * range / step + 1.5));
	size_t best = 0;
	for (size_t k = 0; k < n; k++) {
		ck_assert_double_eq_tol(lag[k], -range + k * step, 1e-12);
		ck_assert(isnan(ncc[k]) || (ncc[k] >= -1 && ncc[k] <= 1));
		if (!isnan(ncc[k]) && (isnan(ncc[best]) || ncc[k] > ncc[best])) {
			best = k;
		}
	}
	/* the grid point nearest the true offset, or its neighbour */
	ck_assert_double_le(fabs(lag[best] - d), step);
	ck_assert_double_gt(ncc[best], 0.9);
	/* the speeds at d agree; at d + 0.3 s they do not */
	size_t cap = s.ne, m = 0;
	double *t = calloc(cap, sizeof(double)), *se = calloc(cap, sizeof(double)),
	       *sh = calloc(cap, sizeof(double));
	ck_assert_int_eq(
	    he_angular_speeds(s.hand, s.nh, s.eye, s.ne, NULL, d, 0.1, t, se, sh, cap, &m), 0);
	ck_assert_uint_gt(m, s.ne / 2);
	double err = 0, mag = 0;
	for (size_t k = 0; k < m; k++) {
		if (!isnan(sh[k])) {
			err += fabs(sh[k] - se[k]);
			mag += se[k];
		}
	}
	ck_assert_double_lt(err, 0.2 * mag);
	/* too few poses: no curve */
	ck_assert_int_eq(
	    he_offset_curve(s.hand, s.nh, s.eye, 5, NULL, 0, range, step, 0.1, lag, ncc, 400, &n),
	    -ENODATA);
	free(t);
	free(se);
	free(sh);
	release(&s);
}
END_TEST

/* Largest angle (deg) between the axes (as lines) of a set. */
static double axes_spread(const he_motion_axis *a, size_t n)
{
	double worst = 0;
	for (size_t i = 0; i < n; i++) {
		for (size_t j = i + 1; j < n; j++) {
			double c = fabs(a[i].axis[0] * a[j].axis[0] + a[i].axis[1] * a[j].axis[1] +
			                a[i].axis[2] * a[j].axis[2]);
			worst = fmax(worst, acos(fmin(1, c)) / DEG);
		}
	}
	return worst;
}

START_TEST(test_motion_axes)
{
	he_motion_axis a[200];
	size_t n = 0;
	struct streams s;
	make(&s, 0, 11, 0, SYNTH_ONE_AXIS);
	ck_assert_int_eq(he_motion_axes(s.hand, s.nh, s.eye, s.ne, NULL, 0, 0.1, 5, 1, a, 200, &n),
	                 0);
	ck_assert_uint_eq(n, 200);
	for (size_t k = 0; k < n; k++) {
		ck_assert_double_ge(a[k].angle_deg, 5);
		ck_assert_double_ge(a[k].axis[2], 0);
	}
	ck_assert_double_lt(axes_spread(a, n), 1.0); /* one axis (noise-free) */
	release(&s);
	make(&s, 0, 11, 0, SYNTH_GENERAL);
	ck_assert_int_eq(he_motion_axes(s.hand, s.nh, NULL, 0, NULL, 0, 0.1, 5, 1, a, 200, &n), 0);
	ck_assert_uint_eq(n, 200);
	ck_assert_double_gt(axes_spread(a, n), 45);
	/* a still hand offers none */
	for (size_t k = 0; k < s.nh; k++) {
		memcpy(s.hand[k].q, s.hand[0].q, sizeof(s.hand[0].q));
	}
	ck_assert_int_eq(he_motion_axes(s.hand, s.nh, NULL, 0, NULL, 0, 0.1, 5, 1, a, 200, &n), 0);
	ck_assert_uint_eq(n, 0);
	release(&s);
}
END_TEST

static int file_has(const char *path, const char *needle)
{
	FILE *f = fopen(path, "r");
	if (!f) {
		return 0;
	}
	static char buf[1 << 20];
	size_t n = fread(buf, 1, sizeof(buf) - 1, f);
	fclose(f);
	buf[n] = '\0';
	return strstr(buf, needle) != NULL;
}

START_TEST(test_write_rules)
{
	char root[] = "/tmp/test_report.XXXXXX", dir[256], path[512], err[512], cmd[600];
	ck_assert_ptr_nonnull(mkdtemp(root));
	snprintf(dir, sizeof(dir), "%s/rep", root);
	struct streams s;
	make(&s, 1, 13, 0.02, SYNTH_GENERAL);
	he_result r = truth(&s);
	he_report_input in = {.title = "synthetic <&>",
	                      .hand = s.hand,
	                      .n_hand = s.nh,
	                      .eye = s.eye,
	                      .n_eye = s.ne,
	                      .result = &r};
	ck_assert_int_eq(he_report_check_dir(dir, err, sizeof(err)), 0);
	ck_assert_int_eq(he_report_write(dir, &in, err, sizeof(err)), 0);
	snprintf(path, sizeof(path), "%s/index.html", dir);
	ck_assert(file_has(path, "CALIBRATION OK"));
	ck_assert(file_has(path, "synthetic &lt;&amp;&gt;"));
	ck_assert(!file_has(path, "data-unavailable"));
	/* replaced in place by a failed one, which says so */
	r.status = HE_STATUS_FAILED;
	snprintf(r.reason, sizeof(r.reason), "time offset: the angular speeds do not correlate");
	ck_assert_int_eq(he_report_write(dir, &in, err, sizeof(err)), 0);
	ck_assert(file_has(path, "CALIBRATION FAILED"));
	ck_assert(file_has(path, "the angular speeds do not correlate"));
	ck_assert(file_has(path, "data-unavailable=\"residuals\""));
	snprintf(path, sizeof(path), "%s/result.json", dir);
	ck_assert(file_has(path, "\"status\": \"failed\""));
	/* no temporary directory is left beside it */
	snprintf(cmd, sizeof(cmd), "test -z \"$(ls -A %s | grep -v '^rep$')\"", root);
	ck_assert_int_eq(system(cmd), 0);
	/* a directory with anything else in it is refused and left alone */
	snprintf(path, sizeof(path), "%s/rep/notes.txt", root);
	FILE *f = fopen(path, "w");
	ck_assert_ptr_nonnull(f);
	fclose(f);
	ck_assert_int_eq(he_report_check_dir(dir, err, sizeof(err)), -EEXIST);
	ck_assert_int_eq(he_report_write(dir, &in, err, sizeof(err)), -EEXIST);
	ck_assert_ptr_nonnull(strstr(err, "not a calibration report"));
	ck_assert_int_eq(access(path, F_OK), 0);
	/* a file, a missing parent, malformed poses */
	ck_assert_int_eq(he_report_write(path, &in, err, sizeof(err)), -EEXIST);
	snprintf(path, sizeof(path), "%s/no/such", root);
	ck_assert_int_lt(he_report_write(path, &in, err, sizeof(err)), 0);
	ck_assert_int_eq(he_report_check_dir(path, err, sizeof(err)), -ENOENT);
	snprintf(path, sizeof(path), "%s/nan", root);
	s.eye[3].p[1] = NAN;
	ck_assert_int_eq(he_report_write(path, &in, err, sizeof(err)), -EINVAL);
	ck_assert_int_ne(access(path, F_OK), 0);
	ck_assert_int_eq(he_report_write(path, NULL, err, sizeof(err)), -EINVAL);
	snprintf(cmd, sizeof(cmd), "rm -rf %s", root);
	ck_assert_int_eq(system(cmd), 0);
	release(&s);
}
END_TEST

int main(void)
{
	Suite *s = suite_create("report");
	TCase *tc = tcase_create("report");
	tcase_set_timeout(tc, 60);
	tcase_add_test(tc, test_frame_fits_noise_free);
	tcase_add_test(tc, test_frame_fits_outliers_and_gaps);
	tcase_add_test(tc, test_frame_fits_segments);
	tcase_add_test(tc, test_offset_curve_peak);
	tcase_add_test(tc, test_motion_axes);
	tcase_add_test(tc, test_write_rules);
	suite_add_tcase(s, tc);
	SRunner *sr = srunner_create(s);
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int failed = srunner_ntests_failed(sr);
	srunner_free(sr);
	return failed ? 1 : 0;
}

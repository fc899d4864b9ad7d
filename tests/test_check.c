/*
 * test_check.c: the live consistency check's statistics (daemon/livecheck.h):
 * the F distribution against tabulated quantiles; the window test on
 * synthetic samples drawn from its own model (residual = (I - C^T) delta +
 * noise with a calibration error delta0 drawn from the calibration's sigma):
 * its false-alarm rate stays within the alpha it is given (a binomial bound),
 * also when the per-sample noise is twice what the samples say (the window
 * estimates the scale); a 1 deg turn of X is found; motion about one axis
 * only leaves that direction unobserved (2 dof).
 */
#include <check.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "daemon/livecheck.h"

#define DEG (M_PI / 180.0)
#define TRIALS 4000

/* splitmix64 and Box-Muller: a seeded normal stream. */
static uint64_t rng_state;
static double uniform(void)
{
	uint64_t z = (rng_state += 0x9e3779b97f4a7c15ULL);
	z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
	z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
	z ^= z >> 31;
	return ((double)(z >> 11) + 0.5) / 9007199254740992.0;
}
static double gauss(void)
{
	return sqrt(-2 * log(uniform())) * cos(2 * M_PI * uniform());
}

/* Rotation matrix of rotation vector w (Rodrigues). */
static void expmap(const double w[3], double R[3][3])
{
	double th = sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
	double k[3] = {0, 0, 0};
	if (th > 0) {
		for (int i = 0; i < 3; i++) {
			k[i] = w[i] / th;
		}
	}
	double K[3][3] = {{0, -k[2], k[1]}, {k[2], 0, -k[0]}, {-k[1], k[0], 0}};
	double s = sin(th), c = 1 - cos(th);
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			double K2 = K[i][0] * K[0][j] + K[i][1] * K[1][j] + K[i][2] * K[2][j];
			R[i][j] = (i == j) + s * K[i][j] + c * K2;
		}
	}
}

/*
 * One sample: a camera rotation of rot_deg about a random axis (or about
 * axis, if given), r = (I - C^T) delta + noise, noise ~ N(0, (f sigma)^2 I)
 * while the sample claims sigma.
 */
static void make_sample(double rot_deg, const double *axis, const double delta[3], double sigma,
                        double f, struct chk_sample *s)
{
	double a[3];
	if (axis) {
		memcpy(a, axis, sizeof(a));
	} else {
		for (int i = 0; i < 3; i++) {
			a[i] = gauss();
		}
	}
	double n = sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
	double w[3] = {a[0] / n * rot_deg * DEG, a[1] / n * rot_deg * DEG,
	               a[2] / n * rot_deg * DEG};
	double C[3][3];
	expmap(w, C);
	memset(s, 0, sizeof(*s));
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			s->J[i][j] = (i == j) - C[j][i];
			s->S[i][j] = (i == j) * sigma * sigma;
		}
	}
	for (int i = 0; i < 3; i++) {
		s->r[i] = s->J[i][0] * delta[0] + s->J[i][1] * delta[1] + s->J[i][2] * delta[2] +
		          f * sigma * gauss();
	}
}

START_TEST(f_quantiles)
{
	/* tabulated upper quantiles of F(d1, d2) */
	ck_assert_double_eq_tol(chk_f_quantile(0.05, 1, 10), 4.9646, 1e-3);
	ck_assert_double_eq_tol(chk_f_quantile(0.01, 2, 20), 5.8489, 1e-3);
	ck_assert_double_eq_tol(chk_f_quantile(0.05, 3, 60), 2.7581, 1e-3);
	ck_assert_double_eq_tol(chk_f_quantile(0.001, 3, 30), 7.0545, 2e-3);
	ck_assert_double_eq_tol(chk_f_sf(chk_f_quantile(1e-7, 3, 45), 3, 45), 1e-7, 1e-9);
}
END_TEST

/* False alarms over TRIALS windows at alpha; delta0 from sigma_cal; noise factor f. */
static int false_alarms(double alpha, double f, double sigma_cal_deg)
{
	int alarms = 0;
	struct chk_window w;
	for (int t = 0; t < TRIALS; t++) {
		double d0[3];
		for (int i = 0; i < 3; i++) {
			d0[i] = gauss() * sigma_cal_deg / sqrt(3.0) * DEG;
		}
		chk_window_init(&w, 16);
		for (int k = 0; k < 16; k++) {
			struct chk_sample s;
			make_sample(4 + 4 * uniform(), NULL, d0, 0.1 * DEG, f, &s);
			chk_window_add(&w, &s);
		}
		struct chk_verdict v;
		chk_window_test(&w, sigma_cal_deg, alpha, 8, &v);
		ck_assert_int_eq(v.dof, 3);
		alarms += v.inconsistent;
	}
	return alarms;
}

START_TEST(false_alarm_rate_within_alpha)
{
	rng_state = 11;
	/* alpha 0.01: expected 40 of 4000; a binomial 99.9 % upper bound is 40 + 3.1 * 6.3 */
	int a = false_alarms(0.01, 1.0, 0.1);
	ck_assert_msg(a <= 60, "%d false alarms in %d at alpha 0.01", a, TRIALS);
	/* the samples' sigma twice too small: the window's scale absorbs it */
	int b = false_alarms(0.01, 2.0, 0.1);
	ck_assert_msg(b <= 60, "%d false alarms in %d with the noise twice the claim", b, TRIALS);
	/* a large calibration error, as its sigma says: not an alarm */
	int c = false_alarms(0.01, 1.0, 1.0);
	ck_assert_msg(c <= 60, "%d false alarms in %d with sigma_cal 1 deg", c, TRIALS);
}
END_TEST

START_TEST(slip_is_found)
{
	rng_state = 12;
	struct chk_window w;
	chk_window_init(&w, 16);
	double slip[3] = {0.6 * DEG, -0.8 * DEG, 0}; /* 1 deg */
	for (int k = 0; k < 16; k++) {
		struct chk_sample s;
		make_sample(10, NULL, slip, 0.05 * DEG, 1.0, &s);
		chk_window_add(&w, &s);
	}
	struct chk_verdict v;
	chk_window_test(&w, 0.1, 1e-7, 8, &v);
	ck_assert_msg(v.inconsistent, "statistic %.1f threshold %.1f", v.statistic, v.threshold);
	ck_assert_double_eq_tol(v.delta_deg, 1.0, 5 * v.sigma_deg);
	ck_assert_double_le(v.sigma_deg, 0.3);
}
END_TEST

START_TEST(one_axis_leaves_it_unobserved)
{
	rng_state = 13;
	struct chk_window w;
	chk_window_init(&w, 16);
	double axis[3] = {0, 0, 1}, zero[3] = {0, 0, 0};
	for (int k = 0; k < 16; k++) {
		struct chk_sample s;
		make_sample(8, axis, zero, 0.05 * DEG, 1.0, &s);
		chk_window_add(&w, &s);
	}
	struct chk_verdict v;
	chk_window_test(&w, 0.1, 1e-3, 8, &v);
	ck_assert_int_eq(v.dof, 2);
	ck_assert(!v.inconsistent);
	/* too few samples: no verdict */
	chk_window_init(&w, 16);
	struct chk_sample s;
	make_sample(8, NULL, zero, 0.05 * DEG, 1.0, &s);
	chk_window_add(&w, &s);
	chk_window_test(&w, 0.1, 1e-3, 8, &v);
	ck_assert_int_eq(v.dof, 0);
	ck_assert(!v.inconsistent);
}
END_TEST

static Suite *check_suite(void)
{
	Suite *s = suite_create("check");
	TCase *tc = tcase_create("window");
	tcase_set_timeout(tc, 60);
	tcase_add_test(tc, f_quantiles);
	tcase_add_test(tc, false_alarm_rate_within_alpha);
	tcase_add_test(tc, slip_is_found);
	tcase_add_test(tc, one_axis_leaves_it_unobserved);
	suite_add_tcase(s, tc);
	return s;
}

int main(void)
{
	SRunner *sr = srunner_create(check_suite());
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int nf = srunner_ntests_failed(sr);
	srunner_free(sr);
	return nf == 0 ? EXIT_SUCCESS : EXIT_FAILURE;
}

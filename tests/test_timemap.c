/*
 * test_timemap.c: the tracker-to-monotonic time map against synthetic
 * streams with known offset, drift and delay distributions.
 *
 * Tolerances come from the delay model: with n samples per bucket and
 * exponentially distributed delay of mean mu, the earliest of them is late by
 * mu / n on average (the minimum of n exponentials is exponential with mean
 * mu / n), and the chance it is later than k * mu / n is exp(-k). The fit
 * line passes through two bucket minima, so its error at a point in between
 * stays below the larger of the two: we allow TOL_K * mu / n plus the
 * receive stamp's resolution.
 */
#include <check.h>
#include <errno.h>
#include <math.h>
#include <stdlib.h>

#include "drivers/timemap.h"

#define RATE_HZ 300.0
#define TOL_K 12.0 /* exp(-12) = 6e-6 per bucket: never, over the buckets of a test */
#define STAMP_RES_S 1e-9

/* A uniform in (0, 1] from a fixed-seed LCG. */
static double urand(unsigned *seed)
{
	return (rand_r(seed) + 1.0) / ((double)RAND_MAX + 1.0);
}

static double exp_delay(unsigned *seed, double mean)
{
	return -mean * log(urand(seed));
}

struct stream {
	double t0_tracker;  /* tracker time of the first frame */
	double offset_s;    /* monotonic - tracker at tracker time 0 (without delay) */
	double drift;       /* (1 + drift) monotonic seconds per tracker second */
	double mean_delay;  /* exponential delay mean */
	double spike_p;     /* probability of an extra delay spike */
	double spike_max_s; /* spike magnitude up to this (uniform) */
};

/* The true, delay-free monotonic time of tracker time x. */
static double truth(const struct stream *s, double x)
{
	return s->offset_s + x * (1.0 + s->drift);
}

/* Feeds seconds_ of the stream; returns the largest |map - truth| over the last half. */
static double run(struct tmap *m, const struct stream *s, double seconds, unsigned seed)
{
	int n = (int)(seconds * RATE_HZ);
	double worst = 0.0;

	for (int i = 0; i < n; i++) {
		double x = s->t0_tracker + i / RATE_HZ;
		double d = exp_delay(&seed, s->mean_delay);
		if (urand(&seed) < s->spike_p) {
			d += urand(&seed) * s->spike_max_s;
		}
		int64_t recv = (int64_t)llround((truth(s, x) + d) * 1e9);
		ck_assert_int_ge(tmap_add(m, x, recv), 0);
		if (i > n / 2) {
			int64_t got;
			ck_assert_int_eq(tmap_map(m, x, &got), 0);
			double err = fabs(got / 1e9 - truth(s, x));
			worst = err > worst ? err : worst;
		}
	}
	return worst;
}

START_TEST(exponential_delay_with_drift)
{
	struct stream s = {1000.0, 5000.0, 40e-6, 2e-3, 0.0, 0.0};
	struct tmap *m = tmap_new(NULL);
	double per_bucket = RATE_HZ * TMAP_DEFAULT_BUCKET_S;
	double tol = TOL_K * s.mean_delay / per_bucket + STAMP_RES_S;
	struct tmap_state st;

	ck_assert_ptr_nonnull(m);
	double worst = run(m, &s, 60.0, 7);
	ck_assert_msg(worst < tol, "worst %.9f tol %.9f", worst, tol);
	tmap_get(m, &st);
	ck_assert(st.valid);
	ck_assert_int_eq(st.resets, 0);
	/* drift from two minima about a minute apart, each within tol */
	ck_assert_double_eq_tol(st.drift_ppm, 40.0, 2 * tol / 30.0 * 1e6);
	ck_assert_double_eq_tol(st.offset_s, s.offset_s, 2 * tol);
	tmap_free(m);
}
END_TEST

/* 10 % of the samples delayed by up to 200 ms: a mean fit would be off by 10 ms. */
START_TEST(delay_spikes_do_not_move_the_map)
{
	struct stream s = {200.0, -77.5, -25e-6, 1e-3, 0.10, 0.2};
	struct tmap *m = tmap_new(NULL);
	/* 90 % of the samples in a bucket are spike-free */
	double tol = TOL_K * s.mean_delay / (0.9 * RATE_HZ * TMAP_DEFAULT_BUCKET_S) + STAMP_RES_S;

	double worst = run(m, &s, 60.0, 11);
	ck_assert_msg(worst < tol, "worst %.9f tol %.9f", worst, tol);
	tmap_free(m);
}
END_TEST

/* A burst: every sample of 3 s late by 0.5 s (a congested switch) is absorbed. */
START_TEST(congestion_burst)
{
	struct tmap *m = tmap_new(NULL);
	unsigned seed = 3;
	double tol = TOL_K * 1e-3 / RATE_HZ + STAMP_RES_S;
	double worst = 0;

	for (int i = 0; i < 30 * RATE_HZ; i++) {
		double x = i / RATE_HZ;
		double d = exp_delay(&seed, 1e-3) + (x > 10 && x < 13 ? 0.5 : 0.0);
		ck_assert_int_eq(tmap_add(m, x, (int64_t)llround((x + 3.0 + d) * 1e9)), 0);
		int64_t got;
		tmap_map(m, x, &got);
		if (x > 5) {
			worst = fmax(worst, fabs(got / 1e9 - (x + 3.0)));
		}
	}
	ck_assert_msg(worst < tol, "worst %.9f", worst);
	tmap_free(m);
}
END_TEST

START_TEST(clock_step_and_backwards_reset)
{
	struct tmap *m = tmap_new(NULL);
	struct tmap_state st;
	int64_t got;

	ck_assert_int_eq(tmap_map(m, 1.0, &got), -EAGAIN);
	for (int i = 0; i < 600; i++) {
		ck_assert_int_eq(tmap_add(m, i / RATE_HZ, (int64_t)(i / RATE_HZ * 1e9) + 1000000),
		                 0);
	}
	/* the tracker clock jumps 10 s ahead: samples arrive "10 s early" */
	ck_assert_int_eq(tmap_add(m, 12.0, (int64_t)(2.0 * 1e9)), 1);
	ck_assert_int_eq(tmap_map(m, 12.0, &got), 0);
	ck_assert_int_eq(got, (int64_t)(2.0 * 1e9));
	/* a stamp 10 ms behind the latest is ignored, not a reset */
	ck_assert_int_eq(tmap_add(m, 11.99, (int64_t)(2.01 * 1e9)), 0);
	ck_assert_int_eq(tmap_map(m, 12.0, &got), 0);
	ck_assert_int_eq(got, (int64_t)(2.0 * 1e9));
	/* backwards (device restarted its counter) */
	ck_assert_int_eq(tmap_add(m, 1.0, (int64_t)(2.1 * 1e9)), 1);
	tmap_get(m, &st);
	ck_assert_int_eq(st.resets, 2);
	ck_assert_int_eq(tmap_add(m, NAN, 0), -EINVAL);
	tmap_reset(m);
	ck_assert_int_eq(tmap_map(m, 1.0, &got), -EAGAIN);
	tmap_free(m);
	tmap_free(NULL);
	struct tmap_config bad = {1.0, 1, 0.1};
	ck_assert_ptr_null(tmap_new(&bad));
}
END_TEST

START_TEST(midnight_unwrap)
{
	struct tmap_unwrap u;
	struct tmap *m = tmap_new(NULL);
	unsigned seed = 5;
	double tol = TOL_K * 1e-3 / RATE_HZ + STAMP_RES_S, worst = 0;

	tmap_unwrap_init(&u);
	ck_assert_double_eq(tmap_unwrap(&u, 86399.5), 86399.5);
	ck_assert_double_eq(tmap_unwrap(&u, 86399.9), 86399.9);
	ck_assert_double_eq_tol(tmap_unwrap(&u, 0.2), 86400.2, 1e-9);
	ck_assert_double_eq_tol(tmap_unwrap(&u, 86399.95), 86399.95, 1e-9); /* late one */
	ck_assert_double_eq_tol(tmap_unwrap(&u, 0.3), 86400.3, 1e-9);

	/* a stream across midnight maps without a reset */
	tmap_unwrap_init(&u);
	for (int i = 0; i < 20 * RATE_HZ; i++) {
		double day = fmod(86390.0 + i / RATE_HZ, 86400.0);
		double x = tmap_unwrap(&u, day);
		double t = 100.0 + i / RATE_HZ;
		ck_assert_int_eq(tmap_add(m, x, llround((t + exp_delay(&seed, 1e-3)) * 1e9)), 0);
		int64_t got;
		tmap_map(m, x, &got);
		if (i > 2 * RATE_HZ) {
			worst = fmax(worst, fabs(got / 1e9 - t));
		}
	}
	ck_assert_msg(worst < tol, "worst %.9f", worst);
	tmap_free(m);
}
END_TEST

int main(void)
{
	Suite *s = suite_create("timemap");
	TCase *tc = tcase_create("timemap");
	int nf;

	tcase_add_test(tc, exponential_delay_with_drift);
	tcase_add_test(tc, delay_spikes_do_not_move_the_map);
	tcase_add_test(tc, congestion_burst);
	tcase_add_test(tc, clock_step_and_backwards_reset);
	tcase_add_test(tc, midnight_unwrap);
	suite_add_tcase(s, tc);
	SRunner *sr = srunner_create(s);
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	nf = srunner_ntests_failed(sr);
	srunner_free(sr);
	return nf == 0 ? 0 : 1;
}

/*
 * test_check.c: the live consistency check's statistics (daemon/livecheck.h):
 * the F distribution against tabulated quantiles; the window test on
 * synthetic samples drawn from its own model (residual = (I - C^T) delta +
 * noise with a calibration error delta0 drawn from the calibration's sigma):
 * its false-alarm rate stays within the alpha it is given (a binomial bound),
 * also when the per-sample noise is twice what the samples say (the window
 * estimates the scale); a 1 deg turn of X is found; motion about one axis
 * only leaves that direction unobserved (2 dof). With the translation
 * direction's rows (chk_fill_sample): r = J delta for a slipped measurement,
 * the false-alarm rate within alpha, and the direction about the motion's
 * axis observed through the translation. The tracker poses' local fit
 * (chk_smooth_pair): exact on quadratic motion, its variance factors.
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

/* R v (3x3). */
static void rv(const double R[3][3], const double v[3], double out[3])
{
	for (int i = 0; i < 3; i++) {
		out[i] = R[i][0] * v[0] + R[i][1] * v[1] + R[i][2] * v[2];
	}
}

/* Two unit vectors orthogonal to unit t and to each other (rows of b). */
static void basis(const double t[3], double b[2][3])
{
	double any[3] = {fabs(t[0]) < 0.9, fabs(t[0]) < 0.9 ? 0 : 1, 0};
	double c[3] = {t[1] * any[2] - t[2] * any[1], t[2] * any[0] - t[0] * any[2],
	               t[0] * any[1] - t[1] * any[0]};
	double n = sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
	for (int i = 0; i < 3; i++) {
		b[0][i] = c[i] / n;
	}
	b[1][0] = t[1] * b[0][2] - t[2] * b[0][1];
	b[1][1] = t[2] * b[0][0] - t[0] * b[0][2];
	b[1][2] = t[0] * b[0][1] - t[1] * b[0][0];
}

/*
 * A measurement of the pair the job predicts, X turned by delta since: the
 * camera's rotation exp(-delta) C_pred exp(delta) and its translation
 * direction exp(-delta) t_pred (docs/check.md), each with sigma per axis
 * (rotation: rs, direction: ts) of noise added and claimed.
 */
static void measure_slipped(const struct chk_job *job, const double delta[3], double rs, double ts,
                            he_check_measure *m)
{
	double nd[3] = {-delta[0], -delta[1], -delta[2]}, D[3][3], Dm[3][3], T[3][3], C[3][3];
	expmap(delta, D);
	expmap(nd, Dm);
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			T[i][j] = job->C_pred[i][0] * D[0][j] + job->C_pred[i][1] * D[1][j] +
			          job->C_pred[i][2] * D[2][j];
		}
	}
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			C[i][j] = Dm[i][0] * T[0][j] + Dm[i][1] * T[1][j] + Dm[i][2] * T[2][j];
		}
	}
	double w[3] = {rs * gauss(), rs * gauss(), rs * gauss()}, E[3][3];
	expmap(w, E);
	memset(m, 0, sizeof(*m));
	for (int i = 0; i < 3; i++) { /* R_ba = exp(w) C^T */
		for (int j = 0; j < 3; j++) {
			m->R_ba[i][j] = E[i][0] * C[j][0] + E[i][1] * C[j][1] + E[i][2] * C[j][2];
		}
	}
	double t[3], b[2][3];
	rv(Dm, job->t_pred, t);
	basis(t, b);
	double u0 = ts * gauss(), u1 = ts * gauss(), n = 0;
	for (int i = 0; i < 3; i++) {
		m->t_ba[i] = t[i] + u0 * b[0][i] + u1 * b[1][i];
		n += m->t_ba[i] * m->t_ba[i];
	}
	for (int i = 0; i < 3; i++) {
		m->t_ba[i] /= sqrt(n);
	}
	basis(m->t_ba, m->t_basis);
	for (int i = 0; i < 5; i++) {
		m->cov5[i][i] = i < 3 ? rs * rs : ts * ts;
		if (i < 3) {
			m->cov[i][i] = rs * rs;
		}
	}
}

/* A job: the camera turning by rot_deg about axis (or a random one), moving along dir (or random).
 */
static void make_job(double rot_deg, const double *axis, const double *dir, struct chk_job *job)
{
	double a[3], d[3];
	for (int i = 0; i < 3; i++) {
		a[i] = axis ? axis[i] : gauss();
		d[i] = dir ? dir[i] : gauss();
	}
	double na = sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
	double nd = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
	double w[3] = {a[0] / na * rot_deg * DEG, a[1] / na * rot_deg * DEG,
	               a[2] / na * rot_deg * DEG};
	memset(job, 0, sizeof(*job));
	expmap(w, job->C_pred);
	for (int i = 0; i < 3; i++) {
		job->t_pred[i] = d[i] / nd;
	}
	job->t_measured = 1;
}

START_TEST(translation_rows)
{
	rng_state = 14;
	/* the rows' Jacobian: a noiseless slipped measurement gives r = J delta (to 2nd order) */
	for (int k = 0; k < 50; k++) {
		struct chk_job job;
		make_job(3 + 10 * uniform(), NULL, NULL, &job);
		double delta[3] = {gauss() * DEG, gauss() * DEG, gauss() * DEG};
		double dn = sqrt(delta[0] * delta[0] + delta[1] * delta[1] + delta[2] * delta[2]);
		he_check_measure m;
		measure_slipped(&job, delta, 0, 0, &m);
		for (int i = 0; i < 5; i++) {
			m.cov5[i][i] = 1e-6;
		}
		struct chk_sample s;
		ck_assert_int_eq(chk_fill_sample(&job, &m, &s), 0);
		ck_assert_int_eq(s.rows, 5);
		for (int i = 0; i < 5; i++) {
			double Jd =
			    s.J[i][0] * delta[0] + s.J[i][1] * delta[1] + s.J[i][2] * delta[2];
			ck_assert_msg(fabs(s.r[i] - Jd) < 0.05 * dn, "row %d: r %.3g, J delta %.3g",
			              i, s.r[i], Jd);
		}
	}
	/* a direction 40 deg from the prediction: another decomposition, measure again */
	struct chk_job job;
	double ax[3] = {0, 0, 1}, dir[3] = {1, 0, 0}, zero[3] = {0, 0, 0};
	make_job(5, ax, dir, &job);
	he_check_measure m;
	measure_slipped(&job, zero, 0.001, 0.001, &m);
	struct chk_sample s;
	double c40 = cos(40 * DEG), s40 = sin(40 * DEG);
	double tb[3] = {c40, s40, 0};
	memcpy(m.t_ba, tb, sizeof(tb));
	ck_assert_int_eq(chk_fill_sample(&job, &m, &s), 1);
	/* a direction the images leave undetermined: rotation rows only */
	measure_slipped(&job, zero, 0.001, 1.0, &m);
	memcpy(m.t_ba, job.t_pred, sizeof(m.t_ba));
	ck_assert_int_eq(chk_fill_sample(&job, &m, &s), 0);
	ck_assert_int_eq(s.rows, 3);
	/* not to be tested: rows 3 */
	measure_slipped(&job, zero, 0.001, 0.001, &m);
	job.t_measured = 0;
	ck_assert_int_eq(chk_fill_sample(&job, &m, &s), 0);
	ck_assert_int_eq(s.rows, 3);
}
END_TEST

/* Windows of 16 samples with translation rows; alarms at alpha over TRIALS. */
static int false_alarms_5(double alpha, double f)
{
	int alarms = 0;
	for (int t = 0; t < TRIALS; t++) {
		struct chk_window w;
		chk_window_init(&w, 16);
		for (int k = 0; k < 16; k++) {
			struct chk_job job;
			make_job(4 + 4 * uniform(), NULL, NULL, &job);
			double zero[3] = {0, 0, 0};
			he_check_measure m;
			measure_slipped(&job, zero, 0.1 * DEG * f, 1.0 * DEG * f, &m);
			for (int i = 0; i < 5; i++) { /* the claim */
				m.cov5[i][i] = pow(i < 3 ? 0.1 * DEG : 1.0 * DEG, 2);
			}
			struct chk_sample s;
			ck_assert_int_eq(chk_fill_sample(&job, &m, &s), 0);
			chk_window_add(&w, &s);
		}
		struct chk_verdict v;
		chk_window_test(&w, 0.0, alpha, 8, &v);
		alarms += v.inconsistent;
	}
	return alarms;
}

START_TEST(translation_rows_window)
{
	rng_state = 15;
	/* false alarms within alpha, also with the noise twice the claim (as above) */
	int a = false_alarms_5(0.01, 1.0), b = false_alarms_5(0.01, 2.0);
	ck_assert_msg(a <= 60 && b <= 60, "%d, %d false alarms in %d at alpha 0.01", a, b, TRIALS);
	/* motion about z only: the rotation rows leave z unobserved, the direction (x) not */
	double ax[3] = {0, 0, 1}, dir[3] = {1, 0, 0}, slip[3] = {0, 0, 1.0 * DEG};
	struct chk_window w3, w5;
	chk_window_init(&w3, 16);
	chk_window_init(&w5, 16);
	for (int k = 0; k < 16; k++) {
		struct chk_job job;
		make_job(6, ax, dir, &job);
		he_check_measure m;
		measure_slipped(&job, slip, 0.05 * DEG, 0.3 * DEG, &m);
		struct chk_sample s;
		ck_assert_int_eq(chk_fill_sample(&job, &m, &s), 0);
		chk_window_add(&w5, &s);
		s.rows = 3;
		chk_window_add(&w3, &s);
	}
	struct chk_verdict v3, v5;
	chk_window_test(&w3, 0.1, 1e-7, 8, &v3);
	chk_window_test(&w5, 0.1, 1e-7, 8, &v5);
	ck_assert_int_eq(v3.dof, 2);
	ck_assert(!v3.inconsistent);
	ck_assert_int_eq(v5.dof, 3);
	ck_assert_msg(v5.inconsistent, "statistic %.1f threshold %.1f", v5.statistic, v5.threshold);
	ck_assert_double_eq_tol(v5.delta_deg, 1.0, 5 * v5.sigma_deg);
}
END_TEST

/*
 * chk_smooth_pair: a pose stream at 60 Hz turning about a fixed axis with
 * constant angular acceleration and moving with constant acceleration is
 * quadratic in its fit's coordinates, so the fit returns it exactly; with
 * white noise on every sample the fitted difference's and end's variances
 * are the sample variance times the factors it reports, and those are far
 * below two interpolated poses' 2; too few samples, a gap or a span the
 * samples do not cover give -1.
 */
#define SM_HZ 60.0
#define SM_N 40
static void sm_stream(he_pose *p, double phase, double sig_rot, double sig_pos)
{
	const double ax[3] = {0.36, -0.48, 0.8}; /* unit */
	for (int i = 0; i < SM_N; i++) {
		double t = (i + phase) / SM_HZ;
		double th = 1.1 * t + 0.9 * t * t; /* rad */
		double h = 0.5 * th;
		double q[4] = {cos(h), sin(h) * ax[0], sin(h) * ax[1], sin(h) * ax[2]};
		double e[3] = {gauss() * sig_rot, gauss() * sig_rot, gauss() * sig_rot};
		double en = sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
		double f = en > 0 ? sin(0.5 * en) / en : 0.5;
		double n[4] = {cos(0.5 * en), f * e[0], f * e[1], f * e[2]};
		/* q n (noise in the body frame) */
		p[i].q[0] = q[0] * n[0] - q[1] * n[1] - q[2] * n[2] - q[3] * n[3];
		p[i].q[1] = q[0] * n[1] + q[1] * n[0] + q[2] * n[3] - q[3] * n[2];
		p[i].q[2] = q[0] * n[2] - q[1] * n[3] + q[2] * n[0] + q[3] * n[1];
		p[i].q[3] = q[0] * n[3] + q[1] * n[2] - q[2] * n[1] + q[3] * n[0];
		p[i].t = t;
		p[i].p[0] = 0.1 + 0.02 * t + 0.3 * t * t + gauss() * sig_pos;
		p[i].p[1] = -0.05 * t + gauss() * sig_pos;
		p[i].p[2] = 1.2 - 0.1 * t * t + gauss() * sig_pos;
	}
}

START_TEST(smooth_pair)
{
	he_pose p[SM_N], a, b;
	double vr, ve, ta = 0.3, tb = 0.3 + 1 / 15.0, h = tb - ta;
	rng_state = 11;
	sm_stream(p, 0.37, 0, 0);
	ck_assert_int_eq(chk_smooth_pair(p, SM_N, ta, tb, h, 0.1, &a, &b, &vr, &ve), 0);
	double tht = 1.1 * tb + 0.9 * tb * tb;
	ck_assert_double_eq_tol(b.q[0] < 0 ? -b.q[0] : b.q[0], cos(0.5 * tht), 1e-9);
	ck_assert_double_eq_tol(b.p[0], 0.1 + 0.02 * tb + 0.3 * tb * tb, 1e-12);
	ck_assert_double_eq_tol(a.p[2], 1.2 - 0.1 * ta * ta, 1e-12);
	ck_assert_msg(vr > 0.05 && vr < 0.3 && ve > 0.05 && ve < 0.5, "factors %.3f %.3f", vr, ve);

	/* noise: the empirical variances against the factors */
	const double sp = 1e-4;
	double s_rel = 0, s_end = 0, vr_sum = 0, ve_sum = 0;
	const int trials = 3000;
	for (int k = 0; k < trials; k++) {
		sm_stream(p, uniform(), 0.001, sp);
		ck_assert_int_eq(chk_smooth_pair(p, SM_N, ta, tb, h, 0.1, &a, &b, &vr, &ve), 0);
		double d = (b.p[1] - a.p[1]) - (-0.05 * (tb - ta));
		double e = b.p[1] - (-0.05 * tb);
		s_rel += d * d;
		s_end += e * e;
		vr_sum += vr;
		ve_sum += ve;
	}
	double r1 = s_rel / (sp * sp * vr_sum), r2 = s_end / (sp * sp * ve_sum);
	ck_assert_msg(fabs(r1 - 1) < 0.1 && fabs(r2 - 1) < 0.1, "variance ratios %.3f %.3f", r1,
	              r2);

	/* refusals (the same span over CHK_SMOOTH_MIN samples is fitted) */
	sm_stream(p, 0.5, 0, 0);
	ck_assert_int_eq(
	    chk_smooth_pair(p, CHK_SMOOTH_MIN, 0.01, 0.06, 0.04, 0.1, &a, &b, &vr, &ve), 0);
	ck_assert_int_eq(
	    chk_smooth_pair(p, CHK_SMOOTH_MIN - 1, 0.01, 0.06, 0.04, 0.1, &a, &b, &vr, &ve), -1);
	ck_assert_int_eq(chk_smooth_pair(p, SM_N, 0.0, h, h, 0.1, &a, &b, &vr, &ve), -1);
	ck_assert_int_eq(chk_smooth_pair(p, SM_N, ta, tb, h, 0.01, &a, &b, &vr, &ve), -1);
	ck_assert_int_eq(chk_smooth_pair(p, SM_N, 0.55, 0.7, h, 0.1, &a, &b, &vr, &ve), -1);
	ck_assert_int_eq(chk_smooth_pair(p, SM_N, ta, tb, 0, 0.1, &a, &b, &vr, &ve), -1);
	ck_assert_int_eq(chk_smooth_pair(p, SM_N, tb, ta, h, 0.1, &a, &b, &vr, &ve), -1);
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
	tcase_add_test(tc, translation_rows);
	tcase_add_test(tc, translation_rows_window);
	tcase_add_test(tc, smooth_pair);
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

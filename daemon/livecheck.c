/*
 * livecheck.c: the live consistency check (livecheck.h): the window's F test and
 * the low-priority measurement thread.
 */
#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

#include "daemon/livecheck.h"
#include "daemon/turns.h"
#include "drivers/imgconv.h"

#define CHK_DEG (180.0 / M_PI)
/*
 * A direction of delta counts as observed when the window's motion alone
 * determines it to better than this (1/sqrt of the information's
 * eigenvalue): a slip along an unobserved direction (the motion's own axis,
 * J's null space) cannot show, and its noise must not enter the test.
 */
#define CHK_OBSERVED_SIGMA_RAD (10.0 * M_PI / 180.0)
#define CHK_JACOBI_SWEEPS 30
#define CHK_BETA_ITERS 300
#define CHK_BETA_EPS 1e-15
#define CHK_QUANTILE_ITERS 200

/* ------------------------------------------------------------ statistics */

void chk_window_init(struct chk_window *w, int cap)
{
	memset(w, 0, sizeof(*w));
	w->cap = cap < 4 ? 4 : cap > CHK_WINDOW_MAX ? CHK_WINDOW_MAX : cap;
}

void chk_window_add(struct chk_window *w, const struct chk_sample *s)
{
	w->s[w->next] = *s;
	w->next = (w->next + 1) % w->cap;
	if (w->n < w->cap) {
		w->n++;
	}
}

/* Inverse of a symmetric positive 3x3 matrix; 0, or -1 if singular. */
static int chk_inv3(const double a[3][3], double r[3][3])
{
	double c00 = a[1][1] * a[2][2] - a[1][2] * a[2][1];
	double c01 = a[1][2] * a[2][0] - a[1][0] * a[2][2];
	double c02 = a[1][0] * a[2][1] - a[1][1] * a[2][0];
	double det = a[0][0] * c00 + a[0][1] * c01 + a[0][2] * c02;
	if (!(fabs(det) > 1e-300) || !isfinite(det)) {
		return -1;
	}
	r[0][0] = c00 / det;
	r[1][0] = c01 / det;
	r[2][0] = c02 / det;
	r[0][1] = (a[0][2] * a[2][1] - a[0][1] * a[2][2]) / det;
	r[1][1] = (a[0][0] * a[2][2] - a[0][2] * a[2][0]) / det;
	r[2][1] = (a[0][1] * a[2][0] - a[0][0] * a[2][1]) / det;
	r[0][2] = (a[0][1] * a[1][2] - a[0][2] * a[1][1]) / det;
	r[1][2] = (a[0][2] * a[1][0] - a[0][0] * a[1][2]) / det;
	r[2][2] = (a[0][0] * a[1][1] - a[0][1] * a[1][0]) / det;
	return 0;
}

/* Eigen-decomposition of a symmetric 3x3 (Jacobi): a = V diag(l) V^T, V's columns. */
static void chk_eig3(const double a_in[3][3], double l[3], double V[3][3])
{
	double a[3][3];
	memcpy(a, a_in, sizeof(a));
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			V[i][j] = i == j;
		}
	}
	for (int sweep = 0; sweep < CHK_JACOBI_SWEEPS; sweep++) {
		double off = fabs(a[0][1]) + fabs(a[0][2]) + fabs(a[1][2]);
		if (off < 1e-300) {
			break;
		}
		for (int p = 0; p < 2; p++) {
			for (int q = p + 1; q < 3; q++) {
				if (fabs(a[p][q]) < 1e-300) {
					continue;
				}
				double th = (a[q][q] - a[p][p]) / (2 * a[p][q]);
				double t = (th >= 0 ? 1 : -1) / (fabs(th) + sqrt(th * th + 1));
				double c = 1 / sqrt(t * t + 1), s = t * c;
				for (int k = 0; k < 3; k++) { /* a = a G */
					double akp = a[k][p], akq = a[k][q];
					a[k][p] = c * akp - s * akq;
					a[k][q] = s * akp + c * akq;
				}
				for (int k = 0; k < 3; k++) { /* a = G^T a */
					double apk = a[p][k], aqk = a[q][k];
					a[p][k] = c * apk - s * aqk;
					a[q][k] = s * apk + c * aqk;
				}
				for (int k = 0; k < 3; k++) {
					double vkp = V[k][p], vkq = V[k][q];
					V[k][p] = c * vkp - s * vkq;
					V[k][q] = s * vkp + c * vkq;
				}
			}
		}
	}
	for (int i = 0; i < 3; i++) {
		l[i] = a[i][i];
	}
}

/* Continued fraction of the incomplete beta function (Numerical Recipes' betacf). */
static double chk_betacf(double a, double b, double x)
{
	double qab = a + b, qap = a + 1, qam = a - 1, c = 1, d = 1 - qab * x / qap;
	d = fabs(d) < 1e-300 ? 1e-300 : d;
	d = 1 / d;
	double h = d;
	for (int m = 1; m <= CHK_BETA_ITERS; m++) {
		int m2 = 2 * m;
		double aa = m * (b - m) * x / ((qam + m2) * (a + m2));
		d = 1 + aa * d;
		d = fabs(d) < 1e-300 ? 1e-300 : d;
		c = 1 + aa / c;
		c = fabs(c) < 1e-300 ? 1e-300 : c;
		d = 1 / d;
		h *= d * c;
		aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
		d = 1 + aa * d;
		d = fabs(d) < 1e-300 ? 1e-300 : d;
		c = 1 + aa / c;
		c = fabs(c) < 1e-300 ? 1e-300 : c;
		d = 1 / d;
		double del = d * c;
		h *= del;
		if (fabs(del - 1) < CHK_BETA_EPS) {
			break;
		}
	}
	return h;
}

/* The regularised incomplete beta function I_x(a, b). */
static double chk_ibeta(double a, double b, double x)
{
	if (x <= 0) {
		return 0;
	}
	if (x >= 1) {
		return 1;
	}
	double lbt = lgamma(a + b) - lgamma(a) - lgamma(b) + a * log(x) + b * log1p(-x);
	if (x < (a + 1) / (a + b + 2)) {
		return exp(lbt) * chk_betacf(a, b, x) / a;
	}
	return 1 - exp(lbt) * chk_betacf(b, a, 1 - x) / b;
}

double chk_f_sf(double x, int d1, int d2)
{
	if (!(x > 0)) {
		return 1;
	}
	return chk_ibeta(0.5 * d2, 0.5 * d1, d2 / (d2 + d1 * x));
}

double chk_f_quantile(double alpha, int d1, int d2)
{
	double lo = 0, hi = 1;
	while (chk_f_sf(hi, d1, d2) > alpha && hi < 1e12) {
		hi *= 2;
	}
	for (int i = 0; i < CHK_QUANTILE_ITERS && hi - lo > 1e-9 * hi; i++) {
		double mid = 0.5 * (lo + hi);
		if (chk_f_sf(mid, d1, d2) > alpha) {
			lo = mid;
		} else {
			hi = mid;
		}
	}
	return 0.5 * (lo + hi);
}

/* The sample's rows (rows 0: 3). */
static int chk_rows(const struct chk_sample *s)
{
	return s->rows == 5 ? 5 : 3;
}

/* A sample whitened: L^-1 r and L^-1 J with S = L L^T; n its rows (-1: S singular). */
struct chk_white {
	int n;
	double r[CHK_ROWS], J[CHK_ROWS][3];
};

/* Whitens s by the Cholesky factor of its covariance into *o; o->n. */
static int chk_whiten(const struct chk_sample *s, struct chk_white *o)
{
	double(*Jw)[3] = o->J, *rw = o->r;
	int n = chk_rows(s);
	double L[CHK_ROWS][CHK_ROWS] = {{0}};
	for (int i = 0; i < n; i++) {
		for (int j = 0; j <= i; j++) {
			double v = 0.5 * (s->S[i][j] + s->S[j][i]);
			for (int k = 0; k < j; k++) {
				v -= L[i][k] * L[j][k];
			}
			if (i == j) {
				if (!(v > 1e-300) || !isfinite(v)) {
					return o->n = -1;
				}
				L[i][i] = sqrt(v);
			} else {
				L[i][j] = v / L[j][j];
			}
		}
	}
	for (int i = 0; i < n; i++) { /* forward substitution, r and J's columns */
		double v = s->r[i], a[3] = {s->J[i][0], s->J[i][1], s->J[i][2]};
		for (int k = 0; k < i; k++) {
			v -= L[i][k] * rw[k];
			for (int c = 0; c < 3; c++) {
				a[c] -= L[i][k] * Jw[k][c];
			}
		}
		rw[i] = v / L[i][i];
		for (int c = 0; c < 3; c++) {
			Jw[i][c] = a[c] / L[i][i];
		}
	}
	return o->n = n;
}

/* Adds J^T W J to F and J^T W r to g for one whitened sample. */
static void chk_accumulate(const struct chk_white *s, double F[3][3], double g[3])
{
	for (int k = 0; k < s->n; k++) {
		for (int i = 0; i < 3; i++) {
			for (int j = 0; j < 3; j++) {
				F[i][j] += s->J[k][i] * s->J[k][j];
			}
			g[i] += s->J[k][i] * s->r[k];
		}
	}
}

/* Whitened squared residual of a whitened sample at delta (0 if S was singular). */
static double chk_rss1(const struct chk_white *s, const double delta[3])
{
	double ss = 0;
	for (int k = 0; k < s->n; k++) {
		double e =
		    s->r[k] - s->J[k][0] * delta[0] - s->J[k][1] * delta[1] - s->J[k][2] * delta[2];
		ss += e * e;
	}
	return ss;
}

void chk_window_test(const struct chk_window *w, double sigma_cal_deg, double alpha,
                     int min_samples, struct chk_verdict *ret)
{
	struct chk_verdict v;
	double F[3][3] = {{0}}, g[3] = {0}, l[3], V[3][3];
	memset(&v, 0, sizeof(v));
	v.samples = w->n;
	v.scale = 1;
	int rows = 0;
	struct chk_white wh[CHK_WINDOW_MAX]; /* once, for the estimate and its residuals */
	for (int i = 0; i < w->n; i++) {
		if (chk_whiten(&w->s[i], &wh[i]) < 0) {
			v.samples--;
		} else {
			rows += wh[i].n;
			chk_accumulate(&wh[i], F, g);
		}
	}
	if (v.samples < min_samples || v.samples < 2) {
		*ret = v;
		return;
	}
	chk_eig3(F, l, V);
	/* delta over the observed directions: y_k = (v_k . g) / l_k */
	double y[3] = {0}, lam[3] = {0}, Vo[3][3] = {{0}};
	int k = 0;
	for (int i = 0; i < 3; i++) {
		if (l[i] > 1.0 / (CHK_OBSERVED_SIGMA_RAD * CHK_OBSERVED_SIGMA_RAD)) {
			double vg = V[0][i] * g[0] + V[1][i] * g[1] + V[2][i] * g[2];
			y[k] = vg / l[i];
			lam[k] = l[i];
			for (int j = 0; j < 3; j++) {
				Vo[j][k] = V[j][i];
			}
			k++;
		}
	}
	v.dof = k;
	if (k == 0) {
		*ret = v;
		return;
	}
	for (int j = 0; j < 3; j++) {
		v.delta[j] = Vo[j][0] * y[0] + Vo[j][1] * y[1] + Vo[j][2] * y[2];
	}
	double rss = 0;
	for (int i = 0; i < w->n; i++) {
		rss += chk_rss1(&wh[i], v.delta);
	}
	int nu = rows - k;
	double s2 = rss / nu;
	v.scale = sqrt(s2);
	/* covariance of y: s^2 diag(1/lam) + Vo^T Sigma_cal Vo, Sigma_cal = (sigma^2/3) I */
	double sc = sigma_cal_deg / CHK_DEG, cal = sc * sc / 3.0;
	double C[3][3] = {{0}}, Ci[3][3];
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			C[i][j] = i < k && j < k ? (i == j ? s2 / lam[i] + cal : 0) : (i == j);
		}
	}
	/* Vo orthonormal: Vo^T (cal I) Vo = cal I on the observed block */
	chk_inv3(C, Ci);
	double T = 0, tr = 0;
	for (int i = 0; i < k; i++) {
		tr += C[i][i];
		for (int j = 0; j < k; j++) {
			T += y[i] * Ci[i][j] * y[j];
		}
	}
	v.delta_deg =
	    sqrt(v.delta[0] * v.delta[0] + v.delta[1] * v.delta[1] + v.delta[2] * v.delta[2]) *
	    CHK_DEG;
	v.sigma_deg = sqrt(tr) * CHK_DEG;
	v.statistic = T;
	v.threshold = k * chk_f_quantile(alpha, k, nu);
	v.inconsistent = T > v.threshold;
	*ret = v;
}

/* -------------------------------------------------------------- thread */

struct chk {
	pthread_t thread;
	int started;
	pthread_mutex_t lock;
	struct turns *turns; /* taken first while measuring (chk_set_turns), or NULL */
	pthread_cond_t cond;
	int pending, running, done, failed;
	atomic_int stop;
	he_check *hc;
	struct imgconv_jpeg *jpeg;
	size_t max_bytes;
	uint8_t *rec[2];  /* copies of the two ring records */
	uint8_t *gray[2]; /* their pixels (decoded if JPEG) */
	struct chk_job job;
	struct chk_sample out;
	char why[160];
	atomic_llong cpu_ns;
};

/* The gray pixels of record i (decoded into c->gray[i] if JPEG), or NULL. */
static const uint8_t *chk_pixels(struct chk *c, int i)
{
	const struct pair_frame *f = (const struct pair_frame *)c->rec[i];
	if (f->format == PAIR_GRAY) {
		return pair_frame_pixels(f);
	}
	if (f->format != PAIR_JPEG || f->scale < 1 ||
	    (size_t)f->width * (size_t)f->height > c->max_bytes) {
		return NULL;
	}
	int rc = imgconv_jpeg_gray(c->jpeg, pair_frame_pixels(f), f->payload_len, c->gray[i],
	                           f->width * f->scale, f->height * f->scale, f->width, f->scale);
	return rc < 0 ? NULL : c->gray[i];
}

/* r = log(C_pred^T C_meas) as a rotation vector. */
static void chk_log_residual(const double Cp[3][3], const double Rba[3][3], double r[3])
{
	double M[3][3]; /* C_pred^T C_meas, C_meas = R_ba^T */
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			M[i][j] =
			    Cp[0][i] * Rba[j][0] + Cp[1][i] * Rba[j][1] + Cp[2][i] * Rba[j][2];
		}
	}
	double cth = 0.5 * (M[0][0] + M[1][1] + M[2][2] - 1);
	cth = cth > 1 ? 1 : cth < -1 ? -1 : cth;
	double th = acos(cth), s = sin(th);
	double f = th < 1e-9 ? 0.5 : th / (2 * s);
	r[0] = f * (M[2][1] - M[1][2]);
	r[1] = f * (M[0][2] - M[2][0]);
	r[2] = f * (M[1][0] - M[0][1]);
}

double chk_t_var(double pos_sigma, double rot_sigma, double lever, double cal, double len,
                 double vf_rel, double vf_end)
{
	double p = pos_sigma, h = rot_sigma;
	return (vf_rel * (p * p + h * h * lever * lever) + cal * cal) / (len * len) +
	       vf_end * h * h;
}

/* ------------------------------------------------------------ pose smoothing */

/* a b (Hamilton, [w x y z]); conj: a^-1 b when ca. */
static void chk_qmul(const double a[4], int ca, const double b[4], double r[4])
{
	double s = ca ? -1 : 1;
	double aw = a[0], ax = s * a[1], ay = s * a[2], az = s * a[3];
	r[0] = aw * b[0] - ax * b[1] - ay * b[2] - az * b[3];
	r[1] = aw * b[1] + ax * b[0] + ay * b[3] - az * b[2];
	r[2] = aw * b[2] - ax * b[3] + ay * b[0] + az * b[1];
	r[3] = aw * b[3] + ax * b[2] - ay * b[1] + az * b[0];
}

/* The rotation vector of unit quaternion q (the shorter way). */
static void chk_qlog(const double q_in[4], double v[3])
{
	double q[4];
	double sg = q_in[0] < 0 ? -1 : 1;
	for (int i = 0; i < 4; i++) {
		q[i] = sg * q_in[i];
	}
	double s = sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
	double f = s < 1e-12 ? 2.0 : 2 * atan2(s, q[0]) / s;
	for (int i = 0; i < 3; i++) {
		v[i] = f * q[i + 1];
	}
}

static void chk_qexp(const double v[3], double q[4])
{
	double a = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
	double f = a < 1e-12 ? 0.5 : sin(0.5 * a) / a;
	q[0] = cos(0.5 * a);
	for (int i = 0; i < 3; i++) {
		q[i + 1] = f * v[i];
	}
}

int chk_smooth_pair(const he_pose *p, size_t n, double ta, double tb, double h, double max_gap_s,
                    he_pose *ret_a, he_pose *ret_b, double *vf_rel, double *vf_end)
{
	if (!p || !(h > 0) || !(tb > ta)) {
		return -1;
	}
	double lo = ta - h, hi = tb + h, tm = 0.5 * (ta + tb);
	size_t i0 = 0, i1;
	while (i0 < n && p[i0].t < lo) {
		i0++;
	}
	for (i1 = i0; i1 < n && p[i1].t <= hi; i1++) {
		if (i1 > i0 && p[i1].t - p[i1 - 1].t > max_gap_s) {
			return -1;
		}
	}
	/* [i0, i1): the span's samples */
	if (i1 - i0 < CHK_SMOOTH_MIN || !(p[i0].t <= ta) || !(p[i1 - 1].t >= tb)) {
		return -1;
	}
	size_t ref = i0;
	for (size_t i = i0; i < i1; i++) {
		if (fabs(p[i].t - tm) < fabs(p[ref].t - tm)) {
			ref = i;
		}
	}
	/* normal matrix of (1, u, u^2), u = (t - tm) / h for its conditioning */
	double M[3][3] = {{0}}, Mi[3][3];
	for (size_t i = i0; i < i1; i++) {
		double u = (p[i].t - tm) / h, f[3] = {1, u, u * u};
		for (int r = 0; r < 3; r++) {
			for (int c = 0; c < 3; c++) {
				M[r][c] += f[r] * f[c];
			}
		}
	}
	if (chk_inv3(M, Mi) < 0) {
		return -1;
	}
	double ua = (ta - tm) / h, ub = (tb - tm) / h;
	double fa[3] = {1, ua, ua * ua}, fb[3] = {1, ub, ub * ub}, ga[3], gb[3];
	for (int r = 0; r < 3; r++) {
		ga[r] = Mi[r][0] * fa[0] + Mi[r][1] * fa[1] + Mi[r][2] * fa[2];
		gb[r] = Mi[r][0] * fb[0] + Mi[r][1] * fb[1] + Mi[r][2] * fb[2];
	}
	double va[3] = {0}, vb[3] = {0}, pa[3] = {0}, pb[3] = {0}, srel = 0, send = 0;
	for (size_t i = i0; i < i1; i++) {
		double u = (p[i].t - tm) / h, f[3] = {1, u, u * u};
		double wa = ga[0] * f[0] + ga[1] * f[1] + ga[2] * f[2];
		double wb = gb[0] * f[0] + gb[1] * f[1] + gb[2] * f[2];
		double d[4], v[3];
		chk_qmul(p[ref].q, 1, p[i].q, d);
		chk_qlog(d, v);
		for (int k = 0; k < 3; k++) {
			va[k] += wa * v[k];
			vb[k] += wb * v[k];
			pa[k] += wa * p[i].p[k];
			pb[k] += wb * p[i].p[k];
		}
		srel += (wb - wa) * (wb - wa);
		send += wb * wb;
	}
	double qa[4], qb[4];
	chk_qexp(va, qa);
	chk_qexp(vb, qb);
	ret_a->t = ta;
	ret_b->t = tb;
	chk_qmul(p[ref].q, 0, qa, ret_a->q);
	chk_qmul(p[ref].q, 0, qb, ret_b->q);
	memcpy(ret_a->p, pa, sizeof(pa));
	memcpy(ret_b->p, pb, sizeof(pb));
	*vf_rel = srel;
	*vf_end = send;
	return 0;
}

int chk_pair_poses(const he_pose *p, size_t n, double ta, double tb, double max_gap_s, int fit,
                   he_pose *ret_a, he_pose *ret_b, double *vf_rel, double *vf_end)
{
	if (fit && chk_smooth_pair(p, n, ta, tb, CHK_SMOOTH_SPANS * (tb - ta), max_gap_s, ret_a,
	                           ret_b, vf_rel, vf_end) == 0) {
		return 1;
	}
	if (he_interp_pose(p, n, ta, max_gap_s, ret_a) != 0 ||
	    he_interp_pose(p, n, tb, max_gap_s, ret_b) != 0) {
		return -1;
	}
	*vf_rel = 2;
	*vf_end = 1;
	return 0;
}

int chk_fill_sample(const struct chk_job *job, const he_check_measure *m, struct chk_sample *s)
{
	memset(s, 0, sizeof(*s));
	s->rows = 3;
	chk_log_residual(job->C_pred, m->R_ba, s->r);
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			s->J[i][j] = (i == j) - job->C_pred[j][i];
			s->S[i][j] = m->cov5[i][j] + job->S_trk[i][j];
		}
	}
	s->t_s = job->t_s;
	s->rot_deg = job->rot_deg;
	s->inliers = m->inliers;
	s->elapsed_ms = m->elapsed_ms;
	if (!job->t_measured) {
		return 0;
	}
	/* rows 3-4: B^T (t_meas - t_pred), B the measurement's tangent basis */
	const double *t = job->t_pred, *tm = m->t_ba;
	double dot = t[0] * tm[0] + t[1] * tm[1] + t[2] * tm[2];
	double var_t = m->cov5[3][3] + m->cov5[4][4];
	if (!(dot > cos(CHK_T_GROSS_RAD))) {
		return 1; /* the free fit found another motion: measure again with the prior */
	}
	if (!(var_t < CHK_T_MAX_SIGMA_RAD * CHK_T_MAX_SIGMA_RAD)) {
		return 0; /* undetermined (little translation): rotation only */
	}
	double tx[3][3] = {{0, -t[2], t[1]}, {t[2], 0, -t[0]}, {-t[1], t[0], 0}};
	for (int a = 0; a < 2; a++) {
		const double *b = m->t_basis[a];
		s->r[3 + a] = b[0] * (tm[0] - t[0]) + b[1] * (tm[1] - t[1]) + b[2] * (tm[2] - t[2]);
		for (int j = 0; j < 3; j++) {
			s->J[3 + a][j] = b[0] * tx[0][j] + b[1] * tx[1][j] + b[2] * tx[2][j];
		}
		/* cross-covariance with the rotation rows: the rotation rows move by -w,
		   these by +u (the measurement's own cov(w, u)), and both by the offset
		   (S_rt = sigma_d^2 v v_t^T, each row by minus its derivative) */
		for (int i = 0; i < 3; i++) {
			double x = -m->cov5[i][3 + a];
			for (int k = 0; k < 3; k++) {
				x += job->S_rt[i][k] * b[k];
			}
			s->S[i][3 + a] = s->S[3 + a][i] = x;
		}
		for (int a2 = 0; a2 < 2; a2++) {
			const double *b2 = m->t_basis[a2];
			double x = m->cov5[3 + a][3 + a2];
			for (int i = 0; i < 3; i++) {
				for (int k = 0; k < 3; k++) {
					x += b[i] * job->S_t[i][k] * b2[k];
				}
			}
			s->S[3 + a][3 + a2] = x;
		}
	}
	s->rows = 5;
	return 0;
}

/* Measures the job's pair; fills c->out or c->why. 0 or -1. */
static int chk_run(struct chk *c)
{
	const struct pair_frame *fa = (const struct pair_frame *)c->rec[0];
	const struct pair_frame *fb = (const struct pair_frame *)c->rec[1];
	const uint8_t *pa = chk_pixels(c, 0), *pb = chk_pixels(c, 1);
	if (!pa || !pb) {
		snprintf(c->why, sizeof(c->why), "a frame did not decode");
		return -1;
	}
	he_image ia = {
	    .t = 0, .width = fa->width, .height = fa->height, .stride = fa->width, .data = pa};
	he_image ib = {
	    .t = 0, .width = fb->width, .height = fb->height, .stride = fb->width, .data = pb};
	/* a translation direction to test is measured free, else with the prior;
	   a free fit that chose a wrong decomposition (its rotation is off too) is
	   measured again with the prior */
	struct chk_job job = c->job;
	he_check_measure m;
	for (;;) {
		if (he_check_rotation(c->hc, &ia, &ib, NULL, job.t_measured ? NULL : job.t_pred,
		                      job.t_measured ? 0 : job.t_sigma_rad, &m) < 0) {
			snprintf(c->why, sizeof(c->why), "%s", he_check_errmsg(c->hc));
			return -1;
		}
		if (chk_fill_sample(&job, &m, &c->out) == 0) {
			return 0;
		}
		job.t_measured = 0; /* chk_fill_sample returns 0 then */
	}
}

static double chk_thread_cpu_s(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
	return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

static void *chk_main(void *arg)
{
	struct chk *c = arg;
	setpriority(PRIO_PROCESS, (id_t)syscall(SYS_gettid), CHK_NICE);
	pthread_mutex_lock(&c->lock);
	while (!atomic_load(&c->stop)) {
		if (!c->pending) {
			pthread_cond_wait(&c->cond, &c->lock);
			continue;
		}
		c->pending = 0;
		c->running = 1;
		struct turns *turns = c->turns;
		pthread_mutex_unlock(&c->lock);
		if (turns) {
			turns_take_first(turns);
		}
		int rc = chk_run(c);
		if (turns) {
			turns_give(turns);
		}
		atomic_store(&c->cpu_ns, (long long)(chk_thread_cpu_s() * 1e9));
		pthread_mutex_lock(&c->lock);
		c->running = 0;
		c->done = 1;
		c->failed = rc < 0;
	}
	pthread_mutex_unlock(&c->lock);
	return NULL;
}

struct chk *chk_new(const he_camera *cam, size_t max_bytes)
{
	struct chk *c = calloc(1, sizeof(*c));
	if (!c) {
		return NULL;
	}
	pthread_mutex_init(&c->lock, NULL);
	pthread_cond_init(&c->cond, NULL);
	c->max_bytes = max_bytes;
	c->hc = he_check_new(cam, NULL);
	for (int i = 0; i < 2; i++) {
		c->rec[i] = malloc(sizeof(struct pair_frame) + max_bytes);
		c->gray[i] = malloc(max_bytes);
	}
	if (!c->hc || !c->rec[0] || !c->rec[1] || !c->gray[0] || !c->gray[1] ||
	    imgconv_jpeg_new(&c->jpeg) < 0) {
		chk_free(c);
		return NULL;
	}
	if (pthread_create(&c->thread, NULL, chk_main, c) != 0) {
		chk_free(c);
		return NULL;
	}
	c->started = 1;
	return c;
}

void chk_set_turns(struct chk *c, struct turns *turns)
{
	pthread_mutex_lock(&c->lock);
	c->turns = turns;
	pthread_mutex_unlock(&c->lock);
}

void chk_free(struct chk *c)
{
	if (!c) {
		return;
	}
	if (c->started) {
		pthread_mutex_lock(&c->lock);
		atomic_store(&c->stop, 1);
		pthread_cond_signal(&c->cond);
		pthread_mutex_unlock(&c->lock);
		pthread_join(c->thread, NULL);
	}
	he_check_free(c->hc);
	imgconv_jpeg_free(c->jpeg);
	for (int i = 0; i < 2; i++) {
		free(c->rec[i]);
		free(c->gray[i]);
	}
	pthread_mutex_destroy(&c->lock);
	pthread_cond_destroy(&c->cond);
	free(c);
}

int chk_idle(struct chk *c)
{
	pthread_mutex_lock(&c->lock);
	int idle = !c->pending && !c->running && !c->done;
	pthread_mutex_unlock(&c->lock);
	return idle;
}

int chk_submit(struct chk *c, const struct chk_job *job)
{
	const struct pair_frame *f[2] = {job->a, job->b};
	for (int i = 0; i < 2; i++) {
		if (f[i]->payload_len > c->max_bytes) {
			return -EINVAL;
		}
	}
	pthread_mutex_lock(&c->lock);
	if (c->pending || c->running || c->done) {
		pthread_mutex_unlock(&c->lock);
		return -EBUSY;
	}
	for (int i = 0; i < 2; i++) {
		memcpy(c->rec[i], f[i], sizeof(struct pair_frame) + f[i]->payload_len);
	}
	c->job = *job;
	c->job.a = c->job.b = NULL;
	c->pending = 1;
	pthread_cond_signal(&c->cond);
	pthread_mutex_unlock(&c->lock);
	return 0;
}

int chk_collect(struct chk *c, struct chk_sample *ret, char *why, size_t why_len)
{
	pthread_mutex_lock(&c->lock);
	if (!c->done) {
		pthread_mutex_unlock(&c->lock);
		return 0;
	}
	c->done = 0;
	int failed = c->failed;
	if (failed) {
		snprintf(why, why_len, "%s", c->why);
	} else {
		*ret = c->out;
	}
	pthread_mutex_unlock(&c->lock);
	return failed ? -ENODATA : 1;
}

double chk_cpu_s(struct chk *c)
{
	return (double)atomic_load(&c->cpu_ns) * 1e-9;
}

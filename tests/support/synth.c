/*
 * synth.c: synthetic hand and eye pose streams with known truth (see synth.h).
 */
#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "tests/support/synth.h"

#define SYNTH_TERMS 3      /* sinusoids per component */
#define SYNTH_FMIN_HZ 0.15 /* band of the motion */
#define SYNTH_FMAX_HZ 0.7
#define SYNTH_MARGIN_S 0.6       /* eye samples keep this far from the hand stream's ends */
#define SYNTH_OUTLIER_MIN_DEG 10 /* gross eye errors: rotation 10-30 deg, 5 cm */
#define SYNTH_OUTLIER_MAX_DEG 30
#define SYNTH_OUTLIER_POS_M 0.05
#define DEG (M_PI / 180)

static const double term_weight[SYNTH_TERMS] = {0.6, 0.3, 0.2};

struct rng {
	uint64_t s;
};

/* splitmix64: small, fast, and identical on every platform. */
static uint64_t rng_next(struct rng *r)
{
	uint64_t z = (r->s += 0x9e3779b97f4a7c15ull);
	z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
	z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
	return z ^ (z >> 31);
}

static double rng_uniform(struct rng *r)
{
	return (rng_next(r) >> 11) * (1.0 / 9007199254740992.0);
}

static double rng_gauss(struct rng *r)
{
	double u = rng_uniform(r), v = rng_uniform(r);
	return sqrt(-2 * log(u + 1e-300)) * cos(2 * M_PI * v);
}

/* Quaternion product a b, [w x y z]. */
static void qmul(const double a[4], const double b[4], double r[4])
{
	double t[4] = {
	    a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
	    a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
	    a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
	    a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
	};
	memcpy(r, t, sizeof(t));
}

static void qconj(const double a[4], double r[4])
{
	r[0] = a[0];
	r[1] = -a[1];
	r[2] = -a[2];
	r[3] = -a[3];
}

/* Quaternion of a rotation vector. */
static void qexp(const double v[3], double r[4])
{
	double th = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
	double k = th > 1e-12 ? sin(th / 2) / th : 0.5;
	r[0] = cos(th / 2);
	r[1] = k * v[0];
	r[2] = k * v[1];
	r[3] = k * v[2];
}

/* Rotates v by unit quaternion q. */
static void qrot(const double q[4], const double v[3], double r[3])
{
	double p[4] = {0, v[0], v[1], v[2]}, c[4], t[4];
	qconj(q, c);
	qmul(q, p, t);
	qmul(t, c, t);
	r[0] = t[1];
	r[1] = t[2];
	r[2] = t[3];
}

double synth_quat_angle_deg(const double a[4], const double b[4])
{
	/* 2 atan2(|v|, |w|) of a* b: exact near 0 (acos of the dot product is not) */
	double c[4], d[4];
	qconj(a, c);
	qmul(c, b, d);
	double v = sqrt(d[1] * d[1] + d[2] * d[2] + d[3] * d[3]);
	return 2 * atan2(v, fabs(d[0])) / DEG;
}

void synth_defaults(struct synth_opts *o)
{
	memset(o, 0, sizeof(*o));
	o->duration_s = 24;
	o->hand_hz = 60;
	o->eye_hz = 25;
	o->scale = 0.05;
	o->motion = SYNTH_GENERAL;
	o->rot_amp_deg = 25;
	o->pos_amp_m = 0.05;
	o->seed = 1;
	double axis[3] = {0.3, -0.5, 0.8}, n = sqrt(0.09 + 0.25 + 0.64), v[3];
	for (int k = 0; k < 3; k++) {
		v[k] = axis[k] / n * 40 * DEG;
	}
	qexp(v, o->X_q);
	o->X_t[0] = 0.03;
	o->X_t[1] = -0.02;
	o->X_t[2] = 0.25;
}

/* One smooth component: sum of sinusoids with random frequency and phase. */
struct series {
	double f[SYNTH_TERMS], ph[SYNTH_TERMS];
};

static void series_init(struct series *s, struct rng *r)
{
	for (int k = 0; k < SYNTH_TERMS; k++) {
		s->f[k] = SYNTH_FMIN_HZ + (SYNTH_FMAX_HZ - SYNTH_FMIN_HZ) * rng_uniform(r);
		s->ph[k] = 2 * M_PI * rng_uniform(r);
	}
}

static double series_at(const struct series *s, double tau)
{
	double v = 0;
	for (int k = 0; k < SYNTH_TERMS; k++) {
		v += term_weight[k] * sin(2 * M_PI * s->f[k] * tau + s->ph[k]);
	}
	return v;
}

/* The motion model: 3 rotation and 3 position series. */
struct motion {
	struct series rot[3], pos[3];
	double axis[3]; /* SYNTH_ONE_AXIS */
	double q0[4];   /* base orientation of the marker */
	const struct synth_opts *o;
};

static void motion_init(struct motion *m, const struct synth_opts *o, struct rng *r)
{
	m->o = o;
	for (int c = 0; c < 3; c++) {
		series_init(&m->rot[c], r);
		series_init(&m->pos[c], r);
	}
	double a[3] = {0.2, 0.9, -0.4}, n = sqrt(0.04 + 0.81 + 0.16);
	double b[3] = {0.5, -0.3, 0.6};
	for (int k = 0; k < 3; k++) {
		m->axis[k] = a[k] / n;
	}
	qexp(b, m->q0);
}

/* The true T_tracker_marker at tracker time tau. */
static void motion_at(const struct motion *m, double tau, he_pose *p)
{
	double v[3], dq[4];
	double amp = m->o->rot_amp_deg * DEG;
	for (int c = 0; c < 3; c++) {
		v[c] = m->o->motion == SYNTH_ONE_AXIS
		           ? m->axis[c] * amp * series_at(&m->rot[0], tau)
		           : amp * series_at(&m->rot[c], tau);
		p->p[c] = (c == 2 ? 0.8 : 0.1) + m->o->pos_amp_m * series_at(&m->pos[c], tau);
	}
	qexp(v, dq);
	qmul(m->q0, dq, p->q);
	p->t = tau;
}

/* Multiplies pose rotation by exp(sigma * gaussian) and adds position noise. */
static void perturb(he_pose *p, double rot_sigma, double pos_sigma, struct rng *r)
{
	double v[3], dq[4];
	for (int k = 0; k < 3; k++) {
		v[k] = rot_sigma * rng_gauss(r);
		p->p[k] += pos_sigma * rng_gauss(r);
	}
	qexp(v, dq);
	qmul(p->q, dq, p->q);
}

/* Replaces an eye pose by a gross error (in eye units). */
static void make_outlier(he_pose *p, double scale, struct rng *r)
{
	double v[3], dq[4], n = 0;
	for (int k = 0; k < 3; k++) {
		v[k] = rng_gauss(r);
		n += v[k] * v[k];
	}
	n = sqrt(n);
	double ang = (SYNTH_OUTLIER_MIN_DEG +
	              (SYNTH_OUTLIER_MAX_DEG - SYNTH_OUTLIER_MIN_DEG) * rng_uniform(r)) *
	             DEG;
	for (int k = 0; k < 3; k++) {
		v[k] *= ang / n;
		p->p[k] += SYNTH_OUTLIER_POS_M / scale * rng_gauss(r);
	}
	qexp(v, dq);
	qmul(p->q, dq, p->q);
}

/* The camera pose in the similarity frame S: T_world_camera (eye units). */
static void eye_of_hand(const struct synth_opts *o, const double qs[4], const double ts[3],
                        const he_pose *h, he_pose *e)
{
	double qtc[4], ttc[3], qsc[4], d[3];
	qmul(h->q, o->X_q, qtc);
	qrot(h->q, o->X_t, ttc);
	for (int k = 0; k < 3; k++) {
		ttc[k] += h->p[k];
		d[k] = ttc[k] - ts[k];
	}
	qconj(qs, qsc);
	qmul(qsc, qtc, e->q);
	qrot(qsc, d, e->p);
	for (int k = 0; k < 3; k++) {
		e->p[k] /= o->scale;
	}
}

int synth_make(const struct synth_opts *o, he_pose **ret_hand, size_t *ret_nh, he_pose **ret_eye,
               size_t *ret_ne)
{
	if (!o || !(o->duration_s > 2 * SYNTH_MARGIN_S) || !(o->hand_hz > 0) || !(o->eye_hz > 0) ||
	    !(o->scale > 0)) {
		return -EINVAL;
	}
	struct rng r = {o->seed * 0x2545f4914f6cdd1dull + 1};
	struct motion m;
	motion_init(&m, o, &r);
	size_t nh = (size_t)(o->duration_s * o->hand_hz) + 1;
	size_t ne_max = (size_t)(o->duration_s * o->eye_hz) + 2;
	he_pose *hand = calloc(nh, sizeof(*hand)), *eye = calloc(ne_max, sizeof(*eye));
	if (!hand || !eye) {
		free(hand);
		free(eye);
		return -ENOMEM;
	}
	for (size_t i = 0; i < nh; i++) {
		motion_at(&m, i / o->hand_hz, &hand[i]);
		perturb(&hand[i], o->hand_rot_noise_deg * DEG, o->hand_pos_noise_m, &r);
	}
	double sv[3] = {0.9, -0.6, 0.4}, qs[4], ts[3] = {0.4, -0.2, 1.1};
	qexp(sv, qs);
	size_t ne = 0;
	/* camera clock: t = tau - d; first stamp at 1000.0 s to test the clocks' independence */
	for (size_t k = 0; k < ne_max; k++) {
		double tau = SYNTH_MARGIN_S + k / o->eye_hz;
		if (tau > o->duration_s - SYNTH_MARGIN_S) {
			break;
		}
		he_pose h;
		motion_at(&m, tau, &h);
		eye_of_hand(o, qs, ts, &h, &eye[ne]);
		eye[ne].t = tau - o->offset_s;
		perturb(&eye[ne], o->eye_rot_noise_deg * DEG, o->eye_pos_noise_m / o->scale, &r);
		if (o->outlier_frac > 0 && rng_uniform(&r) < o->outlier_frac) {
			make_outlier(&eye[ne], o->scale, &r);
		}
		ne++;
	}
	*ret_hand = hand;
	*ret_nh = nh;
	*ret_eye = eye;
	*ret_ne = ne;
	return 0;
}

/*
 * timemap.c: lower-envelope map of tracker time to CLOCK_MONOTONIC
 * (see timemap.h for the model).
 */
#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "drivers/timemap.h"

#define NS_PER_S 1e9
#define TM_DAY_S 86400.0
#define TM_MAX_DRIFT 1e-3 /* 1000 ppm: a clock that far off is broken; fit with drift 0 */
/* Tracker time a little behind the latest (a late or repeated stamp) is ignored. */
#define TM_BACKWARDS_S 1e-6

struct tm_point {
	double x;    /* tracker time since x0, s */
	double y;    /* receive time since y0, s */
	long bucket; /* floor(x / bucket_s) */
};

struct tmap {
	struct tmap_config cfg;
	int valid;
	double x0;     /* tracker time of the first sample after a reset */
	int64_t y0;    /* its receive time, ns */
	double last_x; /* latest sample */
	double last_delay;
	struct tm_point *ring; /* per-bucket minimum of y - x, oldest first from head */
	int head, n;
	struct tm_point *hull; /* scratch for the lower hull */
	double a, b;           /* y = a + b x */
	uint64_t samples, resets;
};

struct tmap *tmap_new(const struct tmap_config *cfg)
{
	struct tmap *m = calloc(1, sizeof(*m));

	if (m == NULL) {
		return NULL;
	}
	m->cfg.bucket_s = cfg && cfg->bucket_s > 0 ? cfg->bucket_s : TMAP_DEFAULT_BUCKET_S;
	m->cfg.n_buckets = cfg && cfg->n_buckets > 0 ? cfg->n_buckets : TMAP_DEFAULT_BUCKETS;
	m->cfg.step_s = cfg && cfg->step_s > 0 ? cfg->step_s : TMAP_DEFAULT_STEP_S;
	if (m->cfg.n_buckets < 2 || m->cfg.n_buckets > TMAP_MAX_BUCKETS ||
	    !isfinite(m->cfg.bucket_s) || !isfinite(m->cfg.step_s)) {
		goto fail;
	}
	m->ring = calloc((size_t)m->cfg.n_buckets, sizeof(*m->ring));
	m->hull = calloc((size_t)m->cfg.n_buckets, sizeof(*m->hull));
	if (m->ring == NULL || m->hull == NULL) {
		goto fail;
	}
	return m;
fail:
	tmap_free(m);
	return NULL;
}

void tmap_free(struct tmap *m)
{
	if (m == NULL) {
		return;
	}
	free(m->ring);
	free(m->hull);
	free(m);
}

static void forget(struct tmap *m)
{
	m->valid = 0;
	m->n = 0;
	m->head = 0;
}

void tmap_reset(struct tmap *m)
{
	forget(m);
	m->resets++;
}

static struct tm_point *ring_at(struct tmap *m, int i)
{
	return &m->ring[(m->head + i) % m->cfg.n_buckets];
}

/* z-component of (a - o) x (b - o): > 0 for a counter-clockwise turn. */
static double cross(const struct tm_point *o, const struct tm_point *a, const struct tm_point *b)
{
	return (a->x - o->x) * (b->y - o->y) - (a->y - o->y) * (b->x - o->x);
}

/* Line with slope 1 through the point of least y - x (no drift). */
static void fit_no_drift(struct tmap *m)
{
	double best = INFINITY;

	for (int i = 0; i < m->n; i++) {
		const struct tm_point *p = ring_at(m, i);
		if (p->y - p->x < best) {
			best = p->y - p->x;
		}
	}
	m->a = best;
	m->b = 1.0;
}

/*
 * Refits the line: the lower convex hull of the bucket minima (Andrew's
 * monotone chain; they are in x order), then the hull edge above the mean x,
 * which is the line under every point closest to them on average.
 */
static void refit(struct tmap *m)
{
	int h = 0, e;
	double xbar = 0.0;

	if (m->n < 2) {
		fit_no_drift(m);
		return;
	}
	for (int i = 0; i < m->n; i++) {
		const struct tm_point *p = ring_at(m, i);
		xbar += p->x / m->n;
		while (h >= 2 && cross(&m->hull[h - 2], &m->hull[h - 1], p) <= 0.0) {
			h--;
		}
		m->hull[h++] = *p;
	}
	for (e = 0; e + 2 < h && m->hull[e + 1].x < xbar; e++) {
	}
	const struct tm_point *p = &m->hull[e], *q = &m->hull[e + 1];
	m->b = (q->y - p->y) / (q->x - p->x);
	m->a = p->y - m->b * p->x;
	if (!isfinite(m->b) || fabs(m->b - 1.0) > TM_MAX_DRIFT) {
		fit_no_drift(m);
	}
}

/* Folds the point into its bucket (a new bucket may push out the oldest). */
static void add_point(struct tmap *m, double x, double y)
{
	long bucket = (long)floor(x / m->cfg.bucket_s);
	struct tm_point *last = m->n > 0 ? ring_at(m, m->n - 1) : NULL;

	if (last != NULL && last->bucket == bucket) {
		if (y - x < last->y - last->x) {
			last->x = x;
			last->y = y;
			refit(m);
		}
		return;
	}
	if (m->n == m->cfg.n_buckets) {
		m->head = (m->head + 1) % m->cfg.n_buckets;
		m->n--;
	}
	*ring_at(m, m->n) = (struct tm_point){x, y, bucket};
	m->n++;
	refit(m);
}

int tmap_add(struct tmap *m, double tracker_s, int64_t mono_ns)
{
	int reset = 0;
	double x, y;

	if (!isfinite(tracker_s)) {
		return -EINVAL;
	}
	m->samples++;
	if (m->valid) {
		x = tracker_s - m->x0;
		y = (double)(mono_ns - m->y0) / NS_PER_S;
		if (x < m->last_x - m->cfg.step_s || y < m->a + m->b * x - m->cfg.step_s) {
			tmap_reset(m);
			reset = 1;
		} else if (x < m->last_x - TM_BACKWARDS_S) {
			return 0; /* slightly out of order: keeps the envelope, not the fit's
			             history */
		}
	}
	if (!m->valid) {
		m->valid = 1;
		m->x0 = tracker_s;
		m->y0 = mono_ns;
	}
	x = tracker_s - m->x0;
	y = (double)(mono_ns - m->y0) / NS_PER_S;
	add_point(m, x, y);
	m->last_x = x;
	m->last_delay = y - (m->a + m->b * x);
	return reset;
}

int tmap_map(const struct tmap *m, double tracker_s, int64_t *ret_mono_ns)
{
	if (!m->valid || !isfinite(tracker_s)) {
		return -EAGAIN;
	}
	double y = m->a + m->b * (tracker_s - m->x0);
	*ret_mono_ns = m->y0 + (int64_t)llround(y * NS_PER_S);
	return 0;
}

void tmap_get(const struct tmap *m, struct tmap_state *ret)
{
	memset(ret, 0, sizeof(*ret));
	ret->valid = m->valid;
	ret->samples = m->samples;
	ret->resets = m->resets;
	ret->buckets = m->n;
	if (!m->valid) {
		return;
	}
	double xl = m->last_x, yl = m->a + m->b * xl;
	ret->offset_s = ((double)m->y0 / NS_PER_S + yl) - (m->x0 + xl) * m->b;
	ret->drift_ppm = (m->b - 1.0) * 1e6;
	ret->last_delay_s = m->last_delay;
}

void tmap_unwrap_init(struct tmap_unwrap *u)
{
	memset(u, 0, sizeof(*u));
}

double tmap_unwrap(struct tmap_unwrap *u, double ts_day)
{
	if (u->have && ts_day < u->last - TM_DAY_S / 2) {
		u->add += TM_DAY_S;
	} else if (u->have && ts_day > u->last + TM_DAY_S / 2) {
		return ts_day + u->add - TM_DAY_S; /* a late datagram from before midnight */
	}
	u->have = 1;
	u->last = ts_day;
	return ts_day + u->add;
}

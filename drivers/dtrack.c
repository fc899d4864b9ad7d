/*
 * dtrack.c: ART DTrack ASCII output parser and formatter (see dtrack.h).
 *
 * The parser is a pure function over a bounded buffer: a cursor (p, end)
 * walks one line at a time, numbers are copied into a small NUL-terminated
 * token before strtod/strtoll sees them, and every count is checked against
 * the DTRACK_MAX_* limits before anything is stored.
 */
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "drivers/dtrack.h"

#define DT_TOKEN_MAX 40   /* longest number token accepted */
#define DT_FAST_DIGITS 15 /* 10^15 < 2^53: mantissa and power of ten exact in a double */
#define DT_KEYWORD_MAX 16 /* longest line keyword we compare */
#define DT_RAD_PER_DEG (M_PI / 180.0)
#define DT_MAX_ANGLE_DEG 360.0
#define DT_USEC_PER_SEC 1000000
#define DT_MAX_6DI_STATE 3
#define DT_MAX_LATENCY_USEC 100000000 /* 100 s: anything later is nonsense */

/* A bounded view of one line. */
struct cur {
	const char *p;
	const char *end;
};

/* Which known lines were seen, to refuse duplicates. */
enum {
	SEEN_FR = 1 << 0,
	SEEN_TS = 1 << 1,
	SEEN_TS2 = 1 << 2,
	SEEN_6DCAL = 1 << 3,
	SEEN_6D = 1 << 4,
	SEEN_6DI = 1 << 5,
	SEEN_3D = 1 << 6,
};

static void skip_blanks(struct cur *c)
{
	while (c->p < c->end && (*c->p == ' ' || *c->p == '\t')) {
		c->p++;
	}
}

static int at_end(struct cur *c)
{
	skip_blanks(c);
	return c->p == c->end;
}

/* Consumes the character ch (after blanks); -EBADMSG if it is not next. */
static int expect(struct cur *c, char ch)
{
	skip_blanks(c);
	if (c->p == c->end || *c->p != ch) {
		return -EBADMSG;
	}
	c->p++;
	return 0;
}

static int is_number_char(char ch)
{
	return (ch >= '0' && ch <= '9') || ch == '+' || ch == '-' || ch == '.' || ch == 'e' ||
	       ch == 'E';
}

/*
 * Clinger's fast path: a plain decimal "[+-]digits[.digits]" with at most
 * DT_FAST_DIGITS digits is mantissa / 10^k with both exact in a double, so
 * one division gives the correctly rounded value strtod would. 1 if it
 * applied, 0 to fall back to strtod.
 */
static int fast_decimal(const char *tok, double *ret)
{
	static const double pow10[] = {1e0, 1e1, 1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
	                               1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15};
	const char *p = tok;
	int neg = 0, digits = 0, frac = -1;
	int64_t m = 0;

	if (*p == '+' || *p == '-') {
		neg = *p++ == '-';
	}
	for (; *p; p++) {
		if (*p == '.' && frac < 0) {
			frac = 0;
			continue;
		}
		if (*p < '0' || *p > '9' || ++digits > DT_FAST_DIGITS) {
			return 0;
		}
		m = m * 10 + (*p - '0');
		frac += frac >= 0;
	}
	if (digits == 0) {
		return 0;
	}
	double v = (double)m / pow10[frac > 0 ? frac : 0];
	*ret = neg ? -v : v;
	return 1;
}

/*
 * Copies the next number token (characters of [0-9+-.eE]) into tok. Refuses
 * empty or overlong tokens, so strtod never sees "nan", "inf" or hex.
 */
static int take_token(struct cur *c, char tok[DT_TOKEN_MAX + 1])
{
	size_t n = 0;

	skip_blanks(c);
	while (c->p < c->end && is_number_char(*c->p)) {
		if (n == DT_TOKEN_MAX) {
			return -EBADMSG;
		}
		tok[n++] = *c->p++;
	}
	tok[n] = '\0';
	return n > 0 ? 0 : -EBADMSG;
}

/* Parses a finite real number with |x| <= lim. */
static int take_real(struct cur *c, double lim, double *ret)
{
	char tok[DT_TOKEN_MAX + 1];
	char *e;
	double v;

	if (take_token(c, tok) < 0) {
		return -EBADMSG;
	}
	if (!fast_decimal(tok, &v)) {
		v = strtod(tok, &e);
		if (*e != '\0') {
			return -EBADMSG;
		}
	}
	if (!isfinite(v) || fabs(v) > lim) {
		return -EBADMSG;
	}
	*ret = v;
	return 0;
}

/* Parses a decimal integer in [lo, hi]. */
static int take_int(struct cur *c, long long lo, long long hi, long long *ret)
{
	char tok[DT_TOKEN_MAX + 1];
	char *e;
	long long v;

	if (take_token(c, tok) < 0) {
		return -EBADMSG;
	}
	errno = 0;
	v = strtoll(tok, &e, 10);
	if (*e != '\0' || errno != 0 || v < lo || v > hi) {
		return -EBADMSG;
	}
	*ret = v;
	return 0;
}

/* Parses n reals, each |x| <= lim, into out. */
static int take_reals(struct cur *c, int n, double lim, double *out)
{
	for (int i = 0; i < n; i++) {
		if (take_real(c, lim, &out[i]) < 0) {
			return -EBADMSG;
		}
	}
	return 0;
}

/* Parses "[b0 .. b8]" (column-wise on the wire) into a row-major R. */
static int take_matrix(struct cur *c, double R[9])
{
	double b[9];

	if (expect(c, '[') < 0 || take_reals(c, 9, 1.0 + DTRACK_ORTHO_TOL, b) < 0 ||
	    expect(c, ']') < 0) {
		return -EBADMSG;
	}
	for (int col = 0; col < 3; col++) {
		for (int row = 0; row < 3; row++) {
			R[row * 3 + col] = b[col * 3 + row];
		}
	}
	return 0;
}

/* 1 if the row-major R is a proper rotation within DTRACK_ORTHO_TOL. */
static int is_rotation(const double R[9])
{
	double det;

	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			double d = 0.0;
			for (int k = 0; k < 3; k++) {
				d += R[k * 3 + i] * R[k * 3 + j];
			}
			if (fabs(d - (i == j ? 1.0 : 0.0)) > DTRACK_ORTHO_TOL) {
				return 0;
			}
		}
	}
	det = R[0] * (R[4] * R[8] - R[5] * R[7]) - R[1] * (R[3] * R[8] - R[5] * R[6]) +
	      R[2] * (R[3] * R[7] - R[4] * R[6]);
	return det > 0.0;
}

/* 1 if id already appears among the first n bodies. */
static int duplicate_id(const struct dtrack_body *b, int n, int id)
{
	for (int i = 0; i < n; i++) {
		if (b[i].id == id) {
			return 1;
		}
	}
	return 0;
}

/* Reads the body count of a 6d/6di/3d line, in [0, max]. */
static int take_count(struct cur *c, long long max, int *ret)
{
	long long n;

	if (take_int(c, 0, max, &n) < 0) {
		return -EBADMSG;
	}
	*ret = (int)n;
	return 0;
}

/* One 6d block: [id qu][x y z eta theta phi][b0..b8]. */
static int parse_6d_body(struct cur *c, struct dtrack_body *b)
{
	long long id;
	double pa[6];

	if (expect(c, '[') < 0 || take_int(c, 0, DTRACK_MAX_ID, &id) < 0 ||
	    take_real(c, 1.0, &b->quality) < 0 || expect(c, ']') < 0) {
		return -EBADMSG;
	}
	if (expect(c, '[') < 0 || take_reals(c, 3, DTRACK_MAX_ABS_MM, pa) < 0 ||
	    take_reals(c, 3, DT_MAX_ANGLE_DEG, pa + 3) < 0 || expect(c, ']') < 0) {
		return -EBADMSG;
	}
	if (take_matrix(c, b->R) < 0) {
		return -EBADMSG;
	}
	if (b->quality < 0.0 && b->quality != -1.0) {
		return -EBADMSG;
	}
	if (b->quality >= 0.0 && !is_rotation(b->R)) {
		return -EBADMSG;
	}
	b->id = (int)id;
	memcpy(b->pos_mm, pa, sizeof(b->pos_mm));
	memcpy(b->angles_deg, pa + 3, sizeof(b->angles_deg));
	b->state = -1;
	b->error_deg = 0.0;
	return 0;
}

/* One 6di block: [id st er][x y z][b0..b8]. */
static int parse_6di_body(struct cur *c, struct dtrack_body *b)
{
	long long id, st;

	if (expect(c, '[') < 0 || take_int(c, 0, DTRACK_MAX_ID, &id) < 0 ||
	    take_int(c, 0, DT_MAX_6DI_STATE, &st) < 0 ||
	    take_real(c, DT_MAX_ANGLE_DEG, &b->error_deg) < 0 || expect(c, ']') < 0) {
		return -EBADMSG;
	}
	if (expect(c, '[') < 0 || take_reals(c, 3, DTRACK_MAX_ABS_MM, b->pos_mm) < 0 ||
	    expect(c, ']') < 0 || take_matrix(c, b->R) < 0) {
		return -EBADMSG;
	}
	if (st > 0 && !is_rotation(b->R)) {
		return -EBADMSG;
	}
	b->id = (int)id;
	b->state = (int)st;
	b->quality = st > 0 ? 1.0 : -1.0;
	memset(b->angles_deg, 0, sizeof(b->angles_deg));
	return 0;
}

/* "6d n [..][..][..] ..." or "6di n ...", into bodies/ret_n. */
static int parse_bodies(struct cur *c, int inertial, struct dtrack_body *bodies, int *ret_n)
{
	int n;

	if (take_count(c, DTRACK_MAX_BODIES, &n) < 0) {
		return -EBADMSG;
	}
	for (int i = 0; i < n; i++) {
		int r = inertial ? parse_6di_body(c, &bodies[i]) : parse_6d_body(c, &bodies[i]);
		if (r < 0 || duplicate_id(bodies, i, bodies[i].id)) {
			return -EBADMSG;
		}
	}
	*ret_n = n;
	return 0;
}

/* "3d n [id qu][x y z] ...": keeps the first DTRACK_MAX_MARKERS. */
static int parse_3d(struct cur *c, struct dtrack_frame *f)
{
	int n;

	/* each marker needs at least 10 characters, which bounds n by the line */
	if (take_count(c, (c->end - c->p) / 10 + 1, &n) < 0) {
		return -EBADMSG;
	}
	for (int i = 0; i < n; i++) {
		struct dtrack_marker m;
		long long id;
		if (expect(c, '[') < 0 || take_int(c, 0, DTRACK_MAX_ID, &id) < 0 ||
		    take_real(c, 1.0, &m.quality) < 0 || expect(c, ']') < 0 || expect(c, '[') < 0 ||
		    take_reals(c, 3, DTRACK_MAX_ABS_MM, m.pos_mm) < 0 || expect(c, ']') < 0) {
			return -EBADMSG;
		}
		m.id = (int)id;
		if (i < DTRACK_MAX_MARKERS) {
			f->markers[i] = m;
		}
	}
	f->n_markers = n;
	return 0;
}

static int parse_ts2(struct cur *c, struct dtrack_frame *f)
{
	long long sec, usec, lat;

	if (take_int(c, 0, INT64_MAX, &sec) < 0 || take_int(c, 0, DT_USEC_PER_SEC - 1, &usec) < 0 ||
	    take_int(c, 0, DT_MAX_LATENCY_USEC, &lat) < 0) {
		return -EBADMSG;
	}
	f->has_ts2 = 1;
	f->ts2_sec = sec;
	f->ts2_usec = (int32_t)usec;
	f->ts2_latency_usec = (int32_t)lat;
	return 0;
}

/* The scalar lines: fr, ts, 6dcal. */
static int parse_scalar(struct cur *c, int kind, struct dtrack_frame *f)
{
	long long v;

	switch (kind) {
	case SEEN_FR:
		if (take_int(c, 0, UINT32_MAX, &v) < 0) {
			return -EBADMSG;
		}
		f->has_fr = 1;
		f->frame = (uint32_t)v;
		return 0;
	case SEEN_TS:
		if (take_real(c, DTRACK_DAY_S + 1.0, &f->ts) < 0 || f->ts < 0.0) {
			return -EBADMSG;
		}
		f->has_ts = 1;
		return 0;
	default:
		if (take_int(c, 0, DTRACK_MAX_ID + 1, &v) < 0) {
			return -EBADMSG;
		}
		f->n_cal = (int)v;
		return 0;
	}
}

/* Maps a line keyword to its SEEN_ bit; 0 for an unknown line type. */
static int keyword_kind(const char *kw, size_t n)
{
	static const struct {
		const char *name;
		int kind;
	} known[] = {
	    {"fr", SEEN_FR}, {"ts", SEEN_TS},   {"ts2", SEEN_TS2}, {"6dcal", SEEN_6DCAL},
	    {"6d", SEEN_6D}, {"6di", SEEN_6DI}, {"3d", SEEN_3D},
	};
	for (size_t i = 0; i < sizeof(known) / sizeof(known[0]); i++) {
		if (strlen(known[i].name) == n && !memcmp(known[i].name, kw, n)) {
			return known[i].kind;
		}
	}
	return 0;
}

/* Parses one line (without its terminator) into f; *seen tracks duplicates. */
static int parse_line(struct cur *c, struct dtrack_frame *f, int *seen)
{
	const char *kw;
	int kind, r;

	skip_blanks(c);
	kw = c->p;
	while (c->p < c->end && *c->p != ' ' && *c->p != '\t') {
		c->p++;
	}
	kind = keyword_kind(kw, (size_t)(c->p - kw));
	if (kind == 0) {
		f->unknown_lines++;
		return 0;
	}
	if (*seen & kind) {
		return -EBADMSG;
	}
	*seen |= kind;
	if (kind == SEEN_6D || kind == SEEN_6DI) {
		f->has_6d |= kind == SEEN_6D;
		r = kind == SEEN_6D ? parse_bodies(c, 0, f->bodies, &f->n_bodies)
		                    : parse_bodies(c, 1, f->inertial, &f->n_inertial);
	} else if (kind == SEEN_3D) {
		r = parse_3d(c, f);
	} else if (kind == SEEN_TS2) {
		r = parse_ts2(c, f);
	} else {
		r = parse_scalar(c, kind, f);
	}
	if (r < 0 || !at_end(c)) {
		return -EBADMSG;
	}
	return 0;
}

void dtrack_frame_init(struct dtrack_frame *f)
{
	memset(f, 0, sizeof(*f));
	f->n_cal = -1;
}

/*
 * The scalar fields of dtrack_frame_init() only: the arrays are written
 * below their counts by the parsers, and only that much is read or copied
 * (clearing and copying all ~12 kB per datagram cost more than parsing a
 * typical one).
 */
static void frame_init_counts(struct dtrack_frame *f)
{
	f->has_fr = 0;
	f->frame = 0;
	f->has_ts = 0;
	f->ts = 0.0;
	f->has_ts2 = 0;
	f->ts2_sec = 0;
	f->ts2_usec = 0;
	f->ts2_latency_usec = 0;
	f->n_cal = -1;
	f->n_bodies = 0;
	f->n_markers = 0;
	f->unknown_lines = 0;
	f->n_inertial = 0;
	f->has_6d = 0;
}

/* Copies src's scalars and the used part of its arrays to dst. */
static void frame_copy_used(struct dtrack_frame *dst, const struct dtrack_frame *src)
{
	int nm = src->n_markers < DTRACK_MAX_MARKERS ? src->n_markers : DTRACK_MAX_MARKERS;
	dst->has_fr = src->has_fr;
	dst->frame = src->frame;
	dst->has_ts = src->has_ts;
	dst->ts = src->ts;
	dst->has_ts2 = src->has_ts2;
	dst->ts2_sec = src->ts2_sec;
	dst->ts2_usec = src->ts2_usec;
	dst->ts2_latency_usec = src->ts2_latency_usec;
	dst->n_cal = src->n_cal;
	dst->n_bodies = src->n_bodies;
	dst->n_markers = src->n_markers;
	dst->unknown_lines = src->unknown_lines;
	dst->n_inertial = src->n_inertial;
	dst->has_6d = src->has_6d;
	memcpy(dst->bodies, src->bodies, (size_t)src->n_bodies * sizeof(src->bodies[0]));
	memcpy(dst->inertial, src->inertial, (size_t)src->n_inertial * sizeof(src->inertial[0]));
	memcpy(dst->markers, src->markers, (size_t)nm * sizeof(src->markers[0]));
}

int dtrack_parse(const char *buf, size_t len, struct dtrack_frame *ret)
{
	struct dtrack_frame f; /* built aside so *ret stays untouched on failure; only
	                          its counts are cleared and its used part copied */
	const char *p = buf, *end = buf + len;
	int seen = 0;

	if (buf == NULL || len > DTRACK_MAX_DATAGRAM) {
		return -EBADMSG;
	}
	frame_init_counts(&f);
	while (p < end) {
		const char *eol = p;
		while (eol < end && *eol != '\r' && *eol != '\n') {
			eol++;
		}
		struct cur c = {p, eol};
		if (!at_end(&c) && parse_line(&c, &f, &seen) < 0) {
			return -EBADMSG;
		}
		p = eol < end ? eol + 1 : end;
	}
	if (seen == 0) {
		return -EBADMSG;
	}
	frame_copy_used(ret, &f);
	return 0;
}

/* snprintf into buf at *off; -ENOSPC when it does not fit. */
static int put(char *buf, size_t len, size_t *off, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

static int put(char *buf, size_t len, size_t *off, const char *fmt, ...)
{
	va_list ap;
	int n;

	va_start(ap, fmt);
	n = vsnprintf(buf + *off, *off < len ? len - *off : 0, fmt, ap);
	va_end(ap);
	if (n < 0 || *off + (size_t)n >= len) {
		return -ENOSPC;
	}
	*off += (size_t)n;
	return 0;
}

/* Writes R (row-major) as the column-wise b0..b8 block. */
static int put_matrix(char *buf, size_t len, size_t *off, const double R[9])
{
	for (int col = 0; col < 3; col++) {
		for (int row = 0; row < 3; row++) {
			if (put(buf, len, off, "%s%.6f", col + row == 0 ? "[" : " ",
			        R[row * 3 + col]) < 0) {
				return -ENOSPC;
			}
		}
	}
	return put(buf, len, off, "]");
}

static int put_6d(const struct dtrack_frame *f, char *buf, size_t len, size_t *off)
{
	if (put(buf, len, off, "6d %d", f->n_bodies) < 0) {
		return -ENOSPC;
	}
	for (int i = 0; i < f->n_bodies; i++) {
		const struct dtrack_body *b = &f->bodies[i];
		if (put(buf, len, off, " [%d %.3f][%.3f %.3f %.3f %.4f %.4f %.4f]", b->id,
		        b->quality, b->pos_mm[0], b->pos_mm[1], b->pos_mm[2], b->angles_deg[0],
		        b->angles_deg[1], b->angles_deg[2]) < 0 ||
		    put_matrix(buf, len, off, b->R) < 0) {
			return -ENOSPC;
		}
	}
	return put(buf, len, off, "\r\n");
}

static int put_6di(const struct dtrack_frame *f, char *buf, size_t len, size_t *off)
{
	if (f->n_inertial == 0) {
		return 0;
	}
	if (put(buf, len, off, "6di %d", f->n_inertial) < 0) {
		return -ENOSPC;
	}
	for (int i = 0; i < f->n_inertial; i++) {
		const struct dtrack_body *b = &f->inertial[i];
		if (put(buf, len, off, " [%d %d %.3f][%.3f %.3f %.3f]", b->id, b->state,
		        b->error_deg, b->pos_mm[0], b->pos_mm[1], b->pos_mm[2]) < 0 ||
		    put_matrix(buf, len, off, b->R) < 0) {
			return -ENOSPC;
		}
	}
	return put(buf, len, off, "\r\n");
}

static int put_3d(const struct dtrack_frame *f, char *buf, size_t len, size_t *off)
{
	int n = f->n_markers < DTRACK_MAX_MARKERS ? f->n_markers : DTRACK_MAX_MARKERS;

	if (n == 0) {
		return 0;
	}
	if (put(buf, len, off, "3d %d", n) < 0) {
		return -ENOSPC;
	}
	for (int i = 0; i < n; i++) {
		const struct dtrack_marker *m = &f->markers[i];
		if (put(buf, len, off, " [%d %.3f][%.3f %.3f %.3f]", m->id, m->quality,
		        m->pos_mm[0], m->pos_mm[1], m->pos_mm[2]) < 0) {
			return -ENOSPC;
		}
	}
	return put(buf, len, off, "\r\n");
}

/* fr, ts, ts2, 6dcal. */
static int put_header(const struct dtrack_frame *f, char *buf, size_t len, size_t *off)
{
	if (put(buf, len, off, "fr %u\r\n", (unsigned)f->frame) < 0) {
		return -ENOSPC;
	}
	if (f->has_ts && put(buf, len, off, "ts %.6f\r\n", f->ts) < 0) {
		return -ENOSPC;
	}
	if (f->has_ts2 && put(buf, len, off, "ts2 %lld %d %d\r\n", (long long)f->ts2_sec,
	                      (int)f->ts2_usec, (int)f->ts2_latency_usec) < 0) {
		return -ENOSPC;
	}
	if (f->n_cal >= 0 && put(buf, len, off, "6dcal %d\r\n", f->n_cal) < 0) {
		return -ENOSPC;
	}
	return 0;
}

int dtrack_format(const struct dtrack_frame *f, char *buf, size_t len)
{
	size_t off = 0;

	if (f->n_bodies < 0 || f->n_bodies > DTRACK_MAX_BODIES || f->n_inertial < 0 ||
	    f->n_inertial > DTRACK_MAX_BODIES || f->n_markers < 0) {
		return -EINVAL;
	}
	if (put_header(f, buf, len, &off) < 0 || put_6d(f, buf, len, &off) < 0 ||
	    put_6di(f, buf, len, &off) < 0 || put_3d(f, buf, len, &off) < 0) {
		return -ENOSPC;
	}
	return (int)off;
}

void dtrack_angles_from_R(const double R[9], double ret_deg[3])
{
	double s = R[2] > 1.0 ? 1.0 : (R[2] < -1.0 ? -1.0 : R[2]);

	ret_deg[0] = atan2(-R[1], R[0]) / DT_RAD_PER_DEG; /* eta, about z */
	ret_deg[1] = asin(s) / DT_RAD_PER_DEG;            /* theta, about y */
	ret_deg[2] = atan2(-R[5], R[8]) / DT_RAD_PER_DEG; /* phi, about x */
}

const struct dtrack_body *dtrack_find_body(const struct dtrack_frame *f, int id)
{
	for (int i = 0; i < f->n_bodies; i++) {
		if (f->bodies[i].id == id) {
			return &f->bodies[i];
		}
	}
	return NULL;
}

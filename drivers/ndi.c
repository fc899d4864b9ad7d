/*
 * ndi.c: NDI Combined API framing and reply parsers (see ndi.h). Every
 * parser walks a (p, end) cursor with fixed-width fields, so no input can
 * make it read past the reply.
 */
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "drivers/ndi.h"

#define CRC16_ARC_POLY_REFLECTED 0xA001
#define Q_DIGITS 5 /* quaternion component: sign + 5 digits, 4 decimals */
#define Q_SCALE 1e4
#define T_DIGITS 6 /* translation: sign + 6 digits, 2 decimals (mm) */
#define T_SCALE 1e2
#define E_DIGITS 5 /* RMS error: sign + 5 digits, 4 decimals (mm) */
#define E_SCALE 1e4
#define HEX8 8
#define HEX4 4
#define HEX3 3
#define HEX2 2
/* Each component is rounded to 1e-4, so |q| - 1 stays within 4 * 0.5e-4 = 2e-4; 1e-3 is lenient. */
#define NDI_QUAT_NORM_TOL 1e-3

struct cur {
	const char *p, *end;
};

uint16_t ndi_crc16(const void *buf, size_t len)
{
	const uint8_t *b = buf;
	uint16_t crc = 0;

	for (size_t i = 0; i < len; i++) {
		crc ^= b[i];
		for (int k = 0; k < 8; k++) {
			crc = (crc & 1) ? (uint16_t)((crc >> 1) ^ CRC16_ARC_POLY_REFLECTED)
			                : (uint16_t)(crc >> 1);
		}
	}
	return crc;
}

int ndi_frame_command(const char *text, char *buf, size_t cap)
{
	size_t n = strlen(text);

	if (strchr(text, ':') == NULL) {
		return -EINVAL;
	}
	if (n + NDI_CRC_CHARS + 2 > cap) {
		return -ENOSPC;
	}
	memcpy(buf, text, n);
	snprintf(buf + n, cap - n, "%04X\r", ndi_crc16(text, n));
	return (int)(n + NDI_CRC_CHARS + 1);
}

static int hexval(char c)
{
	if (c >= '0' && c <= '9') {
		return c - '0';
	}
	if (c >= 'A' && c <= 'F') {
		return c - 'A' + 10;
	}
	if (c >= 'a' && c <= 'f') {
		return c - 'a' + 10;
	}
	return -1;
}

/* Reads exactly n hex digits. */
static int take_hex(struct cur *c, int n, uint32_t *ret)
{
	uint32_t v = 0;

	if (c->end - c->p < n) {
		return -EBADMSG;
	}
	for (int i = 0; i < n; i++) {
		int h = hexval(c->p[i]);
		if (h < 0) {
			return -EBADMSG;
		}
		v = v << 4 | (uint32_t)h;
	}
	c->p += n;
	*ret = v;
	return 0;
}

/* Reads a sign and exactly n decimal digits, divided by scale. */
static int take_fixed(struct cur *c, int n, double scale, double *ret)
{
	long v = 0;

	if (c->end - c->p < n + 1 || (c->p[0] != '+' && c->p[0] != '-')) {
		return -EBADMSG;
	}
	for (int i = 1; i <= n; i++) {
		if (c->p[i] < '0' || c->p[i] > '9') {
			return -EBADMSG;
		}
		v = v * 10 + (c->p[i] - '0');
	}
	*ret = (c->p[0] == '-' ? -v : v) / scale;
	c->p += n + 1;
	return 0;
}

/* Consumes word if it comes next. */
static int take_word(struct cur *c, const char *word)
{
	size_t n = strlen(word);

	if ((size_t)(c->end - c->p) < n || memcmp(c->p, word, n) != 0) {
		return 0;
	}
	c->p += n;
	return 1;
}

int ndi_check_reply(const char *line, size_t len)
{
	struct cur c;
	uint32_t crc;

	if (len < NDI_CRC_CHARS || len > NDI_MAX_REPLY) {
		return -EBADMSG;
	}
	c.p = line + len - NDI_CRC_CHARS;
	c.end = line + len;
	if (take_hex(&c, HEX4, &crc) < 0 || crc != ndi_crc16(line, len - NDI_CRC_CHARS)) {
		return -EBADMSG;
	}
	return (int)(len - NDI_CRC_CHARS);
}

int ndi_reply_is(const char *body, size_t len, const char *word)
{
	return strlen(word) == len && memcmp(body, word, len) == 0;
}

int ndi_reply_error(const char *body, size_t len, int *ret_code)
{
	struct cur c = {body, body + len};
	uint32_t code;

	if (!take_word(&c, "ERROR") || take_hex(&c, HEX2, &code) < 0 || c.p != c.end) {
		return 0;
	}
	*ret_code = (int)code;
	return 1;
}

int ndi_parse_phsr(const char *body, size_t len, struct ndi_phsr *ret)
{
	struct cur c = {body, body + len};
	struct ndi_phsr r;
	uint32_t n, v;

	if (take_hex(&c, HEX2, &n) < 0 || n > NDI_MAX_HANDLES) {
		return -EBADMSG;
	}
	r.n = (int)n;
	for (int i = 0; i < r.n; i++) {
		if (take_hex(&c, HEX2, &v) < 0) {
			return -EBADMSG;
		}
		r.handle[i] = (int)v;
		if (take_hex(&c, HEX3, &v) < 0) {
			return -EBADMSG;
		}
		r.status[i] = (int)v;
	}
	if (c.p != c.end) {
		return -EBADMSG;
	}
	*ret = r;
	return 0;
}

/* The 51 characters of a transform: Q0 Qx Qy Qz, Tx Ty Tz, error. */
static int take_transform(struct cur *c, struct ndi_tool *t)
{
	double n2 = 0;

	for (int k = 0; k < 4; k++) {
		if (take_fixed(c, Q_DIGITS, Q_SCALE, &t->q[k]) < 0) {
			return -EBADMSG;
		}
		n2 += t->q[k] * t->q[k];
	}
	for (int k = 0; k < 3; k++) {
		if (take_fixed(c, T_DIGITS, T_SCALE, &t->t_mm[k]) < 0) {
			return -EBADMSG;
		}
	}
	if (take_fixed(c, E_DIGITS, E_SCALE, &t->err_mm) < 0 || t->err_mm < 0) {
		return -EBADMSG;
	}
	if (fabs(sqrt(n2) - 1.0) > NDI_QUAT_NORM_TOL) {
		return -EBADMSG;
	}
	return 0;
}

/* Port status and frame number (16 hex digits). */
static int take_status_frame(struct cur *c, struct ndi_tool *t)
{
	if (take_hex(c, HEX8, &t->port_status) < 0 || take_hex(c, HEX8, &t->frame) < 0) {
		return -EBADMSG;
	}
	t->has_frame = 1;
	return 0;
}

/* One handle's entry, up to and including its LF. 1 for a tool, 0 if unoccupied. */
static int take_tool(struct cur *c, struct ndi_tool *t)
{
	uint32_t h;

	memset(t, 0, sizeof(*t));
	if (take_hex(c, HEX2, &h) < 0 || h == 0) {
		return -EBADMSG;
	}
	t->handle = (int)h;
	if (take_word(c, "UNOCCUPIED")) {
		take_word(c, "\n");
		return 0;
	}
	if (take_word(c, "MISSING")) {
		t->state = NDI_TOOL_MISSING;
		if (take_status_frame(c, t) < 0) {
			return -EBADMSG;
		}
	} else if (take_word(c, "DISABLED")) {
		t->state = NDI_TOOL_DISABLED;
		if (c->p < c->end && *c->p != '\n' && take_status_frame(c, t) < 0) {
			return -EBADMSG;
		}
	} else if (take_transform(c, t) < 0 || take_status_frame(c, t) < 0) {
		return -EBADMSG;
	}
	return take_word(c, "\n") ? 1 : -EBADMSG;
}

int ndi_parse_tx(const char *body, size_t len, struct ndi_tx *ret)
{
	struct ndi_tx r; /* ~2 kB, built aside so *ret stays untouched on failure */
	struct cur c = {body, body + len};
	uint32_t n, sys;

	if (len > NDI_MAX_REPLY || take_hex(&c, HEX2, &n) < 0 || n > NDI_MAX_HANDLES) {
		return -EBADMSG;
	}
	r.n = 0;
	for (uint32_t i = 0; i < n; i++) {
		int k = take_tool(&c, &r.tools[r.n]);
		if (k < 0) {
			return -EBADMSG;
		}
		r.n += k;
	}
	if (take_hex(&c, HEX4, &sys) < 0 || c.p != c.end) {
		return -EBADMSG;
	}
	r.system_status = (uint16_t)sys;
	*ret = r;
	return 0;
}

/* snprintf into buf at *off; -ENOSPC if it does not fit. */
static int put(char *buf, size_t cap, size_t *off, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

static int put(char *buf, size_t cap, size_t *off, const char *fmt, ...)
{
	va_list ap;
	int n;

	va_start(ap, fmt);
	n = vsnprintf(buf + *off, *off < cap ? cap - *off : 0, fmt, ap);
	va_end(ap);
	if (n < 0 || *off + (size_t)n >= cap) {
		return -ENOSPC;
	}
	*off += (size_t)n;
	return 0;
}

/* One fixed-width signed field. */
static int put_fixed(char *buf, size_t cap, size_t *off, double v, double scale, int digits)
{
	long iv = lround(v * scale);

	return put(buf, cap, off, "%c%0*ld", iv < 0 ? '-' : '+', digits, labs(iv));
}

static int put_tool(const struct ndi_tool *t, char *buf, size_t cap, size_t *off)
{
	int r = put(buf, cap, off, "%02X", (unsigned)t->handle);

	if (r == 0 && t->state == NDI_TOOL_MISSING) {
		r = put(buf, cap, off, "MISSING");
	} else if (r == 0 && t->state == NDI_TOOL_DISABLED) {
		r = put(buf, cap, off, "DISABLED");
	} else if (r == 0) {
		for (int k = 0; k < 4 && r == 0; k++) {
			r = put_fixed(buf, cap, off, t->q[k], Q_SCALE, Q_DIGITS);
		}
		for (int k = 0; k < 3 && r == 0; k++) {
			r = put_fixed(buf, cap, off, t->t_mm[k], T_SCALE, T_DIGITS);
		}
		if (r == 0) {
			r = put_fixed(buf, cap, off, t->err_mm, E_SCALE, E_DIGITS);
		}
	}
	if (r == 0 && (t->state != NDI_TOOL_DISABLED || t->has_frame)) {
		r = put(buf, cap, off, "%08X%08X", (unsigned)t->port_status, (unsigned)t->frame);
	}
	return r == 0 ? put(buf, cap, off, "\n") : r;
}

int ndi_format_tx(const struct ndi_tx *tx, char *buf, size_t cap)
{
	size_t off = 0;

	if (tx->n < 0 || tx->n > NDI_MAX_HANDLES) {
		return -EINVAL;
	}
	for (int i = 0; i < tx->n; i++) {
		const struct ndi_tool *t = &tx->tools[i];
		for (int k = 0; k < 3; k++) {
			if (!(fabs(t->t_mm[k]) < 1e4)) {
				return -EINVAL;
			}
		}
		for (int k = 0; k < 4; k++) {
			if (!(fabs(t->q[k]) <= 1.0)) {
				return -EINVAL;
			}
		}
	}
	if (put(buf, cap, &off, "%02X", (unsigned)tx->n) < 0) {
		return -ENOSPC;
	}
	for (int i = 0; i < tx->n; i++) {
		if (put_tool(&tx->tools[i], buf, cap, &off) < 0) {
			return -ENOSPC;
		}
	}
	if (put(buf, cap, &off, "%04X", (unsigned)tx->system_status) < 0) {
		return -ENOSPC;
	}
	return put(buf, cap, &off, "%04X", ndi_crc16(buf, off)) < 0 ? -ENOSPC : (int)off;
}

int ndi_rec_escape(const char *in, size_t len, char *out, size_t cap)
{
	size_t o = 0;

	for (size_t i = 0; i < len; i++) {
		unsigned char c = (unsigned char)in[i];
		char tmp[5];
		int n;
		if (c == '\n') {
			n = snprintf(tmp, sizeof(tmp), "\\n");
		} else if (c == '\r') {
			n = snprintf(tmp, sizeof(tmp), "\\r");
		} else if (c == '\\') {
			n = snprintf(tmp, sizeof(tmp), "\\\\");
		} else if (c < 0x20 || c > 0x7e) {
			n = snprintf(tmp, sizeof(tmp), "\\x%02X", c);
		} else {
			tmp[0] = (char)c;
			n = 1;
		}
		if (o + (size_t)n + 1 > cap) {
			return -ENOSPC;
		}
		memcpy(out + o, tmp, (size_t)n);
		o += (size_t)n;
	}
	out[o] = '\0';
	return (int)o;
}

/* Unescapes s in place; returns the length or -EBADMSG. */
static int unescape(char *s)
{
	char *w = s;

	for (char *r = s; *r; r++) {
		if (*r != '\\') {
			*w++ = *r;
			continue;
		}
		r++;
		if (*r == 'n') {
			*w++ = '\n';
		} else if (*r == 'r') {
			*w++ = '\r';
		} else if (*r == '\\') {
			*w++ = '\\';
		} else if (*r == 'x' && hexval(r[1]) >= 0 && hexval(r[2]) >= 0) {
			*w++ = (char)(hexval(r[1]) << 4 | hexval(r[2]));
			r += 2;
		} else {
			return -EBADMSG;
		}
	}
	*w = '\0';
	return (int)(w - s);
}

int ndi_rec_parse(char *line, struct ndi_rec_entry *ret)
{
	char *p = line, *end;
	double t;
	int n;

	while (*p == ' ' || *p == '\t') {
		p++;
	}
	if (*p == '\0' || *p == '#') {
		return 0;
	}
	t = strtod(p, &end);
	if (end == p || !isfinite(t) || t < 0 || *end != ' ' || !strchr("><!", end[1]) ||
	    end[1] == '\0' || (end[2] != ' ' && end[2] != '\0')) {
		return -EBADMSG;
	}
	char dir = end[1];
	char *text = end[2] == ' ' ? end + 3 : end + 2;
	if ((n = unescape(text)) < 0) {
		return -EBADMSG;
	}
	ret->t = t;
	ret->dir = dir;
	ret->text = text;
	ret->len = (size_t)n;
	return 1;
}

static uint16_t le16(const uint8_t *p)
{
	return (uint16_t)(p[0] | p[1] << 8);
}

static uint32_t le32(const uint8_t *p)
{
	return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

static double lef32(const uint8_t *p)
{
	uint32_t u = le32(p);
	float f;

	memcpy(&f, &u, sizeof(f));
	return f;
}

int ndi_bx_frame_len(const uint8_t *buf, size_t len)
{
	if (len >= 1 && buf[0] != NDI_BX_START0) {
		return -EBADMSG;
	}
	if (len >= 2 && buf[1] != NDI_BX_START1) {
		return -EBADMSG;
	}
	if (len < NDI_BX_HEADER) {
		return -EAGAIN;
	}
	size_t body = le16(buf + 2);
	if (le16(buf + 4) != ndi_crc16(buf, 4) || body + NDI_BX_HEADER + 2 > NDI_MAX_REPLY) {
		return -EBADMSG;
	}
	return (int)(NDI_BX_HEADER + body + 2);
}

#define BX_VALID 0x01
#define BX_MISSING 0x02
#define BX_DISABLED 0x04
#define BX_FLOATS 8 /* Q0 Qx Qy Qz Tx Ty Tz error */

/* One handle of a BX body at *p (before end). 0 or -EBADMSG. */
static int bx_tool(const uint8_t **pp, const uint8_t *end, struct ndi_tool *t)
{
	const uint8_t *p = *pp;
	double v[BX_FLOATS], n2 = 0;

	memset(t, 0, sizeof(*t));
	if (end - p < 2 || p[0] == 0) {
		return -EBADMSG;
	}
	t->handle = p[0];
	int st = p[1];
	p += 2;
	if (st == BX_DISABLED) {
		t->state = NDI_TOOL_DISABLED;
		*pp = p;
		return 0;
	}
	if (st != BX_VALID && st != BX_MISSING) {
		return -EBADMSG;
	}
	if (st == BX_VALID) {
		if (end - p < 4 * BX_FLOATS) {
			return -EBADMSG;
		}
		for (int k = 0; k < BX_FLOATS; k++, p += 4) {
			v[k] = lef32(p);
			if (!isfinite(v[k])) {
				return -EBADMSG;
			}
		}
		for (int k = 0; k < 4; k++) {
			t->q[k] = v[k];
			n2 += v[k] * v[k];
		}
		memcpy(t->t_mm, v + 4, sizeof(t->t_mm));
		t->err_mm = v[7];
		if (fabs(sqrt(n2) - 1.0) > NDI_QUAT_NORM_TOL || t->err_mm < 0) {
			return -EBADMSG;
		}
	}
	t->state = st == BX_VALID ? NDI_TOOL_OK : NDI_TOOL_MISSING;
	if (end - p < 8) {
		return -EBADMSG;
	}
	t->port_status = le32(p);
	t->frame = le32(p + 4);
	t->has_frame = 1;
	*pp = p + 8;
	return 0;
}

int ndi_parse_bx(const uint8_t *buf, size_t len, struct ndi_tx *ret)
{
	struct ndi_tx r;
	int total = ndi_bx_frame_len(buf, len);

	if (total < 0 || (size_t)total != len) {
		return -EBADMSG;
	}
	const uint8_t *p = buf + NDI_BX_HEADER, *end = buf + len - 2;
	if (le16(end) != ndi_crc16(p, (size_t)(end - p)) || end - p < 1 || p[0] > NDI_MAX_HANDLES) {
		return -EBADMSG;
	}
	r.n = *p++;
	for (int i = 0; i < r.n; i++) {
		if (bx_tool(&p, end, &r.tools[i]) < 0) {
			return -EBADMSG;
		}
	}
	if (end - p != 2) {
		return -EBADMSG;
	}
	r.system_status = le16(p);
	*ret = r;
	return 0;
}

/*
 * hid_replay.c: the recorded HID backend of con_switch ("replay:FILE").
 * Serves the reports of a tests/data/hid_*.txt file on its timeline from
 * open (real time). Format (see the README):
 *
 *   HIDREC 1
 *   # comments: device, report layout, provenance
 *   T_MS XX XX ...        one input report (hex bytes) arriving at T_MS
 *   T_MS unplug GAP_MS    the device goes away for GAP_MS
 */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "drivers/console.h"
#include "drivers/hid_private.h"

#define HIDREC_MAX 4096 /* records per file */
#define HIDREC_LINE 512
#define NS_PER_MS 1000000LL

struct hrec {
	int64_t t_ns; /* offset from the start */
	int gap_ms;   /* > 0: an unplug */
	uint8_t len;
	uint8_t data[CON_MAX_REPORT];
};

struct replay_ctx {
	struct hrec *r;
	size_t n, idx;
	int64_t start_ns;
	int64_t gone_until_ns; /* reopen fails before this */
	int gone;
};

/* Parses the hex bytes after the time. Returns the count or -EBADMSG. */
static int parse_bytes(const char *s, uint8_t *out)
{
	int n = 0;
	for (;;) {
		unsigned v;
		int used = 0;
		while (*s == ' ' || *s == '\t') {
			s++;
		}
		if (!*s || *s == '\n' || *s == '\r') {
			return n;
		}
		if (n >= CON_MAX_REPORT || sscanf(s, "%2x%n", &v, &used) != 1 || used != 2) {
			return -EBADMSG;
		}
		out[n++] = (uint8_t)v;
		s += used;
	}
}

/* Parses one record line. 1 record, 0 comment/blank, -EBADMSG. */
static int parse_line(const char *line, struct hrec *r)
{
	double t;
	int gap, used = 0;
	if (line[0] == '#' || line[0] == '\n' || line[0] == '\r' || line[0] == '\0') {
		return 0;
	}
	if (sscanf(line, "%lf%n", &t, &used) != 1 || t < 0 || t > 1e9) {
		return -EBADMSG;
	}
	memset(r, 0, sizeof(*r));
	r->t_ns = (int64_t)(t * NS_PER_MS);
	if (sscanf(line + used, " unplug %d", &gap) == 1) {
		r->gap_ms = gap > 0 ? gap : 1;
		return 1;
	}
	int n = parse_bytes(line + used, r->data);
	if (n <= 0) {
		return -EBADMSG;
	}
	r->len = (uint8_t)n;
	return 1;
}

static int load(struct replay_ctx *c, FILE *f, const char *path, char *err, size_t err_len)
{
	char line[HIDREC_LINE];
	int lineno = 1;
	if (!fgets(line, sizeof(line), f) || strncmp(line, "HIDREC 1", 8)) {
		snprintf(err, err_len, "%s:1: not an HIDREC 1 file", path);
		return -EBADMSG;
	}
	while (fgets(line, sizeof(line), f)) {
		struct hrec r;
		lineno++;
		int rc = parse_line(line, &r);
		if (rc < 0 || (rc > 0 && c->n >= HIDREC_MAX) ||
		    (rc > 0 && c->n && r.t_ns < c->r[c->n - 1].t_ns)) {
			snprintf(err, err_len,
			         "%s:%d: not 'T_MS hex bytes' or 'T_MS unplug GAP_MS' "
			         "in time order",
			         path, lineno);
			return -EBADMSG;
		}
		if (rc > 0) {
			c->r[c->n++] = r;
		}
	}
	return 0;
}

static int replay_open(const char *arg, void **ret_ctx, char *err, size_t err_len)
{
	FILE *f = fopen(arg, "r");
	if (!f) {
		int rc = -errno;
		snprintf(err, err_len, "%s: %s", arg, strerror(errno));
		return rc;
	}
	struct replay_ctx *c = calloc(1, sizeof(*c));
	int rc = -ENOMEM;
	if (c) {
		c->r = calloc(HIDREC_MAX, sizeof(*c->r));
	}
	if (c && c->r) {
		rc = load(c, f, arg, err, err_len);
	}
	fclose(f);
	if (rc < 0) {
		if (c) {
			free(c->r);
		}
		free(c);
		return rc;
	}
	c->start_ns = hid_now_ns();
	*ret_ctx = c;
	return 0;
}

static void sleep_until(int64_t t)
{
	struct timespec ts = {.tv_sec = t / 1000000000LL, .tv_nsec = t % 1000000000LL};
	while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
	}
}

static int replay_read(void *ctx, uint8_t *buf, size_t len, int timeout_ms, int64_t *ret_ns)
{
	struct replay_ctx *c = ctx;
	if (c->gone) {
		return -ENODEV;
	}
	if (c->idx >= c->n) {
		return -ENODATA;
	}
	const struct hrec *r = &c->r[c->idx];
	int64_t due = c->start_ns + r->t_ns, now = hid_now_ns();
	if (due > now + (int64_t)timeout_ms * NS_PER_MS) {
		sleep_until(now + (int64_t)timeout_ms * NS_PER_MS);
		return 0;
	}
	sleep_until(due);
	c->idx++;
	if (r->gap_ms) {
		c->gone = 1;
		c->gone_until_ns = due + r->gap_ms * NS_PER_MS;
		return -ENODEV;
	}
	size_t n = r->len < len ? r->len : len;
	memcpy(buf, r->data, n);
	*ret_ns = due;
	return (int)n;
}

static int replay_reopen(void *ctx)
{
	struct replay_ctx *c = ctx;
	if (hid_now_ns() < c->gone_until_ns) {
		return -ENODEV;
	}
	c->gone = 0;
	return 0;
}

static void replay_close(void *ctx)
{
	struct replay_ctx *c = ctx;
	if (!c) {
		return;
	}
	free(c->r);
	free(c);
}

const struct hid_backend hid_backend_replay = {
    .name = "replay",
    .open = replay_open,
    .read = replay_read,
    .reopen = replay_reopen,
    .close = replay_close,
};

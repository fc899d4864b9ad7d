/*
 * persist.c: atomic save and checked reload of the current calibration
 * (persist.h).
 */
#include <errno.h>
#include <fcntl.h>
#include <ini.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "daemon/persist.h"

#define PERSIST_FORMAT_VERSION 1
#define PERSIST_MAX_BYTES 16384 /* a state file is ~2 kB; larger is not ours */
#define PERSIST_CRC_KEY "crc32 = "

unsigned long persist_crc32(const void *data, size_t len)
{
	const unsigned char *p = data;
	uint32_t crc = 0xffffffffu;
	for (size_t i = 0; i < len; i++) {
		crc ^= p[i];
		for (int k = 0; k < 8; k++) {
			crc = (crc >> 1) ^ (0xedb88320u & (0u - (crc & 1u)));
		}
	}
	return crc ^ 0xffffffffu;
}

/* Copies s into out, replacing what the INI reader would misread. */
static void persist_clean(char *out, size_t len, const char *s)
{
	size_t i = 0;
	for (; s[i] && i + 1 < len; i++) {
		char ch = s[i];
		out[i] = (ch < 0x20 || ch > 0x7e || ch == ';' || ch == '#') ? ' ' : ch;
	}
	out[i] = '\0';
}

/* Appends printf output at *off; -ENOSPC when it does not fit. */
static int persist_put(char *buf, size_t len, size_t *off, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static int persist_put(char *buf, size_t len, size_t *off, const char *fmt, ...)
{
	va_list ap;
	va_start(ap, fmt);
	int n = vsnprintf(buf + *off, len - *off, fmt, ap);
	va_end(ap);
	if (n < 0 || (size_t)n >= len - *off) {
		return -ENOSPC;
	}
	*off += (size_t)n;
	return 0;
}

int persist_format(const struct st_calib *c, char *buf, size_t len)
{
	const he_result *r = &c->r;
	char reason[sizeof(r->reason)], method[sizeof(r->method)], sender[ST_SENDER_MAX];
	size_t off = 0;
	int rc = 0;

	persist_clean(reason, sizeof(reason), r->reason);
	persist_clean(method, sizeof(method), r->method);
	persist_clean(sender, sizeof(sender), c->command_sender);
	rc |= persist_put(buf, len, &off,
	                  "# handeyed calibration state; written atomically, do not edit\n"
	                  "[calibration]\nformat = %d\nstatus = %d\nreason = %s\nmethod = %s\n",
	                  PERSIST_FORMAT_VERSION, r->status, reason, method);
	for (int i = 0; i < 4; i++) {
		rc |= persist_put(buf, len, &off, "T%d = %.17g %.17g %.17g %.17g\n", i,
		                  r->T_marker_camera[i][0], r->T_marker_camera[i][1],
		                  r->T_marker_camera[i][2], r->T_marker_camera[i][3]);
	}
	rc |= persist_put(
	    buf, len, &off,
	    "q = %.17g %.17g %.17g %.17g\nt = %.17g %.17g %.17g\nscale = %.17g\n"
	    "time_offset_s = %.17g %.17g\nresidual = %.17g %.17g\nsigma = %.17g %.17g %.17g %.17g\n"
	    "pairs_used = %d\noutliers = %d\nelapsed_ms = %.17g\nt_window = %.17g %.17g\n",
	    r->q_marker_camera[0], r->q_marker_camera[1], r->q_marker_camera[2],
	    r->q_marker_camera[3], r->t_marker_camera_m[0], r->t_marker_camera_m[1],
	    r->t_marker_camera_m[2], r->scale_m_per_eye_unit, r->time_offset_s,
	    c->time_offset_host_s, r->residual_rot_deg, r->residual_trans_rel, r->sigma_rot_deg,
	    r->sigma_trans_mm, r->sigma_scale_rel, r->sigma_time_offset_s, r->pairs_used,
	    r->outliers, r->elapsed_ms, r->t_first, r->t_last);
	rc |= persist_put(buf, len, &off,
	                  "utime = %lld\ncommand_seq = %lld\ncommand_sender = %s\n"
	                  "camera_ts = %.17g %.17g\ntracker_ts = %.17g %.17g\nmono_ns = %lld %lld\n"
	                  "frames = %d %d %d\nhead = %d %u %u\n",
	                  (long long)c->utime, (long long)c->command_seq, sender,
	                  c->camera_ts_first, c->camera_ts_last, c->tracker_ts_first,
	                  c->tracker_ts_last, (long long)c->mono_first_ns,
	                  (long long)c->mono_last_ns, c->frames_used, c->frames_registered,
	                  c->poses_used, c->head_known, c->head_bus, c->head_address);
	rc |= persist_put(buf, len, &off, "solve_info = %d %d %.17g %.17g %.17g %d %.17g\n",
	                  r->residual_pairs, r->residual_excluded, r->motion_rot_deg,
	                  r->motion_axis_spread_deg, r->motion_info_min, r->hand_refused,
	                  r->time_offset_peak);
	return rc ? -ENOSPC : (int)off;
}

/* Writes all of buf to fd. */
static int persist_write_all(int fd, const char *buf, size_t len)
{
	while (len > 0) {
		ssize_t n = write(fd, buf, len);
		if (n < 0 && errno == EINTR) {
			continue;
		}
		if (n < 0) {
			return -errno;
		}
		buf += n;
		len -= (size_t)n;
	}
	return 0;
}

/* fsync()s the directory dir (so that a rename in it is durable). */
static int persist_sync_dir(const char *dir)
{
	int fd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
	int rc = 0;
	if (fd < 0) {
		return -errno;
	}
	if (fsync(fd) < 0) {
		rc = -errno;
	}
	close(fd);
	return rc;
}

int persist_save(const char *dir, const struct st_calib *c, char *err, size_t errlen)
{
	char buf[PERSIST_MAX_BYTES], tmp[4096], path[4096];
	const char *step = "format";
	int fd = -1, rc;

	rc = persist_format(c, buf, sizeof(buf) - 32);
	if (rc < 0) {
		goto fail;
	}
	size_t n = (size_t)rc;
	n += (size_t)snprintf(buf + n, sizeof(buf) - n, PERSIST_CRC_KEY "%08lx\n",
	                      persist_crc32(buf, n));
	snprintf(tmp, sizeof(tmp), "%s/%s", dir, PERSIST_TMP);
	snprintf(path, sizeof(path), "%s/%s", dir, PERSIST_FILE);
	step = "open";
	fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0640);
	if (fd < 0) {
		rc = -errno;
		goto fail;
	}
	step = "write";
	rc = persist_write_all(fd, buf, n);
	if (rc < 0) {
		goto fail;
	}
	step = "fsync";
	if (fsync(fd) < 0) {
		rc = -errno;
		goto fail;
	}
	step = "close";
	if (close(fd) < 0) {
		fd = -1;
		rc = -errno;
		goto fail;
	}
	fd = -1;
	step = "rename";
	if (rename(tmp, path) < 0) {
		rc = -errno;
		goto fail;
	}
	step = "fsync directory";
	rc = persist_sync_dir(dir);
	if (rc < 0) {
		goto fail;
	}
	return 0;
fail:
	if (fd >= 0) {
		close(fd);
		unlink(tmp);
	}
	if (err && errlen) {
		snprintf(err, errlen, "%s/%s: %s: %s", dir, PERSIST_FILE, step, strerror(-rc));
	}
	return rc;
}

/* The keys of a state file, all required. */
enum persist_key {
	PK_FORMAT,
	PK_STATUS,
	PK_REASON,
	PK_METHOD,
	PK_T0,
	PK_T1,
	PK_T2,
	PK_T3,
	PK_Q,
	PK_T,
	PK_SCALE,
	PK_OFFSET,
	PK_RESIDUAL,
	PK_SIGMA,
	PK_PAIRS,
	PK_OUTLIERS,
	PK_ELAPSED,
	PK_TWINDOW,
	PK_UTIME,
	PK_SEQ,
	PK_SENDER,
	PK_CAMTS,
	PK_TRKTS,
	PK_MONO,
	PK_FRAMES,
	PK_HEAD,
	PK_SOLVE_INFO,
	PK_COUNT
};

static const char *const persist_keys[PK_COUNT] = {
    "format",    "status",      "reason",
    "method",    "T0",          "T1",
    "T2",        "T3",          "q",
    "t",         "scale",       "time_offset_s",
    "residual",  "sigma",       "pairs_used",
    "outliers",  "elapsed_ms",  "t_window",
    "utime",     "command_seq", "command_sender",
    "camera_ts", "tracker_ts",  "mono_ns",
    "frames",    "head",        "solve_info",
};

struct persist_parse {
	struct st_calib c;
	unsigned seen; /* bit per key */
	int bad;
};

/* Parses exactly n doubles from v; 0 or -1. */
static int persist_doubles(const char *v, double *out, int n)
{
	char *end;
	for (int i = 0; i < n; i++) {
		out[i] = strtod(v, &end);
		if (end == v || !isfinite(out[i])) {
			return -1;
		}
		v = end;
	}
	while (*v == ' ') {
		v++;
	}
	return *v ? -1 : 0;
}

/* Stores a numeric key; 0 or -1. */
static int persist_store_numbers(struct st_calib *c, int k, const char *v)
{
	he_result *r = &c->r;
	double d[4];
	long long a, b;
	int i1, i2, i3;
	unsigned u1, u2;

	switch (k) {
	case PK_FORMAT:
		return (sscanf(v, "%d", &i1) == 1 && i1 == PERSIST_FORMAT_VERSION) ? 0 : -1;
	case PK_STATUS:
		return sscanf(v, "%d", &r->status) == 1 ? 0 : -1;
	case PK_T0:
	case PK_T1:
	case PK_T2:
	case PK_T3:
		return persist_doubles(v, r->T_marker_camera[k - PK_T0], 4);
	case PK_Q:
		return persist_doubles(v, r->q_marker_camera, 4);
	case PK_T:
		return persist_doubles(v, r->t_marker_camera_m, 3);
	case PK_SCALE:
		return persist_doubles(v, &r->scale_m_per_eye_unit, 1);
	case PK_OFFSET:
		if (persist_doubles(v, d, 2) < 0) {
			return -1;
		}
		r->time_offset_s = d[0];
		c->time_offset_host_s = d[1];
		return 0;
	case PK_RESIDUAL:
		if (persist_doubles(v, d, 2) < 0) {
			return -1;
		}
		r->residual_rot_deg = d[0];
		r->residual_trans_rel = d[1];
		return 0;
	case PK_SIGMA:
		if (persist_doubles(v, d, 4) < 0) {
			return -1;
		}
		r->sigma_rot_deg = d[0];
		r->sigma_trans_mm = d[1];
		r->sigma_scale_rel = d[2];
		r->sigma_time_offset_s = d[3];
		return 0;
	case PK_PAIRS:
		return sscanf(v, "%d", &r->pairs_used) == 1 ? 0 : -1;
	case PK_OUTLIERS:
		return sscanf(v, "%d", &r->outliers) == 1 ? 0 : -1;
	case PK_ELAPSED:
		return persist_doubles(v, &r->elapsed_ms, 1);
	case PK_TWINDOW:
		if (persist_doubles(v, d, 2) < 0) {
			return -1;
		}
		r->t_first = d[0];
		r->t_last = d[1];
		return 0;
	case PK_UTIME:
		return sscanf(v, "%lld", &a) == 1 ? (c->utime = a, 0) : -1;
	case PK_SEQ:
		return sscanf(v, "%lld", &a) == 1 ? (c->command_seq = a, 0) : -1;
	case PK_CAMTS:
		if (persist_doubles(v, d, 2) < 0) {
			return -1;
		}
		c->camera_ts_first = d[0];
		c->camera_ts_last = d[1];
		return 0;
	case PK_TRKTS:
		if (persist_doubles(v, d, 2) < 0) {
			return -1;
		}
		c->tracker_ts_first = d[0];
		c->tracker_ts_last = d[1];
		return 0;
	case PK_MONO:
		if (sscanf(v, "%lld %lld", &a, &b) != 2) {
			return -1;
		}
		c->mono_first_ns = a;
		c->mono_last_ns = b;
		return 0;
	case PK_FRAMES:
		if (sscanf(v, "%d %d %d", &i1, &i2, &i3) != 3) {
			return -1;
		}
		c->frames_used = i1;
		c->frames_registered = i2;
		c->poses_used = i3;
		return 0;
	case PK_SOLVE_INFO:
		if (sscanf(v, "%d %d %lf %lf %lf %d %lf", &r->residual_pairs, &r->residual_excluded,
		           &r->motion_rot_deg, &r->motion_axis_spread_deg, &r->motion_info_min,
		           &r->hand_refused, &r->time_offset_peak) != 7) {
			return -1;
		}
		return 0;
	case PK_HEAD:
		if (sscanf(v, "%d %u %u", &i1, &u1, &u2) != 3 || u1 > 255 || u2 > 255) {
			return -1;
		}
		c->head_known = i1;
		c->head_bus = (uint8_t)u1;
		c->head_address = (uint8_t)u2;
		return 0;
	}
	return -1;
}

/* inih handler over the [calibration] section. */
static int persist_handler(void *user, const char *section, const char *name, const char *value)
{
	struct persist_parse *p = user;
	if (strcmp(section, "calibration")) {
		p->bad = 1;
		return 0;
	}
	for (int k = 0; k < PK_COUNT; k++) {
		if (strcmp(name, persist_keys[k])) {
			continue;
		}
		p->seen |= 1u << k;
		if (k == PK_REASON) {
			snprintf(p->c.r.reason, sizeof(p->c.r.reason), "%s", value);
			return 1;
		}
		if (k == PK_METHOD) {
			snprintf(p->c.r.method, sizeof(p->c.r.method), "%s", value);
			return 1;
		}
		if (k == PK_SENDER) {
			snprintf(p->c.command_sender, sizeof(p->c.command_sender), "%s", value);
			return 1;
		}
		if (persist_store_numbers(&p->c, k, value) < 0) {
			p->bad = 1;
			return 0;
		}
		return 1;
	}
	p->bad = 1;
	return 0;
}

/* Reads path into buf (NUL-terminated); length or -errno / -EFBIG. */
static ssize_t persist_read_file(const char *path, char *buf, size_t cap)
{
	int fd = open(path, O_RDONLY | O_CLOEXEC);
	size_t off = 0;
	if (fd < 0) {
		return -errno;
	}
	for (;;) {
		ssize_t n = read(fd, buf + off, cap - 1 - off);
		if (n < 0 && errno == EINTR) {
			continue;
		}
		if (n < 0) {
			int e = errno;
			close(fd);
			return -e;
		}
		if (n == 0) {
			break;
		}
		off += (size_t)n;
		if (off >= cap - 1) {
			close(fd);
			return -EFBIG;
		}
	}
	close(fd);
	buf[off] = '\0';
	return (ssize_t)off;
}

/* Checks the trailing crc line; returns the length covered, or -1. */
static long persist_check_crc(const char *buf, size_t n)
{
	if (n < 2 || buf[n - 1] != '\n') {
		return -1;
	}
	const char *last = buf + n - 1;
	while (last > buf && last[-1] != '\n') {
		last--;
	}
	unsigned long want;
	char tail;
	if (strncmp(last, PERSIST_CRC_KEY, strlen(PERSIST_CRC_KEY)) ||
	    sscanf(last + strlen(PERSIST_CRC_KEY), "%8lx%c", &want, &tail) != 2 || tail != '\n') {
		return -1;
	}
	size_t covered = (size_t)(last - buf);
	return persist_crc32(buf, covered) == want ? (long)covered : -1;
}

int persist_load(const char *dir, struct st_calib *ret, char *err, size_t errlen)
{
	char buf[PERSIST_MAX_BYTES], path[4096], tmp[4096];
	struct persist_parse p;
	long covered;
	int line;

	snprintf(path, sizeof(path), "%s/%s", dir, PERSIST_FILE);
	snprintf(tmp, sizeof(tmp), "%s/%s", dir, PERSIST_TMP);
	unlink(tmp); /* an interrupted save's leftover; the old file is intact */
	ssize_t n = persist_read_file(path, buf, sizeof(buf));
	if (n < 0) {
		if (err && errlen) {
			snprintf(err, errlen, "%s: %s", path, strerror((int)-n));
		}
		return n == -EFBIG ? -EBADMSG : (int)n;
	}
	covered = persist_check_crc(buf, (size_t)n);
	if (covered < 0) {
		if (err && errlen) {
			snprintf(err, errlen, "%s: checksum line missing or wrong (file damaged)",
			         path);
		}
		return -EBADMSG;
	}
	buf[covered] = '\0';
	memset(&p, 0, sizeof(p));
	line = ini_parse_string(buf, persist_handler, &p);
	if (line != 0 || p.bad || p.seen != (1u << PK_COUNT) - 1) {
		if (err && errlen) {
			snprintf(err, errlen, "%s:%d: %s", path, line > 0 ? line : 0,
			         line != 0 || p.bad ? "bad line" : "a key is missing");
		}
		return -EBADMSG;
	}
	*ret = p.c;
	return 0;
}

int persist_remove(const char *dir, char *err, size_t errlen)
{
	char path[4096];
	snprintf(path, sizeof(path), "%s/%s", dir, PERSIST_FILE);
	if (unlink(path) < 0 && errno != ENOENT) {
		int rc = -errno;
		if (err && errlen) {
			snprintf(err, errlen, "%s: %s", path, strerror(errno));
		}
		return rc;
	}
	return persist_sync_dir(dir);
}

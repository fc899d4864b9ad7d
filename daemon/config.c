/*
 * config.c: the INI configuration of handeyed, table-driven over libinih.
 *
 * The table below is the one place a key is defined: its section, name,
 * type, where it is stored, and its range. Lines are counted by our own
 * reader under ini_parse_stream(), so an error can name the line even for a
 * check made after the key was read (cross-key checks name the later key).
 */
#include <errno.h>
#include <ini.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include "daemon/config.h"
#include "drivers/camera.h"
#include "handeye.h"

enum cfg_type {
	CFG_STRING,    /* char[size] */
	CFG_DOUBLE,    /* double in [min, max] */
	CFG_INT,       /* int in [min, max] (decimal or 0x hex) */
	CFG_USBID,     /* "VVVV:PPPP" hex, or "none" */
	CFG_FORMAT,    /* camera pixel format name */
	CFG_DOWNSCALE, /* "auto" (CFG_DOWNSCALE_AUTO) or 1, 2, 4, 8 */
	CFG_DECODE,    /* "deferred" or "capture" (enum cfg_decode) */
};

struct cfg_key {
	const char *section;
	const char *name;
	enum cfg_type type;
	size_t offset; /* in struct cfg */
	size_t size;   /* CFG_STRING: buffer size */
	double min, max;
};

#define KS(sec, key, field)                                                                        \
	{                                                                                          \
		sec, key, CFG_STRING, offsetof(struct cfg, field),                                 \
		    sizeof(((struct cfg *)0)->field), 0, 0                                         \
	}
#define KD(sec, key, field, lo, hi)                                                                \
	{                                                                                          \
		sec, key, CFG_DOUBLE, offsetof(struct cfg, field), 0, lo, hi                       \
	}
#define KI(sec, key, field, lo, hi)                                                                \
	{                                                                                          \
		sec, key, CFG_INT, offsetof(struct cfg, field), 0, lo, hi                          \
	}
#define KU(sec, key, field)                                                                        \
	{                                                                                          \
		sec, key, CFG_USBID, offsetof(struct cfg, field), 0, 0, 0                          \
	}

#define CFG_MAX_SIDE 8192      /* largest frame side accepted (as CAM_MAX_SIDE) */
#define CFG_MAX_RATE_HZ 2000.0 /* no camera or tracker of ours is faster */
#define CFG_MAX_WINDOW_S 120.0 /* rings of longer windows would not fit in memory */
#define CFG_MAX_BODY 31        /* DTRACK_MAX_BODIES - 1 */

static const struct cfg_key cfg_keys[] = {
    KS("camera", "source", camera_source),
    KS("camera", "intrinsics", camera_yaml),
    KD("camera", "principal_point_tolerance_px", pp_tolerance_px, 0.0,
       100.0), /* HE_PP_TOLERANCE_MAX_PX */
    {"camera", "format", CFG_FORMAT, offsetof(struct cfg, camera_format), 8, 0, 0},
    KI("camera", "width", camera_width, 16, CFG_MAX_SIDE),
    KI("camera", "height", camera_height, 16, CFG_MAX_SIDE),
    {"camera", "downscale", CFG_DOWNSCALE, offsetof(struct cfg, camera_downscale), 0, 0, 0},
    {"camera", "decode", CFG_DECODE, offsetof(struct cfg, camera_decode), 0, 0, 0},
    KD("camera", "fps", camera_fps, 1.0, 240.0),
    KD("camera", "keep_fps", keep_fps, 1.0, 240.0),
    KD("camera", "fast_keep_fps", fast_keep_fps, 0.0, 240.0),
    KD("camera", "fast_step_deg", fast_step_deg, 0.5, 30.0),
    KD("camera", "fast_keep_s", fast_keep_s, 0.0, 120.0),
    KS("tracker", "source", tracker_source),
    KI("tracker", "port", tracker_port, 1, 65535),
    KS("tracker", "multicast_group", tracker_group),
    KS("tracker", "bind", tracker_bind),
    KI("tracker", "body", tracker_body, 0, CFG_MAX_BODY),
    KD("tracker", "rate_hz", tracker_rate_hz, 1.0, CFG_MAX_RATE_HZ),
    KD("tracker", "min_quality", min_quality, 0.0, 1.0),
    KD("tracker", "max_gap_s", max_gap_s, 0.001, 1.0),
    KS("console", "footswitch", footswitch),
    KI("console", "footswitch_byte", footswitch_byte, 0, 63),
    KI("console", "footswitch_bit", footswitch_bit, 0, 7),
    KI("console", "footswitch_active_low", footswitch_active_low, 0, 1),
    KU("console", "camera_head", camera_head),
    KS("lcm", "url", lcm_url),
    KS("lcm", "command_channel", command_channel),
    KS("lcm", "result_channel", result_channel),
    KS("lcm", "status_channel", status_channel),
    KD("lcm", "status_hz", status_hz, 1.0, 100.0),
    KD("lcm", "command_rate", command_rate, 0.01, 100.0),
    KD("lcm", "command_burst", command_burst, 1.0, 100.0),
    KD("calibration", "window_s", window_s, 1.0, CFG_MAX_WINDOW_S),
    KD("calibration", "min_window_s", min_window_s, 1.0, CFG_MAX_WINDOW_S),
    KD("calibration", "max_window_s", max_window_s, 1.0, CFG_MAX_WINDOW_S),
    KS("calibration", "method", method),
    KS("calibration", "state_dir", state_dir),
    KI("calibration", "seed", seed, 0, 2147483647),
    KI("calibration", "sfm_threads", sfm_threads, 1, 16),
    KI("calibration", "refine", refine, 0, 1),
    KI("calibration", "pipeline", pipeline, 0, 1),
    KD("calibration", "pipeline_still_deg", pipeline_still_deg, 0.0, 10.0),
    KD("calibration", "pipeline_still_mm", pipeline_still_mm, 0.0, 100.0),
    KD("calibration", "min_tracked_fraction", min_tracked_fraction, 0.0, 1.0),
    KD("calibration", "guide_min_baseline_mm", guide_min_baseline_mm, 0.0, 1000.0),
    KD("calibration", "time_offset_prior_s", time_offset_prior_s, -5.0, 5.0),
    KD("calibration", "time_offset_range_s", time_offset_range_s, 0.01, 5.0),
    KD("calibration", "gate_max_residual_rot_deg", gate_max_residual_rot_deg, 0.01, 180.0),
    KD("calibration", "gate_max_residual_trans_rel", gate_max_residual_trans_rel, 0.001, 100.0),
    KD("calibration", "gate_residual_noise_factor", gate_residual_noise_factor, 0.0, 100.0),
    KD("daemon", "stream_timeout_s", stream_timeout_s, 0.1, 3600.0),
    KD("daemon", "solve_margin_s", solve_margin_s, 0.0, 120.0),
    KD("daemon", "solve_hang_s", solve_hang_s, 0.1, 3600.0),
    /* [check]: the live consistency check (docs/check.md) */
    KI("check", "enable", check_enable, 0, 1),
    KD("check", "pair_dt_s", check_pair_dt_s, 0.03, 1.0),
    KD("check", "min_rot_deg", check_min_rot_deg, 0.1, 45.0),
    KD("check", "interval_s", check_interval_s, 0.1, 60.0),
    KI("check", "window", check_window, 4, 64),
    KI("check", "min_samples", check_min_samples, 2, 64),
    KD("check", "false_alarms_per_hour", check_false_alarms_per_hour, 1e-9, 1.0),
    KD("check", "tracker_rot_sigma_deg", check_tracker_rot_sigma_deg, 0.0, 5.0),
    KD("check", "tracker_pos_sigma_mm", check_tracker_pos_sigma_mm, 0.0, 10.0),
    KI("check", "translation", check_translation, 0, 1),
};

#define CFG_NKEYS (sizeof(cfg_keys) / sizeof(cfg_keys[0]))

void cfg_defaults(struct cfg *c)
{
	memset(c, 0, sizeof(*c));
	snprintf(c->camera_source, sizeof(c->camera_source), "v4l2:/dev/video0");
	snprintf(c->camera_format, sizeof(c->camera_format), "auto");
	c->camera_width = 640;
	c->camera_height = 480;
	c->camera_downscale = CFG_DOWNSCALE_AUTO;
	c->camera_decode = CFG_DECODE_DEFERRED;
	c->camera_fps = 30.0;
	c->pp_tolerance_px = HE_PP_TOLERANCE_PX;
	c->keep_fps = 15.0;
	c->fast_keep_fps = 30.0;
	c->fast_step_deg = 3.0;
	c->fast_keep_s = 10.0;
	snprintf(c->tracker_source, sizeof(c->tracker_source), "dtrack");
	c->tracker_port = 5000;
	c->tracker_body = 0;
	c->tracker_rate_hz = 60.0;
	c->min_quality = 0.5;
	c->max_gap_s = 0.1;
	snprintf(c->footswitch, sizeof(c->footswitch), "none");
	c->footswitch_byte = 1;
	c->footswitch_bit = 0;
	snprintf(c->lcm_url, sizeof(c->lcm_url), "udpm://239.255.76.67:7667?ttl=0");
	snprintf(c->command_channel, sizeof(c->command_channel), "HANDEYE_COMMAND");
	snprintf(c->result_channel, sizeof(c->result_channel), "HANDEYE_RESULT");
	snprintf(c->status_channel, sizeof(c->status_channel), "HANDEYE_STATUS");
	c->status_hz = 2.0;
	c->command_rate = 2.0;
	c->command_burst = 5.0;
	c->window_s = 20.0;
	c->min_window_s = 3.0;
	c->max_window_s = 25.0;
	snprintf(c->state_dir, sizeof(c->state_dir), "/var/lib/handeyed");
	c->seed = 1;
	c->sfm_threads = 2;
	c->refine = 1;
	c->pipeline = 1;
	c->pipeline_still_deg = 0.5;
	c->pipeline_still_mm = 1.0;
	c->min_tracked_fraction = 0.5;
	c->guide_min_baseline_mm = 3.0;
	c->time_offset_prior_s = 0.0;
	c->time_offset_range_s = 0.5;
	he_solve_options so; /* the gate's defaults are the solver's */
	he_solve_options_init(&so);
	c->gate_max_residual_rot_deg = so.gate_max_residual_rot_deg;
	c->gate_max_residual_trans_rel = so.gate_max_residual_trans_rel;
	c->gate_residual_noise_factor = so.gate_residual_noise_factor;
	c->stream_timeout_s = 5.0;
	c->solve_hang_s = 60.0;
	c->check_enable = 1;
	c->check_pair_dt_s = 0.067;
	c->check_min_rot_deg = 2.0;
	c->check_interval_s = 0.5;
	c->check_window = 24;
	c->check_min_samples = 8;
	c->check_false_alarms_per_hour = 1e-3;
	c->check_tracker_rot_sigma_deg = 0.05;
	c->check_tracker_pos_sigma_mm = 0.1;
	c->check_translation = 1;
	c->solve_margin_s = 10.0;
}

/* Parse state shared by the reader and the handler. */
struct cfg_parse {
	struct cfg *c;
	const char *name;    /* file name for messages */
	const char *text;    /* cfg_load_string: remaining text */
	FILE *f;             /* cfg_load: the file */
	int line;            /* lines read so far = line of the current key */
	int seen[CFG_NKEYS]; /* line where each key was set, 0 if not */
	char *err;
	size_t errlen;
	int failed;
	int fail_line; /* line of the recorded error */
};

/* Records the first error only ("NAME:LINE: what"). */
static void cfg_error(struct cfg_parse *p, int line, const char *what)
{
	if (p->failed) {
		return;
	}
	p->failed = 1;
	p->fail_line = line;
	if (p->err && p->errlen) {
		snprintf(p->err, p->errlen, "%s:%d: %s", p->name, line, what);
	}
}

static int cfg_parse_double(const char *v, double *ret)
{
	char *end;
	errno = 0;
	double d = strtod(v, &end);
	if (end == v || *end != '\0' || errno == ERANGE || !isfinite(d)) {
		return -EINVAL;
	}
	*ret = d;
	return 0;
}

static int cfg_parse_usbid(const char *v, struct cfg_usbid *ret)
{
	unsigned vid, pid;
	char tail;
	if (!strcasecmp(v, "none") || !strcmp(v, "")) {
		ret->vid = 0;
		ret->pid = 0;
		return 0;
	}
	if (strlen(v) != 9 || v[4] != ':' || sscanf(v, "%4x:%4x%c", &vid, &pid, &tail) != 2) {
		return -EINVAL;
	}
	ret->vid = (uint16_t)vid;
	ret->pid = (uint16_t)pid;
	return 0;
}

static int cfg_parse_downscale(const char *v, int *ret)
{
	if (!strcmp(v, "auto")) {
		*ret = CFG_DOWNSCALE_AUTO;
		return 0;
	}
	if (!strcmp(v, "1") || !strcmp(v, "2") || !strcmp(v, "4") || !strcmp(v, "8")) {
		*ret = v[0] - '0';
		return 0;
	}
	return -EINVAL;
}

/* Stores value v for key k into p->c; returns 0 or writes an error. */
static int cfg_store(struct cfg_parse *p, const struct cfg_key *k, const char *v)
{
	char *field = (char *)p->c + k->offset;
	char msg[CFG_STR_MAX + 128];
	double d;

	switch (k->type) {
	case CFG_STRING:
		if (strlen(v) >= k->size) {
			snprintf(msg, sizeof(msg), "[%s] %s: value longer than %zu bytes",
			         k->section, k->name, k->size - 1);
			goto bad;
		}
		memcpy(field, v, strlen(v) + 1);
		return 0;
	case CFG_FORMAT:
		if (strcmp(v, "auto") && strcmp(v, "GREY") && strcmp(v, "YUYV") &&
		    strcmp(v, "MJPG")) {
			snprintf(msg, sizeof(msg),
			         "[%s] %s: '%.64s' is not auto, GREY, YUYV or MJPG", k->section,
			         k->name, v);
			goto bad;
		}
		snprintf(field, k->size, "%s", v);
		return 0;
	case CFG_DOWNSCALE:
		if (cfg_parse_downscale(v, (int *)field) < 0) {
			snprintf(msg, sizeof(msg), "[%s] %s: '%.64s' is not auto, 1, 2, 4 or 8",
			         k->section, k->name, v);
			goto bad;
		}
		return 0;
	case CFG_DECODE:
		if (strcmp(v, "deferred") && strcmp(v, "capture")) {
			snprintf(msg, sizeof(msg), "[%s] %s: '%.64s' is not deferred or capture",
			         k->section, k->name, v);
			goto bad;
		}
		*(int *)field = strcmp(v, "deferred") ? CFG_DECODE_CAPTURE : CFG_DECODE_DEFERRED;
		return 0;
	case CFG_USBID:
		if (cfg_parse_usbid(v, (struct cfg_usbid *)field) < 0) {
			snprintf(msg, sizeof(msg),
			         "[%s] %s: '%.64s' is not VID:PID (4 hex digits each) or none",
			         k->section, k->name, v);
			goto bad;
		}
		return 0;
	case CFG_DOUBLE:
	case CFG_INT:
		if (cfg_parse_double(v, &d) < 0 && !(k->type == CFG_INT && !strncmp(v, "0x", 2))) {
			snprintf(msg, sizeof(msg), "[%s] %s: '%.64s' is not a number", k->section,
			         k->name, v);
			goto bad;
		}
		if (k->type == CFG_INT) {
			char *end;
			errno = 0;
			long l = strtol(v, &end, 0);
			if (*end != '\0' || errno == ERANGE) {
				snprintf(msg, sizeof(msg), "[%s] %s: '%.64s' is not an integer",
				         k->section, k->name, v);
				goto bad;
			}
			d = (double)l;
		}
		if (d < k->min || d > k->max) {
			snprintf(msg, sizeof(msg), "[%s] %s: %.64s is outside [%g, %g]", k->section,
			         k->name, v, k->min, k->max);
			goto bad;
		}
		if (k->type == CFG_INT) {
			*(int *)field = (int)d;
		} else {
			*(double *)field = d;
		}
		return 0;
	}
	snprintf(msg, sizeof(msg), "[%s] %s: internal error", k->section, k->name);
bad:
	cfg_error(p, p->line, msg);
	return -EINVAL;
}

/* inih handler: one key; 0 stops nothing but makes ini_parse report the line. */
static int cfg_handler(void *user, const char *section, const char *name, const char *value)
{
	struct cfg_parse *p = user;
	char msg[256];

	for (size_t i = 0; i < CFG_NKEYS; i++) {
		const struct cfg_key *k = &cfg_keys[i];
		if (strcmp(k->section, section) || strcmp(k->name, name)) {
			continue;
		}
		if (p->seen[i]) {
			snprintf(msg, sizeof(msg), "[%s] %s: set again (first on line %d)", section,
			         name, p->seen[i]);
			cfg_error(p, p->line, msg);
			return 0;
		}
		p->seen[i] = p->line;
		return cfg_store(p, k, value) == 0;
	}
	snprintf(msg, sizeof(msg), "unknown key '%.64s' in section [%.64s]", name, section);
	cfg_error(p, p->line, msg);
	return 0;
}

/* ini_reader over a FILE or a string, counting lines. */
static char *cfg_reader(char *str, int num, void *stream)
{
	struct cfg_parse *p = stream;
	if (p->f) {
		if (!fgets(str, num, p->f)) {
			return NULL;
		}
	} else {
		if (!p->text || !*p->text) {
			return NULL;
		}
		const char *nl = strchr(p->text, '\n');
		size_t n = nl ? (size_t)(nl - p->text) + 1 : strlen(p->text);
		if (n > (size_t)num - 1) {
			n = (size_t)num - 1;
		}
		memcpy(str, p->text, n);
		str[n] = '\0';
		p->text += n;
	}
	p->line++;
	return str;
}

/* The index of a key in cfg_keys (for cross-checks naming its line). */
static int cfg_key_line(const struct cfg_parse *p, const char *section, const char *name)
{
	for (size_t i = 0; i < CFG_NKEYS; i++) {
		if (!strcmp(cfg_keys[i].section, section) && !strcmp(cfg_keys[i].name, name)) {
			return p->seen[i];
		}
	}
	return 0;
}

/* Checks between keys; names the line of the later of the two keys. */
static void cfg_cross_check(struct cfg_parse *p)
{
	const struct cfg *c = p->c;
	int lw = cfg_key_line(p, "calibration", "window_s");
	int lmin = cfg_key_line(p, "calibration", "min_window_s");
	int lmax = cfg_key_line(p, "calibration", "max_window_s");
	int lk = cfg_key_line(p, "camera", "keep_fps");
	int lf = cfg_key_line(p, "camera", "fps");

	if (c->min_window_s > c->window_s || c->window_s > c->max_window_s) {
		int line = lw > lmin ? lw : lmin;
		line = line > lmax ? line : lmax;
		cfg_error(p, line, "[calibration] needs min_window_s <= window_s <= max_window_s");
	}
	if (c->keep_fps > c->camera_fps) {
		cfg_error(p, lk > lf ? lk : lf, "[camera] keep_fps is larger than fps");
	}
	int ld = cfg_key_line(p, "camera", "downscale");
	int lwh = cfg_key_line(p, "camera", "width");
	int lh = cfg_key_line(p, "camera", "height");
	lwh = lwh > lh ? lwh : lh;
	if (c->camera_downscale != CFG_DOWNSCALE_AUTO &&
	    (c->camera_width % c->camera_downscale || c->camera_height % c->camera_downscale)) {
		cfg_error(p, ld > lwh ? ld : lwh,
		          "[camera] downscale does not divide width and height");
	}
	if (!c->camera_source[0]) {
		cfg_error(p, cfg_key_line(p, "camera", "source"), "[camera] source is empty");
	}
	if (!c->tracker_source[0]) {
		cfg_error(p, cfg_key_line(p, "tracker", "source"), "[tracker] source is empty");
	}
	if (!c->lcm_url[0] || !c->command_channel[0] || !c->result_channel[0] ||
	    !c->status_channel[0]) {
		cfg_error(p, p->line, "[lcm] url and channel names must not be empty");
	}
	if (!c->state_dir[0]) {
		cfg_error(p, cfg_key_line(p, "calibration", "state_dir"),
		          "[calibration] state_dir is empty");
	}
}

/* Runs the parse over p (file or string) and commits to *ret on success. */
static int cfg_run(struct cfg_parse *p, struct cfg *ret)
{
	int rc = ini_parse_stream(cfg_reader, p, cfg_handler, p);
	if (rc > 0 && (!p->failed || rc < p->fail_line)) {
		/* a line inih itself refused, before any error of ours */
		p->failed = 0;
		cfg_error(p, rc, "syntax error (expected [section] or key = value)");
	}
	if (rc < 0 && !p->failed) {
		cfg_error(p, p->line, "out of memory");
	}
	if (!p->failed) {
		cfg_cross_check(p);
	}
	if (p->failed) {
		return -EINVAL;
	}
	*ret = *p->c;
	return 0;
}

int cfg_load(const char *path, struct cfg *ret, char *err, size_t errlen)
{
	struct cfg c;
	struct cfg_parse p = {.c = &c, .name = path, .err = err, .errlen = errlen};
	int rc;

	cfg_defaults(&c);
	p.f = fopen(path, "re");
	if (!p.f) {
		rc = -errno;
		if (err && errlen) {
			snprintf(err, errlen, "%s: %s", path, strerror(errno));
		}
		return rc;
	}
	rc = cfg_run(&p, ret);
	fclose(p.f);
	return rc;
}

int cfg_load_string(const char *text, const char *name, struct cfg *ret, char *err, size_t errlen)
{
	struct cfg c;
	struct cfg_parse p = {.c = &c, .name = name, .text = text, .err = err, .errlen = errlen};

	cfg_defaults(&c);
	return cfg_run(&p, ret);
}

size_t cfg_frame_capacity(const struct cfg *c)
{
	double extra = cfg_fast_fps(c) - c->keep_fps; /* frames beyond keep_fps for fast motion */
	return (size_t)ceil((c->max_window_s + c->solve_margin_s) * c->keep_fps +
	                    (extra > 0 ? extra * c->fast_keep_s : 0.0)) +
	       2;
}

double cfg_fast_fps(const struct cfg *c)
{
	double f = c->fast_keep_fps < c->camera_fps ? c->fast_keep_fps : c->camera_fps;
	return f > c->keep_fps ? f : c->keep_fps;
}

int cfg_downscale_for(const struct cfg *c, int width, int height)
{
	if (c->camera_downscale != CFG_DOWNSCALE_AUTO) {
		return c->camera_downscale;
	}
	return cam_downscale_auto(width, height, CFG_SFM_MIN_WIDTH);
}

size_t cfg_frame_pixels(const struct cfg *c)
{
	int s = cfg_downscale_for(c, c->camera_width, c->camera_height);
	return (size_t)(c->camera_width / s) * (size_t)(c->camera_height / s);
}

/* Writes the one-line reason of a failure to err. */
static void cfg_say(char *err, size_t errlen, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

static void cfg_say(char *err, size_t errlen, const char *fmt, ...)
{
	va_list ap;
	if (!err || !errlen) {
		return;
	}
	va_start(ap, fmt);
	vsnprintf(err, errlen, fmt, ap);
	va_end(ap);
}

int cfg_intrinsics_for(const he_camera *yaml, int full_width, int full_height, int scale,
                       he_camera *ret, char *err, size_t errlen)
{
	if (scale != 1 && scale != 2 && scale != 4 && scale != 8) {
		cfg_say(err, errlen, "downscale %d is not 1, 2, 4 or 8", scale);
		return -EINVAL;
	}
	int w = full_width / scale, h = full_height / scale;
	if (yaml->width == w && yaml->height == h) {
		*ret = *yaml; /* already for the delivered size (also scale 1) */
		return 0;
	}
	if (yaml->width != full_width || yaml->height != full_height) {
		cfg_say(err, errlen,
		        "intrinsics are for %dx%d, but the camera delivers %dx%d (%dx%d / %d): "
		        "calibrate the camera at its size",
		        yaml->width, yaml->height, w, h, full_width, full_height, scale);
		return -EINVAL;
	}
	he_camera k = *yaml;
	double s = (double)scale;
	k.width = w;
	k.height = h;
	k.fx = yaml->fx / s;
	k.fy = yaml->fy / s;
	k.cx = (yaml->cx + 0.5) / s - 0.5;
	k.cy = (yaml->cy + 0.5) / s - 0.5;
	*ret = k;
	return 0;
}

size_t cfg_pose_capacity(const struct cfg *c)
{
	return (size_t)ceil((c->max_window_s + c->solve_margin_s) * c->tracker_rate_hz * 1.25) + 16;
}

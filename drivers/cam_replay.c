/*
 * cam_replay.c: the "replay:SESSION_DIR" camera. Serves a session's frames
 * (rgb.txt + rgb/NNN.png, TUM RGB-D layout) on the recorded timeline in real
 * time: frame i is due at start + (t_i - t_0), where start is the time of
 * cam_open(); cam_fd() is a timerfd armed for the next due frame. A frame
 * whose PNG is missing, corrupt or of another size than the first is
 * counted in errors and skipped (its index is then missing from the
 * sequence). A frame due before the cam_skip_until() time is counted in
 * skipped without reading its PNG. rgb.txt lines whose timestamp does not
 * increase are dropped and counted too; a line that does not parse fails
 * cam_open() naming the line. With a downscale, frames are block averages
 * of scale x scale pixels (as the V4L2 backend does for raw formats).
 */
#include <errno.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/timerfd.h>
#include <unistd.h>

#include "drivers/cam_private.h"
#include "drivers/imgconv.h"

#define REPLAY_MAX_FILE (64u << 20) /* largest rgb.txt accepted */
#define REPLAY_MAX_FRAMES 1000000
#define NS_PER_S 1000000000LL

struct entry {
	double t;
	const char *rel; /* path relative to the session, inside text */
};

struct replay_cam {
	struct cam base;
	char dir[PATH_MAX / 2];
	char path[PATH_MAX]; /* scratch for one frame's path */
	char *text;          /* rgb.txt, NUL-separated in place */
	struct entry *e;
	size_t n, idx;
	int width, height; /* of the PNGs */
	int scale;         /* delivered frames are width/scale x height/scale */
	uint8_t *full;     /* the PNG before downscaling (scale > 1 only) */
	uint8_t *gray;
	int64_t start_ns;
	int ended;
};

/* Reads dir/rgb.txt into r->text (NUL-terminated). */
static int load_text(struct replay_cam *r, const struct cam_config *cfg)
{
	char p[PATH_MAX + 16];
	struct stat sb;
	snprintf(p, sizeof(p), "%s/rgb.txt", r->dir);
	FILE *f = fopen(p, "rb");
	if (!f) {
		int rc = -errno;
		cam_open_error(cfg, "%s: %s", p, strerror(-rc));
		return rc;
	}
	int rc = -EBADMSG;
	if (fstat(fileno(f), &sb) < 0 || (uint64_t)sb.st_size > REPLAY_MAX_FILE) {
		cam_open_error(cfg, "%s: unreadable or larger than %u bytes", p, REPLAY_MAX_FILE);
		goto out;
	}
	rc = -ENOMEM;
	r->text = malloc((size_t)sb.st_size + 1);
	if (!r->text) {
		goto out;
	}
	size_t got = fread(r->text, 1, (size_t)sb.st_size, f);
	r->text[got] = '\0';
	rc = strlen(r->text) == got ? 0 : -EBADMSG;
	if (rc < 0) {
		cam_open_error(cfg, "%s: contains a NUL byte", p);
	}
out:
	fclose(f);
	return rc;
}

/* A path inside the session: relative, no "..", sane characters. */
static int safe_rel(const char *s)
{
	if (!*s || s[0] == '/' || strstr(s, "..") || strlen(s) >= PATH_MAX / 2) {
		return 0;
	}
	for (const char *c = s; *c; c++) {
		if ((unsigned char)*c < ' ') {
			return 0;
		}
	}
	return 1;
}

/* Parses one line (already NUL-terminated) into e. 1 entry, 0 blank, -EBADMSG. */
static int parse_line(char *line, struct entry *e)
{
	char *end = NULL;
	while (*line == ' ' || *line == '\t') {
		line++;
	}
	size_t n = strlen(line);
	while (n && (line[n - 1] == '\r' || line[n - 1] == ' ' || line[n - 1] == '\t')) {
		line[--n] = '\0';
	}
	if (!*line || *line == '#') {
		return 0;
	}
	double t = strtod(line, &end);
	if (end == line || (*end != ' ' && *end != '\t') || t != t || t < 0 || t > 1e12) {
		return -EBADMSG;
	}
	while (*end == ' ' || *end == '\t') {
		end++;
	}
	if (!safe_rel(end) || strpbrk(end, " \t")) {
		return -EBADMSG;
	}
	*e = (struct entry){.t = t, .rel = end};
	return 1;
}

/* Splits rgb.txt into entries, dropping non-increasing timestamps. */
static int parse_index(struct replay_cam *r, const struct cam_config *cfg)
{
	size_t lines = 1;
	for (const char *c = r->text; *c; c++) {
		lines += *c == '\n';
	}
	if (lines > REPLAY_MAX_FRAMES) {
		cam_open_error(cfg, "%s/rgb.txt: more than %d lines", r->dir, REPLAY_MAX_FRAMES);
		return -EBADMSG;
	}
	r->e = calloc(lines, sizeof(*r->e));
	if (!r->e) {
		return -ENOMEM;
	}
	char *save = NULL;
	int lineno = 0;
	for (char *line = r->text; line; line = save) {
		save = strchr(line, '\n');
		if (save) {
			*save++ = '\0';
		}
		lineno++;
		struct entry e;
		int rc = parse_line(line, &e);
		if (rc < 0) {
			cam_open_error(cfg, "%s/rgb.txt:%d: not 'timestamp relative/path.png'",
			               r->dir, lineno);
			return rc;
		}
		if (rc == 0) {
			continue;
		}
		if (r->n && e.t <= r->e[r->n - 1].t) {
			r->base.stats.errors++;
			cam_note(&r->base, "%s/rgb.txt:%d: timestamp does not increase, dropped",
			         r->dir, lineno);
			continue;
		}
		r->e[r->n++] = e;
	}
	if (!r->n) {
		cam_open_error(cfg, "%s/rgb.txt: no frames", r->dir);
		return -ENODATA;
	}
	return 0;
}

static void frame_path(struct replay_cam *r, size_t i)
{
	/* Both parts are shorter than PATH_MAX / 2 (checked at open). */
	size_t a = strnlen(r->dir, PATH_MAX / 2), b = strnlen(r->e[i].rel, PATH_MAX / 2);
	memcpy(r->path, r->dir, a);
	r->path[a] = '/';
	memcpy(r->path + a + 1, r->e[i].rel, b);
	r->path[a + 1 + b] = '\0';
}

/* Frame size: cfg's, else the first frame with a readable PNG header. */
static int pick_size(struct replay_cam *r, const struct cam_config *cfg)
{
	if (cfg->width > 0 && cfg->height > 0) {
		r->width = cfg->width;
		r->height = cfg->height;
		return 0;
	}
	for (size_t i = 0; i < r->n; i++) {
		frame_path(r, i);
		if (imgconv_png_size(r->path, &r->width, &r->height) == 0 &&
		    r->width <= CAM_MAX_SIDE && r->height <= CAM_MAX_SIDE) {
			return 0;
		}
	}
	cam_open_error(cfg, "%s: no frame in rgb.txt is a readable PNG", r->dir);
	return -EBADMSG;
}

/* The downscale factor (cfg's, or auto for the frame size) and the geometry. */
static int pick_scale(struct replay_cam *r, const struct cam_config *cfg)
{
	int s = cfg->downscale == 0 ? 1 : cfg->downscale;
	if (s == CAM_DOWNSCALE_AUTO && cfg->min_width > 0) {
		s = cam_downscale_fit(r->width, r->height, cfg->min_width, cfg->max_pixels);
	}
	if (s != 1 && s != 2 && s != 4 && s != 8) {
		cam_open_error(cfg, "downscale %d: must be 1, 2, 4, 8 or auto with min_width > 0",
		               cfg->downscale);
		return -EINVAL;
	}
	if (r->width % s || r->height % s) {
		cam_open_error(cfg, "%s: %dx%d is not divisible by downscale %d", r->dir, r->width,
		               r->height, s);
		return -EINVAL;
	}
	r->scale = s;
	r->base.geom = (struct cam_geometry){.device_width = r->width,
	                                     .device_height = r->height,
	                                     .scale = s,
	                                     .width = r->width / s,
	                                     .height = r->height / s};
	return 0;
}

static int64_t due_ns(const struct replay_cam *r, size_t i)
{
	return r->start_ns + (int64_t)((r->e[i].t - r->e[0].t) * (double)NS_PER_S + 0.5);
}

/* Arms the timer for frame idx (or for the end, once). */
static void arm(struct replay_cam *r)
{
	int64_t t = r->idx < r->n ? due_ns(r, r->idx) : 1;
	struct itimerspec its = {.it_value = {t / NS_PER_S, t % NS_PER_S}};
	if (r->ended) {
		its.it_value = (struct timespec){0, 0};
	}
	timerfd_settime(r->base.fd, TFD_TIMER_ABSTIME, &its, NULL);
}

/* Loads frame i into r->gray (through r->full when downscaling). */
static int load(struct replay_cam *r, size_t i)
{
	frame_path(r, i);
	uint8_t *dst = r->scale > 1 ? r->full : r->gray;
	int rc = imgconv_png_read_gray(r->path, dst, r->width, r->height, r->width);
	if (rc == 0 && r->scale > 1) {
		imgconv_grey_copy(r->full, r->width, r->width, r->height, r->gray,
		                  r->width / r->scale, r->scale);
	}
	if (rc == -ERANGE) {
		cam_note(&r->base, "%s: not %dx%d like the session, skipped", r->path, r->width,
		         r->height);
	} else if (rc < 0) {
		cam_note(&r->base, "%s: %s, skipped", r->path,
		         rc == -ENOENT ? "missing" : "not a readable PNG");
	}
	return rc;
}

static int replay_read(struct cam *c, struct cam_frame *ret)
{
	struct replay_cam *r = (struct replay_cam *)c;
	uint64_t ticks;
	if (read(c->fd, &ticks, sizeof(ticks)) < 0 && errno != EAGAIN) {
		return -errno;
	}
	int64_t now = cam_now_ns();
	while (r->idx < r->n && due_ns(r, r->idx) <= now) {
		size_t i = r->idx++;
		if (cam_skip(c, due_ns(r, i))) {
			continue; /* before the consumer's next keep: PNG not read */
		}
		if (load(r, i) < 0) {
			c->stats.errors++;
			continue;
		}
		*ret = (struct cam_frame){.mono_ns = due_ns(r, i),
		                          .cam_ts = r->e[i].t,
		                          .sequence = (uint32_t)i,
		                          .width = r->width / r->scale,
		                          .height = r->height / r->scale,
		                          .stride = r->width / r->scale,
		                          .gray = r->gray,
		                          .ts_source = CAM_TS_UNKNOWN,
		                          .fourcc = 0,
		                          .scale = r->scale};
		c->stats.frames++;
		arm(r);
		return 1;
	}
	if (r->idx >= r->n) {
		r->ended = 1;
		arm(r);
		return -ENODATA;
	}
	arm(r);
	return 0;
}

static void replay_close(struct cam *c)
{
	struct replay_cam *r = (struct replay_cam *)c;
	if (!r) {
		return;
	}
	if (r->base.fd >= 0) {
		close(r->base.fd);
	}
	free(r->gray);
	free(r->full);
	free(r->e);
	free(r->text);
	free(r);
}

static int replay_open(const char *arg, const struct cam_config *cfg, struct cam **ret)
{
	if (strlen(arg) >= PATH_MAX / 2) {
		cam_open_error(cfg, "session path too long");
		return -ENAMETOOLONG;
	}
	struct replay_cam *r = calloc(1, sizeof(*r));
	if (!r) {
		return -ENOMEM;
	}
	r->base.ops = &cam_replay_ops;
	snprintf(r->dir, sizeof(r->dir), "%s", arg);
	r->base.fd = timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC);
	int rc = r->base.fd < 0 ? -errno : 0;
	rc = rc < 0 ? rc : load_text(r, cfg);
	rc = rc < 0 ? rc : parse_index(r, cfg);
	rc = rc < 0 ? rc : pick_size(r, cfg);
	rc = rc < 0 ? rc : pick_scale(r, cfg);
	if (rc == 0) {
		size_t px = (size_t)r->width * (size_t)r->height;
		r->gray = malloc(px / ((size_t)r->scale * (size_t)r->scale));
		r->full = r->scale > 1 ? malloc(px) : NULL;
		rc = r->gray && (r->scale == 1 || r->full) ? 0 : -ENOMEM;
	}
	if (rc < 0) {
		replay_close(&r->base);
		return rc;
	}
	r->start_ns = cam_now_ns();
	arm(r);
	*ret = &r->base;
	return 0;
}

const struct cam_ops cam_replay_ops = {
    .name = "replay",
    .open = replay_open,
    .read = replay_read,
    .close = replay_close,
};

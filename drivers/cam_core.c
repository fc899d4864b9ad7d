/*
 * cam_core.c: the camera registry and the calls of camera.h that every
 * backend shares.
 */
#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

#include "drivers/cam_private.h"

#define CAM_NAME_MAX 32 /* longest backend name in a spec */

/* The backends, picked by the spec's prefix. */
static const struct cam_ops *const cam_registry[] = {
    &cam_v4l2_ops,
    &cam_v4l2_fake_ops,
    &cam_replay_ops,
    NULL,
};

int64_t cam_now_ns(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

void cam_note(struct cam *c, const char *fmt, ...)
{
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(c->last_error, sizeof(c->last_error), fmt, ap);
	va_end(ap);
}

void cam_open_error(const struct cam_config *cfg, const char *fmt, ...)
{
	if (!cfg || !cfg->err || !cfg->err_len) {
		return;
	}
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(cfg->err, cfg->err_len, fmt, ap);
	va_end(ap);
}

int cam_open(const char *spec, const struct cam_config *cfg, struct cam **ret)
{
	static const struct cam_config defaults;
	const char *colon = spec ? strchr(spec, ':') : NULL;
	if (!cfg) {
		cfg = &defaults;
	}
	if (!colon || colon == spec || colon - spec >= CAM_NAME_MAX || !colon[1]) {
		cam_open_error(cfg, "camera spec '%s' is not NAME:ARG", spec ? spec : "(null)");
		return -EINVAL;
	}
	for (const struct cam_ops *const *o = cam_registry; *o; o++) {
		if (strlen((*o)->name) == (size_t)(colon - spec) &&
		    !strncmp((*o)->name, spec, (size_t)(colon - spec))) {
			struct cam *c = NULL;
			int rc = (*o)->open(colon + 1, cfg, &c);
			if (rc < 0) {
				return rc;
			}
			c->ops = *o;
			*ret = c;
			return 0;
		}
	}
	cam_open_error(cfg, "unknown camera backend in '%s' (v4l2, v4l2-fake, replay)", spec);
	return -EINVAL;
}

int cam_fd(const struct cam *c)
{
	return c->fd;
}

int cam_read(struct cam *c, struct cam_frame *ret)
{
	int rc = c->ops->read(c, ret);
	if (rc == 1) {
		c->last_mono_ns = ret->mono_ns;
	}
	return rc;
}

void cam_skip_until(struct cam *c, int64_t mono_ns)
{
	c->skip_until_ns = mono_ns;
}

int cam_skip(struct cam *c, int64_t mono_ns)
{
	if (mono_ns >= c->skip_until_ns || mono_ns < c->last_mono_ns) {
		return 0;
	}
	c->stats.skipped++;
	return 1;
}

void cam_geometry(const struct cam *c, struct cam_geometry *ret)
{
	*ret = c->geom;
}

int cam_downscale_auto(int width, int height, int min_width)
{
	static const int factors[] = {8, 4, 2};
	if (width <= 0 || height <= 0 || min_width <= 0) {
		return 1;
	}
	for (size_t i = 0; i < sizeof(factors) / sizeof(factors[0]); i++) {
		int s = factors[i];
		if (width % s == 0 && height % s == 0 && width / s >= min_width) {
			return s;
		}
	}
	return 1;
}

int cam_downscale_fit(int width, int height, int min_width, size_t max_pixels)
{
	int s = cam_downscale_auto(width, height, min_width);
	if (width <= 0 || height <= 0) {
		return s;
	}
	for (int f = s * 2; f <= CAM_MAX_DOWNSCALE; f *= 2) {
		if (max_pixels == 0 || (size_t)(width / s) * (size_t)(height / s) <= max_pixels) {
			break;
		}
		if (width % f == 0 && height % f == 0) {
			s = f;
		}
	}
	return s;
}

void cam_stats(const struct cam *c, struct cam_stats *ret)
{
	*ret = c->stats;
}

const char *cam_last_error(const struct cam *c)
{
	return c->last_error;
}

const char *cam_backend(const struct cam *c)
{
	return c->ops->name;
}

void cam_close(struct cam *c)
{
	if (!c) {
		return;
	}
	c->ops->close(c);
}

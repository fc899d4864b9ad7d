/*
 * cam_private.h: what camera backends share (not for users of camera.h).
 * A backend embeds struct cam as its first member and provides an ops table;
 * cam_core.c holds the NULL-terminated registry that cam_open() searches.
 */
#ifndef HE_CAM_PRIVATE_H
#define HE_CAM_PRIVATE_H

#include "drivers/camera.h"

#define CAM_ERROR_LEN 160

struct cam_ops {
	const char *name; /* spec prefix before the ':' ("v4l2", "replay") */
	/* Opens a camera for arg (the spec after the ':'); cfg is never NULL. */
	int (*open)(const char *arg, const struct cam_config *cfg, struct cam **ret);
	/* cam_read() of camera.h. */
	int (*read)(struct cam *c, struct cam_frame *ret);
	/* Frees everything the backend allocated, including c itself. */
	void (*close)(struct cam *c);
};

struct cam {
	const struct cam_ops *ops;
	int fd; /* what cam_fd() returns */
	struct cam_stats stats;
	int64_t skip_until_ns;    /* cam_skip_until(): 0 skips nothing */
	int64_t last_mono_ns;     /* mono_ns of the last frame cam_read() returned */
	struct cam_geometry geom; /* cam_geometry(): set by the backend at open */
	char last_error[CAM_ERROR_LEN];
};

extern const struct cam_ops cam_v4l2_ops;
extern const struct cam_ops cam_v4l2_fake_ops;
extern const struct cam_ops cam_replay_ops;

/* Records a counted problem for cam_last_error(). */
void cam_note(struct cam *c, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* Writes an open failure's reason to cfg->err, if set. */
void cam_open_error(const struct cam_config *cfg, const char *fmt, ...)
    __attribute__((format(printf, 2, 3)));

/*
 * 1 if a frame of this mono_ns falls before the cam_skip_until() time (and
 * not before the last frame returned): it is then counted in stats.skipped
 * and the backend requeues it undecoded.
 */
int cam_skip(struct cam *c, int64_t mono_ns);

/* CLOCK_MONOTONIC now, ns. */
int64_t cam_now_ns(void);

#endif

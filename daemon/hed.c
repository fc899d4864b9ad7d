/*
 * hed.c: handeyed's poll loop, devices, rings, signals, status timer and
 * sd_notify (hed.h). Commands and calibrations are in hed_calib.c.
 */
#include <errno.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <fcntl.h>
#include <sys/file.h>
#include <sys/signalfd.h>
#include <sys/stat.h>
#include <sys/timerfd.h>
#include <syslog.h>
#include <systemd/sd-daemon.h>
#include <time.h>
#include <unistd.h>

#include "daemon/hed_private.h"

#define HED_FIXED_FDS 7 /* signal, timer, worker, lcm, camera, tracker, foot switch */
#define HED_MAX_FDS (HED_FIXED_FDS + CON_MAX_POLLFDS)
#define HED_FRAME_ALIGN 64
#define HED_XSTR(x) #x
#define HED_STR(x) HED_XSTR(x)
#define HED_MIB (1024.0 * 1024.0)

void hed_log(int prio, const char *fmt, ...)
{
	va_list ap;
	static int journal = -1;
	if (journal < 0) {
		journal = getenv("JOURNAL_STREAM") != NULL;
	}
	if (journal) {
		fprintf(stderr, "<%d>", prio);
	} else {
		fprintf(stderr, "handeyed: ");
	}
	va_start(ap, fmt);
	vfprintf(stderr, fmt, ap);
	va_end(ap);
	fputc('\n', stderr);
}

void hed_log_once(struct hed *h, enum hed_once kind, const char *fmt, ...)
{
	char msg[512];
	va_list ap;
	if (h->once[kind]) {
		return;
	}
	h->once[kind] = 1;
	va_start(ap, fmt);
	vsnprintf(msg, sizeof(msg), fmt, ap);
	va_end(ap);
	hed_log(LOG_WARNING, "%s (further ones are counted in HANDEYE_STATUS, not logged)", msg);
}

void hed_st_config(const struct cfg *c, struct st_config *ret)
{
	he_solve_options o;
	he_solve_options_init(&o);
	ret->command_rate = c->command_rate;
	ret->command_burst = c->command_burst;
	ret->window_s = c->window_s;
	ret->min_window_s = c->min_window_s;
	ret->max_window_s = c->max_window_s;
	ret->sigma_rot_limit_deg = o.gate_max_sigma_rot_deg;
	ret->sigma_trans_limit_mm = o.gate_max_sigma_trans_mm;
}

/* ------------------------------------------------------------ devices */

/* Maps the configured pixel format to a V4L2 fourcc (0: auto). */
static uint32_t hed_fourcc(const char *name)
{
	if (!strcmp(name, "auto")) {
		return 0;
	}
	return (uint32_t)name[0] | (uint32_t)name[1] << 8 | (uint32_t)name[2] << 16 |
	       (uint32_t)name[3] << 24;
}

/* Why the delivered size has the factor it has, for the log line. */
static const char *hed_downscale_why(const struct hed *h)
{
	const struct cam_geometry *g = &h->cam_geom;
	if (h->cfg.camera_downscale != CFG_DOWNSCALE_AUTO) {
		return "as configured";
	}
	if (g->scale > cam_downscale_auto(g->device_width, g->device_height, CFG_SFM_MIN_WIDTH)) {
		return "auto: more, for the frame ring's slot of [camera] width x height";
	}
	return "auto: the largest of 8, 4, 2 dividing the size that keeps the width >= " HED_STR(
	    CFG_SFM_MIN_WIDTH) " for SfM, else 1";
}

/* The log line of a camera open: device size, delivered size, factor and why. */
static void hed_log_camera_open(const struct hed *h)
{
	const struct cam_geometry *g = &h->cam_geom;
	int scaled = h->have_intrinsics && g->scale > 1 && h->intrinsics_file.width != g->width;
	int deferred =
	    g->fourcc == hed_fourcc("MJPG") && h->cfg.camera_decode == CFG_DECODE_DEFERRED;
	hed_log(
	    LOG_INFO, "camera '%s' open (%s): %dx%d, delivered %dx%d (downscale %d, %s)%s%s",
	    h->cfg.camera_source, cam_backend(h->cam), g->device_width, g->device_height, g->width,
	    g->height, g->scale, hed_downscale_why(h), scaled ? "; intrinsics scaled to it" : "",
	    deferred ? "; MJPEG kept compressed, decoded by the worker (decode = deferred)" : "");
}

/*
 * Checks what the camera delivers against the frame ring and the
 * intrinsics, and sets h->intrinsics for the delivered size. 0, or -EINVAL
 * with the reason in err.
 */
static int hed_camera_fits(struct hed *h, const struct cam_geometry *g, char *err, size_t errlen)
{
	if ((size_t)g->width * (size_t)g->height > h->frame_bytes ||
	    g->width > h->cfg.camera_width || g->height > h->cfg.camera_height) {
		snprintf(err, errlen,
		         "it delivers %dx%d (%dx%d / %d), more than the frame ring holds for "
		         "[camera] width x height %dx%d: configure the device's size there",
		         g->width, g->height, g->device_width, g->device_height, g->scale,
		         h->cfg.camera_width, h->cfg.camera_height);
		return -EINVAL;
	}
	if (!h->have_intrinsics) {
		return 0;
	}
	return cfg_intrinsics_for(&h->intrinsics_file, g->device_width, g->device_height, g->scale,
	                          &h->intrinsics, err, errlen);
}

/* Marks stream which not open and schedules its next open; returns the delay, s. */
static double hed_schedule_reopen(struct hed *h, int which)
{
	struct hed_stream *s = &h->s[which];
	double delay = HED_REOPEN_S;
	for (int i = 0; i < s->reopens && delay < HED_REOPEN_MAX_S; i++) {
		delay *= 2.0;
	}
	delay = delay < HED_REOPEN_MAX_S ? delay : HED_REOPEN_MAX_S;
	s->dead = 1;
	s->reopens++;
	s->reopen_ns = h->loop_ns + (int64_t)(delay * NS_PER_S);
	return delay;
}

/*
 * A camera spec or delivered size refused (-EINVAL): logged and written to
 * ret_err (fatal at start); later opens retry it, since the device may have
 * been reconfigured. h->cam must already be closed and NULL.
 */
static int hed_camera_refused(struct hed *h, const char *why, char *ret_err, size_t errlen)
{
	hed_log(LOG_ERR, "camera '%s': %s", h->cfg.camera_source, why);
	snprintf(ret_err, errlen, "camera '%s': %s", h->cfg.camera_source, why);
	hed_schedule_reopen(h, HED_CAM);
	return -EINVAL;
}

/*
 * Opens the camera; -EINVAL (bad spec; delivered size that does not fit the
 * ring or the intrinsics) is fatal at start and written to err; other
 * failures are retried.
 */
static int hed_open_camera(struct hed *h, char *ret_err, size_t errlen)
{
	char err[256] = "";
	int fixed = h->cfg.camera_downscale != CFG_DOWNSCALE_AUTO;
	struct cam_config cc = {
	    .fourcc = hed_fourcc(h->cfg.camera_format),
	    .width = h->cfg.camera_width,
	    .height = h->cfg.camera_height,
	    .fps = (int)lround(h->cfg.camera_fps),
	    .n_buffers = HED_CAM_BUFFERS,
	    .downscale = fixed ? h->cfg.camera_downscale : CAM_DOWNSCALE_AUTO,
	    .min_width = CFG_SFM_MIN_WIDTH,
	    .max_pixels = h->frame_bytes,
	    .compressed = h->cfg.camera_decode == CFG_DECODE_DEFERRED,
	    .max_payload = h->frame_bytes, /* a ring slot; a larger JPEG comes decoded */
	    .err = err,
	    .err_len = sizeof(err),
	};
	int rc = cam_open(h->cfg.camera_source, &cc, &h->cam);
	if (rc == -EINVAL) {
		h->cam = NULL;
		return hed_camera_refused(h, err, ret_err, errlen);
	}
	if (rc < 0) {
		h->cam = NULL;
		double delay = hed_schedule_reopen(h, HED_CAM);
		if (h->s[HED_CAM].reopens == 1 || delay >= HED_REOPEN_MAX_S) {
			hed_log(LOG_WARNING, "camera '%s': %s (%s), retrying in %.0f s",
			        h->cfg.camera_source, err, strerror(-rc), delay);
		}
		return 0;
	}
	cam_geometry(h->cam, &h->cam_geom);
	const struct cam_geometry *g = &h->cam_geom;
	rc = hed_camera_fits(h, g, err, sizeof(err));
	if (rc < 0) {
		cam_close(h->cam);
		h->cam = NULL;
		return hed_camera_refused(h, err, ret_err, errlen);
	}
	h->s[HED_CAM].dead = 0;
	h->s[HED_CAM].eof = 0;
	cam_skip_until(h->cam, h->next_keep_ns);
	hed_log_camera_open(h);
	return 0;
}

/* Opens the tracker; as hed_open_camera. */
static int hed_open_tracker(struct hed *h)
{
	struct trk_config tc = {
	    .port = h->cfg.tracker_port,
	    .mcast_group = h->cfg.tracker_group[0] ? h->cfg.tracker_group : NULL,
	    .bind_addr = h->cfg.tracker_bind[0] ? h->cfg.tracker_bind : NULL,
	    .body = h->cfg.tracker_body,
	};
	int rc = trk_open(h->cfg.tracker_source, &tc, &h->trk);
	if (rc == -EINVAL) {
		hed_log(LOG_ERR, "tracker '%s': bad source or arguments", h->cfg.tracker_source);
		return rc;
	}
	if (rc < 0) {
		h->trk = NULL;
		double delay = hed_schedule_reopen(h, HED_TRK);
		if (h->s[HED_TRK].reopens == 1 || delay >= HED_REOPEN_MAX_S) {
			hed_log(LOG_WARNING, "tracker '%s': %s, retrying in %.0f s",
			        h->cfg.tracker_source, strerror(-rc), delay);
		}
		return 0;
	}
	h->s[HED_TRK].dead = 0;
	h->trk_datagrams = h->trk_no_body = 0; /* the new handle counts from 0 */
	int polled = !strncmp(h->cfg.tracker_source, "ndi", 3);
	h->trk_coalesce_ns = polled ? 0 : (int64_t)(HED_TRK_COALESCE_S * NS_PER_S);
	h->trk_hold_ns = 0;
	hed_log(LOG_INFO, "tracker '%s' open (body %d)", h->cfg.tracker_source,
	        h->cfg.tracker_body);
	return 0;
}

/* Opens the foot switch and the camera-head watcher if configured. */
static void hed_open_console(struct hed *h)
{
	char err[256] = "";
	const char *fs = h->cfg.footswitch;
	if (fs[0] && strcmp(fs, "none")) {
		struct con_switch_config sc = {
		    .report_byte = h->cfg.footswitch_byte,
		    .report_bit = h->cfg.footswitch_bit,
		    .active_low = h->cfg.footswitch_active_low,
		    .err = err,
		    .err_len = sizeof(err),
		};
		int rc = con_switch_open(fs, &sc, &h->fsw);
		if (rc < 0) {
			h->fsw = NULL;
			hed_log(LOG_WARNING, "foot switch '%s': %s (%s), ignoring it", fs, err,
			        strerror(-rc));
		}
	}
	if (h->cfg.camera_head.vid || h->cfg.camera_head.pid) {
		int rc =
		    con_hotplug_open(h->cfg.camera_head.vid, h->cfg.camera_head.pid, &h->hotplug);
		if (rc < 0) {
			h->hotplug = NULL;
			hed_log(LOG_WARNING,
			        "camera head %04x:%04x: hotplug watch unavailable (%s), "
			        "re-mounts will not be detected",
			        h->cfg.camera_head.vid, h->cfg.camera_head.pid, strerror(-rc));
		}
	}
}

/* Allocates the rings and buffers for the configuration (all memory, now). */
static int hed_alloc_rings(struct hed *h)
{
	size_t px = cfg_frame_pixels(&h->cfg); /* the delivered size, not the device's */
	size_t rec = (sizeof(struct pair_frame) + px + HED_FRAME_ALIGN - 1) / HED_FRAME_ALIGN *
	             HED_FRAME_ALIGN;
	size_t pcap = cfg_pose_capacity(&h->cfg);

	h->frame_bytes = px;
	h->frames = ring_new(rec, cfg_frame_capacity(&h->cfg));
	h->poses = ring_new(sizeof(struct pair_pose), pcap);
	h->work = work_new(pcap, cfg_frame_capacity(&h->cfg), px);
	h->status_poses = calloc(pcap, sizeof(*h->status_poses));
	h->status_cap = pcap;
	if (!h->frames || !h->poses || !h->work || !h->status_poses) {
		return -ENOMEM;
	}
	if (h->cfg.pipeline) {
		h->bgt = bgt_new(h->frames, px, &h->bg_turns);
		if (!h->bgt) {
			return -ENOMEM;
		}
	}
	int s = cfg_downscale_for(&h->cfg, h->cfg.camera_width, h->cfg.camera_height);
	hed_log(LOG_INFO, "frame ring: %zu frames of %dx%d (%dx%d / %d), %.0f MiB",
	        cfg_frame_capacity(&h->cfg), h->cfg.camera_width / s, h->cfg.camera_height / s,
	        h->cfg.camera_width, h->cfg.camera_height, s,
	        (double)(rec * cfg_frame_capacity(&h->cfg)) / HED_MIB);
	return 0;
}

/* Frees the rings and the worker (after it stopped). */
static void hed_free_rings(struct hed *h)
{
	hed_check_fini(h); /* its frame buffers have the ring's slot size */
	work_free(h->work);
	h->work = NULL;
	if (h->bgt) {
		struct bgt_totals t;
		bgt_totals(h->bgt, &t);
		hed_log(LOG_INFO,
		        "pipelined tracking: %llu frames tracked, %llu skipped while the scope was "
		        "still, %llu lost, %llu undecoded, %llu restarts",
		        (unsigned long long)t.tracked, (unsigned long long)t.still,
		        (unsigned long long)t.lost, (unsigned long long)t.undecoded,
		        (unsigned long long)t.resets);
	}
	bgt_free(h->bgt); /* it reads the frame ring too */
	h->bgt = NULL;
	ring_free(h->frames);
	h->frames = NULL;
	ring_free(h->poses);
	h->poses = NULL;
	free(h->status_poses);
	h->status_poses = NULL;
}

/*
 * One handeyed per state directory: takes an exclusive flock() on
 * state_dir/handeyed.pid and writes our pid into it; the lock lasts until the
 * process ends (the descriptor is never closed before). -EBUSY, with the
 * running one's pid in err, if another process holds it.
 */
static int hed_lock_state(struct hed *h, char *err, size_t errlen)
{
	char path[sizeof(h->cfg.state_dir) + 32], pid[32] = "";
	if (mkdir(h->cfg.state_dir, 0750) < 0 && errno != EEXIST) {
		int rc = -errno;
		snprintf(err, errlen, "state_dir %s: %s", h->cfg.state_dir, strerror(errno));
		return rc;
	}
	snprintf(path, sizeof(path), "%s/handeyed.pid", h->cfg.state_dir);
	int fd = open(path, O_RDWR | O_CREAT | O_CLOEXEC | O_NOFOLLOW, 0640);
	if (fd < 0) {
		int rc = -errno;
		snprintf(err, errlen, "%s: %s", path, strerror(errno));
		return rc;
	}
	if (flock(fd, LOCK_EX | LOCK_NB) < 0) {
		int busy = errno == EWOULDBLOCK;
		int rc = busy ? -EBUSY : -errno;
		ssize_t n = busy ? pread(fd, pid, sizeof(pid) - 1, 0) : -1;
		pid[n > 0 ? n : 0] = '\0';
		pid[strcspn(pid, "\n")] = '\0';
		if (busy) {
			snprintf(err, errlen,
			         "another handeyed (pid %s) is running with state_dir %s (it holds "
			         "%s): stop it first",
			         pid[0] ? pid : "?", h->cfg.state_dir, path);
		} else {
			snprintf(err, errlen, "%s: lock: %s", path, strerror(errno));
		}
		close(fd);
		return rc;
	}
	int n = snprintf(pid, sizeof(pid), "%ld\n", (long)getpid());
	if (ftruncate(fd, 0) < 0 || pwrite(fd, pid, (size_t)n, 0) != n) {
		hed_log(LOG_WARNING, "%s: cannot write our pid: %s", path, strerror(errno));
	}
	h->lock_fd = fd;
	return 0;
}

/* Opens LCM, the state directory, the intrinsics. Failures are fatal. */
static int hed_open_services(struct hed *h, char *err, size_t errlen)
{
	struct pub_channels ch = {
	    .command = h->cfg.command_channel,
	    .result = h->cfg.result_channel,
	    .status = h->cfg.status_channel,
	};
	int rc = pub_open(h->cfg.lcm_url, &ch, 0, &h->pub, err, errlen);
	if (rc < 0) {
		h->pub = NULL;
		return rc;
	}
	if (mkdir(h->cfg.state_dir, 0750) < 0 && errno != EEXIST) {
		rc = -errno;
		snprintf(err, errlen, "state_dir %s: %s", h->cfg.state_dir, strerror(errno));
		return rc;
	}
	if (access(h->cfg.state_dir, W_OK) < 0) {
		rc = -errno;
		snprintf(err, errlen, "state_dir %s: not writable: %s", h->cfg.state_dir,
		         strerror(errno));
		return rc;
	}
	h->have_intrinsics = 0;
	if (h->cfg.camera_yaml[0]) {
		rc = he_camera_read(h->cfg.camera_yaml, &h->intrinsics_file, err, errlen);
		if (rc < 0) {
			return rc;
		}
		h->intrinsics = h->intrinsics_file; /* scaled when the camera opens */
		h->have_intrinsics = 1;
		if (h->cam_geom.scale > 0) { /* a reload: the ring holds frames of this geometry */
			const struct cam_geometry *g = &h->cam_geom;
			char why[256];
			(void)cfg_intrinsics_for(&h->intrinsics_file, g->device_width,
			                         g->device_height, g->scale, &h->intrinsics, why,
			                         sizeof(why));
		}
	}
	return 0;
}

/* Logs the camera driver's counters as it is closed (HANDEYE_STATUS has no
 * field for the frames it skipped undecoded for keep_fps). */
static void hed_log_camera_counters(struct hed *h, const char *why)
{
	struct cam_stats cs;
	cam_stats(h->cam, &cs);
	hed_log(LOG_INFO,
	        "camera %s: %llu frames read, %llu skipped undecoded (keep_fps %g), "
	        "%llu drops, %llu errors, %llu bad, %llu JPEGs over the ring slot decoded at "
	        "capture",
	        why, (unsigned long long)cs.frames, (unsigned long long)cs.skipped, h->cfg.keep_fps,
	        (unsigned long long)cs.drops, (unsigned long long)cs.errors,
	        (unsigned long long)cs.bad, (unsigned long long)cs.oversize);
}

/* Closes devices and LCM (not the rings, the worker or the state). */
static void hed_close_io(struct hed *h)
{
	if (h->cam) {
		hed_log_camera_counters(h, "closed");
	}
	cam_close(h->cam);
	h->cam = NULL;
	trk_close(h->trk);
	h->trk = NULL;
	con_switch_close(h->fsw);
	h->fsw = NULL;
	con_hotplug_close(h->hotplug);
	h->hotplug = NULL;
	pub_close(h->pub);
	h->pub = NULL;
}

/* Opens everything the configuration names. */
static int hed_open_io(struct hed *h, char *err, size_t errlen)
{
	int rc = hed_open_services(h, err, errlen);
	if (rc < 0) {
		return rc;
	}
	rc = hed_open_camera(h, err, errlen);
	if (rc < 0) {
		return rc;
	}
	rc = hed_open_tracker(h);
	if (rc < 0) {
		snprintf(err, errlen, "tracker source '%s' is not valid", h->cfg.tracker_source);
		return rc;
	}
	hed_open_console(h);
	return 0;
}

/* Starts the status timer at status_hz. */
static int hed_arm_timer(struct hed *h)
{
	int64_t period = (int64_t)(NS_PER_S / h->cfg.status_hz);
	struct itimerspec its = {
	    .it_interval = {period / NS_PER_S, period % NS_PER_S},
	    .it_value = {period / NS_PER_S, period % NS_PER_S},
	};
	return timerfd_settime(h->tfd, 0, &its, NULL) < 0 ? -errno : 0;
}

/* Blocks the signals we read from the signalfd (before any thread starts). */
static int hed_signals(struct hed *h)
{
	sigset_t set;
	sigemptyset(&set);
	sigaddset(&set, SIGTERM);
	sigaddset(&set, SIGINT);
	sigaddset(&set, SIGHUP);
	if (pthread_sigmask(SIG_BLOCK, &set, NULL) != 0) {
		return -EINVAL;
	}
	signal(SIGPIPE, SIG_IGN);
	h->sfd = signalfd(-1, &set, SFD_NONBLOCK | SFD_CLOEXEC);
	h->tfd = timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC);
	return h->sfd < 0 || h->tfd < 0 ? -errno : 0;
}

int hed_new(const char *config_path, struct hed **ret, char *err, size_t errlen)
{
	struct hed *h = calloc(1, sizeof(*h));
	int rc = -ENOMEM;
	if (!h) {
		snprintf(err, errlen, "out of memory");
		return rc;
	}
	turns_init(&h->bg_turns);
	h->sfd = h->tfd = h->lock_fd = -1;
	h->watchdog_ok = 1;
	snprintf(h->config_path, sizeof(h->config_path), "%s", config_path);
	rc = cfg_load(config_path, &h->cfg, err, errlen);
	if (rc < 0) {
		goto fail;
	}
	rc = hed_lock_state(h, err, errlen); /* before any device, port or LCM */
	if (rc < 0) {
		goto fail;
	}
	h->start_ns = h->loop_ns = pub_mono_ns();
	rc = hed_signals(h);
	if (rc < 0) {
		snprintf(err, errlen, "signalfd/timerfd: %s", strerror(-rc));
		goto fail;
	}
	struct st_config sc;
	hed_st_config(&h->cfg, &sc);
	h->st = st_new(&sc);
	rc = h->st ? hed_alloc_rings(h) : -ENOMEM;
	if (rc < 0) {
		snprintf(err, errlen,
		         "out of memory for rings of %.0f s (max_window_s + solve_margin_s)",
		         h->cfg.max_window_s + h->cfg.solve_margin_s);
		goto fail;
	}
	rc = hed_open_io(h, err, errlen);
	if (rc < 0) {
		goto fail;
	}
	rc = hed_arm_timer(h);
	if (rc < 0) {
		snprintf(err, errlen, "timerfd: %s", strerror(-rc));
		goto fail;
	}
	hed_check_init(h);
	hed_restore(h);
	*ret = h;
	return 0;
fail:
	hed_free(h);
	return rc;
}

void hed_free(struct hed *h)
{
	if (!h) {
		return;
	}
	hed_free_rings(h); /* stops the worker first: it reads the frame ring */
	hed_close_io(h);
	st_free(h->st);
	if (h->sfd >= 0) {
		close(h->sfd);
	}
	if (h->tfd >= 0) {
		close(h->tfd);
	}
	if (h->lock_fd >= 0) {
		close(
		    h->lock_fd); /* releases the lock; the file stays (flock, not its existence) */
	}
	turns_destroy(&h->bg_turns);
	free(h);
}

/* ------------------------------------------------------------- streams */

/* 1 if a frame's payload fits a ring slot: its gray pixels, or its JPEG. */
static int hed_frame_fits(const struct hed *h, const struct cam_frame *f)
{
	size_t px = (size_t)f->width * (size_t)f->height;
	if (f->jpeg) {
		return f->jpeg_len > 0 && f->jpeg_len <= h->frame_bytes && f->scale >= 1;
	}
	return f->gray && px <= h->frame_bytes && f->stride >= f->width;
}

/* Writes f's payload after the ring record's header. */
static void hed_frame_payload(struct pair_frame *rec, const struct cam_frame *f)
{
	uint8_t *dst = (uint8_t *)(rec + 1);
	if (f->jpeg) {
		rec->format = PAIR_JPEG;
		rec->scale = f->scale;
		rec->payload_len = (uint32_t)f->jpeg_len;
		memcpy(dst, f->jpeg, f->jpeg_len);
		return;
	}
	rec->format = PAIR_GRAY;
	rec->scale = 1;
	rec->payload_len = (uint32_t)((size_t)f->width * (size_t)f->height);
	for (int y = 0; y < f->height; y++) {
		memcpy(dst + (size_t)y * (size_t)f->width, f->gray + (size_t)y * (size_t)f->stride,
		       (size_t)f->width);
	}
}

/*
 * Frames per second to keep from now on: keep_fps, or while the tracker shows
 * the scope turning by more than fast_step_deg between frames kept at
 * keep_fps, enough for steps of fast_step_deg, up to cfg_fast_fps(); more than
 * keep_fps only while the frame ring still spans max_window_s + solve_margin_s
 * (its extra room, fast_keep_s of the extra rate, is not used up).
 */
static double hed_keep_rate(const struct hed *h)
{
	double fast = cfg_fast_fps(&h->cfg), want = h->omega_dps / h->cfg.fast_step_deg;
	if (want <= h->cfg.keep_fps || fast <= h->cfg.keep_fps) {
		return h->cfg.keep_fps;
	}
	uint64_t head = ring_head(h->frames), tail = ring_tail(h->frames);
	if (head - tail >= ring_capacity(h->frames)) {
		const struct pair_frame *old = ring_get(h->frames, tail);
		const struct pair_frame *new = ring_get(h->frames, head - 1);
		double span = (double)(new->mono_ns - old->mono_ns) / NS_PER_S;
		if (span < h->cfg.max_window_s + h->cfg.solve_margin_s) {
			return h->cfg.keep_fps;
		}
	}
	return want < fast ? want : fast;
}

/* The tracker's newest pose into a frame record (pipelined tracking skips still frames). */
static void hed_frame_pose(const struct hed *h, struct pair_frame *rec)
{
	uint64_t head = ring_head(h->poses);
	const struct pair_pose *p = head ? ring_get(h->poses, head - 1) : NULL;
	int64_t gap = (int64_t)(h->cfg.max_gap_s * NS_PER_S);
	rec->trk_known = p && llabs(p->mono_ns - rec->mono_ns) <= gap;
	if (rec->trk_known) {
		memcpy(rec->trk_p, p->p, sizeof(rec->trk_p));
		memcpy(rec->trk_q, p->q, sizeof(rec->trk_q));
	}
}

/* Hands the pipelined tracker the options of now and wakes it (bgtrack.h). */
static void hed_pipeline_kick(struct hed *h)
{
	if (!h->bgt) {
		return;
	}
	struct bgt_config c;
	memset(&c, 0, sizeof(c));
	hed_sfm_config(h, &c.sfm, &c.camera, &c.have_camera);
	c.keep_s = h->cfg.max_window_s + h->cfg.solve_margin_s;
	c.still_deg = h->cfg.pipeline_still_deg;
	c.still_mm = h->cfg.pipeline_still_mm;
	bgt_configure(h->bgt, &c);
	bgt_kick(h->bgt);
}

/* Copies one frame (gray, or its JPEG: decoded by the worker) into the frame ring. */
static void hed_keep_frame(struct hed *h, const struct cam_frame *f)
{
	struct hed_stream *s = &h->s[HED_CAM];

	if (f->width <= 0 || f->height <= 0 || !hed_frame_fits(h, f) ||
	    f->width != h->cam_geom.width || f->height != h->cam_geom.height) {
		s->bad++;
		hed_log_once(h, HED_ONCE_CAM_SIZE,
		             "camera frame %dx%d is not the %dx%d it was opened with "
		             "(or larger than the ring's slot), dropped",
		             f->width, f->height, h->cam_geom.width, h->cam_geom.height);
		return;
	}
	if (s->samples > 0 && f->mono_ns <= s->last_mono_ns) {
		s->bad++;
		hed_log_once(h, HED_ONCE_CAM_ORDER,
		             "camera timestamp went backwards, frame dropped");
		return;
	}
	if (f->mono_ns < h->next_keep_ns) {
		return; /* decimated to keep_fps: not a drop */
	}
	struct pair_frame *rec = ring_reserve(h->frames);
	if (!rec) {
		s->drops++;
		hed_log_once(h, HED_ONCE_RING_FULL,
		             "frame ring full while a solve holds it, frame dropped "
		             "(raise solve_margin_s)");
		return;
	}
	rec->mono_ns = f->mono_ns;
	rec->cam_ts = f->cam_ts;
	rec->sequence = f->sequence;
	rec->width = f->width;
	rec->height = f->height;
	hed_frame_payload(rec, f);
	hed_frame_pose(h, rec);
	ring_commit(h->frames);
	hed_pipeline_kick(h);
	s->samples++;
	s->reopens = 0;
	s->last_mono_ns = f->mono_ns;
	s->last_rx_ns = h->loop_ns;
	s->last_hw_ts = f->cam_ts;
	h->fast_kept += h->keep_rate > h->cfg.keep_fps;
	h->keep_rate = hed_keep_rate(h);
	h->next_keep_ns = f->mono_ns + (int64_t)(HED_KEEP_SLACK * NS_PER_S / h->keep_rate);
	cam_skip_until(h->cam, h->next_keep_ns); /* the driver need not decode the rest */
	hed_check_frame(h);
}

/* Marks a stream's driver failed; it is reopened from the status timer. */
static void hed_stream_failed(struct hed *h, int which, int rc)
{
	if (which == HED_CAM) {
		hed_log_camera_counters(h, "closed");
		cam_close(h->cam);
		h->cam = NULL;
	} else {
		trk_close(h->trk);
		h->trk = NULL;
	}
	double delay = hed_schedule_reopen(h, which);
	hed_log(LOG_ERR, "%s failed: %s; reopening in %.0f s",
	        which == HED_CAM ? "camera" : "tracker", strerror(-rc), delay);
}

/* The camera's fd is readable: take what is there. */
static void hed_on_camera(struct hed *h)
{
	struct cam_frame f;
	for (int i = 0; i < HED_CAM_BATCH && h->cam; i++) {
		int rc = cam_read(h->cam, &f);
		if (rc == 0) {
			return;
		}
		if (rc == -ENODATA) {
			hed_log_camera_counters(h, "replay ended");
			h->s[HED_CAM].eof = 1;
			cam_close(h->cam);
			h->cam = NULL;
			return;
		}
		if (rc < 0) {
			hed_stream_failed(h, HED_CAM, rc);
			return;
		}
		hed_keep_frame(h, &f);
	}
}

/* 1 if a tracker sample is usable (finite, unit quaternion, in order). */
static int hed_pose_ok(struct hed *h, const struct trk_sample *t)
{
	struct hed_stream *s = &h->s[HED_TRK];
	double qn = t->q[0] * t->q[0] + t->q[1] * t->q[1] + t->q[2] * t->q[2] + t->q[3] * t->q[3];
	if (!isfinite(t->p[0]) || !isfinite(t->p[1]) || !isfinite(t->p[2]) || !isfinite(qn) ||
	    fabs(qn - 1.0) > 1e-3 || !isfinite(t->tracker_ts) || !isfinite(t->quality)) {
		s->bad++;
		hed_log_once(h, HED_ONCE_TRK_NAN,
		             "tracker pose not finite or not a rotation, dropped");
		return 0;
	}
	if (s->samples > 0 && t->mapped_mono_ns <= s->last_mono_ns) {
		s->bad++;
		hed_log_once(h, HED_ONCE_TRK_ORDER,
		             "tracker time went backwards (clock reset?), pose dropped");
		return 0;
	}
	return 1;
}

/* Updates the tracker's angular speed (deg/s) with sample t, every HED_OMEGA_DT_S. */
static void hed_motion_rate(struct hed *h, const struct trk_sample *t)
{
	double dt = (double)(t->mapped_mono_ns - h->omega_ns) / NS_PER_S;
	if (h->omega_ns && dt < HED_OMEGA_DT_S) {
		return;
	}
	if (h->omega_ns && dt < 10 * HED_OMEGA_DT_S) {
		const double *a = h->omega_q, *b = t->q;
		double dot = fabs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]);
		double ang = 2.0 * acos(dot < 1.0 ? dot : 1.0) * 180.0 / M_PI;
		h->omega_dps = ang / dt;
	} else {
		h->omega_dps = 0; /* the first sample, or after a gap: unknown, assume slow */
	}
	memcpy(h->omega_q, t->q, sizeof(h->omega_q));
	h->omega_ns = t->mapped_mono_ns;
}

/* Appends one tracker sample to the pose ring. */
static void hed_keep_pose(struct hed *h, const struct trk_sample *t)
{
	struct hed_stream *s = &h->s[HED_TRK];
	struct pair_pose *p = ring_reserve(h->poses);
	if (!p) {
		s->drops++;
		return;
	}
	p->mono_ns = t->mapped_mono_ns;
	p->rx_mono_ns = t->mono_ns;
	p->tracker_ts = t->tracker_ts;
	p->quality = t->quality;
	memcpy(p->p, t->p, sizeof(p->p));
	memcpy(p->q, t->q, sizeof(p->q));
	ring_commit(h->poses);
	hed_motion_rate(h, t);
	s->samples++;
	s->reopens = 0;
	s->last_mono_ns = t->mapped_mono_ns;
	s->last_rx_ns = h->loop_ns;
	s->last_hw_ts = t->tracker_ts;
}

/*
 * The tracker's fd is readable, or its coalescing hold is over: read what
 * is there; if that was anything, hold the fd out of the poll set for
 * trk_coalesce_ns (hed_pollset).
 */
static void hed_on_tracker(struct hed *h)
{
	size_t n = 0, total = 0;
	int rc;
	do {
		rc = trk_read(h->trk, h->trk_buf, HED_TRK_BATCH, &n);
		if (rc < 0) {
			hed_stream_failed(h, HED_TRK, rc);
			return;
		}
		total += n;
		for (size_t i = 0; i < n; i++) {
			if (h->trk_buf[i].body == h->cfg.tracker_body &&
			    hed_pose_ok(h, &h->trk_buf[i])) {
				hed_keep_pose(h, &h->trk_buf[i]);
			}
		}
	} while (n == HED_TRK_BATCH);
	h->trk_hold_ns = total > 0 ? h->loop_ns + h->trk_coalesce_ns : 0;
	struct trk_stats ts;
	trk_stats(h->trk, &ts);
	if (ts.datagrams != h->trk_datagrams) { /* frames without the body are not silence */
		h->trk_datagram_ns = h->loop_ns;
	}
	h->trk_datagrams = ts.datagrams;
	h->trk_no_body = ts.no_body;
}

/* LCM's fd is readable: handle, then act on the queued commands. */
static void hed_on_lcm(struct hed *h)
{
	struct pub_command c;
	if (pub_handle(h->pub, 0) < 0) {
		hed_log_once(h, HED_ONCE_PUBLISH, "LCM receive failed");
	}
	while (pub_next_command(h->pub, &c) == 1) {
		hed_on_command(h, &c);
	}
}

/* The foot switch's eventfd is readable. */
static void hed_on_switch(struct hed *h)
{
	struct con_event e;
	while (con_switch_read(h->fsw, &e) == 1) {
		if (e.pressed) {
			hed_on_footswitch(h, e.mono_ns);
		}
	}
}

/* libusb's descriptors (or the timer): process hotplug events. */
static void hed_on_usb(struct hed *h)
{
	struct con_usb_event e;
	if (!h->hotplug) {
		return;
	}
	con_hotplug_handle(h->hotplug);
	while (con_hotplug_read(h->hotplug, &e) == 1) {
		hed_on_usb_event(h, &e);
	}
}

/* ---------------------------------------------------- status and timer */

/* 1 if a stream delivered within stream_timeout_s (or we only just started). */
int hed_stream_alive(const struct hed *h, int which)
{
	int64_t timeout = (int64_t)(h->cfg.stream_timeout_s * NS_PER_S);
	const struct hed_stream *s = &h->s[which];
	if (s->samples == 0) {
		return h->loop_ns - h->start_ns < timeout;
	}
	return h->loop_ns - s->last_rx_ns < timeout;
}

double hed_stream_quiet_s(const struct hed *h, int which)
{
	const struct hed_stream *s = &h->s[which];
	return (double)(h->loop_ns - (s->samples ? s->last_rx_ns : h->start_ns)) / NS_PER_S;
}

enum hed_sstate hed_stream_state(const struct hed *h, int which)
{
	const struct hed_stream *s = &h->s[which];
	if (which == HED_CAM && s->eof) {
		return HED_SS_ENDED;
	}
	if (s->dead || (which == HED_CAM ? !h->cam : !h->trk)) {
		return HED_SS_ABSENT;
	}
	if (hed_stream_alive(h, which)) {
		return HED_SS_OK;
	}
	if (which == HED_CAM) {
		return HED_SS_STALLED;
	}
	int64_t timeout = (int64_t)(h->cfg.stream_timeout_s * NS_PER_S);
	int datagrams = h->trk_datagrams > 0 && h->loop_ns - h->trk_datagram_ns < timeout;
	return datagrams ? HED_SS_OCCLUDED : HED_SS_SILENT;
}

const char *hed_sstate_name(enum hed_sstate st)
{
	static const char *const names[] = {"ok",     "stalled", "occluded",
	                                    "silent", "absent",  "ended"};
	return (unsigned)st < sizeof(names) / sizeof(names[0]) ? names[st] : "?";
}

/*
 * 1 while the daemon is alive for the systemd watchdog: the loop runs (this
 * is called from its timer) and the worker is not stuck in a solve past
 * solve_hang_s. Devices have no say: a silent one is reported, not punished.
 */
static int hed_alive(struct hed *h)
{
	int64_t solving = st_solving(h->st);
	double run_s = (double)(h->loop_ns - h->job_submit_ns) / NS_PER_S;
	int hung = solving >= 0 && run_s > h->cfg.solve_hang_s;
	if (hung && h->watchdog_ok) {
		hed_log(LOG_CRIT,
		        "the solver worker is taken as hung: the solve of command %lld has run "
		        "%.0f s, past solve_hang_s = %g s; WATCHDOG=1 stops (systemd restarts "
		        "handeyed)",
		        (long long)solving, run_s, h->cfg.solve_hang_s);
	} else if (!hung && !h->watchdog_ok) {
		hed_log(LOG_WARNING, "the solver worker is alive again; WATCHDOG=1 resumes");
	}
	h->watchdog_ok = !hung;
	return !hung;
}

/* Appends a stream's part of STATUS= to buf. */
static void hed_status_stream(const struct hed *h, int which, char *buf, size_t len)
{
	enum hed_sstate st = hed_stream_state(h, which);
	size_t o = strlen(buf);
	snprintf(buf + o, len - o, which == HED_CAM ? "camera %.1f fps" : "tracker %.1f Hz",
	         h->s[which].rate_hz);
	if (which == HED_CAM && h->keep_rate > h->cfg.keep_fps) {
		o = strlen(buf);
		snprintf(buf + o, len - o, " (fast motion, %.0f deg/s: keeping %.0f fps)",
		         h->omega_dps, h->keep_rate);
	}
	if (st != HED_SS_OK) {
		o = strlen(buf);
		snprintf(buf + o, len - o, " (%s %.0f s)", hed_sstate_name(st),
		         hed_stream_quiet_s(h, which));
	}
}

/* Retries failed devices whose time has come. */
static void hed_reopen_due(struct hed *h)
{
	if (h->s[HED_CAM].dead && h->loop_ns >= h->s[HED_CAM].reopen_ns) {
		char err[512];
		hed_open_camera(h, err, sizeof(err)); /* logged there; retried if it failed */
	}
	if (h->s[HED_TRK].dead && h->loop_ns >= h->s[HED_TRK].reopen_ns) {
		hed_open_tracker(h);
	}
}

/* Status period: rates, HANDEYE_STATUS, sd_notify STATUS and WATCHDOG. */
static void hed_on_timer(struct hed *h)
{
	uint64_t expirations;
	double period = 1.0 / h->cfg.status_hz;
	if (read(h->tfd, &expirations, sizeof(expirations)) != sizeof(expirations)) {
		return;
	}
	for (int i = 0; i < 2; i++) {
		struct hed_stream *s = &h->s[i];
		s->rate_hz =
		    (double)(s->samples - s->period_samples) / (period * (double)expirations);
		s->period_samples = s->samples;
	}
	hed_reopen_due(h);
	hed_on_usb(h);
	int alive = hed_alive(h);
	hed_check_timer(h);
	hed_publish_status(h, 0, "", "");
	char msg[320] = "STATUS=";
	const struct st_calib *cur = st_current(h->st);
	hed_status_stream(h, HED_CAM, msg, sizeof(msg));
	snprintf(msg + strlen(msg), sizeof(msg) - strlen(msg), ", ");
	hed_status_stream(h, HED_TRK, msg, sizeof(msg));
	snprintf(msg + strlen(msg), sizeof(msg) - strlen(msg), ", %s%s%s",
	         st_solving(h->st) >= 0 ? "solving, " : "",
	         cur ? "calibration valid" : "no valid calibration",
	         alive ? "" : ", solver hung: watchdog stopped");
	if (st_solving(h->st) < 0 && h->guide_hint[0]) {
		snprintf(msg + strlen(msg), sizeof(msg) - strlen(msg), ", motion %.0f %%: %s",
		         100 * h->guide_progress, h->guide_hint);
	}
	sd_notify(0, msg);
	if (alive) {
		sd_notify(0, "WATCHDOG=1");
	}
}

/* Re-reads the configuration (SIGHUP); a bad file keeps the old one. */
void hed_reload(struct hed *h)
{
	char err[512];
	struct cfg nc;
	h->reload_pending = 0;
	if (cfg_load(h->config_path, &nc, err, sizeof(err)) < 0) {
		hed_log(LOG_ERR, "reload: %s; keeping the running configuration", err);
		return;
	}
	if (strcmp(nc.state_dir, h->cfg.state_dir)) {
		hed_log(LOG_ERR,
		        "reload: state_dir changed (%s -> %s): that needs a restart (the lock "
		        "and the stored calibration are the old one's); keeping the running "
		        "configuration",
		        h->cfg.state_dir, nc.state_dir);
		return;
	}
	sd_notify(0, "RELOADING=1");
	int resize = cfg_frame_capacity(&nc) != cfg_frame_capacity(&h->cfg) ||
	             cfg_pose_capacity(&nc) != cfg_pose_capacity(&h->cfg) ||
	             nc.camera_width != h->cfg.camera_width ||
	             nc.camera_height != h->cfg.camera_height ||
	             cfg_frame_pixels(&nc) != cfg_frame_pixels(&h->cfg) ||
	             nc.pipeline != h->cfg.pipeline; /* the tracker thread reads the ring */
	hed_close_io(h);
	h->cfg = nc;
	if (resize) {
		hed_free_rings(h);
		memset(h->s, 0, sizeof(h->s));
		if (hed_alloc_rings(h) < 0) {
			hed_log(LOG_CRIT, "reload: out of memory for the rings");
			h->stop = -ENOMEM;
			return;
		}
	}
	struct st_config sc;
	hed_st_config(&h->cfg, &sc);
	st_reconfigure(h->st, &sc);
	if (hed_open_io(h, err, sizeof(err)) < 0 || hed_arm_timer(h) < 0) {
		hed_log(LOG_CRIT, "reload: %s", err);
		h->stop = -EINVAL;
		return;
	}
	hed_log(LOG_INFO, "configuration reloaded from %s", h->config_path);
	sd_notify(0, "READY=1");
}

/* The signalfd is readable. */
static void hed_on_signal(struct hed *h)
{
	struct signalfd_siginfo si;
	while (read(h->sfd, &si, sizeof(si)) == sizeof(si)) {
		if (si.ssi_signo == SIGHUP) {
			if (work_busy(h->work)) {
				h->reload_pending = 1; /* after the solve: it reads the rings */
			} else {
				hed_reload(h);
			}
		} else {
			hed_log(LOG_INFO, "signal %d: stopping", (int)si.ssi_signo);
			h->stop = 1;
		}
	}
}

/* ------------------------------------------------------------- the loop */

/* 1 while the tracker's fd is out of the poll set (HED_TRK_COALESCE_S). */
static int hed_trk_held(const struct hed *h)
{
	return h->loop_ns < h->trk_hold_ns;
}

/* Fills the pollfd set; fixed slots first, then libusb's. Returns the count. */
static int hed_pollset(struct hed *h, struct pollfd *fds)
{
	int fixed[HED_FIXED_FDS] = {
	    h->sfd,
	    h->tfd,
	    work_fd(h->work),
	    h->pub ? pub_fd(h->pub) : -1,
	    h->cam ? cam_fd(h->cam) : -1,
	    h->trk && !hed_trk_held(h) ? trk_fd(h->trk) : -1,
	    h->fsw ? con_switch_fd(h->fsw) : -1,
	};
	for (int i = 0; i < HED_FIXED_FDS; i++) {
		fds[i].fd = fixed[i];
		fds[i].events = POLLIN;
		fds[i].revents = 0;
	}
	int n = HED_FIXED_FDS;
	if (h->hotplug) {
		n += con_hotplug_pollfds(h->hotplug, fds + n, CON_MAX_POLLFDS);
	}
	return n;
}

/* Dispatches one poll() result; the slot order is hed_pollset()'s. */
static void hed_dispatch(struct hed *h, const struct pollfd *fds, int n)
{
	if (fds[4].revents) {
		hed_on_camera(h);
	}
	if (h->trk && (fds[5].fd >= 0 ? fds[5].revents != 0 : !hed_trk_held(h))) {
		hed_on_tracker(h); /* readable, or its hold is over */
	}
	if (fds[2].revents) {
		hed_on_work_done(h);
	}
	if (fds[3].revents && h->pub) {
		hed_on_lcm(h);
	}
	if (fds[6].revents && h->fsw) {
		hed_on_switch(h);
	}
	for (int i = HED_FIXED_FDS; i < n; i++) {
		if (fds[i].revents) {
			hed_on_usb(h);
			break;
		}
	}
	if (fds[1].revents) {
		hed_on_timer(h);
	}
	if (fds[0].revents) {
		hed_on_signal(h);
	}
}

/* ppoll's timeout: until the tracker's hold ends (in ts), or NULL (none). */
static const struct timespec *hed_poll_timeout(const struct hed *h, struct timespec *ts)
{
	if (!h->trk || !hed_trk_held(h)) {
		return NULL;
	}
	int64_t wait = h->trk_hold_ns - pub_mono_ns();
	wait = wait > 0 ? wait : 0;
	ts->tv_sec = wait / NS_PER_S;
	ts->tv_nsec = wait % NS_PER_S;
	return ts;
}

int hed_run(struct hed *h)
{
	struct pollfd fds[HED_MAX_FDS];
	sd_notify(0, "READY=1\nSTATUS=started");
	hed_log(LOG_INFO, "running: LCM %s, commands on %s", h->cfg.lcm_url,
	        h->cfg.command_channel);
	while (!h->stop) {
		int n = hed_pollset(h, fds);
		struct timespec ts;
		int rc = ppoll(fds, (nfds_t)n, hed_poll_timeout(h, &ts), NULL);
		h->loop_ns = pub_mono_ns(); /* right after the wake-up */
		if (rc < 0 && errno == EINTR) {
			continue;
		}
		if (rc < 0) {
			hed_log(LOG_CRIT, "poll: %s", strerror(errno));
			return -errno;
		}
		hed_dispatch(h, fds, n);
	}
	sd_notify(0, "STOPPING=1");
	return h->stop < 0 ? h->stop : 0;
}

/*
 * hed_private.h: the daemon's state shared by hed.c (loop, streams,
 * signals, status) and hed_calib.c (commands, calibrations, publication).
 */
#ifndef HE_DAEMON_HED_PRIVATE_H
#define HE_DAEMON_HED_PRIVATE_H

#include <stdint.h>

#include "daemon/bgtrack.h"
#include "daemon/config.h"
#include "daemon/hed_check.h"
#include "daemon/hed.h"
#include "daemon/pair.h"
#include "daemon/pub.h"
#include "daemon/ring.h"
#include "daemon/state.h"
#include "daemon/work.h"
#include "drivers/camera.h"
#include "drivers/console.h"
#include "drivers/tracker.h"

#define HED_CAM 0
#define HED_TRK 1
#define HED_TRK_BATCH 64      /* tracker samples read per trk_read() */
#define HED_CAM_BATCH 8       /* frames read per wake-up at most */
#define HED_POSE_MARGIN_S 1.0 /* poses kept around the window for the offset search */
#define HED_MIN_FRAMES 20     /* fewer paired frames: nothing to reconstruct */
#define HED_REOPEN_S 2.0      /* first retry of a camera/tracker that failed ... */
#define HED_REOPEN_MAX_S 30.0 /* ... doubled after each failed open, up to this */
#define HED_MOTION_STEP_S 0.5 /* movement length for the status's axis spread */
#define NS_PER_S 1000000000LL
#define HED_KEEP_SLACK 0.9  /* keep a frame once 90% of the keep period passed */
#define HED_OMEGA_DT_S 0.05 /* the tracker's angular speed over this interval at least */
/*
 * A datagram tracker (DTrack) is read at most every HED_TRK_COALESCE_S while
 * it delivers: after a read its fd leaves the poll set for that long, and
 * the loop reads it when the time is up, so a 300 Hz stream costs ~100
 * wake-ups a second, not 300. No accuracy is lost: every datagram keeps the
 * kernel's receive stamp (SO_TIMESTAMPNS) and the socket buffer holds
 * seconds of them; a pose reaches the ring at most this much later, far
 * less than a calibration window's HED_POSE_MARGIN_S. Not for the polled
 * NDI tracker, whose next request waits for the read of the last reply.
 */
#define HED_TRK_COALESCE_S 0.01
/*
 * V4L2 buffers the daemon asks for (the driver's default is 4). One is lent
 * to the loop while a kept frame is copied out, so 4 leave 3 queued: ~100 ms
 * at 30 fps before the device has nowhere to write, which a foreign load on
 * a 2-core machine has been seen to exceed (bench_capture lost 2 frames once
 * under both cores busy). 8 leave 7 queued, ~230 ms.
 */
#define HED_CAM_BUFFERS 8
/* A sender name escaped for the log (wire_escape: up to 4 bytes per byte). */
#define HED_ESC_SENDER (4 * ST_SENDER_MAX)

/* Counters of one stream, and what the last status period saw. */
struct hed_stream {
	uint64_t samples;        /* accepted into the ring */
	uint64_t drops;          /* lost by the daemon (ring full under a pin) */
	uint64_t bad;            /* refused by the daemon (size, time order, NaN) */
	uint64_t period_samples; /* samples at the previous status */
	int64_t last_mono_ns;    /* newest sample's ring time */
	int64_t last_rx_ns;      /* when it was received */
	double last_hw_ts;       /* its device time */
	double rate_hz;
	int dead;          /* the driver failed: reopen pending */
	int64_t reopen_ns; /* when to try again */
	int reopens;       /* failed opens since the stream last delivered (back-off) */
	int eof;           /* a replay ended */
};

/* What a stream is doing (status_t.stream_state; proto/status_t.lcm). */
enum hed_sstate {
	HED_SS_OK,
	HED_SS_STALLED,  /* camera open, no frame for stream_timeout_s */
	HED_SS_OCCLUDED, /* tracker frames arrive, none with a pose of the body */
	HED_SS_SILENT,   /* no tracker datagram or reply at all */
	HED_SS_ABSENT,   /* device not open: reopening with a back-off */
	HED_SS_ENDED,    /* a replay camera ran out */
};

/* "Log once": the first occurrence of each kind of problem is logged. */
enum hed_once {
	HED_ONCE_CAM_SIZE,
	HED_ONCE_CAM_ORDER,
	HED_ONCE_TRK_ORDER,
	HED_ONCE_TRK_NAN,
	HED_ONCE_RING_FULL,
	HED_ONCE_CMD_BAD,
	HED_ONCE_PUBLISH,
	HED_ONCE_COUNT
};

struct hed {
	char config_path[4096];
	struct cfg cfg;
	int lock_fd; /* state_dir/handeyed.pid, flock()ed for our lifetime */
	int64_t start_ns;

	/* devices and services */
	struct cam *cam;
	struct trk *trk;
	struct con_switch *fsw;
	struct con_hotplug *hotplug;
	struct pub *pub;
	struct work *work;
	struct bgt *bgt;       /* pipelined tracking (NULL: [calibration] pipeline = 0) */
	struct turns bg_turns; /* the tracker and the live check take turns (turns.h) */
	struct st *st;
	he_camera intrinsics;      /* for the solver: at the delivered frame size */
	he_camera intrinsics_file; /* as read from [camera] intrinsics */
	int have_intrinsics;
	struct cam_geometry cam_geom; /* of the camera's last open */

	/* rings */
	struct ring *frames;
	struct ring *poses;
	size_t frame_bytes;   /* pixels per frame slot */
	int64_t next_keep_ns; /* decimation to keep_fps (or more for fast motion) */
	double keep_rate;     /* frames/s the last kept frame was kept at */
	uint64_t fast_kept;   /* frames kept beyond keep_fps for fast motion */
	double omega_dps;     /* the tracker's angular speed, deg/s (hed_motion_rate) */
	double omega_q[4];    /* the pose it was last measured from, and when */
	int64_t omega_ns;
	int64_t trk_coalesce_ns; /* HED_TRK_COALESCE_S for a datagram tracker, else 0 */
	int64_t trk_hold_ns;     /* tracker fd out of the poll set until then */
	struct trk_sample trk_buf[HED_TRK_BATCH];
	he_pose *status_poses; /* for the status's motion coverage */
	char guide_hint[80];   /* the status's motion_hint (he_guidance.text) */
	double guide_progress; /* and its motion_progress, for STATUS= */
	size_t status_cap;

	/* loop */
	int sfd, tfd; /* signalfd, status timerfd */
	int stop, reload_pending;
	int64_t loop_ns; /* CLOCK_MONOTONIC right after the last wake-up */
	struct hed_stream s[2];
	uint64_t cam_drv_drops, cam_drv_bad; /* from cam_stats, at the last status */
	uint64_t trk_datagrams, trk_no_body; /* from trk_stats, at the last read */
	int64_t trk_datagram_ns;             /* loop time of the last read that brought any */
	int watchdog_ok;                     /* 0 once the worker is taken as hung */
	int once[HED_ONCE_COUNT];

	/* the calibration in flight */
	int64_t job_seq;
	char job_sender[ST_SENDER_MAX];
	struct st_calib job_meta; /* window timestamps, counts */
	double job_clock_cam_s;   /* mean(mono - cam_ts) over the window's frames */
	double job_clock_trk_s;   /* mean(mapped - tracker_ts) over the window's poses */
	int64_t job_submit_ns;
	uint64_t job_cam_drops0; /* camera drops when the job started */
	int64_t footswitch_seq;

	/* camera head (USB hotplug) */
	int head_known, head_enumerated;
	uint8_t head_bus, head_address;

	/* last status message strings */
	char status_outcome[ST_NOTE_MAX + 16];

	/* the live consistency check (hed_check.c) */
	struct hed_chk chk;
};

/* Logging: "<prio>handeyed: message" for journald, plain text otherwise. */
void hed_log(int prio, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* Logs a problem of a kind the first time only, with a note that more are counted. */
void hed_log_once(struct hed *h, enum hed_once kind, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* hed_calib.c: commands from LCM and the foot switch. */
void hed_on_command(struct hed *h, const struct pub_command *c);
void hed_on_footswitch(struct hed *h, int64_t press_ns);

/* hed_calib.c: the worker finished. */
void hed_on_work_done(struct hed *h);

/* hed_calib.c: camera-head hotplug events. */
void hed_on_usb_event(struct hed *h, const struct con_usb_event *e);

/* hed_calib.c: reload and republish the persisted calibration at start. */
void hed_restore(struct hed *h);

/* hed_calib.c: publishes the status (answering command seq, 0 if periodic). */
void hed_publish_status(struct hed *h, int64_t seq, const char *sender, const char *outcome);

/* hed.c: what stream which (HED_CAM, HED_TRK) is doing; its name for status_t. */
enum hed_sstate hed_stream_state(const struct hed *h, int which);
const char *hed_sstate_name(enum hed_sstate st);
/* hed.c: seconds since stream which last delivered (since the start if never). */
double hed_stream_quiet_s(const struct hed *h, int which);

/* hed.c: 1 if stream which (HED_CAM, HED_TRK) delivered within stream_timeout_s. */
int hed_stream_alive(const struct hed *h, int which);

/* hed.c: re-reads the configuration (SIGHUP, or after a solve). */
void hed_reload(struct hed *h);

/* hed.c: builds the st_config of the current configuration. */
void hed_st_config(const struct cfg *c, struct st_config *ret);

/* The structure-from-motion options and intrinsics of a job now (hed_calib.c). */
void hed_sfm_config(const struct hed *h, he_sfm_options *o, he_camera *cam, int *have_cam);

#endif

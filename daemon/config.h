/*
 * config.h: handeyed's configuration (an INI file read with libinih).
 *
 * Every key, its default and its range is in the table of config.c and in
 * the README (section daemon). An unknown section or key, a duplicate key,
 * a value that does not parse or is out of range is an error naming the file
 * and line ("handeyed.conf:12: [tracker] rate_hz: 'fast' is not a number").
 *
 * Conventions: 0 or a negative errno; ret_* untouched on failure.
 */
#ifndef HE_DAEMON_CONFIG_H
#define HE_DAEMON_CONFIG_H

#include <stddef.h>
#include <stdint.h>

#include "solver/handeye.h"

#ifdef __cplusplus
extern "C" {
#endif

#define CFG_STR_MAX 256      /* longest string value, with its NUL */
#define CFG_DOWNSCALE_AUTO 0 /* [camera] downscale = auto */
/*
 * [camera] downscale = auto keeps the delivered width at least this: SfM's
 * working width (its feature detector, KLT window and noise thresholds are
 * tuned and benchmarked on 640x480 frames; more pixels cost solve time and
 * ring memory, fewer lose features).
 */
#define CFG_SFM_MIN_WIDTH 640

/* [camera] decode: when an MJPEG frame is decoded (GREY/YUYV: always at capture). */
enum cfg_decode {
	CFG_DECODE_DEFERRED = 0, /* kept as JPEG in the ring, decoded by the worker */
	CFG_DECODE_CAPTURE = 1,  /* decoded by the camera driver, gray in the ring */
};

/* A USB vendor:product pair; vid = pid = 0 means "none configured". */
struct cfg_usbid {
	uint16_t vid;
	uint16_t pid;
};

struct cfg {
	/* [camera] */
	char camera_source[CFG_STR_MAX]; /* cam_open() spec: v4l2:/dev/video0, replay:DIR */
	char camera_yaml[CFG_STR_MAX];   /* intrinsics (OpenCV FileStorage), "" = estimate */
	double
	    pp_tolerance_px;   /* without intrinsics: principal point's sigma per axis, device px */
	char camera_format[8]; /* "auto", "GREY", "YUYV", "MJPG" */
	int camera_width;      /* wanted and largest accepted frame size */
	int camera_height;
	int camera_downscale; /* 1, 2, 4, 8, or CFG_DOWNSCALE_AUTO */
	int camera_decode;    /* enum cfg_decode */
	double camera_fps;    /* expected frame rate */
	double keep_fps;      /* frames kept per second for SfM */
	double fast_keep_fps; /* kept per second at most while the scope turns fast (0: off) */
	double fast_step_deg; /* the rotation between kept frames above which more are kept */
	double fast_keep_s;   /* seconds of such extra frames the frame ring has room for */

	/* [tracker] */
	char tracker_source[CFG_STR_MAX]; /* trk_open() spec: dtrack, pcap:FILE, ndi:TTY */
	int tracker_port;                 /* dtrack: UDP port */
	char tracker_group[64];           /* dtrack: multicast group to join, "" = none */
	char tracker_bind[64];            /* dtrack: local address, "" = any */
	int tracker_body;                 /* tracked body id (0-based, as on the wire) */
	double tracker_rate_hz;           /* expected (largest) pose rate */
	double min_quality;               /* poses below are not used */
	double max_gap_s;                 /* no interpolation across larger gaps */

	/* [console] */
	char footswitch[CFG_STR_MAX]; /* con_switch_open() spec: "hidapi:VVVV:PPPP",
	                                 "replay:FILE", or "" / "none" */
	int footswitch_byte;          /* report byte of the button */
	int footswitch_bit;           /* bit 0..7 of the button in that byte */
	int footswitch_active_low;    /* 1: the bit reads 0 while pressed */
	struct cfg_usbid camera_head; /* camera head whose re-mount invalidates, 0:0 = none */

	/* [lcm] */
	char lcm_url[CFG_STR_MAX];
	char command_channel[64];
	char result_channel[64];
	char status_channel[64];
	double status_hz;     /* HANDEYE_STATUS rate, >= 1 */
	double command_rate;  /* commands accepted per second (token bucket) */
	double command_burst; /* bucket depth */

	/* [calibration] */
	double window_s;              /* default window of "calibrate now" */
	double min_window_s;          /* shortest window a command may ask for */
	double max_window_s;          /* longest; sizes the rings */
	char method[32];              /* solver method, "" = the best */
	char state_dir[CFG_STR_MAX];  /* where the valid calibration is persisted */
	unsigned seed;                /* solver and SfM seed */
	int sfm_threads;              /* bundle adjustment threads */
	int refine;                   /* 1: tracker-aided bundle adjustment after the solve */
	int pipeline;                 /* 1: frames tracked as they come (bgtrack.h) */
	double pipeline_still_deg;    /* ... except those the marker turned less than this */
	double pipeline_still_mm;     /* ... and moved less than this for */
	double min_tracked_fraction;  /* frames of the window that need a pose */
	double guide_min_baseline_mm; /* the hint asks to move sideways below it */
	double time_offset_prior_s;   /* centre of the offset search, host clock */
	double time_offset_range_s;   /* half width of the offset search */
	/* the quality gate's residual limits (he_solve_options; docs/gate.md) */
	double gate_max_residual_rot_deg;   /* fixed part of the rotation limit */
	double gate_max_residual_trans_rel; /* fixed part of the translation limit */
	double gate_residual_noise_factor;  /* x what the streams' noise predicts; 0: off */

	/* [daemon] */
	double stream_timeout_s; /* no sample for this long: stream stalled (reported) */
	double solve_margin_s;   /* extra ring room for capture during a solve */
	double solve_hang_s;     /* a solve running longer is hung: the watchdog stops */

	/* [check]: the live consistency check (daemon/livecheck.h, docs/check.md) */
	int check_enable;                   /* 1: test the current calibration on the streams */
	double check_pair_dt_s;             /* frames this far apart make a sample */
	double check_min_rot_deg;           /* the tracker's rotation between them, at least */
	double check_interval_s;            /* one sample per this at most */
	int check_window;                   /* samples tested together (the last ones) */
	int check_min_samples;              /* no verdict from fewer */
	double check_false_alarms_per_hour; /* the test's false-alarm rate bound */
	double check_tracker_rot_sigma_deg; /* tracker rotation noise, per axis, when the
	                                       calibration does not carry its own estimate */
	double check_tracker_pos_sigma_mm;  /* tracker position noise, per axis */
	int check_translation;              /* 1: the images' translation direction is tested
	                                       too, not only taken as a prior */
};

/* Fills c with the defaults (the values of daemon/handeyed.conf). */
void cfg_defaults(struct cfg *c);

/*
 * Reads an INI file over the defaults into *ret. On failure returns -EINVAL
 * (bad content) or -errno (unreadable file) and writes "PATH:LINE: what"
 * (or "PATH: why") to err.
 */
int cfg_load(const char *path, struct cfg *ret, char *err, size_t errlen);

/* As cfg_load(), from a string; name is used in messages. */
int cfg_load_string(const char *text, const char *name, struct cfg *ret, char *err, size_t errlen);

/* The keep rate for fast motion: fast_keep_fps, at most fps, at least keep_fps. */
double cfg_fast_fps(const struct cfg *c);

/* Capacity in frames of the frame ring for c (max window + margin at keep_fps, plus
 * fast_keep_s at the extra rate of fast motion). */
size_t cfg_frame_capacity(const struct cfg *c);

/*
 * The downscale factor for frames of width x height from the device: c's
 * fixed factor, or for auto the largest of 8, 4, 2 that divides both and
 * keeps the width >= CFG_SFM_MIN_WIDTH, else 1 (cam_downscale_auto).
 * 640x480 -> 1, 1280x720 -> 2, 1920x1080 -> 2, 3840x2160 -> 4.
 */
int cfg_downscale_for(const struct cfg *c, int width, int height);

/* Pixels of one delivered frame at the configured size (sizes a frame ring slot). */
size_t cfg_frame_pixels(const struct cfg *c);

/*
 * The intrinsics for the solver when frames of full_width x full_height are
 * delivered downscaled by scale: yaml (camera.yaml) is taken as the full
 * size's and scaled (fx, fy / scale; c' = (c + 0.5) / scale - 0.5, OpenCV's
 * pixel-centre convention, an output pixel covering scale input pixels;
 * distortion unchanged), or used as it is if it already has the delivered
 * size. Returns 0 and *ret, or -EINVAL (sizes match neither, bad scale) with
 * a one-line reason in err; *ret untouched on failure.
 */
int cfg_intrinsics_for(const he_camera *yaml, int full_width, int full_height, int scale,
                       he_camera *ret, char *err, size_t errlen);

/* Capacity in poses of the pose ring for c (max window + margin, tracker rate). */
size_t cfg_pose_capacity(const struct cfg *c);

#ifdef __cplusplus
}
#endif

#endif

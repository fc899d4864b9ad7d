/*
 * camera.h: camera drivers. Each backend is an ops table (gpsd/chrony
 * style); cam_open() picks one by the prefix of a spec string:
 *
 *   v4l2:/dev/video0            a V4L2 capture device, mmap streaming
 *   v4l2-fake:RECORDING         the same V4L2 driver code, over the fake V4L2
 *                               device (drivers/v4l2_fake.h) replaying a
 *                               recording (tests/data/v4l2_NAME.rec)
 *   replay:SESSION_DIR          a session directory's rgb.txt + rgb/NNN.png on the
 *                               recorded timeline (real time, timerfd)
 *
 * A driver only turns the device into timestamped gray frames; no pairing,
 * no policy.
 *
 * Conventions: functions return 0 or a negative errno; outputs (ret_*) are
 * untouched on failure. Nothing is allocated per frame: the gray pixels (or,
 * in compressed mode, the JPEG payload) of a frame stay valid until the next
 * cam_read() or cam_close() on the same cam. A cam is used from one thread.
 */
#ifndef HE_CAMERA_H
#define HE_CAMERA_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

struct cam;

/* Where the frame timestamp was taken (V4L2_BUF_FLAG_TSTAMP_SRC_*). */
enum cam_ts_source {
	CAM_TS_EOF = 0,     /* end of frame: last pixel read out (V4L2's default) */
	CAM_TS_SOE = 1,     /* start of exposure */
	CAM_TS_UNKNOWN = 2, /* replay, or a device that does not say */
};

struct cam_frame {
	int64_t mono_ns;     /* CLOCK_MONOTONIC of the frame: the V4L2 buffer's
	                        monotonic timestamp; the time of the read if the
	                        device's timestamps are not monotonic; for replay:
	                        replay start + (t - t0) */
	double cam_ts;       /* seconds in the camera's own clock: the V4L2 buffer
	                        time; for replay the rgb.txt timestamp */
	uint32_t sequence;   /* device sequence number (replay: rgb.txt index) */
	int width, height;   /* pixels */
	int stride;          /* bytes from one row of gray to the next */
	const uint8_t *gray; /* 8-bit luma, valid until the next cam_read() */
	enum cam_ts_source ts_source;
	uint32_t fourcc;     /* pixel format it was decoded from (V4L2 fourcc) */
	const uint8_t *jpeg; /* compressed mode (cam_config.compressed), MJPEG: the
	                        frame's JPEG payload as the device sent it (starts
	                        with SOI), valid until the next cam_read(); gray is
	                        then NULL and stride 0. NULL for decoded frames */
	size_t jpeg_len;     /* bytes of jpeg (0 for decoded frames) */
	int scale;           /* the downscale factor of width x height: a jpeg is
	                        (width * scale) x (height * scale) and is to be
	                        decoded with this scale (imgconv_jpeg_gray) */
};

struct cam_config {
	uint32_t fourcc; /* wanted V4L2 pixel format (GREY, YUYV or MJPG), or 0:
	                    the first of GREY, YUYV, MJPG that the device lists */
	int width;       /* wanted size; 0 keeps the device's current size */
	int height;
	int fps;            /* wanted frame rate (VIDIOC_S_PARM), 0: device's */
	int n_buffers;      /* mmap buffers to request, 0: CAM_DEFAULT_BUFFERS */
	int reopen_ms;      /* retry interval after the device went away,
	                       0: CAM_DEFAULT_REOPEN_MS */
	int downscale;      /* deliver frames 1/downscale the size: 1, 2, 4 or 8
	                       (0 is 1), or CAM_DOWNSCALE_AUTO. v4l2: MJPEG in the
	                       DCT domain, raw formats by block averages; replay:
	                       block averages. A size it does not divide fails
	                       cam_open() with -EINVAL (auto picks one that divides) */
	int min_width;      /* CAM_DOWNSCALE_AUTO: the largest factor of 8, 4, 2
	                       dividing the negotiated size whose delivered width is
	                       >= min_width, else 1 (cam_downscale_auto); decided once
	                       the device settled on its size, kept across reopens.
	                       Must be > 0 with auto */
	size_t max_pixels;  /* CAM_DOWNSCALE_AUTO: if that factor delivers more
	                       pixels than this (the consumer's frame slot), the
	                       smallest larger one that fits and divides instead
	                       (even if narrower than min_width); 0: no limit */
	int compressed;     /* MJPEG only (GREY, YUYV and replay ignore it): 1 hands
	                       each frame's JPEG payload to the consumer undecoded
	                       (cam_frame.jpeg), after the cheap checks (bytesused
	                       within the buffer, SOI marker 0xFFD8 first); the
	                       consumer decodes it later. 0: decoded to gray here */
	size_t max_payload; /* compressed: a payload of more bytes than this (the
	                       consumer's slot) is never truncated: the driver
	                       decodes that frame to gray as in mode 0 and counts
	                       it in cam_stats.oversize. 0: no limit */
	char *err;          /* if not NULL, cam_open() writes a one-line reason for
	                       a failure here (err_len bytes, NUL-terminated) */
	size_t err_len;
};

#define CAM_DOWNSCALE_AUTO (-1) /* cam_config.downscale: pick by min_width */
#define CAM_MAX_DOWNSCALE 8     /* largest downscale factor */
#define CAM_DEFAULT_BUFFERS 4
#define CAM_MAX_BUFFERS 16
#define CAM_DEFAULT_REOPEN_MS 500
#define CAM_MAX_SIDE 8192 /* largest width or height accepted from a device or file */

struct cam_stats {
	uint64_t frames;   /* frames returned by cam_read() */
	uint64_t drops;    /* frames missing from gaps in the sequence numbers */
	uint64_t errors;   /* V4L2_BUF_FLAG_ERROR buffers requeued; replay: frames
	                      whose PNG is missing, corrupt or of the wrong size */
	uint64_t bad;      /* buffers requeued for an impossible bytesused, an MJPEG
	                      payload without the SOI marker, or a payload that
	                      does not decode */
	uint64_t lost;     /* times the device went away (ENODEV) */
	uint64_t reopens;  /* successful reopens after that */
	uint64_t skipped;  /* frames requeued undecoded before the cam_skip_until()
	                      time (not frames, not drops) */
	uint64_t oversize; /* compressed mode: frames (in frames) delivered decoded
	                      because the payload exceeded max_payload */
};

/*
 * Opens the camera named by spec ("v4l2:/dev/video0", "v4l2-fake:FILE",
 * "replay:DIR"; see above), negotiates the format and starts streaming.
 * cfg may be NULL for defaults. Returns 0 and *ret, or -EINVAL for an unknown
 * or malformed spec, -ENOENT, -ENODEV, -ENOTSUP (no usable pixel format),
 * -ENOMEM, or what the device answered; with cfg->err set, a reason.
 */
int cam_open(const char *spec, const struct cam_config *cfg, struct cam **ret);

/*
 * A file descriptor for the caller's poll loop: POLLIN means cam_read() may
 * have a frame (or needs to run: a reopen is due). It stays the same for the
 * life of the cam, across reopens after an unplug.
 */
int cam_fd(const struct cam *c);

/*
 * Non-blocking read of the next frame. Returns 1 and *ret filled, 0 if no
 * frame is ready (error buffers and bad buffers were requeued and counted,
 * or the device is gone and is being reopened), -ENODATA at the end of a
 * replay, or another negative errno for an error that stops the camera.
 * The previous frame's pixels become invalid.
 */
int cam_read(struct cam *c, struct cam_frame *ret);

/*
 * A hint from a consumer that decimates: frames whose mono_ns (as cam_read()
 * would report it, known before the payload is decoded) is earlier than
 * mono_ns are requeued without being decoded and counted in
 * cam_stats.skipped, not in frames, drops or bad. Sequence numbers and drops
 * are tracked as before (a skipped frame is no gap), and error buffers and
 * impossible bytesused values are still counted in errors and bad (v4l2); a
 * replay frame in the window is not read from disk. A frame stamped earlier
 * than the last frame returned is never skipped (a clock that went back is
 * the consumer's to see). 0 (the default after cam_open) skips nothing; the
 * time holds until changed, also across an unplug's reopen.
 */
void cam_skip_until(struct cam *c, int64_t mono_ns);

/* What a cam delivers (cam_geometry()). */
struct cam_geometry {
	int device_width; /* the size the device settled on (replay: the PNGs') */
	int device_height;
	int scale;       /* the downscale factor in use (1, 2, 4 or 8) */
	int width;       /* delivered: device_width / scale */
	int height;      /* device_height / scale */
	uint32_t fourcc; /* pixel format negotiated (V4L2 fourcc; replay: 0) */
};

/*
 * The geometry negotiated at cam_open() (after a reopen: the device's new
 * size, with the same scale). Never fails for an open cam.
 */
void cam_geometry(const struct cam *c, struct cam_geometry *ret);

/*
 * The downscale factor CAM_DOWNSCALE_AUTO picks for a width x height frame:
 * the largest of 8, 4, 2 that divides both and keeps width / factor >=
 * min_width, else 1 (also for sizes <= 0 or min_width <= 0). Pure.
 */
int cam_downscale_auto(int width, int height, int min_width);

/*
 * cam_downscale_auto(), then the next factors up to 8 (dividing both) until
 * (width / f) * (height / f) <= max_pixels (0: no limit); the last tried if
 * none fits. What CAM_DOWNSCALE_AUTO uses. Pure.
 */
int cam_downscale_fit(int width, int height, int min_width, size_t max_pixels);

/* Counters since cam_open(). */
void cam_stats(const struct cam *c, struct cam_stats *ret);

/* The most recent counted problem, in words ("" if none), for a log line. */
const char *cam_last_error(const struct cam *c);

/* The backend's name ("v4l2", "v4l2-fake", "replay"). */
const char *cam_backend(const struct cam *c);

/* Stops streaming and frees everything; NULL is fine. */
void cam_close(struct cam *c);

#ifdef __cplusplus
}
#endif

#endif

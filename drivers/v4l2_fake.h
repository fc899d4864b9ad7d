/*
 * v4l2_fake.h: a fake V4L2 capture device behind the driver's syscall seam
 * (v4l2_sys.h). It emulates the kernel's side of the protocol that the
 * driver uses (QUERYCAP, ENUM_FMT, G/S/TRY_FMT, G/S_PARM, REQBUFS, QUERYBUF,
 * mmap/munmap of the buffers, QBUF/DQBUF, STREAMON/OFF, poll), answering
 * misuse the way videobuf2 does (EINVAL for QBUF of a queued buffer or a bad
 * index, EBUSY for S_FMT or REQBUFS while buffers are allocated or mapped,
 * EINVAL for DQBUF while not streaming, ENODEV after an unplug, ...).
 *
 * It replays a recording (format below and in the README, files
 * tests/data/v4l2_NAME.rec) on its timeline from the first STREAMON:
 * record i is "captured" at start + (ts_i - ts_0) into the oldest queued
 * buffer, with the recorded sequence number and that instant as its
 * CLOCK_MONOTONIC timestamp; with no buffer queued the frame is lost, as in
 * a real driver. "error" records come back with V4L2_BUF_FLAG_ERROR; an
 * "unplug" record makes the open instance answer ENODEV (poll: POLLERR |
 * POLLHUP) and open() fail with ENOENT for its gap, after which a new open
 * gets a fresh instance that continues the timeline.
 *
 * The device fd it hands out is a real timerfd, readable whenever poll would
 * report something, so that the caller's poll/epoll loop works unchanged.
 *
 * Recording format (version 1), text header then records:
 *
 *   V4L2REC 1
 *   # comment lines: what device/setting it came from, who, when
 *   driver NAME | card NAME | bus_info NAME      (VIDIOC_QUERYCAP strings)
 *   format FOURCC WIDTH HEIGHT                   (GREY, YUYV or MJPG)
 *   interval NUM DEN                             (frame interval, seconds)
 *   timestamp monotonic eof|soe   (or "timestamp copy": buffers carry TS_US
 *                                  as an application set it, not monotonic)
 *   io read                        (optional: a device without streaming I/O)
 *   end_header
 *   frame SEQ TS_US LEN BYTESUSED\n + LEN bytes + \n
 *   error SEQ TS_US LEN BYTESUSED\n + LEN bytes + \n
 *   unplug TS_US GAP_MS
 *
 * TS_US is the recorded buffer timestamp in microseconds; BYTESUSED is what
 * the device reports (it may differ from LEN, to inject a lying device).
 *
 * Conventions: 0 or a negative errno; ret_* untouched on failure. One thread.
 */
#ifndef HE_V4L2_FAKE_H
#define HE_V4L2_FAKE_H

#include <stdint.h>
#include <stdio.h>

#include "drivers/v4l2_sys.h"

#ifdef __cplusplus
extern "C" {
#endif

struct v4l2_fake;

struct v4l2_fake_config {
	int loop;        /* at the end start over (sequence numbers and time go on) */
	int max_buffers; /* REQBUFS upper clamp, 0: V4L2_FAKE_MAX_BUFFERS */
	int hold;        /* 1: a frame due while no buffer is queued waits for one
	                    (keeping its timestamp) instead of being lost; for
	                    golden tests on slow machines (valgrind). Real
	                    devices lose it (0). */
};

#define V4L2_FAKE_MIN_BUFFERS 2           /* REQBUFS lower clamp, as many drivers */
#define V4L2_FAKE_MAX_BUFFERS 32          /* VB2_MAX_FRAME */
#define V4L2_FAKE_MAX_PAYLOAD (64u << 20) /* largest record accepted */

struct v4l2_fake_stats {
	uint64_t captured;      /* frames written into a queued buffer */
	uint64_t no_buffer;     /* frames due while no buffer was queued: lost */
	uint64_t not_streaming; /* frames due while nothing was streaming */
	uint64_t misuse;        /* calls answered EINVAL or EBUSY */
	uint64_t copy_ns;       /* time spent writing payloads into buffers ("DMA") */
	uint64_t opens;         /* successful open() calls */
	uint64_t unplugs;       /* unplug records played */
	int finished;           /* every record played (never with loop) */
};

/*
 * Loads a recording. Returns 0 and *ret, -ENOENT, -EBADMSG (err names the
 * line), -ENOMEM.
 */
int v4l2_fake_new(const char *recording, const struct v4l2_fake_config *cfg, struct v4l2_fake **ret,
                  char *err, size_t err_len);

/* The seam whose calls go to this fake (valid until v4l2_fake_free). */
const struct v4l2_sys *v4l2_fake_sys(struct v4l2_fake *f);

void v4l2_fake_stats(const struct v4l2_fake *f, struct v4l2_fake_stats *ret);

/* Frees the fake (open instances are closed); NULL is fine. */
void v4l2_fake_free(struct v4l2_fake *f);

/* ---- writing recordings (test-data generator, benchmark) ---- */

struct v4l2rec_header {
	const char *driver, *card, *bus_info; /* QUERYCAP strings */
	uint32_t fourcc;                      /* V4L2_PIX_FMT_GREY, _YUYV, _MJPEG */
	int width, height;
	uint32_t interval_num, interval_den;
	int ts_soe;          /* 1: start-of-exposure timestamps */
	const char *comment; /* provenance, '\n' separates lines */
};

/* Writes the header. Returns 0 or -EIO. */
int v4l2rec_write_header(FILE *f, const struct v4l2rec_header *h);

/* Writes a frame (error != 0: an error buffer). Returns 0 or -EIO. */
int v4l2rec_write_frame(FILE *f, int error, uint32_t seq, int64_t ts_us, const void *data,
                        size_t len, size_t bytesused);

/* Writes an unplug of gap_ms. Returns 0 or -EIO. */
int v4l2rec_write_unplug(FILE *f, int64_t ts_us, int gap_ms);

#ifdef __cplusplus
}
#endif

#endif

/*
 * cam_v4l2.c: the V4L2 camera backend. mmap streaming through the syscall
 * seam of v4l2_sys.h: QUERYCAP, format negotiation (GREY, YUYV, MJPEG),
 * REQBUFS/QUERYBUF/mmap, QBUF/DQBUF, STREAMON/OFF, poll. Frames become 8-bit
 * gray (GREY without a copy, YUYV by taking Y, MJPEG through turbojpeg) in a
 * buffer allocated at open. Sequence gaps are drops, V4L2_BUF_FLAG_ERROR
 * buffers and impossible bytesused values are requeued and counted, ENODEV
 * (unplug) closes the device and reopens it every reopen_ms. Frames before
 * the cam_skip_until() time are requeued undecoded (after the sequence,
 * error and bytesused checks, which cost nothing). In compressed mode an
 * MJPEG frame is not decoded at all: its buffer is lent to the caller with
 * the JPEG payload (as GREY's pixels are), unless the payload exceeds the
 * consumer's max_payload (then it is decoded as usual, counted oversize).
 *
 * cam_fd() is an epoll fd holding the device fd and a retry timerfd, so it
 * stays the same across reopens.
 */
#include <errno.h>
#include <fcntl.h>
#include <linux/videodev2.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/epoll.h>
#include <sys/mman.h>
#include <sys/timerfd.h>
#include <unistd.h>

#include "drivers/cam_private.h"
#include "drivers/imgconv.h"
#include "drivers/timemap.h"
#include "drivers/v4l2.h"
#include "drivers/v4l2_fake.h"

#define V4L2_MAX_FORMATS 64 /* ENUM_FMT entries looked at */
#define V4L2_PATH_MAX 256
#define NS_PER_S 1000000000LL
#define NS_PER_US 1000LL
#define NS_PER_MS 1000000LL
#define JPEG_SOI0 0xFF /* every JPEG starts with the SOI marker FF D8 */
#define JPEG_SOI1 0xD8

struct vbuf {
	void *start;
	size_t length;
};

struct v4l2_cam {
	struct cam base;
	const struct v4l2_sys *sys;
	struct v4l2_fake *fake; /* owned, for "v4l2-fake:" */
	char path[V4L2_PATH_MAX];
	struct cam_config cfg;
	int dev;      /* device fd, -1 while gone */
	int retry_fd; /* timerfd for reopen attempts */
	struct vbuf bufs[CAM_MAX_BUFFERS];
	unsigned nbufs;
	int held; /* buffer lent to the caller (GREY), or -1 */
	uint32_t fourcc;
	int width, height; /* the device's frame size */
	int scale;         /* frames are width/scale x height/scale; 0: auto, not
	                      decided yet (at the first S_FMT) */
	uint32_t bytesperline;
	size_t sizeimage;
	uint8_t *gray; /* decode target (YUYV, MJPEG) */
	size_t gray_size;
	struct imgconv_jpeg *jpeg;
	int have_seq;
	uint32_t last_seq;
	struct tmap *tmap; /* device clock -> CLOCK_MONOTONIC, for a non-monotonic one */
};

static const uint32_t preferred[] = {V4L2_PIX_FMT_GREY, V4L2_PIX_FMT_YUYV, V4L2_PIX_FMT_MJPEG, 0};

static int xioctl(struct v4l2_cam *v, unsigned long req, void *arg)
{
	return v4l2_xioctl(v->sys, v->dev, req, arg) < 0 ? -errno : 0;
}

/* Checks QUERYCAP: a video capture device with streaming I/O. */
static int check_caps(struct v4l2_cam *v)
{
	struct v4l2_capability cap;
	memset(&cap, 0, sizeof(cap));
	int rc = xioctl(v, VIDIOC_QUERYCAP, &cap);
	if (rc < 0) {
		cam_open_error(&v->cfg, "%s: VIDIOC_QUERYCAP: %s", v->path, strerror(-rc));
		return rc;
	}
	uint32_t caps =
	    (cap.capabilities & V4L2_CAP_DEVICE_CAPS) ? cap.device_caps : cap.capabilities;
	if (!(caps & V4L2_CAP_VIDEO_CAPTURE) || !(caps & V4L2_CAP_STREAMING)) {
		cam_open_error(&v->cfg, "%s (%.32s): not a streaming video capture device", v->path,
		               (const char *)cap.card);
		return -ENOTSUP;
	}
	return 0;
}

/* Picks the pixel format: cfg->fourcc if offered, else the first preferred one. */
static int pick_format(struct v4l2_cam *v, uint32_t *ret)
{
	uint32_t offered[V4L2_MAX_FORMATS];
	unsigned n = 0;
	for (; n < V4L2_MAX_FORMATS; n++) {
		struct v4l2_fmtdesc d = {.index = n, .type = V4L2_BUF_TYPE_VIDEO_CAPTURE};
		if (xioctl(v, VIDIOC_ENUM_FMT, &d) < 0) {
			break;
		}
		offered[n] = d.pixelformat;
	}
	for (const uint32_t *p = preferred; *p; p++) {
		if (v->cfg.fourcc && *p != v->cfg.fourcc) {
			continue;
		}
		for (unsigned i = 0; i < n; i++) {
			if (offered[i] == *p) {
				*ret = *p;
				return 0;
			}
		}
	}
	cam_open_error(&v->cfg, "%s: none of the %u formats offered is %s", v->path, n,
	               v->cfg.fourcc ? "the one configured" : "GREY, YUYV or MJPG");
	return -ENOTSUP;
}

/* Checks what S_FMT settled on: a format we decode, sane sizes. */
static int check_format(struct v4l2_cam *v, const struct v4l2_pix_format *p, uint32_t want)
{
	uint32_t bpp = want == V4L2_PIX_FMT_YUYV ? 2 : 1;
	if (p->pixelformat != want || p->width == 0 || p->height == 0 || p->width > CAM_MAX_SIDE ||
	    p->height > CAM_MAX_SIDE) {
		cam_open_error(&v->cfg, "%s: device settled on an unusable format %.4s %ux%u",
		               v->path, (const char *)&p->pixelformat, p->width, p->height);
		return -ENOTSUP;
	}
	v->fourcc = want;
	v->width = (int)p->width;
	v->height = (int)p->height;
	v->bytesperline = p->bytesperline;
	if (want != V4L2_PIX_FMT_MJPEG && v->bytesperline < p->width * bpp) {
		v->bytesperline = p->width * bpp; /* drivers may leave it 0 */
	}
	v->sizeimage = want == V4L2_PIX_FMT_MJPEG ? 0 : (size_t)v->bytesperline * p->height;
	if (v->scale == 0) {
		v->scale =
		    cam_downscale_fit(v->width, v->height, v->cfg.min_width, v->cfg.max_pixels);
	}
	if (v->width % v->scale || v->height % v->scale) {
		cam_open_error(&v->cfg, "%s: %dx%d is not divisible by downscale %d", v->path,
		               v->width, v->height, v->scale);
		return -EINVAL;
	}
	v->base.geom = (struct cam_geometry){.device_width = v->width,
	                                     .device_height = v->height,
	                                     .scale = v->scale,
	                                     .width = v->width / v->scale,
	                                     .height = v->height / v->scale,
	                                     .fourcc = v->fourcc};
	return 0;
}

/* S_FMT with the chosen format and configured size; S_PARM for the rate. */
static int set_format(struct v4l2_cam *v)
{
	uint32_t want = 0;
	int rc = pick_format(v, &want);
	if (rc < 0) {
		return rc;
	}
	struct v4l2_format fmt = {.type = V4L2_BUF_TYPE_VIDEO_CAPTURE};
	rc = xioctl(v, VIDIOC_G_FMT, &fmt);
	if (rc < 0) {
		cam_open_error(&v->cfg, "%s: VIDIOC_G_FMT: %s", v->path, strerror(-rc));
		return rc;
	}
	fmt.fmt.pix.pixelformat = want;
	fmt.fmt.pix.field = V4L2_FIELD_NONE;
	if (v->cfg.width > 0 && v->cfg.height > 0) {
		fmt.fmt.pix.width = (uint32_t)v->cfg.width;
		fmt.fmt.pix.height = (uint32_t)v->cfg.height;
	}
	rc = xioctl(v, VIDIOC_S_FMT, &fmt);
	if (rc < 0) {
		cam_open_error(&v->cfg, "%s: VIDIOC_S_FMT: %s", v->path, strerror(-rc));
		return rc;
	}
	rc = check_format(v, &fmt.fmt.pix, want);
	if (rc < 0 || v->cfg.fps <= 0) {
		return rc;
	}
	struct v4l2_streamparm parm = {.type = V4L2_BUF_TYPE_VIDEO_CAPTURE};
	parm.parm.capture.timeperframe.numerator = 1;
	parm.parm.capture.timeperframe.denominator = (uint32_t)v->cfg.fps;
	xioctl(v, VIDIOC_S_PARM, &parm); /* a fixed-rate device may refuse: its rate it is */
	return 0;
}

/* The decode target and decoder for the negotiated format (kept across reopens). */
static int alloc_decode(struct v4l2_cam *v)
{
	size_t need = (size_t)(v->width / v->scale) * (size_t)(v->height / v->scale);
	if ((v->fourcc != V4L2_PIX_FMT_GREY || v->scale > 1) && need > v->gray_size) {
		uint8_t *g = realloc(v->gray, need);
		if (!g) {
			return -ENOMEM;
		}
		v->gray = g;
		v->gray_size = need;
	}
	if (v->fourcc == V4L2_PIX_FMT_MJPEG && !v->jpeg) {
		return imgconv_jpeg_new(&v->jpeg);
	}
	return 0;
}

/* REQBUFS, QUERYBUF and mmap of every buffer. */
static int map_buffers(struct v4l2_cam *v)
{
	struct v4l2_requestbuffers rb = {.count = (uint32_t)v->cfg.n_buffers,
	                                 .type = V4L2_BUF_TYPE_VIDEO_CAPTURE,
	                                 .memory = V4L2_MEMORY_MMAP};
	int rc = xioctl(v, VIDIOC_REQBUFS, &rb);
	if (rc < 0 || rb.count < 2) {
		cam_open_error(&v->cfg, "%s: VIDIOC_REQBUFS: %s", v->path,
		               rc < 0 ? strerror(-rc) : "fewer than 2 buffers");
		return rc < 0 ? rc : -ENOMEM;
	}
	v->nbufs = rb.count > CAM_MAX_BUFFERS ? CAM_MAX_BUFFERS : rb.count;
	for (unsigned i = 0; i < v->nbufs; i++) {
		struct v4l2_buffer b = {
		    .index = i, .type = V4L2_BUF_TYPE_VIDEO_CAPTURE, .memory = V4L2_MEMORY_MMAP};
		rc = xioctl(v, VIDIOC_QUERYBUF, &b);
		if (rc < 0) {
			cam_open_error(&v->cfg, "%s: VIDIOC_QUERYBUF %u: %s", v->path, i,
			               strerror(-rc));
			return rc;
		}
		if (b.length < v->sizeimage) {
			cam_open_error(&v->cfg, "%s: buffer %u holds %u bytes, a frame %zu",
			               v->path, i, b.length, v->sizeimage);
			return -EINVAL;
		}
		void *p = v->sys->mmap(v->sys->ctx, b.length, PROT_READ | PROT_WRITE, MAP_SHARED,
		                       v->dev, (off_t)b.m.offset);
		if (p == MAP_FAILED) {
			rc = -errno;
			cam_open_error(&v->cfg, "%s: mmap buffer %u: %s", v->path, i,
			               strerror(-rc));
			return rc;
		}
		v->bufs[i] = (struct vbuf){.start = p, .length = b.length};
	}
	return 0;
}

static int queue(struct v4l2_cam *v, unsigned index)
{
	struct v4l2_buffer b = {
	    .index = index, .type = V4L2_BUF_TYPE_VIDEO_CAPTURE, .memory = V4L2_MEMORY_MMAP};
	return xioctl(v, VIDIOC_QBUF, &b);
}

/* Queues every buffer and starts streaming. */
static int start(struct v4l2_cam *v)
{
	for (unsigned i = 0; i < v->nbufs; i++) {
		int rc = queue(v, i);
		if (rc < 0) {
			cam_open_error(&v->cfg, "%s: VIDIOC_QBUF %u: %s", v->path, i,
			               strerror(-rc));
			return rc;
		}
	}
	int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
	int rc = xioctl(v, VIDIOC_STREAMON, &type);
	if (rc < 0) {
		cam_open_error(&v->cfg, "%s: VIDIOC_STREAMON: %s", v->path, strerror(-rc));
	}
	v->have_seq = 0; /* the sequence starts anew with every STREAMON */
	return rc;
}

/* Unmaps and closes the device; lost: it is gone, skip what cannot work. */
static void teardown(struct v4l2_cam *v, int lost)
{
	if (v->dev < 0) {
		return;
	}
	if (!lost) {
		int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
		xioctl(v, VIDIOC_STREAMOFF, &type);
	}
	for (unsigned i = 0; i < v->nbufs; i++) {
		if (v->bufs[i].start) {
			v->sys->munmap(v->sys->ctx, v->bufs[i].start, v->bufs[i].length);
		}
		v->bufs[i] = (struct vbuf){0};
	}
	if (!lost && v->nbufs) {
		struct v4l2_requestbuffers rb = {
		    .count = 0, .type = V4L2_BUF_TYPE_VIDEO_CAPTURE, .memory = V4L2_MEMORY_MMAP};
		xioctl(v, VIDIOC_REQBUFS, &rb);
	}
	v->nbufs = 0;
	v->held = -1;
	v->sys->close(v->sys->ctx, v->dev); /* also takes it out of the epoll set */
	v->dev = -1;
}

/* Opens the device and brings it to streaming. */
static int bring_up(struct v4l2_cam *v)
{
	v->dev = v->sys->open(v->sys->ctx, v->path, O_RDWR | O_NONBLOCK);
	if (v->dev < 0) {
		int rc = -errno;
		cam_open_error(&v->cfg, "%s: %s", v->path, strerror(-rc));
		return rc;
	}
	int rc = check_caps(v);
	rc = rc < 0 ? rc : set_format(v);
	rc = rc < 0 ? rc : alloc_decode(v);
	rc = rc < 0 ? rc : map_buffers(v);
	rc = rc < 0 ? rc : start(v);
	if (rc == 0) {
		struct epoll_event ev = {.events = EPOLLIN, .data.fd = v->dev};
		rc = epoll_ctl(v->base.fd, EPOLL_CTL_ADD, v->dev, &ev) < 0 ? -errno : 0;
	}
	if (rc < 0) {
		teardown(v, 0);
	}
	return rc;
}

/* Arms (periodic) or disarms the reopen timer. */
static void arm_retry(struct v4l2_cam *v, int on)
{
	int64_t ns = on ? (int64_t)v->cfg.reopen_ms * NS_PER_MS : 0;
	struct itimerspec its = {.it_value = {ns / NS_PER_S, ns % NS_PER_S},
	                         .it_interval = {ns / NS_PER_S, ns % NS_PER_S}};
	timerfd_settime(v->retry_fd, 0, &its, NULL);
}

/* The device went away: count it, close it, start retrying. */
static void lose(struct v4l2_cam *v, int err)
{
	v->base.stats.lost++;
	cam_note(&v->base, "%s: %s, reopening every %d ms", v->path, strerror(err),
	         v->cfg.reopen_ms);
	teardown(v, 1);
	arm_retry(v, 1);
}

/* While gone: on a due retry tick, try to reopen. Returns 1 if streaming again. */
static int try_reopen(struct v4l2_cam *v)
{
	uint64_t ticks;
	if (read(v->retry_fd, &ticks, sizeof(ticks)) != sizeof(ticks)) {
		return 0; /* not due yet */
	}
	struct cam_config quiet = v->cfg;
	quiet.err = NULL;
	const struct cam_config saved = v->cfg;
	v->cfg = quiet;
	int rc = bring_up(v);
	v->cfg = saved;
	if (rc < 0) {
		return 0;
	}
	arm_retry(v, 0);
	v->base.stats.reopens++;
	return 1;
}

/* Counts the sequence gap before seq. */
static void track_sequence(struct v4l2_cam *v, uint32_t seq)
{
	if (v->have_seq) {
		uint32_t gap = seq - v->last_seq - 1; /* wraps like the u32 counter */
		if (gap > 0 && gap < UINT32_MAX / 2) {
			v->base.stats.drops += gap;
		}
	}
	v->have_seq = 1;
	v->last_seq = seq;
}

/* 1 if an MJPEG payload starts with the SOI marker (0 noted). */
static int jpeg_soi_ok(struct v4l2_cam *v, const struct v4l2_buffer *b)
{
	const uint8_t *p = v->bufs[b->index].start;
	if (b->bytesused < 2 || p[0] != JPEG_SOI0 || p[1] != JPEG_SOI1) {
		cam_note(&v->base, "%s: MJPEG frame %u does not start with SOI (FF D8), requeued",
		         v->path, b->sequence);
		return 0;
	}
	return 1;
}

/* 1 if buffer b's bytesused is possible (0 noted: requeue it as bad). */
static int payload_ok(struct v4l2_cam *v, const struct v4l2_buffer *b)
{
	size_t len = v->bufs[b->index].length;
	if (b->bytesused > len || (v->sizeimage && b->bytesused < v->sizeimage) ||
	    b->bytesused == 0) {
		cam_note(&v->base, "%s: buffer %u: bytesused %u (buffer %zu, frame %zu), requeued",
		         v->path, b->index, b->bytesused, len, v->sizeimage);
		return 0;
	}
	return v->fourcc != V4L2_PIX_FMT_MJPEG || jpeg_soi_ok(v, b);
}

/* Compressed mode: 1 if buffer b goes to the caller as its JPEG payload. */
static int lend_payload(struct v4l2_cam *v, const struct v4l2_buffer *b, struct cam_frame *f)
{
	if (v->fourcc != V4L2_PIX_FMT_MJPEG || !v->cfg.compressed) {
		return 0;
	}
	if (v->cfg.max_payload && b->bytesused > v->cfg.max_payload) {
		v->base.stats.oversize++;
		cam_note(&v->base,
		         "%s: MJPEG frame %u of %u bytes exceeds the consumer's %zu, decoded",
		         v->path, b->sequence, b->bytesused, v->cfg.max_payload);
		return 0;
	}
	f->jpeg = v->bufs[b->index].start; /* lent until the next read */
	f->jpeg_len = b->bytesused;
	f->gray = NULL;
	f->stride = 0;
	return 1;
}

/* Decodes buffer b (payload_ok) into a frame. Returns 0, or -EBADMSG. */
static int decode(struct v4l2_cam *v, const struct v4l2_buffer *b, struct cam_frame *f)
{
	const uint8_t *src = v->bufs[b->index].start;
	f->width = v->width / v->scale;
	f->height = v->height / v->scale;
	f->fourcc = v->fourcc;
	f->scale = v->scale;
	f->jpeg = NULL;
	f->jpeg_len = 0;
	if (lend_payload(v, b, f)) {
		return 0;
	}
	if (v->fourcc == V4L2_PIX_FMT_GREY && v->scale == 1) {
		f->gray = src; /* lent until the next read */
		f->stride = (int)v->bytesperline;
		return 0;
	}
	f->gray = v->gray;
	f->stride = f->width;
	if (v->fourcc == V4L2_PIX_FMT_GREY) {
		imgconv_grey_copy(src, (int)v->bytesperline, v->width, v->height, v->gray,
		                  f->stride, v->scale);
		return 0;
	}
	if (v->fourcc == V4L2_PIX_FMT_YUYV) {
		imgconv_yuyv_gray(src, (int)v->bytesperline, v->width, v->height, v->gray,
		                  f->stride, v->scale);
		return 0;
	}
	int rc = imgconv_jpeg_gray(v->jpeg, src, b->bytesused, v->gray, v->width, v->height,
	                           f->stride, v->scale);
	if (rc < 0) {
		cam_note(&v->base, "%s: MJPEG frame %u does not decode (%s), requeued", v->path,
		         b->sequence, imgconv_jpeg_error(v->jpeg));
	}
	return rc;
}

/*
 * The frame's CLOCK_MONOTONIC time: the buffer's timestamp if the device
 * says it is monotonic. Else the device's own stamp mapped onto the host
 * clock by the lower envelope of (stamp, read time) pairs (timemap.h, as the
 * tracker's clock): a read delayed by scheduling, a loaded machine or a
 * burst then moves no frame in time. The read time itself (taken once,
 * before any decoding, so that the skip decision and the frame see the same
 * time) if the map has nothing yet.
 */
static int64_t frame_mono_ns(struct v4l2_cam *v, const struct v4l2_buffer *b)
{
	int64_t t =
	    (int64_t)b->timestamp.tv_sec * NS_PER_S + (int64_t)b->timestamp.tv_usec * NS_PER_US;
	int mono = (b->flags & V4L2_BUF_FLAG_TIMESTAMP_MASK) == V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC;
	if (mono) {
		return t;
	}
	int64_t now = cam_now_ns(), mapped;
	double dev_s = (double)b->timestamp.tv_sec + (double)b->timestamp.tv_usec * 1e-6;
	if (!v->tmap || tmap_add(v->tmap, dev_s, now) < 0 ||
	    tmap_map(v->tmap, dev_s, &mapped) < 0 || mapped > now) {
		return now;
	}
	return mapped;
}

/* Fills the frame's timestamps from the buffer and its frame_mono_ns(). */
static void stamp(const struct v4l2_buffer *b, int64_t mono_ns, struct cam_frame *f)
{
	f->mono_ns = mono_ns;
	f->cam_ts = (double)b->timestamp.tv_sec + (double)b->timestamp.tv_usec * 1e-6;
	f->sequence = b->sequence;
	f->ts_source = (b->flags & V4L2_BUF_FLAG_TSTAMP_SRC_MASK) == V4L2_BUF_FLAG_TSTAMP_SRC_SOE
	                   ? CAM_TS_SOE
	                   : CAM_TS_EOF;
}

/*
 * Dequeues one buffer. Returns 1 with a frame, 0 if nothing usable was
 * ready (*again set if another try may find one), or -errno.
 */
static int dequeue_one(struct v4l2_cam *v, struct cam_frame *ret, int *again)
{
	struct v4l2_buffer b = {.type = V4L2_BUF_TYPE_VIDEO_CAPTURE, .memory = V4L2_MEMORY_MMAP};
	int rc = xioctl(v, VIDIOC_DQBUF, &b);
	*again = 0;
	if (rc < 0) {
		return rc == -EAGAIN ? 0 : rc;
	}
	if (b.index >= v->nbufs) {
		return -EIO; /* the kernel never does this */
	}
	track_sequence(v, b.sequence);
	*again = 1;
	if (b.flags & V4L2_BUF_FLAG_ERROR) {
		v->base.stats.errors++;
		cam_note(&v->base, "%s: frame %u flagged V4L2_BUF_FLAG_ERROR, requeued", v->path,
		         b.sequence);
		return queue(v, b.index);
	}
	if (!payload_ok(v, &b)) {
		v->base.stats.bad++;
		return queue(v, b.index);
	}
	int64_t mono_ns = frame_mono_ns(v, &b);
	if (cam_skip(&v->base, mono_ns)) {
		return queue(v, b.index); /* before the consumer's next keep: not decoded */
	}
	struct cam_frame f;
	if (decode(v, &b, &f) < 0) {
		v->base.stats.bad++;
		return queue(v, b.index);
	}
	stamp(&b, mono_ns, &f);
	if (f.gray == v->bufs[b.index].start || f.jpeg) {
		v->held = (int)b.index;
	} else {
		rc = queue(v, b.index);
		if (rc < 0) {
			return rc;
		}
	}
	v->base.stats.frames++;
	*ret = f;
	return 1;
}

/* Returns the lent buffer (GREY, compressed MJPEG) to the driver. */
static int give_back(struct v4l2_cam *v)
{
	if (v->held < 0) {
		return 0;
	}
	int rc = queue(v, (unsigned)v->held);
	v->held = -1;
	return rc;
}

/* Reads from a live device. Same returns as cam_read(). */
static int read_live(struct v4l2_cam *v, struct cam_frame *ret)
{
	int rc = give_back(v);
	struct pollfd p = {.fd = v->dev, .events = POLLIN};
	if (rc == 0 && v->sys->poll(v->sys->ctx, &p, 1, 0) < 0) {
		rc = -errno;
	}
	if (rc == 0 && !(p.revents & (POLLIN | POLLERR | POLLHUP | POLLNVAL))) {
		return 0;
	}
	for (unsigned tries = 0; rc == 0 && tries <= v->nbufs; tries++) {
		int again = 0;
		rc = dequeue_one(v, ret, &again);
		if (rc != 0 || !again) {
			break;
		}
	}
	if (rc == -ENODEV || rc == -EIO || rc == -EPIPE ||
	    (rc == 0 && (p.revents & (POLLHUP | POLLNVAL)))) {
		lose(v, rc ? -rc : ENODEV);
		return 0;
	}
	return rc;
}

static int v4l2_read(struct cam *c, struct cam_frame *ret)
{
	struct v4l2_cam *v = (struct v4l2_cam *)c;
	if (v->dev < 0 && !try_reopen(v)) {
		return 0;
	}
	return read_live(v, ret);
}

static void v4l2_close(struct cam *c)
{
	struct v4l2_cam *v = (struct v4l2_cam *)c;
	if (!v) {
		return;
	}
	teardown(v, 0);
	if (v->retry_fd >= 0) {
		close(v->retry_fd);
	}
	if (v->base.fd >= 0) {
		close(v->base.fd);
	}
	imgconv_jpeg_free(v->jpeg);
	tmap_free(v->tmap);
	free(v->gray);
	v4l2_fake_free(v->fake);
	free(v);
}

/* Allocates the cam with its epoll set and retry timer. */
static int v4l2_new(const char *path, const struct cam_config *cfg, const struct v4l2_sys *sys,
                    struct v4l2_cam **ret)
{
	struct v4l2_cam *v = calloc(1, sizeof(*v));
	if (!v) {
		return -ENOMEM;
	}
	v->base.ops = &cam_v4l2_ops;
	v->sys = sys;
	v->dev = -1;
	v->held = -1;
	v->cfg = cfg ? *cfg : (struct cam_config){0};
	if (v->cfg.n_buffers <= 0) {
		v->cfg.n_buffers = CAM_DEFAULT_BUFFERS;
	}
	v->cfg.n_buffers = v->cfg.n_buffers > CAM_MAX_BUFFERS ? CAM_MAX_BUFFERS : v->cfg.n_buffers;
	v->cfg.reopen_ms = v->cfg.reopen_ms > 0 ? v->cfg.reopen_ms : CAM_DEFAULT_REOPEN_MS;
	v->scale = v->cfg.downscale == 0 ? 1 : v->cfg.downscale;
	if (v->scale == CAM_DOWNSCALE_AUTO && v->cfg.min_width > 0) {
		v->scale = 0; /* decided when the device has settled on a size */
	} else if (v->scale != 1 && v->scale != 2 && v->scale != 4 && v->scale != 8) {
		cam_open_error(cfg, "downscale %d: must be 1, 2, 4, 8 or auto with min_width > 0",
		               v->cfg.downscale);
		free(v);
		return -EINVAL;
	}
	snprintf(v->path, sizeof(v->path), "%s", path);
	v->tmap = tmap_new(NULL); /* NULL (ENOMEM): read times, as before */
	v->base.fd = epoll_create1(EPOLL_CLOEXEC);
	v->retry_fd = timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC);
	struct epoll_event ev = {.events = EPOLLIN, .data.fd = v->retry_fd};
	if (v->base.fd < 0 || v->retry_fd < 0 ||
	    epoll_ctl(v->base.fd, EPOLL_CTL_ADD, v->retry_fd, &ev) < 0) {
		int rc = -errno;
		v4l2_close(&v->base);
		return rc;
	}
	*ret = v;
	return 0;
}

int cam_v4l2_open_sys(const char *path, const struct cam_config *cfg, const struct v4l2_sys *sys,
                      struct cam **ret)
{
	struct v4l2_cam *v = NULL;
	if (!path || strlen(path) >= V4L2_PATH_MAX || !sys) {
		return -EINVAL;
	}
	int rc = v4l2_new(path, cfg, sys, &v);
	if (rc < 0) {
		return rc;
	}
	rc = bring_up(v);
	if (rc < 0) {
		v4l2_close(&v->base);
		return rc;
	}
	*ret = &v->base;
	return 0;
}

static int v4l2_open(const char *arg, const struct cam_config *cfg, struct cam **ret)
{
	return cam_v4l2_open_sys(arg, cfg, &v4l2_sys_libc, ret);
}

/* "v4l2-fake:RECORDING": the same driver over a fake device it owns (looping). */
static int v4l2_fake_open(const char *arg, const struct cam_config *cfg, struct cam **ret)
{
	struct v4l2_fake *fake = NULL;
	struct v4l2_fake_config fc = {.loop = 0};
	char err[CAM_ERROR_LEN] = "";
	int rc = v4l2_fake_new(arg, &fc, &fake, err, sizeof(err));
	if (rc < 0) {
		cam_open_error(cfg, "%s", err);
		return rc;
	}
	struct cam *c = NULL;
	rc = cam_v4l2_open_sys("/dev/video-fake", cfg, v4l2_fake_sys(fake), &c);
	if (rc < 0) {
		v4l2_fake_free(fake);
		return rc;
	}
	((struct v4l2_cam *)c)->fake = fake;
	*ret = c;
	return 0;
}

const struct cam_ops cam_v4l2_ops = {
    .name = "v4l2",
    .open = v4l2_open,
    .read = v4l2_read,
    .close = v4l2_close,
};

const struct cam_ops cam_v4l2_fake_ops = {
    .name = "v4l2-fake",
    .open = v4l2_fake_open,
    .read = v4l2_read,
    .close = v4l2_close,
};

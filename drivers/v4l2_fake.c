/*
 * v4l2_fake.c: the fake V4L2 capture device (see v4l2_fake.h). It plays the
 * kernel's part of the videobuf2 protocol for one capture queue with MMAP
 * buffers, and replays a recording on its timeline.
 */
#include "drivers/v4l2_fake.h"

#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <linux/videodev2.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <sys/timerfd.h>
#include <time.h>
#include <unistd.h>

#define FAKE_MAX_INST 4   /* open instances (one live, the others unplugged) */
#define FAKE_MAX_MAPS 128 /* buffer mappings tracked */
#define FAKE_MAX_RECORDS 1000000
#define FAKE_MAX_FILE (1u << 30)
#define FAKE_LINE_MAX 256
#define FAKE_PAGE 4096
#define FAKE_KERNEL_VERSION ((6u << 16) | (1u << 8)) /* what QUERYCAP says: 6.1.0 */
#define NS_PER_US 1000LL
#define NS_PER_S 1000000000LL
#define NS_PER_MS 1000000LL

enum rec_kind { REC_FRAME, REC_ERROR, REC_UNPLUG };

struct rec {
	enum rec_kind kind;
	uint32_t seq;
	int64_t ts_us;
	const uint8_t *data;
	size_t len;
	size_t bytesused;
	int gap_ms;
};

enum buf_state { BUF_DEQUEUED, BUF_QUEUED, BUF_DONE };

struct fbuf {
	enum buf_state state;
	int maps;                /* live mappings of this buffer */
	struct v4l2_buffer done; /* what DQBUF returns once it is done */
};

struct inst {
	int used;
	int fd; /* the real timerfd handed out */
	int nonblock;
	int gone; /* unplugged: everything answers ENODEV */
	int streaming;
	unsigned nbufs;
	struct fbuf bufs[V4L2_FAKE_MAX_BUFFERS];
	size_t buflen; /* page-aligned buffer size */
	int memfd;
	uint8_t *mem; /* the fake's own mapping of all buffers */
	unsigned queued[V4L2_FAKE_MAX_BUFFERS], qhead, qn; /* FIFO of queued */
	unsigned donel[V4L2_FAKE_MAX_BUFFERS], dhead, dn;  /* FIFO of done */
};

struct map {
	void *addr;
	size_t len;
	int inst;
	unsigned buf;
};

struct v4l2_fake {
	struct v4l2_sys sys;
	struct v4l2_fake_config cfg;
	uint8_t *file;
	size_t file_len;
	char driver[16], card[32], bus_info[32];
	uint32_t fourcc;
	int width, height;
	uint32_t inum, iden;
	int ts_soe;
	int ts_copy;   /* "timestamp copy": recorded times, not monotonic */
	int read_only; /* "io read": no streaming I/O (refused by drivers) */
	struct rec *recs;
	size_t nrec, idx;
	int64_t start_ns;      /* timeline origin (first STREAMON), 0 before */
	int64_t loop_us;       /* added to recorded times after each loop */
	uint32_t loop_seq;     /* added to recorded sequence numbers */
	int64_t gone_until_ns; /* open() answers ENOENT before this */
	struct inst inst[FAKE_MAX_INST];
	struct map maps[FAKE_MAX_MAPS];
	struct v4l2_fake_stats st;
};

static int64_t now_ns(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (int64_t)ts.tv_sec * NS_PER_S + ts.tv_nsec;
}

/* Sets errno and returns -1, counting EINVAL/EBUSY answers as misuse. */
static int fail(struct v4l2_fake *f, int e)
{
	if (e == EINVAL || e == EBUSY) {
		f->st.misuse++;
	}
	errno = e;
	return -1;
}

static void set_err(char *err, size_t len, const char *fmt, ...)
{
	if (!err || !len) {
		return;
	}
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(err, len, fmt, ap);
	va_end(ap);
}

/* ---- loading a recording ---- */

/* Copies the next line (without its newline) of the file at *pos into line. */
static int next_line(struct v4l2_fake *f, size_t *pos, char *line, size_t cap)
{
	size_t n = 0;
	if (*pos >= f->file_len) {
		return 0;
	}
	while (*pos < f->file_len && f->file[*pos] != '\n') {
		if (n + 1 >= cap) {
			return -EBADMSG;
		}
		line[n++] = (char)f->file[(*pos)++];
	}
	if (*pos < f->file_len) {
		(*pos)++;
	}
	line[n] = '\0';
	return 1;
}

static uint32_t parse_fourcc(const char *s)
{
	if (strlen(s) != 4) {
		return 0;
	}
	return v4l2_fourcc(s[0], s[1], s[2], s[3]);
}

/* Applies one header line; returns 1 at end_header, 0 for more, -EBADMSG. */
static int header_line(struct v4l2_fake *f, const char *line)
{
	char a[64], b[64];
	int w, h;
	unsigned n, d;

	if (line[0] == '#' || line[0] == '\0') {
		return 0;
	}
	if (!strcmp(line, "end_header")) {
		return 1;
	}
	if (sscanf(line, "driver %15s", f->driver) == 1 ||
	    sscanf(line, "card %31[^\n]", f->card) == 1 ||
	    sscanf(line, "bus_info %31s", f->bus_info) == 1) {
		return 0;
	}
	if (sscanf(line, "format %63s %d %d", a, &w, &h) == 3) {
		f->fourcc = parse_fourcc(a);
		f->width = w;
		f->height = h;
		return (f->fourcc && w > 0 && h > 0 && w <= 8192 && h <= 8192) ? 0 : -EBADMSG;
	}
	if (sscanf(line, "interval %u %u", &n, &d) == 2) {
		f->inum = n;
		f->iden = d;
		return (n > 0 && d > 0) ? 0 : -EBADMSG;
	}
	if (!strcmp(line, "timestamp copy")) {
		f->ts_copy = 1;
		return 0;
	}
	if (!strcmp(line, "io read")) {
		f->read_only = 1;
		return 0;
	}
	if (sscanf(line, "timestamp %63s %63s", a, b) == 2 && !strcmp(a, "monotonic")) {
		f->ts_soe = !strcmp(b, "soe");
		return (f->ts_soe || !strcmp(b, "eof")) ? 0 : -EBADMSG;
	}
	return -EBADMSG;
}

/* Parses one record starting at *pos. Returns 1, 0 at the end, -EBADMSG. */
static int record(struct v4l2_fake *f, size_t *pos, struct rec *r)
{
	char line[FAKE_LINE_MAX], kind[16];
	unsigned long long seq, len, used;
	long long ts;
	int gap;

	int rc = next_line(f, pos, line, sizeof(line));
	if (rc <= 0) {
		return rc;
	}
	if (sscanf(line, "unplug %lld %d", &ts, &gap) == 2) {
		*r = (struct rec){.kind = REC_UNPLUG, .ts_us = ts, .gap_ms = gap};
		return gap >= 0 ? 1 : -EBADMSG;
	}
	if (sscanf(line, "%15s %llu %lld %llu %llu", kind, &seq, &ts, &len, &used) != 5 ||
	    (strcmp(kind, "frame") && strcmp(kind, "error")) || seq > UINT32_MAX ||
	    len > V4L2_FAKE_MAX_PAYLOAD || used > UINT32_MAX || len + 1 > f->file_len - *pos) {
		return -EBADMSG;
	}
	*r = (struct rec){.kind = kind[0] == 'e' ? REC_ERROR : REC_FRAME,
	                  .seq = (uint32_t)seq,
	                  .ts_us = ts,
	                  .data = f->file + *pos,
	                  .len = len,
	                  .bytesused = used};
	*pos += len;
	if (f->file[*pos] != '\n') {
		return -EBADMSG;
	}
	(*pos)++;
	return 1;
}

/* Reads the whole file into f->file. */
static int slurp(struct v4l2_fake *f, const char *path)
{
	struct stat sb;
	int fd = open(path, O_RDONLY | O_CLOEXEC);
	if (fd < 0) {
		return -errno;
	}
	int rc = -EBADMSG;
	if (fstat(fd, &sb) < 0 || sb.st_size <= 0 || (uint64_t)sb.st_size > FAKE_MAX_FILE) {
		goto out;
	}
	rc = -ENOMEM;
	f->file = malloc((size_t)sb.st_size);
	if (!f->file) {
		goto out;
	}
	f->file_len = (size_t)sb.st_size;
	for (size_t got = 0; got < f->file_len;) {
		ssize_t n = read(fd, f->file + got, f->file_len - got);
		if (n <= 0) {
			rc = -EIO;
			goto out;
		}
		got += (size_t)n;
	}
	rc = 0;
out:
	close(fd);
	return rc;
}

/* Parses header and records of the loaded file. */
static int parse(struct v4l2_fake *f, char *err, size_t err_len)
{
	char line[FAKE_LINE_MAX];
	size_t pos = 0, cap = 0;
	int lineno = 1, rc;

	if (next_line(f, &pos, line, sizeof(line)) <= 0 || strcmp(line, "V4L2REC 1")) {
		set_err(err, err_len, "line 1: not a V4L2REC 1 recording");
		return -EBADMSG;
	}
	do {
		lineno++;
		if (next_line(f, &pos, line, sizeof(line)) <= 0) {
			set_err(err, err_len, "line %d: header without end_header", lineno);
			return -EBADMSG;
		}
		rc = header_line(f, line);
		if (rc < 0) {
			set_err(err, err_len, "line %d: bad header line '%.40s'", lineno, line);
			return rc;
		}
	} while (rc == 0);
	if (!f->fourcc || !f->iden) {
		set_err(err, err_len, "header lacks format or interval");
		return -EBADMSG;
	}
	for (;;) {
		struct rec r;
		lineno++;
		rc = record(f, &pos, &r);
		if (rc == 0) {
			break;
		}
		if (rc < 0 || f->nrec >= FAKE_MAX_RECORDS ||
		    (f->nrec && r.ts_us < f->recs[f->nrec - 1].ts_us)) {
			set_err(err, err_len, "record %zu (line %d): malformed or out of order",
			        f->nrec + 1, lineno);
			return -EBADMSG;
		}
		if (f->nrec == cap) {
			cap = cap ? 2 * cap : 64;
			struct rec *n = realloc(f->recs, cap * sizeof(*n));
			if (!n) {
				return -ENOMEM;
			}
			f->recs = n;
		}
		f->recs[f->nrec++] = r;
	}
	if (!f->nrec) {
		set_err(err, err_len, "no records");
		return -EBADMSG;
	}
	return 0;
}

static int fake_open(void *ctx, const char *path, int flags);
static int fake_close(void *ctx, int fd);
static int fake_ioctl(void *ctx, int fd, unsigned long req, void *arg);
static void *fake_mmap(void *ctx, size_t len, int prot, int flags, int fd, off_t off);
static int fake_munmap(void *ctx, void *addr, size_t len);
static int fake_poll(void *ctx, struct pollfd *fds, nfds_t n, int timeout_ms);

int v4l2_fake_new(const char *recording, const struct v4l2_fake_config *cfg, struct v4l2_fake **ret,
                  char *err, size_t err_len)
{
	struct v4l2_fake *f = calloc(1, sizeof(*f));
	if (!f) {
		return -ENOMEM;
	}
	if (cfg) {
		f->cfg = *cfg;
	}
	if (f->cfg.max_buffers <= 0 || f->cfg.max_buffers > V4L2_FAKE_MAX_BUFFERS) {
		f->cfg.max_buffers = V4L2_FAKE_MAX_BUFFERS;
	}
	snprintf(f->driver, sizeof(f->driver), "v4l2-fake");
	snprintf(f->card, sizeof(f->card), "recording");
	snprintf(f->bus_info, sizeof(f->bus_info), "platform:v4l2-fake");
	int rc = slurp(f, recording);
	if (rc < 0) {
		set_err(err, err_len, "%s: %s", recording, strerror(-rc));
		goto fail;
	}
	rc = parse(f, err, err_len);
	if (rc < 0) {
		goto fail;
	}
	for (int i = 0; i < FAKE_MAX_INST; i++) {
		f->inst[i].fd = -1;
		f->inst[i].memfd = -1;
	}
	f->sys = (struct v4l2_sys){
	    .open = fake_open,
	    .close = fake_close,
	    .ioctl = fake_ioctl,
	    .mmap = fake_mmap,
	    .munmap = fake_munmap,
	    .poll = fake_poll,
	    .ctx = f,
	};
	*ret = f;
	return 0;
fail:
	v4l2_fake_free(f);
	return rc;
}

const struct v4l2_sys *v4l2_fake_sys(struct v4l2_fake *f)
{
	return &f->sys;
}

void v4l2_fake_stats(const struct v4l2_fake *f, struct v4l2_fake_stats *ret)
{
	*ret = f->st;
}

/* ---- buffers and the timeline ---- */

static size_t sizeimage(const struct v4l2_fake *f)
{
	size_t px = (size_t)f->width * (size_t)f->height;
	return f->fourcc == V4L2_PIX_FMT_GREY ? px : 2 * px;
}

static uint32_t bytesperline(const struct v4l2_fake *f)
{
	if (f->fourcc == V4L2_PIX_FMT_GREY) {
		return (uint32_t)f->width;
	}
	return f->fourcc == V4L2_PIX_FMT_YUYV ? 2u * (uint32_t)f->width : 0;
}

/* Frees an instance's buffer memory (the caller's mappings stay valid). */
static void free_bufs(struct inst *in)
{
	if (in->mem) {
		munmap(in->mem, in->buflen * in->nbufs);
		in->mem = NULL;
	}
	if (in->memfd >= 0) {
		close(in->memfd);
		in->memfd = -1;
	}
	in->nbufs = 0;
	in->qn = in->dn = 0;
}

static int64_t due_ns(const struct v4l2_fake *f, const struct rec *r)
{
	return f->start_ns + (r->ts_us + f->loop_us - f->recs[0].ts_us) * NS_PER_US;
}

static struct inst *live_inst(struct v4l2_fake *f)
{
	for (int i = 0; i < FAKE_MAX_INST; i++) {
		if (f->inst[i].used && !f->inst[i].gone) {
			return &f->inst[i];
		}
	}
	return NULL;
}

/* Writes record r into the oldest queued buffer of in, as captured at t. */
static void capture(struct v4l2_fake *f, struct inst *in, const struct rec *r, int64_t t)
{
	unsigned i = in->queued[in->qhead];
	in->qhead = (in->qhead + 1) % V4L2_FAKE_MAX_BUFFERS;
	in->qn--;
	size_t n = r->len < in->buflen ? r->len : in->buflen;
	int64_t c0 = now_ns();
	memcpy(in->mem + (size_t)i * in->buflen, r->data, n);
	f->st.copy_ns += (uint64_t)(now_ns() - c0);
	struct v4l2_buffer *b = &in->bufs[i].done;
	memset(b, 0, sizeof(*b));
	b->index = i;
	b->type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
	b->memory = V4L2_MEMORY_MMAP;
	b->bytesused = (uint32_t)r->bytesused;
	b->length = (uint32_t)in->buflen;
	b->m.offset = (uint32_t)((size_t)i * in->buflen);
	b->field = V4L2_FIELD_NONE;
	b->sequence = r->seq + f->loop_seq;
	if (f->ts_copy) {
		t = r->ts_us * NS_PER_US; /* as the application that fed it set them */
	}
	b->timestamp.tv_sec = t / NS_PER_S;
	b->timestamp.tv_usec = (t % NS_PER_S) / NS_PER_US;
	b->flags = (f->ts_copy ? V4L2_BUF_FLAG_TIMESTAMP_COPY : V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC) |
	           (f->ts_soe ? V4L2_BUF_FLAG_TSTAMP_SRC_SOE : V4L2_BUF_FLAG_TSTAMP_SRC_EOF) |
	           (r->kind == REC_ERROR ? V4L2_BUF_FLAG_ERROR : 0);
	in->bufs[i].state = BUF_DONE;
	in->donel[(in->dhead + in->dn) % V4L2_FAKE_MAX_BUFFERS] = i;
	in->dn++;
	f->st.captured++;
}

/* Plays record r, due at t. */
static void play(struct v4l2_fake *f, const struct rec *r, int64_t t)
{
	struct inst *in = live_inst(f);
	if (r->kind == REC_UNPLUG) {
		f->st.unplugs++;
		f->gone_until_ns = t + r->gap_ms * NS_PER_MS;
		if (in) {
			in->gone = 1;
			in->streaming = 0;
			free_bufs(in);
		}
		return;
	}
	if (!in || !in->streaming) {
		f->st.not_streaming++;
	} else if (in->qn == 0) {
		f->st.no_buffer++;
	} else {
		capture(f, in, r, t);
	}
}

/* 1 if record r must wait for a queued buffer (cfg.hold). */
static int holding(struct v4l2_fake *f, const struct rec *r)
{
	struct inst *in = live_inst(f);
	return f->cfg.hold && r->kind != REC_UNPLUG && in && in->streaming && in->qn == 0;
}

/* Plays every record due by now. */
static void advance(struct v4l2_fake *f)
{
	if (!f->start_ns) {
		return;
	}
	int64_t now = now_ns();
	while (f->idx < f->nrec && due_ns(f, &f->recs[f->idx]) <= now) {
		const struct rec *r = &f->recs[f->idx];
		if (holding(f, r)) {
			break;
		}
		play(f, r, due_ns(f, r));
		f->idx++;
		if (f->idx == f->nrec && f->cfg.loop) {
			const struct rec *first = &f->recs[0], *last = &f->recs[f->nrec - 1];
			f->loop_us += last->ts_us - first->ts_us +
			              (int64_t)f->inum * 1000000 / (int64_t)f->iden;
			f->loop_seq += last->seq - first->seq + 1;
			f->idx = 0;
		}
	}
	f->st.finished = f->idx >= f->nrec;
}

/* Arms every instance's timerfd so that it is readable when poll has news. */
static void rearm(struct v4l2_fake *f)
{
	for (int i = 0; i < FAKE_MAX_INST; i++) {
		struct inst *in = &f->inst[i];
		if (!in->used) {
			continue;
		}
		struct itimerspec its = {0};
		int64_t t = 0;
		if (in->gone || in->dn > 0 || !in->streaming) {
			t = 1; /* already past: readable now */
		} else if (f->idx < f->nrec && !holding(f, &f->recs[f->idx])) {
			t = due_ns(f, &f->recs[f->idx]);
		}
		its.it_value.tv_sec = t / NS_PER_S;
		its.it_value.tv_nsec = t % NS_PER_S;
		timerfd_settime(in->fd, TFD_TIMER_ABSTIME, &its, NULL);
	}
}

static struct inst *find_inst(struct v4l2_fake *f, int fd)
{
	for (int i = 0; i < FAKE_MAX_INST; i++) {
		if (f->inst[i].used && f->inst[i].fd == fd) {
			return &f->inst[i];
		}
	}
	return NULL;
}

/* ---- the seam ---- */

static int fake_open(void *ctx, const char *path, int flags)
{
	struct v4l2_fake *f = ctx;
	advance(f);
	if (now_ns() < f->gone_until_ns) {
		errno = ENOENT;
		return -1;
	}
	if (live_inst(f)) {
		return fail(f, EBUSY);
	}
	for (int i = 0; i < FAKE_MAX_INST; i++) {
		struct inst *in = &f->inst[i];
		if (in->used) {
			continue;
		}
		int fd = timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC);
		if (fd < 0) {
			return -1;
		}
		memset(in, 0, sizeof(*in));
		in->used = 1;
		in->fd = fd;
		in->memfd = -1;
		in->nonblock = !!(flags & O_NONBLOCK);
		f->st.opens++;
		rearm(f);
		return fd;
	}
	errno = EMFILE;
	return -1;
}

static int fake_close(void *ctx, int fd)
{
	struct v4l2_fake *f = ctx;
	struct inst *in = find_inst(f, fd);
	if (!in) {
		errno = EBADF;
		return -1;
	}
	free_bufs(in);
	close(in->fd);
	in->used = 0;
	in->fd = -1;
	return 0;
}

static int fill_fmt(struct v4l2_fake *f, struct v4l2_format *fmt)
{
	if (fmt->type != V4L2_BUF_TYPE_VIDEO_CAPTURE) {
		return fail(f, EINVAL);
	}
	/* The device has one mode: whatever was asked, this is what it does. */
	memset(&fmt->fmt.pix, 0, sizeof(fmt->fmt.pix));
	fmt->fmt.pix.width = (uint32_t)f->width;
	fmt->fmt.pix.height = (uint32_t)f->height;
	fmt->fmt.pix.pixelformat = f->fourcc;
	fmt->fmt.pix.field = V4L2_FIELD_NONE;
	fmt->fmt.pix.bytesperline = bytesperline(f);
	fmt->fmt.pix.sizeimage = (uint32_t)sizeimage(f);
	fmt->fmt.pix.colorspace = V4L2_COLORSPACE_SRGB;
	return 0;
}

static int do_querycap(struct v4l2_fake *f, struct v4l2_capability *cap)
{
	memset(cap, 0, sizeof(*cap));
	snprintf((char *)cap->driver, sizeof(cap->driver), "%s", f->driver);
	snprintf((char *)cap->card, sizeof(cap->card), "%s", f->card);
	snprintf((char *)cap->bus_info, sizeof(cap->bus_info), "%s", f->bus_info);
	cap->version = FAKE_KERNEL_VERSION;
	cap->device_caps =
	    V4L2_CAP_VIDEO_CAPTURE | (f->read_only ? V4L2_CAP_READWRITE : V4L2_CAP_STREAMING);
	cap->capabilities = cap->device_caps | V4L2_CAP_DEVICE_CAPS;
	return 0;
}

static int do_enum_fmt(struct v4l2_fake *f, struct v4l2_fmtdesc *d)
{
	if (d->type != V4L2_BUF_TYPE_VIDEO_CAPTURE) {
		return fail(f, EINVAL);
	}
	if (d->index != 0) {
		errno = EINVAL; /* the end of the list, not a misuse */
		return -1;
	}
	uint32_t index = d->index;
	memset(d, 0, sizeof(*d));
	d->index = index;
	d->type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
	d->pixelformat = f->fourcc;
	d->flags = f->fourcc == V4L2_PIX_FMT_MJPEG ? V4L2_FMT_FLAG_COMPRESSED : 0;
	snprintf((char *)d->description, sizeof(d->description), "%.4s", (const char *)&f->fourcc);
	return 0;
}

static int do_parm(struct v4l2_fake *f, struct v4l2_streamparm *p)
{
	if (p->type != V4L2_BUF_TYPE_VIDEO_CAPTURE) {
		return fail(f, EINVAL);
	}
	memset(&p->parm.capture, 0, sizeof(p->parm.capture));
	p->parm.capture.capability = V4L2_CAP_TIMEPERFRAME;
	p->parm.capture.timeperframe.numerator = f->inum;
	p->parm.capture.timeperframe.denominator = f->iden;
	p->parm.capture.readbuffers = 0;
	return 0;
}

static int mapped(const struct inst *in)
{
	for (unsigned i = 0; i < in->nbufs; i++) {
		if (in->bufs[i].maps > 0) {
			return 1;
		}
	}
	return 0;
}

static int do_reqbufs(struct v4l2_fake *f, struct inst *in, struct v4l2_requestbuffers *rb)
{
	if (rb->type != V4L2_BUF_TYPE_VIDEO_CAPTURE || rb->memory != V4L2_MEMORY_MMAP) {
		return fail(f, EINVAL);
	}
	if (in->streaming || (in->nbufs && mapped(in))) {
		return fail(f, EBUSY);
	}
	free_bufs(in);
	if (rb->count == 0) {
		return 0;
	}
	unsigned n = rb->count;
	n = n < V4L2_FAKE_MIN_BUFFERS ? V4L2_FAKE_MIN_BUFFERS : n;
	n = n > (unsigned)f->cfg.max_buffers ? (unsigned)f->cfg.max_buffers : n;
	in->buflen = (sizeimage(f) + FAKE_PAGE - 1) / FAKE_PAGE * FAKE_PAGE;
	in->memfd = memfd_create("v4l2-fake", MFD_CLOEXEC);
	if (in->memfd < 0 || ftruncate(in->memfd, (off_t)(in->buflen * n)) < 0) {
		free_bufs(in);
		errno = ENOMEM;
		return -1;
	}
	in->mem = mmap(NULL, in->buflen * n, PROT_READ | PROT_WRITE, MAP_SHARED, in->memfd, 0);
	if (in->mem == MAP_FAILED) {
		in->mem = NULL;
		free_bufs(in);
		errno = ENOMEM;
		return -1;
	}
	in->nbufs = n;
	memset(in->bufs, 0, sizeof(in->bufs));
	rb->count = n;
	rb->capabilities = V4L2_BUF_CAP_SUPPORTS_MMAP;
	return 0;
}

static int check_buf(struct v4l2_fake *f, struct inst *in, const struct v4l2_buffer *b)
{
	if (b->type != V4L2_BUF_TYPE_VIDEO_CAPTURE || b->memory != V4L2_MEMORY_MMAP ||
	    b->index >= in->nbufs) {
		return fail(f, EINVAL);
	}
	return 0;
}

static int do_querybuf(struct v4l2_fake *f, struct inst *in, struct v4l2_buffer *b)
{
	if (b->type != V4L2_BUF_TYPE_VIDEO_CAPTURE || b->index >= in->nbufs) {
		return fail(f, EINVAL);
	}
	unsigned i = b->index;
	memset(b, 0, sizeof(*b));
	b->index = i;
	b->type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
	b->memory = V4L2_MEMORY_MMAP;
	b->length = (uint32_t)in->buflen;
	b->m.offset = (uint32_t)(i * in->buflen);
	b->flags = (in->bufs[i].maps ? V4L2_BUF_FLAG_MAPPED : 0) |
	           (in->bufs[i].state == BUF_QUEUED ? V4L2_BUF_FLAG_QUEUED : 0) |
	           (in->bufs[i].state == BUF_DONE ? V4L2_BUF_FLAG_DONE : 0) |
	           V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC;
	return 0;
}

static int do_qbuf(struct v4l2_fake *f, struct inst *in, struct v4l2_buffer *b)
{
	if (check_buf(f, in, b) < 0) {
		return -1;
	}
	if (in->bufs[b->index].state != BUF_DEQUEUED) {
		return fail(f, EINVAL); /* vb2: "buffer is not in dequeued state" */
	}
	advance(f);
	in->bufs[b->index].state = BUF_QUEUED;
	in->queued[(in->qhead + in->qn) % V4L2_FAKE_MAX_BUFFERS] = b->index;
	in->qn++;
	b->flags |= V4L2_BUF_FLAG_QUEUED;
	return 0;
}

static int do_dqbuf(struct v4l2_fake *f, struct inst *in, struct v4l2_buffer *b)
{
	if (b->type != V4L2_BUF_TYPE_VIDEO_CAPTURE || b->memory != V4L2_MEMORY_MMAP) {
		return fail(f, EINVAL);
	}
	for (;;) {
		if (!in->streaming) {
			return fail(f, EINVAL);
		}
		advance(f);
		if (in->gone) {
			errno = ENODEV;
			return -1;
		}
		if (in->dn > 0) {
			break;
		}
		if (in->nonblock) {
			errno = EAGAIN;
			return -1;
		}
		rearm(f);
		struct pollfd p = {.fd = in->fd, .events = POLLIN};
		poll(&p, 1, -1);
	}
	unsigned i = in->donel[in->dhead];
	in->dhead = (in->dhead + 1) % V4L2_FAKE_MAX_BUFFERS;
	in->dn--;
	in->bufs[i].state = BUF_DEQUEUED;
	*b = in->bufs[i].done;
	if (in->bufs[i].maps) {
		b->flags |= V4L2_BUF_FLAG_MAPPED;
	}
	return 0;
}

static int do_stream(struct v4l2_fake *f, struct inst *in, const int *type, int on)
{
	if (*type != V4L2_BUF_TYPE_VIDEO_CAPTURE) {
		return fail(f, EINVAL);
	}
	if (!on) {
		in->streaming = 0;
		for (unsigned i = 0; i < in->nbufs; i++) {
			in->bufs[i].state = BUF_DEQUEUED;
		}
		in->qn = in->dn = 0;
		return 0;
	}
	if (in->nbufs == 0) {
		return fail(f, EINVAL);
	}
	advance(f);
	in->streaming = 1;
	if (!f->start_ns) {
		f->start_ns = now_ns();
	}
	return 0;
}

/* Dispatches the ioctls that need buffers/queue state. */
static int queue_ioctl(struct v4l2_fake *f, struct inst *in, unsigned long req, void *arg)
{
	switch (req) {
	case VIDIOC_REQBUFS:
		return do_reqbufs(f, in, arg);
	case VIDIOC_QUERYBUF:
		return do_querybuf(f, in, arg);
	case VIDIOC_QBUF:
		return do_qbuf(f, in, arg);
	case VIDIOC_DQBUF:
		return do_dqbuf(f, in, arg);
	case VIDIOC_STREAMON:
		return do_stream(f, in, arg, 1);
	case VIDIOC_STREAMOFF:
		return do_stream(f, in, arg, 0);
	default:
		errno = ENOTTY;
		return -1;
	}
}

static int fake_ioctl(void *ctx, int fd, unsigned long req, void *arg)
{
	struct v4l2_fake *f = ctx;
	struct inst *in = find_inst(f, fd);
	int rc;
	if (!in) {
		errno = EBADF;
		return -1;
	}
	advance(f);
	if (in->gone) {
		errno = ENODEV;
		return -1;
	}
	if (!arg) {
		errno = EFAULT;
		return -1;
	}
	switch (req) {
	case VIDIOC_QUERYCAP:
		rc = do_querycap(f, arg);
		break;
	case VIDIOC_ENUM_FMT:
		rc = do_enum_fmt(f, arg);
		break;
	case VIDIOC_S_FMT:
		rc = in->nbufs ? fail(f, EBUSY) : fill_fmt(f, arg);
		break;
	case VIDIOC_G_FMT:
	case VIDIOC_TRY_FMT:
		rc = fill_fmt(f, arg);
		break;
	case VIDIOC_G_PARM:
	case VIDIOC_S_PARM:
		rc = do_parm(f, arg);
		break;
	default:
		rc = queue_ioctl(f, in, req, arg);
		break;
	}
	rearm(f);
	return rc;
}

static void *fake_mmap(void *ctx, size_t len, int prot, int flags, int fd, off_t off)
{
	struct v4l2_fake *f = ctx;
	struct inst *in = find_inst(f, fd);
	if (!in || in->gone) {
		errno = in ? ENODEV : EBADF;
		return MAP_FAILED;
	}
	if (!(flags & MAP_SHARED) || in->nbufs == 0 || off < 0 || (size_t)off % in->buflen ||
	    (size_t)off / in->buflen >= in->nbufs || len == 0 || len > in->buflen) {
		fail(f, EINVAL);
		return MAP_FAILED;
	}
	int slot = -1;
	for (int i = 0; i < FAKE_MAX_MAPS && slot < 0; i++) {
		slot = f->maps[i].addr ? -1 : i;
	}
	if (slot < 0) {
		errno = ENOMEM;
		return MAP_FAILED;
	}
	void *p = mmap(NULL, len, prot, MAP_SHARED, in->memfd, off);
	if (p == MAP_FAILED) {
		return p;
	}
	unsigned b = (unsigned)((size_t)off / in->buflen);
	f->maps[slot] = (struct map){.addr = p, .len = len, .inst = (int)(in - f->inst), .buf = b};
	in->bufs[b].maps++;
	return p;
}

static int fake_munmap(void *ctx, void *addr, size_t len)
{
	struct v4l2_fake *f = ctx;
	for (int i = 0; i < FAKE_MAX_MAPS; i++) {
		struct map *m = &f->maps[i];
		if (m->addr != addr) {
			continue;
		}
		struct inst *in = &f->inst[m->inst];
		if (in->used && m->buf < in->nbufs && in->bufs[m->buf].maps > 0) {
			in->bufs[m->buf].maps--;
		}
		m->addr = NULL;
		break;
	}
	return munmap(addr, len);
}

/* What poll reports for one instance right now. */
static short revents_of(struct v4l2_fake *f, struct inst *in, short events)
{
	if (!in) {
		return POLLNVAL;
	}
	if (in->gone) {
		return POLLERR | POLLHUP;
	}
	if (!in->streaming) {
		return POLLERR;
	}
	return in->dn > 0 ? (short)(events & (POLLIN | POLLRDNORM)) : 0;
}

static int fake_poll(void *ctx, struct pollfd *fds, nfds_t n, int timeout_ms)
{
	struct v4l2_fake *f = ctx;
	for (;;) {
		int ready = 0;
		advance(f);
		for (nfds_t i = 0; i < n; i++) {
			fds[i].revents = revents_of(f, find_inst(f, fds[i].fd), fds[i].events);
			ready += fds[i].revents != 0;
		}
		rearm(f);
		if (ready || timeout_ms == 0) {
			return ready;
		}
		/* The timerfds fire when the next record is due. */
		struct pollfd real[FAKE_MAX_INST];
		nfds_t m = 0;
		for (nfds_t i = 0; i < n && m < FAKE_MAX_INST; i++) {
			real[m++] = (struct pollfd){.fd = fds[i].fd, .events = POLLIN};
		}
		int rc = poll(real, m, timeout_ms);
		if (rc <= 0) {
			return rc;
		}
		timeout_ms = 0;
	}
}

void v4l2_fake_free(struct v4l2_fake *f)
{
	if (!f) {
		return;
	}
	for (int i = 0; i < FAKE_MAX_INST; i++) {
		if (f->inst[i].used) {
			fake_close(f, f->inst[i].fd);
		}
	}
	free(f->recs);
	free(f->file);
	free(f);
}

/* ---- writing recordings ---- */

static const char *fourcc_str(uint32_t fcc, char out[5])
{
	for (int i = 0; i < 4; i++) {
		out[i] = (char)((fcc >> (8 * i)) & 0xff);
	}
	out[4] = '\0';
	return out;
}

int v4l2rec_write_header(FILE *f, const struct v4l2rec_header *h)
{
	char fcc[5];
	fprintf(f, "V4L2REC 1\n");
	for (const char *c = h->comment; c && *c;) {
		const char *e = strchr(c, '\n');
		int n = e ? (int)(e - c) : (int)strlen(c);
		fprintf(f, "# %.*s\n", n, c);
		c += n + (e ? 1 : 0);
	}
	fprintf(f, "driver %s\ncard %s\nbus_info %s\n", h->driver, h->card, h->bus_info);
	fprintf(f, "format %s %d %d\n", fourcc_str(h->fourcc, fcc), h->width, h->height);
	fprintf(f, "interval %u %u\n", h->interval_num, h->interval_den);
	fprintf(f, "timestamp monotonic %s\nend_header\n", h->ts_soe ? "soe" : "eof");
	return ferror(f) ? -EIO : 0;
}

int v4l2rec_write_frame(FILE *f, int error, uint32_t seq, int64_t ts_us, const void *data,
                        size_t len, size_t bytesused)
{
	fprintf(f, "%s %" PRIu32 " %" PRId64 " %zu %zu\n", error ? "error" : "frame", seq, ts_us,
	        len, bytesused);
	if (len && fwrite(data, 1, len, f) != len) {
		return -EIO;
	}
	fputc('\n', f);
	return ferror(f) ? -EIO : 0;
}

int v4l2rec_write_unplug(FILE *f, int64_t ts_us, int gap_ms)
{
	fprintf(f, "unplug %" PRId64 " %d\n", ts_us, gap_ms);
	return ferror(f) ? -EIO : 0;
}

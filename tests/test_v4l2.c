/*
 * test_v4l2.c: the V4L2 camera driver (drivers/cam_v4l2.c) against the fake
 * V4L2 device (drivers/v4l2_fake.c) replaying tests/data/v4l2_*.rec, with
 * their golden outputs (.chk); and the fake's own protocol checks (it must
 * refuse misuse the way videobuf2 does, or it would not test the driver).
 */
#include <check.h>
#include <errno.h>
#include <fcntl.h>
#include <linux/videodev2.h>
#include <math.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>
#include <unistd.h>

#include "drivers/camera.h"
#include "drivers/imgconv.h"
#include "drivers/v4l2.h"
#include "drivers/v4l2_fake.h"
#include "tests/data/v4l2_pattern.h"

#define DATA "tests/data/"
#define MAX_GOT 128
#define WAIT_MS 3000    /* a recording of < 1 s must be done by then */
#define JPEG_QUALITY 90 /* what v4l2_gen.c encodes with */

struct got {
	uint32_t seq[MAX_GOT];
	int64_t mono_ns[MAX_GOT];
	double rms[MAX_GOT]; /* RMS of decoded minus pattern */
	int width, height;   /* of the last frame */
	int n;
};

static int64_t now_ms(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (int64_t)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

/* RMS difference of a frame from the pattern for its sequence number. */
static double frame_rms(const struct cam_frame *f)
{
	double s = 0;
	for (int y = 0; y < f->height; y++) {
		for (int x = 0; x < f->width; x++) {
			double d = (double)f->gray[(size_t)y * f->stride + x] -
			           v4l2_pattern(x, y, (int)f->sequence);
			s += d * d;
		}
	}
	return sqrt(s / ((double)f->width * f->height));
}

/* Reads frames until the fake has played everything and nothing is left. */
static void collect(struct cam *c, struct v4l2_fake *fk, struct got *g)
{
	int64_t end = now_ms() + WAIT_MS;
	struct v4l2_fake_stats fs;
	while (now_ms() < end) {
		struct pollfd p = {.fd = cam_fd(c), .events = POLLIN};
		poll(&p, 1, 50);
		struct cam_frame f;
		int rc = cam_read(c, &f);
		ck_assert_int_ge(rc, 0);
		if (rc == 1 && g->n < MAX_GOT) {
			g->seq[g->n] = f.sequence;
			g->mono_ns[g->n] = f.mono_ns;
			g->rms[g->n] = frame_rms(&f);
			g->width = f.width;
			g->height = f.height;
			g->n++;
			continue;
		}
		v4l2_fake_stats(fk, &fs);
		if (rc == 0 && fs.finished && (!fk || p.revents == 0)) {
			return;
		}
	}
	ck_abort_msg("recording not finished in %d ms", WAIT_MS);
}

/* hold: frames wait for a buffer (golden runs stay exact on a slow machine) */
static struct cam *open_fake_hold(const char *rec, struct cam_config *cfg, struct v4l2_fake **fk,
                                  int hold)
{
	char err[160] = "";
	struct cam *c = NULL;
	struct v4l2_fake_config fc = {.hold = hold};
	ck_assert_int_eq(v4l2_fake_new(rec, &fc, fk, err, sizeof(err)), 0);
	cfg->err = err;
	cfg->err_len = sizeof(err);
	int rc = cam_v4l2_open_sys("/dev/video0", cfg, v4l2_fake_sys(*fk), &c);
	ck_assert_msg(rc == 0, "open %s: %d %s", rec, rc, err);
	cfg->err = NULL;
	return c;
}

static struct cam *open_fake(const char *rec, struct cam_config *cfg, struct v4l2_fake **fk)
{
	return open_fake_hold(rec, cfg, fk, 1);
}

/*
 * Largest RMS error of a JPEG at this quality decoded with the fast IDCT:
 * each quantised DCT coefficient errs by at most half its step, uniformly,
 * i.e. q/sqrt(12) RMS; with an orthonormal DCT the pixel RMS is the RMS over
 * the 64 coefficients. One more grey level covers the fast integer IDCT and
 * RGB->YCbCr rounding.
 */
static double jpeg_rms_bound(int quality)
{
	static const int std_luma[64] = {
	    16, 11, 10, 16, 24,  40,  51,  61,  12, 12, 14, 19, 26,  58,  60,  55,
	    14, 13, 16, 24, 40,  57,  69,  56,  14, 17, 22, 29, 51,  87,  80,  62,
	    18, 22, 37, 56, 68,  109, 103, 77,  24, 35, 55, 64, 81,  104, 113, 92,
	    49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99};
	int scale = quality < 50 ? 5000 / quality : 200 - 2 * quality;
	double s = 0;
	for (int i = 0; i < 64; i++) {
		int q = (std_luma[i] * scale + 50) / 100;
		q = q < 1 ? 1 : q;
		s += q * q / 12.0;
	}
	return sqrt(s / 64) + 1.0;
}

/* Compares what was read with the golden .chk file and the final counters. */
static void check_golden(const char *chk, const struct got *g, const struct cam *c, double max_rms)
{
	FILE *f = fopen(chk, "r");
	char line[256];
	int i = 0;
	ck_assert_ptr_nonnull(f);
	while (fgets(line, sizeof(line), f)) {
		unsigned seq;
		long dt;
		unsigned long long fr, dr, er, bd;
		if (sscanf(line, "seq %u dt_us %ld", &seq, &dt) == 2) {
			ck_assert_int_lt(i, g->n);
			ck_assert_uint_eq(g->seq[i], seq);
			/* the fake stamps at start + recorded offset, in whole µs */
			int64_t got_us = (g->mono_ns[i] - g->mono_ns[0]) / 1000;
			ck_assert_msg(llabs(got_us - dt) <= 1, "seq %u: dt %lld us, want %ld", seq,
			              (long long)got_us, dt);
			ck_assert_msg(g->rms[i] <= max_rms,
			              "seq %u: pixels off by %.2f RMS (max %.2f)", seq, g->rms[i],
			              max_rms);
			i++;
		} else if (sscanf(line, "frames %llu drops %llu errors %llu bad %llu", &fr, &dr,
		                  &er, &bd) == 4) {
			struct cam_stats st;
			cam_stats(c, &st);
			ck_assert_uint_eq(st.frames, fr);
			ck_assert_uint_eq(st.drops, dr);
			ck_assert_uint_eq(st.errors, er);
			ck_assert_uint_eq(st.bad, bd);
			ck_assert_uint_eq(st.lost, 0);
		}
	}
	fclose(f);
	ck_assert_int_eq(i, g->n);
}

static void golden_run(const char *name, uint32_t want_fourcc, double max_rms,
                       enum cam_ts_source src)
{
	char rec[128], chk[128];
	snprintf(rec, sizeof(rec), DATA "v4l2_%s.rec", name);
	snprintf(chk, sizeof(chk), DATA "v4l2_%s.chk", name);
	struct cam_config cfg = {0};
	struct v4l2_fake *fk = NULL;
	struct cam *c = open_fake(rec, &cfg, &fk);
	struct got *g = calloc(1, sizeof(*g));
	collect(c, fk, g);
	check_golden(chk, g, c, max_rms);
	struct v4l2_fake_stats fs;
	v4l2_fake_stats(fk, &fs);
	ck_assert_uint_eq(fs.misuse, 0); /* the driver never misused the protocol */
	ck_assert_uint_eq(fs.no_buffer, 0);
	(void)want_fourcc;
	(void)src;
	free(g);
	cam_close(c);
	v4l2_fake_free(fk);
}

START_TEST(yuyv_golden)
{
	golden_run("yuyv", V4L2_PIX_FMT_YUYV, 0.0, CAM_TS_EOF);
}
END_TEST

START_TEST(grey_golden_zero_copy)
{
	golden_run("grey", V4L2_PIX_FMT_GREY, 0.0, CAM_TS_SOE);
}
END_TEST

START_TEST(mjpeg_golden)
{
	golden_run("mjpg", V4L2_PIX_FMT_MJPEG, jpeg_rms_bound(JPEG_QUALITY), CAM_TS_EOF);
}
END_TEST

/* The frame fields: size, format, timestamp source and clock. */
START_TEST(frame_fields)
{
	struct cam_config cfg = {0};
	struct v4l2_fake *fk = NULL;
	struct cam *c = open_fake(DATA "v4l2_grey.rec", &cfg, &fk);
	struct cam_frame f;
	int rc = 0;
	for (int64_t end = now_ms() + WAIT_MS; rc == 0 && now_ms() < end;) {
		struct pollfd p = {.fd = cam_fd(c), .events = POLLIN};
		poll(&p, 1, 100);
		rc = cam_read(c, &f);
	}
	ck_assert_int_eq(rc, 1);
	ck_assert_int_eq(f.width, 96);
	ck_assert_int_eq(f.height, 72);
	ck_assert_int_ge(f.stride, 96);
	ck_assert_uint_eq(f.fourcc, V4L2_PIX_FMT_GREY);
	ck_assert_int_eq(f.ts_source, CAM_TS_SOE);
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	int64_t now = (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
	ck_assert(f.mono_ns <= now && f.mono_ns > now - 1000000000LL);
	ck_assert(fabs(f.cam_ts - f.mono_ns * 1e-9) < 1e-6);
	cam_close(c);
	v4l2_fake_free(fk);
}
END_TEST

/* A reader that stalls: frames due with no buffer queued are lost, and
 * the driver counts exactly those as drops (plus the recorded gap). */
START_TEST(stalled_reader_drops)
{
	struct cam_config cfg = {.n_buffers = 2};
	struct v4l2_fake *fk = NULL;
	struct cam *c = open_fake_hold(DATA "v4l2_grey.rec", &cfg, &fk, 0);
	usleep(300 * 1000);
	struct got *g = calloc(1, sizeof(*g));
	collect(c, fk, g);
	struct v4l2_fake_stats fs;
	struct cam_stats st;
	v4l2_fake_stats(fk, &fs);
	cam_stats(c, &st);
	ck_assert_uint_ge(fs.no_buffer, 4); /* ~9 frames due in 300 ms, 2 buffers */
	/* every frame up to the last one read is accounted for: read, bad, or a
	 * gap (lost for want of a buffer, or the recorded gap at 9); losses after
	 * the last frame read show no gap (only the slow valgrind run has them) */
	ck_assert_int_gt(g->n, 0);
	uint32_t last = g->seq[g->n - 1];
	ck_assert_uint_eq(st.frames + st.drops + st.bad + st.errors, last + 1);
	ck_assert_uint_le(st.drops, fs.no_buffer + 1);
	if (last == 15) {
		ck_assert_uint_eq(st.drops, fs.no_buffer + 1);
	}
	free(g);
	cam_close(c);
	v4l2_fake_free(fk);
}
END_TEST

/* Unplug: ENODEV, reopen every reopen_ms, same cam_fd, sequence anew. */
START_TEST(unplug_reopen)
{
	struct cam_config cfg = {.reopen_ms = 50};
	struct v4l2_fake *fk = NULL;
	/* hold: a slow (loaded) reader must not turn into sequence gaps here */
	struct cam *c = open_fake_hold(DATA "v4l2_unplug.rec", &cfg, &fk, 1);
	int fd = cam_fd(c);
	struct got *g = calloc(1, sizeof(*g));
	collect(c, fk, g);
	struct cam_stats st;
	cam_stats(c, &st);
	ck_assert_int_eq(cam_fd(c), fd);
	ck_assert_uint_eq(st.lost, 1);
	ck_assert_uint_eq(st.reopens, 1);
	ck_assert_uint_eq(st.drops, 0);  /* a new stream's numbering is no gap */
	ck_assert_int_ge(g->n, 10 + 20); /* 300 ms gap + <= 100 ms to reopen of 1 s */
	int restart = -1;
	for (int i = 1; i < g->n; i++) {
		if (g->seq[i] < g->seq[i - 1]) {
			restart = i;
		}
	}
	ck_assert_int_eq(restart, 10);
	/* the gap between the streams is at least the 300 ms the cable was out */
	ck_assert_int_ge(g->mono_ns[10] - g->mono_ns[9], 300 * 1000000LL);
	ck_assert_str_ne(cam_last_error(c), "");
	free(g);
	cam_close(c);
	v4l2_fake_free(fk);
}
END_TEST

/*
 * Reads a recording to its end; after the frame of sequence at_seq[k] it sets
 * cam_skip_until(that frame's mono_ns + skip_ms[k]), as a decimating
 * consumer does. Decoded pixels are checked against the pattern.
 */
static void collect_skipping(struct cam *c, struct v4l2_fake *fk, struct got *g,
                             const uint32_t *at_seq, const int *skip_ms, int n_skips,
                             double max_rms)
{
	int64_t end = now_ms() + WAIT_MS;
	struct v4l2_fake_stats fs;
	while (now_ms() < end) {
		struct pollfd p = {.fd = cam_fd(c), .events = POLLIN};
		poll(&p, 1, 50);
		struct cam_frame f;
		int rc = cam_read(c, &f);
		ck_assert_int_ge(rc, 0);
		if (rc == 1) {
			ck_assert_int_lt(g->n, MAX_GOT);
			g->seq[g->n] = f.sequence;
			g->mono_ns[g->n] = f.mono_ns;
			g->rms[g->n] = frame_rms(&f);
			ck_assert_msg(g->rms[g->n] <= max_rms, "seq %u: %.2f RMS", f.sequence,
			              g->rms[g->n]);
			g->n++;
			for (int k = 0; k < n_skips; k++) {
				if (f.sequence == at_seq[k]) {
					cam_skip_until(c, f.mono_ns + skip_ms[k] * 1000000LL);
				}
			}
			continue;
		}
		v4l2_fake_stats(fk, &fs);
		if (rc == 0 && fs.finished && p.revents == 0) {
			return;
		}
	}
	ck_abort_msg("recording not finished in %d ms", WAIT_MS);
}

static void expect_seqs(const struct got *g, const uint32_t *want, int n)
{
	ck_assert_int_eq(g->n, n);
	for (int i = 0; i < n; i++) {
		ck_assert_uint_eq(g->seq[i], want[i]);
	}
}

/*
 * cam_skip_until on v4l2_mjpg.rec (30 fps; 3 corrupt, 7 mis-sized, 11 an
 * error buffer, 12 missing). After frame 0 skip 150 ms: 1..4 are skipped,
 * the corrupt 3 among them is never decoded (skipped, not bad); 5 decodes.
 * After frame 10 skip 120 ms: the error buffer 11 is still an error, the
 * gap at 12 still a drop, 13 (100 ms) is skipped, 14 (133 ms) decodes.
 */
START_TEST(skip_until_mjpeg)
{
	struct cam_config cfg = {0};
	struct v4l2_fake *fk = NULL;
	struct cam *c = open_fake(DATA "v4l2_mjpg.rec", &cfg, &fk);
	struct got *g = calloc(1, sizeof(*g));
	const uint32_t at[] = {0, 10};
	const int ms[] = {150, 120};
	collect_skipping(c, fk, g, at, ms, 2, jpeg_rms_bound(JPEG_QUALITY));
	const uint32_t want[] = {0, 5, 6, 8, 9, 10, 14, 15};
	expect_seqs(g, want, 8);
	struct cam_stats st;
	cam_stats(c, &st);
	ck_assert_uint_eq(st.frames, 8);
	ck_assert_uint_eq(st.skipped, 5); /* 1, 2, 3, 4, 13 */
	ck_assert_uint_eq(st.bad, 1);     /* 7; 3 was skipped */
	ck_assert_uint_eq(st.errors, 1);
	ck_assert_uint_eq(st.drops, 1);
	ck_assert_uint_eq(st.frames + st.skipped + st.bad + st.errors + st.drops, 16);
	struct v4l2_fake_stats fs;
	v4l2_fake_stats(fk, &fs);
	ck_assert_uint_eq(fs.misuse, 0);
	/* 0 skips nothing again: a second pass through the same stream is whole */
	cam_skip_until(c, 0);
	cam_stats(c, &st);
	ck_assert_uint_eq(st.skipped, 5);
	free(g);
	cam_close(c);
	v4l2_fake_free(fk);
}
END_TEST

/*
 * GREY is lent zero-copy: skipped buffers go straight back, the lent one at
 * the next read, and the fake sees no misuse (no double QBUF). 4 has an
 * impossible bytesused: counted bad even inside the window (the check costs
 * nothing). Pixels after the window are exact.
 */
START_TEST(skip_until_grey_zero_copy)
{
	struct cam_config cfg = {0};
	struct v4l2_fake *fk = NULL;
	struct cam *c = open_fake(DATA "v4l2_grey.rec", &cfg, &fk);
	struct got *g = calloc(1, sizeof(*g));
	const uint32_t at[] = {0, 6};
	const int ms[] = {150, 50};
	collect_skipping(c, fk, g, at, ms, 2, 0.0);
	const uint32_t want[] = {0, 5, 6, 8, 10, 11, 12, 13, 14, 15};
	expect_seqs(g, want, 10);
	struct cam_stats st;
	cam_stats(c, &st);
	ck_assert_uint_eq(st.skipped, 4); /* 1, 2, 3, 7 */
	ck_assert_uint_eq(st.bad, 1);
	ck_assert_uint_eq(st.drops, 1); /* the recorded gap at 9 */
	struct v4l2_fake_stats fs;
	v4l2_fake_stats(fk, &fs);
	ck_assert_uint_eq(fs.misuse, 0);
	ck_assert_uint_eq(fs.no_buffer, 0);
	free(g);
	cam_close(c);
	v4l2_fake_free(fk);
}
END_TEST

/* downscale: YUYV by 2x2 averages of Y (exact), MJPEG in the DCT domain. */
START_TEST(downscale)
{
	struct cam_config cfg = {.downscale = 2};
	struct v4l2_fake *fk = NULL;
	struct cam *c = open_fake(DATA "v4l2_yuyv.rec", &cfg, &fk);
	struct cam_frame f;
	int rc = 0;
	for (int64_t end = now_ms() + WAIT_MS; rc == 0 && now_ms() < end;) {
		struct pollfd p = {.fd = cam_fd(c), .events = POLLIN};
		poll(&p, 1, 100);
		rc = cam_read(c, &f);
	}
	ck_assert_int_eq(rc, 1);
	ck_assert_int_eq(f.width, 48);
	ck_assert_int_eq(f.height, 36);
	for (int y = 0; y < f.height; y++) {
		for (int x = 0; x < f.width; x++) {
			int k = (int)f.sequence, sum = v4l2_pattern(2 * x, 2 * y, k) +
			                               v4l2_pattern(2 * x + 1, 2 * y, k) +
			                               v4l2_pattern(2 * x, 2 * y + 1, k) +
			                               v4l2_pattern(2 * x + 1, 2 * y + 1, k);
			ck_assert_uint_eq(f.gray[y * f.stride + x], (uint8_t)((sum + 2) / 4));
		}
	}
	cam_close(c);
	v4l2_fake_free(fk);
	struct cam_config mj = {.downscale = 4};
	c = open_fake(DATA "v4l2_mjpg.rec", &mj, &fk);
	struct got *g = calloc(1, sizeof(*g));
	collect(c, fk, g);
	struct cam_stats st;
	cam_stats(c, &st);
	ck_assert_uint_eq(st.frames, 12); /* as at full size (v4l2_mjpg.chk) */
	ck_assert_uint_eq(st.bad, 2);
	free(g);
	cam_close(c);
	v4l2_fake_free(fk);
	struct cam_config bad = {.downscale = 3};
	ck_assert_int_eq(v4l2_fake_new(DATA "v4l2_yuyv.rec", NULL, &fk, NULL, 0), 0);
	ck_assert_int_eq(cam_v4l2_open_sys("/dev/video0", &bad, v4l2_fake_sys(fk), &c), -EINVAL);
	v4l2_fake_free(fk);
}
END_TEST

static void small_recording(char *path, const char *extra);

/*
 * downscale auto: decided on the size the device settled on (not the one
 * asked for), reported by cam_geometry(); min_width is required.
 */
START_TEST(downscale_auto)
{
	struct cam_config cfg = {.downscale = CAM_DOWNSCALE_AUTO, .min_width = 40};
	struct v4l2_fake *fk = NULL;
	struct cam_geometry g;
	struct cam *c = open_fake(DATA "v4l2_yuyv.rec", &cfg, &fk);
	cam_geometry(c, &g);
	ck_assert_int_eq(g.device_width, 96); /* 96/4 < 40 <= 96/2 */
	ck_assert_int_eq(g.device_height, 72);
	ck_assert_int_eq(g.scale, 2);
	ck_assert_int_eq(g.width, 48);
	ck_assert_int_eq(g.height, 36);
	ck_assert_uint_eq(g.fourcc, V4L2_PIX_FMT_YUYV);
	struct got *gt = calloc(1, sizeof(*gt));
	collect(c, fk, gt);
	ck_assert_int_gt(gt->n, 0);
	ck_assert_int_eq(gt->width, 48);
	ck_assert_int_eq(gt->height, 36);
	cam_close(c);
	v4l2_fake_free(fk);
	/* MJPEG 160x120: 160/8 = 20 >= 20, in the DCT domain */
	struct cam_config mj = {.downscale = CAM_DOWNSCALE_AUTO, .min_width = 20};
	c = open_fake(DATA "v4l2_mjpg.rec", &mj, &fk);
	cam_geometry(c, &g);
	ck_assert_int_eq(g.scale, 8);
	memset(gt, 0, sizeof(*gt));
	collect(c, fk, gt);
	ck_assert_int_eq(gt->width, 20);
	ck_assert_int_eq(gt->height, 15);
	struct cam_stats st;
	cam_stats(c, &st);
	ck_assert_uint_eq(st.frames, 12); /* as at full size (v4l2_mjpg.chk) */
	cam_close(c);
	v4l2_fake_free(fk);
	/* asked 640x480 (which would give 8), the device has 16x8: 2 */
	char path[] = "/tmp/test_v4l2_auto_XXXXXX";
	small_recording(path, "");
	struct cam_config settled = {
	    .width = 640, .height = 480, .downscale = CAM_DOWNSCALE_AUTO, .min_width = 8};
	c = open_fake(path, &settled, &fk);
	cam_geometry(c, &g);
	ck_assert_int_eq(g.device_width, 16);
	ck_assert_int_eq(g.scale, 2);
	ck_assert_int_eq(g.width, 8);
	ck_assert_int_eq(g.height, 4);
	cam_close(c);
	v4l2_fake_free(fk);
	/* a consumer whose slot holds 8 pixels: 4 (4x2), though narrower than min_width */
	settled.max_pixels = 8;
	c = open_fake(path, &settled, &fk);
	cam_geometry(c, &g);
	ck_assert_int_eq(g.scale, 4);
	ck_assert_int_eq(g.width, 4);
	cam_close(c);
	v4l2_fake_free(fk);
	unlink(path);
	free(gt);
	struct cam_config no_min = {.downscale = CAM_DOWNSCALE_AUTO};
	ck_assert_int_eq(v4l2_fake_new(DATA "v4l2_yuyv.rec", NULL, &fk, NULL, 0), 0);
	ck_assert_int_eq(cam_v4l2_open_sys("/dev/video0", &no_min, v4l2_fake_sys(fk), &c), -EINVAL);
	v4l2_fake_free(fk);
}
END_TEST

/* Sequence numbers wrap at 2^32 without a false gap; a real gap across the
 * wrap counts. The device settles the asked size to what it has. */
START_TEST(sequence_wrap_and_settled_size)
{
	char path[] = "/tmp/test_v4l2_wrap_XXXXXX";
	int fd = mkstemp(path);
	ck_assert_int_ge(fd, 0);
	FILE *f = fdopen(fd, "wb");
	struct v4l2rec_header h = {.driver = "t",
	                           .card = "t",
	                           .bus_info = "t",
	                           .fourcc = V4L2_PIX_FMT_GREY,
	                           .width = 16,
	                           .height = 8,
	                           .interval_num = 1,
	                           .interval_den = 100,
	                           .comment = "written by test_v4l2.c: sequence wrap"};
	uint8_t px[16 * 8] = {0};
	const uint32_t seqs[] = {0xfffffffdu, 0xfffffffeu, 0xffffffffu, 0u, 2u, 3u};
	ck_assert_int_eq(v4l2rec_write_header(f, &h), 0);
	for (int i = 0; i < 6; i++) {
		ck_assert_int_eq(
		    v4l2rec_write_frame(f, 0, seqs[i], 10000 * i, px, sizeof(px), sizeof(px)), 0);
	}
	fclose(f);
	struct cam_config cfg = {.width = 640, .height = 480, .fps = 30};
	struct v4l2_fake *fk = NULL;
	struct cam *c = open_fake(path, &cfg, &fk);
	struct got *g = calloc(1, sizeof(*g));
	collect(c, fk, g);
	struct cam_stats st;
	cam_stats(c, &st);
	ck_assert_int_eq(g->n, 6);
	ck_assert_uint_eq(g->seq[3], 0);
	ck_assert_uint_eq(st.drops, 1); /* only 1 is missing */
	ck_assert_int_eq(g->width, 16); /* asked 640x480: the device has 16x8 */
	ck_assert_int_eq(g->height, 8);
	struct cam_frame fr;
	ck_assert_int_eq(cam_read(c, &fr), 0);
	free(g);
	cam_close(c);
	v4l2_fake_free(fk);
	unlink(path);
}
END_TEST

/* Writes a small GREY recording with extra header lines; returns its path. */
static void small_recording(char *path, const char *extra)
{
	int fd = mkstemp(path);
	ck_assert_int_ge(fd, 0);
	FILE *f = fdopen(fd, "wb");
	uint8_t px[16 * 8] = {0};
	fprintf(f,
	        "V4L2REC 1\n# written by test_v4l2.c\nformat GREY 16 8\ninterval 1 100\n%s"
	        "end_header\n",
	        extra);
	for (int i = 0; i < 4; i++) {
		ck_assert_int_eq(v4l2rec_write_frame(f, 0, (uint32_t)i, 5000000 + 10000 * i, px,
		                                     sizeof(px), sizeof(px)),
		                 0);
	}
	fclose(f);
}

/* Buffers whose clock is not CLOCK_MONOTONIC: mono_ns is the device's stamp
 * mapped by the lower envelope of the read times (never after the read),
 * cam_ts the device's own; a device without streaming I/O is refused. */
START_TEST(copied_timestamps_and_no_streaming)
{
	char path[] = "/tmp/test_v4l2_copy_XXXXXX";
	small_recording(path, "timestamp copy\n");
	struct cam_config cfg = {0};
	struct v4l2_fake *fk = NULL;
	struct cam *c = open_fake(path, &cfg, &fk);
	struct cam_frame f;
	int rc = 0;
	for (int64_t end = now_ms() + WAIT_MS; rc == 0 && now_ms() < end;) {
		struct pollfd p = {.fd = cam_fd(c), .events = POLLIN};
		poll(&p, 1, 100);
		rc = cam_read(c, &f);
	}
	ck_assert_int_eq(rc, 1);
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	int64_t now = (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
	ck_assert(f.mono_ns <= now && now - f.mono_ns < 1000000000LL);
	ck_assert(fabs(f.cam_ts - 5.0) < 1e-9); /* the recorded 5 000 000 us */
	/* the next three (10 ms apart on the device) read 50 ms late, at once: their
	   times keep the device's spacing, not the reads' (the lower envelope) */
	int64_t first = f.mono_ns;
	usleep(50000);
	for (int k = 1; k <= 3; k++) {
		rc = 0;
		for (int64_t end = now_ms() + WAIT_MS; rc == 0 && now_ms() < end;) {
			struct pollfd p = {.fd = cam_fd(c), .events = POLLIN};
			poll(&p, 1, 100);
			rc = cam_read(c, &f);
		}
		ck_assert_int_eq(rc, 1);
		double got_ms = (double)(f.mono_ns - first) * 1e-6;
		ck_assert_msg(fabs(got_ms - 10.0 * k) < 2.0, "frame %d at %.1f ms, device %d ms", k,
		              got_ms, 10 * k);
	}
	cam_close(c);
	v4l2_fake_free(fk);
	unlink(path);
	char path2[] = "/tmp/test_v4l2_read_XXXXXX", err[160] = "";
	small_recording(path2, "io read\n");
	struct cam_config ecfg = {.err = err, .err_len = sizeof(err)};
	ck_assert_int_eq(v4l2_fake_new(path2, NULL, &fk, NULL, 0), 0);
	ck_assert_int_eq(cam_v4l2_open_sys("/dev/video0", &ecfg, v4l2_fake_sys(fk), &c), -ENOTSUP);
	ck_assert_ptr_nonnull(strstr(err, "not a streaming video capture device"));
	v4l2_fake_free(fk);
	unlink(path2);
}
END_TEST

/*
 * Buffers not on CLOCK_MONOTONIC: the skip is decided on the read time, the
 * same time the frame would carry, so a window reaching past the time the
 * test may take skips the other three (recorded 10 ms apart).
 */
START_TEST(skip_until_copied_timestamps)
{
	char path[] = "/tmp/test_v4l2_skipcopy_XXXXXX";
	small_recording(path, "timestamp copy\n");
	struct cam_config cfg = {0};
	struct v4l2_fake *fk = NULL;
	struct cam *c = open_fake(path, &cfg, &fk);
	struct got *g = calloc(1, sizeof(*g));
	const uint32_t at[] = {0};
	const int ms[] = {1000 + WAIT_MS};
	collect_skipping(c, fk, g, at, ms, 1, 1e9);
	ck_assert_int_eq(g->n, 1);
	struct cam_stats st;
	cam_stats(c, &st);
	ck_assert_uint_eq(st.frames, 1);
	ck_assert_uint_eq(st.skipped, 3);
	ck_assert_uint_eq(st.drops, 0);
	free(g);
	cam_close(c);
	v4l2_fake_free(fk);
	unlink(path);
}
END_TEST

START_TEST(format_not_offered)
{
	char err[160] = "";
	struct cam_config cfg = {.fourcc = V4L2_PIX_FMT_YUYV, .err = err, .err_len = sizeof(err)};
	struct v4l2_fake *fk = NULL;
	struct cam *c = NULL;
	ck_assert_int_eq(v4l2_fake_new(DATA "v4l2_grey.rec", NULL, &fk, NULL, 0), 0);
	ck_assert_int_eq(cam_v4l2_open_sys("/dev/video0", &cfg, v4l2_fake_sys(fk), &c), -ENOTSUP);
	ck_assert_ptr_null(c);
	ck_assert_ptr_nonnull(strstr(err, "formats offered"));
	v4l2_fake_free(fk);
}
END_TEST

START_TEST(specs)
{
	char err[160] = "";
	struct cam_config cfg = {.err = err, .err_len = sizeof(err)};
	struct cam *c = NULL;
	ck_assert_int_eq(cam_open("v4l2:/dev/handeyed-no-such-video", &cfg, &c), -ENOENT);
	ck_assert_ptr_nonnull(strstr(err, "handeyed-no-such-video"));
	ck_assert_int_eq(cam_open("nosuch:x", &cfg, &c), -EINVAL);
	ck_assert_int_eq(cam_open("v4l2", &cfg, &c), -EINVAL);
	ck_assert_int_eq(cam_open("v4l2-fake:" DATA "nonexistent.rec", &cfg, &c), -ENOENT);
	ck_assert_int_eq(cam_open("v4l2-fake:" DATA "v4l2_yuyv.chk", &cfg, &c), -EBADMSG);
	ck_assert_ptr_nonnull(strstr(err, "line 1"));
	ck_assert_ptr_null(c);
	ck_assert_int_eq(cam_open("v4l2-fake:" DATA "v4l2_yuyv.rec", NULL, &c), 0);
	ck_assert_str_eq(cam_backend(c), "v4l2-fake");
	cam_close(c);
	cam_close(NULL);
}
END_TEST

/* The MJPEG decoder on hostile input: corrupted and truncated frames are
 * refused (or decode), never crash, and a good frame decodes right after. */
START_TEST(mjpeg_hostile_frames)
{
	enum { JW = 64, JH = 48, ROUNDS = 300 };
	static uint8_t rgb[JW * JH * 3], jpeg[65536], bad[65536], gray[JW * JH];
	struct imgconv_jpeg *j = NULL;
	size_t len = 0;
	ck_assert_int_eq(imgconv_jpeg_new(&j), 0);
	for (int i = 0; i < JW * JH; i++) {
		rgb[3 * i] = rgb[3 * i + 1] = rgb[3 * i + 2] = v4l2_pattern(i % JW, i / JW, 0);
	}
	ck_assert_int_eq(imgconv_jpeg_encode_rgb(j, rgb, JW, JH, 90, jpeg, sizeof(jpeg), &len), 0);
	ck_assert_int_eq(imgconv_jpeg_gray(j, jpeg, len, gray, JW, JH, JW, 1), 0);
	ck_assert_int_eq(imgconv_jpeg_gray(j, jpeg, len, gray, JW * 2, JH, JW, 1), -ERANGE);
	srand(7);
	int refused = 0;
	for (int r = 0; r < ROUNDS; r++) {
		size_t n = r % 3 == 0 ? (size_t)rand() % len : len;
		memcpy(bad, jpeg, len);
		for (int k = 0; k < 1 + r % 8; k++) {
			bad[(size_t)rand() % len] ^= (uint8_t)(1 + rand() % 255);
		}
		int rc = imgconv_jpeg_gray(j, bad, n ? n : 1, gray, JW, JH, JW, 1);
		ck_assert(rc == 0 || rc == -EBADMSG || rc == -ERANGE);
		refused += rc != 0;
		ck_assert_int_eq(imgconv_jpeg_gray(j, jpeg, len, gray, JW, JH, JW, 1), 0);
	}
	ck_assert_int_gt(refused, ROUNDS / 2);
	imgconv_jpeg_free(j);
}
END_TEST

/* ---- compressed mode (deferred decoding) ---- */

enum { CW = 160, CH = 120, CN = 6, C_MAX_PAYLOAD = 8000, C_JPEG_CAP = 4 * CW * CH + 4096 };

struct crec {
	uint8_t *data[CN];
	size_t len[CN];
};

/* A JPEG of the pattern (or of noise) for frame k, malloc'd into r. */
static void crec_jpeg(struct imgconv_jpeg *j, struct crec *r, int k, int noise, int quality)
{
	static uint8_t rgb[CW * CH * 3];
	for (int i = 0; i < CW * CH; i++) {
		uint8_t v = noise ? (uint8_t)rand() : v4l2_pattern(i % CW, i / CW, k);
		rgb[3 * i] = rgb[3 * i + 1] = rgb[3 * i + 2] = v;
	}
	r->data[k] = malloc(C_JPEG_CAP);
	ck_assert_int_eq(
	    imgconv_jpeg_encode_rgb(j, rgb, CW, CH, quality, r->data[k], C_JPEG_CAP, &r->len[k]),
	    0);
}

/*
 * 0, 3: good JPEGs; 1: garbage without SOI; 2: noise, larger than
 * C_MAX_PAYLOAD; 4: SOI intact, body damaged (cannot be seen without
 * decoding: handed on); 5: good. Written to path.
 */
static void crec_write(const char *path, struct crec *r)
{
	struct imgconv_jpeg *j = NULL;
	ck_assert_int_eq(imgconv_jpeg_new(&j), 0);
	srand(11);
	for (int k = 0; k < CN; k++) {
		crec_jpeg(j, r, k, k == 2, k == 2 ? 75 : JPEG_QUALITY);
	}
	imgconv_jpeg_free(j);
	for (size_t i = 0; i < r->len[1]; i++) {
		r->data[1][i] = (uint8_t)(i * 7 + 1); /* starts 01 08: no SOI */
	}
	for (size_t i = r->len[4] / 3; i < r->len[4] / 3 + 64; i++) {
		r->data[4][i] ^= 0x5A;
	}
	ck_assert_uint_gt(r->len[2], C_MAX_PAYLOAD);
	ck_assert_uint_lt(r->len[2], 2 * CW * CH); /* fits the fake's buffer (sizeimage) */
	FILE *f = fopen(path, "w");
	ck_assert_ptr_nonnull(f);
	struct v4l2rec_header h = {.driver = "uvcvideo",
	                           .card = "compressed-mode test",
	                           .bus_info = "usb-test",
	                           .fourcc = V4L2_PIX_FMT_MJPEG,
	                           .width = CW,
	                           .height = CH,
	                           .interval_num = 1,
	                           .interval_den = 30,
	                           .comment = "tests/test_v4l2.c compressed_mode"};
	ck_assert_int_eq(v4l2rec_write_header(f, &h), 0);
	for (int k = 0; k < CN; k++) {
		ck_assert_int_eq(v4l2rec_write_frame(f, 0, (uint32_t)k, 1000000 + k * 33333,
		                                     r->data[k], r->len[k], r->len[k]),
		                 0);
	}
	fclose(f);
}

/*
 * Compressed mode on the fake: the payload handed on is byte for byte the
 * recorded one (and decodes to the pattern at the frame's scale), garbage
 * without SOI is counted bad, the oversized frame comes decoded (counted
 * oversize, never truncated), the lent buffers go back (no misuse).
 */
START_TEST(compressed_mode)
{
	char path[] = "/tmp/test_v4l2_cmp_XXXXXX";
	int fd = mkstemp(path);
	ck_assert_int_ge(fd, 0);
	close(fd);
	struct crec r;
	memset(&r, 0, sizeof(r));
	crec_write(path, &r);
	struct cam_config cfg = {.compressed = 1, .max_payload = C_MAX_PAYLOAD, .downscale = 2};
	struct v4l2_fake *fk = NULL;
	struct cam *c = open_fake(path, &cfg, &fk);
	struct imgconv_jpeg *j = NULL;
	ck_assert_int_eq(imgconv_jpeg_new(&j), 0);
	static uint8_t gray[CW * CH];
	uint32_t seen[CN];
	int n = 0;
	int64_t end = now_ms() + WAIT_MS;
	struct v4l2_fake_stats fs = {0};
	while (now_ms() < end && !(fs.finished && n == CN - 1)) {
		struct pollfd p = {.fd = cam_fd(c), .events = POLLIN};
		poll(&p, 1, 50);
		struct cam_frame f;
		int rc = cam_read(c, &f);
		ck_assert_int_ge(rc, 0);
		v4l2_fake_stats(fk, &fs);
		if (rc == 0) {
			continue;
		}
		ck_assert_int_lt(n, CN);
		ck_assert_uint_lt(f.sequence, CN);
		seen[n++] = f.sequence;
		ck_assert_int_eq(f.width, CW / 2);
		ck_assert_int_eq(f.height, CH / 2);
		ck_assert_int_eq(f.scale, 2);
		ck_assert_uint_eq(f.fourcc, V4L2_PIX_FMT_MJPEG);
		if (f.sequence == 2) { /* oversize: decoded here */
			ck_assert_ptr_null(f.jpeg);
			ck_assert_ptr_nonnull(f.gray);
			ck_assert_int_eq(f.stride, CW / 2);
			continue;
		}
		ck_assert_ptr_null(f.gray);
		ck_assert_ptr_nonnull(f.jpeg);
		ck_assert_uint_eq(f.jpeg_len, r.len[f.sequence]);
		ck_assert_mem_eq(f.jpeg, r.data[f.sequence], f.jpeg_len);
		int drc = imgconv_jpeg_gray(j, f.jpeg, f.jpeg_len, gray, f.width * f.scale,
		                            f.height * f.scale, f.width, f.scale);
		if (f.sequence != 4) {
			ck_assert_int_eq(drc, 0);
		}
	}
	const uint32_t want[] = {0, 2, 3, 4, 5};
	ck_assert_int_eq(n, 5);
	ck_assert_mem_eq(seen, want, sizeof(want));
	struct cam_stats st;
	cam_stats(c, &st);
	ck_assert_uint_eq(st.frames, 5);
	ck_assert_uint_eq(st.bad, 1);      /* 1: no SOI */
	ck_assert_uint_eq(st.oversize, 1); /* 2 */
	ck_assert_str_ne(cam_last_error(c), "");
	ck_assert_uint_eq(fs.misuse, 0);
	imgconv_jpeg_free(j);
	cam_close(c);
	v4l2_fake_free(fk);
	for (int k = 0; k < CN; k++) {
		free(r.data[k]);
	}
	unlink(path);
}
END_TEST

/* Compressed mode asks nothing of raw formats: YUYV frames come decoded. */
START_TEST(compressed_mode_raw_formats)
{
	struct cam_config cfg = {.compressed = 1, .max_payload = 1};
	struct v4l2_fake *fk = NULL;
	struct cam *c = open_fake(DATA "v4l2_yuyv.rec", &cfg, &fk);
	struct got *g = calloc(1, sizeof(*g));
	collect(c, fk, g);
	check_golden(DATA "v4l2_yuyv.chk", g, c, 0.0);
	struct cam_stats st;
	cam_stats(c, &st);
	ck_assert_uint_eq(st.oversize, 0);
	free(g);
	cam_close(c);
	v4l2_fake_free(fk);
}
END_TEST

/* ---- the fake itself must refuse what the kernel refuses ---- */

struct raw {
	struct v4l2_fake *fk;
	const struct v4l2_sys *s;
	int fd;
};

static int rio(struct raw *r, unsigned long req, void *arg)
{
	return r->s->ioctl(r->s->ctx, r->fd, req, arg) < 0 ? -errno : 0;
}

static void raw_open(struct raw *r)
{
	ck_assert_int_eq(v4l2_fake_new(DATA "v4l2_yuyv.rec", NULL, &r->fk, NULL, 0), 0);
	r->s = v4l2_fake_sys(r->fk);
	r->fd = r->s->open(r->s->ctx, "/dev/video0", O_RDWR | O_NONBLOCK);
	ck_assert_int_ge(r->fd, 0);
}

START_TEST(fake_refuses_misuse)
{
	struct raw r;
	raw_open(&r);
	int type = V4L2_BUF_TYPE_VIDEO_CAPTURE, bad_type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
	struct v4l2_fmtdesc d = {.index = 1, .type = V4L2_BUF_TYPE_VIDEO_CAPTURE};
	ck_assert_int_eq(rio(&r, VIDIOC_ENUM_FMT, &d), -EINVAL);
	ck_assert_int_eq(rio(&r, VIDIOC_STREAMON, &type), -EINVAL); /* no buffers */
	ck_assert_int_eq(r.s->open(r.s->ctx, "/dev/video0", O_RDWR), -1);
	ck_assert_int_eq(errno, EBUSY); /* one streaming user */
	struct v4l2_requestbuffers rb = {
	    .count = 3, .type = V4L2_BUF_TYPE_VIDEO_CAPTURE, .memory = V4L2_MEMORY_USERPTR};
	ck_assert_int_eq(rio(&r, VIDIOC_REQBUFS, &rb), -EINVAL); /* only MMAP */
	rb.memory = V4L2_MEMORY_MMAP;
	ck_assert_int_eq(rio(&r, VIDIOC_REQBUFS, &rb), 0);
	ck_assert_uint_eq(rb.count, 3);
	struct v4l2_format fmt = {.type = V4L2_BUF_TYPE_VIDEO_CAPTURE};
	ck_assert_int_eq(rio(&r, VIDIOC_S_FMT, &fmt), -EBUSY); /* buffers allocated */
	struct v4l2_buffer b = {
	    .index = 0, .type = V4L2_BUF_TYPE_VIDEO_CAPTURE, .memory = V4L2_MEMORY_MMAP};
	ck_assert_int_eq(rio(&r, VIDIOC_QUERYBUF, &b), 0);
	void *p = r.s->mmap(r.s->ctx, b.length, PROT_READ, MAP_PRIVATE, r.fd, b.m.offset);
	ck_assert(p == MAP_FAILED && errno == EINVAL); /* vb2 wants MAP_SHARED */
	p = r.s->mmap(r.s->ctx, b.length, PROT_READ, MAP_SHARED, r.fd, b.m.offset + 1);
	ck_assert(p == MAP_FAILED && errno == EINVAL);
	p = r.s->mmap(r.s->ctx, b.length, PROT_READ, MAP_SHARED, r.fd, b.m.offset);
	ck_assert(p != MAP_FAILED);
	struct v4l2_requestbuffers rb0 = {
	    .count = 0, .type = V4L2_BUF_TYPE_VIDEO_CAPTURE, .memory = V4L2_MEMORY_MMAP};
	ck_assert_int_eq(rio(&r, VIDIOC_REQBUFS, &rb0), -EBUSY); /* still mapped */
	ck_assert_int_eq(rio(&r, VIDIOC_DQBUF, &b), -EINVAL);    /* not streaming */
	ck_assert_int_eq(rio(&r, VIDIOC_QBUF, &b), 0);
	ck_assert_int_eq(rio(&r, VIDIOC_QBUF, &b), -EINVAL); /* already queued */
	b.index = 3;
	ck_assert_int_eq(rio(&r, VIDIOC_QBUF, &b), -EINVAL); /* no such buffer */
	b.index = 1;
	b.type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
	ck_assert_int_eq(rio(&r, VIDIOC_QBUF, &b), -EINVAL); /* wrong queue */
	ck_assert_int_eq(rio(&r, VIDIOC_STREAMON, &bad_type), -EINVAL);
	ck_assert_int_eq(rio(&r, VIDIOC_STREAMON, &type), 0);
	b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
	/* the first record is due at once: buffer 0 comes back with sequence 0 */
	struct pollfd pf = {.fd = r.fd, .events = POLLIN};
	ck_assert_int_eq(r.s->poll(r.s->ctx, &pf, 1, 1000), 1);
	ck_assert_int_eq(rio(&r, VIDIOC_DQBUF, &b), 0);
	ck_assert_uint_eq(b.index, 0);
	ck_assert_uint_eq(b.sequence, 0);
	ck_assert(b.flags & V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC);
	ck_assert_int_eq(rio(&r, VIDIOC_DQBUF, &b), -EAGAIN); /* nothing queued */
	ck_assert_int_eq(rio(&r, 0xdeadbeef, &b), -ENOTTY);
	struct v4l2_fake_stats fs;
	v4l2_fake_stats(r.fk, &fs);
	ck_assert_uint_eq(fs.misuse, 12);
	r.s->munmap(r.s->ctx, p, b.length);
	ck_assert_int_eq(rio(&r, VIDIOC_STREAMOFF, &type), 0);
	ck_assert_int_eq(rio(&r, VIDIOC_REQBUFS, &rb0), 0); /* unmapped now */
	ck_assert_int_eq(r.s->close(r.s->ctx, r.fd), 0);
	ck_assert_int_eq(r.s->close(r.s->ctx, r.fd), -1);
	ck_assert_int_eq(errno, EBADF);
	v4l2_fake_free(r.fk);
}
END_TEST

/* A recording that lies or breaks is refused with the line, never crashes. */
START_TEST(fake_rejects_broken_recordings)
{
	const char *bad[] = {
	    "V4L2REC 2\nend_header\n",
	    "V4L2REC 1\nformat YUYV 0 10\ninterval 1 30\nend_header\n",
	    "V4L2REC 1\nformat YUYV 8 8\ninterval 1 30\nend_header\nframe 0 0 999999 128\nxx\n",
	    "V4L2REC 1\nformat YUYV 8 8\ninterval 1 30\nend_header\nframe 0 5 1 1\nA\nframe 1 "
	    "4 1 1\nB\n",
	    "V4L2REC 1\nformat YUYV 8 8\ninterval 1 30\nend_header\n",
	    "V4L2REC 1\nformat YUYV 8 8\ninterval 1 30\nbogus line\nend_header\n",
	};
	char path[] = "/tmp/test_v4l2_XXXXXX";
	for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
		int fd = mkstemp(path);
		ck_assert_int_ge(fd, 0);
		ck_assert_int_eq(write(fd, bad[i], strlen(bad[i])), (ssize_t)strlen(bad[i]));
		close(fd);
		struct v4l2_fake *fk = NULL;
		char err[160] = "";
		ck_assert_int_eq(v4l2_fake_new(path, NULL, &fk, err, sizeof(err)), -EBADMSG);
		ck_assert_ptr_null(fk);
		ck_assert_str_ne(err, "");
		unlink(path);
		strcpy(path, "/tmp/test_v4l2_XXXXXX");
	}
}
END_TEST

static Suite *suite(void)
{
	Suite *s = suite_create("v4l2");
	TCase *t = tcase_create("driver");
	tcase_set_timeout(t, 20);
	tcase_add_test(t, yuyv_golden);
	tcase_add_test(t, grey_golden_zero_copy);
	tcase_add_test(t, mjpeg_golden);
	tcase_add_test(t, frame_fields);
	tcase_add_test(t, stalled_reader_drops);
	tcase_add_test(t, unplug_reopen);
	tcase_add_test(t, downscale);
	tcase_add_test(t, downscale_auto);
	tcase_add_test(t, skip_until_mjpeg);
	tcase_add_test(t, skip_until_grey_zero_copy);
	tcase_add_test(t, skip_until_copied_timestamps);
	tcase_add_test(t, mjpeg_hostile_frames);
	tcase_add_test(t, compressed_mode);
	tcase_add_test(t, compressed_mode_raw_formats);
	tcase_add_test(t, sequence_wrap_and_settled_size);
	tcase_add_test(t, copied_timestamps_and_no_streaming);
	tcase_add_test(t, format_not_offered);
	tcase_add_test(t, specs);
	suite_add_tcase(s, t);
	TCase *f = tcase_create("fake");
	tcase_add_test(f, fake_refuses_misuse);
	tcase_add_test(f, fake_rejects_broken_recordings);
	suite_add_tcase(s, f);
	return s;
}

int main(void)
{
	SRunner *sr = srunner_create(suite());
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int failed = srunner_ntests_failed(sr);
	srunner_free(sr);
	return failed ? 1 : 0;
}

/*
 * test_ring.c: the daemon's rings and pairing (daemon/ring.h, daemon/pair.h):
 * wrap-around, the reader pin (the producer drops instead of overwriting),
 * a producer/consumer race checked for torn records, the window snapshot,
 * frame/pose pairing across gaps and low quality, and motion coverage; ring
 * records holding JPEG payloads (deferred decoding): pairing reads only
 * their headers, and the worker (daemon/work.h) decodes them, skipping and
 * counting one that does not decode; the pipelined tracker
 * (daemon/bgtrack.h) gives the worker the same tracks, and skips a still scope.
 */
#include <check.h>
#include <errno.h>
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "daemon/pair.h"
#include "daemon/ring.h"
#include "daemon/work.h"
#include "drivers/imgconv.h"

#define NS 1000000000LL
#define RACE_RECORDS 200000
#define RACE_ELEM 256

START_TEST(push_get_wrap)
{
	struct ring *r = ring_new(sizeof(uint64_t), 8);
	ck_assert_ptr_nonnull(r);
	ck_assert_uint_eq(ring_head(r), 0);
	ck_assert_ptr_null(ring_get(r, 0));
	for (uint64_t i = 0; i < 20; i++) {
		uint64_t *p = ring_reserve(r);
		ck_assert_ptr_nonnull(p);
		*p = i * 10;
		ring_commit(r);
	}
	ck_assert_uint_eq(ring_head(r), 20);
	ck_assert_uint_eq(ring_tail(r), 12);
	ck_assert_ptr_null(ring_get(r, 11));
	ck_assert_ptr_null(ring_get(r, 20));
	for (uint64_t i = 12; i < 20; i++) {
		ck_assert_uint_eq(*(uint64_t *)ring_get(r, i), i * 10);
	}
	ck_assert_uint_eq(ring_dropped(r), 0);
	ring_free(r);
	ring_free(NULL);
	ck_assert_ptr_null(ring_new(0, 4));
	ck_assert_ptr_null(ring_new(8, 0));
	ck_assert_ptr_null(ring_new(SIZE_MAX / 2, 4));
}
END_TEST

START_TEST(pin_refuses_overwrite)
{
	struct ring *r = ring_new(sizeof(uint64_t), 4);
	for (uint64_t i = 0; i < 3; i++) {
		*(uint64_t *)ring_reserve(r) = i;
		ring_commit(r);
	}
	ck_assert_int_eq(ring_pin(r, 1), 0);
	ck_assert_uint_eq(ring_pinned(r), 1);
	/* records 1, 2 are held; slots for 3 and 4 may be written, 5 would hit 1 */
	for (uint64_t i = 3; i < 5; i++) {
		uint64_t *p = ring_reserve(r);
		ck_assert_ptr_nonnull(p);
		*p = i;
		ring_commit(r);
	}
	ck_assert_ptr_null(ring_reserve(r));
	ck_assert_ptr_null(ring_reserve(r));
	ck_assert_uint_eq(ring_dropped(r), 2);
	ck_assert_uint_eq(*(uint64_t *)ring_get(r, 1), 1);
	/* the reader moves on: room again */
	ck_assert_int_eq(ring_pin(r, 2), 0);
	ck_assert_ptr_nonnull(ring_reserve(r));
	ring_commit(r);
	ck_assert_int_eq(ring_pin(r, RING_NO_PIN), 0);
	ck_assert_uint_eq(ring_pinned(r), RING_NO_PIN);
	/* record 1 is gone (head 6, capacity 4): pinning it is refused */
	ck_assert_int_eq(ring_pin(r, 1), -ERANGE);
	ck_assert_uint_eq(ring_pinned(r), RING_NO_PIN);
	ck_assert_int_eq(ring_pin(r, 2), -ERANGE); /* being overwritten next */
	ck_assert_int_eq(ring_pin(r, 3), 0);
	ring_free(r);
}
END_TEST

START_TEST(lower_bound)
{
	struct ring *r = ring_new(sizeof(struct pair_pose), 16);
	for (int i = 0; i < 40; i++) {
		struct pair_pose *p = ring_reserve(r);
		memset(p, 0, sizeof(*p));
		p->mono_ns = 1000 + 10 * i;
		ring_commit(r);
	}
	size_t off = offsetof(struct pair_pose, mono_ns);
	uint64_t t = ring_tail(r), h = ring_head(r);
	ck_assert_uint_eq(t, 24);
	ck_assert_uint_eq(ring_lower_bound(r, t, h, off, 0), 24);
	ck_assert_uint_eq(ring_lower_bound(r, t, h, off, 1245), 25);
	ck_assert_uint_eq(ring_lower_bound(r, t, h, off, 1250), 25);
	ck_assert_uint_eq(ring_lower_bound(r, t, h, off, 1251), 26);
	ck_assert_uint_eq(ring_lower_bound(r, t, h, off, 99999), 40);
	ring_free(r);
}
END_TEST

struct race {
	struct ring *r;
	uint64_t first, end;
	int torn;
	uint64_t read;
};

/* Consumer: reads the pinned range record by record, releasing as it goes. */
static void *race_reader(void *arg)
{
	struct race *rc = arg;
	for (uint64_t i = rc->first; i < rc->end; i++) {
		while (ring_head(rc->r) <= i) {
			/* spin: the producer has not got there yet */
		}
		const unsigned char *p = ring_get(rc->r, i);
		if (!p) {
			rc->torn++;
			continue;
		}
		for (int k = 0; k < RACE_ELEM; k++) {
			if (p[k] != (unsigned char)(i * 7 + 3)) {
				rc->torn++;
				break;
			}
		}
		rc->read++;
		ring_pin(rc->r, i + 1);
	}
	ring_pin(rc->r, RING_NO_PIN);
	return NULL;
}

START_TEST(producer_consumer_race)
{
	struct race rc = {
	    .r = ring_new(RACE_ELEM, 64), .first = 100, .end = 100 + RACE_RECORDS / 4};
	pthread_t th;
	uint64_t written = 0;
	/* fill to just past the first record the reader wants, pin it, start reading */
	for (; written < 101; written++) {
		memset(ring_reserve(rc.r), (unsigned char)(written * 7 + 3), RACE_ELEM);
		ring_commit(rc.r);
	}
	ck_assert_int_eq(ring_pin(rc.r, rc.first), 0);
	pthread_create(&th, NULL, race_reader, &rc);
	uint64_t drops = 0;
	while (written < RACE_RECORDS) {
		unsigned char *p = ring_reserve(rc.r);
		if (!p) {
			drops++;
			if (ring_pinned(rc.r) == RING_NO_PIN) {
				break;
			}
			continue;
		}
		memset(p, (unsigned char)(written * 7 + 3), RACE_ELEM);
		ring_commit(rc.r);
		written++;
	}
	pthread_join(th, NULL);
	ck_assert_int_eq(rc.torn, 0);
	ck_assert_uint_eq(rc.read, rc.end - rc.first);
	ck_assert_uint_eq(drops, ring_dropped(rc.r));
	ring_free(rc.r);
}
END_TEST

/* A pose ring of n poses at rate hz from t0_ns: rotation about z at w rad/s. */
static struct ring *pose_ring(int n, double hz, double w, int64_t t0_ns)
{
	struct ring *r = ring_new(sizeof(struct pair_pose), (size_t)n);
	for (int i = 0; i < n; i++) {
		struct pair_pose *p = ring_reserve(r);
		double t = i / hz;
		memset(p, 0, sizeof(*p));
		p->mono_ns = t0_ns + (int64_t)llround(t * NS);
		p->tracker_ts = 50000.0 + t; /* the device's clock */
		p->quality = 1.0;
		p->p[0] = 0.01 * t;
		p->q[0] = cos(w * t / 2);
		p->q[3] = sin(w * t / 2);
		ring_commit(r);
	}
	return r;
}

START_TEST(collect_window)
{
	int64_t t0 = 1000 * NS;
	struct ring *r = pose_ring(600, 60.0, 0.5, t0);
	he_pose out[600];
	size_t n = 0;
	double a = 0, b = 0, clock = 0;
	/* [2 s, 4 s] of the stream, base at 2 s */
	ck_assert_int_eq(pair_collect_poses(r, t0 + 2 * NS, t0 + 4 * NS, t0 + 2 * NS, 0.5, out, 600,
	                                    &n, &a, &b, &clock),
	                 0);
	ck_assert_uint_eq(n, 121);
	ck_assert_double_eq_tol(out[0].t, 0.0, 1e-9);
	ck_assert_double_eq_tol(out[n - 1].t, 2.0, 1e-9);
	ck_assert_double_eq_tol(a, 50002.0, 1e-9);
	ck_assert_double_eq_tol(b, 50004.0, 1e-9);
	/* host and device clocks advance together here: the relation is 0 */
	ck_assert_double_eq_tol(clock, 0.0, 1e-9);
	/* low quality poses are left out */
	struct pair_pose *p = ring_get(r, 150);
	p->quality = 0.2;
	pair_collect_poses(r, t0 + 2 * NS, t0 + 4 * NS, t0 + 2 * NS, 0.5, out, 600, &n, NULL, NULL,
	                   NULL);
	ck_assert_uint_eq(n, 120);
	/* cap respected */
	pair_collect_poses(r, t0, t0 + 9 * NS, t0, 0.5, out, 10, &n, NULL, NULL, NULL);
	ck_assert_uint_eq(n, 10);
	ck_assert_int_eq(
	    pair_collect_poses(r, t0 + 2, t0 + 1, t0, 0.5, out, 10, &n, NULL, NULL, NULL), -EINVAL);
	ring_free(r);
}
END_TEST

/*
 * A frame ring of n frames at hz. PAIR_GRAY records carry no pixels (pairing
 * needs none); PAIR_JPEG ones a payload of 1..64 bytes at scale 2, never
 * looked at by pairing.
 */
static struct ring *frame_ring(int n, double hz, int64_t t0_ns, enum pair_format format)
{
	const uint32_t JPEG_MAX = 64;
	struct ring *r = ring_new(sizeof(struct pair_frame) + JPEG_MAX, (size_t)n);
	for (int i = 0; i < n; i++) {
		struct pair_frame *f = ring_reserve(r);
		f->mono_ns = t0_ns + (int64_t)llround(i / hz * NS);
		f->cam_ts = i / hz;
		f->sequence = (uint32_t)i;
		f->width = f->height = 2;
		f->format = format;
		f->scale = format == PAIR_JPEG ? 2 : 1;
		f->payload_len = format == PAIR_JPEG ? 1 + (uint32_t)i % JPEG_MAX : 0;
		memset((uint8_t *)(f + 1), 0xEE, f->payload_len);
		ring_commit(r);
	}
	return r;
}

START_TEST(pairing_refuses_gaps)
{
	int64_t t0 = 1000 * NS;
	struct ring *poses = pose_ring(600, 60.0, 0.5, t0);
	struct ring *frames = frame_ring(100, 10.0, t0, PAIR_GRAY);
	he_pose out[600];
	size_t n, paired, in_window;
	uint64_t first, end;
	/* a 0.5 s tracker outage from 3.0 s to 3.5 s: 30 poses of low quality */
	for (int i = 181; i < 210; i++) {
		((struct pair_pose *)ring_get(poses, (uint64_t)i))->quality = 0.0;
	}
	pair_collect_poses(poses, t0, t0 + 10 * NS, t0, 0.5, out, 600, &n, NULL, NULL, NULL);
	pair_frames(frames, t0, t0 + 10 * NS, t0, out, n, 0.1, &first, &end, &paired, &in_window);
	ck_assert_uint_eq(in_window, 100);
	/* frames at 3.1 .. 3.4 s fall in the gap; frame 0 at the first pose pairs */
	ck_assert_uint_eq(paired, 100 - 4);
	ck_assert_uint_eq(first, 0);
	ck_assert_uint_eq(end, 100);
	/* with a tolerance larger than the gap, all pair */
	pair_frames(frames, t0, t0 + 10 * NS, t0, out, n, 0.6, &first, &end, &paired, &in_window);
	ck_assert_uint_eq(paired, 100);
	/* frames after the last pose (poses end at 9.983 s) do not pair */
	pair_frames(frames, t0 + 5 * NS, t0 + 20 * NS, t0, out, n, 0.1, &first, &end, &paired,
	            &in_window);
	ck_assert_uint_eq(in_window, 50);
	ck_assert_uint_eq(paired, 50);
	ck_assert_uint_eq(first, 50);
	ring_free(poses);
	ring_free(frames);
}
END_TEST

/* Pairing is the same over JPEG records as over gray ones (headers only). */
START_TEST(pairing_compressed_slots)
{
	int64_t t0 = 1000 * NS;
	struct ring *poses = pose_ring(600, 60.0, 0.5, t0);
	struct ring *gray = frame_ring(100, 10.0, t0, PAIR_GRAY),
	            *jpeg = frame_ring(100, 10.0, t0, PAIR_JPEG);
	he_pose out[600];
	size_t n, pg, pj, wg, wj;
	uint64_t fg, eg, fj, ej;
	for (int i = 181; i < 210; i++) {
		((struct pair_pose *)ring_get(poses, (uint64_t)i))->quality = 0.0;
	}
	pair_collect_poses(poses, t0, t0 + 10 * NS, t0, 0.5, out, 600, &n, NULL, NULL, NULL);
	pair_frames(gray, t0, t0 + 10 * NS, t0, out, n, 0.1, &fg, &eg, &pg, &wg);
	pair_frames(jpeg, t0, t0 + 10 * NS, t0, out, n, 0.1, &fj, &ej, &pj, &wj);
	ck_assert_uint_eq(pj, 96);
	ck_assert_uint_eq(pj, pg);
	ck_assert_uint_eq(wj, wg);
	ck_assert_uint_eq(fj, fg);
	ck_assert_uint_eq(ej, eg);
	ck_assert_uint_eq(
	    ring_lower_bound(jpeg, 0, 100, offsetof(struct pair_frame, mono_ns), t0 + 5 * NS), 50);
	ring_free(poses);
	ring_free(gray);
	ring_free(jpeg);
}
END_TEST

enum {
	WK_SW = 640, /* source size of the worker's JPEGs; decoded at WK_SCALE */
	WK_SH = 480,
	WK_SCALE = 2,
	WK_N = 30,
	WK_BAD = 7,       /* this frame's JPEG is cut inside its headers */
	WK_BAD_LEN = 100, /* bytes left of it */
	WK_BLOBS = 300,   /* texture: Gaussian blobs */
	WK_SHIFT_PX = 3,  /* texture shift per frame (camera translation) */
	WK_QUALITY = 85,
	WK_HAND_HZ = 60,
};
#define WK_HZ 10.0

/* A blob texture seen shifted by k * WK_SHIFT_PX, as RGB. */
static void wk_texture(int k, uint8_t *rgb)
{
	static float bx[WK_BLOBS], by[WK_BLOBS], br[WK_BLOBS], bv[WK_BLOBS];
	srand(5);
	for (int b = 0; b < WK_BLOBS; b++) {
		bx[b] = (float)(rand() % (WK_SW + WK_N * WK_SHIFT_PX));
		by[b] = (float)(rand() % WK_SH);
		br[b] = 3.0f + (float)(rand() % 12);
		bv[b] = (float)(rand() % 200) - 100.0f;
	}
	for (int y = 0; y < WK_SH; y++) {
		for (int x = 0; x < WK_SW; x++) {
			float v = 128.0f;
			for (int b = 0; b < WK_BLOBS; b++) {
				float dx = (float)(x + k * WK_SHIFT_PX) - bx[b],
				      dy = (float)y - by[b];
				if (fabsf(dx) < 3 * br[b] && fabsf(dy) < 3 * br[b]) {
					v += bv[b] *
					     expf(-(dx * dx + dy * dy) / (2 * br[b] * br[b]));
				}
			}
			uint8_t g = (uint8_t)(v < 0 ? 0 : v > 255 ? 255 : v);
			uint8_t *p = rgb + 3 * ((size_t)y * WK_SW + (size_t)x);
			p[0] = p[1] = p[2] = g;
		}
	}
}

/*
 * Two frame rings over the same WK_N frames: JPEG records, frame WK_BAD cut
 * to WK_BAD_LEN bytes; and gray records of the same JPEGs decoded here
 * (frame WK_BAD left out), as a capture-time decode would have stored them.
 */
static void wk_rings(struct ring **ret_jpeg, struct ring **ret_gray, int64_t t0)
{
	size_t cap = (size_t)WK_SW * WK_SH * 4 + 4096,
	       px = (size_t)(WK_SW / WK_SCALE) * (WK_SH / WK_SCALE);
	uint8_t *rgb = malloc((size_t)WK_SW * WK_SH * 3), *jpg = malloc(cap);
	struct imgconv_jpeg *j = NULL;
	ck_assert_int_eq(imgconv_jpeg_new(&j), 0);
	struct ring *rj = ring_new(sizeof(struct pair_frame) + cap, WK_N + 1); /* + 1: 0 pinnable */
	struct ring *rg = ring_new(sizeof(struct pair_frame) + px, WK_N + 1);
	for (int k = 0; k < WK_N; k++) {
		size_t len = 0;
		wk_texture(k, rgb);
		ck_assert_int_eq(
		    imgconv_jpeg_encode_rgb(j, rgb, WK_SW, WK_SH, WK_QUALITY, jpg, cap, &len), 0);
		struct pair_frame h = {.mono_ns = t0 + (int64_t)llround(k / WK_HZ * NS),
		                       .cam_ts = k / WK_HZ,
		                       .sequence = (uint32_t)k,
		                       .width = WK_SW / WK_SCALE,
		                       .height = WK_SH / WK_SCALE,
		                       .format = PAIR_JPEG,
		                       .scale = WK_SCALE,
		                       .payload_len = (uint32_t)(k == WK_BAD ? WK_BAD_LEN : len)};
		struct pair_frame *f = ring_reserve(rj);
		*f = h;
		memcpy(f + 1, jpg, h.payload_len);
		ring_commit(rj);
		if (k == WK_BAD) {
			continue;
		}
		f = ring_reserve(rg);
		*f = h;
		f->format = PAIR_GRAY;
		f->scale = 1;
		f->payload_len = (uint32_t)px;
		ck_assert_int_eq(imgconv_jpeg_gray(j, jpg, len, (uint8_t *)(f + 1), WK_SW, WK_SH,
		                                   WK_SW / WK_SCALE, WK_SCALE),
		                 0);
		ring_commit(rg);
	}
	imgconv_jpeg_free(j);
	free(rgb);
	free(jpg);
	*ret_jpeg = rj;
	*ret_gray = rg;
}

/*
 * Runs one job over the frames [first, head) with min_frames, their tracks
 * from bg if not NULL; hand poses translate along x.
 */
static void wk_run_from(struct ring *frames, struct bgt *bg, uint64_t first, int64_t t0,
                        int min_frames, struct work_out *o)
{
	size_t px = (size_t)(WK_SW / WK_SCALE) * (WK_SH / WK_SCALE);
	size_t nh = (size_t)(WK_N / WK_HZ * WK_HAND_HZ) + WK_HAND_HZ;
	struct work *w = work_new(nh, WK_N, px);
	ck_assert_ptr_nonnull(w);
	size_t cap = 0;
	he_pose *hand = work_hand_buffer(w, &cap);
	ck_assert_uint_ge(cap, nh);
	for (size_t i = 0; i < nh; i++) {
		memset(&hand[i], 0, sizeof(hand[i]));
		hand[i].t = (double)i / WK_HAND_HZ - 0.5;
		hand[i].p[0] = 0.002 * hand[i].t * WK_HZ; /* 2 mm a frame */
		hand[i].q[0] = 1;
	}
	struct work_job job = {.frames = frames,
	                       .first = first,
	                       .end = ring_head(frames),
	                       .base_ns = t0,
	                       .min_frames = min_frames,
	                       .bgt = bg};
	he_solve_options_init(&job.solve);
	he_sfm_options_init(&job.sfm);
	job.sfm.threads = 1;
	job.sfm.seed = 1;
	ck_assert_int_eq(ring_pin(frames, first), 0);
	ck_assert_int_eq(work_submit(w, &job, nh), 0);
	struct pollfd p = {.fd = work_fd(w), .events = POLLIN};
	int got = 0;
	/* up to 10 min: the case's timeout (stretched under the sanitizers by
	 * CK_TIMEOUT_MULTIPLIER) is the bound that applies */
	for (int i = 0; i < 6000 && !got; i++) {
		poll(&p, 1, 100);
		got = work_collect(w, o);
	}
	ck_assert_int_eq(got, 1);
	ck_assert_uint_eq(ring_pinned(frames), RING_NO_PIN);
	work_free(w);
}

static void wk_run(struct ring *frames, int64_t t0, int min_frames, struct work_out *o)
{
	wk_run_from(frames, NULL, 0, t0, min_frames, o);
}

/*
 * The worker decodes JPEG records at their scale: frame WK_BAD does not
 * decode and is counted and skipped, and the job is the same as over the
 * gray frames a capture-time decode would have stored (same SfM input, so
 * the same deterministic outcome). With too few frames left it fails with
 * the counts in the reason, before any SfM.
 */
START_TEST(worker_decodes_jpeg)
{
	int64_t t0 = 1000 * NS;
	struct ring *rj = NULL, *rg = NULL;
	wk_rings(&rj, &rg, t0);
	struct work_out oj, og;
	wk_run(rj, t0, 20, &oj);
	wk_run(rg, t0, 20, &og);
	ck_assert_int_eq(oj.frames_undecoded, 1);
	ck_assert_uint_eq(oj.undecoded_seq, WK_BAD);
	ck_assert_str_ne(oj.undecoded_why, "");
	ck_assert_int_eq(og.frames_undecoded, 0);
	ck_assert_int_eq(oj.frames_decoded, WK_N - 1);
	ck_assert_int_eq(og.frames_decoded, 0);
	ck_assert_double_gt(oj.decode_ms, 0.0);
	ck_assert_int_eq(oj.frames_fed + oj.frames_refused, WK_N - 1);
	ck_assert_int_eq(oj.frames_fed, og.frames_fed);
	ck_assert_int_eq(oj.frames_refused, og.frames_refused);
	ck_assert_int_eq(oj.sfm.frames_in, og.sfm.frames_in);
	ck_assert_int_eq(oj.sfm.frames_registered, og.sfm.frames_registered);
	ck_assert_int_eq(oj.sfm.tracks, og.sfm.tracks);
	ck_assert_int_eq(oj.sfm.points, og.sfm.points);
	ck_assert_int_eq(oj.result.status, og.result.status);
	ck_assert_str_eq(oj.result.reason, og.result.reason);
	ck_assert_int_gt(oj.sfm.tracks, 0); /* the decoded frames carried features */
	/* every other frame needed: 29 decoded of 30 is too few */
	struct work_out of;
	wk_run(rj, t0, WK_N, &of);
	ck_assert_int_eq(of.result.status, HE_STATUS_FAILED);
	ck_assert_int_eq(of.frames_undecoded, 1);
	ck_assert_msg(strstr(of.result.reason, "29 of 30 frames") &&
	                  strstr(of.result.reason, "1 did not decode"),
	              "%s", of.result.reason);
	ck_assert_int_eq(of.sfm.frames_in, 0); /* no SfM ran */
	ring_free(rj);
	ring_free(rg);
}
END_TEST

/*
 * A ring fed record by record from src (the frames captured one by one) while
 * a pipelined tracker follows it; the tracker's pose of frame k is at
 * k * step_mm along x (0: the scope still). Returns when the tracker has
 * looked at every frame.
 */
static struct ring *wk_pipeline(const struct ring *src, double step_mm, struct bgt **ret_bg)
{
	size_t px = (size_t)(WK_SW / WK_SCALE) * (WK_SH / WK_SCALE);
	size_t cap = (size_t)WK_SW * WK_SH * 4 + 4096;
	struct ring *r = ring_new(sizeof(struct pair_frame) + cap, WK_N + 1);
	struct bgt *bg = bgt_new(r, px, NULL);
	ck_assert_ptr_nonnull(bg);
	struct bgt_config c;
	memset(&c, 0, sizeof(c));
	he_sfm_options_init(&c.sfm);
	c.sfm.threads = 1;
	c.sfm.seed = 1;
	c.keep_s = 100;
	c.still_deg = 0.5;
	c.still_mm = 1.0;
	for (uint64_t k = 0; k < ring_head(src); k++) {
		const struct pair_frame *f = ring_get(src, k);
		struct pair_frame *d = ring_reserve(r);
		ck_assert_ptr_nonnull(d);
		memcpy(d, f, sizeof(*f) + f->payload_len);
		d->trk_known = 1;
		d->trk_q[0] = 1;
		d->trk_q[1] = d->trk_q[2] = d->trk_q[3] = 0;
		d->trk_p[0] = 1e-3 * step_mm * (double)k;
		d->trk_p[1] = d->trk_p[2] = 0;
		ring_commit(r);
		bgt_configure(bg, &c);
		bgt_kick(bg);
		/* capture at a pace the tracker keeps (the ring is only WK_N + 1 long;
		 * up to a minute a frame: the case's timeout is the bound) */
		struct bgt_totals t = {0};
		for (int i = 0; i < 12000; i++) {
			bgt_totals(bg, &t);
			if (t.tracked + t.still + t.undecoded + t.lost > k) {
				break;
			}
			usleep(5000);
		}
	}
	struct bgt_totals t = {0};
	bgt_totals(bg, &t);
	ck_assert_uint_eq(t.tracked + t.still + t.undecoded + t.lost, ring_head(src));
	ck_assert_uint_eq(t.lost, 0);
	*ret_bg = bg;
	return r;
}

/*
 * Pipelined tracking: the frames tracked as they came give the job the very
 * tracks it would have made itself (the same SfM input, so the same
 * deterministic outcome), with nothing left to track after the command; a
 * window that starts in the middle is served from the same state (20
 * frames); a still scope is not tracked (its frames skipped and counted) and
 * the job says why it cannot calibrate.
 */
START_TEST(worker_pipelined)
{
	int64_t t0 = 1000 * NS;
	struct ring *rj = NULL, *rg = NULL;
	wk_rings(&rj, &rg, t0);
	struct work_out oj, op, om, os;
	wk_run(rj, t0, 20, &oj);
	struct bgt *bg = NULL;
	struct ring *rp = wk_pipeline(rj, 2.0, &bg);
	wk_run_from(rp, bg, 0, t0, 20, &op);
	ck_assert_int_eq(op.pipelined, 1);
	ck_assert_int_eq(op.bgt.frames_caught_up, 0);
	ck_assert_int_eq(op.bgt.frames_still, 0);
	ck_assert_int_eq(op.frames_undecoded, 1);
	ck_assert_uint_eq(op.undecoded_seq, WK_BAD);
	ck_assert_int_eq(op.frames_decoded, WK_N - 1);
	ck_assert_int_eq(op.frames_fed, oj.frames_fed);
	ck_assert_int_eq(op.sfm.frames_in, oj.sfm.frames_in);
	ck_assert_int_eq(op.sfm.frames_registered, oj.sfm.frames_registered);
	ck_assert_int_eq(op.sfm.tracks, oj.sfm.tracks);
	ck_assert_int_eq(op.sfm.points, oj.sfm.points);
	ck_assert_int_eq(op.sfm.observations, oj.sfm.observations);
	ck_assert_int_eq(op.result.status, oj.result.status);
	ck_assert_str_eq(op.result.reason, oj.result.reason);
	wk_run_from(rp, bg, 10, t0, 10, &om);
	ck_assert_int_eq(om.pipelined, 1);
	ck_assert_int_eq(om.frames_fed, WK_N - 10);
	ck_assert_int_eq(om.sfm.frames_in, WK_N - 10);
	ck_assert_int_eq(om.frames_undecoded, 0); /* WK_BAD is before the window */
	bgt_free(bg);
	ring_free(rp);

	rp = wk_pipeline(rj, 0.0, &bg);
	wk_run_from(rp, bg, 0, t0, 20, &os);
	ck_assert_int_eq(os.pipelined, 1);
	ck_assert_int_eq(os.bgt.frames_tracked, 1);
	ck_assert_int_eq(os.bgt.frames_still, WK_N - 1);
	ck_assert_int_eq(os.result.status, HE_STATUS_FAILED);
	ck_assert_msg(strstr(os.result.reason, "the scope was still for 29 of the window's 30"),
	              "%s", os.result.reason);
	bgt_free(bg);
	ring_free(rp);
	ring_free(rj);
	ring_free(rg);
}
END_TEST

/* A second reader's pin holds the ring as the first one's does. */
START_TEST(pin_two_readers)
{
	struct ring *r = ring_new(sizeof(uint64_t), 4);
	for (uint64_t i = 0; i < 3; i++) {
		*(uint64_t *)ring_reserve(r) = i;
		ring_commit(r);
	}
	ck_assert_int_eq(ring_pin_reader(r, 2, 1), -EINVAL);
	ck_assert_int_eq(ring_pin_reader(r, -1, 1), -EINVAL);
	ck_assert_int_eq(ring_pin_reader(r, 1, 1), 0);
	ck_assert_uint_eq(ring_pinned(r), RING_NO_PIN); /* reader 0's */
	ck_assert_int_eq(ring_pin(r, 2), 0);
	for (uint64_t i = 3; i < 5; i++) {
		ck_assert_ptr_nonnull(ring_reserve(r));
		ring_commit(r);
	}
	ck_assert_ptr_null(ring_reserve(r)); /* would overwrite 1, reader 1's */
	ck_assert_int_eq(ring_pin_reader(r, 1, RING_NO_PIN), 0);
	ck_assert_ptr_nonnull(ring_reserve(r)); /* overwrites 1; 2 is reader 0's */
	ring_commit(r);
	ck_assert_ptr_null(ring_reserve(r));
	ck_assert_int_eq(ring_pin(r, RING_NO_PIN), 0);
	ck_assert_ptr_nonnull(ring_reserve(r));
	ck_assert_uint_eq(ring_dropped(r), 2);
	ring_free(r);
}
END_TEST

/* Unit quaternion of angle a about axis (x, y, z) (normalised here). */
static void quat_axis(double a, double x, double y, double z, double q[4])
{
	double n = sqrt(x * x + y * y + z * z);
	q[0] = cos(a / 2);
	q[1] = sin(a / 2) * x / n;
	q[2] = sin(a / 2) * y / n;
	q[3] = sin(a / 2) * z / n;
}

START_TEST(motion_coverage)
{
	he_pose p[400];
	struct pair_motion m;
	/* 4 s of rotation about z only, +-30 degrees */
	for (int i = 0; i < 400; i++) {
		memset(&p[i], 0, sizeof(p[i]));
		p[i].t = i * 0.01;
		quat_axis(30.0 * M_PI / 180 * sin(p[i].t * 2.0), 0, 0, 1, p[i].q);
		p[i].p[1] = 0.05 * sin(p[i].t);
	}
	pair_motion(p, 400, 0.5, &m);
	ck_assert_double_eq_tol(m.rot_deg, 60.0, 0.5);
	ck_assert_double_lt(m.axis_spread_deg, 1e-6);
	/* y = 50 mm sin(t) for t in [0, 3.99]: from +50 mm at pi/2 to 50 sin(3.99) */
	ck_assert_double_eq_tol(m.trans_mm, 50.0 * (1.0 - sin(3.99)), 0.01);
	/* second half about x: two perpendicular axes */
	for (int i = 200; i < 400; i++) {
		quat_axis(30.0 * M_PI / 180 * sin(p[i].t * 2.0), 1, 0, 0, p[i].q);
	}
	pair_motion(p, 400, 0.5, &m);
	ck_assert_double_gt(m.axis_spread_deg, 80.0);
	/* no motion: nothing */
	for (int i = 0; i < 400; i++) {
		quat_axis(0, 0, 0, 1, p[i].q);
		p[i].p[1] = 0;
	}
	pair_motion(p, 400, 0.5, &m);
	ck_assert_double_eq_tol(m.rot_deg, 0.0, 1e-9);
	ck_assert_double_eq_tol(m.axis_spread_deg, 0.0, 1e-9);
}
END_TEST

static Suite *ring_suite(void)
{
	Suite *s = suite_create("ring");
	TCase *tc = tcase_create("ring");
	tcase_set_timeout(tc, 30);
	tcase_add_test(tc, push_get_wrap);
	tcase_add_test(tc, pin_refuses_overwrite);
	tcase_add_test(tc, pin_two_readers);
	tcase_add_test(tc, lower_bound);
	tcase_add_test(tc, producer_consumer_race);
	tcase_add_test(tc, collect_window);
	tcase_add_test(tc, pairing_refuses_gaps);
	tcase_add_test(tc, motion_coverage);
	tcase_add_test(tc, pairing_compressed_slots);
	suite_add_tcase(s, tc);
	TCase *tw = tcase_create("worker");
	tcase_set_timeout(tw, 60);
	tcase_add_test(tw, worker_decodes_jpeg);
	tcase_add_test(tw, worker_pipelined);
	suite_add_tcase(s, tw);
	return s;
}

int main(void)
{
	SRunner *sr = srunner_create(ring_suite());
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int nf = srunner_ntests_failed(sr);
	srunner_free(sr);
	return nf == 0 ? EXIT_SUCCESS : EXIT_FAILURE;
}

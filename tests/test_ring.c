/*
 * test_ring.c: the daemon's rings and pairing (daemon/ring.h, daemon/pair.h):
 * wrap-around, the reader pin (the producer drops instead of overwriting),
 * a producer/consumer race checked for torn records, the window snapshot,
 * frame/pose pairing across gaps and low quality, and motion coverage.
 */
#include <check.h>
#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "daemon/pair.h"
#include "daemon/ring.h"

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

/* A frame ring of n frames at hz (no pixels needed for pairing). */
static struct ring *frame_ring(int n, double hz, int64_t t0_ns)
{
	struct ring *r = ring_new(sizeof(struct pair_frame) + 4, (size_t)n);
	for (int i = 0; i < n; i++) {
		struct pair_frame *f = ring_reserve(r);
		f->mono_ns = t0_ns + (int64_t)llround(i / hz * NS);
		f->cam_ts = i / hz;
		f->sequence = (uint32_t)i;
		f->width = f->height = 2;
		ring_commit(r);
	}
	return r;
}

START_TEST(pairing_refuses_gaps)
{
	int64_t t0 = 1000 * NS;
	struct ring *poses = pose_ring(600, 60.0, 0.5, t0);
	struct ring *frames = frame_ring(100, 10.0, t0);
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
	tcase_add_test(tc, lower_bound);
	tcase_add_test(tc, producer_consumer_race);
	tcase_add_test(tc, collect_window);
	tcase_add_test(tc, pairing_refuses_gaps);
	tcase_add_test(tc, motion_coverage);
	suite_add_tcase(s, tc);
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

/*
 * test_dtrack.c: the DTrack ASCII parser and formatter against the manual's
 * example (shared/data/dtrack/EXAMPLES.md), malformed lines, bounds, a
 * format/parse round trip and random mutations of valid datagrams.
 */
#include <check.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "drivers/dtrack.h"
#include "drivers/pcapfile.h"
#include "drivers/tracker.h"

#define DEG (M_PI / 180.0)
/* The example prints b0..b8 with 6 decimals and the angles with 4. */
#define PRINT_TOL_MATRIX 1e-6
#define PRINT_TOL_DEG 1e-4

static const char manual_6d[] =
    "6d 1 [0 1.000][326.848 -187.216 109.503 -160.4704 -3.6963 -7.0913]"
    "[-0.940508 -0.339238 -0.019025 0.333599 -0.932599 0.137735 -0.064467 0.123194 "
    "0.990286]";

static int parse_str(const char *s, struct dtrack_frame *f)
{
	return dtrack_parse(s, strlen(s), f);
}

static void mat_mul(const double A[9], const double B[9], double C[9])
{
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			C[i * 3 + j] = 0;
			for (int k = 0; k < 3; k++) {
				C[i * 3 + j] += A[i * 3 + k] * B[k * 3 + j];
			}
		}
	}
}

/* Rx(phi) Ry(theta) Rz(eta), row-major, angles in degrees. */
static void euler_xyz(double eta, double theta, double phi, double R[9])
{
	double cx = cos(phi * DEG), sx = sin(phi * DEG), cy = cos(theta * DEG),
	       sy = sin(theta * DEG), cz = cos(eta * DEG), sz = sin(eta * DEG);
	double Rx[9] = {1, 0, 0, 0, cx, -sx, 0, sx, cx};
	double Ry[9] = {cy, 0, sy, 0, 1, 0, -sy, 0, cy};
	double Rz[9] = {cz, -sz, 0, sz, cz, 0, 0, 0, 1};
	double T[9];

	mat_mul(Ry, Rz, T);
	mat_mul(Rx, T, R);
}

START_TEST(manual_example_column_wise)
{
	struct dtrack_frame f;
	double E[9], ang[3], RT[9], angT[3];

	ck_assert_int_eq(parse_str(manual_6d, &f), 0);
	ck_assert_int_eq(f.n_bodies, 1);
	ck_assert_int_eq(f.bodies[0].id, 0);
	ck_assert_double_eq_tol(f.bodies[0].quality, 1.0, 1e-12);
	ck_assert_double_eq_tol(f.bodies[0].pos_mm[0], 326.848, 1e-9);
	ck_assert_double_eq_tol(f.bodies[0].pos_mm[2], 109.503, 1e-9);
	/* R = [[b0 b3 b6], [b1 b4 b7], [b2 b5 b8]] */
	ck_assert_double_eq_tol(f.bodies[0].R[1], 0.333599, 1e-12);
	ck_assert_double_eq_tol(f.bodies[0].R[3], -0.339238, 1e-12);
	ck_assert_double_eq_tol(f.bodies[0].R[2], -0.064467, 1e-12);
	euler_xyz(-160.4704, -3.6963, -7.0913, E);
	for (int i = 0; i < 9; i++) {
		/* 6-decimal matrix vs 4-decimal angles (1e-4 deg = 1.7e-6 rad) */
		ck_assert_double_eq_tol(f.bodies[0].R[i], E[i], 1e-5);
	}
	dtrack_angles_from_R(f.bodies[0].R, ang);
	ck_assert_double_eq_tol(ang[0], -160.4704, 1e-3);
	ck_assert_double_eq_tol(ang[1], -3.6963, 1e-3);
	ck_assert_double_eq_tol(ang[2], -7.0913, 1e-3);
	/* the classic mistake: read row by row, the angles do not come back */
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			RT[i * 3 + j] = f.bodies[0].R[j * 3 + i];
		}
	}
	dtrack_angles_from_R(RT, angT);
	ck_assert(fabs(angT[1] - -3.6963) > 1.0 || fabs(angT[2] - -7.0913) > 1.0);
}
END_TEST

START_TEST(full_frame_all_line_types)
{
	const char *s = "fr 21753\r\nts 39596.024831\r\nts2 1765497596 24831 1500\r\n6dcal 3\r\n"
	                "6d 2 [0 1.000][1 2 3 0 0 0][1 0 0 0 1 0 0 0 1] "
	                "[2 0.500][-10 20.5 -30 0 0 90][0 1 0 -1 0 0 0 0 1]\r\n"
	                "6di 1 [1 2 0.125][4 5 6][1 0 0 0 1 0 0 0 1]\r\n"
	                "3d 2 [1 1.000][1 2 3] [2 1.000][4 5 6]\r\n"
	                "6df2 1 1 [0 1.000 2 10][1 2 3][1 0 0 0 1 0 0 0 1][0 0 0 0 0 0 0 0]\r\n"
	                "gl 0\r\n";
	struct dtrack_frame f;

	ck_assert_int_eq(parse_str(s, &f), 0);
	ck_assert(f.has_fr);
	ck_assert_uint_eq(f.frame, 21753);
	ck_assert(f.has_ts);
	ck_assert_double_eq_tol(f.ts, 39596.024831, 1e-9);
	ck_assert(f.has_ts2);
	ck_assert_int_eq(f.ts2_sec, 1765497596);
	ck_assert_int_eq(f.ts2_usec, 24831);
	ck_assert_int_eq(f.ts2_latency_usec, 1500);
	ck_assert_int_eq(f.n_cal, 3);
	ck_assert_int_eq(f.n_bodies, 2);
	ck_assert_int_eq(f.bodies[1].id, 2);
	/* b = [0 1 0 | -1 0 0 | 0 0 1] column-wise: R = [[0 -1 0], [1 0 0], [0 0 1]] */
	ck_assert_double_eq(f.bodies[1].R[1], -1.0);
	ck_assert_double_eq(f.bodies[1].R[3], 1.0);
	ck_assert_int_eq(f.n_inertial, 1);
	ck_assert_int_eq(f.inertial[0].state, 2);
	ck_assert_double_eq_tol(f.inertial[0].error_deg, 0.125, 1e-12);
	ck_assert_int_eq(f.n_markers, 2);
	ck_assert_double_eq(f.markers[1].pos_mm[2], 6.0);
	ck_assert_int_eq(f.unknown_lines, 2);
	ck_assert_ptr_eq(dtrack_find_body(&f, 2), &f.bodies[1]);
	ck_assert_ptr_null(dtrack_find_body(&f, 1));
}
END_TEST

START_TEST(line_ends_lf_cr_and_blank_lines)
{
	const char *v[] = {"fr 5\nts 1.5\n6d 0\n", "fr 5\rts 1.5\r6d 0\r",
	                   "\r\n\r\nfr 5\r\n\r\nts 1.5\r\n6d 0",
	                   "  fr 5  \r\n\tts\t1.5\r\n6d 0\r\n"};
	for (size_t i = 0; i < sizeof(v) / sizeof(v[0]); i++) {
		struct dtrack_frame f;
		ck_assert_int_eq(parse_str(v[i], &f), 0);
		ck_assert_uint_eq(f.frame, 5);
		ck_assert_double_eq(f.ts, 1.5);
		ck_assert(f.has_6d);
		ck_assert_int_eq(f.n_bodies, 0);
	}
}
END_TEST

/* Each of these must drop the whole frame. */
static const char *const malformed[] = {
    "",                                                           /* nothing at all */
    "hello world\r\n",                                            /* no known line */
    "fr\r\n",                                                     /* missing value */
    "fr 12x\r\n",                                                 /* junk in a number */
    "fr -1\r\n",                                                  /* out of range */
    "fr 4294967296\r\n",                                          /* does not fit uint32 */
    "fr 1 2\r\n",                                                 /* trailing token */
    "fr 1\r\nfr 2\r\n",                                           /* duplicate line */
    "fr 1\r\nts nan\r\n",                                         /* not finite */
    "fr 1\r\nts inf\r\n",                                         /* not finite */
    "fr 1\r\nts 1e999\r\n",                                       /* overflows */
    "fr 1\r\nts -3\r\n",                                          /* before midnight */
    "fr 1\r\nts 90000\r\n",                                       /* beyond a day */
    "fr 1\r\nts2 1 1000000 0\r\n",                                /* usec out of range */
    "fr 1\r\n6d 1\r\n",                                           /* count without block */
    "fr 1\r\n6d 2 [0 1.000][1 2 3 0 0 0][1 0 0 0 1 0 0 0 1]\r\n", /* count > blocks */
    "fr 1\r\n6d 0 [0 1.000][1 2 3 0 0 0][1 0 0 0 1 0 0 0 1]\r\n", /* blocks > count */
    "fr 1\r\n6d 33\r\n",                                          /* more than DTRACK_MAX_BODIES */
    "fr 1\r\n6d 1 [0 1.000][1 2 3 0 0 0][1 0 0 0 1 0 0 0]\r\n",   /* 8 matrix elements */
    "fr 1\r\n6d 1 [0 1.000][1 2 3 0 0 0][1 0 0 0 1 0 0 0 1 0]\r\n", /* 10 */
    "fr 1\r\n6d 1 [0 1.000][1 2 3 0 0][1 0 0 0 1 0 0 0 1]\r\n",     /* 5 coordinates */
    "fr 1\r\n6d 1 [0 1.000 [1 2 3 0 0 0][1 0 0 0 1 0 0 0 1]\r\n",   /* unclosed */
    "fr 1\r\n6d 1 [0 1.5][1 2 3 0 0 0][1 0 0 0 1 0 0 0 1]\r\n",     /* quality > 1 */
    "fr 1\r\n6d 1 [0 -0.5][1 2 3 0 0 0][1 0 0 0 1 0 0 0 1]\r\n",    /* quality < 0, not -1 */
    "fr 1\r\n6d 1 [0.5 1][1 2 3 0 0 0][1 0 0 0 1 0 0 0 1]\r\n",     /* fractional id */
    "fr 1\r\n6d 1 [0 1][1 2 3 0 0 0][1 0 0 0 1 0 0 0 -1]\r\n",      /* det -1 */
    "fr 1\r\n6d 1 [0 1][1 2 3 0 0 0][1 0 0 0 0.5 0 0 0 1]\r\n",     /* not orthonormal */
    "fr 1\r\n6d 1 [0 1][1 2 3 0 0 0][2 0 0 0 1 0 0 0 1]\r\n",       /* element > 1 */
    "fr 1\r\n6d 1 [0 1][1e8 2 3 0 0 0][1 0 0 0 1 0 0 0 1]\r\n",     /* 100 km */
    "fr 1\r\n6d 2 [3 1][1 2 3 0 0 0][1 0 0 0 1 0 0 0 1] [3 1][1 2 3 0 0 0][1 0 0 0 1 0 0 0 "
    "1]\r\n",                                                          /* duplicate id */
    "fr 1\r\n6di 1 [0 4 0][1 2 3][1 0 0 0 1 0 0 0 1]\r\n",             /* bad 6di state */
    "fr 1\r\n3d 1 [1 1.000][1 2]\r\n",                                 /* 2 coordinates */
    "fr 1\r\n3d 2 [1 1.000][1 2 3]\r\n",                               /* count > blocks */
    "fr 1\r\n6dcal -2\r\n",                                            /* negative */
    "fr 1\r\nts 0x10\r\n",                                             /* hex */
    "fr 1\r\nts 1.0000000000000000000000000000000000000000000001\r\n", /* overlong token */
};

START_TEST(malformed_known_line_drops_frame)
{
	const char *s = malformed[_i];
	struct dtrack_frame f, before;

	memset(&f, 0x5a, sizeof(f));
	before = f;
	ck_assert_msg(parse_str(s, &f) == -EBADMSG, "accepted: %s", s);
	ck_assert_msg(memcmp(&f, &before, sizeof(f)) == 0, "ret touched on failure: %s", s);
}
END_TEST

START_TEST(untracked_body_and_nul_bytes)
{
	/* quality -1: the matrix of an untracked body is not checked (may be zeros) */
	const char s[] = "fr 1\r\n6d 1 [4 -1.000][0 0 0 0 0 0][0 0 0 0 0 0 0 0 0]\r\n";
	const char z[] = "fr 1\r\nts 1\0 2\r\n";
	struct dtrack_frame f;

	ck_assert_int_eq(parse_str(s, &f), 0);
	ck_assert_double_eq(f.bodies[0].quality, -1.0);
	ck_assert_int_eq(dtrack_parse(z, sizeof(z) - 1, &f), -EBADMSG);
	ck_assert_int_eq(dtrack_parse(z, 0, &f), -EBADMSG);
}
END_TEST

START_TEST(markers_beyond_limit_counted_only)
{
	char buf[8192];
	size_t off = (size_t)snprintf(buf, sizeof(buf), "fr 9\r\n3d 100");
	struct dtrack_frame f;

	for (int i = 0; i < 100; i++) {
		off +=
		    (size_t)snprintf(buf + off, sizeof(buf) - off, " [%d 1.000][%d 0 0]", i + 1, i);
	}
	ck_assert_int_eq(dtrack_parse(buf, off, &f), 0);
	ck_assert_int_eq(f.n_markers, 100);
	ck_assert_int_eq(f.markers[DTRACK_MAX_MARKERS - 1].id, DTRACK_MAX_MARKERS);
}
END_TEST

START_TEST(oversized_datagram_refused)
{
	char *buf = malloc(DTRACK_MAX_DATAGRAM + 1);
	struct dtrack_frame f;

	memset(buf, ' ', DTRACK_MAX_DATAGRAM + 1);
	memcpy(buf, "fr 1\r\n", 6);
	ck_assert_int_eq(dtrack_parse(buf, DTRACK_MAX_DATAGRAM, &f), 0);
	ck_assert_int_eq(dtrack_parse(buf, DTRACK_MAX_DATAGRAM + 1, &f), -EBADMSG);
	free(buf);
}
END_TEST

/* A random rotation from a random unit quaternion (row-major). */
static void random_rotation(unsigned *seed, double R[9])
{
	double q[4], n = 0;
	for (int i = 0; i < 4; i++) {
		q[i] = rand_r(seed) / (double)RAND_MAX - 0.5;
		n += q[i] * q[i];
	}
	n = sqrt(n);
	double w = q[0] / n, x = q[1] / n, y = q[2] / n, z = q[3] / n;
	double M[9] = {1 - 2 * (y * y + z * z), 2 * (x * y - w * z),     2 * (x * z + w * y),
	               2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
	               2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
	memcpy(R, M, sizeof(M));
}

static void random_frame(unsigned *seed, struct dtrack_frame *f)
{
	dtrack_frame_init(f);
	f->frame = (uint32_t)rand_r(seed);
	f->has_ts = 1;
	f->ts = (rand_r(seed) % 86400000) / 1000.0;
	f->n_cal = rand_r(seed) % 8;
	f->n_bodies = rand_r(seed) % (DTRACK_MAX_BODIES + 1);
	for (int i = 0; i < f->n_bodies; i++) {
		struct dtrack_body *b = &f->bodies[i];
		b->id = i * 3 + rand_r(seed) % 3;
		b->quality = (rand_r(seed) % 1001) / 1000.0;
		for (int k = 0; k < 3; k++) {
			b->pos_mm[k] = (rand_r(seed) % 4000000) / 1000.0 - 2000.0;
		}
		random_rotation(seed, b->R);
		dtrack_angles_from_R(b->R, b->angles_deg);
	}
}

START_TEST(format_parse_round_trip)
{
	unsigned seed = 20261212;
	static char buf[DTRACK_MAX_DATAGRAM];

	for (int it = 0; it < 300; it++) {
		struct dtrack_frame a, b;
		random_frame(&seed, &a);
		int n = dtrack_format(&a, buf, sizeof(buf));
		ck_assert_int_gt(n, 0);
		ck_assert_int_eq(dtrack_parse(buf, (size_t)n, &b), 0);
		ck_assert_uint_eq(a.frame, b.frame);
		ck_assert_double_eq_tol(a.ts, b.ts, 1e-6);
		ck_assert_int_eq(a.n_cal, b.n_cal);
		ck_assert_int_eq(a.n_bodies, b.n_bodies);
		for (int i = 0; i < a.n_bodies; i++) {
			ck_assert_int_eq(a.bodies[i].id, b.bodies[i].id);
			for (int k = 0; k < 9; k++) {
				ck_assert_double_eq_tol(a.bodies[i].R[k], b.bodies[i].R[k],
				                        PRINT_TOL_MATRIX);
			}
			for (int k = 0; k < 3; k++) {
				ck_assert_double_eq_tol(a.bodies[i].pos_mm[k],
				                        b.bodies[i].pos_mm[k], 1e-3);
				ck_assert_double_eq_tol(a.bodies[i].angles_deg[k],
				                        b.bodies[i].angles_deg[k], PRINT_TOL_DEG);
			}
		}
	}
}
END_TEST

START_TEST(format_no_space)
{
	struct dtrack_frame f;
	char buf[16];

	ck_assert_int_eq(parse_str(manual_6d, &f), 0);
	ck_assert_int_eq(dtrack_format(&f, buf, sizeof(buf)), -ENOSPC);
	f.n_bodies = DTRACK_MAX_BODIES + 1;
	ck_assert_int_eq(dtrack_format(&f, buf, sizeof(buf)), -EINVAL);
}
END_TEST

/* Random byte flips, truncations and insertions never crash the parser. */
START_TEST(random_mutations_never_crash)
{
	unsigned seed = 4242;
	char base[2048], buf[2100];
	struct dtrack_frame f;
	int n = snprintf(base, sizeof(base),
	                 "fr 77\r\nts 86399.990000\r\n%s\r\n3d 1 [1 1][1 2 3]\r\n", manual_6d);
	int ok = 0, bad = 0;

	for (int it = 0; it < 20000; it++) {
		int len = n;
		memcpy(buf, base, (size_t)n);
		for (int m = 0; m < 1 + rand_r(&seed) % 4; m++) {
			int pos = rand_r(&seed) % len;
			switch (rand_r(&seed) % 3) {
			case 0:
				buf[pos] = (char)(rand_r(&seed) & 0xff);
				break;
			case 1:
				len = pos;
				break;
			default:
				buf[pos] = "[] \r\n-.e0"[rand_r(&seed) % 10];
			}
			if (len == 0) {
				break;
			}
		}
		int r = dtrack_parse(buf, (size_t)len, &f);
		ck_assert(r == 0 || r == -EBADMSG);
		ok += r == 0;
		bad += r != 0;
	}
	ck_assert_int_gt(ok, 0);
	ck_assert_int_gt(bad, 0);
}
END_TEST

/* A free UDP port on loopback (bound and released). */
static int free_port(void)
{
	struct sockaddr_in sa = {.sin_family = AF_INET, .sin_addr.s_addr = htonl(INADDR_LOOPBACK)};
	socklen_t sl = sizeof(sa);
	int fd = socket(AF_INET, SOCK_DGRAM, 0);

	ck_assert_int_ge(fd, 0);
	ck_assert_int_eq(bind(fd, (struct sockaddr *)&sa, sizeof(sa)), 0);
	ck_assert_int_eq(getsockname(fd, (struct sockaddr *)&sa, &sl), 0);
	close(fd);
	return ntohs(sa.sin_port);
}

static int sender_to(int port)
{
	struct sockaddr_in sa = {.sin_family = AF_INET,
	                         .sin_port = htons((uint16_t)port),
	                         .sin_addr.s_addr = htonl(INADDR_LOOPBACK)};
	int fd = socket(AF_INET, SOCK_DGRAM, 0);

	ck_assert_int_eq(connect(fd, (struct sockaddr *)&sa, sizeof(sa)), 0);
	return fd;
}

static int64_t mono_ns(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/* Reads until n samples arrived or 2 s passed. */
static size_t collect(struct trk *t, struct trk_sample *out, size_t n)
{
	size_t got = 0;
	int64_t end = mono_ns() + 2000000000LL;

	while (got < n && mono_ns() < end) {
		struct pollfd pfd = {trk_fd(t), POLLIN, 0};
		size_t k = 0;
		poll(&pfd, 1, 50);
		ck_assert_int_eq(trk_read(t, out + got, n - got, &k), 0);
		got += k;
	}
	return got;
}

START_TEST(udp_backend_samples)
{
	int port = free_port();
	struct trk_config cfg = {.port = port, .body = 0};
	struct trk *t = NULL;
	struct trk_sample s[8];
	struct trk_stats st;
	char dg[1024];
	int fd;

	ck_assert_int_eq(trk_open("dtrack", &cfg, &t), 0);
	fd = sender_to(port);
	int64_t before = mono_ns();
	for (int i = 0; i < 4; i++) {
		int n = snprintf(dg, sizeof(dg), "fr %d\r\nts %.6f\r\n%s\r\n", 100 + i,
		                 86399.99 + i * 0.005, manual_6d);
		ck_assert_int_eq(send(fd, dg, (size_t)n, 0), n);
	}
	const char *extra[] = {
	    "fr 101\r\nts 1\r\n6d 0\r\n",              /* duplicate counter */
	    "fr 104\r\nts 0.1\r\n6d 1 [0 1][1 2]\r\n", /* malformed */
	    "fr 105\r\nts 0.02\r\n6d 0\r\nxx 1\r\n",   /* no body 0, an unknown line */
	};
	for (int i = 0; i < 3; i++) {
		ck_assert_int_eq(send(fd, extra[i], strlen(extra[i]), 0),
		                 (ssize_t)strlen(extra[i]));
	}
	ck_assert_uint_eq(collect(t, s, 8), 4);
	usleep(100000);
	size_t k = 9;
	ck_assert_int_eq(trk_read(t, s + 4, 4, &k), 0);
	ck_assert_uint_eq(k, 0);
	trk_stats(t, &st);
	ck_assert_uint_eq(st.datagrams, 7);
	ck_assert_uint_eq(st.frames, 5);
	ck_assert_uint_eq(st.bad, 1);
	ck_assert_uint_eq(st.duplicates, 1);
	ck_assert_uint_eq(st.no_body, 1);
	ck_assert_uint_eq(st.unknown_lines, 1);
	ck_assert_uint_eq(st.samples, 4);
	ck_assert_uint_eq(st.map_resets, 0);
	for (int i = 0; i < 4; i++) {
		ck_assert_uint_eq(s[i].frame, 100 + i);
		ck_assert_int_ge(s[i].mono_ns, before);
		ck_assert_int_le(s[i].mono_ns, mono_ns());
		/* unwrapped across midnight */
		ck_assert_double_eq_tol(s[i].tracker_ts, 86399.99 + i * 0.005, 1e-9);
		ck_assert_double_eq_tol(s[i].p[0], 0.326848, 1e-12);
		ck_assert_double_eq_tol(s[i].p[1], -0.187216, 1e-12);
		ck_assert_int_ge(s[i].q[0], 0.0);
		ck_assert_double_eq_tol(s[i].q[0] * s[i].q[0] + s[i].q[1] * s[i].q[1] +
		                            s[i].q[2] * s[i].q[2] + s[i].q[3] * s[i].q[3],
		                        1.0, 1e-12);
		/* mapped time within the loopback delay of receipt */
		ck_assert_int_le(llabs(s[i].mapped_mono_ns - s[i].mono_ns), 50000000);
	}
	/* the quaternion reproduces the matrix: R[0][1] = b3 = 0.333599 */
	double w = s[0].q[0], x = s[0].q[1], y = s[0].q[2], z = s[0].q[3];
	ck_assert_double_eq_tol(2 * (x * y - w * z), 0.333599, 1e-6);
	ck_assert_double_eq_tol(2 * (x * z + w * y), -0.064467, 1e-6);
	close(fd);
	trk_close(t);
}
END_TEST

START_TEST(udp_backend_all_bodies_and_bad_specs)
{
	int port = free_port();
	struct trk_config cfg = {.port = port, .body = TRK_ANY_BODY};
	struct trk *t = NULL;
	struct trk_sample s[4];
	char spec[32];

	ck_assert_int_eq(trk_open("nosuch", &cfg, &t), -EINVAL);
	ck_assert_int_eq(trk_open("dtrack:99999", &cfg, &t), -EINVAL);
	cfg.mcast_group = "10.0.0.1"; /* not a group */
	ck_assert_int_eq(trk_open("dtrack", &cfg, &t), -EINVAL);
	cfg.mcast_group = NULL;
	snprintf(spec, sizeof(spec), "dtrack:%d", port);
	ck_assert_int_eq(trk_open(spec, &cfg, &t), 0);
	int fd = sender_to(port);
	const char *dg =
	    "fr 1\r\nts 5.0\r\n6d 3 [0 1][1 2 3 0 0 0][1 0 0 0 1 0 0 0 1] "
	    "[1 -1][0 0 0 0 0 0][0 0 0 0 0 0 0 0 0] [7 0.5][4 5 6 0 0 0][1 0 0 0 1 0 0 0 1]\r\n";
	ck_assert_int_eq(send(fd, dg, strlen(dg), 0), (ssize_t)strlen(dg));
	ck_assert_uint_eq(collect(t, s, 2), 2);
	ck_assert_int_eq(s[0].body, 0);
	ck_assert_int_eq(s[1].body, 7);
	ck_assert_double_eq(s[1].quality, 0.5);
	close(fd);
	trk_close(t);
	trk_close(NULL);
}
END_TEST

/* Multicast on the loopback interface: join, send to the group, receive. */
START_TEST(udp_backend_multicast)
{
	int port = free_port();
	struct trk_config cfg = {
	    .port = port, .body = 0, .mcast_group = "239.255.42.99", .bind_addr = "127.0.0.1"};
	struct trk *t = NULL;
	struct trk_sample s[1];
	struct in_addr lo = {htonl(INADDR_LOOPBACK)};
	struct sockaddr_in to = {.sin_family = AF_INET, .sin_port = htons((uint16_t)port)};
	int fd = socket(AF_INET, SOCK_DGRAM, 0), one = 1;

	ck_assert_int_eq(trk_open("dtrack", &cfg, &t), 0);
	inet_pton(AF_INET, cfg.mcast_group, &to.sin_addr);
	ck_assert_int_eq(setsockopt(fd, IPPROTO_IP, IP_MULTICAST_IF, &lo, sizeof(lo)), 0);
	ck_assert_int_eq(setsockopt(fd, IPPROTO_IP, IP_MULTICAST_LOOP, &one, sizeof(one)), 0);
	ck_assert_int_gt(
	    sendto(fd, manual_6d, strlen(manual_6d), 0, (struct sockaddr *)&to, sizeof(to)), 0);
	ck_assert_uint_eq(collect(t, s, 1), 1);
	ck_assert_double_eq_tol(s[0].p[2], 0.109503, 1e-12);
	close(fd);
	trk_close(t);
}
END_TEST

#define SESSION "tests/data/dtrack_session"
/* DTrack prints each matrix element to 6 decimals (error <= 5e-7); through
 * Shepperd's formula that moves a quaternion component by at most ~3 such
 * errors: 2e-6 leaves margin. Positions and times are compared as printed. */
#define QUAT_TOL 2e-6

/* The value of "key": N in a flat JSON text. */
static double json_num(const char *json, const char *key)
{
	char pat[64];
	snprintf(pat, sizeof(pat), "\"%s\": ", key);
	const char *p = strstr(json, pat);
	ck_assert_msg(p != NULL, "no %s", key);
	return strtod(p + strlen(pat), NULL);
}

static char *slurp(const char *path)
{
	FILE *f = fopen(path, "r");
	ck_assert_msg(f != NULL, "%s", path);
	static char buf[1 << 16];
	size_t n = fread(buf, 1, sizeof(buf) - 1, f);
	buf[n] = '\0';
	fclose(f);
	return buf;
}

/* Compares a TUM stream (f, rewound) with the golden trajectory. */
static int compare_tum(FILE *f, const char *golden)
{
	FILE *g = fopen(golden, "r");
	char a[256], b[256];
	int n = 0;

	ck_assert_ptr_nonnull(g);
	rewind(f);
	while (fgets(b, sizeof(b), g)) {
		double x[8], y[8];
		if (b[0] == '#') {
			continue;
		}
		do {
			ck_assert_ptr_nonnull(fgets(a, sizeof(a), f));
		} while (a[0] == '#');
		ck_assert_int_eq(sscanf(a, "%lf %lf %lf %lf %lf %lf %lf %lf", &x[0], &x[1], &x[2],
		                        &x[3], &x[4], &x[5], &x[6], &x[7]),
		                 8);
		ck_assert_int_eq(sscanf(b, "%lf %lf %lf %lf %lf %lf %lf %lf", &y[0], &y[1], &y[2],
		                        &y[3], &y[4], &y[5], &y[6], &y[7]),
		                 8);
		for (int k = 0; k < 4; k++) {
			ck_assert_double_eq_tol(x[k], y[k], 1e-9);
		}
		for (int k = 4; k < 8; k++) {
			ck_assert_double_eq_tol(x[k], y[k], QUAT_TOL);
		}
		n++;
	}
	ck_assert_ptr_null(fgets(a, sizeof(a), f));
	fclose(g);
	return n;
}

START_TEST(decode_golden_session)
{
	struct trk_decode_summary s;
	char err[256];
	FILE *f = tmpfile();
	const char *json = slurp(SESSION ".json");

	ck_assert_int_eq(trk_decode(SESSION ".pcap", 0, f, &s, err, sizeof(err)), 0);
	ck_assert_str_eq(s.format, "pcap");
	ck_assert_int_eq(s.body, 0);
	ck_assert_int_eq(s.n_bodies, 2);
	ck_assert_uint_eq(s.datagrams, json_num(json, "datagrams"));
	ck_assert_uint_eq(s.frames, json_num(json, "frames"));
	ck_assert_uint_eq(s.poses, json_num(json, "poses_written"));
	ck_assert_uint_eq(s.bad, json_num(json, "bad"));
	ck_assert_uint_eq(s.unknown_lines, json_num(json, "unknown_lines"));
	ck_assert_uint_eq(s.duplicates, json_num(json, "duplicates_dropped"));
	ck_assert_uint_eq(s.frames_without_body, json_num(json, "frames_without_body"));
	ck_assert_uint_eq(s.not_increasing, json_num(json, "not_increasing_dropped"));
	ck_assert_uint_eq(s.skipped_packets, json_num(json, "skipped_packets"));
	ck_assert_int_eq(s.midnight_wraps, json_num(json, "midnight_wraps"));
	ck_assert_double_eq_tol(s.first_ts, json_num(json, "first_ts"), 1e-6);
	ck_assert_double_eq_tol(s.last_ts, json_num(json, "last_ts"), 1e-6);
	ck_assert_int_eq(compare_tum(f, SESSION ".tum"), (int)s.poses);
	fclose(f);

	/* without --body: the body tracked in most frames (the static reference, 3) */
	ck_assert_int_eq(trk_decode(SESSION ".pcap", -1, NULL, &s, err, sizeof(err)), 0);
	ck_assert_int_eq(s.body, 3);
	ck_assert_uint_eq(s.frames_without_body, 0);
}
END_TEST

/* What trk_decode_each handed over. */
struct each_log {
	FILE *tum;           /* has_pose frames as TUM lines */
	double capture[512]; /* capture_s of every frame */
	size_t n, with_pose, bad_quality;
};

static void each_frame(void *ctx, const struct trk_decode_frame *f)
{
	struct each_log *l = ctx;
	if (l->n < sizeof(l->capture) / sizeof(l->capture[0])) {
		l->capture[l->n] = f->capture_s;
	}
	l->n++;
	if (!f->has_pose) {
		return;
	}
	l->with_pose++;
	l->bad_quality += !(f->quality >= 0 && f->quality <= 1);
	fprintf(l->tum, "%.6f %.6f %.6f %.6f %.9f %.9f %.9f %.9f\n", f->tracker_ts, f->p[0],
	        f->p[1], f->p[2], f->q[1], f->q[2], f->q[3], f->q[0]);
}

/*
 * trk_decode_each (handeye calibrate's decoder): the frames with a pose are
 * the golden TUM; every frame with a device time is handed over once (the
 * others were untracked or not increasing); the capture times are those of
 * the capture file's packets, in order (read back here with pcapr).
 */
START_TEST(decode_each_capture_times)
{
	struct trk_decode_summary s, plain;
	char err[256];
	static struct each_log l;
	l.tum = tmpfile();
	ck_assert_int_eq(trk_decode_each(SESSION ".pcap", 0, each_frame, &l, &s, err, sizeof(err)),
	                 0);
	ck_assert_int_eq(trk_decode(SESSION ".pcap", 0, NULL, &plain, err, sizeof(err)), 0);
	ck_assert_uint_eq(s.poses, plain.poses);
	ck_assert_uint_eq(s.frames, plain.frames);
	ck_assert_uint_eq(l.with_pose, s.poses);
	ck_assert_uint_eq(l.n, s.frames - s.no_ts);
	ck_assert_uint_eq(l.n - l.with_pose, s.frames_without_body + s.not_increasing);
	ck_assert_uint_eq(l.bad_quality, 0);
	ck_assert_int_eq(compare_tum(l.tum, SESSION ".tum"), (int)s.poses);
	fclose(l.tum);
	ck_assert_uint_le(l.n, sizeof(l.capture) / sizeof(l.capture[0]));
	pcapr *r = pcapr_open(SESSION ".pcap", err, sizeof(err));
	ck_assert_ptr_nonnull(r);
	struct pcap_udp u;
	size_t k = 0;
	int rc;
	while (k < l.n && (rc = pcapr_next_udp(r, &u)) != 0) {
		if (rc < 0) {
			continue;
		}
		double t = (double)u.ts.tv_sec + 1e-9 * (double)u.ts.tv_nsec;
		k += t == l.capture[k];
	}
	pcapr_close(r);
	ck_assert_uint_eq(k, l.n); /* a subsequence of the packets' times */
	ck_assert(l.capture[l.n - 1] > l.capture[0]);
	ck_assert_int_eq(trk_decode_each(SESSION ".pcap", 0, NULL, NULL, &s, err, sizeof(err)), 0);
	ck_assert_uint_eq(s.poses, plain.poses);
}
END_TEST

START_TEST(decode_bad_inputs)
{
	struct trk_decode_summary s;
	char err[256], path[64], cmd[160];

	ck_assert_int_eq(trk_decode("/nonexistent/tracker.pcap", 0, NULL, &s, err, sizeof(err)),
	                 -ENOENT);
	ck_assert(strstr(err, "/nonexistent/tracker.pcap") != NULL);
	ck_assert_int_eq(trk_decode("tests/data/dtrack_make.py", 0, NULL, &s, err, sizeof(err)),
	                 -EIO);
	ck_assert(strstr(err, "dtrack_make.py") != NULL);
	/* a capture cut mid-record (tcpdump killed) decodes up to the cut */
	snprintf(path, sizeof(path), "/tmp/test_dtrack.%d.pcap", (int)getpid());
	snprintf(cmd, sizeof(cmd), "head -c 50000 " SESSION ".pcap > %s", path);
	ck_assert_int_eq(system(cmd), 0);
	ck_assert_int_eq(trk_decode(path, 0, NULL, &s, err, sizeof(err)), 0);
	ck_assert(s.truncated);
	ck_assert_uint_gt(s.poses, 50);
	ck_assert_uint_lt(s.poses, 288);
	unlink(path);
}
END_TEST

/* The command line, if the tool is built: exit codes and the JSON keys. */
START_TEST(decode_tracker_cli)
{
	char cmd[512], out[64], line[2048] = "";
	char bin[256];
	snprintf(bin, sizeof(bin), "%s/bin/handeye", getenv("B") ? getenv("B") : "build");
	FILE *p;

	ck_assert_msg(access(bin, X_OK) == 0, "%s not built (make all, which make test runs first)",
	              bin);
	snprintf(out, sizeof(out), "/tmp/test_dtrack_cli.%d.tum", (int)getpid());
	snprintf(cmd, sizeof(cmd), "%s decode-tracker " SESSION ".pcap --body 0 -o %s", bin, out);
	p = popen(cmd, "r");
	ck_assert_ptr_nonnull(fgets(line, sizeof(line), p));
	ck_assert_int_eq(pclose(p), 0);
	ck_assert_double_eq(json_num(line, "poses_written"), 288);
	ck_assert_double_eq(json_num(line, "frames_without_body"), 10);
	ck_assert(strstr(line, "\"status\": \"ok\"") != NULL);
	FILE *f = fopen(out, "r");
	ck_assert_int_eq(compare_tum(f, SESSION ".tum"), 288);
	fclose(f);
	unlink(out);
	/* -o -: TUM on stdout, the summary on stderr */
	snprintf(cmd, sizeof(cmd), "%s decode-tracker tests/data/ndi_session.txt -o - 2>/dev/null",
	         bin);
	p = popen(cmd, "r");
	int lines = 0;
	while (fgets(line, sizeof(line), p)) {
		lines++;
	}
	ck_assert_int_eq(pclose(p), 0);
	ck_assert_int_eq(lines, 72);
	const char *const args[] = {"/nonexistent.pcap", SESSION ".pcap --body 7 -o /dev/null", "",
	                            SESSION ".pcap --body x"};
	const int want[] = {2, 1, 2, 2};
	for (int i = 0; i < 4; i++) {
		snprintf(cmd, sizeof(cmd), "%s decode-tracker %s >/dev/null 2>&1", bin, args[i]);
		ck_assert_int_eq(WEXITSTATUS(system(cmd)), want[i]);
	}
}
END_TEST

int main(void)
{
	Suite *s = suite_create("dtrack");
	TCase *tc = tcase_create("parse");
	int nf;

	tcase_add_test(tc, manual_example_column_wise);
	tcase_add_test(tc, full_frame_all_line_types);
	tcase_add_test(tc, line_ends_lf_cr_and_blank_lines);
	tcase_add_loop_test(tc, malformed_known_line_drops_frame, 0,
	                    (int)(sizeof(malformed) / sizeof(malformed[0])));
	tcase_add_test(tc, untracked_body_and_nul_bytes);
	tcase_add_test(tc, markers_beyond_limit_counted_only);
	tcase_add_test(tc, oversized_datagram_refused);
	tcase_add_test(tc, format_parse_round_trip);
	tcase_add_test(tc, format_no_space);
	tcase_add_test(tc, random_mutations_never_crash);
	tcase_set_timeout(tc, 30);
	suite_add_tcase(s, tc);
	TCase *tu = tcase_create("udp");
	tcase_add_test(tu, udp_backend_samples);
	tcase_add_test(tu, udp_backend_all_bodies_and_bad_specs);
	tcase_add_test(tu, udp_backend_multicast);
	TCase *td = tcase_create("decode");
	tcase_add_test(td, decode_golden_session);
	tcase_add_test(td, decode_bad_inputs);
	tcase_add_test(td, decode_each_capture_times);
	tcase_add_test(td, decode_tracker_cli);
	tcase_set_timeout(td, 30);
	suite_add_tcase(s, td);
	suite_add_tcase(s, tu);
	SRunner *sr = srunner_create(s);
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	nf = srunner_ntests_failed(sr);
	srunner_free(sr);
	return nf == 0 ? 0 : 1;
}

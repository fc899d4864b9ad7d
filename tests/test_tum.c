/*
 * test_tum.c: TUM trajectory files and pose interpolation of the solver's C
 * API (he_tum_read, he_tum_write, he_interp_pose). Check, fork mode.
 */
#include <check.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <signal.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "handeye.h"

#define ETH_DIR "tests/data/eth-asl-hand-eye"
#define DEG (M_PI / 180)
/* Values are printed with 12+ digits in the files: parsing is exact to ~1e-12. */
#define PARSE_TOL 1e-9

/* Writes text to a fresh temporary file; returns its path (static buffer). */
static const char *write_tmp(const char *text)
{
	static char path[64];
	snprintf(path, sizeof(path), "/tmp/test_tum_XXXXXX");
	int fd = mkstemp(path);
	ck_assert_int_ge(fd, 0);
	FILE *f = fdopen(fd, "w");
	ck_assert_ptr_nonnull(f);
	fputs(text, f);
	fclose(f);
	return path;
}

START_TEST(test_prime_sense_hand_drops_five)
{
	he_pose *p = NULL;
	size_t n = 0, dropped = 0;
	char err[256] = "";
	int rc = he_tum_read(ETH_DIR "/prime_sense_1_hand.tum", &p, &n, &dropped, err, sizeof(err));
	ck_assert_msg(rc == 0, "%s", err);
	/* 7093 pose lines, five of them do not increase */
	ck_assert_uint_eq(dropped, 5);
	ck_assert_uint_eq(n, 7088);
	for (size_t i = 1; i < n; i++) {
		ck_assert(p[i].t > p[i - 1].t);
	}
	/* first line: 1491754390.48 0.333082731203 -1.01325864959 0.405382691011
	 *             qx 0.0768004291732 qy 0.091140838455 qz -0.694495213352 qw 0.709557214237 */
	ck_assert_double_eq_tol(p[0].t, 1491754390.48, 1e-6);
	ck_assert_double_eq_tol(p[0].p[1], -1.01325864959, PARSE_TOL);
	ck_assert_double_eq_tol(p[0].q[0], 0.709557214237, PARSE_TOL);
	ck_assert_double_eq_tol(p[0].q[3], -0.694495213352, PARSE_TOL);
	he_free(p);
}
END_TEST

START_TEST(test_eye_streams_read)
{
	const char *files[] = {"prime_sense_1_eye.tum", "robot_arm_real_hand.tum",
	                       "robot_arm_real_eye.tum"};
	const size_t lines[] = {1533, 2817, 1703};
	for (int k = 0; k < 3; k++) {
		char path[256], err[256] = "";
		snprintf(path, sizeof(path), ETH_DIR "/%s", files[k]);
		he_pose *p = NULL;
		size_t n = 0, dropped = 99;
		ck_assert_msg(he_tum_read(path, &p, &n, &dropped, err, sizeof(err)) == 0, "%s",
		              err);
		ck_assert_uint_eq(n, lines[k]);
		ck_assert_uint_eq(dropped, 0);
		he_free(p);
	}
}
END_TEST

/* Reads text that must fail; checks the code and that err starts "PATH:LINE: ". */
static void expect_error(const char *text, int code, int line)
{
	const char *path = write_tmp(text);
	he_pose *p = (he_pose *)0x1;
	size_t n = 12345, dropped = 777;
	char err[256] = "", want[128];
	int rc = he_tum_read(path, &p, &n, &dropped, err, sizeof(err));
	ck_assert_int_eq(rc, code);
	snprintf(want, sizeof(want), "%s:%d: ", path, line);
	ck_assert_msg(!strncmp(err, want, strlen(want)), "error '%s' does not start '%s'", err,
	              want);
	/* outputs untouched on failure */
	ck_assert_ptr_eq(p, (he_pose *)0x1);
	ck_assert_uint_eq(n, 12345);
	ck_assert_uint_eq(dropped, 777);
	unlink(path);
}

#define GOOD1 "1.0 0 0 0 0 0 0 1\n"
#define GOOD2 "2.0 0.1 0.2 0.3 0 0 0.70710678118654752 0.70710678118654752\n"

START_TEST(test_bad_lines)
{
	expect_error("# header\n" GOOD1 GOOD2 "3.0 1 2 3\n", -EINVAL, 4);
	expect_error(GOOD1 "2.0 0 0 zero 0 0 0 1\n", -EINVAL, 2);
	expect_error(GOOD1 GOOD2 "3.0 0 0 0 0 0 0 1 9\n", -EINVAL, 3);
	expect_error(GOOD1 "2.0 nan 0 0 0 0 0 1\n", -EINVAL, 2);
	expect_error(GOOD1 "2.0 0 0 0 0 0 0 2\n", -EINVAL, 2); /* |q| = 2 */
	expect_error(GOOD1 "2.0 0 0 0 0 0 0 0\n", -EINVAL, 2); /* |q| = 0 */
	expect_error("1e999 0 0 0 0 0 0 1\n", -EINVAL, 1);
}
END_TEST

START_TEST(test_empty_and_missing)
{
	expect_error("", -ENODATA, 1);
	expect_error("# only a comment\n\n   \n", -ENODATA, 1);
	he_pose *p = NULL;
	size_t n = 0, d = 0;
	char err[256] = "";
	int rc = he_tum_read("/nonexistent/dir/x.tum", &p, &n, &d, err, sizeof(err));
	ck_assert_int_eq(rc, -ENOENT);
	ck_assert_ptr_nonnull(strstr(err, "/nonexistent/dir/x.tum"));
}
END_TEST

START_TEST(test_comments_and_normalisation)
{
	/* a trailing comment, blank lines, CRLF, a quaternion 1e-4 off unit norm */
	const char *path = write_tmp("# c\n\n1 0 0 0 0 0 0 1.0001 # tail\r\n2 0 0 0 0 0 0 1\n"
	                             "2 5 5 5 0 0 0 1\n1.5 0 0 0 0 0 0 1\n");
	he_pose *p = NULL;
	size_t n = 0, d = 0;
	char err[256] = "";
	ck_assert_msg(he_tum_read(path, &p, &n, &d, err, sizeof(err)) == 0, "%s", err);
	ck_assert_uint_eq(n, 2);
	ck_assert_uint_eq(d, 2); /* t = 2 again, then t = 1.5 */
	ck_assert_double_eq_tol(p[0].q[0], 1, 1e-15);
	he_free(p);
	unlink(path);
}
END_TEST

START_TEST(test_write_read_round_trip)
{
	he_pose in[3] = {
	    {0.5, {1, 2, 3}, {-0.5, 0.5, -0.5, 0.5}}, /* w < 0: written with w >= 0 */
	    {1.25, {-1e-3, 4e5, 0}, {0.8, 0.6, 0, 0}},
	    {2.125, {0.1, 0.2, 0.3}, {0, 0, 0, 1}},
	};
	char path[] = "/tmp/test_tum_rt_XXXXXX";
	int fd = mkstemp(path);
	ck_assert_int_ge(fd, 0);
	close(fd);
	char err[256] = "";
	ck_assert_msg(he_tum_write(path, in, 3, "round trip", err, sizeof(err)) == 0, "%s", err);
	he_pose *out = NULL;
	size_t n = 0, d = 0;
	ck_assert_msg(he_tum_read(path, &out, &n, &d, err, sizeof(err)) == 0, "%s", err);
	ck_assert_uint_eq(n, 3);
	for (int i = 0; i < 3; i++) {
		double sg = in[i].q[0] < 0 ? -1 : 1;
		ck_assert_double_eq_tol(out[i].t, in[i].t, 1e-9);
		for (int k = 0; k < 3; k++) {
			ck_assert_double_eq_tol(out[i].p[k], in[i].p[k],
			                        1e-12 * (1 + fabs(in[i].p[k])));
		}
		for (int k = 0; k < 4; k++) {
			ck_assert_double_eq_tol(out[i].q[k], sg * in[i].q[k], 1e-15);
		}
		ck_assert(out[i].q[0] >= 0);
	}
	he_free(out);
	unlink(path);
	ck_assert_int_lt(he_tum_write("/nonexistent/dir/x.tum", in, 3, NULL, err, sizeof(err)), 0);
}
END_TEST

START_TEST(test_interpolation)
{
	/* rotation about z: 0 deg at t=0, 90 deg at t=1, 90 deg at t=3 (a gap of 2 s) */
	double c = cos(M_PI / 4), s = sin(M_PI / 4);
	he_pose tr[3] = {
	    {0, {0, 0, 0}, {1, 0, 0, 0}},
	    {1, {1, 2, 0}, {c, 0, 0, s}},
	    {3, {3, 2, 0}, {c, 0, 0, s}},
	};
	he_pose r = {0};
	ck_assert_int_eq(he_interp_pose(tr, 3, 0.25, 1.5, &r), 0);
	ck_assert_double_eq_tol(r.t, 0.25, 1e-15);
	ck_assert_double_eq_tol(r.p[0], 0.25, 1e-15);
	ck_assert_double_eq_tol(r.p[1], 0.5, 1e-15);
	/* SLERP: a quarter of 90 deg about z */
	ck_assert_double_eq_tol(r.q[0], cos(22.5 / 2 * DEG), 1e-12);
	ck_assert_double_eq_tol(r.q[3], sin(22.5 / 2 * DEG), 1e-12);
	ck_assert_int_eq(he_interp_pose(tr, 3, 1, 1.5, &r), 0); /* a sample instant */
	ck_assert_double_eq_tol(r.p[1], 2, 1e-15);
	ck_assert_int_eq(he_interp_pose(tr, 3, 3, 1.5, &r), 0); /* the last sample */
	he_pose keep = {42, {7, 7, 7}, {1, 0, 0, 0}}, r2 = keep;
	ck_assert_int_eq(he_interp_pose(tr, 3, 2, 1.5, &r2), -EAGAIN); /* across the gap */
	ck_assert_int_eq(he_interp_pose(tr, 3, -0.01, 1.5, &r2), -ERANGE);
	ck_assert_int_eq(he_interp_pose(tr, 3, 3.01, 1.5, &r2), -ERANGE);
	ck_assert_int_eq(he_interp_pose(tr, 3, NAN, 1.5, &r2), -EINVAL);
	ck_assert_double_eq(r2.t, 42);                           /* untouched on failure */
	ck_assert_int_eq(he_interp_pose(tr, 3, 2, 2.5, &r2), 0); /* a larger gap allowed */
	ck_assert_double_eq_tol(r2.p[0], 2, 1e-15);
}
END_TEST

START_TEST(test_interpolation_shortest_path)
{
	/* q and -q are the same rotation: SLERP must not turn the long way round */
	double c = cos(10 * DEG / 2), s = sin(10 * DEG / 2);
	he_pose tr[2] = {
	    {0, {0, 0, 0}, {1, 0, 0, 0}},
	    {1, {0, 0, 0}, {-c, 0, -s, 0}},
	};
	he_pose r;
	ck_assert_int_eq(he_interp_pose(tr, 2, 0.5, 2, &r), 0);
	double ang = 2 * acos(fabs(r.q[0])) / DEG;
	ck_assert_double_eq_tol(ang, 5, 1e-9);
}
END_TEST

/* A valid pose line at time t. */
static void pose_line(char *buf, size_t cap, double t)
{
	snprintf(buf, cap, "%.6f 0.1 0.2 0.3 0 0 0 1\n", t);
}

START_TEST(test_timestamp_spike_is_an_error)
{
	/* 1e308 at line 6, then 55 good lines: they were dropped silently (all
	 * behind 1e308); now line 6 is refused by name */
	char text[8192] = "", line[96];
	for (int i = 1; i <= 60; i++) {
		pose_line(line, sizeof(line), i == 6 ? 1e308 : (double)i);
		strcat(text, line);
	}
	he_pose *p = NULL;
	size_t n = 0, dropped = 0;
	char err[256] = "";
	const char *path = write_tmp(text);
	ck_assert_int_eq(he_tum_read(path, &p, &n, &dropped, err, sizeof(err)), -EINVAL);
	ck_assert_msg(strstr(err, ":6: timestamp beyond") != NULL, "%s", err);
	unlink(path);
	/* a jump of 5000 s at line 5 inside the bound: line 6 names it */
	text[0] = '\0';
	for (int i = 1; i <= 60; i++) {
		pose_line(line, sizeof(line), i == 5 ? 5000.0 : (double)i);
		strcat(text, line);
	}
	path = write_tmp(text);
	ck_assert_int_eq(he_tum_read(path, &p, &n, &dropped, err, sizeof(err)), -EINVAL);
	ck_assert_msg(strstr(err, ":6: timestamp 6.000000 is") != NULL &&
	                  strstr(err, "behind line 5") != NULL,
	              "%s", err);
	unlink(path);
	/* a repeated line (as prime_sense has five) is still dropped and counted */
	path = write_tmp("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 0 1\n2 0 0 0 0 0 0 1\n3 0 0 0 0 0 0 1\n");
	ck_assert_int_eq(he_tum_read(path, &p, &n, &dropped, err, sizeof(err)), 0);
	ck_assert_uint_eq(n, 3);
	ck_assert_uint_eq(dropped, 1);
	he_free(p);
	unlink(path);
}
END_TEST

static double now_s(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static long maxrss_kb(void)
{
	struct rusage ru;
	getrusage(RUSAGE_SELF, &ru);
	return ru.ru_maxrss;
}

/* Bounds of an endless input: an error within a second, little memory. */
#define ENDLESS_MAX_S 1.0
#define ENDLESS_MAX_KB (16 * 1024) /* the line bound is 1 MiB; 16 MiB of slack */

/* he_tum_read on path must fail within the bounds with why in the message. */
static void expect_bounded_failure(const char *path, const char *why)
{
	he_pose *p = NULL;
	size_t n = 0, dropped = 0;
	char err[256] = "";
	long rss0 = maxrss_kb();
	double t0 = now_s();
	int rc = he_tum_read(path, &p, &n, &dropped, err, sizeof(err));
	double dt = now_s() - t0;
	long grown = maxrss_kb() - rss0;
	ck_assert_msg(rc < 0, "%s: read %zu poses", path, n);
	ck_assert_msg(strstr(err, why) != NULL, "%s: '%s' lacks '%s'", path, err, why);
	ck_assert_msg(dt < ENDLESS_MAX_S, "%s: %.2f s", path, dt);
	ck_assert_msg(grown < ENDLESS_MAX_KB, "%s: grew by %ld KiB", path, grown);
}

/* A FIFO fed by a child with chunk (len bytes) forever (until the reader goes). */
static pid_t endless_fifo(const char *path, const char *chunk, size_t len)
{
	unlink(path);
	ck_assert_int_eq(mkfifo(path, 0600), 0);
	pid_t pid = fork();
	ck_assert_int_ge(pid, 0);
	if (pid == 0) {
		FILE *f = fopen(path, "w");
		if (f == NULL) {
			_exit(1);
		}
		for (;;) {
			if (fwrite(chunk, 1, len, f) != len) {
				_exit(0);
			}
		}
	}
	return pid;
}

static void reap(pid_t pid, const char *path)
{
	kill(pid, SIGKILL);
	waitpid(pid, NULL, 0);
	unlink(path);
}

START_TEST(test_endless_inputs_are_bounded)
{
	char fifo[64], chunk[4096];
	/* /dev/zero: NULs without a newline (getline grew to 2 GB before) */
	expect_bounded_failure("/dev/zero", ":1: NUL byte");

	snprintf(fifo, sizeof(fifo), "/tmp/test_tum_fifo.%d", (int)getpid());
	/* a 100 MB line (here: a line that never ends) */
	memset(chunk, 'x', sizeof(chunk));
	pid_t pid = endless_fifo(fifo, chunk, sizeof(chunk));
	expect_bounded_failure(fifo, ":1: line longer than 1048576 bytes");
	reap(pid, fifo);

	/* a FIFO repeating one good line forever: every later line is dropped */
	pid = endless_fifo(fifo, "5 0 0 0 0 0 0 1\n", 16);
	expect_bounded_failure(fifo, "lines in a row do not advance the time of line 1");
	reap(pid, fifo);

	/* a FIFO of comment lines forever */
	pid = endless_fifo(fifo, "# just a comment\n", 17);
	expect_bounded_failure(fifo, "more than 1048576 comment or blank lines");
	reap(pid, fifo);
}
END_TEST

int main(void)
{
	Suite *s = suite_create("tum");
	TCase *tc = tcase_create("tum");
	tcase_add_test(tc, test_prime_sense_hand_drops_five);
	tcase_add_test(tc, test_eye_streams_read);
	tcase_add_test(tc, test_bad_lines);
	tcase_add_test(tc, test_empty_and_missing);
	tcase_add_test(tc, test_comments_and_normalisation);
	tcase_add_test(tc, test_write_read_round_trip);
	tcase_add_test(tc, test_interpolation);
	tcase_add_test(tc, test_interpolation_shortest_path);
	tcase_add_test(tc, test_timestamp_spike_is_an_error);
	tcase_add_test(tc, test_endless_inputs_are_bounded);
	suite_add_tcase(s, tc);
	SRunner *sr = srunner_create(s);
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int failed = srunner_ntests_failed(sr);
	srunner_free(sr);
	return failed ? 1 : 0;
}

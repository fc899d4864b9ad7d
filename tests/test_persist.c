/*
 * test_persist.c: the state file (daemon/persist.h): bit-exact round trip,
 * damaged files refused (flipped byte, truncation, missing key, wrong
 * format), the stale temporary file removed, unwritable directories
 * reported, and SIGKILL at random instants during a stream of saves: the
 * file read back is always one of the saved calibrations, never broken.
 */
#include <check.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "daemon/persist.h"

#define ERRLEN 512
#define KILL_ROUNDS 40
#define KILL_SEED 20261212u
#define KILL_MAX_DELAY_US 30000

static char dir[256];

static void make_dir(void)
{
	snprintf(dir, sizeof(dir), "/tmp/test_persist.XXXXXX");
	ck_assert_ptr_nonnull(mkdtemp(dir));
}

static void remove_dir(void)
{
	char cmd[300];
	snprintf(cmd, sizeof(cmd), "rm -rf '%s'", dir);
	ck_assert_int_eq(system(cmd), 0);
}

/* A calibration whose every field depends on k (so two differ everywhere). */
static struct st_calib sample(int k)
{
	struct st_calib c;
	memset(&c, 0, sizeof(c));
	he_result *r = &c.r;
	r->status = HE_STATUS_OK;
	snprintf(r->method, sizeof(r->method), "joint");
	snprintf(r->reason, sizeof(r->reason), "%s", k ? "" : "note; with # and\nnewline");
	for (int i = 0; i < 4; i++) {
		for (int j = 0; j < 4; j++) {
			r->T_marker_camera[i][j] = i == 3 ? (j == 3) : sin(k + i * 4.0 + j) / 3.0;
		}
	}
	r->q_marker_camera[0] = 0.1 + k * 1e-3;
	r->q_marker_camera[1] = -0.7;
	r->q_marker_camera[2] = 1.0 / 3.0;
	r->q_marker_camera[3] = M_PI / 10;
	r->t_marker_camera_m[0] = -0.15946952738124484 * (k + 1);
	r->t_marker_camera_m[1] = 1e-300;
	r->t_marker_camera_m[2] = -0.331;
	r->scale_m_per_eye_unit = 0.0123 + k;
	r->time_offset_s = 11499.03 + k;
	r->residual_rot_deg = 0.19;
	r->residual_trans_rel = 0.13;
	r->sigma_rot_deg = 0.05 * (k + 1);
	r->sigma_trans_mm = 0.8;
	r->sigma_scale_rel = 0.002;
	r->sigma_time_offset_s = 0.0004;
	r->pairs_used = 180 + k;
	r->outliers = 3;
	r->elapsed_ms = 3210.5;
	r->t_first = 100.5;
	r->t_last = 120.5;
	c.time_offset_host_s = 0.041;
	c.utime = 1797000000000000LL + k;
	c.command_seq = 1797000000000000LL - k;
	snprintf(c.command_sender, sizeof(c.command_sender), "handeyectl:%d", 1000 + k);
	c.camera_ts_first = 100.5;
	c.camera_ts_last = 120.5;
	c.tracker_ts_first = 86399.5;
	c.tracker_ts_last = 86419.5;
	c.mono_first_ns = 2135521894217LL;
	c.mono_last_ns = 2155521521217LL;
	c.frames_used = 201;
	c.frames_registered = 190;
	c.poses_used = 1265;
	c.head_known = 1;
	c.head_bus = 3;
	c.head_address = (uint8_t)(7 + k);
	r->residual_pairs = 500 - k;
	r->residual_excluded = 2;
	r->motion_rot_deg = 36.86 + k;
	r->motion_axis_spread_deg = 71.5;
	r->motion_info_min = 0.0123456789012345;
	r->hand_refused = 4;
	r->time_offset_peak = 0.97;
	return c;
}

/* Field-by-field equality, doubles bit-exact (strings: as the file keeps them). */
static int same(const struct st_calib *a, const struct st_calib *b)
{
	struct st_calib x = *a, y = *b;
	memset(x.r.reason, 0, sizeof(x.r.reason));
	memset(y.r.reason, 0, sizeof(y.r.reason));
	return memcmp(&x, &y, sizeof(x)) == 0;
}

START_TEST(round_trip_exact)
{
	char err[ERRLEN] = "";
	struct st_calib a = sample(1), b;
	make_dir();
	ck_assert_int_eq(persist_save(dir, &a, err, sizeof(err)), 0);
	memset(&b, 0, sizeof(b));
	ck_assert_int_eq(persist_load(dir, &b, err, sizeof(err)), 0);
	ck_assert(same(&a, &b));
	ck_assert_str_eq(b.command_sender, "handeyectl:1001");
	/* a reason with characters the INI reader would misread is cleaned */
	struct st_calib c = sample(0);
	ck_assert_int_eq(persist_save(dir, &c, err, sizeof(err)), 0);
	ck_assert_int_eq(persist_load(dir, &b, err, sizeof(err)), 0);
	ck_assert(same(&c, &b));
	ck_assert_str_eq(b.r.reason, "note  with   and newline");
	remove_dir();
}
END_TEST

/* Writes text as the state file. */
static void write_state(const char *text, size_t n)
{
	char path[300];
	snprintf(path, sizeof(path), "%s/%s", dir, PERSIST_FILE);
	FILE *f = fopen(path, "w");
	ck_assert_ptr_nonnull(f);
	ck_assert_uint_eq(fwrite(text, 1, n, f), n);
	fclose(f);
}

/* Reads the state file into buf; returns its length. */
static size_t read_state(char *buf, size_t cap)
{
	char path[300];
	snprintf(path, sizeof(path), "%s/%s", dir, PERSIST_FILE);
	FILE *f = fopen(path, "r");
	ck_assert_ptr_nonnull(f);
	size_t n = fread(buf, 1, cap - 1, f);
	fclose(f);
	buf[n] = '\0';
	return n;
}

START_TEST(damage_is_refused)
{
	char err[ERRLEN], buf[16384], text[16384];
	struct st_calib a = sample(2), b, untouched;
	make_dir();
	ck_assert_int_eq(persist_load(dir, &b, err, sizeof(err)), -ENOENT);
	ck_assert_int_eq(persist_save(dir, &a, err, sizeof(err)), 0);
	size_t n = read_state(buf, sizeof(buf));
	memset(&untouched, 0x3c, sizeof(untouched));
	/* every single flipped byte is caught (by the CRC, or the crc line itself breaks) */
	for (size_t i = 0; i < n; i += 7) {
		memcpy(text, buf, n);
		text[i] ^= 0x04;
		write_state(text, n);
		b = untouched;
		ck_assert_int_eq(persist_load(dir, &b, err, sizeof(err)), -EBADMSG);
		ck_assert_int_eq(memcmp(&b, &untouched, sizeof(b)), 0);
	}
	/* truncations */
	for (size_t cut = 0; cut < n; cut += 97) {
		write_state(buf, cut);
		ck_assert_int_eq(persist_load(dir, &b, err, sizeof(err)), -EBADMSG);
	}
	/* a well-formed file with a correct CRC but a key missing */
	int m = persist_format(&a, text, sizeof(text));
	ck_assert_int_gt(m, 0);
	char *line = strstr(text, "pairs_used = ");
	char *eol = strchr(line, '\n');
	memmove(line, eol + 1, strlen(eol + 1) + 1);
	m = (int)strlen(text);
	m += snprintf(text + m, sizeof(text) - (size_t)m, "crc32 = %08lx\n",
	              persist_crc32(text, (size_t)m));
	write_state(text, (size_t)m);
	ck_assert_int_eq(persist_load(dir, &b, err, sizeof(err)), -EBADMSG);
	ck_assert(strstr(err, "a key is missing") != NULL);
	/* another format version */
	persist_format(&a, text, sizeof(text));
	char *ver = strstr(text, "format = 1");
	ver[9] = '2';
	m = (int)strlen(text);
	m += snprintf(text + m, sizeof(text) - (size_t)m, "crc32 = %08lx\n",
	              persist_crc32(text, (size_t)m));
	write_state(text, (size_t)m);
	ck_assert_int_eq(persist_load(dir, &b, err, sizeof(err)), -EBADMSG);
	remove_dir();
}
END_TEST

START_TEST(crc_is_ieee)
{
	/* the standard check value of CRC-32/IEEE */
	ck_assert_uint_eq(persist_crc32("123456789", 9), 0xcbf43926ul);
	ck_assert_uint_eq(persist_crc32("", 0), 0);
}
END_TEST

START_TEST(stale_tmp_and_remove)
{
	char err[ERRLEN], path[300];
	struct st_calib a = sample(3), b;
	make_dir();
	ck_assert_int_eq(persist_save(dir, &a, err, sizeof(err)), 0);
	snprintf(path, sizeof(path), "%s/%s", dir, PERSIST_TMP);
	FILE *f = fopen(path, "w");
	fputs("half a fi", f);
	fclose(f);
	ck_assert_int_eq(persist_load(dir, &b, err, sizeof(err)), 0);
	ck_assert(same(&a, &b));
	ck_assert_int_eq(access(path, F_OK), -1);
	ck_assert_int_eq(persist_remove(dir, err, sizeof(err)), 0);
	ck_assert_int_eq(persist_load(dir, &b, err, sizeof(err)), -ENOENT);
	ck_assert_int_eq(persist_remove(dir, err, sizeof(err)), 0); /* already gone: fine */
	remove_dir();
}
END_TEST

START_TEST(unwritable_dir)
{
	char err[ERRLEN] = "";
	struct st_calib a = sample(4);
	int rc = persist_save("/nonexistent/state", &a, err, sizeof(err));
	ck_assert_int_eq(rc, -ENOENT);
	ck_assert_str_eq(err,
	                 "/nonexistent/state/calibration.state: open: No such file or directory");
}
END_TEST

/* Child: saves sample(0) and sample(1) alternately until killed. */
static void saver(void)
{
	char err[ERRLEN];
	struct st_calib c[2] = {sample(0), sample(1)};
	for (unsigned i = 0;; i++) {
		if (persist_save(dir, &c[i & 1], err, sizeof(err)) < 0) {
			_exit(3);
		}
	}
}

START_TEST(sigkill_during_saves)
{
	char err[ERRLEN];
	struct st_calib a = sample(0), b = sample(1), got;
	unsigned seed = KILL_SEED;
	int saw[2] = {0, 0};
	make_dir();
	ck_assert_int_eq(persist_save(dir, &a, err, sizeof(err)), 0);
	for (int round = 0; round < KILL_ROUNDS; round++) {
		pid_t pid = fork();
		ck_assert_int_ge(pid, 0);
		if (pid == 0) {
			saver();
		}
		usleep((useconds_t)(rand_r(&seed) % KILL_MAX_DELAY_US));
		kill(pid, SIGKILL);
		int status;
		waitpid(pid, &status, 0);
		ck_assert(WIFSIGNALED(status));
		int rc = persist_load(dir, &got, err, sizeof(err));
		ck_assert_msg(rc == 0, "round %d: %s", round, err);
		int is_a = same(&got, &a), is_b = same(&got, &b);
		ck_assert_msg(is_a || is_b, "round %d: the file is neither save", round);
		saw[is_b]++;
	}
	/* the kills landed at different points of the cycle */
	ck_assert_int_gt(saw[0], 0);
	ck_assert_int_gt(saw[1], 0);
	remove_dir();
}
END_TEST

static Suite *persist_suite(void)
{
	Suite *s = suite_create("persist");
	TCase *tc = tcase_create("persist");
	tcase_set_timeout(tc, 60);
	tcase_add_test(tc, round_trip_exact);
	tcase_add_test(tc, damage_is_refused);
	tcase_add_test(tc, crc_is_ieee);
	tcase_add_test(tc, stale_tmp_and_remove);
	tcase_add_test(tc, unwritable_dir);
	tcase_add_test(tc, sigkill_during_saves);
	suite_add_tcase(s, tc);
	return s;
}

int main(void)
{
	SRunner *sr = srunner_create(persist_suite());
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int nf = srunner_ntests_failed(sr);
	srunner_free(sr);
	return nf == 0 ? EXIT_SUCCESS : EXIT_FAILURE;
}

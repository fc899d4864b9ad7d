/*
 * test_calibrate.c: Check suite of `handeye calibrate` and `handeye sfm` end
 * to end on short sessions made by `handeye simulate` (run from the
 * repository root; the tools are $B/bin/handeye, B defaulting to build).
 *
 * Tolerances. The simulator's default noise (tracker 0.1 mm / 0.05 deg,
 * sensor read and shot noise, 0.5 ms camera jitter) propagates into the
 * result's own uncertainty, sigma (sqrt of the covariance trace, the
 * expected error norm). A 3-dof error whose covariance has trace sigma^2
 * exceeds K_SIGMA = 4 sigma with probability below 0.1 % (chi-square, 3 dof,
 * bound by the trace), so the recovered transform must be within K_SIGMA
 * sigma of truth.json, and sigma itself within the quality gate's limits
 * (0.3 deg, 2 mm: the brief's floor), which is what makes the bound tight.
 * The time offset: within K_SIGMA sigma_time_offset_s plus the camera
 * jitter (0.5 ms, not modelled in sigma).
 * sigma models the pose noise; the SfM's errors on rendered tissue are
 * dominated by a systematic part (features on the moving specular glare, see
 * the README's sfm section) that no sigma carries, so the bound is
 * max(K_SIGMA sigma, the product floor of 0.3 deg / 2 mm).
 */
#include <check.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#define K_SIGMA 4.0
#define MAX_SIGMA_ROT_DEG 0.3
#define MAX_SIGMA_TRANS_MM 2.0
#define FLOOR_ROT_DEG 0.3 /* the brief's accuracy floor for calibrate */
#define FLOOR_TRANS_MM 2.0
#define CAMERA_JITTER_S 0.0005
#define GOOD_FRAMES "90"
#define SHORT_FRAMES "30"
#define OUT_BYTES (1 << 20)
#define CMD_BYTES 2048

static char dir[] = "/tmp/test_calibrate_XXXXXX";
static char tool[1024];

/* Runs a shell command; its stdout into out (NUL-terminated), exit status. */
static int run(const char *cmd, char *out, size_t len)
{
	FILE *p = popen(cmd, "r");
	size_t n = 0;
	if (!p) {
		return -1;
	}
	while (out && n + 1 < len) {
		size_t k = fread(out + n, 1, len - 1 - n, p);
		if (k == 0) {
			break;
		}
		n += k;
	}
	if (out) {
		out[n] = '\0';
	}
	int st = pclose(p);
	return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

/* Makes DIR/name with `handeye simulate` and the given flags. */
static void simulate(const char *name, const char *flags)
{
	char cmd[CMD_BYTES];
	snprintf(cmd, sizeof(cmd), "%s simulate %s/%s %s >/dev/null", tool, dir, name, flags);
	if (run(cmd, NULL, 0) != 0) {
		fprintf(stderr, "test_calibrate: '%s' failed\n", cmd);
		exit(EXIT_FAILURE);
	}
}

/* Sessions shared by the tests (made once, in the runner's process). */
static void sessions_setup(void)
{
	const char *b = getenv("B");
	snprintf(tool, sizeof(tool), "%s/bin/handeye", b && *b ? b : "build");
	if (!mkdtemp(dir)) {
		exit(EXIT_FAILURE);
	}
	simulate("good", "--seed 3 --frames " GOOD_FRAMES);
	simulate("flat", "--seed 4 --frames " SHORT_FRAMES " --no-texture");
	simulate("still", "--seed 5 --frames " SHORT_FRAMES " --still");
}

static void sessions_teardown(void)
{
	char cmd[CMD_BYTES];
	snprintf(cmd, sizeof(cmd), "rm -rf %s", dir);
	run(cmd, NULL, 0);
}

/* The number after "key": in js (first occurrence after from), NAN if absent. */
static double json_num(const char *js, const char *key)
{
	char pat[128];
	snprintf(pat, sizeof(pat), "\"%s\":", key);
	const char *p = strstr(js, pat);
	return p ? strtod(p + strlen(pat), NULL) : NAN;
}

/* The 4x4 matrix after "key": (16 numbers, brackets skipped). */
static int json_mat4(const char *js, const char *key, double m[16])
{
	char pat[128];
	snprintf(pat, sizeof(pat), "\"%s\":", key);
	const char *p = strstr(js, pat);
	if (!p) {
		return -ENOENT;
	}
	p += strlen(pat);
	for (int i = 0; i < 16; i++) {
		while (*p && strchr(" \t\r\n[],", *p)) {
			p++;
		}
		char *end;
		m[i] = strtod(p, &end);
		if (end == p) {
			return -EINVAL;
		}
		p = end;
	}
	return 0;
}

static char *slurp(const char *path)
{
	FILE *f = fopen(path, "r");
	char *buf = calloc(1, OUT_BYTES);
	if (f && buf) {
		size_t n = fread(buf, 1, OUT_BYTES - 1, f);
		buf[n] = '\0';
	}
	if (f) {
		fclose(f);
	}
	return buf;
}

/* Rotation angle (deg) of A^T B for the rotation blocks of two 4x4s. */
static double rot_err_deg(const double A[16], const double B[16])
{
	double tr = 0;
	for (int i = 0; i < 3; i++) {
		for (int k = 0; k < 3; k++) {
			tr += A[4 * k + i] * B[4 * k + i];
		}
	}
	double c = fmax(-1, fmin(1, (tr - 1) / 2));
	return acos(c) * 180 / M_PI;
}

START_TEST(test_calibrate_recovers_truth)
{
	char cmd[CMD_BYTES], path[CMD_BYTES];
	char *out = malloc(OUT_BYTES);
	snprintf(cmd, sizeof(cmd), "%s calibrate %s/good", tool, dir);
	int rc = run(cmd, out, OUT_BYTES);
	ck_assert_msg(rc == 0, "exit %d: %.400s", rc, out);
	ck_assert_ptr_nonnull(strstr(out, "\"status\": \"ok\""));
	snprintf(path, sizeof(path), "%s/good/truth.json", dir);
	char *truth = slurp(path);
	double T[16], X[16];
	ck_assert_int_eq(json_mat4(out, "T_marker_camera", T), 0);
	ck_assert_int_eq(json_mat4(truth, "T_marker_camera", X), 0);
	const char *sig = strstr(out, "\"sigma\":");
	ck_assert_ptr_nonnull(sig);
	double s_rot = json_num(sig, "rot_deg"), s_mm = json_num(sig, "trans_mm");
	double s_off = json_num(sig, "time_offset_s");
	ck_assert_msg(s_rot < MAX_SIGMA_ROT_DEG && s_mm < MAX_SIGMA_TRANS_MM,
	              "sigma %.3f deg %.3f mm", s_rot, s_mm);
	double er = rot_err_deg(T, X);
	double et = 1000 * sqrt(pow(T[3] - X[3], 2) + pow(T[7] - X[7], 2) + pow(T[11] - X[11], 2));
	fprintf(stderr,
	        "calibrate: rotation error %.3f deg (sigma %.3f), translation %.2f mm "
	        "(sigma %.2f)\n",
	        er, s_rot, et, s_mm);
	ck_assert_msg(er < fmax(K_SIGMA * s_rot, FLOOR_ROT_DEG),
	              "rotation error %.3f deg > %g x %.3f", er, K_SIGMA, s_rot);
	ck_assert_msg(et < fmax(K_SIGMA * s_mm, FLOOR_TRANS_MM),
	              "translation error %.2f mm > %g x %.2f", et, K_SIGMA, s_mm);
	double d = json_num(out, "time_offset_s"), d0 = json_num(truth, "time_offset_s");
	ck_assert_msg(fabs(d - d0) < K_SIGMA * s_off + CAMERA_JITTER_S, "offset %.4f vs %.4f", d,
	              d0);
	free(truth);
	free(out);
}
END_TEST

/* `handeye sfm` writes a pose for every registered frame and says so. */
START_TEST(test_sfm_writes_trajectory)
{
	char cmd[CMD_BYTES];
	char *out = malloc(OUT_BYTES);
	snprintf(cmd, sizeof(cmd), "%s sfm %s/good -o %s/eye.tum", tool, dir, dir);
	ck_assert_int_eq(run(cmd, out, OUT_BYTES), 0);
	int reg = (int)json_num(out, "frames_registered");
	ck_assert_int_eq((int)json_num(out, "frames_in"), atoi(GOOD_FRAMES));
	ck_assert_int_ge(reg, atoi(GOOD_FRAMES) * 9 / 10);
	snprintf(cmd, sizeof(cmd), "grep -vc '^#' %s/eye.tum", dir);
	char n[64];
	run(cmd, n, sizeof(n));
	ck_assert_int_eq(atoi(n), reg);
	ck_assert_ptr_nonnull(strstr(out, "\"intrinsics\": \"camera.yaml\""));
	free(out);
}
END_TEST

/* Too little texture or motion: exit 1 with a reason. */
START_TEST(test_calibrate_rejects_flat_and_still)
{
	char cmd[CMD_BYTES];
	char *out = malloc(OUT_BYTES);
	snprintf(cmd, sizeof(cmd), "%s calibrate %s/flat", tool, dir);
	ck_assert_int_eq(run(cmd, out, OUT_BYTES), 1);
	ck_assert_msg(strstr(out, "texture"), "%.300s", out);
	snprintf(cmd, sizeof(cmd), "%s calibrate %s/still", tool, dir);
	ck_assert_int_eq(run(cmd, out, OUT_BYTES), 1);
	/* a still scope (orientation held): SfM may succeed on the translation,
	 * the solver's gate must refuse it for want of rotation */
	ck_assert_msg(strstr(out, "\"status\": \"rejected\"") || strstr(out, "motion"), "%.300s",
	              out);
	ck_assert_msg(!strstr(out, "\"reason\": \"\""), "%.300s", out);
	free(out);
}
END_TEST

/* A copy of the still session with frame 5 replaced by what = corrupt,
 * missing or small; `handeye sfm` must exit 2 naming rgb.txt's line. */
static void bad_frame(const char *what, const char *expect)
{
	char cmd[CMD_BYTES], err[4096], frame[1024] = "";
	snprintf(cmd, sizeof(cmd), "rm -rf %s/bad && cp -r %s/still %s/bad", dir, dir, dir);
	ck_assert_int_eq(run(cmd, NULL, 0), 0);
	snprintf(cmd, sizeof(cmd), "grep -v '^#' %s/bad/rgb.txt | sed -n 6p | cut -d' ' -f2", dir);
	run(cmd, frame, sizeof(frame));
	frame[strcspn(frame, "\n")] = '\0';
	char path[CMD_BYTES];
	snprintf(path, sizeof(path), "%s/bad/%s", dir, frame);
	if (!strcmp(what, "missing")) {
		unlink(path);
	} else {
		FILE *f = fopen(path, "wb");
		if (!strcmp(what, "small")) { /* a valid 320x240 grey image (PGM) */
			fprintf(f, "P5\n320 240\n255\n");
			for (int i = 0; i < 320 * 240; i++) {
				fputc(i % 251, f);
			}
		} else {
			fprintf(f, "\x89PNG\r\n\x1a\nthis is not a png");
		}
		fclose(f);
	}
	snprintf(cmd, sizeof(cmd), "%s sfm %s/bad 2>&1 >/dev/null", tool, dir);
	int rc = run(cmd, err, sizeof(err));
	ck_assert_int_eq(rc, 2);
	ck_assert_msg(strstr(err, "rgb.txt:") && strstr(err, frame) && strstr(err, expect),
	              "message: %s", err);
}

START_TEST(test_sfm_bad_frames)
{
	bad_frame("corrupt", "not a decodable");
	bad_frame("missing", "missing");
	bad_frame("small", "expected 640x480");
}
END_TEST

START_TEST(test_usage_and_missing_session)
{
	char cmd[CMD_BYTES], err[4096];
	snprintf(cmd, sizeof(cmd), "%s calibrate %s/nonexistent 2>&1", tool, dir);
	ck_assert_int_eq(run(cmd, err, sizeof(err)), 2);
	ck_assert_ptr_nonnull(strstr(err, "nonexistent"));
	snprintf(cmd, sizeof(cmd), "%s sfm 2>/dev/null", tool);
	ck_assert_int_eq(run(cmd, NULL, 0), 2);
	snprintf(cmd, sizeof(cmd), "%s sfm %s/still --bogus 2>/dev/null", tool, dir);
	ck_assert_int_eq(run(cmd, NULL, 0), 2);
}
END_TEST

static Suite *calibrate_suite(void)
{
	Suite *s = suite_create("calibrate");
	TCase *t = tcase_create("end-to-end");
	tcase_add_unchecked_fixture(t, sessions_setup, sessions_teardown);
	tcase_set_timeout(t, 120);
	tcase_add_test(t, test_calibrate_recovers_truth);
	tcase_add_test(t, test_sfm_writes_trajectory);
	tcase_add_test(t, test_calibrate_rejects_flat_and_still);
	tcase_add_test(t, test_sfm_bad_frames);
	tcase_add_test(t, test_usage_and_missing_session);
	suite_add_tcase(s, t);
	return s;
}

int main(void)
{
	SRunner *sr = srunner_create(calibrate_suite());
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int failed = srunner_ntests_failed(sr);
	srunner_free(sr);
	return failed ? EXIT_FAILURE : EXIT_SUCCESS;
}

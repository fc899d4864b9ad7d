/*
 * test_solver.c: the solve pipeline through the C API only (he_solve,
 * he_solve_all, options, JSON) and the `handeye solve` command, on synthetic
 * streams of tests/support/synth.c with known X, scale and offset. Check,
 * fork mode, fixed seeds.
 *
 * Noise model of the noisy cases (per axis, as the benchmark's endoscope):
 * hand 0.05 deg / 0.1 mm, eye 0.3 deg / 0.3 mm; thresholds below are derived
 * from it where they are not exactness checks.
 */
#include <check.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "handeye.h"
#include "tests/support/synth.h"

#define DEG (M_PI / 180)
#define NOISE_HAND_ROT_DEG 0.05
#define NOISE_HAND_POS_M 1e-4
#define NOISE_EYE_ROT_DEG 0.3
#define NOISE_EYE_POS_M 3e-4
#define N_METHODS 11

struct streams {
	struct synth_opts so;
	he_pose *hand, *eye;
	size_t nh, ne;
};

static void make_streams(struct streams *s, int noisy, unsigned seed, double offset)
{
	synth_defaults(&s->so);
	s->so.seed = seed;
	s->so.offset_s = offset;
	if (noisy) {
		s->so.hand_rot_noise_deg = NOISE_HAND_ROT_DEG;
		s->so.hand_pos_noise_m = NOISE_HAND_POS_M;
		s->so.eye_rot_noise_deg = NOISE_EYE_ROT_DEG;
		s->so.eye_pos_noise_m = NOISE_EYE_POS_M;
	}
}

static void generate(struct streams *s)
{
	ck_assert_int_eq(synth_make(&s->so, &s->hand, &s->nh, &s->eye, &s->ne), 0);
}

static void free_streams(struct streams *s)
{
	free(s->hand);
	free(s->eye);
}

/* Solves with o; the result must be computed (rc 0). */
static he_result solve(const struct streams *s, const he_solve_options *o)
{
	he_solver *sv = he_solver_new(o);
	ck_assert_ptr_nonnull(sv);
	he_result r;
	int rc = he_solve(sv, s->hand, s->nh, s->eye, s->ne, &r);
	ck_assert_msg(rc == 0, "he_solve: %d %s", rc, he_solver_errmsg(sv));
	he_solver_free(sv);
	return r;
}

static double rot_err_deg(const struct streams *s, const he_result *r)
{
	return synth_quat_angle_deg(s->so.X_q, r->q_marker_camera);
}

static double trans_err_m(const struct streams *s, const he_result *r)
{
	double e = 0;
	for (int k = 0; k < 3; k++) {
		e += pow(r->t_marker_camera_m[k] - s->so.X_t[k], 2);
	}
	return sqrt(e);
}

START_TEST(test_method_names_and_defaults)
{
	const char *want[N_METHODS] = {
	    "joint",      "tsai",        "park",         "horaud",
	    "daniilidis", "andreff",     "dq-scale-sep", "horaud-scale-sep",
	    "nonlin-eq7", "nonlin-eq15", "andreff-scale"};
	const char *const *m = he_method_names();
	for (int k = 0; k < N_METHODS; k++) {
		ck_assert_ptr_nonnull(m[k]);
		ck_assert_str_eq(m[k], want[k]);
	}
	ck_assert_ptr_null(m[N_METHODS]);
	he_solve_options o;
	memset(&o, 0x5a, sizeof(o));
	he_solve_options_init(&o);
	ck_assert_ptr_null(o.method);
	ck_assert_int_eq(o.time_offset_auto, 1);
	ck_assert_double_eq(o.time_offset_range_s, 0.5);
	ck_assert_int_eq(o.scale_estimate, 1);
	ck_assert_int_eq(o.select, HE_SELECT_VQ);
	ck_assert_int_eq(o.max_pairs, 200);
	ck_assert_int_eq(o.gate_min_pairs, 20);
	ck_assert(o.gate_max_residual_rot_deg > 0 && o.gate_max_sigma_trans_mm > 0);
	o.method = "no-such-method";
	ck_assert_ptr_null(he_solver_new(&o));
	he_solve_options_init(&o);
	o.max_gap_s = 0;
	ck_assert_ptr_null(he_solver_new(&o));
	he_solver_free(NULL);
	he_free(NULL);
}
END_TEST

/* Malformed input: -EINVAL, a message, *ret untouched. */
START_TEST(test_malformed_input)
{
	struct streams s;
	make_streams(&s, 0, 1, 0);
	s.so.duration_s = 6;
	generate(&s);
	he_solver *sv = he_solver_new(NULL);
	he_result r, keep;
	memset(&keep, 0x33, sizeof(keep));
	r = keep;
	s.eye[5].p[1] = NAN;
	ck_assert_int_eq(he_solve(sv, s.hand, s.nh, s.eye, s.ne, &r), -EINVAL);
	ck_assert_ptr_nonnull(strstr(he_solver_errmsg(sv), "eye pose 5"));
	s.eye[5].p[1] = 0;
	s.hand[7].t = s.hand[6].t; /* not increasing */
	ck_assert_int_eq(he_solve(sv, s.hand, s.nh, s.eye, s.ne, &r), -EINVAL);
	ck_assert_ptr_nonnull(strstr(he_solver_errmsg(sv), "hand pose 7"));
	s.hand[7].t = (s.hand[6].t + s.hand[8].t) / 2;
	s.eye[3].q[0] *= 1.01; /* not unit */
	ck_assert_int_eq(he_solve(sv, s.hand, s.nh, s.eye, s.ne, &r), -EINVAL);
	ck_assert_int_eq(memcmp(&r, &keep, sizeof(r)), 0);
	s.eye[3].q[0] /= 1.01;
	ck_assert_int_eq(he_solve(sv, NULL, 5, s.eye, s.ne, &r), -EINVAL);
	/* too few poses: a result, failed, saying so */
	ck_assert_int_eq(he_solve(sv, s.hand, 4, s.eye, 4, &r), 0);
	ck_assert_int_eq(r.status, HE_STATUS_FAILED);
	ck_assert_ptr_nonnull(strstr(r.reason, "too few poses"));
	/* streams that do not overlap in time */
	for (size_t k = 0; k < s.ne; k++) {
		s.eye[k].t += 1000;
	}
	ck_assert_int_eq(he_solve(sv, s.hand, s.nh, s.eye, s.ne, &r), 0);
	ck_assert_int_eq(r.status, HE_STATUS_FAILED);
	he_solver_free(sv);
	free_streams(&s);
}
END_TEST

/*
 * Noise-free streams whose eye instants are hand samples (hand 100 Hz, eye
 * 25 Hz, offset 0.08 s = 8 hand samples): with the offset given, every
 * relative-movement method recovers X and the scale to rounding (1e-9).
 */
START_TEST(test_noise_free_exact)
{
	struct streams s;
	make_streams(&s, 0, 3, 0.08);
	s.so.hand_hz = 100;
	s.so.duration_s = 12;
	generate(&s);
	he_solve_options o;
	he_solve_options_init(&o);
	o.time_offset_auto = 0;
	o.time_offset_s = 0.08;
	for (int k = 1; k < N_METHODS; k++) {
		o.method = he_method_names()[k];
		he_result r = solve(&s, &o);
		ck_assert_msg(r.status == HE_STATUS_OK, "%s: %s", o.method, r.reason);
		ck_assert_msg(rot_err_deg(&s, &r) < 1e-9 / DEG, "%s: rot %g deg", o.method,
		              rot_err_deg(&s, &r));
		ck_assert_msg(trans_err_m(&s, &r) < 1e-9, "%s: trans %g m", o.method,
		              trans_err_m(&s, &r));
		ck_assert_msg(fabs(r.scale_m_per_eye_unit / s.so.scale - 1) < 1e-9, "%s: scale %g",
		              o.method, r.scale_m_per_eye_unit);
		ck_assert_double_eq_tol(r.residual_rot_deg, 0, 1e-7);
	}
	free_streams(&s);
}
END_TEST

/*
 * The automatic offset over the required range: noisy streams with d in
 * [-0.45, 0.45] s; the estimate must lie within 4 of its own (jackknife)
 * sigmas of the truth, and that sigma must be under the 5 ms the benchmark
 * asks of the final offset (the joint refinement improves on it).
 */
START_TEST(test_time_offset_recovered)
{
	const double offsets[] = {-0.45, -0.21, 0.0, 0.137, 0.45};
	for (int k = 0; k < 5; k++) {
		struct streams s;
		make_streams(&s, 1, 10 + k, offsets[k]);
		generate(&s);
		he_solve_options o;
		he_solve_options_init(&o);
		o.method = "dq-scale-sep";
		he_result r = solve(&s, &o);
		double err = r.time_offset_s - offsets[k];
		ck_assert_msg(r.sigma_time_offset_s > 0 && r.sigma_time_offset_s < 0.005,
		              "d %g: sigma %g", offsets[k], r.sigma_time_offset_s);
		ck_assert_msg(fabs(err) < 4 * r.sigma_time_offset_s, "d %g: estimate %g (sigma %g)",
		              offsets[k], r.time_offset_s, r.sigma_time_offset_s);
		free_streams(&s);
	}
}
END_TEST

/*
 * An eye stream at 8 Hz (frames 0.125 s apart, more than max_gap_s = 0.1 s,
 * the hand's interpolation limit: a camera kept at a low rate, as handeyed's
 * frames on a loaded machine) is one gap-free stream: the offset is found
 * (the eye's gaps are judged by its own spacing).
 */
START_TEST(test_time_offset_slow_eye)
{
	struct streams s;
	make_streams(&s, 1, 17, 0.137);
	s.so.eye_hz = 8;
	generate(&s);
	he_solve_options o;
	he_solve_options_init(&o);
	o.method = "dq-scale-sep";
	he_result r = solve(&s, &o);
	ck_assert_msg(r.status != HE_STATUS_FAILED, "failed: %s", r.reason);
	double err = r.time_offset_s - 0.137;
	ck_assert_msg(r.sigma_time_offset_s > 0 && r.sigma_time_offset_s < 0.01, "sigma %g",
	              r.sigma_time_offset_s);
	ck_assert_msg(fabs(err) < 4 * r.sigma_time_offset_s, "estimate %g (sigma %g)",
	              r.time_offset_s, r.sigma_time_offset_s);
	free_streams(&s);
}
END_TEST

/* The same with 5 % gross outlier eye poses (10-30 deg): they are flagged by
 * their detour angle before the correlation, so the offset stays within its
 * sigma and under 5 ms. */
START_TEST(test_time_offset_outliers)
{
	const double offsets[] = {-0.3, 0.25};
	for (int k = 0; k < 2; k++) {
		struct streams s;
		make_streams(&s, 1, 40 + k, offsets[k]);
		s.so.outlier_frac = 0.05;
		generate(&s);
		he_solve_options o;
		he_solve_options_init(&o);
		o.method = "tsai";
		he_result r = solve(&s, &o);
		double err = r.time_offset_s - offsets[k];
		ck_assert_msg(r.sigma_time_offset_s < 0.005, "sigma %g", r.sigma_time_offset_s);
		ck_assert_msg(fabs(err) < 4 * r.sigma_time_offset_s && fabs(err) < 0.005,
		              "d %g: estimate %g (sigma %g)", offsets[k], r.time_offset_s,
		              r.sigma_time_offset_s);
		free_streams(&s);
	}
}
END_TEST

/*
 * The Sect. 5 residual measures what it should: with the noise model, the
 * rotation error of a relative movement is a 3-D Gaussian of per-axis
 * sigma sqrt(2 (0.3^2 + 0.05^2)) = 0.43 deg, whose norm has the mean
 * 1.596 * 0.43 = 0.69 deg; the estimate's own error adds little. Within 10 %.
 */
START_TEST(test_residual_matches_noise)
{
	struct streams s;
	make_streams(&s, 1, 21, 0.1);
	generate(&s);
	he_solve_options o;
	he_solve_options_init(&o);
	o.method = "park";
	he_result r = solve(&s, &o);
	double sig = sqrt(2 * (pow(NOISE_EYE_ROT_DEG, 2) + pow(NOISE_HAND_ROT_DEG, 2)));
	double want = 2 * sqrt(2 / M_PI) * sig;
	ck_assert_msg(fabs(r.residual_rot_deg / want - 1) < 0.10, "residual %g deg, expected %g",
	              r.residual_rot_deg, want);
	ck_assert_int_ge(r.residual_pairs, 450);
	ck_assert_int_eq(r.status, HE_STATUS_OK);
	free_streams(&s);
}
END_TEST

/*
 * vq against all on the same recording: vq's movements have larger
 * rotations and a better conditioned translation system (smallest eigenvalue
 * of mean (I - R_A)^T (I - R_A)), and give the better rotation. At the full
 * noise model consecutive frames (1-2 deg apart) are refused by the methods
 * as indistinguishable from noise, so the noise is a quarter of it here.
 */
START_TEST(test_vq_beats_all)
{
	struct streams s;
	make_streams(&s, 1, 5, 0.05);
	s.so.hand_rot_noise_deg /= 4;
	s.so.hand_pos_noise_m /= 4;
	s.so.eye_rot_noise_deg /= 4;
	s.so.eye_pos_noise_m /= 4;
	generate(&s);
	he_solve_options o;
	he_solve_options_init(&o);
	o.method = "tsai";
	o.select = HE_SELECT_VQ;
	he_result vq = solve(&s, &o);
	o.select = HE_SELECT_ALL;
	he_result all = solve(&s, &o);
	ck_assert_int_eq(vq.pairs_used, 200);
	ck_assert_int_eq(all.pairs_used, 200);
	ck_assert_msg(all.status != HE_STATUS_FAILED, "all: %s", all.reason);
	ck_assert_msg(vq.motion_info_min > 100 * all.motion_info_min, "info vq %g all %g",
	              vq.motion_info_min, all.motion_info_min);
	ck_assert_msg(vq.motion_rot_deg > 10 * all.motion_rot_deg, "rot vq %g all %g",
	              vq.motion_rot_deg, all.motion_rot_deg);
	ck_assert_msg(rot_err_deg(&s, &vq) < rot_err_deg(&s, &all), "err vq %g all %g",
	              rot_err_deg(&s, &vq), rot_err_deg(&s, &all));
	free_streams(&s);
}
END_TEST

/* Good data passes; one axis only and tiny rotations are rejected, saying why. */
START_TEST(test_gate)
{
	struct streams s;
	make_streams(&s, 1, 7, 0.1);
	generate(&s);
	he_result r = solve(&s, NULL);
	ck_assert_msg(r.status == HE_STATUS_OK, "good data: %s", r.reason);
	ck_assert_str_eq(r.reason, "");
	free_streams(&s);

	make_streams(&s, 1, 7, 0.1);
	s.so.motion = SYNTH_ONE_AXIS;
	s.so.rot_amp_deg = 60;
	generate(&s);
	r = solve(&s, NULL);
	ck_assert_int_eq(r.status, HE_STATUS_REJECTED);
	ck_assert_msg(strstr(r.reason, "second axis") != NULL, "one axis: %s", r.reason);
	free_streams(&s);

	make_streams(&s, 1, 7, 0.1);
	s.so.rot_amp_deg = 2;
	generate(&s);
	r = solve(&s, NULL);
	ck_assert_int_eq(r.status, HE_STATUS_REJECTED);
	ck_assert_msg(strstr(r.reason, "too little rotation") != NULL, "tiny: %s", r.reason);
	free_streams(&s);

	/* a short recording: too few movements */
	make_streams(&s, 1, 7, 0.1);
	s.so.duration_s = 2.0;
	generate(&s);
	he_solve_options o;
	he_solve_options_init(&o);
	o.time_offset_auto = 0;
	o.time_offset_s = 0.1;
	r = solve(&s, &o);
	ck_assert_int_ne(r.status, HE_STATUS_OK);
	/* refused by the initialisers ("... second axis") or, when joint runs from
	 * the identity, by the gate ("... record longer ... two axes") */
	ck_assert_msg(strstr(r.reason, "axis") || strstr(r.reason, "axes"), "short: %d %s",
	              r.status, r.reason);
	free_streams(&s);
}
END_TEST

/*
 * Bootstrap sigma of a relative-movement method is honest: over 8 seeds the
 * RMS of rotation error / sigma.rot_deg and translation error / sigma.trans_mm
 * lies in [0.5, 2] (8 samples of a chi distribution: the RMS of 8 unit
 * variates is within that range with probability > 0.99).
 */
START_TEST(test_bootstrap_sigma_honest)
{
	double sr = 0, st = 0;
	const int seeds = 8;
	for (int k = 0; k < seeds; k++) {
		struct streams s;
		make_streams(&s, 1, 100 + k, 0.0);
		generate(&s);
		he_solve_options o;
		he_solve_options_init(&o);
		o.method = "dq-scale-sep";
		o.seed = k + 1;
		he_result r = solve(&s, &o);
		sr += pow(rot_err_deg(&s, &r) / r.sigma_rot_deg, 2) / seeds;
		st += pow(trans_err_m(&s, &r) * 1e3 / r.sigma_trans_mm, 2) / seeds;
		free_streams(&s);
	}
	ck_assert_msg(sqrt(sr) > 0.5 && sqrt(sr) < 2, "rot RMS(err/sigma) %g", sqrt(sr));
	ck_assert_msg(sqrt(st) > 0.5 && sqrt(st) < 2, "trans RMS(err/sigma) %g", sqrt(st));
}
END_TEST

/* he_solve_all: every method in order, sharing the offset. */
START_TEST(test_solve_all)
{
	struct streams s;
	make_streams(&s, 1, 9, -0.12);
	s.so.duration_s = 12;
	generate(&s);
	he_solver *sv = he_solver_new(NULL);
	he_result res[N_METHODS + 2];
	size_t n = 0;
	ck_assert_int_eq(he_solve_all(sv, s.hand, s.nh, s.eye, s.ne, res, N_METHODS + 2, &n), 0);
	ck_assert_uint_eq(n, N_METHODS);
	for (int k = 1; k < N_METHODS; k++) {
		ck_assert_str_eq(res[k].method, he_method_names()[k]);
		ck_assert_msg(res[k].status != HE_STATUS_FAILED, "%s: %s", res[k].method,
		              res[k].reason);
		ck_assert_double_eq(res[k].time_offset_s, res[1].time_offset_s);
		/* noise model, 12 s: every method within a degree and 5 % scale */
		ck_assert_msg(rot_err_deg(&s, &res[k]) < 1, "%s", res[k].method);
		ck_assert_msg(fabs(res[k].scale_m_per_eye_unit / s.so.scale - 1) < 0.05, "%s",
		              res[k].method);
	}
	static char buf[1 << 16];
	int len = he_result_to_json(&res[0], res, n, buf, sizeof(buf));
	ck_assert_int_gt(len, 0);
	ck_assert_ptr_nonnull(strstr(buf, "\"all\": [{\"status\": "));
	ck_assert_int_eq(he_result_to_json(&res[0], res, n, buf, 100), -ENOSPC);
	he_solver_free(sv);
	free_streams(&s);
}
END_TEST

/* ---------------------------------------------------------- handeye solve */

/* The built tool: $B/bin/handeye (B as make test passes it, default build). */
static char handeye_bin[512];

/* Runs a shell command, "HANDEYE" at its start replaced by the tool; returns
 * the exit status, stdout in out (NUL-terminated). */
static int run(const char *cmd, char *out, size_t len)
{
	char full[2048];
	if (!handeye_bin[0]) {
		const char *b = getenv("B");
		snprintf(handeye_bin, sizeof(handeye_bin), "%s/bin/handeye", b && *b ? b : "build");
	}
	if (!strncmp(cmd, "HANDEYE ", 8)) {
		snprintf(full, sizeof(full), "%s %s", handeye_bin, cmd + 8);
		cmd = full;
	}
	FILE *p = popen(cmd, "r");
	ck_assert_ptr_nonnull(p);
	size_t n = fread(out, 1, len - 1, p);
	out[n] = '\0';
	int st = pclose(p);
	return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

static void write_streams(const struct streams *s, const char *hand, const char *eye)
{
	char err[256];
	ck_assert_msg(he_tum_write(hand, s->hand, s->nh, "synthetic hand", err, sizeof(err)) == 0,
	              "%s", err);
	ck_assert_msg(he_tum_write(eye, s->eye, s->ne, "synthetic eye", err, sizeof(err)) == 0,
	              "%s", err);
}

/* python3 checks that a file is one JSON object with the INTERFACES fields. */
static int json_ok(const char *path, const char *expr)
{
	char cmd[1024], out[256];
	snprintf(cmd, sizeof(cmd),
	         "/usr/bin/python3 -c 'import json,sys; r=json.load(open(\"%s\")); "
	         "k=[\"status\",\"reason\",\"method\",\"T_marker_camera\",\"q_marker_camera\","
	         "\"t_marker_camera_m\",\"scale_m_per_eye_unit\",\"time_offset_s\",\"residual\","
	         "\"sigma\",\"pairs_used\",\"elapsed_ms\"]; "
	         "assert all(x in r for x in k), r.keys(); "
	         "assert set(r[\"residual\"]) >= {\"rot_deg\",\"trans_rel\"}; "
	         "assert set(r[\"sigma\"]) >= {\"rot_deg\",\"trans_mm\"}; "
	         "assert len(r[\"T_marker_camera\"]) == 4 and r[\"q_marker_camera\"][0] >= 0; "
	         "assert %s' && echo OK",
	         path, expr);
	return run(cmd, out, sizeof(out)) == 0 && !strncmp(out, "OK", 2);
}

START_TEST(test_cli_exit_codes)
{
	char dir[] = "/tmp/test_solver_XXXXXX", cmd[1024], out[4096], h[300], e[300], j[300];
	ck_assert_ptr_nonnull(mkdtemp(dir));
	snprintf(h, sizeof(h), "%s/hand.tum", dir);
	snprintf(e, sizeof(e), "%s/eye.tum", dir);
	snprintf(j, sizeof(j), "%s/out.json", dir);
	struct streams s;
	make_streams(&s, 1, 31, 0.2);
	s.so.duration_s = 14;
	generate(&s);
	write_streams(&s, h, e);
	/* good: 0, JSON with the fields, status ok */
	snprintf(cmd, sizeof(cmd), "HANDEYE solve --hand %s --eye %s --method dq-scale-sep > %s", h,
	         e, j);
	ck_assert_int_eq(run(cmd, out, sizeof(out)), 0);
	ck_assert(
	    json_ok(j, "r[\"status\"] == \"ok\" and abs(r[\"time_offset_s\"] - 0.2) < 0.005"));
	/* --method all: "all" with every method */
	snprintf(cmd, sizeof(cmd), "HANDEYE solve --hand %s --eye %s --method all > %s", h, e, j);
	ck_assert_int_le(run(cmd, out, sizeof(out)), 1);
	ck_assert(json_ok(j, "len(r[\"all\"]) == 11 and r[\"all\"][1][\"method\"] == \"tsai\""));
	/* fixed offset and scale flags are honoured */
	snprintf(cmd, sizeof(cmd),
	         "HANDEYE solve --hand %s --eye %s --method tsai --time-offset 0.2 --scale fixed "
	         "--select all > %s",
	         h, e, j);
	run(cmd, out, sizeof(out));
	ck_assert(json_ok(j, "r[\"time_offset_s\"] == 0.2 and r[\"scale_m_per_eye_unit\"] == 1"));
	free_streams(&s);

	/* rejected: 1, JSON still printed */
	make_streams(&s, 1, 31, 0.2);
	s.so.motion = SYNTH_ONE_AXIS;
	s.so.rot_amp_deg = 60;
	s.so.duration_s = 14;
	generate(&s);
	write_streams(&s, h, e);
	snprintf(cmd, sizeof(cmd), "HANDEYE solve --hand %s --eye %s --method tsai > %s", h, e, j);
	ck_assert_int_eq(run(cmd, out, sizeof(out)), 1);
	ck_assert(json_ok(j, "r[\"status\"] == \"rejected\" and \"axis\" in r[\"reason\"]"));
	free_streams(&s);

	/* malformed: 2, one stderr line naming file and line */
	FILE *f = fopen(e, "w");
	fprintf(f, "# x\n1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n");
	fclose(f);
	snprintf(cmd, sizeof(cmd), "HANDEYE solve --hand %s --eye %s 2>&1 >/dev/null", h, e);
	ck_assert_int_eq(run(cmd, out, sizeof(out)), 2);
	char want[400];
	snprintf(want, sizeof(want), "%s:3: ", e);
	ck_assert_msg(strstr(out, want) != NULL, "stderr: %s", out);
	ck_assert_ptr_eq(strchr(out, '\n'), out + strlen(out) - 1);
	/* missing file, bad usage: 2 */
	snprintf(cmd, sizeof(cmd), "HANDEYE solve --hand %s/none.tum --eye %s 2>&1", dir, e);
	ck_assert_int_eq(run(cmd, out, sizeof(out)), 2);
	ck_assert_ptr_nonnull(strstr(out, "none.tum"));
	ck_assert_int_eq(run("HANDEYE solve --hand x.tum 2>/dev/null", out, sizeof(out)), 2);
	ck_assert_int_eq(
	    run("HANDEYE solve --hand a --eye b --method magic 2>/dev/null", out, sizeof(out)), 2);
	ck_assert_int_eq(
	    run("HANDEYE solve --hand a --eye b --time-offset soon 2>/dev/null", out, sizeof(out)),
	    2);
	snprintf(cmd, sizeof(cmd), "rm -rf %s", dir);
	ck_assert_int_eq(system(cmd), 0);
}
END_TEST

/* ---- the data-derived gate (issue 12 item 4) and the reasons it gives
 * (issue 11 item 12); docs/gate.md */

/* The eye poses from index k0 on turned by deg about the camera's x axis (a
 * camera head that slipped on the scope: X changes mid-recording). */
static void slip_eye(struct streams *s, size_t k0, double deg)
{
	double h = 0.5 * deg * DEG, c = cos(h), sn = sin(h);
	for (size_t k = k0; k < s->ne; k++) {
		double *q = s->eye[k].q, w = q[0], x = q[1], y = q[2], z = q[3];
		/* q * (c, sn, 0, 0) */
		q[0] = w * c - x * sn;
		q[1] = w * sn + x * c;
		q[2] = y * c + z * sn;
		q[3] = z * c - y * sn;
	}
}

/* A noisier eye than the endoscope model (a consumer camera on a far target:
 * 1.2 deg per axis), consistent otherwise: the residual (2.7 deg) is far over
 * the fixed 1.5 deg, and what the streams' roughness predicts for it is within
 * 20 % of it (white noise: the prediction is that of test_residual_matches_
 * noise, with the noise measured instead of known), so it passes. */
START_TEST(test_gate_follows_the_noise)
{
	struct streams s;
	make_streams(&s, 1, 31, 0.1);
	s.so.eye_rot_noise_deg = 1.2;
	s.so.eye_pos_noise_m = 1e-3;
	generate(&s);
	he_result r = solve(&s, NULL);
	double sig = sqrt(2 * (1.2 * 1.2 + pow(NOISE_HAND_ROT_DEG, 2)));
	double want = 2 * sqrt(2 / M_PI) * sig;
	ck_assert_msg(r.residual_rot_deg > 1.5 && fabs(r.residual_rot_deg / want - 1) < 0.1,
	              "residual %.2f deg, white noise gives %.2f", r.residual_rot_deg, want);
	ck_assert_msg(fabs(r.residual_pred_rot_deg / r.residual_rot_deg - 1) < 0.2,
	              "predicted %.2f deg, measured %.2f", r.residual_pred_rot_deg,
	              r.residual_rot_deg);
	ck_assert_msg(fabs(r.noise_eye_rot_deg / 1.2 - 1) < 0.15, "eye noise %.2f deg",
	              r.noise_eye_rot_deg);
	ck_assert_msg(r.residual_pred_trans_rel > 0 &&
	                  r.residual_pred_trans_rel < 2 * r.residual_trans_rel &&
	                  r.residual_trans_rel < 2 * r.residual_pred_trans_rel,
	              "translation: predicted %.3f, measured %.3f", r.residual_pred_trans_rel,
	              r.residual_trans_rel);
	fprintf(stderr,
	        "noisy eye: res %.2f deg (white noise %.2f), pred %.2f, limit %.2f; trans %.3f "
	        "pred %.3f\n",
	        r.residual_rot_deg, want, r.residual_pred_rot_deg, r.residual_limit_rot_deg,
	        r.residual_trans_rel, r.residual_pred_trans_rel);
	ck_assert_msg(r.status == HE_STATUS_OK, "%s", r.reason);
	/* with the data-derived part off, the fixed limit rejects it, as before */
	he_solve_options o;
	he_solve_options_init(&o);
	o.gate_residual_noise_factor = 0;
	he_result f = solve(&s, &o);
	ck_assert_int_eq(f.status, HE_STATUS_REJECTED);
	ck_assert_msg(strstr(f.reason, "rotations disagree") != NULL, "%s", f.reason);
	ck_assert_double_eq_tol(f.residual_limit_rot_deg, o.gate_max_residual_rot_deg, 1e-12);
	free_streams(&s);
}
END_TEST

/* Inconsistent data do not pass, whatever their noise: a head that slipped
 * mid-recording (3 deg at the endoscope noise, 15 deg at the noisy eye's),
 * a wrong pairing (another recording's eye), a broken SfM (its scale jumps
 * by half in the second half). */
START_TEST(test_gate_rejects_inconsistent)
{
	struct streams s;
	he_result r;
	const double slip[2] = {3, 15}, eye_noise[2] = {NOISE_EYE_ROT_DEG, 1.2};
	for (int k = 0; k < 2; k++) {
		make_streams(&s, 1, 33, 0.1);
		s.so.eye_rot_noise_deg = eye_noise[k];
		generate(&s);
		slip_eye(&s, s.ne / 2, slip[k]);
		r = solve(&s, NULL);
		fprintf(stderr,
		        "slip %.0f deg at eye noise %.1f deg: res %.2f limit %.2f (pred %.2f)\n",
		        slip[k], eye_noise[k], r.residual_rot_deg, r.residual_limit_rot_deg,
		        r.residual_pred_rot_deg);
		ck_assert_msg(r.status != HE_STATUS_OK, "slip %.0f deg passed: res %.2f limit %.2f",
		              slip[k], r.residual_rot_deg, r.residual_limit_rot_deg);
		ck_assert_msg(strstr(r.reason, "disagree") != NULL, "slip: %s", r.reason);
		free_streams(&s);
	}
	/* the eye of another recording */
	struct streams a, b;
	make_streams(&a, 1, 35, 0.1);
	generate(&a);
	make_streams(&b, 1, 36, 0.1);
	generate(&b);
	he_pose *eye = a.eye;
	size_t ne = a.ne;
	a.eye = b.eye;
	a.ne = b.ne;
	r = solve(&a, NULL);
	ck_assert_msg(r.status != HE_STATUS_OK, "wrong pairing passed");
	a.eye = eye;
	a.ne = ne;
	free_streams(&a);
	free_streams(&b);
	/* a scale jump of the eye reconstruction */
	make_streams(&s, 1, 37, 0.1);
	generate(&s);
	double *p0 = s.eye[s.ne / 2].p, c[3] = {p0[0], p0[1], p0[2]};
	for (size_t k = s.ne / 2; k < s.ne; k++) {
		for (int i = 0; i < 3; i++) {
			s.eye[k].p[i] = c[i] + 1.5 * (s.eye[k].p[i] - c[i]);
		}
	}
	r = solve(&s, NULL);
	ck_assert_msg(r.status != HE_STATUS_OK, "scale jump passed");
	ck_assert_msg(strstr(r.reason, "disagree") != NULL, "scale jump: %s", r.reason);
	free_streams(&s);
}
END_TEST

/* Each refusal names its real cause (issue 11 item 12): rotation about one
 * axis says so, not "record longer"; a fixed offset 20 ms wrong says the
 * offset; streams that do not overlap in time say that, not "do not
 * correlate". */
START_TEST(test_gate_reasons)
{
	struct streams s;
	he_result r;
	const double amp[3] = {10, 25, 60}, dur[2] = {8, 24};
	for (int a = 0; a < 3; a++) {
		for (int d = 0; d < 2; d++) {
			make_streams(&s, 1, 41, 0.1);
			s.so.motion = SYNTH_ONE_AXIS;
			s.so.rot_amp_deg = amp[a];
			s.so.duration_s = dur[d];
			generate(&s);
			r = solve(&s, NULL);
			ck_assert_int_ne(r.status, HE_STATUS_OK);
			/* the motion is what to fix: too little rotation (short or small
			 * swings: checked first) or one axis, never "record longer"; at
			 * 60 deg over 24 s the rotation is plenty and the axis is the cause */
			int motion =
			    strstr(r.reason, "one axis") || strstr(r.reason, "too little rotation");
			ck_assert_msg(motion && !strstr(r.reason, "record longer"),
			              "one axis, %.0f deg, %.0f s: %s", amp[a], dur[d], r.reason);
			ck_assert_msg(amp[a] < 60 || dur[d] < 20 || strstr(r.reason, "one axis"),
			              "one axis, %.0f deg, %.0f s: %s", amp[a], dur[d], r.reason);
			free_streams(&s);
		}
	}
	he_solve_options o;
	he_solve_options_init(&o);
	o.time_offset_auto = 0;
	o.time_offset_s = 0.12; /* the truth is 0.1 */
	make_streams(&s, 1, 43, 0.1);
	generate(&s);
	r = solve(&s, &o);
	ck_assert_int_ne(r.status, HE_STATUS_OK);
	ck_assert_msg(strstr(r.reason, "time offset given (0.120 s)") != NULL, "offset: %s",
	              r.reason);
	free_streams(&s);
	make_streams(&s, 1, 43, 0.1);
	generate(&s);
	for (size_t k = 0; k < s.ne; k++) {
		s.eye[k].t += 1000; /* a clock 1000 s off */
	}
	r = solve(&s, NULL);
	ck_assert_int_eq(r.status, HE_STATUS_FAILED);
	ck_assert_msg(strstr(r.reason, "do not overlap in time") != NULL, "overlap: %s", r.reason);
	free_streams(&s);
}
END_TEST

int main(void)
{
	Suite *s = suite_create("solver");
	TCase *tc = tcase_create("solver");
	tcase_set_timeout(tc, 120);
	tcase_add_test(tc, test_method_names_and_defaults);
	tcase_add_test(tc, test_malformed_input);
	tcase_add_test(tc, test_noise_free_exact);
	tcase_add_test(tc, test_time_offset_recovered);
	tcase_add_test(tc, test_time_offset_outliers);
	tcase_add_test(tc, test_time_offset_slow_eye);
	tcase_add_test(tc, test_residual_matches_noise);
	tcase_add_test(tc, test_vq_beats_all);
	tcase_add_test(tc, test_gate);
	tcase_add_test(tc, test_bootstrap_sigma_honest);
	tcase_add_test(tc, test_solve_all);
	tcase_add_test(tc, test_cli_exit_codes);
	tcase_add_test(tc, test_gate_follows_the_noise);
	tcase_add_test(tc, test_gate_rejects_inconsistent);
	tcase_add_test(tc, test_gate_reasons);
	suite_add_tcase(s, tc);
	SRunner *sr = srunner_create(s);
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int failed = srunner_ntests_failed(sr);
	srunner_free(sr);
	return failed ? 1 : 0;
}

/*
 * cmd_solve.c: `handeye solve`: extended hand-eye calibration of two TUM
 * trajectories, exactly as INTERFACES.md says (flags, one JSON object on
 * stdout, exit status 0 ok / 1 rejected or failed / 2 bad usage or input).
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "handeye.h"
#include "tools/handeye/cmd.h"
#include "tools/handeye/report_cli.h"

#define SOLVE_JSON_BYTES (256 * 1024)
#define SOLVE_MAX_RESULTS 32
#define SOLVE_ERR_BYTES 512
#define SOLVE_MAX_PAIRS 100000 /* movements; the vq candidates are 8x this */

struct solve_args {
	const char *hand, *eye;
	int all;            /* --method all */
	const char *report; /* --report DIR, or NULL */
	he_solve_options opt;
};

struct solve_input {
	he_pose *poses;
	size_t n, dropped;
};

static void solve_usage(FILE *f)
{
	fprintf(
	    f, "usage: handeye solve --hand HAND.tum --eye EYE.tum [--method NAME|all]\n"
	       "       [--time-offset auto|SECONDS] [--scale estimate|fixed] [--select vq|all]\n"
	       "       [--scale-fixed M_PER_EYE_UNIT] [--max-pairs N] [--seed N] [--report DIR]\n"
	       "       [--gate-residual ROT_DEG[,TRANS_REL]] [--gate-noise-factor K]\n"
	       "gate: a residual over the larger of the fixed limit (default 1.5 deg, 0.25) and K\n"
	       "(default 2; 0: off) times what the streams' own noise predicts is rejected\n"
	       "methods:");
	for (const char *const *m = he_method_names(); *m; m++) {
		fprintf(f, " %s", *m);
	}
	fprintf(f, "\n");
}

/* Parses a finite double; 0 or -EINVAL. */
static int parse_double(const char *s, double *ret)
{
	char *end = NULL;
	errno = 0;
	double v = strtod(s, &end);
	if (end == s || *end || errno || !isfinite(v)) {
		return -EINVAL;
	}
	*ret = v;
	return 0;
}

/* Is name one of the solver's methods? */
static int known_method(const char *name)
{
	for (const char *const *m = he_method_names(); *m; m++) {
		if (!strcmp(*m, name)) {
			return 1;
		}
	}
	return 0;
}

/* Is flag one of solve's options (all take a value)? */
static int known_flag(const char *flag)
{
	static const char *const flags[] = {
	    "--hand",  "--eye",    "--method",        "--time-offset",
	    "--scale", "--select", "--scale-fixed",   "--max-pairs",
	    "--seed",  "--report", "--gate-residual", "--gate-noise-factor",
	    NULL,
	};
	for (const char *const *f = flags; *f; f++) {
		if (!strcmp(*f, flag)) {
			return 1;
		}
	}
	return 0;
}

/* Applies one "--flag value" pair; 0, or -EINVAL with a message printed. */
static int solve_flag(struct solve_args *a, const char *flag, const char *val)
{
	double v = 0;
	if (!strcmp(flag, "--hand")) {
		a->hand = val;
	} else if (!strcmp(flag, "--eye")) {
		a->eye = val;
	} else if (!strcmp(flag, "--report")) {
		a->report = val; /* the calibration report, report/report.h */
	} else if (!strcmp(flag, "--method")) {
		a->all = !strcmp(val, "all");
		if (!a->all && !known_method(val)) {
			fprintf(stderr, "handeye solve: unknown method '%s'\n", val);
			return -EINVAL;
		}
		a->opt.method = a->all ? NULL : val;
	} else if (!strcmp(flag, "--time-offset")) {
		a->opt.time_offset_auto = !strcmp(val, "auto");
		if (!a->opt.time_offset_auto && parse_double(val, &a->opt.time_offset_s) < 0) {
			fprintf(stderr, "handeye solve: --time-offset '%s': not auto or seconds\n",
			        val);
			return -EINVAL;
		}
	} else if (!strcmp(flag, "--scale")) {
		if (strcmp(val, "estimate") && strcmp(val, "fixed")) {
			fprintf(stderr, "handeye solve: --scale '%s': not estimate or fixed\n",
			        val);
			return -EINVAL;
		}
		a->opt.scale_estimate = !strcmp(val, "estimate");
	} else if (!strcmp(flag, "--scale-fixed")) {
		if (parse_double(val, &a->opt.scale_fixed) < 0 || !(a->opt.scale_fixed > 0)) {
			fprintf(stderr,
			        "handeye solve: --scale-fixed '%s': not a positive number\n", val);
			return -EINVAL;
		}
	} else if (!strcmp(flag, "--select")) {
		if (strcmp(val, "vq") && strcmp(val, "all")) {
			fprintf(stderr, "handeye solve: --select '%s': not vq or all\n", val);
			return -EINVAL;
		}
		a->opt.select = !strcmp(val, "vq") ? HE_SELECT_VQ : HE_SELECT_ALL;
	} else if (!strcmp(flag, "--max-pairs")) {
		if (parse_double(val, &v) < 0 || v < 2 || v > SOLVE_MAX_PAIRS || v != floor(v)) {
			fprintf(stderr,
			        "handeye solve: --max-pairs '%s': not an integer in 2..%d\n", val,
			        SOLVE_MAX_PAIRS);
			return -EINVAL;
		}
		a->opt.max_pairs = (int)v;
	} else if (!strcmp(flag, "--seed")) {
		if (parse_double(val, &v) < 0 || v < 0 || v > 4294967295.0 || v != floor(v)) {
			fprintf(stderr, "handeye solve: --seed '%s': not an integer >= 0\n", val);
			return -EINVAL;
		}
		a->opt.seed = (unsigned)v;
	} else if (!strcmp(flag, "--gate-residual")) {
		char rot[64], *comma;
		snprintf(rot, sizeof(rot), "%s", val);
		comma = strchr(rot, ',');
		if (comma) {
			*comma = '\0';
		}
		double t = a->opt.gate_max_residual_trans_rel;
		if (parse_double(rot, &v) < 0 || !(v > 0) ||
		    (comma && (parse_double(comma + 1, &t) < 0 || !(t > 0)))) {
			fprintf(
			    stderr,
			    "handeye solve: --gate-residual '%s': not ROT_DEG[,TRANS_REL] > 0\n",
			    val);
			return -EINVAL;
		}
		a->opt.gate_max_residual_rot_deg = v;
		a->opt.gate_max_residual_trans_rel = t;
	} else if (!strcmp(flag, "--gate-noise-factor")) {
		if (parse_double(val, &v) < 0 || v < 0) {
			fprintf(stderr,
			        "handeye solve: --gate-noise-factor '%s': not a number >= 0\n",
			        val);
			return -EINVAL;
		}
		a->opt.gate_residual_noise_factor = v;
	} else {
		fprintf(stderr, "handeye solve: unknown option '%s' (see --help)\n", flag);
		return -EINVAL;
	}
	return 0;
}

/* Parses the command line. 1 for --help, 0, or -EINVAL (message printed). */
static int solve_parse(int argc, char **argv, struct solve_args *a)
{
	memset(a, 0, sizeof(*a));
	he_solve_options_init(&a->opt);
	for (int i = 1; i < argc; i++) {
		if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
			return 1;
		}
		if (!known_flag(argv[i])) {
			fprintf(stderr, "handeye solve: unknown option %s (see --help)\n", argv[i]);
			return -EINVAL;
		}
		if (i + 1 >= argc) {
			fprintf(stderr, "handeye solve: %s needs a value (see --help)\n", argv[i]);
			return -EINVAL;
		}
		if (solve_flag(a, argv[i], argv[i + 1]) < 0) {
			return -EINVAL;
		}
		i++;
	}
	if (!a->hand || !a->eye) {
		fprintf(stderr, "handeye solve: --hand and --eye are required (see --help)\n");
		return -EINVAL;
	}
	return 0;
}

/* Reads one trajectory; prints the one-line error on failure. */
static int solve_read(const char *path, struct solve_input *in)
{
	char err[SOLVE_ERR_BYTES] = "";
	int rc = he_tum_read(path, &in->poses, &in->n, &in->dropped, err, sizeof(err));
	if (rc < 0) {
		fprintf(stderr, "handeye solve: %s\n", err[0] ? err : path);
	}
	return rc;
}

/* Prints the result JSON with the input summary appended; 0 or -ENOSPC. */
static int solve_print(const he_result *r, const he_result *all, size_t n_all,
                       const struct solve_input *hand, const struct solve_input *eye)
{
	char *buf = malloc(SOLVE_JSON_BYTES);
	if (!buf) {
		return -ENOMEM;
	}
	int len = he_result_to_json(r, all, n_all, buf, SOLVE_JSON_BYTES);
	if (len < 2) {
		free(buf);
		return len < 0 ? len : -EIO;
	}
	buf[len - 1] = '\0'; /* the closing brace, written again below */
	printf("%s, \"input\": {\"hand_poses\": %zu, \"hand_dropped\": %zu, \"eye_poses\": %zu, "
	       "\"eye_dropped\": %zu}}\n",
	       buf, hand->n, hand->dropped, eye->n, eye->dropped);
	free(buf);
	return 0;
}

/* Runs the solver; 0 with *ret / results filled, or -errno (message printed). */
static int solve_run(const struct solve_args *a, const struct solve_input *hand,
                     const struct solve_input *eye, he_result *ret, he_result *all, size_t *n_all)
{
	he_solver *s = he_solver_new(&a->opt);
	int rc = 0;
	if (!s) {
		fprintf(stderr, "handeye solve: invalid options\n");
		return -EINVAL;
	}
	if (a->all) {
		rc = he_solve_all(s, hand->poses, hand->n, eye->poses, eye->n, all,
		                  SOLVE_MAX_RESULTS, n_all);
		if (rc == 0 && *n_all > 0) {
			*ret = all[0];
		}
	} else {
		rc = he_solve(s, hand->poses, hand->n, eye->poses, eye->n, ret);
	}
	if (rc < 0) {
		const char *msg = he_solver_errmsg(s);
		const char *file = !strncmp(msg, "eye", 3) ? a->eye : a->hand;
		fprintf(stderr, "handeye solve: %s: %s\n", file, msg[0] ? msg : strerror(-rc));
	}
	he_solver_free(s);
	return rc;
}

HANDEYE_COMMAND(solve, "extended hand-eye calibration of two TUM trajectories")
{
	struct solve_args a;
	struct solve_input hand = {0}, eye = {0};
	he_result r, *all = NULL;
	size_t n_all = 0;
	int exit_code = HANDEYE_EXIT_USAGE;
	int rc = solve_parse(argc, argv, &a);
	if (rc > 0) {
		solve_usage(stdout);
		return HANDEYE_EXIT_OK;
	}
	if (rc < 0 || (a.report && handeye_report_check("solve", a.report) < 0)) {
		return HANDEYE_EXIT_USAGE; /* the one-line message is printed */
	}
	if (solve_read(a.hand, &hand) < 0 || solve_read(a.eye, &eye) < 0) {
		goto cleanup;
	}
	all = calloc(SOLVE_MAX_RESULTS, sizeof(*all));
	if (!all) {
		fprintf(stderr, "handeye solve: out of memory\n");
		goto cleanup;
	}
	if (solve_run(&a, &hand, &eye, &r, all, &n_all) < 0) {
		goto cleanup;
	}
	if (solve_print(&r, a.all ? all : NULL, a.all ? n_all : 0, &hand, &eye) < 0) {
		fprintf(stderr, "handeye solve: could not format the result\n");
		goto cleanup;
	}
	exit_code = r.status == HE_STATUS_OK ? HANDEYE_EXIT_OK : HANDEYE_EXIT_REJECTED;
	if (a.report) {
		he_report_input in = {.title = a.eye,
		                      .source = "handeye solve",
		                      .hand = hand.poses,
		                      .n_hand = hand.n,
		                      .eye = eye.poses,
		                      .n_eye = eye.n,
		                      .result = &r,
		                      .options = &a.opt};
		if (handeye_report_write("solve", a.report, &in) < 0) {
			exit_code = HANDEYE_EXIT_USAGE;
		}
	}
cleanup:
	he_free(hand.poses);
	he_free(eye.poses);
	free(all);
	return exit_code;
}

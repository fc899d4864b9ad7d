/*
 * handeyectl.c: talks to handeyed over LCM and prints JSON.
 *
 *   handeyectl [-c CONFIG | --url URL] [--timeout S] calibrate [--wait] [--window S]
 *   handeyectl [...] status
 *   handeyectl [...] reset
 *
 * Exit status (INTERFACES.md): 0 for an answer that is "ok" (calibrate
 * --wait: a result with status ok; calibrate: accepted; status, reset:
 * done); 1 for a rejected or failed result, a refused command, or no answer
 * in time (a JSON object saying so is still printed); 2 for bad usage or an
 * unreadable configuration (one line on stderr).
 */
#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "daemon/config.h"
#include "daemon/pub.h"

enum { EXIT_OK = 0, EXIT_FAILED = 1, EXIT_USAGE = 2 };

#define CTL_JSON_MAX 8192
#define CTL_POLL_MS 100
#define CTL_DEFAULT_TIMEOUT_S 5.0
#define CTL_WAIT_TIMEOUT_S 120.0 /* calibrate --wait: a solve takes < 15 s */

struct ctl {
	struct cfg cfg;
	const char *url;
	double timeout_s;
	int action;
	int wait;
	double window_s;
	int64_t seq;
	char sender[ST_SENDER_MAX];
	struct pub *pub;
};

static void usage(FILE *f)
{
	fprintf(f, "usage: handeyectl [-c CONFIG | --url URL] [--timeout S] COMMAND\n"
	           "  calibrate [--wait] [--window S]  calibrate now (--wait: print the result)\n"
	           "  status                           print the daemon's status\n"
	           "  reset                            forget the current calibration\n");
}

/* Parses a positive number of seconds; -1 if it is not one. */
static double ctl_seconds(const char *s)
{
	char *end;
	double v = strtod(s, &end);
	return (end == s || *end || !isfinite(v) || v <= 0) ? -1.0 : v;
}

/* Parses the command and its options after the global ones. */
static int ctl_parse_command(struct ctl *c, int argc, char **argv)
{
	if (optind >= argc) {
		return -1;
	}
	const char *cmd = argv[optind++];
	if (!strcmp(cmd, "status") || !strcmp(cmd, "reset")) {
		c->action =
		    !strcmp(cmd, "status") ? HANDEYE_COMMAND_T_STATUS : HANDEYE_COMMAND_T_RESET;
		return optind == argc ? 0 : -1;
	}
	if (strcmp(cmd, "calibrate")) {
		return -1;
	}
	c->action = HANDEYE_COMMAND_T_CALIBRATE;
	for (; optind < argc; optind++) {
		if (!strcmp(argv[optind], "--wait")) {
			c->wait = 1;
		} else if (!strcmp(argv[optind], "--window") && optind + 1 < argc) {
			c->window_s = ctl_seconds(argv[++optind]);
			if (c->window_s < 0) {
				return -1;
			}
		} else {
			return -1;
		}
	}
	return 0;
}

/* Global options, the configuration, the command. 0 or an exit code. */
static int ctl_args(struct ctl *c, int argc, char **argv)
{
	static const struct option opts[] = {
	    {"config", required_argument, NULL, 'c'},
	    {"url", required_argument, NULL, 'u'},
	    {"timeout", required_argument, NULL, 't'},
	    {"help", no_argument, NULL, 'h'},
	    {NULL, 0, NULL, 0},
	};
	char err[1024];
	int o;
	cfg_defaults(&c->cfg);
	c->timeout_s = -1;
	while ((o = getopt_long(argc, argv, "+c:u:t:h", opts, NULL)) != -1) {
		if (o == 'c' && cfg_load(optarg, &c->cfg, err, sizeof(err)) < 0) {
			fprintf(stderr, "handeyectl: %s\n", err);
			return EXIT_USAGE;
		} else if (o == 'u') {
			c->url = optarg;
		} else if (o == 't') {
			c->timeout_s = ctl_seconds(optarg);
			if (c->timeout_s < 0) {
				fprintf(
				    stderr,
				    "handeyectl: --timeout needs a positive number of seconds\n");
				return EXIT_USAGE;
			}
		} else if (o == 'h') {
			usage(stdout);
			exit(EXIT_OK);
		} else if (o != 'c') {
			usage(stderr);
			return EXIT_USAGE;
		}
	}
	if (ctl_parse_command(c, argc, argv) < 0) {
		usage(stderr);
		return EXIT_USAGE;
	}
	if (!c->url) {
		c->url = c->cfg.lcm_url;
	}
	if (c->timeout_s < 0) {
		c->timeout_s = c->wait ? CTL_WAIT_TIMEOUT_S : CTL_DEFAULT_TIMEOUT_S;
	}
	return 0;
}

/* Prints a result message; exit code from its status. */
static int ctl_print_result(const handeye_result_t *m)
{
	char buf[CTL_JSON_MAX];
	if (pub_result_json(m, buf, sizeof(buf)) < 0) {
		fprintf(stderr, "handeyectl: result too large to print\n");
		return EXIT_FAILED;
	}
	printf("%s\n", buf);
	return !strcmp(m->status, "ok") ? EXIT_OK : EXIT_FAILED;
}

/* Prints a status message; exit code from its outcome. */
static int ctl_print_status(const handeye_status_t *m)
{
	char buf[CTL_JSON_MAX];
	if (pub_status_json(m, buf, sizeof(buf)) < 0) {
		fprintf(stderr, "handeyectl: status too large to print\n");
		return EXIT_FAILED;
	}
	printf("%s\n", buf);
	return strncmp(m->command_outcome, "refused", 7) ? EXIT_OK : EXIT_FAILED;
}

/* 1 if a message answers our command. */
static int ctl_ours(const struct ctl *c, int64_t seq, const char *sender)
{
	return seq == c->seq && sender && !strcmp(sender, c->sender);
}

/* Looks at what arrived; an exit code once the answer is there, else -1. */
static int ctl_check(struct ctl *c)
{
	handeye_result_t *r;
	handeye_status_t *s;
	if (pub_take_result(c->pub, &r) && ctl_ours(c, r->command_seq, r->command_sender)) {
		return ctl_print_result(r);
	}
	if (!pub_take_status(c->pub, &s)) {
		return -1;
	}
	if (c->action != HANDEYE_COMMAND_T_CALIBRATE &&
	    ctl_ours(c, s->command_seq, s->command_sender)) {
		return ctl_print_status(s);
	}
	if (c->action == HANDEYE_COMMAND_T_CALIBRATE && !c->wait &&
	    ctl_ours(c, s->last_accepted_seq, s->last_accepted_sender)) {
		printf("{\"accepted\": true, \"command_seq\": %lld, \"state\": \"%s\"}\n",
		       (long long)c->seq, s->state);
		return EXIT_OK;
	}
	return -1;
}

/* Sends the command and waits for its answer. */
static int ctl_run(struct ctl *c)
{
	char err[512];
	struct pub_channels ch = {
	    .command = c->cfg.command_channel,
	    .result = c->cfg.result_channel,
	    .status = c->cfg.status_channel,
	};
	if (pub_open(c->url, &ch, 1, &c->pub, err, sizeof(err)) < 0) {
		fprintf(stderr, "handeyectl: %s\n", err);
		return EXIT_USAGE;
	}
	handeye_command_t m = {
	    .utime = pub_utime_now(),
	    .seq = c->seq,
	    .sender = c->sender,
	    .action = (int8_t)c->action,
	    .window_s = c->window_s,
	};
	if (pub_command(c->pub, &m) < 0) {
		fprintf(stderr, "handeyectl: cannot publish on %s\n", ch.command);
		return EXIT_FAILED;
	}
	int64_t deadline = pub_mono_ns() + (int64_t)(c->timeout_s * 1e9);
	while (pub_mono_ns() < deadline) {
		if (pub_handle(c->pub, CTL_POLL_MS) < 0) {
			fprintf(stderr, "handeyectl: LCM receive failed\n");
			return EXIT_FAILED;
		}
		int rc = ctl_check(c);
		if (rc >= 0) {
			return rc;
		}
	}
	printf(
	    "{\"status\": \"failed\", \"reason\": \"no answer from handeyed on %s within %.0f s\", "
	    "\"command_seq\": %lld}\n",
	    c->url, c->timeout_s, (long long)c->seq);
	return EXIT_FAILED;
}

int main(int argc, char **argv)
{
	struct ctl c;
	memset(&c, 0, sizeof(c));
	int rc = ctl_args(&c, argc, argv);
	if (rc) {
		return rc;
	}
	/* unique per invocation: microseconds of the epoch, sender names the process */
	c.seq = pub_utime_now();
	snprintf(c.sender, sizeof(c.sender), "handeyectl:%ld", (long)getpid());
	rc = ctl_run(&c);
	pub_close(c.pub);
	return rc;
}

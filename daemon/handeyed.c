/*
 * handeyed.c: the calibration daemon's main(): arguments, then hed_new /
 * hed_run / hed_free (daemon/hed.h). Runs in the foreground (systemd
 * Type=notify); logs to stderr (journald reads the <N> priority prefixes).
 */
#include <errno.h>
#include <getopt.h>
#include <stdio.h>
#include <string.h>

#include "daemon/config.h"
#include "daemon/hed.h"
#include "handeye.h"

#ifndef HANDEYED_CONF
#define HANDEYED_CONF "/etc/handeyed/handeyed.conf"
#endif

enum { EXIT_OK = 0, EXIT_FAILED = 1, EXIT_USAGE = 2 };

static void usage(FILE *f)
{
	fprintf(f, "usage: handeyed [-c CONFIG] [--check]\n"
	           "  -c, --config FILE  configuration (default " HANDEYED_CONF ")\n"
	           "      --check        read the configuration, report, and exit\n"
	           "Signals: SIGTERM/SIGINT stop, SIGHUP reloads the configuration.\n");
}

int main(int argc, char **argv)
{
	static const struct option opts[] = {
	    {"config", required_argument, NULL, 'c'},
	    {"check", no_argument, NULL, 'k'},
	    {"help", no_argument, NULL, 'h'},
	    {NULL, 0, NULL, 0},
	};
	const char *conf = HANDEYED_CONF;
	int check = 0, c;
	char err[1024];

	he_init_logging(argv[0]); /* Ceres' warnings: the solver reports them as reasons */

	while ((c = getopt_long(argc, argv, "c:h", opts, NULL)) != -1) {
		switch (c) {
		case 'c':
			conf = optarg;
			break;
		case 'k':
			check = 1;
			break;
		case 'h':
			usage(stdout);
			return EXIT_OK;
		default:
			usage(stderr);
			return EXIT_USAGE;
		}
	}
	if (optind != argc) {
		usage(stderr);
		return EXIT_USAGE;
	}
	if (check) {
		struct cfg cfg;
		if (cfg_load(conf, &cfg, err, sizeof(err)) < 0) {
			fprintf(stderr, "handeyed: %s\n", err);
			return EXIT_USAGE;
		}
		printf("%s: ok\n", conf);
		return EXIT_OK;
	}
	struct hed *h = NULL;
	int rc = hed_new(conf, &h, err, sizeof(err));
	if (rc < 0) {
		fprintf(stderr, "handeyed: %s\n", err);
		return rc == -EBUSY ? EXIT_FAILED : EXIT_USAGE; /* EBUSY: another one runs */
	}
	rc = hed_run(h);
	hed_free(h);
	return rc < 0 ? EXIT_FAILED : EXIT_OK;
}

/*
 * report_cli.c: the --report DIR option's writes and messages (report_cli.h).
 */
#include <stdio.h>

#include "tools/handeye/report_cli.h"

#define REPORT_ERR_BYTES 512

int handeye_report_check(const char *cmd, const char *dir)
{
	char err[REPORT_ERR_BYTES] = "";
	int rc = he_report_check_dir(dir, err, sizeof(err));
	if (rc < 0) {
		fprintf(stderr, "handeye %s: report: %s\n", cmd, err);
	}
	return rc;
}

int handeye_report_write(const char *cmd, const char *dir, const he_report_input *in)
{
	char err[REPORT_ERR_BYTES] = "";
	int rc = he_report_write(dir, in, err, sizeof(err));
	if (rc < 0) {
		fprintf(stderr, "handeye %s: report: %s\n", cmd, err);
		return rc;
	}
	fprintf(stderr, "handeye %s: report written to %s/index.html\n", cmd, dir);
	return 0;
}

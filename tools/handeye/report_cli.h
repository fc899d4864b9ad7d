/*
 * report_cli.h: the --report DIR option of `handeye calibrate` and
 * `handeye solve` (report/report.h), with the tool's messages.
 */
#ifndef HANDEYE_REPORT_CLI_H
#define HANDEYE_REPORT_CLI_H

#include "report/report.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Before the work: can a report be written to dir? 0, or -errno with
 * "handeye CMD: report: why" on stderr. */
int handeye_report_check(const char *cmd, const char *dir);

/* Writes the report; "handeye CMD: report written to DIR/index.html" or the
 * error on stderr. 0 or -errno. */
int handeye_report_write(const char *cmd, const char *dir, const he_report_input *in);

#ifdef __cplusplus
}
#endif

#endif

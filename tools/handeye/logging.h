/*
 * logging.h: the offline tool's set-up of the libraries' logging
 * (tools/handeye/logging.cc).
 */
#ifndef HANDEYE_LOGGING_H
#define HANDEYE_LOGGING_H

#ifdef __cplusplus
extern "C" {
#endif

/* Initialises glog with nothing below FATAL shown (HANDEYE_GLOG=1: glog's defaults). */
void handeye_init_logging(const char *argv0);

#ifdef __cplusplus
}
#endif

#endif

/*
 * hed.h: the daemon proper (prefix hed_): one poll loop over the camera,
 * the tracker, LCM, the foot switch, libusb's hotplug descriptors, the
 * worker's eventfd, a signalfd and a status timerfd; the rings; "calibrate
 * now"; publication, persistence and sd_notify. handeyed's main() is only
 * argument parsing around hed_new/hed_run/hed_free, so tests and benchmarks
 * can run the same code.
 *
 * Conventions: 0 or a negative errno; ret_* untouched on failure.
 */
#ifndef HE_DAEMON_HED_H
#define HE_DAEMON_HED_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

struct hed;

/*
 * Reads the configuration at config_path, opens every device, LCM and the
 * state directory, reloads the persisted calibration, allocates every ring.
 * Returns 0 and *ret, or a negative errno with a one-line reason in err
 * (naming the file and line for a bad configuration).
 */
int hed_new(const char *config_path, struct hed **ret, char *err, size_t errlen);

/*
 * Runs the poll loop until SIGTERM or SIGINT (clean stop: returns 0) or a
 * fatal error (negative errno). SIGHUP reloads the configuration. The
 * signals are blocked in the calling thread by hed_new and read from a
 * signalfd here.
 */
int hed_run(struct hed *h);

/* Closes everything (NULL is fine). */
void hed_free(struct hed *h);

#ifdef __cplusplus
}
#endif

#endif

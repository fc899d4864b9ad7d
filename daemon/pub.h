/*
 * pub.h: handeyed's LCM side (prefix pub_): publishes handeye.result_t and
 * handeye.status_t, receives handeye.command_t on the configured command
 * channel only, and turns the messages into JSON for handeyectl.
 *
 * Every received message is checked by wire.h before it is decoded (one
 * that is not exactly a well-formed message of its type is counted in
 * pub_bad() and dropped), every message pending is handled on each
 * pub_handle() (up to PUB_DRAIN_MAX), and commands are queued (at most PUB_QUEUE; more are counted
 * and dropped); the caller takes them with pub_next_command() after pub_handle(), outside LCM's
 * handler. Every message published is far below 64 kB (strings are bounded), so LCM never fragments
 * it (see the README's threat model).
 *
 * Conventions: 0 or a negative errno; ret_* untouched on failure.
 */
#ifndef HE_DAEMON_PUB_H
#define HE_DAEMON_PUB_H

#include <stddef.h>
#include <stdint.h>

#include "handeye_command_t.h"
#include "handeye_result_t.h"
#include "handeye_status_t.h"
#include "daemon/state.h"

#ifdef __cplusplus
extern "C" {
#endif

#define PUB_QUEUE 16          /* commands queued between two pub_handle() drains */
#define PUB_LCM_QUEUE 4096    /* messages LCM may hold for our subscription (its default: 30) */
#define PUB_DRAIN_MAX 8192    /* messages handled by one pub_handle() at most */
#define PUB_MAX_MESSAGE 65000 /* LCM udpm sends larger messages as fragments */

/* A received command, copied out of LCM's buffer. */
struct pub_command {
	int64_t rx_mono_ns; /* CLOCK_MONOTONIC when it was handled */
	int64_t utime;
	int64_t seq;
	int action;
	double window_s;
	char sender[ST_SENDER_MAX]; /* as sent: <= 63 bytes, checked by wire.h (not escaped) */
};

struct pub;

/* Which channel a pub subscribes to and publishes on. */
struct pub_channels {
	const char *command; /* received (daemon) */
	const char *result;
	const char *status;
};

/*
 * Opens LCM at url and subscribes to ch->command (daemon side; with
 * subscribe_results the client side: subscribes to result and status
 * instead). NULL url: LCM's default. err gets a reason on failure.
 */
int pub_open(const char *url, const struct pub_channels *ch, int subscribe_results,
             struct pub **ret, char *err, size_t errlen);

/* LCM's descriptor for the poll loop (readable: call pub_handle()). */
int pub_fd(const struct pub *p);

/*
 * Handles every message ready (at most PUB_DRAIN_MAX), waiting up to
 * timeout_ms for the first one (0: not at all). Returns how many were
 * handled, or -EIO.
 */
int pub_handle(struct pub *p, int timeout_ms);

/* Takes the oldest queued command: 1 and *ret, 0 if none. */
int pub_next_command(struct pub *p, struct pub_command *ret);

/* Client side: the last result and status received since the last call (1 if new). */
int pub_take_result(struct pub *p, handeye_result_t **ret);
int pub_take_status(struct pub *p, handeye_status_t **ret);

/* Messages that did not decode, and commands dropped because the queue was full. */
uint64_t pub_bad(const struct pub *p);
uint64_t pub_overflow(const struct pub *p);

/* Publishes on the result / status / command channel. */
int pub_result(struct pub *p, const handeye_result_t *m);
int pub_status(struct pub *p, const handeye_status_t *m);
int pub_command(struct pub *p, const handeye_command_t *m);

/* Frees a pub (NULL is fine). */
void pub_close(struct pub *p);

/*
 * Fills m from c (NULL: an empty result with status and reason given).
 * Strings point into c or the arguments: they must outlive m.
 */
void pub_fill_result(handeye_result_t *m, const struct st_calib *c, const char *kind,
                     const char *status, const char *reason, int64_t command_seq,
                     const char *command_sender);

/* The JSON of a result message (INTERFACES.md fields and the extras); length or -ENOSPC. */
int pub_result_json(const handeye_result_t *m, char *buf, size_t len);

/* The JSON of a status message; length or -ENOSPC. */
int pub_status_json(const handeye_status_t *m, char *buf, size_t len);

/* CLOCK_REALTIME and CLOCK_MONOTONIC now, in microseconds and nanoseconds. */
int64_t pub_utime_now(void);
int64_t pub_mono_ns(void);

#ifdef __cplusplus
}
#endif

#endif

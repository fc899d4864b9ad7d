/*
 * state.h: handeyed's state machine, without I/O (prefix st_).
 *
 * Commands: validated (action, sequence number, sender, window), refused
 * when over the token-bucket rate or while a calibration is solving (one at
 * a time), and duplicates are ignored so that each command is answered
 * exactly once within the daemon's lifetime: a sender's seq must increase
 * (handeyectl uses CLOCK_REALTIME in microseconds), and a command whose seq is
 * not above the largest one already answered for its sender is a duplicate.
 * ST_SENDERS senders are remembered; past that the least recently answered
 * is forgotten and a sender not remembered must exceed the largest seq of the
 * forgotten ones that share its hash bucket (one of 1024; st_seen_before()).
 *
 * Calibrations: one current valid calibration at most. A new valid result
 * replaces it only if it is not worse (st_score(): the larger of the two
 * uncertainty ratios sigma_rot/limit and sigma_trans/limit of the quality
 * gate; smaller is better) or if the current one is gone or invalidated
 * (camera head re-mounted, reset). Otherwise the current one is kept and the
 * caller is told, so that the replacement is never silent.
 *
 * Times are CLOCK_MONOTONIC nanoseconds passed in by the caller.
 */
#ifndef HE_DAEMON_STATE_H
#define HE_DAEMON_STATE_H

#include <stddef.h>
#include <stdint.h>

#include "solver/handeye.h"

#ifdef __cplusplus
extern "C" {
#endif

#define ST_SENDER_MAX 64 /* bytes of a command's sender name, with NUL */
#define ST_NOTE_MAX 256
#define ST_SENDERS 4096 /* senders whose largest answered seq is remembered */

/* Command actions (the constants of handeye.command_t). */
enum st_action {
	ST_CALIBRATE = 1,
	ST_STATUS = 2,
	ST_RESET = 3,
};

/* What to do with a command. */
enum st_verdict {
	ST_ACCEPT = 0, /* carry it out and answer */
	ST_REFUSE = 1, /* answer with the reason */
	ST_IGNORE = 2, /* a duplicate of one already answered: do not answer again */
};

/* What became of a result offered with st_offer(). */
enum st_offer_outcome {
	ST_ADOPTED = 0,     /* it is now the current calibration (persist it) */
	ST_KEPT_BETTER = 1, /* valid, but the current one is better and stays */
	ST_NOT_VALID = 2,   /* rejected or failed: the current one stays */
};

/* A calibration with where it came from (what is persisted and published). */
struct st_calib {
	he_result r;               /* the solver's result; r.time_offset_s is in the
	                              devices' clocks (see time_offset_host_s) */
	double time_offset_host_s; /* the offset as estimated on the host clock */
	int64_t utime;             /* CLOCK_REALTIME when made, microseconds */
	int64_t command_seq;       /* the command it answered (0: foot switch) */
	char command_sender[ST_SENDER_MAX];
	double camera_ts_first, camera_ts_last;   /* window, camera clock, s */
	double tracker_ts_first, tracker_ts_last; /* window, tracker clock, s */
	int64_t mono_first_ns, mono_last_ns;      /* window, CLOCK_MONOTONIC */
	int frames_used, frames_registered, poses_used;
	int head_known; /* the camera head's USB position is known */
	uint8_t head_bus, head_address;
};

struct st_config {
	double command_rate;  /* tokens per second */
	double command_burst; /* bucket depth */
	double window_s;      /* default window */
	double min_window_s, max_window_s;
	double sigma_rot_limit_deg; /* the quality gate's limits, for st_score() */
	double sigma_trans_limit_mm;
};

struct st;

/* Makes a state machine (NULL on ENOMEM). No calibration, idle. */
struct st *st_new(const struct st_config *cfg);

/* Frees it (NULL is fine). */
void st_free(struct st *s);

/* Replaces the limits (SIGHUP); keeps the calibration and the solve in flight. */
void st_reconfigure(struct st *s, const struct st_config *cfg);

/*
 * Judges a command received at now_ns. ST_ACCEPT: for ST_CALIBRATE
 * *ret_window_s is the window to use (window_s or the default) and the
 * caller then calls st_solve_begin(). ST_REFUSE: reason says why
 * ("a calibration is already running (command 12)", "rate limited", ...).
 * ST_IGNORE: a duplicate. ret_window_s may be NULL for other actions.
 */
enum st_verdict st_command(struct st *s, int action, int64_t seq, const char *sender,
                           double window_s, int64_t now_ns, double *ret_window_s, char *reason,
                           size_t reason_len);

/* Commands counted as bad so far (invalid, rate-limited, duplicate). */
uint64_t st_commands_bad(const struct st *s);

/* A calibration for command seq (0: foot switch) starts solving. */
void st_solve_begin(struct st *s, int64_t seq, const char *sender);

/* The seq of the calibration solving, or -1 if none (0 is the foot switch). */
int64_t st_solving(const struct st *s);

/* The last calibrate command accepted: its seq (0 if none) and sender. */
int64_t st_last_accepted(const struct st *s, const char **ret_sender);

/*
 * Ends the solve with its result c. Decides per the rule above; note gets a
 * sentence for the published result (why it was kept, or ""). Clears solving.
 */
enum st_offer_outcome st_offer(struct st *s, const struct st_calib *c, char *note, size_t note_len);

/* Installs a calibration reloaded from disk as the current one (if valid). */
void st_restore(struct st *s, const struct st_calib *c);

/* Marks the current calibration invalid, with why (camera head re-mounted). */
void st_invalidate(struct st *s, const char *why);

/* Forgets the current calibration (command RESET). */
void st_reset(struct st *s);

/* The current valid calibration, or NULL. */
const struct st_calib *st_current(const struct st *s);

/* Why there is no valid calibration ("" if there is one). */
const char *st_note(const struct st *s);

/* The uncertainty score of c against the limits (smaller is better; inf if unusable). */
double st_score(const struct st *s, const struct st_calib *c);

#ifdef __cplusplus
}
#endif

#endif

/*
 * state.c: command validation, rate limit, one solve at a time, and the
 * "never silently replace a better calibration" rule (state.h).
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "daemon/state.h"

#define NS_PER_S 1e9
#define ST_FORGOTTEN 1024 /* buckets of the forgotten senders' floors */

/* A sender heard from, with the largest seq answered (st_seen_before). */
struct st_seen {
	uint64_t hash; /* FNV-1a of name, compared first */
	uint64_t used; /* st.clock when last answered: the least recent is forgotten first */
	int64_t max_seq;
	char name[ST_SENDER_MAX];
};

struct st {
	struct st_config cfg;
	double tokens;     /* token bucket */
	int64_t tokens_ns; /* when tokens was last brought up to date */
	int bucket_started;
	struct st_seen *senders; /* ST_SENDERS */
	unsigned n_senders;
	uint64_t clock;
	int64_t forgotten[ST_FORGOTTEN]; /* by hash: largest max_seq of a sender forgotten */
	uint64_t bad;
	int64_t solving_seq; /* -1: idle */
	int64_t accepted_seq;
	char accepted_sender[ST_SENDER_MAX];
	int have; /* cur holds a valid calibration */
	struct st_calib cur;
	char note[ST_NOTE_MAX];
};

struct st *st_new(const struct st_config *cfg)
{
	struct st *s = calloc(1, sizeof(*s));
	if (!s) {
		return NULL;
	}
	s->senders = calloc(ST_SENDERS, sizeof(*s->senders));
	if (!s->senders) {
		free(s);
		return NULL;
	}
	for (unsigned i = 0; i < ST_FORGOTTEN; i++) {
		s->forgotten[i] = INT64_MIN;
	}
	s->cfg = *cfg;
	s->tokens = cfg->command_burst;
	s->solving_seq = -1;
	snprintf(s->note, sizeof(s->note), "no calibration yet");
	return s;
}

void st_free(struct st *s)
{
	if (s) {
		free(s->senders);
	}
	free(s);
}

void st_reconfigure(struct st *s, const struct st_config *cfg)
{
	s->cfg = *cfg;
	if (s->tokens > cfg->command_burst) {
		s->tokens = cfg->command_burst;
	}
}

/* FNV-1a over the sender name. */
static uint64_t st_hash(const char *str)
{
	uint64_t h = 1469598103934665603ULL;
	for (; *str; str++) {
		h = (h ^ (unsigned char)*str) * 1099511628211ULL;
	}
	return h;
}

/*
 * 1 if (sender, seq) is a duplicate: seq is not above the largest seq already
 * answered for sender (or, for a sender not remembered, not above the largest
 * of the forgotten senders whose hash falls in its bucket). Else remembers seq
 * as answered and returns 0. Up to ST_SENDERS senders are remembered; when the
 * table is full the one answered least recently is forgotten, and its largest
 * seq raises its bucket's floor, so that nothing is ever answered twice.
 */
static int st_seen_before(struct st *s, int64_t seq, const char *sender)
{
	uint64_t h = st_hash(sender);
	struct st_seen *e = NULL;
	for (unsigned i = 0; i < s->n_senders; i++) {
		if (s->senders[i].hash == h && !strcmp(s->senders[i].name, sender)) {
			e = &s->senders[i];
			break;
		}
	}
	int64_t *floor = &s->forgotten[h % ST_FORGOTTEN];
	if (e ? seq <= e->max_seq : seq <= *floor) {
		return 1;
	}
	if (!e && s->n_senders < ST_SENDERS) {
		e = &s->senders[s->n_senders++];
	} else if (!e) {
		e = &s->senders[0];
		for (unsigned i = 1; i < s->n_senders; i++) {
			e = s->senders[i].used < e->used ? &s->senders[i] : e;
		}
		int64_t *f = &s->forgotten[e->hash % ST_FORGOTTEN];
		*f = e->max_seq > *f ? e->max_seq : *f;
	}
	if (e->hash != h || strcmp(e->name, sender)) {
		e->hash = h;
		snprintf(e->name, sizeof(e->name), "%s", sender);
	}
	e->max_seq = seq;
	e->used = ++s->clock;
	return 0;
}

/* Takes one token if there is one (refilled at command_rate). */
static int st_take_token(struct st *s, int64_t now_ns)
{
	if (!s->bucket_started) {
		s->bucket_started = 1;
		s->tokens_ns = now_ns;
	}
	if (now_ns > s->tokens_ns) {
		s->tokens += (double)(now_ns - s->tokens_ns) / NS_PER_S * s->cfg.command_rate;
		s->tokens_ns = now_ns;
	}
	if (s->tokens > s->cfg.command_burst) {
		s->tokens = s->cfg.command_burst;
	}
	if (s->tokens < 1.0) {
		return 0;
	}
	s->tokens -= 1.0;
	return 1;
}

/* 1 if every byte of sender is printable ASCII and it fits. */
static int st_sender_ok(const char *sender)
{
	size_t n = 0;
	if (!sender) {
		return 0;
	}
	for (; sender[n]; n++) {
		if (n >= ST_SENDER_MAX - 1 || sender[n] < 0x20 || sender[n] > 0x7e) {
			return 0;
		}
	}
	return 1;
}

/* Validates fields; 0 or writes the reason and returns -1. */
static int st_validate(const struct st *s, int action, int64_t seq, const char *sender,
                       double window_s, char *reason, size_t len)
{
	if (action != ST_CALIBRATE && action != ST_STATUS && action != ST_RESET) {
		snprintf(reason, len, "unknown action %d", action);
		return -1;
	}
	if (seq <= 0) {
		snprintf(reason, len, "sequence number must be positive");
		return -1;
	}
	if (!st_sender_ok(sender)) {
		snprintf(reason, len, "sender must be printable ASCII of at most %d bytes",
		         ST_SENDER_MAX - 1);
		return -1;
	}
	if (action == ST_CALIBRATE && window_s != 0.0 &&
	    (!isfinite(window_s) || window_s < s->cfg.min_window_s ||
	     window_s > s->cfg.max_window_s)) {
		snprintf(reason, len, "window must be between %.1f and %.1f s (or 0 for %.1f s)",
		         s->cfg.min_window_s, s->cfg.max_window_s, s->cfg.window_s);
		return -1;
	}
	return 0;
}

enum st_verdict st_command(struct st *s, int action, int64_t seq, const char *sender,
                           double window_s, int64_t now_ns, double *ret_window_s, char *reason,
                           size_t reason_len)
{
	reason[0] = '\0';
	if (sender && st_seen_before(s, seq, sender)) {
		s->bad++;
		return ST_IGNORE;
	}
	if (!st_take_token(s, now_ns)) {
		s->bad++;
		snprintf(reason, reason_len, "rate limited: at most %.3g commands/s",
		         s->cfg.command_rate);
		return ST_REFUSE;
	}
	if (st_validate(s, action, seq, sender, window_s, reason, reason_len) < 0) {
		s->bad++;
		return ST_REFUSE;
	}
	if (action == ST_CALIBRATE && s->solving_seq >= 0) {
		snprintf(reason, reason_len,
		         "a calibration is already running (command %lld): wait for its result",
		         (long long)s->solving_seq);
		return ST_REFUSE;
	}
	if (action == ST_CALIBRATE && ret_window_s) {
		*ret_window_s = window_s != 0.0 ? window_s : s->cfg.window_s;
	}
	return ST_ACCEPT;
}

uint64_t st_commands_bad(const struct st *s)
{
	return s->bad;
}

void st_solve_begin(struct st *s, int64_t seq, const char *sender)
{
	s->solving_seq = seq;
	s->accepted_seq = seq;
	snprintf(s->accepted_sender, sizeof(s->accepted_sender), "%s", sender ? sender : "");
}

int64_t st_solving(const struct st *s)
{
	return s->solving_seq;
}

int64_t st_last_accepted(const struct st *s, const char **ret_sender)
{
	if (ret_sender) {
		*ret_sender = s->accepted_sender;
	}
	return s->accepted_seq;
}

double st_score(const struct st *s, const struct st_calib *c)
{
	double lr = s->cfg.sigma_rot_limit_deg > 0 ? s->cfg.sigma_rot_limit_deg : 1.0;
	double lt = s->cfg.sigma_trans_limit_mm > 0 ? s->cfg.sigma_trans_limit_mm : 1.0;
	double a = c->r.sigma_rot_deg / lr;
	double b = c->r.sigma_trans_mm / lt;

	if (!isfinite(a) || !isfinite(b) || a < 0 || b < 0) {
		return INFINITY;
	}
	return a > b ? a : b;
}

enum st_offer_outcome st_offer(struct st *s, const struct st_calib *c, char *note, size_t note_len)
{
	s->solving_seq = -1;
	note[0] = '\0';
	if (c->r.status != HE_STATUS_OK) {
		return ST_NOT_VALID;
	}
	if (s->have) {
		double sn = st_score(s, c), sc = st_score(s, &s->cur);
		if (sn > sc) {
			snprintf(
			    note, note_len,
			    "kept the current calibration (sigma %.3f deg, %.2f mm), which is "
			    "better than this one (sigma %.3f deg, %.2f mm); reset to discard it",
			    s->cur.r.sigma_rot_deg, s->cur.r.sigma_trans_mm, c->r.sigma_rot_deg,
			    c->r.sigma_trans_mm);
			return ST_KEPT_BETTER;
		}
	}
	s->cur = *c;
	s->have = 1;
	s->note[0] = '\0';
	return ST_ADOPTED;
}

void st_restore(struct st *s, const struct st_calib *c)
{
	if (c->r.status != HE_STATUS_OK) {
		return;
	}
	s->cur = *c;
	s->have = 1;
	s->note[0] = '\0';
}

void st_invalidate(struct st *s, const char *why)
{
	if (!s->have) {
		return;
	}
	s->have = 0;
	snprintf(s->note, sizeof(s->note), "%s", why);
}

void st_reset(struct st *s)
{
	s->have = 0;
	snprintf(s->note, sizeof(s->note), "calibration reset by command");
}

const struct st_calib *st_current(const struct st *s)
{
	return s->have ? &s->cur : NULL;
}

const char *st_note(const struct st *s)
{
	return s->note;
}

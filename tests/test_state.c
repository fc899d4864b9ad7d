/*
 * test_state.c: the daemon's state machine (daemon/state.h): command
 * validation, the token-bucket rate limit, duplicates answered once, one
 * calibration at a time, and the rule that a new result never silently
 * replaces a better valid one (adopted / kept / not valid), invalidation
 * (camera head re-mount) and reset.
 */
#include <check.h>
#include <math.h>
#include <stdlib.h>
#include <stdio.h>
#include <string.h>

#include "daemon/state.h"

#define NS 1000000000LL
#define REASON 256

static struct st_config test_cfg(void)
{
	struct st_config c = {
	    .command_rate = 2.0,
	    .command_burst = 3.0,
	    .window_s = 20.0,
	    .min_window_s = 3.0,
	    .max_window_s = 30.0,
	    .sigma_rot_limit_deg = 0.5,
	    .sigma_trans_limit_mm = 5.0,
	};
	return c;
}

/* A valid calibration with the given uncertainties, made at utime. */
static struct st_calib calib(double sig_rot, double sig_mm, int64_t utime)
{
	struct st_calib c;
	memset(&c, 0, sizeof(c));
	c.r.status = HE_STATUS_OK;
	c.r.sigma_rot_deg = sig_rot;
	c.r.sigma_trans_mm = sig_mm;
	c.utime = utime;
	return c;
}

START_TEST(validation)
{
	struct st_config cfg = test_cfg();
	cfg.command_burst = 100;
	struct st *s = st_new(&cfg);
	char why[REASON];
	double w = -1;
	int64_t t = 0;
	ck_assert_int_eq(st_command(s, 9, 1, "a", 0, t, &w, why, sizeof(why)), ST_REFUSE);
	ck_assert_str_eq(why, "unknown action 9");
	ck_assert_int_eq(st_command(s, ST_CALIBRATE, 0, "z", 0, t, &w, why, sizeof(why)),
	                 ST_REFUSE);
	ck_assert_str_eq(why, "sequence number must be positive");
	ck_assert_int_eq(st_command(s, ST_CALIBRATE, 2, "bad\nname", 0, t, &w, why, sizeof(why)),
	                 ST_REFUSE);
	ck_assert_int_eq(st_command(s, ST_CALIBRATE, 3, NULL, 0, t, &w, why, sizeof(why)),
	                 ST_REFUSE);
	ck_assert_int_eq(st_command(s, ST_CALIBRATE, 4, "a", 2.0, t, &w, why, sizeof(why)),
	                 ST_REFUSE);
	ck_assert_str_eq(why, "window must be between 3.0 and 30.0 s (or 0 for 20.0 s)");
	ck_assert_int_eq(st_command(s, ST_CALIBRATE, 5, "a", NAN, t, &w, why, sizeof(why)),
	                 ST_REFUSE);
	ck_assert_int_eq(st_command(s, ST_CALIBRATE, 6, "a", 31.0, t, &w, why, sizeof(why)),
	                 ST_REFUSE);
	ck_assert(w == -1); /* untouched on refusal */
	ck_assert_uint_eq(st_commands_bad(s), 7);
	ck_assert_int_eq(st_command(s, ST_CALIBRATE, 7, "a", 0, t, &w, why, sizeof(why)),
	                 ST_ACCEPT);
	ck_assert(w == 20.0);
	ck_assert_int_eq(st_command(s, ST_CALIBRATE, 8, "a", 12.5, t, &w, why, sizeof(why)),
	                 ST_ACCEPT);
	ck_assert(w == 12.5);
	ck_assert_int_eq(st_command(s, ST_STATUS, 9, "a", 999, t, NULL, why, sizeof(why)),
	                 ST_ACCEPT);
	ck_assert_uint_eq(st_commands_bad(s), 7);
	st_free(s);
}
END_TEST

START_TEST(rate_limit)
{
	struct st_config cfg = test_cfg();
	struct st *s = st_new(&cfg);
	char why[REASON];
	int64_t t = 100 * NS, seq = 1;
	/* the burst (3) passes at once, the 4th is refused */
	for (int i = 0; i < 3; i++) {
		ck_assert_int_eq(st_command(s, ST_STATUS, seq++, "a", 0, t, NULL, why, sizeof(why)),
		                 ST_ACCEPT);
	}
	ck_assert_int_eq(st_command(s, ST_STATUS, seq++, "a", 0, t, NULL, why, sizeof(why)),
	                 ST_REFUSE);
	ck_assert_str_eq(why, "rate limited: at most 2 commands/s");
	/* 2 tokens/s: after 0.4 s not yet one token, after 0.5 s one */
	ck_assert_int_eq(
	    st_command(s, ST_STATUS, seq++, "a", 0, t + 4 * NS / 10, NULL, why, sizeof(why)),
	    ST_REFUSE);
	ck_assert_int_eq(
	    st_command(s, ST_STATUS, seq++, "a", 0, t + 5 * NS / 10, NULL, why, sizeof(why)),
	    ST_ACCEPT);
	/* a long pause refills only up to the burst */
	t += 100 * NS;
	int ok = 0;
	for (int i = 0; i < 10; i++) {
		ok +=
		    st_command(s, ST_STATUS, seq++, "a", 0, t, NULL, why, sizeof(why)) == ST_ACCEPT;
	}
	ck_assert_int_eq(ok, 3);
	/* a sustained flood of 50 commands/s over 10 s gets 2/s through (+ the burst) */
	ok = 0;
	for (int i = 0; i < 500; i++) {
		ok += st_command(s, ST_STATUS, seq++, "a", 0, t + i * NS / 50, NULL, why,
		                 sizeof(why)) == ST_ACCEPT;
	}
	ck_assert_int_ge(ok, 19);
	ck_assert_int_le(ok, 21);
	st_free(s);
}
END_TEST

START_TEST(duplicates_answered_once)
{
	struct st_config cfg = test_cfg();
	cfg.command_burst = 100;
	struct st *s = st_new(&cfg);
	char why[REASON];
	double w;
	ck_assert_int_eq(st_command(s, ST_STATUS, 42, "ctl:1", 0, 0, &w, why, sizeof(why)),
	                 ST_ACCEPT);
	ck_assert_int_eq(st_command(s, ST_STATUS, 42, "ctl:1", 0, 0, &w, why, sizeof(why)),
	                 ST_IGNORE);
	/* the same seq from another sender is another command */
	ck_assert_int_eq(st_command(s, ST_STATUS, 42, "ctl:2", 0, 0, &w, why, sizeof(why)),
	                 ST_ACCEPT);
	/* a refused command is not answered twice either */
	ck_assert_int_eq(st_command(s, ST_CALIBRATE, 43, "ctl:1", 1.0, 0, &w, why, sizeof(why)),
	                 ST_REFUSE);
	ck_assert_int_eq(st_command(s, ST_CALIBRATE, 43, "ctl:1", 1.0, 0, &w, why, sizeof(why)),
	                 ST_IGNORE);
	st_free(s);
}
END_TEST

/*
 * Never answered twice in the daemon's lifetime: not after 32 other commands
 * (the old ring forgot by then), not after many other senders pushed the
 * sender out of the table, not when a seq goes back.
 */
START_TEST(duplicates_never_answered_twice)
{
	struct st_config cfg = test_cfg();
	cfg.command_burst = 100;
	cfg.command_rate = 100;
	struct st *s = st_new(&cfg);
	char why[REASON], name[32];
	int64_t t = 0;
	ck_assert_int_eq(st_command(s, ST_STATUS, 1000, "ctl:1", 0, t, NULL, why, sizeof(why)),
	                 ST_ACCEPT);
	for (int i = 0; i < 100; i++) {
		t += NS; /* under the rate limit */
		ck_assert_int_eq(
		    st_command(s, ST_STATUS, 2000 + i, "ctl:2", 0, t, NULL, why, sizeof(why)),
		    ST_ACCEPT);
	}
	ck_assert_int_eq(st_command(s, ST_STATUS, 1000, "ctl:1", 0, t, NULL, why, sizeof(why)),
	                 ST_IGNORE);
	/* an older seq of the same sender is a repeat too */
	ck_assert_int_eq(st_command(s, ST_STATUS, 999, "ctl:1", 0, t, NULL, why, sizeof(why)),
	                 ST_IGNORE);
	ck_assert_int_eq(st_command(s, ST_STATUS, 1001, "ctl:1", 0, t, NULL, why, sizeof(why)),
	                 ST_ACCEPT);
	/* more senders than the table holds: ctl:1 is forgotten, yet its seq stays answered
	 * (a new sender whose hash shares ctl:1's bucket must exceed 1001: most do not) */
	int refused = 0;
	for (int i = 0; i < ST_SENDERS + 10; i++) {
		t += NS;
		snprintf(name, sizeof(name), "other:%d", i);
		refused +=
		    st_command(s, ST_STATUS, 500, name, 0, t, NULL, why, sizeof(why)) == ST_IGNORE;
	}
	ck_assert_int_lt(refused, 10);
	ck_assert_int_eq(st_command(s, ST_STATUS, 1001, "ctl:1", 0, t, NULL, why, sizeof(why)),
	                 ST_IGNORE);
	ck_assert_int_eq(st_command(s, ST_STATUS, 1002, "ctl:1", 0, t, NULL, why, sizeof(why)),
	                 ST_ACCEPT);
	/* a sender that is still remembered keeps its own count */
	snprintf(name, sizeof(name), "other:%d", ST_SENDERS + 9);
	ck_assert_int_eq(st_command(s, ST_STATUS, 500, name, 0, t, NULL, why, sizeof(why)),
	                 ST_IGNORE);
	ck_assert_int_eq(st_command(s, ST_STATUS, 501, name, 0, t, NULL, why, sizeof(why)),
	                 ST_ACCEPT);
	st_free(s);
}
END_TEST

START_TEST(one_calibration_at_a_time)
{
	struct st_config cfg = test_cfg();
	cfg.command_burst = 100;
	struct st *s = st_new(&cfg);
	char why[REASON], note[REASON];
	const char *sender;
	double w;
	ck_assert_int_eq(st_solving(s), -1);
	ck_assert_int_eq(st_command(s, ST_CALIBRATE, 10, "ctl:1", 0, 0, &w, why, sizeof(why)),
	                 ST_ACCEPT);
	st_solve_begin(s, 10, "ctl:1");
	ck_assert_int_eq(st_solving(s), 10);
	ck_assert_int_eq(st_last_accepted(s, &sender), 10);
	ck_assert_str_eq(sender, "ctl:1");
	ck_assert_int_eq(st_command(s, ST_CALIBRATE, 11, "ctl:2", 0, 0, &w, why, sizeof(why)),
	                 ST_REFUSE);
	ck_assert_str_eq(why, "a calibration is already running (command 10): wait for its result");
	/* status and reset still work while solving */
	ck_assert_int_eq(st_command(s, ST_STATUS, 12, "ctl:2", 0, 0, &w, why, sizeof(why)),
	                 ST_ACCEPT);
	struct st_calib c = calib(0.1, 1.0, 1);
	ck_assert_int_eq(st_offer(s, &c, note, sizeof(note)), ST_ADOPTED);
	ck_assert_int_eq(st_solving(s), -1);
	ck_assert_int_eq(st_command(s, ST_CALIBRATE, 13, "ctl:2", 0, 0, &w, why, sizeof(why)),
	                 ST_ACCEPT);
	st_free(s);
}
END_TEST

START_TEST(better_result_is_kept)
{
	struct st_config cfg = test_cfg();
	struct st *s = st_new(&cfg);
	char note[REASON];
	ck_assert_ptr_null(st_current(s));
	ck_assert_str_eq(st_note(s), "no calibration yet");
	/* a rejected result never becomes current */
	struct st_calib rej = calib(0.1, 1.0, 1);
	rej.r.status = HE_STATUS_REJECTED;
	ck_assert_int_eq(st_offer(s, &rej, note, sizeof(note)), ST_NOT_VALID);
	ck_assert_ptr_null(st_current(s));
	/* score = max(0.2/0.5, 1/5) = 0.4 */
	struct st_calib a = calib(0.2, 1.0, 100);
	ck_assert_double_eq_tol(st_score(s, &a), 0.4, 1e-12);
	ck_assert_int_eq(st_offer(s, &a, note, sizeof(note)), ST_ADOPTED);
	ck_assert_str_eq(note, "");
	ck_assert_int_eq(st_current(s)->utime, 100);
	/* worse (score max(0.1/0.5, 3/5) = 0.6): kept, and said so */
	struct st_calib b = calib(0.1, 3.0, 200);
	ck_assert_int_eq(st_offer(s, &b, note, sizeof(note)), ST_KEPT_BETTER);
	ck_assert_int_eq(st_current(s)->utime, 100);
	ck_assert_str_eq(note,
	                 "kept the current calibration (sigma 0.200 deg, 1.00 mm), which is better "
	                 "than this one (sigma 0.100 deg, 3.00 mm); reset to discard it");
	/* better (0.3): adopted */
	struct st_calib c = calib(0.15, 1.5, 300);
	ck_assert_int_eq(st_offer(s, &c, note, sizeof(note)), ST_ADOPTED);
	ck_assert_int_eq(st_current(s)->utime, 300);
	/* a failed solve keeps it */
	struct st_calib f = calib(0, 0, 400);
	f.r.status = HE_STATUS_FAILED;
	ck_assert_int_eq(st_offer(s, &f, note, sizeof(note)), ST_NOT_VALID);
	ck_assert_int_eq(st_current(s)->utime, 300);
	/* a result with a non-finite sigma can never be better */
	struct st_calib nan_sigma = calib(NAN, 0.1, 500);
	ck_assert(isinf(st_score(s, &nan_sigma)));
	ck_assert_int_eq(st_offer(s, &nan_sigma, note, sizeof(note)), ST_KEPT_BETTER);
	st_free(s);
}
END_TEST

START_TEST(invalidate_and_reset)
{
	struct st_config cfg = test_cfg();
	struct st *s = st_new(&cfg);
	char note[REASON];
	struct st_calib good = calib(0.05, 0.5, 100), worse = calib(0.3, 3.0, 200);
	st_restore(s, &good);
	ck_assert_int_eq(st_current(s)->utime, 100);
	ck_assert_str_eq(st_note(s), "");
	st_invalidate(s, "camera head re-mounted (USB 1-7): calibrate again");
	ck_assert_ptr_null(st_current(s));
	ck_assert_str_eq(st_note(s), "camera head re-mounted (USB 1-7): calibrate again");
	/* after a re-mount any valid result is adopted, even a less certain one */
	ck_assert_int_eq(st_offer(s, &worse, note, sizeof(note)), ST_ADOPTED);
	st_reset(s);
	ck_assert_ptr_null(st_current(s));
	ck_assert_str_eq(st_note(s), "calibration reset by command");
	/* restoring a non-ok record does nothing */
	struct st_calib bad = calib(0.05, 0.5, 300);
	bad.r.status = HE_STATUS_REJECTED;
	st_restore(s, &bad);
	ck_assert_ptr_null(st_current(s));
	/* reconfigure keeps what is there */
	st_restore(s, &good);
	cfg.sigma_rot_limit_deg = 1.0;
	st_reconfigure(s, &cfg);
	ck_assert_int_eq(st_current(s)->utime, 100);
	ck_assert_double_eq_tol(st_score(s, &good), 0.1, 1e-12);
	st_free(s);
	st_free(NULL);
}
END_TEST

static Suite *state_suite(void)
{
	Suite *s = suite_create("state");
	TCase *tc = tcase_create("state");
	tcase_add_test(tc, validation);
	tcase_add_test(tc, rate_limit);
	tcase_add_test(tc, duplicates_answered_once);
	tcase_add_test(tc, duplicates_never_answered_twice);
	tcase_add_test(tc, one_calibration_at_a_time);
	tcase_add_test(tc, better_result_is_kept);
	tcase_add_test(tc, invalidate_and_reset);
	suite_add_tcase(s, tc);
	return s;
}

int main(void)
{
	SRunner *sr = srunner_create(state_suite());
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int nf = srunner_ntests_failed(sr);
	srunner_free(sr);
	return nf == 0 ? EXIT_SUCCESS : EXIT_FAILURE;
}

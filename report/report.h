/*
 * report.h: the calibration report (libhereport): one self-contained HTML
 * page with inline SVG figures that shows whether a calibration can be
 * trusted and, if it was rejected or failed, why. Written by
 * `handeye calibrate --report DIR`, `handeye solve --report DIR` and
 * handeyed (the report of its last calibration under its state directory).
 *
 * Conventions (as in solver/handeye.h):
 *  - Units are metres, seconds and radians in the input; the page shows
 *    millimetres, milliseconds and degrees and says so.
 *  - Return values: 0 on success, a negative errno value on failure; a
 *    one-line message naming the path is written to err (may be NULL).
 *  - Ownership: the caller owns every input; nothing is kept after the call.
 *  - No C++ exception crosses this API; bad input is an error, never a crash.
 *  - Thread-safe: the function keeps no state.
 *
 * The page needs no network and no script: it opens offline in any browser.
 * Design and the figures' definitions: docs/report.md.
 */
#ifndef HE_REPORT_H
#define HE_REPORT_H

#include <stddef.h>

#include "handeye.h"

#ifdef __cplusplus
extern "C" {
#endif

/* What a report is made of. Zero-initialise, then fill what you have. */
typedef struct he_report_input {
	const char *title;  /* shown at the top, e.g. the session directory (NULL: none) */
	const char *source; /* who wrote it, e.g. "handeye calibrate" (NULL: "libhereport") */
	/* The hand stream, T_tracker_marker, tracker clock (may be empty). */
	const he_pose *hand;
	size_t n_hand;
	/* The eye stream, T_world_camera, camera clock (empty if SfM failed). */
	const he_pose *eye;
	size_t n_eye;
	/* Segment number of each eye pose, non-decreasing (NULL: one segment). */
	const int *eye_segment;
	/* Camera timestamps of frames that SfM could not register (may be NULL). */
	const double *eye_missing_t;
	size_t n_eye_missing;
	/* The result (required): its status, reason, X, scale, offset, sigma. */
	const he_result *result;
	/* The options it was solved with (NULL: he_solve_options_init's): the
	 * gate limits, max_gap_s and the time offset's search window. */
	const he_solve_options *options;
	/* More facts to list under the result, one per line (NULL: none), e.g.
	 * "structure-from-motion: 90 of 90 frames registered". */
	const char *details;
} he_report_input;

/*
 * Writes the report of in into the directory dir: dir/index.html (the page),
 * dir/result.json (he_result_to_json of in->result) and dir/.handeye-report
 * (a marker). Everything is written into a new directory beside dir first
 * and then put in dir's place by one rename, so a reader sees either the old
 * report or the new one, never half of one. dir's parent must exist. An
 * existing dir is replaced only if it is empty or a report written here
 * (holds the marker and nothing but these files): anything else is refused
 * (-EEXIST), so a mistyped path never loses a user's files.
 *
 * A rejected or failed result gets a report too: the reason at the top, and
 * the figures the data allow (each one that cannot be drawn says why).
 *
 * Returns 0, -EINVAL (NULL dir, in or in->result, malformed poses),
 * -EEXIST (dir is not a report), -ENOMEM, or the errno of a failed file
 * operation, with err set.
 */
int he_report_write(const char *dir, const he_report_input *in, char *err, size_t errlen);

/*
 * Whether he_report_write could put a report at dir now: its parent is a
 * writable directory and dir does not exist, is empty or is a report (the
 * same rule). 0, or the error he_report_write would give, with err set. For
 * callers that check before a long computation; the write checks again.
 */
int he_report_check_dir(const char *dir, char *err, size_t errlen);

#ifdef __cplusplus
}
#endif

#endif /* HE_REPORT_H */

/*
 * hed_check.h: handeyed's side of the live consistency check (hed_check.c):
 * picks the frame pairs, predicts through the current calibration, collects
 * the samples of the check thread (daemon/livecheck.h), tests the window and
 * invalidates a calibration found inconsistent. Main thread only.
 */
#ifndef HE_DAEMON_HED_CHECK_H
#define HE_DAEMON_HED_CHECK_H

#include <stdint.h>

#include "daemon/livecheck.h"
#include "solver/handeye.h"

#define HED_CHK_POSES 4096 /* tracker poses around a pair: 1.5 s at 2000 Hz and more */

/* The check's state in struct hed. */
struct hed_chk {
	struct chk *c;         /* the measurement thread (NULL: off or no intrinsics yet) */
	he_camera cam;         /* the intrinsics it was made with */
	struct chk_window win; /* the last samples */
	struct chk_verdict v;  /* the last test */
	int64_t cal_utime;     /* the calibration being checked (its utime; 0: none) */
	int64_t next_ns;       /* no pair before this (interval_s) */
	const char *state;     /* status_t.check_state */
	int64_t since_utime;   /* when it took that state */
	int64_t total;         /* samples since the calibration */
	int64_t failed;        /* pairs the image measurement refused */
	double cpu_prev_s;     /* check thread CPU at the last status */
	int64_t cpu_prev_ns;   /* and when */
	double cpu_share;      /* over the last HED_CHK_CPU_SPAN_S (5 s) or more */
	he_pose poses[HED_CHK_POSES];
};

struct hed;
struct _handeye_status_t; /* handeye_status_t (lcm-gen) */

/* Resets the state (at start). */
void hed_check_init(struct hed *h);

/* Stops the thread and frees. */
void hed_check_fini(struct hed *h);

/* After a frame was kept: collects a finished sample, submits a new pair when due. */
void hed_check_frame(struct hed *h);

/* Status period: collects, (re)starts the thread for the current intrinsics, CPU share. */
void hed_check_timer(struct hed *h);

/* Fills the check_* fields of the status. */
void hed_check_status(struct hed *h, struct _handeye_status_t *m);

#endif

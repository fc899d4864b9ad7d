/*
 * hed_calib.c: commands, "calibrate now", results, persistence, camera-head
 * hotplug and the status message (the policy half of the daemon; the loop
 * is in hed.c).
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <syslog.h>

#include "daemon/hed_private.h"
#include "daemon/persist.h"
#include "daemon/wire.h"

#define HED_FILL_SLACK 0.9 /* a window counts as recorded when 90% is in the ring */
#define HED_MIN_HAND_POSES 10
#define NS_TO_S 1e-9

/* Publishes a result message built from c (or none) with the given kind and report. */
static void hed_publish_result_report(struct hed *h, const struct st_calib *c, const char *kind,
                                      const char *status, const char *reason, const char *note,
                                      int64_t seq, const char *sender, const char *report)
{
	handeye_result_t m;
	const struct st_calib *cur = st_current(h->st);
	pub_fill_result(&m, c, kind, status, reason, seq, sender);
	m.note = (char *)(note ? note : "");
	m.report_path = (char *)report;
	m.current = cur != NULL && c != NULL && cur->utime == c->utime;
	m.current_utime = cur ? cur->utime : 0;
	int rc = pub_result(h->pub, &m);
	if (rc < 0) {
		hed_log_once(h, HED_ONCE_PUBLISH, "publishing on %s failed: %s",
		             h->cfg.result_channel, strerror(-rc));
	}
}

/* hed_publish_result_report without a report. */
static void hed_publish_result(struct hed *h, const struct st_calib *c, const char *kind,
                               const char *status, const char *reason, const char *note,
                               int64_t seq, const char *sender)
{
	hed_publish_result_report(h, c, kind, status, reason, note, seq, sender, "");
}

/* Answers a calibrate command that will not be carried out. */
static void hed_refuse(struct hed *h, int64_t seq, const char *sender, const char *reason)
{
	char esc[HED_ESC_SENDER];
	hed_log(LOG_INFO, "calibrate (command %lld from %s) refused: %s", (long long)seq,
	        sender[0] ? wire_escape(sender, esc, sizeof(esc)) : "?", reason);
	hed_publish_result(h, NULL, "refused", "rejected", reason, "", seq, sender);
}

/* Mean of (mono - base) - (cam_ts - first cam_ts) over frames [first, end), seconds. */
static double hed_camera_clock(const struct hed *h, uint64_t first, uint64_t end, int64_t base_ns,
                               double *ret_ts_first, double *ret_ts_last)
{
	const struct pair_frame *f0 = ring_get(h->frames, first);
	const struct pair_frame *f1 = ring_get(h->frames, end - 1);
	double sum = 0;
	for (uint64_t i = first; i < end; i++) {
		const struct pair_frame *f = ring_get(h->frames, i);
		sum += (double)(f->mono_ns - base_ns) * NS_TO_S - (f->cam_ts - f0->cam_ts);
	}
	*ret_ts_first = f0->cam_ts;
	*ret_ts_last = f1->cam_ts;
	return sum / (double)(end - first);
}

/* The solve's options from the configuration (the calibration's and the guidance's). */
static void hed_solve_options(const struct hed *h, he_solve_options *o)
{
	he_solve_options_init(o);
	o->method = h->cfg.method[0] ? h->cfg.method : NULL;
	o->time_offset_auto = 1;
	o->time_offset_s = h->cfg.time_offset_prior_s;
	o->time_offset_range_s = h->cfg.time_offset_range_s;
	o->scale_estimate = 1;
	o->max_gap_s = h->cfg.max_gap_s;
	o->seed = h->cfg.seed;
	o->gate_max_residual_rot_deg = h->cfg.gate_max_residual_rot_deg;
	o->gate_max_residual_trans_rel = h->cfg.gate_max_residual_trans_rel;
	o->gate_residual_noise_factor = h->cfg.gate_residual_noise_factor;
}

/* The worker's options from the configuration. */
void hed_sfm_config(const struct hed *h, he_sfm_options *o, he_camera *cam, int *have_cam)
{
	he_sfm_options_init(o);
	o->seed = h->cfg.seed;
	o->threads = h->cfg.sfm_threads;
	/* the tolerance is in the device's pixels; the SfM sees the delivered ones */
	o->pp_tolerance_px =
	    h->cfg.pp_tolerance_px / (h->cam_geom.scale > 1 ? h->cam_geom.scale : 1);
	*cam = h->intrinsics;
	*have_cam = h->have_intrinsics;
}

static void hed_job_options(const struct hed *h, struct work_job *job, size_t n_frames)
{
	hed_solve_options(h, &job->solve);
	hed_sfm_config(h, &job->sfm, &job->camera, &job->have_camera);
	if ((size_t)job->sfm.max_frames < n_frames) {
		job->sfm.max_frames = (int)n_frames;
	}
	job->bgt = h->bgt;
	job->refine = h->cfg.refine;
	job->min_frames = HED_MIN_FRAMES; /* the same floor as hed_start's pairing */
}

/*
 * Why stream which cannot serve a calibration now (1, reason written), or 0.
 * The words say what to do at the cart.
 */
static int hed_stream_refusal(const struct hed *h, int which, char *reason, size_t len)
{
	enum hed_sstate st = hed_stream_state(h, which);
	double quiet = hed_stream_quiet_s(h, which);
	int never = h->s[which].samples == 0;
	if (!never && hed_stream_alive(h, which)) {
		return 0; /* recent samples in the ring (a replay that just ended too) */
	}
	if (which == HED_CAM) {
		snprintf(reason, len,
		         st == HED_SS_ENDED    ? "the camera replay (%.100s) has ended"
		         : st == HED_SS_ABSENT ? "the camera (%.100s) cannot be opened (retrying): "
		                                 "check the camera head and its cable"
		         : never ? "no video from the camera (%.100s) yet: check the camera head "
		                   "and its cable"
		                 : "no video from the camera (%.100s) for %.1f s: check the camera "
		                   "head and its cable",
		         h->cfg.camera_source, quiet);
		return 1;
	}
	if (st == HED_SS_OCCLUDED || (never && h->trk_datagrams > 0)) {
		snprintf(reason, len,
		         "the tracker's frames arrive but none has body %d for %.1f s: clear the "
		         "line of sight between the tracker and the endoscope's marker",
		         h->cfg.tracker_body, quiet);
	} else if (st == HED_SS_ABSENT) {
		snprintf(reason, len,
		         "the tracker (%.100s) cannot be opened (retrying): check its source in "
		         "handeyed.conf",
		         h->cfg.tracker_source);
	} else {
		snprintf(reason, len,
		         "no data from the tracker (%.100s) for %.1f s: check that it is switched "
		         "on and sends to this cart",
		         h->cfg.tracker_source, quiet);
	}
	return 1;
}

/*
 * Takes the last window_s of the rings, checks there is enough to work on,
 * and submits the job. 0, or -1 with why in reason.
 */
static int hed_start(struct hed *h, int64_t seq, const char *sender, double window_s, char *reason,
                     size_t len)
{
	const struct hed_stream *cs = &h->s[HED_CAM];
	int64_t t1 = cs->last_mono_ns, t0 = t1 - (int64_t)(window_s * NS_PER_S);
	int64_t margin = (int64_t)(HED_POSE_MARGIN_S * NS_PER_S);
	size_t cap, n_hand = 0, paired = 0, in_window = 0;
	he_pose *hand = work_hand_buffer(h->work, &cap);
	struct st_calib *m = &h->job_meta;
	uint64_t first, end;

	if (hed_stream_refusal(h, HED_CAM, reason, len) ||
	    hed_stream_refusal(h, HED_TRK, reason, len)) {
		return -1;
	}
	const struct pair_frame *oldest = ring_get(h->frames, ring_tail(h->frames));
	if ((double)(t1 - oldest->mono_ns) * NS_TO_S < HED_FILL_SLACK * window_s) {
		snprintf(reason, len,
		         "only %.1f s of video recorded so far: keep moving the scope and "
		         "calibrate again in %.0f s",
		         (double)(t1 - oldest->mono_ns) * NS_TO_S,
		         ceil(window_s - (double)(t1 - oldest->mono_ns) * NS_TO_S));
		return -1;
	}
	memset(m, 0, sizeof(*m));
	pair_collect_poses(h->poses, t0 - margin, t1 + margin, t0, h->cfg.min_quality, hand, cap,
	                   &n_hand, &m->tracker_ts_first, &m->tracker_ts_last, &h->job_clock_trk_s);
	if (n_hand < HED_MIN_HAND_POSES) {
		snprintf(reason, len,
		         "no tracked poses of body %d in the last %.0f s: make sure the "
		         "tracker sees the endoscope's marker",
		         h->cfg.tracker_body, window_s);
		return -1;
	}
	pair_frames(h->frames, t0, t1, t0, hand, n_hand, h->cfg.max_gap_s, &first, &end, &paired,
	            &in_window);
	if (paired < HED_MIN_FRAMES ||
	    (double)paired < h->cfg.min_tracked_fraction * (double)in_window) {
		snprintf(reason, len,
		         "the tracker saw the endoscope's marker in only %zu of %zu frames: "
		         "keep the marker in the tracker's view while moving the scope",
		         paired, in_window);
		return -1;
	}
	h->job_clock_cam_s =
	    hed_camera_clock(h, first, end, t0, &m->camera_ts_first, &m->camera_ts_last);
	const struct pair_frame *ff = ring_get(h->frames, first),
	                        *fl = ring_get(h->frames, end - 1);
	m->mono_first_ns = ff->mono_ns;
	m->mono_last_ns = fl->mono_ns;
	m->frames_used = (int)(end - first);
	m->poses_used = (int)n_hand;

	struct work_job job = {.frames = h->frames, .first = first, .end = end, .base_ns = t0};
	hed_job_options(h, &job, end - first);
	snprintf(job.report_dir, sizeof(job.report_dir), "%s/report", h->cfg.state_dir);
	if (ring_pin(h->frames, first) < 0 || work_submit(h->work, &job, n_hand) < 0) {
		ring_pin(h->frames, RING_NO_PIN);
		snprintf(reason, len, "the solver is busy");
		return -1;
	}
	st_solve_begin(h->st, seq, sender);
	h->job_seq = seq;
	snprintf(h->job_sender, sizeof(h->job_sender), "%s", sender);
	h->job_submit_ns = h->loop_ns;
	h->job_cam_drops0 = h->s[HED_CAM].drops + h->cam_drv_drops;
	char esc[HED_ESC_SENDER];
	hed_log(LOG_INFO,
	        "calibrate (command %lld from %s): %.1f s window, %zu frames (%zu paired), "
	        "%zu poses, solving",
	        (long long)seq, wire_escape(sender, esc, sizeof(esc)), window_s,
	        (size_t)(end - first), paired, n_hand);
	return 0;
}

/* Starts a calibration or answers why not. */
static void hed_calibrate(struct hed *h, int64_t seq, const char *sender, double window_s)
{
	char reason[ST_NOTE_MAX];
	if (hed_start(h, seq, sender, window_s, reason, sizeof(reason)) < 0) {
		hed_refuse(h, seq, sender, reason);
		return;
	}
	hed_publish_status(h, 0, "", ""); /* shows the accepted command at once */
}

void hed_on_command(struct hed *h, const struct pub_command *c)
{
	char reason[ST_NOTE_MAX];
	double window_s = 0;
	char esc[HED_ESC_SENDER];
	enum st_verdict v = st_command(h->st, c->action, c->seq, c->sender, c->window_s,
	                               c->rx_mono_ns, &window_s, reason, sizeof(reason));
	if (v == ST_IGNORE) {
		hed_log_once(h, HED_ONCE_CMD_BAD, "duplicate command %lld from %s ignored",
		             (long long)c->seq, wire_escape(c->sender, esc, sizeof(esc)));
		return;
	}
	int is_status = c->action == ST_STATUS || c->action == ST_RESET;
	if (v == ST_REFUSE) {
		if (is_status) {
			snprintf(h->status_outcome, sizeof(h->status_outcome), "refused: %s",
			         reason);
			hed_publish_status(h, c->seq, c->sender, h->status_outcome);
		} else {
			hed_refuse(h, c->seq, c->sender, reason);
		}
		return;
	}
	if (c->action == ST_CALIBRATE) {
		hed_calibrate(h, c->seq, c->sender, window_s);
		return;
	}
	if (c->action == ST_RESET) {
		char err[512];
		st_reset(h->st);
		if (persist_remove(h->cfg.state_dir, err, sizeof(err)) < 0) {
			hed_log(LOG_ERR, "reset: %s", err);
		}
		hed_log(LOG_INFO, "calibration reset (command %lld from %s)", (long long)c->seq,
		        wire_escape(c->sender, esc, sizeof(esc)));
		hed_publish_result(h, NULL, "reset", "failed", "calibration reset by command",
		                   "the previous calibration must no longer be used", 0, "");
	}
	hed_publish_status(h, c->seq, c->sender, "done");
}

void hed_on_footswitch(struct hed *h, int64_t press_ns)
{
	char reason[ST_NOTE_MAX];
	double window_s = 0;
	int64_t seq = ++h->footswitch_seq;
	enum st_verdict v = st_command(h->st, ST_CALIBRATE, seq, "footswitch", 0.0, press_ns,
	                               &window_s, reason, sizeof(reason));
	hed_log(LOG_INFO, "foot switch pressed");
	if (v == ST_REFUSE) {
		hed_refuse(h, seq, "footswitch", reason);
		return;
	}
	if (v == ST_ACCEPT) {
		hed_calibrate(h, seq, "footswitch", window_s);
	}
}

/* Fills the calibration record of the finished job. */
static void hed_job_calib(struct hed *h, const struct work_out *o, struct st_calib *c)
{
	*c = h->job_meta;
	c->r = o->result;
	c->utime = pub_utime_now();
	c->command_seq = h->job_seq;
	snprintf(c->command_sender, sizeof(c->command_sender), "%s", h->job_sender);
	/* registered and in the solve, over every segment glued by the tracker */
	c->frames_registered = o->frames_solved > 0 ? o->frames_solved : o->sfm.frames_registered;
	c->head_known = h->head_known;
	c->head_bus = h->head_bus;
	c->head_address = h->head_address;
	c->r.elapsed_ms = o->elapsed_ms;
	c->r.t_first = c->camera_ts_first;
	c->r.t_last = c->camera_ts_last;
	/* The solver worked on the host clock: frame time vs mapped tracker
	 * time. Convert to the devices' clocks (INTERFACES.md): a camera time
	 * y sits at base + (y - cam0) + E on the host, a tracker time x at
	 * base + (x - trk0) + D, so d_device = trk0 - cam0 + E - D + d_host. */
	c->time_offset_host_s = o->result.time_offset_s;
	c->r.time_offset_s = c->tracker_ts_first - c->camera_ts_first + h->job_clock_cam_s -
	                     h->job_clock_trk_s + o->result.time_offset_s;
}

static const char *const hed_status_names[] = {"ok", "rejected", "failed"};

/* Name of a he_status, "failed" for anything unexpected. */
static const char *hed_status_name(int status)
{
	return status >= 0 && status <= HE_STATUS_FAILED ? hed_status_names[status] : "failed";
}

void hed_on_work_done(struct hed *h)
{
	struct work_out o;
	struct st_calib c;
	char note[ST_NOTE_MAX], err[512];

	if (work_collect(h->work, &o) != 1) {
		return;
	}
	hed_job_calib(h, &o, &c);
	enum st_offer_outcome oc = st_offer(h->st, &c, note, sizeof(note));
	if (oc == ST_ADOPTED && persist_save(h->cfg.state_dir, &c, err, sizeof(err)) < 0) {
		hed_log(LOG_ERR, "%s; the calibration is in use but will not survive a restart",
		        err);
	}
	if (oc == ST_NOT_VALID && st_current(h->st)) {
		snprintf(note, sizeof(note), "the current calibration stays in use");
	}
	if (o.pipelined) {
		hed_log(
		    LOG_INFO,
		    "calibration (command %lld): pipelined: %d of the window's frames tracked as "
		    "they came, %d after the command (%.0f ms), %d skipped while the scope was "
		    "still, %d lost; %.0f ms of tracking in all",
		    (long long)h->job_seq, o.bgt.frames_tracked - o.bgt.frames_caught_up,
		    o.bgt.frames_caught_up, o.bgt.caught_up_ms, o.bgt.frames_still,
		    o.bgt.frames_lost, o.bgt.track_ms);
	} else if (h->bgt) {
		hed_log(
		    LOG_INFO,
		    "calibration (command %lld): the pipelined tracking did not cover the window "
		    "(restarted inside it, or other options): its frames were tracked after the "
		    "command",
		    (long long)h->job_seq);
	}
	if (o.frames_decoded > 0) {
		hed_log(
		    LOG_INFO,
		    "calibration (command %lld): %d JPEG frames decoded by the worker in %.0f ms "
		    "(decode = deferred)",
		    (long long)h->job_seq, o.frames_decoded, o.decode_ms);
	}
	if (o.frames_undecoded > 0) {
		hed_log(LOG_WARNING,
		        "calibration (command %lld): %d of the window's JPEG frames did not decode "
		        "and were skipped (first: camera frame %u: %s)",
		        (long long)h->job_seq, o.frames_undecoded, o.undecoded_seq,
		        o.undecoded_why);
	}
	uint64_t drops = h->s[HED_CAM].drops + h->cam_drv_drops - h->job_cam_drops0;
	char refine[200] = "";
	if (c.r.refined) {
		snprintf(refine, sizeof(refine),
		         "; tracker-aided adjustment applied (%d frames, moved %.2f deg, %.2f mm)",
		         c.r.refine_frames, c.r.refine_shift_deg, c.r.refine_shift_mm);
	} else if (c.r.refine_note[0]) {
		snprintf(refine, sizeof(refine), "; tracker-aided adjustment %.150s",
		         c.r.refine_note);
	}
	hed_log(LOG_INFO,
	        "calibration (command %lld): %s%s%s, %.0f ms, capture drops during the "
	        "solve %llu%s%s%s",
	        (long long)c.command_seq, hed_status_name(c.r.status), c.r.reason[0] ? ": " : "",
	        c.r.reason, (double)(h->loop_ns - h->job_submit_ns) * 1e-6,
	        (unsigned long long)drops, refine, note[0] ? "; " : "", note);
	char report[sizeof(h->cfg.state_dir) + 32] = "";
	if (o.report_written) {
		snprintf(report, sizeof(report), "%s/report/index.html", h->cfg.state_dir);
	} else if (o.report_err[0]) {
		hed_log(LOG_WARNING, "calibration report not written: %s", o.report_err);
	}
	hed_publish_result_report(h, &c, "calibration", hed_status_name(c.r.status), c.r.reason,
	                          note, c.command_seq, c.command_sender, report);
	hed_publish_status(h, 0, "", "");
	if (h->reload_pending) {
		hed_reload(h);
	}
}

void hed_on_usb_event(struct hed *h, const struct con_usb_event *e)
{
	const struct st_calib *cur = st_current(h->st);
	char why[ST_NOTE_MAX];
	if (e->kind == CON_USB_LEFT) {
		h->head_known = 0;
		snprintf(why, sizeof(why),
		         "camera head removed (USB %u-%u): calibrate again once it is "
		         "mounted",
		         e->bus, e->address);
	} else {
		int changed = cur && cur->head_known &&
		              (cur->head_bus != e->bus || cur->head_address != e->address);
		h->head_known = 1;
		h->head_bus = e->bus;
		h->head_address = e->address;
		if (!changed) {
			h->head_enumerated = 1;
			return;
		}
		snprintf(why, sizeof(why), "camera head re-mounted%s (USB %u-%u): calibrate again",
		         h->head_enumerated ? "" : " while handeyed was stopped", e->bus,
		         e->address);
	}
	h->head_enumerated = 1;
	if (!cur) {
		return;
	}
	hed_log(LOG_WARNING, "%s; the calibration is now invalid", why);
	st_invalidate(h->st, why);
	hed_publish_result(h, NULL, "invalidated", "failed", why,
	                   "the previous calibration must no "
	                   "longer be used",
	                   0, "");
}

void hed_restore(struct hed *h)
{
	struct st_calib c;
	char err[512];
	int rc = persist_load(h->cfg.state_dir, &c, err, sizeof(err));
	if (rc == -ENOENT) {
		return;
	}
	if (rc < 0) {
		hed_log(LOG_WARNING, "%s; starting without a calibration", err);
		return;
	}
	st_restore(h->st, &c);
	hed_log(LOG_INFO, "calibration of %lld reloaded from %s", (long long)c.utime,
	        h->cfg.state_dir);
	hed_publish_result(h, &c, "reloaded", hed_status_name(c.r.status), c.r.reason,
	                   "reloaded from the state directory at start", 0, "");
}

/*
 * Guidance while collecting: the window's tracked poses against the criteria
 * of a calibration (he_guide), sampled at the rate frames are kept at, the
 * eye through the current calibration's X where there is one (then the
 * scope's own axis can be named).
 */
static void hed_status_guide(struct hed *h, const struct st_calib *cur, size_t n,
                             handeye_status_t *m)
{
	he_solve_options o;
	he_guidance g;
	he_pose x;
	double rate = h->keep_rate > 0 ? h->keep_rate : h->cfg.keep_fps;

	hed_solve_options(h, &o);
	if (cur) {
		x.t = 0;
		memcpy(x.q, cur->r.q_marker_camera, sizeof(x.q));
		memcpy(x.p, cur->r.t_marker_camera_m, sizeof(x.p));
	}
	if (he_guide(h->status_poses, n, rate, m->tracked_fraction, h->cfg.min_tracked_fraction,
	             h->cfg.guide_min_baseline_mm * 1e-3, cur ? &x : NULL, &o, &g) != 0) {
		/* only bad arguments fail: poses out of order cannot come from the ring */
		snprintf(h->guide_hint, sizeof(h->guide_hint), "no guidance");
		h->guide_progress = 0;
		m->motion_hint = h->guide_hint;
		return;
	}
	snprintf(h->guide_hint, sizeof(h->guide_hint), "%s", g.text);
	h->guide_progress = g.progress;
	m->motion_progress = g.progress;
	m->motion_ready = g.hint == HE_GUIDE_ENOUGH;
	m->motion_hint = h->guide_hint;
	m->motion_pairs = g.pairs;
	m->motion_median_rot_deg = g.median_rot_deg;
	m->motion_baseline_mm = g.baseline_mm;
}

/* Motion coverage and tracked fraction of the last window, for the status. */
static void hed_status_motion(struct hed *h, const struct st_calib *cur, handeye_status_t *m)
{
	int64_t t1 = h->s[HED_TRK].last_mono_ns;
	int64_t t0 = t1 - (int64_t)(h->cfg.window_s * NS_PER_S);
	size_t n = 0, paired = 0, in_window = 0;
	uint64_t first, end;
	struct pair_motion mo = {0, 0, 0};

	if (h->s[HED_TRK].samples > 0) {
		pair_collect_poses(h->poses, t0, t1, t0, h->cfg.min_quality, h->status_poses,
		                   h->status_cap, &n, NULL, NULL, NULL);
	}
	if (n > 1) {
		pair_motion(h->status_poses, n, HED_MOTION_STEP_S, &mo);
		pair_frames(h->frames, t0, t1, t0, h->status_poses, n, h->cfg.max_gap_s, &first,
		            &end, &paired, &in_window);
	}
	m->motion_rot_deg = mo.rot_deg;
	m->motion_axis_spread_deg = mo.axis_spread_deg;
	m->motion_trans_mm = mo.trans_mm;
	m->tracked_fraction = in_window ? (double)paired / (double)in_window : 0.0;
	hed_status_guide(h, cur, n, m);
}

/* Span of a ring's contents in seconds (sort keys at byte offset 0). */
static double hed_fill_s(const struct ring *r)
{
	uint64_t head = ring_head(r);
	if (head < 2) {
		return 0;
	}
	const int64_t *a = ring_get(r, ring_tail(r)), *b = ring_get(r, head - 1);
	return (double)(*b - *a) * NS_TO_S;
}

/* Per-stream counters, including what the drivers counted. */
static void hed_status_streams(struct hed *h, handeye_status_t *m)
{
	struct cam_stats cs;
	struct trk_stats ts;
	if (h->cam) {
		cam_stats(h->cam, &cs);
		h->cam_drv_drops = cs.drops;
		h->cam_drv_bad = cs.errors + cs.bad;
	}
	memset(&ts, 0, sizeof(ts));
	if (h->trk) {
		trk_stats(h->trk, &ts);
	}
	for (int i = 0; i < 2; i++) {
		m->rate_hz[i] = h->s[i].rate_hz;
		m->samples[i] = (int64_t)h->s[i].samples;
		m->last_mono_ns[i] = h->s[i].last_mono_ns;
		m->last_hw_ts[i] = h->s[i].last_hw_ts;
	}
	m->drops[HED_CAM] = (int64_t)(h->s[HED_CAM].drops + h->cam_drv_drops);
	m->drops[HED_TRK] = (int64_t)h->s[HED_TRK].drops;
	m->bad[HED_CAM] = (int64_t)(h->s[HED_CAM].bad + h->cam_drv_bad);
	m->bad[HED_TRK] = (int64_t)(h->s[HED_TRK].bad + ts.bad);
	m->fill_s[HED_CAM] = hed_fill_s(h->frames);
	m->fill_s[HED_TRK] = hed_fill_s(h->poses);
	for (int i = 0; i < 2; i++) {
		enum hed_sstate st = hed_stream_state(h, i);
		m->stream_state[i] = (char *)hed_sstate_name(st);
		if (st != HED_SS_OK) {
			double quiet = hed_stream_quiet_s(h, i);
			m->stream_stalled_s[i] = quiet;
			m->stream_stalled_since_utime[i] = m->utime - (int64_t)(quiet * 1e6);
		}
		m->stream_reopens[i] = h->s[i].reopens;
	}
	m->tracker_datagrams = (int64_t)h->trk_datagrams;
	m->tracker_frames_without_body = (int64_t)h->trk_no_body;
	m->watchdog_ok = h->watchdog_ok;
	m->keep_fps_now = h->keep_rate > 0 ? h->keep_rate : h->cfg.keep_fps;
	m->frames_kept_fast = (int64_t)h->fast_kept;
	m->tracker_angular_speed_dps = h->omega_dps;
}

void hed_publish_status(struct hed *h, int64_t seq, const char *sender, const char *outcome)
{
	handeye_status_t m;
	const struct st_calib *cur = st_current(h->st);
	const char *accepted_sender = "";
	int64_t solving = st_solving(h->st);
	int flowing = h->s[HED_CAM].samples > 0 && h->s[HED_TRK].samples > 0 &&
	              !h->s[HED_CAM].dead && !h->s[HED_TRK].dead && !h->s[HED_CAM].eof &&
	              hed_stream_alive(h, HED_CAM) && hed_stream_alive(h, HED_TRK);

	memset(&m, 0, sizeof(m));
	m.utime = pub_utime_now(); /* first: hed_status_streams() uses it */
	m.command_seq = seq;
	m.command_sender = (char *)sender;
	m.command_outcome = (char *)outcome;
	m.state = (char *)(solving >= 0 ? "solving" : flowing ? "capturing" : "waiting");
	m.solving_seq = solving >= 0 ? solving : 0;
	m.last_accepted_seq = st_last_accepted(h->st, &accepted_sender);
	m.last_accepted_sender = (char *)accepted_sender;
	hed_status_streams(h, &m);
	m.commands_bad = (int64_t)(st_commands_bad(h->st) + pub_bad(h->pub) + pub_overflow(h->pub));
	hed_status_motion(h, cur, &m);
	m.calibration_valid = cur != NULL;
	m.calibration_age_s = cur ? (double)(m.utime - cur->utime) * 1e-6 : -1.0;
	m.calibration_method = (char *)(cur ? cur->r.method : "");
	m.calibration_note = (char *)st_note(h->st);
	hed_check_status(h, &m); /* the live check's fields (hed_check.c) */
	int rc = pub_status(h->pub, &m);
	if (rc < 0) {
		hed_log_once(h, HED_ONCE_PUBLISH, "publishing on %s failed: %s",
		             h->cfg.status_channel, strerror(-rc));
	}
}

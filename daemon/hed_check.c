/*
 * hed_check.c: handeyed's side of the live consistency check (hed_check.h;
 * docs/check.md).
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <syslog.h>

#include "daemon/hed_private.h"

#define HED_CHK_DEG (M_PI / 180.0)
#define HED_CHK_LAG_S 0.1       /* tracker poses this far past a frame's time are needed */
#define HED_CHK_MARGIN_S 0.1    /* poses collected around a pair */
#define HED_CHK_OMEGA_DT_S 0.02 /* angular velocity over +- this */
#define HED_CHK_BACK 12         /* frames looked back for a pair at most */
#define HED_CHK_CPU_SPAN_S 5.0  /* the CPU share is taken over spans this long at least */

/* ------------------------------------------------------------ 3x3 helpers */

static void q_to_R(const double q[4], double R[3][3])
{
	double w = q[0], x = q[1], y = q[2], z = q[3];
	R[0][0] = 1 - 2 * (y * y + z * z);
	R[0][1] = 2 * (x * y - w * z);
	R[0][2] = 2 * (x * z + w * y);
	R[1][0] = 2 * (x * y + w * z);
	R[1][1] = 1 - 2 * (x * x + z * z);
	R[1][2] = 2 * (y * z - w * x);
	R[2][0] = 2 * (x * z - w * y);
	R[2][1] = 2 * (y * z + w * x);
	R[2][2] = 1 - 2 * (x * x + y * y);
}

/* C = A^ta B^tb (transposes as asked). */
static void mm(const double A[3][3], int ta, const double B[3][3], int tb, double C[3][3])
{
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			double s = 0;
			for (int k = 0; k < 3; k++) {
				s += (ta ? A[k][i] : A[i][k]) * (tb ? B[j][k] : B[k][j]);
			}
			C[i][j] = s;
		}
	}
}

static void mv(const double A[3][3], int ta, const double x[3], double y[3])
{
	for (int i = 0; i < 3; i++) {
		y[i] = 0;
		for (int k = 0; k < 3; k++) {
			y[i] += (ta ? A[k][i] : A[i][k]) * x[k];
		}
	}
}

/* The rotation vector of R. */
static void R_log(const double R[3][3], double w[3])
{
	double c = 0.5 * (R[0][0] + R[1][1] + R[2][2] - 1);
	c = c > 1 ? 1 : c < -1 ? -1 : c;
	double th = acos(c), f = th < 1e-9 ? 0.5 : th / (2 * sin(th));
	w[0] = f * (R[2][1] - R[1][2]);
	w[1] = f * (R[0][2] - R[2][0]);
	w[2] = f * (R[1][0] - R[0][1]);
}

static double norm3(const double v[3])
{
	return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
}

/* -------------------------------------------------------------- state */

static void hed_chk_set_state(struct hed *h, const char *state)
{
	struct hed_chk *k = &h->chk;
	if (k->state != state && strcmp(k->state ? k->state : "", state)) {
		k->state = state;
		k->since_utime = pub_utime_now();
	}
}

void hed_check_init(struct hed *h)
{
	struct hed_chk *k = &h->chk;
	memset(k, 0, sizeof(*k));
	chk_window_init(&k->win, h->cfg.check_window);
	k->state = "off";
	k->since_utime = pub_utime_now();
	k->cpu_prev_ns = pub_mono_ns();
}

void hed_check_fini(struct hed *h)
{
	chk_free(h->chk.c);
	h->chk.c = NULL;
}

/* The false-alarm probability of one test: the hourly bound over the tests an hour holds. */
static double hed_chk_alpha(const struct cfg *c)
{
	return c->check_false_alarms_per_hour * c->check_interval_s / 3600.0;
}

/* Publishes the invalidation as the USB re-mount path does (hed_on_usb_event). */
static void hed_chk_invalidate(struct hed *h, const struct chk_verdict *v)
{
	char why[ST_NOTE_MAX];
	snprintf(why, sizeof(why),
	         "live check: the camera turned by %.2f deg (sigma %.2f) on the scope since the "
	         "calibration (statistic %.1f > %.1f over %d samples): calibrate again",
	         v->delta_deg, v->sigma_deg, v->statistic, v->threshold, v->samples);
	hed_log(LOG_WARNING, "%s; the calibration is now invalid", why);
	st_invalidate(h->st, why);
	handeye_result_t m;
	const struct st_calib *cur = st_current(h->st);
	pub_fill_result(&m, NULL, "invalidated", "failed", why, 0, "");
	m.note = (char *)"the previous calibration must no longer be used";
	m.report_path = (char *)"";
	m.current = 0;
	m.current_utime = cur ? cur->utime : 0;
	int rc = pub_result(h->pub, &m);
	if (rc < 0) {
		hed_log_once(h, HED_ONCE_PUBLISH, "publishing on %s failed: %s",
		             h->cfg.result_channel, strerror(-rc));
	}
}

/* Follows the current calibration: a new one restarts the window. */
static const struct st_calib *hed_chk_current(struct hed *h)
{
	struct hed_chk *k = &h->chk;
	const struct st_calib *cur = st_current(h->st);
	if (cur && cur->utime != k->cal_utime) {
		chk_window_init(&k->win, h->cfg.check_window);
		memset(&k->v, 0, sizeof(k->v));
		k->cal_utime = cur->utime;
		k->total = 0;
		hed_chk_set_state(h, "collecting");
	}
	if (!cur && strcmp(k->state, "inconsistent")) {
		hed_chk_set_state(h, k->c ? "idle" : "off");
	}
	return cur;
}

/* Takes a finished sample into the window and tests it. */
static void hed_chk_collect(struct hed *h)
{
	struct hed_chk *k = &h->chk;
	struct chk_sample s;
	char why[160];
	int rc = chk_collect(k->c, &s, why, sizeof(why));
	if (rc == 0) {
		return;
	}
	const struct st_calib *cur = hed_chk_current(h);
	if (rc < 0) {
		k->failed++;
		return;
	}
	if (!cur || cur->utime != k->cal_utime) {
		return; /* measured against a calibration that is gone */
	}
	chk_window_add(&k->win, &s);
	k->total++;
	int min = h->cfg.check_min_samples < k->win.cap ? h->cfg.check_min_samples : k->win.cap;
	chk_window_test(&k->win, cur->r.sigma_rot_deg, hed_chk_alpha(&h->cfg), min, &k->v);
	if (k->v.dof == 0) {
		hed_chk_set_state(h, "collecting");
		return;
	}
	if (!k->v.inconsistent) {
		hed_chk_set_state(h, "consistent");
		return;
	}
	hed_chk_set_state(h, "inconsistent");
	hed_chk_invalidate(h, &k->v);
}

/* Interpolated marker rotation (and position) at t; 0 or -1. */
static int hed_chk_hand(const struct hed_chk *k, size_t n, double t, double max_gap_s,
                        double R[3][3], double p[3])
{
	he_pose q;
	if (he_interp_pose(k->poses, n, t, max_gap_s, &q) != 0) {
		return -1;
	}
	q_to_R(q.q, R);
	if (p) {
		memcpy(p, q.p, sizeof(q.p));
	}
	return 0;
}

/* The marker's angular velocity at t in its own frame, rad/s; 0 or -1. */
static int hed_chk_omega(const struct hed_chk *k, size_t n, double t, double max_gap_s, double w[3])
{
	double R0[3][3], R1[3][3], D[3][3];
	if (hed_chk_hand(k, n, t - HED_CHK_OMEGA_DT_S, max_gap_s, R0, NULL) < 0 ||
	    hed_chk_hand(k, n, t + HED_CHK_OMEGA_DT_S, max_gap_s, R1, NULL) < 0) {
		return -1;
	}
	mm(R0, 1, R1, 0, D);
	R_log(D, w);
	for (int i = 0; i < 3; i++) {
		w[i] /= 2 * HED_CHK_OMEGA_DT_S;
	}
	return 0;
}

/* X's rotation and translation (T_marker_camera). */
static void hed_chk_X(const struct st_calib *cur, double RX[3][3], double tX[3])
{
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			RX[i][j] = cur->r.T_marker_camera[i][j];
		}
		tX[i] = cur->r.T_marker_camera[i][3];
	}
}

/*
 * The motion from frame a to b through X for the hand poses at ta, tb: the
 * marker's rotation A (b in a), the camera's C = X^-1 A X (camera b in camera
 * a), and the camera's translation (x_b = R_ba x_a + t, in camera b): its
 * direction in t and its length; the tracker noise's variance factors of
 * the relative motion and of the pose at tb (chk_smooth_pair). 0, or -1 if
 * the poses do not cover them.
 */
static int hed_chk_motion(const struct hed_chk *k, const struct st_calib *cur, size_t n, double ta,
                          double tb, double gap, double A[3][3], double C[3][3], double t[3],
                          double *len, double *vf_rel, double *vf_end)
{
	double RA[3][3], RB[3][3], pA[3], pB[3], RX[3][3], tX[3], T1[3][3];
	he_pose sa, sb;
	/* the poses from a local fit over the pair's span on either side; where
	   the samples do not allow it, interpolated (two samples' noise) */
	if (chk_pair_poses(k->poses, n, ta, tb, gap, 1, &sa, &sb, vf_rel, vf_end) < 0) {
		return -1;
	}
	q_to_R(sa.q, RA);
	q_to_R(sb.q, RB);
	memcpy(pA, sa.p, sizeof(pA));
	memcpy(pB, sb.p, sizeof(pB));
	hed_chk_X(cur, RX, tX);
	mm(RA, 1, RB, 0, A);
	mm(RX, 1, A, 0, T1);
	mm(T1, 0, RX, 0, C);
	/* camera b in camera a: X^-1 H_A^-1 H_B X; its translation u; t_ba = -C^T u */
	double dp[3] = {pB[0] - pA[0], pB[1] - pA[1], pB[2] - pA[2]}, m1[3], m2[3], u[3], tba[3];
	mv(RA, 1, dp, m1); /* marker b's origin in marker a */
	mv(A, 0, tX, m2);  /* + A tX */
	for (int i = 0; i < 3; i++) {
		m2[i] += m1[i] - tX[i];
	}
	mv(RX, 1, m2, u);
	mv(C, 1, u, tba);
	double tn = norm3(tba);
	for (int i = 0; i < 3; i++) {
		t[i] = tn > 0 ? -tba[i] / tn : 0;
	}
	*len = tn;
	return 0;
}

/*
 * The prediction through X for frames at ta, tb (seconds from the poses'
 * base, camera time on the host clock; d the host offset): C_pred, the
 * translation direction and its sigma, the tracker's and the offset's
 * covariance of the residual. 0, or -1 if the poses do not cover them.
 */
static int hed_chk_predict(struct hed *h, const struct st_calib *cur, size_t n, double ta,
                           double tb, struct chk_job *job)
{
	struct hed_chk *k = &h->chk;
	const struct cfg *c = &h->cfg;
	double d = cur->time_offset_host_s, gap = c->max_gap_s;
	double A[3][3], wA[3], wB[3], RX[3][3], tX[3], tn, vr, ve;
	if (hed_chk_motion(k, cur, n, ta + d, tb + d, gap, A, job->C_pred, job->t_pred, &tn, &vr,
	                   &ve) < 0 ||
	    hed_chk_omega(k, n, ta + d, gap, wA) < 0 || hed_chk_omega(k, n, tb + d, gap, wB) < 0) {
		return -1;
	}
	hed_chk_X(cur, RX, tX);
	double aw[3];
	R_log(A, aw);
	job->rot_deg = norm3(aw) / HED_CHK_DEG;
	double sp = c->check_tracker_pos_sigma_mm * 1e-3;
	double sx = cur->r.sigma_trans_mm * 1e-3 * norm3(aw);
	double sh = (cur->r.noise_hand_rot_deg > 0 ? cur->r.noise_hand_rot_deg
	                                           : c->check_tracker_rot_sigma_deg) *
	            HED_CHK_DEG;
	/* the prior's sigma: the predicted direction's noise (chk_t_var), the
	   rotation noise through the lever arm included */
	double st = tn > 0 ? chk_t_var(sp, sh, norm3(tX), sx, tn, vr, ve) : 1.0;
	double ts = sqrt(st);
	job->t_sigma_rad = tn > 0 ? (ts < 1.0 ? ts : 1.0) : 0;
	/* tracker: vr sigma_h^2 I (both ends' noise: 2 interpolated, less
	   fitted over the span); offset: sigma_d^2 v v^T,
	   v = R_X^T (w_B - A^T w_A), the change of the relative rotation per second */
	double Aw[3], dw[3], v[3], sd = cur->r.sigma_time_offset_s;
	mv(A, 1, wA, Aw);
	for (int i = 0; i < 3; i++) {
		dw[i] = wB[i] - Aw[i];
	}
	mv(RX, 1, dw, v);
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			job->S_trk[i][j] = (i == j) * vr * sh * sh + sd * sd * v[i] * v[j];
		}
	}
	/* the translation direction as a measurement to test (docs/check.md): its
	   tracker noise per tangent axis (both ends' positions, the rotation noise
	   through the lever arm |tX| and of camera b's frame, the calibration's
	   translation error over the turn) and the offset's, v_t = d t_pred / d d */
	job->t_measured = c->check_translation && tn > 0;
	if (job->t_measured) {
		double tp[3], tm[3], lp, lm, vt[3], As[3][3], Cs[3][3], v1, v2;
		double e = HED_CHK_OMEGA_DT_S;
		if (hed_chk_motion(k, cur, n, ta + d + e, tb + d + e, gap, As, Cs, tp, &lp, &v1,
		                   &v2) < 0 ||
		    hed_chk_motion(k, cur, n, ta + d - e, tb + d - e, gap, As, Cs, tm, &lm, &v1,
		                   &v2) < 0) {
			job->t_measured = 0;
			return 0;
		}
		for (int i = 0; i < 3; i++) {
			vt[i] = (tp[i] - tm[i]) / (2 * HED_CHK_OMEGA_DT_S);
		}
		for (int i = 0; i < 3; i++) {
			for (int j = 0; j < 3; j++) {
				job->S_t[i][j] = (i == j) * st + sd * sd * vt[i] * vt[j];
				job->S_rt[i][j] = sd * sd * v[i] * vt[j];
			}
		}
	}
	return 0;
}

/* Picks the pair (a, b) of ring frames: b the newest the poses cover, a pair_dt before. */
static int hed_chk_pair(struct hed *h, double d, const struct pair_frame **ra,
                        const struct pair_frame **rb)
{
	uint64_t head = ring_head(h->frames), tail = ring_tail(h->frames);
	int64_t last_pose = h->s[HED_TRK].last_mono_ns;
	int64_t need = (int64_t)((d + HED_CHK_LAG_S) * NS_PER_S);
	int64_t dt = (int64_t)(h->cfg.check_pair_dt_s * HED_KEEP_SLACK * NS_PER_S);
	const struct pair_frame *b = NULL;
	uint64_t i = head;
	while (i > tail && head - i < HED_CHK_BACK) {
		const struct pair_frame *f = ring_get(h->frames, --i);
		if (f && f->mono_ns + need <= last_pose) {
			b = f;
			break;
		}
	}
	while (b && i > tail && head - i < 2 * HED_CHK_BACK) {
		const struct pair_frame *f = ring_get(h->frames, --i);
		if (f && b->mono_ns - f->mono_ns >= dt) {
			if (f->width != b->width || f->height != b->height) {
				return -1;
			}
			*ra = f;
			*rb = b;
			return 0;
		}
	}
	return -1;
}

/* Submits a pair if one is due and the scope moves. */
static void hed_chk_submit(struct hed *h, const struct st_calib *cur)
{
	struct hed_chk *k = &h->chk;
	const struct pair_frame *a, *b;
	size_t n = 0;
	double d = cur->time_offset_host_s;
	if (hed_chk_pair(h, d, &a, &b) < 0 || a->width != k->cam.width ||
	    a->height != k->cam.height) {
		return;
	}
	int64_t m = (int64_t)(HED_CHK_MARGIN_S * NS_PER_S), dn = (int64_t)(d * NS_PER_S);
	pair_collect_poses(h->poses, a->mono_ns + dn - m, b->mono_ns + dn + m, a->mono_ns,
	                   h->cfg.min_quality, k->poses, HED_CHK_POSES, &n, NULL, NULL, NULL);
	struct chk_job job;
	memset(&job, 0, sizeof(job));
	double tb = (double)(b->mono_ns - a->mono_ns) / NS_PER_S;
	if (n < 2 || hed_chk_predict(h, cur, n, 0.0, tb, &job) < 0) {
		return;
	}
	if (job.rot_deg < h->cfg.check_min_rot_deg) {
		return; /* the scope is still: nothing to measure, nothing spent */
	}
	job.a = a;
	job.b = b;
	job.t_s = (double)b->mono_ns / NS_PER_S;
	if (chk_submit(k->c, &job) == 0) {
		k->next_ns = h->loop_ns + (int64_t)(h->cfg.check_interval_s * NS_PER_S);
	}
}

void hed_check_frame(struct hed *h)
{
	struct hed_chk *k = &h->chk;
	if (!k->c) {
		return;
	}
	hed_chk_collect(h);
	const struct st_calib *cur = hed_chk_current(h);
	if (!cur || h->loop_ns < k->next_ns || !chk_idle(k->c)) {
		return;
	}
	hed_chk_submit(h, cur);
}

/* (Re)starts the thread when the intrinsics at the delivered size are known or changed. */
static void hed_chk_start(struct hed *h)
{
	struct hed_chk *k = &h->chk;
	int want = h->cfg.check_enable && h->have_intrinsics && h->cam_geom.scale > 0;
	if (k->c && (!want || memcmp(&k->cam, &h->intrinsics, sizeof(k->cam)))) {
		hed_check_fini(h);
	}
	if (!want || k->c) {
		return;
	}
	k->cam = h->intrinsics;
	k->c = chk_new(&k->cam, h->frame_bytes);
	if (!k->c) {
		hed_log(LOG_WARNING, "live check: cannot start (out of memory or bad intrinsics), "
		                     "the calibration is not checked");
		return;
	}
	chk_set_turns(k->c, &h->bg_turns); /* with the pipelined tracker (bgtrack.h) */
	k->cpu_prev_s = 0;
	k->cpu_prev_ns = h->loop_ns;
	k->cal_utime = 0; /* the window restarts */
	hed_log(LOG_INFO,
	        "live check on: a pair of frames %.3f s apart every %.1f s at most while the "
	        "scope turns by %.1f deg or more; window %d, false alarms <= %g per hour",
	        h->cfg.check_pair_dt_s, h->cfg.check_interval_s, h->cfg.check_min_rot_deg,
	        h->cfg.check_window, h->cfg.check_false_alarms_per_hour);
}

void hed_check_timer(struct hed *h)
{
	struct hed_chk *k = &h->chk;
	hed_chk_start(h);
	if (k->win.cap != h->cfg.check_window && h->cfg.check_window <= CHK_WINDOW_MAX) {
		k->cal_utime = 0; /* a reload changed the window: it restarts */
	}
	if (!k->c) {
		hed_chk_set_state(h, "off");
		return;
	}
	hed_chk_collect(h);
	hed_chk_current(h);
	double cpu = chk_cpu_s(k->c);
	double wall = (double)(h->loop_ns - k->cpu_prev_ns) / NS_PER_S;
	if (wall >= HED_CHK_CPU_SPAN_S) {
		k->cpu_share = (cpu - k->cpu_prev_s) / wall;
		k->cpu_prev_s = cpu;
		k->cpu_prev_ns = h->loop_ns;
	}
}

void hed_check_status(struct hed *h, handeye_status_t *m)
{
	struct hed_chk *k = &h->chk;
	m->check_state = (char *)(k->state ? k->state : "off");
	m->check_disagreement_deg = k->v.delta_deg;
	m->check_sigma_deg = k->v.sigma_deg;
	m->check_statistic = k->v.statistic;
	m->check_threshold = k->v.threshold;
	m->check_samples = k->v.samples;
	m->check_samples_total = k->total;
	m->check_since_utime = k->since_utime;
	m->check_cpu_share = k->cpu_share;
}

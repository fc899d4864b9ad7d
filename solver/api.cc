// api.cc: the solve part of the C API (handeye.h): options, the solver handle,
// he_solve, he_solve_all, he_method_names, he_result_to_json, he_free.
//
// he_solve runs: input checks -> time offset (auto: angular-speed
// correlation, timeoffset.cc) -> association (assoc.cc) -> selection
// (select.cc) -> a relative-movement method (methods.hh) -> for "joint" the
// joint refinement (joint.hh) -> the Sect. 5 residual (residual.cc) -> the
// quality gate (gate.cc). Every extern "C" body catches every exception.
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <exception>
#include <new>
#include <random>
#include <string>

#include "capi.hh"
#include "joint.hh"
#include "pipeline.hh"

struct he_solver {
	he_solve_options opt;
	std::string err;
};

namespace
{

const char *const METHOD_NAMES[] = {
    "joint",      "tsai",        "park",          "horaud",
    "daniilidis", "andreff",     "dq-scale-sep",  "horaud-scale-sep",
    "nonlin-eq7", "nonlin-eq15", "andreff-scale", nullptr,
};
const char *const JOINT_NAME = "joint";
// Initialisers of the joint refinement, in order of preference (the paper's
// linear scale-separated method first, then the one-step linear one).
const char *const INIT_METHODS[] = {"dq-scale-sep", "andreff-scale", "horaud-scale-sep", nullptr};
// Scale for the standard methods under --scale estimate ("scale sep." of the
// paper: the scale first, then the standard method on the scaled eye).
const char *const SCALE_METHOD = "dq-scale-sep";

// An API quaternion further than this from unit norm is malformed input
// (callers pass normalised doubles: honest rounding is ~1e-15).
const double API_QUAT_NORM_TOL = 1e-6;
// Fewest poses per stream and associated pairs to attempt a calibration.
const size_t MIN_POSES = 10;
// Bootstrap resamples of the movements for the sigma of the relative-movement
// methods (the relative error of a standard deviation from B samples is about
// 1/sqrt(2B): 13 % at 30, 22 % at 10 for the slower nonlinear methods).
const int BOOT_RUNS_LINEAR = 30;
const int BOOT_RUNS_NONLINEAR = 10;
const double RAD2DEG = 180 / M_PI;

// Default gate limits (derivations in the README, section solver-pipeline).
const int GATE_MIN_PAIRS = 20;
const double GATE_MIN_ROT_DEG = 10;
const double GATE_MIN_AXIS_DEG = 15;
const double GATE_MAX_RES_ROT_DEG = 1.5;
const double GATE_MAX_RES_TRANS_REL = 0.25;
const double GATE_MAX_SIGMA_ROT_DEG = 0.5;
const double GATE_MAX_SIGMA_TRANS_MM = 5.0;
// The residual limits rise to this factor times what the streams' own noise
// predicts (docs/gate.md: consistent streams measure 0.7-1.3 times the
// prediction; a loose head, a wrong pairing, a broken SfM several times).
const double GATE_RESIDUAL_NOISE_FACTOR = 2.0;
// A fixed offset that a refused result is blamed on: the data's own offset
// is this many of its sigmas and at least FIXED_OFFSET_MIN_S away (5 ms: at
// 100 deg/s hand-held speed, 0.5 deg between the paired poses).
const double FIXED_OFFSET_SIGMAS = 4;
const double FIXED_OFFSET_MIN_S = 0.005;

double now_ms()
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return ts.tv_sec * 1e3 + ts.tv_nsec / 1e6;
}

bool known_method(const char *name)
{
	if (!name) {
		return true;
	}
	for (const char *const *p = METHOD_NAMES; *p; p++) {
		if (!strcmp(*p, name)) {
			return true;
		}
	}
	return false;
}

// What he_solve and he_solve_all share: the checked streams, the offset, the
// association and the selection.
struct Prepared {
	std::vector<he_pose> hand, eye;
	double d = 0, sigma_d = 0, peak = 0;
	he::Assoc as;
	he::Selection sel;
	he::MotionStats used;  // of the movements used
	he::MotionStats probe; // of a vq selection (what the recording offers): gated
	he::StreamNoise hand_noise, eye_noise; // the streams' own roughness
	std::string fail;                      // non-empty: no result can be computed, this is why
	double t0_ms = 0;                      // start of the preparation
	double prep_ms = 0; // its duration (counted in every result's elapsed_ms)
};

void fail_result(he_result *r, const char *method, const std::string &why)
{
	memset(r, 0, sizeof(*r));
	r->status = HE_STATUS_FAILED;
	snprintf(r->method, sizeof(r->method), "%s", method ? method : JOINT_NAME);
	snprintf(r->reason, sizeof(r->reason), "%s", why.c_str());
	r->scale_m_per_eye_unit = 1;
	for (int k = 0; k < 4; k++) {
		r->T_marker_camera[k][k] = 1;
	}
	r->q_marker_camera[0] = 1;
}

// The offset: given, or from the angular-speed correlation.
void find_offset(const he_solve_options &o, Prepared *p)
{
	p->d = o.time_offset_s;
	if (!o.time_offset_auto) {
		return;
	}
	he::OffsetOptions oo;
	oo.centre = o.time_offset_s;
	oo.range = o.time_offset_range_s;
	oo.max_gap_s = o.max_gap_s;
	he::OffsetResult orr = he::estimate_offset(p->hand, p->eye, oo);
	if (!orr.ok) {
		p->fail = "time offset: " + orr.why;
		return;
	}
	p->d = orr.d;
	p->sigma_d = orr.sigma;
	p->peak = orr.peak;
}

// Checks the input, finds the offset, associates and selects. -EINVAL for
// malformed input (message in *err); 0 otherwise (p->fail set if no result).
int prepare(const he_solve_options &o, const he_pose *hand, size_t n_hand, const he_pose *eye,
            size_t n_eye, Prepared *p, std::string *err)
{
	p->t0_ms = now_ms();
	if ((!hand && n_hand) || (!eye && n_eye)) {
		*err = "NULL stream";
		return -EINVAL;
	}
	*err = he::check_stream(hand, n_hand, "hand", API_QUAT_NORM_TOL);
	if (err->empty()) {
		*err = he::check_stream(eye, n_eye, "eye", API_QUAT_NORM_TOL);
	}
	if (!err->empty()) {
		return -EINVAL;
	}
	if (n_hand < MIN_POSES || n_eye < MIN_POSES) {
		p->fail = "too few poses (hand " + std::to_string(n_hand) + ", eye " +
		          std::to_string(n_eye) + ", need " + std::to_string(MIN_POSES) +
		          " each): record longer";
		return 0;
	}
	// streams denser than 200 Hz averaged over 10 ms bins (O(n), joint_thin.cc);
	// each stream's noise is that of what is solved
	he::thin_stream(hand, n_hand, &p->hand);
	he::thin_stream(eye, n_eye, &p->eye);
	p->hand_noise = he::stream_noise(p->hand, o.max_gap_s);
	p->eye_noise = he::stream_noise(p->eye, o.max_gap_s);
	find_offset(o, p);
	if (!p->fail.empty()) {
		return 0;
	}
	p->as = he::associate(p->hand, p->eye, p->d, o.max_gap_s);
	if (p->as.hand.size() < MIN_POSES) {
		p->fail = "too few eye poses with a tracked hand pose (" +
		          std::to_string(p->as.hand.size()) +
		          "): do the streams overlap in time, is the marker tracked?";
		return 0;
	}
	he::Selection vq = he::select_vq(p->as, o.max_pairs, o.seed);
	p->probe = he::motion_stats(vq.moves);
	p->sel = o.select == HE_SELECT_ALL ? he::select_consecutive(p->as, o.max_pairs) : vq;
	p->used = o.select == HE_SELECT_ALL ? he::motion_stats(p->sel.moves) : p->probe;
	p->prep_ms = now_ms() - p->t0_ms;
	return 0;
}

// t_X by weighted least squares of (R_A - I) t = s R_X t_B - t_A at fixed s.
Eigen::Vector3d translation_at_scale(const std::vector<he::Movement> &mv, const Eigen::Matrix3d &R,
                                     double s)
{
	Eigen::Matrix3d N = Eigen::Matrix3d::Zero();
	Eigen::Vector3d b = Eigen::Vector3d::Zero();
	for (const he::Movement &m : mv) {
		Eigen::Matrix3d C = m.A.R - Eigen::Matrix3d::Identity();
		Eigen::Vector3d y = s * R * m.B.t - m.A.t;
		N += m.weight * C.transpose() * C;
		b += m.weight * C.transpose() * y;
	}
	return N.ldlt().solve(b);
}

// Runs a relative-movement method with the scale policy of the options:
// standard methods under scale estimation get the scale of SCALE_METHOD
// first; extended methods under a fixed scale keep their rotation and have
// t_X re-solved at the fixed scale.
he::Estimate run_relative(const he_solve_options &o, const he::MethodInfo *mi,
                          const std::vector<he::Movement> &mv)
{
	he::MethodOptions mo;
	mo.scale_fixed = o.scale_fixed;
	if (o.scale_estimate && !mi->estimates_scale) {
		const he::MethodInfo *sm = he::find_method(SCALE_METHOD);
		he::Estimate se = sm ? sm->fn(mv, mo) : he::Estimate();
		if (!se.ok) {
			se.ok = false;
			se.why = "scale for a standard method: " +
			         (sm ? se.why : std::string("no ") + SCALE_METHOD);
			return se;
		}
		mo.scale_fixed = se.scale;
	}
	he::Estimate e = mi->fn(mv, mo);
	if (!e.ok) {
		return e;
	}
	if (!mi->estimates_scale) {
		e.scale = mo.scale_fixed;
	} else if (!o.scale_estimate) {
		e.scale = o.scale_fixed;
		e.X.t = translation_at_scale(mv, e.X.R, e.scale);
	}
	return e;
}

// The hand movement of m re-interpolated at the eye instants + d (unchanged
// where the hand cannot be interpolated there).
void shift_hand(const Prepared &p, double d, double max_gap_s, he::Movement *m)
{
	he_pose a, b;
	if (he_interp_pose(p.hand.data(), p.hand.size(), p.as.t[m->i] + d, max_gap_s, &a) != 0 ||
	    he_interp_pose(p.hand.data(), p.hand.size(), p.as.t[m->j] + d, max_gap_s, &b) != 0) {
		return;
	}
	m->A = he::rigid_between(he::pose_rigid(a), he::pose_rigid(b));
}

// Bootstrap covariance of a method's estimate: the movements resampled with
// replacement and, with an estimated offset, the hand re-associated at an
// offset drawn from its uncertainty (N(d, sigma_d)); the method rerun;
// deviations from the full-data estimate (rotation vector, translation,
// relative scale) averaged in outer products.
void bootstrap_sigma(const he_solve_options &o, const Prepared &p, const he::MethodInfo *mi,
                     const std::vector<he::Movement> &mv, const he::Estimate &e, he_result *r)
{
	int runs = mi->linear ? BOOT_RUNS_LINEAR : BOOT_RUNS_NONLINEAR;
	std::mt19937 rng(o.seed * 2654435761u + 17);
	std::uniform_int_distribution<size_t> pick(0, mv.size() - 1);
	std::normal_distribution<double> gauss(0, 1);
	Eigen::Matrix3d cr = Eigen::Matrix3d::Zero(), ct = Eigen::Matrix3d::Zero();
	double cs = 0;
	int ok = 0;
	std::vector<he::Movement> rs(mv.size());
	for (int b = 0; b < runs; b++) {
		double db = p.d + (o.time_offset_auto ? p.sigma_d * gauss(rng) : 0);
		for (size_t k = 0; k < mv.size(); k++) {
			rs[k] = mv[pick(rng)];
			if (db != p.d) {
				shift_hand(p, db, o.max_gap_s, &rs[k]);
			}
		}
		he::Estimate eb = run_relative(o, mi, rs);
		if (!eb.ok) {
			continue;
		}
		Eigen::Vector3d dr = he::so3_log(e.X.R.transpose() * eb.X.R);
		Eigen::Vector3d dt = eb.X.t - e.X.t;
		cr += dr * dr.transpose();
		ct += dt * dt.transpose();
		cs += (eb.scale / e.scale - 1) * (eb.scale / e.scale - 1);
		ok++;
	}
	if (ok < 2) {
		r->sigma_rot_deg = r->sigma_trans_mm = INFINITY;
		return;
	}
	r->sigma_rot_deg = std::sqrt(cr.trace() / ok) * RAD2DEG;
	r->sigma_trans_mm = std::sqrt(ct.trace() / ok) * 1e3;
	r->sigma_scale_rel = o.scale_estimate ? std::sqrt(cs / ok) : 0;
}

// Everything of a computed result but sigma, offset and the method; the
// gate runs after sigma is known.
void finish_result(const he_solve_options &o, const Prepared &p, const he::Assoc &as,
                   const he::Rigid &X, double scale, he_result *r)
{
	he::Residual res = he::paper_residual(as, X, scale, o.seed, &p.hand_noise, &p.eye_noise);
	r->status = HE_STATUS_OK;
	r->residual_pred_rot_deg = res.pred_rot_deg;
	r->residual_pred_trans_rel = res.pred_trans_rel;
	r->noise_hand_rot_deg = p.hand_noise.ok ? p.hand_noise.rot_sigma_deg() : 0;
	r->noise_eye_rot_deg = p.eye_noise.ok ? p.eye_noise.rot_sigma_deg() : 0;
	he::gate_residual_limits(o, r);
	r->scale_m_per_eye_unit = scale;
	r->residual_rot_deg = res.rot_deg;
	r->residual_trans_rel = res.trans_rel;
	r->residual_pairs = res.pairs;
	r->residual_excluded = res.excluded;
	r->t_first = as.t.empty() ? 0 : as.t.front();
	r->t_last = as.t.empty() ? 0 : as.t.back();
	r->hand_refused = as.refused;
	r->motion_rot_deg = p.used.median_rot_deg;
	r->motion_axis_spread_deg = p.used.axis_spread_deg;
	r->motion_info_min = p.used.info_min;
	r->time_offset_peak = p.peak;
	he::result_set_transform(r, X);
	if (res.pairs == 0) {
		r->status = HE_STATUS_FAILED;
		snprintf(r->reason, sizeof(r->reason),
		         "no relative movement long enough to measure the residual: move the scope "
		         "more");
		return;
	}
}

// A relative-movement method on the prepared data (or, without sigma, the
// initialiser of joint).
void solve_relative(const he_solve_options &o, const Prepared &p, const char *name, he_result *r,
                    he::Estimate *ret_e, bool want_sigma)
{
	fail_result(r, name, "");
	double t0 = now_ms();
	const he::MethodInfo *mi = he::find_method(name);
	if (!mi) {
		fail_result(r, name, std::string("method ") + name + " is not built in");
		return;
	}
	r->pairs_used = static_cast<int>(p.sel.moves.size());
	r->time_offset_s = p.d;
	if (p.sel.moves.size() < 2) {
		fail_result(r, name, "fewer than 2 usable relative movements: move the scope more");
		return;
	}
	he::Estimate e = run_relative(o, mi, p.sel.moves);
	if (!e.ok) {
		fail_result(r, name, name + std::string(": ") + e.why);
		r->pairs_used = static_cast<int>(p.sel.moves.size());
		r->time_offset_s = p.d;
		return;
	}
	finish_result(o, p, p.as, e.X, e.scale, r);
	if (want_sigma) {
		bootstrap_sigma(o, p, mi, p.sel.moves, e, r);
	}
	r->time_offset_s = p.d;
	r->sigma_time_offset_s = o.time_offset_auto ? p.sigma_d : 0;
	r->pairs_used = static_cast<int>(p.sel.moves.size());
	r->outliers = p.sel.inconsistent;
	if (r->status == HE_STATUS_OK) {
		he::gate_apply(o, p.probe, r);
	}
	if (ret_e) {
		*ret_e = e;
	}
	r->elapsed_ms = now_ms() - t0;
}

// Sigma fields from the joint covariance [rotvec, t, scale, offset].
void joint_sigma(const he_solve_options &o, const he::JointResult &jr, he_result *r)
{
	r->sigma_rot_deg = std::sqrt(jr.cov.block<3, 3>(0, 0).trace()) * RAD2DEG;
	r->sigma_trans_mm = std::sqrt(jr.cov.block<3, 3>(3, 3).trace()) * 1e3;
	r->sigma_scale_rel = o.scale_estimate ? std::sqrt(jr.cov(6, 6)) / jr.scale : 0;
	r->sigma_time_offset_s = o.time_offset_auto ? std::sqrt(jr.cov(7, 7)) : 0;
}

// The best method: initialise with a relative-movement method, refine jointly.
void solve_joint(const he_solve_options &o, const Prepared &p, he_result *r)
{
	double t0 = now_ms();
	he::Estimate init;
	he_result first;
	for (const char *const *m = INIT_METHODS; *m; m++) {
		solve_relative(o, p, *m, r, &init, false);
		if (r->status != HE_STATUS_FAILED) {
			break;
		}
		if (m == INIT_METHODS) {
			first = *r;
		}
	}
	bool from_identity = r->status == HE_STATUS_FAILED;
	if (from_identity) {
		/* Every initialiser refused (e.g. a coarse offset far enough off
		 * that the relative movements disagree). joint_refine only needs a
		 * start rotation and converges from the identity; the gate below
		 * still judges what it finds. */
		init = he::Estimate{};
		init.ok = true;
	}
	he::JointOptions jo;
	jo.estimate_scale = o.scale_estimate;
	jo.scale_fixed = o.scale_fixed;
	jo.estimate_offset = o.time_offset_auto;
	jo.offset_init = p.d;
	jo.offset_range = o.time_offset_range_s;
	jo.max_gap_s = o.max_gap_s;
	jo.seed = o.seed;
	he::JointResult jr = he::joint_refine(p.hand, p.eye, init, jo);
	if (!jr.ok && from_identity) {
		*r = first; /* the preferred initialiser's reason */
		snprintf(r->method, sizeof(r->method), "%s", JOINT_NAME);
		return;
	}
	if (!jr.ok) {
		fail_result(r, JOINT_NAME, "joint refinement: " + jr.why);
		return;
	}
	he::Assoc as = he::associate(p.hand, p.eye, jr.offset, o.max_gap_s);
	fail_result(r, JOINT_NAME, "");
	finish_result(o, p, as, jr.X, jr.scale, r);
	joint_sigma(o, jr, r);
	r->time_offset_s = jr.offset;
	r->pairs_used = jr.used;
	r->outliers = jr.outliers;
	if (r->status == HE_STATUS_OK) {
		he::gate_apply(o, p.probe, r);
	}
	r->elapsed_ms = now_ms() - t0;
}

// A refused result under a fixed offset: if the data's own offset (the
// angular-speed correlation around the given one) differs from it by more
// than its uncertainty, that is the cause to name: the movements of hand and
// eye were paired at the wrong instants.
void check_fixed_offset(const he_solve_options &o, const Prepared &p, he_result *r)
{
	he::OffsetOptions oo;
	oo.centre = o.time_offset_s;
	oo.range = o.time_offset_range_s;
	oo.max_gap_s = o.max_gap_s;
	he::OffsetResult orr = he::estimate_offset(p.hand, p.eye, oo);
	if (!orr.ok || std::fabs(orr.d - o.time_offset_s) <=
	                   std::max(FIXED_OFFSET_SIGMAS * orr.sigma, FIXED_OFFSET_MIN_S)) {
		return;
	}
	snprintf(r->reason, sizeof(r->reason),
	         "the time offset given (%.3f s) is not the data's (%.3f +- %.3f s, angular-speed "
	         "correlation %.2f): hand and eye movements are paired at the wrong instants; "
	         "use --time-offset auto or correct the offset",
	         o.time_offset_s, orr.d, orr.sigma, orr.peak);
}

// One method on prepared data; elapsed_ms includes the shared preparation.
void solve_one(const he_solve_options &o, const Prepared &p, const char *name, he_result *r)
{
	double t0 = now_ms();
	if (!p.fail.empty()) {
		fail_result(r, name ? name : JOINT_NAME, p.fail);
	} else if (!name || !strcmp(name, JOINT_NAME)) {
		solve_joint(o, p, r);
	} else {
		solve_relative(o, p, name, r, nullptr, true);
	}
	if (p.fail.empty()) {
		he_result m = *r;
		m.pairs_used = static_cast<int>(p.sel.moves.size());
		if (!he::gate_motion_ok(o, p.probe, &m)) {
			r->status = m.status;
			memcpy(r->reason, m.reason, sizeof(r->reason));
		}
	}
	if (r->status != HE_STATUS_OK && !o.time_offset_auto) {
		check_fixed_offset(o, p, r);
	}
	r->elapsed_ms = now_ms() - t0 + p.prep_ms;
}

bool options_valid(const he_solve_options &o)
{
	return known_method(o.method) && o.max_pairs >= 2 && o.max_gap_s > 0 &&
	       std::isfinite(o.max_gap_s) && std::isfinite(o.time_offset_s) &&
	       o.time_offset_range_s >= 0 && std::isfinite(o.time_offset_range_s) &&
	       (o.scale_estimate || (o.scale_fixed > 0 && std::isfinite(o.scale_fixed))) &&
	       (o.select == HE_SELECT_VQ || o.select == HE_SELECT_ALL) &&
	       o.gate_residual_noise_factor >= 0 && std::isfinite(o.gate_residual_noise_factor);
}

} // namespace

extern "C" void he_free(void *ptr)
{
	free(ptr);
}

extern "C" void he_solve_options_init(he_solve_options *o)
{
	if (!o) {
		return;
	}
	memset(o, 0, sizeof(*o));
	o->method = nullptr;
	o->time_offset_auto = 1;
	o->time_offset_s = 0;
	o->time_offset_range_s = 0.5;
	o->scale_estimate = 1;
	o->scale_fixed = 1;
	o->select = HE_SELECT_VQ;
	o->max_pairs = 200;
	o->max_gap_s = 0.1;
	o->seed = 1;
	o->gate_min_pairs = GATE_MIN_PAIRS;
	o->gate_min_rot_deg = GATE_MIN_ROT_DEG;
	o->gate_min_axis_angle_deg = GATE_MIN_AXIS_DEG;
	o->gate_max_residual_rot_deg = GATE_MAX_RES_ROT_DEG;
	o->gate_max_residual_trans_rel = GATE_MAX_RES_TRANS_REL;
	o->gate_max_sigma_rot_deg = GATE_MAX_SIGMA_ROT_DEG;
	o->gate_max_sigma_trans_mm = GATE_MAX_SIGMA_TRANS_MM;
	o->gate_residual_noise_factor = GATE_RESIDUAL_NOISE_FACTOR;
}

extern "C" const char *const *he_method_names(void)
{
	return METHOD_NAMES;
}

extern "C" he_solver *he_solver_new(const he_solve_options *opt)
{
	try {
		he_solve_options o;
		he_solve_options_init(&o);
		if (opt) {
			o = *opt;
		}
		if (!options_valid(o)) {
			return nullptr;
		}
		he_solver *s = new (std::nothrow) he_solver;
		if (!s) {
			return nullptr;
		}
		s->opt = o;
		return s;
	} catch (...) {
		return nullptr;
	}
}

extern "C" void he_solver_free(he_solver *s)
{
	delete s;
}

extern "C" const char *he_solver_errmsg(const he_solver *s)
{
	return s ? s->err.c_str() : "";
}

extern "C" int he_solve(he_solver *s, const he_pose *hand, size_t n_hand, const he_pose *eye,
                        size_t n_eye, he_result *ret)
{
	if (!s || !ret) {
		return -EINVAL;
	}
	return he::capi_guard(s->err, "internal error", [&]() {
		s->err.clear();
		Prepared p;
		int rc = prepare(s->opt, hand, n_hand, eye, n_eye, &p, &s->err);
		if (rc < 0) {
			return rc;
		}
		he_result r;
		solve_one(s->opt, p, s->opt.method, &r);
		*ret = r;
		return 0;
	});
}

extern "C" int he_solve_all(he_solver *s, const he_pose *hand, size_t n_hand, const he_pose *eye,
                            size_t n_eye, he_result *ret_results, size_t cap, size_t *ret_n)
{
	if (!s || (!ret_results && cap) || !ret_n) {
		return -EINVAL;
	}
	return he::capi_guard(s->err, "internal error", [&]() {
		s->err.clear();
		Prepared p;
		int rc = prepare(s->opt, hand, n_hand, eye, n_eye, &p, &s->err);
		if (rc < 0) {
			return rc;
		}
		std::vector<he_result> out;
		for (const char *const *m = METHOD_NAMES; *m && out.size() < cap; m++) {
			he_result r;
			solve_one(s->opt, p, m == METHOD_NAMES ? nullptr : *m, &r);
			out.push_back(r);
		}
		for (size_t k = 0; k < out.size(); k++) {
			ret_results[k] = out[k];
		}
		*ret_n = out.size();
		return 0;
	});
}

// ---------------------------------------------------------------- JSON

namespace
{

// Appends to a fixed buffer; remembers overflow.
struct JsonOut {
	char *buf;
	size_t len, pos = 0;
	bool full = false;

	void put(const char *fmt, ...) __attribute__((format(printf, 2, 3)))
	{
		if (full) {
			return;
		}
		va_list ap;
		va_start(ap, fmt);
		int n = vsnprintf(buf + pos, len - pos, fmt, ap);
		va_end(ap);
		if (n < 0 || static_cast<size_t>(n) >= len - pos) {
			full = true;
			return;
		}
		pos += n;
	}

	// A number; JSON has no NaN or infinity, they are written as null.
	void num(double v)
	{
		if (std::isfinite(v)) {
			put("%.12g", v);
		} else {
			put("null");
		}
	}

	// A string with JSON escapes.
	void str(const char *s)
	{
		put("\"");
		for (; *s; s++) {
			unsigned char c = static_cast<unsigned char>(*s);
			if (c == '"' || c == '\\') {
				put("\\%c", c);
			} else if (c < 0x20) {
				put("\\u%04x", c);
			} else {
				put("%c", c);
			}
		}
		put("\"");
	}

	void vec(const double *v, int n)
	{
		put("[");
		for (int k = 0; k < n; k++) {
			put(k ? ", " : "");
			num(v[k]);
		}
		put("]");
	}
};

const char *status_name(int st)
{
	switch (st) {
	case HE_STATUS_OK:
		return "ok";
	case HE_STATUS_REJECTED:
		return "rejected";
	default:
		return "failed";
	}
}

// The fields of one result (without the braces).
void json_fields(JsonOut &j, const he_result &r)
{
	j.put("\"status\": ");
	j.str(status_name(r.status));
	j.put(", \"reason\": ");
	j.str(r.reason);
	j.put(", \"method\": ");
	j.str(r.method);
	j.put(", \"T_marker_camera\": [");
	for (int i = 0; i < 4; i++) {
		j.put(i ? ", " : "");
		j.vec(r.T_marker_camera[i], 4);
	}
	j.put("], \"q_marker_camera\": ");
	j.vec(r.q_marker_camera, 4);
	j.put(", \"t_marker_camera_m\": ");
	j.vec(r.t_marker_camera_m, 3);
	j.put(", \"scale_m_per_eye_unit\": ");
	j.num(r.scale_m_per_eye_unit);
	j.put(", \"time_offset_s\": ");
	j.num(r.time_offset_s);
	j.put(", \"residual\": {\"rot_deg\": ");
	j.num(r.residual_rot_deg);
	j.put(", \"trans_rel\": ");
	j.num(r.residual_trans_rel);
	j.put(", \"pairs\": %d, \"excluded\": %d", r.residual_pairs, r.residual_excluded);
	j.put(", \"predicted_rot_deg\": ");
	j.num(r.residual_pred_rot_deg);
	j.put(", \"predicted_trans_rel\": ");
	j.num(r.residual_pred_trans_rel);
	j.put(", \"limit_rot_deg\": ");
	j.num(r.residual_limit_rot_deg);
	j.put(", \"limit_trans_rel\": ");
	j.num(r.residual_limit_trans_rel);
	j.put("}, \"noise\": {\"hand_rot_deg\": ");
	j.num(r.noise_hand_rot_deg);
	j.put(", \"eye_rot_deg\": ");
	j.num(r.noise_eye_rot_deg);
	j.put("}");
	j.put(", \"sigma\": {\"rot_deg\": ");
	j.num(r.sigma_rot_deg);
	j.put(", \"trans_mm\": ");
	j.num(r.sigma_trans_mm);
	j.put(", \"scale_rel\": ");
	j.num(r.sigma_scale_rel);
	j.put(", \"time_offset_s\": ");
	j.num(r.sigma_time_offset_s);
	j.put("}, \"pairs_used\": %d, \"outliers\": %d, \"elapsed_ms\": ", r.pairs_used,
	      r.outliers);
	j.num(r.elapsed_ms);
	j.put(", \"t_first\": ");
	j.put("%.6f", r.t_first);
	j.put(", \"t_last\": ");
	j.put("%.6f", r.t_last);
	j.put(", \"motion\": {\"rot_deg\": ");
	j.num(r.motion_rot_deg);
	j.put(", \"axis_spread_deg\": ");
	j.num(r.motion_axis_spread_deg);
	j.put(", \"info_min\": ");
	j.num(r.motion_info_min);
	j.put("}, \"hand_refused\": %d, \"time_offset_peak\": ", r.hand_refused);
	j.num(r.time_offset_peak);
	if (r.refined || r.refine_note[0]) {
		j.put(", \"refine\": {\"applied\": %s, \"note\": ", r.refined ? "true" : "false");
		j.str(r.refine_note);
		j.put(", \"shift_deg\": ");
		j.num(r.refine_shift_deg);
		j.put(", \"shift_mm\": ");
		j.num(r.refine_shift_mm);
		j.put(", \"rms_px\": ");
		j.num(r.refine_rms_px);
		j.put(", \"f_px\": ");
		j.num(r.refine_f_px);
		j.put(", \"readout_ms\": ");
		j.num(r.refine_readout_s * 1e3);
		j.put(", \"frames\": %d, \"observations\": %d}", r.refine_frames,
		      r.refine_observations);
	}
}

} // namespace

extern "C" int he_result_to_json(const he_result *r, const he_result *all, size_t n_all, char *buf,
                                 size_t len)
{
	if (!r || !buf || len == 0) {
		return -EINVAL;
	}
	try {
		JsonOut j{buf, len};
		j.put("{");
		json_fields(j, *r);
		if (all && n_all > 0) {
			j.put(", \"all\": [");
			for (size_t k = 0; k < n_all; k++) {
				j.put(k ? ", {" : "{");
				json_fields(j, all[k]);
				j.put("}");
			}
			j.put("]");
		}
		j.put("}");
		if (j.full) {
			buf[0] = '\0';
			return -ENOSPC;
		}
		return static_cast<int>(j.pos);
	} catch (...) {
		buf[0] = '\0';
		return -EIO;
	}
}

// bench_handeye.cc: the hand-eye benchmark of issue 2 (make bench).
//
// Scenario (he::sim): 20 s hand-held endoscope motion, free or pivoting about
// a trocar; hand 60 Hz with 0.1 mm / 0.05 deg noise, eye 25 Hz with 0.2 deg
// and SfM-like translation noise (rotation error turned about the viewed
// scene point, plus 0.1 mm) in a random similarity frame (eye units
// 1e-3..1e3 m); lever arm 0.2-0.4 m; clean or 5 % gross outlier eye poses;
// time offset up to +-0.3 s; 0.3 ms clock jitter. SEEDS seeds per kind.
//
// Per run, side by side:
//  - joint: the product's best method through the C API, he_solve with the
//    defaults (told neither scale nor offset);
//  - every relative-movement method of method_table(), on the product's
//    data path: offset by angular-speed correlation (he::estimate_offset,
//    NOT the true offset), hand associated at it, vq selection of 200
//    movements; the standard methods get the scale of dq-scale-sep first
//    (the paper's scale-separated use, as he_solve does);
//  - OpenCV's cv::calibrateHandEye, all five methods, GIVEN the true scale
//    and offset, on OPENCV_POSES evenly spaced eye poses (it forms all pairs);
//  - the reference: a joint least-squares fit with the TRUE noise model (the
//    6x6 covariance of the residuals at the true parameters) and the true
//    inliers, for the translation floor.
// Medians per kind; times are the fastest of TIME_REPS runs (the machine is
// shared), medians over seeds. Then one PASS/FAIL line per floor.
#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <map>
#include <opencv2/calib3d.hpp>
#include <string>
#include <vector>

#include "handeye.h"
#include "joint.hh"
#include "methods.hh"
#include "pipeline.hh"
#include "sim/motion.hh"

using namespace he;

namespace
{

constexpr int SEEDS = 10;         // per kind (the issue asks for at least 8)
constexpr int OPENCV_POSES = 100; // 4950 pairs
constexpr int MAX_PAIRS = 200;
constexpr int TIME_REPS = 3;
constexpr int TIMING_EYE_POSES = 200;
constexpr double DEG = M_PI / 180;
// Floors (issue 2).
constexpr double OUTLIER_ROT_FACTOR = 1.0 / 3;
constexpr double TRANS_REF_FACTOR = 1.3;
constexpr double RMS_MIN = 0.7, RMS_MAX = 1.5;
constexpr double SCALE_FLOOR = 0.015;
constexpr double OFFSET_FLOOR = 0.005;
constexpr double JOINT_MS = 50, LINEAR_MS = 5;

// CPU time of the process (the machine running make bench may be shared:
// wall time would measure the neighbours).
double now_ms()
{
	struct timespec ts;
	clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
	return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

double median(std::vector<double> v)
{
	if (v.empty()) {
		return NAN;
	}
	std::sort(v.begin(), v.end());
	size_t n = v.size();
	return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

double rot_err_deg(const Eigen::Matrix3d &A, const Eigen::Matrix3d &B)
{
	return Eigen::AngleAxisd(A.transpose() * B).angle() / DEG;
}

// One method's errors on one run.
struct Row {
	double rot = NAN, trans = NAN, scale = NAN, offset = NAN, ms = NAN;
	double z_rot = NAN, z_trans = NAN; // error / sigma (joint)
	bool ok = false;
};

struct Kind {
	const char *name;
	sim::MotionKind motion;
	double outliers;
};

const Kind KINDS[] = {
    {"free, clean", sim::MotionKind::free, 0},
    {"trocar, clean", sim::MotionKind::trocar, 0},
    {"free, 5% outliers", sim::MotionKind::free, 0.05},
    {"trocar, 5% outliers", sim::MotionKind::trocar, 0.05},
};

const char *const OPENCV_NAMES[] = {"cv-tsai", "cv-park", "cv-horaud", "cv-andreff",
                                    "cv-daniilidis"};
const cv::HandEyeCalibrationMethod OPENCV_METHODS[] = {
    cv::CALIB_HAND_EYE_TSAI, cv::CALIB_HAND_EYE_PARK, cv::CALIB_HAND_EYE_HORAUD,
    cv::CALIB_HAND_EYE_ANDREFF, cv::CALIB_HAND_EYE_DANIILIDIS};

sim::Streams make(const Kind &k, unsigned seed, double duration)
{
	sim::MotionOptions mo;
	mo.kind = k.motion;
	mo.seed = seed;
	mo.duration_s = duration;
	sim::Motion m(mo);
	sim::StreamOptions so;
	so.seed = seed;
	so.outlier_fraction = k.outliers;
	so.time_offset_s = 0.3 * std::sin(1.7 * seed + 0.4);
	return sim::make_streams(m, so);
}

Row errors(const sim::Streams &s, const Rigid &X, double scale, double offset)
{
	Row r;
	r.rot = rot_err_deg(s.X.R, X.R);
	r.trans = (X.t - s.X.t).norm() * 1e3;
	r.scale = std::fabs(scale / s.scale_m_per_eye_unit - 1);
	r.offset = std::fabs(offset - s.time_offset_s) * 1e3;
	r.ok = std::isfinite(r.rot) && std::isfinite(r.trans);
	return r;
}

// joint through the C API (defaults: estimate scale and offset).
Row run_joint(const sim::Streams &s, double *ret_ms)
{
	he_solve_options o;
	he_solve_options_init(&o);
	o.method = "joint";
	he_solver *sv = he_solver_new(&o);
	he_result res;
	double best = INFINITY;
	int rc = -1;
	for (int k = 0; k < TIME_REPS; k++) {
		double t0 = now_ms();
		rc = he_solve(sv, s.hand.data(), s.hand.size(), s.eye.data(), s.eye.size(), &res);
		best = std::min(best, now_ms() - t0);
	}
	he_solver_free(sv);
	*ret_ms = best;
	Row r;
	if (rc != 0 || res.status == HE_STATUS_FAILED) {
		return r;
	}
	Rigid X;
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			X.R(i, j) = res.T_marker_camera[i][j];
		}
		X.t[i] = res.T_marker_camera[i][3];
	}
	r = errors(s, X, res.scale_m_per_eye_unit, res.time_offset_s);
	r.ms = best;
	r.z_rot = r.rot / res.sigma_rot_deg;
	r.z_trans = r.trans / res.sigma_trans_mm;
	return r;
}

// joint_refine directly, on the joint module's own helpers: offset by
// angular-speed correlation (joint_offset_by_correlation), the linear
// initialiser on random movements, then the refinement.
Row run_joint_direct(const sim::Streams &s, unsigned seed, double *ret_refine_ms)
{
	double best = INFINITY, best_refine = INFINITY;
	JointResult jr;
	for (int k = 0; k < TIME_REPS; k++) {
		double t0 = now_ms(), d0 = 0;
		if (joint_offset_by_correlation(s.hand, s.eye, 0, 0.5, &d0) != 0) {
			d0 = 0;
		}
		std::vector<Movement> mv =
		    joint_movements(s.hand, s.eye, d0, 0.1, MAX_PAIRS, 10 * DEG, seed);
		Estimate init = joint_linear_init(mv);
		JointOptions jo;
		jo.offset_init = d0;
		double t1 = now_ms();
		jr = joint_refine(s.hand, s.eye, init, jo);
		best = std::min(best, now_ms() - t0);
		best_refine = std::min(best_refine, now_ms() - t1);
	}
	*ret_refine_ms = best_refine;
	Row r = jr.ok ? errors(s, jr.X, jr.scale, jr.offset) : Row();
	r.ms = best;
	if (jr.ok) {
		r.z_rot = r.rot / (std::sqrt(jr.cov.block<3, 3>(0, 0).trace()) / DEG);
		r.z_trans = r.trans / (std::sqrt(jr.cov.block<3, 3>(3, 3).trace()) * 1e3);
	}
	return r;
}

// The reference: true noise model, true inliers.
Row run_reference(const sim::Streams &s)
{
	JointOptions jo;
	std::vector<Eigen::Matrix<double, 6, 1>> res =
	    joint_residuals(s.hand, s.eye, s.X, s.scale_m_per_eye_unit, s.time_offset_s,
	                    s.R_world_tracker, s.t_world, jo);
	Eigen::Matrix<double, 6, 6> C = Eigen::Matrix<double, 6, 6>::Zero();
	int n = 0;
	jo.inliers.assign(s.eye.size(), 0);
	for (size_t i = 0; i < res.size(); i++) {
		if (!s.eye_outlier[i] && res[i].allFinite()) {
			C += res[i] * res[i].transpose();
			jo.inliers[i] = 1;
			n++;
		}
	}
	jo.noise_given = true;
	jo.noise_cov = C / n;
	jo.offset_init = s.time_offset_s;
	Estimate init;
	init.X = s.X;
	init.scale = s.scale_m_per_eye_unit;
	init.ok = true;
	double t0 = now_ms();
	JointResult jr = joint_refine(s.hand, s.eye, init, jo);
	Row r = jr.ok ? errors(s, jr.X, jr.scale, jr.offset) : Row();
	r.ms = now_ms() - t0;
	return r;
}

// Every relative-movement method on the product's data path.
void run_relative(const sim::Streams &s, unsigned seed, std::map<std::string, Row> *rows)
{
	OffsetOptions oo;
	OffsetResult off = estimate_offset(s.hand, s.eye, oo);
	double d = off.ok ? off.d : 0;
	Assoc as = associate(s.hand, s.eye, d, oo.max_gap_s);
	Selection sel = select_vq(as, MAX_PAIRS, seed);
	MethodOptions mo;
	const MethodInfo *sm = find_method("dq-scale-sep");
	Estimate se = sm ? sm->fn(sel.moves, mo) : Estimate();
	for (const MethodInfo *mi = method_table(); mi && mi->name; mi++) {
		MethodOptions o = mo;
		if (!mi->estimates_scale) {
			o.scale_fixed = se.ok ? se.scale : 1;
		}
		Estimate e;
		double best = INFINITY;
		for (int k = 0; k < TIME_REPS; k++) {
			double t0 = now_ms();
			e = mi->fn(sel.moves, o);
			best = std::min(best, now_ms() - t0);
		}
		Row r;
		if (e.ok) {
			r = errors(s, e.X, mi->estimates_scale ? e.scale : o.scale_fixed, d);
		}
		r.ms = best;
		(*rows)[mi->name] = r;
	}
}

// OpenCV's five methods, given the true scale and offset.
void run_opencv(const sim::Streams &s, std::map<std::string, Row> *rows)
{
	std::vector<cv::Mat> Rg, tg, Rc, tc;
	size_t step = std::max<size_t>(1, s.eye.size() / OPENCV_POSES);
	for (size_t i = 0; i < s.eye.size() && Rg.size() < (size_t)OPENCV_POSES; i += step) {
		he_pose h;
		if (he_interp_pose(s.hand.data(), s.hand.size(), s.eye[i].t + s.time_offset_s, 0.1,
		                   &h) != 0) {
			continue;
		}
		Rigid H = sim::from_pose(h), E = sim::from_pose(s.eye[i]);
		E.t *= s.scale_m_per_eye_unit;
		Rigid Ei = sim::inverse(E);
		cv::Mat a(3, 3, CV_64F), b(3, 1, CV_64F), c(3, 3, CV_64F), e(3, 1, CV_64F);
		for (int r = 0; r < 3; r++) {
			for (int q = 0; q < 3; q++) {
				a.at<double>(r, q) = H.R(r, q);
				c.at<double>(r, q) = Ei.R(r, q);
			}
			b.at<double>(r) = H.t[r];
			e.at<double>(r) = Ei.t[r];
		}
		Rg.push_back(a);
		tg.push_back(b);
		Rc.push_back(c);
		tc.push_back(e);
	}
	for (int m = 0; m < 5; m++) {
		cv::Mat R, t;
		double best = INFINITY;
		try {
			for (int k = 0; k < TIME_REPS; k++) {
				double t0 = now_ms();
				cv::calibrateHandEye(Rg, tg, Rc, tc, R, t, OPENCV_METHODS[m]);
				best = std::min(best, now_ms() - t0);
			}
		} catch (const cv::Exception &) {
			(*rows)[OPENCV_NAMES[m]] = Row(); // counted as failed
			continue;
		}
		Rigid X;
		for (int r = 0; r < 3; r++) {
			for (int q = 0; q < 3; q++) {
				X.R(r, q) = R.at<double>(r, q);
			}
			X.t[r] = t.at<double>(r);
		}
		Row row = errors(s, X, s.scale_m_per_eye_unit, s.time_offset_s);
		row.scale = 0; // given
		row.offset = 0;
		row.ms = best;
		(*rows)[OPENCV_NAMES[m]] = row;
	}
}

struct Stats {
	std::map<std::string, std::vector<Row>> by_method;
};

void print_table(const char *title, const std::vector<std::string> &order, const Stats &st)
{
	printf("\n### %s (%d seeds, medians)\n\n", title, SEEDS);
	printf("| method | rot (deg) | trans (mm) | scale err (%%) | offset err (ms) | time (ms) | "
	       "failed |\n|---|---|---|---|---|---|---|\n");
	for (const std::string &m : order) {
		auto it = st.by_method.find(m);
		if (it == st.by_method.end()) {
			continue;
		}
		std::vector<double> r, t, s, o, ms;
		int failed = 0;
		for (const Row &x : it->second) {
			if (!x.ok) {
				failed++;
				continue;
			}
			r.push_back(x.rot);
			t.push_back(x.trans);
			s.push_back(100 * x.scale);
			o.push_back(x.offset);
			ms.push_back(x.ms);
		}
		printf("| %s | %.4f | %.3f | %.3f | %.2f | %.2f | %d |\n", m.c_str(), median(r),
		       median(t), median(s), median(o), median(ms), failed);
	}
}

double med_of(const Stats &st, const std::string &m, double Row::*f)
{
	std::vector<double> v;
	auto it = st.by_method.find(m);
	if (it == st.by_method.end()) {
		return NAN;
	}
	for (const Row &x : it->second) {
		if (x.ok) {
			v.push_back(x.*f);
		}
	}
	return median(v);
}

int check(bool ok, const char *fmt, double a, double b)
{
	fflush(stdout);
	printf("%s: ", ok ? "PASS" : "FAIL");
	printf(fmt, a, b);
	printf("\n");
	return ok ? 0 : 1;
}

} // namespace

// Accumulates error/sigma and the worst scale/offset errors of a variant.
struct Tally {
	double zr2 = 0, zt2 = 0, max_scale = 0, max_off = 0;
	int n = 0, failed = 0;
	void add(const Row &r)
	{
		if (!r.ok) {
			failed++;
			return;
		}
		zr2 += r.z_rot * r.z_rot;
		zt2 += r.z_trans * r.z_trans;
		max_scale = std::max(max_scale, r.scale);
		max_off = std::max(max_off, r.offset);
		n++;
	}
};

int check_tally(const char *name, const Tally &t)
{
	printf("\n### %s over all runs (%d ok, %d failed)\n\n", name, t.n, t.failed);
	double rms_r = std::sqrt(t.zr2 / t.n), rms_t = std::sqrt(t.zt2 / t.n);
	int f = 0;
	f += check(rms_r >= RMS_MIN && rms_r <= RMS_MAX,
	           "RMS(rotation error/sigma) %.2f in [0.7, %.1f]", rms_r, RMS_MAX);
	f += check(rms_t >= RMS_MIN && rms_t <= RMS_MAX,
	           "RMS(translation error/sigma) %.2f in [0.7, %.1f]", rms_t, RMS_MAX);
	f += check(t.max_scale < SCALE_FLOOR && t.failed == 0,
	           "scale error on every seed (no failure): max %.3f %% < %.1f %%",
	           100 * t.max_scale, 100 * SCALE_FLOOR);
	f += check(t.max_off < OFFSET_FLOOR * 1e3 && t.failed == 0,
	           "offset error on every seed (no failure): max %.2f ms < %.0f ms", t.max_off,
	           OFFSET_FLOOR * 1e3);
	return f;
}

// Rotation and translation floors of one kind for a joint variant.
int check_kind(const Kind &k, const Stats &st, const char *variant)
{
	double jr = med_of(st, variant, &Row::rot), best_cv = INFINITY;
	for (const char *n : OPENCV_NAMES) {
		best_cv = std::min(best_cv, med_of(st, n, &Row::rot));
	}
	int f = 0;
	std::string what = std::string(variant) + " rotation %.4f deg <= ";
	if (k.outliers == 0) {
		f += check(jr <= best_cv, (what + "OpenCV's best %.4f deg").c_str(), jr, best_cv);
	} else {
		f += check(jr <= OUTLIER_ROT_FACTOR * best_cv,
		           (what + "1/3 of OpenCV's best %.4f deg").c_str(), jr, best_cv);
	}
	double jt = med_of(st, variant, &Row::trans),
	       rt = med_of(st, "joint-reference", &Row::trans);
	what = std::string(variant) +
	       " translation %.3f mm <= 1.3 x the true-noise-model fit's %.3f mm";
	f += check(jt <= TRANS_REF_FACTOR * rt, what.c_str(), jt, rt);
	return f;
}

int main(void)
{
	std::vector<std::string> order = {"joint", "joint-direct", "joint-reference"};
	for (const MethodInfo *mi = method_table(); mi && mi->name; mi++) {
		order.push_back(mi->name);
	}
	for (const char *n : OPENCV_NAMES) {
		order.push_back(n);
	}
	printf("bench_handeye: 20 s, hand 60 Hz (0.1 mm, 0.05 deg), eye 25 Hz (0.2 deg, SfM-like), "
	       "lever 0.2-0.4 m, offset up to +-0.3 s, eye units 1e-3..1e3 m\n");
	printf(
	    "joint: he_solve defaults (scale and offset estimated); joint-direct: joint_refine on "
	    "the joint module's own offset correlation and linear init; relative methods: offset "
	    "by correlation (he::estimate_offset), vq %d movements, standard ones with the "
	    "dq-scale-sep scale; cv-*: OpenCV given the TRUE scale and offset, %d poses (all "
	    "pairs); joint-reference: joint fit with the true noise model and inliers. Times: "
	    "process CPU ms, best of %d.\n",
	    MAX_PAIRS, OPENCV_POSES, TIME_REPS);
	int fails = 0;
	Tally tj, td;
	for (const Kind &k : KINDS) {
		Stats st;
		for (int seed = 1; seed <= SEEDS; seed++) {
			sim::Streams s = make(k, 1000 * (&k - KINDS) + seed, 20);
			double ms;
			Row j = run_joint(s, &ms);
			st.by_method["joint"].push_back(j);
			tj.add(j);
			Row d = run_joint_direct(s, seed, &ms);
			st.by_method["joint-direct"].push_back(d);
			td.add(d);
			st.by_method["joint-reference"].push_back(run_reference(s));
			std::map<std::string, Row> rows;
			run_relative(s, seed, &rows);
			run_opencv(s, &rows);
			for (auto &kv : rows) {
				st.by_method[kv.first].push_back(kv.second);
			}
		}
		print_table(k.name, order, st);
		printf("\n");
		fails += check_kind(k, st, "joint");
		fails += check_kind(k, st, "joint-direct");
	}
	fails += check_tally("joint (he_solve)", tj);
	fails += check_tally("joint-direct", td);
	// Speed on 200 eye poses (8 s at 25 Hz) and 200 movements.
	std::vector<double> t_solve, t_direct, t_refine;
	std::map<std::string, std::vector<double>> tl;
	for (int seed = 1; seed <= SEEDS; seed++) {
		sim::Streams s = make(KINDS[seed % 2], 5000 + seed, TIMING_EYE_POSES / 25.0);
		s.eye.resize(std::min(s.eye.size(), (size_t)TIMING_EYE_POSES));
		double ms, refine_ms;
		run_joint(s, &ms);
		t_solve.push_back(ms);
		t_direct.push_back(run_joint_direct(s, seed, &refine_ms).ms);
		t_refine.push_back(refine_ms);
		std::map<std::string, Row> rows;
		run_relative(s, seed, &rows);
		for (const MethodInfo *mi = method_table(); mi && mi->name; mi++) {
			if (mi->linear) {
				tl[mi->name].push_back(rows[mi->name].ms);
			}
		}
	}
	printf(
	    "\n### speed, %d eye poses / %d movements (CPU ms, median of %d seeds, best of %d)\n\n",
	    TIMING_EYE_POSES, MAX_PAIRS, SEEDS, TIME_REPS);
	printf("| method | time (ms) |\n|---|---|\n");
	printf("| joint (he_solve: offset search, vq, init, refinement, residual, gate) | %.2f |\n",
	       median(t_solve));
	printf("| joint-direct (correlation, movements, linear init, refinement) | %.2f |\n",
	       median(t_direct));
	printf("| joint_refine alone | %.2f |\n", median(t_refine));
	double worst_linear = 0;
	for (auto &kv : tl) {
		double m = median(kv.second);
		printf("| %s | %.3f |\n", kv.first.c_str(), m);
		worst_linear = std::max(worst_linear, m);
	}
	printf("\n");
	fails += check(median(t_solve) < JOINT_MS,
	               "joint (he_solve) %.1f ms < %.0f ms for 200 eye poses", median(t_solve),
	               JOINT_MS);
	fails +=
	    check(median(t_direct) < JOINT_MS, "joint-direct %.1f ms < %.0f ms for 200 eye poses",
	          median(t_direct), JOINT_MS);
	fails += check(worst_linear < LINEAR_MS, "slowest linear method %.2f ms < %.0f ms",
	               worst_linear, LINEAR_MS);
	printf("\n%d floor(s) failed\n", fails);
	return fails ? 1 : 0;
}

// test_joint.cc: Check suite of the joint method (solver/joint*.cc) and the
// pose-stream simulator (sim/motion.cc).
//
// Data come from he::sim: a smooth hand-held endoscope trajectory (free or
// pivoting about a trocar), a random X with a 0.2-0.4 m lever arm, hand and
// eye streams with the eye in a random similarity frame and the time offset d.
//
// - Noise-free: the eye instants fall on hand samples (hand 100 Hz, eye
//   25 Hz, d a multiple of 10 ms, no jitter) and the hand is interpolated
//   without smoothing, so the truth has zero residual: X, scale and offset
//   to 1e-9, for X and X^-1 and eye units 1e-3..1e3 m.
// - Noisy: tolerances from the noise put in. The reference is the
//   covariance of a fit with the TRUE noise model (the 6x6 covariance of
//   the residuals at the true parameters) and the true inliers: the error of
//   the default fit (noise estimated, outliers detected) must stay within
//   NOISE_SIGMAS of that reference's standard deviations.
// - Sigma consistency: over SIGMA_SEEDS seeds the RMS of error/sigma lies in
//   [SIGMA_RMS_MIN, SIGMA_RMS_MAX] (bounds of chi-square with 3 x seeds dof
//   at ~1e-6 each side).
#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "joint.hh"
#include "joint_private.hh"
#include "sim/motion.hh"

// check.h last: it defines a fail() macro that breaks <ios>.
#include <check.h>

using namespace he;

namespace
{

constexpr double EXACT_TOL = 1e-9;
constexpr double JAC_TOL = 1e-9;
// An error norm beyond 4 x sqrt(trace cov): chi-square (3 dof) > 48, p ~ 1e-10;
// for a scalar p ~ 6e-5.
constexpr double NOISE_SIGMAS = 4;
constexpr int SIGMA_SEEDS = 16;
constexpr double SIGMA_RMS_MIN = 0.6; // chi2(48)/48 > 0.36 and < 2.25 at p ~ 1e-6
constexpr double SIGMA_RMS_MAX = 1.5;
// The floors, on every seed.
constexpr double SCALE_FLOOR = 0.015;
constexpr double OFFSET_FLOOR = 0.005;
constexpr double DEG = M_PI / 180;
// The coarse offset must land within the joint refinement's pull-in range
// (one hand smoothing half-window per round, 60 ms).
constexpr double COARSE_OFFSET_TOL = 0.05;
constexpr double MIN_MOVE_RAD = 10 * DEG; // initialiser's movements

double rot_err(const Eigen::Matrix3d &A, const Eigen::Matrix3d &B)
{
	return jointp::so3_log(A.transpose() * B).norm();
}

// Offsets spread over +-0.3 s with the seed.
double offset_for(unsigned seed)
{
	return 0.3 * std::sin(1.7 * seed + 0.4);
}

sim::Streams noisy_streams(sim::MotionKind kind, unsigned seed, double outliers)
{
	sim::MotionOptions mo;
	mo.kind = kind;
	mo.seed = seed;
	sim::Motion m(mo);
	sim::StreamOptions so;
	so.seed = seed;
	so.outlier_fraction = outliers;
	so.time_offset_s = offset_for(seed);
	return sim::make_streams(m, so);
}

// The pipeline the tests run: coarse offset, movements, linear init, joint.
JointResult run_joint(const sim::Streams &s, JointOptions jo, unsigned seed)
{
	double d0 = 0;
	ck_assert_int_eq(joint_offset_by_correlation(s.hand, s.eye, 0, 0.5, &d0), 0);
	std::vector<Movement> mv =
	    joint_movements(s.hand, s.eye, d0, jo.max_gap_s, 200, MIN_MOVE_RAD, seed);
	Estimate init = joint_linear_init(mv);
	if (!init.ok) {
		init.X = Rigid(); // joint_refine must cope with a poor start
		init.scale = 1;
	}
	jo.offset_init = d0;
	return joint_refine(s.hand, s.eye, init, jo);
}

// The reference fit: true noise model (covariance of the residuals at the
// truth, over the true inliers), true inliers, started at the truth.
JointResult reference_fit(const sim::Streams &s)
{
	JointOptions jo;
	std::vector<Eigen::Matrix<double, 6, 1>> r =
	    joint_residuals(s.hand, s.eye, s.X, s.scale_m_per_eye_unit, s.time_offset_s,
	                    s.R_world_tracker, s.t_world, jo);
	Eigen::Matrix<double, 6, 6> C = Eigen::Matrix<double, 6, 6>::Zero();
	int n = 0;
	jo.inliers.assign(s.eye.size(), 0);
	for (size_t i = 0; i < r.size(); i++) {
		if (!s.eye_outlier[i] && r[i].allFinite()) {
			C += r[i] * r[i].transpose();
			n++;
			jo.inliers[i] = 1;
		}
	}
	jo.noise_given = true;
	jo.noise_cov = C / n;
	jo.offset_init = s.time_offset_s;
	Estimate init;
	init.X = s.X;
	init.scale = s.scale_m_per_eye_unit;
	init.ok = true;
	return joint_refine(s.hand, s.eye, init, jo);
}

void check_within_reference(const JointResult &r, const JointResult &ref, const sim::Streams &s)
{
	ck_assert_msg(r.ok && ref.ok, "joint failed: %s / %s", r.why.c_str(), ref.why.c_str());
	double er = rot_err(r.X.R, s.X.R), et = (r.X.t - s.X.t).norm();
	double es = std::fabs(r.scale / s.scale_m_per_eye_unit - 1);
	double ed = std::fabs(r.offset - s.time_offset_s);
	double sr = std::sqrt(ref.cov.block<3, 3>(0, 0).trace());
	double st = std::sqrt(ref.cov.block<3, 3>(3, 3).trace());
	double ss = std::sqrt(ref.cov(6, 6)) / ref.scale, sd = std::sqrt(ref.cov(7, 7));
	ck_assert_msg(er < NOISE_SIGMAS * sr, "rotation %g deg, reference sigma %g", er / DEG,
	              sr / DEG);
	ck_assert_msg(et < NOISE_SIGMAS * st, "translation %g mm, reference sigma %g", et * 1e3,
	              st * 1e3);
	ck_assert_msg(es < NOISE_SIGMAS * ss, "scale %g, reference sigma %g", es, ss);
	ck_assert_msg(ed < NOISE_SIGMAS * sd, "offset %g s, reference sigma %g", ed, sd);
	ck_assert_msg(es < SCALE_FLOOR && ed < OFFSET_FLOOR, "floors: scale %g offset %g", es, ed);
}

} // namespace

// ------------------------------------------------------------------ simulator

START_TEST(test_sim_deterministic)
{
	sim::Streams a = noisy_streams(sim::MotionKind::free, 7, 0.05);
	sim::Streams b = noisy_streams(sim::MotionKind::free, 7, 0.05);
	ck_assert_int_eq(a.eye.size(), b.eye.size());
	ck_assert_int_eq(a.hand.size(), b.hand.size());
	for (size_t i = 0; i < a.eye.size(); i++) {
		ck_assert(a.eye[i].t == b.eye[i].t && a.eye[i].p[0] == b.eye[i].p[0] &&
		          a.eye[i].q[3] == b.eye[i].q[3]);
	}
	sim::Streams c = noisy_streams(sim::MotionKind::free, 8, 0.05);
	ck_assert(c.eye[3].p[0] != a.eye[3].p[0]);
}
END_TEST

START_TEST(test_sim_model)
{
	for (int k = 0; k < 2; k++) {
		sim::MotionOptions mo;
		mo.kind = k ? sim::MotionKind::trocar : sim::MotionKind::free;
		mo.seed = 11 + k;
		sim::Motion m(mo);
		double lever = m.X().t.norm();
		ck_assert(lever >= mo.lever_min_m - 1e-12 && lever <= mo.lever_max_m + 1e-12);
		sim::StreamOptions so;
		so.seed = 3;
		so.hand_pos_sigma_m = so.hand_rot_sigma_deg = 0;
		so.eye_rot_sigma_deg = so.eye_pos_sigma_m = so.clock_jitter_s = 0;
		so.outlier_fraction = 0.05;
		so.time_offset_s = 0.2;
		sim::Streams s = sim::make_streams(m, so);
		ck_assert_int_eq(s.hand.size(), 1201);
		ck_assert_int_eq(s.eye.size(), 501);
		int nout = 0;
		for (size_t i = 0; i < s.eye.size(); i++) {
			nout += s.eye_outlier[i];
			ck_assert(i == 0 || s.eye[i].t > s.eye[i - 1].t);
			ck_assert(std::fabs(s.eye[i].t + 0.2 - s.eye_instant[i]) < 1e-12);
			// Eye = S T_tracker_marker(t + d) X, exactly, off the outliers.
			Rigid C = sim::compose(m.marker(s.eye_instant[i]), s.X);
			Rigid E = sim::from_pose(s.eye[i]);
			Eigen::Vector3d tp =
			    s.R_world_tracker * C.t / s.scale_m_per_eye_unit + s.t_world;
			double e = (tp - E.t).norm() * s.scale_m_per_eye_unit;
			if (!s.eye_outlier[i]) {
				ck_assert_msg(e < 1e-12 &&
				                  rot_err(s.R_world_tracker * C.R, E.R) < 1e-12,
				              "pose %zu off the model by %g m", i, e);
			}
			// The scene stays in front of the camera.
			Eigen::Vector3d f = m.camera(s.eye_instant[i]).R.transpose() *
			                    (m.scene().focus - m.camera(s.eye_instant[i]).t);
			ck_assert(f.z() > 0);
		}
		ck_assert_int_eq(nout, 25);
		ck_assert(m.scene().extent_m > mo.working_distance_m * 0.5);
	}
}
END_TEST

// ------------------------------------------------------------------ internals

START_TEST(test_jacobian)
{
	std::mt19937 g(5);
	std::normal_distribution<double> n(0, 1);
	auto rv = [&](double s) { return Eigen::Vector3d(s * n(g), s * n(g), s * n(g)); };
	for (int trial = 0; trial < 20; trial++) {
		jointp::PoseData pd;
		pd.RET = jointp::so3_exp(rv(1));
		pd.RX0 = jointp::so3_exp(rv(1));
		pd.RS0 = jointp::so3_exp(rv(1));
		pd.tE = rv(1);
		pd.h.R0 = jointp::so3_exp(rv(1));
		for (int k = 0; k < 3; k++) {
			pd.h.w[k] = rv(0.5);
			pd.h.p[k] = rv(0.3);
		}
		pd.W = Eigen::Matrix<double, 6, 6>::Identity();
		pd.W(1, 4) = 0.3;
		pd.W(5, 0) = -0.2;
		pd.d0 = 0.01 * n(g);
		Eigen::Vector3d a = rv(0.3), b = rv(0.3), c = rv(trial % 2 ? 0.3 : 0), d = rv(1);
		double u = n(g), dd = 0.01 * n(g);
		const double *x[6] = {a.data(), b.data(), c.data(), d.data(), &u, &dd};
		double r1[6], r2[6];
		jointp::Jac6x14 J1, J2;
		jointp::pose_eval(pd, x, r1, &J1);
		jointp::pose_eval_autodiff(pd, x, r2, &J2);
		for (int i = 0; i < 6; i++) {
			ck_assert(std::fabs(r1[i] - r2[i]) < JAC_TOL);
		}
		ck_assert_msg((J1 - J2).cwiseAbs().maxCoeff() < JAC_TOL * (1 + J1.norm()),
		              "analytic Jacobian off by %g", (J1 - J2).cwiseAbs().maxCoeff());
	}
}
END_TEST

START_TEST(test_hand_local)
{
	// Quadratic motion is reproduced exactly by the local fit at any instant.
	std::vector<he_pose> hand;
	for (int k = 0; k < 100; k++) {
		double t = k * 0.01;
		Rigid T;
		T.R = jointp::so3_exp(Eigen::Vector3d(0.3 * t, -0.2 * t * t, 0.1));
		T.t = Eigen::Vector3d(t, 2 * t * t, -1);
		hand.push_back(sim::to_pose(t, T));
	}
	for (double half : {0.0, 0.06}) {
		jointp::HandLocal h;
		ck_assert(jointp::hand_local(hand, 0.4567, half, 0.1, &h));
		Rigid T = jointp::hand_eval(h, 0.003);
		double t = 0.4597;
		ck_assert(std::fabs(T.t.y() - 2 * t * t) < 1e-12);
		ck_assert(std::fabs(T.t.x() - t) < 1e-12);
		ck_assert(!jointp::hand_local(hand, 1.5, half, 0.1, &h));
		ck_assert(!jointp::hand_local(hand, -0.1, half, 0.1, &h));
	}
	// A gap in the stream is refused.
	hand.erase(hand.begin() + 40, hand.begin() + 60);
	jointp::HandLocal h;
	ck_assert(!jointp::hand_local(hand, 0.5, 0.06, 0.1, &h));
}
END_TEST

// ------------------------------------------------------------------ noise-free

// X, scale and offset to 1e-9: both motions, X and X^-1, eye units 1e-3..1e3.
START_TEST(test_noise_free)
{
	int kind = _i / 6, inv = (_i / 3) % 2, sc = _i % 3;
	sim::MotionOptions mo;
	mo.kind = kind ? sim::MotionKind::trocar : sim::MotionKind::free;
	mo.seed = 20 + _i;
	sim::Motion m(mo);
	if (inv) {
		Rigid Xi = sim::inverse(m.X());
		m.set_X(Xi);
	}
	sim::StreamOptions so;
	so.seed = 30 + _i;
	so.hand_rate_hz = 100;
	so.hand_pos_sigma_m = so.hand_rot_sigma_deg = 0;
	so.eye_rot_sigma_deg = so.eye_pos_sigma_m = so.clock_jitter_s = 0;
	so.time_offset_s = 0.13;
	so.scale_log10_min = so.scale_log10_max = -3 + 3 * sc;
	sim::Streams s = sim::make_streams(m, so);
	JointOptions jo;
	jo.hand_smooth_s = 0;
	JointResult r = run_joint(s, jo, 1);
	ck_assert_msg(r.ok, "%s", r.why.c_str());
	double er = rot_err(r.X.R, s.X.R), et = (r.X.t - s.X.t).norm();
	double es = std::fabs(r.scale / s.scale_m_per_eye_unit - 1);
	double ed = std::fabs(r.offset - s.time_offset_s);
	ck_assert_msg(er < EXACT_TOL && et < EXACT_TOL && es < EXACT_TOL && ed < EXACT_TOL,
	              "case %d: rot %g t %g scale %g offset %g", _i, er, et, es, ed);
	ck_assert_int_eq(r.outliers, 0);
}
END_TEST

// Fixed scale and fixed offset are kept as given, with zero variance.
START_TEST(test_fixed)
{
	sim::Streams s = noisy_streams(sim::MotionKind::free, 41, 0);
	JointOptions jo;
	jo.estimate_scale = false;
	jo.scale_fixed = s.scale_m_per_eye_unit;
	jo.estimate_offset = false;
	jo.offset_init = s.time_offset_s;
	std::vector<Movement> mv =
	    joint_movements(s.hand, s.eye, s.time_offset_s, 0.1, 200, MIN_MOVE_RAD, 1);
	JointResult r = joint_refine(s.hand, s.eye, joint_linear_init(mv), jo);
	ck_assert_msg(r.ok, "%s", r.why.c_str());
	ck_assert(std::fabs(r.scale / jo.scale_fixed - 1) < 1e-14);
	ck_assert(r.offset == s.time_offset_s);
	ck_assert(r.cov(6, 6) == 0 && r.cov(7, 7) == 0);
	ck_assert(rot_err(r.X.R, s.X.R) < 0.2 * DEG);
}
END_TEST

// ------------------------------------------------------------------ noisy

START_TEST(test_noisy)
{
	sim::MotionKind kind = _i % 2 ? sim::MotionKind::trocar : sim::MotionKind::free;
	sim::Streams s = noisy_streams(kind, 50 + _i, 0);
	JointResult r = run_joint(s, JointOptions(), 50 + _i);
	check_within_reference(r, reference_fit(s), s);
}
END_TEST

START_TEST(test_outliers)
{
	sim::MotionKind kind = _i % 2 ? sim::MotionKind::trocar : sim::MotionKind::free;
	sim::Streams s = noisy_streams(kind, 60 + _i, 0.05);
	JointResult r = run_joint(s, JointOptions(), 60 + _i);
	ck_assert_msg(r.ok, "%s", r.why.c_str());
	int missed = 0, false_rej = 0, inl = 0;
	for (size_t i = 0; i < s.eye.size(); i++) {
		missed += s.eye_outlier[i] && r.inlier_mask[i];
		inl += !s.eye_outlier[i];
		false_rej += !s.eye_outlier[i] && !r.inlier_mask[i];
	}
	// Every gross outlier goes; of the inliers only those without a hand
	// pose around them (stream ends) or a rare chi-square tail.
	ck_assert_int_eq(missed, 0);
	ck_assert_msg(false_rej < 0.03 * inl, "%d inliers rejected", false_rej);
	check_within_reference(r, reference_fit(s), s);
}
END_TEST

// RMS of error/sigma over seeds (free and trocar, with and without outliers).
START_TEST(test_sigma_consistency)
{
	double a[4] = {0, 0, 0, 0};
	for (int k = 0; k < SIGMA_SEEDS; k++) {
		sim::MotionKind kind = k % 2 ? sim::MotionKind::trocar : sim::MotionKind::free;
		sim::Streams s = noisy_streams(kind, 100 + k, k % 4 >= 2 ? 0.05 : 0);
		JointResult r = run_joint(s, JointOptions(), k);
		ck_assert_msg(r.ok, "%s", r.why.c_str());
		double e[4] = {rot_err(r.X.R, s.X.R), (r.X.t - s.X.t).norm(),
		               r.scale / s.scale_m_per_eye_unit - 1, r.offset - s.time_offset_s};
		double sg[4] = {std::sqrt(r.cov.block<3, 3>(0, 0).trace()),
		                std::sqrt(r.cov.block<3, 3>(3, 3).trace()),
		                std::sqrt(r.cov(6, 6)) / r.scale, std::sqrt(r.cov(7, 7))};
		for (int j = 0; j < 4; j++) {
			a[j] += e[j] * e[j] / (sg[j] * sg[j]);
		}
	}
	const char *name[4] = {"rotation", "translation", "scale", "offset"};
	for (int j = 0; j < 2; j++) {
		double rms = std::sqrt(a[j] / SIGMA_SEEDS);
		ck_assert_msg(rms > SIGMA_RMS_MIN && rms < SIGMA_RMS_MAX, "%s RMS(error/sigma) %g",
		              name[j], rms);
	}
	// Scalars: chi2(16)/16 in [0.2, 2.6] at p ~ 1e-4 each side.
	for (int j = 2; j < 4; j++) {
		double rms = std::sqrt(a[j] / SIGMA_SEEDS);
		ck_assert_msg(rms > 0.45 && rms < 1.6, "%s RMS(error/sigma) %g", name[j], rms);
	}
}
END_TEST

// ------------------------------------------------------------------ helpers, bad input

START_TEST(test_offset_correlation)
{
	for (int k = 0; k < 4; k++) {
		sim::Streams s = noisy_streams(
		    k % 2 ? sim::MotionKind::trocar : sim::MotionKind::free, 70 + k, 0.05);
		double d = 0;
		ck_assert_int_eq(joint_offset_by_correlation(s.hand, s.eye, 0, 0.5, &d), 0);
		ck_assert_msg(std::fabs(d - s.time_offset_s) < COARSE_OFFSET_TOL, "offset %g vs %g",
		              d, s.time_offset_s);
	}
	std::vector<he_pose> few(2);
	double d = 7;
	ck_assert_int_eq(joint_offset_by_correlation(few, few, 0, 0.5, &d), -ENODATA);
	ck_assert(d == 7);
}
END_TEST

START_TEST(test_bad_input)
{
	sim::Streams s = noisy_streams(sim::MotionKind::free, 80, 0);
	Estimate init;
	init.ok = true;
	JointOptions jo;
	std::vector<he_pose> eye = s.eye;
	eye[10].p[1] = NAN;
	JointResult r = joint_refine(s.hand, eye, init, jo);
	ck_assert(!r.ok && !r.why.empty());
	eye = s.eye;
	std::swap(eye[10], eye[11]);
	r = joint_refine(s.hand, eye, init, jo);
	ck_assert(!r.ok && r.why.find("increase") != std::string::npos);
	std::vector<he_pose> hand(s.hand.begin(), s.hand.begin() + 2);
	r = joint_refine(hand, s.eye, init, jo);
	ck_assert(!r.ok);
	// The eye stream entirely outside the hand's: nothing to fit.
	eye = s.eye;
	for (he_pose &p : eye) {
		p.t += 100;
	}
	r = joint_refine(s.hand, eye, init, jo);
	ck_assert(!r.ok && !r.why.empty());
	// A still eye stream.
	eye = s.eye;
	for (he_pose &p : eye) {
		p.p[0] = p.p[1] = p.p[2] = 0;
	}
	r = joint_refine(s.hand, eye, init, jo);
	ck_assert(!r.ok);
	jo.offset_range = -1;
	r = joint_refine(s.hand, s.eye, init, jo);
	ck_assert(!r.ok);
}
END_TEST

// The offset stays within offset_range of offset_init.
START_TEST(test_offset_range)
{
	sim::Streams s = noisy_streams(sim::MotionKind::trocar, 81, 0);
	std::vector<Movement> mv =
	    joint_movements(s.hand, s.eye, s.time_offset_s, 0.1, 200, MIN_MOVE_RAD, 1);
	JointOptions jo;
	jo.offset_init = s.time_offset_s + 0.02;
	jo.offset_range = 0.01;
	JointResult r = joint_refine(s.hand, s.eye, joint_linear_init(mv), jo);
	ck_assert_msg(r.ok, "%s", r.why.c_str());
	ck_assert(std::fabs(r.offset - jo.offset_init) <= jo.offset_range + 1e-12);
}
END_TEST

static Suite *joint_suite(void)
{
	Suite *s = suite_create("joint");
	TCase *tc = tcase_create("sim");
	tcase_add_test(tc, test_sim_deterministic);
	tcase_add_test(tc, test_sim_model);
	suite_add_tcase(s, tc);
	tc = tcase_create("internals");
	tcase_add_test(tc, test_jacobian);
	tcase_add_test(tc, test_hand_local);
	suite_add_tcase(s, tc);
	tc = tcase_create("exact");
	tcase_set_timeout(tc, 60);
	tcase_add_loop_test(tc, test_noise_free, 0, 12);
	tcase_add_test(tc, test_fixed);
	suite_add_tcase(s, tc);
	tc = tcase_create("noisy");
	tcase_set_timeout(tc, 120);
	tcase_add_loop_test(tc, test_noisy, 0, 4);
	tcase_add_loop_test(tc, test_outliers, 0, 4);
	tcase_add_test(tc, test_sigma_consistency);
	suite_add_tcase(s, tc);
	tc = tcase_create("input");
	tcase_set_timeout(tc, 30);
	tcase_add_test(tc, test_offset_correlation);
	tcase_add_test(tc, test_bad_input);
	tcase_add_test(tc, test_offset_range);
	suite_add_tcase(s, tc);
	return s;
}

int main(void)
{
	SRunner *sr = srunner_create(joint_suite());
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int nf = srunner_ntests_failed(sr);
	srunner_free(sr);
	return nf == 0 ? 0 : 1;
}

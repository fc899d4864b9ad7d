// test_methods.cc: Check suite of the relative-movement hand-eye methods
// (solver/methods*.cc) and the geometry helpers (solver/geometry.cc).
//
// Synthetic scenes are generated here from a known X = T_marker_camera and
// scale s: hand poses H_i = T_tracker_marker(i), eye poses
// E_i = W^-1 H_i X (W an arbitrary world frame) with translations divided by
// s (eye units). Relative movements A = H_i^-1 H_j, B = E_i^-1 E_j then
// satisfy A X = X B(s) exactly.
//
// Noise-free data must give X (and s) to 1e-9. Noisy tolerances come from
// the noise put in (derivation at predicted_errors()); the comparison with
// OpenCV's cv::calibrateHandEye is on noise-free data.
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <opencv2/calib3d.hpp>
#include <random>
#include <string>
#include <vector>

#include "geometry.hh"
#include "methods.hh"

// check.h last: it defines a fail() macro that breaks <ios>.
#include <check.h>

using namespace he;

namespace
{

// Noise-free data: every method must reach this (relative) accuracy.
constexpr double EXACT_TOL = 1e-9;

// Agreement with OpenCV on noise-free data (OpenCV's float-free double code
// reaches ~1e-12; its Tsai/Andreff orthonormalisation steps are the weakest).
constexpr double OPENCV_TOL = 1e-6;

// Tolerance factor on the predicted standard error of an efficient
// estimator: the error norm of a 3-vector exceeds 2.5 x sqrt(trace cov) with
// probability < 1e-4 (chi with 3 dof), and the methods that weight the
// equations unequally (Tsai's sin(th/2) rows, Andreff's Kronecker rows,
// Daniilidis' mixed rows) lose up to a factor 2 in efficiency: 2.5 x 2 = 5.
constexpr double NOISE_FACTOR = 5.0;

constexpr double DEG = M_PI / 180.0;

// Hand-held endoscope-like noise (issue 2's benchmark): hand 0.05 deg and
// 0.1 mm; eye 0.2 deg and 0.5 mm-equivalent.
constexpr double SIG_ROT_HAND = 0.05 * DEG;
constexpr double SIG_T_HAND = 0.1e-3;
constexpr double SIG_ROT_EYE = 0.2 * DEG;
constexpr double SIG_T_EYE_M = 0.5e-3;

struct Scene {
	Rigid X;
	double s = 1;
	std::vector<Rigid> H, E; // E translations in eye units
};

Eigen::Vector3d rand_unit(std::mt19937_64 &g)
{
	std::normal_distribution<double> n(0, 1);
	Eigen::Vector3d v(n(g), n(g), n(g));
	return v.normalized();
}

Eigen::Matrix3d rand_rotation(std::mt19937_64 &g, double min_angle, double max_angle)
{
	std::uniform_real_distribution<double> u(min_angle, max_angle);
	return so3_exp(u(g) * rand_unit(g));
}

Rigid rand_rigid(std::mt19937_64 &g, double max_angle, double len)
{
	Rigid r;
	r.R = rand_rotation(g, 0, max_angle);
	r.t = len * rand_unit(g);
	return r;
}

// n hand poses spread over +-max_angle about random axes, positions within
// hand_len; the eye follows from X and s.
Scene make_scene(unsigned seed, int n, const Rigid &X, double s, double hand_len)
{
	std::mt19937_64 g(seed);
	Scene sc;
	sc.X = X;
	sc.s = s;
	Rigid W = rand_rigid(g, M_PI, 2 * hand_len);
	Rigid Winv = rigid_inverse(W);
	for (int i = 0; i < n; i++) {
		Rigid Hi = rand_rigid(g, 70 * DEG, hand_len);
		Rigid Ei = rigid_compose(Winv, rigid_compose(Hi, X));
		Ei.t /= s;
		sc.H.push_back(Hi);
		sc.E.push_back(Ei);
	}
	return sc;
}

// Perturbs every pose: rotation by a random rotation vector of std sr per
// component (right-multiplied, i.e. in the body frame), translation by st.
void add_noise(std::vector<Rigid> *P, double sr, double st, std::mt19937_64 &g)
{
	std::normal_distribution<double> n(0, 1);
	for (auto &p : *P) {
		p.R = p.R * so3_exp(sr * Eigen::Vector3d(n(g), n(g), n(g)));
		p.t += st * Eigen::Vector3d(n(g), n(g), n(g));
	}
}

// Independent movements (0,1), (2,3), ... of a scene.
std::vector<Movement> movements_pairs(const Scene &sc)
{
	std::vector<Movement> m;
	for (size_t i = 0; i + 1 < sc.H.size(); i += 2) {
		m.push_back(make_movement(sc.H[i], sc.H[i + 1], sc.E[i], sc.E[i + 1], i, i + 1));
	}
	return m;
}

Rigid test_X(unsigned seed, double lever)
{
	std::mt19937_64 g(seed);
	Rigid X;
	X.R = rand_rotation(g, 30 * DEG, 150 * DEG);
	X.t = lever * rand_unit(g);
	return X;
}

MethodOptions opts_for(const MethodInfo *mi, double s)
{
	MethodOptions o;
	// extended methods must not use scale_fixed: give them a wrong one
	o.scale_fixed = mi->estimates_scale ? 7.0 : s;
	return o;
}

void check_exact(const MethodInfo *mi, const Estimate &e, const Scene &sc, double len,
                 const char *what)
{
	ck_assert_msg(e.ok, "%s %s: refused: %s", mi->name, what, e.why.c_str());
	double rot = rotation_distance(e.X.R, sc.X.R);
	double tr = (e.X.t - sc.X.t).norm() / std::max(sc.X.t.norm(), len);
	double se = std::fabs(e.scale / sc.s - 1);
	ck_assert_msg(rot < EXACT_TOL, "%s %s: rotation error %g rad", mi->name, what, rot);
	ck_assert_msg(tr < EXACT_TOL, "%s %s: relative translation error %g", mi->name, what, tr);
	ck_assert_msg(se < EXACT_TOL, "%s %s: relative scale error %g", mi->name, what, se);
}

} // namespace

// ------------------------------------------------------------- geometry

START_TEST(test_geometry_exp_log)
{
	std::mt19937_64 g(11);
	const double angles[] = {0, 1e-12, 1e-7, 1e-3, 0.5, 2.0, M_PI - 1e-7, M_PI};
	for (double a : angles) {
		for (int k = 0; k < 20; k++) {
			Eigen::Vector3d w = a * rand_unit(g);
			Eigen::Matrix3d R = so3_exp(w);
			ck_assert(rotation_defect(R) < 1e-14);
			Eigen::Vector3d w2 = so3_log(R);
			// at pi, w and -w are the same rotation
			double err = std::min((w2 - w).norm(), (w2 + w).norm());
			if (a < M_PI - 1e-3) {
				err = (w2 - w).norm();
			}
			ck_assert_msg(err < 1e-7 * std::max(1.0, a) ||
			                  (so3_exp(w2) - R).norm() < 1e-14,
			              "log(exp(w)) off by %g at angle %g", err, a);
			ck_assert(std::fabs(rotation_angle(R) - a) < 1e-7);
			Eigen::Matrix3d Rr =
			    Eigen::AngleAxisd(a, w.norm() > 0 ? w.normalized()
			                                      : Eigen::Vector3d::UnitX())
			        .toRotationMatrix();
			ck_assert((Rr - R).norm() < 1e-14);
		}
	}
	// small angles: the series must be exact to rounding relative to the angle
	Eigen::Vector3d w(1e-9, -2e-9, 3e-9);
	ck_assert((so3_log(so3_exp(w)) - w).norm() < 1e-22);
}
END_TEST

START_TEST(test_geometry_quat_dq)
{
	std::mt19937_64 g(12);
	for (int k = 0; k < 50; k++) {
		Rigid a = rand_rigid(g, M_PI, 3.0), b = rand_rigid(g, M_PI, 3.0);
		// quaternion left/right product matrices
		Eigen::Quaterniond p = quat_from_rotation(a.R), q = quat_from_rotation(b.R);
		ck_assert(p.w() >= 0);
		Eigen::Vector4d pq = quat_to_wxyz(p * q);
		ck_assert((quat_left(quat_to_wxyz(p)) * quat_to_wxyz(q) - pq).norm() < 1e-14);
		ck_assert((quat_right(quat_to_wxyz(q)) * quat_to_wxyz(p) - pq).norm() < 1e-14);
		// dual quaternions represent composition
		Rigid ab = rigid_compose(a, b);
		Rigid r = dq_to_rigid(dq_mul(dq_from_rigid(a), dq_from_rigid(b)));
		ck_assert((r.R - ab.R).norm() < 1e-13 && (r.t - ab.t).norm() < 1e-13);
		Rigid ai = dq_to_rigid(dq_conj(dq_from_rigid(a)));
		Rigid ai2 = rigid_inverse(a);
		ck_assert((ai.R - ai2.R).norm() < 1e-13 && (ai.t - ai2.t).norm() < 1e-13);
		// inverse, between
		Rigid id = rigid_compose(a, rigid_inverse(a));
		ck_assert((id.R - Eigen::Matrix3d::Identity()).norm() < 1e-13 &&
		          id.t.norm() < 1e-13);
		Rigid m = rigid_between(a, b), b2 = rigid_compose(a, m);
		ck_assert((b2.R - b.R).norm() < 1e-13 && (b2.t - b.t).norm() < 1e-13);
		// pq round trip
		double pp[3], qq[4];
		rigid_to_pq(a, pp, qq);
		Rigid a2 = rigid_from_pq(pp, qq);
		ck_assert((a2.R - a.R).norm() < 1e-14 && (a2.t - a.t).norm() < 1e-15);
		// SLERP: ends, midpoint angle, shortest path with -q
		Eigen::Quaterniond m0 = quat_slerp(p, q, 0), m1 = quat_slerp(p, q, 1);
		ck_assert(std::fabs(std::fabs(m0.coeffs().dot(p.coeffs())) - 1) < 1e-14);
		ck_assert(std::fabs(std::fabs(m1.coeffs().dot(q.coeffs())) - 1) < 1e-14);
		Eigen::Quaterniond qm(-q.w(), -q.x(), -q.y(), -q.z());
		double half = rotation_distance(p.toRotationMatrix(),
		                                quat_slerp(p, qm, 0.5).toRotationMatrix());
		double full = rotation_distance(p.toRotationMatrix(), q.toRotationMatrix());
		ck_assert_msg(std::fabs(half - 0.5 * full) < 1e-12, "slerp half %g of %g", half,
		              full);
		Rigid ri = rigid_interp(a, b, 0.25);
		ck_assert((ri.t - (0.75 * a.t + 0.25 * b.t)).norm() < 1e-14);
		// nearest rotation of a perturbed and of a reflected-scaled matrix
		Eigen::Matrix3d M = 3.0 * a.R + 1e-3 * Eigen::Matrix3d::Random();
		ck_assert(rotation_defect(nearest_rotation(M)) < 1e-14);
		ck_assert(rotation_distance(nearest_rotation(M), a.R) < 1e-3);
		ck_assert(nearest_rotation(-a.R).determinant() > 0);
	}
}
END_TEST

// ---------------------------------------------------------------- table

START_TEST(test_table_names)
{
	const char *want[] = {"tsai",        "park",         "horaud",           "daniilidis",
	                      "andreff",     "dq-scale-sep", "horaud-scale-sep", "nonlin-eq7",
	                      "nonlin-eq15", "andreff-scale"};
	const bool scale[] = {false, false, false, false, false, true, true, true, true, true};
	const MethodInfo *t = method_table();
	size_t n = 0;
	for (; t[n].name; n++) {
		ck_assert_str_eq(t[n].name, want[n]);
		ck_assert(t[n].estimates_scale == scale[n]);
		ck_assert(t[n].fn != nullptr);
		ck_assert_ptr_eq(find_method(want[n]), &t[n]);
	}
	ck_assert_uint_eq(n, sizeof want / sizeof want[0]);
	ck_assert_ptr_null(find_method("joint-ish"));
	ck_assert_ptr_null(find_method(nullptr));
	ck_assert_ptr_null(find_method(""));
}
END_TEST

// ------------------------------------------------------------ noise-free

// X and its inverse as truth, eye scaled by 1e-3 ... 1e3, hand lengths from
// millimetres to kilometres: every method exact.
START_TEST(test_noise_free_exact)
{
	const double scales[] = {1e-3, 1.0, 1e3};
	const double lens[] = {1e-3, 0.3, 1e3};
	unsigned seed = 100;
	for (double len : lens) {
		for (int inv = 0; inv < 2; inv++) {
			for (double s : scales) {
				Rigid X = test_X(seed, len);
				if (inv) {
					X = rigid_inverse(X);
				}
				Scene sc = make_scene(seed++, 40, X, s, len);
				std::vector<Movement> m = movements_pairs(sc);
				for (const MethodInfo *mi = method_table(); mi->name; mi++) {
					char what[96];
					std::snprintf(what, sizeof what, "len %g inv %d s %g", len,
					              inv, s);
					check_exact(mi, mi->fn(m, opts_for(mi, s)), sc, len, what);
				}
			}
		}
	}
}
END_TEST

// X rotating by 0 or pi (Tsai-Lenz's Gibbs vector is singular at pi, the
// quaternion sign flips there): every method exact.
START_TEST(test_noise_free_extreme_rotations)
{
	const double angles[] = {0, 1e-8, 0.5 * M_PI, 179 * DEG, M_PI - 1e-7, M_PI};
	unsigned seed = 150;
	for (double a : angles) {
		std::mt19937_64 g(seed);
		Rigid X;
		X.R = so3_exp(a * rand_unit(g));
		X.t = 0.3 * rand_unit(g);
		Scene sc = make_scene(seed++, 30, X, 0.5, 0.1);
		std::vector<Movement> m = movements_pairs(sc);
		for (const MethodInfo *mi = method_table(); mi->name; mi++) {
			char what[64];
			std::snprintf(what, sizeof what, "X rotating by %.9g rad", a);
			check_exact(mi, mi->fn(m, opts_for(mi, sc.s)), sc, 0.1, what);
		}
	}
}
END_TEST

// Magnitudes near the ends of double precision (no squared norm may under- or
// overflow): still exact.
START_TEST(test_noise_free_extreme_magnitudes)
{
	const double lens[] = {1e-150, 1e150};
	const double scales[] = {1e-100, 1e100};
	unsigned seed = 170;
	for (double len : lens) {
		for (double s : scales) {
			Scene sc = make_scene(seed, 30, test_X(seed, len), s, len);
			seed++;
			std::vector<Movement> m = movements_pairs(sc);
			for (const MethodInfo *mi = method_table(); mi->name; mi++) {
				char what[64];
				std::snprintf(what, sizeof what, "len %g s %g", len, s);
				check_exact(mi, mi->fn(m, opts_for(mi, s)), sc, len, what);
			}
		}
	}
}
END_TEST

// The minimum: two movements about non-parallel axes.
START_TEST(test_noise_free_two_movements)
{
	for (unsigned seed = 200; seed < 210; seed++) {
		Scene sc = make_scene(seed, 4, test_X(seed, 0.3), 0.02, 0.1);
		std::vector<Movement> m = movements_pairs(sc);
		for (const MethodInfo *mi = method_table(); mi->name; mi++) {
			check_exact(mi, mi->fn(m, opts_for(mi, sc.s)), sc, 0.1, "two movements");
		}
	}
}
END_TEST

// Weights must not change an exact solution.
START_TEST(test_noise_free_weights)
{
	Scene sc = make_scene(300, 30, test_X(300, 0.25), 3.0, 0.1);
	std::vector<Movement> m = movements_pairs(sc);
	for (size_t k = 0; k < m.size(); k++) {
		m[k].weight = 0.1 + k;
	}
	for (const MethodInfo *mi = method_table(); mi->name; mi++) {
		check_exact(mi, mi->fn(m, opts_for(mi, sc.s)), sc, 0.1, "weighted");
	}
}
END_TEST

// ---------------------------------------------------------------- noisy

namespace
{

struct Predicted {
	double rot;   // expected rotation error norm, rad
	double trans; // expected translation error norm, metres
	double scale; // expected relative scale error
};

// First-order standard errors of an efficient relative-movement estimator
// for the noise added by noisy_scene(), from the true geometry:
//  - rotation: a_k = R_X b_k + e_k for the rotation vectors, e_k of variance
//    sm2 = 2 (SIG_ROT_HAND^2 + SIG_ROT_EYE^2) per component (each movement
//    combines two independent poses of each stream), so
//    cov(dR) = sm2 (sum [a_k]x^T [a_k]x)^-1;
//  - translation (and scale): the residual of (R_A - I) t = s R t_B - t_A
//    has per-component variance bounded by v_k = 2 SIG_ROT_HAND^2 |t_X|^2
//    (hand rotation noise acting on the lever) + 2 SIG_T_HAND^2
//    + SIG_ROT_HAND^2 |t_j - t_i|^2 (pose rotation noise on the hand's
//    displacement) + the same two terms for the eye in metres; the
//    weighted least squares of J = [R_A - I (, -R_X t_B)] gives
//    cov = (sum J^T J / v_k)^-1, plus the rotation error carried through
//    the s R_X t_B term: G cov(dR) G^T, G = cov sum J^T [s R_X t_B]x / v_k.
// The returned figures are sqrt(trace) of those covariances.
Predicted predicted_errors(const Scene &sc, bool with_scale)
{
	const Rigid &X = sc.X;
	Eigen::Matrix3d IR = Eigen::Matrix3d::Zero();
	double sm2 = 2 * (SIG_ROT_HAND * SIG_ROT_HAND + SIG_ROT_EYE * SIG_ROT_EYE);
	int n = with_scale ? 4 : 3;
	Eigen::Matrix4d N = Eigen::Matrix4d::Zero();
	Eigen::Matrix<double, 4, 3> P = Eigen::Matrix<double, 4, 3>::Zero();
	for (size_t i = 0; i + 1 < sc.H.size(); i += 2) {
		Movement m = make_movement(sc.H[i], sc.H[i + 1], sc.E[i], sc.E[i + 1], i, i + 1);
		Eigen::Vector3d a = so3_log(m.A.R);
		IR += skew(a).transpose() * skew(a);
		double dh = (sc.H[i + 1].t - sc.H[i].t).norm();
		double de = sc.s * (sc.E[i + 1].t - sc.E[i].t).norm();
		double v = 2 * SIG_ROT_HAND * SIG_ROT_HAND * X.t.squaredNorm() +
		           2 * SIG_T_HAND * SIG_T_HAND + SIG_ROT_HAND * SIG_ROT_HAND * dh * dh +
		           2 * SIG_T_EYE_M * SIG_T_EYE_M + SIG_ROT_EYE * SIG_ROT_EYE * de * de;
		Eigen::Matrix<double, 3, 4> J = Eigen::Matrix<double, 3, 4>::Zero();
		J.leftCols<3>() = m.A.R - Eigen::Matrix3d::Identity();
		Eigen::Vector3d stb = sc.s * (X.R * m.B.t);
		J.col(3) = -stb; // d/d(log s): the relative scale error
		N += J.transpose() * J / v;
		P += J.transpose() * skew(stb) / v;
	}
	Eigen::Matrix3d covR = sm2 * IR.inverse();
	Eigen::MatrixXd Nn = N.topLeftCorner(n, n);
	Eigen::MatrixXd cov = Nn.inverse();
	Eigen::MatrixXd G = cov * P.topRows(n);
	cov += G * covR * G.transpose();
	Predicted pr;
	pr.rot = std::sqrt(covR.trace());
	pr.trans = std::sqrt(cov.topLeftCorner(3, 3).trace());
	pr.scale = with_scale ? std::sqrt(cov(3, 3)) : 0;
	return pr;
}

Scene noisy_scene(unsigned seed, Scene *clean)
{
	Rigid X = test_X(seed, 0.3);
	if (seed % 5 == 4) {
		X.R = so3_exp(M_PI * X.R.col(0)); // X rotating by pi (Tsai's singularity)
	}
	double s = 0.037;
	*clean = make_scene(seed, 200, X, s, 0.1);
	Scene sc = *clean;
	std::mt19937_64 g(seed + 7777);
	add_noise(&sc.H, SIG_ROT_HAND, SIG_T_HAND, g);
	add_noise(&sc.E, SIG_ROT_EYE, SIG_T_EYE_M / s, g);
	return sc;
}

} // namespace

START_TEST(test_noisy_within_derived_tolerance)
{
	for (unsigned seed = 400; seed < 405; seed++) {
		Scene clean;
		Scene sc = noisy_scene(seed, &clean);
		std::vector<Movement> m = movements_pairs(sc);
		for (const MethodInfo *mi = method_table(); mi->name; mi++) {
			Predicted pr = predicted_errors(clean, mi->estimates_scale);
			Estimate e = mi->fn(m, opts_for(mi, sc.s));
			ck_assert_msg(e.ok, "%s: refused noisy data: %s", mi->name, e.why.c_str());
			double rot = rotation_distance(e.X.R, sc.X.R);
			double tr = (e.X.t - sc.X.t).norm();
			double se = std::fabs(e.scale / sc.s - 1);
			if (getenv("HE_TEST_VERBOSE")) {
				printf(
				    "%-17s seed %u rot %.2f trans %.2f scale %.2f (x predicted)\n",
				    mi->name, seed, rot / pr.rot, tr / pr.trans,
				    pr.scale > 0 ? se / pr.scale : 0.0);
			}
			ck_assert_msg(rot < NOISE_FACTOR * pr.rot,
			              "%s seed %u: rotation %g > %g x %g", mi->name, seed, rot,
			              NOISE_FACTOR, pr.rot);
			ck_assert_msg(tr < NOISE_FACTOR * pr.trans,
			              "%s seed %u: translation %g > %g x %g", mi->name, seed, tr,
			              NOISE_FACTOR, pr.trans);
			if (mi->estimates_scale) {
				ck_assert_msg(se < NOISE_FACTOR * pr.scale,
				              "%s seed %u: scale %g > %g x %g", mi->name, seed, se,
				              NOISE_FACTOR, pr.scale);
			} else {
				ck_assert(e.scale == sc.s);
			}
		}
	}
}
END_TEST

// ------------------------------------------------------------ refusals

namespace
{

// A scene whose hand rotations are all about one axis (z, any angle).
Scene single_axis_scene(unsigned seed, bool noisy)
{
	std::mt19937_64 g(seed);
	Scene sc;
	sc.X = test_X(seed, 0.3);
	sc.s = 0.05;
	std::uniform_real_distribution<double> u(-1.2, 1.2);
	for (int i = 0; i < 60; i++) {
		Rigid H;
		H.R = so3_exp(u(g) * Eigen::Vector3d::UnitZ());
		H.t = 0.1 * rand_unit(g);
		Rigid E = rigid_compose(H, sc.X);
		E.t /= sc.s;
		sc.H.push_back(H);
		sc.E.push_back(E);
	}
	if (noisy) {
		add_noise(&sc.H, SIG_ROT_HAND, SIG_T_HAND, g);
		add_noise(&sc.E, SIG_ROT_EYE, SIG_T_EYE_M / sc.s, g);
	}
	return sc;
}

void expect_refused(const std::vector<Movement> &m, const char *needle, const char *what)
{
	for (const MethodInfo *mi = method_table(); mi->name; mi++) {
		Estimate e = mi->fn(m, opts_for(mi, 0.05));
		ck_assert_msg(!e.ok, "%s accepted %s", mi->name, what);
		ck_assert_msg(strstr(e.why.c_str(), needle), "%s on %s: why = \"%s\"", mi->name,
		              what, e.why.c_str());
	}
}

} // namespace

START_TEST(test_parallel_axes_refused)
{
	for (int noisy = 0; noisy < 2; noisy++) {
		Scene sc = single_axis_scene(500 + noisy, noisy);
		expect_refused(movements_pairs(sc), "second axis",
		               noisy ? "noisy single-axis rotations" : "single-axis rotations");
	}
	// parallel but not identical frames: hand about z, still one axis after X
	Scene sc = make_scene(510, 40, test_X(510, 0.3), 1.0, 0.1);
	std::vector<Movement> m = movements_pairs(sc);
	for (auto &mv : m) {
		double a = rotation_angle(mv.A.R);
		mv.A.R = so3_exp(a * Eigen::Vector3d::UnitY());
		mv.B.R = sc.X.R.transpose() * mv.A.R * sc.X.R;
	}
	expect_refused(m, "second axis", "rotations about y only");
}
END_TEST

START_TEST(test_bad_input_refused)
{
	Scene sc = make_scene(600, 20, test_X(600, 0.3), 1.0, 0.1);
	std::vector<Movement> m = movements_pairs(sc);
	std::vector<Movement> one(m.begin(), m.begin() + 1);
	expect_refused(one, "at least 2", "one movement");
	expect_refused({}, "at least 2", "no movement");
	std::vector<Movement> bad = m;
	bad[3].B.t(1) = NAN;
	expect_refused(bad, "non-finite", "a NaN");
	bad = m;
	bad[2].A.R(0, 0) = INFINITY;
	expect_refused(bad, "non-finite", "an infinity");
	bad = m;
	bad[4].A.R *= 1.01;
	expect_refused(bad, "orthonormal", "a scaled rotation matrix");
	bad = m;
	bad[1].weight = 0;
	expect_refused(bad, "weight", "a zero weight");
	// no rotation at all
	bad = m;
	for (auto &mv : bad) {
		mv.A.R = mv.B.R = Eigen::Matrix3d::Identity();
	}
	expect_refused(bad, "rotate", "pure translations");
	// standard methods: the fixed scale must be positive
	for (const MethodInfo *mi = method_table(); mi->name; mi++) {
		if (mi->estimates_scale) {
			continue;
		}
		MethodOptions o;
		o.scale_fixed = -1;
		ck_assert(!mi->fn(m, o).ok);
		o.scale_fixed = NAN;
		ck_assert(!mi->fn(m, o).ok);
	}
}
END_TEST

// Extended methods need the eye to translate: pure rotations of the camera
// about its own centre (t_B = 0) leave the scale undetermined.
START_TEST(test_no_eye_translation_refused)
{
	Scene sc = make_scene(700, 20, test_X(700, 0.3), 1.0, 0.1);
	std::vector<Movement> m = movements_pairs(sc);
	for (auto &mv : m) {
		mv.B.t.setZero();
		mv.A.t = sc.X.t - mv.A.R * sc.X.t; // consistent with t_B = 0
	}
	for (const MethodInfo *mi = method_table(); mi->name; mi++) {
		Estimate e = mi->fn(m, opts_for(mi, 1.0));
		// Andreff's linear system fixes the magnitude of vec(R_X) only
		// through M t_B, so it is rank-deficient here as well.
		bool refuse = mi->estimates_scale || strcmp(mi->name, "andreff") == 0;
		if (refuse) {
			ck_assert_msg(!e.ok, "%s accepted a non-translating eye", mi->name);
			ck_assert_msg(strstr(e.why.c_str(), "translate"), "%s: why = \"%s\"",
			              mi->name, e.why.c_str());
		} else {
			check_exact(mi, e, sc, 0.1, "camera rotating about its centre");
		}
	}
}
END_TEST

// Invalid options of the nonlinear methods are refused before Ceres.
START_TEST(test_bad_options_refused)
{
	Scene sc = make_scene(800, 20, test_X(800, 0.3), 1.0, 0.1);
	std::vector<Movement> m = movements_pairs(sc);
	for (const MethodInfo *mi = method_table(); mi->name; mi++) {
		if (mi->linear) {
			continue;
		}
		MethodOptions o;
		o.lambda = NAN;
		ck_assert_msg(!mi->fn(m, o).ok, "%s accepted lambda NaN", mi->name);
		o.lambda = 2e6;
		o.max_iterations = 0;
		ck_assert_msg(!mi->fn(m, o).ok, "%s accepted 0 iterations", mi->name);
	}
}
END_TEST

// Eye movements that do not belong to the hand movements (or overflowing
// numbers): refused with a reason, never a crash or a non-finite result.
START_TEST(test_mismatched_streams_refused)
{
	Scene sc = make_scene(180, 40, test_X(180, 0.3), 1.0, 0.1);
	Scene other = make_scene(181, 40, test_X(181, 0.3), 1.0, 0.1);
	std::vector<Movement> m = movements_pairs(sc), o = movements_pairs(other);
	for (size_t k = 0; k < m.size(); k++) {
		m[k].B = o[k].B;
	}
	expect_refused(m, "disagree", "unrelated eye movements");
	m = movements_pairs(sc);
	for (auto &mv : m) {
		mv.A.t *= 1e300;
		mv.B.t *= 1e300;
	}
	for (const MethodInfo *mi = method_table(); mi->name; mi++) {
		Estimate e = mi->fn(m, opts_for(mi, 1.0));
		ck_assert_msg(!e.ok || (rigid_is_finite(e.X) && std::isfinite(e.scale)),
		              "%s: non-finite result on 1e300 translations", mi->name);
	}
}
END_TEST

// ---------------------------------------------------------------- OpenCV

namespace
{

cv::Mat to_cv(const Eigen::Matrix3d &R)
{
	cv::Mat m(3, 3, CV_64F);
	for (int r = 0; r < 3; r++) {
		for (int c = 0; c < 3; c++) {
			m.at<double>(r, c) = R(r, c);
		}
	}
	return m;
}

cv::Mat to_cv(const Eigen::Vector3d &t)
{
	cv::Mat m(3, 1, CV_64F);
	for (int r = 0; r < 3; r++) {
		m.at<double>(r, 0) = t(r);
	}
	return m;
}

} // namespace

// OpenCV's calibrateHandEye takes gripper2base = T_base_gripper = our hand
// pose H_i and target2cam = T_camera_target = E_i^-1 (metric: the eye is
// given in metres, as OpenCV cannot estimate the scale); it returns
// cam2gripper = T_gripper_camera = X. Both must agree on noise-free data.
START_TEST(test_opencv_agrees)
{
	const struct {
		const char *name;
		cv::HandEyeCalibrationMethod cv;
	} pairs[] = {{"tsai", cv::CALIB_HAND_EYE_TSAI},
	             {"park", cv::CALIB_HAND_EYE_PARK},
	             {"horaud", cv::CALIB_HAND_EYE_HORAUD},
	             {"daniilidis", cv::CALIB_HAND_EYE_DANIILIDIS},
	             {"andreff", cv::CALIB_HAND_EYE_ANDREFF}};
	for (unsigned seed = 900; seed < 903; seed++) {
		double s = 0.01;
		Scene sc = make_scene(seed, 12, test_X(seed, 0.3), s, 0.1);
		std::vector<cv::Mat> Rg, tg, Rc, tc;
		std::vector<Movement> m;
		for (size_t i = 0; i < sc.H.size(); i++) {
			Rigid Em = sc.E[i];
			Em.t *= s; // metres
			Rigid Ci = rigid_inverse(Em);
			Rg.push_back(to_cv(sc.H[i].R));
			tg.push_back(to_cv(sc.H[i].t));
			Rc.push_back(to_cv(Ci.R));
			tc.push_back(to_cv(Ci.t));
			if (i > 0) {
				m.push_back(make_movement(sc.H[i - 1], sc.H[i], sc.E[i - 1],
				                          sc.E[i], i - 1, i));
			}
		}
		for (const auto &p : pairs) {
			cv::Mat R, t;
			cv::calibrateHandEye(Rg, tg, Rc, tc, R, t, p.cv);
			Eigen::Matrix3d Rcv;
			Eigen::Vector3d tcv;
			for (int r = 0; r < 3; r++) {
				for (int c = 0; c < 3; c++) {
					Rcv(r, c) = R.at<double>(r, c);
				}
				tcv(r) = t.at<double>(r, 0);
			}
			MethodOptions o;
			o.scale_fixed = s;
			Estimate e = find_method(p.name)->fn(m, o);
			ck_assert_msg(e.ok, "%s: %s", p.name, e.why.c_str());
			double dr = rotation_distance(e.X.R, Rcv);
			double dt = (e.X.t - tcv).norm() / sc.X.t.norm();
			ck_assert_msg(dr < OPENCV_TOL, "%s: %g rad from OpenCV", p.name, dr);
			ck_assert_msg(dt < OPENCV_TOL, "%s: %g (relative) from OpenCV", p.name, dt);
			ck_assert(rotation_distance(Rcv, sc.X.R) < OPENCV_TOL);
		}
	}
}
END_TEST

static Suite *methods_suite(void)
{
	Suite *s = suite_create("methods");
	TCase *t = tcase_create("geometry");
	tcase_add_test(t, test_geometry_exp_log);
	tcase_add_test(t, test_geometry_quat_dq);
	tcase_add_test(t, test_table_names);
	suite_add_tcase(s, t);
	t = tcase_create("exact");
	tcase_set_timeout(t, 60);
	tcase_add_test(t, test_noise_free_exact);
	tcase_add_test(t, test_noise_free_extreme_rotations);
	tcase_add_test(t, test_noise_free_extreme_magnitudes);
	tcase_add_test(t, test_noise_free_two_movements);
	tcase_add_test(t, test_noise_free_weights);
	tcase_add_test(t, test_opencv_agrees);
	suite_add_tcase(s, t);
	t = tcase_create("noisy");
	tcase_set_timeout(t, 60);
	tcase_add_test(t, test_noisy_within_derived_tolerance);
	suite_add_tcase(s, t);
	t = tcase_create("refusals");
	tcase_add_test(t, test_parallel_axes_refused);
	tcase_add_test(t, test_bad_input_refused);
	tcase_add_test(t, test_mismatched_streams_refused);
	tcase_add_test(t, test_no_eye_translation_refused);
	tcase_add_test(t, test_bad_options_refused);
	suite_add_tcase(s, t);
	return s;
}

int main(void)
{
	SRunner *sr = srunner_create(methods_suite());
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int failed = srunner_ntests_failed(sr);
	srunner_free(sr);
	return failed ? EXIT_FAILURE : EXIT_SUCCESS;
}

// methods.cc: validation, shared building blocks and the standard hand-eye
// methods (Tsai-Lenz, Park-Martin, Horaud-Dornaika, Daniilidis, Andreff),
// plus the method table. The paper's extended methods are in methods_ext.cc.
//
// Frames (methods.hh): A X = X B(s), X = T_marker_camera, A the hand movement,
// B the eye movement. Hence R_A = R_X R_B R_X^T, the rotation axes satisfy
// n_A = R_X n_B, and (R_A - I) t_X = s R_X t_B - t_A.
// GCC 12 reports false "may be used uninitialized" warnings inside Eigen's
// fixed-size SVD and eigen solvers (Eigen 3.4 with -O2); -Werror would turn
// them into errors.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"

#include "methods.hh"

#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <exception>

#include "geometry.hh"
#include "robust.hh"

namespace he
{
namespace detail
{

namespace
{

// A rotation matrix of the input may deviate from orthonormality by this
// much (entries of R^T R - I, and det R - 1): float-precision quaternions
// converted to matrices stay below 1e-6.
constexpr double MAX_ROTATION_DEFECT = 1e-6;

// Only for the wording of a refusal: when the angle noise exceeds this
// fraction of the rotations themselves, the streams disagree rather than
// the motion being single-axis.
constexpr double MISMATCH_FRACTION = 0.2;

std::string fmt(const char *f, double a, double b = 0)
{
	char buf[256];
	std::snprintf(buf, sizeof buf, f, a, b);
	return buf;
}

// Validates one movement's numbers; index k for the message.
bool check_movement(const Movement &mv, size_t k, std::string *why)
{
	char buf[160];
	if (!rigid_is_finite(mv.A) || !rigid_is_finite(mv.B) || !std::isfinite(mv.weight)) {
		std::snprintf(buf, sizeof buf, "movement %zu has a non-finite value", k);
		*why = buf;
		return false;
	}
	if (rotation_defect(mv.A.R) > MAX_ROTATION_DEFECT ||
	    rotation_defect(mv.B.R) > MAX_ROTATION_DEFECT) {
		std::snprintf(buf, sizeof buf, "movement %zu: a rotation matrix is not orthonormal",
		              k);
		*why = buf;
		return false;
	}
	if (!(mv.weight > 0)) {
		std::snprintf(buf, sizeof buf, "movement %zu: weight must be positive", k);
		*why = buf;
		return false;
	}
	return true;
}

// RMS norm of v, scaled so that neither 1e-200 nor 1e200 under- or
// overflows.
double rms(const std::vector<Eigen::Vector3d> &v)
{
	double big = 0, s = 0;
	for (const auto &x : v) {
		big = std::max(big, x.cwiseAbs().maxCoeff());
	}
	if (v.empty() || !(big > 0) || !std::isfinite(big)) {
		return v.empty() ? 0 : big;
	}
	for (const auto &x : v) {
		s += (x / big).squaredNorm();
	}
	return big * std::sqrt(s / v.size());
}

// Rotation noise per rotation-vector component, estimated robustly from the
// scale-free consistency |angle(A) - angle(B)| (equal for a perfect match).
// It bounds the hand's own rotation noise from above.
double rotation_noise(const Prepared &p)
{
	std::vector<double> d(p.size());
	for (size_t k = 0; k < p.size(); k++) {
		d[k] = std::fabs(rotation_angle(p.Ra[k]) - rotation_angle(p.Rb[k]));
	}
	std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
	return he::MAD_TO_SIGMA * d[d.size() / 2];
}

// Refuses rotations about (nearly) one axis. The information of the hand
// rotation vectors a_k about a direction u is sum w (|a|^2 - (a.u)^2); for
// single-axis motion its minimum is only the noise, 2 sigma^2 sum w.
bool check_axes(const Prepared &p, std::string *why, double axis_snr)
{
	Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
	double wsum = 0;
	for (size_t k = 0; k < p.size(); k++) {
		Eigen::Vector3d a = so3_log(p.Ra[k]);
		M += p.w[k] * (a.squaredNorm() * Eigen::Matrix3d::Identity() - a * a.transpose());
		wsum += p.w[k];
	}
	Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(M);
	Eigen::Vector3d mu = es.eigenvalues();
	if (!(mu(2) > 0)) {
		*why = "the scope did not rotate: rotate it about two different axes";
		return false;
	}
	double sigma = rotation_noise(p);
	double floor = axis_snr * axis_snr * 2.0 * sigma * sigma * wsum;
	if (mu(0) > MIN_RECIPROCAL_CONDITION * mu(2) && mu(0) > floor) {
		return true;
	}
	double spread = std::sqrt(std::max(0.0, mu(0)) / wsum) * 180.0 / M_PI;
	double typical = std::sqrt(0.5 * M.trace() / wsum); // RMS rotation angle
	if (sigma > MISMATCH_FRACTION * typical) {
		*why = fmt("hand and eye rotation angles disagree (noise %.3g deg for %.3g deg "
		           "rotations): the streams do not match (time offset or pairing)",
		           sigma * 180.0 / M_PI, typical * 180.0 / M_PI);
	} else {
		*why = fmt("rotations about one axis only (%.3g deg about a second axis, noise "
		           "%.3g deg): rotate the scope about a second axis",
		           spread, sigma * 180.0 / M_PI);
	}
	return false;
}

// Fills the normalised translations of p.
bool normalise(const std::vector<Movement> &m, bool common_unit, double f, Prepared *p,
               std::string *why)
{
	for (size_t k = 0; k < m.size(); k++) {
		p->ta[k] = m[k].A.t;
		p->tb[k] = common_unit ? Eigen::Vector3d(f * m[k].B.t) : m[k].B.t;
	}
	double la = rms(p->ta), lb = rms(p->tb);
	if (common_unit) {
		double l = std::max(la, lb);
		p->len_a = p->len_b = l > 0 ? l : 1;
	} else {
		if (!(lb > 0)) {
			*why = "the camera did not translate, so the scale cannot be estimated: "
			       "move the scope sideways, not only rotate it";
			return false;
		}
		if (!(la > 0)) {
			*why = "the tracked target did not translate, so the scale cannot be "
			       "estimated: move the scope sideways, not only rotate it";
			return false;
		}
		p->len_a = la;
		p->len_b = lb;
	}
	if (!std::isfinite(p->len_a) || !std::isfinite(p->len_b)) {
		*why = "translations too large to represent";
		return false;
	}
	for (size_t k = 0; k < m.size(); k++) {
		p->ta[k] /= p->len_a;
		p->tb[k] /= p->len_b;
	}
	return true;
}

// Solves the symmetric positive semi-definite system N x = b; false if N is
// rank-deficient (MIN_RECIPROCAL_CONDITION) or not finite.
template <int K>
bool solve_normal(const Eigen::Matrix<double, K, K> &N, const Eigen::Matrix<double, K, 1> &b,
                  Eigen::Matrix<double, K, 1> *ret_x)
{
	if (!N.allFinite() || !b.allFinite()) {
		return false;
	}
	// Jacobi scaling so that the test does not depend on the columns' units.
	Eigen::Matrix<double, K, 1> d = N.diagonal().cwiseMax(0).cwiseSqrt();
	for (int i = 0; i < K; i++) {
		if (!(d(i) > 0)) {
			return false;
		}
		d(i) = 1.0 / d(i);
	}
	Eigen::Matrix<double, K, K> S = d.asDiagonal() * N * d.asDiagonal();
	Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, K, K>> es(S);
	Eigen::Matrix<double, K, 1> ev = es.eigenvalues();
	if (!(ev(0) > MIN_RECIPROCAL_CONDITION * ev(K - 1))) {
		return false;
	}
	Eigen::Matrix<double, K, 1> y =
	    es.eigenvectors() *
	    ((es.eigenvectors().transpose() * (d.asDiagonal() * b)).cwiseQuotient(ev));
	*ret_x = d.asDiagonal() * y;
	return ret_x->allFinite();
}

} // namespace

bool prepare(const std::vector<Movement> &m, bool common_unit, double eye_factor, Prepared *ret,
             std::string *why, double axis_snr)
{
	if (m.size() < 2) {
		*why = fmt("need at least 2 relative movements, got %.0f", (double)m.size());
		return false;
	}
	if (common_unit && !(std::isfinite(eye_factor) && eye_factor > 0)) {
		*why = "the fixed scale must be finite and positive";
		return false;
	}
	for (size_t k = 0; k < m.size(); k++) {
		if (!check_movement(m[k], k, why)) {
			return false;
		}
	}
	Prepared p;
	size_t n = m.size();
	p.Ra.resize(n);
	p.Rb.resize(n);
	p.qa.resize(n);
	p.qb.resize(n);
	p.ta.resize(n);
	p.tb.resize(n);
	p.w.resize(n);
	for (size_t k = 0; k < n; k++) {
		p.Ra[k] = nearest_rotation(m[k].A.R);
		p.Rb[k] = nearest_rotation(m[k].B.R);
		p.qa[k] = quat_from_rotation(p.Ra[k]);
		p.qb[k] = quat_from_rotation(p.Rb[k]);
		p.w[k] = m[k].weight;
	}
	if (!normalise(m, common_unit, eye_factor, &p, why) || !check_axes(p, why, axis_snr)) {
		return false;
	}
	*ret = std::move(p);
	return true;
}

bool rotation_quaternion(const Prepared &p, Eigen::Matrix3d *ret_R, std::string *why)
{
	Eigen::Matrix4d N = Eigen::Matrix4d::Zero();
	for (size_t k = 0; k < p.size(); k++) {
		Eigen::Matrix4d D =
		    quat_left(quat_to_wxyz(p.qa[k])) - quat_right(quat_to_wxyz(p.qb[k]));
		N += p.w[k] * D.transpose() * D;
	}
	Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> es(N);
	Eigen::Vector4d ev = es.eigenvalues();
	// A unique solution needs a one-dimensional null space: the gap to the
	// second eigenvalue must be resolvable.
	if (!ev.allFinite() || !(ev(1) - ev(0) > MIN_RECIPROCAL_CONDITION * ev(3))) {
		*why = "rotation system is degenerate: rotate the scope about a second axis";
		return false;
	}
	*ret_R = quat_from_wxyz(es.eigenvectors().col(0)).normalized().toRotationMatrix();
	return true;
}

bool translation_ls(const Prepared &p, const Eigen::Matrix3d &R, double s, Eigen::Vector3d *ret_t,
                    std::string *why)
{
	Eigen::Matrix3d N = Eigen::Matrix3d::Zero();
	Eigen::Vector3d b = Eigen::Vector3d::Zero();
	for (size_t k = 0; k < p.size(); k++) {
		Eigen::Matrix3d C = p.Ra[k] - Eigen::Matrix3d::Identity();
		Eigen::Vector3d r = s * (R * p.tb[k]) - p.ta[k];
		N += p.w[k] * C.transpose() * C;
		b += p.w[k] * C.transpose() * r;
	}
	if (!solve_normal<3>(N, b, ret_t)) {
		*why = "translation system is degenerate: rotate the scope about a second axis";
		return false;
	}
	return true;
}

bool translation_scale_ls(const Prepared &p, const Eigen::Matrix3d &R, Eigen::Vector3d *ret_t,
                          double *ret_s, std::string *why)
{
	Eigen::Matrix4d N = Eigen::Matrix4d::Zero();
	Eigen::Vector4d b = Eigen::Vector4d::Zero();
	for (size_t k = 0; k < p.size(); k++) {
		Eigen::Matrix<double, 3, 4> C;
		C.leftCols<3>() = p.Ra[k] - Eigen::Matrix3d::Identity();
		C.col(3) = -(R * p.tb[k]);
		N += p.w[k] * C.transpose() * C;
		b += p.w[k] * C.transpose() * (-p.ta[k]);
	}
	Eigen::Vector4d x;
	if (!solve_normal<4>(N, b, &x)) {
		*why = "translation and scale cannot be separated: translate the scope while "
		       "rotating it about two axes";
		return false;
	}
	if (!(x(3) > 0)) {
		*why = "the scale came out negative: the eye trajectory does not match the hand "
		       "(mirrored, or a different motion)";
		return false;
	}
	*ret_t = x.head<3>();
	*ret_s = x(3);
	return true;
}

Estimate denormalise(const Prepared &p, const Rigid &Xn, double s_n)
{
	Estimate e;
	e.X.R = Xn.R;
	e.X.t = Xn.t * p.len_a;
	e.scale = s_n * p.len_a / p.len_b;
	e.ok = rigid_is_finite(e.X) && std::isfinite(e.scale) && e.scale > 0;
	if (!e.ok) {
		e.why = "the solution is not finite";
	}
	return e;
}

void align_quaternion_signs(Prepared *p, const Eigen::Quaterniond &q)
{
	for (size_t k = 0; k < p->size(); k++) {
		Eigen::Quaterniond pred = q * p->qb[k] * q.conjugate();
		if (pred.coeffs().dot(p->qa[k].coeffs()) < 0) {
			p->qa[k].coeffs() = -p->qa[k].coeffs();
		}
	}
}

// ------------------------------------------------------------ Daniilidis

namespace
{

// The 6x8 block of one movement: with a = vec(q_A), b = vec(q_B), a', b' the
// vector parts of the dual parts, [a - b, [a + b]x, 0, 0; a' - b',
// [a' + b']x, a - b, [a + b]x] (q; q') = 0 (Daniilidis 1999, eq. 31).
Eigen::Matrix<double, 6, 8> dq_block(const Eigen::Quaterniond &qa, const Eigen::Vector3d &ta,
                                     const Eigen::Quaterniond &qb, const Eigen::Vector3d &tb)
{
	Eigen::Quaterniond da = Eigen::Quaterniond(0, ta.x(), ta.y(), ta.z()) * qa;
	Eigen::Quaterniond db = Eigen::Quaterniond(0, tb.x(), tb.y(), tb.z()) * qb;
	Eigen::Vector3d a = qa.vec(), b = qb.vec(), a1 = 0.5 * da.vec(), b1 = 0.5 * db.vec();
	Eigen::Matrix<double, 6, 8> T = Eigen::Matrix<double, 6, 8>::Zero();
	T.block<3, 1>(0, 0) = a - b;
	T.block<3, 3>(0, 1) = skew(a + b);
	T.block<3, 1>(3, 0) = a1 - b1;
	T.block<3, 3>(3, 1) = skew(a1 + b1);
	T.block<3, 1>(3, 4) = a - b;
	T.block<3, 3>(3, 5) = skew(a + b);
	return T;
}

// Picks x = l1 v7 + l2 v8 with |q| = 1 and q . q' = 0 (the two constraints
// of a unit dual quaternion). In the eigenbasis of the form
// l^T M l = q . q' the zero set is two lines; the true one maximises |q|^2
// per |l|^2 (the other is the spurious (0, q) null vector).
bool dq_combine(const Eigen::Matrix<double, 8, 1> &v7, const Eigen::Matrix<double, 8, 1> &v8,
                Eigen::Matrix<double, 8, 1> *ret_x)
{
	Eigen::Vector4d u1 = v7.head<4>(), w1 = v7.tail<4>(), u2 = v8.head<4>(), w2 = v8.tail<4>();
	Eigen::Matrix2d M, N;
	M << u1.dot(w1), 0.5 * (u1.dot(w2) + u2.dot(w1)), 0.5 * (u1.dot(w2) + u2.dot(w1)),
	    u2.dot(w2);
	N << u1.dot(u1), u1.dot(u2), u1.dot(u2), u2.dot(u2);
	Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(M);
	double m1 = es.eigenvalues()(0), m2 = es.eigenvalues()(1);
	// m1 <= 0 <= m2 for exact data; noise may close the gap: clamp.
	double c, s;
	if (m1 >= 0) {
		c = 1, s = 0;
	} else if (m2 <= 0) {
		c = 0, s = 1;
	} else {
		double phi = std::atan(std::sqrt(-m1 / m2));
		c = std::cos(phi), s = std::sin(phi);
	}
	Eigen::Vector2d d1 = es.eigenvectors() * Eigen::Vector2d(c, s);
	Eigen::Vector2d d2 = es.eigenvectors() * Eigen::Vector2d(c, -s);
	Eigen::Vector2d d = d1.dot(N * d1) >= d2.dot(N * d2) ? d1 : d2;
	double nq = d.dot(N * d);
	if (!(nq > 0)) {
		return false;
	}
	d /= std::sqrt(nq);
	*ret_x = d(0) * v7 + d(1) * v8;
	return ret_x->allFinite();
}

} // namespace

bool daniilidis_solve(const Prepared &p, double s, Rigid *ret_X, std::string *why)
{
	Eigen::MatrixXd T(6 * p.size(), 8);
	for (size_t k = 0; k < p.size(); k++) {
		T.block<6, 8>(6 * k, 0) =
		    std::sqrt(p.w[k]) * dq_block(p.qa[k], p.ta[k], p.qb[k], s * p.tb[k]);
	}
	// QR first, then the SVD of the 8x8 triangle: same singular vectors,
	// linear in the number of movements.
	Eigen::HouseholderQR<Eigen::MatrixXd> qr(T);
	Eigen::Matrix<double, 8, 8> Rt = qr.matrixQR().topRows(8).triangularView<Eigen::Upper>();
	Eigen::JacobiSVD<Eigen::Matrix<double, 8, 8>> svd(Rt, Eigen::ComputeFullV);
	Eigen::Matrix<double, 8, 1> sv = svd.singularValues();
	// rank 6 needed: the sixth singular value must be resolvable (squared,
	// it compares to the normal-matrix threshold)
	if (!sv.allFinite() || !(sv(5) * sv(5) > MIN_RECIPROCAL_CONDITION * sv(0) * sv(0))) {
		*why = "dual-quaternion system is rank-deficient: rotate the scope about a "
		       "second axis";
		return false;
	}
	Eigen::Matrix<double, 8, 1> x;
	if (!dq_combine(svd.matrixV().col(6), svd.matrixV().col(7), &x)) {
		*why = "dual-quaternion constraints have no solution (inconsistent data)";
		return false;
	}
	DualQuat q;
	q.r = quat_from_wxyz(x.head<4>());
	q.d = quat_from_wxyz(x.tail<4>());
	*ret_X = dq_to_rigid(q);
	return rigid_is_finite(*ret_X);
}

} // namespace detail

// ------------------------------------------------------ standard methods

namespace
{

using detail::Prepared;

// Tsai-Lenz: largest rotation solved for directly (tan(th/2) = 1), and the
// number of solves in rotated eye frames before giving up.
constexpr double TSAI_MAX_ANGLE = M_PI / 2;
constexpr int TSAI_ATTEMPTS = 4;

// Tsai-Lenz 1989 in an eye frame rotated by C: with P = 2 sin(th/2) n
// (modified Rodrigues) and g = tan(th_Y/2) n_Y (Gibbs vector of
// Y = R_X C^T, which maps the rotated eye axes C n_B to n_A),
// P_A - C P_B = g x (P_A + C P_B), i.e. skew(P_A + C P_B) g = C P_B - P_A in
// least squares; then Y from g (Cayley) and R_X = Y C.
bool tsai_gibbs(const Prepared &p, const Eigen::Matrix3d &C, Eigen::Matrix3d *ret_R)
{
	Eigen::Matrix3d N = Eigen::Matrix3d::Zero();
	Eigen::Vector3d b = Eigen::Vector3d::Zero();
	for (size_t k = 0; k < p.size(); k++) {
		Eigen::Vector3d Pa = 2.0 * p.qa[k].vec(), Pb = 2.0 * (C * p.qb[k].vec());
		Eigen::Matrix3d S = skew(Pa + Pb);
		N += p.w[k] * S.transpose() * S;
		b += p.w[k] * S.transpose() * (Pb - Pa);
	}
	Eigen::Vector3d g;
	if (!detail::solve_normal<3>(N, b, &g)) {
		return false;
	}
	Eigen::Matrix3d Y =
	    Eigen::Quaterniond(1.0, g.x(), g.y(), g.z()).normalized().toRotationMatrix();
	*ret_R = Y * C;
	return true;
}

// Rotation by Tsai-Lenz. Their Gibbs-vector system is singular for a
// rotation of pi and loses accuracy as tan(th/2) grows, so when the solution
// rotates by more than TSAI_MAX_ANGLE (or the system is singular) it is
// solved again in an eye frame rotated by the previous estimate (or by a
// quarter turn), where the remaining rotation is small. Same equations, no
// restriction on X.
bool rotation_tsai(const Prepared &p, Eigen::Matrix3d *ret_R, std::string *why)
{
	Eigen::Matrix3d C = Eigen::Matrix3d::Identity(), R;
	bool have = false;
	for (int attempt = 0; attempt < TSAI_ATTEMPTS; attempt++) {
		if (tsai_gibbs(p, C, &R)) {
			have = true;
			if (rotation_distance(R, C) <= TSAI_MAX_ANGLE) {
				break;
			}
			C = R;
		} else {
			Eigen::Vector3d axis = Eigen::Vector3d::Unit(attempt % 3);
			C = so3_exp(0.5 * M_PI * axis) * C;
		}
	}
	if (!have) {
		*why = "Tsai-Lenz rotation system is degenerate: rotate the scope about a second "
		       "axis";
		return false;
	}
	*ret_R = R;
	return true;
}

// Rotation by Park-Martin 1994: the rotation vectors satisfy a = R_X b; R_X
// is the least-squares rotation (orthogonal Procrustes; equal to Park-Martin's
// (M^T M)^-1/2 M^T when that exists, and also defined for two movements).
bool rotation_park(const Prepared &p, Eigen::Matrix3d *ret_R, std::string *why)
{
	Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
	for (size_t k = 0; k < p.size(); k++) {
		H += p.w[k] * so3_log(p.Rb[k]) * so3_log(p.Ra[k]).transpose();
	}
	Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
	Eigen::Vector3d sv = svd.singularValues();
	if (!sv.allFinite() ||
	    !(sv(1) * sv(1) > detail::MIN_RECIPROCAL_CONDITION * sv(0) * sv(0))) {
		*why = "Park-Martin rotation system is degenerate: rotate the scope about a second "
		       "axis";
		return false;
	}
	Eigen::Matrix3d U = svd.matrixU(), V = svd.matrixV();
	Eigen::Vector3d d(1, 1, (V * U.transpose()).determinant() < 0 ? -1 : 1);
	*ret_R = V * d.asDiagonal() * U.transpose();
	return true;
}

using RotationFn = bool (*)(const Prepared &, Eigen::Matrix3d *, std::string *);

// Standard method: rotation by rot, then translation from (5) with s fixed.
Estimate two_step(const std::vector<Movement> &m, const MethodOptions &o, RotationFn rot)
{
	Estimate e;
	Prepared p;
	Rigid Xn;
	if (!detail::prepare(m, true, o.scale_fixed, &p, &e.why) || !rot(p, &Xn.R, &e.why) ||
	    !detail::translation_ls(p, Xn.R, 1.0, &Xn.t, &e.why)) {
		return e;
	}
	e = detail::denormalise(p, Xn, 1.0);
	e.scale = o.scale_fixed;
	return e;
}

Estimate method_tsai(const std::vector<Movement> &m, const MethodOptions &o)
{
	return two_step(m, o, rotation_tsai);
}

Estimate method_park(const std::vector<Movement> &m, const MethodOptions &o)
{
	return two_step(m, o, rotation_park);
}

Estimate method_horaud(const std::vector<Movement> &m, const MethodOptions &o)
{
	return two_step(m, o, detail::rotation_quaternion);
}

Estimate method_daniilidis(const std::vector<Movement> &m, const MethodOptions &o)
{
	Estimate e;
	Prepared p;
	Rigid Xn;
	if (!detail::prepare(m, true, o.scale_fixed, &p, &e.why) ||
	    !detail::daniilidis_solve(p, 1.0, &Xn, &e.why)) {
		return e;
	}
	e = detail::denormalise(p, Xn, 1.0);
	e.scale = o.scale_fixed;
	return e;
}

} // namespace

// ---------------------------------------------------------------- Andreff

namespace detail
{

// Andreff, Horaud, Espiau 2001: linear system in x = (vec(M), t_X), vec
// column-major, with M = R_X (scaled: M = s R_X when with_scale):
//   (I3 (x) R_A - R_B^T (x) I3) vec(M) = 0          (R_A M = M R_B)
//   -(c t_B^T (x) I3) vec(M) + (R_A - I) t_X = -t_A  ((5), c = 1)
// in weighted least squares. *ret_M and *ret_t are the raw solution.
bool andreff_linear(const Prepared &p, Eigen::Matrix3d *ret_M, Eigen::Vector3d *ret_t,
                    std::string *why)
{
	using Mat12 = Eigen::Matrix<double, 12, 12>;
	using Vec12 = Eigen::Matrix<double, 12, 1>;
	Mat12 N = Mat12::Zero();
	Vec12 b = Vec12::Zero();
	Eigen::Matrix3d I = Eigen::Matrix3d::Identity();
	for (size_t k = 0; k < p.size(); k++) {
		Eigen::Matrix<double, 12, 12> J = Eigen::Matrix<double, 12, 12>::Zero();
		Vec12 r = Vec12::Zero();
		for (int c = 0; c < 3; c++) {
			for (int d = 0; d < 3; d++) {
				// block (c, d) of I (x) R_A - R_B^T (x) I
				J.block<3, 3>(3 * c, 3 * d) =
				    (c == d ? p.Ra[k] : Eigen::Matrix3d::Zero()) -
				    p.Rb[k](d, c) * I;
			}
			J.block<3, 3>(9, 3 * c) = -p.tb[k](c) * I;
		}
		J.block<3, 3>(9, 9) = p.Ra[k] - I;
		r.tail<3>() = -p.ta[k];
		N += p.w[k] * J.transpose() * J;
		b += p.w[k] * J.transpose() * r;
	}
	Vec12 x;
	if (!solve_normal<12>(N, b, &x)) {
		*why = "Andreff's linear system is rank-deficient: rotate the scope about a second "
		       "axis and translate it";
		return false;
	}
	*ret_M = Eigen::Map<const Eigen::Matrix3d>(x.data());
	*ret_t = x.tail<3>();
	return true;
}

} // namespace detail

namespace
{

// Andreff with known scale: M ~ R_X, made a rotation (det normalised to 1,
// then the nearest rotation); t_X from the same linear solution.
Estimate method_andreff(const std::vector<Movement> &m, const MethodOptions &o)
{
	Estimate e;
	Prepared p;
	Eigen::Matrix3d M;
	Rigid Xn;
	if (!detail::prepare(m, true, o.scale_fixed, &p, &e.why) ||
	    !detail::andreff_linear(p, &M, &Xn.t, &e.why)) {
		return e;
	}
	if (!(M.determinant() > 0)) {
		e.why = "Andreff's rotation came out as a reflection (inconsistent data)";
		return e;
	}
	Xn.R = nearest_rotation(M / std::cbrt(M.determinant()));
	e = detail::denormalise(p, Xn, 1.0);
	e.scale = o.scale_fixed;
	return e;
}

// Every table entry runs behind this: no C++ exception (std::bad_alloc from
// a vector, say) leaves a method; it becomes a refusal.
template <MethodFn F>
Estimate guarded(const std::vector<Movement> &m, const MethodOptions &o) noexcept
{
	Estimate e;
	try {
		return F(m, o);
	} catch (const std::exception &ex) {
		e.why = "internal error: ";
		e.why += ex.what();
	} catch (...) {
		e.why = "internal error";
	}
	return e;
}

const MethodInfo METHODS[] = {
    {.name = "tsai", .fn = guarded<method_tsai>, .estimates_scale = false, .linear = true},
    {.name = "park", .fn = guarded<method_park>, .estimates_scale = false, .linear = true},
    {.name = "horaud", .fn = guarded<method_horaud>, .estimates_scale = false, .linear = true},
    {.name = "daniilidis",
     .fn = guarded<method_daniilidis>,
     .estimates_scale = false,
     .linear = true},
    {.name = "andreff", .fn = guarded<method_andreff>, .estimates_scale = false, .linear = true},
    {.name = "dq-scale-sep",
     .fn = guarded<detail::method_dq_scale_sep>,
     .estimates_scale = true,
     .linear = true},
    {.name = "horaud-scale-sep",
     .fn = guarded<detail::method_horaud_scale_sep>,
     .estimates_scale = true,
     .linear = false},
    {.name = "nonlin-eq7",
     .fn = guarded<detail::method_nonlin_eq7>,
     .estimates_scale = true,
     .linear = false},
    {.name = "nonlin-eq15",
     .fn = guarded<detail::method_nonlin_eq15>,
     .estimates_scale = true,
     .linear = false},
    {.name = "andreff-scale",
     .fn = guarded<detail::method_andreff_scale>,
     .estimates_scale = true,
     .linear = true},
    {.name = nullptr, .fn = nullptr, .estimates_scale = false, .linear = false},
};

} // namespace

const MethodInfo *method_table()
{
	return METHODS;
}

const MethodInfo *find_method(const char *name)
{
	if (!name) {
		return nullptr;
	}
	for (const MethodInfo *mi = METHODS; mi->name; mi++) {
		if (std::strcmp(mi->name, name) == 0) {
			return mi;
		}
	}
	return nullptr;
}

} // namespace he

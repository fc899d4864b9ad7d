// joint_hand.cc: the hand stream at arbitrary instants for the joint method:
// local quadratic models (light smoothing + interpolation with derivatives,
// so that the time offset can be refined) and plain linear/SLERP lookup.
#include "joint_private.hh"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>

namespace he
{
namespace jointp
{

namespace
{

constexpr double kTinyAngle = 1e-12; // below: first-order exp/log
constexpr int kQuadTerms = 3;        // 1, delta, delta^2

// Index of the first sample with stamp > t.
size_t upper(const std::vector<he_pose> &hand, double t)
{
	auto it = std::upper_bound(hand.begin(), hand.end(), t,
	                           [](double v, const he_pose &p) { return v < p.t; });
	return (size_t)(it - hand.begin());
}

// Samples [lo, hi) around tau: the smoothing window, at least 3 samples.
bool window(const std::vector<he_pose> &hand, double tau, double half_s, size_t *lo, size_t *hi)
{
	size_t n = hand.size();
	if (n < (size_t)kQuadTerms || tau < hand.front().t || tau > hand.back().t) {
		return false;
	}
	size_t u = upper(hand, tau); // hand[u-1].t <= tau < hand[u].t (u may be n)
	size_t a = u > 0 ? u - 1 : 0, b = std::min(u + 1, n);
	while (a > 0 && hand[a - 1].t >= tau - half_s) {
		a--;
	}
	while (b < n && hand[b].t <= tau + half_s) {
		b++;
	}
	while (b - a < (size_t)kQuadTerms) {
		if (a > 0 && (b >= n || tau - hand[a - 1].t < hand[b].t - tau)) {
			a--;
		} else if (b < n) {
			b++;
		} else {
			return false;
		}
	}
	*lo = a;
	*hi = b;
	return true;
}

} // namespace

Eigen::Matrix3d so3_exp(const Eigen::Vector3d &w)
{
	double th = w.norm();
	if (th < kTinyAngle) {
		Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
		R(0, 1) = -w.z();
		R(1, 0) = w.z();
		R(0, 2) = w.y();
		R(2, 0) = -w.y();
		R(1, 2) = -w.x();
		R(2, 1) = w.x();
		return R;
	}
	return Eigen::AngleAxisd(th, w / th).toRotationMatrix();
}

Eigen::Vector3d so3_log(const Eigen::Matrix3d &R)
{
	Eigen::AngleAxisd aa(Eigen::Quaterniond(R).normalized());
	double a = aa.angle();
	if (a > M_PI) {
		a -= 2 * M_PI;
	}
	return a * aa.axis();
}

Eigen::Matrix3d project_rotation(const Eigen::Matrix3d &M)
{
	Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
	Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
	D(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1 : 1;
	return svd.matrixU() * D * svd.matrixV().transpose();
}

Rigid pose_to_rigid(const he_pose &p)
{
	Rigid T;
	T.R = Eigen::Quaterniond(p.q[0], p.q[1], p.q[2], p.q[3]).normalized().toRotationMatrix();
	T.t = Eigen::Vector3d(p.p[0], p.p[1], p.p[2]);
	return T;
}

bool hand_local(const std::vector<he_pose> &hand, double tau, double half_s, double max_gap_s,
                HandLocal *ret)
{
	size_t lo, hi;
	if (!window(hand, tau, half_s, &lo, &hi)) {
		return false;
	}
	for (size_t k = lo + 1; k < hi; k++) {
		if (hand[k].t - hand[k - 1].t > max_gap_s) {
			return false;
		}
	}
	// Reference rotation: the sample nearest tau; delta scaled by hs so the
	// normal equations stay well conditioned.
	size_t near = lo;
	for (size_t k = lo; k < hi; k++) {
		if (std::fabs(hand[k].t - tau) < std::fabs(hand[near].t - tau)) {
			near = k;
		}
	}
	double hs = std::max(hand[hi - 1].t - tau, tau - hand[lo].t);
	Eigen::Matrix3d R0 = pose_to_rigid(hand[near]).R;
	Eigen::Matrix3d N = Eigen::Matrix3d::Zero();
	Eigen::Matrix<double, 3, 6> rhs = Eigen::Matrix<double, 3, 6>::Zero();
	for (size_t k = lo; k < hi; k++) {
		Rigid T = pose_to_rigid(hand[k]);
		double u = (hand[k].t - tau) / hs;
		Eigen::Vector3d b(1, u, u * u);
		Eigen::Matrix<double, 6, 1> y;
		y << so3_log(R0.transpose() * T.R), T.t;
		N += b * b.transpose();
		rhs += b * y.transpose();
	}
	Eigen::Matrix<double, 3, 6> c = N.ldlt().solve(rhs);
	if (!c.allFinite()) {
		return false;
	}
	HandLocal h;
	// Residuals of the fit: the hand's own noise (the motion is smooth).
	for (size_t k = lo; k < hi; k++) {
		Rigid T = pose_to_rigid(hand[k]);
		double u = (hand[k].t - tau) / hs;
		Eigen::Vector3d b(1, u, u * u);
		Eigen::Matrix<double, 1, 6> e;
		e << so3_log(R0.transpose() * T.R).transpose(), T.t.transpose();
		e -= b.transpose() * c;
		h.rss_w += e.head<3>().cwiseAbs2().transpose();
		h.rss_p += e.tail<3>().cwiseAbs2().transpose();
	}
	h.dof = (int)(hi - lo) - kQuadTerms;
	h.lev0 = N.inverse()(0, 0);
	h.tau0 = tau;
	h.R0 = R0;
	double sc[kQuadTerms] = {1, 1 / hs, 1 / (hs * hs)};
	for (int j = 0; j < kQuadTerms; j++) {
		h.w[j] = sc[j] * c.row(j).head<3>().transpose();
		h.p[j] = sc[j] * c.row(j).tail<3>().transpose();
	}
	h.t_lo = hand[lo].t;
	h.t_hi = hand[hi - 1].t;
	h.reach = hs;
	*ret = h;
	return true;
}

Rigid hand_eval(const HandLocal &h, double d)
{
	Rigid T;
	T.R = h.R0 * so3_exp(h.w[0] + d * h.w[1] + d * d * h.w[2]);
	T.t = h.p[0] + d * h.p[1] + d * d * h.p[2];
	return T;
}

bool hand_interp(const std::vector<he_pose> &hand, double t, double max_gap_s, Rigid *ret)
{
	size_t n = hand.size();
	if (n < 2 || t < hand.front().t || t > hand.back().t) {
		return false;
	}
	size_t u = std::min(upper(hand, t), n - 1);
	size_t l = u - 1;
	double dt = hand[u].t - hand[l].t;
	if (dt > max_gap_s || dt <= 0) {
		return false;
	}
	double a = (t - hand[l].t) / dt;
	Eigen::Quaterniond q0(hand[l].q[0], hand[l].q[1], hand[l].q[2], hand[l].q[3]);
	Eigen::Quaterniond q1(hand[u].q[0], hand[u].q[1], hand[u].q[2], hand[u].q[3]);
	Rigid T;
	T.R = q0.normalized().slerp(a, q1.normalized()).toRotationMatrix();
	for (int k = 0; k < 3; k++) {
		T.t[k] = (1 - a) * hand[l].p[k] + a * hand[u].p[k];
	}
	*ret = T;
	return true;
}

} // namespace jointp
} // namespace he

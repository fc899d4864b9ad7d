// joint_init.cc: helpers of the joint pipeline: coarse time offset by
// angular-speed correlation, relative movements, a linear initialiser.
#include "joint.hh"
#include "joint_private.hh"

#include <Eigen/QR>
#include <Eigen/SVD>
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <random>

namespace he
{

namespace
{

constexpr double kSpeedBaseline = 0.08; // s, baseline of the angular speeds
constexpr double kSearchStep = 0.005;   // s, coarse grid of the offset search
constexpr int kMinOverlap = 20;         // speed samples needed for a correlation
constexpr int kMovementTries = 50;      // random draws per wanted movement
constexpr double kClipMads = 4;         // speed clipping, robust sigmas above the median

// Clips values above median + kClipMads robust sigmas (outlier spikes must
// not dominate a correlation).
void clip_robust(std::vector<double> *v)
{
	if (v->empty()) {
		return;
	}
	std::vector<double> s = *v;
	std::nth_element(s.begin(), s.begin() + s.size() / 2, s.end());
	double med = s[s.size() / 2];
	for (double &x : s) {
		x = std::fabs(x - med);
	}
	std::nth_element(s.begin(), s.begin() + s.size() / 2, s.end());
	double cap = med + kClipMads * 1.4826 * s[s.size() / 2];
	for (double &x : *v) {
		x = std::min(x, cap);
	}
}

// Angular speed of the eye at the midpoints of pairs (i, i+m), m frames
// about kSpeedBaseline apart; a median of 3 removes isolated outliers.
void eye_speeds(const std::vector<he_pose> &eye, std::vector<double> *t, std::vector<double> *w,
                std::vector<double> *dt)
{
	size_t n = eye.size();
	double span = eye.back().t - eye.front().t;
	double rate = (n - 1) / span;
	size_t m = std::max<size_t>(1, (size_t)std::lround(kSpeedBaseline * rate));
	std::vector<double> raw;
	for (size_t i = 0; i + m < n; i++) {
		Rigid a = jointp::pose_to_rigid(eye[i]), b = jointp::pose_to_rigid(eye[i + m]);
		double d = eye[i + m].t - eye[i].t;
		t->push_back(0.5 * (eye[i].t + eye[i + m].t));
		dt->push_back(d);
		raw.push_back(jointp::so3_log(a.R.transpose() * b.R).norm() / d);
	}
	w->resize(raw.size());
	for (size_t i = 0; i < raw.size(); i++) {
		double v[3] = {raw[i > 0 ? i - 1 : i], raw[i], raw[i + 1 < raw.size() ? i + 1 : i]};
		std::sort(v, v + 3);
		(*w)[i] = v[1];
	}
	clip_robust(w);
}

// Pearson correlation of the eye speeds with the hand's over the same
// baselines, at offset d; NaN if the overlap is too short.
double speed_corr(const std::vector<he_pose> &hand, const std::vector<double> &te,
                  const std::vector<double> &we, const std::vector<double> &dte, double d)
{
	double sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
	int n = 0;
	for (size_t i = 0; i < te.size(); i++) {
		Rigid a, b;
		double h = 0.5 * dte[i];
		if (!jointp::hand_interp(hand, te[i] + d - h, 1e9, &a) ||
		    !jointp::hand_interp(hand, te[i] + d + h, 1e9, &b)) {
			continue;
		}
		double x = jointp::so3_log(a.R.transpose() * b.R).norm() / dte[i], y = we[i];
		sx += x;
		sy += y;
		sxx += x * x;
		syy += y * y;
		sxy += x * y;
		n++;
	}
	if (n < kMinOverlap) {
		return NAN;
	}
	double cxy = sxy - sx * sy / n, cxx = sxx - sx * sx / n, cyy = syy - sy * sy / n;
	if (cxx <= 0 || cyy <= 0) {
		return NAN;
	}
	return cxy / std::sqrt(cxx * cyy);
}

} // namespace

int joint_offset_by_correlation(const std::vector<he_pose> &hand, const std::vector<he_pose> &eye,
                                double centre, double range, double *ret_offset)
{
	if (hand.size() < 2 || eye.size() < 3 || !(range >= 0)) {
		return -ENODATA;
	}
	std::vector<double> te, we, dte;
	eye_speeds(eye, &te, &we, &dte);
	int steps = (int)std::ceil(range / kSearchStep);
	std::vector<double> c(2 * steps + 1, NAN);
	int best = -1;
	for (int k = -steps; k <= steps; k++) {
		double v = speed_corr(hand, te, we, dte, centre + k * kSearchStep);
		c[k + steps] = v;
		if (std::isfinite(v) && (best < 0 || v > c[best])) {
			best = k + steps;
		}
	}
	if (best < 0) {
		return -ENODATA;
	}
	double d = centre + (best - steps) * kSearchStep;
	if (best > 0 && best < 2 * steps && std::isfinite(c[best - 1]) &&
	    std::isfinite(c[best + 1])) {
		double den = c[best - 1] - 2 * c[best] + c[best + 1];
		if (den < 0) {
			d += 0.5 * kSearchStep * (c[best - 1] - c[best + 1]) / den;
		}
	}
	*ret_offset = d;
	return 0;
}

std::vector<Movement> joint_movements(const std::vector<he_pose> &hand,
                                      const std::vector<he_pose> &eye, double offset,
                                      double max_gap_s, int n_max, double min_angle_rad,
                                      unsigned seed)
{
	std::vector<Rigid> H, E;
	std::vector<int> idx;
	for (size_t i = 0; i < eye.size(); i++) {
		Rigid h;
		if (jointp::hand_interp(hand, eye[i].t + offset, max_gap_s, &h)) {
			H.push_back(h);
			E.push_back(jointp::pose_to_rigid(eye[i]));
			idx.push_back((int)i);
		}
	}
	std::vector<Movement> mv;
	if (H.size() < 2) {
		return mv;
	}
	std::mt19937_64 rng(seed);
	std::uniform_int_distribution<size_t> pick(0, H.size() - 1);
	for (long tries = 0; tries < (long)kMovementTries * n_max && (int)mv.size() < n_max;
	     tries++) {
		size_t i = pick(rng), j = pick(rng);
		if (i == j) {
			continue;
		}
		if (i > j) {
			std::swap(i, j);
		}
		Movement m;
		m.A.R = H[i].R.transpose() * H[j].R;
		m.A.t = H[i].R.transpose() * (H[j].t - H[i].t);
		m.B.R = E[i].R.transpose() * E[j].R;
		m.B.t = E[i].R.transpose() * (E[j].t - E[i].t);
		if (jointp::so3_log(m.A.R).norm() < min_angle_rad ||
		    jointp::so3_log(m.B.R).norm() < min_angle_rad) {
			continue;
		}
		m.i = idx[i];
		m.j = idx[j];
		mv.push_back(m);
	}
	return mv;
}

Estimate joint_linear_init(const std::vector<Movement> &mv)
{
	Estimate e;
	if (mv.size() < 3) {
		e.why = "too few movements";
		return e;
	}
	// R_A R_X = R_X R_B  =>  alpha = R_X beta (rotation vectors).
	Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
	for (const Movement &m : mv) {
		M += jointp::so3_log(m.A.R) * jointp::so3_log(m.B.R).transpose();
	}
	e.X.R = jointp::project_rotation(M);
	// (R_A - I) t_X - s R_X t_B = -t_A, columns scaled for conditioning.
	Eigen::MatrixXd A(3 * mv.size(), 4);
	Eigen::VectorXd b(3 * mv.size());
	for (size_t k = 0; k < mv.size(); k++) {
		A.block<3, 3>(3 * k, 0) = mv[k].A.R - Eigen::Matrix3d::Identity();
		A.block<3, 1>(3 * k, 3) = -e.X.R * mv[k].B.t;
		b.segment<3>(3 * k) = -mv[k].A.t;
	}
	Eigen::Vector4d cs = A.colwise().norm().transpose();
	if (!(cs.minCoeff() > 0) || !cs.allFinite()) {
		e.why = "degenerate movements";
		return e;
	}
	Eigen::Vector4d x = (A * cs.cwiseInverse().asDiagonal()).colPivHouseholderQr().solve(b);
	x = x.cwiseQuotient(cs);
	if (!x.allFinite() || !(x[3] > 0)) {
		e.why = "no positive scale";
		return e;
	}
	e.X.t = x.head<3>();
	e.scale = x[3];
	e.ok = true;
	return e;
}

} // namespace he

// joint_init.cc: helpers of the joint pipeline: the coarse time offset (the
// pipeline's own angular-speed correlation, timeoffset.cc), relative
// movements, a linear initialiser.
#include "joint.hh"
#include "joint_private.hh"
#include "pipeline.hh"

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

constexpr int kMovementTries = 50; // random draws per wanted movement

} // namespace

int joint_offset_by_correlation(const std::vector<he_pose> &hand, const std::vector<he_pose> &eye,
                                double centre, double range, double *ret_offset)
{
	if (hand.size() < 2 || eye.size() < 3 || !(range >= 0)) {
		return -ENODATA;
	}
	OffsetOptions oo;
	oo.centre = centre;
	oo.range = range;
	OffsetResult r = estimate_offset(hand, eye, oo);
	if (!r.ok) {
		return -ENODATA;
	}
	*ret_offset = r.d;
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

// joint_private.hh: internals shared by joint.cc, joint_hand.cc and
// joint_init.cc (not part of the solver's interface).
#ifndef HE_JOINT_PRIVATE_HH
#define HE_JOINT_PRIVATE_HH

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <vector>

#include "handeye.h"
#include "methods.hh"

namespace he
{
namespace jointp
{

// Rotation vector <-> matrix (SO(3) exponential and logarithm).
Eigen::Matrix3d so3_exp(const Eigen::Vector3d &w);
Eigen::Vector3d so3_log(const Eigen::Matrix3d &R);
// Closest rotation (polar factor) of a 3x3 matrix, det +1.
Eigen::Matrix3d project_rotation(const Eigen::Matrix3d &M);

Rigid pose_to_rigid(const he_pose &p);

// The hand stream around one instant tau0, as a local quadratic model in
// delta = tau - tau0: rotation R0 exp(w0 + w1 delta + w2 delta^2), position
// p0 + p1 delta + p2 delta^2, fitted by least squares to the samples within
// the smoothing window (or through the 3 nearest samples).
struct HandLocal {
	double tau0 = 0;
	Eigen::Matrix3d R0 = Eigen::Matrix3d::Identity();
	Eigen::Vector3d w[3], p[3];
	double t_lo = 0, t_hi = 0; // time span of the samples used
	double reach = 0;          // |delta| up to which the model is trusted
	double lev0 = 0;           // leverage at delta = 0: var(fit) / var(sample)
	Eigen::Vector3d rss_w = Eigen::Vector3d::Zero(); // residual sums of squares
	Eigen::Vector3d rss_p = Eigen::Vector3d::Zero(); // of the fit, per component
	int dof = 0;                                     // samples - 3
};

// Fits the model at tau from hand (increasing stamps). half_s = 0: the 3
// nearest samples; else every sample within [tau - half_s, tau + half_s]
// (at least 3). Returns false when tau is outside the stream, or when two
// samples used are more than max_gap_s apart.
bool hand_local(const std::vector<he_pose> &hand, double tau, double half_s, double max_gap_s,
                HandLocal *ret);

// Evaluates the model at tau0 + delta.
Rigid hand_eval(const HandLocal &h, double delta);

// Linear + SLERP interpolation at t; false outside or across a gap.
bool hand_interp(const std::vector<he_pose> &hand, double t, double max_gap_s, Rigid *ret);

// One eye pose's residual for the joint fit. Parameter blocks (in order):
// phiX (3), tX (3, metres), phiS (3), tS (3), u (1), dd (1), meaning
// R_X = RX0 exp(phiX), R_S = RS0 exp(phiS), k = exp(u) eye units per metre,
// hand at delta = d0 + dd of h. Residual (6) = W [log(RE^T R_S R_H R_X);
// RE^T (k R_S (R_H t_X + p_H) + t_S - t_E)].
struct PoseData {
	Eigen::Matrix3d RET, RX0, RS0;
	Eigen::Vector3d tE;
	HandLocal h;
	Eigen::Matrix<double, 6, 6> W;
	double d0;
};

using Jac6x14 = Eigen::Matrix<double, 6, 14, Eigen::RowMajor>;

// Residual and (J != NULL) its Jacobian, analytic (SO(3) right Jacobians).
void pose_eval(const PoseData &pd, const double *const *x, double *res, Jac6x14 *J);
// The same by Ceres' automatic differentiation (the tests' reference).
void pose_eval_autodiff(const PoseData &pd, const double *const *x, double *res, Jac6x14 *J);

} // namespace jointp
} // namespace he

#endif

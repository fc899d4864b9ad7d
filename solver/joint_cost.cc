// joint_cost.cc: the joint fit's residual of one eye pose, with its analytic
// Jacobian (SO(3) right Jacobians) and an automatic-differentiation twin
// that the tests compare it with.
#include "joint_private.hh"

#include <ceres/autodiff_cost_function.h>
#include <ceres/jet.h>
#include <ceres/rotation.h>

#include <cmath>

namespace he
{
namespace jointp
{

namespace
{

using M3 = Eigen::Matrix3d;
using V3 = Eigen::Vector3d;

constexpr double kSmallAngle = 1e-5; // rad: below, series of the Jacobians

M3 hat(const V3 &v)
{
	M3 m;
	m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
	return m;
}

// exp(phi + delta) = exp(phi) exp(Jr(phi) delta) to first order.
M3 right_jacobian(const V3 &phi)
{
	double th = phi.norm();
	M3 K = hat(phi);
	if (th < kSmallAngle) {
		return M3::Identity() - 0.5 * K + K * K / 6;
	}
	return M3::Identity() - (1 - std::cos(th)) / (th * th) * K +
	       (th - std::sin(th)) / (th * th * th) * K * K;
}

// log(exp(phi) exp(delta)) = phi + Jr^-1(phi) delta to first order.
M3 right_jacobian_inv(const V3 &phi)
{
	double th = phi.norm();
	M3 K = hat(phi);
	if (th < kSmallAngle) {
		return M3::Identity() + 0.5 * K + K * K / 12;
	}
	double c = 1 / (th * th) - (1 + std::cos(th)) / (2 * th * std::sin(th));
	return M3::Identity() + 0.5 * K + c * K * K;
}

// The templated residual (automatic differentiation).
struct AutoCost {
	const PoseData &pd;

	template <typename T>
	bool operator()(const T *phiX, const T *tX, const T *phiS, const T *tS, const T *u,
	                const T *dd, T *res) const
	{
		using TM3 = Eigen::Matrix<T, 3, 3>;
		using TV3 = Eigen::Matrix<T, 3, 1>;
		const HandLocal &h = pd.h;
		TM3 dX, dS, dH;
		ceres::AngleAxisToRotationMatrix(phiX, ceres::ColumnMajorAdapter3x3(dX.data()));
		ceres::AngleAxisToRotationMatrix(phiS, ceres::ColumnMajorAdapter3x3(dS.data()));
		const T d = dd[0] + pd.d0;
		TV3 w = h.w[0].cast<T>() + h.w[1].cast<T>() * d + h.w[2].cast<T>() * (d * d);
		ceres::AngleAxisToRotationMatrix(w.data(), ceres::ColumnMajorAdapter3x3(dH.data()));
		TM3 RH = h.R0.cast<T>() * dH;
		TV3 pH = h.p[0].cast<T>() + h.p[1].cast<T>() * d + h.p[2].cast<T>() * (d * d);
		TM3 RS = pd.RS0.cast<T>() * dS;
		TM3 M = pd.RET.cast<T>() * RS * RH * pd.RX0.cast<T>() * dX;
		Eigen::Map<const TV3> tx(tX), ts(tS);
		TV3 tp = ceres::exp(u[0]) * (RS * (RH * tx + pH)) + ts;
		Eigen::Matrix<T, 6, 1> r;
		const T *Mp = M.data();
		ceres::RotationMatrixToAngleAxis(ceres::ColumnMajorAdapter3x3(Mp), r.data());
		r.template tail<3>() = pd.RET.cast<T>() * (tp - pd.tE.cast<T>());
		Eigen::Map<Eigen::Matrix<T, 6, 1>> out(res);
		out = pd.W.cast<T>() * r;
		return true;
	}
};

} // namespace

void pose_eval(const PoseData &pd, const double *const *x, double *res, Jac6x14 *J)
{
	const HandLocal &h = pd.h;
	V3 phiX(x[0]), tX(x[1]), phiS(x[2]), tS(x[3]);
	double k = std::exp(x[4][0]), d = x[5][0] + pd.d0;
	M3 RX = pd.RX0 * so3_exp(phiX), RS = pd.RS0 * so3_exp(phiS);
	V3 w = h.w[0] + d * h.w[1] + d * d * h.w[2], wd = h.w[1] + 2 * d * h.w[2];
	M3 RH = h.R0 * so3_exp(w);
	V3 pH = h.p[0] + d * h.p[1] + d * d * h.p[2], pHd = h.p[1] + 2 * d * h.p[2];
	V3 v = RH * tX + pH;
	V3 rho = so3_log(pd.RET * RS * RH * RX);
	Eigen::Matrix<double, 6, 1> r;
	r << rho, pd.RET * (k * (RS * v) + tS - pd.tE);
	Eigen::Map<Eigen::Matrix<double, 6, 1>> out(res);
	out = pd.W * r;
	if (!J) {
		return;
	}
	Jac6x14 G = Jac6x14::Zero();
	M3 Ji = right_jacobian_inv(rho), JrS = right_jacobian(phiS), JrH = right_jacobian(w);
	M3 ERS = pd.RET * RS;
	G.block<3, 3>(0, 0) = Ji * right_jacobian(phiX);
	G.block<3, 3>(3, 3) = k * ERS * RH;
	G.block<3, 3>(0, 6) = Ji * (RH * RX).transpose() * JrS;
	G.block<3, 3>(3, 6) = -k * ERS * hat(v) * JrS;
	G.block<3, 3>(3, 9) = pd.RET;
	G.block<3, 1>(3, 12) = k * ERS * v;
	V3 eta = JrH * wd;
	G.block<3, 1>(0, 13) = Ji * RX.transpose() * eta;
	G.block<3, 1>(3, 13) = k * ERS * (-RH * hat(tX) * eta + pHd);
	*J = pd.W * G;
}

void pose_eval_autodiff(const PoseData &pd, const double *const *x, double *res, Jac6x14 *J)
{
	AutoCost c{pd};
	ceres::AutoDiffCostFunction<AutoCost, 6, 3, 3, 3, 3, 1, 1> f(new AutoCost(c));
	double b[6][18];
	double *jb[6] = {b[0], b[1], b[2], b[3], b[4], b[5]};
	f.Evaluate(x, res, J ? jb : nullptr);
	if (!J) {
		return;
	}
	static const int off[7] = {0, 3, 6, 9, 12, 13, 14};
	for (int k = 0; k < 6; k++) {
		int w = off[k + 1] - off[k];
		for (int i = 0; i < 6; i++) {
			for (int j = 0; j < w; j++) {
				(*J)(i, off[k] + j) = b[k][i * w + j];
			}
		}
	}
}

} // namespace jointp
} // namespace he

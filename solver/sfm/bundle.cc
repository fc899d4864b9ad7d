// bundle.cc: bundle adjustment in Ceres with a Huber loss (see sfm.hh).
#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <cmath>

#include "sfm/sfm.hh"

namespace he
{
namespace sfm
{

namespace
{

const double FUNCTION_TOL = 1e-6; // relative cost decrease to stop at
const double PARAM_TOL = 1e-8;

// Known intrinsics: observations are undistorted and normalised; the
// residual is scaled back to pixels by fx, fy.
struct KnownResidual {
	KnownResidual(const double *n, double fx, double fy) : nx(n[0]), ny(n[1]), fx(fx), fy(fy)
	{
	}
	template <typename T> bool operator()(const T *aa, const T *t, const T *X, T *res) const
	{
		T p[3];
		ceres::AngleAxisRotatePoint(aa, X, p);
		p[0] += t[0];
		p[1] += t[1];
		p[2] += t[2];
		res[0] = T(fx) * (p[0] / p[2] - T(nx));
		res[1] = T(fy) * (p[1] / p[2] - T(ny));
		return true;
	}
	double nx, ny, fx, fy;
};

// Estimated intrinsics [f, k1, k2]: pixels relative to the image centre,
// u = f (1 + k1 r^2 + k2 r^4) x.
struct EstResidual {
	explicit EstResidual(const double *px) : u(px[0]), v(px[1])
	{
	}
	template <typename T>
	bool operator()(const T *aa, const T *t, const T *X, const T *k, T *res) const
	{
		T p[3];
		ceres::AngleAxisRotatePoint(aa, X, p);
		p[0] += t[0];
		p[1] += t[1];
		p[2] += t[2];
		T x = p[0] / p[2], y = p[1] / p[2];
		T r2 = x * x + y * y;
		T s = k[0] * (T(1) + k[1] * r2 + k[2] * r2 * r2);
		res[0] = s * x - T(u);
		res[1] = s * y - T(v);
		return true;
	}
	double u, v;
};

ceres::LinearSolverType pick_solver(size_t n_cams)
{
	// Dense Schur complement up to this many cameras: the reduced camera system
	// is then at most 900 x 900 (a dense Cholesky of ~30 ms), which beats the
	// sparse one on the 60-100 keyframes of a 200-300 frame session (rounds of
	// loop closure: 210 -> 150 ms an adjustment on trocar-s5, same solution).
	const size_t DENSE_MAX_CAMS = 150;
	return n_cams <= DENSE_MAX_CAMS ? ceres::DENSE_SCHUR : ceres::SPARSE_SCHUR;
}

} // namespace

double reproj_px(const Cam &c, const Eigen::Vector3d &X, const BAObs &o, const Intrinsics &in)
{
	double r[2];
	if (in.known) {
		KnownResidual f(o.n, in.cam.fx, in.cam.fy);
		f(c.aa, c.t, X.data(), r);
	} else {
		double k[3] = {in.f, in.k1, in.k2};
		EstResidual f(o.px);
		f(c.aa, c.t, X.data(), k, r);
	}
	double p[3];
	ceres::AngleAxisRotatePoint(c.aa, X.data(), p);
	if (p[2] + c.t[2] <= 0) {
		return INFINITY;
	}
	return std::sqrt(r[0] * r[0] + r[1] * r[1]);
}

// Builds the problem from p.obs (cameras not cam_used are skipped; points
// appear only through observations), solves, and reports the RMS error.
BAStats bundle_adjust(BAProblem &p)
{
	BAStats st;
	std::vector<Cam> &cams = *p.cams;
	std::vector<Eigen::Vector3d> &pts = *p.points;
	Intrinsics &in = *p.intr;
	double k[3] = {in.f, in.k1, in.k2};
	ceres::Problem prob;
	std::vector<char> cam_added(cams.size(), 0);
	size_t n_cams = 0, n_res = 0;
	for (const BAObs &o : p.obs) {
		if (!p.cam_used[o.cam]) {
			continue;
		}
		Cam &c = cams[o.cam];
		double *X = pts[o.point].data();
		ceres::LossFunction *loss = new ceres::HuberLoss(p.huber_px);
		if (in.known) {
			auto *cost = new ceres::AutoDiffCostFunction<KnownResidual, 2, 3, 3, 3>(
			    new KnownResidual(o.n, in.cam.fx, in.cam.fy));
			prob.AddResidualBlock(cost, loss, c.aa, c.t, X);
		} else {
			auto *cost = new ceres::AutoDiffCostFunction<EstResidual, 2, 3, 3, 3, 3>(
			    new EstResidual(o.px));
			prob.AddResidualBlock(cost, loss, c.aa, c.t, X, k);
		}
		n_res++;
		if (!cam_added[o.cam]) {
			cam_added[o.cam] = 1;
			n_cams++;
			if (p.cam_fixed[o.cam] || o.cam == p.gauge_cam) {
				prob.SetParameterBlockConstant(c.aa);
				prob.SetParameterBlockConstant(c.t);
			}
		}
	}
	if (n_res == 0) {
		return st;
	}
	if (!in.known && !p.refine_intrinsics) {
		prob.SetParameterBlockConstant(k);
	}
	ceres::Solver::Options so;
	so.linear_solver_type = pick_solver(n_cams);
	so.max_num_iterations = p.max_iterations;
	so.num_threads = p.threads;
	so.function_tolerance = FUNCTION_TOL;
	so.parameter_tolerance = PARAM_TOL;
	ceres::Solver::Summary sum;
	ceres::Solve(so, &prob, &sum);
	if (!in.known) {
		in.f = k[0];
		in.k1 = k[1];
		in.k2 = k[2];
		in.cam.fx = in.cam.fy = in.f;
		in.cam.dist[0] = in.k1;
		in.cam.dist[1] = in.k2;
	}
	double ss = 0;
	size_t n = 0;
	for (const BAObs &o : p.obs) {
		if (!p.cam_used[o.cam]) {
			continue;
		}
		double e = reproj_px(cams[o.cam], pts[o.point], o, in);
		if (std::isfinite(e)) {
			ss += e * e;
			n++;
		}
	}
	st.rms_px = n ? std::sqrt(ss / n) : 0;
	st.iterations = (int)sum.iterations.size();
	st.ok = sum.IsSolutionUsable();
	return st;
}

} // namespace sfm
} // namespace he

// geometry.cc: camera model, triangulation, two-view start and resection.
//
// GCC 12 reports a false "may be used uninitialized" inside Eigen's
// eigen-solver products (GCC bug 105651 family); Eigen's own code, not ours.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <algorithm>
#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

#include "sfm/sfm.hh"

namespace he
{
namespace sfm
{

namespace
{

const int UNDISTORT_ITERS = 20; // fixed-point inversion of the radial model
const double RANSAC_CONFIDENCE = 0.999;
const int PNP_RANSAC_ITERS = 200;
const double MIN_DEPTH = 1e-6;         // in front of the camera
const double MAX_COND_DEPTH = 1e4;     // points further than this x baseline are unstable
const double RESECT_HUBER_SCALE = 1.0; // in units of the inlier threshold
const int RESECT_MAX_ITERS = 20;
const double RESECT_MIN_INLIER_FRAC = 0.6; // neighbour start accepted above this
const size_t MIN_REFINE_POINTS = 6;        // a pose refinement needs more than 3 points

} // namespace

// ------------------------------------------------------------ intrinsics

void Intrinsics::normalize(const std::vector<cv::Point2f> &px, std::vector<cv::Point2d> &out) const
{
	out.resize(px.size());
	if (px.empty()) {
		return;
	}
	if (known) {
		cv::Matx33d K(cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
		std::vector<double> d(cam.dist, cam.dist + cam.n_dist);
		std::vector<cv::Point2f> u;
		cv::undistortPoints(px, u, K, d, cv::noArray(), cv::noArray(),
		                    cv::TermCriteria(cv::TermCriteria::COUNT, UNDISTORT_ITERS, 0));
		for (size_t i = 0; i < u.size(); i++) {
			out[i] = cv::Point2d(u[i].x, u[i].y);
		}
		return;
	}
	for (size_t i = 0; i < px.size(); i++) {
		double xd = (px[i].x - cx) / f, yd = (px[i].y - cy) / f;
		double x = xd, y = yd;
		for (int it = 0; it < UNDISTORT_ITERS; it++) {
			double r2 = x * x + y * y;
			double s = 1 + k1 * r2 + k2 * r2 * r2;
			x = xd / s;
			y = yd / s;
		}
		out[i] = cv::Point2d(x, y);
	}
}

double Intrinsics::focal() const
{
	return known ? 0.5 * (cam.fx + cam.fy) : f;
}

Intrinsics intrinsics_estimated(int width, int height, double f)
{
	Intrinsics in;
	in.known = false;
	in.f = f;
	in.cx = 0.5 * (width - 1);
	in.cy = 0.5 * (height - 1);
	in.cam.width = width;
	in.cam.height = height;
	in.cam.fx = in.cam.fy = f;
	in.cam.cx = in.cx;
	in.cam.cy = in.cy;
	in.cam.n_dist = 4;
	return in;
}

Intrinsics intrinsics_known(const he_camera &cam)
{
	Intrinsics in;
	in.known = true;
	in.cam = cam;
	in.f = 0.5 * (cam.fx + cam.fy);
	in.cx = cam.cx;
	in.cy = cam.cy;
	return in;
}

// ------------------------------------------------------------ cameras

Eigen::Matrix3d cam_R(const Cam &c)
{
	Eigen::Matrix3d R;
	ceres::AngleAxisToRotationMatrix(c.aa, ceres::ColumnMajorAdapter3x3(R.data()));
	return R;
}

Eigen::Vector3d cam_center(const Cam &c)
{
	return -cam_R(c).transpose() * Eigen::Vector3d(c.t[0], c.t[1], c.t[2]);
}

Cam cam_from_Rt(const Eigen::Matrix3d &R, const Eigen::Vector3d &t)
{
	Cam c;
	ceres::RotationMatrixToAngleAxis(ceres::ColumnMajorAdapter3x3(R.data()), c.aa);
	for (int k = 0; k < 3; k++) {
		c.t[k] = t[k];
	}
	return c;
}

bool project(const Cam &c, const Eigen::Vector3d &X, Eigen::Vector2d &ret)
{
	double p[3];
	ceres::AngleAxisRotatePoint(c.aa, X.data(), p);
	p[0] += c.t[0];
	p[1] += c.t[1];
	p[2] += c.t[2];
	if (p[2] < MIN_DEPTH) {
		return false;
	}
	ret = Eigen::Vector2d(p[0] / p[2], p[1] / p[2]);
	return true;
}

double ray_angle(const Cam &a, const Cam &b, const Eigen::Vector3d &X)
{
	Eigen::Vector3d ra = X - cam_center(a), rb = X - cam_center(b);
	double c = ra.dot(rb) / (ra.norm() * rb.norm() + 1e-300);
	return std::acos(std::max(-1.0, std::min(1.0, c)));
}

// DLT from every view (rows x P3 - P1, y P3 - P2), smallest singular vector
// (eigenvector of A^T A);
// refused if the point is at infinity or behind any camera.
bool triangulate(const std::vector<Cam> &cams, const std::vector<Eigen::Vector2d> &obs,
                 Eigen::Vector3d &ret_X)
{
	size_t n = cams.size();
	if (n < 2 || obs.size() != n) {
		return false;
	}
	Eigen::Matrix4d AtA = Eigen::Matrix4d::Zero();
	for (size_t i = 0; i < n; i++) {
		Eigen::Matrix<double, 3, 4> P;
		P.leftCols<3>() = cam_R(cams[i]);
		P.col(3) = Eigen::Vector3d(cams[i].t[0], cams[i].t[1], cams[i].t[2]);
		Eigen::Matrix<double, 1, 4> r0 = obs[i].x() * P.row(2) - P.row(0);
		Eigen::Matrix<double, 1, 4> r1 = obs[i].y() * P.row(2) - P.row(1);
		AtA += r0.transpose() * r0 + r1.transpose() * r1;
	}
	Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> es(AtA);
	Eigen::Vector4d h = es.eigenvectors().col(0);
	if (std::fabs(h[3]) < 1e-12) {
		return false;
	}
	Eigen::Vector3d X = h.head<3>() / h[3];
	double base = (cam_center(cams.front()) - cam_center(cams.back())).norm();
	for (size_t i = 0; i < n; i++) {
		Eigen::Vector2d p;
		if (!project(cams[i], X, p)) {
			return false;
		}
		if ((X - cam_center(cams[i])).norm() > MAX_COND_DEPTH * base) {
			return false;
		}
	}
	ret_X = X;
	return true;
}

// ------------------------------------------------------------ two views

// Bundle adjustment of the RANSAC inliers (first camera fixed, residuals in
// normalised units), then the baseline rescaled to unit length.
static void refine_two_view(const std::vector<Eigen::Vector2d> &a,
                            const std::vector<Eigen::Vector2d> &b, const cv::Mat &inl,
                            double thresh_n, Cam &cb)
{
	std::vector<Cam> cams = {Cam(), cb};
	std::vector<Eigen::Vector3d> pts;
	he_camera unit{};
	unit.fx = unit.fy = 1;
	Intrinsics in = intrinsics_known(unit);
	BAProblem p;
	for (size_t i = 0; i < a.size(); i++) {
		Eigen::Vector3d X;
		if (!inl.at<uchar>((int)i) || !triangulate(cams, {a[i], b[i]}, X)) {
			continue;
		}
		pts.push_back(X);
		for (int k = 0; k < 2; k++) {
			const Eigen::Vector2d &q = k ? b[i] : a[i];
			BAObs o{k, (int)pts.size() - 1, {q.x(), q.y()}, {0, 0}};
			p.obs.push_back(o);
		}
	}
	p.cams = &cams;
	p.points = &pts;
	p.intr = &in;
	p.cam_used = {1, 1};
	p.cam_fixed = {1, 0};
	p.huber_px = thresh_n;
	p.threads = 1;
	if (bundle_adjust(p).ok) {
		Eigen::Vector3d t(cams[1].t[0], cams[1].t[1], cams[1].t[2]);
		t.normalize();
		cb = cams[1];
		for (int k = 0; k < 3; k++) {
			cb.t[k] = t[k];
		}
	}
}

TwoView two_view(const std::vector<Eigen::Vector2d> &a, const std::vector<Eigen::Vector2d> &b,
                 double thresh_n, double min_angle_deg, unsigned seed)
{
	TwoView r;
	const size_t MIN_POINTS = 8;
	if (a.size() < MIN_POINTS || a.size() != b.size()) {
		r.why = "too few correspondences";
		return r;
	}
	std::vector<cv::Point2d> pa(a.size()), pb(b.size());
	for (size_t i = 0; i < a.size(); i++) {
		pa[i] = cv::Point2d(a[i].x(), a[i].y());
		pb[i] = cv::Point2d(b[i].x(), b[i].y());
	}
	cv::setRNGSeed((int)seed);
	cv::Mat inl;
	cv::Mat E = cv::findEssentialMat(pa, pb, 1.0, cv::Point2d(0, 0), cv::RANSAC,
	                                 RANSAC_CONFIDENCE, thresh_n, inl);
	if (E.rows != 3 || E.cols != 3) {
		r.why = "no essential matrix";
		return r;
	}
	cv::Mat R, t;
	cv::recoverPose(E, pa, pb, R, t, 1.0, cv::Point2d(0, 0), inl);
	Eigen::Matrix3d Re;
	Eigen::Vector3d te;
	cv::cv2eigen(R, Re);
	cv::cv2eigen(t, te);
	Cam c0;
	r.b = cam_from_Rt(Re, te);
	refine_two_view(a, b, inl, thresh_n, r.b);
	std::vector<Cam> two = {c0, r.b};
	std::vector<double> angles;
	for (size_t i = 0; i < a.size(); i++) {
		if (!inl.at<uchar>((int)i)) {
			continue;
		}
		Eigen::Vector3d X;
		if (!triangulate(two, {a[i], b[i]}, X)) {
			continue;
		}
		Eigen::Vector2d q0, q1;
		project(c0, X, q0);
		project(r.b, X, q1);
		if ((q0 - a[i]).norm() > thresh_n || (q1 - b[i]).norm() > thresh_n) {
			continue;
		}
		r.inliers.push_back((int)i);
		r.X.push_back(X);
		angles.push_back(ray_angle(c0, r.b, X) * 180 / M_PI);
	}
	if (angles.size() < MIN_POINTS) {
		r.why = "too few points in front of both cameras";
		return r;
	}
	std::nth_element(angles.begin(), angles.begin() + angles.size() / 2, angles.end());
	r.median_angle_deg = angles[angles.size() / 2];
	if (r.median_angle_deg < min_angle_deg) {
		r.why = "too little parallax";
		return r;
	}
	r.ok = true;
	return r;
}

// ------------------------------------------------------------ resection

namespace
{

// Normalised reprojection residual of a fixed point for a free camera.
struct PoseResidual {
	PoseResidual(const Eigen::Vector3d &X, const Eigen::Vector2d &x) : X_(X), x_(x)
	{
	}
	template <typename T> bool operator()(const T *aa, const T *t, T *res) const
	{
		T Xw[3] = {T(X_[0]), T(X_[1]), T(X_[2])}, p[3];
		ceres::AngleAxisRotatePoint(aa, Xw, p);
		p[0] += t[0];
		p[1] += t[1];
		p[2] += t[2];
		res[0] = p[0] / p[2] - T(x_[0]);
		res[1] = p[1] / p[2] - T(x_[1]);
		return true;
	}
	Eigen::Vector3d X_;
	Eigen::Vector2d x_;
};

// Refines c on the given correspondences with a Huber loss.
void refine_pose(const std::vector<Eigen::Vector3d> &X, const std::vector<Eigen::Vector2d> &x,
                 double thresh_n, Cam &c)
{
	ceres::Problem prob;
	for (size_t i = 0; i < X.size(); i++) {
		auto *cost = new ceres::AutoDiffCostFunction<PoseResidual, 2, 3, 3>(
		    new PoseResidual(X[i], x[i]));
		prob.AddResidualBlock(cost, new ceres::HuberLoss(RESECT_HUBER_SCALE * thresh_n),
		                      c.aa, c.t);
	}
	ceres::Solver::Options so;
	so.linear_solver_type = ceres::DENSE_QR;
	so.max_num_iterations = RESECT_MAX_ITERS;
	so.num_threads = 1;
	ceres::Solver::Summary sum;
	ceres::Solve(so, &prob, &sum);
}

int count_inliers(const std::vector<Eigen::Vector3d> &X, const std::vector<Eigen::Vector2d> &x,
                  const Cam &c, double thresh_n)
{
	int n = 0;
	for (size_t i = 0; i < X.size(); i++) {
		Eigen::Vector2d p;
		if (project(c, X[i], p) && (p - x[i]).norm() < thresh_n) {
			n++;
		}
	}
	return n;
}

// Huber refinement on everything, then again on the inliers alone (so that
// gross outliers, which Huber only down-weights, leave no bias).
void refine_inliers(const std::vector<Eigen::Vector3d> &X, const std::vector<Eigen::Vector2d> &x,
                    double thresh_n, Cam &c)
{
	refine_pose(X, x, thresh_n, c);
	std::vector<Eigen::Vector3d> Xi;
	std::vector<Eigen::Vector2d> xi;
	for (size_t i = 0; i < X.size(); i++) {
		Eigen::Vector2d p;
		if (project(c, X[i], p) && (p - x[i]).norm() < thresh_n) {
			Xi.push_back(X[i]);
			xi.push_back(x[i]);
		}
	}
	if (Xi.size() >= MIN_REFINE_POINTS) {
		refine_pose(Xi, xi, thresh_n, c);
	}
}

// PnP-RANSAC (EPnP minimal sets) on normalised points: the fallback start.
bool pnp_start(const std::vector<Eigen::Vector3d> &X, const std::vector<Eigen::Vector2d> &x,
               double thresh_n, unsigned seed, Cam &ret)
{
	std::vector<cv::Point3d> o(X.size());
	std::vector<cv::Point2d> im(x.size());
	for (size_t i = 0; i < X.size(); i++) {
		o[i] = cv::Point3d(X[i].x(), X[i].y(), X[i].z());
		im[i] = cv::Point2d(x[i].x(), x[i].y());
	}
	cv::setRNGSeed((int)seed);
	cv::Mat rvec, tvec;
	bool ok = cv::solvePnPRansac(o, im, cv::Matx33d::eye(), cv::noArray(), rvec, tvec, false,
	                             PNP_RANSAC_ITERS, (float)thresh_n, RANSAC_CONFIDENCE,
	                             cv::noArray(), cv::SOLVEPNP_EPNP);
	if (!ok) {
		return false;
	}
	for (int k = 0; k < 3; k++) {
		ret.aa[k] = rvec.at<double>(k);
		ret.t[k] = tvec.at<double>(k);
	}
	return true;
}

} // namespace

Resect resect(const std::vector<Eigen::Vector3d> &X, const std::vector<Eigen::Vector2d> &x,
              const Cam &init, double thresh_n, int min_inliers, unsigned seed)
{
	Resect r;
	if ((int)X.size() < min_inliers) {
		r.why = "too few reconstructed points in view (" + std::to_string(X.size()) + ")";
		return r;
	}
	Cam c = init;
	refine_inliers(X, x, thresh_n, c);
	int n = count_inliers(X, x, c, thresh_n);
	if (n < RESECT_MIN_INLIER_FRAC * X.size() || n < min_inliers) {
		Cam p;
		if (pnp_start(X, x, thresh_n, seed, p)) {
			refine_inliers(X, x, thresh_n, p);
			int np = count_inliers(X, x, p, thresh_n);
			if (np > n) {
				c = p;
				n = np;
				r.used_pnp = true;
			}
		}
	}
	if (n < min_inliers) {
		r.why = "pose did not fit (" + std::to_string(n) + " of " +
		        std::to_string(X.size()) + " points consistent)";
		return r;
	}
	r.cam = c;
	r.inliers = n;
	r.ok = true;
	return r;
}

} // namespace sfm
} // namespace he

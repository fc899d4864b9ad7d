// check.cc: the camera's rotation between two frames from the images alone,
// with its covariance from the measurement's own residuals (handeye.h "live
// check"; docs/check.md has the derivation). Used by handeyed's live
// consistency check (daemon/check.c) from a low-priority thread.
#include <Eigen/Dense>
#include <chrono>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>
#include <string>
#include <vector>

#include "solver/capi.hh"
#include "solver/handeye.h"

namespace
{

constexpr double kGfttQuality = 0.01;
constexpr int kGfttBlock = 5;
constexpr int kKltWin = 21, kKltLevels = 3, kKltIters = 30;
constexpr double kKltEps = 0.01;
constexpr double kBorderPx = 4;
constexpr double kRansacConfidence = 0.999;
constexpr int kGnIters = 10;
constexpr double kGnStop = 1e-10;   // parameter step (rad) where Gauss-Newton stops
constexpr double kDiffStep = 1e-7;  // numerical Jacobian step (rad)
constexpr double kInlierSigmas = 3; // after the refinement: inliers within 3 sigma
constexpr int kParams = 5;          // rotation (3) + translation direction (2)
constexpr int kUndistortIters = 20;

using Vec5 = Eigen::Matrix<double, kParams, 1>;
using Mat5 = Eigen::Matrix<double, kParams, kParams>;

Eigen::Matrix3d skew(const Eigen::Vector3d &v)
{
	Eigen::Matrix3d m;
	m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
	return m;
}

Eigen::Matrix3d expmap(const Eigen::Vector3d &w)
{
	double a = w.norm();
	if (a < 1e-12) {
		return Eigen::Matrix3d::Identity() + skew(w);
	}
	return Eigen::AngleAxisd(a, w / a).toRotationMatrix();
}

// Two unit vectors orthogonal to t (and to each other).
void tangent_basis(const Eigen::Vector3d &t, Eigen::Vector3d *b1, Eigen::Vector3d *b2)
{
	Eigen::Vector3d any =
	    std::fabs(t.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
	*b1 = t.cross(any).normalized();
	*b2 = t.cross(*b1).normalized();
}

// The model at parameters p around (R0, t0): R = exp([p0..2]) R0, t the
// normalised t0 + p3 b1 + p4 b2.
struct Model {
	Eigen::Matrix3d R0;
	Eigen::Vector3d t0, b1, b2;
	Eigen::Matrix3d R(const Vec5 &p) const
	{
		return expmap(p.head<3>()) * R0;
	}
	Eigen::Vector3d t(const Vec5 &p) const
	{
		return (t0 + p(3) * b1 + p(4) * b2).normalized();
	}
};

// Sampson distance of one correspondence (normalised coordinates) under E.
double sampson(const Eigen::Matrix3d &E, const Eigen::Vector3d &xa, const Eigen::Vector3d &xb)
{
	Eigen::Vector3d ea = E * xa, eb = E.transpose() * xb;
	double den = ea.x() * ea.x() + ea.y() * ea.y() + eb.x() * eb.x() + eb.y() * eb.y();
	return xb.dot(ea) / std::sqrt(den > 1e-30 ? den : 1e-30);
}

} // namespace

struct he_check {
	he_camera cam;
	he_check_options opt;
	cv::Matx33d K;
	std::vector<double> dist;
	double f = 1; // mean focal length: normalised -> pixel distances
	std::string err;
	// scratch, kept between calls (no allocation in steady state once grown)
	std::vector<cv::Mat> pyr_a, pyr_b;
	std::vector<cv::Point2f> pa, pb, pback;
	std::vector<uchar> st1, st2;
	std::vector<float> e1, e2;
};

namespace
{

int fail(he_check *c, int rc, const std::string &why)
{
	c->err = why;
	return rc;
}

// Pixels -> undistorted normalised homogeneous points.
void normalise(const he_check *c, const std::vector<cv::Point2f> &px,
               std::vector<Eigen::Vector3d> &out)
{
	std::vector<cv::Point2f> u;
	cv::undistortPoints(px, u, c->K, c->dist, cv::noArray(), cv::noArray(),
	                    cv::TermCriteria(cv::TermCriteria::COUNT, kUndistortIters, 0));
	out.resize(u.size());
	for (size_t i = 0; i < u.size(); i++) {
		out[i] = Eigen::Vector3d(u[i].x, u[i].y, 1);
	}
}

// Where the prior rotation puts the corners pa in frame b (the KLT start).
void predict_flow(const he_check *c, const std::vector<cv::Point2f> &pa, const double *R_prior,
                  std::vector<cv::Point2f> &pb)
{
	if (!R_prior) {
		pb = pa;
		return;
	}
	Eigen::Matrix3d R;
	R << R_prior[0], R_prior[1], R_prior[2], R_prior[3], R_prior[4], R_prior[5], R_prior[6],
	    R_prior[7], R_prior[8];
	std::vector<Eigen::Vector3d> xa;
	normalise(c, pa, xa);
	std::vector<cv::Point3d> rays;
	std::vector<size_t> idx;
	for (size_t i = 0; i < xa.size(); i++) {
		Eigen::Vector3d r = R * xa[i];
		if (r.z() > 1e-3) {
			rays.emplace_back(r.x(), r.y(), r.z());
			idx.push_back(i);
		}
	}
	pb = pa;
	if (rays.empty()) {
		return;
	}
	std::vector<cv::Point2d> proj;
	cv::projectPoints(rays, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), c->K, c->dist, proj);
	for (size_t k = 0; k < idx.size(); k++) {
		pb[idx[k]] = cv::Point2f((float)proj[k].x, (float)proj[k].y);
	}
}

// Corners of a tracked into b and back; the kept pairs (pixels) in ka, kb.
int track(he_check *c, const cv::Mat &a, const cv::Mat &b, const double *R_prior,
          std::vector<cv::Point2f> &ka, std::vector<cv::Point2f> &kb)
{
	cv::goodFeaturesToTrack(a, c->pa, c->opt.max_features, kGfttQuality, c->opt.min_distance_px,
	                        cv::noArray(), kGfttBlock);
	if ((int)c->pa.size() < c->opt.min_inliers) {
		return fail(c, -ENODATA,
		            "only " + std::to_string(c->pa.size()) + " corners in the first frame");
	}
	cv::Size win(kKltWin, kKltWin);
	cv::buildOpticalFlowPyramid(a, c->pyr_a, win, kKltLevels);
	cv::buildOpticalFlowPyramid(b, c->pyr_b, win, kKltLevels);
	predict_flow(c, c->pa, R_prior, c->pb);
	cv::TermCriteria tc(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, kKltIters, kKltEps);
	cv::calcOpticalFlowPyrLK(c->pyr_a, c->pyr_b, c->pa, c->pb, c->st1, c->e1, win, kKltLevels,
	                         tc, cv::OPTFLOW_USE_INITIAL_FLOW);
	c->pback = c->pa;
	cv::calcOpticalFlowPyrLK(c->pyr_b, c->pyr_a, c->pb, c->pback, c->st2, c->e2, win,
	                         kKltLevels, tc, cv::OPTFLOW_USE_INITIAL_FLOW);
	ka.clear();
	kb.clear();
	for (size_t i = 0; i < c->pa.size(); i++) {
		const cv::Point2f &q = c->pb[i];
		bool inside = q.x >= kBorderPx && q.y >= kBorderPx &&
		              q.x < b.cols - 1 - kBorderPx && q.y < b.rows - 1 - kBorderPx;
		if (c->st1[i] && c->st2[i] && inside &&
		    cv::norm(c->pback[i] - c->pa[i]) <= c->opt.fb_max_px) {
			ka.push_back(c->pa[i]);
			kb.push_back(q);
		}
	}
	if ((int)ka.size() < c->opt.min_inliers) {
		return fail(c, -ENODATA,
		            "only " + std::to_string(ka.size()) +
		                " corners tracked into the second frame");
	}
	return 0;
}

// The prior's residuals on the translation direction (whitened): 2 values.
Eigen::Vector2d prior_res(const Model &m, const Vec5 &p, const Eigen::Vector3d &tp, double sig)
{
	Eigen::Vector3d t = m.t(p);
	if (t.dot(tp) < 0) {
		t = -t; // an essential matrix has t up to sign
	}
	Eigen::Vector3d d = t - tp;
	return Eigen::Vector2d(d.dot(m.b1), d.dot(m.b2)) / sig;
}

// Gauss-Newton on the Sampson distances of the inliers (normalised units),
// weighted by 1 / sigma^2 (sigma re-estimated each iteration from the
// residuals, n - 5 degrees of freedom), plus the translation prior. Returns
// the final parameters, sigma and the information matrix.
void refine(const Model &m, const std::vector<Eigen::Vector3d> &xa,
            const std::vector<Eigen::Vector3d> &xb, const std::vector<int> &in,
            const Eigen::Vector3d *tp, double tsig, Vec5 *ret_p, double *ret_sigma, Mat5 *ret_info)
{
	Vec5 p = Vec5::Zero();
	double sigma = 0;
	Mat5 info = Mat5::Zero();
	size_t n = in.size();
	Eigen::MatrixXd J(n, kParams);
	Eigen::VectorXd r(n);
	for (int it = 0; it < kGnIters; it++) {
		Eigen::Matrix3d E = skew(m.t(p)) * m.R(p);
		for (size_t k = 0; k < n; k++) {
			r(k) = sampson(E, xa[in[k]], xb[in[k]]);
		}
		for (int j = 0; j < kParams; j++) {
			Vec5 q = p;
			q(j) += kDiffStep;
			Eigen::Matrix3d Eq = skew(m.t(q)) * m.R(q);
			for (size_t k = 0; k < n; k++) {
				J(k, j) = (sampson(Eq, xa[in[k]], xb[in[k]]) - r(k)) / kDiffStep;
			}
		}
		sigma = std::sqrt(r.squaredNorm() / (double)(n - kParams));
		double w = 1 / std::max(sigma * sigma, 1e-24);
		info = w * J.transpose() * J;
		Vec5 g = w * J.transpose() * r;
		if (tp) {
			Eigen::Vector2d pr = prior_res(m, p, *tp, tsig);
			Eigen::Matrix<double, 2, kParams> Jp;
			for (int j = 0; j < kParams; j++) {
				Vec5 q = p;
				q(j) += kDiffStep;
				Jp.col(j) = (prior_res(m, q, *tp, tsig) - pr) / kDiffStep;
			}
			info += Jp.transpose() * Jp;
			g += Jp.transpose() * pr;
		} else {
			// no prior: the translation's scale-free direction still has 2 dof;
			// keep the system regular where the data leave it free (pure rotation)
			info(3, 3) += 1e-12 * (1 + info.trace());
			info(4, 4) += 1e-12 * (1 + info.trace());
		}
		Vec5 step = info.ldlt().solve(-g);
		p += step;
		if (step.norm() < kGnStop) {
			break;
		}
	}
	*ret_p = p;
	*ret_sigma = sigma;
	*ret_info = info;
}

int measure(he_check *c, const he_image *a, const he_image *b, const double *R_prior,
            const double *t_prior, double t_sigma, he_check_measure *ret)
{
	auto t_start = std::chrono::steady_clock::now();
	if (!a || !b || !ret || !a->data || !b->data || a->width != c->cam.width ||
	    a->height != c->cam.height || b->width != a->width || b->height != a->height ||
	    a->stride < a->width || b->stride < b->width) {
		return fail(c, -EINVAL, "frames missing or not of the camera's size");
	}
	if (R_prior) {
		for (int i = 0; i < 9; i++) {
			if (!std::isfinite(R_prior[i])) {
				return fail(c, -EINVAL, "prior rotation not finite");
			}
		}
	}
	Eigen::Vector3d tp;
	bool use_tp = t_prior && t_sigma > 0 && std::isfinite(t_sigma);
	if (use_tp) {
		tp = Eigen::Vector3d(t_prior[0], t_prior[1], t_prior[2]);
		if (!tp.allFinite() || tp.norm() < 1e-12) {
			return fail(c, -EINVAL, "prior translation direction not finite or zero");
		}
		tp.normalize();
	}
	cv::Mat ma(a->height, a->width, CV_8UC1, (void *)a->data, (size_t)a->stride);
	cv::Mat mb(b->height, b->width, CV_8UC1, (void *)b->data, (size_t)b->stride);
	std::vector<cv::Point2f> ka, kb;
	int rc = track(c, ma, mb, R_prior, ka, kb);
	if (rc < 0) {
		return rc;
	}
	std::vector<Eigen::Vector3d> xa, xb;
	normalise(c, ka, xa);
	normalise(c, kb, xb);
	std::vector<cv::Point2d> na(xa.size()), nb(xb.size());
	for (size_t i = 0; i < xa.size(); i++) {
		na[i] = cv::Point2d(xa[i].x(), xa[i].y());
		nb[i] = cv::Point2d(xb[i].x(), xb[i].y());
	}
	cv::Mat mask;
	cv::Mat E = cv::findEssentialMat(na, nb, 1.0, cv::Point2d(0, 0), cv::RANSAC,
	                                 kRansacConfidence, c->opt.ransac_px / c->f, mask);
	if (E.rows != 3 || E.cols != 3) {
		return fail(c, -ENODATA, "no essential matrix fits the tracked corners");
	}
	cv::Mat Rcv, tcv;
	int good = cv::recoverPose(E, na, nb, Rcv, tcv, 1.0, cv::Point2d(0, 0), mask);
	if (good < c->opt.min_inliers) {
		return fail(c, -ENODATA,
		            "only " + std::to_string(good) +
		                " corners agree with one camera motion");
	}
	Model m;
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			m.R0(i, j) = Rcv.at<double>(i, j);
		}
		m.t0(i) = tcv.at<double>(i);
	}
	m.t0.normalize();
	if (use_tp && m.t0.dot(tp) < 0) {
		m.t0 = -m.t0;
	}
	tangent_basis(m.t0, &m.b1, &m.b2);
	std::vector<int> in;
	for (int i = 0; i < mask.rows; i++) {
		if (mask.at<uchar>(i)) {
			in.push_back(i);
		}
	}
	Vec5 p;
	double sigma = 0;
	Mat5 info;
	for (int pass = 0; pass < 2; pass++) {
		if ((int)in.size() < c->opt.min_inliers) {
			return fail(c, -ENODATA,
			            "only " + std::to_string(in.size()) +
			                " inliers after the refinement");
		}
		refine(m, xa, xb, in, use_tp ? &tp : nullptr, t_sigma, &p, &sigma, &info);
		m.R0 = m.R(p);
		m.t0 = m.t(p);
		tangent_basis(m.t0, &m.b1, &m.b2);
		if (pass == 0) { // inliers of the refined model, 3 sigma
			Eigen::Matrix3d Em = skew(m.t0) * m.R0;
			in.clear();
			for (size_t i = 0; i < xa.size(); i++) {
				if (std::fabs(sampson(Em, xa[i], xb[i])) <= kInlierSigmas * sigma) {
					in.push_back((int)i);
				}
			}
		}
	}
	Mat5 covp = info.inverse();
	Eigen::Matrix3d cov = covp.topLeftCorner<3, 3>();
	if (!cov.allFinite() || !m.R0.allFinite()) {
		return fail(c, -ENODATA, "the rotation is not determined by these frames");
	}
	// the rotation's covariance is about R = exp(w) R0 at the final R0 (p reset)
	he_check_measure out{};
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			out.R_ba[i][j] = m.R0(i, j);
			out.cov[i][j] = cov(i, j);
		}
		out.t_ba[i] = m.t0(i);
		out.t_basis[0][i] = m.b1(i);
		out.t_basis[1][i] = m.b2(i);
	}
	for (int i = 0; i < kParams; i++) {
		for (int j = 0; j < kParams; j++) {
			out.cov5[i][j] = covp(i, j);
		}
	}
	out.features = (int)ka.size();
	out.inliers = (int)in.size();
	Eigen::Matrix3d Ef = skew(m.t0) * m.R0;
	double ss = 0;
	for (int k : in) {
		double s = sampson(Ef, xa[k], xb[k]);
		ss += s * s;
	}
	out.rms_px = std::sqrt(ss / (double)in.size()) * c->f;
	out.sigma_px = sigma * c->f;
	out.elapsed_ms =
	    std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_start)
	        .count();
	*ret = out;
	c->err.clear();
	return 0;
}

} // namespace

extern "C" void he_check_options_init(he_check_options *o)
{
	if (!o) {
		return;
	}
	o->max_features = 200;
	o->min_distance_px = 24;
	o->min_inliers = 30;
	o->ransac_px = 1.0;
	o->fb_max_px = 0.5;
}

extern "C" he_check *he_check_new(const he_camera *cam, const he_check_options *o)
{
	if (!cam || cam->width < 32 || cam->height < 32 || !(cam->fx > 0) || !(cam->fy > 0) ||
	    !std::isfinite(cam->cx) || !std::isfinite(cam->cy) || cam->n_dist < 0 ||
	    cam->n_dist > 8) {
		return nullptr;
	}
	he_check_options def;
	he_check_options_init(&def);
	const he_check_options &op = o ? *o : def;
	if (op.max_features < 8 || op.max_features > 5000 || op.min_inliers < 8 ||
	    !(op.min_distance_px > 0) || !(op.ransac_px > 0) || !(op.fb_max_px > 0)) {
		return nullptr;
	}
	try {
		he_check *c = new he_check;
		c->cam = *cam;
		c->opt = op;
		c->K = cv::Matx33d(cam->fx, 0, cam->cx, 0, cam->fy, cam->cy, 0, 0, 1);
		c->dist.assign(cam->dist, cam->dist + cam->n_dist);
		c->f = 0.5 * (cam->fx + cam->fy);
		return c;
	} catch (...) {
		return nullptr;
	}
}

extern "C" void he_check_free(he_check *c)
{
	delete c;
}

extern "C" const char *he_check_errmsg(const he_check *c)
{
	return c ? c->err.c_str() : "no checker";
}

extern "C" int he_check_rotation(he_check *c, const he_image *a, const he_image *b,
                                 const double *R_prior, const double *t_prior, double t_sigma_rad,
                                 he_check_measure *ret)
{
	if (!c) {
		return -EINVAL;
	}
	return he::capi_guard(c->err, "check",
	                      [&] { return measure(c, a, b, R_prior, t_prior, t_sigma_rad, ret); });
}

// rshutter.cc: rolling-shutter readout estimated from the reconstruction and
// the observations corrected for it (see sfm.hh).
//
// A CMOS camera exposes its rows one after the other: row y is taken
// readout * (y - rows/2) / rows after the frame's middle row. While the camera
// turns at w (camera frame, rad/s), a point seen in row y was seen from the
// orientation R(t) Exp(w dt); a global-shutter model reads that as a
// distortion of the image that changes with the motion, and on fast hand-held
// footage (2-6 degrees between frames) the reconstruction's rotations drift
// by degrees. The model here: the camera centre does not move during the
// readout (92 mm/s over 20 ms is 2 mm, against a scene a metre away), the
// angular velocity is constant over one frame.
#include <algorithm>
#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <cmath>
#include <cstdio>

#include "sfm/sfm.hh"

namespace he
{
namespace sfm
{

namespace
{

const double MAX_RATE_GAP_S = 0.25;    // neighbours farther apart give no angular velocity
const int READOUT_MAX_FRAMES = 60;     // frames per segment in the readout adjustment
const int READOUT_MIN_FRAMES = 10;     // a segment shorter than this is not used
const int READOUT_BA_ITERS = 25;       // from a converged start
const int MIN_POINT_VIEWS = 3;         // in the subset: a point fixed by its views
const double HUBER_GATES = 3.0;        // robust loss scale, in noise sigmas
const double RAYLEIGH_MEDIAN = 1.1774; // median of |e| / sigma for a 2-D normal e
const double SIGMA_MIN_PX = 0.1;
// The readout is applied when its cost drop is significant (chi-square, 1 dof,
// 99.9 %: 10.83) and it moves observations by a visible amount (a correction of
// less than a tenth of the observation noise changes no pose).
const double CHI2_1DOF_999 = 10.83;
const double MIN_SHIFT_SIGMAS = 0.1;
// The readout is at most a frame interval (a longer one would overlap the next
// frame's exposure); estimates beyond it are a misfit, not a shutter.
const double MAX_READOUT_FRAMES = 1.0;

// Normalised reprojection residual (scaled to pixels by f) of a point seen in
// a row dt_unit * readout after the frame's middle row, the camera turning at w.
struct RsResidual {
	RsResidual(const Eigen::Vector2d &n, const Eigen::Vector3d &w, double row, double f)
	    : n_(n), w_(w), row_(row), f_(f)
	{
	}
	template <typename T>
	bool operator()(const T *aa, const T *t, const T *X, const T *readout, T *res) const
	{
		T p[3], q[3];
		ceres::AngleAxisRotatePoint(aa, X, p);
		p[0] += t[0];
		p[1] += t[1];
		p[2] += t[2];
		T dt = readout[0] * T(row_);
		T r[3] = {-T(w_[0]) * dt, -T(w_[1]) * dt, -T(w_[2]) * dt};
		ceres::AngleAxisRotatePoint(r, p, q);
		res[0] = T(f_) * (q[0] / q[2] - T(n_[0]));
		res[1] = T(f_) * (q[1] / q[2] - T(n_[1]));
		return true;
	}
	Eigen::Vector2d n_;
	Eigen::Vector3d w_;
	double row_, f_;
};

Eigen::Matrix3d rot_wc(const Cam &c)
{
	return cam_R(c).transpose();
}

Eigen::Vector3d log_R(const Eigen::Matrix3d &R)
{
	Eigen::AngleAxisd a(R);
	return a.angle() * a.axis();
}

// Per frame: the angular velocity (camera frame) from the registered
// neighbours within one reconstruction.
void rates_of(const TrackSet &ts, const Recon &p, std::vector<Eigen::Vector3d> &w,
              std::vector<char> &have)
{
	int nf = std::min(p.cams.size(), ts.stamps.size());
	std::vector<int> reg;
	for (int i = 0; i < nf; i++) {
		if (i < (int)p.registered.size() && p.registered[i]) {
			reg.push_back(i);
		}
	}
	for (size_t k = 0; k < reg.size(); k++) {
		int i = reg[k];
		int a = k > 0 ? reg[k - 1] : i, b = k + 1 < reg.size() ? reg[k + 1] : i;
		double dt = ts.stamps[b] - ts.stamps[a];
		if (a == b || !(dt > 0) || dt > MAX_RATE_GAP_S) {
			continue;
		}
		Eigen::Matrix3d Ra = rot_wc(p.cams[a]), Rb = rot_wc(p.cams[b]),
		                Ri = rot_wc(p.cams[i]);
		w[i] = Ri.transpose() * Ra * log_R(Ra.transpose() * Rb) / dt;
		have[i] = 1;
	}
}

// One reconstruction's observations (an even subset of its registered
// frames) in the readout adjustment, its cameras and points free.
struct Part {
	std::vector<Cam> cams;
	std::vector<Eigen::Vector3d> points;
};

void add_part(const TrackSet &ts, const Recon &p, const std::vector<Eigen::Vector3d> &w,
              const std::vector<char> &have, double huber_px, double *readout, Part &pt,
              ceres::Problem &prob, int &ret_frames, int &ret_obs)
{
	pt.cams = p.cams;
	pt.points = p.points;
	std::vector<int> reg;
	for (size_t i = 0; i < p.registered.size() && i < ts.frame_tracks.size(); i++) {
		if (p.registered[i] && have[i]) {
			reg.push_back((int)i);
		}
	}
	if ((int)reg.size() < READOUT_MIN_FRAMES) {
		return;
	}
	int step = std::max<int>(1, (int)std::ceil(reg.size() / (double)READOUT_MAX_FRAMES));
	double f = p.intr.focal(), cy = p.intr.known ? p.intr.cam.cy : p.intr.cy;
	struct Ob {
		int frame, point;
		Eigen::Vector2d n;
		double row;
	};
	std::vector<Ob> obs;
	std::vector<int> views(p.points.size(), 0);
	for (size_t k = 0; k < reg.size(); k += step) {
		int i = reg[k];
		std::vector<cv::Point2f> px;
		std::vector<int> ids;
		for (int tr : ts.frame_tracks[i]) {
			if (tr < (int)p.track_point.size() && p.track_point[tr] >= 0) {
				px.push_back(ts.tracks[tr].px[i - ts.tracks[tr].first]);
				ids.push_back(p.track_point[tr]);
			}
		}
		std::vector<cv::Point2d> n;
		p.intr.normalize(px, n);
		for (size_t j = 0; j < ids.size(); j++) {
			obs.push_back({i, ids[j], Eigen::Vector2d(n[j].x, n[j].y),
			               (px[j].y - cy) / ts.height});
			views[ids[j]]++;
		}
	}
	// a point seen once in the subset is free along its ray (a singular block)
	std::vector<char> held(p.cams.size(), 0);
	bool gauge = false;
	for (const Ob &o : obs) {
		if (views[o.point] < MIN_POINT_VIEWS) {
			continue;
		}
		auto *cost = new ceres::AutoDiffCostFunction<RsResidual, 2, 3, 3, 3, 1>(
		    new RsResidual(o.n, w[o.frame], o.row, f));
		prob.AddResidualBlock(cost, new ceres::HuberLoss(huber_px), pt.cams[o.frame].aa,
		                      pt.cams[o.frame].t, pt.points[o.point].data(), readout);
		ret_obs++;
		if (!held[o.frame]) {
			held[o.frame] = 1;
			ret_frames++;
			if (!gauge) { // the gauge: one camera held per segment
				prob.SetParameterBlockConstant(pt.cams[o.frame].aa);
				prob.SetParameterBlockConstant(pt.cams[o.frame].t);
				gauge = true;
			}
		}
	}
}

double solve(ceres::Problem &prob, int threads)
{
	ceres::Solver::Options so;
	so.linear_solver_type = ceres::SPARSE_SCHUR;
	so.max_num_iterations = READOUT_BA_ITERS;
	so.num_threads = threads;
	ceres::Solver::Summary sum;
	ceres::Solve(so, &prob, &sum);
	return sum.final_cost;
}

} // namespace

double stamp_interval(const std::vector<double> &t)
{
	std::vector<double> d;
	for (size_t i = 1; i < t.size(); i++) {
		if (t[i] > t[i - 1]) {
			d.push_back(t[i] - t[i - 1]);
		}
	}
	if (d.empty()) {
		return 0;
	}
	std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
	return d[d.size() / 2];
}

std::vector<Eigen::Vector3d> frame_rates(const TrackSet &ts, const Recon &r)
{
	size_t nf = ts.frame_tracks.size();
	std::vector<Eigen::Vector3d> w(nf, Eigen::Vector3d::Zero());
	std::vector<char> have(nf, 0);
	if (r.parts.empty()) {
		rates_of(ts, r, w, have);
	}
	for (const Recon &p : r.parts) {
		rates_of(ts, p, w, have);
	}
	// frames no segment registered: the nearest rates on either side, by time
	std::vector<int> known;
	for (size_t i = 0; i < nf; i++) {
		if (have[i]) {
			known.push_back((int)i);
		}
	}
	for (size_t i = 0; i < nf && !known.empty(); i++) {
		if (have[i]) {
			continue;
		}
		auto it = std::lower_bound(known.begin(), known.end(), (int)i);
		int b = it == known.end() ? -1 : *it, a = it == known.begin() ? -1 : *(it - 1);
		double ta = a >= 0 ? ts.stamps[i] - ts.stamps[a] : INFINITY;
		double tb = b >= 0 ? ts.stamps[b] - ts.stamps[i] : INFINITY;
		if (ta <= MAX_RATE_GAP_S && tb <= MAX_RATE_GAP_S) {
			w[i] = (tb * w[a] + ta * w[b]) / (ta + tb);
		} else if (std::min(ta, tb) <= MAX_RATE_GAP_S) {
			w[i] = ta < tb ? w[a] : w[b];
		}
	}
	return w;
}

Readout estimate_readout(const TrackSet &ts, const Recon &r, const std::vector<Eigen::Vector3d> &w,
                         double sigma_px, int threads)
{
	Readout out;
	size_t nf = ts.frame_tracks.size();
	if (w.size() != nf || ts.height <= 0 || nf < 3) {
		out.why = "too few frames";
		return out;
	}
	std::vector<char> have(nf, 0);
	for (size_t i = 0; i < nf; i++) {
		have[i] = w[i].allFinite() && w[i].norm() > 0;
	}
	std::vector<const Recon *> parts;
	if (r.parts.empty()) {
		parts.push_back(&r);
	}
	for (const Recon &p : r.parts) {
		parts.push_back(&p);
	}
	double sigma = std::max(sigma_px, SIGMA_MIN_PX);
	double readout = 0;
	ceres::Problem prob;
	std::vector<Part> pts(parts.size());
	for (size_t k = 0; k < parts.size(); k++) {
		add_part(ts, *parts[k], w, have, HUBER_GATES * sigma, &readout, pts[k], prob,
		         out.frames, out.observations);
	}
	if (out.observations == 0) {
		out.why = "no segment long enough";
		return out;
	}
	// first held at zero (the global-shutter fit on this subset), then free
	prob.SetParameterBlockConstant(&readout);
	double c0 = solve(prob, threads);
	prob.SetParameterBlockVariable(&readout);
	double c1 = solve(prob, threads);
	out.readout_s = readout;
	// ceres' cost is half the sum of (robustified) squares, in pixels^2
	out.chi2_drop = 2 * (c0 - c1) / (sigma * sigma);
	// RMS shift of the observations the correction makes
	double ss = 0;
	long n = 0;
	for (size_t k = 0; k < parts.size(); k++) {
		const Recon &p = *parts[k];
		double f = p.intr.focal(), cy = p.intr.known ? p.intr.cam.cy : p.intr.cy;
		for (size_t i = 0; i < p.registered.size() && i < nf; i++) {
			if (!p.registered[i]) {
				continue;
			}
			for (int tr : ts.frame_tracks[i]) {
				double row =
				    (ts.tracks[tr].px[i - ts.tracks[tr].first].y - cy) / ts.height;
				// a small rotation w dt moves a ray near the axis by |w_xy dt| f
				double d = w[i].head<2>().norm() * std::abs(row * readout) * f;
				ss += d * d;
				n++;
			}
		}
	}
	out.shift_rms_px = n ? std::sqrt(ss / n) : 0;
	double frame_dt = stamp_interval(ts.stamps);
	bool plausible = std::abs(readout) <= MAX_READOUT_FRAMES * frame_dt;
	out.applied = out.chi2_drop > CHI2_1DOF_999 &&
	              out.shift_rms_px > MIN_SHIFT_SIGMAS * sigma && plausible && readout > 0;
	char b[160];
	snprintf(b, sizeof(b),
	         "readout %.1f ms (cost drop %.0f chi2, shift %.2f px rms, noise %.2f px)%s",
	         readout * 1e3, out.chi2_drop, out.shift_rms_px, sigma,
	         out.applied ? ""
	         : plausible ? ": not significant"
	                     : ": longer than a frame, not a shutter");
	out.why = b;
	return out;
}

TrackSet rs_corrected(const TrackSet &ts, const Intrinsics &in,
                      const std::vector<Eigen::Vector3d> &w, double readout)
{
	TrackSet out = ts;
	double cy = in.known ? in.cam.cy : in.cy;
	cv::Matx33d K(in.cam.fx, 0, in.known ? in.cam.cx : in.cx, 0, in.cam.fy, cy, 0, 0, 1);
	for (Track &t : out.tracks) {
		std::vector<cv::Point2d> n;
		in.normalize(t.px, n);
		for (size_t k = 0; k < t.px.size(); k++) {
			int f = t.first + (int)k;
			double dt = readout * (t.px[k].y - cy) / ts.height;
			Eigen::Vector3d r(n[k].x, n[k].y, 1), v = w[f] * dt;
			double a = v.norm();
			Eigen::Vector3d q = a > 0 ? Eigen::AngleAxisd(a, v / a) * r : r;
			double x = q.x() / q.z(), y = q.y() / q.z();
			// back to pixels with the same model
			double xd, yd;
			if (in.known) {
				const double *d = in.cam.dist;
				double r2 = x * x + y * y, k3 = in.cam.n_dist >= 5 ? d[4] : 0;
				double num = 1 + d[0] * r2 + d[1] * r2 * r2 + k3 * r2 * r2 * r2;
				double den = 1;
				if (in.cam.n_dist >= 8) {
					den = 1 + d[5] * r2 + d[6] * r2 * r2 + d[7] * r2 * r2 * r2;
				}
				double rad = num / den;
				double p1 = in.cam.n_dist >= 4 ? d[2] : 0,
				       p2 = in.cam.n_dist >= 4 ? d[3] : 0;
				xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
				yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
				t.px[k] = cv::Point2f((float)(in.cam.fx * xd + K(0, 2)),
				                      (float)(in.cam.fy * yd + K(1, 2)));
			} else {
				double r2 = x * x + y * y, rad = 1 + in.k1 * r2 + in.k2 * r2 * r2;
				t.px[k] = cv::Point2f((float)(in.f * x * rad + in.cx),
				                      (float)(in.f * y * rad + in.cy));
			}
		}
	}
	return out;
}

} // namespace sfm
} // namespace he

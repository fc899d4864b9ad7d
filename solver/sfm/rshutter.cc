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
#include <map>

#include "sfm/sfm.hh"

namespace he
{
namespace sfm
{

namespace
{

const double MAX_RATE_GAP_S = 0.25; // neighbours farther apart give no angular velocity
const int READOUT_MAX_FRAMES = 60;  // frames per segment in the refit
const int READOUT_EST_FRAMES =
    30; // frames per segment in the readout estimate (its cost, when nothing is applied)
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
// The chi-square test takes the observations' errors as independent; the
// reconstruction's are not (docs/sigma.md: an error common to the tracks of a
// stretch of frames), and such an error can pass for a readout. So the drop
// must also hold across time: the subset's frames in READOUT_BLOCKS blocks of
// consecutive frames, the readout's standard error from the blocks' scores
// (cluster-robust, block_t), and a one-sided t test (df blocks - 1) at
// READOUT_BLOCK_ALPHA. A shutter improves every stretch of the motion; an error
// that merely correlates with the motion does so in some blocks and not others.
const int READOUT_BLOCKS = 10;
const double READOUT_BLOCK_ALPHA = 1e-3;
const double MIN_SHIFT_SIGMAS = 0.1;
// The readout is at most a frame interval (a longer one would overlap the next
// frame's exposure); estimates beyond it are a misfit, not a shutter.
const double MAX_READOUT_FRAMES = 1.0;

// Normalised reprojection residual (scaled to pixels by f) of a point seen in
// a row dt_unit * readout after the frame's middle row, the camera turning at w.
struct RsResidual {
	RsResidual(const Eigen::Vector2d &n, const Eigen::Vector3d &w, const Eigen::Vector3d &u,
	           double row, double f)
	    : n_(n), w_(w), u_(u), row_(row), f_(f)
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
		p[0] -= T(u_[0]) * dt; // the centre moves on during the readout
		p[1] -= T(u_[1]) * dt;
		p[2] -= T(u_[2]) * dt;
		ceres::AngleAxisRotatePoint(r, p, q);
		res[0] = T(f_) * (q[0] / q[2] - T(n_[0]));
		res[1] = T(f_) * (q[1] / q[2] - T(n_[1]));
		return true;
	}
	Eigen::Vector2d n_;
	Eigen::Vector3d w_, u_;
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

// Per frame: the angular and linear velocity (camera frame) from the
// registered neighbours within one reconstruction (its index part).
void rates_of(const TrackSet &ts, const Recon &p, int part, FrameMotion &m, std::vector<char> &have)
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
		m.w[i] = Ri.transpose() * Ra * log_R(Ra.transpose() * Rb) / dt;
		m.u[i] = Ri.transpose() * (cam_center(p.cams[b]) - cam_center(p.cams[a])) / dt;
		m.part[i] = part;
		have[i] = 1;
	}
}

// One reconstruction's observations (an even subset of its registered
// frames) in the readout adjustment, its cameras and points free.
struct Part {
	std::vector<Cam> cams;
	std::vector<Eigen::Vector3d> points;
};

// The residual blocks added and their frames (blocks.frame), for the time-block test.
struct Blocks {
	std::vector<ceres::ResidualBlockId> ids;
	std::vector<int> frame;
};

void add_part(const TrackSet &ts, const Recon &p, const FrameMotion &m,
              const std::vector<char> &have, double huber_px, double *readout, Part &pt,
              ceres::Problem &prob, int &ret_frames, int &ret_obs, Blocks &blocks)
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
	int step = std::max<int>(1, (int)std::ceil(reg.size() / (double)READOUT_EST_FRAMES));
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
		    new RsResidual(o.n, m.w[o.frame], m.u[o.frame], o.row, f));
		blocks.ids.push_back(prob.AddResidualBlock(cost, new ceres::HuberLoss(huber_px),
		                                           pt.cams[o.frame].aa, pt.cams[o.frame].t,
		                                           pt.points[o.point].data(), readout));
		blocks.frame.push_back(o.frame);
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

// The (robustified) residuals of the blocks at the problem's current state.
std::vector<double> residuals_of(ceres::Problem &prob, const Blocks &b, int threads)
{
	ceres::Problem::EvaluateOptions eo;
	eo.residual_blocks = b.ids;
	eo.apply_loss_function = true;
	eo.num_threads = threads;
	std::vector<double> r;
	prob.Evaluate(eo, nullptr, &r, nullptr, nullptr);
	return r;
}

// The readout's t statistic over time blocks (above): r0 the residuals of the
// global-shutter fit, r1 the free fit's (2 per residual block, in b's order);
// the estimate over its cluster-robust standard error, unsigned (the sign is
// the readout's). nblocks gets the number of blocks (0: too few frames).
double block_t(const Blocks &b, const std::vector<double> &r0, const std::vector<double> &r1,
               const std::vector<double> &stamps, int &nblocks)
{
	std::vector<int> frames(b.frame);
	std::sort(frames.begin(), frames.end());
	frames.erase(std::unique(frames.begin(), frames.end()), frames.end());
	std::stable_sort(frames.begin(), frames.end(),
	                 [&](int x, int y) { return stamps[x] < stamps[y]; });
	nblocks = std::min<int>(READOUT_BLOCKS, (int)frames.size() / 2);
	if (nblocks < 3 || r0.size() != 2 * b.ids.size() || r1.size() != r0.size()) {
		nblocks = 0;
		return 0;
	}
	std::map<int, int> block_of; // frame -> its block, by its rank in time
	for (size_t i = 0; i < frames.size(); i++) {
		block_of[frames[i]] = (int)(i * nblocks / frames.size());
	}
	// e = r1 - r0 is the fit's path (the readout times a fixed direction in the
	// linear model), so |e|^2 is the cost drop and a block's e . r1 its share of
	// the free fit's noise along that direction: their spread over the blocks
	// is the drop's standard error, whatever the errors' correlation within a
	// block (the cluster-robust variance; C / (C - 1) for few blocks)
	double drop = 0;
	std::vector<double> noise(nblocks, 0);
	for (size_t i = 0; i < b.ids.size(); i++) {
		int k = block_of[b.frame[i]];
		for (int c = 0; c < 2; c++) {
			double e = r1[2 * i + c] - r0[2 * i + c];
			drop += e * e;
			noise[k] += e * r1[2 * i + c];
		}
	}
	double ss = 0;
	for (double x : noise) {
		ss += x * x;
	}
	ss *= nblocks / (nblocks - 1.0);
	return ss > 0 ? drop / std::sqrt(ss) : (drop > 0 ? INFINITY : 0);
}

} // namespace

double student_t_quantile(double alpha, int df)
{
	if (!(alpha > 0 && alpha < 0.5) || df < 1) {
		return NAN;
	}
	// upper tail by Simpson's rule on the density over [0, x] (smooth, and
	// the quantiles used here are below 25 for df >= 2), then bisection
	double nu = df;
	double c = std::exp(std::lgamma((nu + 1) / 2) - std::lgamma(nu / 2)) / std::sqrt(nu * M_PI);
	auto tail = [&](double x) {
		const int n = 2000;
		double h = x / n, s = 0;
		for (int i = 0; i <= n; i++) {
			double y = c * std::pow(1 + (i * h) * (i * h) / nu, -(nu + 1) / 2);
			s += (i == 0 || i == n ? 1 : i % 2 ? 4 : 2) * y;
		}
		return 0.5 - s * h / 3;
	};
	double lo = 0, hi = 1;
	while (tail(hi) > alpha && hi < 1e4) {
		hi *= 2;
	}
	for (int it = 0; it < 60; it++) {
		double mid = 0.5 * (lo + hi);
		(tail(mid) > alpha ? lo : hi) = mid;
	}
	return 0.5 * (lo + hi);
}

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

FrameMotion frame_motion(const TrackSet &ts, const Recon &r)
{
	size_t nf = ts.frame_tracks.size();
	FrameMotion m;
	m.w.assign(nf, Eigen::Vector3d::Zero());
	m.u.assign(nf, Eigen::Vector3d::Zero());
	m.part.assign(nf, -1);
	std::vector<char> have(nf, 0);
	if (r.parts.empty()) {
		rates_of(ts, r, 0, m, have);
	}
	for (size_t k = 0; k < r.parts.size(); k++) {
		rates_of(ts, r.parts[k], (int)k, m, have);
	}
	// frames no segment registered: the nearest rotation rates on either side,
	// by time (their centres' motion is in no segment's units: none)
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
			m.w[i] = (tb * m.w[a] + ta * m.w[b]) / (ta + tb);
		} else if (std::min(ta, tb) <= MAX_RATE_GAP_S) {
			m.w[i] = ta < tb ? m.w[a] : m.w[b];
		}
	}
	return m;
}

Readout estimate_readout(const TrackSet &ts, const Recon &r, const FrameMotion &m, double sigma_px,
                         int threads)
{
	Readout out;
	size_t nf = ts.frame_tracks.size();
	const std::vector<Eigen::Vector3d> &w = m.w;
	if (w.size() != nf || m.u.size() != nf || ts.height <= 0 || nf < 3) {
		out.why = "too few frames";
		return out;
	}
	std::vector<char> have(nf, 0);
	for (size_t i = 0; i < nf; i++) {
		have[i] = w[i].allFinite() && m.u[i].allFinite() && m.part[i] >= 0;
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
	Blocks blocks;
	for (size_t k = 0; k < parts.size(); k++) {
		add_part(ts, *parts[k], m, have, HUBER_GATES * sigma, &readout, pts[k], prob,
		         out.frames, out.observations, blocks);
	}
	if (out.observations == 0) {
		out.why = "no segment long enough";
		return out;
	}
	// first held at zero (the global-shutter fit on this subset), then free
	prob.SetParameterBlockConstant(&readout);
	double c0 = solve(prob, threads);
	std::vector<double> r0 = residuals_of(prob, blocks, threads);
	prob.SetParameterBlockVariable(&readout);
	double c1 = solve(prob, threads);
	std::vector<double> r1 = residuals_of(prob, blocks, threads);
	out.readout_s = readout;
	out.block_t = block_t(blocks, r0, r1, ts.stamps, out.blocks);
	out.block_t_limit =
	    out.blocks ? student_t_quantile(READOUT_BLOCK_ALPHA, out.blocks - 1) : 0;
	bool consistent = out.blocks > 0 && out.block_t > out.block_t_limit;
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
	bool significant =
	    out.chi2_drop > CHI2_1DOF_999 && out.shift_rms_px > MIN_SHIFT_SIGMAS * sigma;
	out.applied = significant && consistent && plausible && readout > 0;
	char b[224];
	snprintf(b, sizeof(b),
	         "readout %.1f ms (cost drop %.0f chi2, over %d time blocks t %.1f (limit %.1f), "
	         "shift %.2f px rms, noise %.2f px)%s",
	         readout * 1e3, out.chi2_drop, out.blocks, out.block_t, out.block_t_limit,
	         out.shift_rms_px, sigma,
	         out.applied    ? ""
	         : !plausible   ? ": longer than a frame, not a shutter"
	         : !significant ? ": not significant"
	         : readout <= 0 ? ": negative, not a shutter"
	                        : ": not consistent across time (an error of the reconstruction)");
	out.why = b;
	return out;
}

namespace
{

// Normalised, undistorted (x, y) -> pixels with in's model.
cv::Point2f to_pixel(const Intrinsics &in, double x, double y)
{
	if (!in.known) {
		double r2 = x * x + y * y, rad = 1 + in.k1 * r2 + in.k2 * r2 * r2;
		return cv::Point2f((float)(in.f * x * rad + in.cx),
		                   (float)(in.f * y * rad + in.cy));
	}
	const double *d = in.cam.dist;
	int nd = in.cam.n_dist;
	double r2 = x * x + y * y, k3 = nd >= 5 ? d[4] : 0;
	double rad = 1 + d[0] * r2 + d[1] * r2 * r2 + k3 * r2 * r2 * r2;
	if (nd >= 8) {
		rad /= 1 + d[5] * r2 + d[6] * r2 * r2 + d[7] * r2 * r2 * r2;
	}
	double p1 = nd >= 4 ? d[2] : 0, p2 = nd >= 4 ? d[3] : 0;
	double xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
	double yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
	return cv::Point2f((float)(in.cam.fx * xd + in.cam.cx),
	                   (float)(in.cam.fy * yd + in.cam.cy));
}

Eigen::Matrix3d exp_R(const Eigen::Vector3d &v)
{
	double a = v.norm();
	return a > 0 ? Eigen::AngleAxisd(a, v / a).toRotationMatrix() : Eigen::Matrix3d::Identity();
}

} // namespace

TrackSet rs_corrected(const TrackSet &ts, const Recon &r, const FrameMotion &m, double readout)
{
	TrackSet out = ts;
	const Intrinsics &in = r.intr;
	double cy = in.known ? in.cam.cy : in.cy;
	for (size_t id = 0; id < out.tracks.size(); id++) {
		Track &t = out.tracks[id];
		std::vector<cv::Point2d> n;
		in.normalize(t.px, n);
		for (size_t k = 0; k < t.px.size(); k++) {
			int f = t.first + (int)k;
			double dt = readout * (t.px[k].y - cy) / ts.height;
			const Recon *p = m.part[f] < 0                     ? nullptr
			                 : r.parts.empty()                 ? &r
			                 : m.part[f] < (int)r.parts.size() ? &r.parts[m.part[f]]
			                                                   : nullptr;
			int pt = p && id < p->track_point.size() ? p->track_point[id] : -1;
			double x, y;
			if (pt >= 0) {
				// the point is known: moved by the difference of its global-
				// and rolling-shutter projections (rotation and centre motion)
				const Cam &c = p->cams[f];
				Eigen::Vector3d q = cam_R(c) * p->points[pt] +
				                    Eigen::Vector3d(c.t[0], c.t[1], c.t[2]);
				Eigen::Vector3d qr = exp_R(-m.w[f] * dt) * (q - m.u[f] * dt);
				if (!(q.z() > 0) || !(qr.z() > 0)) {
					continue;
				}
				x = n[k].x + q.x() / q.z() - qr.x() / qr.z();
				y = n[k].y + q.y() / q.z() - qr.y() / qr.z();
			} else {
				// its depth unknown: the rotation alone (the centre's motion
				// over a readout is small against the scene's distance)
				Eigen::Vector3d q =
				    exp_R(m.w[f] * dt) * Eigen::Vector3d(n[k].x, n[k].y, 1);
				x = q.x() / q.z();
				y = q.y() / q.z();
			}
			t.px[k] = to_pixel(in, x, y);
		}
	}
	return out;
}

} // namespace sfm
} // namespace he

namespace he
{
namespace sfm
{

namespace
{

// One reconstruction adjusted on the observations of ts: an even subset of
// its registered frames (at most READOUT_MAX_FRAMES; every point seen at least
// twice there) by bundle adjustment, its first camera held; then every other
// registered frame resected on the adjusted points from its own pose.
void refit_one(const TrackSet &ts, Recon &p, double huber_px, int threads)
{
	const int MIN_VIEWS = 2;
	const int REFIT_ITERS = 30;
	const int MIN_RESECT_POINTS = 15;
	size_t nf = std::min(p.cams.size(), ts.frame_tracks.size());
	std::vector<int> reg;
	for (size_t i = 0; i < nf; i++) {
		if (p.registered[i]) {
			reg.push_back((int)i);
		}
	}
	if (reg.empty()) {
		return;
	}
	int step = std::max<int>(1, (int)std::ceil(reg.size() / (double)READOUT_MAX_FRAMES));
	std::vector<char> sub(nf, 0);
	for (size_t k = 0; k < reg.size(); k += step) {
		sub[reg[k]] = 1;
	}
	sub[reg.back()] = 1;
	std::vector<int> views(p.points.size(), 0);
	for (int i : reg) {
		for (int tr : ts.frame_tracks[i]) {
			if (sub[i] && tr < (int)p.track_point.size() && p.track_point[tr] >= 0) {
				views[p.track_point[tr]]++;
			}
		}
	}
	double cx = p.intr.known ? p.intr.cam.cx : p.intr.cx;
	double cy = p.intr.known ? p.intr.cam.cy : p.intr.cy;
	BAProblem b;
	b.cams = &p.cams;
	b.points = &p.points;
	b.intr = &p.intr;
	b.cam_used.assign(p.cams.size(), 0);
	b.cam_fixed.assign(p.cams.size(), 0);
	std::vector<std::vector<cv::Point2d>> nrm(nf);
	std::vector<std::vector<int>> pts_of(nf);
	for (int i : reg) {
		std::vector<cv::Point2f> px;
		for (int tr : ts.frame_tracks[i]) {
			int pt = tr < (int)p.track_point.size() ? p.track_point[tr] : -1;
			if (pt >= 0) {
				px.push_back(ts.tracks[tr].px[i - ts.tracks[tr].first]);
				pts_of[i].push_back(pt);
			}
		}
		p.intr.normalize(px, nrm[i]);
		if (!sub[i]) {
			continue;
		}
		for (size_t j = 0; j < pts_of[i].size(); j++) {
			if (views[pts_of[i][j]] < MIN_VIEWS) {
				continue;
			}
			BAObs o{i,
			        pts_of[i][j],
			        {nrm[i][j].x, nrm[i][j].y},
			        {px[j].x - cx, px[j].y - cy}};
			b.obs.push_back(o);
			b.cam_used[i] = 1;
			if (b.gauge_cam < 0) {
				b.gauge_cam = i;
			}
		}
	}
	if (b.obs.empty()) {
		return;
	}
	b.huber_px = huber_px;
	b.max_iterations = REFIT_ITERS;
	b.threads = threads;
	BAStats st = bundle_adjust(b);
	p.rms_px = st.rms_px;
	p.observations = (int)b.obs.size();
	double thresh_n = huber_px / p.intr.focal();
	for (int i : reg) {
		if (sub[i]) {
			continue;
		}
		std::vector<Eigen::Vector3d> X;
		std::vector<Eigen::Vector2d> x;
		for (size_t j = 0; j < pts_of[i].size(); j++) {
			X.push_back(p.points[pts_of[i][j]]);
			x.push_back(Eigen::Vector2d(nrm[i][j].x, nrm[i][j].y));
		}
		Resect rs = resect(X, x, p.cams[i], thresh_n, MIN_RESECT_POINTS, (unsigned)i);
		if (rs.ok) {
			p.cams[i] = rs.cam;
		}
	}
}

} // namespace

void refit(const TrackSet &ts, Recon &r, double huber_px, int threads)
{
	if (r.parts.empty()) {
		refit_one(ts, r, huber_px, threads);
		return;
	}
	for (Recon &p : r.parts) {
		refit_one(ts, p, huber_px, threads);
	}
	// r is its returned segment's copy
	if (r.segment >= 0 && r.segment < (int)r.parts.size()) {
		const Recon &p = r.parts[r.segment];
		r.cams = p.cams;
		r.points = p.points;
		r.rms_px = p.rms_px;
		r.observations = p.observations;
	}
}

} // namespace sfm
} // namespace he

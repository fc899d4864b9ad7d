// track.cc: incremental Shi-Tomasi/KLT feature tracking (see sfm.hh).
#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/hal/hal.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include "sfm/sfm.hh"
#include "robust.hh"

namespace he
{
namespace sfm
{

namespace
{

const double GFTT_QUALITY = 0.01;   // relative Shi-Tomasi quality level
const int GFTT_BLOCK = 5;           // structure tensor window
const int KLT_MAX_ITERS = 30;       // per level
const double KLT_EPS = 0.01;        // pixels
const double NOISE_SIGMA_MIN = 0.5; // grey levels (8-bit quantisation)
const unsigned NOISE_SEED = 12345;  // the synthetic noise image is fixed
const int BORDER_PX = 4;            // tracks closer to the border are dropped
const double MAD_TO_SIGMA = 1.4826; // normal distribution

// Robust sensor noise estimate (Immerkaer 1996, with a median instead of the
// mean so that texture does not inflate it): the 3x3 second-difference
// kernel cancels smooth shading; its output has 6 sigma for white noise.
double estimate_noise(const cv::Mat &raw)
{
	cv::Mat k = (cv::Mat_<float>(3, 3) << 1, -2, 1, -2, 4, -2, 1, -2, 1);
	cv::Mat conv;
	cv::filter2D(raw, conv, CV_32F, k);
	cv::Mat a = cv::abs(conv(cv::Rect(1, 1, raw.cols - 2, raw.rows - 2)));
	std::vector<float> v(a.begin<float>(), a.end<float>());
	std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
	double med = v[v.size() / 2];
	return std::max(NOISE_SIGMA_MIN, MAD_TO_SIGMA * med / 6.0);
}

// Gaussian blur of sigma (pixels) computed at half resolution: pyrDown and
// pyrUp each add a 5-tap binomial blur (variance 1 px^2 at full resolution),
// the rest is a Gaussian of half the remaining sigma on a quarter of the
// pixels. For the wide, smooth windows of local_normalize only (sigma >> 2).
void blur_wide(const cv::Mat &in, double sigma, cv::Mat &out)
{
	const double PYR_VAR = 2.0; // pyrDown and pyrUp: 1 px^2 each (binomial 1 4 6 4 1)
	cv::Mat half;
	cv::pyrDown(in, half);
	double rest = std::sqrt(std::max(0.0, sigma * sigma - PYR_VAR)) / 2;
	cv::GaussianBlur(half, half, cv::Size(0, 0), rest);
	cv::pyrUp(half, out, in.size());
}

// Local brightness and contrast normalisation: (I - G*I) / sqrt(G*(I - G*I)^2)
// with a Gaussian G of the given sigma, mapped to 8 bits. Unlike tiled
// histogram equalisation it is the same operation everywhere, so it moves
// with the image content and biases no track.
void local_normalize(const cv::Mat &in, double sigma, cv::Mat &out)
{
	const double GAIN = 40, OFFSET = 128, EPS = 4.0; // 8-bit mapping; grey levels^2
	cv::Mat f, mean, d, var;
	in.convertTo(f, CV_32F);
	blur_wide(f, sigma, mean);
	d = f - mean;
	blur_wide(d.mul(d), sigma, var);
	cv::sqrt(var + EPS, var);
	cv::Mat n = d / var;
	n.convertTo(out, CV_8U, GAIN, OFFSET);
}

// Variance of the Laplacian (Pech-Pacheco et al. 2000), the usual focus and
// motion-blur measure: blur removes the high frequencies it sums.
double sharpness(const cv::Mat &raw)
{
	cv::Mat lap;
	cv::Laplacian(raw, lap, CV_32F);
	cv::Scalar mean, sd;
	cv::meanStdDev(lap, mean, sd);
	return sd[0] * sd[0];
}

const double BLUR_MAD_SIGMAS = 3; // a one-sided robust 3 sigma outlier (0.13 % of a normal)

// Re-finding lost features (Tracker::relink)
const int ORB_PATCH = 31;             // ORB's patch and border, pixels (its default)
const double RELINK_RATIO = 0.8;      // best match this much closer than the runner-up (Lowe)
const double MOTION_RANSAC_PX = 3;    // similarity fit of the frame-to-frame motion
const int MOTION_MIN_INLIERS = 12;    // fewer: the fit breaks the chain of image motion
const double RELINK_SHIFT_FRAC = 0.1; // search radius grows with the predicted shift

// Keeps the best and the runner-up distance of a candidate list, one offer
// at a time (the two sides of the mutual-best ratio test).
void offer_match(int h, int idx, int *best, int *d1, int *d2)
{
	if (h < *d1) {
		*d2 = *d1;
		*d1 = h;
		*best = idx;
	} else if (h < *d2) {
		*d2 = h;
	}
}

} // namespace

int linked_point(const TrackSet &ts, const std::vector<int> &track_point, int tr)
{
	int found = -1;
	for (size_t hops = 0; tr >= 0 && hops <= ts.tracks.size(); hops++) {
		if (tr < (int)track_point.size() && track_point[tr] >= 0) {
			found = track_point[tr];
		}
		tr = tr < (int)ts.link.size() ? ts.link[tr] : -1;
	}
	return found;
}

std::vector<char> blurred_frames(const TrackSet &ts, double *ret_thr, double *ret_median)
{
	size_t n = ts.sharpness.size();
	std::vector<char> out(n, 0);
	*ret_thr = 0;
	*ret_median = n ? he::median_of(ts.sharpness) : 0;
	if (n < 3) {
		return out;
	}
	std::vector<double> l(n), dev(n);
	for (size_t i = 0; i < n; i++) {
		l[i] = std::log(std::max(ts.sharpness[i], 1e-12));
	}
	double med = he::median_of(l);
	for (size_t i = 0; i < n; i++) {
		dev[i] = std::abs(l[i] - med);
	}
	double sigma = he::MAD_TO_SIGMA * he::median_of(dev);
	double lim = med - BLUR_MAD_SIGMAS * sigma;
	*ret_thr = std::exp(lim);
	for (size_t i = 0; i < n; i++) {
		out[i] = l[i] < lim;
	}
	return out;
}

Tracker::Tracker(const TrackerOptions &o) : o_(o)
{
	// one keypoint level, patch and edge ORB_PATCH: describe() hands the
	// keypoints over, orientation included
	orb_ = cv::ORB::create(1, 1.2f, 1, ORB_PATCH, 0, 2, cv::ORB::HARRIS_SCORE, ORB_PATCH);
}

// The Shi-Tomasi score that corners must exceed: noise_floor_margin times
// the best score on an untextured image of the same size carrying only the
// estimated sensor noise (corners are local maxima, so the maximum, not a
// quantile, is what noise alone would offer). Below it a corner is noise.
double Tracker::corner_floor(const cv::Mat &raw)
{
	double sigma = estimate_noise(raw);
	ts_.noise_sigma = sigma;
	cv::Mat noise(raw.size(), CV_32F);
	cv::RNG rng(NOISE_SEED);
	rng.fill(noise, cv::RNG::NORMAL, 128.0, sigma);
	cv::Mat eig;
	cv::cornerMinEigenVal(noise, eig, GFTT_BLOCK, 3);
	double mx = 0;
	cv::minMaxLoc(eig, nullptr, &mx);
	return o_.noise_floor_margin * mx;
}

// Finds new corners away from live tracks and saturated pixels; keeps those
// whose Shi-Tomasi score on the raw image beats the noise floor.
void Tracker::detect(const cv::Mat &raw, const cv::Mat &norm, const cv::Mat &mask_in)
{
	int want = o_.max_features - (int)live_.size();
	if (want <= 0) {
		return;
	}
	cv::Mat mask = mask_in.clone();
	int frame = (int)ts_.frame_tracks.size() - 1;
	for (int id : live_) {
		const Track &tr = ts_.tracks[id];
		cv::circle(mask, tr.px.back(), o_.min_distance_px, cv::Scalar(0), -1);
	}
	std::vector<cv::Point2f> corners;
	cv::goodFeaturesToTrack(norm, corners, want, GFTT_QUALITY, o_.min_distance_px, mask,
	                        GFTT_BLOCK);
	if (corners.empty()) {
		return;
	}
	cv::Mat rawf, eig;
	raw.convertTo(rawf, CV_32F);
	cv::cornerMinEigenVal(rawf, eig, GFTT_BLOCK, 3);
	for (const cv::Point2f &c : corners) {
		if (eig.at<float>(cvRound(c.y), cvRound(c.x)) < eig_floor_) {
			ts_.corners_rejected_weak++;
			continue;
		}
		Track tr;
		tr.first = frame;
		tr.px.push_back(c);
		ts_.tracks.push_back(tr);
		int id = (int)ts_.tracks.size() - 1;
		ts_.link.push_back(-1);
		live_.push_back(id);
		ts_.frame_tracks[frame].push_back(id);
	}
}

// Where the live tracks are expected in a frame taken at t: each moves on
// at its last velocity (pixels per second, so that a dropped frame's longer
// interval is bridged); a track seen once moves with the median of the
// others' predicted motion (none: it stays). KLT starts from there.
void Tracker::predict(double t, std::vector<cv::Point2f> &ret) const
{
	int last = (int)ts_.stamps.size() - 2; // the previous frame (the new one is pushed)
	double dt0 = last >= 1 ? ts_.stamps[last] - ts_.stamps[last - 1] : 0;
	double dt1 = last >= 0 ? t - ts_.stamps[last] : 0;
	bool timed = dt0 > 0 && dt1 > 0;
	float gain = timed ? (float)(dt1 / dt0) : 0; // last step -> this one
	ret.clear();
	std::vector<double> dx, dy;
	std::vector<char> known;
	for (int id : live_) {
		const Track &tr = ts_.tracks[id];
		cv::Point2f d(0, 0);
		bool have = timed && tr.px.size() >= 2;
		if (have) {
			d = (tr.px.back() - tr.px[tr.px.size() - 2]) * gain;
			dx.push_back(d.x);
			dy.push_back(d.y);
		}
		known.push_back(have);
		ret.push_back(tr.px.back() + d);
	}
	if (dx.empty()) {
		return;
	}
	cv::Point2f med((float)he::median_of(dx), (float)he::median_of(dy));
	for (size_t i = 0; i < ret.size(); i++) {
		if (!known[i]) {
			ret[i] += med;
		}
	}
}

// Tracks the live features into the new frame (forward, then backward from
// the new positions: a feature survives if it comes back to within
// fb_max_px, stays inside the image and off saturated pixels), then tops
// the set up with new corners.
void Tracker::add(const cv::Mat &raw, double t)
{
	cv::Mat norm, smooth;
	if (o_.blur_sigma > 0) {
		cv::GaussianBlur(raw, smooth, cv::Size(0, 0), o_.blur_sigma);
	} else {
		smooth = raw;
	}
	local_normalize(smooth, o_.norm_sigma, norm);
	cv::Mat sat = raw >= o_.saturated_level;
	cv::Size kd(2 * o_.saturated_margin_px + 1, 2 * o_.saturated_margin_px + 1);
	cv::dilate(sat, sat, cv::getStructuringElement(cv::MORPH_ELLIPSE, kd));
	cv::Mat mask = sat == 0;
	cv::Size win(o_.win, o_.win);
	std::vector<cv::Mat> pyr;
	cv::buildOpticalFlowPyramid(norm, pyr, win, o_.levels);
	if (ts_.frame_tracks.empty()) {
		ts_.width = raw.cols;
		ts_.height = raw.rows;
		eig_floor_ = corner_floor(raw);
	}
	int frame = (int)ts_.frame_tracks.size();
	ts_.frame_tracks.emplace_back();
	ts_.sharpness.push_back(sharpness(raw));
	ts_.stamps.push_back(t);
	if (!live_.empty()) {
		std::vector<cv::Point2f> p0, p1, pb;
		for (int id : live_) {
			p0.push_back(ts_.tracks[id].px.back());
		}
		predict(t, p1);
		std::vector<uchar> st1, st2;
		std::vector<float> e1, e2;
		cv::TermCriteria tc(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, KLT_MAX_ITERS,
		                    KLT_EPS);
		cv::calcOpticalFlowPyrLK(prev_pyr_, pyr, p0, p1, st1, e1, win, o_.levels, tc,
		                         cv::OPTFLOW_USE_INITIAL_FLOW);
		pb = p0;
		cv::calcOpticalFlowPyrLK(pyr, prev_pyr_, p1, pb, st2, e2, win, o_.levels, tc,
		                         cv::OPTFLOW_USE_INITIAL_FLOW);
		std::vector<int> keep, lost;
		std::vector<cv::Point2f> kept0, kept1, lost_px;
		for (size_t i = 0; i < p0.size(); i++) {
			const cv::Point2f &q = p1[i];
			bool inside = q.x >= BORDER_PX && q.y >= BORDER_PX &&
			              q.x < raw.cols - 1 - BORDER_PX &&
			              q.y < raw.rows - 1 - BORDER_PX;
			bool ok = false;
			if (!st1[i] || !st2[i]) {
				ts_.lost_klt++;
			} else if (!inside) {
				ts_.lost_border++;
			} else if (cv::norm(pb[i] - p0[i]) > o_.fb_max_px) {
				ts_.lost_fb++;
			} else if (!mask.at<uchar>(cvRound(q.y), cvRound(q.x))) {
				ts_.lost_saturated++;
			} else {
				ok = true;
			}
			if (!ok) {
				lost.push_back(live_[i]);
				lost_px.push_back(p0[i]);
				continue;
			}
			ts_.tracks[live_[i]].px.push_back(q);
			ts_.frame_tracks[frame].push_back(live_[i]);
			keep.push_back(live_[i]);
			kept0.push_back(p0[i]);
			kept1.push_back(q);
		}
		live_.swap(keep);
		image_motion(kept0, kept1);
		if (o_.relink_s > 0 && !lost.empty()) {
			cv::Mat d;
			std::vector<int> ids;
			describe(prev_raw_, lost, lost_px, motion_[frame - 1].roll_deg, d, ids);
			for (int id : ids) {
				lost_id_.push_back(id);
				lost_frame_.push_back(frame - 1);
			}
			lost_desc_.push_back(d);
		}
	} else {
		image_motion({}, {});
	}
	int first_new = (int)ts_.tracks.size();
	if (live_.size() < o_.redetect_frac * o_.max_features) {
		detect(raw, norm, mask);
	}
	if (o_.relink_s > 0) {
		relink(raw, first_new);
		prev_raw_ = raw.clone();
	}
	prev_pyr_ = pyr;
}

// The image motion from the previous frame to this one: a similarity
// (rotation, scale, shift) fitted by RANSAC to the tracks that survived,
// chained onto the previous frames'. Too few survivors: the chain breaks
// (a new epoch; predictions across it are not made).
void Tracker::image_motion(const std::vector<cv::Point2f> &a, const std::vector<cv::Point2f> &b)
{
	int frame = (int)ts_.frame_tracks.size() - 1;
	if (frame == 0 || motion_.empty()) {
		motion_.assign(1, {cv::Matx33d::eye(), 0.0, 0});
		return;
	}
	FrameMotion prev = motion_.back();
	cv::Mat inl;
	cv::Mat M;
	if ((int)a.size() >= MOTION_MIN_INLIERS) {
		M = cv::estimateAffinePartial2D(a, b, inl, cv::RANSAC, MOTION_RANSAC_PX);
	}
	if (!M.empty() && cv::countNonZero(inl) >= MOTION_MIN_INLIERS) {
		cv::Matx33d m(M.at<double>(0, 0), M.at<double>(0, 1), M.at<double>(0, 2),
		              M.at<double>(1, 0), M.at<double>(1, 1), M.at<double>(1, 2), 0, 0, 1);
		motion_.push_back({m * prev.m,
		                   prev.roll_deg + std::atan2(m(1, 0), m(0, 0)) * 180 / M_PI,
		                   prev.epoch});
	} else {
		motion_.push_back({prev.m, prev.roll_deg, prev.epoch + 1});
	}
}

// ORB descriptors of the tracks ids at px on raw, the pattern turned by
// angle_deg (the image's accumulated roll, so that a feature seen again
// after the scope turned about its axis compares upright); the tracks too
// near the border for a patch are left out (ret_ids: those described).
void Tracker::describe(const cv::Mat &raw, const std::vector<int> &ids,
                       const std::vector<cv::Point2f> &px, double angle_deg, cv::Mat &ret_desc,
                       std::vector<int> &ret_ids) const
{
	ret_ids.clear();
	ret_desc.release();
	if (ids.empty() || raw.empty()) {
		return;
	}
	double a = std::fmod(angle_deg, 360.0);
	a = a < 0 ? a + 360 : a;
	std::vector<cv::KeyPoint> kp;
	for (size_t i = 0; i < ids.size(); i++) {
		kp.emplace_back(px[i], (float)ORB_PATCH, (float)a, 0.f, 0, (int)i);
	}
	cv::Mat d;
	orb_->compute(raw, kp, d);
	for (size_t k = 0; k < kp.size(); k++) {
		ret_ids.push_back(ids[kp[k].class_id]);
	}
	ret_desc = d;
}

// The corners new in this frame (tracks first_new on) against the tracks
// lost within relink_s: mutual best ORB match within relink_max_bits, the
// runner-up RELINK_RATIO farther, and (where the chain of image motion
// holds since the loss) within the search radius of where the motion
// carried the lost feature. A match links the new track to the lost one.
void Tracker::relink(const cv::Mat &raw, int first_new)
{
	int frame = (int)ts_.frame_tracks.size() - 1;
	double t = ts_.stamps[frame];
	std::vector<char> recent(lost_id_.size());
	for (size_t j = 0; j < lost_id_.size(); j++) {
		recent[j] = ts_.stamps[lost_frame_[j]] >= t - o_.relink_s;
	}
	compact_lost(recent);
	size_t keep = lost_id_.size();
	int n_new = (int)ts_.tracks.size() - first_new;
	if (keep == 0 || n_new <= 0) {
		return;
	}
	std::vector<int> ids;
	std::vector<cv::Point2f> px;
	for (int id = first_new; id < (int)ts_.tracks.size(); id++) {
		ids.push_back(id);
		px.push_back(ts_.tracks[id].px[0]);
	}
	cv::Mat dn;
	std::vector<int> nid;
	describe(raw, ids, px, motion_[frame].roll_deg, dn, nid);
	if (nid.empty()) {
		return;
	}
	// where each lost feature should be now (no gate across a broken chain)
	double diag = std::hypot(ts_.width, ts_.height);
	std::vector<cv::Point2f> pred(keep);
	std::vector<double> radius(keep, INFINITY);
	for (size_t j = 0; j < keep; j++) {
		int d = lost_frame_[j];
		const cv::Point2f &p = ts_.tracks[lost_id_[j]].px.back();
		if (motion_[d].epoch != motion_[frame].epoch) {
			continue;
		}
		cv::Matx33d m = motion_[frame].m * motion_[d].m.inv();
		cv::Vec3d q = m * cv::Vec3d(p.x, p.y, 1);
		pred[j] = cv::Point2f((float)q[0], (float)q[1]);
		radius[j] =
		    o_.relink_radius_frac * diag + RELINK_SHIFT_FRAC * cv::norm(pred[j] - p);
	}
	const int BIG = 1 << 20;
	std::vector<int> best_n(nid.size(), -1), d1(nid.size(), BIG), d2(nid.size(), BIG);
	std::vector<int> best_l(keep, -1), l1(keep, BIG), l2(keep, BIG);
	for (size_t i = 0; i < nid.size(); i++) {
		const cv::Point2f &q = ts_.tracks[nid[i]].px[0];
		for (size_t j = 0; j < keep; j++) {
			if (std::isfinite(radius[j]) && cv::norm(q - pred[j]) > radius[j]) {
				continue;
			}
			int h = cv::hal::normHamming(dn.ptr<uchar>((int)i),
			                             lost_desc_.ptr<uchar>((int)j), dn.cols);
			offer_match(h, (int)j, &best_n[i], &d1[i], &d2[i]);
			offer_match(h, (int)i, &best_l[j], &l1[j], &l2[j]);
		}
	}
	std::vector<char> unused(keep, 1);
	for (size_t i = 0; i < nid.size(); i++) {
		int j = best_n[i];
		if (j < 0 || best_l[j] != (int)i || d1[i] > o_.relink_max_bits ||
		    d1[i] >= RELINK_RATIO * d2[i] || l1[j] >= RELINK_RATIO * l2[j]) {
			continue;
		}
		ts_.link[nid[i]] = lost_id_[j];
		ts_.relinked++;
		unused[j] = 0;
	}
	compact_lost(unused);
}

// Keeps the lost tracks j with keep[j] (ids, frames and descriptor rows
// together, in order).
void Tracker::compact_lost(const std::vector<char> &keep)
{
	size_t k = 0;
	cv::Mat desc;
	for (size_t j = 0; j < lost_id_.size(); j++) {
		if (!keep[j]) {
			continue;
		}
		lost_id_[k] = lost_id_[j];
		lost_frame_[k] = lost_frame_[j];
		desc.push_back(lost_desc_.row((int)j));
		k++;
	}
	lost_id_.resize(k);
	lost_frame_.resize(k);
	lost_desc_ = desc;
}

void Tracker::forget_before(int n)
{
	int frames = (int)ts_.frame_tracks.size();
	if (n <= 0 || frames == 0) {
		return;
	}
	int drop = std::min(n, frames);
	std::vector<int> map;
	ts_ = track_window(ts_, drop, frames, &map);
	std::vector<int> live;
	for (int id : live_) {
		if (map[id] >= 0) {
			live.push_back(map[id]);
		}
	}
	live_.swap(live);
	if ((int)motion_.size() >= drop) {
		motion_.erase(motion_.begin(), motion_.begin() + drop);
	}
	std::vector<char> inside(lost_id_.size());
	for (size_t j = 0; j < lost_id_.size(); j++) {
		lost_id_[j] = map[lost_id_[j]];
		lost_frame_[j] -= drop;
		inside[j] = lost_id_[j] >= 0 && lost_frame_[j] >= 0;
	}
	compact_lost(inside);
	if (ts_.frame_tracks.empty()) {
		motion_.clear();
		prev_pyr_.clear(); // everything forgotten: the next frame starts afresh
		live_.clear();
	}
}

TrackSet track_window(const TrackSet &ts, int a, int b, std::vector<int> *ret_map)
{
	int frames = (int)ts.frame_tracks.size();
	a = std::max(0, std::min(a, frames));
	b = std::max(a, std::min(b, frames));
	TrackSet w;
	w.width = ts.width;
	w.height = ts.height;
	w.corners_rejected_weak = ts.corners_rejected_weak;
	w.noise_sigma = ts.noise_sigma;
	w.lost_klt = ts.lost_klt;
	w.lost_fb = ts.lost_fb;
	w.lost_border = ts.lost_border;
	w.lost_saturated = ts.lost_saturated;
	w.stamps.assign(ts.stamps.begin() + a, ts.stamps.begin() + b);
	if ((int)ts.sharpness.size() >= b) {
		w.sharpness.assign(ts.sharpness.begin() + a, ts.sharpness.begin() + b);
	}
	w.frame_tracks.resize(b - a);
	std::vector<int> map(ts.tracks.size(), -1);
	for (size_t id = 0; id < ts.tracks.size(); id++) {
		const Track &tr = ts.tracks[id];
		int lo = std::max(tr.first, a), hi = std::min(tr.last(), b - 1);
		if (lo > hi) {
			continue;
		}
		Track c;
		c.first = lo - a;
		c.px.assign(tr.px.begin() + (lo - tr.first), tr.px.begin() + (hi - tr.first) + 1);
		map[id] = (int)w.tracks.size();
		w.tracks.push_back(std::move(c));
	}
	w.relinked = ts.relinked;
	w.link.assign(w.tracks.size(), -1);
	for (size_t id = 0; id < ts.tracks.size() && id < ts.link.size(); id++) {
		int to = ts.link[id];
		// a link to a track outside the window goes on through its chain
		while (to >= 0 && map[to] < 0) {
			to = to < (int)ts.link.size() ? ts.link[to] : -1;
		}
		if (map[id] >= 0 && to >= 0) {
			w.link[map[id]] = map[to];
		}
	}
	// per frame in the original order of its track ids (ids only grow)
	for (int f = a; f < b; f++) {
		for (int id : ts.frame_tracks[f]) {
			if (map[id] >= 0) {
				w.frame_tracks[f - a].push_back(map[id]);
			}
		}
	}
	if (ret_map) {
		ret_map->swap(map);
	}
	return w;
}

} // namespace sfm
} // namespace he

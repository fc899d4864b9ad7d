// diagnostics.cc: what the calibration report draws (handeye.h, section
// "diagnostics"): every eye pose mapped into the tracker frame through a
// result's X with one similarity per segment, the angular-speed correlation
// of the time offset as a curve, the speeds it correlates, and the rotation
// axes the recording offers.
//
// The correlation repeats timeoffset.cc's measure (its constants are mirrored
// below, named the same) so that the curve's peak is where he_solve's coarse
// offset search found it; timeoffset.cc keeps its own functions private.
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "capi.hh"
#include "geometry.hh"
#include "pipeline.hh"
#include "robust.hh"

namespace
{

// An API quaternion further than this from unit norm is malformed input (as api.cc).
const double DIAG_QUAT_NORM_TOL = 1e-6;
const double RAD2DEG = 180 / M_PI;

// ---- frame fits
// Fewest frames with a hand pose for a segment's similarity: its rotation
// and translation need 1, a noise estimate a few more.
const size_t FIT_MIN_FRAMES = 3;
// Rounds of fit S on the inliers -> residuals -> robust noise -> classify.
const int FIT_ROUNDS = 3;
// Chi-square quantile, 6 dof, at 1 - 1e-4 (the joint method's rejection rate
// kRejectP): P(chi2_6 > x) = exp(-x/2) (1 + x/2 + x^2/8) = 1e-4 at 27.86.
const double FIT_CHI2_6_REJECT = 27.86;
// Floors of the robust sigmas: half the per-axis noise of a good optical
// tracker on an endoscope (0.05 deg, 0.1 mm; the noise model of the tests).
// Below them a residual's spread is not noise but the hand's interpolation
// between samples (systematic, up to 0.02 deg and 0.06 mm at 60 Hz for
// hand-held motion), which a MAD sigma would turn into false outliers.
const double FIT_ROT_FLOOR_RAD = 0.025 * M_PI / 180;
const double FIT_POS_FLOOR_M = 5e-5;

// ---- offset correlation: timeoffset.cc's measure (he::eye_speed_intervals)
// Longest curve he_offset_curve computes (a 1 ms step over +-5 s).
const size_t CURVE_MAX_POINTS = 10001;

// ---- motion axes
// Random pairs tried per axis asked for before giving up (still recordings).
const int AXES_TRIES_PER_AXIS = 20;

int seg_of(const int *seg, size_t k)
{
	return seg ? seg[k] : 0;
}

// "" if the segment numbers are non-decreasing, else what is wrong.
std::string check_segments(const int *seg, size_t n)
{
	for (size_t k = 1; seg && k < n; k++) {
		if (seg[k] < seg[k - 1]) {
			return "eye pose " + std::to_string(k) + ": segment number decreases";
		}
	}
	return "";
}

// Checks both streams and the segments; "" or what is wrong.
std::string check_input(const he_pose *hand, size_t n_hand, const he_pose *eye, size_t n_eye,
                        const int *seg)
{
	if ((!hand && n_hand) || (!eye && n_eye)) {
		return "NULL stream";
	}
	std::string e = he::check_stream(hand, n_hand, "hand", DIAG_QUAT_NORM_TOL);
	if (e.empty()) {
		e = he::check_stream(eye, n_eye, "eye", DIAG_QUAT_NORM_TOL);
	}
	if (e.empty()) {
		e = check_segments(seg, n_eye);
	}
	return e;
}

// ------------------------------------------------------------ frame fits

struct FitFrame {
	bool has_hand = false;
	he::Rigid HX;        // T_tracker_marker(t + d) X
	he::Rigid E;         // T_world_camera(t), eye units
	Eigen::Vector3d rot; // residual rotation vector (camera frame), rad
	Eigen::Vector3d pos; // residual position (tracker frame), m
	bool fitted = false; // its segment has a similarity
	bool inlier = false;
};

// Fits S of one segment's inliers [b, e): its rotation by the chordal mean,
// then its translation at scale *s, or (fit_scale) its scale and translation
// by least squares; false if the segment has too few inliers.
bool fit_similarity(const std::vector<FitFrame> &f, size_t b, size_t e, bool fit_scale, double *s,
                    Eigen::Matrix3d *RS, Eigen::Vector3d *tS)
{
	Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
	size_t n = 0;
	for (size_t k = b; k < e; k++) {
		if (f[k].inlier) {
			M += f[k].HX.R * f[k].E.R.transpose();
			n++;
		}
	}
	if (n < FIT_MIN_FRAMES) {
		return false;
	}
	*RS = he::nearest_rotation(M);
	Eigen::Vector3d ch = Eigen::Vector3d::Zero(), ce = Eigen::Vector3d::Zero();
	for (size_t k = b; k < e; k++) {
		if (f[k].inlier) {
			ch += f[k].HX.t / static_cast<double>(n);
			ce += f[k].E.t / static_cast<double>(n);
		}
	}
	if (fit_scale) {
		double num = 0, den = 0;
		for (size_t k = b; k < e; k++) {
			if (f[k].inlier) {
				Eigen::Vector3d q = *RS * (f[k].E.t - ce);
				num += (f[k].HX.t - ch).dot(q);
				den += q.squaredNorm();
			}
		}
		if (!(den > 0) || !(num > 0)) {
			return false;
		}
		*s = num / den;
	}
	*tS = ch - *s * *RS * ce;
	return true;
}

// The robust centre and sigma of component c (0-2 rotation, 3-5 position) over the inliers.
void robust_component(const std::vector<FitFrame> &f, int c, double *ret_med, double *ret_sigma)
{
	std::vector<double> v, dev;
	for (const FitFrame &x : f) {
		if (x.fitted && x.inlier) {
			v.push_back(c < 3 ? x.rot[c] : x.pos[c - 3]);
		}
	}
	double med = he::median_of(v);
	for (double y : v) {
		dev.push_back(std::fabs(y - med));
	}
	double floor = c < 3 ? FIT_ROT_FLOOR_RAD : FIT_POS_FLOOR_M;
	*ret_med = med;
	*ret_sigma = std::max(floor, he::MAD_TO_SIGMA * he::median_of(dev));
}

// One round: S per segment on the inliers, residuals of every frame, then
// the inliers reclassified against the robust noise of this round.
void fit_round(std::vector<FitFrame> &f, const int *seg, double scale, he_frame_fit *out)
{
	size_t n = f.size();
	bool several = n > 0 && seg_of(seg, 0) != seg_of(seg, n - 1);
	for (size_t b = 0; b < n;) {
		size_t e = b;
		while (e < n && seg_of(seg, e) == seg_of(seg, b)) {
			e++;
		}
		Eigen::Matrix3d RS;
		Eigen::Vector3d tS;
		double s = scale;
		bool ok = fit_similarity(f, b, e, several, &s, &RS, &tS);
		for (size_t k = b; k < e; k++) {
			FitFrame &x = f[k];
			x.fitted = ok && x.has_hand;
			if (!x.fitted) {
				continue;
			}
			he::Rigid SE{RS * x.E.R, s * RS * x.E.t + tS};
			x.rot = he::so3_log(SE.R.transpose() * x.HX.R);
			x.pos = x.HX.t - SE.t;
			std::copy(SE.t.data(), SE.t.data() + 3, out[k].p_eye);
		}
		b = e;
	}
	double med[6], sig[6];
	for (int c = 0; c < 6; c++) {
		robust_component(f, c, &med[c], &sig[c]);
	}
	for (FitFrame &x : f) {
		if (!x.fitted) {
			continue;
		}
		double chi2 = 0;
		for (int c = 0; c < 6; c++) {
			double z = ((c < 3 ? x.rot[c] : x.pos[c - 3]) - med[c]) / sig[c];
			chi2 += z * z;
		}
		x.inlier = chi2 <= FIT_CHI2_6_REJECT;
	}
}

int frame_fits(const he_pose *hand, size_t n_hand, const he_pose *eye, size_t n_eye, const int *seg,
               const he_result &r, double max_gap_s, he_frame_fit *ret, size_t *ret_outliers)
{
	he::Rigid X;
	X.R =
	    he::quat_from_wxyz(Eigen::Vector4d(r.q_marker_camera)).normalized().toRotationMatrix();
	X.t = Eigen::Vector3d(r.t_marker_camera_m);
	double s = r.scale_m_per_eye_unit, d = r.time_offset_s;
	std::vector<FitFrame> f(n_eye);
	std::vector<he_frame_fit> out(n_eye);
	for (size_t k = 0; k < n_eye; k++) {
		he_pose h;
		out[k] = he_frame_fit{};
		out[k].t = eye[k].t;
		out[k].segment = seg_of(seg, k);
		f[k].E = he::pose_rigid(eye[k]);
		if (n_hand && he_interp_pose(hand, n_hand, eye[k].t + d, max_gap_s, &h) == 0) {
			f[k].has_hand = f[k].inlier = true;
			f[k].HX = he::rigid_compose(he::pose_rigid(h), X);
			std::copy(f[k].HX.t.data(), f[k].HX.t.data() + 3, out[k].p_hand);
		}
	}
	for (int round = 0; round < FIT_ROUNDS; round++) {
		fit_round(f, seg, s, out.data());
	}
	size_t outliers = 0;
	for (size_t k = 0; k < n_eye; k++) {
		const FitFrame &x = f[k];
		if (!x.has_hand) {
			out[k].cls = HE_FRAME_NO_HAND;
		} else if (!x.fitted) {
			out[k].cls = HE_FRAME_NO_FIT;
		} else {
			out[k].cls = x.inlier ? HE_FRAME_USED : HE_FRAME_OUTLIER;
			out[k].rot_deg = x.rot.norm() * RAD2DEG;
			out[k].trans_mm = x.pos.norm() * 1e3;
			outliers += !x.inlier;
		}
	}
	std::copy(out.begin(), out.end(), ret);
	if (ret_outliers) {
		*ret_outliers = outliers;
	}
	return 0;
}

// ------------------------------------------------------------ speeds

using Interval = he::SpeedInterval;

// timeoffset.cc's eye intervals, with their speeds clipped.
std::vector<Interval> eye_intervals(const std::vector<he_pose> &eye, const int *seg,
                                    double max_gap_s)
{
	std::vector<Interval> iv = he::eye_speed_intervals(eye, seg, max_gap_s);
	he::clip_interval_speeds(iv);
	return iv;
}

// The hand's angular speed over [t0 + d, t1 + d], or NAN.
double hand_speed(const he_pose *hand, size_t n_hand, const Interval &x, double d, double max_gap_s)
{
	he_pose a, b;
	if (n_hand == 0 || he_interp_pose(hand, n_hand, x.t0 + d, max_gap_s, &a) != 0 ||
	    he_interp_pose(hand, n_hand, x.t1 + d, max_gap_s, &b) != 0) {
		return NAN;
	}
	return he::pose_quat(a).angularDistance(he::pose_quat(b)) / (x.t1 - x.t0);
}

// Normalised cross-correlation of eye and hand speeds at d; NAN with fewer
// than need intervals where the hand is known, or no variance.
double correlate(const he_pose *hand, size_t n_hand, const std::vector<Interval> &iv, double d,
                 double max_gap_s, int need)
{
	double sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
	int n = 0;
	for (const Interval &x : iv) {
		double y = hand_speed(hand, n_hand, x, d, max_gap_s);
		if (std::isnan(y)) {
			continue;
		}
		sx += x.speed;
		sy += y;
		sxx += x.speed * x.speed;
		syy += y * y;
		sxy += x.speed * y;
		n++;
	}
	if (n < need) {
		return NAN;
	}
	double vx = sxx - sx * sx / n, vy = syy - sy * sy / n;
	return vx > 0 && vy > 0 ? (sxy - sx * sy / n) / std::sqrt(vx * vy) : NAN;
}

// ------------------------------------------------------------ axes

struct Instant {
	int seg;
	Eigen::Matrix3d R; // T_tracker_marker's rotation
};

std::vector<Instant> axis_instants(const he_pose *hand, size_t n_hand, const he_pose *eye,
                                   size_t n_eye, const int *seg, double d, double max_gap_s)
{
	std::vector<Instant> in;
	if (n_eye == 0) {
		for (size_t k = 0; k < n_hand; k++) {
			in.push_back({0, he::pose_quat(hand[k]).toRotationMatrix()});
		}
		return in;
	}
	for (size_t k = 0; k < n_eye && n_hand; k++) {
		he_pose h;
		if (he_interp_pose(hand, n_hand, eye[k].t + d, max_gap_s, &h) == 0) {
			in.push_back({seg_of(seg, k), he::pose_quat(h).toRotationMatrix()});
		}
	}
	return in;
}

} // namespace

extern "C" int he_frame_fits(const he_pose *hand, size_t n_hand, const he_pose *eye, size_t n_eye,
                             const int *eye_segment, const he_result *r, double max_gap_s,
                             he_frame_fit *ret, size_t *ret_outliers)
{
	if (!r || (!ret && n_eye) || !(max_gap_s > 0) || r->status == HE_STATUS_FAILED ||
	    !(r->scale_m_per_eye_unit > 0) || !std::isfinite(r->scale_m_per_eye_unit) ||
	    !std::isfinite(r->time_offset_s)) {
		return -EINVAL;
	}
	std::string err;
	return he::capi_guard(err, "frame fits", [&]() {
		if (!check_input(hand, n_hand, eye, n_eye, eye_segment).empty()) {
			return -EINVAL;
		}
		Eigen::Vector4d q(r->q_marker_camera);
		if (!q.allFinite() || std::fabs(q.norm() - 1) > DIAG_QUAT_NORM_TOL ||
		    !Eigen::Vector3d(r->t_marker_camera_m).allFinite()) {
			return -EINVAL;
		}
		return frame_fits(hand, n_hand, eye, n_eye, eye_segment, *r, max_gap_s, ret,
		                  ret_outliers);
	});
}

extern "C" int he_offset_curve(const he_pose *hand, size_t n_hand, const he_pose *eye, size_t n_eye,
                               const int *eye_segment, double centre_s, double range_s,
                               double step_s, double max_gap_s, double *ret_lag_s, double *ret_ncc,
                               size_t cap, size_t *ret_n)
{
	if (!ret_n || (cap && (!ret_lag_s || !ret_ncc)) || !std::isfinite(centre_s) ||
	    !(range_s >= 0) || !(step_s > 0) || !std::isfinite(range_s) || !(max_gap_s > 0) ||
	    2 * range_s / step_s + 1 > CURVE_MAX_POINTS) {
		return -EINVAL;
	}
	std::string err;
	return he::capi_guard(err, "offset curve", [&]() {
		if (!check_input(hand, n_hand, eye, n_eye, eye_segment).empty()) {
			return -EINVAL;
		}
		std::vector<he_pose> ev(eye, eye + n_eye);
		std::vector<Interval> iv = eye_intervals(ev, eye_segment, max_gap_s);
		if (static_cast<int>(iv.size()) < he::OFFSET_MIN_INTERVALS) {
			return -ENODATA;
		}
		int need = std::max(he::OFFSET_MIN_INTERVALS,
		                    static_cast<int>(he::OFFSET_MIN_OVERLAP * iv.size()));
		size_t m = static_cast<size_t>(std::floor(2 * range_s / step_s + 1e-9)) + 1;
		size_t n = std::min(m, cap);
		for (size_t k = 0; k < n; k++) {
			double d = centre_s - range_s + k * step_s;
			ret_lag_s[k] = d;
			ret_ncc[k] = correlate(hand, n_hand, iv, d, max_gap_s, need);
		}
		*ret_n = n;
		return 0;
	});
}

extern "C" int he_angular_speeds(const he_pose *hand, size_t n_hand, const he_pose *eye,
                                 size_t n_eye, const int *eye_segment, double d, double max_gap_s,
                                 double *ret_t, double *ret_eye_dps, double *ret_hand_dps,
                                 size_t cap, size_t *ret_n)
{
	if (!ret_n || (cap && (!ret_t || !ret_eye_dps || !ret_hand_dps)) || !std::isfinite(d) ||
	    !(max_gap_s > 0)) {
		return -EINVAL;
	}
	std::string err;
	return he::capi_guard(err, "angular speeds", [&]() {
		if (!check_input(hand, n_hand, eye, n_eye, eye_segment).empty()) {
			return -EINVAL;
		}
		std::vector<he_pose> ev(eye, eye + n_eye);
		std::vector<Interval> iv = eye_intervals(ev, eye_segment, max_gap_s);
		if (iv.empty()) {
			return -ENODATA;
		}
		size_t n = std::min(iv.size(), cap);
		for (size_t k = 0; k < n; k++) {
			ret_t[k] = iv[k].t0;
			ret_eye_dps[k] = iv[k].speed * RAD2DEG;
			ret_hand_dps[k] = hand_speed(hand, n_hand, iv[k], d, max_gap_s) * RAD2DEG;
		}
		*ret_n = n;
		return 0;
	});
}

extern "C" int he_motion_axes(const he_pose *hand, size_t n_hand, const he_pose *eye, size_t n_eye,
                              const int *eye_segment, double d, double max_gap_s,
                              double min_angle_deg, unsigned seed, he_motion_axis *ret, size_t cap,
                              size_t *ret_n)
{
	if (!ret_n || (cap && !ret) || !std::isfinite(d) || !(max_gap_s > 0) ||
	    !(min_angle_deg >= 0 && min_angle_deg < 180)) {
		return -EINVAL;
	}
	std::string err;
	return he::capi_guard(err, "motion axes", [&]() {
		if (!check_input(hand, n_hand, eye, n_eye, eye_segment).empty()) {
			return -EINVAL;
		}
		std::vector<Instant> in =
		    axis_instants(hand, n_hand, eye, n_eye, eye_segment, d, max_gap_s);
		size_t n = 0;
		if (in.size() >= 2) {
			std::mt19937 rng(seed ^ 0xa8e5u);
			std::uniform_int_distribution<size_t> pick(0, in.size() - 1);
			long tries = static_cast<long>(cap) * AXES_TRIES_PER_AXIS;
			for (long t = 0; t < tries && n < cap; t++) {
				size_t i = pick(rng), j = pick(rng);
				if (i == j || in[i].seg != in[j].seg) {
					continue;
				}
				Eigen::Vector3d w = he::so3_log(in[i].R.transpose() * in[j].R);
				double ang = w.norm() * RAD2DEG;
				if (ang < min_angle_deg || ang == 0) {
					continue;
				}
				Eigen::Vector3d a = w.normalized();
				if (a.z() < 0) {
					a = -a;
				}
				ret[n].axis[0] = a.x();
				ret[n].axis[1] = a.y();
				ret[n].axis[2] = a.z();
				ret[n].angle_deg = ang;
				n++;
			}
		}
		*ret_n = n;
		return 0;
	});
}

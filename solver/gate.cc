// gate.cc: the quality gate. A result that passes may be published; one that
// does not is "rejected" with a reason a surgeon's assistant can act on. The
// checks run from what the recording lacks to what the fit shows, so that the
// first reason is the one to fix first. Limits come from he_solve_options
// (defaults and their derivation: he_solve_options_init, docs/gate.md); the
// residual limits follow the noise the streams themselves show (stream_noise
// below, the prediction in residual.cc).
#include <cmath>
#include <cstdarg>
#include <cstdio>

#include "pipeline.hh"
#include "robust.hh"

namespace
{

// The dominant rotation axis within this angle of the optical axis means the
// scope was only turned about its own axis (a forward-viewing scope's shaft
// and optical axis agree).
const double GATE_OWN_AXIS_DEG = 30;

// Samples of the divided difference: 5 annihilate cubics (hand-held motion
// over 4 frame intervals is cubic to far below the noise; docs/gate.md).
const int NOISE_WINDOW = 5;
// Fewest windows for a noise estimate (the MAD of 30 normal values is within
// 25 % of sigma with 90 % probability).
const int NOISE_MIN_WINDOWS = 30;

__attribute__((format(printf, 2, 3))) void reject(he_result *r, const char *fmt, ...)
{
	r->status = HE_STATUS_REJECTED;
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(r->reason, sizeof(r->reason), fmt, ap);
	va_end(ap);
}

// Robust variance of values around 0-mean noise: (1.4826 MAD)^2.
double robust_var(const std::vector<double> &v)
{
	double med = he::median_of(v);
	std::vector<double> dev;
	dev.reserve(v.size());
	for (double x : v) {
		dev.push_back(std::fabs(x - med));
	}
	double s = he::MAD_TO_SIGMA * he::median_of(dev);
	return s * s;
}

// Movements enough to tell the rotation amount and the axes apart (a
// recording that turns about one axis has few distinct movements: its count
// must not hide its real cause behind "record longer").
const int GATE_MIN_MOVES_FOR_AXES = 3;

// The motion checks: two axes, enough rotation, enough movements. The axes
// come first: a recording turned far about one axis has few distinct
// movements, of a small median rotation once the axial selection has
// taken one per axis cell, and would otherwise be told to rotate more or
// record longer; the axes of small rotations scatter with the noise, so a
// recording that only moves too little passes this check and fails the next.
bool gate_motion(const he_solve_options &o, const he::MotionStats &ms, he_result *r)
{
	bool axes_known = ms.n >= GATE_MIN_MOVES_FOR_AXES;
	if (r->pairs_used < o.gate_min_pairs && !axes_known) {
		reject(r,
		       "only %d usable movements (need %d): record longer, keeping the scope "
		       "tracked and the scene in view",
		       r->pairs_used, o.gate_min_pairs);
		return false;
	}
	if (ms.axis_spread_deg < o.gate_min_axis_angle_deg) {
		const char *fmt =
		    he::gate_own_axis(ms)
		        ? "rotation about one axis only (the scope's own axis; axes spread "
		          "%.1f deg, need %.0f deg): also tilt the scope sideways about a "
		          "second axis"
		        : "rotation about one axis only (axes spread %.1f deg, need %.0f "
		          "deg): rotate the scope about a second axis, e.g. about its own "
		          "axis";
		reject(r, fmt, ms.axis_spread_deg, o.gate_min_axis_angle_deg);
		return false;
	}
	if (ms.median_rot_deg < o.gate_min_rot_deg) {
		reject(r,
		       "too little rotation (median movement %.1f deg, need %.0f deg): tilt the "
		       "scope further between views",
		       ms.median_rot_deg, o.gate_min_rot_deg);
		return false;
	}
	if (r->pairs_used < o.gate_min_pairs) {
		reject(r,
		       "only %d usable movements (need %d): record longer, keeping the scope "
		       "tracked and the scene in view",
		       r->pairs_used, o.gate_min_pairs);
		return false;
	}
	return true;
}

// The fit checks: residuals and uncertainty within their limits.
void gate_fit(const he_solve_options &o, he_result *r)
{
	he::gate_residual_limits(o, r);
	if (r->residual_rot_deg > r->residual_limit_rot_deg) {
		reject(r,
		       "hand and eye rotations disagree (residual %.2f deg > %.2f deg; the "
		       "streams' own noise explains %.2f): check that the camera head is tight "
		       "on the scope and that video and tracker are of the same recording",
		       r->residual_rot_deg, r->residual_limit_rot_deg, r->residual_pred_rot_deg);
		return;
	}
	if (r->residual_trans_rel > r->residual_limit_trans_rel) {
		reject(r,
		       "hand and eye translations disagree (relative residual %.2f > %.2f; the "
		       "streams' own noise explains %.2f): check the camera head and the video, "
		       "and record again",
		       r->residual_trans_rel, r->residual_limit_trans_rel,
		       r->residual_pred_trans_rel);
		return;
	}
	he::gate_sigma(o, r);
}

} // namespace

namespace he
{

double StreamNoise::rot_sigma_deg() const
{
	return std::sqrt(rot_var / 3) * 180 / M_PI;
}

double StreamNoise::pos_sigma() const
{
	return std::sqrt(pos_var / 3);
}

StreamNoise stream_noise(const std::vector<he_pose> &p, double max_gap_s)
{
	StreamNoise sn;
	const int h = NOISE_WINDOW / 2;
	std::vector<double> er[3], ep[3];
	for (size_t k = h; k + h < p.size(); k++) {
		bool gap = false;
		for (size_t i = k - h; i < k + h && !gap; i++) {
			gap = !(p[i + 1].t - p[i].t <= max_gap_s) || !(p[i + 1].t > p[i].t);
		}
		if (gap) {
			continue;
		}
		// Divided-difference weights w_i = 1 / prod_{j != i} (t_i - t_j): the
		// combination vanishes on every polynomial of degree < 4; divided by
		// |w| the noise keeps its own variance.
		double w[NOISE_WINDOW], norm = 0;
		for (int i = 0; i < NOISE_WINDOW; i++) {
			double prod = 1;
			for (int j = 0; j < NOISE_WINDOW; j++) {
				if (j != i) {
					prod *= p[k - h + i].t - p[k - h + j].t;
				}
			}
			w[i] = 1 / prod;
			norm += w[i] * w[i];
		}
		norm = std::sqrt(norm);
		Eigen::Matrix3d Rk = pose_quat(p[k]).toRotationMatrix().transpose();
		Eigen::Vector3d dr = Eigen::Vector3d::Zero(), dp = Eigen::Vector3d::Zero();
		for (int i = 0; i < NOISE_WINDOW; i++) {
			const he_pose &q = p[k - h + i];
			dr += w[i] / norm * so3_log(Rk * pose_quat(q).toRotationMatrix());
			dp += w[i] / norm * Eigen::Vector3d(q.p[0], q.p[1], q.p[2]);
		}
		if (!dr.allFinite() || !dp.allFinite()) {
			continue;
		}
		for (int a = 0; a < 3; a++) {
			er[a].push_back(dr[a]);
			ep[a].push_back(dp[a]);
		}
	}
	sn.windows = static_cast<int>(er[0].size());
	if (sn.windows < NOISE_MIN_WINDOWS) {
		return sn;
	}
	for (int a = 0; a < 3; a++) {
		sn.rot_var += robust_var(er[a]);
		sn.pos_var += robust_var(ep[a]);
	}
	sn.ok = true;
	return sn;
}

void gate_residual_limits(const he_solve_options &o, he_result *r)
{
	double k = o.gate_residual_noise_factor;
	r->residual_limit_rot_deg =
	    std::fmax(o.gate_max_residual_rot_deg, k > 0 ? k * r->residual_pred_rot_deg : 0);
	r->residual_limit_trans_rel =
	    std::fmax(o.gate_max_residual_trans_rel, k > 0 ? k * r->residual_pred_trans_rel : 0);
}

void gate_sigma(const he_solve_options &o, he_result *r)
{
	if (r->sigma_rot_deg > o.gate_max_sigma_rot_deg) {
		reject(r,
		       "rotation too uncertain (sigma %.2f deg > %.2f deg): record longer, tilting "
		       "the scope more about two axes",
		       r->sigma_rot_deg, o.gate_max_sigma_rot_deg);
		return;
	}
	if (r->sigma_trans_mm > o.gate_max_sigma_trans_mm) {
		reject(r,
		       "translation too uncertain (sigma %.1f mm > %.1f mm): record longer, with "
		       "larger tilts about two axes",
		       r->sigma_trans_mm, o.gate_max_sigma_trans_mm);
	}
}

bool gate_own_axis(const MotionStats &ms)
{
	return std::fabs(ms.dominant_axis_eye.z()) > std::cos(GATE_OWN_AXIS_DEG * M_PI / 180);
}

bool gate_motion_ok(const he_solve_options &o, const MotionStats &ms, he_result *r)
{
	return gate_motion(o, ms, r);
}

void gate_apply(const he_solve_options &o, const MotionStats &ms, he_result *r)
{
	if (r->status != HE_STATUS_OK) {
		return;
	}
	if (!gate_motion(o, ms, r)) {
		return;
	}
	gate_fit(o, r);
}

} // namespace he

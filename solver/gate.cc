// gate.cc: the quality gate. A result that passes may be published; one that
// does not is "rejected" with a reason a surgeon's assistant can act on. The
// checks run from what the recording lacks to what the fit shows, so that the
// first reason is the one to fix first. Limits come from he_solve_options
// (defaults and their derivation: he_solve_options_init, README).
#include <cmath>
#include <cstdio>

#include "pipeline.hh"

namespace
{

// The dominant rotation axis within this angle of the optical axis means the
// scope was only turned about its own axis (a forward-viewing scope's shaft
// and optical axis agree).
const double GATE_OWN_AXIS_DEG = 30;

void reject(he_result *r, const char *fmt, double a, double b)
{
	r->status = HE_STATUS_REJECTED;
	snprintf(r->reason, sizeof(r->reason), fmt, a, b);
}

// The motion checks: enough movements, enough rotation, two axes.
bool gate_motion(const he_solve_options &o, const he::MotionStats &ms, he_result *r)
{
	if (r->pairs_used < o.gate_min_pairs) {
		reject(r,
		       "only %.0f usable movements (need %.0f): record longer, keeping the scope "
		       "tracked and the scene in view",
		       r->pairs_used, o.gate_min_pairs);
		return false;
	}
	if (ms.median_rot_deg < o.gate_min_rot_deg) {
		reject(r,
		       "too little rotation (median movement %.1f deg, need %.0f deg): tilt the "
		       "scope further between views",
		       ms.median_rot_deg, o.gate_min_rot_deg);
		return false;
	}
	if (ms.axis_spread_deg < o.gate_min_axis_angle_deg) {
		double c = std::fabs(ms.dominant_axis_eye.z());
		const char *fmt =
		    c > std::cos(GATE_OWN_AXIS_DEG * M_PI / 180)
		        ? "rotation about one axis only (the scope's own axis; axes spread "
		          "%.1f deg, need %.0f deg): also tilt the scope sideways about a "
		          "second axis"
		        : "rotation about one axis only (axes spread %.1f deg, need %.0f "
		          "deg): rotate the scope about a second axis, e.g. about its own "
		          "axis";
		reject(r, fmt, ms.axis_spread_deg, o.gate_min_axis_angle_deg);
		return false;
	}
	return true;
}

// The fit checks: residuals and uncertainty within their limits.
void gate_fit(const he_solve_options &o, he_result *r)
{
	if (r->residual_rot_deg > o.gate_max_residual_rot_deg) {
		reject(r,
		       "hand and eye rotations disagree (residual %.2f deg > %.2f deg): check that "
		       "the camera head is tight on the scope and record again",
		       r->residual_rot_deg, o.gate_max_residual_rot_deg);
		return;
	}
	if (r->residual_trans_rel > o.gate_max_residual_trans_rel) {
		reject(r,
		       "hand and eye translations disagree (relative residual %.2f > %.2f): "
		       "check the camera head and the video, and record again",
		       r->residual_trans_rel, o.gate_max_residual_trans_rel);
		return;
	}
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

} // namespace

namespace he
{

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

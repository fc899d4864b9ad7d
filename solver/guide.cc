// guide.cc: guidance while collecting (he_guide). The criteria are the
// calibration's own: the movements he_solve's VQ selection would pick from the
// window, judged by the motion part of its quality gate (gate.cc), in the same
// order, so that "enough motion" means the gate would not refuse the window
// for its motion. The eye's movements are the hand's mapped through X,
// B = X^-1 A X, which is what the eye stream shows when the SfM is exact.
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <exception>

#include "pipeline.hh"

namespace
{

// Camera positions compared pairwise for the baseline (evenly picked).
const size_t BASELINE_SAMPLES = 200;
// Most samples of a window (a rate or a span beyond this is refused).
const double GUIDE_MAX_SAMPLES = 1e6;

const char *hint_text(int hint)
{
	switch (hint) {
	case HE_GUIDE_NO_POSES:
		return "no tracked poses: bring the scope's target into the tracker's view";
	case HE_GUIDE_KEEP_TRACKED:
		return "keep the scope's target in the tracker's view";
	case HE_GUIDE_KEEP_MOVING:
		return "keep moving the scope";
	case HE_GUIDE_SECOND_AXIS:
		return "rotate the scope about a second axis";
	case HE_GUIDE_OWN_AXIS:
		return "rotate the scope about its own axis";
	case HE_GUIDE_TILT_SIDEWAYS:
		return "tilt the scope sideways";
	case HE_GUIDE_TILT_FURTHER:
		return "tilt the scope further";
	case HE_GUIDE_MOVE_SIDEWAYS:
		return "move the scope sideways";
	default:
		return "enough motion: calibrate now";
	}
}

double ratio(double have, double need)
{
	if (!(need > 0)) {
		return 1;
	}
	return std::clamp(have / need, 0.0, 1.0);
}

// Largest distance between two camera centres (metres).
double baseline(const std::vector<he::Rigid> &cams)
{
	size_t n = cams.size(), stride = n > BASELINE_SAMPLES ? n / BASELINE_SAMPLES : 1;
	double best = 0;
	for (size_t i = 0; i < n; i += stride) {
		for (size_t j = i + stride; j < n; j += stride) {
			best = std::max(best, (cams[j].t - cams[i].t).norm());
		}
	}
	return best;
}

void guide(const he_pose *hand, size_t n, double sample_hz, double tracked_fraction,
           double min_tracked_fraction, double min_baseline_m, const he_pose *x,
           const he_solve_options &o, he_guidance *g)
{
	he::Rigid X = x ? he::pose_rigid(*x) : he::Rigid{};
	he::Assoc as;
	double dt = 1 / sample_hz;
	for (double t = n ? hand[0].t : 0; n > 0 && t <= hand[n - 1].t; t += dt) {
		he_pose h;
		if (he_interp_pose(hand, n, t, o.max_gap_s, &h) != 0) {
			continue;
		}
		he::Rigid H = he::pose_rigid(h);
		as.hand.push_back(H);
		as.eye.push_back(he::rigid_compose(H, X));
		as.t.push_back(t);
		as.eye_index.push_back(static_cast<int>(as.t.size()) - 1);
	}
	he::Selection sel = he::select_vq(as, o.max_pairs, o.seed);
	he::MotionStats ms = he::motion_stats(sel.moves);
	g->pairs = static_cast<int>(sel.moves.size());
	g->median_rot_deg = ms.median_rot_deg;
	g->axis_spread_deg = ms.axis_spread_deg;
	g->baseline_mm = baseline(as.eye) * 1000;
	g->tracked_fraction = tracked_fraction;
	g->progress = std::min({ratio(tracked_fraction, min_tracked_fraction),
	                        ratio(g->pairs, o.gate_min_pairs),
	                        ratio(ms.axis_spread_deg, o.gate_min_axis_angle_deg),
	                        ratio(ms.median_rot_deg, o.gate_min_rot_deg),
	                        ratio(g->baseline_mm / 1000, min_baseline_m)});

	// The gate's order (gate_motion): movements when too few to tell the axes,
	// then the axes, the rotation, the movements; then the parallax.
	bool axes_known = ms.n >= 3;
	if (as.hand.empty()) {
		g->hint = HE_GUIDE_NO_POSES;
	} else if (tracked_fraction < min_tracked_fraction) {
		g->hint = HE_GUIDE_KEEP_TRACKED;
	} else if (g->pairs < o.gate_min_pairs && !axes_known) {
		g->hint = HE_GUIDE_KEEP_MOVING;
	} else if (ms.axis_spread_deg < o.gate_min_axis_angle_deg) {
		g->hint = !x                      ? HE_GUIDE_SECOND_AXIS
		          : he::gate_own_axis(ms) ? HE_GUIDE_TILT_SIDEWAYS
		                                  : HE_GUIDE_OWN_AXIS;
	} else if (ms.median_rot_deg < o.gate_min_rot_deg) {
		g->hint = HE_GUIDE_TILT_FURTHER;
	} else if (g->pairs < o.gate_min_pairs) {
		g->hint = HE_GUIDE_KEEP_MOVING;
	} else if (g->baseline_mm / 1000 < min_baseline_m) {
		g->hint = HE_GUIDE_MOVE_SIDEWAYS;
	} else {
		g->hint = HE_GUIDE_ENOUGH;
	}
	if (g->hint != HE_GUIDE_ENOUGH) {
		g->progress = std::min(g->progress, 0.99);
	}
	snprintf(g->text, sizeof(g->text), "%s", hint_text(g->hint));
}

} // namespace

extern "C" int he_guide(const he_pose *hand, size_t n, double sample_hz, double tracked_fraction,
                        double min_tracked_fraction, double min_baseline_m, const he_pose *x,
                        const he_solve_options *o, he_guidance *ret)
{
	if ((!hand && n > 0) || !ret || !(sample_hz > 0) || !std::isfinite(sample_hz) ||
	    !std::isfinite(tracked_fraction) || !std::isfinite(min_tracked_fraction) ||
	    !std::isfinite(min_baseline_m) || min_baseline_m < 0) {
		return -EINVAL;
	}
	for (size_t i = 1; i < n; i++) {
		if (!(hand[i].t > hand[i - 1].t)) {
			return -EINVAL;
		}
	}
	// a window of minutes at a frame rate is thousands of samples: millions
	// mean a rate or a span that is not a window's
	if (n > 1 && (hand[n - 1].t - hand[0].t) * sample_hz > GUIDE_MAX_SAMPLES) {
		return -EINVAL;
	}
	he_solve_options def;
	he_solve_options_init(&def);
	try {
		he_guidance g = {};
		guide(hand, n, sample_hz, tracked_fraction, min_tracked_fraction, min_baseline_m, x,
		      o ? *o : def, &g);
		*ret = g;
		return 0;
	} catch (const std::bad_alloc &) {
		return -ENOMEM;
	} catch (const std::exception &) {
		return -EINVAL;
	}
}

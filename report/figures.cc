// figures.cc: the report's sections: the verdict, the result with its
// quality checks and sigma, and the four figures (paths through X,
// per-frame residuals, the time-offset correlation, the rotation axes).
// Every figure either draws its data or says why it cannot.
#include <algorithm>
#include <cmath>
#include <cstring>

#include "report/report_private.hh"
#include "report/svg.hh"

namespace rep
{

namespace
{

const double FIG_W = 960; // viewBox width of every figure, pixels
const double RAD2DEG = 180 / M_PI;
const char *const C_MISSING = "#7b3fa0"; // frames SfM did not register
const char *const C_SEGMENT = "#555555"; // segment boundaries
const char *const C_FRAME = "#2b2b2b";   // a frame's residual
// Rotation-angle bins of the axes figure and their colours (light: small
// rotations, whose axes the noise moves most).
const double AXIS_BIN_DEG[2] = {15, 45};
const char *const AXIS_BIN_COLOR[3] = {"#9ecae1", "#4292c6", "#08306b"};
// A y range is cut at this multiple of the inliers' largest value when
// outliers would squash them; those beyond are drawn at the top edge.
const double OFF_SCALE_FACTOR = 1.25;
// Histogram bins of rotation angles, degrees.
const double HIST_BIN_DEG = 5;

const char *status_word(int st)
{
	return st == HE_STATUS_OK ? "ok" : st == HE_STATUS_REJECTED ? "rejected" : "failed";
}

double rel_t(const Data &D, double t)
{
	return t - D.t0;
}

std::string deg_sym(double v, int dec)
{
	return std::isfinite(v) ? fmt("%.*f\u00b0", dec, v) : std::string("\u221e");
}

// ------------------------------------------------------------ checks

struct Check {
	std::string label;
	double value, limit;
	bool at_least; // the value must be >= limit (else <=)
	std::string unit;
	int decimals;
	bool available;
};

std::vector<Check> checks(const Data &D)
{
	const he_result &r = D.r;
	const he_solve_options &o = D.o;
	bool computed = D.has_x;
	bool motion = r.status != HE_STATUS_FAILED; // the motion gate ran
	std::vector<Check> c = {
	    {"Movements used", (double)r.pairs_used, (double)o.gate_min_pairs, true, "", 0, motion},
	    {"Median rotation of the movements", r.motion_rot_deg, o.gate_min_rot_deg, true,
	     "\u00b0", 1, motion},
	    {"Spread of the rotation axes", r.motion_axis_spread_deg, o.gate_min_axis_angle_deg,
	     true, "\u00b0", 1, motion},
	    {"Residual rotation error", r.residual_rot_deg, o.gate_max_residual_rot_deg, false,
	     "\u00b0", 2, computed},
	    {"Residual translation error", 100 * r.residual_trans_rel,
	     100 * o.gate_max_residual_trans_rel, false, " %", 1, computed},
	    {"Uncertainty \u03c3 of the rotation", r.sigma_rot_deg, o.gate_max_sigma_rot_deg, false,
	     "\u00b0", 3, computed},
	    {"Uncertainty \u03c3 of the translation", r.sigma_trans_mm, o.gate_max_sigma_trans_mm,
	     false, " mm", 2, computed},
	};
	if (o.time_offset_auto) {
		c.push_back({"Time offset correlation peak", r.time_offset_peak, MIN_PEAK, true, "",
		             3, computed && r.time_offset_peak != 0});
	}
	return c;
}

bool passes(const Check &c)
{
	return c.at_least ? c.value >= c.limit : c.value <= c.limit;
}

std::string checks_svg(const Data &D)
{
	const double ROW = 34, LABEL_W = 300, BAR_W = 380, TOP = 8;
	std::vector<Check> cs = checks(D);
	double h = TOP + ROW * cs.size() + 10;
	std::string o = svg_open("checks", FIG_W, h, "Quality checks of the calibration");
	for (size_t k = 0; k < cs.size(); k++) {
		const Check &c = cs[k];
		double y = TOP + ROW * k;
		o += fmt("<text x=\"4\" y=\"%.1f\" font-size=\"14\">%s</text>", y + 21,
		         esc(c.label).c_str());
		double x0 = LABEL_W;
		o += fmt(
		    "<rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"20\" fill=\"#f0f0f0\"/>",
		    x0, y + 6, BAR_W);
		if (!c.available) {
			o += fmt("<text x=\"%.1f\" y=\"%.1f\" font-size=\"13\" fill=\"#666\">not "
			         "computed</text>",
			         x0 + BAR_W + 12, y + 21);
			continue;
		}
		double full = std::max(2 * c.limit, std::isfinite(c.value) ? 1.05 * c.value : 0);
		full = full > 0 ? full : 1;
		double v = std::isfinite(c.value) ? std::min(c.value, full) : full;
		bool ok = passes(c);
		o += fmt("<rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"20\" fill=\"%s\"/>",
		         x0, y + 6, BAR_W * v / full, ok ? C_GOOD : C_BAD);
		double lx = x0 + BAR_W * c.limit / full;
		o += fmt("<path d=\"M%.1f %.1fV%.1f\" stroke=\"#000\" stroke-width=\"2.5\"/>", lx,
		         y + 2, y + 30);
		std::string val = std::isfinite(c.value)
		                      ? fmt("%.*f%s", c.decimals, c.value, c.unit.c_str())
		                      : std::string("\u221e");
		o += fmt("<text x=\"%.1f\" y=\"%.1f\" font-size=\"14\" fill=\"%s\" "
		         "font-weight=\"bold\">%s %s</text>",
		         x0 + BAR_W + 12, y + 21, ok ? C_GOOD : C_BAD, ok ? "\u2713" : "\u2717",
		         esc(val).c_str());
		o += fmt("<text x=\"%.1f\" y=\"%.1f\" font-size=\"13\" fill=\"#333\">needs %s "
		         "%.*f%s</text>",
		         x0 + BAR_W + 130, y + 21, c.at_least ? "\u2265" : "\u2264", c.decimals,
		         c.limit, esc(c.unit).c_str());
	}
	return o + svg_close();
}

// ------------------------------------------------------------ result table

std::string row(const std::string &k, const std::string &v)
{
	return "<tr><th>" + esc(k) + "</th><td>" + v + "</td></tr>\n";
}

std::string rotation_text(const he_result &r)
{
	const double *q = r.q_marker_camera;
	double s = std::sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
	double ang = 2 * std::atan2(s, q[0]) * RAD2DEG;
	std::string axis =
	    s > 0 ? fmt("(%.3f, %.3f, %.3f)", q[1] / s, q[2] / s, q[3] / s) : std::string("(none)");
	return fmt("%.2f\u00b0 about the axis %s; quaternion [w x y z] = [%.6f, %.6f, %.6f, "
	           "%.6f]; \u03c3 %s",
	           ang, axis.c_str(), q[0], q[1], q[2], q[3], deg_sym(r.sigma_rot_deg, 3).c_str());
}

std::string matrix_text(const he_result &r)
{
	std::string m = "<pre class=\"matrix\">";
	for (int i = 0; i < 4; i++) {
		for (int j = 0; j < 4; j++) {
			m += fmt(j < 3 ? "%10.6f " : "%11.6f", r.T_marker_camera[i][j]);
		}
		m += "\n";
	}
	return m + "</pre>";
}

std::string refine_text(const he_result &r)
{
	if (r.refined) {
		double ro_ms = r.refine_readout_s * 1e3;
		ro_ms = std::fabs(ro_ms) < 0.05 ? 0 : ro_ms; // not "-0.0" for a global shutter
		return esc(fmt("applied: X moved %.3f\u00b0 and %.2f mm; reprojection RMS %.2f px; "
		               "focal length %.1f px; rolling-shutter readout %.1f ms; %d frames, "
		               "%d observations",
		               r.refine_shift_deg, r.refine_shift_mm, r.refine_rms_px,
		               r.refine_f_px, ro_ms, r.refine_frames, r.refine_observations));
	}
	return r.refine_note[0] ? esc(std::string("not applied: ") + r.refine_note)
	                        : std::string("not run");
}

std::string details_rows(const Data &D)
{
	std::string o;
	const char *p = D.in->details;
	while (p && *p) {
		const char *e = strchr(p, '\n');
		std::string line(p, e ? e - p : strlen(p));
		size_t colon = line.find(": ");
		if (!line.empty() && colon != std::string::npos) {
			o += row(line.substr(0, colon), esc(line.substr(colon + 2)));
		} else if (!line.empty()) {
			o += row("Note", esc(line));
		}
		p = e ? e + 1 : nullptr;
	}
	return o;
}

std::string result_table(const Data &D)
{
	const he_result &r = D.r;
	std::string t = "<table class=\"result\">\n";
	t += row("Status", "<b>" + std::string(status_word(r.status)) + "</b>");
	t += row("Reason", r.reason[0] ? "<b>" + esc(r.reason) + "</b>" : "none");
	t += row("Method", esc(r.method));
	if (D.has_x) {
		t += row("Rotation of X = T_marker_camera", esc(rotation_text(r)));
		t += row("Translation of X",
		         esc(fmt("(%.2f, %.2f, %.2f) mm, length %.1f mm; \u03c3 %.2f mm",
		                 1e3 * r.t_marker_camera_m[0], 1e3 * r.t_marker_camera_m[1],
		                 1e3 * r.t_marker_camera_m[2],
		                 1e3 * std::sqrt(r.t_marker_camera_m[0] * r.t_marker_camera_m[0] +
		                                 r.t_marker_camera_m[1] * r.t_marker_camera_m[1] +
		                                 r.t_marker_camera_m[2] * r.t_marker_camera_m[2]),
		                 r.sigma_trans_mm)));
		t += row("T_marker_camera (metres)", matrix_text(r));
		t += row("Scale", esc(fmt("%.6g m per eye unit, \u03c3 %.2f %%",
		                          r.scale_m_per_eye_unit, 100 * r.sigma_scale_rel)));
	}
	t += row("Time offset",
	         esc(fmt("%.2f ms, \u03c3 %.2f ms (a camera time t is the tracker's t + offset)%s",
	                 1e3 * r.time_offset_s, 1e3 * r.sigma_time_offset_s,
	                 D.o.time_offset_auto ? "" : "; fixed, not estimated")));
	if (D.has_x) {
		t += row("Residuals (Sect. 5)",
		         esc(fmt("%.3f\u00b0 rotation, %.1f %% translation, over %d random "
		                 "movements (%d gross outliers left out)",
		                 r.residual_rot_deg, 100 * r.residual_trans_rel, r.residual_pairs,
		                 r.residual_excluded)));
	}
	t += row("Pairs", esc(fmt("%d used; %d eye poses rejected as outliers by the solver; %d "
	                          "eye poses without a tracker pose",
	                          r.pairs_used, r.outliers, r.hand_refused)));
	if (r.t_last > r.t_first) {
		t += row("Window (camera clock)", esc(fmt("%.3f \u2013 %.3f s (%.2f s)", r.t_first,
		                                          r.t_last, r.t_last - r.t_first)));
	}
	t += row("Bundle adjustment with the tracker", refine_text(r));
	t += row("Computed in", esc(fmt("%.0f ms", r.elapsed_ms)));
	t += details_rows(D);
	return t + "</table>\n";
}

// ------------------------------------------------------------ paths

struct PathData {
	std::vector<double> hx, hy, hz, ex, ey, ez; // mm about the centre, NaN breaks
	std::vector<double> ox, oy, oz;             // outliers (camera path)
};

PathData path_data(const Data &D)
{
	PathData p;
	double c[3] = {0, 0, 0};
	size_t n = 0;
	for (const he_frame_fit &f : D.fits) {
		if (f.cls != HE_FRAME_NO_HAND) {
			for (int i = 0; i < 3; i++) {
				c[i] += f.p_hand[i];
			}
			n++;
		}
	}
	for (int i = 0; i < 3; i++) {
		c[i] /= n ? n : 1;
	}
	int last_seg = D.fits.empty() ? 0 : D.fits.front().segment;
	for (const he_frame_fit &f : D.fits) {
		bool h = f.cls != HE_FRAME_NO_HAND,
		     e = f.cls == HE_FRAME_USED || f.cls == HE_FRAME_OUTLIER;
		if (f.segment != last_seg) {
			p.ex.push_back(NAN), p.ey.push_back(NAN), p.ez.push_back(NAN);
			last_seg = f.segment;
		}
		p.hx.push_back(h ? 1e3 * (f.p_hand[0] - c[0]) : NAN);
		p.hy.push_back(h ? 1e3 * (f.p_hand[1] - c[1]) : NAN);
		p.hz.push_back(h ? 1e3 * (f.p_hand[2] - c[2]) : NAN);
		p.ex.push_back(e ? 1e3 * (f.p_eye[0] - c[0]) : NAN);
		p.ey.push_back(e ? 1e3 * (f.p_eye[1] - c[1]) : NAN);
		p.ez.push_back(e ? 1e3 * (f.p_eye[2] - c[2]) : NAN);
		if (f.cls == HE_FRAME_OUTLIER) {
			p.ox.push_back(p.ex.back()), p.oy.push_back(p.ey.back());
			p.oz.push_back(p.ez.back());
		}
	}
	return p;
}

// The marker's own positions (no X): what a failed calibration still shows.
PathData marker_path(const Data &D)
{
	PathData p;
	const he_pose *h = D.in->hand;
	double c[3] = {0, 0, 0};
	for (size_t k = 0; k < D.in->n_hand; k++) {
		for (int i = 0; i < 3; i++) {
			c[i] += h[k].p[i] / D.in->n_hand;
		}
	}
	for (size_t k = 0; k < D.in->n_hand; k++) {
		p.hx.push_back(1e3 * (h[k].p[0] - c[0]));
		p.hy.push_back(1e3 * (h[k].p[1] - c[1]));
		p.hz.push_back(1e3 * (h[k].p[2] - c[2]));
	}
	return p;
}

std::string paths_panel(const PathData &p, bool top, const std::string &id, double x, bool camera)
{
	const std::vector<double> &hb = top ? p.hy : p.hz, &eb = top ? p.ey : p.ez,
	                          &ob = top ? p.oy : p.oz;
	Panel pn(x, 0, FIG_W / 2, 430,
	         top ? "Seen along the tracker's z axis" : "Seen along the tracker's y axis");
	Range rx = span_union(span_of(p.hx, 0.05), span_of(p.ex, 0.05));
	Range ry = span_union(span_of(hb, 0.05), span_of(eb, 0.05));
	pn.xaxis(rx, "tracker x (mm, about the path's centre)");
	pn.yaxis(ry, top ? "tracker y (mm)" : "tracker z (mm)");
	pn.equal_aspect();
	Style hs{C_TRACKER, 2.0};
	pn.line(p.hx, hb, hs);
	if (camera) {
		pn.line(p.ex, eb, Style{C_CAMERA, 1.6, "5 3"});
		pn.marks(p.ox, ob, Style{C_OUTLIER, 2.0, "", 4, Mark::CROSS});
	}
	for (size_t k = 0; k < p.hx.size(); k++) {
		if (std::isfinite(p.hx[k]) && std::isfinite(hb[k])) {
			pn.marks({p.hx[k]}, {hb[k]}, Style{"#000", 1, "", 4, Mark::DOT});
			break;
		}
	}
	return pn.render(id);
}

// ------------------------------------------------------------ residuals

struct ResSeries {
	std::vector<double> ut, uv, ot, ov, ft, fv; // used, outliers, outliers off scale
};

ResSeries res_series(const Data &D, bool rot, double *ret_top)
{
	ResSeries s;
	double imax = 0, amax = 0;
	for (const he_frame_fit &f : D.fits) {
		double v = rot ? f.rot_deg : f.trans_mm;
		if (f.cls == HE_FRAME_USED) {
			imax = std::max(imax, v);
		}
		if (f.cls == HE_FRAME_USED || f.cls == HE_FRAME_OUTLIER) {
			amax = std::max(amax, v);
		}
	}
	double top = amax > OFF_SCALE_FACTOR * imax * 1.5 && imax > 0 ? OFF_SCALE_FACTOR * imax
	                                                              : 1.08 * amax;
	top = top > 0 ? top : 1;
	for (const he_frame_fit &f : D.fits) {
		double v = rot ? f.rot_deg : f.trans_mm, t = rel_t(D, f.t);
		if (f.cls == HE_FRAME_USED) {
			s.ut.push_back(t), s.uv.push_back(v);
		} else if (f.cls == HE_FRAME_OUTLIER && v <= top) {
			s.ot.push_back(t), s.ov.push_back(v);
		} else if (f.cls == HE_FRAME_OUTLIER) {
			s.ft.push_back(t), s.fv.push_back(0.96 * top);
		}
	}
	*ret_top = top;
	return s;
}

double median(std::vector<double> v)
{
	if (v.empty()) {
		return NAN;
	}
	std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
	return v[v.size() / 2];
}

std::string residual_panel(const Data &D, bool rot, double y, Range tr)
{
	double top = 1;
	ResSeries s = res_series(D, rot, &top);
	Panel pn(0, y, FIG_W, 250,
	         rot ? "Rotation: angle between the tracker's and the camera's orientation"
	             : "Translation: distance between the tracker's and the camera's position");
	pn.xaxis(tr, "time since the first frame (s)");
	pn.yaxis(Range{0, top}, rot ? "rotation error (\u00b0)" : "position error (mm)");
	std::vector<double> nh, miss;
	int seg = D.fits.empty() ? 0 : D.fits.front().segment;
	for (const he_frame_fit &f : D.fits) {
		if (f.cls == HE_FRAME_NO_HAND || f.cls == HE_FRAME_NO_FIT) {
			nh.push_back(rel_t(D, f.t));
		}
		if (f.segment != seg) {
			pn.vline(rel_t(D, f.t), Style{C_SEGMENT, 1.2, "6 3"},
			         fmt("segment %d", f.segment));
			seg = f.segment;
		}
	}
	for (size_t k = 0; k < D.in->n_eye_missing; k++) {
		miss.push_back(rel_t(D, D.in->eye_missing_t[k]));
	}
	double med = median(s.uv);
	pn.hline(med, Style{C_MUTED, 1.2, "4 3"},
	         rot ? fmt("median %.3f\u00b0", med) : fmt("median %.2f mm", med));
	pn.marks(s.ut, s.uv, Style{C_FRAME, 1, "", 2.4, Mark::DOT});
	pn.marks(s.ot, s.ov, Style{C_OUTLIER, 2, "", 4.5, Mark::CROSS});
	pn.marks(s.ft, s.fv, Style{C_OUTLIER, 1, "", 5, Mark::TRIANGLE});
	pn.bottom_ticks(nh, Style{C_MUTED, 1.5, "", 5});
	pn.bottom_ticks(miss, Style{C_MISSING, 1.5, "", 5});
	return pn.render(rot ? "clip-res-rot" : "clip-res-pos");
}

// ------------------------------------------------------------ axes

std::string axes_disc(const Data &D, double cx, double cy, double R)
{
	std::string o;
	o += fmt("<text x=\"%.1f\" y=\"18\" font-size=\"14\" font-weight=\"bold\">Rotation axes "
	         "in the marker frame</text>",
	         cx - R);
	o += fmt("<circle cx=\"%.1f\" cy=\"%.1f\" r=\"%.1f\" fill=\"#fff\" stroke=\"#333\"/>", cx,
	         cy, R);
	for (double th : {30.0, 60.0}) {
		double rho = R * std::sqrt(1 - std::cos(th / RAD2DEG));
		o += fmt(
		    "<circle cx=\"%.1f\" cy=\"%.1f\" r=\"%.1f\" fill=\"none\" stroke=\"#d0d0d0\" "
		    "stroke-dasharray=\"3 3\"/>",
		    cx, cy, rho);
		o += fmt(
		    "<text x=\"%.1f\" y=\"%.1f\" font-size=\"11\" fill=\"#777\">%.0f\u00b0</text>",
		    cx + rho * 0.71 + 2, cy - rho * 0.71 - 2, th);
	}
	o += fmt("<path d=\"M%.1f %.1fH%.1fM%.1f %.1fV%.1f\" stroke=\"#d0d0d0\"/>", cx - R, cy,
	         cx + R, cx, cy - R, cy + R);
	o += fmt("<text x=\"%.1f\" y=\"%.1f\" font-size=\"13\">+x</text>", cx + R + 5, cy + 4);
	o += fmt("<text x=\"%.1f\" y=\"%.1f\" font-size=\"13\" text-anchor=\"end\">\u2212x</text>",
	         cx - R - 5, cy + 4);
	o += fmt("<text x=\"%.1f\" y=\"%.1f\" font-size=\"13\" text-anchor=\"middle\">+y</text>",
	         cx, cy - R - 6);
	o += fmt(
	    "<text x=\"%.1f\" y=\"%.1f\" font-size=\"13\" text-anchor=\"middle\">\u2212y</text>",
	    cx, cy + R + 16);
	o += fmt("<text x=\"%.1f\" y=\"%.1f\" font-size=\"11\" fill=\"#555\">+z</text>", cx + 3,
	         cy - 4);
	for (const he_motion_axis &a : D.axes) {
		double h = std::hypot(a.axis[0], a.axis[1]);
		double rho = std::sqrt(std::max(0.0, 1 - a.axis[2]));
		double X = h > 0 ? rho * a.axis[0] / h : 0, Y = h > 0 ? rho * a.axis[1] / h : 0;
		int bin = a.angle_deg < AXIS_BIN_DEG[0] ? 0 : a.angle_deg < AXIS_BIN_DEG[1] ? 1 : 2;
		o += fmt("<circle cx=\"%.1f\" cy=\"%.1f\" r=\"3.2\" fill=\"%s\" "
		         "fill-opacity=\"0.85\"/>",
		         cx + R * X, cy - R * Y, AXIS_BIN_COLOR[bin]);
	}
	return o;
}

std::string angle_histogram(const Data &D, double x, double w)
{
	std::vector<double> ang;
	for (const he_motion_axis &a : D.axes) {
		ang.push_back(a.angle_deg);
	}
	double amax = std::max(HIST_BIN_DEG * 4, *std::max_element(ang.begin(), ang.end()));
	int nb = static_cast<int>(std::ceil(amax / HIST_BIN_DEG));
	std::vector<double> cnt(nb, 0);
	for (double a : ang) {
		cnt[std::min(nb - 1, static_cast<int>(a / HIST_BIN_DEG))] += 1;
	}
	Panel pn(x, 0, w, 470, "Rotation angles of the same movements");
	pn.xaxis(Range{0, nb * HIST_BIN_DEG}, "rotation angle of a movement (\u00b0)");
	pn.yaxis(Range{0, 1.1 * *std::max_element(cnt.begin(), cnt.end())}, "movements");
	for (int b = 0; b < nb; b++) {
		double lo = b * HIST_BIN_DEG, hi = lo + HIST_BIN_DEG, mid = lo + HIST_BIN_DEG / 2;
		int bin = mid < AXIS_BIN_DEG[0] ? 0 : mid < AXIS_BIN_DEG[1] ? 1 : 2;
		pn.rect(lo + 0.3, 0, hi - 0.3, cnt[b], AXIS_BIN_COLOR[bin]);
	}
	pn.vline(D.o.gate_min_rot_deg, Style{"#000", 2, "5 3"},
	         fmt("the check needs a median \u2265 %.0f\u00b0", D.o.gate_min_rot_deg));
	pn.vline(median(ang), Style{C_CHOSEN, 2}, fmt("median of these %.1f\u00b0", median(ang)),
	         1);
	return pn.render("clip-hist");
}

} // namespace

std::string figure(const std::string &name, const std::string &heading, const std::string &svg,
                   const std::string &unavailable, const std::string &caption)
{
	std::string o =
	    "<section class=\"figure\" id=\"" + esc(name) + "\">\n<h2>" + esc(heading) + "</h2>\n";
	if (!unavailable.empty()) {
		o += "<p class=\"unavailable\" data-unavailable=\"" + esc(name) +
		     "\">Not available: " + esc(unavailable) + "</p>\n";
	}
	o += svg;
	return o + "\n<p class=\"caption\">" + caption + "</p>\n</section>\n";
}

std::string section_verdict(const Data &D)
{
	const he_result &r = D.r;
	static const char *const HEAD[] = {"CALIBRATION OK", "CALIBRATION REJECTED",
	                                   "CALIBRATION FAILED"};
	static const char *const MEANING[] = {
	    "It passed every quality check below and can be used.",
	    "It was computed, but a quality check failed: do not use it. Record again as the "
	    "reason says.",
	    "No calibration could be computed from this recording. Record again as the reason "
	    "says."};
	int st = r.status == HE_STATUS_OK ? 0 : r.status == HE_STATUS_REJECTED ? 1 : 2;
	const char *meaning = MEANING[st];
	if (st == 1 && !D.has_x) {
		meaning = "The recording cannot give a trustworthy calibration: nothing to use. "
		          "Record again as the reason says.";
	}
	std::string o =
	    fmt("<header class=\"verdict %s\" data-figure=\"verdict\">\n", status_word(r.status));
	o += "<div class=\"status\">" + std::string(HEAD[st]) + "</div>\n";
	o += "<div class=\"meaning\">" + std::string(meaning) + "</div>\n";
	if (r.reason[0]) {
		o += "<div class=\"reason\">Reason: " + esc(r.reason) + "</div>\n";
	}
	if (D.has_x) {
		o += "<div class=\"keys\">" +
		     esc(fmt("rotation \u03c3 %s \u00b7 translation \u03c3 %.2f mm \u00b7 residual "
		             "%.2f\u00b0 \u00b7 time offset %.1f ms \u00b7 %d movements",
		             deg_sym(r.sigma_rot_deg, 3).c_str(), r.sigma_trans_mm,
		             r.residual_rot_deg, 1e3 * r.time_offset_s, r.pairs_used)) +
		     "</div>\n";
	}
	return o + "</header>\n";
}

std::string section_result(const Data &D)
{
	std::string cap =
	    "Each bar is one check of the quality gate. A green bar with \u2713 meets its limit "
	    "(the black line); a red bar with \u2717 does not, and the first failing check is "
	    "the reason above. \u03c3 is the expected error of the result (one standard "
	    "deviation, as the result JSON's <code>sigma</code>).";
	std::string o =
	    figure("result", "Result and its uncertainty (\u03c3)", checks_svg(D), "", cap);
	o += result_table(D);
	std::vector<char> js(64 * 1024);
	if (he_result_to_json(&D.r, nullptr, 0, js.data(), js.size()) > 0) {
		o += "<details><summary>Result JSON</summary><pre class=\"json\">" +
		     esc(js.data()) + "</pre></details>\n";
	}
	return o;
}

std::string section_paths(const Data &D)
{
	std::string head = "Tracker path against the camera path mapped through X";
	if (!D.has_x || D.fits.empty()) {
		std::string why =
		    !D.fits_why.empty() ? D.fits_why : "no hand-eye transform X was computed";
		if (D.in->n_hand == 0) {
			return figure("paths", head, "", why + "; no tracker poses either", "");
		}
		PathData p = marker_path(D);
		std::string svg = svg_open("paths", FIG_W, 470, "Marker path from the tracker");
		svg += paths_panel(p, true, "clip-path-top", 0, false);
		svg += paths_panel(p, false, "clip-path-side", FIG_W / 2, false);
		double lh;
		svg += legend(64, 440, FIG_W - 80,
		              {{Style{C_TRACKER, 2}, true, "marker position from the tracker"},
		               {Style{"#000", 1, "", 4}, false, "start"}},
		              &lh);
		return figure("paths", head, svg + svg_close(),
		              why + ": only the marker's own path is shown",
		              "The marker's positions as the tracker reported them. Without X the "
		              "camera's path cannot be put beside it.");
	}
	PathData p = path_data(D);
	std::string svg = svg_open("paths", FIG_W, 490, head);
	svg += paths_panel(p, true, "clip-path-top", 0, true);
	svg += paths_panel(p, false, "clip-path-side", FIG_W / 2, true);
	double lh;
	svg += legend(64, 440, FIG_W - 80,
	              {{Style{C_TRACKER, 2}, true, "tracker: T_tracker_marker \u00b7 X"},
	               {Style{C_CAMERA, 1.6, "5 3"}, true, "camera: S \u00b7 T_world_camera (SfM)"},
	               {Style{C_OUTLIER, 2, "", 4, Mark::CROSS}, false, "outlier frame"},
	               {Style{"#000", 1, "", 4}, false, "start"}},
	              &lh);
	std::string cap = fmt(
	    "The camera's position as the tracker sees it through the calibration (blue) and as "
	    "the video's structure-from-motion reconstructs it, mapped into the tracker frame by "
	    "the similarity S fitted per segment at the calibrated scale (orange, dashed). On a "
	    "good calibration the two lie on top of each other. %zu of %zu frames are marked as "
	    "outliers (beyond the 99.99 %% bound of the noise found).",
	    D.fit_outliers, D.fits.size());
	return figure("paths", head, svg + svg_close(), "", cap);
}

std::string section_residuals(const Data &D)
{
	std::string head = "Per-frame residuals";
	if (!D.has_x || D.fits.empty()) {
		return figure(
		    "residuals", head, "",
		    !D.fits_why.empty() ? D.fits_why : "no hand-eye transform X was computed", "");
	}
	std::vector<double> ts;
	for (const he_frame_fit &f : D.fits) {
		ts.push_back(rel_t(D, f.t));
	}
	for (size_t k = 0; k < D.in->n_eye_missing; k++) {
		ts.push_back(rel_t(D, D.in->eye_missing_t[k]));
	}
	Range tr = span_of(ts, 0.01);
	std::string svg = svg_open("residuals", FIG_W, 540, head);
	svg += residual_panel(D, true, 0, tr);
	svg += residual_panel(D, false, 250, tr);
	double lh;
	svg += legend(64, 505, FIG_W - 80,
	              {{Style{C_FRAME, 1, "", 3}, false, "frame used"},
	               {Style{C_OUTLIER, 2, "", 4.5, Mark::CROSS}, false, "outlier"},
	               {Style{C_OUTLIER, 1, "", 5, Mark::TRIANGLE}, false, "outlier, off scale"},
	               {Style{C_MUTED, 1.5, "", 5, Mark::TICK}, false, "no tracker pose"},
	               {Style{C_MISSING, 1.5, "", 5, Mark::TICK}, false, "frame not reconstructed"},
	               {Style{C_MUTED, 1.2, "4 3"}, true, "median"}},
	              &lh);
	std::string cap =
	    "For every video frame: how far the camera pose from the video (mapped by S) is from "
	    "the pose the tracker gives through X. The spread of the dots is the noise of both "
	    "streams; a slow drift means the reconstruction bends; isolated crosses are frames "
	    "the fit leaves out (a blurred frame, a tracking glitch). Ticks at the bottom mark "
	    "frames without a tracker pose or that the reconstruction could not register.";
	return figure("residuals", head, svg + svg_close(), "", cap);
}

std::string section_offset(const Data &D)
{
	std::string head = "Time offset between camera and tracker";
	if (D.lag_s.empty()) {
		return figure("offset", head, "", D.curve_why, "");
	}
	std::string svg = svg_open("offset", FIG_W, 560, head);
	Panel a(0, 0, FIG_W, 260,
	        fmt("Angular speed of both streams, the tracker's shifted by %.1f ms", 1e3 * D.d));
	std::vector<double> t;
	for (double x : D.sp_t) {
		t.push_back(rel_t(D, x));
	}
	a.xaxis(span_of(t, 0.01), "time since the first frame (s)");
	a.yaxis(span_union(Range{0, 1}, span_of(D.sp_eye, 0.05)), "angular speed (\u00b0/s)");
	a.line(t, D.sp_hand, Style{C_TRACKER, 2});
	a.line(t, D.sp_eye, Style{C_CAMERA, 1.6, "5 3"});
	svg += a.render("clip-speed");
	Panel b(0, 262, FIG_W, 260, "Correlation of the two speeds against the offset tried");
	std::vector<double> ms;
	double best = -2, best_ms = NAN;
	for (size_t k = 0; k < D.lag_s.size(); k++) {
		ms.push_back(1e3 * D.lag_s[k]);
		if (std::isfinite(D.ncc[k]) && D.ncc[k] > best) {
			best = D.ncc[k];
			best_ms = ms.back();
		}
	}
	b.xaxis(span_of(ms, 0), "time offset tried (ms; camera time t = tracker time t + offset)");
	Range yr = span_of(D.ncc, 0.05);
	b.yaxis(Range{std::min(-0.1, yr.lo), 1.05}, "correlation");
	b.hline(MIN_PEAK, Style{C_BAD, 1.2, "4 3"},
	        fmt("%.1f: below it no common motion", MIN_PEAK));
	b.line(ms, D.ncc, Style{"#222", 1.8});
	if (D.has_x) {
		b.vline(1e3 * D.d, Style{C_CHOSEN, 2},
		        fmt("chosen %.1f ms (\u03c3 %.2f ms)", 1e3 * D.d,
		            1e3 * D.r.sigma_time_offset_s),
		        1);
	}
	if (std::isfinite(best_ms)) {
		b.marks({best_ms}, {best}, Style{C_CHOSEN, 1, "", 5, Mark::DOT});
	} else {
		b.note("the streams overlap too little at every offset tried");
	}
	svg += b.render("clip-corr");
	double lh;
	svg += legend(64, 528, FIG_W - 80,
	              {{Style{C_TRACKER, 2}, true, "tracker (shifted by the offset)"},
	               {Style{C_CAMERA, 1.6, "5 3"}, true, "camera (SfM)"},
	               {Style{"#222", 1.8}, true, "correlation"},
	               {Style{C_CHOSEN, 1, "", 5}, false, "peak"},
	               {Style{C_CHOSEN, 2}, true, "offset of the result"}},
	              &lh);
	std::string cap =
	    fmt("The camera and the tracker stamp time with different clocks. How fast the scope "
	        "turns is the same in both streams, so the offset is where the two speed curves "
	        "line up: the peak of the correlation (searched over %.0f \u00b1 %.0f ms%s). A "
	        "single sharp peak near 1 is good; a flat or low curve means the motion was too "
	        "even or the streams do not show the same motion.",
	        1e3 * D.curve_centre, 1e3 * D.curve_range,
	        D.o.time_offset_auto ? "" : "; this result used a fixed offset");
	return figure("offset", head, svg + svg_close(), "", cap);
}

std::string section_axes(const Data &D)
{
	std::string head = "Coverage of rotation axes";
	if (D.axes.empty()) {
		return figure("axes", head, "", D.axes_why, "");
	}
	std::string svg = svg_open("axes", FIG_W, 520, head);
	svg += axes_disc(D, 250, 245, 200);
	svg += angle_histogram(D, 500, FIG_W - 500);
	double lh;
	svg += legend(
	    24, 480, FIG_W - 40,
	    {{Style{AXIS_BIN_COLOR[0], 1, "", 4}, false,
	      fmt("movement rotating < %.0f\u00b0", AXIS_BIN_DEG[0])},
	     {Style{AXIS_BIN_COLOR[1], 1, "", 4}, false,
	      fmt("%.0f\u2013%.0f\u00b0", AXIS_BIN_DEG[0], AXIS_BIN_DEG[1])},
	     {Style{AXIS_BIN_COLOR[2], 1, "", 4}, false, fmt("> %.0f\u00b0", AXIS_BIN_DEG[1])}},
	    &lh);
	std::string spread =
	    D.r.motion_axis_spread_deg > 0
	        ? fmt(" The spread of the axes of the movements the solver used is %.1f\u00b0 (the "
	              "check needs at least %.0f\u00b0).",
	              D.r.motion_axis_spread_deg, D.o.gate_min_axis_angle_deg)
	        : std::string();
	std::string cap = fmt(
	    "Each dot is the axis of one of %zu relative movements of the tracked marker (drawn "
	    "at random, at least %.0f\u00b0 of rotation), on an equal-area view of the half "
	    "sphere: the centre is the marker's z axis, the rim its x\u2013y plane (an axis and "
	    "its opposite are the same axis). Hand-eye calibration needs rotations about at "
	    "least two clearly different axes: dots spread over the disc are good; dots along "
	    "one line or in one cluster mean the scope was turned about one axis only: also "
	    "tilt it the other way.%s",
	    D.axes.size(), D.axes_min_deg, spread.c_str());
	return figure("axes", head, svg + svg_close(), "", cap);
}

} // namespace rep

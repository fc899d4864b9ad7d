// svg.cc: plain-SVG panels, ticks, marks and legends (see svg.hh).
#include "report/svg.hh"

#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdio>

namespace rep
{

const char *const C_TRACKER = "#1f5fa8";
const char *const C_CAMERA = "#e07b00";
const char *const C_OUTLIER = "#c8102e";
const char *const C_MUTED = "#8a8a8a";
const char *const C_CHOSEN = "#1a7f37";
const char *const C_GOOD = "#1a7f37";
const char *const C_BAD = "#c8102e";

namespace
{

// Panel margins, pixels: room for the title, tick labels and axis labels.
const double M_LEFT = 64, M_RIGHT = 14, M_TOP = 30, M_BOTTOM = 46;
// Ticks aimed at per axis (the nice step gives 4-10).
const int TICKS_X = 7, TICKS_Y = 5;
const double TICK_LEN = 5;
const double FONT_TICK = 12, FONT_LABEL = 13, FONT_TITLE = 14;
// Legend layout.
const double LEG_ROW = 20, LEG_SAMPLE = 26, LEG_GAP = 18, LEG_CHAR = 7.2;
// A white outline under line labels, so that they stay legible over the data.
const char *const HALO = "stroke=\"#fff\" stroke-width=\"3\" paint-order=\"stroke\" ";

// A step of 1, 2 or 5 times a power of ten giving about target intervals.
double nice_step(double span, int target)
{
	double raw = span / target;
	double p = std::pow(10, std::floor(std::log10(raw)));
	double m = raw / p;
	double k = m < 1.5 ? 1 : m < 3.5 ? 2 : m < 7.5 ? 5 : 10;
	return k * p;
}

// Decimals that show a tick step exactly.
int step_decimals(double step)
{
	int d = static_cast<int>(std::ceil(-std::log10(step) - 1e-9));
	return std::max(0, std::min(d, 9));
}

std::string num(double v, int decimals)
{
	if (std::fabs(v) < 1e-12) {
		v = 0; // no "-0"
	}
	return fmt("%.*f", decimals, v);
}

std::vector<double> ticks(Range r, int target, int *ret_decimals)
{
	double step = nice_step(r.hi - r.lo, target);
	*ret_decimals = step_decimals(step);
	std::vector<double> t;
	for (double v = std::ceil(r.lo / step - 1e-9) * step; v <= r.hi + step * 1e-9; v += step) {
		t.push_back(v);
	}
	return t;
}

std::string dash_attr(const Style &s)
{
	return s.dash.empty() ? "" : " stroke-dasharray=\"" + s.dash + "\"";
}

// One mark at (x, y) in canvas pixels.
std::string mark_at(double x, double y, const Style &s)
{
	double r = s.size;
	switch (s.mark) {
	case Mark::CROSS:
		return fmt("<path d=\"M%.1f %.1fL%.1f %.1fM%.1f %.1fL%.1f %.1f\" stroke=\"%s\" "
		           "stroke-width=\"%.1f\"/>",
		           x - r, y - r, x + r, y + r, x - r, y + r, x + r, y - r, s.color.c_str(),
		           s.width);
	case Mark::TICK:
		return fmt("<path d=\"M%.1f %.1fV%.1f\" stroke=\"%s\" stroke-width=\"%.1f\"/>", x,
		           y, y - 2 * r, s.color.c_str(), s.width);
	case Mark::TRIANGLE:
		return fmt("<path d=\"M%.1f %.1fL%.1f %.1fL%.1f %.1fZ\" fill=\"%s\"/>", x, y - r,
		           x + r, y + r, x - r, y + r, s.color.c_str());
	case Mark::DOT:
	default:
		return fmt("<circle cx=\"%.1f\" cy=\"%.1f\" r=\"%.1f\" fill=\"%s\"/>", x, y, r,
		           s.color.c_str());
	}
}

} // namespace

std::string fmt(const char *f, ...)
{
	va_list ap, aq;
	va_start(ap, f);
	va_copy(aq, ap);
	int n = vsnprintf(nullptr, 0, f, ap);
	va_end(ap);
	std::string s(n > 0 ? n : 0, '\0');
	if (n > 0) {
		vsnprintf(&s[0], n + 1, f, aq);
	}
	va_end(aq);
	return s;
}

std::string esc(const std::string &s)
{
	std::string o;
	for (unsigned char c : s) {
		switch (c) {
		case '&':
			o += "&amp;";
			break;
		case '<':
			o += "&lt;";
			break;
		case '>':
			o += "&gt;";
			break;
		case '"':
			o += "&quot;";
			break;
		case '\'':
			o += "&#39;";
			break;
		default:
			if (c < 0x20 && c != '\n' && c != '\t') {
				o += fmt("&#x%x;", 0x2400 + c); // the control picture, visible
			} else {
				o += static_cast<char>(c);
			}
		}
	}
	return o;
}

Range span_of(const std::vector<double> &v, double pad)
{
	double lo = INFINITY, hi = -INFINITY;
	for (double x : v) {
		if (std::isfinite(x)) {
			lo = std::min(lo, x);
			hi = std::max(hi, x);
		}
	}
	if (!(lo <= hi)) {
		return Range{0, 1};
	}
	if (hi - lo < 1e-12 * std::max(1.0, std::fabs(lo))) {
		double h = std::max(0.5, std::fabs(lo) * 0.1);
		return Range{lo - h, hi + h};
	}
	double p = (hi - lo) * pad;
	return Range{lo - p, hi + p};
}

Range span_union(const Range &a, const Range &b)
{
	return Range{std::min(a.lo, b.lo), std::max(a.hi, b.hi)};
}

Panel::Panel(double x, double y, double w, double h, const std::string &title)
    : x_(x), y_(y), w_(w), h_(h), l_(x + M_LEFT), r_(x + w - M_RIGHT), t_(y + M_TOP),
      b_(y + h - M_BOTTOM), title_(title)
{
}

void Panel::xaxis(Range r, const std::string &label)
{
	xr_ = r;
	xlabel_ = label;
}

void Panel::yaxis(Range r, const std::string &label)
{
	yr_ = r;
	ylabel_ = label;
}

void Panel::equal_aspect()
{
	double sx = (xr_.hi - xr_.lo) / (r_ - l_), sy = (yr_.hi - yr_.lo) / (b_ - t_);
	double s = std::max(sx, sy);
	double cx = (xr_.lo + xr_.hi) / 2, cy = (yr_.lo + yr_.hi) / 2;
	xr_ = Range{cx - s * (r_ - l_) / 2, cx + s * (r_ - l_) / 2};
	yr_ = Range{cy - s * (b_ - t_) / 2, cy + s * (b_ - t_) / 2};
}

double Panel::px(double x) const
{
	return l_ + (x - xr_.lo) / (xr_.hi - xr_.lo) * (r_ - l_);
}

double Panel::py(double y) const
{
	return b_ - (y - yr_.lo) / (yr_.hi - yr_.lo) * (b_ - t_);
}

void Panel::line(const std::vector<double> &x, const std::vector<double> &y, const Style &s)
{
	std::string d;
	bool pen = false;
	size_t n = std::min(x.size(), y.size());
	for (size_t k = 0; k < n; k++) {
		if (!std::isfinite(x[k]) || !std::isfinite(y[k])) {
			pen = false;
			continue;
		}
		d += fmt("%s%.1f %.1f", pen ? "L" : "M", px(x[k]), py(y[k]));
		pen = true;
	}
	if (d.empty()) {
		return;
	}
	body_ += fmt("<path d=\"%s\" fill=\"none\" stroke=\"%s\" stroke-width=\"%.1f\" "
	             "stroke-linejoin=\"round\"%s/>",
	             d.c_str(), s.color.c_str(), s.width, dash_attr(s).c_str());
}

void Panel::marks(const std::vector<double> &x, const std::vector<double> &y, const Style &s)
{
	size_t n = std::min(x.size(), y.size());
	for (size_t k = 0; k < n; k++) {
		if (std::isfinite(x[k]) && std::isfinite(y[k])) {
			body_ += mark_at(px(x[k]), py(y[k]), s);
		}
	}
}

void Panel::bottom_ticks(const std::vector<double> &x, const Style &s)
{
	Style t = s;
	t.mark = Mark::TICK;
	for (double v : x) {
		if (std::isfinite(v)) {
			body_ += mark_at(px(v), b_ - 1, t);
		}
	}
}

void Panel::vline(double x, const Style &s, const std::string &label, int row)
{
	if (!std::isfinite(x)) {
		return;
	}
	body_ += fmt("<path d=\"M%.1f %.1fV%.1f\" stroke=\"%s\" stroke-width=\"%.1f\"%s/>", px(x),
	             t_, b_, s.color.c_str(), s.width, dash_attr(s).c_str());
	if (!label.empty()) {
		bool right = px(x) < (l_ + r_) / 2;
		over_ += fmt("<text x=\"%.1f\" y=\"%.1f\" font-size=\"%.0f\" fill=\"%s\" %s"
		             "text-anchor=\"%s\">%s</text>",
		             px(x) + (right ? 4 : -4), t_ + 14 + row * (FONT_TICK + 4), FONT_TICK,
		             s.color.c_str(), HALO, right ? "start" : "end", esc(label).c_str());
	}
}

void Panel::hline(double y, const Style &s, const std::string &label)
{
	if (!std::isfinite(y)) {
		return;
	}
	body_ += fmt("<path d=\"M%.1f %.1fH%.1f\" stroke=\"%s\" stroke-width=\"%.1f\"%s/>", l_,
	             py(y), r_, s.color.c_str(), s.width, dash_attr(s).c_str());
	if (!label.empty()) {
		over_ +=
		    fmt("<text x=\"%.1f\" y=\"%.1f\" font-size=\"%.0f\" fill=\"%s\" %s"
		        "text-anchor=\"end\">%s</text>",
		        r_ - 4, py(y) - 4, FONT_TICK, s.color.c_str(), HALO, esc(label).c_str());
	}
}

void Panel::vband(double x0, double x1, const std::string &fill)
{
	double a = std::max(l_, std::min(px(x0), px(x1))),
	       b = std::min(r_, std::max(px(x0), px(x1)));
	if (b > a) {
		body_ += fmt("<rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\" "
		             "fill=\"%s\"/>",
		             a, t_, b - a, b_ - t_, fill.c_str());
	}
}

void Panel::rect(double x0, double y0, double x1, double y1, const std::string &fill)
{
	double a = std::min(px(x0), px(x1)), b = std::max(px(x0), px(x1));
	double c = std::min(py(y0), py(y1)), d = std::max(py(y0), py(y1));
	body_ += fmt("<rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\" fill=\"%s\"/>", a,
	             c, b - a, d - c, fill.c_str());
}

void Panel::note(const std::string &text)
{
	over_ += fmt("<text x=\"%.1f\" y=\"%.1f\" font-size=\"%.0f\" fill=\"#444\" "
	             "text-anchor=\"middle\">%s</text>",
	             (l_ + r_) / 2, (t_ + b_) / 2, FONT_LABEL, esc(text).c_str());
}

std::string Panel::render(const std::string &id) const
{
	std::string o;
	o += fmt("<g class=\"panel\"><text x=\"%.1f\" y=\"%.1f\" font-size=\"%.0f\" "
	         "font-weight=\"bold\">%s</text>",
	         l_, y_ + 18, FONT_TITLE, esc(title_).c_str());
	o += fmt("<rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\" fill=\"#fff\" "
	         "stroke=\"#333\"/>",
	         l_, t_, r_ - l_, b_ - t_);
	int dx = 0, dy = 0;
	for (double v : ticks(xr_, TICKS_X, &dx)) {
		double p = px(v);
		o += fmt("<path d=\"M%.1f %.1fV%.1f\" stroke=\"#e3e3e3\"/>", p, t_, b_);
		o += fmt("<path d=\"M%.1f %.1fv%.1f\" stroke=\"#333\"/>", p, b_, TICK_LEN);
		o += fmt("<text x=\"%.1f\" y=\"%.1f\" font-size=\"%.0f\" "
		         "text-anchor=\"middle\">%s</text>",
		         p, b_ + TICK_LEN + FONT_TICK + 1, FONT_TICK, num(v, dx).c_str());
	}
	for (double v : ticks(yr_, TICKS_Y, &dy)) {
		double p = py(v);
		o += fmt("<path d=\"M%.1f %.1fH%.1f\" stroke=\"#e3e3e3\"/>", l_, p, r_);
		o += fmt("<path d=\"M%.1f %.1fh%.1f\" stroke=\"#333\"/>", l_, p, -TICK_LEN);
		o += fmt("<text x=\"%.1f\" y=\"%.1f\" font-size=\"%.0f\" "
		         "text-anchor=\"end\">%s</text>",
		         l_ - TICK_LEN - 2, p + 4, FONT_TICK, num(v, dy).c_str());
	}
	o += fmt("<text x=\"%.1f\" y=\"%.1f\" font-size=\"%.0f\" text-anchor=\"middle\">%s</text>",
	         (l_ + r_) / 2, y_ + h_ - 8, FONT_LABEL, esc(xlabel_).c_str());
	o += fmt("<text transform=\"translate(%.1f %.1f) rotate(-90)\" font-size=\"%.0f\" "
	         "text-anchor=\"middle\">%s</text>",
	         x_ + 14, (t_ + b_) / 2, FONT_LABEL, esc(ylabel_).c_str());
	o += fmt("<clipPath id=\"%s\"><rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" "
	         "height=\"%.1f\"/></clipPath>",
	         id.c_str(), l_, t_, r_ - l_, b_ - t_);
	o += fmt("<g clip-path=\"url(#%s)\">", id.c_str()) + body_ + "</g>";
	o += over_ + "</g>";
	return o;
}

std::string legend(double x, double y, double w, const std::vector<LegendItem> &items,
                   double *ret_h)
{
	std::string o = "<g class=\"legend\">";
	double cx = x, cy = y + LEG_ROW / 2;
	for (const LegendItem &it : items) {
		double need = LEG_SAMPLE + 6 + it.text.size() * LEG_CHAR;
		if (cx > x && cx + need > x + w) {
			cx = x;
			cy += LEG_ROW;
		}
		if (it.is_line) {
			o += fmt(
			    "<path d=\"M%.1f %.1fh%.1f\" stroke=\"%s\" stroke-width=\"%.1f\"%s/>",
			    cx, cy, LEG_SAMPLE, it.style.color.c_str(),
			    std::max(2.0, it.style.width), dash_attr(it.style).c_str());
		} else {
			o += mark_at(cx + LEG_SAMPLE / 2,
			             it.style.mark == Mark::TICK ? cy + it.style.size : cy,
			             it.style);
		}
		o += fmt("<text x=\"%.1f\" y=\"%.1f\" font-size=\"%.0f\">%s</text>",
		         cx + LEG_SAMPLE + 6, cy + 4, FONT_TICK, esc(it.text).c_str());
		cx += need + LEG_GAP;
	}
	o += "</g>";
	*ret_h = cy - y + LEG_ROW / 2;
	return o;
}

std::string svg_open(const std::string &name, double w, double h, const std::string &title)
{
	return fmt("<svg data-figure=\"%s\" "
	           "viewBox=\"0 0 %.0f %.0f\" width=\"%.0f\" height=\"%.0f\" role=\"img\" "
	           "font-family=\"DejaVu Sans, Helvetica, Arial, sans-serif\"><title>%s</title>",
	           esc(name).c_str(), w, h, w, h, esc(title).c_str());
}

std::string svg_close()
{
	return "</svg>";
}

} // namespace rep

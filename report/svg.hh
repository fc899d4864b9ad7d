// svg.hh: the plain-SVG plotting of the calibration report (internal to
// libhereport): panels with linear axes, nice ticks, grid, clipped
// polylines and markers, and legends; every string is escaped here.
#ifndef HE_REPORT_SVG_HH
#define HE_REPORT_SVG_HH

#include <string>
#include <vector>

namespace rep
{

// printf into a std::string.
std::string fmt(const char *f, ...) __attribute__((format(printf, 1, 2)));

// Text escaped for HTML and SVG (& < > " ' and control characters).
std::string esc(const std::string &s);

// Colours of the report (one meaning each, the same in every figure).
extern const char *const C_TRACKER; // the hand / tracker stream
extern const char *const C_CAMERA;  // the eye / camera stream
extern const char *const C_OUTLIER; // frames the fit left out
extern const char *const C_MUTED;   // frames without data, grid
extern const char *const C_CHOSEN;  // the chosen value (offset peak)
extern const char *const C_GOOD;
extern const char *const C_BAD;

// A closed interval of data values.
struct Range {
	double lo = 0, hi = 1;
};

// The finite values' span, widened by pad (a fraction) on both sides; a
// single value or none gives a unit span around it (or [0, 1]).
Range span_of(const std::vector<double> &v, double pad);
Range span_union(const Range &a, const Range &b);

// Marker shapes of Panel::marks.
enum class Mark { DOT, CROSS, TICK, TRIANGLE };

// A drawing style: stroke (or fill for marks), width, dash ("" solid).
struct Style {
	std::string color;
	double width = 1.5;
	std::string dash;
	double size = 3; // marks: radius / half-size, pixels
	Mark mark = Mark::DOT;

	Style() = default;
	Style(const std::string &c, double w = 1.5, const std::string &d = "", double sz = 3,
	      Mark m = Mark::DOT)
	    : color(c), width(w), dash(d), size(sz), mark(m)
	{
	}
};

// One rectangular plot with axes in an SVG canvas. Coordinates of the
// canvas are pixels of the figure's viewBox.
class Panel
{
      public:
	// The panel's outer box (axes labels and title inside it).
	Panel(double x, double y, double w, double h, const std::string &title);

	void xaxis(Range r, const std::string &label);
	void yaxis(Range r, const std::string &label);
	// Widens the ranges so that a data unit is as long on both axes.
	void equal_aspect();

	// Content, clipped to the plot area. NaN coordinates break lines and
	// are not marked.
	void line(const std::vector<double> &x, const std::vector<double> &y, const Style &s);
	void marks(const std::vector<double> &x, const std::vector<double> &y, const Style &s);
	// Marks at the bottom edge (events without a y value).
	void bottom_ticks(const std::vector<double> &x, const Style &s);
	// A vertical line; its label at the top, row 0 or lower rows (1, 2) so
	// that the labels of lines close together do not overlap.
	void vline(double x, const Style &s, const std::string &label, int row = 0);
	void hline(double y, const Style &s, const std::string &label);
	void vband(double x0, double x1, const std::string &fill);
	// A filled rectangle between data corners (x0, y0) and (x1, y1).
	void rect(double x0, double y0, double x1, double y1, const std::string &fill);
	// A note in the middle of the plot area (e.g. "no data").
	void note(const std::string &text);

	double px(double x) const;
	double py(double y) const;

	// The panel as SVG elements; id makes its clip path unique.
	std::string render(const std::string &id) const;

      private:
	double x_, y_, w_, h_;
	double l_, r_, t_, b_; // plot area in canvas pixels
	Range xr_, yr_;
	std::string title_, xlabel_, ylabel_;
	std::string body_; // clipped content
	std::string over_; // unclipped labels
};

// A legend row: a line or mark sample and its text.
struct LegendItem {
	Style style;
	bool is_line;
	std::string text;
};

// Legend entries laid out left to right (wrapping) from (x, y) within width w.
// Returns the SVG and the height used in *ret_h.
std::string legend(double x, double y, double w, const std::vector<LegendItem> &items,
                   double *ret_h);

// An <svg> element of the given viewBox size, scaled to the page width,
// with a title for screen readers and a data-figure name for tests.
std::string svg_open(const std::string &name, double w, double h, const std::string &title);
std::string svg_close();

} // namespace rep

#endif

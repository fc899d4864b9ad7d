// report_private.hh: what the report's parts share inside libhereport: the
// data of the figures, computed once from a he_report_input (report.cc), and
// the figure writers (figures.cc), each returning one <section> of HTML.
#ifndef HE_REPORT_PRIVATE_HH
#define HE_REPORT_PRIVATE_HH

#include <string>
#include <vector>

#include "handeye.h"
#include "report/report.h"

namespace rep
{

// The time offset's decision threshold (timeoffset.cc OFS_MIN_PEAK): a
// correlation peak below it is no evidence of a common motion.
const double MIN_PEAK = 0.2;

struct Data {
	const he_report_input *in = nullptr;
	he_result r{};
	he_solve_options o{};
	bool has_x = false; // the result holds an X (ok or rejected)
	double t0 = 0;      // origin of the time axes, camera clock, s
	double d = 0;       // the offset the figures use, s

	// he_frame_fits (empty without X or streams) and why not.
	std::vector<he_frame_fit> fits;
	size_t fit_outliers = 0;
	std::string fits_why;

	// he_offset_curve over the search window, and the speeds at d.
	std::vector<double> lag_s, ncc;
	double curve_centre = 0, curve_range = 0;
	std::vector<double> sp_t, sp_eye, sp_hand;
	std::string curve_why;

	// he_motion_axes.
	std::vector<he_motion_axis> axes;
	double axes_min_deg = 0;
	std::string axes_why;
};

// Fills everything but in and r/o (set by the caller) from the input.
void compute(Data *D);

// The page's sections, in order.
std::string section_verdict(const Data &D);
std::string section_result(const Data &D);
std::string section_paths(const Data &D);
std::string section_residuals(const Data &D);
std::string section_offset(const Data &D);
std::string section_axes(const Data &D);

// A figure's frame: heading, the SVG (or why there is none), and how to read it.
std::string figure(const std::string &name, const std::string &heading, const std::string &svg,
                   const std::string &unavailable, const std::string &caption);

} // namespace rep

#endif

// report.cc: he_report_write (report.h): the figures' data from the solver's
// diagnostics (handeye.h), the page, and its atomic placement in the
// directory asked for.
#include "report/report.h"

#include <dirent.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <new>
#include <string>
#include <vector>

#include "report/report_private.hh"
#include "report/svg.hh"

namespace rep
{

namespace
{

// Files of a report directory; nothing else is ever replaced or removed.
const char *const F_PAGE = "index.html";
const char *const F_JSON = "result.json";
const char *const F_MARK = ".handeye-report";
const char *const REPORT_FILES[] = {F_PAGE, F_JSON, F_MARK};
const char *const MARK_TEXT = "handeye calibration report 1\n";
const size_t JSON_BYTES = 64 * 1024;
const mode_t REPORT_DIR_MODE = 0755;

// The offset curve: points across the search window, the finest step, and
// the window drawn around a fixed offset (or an automatic one of zero range).
const double CURVE_POINTS = 400;
const double CURVE_MIN_STEP_S = 0.001;
const double CURVE_FIXED_RANGE_S = 0.5;
const double CURVE_MIN_RANGE_S = 0.1;
// Eye intervals drawn in the speed figure, at most (a 20 min recording at 30 Hz).
const size_t SPEED_CAP = 40000;
// Relative movements in the axes figure, and the least rotation of one
// (below it the axis is mostly noise: 0.1 deg of rotation noise tilts a 5 deg
// rotation's axis by about 1 deg).
const size_t AXES_CAP = 400;
const double AXES_MIN_DEG = 5;

struct Fail {
	int rc;
	std::string msg;
};

std::string errno_text(int rc)
{
	return strerror(rc < 0 ? -rc : rc);
}

void compute_fits(Data *D)
{
	const he_report_input &in = *D->in;
	if (!D->has_x) {
		D->fits_why = "no hand-eye transform X was computed (see the reason at the top)";
		return;
	}
	if (in.n_eye == 0 || in.n_hand == 0) {
		D->fits_why = in.n_eye == 0
		                  ? "no camera trajectory (the reconstruction gave no pose)"
		                  : "no tracker poses";
		return;
	}
	D->fits.resize(in.n_eye);
	int rc = he_frame_fits(in.hand, in.n_hand, in.eye, in.n_eye, in.eye_segment, &D->r,
	                       D->o.max_gap_s, D->fits.data(), &D->fit_outliers);
	if (rc < 0) {
		D->fits.clear();
		D->fits_why = "the frames could not be mapped: " + errno_text(rc);
	}
}

void compute_curve(Data *D)
{
	const he_report_input &in = *D->in;
	if (in.n_eye == 0 || in.n_hand == 0) {
		D->curve_why = in.n_eye == 0
		                   ? "no camera trajectory (the reconstruction gave no pose)"
		                   : "no tracker poses";
		return;
	}
	D->curve_centre = D->o.time_offset_s;
	D->curve_range = D->o.time_offset_auto
	                     ? std::max(D->o.time_offset_range_s, CURVE_MIN_RANGE_S)
	                     : CURVE_FIXED_RANGE_S;
	double step = std::max(CURVE_MIN_STEP_S, 2 * D->curve_range / CURVE_POINTS);
	size_t cap = static_cast<size_t>(2 * D->curve_range / step) + 2;
	D->lag_s.resize(cap);
	D->ncc.resize(cap);
	size_t n = 0;
	int rc = he_offset_curve(in.hand, in.n_hand, in.eye, in.n_eye, in.eye_segment,
	                         D->curve_centre, D->curve_range, step, D->o.max_gap_s,
	                         D->lag_s.data(), D->ncc.data(), cap, &n);
	D->lag_s.resize(rc == 0 ? n : 0);
	D->ncc.resize(rc == 0 ? n : 0);
	if (rc < 0) {
		D->curve_why = rc == -ENODATA
		                   ? "too few gap-free stretches of 0.12 s in the camera "
		                     "trajectory to correlate"
		                   : "the correlation could not be computed: " + errno_text(rc);
		return;
	}
	size_t cs = std::min(in.n_eye, SPEED_CAP);
	D->sp_t.resize(cs);
	D->sp_eye.resize(cs);
	D->sp_hand.resize(cs);
	if (he_angular_speeds(in.hand, in.n_hand, in.eye, in.n_eye, in.eye_segment, D->d,
	                      D->o.max_gap_s, D->sp_t.data(), D->sp_eye.data(), D->sp_hand.data(),
	                      cs, &n) < 0) {
		n = 0;
	}
	D->sp_t.resize(n);
	D->sp_eye.resize(n);
	D->sp_hand.resize(n);
}

// The axes; -EINVAL if the streams are malformed (this call checks them).
int compute_axes(Data *D)
{
	const he_report_input &in = *D->in;
	D->axes_min_deg = AXES_MIN_DEG;
	D->axes.resize(AXES_CAP);
	size_t n = 0;
	int rc =
	    he_motion_axes(in.hand, in.n_hand, in.eye, in.n_eye, in.eye_segment, D->d,
	                   D->o.max_gap_s, AXES_MIN_DEG, D->o.seed, D->axes.data(), AXES_CAP, &n);
	if (rc == 0 && n == 0 && in.n_eye > 0) { // no hand at the frames: the hand alone
		rc = he_motion_axes(in.hand, in.n_hand, nullptr, 0, nullptr, D->d, D->o.max_gap_s,
		                    AXES_MIN_DEG, D->o.seed, D->axes.data(), AXES_CAP, &n);
	}
	D->axes.resize(rc == 0 ? n : 0);
	if (rc < 0) {
		return rc;
	}
	if (n == 0) {
		D->axes_why = in.n_hand == 0
		                  ? "no tracker poses"
		                  : fmt("the marker never turned by %.0f\u00b0 or more between two "
		                        "instants: move the scope",
		                        AXES_MIN_DEG);
	}
	return 0;
}

const char *const CSS = R"(
body { font-family: "DejaVu Sans", Helvetica, Arial, sans-serif; color: #111; margin: 0 auto;
  max-width: 980px; padding: 12px; line-height: 1.4; }
.verdict { border-radius: 6px; padding: 14px 18px; margin-bottom: 10px; color: #fff; }
.verdict.ok { background: #1a7f37; } .verdict.rejected { background: #b35900; }
.verdict.failed { background: #c8102e; }
.verdict .status { font-size: 30px; font-weight: bold; letter-spacing: 1px; }
.verdict .meaning { font-size: 17px; margin-top: 4px; }
.verdict .reason { font-size: 20px; font-weight: bold; margin-top: 8px; background: rgba(0,0,0,0.18);
  padding: 6px 10px; border-radius: 4px; }
.verdict .keys { font-size: 15px; margin-top: 8px; }
.meta { color: #444; font-size: 13px; margin: 0 0 8px 0; }
h2 { font-size: 19px; margin: 18px 0 6px 0; border-bottom: 1px solid #ccc; }
.figure svg { display: block; max-width: 100%; height: auto; }
.caption { font-size: 13px; color: #333; margin: 4px 0 10px 0; }
.unavailable { font-size: 15px; background: #fff4d6; border-left: 5px solid #b35900; padding: 6px 10px; }
table.result { border-collapse: collapse; font-size: 14px; width: 100%; }
table.result th { text-align: left; vertical-align: top; padding: 3px 10px 3px 0; width: 240px; color: #333; }
table.result td { padding: 3px 0; }
table.result tr { border-bottom: 1px solid #eee; }
pre { font-size: 12px; margin: 0; white-space: pre-wrap; }
footer { font-size: 12px; color: #555; margin-top: 20px; border-top: 1px solid #ccc; padding-top: 6px; }
)";

std::string utc_now()
{
	char b[64];
	time_t now = time(nullptr);
	struct tm tm;
	gmtime_r(&now, &tm);
	strftime(b, sizeof(b), "%Y-%m-%d %H:%M:%S UTC", &tm);
	return b;
}

std::string page(const Data &D)
{
	static const char *const WORD[] = {"OK", "REJECTED", "FAILED"};
	int st = D.r.status == HE_STATUS_OK ? 0 : D.r.status == HE_STATUS_REJECTED ? 1 : 2;
	std::string title = D.in->title ? D.in->title : "";
	std::string o = "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n";
	o += "<title>Calibration " + std::string(WORD[st]) + (title.empty() ? "" : " \u2013 ") +
	     esc(title) + "</title>\n<style>" + CSS + "</style>\n</head>\n<body>\n";
	o += section_verdict(D);
	o += "<p class=\"meta\">" + (title.empty() ? "" : esc(title) + " \u00b7 ") + "written " +
	     utc_now() + " by " + esc(D.in->source ? D.in->source : "libhereport") + "</p>\n";
	o += section_result(D);
	o += section_paths(D);
	o += section_residuals(D);
	o += section_offset(D);
	o += section_axes(D);
	o += "<footer>Hand-eye calibration report: X = T_marker_camera is the camera's pose in "
	     "the tracked marker's frame; T_tracker_marker \u00b7 X = S \u00b7 T_world_camera "
	     "with S the similarity of the video's reconstruction. Units: millimetres, degrees, "
	     "milliseconds. The figures are defined in docs/report.md.</footer>\n";
	return o + "</body>\n</html>\n";
}

// ------------------------------------------------------------ files

// Writes data to dir/name and syncs it.
int write_file(const std::string &dir, const char *name, const std::string &data, Fail *f)
{
	std::string path = dir + "/" + name;
	int fd = open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
	if (fd < 0) {
		*f = {-errno, path + ": " + strerror(errno)};
		return f->rc;
	}
	size_t off = 0;
	while (off < data.size()) {
		ssize_t w = write(fd, data.data() + off, data.size() - off);
		if (w < 0 && errno == EINTR) {
			continue;
		}
		if (w <= 0) {
			*f = {w < 0 ? -errno : -EIO, path + ": " + strerror(w < 0 ? errno : EIO)};
			close(fd);
			return f->rc;
		}
		off += static_cast<size_t>(w);
	}
	if (fsync(fd) < 0 || close(fd) < 0) {
		*f = {-errno, path + ": " + strerror(errno)};
		return f->rc;
	}
	return 0;
}

// Removes a report directory's own files, then the directory (best effort).
void remove_report(const std::string &dir)
{
	for (const char *n : REPORT_FILES) {
		unlink((dir + "/" + n).c_str());
	}
	rmdir(dir.c_str());
}

bool is_report_file(const char *name)
{
	for (const char *n : REPORT_FILES) {
		if (!strcmp(n, name)) {
			return true;
		}
	}
	return false;
}

// 0 if dir may be replaced (empty, or a report of ours and nothing else),
// 1 if it does not exist, else -EEXIST / -errno with f set.
int replaceable(const std::string &dir, Fail *f)
{
	struct stat st;
	if (lstat(dir.c_str(), &st) < 0) {
		if (errno == ENOENT) {
			return 1;
		}
		*f = {-errno, dir + ": " + strerror(errno)};
		return f->rc;
	}
	if (!S_ISDIR(st.st_mode)) {
		*f = {-EEXIST, dir + ": exists and is not a directory: refusing to replace it"};
		return f->rc;
	}
	DIR *d = opendir(dir.c_str());
	if (!d) {
		*f = {-errno, dir + ": " + strerror(errno)};
		return f->rc;
	}
	bool marked = false, other = false, empty = true;
	while (struct dirent *e = readdir(d)) {
		if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, "..")) {
			continue;
		}
		empty = false;
		marked |= !strcmp(e->d_name, F_MARK);
		other |= !is_report_file(e->d_name);
	}
	closedir(d);
	if (!empty && (!marked || other)) {
		*f = {-EEXIST, dir + ": exists and is not a calibration report (" +
		                   (marked ? "it holds other files" : std::string("no ") + F_MARK) +
		                   "): refusing to replace it"};
		return f->rc;
	}
	return 0;
}

// Puts the finished directory tmp in dir's place.
int place(const std::string &tmp, const std::string &dir, Fail *f)
{
	int ex = replaceable(dir, f);
	if (ex < 0) {
		return ex;
	}
	if (ex == 1) {
		if (rename(tmp.c_str(), dir.c_str()) < 0) {
			*f = {-errno, dir + ": " + strerror(errno)};
			return f->rc;
		}
		return 0;
	}
	if (renameat2(AT_FDCWD, tmp.c_str(), AT_FDCWD, dir.c_str(), RENAME_EXCHANGE) == 0) {
		remove_report(tmp); // now the old report
		return 0;
	}
	if (errno != EINVAL && errno != ENOSYS) {
		*f = {-errno, dir + ": " + strerror(errno)};
		return f->rc;
	}
	// A file system without the exchange: the old report moves aside first.
	std::string old = tmp + ".old";
	if (rename(dir.c_str(), old.c_str()) < 0 || rename(tmp.c_str(), dir.c_str()) < 0) {
		*f = {-errno, dir + ": " + strerror(errno)};
		return f->rc;
	}
	remove_report(old);
	return 0;
}

// Splits dir into its parent and last name; -EINVAL for a name such as "..".
int split_dir(const std::string &dir, std::string *ret_parent, std::string *ret_base, Fail *f)
{
	std::string d = dir;
	while (d.size() > 1 && d.back() == '/') {
		d.pop_back();
	}
	size_t slash = d.rfind('/');
	*ret_parent = slash == std::string::npos ? "." : slash == 0 ? "/" : d.substr(0, slash);
	*ret_base = slash == std::string::npos ? d : d.substr(slash + 1);
	if (ret_base->empty() || *ret_base == "." || *ret_base == ".." || *ret_base == "/") {
		*f = {-EINVAL, dir + ": not a directory name a report can be written to"};
		return f->rc;
	}
	return 0;
}

// A temporary directory beside dir.
int make_tmp(const std::string &dir, std::string *ret_tmp, Fail *f)
{
	std::string parent, base;
	if (split_dir(dir, &parent, &base, f) < 0) {
		return f->rc;
	}
	std::string tmpl = parent + "/." + base + ".tmp-XXXXXX";
	std::vector<char> buf(tmpl.begin(), tmpl.end());
	buf.push_back('\0');
	if (!mkdtemp(buf.data())) {
		*f = {-errno, parent + ": cannot make a directory there: " + strerror(errno)};
		return f->rc;
	}
	// mkdtemp makes it 0700; a report is for everyone who may read its parent.
	if (chmod(buf.data(), REPORT_DIR_MODE) < 0) {
		*f = {-errno, std::string(buf.data()) + ": " + strerror(errno)};
		rmdir(buf.data());
		return f->rc;
	}
	*ret_tmp = buf.data();
	return 0;
}

int check_dir(const std::string &dir, Fail *f)
{
	std::string parent, base;
	if (split_dir(dir, &parent, &base, f) < 0) {
		return f->rc;
	}
	struct stat st;
	if (stat(parent.c_str(), &st) < 0 || !S_ISDIR(st.st_mode)) {
		*f = {-ENOENT, parent + ": no such directory (the report's parent must exist)"};
		return f->rc;
	}
	if (access(parent.c_str(), W_OK | X_OK) < 0) {
		*f = {-errno, parent + ": " + strerror(errno)};
		return f->rc;
	}
	int rc = replaceable(dir, f);
	return rc < 0 ? rc : 0;
}

int write_report(const char *dir, const he_report_input *in, Fail *f)
{
	Data D;
	D.in = in;
	D.r = *in->result;
	if (in->options) {
		D.o = *in->options;
	} else {
		he_solve_options_init(&D.o);
	}
	if (!(D.o.max_gap_s > 0)) {
		*f = {-EINVAL, "report: options.max_gap_s must be positive"};
		return f->rc;
	}
	// A computed X always has its residual measured (api.cc finish_result); a
	// result rejected by the motion gate after every method failed keeps the
	// identity and no residual: it has no X to draw.
	D.has_x = D.r.status != HE_STATUS_FAILED && D.r.residual_pairs > 0 &&
	          D.r.scale_m_per_eye_unit > 0 && std::isfinite(D.r.scale_m_per_eye_unit);
	D.d = D.has_x ? D.r.time_offset_s : D.o.time_offset_s;
	D.t0 = in->n_eye ? in->eye[0].t : in->n_hand ? in->hand[0].t - D.d : 0;
	if (compute_axes(&D) < 0) {
		*f = {-EINVAL, "report: malformed hand or eye poses (NaN, unsorted, not unit "
		               "quaternions, or decreasing segment numbers)"};
		return f->rc;
	}
	compute_fits(&D);
	compute_curve(&D);
	std::string html = page(D);
	std::vector<char> js(JSON_BYTES);
	int jn = he_result_to_json(&D.r, nullptr, 0, js.data(), js.size());
	std::string json = jn > 0 ? std::string(js.data(), jn) + "\n" : std::string("{}\n");

	std::string tmp;
	if (make_tmp(dir, &tmp, f) < 0) {
		return f->rc;
	}
	if (write_file(tmp, F_PAGE, html, f) < 0 || write_file(tmp, F_JSON, json, f) < 0 ||
	    write_file(tmp, F_MARK, MARK_TEXT, f) < 0 || place(tmp, dir, f) < 0) {
		remove_report(tmp);
		return f->rc;
	}
	return 0;
}

} // namespace

} // namespace rep

extern "C" int he_report_check_dir(const char *dir, char *err, size_t errlen)
{
	rep::Fail f{0, ""};
	int rc = -EINVAL;
	try {
		if (dir && *dir) {
			rc = rep::check_dir(dir, &f);
		} else {
			f = {-EINVAL, "report: no directory"};
		}
	} catch (...) {
		f = {-ENOMEM, "report: out of memory"};
		rc = f.rc;
	}
	if (rc < 0 && err && errlen) {
		snprintf(err, errlen, "%s", f.msg.c_str());
	}
	return rc;
}

extern "C" int he_report_write(const char *dir, const he_report_input *in, char *err, size_t errlen)
{
	rep::Fail f{0, ""};
	int rc;
	if (!dir || !*dir || !in || !in->result || (!in->hand && in->n_hand) ||
	    (!in->eye && in->n_eye) || (!in->eye_missing_t && in->n_eye_missing)) {
		f = {-EINVAL, "report: no directory, no result, or a NULL stream"};
		rc = f.rc;
	} else {
		try {
			rc = rep::write_report(dir, in, &f);
		} catch (const std::bad_alloc &) {
			f = {-ENOMEM, "report: out of memory"};
			rc = f.rc;
		} catch (...) {
			f = {-EIO, "report: internal error"};
			rc = f.rc;
		}
	}
	if (rc < 0 && err && errlen) {
		snprintf(err, errlen, "%s", f.msg.c_str());
	}
	return rc;
}

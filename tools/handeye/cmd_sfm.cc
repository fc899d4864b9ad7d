// cmd_sfm.cc: `handeye sfm` (a session's frames to the camera trajectory,
// TUM, JSON summary) and `handeye calibrate` (the whole offline pipeline:
// tracker recording -> hand poses, frames -> SfM, then he_solve).
//
// Exit status (INTERFACES.md): 0 ok; 1 reconstruction/calibration failed or
// rejected (JSON still printed); 2 bad usage or unreadable input, with one
// line on stderr naming the file (and the line of rgb.txt).
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <string>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>
#include <vector>

#include "drivers/tracker.h"
#include "handeye.h"
#include "tools/handeye/cmd.h"
#include "tools/handeye/report_cli.h"

namespace
{

const size_t ERR_BYTES = 512;
const size_t JSON_BYTES = 256 * 1024;
const int MAX_THREADS = 64;

bool exists(const std::string &p)
{
	struct stat st;
	return stat(p.c_str(), &st) == 0;
}

// Prints s as a JSON string.
void json_str(FILE *f, const char *s)
{
	fputc('"', f);
	for (; *s; s++) {
		unsigned char c = (unsigned char)*s;
		if (c == '"' || c == '\\') {
			fprintf(f, "\\%c", c);
		} else if (c < 0x20) {
			fprintf(f, "\\u%04x", c);
		} else {
			fputc(c, f);
		}
	}
	fputc('"', f);
}

// ------------------------------------------------------------ frames

struct SfmRun {
	std::string session;
	bool use_camera = true; // read camera.yaml if present
	int features = 0;       // 0: default
	int threads = 0;        // 0: default
	double pp_tolerance_px =
	    HE_PP_TOLERANCE_PX; // calibrate without camera.yaml (docs/sigma.md)
	he_camera cam{};
	bool has_cam = false;
	std::vector<he_pose> poses;
	he_sfm_summary sum{};
	int frames_dropped = 0; // rgb.txt lines whose time did not increase
	std::vector<std::pair<double, std::string>> unregistered; // (t, why)
	std::vector<double> stamps;
	int channel = -1;       // colour frames: the channel tracked (BGR index)
	bool refine = true;     // calibrate: tracker-aided bundle adjustment (he_sfm_refine)
	he_sfm *keep = nullptr; // calibrate: the reconstruction, kept for he_sfm_refine
	int segments_used = 1;  // calibrate: reconstruction segments in the solve
	int frames_solved = 0;  // calibrate: eye poses in the solve (all segments)
	std::string error;      // unreadable input (exit 2)
	std::string failure;    // reconstruction failed (exit 1)
	std::string report;     // calibrate --report DIR ("" none)
};

// Reads rgb.txt ("timestamp path", '#' comments) into (line, t, path).
struct FrameRef {
	int line;
	double t;
	std::string path;
};

// Bounds of rgb.txt (docs/offline-tool-bounds.md): a line of at most 1 MiB
// without NUL bytes (a binary file or /dev/zero is refused at once), at most
// MAX_RGB_LINES lines of any kind.
const size_t MAX_RGB_LINE = 1u << 20;
const int MAX_RGB_LINES = 1 << 22;
// Timestamps as in TUM files (solver/tum.cc): |t| <= 2^33 s, and a frame more
// than 1 s behind the last one kept is a clock jump, not a repeated line.
const double MAX_ABS_T = 8589934592.0;
const double MAX_BACKSTEP_S = 1.0;

// One line of f into line (without the newline): 1, 0 at the end, or -1
// with *why set.
int bounded_line(FILE *f, std::string &line, const char **why)
{
	line.clear();
	for (;;) {
		int c = getc_unlocked(f);
		if (c == EOF) {
			if (ferror(f)) {
				*why = "read error";
				return -1;
			}
			return line.empty() ? 0 : 1;
		}
		if (c == '\n') {
			return 1;
		}
		if (c == '\0') {
			*why = "NUL byte: not a text file";
			return -1;
		}
		if (line.size() >= MAX_RGB_LINE) {
			*why = "line longer than 1048576 bytes";
			return -1;
		}
		line.push_back((char)c);
	}
}

bool read_rgb_txt(SfmRun &r, std::vector<FrameRef> &out)
{
	std::string list = r.session + "/rgb.txt";
	FILE *in = fopen(list.c_str(), "r");
	if (!in) {
		r.error = list + ": cannot open";
		return false;
	}
	std::string line;
	int no = 0, rc, at = 0, last_line = 0;
	const char *why = "";
	char jump[128];
	double last = -INFINITY;
	while ((rc = bounded_line(in, line, &why)) > 0) {
		if (++no > MAX_RGB_LINES) {
			why = "more than 4194304 lines";
			at = no;
			rc = -1;
			break;
		}
		size_t b = line.find_first_not_of(" \t\r");
		if (b == std::string::npos || line[b] == '#') {
			continue;
		}
		std::istringstream ls(line);
		FrameRef f{no, 0, ""};
		if (!(ls >> f.t >> f.path) || !std::isfinite(f.t)) {
			why = "expected 'timestamp path'";
			at = no;
			rc = -1;
			break;
		}
		if (std::fabs(f.t) > MAX_ABS_T) {
			why = "timestamp beyond +-2^33 s (seconds expected)";
			at = no;
			rc = -1;
			break;
		}
		if (f.t <= last) {
			if (last - f.t > MAX_BACKSTEP_S) {
				// a clock jump: dropping every later frame would lose them silently
				snprintf(
				    jump, sizeof(jump),
				    "timestamp %.6f is %.3g s behind line %d's (a clock jump?)",
				    f.t, last - f.t, last_line);
				why = jump;
				at = no;
				rc = -1;
				break;
			}
			r.frames_dropped++;
			continue;
		}
		last = f.t;
		last_line = no;
		out.push_back(f);
	}
	fclose(in);
	if (rc < 0) {
		r.error = list + ":" + std::to_string(at ? at : no + 1) + ": " + why;
		return false;
	}
	if (out.empty()) {
		r.error = list + ": no frames";
		return false;
	}
	return true;
}

const char *const CHANNEL_NAMES[] = {"blue", "green", "red"};
const double DOG_FINE = 1.0, DOG_COARSE = 4.0; // band of the texture measure, pixels
const double MAD_TO_SIGMA = 1.4826;
const double SECOND_DIFF_GAIN = 6.0; // 3x3 second difference: 6 sigma for white noise

// Texture-to-noise ratio of one channel: the spread of a difference of
// Gaussians over the (median-based) white-noise level of a second difference.
double channel_snr(const cv::Mat &c)
{
	cv::Mat f, a, b, k = (cv::Mat_<float>(3, 3) << 1, -2, 1, -2, 4, -2, 1, -2, 1), n;
	c.convertTo(f, CV_32F);
	cv::GaussianBlur(f, a, cv::Size(0, 0), DOG_FINE);
	cv::GaussianBlur(f, b, cv::Size(0, 0), DOG_COARSE);
	cv::Scalar mean, sd;
	cv::meanStdDev(a - b, mean, sd);
	cv::filter2D(f, n, CV_32F, k);
	n = cv::abs(n);
	std::vector<float> v(n.begin<float>(), n.end<float>());
	std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
	double noise = std::max(0.5, MAD_TO_SIGMA * v[v.size() / 2] / SECOND_DIFF_GAIN);
	return sd[0] / noise;
}

// The channel of a colour frame with the most texture over noise (tissue
// under white light: mostly red; the grey mix would add the noise of the
// dark green and blue channels to little signal).
int best_channel(const cv::Mat &bgr)
{
	std::vector<cv::Mat> ch;
	cv::split(bgr, ch);
	int best = 0;
	double score = -1;
	for (int i = 0; i < (int)ch.size(); i++) {
		double q = channel_snr(ch[i]);
		if (q > score) {
			score = q;
			best = i;
		}
	}
	return best;
}

// What image decoders write on stderr (libpng's "libpng error: Read Error"
// for a truncated PNG, libjpeg's "Corrupt JPEG data" warnings) is taken from
// file descriptor 2 while a frame decodes, and becomes part of the frame's
// error message instead of a stray line on the user's terminal.
class StderrCapture
{
      public:
	StderrCapture()
	{
		fflush(stderr);
		fd_ = memfd_create("handeye-decoder-stderr", MFD_CLOEXEC);
		saved_ = fd_ >= 0 ? dup(STDERR_FILENO) : -1;
		if (saved_ >= 0 && dup2(fd_, STDERR_FILENO) < 0) {
			close(saved_);
			saved_ = -1;
		}
	}
	~StderrCapture()
	{
		finish();
	}
	// Restores stderr; what was written meanwhile (one line, trimmed).
	std::string finish()
	{
		std::string text;
		if (saved_ >= 0) {
			fflush(stderr);
			dup2(saved_, STDERR_FILENO);
			close(saved_);
			saved_ = -1;
			char buf[512];
			ssize_t n = pread(fd_, buf, sizeof(buf) - 1, 0);
			if (n > 0) {
				text.assign(buf, (size_t)n);
			}
		}
		if (fd_ >= 0) {
			close(fd_);
			fd_ = -1;
		}
		for (char &c : text) {
			c = c == '\n' || c == '\r' || c == '\t' ? ' ' : c;
		}
		while (!text.empty() && text.back() == ' ') {
			text.pop_back();
		}
		return text;
	}

      private:
	int fd_ = -1, saved_ = -1;
};

const off_t MAX_FRAME_FILE = 256 << 20; // bytes: a 4k 16-bit PNG is < 100 MiB

// One frame as 8-bit grey: a colour frame's best channel (chosen on the
// first frame, kept for all), a grey frame as it is. Empty with *why.
cv::Mat frame_grey(SfmRun &r, const std::string &path, std::string *why)
{
	struct stat st;
	if (stat(path.c_str(), &st) != 0 || !S_ISREG(st.st_mode)) {
		*why = "not a regular file";
		return cv::Mat();
	}
	if (st.st_size > MAX_FRAME_FILE) {
		*why = "larger than 256 MiB";
		return cv::Mat();
	}
	cv::Mat img;
	{
		StderrCapture cap;
		try {
			img = cv::imread(path, cv::IMREAD_UNCHANGED);
		} catch (const cv::Exception &) {
			img = cv::Mat();
		}
		std::string said = cap.finish();
		if (img.empty()) {
			*why = "not a decodable image" + (said.empty() ? "" : " (" + said + ")");
			return cv::Mat();
		}
	}
	if (img.depth() != CV_8U) {
		*why = "not an 8-bit image";
		return cv::Mat();
	}
	if (img.channels() == 1) {
		return img;
	}
	if (img.channels() == 4) {
		cv::cvtColor(img, img, cv::COLOR_BGRA2BGR);
	}
	if (r.channel < 0) {
		r.channel = best_channel(img);
	}
	cv::Mat g;
	cv::extractChannel(img, g, r.channel);
	return g;
}

// Loads the camera (unless told not to), then every frame into a he_sfm.
bool feed_frames(SfmRun &r, he_sfm *s, const std::vector<FrameRef> &frames)
{
	std::string list = r.session + "/rgb.txt";
	for (const FrameRef &f : frames) {
		std::string path = f.path[0] == '/' ? f.path : r.session + "/" + f.path;
		std::string where = list + ":" + std::to_string(f.line) + ": " + f.path + ": ";
		if (!exists(path)) {
			r.error = where + "missing";
			return false;
		}
		std::string why;
		cv::Mat img = frame_grey(r, path, &why);
		if (img.empty()) {
			r.error = where + why;
			return false;
		}
		he_image im = {f.t, img.cols, img.rows, (int)img.step[0], img.data};
		int rc = he_sfm_add_frame(s, &im);
		if (rc < 0) {
			r.error = where + he_sfm_errmsg(s);
			return false;
		}
		r.stamps.push_back(f.t);
	}
	return true;
}

// Sanity of camera.yaml's distortion (docs/offline-tool-bounds.md). The
// radial factor f(r) = (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 +
// k6 r^6) of OpenCV's model, at undistorted normalised radii r, must map the
// image one to one: r f(r) increasing from the centre until it reaches the
// farthest corner's (distorted) radius, which it must do by 4x that radius
// (f >= 1/4: a lens shrinking its corner more than 4x is not this model),
// with 0 < f <= 2 on the way (the corner pushed out by at most its own
// distance). |k1| = 3e5 (f ~ 1e5 at the corner) or a folding barrel
// distortion are refused with the radius where it breaks.
const int DIST_SAMPLES = 1024;
const double DIST_MAX_FACTOR = 2.0;
const double DIST_MAX_REACH = 4.0;

double radial_factor(const he_camera &c, double r)
{
	double r2 = r * r, d[8] = {0, 0, 0, 0, 0, 0, 0, 0};
	std::copy(c.dist, c.dist + std::min(c.n_dist, 8), d);
	double num = 1 + r2 * (d[0] + r2 * (d[1] + r2 * d[4]));
	double den = 1 + r2 * (d[5] + r2 * (d[6] + r2 * d[7]));
	return num / den;
}

bool camera_sane(const he_camera &c, std::string *why)
{
	double corner = 0;
	for (int k = 0; k < 4; k++) {
		double x = ((k & 1) ? c.width - 1 : 0) - c.cx,
		       y = ((k & 2) ? c.height - 1 : 0) - c.cy;
		corner = std::max(corner, std::hypot(x / c.fx, y / c.fy));
	}
	for (int k = 0; k < c.n_dist && k < 8; k++) {
		if (!std::isfinite(c.dist[k])) {
			*why = "distortion coefficient " + std::to_string(k) + " is not finite";
			return false;
		}
	}
	double step = DIST_MAX_REACH * corner / DIST_SAMPLES, last = 0;
	char buf[256];
	for (int i = 1; i <= DIST_SAMPLES; i++) {
		double r = i * step, f = radial_factor(c, r), rd = r * f;
		if (!(f > 0) || f > DIST_MAX_FACTOR || !(rd > last)) {
			snprintf(buf, sizeof(buf),
			         "distortion k1 %g k2 %g: radial factor %.3g at normalised radius "
			         "%.3f (the image corner is at %.3f): not a lens (the factor must "
			         "stay in (0, %.0f] and the radius increase up to the corner)",
			         c.n_dist > 0 ? c.dist[0] : 0.0, c.n_dist > 1 ? c.dist[1] : 0.0, f,
			         r, corner, DIST_MAX_FACTOR);
			*why = buf;
			return false;
		}
		if (rd >= corner) {
			return true;
		}
		last = rd;
	}
	snprintf(buf, sizeof(buf),
	         "distortion k1 %g k2 %g shrinks the image corner (normalised radius %.3f) more "
	         "than %.0fx: not a lens",
	         c.n_dist > 0 ? c.dist[0] : 0.0, c.n_dist > 1 ? c.dist[1] : 0.0, corner,
	         DIST_MAX_REACH);
	*why = buf;
	return false;
}

bool load_camera(SfmRun &r)
{
	std::string yaml = r.session + "/camera.yaml";
	if (!r.use_camera || !exists(yaml)) {
		return true;
	}
	char err[ERR_BYTES];
	if (he_camera_read(yaml.c_str(), &r.cam, err, sizeof(err)) < 0) {
		r.error = err;
		return false;
	}
	std::string why;
	if (!camera_sane(r.cam, &why)) {
		r.error = yaml + ": " + why;
		return false;
	}
	r.has_cam = true;
	return true;
}

// Runs SfM on a session. false with r.error for unreadable input; true
// otherwise (r.failure set if nothing could be reconstructed).
bool run_sfm(SfmRun &r, bool keep = false)
{
	std::vector<FrameRef> frames;
	if (!load_camera(r) || !read_rgb_txt(r, frames)) {
		return false;
	}
	he_sfm_options o;
	he_sfm_options_init(&o);
	o.max_frames = std::max((int)frames.size(), 2);
	if (r.features > 0) {
		o.max_features = r.features;
	}
	if (r.threads > 0) {
		o.threads = r.threads;
	}
	o.pp_tolerance_px = r.pp_tolerance_px;
	he_sfm *s = he_sfm_new(&o, r.has_cam ? &r.cam : nullptr);
	if (!s) {
		r.error = r.session + ": cannot set up the reconstruction (options or camera.yaml)";
		return false;
	}
	bool ok = feed_frames(r, s, frames);
	if (ok) {
		r.poses.resize(frames.size());
		size_t n = 0;
		int rc = he_sfm_run(s, r.poses.data(), r.poses.size(), &n, &r.sum);
		r.poses.resize(rc == 0 ? n : 0);
		if (rc < 0) {
			r.failure = he_sfm_errmsg(s);
		}
		for (size_t i = 0; i < r.stamps.size(); i++) {
			const char *why = he_sfm_frame_note(s, i);
			if (why && *why) {
				r.unregistered.push_back({r.stamps[i], why});
			}
		}
	}
	if (keep && ok && r.failure.empty()) {
		r.keep = s;
	} else {
		he_sfm_free(s);
	}
	return ok;
}

// The JSON members of an SfM run (without braces).
void print_sfm_members(FILE *f, const SfmRun &r)
{
	const he_sfm_summary &s = r.sum;
	fprintf(f, "\"frames_in\": %d, \"frames_registered\": %d, \"frames_dropped\": %d, ",
	        s.frames_in, s.frames_registered, r.frames_dropped);
	fprintf(f, "\"channel\": \"%s\", ", r.channel < 0 ? "grey" : CHANNEL_NAMES[r.channel]);
	fprintf(f, "\"tracks\": %d, \"points\": %d, \"observations\": %d, ", s.tracks, s.points,
	        s.observations);
	fprintf(f, "\"reproj_rms_px\": %.4f, \"intrinsics\": \"%s\", \"fx_px\": %.3f, ",
	        s.reproj_rms_px, s.intrinsics_known ? "camera.yaml" : "estimated", s.fx_estimated);
	fprintf(f, "\"k1\": %.5f, \"k2\": %.5f, \"init_frames\": [%d, %d], ", s.k1_estimated,
	        s.k2_estimated, s.init_frames[0], s.init_frames[1]);
	fprintf(f, "\"segments\": %d, \"segment_frames\": %d, ", s.segments, s.segment_frames);
	fprintf(f, "\"tracks_relinked\": %d, \"relinked_shared\": %d, ", s.tracks_relinked,
	        s.relinked_shared);
	fprintf(f, "\"segments_used\": %d, \"frames_solved\": %d, ", r.segments_used,
	        r.frames_solved);
	fprintf(f, "\"frames_blurred\": %d, \"sharpness_median\": %.1f, \"blur_threshold\": %.1f, ",
	        s.frames_blurred, s.sharpness_median, s.blur_threshold);
	fprintf(f, "\"track_ms\": %.1f, \"elapsed_ms\": %.1f, \"message\": ", s.track_ms,
	        s.elapsed_ms);
	json_str(f, s.message);
	fprintf(f, ", \"unregistered\": [");
	for (size_t i = 0; i < r.unregistered.size(); i++) {
		fprintf(f, "%s{\"t\": %.6f, \"why\": ", i ? ", " : "", r.unregistered[i].first);
		json_str(f, r.unregistered[i].second.c_str());
		fputc('}', f);
	}
	fputc(']', f);
}

// Parses "--threads N"-style integers in [lo, hi].
bool parse_int(const char *s, int lo, int hi, int &ret)
{
	char *end = nullptr;
	errno = 0;
	long v = strtol(s, &end, 10);
	if (end == s || *end || errno || v < lo || v > hi) {
		return false;
	}
	ret = (int)v;
	return true;
}

// Parses a number in [lo, hi].
bool parse_double(const char *s, double lo, double hi, double &ret)
{
	char *end = nullptr;
	errno = 0;
	double v = strtod(s, &end);
	if (end == s || *end || errno || !(v >= lo && v <= hi)) {
		return false;
	}
	ret = v;
	return true;
}

// Common options of sfm and calibrate; returns the index of the first
// positional argument's value in *session, or false on bad usage.
bool parse_common(int argc, char **argv, SfmRun &r, std::string *out, const char *usage)
{
	for (int i = 1; i < argc; i++) {
		std::string a = argv[i];
		bool has = i + 1 < argc;
		if (a == "-o" && out && has) {
			*out = argv[++i];
		} else if (a == "--no-camera") {
			r.use_camera = false;
		} else if (a == "--no-refine" && !out) {
			r.refine = false;
		} else if (a == "--report" && !out && has) {
			r.report = argv[++i];
		} else if (a == "--features" && has &&
		           parse_int(argv[i + 1], 8, 5000, r.features)) {
			i++;
		} else if (a == "--threads" && has &&
		           parse_int(argv[i + 1], 1, MAX_THREADS, r.threads)) {
			i++;
		} else if (a == "--pp-tolerance" && !out && has &&
		           parse_double(argv[i + 1], 0, HE_PP_TOLERANCE_MAX_PX,
		                        r.pp_tolerance_px)) {
			i++;
		} else if (a == "-h" || a == "--help") {
			fputs(usage, stdout);
			exit(HANDEYE_EXIT_OK);
		} else if (a[0] != '-' && r.session.empty()) {
			r.session = a;
		} else {
			if (a[0] == '-' && a.size() > 1) {
				bool valued = a == "--features" || a == "--threads" ||
				              (a == "-o" && out) || (a == "--pp-tolerance" && !out);
				if (valued && has) {
					fprintf(stderr,
					        "handeye %s: bad value '%s' for %s (see --help)\n",
					        argv[0], argv[i + 1], a.c_str());
				} else if (valued) {
					fprintf(stderr,
					        "handeye %s: %s needs a value (see --help)\n",
					        argv[0], a.c_str());
				} else {
					fprintf(stderr,
					        "handeye %s: unknown option %s (see --help)\n",
					        argv[0], a.c_str());
				}
			} else {
				fprintf(stderr, "handeye %s: one SESSION only ('%s')\n", argv[0],
				        a.c_str());
			}
			return false;
		}
	}
	if (r.session.empty()) {
		fprintf(stderr, "%s", usage);
		return false;
	}
	return true;
}

const char *SFM_USAGE =
    "usage: handeye sfm SESSION [-o EYE.tum] [--no-camera] [--features N] [--threads N]\n"
    "  reconstructs the camera trajectory of SESSION/rgb.txt (TUM, default SESSION/eye.tum)\n"
    "  --no-camera  ignore camera.yaml: estimate focal length and radial distortion\n";

} // namespace

HANDEYE_COMMAND(sfm, "structure-from-motion: a session's frames to the eye trajectory (TUM)")
{
	SfmRun r;
	std::string out;
	if (!parse_common(argc, argv, r, &out, SFM_USAGE)) {
		return HANDEYE_EXIT_USAGE;
	}
	if (out.empty()) {
		out = r.session + "/eye.tum";
	}
	if (!run_sfm(r)) {
		fprintf(stderr, "handeye sfm: %s\n", r.error.c_str());
		return HANDEYE_EXIT_USAGE;
	}
	if (r.failure.empty()) {
		char err[ERR_BYTES];
		std::string note = "handeye sfm of " + r.session;
		if (he_tum_write(out.c_str(), r.poses.data(), r.poses.size(), note.c_str(), err,
		                 sizeof(err)) < 0) {
			fprintf(stderr, "handeye sfm: %s\n", err);
			return HANDEYE_EXIT_USAGE;
		}
	}
	bool ok = r.failure.empty();
	printf("{\"status\": \"%s\", \"reason\": ", ok ? "ok" : "failed");
	json_str(stdout, r.failure.c_str());
	printf(", \"session\": ");
	json_str(stdout, r.session.c_str());
	printf(", \"output\": ");
	json_str(stdout, ok ? out.c_str() : "");
	printf(", ");
	print_sfm_members(stdout, r);
	printf("}\n");
	return ok ? HANDEYE_EXIT_OK : HANDEYE_EXIT_REJECTED;
}

namespace
{

// ------------------------------------------------------------ hand poses

struct Hand {
	std::vector<he_pose> poses;
	std::string source; // "tracker.pcap" or "hand.tum"
	int body = -1;
	unsigned long datagrams = 0, bad = 0, without_body = 0, dropped = 0;
	std::vector<double> ts_minus_capture; // per datagram: tracker ts - capture time
	std::string warning;                  // e.g. a capture cut inside a record
	std::string error;
};

// trk_decode_each's frames into h: every frame's tracker ts minus its capture
// time (for the time prior), a pose for each frame with one.
void hand_frame(void *ctx, const trk_decode_frame *f)
{
	Hand &h = *static_cast<Hand *>(ctx);
	h.ts_minus_capture.push_back(f->tracker_ts - f->capture_s);
	if (!f->has_pose) {
		return;
	}
	he_pose p;
	p.t = f->tracker_ts;
	std::copy(f->p, f->p + 3, p.p);
	std::copy(f->q, f->q + 4, p.q);
	h.poses.push_back(p);
}

// Decodes tracker.pcap with drivers/trk_decode.c (the DTrack parser,
// duplicate rule and midnight unwrapping of the live driver, as
// `handeye decode-tracker`), for the body tracked in the most frames.
bool read_pcap(const std::string &path, Hand &h)
{
	char err[ERR_BYTES];
	trk_decode_summary s;
	if (trk_decode_each(path.c_str(), -1, hand_frame, &h, &s, err, sizeof(err)) < 0) {
		h.error = err;
		return false;
	}
	if (strcmp(s.format, "pcap") != 0) {
		h.error = path + ": not a capture file";
		return false;
	}
	h.body = s.body;
	h.datagrams = s.datagrams;
	h.bad = s.bad + s.no_ts;
	h.without_body = s.frames_without_body;
	h.dropped = s.duplicates + s.not_increasing;
	h.source = "tracker.pcap";
	if (s.truncated) {
		// read up to the cut, as decode-tracker and the daemon's pcap backend do
		h.warning = "tracker.pcap is cut inside a record (a killed capture): read up to "
		            "the cut, " +
		            std::to_string(s.datagrams) + " datagrams, " + std::to_string(s.poses) +
		            " poses";
	}
	if (h.poses.empty()) {
		if (s.datagrams == 0) {
			h.error =
			    path + (s.truncated ? ": cut inside its first record: no datagrams"
			                        : ": no UDP datagrams");
		} else if (s.frames == 0) {
			h.error = path + ": none of the " + std::to_string(s.datagrams) +
			          " datagrams is a DTrack frame";
		} else {
			h.error = path + ": no tracked poses of any body in " +
			          std::to_string(s.frames) + " frames";
		}
		return false;
	}
	return true;
}

bool read_hand(const std::string &session, Hand &h)
{
	std::string pcap = session + "/tracker.pcap", tum = session + "/hand.tum";
	if (exists(pcap)) {
		return read_pcap(pcap, h);
	}
	if (!exists(tum)) {
		h.error = session + ": neither tracker.pcap nor hand.tum";
		return false;
	}
	char err[ERR_BYTES];
	he_pose *p = nullptr;
	size_t n = 0, dropped = 0;
	if (he_tum_read(tum.c_str(), &p, &n, &dropped, err, sizeof(err)) < 0) {
		h.error = err;
		return false;
	}
	h.poses.assign(p, p + n);
	h.dropped = dropped;
	he_free(p);
	h.source = "hand.tum";
	return true;
}

// ------------------------------------------------------------ time prior

double median(std::vector<double> v)
{
	std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
	return v[v.size() / 2];
}

// The centre of the solver's offset search, d0 with camera t ~ tracker
// t + d0. Three cases, from the recordings' own stamps:
//  - the camera and tracker spans overlap: the clocks are comparable, 0;
//  - the camera stamps overlap the pcap capture times (a camera stamped in
//    CLOCK_REALTIME): the tracker's lead over the capture clock, median of
//    ts - capture time over the datagrams (network latency included);
//  - otherwise (e.g. a monotonic camera clock against seconds since
//    midnight): the spans' midpoints aligned, as both recordings start and
//    stop together.
double time_prior(const Hand &h, const std::vector<he_pose> &eye, const char **ret_how)
{
	double e0 = eye.front().t, e1 = eye.back().t;
	double h0 = h.poses.front().t, h1 = h.poses.back().t;
	if (e0 < h1 && h0 < e1) {
		*ret_how = "clocks overlap";
		return 0;
	}
	if (!h.ts_minus_capture.empty()) {
		double lead = median(h.ts_minus_capture);
		double c0 = h0 - lead, c1 = h1 - lead;
		if (e0 < c1 && c0 < e1) {
			*ret_how = "camera in capture clock";
			return lead;
		}
	}
	*ret_how = "span midpoints";
	return 0.5 * (h0 + h1) - 0.5 * (e0 + e1);
}

const char *CAL_USAGE =
    "usage: handeye calibrate SESSION [--no-camera] [--no-refine] [--features N] [--threads N]\n"
    "       [--report DIR] [--pp-tolerance PX]\n"
    "  tracker.pcap (else hand.tum) -> hand poses; rgb.txt frames -> SfM; he_solve with\n"
    "  the time offset searched around a prior from the recordings' stamps and the scale\n"
    "  estimated; then the tracker-aided bundle adjustment (he_sfm_refine; --no-refine:\n"
    "  skip it). Prints the result JSON of INTERFACES.md (plus \"sfm\" and \"hand\").\n"
    "  --report DIR  also write the calibration report DIR/index.html (figures; offline)\n"
    "  --pp-tolerance PX  without camera.yaml: standard deviation per axis of the\n"
    "                principal point about the image centre (the mounting tolerance),\n"
    "                in sigma; default 5, 0 leaves it out (docs/sigma.md)\n";

// Prints the result JSON with the pipeline's own members appended.
void print_result(const he_result &res, const SfmRun &r, const Hand &h, double prior,
                  const char *how)
{
	std::vector<char> buf(JSON_BYTES);
	int n = he_result_to_json(&res, nullptr, 0, buf.data(), buf.size());
	std::string js = n > 0 ? std::string(buf.data(), n) : std::string("{}");
	size_t close = js.rfind('}');
	fwrite(js.data(), 1, close, stdout);
	printf(", \"hand\": {\"source\": \"%s\", \"poses\": %zu, \"body\": %d, ", h.source.c_str(),
	       h.poses.size(), h.body);
	printf("\"datagrams\": %lu, \"bad\": %lu, \"without_body\": %lu, \"dropped\": %lu, ",
	       h.datagrams, h.bad, h.without_body, h.dropped);
	printf("\"warning\": ");
	json_str(stdout, h.warning.c_str());
	printf("}, ");
	printf("\"time_offset_prior_s\": %.6f, \"time_offset_prior\": \"%s\", \"sfm\": {", prior,
	       how);
	print_sfm_members(stdout, r);
	printf("}}\n");
}

// --report DIR: the calibration report of this run (report/report.h);
// 0 (also without --report) or -errno, the message printed.
int cal_report(const SfmRun &r, const Hand &h, const he_result &res, const he_solve_options *o,
               double prior, const char *how)
{
	if (r.report.empty()) {
		return 0;
	}
	const he_sfm_summary &s = r.sum;
	std::string details =
	    "Hand poses: " + h.source + ", " + std::to_string(h.poses.size()) + " poses" +
	    (h.body >= 0 ? " of body " + std::to_string(h.body) : std::string()) + "\n";
	char line[512];
	snprintf(line, sizeof(line),
	         "Structure-from-motion: %d of %d frames registered, reprojection RMS %.2f px, "
	         "intrinsics %s (f %.1f px); %s\n",
	         s.frames_registered, s.frames_in, s.reproj_rms_px,
	         s.intrinsics_known ? "from camera.yaml" : "estimated", s.fx_estimated, s.message);
	details += line;
	snprintf(line, sizeof(line), "Time offset search: around %.3f s (%s)\n", prior, how);
	details += *how ? line : "";
	std::vector<double> missing;
	for (const auto &u : r.unregistered) {
		missing.push_back(u.first);
	}
	he_report_input in{};
	in.title = r.session.c_str();
	in.source = "handeye calibrate";
	in.hand = h.poses.data();
	in.n_hand = h.poses.size();
	in.eye = r.poses.data();
	in.n_eye = r.poses.size();
	in.eye_missing_t = missing.data();
	in.n_eye_missing = missing.size();
	in.result = &res;
	in.options = o;
	in.details = details.c_str();
	return handeye_report_write("calibrate", r.report.c_str(), &in);
}

} // namespace

HANDEYE_COMMAND(calibrate, "the whole offline pipeline on a session: tracker + SfM + hand-eye")
{
	SfmRun r;
	if (!parse_common(argc, argv, r, nullptr, CAL_USAGE) ||
	    (!r.report.empty() && handeye_report_check("calibrate", r.report.c_str()) < 0)) {
		return HANDEYE_EXIT_USAGE;
	}
	Hand h;
	if (!read_hand(r.session, h)) {
		fprintf(stderr, "handeye calibrate: %s\n", h.error.c_str());
		return HANDEYE_EXIT_USAGE;
	}
	if (!run_sfm(r, true)) {
		fprintf(stderr, "handeye calibrate: %s\n", r.error.c_str());
		return HANDEYE_EXIT_USAGE;
	}
	he_result res{};
	double prior = 0;
	const char *how = "";
	if (!r.failure.empty()) {
		res.status = HE_STATUS_FAILED;
		snprintf(res.reason, sizeof(res.reason), "structure-from-motion failed: %s",
		         r.failure.c_str());
		print_result(res, r, h, prior, how);
		return cal_report(r, h, res, nullptr, prior, how) < 0 ? HANDEYE_EXIT_USAGE
		                                                      : HANDEYE_EXIT_REJECTED;
	}
	prior = time_prior(h, r.poses, &how);
	he_solve_options o;
	he_solve_options_init(&o);
	o.time_offset_auto = 1;
	o.time_offset_s = prior;
	o.scale_estimate = 1;
	he_solver *s = he_solver_new(&o);
	if (!s) {
		fprintf(stderr, "handeye calibrate: cannot make a solver\n");
		return HANDEYE_EXIT_USAGE;
	}
	r.frames_solved = (int)r.poses.size();
	int rc = r.keep ? he_sfm_solve(r.keep, &o, h.poses.data(), h.poses.size(), &res,
	                               &r.segments_used, &r.frames_solved)
	                : he_solve(s, h.poses.data(), h.poses.size(), r.poses.data(),
	                           r.poses.size(), &res);
	if (rc < 0) {
		res = he_result{};
		res.status = HE_STATUS_FAILED;
		snprintf(res.reason, sizeof(res.reason), "%s",
		         r.keep ? he_sfm_errmsg(r.keep) : he_solver_errmsg(s));
	}
	he_solver_free(s);
	if (r.keep && r.refine &&
	    he_sfm_refine(r.keep, h.poses.data(), h.poses.size(), o.max_gap_s, &res) < 0) {
		snprintf(res.refine_note, sizeof(res.refine_note), "%s", he_sfm_errmsg(r.keep));
	}
	he_sfm_free(r.keep);
	print_result(res, r, h, prior, how);
	if (cal_report(r, h, res, &o, prior, how) < 0) {
		return HANDEYE_EXIT_USAGE;
	}
	return res.status == HE_STATUS_OK ? HANDEYE_EXIT_OK : HANDEYE_EXIT_REJECTED;
}

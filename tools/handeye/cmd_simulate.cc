// cmd_simulate.cc: `handeye simulate OUT [options]`, a synthetic session with
// ground truth (sim/session.hh does the work; see the README's
// simulator section for the files and every flag).
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <getopt.h>
#include <string>

#include "sim/session.hh"
#include "tools/handeye/cmd.h"

namespace
{

const char kUsage[] =
    "usage: handeye simulate OUT [--seed N] [--frames N | --duration S] [--fps F]\n"
    "         [--width W --height H] [--fov DEG] [--motion free|trocar] [--time-offset S]\n"
    "         [--tracker-rate HZ] [--occlusion FRAC] [--drop FRAC] [--no-texture] [--still] "
    "[--hold]\n"
    "         [--eye-noise READ[,SHOT]] [--hand-noise MM,DEG] [--jitter S]\n"
    "         [--tracker-start S] [--threads N]\n"
    "         [--sweep DEG_S] [--exposure MS [--subframes N]] [--rolling-shutter MS]\n"
    "         [--gain-change STOPS[,HZ]] [--slip-deg D --slip-at T [--slip-axis X,Y,Z]]\n"
    "Writes a synthetic session directory OUT (created; must be empty): rgb.txt, rgb/*.png,\n"
    "camera.yaml, tracker.pcap, hand.tum, camera_truth.tum and truth.json.\n"
    "What real hand-held video has (all off by default; truth.json settings and\n"
    "motion_stats record them):\n"
    "  --sweep DEG_S        fast hand-held sweeps: the motion runs through its path faster,\n"
    "                       with this median angular speed (0-400; real hand-held footage:\n"
    "                       64, 90th percentile 105, peaks 150-180)\n"
    "  --exposure MS        motion blur: each pixel averages the scene over this shutter time\n"
    "                       (0-100 ms, at most the frame period)\n"
    "  --subframes N        instants averaged over the exposure (1-64; default: enough that\n"
    "                       the image moves at most 1 px between two, 2 to 64)\n"
    "  --rolling-shutter MS rows read out one after the other over MS (first to last row);\n"
    "                       a frame's stamp and camera_truth.tum are the middle row's instant\n"
    "  --gain-change STOPS[,HZ]  the sensor gain (auto exposure) wanders within +- STOPS\n"
    "                       (0-3) with components up to HZ (default 0.25)\n"
    "A slip, for handeyed's live check (truth.json \"slip\" says X before and after):\n"
    "  --slip-deg D         X turns by D degrees (-90..90) at --slip-at T seconds after the\n"
    "                       first frame: the marker's poses follow the turned X from then on\n"
    "  --slip-axis X,Y,Z    its axis in the camera frame (default 0,0,1: the optical axis,\n"
    "                       the camera head turning on the scope)\n";

enum {
	OPT_SEED = 256,
	OPT_FRAMES,
	OPT_DURATION,
	OPT_FPS,
	OPT_WIDTH,
	OPT_HEIGHT,
	OPT_FOV,
	OPT_MOTION,
	OPT_OFFSET,
	OPT_RATE,
	OPT_OCCLUSION,
	OPT_DROP,
	OPT_NO_TEXTURE,
	OPT_STILL,
	OPT_HOLD,
	OPT_EYE_NOISE,
	OPT_HAND_NOISE,
	OPT_JITTER,
	OPT_START,
	OPT_THREADS,
	OPT_SWEEP,
	OPT_EXPOSURE,
	OPT_SUBFRAMES,
	OPT_READOUT,
	OPT_GAIN,
	OPT_SLIP_DEG,
	OPT_SLIP_AT,
	OPT_SLIP_AXIS,
	OPT_HELP,
};

const struct option kOptions[] = {
    {"seed", required_argument, nullptr, OPT_SEED},
    {"frames", required_argument, nullptr, OPT_FRAMES},
    {"duration", required_argument, nullptr, OPT_DURATION},
    {"fps", required_argument, nullptr, OPT_FPS},
    {"width", required_argument, nullptr, OPT_WIDTH},
    {"height", required_argument, nullptr, OPT_HEIGHT},
    {"fov", required_argument, nullptr, OPT_FOV},
    {"motion", required_argument, nullptr, OPT_MOTION},
    {"time-offset", required_argument, nullptr, OPT_OFFSET},
    {"tracker-rate", required_argument, nullptr, OPT_RATE},
    {"occlusion", required_argument, nullptr, OPT_OCCLUSION},
    {"drop", required_argument, nullptr, OPT_DROP},
    {"no-texture", no_argument, nullptr, OPT_NO_TEXTURE},
    {"still", no_argument, nullptr, OPT_STILL},
    {"hold", no_argument, nullptr, OPT_HOLD},
    {"eye-noise", required_argument, nullptr, OPT_EYE_NOISE},
    {"hand-noise", required_argument, nullptr, OPT_HAND_NOISE},
    {"jitter", required_argument, nullptr, OPT_JITTER},
    {"tracker-start", required_argument, nullptr, OPT_START},
    {"threads", required_argument, nullptr, OPT_THREADS},
    {"sweep", required_argument, nullptr, OPT_SWEEP},
    {"exposure", required_argument, nullptr, OPT_EXPOSURE},
    {"subframes", required_argument, nullptr, OPT_SUBFRAMES},
    {"rolling-shutter", required_argument, nullptr, OPT_READOUT},
    {"gain-change", required_argument, nullptr, OPT_GAIN},
    {"slip-deg", required_argument, nullptr, OPT_SLIP_DEG},
    {"slip-at", required_argument, nullptr, OPT_SLIP_AT},
    {"slip-axis", required_argument, nullptr, OPT_SLIP_AXIS},
    {"help", no_argument, nullptr, OPT_HELP},
    {nullptr, 0, nullptr, 0},
};

// Parses a finite number that fills s; false otherwise.
bool number(const char *s, double *ret)
{
	char *end = nullptr;
	errno = 0;
	double v = strtod(s, &end);
	if (end == s || *end != '\0' || errno != 0 || !std::isfinite(v)) {
		return false;
	}
	*ret = v;
	return true;
}

bool integer(const char *s, long long lo, long long hi, long long *ret)
{
	char *end = nullptr;
	errno = 0;
	long long v = strtoll(s, &end, 10);
	if (end == s || *end != '\0' || errno != 0 || v < lo || v > hi) {
		return false;
	}
	*ret = v;
	return true;
}

// "A" or "A,B": the second value is kept as it was when absent.
bool pair(const char *s, double *a, double *b, bool b_required)
{
	std::string t(s);
	size_t comma = t.find(',');
	if (comma == std::string::npos) {
		return !b_required && number(t.c_str(), a);
	}
	return number(t.substr(0, comma).c_str(), a) && number(t.substr(comma + 1).c_str(), b);
}

// "X,Y,Z": three numbers.
bool triple(const char *s, double *v)
{
	std::string t(s);
	size_t a = t.find(','), b = a == std::string::npos ? a : t.find(',', a + 1);
	return b != std::string::npos && number(t.substr(0, a).c_str(), &v[0]) &&
	       number(t.substr(a + 1, b - a - 1).c_str(), &v[1]) &&
	       number(t.substr(b + 1).c_str(), &v[2]);
}

// What the user can fix (a bad OUT or option): exit 2; anything else failed.
bool usage_error(int rc)
{
	return rc == -EINVAL || rc == -EEXIST || rc == -ENOENT || rc == -ENOTDIR || rc == -EACCES ||
	       rc == -EROFS;
}

// s with '"', '\\' and control characters escaped for a JSON string.
std::string json_escape(const char *s)
{
	std::string out;
	for (; *s; s++) {
		if (*s == '"' || *s == '\\') {
			out += '\\';
			out += *s;
		} else if ((unsigned char)*s < 0x20) {
			char b[8];
			snprintf(b, sizeof(b), "\\u%04x", *s);
			out += b;
		} else {
			out += *s;
		}
	}
	return out;
}

// Applies one option to o; false on a bad value.
bool apply(int c, const char *arg, he::sim::SessionOptions &o)
{
	long long v = 0;
	double mm = 0, deg = 0;
	switch (c) {
	case OPT_SEED:
		return integer(arg, 0, (1LL << 62), &v) && ((o.seed = (uint64_t)v), true);
	case OPT_FRAMES:
		return integer(arg, 2, 20000, &v) && ((o.frames = (int)v), true);
	case OPT_DURATION:
		return number(arg, &o.duration_s) && ((o.frames = 0), true);
	case OPT_FPS:
		return number(arg, &o.fps);
	case OPT_WIDTH:
		return integer(arg, 16, 8192, &v) && ((o.width = (int)v), true);
	case OPT_HEIGHT:
		return integer(arg, 16, 8192, &v) && ((o.height = (int)v), true);
	case OPT_FOV:
		return number(arg, &deg) &&
		       ((o.corner_tan = he::sim::corner_tan_of_fov(deg)), true);
	case OPT_MOTION:
		if (!strcmp(arg, "free") || !strcmp(arg, "trocar")) {
			o.motion = !strcmp(arg, "free") ? he::sim::MotionKind::free
			                                : he::sim::MotionKind::trocar;
			return true;
		}
		return false;
	case OPT_OFFSET:
		return number(arg, &o.time_offset_s);
	case OPT_RATE:
		return number(arg, &o.tracker_rate_hz);
	case OPT_OCCLUSION:
		return number(arg, &o.occlusion);
	case OPT_DROP:
		return number(arg, &o.drop);
	case OPT_EYE_NOISE:
		return pair(arg, &o.read_noise, &o.shot_noise, false);
	case OPT_HAND_NOISE:
		if (!pair(arg, &mm, &deg, true)) {
			return false;
		}
		o.hand_pos_sigma_m = mm / 1000;
		o.hand_rot_sigma_deg = deg;
		return true;
	case OPT_JITTER:
		return number(arg, &o.camera_jitter_s);
	case OPT_START:
		return number(arg, &o.tracker_start_s) && o.tracker_start_s >= 0;
	case OPT_THREADS:
		return integer(arg, 1, 64, &v) && ((o.threads = (int)v), true);
	case OPT_SWEEP:
		return number(arg, &o.sweep_deg_s);
	case OPT_EXPOSURE:
		return number(arg, &mm) && ((o.exposure_s = mm / 1000), true);
	case OPT_SUBFRAMES:
		return integer(arg, 1, 64, &v) && ((o.subframes = (int)v), true);
	case OPT_READOUT:
		return number(arg, &mm) && ((o.readout_s = mm / 1000), true);
	case OPT_GAIN:
		return pair(arg, &o.gain_stops, &o.gain_hz, false);
	case OPT_SLIP_DEG:
		return number(arg, &o.slip_deg);
	case OPT_SLIP_AT:
		return number(arg, &o.slip_at_s);
	case OPT_SLIP_AXIS:
		return triple(arg, o.slip_axis);
	}
	return false;
}

} // namespace

HANDEYE_COMMAND(simulate, "write a synthetic session with ground truth (truth.json)")
{
	he::sim::SessionOptions o;
	optind = 1;
	opterr = 0;
	int c;
	while ((c = getopt_long(argc, argv, "", kOptions, nullptr)) != -1) {
		if (c == OPT_HELP) {
			fputs(kUsage, stdout);
			return HANDEYE_EXIT_OK;
		}
		if (c == OPT_NO_TEXTURE) {
			o.texture = false;
			continue;
		}
		if (c == OPT_STILL) {
			o.still = true;
			continue;
		}
		if (c == OPT_HOLD) {
			o.hold = true;
			continue;
		}
		if (c == '?' || c == ':') {
			const char *a = argv[optind - 1];
			bool known = false;
			for (const option *k = kOptions; k->name; k++) {
				size_t n = strlen(k->name);
				known =
				    known || (!strncmp(a, "--", 2) && !strncmp(a + 2, k->name, n) &&
				              (a[2 + n] == '\0' || a[2 + n] == '='));
			}
			fprintf(stderr,
			        known ? "handeye simulate: %s needs a value (see --help)\n"
			              : "handeye simulate: unknown option %s (see --help)\n",
			        a);
			return HANDEYE_EXIT_USAGE;
		}
		if (!apply(c, optarg, o)) {
			fprintf(stderr, "handeye simulate: bad value '%s' for %s\n%s", optarg,
			        argv[optind - 2 >= 0 ? optind - 2 : 0], kUsage);
			return HANDEYE_EXIT_USAGE;
		}
	}
	if (optind != argc - 1) {
		fprintf(stderr, "handeye simulate: exactly one output directory expected\n%s",
		        kUsage);
		return HANDEYE_EXIT_USAGE;
	}
	std::string why = he::sim::check_options(o);
	if (!why.empty()) {
		fprintf(stderr, "handeye simulate: %s\n", why.c_str());
		return HANDEYE_EXIT_USAGE;
	}
	const char *out = argv[optind];
	he::sim::SessionSummary s;
	std::string err;
	int rc = he::sim::write_session(out, o, &s, &err);
	if (rc < 0) {
		fprintf(stderr, "handeye simulate: %s\n", err.c_str());
		if (usage_error(rc)) {
			return HANDEYE_EXIT_USAGE;
		}
		printf("{\"status\": \"failed\", \"reason\": \"could not write the session\"}\n");
		return HANDEYE_EXIT_REJECTED;
	}
	printf("{\"status\": \"ok\", \"session\": \"%s\", \"frames_exposed\": %d, "
	       "\"frames_written\": %d, \"tracker_frames\": %d, \"tracker_occluded\": %d, "
	       "\"tracker_start_s\": %.6f, \"elapsed_ms\": %.0f}\n",
	       json_escape(out).c_str(), s.frames_exposed, s.frames_written, s.tracker_frames,
	       s.tracker_occluded, s.tracker_start_s, s.elapsed_s * 1000);
	return HANDEYE_EXIT_OK;
}

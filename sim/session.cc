// session.cc: the plan of a synthetic session (timing of both clocks, tracker
// noise, occlusions, drops, scene placement) and the parallel frame renderer
// that writes it. See session.hh.
#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <dirent.h>
#include <mutex>
#include <opencv2/imgcodecs.hpp>
#include <sys/stat.h>
#include <thread>

#include "sim/session.hh"

namespace he
{
namespace sim
{

namespace
{

constexpr double kDeg = M_PI / 180;
constexpr double kDayS = 86400;
constexpr double kStartMinS = 3600, kStartSpanS = 72000; // seeded start: 01:00..21:00 UTC
constexpr double kTissueSideFactor = 4; // tissue side / motion's 70-degree half extent
constexpr double kTissueSideMin = 0.20, kTissueSideMax = 0.45;
constexpr int kPngCompression = 1; // fast: noisy frames hardly compress anyway
constexpr double kMaxFps = 240, kMaxRate = 1000, kMaxDuration = 600;
constexpr int kMaxFrames = 20000;
constexpr uint64_t kFrameStartSpan = 1000000; // DTrack fr of the first datagram: seeded below
// Salts of the independent random streams (all derived from the seed).
constexpr uint64_t kSaltTiming = 0x7131, kSaltTrack = 0x7472, kSaltNoise = 0x6e6f;
constexpr uint64_t kSaltTissue = 0x7469, kSaltStart = 0x7374, kSaltGain = 0x6761;
constexpr int kGainTerms = 2;
constexpr double kMaxSlipDeg = 90;
constexpr double kMaxSweep = 400, kMaxExposure = 0.1, kMaxReadout = 0.1, kMaxGainStops = 3;

MotionOptions motion_options(const SessionOptions &o)
{
	MotionOptions m;
	m.kind = o.motion;
	int n = o.frames > 0 ? o.frames : (int)std::lround(o.duration_s * o.fps);
	m.duration_s = std::max(n - 1, 1) / o.fps + 2 * o.margin_s;
	m.seed = (unsigned)(o.seed & 0xffffffffu);
	m.sweep_deg_s = o.sweep_deg_s;
	return m;
}

// Three independent standard normal numbers.
Eigen::Vector3d gauss3(Splitmix &rng)
{
	double x = rng.normal(), y = rng.normal();
	return Eigen::Vector3d(x, y, rng.normal());
}

// Camera exposures: regular instants, jittered stamps, Bernoulli drops.
void plan_frames(Plan &p)
{
	const SessionOptions &o = p.opt;
	Splitmix rng(hash64(o.seed ^ kSaltTiming));
	int n = o.frames > 0 ? o.frames : (int)std::lround(o.duration_s * o.fps);
	p.frames.resize(n);
	for (int k = 0; k < n; k++) {
		PlanFrame &f = p.frames[k];
		f.index = k;
		f.tau = o.margin_s + k / o.fps;
		// Jitter well below a frame period keeps the stamps increasing.
		double jit = std::clamp(rng.normal(), -3.0, 3.0) * o.camera_jitter_s;
		f.stamp = p.start_s + f.tau - o.time_offset_s + jit;
		f.kept = !(rng.uniform() < o.drop);
		f.T_tracker_camera = plan_camera(p, f.tau);
	}
	for (PlanFrame &f : p.frames) { // after the draws above: those stay as they were
		f.gain = plan_gain(p, f.tau);
		if (o.exposure_s > 0) {
			f.blur_px = plan_image_motion_px(p, f.tau - o.exposure_s / 2,
			                                 f.tau + o.exposure_s / 2);
			f.subframes = o.subframes > 0
			                  ? o.subframes
			                  : std::clamp((int)std::ceil(f.blur_px / kSubframePx),
			                               kMinAutoSubframes, kMaxSubframes);
		}
	}
}

// Tracker datagrams: regular instants over the whole motion, the measured
// marker pose with body-frame rotation noise and tracker-frame position
// noise, occlusion bursts from a two-state Markov chain whose stationary
// share of occluded frames is opt.occlusion, capture latency.
void plan_track(Plan &p)
{
	const SessionOptions &o = p.opt;
	Splitmix rng(hash64(o.seed ^ kSaltTrack));
	int n = (int)std::floor(p.motion_opt.duration_s * o.tracker_rate_hz) + 1;
	double leave = 1 / std::max(1.0, o.occlusion_burst_s * o.tracker_rate_hz);
	double enter = o.occlusion < 1 ? leave * o.occlusion / (1 - o.occlusion) : 1;
	bool occluded = rng.uniform() < o.occlusion;
	uint32_t fr0 = (uint32_t)(hash64(o.seed ^ kSaltStart) % kFrameStartSpan);
	Rigid X_inv = inverse(p.motion.X()), X_after_inv = inverse(p.X_after());
	p.track.resize(n);
	for (int j = 0; j < n; j++) {
		PlanTrack &s = p.track[j];
		s.frame = fr0 + (uint32_t)j;
		s.tau = j / o.tracker_rate_hz;
		s.ts_us = std::llround((p.start_s + s.tau) * 1e6);
		double lat = o.net_latency_s - o.net_jitter_s +
		             o.net_jitter_s * -std::log(1 - rng.uniform());
		s.capture_us = o.capture_day * 1000000 + s.ts_us + std::llround(lat * 1e6);
		if (j > 0) {
			occluded = occluded ? !(rng.uniform() < leave) : rng.uniform() < enter;
		}
		s.visible = !occluded;
		Rigid H = compose(plan_camera(p, s.tau), p.slipped(s.tau) ? X_after_inv : X_inv);
		H.R = H.R * expmap(gauss3(rng) * (o.hand_rot_sigma_deg * kDeg));
		H.t += gauss3(rng) * o.hand_pos_sigma_m;
		s.T_tracker_marker = H;
	}
}

} // namespace

Rigid tissue_frame(const Plan &p, const Tissue &tissue)
{
	double h0 = 0;
	tissue.height(0, 0, &h0);
	Rigid S;
	S.R = Eigen::Vector3d(1, -1, -1).asDiagonal();
	S.t = Eigen::Vector3d(0, 0, h0);
	return compose(p.motion.scene().T_tracker_scene, S);
}

double plan_gain(const Plan &p, double tau)
{
	const SessionOptions &o = p.opt;
	if (!(o.gain_stops > 0)) {
		return 1;
	}
	// Two components in [gain_hz / 4, gain_hz] sharing the amplitude, phases
	// and frequencies from the seed: |w| <= 1.
	Splitmix rng(hash64(o.seed ^ kSaltGain));
	double w = 0;
	for (int k = 0; k < kGainTerms; k++) {
		double f = rng.uniform(0.25 * o.gain_hz, o.gain_hz), ph = rng.uniform(0, 2 * M_PI);
		w += std::sin(2 * M_PI * f * tau + ph) / kGainTerms;
	}
	return std::exp2(o.gain_stops * w);
}

double plan_image_motion_px(const Plan &p, double tau0, double tau1)
{
	Rigid a = plan_camera(p, tau0), b = plan_camera(p, tau1);
	double ang = Eigen::AngleAxisd(a.R.transpose() * b.R).angle();
	double lateral = (b.t - a.t).norm() / p.motion_opt.working_distance_m;
	return p.K.fx * (ang + lateral);
}

FrameTiming plan_timing(const Plan &p, const PlanFrame &f)
{
	FrameTiming ft;
	ft.exposure_s = p.opt.exposure_s;
	ft.subframes = f.subframes;
	ft.readout_s = p.opt.readout_s;
	ft.gain = f.gain;
	return ft;
}

Rigid plan_camera(const Plan &p, double tau)
{
	Rigid C = p.motion.camera(p.opt.hold ? 0 : tau);
	if (p.opt.still) {
		C.R = p.motion.camera(0).R;
	}
	return C;
}

Plan::Plan(const SessionOptions &o)
    : opt(o), motion_opt(motion_options(o)), motion(motion_opt),
      K(endoscope_intrinsics(o.width, o.height, o.corner_tan))
{
	start_s =
	    o.tracker_start_s >= 0
	        ? o.tracker_start_s
	        : kStartMinS + (hash64(o.seed ^ kSaltStart) % (uint64_t)(kStartSpanS * 1e3)) * 1e-3;
	tissue_opt.seed = hash64(o.seed ^ kSaltTissue);
	tissue_opt.texture = o.texture;
	tissue_opt.relief = o.texture; // no texture: no shading micro-structure either
	tissue_opt.extent_m =
	    std::clamp(kTissueSideFactor * motion.scene().extent_m, kTissueSideMin, kTissueSideMax);
	plan_frames(*this);
	plan_track(*this);
}

double Plan::slip_tau() const
{
	return opt.margin_s + opt.slip_at_s;
}

bool Plan::slipped(double tau) const
{
	return opt.slip_deg != 0 && tau >= slip_tau();
}

Rigid Plan::X_after() const
{
	Rigid X = motion.X();
	if (opt.slip_deg == 0) {
		return X;
	}
	Eigen::Vector3d a(opt.slip_axis[0], opt.slip_axis[1], opt.slip_axis[2]);
	X.R = X.R * expmap(a.normalized() * (opt.slip_deg * kDeg));
	return X;
}

std::string check_options(const SessionOptions &o)
{
	auto in = [](double v, double lo, double hi) {
		return std::isfinite(v) && v >= lo && v <= hi;
	};
	if (!in(o.fps, 1, kMaxFps)) {
		return "--fps must be in [1, 240]";
	}
	if (o.frames < 0 || o.frames > kMaxFrames ||
	    (o.frames == 0 && !in(o.duration_s, 0.1, kMaxDuration))) {
		return "--frames must be in [2, 20000] or --duration in [0.1, 600] s";
	}
	int n = o.frames > 0 ? o.frames : (int)std::lround(o.duration_s * o.fps);
	if (n < 2 || n > kMaxFrames) {
		return "a session needs 2 to 20000 frames";
	}
	if (o.width < 16 || o.height < 16 || o.width > 8192 || o.height > 8192) {
		return "--width/--height must be in [16, 8192]";
	}
	if (!in(fov_of_corner_tan(o.corner_tan), kMinFovDeg - 1e-9, kMaxFovDeg + 1e-9)) {
		return "--fov must be in [30, 120] degrees";
	}
	if (!in(o.tracker_rate_hz, 1, kMaxRate)) {
		return "--tracker-rate must be in [1, 1000] Hz";
	}
	if (!in(o.time_offset_s, -1, 1)) {
		return "--time-offset must be in [-1, 1] s";
	}
	if (!in(o.occlusion, 0, 0.9) || !in(o.drop, 0, 0.9)) {
		return "--occlusion and --drop must be in [0, 0.9]";
	}
	if (!in(o.read_noise, 0, 0.5) || !in(o.shot_noise, 0, 0.5)) {
		return "--eye-noise values must be in [0, 0.5]";
	}
	if (!in(o.hand_pos_sigma_m, 0, 0.01) || !in(o.hand_rot_sigma_deg, 0, 5)) {
		return "--hand-noise must be in [0, 10] mm and [0, 5] deg";
	}
	if (!in(o.camera_jitter_s, 0, 0.1 / o.fps)) {
		return "--jitter must be in [0, a tenth of the frame period]";
	}
	if (!(o.tracker_start_s < kDayS) || !std::isfinite(o.tracker_start_s)) {
		return "--tracker-start must be below 86400 s";
	}
	if (o.body_id < 0 || o.body_id > 9999 || o.threads < 0 || o.threads > 64) {
		return "body id or thread count out of range";
	}
	if (!in(o.sweep_deg_s, 0, kMaxSweep)) {
		return "--sweep must be in [0, 400] deg/s";
	}
	if (!in(o.exposure_s, 0, std::min(kMaxExposure, 1 / o.fps))) {
		return "--exposure must be in [0, 100] ms and not beyond the frame period";
	}
	if (o.subframes < 0 || o.subframes > kMaxSubframes) {
		return "--subframes must be in [1, 64] (0: automatic)";
	}
	if (!in(o.readout_s, 0, std::min(kMaxReadout, 1 / o.fps))) {
		return "--rolling-shutter must be in [0, 100] ms and not beyond the frame period";
	}
	if (!in(o.gain_stops, 0, kMaxGainStops) || !in(o.gain_hz, 0.01, 5)) {
		return "--gain-change must be in [0, 3] stops at [0.01, 5] Hz";
	}
	double axis = std::sqrt(o.slip_axis[0] * o.slip_axis[0] + o.slip_axis[1] * o.slip_axis[1] +
	                        o.slip_axis[2] * o.slip_axis[2]);
	if (!in(o.slip_deg, -kMaxSlipDeg, kMaxSlipDeg) || !in(o.slip_at_s, 0, kMaxDuration) ||
	    !(axis > 1e-9) || !std::isfinite(axis)) {
		return "--slip-deg must be in [-90, 90], --slip-at in [0, 600] s and --slip-axis "
		       "a non-zero x,y,z";
	}
	return "";
}

namespace
{

// Renders and writes the kept frames; worker w takes frames w, w + n, ...
// (each frame's noise depends on its index only: the bytes do not depend
// on the thread count).
int render_frames(const std::string &dir, const Plan &p, const Tissue &tissue, std::string *err)
{
	RenderOptions ro;
	ro.read_noise = p.opt.read_noise;
	ro.shot_noise = p.opt.shot_noise;
	ro.noise = p.opt.read_noise > 0 || p.opt.shot_noise > 0;
	Renderer renderer(p.K, tissue, ro);
	Rigid T_tissue_tracker = inverse(p.T_tracker_tissue);
	bool timed = p.opt.exposure_s > 0 || p.opt.readout_s > 0 || p.opt.gain_stops > 0;
	int n = p.opt.threads > 0 ? p.opt.threads : (int)std::thread::hardware_concurrency();
	n = std::max(1, n);
	std::mutex mu;
	int rc = 0;
	auto fail = [&](const std::string &why) {
		std::lock_guard<std::mutex> lock(mu);
		if (rc == 0) {
			rc = -EIO;
			*err = why;
		}
	};
	auto work = [&](int w) {
		try {
			cv::Mat img;
			const std::vector<int> png = {cv::IMWRITE_PNG_COMPRESSION, kPngCompression};
			for (size_t k = w; k < p.frames.size(); k += n) {
				const PlanFrame &f = p.frames[k];
				if (!f.kept) {
					continue;
				}
				uint64_t seed =
				    hash64(p.opt.seed ^ kSaltNoise ^ hash64((uint64_t)f.index));
				if (timed) {
					auto pose = [&](double dt) {
						return compose(T_tissue_tracker,
						               plan_camera(p, f.tau + dt));
					};
					renderer.render_timed(pose, plan_timing(p, f), seed, &img,
					                      false);
				} else {
					renderer.render(
					    compose(T_tissue_tracker, f.T_tracker_camera), seed,
					    &img, false);
				}
				std::string path = dir + "/" + frame_name(f);
				if (!cv::imwrite(path, img, png)) {
					fail(path + ": cannot write");
					return;
				}
			}
		} catch (const std::exception &e) { // cv::Exception, bad_alloc: end this worker
			fail(std::string("rendering: ") + e.what());
		}
	};
	std::vector<std::thread> pool;
	for (int w = 1; w < n; w++) {
		pool.emplace_back(work, w);
	}
	work(0);
	for (std::thread &t : pool) {
		t.join();
	}
	return rc;
}

// True if dir holds nothing but . and .. (false if it cannot be read).
bool is_empty_dir(const std::string &dir)
{
	DIR *d = opendir(dir.c_str());
	if (!d) {
		return false;
	}
	bool empty = true;
	for (struct dirent *e; empty && (e = readdir(d));) {
		empty = !strcmp(e->d_name, ".") || !strcmp(e->d_name, "..");
	}
	closedir(d);
	return empty;
}

// Creates dir (if missing) and dir/rgb; refuses a dir that is not empty.
int prepare_dir(const std::string &dir, std::string *err)
{
	if (mkdir(dir.c_str(), 0777) != 0) {
		int e = errno;
		if (e != EEXIST) {
			*err = dir + ": " + strerror(e);
			return -e;
		}
		if (!is_empty_dir(dir)) {
			*err = dir + ": exists and is not an empty directory";
			return -EEXIST;
		}
	}
	std::string rgb = dir + "/rgb";
	if (mkdir(rgb.c_str(), 0777) != 0) {
		int e = errno;
		*err = rgb + ": " + strerror(e);
		return -e;
	}
	return 0;
}

// The counts of what a plan writes.
SessionSummary summarize(const Plan &p)
{
	SessionSummary s;
	s.frames_exposed = (int)p.frames.size();
	s.frames_written = (int)std::count_if(p.frames.begin(), p.frames.end(),
	                                      [](const PlanFrame &f) { return f.kept; });
	s.tracker_frames = (int)p.track.size();
	s.tracker_occluded = (int)std::count_if(p.track.begin(), p.track.end(),
	                                        [](const PlanTrack &t) { return !t.visible; });
	s.tracker_start_s = p.start_s;
	return s;
}

} // namespace

int write_session(const std::string &dir, const SessionOptions &o, SessionSummary *ret,
                  std::string *err)
{
	auto t0 = std::chrono::steady_clock::now();
	std::string why = check_options(o);
	if (!why.empty()) {
		*err = why;
		return -EINVAL;
	}
	int rc = prepare_dir(dir, err);
	if (rc < 0) {
		return rc;
	}
	try {
		Plan p(o);
		Tissue tissue(p.tissue_opt);
		p.T_tracker_tissue = tissue_frame(p, tissue);
		SessionSummary s = summarize(p);
		if (s.frames_written < 2) {
			*err = "fewer than 2 frames left after drops";
			return -EINVAL;
		}
		if ((rc = render_frames(dir, p, tissue, err)) < 0 ||
		    (rc = write_rgb_txt(dir + "/rgb.txt", p, err)) < 0 ||
		    (rc = write_camera_yaml(dir + "/camera.yaml", p.K, err)) < 0 ||
		    (rc = write_tracker_pcap(dir + "/tracker.pcap", p, err)) < 0 ||
		    (rc = write_hand_tum(dir + "/hand.tum", p, err)) < 0 ||
		    (rc = write_camera_truth(dir + "/camera_truth.tum", p, err)) < 0) {
			return rc;
		}
		if ((rc = write_truth_json(dir + "/truth.json", p, s, err)) < 0) {
			return rc;
		}
		s.elapsed_s =
		    std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
		*ret = s;
		return 0;
	} catch (const std::bad_alloc &) {
		*err = "out of memory";
		return -ENOMEM;
	} catch (const std::exception &e) {
		*err = e.what();
		return -EINVAL;
	}
}

} // namespace sim
} // namespace he

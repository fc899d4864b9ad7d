// session.hh: synthetic session directories with ground truth (internal C++
// API of the sim library; `handeye simulate` is a thin front end).
//
// A session is what INTERFACES.md "Session directory" lists, rendered from a
// Motion (motion.hh) over a Tissue (render.hh):
//   rgb.txt, rgb/<stamp>.png  frames, TUM RGB-D layout, camera clock
//   camera.yaml               OpenCV FileStorage intrinsics (the renderer's)
//   tracker.pcap              DTrack ASCII datagrams (fr, ts, 6dcal, 6d) as
//                             UDP to port 5000, libpcap format
//   hand.tum                  the same poses, tracker clock, metres
//   truth.json                T_marker_camera, time_offset_s, settings, seed
//   camera_truth.tum          T_tracker_camera at each written frame, camera
//                             clock (for SfM accuracy: metric eye truth)
//
// Clocks. Tracker instants tau (seconds) run from 0 over the motion. The
// tracker stamps tau as start + tau ("seconds since UTC midnight", printed
// modulo 86400 in the datagrams, unwrapped in hand.tum). The camera stamps
// the exposure at tau as start + tau - time_offset_s + jitter, so that a
// camera timestamp t is the instant the tracker stamps t + time_offset_s
// (INTERFACES.md). pcap capture times are CLOCK_REALTIME: capture_day (UTC
// midnight, epoch seconds) + start + tau + network latency.
#ifndef HE_SIM_SESSION_HH
#define HE_SIM_SESSION_HH

#include <cstdint>
#include <string>
#include <vector>

#include "sim/motion.hh"
#include "sim/render.hh"

namespace he
{
namespace sim
{

struct SessionOptions {
	uint64_t seed = 1;
	double duration_s = 10; // camera span (when frames == 0)
	int frames = 0;         // frames to expose (0: duration_s x fps)
	double fps = 30;
	int width = 640, height = 480;
	double corner_tan = kDefaultCornerTan; // field of view (render.hh; --fov)
	MotionKind motion = MotionKind::free;
	double time_offset_s = 0.03; // d, INTERFACES.md sign
	double tracker_rate_hz = 60;
	double occlusion = 0;            // fraction of tracker frames without the body
	double occlusion_burst_s = 0.25; // mean length of an occlusion
	double drop = 0;                 // fraction of camera frames dropped
	bool texture = true;             // false: flat albedo
	bool still = false;              // true: the orientation of tau = 0 throughout
	bool hold = false;              // true: the pose of tau = 0 throughout (a scope held still)
	double read_noise = 0.004;      // sensor read noise, linear (1 = white)
	double shot_noise = 0.0008;     // sensor shot noise variance per unit signal
	double hand_pos_sigma_m = 1e-4; // tracker position noise, per axis
	double hand_rot_sigma_deg = 0.05; // tracker rotation noise, per axis
	double camera_jitter_s = 0.5e-3;  // std of the camera stamps' jitter
	double net_latency_s = 2e-3;      // tracker -> capture latency (mean of a
	double net_jitter_s = 0.3e-3;     //   constant plus an exponential part)
	double tracker_start_s = -1;      // tracker clock at tau = 0; < 0: from the seed
	int64_t capture_day = 1767225600; // UTC midnight (epoch s) of the capture, 2026-01-01
	int body_id = 0;                  // DTrack id of the endoscope's target
	double margin_s = 0.2;            // tracker data before the first / after the last frame
	int threads = 0;                  // render threads, 0: all cores (output is the same)
	// What real hand-held video has (all off by default: the sessions of
	// before are unchanged to the byte).
	double sweep_deg_s = 0; // > 0: fast sweeps, the camera's median angular speed (deg/s)
	double exposure_s = 0;  // > 0: motion blur integrated over this shutter time
	int subframes = 0;      // instants averaged over the exposure; 0: enough that the
	                        //   image moves at most kSubframePx between two
	double readout_s = 0;   // > 0: rolling shutter, first to last row readout time
	double gain_stops = 0;  // > 0: the sensor gain wanders within +- this many stops
	double gain_hz = 0.25;  //   with components up to this frequency (auto exposure)
	// A slip (handeyed's live check, docs/check.md): from slip_at_s after the
	// first frame on, X turns by slip_deg about slip_axis (camera frame): the
	// camera keeps its path, the marker's poses follow T_marker_camera
	// X_after = X exp(slip_deg slip_axis). 0: none (nothing else changes).
	double slip_deg = 0;
	double slip_at_s = 0;
	double slip_axis[3] = {0, 0, 1}; // the optical axis: the head turning on the scope
};

// Sub-frame spacing of the automatic count (pixels of image motion at the
// principal point), and its bounds.
constexpr double kSubframePx = 1.0;
constexpr int kMinAutoSubframes = 2, kMaxSubframes = 64;

// What was written.
struct SessionSummary {
	int frames_exposed = 0;   // camera frames the motion covers
	int frames_written = 0;   // after drops
	int tracker_frames = 0;   // datagrams
	int tracker_occluded = 0; // datagrams without the body
	double tracker_start_s = 0;
	double elapsed_s = 0;
};

// Checks o; "" when fine, else what is wrong (naming the option).
std::string check_options(const SessionOptions &o);

// Writes the session into dir (created if missing; must be empty).
// Returns 0, or a negative errno with *err saying what failed (a file named).
int write_session(const std::string &dir, const SessionOptions &o, SessionSummary *ret,
                  std::string *err);

// ------------------------------------------------------------------------
// Internal: the plan of a session, shared by session*.cc (and the tests).

// One camera exposure.
struct PlanFrame {
	int index = 0;    // exposure number (file names use the stamp)
	double tau = 0;   // tracker instant of the exposure
	double stamp = 0; // camera clock
	bool kept = true; // false: dropped
	Rigid T_tracker_camera;
	double gain = 1;    // sensor gain of the frame
	int subframes = 1;  // instants averaged over its exposure
	double blur_px = 0; // image motion at the principal point over the exposure
};

// One tracker datagram.
struct PlanTrack {
	uint32_t frame = 0; // DTrack fr
	double tau = 0;
	int64_t ts_us = 0;      // tracker clock, unwrapped, microseconds
	int64_t capture_us = 0; // CLOCK_REALTIME of the capture, microseconds
	bool visible = true;
	Rigid T_tracker_marker; // measured (noisy) pose
};

struct Plan {
	SessionOptions opt;
	MotionOptions motion_opt;
	Motion motion;
	Intrinsics K;
	TissueOptions tissue_opt;
	Rigid T_tracker_tissue; // the tissue frame (z towards the camera) in the tracker's
	double start_s = 0;     // tracker clock at tau = 0
	std::vector<PlanFrame> frames;
	std::vector<PlanTrack> track;

	explicit Plan(const SessionOptions &o);
	bool slipped(double tau) const; // a slip is configured and tau is at or after it
	double slip_tau() const;        // its tracker instant
	Rigid X_after() const;          // X from the slip on (X without one)
};

// The tissue frame in the tracker's: the motion's scene frame (z into the
// scene, origin at the focus) turned over so that z points towards the
// camera, shifted so that the focus lies on the tissue's surface.
Rigid tissue_frame(const Plan &p, const Tissue &tissue);

// The camera pose the renderer uses at instant tau (orientation frozen at
// tau = 0 for a still session).
Rigid plan_camera(const Plan &p, double tau);

// The sensor gain at instant tau (1 unless gain_stops > 0).
double plan_gain(const Plan &p, double tau);

// The image motion (pixels) at the principal point between instants tau0 and
// tau1: the camera's rotation and its centre's motion over the working
// distance, times fx (what a blurred frame smears over).
double plan_image_motion_px(const Plan &p, double tau0, double tau1);

// The frame timing a plan frame is rendered with.
FrameTiming plan_timing(const Plan &p, const PlanFrame &f);

// Writers of the individual files (session_io.cc). Each returns 0 or a
// negative errno with *err naming the file.
int write_camera_yaml(const std::string &path, const Intrinsics &K, std::string *err);
int write_tracker_pcap(const std::string &path, const Plan &p, std::string *err);
int write_hand_tum(const std::string &path, const Plan &p, std::string *err);
int write_camera_truth(const std::string &path, const Plan &p, std::string *err);
int write_rgb_txt(const std::string &path, const Plan &p, std::string *err);
int write_truth_json(const std::string &path, const Plan &p, const SessionSummary &s,
                     std::string *err);
// The PNG name of a frame, relative to the session ("rgb/<stamp>.png").
std::string frame_name(const PlanFrame &f);

} // namespace sim
} // namespace he

#endif

// session_json.cc: truth.json of a synthetic session (see session.hh and the
// README's simulator section for every field).
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>

#include "sim/session.hh"
#include "sim_fingerprint.h" // $(B)/gen, made by sim/module.mk

namespace he
{
namespace sim
{

namespace
{

// A minimal JSON object writer: members separated by commas, values
// printed with 17 significant digits.
class Json
{
      public:
	void open(const char *key = nullptr)
	{
		sep();
		if (key) {
			out_ += "\"" + std::string(key) + "\": ";
		}
		out_ += "{";
		first_ = true;
	}
	void close()
	{
		out_ += "}";
		first_ = false;
	}
	void num(const char *key, double v)
	{
		char b[40];
		snprintf(b, sizeof(b), "%.17g", v);
		raw(key, b);
	}
	void integer(const char *key, long long v)
	{
		raw(key, std::to_string(v));
	}
	void boolean(const char *key, bool v)
	{
		raw(key, v ? "true" : "false");
	}
	void str(const char *key, const std::string &v)
	{
		raw(key, "\"" + v + "\""); // callers pass plain ASCII without quotes
	}
	void null(const char *key)
	{
		raw(key, "null");
	}
	void vec(const char *key, const double *v, int n)
	{
		raw(key, list(v, n));
	}
	void matrix(const char *key, const Rigid &T)
	{
		std::string s = "[";
		for (int i = 0; i < 3; i++) {
			double row[4] = {T.R(i, 0), T.R(i, 1), T.R(i, 2), T.t[i]};
			s += list(row, 4) + ", ";
		}
		s += "[0, 0, 0, 1]]";
		raw(key, s);
	}
	const std::string &text() const
	{
		return out_;
	}

      private:
	void sep()
	{
		if (!first_) {
			out_ += ",";
		}
		out_ += out_.empty() ? "" : "\n ";
		first_ = false;
	}
	void raw(const char *key, const std::string &v)
	{
		sep();
		out_ += "\"" + std::string(key) + "\": " + v;
	}
	static std::string list(const double *v, int n)
	{
		std::string s = "[";
		for (int i = 0; i < n; i++) {
			char b[40];
			snprintf(b, sizeof(b), "%s%.17g", i ? ", " : "", v[i]);
			s += b;
		}
		return s + "]";
	}
	std::string out_;
	bool first_ = true;
};

void put_truth(Json &j, const Plan &p)
{
	const Rigid &X = p.motion.X();
	he_pose q = to_pose(0, X);
	j.matrix("T_marker_camera", X);
	j.vec("q_marker_camera", q.q, 4);
	j.vec("t_marker_camera_m", q.p, 3);
	j.num("lever_arm_m", X.t.norm());
	j.null("scale_m_per_eye_unit");
	j.str("scale_note", "raw session: no eye trajectory is given, its unit is whatever the "
	                    "SfM reconstruction picks; camera_truth.tum is metric (1 m per unit)");
	j.num("time_offset_s", p.opt.time_offset_s);
	j.str("time_offset_note", "a camera timestamp t is the instant the tracker stamps t + "
	                          "time_offset_s");
	j.matrix("T_tracker_tissue", p.T_tracker_tissue);
	j.vec("pivot_tracker_m", p.motion.pivot().data(), 3);
}

void put_camera(Json &j, const Intrinsics &K)
{
	j.open("camera");
	j.integer("width", K.width);
	j.integer("height", K.height);
	j.num("fx", K.fx);
	j.num("fy", K.fy);
	j.num("cx", K.cx);
	j.num("cy", K.cy);
	j.vec("distortion_coefficients", K.dist, 5);
	j.close();
}

void put_settings(Json &j, const Plan &p)
{
	const SessionOptions &o = p.opt;
	j.open("settings");
	j.integer("seed", (long long)o.seed);
	j.integer("frames", (long long)p.frames.size());
	j.num("fps", o.fps);
	j.integer("width", o.width);
	j.integer("height", o.height);
	j.num("fov_deg", fov_of_corner_tan(o.corner_tan));
	j.str("motion", o.motion == MotionKind::free ? "free" : "trocar");
	j.num("motion_duration_s", p.motion_opt.duration_s);
	j.num("margin_s", o.margin_s);
	j.num("working_distance_m", p.motion_opt.working_distance_m);
	j.num("time_offset_s", o.time_offset_s);
	j.num("tracker_rate_hz", o.tracker_rate_hz);
	j.num("tracker_start_s", p.start_s);
	j.integer("capture_day_epoch_s", (long long)o.capture_day);
	j.integer("body_id", o.body_id);
	j.num("occlusion", o.occlusion);
	j.num("occlusion_burst_s", o.occlusion_burst_s);
	j.num("drop", o.drop);
	j.boolean("texture", o.texture);
	j.boolean("still", o.still);
	j.boolean("hold", o.hold);
	j.num("eye_read_noise", o.read_noise);
	j.num("eye_shot_noise", o.shot_noise);
	j.num("hand_pos_sigma_m", o.hand_pos_sigma_m);
	j.num("hand_rot_sigma_deg", o.hand_rot_sigma_deg);
	j.num("camera_jitter_s", o.camera_jitter_s);
	j.num("net_latency_s", o.net_latency_s);
	j.num("net_jitter_s", o.net_jitter_s);
	j.num("tissue_extent_m", p.tissue_opt.extent_m);
	j.num("max_motion_freq_hz", p.motion_opt.max_freq_hz);
	j.num("sweep_deg_s", o.sweep_deg_s);
	j.num("motion_speed_factor", p.motion.speed_factor());
	j.num("exposure_ms", o.exposure_s * 1000);
	j.integer("subframes", o.subframes);
	j.num("rolling_shutter_ms", o.readout_s * 1000);
	j.num("gain_change_stops", o.gain_stops);
	j.num("gain_change_hz", o.gain_hz);
	j.num("slip_deg", o.slip_deg);
	j.num("slip_at_s", o.slip_at_s);
	j.vec("slip_axis", o.slip_axis, 3);
	j.close();
}

// The slip (if any): when, and X after it (T_marker_camera is X before).
void put_slip(Json &j, const Plan &p)
{
	if (p.opt.slip_deg == 0) {
		j.null("slip");
		return;
	}
	Rigid Xa = p.X_after();
	he_pose q = to_pose(0, Xa);
	j.open("slip");
	j.num("deg", p.opt.slip_deg);
	j.vec("axis_camera", p.opt.slip_axis, 3);
	j.num("at_s", p.opt.slip_at_s);
	j.num("tracker_tau_s", p.slip_tau());
	j.num("tracker_ts", p.start_s + p.slip_tau());
	j.num("camera_ts", p.start_s + p.slip_tau() - p.opt.time_offset_s);
	j.str("note", "T_marker_camera holds before camera_ts, T_marker_camera_after from it on");
	j.matrix("T_marker_camera_after", Xa);
	j.vec("q_marker_camera_after", q.q, 4);
	j.close();
}

// What the motion and the exposure did: the camera's angular speed (deg/s,
// sampled at 240 Hz over the motion) and the blur of the written frames.
void put_motion_stats(Json &j, const Plan &p)
{
	std::vector<double> w = angular_speeds(p.motion, 1.0 / 240);
	std::sort(w.begin(), w.end());
	std::vector<double> blur;
	double sub = 0;
	int kept = 0;
	for (const PlanFrame &f : p.frames) {
		if (f.kept) {
			blur.push_back(f.blur_px);
			sub += f.subframes;
			kept++;
		}
	}
	std::sort(blur.begin(), blur.end());
	auto q = [](const std::vector<double> &v, double f) {
		return v.empty() ? 0.0 : v[std::min(v.size() - 1, (size_t)(f * v.size()))];
	};
	const double deg = 180 / M_PI;
	j.open("motion_stats");
	j.num("angular_speed_median_deg_s", q(w, 0.5) * deg);
	j.num("angular_speed_p90_deg_s", q(w, 0.9) * deg);
	j.num("angular_speed_max_deg_s", w.empty() ? 0 : w.back() * deg);
	j.num("blur_median_px", q(blur, 0.5));
	j.num("blur_max_px", blur.empty() ? 0 : blur.back());
	j.num("subframes_mean", kept ? sub / kept : 0);
	j.close();
}

} // namespace

int write_truth_json(const std::string &path, const Plan &p, const SessionSummary &s,
                     std::string *err)
{
	Json j;
	j.open();
	j.str("generator", "handeye simulate");
	j.str("generator_fingerprint", HE_SIM_FINGERPRINT);
	j.integer("seed", (long long)p.opt.seed);
	put_truth(j, p);
	put_camera(j, p.K);
	put_settings(j, p);
	put_motion_stats(j, p);
	put_slip(j, p);
	j.open("counts");
	j.integer("frames_exposed", s.frames_exposed);
	j.integer("frames_written", s.frames_written);
	j.integer("tracker_frames", s.tracker_frames);
	j.integer("tracker_occluded", s.tracker_occluded);
	j.close();
	j.close();
	FILE *f = fopen(path.c_str(), "w");
	if (!f) {
		*err = path + ": " + strerror(errno);
		return -EIO;
	}
	fprintf(f, "%s\n", j.text().c_str());
	bool bad = ferror(f) != 0;
	if (fclose(f) != 0 || bad) {
		*err = path + ": write error";
		return -EIO;
	}
	return 0;
}

} // namespace sim
} // namespace he

// motion.hh: the pose-stream simulator (namespace he::sim, library libhesim).
//
// What it models
//  - A continuous-time, smooth (band-limited, C-infinity) trajectory of a
//    hand-held endoscope over a scene, for t in [0, duration] (tracker clock,
//    seconds). Two kinds:
//      free:   the camera wanders a few centimetres in front of the scene,
//              aimed at a slowly wandering point of it, with roll about the
//              optical axis (tilt comes from the lateral motion);
//      trocar: the scope shaft pivots about a fixed trocar point (two tilt
//              angles), rolls about its own axis and is inserted/retracted
//              along it; the camera sits at the shaft's tip looking along it
//              (a 0 degree scope unless MotionOptions::oblique_deg says
//              otherwise).
//    Every component is a sum of a few sinusoids with random frequencies
//    below MotionOptions::max_freq_hz, so the motion's bandwidth is known and
//    far below the 60 Hz of the tracker.
//  - A random hand-eye transform X = T_marker_camera with an endoscope-like
//    lever arm |t_X| in [lever_min_m, lever_max_m]: the camera at the scope
//    tip, the tracked marker at its back (about lever behind the camera along
//    the optical axis, a few centimetres off the axis), in a random relative
//    orientation.
//  - T_tracker_camera(t) = T_tracker_marker(t) X (INTERFACES.md notation);
//    internally the camera trajectory is generated and the marker derived
//    from it, T_tracker_marker(t) = T_tracker_camera(t) X^-1.
//  - A stream generator (make_streams): the hand stream (T_tracker_marker,
//    tracker clock, default 60 Hz, noise ~0.1 mm / 0.05 degrees) and the eye
//    stream (T_world_camera, camera clock, default 25 Hz, 0.1-0.3 degrees and
//    SfM-like translation noise) expressed in a random similarity frame
//    (world = S tracker, S = random rotation, translation and scale), with
//    optional outlier eye poses, a time offset d and clock jitter.
//
// Conventions: metres, seconds, radians inside (the options say when a value
// is in degrees); T_a_b maps points of frame b into frame a; the camera frame
// is OpenCV's (x right, y down, z along the optical axis). Time offset as in
// INTERFACES.md: d = time_offset_s means that an eye (camera) timestamp t is
// the instant the tracker stamps t + d. Everything is deterministic for a
// seed (std::mt19937_64 and the std:: distributions of the toolchain).
#ifndef HE_SIM_MOTION_HH
#define HE_SIM_MOTION_HH

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <vector>

#include "handeye.h"
#include "methods.hh"

namespace he
{
namespace sim
{

enum class MotionKind {
	free,   // hand-held, camera aimed at the scene
	trocar, // pivoting about a trocar point, roll and insertion
};

// Parameters of the trajectory and of X. Defaults: a typical laparoscope.
struct MotionOptions {
	MotionKind kind = MotionKind::free;
	double duration_s = 20;           // trajectory defined on [0, duration_s]
	double max_freq_hz = 0.6;         // band limit of every motion component
	double min_freq_hz = 0.05;        // lowest component frequency
	double working_distance_m = 0.06; // camera to the scene along the optical axis (mean)
	double lever_min_m = 0.2;         // |t_X| drawn uniformly in [min, max]
	double lever_max_m = 0.4;
	double marker_offaxis_m = 0.03; // marker's lateral offset from the axis, at most
	// free motion
	double free_lateral_m = 0.03; // amplitude of the camera's lateral wander
	double free_depth_m = 0.012;  // amplitude of the motion along the view
	double free_aim_m = 0.01;     // amplitude of the wander of the aimed point
	double free_roll_deg = 50;    // amplitude of roll about the optical axis
	// trocar motion
	double trocar_pivot_deg = 22;      // amplitude of each of the two tilt angles
	double trocar_roll_deg = 60;       // amplitude of roll about the shaft
	double trocar_insert_m = 0.08;     // mean tip depth beyond the trocar point
	double trocar_insert_amp_m = 0.02; // amplitude of insertion/retraction
	double oblique_deg = 0;            // scope's viewing angle (0 = along the shaft)
	// Fast hand-held sweeps: when > 0, every component's frequencies are
	// scaled by one factor so that the median angular speed of the camera
	// over [0, duration_s] is this (deg/s, to 1 % when the path allows it:
	// a median over a short motion can jump); the path keeps its amplitudes and
	// is run through faster (real hand-held footage: median 64 deg/s, 90th
	// percentile 105, peaks 150-180). 0: the band above as drawn.
	double sweep_deg_s = 0;
	unsigned seed = 1;
};

// Where the scene is, for an image renderer (tracker frame, metres). The
// scene is a surface facing the camera: its frame has z along the surface's
// normal pointing away from the camera (into the scene, OpenCV-like), origin
// at the focus point the motion is centred on.
struct Scene {
	Rigid T_tracker_scene;     // pose of the scene frame
	Eigen::Vector3d focus;     // = T_tracker_scene.t
	double working_distance_m; // mean camera-to-focus distance
	double extent_m;           // half-size of a square that every view's
	                           // 70-degree field of view stays within
};

// One band-limited scalar signal: sum of a_k sin(2 pi f_k t + phi_k).
struct Wave {
	double a[4], f[4], phi[4];
	double operator()(double t) const;
};

// A smooth endoscope trajectory and its hand-eye transform.
class Motion
{
      public:
	// Draws the trajectory's waves and X from opt.seed.
	explicit Motion(const MotionOptions &opt);

	// T_tracker_camera(t), t in [0, duration] (defined, smooth, for any t).
	Rigid camera(double t) const;
	// T_tracker_marker(t) = T_tracker_camera(t) X^-1.
	Rigid marker(double t) const;
	// X = T_marker_camera.
	const Rigid &X() const
	{
		return X_;
	}
	// Replaces X (the camera trajectory stays; the marker's follows).
	void set_X(const Rigid &X);
	// Scene placement relative to the motion's focus.
	const Scene &scene() const
	{
		return scene_;
	}
	// The frequency factor that sweep_deg_s applied (1 without).
	double speed_factor() const
	{
		return speed_factor_;
	}
	// The trocar point (trocar motion), else the scene focus.
	const Eigen::Vector3d &pivot() const
	{
		return pivot_;
	}
	const MotionOptions &options() const
	{
		return opt_;
	}

      private:
	Rigid free_camera(double t) const;
	Rigid trocar_camera(double t) const;

	MotionOptions opt_;
	Rigid X_, X_inv_;
	Scene scene_;
	Eigen::Vector3d pivot_;
	Eigen::Matrix3d R0_; // mean camera orientation
	double speed_factor_ = 1;
	Wave w_[6]; // free: lateral x, y, depth, aim x, aim y, roll
	            // trocar: tilt x, tilt y, roll, insertion, -, -
};

// Noise, timing and frame of the simulated streams.
struct StreamOptions {
	double hand_rate_hz = 60;
	double eye_rate_hz = 25;
	double hand_pos_sigma_m = 1e-4;   // per axis, tracker frame
	double hand_rot_sigma_deg = 0.05; // per axis of a body-frame rotation vector
	double eye_rot_sigma_deg = 0.2;   // per axis of a camera-frame rotation vector
	// SfM-like translation noise: the camera's rotation error turns about the
	// scene point it looks at (so its centre moves by ~ depth x angle, fully
	// correlated with the rotation error, as structure from motion does),
	// plus an independent centre noise, per axis, in metres before scaling.
	bool eye_rot_about_scene = true;
	double eye_pos_sigma_m = 1e-4;
	double outlier_fraction = 0; // share of eye poses replaced by gross errors
	double outlier_min_deg = 5;  // outlier rotation error drawn in [min, max]
	double outlier_max_deg = 30;
	double time_offset_s = 0;       // d, INTERFACES.md convention
	double clock_jitter_s = 0.3e-3; // std of each stamp's jitter (both streams)
	// Eye units: metres = scale_m_per_eye_unit x eye units, drawn
	// log-uniformly in [10^scale_log10_min, 10^scale_log10_max].
	double scale_log10_min = -3;
	double scale_log10_max = 3;
	double world_offset_m = 0.5; // std of the similarity's translation (metres)
	unsigned seed = 1;
};

// The generated streams and the truth behind them.
struct Streams {
	std::vector<he_pose> hand;       // T_tracker_marker, tracker clock, increasing t
	std::vector<he_pose> eye;        // T_world_camera, camera clock, increasing t
	std::vector<char> eye_outlier;   // 1 where eye[i] is a gross outlier
	std::vector<double> eye_instant; // tracker-clock instant eye[i] was taken at
	Rigid X;                         // T_marker_camera
	double scale_m_per_eye_unit = 1;
	double time_offset_s = 0;
	// The similarity: p_world = R_world_tracker p_tracker / scale + t_world (eye units).
	Eigen::Matrix3d R_world_tracker = Eigen::Matrix3d::Identity();
	Eigen::Vector3d t_world = Eigen::Vector3d::Zero();
};

// Samples motion into a hand and an eye stream with the given noise. The
// hand covers tracker instants [0, duration] at hand_rate_hz; the eye covers
// instants [0, duration] at eye_rate_hz, stamped in the camera clock
// (instant - d + jitter). Eye poses whose instant has no hand pose around it
// are kept (a real recording has them too; the solver must drop them).
Streams make_streams(const Motion &motion, const StreamOptions &opt);

// Angular speeds (rad/s) of m's camera between samples step_s apart over
// [0, duration] (the statistics the sweep option sets; tests and truth.json).
std::vector<double> angular_speeds(const Motion &m, double step_s);

// Small helpers shared with the tests.
Rigid compose(const Rigid &a, const Rigid &b); // a b
Rigid inverse(const Rigid &a);
Eigen::Matrix3d expmap(const Eigen::Vector3d &w); // rotation vector -> matrix
he_pose to_pose(double t, const Rigid &T);
Rigid from_pose(const he_pose &p);

} // namespace sim
} // namespace he

#endif

// pipeline.hh: the solve pipeline behind he_solve (internal C++ API of the
// solver library): association of the two streams, the automatic time offset,
// selection of relative movements, the paper's Sect. 5 residual and the
// quality gate. Owned by the solver-pipeline engineer.
//
// Conventions as in handeye.h and methods.hh: X = T_marker_camera, a hand
// movement A = H_i^-1 H_j (metres), an eye movement B = E_i^-1 E_j (eye
// units), A X = X B(s), d = time offset (camera time t is tracker time t + d).
#ifndef HE_PIPELINE_HH
#define HE_PIPELINE_HH

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>
#include <vector>

#include "geometry.hh"
#include "handeye.h"
#include "methods.hh"

namespace he
{

// ------------------------------------------------------------- poses (tum.cc)

// The rotation of a he_pose as an Eigen quaternion (q = [w, x, y, z]).
Eigen::Quaterniond pose_quat(const he_pose &p);

// A he_pose as a rigid transform.
Rigid pose_rigid(const he_pose &p);

// Fills r's T_marker_camera, q_marker_camera (w >= 0) and t_marker_camera_m from X.
void result_set_transform(he_result *r, const Rigid &X);

// Checks a stream before it reaches Eigen or Ceres: finite values, strictly
// increasing timestamps, quaternions within tol of unit norm. Returns "" if
// fine, else what is wrong ("eye pose 17: timestamp does not increase").
std::string check_stream(const he_pose *poses, size_t n, const char *what, double tol);

// ------------------------------------------------------------- association

// Hand poses interpolated at the eye timestamps + d (linear + SLERP, refused
// across gaps > max_gap_s or outside the hand stream).
struct Assoc {
	std::vector<Rigid> hand;    // T_tracker_marker(t_k + d)
	std::vector<Rigid> eye;     // T_world_camera(t_k)
	std::vector<double> t;      // t_k, eye clock
	std::vector<int> eye_index; // index of the eye pose in the input stream
	int refused = 0;            // eye poses without a hand pose
};

Assoc associate(const std::vector<he_pose> &hand, const std::vector<he_pose> &eye, double d,
                double max_gap_s);

// The relative movement between associated pairs i and j.
Movement assoc_movement(const Assoc &as, int i, int j);

// ------------------------------------------------------------- time offset

struct OffsetOptions {
	double centre = 0;      // prior centre of d, seconds
	double range = 0.5;     // search |d - centre| <= range
	double max_gap_s = 0.1; // hand interpolation refused across larger gaps
};

struct OffsetResult {
	bool ok = false;
	std::string why;   // when !ok
	double d = 0;      // seconds, INTERFACES.md sign convention
	double sigma = 0;  // block-jackknife standard deviation of d, seconds
	double peak = 0;   // normalised cross-correlation at d, in [-1, 1]
	int intervals = 0; // eye intervals that took part
};

// Coarse time offset from the cross-correlation of the angular speeds of both
// streams (rotation angles only: independent of scale and of both frames),
// with a sub-sample peak.
// One eye interval of the offset search's speed measure (timeoffset.cc):
// [t0, t1] in the eye clock, at least the search's baseline long, its angular
// speed (rad/s) and its jackknife block.
struct SpeedInterval {
	double t0, t1;
	double speed;
	int block;
};

// The eye's speed intervals: gap-free (no spacing over max_gap_s and 2.5 times
// the median spacing), within one segment (seg:
// each pose's segment number, non-decreasing; NULL: one segment), without
// the gross outlier poses (their detour angle). The report's figures use the
// same measure as estimate_offset.
std::vector<SpeedInterval> eye_speed_intervals(const std::vector<he_pose> &eye, const int *seg,
                                               double max_gap_s);
// Clips the intervals' gross speed spikes (median + 6 robust sigmas).
void clip_interval_speeds(std::vector<SpeedInterval> &iv);
// Fewest intervals, and smallest share of them, that must overlap the hand.
extern const int OFFSET_MIN_INTERVALS;
extern const double OFFSET_MIN_OVERLAP;

OffsetResult estimate_offset(const std::vector<he_pose> &hand, const std::vector<he_pose> &eye,
                             const OffsetOptions &opt);

// ------------------------------------------------------------- selection

struct Selection {
	std::vector<Movement> moves;
	int candidates = 0;   // candidate movements looked at
	int inconsistent = 0; // dropped: hand and eye rotation angles disagree
};

// vq: vector-quantization selection after Schmidt, Vogt, Niemann (VMV 2004):
// random non-consecutive candidate pairs, the scale-independent angle
// consistency test, an axial k-means codebook of the rotation axes with
// max_pairs cells, and from every cell the movement of largest rotation.
Selection select_vq(const Assoc &as, int max_pairs, unsigned seed);

// all: consecutive pairs (k, k+1), evenly thinned to at most max_pairs.
Selection select_consecutive(const Assoc &as, int max_pairs);

// What the movements offer for the calibration (the gate's inputs).
struct MotionStats {
	int n = 0;
	double median_rot_deg = 0;  // median hand rotation angle
	double axis_spread_deg = 0; // 2 atan sqrt(l2/l1) of the weighted axis scatter
	double info_min = 0;        // smallest eigenvalue of mean (I - R_A)^T (I - R_A)
	Eigen::Vector3d dominant_axis_eye = Eigen::Vector3d::UnitZ(); // in the camera frame
};

MotionStats motion_stats(const std::vector<Movement> &moves);

// ------------------------------------------------------------- stream noise (gate.cc)

// The noise a pose stream shows against its own smooth motion: at every pose
// the fourth divided difference of the rotation vectors (relative to that
// pose) and of the positions over the 5 neighbouring samples, which cancels
// any cubic motion and leaves white noise at its own standard deviation
// (the weights are normalised to unit norm). Per axis robust sigmas (MAD);
// windows across a gap over max_gap_s are skipped.
struct StreamNoise {
	bool ok = false;
	int windows = 0;              // 5-sample windows used
	double rot_var = 0;           // sum of the three per-axis variances, rad^2
	double pos_var = 0;           // the same of the positions, (stream units)^2
	double rot_sigma_deg() const; // per axis: sqrt(rot_var / 3), degrees
	double pos_sigma() const;     // per axis, stream units
};

StreamNoise stream_noise(const std::vector<he_pose> &poses, double max_gap_s);

// ------------------------------------------------------------- residual

struct Residual {
	double rot_deg = 0;   // mean rotation error of the predicted eye movements
	double trans_rel = 0; // mean |t_B' - t_B| / |t_B|
	int pairs = 0;        // random relative movements averaged
	int excluded = 0;     // gross outlier movements left out of the means
	// What the streams' own noise predicts for the same means (when given):
	// the mean length of the error vector of each movement under independent
	// per-pose noise of both streams, averaged over the same movements.
	double pred_rot_deg = 0;
	double pred_trans_rel = 0;
};

// The paper's Sect. 5 measure on randomly chosen relative movements of the
// associated pairs: eye movements predicted from the hand data by X and the
// scale, compared with the observed ones. With hand and eye noise, also
// the means their noise alone would give on those movements.
Residual paper_residual(const Assoc &as, const Rigid &X, double scale, unsigned seed,
                        const StreamNoise *hand_noise = nullptr,
                        const StreamNoise *eye_noise = nullptr);

// ------------------------------------------------------------- gate

// The residual limits of the gate for a result: the configured ones
// (gate_max_residual_*), or, where the streams' own noise predicts larger
// means on the same movements (r->residual_pred_*), that prediction times
// gate_residual_noise_factor. Sets r->residual_limit_*.
void gate_residual_limits(const he_solve_options &o, he_result *r);

// Applies the quality gate of the options to a computed result: sets
// r->status to HE_STATUS_REJECTED and r->reason to what to do when a limit
// is not met; leaves an ok result alone otherwise.
void gate_apply(const he_solve_options &o, const MotionStats &ms, he_result *r);

// The motion part of the gate alone (movements, rotation, two axes), whatever
// r's status: false, with r rejected and the reason set, if the recording
// cannot give a trustworthy calibration (a method may then have failed too:
// this reason is the one to act on).
bool gate_motion_ok(const he_solve_options &o, const MotionStats &ms, he_result *r);

// True if the movements turn mostly about the camera's optical axis (the
// dominant axis within GATE_OWN_AXIS_DEG of it): for a forward-viewing scope,
// about the scope's own axis.
bool gate_own_axis(const MotionStats &ms);

// The uncertainty part of the gate alone: r rejected with the reason if its
// sigma exceeds o's limits (also for a sigma a later stage replaced, such as
// the tracker-aided adjustment's).
void gate_sigma(const he_solve_options &o, he_result *r);

} // namespace he

#endif

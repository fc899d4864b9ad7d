// joint.hh: the project's own best method ("joint"): a robust joint
// refinement of rotation, translation, scale and time offset on the
// absolute poses (internal C++ API; owned by the joint-method engineer).
//
//   T_world_camera(t_i) = S * T_tracker_marker(t_i + d) * T_marker_camera
//
// with the SfM similarity S as a nuisance unknown, residuals in eye units
// weighted by both streams' noise, the hand stream lightly smoothed, the
// relative-movement methods of methods.hh as initialisers and a
// scale-independent consistency test (equal rotation angles of hand and eye
// movements) to remove outliers. The covariance gives the result's sigma.
#ifndef HE_JOINT_HH
#define HE_JOINT_HH

#include <Eigen/Core>
#include <string>
#include <vector>

#include "handeye.h"
#include "methods.hh"

namespace he
{

struct JointOptions {
	bool estimate_scale = true;
	double scale_fixed = 1; // used when !estimate_scale
	bool estimate_offset = true;
	double offset_init = 0;    // initial d (from the coarse search), seconds
	double offset_range = 0.5; // |d - offset_init| is kept within this
	double max_gap_s = 0.1;    // no hand interpolation across larger gaps
	unsigned seed = 1;
	// Half-width (s) of the hand stream's local quadratic fit around each
	// eye instant (the light smoothing; the motion's bandwidth is far below
	// the tracker's rate). 0 = interpolate through the 3 nearest samples
	// (exact at sample instants: the noise-free case).
	double hand_smooth_s = 0.06;
	// The noise model. By default it is estimated from the data (a robust
	// 6x6 covariance of the residuals). With noise_given it is taken as is:
	// covariance of [rotation vector (rad), position (eye units)] of the
	// residual log(E^-1 S H X) in the camera frame (reference fits).
	bool noise_given = false;
	Eigen::Matrix<double, 6, 6> noise_cov = Eigen::Matrix<double, 6, 6>::Identity();
	// If not empty (one entry per eye pose): use exactly the eye poses marked
	// 1 and run no outlier test (reference fits with known inliers).
	std::vector<char> inliers;
	int max_rounds = 3; // re-linearisations of the hand at t_i + d, per stage
};

struct JointResult {
	bool ok = false;
	std::string why;   // when !ok
	Rigid X;           // T_marker_camera
	double scale = 1;  // metres per eye unit
	double offset = 0; // seconds, INTERFACES.md sign convention
	// Covariance of [rotation vector of X (3, rad), t_X (3, m), scale, offset].
	Eigen::Matrix<double, 8, 8> cov = Eigen::Matrix<double, 8, 8>::Zero();
	int used = 0;       // eye poses used
	int outliers = 0;   // eye poses rejected
	double seconds = 0; // wall time
	// Nuisance and diagnostics.
	Eigen::Matrix3d R_world_tracker = Eigen::Matrix3d::Identity(); // S: p_world =
	Eigen::Vector3d t_world = Eigen::Vector3d::Zero(); // R p_tracker / scale + t_world
	Eigen::Matrix<double, 6, 6> noise_cov =
	    Eigen::Matrix<double, 6, 6>::Zero(); // as in options
	double corr_inflation = 1;     // trace ratio of the time-correlated to the plain covariance
	int angle_outliers = 0;        // of outliers: removed by the rotation-angle test
	std::vector<char> inlier_mask; // per eye pose: 1 used in the final fit
};

// Refines X, scale and offset from the raw streams (hand: T_tracker_marker,
// tracker clock; eye: T_world_camera, camera clock; both with increasing
// stamps), starting at init (an estimate of a relative-movement method; only
// init.X.R is used as the start of the rotations, identity works too) and at
// d = opt.offset_init, which the fit must be within ~0.1 s of. The result's
// offset stays within offset_range of offset_init. Never throws; bad input
// (NaN, unsorted stamps, too few poses, a still eye stream, no overlap) gives
// ok = false and why.
JointResult joint_refine(const std::vector<he_pose> &hand, const std::vector<he_pose> &eye,
                         const Estimate &init, const JointOptions &opt);

// A stream denser than 200 Hz (median spacing < 5 ms) averaged over 10 ms
// bins (joint_thin.cc: mean time, position and chordal mean rotation of the
// consecutive poses in a bin; bins never span a gap), so that a 1 kHz stream
// costs the solve pipeline what a 100 Hz one costs, with the noise of each
// bin's mean reduced by the square root of its poses. Sparser or short
// streams are copied as they are. true if *out was thinned.
bool thin_stream(const he_pose *v, size_t n, std::vector<he_pose> *out);

// ---- Helpers of the joint pipeline, used by its tests and the benchmark
// (and by anyone who needs them before the shared ones exist).

// Coarse time offset d (INTERFACES.md sign): estimate_offset of pipeline.hh
// (the one angular-speed correlation of the solver) searched in
// [centre - range, centre + range], in this helper's calling convention.
// Returns 0 and *ret_offset, or -ENODATA when the overlap is too short / the
// motion too still / the speeds do not correlate.
int joint_offset_by_correlation(const std::vector<he_pose> &hand, const std::vector<he_pose> &eye,
                                double centre, double range, double *ret_offset);

// Relative movements for the relative-movement methods: hand interpolated at
// t_eye + offset (linear + SLERP, refused across max_gap_s), pairs (i, j) drawn
// at random (seed) with a rotation of at least min_angle_rad, up to n_max.
std::vector<Movement> joint_movements(const std::vector<he_pose> &hand,
                                      const std::vector<he_pose> &eye, double offset,
                                      double max_gap_s, int n_max, double min_angle_rad,
                                      unsigned seed);

// A simple linear initialiser (rotation by Kabsch on the movements' rotation
// vectors, then t_X and scale by linear least squares on (5)).
Estimate joint_linear_init(const std::vector<Movement> &mv);

// Residuals log(E_i^-1 S H(t_i + d) X) (rotation rad, position eye units, in
// the camera frame) of every eye pose at the given parameters, with the hand
// sampled as joint_refine samples it; rows of NaN where no hand is around.
std::vector<Eigen::Matrix<double, 6, 1>>
joint_residuals(const std::vector<he_pose> &hand, const std::vector<he_pose> &eye, const Rigid &X,
                double scale, double offset, const Eigen::Matrix3d &R_world_tracker,
                const Eigen::Vector3d &t_world, const JointOptions &opt);

} // namespace he

#endif

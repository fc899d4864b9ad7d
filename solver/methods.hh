// methods.hh: the relative-movement hand-eye methods (internal C++ API of the
// solver library; the C API in handeye.h is built on it).
//
// Notation (matches INTERFACES.md): X = T_marker_camera. A relative movement
// pairs a hand movement A = T_tracker_marker(i)^-1 T_tracker_marker(j)
// (metres) with the eye movement B = T_world_camera(i)^-1 T_world_camera(j)
// (eye units) at the same instants. They satisfy A X = X B(s), where B(s)
// has B's rotation and s times its translation, s = scale_m_per_eye_unit:
//   R_A R_X = R_X R_B                          (the paper's (4))
//   (R_A - I) t_X = s R_X t_B - t_A            (the paper's (5), our frames)
// The paper writes T_HE = X^-1 (gripper to camera); its (4)-(15) are
// implemented here in that sense, transcribed to X.
#ifndef HE_METHODS_HH
#define HE_METHODS_HH

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>
#include <vector>

namespace he {

struct Rigid {
	Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
	Eigen::Vector3d t = Eigen::Vector3d::Zero();
};

// One relative movement: hand A (metres) and eye B (eye units).
struct Movement {
	Rigid A;
	Rigid B;
	int i = 0, j = 0;   // indices of the associated absolute pose pairs
	double weight = 1;  // relative weight (1 = equal)
};

// What a method returns: X and the scale (fixed methods return the scale they
// were given). ok = false with why set when the method cannot run (e.g. too
// few movements, degenerate system).
struct Estimate {
	Rigid X;
	double scale = 1;
	bool ok = false;
	std::string why;
};

struct MethodOptions {
	double scale_fixed = 1;  // standard methods: eye translations are multiplied by it
	double lambda = 2e6;     // the paper's norm-penalty weight for (7) and (15)
	int max_iterations = 100;
};

using MethodFn = Estimate (*)(const std::vector<Movement> &, const MethodOptions &);

struct MethodInfo {
	const char *name;     // as in INTERFACES.md
	MethodFn fn;
	bool estimates_scale; // the paper's extended methods
	bool linear;          // closed form / linear least squares (5 ms budget)
};

// Every relative-movement method, terminated by {nullptr, ...}.
const MethodInfo *method_table();

// Looks a method up by name; nullptr if unknown.
const MethodInfo *find_method(const char *name);

}  // namespace he

#endif

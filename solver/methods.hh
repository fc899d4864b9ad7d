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

namespace he
{

struct Rigid {
	Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
	Eigen::Vector3d t = Eigen::Vector3d::Zero();
};

// One relative movement: hand A (metres) and eye B (eye units).
struct Movement {
	Rigid A;
	Rigid B;
	int i = 0, j = 0;  // indices of the associated absolute pose pairs
	double weight = 1; // relative weight (1 = equal)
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
	double scale_fixed = 1;   // standard methods: eye translations are multiplied by it
	double lambda = 2e6;      // the paper's norm-penalty weight for (7) and (15)
	int max_iterations = 100; // Ceres iterations of the nonlinear methods (>= 1)
};

using MethodFn = Estimate (*)(const std::vector<Movement> &, const MethodOptions &);

struct MethodInfo {
	const char *name; // as in INTERFACES.md
	MethodFn fn;
	bool estimates_scale; // the paper's extended methods
	bool linear;          // closed form / linear least squares (5 ms budget)
};

// Every relative-movement method, terminated by {nullptr, ...}.
const MethodInfo *method_table();

// Looks a method up by name; nullptr if unknown.
const MethodInfo *find_method(const char *name);

// ---------------------------------------------------------------------------
// Building blocks shared by the methods (methods.cc, methods_ext.cc). Others
// may use them; the method_table() entries are the supported entry points.
namespace detail
{

// The perpendicular rotation (spread about the weakest axis) must exceed the
// noise floor of single-axis motion by this factor in amplitude (20 dB):
// below it the second axis is mostly noise and the weak-axis rotation of X is
// determined by noise, not by the motion.
constexpr double AXIS_SNR = 10.0;

// Movements validated and expressed in normalised length units, so that no
// method depends on the magnitudes of the translations: ta = t_A / len_a and
// tb = f t_B / len_b (f = scale_fixed for the standard methods, where
// len_b = len_a is one common unit; f = 1 and len_b the eye's own RMS
// translation for the extended methods). In these units the scale is
// s_n = s len_b / len_a and t_X,n = t_X / len_a.
struct Prepared {
	std::vector<Eigen::Matrix3d> Ra, Rb;
	std::vector<Eigen::Quaterniond> qa, qb; // canonical (w >= 0)
	std::vector<Eigen::Vector3d> ta, tb;    // normalised translations
	std::vector<double> w;                  // weights
	double len_a = 1, len_b = 1;
	size_t size() const
	{
		return w.size();
	}
};

// Validates m (at least 2 movements, finite, rotations orthonormal, weights
// positive, rotations about at least two non-parallel axes well above the
// noise seen in the data) and fills *ret. common_unit: standard methods (eye
// translations times eye_factor, one unit for both); otherwise the extended
// methods' separate units (eye_factor ignored). false with *why on refusal.
// axis_snr: the second axis's rotation over the noise floor of single-axis
// motion, in amplitude.
bool prepare(const std::vector<Movement> &m, bool common_unit, double eye_factor, Prepared *ret,
             std::string *why, double axis_snr = AXIS_SNR);

// Rotation R_X from (4) by the closed-form quaternion method (Horaud-Dornaika
// 1995 Sect. 4 / OpenCV CALIB_HAND_EYE_HORAUD): smallest eigenvector of
// sum_i w_i (L(q_A) - R(q_B))^T (L(q_A) - R(q_B)).
bool rotation_quaternion(const Prepared &p, Eigen::Matrix3d *ret_R, std::string *why);

// t_X (normalised) from (5) with R_X and the normalised scale s fixed:
// weighted least squares of (R_A - I) t = s R t_B - t_A.
bool translation_ls(const Prepared &p, const Eigen::Matrix3d &R, double s, Eigen::Vector3d *ret_t,
                    std::string *why);

// t_X and s (normalised) from (6) with R_X fixed:
// [R_A - I, -R t_B] (t; s) = -t_A in weighted least squares.
bool translation_scale_ls(const Prepared &p, const Eigen::Matrix3d &R, Eigen::Vector3d *ret_t,
                          double *ret_s, std::string *why);

// Daniilidis 1999 dual-quaternion SVD method on p with the normalised eye
// translations multiplied by s; *ret_X in normalised units.
bool daniilidis_solve(const Prepared &p, double s, Rigid *ret_X, std::string *why);

// Andreff, Horaud, Espiau 2001 linear system in (vec(M), t_X) (vec column-
// major): (I3 (x) R_A - R_B^T (x) I3) vec(M) = 0 stacked with
// (R_A - I) t_X - M t_B = -t_A, weighted least squares. With the eye in its
// own unit M = s R_X (the scale of andreff-scale), else M ~ R_X.
bool andreff_linear(const Prepared &p, Eigen::Matrix3d *ret_M, Eigen::Vector3d *ret_t,
                    std::string *why);

// Estimate in the caller's units from a normalised X and scale.
Estimate denormalise(const Prepared &p, const Rigid &Xn, double s_n);

// Sign of q_A (and of the rotation's dual part) flipped where needed so that
// q_A . (q q_B q*) >= 0 for the current estimate q: the nonlinear objectives
// compare full quaternions, which are only defined up to sign.
void align_quaternion_signs(Prepared *p, const Eigen::Quaterniond &q);

// The paper's extended methods (methods_ext.cc).
Estimate method_dq_scale_sep(const std::vector<Movement> &m, const MethodOptions &o);
Estimate method_horaud_scale_sep(const std::vector<Movement> &m, const MethodOptions &o);
Estimate method_nonlin_eq7(const std::vector<Movement> &m, const MethodOptions &o);
Estimate method_nonlin_eq15(const std::vector<Movement> &m, const MethodOptions &o);
Estimate method_andreff_scale(const std::vector<Movement> &m, const MethodOptions &o);

// Smallest eigenvalue over largest of a symmetric positive semi-definite
// normal matrix below which a system counts as rank-deficient: cond(J) of
// 1e6, where the normal equations lose 12 of the 16 digits (enough left for
// the 1e-9 that noise-free data must reach).
constexpr double MIN_RECIPROCAL_CONDITION = 1e-12;

} // namespace detail

} // namespace he

#endif

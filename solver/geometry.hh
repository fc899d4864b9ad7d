// geometry.hh: rotations, quaternions, dual quaternions and rigid transforms
// shared by the solver (internal C++ API of the solver library).
//
// Conventions (INTERFACES.md): Hamilton quaternions, stored [w, x, y, z] when
// a plain vector is used (Eigen::Quaterniond keeps its own x, y, z, w order
// internally; never index its coeffs() directly). "Canonical" means w >= 0.
// Rotation vectors (so3_exp / so3_log) are axis * angle, angle in [0, pi].
// A Rigid {R, t} maps p to R p + t; T_a_b in INTERFACES.md is a Rigid.
// Every function is pure (no state, no allocation beyond its return value),
// accepts any finite input and is exact up to rounding at every angle
// (including 0 and pi).
#ifndef HE_GEOMETRY_HH
#define HE_GEOMETRY_HH

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "methods.hh"

namespace he
{

// ------------------------------------------------------------ rotations

// The cross-product matrix: skew(v) * x = v x x.
Eigen::Matrix3d skew(const Eigen::Vector3d &v);

// Rotation matrix of the rotation vector w (Rodrigues), exact near 0.
Eigen::Matrix3d so3_exp(const Eigen::Vector3d &w);

// Rotation vector of R (angle in [0, pi]); R must be a rotation. Exact near
// 0 and pi (goes through the quaternion, never through acos of the trace).
Eigen::Vector3d so3_log(const Eigen::Matrix3d &R);

// Rotation angle of R in [0, pi].
double rotation_angle(const Eigen::Matrix3d &R);

// Angle of Ra^T Rb in [0, pi]: the distance between two rotations.
double rotation_distance(const Eigen::Matrix3d &Ra, const Eigen::Matrix3d &Rb);

// The rotation nearest to M in the Frobenius norm (SVD, det forced to +1).
// M must be finite; a rank-deficient M still gives a rotation.
Eigen::Matrix3d nearest_rotation(const Eigen::Matrix3d &M);

// max |(R^T R - I)_ij| and |det R - 1|, whichever is larger: how far R is
// from being a rotation (0 for an exact rotation).
double rotation_defect(const Eigen::Matrix3d &R);

// ---------------------------------------------------------- quaternions

// Unit quaternion of the rotation R, canonical (w >= 0).
Eigen::Quaterniond quat_from_rotation(const Eigen::Matrix3d &R);

// q normalised and with w >= 0 (q and -q are the same rotation).
Eigen::Quaterniond quat_canonical(const Eigen::Quaterniond &q);

// Shortest-path spherical interpolation: u = 0 gives q0, u = 1 gives q1 (or
// -q1). Falls back to normalised linear interpolation when q0 ~ q1.
Eigen::Quaterniond quat_slerp(const Eigen::Quaterniond &q0, const Eigen::Quaterniond &q1, double u);

// [w, x, y, z] of q, and back (not normalised).
Eigen::Vector4d quat_to_wxyz(const Eigen::Quaterniond &q);
Eigen::Quaterniond quat_from_wxyz(const Eigen::Vector4d &v);

// Matrices of left and right multiplication on [w, x, y, z] vectors:
// wxyz(p * q) = quat_left(p) * wxyz(q) = quat_right(q) * wxyz(p).
Eigen::Matrix4d quat_left(const Eigen::Vector4d &p);
Eigen::Matrix4d quat_right(const Eigen::Vector4d &q);

// ----------------------------------------------------- rigid transforms

// a * b (apply b, then a).
Rigid rigid_compose(const Rigid &a, const Rigid &b);

// a^-1.
Rigid rigid_inverse(const Rigid &a);

// a^-1 * b: the movement from pose a to pose b (T_0_a, T_0_b -> T_a_b).
Rigid rigid_between(const Rigid &a, const Rigid &b);

// Interpolation between a (u = 0) and b (u = 1): linear in translation,
// SLERP in rotation.
Rigid rigid_interp(const Rigid &a, const Rigid &b, double u);

// Rigid from a translation p[3] and a quaternion q[4] = [w, x, y, z] (q is
// normalised here; it must not be zero), and back (q canonical).
Rigid rigid_from_pq(const double p[3], const double q[4]);
void rigid_to_pq(const Rigid &a, double ret_p[3], double ret_q[4]);

// True if every entry of a is finite.
bool rigid_is_finite(const Rigid &a);

// The relative movement between absolute pose pairs (Hi, Ei) and (Hj, Ej):
// A = Hi^-1 Hj (hand, T_tracker_marker), B = Ei^-1 Ej (eye, T_world_camera).
Movement make_movement(const Rigid &Hi, const Rigid &Hj, const Rigid &Ei, const Rigid &Ej, int i,
                       int j);

// -------------------------------------------------- dual quaternions

// q = r + eps d. For a rigid transform {R, t}: r = quat(R) (canonical),
// d = 1/2 (0, t) r (the paper's (8)).
struct DualQuat {
	Eigen::Quaterniond r = Eigen::Quaterniond::Identity();
	Eigen::Quaterniond d = Eigen::Quaterniond(0, 0, 0, 0);
};

// Unit dual quaternion of a (r canonical).
DualQuat dq_from_rigid(const Rigid &a);

// Rigid of a unit dual quaternion (r is normalised first, d rescaled with it).
Rigid dq_to_rigid(const DualQuat &q);

// Product a * b, and the quaternion conjugate (r*, d*).
DualQuat dq_mul(const DualQuat &a, const DualQuat &b);
DualQuat dq_conj(const DualQuat &a);

} // namespace he

#endif

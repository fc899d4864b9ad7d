// geometry.cc: rotations, quaternions, dual quaternions, rigid transforms.
#include "geometry.hh"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>

namespace he
{

namespace
{

// Below this rotation angle (rad) the exp/log series are used: their next
// terms are O(angle^4) ~ 1e-24, far below double precision.
constexpr double SMALL_ANGLE = 1e-6;

// Below this value of 1 - |cos| between two quaternions, SLERP falls back to
// normalised linear interpolation (sin of the half-angle ~ 1e-5: the error of
// the linear blend is ~ angle^3 ~ 1e-15).
constexpr double SLERP_LINEAR = 1e-10;

} // namespace

Eigen::Matrix3d skew(const Eigen::Vector3d &v)
{
	Eigen::Matrix3d S;
	S << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
	return S;
}

Eigen::Matrix3d so3_exp(const Eigen::Vector3d &w)
{
	double th = w.norm();
	// q = (cos(th/2), sin(th/2)/th * w); sin(th/2)/th -> 1/2 - th^2/48
	double k = th < SMALL_ANGLE ? 0.5 - th * th / 48.0 : std::sin(0.5 * th) / th;
	Eigen::Quaterniond q(std::cos(0.5 * th), k * w.x(), k * w.y(), k * w.z());
	return q.normalized().toRotationMatrix();
}

Eigen::Vector3d so3_log(const Eigen::Matrix3d &R)
{
	Eigen::Quaterniond q = quat_from_rotation(R);
	Eigen::Vector3d v = q.vec();
	double n = v.norm();
	double th = 2.0 * std::atan2(n, q.w());
	// log = th / sin(th/2) * v = (th / n) v; th / n = 2 atan(n/w) / n -> 2/w (1 - n^2/(3 w^2))
	double k = n < SMALL_ANGLE ? 2.0 / q.w() * (1.0 - n * n / (3.0 * q.w() * q.w())) : th / n;
	return k * v;
}

double rotation_angle(const Eigen::Matrix3d &R)
{
	Eigen::Quaterniond q = quat_from_rotation(R);
	return 2.0 * std::atan2(q.vec().norm(), q.w());
}

double rotation_distance(const Eigen::Matrix3d &Ra, const Eigen::Matrix3d &Rb)
{
	return rotation_angle(Ra.transpose() * Rb);
}

Eigen::Matrix3d nearest_rotation(const Eigen::Matrix3d &M)
{
	Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
	Eigen::Matrix3d U = svd.matrixU(), V = svd.matrixV();
	Eigen::Vector3d d(1, 1, (U * V.transpose()).determinant() < 0 ? -1 : 1);
	return U * d.asDiagonal() * V.transpose();
}

double rotation_defect(const Eigen::Matrix3d &R)
{
	double orth = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
	return std::max(orth, std::fabs(R.determinant() - 1.0));
}

Eigen::Quaterniond quat_from_rotation(const Eigen::Matrix3d &R)
{
	// Eigen picks the largest diagonal pivot (Shepperd), exact near pi.
	return quat_canonical(Eigen::Quaterniond(R));
}

Eigen::Quaterniond quat_canonical(const Eigen::Quaterniond &q)
{
	Eigen::Quaterniond u = q.normalized();
	if (u.w() < 0) {
		u.coeffs() = -u.coeffs();
	}
	return u;
}

Eigen::Quaterniond quat_slerp(const Eigen::Quaterniond &q0, const Eigen::Quaterniond &q1, double u)
{
	Eigen::Vector4d a = quat_to_wxyz(q0.normalized()), b = quat_to_wxyz(q1.normalized());
	double c = a.dot(b);
	if (c < 0) {
		b = -b;
		c = -c;
	}
	Eigen::Vector4d r;
	if (1.0 - c < SLERP_LINEAR) {
		r = (1.0 - u) * a + u * b;
	} else {
		double th = std::acos(std::min(1.0, c));
		r = (std::sin((1.0 - u) * th) * a + std::sin(u * th) * b) / std::sin(th);
	}
	return quat_from_wxyz(r).normalized();
}

Eigen::Vector4d quat_to_wxyz(const Eigen::Quaterniond &q)
{
	return Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
}

Eigen::Quaterniond quat_from_wxyz(const Eigen::Vector4d &v)
{
	return Eigen::Quaterniond(v(0), v(1), v(2), v(3));
}

Eigen::Matrix4d quat_left(const Eigen::Vector4d &p)
{
	Eigen::Matrix4d L;
	// clang-format off
	L << p(0), -p(1), -p(2), -p(3),
	     p(1),  p(0), -p(3),  p(2),
	     p(2),  p(3),  p(0), -p(1),
	     p(3), -p(2),  p(1),  p(0);
	// clang-format on
	return L;
}

Eigen::Matrix4d quat_right(const Eigen::Vector4d &q)
{
	Eigen::Matrix4d R;
	// clang-format off
	R << q(0), -q(1), -q(2), -q(3),
	     q(1),  q(0),  q(3), -q(2),
	     q(2), -q(3),  q(0),  q(1),
	     q(3),  q(2), -q(1),  q(0);
	// clang-format on
	return R;
}

Rigid rigid_compose(const Rigid &a, const Rigid &b)
{
	Rigid c;
	c.R = a.R * b.R;
	c.t = a.R * b.t + a.t;
	return c;
}

Rigid rigid_inverse(const Rigid &a)
{
	Rigid c;
	c.R = a.R.transpose();
	c.t = -(c.R * a.t);
	return c;
}

Rigid rigid_between(const Rigid &a, const Rigid &b)
{
	Rigid c;
	c.R = a.R.transpose() * b.R;
	c.t = a.R.transpose() * (b.t - a.t);
	return c;
}

Rigid rigid_interp(const Rigid &a, const Rigid &b, double u)
{
	Rigid c;
	c.t = (1.0 - u) * a.t + u * b.t;
	c.R = quat_slerp(quat_from_rotation(a.R), quat_from_rotation(b.R), u).toRotationMatrix();
	return c;
}

Rigid rigid_from_pq(const double p[3], const double q[4])
{
	Rigid a;
	a.t = Eigen::Vector3d(p[0], p[1], p[2]);
	a.R = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).normalized().toRotationMatrix();
	return a;
}

void rigid_to_pq(const Rigid &a, double ret_p[3], double ret_q[4])
{
	Eigen::Quaterniond q = quat_from_rotation(a.R);
	for (int k = 0; k < 3; k++) {
		ret_p[k] = a.t(k);
	}
	ret_q[0] = q.w();
	ret_q[1] = q.x();
	ret_q[2] = q.y();
	ret_q[3] = q.z();
}

bool rigid_is_finite(const Rigid &a)
{
	return a.R.allFinite() && a.t.allFinite();
}

Movement make_movement(const Rigid &Hi, const Rigid &Hj, const Rigid &Ei, const Rigid &Ej, int i,
                       int j)
{
	Movement m;
	m.A = rigid_between(Hi, Hj);
	m.B = rigid_between(Ei, Ej);
	m.i = i;
	m.j = j;
	return m;
}

DualQuat dq_from_rigid(const Rigid &a)
{
	DualQuat q;
	q.r = quat_from_rotation(a.R);
	Eigen::Quaterniond tq(0, a.t.x(), a.t.y(), a.t.z());
	q.d.coeffs() = 0.5 * (tq * q.r).coeffs();
	return q;
}

Rigid dq_to_rigid(const DualQuat &q)
{
	double n = q.r.norm();
	Eigen::Quaterniond r = q.r, d = q.d;
	r.coeffs() /= n;
	d.coeffs() /= n;
	Rigid a;
	a.R = r.toRotationMatrix();
	// t = 2 d r*
	a.t = 2.0 * (d * r.conjugate()).vec();
	return a;
}

DualQuat dq_mul(const DualQuat &a, const DualQuat &b)
{
	DualQuat c;
	c.r = a.r * b.r;
	c.d.coeffs() = (a.r * b.d).coeffs() + (a.d * b.r).coeffs();
	return c;
}

DualQuat dq_conj(const DualQuat &a)
{
	DualQuat c;
	c.r = a.r.conjugate();
	c.d = a.d.conjugate();
	return c;
}

} // namespace he

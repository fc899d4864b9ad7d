// methods_ext.cc: the paper's extended hand-eye methods (Schmidt, Vogt,
// Niemann 2005, Sect. 4 and 5), which estimate the scale of the eye
// trajectory with rotation and translation: dq-scale-sep, horaud-scale-sep,
// nonlin-eq7, nonlin-eq15, andreff-scale.
//
// Transcription to our frames (methods.hh): the paper's T_E T_HE = T_HE T_H
// with the scale on T_H's translation becomes A X = X B(s) with the scale on
// the eye B; paper E -> our A, paper H -> our B, T_HE -> X. All lengths are
// normalised first (detail::Prepared): the objectives are then free of the
// data's units, and the paper's lambda = 2e6 weighs a unit-free penalty.
//
// GCC 12 reports false "may be used uninitialized" warnings inside Eigen's
// fixed-size solvers; -Werror would turn them into errors.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"

#include <ceres/ceres.h>

#include <cmath>

#include "geometry.hh"
#include "methods.hh"

namespace he
{
namespace detail
{

namespace
{

// Below this norm of a quaternion's vector part (sin of half the angle) the
// rotation axis is numerically undefined; such a movement has no axis term
// in Horaud-Dornaika's objective.
constexpr double MIN_AXIS_SINE = 1e-12;

// Ceres stopping tolerances: tight enough that noise-free data converges to
// rounding (1e-9 is required of every method).
constexpr double FUNCTION_TOLERANCE = 1e-16;
constexpr double GRADIENT_TOLERANCE = 1e-16;
constexpr double PARAMETER_TOLERANCE = 1e-14;

// Hamilton product on [w, x, y, z] arrays.
template <typename T, typename U, typename V> void qmul(const T *a, const U *b, V *c)
{
	c[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
	c[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
	c[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
	c[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
}

// q v q* for a quaternion v (q not necessarily unit: |q|^2 R(q) v).
template <typename T, typename U> void qsandwich(const T *q, const U *v, T *out)
{
	T qc[4] = {q[0], -q[1], -q[2], -q[3]};
	T tmp[4];
	qmul(q, v, tmp);
	qmul(tmp, qc, out);
}

void wxyz(const Eigen::Quaterniond &q, double *out)
{
	out[0] = q.w();
	out[1] = q.x();
	out[2] = q.y();
	out[3] = q.z();
}

// ---------------------------------------------------------------- costs

// The norm penalty sqrt(lambda) (1 - q q*) of (7) and Horaud-Dornaika.
struct UnitNormPenalty {
	double sl;
	template <typename T> bool operator()(const T *q, T *r) const
	{
		r[0] = sl * (T(1) - (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]));
		return true;
	}
};

// One movement of (7): q_A - q q_B q* (4) and
// (I - R_A) t - t_A + q Q(s t_B) q* (vector part; its scalar part is 0).
struct Eq7Cost {
	double sw, qa[4], qb[4], tb[4];
	Eigen::Matrix3d C; // I - R_A
	Eigen::Vector3d ta;
	template <typename T> bool operator()(const T *q, const T *t, const T *s, T *r) const
	{
		T rq[4], st[4] = {T(0), s[0] * tb[1], s[0] * tb[2], s[0] * tb[3]}, rt[4];
		qsandwich(q, qb, rq);
		qsandwich(q, st, rt);
		for (int i = 0; i < 4; i++) {
			r[i] = sw * (qa[i] - rq[i]);
		}
		for (int i = 0; i < 3; i++) {
			T lin = C(i, 0) * t[0] + C(i, 1) * t[1] + C(i, 2) * t[2] - ta(i);
			r[4 + i] = sw * (lin + rt[i + 1]);
		}
		return true;
	}
};

// One movement of Horaud-Dornaika 1995's nonlinear objective at a fixed scale:
// n_A - q n_B q* (unit rotation axes) and q Q(s t_B) q* - (R_A - I) t - t_A.
struct HoraudCost {
	double sw, swa, na[4], nb[4], stb[4];
	Eigen::Matrix3d C; // R_A - I
	Eigen::Vector3d ta;
	template <typename T> bool operator()(const T *q, const T *t, T *r) const
	{
		T rn[4], rt[4];
		qsandwich(q, nb, rn);
		qsandwich(q, stb, rt);
		for (int i = 0; i < 3; i++) {
			r[i] = swa * (na[i + 1] - rn[i + 1]);
			T lin = C(i, 0) * t[0] + C(i, 1) * t[1] + C(i, 2) * t[2] + ta(i);
			r[3 + i] = sw * (rt[i + 1] - lin);
		}
		return true;
	}
};

// One movement of (15) in our frames, x = x_nd + eps x_d = s q_X + eps 1/2 t_X q_X:
//   q_A x_nd - x_nd q_B
//   q_A x_d + |x_nd|^-1 q'_A x_nd - x_nd q'_B - x_d q_B
// (the paper's (15) prints the last sign as +; (14), from which it is
// derived, has -, which is what holds at the solution).
struct Eq15Cost {
	double sw, qa[4], qad[4], qb[4], qbd[4];
	template <typename T> bool operator()(const T *nd, const T *d, T *r) const
	{
		T a[4], b[4], c[4], e[4], f[4], g[4];
		T inv = T(1) / sqrt(nd[0] * nd[0] + nd[1] * nd[1] + nd[2] * nd[2] + nd[3] * nd[3]);
		qmul(qa, nd, a);
		qmul(nd, qb, b);
		qmul(qa, d, c);
		qmul(qad, nd, e);
		qmul(nd, qbd, f);
		qmul(d, qb, g);
		for (int i = 0; i < 4; i++) {
			r[i] = sw * (a[i] - b[i]);
			r[4 + i] = sw * (c[i] + inv * e[i] - f[i] - g[i]);
		}
		return true;
	}
};

// The penalty sqrt(lambda) (x_nd x_d* + x_d x_nd*) of (15): that quaternion
// is real, 2 (x_nd . x_d).
struct DualNormPenalty {
	double sl;
	template <typename T> bool operator()(const T *nd, const T *d, T *r) const
	{
		r[0] = sl * T(2) * (nd[0] * d[0] + nd[1] * d[1] + nd[2] * d[2] + nd[3] * d[3]);
		return true;
	}
};

// Runs Ceres on a built problem; false with *why when it did not converge
// to a usable point.
bool run(ceres::Problem *pb, const MethodOptions &o, std::string *why)
{
	ceres::Solver::Options so;
	so.linear_solver_type = ceres::DENSE_QR;
	so.max_num_iterations = o.max_iterations;
	so.function_tolerance = FUNCTION_TOLERANCE;
	so.gradient_tolerance = GRADIENT_TOLERANCE;
	so.parameter_tolerance = PARAMETER_TOLERANCE;
	so.logging_type = ceres::SILENT;
	so.minimizer_progress_to_stdout = false;
	so.num_threads = 1;
	ceres::Solver::Summary sum;
	ceres::Solve(so, pb, &sum);
	if (!sum.IsSolutionUsable()) {
		*why = "nonlinear refinement failed: " + sum.message;
		return false;
	}
	return true;
}

bool check_options(const MethodOptions &o, std::string *why)
{
	if (!(std::isfinite(o.lambda) && o.lambda >= 0) || o.max_iterations < 1) {
		*why = "invalid options: lambda must be finite and >= 0, max_iterations >= 1";
		return false;
	}
	return true;
}

// (4) by the quaternion method, then (6): R_X, t_X and s, normalised units.
bool scale_separated(const Prepared &p, Rigid *ret_X, double *ret_s, std::string *why)
{
	return rotation_quaternion(p, &ret_X->R, why) &&
	       translation_scale_ls(p, ret_X->R, &ret_X->t, ret_s, why);
}

// The paper's Sect. 5 ending of (7) and (15): R, t re-estimated with the
// linear dual-quaternion method at the scale found.
Estimate finish_dq(const Prepared &p, double s_n)
{
	Estimate e;
	Rigid Xn;
	if (!(std::isfinite(s_n) && s_n > 0)) {
		e.why = "nonlinear refinement gave a non-positive scale";
		return e;
	}
	if (!daniilidis_solve(p, s_n, &Xn, &e.why)) {
		return e;
	}
	return denormalise(p, Xn, s_n);
}

} // namespace

// dq-scale-sep: the scale from (4) and (6) first, the eye rescaled, then
// Daniilidis' linear dual-quaternion method for R_X and t_X.
Estimate method_dq_scale_sep(const std::vector<Movement> &m, const MethodOptions &o)
{
	Estimate e;
	Prepared p;
	Rigid X0;
	double s;
	if (!prepare(m, false, 1.0, &p, &e.why) || !scale_separated(p, &X0, &s, &e.why)) {
		return e;
	}
	return finish_dq(p, s);
}

namespace
{

// Horaud-Dornaika's nonlinear joint fit of q and t at the fixed scale s,
// started at X0 (normalised units).
bool horaud_nonlinear(const Prepared &p, double s, const MethodOptions &o, Rigid *X,
                      std::string *why)
{
	double q[4], t[3] = {X->t.x(), X->t.y(), X->t.z()};
	wxyz(quat_from_rotation(X->R), q);
	ceres::Problem pb;
	for (size_t k = 0; k < p.size(); k++) {
		auto *c = new HoraudCost;
		Eigen::Vector3d va = p.qa[k].vec(), vb = p.qb[k].vec();
		bool axis = va.norm() > MIN_AXIS_SINE && vb.norm() > MIN_AXIS_SINE;
		Eigen::Vector3d na = axis ? Eigen::Vector3d(va.normalized()) : va;
		Eigen::Vector3d nb = axis ? Eigen::Vector3d(vb.normalized()) : vb;
		if (axis && na.dot(X->R * nb) < 0) {
			na = -na; // angle near pi: the axis sign is arbitrary
		}
		c->sw = std::sqrt(p.w[k]);
		c->swa = axis ? c->sw : 0.0;
		c->na[0] = c->nb[0] = c->stb[0] = 0;
		for (int i = 0; i < 3; i++) {
			c->na[i + 1] = na(i);
			c->nb[i + 1] = nb(i);
			c->stb[i + 1] = s * p.tb[k](i);
		}
		c->C = p.Ra[k] - Eigen::Matrix3d::Identity();
		c->ta = p.ta[k];
		pb.AddResidualBlock(new ceres::AutoDiffCostFunction<HoraudCost, 6, 4, 3>(c),
		                    nullptr, q, t);
	}
	pb.AddResidualBlock(new ceres::AutoDiffCostFunction<UnitNormPenalty, 1, 4>(
	                        new UnitNormPenalty{std::sqrt(o.lambda)}),
	                    nullptr, q);
	if (!run(&pb, o, why)) {
		return false;
	}
	X->R = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).normalized().toRotationMatrix();
	X->t = Eigen::Vector3d(t[0], t[1], t[2]);
	return rigid_is_finite(*X);
}

} // namespace

// horaud-scale-sep: the scale as in dq-scale-sep, then Horaud-Dornaika's
// nonlinear joint rotation + translation fit (started at the closed-form
// quaternion rotation and the translation of (6)).
Estimate method_horaud_scale_sep(const std::vector<Movement> &m, const MethodOptions &o)
{
	Estimate e;
	Prepared p;
	Rigid Xn;
	double s;
	if (!check_options(o, &e.why) || !prepare(m, false, 1.0, &p, &e.why) ||
	    !scale_separated(p, &Xn, &s, &e.why) || !horaud_nonlinear(p, s, o, &Xn, &e.why)) {
		return e;
	}
	return denormalise(p, Xn, s);
}

namespace
{

// Minimises (7) over q, t, s from the start (q0, X.t, *s); *s is updated.
bool eq7_nonlinear(Prepared *p, const Rigid &X0, double *s, const MethodOptions &o,
                   std::string *why)
{
	Eigen::Quaterniond q0 = quat_from_rotation(X0.R);
	align_quaternion_signs(p, q0);
	double q[4], t[3] = {X0.t.x(), X0.t.y(), X0.t.z()}, sv[1] = {*s};
	wxyz(q0, q);
	ceres::Problem pb;
	for (size_t k = 0; k < p->size(); k++) {
		auto *c = new Eq7Cost;
		c->sw = std::sqrt(p->w[k]);
		wxyz(p->qa[k], c->qa);
		wxyz(p->qb[k], c->qb);
		c->tb[0] = 0;
		for (int i = 0; i < 3; i++) {
			c->tb[i + 1] = p->tb[k](i);
		}
		c->C = Eigen::Matrix3d::Identity() - p->Ra[k];
		c->ta = p->ta[k];
		pb.AddResidualBlock(new ceres::AutoDiffCostFunction<Eq7Cost, 7, 4, 3, 1>(c),
		                    nullptr, q, t, sv);
	}
	pb.AddResidualBlock(new ceres::AutoDiffCostFunction<UnitNormPenalty, 1, 4>(
	                        new UnitNormPenalty{std::sqrt(o.lambda)}),
	                    nullptr, q);
	if (!run(&pb, o, why)) {
		return false;
	}
	*s = sv[0];
	return true;
}

// The paper's Sect. 5 recipe shared by (7) and (15): start at dq-scale-sep,
// run the nonlinear step (which refines the scale), then re-estimate R, t by
// the linear DQ method at that scale.
using NonlinearStep = bool (*)(Prepared *, const Rigid &, double *, const MethodOptions &,
                               std::string *);

Estimate nonlinear_from_dq_scale_sep(const std::vector<Movement> &m, const MethodOptions &o,
                                     NonlinearStep step)
{
	Estimate e;
	Prepared p;
	Rigid X0;
	double s;
	if (!check_options(o, &e.why) || !prepare(m, false, 1.0, &p, &e.why) ||
	    !scale_separated(p, &X0, &s, &e.why) || !daniilidis_solve(p, s, &X0, &e.why) ||
	    !step(&p, X0, &s, o, &e.why)) {
		return e;
	}
	return finish_dq(p, s);
}

} // namespace

// nonlin-eq7: (7) over q, t, s with the norm penalty, started at
// dq-scale-sep; then R, t re-estimated by the linear DQ method at that scale.
Estimate method_nonlin_eq7(const std::vector<Movement> &m, const MethodOptions &o)
{
	return nonlinear_from_dq_scale_sep(m, o, eq7_nonlinear);
}

namespace
{

// Minimises (15) over the 8 entries of x = s q + eps 1/2 t q from X0 and *s;
// *s becomes |x_nd|.
bool eq15_nonlinear(Prepared *p, const Rigid &X0, double *s, const MethodOptions &o,
                    std::string *why)
{
	Eigen::Quaterniond q0 = quat_from_rotation(X0.R);
	align_quaternion_signs(p, q0);
	DualQuat x0 = dq_from_rigid(X0);
	double nd[4], d[4];
	wxyz(x0.r, nd);
	wxyz(x0.d, d);
	for (int i = 0; i < 4; i++) {
		nd[i] *= *s; // x_nd = s q; x_d = 1/2 t q is unscaled
	}
	ceres::Problem pb;
	for (size_t k = 0; k < p->size(); k++) {
		auto *c = new Eq15Cost;
		Rigid A{p->Ra[k], p->ta[k]}, B{p->Rb[k], p->tb[k]};
		DualQuat a = dq_from_rigid(A), b = dq_from_rigid(B);
		if (a.r.coeffs().dot(p->qa[k].coeffs()) < 0) { // keep the aligned sign
			a.r.coeffs() = -a.r.coeffs();
			a.d.coeffs() = -a.d.coeffs();
		}
		c->sw = std::sqrt(p->w[k]);
		wxyz(a.r, c->qa);
		wxyz(a.d, c->qad);
		wxyz(b.r, c->qb);
		wxyz(b.d, c->qbd);
		pb.AddResidualBlock(new ceres::AutoDiffCostFunction<Eq15Cost, 8, 4, 4>(c), nullptr,
		                    nd, d);
	}
	pb.AddResidualBlock(new ceres::AutoDiffCostFunction<DualNormPenalty, 1, 4, 4>(
	                        new DualNormPenalty{std::sqrt(o.lambda)}),
	                    nullptr, nd, d);
	if (!run(&pb, o, why)) {
		return false;
	}
	*s = std::sqrt(nd[0] * nd[0] + nd[1] * nd[1] + nd[2] * nd[2] + nd[3] * nd[3]);
	return true;
}

} // namespace

// nonlin-eq15: (15) over the non-unit dual quaternion (constraint (12) as a
// penalty), started at dq-scale-sep; then R, t re-estimated by the linear DQ
// method at the scale |x_nd|.
Estimate method_nonlin_eq15(const std::vector<Movement> &m, const MethodOptions &o)
{
	return nonlinear_from_dq_scale_sep(m, o, eq15_nonlinear);
}

// andreff-scale: Andreff 2001's linear formulation with the scale, unknowns
// vec(s R_X) and t_X; s = cbrt(det(s R_X)), R_X the nearest rotation of
// s R_X / s, t_X from the same linear solution.
Estimate method_andreff_scale(const std::vector<Movement> &m, const MethodOptions &o)
{
	Estimate e;
	Prepared p;
	Eigen::Matrix3d M;
	Rigid Xn;
	if (!prepare(m, false, 1.0, &p, &e.why) || !andreff_linear(p, &M, &Xn.t, &e.why)) {
		return e;
	}
	double det = M.determinant();
	if (!(det > 0)) {
		e.why = "Andreff's scaled rotation has a non-positive determinant: the eye "
		        "trajectory does not match the hand (mirrored, or a different motion)";
		return e;
	}
	double s = std::cbrt(det);
	Xn.R = nearest_rotation(M / s);
	return denormalise(p, Xn, s);
}

} // namespace detail
} // namespace he

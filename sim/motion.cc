// motion.cc: smooth endoscope trajectories, hand-eye transform and noisy
// pose streams (see motion.hh for the model).
#include "sim/motion.hh"

#include <algorithm>
#include <cmath>
#include <random>

namespace he
{
namespace sim
{

namespace
{

constexpr double kDeg = M_PI / 180;
constexpr int kWaveTerms = 4;             // sinusoids per motion component
constexpr double kSceneSampleStep = 0.05; // s, trajectory sampling for the scene extent
constexpr double kSceneHalfFov = 35 * kDeg;
constexpr double kSceneMargin = 1.2;     // extent safety factor
constexpr double kSweepStep = 1.0 / 240; // s, sampling of the angular speed (sweep option)
constexpr int kSweepPasses = 8;
constexpr double kSweepTol = 0.01;

using Rng = std::mt19937_64;

double uniform(Rng &rng, double lo, double hi)
{
	return std::uniform_real_distribution<double>(lo, hi)(rng);
}

Eigen::Vector3d gauss3(Rng &rng, double sigma)
{
	std::normal_distribution<double> n(0, 1);
	Eigen::Vector3d v(n(rng), n(rng), n(rng));
	return sigma * v;
}

Eigen::Matrix3d random_rotation(Rng &rng)
{
	std::normal_distribution<double> n(0, 1);
	Eigen::Quaterniond q(n(rng), n(rng), n(rng), n(rng));
	return q.normalized().toRotationMatrix();
}

// A wave whose peak never exceeds amp: term amplitudes share amp.
Wave make_wave(Rng &rng, double amp, double fmin, double fmax)
{
	Wave w;
	double u[kWaveTerms], sum = 0;
	for (int k = 0; k < kWaveTerms; k++) {
		u[k] = uniform(rng, 0.5, 1.0);
		sum += u[k];
	}
	for (int k = 0; k < kWaveTerms; k++) {
		w.a[k] = amp * u[k] / sum;
		w.f[k] = uniform(rng, fmin, fmax);
		w.phi[k] = uniform(rng, 0, 2 * M_PI);
	}
	return w;
}

// Rotation whose z axis is dir (unit) and whose x axis is as close to hint
// as possible.
Eigen::Matrix3d look_along(const Eigen::Vector3d &dir, const Eigen::Vector3d &hint)
{
	Eigen::Vector3d z = dir.normalized();
	Eigen::Vector3d x = (hint - hint.dot(z) * z).normalized();
	Eigen::Matrix3d R;
	R.col(0) = x;
	R.col(1) = z.cross(x);
	R.col(2) = z;
	return R;
}

// Draws X: camera at the tip, marker lever behind it, off the axis.
Rigid make_X(Rng &rng, const MotionOptions &o)
{
	double lever = uniform(rng, o.lever_min_m, o.lever_max_m);
	double r = uniform(rng, 0, o.marker_offaxis_m);
	double a = uniform(rng, 0, 2 * M_PI);
	Eigen::Vector3d m_c(r * std::cos(a), r * std::sin(a), 0);
	m_c.z() = -std::sqrt(std::max(lever * lever - r * r, 0.0));
	Rigid X;
	X.R = random_rotation(rng); // R_marker_camera
	X.t = -X.R * m_c;           // camera position in the marker frame
	return X;
}

} // namespace

double Wave::operator()(double t) const
{
	double v = 0;
	for (int k = 0; k < kWaveTerms; k++) {
		v += a[k] * std::sin(2 * M_PI * f[k] * t + phi[k]);
	}
	return v;
}

Rigid compose(const Rigid &a, const Rigid &b)
{
	Rigid c;
	c.R = a.R * b.R;
	c.t = a.R * b.t + a.t;
	return c;
}

Rigid inverse(const Rigid &a)
{
	Rigid c;
	c.R = a.R.transpose();
	c.t = -(c.R * a.t);
	return c;
}

Eigen::Matrix3d expmap(const Eigen::Vector3d &w)
{
	double th = w.norm();
	if (th < 1e-300) {
		return Eigen::Matrix3d::Identity();
	}
	return Eigen::AngleAxisd(th, w / th).toRotationMatrix();
}

he_pose to_pose(double t, const Rigid &T)
{
	he_pose p;
	p.t = t;
	Eigen::Quaterniond q(T.R);
	q.normalize();
	if (q.w() < 0) {
		q.coeffs() *= -1;
	}
	p.q[0] = q.w();
	p.q[1] = q.x();
	p.q[2] = q.y();
	p.q[3] = q.z();
	for (int k = 0; k < 3; k++) {
		p.p[k] = T.t[k];
	}
	return p;
}

Rigid from_pose(const he_pose &p)
{
	Rigid T;
	T.R = Eigen::Quaterniond(p.q[0], p.q[1], p.q[2], p.q[3]).normalized().toRotationMatrix();
	T.t = Eigen::Vector3d(p.p[0], p.p[1], p.p[2]);
	return T;
}

Motion::Motion(const MotionOptions &opt) : opt_(opt)
{
	Rng rng(opt.seed * 0x9E3779B97F4A7C15ull + 17);
	X_ = make_X(rng, opt);
	X_inv_ = inverse(X_);
	// The scene lies around a random point below the tracker, the mean view
	// direction tilted at random from straight down.
	Eigen::Vector3d focus(uniform(rng, -0.2, 0.2), uniform(rng, -0.2, 0.2),
	                      uniform(rng, 1.2, 1.8));
	Eigen::Vector3d view = Eigen::Vector3d(uniform(rng, -0.4, 0.4), uniform(rng, -0.4, 0.4), 1);
	Eigen::Vector3d hint(std::cos(uniform(rng, 0, 2 * M_PI)),
	                     std::sin(uniform(rng, 0, 2 * M_PI)), 0);
	R0_ = look_along(view, hint);
	double f0 = opt.min_freq_hz, f1 = opt.max_freq_hz;
	if (opt.kind == MotionKind::free) {
		w_[0] = make_wave(rng, opt.free_lateral_m, f0, f1);
		w_[1] = make_wave(rng, opt.free_lateral_m, f0, f1);
		w_[2] = make_wave(rng, opt.free_depth_m, f0, f1);
		w_[3] = make_wave(rng, opt.free_aim_m, f0, f1);
		w_[4] = make_wave(rng, opt.free_aim_m, f0, f1);
		w_[5] = make_wave(rng, opt.free_roll_deg * kDeg, f0, f1);
		pivot_ = focus;
	} else {
		w_[0] = make_wave(rng, opt.trocar_pivot_deg * kDeg, f0, f1);
		w_[1] = make_wave(rng, opt.trocar_pivot_deg * kDeg, f0, f1);
		w_[2] = make_wave(rng, opt.trocar_roll_deg * kDeg, f0, f1);
		w_[3] = make_wave(rng, opt.trocar_insert_amp_m, f0, f1);
		pivot_ = focus - (opt.trocar_insert_m + opt.working_distance_m) * R0_.col(2);
	}
	scene_.T_tracker_scene.R = R0_;
	scene_.T_tracker_scene.t = focus;
	scene_.focus = focus;
	scene_.working_distance_m = opt.working_distance_m;
	if (opt.sweep_deg_s > 0) {
		// Speeds scale with the factor exactly only over an endless path;
		// further passes correct for the part of it that [0, duration] sees
		// (a short motion's median moves with the part), until within
		// kSweepTol.
		for (int pass = 0; pass < kSweepPasses; pass++) {
			std::vector<double> w = angular_speeds(*this, kSweepStep);
			std::nth_element(w.begin(), w.begin() + w.size() / 2, w.end());
			double med = w[w.size() / 2];
			if (!(med > 0)) {
				break;
			}
			double k = opt.sweep_deg_s * kDeg / med;
			if (std::fabs(k - 1) < kSweepTol) {
				break;
			}
			speed_factor_ *= k;
			for (Wave &wv : w_) {
				for (double &f : wv.f) {
					f *= k;
				}
			}
		}
	}
	// Extent: the farthest a 70-degree view's corner ray meets the plane.
	double ext = 0;
	for (double t = 0; t <= opt.duration_s; t += kSceneSampleStep) {
		Rigid C = camera(t);
		for (int c = 0; c < 4; c++) {
			double tx = std::tan(kSceneHalfFov) * (c & 1 ? 1 : -1);
			double ty = std::tan(kSceneHalfFov) * (c & 2 ? 1 : -1);
			Eigen::Vector3d ray = C.R * Eigen::Vector3d(tx, ty, 1);
			Eigen::Vector3d o = R0_.transpose() * (C.t - focus);
			Eigen::Vector3d r = R0_.transpose() * ray;
			if (r.z() <= 1e-3) {
				continue;
			}
			Eigen::Vector3d hit = o - o.z() / r.z() * r;
			ext = std::max(ext, std::max(std::fabs(hit.x()), std::fabs(hit.y())));
		}
	}
	scene_.extent_m = kSceneMargin * ext;
}

// Free motion: camera at focus - D view + wander, aimed at focus + aim
// wander, rolled about the optical axis.
Rigid Motion::free_camera(double t) const
{
	const Eigen::Vector3d &f = scene_.focus;
	Eigen::Vector3d c = f - opt_.working_distance_m * R0_.col(2) + w_[0](t) * R0_.col(0) +
	                    w_[1](t) * R0_.col(1) + w_[2](t) * R0_.col(2);
	Eigen::Vector3d aim = f + w_[3](t) * R0_.col(0) + w_[4](t) * R0_.col(1);
	Eigen::Matrix3d R = look_along(aim - c, R0_.col(0));
	Rigid C;
	C.R = R * expmap(Eigen::Vector3d(0, 0, w_[5](t)));
	C.t = c;
	return C;
}

// Trocar motion: shaft through the pivot, tilted by two angles, rolled about
// itself; the camera at the tip, depth trocar_insert_m + insertion wave.
Rigid Motion::trocar_camera(double t) const
{
	Eigen::Matrix3d Rs = R0_ * expmap(Eigen::Vector3d(w_[0](t), w_[1](t), 0)) *
	                     expmap(Eigen::Vector3d(0, 0, w_[2](t)));
	double depth = opt_.trocar_insert_m + w_[3](t);
	Rigid C;
	C.R = Rs * expmap(Eigen::Vector3d(opt_.oblique_deg * kDeg, 0, 0));
	C.t = pivot_ + depth * Rs.col(2);
	return C;
}

Rigid Motion::camera(double t) const
{
	return opt_.kind == MotionKind::free ? free_camera(t) : trocar_camera(t);
}

void Motion::set_X(const Rigid &X)
{
	X_ = X;
	X_inv_ = inverse(X);
}

std::vector<double> angular_speeds(const Motion &m, double step_s)
{
	std::vector<double> w;
	double T = m.options().duration_s;
	Eigen::Matrix3d prev = m.camera(0).R;
	for (double t = step_s; t <= T; t += step_s) {
		Eigen::Matrix3d R = m.camera(t).R;
		w.push_back(Eigen::AngleAxisd(prev.transpose() * R).angle() / step_s);
		prev = R;
	}
	if (w.empty()) {
		w.push_back(0);
	}
	return w;
}

Rigid Motion::marker(double t) const
{
	return compose(camera(t), X_inv_);
}

namespace
{

// One noisy eye pose (camera frame noise, SfM-like), in the world frame.
Rigid eye_noise(Rng &rng, const Rigid &C, const StreamOptions &o, double depth)
{
	Eigen::Matrix3d dR = expmap(gauss3(rng, o.eye_rot_sigma_deg * kDeg));
	Rigid P;
	P.R = dR;
	if (o.eye_rot_about_scene) {
		Eigen::Vector3d f(0, 0, depth);
		P.t = f - dR * f;
	}
	P.t += gauss3(rng, o.eye_pos_sigma_m);
	return compose(C, P);
}

// A gross outlier: rotation error in [min, max] degrees about a random axis
// and a centre error of up to a few working distances.
Rigid eye_outlier(Rng &rng, const Rigid &C, const StreamOptions &o, double depth)
{
	Eigen::Vector3d axis = gauss3(rng, 1).normalized();
	double ang = uniform(rng, o.outlier_min_deg, o.outlier_max_deg) * kDeg;
	Rigid P;
	P.R = expmap(ang * axis);
	P.t = uniform(rng, 0.5, 3) * depth * gauss3(rng, 1).normalized();
	return compose(C, P);
}

} // namespace

Streams make_streams(const Motion &m, const StreamOptions &o)
{
	Rng rng(o.seed * 0xD1B54A32D192ED03ull + 5);
	Streams s;
	s.X = m.X();
	s.time_offset_s = o.time_offset_s;
	s.scale_m_per_eye_unit = std::pow(10.0, uniform(rng, o.scale_log10_min, o.scale_log10_max));
	s.R_world_tracker = random_rotation(rng);
	s.t_world = gauss3(rng, o.world_offset_m) / s.scale_m_per_eye_unit;
	double T = m.options().duration_s;
	std::normal_distribution<double> jit(0, 1);
	int nh = (int)std::floor(T * o.hand_rate_hz) + 1;
	for (int k = 0; k < nh; k++) {
		double tau = k / o.hand_rate_hz;
		Rigid H = m.marker(tau);
		Rigid P;
		P.R = expmap(gauss3(rng, o.hand_rot_sigma_deg * kDeg));
		H = compose(H, P);
		H.t += gauss3(rng, o.hand_pos_sigma_m);
		s.hand.push_back(to_pose(tau + o.clock_jitter_s * jit(rng), H));
	}
	int ne = (int)std::floor(T * o.eye_rate_hz) + 1;
	std::vector<int> idx(ne);
	for (int k = 0; k < ne; k++) {
		idx[k] = k;
	}
	std::shuffle(idx.begin(), idx.end(), rng);
	s.eye_outlier.assign(ne, 0);
	int nout = (int)std::lround(o.outlier_fraction * ne);
	for (int k = 0; k < nout && k < ne; k++) {
		s.eye_outlier[idx[k]] = 1;
	}
	double depth = m.options().working_distance_m;
	double k_eye = 1 / s.scale_m_per_eye_unit;
	for (int k = 0; k < ne; k++) {
		double tau = k / o.eye_rate_hz;
		Rigid C = m.camera(tau);
		C = s.eye_outlier[k] ? eye_outlier(rng, C, o, depth) : eye_noise(rng, C, o, depth);
		Rigid E;
		E.R = s.R_world_tracker * C.R;
		E.t = k_eye * (s.R_world_tracker * C.t) + s.t_world;
		s.eye.push_back(to_pose(tau - o.time_offset_s + o.clock_jitter_s * jit(rng), E));
		s.eye_instant.push_back(tau);
	}
	return s;
}

} // namespace sim
} // namespace he

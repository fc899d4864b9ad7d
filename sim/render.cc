// render.cc: the simulator's endoscope camera model and the per-pixel ray
// caster with the light at the lens and the sensor model. See render.hh.
#include <algorithm>
#include <cmath>
#include <opencv2/core/utility.hpp>
#include <stdexcept>

#include "sim/render.hh"

namespace he
{
namespace sim
{

namespace
{

constexpr int kMinSide = 16, kMaxSide = 8192;
// Endoscope optics: the image corner sees half the diagonal field of view
// off the axis through barrel distortion k1 k2 k3 (monotonic to about 63
// degrees) and a little decentring (p1 p2) and principal point offset.
constexpr double kK1 = -0.30, kK2 = 0.09, kK3 = -0.01, kP1 = 4e-4, kP2 = -3e-4;
constexpr double kCentreShiftX = 1.0 / 200, kCentreShiftY = -1.0 / 240; // of the size
constexpr int kUnprojectIterations = 50;
constexpr double kUnprojectTol = 1e-13;
constexpr double kMinGrazing = 0.15;    // footprint clamp: cos(incidence) floor
constexpr int kLutSize = 16384;         // gamma table entries (0.3 DN steps at 1e-3)
constexpr double kSpecularFloor = 1e-3; // specular terms below this are skipped
constexpr int kMaxTimedSubframes = 256; // FrameTiming::subframes, at most

// Distorted normalised coordinates of undistorted (x, y), with the Jacobian.
void distort(const double *k, double x, double y, double *xd, double *yd, double J[4])
{
	double r2 = x * x + y * y;
	double rad = 1 + r2 * (k[0] + r2 * (k[1] + r2 * k[4]));
	double drad = k[0] + r2 * (2 * k[1] + 3 * r2 * k[4]); // d rad / d r2
	double p1 = k[2], p2 = k[3];
	*xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
	*yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
	if (J) {
		J[0] = rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x;
		J[1] = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y;
		J[2] = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y;
		J[3] = rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x;
	}
}

// One 16-bit lane of a hash as a uniform in [0, 1).
inline float lane(uint64_t h, int i)
{
	return (float)((h >> (16 * i)) & 0xffff) * (1.f / 65536.f);
}

// Approximately standard normal from the four 16-bit lanes of a hash
// (Irwin-Hall, n = 4: variance 1/3, scaled to 1; tails cut at 3.46 sigma).
inline float gauss4(uint64_t h)
{
	const float scale = 1.7320508f; // sqrt(3)
	return (lane(h, 0) + lane(h, 1) + lane(h, 2) + lane(h, 3) - 2.f) * scale;
}

} // namespace

Intrinsics endoscope_intrinsics(int width, int height, double corner_tan)
{
	if (width < kMinSide || height < kMinSide || width > kMaxSide || height > kMaxSide) {
		throw std::invalid_argument("image size out of range");
	}
	double fov_deg = fov_of_corner_tan(corner_tan);
	if (!(fov_deg >= kMinFovDeg - 1e-9 && fov_deg <= kMaxFovDeg + 1e-9)) {
		throw std::invalid_argument("field of view out of range");
	}
	Intrinsics K;
	K.width = width;
	K.height = height;
	double k[5] = {kK1, kK2, kP1, kP2, kK3};
	std::copy(k, k + 5, K.dist);
	double rd, yd;
	distort(K.dist, corner_tan, 0, &rd, &yd, nullptr);
	double half_diag = 0.5 * std::hypot(width, height);
	K.fx = K.fy = half_diag / rd;
	K.cx = 0.5 * (width - 1) + kCentreShiftX * width;
	K.cy = 0.5 * (height - 1) + kCentreShiftY * height;
	return K;
}

bool project(const Intrinsics &K, const Eigen::Vector3d &p, Eigen::Vector2d *ret_px)
{
	if (!(p.z() > 0)) {
		return false;
	}
	double xd, yd;
	distort(K.dist, p.x() / p.z(), p.y() / p.z(), &xd, &yd, nullptr);
	*ret_px = Eigen::Vector2d(K.fx * xd + K.cx, K.fy * yd + K.cy);
	return true;
}

bool unproject(const Intrinsics &K, const Eigen::Vector2d &px, Eigen::Vector2d *ret_xn)
{
	double tx = (px.x() - K.cx) / K.fx, ty = (px.y() - K.cy) / K.fy;
	double x = tx, y = ty;
	for (int it = 0; it < kUnprojectIterations; it++) {
		double xd, yd, J[4];
		distort(K.dist, x, y, &xd, &yd, J);
		double ex = xd - tx, ey = yd - ty;
		if (std::hypot(ex, ey) < kUnprojectTol) {
			*ret_xn = Eigen::Vector2d(x, y);
			return true;
		}
		double det = J[0] * J[3] - J[1] * J[2];
		if (!(det > 0)) {
			return false; // past the fold of the polynomial
		}
		x -= (J[3] * ex - J[1] * ey) / det;
		y -= (-J[2] * ex + J[0] * ey) / det;
	}
	return false;
}

struct Renderer::Impl {
	Intrinsics K;
	const Tissue *scene = nullptr;
	RenderOptions opt;
	std::vector<Eigen::Vector3f> rays; // unit, camera frame; z = 0 marks no ray
	std::vector<float> angle;          // angular size of the pixel, radians
	std::vector<float> gain;           // exposure x beam x vignetting per pixel
	std::vector<uint8_t> lut;          // linear [0, 1] in kLutSize steps -> gamma-encoded
	double spec_cos_min = 0;           // cos(incidence) below which cos^shininess < floor

	void precompute();
	void render_rows(const Rigid &T, uint64_t seed, cv::Mat &out, int r0, int r1) const;
	void render_rows_timed(const std::vector<Rigid> &poses, int n_sub, bool per_row, float gain,
	                       uint64_t seed, cv::Mat &out, int r0, int r1) const;
	void shade(const Eigen::Vector3d &o, const Eigen::Vector3d &d, size_t k,
	           Eigen::Vector3f *ret_bgr, double *t_near = nullptr) const;
};

void Renderer::Impl::precompute()
{
	int w = K.width, h = K.height;
	rays.assign((size_t)w * h, Eigen::Vector3f::Zero());
	angle.assign(rays.size(), 0.f);
	gain.assign(rays.size(), 0.f);
	for (int v = 0; v < h; v++) {
		for (int u = 0; u < w; u++) {
			Eigen::Vector2d xn;
			if (unproject(K, Eigen::Vector2d(u, v), &xn)) {
				rays[(size_t)v * w + u] =
				    Eigen::Vector3d(xn.x(), xn.y(), 1).normalized().cast<float>();
			}
		}
	}
	lut.resize(kLutSize);
	for (int i = 0; i < kLutSize; i++) {
		lut[i] = (uint8_t)std::lround(255 * std::pow(i / (kLutSize - 1.0), 1 / opt.gamma));
	}
	spec_cos_min = std::pow(kSpecularFloor, 1 / std::max(opt.shininess, 1.0));
	double corner2 =
	    std::pow(std::max(K.cx, w - 1 - K.cx), 2) + std::pow(std::max(K.cy, h - 1 - K.cy), 2);
	for (int v = 0; v < h; v++) {
		for (int u = 0; u < w; u++) {
			size_t k = (size_t)v * w + u;
			const Eigen::Vector3f &r = rays[k];
			if (r.z() <= 0) {
				continue;
			}
			size_t ku = u + 1 < w ? k + 1 : k - 1, kv = v + 1 < h ? k + w : k - w;
			double du = (rays[ku] - r).norm(), dv = (rays[kv] - r).norm();
			angle[k] = (float)std::sqrt(du * dv);
			double rho2 = (std::pow(u - K.cx, 2) + std::pow(v - K.cy, 2)) / corner2;
			double vig = 1 - opt.vignetting * rho2;
			gain[k] = (float)(opt.exposure * std::pow(r.z(), opt.beam_exponent) * vig);
		}
	}
}

// Linear radiance (B, G, R) at pixel k seen along d from o (scene frame):
// Lambert and Blinn-Phong under the light at the lens, inverse-square
// falloff, the pixel's beam and vignetting gain, ambient light.
void Renderer::Impl::shade(const Eigen::Vector3d &o, const Eigen::Vector3d &d, size_t k,
                           Eigen::Vector3f *ret_bgr, double *t_near) const
{
	double t;
	bool hit = t_near && *t_near > 0 ? scene->intersect_near(o, d, *t_near, &t)
	                                 : scene->intersect(o, d, &t);
	if (t_near) {
		*t_near = hit ? t : 0;
	}
	if (!hit) {
		*ret_bgr = Eigen::Vector3f::Zero(); // off the scene: dark
		return;
	}
	Eigen::Vector3d p = o + t * d;
	Eigen::Vector3d n = scene->normal(p.x(), p.y());
	double cosi = std::max(0.0, -n.dot(d));
	double foot = t * angle[k] / std::max(cosi, kMinGrazing);
	Eigen::Vector3f a = scene->albedo(p.x(), p.y(), foot);
	double fall = opt.light_ref_m * opt.light_ref_m / (t * t);
	float diffuse = (float)(gain[k] * fall * cosi);
	// Light and eye coincide: the Blinn-Phong half vector is the view ray.
	float spec = 0;
	if (cosi > spec_cos_min) {
		spec = (float)(gain[k] * fall * opt.specular * std::pow(cosi, opt.shininess));
	}
	float amb = (float)(opt.ambient * opt.exposure);
	*ret_bgr = a * (diffuse + amb) + Eigen::Vector3f::Constant(spec);
}

void Renderer::Impl::render_rows(const Rigid &T, uint64_t seed, cv::Mat &out, int r0, int r1) const
{
	const Eigen::Matrix3d &R = T.R;
	const Eigen::Vector3d &o = T.t;
	const float read2 = (float)(opt.read_noise * opt.read_noise);
	const float shot = (float)opt.shot_noise;
	for (int v = r0; v < r1; v++) {
		cv::Vec3b *row = out.ptr<cv::Vec3b>(v);
		for (int u = 0; u < K.width; u++) {
			size_t k = (size_t)v * K.width + u;
			Eigen::Vector3f bgr = Eigen::Vector3f::Zero();
			if (rays[k].z() > 0) {
				shade(o, R * rays[k].cast<double>(), k, &bgr);
			}
			uint64_t hsh = hash64(seed ^ (k * 0x9e3779b97f4a7c15ULL));
			for (int c = 0; c < 3; c++) {
				float x = bgr[c];
				if (opt.noise) {
					hsh = hash64(hsh + c);
					x += gauss4(hsh) *
					     std::sqrt(read2 + shot * std::max(x, 0.f));
				}
				x = std::clamp(x, 0.f, 1.f);
				row[u][c] = lut[(int)(x * (kLutSize - 1) + 0.5f)];
			}
		}
	}
}

// As render_rows, each pixel the mean of its row's n_sub sub-frame poses
// (poses[j], or poses[v * n_sub + j] when per_row), then gain x (signal +
// noise) with the same noise draws as render_rows.
void Renderer::Impl::render_rows_timed(const std::vector<Rigid> &poses, int n_sub, bool per_row,
                                       float gain, uint64_t seed, cv::Mat &out, int r0,
                                       int r1) const
{
	const float read2 = (float)(opt.read_noise * opt.read_noise);
	const float shot = (float)opt.shot_noise;
	const float inv_n = 1.f / (float)n_sub;
	for (int v = r0; v < r1; v++) {
		cv::Vec3b *row = out.ptr<cv::Vec3b>(v);
		const Rigid *P = poses.data() + (per_row ? (size_t)v * n_sub : 0);
		for (int u = 0; u < K.width; u++) {
			size_t k = (size_t)v * K.width + u;
			Eigen::Vector3f bgr = Eigen::Vector3f::Zero();
			if (rays[k].z() > 0) {
				Eigen::Vector3d r = rays[k].cast<double>();
				double t_near = 0; // the previous sub-frame's hit
				for (int j = 0; j < n_sub; j++) {
					Eigen::Vector3f one;
					shade(P[j].t, P[j].R * r, k, &one, &t_near);
					bgr += one;
				}
				bgr *= inv_n;
			}
			uint64_t hsh = hash64(seed ^ (k * 0x9e3779b97f4a7c15ULL));
			for (int c = 0; c < 3; c++) {
				float x = bgr[c];
				if (opt.noise) {
					hsh = hash64(hsh + c);
					x += gauss4(hsh) *
					     std::sqrt(read2 + shot * std::max(x, 0.f));
				}
				x = std::clamp(gain * x, 0.f, 1.f);
				row[u][c] = lut[(int)(x * (kLutSize - 1) + 0.5f)];
			}
		}
	}
}

double subframe_time(const FrameTiming &ft, int height, int v, int j)
{
	int n = std::max(ft.subframes, 1);
	double row = height > 1 ? (v - 0.5 * (height - 1)) / (height - 1) : 0;
	return row * ft.readout_s + ((j + 0.5) / n - 0.5) * ft.exposure_s;
}

Renderer::Renderer(const Intrinsics &K, const Tissue &scene, const RenderOptions &opt)
    : impl_(new Impl)
{
	if (K.width < kMinSide || K.height < kMinSide || K.width > kMaxSide ||
	    K.height > kMaxSide || !(K.fx > 0) || !(K.fy > 0) || !(opt.gamma > 0) ||
	    !(opt.light_ref_m > 0) || opt.read_noise < 0 || opt.shot_noise < 0) {
		throw std::invalid_argument("renderer options out of range");
	}
	impl_->K = K;
	impl_->scene = &scene;
	impl_->opt = opt;
	impl_->precompute();
}

Renderer::~Renderer() = default;

void Renderer::render(const Rigid &T_scene_camera, uint64_t noise_seed, cv::Mat *out,
                      bool parallel) const
{
	const Impl &s = *impl_;
	out->create(s.K.height, s.K.width, CV_8UC3);
	cv::Mat &img = *out;
	if (!parallel) {
		s.render_rows(T_scene_camera, noise_seed, img, 0, s.K.height);
		return;
	}
	cv::parallel_for_(cv::Range(0, s.K.height), [&](const cv::Range &r) {
		s.render_rows(T_scene_camera, noise_seed, img, r.start, r.end);
	});
}

void Renderer::render_timed(const PoseAt &pose, const FrameTiming &ft, uint64_t noise_seed,
                            cv::Mat *out, bool parallel) const
{
	const Impl &s = *impl_;
	if (!(ft.exposure_s >= 0) || !(ft.readout_s >= 0) || ft.subframes < 1 ||
	    ft.subframes > kMaxTimedSubframes || !(ft.gain > 0) || !std::isfinite(ft.exposure_s) ||
	    !std::isfinite(ft.readout_s) || !std::isfinite(ft.gain)) {
		throw std::invalid_argument("frame timing out of range");
	}
	if (ft.exposure_s == 0 && ft.readout_s == 0 && ft.gain == 1) {
		render(pose(0), noise_seed, out, parallel); // one instant: the plain path
		return;
	}
	int h = s.K.height;
	int n = ft.exposure_s > 0 ? ft.subframes : 1;
	bool per_row = ft.readout_s > 0;
	FrameTiming t = ft;
	t.subframes = n;
	std::vector<Rigid> poses((per_row ? (size_t)h : 1) * n);
	for (int v = 0; v < (per_row ? h : 1); v++) {
		for (int j = 0; j < n; j++) {
			// Without readout every row has the middle row's instants.
			double dt = per_row ? subframe_time(t, h, v, j)
			                    : ((j + 0.5) / n - 0.5) * t.exposure_s;
			poses[(size_t)v * n + j] = pose(dt);
		}
	}
	out->create(h, s.K.width, CV_8UC3);
	cv::Mat &img = *out;
	float gain = (float)ft.gain;
	if (!parallel) {
		s.render_rows_timed(poses, n, per_row, gain, noise_seed, img, 0, h);
		return;
	}
	cv::parallel_for_(cv::Range(0, h), [&](const cv::Range &r) {
		s.render_rows_timed(poses, n, per_row, gain, noise_seed, img, r.start, r.end);
	});
}

Eigen::Vector3d Renderer::ray(int u, int v) const
{
	const Impl &s = *impl_;
	if (u < 0 || v < 0 || u >= s.K.width || v >= s.K.height) {
		return Eigen::Vector3d::Zero();
	}
	return s.rays[(size_t)v * s.K.width + u].cast<double>();
}

const Intrinsics &Renderer::intrinsics() const
{
	return impl_->K;
}

} // namespace sim
} // namespace he

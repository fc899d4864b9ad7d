// render_scene.cc: the procedural tissue scene of the simulator (height field
// and albedo texture) and its ray intersection. See render.hh.
#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "sim/render.hh"

namespace he
{
namespace sim
{

namespace
{

constexpr double kTwoPi = 6.283185307179586;
constexpr int kTextureAlign = 64;        // texture side: a multiple of this (clean mips)
constexpr int kMinMipSide = 16;          // coarsest mip level's side, texels
constexpr double kHitEps = 1e-7;         // intersection accuracy, metres
constexpr double kNewtonSwitch = 1.5e-3; // conservative marching until this close, metres
constexpr double kNewtonTrust = 8;       // Newton steps beyond this x kNewtonSwitch: creep
constexpr int kMaxMarch = 400;           // conservative steps before giving up
// intersect_near starts this far before the neighbouring ray's hit (below
// kNewtonSwitch: straight to Newton).
constexpr double kNearBackoff = 1e-3;
constexpr int kMaxNewton = 12;

// Bumps of the cavity floor: width (sigma, m) and peak slope a / sigma.
constexpr double kBumpSigmaMin = 0.004, kBumpSigmaMax = 0.020;
constexpr double kBumpSlopeMin = -0.35, kBumpSlopeMax = 0.6;
constexpr double kSlopeMargin = 1.25, kSlopeFloor = 0.02;
constexpr double kBumpReach = 5; // sigmas evaluated around a bump
// Micro relief (shading only): wavelengths and amplitudes, metres.
const double kMicroWavelength[] = {0.005, 0.002};
const double kMicroAmplitude[] = {1.5e-4, 5e-5};

// Tissue colours, linear albedo, B G R.
const float kTissue[3] = {0.09f, 0.11f, 0.62f};
const float kVessel[3] = {0.035f, 0.02f, 0.16f};

// Octaves of the mottled albedo: wavelength (m) and weight.
const double kOctaveWavelength[] = {0.024, 0.010, 0.004, 0.0016, 0.0006};
const double kOctaveWeight[] = {0.30, 0.24, 0.22, 0.24, 0.24};
constexpr double kMottleContrast = 0.6;
// Vessels: trees of meandering, tapering, branching polylines, and many
// short capillaries.
constexpr int kVesselTrees = 40;
constexpr int kCapillaries = 2500;
constexpr double kVesselStep = 4e-4;   // polyline segment, metres
constexpr double kVesselWidth0 = 8e-4; // trunk width, metres
constexpr double kVesselWidthMin = 1.2e-4;
constexpr double kVesselTaper = 0.996; // width factor per step
constexpr double kVesselWander = 0.12; // direction change per step, radians (max)
constexpr double kVesselBranch = 0.02; // branching probability per step
constexpr double kCapillaryWidth = 1.5e-4;
constexpr int kCapillarySteps = 24; // up to this many steps long
constexpr double kVesselDarkness = 0.8;

} // namespace

uint64_t hash64(uint64_t x)
{
	x += 0x9e3779b97f4a7c15ULL;
	x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
	x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
	return x ^ (x >> 31);
}

uint64_t Splitmix::next()
{
	state_ += 0x9e3779b97f4a7c15ULL;
	return hash64(state_);
}

double Splitmix::uniform()
{
	return (next() >> 11) * (1.0 / 9007199254740992.0);
}

double Splitmix::uniform(double lo, double hi)
{
	return lo + (hi - lo) * uniform();
}

double Splitmix::normal()
{
	double u1 = 1.0 - uniform(); /* (0, 1] */
	double u2 = uniform();
	return std::sqrt(-2.0 * std::log(u1)) * std::cos(kTwoPi * u2);
}

struct Tissue::Impl {
	TissueOptions opt;
	int n = 0; // grid vertices per side
	double cell = 0, half = 0;
	std::vector<float> h;      // heights, n x n, row = y
	std::vector<float> gx, gy; // gradient at the vertices (for smooth normals)
	double slope_max = 0;      // Lipschitz bound of the bumps (gradient norm)
	double bump_max = 0;       // highest bump value on the grid
	std::vector<cv::Mat> mips; // CV_8UC3 albedo pyramid
	double texel = 0;          // level-0 texel size

	void make_heights(Splitmix &rng);
	void make_texture(Splitmix &rng);
	void rebuild();
	void mottle(Splitmix &rng, cv::Mat &m) const;
	void vessels(Splitmix &rng, cv::Mat &mask) const;
	bool height_grad(double x, double y, double *z, double *dzdx, double *dzdy) const;
	bool newton(const Eigen::Vector3d &o, const Eigen::Vector3d &d, double t,
	            double *ret_t) const;
	Eigen::Vector3f sample(int level, double x, double y) const;
};

// Gaussian bumps sampled on the grid (the bowl is analytic, see
// height_grad); normals get the bumps' gradient plus a micro relief that
// only shades (bump mapping: wet, slightly rough tissue breaks the specular
// highlight up) and does not move the geometry.
void Tissue::Impl::make_heights(Splitmix &rng)
{
	struct Bump {
		double x, y, s, a;
	};
	std::vector<Bump> bumps(opt.bumps);
	for (Bump &b : bumps) {
		b.x = rng.uniform(-half, half);
		b.y = rng.uniform(-half, half);
		b.s = rng.uniform(kBumpSigmaMin, kBumpSigmaMax);
		b.a = rng.uniform(kBumpSlopeMin, kBumpSlopeMax) * b.s; // slopes stay moderate
	}
	h.assign((size_t)n * n, 0.f);
	for (const Bump &b : bumps) {
		// Beyond kBumpReach sigma a bump adds less than 4e-6 of its height.
		int j0 = std::max(0, (int)std::floor((b.x - kBumpReach * b.s + half) / cell));
		int j1 = std::min(n - 1, (int)std::ceil((b.x + kBumpReach * b.s + half) / cell));
		int i0 = std::max(0, (int)std::floor((b.y - kBumpReach * b.s + half) / cell));
		int i1 = std::min(n - 1, (int)std::ceil((b.y + kBumpReach * b.s + half) / cell));
		for (int i = i0; i <= i1; i++) {
			double dy = -half + i * cell - b.y;
			for (int j = j0; j <= j1; j++) {
				double dx = -half + j * cell - b.x;
				h[(size_t)i * n + j] +=
				    (float)(b.a * std::exp(-(dx * dx + dy * dy) / (2 * b.s * b.s)));
			}
		}
	}
	bump_max = *std::max_element(h.begin(), h.end());
	cv::Mat micro = cv::Mat::zeros(n, n, CV_32F);
	for (size_t o = 0; o < sizeof(kMicroWavelength) / sizeof(kMicroWavelength[0]); o++) {
		int g = std::max(4, (int)std::lround(opt.extent_m / kMicroWavelength[o]) + 3);
		cv::Mat grid(g, g, CV_32F), up;
		for (int i = 0; i < g; i++) {
			for (int j = 0; j < g; j++) {
				grid.at<float>(i, j) = (float)rng.uniform(-1, 1);
			}
		}
		cv::resize(grid, up, cv::Size(n, n), 0, 0, cv::INTER_CUBIC);
		micro += up * kMicroAmplitude[o];
	}
	gx.assign(h.size(), 0.f);
	gy.assign(h.size(), 0.f);
	for (int i = 0; i < n; i++) {
		int i0 = std::max(i - 1, 0), i1 = std::min(i + 1, n - 1);
		for (int j = 0; j < n; j++) {
			int j0 = std::max(j - 1, 0), j1 = std::min(j + 1, n - 1);
			size_t k = (size_t)i * n + j;
			double bx =
			    (h[(size_t)i * n + j1] - h[(size_t)i * n + j0]) / ((j1 - j0) * cell);
			double by =
			    (h[(size_t)i1 * n + j] - h[(size_t)i0 * n + j]) / ((i1 - i0) * cell);
			slope_max = std::max(slope_max, std::hypot(bx, by));
			double mx =
			    (micro.at<float>(i, j1) - micro.at<float>(i, j0)) / ((j1 - j0) * cell);
			double my =
			    (micro.at<float>(i1, j) - micro.at<float>(i0, j)) / ((i1 - i0) * cell);
			gx[k] = (float)(bx + (opt.relief ? mx : 0));
			gy[k] = (float)(by + (opt.relief ? my : 0));
		}
	}
	// Within a cell the bilinear surface can be a little steeper than the
	// vertex estimate: a margin keeps the marching conservative.
	slope_max = slope_max * kSlopeMargin + kSlopeFloor;
}

// Multi-octave value noise in [-1, 1]-ish, texture size.
void Tissue::Impl::mottle(Splitmix &rng, cv::Mat &m) const
{
	int side = mips[0].cols;
	m = cv::Mat::zeros(side, side, CV_32F);
	for (size_t o = 0; o < sizeof(kOctaveWeight) / sizeof(kOctaveWeight[0]); o++) {
		int g = std::max(4, (int)std::lround(opt.extent_m / kOctaveWavelength[o]) + 3);
		cv::Mat grid(g, g, CV_32F);
		for (int i = 0; i < g; i++) {
			for (int j = 0; j < g; j++) {
				grid.at<float>(i, j) = (float)rng.uniform(-1, 1);
			}
		}
		cv::Mat up;
		cv::resize(grid, up, cv::Size(side, side), 0, 0, cv::INTER_CUBIC);
		m += up * kOctaveWeight[o];
	}
}

// One vessel branch: a meandering, tapering polyline from (x, y) drawn
// into mask, pushing side branches onto todo.
struct Branch {
	double x, y, dir, width, curl;
};

// Branching vessel trees and capillaries as a darkness mask, texture size.
void Tissue::Impl::vessels(Splitmix &rng, cv::Mat &mask) const
{
	int side = mips[0].cols;
	mask = cv::Mat::zeros(side, side, CV_8U);
	auto to_px = [&](double x, double y) {
		return cv::Point((int)std::lround(((x + half) / texel - 0.5) * 16),
		                 (int)std::lround(((y + half) / texel - 0.5) * 16));
	};
	auto draw = [&](Branch b, int steps, std::vector<Branch> *todo) {
		for (int k = 0; k < steps && b.width > kVesselWidthMin && std::fabs(b.x) < half &&
		                std::fabs(b.y) < half;
		     k++) {
			double nx = b.x + kVesselStep * std::cos(b.dir);
			double ny = b.y + kVesselStep * std::sin(b.dir);
			int thick = std::max(1, (int)std::lround(b.width / texel));
			cv::line(mask, to_px(b.x, b.y), to_px(nx, ny), cv::Scalar(255), thick,
			         cv::LINE_AA, 4);
			b.x = nx;
			b.y = ny;
			b.dir += b.curl + rng.uniform(-kVesselWander, kVesselWander);
			b.width *= kVesselTaper;
			if (todo && rng.uniform() < kVesselBranch) {
				double turn =
				    (rng.uniform() < 0.5 ? -1 : 1) * rng.uniform(0.4, 1.1);
				todo->push_back({b.x, b.y, b.dir + turn, b.width * 0.7,
				                 rng.uniform(-0.02, 0.02)});
				b.width *= 0.9;
			}
		}
	};
	const int max_steps = (int)(2 * opt.extent_m / kVesselStep);
	for (int tree = 0; tree < kVesselTrees; tree++) {
		std::vector<Branch> todo;
		todo.push_back({rng.uniform(-half, half), rng.uniform(-half, half),
		                rng.uniform(0, kTwoPi), kVesselWidth0 * rng.uniform(0.5, 1.0),
		                rng.uniform(-0.02, 0.02)});
		for (int budget = 400; !todo.empty() && budget > 0; budget--) {
			Branch b = todo.back();
			todo.pop_back();
			draw(b, max_steps, &todo);
		}
	}
	for (int k = 0; k < kCapillaries; k++) {
		Branch b = {rng.uniform(-half, half), rng.uniform(-half, half),
		            rng.uniform(0, kTwoPi), kCapillaryWidth * rng.uniform(1.0, 1.6),
		            rng.uniform(-0.1, 0.1)};
		draw(b, 3 + (int)(rng.uniform() * kCapillarySteps), nullptr);
	}
	cv::GaussianBlur(mask, mask, cv::Size(0, 0), 0.8);
}

void Tissue::Impl::make_texture(Splitmix &rng)
{
	int side = (int)std::ceil(opt.extent_m / opt.texel_m / kTextureAlign) * kTextureAlign;
	texel = opt.extent_m / side;
	mips.assign(1, cv::Mat(side, side, CV_8UC3));
	cv::Mat &t = mips[0];
	if (!opt.texture) {
		t.setTo(cv::Scalar(kTissue[0] * 255, kTissue[1] * 255, kTissue[2] * 255));
		rebuild();
		return;
	}
	cv::Mat m, redness, mask;
	mottle(rng, m);
	mottle(rng, redness);
	vessels(rng, mask);
	for (int i = 0; i < side; i++) {
		const float *mr = m.ptr<float>(i), *rr = redness.ptr<float>(i);
		const uint8_t *vr = mask.ptr<uint8_t>(i);
		cv::Vec3b *out = t.ptr<cv::Vec3b>(i);
		for (int j = 0; j < side; j++) {
			double lum = 1 + kMottleContrast * mr[j];
			double red = 1 + 0.25 * rr[j];
			double v = kVesselDarkness * vr[j] / 255.0;
			for (int c = 0; c < 3; c++) {
				double a = kTissue[c] * lum * (c == 2 ? red : 1.0 / red);
				a = a * (1 - v) + kVessel[c] * v;
				out[j][c] = cv::saturate_cast<uint8_t>(a * 255);
			}
		}
	}
	rebuild();
}

// Gaussian pyramid of the level-0 texture.
void Tissue::Impl::rebuild()
{
	mips.resize(1);
	while (mips.back().cols / 2 >= kMinMipSide) {
		cv::Mat next;
		cv::pyrDown(mips.back(), next);
		mips.push_back(next);
	}
}

Tissue::Tissue(const TissueOptions &opt) : impl_(new Impl)
{
	if (!(opt.extent_m > 0.01 && opt.extent_m < 10) || !(opt.bowl_radius_m > 0) ||
	    !(opt.height_cell_m > 1e-5 && opt.height_cell_m < opt.extent_m / 8) ||
	    !(opt.texel_m > 1e-5 && opt.extent_m / opt.texel_m < 16384) || opt.bumps < 0) {
		throw std::invalid_argument("scene options out of range");
	}
	Impl &s = *impl_;
	s.opt = opt;
	s.n = (int)std::lround(opt.extent_m / opt.height_cell_m) + 1;
	s.cell = opt.extent_m / (s.n - 1);
	s.half = opt.extent_m / 2;
	Splitmix rng(hash64(opt.seed ^ 0x5ce4e5ce4e5ULL));
	s.make_heights(rng);
	s.make_texture(rng);
}

Tissue::~Tissue() = default;

// Height z = bowl + bumps at (x, y) and its gradient (exact for the
// bilinear bumps within a cell); false outside the scene.
bool Tissue::Impl::height_grad(double x, double y, double *z, double *dzdx, double *dzdy) const
{
	double u = (x + half) / cell, v = (y + half) / cell;
	if (!(u >= 0 && v >= 0 && u < n - 1 && v < n - 1)) {
		return false;
	}
	int j = (int)u, i = (int)v;
	double fu = u - j, fv = v - i;
	const float *r0 = &h[(size_t)i * n + j], *r1 = r0 + n;
	double a = r0[0], b = r0[1], c = r1[0], d = r1[1];
	double k = 1 / (2 * opt.bowl_radius_m);
	*z =
	    (1 - fv) * ((1 - fu) * a + fu * b) + fv * ((1 - fu) * c + fu * d) + k * (x * x + y * y);
	if (dzdx) {
		*dzdx = ((1 - fv) * (b - a) + fv * (d - c)) / cell + 2 * k * x;
		*dzdy = ((1 - fu) * (c - a) + fu * (d - b)) / cell + 2 * k * y;
	}
	return true;
}

bool Tissue::height(double x, double y, double *ret_z) const
{
	double z;
	if (!impl_->height_grad(x, y, &z, nullptr, nullptr)) {
		return false;
	}
	*ret_z = z;
	return true;
}

Eigen::Vector3d Tissue::normal(double x, double y) const
{
	const Impl &s = *impl_;
	double u = std::clamp((x + s.half) / s.cell, 0.0, s.n - 1.000001);
	double v = std::clamp((y + s.half) / s.cell, 0.0, s.n - 1.000001);
	int j = (int)u, i = (int)v;
	double fu = u - j, fv = v - i;
	size_t k = (size_t)i * s.n + j;
	auto lerp2 = [&](const std::vector<float> &g) {
		return (1 - fv) * ((1 - fu) * g[k] + fu * g[k + 1]) +
		       fv * ((1 - fu) * g[k + s.n] + fu * g[k + s.n + 1]);
	};
	double inv_r = 1 / s.opt.bowl_radius_m; // bowl gradient: (x, y) / R
	return Eigen::Vector3d(-lerp2(s.gx) - inv_r * x, -lerp2(s.gy) - inv_r * y, 1).normalized();
}

// Marching that never crosses the surface, then Newton. Along the ray,
// f(t) = o_z + t d_z - h(o_xy + t d_xy) = q(t) - b(t), where q (ray minus
// bowl) is a concave quadratic with q'' = -2c, c = |d_xy|^2 / 2R, and the
// bumps b have slope at most L, so f(t + s) >= f(t) + (q'(t) - L |d_xy|) s
// - c s^2: stepping to that bound's root is safe and nearly exact where the
// bumps are flat. Newton (guarded by a bracket) finishes.
bool Tissue::intersect(const Eigen::Vector3d &o, const Eigen::Vector3d &d, double *ret_t) const
{
	const Impl &s = *impl_;
	const double inv_r = 1 / s.opt.bowl_radius_m;
	double sxy = std::hypot(d.x(), d.y());
	double c = sxy * sxy * inv_r / 2;
	double z, t = 0;
	// Start where the ray meets the shell bowl + bump_max, which the surface
	// never exceeds (the same bound with slope 0).
	double g0 = o.z() - (o.x() * o.x() + o.y() * o.y()) * inv_r / 2 - s.bump_max;
	if (g0 > 0) {
		double dq = d.z() - (o.x() * d.x() + o.y() * d.y()) * inv_r;
		double den = -dq + std::sqrt(dq * dq + 4 * c * g0);
		if (!(den > 0)) {
			return false;
		}
		t = 2 * g0 / den;
	} else if (!s.height_grad(o.x(), o.y(), &z, nullptr, nullptr) || o.z() < z) {
		return false; // the eye is below the surface (or off the scene)
	}
	for (int it = 0;; it++) {
		double x = o.x() + t * d.x(), y = o.y() + t * d.y();
		if (!s.height_grad(x, y, &z, nullptr, nullptr) || it >= kMaxMarch) {
			return false;
		}
		double f = o.z() + t * d.z() - z;
		if (f < kNewtonSwitch) {
			break;
		}
		double dq = d.z() - (x * d.x() + y * d.y()) * inv_r;
		double b = s.slope_max * sxy - dq; // minus the bound's slope
		double den = b + std::sqrt(b * b + 4 * c * f);
		if (!(den > 0)) {
			return false; // the bound never reaches the surface
		}
		t += 2 * f / den;
	}
	return s.newton(o, d, t, ret_t);
}

bool Tissue::intersect_near(const Eigen::Vector3d &o, const Eigen::Vector3d &d, double t_guess,
                            double *ret_t) const
{
	const Impl &s = *impl_;
	double t = t_guess - kNearBackoff, z;
	if (t > 0 && s.height_grad(o.x() + t * d.x(), o.y() + t * d.y(), &z, nullptr, nullptr)) {
		double f = o.z() + t * d.z() - z;
		if (f > 0 && f < kNewtonSwitch && s.newton(o, d, t, ret_t)) {
			return true;
		}
	}
	return intersect(o, d, ret_t);
}

// Newton on f from t (f(t) >= 0 small), keeping the last point known to be
// outside so that an overshoot is bisected back.
bool Tissue::Impl::newton(const Eigen::Vector3d &o, const Eigen::Vector3d &d, double t,
                          double *ret_t) const
{
	double t_out = t, z, gx, gy;
	for (int k = 0; k < kMaxNewton; k++) {
		if (!height_grad(o.x() + t * d.x(), o.y() + t * d.y(), &z, &gx, &gy)) {
			return false;
		}
		double f = o.z() + t * d.z() - z;
		if (std::fabs(f) < kHitEps) {
			break;
		}
		if (f > 0) {
			t_out = t;
		}
		double fp = d.z() - gx * d.x() - gy * d.y();
		double next = t - f / fp;
		if (!(fp < 0) || next - t > kNewtonTrust * kNewtonSwitch) {
			next = t + std::fabs(f); // grazing: creep on
		}
		if (next < t_out) {
			next = 0.5 * (t_out + t); // overshot backwards: bisect
		}
		t = next;
	}
	*ret_t = t;
	return true;
}

Eigen::Vector3f Tissue::Impl::sample(int level, double x, double y) const
{
	const cv::Mat &m = mips[level];
	// pyrDown centres texel i of a level on texel 2i of the level below, so
	// a level-l coordinate is the level-0 one over 2^l (not the texel edges').
	double down = (double)m.cols / mips[0].cols;
	double u = ((x + half) / texel - 0.5) * down, v = ((y + half) / texel - 0.5) * down;
	u = std::clamp(u, 0.0, m.cols - 1.000001);
	v = std::clamp(v, 0.0, m.rows - 1.000001);
	int j = (int)u, i = (int)v;
	float fu = (float)(u - j), fv = (float)(v - i);
	const cv::Vec3b *r0 = m.ptr<cv::Vec3b>(i) + j;
	const cv::Vec3b *r1 = m.ptr<cv::Vec3b>(std::min(i + 1, m.rows - 1)) + j;
	int dj = j + 1 < m.cols ? 1 : 0;
	Eigen::Vector3f out;
	for (int c = 0; c < 3; c++) {
		float top = (1 - fu) * r0[0][c] + fu * r0[dj][c];
		float bot = (1 - fu) * r1[0][c] + fu * r1[dj][c];
		out[c] = ((1 - fv) * top + fv * bot) * (1.f / 255.f);
	}
	return out;
}

Eigen::Vector3f Tissue::albedo(double x, double y, double footprint_m) const
{
	const Impl &s = *impl_;
	double lv = std::log2(std::max(footprint_m / s.texel, 1.0));
	lv = std::min(lv, (double)s.mips.size() - 1);
	int l0 = (int)lv;
	float f = (float)(lv - l0);
	Eigen::Vector3f a = s.sample(l0, x, y);
	if (f > 0 && l0 + 1 < (int)s.mips.size()) {
		a = (1 - f) * a + f * s.sample(l0 + 1, x, y);
	}
	return a;
}

cv::Mat &Tissue::texture()
{
	return impl_->mips[0];
}

void Tissue::rebuild_mips()
{
	impl_->rebuild();
}

const TissueOptions &Tissue::options() const
{
	return impl_->opt;
}

} // namespace sim
} // namespace he

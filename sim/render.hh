// render.hh: the session simulator's renderer (internal C++ API of the sim
// library, prefix-free inside namespace he::sim).
//
// A procedurally generated, tissue-like scene is ray-cast per pixel through
// an endoscope-like camera:
//  - Tissue: a height field z = h(x, y) in the tissue frame (metres): an
//    analytic shallow bowl (the camera looks into a cavity, down -z) plus
//    Gaussian bumps sampled on a grid and interpolated bilinearly, and a
//    shading-only micro relief in the normals; an albedo texture over
//    the same (x, y) plane, mottled multi-octave noise with dark branching
//    vessels, with a mip pyramid for trilinear lookup. Everything is a
//    function of the seed.
//  - Camera: OpenCV's pinhole + distortion model (k1 k2 p1 p2 k3), strong
//    barrel distortion, wide field of view; (0, 0) is the centre of the first
//    pixel, as in OpenCV.
//  - Light at the lens: inverse-square falloff, a cos^m beam, Lambertian plus
//    Blinn-Phong specular (highlights move with the camera), vignetting,
//    Poisson-Gaussian sensor noise, gamma, 8-bit BGR output.
//
// Conventions: T_scene_camera maps camera coordinates (x right, y down,
// z forward) into the tissue frame (the "scene" of the renderer). Functions that can fail return
// bool (false leaves ret_* untouched); constructors validate their options and throw
// std::invalid_argument on bad ones (the session layer catches).
#ifndef HE_SIM_RENDER_HH
#define HE_SIM_RENDER_HH

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <functional>
#include <memory>
#include <opencv2/core.hpp>
#include <vector>

#include "methods.hh"

namespace he
{
namespace sim
{

// OpenCV camera model with five distortion coefficients (k1 k2 p1 p2 k3).
struct Intrinsics {
	int width = 640, height = 480;
	double fx = 0, fy = 0, cx = 0, cy = 0;
	double dist[5] = {0, 0, 0, 0, 0};
};

// The field of view is given by corner_tan, the tangent of the angle off the
// axis at which a point half the image diagonal from the principal point
// looks: the default 1.428 is about 110 degrees diagonal (55.0 off the
// axis); --fov sets it as corner_tan_of_fov(degrees), 30 to 120.
constexpr double kDefaultCornerTan = 1.428, kMinFovDeg = 30, kMaxFovDeg = 120;
inline double corner_tan_of_fov(double fov_deg)
{
	return std::tan(0.5 * fov_deg * M_PI / 180);
}
inline double fov_of_corner_tan(double corner_tan)
{
	return 2 * std::atan(corner_tan) * 180 / M_PI;
}

// The simulator's endoscope camera for a w x h image: the field of view of
// corner_tan, strong barrel distortion (monotonic over the whole image up to
// 120 degrees). Throws std::invalid_argument for sizes outside [16, 8192] or
// a field of view outside [kMinFovDeg, kMaxFovDeg].
Intrinsics endoscope_intrinsics(int width, int height, double corner_tan = kDefaultCornerTan);

// Projects a camera-frame point (z > 0) to pixels with OpenCV's model.
// false (ret untouched) if z <= 0.
bool project(const Intrinsics &K, const Eigen::Vector3d &p_cam, Eigen::Vector2d *ret_px);

// Inverts the distortion: the normalised undistorted coordinates (x/z, y/z)
// of the ray through pixel px, by Gauss-Newton to 1e-13. false if it does not
// converge (outside the model's monotonic range).
bool unproject(const Intrinsics &K, const Eigen::Vector2d &px, Eigen::Vector2d *ret_xn);

// Options of the scene generator.
struct TissueOptions {
	uint64_t seed = 1;
	bool texture = true;         // false: flat albedo (no texture to track)
	double extent_m = 0.30;      // side of the square scene, centred at (0, 0)
	double bowl_radius_m = 0.15; // curvature radius of the cavity floor
	int bumps = 60;              // Gaussian bumps on the floor
	bool relief = true;          // micro relief in the normals (shading only)
	double height_cell_m = 5e-4; // height-field grid spacing
	double texel_m = 1.25e-4;    // albedo texel size at mip level 0
};

// The generated scene. Immutable after construction, shared by render threads.
class Tissue
{
      public:
	explicit Tissue(const TissueOptions &opt);
	~Tissue();
	Tissue(const Tissue &) = delete;
	Tissue &operator=(const Tissue &) = delete;

	// Height of the surface at (x, y), bilinear in the grid; false outside.
	bool height(double x, double y, double *ret_z) const;
	// Unit surface normal at (x, y) (pointing up, towards the camera side).
	Eigen::Vector3d normal(double x, double y) const;
	// First intersection of the ray o + t d (t > 0, |d| = 1) with the surface
	// to within 1e-7 m; false if it leaves the scene without a hit.
	bool intersect(const Eigen::Vector3d &o, const Eigen::Vector3d &d, double *ret_t) const;
	// The same from a nearby ray's hit t_guess (a sub-frame of motion blur):
	// Newton from 1 mm before it, the full search when that point is not in
	// front of the surface. A closer surface in between (an occluding bump
	// within the blur) is not looked for.
	bool intersect_near(const Eigen::Vector3d &o, const Eigen::Vector3d &d, double t_guess,
	                    double *ret_t) const;
	// Linear albedo (B, G, R in [0, 1]) at (x, y) for a footprint of
	// footprint_m metres (selects the mip level).
	Eigen::Vector3f albedo(double x, double y, double footprint_m) const;

	// The albedo texture (mip level 0, CV_8UC3, BGR, row = y, column = x, the
	// texel (i, j) centred at (-extent/2 + (j + 0.5) texel, same for i)).
	// Tests paint marks into it; rebuild_mips() must follow.
	cv::Mat &texture();
	void rebuild_mips();
	const TissueOptions &options() const;

      private:
	struct Impl;
	std::unique_ptr<Impl> impl_;
};

// Light, optics and sensor. Defaults describe a typical endoscope.
struct RenderOptions {
	double light_ref_m = 0.05;  // distance at which irradiance is 1 (inverse-square)
	double exposure = 0.70;     // linear output of a white Lambertian patch, normal
	                            // incidence, at light_ref_m on the axis
	double beam_exponent = 2.0; // light beam cos^m(angle off axis)
	double vignetting = 0.35;   // 1 - vignetting at the image corner (cos^4-like)
	double specular = 2.5;      // Blinn-Phong specular weight (white)
	double shininess = 250;     // Blinn-Phong exponent
	double ambient = 0.02;      // scattered light, fraction of exposure
	double read_noise = 0.004;  // sensor read noise, linear units (1 = white)
	double shot_noise = 0.0008; // variance per unit linear signal (Poisson part)
	double gamma = 2.2;         // output encoding
	bool noise = true;          // false: noiseless (tests)
};

// How one frame integrates the motion (motion blur, rolling shutter) and the
// sensor's gain. Times are relative to the frame's instant tau, which is the
// centre of the exposure of the middle row ((height - 1) / 2).
struct FrameTiming {
	double exposure_s = 0; // shutter open time of each row; 0: instantaneous
	int subframes = 1;     // instants averaged over the exposure, >= 1
	double readout_s = 0;  // rolling shutter: row v is exposed
	                       //   (v - (h - 1) / 2) / (h - 1) x readout_s after tau
	double gain = 1;       // sensor gain: scales the linear signal and its noise
};

// The instant (relative to tau) of sub-frame j of row v: the centres of n
// equal slices of the row's exposure.
double subframe_time(const FrameTiming &ft, int height, int v, int j);

// The camera pose (T_scene_camera) at an instant relative to tau.
using PoseAt = std::function<Rigid(double dt)>;

// Per-image precomputation (ray directions, pixel footprints, vignetting) for
// one camera; renders frames of a scene. Thread-safe: render() is const.
class Renderer
{
      public:
	Renderer(const Intrinsics &K, const Tissue &scene, const RenderOptions &opt);
	~Renderer();
	Renderer(const Renderer &) = delete;
	Renderer &operator=(const Renderer &) = delete;

	// Renders the view from T_scene_camera into out (CV_8UC3, BGR, the
	// camera's size). noise_seed makes the sensor noise of this frame
	// (deterministic whatever the thread split). parallel: split the rows
	// over cv::parallel_for_ (else this thread only).
	void render(const Rigid &T_scene_camera, uint64_t noise_seed, cv::Mat *out,
	            bool parallel) const;

	// Renders a frame that integrates the motion: each pixel's linear
	// radiance is the mean over timing.subframes instants of its row's
	// exposure (a box filter in time: motion blur), each row at its own
	// instant (rolling shutter), then gain x (signal + sensor noise). With
	// exposure 0, readout 0, one sub-frame and gain 1 the bytes are those of
	// render(pose(0)). Throws std::invalid_argument on bad timing.
	void render_timed(const PoseAt &pose, const FrameTiming &timing, uint64_t noise_seed,
	                  cv::Mat *out, bool parallel) const;

	// The unit ray direction (camera frame) of pixel (u, v), as used.
	Eigen::Vector3d ray(int u, int v) const;
	const Intrinsics &intrinsics() const;

      private:
	struct Impl;
	std::unique_ptr<Impl> impl_;
};

// A deterministic 64-bit hash (splitmix64 finaliser), the simulator's
// source of reproducible randomness that needs no state.
uint64_t hash64(uint64_t x);

// A small deterministic generator (splitmix64): the same numbers on every
// platform and library, unlike the std:: distributions.
class Splitmix
{
      public:
	explicit Splitmix(uint64_t seed) : state_(seed)
	{
	}
	uint64_t next();
	double uniform();                     // [0, 1)
	double uniform(double lo, double hi); // [lo, hi)
	double normal();                      // standard normal (Box-Muller)

      private:
	uint64_t state_;
};

} // namespace sim
} // namespace he

#endif

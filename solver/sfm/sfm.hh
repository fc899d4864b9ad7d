// sfm.hh: structure-from-motion internals (C++ API of solver/sfm/, behind
// the he_sfm_* part of handeye.h; used directly by tests/test_sfm.cc).
//
// Pipeline (the paper's Sect. 3, with a two-view start instead of the
// paraperspective factorization):
//   Tracker      Shi-Tomasi corners tracked by pyramidal KLT on locally
//                normalised images (brightness and contrast divided out over
//                a Gaussian window), forward-backward check, saturated
//                (specular) pixels masked, re-detection as tracks die.
//   two_view     a keyframe pair with enough parallax, essential matrix.
//   Recon        incremental: resection of each new frame initialised from
//                its neighbour (PnP-RANSAC as fallback), triangulation of
//                new tracks, windowed and global bundle adjustment (Ceres,
//                Huber loss); intrinsics estimated when no camera.yaml.
//
// Conventions: a camera is world->camera, X_c = R(aa) X_w + t (angle-axis
// aa, the layout Ceres' rotation helpers use). Pixels: OpenCV's, (0,0) is
// the centre of the first pixel. "Normalised" points are undistorted image
// coordinates on the z = 1 plane.
#ifndef HE_SFM_HH
#define HE_SFM_HH

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <string>
#include <vector>

#include "handeye.h"

namespace he
{
namespace sfm
{

// ------------------------------------------------------------ intrinsics

// The camera model the reconstruction uses: either known (camera.yaml, any
// OpenCV distortion, undistorted with cv::undistortPoints) or estimated
// (one focal length, principal point at the image centre, radial k1 k2).
struct Intrinsics {
	bool known = false;
	he_camera cam{};       // known: as read; estimated: f, centre, k1 k2
	double f = 0;          // estimated model: focal length, pixels
	double k1 = 0, k2 = 0; // estimated model: radial distortion
	double cx = 0, cy = 0; // estimated model: image centre

	// Pixels -> normalised, undistorted coordinates (in place size).
	void normalize(const std::vector<cv::Point2f> &px, std::vector<cv::Point2d> &out) const;
	// Typical focal length in pixels (scales thresholds from px to normalised).
	double focal() const;
};

// Builds the estimated model for an image size and focal length.
Intrinsics intrinsics_estimated(int width, int height, double f);

// Builds the known model from a camera.
Intrinsics intrinsics_known(const he_camera &cam);

// ------------------------------------------------------------ tracking

// One feature track: consecutive observations from frame `first` on.
struct Track {
	int first = 0;
	std::vector<cv::Point2f> px; // px[k] observed in frame first + k
	int last() const
	{
		return first + (int)px.size() - 1;
	}
	bool in(int frame) const
	{
		return frame >= first && frame <= last();
	}
};

// Tracks and, per frame, which tracks it observes.
struct TrackSet {
	std::vector<Track> tracks;
	std::vector<std::vector<int>> frame_tracks; // frame -> track ids
	std::vector<double> stamps;                 // frame -> timestamp
	int width = 0, height = 0;
	int corners_rejected_weak = 0; // corners refused as below the noise floor
	double noise_sigma = 0;        // estimated sensor noise of frame 0, grey levels
	long lost_klt = 0, lost_fb = 0, lost_border = 0, lost_saturated = 0; // why tracks ended
	std::vector<double> sharpness; // frame -> variance of the Laplacian (grey levels^2)
	// track -> an earlier track of the same surface feature, re-found by its
	// ORB descriptor after KLT lost it (fast motion, blur, a short occlusion);
	// -1: none. Disjoint in time from it; the reconstruction gives both one
	// point (relinked: how many links were made).
	std::vector<int> link;
	long relinked = 0;
};

// The earliest track of tr's chain of links that has a point in
// track_point (-1: none has); bounded by the chain's length.
int linked_point(const TrackSet &ts, const std::vector<int> &track_point, int tr);

// Motion blur from the session's own sharpness statistics: a frame is blurred
// if its log sharpness lies more than BLUR_MAD_SIGMAS robust sigmas (MAD)
// below the median log sharpness of all frames (the session's own spread,
// not an absolute level: texture and exposure set the scale). Fills *ret_thr
// with the sharpness below which a frame counts (0 for fewer than 3 frames).
std::vector<char> blurred_frames(const TrackSet &ts, double *ret_thr, double *ret_median);

// The frames [a, b) of ts renumbered from 0, every track clipped to them (a
// track with no observation left is dropped), as if tracking had started at
// frame a with the features then alive. Counters and the noise estimate are
// ts's. ret_map (may be NULL): each old track id's new id, or -1.
TrackSet track_window(const TrackSet &ts, int a, int b, std::vector<int> *ret_map);

struct TrackerOptions {
	int max_features = 400;
	int min_distance_px = 10;    // between corners
	int win = 21;                // KLT window, pixels
	int levels = 3;              // pyramid levels above the base
	double fb_max_px = 0.7;      // forward-backward disagreement allowed
	double redetect_frac = 0.8;  // re-detect when fewer tracks than this x max
	int saturated_level = 250;   // grey level counted as specular saturation
	int saturated_margin_px = 6; // dilation of the saturation mask
	double blur_sigma = 0;       // Gaussian pre-filter against sensor noise, pixels (0: none)
	double norm_sigma = 8.0;     // local brightness/contrast normalisation scale, pixels
	double noise_floor_margin = 1.25; // corners must beat the best pure-noise corner so
	// Re-finding lost features: a new corner takes up a track KLT lost at most
	// relink_s seconds before (0: never) if their ORB descriptors are each
	// other's best match within relink_max_bits of 256, clearly better than
	// the runner-up, and the corner lies near where the frame-to-frame image
	// motion (a similarity fitted to the surviving tracks) carried the lost one.
	double relink_s = 1.0;
	int relink_max_bits = 64;
	double relink_radius_frac =
	    0.08; // of the image diagonal, plus a tenth of the predicted shift
};

// Incremental KLT tracker: add frames one by one.
class Tracker
{
      public:
	explicit Tracker(const TrackerOptions &o);
	// Tracks the features of the previous frame into img, re-detects.
	void add(const cv::Mat &gray, double t);
	// Drops the frames before frame n (track_window): the live tracks go on.
	void forget_before(int n);
	const TrackSet &set() const
	{
		return ts_;
	}
	TrackSet &set()
	{
		return ts_;
	}

      private:
	void detect(const cv::Mat &raw, const cv::Mat &norm, const cv::Mat &mask);
	void predict(double t, std::vector<cv::Point2f> &ret) const;
	double corner_floor(const cv::Mat &raw);
	void image_motion(const std::vector<cv::Point2f> &a, const std::vector<cv::Point2f> &b);
	void describe(const cv::Mat &raw, const std::vector<int> &ids,
	              const std::vector<cv::Point2f> &px, double angle_deg, cv::Mat &ret_desc,
	              std::vector<int> &ret_ids) const;
	void relink(const cv::Mat &raw, int first_new);
	void compact_lost(const std::vector<char> &keep);
	TrackerOptions o_;
	TrackSet ts_;
	std::vector<cv::Mat> prev_pyr_;
	cv::Mat prev_raw_;
	cv::Ptr<cv::ORB> orb_;  // describes lost and new corners (relink_s > 0)
	std::vector<int> live_; // tracks alive in the previous frame
	double eig_floor_ = -1; // min-eigenvalue floor from the noise model
	// per frame: the image motion from frame 0's pixels (similarity, 3x3),
	// its rotation (degrees) and the epoch of the chain of fits (a new one
	// where the chain broke)
	struct FrameMotion {
		cv::Matx33d m;
		double roll_deg;
		int epoch;
	};
	std::vector<FrameMotion> motion_;
	// tracks KLT lost lately: id, last frame, descriptor (one row each)
	std::vector<int> lost_id_, lost_frame_;
	cv::Mat lost_desc_;
};

// ------------------------------------------------------------ geometry

struct Cam {
	double aa[3] = {0, 0, 0}; // world->camera rotation, angle-axis
	double t[3] = {0, 0, 0};  // world->camera translation
};

Eigen::Matrix3d cam_R(const Cam &c);
Eigen::Vector3d cam_center(const Cam &c);
Cam cam_from_Rt(const Eigen::Matrix3d &R, const Eigen::Vector3d &t);
// Normalised projection of X_w (false if behind the camera).
bool project(const Cam &c, const Eigen::Vector3d &X, Eigen::Vector2d &ret);

// Linear (DLT) triangulation from n >= 2 normalised views, then checks.
bool triangulate(const std::vector<Cam> &cams, const std::vector<Eigen::Vector2d> &obs,
                 Eigen::Vector3d &ret_X);

// Angle in radians between the rays from two camera centres to X.
double ray_angle(const Cam &a, const Cam &b, const Eigen::Vector3d &X);

// Result of two_view.
struct TwoView {
	bool ok = false;
	std::string why;
	Cam b;                          // second camera (first is identity)
	std::vector<int> inliers;       // indices into the input correspondences
	std::vector<Eigen::Vector3d> X; // per inlier, in the first camera's frame
	double median_angle_deg = 0;    // triangulation angle of the inliers
};

// Relative pose of two views from normalised correspondences (essential
// matrix, RANSAC at thresh_n in normalised units), scene points triangulated.
TwoView two_view(const std::vector<Eigen::Vector2d> &a, const std::vector<Eigen::Vector2d> &b,
                 double thresh_n, double min_angle_deg, unsigned seed);

// Result of resection.
struct Resect {
	bool ok = false;
	std::string why;
	Cam cam;
	int inliers = 0;
	bool used_pnp = false; // the neighbour's pose was not a good start
};

// Pose of one camera from 2-D/3-D correspondences (normalised), starting
// at init (the neighbouring frame's pose); PnP-RANSAC when that fails.
Resect resect(const std::vector<Eigen::Vector3d> &X, const std::vector<Eigen::Vector2d> &x,
              const Cam &init, double thresh_n, int min_inliers, unsigned seed);

// ------------------------------------------------------------ bundle adjustment

// One observation of a point in a camera, for bundle_adjust.
struct BAObs {
	int cam, point;
	double n[2];    // normalised (known intrinsics)
	double px[2];   // pixels relative to the image centre (estimated intrinsics)
	int track = -1; // the track it comes from (several tracks may share a point)
};

struct BAProblem {
	std::vector<Cam> *cams = nullptr;
	std::vector<Eigen::Vector3d> *points = nullptr;
	std::vector<BAObs> obs;
	std::vector<char> cam_fixed; // per camera: held constant
	std::vector<char> cam_used;  // per camera: takes part
	Intrinsics *intr = nullptr;
	bool refine_intrinsics = false; // estimated model: f, k1, k2 free
	double huber_px = 1.5;          // robust loss scale, pixels
	int max_iterations = 30;
	int threads = 2;
	int gauge_cam = -1; // its pose is held (fixes the gauge) if >= 0
};

struct BAStats {
	bool ok = false;
	double rms_px = 0; // over the observations after the solve
	int iterations = 0;
};

BAStats bundle_adjust(BAProblem &p);

// Reprojection error in pixels of one observation with the current model.
double reproj_px(const Cam &c, const Eigen::Vector3d &X, const BAObs &o, const Intrinsics &in);

// ------------------------------------------------------------ reconstruction

struct ReconOptions {
	double noise_px = 0.5;         // prior observation noise (KLT), refined from residuals
	double min_init_angle_deg = 3; // parallax of the initial pair
	int min_init_inliers = 40;
	double min_tri_angle_deg = 1.5; // a point is triangulated above this parallax
	int min_resect_inliers = 15;
	int key_step = 3;           // every so many registered frames is a keyframe
	bool merge_revisits = true; // join tracks of a surface point seen again (loop closure)
	int merge_rounds = 8;       // at most so many rounds of merging and adjustment
	int local_window = 8;       // keyframes in the windowed bundle adjustment
	int local_every = 4;        // windowed adjustment every so many new frames
	double global_growth = 1.5; // global adjustment when registered frames grow so
	int threads = 2;
	// threads of the final re-resection of the frames between keyframes (0: as
	// threads; -1: one frame after the other, the reference); the result does
	// not depend on it (test_sfm)
	int reresect_threads = 0;
	unsigned seed = 1;
	bool verbose = false;
	// Re-initialisation (see reconstruct): the chain of registrations counts as
	// broken after chain_gap consecutive frames that cannot be resected; then a
	// new pair is sought after the break and that segment reconstructed too.
	bool reinit = true;
	int chain_gap = 5;
	// Bridging: before a frame is given up, the registered frame it was resected
	// from becomes a keyframe (triangulates its tracks, windowed adjustment),
	// then the frame is resected once more.
	bool bridge = true;
	// Frames not made keyframes (motion-blurred: their corners are displaced
	// along the blur); they are still resected. nullptr: none.
	const std::vector<char> *no_key = nullptr;
};

// A reconstruction of a track set.
struct Recon {
	std::vector<Cam> cams;
	std::vector<char> registered;
	std::vector<std::string> why_not; // per frame: why it was not registered
	std::vector<Eigen::Vector3d> points;
	std::vector<int> track_point; // track -> point index or -1
	Intrinsics intr;
	double rms_px = 0;
	int observations = 0; // in the last bundle adjustment
	int n_registered = 0;
	int init_a = -1, init_b = -1;
	std::string message; // failure or the note on unregistered frames
	// Segments of the registration chain (first, last registered frame), each
	// its own similarity frame; this Recon holds segment `segment` (the one
	// with the most registered frames, ties: the earlier) and why_not of the
	// others' frames says so.
	std::vector<std::pair<int, int>> segments;
	std::vector<int> segment_registered; // per segment: frames registered
	int segment = -1;
	// Every segment's own reconstruction, in time order (parts[segment] is
	// this one's copy); empty for one segment. The tracker joins them
	// (solve_segments), since the images could not.
	std::vector<Recon> parts;
};

// Runs the incremental reconstruction. intr_known == nullptr: estimated.
// Returns false (message set) if no initial pair could be found.
bool reconstruct(const TrackSet &ts, const he_camera *intr_known, const ReconOptions &o,
                 Recon &ret);

// ------------------------------------------------------------ rolling shutter (rshutter.cc)

// Every frame's motion from the registered neighbours in r (each of r.parts,
// or r itself): angular velocity w (camera frame, rad/s), the centre's
// velocity u (camera frame, the segment's units per second) and the segment
// (index into r.parts, 0 for r alone; -1: none registered it). A frame no
// segment registered takes its nearest neighbours' w (time-weighted), zero if
// none is within a quarter second, and u zero.
struct FrameMotion {
	std::vector<Eigen::Vector3d> w, u;
	std::vector<int> part;
};
FrameMotion frame_motion(const TrackSet &ts, const Recon &r);

// Rolling-shutter readout (middle row to middle row of the frame's first and
// last: row y is exposed readout * (y - cy) / height after the middle row),
// estimated by a bundle adjustment of r's segments (an even subset of at most
// 30 frames each) with the cameras turning at w (and moving at u) during the
// readout.
struct Readout {
	bool applied = false;    // significant, plausible and visible: worth correcting
	double readout_s = 0;    // estimated
	double chi2_drop = 0;    // cost drop against the global shutter, in noise units
	double shift_rms_px = 0; // RMS move of the observations the correction makes
	int blocks = 0;          // time blocks of the consistency test (0: too few frames)
	double block_t = 0; // its t statistic (the drop over its cluster-robust standard error)
	double block_t_limit = 0; // and its one-sided limit (99.9 %, blocks - 1 dof)
	int frames = 0, observations = 0;
	std::string why; // the numbers, and why it was not applied
};
Readout estimate_readout(const TrackSet &ts, const Recon &r, const FrameMotion &m, double sigma_px,
                         int threads);

// ts with every observation moved to where a global shutter at the frame's
// middle row would have seen it: by the difference of the point's two
// projections where r's segment of the frame has its point, by the rotation
// alone elsewhere.
TrackSet rs_corrected(const TrackSet &ts, const Recon &r, const FrameMotion &m, double readout_s);

// r's reconstructions (each of r.parts and r's copy of its own, or r) adjusted
// on ts's observations, the registrations kept: an even subset of at most 60
// registered frames a segment by bundle adjustment (one camera held), the
// other frames resected on the adjusted points. After rs_corrected: the same
// segments in the rolling-shutter corrected geometry.
void refit(const TrackSet &ts, Recon &r, double huber_px, int threads);

// Upper alpha quantile of Student's t with df degrees of freedom (alpha in
// (0, 0.5), df >= 1; NaN otherwise).
double student_t_quantile(double alpha, int df);

// The typical frame interval (median of the positive intervals), seconds; 0 if none.
double stamp_interval(const std::vector<double> &t);

// ------------------------------------------------------------ tracker-aided adjustment

// A hand pose's body velocity: d/dt of H^-1 H(t) as [rotation; translation] (rad/s, m/s),
// in the parametrisation hand_bundle perturbs poses with.
typedef Eigen::Matrix<double, 6, 1> Twist;

struct HandBAOptions {
	double hand_sigma_rot_rad = 1e-3; // tracker noise of one hand pose: rotation
	double hand_sigma_pos_m = 1e-4;   // and position (the prior of its error)
	double frame_sigma_s = 1e-3;      // jitter of a frame's timestamp
	bool refine_intrinsics = true;    // estimated model: f, k1, k2 free
	int max_frames = 60;              // frames tied (an even subset of the registered ones)
	int threads = 2;
	int time_blocks =
	    0; // time blocks of the correlated-error estimate, 0: from the tracks (docs/sigma.md)
	double pp_sigma_px = 0; // principal point's standard deviation (estimated intrinsics)
	// rolling shutter: row y is seen readout * (y - cy) / height after the
	// frame's time, the camera moving with the hand meanwhile; the readout is
	// adjusted from 0 with a prior of readout_sigma_s (0: held at 0)
	double readout_sigma_s = 0;
};

struct HandBAResult {
	bool ok = false;
	std::string why;
	Eigen::Isometry3d X = Eigen::Isometry3d::Identity(); // T_marker_camera, metres
	Eigen::Matrix<double, 6, 6> cov_X =
	    Eigen::Matrix<double, 6, 6>::Zero(); // [rotation error vector (rad), t (m)]
	// its parts (docs/sigma.md): clustered by track and frame, by track and
	// time block, and the principal point's term (in cov_X)
	Eigen::Matrix<double, 6, 6> cov_X_frames = Eigen::Matrix<double, 6, 6>::Zero();
	Eigen::Matrix<double, 6, 6> cov_X_blocks = Eigen::Matrix<double, 6, 6>::Zero();
	Eigen::Matrix<double, 6, 6> cov_X_pp = Eigen::Matrix<double, 6, 6>::Zero();
	Eigen::Matrix<double, 6, 6> cov_X_sandwich_blocks = Eigen::Matrix<double, 6, 6>::Zero();
	int time_blocks = 0;
	double scale = 0;               // metres per SfM unit, refitted
	double offset_correction_s = 0; // to add to the time offset
	double readout_s = 0;           // rolling-shutter readout after the adjustment
	double sigma_px = 0;            // observation noise found
	double rms_px = 0;              // of the inlier observations
	double f = 0, k1 = 0, k2 = 0;   // estimated intrinsics after the solve
	int frames = 0, observations = 0, iterations = 0;
};

// Noise of a pose stream (per axis: rotation in rad, position in m) from
// its second differences (each sample against the interpolation of its
// neighbours, median-based); samples farther than max_gap_s apart are not
// compared. Zeros if fewer than a handful of triples exist.
void pose_stream_noise(const he_pose *p, size_t n, double max_gap_s, double &ret_rot_rad,
                       double &ret_pos_m);

// Tracker-aided bundle adjustment: frame i's camera is H_i Exp(e_i) X (hand
// pose at the frame's time where has_hand[i], its error e_i with a Gaussian
// prior of opt's tracker noise, plus a time error tau_i of the frame (prior
// frame_sigma_s) and a common offset correction along twist[i]); X, the e_i and the points (metric,
// tracker frame) are adjusted on r's observations, starting from X0 and scale0 (a hand-eye result
// on r's cameras). Frames without a hand pose are left out.
HandBAResult hand_bundle(const TrackSet &ts, const Recon &r, const std::vector<char> &has_hand,
                         const std::vector<Eigen::Isometry3d> &hand,
                         const std::vector<Twist> &twist, const Eigen::Isometry3d &X0,
                         double scale0, const HandBAOptions &opt);

// ------------------------------------------------------------ segments joined by the tracker

// Eye world -> tracker similarity of one segment: p_tracker = s R p_eye + t.
struct Similarity {
	Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
	Eigen::Vector3d t = Eigen::Vector3d::Zero();
	double s = 1;
};

struct SegmentSolve {
	bool ok = false;                 // res holds he_solve's result on the joined stream
	int rc = 0;                      // he_solve's return code
	std::string err;                 // when !ok
	he_result res{};                 // the result (X, offset, sigma, gate)
	std::vector<int> used;           // segments that took part (indices into segs)
	std::vector<Similarity> S;       // per used segment
	std::vector<he_pose> joined;     // S_k E_i, metres, tracker frame, time order
	std::vector<int> joined_segment; // per joined pose: its segment
	int rounds = 0;                  // similarity refits
};

// Hand-eye over several eye segments, each in its own similarity frame,
// sharing X and the time offset (see segments.cc): segments of fewer than 10
// poses (he_solve's minimum for a stream) do not take part.
SegmentSolve solve_segments(const he_solve_options &o, const std::vector<he_pose> &hand,
                            const std::vector<std::vector<he_pose>> &segs);

// r's segments (r.parts[used[u]]) mapped by S[u] into one reconstruction in the
// tracker frame (metres): the input of hand_bundle over a broken chain. A
// track seen in several segments keeps the point of the longest one.
Recon join_parts(const Recon &r, const std::vector<int> &used, const std::vector<Similarity> &S);

// Jitter of a frame clock from its stamps: the robust spread of the frame
// intervals near the typical one (a drop makes a longer one), / sqrt 2.
double stamp_jitter(const std::vector<double> &t);

} // namespace sfm
} // namespace he

#endif

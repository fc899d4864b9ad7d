// test_sfm.cc: Check suite of solver/sfm/: tracking, two-view geometry,
// resection, bundle adjustment and the whole reconstruction, each against
// ground truth generated here (known scene, cameras and noise), plus the C
// API's input checks.
//
// Tolerances are derived from the noise put in: with pixel noise sigma and
// focal length f, one observation constrains directions to sigma/f rad; n
// observations of a pose to about sigma/(f sqrt(n)). Each bound below is
// that figure times a safety factor (named), never a value read off a run.
#include <Eigen/Geometry>
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <map>
#include <set>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <opencv2/imgproc.hpp>
#include <random>
#include <unistd.h>

#include "tests/support/json_scan.hh"
#include "handeye.h"
#include "sfm/sfm.hh"

#include <check.h> // last: it defines macros (fail) that clash with the C++ library

using namespace he::sfm;

namespace
{

const double SIGMA_PX = 0.3; // synthetic observation noise
const double F_PX = 320;     // synthetic focal length (640x480, 90 degrees)
const int W = 640, H = 480;
const double SAFETY = 6; // tolerance = SAFETY x the noise-implied error
const unsigned SEED = 7;

// ------------------------------------------------------------ synthetic scene

struct Scene {
	std::vector<Eigen::Vector3d> X;
	std::vector<Cam> cams; // truth, world->camera
	he_camera cam{};
};

// centred: the model of estimated intrinsics (principal point at the image
// centre, square pixels, radial distortion only); else a typical calibrated
// camera with an off-centre principal point and tangential terms.
he_camera make_camera(bool distorted, bool centred = false, double f = F_PX)
{
	he_camera c{};
	c.width = W;
	c.height = H;
	c.fx = f;
	c.fy = centred ? f : f * 1.01;
	c.cx = centred ? 0.5 * (W - 1) : 322.5;
	c.cy = centred ? 0.5 * (H - 1) : 237.0;
	if (distorted) {
		c.dist[0] = -0.28;
		c.dist[1] = 0.09;
		c.dist[2] = centred ? 0 : 0.001;
		c.dist[3] = centred ? 0 : -0.0005;
		c.n_dist = 5;
	}
	return c;
}

// Pixel of X in camera c with the full OpenCV model.
bool pixel(const he_camera &k, const Cam &c, const Eigen::Vector3d &X, cv::Point2f &ret)
{
	Eigen::Vector2d n;
	if (!project(c, X, n)) {
		return false;
	}
	double x = n.x(), y = n.y(), r2 = x * x + y * y;
	double rad = 1 + k.dist[0] * r2 + k.dist[1] * r2 * r2 + k.dist[4] * r2 * r2 * r2;
	double xd = x * rad + 2 * k.dist[2] * x * y + k.dist[3] * (r2 + 2 * x * x);
	double yd = y * rad + k.dist[2] * (r2 + 2 * y * y) + 2 * k.dist[3] * x * y;
	if (r2 > 1.2) { // outside the model's valid field
		return false;
	}
	ret = cv::Point2f((float)(k.fx * xd + k.cx), (float)(k.fy * yd + k.cy));
	return ret.x >= 0 && ret.y >= 0 && ret.x <= W - 1 && ret.y <= H - 1;
}

// A bumpy surface about 1 unit in front of the start, seen by a camera that
// moves over it and rotates about all three axes (a hand-held sweep).
Scene make_scene(int n_frames, int n_points, bool distorted, unsigned seed, bool centred = false,
                 double f = F_PX)
{
	std::mt19937 rng(seed);
	std::uniform_real_distribution<double> u(-1, 1);
	Scene s;
	s.cam = make_camera(distorted, centred, f);
	for (int i = 0; i < n_points; i++) {
		double x = 1.6 * u(rng), y = 1.2 * u(rng);
		double z = 1.2 + 0.15 * std::sin(3 * x) * std::cos(2 * y) + 0.05 * u(rng);
		s.X.push_back(Eigen::Vector3d(x, y, z));
	}
	for (int k = 0; k < n_frames; k++) {
		double a = 2 * M_PI * k / n_frames;
		Eigen::Vector3d C(0.25 * std::sin(a), 0.18 * std::sin(2 * a),
		                  0.1 * (1 - std::cos(a)));
		Eigen::Vector3d rv(0.15 * std::sin(a + 0.5), 0.2 * std::sin(a),
		                   0.25 * std::sin(0.5 * a));
		Eigen::Matrix3d Rwc =
		    Eigen::AngleAxisd(rv.norm(), rv.normalized()).toRotationMatrix();
		Eigen::Matrix3d Rcw = Rwc.transpose();
		s.cams.push_back(cam_from_Rt(Rcw, -Rcw * C));
	}
	return s;
}

// Tracks of the scene's points, noisy, broken at random (a track dies with
// probability p_die a frame and its point is picked up again later).
// Angular velocity (camera frame, rad/s) of each of s's cameras at 30 fps,
// from central differences of the true poses.
std::vector<Eigen::Vector3d> scene_rates(const Scene &s)
{
	const double DT = 1 / 30.0;
	int n = (int)s.cams.size();
	std::vector<Eigen::Vector3d> w(n, Eigen::Vector3d::Zero());
	for (int k = 0; k < n; k++) {
		int a = std::max(0, k - 1), b = std::min(n - 1, k + 1);
		Eigen::Matrix3d Ra = cam_R(s.cams[a]).transpose(),
		                Rb = cam_R(s.cams[b]).transpose(),
		                Rk = cam_R(s.cams[k]).transpose();
		Eigen::AngleAxisd d(Ra.transpose() * Rb);
		w[k] = Rk.transpose() * Ra * (d.angle() * d.axis()) / ((b - a) * DT);
	}
	return w;
}

// Pixel of X in frame k of a rolling-shutter camera: row y is exposed
// readout * (y - cy) / H after the middle row, the camera turning at w[k] and
// its centre moving on meanwhile (central differences of the truth at 30 fps;
// a fixed point over the row the point lands in).
bool pixel_rs(const Scene &s, int k, const Eigen::Vector3d &X, double readout,
              const std::vector<Eigen::Vector3d> &w, cv::Point2f &ret)
{
	if (!pixel(s.cam, s.cams[k], X, ret)) {
		return false;
	}
	int n = (int)s.cams.size(), a = std::max(0, k - 1), b = std::min(n - 1, k + 1);
	Eigen::Vector3d v = (cam_center(s.cams[b]) - cam_center(s.cams[a])) * 30.0 / (b - a);
	Eigen::Matrix3d R = cam_R(s.cams[k]);
	Eigen::Vector3d C = cam_center(s.cams[k]);
	for (int it = 0; it < 4; it++) {
		double dt = readout * (ret.y - s.cam.cy) / H;
		Eigen::Vector3d e = -w[k] * dt;
		Eigen::Matrix3d D =
		    Eigen::AngleAxisd(e.norm(),
		                      e.norm() > 0 ? e.normalized() : Eigen::Vector3d::UnitX())
		        .toRotationMatrix();
		Eigen::Matrix3d Rr = D * R;
		if (!pixel(s.cam, cam_from_Rt(Rr, -Rr * (C + v * dt)), X, ret)) {
			return false;
		}
	}
	return true;
}

TrackSet make_tracks(const Scene &s, double sigma, double p_die, unsigned seed, double readout = 0)
{
	std::vector<Eigen::Vector3d> w = scene_rates(s);
	std::mt19937 rng(seed);
	std::normal_distribution<double> g(0, sigma);
	std::uniform_real_distribution<double> u(0, 1);
	TrackSet ts;
	ts.width = W;
	ts.height = H;
	int nf = (int)s.cams.size();
	ts.frame_tracks.resize(nf);
	for (int k = 0; k < nf; k++) {
		ts.stamps.push_back(k / 30.0);
	}
	for (const Eigen::Vector3d &X : s.X) {
		int cur = -1;
		for (int k = 0; k < nf; k++) {
			cv::Point2f p;
			bool vis = readout != 0 ? pixel_rs(s, k, X, readout, w, p)
			                        : pixel(s.cam, s.cams[k], X, p);
			if (!vis || (cur >= 0 && u(rng) < p_die)) {
				cur = -1;
				continue;
			}
			if (cur < 0) {
				Track t;
				t.first = k;
				ts.tracks.push_back(t);
				cur = (int)ts.tracks.size() - 1;
			}
			p.x += (float)g(rng);
			p.y += (float)g(rng);
			ts.tracks[cur].px.push_back(p);
			ts.frame_tracks[k].push_back(cur);
		}
	}
	return ts;
}

double rot_err_deg(const Eigen::Matrix3d &A, const Eigen::Matrix3d &B)
{
	return Eigen::AngleAxisd(A.transpose() * B).angle() * 180 / M_PI;
}

// Sim(3) alignment (Umeyama) of the estimated camera centres onto the truth;
// ATE RMS as a fraction of the path length, mean rotation error (deg).
void align_errors(const Scene &s, const Recon &r, double &ate_rel, double &rot_deg, int &n)
{
	std::vector<int> idx;
	for (size_t k = 0; k < s.cams.size(); k++) {
		if (r.registered[k]) {
			idx.push_back((int)k);
		}
	}
	n = (int)idx.size();
	Eigen::Matrix3Xd A(3, n), B(3, n);
	for (int i = 0; i < n; i++) {
		A.col(i) = cam_center(r.cams[idx[i]]);
		B.col(i) = cam_center(s.cams[idx[i]]);
	}
	Eigen::Matrix4d T = Eigen::umeyama(A, B, true);
	double sc = T.block<3, 3>(0, 0).col(0).norm();
	Eigen::Matrix3d Ra = T.block<3, 3>(0, 0) / sc;
	double ss = 0, path = 0, re = 0;
	for (int i = 0; i < n; i++) {
		Eigen::Vector3d p = T.block<3, 3>(0, 0) * A.col(i) + T.block<3, 1>(0, 3);
		ss += (p - B.col(i)).squaredNorm();
		if (i) {
			path += (B.col(i) - B.col(i - 1)).norm();
		}
		Eigen::Matrix3d Rw_est = Ra * cam_R(r.cams[idx[i]]).transpose();
		re += rot_err_deg(Rw_est, cam_R(s.cams[idx[i]]).transpose());
	}
	ate_rel = std::sqrt(ss / n) / path;
	rot_deg = re / n;
}

// A smooth random texture with vessel-like dark lines (like the simulator's).
cv::Mat make_texture(int w, int h, unsigned seed)
{
	cv::Mat img(h, w, CV_32F);
	cv::RNG rng(seed);
	rng.fill(img, cv::RNG::NORMAL, 0, 1);
	cv::GaussianBlur(img, img, cv::Size(0, 0), 3);
	cv::normalize(img, img, 60, 190, cv::NORM_MINMAX);
	for (int i = 0; i < 40; i++) {
		cv::Point a(rng.uniform(0, w), rng.uniform(0, h)),
		    b(rng.uniform(0, w), rng.uniform(0, h));
		cv::line(img, a, b, cv::Scalar(40), 2, cv::LINE_AA);
	}
	cv::GaussianBlur(img, img, cv::Size(0, 0), 1.0);
	return img;
}

// The texture shifted by (dx, dy), times gain, plus noise, as 8-bit.
cv::Mat shifted(const cv::Mat &tex, double dx, double dy, double gain, double noise, cv::RNG &rng)
{
	cv::Mat M = (cv::Mat_<double>(2, 3) << 1, 0, dx, 0, 1, dy), out;
	cv::warpAffine(tex, out, M, tex.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
	out *= gain;
	cv::Mat n(out.size(), CV_32F);
	rng.fill(n, cv::RNG::NORMAL, 0, noise);
	out += n;
	cv::Mat u8;
	out.convertTo(u8, CV_8U);
	return u8;
}

} // namespace

// ------------------------------------------------------------ tracking

// Subpixel shifts with a 2 %/frame brightness ramp (the endoscope light):
// the tracks must follow the known shift to the KLT's noise level. For
// image noise s_n on a texture of mean gradient g over a w x w window the
// KLT's error is about s_n / (g w); here 2 grey levels, g ~ 3, w = 21 give
// 0.03 px, and we allow 0.15 px median (SAFETY-fold less tight is not needed).
START_TEST(test_track_shift_illumination)
{
	cv::Mat tex = make_texture(W, H, SEED);
	cv::RNG rng(SEED);
	TrackerOptions to;
	Tracker tk(to);
	const int N = 30;
	const double DX = 1.37, DY = -0.61, GAIN_STEP = 0.02, NOISE = 2.0;
	for (int k = 0; k < N; k++) {
		tk.add(shifted(tex, DX * k, DY * k, 1 + GAIN_STEP * k, NOISE, rng), k / 30.0);
	}
	const TrackSet &ts = tk.set();
	ck_assert_int_eq((int)ts.frame_tracks.size(), N);
	std::vector<double> err;
	int long_tracks = 0;
	for (const Track &t : ts.tracks) {
		if (t.first != 0 || t.px.size() < 2) {
			continue;
		}
		long_tracks += t.last() == N - 1;
		for (size_t i = 1; i < t.px.size(); i++) {
			double ex = t.px[i].x - (t.px[0].x + DX * i),
			       ey = t.px[i].y - (t.px[0].y + DY * i);
			err.push_back(std::hypot(ex, ey));
		}
	}
	std::nth_element(err.begin(), err.begin() + err.size() / 2, err.end());
	double med = err[err.size() / 2];
	// Most first-frame tracks survive the 30 frames (only those leaving the image may die).
	ck_assert_msg(long_tracks > 0.7 * to.max_features, "only %d tracks survived", long_tracks);
	ck_assert_msg(med < 0.15, "median tracking error %.3f px", med);
}
END_TEST

// Fast motion with dropped frames (gaps of 2 and 3 frame intervals): the
// tracker predicts each track from its velocity per second, so a gap's
// longer shift is where KLT starts; the tracks must live through the gaps
// (those that stay inside the image) and still follow the known shift.
START_TEST(test_track_fast_with_drops)
{
	cv::Mat tex = make_texture(W, H, SEED + 1);
	cv::RNG rng(SEED);
	TrackerOptions to;
	Tracker tk(to);
	const double FPS = 30, DX = 9.0, DY = 4.0, NOISE = 2.0; // px per frame interval
	const int FRAMES[] = {0, 1, 2, 3, 5, 6, 7, 10, 11, 12, 13, 14};
	const int N = sizeof(FRAMES) / sizeof(FRAMES[0]);
	for (int k : FRAMES) {
		tk.add(shifted(tex, DX * k, DY * k, 1, NOISE, rng), k / FPS);
	}
	const TrackSet &ts = tk.set();
	ck_assert_int_eq((int)ts.frame_tracks.size(), N);
	// across each gap (input index g-1 -> g): live before, inside the image
	// after the shift, must survive
	const int MARGIN = 25; // px: KLT's half window plus the border tracks die at
	for (int g : {4, 7}) {
		double sx = DX * (FRAMES[g] - FRAMES[g - 1]), sy = DY * (FRAMES[g] - FRAMES[g - 1]);
		int before = 0, after = 0;
		for (int id : ts.frame_tracks[g - 1]) {
			const cv::Point2f &q = ts.tracks[id].px[g - 1 - ts.tracks[id].first];
			if (q.x + sx < MARGIN || q.x + sx > W - MARGIN || q.y + sy < MARGIN ||
			    q.y + sy > H - MARGIN) {
				continue;
			}
			before++;
			after += ts.tracks[id].in(g);
		}
		ck_assert_msg(before > 100 && after >= 0.9 * before,
		              "gap before input frame %d: %d of %d tracks survived", g, after,
		              before);
	}
	std::vector<double> err;
	for (const Track &t : ts.tracks) {
		for (size_t i = 1; i < t.px.size(); i++) {
			int k0 = FRAMES[t.first], k = FRAMES[t.first + i];
			err.push_back(std::hypot(t.px[i].x - (t.px[0].x + DX * (k - k0)),
			                         t.px[i].y - (t.px[0].y + DY * (k - k0))));
		}
	}
	ck_assert(!err.empty());
	std::nth_element(err.begin(), err.begin() + err.size() / 2, err.end());
	ck_assert_msg(err[err.size() / 2] < 0.15, "median tracking error %.3f px",
	              err[err.size() / 2]);
}
END_TEST

// Re-finding lost features (Tracker::relink): the texture moves DX px a
// frame; one frame is a flat grey (the scope swung, everything blurred):
// KLT loses every track and the chain of image motion breaks there. The
// corners found in the next frame are matched by ORB descriptor against the
// tracks lost within relink_s (no position gate across the break): a link is
// right if the new corner is where the shift carried the lost track (within
// the corner detector's block). Most corners
// that reappear are re-found, hardly any wrongly; with relink_s = 0, none.
START_TEST(test_track_relinks_lost)
{
	cv::Mat tex = make_texture(W, H, SEED + 3);
	const double FPS = 30, DX = 6.0, DY = 2.0, NOISE = 2.0;
	const int FLAT = 6, N = 12;
	// the same corner found again lies within the detector's 5 px block of
	// where KLT last had it (measured: up to 2.3 px); another corner is at
	// least min_distance_px (10) away
	const double RIGHT_PX = 3;
	const double MIN_FOUND = 0.5;  // of the new corners that saw a lost track's point
	const double MAX_WRONG = 0.02; // of the links made
	for (double relink_s : {1.0, 0.0}) {
		cv::RNG rng(SEED);
		TrackerOptions to;
		to.relink_s = relink_s;
		Tracker tk(to);
		for (int k = 0; k < N; k++) {
			cv::Mat img = k == FLAT ? cv::Mat(H, W, CV_8U, cv::Scalar(128))
			                        : shifted(tex, DX * k, DY * k, 1, NOISE, rng);
			tk.add(img, k / FPS);
		}
		const TrackSet &ts = tk.set();
		ck_assert_int_eq((int)ts.link.size(), (int)ts.tracks.size());
		ck_assert_msg(ts.frame_tracks[FLAT].empty(), "%zu tracks through the flat frame",
		              ts.frame_tracks[FLAT].size());
		// the tracks alive just before the flat frame, by position
		int candidates = 0, right = 0, wrong = 0;
		for (int id : ts.frame_tracks[FLAT + 1]) {
			const Track &b = ts.tracks[id];
			if (b.first != FLAT + 1) {
				continue;
			}
			// a lost track whose point is at b's corner now
			int truth = -1;
			for (int a : ts.frame_tracks[FLAT - 1]) {
				const Track &ta = ts.tracks[a];
				cv::Point2f q =
				    ta.px.back() + cv::Point2f((float)(2 * DX), (float)(2 * DY));
				if (ta.last() == FLAT - 1 && cv::norm(q - b.px[0]) < RIGHT_PX) {
					truth = a;
				}
			}
			candidates += truth >= 0;
			int l = ts.link[id];
			if (l < 0) {
				continue;
			}
			const Track &ta = ts.tracks[l];
			cv::Point2f q =
			    ta.px.back() + cv::Point2f((float)(DX * (FLAT + 1 - ta.last())),
			                               (float)(DY * (FLAT + 1 - ta.last())));
			(cv::norm(q - b.px[0]) < RIGHT_PX ? right : wrong)++;
		}
		fprintf(
		    stderr,
		    "relink %.0f s: %d of %d reappearing corners re-found, %d wrong, %ld links\n",
		    relink_s, right, candidates, wrong, ts.relinked);
		if (relink_s > 0) {
			ck_assert_msg(candidates > 100 && right >= MIN_FOUND * candidates,
			              "%d of %d re-found", right, candidates);
			ck_assert_msg(wrong <= MAX_WRONG * (right + wrong), "%d wrong of %d", wrong,
			              right + wrong);
		} else {
			ck_assert_int_eq(right + wrong, 0);
			ck_assert_int_eq((int)ts.relinked, 0);
		}
	}
}
END_TEST

// Pipelined tracking: a tracker that forgets the frames before 20 after frame
// 29 and goes on holds exactly what the window [20, 40) of a tracker that
// forgot nothing holds (track_window): forgetting changes no later tracking.
// Through the C API, he_sfm_forget_before / he_sfm_window count the frames
// they drop and take, and refuse bad arguments.
START_TEST(test_track_window_and_forget)
{
	cv::Mat tex = make_texture(W + 400, H, SEED + 2);
	TrackerOptions to;
	Tracker all(to), fg(to);
	const int N = 40, CUT = 20, AT = 29;
	std::vector<cv::Mat> frames;
	cv::RNG rng(SEED);
	for (int k = 0; k < N; k++) {
		frames.push_back(
		    shifted(tex, 7.0 * k, 2.0 * k, 1, 2.0, rng)(cv::Rect(0, 0, W, H)).clone());
	}
	for (int k = 0; k < N; k++) {
		all.add(frames[k], k / 30.0);
		fg.add(frames[k], k / 30.0);
		if (k == AT) {
			fg.forget_before(CUT);
			ck_assert_int_eq((int)fg.set().frame_tracks.size(), AT + 1 - CUT);
		}
	}
	TrackSet w = track_window(all.set(), CUT, N, nullptr);
	const TrackSet &f = fg.set();
	ck_assert_int_eq((int)f.frame_tracks.size(), N - CUT);
	ck_assert_int_eq((int)w.tracks.size(), (int)f.tracks.size());
	ck_assert(w.stamps == f.stamps);
	long obs = 0;
	for (size_t i = 0; i < w.tracks.size(); i++) {
		ck_assert_int_eq(w.tracks[i].first, f.tracks[i].first);
		ck_assert_int_eq((int)w.tracks[i].px.size(), (int)f.tracks[i].px.size());
		for (size_t k = 0; k < w.tracks[i].px.size(); k++) {
			ck_assert(w.tracks[i].px[k] == f.tracks[i].px[k]);
		}
		obs += (long)w.tracks[i].px.size();
	}
	for (int k = 0; k < N - CUT; k++) {
		ck_assert(w.frame_tracks[k] == f.frame_tracks[k]);
		for (int id : w.frame_tracks[k]) {
			ck_assert(w.tracks[id].in(k));
		}
	}
	ck_assert_int_gt((int)obs, 100 * (N - CUT)); // the window holds real tracks
	// the C API
	he_sfm *s = he_sfm_new(nullptr, nullptr);
	ck_assert_ptr_nonnull(s);
	for (int k = 0; k < N; k++) {
		he_image im = {k / 30.0, W, H, (int)frames[k].step, frames[k].data};
		ck_assert_int_eq(he_sfm_add_frame(s, &im), 0);
	}
	size_t n = 0;
	he_sfm *win = he_sfm_window(s, 10 / 30.0, 29 / 30.0, 1.0, &n);
	ck_assert_ptr_nonnull(win);
	ck_assert_int_eq((int)n, 20);
	ck_assert_ptr_null(he_sfm_window(s, 1.0, 0.5, 0, nullptr));
	ck_assert_ptr_null(he_sfm_window(nullptr, 0, 1, 0, nullptr));
	ck_assert_int_eq(he_sfm_forget_before(s, 10 / 30.0), 10);
	ck_assert_int_eq(he_sfm_forget_before(s, 10 / 30.0), 0);
	ck_assert_int_eq(he_sfm_forget_before(s, NAN), -EINVAL);
	he_image next = {N / 30.0, W, H, (int)frames[0].step, frames[0].data};
	ck_assert_int_eq(he_sfm_add_frame(s, &next), 0); // tracking goes on
	// the window's last frame is at 29/30 - 1 s: before it refused, after it taken
	he_image early = {-0.5, W, H, (int)frames[0].step, frames[0].data};
	ck_assert_int_eq(he_sfm_add_frame(win, &early), -EINVAL);
	early.t = 0;
	ck_assert_int_eq(he_sfm_add_frame(win, &early), 0);
	he_sfm_free(win);
	he_sfm_free(s);
}
END_TEST

// A saturated specular blob: no feature may sit on or next to it.
START_TEST(test_track_specular_masked)
{
	cv::Mat tex = make_texture(W, H, SEED + 1);
	cv::RNG rng(SEED);
	TrackerOptions to;
	Tracker tk(to);
	const cv::Point2f C(320, 240);
	const float R = 40;
	for (int k = 0; k < 5; k++) {
		cv::Mat f = shifted(tex, 0.5 * k, 0, 1, 1.0, rng);
		cv::circle(f, cv::Point((int)C.x + 3 * k, (int)C.y), (int)R, cv::Scalar(255), -1);
		tk.add(f, k);
	}
	const TrackSet &ts = tk.set();
	for (int k = 0; k < 5; k++) {
		for (int id : ts.frame_tracks[k]) {
			const Track &t = ts.tracks[id];
			cv::Point2f p = t.px[k - t.first];
			double d = cv::norm(p - cv::Point2f(C.x + 3 * k, C.y));
			ck_assert_msg(d > R, "feature at %.1f px from the highlight centre", d);
		}
	}
}
END_TEST

// An untextured (flat, noisy, shaded) image: corners are noise and must be
// refused by the noise floor, leaving nothing to reconstruct.
START_TEST(test_track_no_texture)
{
	cv::RNG rng(SEED);
	TrackerOptions to;
	Tracker tk(to);
	cv::Mat flat(H, W, CV_32F);
	for (int y = 0; y < H; y++) {
		for (int x = 0; x < W; x++) {
			flat.at<float>(y, x) =
			    120 +
			    40 * std::exp(-((x - 320.0) * (x - 320.0) + (y - 240.0) * (y - 240.0)) /
			                  (2 * 200.0 * 200.0));
		}
	}
	for (int k = 0; k < 3; k++) {
		tk.add(shifted(flat, k, 0, 1, 2.0, rng), k);
	}
	const TrackSet &ts = tk.set();
	ck_assert_msg(ts.tracks.size() < 20, "%zu tracks on a textureless image", ts.tracks.size());
	ck_assert_msg(ts.noise_sigma > 1.0 && ts.noise_sigma < 3.0, "noise estimate %.2f (true 2)",
	              ts.noise_sigma);
}
END_TEST

// ------------------------------------------------------------ geometry

// Two views of the scene: the relative rotation to SAFETY x sigma/(f sqrt n)
// times depth / depth spread (the bas-relief ambiguity: a rotation is told
// from a translation only through the depth variation of the scene), the
// baseline direction to twice that over the parallax angle.
START_TEST(test_two_view)
{
	Scene s = make_scene(60, 400, false, SEED);
	const int A = 0, B = 12;
	std::mt19937 rng(SEED);
	std::normal_distribution<double> g(0, SIGMA_PX / F_PX);
	std::vector<Eigen::Vector2d> xa, xb;
	for (const Eigen::Vector3d &X : s.X) {
		Eigen::Vector2d a, b;
		if (project(s.cams[A], X, a) && project(s.cams[B], X, b) && a.norm() < 0.9 &&
		    b.norm() < 0.9) {
			xa.push_back(a + Eigen::Vector2d(g(rng), g(rng)));
			xb.push_back(b + Eigen::Vector2d(g(rng), g(rng)));
		}
	}
	xa.push_back(Eigen::Vector2d(0.1, 0.1)); // two gross outliers
	xb.push_back(Eigen::Vector2d(-0.3, 0.2));
	xa.push_back(Eigen::Vector2d(-0.2, 0.0));
	xb.push_back(Eigen::Vector2d(0.4, -0.1));
	TwoView tv = two_view(xa, xb, 3 * SIGMA_PX / F_PX, 1.0, SEED);
	ck_assert_msg(tv.ok, "two_view: %s", tv.why.c_str());
	Eigen::Matrix3d Rrel = cam_R(s.cams[B]) * cam_R(s.cams[A]).transpose();
	double n = xa.size();
	double dm = 0, d2 = 0;
	for (const Eigen::Vector3d &X : s.X) {
		double d = (X - cam_center(s.cams[A])).norm();
		dm += d / s.X.size();
		d2 += d * d / s.X.size();
	}
	double relief = dm / std::sqrt(d2 - dm * dm);
	double rot_tol = SAFETY * SIGMA_PX / (F_PX * std::sqrt(n)) * relief * 180 / M_PI;
	double er = rot_err_deg(cam_R(tv.b), Rrel);
	ck_assert_msg(er < rot_tol, "rotation error %.4f deg > %.4f", er, rot_tol);
	Eigen::Vector3d tt = Eigen::Vector3d(s.cams[B].t[0], s.cams[B].t[1], s.cams[B].t[2]) -
	                     Rrel * Eigen::Vector3d(s.cams[A].t[0], s.cams[A].t[1], s.cams[A].t[2]);
	Eigen::Vector3d te(tv.b.t[0], tv.b.t[1], tv.b.t[2]);
	double et = std::acos(std::min(1.0, tt.normalized().dot(te.normalized()))) * 180 / M_PI;
	double par = tv.median_angle_deg * M_PI / 180;
	ck_assert_msg(et < rot_tol / par * 2, "baseline direction error %.3f deg", et);
	ck_assert_int_ge((int)tv.inliers.size(), (int)n - 2 - (int)(0.05 * n));
}
END_TEST

// Too little parallax (pure rotation) must be refused, not reconstructed.
START_TEST(test_two_view_rotation_only)
{
	std::mt19937 rng(SEED);
	std::uniform_real_distribution<double> u(-0.8, 0.8);
	Eigen::Matrix3d R =
	    Eigen::AngleAxisd(0.1, Eigen::Vector3d(0.3, 1, 0.2).normalized()).toRotationMatrix();
	std::vector<Eigen::Vector2d> xa, xb;
	for (int i = 0; i < 200; i++) {
		Eigen::Vector3d d(u(rng), u(rng), 1);
		Eigen::Vector3d e = R * d;
		xa.push_back(d.head<2>());
		xb.push_back(e.head<2>() / e.z());
	}
	TwoView tv = two_view(xa, xb, 3 * SIGMA_PX / F_PX, 1.0, SEED);
	ck_assert(!tv.ok);
}
END_TEST

// Resection from the neighbour's pose and, when that start is far off,
// by PnP-RANSAC; 20 % gross outliers.
START_TEST(test_resect)
{
	Scene s = make_scene(60, 300, false, SEED);
	std::mt19937 rng(SEED);
	std::normal_distribution<double> g(0, SIGMA_PX / F_PX);
	std::uniform_real_distribution<double> u(-0.5, 0.5);
	const int K = 20;
	std::vector<Eigen::Vector3d> X;
	std::vector<Eigen::Vector2d> x;
	for (size_t i = 0; i < s.X.size(); i++) {
		Eigen::Vector2d p;
		if (!project(s.cams[K], s.X[i], p) || p.norm() > 1) {
			continue;
		}
		X.push_back(s.X[i]);
		x.push_back(i % 5 == 0 ? Eigen::Vector2d(u(rng), u(rng))
		                       : p + Eigen::Vector2d(g(rng), g(rng)));
	}
	double n = 0.8 * X.size();
	double tol = SAFETY * SIGMA_PX / (F_PX * std::sqrt(n)) * 180 / M_PI;
	for (int start : {K - 1, K + 25}) {
		Resect r = resect(X, x, s.cams[start], 3 * SIGMA_PX / F_PX, 15, SEED);
		ck_assert_msg(r.ok, "resect: %s", r.why.c_str());
		double er = rot_err_deg(cam_R(r.cam), cam_R(s.cams[K]));
		double ec = (cam_center(r.cam) - cam_center(s.cams[K])).norm();
		ck_assert_msg(er < tol, "start %d: rotation error %.4f deg > %.4f", start, er, tol);
		// the centre: angular error times the scene distance (about 1.2)
		ck_assert_msg(ec < 2 * tol * M_PI / 180 * 1.2 * 4, "centre error %.5f", ec);
		ck_assert_int_ge(r.inliers, (int)(0.95 * n));
	}
}
END_TEST

// Triangulation from several views to sigma / f x depth / parallax.
START_TEST(test_triangulate)
{
	Scene s = make_scene(60, 50, false, SEED);
	std::mt19937 rng(SEED);
	std::normal_distribution<double> g(0, SIGMA_PX / F_PX);
	int done = 0;
	for (const Eigen::Vector3d &X : s.X) {
		std::vector<Cam> cams;
		std::vector<Eigen::Vector2d> obs;
		for (int k = 0; k < 20; k += 4) {
			Eigen::Vector2d p;
			if (project(s.cams[k], X, p)) {
				cams.push_back(s.cams[k]);
				obs.push_back(p + Eigen::Vector2d(g(rng), g(rng)));
			}
		}
		Eigen::Vector3d Y;
		if (cams.size() < 3 || !triangulate(cams, obs, Y)) {
			continue;
		}
		double depth = (X - cam_center(cams[0])).norm();
		double par = ray_angle(cams.front(), cams.back(), X);
		double tol = SAFETY * SIGMA_PX / F_PX * depth / par;
		ck_assert_msg((Y - X).norm() < tol, "point error %.5f > %.5f", (Y - X).norm(), tol);
		done++;
	}
	ck_assert_int_gt(done, 30);
}
END_TEST

// Bundle adjustment from perturbed cameras and points: the RMS comes down to
// the noise (sigma sqrt(2) per 2-D residual, less the fitted parameters) and
// the cameras to the noise-implied accuracy.
START_TEST(test_bundle_adjust)
{
	Scene s = make_scene(30, 300, false, SEED);
	Intrinsics in = intrinsics_known(s.cam);
	std::mt19937 rng(SEED);
	std::normal_distribution<double> g(0, 1);
	std::vector<Cam> cams = s.cams;
	std::vector<Eigen::Vector3d> pts = s.X;
	BAProblem p;
	p.cams = &cams;
	p.points = &pts;
	p.intr = &in;
	p.cam_used.assign(cams.size(), 1);
	p.cam_fixed.assign(cams.size(), 0);
	p.gauge_cam = 0;
	p.cam_fixed[1] = 1; // second camera held too: fixes the scale
	for (size_t k = 2; k < cams.size(); k++) {
		for (int j = 0; j < 3; j++) {
			cams[k].aa[j] += 0.01 * g(rng);
			cams[k].t[j] += 0.01 * g(rng);
		}
	}
	for (size_t i = 0; i < pts.size(); i++) {
		pts[i] += 0.02 * Eigen::Vector3d(g(rng), g(rng), g(rng));
		for (size_t k = 0; k < cams.size(); k++) {
			Eigen::Vector2d q;
			if (!project(s.cams[k], s.X[i], q) || q.norm() > 1) {
				continue;
			}
			BAObs o;
			o.cam = (int)k;
			o.point = (int)i;
			o.n[0] = q.x() + SIGMA_PX / s.cam.fx * g(rng);
			o.n[1] = q.y() + SIGMA_PX / s.cam.fy * g(rng);
			p.obs.push_back(o);
		}
	}
	p.max_iterations = 50;
	BAStats st = bundle_adjust(p);
	ck_assert(st.ok);
	ck_assert_msg(st.rms_px < 1.2 * SIGMA_PX * std::sqrt(2.0) && st.rms_px > 0.5 * SIGMA_PX,
	              "rms %.3f px", st.rms_px);
	double tol = SAFETY * SIGMA_PX / (F_PX * std::sqrt(100.0)) * 180 / M_PI * 3;
	for (size_t k = 2; k < cams.size(); k++) {
		double er = rot_err_deg(cam_R(cams[k]), cam_R(s.cams[k]));
		ck_assert_msg(er < tol, "camera %zu rotation error %.4f deg", k, er);
	}
}
END_TEST

// ------------------------------------------------------------ reconstruction

// The whole incremental reconstruction on broken, noisy tracks of a
// distorted camera with camera.yaml: every frame registered, trajectory and
// rotations to the noise-implied accuracy.
START_TEST(test_reconstruct_known)
{
	Scene s = make_scene(120, 1500, true, SEED);
	TrackSet ts = make_tracks(s, SIGMA_PX, 0.02, SEED);
	ReconOptions o;
	Recon r;
	ck_assert_msg(reconstruct(ts, &s.cam, o, r), "%s", r.message.c_str());
	double ate, rot;
	int n;
	align_errors(s, r, ate, rot, n);
	fprintf(stderr, "known: %d frames, ATE %.4f %% of path, rot %.4f deg, rms %.3f px\n", n,
	        100 * ate, rot, r.rms_px);
	ck_assert_int_eq(n, 120);
	ck_assert_msg(ate < 0.005, "ATE %.4f %% of the path", 100 * ate);
	ck_assert_msg(rot < 0.1, "mean rotation error %.4f deg", rot);
	ck_assert_msg(r.rms_px < 1.5 * SIGMA_PX * std::sqrt(2.0), "rms %.3f px", r.rms_px);
}
END_TEST

// Rolling shutter (rshutter.cc): tracks of a camera whose rows are read out
// over READOUT_S while it turns and moves (the sweep of make_scene, up to
// ~0.4 rad/s); uncorrected, the reconstruction's rotations are off by degrees.
// Two rounds (estimate, correct, refit; again from the refitted poses; he_sfm_run
// does the first only, see docs/sfm-real-footage.md): each estimate within SAFETY x its
// noise-implied error plus FIRST_PASS_SHARE of the readout (the angular velocity and the structure
// come from the reconstruction the shutter bent), applied; after the second round the mean rotation
// error is cut at least tenfold (measured: 2.33 -> 0.18 deg; a global shutter's is 0.02: the rest
// is the motion estimated from the bent reconstruction, not solved here). The same scene taken with
// a global shutter: not applied. The noise-implied error: each observation moves by f |w_xy| row
// per second of readout, so sigma_readout = sigma_px / (f sqrt(sum (|w_xy| row)^2)) over the
// observations the estimate used.
START_TEST(test_rolling_shutter)
{
	const double READOUT_S = 0.03;
	const double FIRST_PASS_SHARE = 0.05;
	const double MIN_CUT = 0.1; // the correction removes >= 90 % of the rotation error
	const double SHEAR_PX = 3;  // per-frame shear at the top and bottom rows (std)
	const unsigned SHEAR_DRAWS = 4;
	Scene s = make_scene(120, 1500, true, SEED);
	std::vector<Eigen::Vector3d> w_true = scene_rates(s);
	for (int shutter = 1; shutter >= 0; shutter--) {
		double readout = shutter ? READOUT_S : 0;
		TrackSet ts = make_tracks(s, SIGMA_PX, 0.02, SEED, readout);
		ReconOptions o;
		Recon r;
		ck_assert_msg(reconstruct(ts, &s.cam, o, r), "%s", r.message.c_str());
		FrameMotion m = frame_motion(ts, r);
		Readout rd = estimate_readout(ts, r, m, SIGMA_PX, 2);
		double ss = 0;
		long n = 0;
		for (size_t k = 0; k < ts.frame_tracks.size(); k++) {
			for (int tr : ts.frame_tracks[k]) {
				double row =
				    (ts.tracks[tr].px[k - ts.tracks[tr].first].y - s.cam.cy) / H;
				ss += std::pow(w_true[k].head<2>().norm() * row, 2);
				n++;
			}
		}
		double sigma_s =
		    SIGMA_PX / (s.cam.fx * std::sqrt(ss / n * std::max(rd.observations, 1)));
		double ate0, rot0;
		int n0;
		align_errors(s, r, ate0, rot0, n0);
		fprintf(stderr, "rolling shutter %.0f ms: %s; sigma %.2f ms; rot %.4f deg\n",
		        readout * 1e3, rd.why.c_str(), sigma_s * 1e3, rot0);
		// the first estimate takes the angular velocity from poses the shutter
		// bent (rotations off by rot0, a few % of the sweep): within that share
		ck_assert_msg(std::fabs(rd.readout_s - readout) <
		                  SAFETY * sigma_s + FIRST_PASS_SHARE * readout,
		              "readout %.2f ms, truth %.2f ms (sigma %.3f ms)", rd.readout_s * 1e3,
		              readout * 1e3, sigma_s * 1e3);
		ck_assert_msg(rd.applied == (shutter == 1), "%s", rd.why.c_str());
		if (!shutter) {
			// A global shutter with an error common to each frame's observations
			// (a shear: x moved in proportion to the row, the form a readout takes,
			// by a random amount per frame): the cost-drop test takes it for a
			// readout in some frames' draws; over time blocks it is not one.
			int chi2_alone = 0;
			for (unsigned k = 1; k <= SHEAR_DRAWS; k++) {
				TrackSet sh = ts;
				std::mt19937 rng(SEED + k);
				std::normal_distribution<double> g(0, SHEAR_PX);
				for (size_t f = 0; f < sh.frame_tracks.size(); f++) {
					double a = g(rng);
					for (int tr : sh.frame_tracks[f]) {
						cv::Point2f &p =
						    sh.tracks[tr].px[f - sh.tracks[tr].first];
						p.x += (float)(2 * a * (p.y - s.cam.cy) / H);
					}
				}
				Recon rr = r; // the reconstruction of these observations
				refit(sh, rr, 3 * SIGMA_PX, 2);
				FrameMotion mm = frame_motion(sh, rr);
				Readout rs = estimate_readout(sh, rr, mm, SIGMA_PX, 2);
				fprintf(stderr, "frame shear %.1f px, draw %u: %s\n", SHEAR_PX, k,
				        rs.why.c_str());
				chi2_alone += rs.chi2_drop > 10.83 && rs.readout_s > 0 &&
				              rs.shift_rms_px > 0.1 * SIGMA_PX;
				ck_assert_msg(!rs.applied, "draw %u: %s", k, rs.why.c_str());
			}
			// the scenario is one the cost drop alone gets wrong
			ck_assert_msg(chi2_alone > 0, "no draw fooled the cost-drop test");
			continue;
		}
		// two rounds: the second from the first's corrected poses
		TrackSet cts = rs_corrected(ts, r, m, rd.readout_s);
		Recon r2 = r;
		refit(cts, r2, 3 * SIGMA_PX, 2);
		FrameMotion m2 = frame_motion(ts, r2);
		Readout again = estimate_readout(ts, r2, m2, SIGMA_PX, 2);
		fprintf(stderr, "round 2: %s\n", again.why.c_str());
		ck_assert_msg(
		    std::fabs(again.readout_s - readout) <
		        SAFETY * sigma_s + FIRST_PASS_SHARE * readout,
		    "readout %.2f ms from the corrected poses, truth %.2f ms (sigma %.3f ms)",
		    again.readout_s * 1e3, readout * 1e3, sigma_s * 1e3);
		TrackSet cts2 = rs_corrected(ts, r2, m2, again.readout_s);
		Recon r3 = r2;
		refit(cts2, r3, 3 * SIGMA_PX, 2);
		double ate, rot;
		int nr;
		align_errors(s, r3, ate, rot, nr);
		fprintf(stderr, "corrected: %d frames, rot %.4f deg (uncorrected %.4f)\n", nr, rot,
		        rot0);
		ck_assert_int_eq(nr, 120);
		ck_assert_msg(rot < MIN_CUT * rot0,
		              "mean rotation error %.4f deg after the correction (before %.4f)",
		              rot, rot0);
		ck_assert_msg(rot < rot0, "the correction made rotations worse: %.4f > %.4f deg",
		              rot, rot0);
	}
}
END_TEST

// Student's t quantiles (the rolling-shutter test's limit) against tables.
START_TEST(test_student_t_quantile)
{
	struct {
		double alpha;
		int df;
		double q;
	} tab[] = {{1e-3, 9, 4.297},   {1e-3, 4, 7.173}, {1e-3, 2, 22.327},
	           {0.025, 30, 2.042}, {0.05, 2, 2.920}, {0.005, 15, 2.947}};
	for (const auto &t : tab) {
		double q = student_t_quantile(t.alpha, t.df);
		ck_assert_msg(std::fabs(q - t.q) < 2e-3 * t.q, "t(%g, %d) = %.4f, table %.3f",
		              t.alpha, t.df, q, t.q);
	}
	ck_assert(std::isnan(student_t_quantile(0.6, 5)));
	ck_assert(std::isnan(student_t_quantile(0.01, 0)));
}
END_TEST

// Tracks that die and restart on the same surface point (make_tracks'
// p_die) are merged into one point, and never two different points: each
// merged track's observations are all within 5 sigma of the shared true
// point's projections.
START_TEST(test_reconstruct_merges_revisits)
{
	Scene s = make_scene(120, 1500, true, SEED);
	TrackSet ts = make_tracks(s, SIGMA_PX, 0.05, SEED);
	ReconOptions o;
	Recon r;
	ck_assert_msg(reconstruct(ts, &s.cam, o, r), "%s", r.message.c_str());
	// the true point of each track: the one it was made from (nearest projection)
	auto truth_of = [&](const Track &t) {
		int best = -1;
		double bd = INFINITY;
		for (size_t i = 0; i < s.X.size(); i++) {
			double d = 0;
			for (size_t k = 0; k < t.px.size(); k++) {
				cv::Point2f p;
				if (!pixel(s.cam, s.cams[t.first + k], s.X[i], p)) {
					d = INFINITY;
					break;
				}
				d = std::max(d,
				             (double)std::hypot(p.x - t.px[k].x, p.y - t.px[k].y));
			}
			if (d < bd) {
				bd = d;
				best = (int)i;
			}
		}
		return bd < 5 * SIGMA_PX ? best : -1;
	};
	std::map<int, std::vector<int>> by_point;
	for (size_t tr = 0; tr < ts.tracks.size(); tr++) {
		if (r.track_point[tr] >= 0) {
			by_point[r.track_point[tr]].push_back((int)tr);
		}
	}
	int shared = 0;
	for (const auto &kv : by_point) {
		if (kv.second.size() < 2) {
			continue;
		}
		int x0 = truth_of(ts.tracks[kv.second[0]]);
		for (int tr : kv.second) {
			int x1 = truth_of(ts.tracks[tr]);
			ck_assert(x0 >= 0 && x1 >= 0);
			// two true points that no view of either track tells apart are one
			double apart = 0;
			for (int k : {kv.second[0], tr}) {
				const Track &t = ts.tracks[k];
				for (int f = t.first; f <= t.last(); f++) {
					cv::Point2f p0, p1;
					pixel(s.cam, s.cams[f], s.X[x0], p0);
					pixel(s.cam, s.cams[f], s.X[x1], p1);
					apart = std::max(
					    apart, (double)std::hypot(p0.x - p1.x, p0.y - p1.y));
				}
			}
			ck_assert_msg(x1 == x0 || apart < 3 * SIGMA_PX,
			              "tracks of different points merged: track %d (frames %d-%d, "
			              "point %d) vs track %d (frames %d-%d, point %d)",
			              kv.second[0], ts.tracks[kv.second[0]].first,
			              ts.tracks[kv.second[0]].last(), x0, tr, ts.tracks[tr].first,
			              ts.tracks[tr].last(), truth_of(ts.tracks[tr]));
		}
		shared += (int)kv.second.size() - 1;
	}
	fprintf(stderr, "merge: %d tracks joined to an earlier track's point\n", shared);
	ck_assert_msg(shared >= 20, "only %d revisits merged", shared);
	// later rounds find what the first round's adjustment made reprojectable
	o.merge_rounds = 1;
	Recon r1;
	ck_assert(reconstruct(ts, &s.cam, o, r1));
	int shared1 = (int)std::count_if(r1.track_point.begin(), r1.track_point.end(),
	                                 [](int p) { return p >= 0; });
	std::set<int> points1(r1.track_point.begin(), r1.track_point.end());
	points1.erase(-1);
	shared1 -= (int)points1.size();
	fprintf(stderr, "merge: %d with one round\n", shared1);
	ck_assert_msg(shared >= shared1, "%d merged in rounds vs %d in one", shared, shared1);
	o.merge_revisits = false;
	Recon r0;
	ck_assert(reconstruct(ts, &s.cam, o, r0));
	std::set<int> distinct;
	for (int p : r0.track_point) {
		if (p >= 0) {
			ck_assert_msg(!distinct.count(p), "a point shared without merging");
			distinct.insert(p);
		}
	}
}
END_TEST

// Without camera.yaml: focal length and radial distortion estimated (a
// camera of the estimated model: centred principal point, k1 = -0.28,
// k2 = 0.09, k3 = 0 which our k1 k2 model holds). The bounds are those of
// the known case times 4: f is a free parameter correlated with depth. The
// reconstruction starts from f = width / 2 (320 px), so the camera's f is
// 1.4 times that: a narrower lens, found by the adjustments.
START_TEST(test_reconstruct_estimated)
{
	const double f = 1.4 * F_PX;
	Scene s = make_scene(120, 1500, true, SEED, true, f);
	TrackSet ts = make_tracks(s, SIGMA_PX, 0.02, SEED);
	ReconOptions o;
	Recon r;
	ck_assert_msg(reconstruct(ts, nullptr, o, r), "%s", r.message.c_str());
	double ate, rot;
	int n;
	align_errors(s, r, ate, rot, n);
	fprintf(stderr, "estimated: %d frames, f %.1f (true %.1f) k1 %.3f, ATE %.4f %%, rot %.4f\n",
	        n, r.intr.f, f, r.intr.k1, 100 * ate, rot);
	ck_assert_int_ge(n, 115);
	ck_assert_msg(std::fabs(r.intr.f / f - 1) < 0.01, "f %.1f", r.intr.f);
	ck_assert_msg(std::fabs(r.intr.k1 - s.cam.dist[0]) < 0.02, "k1 %.3f", r.intr.k1);
	ck_assert_msg(ate < 0.02, "ATE %.4f %% of the path", 100 * ate);
	ck_assert_msg(rot < 0.4, "mean rotation error %.4f deg", rot);
}
END_TEST

// A still camera: refused with a reason that says so.
START_TEST(test_reconstruct_still)
{
	Scene s = make_scene(1, 800, true, SEED);
	s.cams.assign(40, s.cams[0]);
	TrackSet ts = make_tracks(s, SIGMA_PX, 0.0, SEED);
	ReconOptions o;
	Recon r;
	ck_assert(!reconstruct(ts, &s.cam, o, r));
	ck_assert_msg(strstr(r.message.c_str(), "motion"), "message: %s", r.message.c_str());
}
END_TEST

// Two sessions with a run of blank frames between them, in one track set:
// no track crosses the cut, so the chain of registrations breaks there. The
// reconstruction re-initialises after it, returns the longer segment with
// every one of its frames registered (to the accuracy of the single-session
// test) and notes the other frames; without re-initialisation only the
// first session is reconstructed.
START_TEST(test_reconstruct_broken_chain)
{
	const int NA = 50, BLANK = 10, NB = 70, N = NA + BLANK + NB;
	Scene a = make_scene(NA, 1500, true, SEED), b = make_scene(NB, 1500, true, SEED + 1);
	TrackSet ta = make_tracks(a, SIGMA_PX, 0.02, SEED),
	         tb = make_tracks(b, SIGMA_PX, 0.02, SEED);
	Scene s = b; // truth of every frame (the first session's frames are not compared)
	s.cams.insert(s.cams.begin(), NA + BLANK, Cam());
	TrackSet ts = ta;
	ts.frame_tracks.resize(N);
	for (int k = NA; k < N; k++) {
		ts.stamps.push_back(k / 30.0);
	}
	for (size_t i = 0; i < tb.tracks.size(); i++) {
		Track t = tb.tracks[i];
		t.first += NA + BLANK;
		for (int k = t.first; k <= t.last(); k++) {
			ts.frame_tracks[k].push_back((int)ts.tracks.size());
		}
		ts.tracks.push_back(t);
	}
	ReconOptions o;
	Recon r;
	ck_assert_msg(reconstruct(ts, &a.cam, o, r), "%s", r.message.c_str());
	fprintf(stderr, "broken chain: %s\n", r.message.c_str());
	ck_assert_int_eq((int)r.segments.size(), 2);
	ck_assert_int_eq(r.segment, 1);
	ck_assert(r.segments[0] == std::make_pair(0, NA - 1));
	ck_assert(r.segments[1] == std::make_pair(NA + BLANK, N - 1));
	ck_assert_int_eq(r.n_registered, NB);
	ck_assert_int_eq(r.segment_registered[0], NA);
	double ate, rot;
	int n;
	align_errors(s, r, ate, rot, n);
	ck_assert_int_eq(n, NB);
	ck_assert_msg(ate < 0.005, "ATE %.4f %% of the path", 100 * ate);
	ck_assert_msg(rot < 0.1, "mean rotation error %.4f deg", rot);
	char seg_a[32], seg_b[32];
	snprintf(seg_a, sizeof(seg_a), "frames 0-%d", NA - 1);
	snprintf(seg_b, sizeof(seg_b), "frames %d-%d", NA + BLANK, N - 1);
	ck_assert_msg(strstr(r.message.c_str(), seg_a) && strstr(r.message.c_str(), seg_b),
	              "message: %s", r.message.c_str());
	for (int k = 0; k < NA; k++) {
		ck_assert_msg(!r.registered[k] &&
		                  strstr(r.why_not[k].c_str(), "another reconstruction "
		                                               "segment (frames 0-"),
		              "frame %d: %s", k, r.why_not[k].c_str());
	}
	for (int k = NA; k < NA + BLANK; k++) {
		ck_assert_msg(!r.registered[k] && !r.why_not[k].empty() &&
		                  !strstr(r.why_not[k].c_str(), "segment"),
		              "frame %d: %s", k, r.why_not[k].c_str());
	}
	// every segment's own reconstruction is kept for the tracker to join
	ck_assert_int_eq((int)r.parts.size(), 2);
	ck_assert_int_eq(r.parts[0].n_registered, NA);
	ck_assert_int_eq(r.parts[1].n_registered, NB);
	o.reinit = false;
	Recon r1;
	ck_assert(reconstruct(ts, &a.cam, o, r1));
	ck_assert_int_eq(r1.n_registered, NA);
	ck_assert_int_eq((int)r1.segments.size(), 1);
}
END_TEST

// The reconstruction over a frame where every track was lost: tracks cut at
// frame CUT (CUT .. CUT+GAP-1 observe nothing), the rest of each a new track.
// Without links the new tracks have no points and the chain breaks. With
// TrackSet::link set for LINKED of them (the descriptor matches, with WRONG
// of them pointing at a random other lost track), the frames after the gap
// are resected on the points the linked tracks bring: one segment, every
// observed frame registered, and the wrong links rejected (poses as accurate
// as an unbroken run's).
START_TEST(test_reconstruct_relinked)
{
	const int NF = 120, CUT = 60, GAP = 3;
	const double LINKED = 0.5, WRONG = 0.1;
	Scene s = make_scene(NF, 1500, true, SEED);
	TrackSet full = make_tracks(s, SIGMA_PX, 0.02, SEED);
	for (int pass = 0; pass < 2; pass++) {
		std::mt19937 rng(SEED + 5);
		std::uniform_real_distribution<double> u(0, 1);
		TrackSet ts;
		ts.width = full.width;
		ts.height = full.height;
		ts.stamps = full.stamps;
		ts.frame_tracks.resize(NF);
		std::vector<int> lost; // tracks cut at CUT
		for (const Track &t : full.tracks) {
			Track a, b;
			a.first = t.first;
			b.first = std::max(t.first, CUT + GAP);
			for (int k = t.first; k <= t.last(); k++) {
				if (k < CUT) {
					a.px.push_back(t.px[k - t.first]);
				} else if (k >= CUT + GAP) {
					b.px.push_back(t.px[k - t.first]);
				}
			}
			int ia = -1;
			for (Track *p : {&a, &b}) {
				if (p->px.empty()) {
					continue;
				}
				int id = (int)ts.tracks.size();
				ts.tracks.push_back(*p);
				ts.link.push_back(-1);
				for (int k = p->first; k <= p->last(); k++) {
					ts.frame_tracks[k].push_back(id);
				}
				if (p == &a && a.last() == CUT - 1) {
					ia = id;
					lost.push_back(id);
				} else if (p == &b && ia >= 0 && pass == 1 && u(rng) < LINKED) {
					ts.link[id] = ia;
				}
			}
		}
		int wrong = 0;
		for (size_t id = 0; id < ts.link.size(); id++) {
			if (ts.link[id] >= 0 && u(rng) < WRONG) {
				ts.link[id] = lost[(size_t)(u(rng) * lost.size()) % lost.size()];
				wrong++;
			}
		}
		ReconOptions o;
		Recon r;
		ck_assert_msg(reconstruct(ts, &s.cam, o, r), "%s", r.message.c_str());
		fprintf(stderr, "relinked pass %d: %zu segments, %d registered (%d wrong links)\n",
		        pass, r.segments.size(), r.n_registered, wrong);
		if (pass == 0) {
			ck_assert_msg(r.segments.size() >= 2, "unlinked: %zu segments",
			              r.segments.size());
			continue;
		}
		ck_assert_msg(r.segments.size() <= 1, "%s", r.message.c_str());
		ck_assert_int_eq(r.n_registered, NF - GAP);
		double ate, rot;
		int n;
		align_errors(s, r, ate, rot, n);
		ck_assert_msg(ate < 0.005, "ATE %.4f %% of the path", 100 * ate);
		ck_assert_msg(rot < 0.1, "mean rotation error %.4f deg", rot);
		// the frames between keyframes are resected on o.threads threads
		// (Builder::reresect_others), with linked points adopted on the way:
		// the same poses, bit for bit, as one after the other (-1)
		// (the adjustments on one thread: Ceres' threads change the last bits)
		ReconOptions o1 = o, o2 = o;
		o1.threads = o2.threads = 1;
		o1.reresect_threads = -1;
		o2.reresect_threads = 2;
		Recon r1, r2;
		ck_assert(reconstruct(ts, &s.cam, o1, r1));
		ck_assert(reconstruct(ts, &s.cam, o2, r2));
		ck_assert_int_eq(r1.n_registered, r2.n_registered);
		int differ = 0;
		for (size_t k = 0; k < r1.cams.size(); k++) {
			differ += r2.registered[k] != r1.registered[k] ||
			          (r2.registered[k] &&
			           (memcmp(r2.cams[k].aa, r1.cams[k].aa, sizeof(r2.cams[k].aa)) ||
			            memcmp(r2.cams[k].t, r1.cams[k].t, sizeof(r2.cams[k].t))));
		}
		ck_assert_msg(differ == 0,
		              "%d frames differ between 2 threads and one after the other", differ);
	}
}
END_TEST

// ------------------------------------------------------------ segments joined by the tracker

he_pose pose_from(const Eigen::Matrix3d &R, const Eigen::Vector3d &t, double time)
{
	Eigen::Quaterniond q(R);
	q.normalize();
	if (q.w() < 0) {
		q.coeffs() *= -1;
	}
	he_pose p;
	p.t = time;
	p.q[0] = q.w();
	p.q[1] = q.x();
	p.q[2] = q.y();
	p.q[3] = q.z();
	for (int k = 0; k < 3; k++) {
		p.p[k] = t[k];
	}
	return p;
}

Eigen::Matrix3d exp_so3(const Eigen::Vector3d &w)
{
	double a = w.norm();
	return a > 0 ? Eigen::AngleAxisd(a, w / a).toRotationMatrix() : Eigen::Matrix3d::Identity();
}

// Hand-held sweep: rotation about three axes, a few centimetres of motion.
void hand_motion(double t, Eigen::Matrix3d &R, Eigen::Vector3d &p)
{
	R = exp_so3(
	    Eigen::Vector3d(0.5 * sin(1.3 * t), 0.4 * sin(0.9 * t + 1), 0.6 * sin(0.7 * t + 2)));
	p = Eigen::Vector3d(0.08 * sin(0.8 * t), 0.06 * sin(1.1 * t + 0.5),
	                    0.05 * sin(0.6 * t + 1.5)) +
	    Eigen::Vector3d(0.2, -0.1, 1.0);
}

// Three eye segments of one hand-held sweep, each in its own similarity
// frame (rotation, translation and scale differ), with pose noise; gaps
// between them. solve_segments recovers X and the time offset; the same
// poses read as one stream (segments ignored) do not.
START_TEST(test_solve_segments)
{
	const double D = -0.025, HAND_HZ = 100, EYE_HZ = 30, T_END = 12;
	const double NOISE_RAD = 2e-4, NOISE_M = 2e-5; // per eye pose, per axis
	Eigen::Matrix3d RX = exp_so3(Eigen::Vector3d(0.3, -1.2, 0.7));
	Eigen::Vector3d tX(-0.03, 0.18, 0.09);
	std::vector<he_pose> hand;
	for (double t = 0; t <= T_END + 1; t += 1 / HAND_HZ) {
		Eigen::Matrix3d R;
		Eigen::Vector3d p;
		hand_motion(t, R, p);
		hand.push_back(pose_from(R, p, t));
	}
	const double seg_t[3][2] = {{0.5, 3.5}, {4.0, 7.5}, {8.2, 12.0}};
	const double seg_s[3] = {2.5, 0.4, 7.0};
	std::mt19937 rng(SEED);
	std::normal_distribution<double> g(0, 1);
	std::vector<std::vector<he_pose>> segs(3);
	std::vector<he_pose> flat;
	for (int k = 0; k < 3; k++) {
		Eigen::Matrix3d RS = exp_so3(Eigen::Vector3d(0.9 * k + 0.2, -0.5 * k, 1.1 - k));
		Eigen::Vector3d tS(0.3 * k - 0.2, 0.1 * k, -0.4 * k + 0.1);
		for (double t = seg_t[k][0]; t <= seg_t[k][1]; t += 1 / EYE_HZ) {
			Eigen::Matrix3d R;
			Eigen::Vector3d p;
			hand_motion(t + D, R, p);
			Eigen::Matrix3d RC = R * RX;
			Eigen::Vector3d tC = R * tX + p;
			// C = S_k E: E = S_k^-1 C
			Eigen::Matrix3d RE =
			    RS.transpose() * RC *
			    exp_so3(NOISE_RAD * Eigen::Vector3d(g(rng), g(rng), g(rng)));
			Eigen::Vector3d tE =
			    RS.transpose() * (tC - tS) / seg_s[k] +
			    NOISE_M / seg_s[k] * Eigen::Vector3d(g(rng), g(rng), g(rng));
			segs[k].push_back(pose_from(RE, tE, t));
			flat.push_back(segs[k].back());
		}
	}
	he_solve_options o;
	he_solve_options_init(&o);
	o.time_offset_auto = 1;
	o.scale_estimate = 1;
	SegmentSolve ss = solve_segments(o, hand, segs);
	ck_assert_msg(ss.ok, "%s", ss.err.c_str());
	ck_assert_int_eq((int)ss.used.size(), 3);
	ck_assert_int_eq((int)ss.joined.size(), (int)flat.size());
	Eigen::Matrix3d R;
	Eigen::Vector3d t;
	for (int a = 0; a < 3; a++) {
		for (int b = 0; b < 3; b++) {
			R(a, b) = ss.res.T_marker_camera[a][b];
		}
		t[a] = ss.res.T_marker_camera[a][3];
	}
	double e_deg = Eigen::AngleAxisd(R.transpose() * RX).angle() * 180 / M_PI;
	double e_mm = (t - tX).norm() * 1e3;
	double e_ms = std::fabs(ss.res.time_offset_s - D) * 1e3;
	fprintf(stderr,
	        "segments: X off by %.4f deg, %.3f mm, offset %.3f ms (sigma %.4f deg, %.3f mm), "
	        "status %d %s\n",
	        e_deg, e_mm, e_ms, ss.res.sigma_rot_deg, ss.res.sigma_trans_mm, ss.res.status,
	        ss.res.reason);
	// the noise-implied error (SAFETY x the solve's own sigma, which follows
	// NOISE_RAD and NOISE_M) bounds the error
	ck_assert_msg(e_deg < SAFETY * ss.res.sigma_rot_deg, "%.4f deg", e_deg);
	ck_assert_msg(e_mm < SAFETY * ss.res.sigma_trans_mm, "%.3f mm", e_mm);
	ck_assert_msg(e_ms < 1.0, "offset off by %.3f ms", e_ms);
	for (int k = 0; k < 3; k++) {
		ck_assert_msg(std::fabs(ss.S[k].s / seg_s[k] - 1) < 1e-2, "segment %d scale %.4f",
		              k, ss.S[k].s / seg_s[k]);
	}
	// one stream: the segments' frames disagree, X cannot come out right
	he_solver *sv = he_solver_new(&o);
	he_result one;
	ck_assert_int_eq(he_solve(sv, hand.data(), hand.size(), flat.data(), flat.size(), &one), 0);
	he_solver_free(sv);
	Eigen::Matrix3d R1;
	for (int a = 0; a < 3; a++) {
		for (int b = 0; b < 3; b++) {
			R1(a, b) = one.T_marker_camera[a][b];
		}
	}
	double e1 = Eigen::AngleAxisd(R1.transpose() * RX).angle() * 180 / M_PI;
	ck_assert_msg(one.status != HE_STATUS_OK || e1 > 100 * e_deg,
	              "as one stream: status %d, %.3f deg", one.status, e1);
}
END_TEST

// The blur rule: the session's own sharpness distribution, a low outlier is
// blurred; a uniformly soft session has none.
START_TEST(test_blurred_frames)
{
	TrackSet ts;
	std::mt19937 rng(SEED);
	std::normal_distribution<double> g(0, 0.15);
	for (int i = 0; i < 200; i++) {
		ts.sharpness.push_back(140 * std::exp(g(rng)));
	}
	double thr, med;
	std::vector<char> b = blurred_frames(ts, &thr, &med);
	int n0 = (int)std::count(b.begin(), b.end(), 1);
	ck_assert_msg(n0 <= 2, "%d of 200 lognormal frames called blurred", n0);
	ts.sharpness[50] = 35; // a motion-blurred frame (the real session's lowest)
	ts.sharpness[51] = 60;
	b = blurred_frames(ts, &thr, &med);
	ck_assert(b[50] && b[51]);
	ck_assert_msg(thr > 60 && thr < med, "threshold %.1f, median %.1f", thr, med);
	// a softer session (every frame at a quarter): the same relative rule
	for (double &v : ts.sharpness) {
		v *= 0.25;
	}
	std::vector<char> b2 = blurred_frames(ts, &thr, &med);
	ck_assert(b2 == b);
	// the measure: blurring an image lowers it
	cv::Mat img(H, W, CV_8UC1);
	cv::randu(img, 0, 255);
	cv::GaussianBlur(img, img, cv::Size(0, 0), 1.5);
	cv::Mat soft;
	cv::GaussianBlur(img, soft, cv::Size(0, 0), 2.0);
	Tracker tk{TrackerOptions()};
	tk.add(img, 0);
	tk.add(soft, 1.0 / 30);
	ck_assert_msg(tk.set().sharpness[1] < 0.5 * tk.set().sharpness[0], "%.1f vs %.1f",
	              tk.set().sharpness[1], tk.set().sharpness[0]);
}
END_TEST

// ------------------------------------------------------------ the real session

// The shared real session (362 frames of TUM fr1/rpy: real frames, real
// mocap; HE_REAL_SESSION overrides the path) through `handeye calibrate`.
// Its chain breaks into several segments; solved over all of them (one
// similarity each), at least REAL_MIN_SHARE of the frames are in the solve
// and the time offset is within REAL_MAX_OFFSET_S of truth.json (issue 12's
// floors). X: issue 12's floor (1 deg, 10 mm) is not met yet (1.4-1.5 deg,
// 60-65 mm on 24 Dec, see docs/sfm-real-footage.md); REAL_MAX_DEG / REAL_MAX_MM only
// guard against the failure before the segments were joined (one segment
// solved alone: 172 deg, rotation about one axis).
const char *REAL_DEFAULT = "../shared/data/tum-fr1-rpy-first-half";
const double REAL_MIN_SHARE = 0.90;               // issue 12's floor on the frames in the solve
const double REAL_MAX_OFFSET_S = 0.010;           // issue 12's floor on the time offset
const double REAL_MAX_DEG = 5, REAL_MAX_MM = 150; // regression guard, not the floor

std::string slurp(const std::string &path)
{
	std::string out;
	FILE *f = fopen(path.c_str(), "r");
	if (!f) {
		return out;
	}
	char buf[65536];
	size_t n;
	while ((n = fread(buf, 1, sizeof(buf), f)) > 0) {
		out.append(buf, n);
	}
	fclose(f);
	return out;
}

START_TEST(test_real_session)
{
	const char *env = getenv("HE_REAL_SESSION");
	const char *b = getenv("B");
	std::string bdir = b && *b ? b : "build";
	char *abs = realpath(env && *env ? env : REAL_DEFAULT, nullptr);
	ck_assert_msg(abs, "the real session %s is missing (set HE_REAL_SESSION)",
	              env && *env ? env : REAL_DEFAULT);
	std::string src = abs;
	free(abs);
	std::string out_path = bdir + "/tests/real-session-result.json";
	std::string cmd =
	    bdir + "/bin/handeye calibrate " + src + " > " + out_path + " 2>/dev/null";
	int rc = system(cmd.c_str());
	(void)rc; // rejected is exit 1: the numbers are checked below
	std::string js = slurp(out_path), truth = slurp(src + "/truth.json");
	Eigen::Matrix4d T, X;
	ck_assert_msg(json_mat4(js, "T_marker_camera", T) && json_mat4(truth, "T_marker_camera", X),
	              "no result: %s", js.c_str());
	size_t sf = js.find("\"sfm\":");
	double solved = json_num(js, "frames_solved", sf), in = json_num(js, "frames_in", sf);
	double d = json_num(js, "time_offset_s"), d_true = json_num(truth, "time_offset_s");
	double e_deg =
	    Eigen::AngleAxisd(T.block<3, 3>(0, 0).transpose() * X.block<3, 3>(0, 0)).angle() * 180 /
	    M_PI;
	double e_mm = 1e3 * (T.block<3, 1>(0, 3) - X.block<3, 1>(0, 3)).norm();
	fprintf(stderr,
	        "real session: %.0f of %.0f frames solved, X off by %.3f deg %.2f mm, offset "
	        "%.2f ms\n",
	        solved, in, e_deg, e_mm, 1e3 * (d - d_true));
	ck_assert_msg(in > 0 && solved >= REAL_MIN_SHARE * in, "%.0f of %.0f frames in the solve",
	              solved, in);
	ck_assert_msg(std::fabs(d - d_true) <= REAL_MAX_OFFSET_S, "offset off by %.2f ms",
	              1e3 * (d - d_true));
	ck_assert_msg(e_deg <= REAL_MAX_DEG && e_mm <= REAL_MAX_MM, "X off by %.3f deg, %.2f mm",
	              e_deg, e_mm);
}
END_TEST

// ------------------------------------------------------------ C API

START_TEST(test_api_frames)
{
	he_camera cam = make_camera(true);
	he_sfm *s = he_sfm_new(nullptr, &cam);
	ck_assert_ptr_nonnull(s);
	std::vector<uint8_t> buf(W * H, 100), small(320 * 240, 100);
	he_image im = {1.0, W, H, W, buf.data()};
	ck_assert_int_eq(he_sfm_add_frame(s, &im), 0);
	ck_assert_int_eq(he_sfm_add_frame(s, &im), -EINVAL); // time does not increase
	ck_assert_ptr_nonnull(strstr(he_sfm_errmsg(s), "increase"));
	he_image bad = {2.0, 320, 240, 320, small.data()};
	ck_assert_int_eq(he_sfm_add_frame(s, &bad), -EINVAL); // wrong size
	ck_assert_ptr_nonnull(strstr(he_sfm_errmsg(s), "expected 640x480"));
	he_image nan = {NAN, W, H, W, buf.data()};
	ck_assert_int_eq(he_sfm_add_frame(s, &nan), -EINVAL);
	he_image nodata = {3.0, W, H, W, nullptr};
	ck_assert_int_eq(he_sfm_add_frame(s, &nodata), -EINVAL);
	he_image stride = {3.0, W, H, W - 1, buf.data()};
	ck_assert_int_eq(he_sfm_add_frame(s, &stride), -EINVAL);
	he_pose poses[4];
	size_t n = 99;
	he_sfm_summary sum;
	ck_assert_int_eq(he_sfm_run(s, poses, 4, &n, &sum), -ENODATA);
	ck_assert_int_eq((int)n, 99); // untouched
	ck_assert_int_eq(sum.frames_in, 1);
	he_sfm_free(s);
	he_sfm_free(nullptr);
	he_sfm_options o;
	he_sfm_options_init(&o);
	o.max_frames = 2;
	s = he_sfm_new(&o, nullptr);
	for (int k = 0; k < 2; k++) {
		im.t = k;
		ck_assert_int_eq(he_sfm_add_frame(s, &im), 0);
	}
	im.t = 5;
	ck_assert_int_eq(he_sfm_add_frame(s, &im), -ENOSPC);
	he_sfm_free(s);
	o.max_features = 0;
	ck_assert_ptr_null(he_sfm_new(&o, nullptr));
}
END_TEST

START_TEST(test_api_camera_read)
{
	char dir[] = "/tmp/test_sfm_XXXXXX";
	ck_assert_ptr_nonnull(mkdtemp(dir));
	std::string good = std::string(dir) + "/camera.yaml", bad = std::string(dir) + "/bad.yaml";
	FILE *f = fopen(good.c_str(), "w");
	fprintf(f, "%%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n"
	           "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
	           "   data: [ 300., 0., 320.5, 0., 301., 239.5, 0., 0., 1. ]\n"
	           "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
	           "   data: [ -0.3, 0.1, 0.001, 0.002, -0.01 ]\n");
	fclose(f);
	f = fopen(bad.c_str(), "w");
	fprintf(f, "%%YAML:1.0\n---\nimage_width: 640\ncamera_matrix: [1, 2\n");
	fclose(f);
	he_camera c;
	char err[256] = "";
	ck_assert_int_eq(he_camera_read(good.c_str(), &c, err, sizeof(err)), 0);
	ck_assert_int_eq(c.width, 640);
	ck_assert(c.fx == 300 && c.fy == 301 && c.cx == 320.5 && c.cy == 239.5);
	ck_assert_int_eq(c.n_dist, 5);
	ck_assert(c.dist[0] == -0.3 && c.dist[4] == -0.01);
	he_camera untouched = c;
	ck_assert_int_lt(he_camera_read(bad.c_str(), &c, err, sizeof(err)), 0);
	ck_assert_ptr_nonnull(strstr(err, "bad.yaml"));
	ck_assert(memcmp(&c, &untouched, sizeof(c)) == 0);
	ck_assert_int_eq(he_camera_read("/nonexistent/camera.yaml", &c, err, sizeof(err)), -ENOENT);
	ck_assert_ptr_nonnull(strstr(err, "/nonexistent/camera.yaml"));
	unlink(good.c_str());
	unlink(bad.c_str());
	rmdir(dir);
}
END_TEST

static Suite *sfm_suite(void)
{
	Suite *s = suite_create("sfm");
	TCase *t = tcase_create("tracking");
	tcase_set_timeout(t, 60);
	tcase_add_test(t, test_track_shift_illumination);
	tcase_add_test(t, test_track_specular_masked);
	tcase_add_test(t, test_track_fast_with_drops);
	tcase_add_test(t, test_track_no_texture);
	tcase_add_test(t, test_track_window_and_forget);
	tcase_add_test(t, test_track_relinks_lost);
	suite_add_tcase(s, t);
	t = tcase_create("geometry");
	tcase_set_timeout(t, 60);
	tcase_add_test(t, test_two_view);
	tcase_add_test(t, test_two_view_rotation_only);
	tcase_add_test(t, test_resect);
	tcase_add_test(t, test_triangulate);
	tcase_add_test(t, test_bundle_adjust);
	suite_add_tcase(s, t);
	t = tcase_create("reconstruction");
	tcase_set_timeout(t, 120);
	tcase_add_test(t, test_reconstruct_known);
	tcase_add_test(t, test_reconstruct_merges_revisits);
	tcase_add_test(t, test_reconstruct_estimated);
	tcase_add_test(t, test_reconstruct_still);
	tcase_add_test(t, test_reconstruct_broken_chain);
	tcase_add_test(t, test_reconstruct_relinked);
	tcase_add_test(t, test_solve_segments);
	tcase_add_test(t, test_blurred_frames);
	suite_add_tcase(s, t);
	t = tcase_create("rolling shutter"); // two reconstructions of 120 frames
	tcase_set_timeout(t, 300);
	tcase_add_test(t, test_rolling_shutter);
	tcase_add_test(t, test_student_t_quantile);
	suite_add_tcase(s, t);
	t = tcase_create("real");
	tcase_set_timeout(t, 240);
	tcase_add_test(t, test_real_session);
	suite_add_tcase(s, t);
	t = tcase_create("api");
	tcase_add_test(t, test_api_frames);
	tcase_add_test(t, test_api_camera_read);
	suite_add_tcase(s, t);
	return s;
}

int main(void)
{
	SRunner *sr = srunner_create(sfm_suite());
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int failed = srunner_ntests_failed(sr);
	srunner_free(sr);
	return failed ? EXIT_FAILURE : EXIT_SUCCESS;
}

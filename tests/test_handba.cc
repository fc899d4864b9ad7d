// test_handba.cc: Check suite of the tracker-aided bundle adjustment
// (solver/sfm/handba.cc: hand_bundle, pose_stream_noise, stamp_jitter) on
// synthetic scenes with known truth.
//
// The scene: a tracked marker moving with pivots and roll, the camera at
// X_true from it, surface points 4-9 cm in front of the camera, each seen
// by a track over the frames where it projects inside the image, pixel
// noise NOISE_PX. The "SfM" handed to hand_bundle is the truth in a scaled,
// rotated world with per-camera orientation errors (what an SfM delivers);
// the start X0 is off by START_DEG / START_MM. The adjustment must land
// within K_SIGMA of its own sigma of the truth (a 3-dof error beyond 4
// sigma of its trace has probability < 0.1 %), closer than it started, with
// a sigma that is not vacuous (< SIGMA_MAX_DEG), the scale within 1 % and
// the pixel noise found within 20 %.
#include <Eigen/Geometry>
#include <check.h>
#include <cmath>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <sstream>
#include <unistd.h>

#include "handeye.h"
#include "sim/session.hh"

#include "sfm/sfm.hh"

using he::sfm::Cam;
using he::sfm::HandBAOptions;
using he::sfm::HandBAResult;
using he::sfm::Recon;
using he::sfm::Track;
using he::sfm::TrackSet;
using he::sfm::Twist;

namespace
{

const int W = 640, H = 480;
const double F = 400;
const int FRAMES = 60;
const double FPS = 30;
const double NOISE_PX = 0.5;
const double SFM_ROT_ERR_DEG = 0.2; // orientation error per SfM camera
const double START_DEG = 0.5, START_MM = 2;
const double K_SIGMA = 4;
const double SIGMA_MAX_DEG = 0.3;
const double WORLD_SCALE = 37.0; // SfM units per metre

Eigen::Isometry3d pose(const Eigen::Vector3d &aa, const Eigen::Vector3d &t)
{
	Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
	if (aa.norm() > 0) {
		T.linear() = Eigen::AngleAxisd(aa.norm(), aa.normalized()).toRotationMatrix();
	}
	T.translation() = t;
	return T;
}

double rot_deg(const Eigen::Matrix3d &A, const Eigen::Matrix3d &B)
{
	return Eigen::AngleAxisd(A * B.transpose()).angle() * 180 / M_PI;
}

struct Scene {
	Eigen::Isometry3d X; // T_marker_camera
	std::vector<Eigen::Isometry3d> hand;
	std::vector<Twist> twist;
	TrackSet ts;
	Recon r;
};

// Hand poses: pivots of +-12 deg about two axes and a roll, 0.25 m from a point
// that moves by a few cm.
Eigen::Isometry3d hand_at(double t)
{
	Eigen::Vector3d aa(0.21 * std::sin(2.1 * t), 0.21 * std::sin(1.3 * t + 1),
	                   0.3 * std::sin(0.9 * t));
	// the pivot moves too (a pure pivot leaves the camera's distance from it
	// and the scale ambiguous: the scene scales about the pivot unseen)
	Eigen::Vector3d c(0.1 + 0.02 * std::sin(1.7 * t), -0.05 + 0.02 * std::sin(2.3 * t),
	                  1.2 + 0.03 * std::sin(1.1 * t));
	Eigen::Isometry3d piv = pose(aa, c);
	return piv * pose(Eigen::Vector3d::Zero(), Eigen::Vector3d(0, 0, -0.25));
}

// An error the observations share beyond one track and one frame: every
// observation of the frames of time block b (of `blocks` equal blocks) shifted
// by the same d_b ~ N(0, block_px^2) per axis (drawn apart from the scene's
// own draws, so a scene is the same with and without it); shift: added to
// every observation (a principal point off by -shift).
struct Inject {
	double block_px = 0;
	int blocks = 6;
	Eigen::Vector2d shift = Eigen::Vector2d::Zero();
	double readout_s = 0; // rolling shutter: row y seen readout (y - H/2) / H after the frame
};

Scene make_scene(unsigned seed, double hand_noise_deg, const Inject &inj = Inject())
{
	std::mt19937 rng(seed);
	std::normal_distribution<double> g(0, 1);
	std::uniform_real_distribution<double> u(0, 1);
	std::mt19937 rng_b(seed + 1000);
	std::vector<Eigen::Vector2d> d_block(inj.blocks);
	for (Eigen::Vector2d &d : d_block) {
		d = inj.block_px * Eigen::Vector2d(g(rng_b), g(rng_b));
	}
	auto offset = [&](int f) -> Eigen::Vector2d {
		return d_block[f * inj.blocks / FRAMES] + inj.shift;
	};
	Scene s;
	s.X = pose(Eigen::Vector3d(2.9, 0.3, -0.2), Eigen::Vector3d(0.03, -0.02, -0.2));
	std::vector<Eigen::Isometry3d> C(FRAMES);
	for (int i = 0; i < FRAMES; i++) {
		double t = i / FPS;
		Eigen::Isometry3d Hi = hand_at(t);
		C[i] = Hi * s.X;
		// the measured hand: tracker noise
		Eigen::Vector3d n(g(rng), g(rng), g(rng));
		s.hand.push_back(Hi *
		                 pose(n * hand_noise_deg * M_PI / 180, Eigen::Vector3d::Zero()));
		const double h = 1e-4;
		Eigen::Isometry3d D = hand_at(t - h).inverse() * hand_at(t + h);
		Eigen::AngleAxisd w(D.linear());
		Twist v;
		v.head<3>() = w.angle() * w.axis() / (2 * h);
		v.tail<3>() = D.translation() / (2 * h);
		s.twist.push_back(v);
		s.ts.stamps.push_back(t);
	}
	s.ts.width = W;
	s.ts.height = H;
	s.ts.frame_tracks.assign(FRAMES, {});
	std::vector<Eigen::Vector3d> P;
	const int SPAWN_EVERY = 4, SPAWN = 40;
	for (int f0 = 0; f0 < FRAMES; f0 += SPAWN_EVERY) {
		for (int k = 0; k < SPAWN; k++) {
			double z = 0.04 + 0.05 * u(rng);
			Eigen::Vector3d pc((u(rng) * W - W / 2.0) / F * z,
			                   (u(rng) * H - H / 2.0) / F * z, z);
			Eigen::Vector3d Pw = C[f0] * pc;
			Track tr;
			tr.first = f0;
			for (int f = f0; f < FRAMES; f++) {
				Eigen::Vector3d q = C[f].inverse() * Pw;
				// a rolling shutter: the camera at the time of the row the
				// point lands on (fixed point of row and pose, 3 rounds)
				for (int it = 0; it < 3 && inj.readout_s != 0 && q.z() > 0; it++) {
					double row = (F * q.y() / q.z()) / H;
					q = (hand_at(f / FPS + inj.readout_s * row) * s.X)
					        .inverse() *
					    Pw;
				}
				double x = F * q.x() / q.z() + W / 2.0 + NOISE_PX * g(rng);
				double y = F * q.y() / q.z() + H / 2.0 + NOISE_PX * g(rng);
				if (q.z() <= 0 || x < 0 || y < 0 || x > W - 1 || y > H - 1) {
					break;
				}
				Eigen::Vector2d d = offset(f);
				tr.px.push_back(
				    cv::Point2f((float)(x + d.x()), (float)(y + d.y())));
			}
			if (tr.px.size() < 3) {
				continue;
			}
			for (int f = tr.first; f <= tr.last(); f++) {
				s.ts.frame_tracks[f].push_back((int)s.ts.tracks.size());
			}
			s.r.track_point.push_back((int)P.size());
			s.ts.tracks.push_back(tr);
			P.push_back(Pw);
		}
	}
	// the SfM's world: rotated, shifted, WORLD_SCALE units per metre
	Eigen::Isometry3d G =
	    pose(Eigen::Vector3d(1.0, 0.4, -0.7), Eigen::Vector3d(0.2, 0.1, -1.0));
	he_camera cam{};
	cam.width = W;
	cam.height = H;
	cam.fx = cam.fy = F;
	cam.cx = W / 2.0;
	cam.cy = H / 2.0;
	s.r.intr = he::sfm::intrinsics_known(cam);
	for (int i = 0; i < FRAMES; i++) {
		Eigen::Isometry3d E = G * C[i]; // world <- camera, metres
		Eigen::Vector3d n(g(rng), g(rng), g(rng));
		E.linear() =
		    E.linear() *
		    pose(n * SFM_ROT_ERR_DEG * M_PI / 180, Eigen::Vector3d::Zero()).linear();
		E.translation() *= WORLD_SCALE;
		s.r.cams.push_back(he::sfm::cam_from_Rt(E.linear().transpose(),
		                                        -E.linear().transpose() * E.translation()));
		s.r.registered.push_back(1);
	}
	for (const Eigen::Vector3d &p : P) {
		s.r.points.push_back(WORLD_SCALE * (G * p));
	}
	s.r.n_registered = FRAMES;
	return s;
}

HandBAResult run(const Scene &s, const Eigen::Isometry3d &X0, double hand_noise_deg,
                 double pp_sigma_px = 0, double readout_sigma_s = 0)
{
	HandBAOptions o;
	o.pp_sigma_px = pp_sigma_px;
	o.readout_sigma_s = readout_sigma_s;
	o.hand_sigma_rot_rad = std::max(hand_noise_deg, 1e-3) * M_PI / 180;
	o.hand_sigma_pos_m = 1e-6;
	o.frame_sigma_s = 1e-5;
	std::vector<char> has(FRAMES, 1);
	return he::sfm::hand_bundle(s.ts, s.r, has, s.hand, s.twist, X0, 1 / WORLD_SCALE, o);
}

} // namespace

// From a start half a degree and 2 mm off, to the truth within its sigma.
START_TEST(test_hand_bundle_recovers_X)
{
	for (unsigned seed = 1; seed <= 3; seed++) {
		for (double hn : {0.0, 0.05}) {
			Scene s = make_scene(seed, hn);
			Eigen::Isometry3d X0 = s.X * pose(Eigen::Vector3d(1, 1, 0).normalized() *
			                                      START_DEG * M_PI / 180,
			                                  Eigen::Vector3d(START_MM, 0, 0) * 1e-3);
			HandBAResult b = run(s, X0, hn);
			ck_assert_msg(b.ok, "seed %u: %s", seed, b.why.c_str());
			double er = rot_deg(b.X.linear(), s.X.linear());
			double et = (b.X.translation() - s.X.translation()).norm() * 1e3;
			double sr = std::sqrt(b.cov_X.topLeftCorner<3, 3>().trace()) * 180 / M_PI;
			double st = std::sqrt(b.cov_X.bottomRightCorner<3, 3>().trace()) * 1e3;
			fprintf(
			    stderr,
			    "hand_bundle seed %u noise %.2f: %.4f deg (sigma %.4f), %.3f mm (sigma "
			    "%.3f), scale %.4f, %d obs, %.2f px\n",
			    seed, hn, er, sr, et, st, b.scale * WORLD_SCALE, b.observations,
			    b.sigma_px);
			ck_assert_msg(er < K_SIGMA * sr, "rotation %.4f deg, sigma %.4f", er, sr);
			ck_assert_msg(er < START_DEG && et < START_MM, "no better than the start");
			ck_assert_msg(et < K_SIGMA * st, "translation %.3f mm, sigma %.3f", et, st);
			ck_assert_msg(sr > 0 && sr < SIGMA_MAX_DEG, "sigma %.4f deg", sr);
			ck_assert_msg(std::fabs(b.scale * WORLD_SCALE - 1) < 0.01, "scale %.4f",
			              b.scale * WORLD_SCALE);
			ck_assert_msg(std::fabs(b.sigma_px - NOISE_PX) < 0.2 * NOISE_PX,
			              "noise %.3f px", b.sigma_px);
		}
	}
}
END_TEST

void z_of(const HandBAResult &b, const Scene &s, const Eigen::Matrix<double, 6, 6> &cov, double &zr,
          double &zt);

// A rolling shutter of READOUT_S (the scene turns by up to ~35 deg/s, 1 deg
// during a readout): with the readout free (a prior of half a frame, from 0)
// the readout is found within 3 ms and X within K_SIGMA of its sigma; held
// at 0, X is off by more than twice as many sigmas on average (the honest
// sigma widens with the misfit, so the held one is wrong but not absurd:
// 1.3-3.1 sigma measured, against 0.4-1.0 free). The global-shutter scene with
// the readout free finds it within 3 ms of 0 and X within K_SIGMA.
START_TEST(test_hand_bundle_rolling_shutter)
{
	const double READOUT_S = 0.03, PRIOR_S = 0.5 / FPS, TOL_S = 0.003;
	double z_held = 0, z_free = 0;
	for (unsigned seed = 1; seed <= 3; seed++) {
		Inject inj;
		inj.readout_s = READOUT_S;
		Scene s = make_scene(seed, 0.0, inj);
		HandBAResult held = run(s, s.X, 0.0);
		HandBAResult b = run(s, s.X, 0.0, 0, PRIOR_S);
		ck_assert_msg(held.ok && b.ok, "seed %u: %s %s", seed, held.why.c_str(),
		              b.why.c_str());
		double zr, zt, hr, ht;
		z_of(b, s, b.cov_X, zr, zt);
		z_of(held, s, held.cov_X, hr, ht);
		fprintf(stderr,
		        "rolling shutter seed %u: readout %.2f ms (truth %.0f), err/sigma %.2f "
		        "%.2f; readout held at 0: %.2f %.2f, %.2f px\n",
		        seed, b.readout_s * 1e3, READOUT_S * 1e3, zr, zt, hr, ht, held.sigma_px);
		ck_assert_msg(std::fabs(b.readout_s - READOUT_S) < TOL_S, "readout %.2f ms",
		              b.readout_s * 1e3);
		ck_assert_msg(zr < K_SIGMA && zt < K_SIGMA, "err/sigma %.2f %.2f", zr, zt);
		z_held += hr + ht;
		z_free += zr + zt;
		Scene g = make_scene(seed, 0.0);
		HandBAResult bg = run(g, g.X, 0.0, 0, PRIOR_S);
		ck_assert_msg(bg.ok, "seed %u: %s", seed, bg.why.c_str());
		z_of(bg, g, bg.cov_X, zr, zt);
		fprintf(stderr, "global shutter seed %u: readout %.2f ms, err/sigma %.2f %.2f\n",
		        seed, bg.readout_s * 1e3, zr, zt);
		ck_assert_msg(std::fabs(bg.readout_s) < TOL_S, "readout %.2f ms",
		              bg.readout_s * 1e3);
		ck_assert_msg(zr < K_SIGMA && zt < K_SIGMA, "err/sigma %.2f %.2f", zr, zt);
	}
	ck_assert_msg(z_held > 2 * z_free, "held readout: err/sigma %.2f, free %.2f (sums)", z_held,
	              z_free);
}
END_TEST

// err / sigma of X's rotation (deg) and translation (mm) against cov.
void z_of(const HandBAResult &b, const Scene &s, const Eigen::Matrix<double, 6, 6> &cov, double &zr,
          double &zt)
{
	double er = rot_deg(b.X.linear(), s.X.linear());
	double et = (b.X.translation() - s.X.translation()).norm() * 1e3;
	zr = er / (std::sqrt(cov.topLeftCorner<3, 3>().trace()) * 180 / M_PI);
	zt = et / (std::sqrt(cov.bottomRightCorner<3, 3>().trace()) * 1e3);
}

// Under ASan+UBSan (make asan, __SANITIZE_ADDRESS__) the re-solves run about
// 10x slower (the whole suite 892 s against 91 s, 25 Dec): the sigma cases
// run 3 seeds there and check each seed's result, and their statistics over
// the 10 seeds (the RMS bounds below) are the plain build's to check.
#if defined(__SANITIZE_ADDRESS__)
const int SIGMA_SEEDS = 3;
const bool SIGMA_STATISTICS = false;
#else
const int SIGMA_SEEDS = 10;
const bool SIGMA_STATISTICS = true;
#endif

// An error shared by all observations of a time block (a second of frames,
// across all tracks: what the SfM shares across tracks and neighbouring
// frames): the covariance clustered by track and frame misses it, the one
// clustered by time block covers it (docs/sigma.md). An honest sigma has
// E[(err/sigma)^2] = 1; over 2 x SIGMA_SEEDS values of about 3 degrees of
// freedom each (var of err^2/sigma^2 about 2/3, plus the block estimate's own
// spread with blocks - 1 = 5 dof: about 2/5) the RMS lies within [0.6, 1.5]
// at 3 standard errors; the frame-clustered one is off by about the square
// root of the frames tied per block (10), so beyond 2.
START_TEST(test_sigma_covers_block_correlated_error)
{
	double zz_new = 0, zz_old = 0;
	int n = 0;
	for (unsigned seed = 1; seed <= SIGMA_SEEDS; seed++) {
		Inject inj;
		inj.block_px = 2 * NOISE_PX;
		Scene s = make_scene(seed, 0.0, inj);
		HandBAResult b = run(s, s.X, 0.0);
		ck_assert_msg(b.ok, "seed %u: %s", seed, b.why.c_str());
		double zr, zt, or_, ot;
		z_of(b, s, b.cov_X, zr, zt);
		z_of(b, s, b.cov_X_frames, or_, ot);
		fprintf(
		    stderr,
		    "block error seed %u: %d blocks, err/sigma %.2f %.2f (by frame %.2f %.2f)\n",
		    seed, b.time_blocks, zr, zt, or_, ot);
		zz_new += zr * zr + zt * zt;
		zz_old += or_ * or_ + ot * ot;
		n += 2;
	}
	double rms_new = std::sqrt(zz_new / n), rms_old = std::sqrt(zz_old / n);
	fprintf(stderr, "block error: RMS(err/sigma) %.2f, by track and frame %.2f\n", rms_new,
	        rms_old);
	if (SIGMA_STATISTICS) {
		ck_assert_msg(rms_new > 0.6 && rms_new < 1.5, "RMS(err/sigma) %.2f", rms_new);
		ck_assert_msg(rms_old > 2, "the frame-clustered sigma covered it (%.2f): no test",
		              rms_old);
	}
}
END_TEST

// Without a shared error the published sigma must not fall below the track x
// frame one (by construction) and stays honest or conservative. The jackknife
// is conservative (Efron & Stein 1981: its variance estimate is biased
// upward, the more the blocks' leverages differ); on this 2-s, 60-frame
// scene, blocks of 0.25-0.5 s see very different motion, and sigma comes out
// about 1.6 x the frame-clustered one (measured; docs/sigma.md). The bound
// guards against more: at most 2 x on average, and RMS(err/sigma) not below
// 0.4 (nor above the 1.5 of an honest one at 3 standard errors).
START_TEST(test_sigma_without_shared_error)
{
	double ratio = 0, zz = 0;
	int n = 0;
	for (unsigned seed = 1; seed <= SIGMA_SEEDS; seed++) {
		Scene s = make_scene(seed, 0.05);
		HandBAResult b = run(s, s.X, 0.05);
		ck_assert_msg(b.ok, "seed %u: %s", seed, b.why.c_str());
		double r = std::sqrt(b.cov_X.topLeftCorner<3, 3>().trace() /
		                     b.cov_X_frames.topLeftCorner<3, 3>().trace());
		ck_assert_msg(r >= 1 - 1e-9, "below the frame-clustered sigma: %.3f", r);
		ratio += r;
		double zr, zt;
		z_of(b, s, b.cov_X, zr, zt);
		zz += zr * zr + zt * zt;
		n += 2;
	}
	ratio /= SIGMA_SEEDS;
	double rms = std::sqrt(zz / n);
	fprintf(stderr, "no shared error: sigma / by-frame sigma %.3f, RMS(err/sigma) %.2f\n",
	        ratio, rms);
	if (SIGMA_STATISTICS) {
		ck_assert_msg(ratio < 2, "sigma %.2f x the frame-clustered one", ratio);
		ck_assert_msg(rms > 0.4 && rms < 1.5, "RMS(err/sigma) %.2f", rms);
	}
}
END_TEST

// The principal point's term is X's sensitivity to it: against re-solves with
// every observation shifted by +-D px in x and in y (central differences), the
// variance it adds agrees within 15 %.
START_TEST(test_principal_point_sensitivity)
{
	const double D = 2, TOL = 3;
	Scene s0 = make_scene(2, 0.05);
	HandBAResult b = run(s0, s0.X, 0.05, TOL);
	ck_assert_msg(b.ok, "%s", b.why.c_str());
	double vr = 0, vt = 0;
	for (int ax = 0; ax < 2; ax++) {
		Eigen::Vector3d dr[2], dt[2];
		for (int sg = 0; sg < 2; sg++) {
			Inject inj;
			inj.shift[ax] = sg ? D : -D;
			Scene s = make_scene(2, 0.05, inj);
			HandBAResult c = run(s, s0.X, 0.05);
			ck_assert_msg(c.ok, "%s", c.why.c_str());
			Eigen::AngleAxisd a(b.X.linear().transpose() * c.X.linear());
			dr[sg] = a.angle() * a.axis();
			dt[sg] = c.X.translation() - b.X.translation();
		}
		// per pixel of principal point, times its sigma
		vr += ((dr[1] - dr[0]) / (2 * D) * TOL).squaredNorm();
		vt += ((dt[1] - dt[0]) / (2 * D) * TOL).squaredNorm();
	}
	double pr = b.cov_X_pp.topLeftCorner<3, 3>().trace(),
	       pt = b.cov_X_pp.bottomRightCorner<3, 3>().trace();
	fprintf(stderr, "principal point: %.4f deg %.3f mm (re-solves %.4f deg %.3f mm)\n",
	        std::sqrt(pr) * 180 / M_PI, std::sqrt(pt) * 1e3, std::sqrt(vr) * 180 / M_PI,
	        std::sqrt(vt) * 1e3);
	ck_assert_msg(std::fabs(std::sqrt(pr / vr) - 1) < 0.15, "rotation %.4g vs %.4g", pr, vr);
	ck_assert_msg(std::fabs(std::sqrt(pt / vt) - 1) < 0.15, "translation %.4g vs %.4g", pt, vt);
	// and it is in cov_X
	ck_assert((b.cov_X - b.cov_X_pp - b.cov_X_frames).diagonal().minCoeff() > -1e-15);
}
END_TEST

// Too few frames tied to the tracker: refused with a reason.
START_TEST(test_hand_bundle_refuses_without_hand)
{
	Scene s = make_scene(1, 0);
	HandBAOptions o;
	std::vector<char> has(FRAMES, 0);
	for (int i = 0; i < 5; i++) {
		has[i] = 1;
	}
	HandBAResult b = he::sfm::hand_bundle(s.ts, s.r, has, s.hand, s.twist, s.X, 1, o);
	ck_assert(!b.ok);
	ck_assert(!b.why.empty());
}
END_TEST

// The noise of a 60 Hz pose stream from its second differences.
START_TEST(test_pose_stream_noise)
{
	std::mt19937 rng(7);
	std::normal_distribution<double> g(0, 1);
	const double SR_DEG = 0.05, SP_MM = 0.1, RATE = 60;
	std::vector<he_pose> p;
	for (int i = 0; i < 600; i++) {
		double t = i / RATE;
		Eigen::Isometry3d Hi = hand_at(t);
		Eigen::Vector3d n(g(rng), g(rng), g(rng)), m(g(rng), g(rng), g(rng));
		Hi = Hi * pose(n * SR_DEG * M_PI / 180, Eigen::Vector3d::Zero());
		Hi.translation() += m * SP_MM * 1e-3;
		Eigen::Quaterniond q(Hi.linear());
		he_pose hp;
		hp.t = t;
		for (int k = 0; k < 3; k++) {
			hp.p[k] = Hi.translation()[k];
		}
		hp.q[0] = q.w();
		hp.q[1] = q.x();
		hp.q[2] = q.y();
		hp.q[3] = q.z();
		p.push_back(hp);
	}
	double sr = 0, sp = 0;
	he::sfm::pose_stream_noise(p.data(), p.size(), 0.1, sr, sp);
	ck_assert_msg(std::fabs(sr * 180 / M_PI / SR_DEG - 1) < 0.15, "rot %.4f deg",
	              sr * 180 / M_PI);
	ck_assert_msg(std::fabs(sp * 1e3 / SP_MM - 1) < 0.15, "pos %.4f mm", sp * 1e3);
	he::sfm::pose_stream_noise(p.data(), 3, 0.1, sr, sp);
	ck_assert(sr == 0 && sp == 0);
}
END_TEST

// Frame stamp jitter from the intervals, drops (double intervals) ignored.
START_TEST(test_stamp_jitter)
{
	std::mt19937 rng(3);
	std::normal_distribution<double> g(0, 1);
	const double J = 0.0005;
	std::vector<double> t;
	for (int i = 0; i < 400; i++) {
		if (i % 50 == 7) {
			continue; // a dropped frame
		}
		t.push_back(i / 30.0 + J * g(rng));
	}
	double j = he::sfm::stamp_jitter(t);
	ck_assert_msg(std::fabs(j / J - 1) < 0.2, "jitter %.3f ms", j * 1e3);
	ck_assert(he::sfm::stamp_jitter(std::vector<double>{0, 1, 2}) == 0);
}
END_TEST

// The C API on a rendered session: he_sfm_run, he_solve, then
// he_sfm_refine applies (refined, status kept); a solve result whose X is
// turned by WRONG_DEG (what a distorted SfM does to the solve) is not
// replaced, and an ok status becomes rejected with the disagreement as the
// reason; bad arguments and a handle without a reconstruction are refused.
START_TEST(test_refine_api)
{
	const double WRONG_DEG = 3;
	char tmpl[] = "/tmp/test_handba_XXXXXX";
	ck_assert_ptr_nonnull(mkdtemp(tmpl));
	std::string dir = std::string(tmpl) + "/s";
	he::sim::SessionOptions so;
	so.seed = 3;
	so.frames = 75;
	so.motion = he::sim::MotionKind::free;
	std::string err;
	he::sim::SessionSummary sum;
	ck_assert_msg(he::sim::write_session(dir, so, &sum, &err) == 0, "%s", err.c_str());
	he_camera cam;
	char e[256];
	ck_assert_int_eq(he_camera_read((dir + "/camera.yaml").c_str(), &cam, e, sizeof(e)), 0);
	he_pose *hand = nullptr;
	size_t n_hand = 0, dropped = 0;
	ck_assert_int_eq(
	    he_tum_read((dir + "/hand.tum").c_str(), &hand, &n_hand, &dropped, e, sizeof(e)), 0);
	he_sfm *sfm = he_sfm_new(nullptr, &cam);
	ck_assert_ptr_nonnull(sfm);
	he_result r{};
	ck_assert_int_eq(he_sfm_refine(sfm, hand, n_hand, 0.1, &r), -ENODATA);
	ck_assert_int_eq(he_sfm_refine(nullptr, hand, n_hand, 0.1, &r), -EINVAL);
	ck_assert_int_eq(he_sfm_refine(sfm, hand, n_hand, 0, &r), -EINVAL);
	std::ifstream rgb(dir + "/rgb.txt");
	std::string line;
	while (std::getline(rgb, line)) {
		if (line.empty() || line[0] == '#') {
			continue;
		}
		std::istringstream ls(line);
		double t;
		std::string path;
		ls >> t >> path;
		cv::Mat bgr = cv::imread(dir + "/" + path), red;
		ck_assert(!bgr.empty());
		cv::extractChannel(bgr, red, 2);
		he_image im{t, red.cols, red.rows, (int)red.step, red.data};
		ck_assert_int_eq(he_sfm_add_frame(sfm, &im), 0);
	}
	std::vector<he_pose> eye(so.frames);
	size_t n_eye = 0;
	ck_assert_int_eq(he_sfm_run(sfm, eye.data(), eye.size(), &n_eye, nullptr), 0);
	he_solve_options o;
	he_solve_options_init(&o);
	he_solver *sv = he_solver_new(&o);
	ck_assert_int_eq(he_solve(sv, hand, n_hand, eye.data(), n_eye, &r), 0);
	he_solver_free(sv);
	ck_assert_msg(r.status == HE_STATUS_OK, "%s", r.reason);
	he_result wrong = r;
	ck_assert_int_eq(he_sfm_refine(sfm, hand, n_hand, 0.1, &r), 0);
	ck_assert_msg(r.refined == 1, "%s", r.refine_note);
	ck_assert_int_eq(r.status, HE_STATUS_OK);
	ck_assert(r.refine_frames >= 10 && r.refine_observations > 0 && r.sigma_rot_deg > 0);
	// X turned by WRONG_DEG about its own x axis
	Eigen::Matrix3d R;
	for (int a = 0; a < 3; a++) {
		for (int b = 0; b < 3; b++) {
			R(a, b) = wrong.T_marker_camera[a][b];
		}
	}
	R = R *
	    Eigen::AngleAxisd(WRONG_DEG * M_PI / 180, Eigen::Vector3d::UnitX()).toRotationMatrix();
	for (int a = 0; a < 3; a++) {
		for (int b = 0; b < 3; b++) {
			wrong.T_marker_camera[a][b] = R(a, b);
		}
	}
	double before[4][4];
	memcpy(before, wrong.T_marker_camera, sizeof(before));
	ck_assert_int_eq(he_sfm_refine(sfm, hand, n_hand, 0.1, &wrong), 0);
	ck_assert_int_eq(wrong.refined, 0);
	ck_assert_msg(strstr(wrong.refine_note, "not applied"), "%s", wrong.refine_note);
	ck_assert_int_eq(wrong.status, HE_STATUS_REJECTED);
	ck_assert_msg(strstr(wrong.reason, "disagree"), "%s", wrong.reason);
	ck_assert(memcmp(before, wrong.T_marker_camera, sizeof(before)) == 0);
	he_sfm_free(sfm);
	he_free(hand);
	ck_assert_int_eq(system(("rm -rf '" + std::string(tmpl) + "'").c_str()), 0);
}
END_TEST

static Suite *handba_suite(void)
{
	Suite *s = suite_create("handba");
	TCase *t = tcase_create("handba");
	tcase_set_timeout(t, 600); // the sigma cases re-solve SIGMA_SEEDS seeds with the jackknife
	tcase_add_test(t, test_hand_bundle_recovers_X);
	tcase_add_test(t, test_hand_bundle_refuses_without_hand);
	tcase_add_test(t, test_sigma_covers_block_correlated_error);
	tcase_add_test(t, test_sigma_without_shared_error);
	tcase_add_test(t, test_principal_point_sensitivity);
	tcase_add_test(t, test_pose_stream_noise);
	tcase_add_test(t, test_stamp_jitter);
	tcase_add_test(t, test_refine_api);
	suite_add_tcase(s, t);
	TCase *rs = tcase_create("rolling_shutter");
	tcase_set_timeout(rs, 120);
	tcase_add_test(rs, test_hand_bundle_rolling_shutter);
	suite_add_tcase(s, rs);
	return s;
}

int main(void)
{
	SRunner *sr = srunner_create(handba_suite());
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int failed = srunner_ntests_failed(sr);
	srunner_free(sr);
	return failed ? 1 : 0;
}

// bench_sigma.cc: is the published sigma honest? `handeye calibrate` (with
// camera.yaml, the tracker-aided adjustment) on bench_sfm's 30 simulated
// sessions (free-s1, trocar-s2, seeds 3-16 of both motions; made once below
// $B/bench/sessions/ and shared with bench_sfm), each against its truth.json:
//   err/sig   the rotation (deg) and translation (mm) error over the sigma
//             published (sqrt of the covariance's trace: the expected error
//             norm), "now" with the time-block jackknife of docs/sigma.md, and
//             "frame" the covariance clustered by track and frame alone (what
//             was published before; from the same run's HE_SFM_VERBOSE line)
//   jack_ms   the jackknife's time inside the run; wall_s the run's wall time
// then RMS(err/sigma) per motion and over all, the largest, and the floors of
// issue 13: RMS within [0.8, 1.25] for rotation and for translation, no
// session beyond 3.5 sigma (PASS/FAIL; exit status 1 on a FAIL).
// The fast hand-held sessions of issue 12 (bench::fast_sessions(): sweeps
// up to 120 deg/s, motion blur, rolling shutter, gain changes; 200 frames at
// 30 fps) are calibrated too and count towards the floors (issue 13: "today's
// plus the fast/blurred ones"); HE_BENCH_SIGMA_NO_FAST=1 leaves them out.
// Then the same without camera.yaml on the free seeds (the principal point's
// term; reported, no floor: the simulator's principal point is the same
// offset in every session, so these are one draw of it).
// HE_BENCH_CACHED_ONLY=1 skips the sessions not made yet (tests/support/bench_sessions.hh).
//
//   bench_sigma [--no-camera-only | --fast-only]
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "tests/support/bench_sessions.hh"
#include "tests/support/json_scan.hh"
#include "sim_fingerprint.h" // $(B)/gen, made by sim/module.mk

namespace
{

const double FLOOR_RMS_LO = 0.8, FLOOR_RMS_HI = 1.25, FLOOR_MAX_Z = 3.5;
const int SEED_FIRST = 3, SEED_LAST = 16;
const int NO_CAMERA_SESSIONS = 6; // of the free seeds, for the principal point's term

struct Cal {
	bool have = false;
	int rc = -1;
	bool refined = false;
	double rot = NAN, mm = NAN;         // error against the truth
	double sig_rot = NAN, sig_mm = NAN; // published
	double f_rot = NAN, f_mm = NAN;     // clustered by track and frame only
	double pp_rot = NAN, pp_mm = NAN;   // the principal point's term
	double jack_ms = NAN, wall = NAN;
};

// The numbers of the "hand-ba sigma:" line (HE_SFM_VERBOSE) in err.
void parse_verbose(const std::string &err, Cal &c)
{
	size_t p = err.rfind("hand-ba sigma:");
	if (p == std::string::npos) {
		return;
	}
	double a[9];
	int n = sscanf(err.c_str() + p,
	               "hand-ba sigma: by track and frame %lf deg %lf mm; jackknife over %lf "
	               "time blocks %lf deg %lf mm (%lf ms); principal point %lf deg %lf mm",
	               &a[0], &a[1], &a[2], &a[3], &a[4], &a[5], &a[6], &a[7]);
	if (n == 8) {
		c.f_rot = a[0];
		c.f_mm = a[1];
		c.jack_ms = a[5];
		c.pp_rot = a[6];
		c.pp_mm = a[7];
	}
}

Cal calibrate(const std::string &dir, bool known)
{
	Cal c;
	std::string B = bench::build_dir(), out;
	std::string errf = dir + "/bench_sigma.err";
	std::string cmd = "HE_SFM_VERBOSE=1 " + B + "/bin/handeye calibrate " + dir +
	                  (known ? "" : " --no-camera") + " 2>" + errf;
	double t0 = bench::now_s();
	c.rc = bench::run(cmd, out);
	c.wall = bench::now_s() - t0;
	std::string truth = bench::slurp(dir + "/truth.json");
	Eigen::Matrix4d T, X;
	if (!json_mat4(out, "T_marker_camera", T) || !json_mat4(truth, "T_marker_camera", X)) {
		return c;
	}
	Eigen::Matrix3d E = T.block<3, 3>(0, 0).transpose() * X.block<3, 3>(0, 0);
	c.rot = Eigen::AngleAxisd(E).angle() * 180 / M_PI;
	c.mm = 1000 * (T.block<3, 1>(0, 3) - X.block<3, 1>(0, 3)).norm();
	size_t sg = out.find("\"sigma\":");
	c.sig_rot = json_num(out, "rot_deg", sg);
	c.sig_mm = json_num(out, "trans_mm", sg);
	c.refined = out.find("\"applied\": true") != std::string::npos;
	parse_verbose(bench::slurp(errf), c);
	c.have = std::isfinite(c.sig_rot) && std::isfinite(c.sig_mm);
	return c;
}

struct Stats {
	std::vector<double> zr, zt, fr, ft;
	void add(const Cal &c)
	{
		zr.push_back(c.rot / c.sig_rot);
		zt.push_back(c.mm / c.sig_mm);
		if (c.refined && std::isfinite(c.f_rot)) {
			fr.push_back(c.rot / c.f_rot);
			ft.push_back(c.mm / c.f_mm);
		}
	}
};

double rms(const std::vector<double> &v)
{
	double s = 0;
	for (double x : v) {
		s += x * x;
	}
	return v.empty() ? NAN : std::sqrt(s / v.size());
}

double vmax(const std::vector<double> &v)
{
	return v.empty() ? NAN : *std::max_element(v.begin(), v.end());
}

void print_header()
{
	printf("%-16s %7s %7s %7s %6s %6s | %6s %6s %6s %6s %6s | %7s %6s %s\n", "session",
	       "rot_deg", "sig", "sig_fr", "z", "z_fr", "mm", "sig", "sig_fr", "z", "z_fr",
	       "jack_ms", "wall_s", "");
}

void print_row(const char *name, const Cal &c)
{
	if (!c.have) {
		printf("%-16s no result (exit %d)\n", name, c.rc);
		return;
	}
	printf("%-16s %7.3f %7.3f %7.3f %6.2f %6.2f | %6.2f %6.2f %6.2f %6.2f %6.2f | %7.0f %6.1f "
	       "%s\n",
	       name, c.rot, c.sig_rot, c.f_rot, c.rot / c.sig_rot, c.rot / c.f_rot, c.mm, c.sig_mm,
	       c.f_mm, c.mm / c.sig_mm, c.mm / c.f_mm, c.jack_ms, c.wall,
	       c.refined ? "" : "(refine not applied: the solve's sigma)");
}

void print_stats(const char *what, const Stats &s)
{
	printf("%-7s %2zu sessions: RMS(err/sigma) rotation %.2f, translation %.2f; largest %.2f, "
	       "%.2f (frame-clustered: RMS %.2f, %.2f; largest %.2f, %.2f)\n",
	       what, s.zr.size(), rms(s.zr), rms(s.zt), vmax(s.zr), vmax(s.zt), rms(s.fr),
	       rms(s.ft), vmax(s.fr), vmax(s.ft));
}

bool judge(const char *what, double v, bool ok)
{
	printf("%s %s: %.2f\n", ok ? "PASS" : "FAIL", what, v);
	return ok;
}

} // namespace

int main(int argc, char **argv)
{
	setvbuf(stdout, nullptr, _IOLBF, 0); // a row as soon as its session is done
	bool nc_only = argc > 1 && !strcmp(argv[1], "--no-camera-only");
	bool fast_only = argc > 1 && !strcmp(argv[1], "--fast-only"); // a study: no floors
	bool ok = true;
	std::vector<std::pair<std::string, std::string>> sessions =
	    bench::seed_sessions(SEED_FIRST, SEED_LAST);
	std::vector<std::pair<std::string, std::string>> all_sessions;
	if (!fast_only) {
		all_sessions = sessions;
	}
	if (!getenv("HE_BENCH_SIGMA_NO_FAST")) {
		for (const auto &f : bench::fast_sessions()) {
			all_sessions.push_back(f);
		}
	}
	if (!nc_only) {
		printf("`handeye calibrate` with camera.yaml, error against sigma (200 frames "
		       "each):\n");
		print_header();
		Stats all, by[3];
		std::vector<double> jack, wall;
		for (const auto &s : all_sessions) {
			std::string dir;
			if (!bench::make_session(s.first.c_str(), s.second, HE_SIM_FINGERPRINT,
			                         dir)) {
				printf("%-11s cannot simulate\n", s.first.c_str());
				ok = false;
				continue;
			}
			Cal c = calibrate(dir, true);
			print_row(s.first.c_str(), c);
			if (!c.have) {
				ok = false;
				continue;
			}
			all.add(c);
			by[s.first.rfind("fast", 0) == 0 ? 2 : s.first.rfind("trocar", 0) == 0].add(
			    c);
			if (std::isfinite(c.jack_ms)) {
				jack.push_back(c.jack_ms);
			}
			wall.push_back(c.wall);
		}
		print_stats("free", by[0]);
		print_stats("trocar", by[1]);
		print_stats("fast", by[2]);
		print_stats("all", all);
		std::sort(jack.begin(), jack.end());
		std::sort(wall.begin(), wall.end());
		if (!jack.empty()) {
			printf("jackknife time: median %.0f ms, max %.0f ms; calibrate wall median "
			       "%.1f s, "
			       "max %.1f s\n",
			       jack[jack.size() / 2], jack.back(), wall[wall.size() / 2],
			       wall.back());
		}
		if (fast_only) {
			return ok ? 0 : 1;
		}
		ok &= judge("sessions (need >= 30)", (double)all.zr.size(), all.zr.size() >= 30);
		double r = rms(all.zr), t = rms(all.zt);
		ok &= judge("RMS(err/sigma) rotation in [0.8, 1.25]", r,
		            r >= FLOOR_RMS_LO && r <= FLOOR_RMS_HI);
		ok &= judge("RMS(err/sigma) translation in [0.8, 1.25]", t,
		            t >= FLOOR_RMS_LO && t <= FLOOR_RMS_HI);
		double m = std::max(vmax(all.zr), vmax(all.zt));
		ok &= judge("largest err/sigma <= 3.5", m, m <= FLOOR_MAX_Z);
	}
	printf("\nwithout camera.yaml (principal point at the image centre, its term in sigma):\n");
	printf("%-11s %7s %7s %7s %6s | %6s %6s %6s %6s\n", "session", "rot_deg", "sig", "pp_rot",
	       "z", "mm", "sig", "pp_mm", "z");
	int n = 0;
	for (const auto &s : sessions) {
		if (s.first.rfind("free", 0) != 0 || n >= NO_CAMERA_SESSIONS) {
			continue;
		}
		n++;
		std::string dir;
		if (!bench::make_session(s.first.c_str(), s.second, HE_SIM_FINGERPRINT, dir)) {
			printf("%-11s cannot simulate\n", s.first.c_str());
			continue;
		}
		Cal c = calibrate(dir, false);
		if (!c.have) {
			printf("%-11s no result (exit %d)\n", s.first.c_str(), c.rc);
			continue;
		}
		printf("%-11s %7.3f %7.3f %7.3f %6.2f | %6.2f %6.2f %6.2f %6.2f %s\n",
		       s.first.c_str(), c.rot, c.sig_rot, c.pp_rot, c.rot / c.sig_rot, c.mm,
		       c.sig_mm, c.pp_mm, c.mm / c.sig_mm, c.refined ? "" : "(refine not applied)");
	}
	return ok ? 0 : 1;
}

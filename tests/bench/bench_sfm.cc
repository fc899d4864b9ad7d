// bench_sfm.cc: structure-from-motion and `handeye calibrate` on simulated
// 200-frame 640x480 sessions (made once with `handeye simulate` below
// $B/bench/sessions/, reused afterwards; `make bench-peers` runs COLMAP on
// the same ones). Prints one table:
//   wall_s      `handeye sfm` process wall time (PNG decoding included)
//   sfm_s       the library's own time (tracking in he_sfm_add_frame + run)
//   cpu_s       the process's user+system CPU time
//   frames      registered / in
//   ate_pct     RMS camera-centre error after a Sim(3) (Umeyama) alignment
//               to camera_truth.tum, percent of the true path length
//   rot_deg     mean rotation error after that alignment
//   rot_o_deg   the same with the alignment's rotation fitted on orientations
//   cal_rot, cal_mm  `handeye calibrate` against truth.json (with the
//               tracker-aided adjustment), cal_s its wall time; j_rot, j_mm
//               the same with --no-refine (the joint solve on the SfM poses)
// then `handeye calibrate` on seeds SEED_FIRST..SEED_LAST of both motions,
// with medians, maxima, how many meet issue 3's floor, and RMS(err/sigma).
// Budget (DESIGN.md): SfM under 10 s for 200 frames on the 2-core machine.
//
// then the shared real session (bench_real: issue 12's floors, PASS/FAIL),
// then the fast hand-held sessions (bench::fast_sessions(): sweeps, motion blur,
// rolling shutter, gain changes) with issue 12's floor as PASS/FAIL.
//
//   bench_sfm [--sessions-only | --real-only | --fast-only]
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <sys/resource.h>
#include <sys/wait.h>
#include <time.h>
#include <vector>

#include "tests/support/bench_sessions.hh"
#include "tests/support/json_scan.hh"
#include "handeye.h"
#include "sim_fingerprint.h" // $(B)/gen, made by sim/module.mk

namespace
{

struct SessionSpec {
	const char *name;
	const char *flags;
};

const SessionSpec SESSIONS[] = {
    {"free-s1", "--seed 1 --frames 200"},
    {"trocar-s2", "--seed 2 --frames 200 --motion trocar"},
};
const double FAST_SHARE = 0.9;     // issue 12: >= 90 % within the floor above
const double FAST_WRONG_DEG = 0.6; // and none ok beyond this
const size_t OUT_BYTES = 1 << 20;
const int SEED_FIRST = 3, SEED_LAST = 16; // the calibrate-only seeds
const double FLOOR_ROT_DEG = 0.3;         // issue 3: calibrate within 0.3 deg, 2 mm
const double FLOOR_MM = 2.0;
const double MATCH_S = 1e-4; // timestamps of the same frame agree to this

std::string B()
{
	const char *b = getenv("B");
	return b && *b ? b : "build";
}

double now_s()
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

double children_cpu_s()
{
	struct rusage ru;
	getrusage(RUSAGE_CHILDREN, &ru);
	return ru.ru_utime.tv_sec + 1e-6 * ru.ru_utime.tv_usec + ru.ru_stime.tv_sec +
	       1e-6 * ru.ru_stime.tv_usec;
}

// Runs cmd, its stdout into out; returns the exit status.
int run(const std::string &cmd, std::string &out)
{
	FILE *p = popen(cmd.c_str(), "r");
	if (!p) {
		return -1;
	}
	std::vector<char> buf(OUT_BYTES);
	size_t n = fread(buf.data(), 1, buf.size() - 1, p);
	out.assign(buf.data(), n);
	int st = pclose(p);
	return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

std::vector<he_pose> read_tum(const std::string &path)
{
	he_pose *p = nullptr;
	size_t n = 0, dropped = 0;
	char err[512];
	std::vector<he_pose> v;
	if (he_tum_read(path.c_str(), &p, &n, &dropped, err, sizeof(err)) == 0) {
		v.assign(p, p + n);
	}
	he_free(p);
	return v;
}

Eigen::Matrix3d R_of(const he_pose &p)
{
	return Eigen::Quaterniond(p.q[0], p.q[1], p.q[2], p.q[3]).toRotationMatrix();
}

// ATE (percent of path) and mean rotation error after Sim(3) alignment;
// rot_o with the alignment's rotation re-fitted on the orientations (the
// chordal mean of R_true R_est^T): a pivoting (trocar) path leaves the
// rotation of a position-only alignment ill-conditioned.
bool trajectory_errors(const std::string &session, const std::string &est_path, double &ate,
                       double &rot, double &rot_o)
{
	std::vector<he_pose> truth = read_tum(session + "/camera_truth.tum");
	std::vector<he_pose> est = read_tum(est_path);
	std::vector<std::pair<size_t, size_t>> m;
	size_t j = 0;
	for (size_t i = 0; i < est.size(); i++) {
		while (j < truth.size() && truth[j].t < est[i].t - MATCH_S) {
			j++;
		}
		if (j < truth.size() && std::fabs(truth[j].t - est[i].t) < MATCH_S) {
			m.push_back({i, j});
		}
	}
	if (m.size() < 3 || truth.size() < 2) {
		return false;
	}
	Eigen::Matrix3Xd A(3, m.size()), T(3, m.size());
	for (size_t k = 0; k < m.size(); k++) {
		A.col(k) = Eigen::Vector3d(est[m[k].first].p);
		T.col(k) = Eigen::Vector3d(truth[m[k].second].p);
	}
	Eigen::Matrix4d S = Eigen::umeyama(A, T, true);
	double s = S.block<3, 1>(0, 0).norm();
	Eigen::Matrix3d R = S.block<3, 3>(0, 0) / s;
	double path = 0, ss = 0, re = 0;
	for (size_t k = 1; k < truth.size(); k++) {
		path += (Eigen::Vector3d(truth[k].p) - Eigen::Vector3d(truth[k - 1].p)).norm();
	}
	Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
	for (size_t k = 0; k < m.size(); k++) {
		M += R_of(truth[m[k].second]) * R_of(est[m[k].first]).transpose();
	}
	Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
	Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
	D(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1 : 1;
	Eigen::Matrix3d Ro = svd.matrixU() * D * svd.matrixV().transpose();
	double reo = 0;
	for (size_t k = 0; k < m.size(); k++) {
		Eigen::Matrix3d Eo =
		    R_of(truth[m[k].second]).transpose() * Ro * R_of(est[m[k].first]);
		reo += Eigen::AngleAxisd(Eo).angle() * 180 / M_PI;
		Eigen::Vector3d p = S.block<3, 3>(0, 0) * A.col(k) + S.block<3, 1>(0, 3);
		ss += (p - T.col(k)).squaredNorm();
		Eigen::Matrix3d E =
		    R_of(truth[m[k].second]).transpose() * R * R_of(est[m[k].first]);
		re += Eigen::AngleAxisd(E).angle() * 180 / M_PI;
	}
	ate = 100 * std::sqrt(ss / m.size()) / path;
	rot = re / m.size();
	rot_o = reo / m.size();
	return true;
}

// Whether dir holds a session that today's simulator wrote (its truth.json
// carries the simulator's source fingerprint).
bool session_current(const std::string &dir)
{
	FILE *f = fopen((dir + "/truth.json").c_str(), "r");
	if (!f) {
		return false;
	}
	std::string js;
	char buf[4096];
	size_t n;
	while ((n = fread(buf, 1, sizeof(buf), f)) > 0) {
		js.append(buf, n);
	}
	fclose(f);
	return js.find(std::string("\"generator_fingerprint\": \"") + HE_SIM_FINGERPRINT + "\"") !=
	       std::string::npos;
}

// Makes session s below $B/bench/sessions unless today's simulator made it.
bool make_session(const SessionSpec &s, std::string &dir)
{
	dir = B() + "/bench/sessions/" + s.name;
	if (session_current(dir)) {
		return true;
	}
	std::string out, cmd = "mkdir -p " + B() + "/bench/sessions && rm -rf " + dir + " && " +
	                       B() + "/bin/handeye simulate " + dir + " " + s.flags;
	fprintf(stderr, "bench_sfm: simulating %s ...\n", s.name);
	return run(cmd, out) == 0;
}

void bench_sfm(const std::string &dir, const char *name, bool known)
{
	std::string out, tum = dir + (known ? "/bench_eye.tum" : "/bench_eye_est.tum");
	std::string cmd = B() + "/bin/handeye sfm " + dir + " -o " + tum +
	                  (known ? "" : " --no-camera") + " 2>/dev/null";
	double c0 = children_cpu_s(), t0 = now_s();
	int rc = run(cmd, out);
	double wall = now_s() - t0, cpu = children_cpu_s() - c0;
	double ate = NAN, rot = NAN, rot_o = NAN;
	if (rc == 0) {
		trajectory_errors(dir, tum, ate, rot, rot_o);
	}
	printf("%-10s %-9s %7.2f %6.2f %6.2f %4.0f/%-4.0f %8.4f %8.3f %8.3f %7.1f", name,
	       known ? "yaml" : "estimated", wall, json_num(out, "elapsed_ms") / 1000, cpu,
	       json_num(out, "frames_registered"), json_num(out, "frames_in"), ate, rot, rot_o,
	       json_num(out, "fx_px"));
}

// One `handeye calibrate` against truth.json.
struct Cal {
	bool have = false;
	int rc = -1;
	double rot = NAN, mm = NAN, sig_rot = NAN, sig_mm = NAN, wall = NAN;
	bool refined = false;
};

Cal calibrate(const std::string &dir, bool known, bool refine)
{
	Cal c;
	std::string out, truth;
	std::string cmd = B() + "/bin/handeye calibrate " + dir + (known ? "" : " --no-camera") +
	                  (refine ? "" : " --no-refine") + " 2>/dev/null";
	double t0 = now_s();
	c.rc = run(cmd, out);
	c.wall = now_s() - t0;
	run("cat " + dir + "/truth.json", truth);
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
	c.have = true;
	return c;
}

void print_cal(const Cal &c)
{
	if (!c.have) {
		printf(" %8s %7s %6s", "-", "-", "exit");
		return;
	}
	printf(" %8.3f %7.2f %6s", c.rot, c.mm, c.rc == 0 ? "ok" : "rej");
}

void bench_calibrate(const std::string &dir, bool known)
{
	Cal r = calibrate(dir, known, true), j = calibrate(dir, known, false);
	print_cal(r);
	printf(" %6.1f", r.wall);
	print_cal(j);
	printf("\n");
}

double median(std::vector<double> v)
{
	if (v.empty()) {
		return NAN;
	}
	std::sort(v.begin(), v.end());
	return v[v.size() / 2];
}

// Seeds beyond the two sessions above: `handeye calibrate` (camera.yaml)
// with and without the tracker-aided adjustment, per motion kind.
void bench_calibrate_seeds()
{
	printf("\n`handeye calibrate` with camera.yaml on more seeds (200 frames each):\n");
	printf("%-11s %8s %7s %8s %8s %6s %8s %7s\n", "session", "rot_deg", "mm", "sig_rot",
	       "sig_mm", "wall_s", "j_rot", "j_mm");
	for (const char *motion : {"free", "trocar"}) {
		std::vector<double> rr, rm, jr, jm, z;
		int ok_floor = 0, n = 0;
		for (int seed = SEED_FIRST; seed <= SEED_LAST; seed++) {
			char name[32], flags[96];
			snprintf(name, sizeof(name), "%s-s%d", motion, seed);
			snprintf(flags, sizeof(flags), "--seed %d --frames 200 --motion %s", seed,
			         motion);
			SessionSpec spec = {name, flags};
			std::string dir;
			if (!make_session(spec, dir)) {
				printf("%-11s cannot simulate\n", name);
				continue;
			}
			Cal r = calibrate(dir, true, true), j = calibrate(dir, true, false);
			printf("%-11s %8.3f %7.2f %8.3f %8.2f %6.1f %8.3f %7.2f %s\n", name, r.rot,
			       r.mm, r.sig_rot, r.sig_mm, r.wall, j.rot, j.mm,
			       r.refined ? "" : "(refine not applied)");
			if (!r.have || !j.have) {
				continue;
			}
			n++;
			rr.push_back(r.rot);
			rm.push_back(r.mm);
			jr.push_back(j.rot);
			jm.push_back(j.mm);
			z.push_back(r.rot / r.sig_rot);
			z.push_back(r.mm / r.sig_mm);
			ok_floor += r.rc == 0 && r.rot <= FLOOR_ROT_DEG && r.mm <= FLOOR_MM;
		}
		double zz = 0;
		for (double x : z) {
			zz += x * x;
		}
		printf(
		    "%-11s median %.3f deg %.2f mm, max %.3f deg %.2f mm (joint alone: median "
		    "%.3f deg %.2f mm, max %.3f deg); within %.1f deg / %.0f mm and ok: %d of %d; "
		    "RMS(err/sigma) %.2f\n",
		    motion, median(rr), median(rm),
		    rr.empty() ? NAN : *std::max_element(rr.begin(), rr.end()),
		    rm.empty() ? NAN : *std::max_element(rm.begin(), rm.end()), median(jr),
		    median(jm), jr.empty() ? NAN : *std::max_element(jr.begin(), jr.end()),
		    FLOOR_ROT_DEG, FLOOR_MM, ok_floor, n,
		    z.empty() ? NAN : std::sqrt(zz / z.size()));
	}
}

// ---------------------------------------------------------------- real footage (issue 12)

// The shared real session (TUM fr1/rpy, first half; HE_REAL_SESSION
// overrides the path): `handeye calibrate` against its truth.json, with
// camera.yaml, without it, and on its two halves apart (written below
// $B/bench/real/ here). Every number is measured on this run.
const char *REAL_DEFAULT = "../shared/data/tum-fr1-rpy-first-half";
const double REAL_FLOOR_DEG = 1.0, REAL_FLOOR_MM = 10, REAL_FLOOR_OFFSET_S = 0.010;
const double REAL_FLOOR_FRAMES = 0.90;                    // of the frames in the solve
const double HALVES_FLOOR_DEG = 0.5, HALVES_FLOOR_MM = 5; // the halves agree
const double FREE_FLOOR_DEG = 2, FREE_FLOOR_MM = 20;      // without camera.yaml, if ok
const double FREE_MAX_SIGMAS = 3;                         // never ok and wrong by more

struct RealCal {
	Cal c;
	std::string status, reason, json;
	double offset = NAN, truth_offset = NAN, frames_solved = NAN, frames_in = NAN;
	double blurred = NAN, segments = NAN, segments_used = NAN;
	Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
};

std::string json_str_of(const std::string &js, const char *key)
{
	std::string pat = std::string("\"") + key + "\": \"";
	size_t p = js.find(pat);
	if (p == std::string::npos) {
		return "";
	}
	size_t e = js.find('"', p + pat.size());
	return js.substr(p + pat.size(), e - p - pat.size());
}

RealCal real_calibrate(const std::string &dir, bool known)
{
	RealCal r;
	std::string out, truth;
	std::string cmd =
	    B() + "/bin/handeye calibrate " + dir + (known ? "" : " --no-camera") + " 2>/dev/null";
	double t0 = now_s();
	r.c.rc = run(cmd, out);
	r.c.wall = now_s() - t0;
	run("cat " + dir + "/truth.json", truth);
	Eigen::Matrix4d X;
	r.json = out;
	r.status = json_str_of(out, "status");
	r.reason = json_str_of(out, "reason");
	if (!json_mat4(out, "T_marker_camera", r.T) || !json_mat4(truth, "T_marker_camera", X)) {
		return r;
	}
	Eigen::Matrix3d E = r.T.block<3, 3>(0, 0).transpose() * X.block<3, 3>(0, 0);
	r.c.rot = Eigen::AngleAxisd(E).angle() * 180 / M_PI;
	r.c.mm = 1000 * (r.T.block<3, 1>(0, 3) - X.block<3, 1>(0, 3)).norm();
	size_t sg = out.find("\"sigma\":");
	r.c.sig_rot = json_num(out, "rot_deg", sg);
	r.c.sig_mm = json_num(out, "trans_mm", sg);
	r.c.refined = out.find("\"applied\": true") != std::string::npos;
	r.c.have = true;
	r.offset = json_num(out, "time_offset_s");
	r.truth_offset = json_num(truth, "time_offset_s");
	size_t sf = out.find("\"sfm\":");
	r.frames_solved = json_num(out, "frames_solved", sf);
	r.frames_in = json_num(out, "frames_in", sf);
	r.blurred = json_num(out, "frames_blurred", sf);
	r.segments = json_num(out, "segments", sf);
	r.segments_used = json_num(out, "segments_used", sf);
	return r;
}

// A session of frames [lo, hi] of src: rgb.txt's lines, the rest linked.
bool write_half(const std::string &src_rel, const std::string &dst, int lo, int hi)
{
	char *abs = realpath(src_rel.c_str(), nullptr);
	if (!abs) {
		return false;
	}
	std::string src = abs, out;
	free(abs);
	std::string cmd =
	    "rm -rf " + dst + " && mkdir -p " + dst + " && cd " + dst +
	    " && for f in rgb camera.yaml tracker.pcap truth.json; do ln -s \"$(realpath " + src +
	    "/$f)\" $f; done && grep -v '^#' \"$(realpath " + src + "/rgb.txt)\" | sed -n '" +
	    std::to_string(lo + 1) + "," + std::to_string(hi + 1) + "p' > rgb.txt";
	return run(cmd, out) == 0;
}

const char *pf(bool ok)
{
	return ok ? "PASS" : "FAIL";
}

void print_real(const char *what, const RealCal &r)
{
	printf("%-22s %-8s %8.3f %7.2f %8.3f %7.2f %8.1f %5.0f/%-4.0f %4.0f %3.0f/%-3.0f %6.1f\n",
	       what, r.status.empty() ? "exit" : r.status.c_str(), r.c.rot, r.c.mm, r.c.sig_rot,
	       r.c.sig_mm, 1e3 * (r.offset - r.truth_offset), r.frames_solved, r.frames_in,
	       r.blurred, r.segments_used, r.segments, r.c.wall);
}

// The rotation of X from OpenCV's two-view geometry and the tracker alone
// (rotation_second_opinion.py: no SfM of ours), against truth.json and the
// product's X: where both lie far from truth.json and close to each other,
// the difference is in the data (intrinsics, the recording's own camera-to-
// mocap calibration), not in the SfM (docs/sfm-real-footage.md).
void second_opinion(const std::string &src, const RealCal &full)
{
	std::string d = B() + "/bench/real", out;
	std::string xj = d + "/whole.json", hand = d + "/hand.tum";
	run("mkdir -p " + d, out);
	FILE *f = fopen(xj.c_str(), "w");
	if (f) {
		fputs(full.json.c_str(), f);
		fclose(f);
	}
	if (!f || run(B() + "/bin/handeye decode-tracker " + src + "/tracker.pcap -o " + hand +
	                  " 2>/dev/null",
	              out) != 0) {
		printf("  second opinion: cannot decode the tracker, skipped\n");
		return;
	}
	std::string cmd = "/usr/bin/python3 tests/bench/rotation_second_opinion.py " + src + " " +
	                  hand + (full.c.have ? " --x " + xj : "") + " 2>&1";
	if (run(cmd, out) != 0) {
		printf("  second opinion: %s", out.c_str());
		return;
	}
	printf("\nsecond opinion on the rotation (OpenCV two-view + tracker, no SfM of ours):\n");
	printf("  %.0f pairs %.0f frames apart, offset %.1f ms, median residual %.2f deg\n",
	       json_num(out, "pairs"), json_num(out, "gap_frames"),
	       1e3 * json_num(out, "time_offset_s"), json_num(out, "median_residual_deg"));
	printf("  its R_X to truth.json %.3f deg (jackknife sigma %.3f deg); to the product's X "
	       "%.3f deg (product to truth %.3f deg)\n",
	       json_num(out, "to_truth_deg"), json_num(out, "sigma_jackknife_deg"),
	       json_num(out, "to_product_deg"), full.c.rot);
}

void bench_real()
{
	const char *env = getenv("HE_REAL_SESSION");
	std::string src = env && *env ? env : REAL_DEFAULT;
	std::string probe;
	if (run("test -f " + src + "/truth.json && test -f " + src + "/rgb.txt", probe) != 0) {
		printf("\nreal session %s: not found, skipped\n", src.c_str());
		return;
	}
	printf("\nreal footage (%s), `handeye calibrate` against truth.json:\n", src.c_str());
	printf("%-22s %-8s %8s %7s %8s %7s %8s %10s %4s %7s %6s\n", "run", "status", "rot_deg",
	       "mm", "sig_rot", "sig_mm", "d_ms", "solved/in", "blur", "seg", "wall_s");
	RealCal full = real_calibrate(src, true);
	print_real("whole, camera.yaml", full);
	std::string h0 = B() + "/bench/real/half0", h1 = B() + "/bench/real/half1";
	int n = (int)full.frames_in;
	if (!(n > 1)) {
		n = 362;
	}
	int mid = (n - 1) / 2;
	RealCal a, b;
	bool halves = write_half(src, h0, 0, mid) && write_half(src, h1, mid + 1, n - 1);
	if (halves) {
		a = real_calibrate(h0, true);
		print_real("frames 0-mid", a);
		b = real_calibrate(h1, true);
		print_real("frames mid+1-end", b);
	}
	RealCal fr = real_calibrate(src, false);
	print_real("whole, no camera.yaml", fr);

	printf("\nfloors (issue 12):\n");
	bool s_ok = full.status == "ok";
	double share = full.frames_solved / full.frames_in;
	double d_ms = 1e3 * std::fabs(full.offset - full.truth_offset);
	printf("  whole: status ok                        %-10s %s\n", full.status.c_str(),
	       pf(s_ok));
	printf("  whole: frames in the solve >= %.0f %%      %5.1f %%    %s\n",
	       100 * REAL_FLOOR_FRAMES, 100 * share, pf(share >= REAL_FLOOR_FRAMES));
	printf("  whole: X within %.1f deg                 %6.3f     %s\n", REAL_FLOOR_DEG,
	       full.c.rot, pf(full.c.rot <= REAL_FLOOR_DEG));
	printf("  whole: X within %.0f mm                   %6.2f     %s\n", REAL_FLOOR_MM,
	       full.c.mm, pf(full.c.mm <= REAL_FLOOR_MM));
	printf("  whole: offset within %.0f ms              %6.2f     %s\n",
	       1e3 * REAL_FLOOR_OFFSET_S, d_ms, pf(d_ms <= 1e3 * REAL_FLOOR_OFFSET_S));
	if (halves && a.c.have && b.c.have) {
		Eigen::Matrix3d E = a.T.block<3, 3>(0, 0).transpose() * b.T.block<3, 3>(0, 0);
		double hd = Eigen::AngleAxisd(E).angle() * 180 / M_PI;
		double hm = 1000 * (a.T.block<3, 1>(0, 3) - b.T.block<3, 1>(0, 3)).norm();
		// two rejected halves may carry the same degenerate X: agreement
		// counts only between calibrations that were accepted
		bool both_ok = a.status == "ok" && b.status == "ok";
		printf("  halves agree within %.1f deg             %6.3f     %s%s\n",
		       HALVES_FLOOR_DEG, hd, pf(both_ok && hd <= HALVES_FLOOR_DEG),
		       both_ok ? "" : " (a half was rejected)");
		printf("  halves agree within %.0f mm               %6.2f     %s\n",
		       HALVES_FLOOR_MM, hm, pf(both_ok && hm <= HALVES_FLOOR_MM));
	} else {
		printf("  halves: not calibrated                           FAIL\n");
	}
	bool fr_ok = fr.status == "ok";
	bool fr_pass;
	if (fr_ok) {
		fr_pass = fr.c.rot <= FREE_FLOOR_DEG && fr.c.mm <= FREE_FLOOR_MM;
	} else {
		fr_pass = fr.status == "rejected" && !fr.reason.empty();
	}
	bool fr_3s = !fr_ok || (fr.c.rot <= FREE_MAX_SIGMAS * fr.c.sig_rot &&
	                        fr.c.mm <= FREE_MAX_SIGMAS * fr.c.sig_mm);
	printf(
	    "  no camera.yaml: ok within %.0f deg/%.0f mm, or rejected with a reason: %s (%s) %s\n",
	    FREE_FLOOR_DEG, FREE_FLOOR_MM, fr.status.c_str(), fr.reason.c_str(), pf(fr_pass));
	printf("  no camera.yaml: not ok and beyond %.0f sigma                          %s\n",
	       FREE_MAX_SIGMAS, pf(fr_3s));
	second_opinion(src, full);
}

// The fast, blurred sessions: the SfM (camera.yaml) and `handeye calibrate`
// against truth.json, with the floor printed as pass/fail.
void bench_fast()
{
	printf("\nfast hand-held sessions (200 frames at 30 fps; truth.json motion_stats):\n");
	printf("%-17s %6s %6s %6s %9s %7s %8s %8s %7s %6s %6s\n", "session", "w_med", "w_p90",
	       "blur", "frames", "sfm_s", "ate_pct", "cal_rot", "cal_mm", "", "cal_s");
	int n = 0, within = 0, wrong_ok = 0;
	for (const auto &fs : bench::fast_sessions()) {
		SessionSpec s = {fs.first.c_str(), fs.second.c_str()};
		std::string dir, truth;
		if (!make_session(s, dir)) {
			printf("%-17s cannot simulate\n", s.name);
			continue;
		}
		run("cat " + dir + "/truth.json", truth);
		std::string out, tum = dir + "/bench_eye.tum";
		double t0 = now_s();
		int rc = run(B() + "/bin/handeye sfm " + dir + " -o " + tum + " 2>/dev/null", out);
		double wall = now_s() - t0, ate = NAN, rot = NAN, rot_o = NAN;
		if (rc == 0) {
			trajectory_errors(dir, tum, ate, rot, rot_o);
		}
		Cal c = calibrate(dir, true, true);
		printf("%-17s %6.0f %6.0f %6.1f %4.0f/%-4.0f %7.2f %8.4f", s.name,
		       json_num(truth, "angular_speed_median_deg_s"),
		       json_num(truth, "angular_speed_p90_deg_s"),
		       json_num(truth, "blur_median_px"), json_num(out, "frames_registered"),
		       json_num(out, "frames_in"), wall, ate);
		print_cal(c);
		printf(" %6.1f\n", c.wall);
		n++;
		within += c.have && c.rc == 0 && c.rot <= FLOOR_ROT_DEG && c.mm <= FLOOR_MM;
		wrong_ok += c.have && c.rc == 0 && c.rot > FAST_WRONG_DEG;
	}
	bool pass = n > 0 && within >= FAST_SHARE * n && wrong_ok == 0;
	printf("fast sessions: %d of %d ok within %.1f deg / %.0f mm (need %.0f %%), %d ok beyond "
	       "%.1f deg (need 0): %s\n",
	       within, n, FLOOR_ROT_DEG, FLOOR_MM, 100 * FAST_SHARE, wrong_ok, FAST_WRONG_DEG,
	       pass ? "PASS" : "FAIL");
}

} // namespace

int main(int argc, char **argv)
{
	bool only = argc > 1 && !strcmp(argv[1], "--sessions-only");
	if (argc > 1 && !strcmp(argv[1], "--real-only")) {
		bench_real();
		return 0;
	}
	if (argc > 1 && !strcmp(argv[1], "--fast-only")) {
		bench_fast();
		return 0;
	}
	std::vector<std::pair<std::string, const char *>> dirs;
	for (const SessionSpec &s : SESSIONS) {
		std::string d;
		if (!make_session(s, d)) {
			fprintf(stderr, "bench_sfm: cannot simulate %s\n", s.name);
			return 1;
		}
		dirs.push_back({d, s.name});
	}
	if (only) {
		return 0;
	}
	printf("%-10s %-9s %7s %6s %6s %9s %8s %8s %8s %7s %8s %7s %6s %6s %8s %7s %6s\n",
	       "session", "intrinsic", "wall_s", "sfm_s", "cpu_s", "frames", "ate_pct", "rot_deg",
	       "rot_o_deg", "fx_px", "cal_rot", "cal_mm", "", "cal_s", "j_rot", "j_mm", "");
	for (auto &d : dirs) {
		for (bool known : {true, false}) {
			bench_sfm(d.first, d.second, known);
			bench_calibrate(d.first, known);
		}
	}
	bench_calibrate_seeds();
	bench_real();
	bench_fast();
	return 0;
}

// bench_solve_rate.cc: he_solve's cost and accuracy against the stream rate
// (issue 11: `handeye solve` must cost O(n) in the poses).
//
// Scenario (he::sim, bench_handeye's noise): 60 s hand-held motion, free or
// pivoting about a trocar, hand 0.1 mm / 0.05 deg, eye 0.2 deg SfM-like, a
// random similarity frame, lever 0.2-0.4 m, time offset up to +-0.3 s.
// Stamp jitter 0.3 ms, at most 5 % of the sample spacing.
// Rates: the 25 Hz case (hand 60 Hz, eye 25 Hz, as the product's default
// session), then hand = eye at 100, 250 and 1000 Hz. he_solve with its
// defaults (scale and offset estimated), through the C API.
//
// Table: poses, CPU time (process, best of the repetitions), rotation and
// translation errors (medians over seeds) and RMS(error / sigma). Floors:
//  - 60 s at 1 kHz (60k hand + 60k eye poses) solves in < 2 s CPU;
//  - its median rotation and translation errors are at most the 25 Hz case's
//    (40x the eye poses of independent noise: never worse);
//  - the cost per pose at 1 kHz is at most 3x that at 100 Hz (O(n): the
//    cost grows with the poses, not with their square or with lags x poses).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <vector>

#include "handeye.h"
#include "sim/motion.hh"

using namespace he;

namespace
{

constexpr int SEEDS = 3;
constexpr double DURATION_S = 60;
constexpr double DEG = M_PI / 180;
constexpr double FLOOR_1KHZ_S = 2.0;
constexpr double PER_POSE_GROWTH = 3.0;
constexpr double JITTER_SHARE = 0.05;

struct Rate {
	const char *name;
	double hand_hz, eye_hz;
	int reps;
};

const Rate RATES[] = {
    {"25 Hz (hand 60 Hz)", 60, 25, 3},
    {"100 Hz", 100, 100, 2},
    {"250 Hz", 250, 250, 1},
    {"1 kHz", 1000, 1000, 1},
};

double cpu_s()
{
	struct timespec ts;
	clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
	return ts.tv_sec + ts.tv_nsec * 1e-9;
}

double median(std::vector<double> v)
{
	if (v.empty()) {
		return NAN;
	}
	std::sort(v.begin(), v.end());
	size_t n = v.size();
	return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

struct Run {
	size_t poses = 0;
	double s = NAN, rot = NAN, trans = NAN, z_rot = NAN, z_trans = NAN;
	bool ok = false;
};

Run run(const Rate &r, unsigned seed)
{
	sim::MotionOptions mo;
	mo.kind = seed % 2 ? sim::MotionKind::free : sim::MotionKind::trocar;
	mo.seed = seed;
	mo.duration_s = DURATION_S;
	sim::Motion m(mo);
	sim::StreamOptions so;
	so.seed = seed;
	so.hand_rate_hz = r.hand_hz;
	so.eye_rate_hz = r.eye_hz;
	so.time_offset_s = 0.3 * std::sin(1.7 * seed + 0.4);
	// stamp jitter: the default 0.3 ms, at most 5 % of the sample spacing (the
	// default would reorder 1 kHz stamps)
	so.clock_jitter_s =
	    std::min(so.clock_jitter_s, JITTER_SHARE / std::max(r.hand_hz, r.eye_hz));
	sim::Streams st = sim::make_streams(m, so);

	he_solve_options o;
	he_solve_options_init(&o);
	he_solver *sv = he_solver_new(&o);
	he_result res;
	Run out;
	out.poses = st.hand.size() + st.eye.size();
	int rc = -1;
	for (int k = 0; k < r.reps; k++) {
		double t0 = cpu_s();
		rc = he_solve(sv, st.hand.data(), st.hand.size(), st.eye.data(), st.eye.size(),
		              &res);
		double t = cpu_s() - t0;
		out.s = k == 0 ? t : std::min(out.s, t);
	}
	if (rc != 0 || res.status != HE_STATUS_OK) {
		fprintf(stderr, "bench_solve_rate: %s seed %u: %s\n", r.name, seed,
		        rc != 0 ? he_solver_errmsg(sv) : res.reason);
		he_solver_free(sv);
		return out;
	}
	he_solver_free(sv);
	Eigen::Matrix3d R;
	Eigen::Vector3d t;
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			R(i, j) = res.T_marker_camera[i][j];
		}
		t[i] = res.T_marker_camera[i][3];
	}
	out.rot = Eigen::AngleAxisd(st.X.R.transpose() * R).angle() / DEG;
	out.trans = (t - st.X.t).norm() * 1e3;
	out.z_rot = out.rot / res.sigma_rot_deg;
	out.z_trans = out.trans / res.sigma_trans_mm;
	out.ok = std::isfinite(out.rot) && std::isfinite(out.trans);
	return out;
}

struct Row {
	double poses, s, rot, trans, rms_zr, rms_zt;
	int failed;
};

int check(bool ok, const char *fmt, double a, double b)
{
	printf("%s: ", ok ? "PASS" : "FAIL");
	printf(fmt, a, b);
	printf("\n");
	return ok ? 0 : 1;
}

} // namespace

int main(int argc, char **argv)
{
	if (argc == 3) { // bench_solve_rate HZ SEED: one run, for profiling
		Rate r = {"given", atof(argv[1]), atof(argv[1]), 1};
		Run x = run(r, (unsigned)atoi(argv[2]));
		printf("%zu poses: %.3f s, rot %.4f deg, trans %.3f mm, z %.2f %.2f\n", x.poses,
		       x.s, x.rot, x.trans, x.z_rot, x.z_trans);
		return x.ok ? 0 : 1;
	}
	printf("bench_solve_rate: %.0f s hand-held motion (free/trocar), hand 0.1 mm 0.05 deg, "
	       "eye 0.2 deg SfM-like, offset up to +-0.3 s; he_solve defaults; %d seeds; CPU "
	       "seconds of the process, best of the repetitions; errors are medians\n\n",
	       DURATION_S, SEEDS);
	printf("| rate | poses (hand + eye) | time (s) | us / pose | rot (deg) | trans (mm) | "
	       "RMS rot err/sigma | RMS trans err/sigma | failed |\n"
	       "|---|---|---|---|---|---|---|---|---|\n");
	std::vector<Row> rows;
	for (const Rate &r : RATES) {
		std::vector<double> p, s, ro, tr;
		double zr2 = 0, zt2 = 0;
		int n = 0, failed = 0;
		for (int seed = 1; seed <= SEEDS; seed++) {
			Run x = run(r, 100 + seed);
			p.push_back((double)x.poses);
			s.push_back(x.s);
			if (!x.ok) {
				failed++;
				continue;
			}
			ro.push_back(x.rot);
			tr.push_back(x.trans);
			zr2 += x.z_rot * x.z_rot;
			zt2 += x.z_trans * x.z_trans;
			n++;
		}
		Row row = {median(p),
		           median(s),
		           median(ro),
		           median(tr),
		           std::sqrt(zr2 / std::max(1, n)),
		           std::sqrt(zt2 / std::max(1, n)),
		           failed};
		rows.push_back(row);
		printf("| %s | %.0f | %.3f | %.2f | %.4f | %.3f | %.2f | %.2f | %d |\n", r.name,
		       row.poses, row.s, 1e6 * row.s / row.poses, row.rot, row.trans, row.rms_zr,
		       row.rms_zt, row.failed);
		fflush(stdout);
	}
	const Row &slow = rows.front(), &r100 = rows[1], &fast = rows.back();
	int fails = 0;
	printf("\n");
	fails +=
	    check(fast.s < FLOOR_1KHZ_S && fast.failed == 0,
	          "60 s at 1 kHz solves in %.3f s CPU < %.1f s (no failure)", fast.s, FLOOR_1KHZ_S);
	fails +=
	    check(fast.rot <= slow.rot,
	          "1 kHz rotation error %.4f deg <= the 25 Hz case's %.4f deg", fast.rot, slow.rot);
	fails += check(fast.trans <= slow.trans,
	               "1 kHz translation error %.3f mm <= the 25 Hz case's %.3f mm", fast.trans,
	               slow.trans);
	double g = (fast.s / fast.poses) / (r100.s / r100.poses);
	fails += check(g <= PER_POSE_GROWTH, "cost per pose 1 kHz / 100 Hz %.2f <= %.0f (O(n))", g,
	               PER_POSE_GROWTH);
	return fails ? 1 : 0;
}

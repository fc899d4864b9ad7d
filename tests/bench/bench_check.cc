// bench_check.cc: handeyed's live consistency check (docs/check.md) on
// rendered frames: its CPU share, its false alarms over 30 minutes of
// consistent data and its detection times of a slip, with the floors of
// issue 13 item 2 printed as PASS or FAIL.
//
// One session is rendered (cached in $B/bench/check/, remade when its
// simulator fingerprint changes). The slip changes only the tracker's poses
// (the camera's path, hence the images, are the same with and without it:
// `handeye simulate --slip-deg`), so every pair of frames the daemon would
// measure (frames 1/15 s apart, every interval_s, while the camera turns by
// min_rot_deg) is measured once with he_check_rotation, timed (thread CPU),
// and the scenarios then draw the tracker's side afresh: a stream at the
// session's tracker rate around each pair (random phase), the marker's poses
// C(t) X^T along the true camera path (Catmull-Rom through the frames) with
// the session's tracker noise per sample, fitted over the pair's span as the
// daemon does (chk_smooth_pair; docs/check.md), a calibration X_cal
// = X exp(delta0), delta0 from the calibration sigma, and for a slip X
// turned by 1 deg at T. The window test is daemon/livecheck.c's, with the
// default [check] settings. 30 minutes of consistent data are passes over
// the session with fresh tracker noise and calibration errors (the images'
// own errors repeat from pass to pass: said in the table).
//
// With [check] translation = 1 (the default) each pair is measured without
// the translation prior and its direction is tested too (docs/check.md); the
// tracker side of the direction (the marker's positions with the session's
// noise, the calibration's translation error) is drawn per pass like the
// rotation's; a pair whose free fit chose another decomposition is measured
// again with the prior, as the daemon does.
//
// Studies of other settings (docs/check.md), not floors: the environment
// overrides [check] pair_dt_s (BENCH_CHECK_PAIR_DT), interval_s
// (BENCH_CHECK_INTERVAL), window (BENCH_CHECK_WINDOW, at most 64),
// false_alarms_per_hour (BENCH_CHECK_FA_PER_H) and translation
// (BENCH_CHECK_TRANSLATION), and the slip (BENCH_CHECK_SLIP_DEG);
// BENCH_CHECK_NO_FIT=1 interpolates the tracker's poses at the pair's ends
// instead of fitting them over its span (the daemon before 25 Dec);
// BENCH_CHECK_DIAG=1 prints each pair's direction and rotation errors
// against the truth on stderr.
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <sys/stat.h>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "daemon/config.h"
#include "daemon/livecheck.h"
#include "sim/session.hh"
#include "solver/handeye.h"
#include "sim_fingerprint.h" // $(B)/gen, made by sim/module.mk
#include "tests/support/json_scan.hh"

namespace
{

constexpr double kDeg = M_PI / 180;
constexpr uint64_t kSeed = 7;
constexpr double kDuration = 40, kFps = 15;
constexpr double kSigmaCalDeg = 0.1;      // a calibration's published rotation sigma (README)
constexpr double kSigmaCalMm = 0.5;       // and its translation sigma
constexpr double kFalseAlarmMinutes = 30; // floor: no false alarm over this
constexpr double kDetectFloorS = 10;      // floor: a 1 deg slip within this
constexpr double kCpuFloor = 0.05;        // floor: of one core
double kSlipDeg = 1;                      // BENCH_CHECK_SLIP_DEG overrides (exploration)
constexpr double kWarmupS = 6;            // slips start after the window has samples

struct Frame {
	double t;
	Eigen::Matrix3d R; // T_tracker_camera rotation
	Eigen::Vector3d p;
	std::string png;
};

struct Measured {
	int a, b;
	Eigen::Matrix3d R_ba, cov;
	he_check_measure m, m_prior; // free (when t_measured) and with the prior
	double cpu_ms;
};

double thread_cpu_ms()
{
	timespec ts;
	clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
	return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

Eigen::Matrix3d expmap(const Eigen::Vector3d &w)
{
	double a = w.norm();
	return a < 1e-15 ? Eigen::Matrix3d::Identity()
	                 : Eigen::AngleAxisd(a, w / a).toRotationMatrix();
}

Eigen::Vector3d logmap(const Eigen::Matrix3d &R)
{
	Eigen::AngleAxisd aa(R);
	return aa.angle() * aa.axis();
}

bool exists(const std::string &p)
{
	struct stat sb;
	return stat(p.c_str(), &sb) == 0;
}

std::string slurp(const std::string &p)
{
	std::ifstream f(p);
	std::stringstream s;
	s << f.rdbuf();
	return s.str();
}

// The session (rendered if missing or made by another simulator).
int make_session(const std::string &dir)
{
	std::string truth = dir + "/truth.json";
	if (exists(truth) && slurp(truth).find(HE_SIM_FINGERPRINT) != std::string::npos) {
		return 0;
	}
	std::string cmd = "rm -rf '" + dir + "'";
	if (system(cmd.c_str()) != 0) {
		return -1;
	}
	he::sim::SessionOptions o;
	o.seed = kSeed;
	o.duration_s = kDuration;
	o.fps = kFps;
	he::sim::SessionSummary s;
	std::string err;
	fprintf(stderr, "bench_check: rendering %s (%.0f s at %.0f fps)\n", dir.c_str(), kDuration,
	        kFps);
	if (he::sim::write_session(dir, o, &s, &err) < 0) {
		fprintf(stderr, "bench_check: %s\n", err.c_str());
		return -1;
	}
	return 0;
}

// Frames with their true camera poses (rgb.txt and camera_truth.tum, same order).
std::vector<Frame> load_frames(const std::string &dir)
{
	std::vector<Frame> out;
	std::ifstream r(dir + "/rgb.txt"), c(dir + "/camera_truth.tum");
	std::string a, b;
	while (std::getline(r, a)) {
		if (a.empty() || a[0] == '#') {
			continue;
		}
		do {
			if (!std::getline(c, b)) {
				return out;
			}
		} while (b.empty() || b[0] == '#');
		Frame f;
		std::istringstream sa(a), sb(b);
		double t, x, y, z, qx, qy, qz, qw;
		sa >> f.t >> f.png;
		sb >> t >> x >> y >> z >> qx >> qy >> qz >> qw;
		f.R = Eigen::Quaterniond(qw, qx, qy, qz).normalized().toRotationMatrix();
		f.p = Eigen::Vector3d(x, y, z);
		f.png = dir + "/" + f.png;
		out.push_back(f);
	}
	return out;
}

} // namespace

int main()
{
	const char *bdir = getenv("B");
	std::string dir = std::string(bdir ? bdir : "build") + "/bench/check/session";
	std::string mk = "mkdir -p '" + dir.substr(0, dir.rfind('/')) + "'";
	if (system(mk.c_str()) != 0 || make_session(dir) < 0) {
		return 1;
	}
	std::string truth = slurp(dir + "/truth.json");
	Eigen::Matrix4d X4;
	if (!json_mat4(truth, "T_marker_camera", X4)) {
		fprintf(stderr, "bench_check: no T_marker_camera in truth.json\n");
		return 1;
	}
	Eigen::Matrix3d RX = X4.topLeftCorner<3, 3>();
	double hand_sigma = json_num(truth, "hand_rot_sigma_deg") * kDeg;
	double hand_pos_sigma = json_num(truth, "hand_pos_sigma_m");
	Eigen::Vector3d tX = X4.topRightCorner<3, 1>();
	he_camera cam;
	char err[256];
	if (he_camera_read((dir + "/camera.yaml").c_str(), &cam, err, sizeof(err)) < 0) {
		fprintf(stderr, "bench_check: %s\n", err);
		return 1;
	}
	struct cfg cfg;
	cfg_defaults(&cfg);
	int t_measured = cfg.check_translation;
	if (getenv("BENCH_CHECK_TRANSLATION")) {
		t_measured = atoi(getenv("BENCH_CHECK_TRANSLATION"));
	}
	if (getenv("BENCH_CHECK_SLIP_DEG")) {
		kSlipDeg = atof(getenv("BENCH_CHECK_SLIP_DEG"));
	}
	if (getenv("BENCH_CHECK_PAIR_DT")) {
		cfg.check_pair_dt_s = atof(getenv("BENCH_CHECK_PAIR_DT"));
	}
	if (getenv("BENCH_CHECK_INTERVAL")) {
		cfg.check_interval_s = atof(getenv("BENCH_CHECK_INTERVAL"));
	}
	if (getenv("BENCH_CHECK_WINDOW")) {
		cfg.check_window = atoi(getenv("BENCH_CHECK_WINDOW"));
	}
	if (getenv("BENCH_CHECK_FA_PER_H")) {
		cfg.check_false_alarms_per_hour = atof(getenv("BENCH_CHECK_FA_PER_H"));
	}
	std::vector<Frame> fr = load_frames(dir);
	he_check *hc = he_check_new(&cam, nullptr);
	if (fr.size() < 20 || !hc) {
		fprintf(stderr, "bench_check: session or checker missing\n");
		return 1;
	}
	// the pairs the daemon would measure: every interval_s while the camera turns
	int gap = std::max(1, (int)std::lround(cfg.check_pair_dt_s * kFps));
	std::vector<Measured> ms;
	int refused = 0, candidates = 0;
	double next_t = fr[0].t, still_cpu_ms = 0;
	for (size_t i = gap; i < fr.size(); i++) {
		const Frame &A = fr[i - gap], &B = fr[i];
		if (B.t < next_t) {
			continue;
		}
		Eigen::Matrix3d C = A.R.transpose() * B.R; // camera b in camera a
		if (logmap(C).norm() < cfg.check_min_rot_deg * kDeg) {
			continue; // still: nothing measured
		}
		candidates++;
		cv::Mat ia = cv::imread(A.png, cv::IMREAD_GRAYSCALE),
		        ib = cv::imread(B.png, cv::IMREAD_GRAYSCALE);
		he_image ha = {A.t, ia.cols, ia.rows, (int)ia.step, ia.data};
		he_image hb = {B.t, ib.cols, ib.rows, (int)ib.step, ib.data};
		Eigen::Vector3d tba = B.R.transpose() * (A.p - B.p);
		double tp[3] = {tba.x(), tba.y(), tba.z()};
		double ts = std::min(1.0, std::sqrt(2.0) * 1e-4 / std::max(tba.norm(), 1e-9));
		he_check_measure m;
		double c0 = thread_cpu_ms();
		int rc = t_measured ? he_check_rotation(hc, &ha, &hb, nullptr, nullptr, 0, &m)
		                    : he_check_rotation(hc, &ha, &hb, nullptr, tp, ts, &m);
		double cpu = thread_cpu_ms() - c0;
		he_check_measure mp = m;
		if (t_measured && rc == 0) { // the daemon's fallback (its time not counted)
			Eigen::Vector3d tm(m.t_ba[0], m.t_ba[1], m.t_ba[2]);
			if (tm.dot(tba.normalized()) < std::cos(CHK_T_GROSS_RAD) &&
			    he_check_rotation(hc, &ha, &hb, nullptr, tp, ts, &mp) == 0) {
				cpu = thread_cpu_ms() - c0;
			}
		}
		next_t = B.t + cfg.check_interval_s;
		if (rc < 0) {
			refused++;
			still_cpu_ms += cpu;
			continue;
		}
		Measured x;
		x.a = (int)i - gap;
		x.b = (int)i;
		x.cpu_ms = cpu;
		x.m = m;
		x.m_prior = mp;
		for (int r = 0; r < 3; r++) {
			for (int k = 0; k < 3; k++) {
				x.R_ba(r, k) = m.R_ba[r][k];
				x.cov(r, k) = m.cov[r][k];
			}
		}
		ms.push_back(x);
	}
	if (ms.size() < 10) {
		fprintf(stderr, "bench_check: only %zu pairs measured\n", ms.size());
		return 1;
	}
	double cpu_sum = still_cpu_ms;
	std::vector<double> err_over_sigma;
	for (const Measured &x : ms) {
		cpu_sum += x.cpu_ms;
		Eigen::Matrix3d Rt = fr[x.b].R.transpose() * fr[x.a].R;
		Eigen::Vector3d e = logmap(Rt * x.R_ba.transpose());
		err_over_sigma.push_back(std::sqrt(e.dot(x.cov.inverse() * e) / 3));
	}
	if (getenv("BENCH_CHECK_DIAG")) {
		for (const Measured &x : ms) {
			Eigen::Vector3d tt = fr[x.b].R.transpose() * (fr[x.a].p - fr[x.b].p);
			Eigen::Vector3d tm(x.m.t_ba[0], x.m.t_ba[1], x.m.t_ba[2]);
			Eigen::Vector3d b1(x.m.t_basis[0][0], x.m.t_basis[0][1], x.m.t_basis[0][2]);
			Eigen::Vector3d b2(x.m.t_basis[1][0], x.m.t_basis[1][1], x.m.t_basis[1][2]);
			Eigen::Vector3d d = tm - tt.normalized();
			Eigen::Vector2d e(b1.dot(d), b2.dot(d));
			Eigen::Matrix2d Ct;
			Ct << x.m.cov5[3][3], x.m.cov5[3][4], x.m.cov5[4][3], x.m.cov5[4][4];
			Eigen::Matrix3d Rt = fr[x.b].R.transpose() * fr[x.a].R;
			Eigen::Vector3d er = logmap(Rt * x.R_ba.transpose());
			fprintf(
			    stderr,
			    "pair %3d-%3d |t| %.2f mm rot %.2f deg: t err %.3f deg sigma %.3f %.3f "
			    "(chi2 %.1f), rot err %.3f deg\n",
			    x.a, x.b, tt.norm() * 1e3, logmap(Rt).norm() / kDeg, e.norm() / kDeg,
			    std::sqrt(Ct(0, 0)) / kDeg, std::sqrt(Ct(1, 1)) / kDeg,
			    e.dot(Ct.inverse() * e), er.norm() / kDeg);
		}
	}
	std::sort(err_over_sigma.begin(), err_over_sigma.end());
	double ms_per = cpu_sum / (ms.size() + refused);
	double session_s = fr.back().t - fr.front().t;
	double share = cpu_sum / 1e3 / session_s; // the session moves throughout

	// scenarios: samples from the measured pairs, the tracker's side drawn afresh
	std::mt19937_64 rng(kSeed);
	std::normal_distribution<double> N(0, 1);
	std::uniform_real_distribution<double> U(0, 1);
	auto g3 = [&]() { return Eigen::Vector3d(N(rng), N(rng), N(rng)); };
	double trk_hz = json_num(truth, "tracker_rate_hz");
	if (!(trk_hz > 0)) {
		trk_hz = 60;
	}
	long n_interp = 0;
	bool no_fit = getenv("BENCH_CHECK_NO_FIT") != nullptr; // the poses interpolated, as before
	double vr_sum = 0;
	// the camera's true pose at any t: Catmull-Rom through the frames' poses
	// (rotations in the tangent space at the frame before t)
	auto truth_at = [&](double t, Eigen::Matrix3d &Rc, Eigen::Vector3d &pc) {
		auto it = std::upper_bound(fr.begin(), fr.end(), t,
		                           [](double v, const Frame &f) { return v < f.t; });
		size_t k = it == fr.begin() ? 0 : (size_t)(it - fr.begin()) - 1;
		k = std::min(k, fr.size() - 2);
		size_t km = k > 0 ? k - 1 : 0, k1 = std::min(k + 1, fr.size() - 1),
		       k2 = std::min(k + 2, fr.size() - 1);
		double u = (t - fr[k].t) / (fr[k1].t - fr[k].t);
		auto cr = [&](const Eigen::Vector3d &a, const Eigen::Vector3d &b,
		              const Eigen::Vector3d &c, const Eigen::Vector3d &d) {
			return 0.5 * (2 * b + (c - a) * u + (2 * a - 5 * b + 4 * c - d) * u * u +
			              (-a + 3 * b - 3 * c + d) * u * u * u);
		};
		const Eigen::Matrix3d &R0 = fr[k].R;
		Eigen::Vector3d w =
		    cr(logmap(R0.transpose() * fr[km].R), Eigen::Vector3d::Zero(),
		       logmap(R0.transpose() * fr[k1].R), logmap(R0.transpose() * fr[k2].R));
		Rc = R0 * expmap(w);
		pc = cr(fr[km].p, fr[k].p, fr[k1].p, fr[k2].p);
	};
	double alpha = cfg.check_false_alarms_per_hour * cfg.check_interval_s / 3600;
	// one pass over the session: returns the session time of the first alarm (or -1)
	long rows5 = 0, rows_all = 0;
	auto pass = [&](double slip_t, const Eigen::Vector3d &slip_axis, int *ret_tests) {
		Eigen::Matrix3d Xc = RX * expmap(g3() * (kSigmaCalDeg / std::sqrt(3.0) * kDeg));
		Eigen::Matrix3d Xa = RX * expmap(slip_axis.normalized() * (kSlipDeg * kDeg));
		Eigen::Vector3d tXc = tX + g3() * (kSigmaCalMm * 1e-3 / std::sqrt(3.0));
		chk_window w;
		chk_window_init(&w, cfg.check_window);
		int tests = 0;
		for (const Measured &x : ms) {
			const Frame &A = fr[x.a], &B = fr[x.b];
			// the tracker's stream around the pair (its rate, a random phase): the
			// marker's pose from the camera's (X slipped after slip_t) with the
			// tracker's noise per sample; the daemon's fit over the span (or its
			// interpolation); the prediction through the calibration (Xc, tXc)
			double span = B.t - A.t, reach = CHK_SMOOTH_SPANS * span;
			double t0 = A.t - reach - 1.5 / trk_hz;
			double ph = U(rng);
			std::vector<he_pose> stream;
			for (int j = 0;; j++) {
				double ts = t0 + (j + ph) / trk_hz;
				if (ts > B.t + reach + 1.5 / trk_hz) {
					break;
				}
				Eigen::Matrix3d Rc;
				Eigen::Vector3d pc;
				truth_at(ts, Rc, pc);
				const Eigen::Matrix3d &Xt = slip_t >= 0 && ts >= slip_t ? Xa : RX;
				Eigen::Matrix3d Rm = Rc * Xt.transpose();
				Eigen::Matrix3d noise = expmap(g3() * hand_sigma); // drawn first
				Eigen::Vector3d pmk = pc - Rm * tX + g3() * hand_pos_sigma;
				Eigen::Quaterniond q(Rm * noise);
				stream.push_back({ts,
				                  {pmk.x(), pmk.y(), pmk.z()},
				                  {q.w(), q.x(), q.y(), q.z()}});
			}
			he_pose sa, sb;
			double vr, ve;
			int fitted = chk_pair_poses(stream.data(), stream.size(), A.t, B.t,
			                            cfg.max_gap_s, !no_fit, &sa, &sb, &vr, &ve);
			if (fitted < 0) {
				continue;
			}
			n_interp += fitted == 0;
			vr_sum += vr;
			Eigen::Vector3d pm[2] = {Eigen::Vector3d(sa.p[0], sa.p[1], sa.p[2]),
			                         Eigen::Vector3d(sb.p[0], sb.p[1], sb.p[2])};
			Eigen::Matrix3d Hm[2] = {
			    Eigen::Quaterniond(sa.q[0], sa.q[1], sa.q[2], sa.q[3])
			        .toRotationMatrix(),
			    Eigen::Quaterniond(sb.q[0], sb.q[1], sb.q[2], sb.q[3])
			        .toRotationMatrix()};
			Eigen::Matrix3d Cp = Xc.transpose() * Hm[0].transpose() * Hm[1] * Xc;
			Eigen::Vector3d ca = pm[0] + Hm[0] * tXc, cb = pm[1] + Hm[1] * tXc;
			Eigen::Vector3d tpred = (Hm[1] * Xc).transpose() * (ca - cb);
			double tn = tpred.norm();
			double st = chk_t_var(hand_pos_sigma, hand_sigma, tX.norm(),
			                      logmap(Cp).norm() * kSigmaCalMm * 1e-3, tn, vr, ve);
			chk_job job{};
			for (int i = 0; i < 3; i++) {
				for (int j = 0; j < 3; j++) {
					job.C_pred[i][j] = Cp(i, j);
					job.S_trk[i][j] = (i == j) * vr * hand_sigma * hand_sigma;
					job.S_t[i][j] = (i == j) * st;
				}
				job.t_pred[i] = tpred(i) / tn;
			}
			job.t_measured = t_measured;
			job.t_s = B.t;
			chk_sample s;
			if (chk_fill_sample(&job, &x.m, &s) == 1) {
				job.t_measured = 0;
				chk_fill_sample(&job, &x.m_prior, &s);
			}
			rows5 += s.rows == 5;
			rows_all++;
			chk_window_add(&w, &s);
			chk_verdict v;
			chk_window_test(&w, kSigmaCalDeg, alpha, cfg.check_min_samples, &v);
			tests += v.dof > 0;
			if (v.inconsistent) {
				*ret_tests = tests;
				return B.t;
			}
		}
		*ret_tests = tests;
		return -1.0;
	};
	int passes = (int)std::ceil(kFalseAlarmMinutes * 60 / session_s);
	int alarms = 0, tests_total = 0;
	for (int p = 0; p < passes; p++) {
		int t = 0;
		alarms += pass(-1, Eigen::Vector3d::UnitZ(), &t) >= 0;
		tests_total += t;
	}
	// detection: slips about z (the head on the scope), x and y, at 8 instants each
	std::vector<double> det;
	int missed = 0;
	const char *axes[3] = {"x", "y", "z"};
	printf("bench_check: live consistency check, session seed %llu (%.0f s, %.0f fps, "
	       "%dx%d), [check] defaults: pair %.3f s, interval %.1f s, window %d, min %d, "
	       "%g false alarms/h (alpha %.2e per test)\n\n",
	       (unsigned long long)kSeed, session_s, kFps, cam.width, cam.height,
	       cfg.check_pair_dt_s, cfg.check_interval_s, cfg.check_window, cfg.check_min_samples,
	       cfg.check_false_alarms_per_hour, alpha);
	printf("| slip axis | slips | detected | median s | max s |\n|---|---|---|---|---|\n");
	for (int a = 0; a < 3; a++) {
		std::vector<double> d;
		int miss = 0;
		for (int k = 0; k < 8; k++) {
			double T = fr.front().t + kWarmupS + k * (session_s - kWarmupS - 12) / 8;
			int t = 0;
			double hit = pass(T, Eigen::Vector3d::Unit(a), &t);
			if (hit >= T) {
				d.push_back(hit - T);
			} else {
				miss++; // none, or a false alarm before the slip
			}
		}
		std::sort(d.begin(), d.end());
		printf("| %s | 8 | %zu | %.1f | %.1f |\n", axes[a], d.size(),
		       d.empty() ? NAN : d[d.size() / 2], d.empty() ? NAN : d.back());
		det.insert(det.end(), d.begin(), d.end());
		missed += miss;
	}
	std::sort(det.begin(), det.end());
	double det_max = det.empty() ? INFINITY : det.back();
	printf("\n| measure | value | floor | |\n|---|---|---|---|\n");
	printf("| pairs measured / refused | %zu / %d of %d | | |\n", ms.size(), refused,
	       candidates);
	printf("| image rotation error / its sigma (per axis, median, 90 %%) | %.2f, %.2f | | |\n",
	       err_over_sigma[err_over_sigma.size() / 2],
	       err_over_sigma[err_over_sigma.size() * 9 / 10]);
	printf("| CPU per measurement | %.1f ms | | |\n", ms_per);
	printf("| samples with the translation direction tested | %.0f %% | | |\n",
	       rows_all ? 100.0 * rows5 / rows_all : 0.0);
	printf("| tracker poses of a pair fitted over its span (%.0f Hz): pairs interpolated "
	       "instead; mean variance factor of the relative motion (2: two interpolated "
	       "poses) | %.1f %%; %.3f | | |\n",
	       trk_hz, rows_all ? 100.0 * n_interp / rows_all : 0.0,
	       rows_all ? vr_sum / rows_all : 0.0);
	printf("| CPU share while the scope moves | %.2f %% of a core | < %.0f %% | %s |\n",
	       100 * share, 100 * kCpuFloor, share < kCpuFloor ? "PASS" : "FAIL");
	printf("| false alarms, %d passes = %.0f min, %d tests (images repeat per pass) | %d | 0 "
	       "| %s |\n",
	       passes, passes * session_s / 60, tests_total, alarms, alarms == 0 ? "PASS" : "FAIL");
	printf("| %g deg slip: detected | %zu of %zu | all | %s |\n", kSlipDeg, det.size(),
	       det.size() + missed, missed == 0 ? "PASS" : "FAIL");
	printf("| %g deg slip: detection time, max | %.1f s | <= %.0f s | %s |\n", kSlipDeg,
	       det_max, kDetectFloorS, missed == 0 && det_max <= kDetectFloorS ? "PASS" : "FAIL");
	he_check_free(hc);
	return 0;
}

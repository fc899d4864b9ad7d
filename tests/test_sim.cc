// test_sim.cc: Check suite of the session simulator (sim/render*,
// session*, `handeye simulate`).
//
// What is checked, and against what:
//  - determinism: the same seed gives the same bytes in every file, whatever
//    the number of render threads; another seed does not;
//  - every file parses back (camera.yaml through cv::FileStorage here and in
//    Python's OpenCV, rgb.txt and the PNGs, hand.tum and camera_truth.tum
//    through he_tum_read, truth.json through Python's json);
//  - the renderer's camera model against cv::projectPoints, and marks painted
//    on the tissue show up in the rendered image where the distortion model
//    puts them;
//  - tracker.pcap decodes (pcapr_ + dtrack_parse) to hand.tum within the
//    datagram's print precision, across a midnight wrap of the DTrack clock;
//  - the clocks: frames and poses are the motion at the instants the
//    INTERFACES.md time-offset convention says;
//  - occlusion and drop fractions within the binomial / Markov-chain spread;
//  - --still, --hold and --no-texture do what they say; usage errors exit 2;
//  - what real hand-held video has: --sweep sets the median angular speed
//    (the same path run faster); motion blur lowers the variance of the
//    Laplacian by what the sharp image's own spectrum and the smear predict;
//    a rolling shutter shifts rows by what the pan does in their readout
//    time; the gain scales the signal; truth.json records them.
// Every tolerance is a stated print precision, a noise figure times a
// named safety factor, or a derived bound; none is read off a run.
#include <Eigen/Geometry>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <dirent.h>
#include <fstream>
#include <memory>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <string>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>
#include <vector>

#include "drivers/dtrack.h"
#include "drivers/pcapfile.h"
#include "handeye.h"
#include "sim/render.hh"
#include "sim/session.hh"
#include "sim_fingerprint.h" // $(B)/gen, made by sim/module.mk

#include <check.h> // last: it defines macros that clash with the C++ library

using namespace he;
using namespace he::sim;

namespace
{

const int W = 160, H = 120; // small frames keep the suite fast
const uint64_t SEED = 11;
const double MM_PRINT = 0.5e-3;        // DTrack prints mm with 3 decimals: rounding <= 0.5 um
const double R_PRINT = 0.5e-6;         // matrix elements with 6 decimals
const double TS_PRINT = 0.5e-6;        // ts with 6 decimals
const double ANGLE_PRINT_DEG = 0.5e-4; // angles with 4 decimals
const double SIGMA_BOUND = 4;          // statistical checks: 4 standard deviations
const char *PY = "/usr/bin/python3";

std::string tmpdir(const char *tag)
{
	std::string t = std::string("/tmp/test_sim_") + tag + "_XXXXXX";
	std::vector<char> buf(t.begin(), t.end());
	buf.push_back('\0');
	ck_assert_ptr_nonnull(mkdtemp(buf.data()));
	return std::string(buf.data()) + "/s";
}

void rmtree(const std::string &dir)
{
	std::string cmd = "rm -rf '" + dir.substr(0, dir.rfind('/')) + "'";
	ck_assert_int_eq(system(cmd.c_str()), 0);
}

std::string slurp(const std::string &path)
{
	std::ifstream f(path, std::ios::binary);
	ck_assert_msg(f.good(), "cannot read %s", path.c_str());
	std::stringstream ss;
	ss << f.rdbuf();
	return ss.str();
}

SessionOptions small_options()
{
	SessionOptions o;
	o.seed = SEED;
	o.width = W;
	o.height = H;
	o.frames = 8;
	o.threads = 1;
	return o;
}

SessionSummary make(const std::string &dir, const SessionOptions &o)
{
	SessionSummary s;
	std::string err;
	int rc = write_session(dir, o, &s, &err);
	ck_assert_msg(rc == 0, "write_session: %s", err.c_str());
	return s;
}

// rgb.txt as (stamp, name) pairs, comments skipped.
std::vector<std::pair<double, std::string>> read_rgb_txt(const std::string &dir)
{
	std::vector<std::pair<double, std::string>> out;
	std::ifstream f(dir + "/rgb.txt");
	ck_assert(f.good());
	std::string line;
	while (std::getline(f, line)) {
		if (line.empty() || line[0] == '#') {
			continue;
		}
		std::istringstream ls(line);
		double t;
		std::string name, rest;
		ck_assert_msg((bool)(ls >> t >> name) && !(ls >> rest), "bad line '%s'",
		              line.c_str());
		out.emplace_back(t, name);
	}
	return out;
}

std::vector<he_pose> read_tum(const std::string &path)
{
	he_pose *p = nullptr;
	size_t n = 0, dropped = 0;
	char err[256];
	ck_assert_msg(he_tum_read(path.c_str(), &p, &n, &dropped, err, sizeof(err)) == 0, "%s",
	              err);
	ck_assert_uint_eq(dropped, 0);
	std::vector<he_pose> v(p, p + n);
	he_free(p);
	return v;
}

// Runs a shell command, returns its exit status.
int run(const std::string &cmd)
{
	int st = system(cmd.c_str());
	ck_assert(WIFEXITED(st));
	return WEXITSTATUS(st);
}

double rot_angle(const Eigen::Matrix3d &A, const Eigen::Matrix3d &B)
{
	return Eigen::AngleAxisd(A.transpose() * B).angle();
}

} // namespace

// ------------------------------------------------------------ determinism

START_TEST(same_seed_same_bytes)
{
	SessionOptions o = small_options();
	o.occlusion = 0.2;
	o.drop = 0.2;
	std::string a = tmpdir("a"), b = tmpdir("b"), c = tmpdir("c");
	SessionSummary sa = make(a, o);
	o.threads = 2; // the thread split must not matter
	make(b, o);
	o.seed = SEED + 1;
	make(c, o);
	const char *files[] = {"rgb.txt",  "camera.yaml",      "tracker.pcap",
	                       "hand.tum", "camera_truth.tum", "truth.json"};
	for (const char *f : files) {
		ck_assert_msg(slurp(a + "/" + f) == slurp(b + "/" + f), "%s differs", f);
	}
	auto frames = read_rgb_txt(a);
	ck_assert_int_eq((int)frames.size(), sa.frames_written);
	for (const auto &fr : frames) {
		ck_assert_msg(slurp(a + "/" + fr.second) == slurp(b + "/" + fr.second),
		              "%s differs", fr.second.c_str());
	}
	// Another seed: another scene, motion and stream.
	ck_assert(slurp(a + "/tracker.pcap") != slurp(c + "/tracker.pcap"));
	ck_assert(slurp(a + "/truth.json") != slurp(c + "/truth.json"));
	auto cframes = read_rgb_txt(c);
	ck_assert(slurp(a + "/" + frames[0].second) != slurp(c + "/" + cframes[0].second));
	rmtree(a);
	rmtree(b);
	rmtree(c);
}
END_TEST

// ------------------------------------------------------------ files parse

START_TEST(files_parse_back)
{
	SessionOptions o = small_options();
	o.frames = 10;
	o.drop = 0.2;
	o.occlusion = 0.2;
	o.time_offset_s = 0.125;
	std::string d = tmpdir("parse");
	SessionSummary s = make(d, o);

	// camera.yaml: the renderer's own intrinsics, to the last bit (17 digits).
	Intrinsics K = endoscope_intrinsics(W, H);
	cv::FileStorage fs(d + "/camera.yaml", cv::FileStorage::READ);
	ck_assert(fs.isOpened());
	ck_assert_int_eq((int)fs["image_width"], W);
	ck_assert_int_eq((int)fs["image_height"], H);
	cv::Mat M, D;
	fs["camera_matrix"] >> M;
	fs["distortion_coefficients"] >> D;
	ck_assert(M.rows == 3 && M.cols == 3 && D.total() == 5);
	ck_assert(M.at<double>(0, 0) == K.fx && M.at<double>(1, 1) == K.fy);
	ck_assert(M.at<double>(0, 2) == K.cx && M.at<double>(1, 2) == K.cy);
	for (int i = 0; i < 5; i++) {
		ck_assert(D.at<double>(i) == K.dist[i]);
	}
	// --fov: a pixel half the image diagonal right of the principal point
	// looks half the diagonal field of view off the axis, whatever the field
	// of view; the narrower it is, the longer the focal length.
	double last_f = INFINITY;
	for (double fov : {40.0, 75.0, 110.0, 120.0}) {
		Intrinsics Kf = endoscope_intrinsics(W, H, corner_tan_of_fov(fov));
		Eigen::Vector2d n;
		ck_assert(
		    unproject(Kf, Eigen::Vector2d(Kf.cx + 0.5 * std::hypot(W, H), Kf.cy), &n));
		double off = std::atan(n.x()) * 2 * 180 / M_PI;
		ck_assert_msg(std::fabs(off - fov) < 0.01 && std::fabs(n.y()) < 0.01,
		              "fov %.0f: %.4f deg off the axis (y %.2g)", fov, off, n.y());
		ck_assert(Kf.fx < last_f);
		last_f = Kf.fx;
	}
	SessionOptions wide;
	wide.corner_tan = corner_tan_of_fov(130);
	ck_assert(check_options(wide).find("--fov") != std::string::npos);
	// rgb.txt: increasing stamps, names by stamp, every PNG w x h colour.
	auto frames = read_rgb_txt(d);
	ck_assert_int_eq((int)frames.size(), s.frames_written);
	ck_assert_int_lt(s.frames_written, s.frames_exposed + 1);
	for (size_t i = 0; i < frames.size(); i++) {
		char name[64];
		snprintf(name, sizeof(name), "rgb/%.6f.png", frames[i].first);
		ck_assert_str_eq(frames[i].second.c_str(), name);
		ck_assert(i == 0 || frames[i].first > frames[i - 1].first);
		cv::Mat img = cv::imread(d + "/" + frames[i].second, cv::IMREAD_UNCHANGED);
		ck_assert(img.cols == W && img.rows == H && img.type() == CV_8UC3);
	}
	// hand.tum: one pose per datagram with the body; camera_truth per frame.
	auto hand = read_tum(d + "/hand.tum");
	ck_assert_int_eq((int)hand.size(), s.tracker_frames - s.tracker_occluded);
	auto cam = read_tum(d + "/camera_truth.tum");
	ck_assert_int_eq((int)cam.size(), s.frames_written);
	for (size_t i = 0; i < cam.size(); i++) {
		ck_assert(std::fabs(cam[i].t - frames[i].first) < TS_PRINT);
	}
	// truth.json and camera.yaml, second opinion: Python's json and OpenCV.
	char cmd[2048];
	snprintf(
	    cmd, sizeof(cmd),
	    "%s - '%s' %d %d %.17g <<'EOF'\n"
	    "import sys, json, cv2, numpy as np\n"
	    "d, nf, nt, off = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])\n"
	    "t = json.load(open(d + '/truth.json'))\n"
	    "T = np.array(t['T_marker_camera'])\n"
	    "assert T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1])\n"
	    "assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)\n"
	    "assert abs(np.linalg.det(T[:3, :3]) - 1) < 1e-12\n"
	    "assert 0.2 <= np.linalg.norm(T[:3, 3]) <= 0.4\n"
	    "assert t['scale_m_per_eye_unit'] is None and t['time_offset_s'] == off\n"
	    "assert t['seed'] == %llu and t['counts']['frames_written'] == nf\n"
	    "assert t['counts']['tracker_frames'] == nt\n"
	    "assert t['generator_fingerprint'] == '%s'\n"
	    "fs = cv2.FileStorage(d + '/camera.yaml', cv2.FILE_STORAGE_READ)\n"
	    "K = fs.getNode('camera_matrix').mat()\n"
	    "D = fs.getNode('distortion_coefficients').mat().ravel()\n"
	    "c = t['camera']\n"
	    "assert int(fs.getNode('image_width').real()) == c['width'] == %d\n"
	    "assert K[0, 0] == c['fx'] and K[1, 2] == c['cy'] and list(D) == "
	    "c['distortion_coefficients']\n"
	    "EOF",
	    PY, d.c_str(), s.frames_written, s.tracker_frames, o.time_offset_s,
	    (unsigned long long)SEED, HE_SIM_FINGERPRINT, W);
	ck_assert_int_eq(run(cmd), 0);
	rmtree(d);
}
END_TEST

// ------------------------------------------------------------ camera model

START_TEST(camera_model_matches_opencv)
{
	Intrinsics K = endoscope_intrinsics(640, 480);
	cv::Mat Kcv = (cv::Mat_<double>(3, 3) << K.fx, 0, K.cx, 0, K.fy, K.cy, 0, 0, 1);
	cv::Mat Dcv(1, 5, CV_64F, K.dist);
	Splitmix rng(5);
	std::vector<cv::Point3d> pts;
	for (int i = 0; i < 200; i++) {
		// Directions up to 55 degrees off the axis: the image corners.
		double a = rng.uniform(0, 2 * M_PI), r = std::tan(rng.uniform(0, 55 * M_PI / 180));
		double z = rng.uniform(0.02, 0.2);
		pts.emplace_back(r * std::cos(a) * z, r * std::sin(a) * z, z);
	}
	std::vector<cv::Point2d> px;
	cv::projectPoints(pts, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), Kcv, Dcv, px);
	for (size_t i = 0; i < pts.size(); i++) {
		Eigen::Vector2d mine, xn;
		ck_assert(project(K, Eigen::Vector3d(pts[i].x, pts[i].y, pts[i].z), &mine));
		ck_assert_msg((mine - Eigen::Vector2d(px[i].x, px[i].y)).norm() < 1e-9,
		              "project differs from cv::projectPoints at %zu", i);
		ck_assert(unproject(K, mine, &xn));
		ck_assert(std::fabs(xn.x() - pts[i].x / pts[i].z) < 1e-10);
		ck_assert(std::fabs(xn.y() - pts[i].y / pts[i].z) < 1e-10);
	}
	// The field of view is the endoscope's: the corners see about 55 degrees.
	Eigen::Vector2d xn;
	ck_assert(unproject(K, Eigen::Vector2d(0, 0), &xn));
	double corner_deg = std::atan(xn.norm()) * 180 / M_PI;
	ck_assert(corner_deg > 50 && corner_deg < 60);
	// Strong barrel distortion: the corner ray is far outside the pinhole's.
	double pinhole = std::hypot(K.cx / K.fx, K.cy / K.fy);
	ck_assert(xn.norm() > 1.3 * pinhole);
}
END_TEST

namespace
{

// The image of a disc of radius r (metres) painted at (x, y) on the tissue:
// its intensity centroid where the model says, by integrating the
// projection over the disc with the image-area Jacobian as weight.
Eigen::Vector2d expected_centroid(const Tissue &t, const Intrinsics &K, const Rigid &T_cam_tissue,
                                  double x, double y, double r)
{
	const int n = 61;
	const double e = r * 1e-3;
	Eigen::Vector2d sum = Eigen::Vector2d::Zero();
	double wsum = 0;
	auto proj = [&](double px, double py) {
		double z;
		ck_assert(t.height(px, py, &z));
		Eigen::Vector2d uv;
		ck_assert(
		    project(K, T_cam_tissue.R * Eigen::Vector3d(px, py, z) + T_cam_tissue.t, &uv));
		return uv;
	};
	for (int i = 0; i < n; i++) {
		for (int j = 0; j < n; j++) {
			double px = x + r * (2.0 * j / (n - 1) - 1),
			       py = y + r * (2.0 * i / (n - 1) - 1);
			if (std::hypot(px - x, py - y) > r) {
				continue;
			}
			Eigen::Vector2d u0 = proj(px, py), ux = proj(px + e, py) - u0,
			                uy = proj(px, py + e) - u0;
			double w = std::fabs(ux.x() * uy.y() - ux.y() * uy.x());
			sum += w * u0;
			wsum += w;
		}
	}
	return sum / wsum;
}

} // namespace

// Marks painted on the tissue land in the rendered image where the
// distortion model puts them. The dots' image is the difference of two
// noiseless, linear renders (with and without the dots), so the background
// cancels. What is left: the shading gradient across a dot of radius r
// (a centroid bias of about r^2/4 |grad ln(shading)|, < 0.05 px here), the
// trilinear mip blur whose footprint varies across the dot, and point
// sampling at pixel centres: together well under TOL_PX = 0.15 px, while a
// half-texel error of the texture lookup shows as 0.4-0.7 px.
START_TEST(marks_land_where_the_model_says)
{
	const double TOL_PX = 0.15, DOT_M = 1.0e-3;
	TissueOptions to;
	to.seed = 3;
	to.texture = false;
	to.relief = false;
	Tissue tissue(to);
	Intrinsics K = endoscope_intrinsics(320, 240);
	RenderOptions ro;
	ro.noise = false;
	ro.specular = 0;
	ro.gamma = 1;
	Renderer plain(K, tissue, ro);
	double h0;
	ck_assert(tissue.height(0, 0, &h0));
	Rigid T; // T_tissue_camera: looking down, tilted
	T.R = Eigen::Vector3d(1, -1, -1).asDiagonal().toDenseMatrix() *
	      Eigen::AngleAxisd(0.25, Eigen::Vector3d::UnitX()).toRotationMatrix();
	T.t = Eigen::Vector3d(0.003, -0.002, h0 + 0.055);
	Rigid Tinv;
	Tinv.R = T.R.transpose();
	Tinv.t = -Tinv.R * T.t;
	const double targets[][2] = {{0.5, 0.5},   {0.2, 0.2},  {0.8, 0.2}, {0.2, 0.8},
	                             {0.8, 0.8},   {0.5, 0.12}, {0.1, 0.5}, {0.9, 0.5},
	                             {0.07, 0.09}, {0.93, 0.91}};
	cv::Mat before, after;
	plain.render(T, 0, &before, true);
	cv::Mat &tex = tissue.texture();
	double texel = to.extent_m / tex.cols, half = to.extent_m / 2;
	std::vector<Eigen::Vector2d> spots;
	for (const auto &tg : targets) {
		int u = (int)(tg[0] * (K.width - 1)), v = (int)(tg[1] * (K.height - 1));
		double t;
		Eigen::Vector3d d = T.R * plain.ray(u, v);
		ck_assert(tissue.intersect(T.t, d, &t));
		Eigen::Vector3d p = T.t + t * d;
		spots.emplace_back(p.x(), p.y());
		cv::circle(tex,
		           cv::Point((int)std::lround(((p.x() + half) / texel - 0.5) * 16),
		                     (int)std::lround(((p.y() + half) / texel - 0.5) * 16)),
		           (int)std::lround(DOT_M / texel * 16), cv::Scalar(255, 255, 255),
		           cv::FILLED, cv::LINE_AA, 4);
	}
	tissue.rebuild_mips();
	Renderer dotted(K, tissue, ro);
	dotted.render(T, 0, &after, true);
	cv::Mat diff;
	cv::extractChannel(after, diff, 1);
	cv::Mat g0;
	cv::extractChannel(before, g0, 1);
	diff.convertTo(diff, CV_64F);
	g0.convertTo(g0, CV_64F);
	diff -= g0;
	for (const Eigen::Vector2d &s : spots) {
		Eigen::Vector2d want = expected_centroid(tissue, K, Tinv, s.x(), s.y(), DOT_M);
		double su = 0, sv = 0, sw = 0;
		int r = 25;
		for (int v = std::max(0, (int)want.y() - r);
		     v <= std::min(K.height - 1, (int)want.y() + r); v++) {
			for (int u = std::max(0, (int)want.x() - r);
			     u <= std::min(K.width - 1, (int)want.x() + r); u++) {
				double w = diff.at<double>(v, u);
				su += w * u;
				sv += w * v;
				sw += w;
			}
		}
		ck_assert_msg(sw > 0, "dot at (%.1f, %.1f) not seen", want.x(), want.y());
		Eigen::Vector2d got(su / sw, sv / sw);
		ck_assert_msg((got - want).norm() < TOL_PX,
		              "dot at (%.2f, %.2f) rendered at (%.2f, %.2f)", want.x(), want.y(),
		              got.x(), got.y());
	}
}
END_TEST

// ------------------------------------------------------------ tracker.pcap

START_TEST(pcap_decodes_to_hand_tum)
{
	SessionOptions o = small_options();
	o.frames = 30;
	o.occlusion = 0.3;
	o.tracker_start_s = 86400 - 0.6; // the DTrack clock wraps mid-session
	std::string d = tmpdir("pcap");
	SessionSummary s = make(d, o);
	auto hand = read_tum(d + "/hand.tum");
	char err[256];
	pcapr *r = pcapr_open((d + "/tracker.pcap").c_str(), err, sizeof(err));
	ck_assert_msg(r != nullptr, "%s", err);
	struct pcap_udp u;
	int n = 0, with_body = 0, wrapped = 0, rc;
	double prev_ts = -1, day = 0, prev_cap = 0;
	uint32_t prev_fr = 0;
	size_t k = 0;
	while ((rc = pcapr_next_udp(r, &u)) == 1) {
		struct dtrack_frame f;
		ck_assert_int_eq(dtrack_parse((const char *)u.payload, u.len, &f), 0);
		ck_assert_int_eq(u.dport, 5000);
		ck_assert(f.has_fr && f.has_ts && f.n_cal == 1);
		ck_assert(n == 0 || f.frame == prev_fr + 1);
		prev_fr = f.frame;
		ck_assert(f.ts >= 0 && f.ts < 86400);
		if (prev_ts >= 0 && f.ts < prev_ts) {
			day += 86400;
			wrapped++;
		}
		prev_ts = f.ts;
		double ts = f.ts + day;
		// Capture: realtime of the same instant plus the network latency.
		double cap = u.ts.tv_sec + u.ts.tv_nsec * 1e-9;
		double lat = cap - (o.capture_day + ts);
		ck_assert(lat >= o.net_latency_s - o.net_jitter_s - 2e-6 && lat < 0.1);
		ck_assert(cap > prev_cap);
		prev_cap = cap;
		n++;
		const struct dtrack_body *b = dtrack_find_body(&f, o.body_id);
		ck_assert_int_eq(f.n_bodies, b ? 1 : 0);
		if (!b) {
			continue;
		}
		with_body++;
		ck_assert_uint_lt(k, hand.size());
		const he_pose &h = hand[k++];
		ck_assert_msg(std::fabs(ts - h.t) < TS_PRINT + 1e-9, "ts %.6f vs %.9f", ts, h.t);
		Eigen::Matrix3d Rh =
		    Eigen::Quaterniond(h.q[0], h.q[1], h.q[2], h.q[3]).toRotationMatrix();
		for (int i = 0; i < 3; i++) {
			ck_assert(std::fabs(b->pos_mm[i] - h.p[i] * 1000) < MM_PRINT + 1e-9);
			for (int j = 0; j < 3; j++) {
				ck_assert(std::fabs(b->R[3 * i + j] - Rh(i, j)) < R_PRINT + 1e-9);
			}
		}
		// The angles are DTrack's: R = Rx(phi) Ry(theta) Rz(eta).
		const double deg = M_PI / 180;
		Eigen::Matrix3d Ra =
		    (Eigen::AngleAxisd(b->angles_deg[2] * deg, Eigen::Vector3d::UnitX()) *
		     Eigen::AngleAxisd(b->angles_deg[1] * deg, Eigen::Vector3d::UnitY()) *
		     Eigen::AngleAxisd(b->angles_deg[0] * deg, Eigen::Vector3d::UnitZ()))
		        .toRotationMatrix();
		ck_assert(rot_angle(Ra, Rh) < 3 * ANGLE_PRINT_DEG * deg + 3 * R_PRINT);
	}
	ck_assert_int_eq(rc, 0);
	ck_assert_uint_eq(pcapr_skipped(r), 0);
	pcapr_close(r);
	ck_assert_int_eq(n, s.tracker_frames);
	ck_assert_int_eq(with_body, (int)hand.size());
	ck_assert_int_eq(n - with_body, s.tracker_occluded);
	ck_assert_int_eq(wrapped, 1);
	ck_assert(hand.back().t > 86400 && hand.front().t < 86400); // unwrapped in hand.tum
	rmtree(d);
}
END_TEST

// ------------------------------------------------------------ clocks

// Noise-free streams: each camera_truth pose is the motion at the instant
// the tracker stamps t + d, each hand pose the motion at its own stamp.
// Stamps are printed to the microsecond: at the motion's speeds (well below
// 1 m/s, 10 rad/s) that is below 1e-6 m and 1e-5 rad.
START_TEST(clocks_follow_the_offset_convention)
{
	const double POS_TOL = 1e-6, ROT_TOL = 1e-5;
	SessionOptions o = small_options();
	o.frames = 12;
	o.time_offset_s = 0.1;
	o.hand_pos_sigma_m = 0;
	o.hand_rot_sigma_deg = 0;
	o.camera_jitter_s = 0;
	o.tracker_start_s = 40000.25;
	std::string d = tmpdir("clock");
	make(d, o);
	Plan p(o); // the motion itself comes from motion.hh
	const Motion &m = p.motion;
	auto cam = read_tum(d + "/camera_truth.tum");
	double wrong = 0;
	for (const he_pose &c : cam) {
		double tau = c.t + o.time_offset_s - o.tracker_start_s;
		Rigid C = m.camera(tau), F = from_pose(c);
		ck_assert((C.t - F.t).norm() < POS_TOL && rot_angle(C.R, F.R) < ROT_TOL);
		wrong += (m.camera(c.t - o.time_offset_s - o.tracker_start_s).t - F.t).norm();
	}
	// The opposite sign would be off by 2 d of motion: far beyond the tolerance.
	ck_assert(wrong / cam.size() > 100 * POS_TOL);
	auto hand = read_tum(d + "/hand.tum");
	for (const he_pose &h : hand) {
		Rigid M = m.marker(h.t - o.tracker_start_s), F = from_pose(h);
		ck_assert((M.t - F.t).norm() < POS_TOL && rot_angle(M.R, F.R) < ROT_TOL);
	}
	rmtree(d);
}
END_TEST

// Long plans (no rendering): drop and occlusion fractions within
// SIGMA_BOUND standard deviations (Bernoulli; two-state Markov chain with
// its autocorrelation), tracker stamps exactly periodic, camera stamps
// periodic within the clamped jitter.
START_TEST(fractions_and_rates)
{
	SessionOptions o;
	o.seed = SEED;
	o.duration_s = 300;
	o.drop = 0.1;
	o.occlusion = 0.25;
	Plan p(o);
	int n = (int)p.frames.size(), dropped = 0;
	for (const PlanFrame &f : p.frames) {
		dropped += !f.kept;
	}
	double sd = std::sqrt(o.drop * (1 - o.drop) / n);
	ck_assert(std::fabs((double)dropped / n - o.drop) < SIGMA_BOUND * sd);
	int m = (int)p.track.size(), occ = 0;
	for (const PlanTrack &t : p.track) {
		occ += !t.visible;
	}
	double leave = 1 / (o.occlusion_burst_s * o.tracker_rate_hz);
	double enter = leave * o.occlusion / (1 - o.occlusion);
	double lambda = 1 - leave - enter; // the chain's second eigenvalue
	double sdm = std::sqrt(o.occlusion * (1 - o.occlusion) / m * (1 + lambda) / (1 - lambda));
	ck_assert_msg(std::fabs((double)occ / m - o.occlusion) < SIGMA_BOUND * sdm, "occluded %.3f",
	              (double)occ / m);
	for (int j = 1; j < m; j++) {
		int64_t dt = p.track[j].ts_us - p.track[j - 1].ts_us;
		ck_assert(std::llabs(dt - (int64_t)std::llround(1e6 / o.tracker_rate_hz)) <= 1);
	}
	for (int k = 1; k < n; k++) {
		double dt = p.frames[k].stamp - p.frames[k - 1].stamp;
		ck_assert(std::fabs(dt - 1 / o.fps) <= 6 * o.camera_jitter_s + 1e-9);
	}
}
END_TEST

// ------------------------------------------------------------ --slip-deg

// The slip turns X by slip_deg about its axis at slip_at_s: the marker's poses
// follow C X_after^-1 from then on (C X^-1 before, to the tracker's noise), X_after
// is X exp(deg axis), the camera's path is unchanged, and bad values are refused.
START_TEST(slip_turns_x)
{
	SessionOptions o;
	o.seed = SEED;
	o.duration_s = 6;
	o.hand_rot_sigma_deg = 0;
	o.hand_pos_sigma_m = 0;
	Plan ref(o);
	o.slip_deg = 2;
	o.slip_at_s = 3;
	o.slip_axis[0] = 1;
	o.slip_axis[2] = 0;
	Plan p(o);
	Eigen::Matrix3d turn = Eigen::AngleAxisd(2 * M_PI / 180, Eigen::Vector3d::UnitX()).matrix();
	ck_assert(((p.X_after().R - p.motion.X().R * turn).norm() < 1e-12));
	int before = 0, after = 0;
	for (size_t j = 0; j < p.track.size(); j++) {
		const Rigid &H = p.track[j].T_tracker_marker;
		Rigid C = plan_camera(p, p.track[j].tau);
		const Rigid &X =
		    p.track[j].tau >= o.margin_s + o.slip_at_s ? p.X_after() : p.motion.X();
		Rigid want = compose(C, inverse(X));
		ck_assert_msg((H.R - want.R).norm() < 1e-9 && (H.t - want.t).norm() < 1e-9,
		              "datagram %zu", j);
		(p.track[j].tau >= o.margin_s + o.slip_at_s ? after : before)++;
	}
	ck_assert(before > 0 && after > 0);
	for (size_t k = 0; k < p.frames.size(); k++) {
		ck_assert(
		    (p.frames[k].T_tracker_camera.R - ref.frames[k].T_tracker_camera.R).norm() ==
		    0);
	}
	o.slip_axis[0] = 0;
	ck_assert(!check_options(o).empty());
	o.slip_axis[0] = 1;
	o.slip_deg = 91;
	ck_assert(!check_options(o).empty());
}
END_TEST

// ------------------------------------------------------------ --still, --no-texture

START_TEST(still_and_no_texture)
{
	SessionOptions o;
	o.seed = SEED;
	o.duration_s = 5;
	o.still = true;
	Plan p(o);
	for (const PlanFrame &f : p.frames) {
		ck_assert(rot_angle(f.T_tracker_camera.R, p.frames[0].T_tracker_camera.R) < 1e-12);
	}
	// The marker's rotation varies by the tracker noise only.
	Eigen::Matrix3d R0 = p.track[0].T_tracker_marker.R;
	double bound = SIGMA_BOUND * 2 * std::sqrt(3.0) * o.hand_rot_sigma_deg * M_PI / 180;
	for (const PlanTrack &t : p.track) {
		ck_assert(rot_angle(t.T_tracker_marker.R, R0) < bound);
	}
	// but it moves: a translation-only session, not a frozen one.
	ck_assert((p.frames.back().T_tracker_camera.t - p.frames[0].T_tracker_camera.t).norm() >
	          1e-3);
	// --hold: frozen, position and orientation (the marker by the tracker noise only)
	SessionOptions oh = o;
	oh.still = false;
	oh.hold = true;
	Plan ph(oh);
	for (const PlanFrame &f : ph.frames) {
		ck_assert(rot_angle(f.T_tracker_camera.R, ph.frames[0].T_tracker_camera.R) < 1e-12);
		ck_assert((f.T_tracker_camera.t - ph.frames[0].T_tracker_camera.t).norm() < 1e-12);
	}
	double tbound = SIGMA_BOUND * 2 * std::sqrt(3.0) * oh.hand_pos_sigma_m;
	for (const PlanTrack &t : ph.track) {
		ck_assert(rot_angle(t.T_tracker_marker.R, ph.track[0].T_tracker_marker.R) < bound);
		ck_assert((t.T_tracker_marker.t - ph.track[0].T_tracker_marker.t).norm() < tbound);
	}
	// --no-texture: the image's fine detail is a small fraction of the
	// textured one (noiseless renders of the same view without the specular
	// highlights, which move with the view and are no texture to track; what
	// is left is 8-bit quantization and the smooth shading of the bumps).
	auto detail = [](const cv::Mat &img) { // high-pass energy: what KLT can lock on
		cv::Mat g, lo;
		cv::cvtColor(img, g, cv::COLOR_BGR2GRAY);
		g.convertTo(g, CV_32F);
		cv::GaussianBlur(g, lo, cv::Size(0, 0), 2.0);
		cv::Scalar mean, sd;
		cv::meanStdDev(g - lo, mean, sd);
		return sd[0];
	};
	RenderOptions ro;
	ro.noise = false;
	ro.specular = 0;
	Intrinsics K = endoscope_intrinsics(W, H);
	Rigid T;
	T.R = Eigen::Vector3d(1, -1, -1).asDiagonal().toDenseMatrix();
	double g[2];
	for (int textured = 0; textured < 2; textured++) {
		SessionOptions so;
		so.seed = SEED;
		so.frames = 2;
		so.texture = textured; // the session's own tissue options
		Tissue t(Plan(so).tissue_opt);
		double h0;
		ck_assert(t.height(0, 0, &h0));
		T.t = Eigen::Vector3d(0, 0, h0 + 0.06);
		Renderer r(K, t, ro);
		cv::Mat img;
		r.render(T, 0, &img, true);
		g[textured] = detail(img);
	}
	// 8-bit quantization alone leaves a high-pass std of 1/sqrt(12) DN.
	const double quant = 1 / std::sqrt(12.0);
	ck_assert_msg(g[0] < 2 * quant && g[1] > 4 * quant, "detail flat %.2f textured %.2f DN",
	              g[0], g[1]);
}
END_TEST

// ------------------------------------------------------------ options and CLI

START_TEST(bad_options_refused)
{
	SessionOptions good = small_options();
	ck_assert(check_options(good).empty());
	SessionOptions o = good;
	o.fps = 0;
	ck_assert(!check_options(o).empty());
	o = good;
	o.occlusion = 1;
	ck_assert(!check_options(o).empty());
	o = good;
	o.frames = 1;
	ck_assert(!check_options(o).empty());
	o = good;
	o.width = 8;
	ck_assert(!check_options(o).empty());
	o = good;
	o.tracker_start_s = 86400;
	ck_assert(!check_options(o).empty());
	o = good;
	o.time_offset_s = NAN;
	ck_assert(!check_options(o).empty());
	SessionSummary s;
	std::string err, d = tmpdir("bad");
	ck_assert_int_eq(write_session(d, o, &s, &err), -EINVAL);
	ck_assert(!err.empty());
	struct stat st;
	ck_assert_int_ne(stat(d.c_str(), &st), 0); // nothing written
	// A directory with anything in it is not overwritten.
	ck_assert_int_eq(mkdir(d.c_str(), 0777), 0);
	FILE *f = fopen((d + "/notes.txt").c_str(), "w");
	ck_assert_ptr_nonnull(f);
	fclose(f);
	ck_assert_int_eq(write_session(d, good, &s, &err), -EEXIST);
	ck_assert_int_ne(stat((d + "/rgb").c_str(), &st), 0);
	rmtree(d);
}
END_TEST

START_TEST(cli_exit_codes)
{
	const char *b = getenv("B");
	std::string bin = std::string(b ? b : "build") + "/bin/handeye";
	ck_assert_msg(access(bin.c_str(), X_OK) == 0, "%s not built", bin.c_str());
	std::string d = tmpdir("cli");
	std::string q = " >/dev/null 2>&1";
	ck_assert_int_eq(run(bin + " simulate" + q), 2);
	ck_assert_int_eq(run(bin + " simulate " + d + " --fps 0" + q), 2);
	ck_assert_int_eq(run(bin + " simulate " + d + " --motion sideways" + q), 2);
	ck_assert_int_eq(run(bin + " simulate " + d + " --frames x" + q), 2);
	ck_assert_int_eq(run(bin + " simulate " + d + " " + d + q), 2);
	std::string ok = bin + " simulate " + d +
	                 " --seed 4 --frames 3 --width 64 --height 48 --motion trocar --no-texture"
	                 " --eye-noise 0.01,0.001 --hand-noise 0.2,0.1 --tracker-rate 100";
	ck_assert_int_eq(run(ok + " > " + d + ".json 2>&1"), 0);
	std::string out = slurp(d + ".json");
	ck_assert_msg(out.find("\"status\": \"ok\"") != std::string::npos, "%s", out.c_str());
	ck_assert_int_eq((int)read_rgb_txt(d).size(), 3);
	// The directory now holds a session: writing again is refused.
	ck_assert_int_eq(run(ok + q), 2);
	cv::Mat img = cv::imread(d + "/" + read_rgb_txt(d)[0].second);
	ck_assert(img.cols == 64 && img.rows == 48);
	rmtree(d);
}
END_TEST

// ------------------------------------------------------------ hand-held video effects

namespace
{

// A noiseless, linear (gamma 1) renderer without highlights over the
// session seed's tissue without the shading micro relief (its normals are
// not filtered to the pixel: point samples of it alias, and an aliased image
// does not blur as its sampled spectrum says), looking straight down at it
// from 6 cm, brighter than the default exposure (the 8-bit rounding is a
// small part of the signal), and the pose of that camera panned about its
// own y axis at omega (rad/s).
struct PanRig {
	Intrinsics K;
	std::unique_ptr<Tissue> tissue;
	std::unique_ptr<Renderer> r;
	Rigid T0;

	PanRig(int w, int h)
	{
		SessionOptions so;
		so.seed = SEED;
		so.frames = 2;
		TissueOptions to = Plan(so).tissue_opt;
		to.relief = false;
		tissue.reset(new Tissue(to));
		K = endoscope_intrinsics(w, h);
		RenderOptions ro;
		ro.noise = false;
		ro.specular = 0;
		ro.gamma = 1;
		ro.exposure = 1.6;
		r.reset(new Renderer(K, *tissue, ro));
		double h0;
		ck_assert(tissue->height(0, 0, &h0));
		T0.R = Eigen::Vector3d(1, -1, -1).asDiagonal().toDenseMatrix();
		T0.t = Eigen::Vector3d(0, 0, h0 + 0.06);
	}
	PoseAt pan(double omega) const
	{
		Rigid T = T0;
		return [T, omega](double dt) {
			Rigid P = T;
			P.R = T.R * expmap(Eigen::Vector3d(0, omega * dt, 0));
			return P;
		};
	}
	// Where the content of pixel px at instant 0 shows at instant dt.
	Eigen::Vector2d shift(const Eigen::Vector2d &px, double omega, double dt) const
	{
		Eigen::Vector2d xn, q;
		ck_assert(unproject(K, px, &xn));
		Eigen::Vector3d ray(xn.x(), xn.y(), 1);
		ck_assert(project(K, expmap(Eigen::Vector3d(0, omega * dt, 0)) * ray, &q));
		return q - px;
	}
};

// Gray in float, from the 8-bit channels without a second rounding.
cv::Mat gray32(const cv::Mat &bgr, const cv::Rect &roi)
{
	cv::Mat f, g;
	bgr(roi).convertTo(f, CV_32F);
	cv::cvtColor(f, g, cv::COLOR_BGR2GRAY);
	return g;
}

// The 8-bit rounding of each channel, seen in gray32: white noise of this
// variance (DN^2) per pixel (uniform rounding error 1/12 per channel).
const double GRAY_QUANT_VAR = (0.299 * 0.299 + 0.587 * 0.587 + 0.114 * 0.114) / 12;
// The variance the discrete Laplacian (cross kernel, weights 1 1 1 1 -4)
// makes of white noise of unit variance.
const double LAPLACIAN_NOISE_GAIN = 20;

double laplacian_var(const cv::Mat &f)
{
	cv::Mat lap;
	cv::Laplacian(f, lap, CV_32F, 1);
	cv::Rect in(2, 2, lap.cols - 4, lap.rows - 4); // the border is extrapolated
	cv::Scalar mean, sd;
	cv::meanStdDev(lap(in), mean, sd);
	return sd[0] * sd[0];
}

} // namespace

// --sweep: the camera's median angular speed is the one asked for, the path
// is the same one run through faster (camera_K(t) = camera_1(K t), X alike),
// and the spread of speeds is a hand-held one (90th percentile well above
// the median, the peak within the 150-200 deg/s of real sweeps at 64).
START_TEST(sweep_sets_the_angular_speed)
{
	const double WANT = 64, TOL = 0.05; // two passes: the median within 5 %
	for (MotionKind kind : {MotionKind::free, MotionKind::trocar}) {
		MotionOptions mo;
		mo.kind = kind;
		mo.seed = 21;
		mo.duration_s = 8;
		Motion slow(mo);
		mo.sweep_deg_s = WANT;
		Motion fast(mo);
		std::vector<double> w = angular_speeds(fast, 1.0 / 240);
		std::sort(w.begin(), w.end());
		double deg = 180 / M_PI, med = w[w.size() / 2] * deg,
		       p90 = w[w.size() * 9 / 10] * deg;
		ck_assert_msg(std::fabs(med / WANT - 1) < TOL, "median %.1f deg/s", med);
		ck_assert_msg(p90 > 1.2 * med && w.back() * deg < 4 * WANT,
		              "p90 %.1f max %.1f deg/s", p90, w.back() * deg);
		double k = fast.speed_factor();
		ck_assert((fast.X().t - slow.X().t).norm() < 1e-15 &&
		          rot_angle(fast.X().R, slow.X().R) < 1e-15);
		for (double t : {0.0, 0.7, 1.9}) {
			Rigid a = fast.camera(t), b = slow.camera(k * t);
			ck_assert_msg((a.t - b.t).norm() < 1e-9 && rot_angle(a.R, b.R) < 1e-9,
			              "t %.1f: the fast path is not the slow one run faster", t);
		}
	}
}
END_TEST

// --exposure: a pan smears the image along u. The renderer averages n
// instants of the exposure, so the blurred crop is the mean of n shifted
// copies of the sharp one: its spectrum is the sharp spectrum times
// |(1/n) sum_j exp(i k_u s_j)|^2, and the variance of the (discrete)
// Laplacian follows from the sharp crop's own power spectrum with the
// Laplacian's transfer (4 sin^2(k_u/2) + 4 sin^2(k_v/2))^2. The prediction
// needs the shift to be uniform over the crop (a 64 px centre crop of a 320 px
// image: the distortion changes it by < 1 %) and the spectrum of a finite
// crop (a Hann window: its leakage is the tolerance, 15 %). Both images are
// rounded to 8 bits after the blur: that white noise (GRAY_QUANT_VAR) is taken
// out of both spectra. The comparison is over the frequencies below half the
// Nyquist limit (BAND_K): above it the point-sampled texture aliases (the mip
// pyramid's trilinear filter is no ideal low-pass), and an aliased component
// blurs as its true, higher frequency does, not as the sampled spectrum says
// (the full-band ratio is lower than that prediction: 0.30 against 0.39).
START_TEST(blur_lowers_laplacian_variance_as_predicted)
{
	const double TOL = 0.15, BAND_K = M_PI / 2;
	PanRig rig(320, 240);
	const int C = 64;
	cv::Rect roi((int)std::lround(rig.K.cx) - C / 2, (int)std::lround(rig.K.cy) - C / 2, C, C);
	FrameTiming ft;
	ft.exposure_s = 0.01;
	ft.subframes = 32;
	const double blur_px = 6;
	double omega = blur_px / rig.K.fx / ft.exposure_s;
	cv::Mat sharp, blurred;
	rig.r->render(rig.pan(omega)(0), 0, &sharp, false);
	rig.r->render_timed(rig.pan(omega), ft, 0, &blurred, false);
	cv::Mat S = gray32(sharp, roi), Bl = gray32(blurred, roi);
	Eigen::Vector2d c(rig.K.cx, rig.K.cy);
	std::vector<double> s;
	for (int j = 0; j < ft.subframes; j++) {
		s.push_back(
		    rig.shift(c, omega, subframe_time(ft, rig.K.height, (int)c.y(), j)).x());
	}
	ck_assert_msg(std::fabs(s.back() - s.front() - blur_px * (1 - 1.0 / ft.subframes)) <
	                  0.05 * blur_px,
	              "smear %.2f px", s.back() - s.front());
	// The sharp crop's power spectrum (mean removed, Hann window).
	cv::Mat win, Sw = S - cv::mean(S)[0], F;
	cv::createHanningWindow(win, S.size(), CV_32F);
	cv::multiply(Sw, win, Sw);
	cv::dft(Sw, F, cv::DFT_COMPLEX_OUTPUT);
	cv::Mat Bw = Bl - cv::mean(Bl)[0], FB;
	cv::multiply(Bw, win, Bw);
	cv::dft(Bw, FB, cv::DFT_COMPLEX_OUTPUT);
	double win2 = cv::sum(win.mul(win))[0], floor_bin = GRAY_QUANT_VAR * win2;
	double num = 0, den = 0, meas = 0;
	for (int y = 0; y < C; y++) {
		for (int x = 0; x < C; x++) {
			double ku = 2 * M_PI * (x <= C / 2 ? x : x - C) / C;
			double kv = 2 * M_PI * (y <= C / 2 ? y : y - C) / C;
			if (std::hypot(ku, kv) > BAND_K) {
				continue;
			}
			cv::Vec2f z = F.at<cv::Vec2f>(y, x), zb = FB.at<cv::Vec2f>(y, x);
			double pw = (double)z[0] * z[0] + (double)z[1] * z[1] - floor_bin;
			double pb = (double)zb[0] * zb[0] + (double)zb[1] * zb[1] - floor_bin;
			double l =
			    4 * std::pow(std::sin(ku / 2), 2) + 4 * std::pow(std::sin(kv / 2), 2);
			double re = 0, im = 0;
			for (double sj : s) {
				re += std::cos(ku * sj) / s.size();
				im += std::sin(ku * sj) / s.size();
			}
			num += pw * l * l * (re * re + im * im);
			den += pw * l * l;
			meas += pb * l * l;
		}
	}
	double full = laplacian_var(Bl) / laplacian_var(S);
	ck_assert_msg(full < 0.5, "a %g px blur left %.2f of the Laplacian variance", blur_px,
	              full);
	double predicted = num / den, measured = meas / den;
	fprintf(stderr,
	        "blur %g px: band-limited Laplacian variance x %.3f (predicted %.3f), full band x "
	        "%.3f\n",
	        blur_px, measured, predicted, full);
	ck_assert_msg(std::fabs(measured / predicted - 1) < TOL,
	              "band-limited Laplacian variance ratio %.3f, predicted %.3f (full band %.3f)",
	              measured, predicted, full);
	// Without motion the timed path gives the plain render's bytes.
	cv::Mat still;
	rig.r->render_timed(rig.pan(0), FrameTiming(), 0, &still, false);
	ck_assert_int_eq(cv::norm(still, sharp, cv::NORM_INF), 0);
}
END_TEST

// --rolling-shutter: row v is exposed (v - (h-1)/2)/(h-1) x readout after
// the frame's instant, so under a pan a band of rows is the global-shutter
// image shifted by what the pan does in that time at that place
// (PanRig::shift, through the distortion model): zero at the middle row,
// opposite at the top and the bottom. Measured by phase correlation of
// 24-row bands, to 0.25 px (a band's own shear is 0.1 px).
START_TEST(rolling_shutter_shifts_rows)
{
	const double TOL_PX = 0.25;
	PanRig rig(320, 240);
	FrameTiming ft;
	ft.readout_s = 0.02;
	double omega = 8 / rig.K.fx / (0.5 * ft.readout_s); // about 8 px at the top and bottom
	cv::Mat gs, rs;
	rig.r->render(rig.pan(omega)(0), 0, &gs, false);
	rig.r->render_timed(rig.pan(omega), ft, 0, &rs, false);
	const int BAND = 24, HALF_W = 64;
	int u0 = (int)std::lround(rig.K.cx);
	double shifts[3];
	int rows[3] = {40, (int)std::lround(0.5 * (rig.K.height - 1)), rig.K.height - 40};
	for (int i = 0; i < 3; i++) {
		cv::Rect band(u0 - HALF_W, rows[i] - BAND / 2, 2 * HALF_W, BAND);
		cv::Mat a = gray32(gs, band), b = gray32(rs, band), win;
		cv::createHanningWindow(win, a.size(), CV_32F);
		cv::Point2d m = cv::phaseCorrelate(a, b, win);
		// rs(p) = gs(p + shift): the content moves by -shift; the shift
		// varies over the band (each row its instant, the distortion along
		// u), so the expected one is its mean under the same window
		Eigen::Vector2d want = Eigen::Vector2d::Zero();
		double wsum = 0;
		for (int y = 0; y < band.height; y++) {
			double dt = subframe_time(ft, rig.K.height, band.y + y, 0);
			for (int x = 0; x < band.width; x++) {
				double w = win.at<float>(y, x);
				want -= w * rig.shift(Eigen::Vector2d(band.x + x, band.y + y),
				                      omega, dt);
				wsum += w;
			}
		}
		want /= wsum;
		ck_assert_msg(std::fabs(m.x - want.x()) < TOL_PX &&
		                  std::fabs(m.y - want.y()) < TOL_PX,
		              "row %d: shift (%.2f, %.2f) px, expected (%.2f, %.2f)", rows[i], m.x,
		              m.y, want.x(), want.y());
		fprintf(stderr, "rolling shutter, row %d: shift %.3f px (expected %.3f)\n", rows[i],
		        m.x, want.x());
		shifts[i] = m.x;
	}
	// measurable: a dozen tolerances at the top and bottom bands
	ck_assert(std::fabs(shifts[0]) > 12 * TOL_PX && std::fabs(shifts[2]) > 12 * TOL_PX &&
	          std::fabs(shifts[1]) < TOL_PX);
	ck_assert(shifts[0] * shifts[2] < 0);
}
END_TEST

// --gain-change: the gain scales the linear signal (noiseless, linear
// render: the mean ratio within the 8-bit rounding over the image); the
// session's gain stays within +- gain_stops, moves over most of that range
// in 20 s, and the frames carry it.
START_TEST(gain_scales_the_signal)
{
	PanRig rig(160, 120);
	cv::Mat one, half;
	FrameTiming ft;
	rig.r->render(rig.T0, 0, &one, false);
	ft.gain = 0.5;
	rig.r->render_timed(rig.pan(0), ft, 0, &half, false);
	cv::Rect all(0, 0, one.cols, one.rows);
	cv::Mat g1 = gray32(one, all), gh = gray32(half, all);
	cv::Mat m = g1 > 8; // away from black, where rounding dominates
	double ratio = cv::mean(gh, m)[0] / cv::mean(g1, m)[0];
	ck_assert_msg(std::fabs(ratio - 0.5) < 0.02, "gain 0.5 gave %.3f", ratio);
	SessionOptions o;
	o.seed = SEED;
	o.duration_s = 20;
	o.gain_stops = 1;
	Plan p(o);
	double lo = 1e9, hi = 0;
	for (const PlanFrame &f : p.frames) {
		ck_assert(f.gain >= 0.5 - 1e-12 && f.gain <= 2 + 1e-12);
		ck_assert(std::fabs(f.gain - plan_gain(p, f.tau)) < 1e-15);
		lo = std::min(lo, f.gain);
		hi = std::max(hi, f.gain);
	}
	ck_assert_msg(hi / lo > std::exp2(1.0), "gain range %.2f..%.2f", lo, hi);
	o.gain_stops = 0;
	Plan flat(o);
	for (const PlanFrame &f : flat.frames) {
		ck_assert(f.gain == 1);
	}
}
END_TEST

// The options reach the frames and truth.json: a small session with all of
// them on; the automatic sub-frame count follows the image motion; bad
// values are refused.
START_TEST(video_effects_in_a_session)
{
	SessionOptions o = small_options();
	o.frames = 30;
	o.sweep_deg_s = 100;
	o.exposure_s = 0.012;
	o.readout_s = 0.015;
	o.gain_stops = 0.5;
	Plan p(o);
	for (const PlanFrame &f : p.frames) {
		ck_assert(std::fabs(f.blur_px -
		                    plan_image_motion_px(p, f.tau - 0.006, f.tau + 0.006)) < 1e-12);
		int want = std::clamp((int)std::ceil(f.blur_px / kSubframePx), kMinAutoSubframes,
		                      kMaxSubframes);
		ck_assert_int_eq(f.subframes, want);
	}
	std::string d = tmpdir("video");
	make(d, o);
	std::string py = std::string(PY) +
	                 " -c \"import json,sys\n"
	                 "t=json.load(open(sys.argv[1]))\n"
	                 "s=t['settings']; m=t['motion_stats']\n"
	                 "assert s['sweep_deg_s']==100 and s['exposure_ms']==12\n"
	                 "assert abs(s['rolling_shutter_ms']-15)<1e-9\n"
	                 "assert s['gain_change_stops']==0.5 and s['subframes']==0\n"
	                 "assert s['motion_speed_factor']>0\n"
	                 "assert abs(m['angular_speed_median_deg_s']/100-1)<0.05\n"
	                 "assert m['blur_median_px']>0 and m['subframes_mean']>=2\n"
	                 "\" " +
	                 d + "/truth.json";
	ck_assert_int_eq(run(py), 0);
	cv::Mat img = cv::imread(d + "/" + read_rgb_txt(d)[0].second);
	ck_assert(img.cols == W && img.rows == H);
	rmtree(d);
	SessionOptions bad = small_options();
	bad.exposure_s = 2.0 / bad.fps; // beyond the frame period
	ck_assert(!check_options(bad).empty());
	bad = small_options();
	bad.sweep_deg_s = -1;
	ck_assert(!check_options(bad).empty());
	bad = small_options();
	bad.readout_s = NAN;
	ck_assert(!check_options(bad).empty());
	bad = small_options();
	bad.gain_stops = 4;
	ck_assert(!check_options(bad).empty());
	bad = small_options();
	bad.subframes = 65;
	ck_assert(!check_options(bad).empty());
}
END_TEST

int main(void)
{
	Suite *s = suite_create("sim");
	TCase *files = tcase_create("session");
	tcase_add_test(files, same_seed_same_bytes);
	tcase_add_test(files, files_parse_back);
	tcase_add_test(files, pcap_decodes_to_hand_tum);
	tcase_add_test(files, clocks_follow_the_offset_convention);
	tcase_add_test(files, cli_exit_codes);
	tcase_set_timeout(files, 60);
	suite_add_tcase(s, files);
	TCase *render = tcase_create("render");
	tcase_add_test(render, camera_model_matches_opencv);
	tcase_add_test(render, marks_land_where_the_model_says);
	tcase_add_test(render, still_and_no_texture);
	tcase_add_test(render, blur_lowers_laplacian_variance_as_predicted);
	tcase_add_test(render, rolling_shutter_shifts_rows);
	tcase_add_test(render, gain_scales_the_signal);
	tcase_set_timeout(render, 120);
	suite_add_tcase(s, render);
	TCase *plan = tcase_create("plan");
	tcase_add_test(plan, fractions_and_rates);
	tcase_add_test(plan, slip_turns_x);
	tcase_add_test(plan, bad_options_refused);
	tcase_add_test(plan, sweep_sets_the_angular_speed);
	tcase_add_test(plan, video_effects_in_a_session);
	tcase_set_timeout(plan, 60);
	suite_add_tcase(s, plan);
	SRunner *sr = srunner_create(s);
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int nf = srunner_ntests_failed(sr);
	srunner_free(sr);
	return nf == 0 ? 0 : 1;
}

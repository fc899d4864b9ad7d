// session_io.cc: the files of a synthetic session (camera.yaml, rgb.txt,
// tracker.pcap, hand.tum, camera_truth.tum, truth.json). See session.hh.
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <opencv2/core/persistence.hpp>

#include "drivers/dtrack.h"
#include "drivers/pcapfile.h"
#include "sim/session.hh"

namespace he
{
namespace sim
{

namespace
{

constexpr int64_t kDayUs = 86400LL * 1000000LL; // DTrack ts wraps at UTC midnight
constexpr uint32_t kTrackerIp = 0xc0a8640a;     // 192.168.100.10, the DTrack controller
constexpr uint32_t kHostIp = 0xc0a86401;        // 192.168.100.1, the cart
constexpr uint16_t kTrackerPort = 50105;        // controller's source port
constexpr uint16_t kDtrackPort = 5000;          // DTrack output port
constexpr size_t kDatagramMax = 4096;
constexpr double kMmPerM = 1000;

// fopen/fclose with errors as -errno and a message naming the file.
FILE *open_out(const std::string &path, std::string *err)
{
	FILE *f = fopen(path.c_str(), "w");
	if (!f) {
		*err = path + ": " + strerror(errno);
	}
	return f;
}

int close_out(FILE *f, const std::string &path, std::string *err)
{
	bool bad = ferror(f) != 0;
	if (fclose(f) != 0 || bad) {
		*err = path + ": write error";
		return -EIO;
	}
	return 0;
}

// Microseconds as "seconds.micro" (exact: no binary rounding in the text).
std::string us_text(int64_t us)
{
	char buf[40];
	snprintf(buf, sizeof(buf), "%lld.%06lld", (long long)(us / 1000000),
	         (long long)(us % 1000000));
	return buf;
}

int64_t stamp_us(double t)
{
	return std::llround(t * 1e6);
}

} // namespace

std::string frame_name(const PlanFrame &f)
{
	return "rgb/" + us_text(stamp_us(f.stamp)) + ".png";
}

int write_camera_yaml(const std::string &path, const Intrinsics &K, std::string *err)
{
	try {
		cv::FileStorage fs(path, cv::FileStorage::WRITE);
		if (!fs.isOpened()) {
			*err = path + ": cannot create";
			return -EIO;
		}
		cv::Mat M = (cv::Mat_<double>(3, 3) << K.fx, 0, K.cx, 0, K.fy, K.cy, 0, 0, 1);
		cv::Mat D(1, 5, CV_64F);
		for (int i = 0; i < 5; i++) {
			D.at<double>(0, i) = K.dist[i];
		}
		fs << "image_width" << K.width << "image_height" << K.height;
		fs << "camera_matrix" << M << "distortion_coefficients" << D;
		fs << "distortion_model"
		   << "opencv k1 k2 p1 p2 k3";
		fs.release();
		return 0;
	} catch (const cv::Exception &e) {
		*err = path + ": " + e.what();
		return -EIO;
	}
}

int write_rgb_txt(const std::string &path, const Plan &p, std::string *err)
{
	FILE *f = open_out(path, err);
	if (!f) {
		return -EIO;
	}
	fprintf(f, "# color images\n# file: 'handeye simulate --seed %llu'\n# timestamp filename\n",
	        (unsigned long long)p.opt.seed);
	for (const PlanFrame &fr : p.frames) {
		if (fr.kept) {
			fprintf(f, "%s %s\n", us_text(stamp_us(fr.stamp)).c_str(),
			        frame_name(fr).c_str());
		}
	}
	return close_out(f, path, err);
}

// One DTrack datagram: fr, ts (wrapped at midnight), 6dcal 1, 6d with the
// body when it is tracked (an occluded body is not listed, as DTrack does).
static int format_datagram(const Plan &p, const PlanTrack &s, char *buf, size_t len)
{
	struct dtrack_frame f;
	dtrack_frame_init(&f);
	f.has_fr = 1;
	f.frame = s.frame;
	f.has_ts = 1;
	f.ts = (double)(s.ts_us % kDayUs) * 1e-6;
	f.n_cal = 1;
	f.has_6d = 1;
	f.n_bodies = 0;
	if (s.visible) {
		struct dtrack_body &b = f.bodies[f.n_bodies++];
		b.id = p.opt.body_id;
		b.quality = 1.0;
		b.state = -1;
		b.error_deg = 0;
		for (int i = 0; i < 3; i++) {
			b.pos_mm[i] = s.T_tracker_marker.t[i] * kMmPerM;
			for (int j = 0; j < 3; j++) {
				b.R[3 * i + j] = s.T_tracker_marker.R(i, j);
			}
		}
		dtrack_angles_from_R(b.R, b.angles_deg);
	}
	return dtrack_format(&f, buf, len);
}

int write_tracker_pcap(const std::string &path, const Plan &p, std::string *err)
{
	char msg[256] = "";
	pcapw *w = pcapw_open(path.c_str(), msg, sizeof(msg));
	if (!w) {
		*err = path + ": " + msg;
		return -EIO;
	}
	char buf[kDatagramMax];
	int rc = 0;
	for (const PlanTrack &s : p.track) {
		int n = format_datagram(p, s, buf, sizeof(buf));
		struct timespec ts = {(time_t)(s.capture_us / 1000000),
		                      (long)(s.capture_us % 1000000) * 1000};
		if (n < 0 || (rc = pcapw_write_udp(w, &ts, kTrackerIp, kTrackerPort, kHostIp,
		                                   kDtrackPort, buf, (size_t)n)) < 0) {
			rc = n < 0 ? n : rc;
			break;
		}
	}
	int rc_close = pcapw_close(w);
	if (rc < 0 || rc_close < 0) {
		*err = path + ": cannot write the capture";
		return rc < 0 ? rc : rc_close;
	}
	return 0;
}

// he_tum_write with the message in *err.
static int tum_out(const std::string &path, const std::vector<he_pose> &poses,
                   const std::string &comment, std::string *err)
{
	char msg[512] = "";
	int rc = he_tum_write(path.c_str(), poses.data(), poses.size(), comment.c_str(), msg,
	                      sizeof(msg));
	if (rc < 0) {
		*err = msg;
	}
	return rc;
}

int write_hand_tum(const std::string &path, const Plan &p, std::string *err)
{
	std::vector<he_pose> poses;
	for (const PlanTrack &s : p.track) {
		if (s.visible) {
			poses.push_back(to_pose(s.ts_us * 1e-6, s.T_tracker_marker));
		}
	}
	return tum_out(
	    path, poses,
	    "T_tracker_marker, tracker clock (DTrack ts unwrapped), metres; handeye simulate", err);
}

int write_camera_truth(const std::string &path, const Plan &p, std::string *err)
{
	std::vector<he_pose> poses;
	for (const PlanFrame &f : p.frames) {
		if (f.kept) {
			poses.push_back(to_pose(stamp_us(f.stamp) * 1e-6, f.T_tracker_camera));
		}
	}
	return tum_out(path, poses,
	               "T_tracker_camera (true, metric) at each frame of rgb.txt, camera clock; "
	               "handeye simulate",
	               err);
}

} // namespace sim
} // namespace he

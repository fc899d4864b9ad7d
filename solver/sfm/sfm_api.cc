// sfm_api.cc: the he_sfm_* and he_camera_read part of handeye.h over the
// C++ pipeline of sfm.hh. No exception crosses this API.
#include <Eigen/Geometry>
#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <new>
#include <opencv2/core.hpp>
#include <unistd.h>

#include "capi.hh"
#include "pipeline.hh"
#include "handeye.h"
#include "sfm/sfm.hh"

namespace
{

const int SFM_DEFAULT_FEATURES = 400;
const int SFM_DEFAULT_FRAMES = 1200;
const int SFM_DEFAULT_THREADS = 2;
const int SFM_MIN_SIDE = 64;   // pixels: smaller frames cannot hold the KLT pyramid
const int SFM_MAX_SIDE = 8192; // pixels: larger is not a camera frame
const int SFM_MAX_FEATURES = 5000;
const int SFM_MAX_FRAMES = 100000;
const int SFM_MAX_THREADS = 64;
// Rolling-shutter estimate and refit rounds. A second round (the motion from the
// first's corrected poses) brought the synthetic readout from 29.2 to 29.4 ms of
// 30, but on the real TUM session the tracker then joined 1 of 6 segments
// (82 of 362 frames, X 172 deg off) where one round joins all 6: one round.
const int RS_ROUNDS = 1;
const double RS_HUBER_SIGMAS = 3; // robust loss of the rolling-shutter refit, in noise sigmas

double now_ms()
{
	using namespace std::chrono;
	return duration<double, std::milli>(steady_clock::now().time_since_epoch()).count();
}

void set_err(char *err, size_t len, const char *fmt, const char *a, const char *b)
{
	if (err && len) {
		snprintf(err, len, fmt, a, b);
	}
}

// Reads a numeric matrix node into v (any shape); false if absent or empty.
bool read_mat(const cv::FileStorage &fs, const char *key, cv::Mat &ret)
{
	cv::FileNode n = fs[key];
	if (n.empty()) {
		return false;
	}
	cv::Mat m;
	n >> m;
	if (m.empty()) {
		return false;
	}
	m.convertTo(ret, CV_64F);
	return true;
}

// Fills cam from an opened FileStorage; returns the problem or NULL.
const char *camera_from(const cv::FileStorage &fs, he_camera &cam)
{
	cam = he_camera{};
	cv::FileNode w = fs["image_width"], h = fs["image_height"];
	if (w.empty() || h.empty() || !w.isInt() || !h.isInt()) {
		return "missing or non-integer image_width/image_height";
	}
	cam.width = (int)w;
	cam.height = (int)h;
	if (cam.width < SFM_MIN_SIDE || cam.height < SFM_MIN_SIDE || cam.width > SFM_MAX_SIDE ||
	    cam.height > SFM_MAX_SIDE) {
		return "image size out of range";
	}
	cv::Mat K, D;
	if (!read_mat(fs, "camera_matrix", K) || K.total() != 9) {
		return "missing or malformed camera_matrix (3x3)";
	}
	K = K.reshape(1, 3);
	cam.fx = K.at<double>(0, 0);
	cam.fy = K.at<double>(1, 1);
	cam.cx = K.at<double>(0, 2);
	cam.cy = K.at<double>(1, 2);
	bool finite = std::isfinite(cam.fx) && std::isfinite(cam.fy) && std::isfinite(cam.cx) &&
	              std::isfinite(cam.cy);
	if (!finite || cam.fx <= 0 || cam.fy <= 0) {
		return "camera_matrix has a non-positive or non-finite focal length";
	}
	if (read_mat(fs, "distortion_coefficients", D)) {
		size_t n = D.total();
		if (n != 4 && n != 5 && n != 8) {
			return "distortion_coefficients must have 4, 5 or 8 entries";
		}
		D = D.reshape(1, 1);
		for (size_t i = 0; i < n; i++) {
			cam.dist[i] = D.at<double>(0, (int)i);
			if (!std::isfinite(cam.dist[i])) {
				return "distortion_coefficients not finite";
			}
		}
		cam.n_dist = (int)n;
	}
	return nullptr;
}

} // namespace

extern "C" int he_camera_read(const char *path, he_camera *ret_cam, char *err, size_t errlen)
{
	if (!path || !ret_cam) {
		return -EINVAL;
	}
	try {
		cv::FileStorage fs;
		// checked first: OpenCV would log a failed open on stderr
		if (access(path, R_OK) != 0 || !fs.open(path, cv::FileStorage::READ)) {
			set_err(err, errlen, "%s: cannot open%s", path, "");
			return -ENOENT;
		}
		he_camera cam;
		const char *why = camera_from(fs, cam);
		if (why) {
			set_err(err, errlen, "%s: %s", path, why);
			return -EINVAL;
		}
		*ret_cam = cam;
		return 0;
	} catch (const cv::Exception &e) {
		set_err(err, errlen, "%s: not an OpenCV FileStorage file (%s)", path,
		        e.err.c_str());
	} catch (const std::exception &e) {
		set_err(err, errlen, "%s: %s", path, e.what());
	} catch (...) {
		set_err(err, errlen, "%s: unreadable%s", path, "");
	}
	return -EINVAL;
}

struct he_sfm {
	he_sfm_options opt;
	bool has_cam = false;
	he_camera cam{};
	he::sfm::Tracker *tracker = nullptr;
	std::string err;
	std::vector<std::string> notes;
	int width = 0, height = 0;
	double last_t = -INFINITY;
	double track_ms = 0;
	std::vector<double> frame_ms; // tracking time of each frame held
	he::sfm::Recon recon;         // of the last he_sfm_run (for he_sfm_refine)
	bool have_recon = false;
	// the tracks corrected for the rolling shutter, when the last he_sfm_run
	// found one (recon was made from them)
	he::sfm::TrackSet rs_tracks;
	bool rs_applied = false;
	double readout_s = 0;
	// the gate's limits of the last he_sfm_solve (defaults before one), for
	// the sigma that he_sfm_refine replaces
	he_solve_options gate{};
	bool have_gate = false;
};

extern "C" void he_sfm_options_init(he_sfm_options *o)
{
	if (!o) {
		return;
	}
	memset(o, 0, sizeof(*o));
	o->max_features = SFM_DEFAULT_FEATURES;
	o->max_frames = SFM_DEFAULT_FRAMES;
	o->seed = 1;
	o->threads = SFM_DEFAULT_THREADS;
	o->pp_tolerance_px = HE_PP_TOLERANCE_PX;
}

extern "C" he_sfm *he_sfm_new(const he_sfm_options *opt, const he_camera *cam)
{
	he_sfm_options o;
	he_sfm_options_init(&o);
	if (opt) {
		o = *opt;
	}
	bool sane = o.max_features >= 8 && o.max_features <= SFM_MAX_FEATURES &&
	            o.max_frames >= 2 && o.max_frames <= SFM_MAX_FRAMES && o.threads >= 1 &&
	            o.threads <= SFM_MAX_THREADS && o.pp_tolerance_px >= 0 &&
	            o.pp_tolerance_px <= HE_PP_TOLERANCE_MAX_PX;
	if (!sane) {
		return nullptr;
	}
	if (cam && (cam->width < SFM_MIN_SIDE || cam->height < SFM_MIN_SIDE || !(cam->fx > 0) ||
	            !(cam->fy > 0) || cam->n_dist < 0 || cam->n_dist > 8)) {
		return nullptr;
	}
	he_sfm *s = nullptr;
	try {
		s = new he_sfm;
		s->opt = o;
		if (cam) {
			s->has_cam = true;
			s->cam = *cam;
		}
		he::sfm::TrackerOptions to;
		to.max_features = o.max_features;
		s->tracker = new he::sfm::Tracker(to);
		return s;
	} catch (...) {
		if (s) {
			delete s->tracker;
		}
		delete s;
		return nullptr;
	}
}

extern "C" void he_sfm_free(he_sfm *s)
{
	if (!s) {
		return;
	}
	delete s->tracker;
	delete s;
}

extern "C" const char *he_sfm_errmsg(const he_sfm *s)
{
	return s ? s->err.c_str() : "no sfm handle";
}

namespace
{

// Checks a frame against the handle's size, time and capacity.
int check_frame(he_sfm *s, const he_image *img)
{
	char b[160];
	if (!img || !img->data || img->width < SFM_MIN_SIDE || img->height < SFM_MIN_SIDE ||
	    img->width > SFM_MAX_SIDE || img->height > SFM_MAX_SIDE || img->stride < img->width) {
		s->err = "frame malformed (no data, size out of range or stride below width)";
		return -EINVAL;
	}
	int want_w = s->width, want_h = s->height;
	if (!want_w && s->has_cam) {
		want_w = s->cam.width;
		want_h = s->cam.height;
	}
	if (want_w && (img->width != want_w || img->height != want_h)) {
		snprintf(b, sizeof(b), "frame is %dx%d, expected %dx%d", img->width, img->height,
		         want_w, want_h);
		s->err = b;
		return -EINVAL;
	}
	if (!std::isfinite(img->t) || img->t <= s->last_t) {
		snprintf(b, sizeof(b), "frame time %.6f does not increase (last %.6f)", img->t,
		         s->last_t);
		s->err = b;
		return -EINVAL;
	}
	if ((int)s->tracker->set().frame_tracks.size() >= s->opt.max_frames) {
		s->err = "more frames than max_frames";
		return -ENOSPC;
	}
	return 0;
}

} // namespace

extern "C" int he_sfm_add_frame(he_sfm *s, const he_image *img)
{
	if (!s) {
		return -EINVAL;
	}
	int rc = check_frame(s, img);
	if (rc < 0) {
		return rc;
	}
	return he::capi_guard(s->err, "tracking failed", [&]() {
		double t0 = now_ms();
		cv::Mat view(img->height, img->width, CV_8UC1, const_cast<uint8_t *>(img->data),
		             (size_t)img->stride);
		s->tracker->add(view, img->t);
		s->width = img->width;
		s->height = img->height;
		s->last_t = img->t;
		double ms = now_ms() - t0;
		s->track_ms += ms;
		s->frame_ms.push_back(ms);
		return 0;
	});
}

extern "C" int he_sfm_forget_before(he_sfm *s, double t)
{
	if (!s || std::isnan(t)) {
		return -EINVAL;
	}
	return he::capi_guard(s->err, "forgetting frames failed", [&]() {
		const std::vector<double> &st = s->tracker->set().stamps;
		int n = (int)(std::lower_bound(st.begin(), st.end(), t) - st.begin());
		if (n > 0) {
			s->tracker->forget_before(n);
			s->frame_ms.erase(s->frame_ms.begin(), s->frame_ms.begin() + n);
			s->have_recon = false; // a reconstruction's frame numbers are gone
			s->rs_applied = false;
		}
		return n;
	});
}

extern "C" he_sfm *he_sfm_window(const he_sfm *s, double t0, double t1, double t_shift,
                                 size_t *ret_n)
{
	if (!s || !(t0 <= t1) || !std::isfinite(t_shift)) {
		return nullptr;
	}
	he_sfm *w = he_sfm_new(&s->opt, s->has_cam ? &s->cam : nullptr);
	if (!w) {
		return nullptr;
	}
	try {
		const he::sfm::TrackSet &ts = s->tracker->set();
		const std::vector<double> &st = ts.stamps;
		int a = (int)(std::lower_bound(st.begin(), st.end(), t0) - st.begin());
		int b = (int)(std::upper_bound(st.begin(), st.end(), t1) - st.begin());
		he::sfm::TrackSet &ws = w->tracker->set();
		ws = he::sfm::track_window(ts, a, b, nullptr);
		for (double &x : ws.stamps) {
			x -= t_shift;
		}
		w->width = s->width;
		w->height = s->height;
		w->last_t = ws.stamps.empty() ? -INFINITY : ws.stamps.back();
		w->frame_ms.assign(s->frame_ms.begin() + a, s->frame_ms.begin() + b);
		for (double ms : w->frame_ms) {
			w->track_ms += ms;
		}
		if (ret_n) {
			*ret_n = (size_t)(b - a);
		}
		return w;
	} catch (...) {
		he_sfm_free(w);
		return nullptr;
	}
}

namespace
{

// "frames 3-5: why; frame 9: why" for the unregistered frames that are not
// in another segment (skip; the segment list names those).
std::string note_summary(const std::vector<std::string> &why, const std::vector<char> &reg,
                         const std::vector<char> &skip)
{
	std::string out;
	size_t n = why.size();
	for (size_t i = 0; i < n;) {
		if (reg[i] || skip[i]) {
			i++;
			continue;
		}
		size_t j = i;
		while (j + 1 < n && !reg[j + 1] && !skip[j + 1] && why[j + 1] == why[i]) {
			j++;
		}
		char b[64];
		if (j > i) {
			snprintf(b, sizeof(b), "frames %zu-%zu: ", i, j);
		} else {
			snprintf(b, sizeof(b), "frame %zu: ", i);
		}
		out += (out.empty() ? "" : "; ") + std::string(b) + why[i];
		i = j + 1;
	}
	if (out.empty()) {
		bool any = std::find(skip.begin(), skip.end(), 1) != skip.end();
		return any ? "every other frame is in a segment" : "all frames registered";
	}
	return "not registered: " + out;
}

// T_world_camera of a world->camera camera, as a he_pose.
he_pose pose_of(const he::sfm::Cam &c, double t)
{
	Eigen::Matrix3d R = he::sfm::cam_R(c).transpose();
	Eigen::Vector3d p = he::sfm::cam_center(c);
	Eigen::Quaterniond q(R);
	q.normalize();
	if (q.w() < 0) {
		q.coeffs() *= -1;
	}
	he_pose o;
	o.t = t;
	o.p[0] = p.x();
	o.p[1] = p.y();
	o.p[2] = p.z();
	o.q[0] = q.w();
	o.q[1] = q.x();
	o.q[2] = q.y();
	o.q[3] = q.z();
	return o;
}

void fill_summary(const he_sfm *s, const he::sfm::Recon &r, double ms, he_sfm_summary &sum)
{
	const he::sfm::TrackSet &ts = s->tracker->set();
	sum = he_sfm_summary{};
	sum.frames_in = (int)ts.frame_tracks.size();
	sum.frames_registered = r.n_registered;
	int tracks = 0;
	for (const he::sfm::Track &t : ts.tracks) {
		tracks += t.px.size() >= 2;
	}
	sum.tracks = tracks;
	sum.tracks_relinked = (int)ts.relinked;
	for (size_t tr = 0; tr < ts.link.size() && tr < r.track_point.size(); tr++) {
		int p = r.track_point[tr];
		sum.relinked_shared += ts.link[tr] >= 0 && p >= 0 &&
		                       he::sfm::linked_point(ts, r.track_point, ts.link[tr]) == p;
	}
	for (int p : r.track_point) {
		sum.points += p >= 0;
	}
	sum.reproj_rms_px = r.rms_px;
	sum.intrinsics_known = s->has_cam;
	sum.fx_estimated = r.intr.focal();
	sum.k1_estimated = s->has_cam ? 0 : r.intr.k1;
	sum.k2_estimated = s->has_cam ? 0 : r.intr.k2;
	sum.track_ms = s->track_ms;
	sum.elapsed_ms = s->track_ms + ms;
	sum.init_frames[0] = r.init_a;
	sum.init_frames[1] = r.init_b;
	sum.observations = r.observations;
	snprintf(sum.message, sizeof(sum.message), "%s", r.message.c_str());
}

} // namespace

extern "C" int he_sfm_run(he_sfm *s, he_pose *ret_poses, size_t cap, size_t *ret_n,
                          he_sfm_summary *ret_summary)
{
	if (!s || !ret_n || (cap && !ret_poses)) {
		return -EINVAL;
	}
	return he::capi_guard(s->err, "reconstruction failed", [&]() {
		double t0 = now_ms();
		const he::sfm::TrackSet &ts = s->tracker->set();
		he::sfm::ReconOptions ro;
		ro.threads = s->opt.threads;
		ro.seed = s->opt.seed;
		ro.verbose = getenv("HE_SFM_VERBOSE") != nullptr;
		if (ro.verbose) {
			fprintf(stderr,
			        "tracks: %zu, %ld re-found by descriptor after KLT lost them\n",
			        ts.tracks.size(), ts.relinked);
		}
		double blur_thr = 0, sharp_med = 0;
		std::vector<char> blurred = he::sfm::blurred_frames(ts, &blur_thr, &sharp_med);
		ro.no_key = &blurred;
		he::sfm::Recon r;
		const he_camera *cam = s->has_cam ? &s->cam : nullptr;
		bool ok = he::sfm::reconstruct(ts, cam, ro, r);
		s->rs_applied = false;
		s->readout_s = 0;
		std::string rs_note;
		if (ok) {
			// rolling shutter: the readout from this reconstruction; if it
			// matters, the reconstruction adjusted on the corrected tracks
			double t_rs = now_ms();
			// a further round takes the motion from the previous one's
			// corrected poses (the first's come from poses the shutter bent)
			for (int round = 0; round < RS_ROUNDS; round++) {
				he::sfm::FrameMotion m = he::sfm::frame_motion(ts, r);
				he::sfm::Readout rd = he::sfm::estimate_readout(
				    ts, r, m, r.rms_px / std::sqrt(2.0), s->opt.threads);
				if (ro.verbose) {
					fprintf(stderr, "rolling shutter, round %d: %s (%.0f ms)\n",
					        round + 1, rd.why.c_str(), now_ms() - t_rs);
				}
				if (!rd.applied) {
					break;
				}
				// the same segments and registrations, adjusted on the
				// corrected observations (a second reconstruction from them
				// broke the chain elsewhere and lost frames)
				s->rs_tracks = he::sfm::rs_corrected(ts, r, m, rd.readout_s);
				he::sfm::refit(s->rs_tracks, r,
				               RS_HUBER_SIGMAS * r.rms_px / std::sqrt(2.0),
				               s->opt.threads);
				s->rs_applied = true;
				s->readout_s = rd.readout_s;
				char b[64];
				snprintf(b, sizeof(b),
				         "rolling shutter corrected (readout %.1f ms)",
				         rd.readout_s * 1e3);
				rs_note = b;
			}
		}
		size_t nf = ts.frame_tracks.size();
		s->notes.assign(nf, "");
		r.registered.resize(nf, 0);
		r.why_not.resize(nf, "not reached");
		std::vector<char> other(nf, 0); // registered in a segment not returned
		for (size_t i = 0; i < nf; i++) {
			if (!r.registered[i]) {
				s->notes[i] = r.why_not[i].empty() ? "not reached" : r.why_not[i];
			}
			for (size_t g = 0; g < r.segments.size(); g++) {
				other[i] |= (int)g != r.segment && (int)i >= r.segments[g].first &&
				            (int)i <= r.segments[g].second && !r.registered[i];
			}
		}
		if (ok) {
			// reconstruct's message: the segments, if the chain broke
			r.message = (r.message.empty() ? "" : r.message + "; ") +
			            note_summary(s->notes, r.registered, other);
			if (!rs_note.empty()) {
				r.message = rs_note + "; " + r.message;
			}
		}
		he_sfm_summary sum;
		fill_summary(s, r, now_ms() - t0, sum);
		sum.frames_blurred = (int)std::count(blurred.begin(), blurred.end(), 1);
		sum.blur_threshold = blur_thr;
		sum.sharpness_median = sharp_med;
		sum.segments = std::max<int>(1, (int)r.segments.size());
		sum.segment_frames = r.n_registered;
		for (size_t g = 0; g < r.parts.size(); g++) {
			sum.segment_frames += (int)g != r.segment ? r.parts[g].n_registered : 0;
		}
		if (ret_summary) {
			*ret_summary = sum;
		}
		s->recon = r;
		s->have_recon = ok && r.n_registered > 0;
		if (!ok || r.n_registered == 0) {
			s->err = r.message;
			return -ENODATA;
		}
		if ((size_t)r.n_registered > cap) {
			s->err = "more registered frames than the pose buffer holds";
			return -ENOSPC;
		}
		size_t n = 0;
		for (size_t i = 0; i < nf; i++) {
			if (r.registered[i]) {
				ret_poses[n++] = pose_of(r.cams[i], ts.stamps[i]);
			}
		}
		*ret_n = n;
		return 0;
	});
}

extern "C" const char *he_sfm_frame_note(const he_sfm *s, size_t i)
{
	if (!s || i >= s->notes.size()) {
		return nullptr;
	}
	return s->notes[i].c_str();
}

namespace
{

const double REFINE_MAX_SIGMAS = 5;      // refined X this far from he_solve's: not applied
const double HAND_MIN_SIGMA_RAD = 1e-5;  // floors of the tracker noise prior (a noise-free
const double HAND_MIN_SIGMA_M = 1e-6;    // stream would otherwise pin the poses exactly)
const double FRAME_MIN_SIGMA_S = 1e-5;   // floor of the frame stamp jitter prior
const double TWIST_H_S = 0.005;          // half step of the hand velocity's central difference
const double READOUT_PRIOR_FRAMES = 0.5; // prior sigma of the readout, in frame intervals

void note(he_result *r, const std::string &why)
{
	snprintf(r->refine_note, sizeof(r->refine_note), "%s", why.c_str());
}

Eigen::Isometry3d iso_of(const double T[4][4])
{
	Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
	for (int a = 0; a < 3; a++) {
		for (int b = 0; b < 3; b++) {
			X.linear()(a, b) = T[a][b];
		}
		X.translation()[a] = T[a][3];
	}
	return X;
}

Eigen::Isometry3d iso_of(const he_pose &p)
{
	he::Rigid g = he::pose_rigid(p);
	Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
	X.linear() = g.R;
	X.translation() = g.t;
	return X;
}

// Writes X into r's T, q, t.
void put_X(he_result *r, const Eigen::Isometry3d &X)
{
	he::Rigid g;
	g.R = X.linear();
	g.t = X.translation();
	he::result_set_transform(r, g);
}

} // namespace

extern "C" int he_sfm_refine(he_sfm *s, const he_pose *hand, size_t n_hand, double max_gap_s,
                             he_result *r)
{
	if (!s || !r || (n_hand && !hand) || !(max_gap_s > 0)) {
		return -EINVAL;
	}
	if (!s->have_recon) {
		return -ENODATA;
	}
	r->refined = 0;
	r->refine_readout_s = 0;
	r->refine_note[0] = '\0';
	if (r->status == HE_STATUS_FAILED) {
		note(r, "not run: the hand-eye solve failed");
		return 0;
	}
	return he::capi_guard(s->err, "tracker-aided adjustment failed", [&]() {
		// the tracks the reconstruction was made from (corrected for the
		// rolling shutter where he_sfm_run applied a readout); the adjustment
		// models what readout is left itself, with the tracker's motion, from
		// 0 (docs/sfm.md: on the observations as recorded, with the readout
		// from he_sfm_run's, it did worse on the simulated fast sessions: the
		// hand's velocity is noisier than the reconstruction's smooth one)
		const he::sfm::TrackSet &ts = s->rs_applied ? s->rs_tracks : s->tracker->set();
		size_t nf = s->recon.cams.size();
		std::vector<char> has(nf, 0);
		std::vector<Eigen::Isometry3d> H(nf, Eigen::Isometry3d::Identity());
		std::vector<he::sfm::Twist> V(nf, he::sfm::Twist::Zero());
		for (size_t i = 0; i < nf && i < ts.stamps.size(); i++) {
			double t = ts.stamps[i] + r->time_offset_s;
			he_pose hp, ha, hb;
			if (he_interp_pose(hand, n_hand, t, max_gap_s, &hp) == 0) {
				has[i] = 1;
				H[i] = iso_of(hp);
			}
			if (has[i] &&
			    he_interp_pose(hand, n_hand, t - TWIST_H_S, max_gap_s, &ha) == 0 &&
			    he_interp_pose(hand, n_hand, t + TWIST_H_S, max_gap_s, &hb) == 0) {
				Eigen::Isometry3d D = iso_of(ha).inverse() * iso_of(hb);
				Eigen::AngleAxisd w(D.linear());
				V[i].head<3>() = H[i].linear().transpose() * iso_of(ha).linear() *
				                 (w.angle() * w.axis()) / (2 * TWIST_H_S);
				V[i].tail<3>() =
				    H[i].linear().transpose() *
				    (iso_of(hb).translation() - iso_of(ha).translation()) /
				    (2 * TWIST_H_S);
			}
		}
		he::sfm::HandBAOptions o;
		double sr = 0, sp = 0;
		he::sfm::pose_stream_noise(hand, n_hand, max_gap_s, sr, sp);
		o.hand_sigma_rot_rad = std::max(sr, HAND_MIN_SIGMA_RAD);
		o.hand_sigma_pos_m = std::max(sp, HAND_MIN_SIGMA_M);
		o.frame_sigma_s = std::max(he::sfm::stamp_jitter(ts.stamps), FRAME_MIN_SIGMA_S);
		o.threads = s->opt.threads;
		o.pp_sigma_px = s->recon.intr.known ? 0 : s->opt.pp_tolerance_px;
		o.readout_sigma_s = READOUT_PRIOR_FRAMES * he::sfm::stamp_interval(ts.stamps);
		if (getenv("HE_SFM_VERBOSE")) {
			fprintf(
			    stderr,
			    "refine: hand noise %.4f deg, %.4f mm per axis; frame jitter %.3f ms\n",
			    sr * 180 / M_PI, sp * 1e3, o.frame_sigma_s * 1e3);
		}
		Eigen::Isometry3d X0 = iso_of(r->T_marker_camera);
		he::sfm::HandBAResult b =
		    he::sfm::hand_bundle(ts, s->recon, has, H, V, X0, r->scale_m_per_eye_unit, o);
		if (!b.ok) {
			note(r, b.why);
			return 0;
		}
		if (getenv("HE_SFM_VERBOSE")) {
			Eigen::Quaterniond q(b.X.linear());
			fprintf(stderr,
			        "refine: X t %.4f %.4f %.4f m, q %.5f %.5f %.5f %.5f (x y z w), "
			        "offset correction %.2f ms, readout left %.1f ms\n",
			        b.X.translation().x(), b.X.translation().y(), b.X.translation().z(),
			        q.x(), q.y(), q.z(), q.w(), b.offset_correction_s * 1e3,
			        b.readout_s * 1e3);
		}
		Eigen::AngleAxisd dR(b.X.linear() * X0.linear().transpose());
		double shift_deg = dR.angle() * 180 / M_PI;
		double shift_mm = (b.X.translation() - X0.translation()).norm() * 1e3;
		double sig_rot = std::sqrt(b.cov_X.topLeftCorner<3, 3>().trace()) * 180 / M_PI;
		double sig_mm = std::sqrt(b.cov_X.bottomRightCorner<3, 3>().trace()) * 1e3;
		r->refine_shift_deg = shift_deg;
		r->refine_shift_mm = shift_mm;
		r->refine_rms_px = b.rms_px;
		r->refine_f_px = s->recon.intr.known ? s->recon.intr.cam.fx : b.f;
		r->refine_frames = b.frames;
		r->refine_readout_s = s->readout_s + b.readout_s; // s->readout_s: 0 unless applied
		r->refine_observations = b.observations;
		double lim_deg = REFINE_MAX_SIGMAS * std::hypot(sig_rot, r->sigma_rot_deg);
		double lim_mm = REFINE_MAX_SIGMAS * std::hypot(sig_mm, r->sigma_trans_mm);
		if (shift_deg > lim_deg || shift_mm > lim_mm) {
			char why[128];
			snprintf(why, sizeof(why),
			         "not applied: it moved X by %.2f deg, %.2f mm (more than 5 sigma)",
			         shift_deg, shift_mm);
			note(r, why);
			// two estimates from the same data that disagree beyond their
			// uncertainties: neither is publishable
			if (r->status == HE_STATUS_OK) {
				r->status = HE_STATUS_REJECTED;
				snprintf(
				    r->reason, sizeof(r->reason),
				    "the image observations tied to the tracker disagree with the "
				    "solve by %.2f deg, %.1f mm (beyond 5 sigma): the eye poses "
				    "are "
				    "distorted%s",
				    shift_deg, shift_mm,
				    s->recon.intr.known
				        ? "; record again with slower, wider motion"
				        : " (focal length estimated: give camera.yaml)");
			}
			return 0;
		}
		put_X(r, b.X);
		r->scale_m_per_eye_unit = b.scale;
		r->time_offset_s += b.offset_correction_s;
		r->sigma_rot_deg = sig_rot;
		r->sigma_trans_mm = sig_mm;
		r->refined = 1;
		// the adjustment's sigma is the published one: held to the gate's
		// limits as the solve's was (an ok result above them is rejected)
		if (r->status == HE_STATUS_OK) {
			he_solve_options g;
			he_solve_options_init(&g);
			he::gate_sigma(s->have_gate ? s->gate : g, r);
		}
		return 0;
	});
}

extern "C" int he_sfm_solve(he_sfm *s, const he_solve_options *opt, const he_pose *hand,
                            size_t n_hand, he_result *ret, int *ret_segments, int *ret_frames)
{
	if (!s || !ret || (n_hand && !hand)) {
		return -EINVAL;
	}
	if (!s->have_recon) {
		s->err = "no reconstruction: he_sfm_run first";
		return -ENODATA;
	}
	he_solve_options o;
	he_solve_options_init(&o);
	if (opt) {
		o = *opt;
	}
	s->gate = o;
	s->gate.method = nullptr; // not kept: the caller's string
	s->have_gate = true;
	return he::capi_guard(s->err, "segment solve failed", [&]() {
		const he::sfm::TrackSet &ts = s->tracker->set();
		const he::sfm::Recon &r = s->recon;
		auto poses_of = [&](const he::sfm::Recon &p) {
			std::vector<he_pose> v;
			for (size_t i = 0; i < p.cams.size() && i < ts.stamps.size(); i++) {
				if (i < p.registered.size() && p.registered[i]) {
					v.push_back(pose_of(p.cams[i], ts.stamps[i]));
				}
			}
			return v;
		};
		std::vector<he_pose> hv(hand, hand + n_hand);
		if (!r.parts.empty()) {
			std::vector<std::vector<he_pose>> segs;
			for (const he::sfm::Recon &p : r.parts) {
				segs.push_back(poses_of(p));
			}
			he::sfm::SegmentSolve ss = he::sfm::solve_segments(o, hv, segs);
			if (ss.rc < 0) {
				s->err = ss.err;
				return ss.rc;
			}
			if (ss.ok && ss.used.size() > 1) {
				*ret = ss.res;
				if (ret_segments) {
					*ret_segments = (int)ss.used.size();
				}
				if (ret_frames) {
					*ret_frames = (int)ss.joined.size();
				}
				// the joined reconstruction (tracker frame, metres) for
				// he_sfm_refine
				size_t parts = r.parts.size();
				s->recon = he::sfm::join_parts(r, ss.used, ss.S);
				if (getenv("HE_SFM_VERBOSE")) {
					fprintf(stderr,
					        "segments: %zu of %zu joined by the tracker, %d "
					        "rounds\n",
					        ss.used.size(), parts, ss.rounds);
				}
				return 0;
			}
			if (getenv("HE_SFM_VERBOSE")) {
				fprintf(
				    stderr,
				    "segments: not joined (%s), the returned one solved alone\n",
				    ss.err.c_str());
			}
		}
		std::vector<he_pose> eye = poses_of(r);
		he_solver *sv = he_solver_new(&o);
		if (!sv) {
			s->err = "cannot make a solver (options)";
			return -EINVAL;
		}
		int rc = he_solve(sv, hv.data(), hv.size(), eye.data(), eye.size(), ret);
		if (rc < 0) {
			s->err = he_solver_errmsg(sv);
		}
		he_solver_free(sv);
		if (ret_segments) {
			*ret_segments = 1;
		}
		if (ret_frames) {
			*ret_frames = (int)eye.size();
		}
		return rc;
	});
}

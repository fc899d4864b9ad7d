// recon.cc: incremental reconstruction of a track set (see sfm.hh).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <atomic>
#include <numeric>
#include <thread>

#include "sfm/sfm.hh"

namespace he
{
namespace sfm
{

namespace
{

const double CHI2_2DOF_99 = 9.21;      // 99% quantile of chi-square, 2 dof
const double RAYLEIGH_MEDIAN = 1.1774; // median of |e| / sigma for 2-D normal e
const double SIGMA_MIN_PX = 0.1;       // the residual-based noise estimate's floor
const int MIN_TRACK_VIEWS = 2;
const int INIT_MIN_FLOW_PX = 8; // median flow before a pair is tried at all
const int INIT_MAX_START = 5;   // first frames tried as the pair's first view
const int INIT_START_STEP = 10; // frames between them
const int FINAL_BA_ITERS = 50;
const int MERGE_BA_ITERS = 15; // after merging revisits: from a converged start
const int GLOBAL_BA_ITERS = 20;
const int LOCAL_BA_ITERS = 8;
const int MIN_FRAMES_INTRINSICS = 8; // registered frames before f, k1, k2 are freed

// Incremental reconstruction over the frames [lo, hi] of a track set.
class Builder
{
      public:
	Builder(const TrackSet &ts, const ReconOptions &o, const Intrinsics &in, Recon &r)
	    : ts_(ts), o_(o), r_(r)
	{
		size_t nf = ts.frame_tracks.size(), nt = ts.tracks.size();
		r_.intr = in;
		r_.cams.assign(nf, Cam());
		r_.registered.assign(nf, 0);
		r_.why_not.assign(nf, "");
		r_.points.clear();
		r_.track_point.assign(nt, -1);
		bad_.resize(nt);
		retired_.assign(nt, 0);
		key_.assign(nf, 0);
		for (size_t i = 0; i < nt; i++) {
			bad_[i].assign(ts.tracks[i].px.size(), 0);
		}
		sigma_px_ = o.noise_px;
		normalize_all();
	}

	bool find_pair(int lo, int hi, int &ret_a, int &ret_b, std::string &why);
	bool start(int a, int b);
	void extend(int lo, int hi, bool refine_intr);
	int bridged() const
	{
		return bridged_;
	}
	int adopted() const
	{
		return adopted_;
	}
	void finish(bool refine_intr);

      private:
	void normalize_all();
	double thresh_px() const
	{
		return std::sqrt(CHI2_2DOF_99) * std::max(sigma_px_, o_.noise_px);
	}
	double thresh_n() const
	{
		return thresh_px() / r_.intr.focal();
	}
	// What frame k's resection reads: the points it sees, its observations,
	// and the re-found tracks that would adopt a linked point.
	struct Seen {
		std::vector<Eigen::Vector3d> X;
		std::vector<Eigen::Vector2d> x;
		std::vector<std::pair<int, int>> adopt; // (track, point)
	};
	void gather(int k, Seen &s) const;
	Resect resect_seen(int k, int nb, const Seen &s) const
	{
		return resect(s.X, s.x, r_.cams[nb], thresh_n(), o_.min_resect_inliers,
		              o_.seed + k);
	}
	bool apply(int k, const Seen &s, const Resect &rs);
	bool register_frame(int k, int nb);
	bool bridge(int k, int nb);
	void triangulate_frame(int k, double min_angle_deg);
	void add_keyframe(int k, bool refine_intr);
	void collect(const std::vector<char> &cam_used, const std::vector<char> &point_used,
	             BAProblem &p);
	void adjust(const std::vector<int> &free_cams, int iters, bool refine_intr);
	void filter_outliers(const BAProblem &p);
	void reresect_others();
	int merge_revisits();
	double joint_rms_px(int a, int b) const;
	double track_rms_px(int tr, const Eigen::Vector3d &X) const;
	Eigen::Vector2d n_of(int tr, int frame) const
	{
		const cv::Point2d &q = nrm_[tr][frame - ts_.tracks[tr].first];
		return Eigen::Vector2d(q.x, q.y);
	}

	const TrackSet &ts_;
	const ReconOptions &o_;
	Recon &r_;
	std::vector<std::vector<cv::Point2d>> nrm_; // per track, normalised observations
	std::vector<std::vector<char>> bad_;        // per track observation: outlier
	std::vector<char> retired_;                 // per track: point dropped, not retried
	std::vector<int> order_;                    // keyframes in registration order
	std::vector<char> key_;                     // per frame: a keyframe (in adjustments)
	int n_registered_ = 0;
	int since_local_ = 0;
	int last_global_ = 0;
	double sigma_px_;
	int gauge_ = -1;
	int bridged_ = 0; // frames registered only after bridging
	int adopted_ = 0; // re-found tracks given the point of the track they continue
};

void Builder::normalize_all()
{
	nrm_.resize(ts_.tracks.size());
	for (size_t i = 0; i < ts_.tracks.size(); i++) {
		r_.intr.normalize(ts_.tracks[i].px, nrm_[i]);
	}
}

// The first frame a (of a few candidates) and the first b after it whose
// common tracks show enough flow and whose essential matrix gives enough
// parallax with enough inliers.
bool Builder::find_pair(int lo, int hi, int &ret_a, int &ret_b, std::string &why)
{
	why = "too little camera motion: no two frames with " +
	      std::to_string((int)o_.min_init_angle_deg) + " degrees of parallax";
	bool any_flow = false;
	for (int s = 0; s < INIT_MAX_START; s++) {
		int a = lo + s * INIT_START_STEP;
		if (a >= hi) {
			break;
		}
		for (int b = a + 1; b <= hi; b++) {
			std::vector<Eigen::Vector2d> xa, xb;
			std::vector<double> flow;
			for (int tr : ts_.frame_tracks[b]) {
				if (!ts_.tracks[tr].in(a)) {
					continue;
				}
				xa.push_back(n_of(tr, a));
				xb.push_back(n_of(tr, b));
				flow.push_back((xa.back() - xb.back()).norm() * r_.intr.focal());
			}
			if ((int)xa.size() < o_.min_init_inliers) {
				if (!any_flow) {
					why = "too few tracked features (" +
					      std::to_string(xa.size()) + " between frames " +
					      std::to_string(a) + " and " + std::to_string(b) +
					      "): too little texture?";
				}
				break;
			}
			std::nth_element(flow.begin(), flow.begin() + flow.size() / 2, flow.end());
			if (flow[flow.size() / 2] < INIT_MIN_FLOW_PX) {
				continue;
			}
			any_flow = true;
			TwoView tv = two_view(xa, xb, thresh_n(), o_.min_init_angle_deg, o_.seed);
			if (tv.ok && (int)tv.inliers.size() >= o_.min_init_inliers) {
				ret_a = a;
				ret_b = b;
				return true;
			}
		}
	}
	return false;
}

// Two-view start: cameras a (identity) and b, their common points, BA.
bool Builder::start(int a, int b)
{
	std::vector<Eigen::Vector2d> xa, xb;
	std::vector<int> ids;
	for (int tr : ts_.frame_tracks[b]) {
		if (ts_.tracks[tr].in(a)) {
			xa.push_back(n_of(tr, a));
			xb.push_back(n_of(tr, b));
			ids.push_back(tr);
		}
	}
	TwoView tv = two_view(xa, xb, thresh_n(), o_.min_init_angle_deg, o_.seed);
	if (!tv.ok) {
		r_.message = "initial pair failed: " + tv.why;
		return false;
	}
	r_.cams[a] = Cam();
	r_.cams[b] = tv.b;
	r_.registered[a] = r_.registered[b] = 1;
	key_[a] = key_[b] = 1;
	n_registered_ = 2;
	order_ = {a, b};
	gauge_ = a;
	r_.init_a = a;
	r_.init_b = b;
	for (size_t i = 0; i < tv.inliers.size(); i++) {
		r_.track_point[ids[tv.inliers[i]]] = (int)r_.points.size();
		r_.points.push_back(tv.X[i]);
	}
	adjust({b}, GLOBAL_BA_ITERS, false);
	last_global_ = 2;
	return true;
}

void Builder::gather(int k, Seen &s) const
{
	s.X.clear();
	s.x.clear();
	s.adopt.clear();
	// a track re-found by descriptor (TrackSet::link) brings the point of the
	// track it continues; adopted in apply() if the pose agrees with it
	for (int tr : ts_.frame_tracks[k]) {
		int p = r_.track_point[tr];
		if (bad_[tr][k - ts_.tracks[tr].first]) {
			continue;
		}
		if (p < 0 && !retired_[tr]) {
			p = linked_point(ts_, r_.track_point, tr);
			if (p >= 0) {
				s.adopt.push_back({tr, p});
			}
		}
		if (p < 0) {
			continue;
		}
		s.X.push_back(r_.points[p]);
		s.x.push_back(n_of(tr, k));
	}
}

// Resects frame k from the points it sees, starting at frame nb's pose.
bool Builder::register_frame(int k, int nb)
{
	Seen s;
	gather(k, s);
	return apply(k, s, resect_seen(k, nb, s));
}

// Frame k's resection rs from what it saw, s: adopted points, its pose, its
// observations that disagree with it marked.
bool Builder::apply(int k, const Seen &s, const Resect &rs)
{
	if (!rs.ok) {
		r_.why_not[k] = rs.why;
		return false;
	}
	for (auto [tr, p] : s.adopt) {
		Eigen::Vector2d q;
		if (project(rs.cam, r_.points[p], q) && (q - n_of(tr, k)).norm() <= thresh_n()) {
			r_.track_point[tr] = p;
			adopted_++;
		}
	}
	r_.cams[k] = rs.cam;
	r_.registered[k] = 1;
	n_registered_++;
	for (int tr : ts_.frame_tracks[k]) {
		int p = r_.track_point[tr];
		if (p < 0) {
			continue;
		}
		Eigen::Vector2d q;
		bool front = project(rs.cam, r_.points[p], q);
		if (!front || (q - n_of(tr, k)).norm() > thresh_n()) {
			bad_[tr][k - ts_.tracks[tr].first] = 1;
		}
	}
	return true;
}

// Triangulates the tracks of frame k that have no point yet, from k and the
// registered frame of the track furthest from it, if their rays meet at
// min_angle_deg or more; every registered view must agree with it.
void Builder::triangulate_frame(int k, double min_angle_deg)
{
	double min_angle = min_angle_deg * M_PI / 180;
	for (int tr : ts_.frame_tracks[k]) {
		if (r_.track_point[tr] >= 0 || retired_[tr]) {
			continue;
		}
		const Track &t = ts_.tracks[tr];
		int far = -1;
		for (int f = t.first; f <= t.last(); f++) {
			if (r_.registered[f] && key_[f] && f != k &&
			    (far < 0 || std::abs(f - k) > std::abs(far - k))) {
				far = f;
			}
		}
		if (far < 0) {
			continue;
		}
		Eigen::Vector3d X;
		if (!triangulate({r_.cams[far], r_.cams[k]}, {n_of(tr, far), n_of(tr, k)}, X)) {
			continue;
		}
		if (ray_angle(r_.cams[far], r_.cams[k], X) < min_angle) {
			continue;
		}
		int good = 0;
		for (int f = t.first; f <= t.last(); f++) {
			if (!r_.registered[f] || !key_[f]) {
				continue;
			}
			Eigen::Vector2d q;
			bool ok =
			    project(r_.cams[f], X, q) && (q - n_of(tr, f)).norm() < thresh_n();
			bad_[tr][f - t.first] = !ok;
			good += ok;
		}
		if (good >= MIN_TRACK_VIEWS && !bad_[tr][k - t.first] && !bad_[tr][far - t.first]) {
			r_.track_point[tr] = (int)r_.points.size();
			r_.points.push_back(X);
		} else {
			std::fill(bad_[tr].begin(), bad_[tr].end(), 0);
		}
	}
}

// Every good observation of every point in the cameras marked used.
// The observations of the points point_used in the cameras cam_used.
void Builder::collect(const std::vector<char> &cam_used, const std::vector<char> &point_used,
                      BAProblem &p)
{
	double cx = r_.intr.known ? r_.intr.cam.cx : r_.intr.cx;
	double cy = r_.intr.known ? r_.intr.cam.cy : r_.intr.cy;
	for (size_t tr = 0; tr < ts_.tracks.size(); tr++) {
		int pt = r_.track_point[tr];
		if (pt < 0 || !point_used[pt]) {
			continue;
		}
		const Track &t = ts_.tracks[tr];
		for (int f = t.first; f <= t.last(); f++) {
			int i = f - t.first;
			if (!r_.registered[f] || !key_[f] || !cam_used[f] || bad_[tr][i]) {
				continue;
			}
			BAObs o;
			o.cam = f;
			o.point = pt;
			o.track = (int)tr;
			o.n[0] = nrm_[tr][i].x;
			o.n[1] = nrm_[tr][i].y;
			o.px[0] = t.px[i].x - cx;
			o.px[1] = t.px[i].y - cy;
			p.obs.push_back(o);
		}
	}
}

// Marks observations beyond the chi-square bound of the noise estimated from
// this adjustment's residuals; drops points left with too few views.
void Builder::filter_outliers(const BAProblem &p)
{
	std::vector<double> err(p.obs.size());
	for (size_t i = 0; i < p.obs.size(); i++) {
		const BAObs &o = p.obs[i];
		err[i] = reproj_px(r_.cams[o.cam], r_.points[o.point], o, r_.intr);
	}
	if (err.empty()) {
		return;
	}
	std::vector<double> e = err;
	std::nth_element(e.begin(), e.begin() + e.size() / 2, e.end());
	sigma_px_ = std::max(SIGMA_MIN_PX, e[e.size() / 2] / RAYLEIGH_MEDIAN);
	double lim = thresh_px();
	std::vector<int> point_track(r_.points.size(), -1);
	for (size_t tr = 0; tr < r_.track_point.size(); tr++) {
		if (r_.track_point[tr] >= 0) {
			point_track[r_.track_point[tr]] = (int)tr;
		}
	}
	for (size_t i = 0; i < p.obs.size(); i++) {
		if (!(err[i] <= lim)) {
			int tr = p.obs[i].track >= 0 ? p.obs[i].track : point_track[p.obs[i].point];
			bad_[tr][p.obs[i].cam - ts_.tracks[tr].first] = 1;
		}
	}
	// views are counted per point: tracks that share one (a revisit, a
	// feature re-found by descriptor) support it together; a track none of
	// whose several views agree with its point leaves it
	std::vector<int> good(r_.track_point.size(), 0), seen(r_.track_point.size(), 0);
	std::vector<int> point_good(r_.points.size(), 0);
	for (size_t tr = 0; tr < r_.track_point.size(); tr++) {
		if (r_.track_point[tr] < 0) {
			continue;
		}
		const Track &t = ts_.tracks[tr];
		for (int f = t.first; f <= t.last(); f++) {
			bool view = r_.registered[f] && key_[f];
			seen[tr] += view;
			good[tr] += view && !bad_[tr][f - t.first];
		}
		point_good[r_.track_point[tr]] += good[tr];
	}
	for (size_t tr = 0; tr < r_.track_point.size(); tr++) {
		int pt = r_.track_point[tr];
		if (pt >= 0 && (point_good[pt] < MIN_TRACK_VIEWS ||
		                (good[tr] == 0 && seen[tr] >= MIN_TRACK_VIEWS))) {
			r_.track_point[tr] = -1;
			retired_[tr] = 1;
		}
	}
}

// Bundle adjustment of free_cams and the points they see, every other
// registered camera that sees those points held; then outliers are marked.
// A point no free camera sees is left out: all its cameras are held, so
// nothing in this adjustment depends on it (a local adjustment used to carry
// every point of the reconstruction, 15 000 observations for 8 free
// cameras, and cost 0.5 s each).
void Builder::adjust(const std::vector<int> &free_cams, int iters, bool refine_intr)
{
	std::vector<char> is_free(r_.cams.size(), 0), used(r_.cams.size(), 0);
	for (int c : free_cams) {
		is_free[c] = 1;
	}
	std::vector<char> point_seen(r_.points.size(), 0);
	for (size_t tr = 0; tr < ts_.tracks.size(); tr++) {
		int pt = r_.track_point[tr];
		if (pt < 0) {
			continue;
		}
		const Track &t = ts_.tracks[tr];
		for (int f = t.first; f <= t.last() && !point_seen[pt]; f++) {
			point_seen[pt] = is_free[f];
		}
		if (point_seen[pt]) {
			for (int f = t.first; f <= t.last(); f++) {
				used[f] = r_.registered[f] && key_[f];
			}
		}
	}
	BAProblem p;
	p.cams = &r_.cams;
	p.points = &r_.points;
	p.intr = &r_.intr;
	p.cam_used = used;
	p.cam_fixed.assign(r_.cams.size(), 0);
	for (size_t c = 0; c < used.size(); c++) {
		p.cam_fixed[c] = used[c] && !is_free[c];
	}
	p.gauge_cam = gauge_;
	p.refine_intrinsics = refine_intr;
	p.huber_px = thresh_px();
	p.max_iterations = iters;
	p.threads = o_.threads;
	collect(used, point_seen, p);
	BAStats st = bundle_adjust(p);
	r_.rms_px = st.rms_px;
	r_.observations = (int)p.obs.size();
	if (refine_intr) {
		normalize_all();
	}
	filter_outliers(p);
	if (o_.verbose) {
		fprintf(stderr, "ba: %zu free, %zu obs, %d it, rms %.3f px, f %.1f\n",
		        free_cams.size(), p.obs.size(), st.iterations, st.rms_px, r_.intr.focal());
	}
}

// Frame k (registered) becomes a keyframe: its new tracks are triangulated
// and the windowed or global adjustment runs when due.
void Builder::add_keyframe(int k, bool refine_intr)
{
	key_[k] = 1;
	order_.push_back(k);
	triangulate_frame(k, o_.min_tri_angle_deg);
	int n = (int)order_.size();
	if (n >= o_.global_growth * last_global_) {
		std::vector<int> all(order_.begin(), order_.end());
		adjust(all, GLOBAL_BA_ITERS, refine_intr && n >= MIN_FRAMES_INTRINSICS);
		last_global_ = n;
		since_local_ = 0;
	} else if (++since_local_ >= o_.local_every) {
		int w = std::min(n, o_.local_window);
		std::vector<int> win(order_.end() - w, order_.end());
		adjust(win, LOCAL_BA_ITERS, false);
		since_local_ = 0;
	}
}

// Before frame k is given up: nb (the registered neighbour it was resected
// from; between keyframes its tracks were not triangulated) becomes a
// keyframe and triangulates them, the window is adjusted, and k is resected
// once more. (A lower parallax threshold here made no difference: the
// points missing at a break are those of the frames since the last keyframe.)
bool Builder::bridge(int k, int nb)
{
	if (!o_.bridge || key_[nb]) {
		return false;
	}
	key_[nb] = 1;
	order_.push_back(nb);
	size_t before = r_.points.size();
	triangulate_frame(nb, o_.min_tri_angle_deg);
	if (r_.points.size() == before) {
		return false;
	}
	int w = std::min((int)order_.size(), o_.local_window);
	std::vector<int> win(order_.end() - w, order_.end());
	adjust(win, LOCAL_BA_ITERS, false);
	since_local_ = 0;
	if (!register_frame(k, nb)) {
		return false;
	}
	bridged_++;
	return true;
}

// Registers the frames b+1..hi forward and a-1..lo backward of the initial
// pair (and those between it), each from its neighbour; windowed and
// global adjustments as the reconstruction grows. Forward, the chain ends
// after chain_gap consecutive frames that cannot be registered (the caller
// re-initialises after it); backward every frame down to lo is tried.
void Builder::extend(int lo, int hi, bool refine_intr)
{
	std::vector<std::pair<int, int>> plan; // (frame, neighbour direction)
	for (int k = r_.init_a + 1; k <= hi; k++) {
		if (k != r_.init_b) {
			plan.push_back({k, -1});
		}
	}
	for (int k = r_.init_a - 1; k >= lo; k--) {
		plan.push_back({k, +1});
	}
	int last_key = r_.init_a, last_dir = -1, failed = 0;
	for (auto [k, dir] : plan) {
		if (dir != last_dir) {
			last_key = r_.init_a;
			last_dir = dir;
			failed = 0;
		}
		if (dir < 0 && o_.reinit && failed >= o_.chain_gap) {
			continue; // chain broken: left to the next segment
		}
		if (k == r_.init_b + 1) {
			last_key = r_.init_b;
		}
		int nb = k + dir;
		while (nb >= lo && nb <= hi && !r_.registered[nb]) {
			nb += dir;
		}
		if (nb < lo || nb > hi) {
			nb = order_.back();
		}
		if (!register_frame(k, nb) && !bridge(k, nb)) {
			failed += k > r_.init_b;
			continue;
		}
		failed = 0;
		bool blurred = o_.no_key && k < (int)o_.no_key->size() && (*o_.no_key)[k];
		if ((std::abs(k - last_key) < o_.key_step || blurred) && k != hi && k != lo) {
			continue;
		}
		last_key = k;
		add_keyframe(k, refine_intr);
	}
}

// RMS reprojection error (pixels) of point X over track tr's good
// observations in registered keyframes; INFINITY if it has none.
double Builder::track_rms_px(int tr, const Eigen::Vector3d &X) const
{
	const Track &t = ts_.tracks[tr];
	double ss = 0;
	int n = 0;
	for (int f = t.first; f <= t.last(); f++) {
		if (!r_.registered[f] || !key_[f] || bad_[tr][f - t.first]) {
			continue;
		}
		Eigen::Vector2d q;
		if (!project(r_.cams[f], X, q)) {
			return INFINITY;
		}
		ss += (q - n_of(tr, f)).squaredNorm();
		n++;
	}
	return n ? std::sqrt(ss / n) * r_.intr.focal() : INFINITY;
}

// One point triangulated from the good keyframe observations of tracks a
// and b together: the worse of its RMS reprojection errors over either
// track (pixels); INFINITY if either has too few views to tell.
double Builder::joint_rms_px(int a, int b) const
{
	const int MIN_VIEWS_EACH = 3; // a short track's point is free along its ray
	std::vector<Cam> cams;
	std::vector<Eigen::Vector2d> obs;
	for (int tr : {a, b}) {
		const Track &t = ts_.tracks[tr];
		int n = 0;
		for (int f = t.first; f <= t.last(); f++) {
			if (r_.registered[f] && key_[f] && !bad_[tr][f - t.first]) {
				cams.push_back(r_.cams[f]);
				obs.push_back(n_of(tr, f));
				n++;
			}
		}
		if (n < MIN_VIEWS_EACH) {
			return INFINITY;
		}
	}
	Eigen::Vector3d X;
	if (!triangulate(cams, obs, X)) {
		return INFINITY;
	}
	return std::max(track_rms_px(a, X), track_rms_px(b, X));
}

// Loop closure for a hand-held scope that sweeps back and forth: a surface
// point seen again after its track died gets a new, unrelated track, and the
// two reconstructed points drift apart with the KLT drift between them. Two
// tracks with disjoint frame spans that are each other's best match (one
// point triangulated from both reprojects onto each within the 99 % bound of
// the noise, every other candidate at least twice as far off) are made one
// point. Returns how many tracks were merged.
int Builder::merge_revisits()
{
	const double UNIQUE = 2.0;        // the runner-up must be this much worse
	const double PRETEST_GATES = 4.0; // image distance at a's last view, in gates
	std::vector<int> trs;
	for (size_t tr = 0; tr < ts_.tracks.size(); tr++) {
		if (r_.track_point[tr] >= 0) {
			trs.push_back((int)tr);
		}
	}
	double gate = thresh_px();
	// candidates by 3-D distance: within the gate at the point's depth
	std::vector<int> best(ts_.tracks.size(), -1);
	std::vector<double> best_e(ts_.tracks.size(), INFINITY),
	    second(ts_.tracks.size(), INFINITY);
	// tracks by first frame, so that the candidates b of a (starting after a
	// ended) are a suffix
	std::sort(trs.begin(), trs.end(),
	          [&](int x, int y) { return ts_.tracks[x].first < ts_.tracks[y].first; });
	double lim_n = PRETEST_GATES * gate / r_.intr.focal();
	for (size_t i = 0; i < trs.size(); i++) {
		int a = trs[i];
		const Track &ta = ts_.tracks[a];
		if (!r_.registered[ta.last()]) {
			continue;
		}
		const Cam &c = r_.cams[ta.last()];
		Eigen::Matrix3d R = cam_R(c);
		Eigen::Vector3d t(c.t[0], c.t[1], c.t[2]);
		Eigen::Vector3d pa = R * r_.points[r_.track_point[a]] + t;
		if (!(pa.z() > 0)) {
			continue;
		}
		Eigen::Vector2d qa = pa.head<2>() / pa.z();
		size_t j0 =
		    std::upper_bound(trs.begin(), trs.end(), ta.last(),
		                     [&](int f, int y) { return f < ts_.tracks[y].first; }) -
		    trs.begin();
		for (size_t j = j0; j < trs.size(); j++) {
			int b = trs[j];
			// (tracks merged in an earlier round stay candidates: a wrong
			// runner-up must not become the best once the true match is taken)
			// cheap pre-test: the two points within a few gates at a's last view
			Eigen::Vector3d pb = R * r_.points[r_.track_point[b]] + t;
			if (!(pb.z() > 0) || (pb.head<2>() / pb.z() - qa).norm() > lim_n) {
				continue;
			}
			double e = joint_rms_px(a, b);
			for (int k : {a, b}) {
				int other = k == a ? b : a;
				if (e < best_e[k]) {
					second[k] = best_e[k];
					best_e[k] = e;
					best[k] = other;
				} else if (e < second[k]) {
					second[k] = e;
				}
			}
		}
	}
	int merged = 0;
	for (int a : trs) {
		int b = best[a];
		if (b < 0 || best[b] != a || ts_.tracks[b].first <= ts_.tracks[a].last() ||
		    !(best_e[a] <= gate) || second[a] < UNIQUE * best_e[a] ||
		    second[b] < UNIQUE * best_e[b] || r_.track_point[a] == r_.track_point[b]) {
			continue;
		}
		r_.track_point[b] = r_.track_point[a];
		merged++;
	}
	return merged;
}

// The frames between keyframes, resected again on the final points, each
// from its own pose. The result is the same as resecting them one after the
// other (test_sfm): a frame's resection reads the points and its own
// observations only, except that one frame's adoption of a linked point
// (apply()) changes what a later frame sees. So the resections run on
// o_.threads threads from the state before any of them, and are applied in
// frame order; once a point was adopted, a frame whose inputs changed since
// is resected again (gather() is cheap; the resection is not).
void Builder::reresect_others()
{
	std::vector<int> todo;
	for (size_t k = 0; k < r_.cams.size(); k++) {
		if (!r_.registered[k] || key_[k]) {
			continue;
		}
		for (int tr : ts_.frame_tracks[k]) {
			bad_[tr][k - ts_.tracks[tr].first] = 0;
		}
		todo.push_back((int)k);
	}
	if (o_.reresect_threads < 0) { // the reference: one after the other
		for (int k : todo) {
			r_.registered[k] = 0;
			n_registered_--;
			register_frame(k, k);
		}
		return;
	}
	std::vector<Seen> seen(todo.size());
	std::vector<Resect> res(todo.size());
	std::atomic<size_t> next{0};
	auto work = [&]() {
		for (size_t i; (i = next.fetch_add(1)) < todo.size();) {
			gather(todo[i], seen[i]);
			res[i] = resect_seen(todo[i], todo[i], seen[i]);
		}
	};
	int nt = o_.reresect_threads > 0 ? o_.reresect_threads : o_.threads;
	nt = std::max(1, std::min(nt, (int)todo.size()));
	std::vector<std::thread> pool;
	for (int t = 1; t < nt; t++) {
		pool.emplace_back(work);
	}
	work();
	for (std::thread &t : pool) {
		t.join();
	}
	int adopted_before = adopted_;
	for (size_t i = 0; i < todo.size(); i++) {
		int k = todo[i];
		r_.registered[k] = 0;
		n_registered_--;
		if (adopted_ != adopted_before) {
			Seen now;
			gather(k, now);
			if (now.X != seen[i].X || now.x != seen[i].x ||
			    now.adopt != seen[i].adopt) {
				seen[i] = now;
				res[i] = resect_seen(k, k, now);
			}
		}
		apply(k, seen[i], res[i]);
	}
}

void Builder::finish(bool refine_intr)
{
	std::vector<int> all(order_.begin(), order_.end());
	adjust(all, FINAL_BA_ITERS, refine_intr);
	// Each round's merges tie distant parts of the reconstruction together, so
	// the next round's candidates reproject better: rounds until none merges.
	for (int round = 0; o_.merge_revisits && round < o_.merge_rounds; round++) {
		int m = merge_revisits();
		if (o_.verbose) {
			fprintf(stderr, "round %d: merged %d revisiting tracks\n", round + 1, m);
		}
		if (m == 0) {
			break;
		}
		adjust(all, MERGE_BA_ITERS, refine_intr);
	}
	adjust(all, FINAL_BA_ITERS, false);
	reresect_others();
	r_.n_registered = n_registered_;
}

// The focal length without camera.yaml, as a multiple of the image width: a
// wide endoscope-like lens (90 degrees horizontal). The global adjustments
// refine f, k1 and k2 from there. (A scan of ten candidates from 0.15 to 1.4
// x width, each reconstructing the initial window with f held, chose nearly
// at random, 96-699 px for a true 414: with the distortion held at zero the
// reprojection error hardly depends on f. Starting from this guess was as
// accurate on 12 sessions, and 2-3 s faster; see the README.)
const double F_GUESS = 0.5;

// One segment of the registration chain: its own reconstruction.
struct Segment {
	Recon r;
	int first = -1, last = -1; // first and last registered frame
};

const int PAIR_SPAN = INIT_MAX_START * INIT_START_STEP; // frames find_pair's starts cover

// Reconstructs the segment whose initial pair (a, b) find_pair found in
// [lo, hi], with intrinsics in (estimated: refined, written back for the next
// segment, it is the same camera).
void build_segment(const TrackSet &ts, const ReconOptions &o, Intrinsics &in, bool known, int lo,
                   int hi, int a, int b, Segment &ret)
{
	Builder bl(ts, o, in, ret.r);
	if (!bl.start(a, b)) {
		return;
	}
	bl.extend(lo, hi, !known);
	bl.finish(!known);
	if (!known) {
		in = ret.r.intr;
	}
	for (int k = lo; k <= hi; k++) {
		if (ret.r.registered[k]) {
			ret.last = k;
			ret.first = ret.first < 0 ? k : ret.first;
		}
	}
	if (o.verbose) {
		fprintf(stderr,
		        "segment %d-%d: %d registered, %d by bridging, %d re-found tracks joined\n",
		        ret.first, ret.last, ret.r.n_registered, bl.bridged(), bl.adopted());
	}
}

// "frames F-L" of a segment, for the notes.
std::string span(int first, int last)
{
	return "frames " + std::to_string(first) + "-" + std::to_string(last);
}

// "chain broken, 2 reconstruction segments: frames 0-60 (61 registered),
// frames 61-199 (139 registered, returned)", or "" for one segment.
std::string segment_summary(const Recon &r)
{
	if (r.segments.size() < 2) {
		return "";
	}
	std::string out =
	    "chain broken, " + std::to_string(r.segments.size()) + " reconstruction segments: ";
	for (size_t i = 0; i < r.segments.size(); i++) {
		out += (i ? ", " : "") + span(r.segments[i].first, r.segments[i].second) + " (" +
		       std::to_string(r.segment_registered[i]) + " registered" +
		       ((int)i == r.segment ? ", returned)" : ")");
	}
	return out;
}

// The segment with the most registered frames (ties: the earlier) becomes
// ret; frames registered in another segment and frames no segment could
// register are noted (the first segment that tried a frame gives its why).
void pick_segment(std::vector<Segment> &segs, const std::vector<std::string> &skipped, Recon &ret)
{
	size_t best = 0;
	for (size_t i = 1; i < segs.size(); i++) {
		if (segs[i].r.n_registered > segs[best].r.n_registered) {
			best = i;
		}
	}
	std::vector<std::string> why = segs[best].r.why_not;
	for (size_t f = 0; f < why.size(); f++) {
		if (segs[best].r.registered[f]) {
			continue;
		}
		for (size_t i = 0; i < segs.size(); i++) {
			if (i != best && segs[i].r.registered[f]) {
				why[f] = "in another reconstruction segment (" +
				         span(segs[i].first, segs[i].last) + "), not returned";
			}
		}
		for (size_t i = 0; i < segs.size() && why[f].empty(); i++) {
			why[f] = segs[i].r.why_not[f];
		}
		if (why[f].empty()) {
			why[f] = skipped[f];
		}
	}
	std::vector<Recon> parts;
	if (segs.size() > 1) {
		for (const Segment &sg : segs) {
			parts.push_back(sg.r);
		}
	}
	ret = std::move(segs[best].r);
	ret.parts = std::move(parts);
	ret.why_not = why;
	ret.segment = (int)best;
	for (const Segment &sg : segs) {
		ret.segments.push_back({sg.first, sg.last});
		ret.segment_registered.push_back(sg.r.n_registered);
	}
	ret.message = segment_summary(ret);
}

// Segments: a pair is sought from frame lo on (find_pair's starts cover
// PAIR_SPAN frames; if none, lo moves on by that much), its segment is built,
// and lo moves past the segment's last registered frame, until the frames
// are used up (o.reinit false: the first segment only).
bool reconstruct_segments(const TrackSet &ts, bool known, Intrinsics in, const ReconOptions &o,
                          Recon &ret)
{
	int nf = (int)ts.frame_tracks.size();
	std::vector<Segment> segs;
	std::vector<std::string> skipped(nf, "");
	std::string first_why;
	for (int lo = 0; lo < nf - 1;) {
		int a = -1, b = -1;
		std::string why;
		Recon probe;
		Builder pb(ts, o, in, probe);
		if (!pb.find_pair(lo, nf - 1, a, b, why)) {
			if (first_why.empty()) {
				first_why = why;
				ret = probe;
			}
			int next = o.reinit ? std::min(nf, lo + PAIR_SPAN) : nf;
			for (int k = lo; k < next; k++) {
				skipped[k] =
				    "no initial pair from frame " + std::to_string(lo) + ": " + why;
			}
			lo = next;
			continue;
		}
		Segment sg;
		build_segment(ts, o, in, known, lo, nf - 1, a, b, sg);
		if (sg.last < 0) { // the pair's start failed: seek past it
			first_why = first_why.empty() ? sg.r.message : first_why;
			lo = b;
			continue;
		}
		lo = sg.last + 1;
		segs.push_back(std::move(sg));
		if (!o.reinit) {
			break;
		}
	}
	if (segs.empty()) {
		ret.message = first_why;
		return false;
	}
	pick_segment(segs, skipped, ret);
	return true;
}

} // namespace

bool reconstruct(const TrackSet &ts, const he_camera *known, const ReconOptions &o, Recon &ret)
{
	if (ts.frame_tracks.size() < 2) {
		ret.message = "fewer than two frames";
		return false;
	}
	if (known) {
		return reconstruct_segments(ts, true, intrinsics_known(*known), o, ret);
	}
	if (!reconstruct_segments(
	        ts, false, intrinsics_estimated(ts.width, ts.height, F_GUESS * ts.width), o, ret)) {
		return false;
	}
	// Estimated intrinsics and a broken chain: the first segment's f, k1, k2
	// were freed on a few frames, where they are poorly determined and can
	// wander far enough to break the chain themselves (a free session: f
	// 320 -> 272 px over 40 frames, then the break; the next segment refined
	// it to 414). Once more from the returned segment's refined intrinsics;
	// kept if it registers more frames.
	if (ret.segments.size() > 1) {
		Recon again;
		if (reconstruct_segments(ts, false, ret.intr, o, again) &&
		    again.n_registered > ret.n_registered) {
			if (o.verbose) {
				fprintf(stderr,
				        "second pass from f %.1f: %d registered (first %d)\n",
				        ret.intr.focal(), again.n_registered, ret.n_registered);
			}
			std::string first = segment_summary(ret);
			ret = std::move(again);
			ret.message =
			    "reconstructed twice, the second time from the refined intrinsics "
			    "(the first: " +
			    first + ")" + (ret.message.empty() ? "" : "; " + ret.message);
		}
	}
	return true;
}

} // namespace sfm
} // namespace he

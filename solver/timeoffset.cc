// timeoffset.cc: the coarse time offset between the hand and eye streams from
// the normalised cross-correlation of their angular speeds.
//
// The angular speed over an interval is the rotation angle between the poses
// at its ends divided by its length. A rotation angle is the same in both
// streams (R_A = R_X R_B R_X^T) whatever the frames and the eye's scale, so the
// measure is scale-free and needs no hand-eye estimate. Each eye interval
// [t_k, t_j] (t_j - t_k >= OFS_BASELINE_S) is compared with the hand interval
// [t_k + d, t_j + d]; the hand is interpolated exactly there, so the
// correlation is a continuous function of d: a coarse grid finds the peak,
// golden-section search refines it below the grid step, and a leave-one-block-
// out jackknife gives its standard deviation.
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "pipeline.hh"
#include "robust.hh"

namespace
{

// Interval length over which speeds are measured: long enough that the eye's
// rotation noise (0.3 deg at 25 Hz would be 15 deg/s frame to frame) is
// averaged down, short against hand-held motion (bandwidth about 2 Hz).
const double OFS_BASELINE_S = 0.12;
// Coarse grid step of d. The correlation peak of speeds measured over
// OFS_BASELINE_S (a boxcar of 0.12 s) of hand-held motion (below ~2 Hz) is
// over 0.1 s wide, several steps, so the grid cannot step over it.
const double OFS_GRID_STEP_S = 0.02;
// Golden-section iterations: the bracket of 2 steps shrinks to
// 0.04 s * 0.618^24 (< 0.4 us). The jackknife uses a 1 ms grid over the same
// bracket with a parabolic peak (its error is far below the sigma it gives).
const int OFS_GOLDEN_ITERS = 24;
const double OFS_JK_GRID_S = 0.001;
// Blocks of the jackknife estimate of sigma (its own relative error is about
// 1/sqrt(2 (K - 1)): 18 % at 16 blocks; 8 blocks left it too noisy).
const int OFS_JACKKNIFE_BLOCKS = 16;
// Fewest intervals (and smallest share of all) that must overlap the hand.
const int OFS_MIN_INTERVALS = 20;
const double OFS_MIN_OVERLAP = 0.3;
// A correlation below this is no evidence of a common motion.
const double OFS_MIN_PEAK = 0.2;
// Eye speeds above median + this many robust sigmas are clipped (a gross
// outlier pose makes two spikes that would dominate the correlation).
const double OFS_CLIP_SIGMAS = 6;
// Smallest detour that flags an eye pose as a gross outlier: 2 deg is over 4
// sigma of the detour noise of the noise model (0.3 deg per axis per pose).
const double OFS_DETOUR_FLOOR_RAD = 2.0 * M_PI / 180;
// A gap in the eye stream is an interval over this many times its median
// spacing (or over max_gap_s, the hand's interpolation limit, if that is
// longer): a camera kept at a lower rate (the daemon's keep rate on a loaded
// machine, a 10 fps camera) has frames 0.1 s apart and more without any break
// in the chain, while a frame the SfM dropped or a lost chain leaves an
// interval of at least two spacings.
const double OFS_GAP_SPACINGS = 2.5;

using Interval = he::SpeedInterval;

int seg_of(const int *seg, size_t k)
{
	return seg ? seg[k] : 0;
}

// Gross outlier eye poses: the detour angle(k-1, k) + angle(k, k+1) -
// angle(k-1, k+1) of a good pose is its rotation noise (smooth motion is
// nearly a straight path); an outlier's is twice its error. Flagged above
// median + OFS_CLIP_SIGMAS robust sigmas and OFS_DETOUR_FLOOR_RAD; neighbours
// are taken within the pose's segment only (seg: NULL for one segment).
std::vector<char> flag_outliers(const std::vector<he_pose> &eye, const int *seg)
{
	size_t n = eye.size();
	std::vector<char> bad(n, 0);
	std::vector<double> ex(n, 0), dev;
	for (size_t k = 1; k + 1 < n; k++) {
		if (seg_of(seg, k - 1) != seg_of(seg, k + 1)) {
			continue;
		}
		Eigen::Quaterniond a = he::pose_quat(eye[k - 1]), b = he::pose_quat(eye[k]),
		                   c = he::pose_quat(eye[k + 1]);
		ex[k] = a.angularDistance(b) + b.angularDistance(c) - a.angularDistance(c);
	}
	double med = he::median_of(ex);
	for (double v : ex) {
		dev.push_back(std::fabs(v - med));
	}
	double lim = std::max(OFS_DETOUR_FLOOR_RAD,
	                      med + OFS_CLIP_SIGMAS * he::MAD_TO_SIGMA * he::median_of(dev));
	for (size_t k = 1; k + 1 < n; k++) {
		bad[k] = ex[k] > lim;
	}
	return bad;
}

struct Corr {
	double ncc = -2;
	int n = 0;
};

// Sums of a correlation over a set of intervals.
struct Sums {
	double sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
	int n = 0;

	void add(double x, double y)
	{
		sx += x;
		sy += y;
		sxx += x * x;
		syy += y * y;
		sxy += x * y;
		n++;
	}

	void add(const Sums &o, double sign)
	{
		sx += sign * o.sx;
		sy += sign * o.sy;
		sxx += sign * o.sxx;
		syy += sign * o.syy;
		sxy += sign * o.sxy;
		n += sign > 0 ? o.n : -o.n;
	}

	Corr corr() const
	{
		Corr c;
		c.n = n;
		if (n < OFS_MIN_INTERVALS) {
			return c;
		}
		double vx = sxx - sx * sx / n, vy = syy - sy * sy / n;
		if (vx > 0 && vy > 0) {
			c.ncc = (sxy - sx * sy / n) / std::sqrt(vx * vy);
		}
		return c;
	}
};

// Per-block sums of eye and hand speeds at offset d (intervals where the
// hand cannot be interpolated at both ends are left out).
std::vector<Sums> block_sums(const std::vector<he_pose> &hand, const std::vector<Interval> &iv,
                             double d, double max_gap_s)
{
	std::vector<Sums> bs(OFS_JACKKNIFE_BLOCKS);
	for (const Interval &x : iv) {
		he_pose a, b;
		if (he_interp_pose(hand.data(), hand.size(), x.t0 + d, max_gap_s, &a) != 0 ||
		    he_interp_pose(hand.data(), hand.size(), x.t1 + d, max_gap_s, &b) != 0) {
			continue;
		}
		double y = he::pose_quat(a).angularDistance(he::pose_quat(b)) / (x.t1 - x.t0);
		bs[x.block].add(x.speed, y);
	}
	return bs;
}

// Normalised cross-correlation of eye and hand speeds at offset d, over the
// intervals not in block skip (-1: none).
Corr correlate(const std::vector<he_pose> &hand, const std::vector<Interval> &iv, double d,
               double max_gap_s, int skip)
{
	std::vector<Sums> bs = block_sums(hand, iv, d, max_gap_s);
	Sums t;
	for (int k = 0; k < OFS_JACKKNIFE_BLOCKS; k++) {
		if (k != skip) {
			t.add(bs[k], 1);
		}
	}
	return t.corr();
}

// Golden-section maximisation of the correlation on [lo, hi].
double golden_max(const std::vector<he_pose> &hand, const std::vector<Interval> &iv, double lo,
                  double hi, double max_gap_s, int skip, int iters)
{
	const double g = (std::sqrt(5.0) - 1) / 2;
	double a = lo, b = hi;
	double c = b - g * (b - a), e = a + g * (b - a);
	double fc = correlate(hand, iv, c, max_gap_s, skip).ncc;
	double fe = correlate(hand, iv, e, max_gap_s, skip).ncc;
	for (int it = 0; it < iters; it++) {
		if (fc >= fe) {
			b = e;
			e = c;
			fe = fc;
			c = b - g * (b - a);
			fc = correlate(hand, iv, c, max_gap_s, skip).ncc;
		} else {
			a = c;
			c = e;
			fc = fe;
			e = a + g * (b - a);
			fe = correlate(hand, iv, e, max_gap_s, skip).ncc;
		}
	}
	return (a + b) / 2;
}

// Jackknife standard deviation of the refined peak, leaving out one block:
// the leave-one-out correlations of every block come from one pass of block
// sums per point of a fine grid around d; each block's peak is the parabola
// through its best grid point and the neighbours.
double jackknife_sigma(const std::vector<he_pose> &hand, const std::vector<Interval> &iv, double d,
                       double max_gap_s)
{
	const int half = static_cast<int>(std::lround(OFS_GRID_STEP_S / OFS_JK_GRID_S));
	const int K = OFS_JACKKNIFE_BLOCKS, m = 2 * half + 1;
	std::vector<std::vector<double>> c(K, std::vector<double>(m, -2));
	for (int i = 0; i < m; i++) {
		std::vector<Sums> bs =
		    block_sums(hand, iv, d + (i - half) * OFS_JK_GRID_S, max_gap_s);
		Sums t;
		for (const Sums &b : bs) {
			t.add(b, 1);
		}
		for (int k = 0; k < K; k++) {
			Sums l = t;
			l.add(bs[k], -1);
			c[k][i] = l.corr().ncc;
		}
	}
	std::vector<double> ds;
	for (int k = 0; k < K; k++) {
		int i = static_cast<int>(std::max_element(c[k].begin(), c[k].end()) - c[k].begin());
		double off = 0;
		if (i > 0 && i < m - 1) {
			double den = c[k][i - 1] - 2 * c[k][i] + c[k][i + 1];
			off = den < 0 ? 0.5 * (c[k][i - 1] - c[k][i + 1]) / den : 0;
		}
		ds.push_back(d + (i - half + off) * OFS_JK_GRID_S);
	}
	double mean = 0, ss = 0;
	for (double x : ds) {
		mean += x / K;
	}
	for (double x : ds) {
		ss += (x - mean) * (x - mean);
	}
	return std::sqrt((K - 1.0) / K * ss);
}

} // namespace

namespace he
{

const int OFFSET_MIN_INTERVALS = OFS_MIN_INTERVALS;
const double OFFSET_MIN_OVERLAP = OFS_MIN_OVERLAP;

std::vector<SpeedInterval> eye_speed_intervals(const std::vector<he_pose> &eye, const int *seg,
                                               double max_gap_s)
{
	std::vector<char> bad = flag_outliers(eye, seg);
	std::vector<SpeedInterval> iv;
	size_t n = eye.size();
	std::vector<double> dt;
	for (size_t k = 0; k + 1 < n; k++) {
		if (eye[k + 1].t > eye[k].t) {
			dt.push_back(eye[k + 1].t - eye[k].t);
		}
	}
	double gap_s =
	    dt.empty() ? max_gap_s : std::max(max_gap_s, OFS_GAP_SPACINGS * median_of(dt));
	for (size_t k = 0; k + 1 < n; k++) {
		size_t j = k + 1;
		bool gap = false;
		while (j < n && !gap) {
			gap = eye[j].t - eye[j - 1].t > gap_s || seg_of(seg, j) != seg_of(seg, k);
			if (gap || eye[j].t - eye[k].t >= OFS_BASELINE_S) {
				break;
			}
			j++;
		}
		if (gap || j >= n || bad[k] || bad[j]) {
			continue;
		}
		double ang = he::pose_quat(eye[k]).angularDistance(he::pose_quat(eye[j]));
		iv.push_back({eye[k].t, eye[j].t, ang / (eye[j].t - eye[k].t), 0});
	}
	for (size_t i = 0; i < iv.size(); i++) {
		iv[i].block = static_cast<int>(i * OFS_JACKKNIFE_BLOCKS / iv.size());
	}
	return iv;
}

void clip_interval_speeds(std::vector<SpeedInterval> &iv)
{
	std::vector<double> s, dev;
	for (const SpeedInterval &x : iv) {
		s.push_back(x.speed);
	}
	double med = he::median_of(s);
	for (double v : s) {
		dev.push_back(std::fabs(v - med));
	}
	double lim = med + OFS_CLIP_SIGMAS * he::MAD_TO_SIGMA * he::median_of(dev);
	for (SpeedInterval &x : iv) {
		x.speed = std::min(x.speed, lim);
	}
}

OffsetResult estimate_offset(const std::vector<he_pose> &hand, const std::vector<he_pose> &eye,
                             const OffsetOptions &opt)
{
	OffsetResult r;
	std::vector<Interval> iv = eye_speed_intervals(eye, NULL, opt.max_gap_s);
	if (static_cast<int>(iv.size()) < OFS_MIN_INTERVALS) {
		r.why = "too few gap-free eye intervals to find the time offset";
		return r;
	}
	clip_interval_speeds(iv);
	int steps = static_cast<int>(std::ceil(opt.range / OFS_GRID_STEP_S));
	int need = std::max(OFS_MIN_INTERVALS, static_cast<int>(OFS_MIN_OVERLAP * iv.size()));
	int best = 0, most = 0;
	double best_ncc = -2;
	for (int s = -steps; s <= steps; s++) {
		Corr c = correlate(hand, iv, opt.centre + s * OFS_GRID_STEP_S, opt.max_gap_s, -1);
		most = std::max(most, c.n);
		if (c.n >= need && c.ncc > best_ncc) {
			best_ncc = c.ncc;
			best = s;
		}
	}
	if (most < need) {
		// No offset in the range puts enough of the eye stream on the hand's:
		// not a matter of correlation.
		char b[256];
		snprintf(b, sizeof(b),
		         "the hand and eye streams do not overlap in time (eye %.3f..%.3f s, hand "
		         "%.3f..%.3f s, offsets searched %.3f +- %.3f s): are they of the same "
		         "recording, on the clocks they say?",
		         eye.front().t, eye.back().t, hand.empty() ? 0.0 : hand.front().t,
		         hand.empty() ? 0.0 : hand.back().t, opt.centre, opt.range);
		r.why = b;
		return r;
	}
	if (best_ncc < OFS_MIN_PEAK) {
		r.why = "the angular speeds of hand and eye do not correlate (is it the same "
		        "motion? move the scope with changing speed)";
		return r;
	}
	double d0 = opt.centre + best * OFS_GRID_STEP_S;
	double d = golden_max(hand, iv, d0 - OFS_GRID_STEP_S, d0 + OFS_GRID_STEP_S, opt.max_gap_s,
	                      -1, OFS_GOLDEN_ITERS);
	if (std::fabs(d - opt.centre) > opt.range) {
		d = opt.centre + (d > opt.centre ? opt.range : -opt.range);
	}
	Corr c = correlate(hand, iv, d, opt.max_gap_s, -1);
	r.ok = true;
	r.d = d;
	r.peak = c.ncc;
	r.intervals = c.n;
	r.sigma = jackknife_sigma(hand, iv, d, opt.max_gap_s);
	return r;
}

} // namespace he

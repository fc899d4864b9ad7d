// joint_thin.cc: dense streams averaged down to the rate the solve pipeline
// needs (see thin_stream in joint.hh).
//
// A 1 kHz tracker or camera gives 40x the poses of the 25 Hz case, each as
// noisy as before; the motion of a hand-held endoscope has no content near
// those rates. Averaging consecutive poses over kThinBin (10 ms) keeps their
// information (the noise of a bin's mean falls as 1/sqrt(poses in it)) while
// every later stage (offset search, association, the joint fit, its
// covariance) costs per bin instead of per pose: O(n) to thin, then a cost
// bounded by the recording's duration.
//
// Bias of the average: over a bin of width w a pose moving with acceleration
// a is off the pose at the bin's mean time by at most a w^2 / 8 (position,
// likewise for rotation): 12 um at 1 m/s^2, far below the tracker's 0.1 mm
// and shrinking quadratically with w. Bins never span a gap of the stream
// (kThinMaxGapFactor sample spacings), so a dropout stays a dropout.
#include "joint.hh"

#include <algorithm>
#include <cmath>

namespace he
{

namespace
{

constexpr double kThinBin = 0.010;      // s: width of an averaging bin (100 Hz)
constexpr double kThinBelow = 0.5;      // thin if the median spacing < kThinBin x this
constexpr double kThinMaxGapFactor = 3; // a gap > 3 median spacings closes a bin
constexpr size_t kThinMinPoses = 64;    // shorter streams are left as they are

double median_spacing(const he_pose *v, size_t n)
{
	std::vector<double> d;
	d.reserve(n - 1);
	for (size_t i = 1; i < n; i++) {
		d.push_back(v[i].t - v[i - 1].t);
	}
	std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
	return d[d.size() / 2];
}

// The mean of poses [a, b): mean time and position, and the normalised sum
// of the quaternions (signs aligned with the first), which is the chordal
// L2 mean of the rotations (exact to second order in their spread).
he_pose bin_mean(const he_pose *v, size_t a, size_t b)
{
	double t = 0, p[3] = {0, 0, 0}, q[4] = {0, 0, 0, 0};
	for (size_t i = a; i < b; i++) {
		double dot = 0;
		for (int k = 0; k < 4; k++) {
			dot += v[i].q[k] * v[a].q[k];
		}
		double sg = dot < 0 ? -1 : 1;
		t += v[i].t - v[a].t; // relative: no loss at large stamps
		for (int k = 0; k < 3; k++) {
			p[k] += v[i].p[k];
		}
		for (int k = 0; k < 4; k++) {
			q[k] += sg * v[i].q[k];
		}
	}
	double m = (double)(b - a), qn = 0;
	he_pose out;
	out.t = v[a].t + t / m;
	for (int k = 0; k < 3; k++) {
		out.p[k] = p[k] / m;
	}
	for (int k = 0; k < 4; k++) {
		qn += q[k] * q[k];
	}
	qn = std::sqrt(qn);
	for (int k = 0; k < 4; k++) {
		out.q[k] = q[k] / qn;
	}
	return out;
}

} // namespace

bool thin_stream(const he_pose *v, size_t n, std::vector<he_pose> *out)
{
	out->clear();
	if (n < kThinMinPoses) {
		out->assign(v, v + n);
		return false;
	}
	double step = median_spacing(v, n);
	if (!(step > 0) || step >= kThinBelow * kThinBin) {
		out->assign(v, v + n);
		return false;
	}
	out->reserve((size_t)((v[n - 1].t - v[0].t) / kThinBin) + 2);
	double max_gap = kThinMaxGapFactor * step;
	size_t a = 0;
	while (a < n) {
		size_t b = a + 1;
		while (b < n && v[b].t - v[a].t < kThinBin && v[b].t - v[b - 1].t <= max_gap) {
			b++;
		}
		out->push_back(bin_mean(v, a, b));
		a = b;
	}
	return true;
}

} // namespace he

// select.cc: selection of relative movements from a continuous recording.
//
// vq follows Schmidt, Vogt, Niemann, "Vector Quantization Based Data Selection
// for Hand-Eye Calibration" (VMV 2004): a movement between neighbouring frames
// has a small rotation and an ill-defined axis, so candidates are pairs of
// non-consecutive frames; the rotation axes are quantised with a codebook
// (here axial k-means on the sphere, an axis and its opposite being the same
// condition), and every cell contributes the movement of largest rotation, so
// the selected movements have large angles and axes spread over all directions
// the recording offers.
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <random>

#include "pipeline.hh"
#include "robust.hh"

namespace
{

// Candidates looked at per selected movement (the codebook's cells hold about
// this many each).
const int VQ_CANDIDATES_PER_CELL = 8;
// Frames apart at least ("not consecutive frames").
const int VQ_MIN_SEPARATION = 3;
// A movement rotating less has an axis too noisy to quantise: at 0.3 deg eye
// noise the axis of a 3 deg rotation is still known to about 8 deg.
const double VQ_MIN_ANGLE_RAD = 3.0 * M_PI / 180;
// Angle consistency (scale-independent outlier test): |angle(A) - angle(B)|
// beyond median + 5 robust sigmas, and beyond the floor below, is an outlier.
// The floor is 5 sigma of the relative-angle noise of the noise model (hand
// 0.05 deg, eye 0.3 deg per pose: sqrt(2 * 0.05^2 + 2 * 0.3^2) = 0.43 deg).
const double VQ_CONSIST_SIGMAS = 5;
const double VQ_CONSIST_FLOOR_RAD = 5 * 0.43 * M_PI / 180;
const int VQ_KMEANS_ITERS = 5;
// Axes of smaller rotations do not count in the axis scatter of motion_stats.
const double STATS_MIN_ANGLE_RAD = 2.0 * M_PI / 180;

struct Candidate {
	he::Movement m;
	double angle;       // hand rotation angle
	Eigen::Vector3d ax; // hand rotation axis (unit)
};

// Random non-consecutive candidate movements with a usable rotation.
std::vector<Candidate> draw_candidates(const he::Assoc &as, int want, std::mt19937 &rng)
{
	std::vector<Candidate> c;
	int n = static_cast<int>(as.hand.size());
	std::uniform_int_distribution<int> pick(0, n - 1);
	for (int tries = 0; tries < 4 * want && static_cast<int>(c.size()) < want; tries++) {
		int i = pick(rng), j = pick(rng);
		if (std::abs(i - j) < VQ_MIN_SEPARATION) {
			continue;
		}
		he::Movement m = he::assoc_movement(as, std::min(i, j), std::max(i, j));
		Eigen::AngleAxisd aa(m.A.R);
		if (aa.angle() < VQ_MIN_ANGLE_RAD) {
			continue;
		}
		c.push_back({m, aa.angle(), aa.axis()});
	}
	return c;
}

// Drops candidates whose hand and eye rotation angles disagree.
int drop_inconsistent(std::vector<Candidate> &c)
{
	std::vector<double> e, dev;
	for (const Candidate &x : c) {
		e.push_back(x.angle - he::rotation_angle(x.m.B.R));
	}
	double med = he::median_of(e);
	for (double v : e) {
		dev.push_back(std::fabs(v - med));
	}
	double tol = std::max(VQ_CONSIST_FLOOR_RAD,
	                      VQ_CONSIST_SIGMAS * he::MAD_TO_SIGMA * he::median_of(dev));
	std::vector<Candidate> keep;
	for (size_t k = 0; k < c.size(); k++) {
		if (std::fabs(e[k] - med) <= tol) {
			keep.push_back(c[k]);
		}
	}
	int dropped = static_cast<int>(c.size() - keep.size());
	c.swap(keep);
	return dropped;
}

// Codebook seeding by farthest points (axial distance 1 - |a.c|), starting at
// the largest rotation: deterministic and spread over the directions present.
std::vector<Eigen::Vector3d> seed_codebook(const std::vector<Candidate> &c, int k)
{
	std::vector<Eigen::Vector3d> cb;
	size_t first = 0;
	for (size_t i = 1; i < c.size(); i++) {
		if (c[i].angle > c[first].angle) {
			first = i;
		}
	}
	cb.push_back(c[first].ax);
	std::vector<double> dist(c.size(), 2);
	while (static_cast<int>(cb.size()) < k) {
		size_t far = 0;
		for (size_t i = 0; i < c.size(); i++) {
			dist[i] = std::min(dist[i], 1 - std::fabs(c[i].ax.dot(cb.back())));
			if (dist[i] > dist[far]) {
				far = i;
			}
		}
		cb.push_back(c[far].ax);
	}
	return cb;
}

// Nearest codebook vector of an axis (axial).
int nearest_cell(const std::vector<Eigen::Vector3d> &cb, const Eigen::Vector3d &a)
{
	int best = 0;
	double bd = -1;
	for (size_t k = 0; k < cb.size(); k++) {
		double d = std::fabs(cb[k].dot(a));
		if (d > bd) {
			bd = d;
			best = static_cast<int>(k);
		}
	}
	return best;
}

// Axial k-means: a cell's centre is the principal eigenvector of its scatter.
std::vector<int> quantise(const std::vector<Candidate> &c, int k)
{
	std::vector<Eigen::Vector3d> cb = seed_codebook(c, k);
	std::vector<int> cell(c.size(), 0);
	for (int it = 0; it < VQ_KMEANS_ITERS; it++) {
		std::vector<Eigen::Matrix3d> sc(cb.size(), Eigen::Matrix3d::Zero());
		for (size_t i = 0; i < c.size(); i++) {
			cell[i] = nearest_cell(cb, c[i].ax);
			sc[cell[i]] += c[i].ax * c[i].ax.transpose();
		}
		for (size_t q = 0; q < cb.size(); q++) {
			if (sc[q].trace() > 0) {
				Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(sc[q]);
				cb[q] = es.eigenvectors().col(2);
			}
		}
	}
	for (size_t i = 0; i < c.size(); i++) {
		cell[i] = nearest_cell(cb, c[i].ax);
	}
	return cell;
}

} // namespace

namespace he
{

Selection select_vq(const Assoc &as, int max_pairs, unsigned seed)
{
	Selection s;
	if (as.hand.size() < static_cast<size_t>(VQ_MIN_SEPARATION + 1) || max_pairs <= 0) {
		return s;
	}
	std::mt19937 rng(seed);
	std::vector<Candidate> c = draw_candidates(as, max_pairs * VQ_CANDIDATES_PER_CELL, rng);
	s.candidates = static_cast<int>(c.size());
	s.inconsistent = drop_inconsistent(c);
	if (c.empty()) {
		return s;
	}
	int k = std::min(max_pairs, static_cast<int>(c.size()));
	std::vector<int> cell = quantise(c, k);
	std::vector<int> best(k, -1);
	for (size_t i = 0; i < c.size(); i++) {
		int q = cell[i];
		if (best[q] < 0 || c[i].angle > c[best[q]].angle) {
			best[q] = static_cast<int>(i);
		}
	}
	for (int q = 0; q < k; q++) {
		if (best[q] >= 0) {
			s.moves.push_back(c[best[q]].m);
		}
	}
	return s;
}

Selection select_consecutive(const Assoc &as, int max_pairs)
{
	Selection s;
	int n = static_cast<int>(as.hand.size());
	if (n < 2 || max_pairs <= 0) {
		return s;
	}
	int pairs = n - 1;
	int take = std::min(pairs, max_pairs);
	for (int k = 0; k < take; k++) {
		int i = static_cast<int>(static_cast<long>(k) * pairs / take);
		s.moves.push_back(assoc_movement(as, i, i + 1));
	}
	s.candidates = pairs;
	return s;
}

MotionStats motion_stats(const std::vector<Movement> &moves)
{
	MotionStats ms;
	ms.n = static_cast<int>(moves.size());
	if (moves.empty()) {
		return ms;
	}
	std::vector<double> ang;
	Eigen::Matrix3d scat = Eigen::Matrix3d::Zero(), scat_eye = Eigen::Matrix3d::Zero();
	Eigen::Matrix3d info = Eigen::Matrix3d::Zero();
	double wsum = 0;
	for (const Movement &m : moves) {
		Eigen::AngleAxisd a(m.A.R), b(m.B.R);
		ang.push_back(a.angle());
		Eigen::Matrix3d IA = Eigen::Matrix3d::Identity() - m.A.R;
		info += IA.transpose() * IA / moves.size();
		if (a.angle() < STATS_MIN_ANGLE_RAD) {
			continue;
		}
		double w = 1 - std::cos(a.angle());
		scat += w * a.axis() * a.axis().transpose();
		scat_eye += w * b.axis() * b.axis().transpose();
		wsum += w;
	}
	ms.median_rot_deg = he::median_of(ang) * 180 / M_PI;
	ms.info_min = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(info).eigenvalues()(0);
	if (wsum > 0) {
		Eigen::Vector3d ev =
		    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(scat).eigenvalues();
		ms.axis_spread_deg =
		    2 * std::atan(std::sqrt(std::max(0.0, ev(1)) / ev(2))) * 180 / M_PI;
		Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> ee(scat_eye);
		ms.dominant_axis_eye = ee.eigenvectors().col(2);
	}
	return ms;
}

} // namespace he

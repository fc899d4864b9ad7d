// residual.cc: the paper's error measure (Schmidt, Vogt, Niemann 2005,
// Sect. 5). The computed X and scale turn the hand data into predicted eye
// movements B' = X^-1 A X (translation divided by the scale); over randomly
// chosen relative movements the mean rotation error angle(B'^-1 B) in degrees
// and the mean relative translation error |t_B' - t_B| / |t_B| are reported.
#include <algorithm>
#include <cmath>
#include <random>

#include "pipeline.hh"
#include "robust.hh"

namespace
{

// Random relative movements averaged (the standard error of a mean of 500 is
// under 5 % of the spread).
const int RES_PAIRS = 500;
const int RES_TRIES_PER_PAIR = 8;
// Movements with an eye translation under this many metres are not drawn: a
// relative error of a near-zero translation measures only its noise (at the
// noise model's 0.1 mm hand and 0.3 deg x 0.3 m lever arm the error of a
// movement is about 1.5 mm, i.e. 30 % of 5 mm).
const double RES_MIN_TRANS_M = 0.005;
// A movement whose rotation error exceeds median + 8 robust sigmas and the
// floor is a gross outlier (an SfM failure, a tracking glitch): it is counted
// and left out of the means, so that one bad pose does not decide the gate.
const double RES_GROSS_SIGMAS = 8;
const double RES_GROSS_FLOOR_DEG = 2;

// The mean length of a 3-vector of independent normal components whose
// variances sum to var: sqrt(8 var / (3 pi)) (exact when isotropic).
double mean_norm(double var)
{
	return std::sqrt(8 * var / (3 * M_PI));
}

} // namespace

namespace he
{

Residual paper_residual(const Assoc &as, const Rigid &X, double scale, unsigned seed,
                        const StreamNoise *hand_noise, const StreamNoise *eye_noise)
{
	Residual r;
	int n = static_cast<int>(as.hand.size());
	if (n < 2 || !(scale > 0)) {
		return r;
	}
	std::mt19937 rng(seed ^ 0x5ec7105u);
	std::uniform_int_distribution<int> pick(0, n - 1);
	const bool predict = hand_noise && eye_noise && hand_noise->ok && eye_noise->ok;
	std::vector<double> rot, rel, prot, prel;
	for (int tries = 0; tries < RES_PAIRS * RES_TRIES_PER_PAIR && (int)rot.size() < RES_PAIRS;
	     tries++) {
		int i = pick(rng), j = pick(rng);
		if (i == j) {
			continue;
		}
		Movement m = assoc_movement(as, i, j);
		if (scale * m.B.t.norm() < RES_MIN_TRANS_M) {
			continue;
		}
		Eigen::Matrix3d Rp = X.R.transpose() * m.A.R * X.R;
		Eigen::Vector3d tp = X.R.transpose() * (m.A.R * X.t + m.A.t - X.t) / scale;
		rot.push_back(rotation_angle(Rp.transpose() * m.B.R) * 180 / M_PI);
		rel.push_back((tp - m.B.t).norm() / m.B.t.norm());
		if (predict) {
			// Noise at both poses of both streams: the rotation error of
			// B'^-1 B has variance 2 (eye + hand); the translation's comes
			// from both streams' positions and from their rotations acting
			// on the lever arm and on the movements' own translations
			// (a rotation error d acting on v: variance 2/3 |v|^2 tr(d)).
			double vr = 2 * (eye_noise->rot_var + hand_noise->rot_var);
			double lever = (m.A.R * X.t + m.A.t).squaredNorm() + X.t.squaredNorm();
			double vh = 2 * hand_noise->pos_var + 2.0 / 3 * hand_noise->rot_var * lever;
			double ve = 2 * eye_noise->pos_var +
			            2.0 / 3 * eye_noise->rot_var * m.B.t.squaredNorm();
			prot.push_back(mean_norm(vr) * 180 / M_PI);
			prel.push_back(mean_norm(vh / (scale * scale) + ve) / m.B.t.norm());
		}
	}
	if (rot.empty()) {
		return r;
	}
	std::vector<double> dev;
	double med = he::median_of(rot);
	for (double v : rot) {
		dev.push_back(std::fabs(v - med));
	}
	double lim = std::max(RES_GROSS_FLOOR_DEG,
	                      med + RES_GROSS_SIGMAS * he::MAD_TO_SIGMA * he::median_of(dev));
	double sr = 0, st = 0;
	for (size_t k = 0; k < rot.size(); k++) {
		if (rot[k] > lim) {
			r.excluded++;
			continue;
		}
		sr += rot[k];
		st += rel[k];
		if (predict) {
			r.pred_rot_deg += prot[k];
			r.pred_trans_rel += prel[k];
		}
		r.pairs++;
	}
	if (r.pairs > 0) {
		r.rot_deg = sr / r.pairs;
		r.trans_rel = st / r.pairs;
		r.pred_rot_deg /= r.pairs;
		r.pred_trans_rel /= r.pairs;
	}
	return r;
}

} // namespace he

// joint.cc: the joint method: robust joint refinement of T_marker_camera,
// scale and time offset on the absolute poses (see joint.hh).
//
// Pipeline of joint_refine():
//  1. eye positions normalised (robust centre and spread) so that any eye
//     unit (1e-3..1e3 m) gives the same conditioning; the hand stays metric;
//  2. for every eye pose, a local quadratic model of the hand around
//     t_i + d (joint_hand.cc): the light smoothing and the derivative in d;
//  3. outliers removed by the scale-independent test: the rotation angle of
//     an eye movement equals the hand's (pairs 1..3 frames apart; a pose
//     whose median angle mismatch is beyond kAngleSigmas robust sigmas goes);
//  4. rotations by alternating chordal means of R_S and R_X (start init.X),
//     then t_X, scale and t_S linearly;
//  5. rounds of a Ceres fit of all 14 unknowns (Cauchy loss) with the
//     residuals whitened by a 6x6 noise covariance estimated robustly from
//     the residuals, the hand re-linearised at the new d after each round;
//  6. Mahalanobis rejection (chi-square, 6 dof), a final least-squares fit;
//  7. covariance: sandwich (J^T J)^-1 M (J^T J)^-1 where M holds the
//     cross-covariances of residuals that share hand samples (the smoothing
//     windows overlap), so sigma stays honest.
#include "joint.hh"
#include "joint_private.hh"

#include <ceres/ceres.h>

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>

namespace he
{

namespace
{

using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;

constexpr int kNumParams = 14;     // phiX 3, tX 3, phiS 3, tS 3, log k 1, delta 1
constexpr int kMinPoses = 10;      // fewer usable eye poses: refuse
constexpr double kAngleSigmas = 5; // rotation-angle test threshold (robust sigmas)
constexpr int kAngleLags = 3;      // pairs i, i +- 1..3 for the angle test
constexpr double kMadToSigma = 1.4826;
constexpr double kCauchyScale = 3;        // on the whitened 6-vector
constexpr double kCovKeep = 0.999;        // residuals kept for the noise covariance
constexpr double kRejectP = 1e-4;         // false-rejection rate of the Mahalanobis test
constexpr double kRotFloor = 1e-9;        // rad: noise floor (noise-free data)
constexpr double kPosFloor = 1e-9;        // normalised eye units
constexpr double kRobustConverged = 1e-4; // s: robust rounds done (before rejection)
constexpr double kOffsetConverged = 1e-5; // s: re-linearisation done (<< sigma of d)
constexpr int kAlternations = 20;         // rotation alternation steps
constexpr int kCeresIterations = 50;
constexpr double kCorrMaxSpan = 2.0;     // s: longest residual correlation looked for
constexpr double kCorrSignificance = 2;  // autocorrelation noise level, in 1/sqrt(n)
constexpr double kEivStep = 1e-5;        // rad / m: differences for the EIV correction
constexpr double kCeresTolerance = 1e-9; // relative

// P(chi2 with 2m dof <= x) = 1 - exp(-x/2) sum_{j<m} (x/2)^j / j!.
double chi2_cdf_even(double x, int dof)
{
	double h = 0.5 * x, term = 1, sum = 0;
	for (int j = 0; j < dof / 2; j++) {
		sum += term;
		term *= h / (j + 1);
	}
	return 1 - std::exp(-h) * sum;
}

double chi2_quantile_even(double p, int dof)
{
	double lo = 0, hi = 1000;
	for (int k = 0; k < 200; k++) {
		double mid = 0.5 * (lo + hi);
		(chi2_cdf_even(mid, dof) < p ? lo : hi) = mid;
	}
	return 0.5 * (lo + hi);
}

double median(std::vector<double> v)
{
	if (v.empty()) {
		return NAN;
	}
	size_t h = v.size() / 2;
	std::nth_element(v.begin(), v.begin() + h, v.end());
	return v[h];
}

// One usable eye pose: normalised eye pose and the hand model around it.
struct Obs {
	int idx;
	double t;
	Eigen::Matrix3d RE;
	Eigen::Vector3d tE;
	jointp::HandLocal h;
};

// The estimate in the normalised problem.
struct State {
	Eigen::Matrix3d RX, RS;
	Eigen::Vector3d tX, tS;
	double u = 0; // log(k), k = normalised eye units per metre
	double d = 0; // time offset
};

// Ceres cost of one eye pose with the analytic Jacobian of joint_cost.cc.
class PoseCost : public ceres::SizedCostFunction<6, 3, 3, 3, 3, 1, 1>
{
      public:
	explicit PoseCost(const jointp::PoseData &pd) : pd_(pd)
	{
	}
	bool Evaluate(const double *const *x, double *res, double **jac) const override
	{
		if (!jac) {
			jointp::pose_eval(pd_, x, res, nullptr);
			return true;
		}
		jointp::Jac6x14 J;
		jointp::pose_eval(pd_, x, res, &J);
		static const int off[7] = {0, 3, 6, 9, 12, 13, 14};
		for (int b = 0; b < 6; b++) {
			if (!jac[b]) {
				continue;
			}
			int w = off[b + 1] - off[b];
			for (int i = 0; i < 6; i++) {
				for (int j = 0; j < w; j++) {
					jac[b][i * w + j] = J(i, off[b] + j);
				}
			}
		}
		return true;
	}

      private:
	jointp::PoseData pd_;
};

jointp::PoseData pose_data(const Obs &o, const State &s, const Mat6 &W)
{
	return jointp::PoseData{o.RE.transpose(), s.RX, s.RS, o.tE, o.h, W, o.t + s.d - o.h.tau0};
}

// Unwhitened residual of one observation at a state (double).
Vec6 residual(const Obs &o, const State &s)
{
	Rigid H = jointp::hand_eval(o.h, o.t + s.d - o.h.tau0);
	Vec6 r;
	r.head<3>() = jointp::so3_log(o.RE.transpose() * s.RS * H.R * s.RX);
	Eigen::Vector3d tp = std::exp(s.u) * (s.RS * (H.R * s.tX + H.t)) + s.tS;
	r.tail<3>() = o.RE.transpose() * (tp - o.tE);
	return r;
}

// Options and fixed quantities of one joint_refine call.
struct Ctx {
	const std::vector<he_pose> *hand;
	const JointOptions *opt;
	double lo_d, hi_d; // allowed offsets
};

// Builds the observations with hand models around t_i + d; keeps only the
// eye poses in mask (if not empty).
std::vector<Obs> build_obs(const Ctx &c, const std::vector<Obs> &base, double d)
{
	std::vector<Obs> out;
	for (const Obs &b : base) {
		Obs o = b;
		if (jointp::hand_local(*c.hand, o.t + d, c.opt->hand_smooth_s, c.opt->max_gap_s,
		                       &o.h)) {
			out.push_back(o);
		}
	}
	return out;
}

// Per-pose angle-test scores: the median |angle(A) - angle(B)| over the
// pairs (i, i +- 1..kAngleLags) whose partner is not flagged.
std::vector<double> angle_scores(const std::vector<Obs> &obs, const std::vector<double> &ta,
                                 const std::vector<double> &tb, const std::vector<char> &flag,
                                 std::vector<double> *all)
{
	size_t n = obs.size();
	std::vector<std::vector<double>> per(n);
	for (size_t i = 0; i < n; i++) {
		for (int L = 1; L <= kAngleLags && i + L < n; L++) {
			double e =
			    std::fabs(ta[i * kAngleLags + L - 1] - tb[i * kAngleLags + L - 1]);
			if (!flag[i + L]) {
				per[i].push_back(e);
			}
			if (!flag[i]) {
				per[i + L].push_back(e);
			}
			if (all && !flag[i] && !flag[i + L]) {
				all->push_back(e);
			}
		}
	}
	std::vector<double> score(n, 0);
	for (size_t i = 0; i < n; i++) {
		score[i] = per[i].empty() ? 0 : median(per[i]);
	}
	return score;
}

// The angle test (scale-independent: the rotation angle of an eye movement
// equals the hand's): drops observations whose pairs with their neighbours
// disagree by more than kAngleSigmas robust sigmas. Two passes, so that an
// inlier next to outliers is judged on its good neighbours. Returns the
// number dropped.
int angle_test(std::vector<Obs> *obs)
{
	size_t n = obs->size();
	std::vector<Eigen::Matrix3d> RH(n);
	for (size_t i = 0; i < n; i++) {
		RH[i] = jointp::hand_eval((*obs)[i].h, 0).R;
	}
	std::vector<double> ta(n * kAngleLags, 0), tb(n * kAngleLags, 0);
	for (size_t i = 0; i < n; i++) {
		for (int L = 1; L <= kAngleLags && i + L < n; L++) {
			const Obs &a = (*obs)[i], &b = (*obs)[i + L];
			ta[i * kAngleLags + L - 1] =
			    jointp::so3_log(RH[i].transpose() * RH[i + L]).norm();
			tb[i * kAngleLags + L - 1] =
			    jointp::so3_log(a.RE.transpose() * b.RE).norm();
		}
	}
	std::vector<char> flag(n, 0);
	std::vector<double> all;
	std::vector<double> sc = angle_scores(*obs, ta, tb, flag, &all);
	double sig = std::max(kMadToSigma * median(all), kRotFloor);
	for (size_t i = 0; i < n; i++) {
		flag[i] = sc[i] > kAngleSigmas * sig;
	}
	all.clear();
	sc = angle_scores(*obs, ta, tb, flag, &all);
	sig = std::max(kMadToSigma * median(all), kRotFloor);
	std::vector<Obs> keep;
	for (size_t i = 0; i < n; i++) {
		if (sc[i] <= kAngleSigmas * sig) {
			keep.push_back((*obs)[i]);
		}
	}
	int dropped = (int)(n - keep.size());
	*obs = keep;
	return dropped;
}

// Rotations by alternating chordal means, then t_X, k, t_S linearly.
bool linear_start(const std::vector<Obs> &obs, const Estimate &init, double k_fixed, bool est_scale,
                  State *s)
{
	size_t n = obs.size();
	std::vector<Rigid> H(n);
	for (size_t i = 0; i < n; i++) {
		H[i] = jointp::hand_eval(obs[i].h, 0);
	}
	s->RX = init.X.R;
	for (int it = 0; it < kAlternations; it++) {
		Eigen::Matrix3d MS = Eigen::Matrix3d::Zero(), MX = Eigen::Matrix3d::Zero();
		for (size_t i = 0; i < n; i++) {
			MS += obs[i].RE * s->RX.transpose() * H[i].R.transpose();
		}
		s->RS = jointp::project_rotation(MS);
		for (size_t i = 0; i < n; i++) {
			MX += H[i].R.transpose() * s->RS.transpose() * obs[i].RE;
		}
		s->RX = jointp::project_rotation(MX);
	}
	// tE = RS RH v + k RS pH + tS, v = k tX (k fixed: tE - k RS pH = RS RH v + tS).
	int nu = est_scale ? 7 : 6;
	Eigen::MatrixXd A = Eigen::MatrixXd::Zero(3 * n, nu);
	Eigen::VectorXd b(3 * n);
	for (size_t i = 0; i < n; i++) {
		A.block<3, 3>(3 * i, 0) = s->RS * H[i].R;
		A.block<3, 3>(3 * i, 3) = Eigen::Matrix3d::Identity();
		b.segment<3>(3 * i) = obs[i].tE;
		if (est_scale) {
			A.block<3, 1>(3 * i, 6) = s->RS * H[i].t;
		} else {
			b.segment<3>(3 * i) -= k_fixed * s->RS * H[i].t;
		}
	}
	Eigen::VectorXd x = A.colPivHouseholderQr().solve(b);
	double k = est_scale ? x[6] : k_fixed;
	if (!x.allFinite() || !(k > 0)) {
		return false;
	}
	s->u = std::log(k);
	s->tX = x.head<3>() / k;
	s->tS = x.segment<3>(3);
	return true;
}

// Robust 6x6 covariance of residuals: MAD start, then covariance of those
// within the kCovKeep chi-square quantile, corrected for the truncation.
Mat6 robust_cov(const std::vector<Vec6> &r)
{
	Mat6 S = Mat6::Zero();
	for (int c = 0; c < 6; c++) {
		std::vector<double> v;
		for (const Vec6 &x : r) {
			v.push_back(std::fabs(x[c]));
		}
		double s = kMadToSigma * median(v);
		double fl = c < 3 ? kRotFloor : kPosFloor;
		S(c, c) = std::max(s * s, fl * fl);
	}
	double cut = chi2_quantile_even(kCovKeep, 6);
	double kappa = chi2_cdf_even(cut, 8) / chi2_cdf_even(cut, 6);
	for (int it = 0; it < 4; it++) {
		Eigen::LLT<Mat6> llt(S);
		Mat6 acc = Mat6::Zero();
		int n = 0;
		for (const Vec6 &x : r) {
			if (x.dot(llt.solve(x)) <= cut) {
				acc += x * x.transpose();
				n++;
			}
		}
		if (n < 7) {
			break;
		}
		S = acc / (n * kappa);
		for (int c = 0; c < 6; c++) {
			double fl = c < 3 ? kRotFloor : kPosFloor;
			S(c, c) += fl * fl;
		}
	}
	return S;
}

Mat6 whitener(const Mat6 &S)
{
	Eigen::LLT<Mat6> llt(S);
	Mat6 L = llt.matrixL();
	return L.inverse();
}

// One Ceres fit on obs (hand linearised at s->d). Updates *s.
bool fit(const Ctx &c, const std::vector<Obs> &obs, const Mat6 &W, bool robust, State *s)
{
	double phiX[3] = {0, 0, 0}, phiS[3] = {0, 0, 0}, tX[3], tS[3], u = s->u, dd = 0;
	std::copy(s->tX.data(), s->tX.data() + 3, tX);
	std::copy(s->tS.data(), s->tS.data() + 3, tS);
	ceres::Problem::Options po;
	ceres::Problem pb(po);
	for (const Obs &o : obs) {
		pb.AddResidualBlock(new PoseCost(pose_data(o, *s, W)),
		                    robust ? new ceres::CauchyLoss(kCauchyScale) : nullptr, phiX,
		                    tX, phiS, tS, &u, &dd);
	}
	if (!c.opt->estimate_scale) {
		pb.SetParameterBlockConstant(&u);
	}
	if (!c.opt->estimate_offset) {
		pb.SetParameterBlockConstant(&dd);
	} else {
		double reach = 1e9;
		for (const Obs &o : obs) {
			reach = std::min(reach, o.h.reach);
		}
		pb.SetParameterLowerBound(&dd, 0, std::max(-reach, c.lo_d - s->d));
		pb.SetParameterUpperBound(&dd, 0, std::min(reach, c.hi_d - s->d));
	}
	ceres::Solver::Options so;
	so.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;
	so.max_num_iterations = kCeresIterations;
	so.function_tolerance = kCeresTolerance;
	so.gradient_tolerance = kCeresTolerance * 1e-2;
	so.parameter_tolerance = kCeresTolerance;
	so.num_threads = 1;
	so.initial_trust_region_radius = 1e12;
	so.logging_type = ceres::SILENT;
	ceres::Solver::Summary sum;
	ceres::Solve(so, &pb, &sum);
	if (!sum.IsSolutionUsable()) {
		return false;
	}
	s->RX = s->RX * jointp::so3_exp(Eigen::Map<Eigen::Vector3d>(phiX));
	s->RS = s->RS * jointp::so3_exp(Eigen::Map<Eigen::Vector3d>(phiS));
	s->tX = Eigen::Map<Eigen::Vector3d>(tX);
	s->tS = Eigen::Map<Eigen::Vector3d>(tS);
	s->u = u;
	s->d += dd;
	return true;
}

std::vector<Vec6> residuals(const std::vector<Obs> &obs, const State &s)
{
	std::vector<Vec6> r;
	for (const Obs &o : obs) {
		r.push_back(residual(o, s));
	}
	return r;
}

using Mat14 = Eigen::Matrix<double, kNumParams, kNumParams>;

// Whitened residuals and Jacobian (6N x 14) of obs at s.
void jacobian(const std::vector<Obs> &obs, const Mat6 &W, const State &s, Eigen::MatrixXd *J,
              Eigen::VectorXd *r)
{
	double phiX[3] = {0, 0, 0}, phiS[3] = {0, 0, 0}, tX[3], tS[3], u = s.u, dd = 0;
	std::copy(s.tX.data(), s.tX.data() + 3, tX);
	std::copy(s.tS.data(), s.tS.data() + 3, tS);
	const double *x[6] = {phiX, tX, phiS, tS, &u, &dd};
	*J = Eigen::MatrixXd(6 * obs.size(), kNumParams);
	*r = Eigen::VectorXd(6 * obs.size());
	for (size_t i = 0; i < obs.size(); i++) {
		jointp::Jac6x14 Ji;
		jointp::pose_eval(pose_data(obs[i], s, W), x, r->data() + 6 * i, &Ji);
		J->middleRows(6 * i, 6) = Ji;
	}
}

// Lag in eye frames between observations i <= j (at least 1 if i < j).
int frame_lag(const std::vector<Obs> &obs, size_t i, size_t j, double step)
{
	int lag = (int)std::lround((obs[j].t - obs[i].t) / step);
	return j > i ? std::max(1, lag) : 0;
}

// First j > i whose lag from i is at least k (k >= 1), by bisection on the
// stamps (the lag grows with j).
size_t first_at_lag(const std::vector<Obs> &obs, size_t i, int k, double step)
{
	size_t lo = i + 1, hi = obs.size();
	while (lo < hi) {
		size_t mid = lo + (hi - lo) / 2;
		if (frame_lag(obs, i, mid, step) < k) {
			lo = mid + 1;
		} else {
			hi = mid;
		}
	}
	return lo;
}

// Adds the cross-covariances of lags [a, b] (1 <= a) to C (sized b + 1) from
// the whitened residuals r: sum over the pairs i < j at those lags of
// r_i r_j^T, divided by their count. O(n (b - a + 1)) with 6x6 fixed blocks.
void add_lags(const std::vector<Obs> &obs, const Eigen::VectorXd &r, double step, int a, int b,
              std::vector<Mat6> *C)
{
	std::vector<long> cnt(b + 1, 0);
	size_t n = obs.size();
	for (size_t i = 0; i < n; i++) {
		Vec6 ri = r.segment<6>(6 * i);
		for (size_t j = first_at_lag(obs, i, a, step); j < n; j++) {
			int lag = frame_lag(obs, i, j, step);
			if (lag > b) {
				break;
			}
			(*C)[lag].noalias() += ri * r.segment<6>(6 * j).transpose();
			cnt[lag]++;
		}
	}
	for (int k = a; k <= b; k++) {
		(*C)[k] /= (double)std::max(1L, cnt[k]);
	}
}

// The largest lag (frames, up to max_lag) of two observations whose hand
// windows overlap (they share hand samples). O(n) amortised: the windows
// and stamps both increase.
int hand_overlap_lag(const std::vector<Obs> &obs, double step, int max_lag)
{
	int L = 0;
	size_t n = obs.size(), j = 0;
	for (size_t i = 0; i < n; i++) {
		j = std::max(j, i);
		while (j + 1 < n && obs[j + 1].h.t_lo <= obs[i].h.t_hi) {
			j++;
		}
		if (j > i) {
			L = std::max(L, frame_lag(obs, i, j, step));
		}
	}
	return std::min(L, max_lag);
}

// How many lags enter the covariance: those sharing hand samples, then as
// long as the residuals' autocorrelation trace(C_k)/trace(C_0) stays above
// its noise level 2/sqrt(n) (slowly correlated eye errors, e.g. SfM drift).
// C[0..L] are computed on the way, a block of lags at a time, only as far as
// they are needed: O(n L).
std::vector<Mat6> correlated_lags(const std::vector<Obs> &obs, const Eigen::VectorXd &r,
                                  double step, int max_lag, int *ret_L)
{
	size_t n = obs.size();
	std::vector<Mat6> C(1, Mat6::Zero());
	for (size_t i = 0; i < n; i++) {
		C[0].noalias() += r.segment<6>(6 * i) * r.segment<6>(6 * i).transpose();
	}
	C[0] /= (double)std::max<size_t>(1, n);
	int L = hand_overlap_lag(obs, step, max_lag), done = 0;
	double noise = kCorrSignificance / std::sqrt((double)n), c0 = C[0].trace();
	for (;;) {
		int want = std::min(max_lag, std::max(L + 1, 2 * done + 1));
		if (want > done) {
			C.resize(want + 1, Mat6::Zero());
			add_lags(obs, r, step, done + 1, want, &C);
			done = want;
		}
		while (L + 1 <= done && c0 > 0 && C[L + 1].trace() / c0 > noise) {
			L++;
		}
		if (L < done || done >= max_lag) {
			break;
		}
	}
	*ret_L = std::min(L, done);
	return C;
}

// Sandwich covariance of the active parameters: (J^T J)^-1 M (J^T J)^-1,
// M = sum_i J_i^T C_0 J_i + the lagged terms of the correlated pairs.
// Falls back to the plain part if the lagged one is not positive. O(n L):
// per observation i, S_i = sum_j C[lag(i, j)] J_j over its partners, then
// J_i^T S_i, with the 6 x p blocks fixed-size (no allocation per pair).
bool covariance(const std::vector<Obs> &obs, const Mat6 &W, const State &s,
                const std::vector<int> &active, Mat14 *ret, double *ret_inflation)
{
	using Blk = Eigen::Matrix<double, 6, Eigen::Dynamic, 0, 6, kNumParams>;
	using Sq = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kNumParams, kNumParams>;
	Eigen::MatrixXd Jf;
	Eigen::VectorXd r;
	jacobian(obs, W, s, &Jf, &r);
	size_t n = obs.size();
	int p = (int)active.size();
	std::vector<Blk> J(n, Blk(6, p));
	Sq JtJ = Sq::Zero(p, p);
	for (size_t i = 0; i < n; i++) {
		for (int k = 0; k < p; k++) {
			J[i].col(k) = Jf.block<6, 1>(6 * i, active[k]);
		}
		JtJ.noalias() += J[i].transpose() * J[i];
	}
	Sq inv = JtJ.ldlt().solve(Sq::Identity(p, p));
	std::vector<double> gaps;
	for (size_t i = 1; i < n; i++) {
		gaps.push_back(obs[i].t - obs[i - 1].t);
	}
	double step = median(gaps);
	int L = 0;
	std::vector<Mat6> C =
	    correlated_lags(obs, r, step, (int)std::lround(kCorrMaxSpan / step), &L);
	Sq meat0 = Sq::Zero(p, p), lagged = Sq::Zero(p, p);
	Blk S(6, p);
	for (size_t i = 0; i < n; i++) {
		meat0.noalias() += J[i].transpose() * (C[0] * J[i]);
		S.setZero();
		for (size_t j = i + 1; j < n; j++) {
			int lag = frame_lag(obs, i, j, step);
			if (lag > L) {
				break;
			}
			S.noalias() += C[lag] * J[j];
		}
		lagged.noalias() += J[i].transpose() * S;
	}
	Sq meat = meat0 + lagged + lagged.transpose();
	double dof = 6.0 * n / std::max(1.0, 6.0 * n - p);
	Sq plain = dof * inv * meat0 * inv, full = dof * inv * meat * inv;
	if (!full.allFinite() || full.diagonal().minCoeff() < 0) {
		full = plain;
	}
	*ret_inflation = full.trace() > 0 ? full.trace() / plain.trace() : 1;
	Mat14 out = Mat14::Zero();
	for (int a = 0; a < p; a++) {
		for (int b = 0; b < p; b++) {
			out(active[a], active[b]) = full(a, b);
		}
	}
	*ret = out;
	return out.allFinite();
}

// Per-axis variances of the hand's rotation (rad^2) and position (m^2)
// noise, pooled from the residuals of the local fits; false if no dof.
bool hand_noise(const std::vector<Obs> &obs, double *ret_w2, double *ret_p2)
{
	double sw = 0, sp = 0;
	long dof = 0;
	for (const Obs &o : obs) {
		sw += o.h.rss_w.sum();
		sp += o.h.rss_p.sum();
		dof += o.h.dof;
	}
	if (dof <= 0) {
		return false;
	}
	*ret_w2 = sw / (3.0 * dof);
	*ret_p2 = sp / (3.0 * dof);
	return true;
}

// First-order errors-in-variables correction. The hand poses enter the
// model with noise u (covariance C_i = lev0_i diag(s_w^2, s_p^2)), which
// biases least squares (attenuation, mostly of the scale): at the truth
// E[sum J_i^T r_i] = sum_i sum_a C_i,aa (dJ_i/du_a)^T (dr_i/du_a), so the
// estimate is moved by (J^T J)^-1 times that (derivatives by central
// differences of the analytic Jacobian).
void eiv_correct(const std::vector<Obs> &obs, const Mat6 &W, const std::vector<int> &active,
                 State *s)
{
	double w2, p2;
	if (!hand_noise(obs, &w2, &p2)) {
		return;
	}
	double phiX[3] = {0, 0, 0}, phiS[3] = {0, 0, 0}, tX[3], tS[3], u = s->u, dd = 0;
	std::copy(s->tX.data(), s->tX.data() + 3, tX);
	std::copy(s->tS.data(), s->tS.data() + 3, tS);
	const double *x[6] = {phiX, tX, phiS, tS, &u, &dd};
	Eigen::Matrix<double, kNumParams, kNumParams> info;
	info.setZero();
	Eigen::Matrix<double, kNumParams, 1> B = Eigen::Matrix<double, kNumParams, 1>::Zero();
	for (const Obs &o : obs) {
		jointp::PoseData pd = pose_data(o, *s, W);
		jointp::Jac6x14 J0, Jp, Jm;
		Vec6 r0, rp, rm;
		jointp::pose_eval(pd, x, r0.data(), &J0);
		info += J0.transpose() * J0;
		for (int a = 0; a < 6; a++) {
			jointp::PoseData q = pd;
			Eigen::Vector3d &v = a < 3 ? q.h.w[0] : q.h.p[0];
			v[a % 3] += kEivStep;
			jointp::pose_eval(q, x, rp.data(), &Jp);
			v[a % 3] -= 2 * kEivStep;
			jointp::pose_eval(q, x, rm.data(), &Jm);
			double C = o.h.lev0 * (a < 3 ? w2 : p2);
			B += C * ((Jp - Jm).transpose() * (rp - rm)) / (4 * kEivStep * kEivStep);
		}
	}
	int p = (int)active.size();
	Eigen::MatrixXd Ia(p, p);
	Eigen::VectorXd Ba(p);
	for (int a = 0; a < p; a++) {
		Ba[a] = B[active[a]];
		for (int b = 0; b < p; b++) {
			Ia(a, b) = info(active[a], active[b]);
		}
	}
	Eigen::VectorXd da = Ia.ldlt().solve(Ba);
	if (!da.allFinite()) {
		return;
	}
	Eigen::Matrix<double, kNumParams, 1> D = Eigen::Matrix<double, kNumParams, 1>::Zero();
	for (int a = 0; a < p; a++) {
		D[active[a]] = da[a];
	}
	s->RX = s->RX * jointp::so3_exp(D.segment<3>(0));
	s->tX += D.segment<3>(3);
	s->RS = s->RS * jointp::so3_exp(D.segment<3>(6));
	s->tS += D.segment<3>(9);
	s->u += D[12];
	s->d += D[13];
}

// Input checks (Ceres and Eigen must never see NaN or unsorted streams).
bool valid_stream(const std::vector<he_pose> &v, std::string *why, const char *name)
{
	for (size_t i = 0; i < v.size(); i++) {
		const he_pose &p = v[i];
		bool fin = std::isfinite(p.t);
		double qn = 0;
		for (int k = 0; k < 3; k++) {
			fin = fin && std::isfinite(p.p[k]);
		}
		for (int k = 0; k < 4; k++) {
			fin = fin && std::isfinite(p.q[k]);
			qn += p.q[k] * p.q[k];
		}
		if (!fin || !(qn > 0.5 && qn < 2)) {
			*why = std::string(name) + " stream: non-finite value or bad quaternion";
			return false;
		}
		if (i > 0 && !(p.t > v[i - 1].t)) {
			*why = std::string(name) + " stream: timestamps do not increase";
			return false;
		}
	}
	return true;
}

// Normalised eye observations (robust centre, spread); empty on failure.
std::vector<Obs> normalise(const std::vector<he_pose> &eye, const std::vector<char> &mask,
                           Eigen::Vector3d *c, double *spread)
{
	std::vector<double> xs[3];
	for (const he_pose &p : eye) {
		for (int k = 0; k < 3; k++) {
			xs[k].push_back(p.p[k]);
		}
	}
	for (int k = 0; k < 3; k++) {
		(*c)[k] = median(xs[k]);
	}
	std::vector<double> dist;
	for (const he_pose &p : eye) {
		dist.push_back((Eigen::Vector3d(p.p[0], p.p[1], p.p[2]) - *c).norm());
	}
	*spread = median(dist);
	std::vector<Obs> out;
	if (!(*spread > 0) || !std::isfinite(*spread)) {
		return out;
	}
	for (size_t i = 0; i < eye.size(); i++) {
		if (!mask.empty() && !mask[i]) {
			continue;
		}
		Obs o;
		Rigid E = jointp::pose_to_rigid(eye[i]);
		o.idx = (int)i;
		o.t = eye[i].t;
		o.RE = E.R;
		o.tE = (E.t - *c) / *spread;
		out.push_back(o);
	}
	return out;
}

// Rounds of robust fits with re-estimated noise and re-linearised hand.
bool robust_rounds(const Ctx &c, const std::vector<Obs> &base, std::vector<Obs> *obs, Mat6 *S,
                   State *s)
{
	const JointOptions &o = *c.opt;
	for (int r = 0; r < std::max(1, o.max_rounds); r++) {
		double d_before = s->d;
		if (!fit(c, *obs, whitener(*S), true, s)) {
			return false;
		}
		*obs = build_obs(c, base, s->d);
		if ((int)obs->size() < kMinPoses) {
			return false;
		}
		if (!o.noise_given) {
			*S = robust_cov(residuals(*obs, *s));
		}
		if (r > 0 && std::fabs(s->d - d_before) < kRobustConverged) {
			break;
		}
	}
	return true;
}

// Drops observations beyond the chi-square (6 dof) rejection quantile.
int mahalanobis_reject(std::vector<Obs> *obs, const Mat6 &S, const State &s)
{
	double cut = chi2_quantile_even(1 - kRejectP, 6);
	Eigen::LLT<Mat6> llt(S);
	std::vector<Obs> keep;
	for (const Obs &x : *obs) {
		Vec6 r = residual(x, s);
		if (r.dot(llt.solve(r)) <= cut) {
			keep.push_back(x);
		}
	}
	int n = (int)(obs->size() - keep.size());
	*obs = keep;
	return n;
}

// Final least-squares rounds (no loss) on the inliers, the hand
// re-linearised at the new d until d settles.
bool final_rounds(const Ctx &c, const Mat6 &S, std::vector<Obs> *obs, State *s)
{
	std::vector<Obs> base = *obs;
	for (int r = 0; r < std::max(1, c.opt->max_rounds); r++) {
		double d_before = s->d;
		if ((int)obs->size() < kMinPoses || !fit(c, *obs, whitener(S), false, s)) {
			return false;
		}
		*obs = build_obs(c, base, s->d);
		if (std::fabs(s->d - d_before) < kOffsetConverged) {
			break;
		}
	}
	return (int)obs->size() >= kMinPoses;
}

// The result in the caller's units: X, scale (metres per eye unit), offset,
// S, noise (D: normalised -> eye units) and the 8x8 covariance of
// [rotvec X, t_X, scale, offset].
void fill_result(const State &s, const Mat14 &P, const Mat6 &S, const Mat6 &D, double sp,
                 const Eigen::Vector3d &c0, JointResult *res)
{
	double k = std::exp(s.u) * sp; // eye units per metre
	res->X.R = s.RX;
	res->X.t = s.tX;
	res->scale = 1 / k;
	res->offset = s.d;
	res->R_world_tracker = s.RS;
	res->t_world = sp * s.tS + c0;
	res->noise_cov = D * S * D;
	Eigen::Matrix<double, 8, kNumParams> G = Eigen::Matrix<double, 8, kNumParams>::Zero();
	G.block<6, 6>(0, 0).setIdentity();
	G(6, 12) = -res->scale;
	G(7, 13) = 1;
	res->cov = G * P * G.transpose();
}

// Everything after the checks; fills res (ok or why).
void refine(const std::vector<he_pose> &hand, const std::vector<he_pose> &eye, const Estimate &init,
            const JointOptions &o, JointResult *res)
{
	Eigen::Vector3d c0;
	double sp;
	std::vector<Obs> base = normalise(eye, o.inliers, &c0, &sp);
	if (base.empty()) {
		res->why = "eye stream does not move";
		return;
	}
	Ctx c{&hand, &o, o.offset_init - o.offset_range, o.offset_init + o.offset_range};
	State s;
	s.d = o.offset_init;
	std::vector<Obs> obs = build_obs(c, base, s.d);
	res->angle_outliers = o.inliers.empty() ? angle_test(&obs) : 0;
	if ((int)obs.size() < kMinPoses) {
		res->why = "too few eye poses with hand poses around them";
		return;
	}
	if (!linear_start(obs, init, 1 / (o.scale_fixed * sp), o.estimate_scale, &s)) {
		res->why = "no consistent scale (linear start)";
		return;
	}
	Mat6 D = Mat6::Identity();
	D.bottomRightCorner<3, 3>() *= sp;
	Mat6 S = o.noise_given ? Mat6(D.inverse() * o.noise_cov * D.inverse())
	                       : robust_cov(residuals(obs, s));
	const std::vector<Obs> kept = obs;
	if (!robust_rounds(c, kept, &obs, &S, &s)) {
		res->why = "robust fit failed";
		return;
	}
	int rejected = o.inliers.empty() ? mahalanobis_reject(&obs, S, s) : 0;
	if (!final_rounds(c, S, &obs, &s)) {
		res->why = "final fit failed";
		return;
	}
	std::vector<int> active = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11};
	if (o.estimate_scale) {
		active.push_back(12);
	}
	if (o.estimate_offset) {
		active.push_back(13);
	}
	eiv_correct(obs, whitener(S), active, &s);
	s.d = std::min(std::max(s.d, c.lo_d), c.hi_d);
	Mat14 P;
	if (!covariance(obs, whitener(S), s, active, &P, &res->corr_inflation)) {
		res->why = "covariance not finite";
		return;
	}
	fill_result(s, P, S, D, sp, c0, res);
	res->used = (int)obs.size();
	res->outliers = res->angle_outliers + rejected;
	res->inlier_mask.assign(eye.size(), 0);
	for (const Obs &x : obs) {
		res->inlier_mask[x.idx] = 1;
	}
	res->ok = res->cov.allFinite() && res->X.t.allFinite() && std::isfinite(res->scale);
	if (!res->ok) {
		res->why = "result not finite";
	}
}

} // namespace

JointResult joint_refine(const std::vector<he_pose> &hand, const std::vector<he_pose> &eye,
                         const Estimate &init, const JointOptions &opt)
{
	auto t0 = std::chrono::steady_clock::now();
	JointResult res;
	try {
		bool opts_ok =
		    std::isfinite(opt.offset_init) && opt.offset_range >= 0 && opt.max_gap_s > 0 &&
		    opt.hand_smooth_s >= 0 && (opt.estimate_scale || opt.scale_fixed > 0) &&
		    (opt.inliers.empty() || opt.inliers.size() == eye.size()) &&
		    init.X.R.allFinite() && init.X.t.allFinite() && opt.noise_cov.allFinite();
		if (!opts_ok) {
			res.why = "invalid options or initial estimate";
		} else if (hand.size() < 3 || eye.size() < (size_t)kMinPoses) {
			res.why = "too few poses";
		} else if (valid_stream(hand, &res.why, "hand") &&
		           valid_stream(eye, &res.why, "eye")) {
			refine(hand, eye, init, opt, &res);
		}
	} catch (const std::exception &e) {
		res = JointResult();
		res.why = std::string("joint: ") + e.what();
	} catch (...) {
		res = JointResult();
		res.why = "joint: unknown exception";
	}
	res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
	return res;
}

std::vector<Eigen::Matrix<double, 6, 1>>
joint_residuals(const std::vector<he_pose> &hand, const std::vector<he_pose> &eye, const Rigid &X,
                double scale, double offset, const Eigen::Matrix3d &R_world_tracker,
                const Eigen::Vector3d &t_world, const JointOptions &opt)
{
	std::vector<Vec6> out;
	for (const he_pose &p : eye) {
		jointp::HandLocal h;
		Vec6 r = Vec6::Constant(NAN);
		if (jointp::hand_local(hand, p.t + offset, opt.hand_smooth_s, opt.max_gap_s, &h)) {
			Rigid H = jointp::hand_eval(h, 0), E = jointp::pose_to_rigid(p);
			r.head<3>() =
			    jointp::so3_log(E.R.transpose() * R_world_tracker * H.R * X.R);
			Eigen::Vector3d tp = R_world_tracker * (H.R * X.t + H.t) / scale + t_world;
			r.tail<3>() = E.R.transpose() * (tp - E.t);
		}
		out.push_back(r);
	}
	return out;
}

} // namespace he

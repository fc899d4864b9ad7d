// handba.cc: tracker-aided bundle adjustment of a hand-eye result (see
// sfm.hh, hand_bundle).
//
// The reconstruction's cameras are replaced by the tracker's: frame i is seen
// from T_tracker_camera(i) = H_i Exp(e_i) X, H_i the hand pose at the frame's
// time, e_i that pose's error (a prior from the tracker's noise), X the
// calibration. The image observations then constrain X directly: one R_X
// for every frame, instead of one orientation per frame that trades against
// its position (the bas-relief ambiguity of a narrow-depth scene, which is
// what limits a pivoting endoscope's SfM orientations). The scene points
// become metric, in the tracker frame.
#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <Eigen/Geometry>
#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/SVD>
#include <Eigen/SparseCore>
#include <climits>
#include <map>
#include <thread>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>

#include "sfm/sfm.hh"

namespace he
{
namespace sfm
{

namespace
{

const double RAYLEIGH_MEDIAN = 1.1774100225154747; // median of a 2-D unit Gaussian's norm
const double HUBER_WHITENED = 3.0348;              // sqrt(chi2_2dof_99): Huber knee, in sigmas
const double OUTLIER_WHITENED = 3.0348;            // the same bound drops observations
const double SIGMA_MIN_PX = 0.05;                  // floor of the observation noise estimate
const int MIN_VIEWS = 3;                           // a point needs this many tied views
const int MIN_FRAMES = 10;                         // tied frames needed at all
const int MAX_ITERATIONS = 50;                     // the first round, from the solve's X
const int REFINE_ITERATIONS = 15;                  // later rounds start converged
const double FUNCTION_TOL = 1e-7;
const double OFFSET_PRIOR_S = 0.01; // weak prior of the common offset correction
const int TIME_BLOCKS_MIN = 4;      // the block covariance has blocks - 1 degrees of freedom
const int TIME_BLOCKS_MAX = 12;
const int JACKKNIFE_ITERATIONS =
    10; // each re-solve starts converged (6 left it short: test_handba)

// Reprojection of point P (tracker frame) in frame i's camera, whitened by
// the observation noise. Known intrinsics: normalised observations scaled
// to pixels by fx, fy; estimated: pixels from the centre with [f, k1, k2].
struct TiedResidual {
	TiedResidual(const Eigen::Matrix3d &RH, const Eigen::Vector3d &pH, const Twist &xi,
	             const BAObs &o, double row, const Intrinsics &in, double sigma_px)
	    : pH(pH), xi(xi), row(row), known(in.known), fx(in.known ? in.cam.fx : 1),
	      fy(in.known ? in.cam.fy : 1), inv_sigma(1 / sigma_px)
	{
		Eigen::Matrix3d RHt = RH.transpose();
		for (int r = 0; r < 3; r++) {
			for (int c = 0; c < 3; c++) {
				RHt_[3 * r + c] = RHt(r, c);
			}
		}
		obs[0] = known ? o.n[0] : o.px[0];
		obs[1] = known ? o.n[1] : o.px[1];
	}

	// p_cam = R_X^T (R_e^T (R_H^T (P - p_H) - t_e) - t_X), with the hand
	// pose's error e = e_pose + (tau_frame + dd[0] + dd[1] row) xi (its own
	// error, the frame's time error, the common offset correction, and the
	// rolling shutter's time of the observation's row, readout dd[1] times
	// row = (y - cy) / height, along the hand's body velocity xi, to first
	// order: the camera moves with the hand while the rows are read)
	template <typename T>
	bool camera_point(const T *xaa, const T *xt, const T *ep, const T *dd, const T *P,
	                  T *pc) const
	{
		T e[6];
		for (int j = 0; j < 6; j++) {
			e[j] = ep[j] + (ep[6] + dd[0] + dd[1] * T(row)) * T(xi[j]);
		}
		T d[3] = {P[0] - T(pH[0]), P[1] - T(pH[1]), P[2] - T(pH[2])};
		T d1[3];
		for (int r = 0; r < 3; r++) {
			d1[r] = T(RHt_[3 * r]) * d[0] + T(RHt_[3 * r + 1]) * d[1] +
			        T(RHt_[3 * r + 2]) * d[2] - e[3 + r];
		}
		T me[3] = {-e[0], -e[1], -e[2]};
		T d2[3];
		ceres::AngleAxisRotatePoint(me, d1, d2);
		d2[0] -= xt[0];
		d2[1] -= xt[1];
		d2[2] -= xt[2];
		T mx[3] = {-xaa[0], -xaa[1], -xaa[2]};
		ceres::AngleAxisRotatePoint(mx, d2, pc);
		return true;
	}

	// pp: a shift of the principal point (pixels) from the one the
	// observations were centred on; held at 0, its Jacobian gives the
	// sensitivity of X to the principal point (see cluster_covariance)
	template <typename T>
	bool operator()(const T *xaa, const T *xt, const T *e, const T *dd, const T *P, const T *k,
	                const T *pp, T *res) const
	{
		T pc[3];
		camera_point(xaa, xt, e, dd, P, pc);
		T x = pc[0] / pc[2], y = pc[1] / pc[2];
		if (known) {
			res[0] = T(fx * inv_sigma) * (x - T(obs[0])) + T(inv_sigma) * pp[0];
			res[1] = T(fy * inv_sigma) * (y - T(obs[1])) + T(inv_sigma) * pp[1];
			return true;
		}
		T r2 = x * x + y * y;
		T s = k[0] * (T(1) + k[1] * r2 + k[2] * r2 * r2);
		res[0] = T(inv_sigma) * (s * x - T(obs[0]) + pp[0]);
		res[1] = T(inv_sigma) * (s * y - T(obs[1]) + pp[1]);
		return true;
	}

	Eigen::Vector3d pH;
	Twist xi;
	double row; // (y - cy) / height of the observation
	double RHt_[9];
	bool known;
	double fx, fy, inv_sigma;
	double obs[2];
};

// The prior of one frame's errors: hand rotation, position, frame time; whitened.
struct HandPrior {
	HandPrior(double sr, double sp, double st) : ir(1 / sr), ip(1 / sp), it(1 / st)
	{
	}
	template <typename T> bool operator()(const T *e, T *res) const
	{
		for (int i = 0; i < 3; i++) {
			res[i] = T(ir) * e[i];
			res[3 + i] = T(ip) * e[3 + i];
		}
		res[6] = T(it) * e[6];
		return true;
	}
	double ir, ip, it;
};

// Weak priors holding the common offset correction and the readout where
// the motion does not: dd = [offset correction, readout].
struct OffsetPrior {
	explicit OffsetPrior(double readout_sigma_s) : iro(1 / readout_sigma_s)
	{
	}
	template <typename T> bool operator()(const T *dd, T *res) const
	{
		res[0] = dd[0] / T(OFFSET_PRIOR_S);
		res[1] = dd[1] * T(iro);
		return true;
	}
	double iro;
};

Eigen::Matrix3d project_so3(const Eigen::Matrix3d &M)
{
	Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
	Eigen::Matrix3d U = svd.matrixU(), V = svd.matrixV();
	if ((U * V.transpose()).determinant() < 0) {
		U.col(2) *= -1;
	}
	return U * V.transpose();
}

// The readout's prior standard deviation; a held readout is a tight prior
// (the parameter block stays the same size either way).
double readout_sigma(const HandBAOptions &opt)
{
	const double HELD_S =
	    1e-5; // 10 us: nothing at any motion, and a weight the covariance can factor
	return opt.readout_sigma_s > 0 ? opt.readout_sigma_s : HELD_S;
}

// One tied observation: which frame, point and track observation.
struct Tied {
	BAObs o;
	double row = 0; // (y - cy) / height: the rolling shutter's time of the row
	int track = 0;
	bool in = true; // not (yet) an outlier
};

// T_world_camera (SfM) of a reconstruction camera: R, centre.
void world_camera(const Cam &c, Eigen::Matrix3d &R, Eigen::Vector3d &ctr)
{
	R = cam_R(c).transpose();
	ctr = cam_center(c);
}

// Similarity tracker <- SfM world from the tied frames: rotation from the
// orientations (chordal mean), translation from the centres at scale s.
void similarity(const Recon &r, const std::vector<char> &tied,
                const std::vector<Eigen::Isometry3d> &C, double s, Eigen::Matrix3d &ret_R,
                Eigen::Vector3d &ret_t)
{
	Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
	for (size_t i = 0; i < tied.size(); i++) {
		if (tied[i]) {
			Eigen::Matrix3d RE;
			Eigen::Vector3d cE;
			world_camera(r.cams[i], RE, cE);
			M += C[i].linear() * RE.transpose();
		}
	}
	ret_R = project_so3(M);
	Eigen::Vector3d sum = Eigen::Vector3d::Zero();
	int n = 0;
	for (size_t i = 0; i < tied.size(); i++) {
		if (tied[i]) {
			Eigen::Matrix3d RE;
			Eigen::Vector3d cE;
			world_camera(r.cams[i], RE, cE);
			sum += C[i].translation() - s * ret_R * cE;
			n++;
		}
	}
	ret_t = sum / std::max(n, 1);
}

// Noise of the whitened residuals from their median norm (robust), pixels.
double robust_sigma(std::vector<double> e)
{
	if (e.empty()) {
		return SIGMA_MIN_PX;
	}
	std::nth_element(e.begin(), e.begin() + e.size() / 2, e.end());
	return std::max(SIGMA_MIN_PX, e[e.size() / 2] / RAYLEIGH_MEDIAN);
}

// The rigid motion of a pose error [angle-axis; translation].
Eigen::Isometry3d pose_of_error(const Twist &e)
{
	Eigen::Isometry3d E = Eigen::Isometry3d::Identity();
	Eigen::Vector3d w = e.head<3>();
	double a = w.norm();
	if (a > 0) {
		E.linear() = Eigen::AngleAxisd(a, w / a).toRotationMatrix();
	}
	E.translation() = e.tail<3>();
	return E;
}

Eigen::Quaterniond quat_of(const he_pose &p)
{
	return Eigen::Quaterniond(p.q[0], p.q[1], p.q[2], p.q[3]).normalized();
}

// Upper 99 % quantile of chi-square with dof degrees (Wilson-Hilferty).
double chi2_99(double dof)
{
	const double Z99 = 2.3263478740408408;
	double a = 2 / (9 * dof);
	double c = 1 - a + Z99 * std::sqrt(a);
	return dof * c * c * c;
}

// Drops every observation of a track whose whitened residuals together
// exceed the 99 % chi-square bound of its degrees of freedom (2 per
// observation, 3 taken by the point): a feature that slid on the surface
// (a highlight, an occluding edge) rather than single bad observations.
template <class F> void drop_inconsistent_tracks(std::vector<Tied> &obs, size_t n_tracks, F white)
{
	std::vector<double> ss(n_tracks, 0);
	std::vector<int> n(n_tracks, 0);
	for (const Tied &o : obs) {
		if (o.in) {
			double x = white(o);
			ss[o.track] += x * x;
			n[o.track]++;
		}
	}
	for (Tied &o : obs) {
		int dof = 2 * n[o.track] - 3;
		if (o.in && dof > 0 && ss[o.track] > chi2_99(dof)) {
			o.in = false;
		}
	}
}

// Residual blocks of a problem with the cluster (a track, or one prior)
// each belongs to and its residual count.
struct Clusters {
	std::vector<ceres::ResidualBlockId> ids;
	std::vector<int> of;  // track (observations) or a unique negative id (priors)
	std::vector<int> of2; // frame (observations) or the same unique id
	std::vector<int> of3; // time block of the frame (observations and the frame's prior)
	std::vector<int> rows;
};

// The first 6 columns of H^-1 (H = J^T J, its last n_points 3x3 diagonal
// blocks the scene points): the points are eliminated (Schur complement on
// the camera, X and offset parameters, a few hundred), as bundle adjusters
// do, instead of factoring all of H. False if H cannot be inverted.
bool x_columns_of_inverse(const Eigen::SparseMatrix<double> &H, size_t n_points,
                          Eigen::MatrixXd &ret_Z)
{
	const double DAMPING = 1e-9; // relative to the mean diagonal: keeps weak points invertible
	int n = (int)H.cols(), na = n - 3 * (int)n_points;
	if (na < 6) {
		return false;
	}
	double damp = DAMPING * H.diagonal().mean();
	Eigen::MatrixXd S = Eigen::MatrixXd::Zero(na, na);
	std::vector<Eigen::Matrix3d> Cinv(n_points);
	std::vector<std::vector<std::pair<int, Eigen::RowVector3d>>> Bj(n_points);
	for (int c = 0; c < n; c++) {
		for (Eigen::SparseMatrix<double>::InnerIterator it(H, c); it; ++it) {
			int r = (int)it.row();
			if (c < na && r < na) {
				S(r, c) += it.value();
			} else if (c >= na && r < na) { // B: rows of A's parameters, point columns
				int j = (c - na) / 3;
				if (Bj[j].empty() || Bj[j].back().first != r) {
					Bj[j].push_back({r, Eigen::RowVector3d::Zero()});
				}
				Bj[j].back().second[(c - na) % 3] = it.value();
			} else if (c >= na && r >= na && (r - na) / 3 == (c - na) / 3) {
				Cinv[(c - na) / 3]((r - na) % 3, (c - na) % 3) = it.value();
			}
		}
	}
	for (size_t j = 0; j < n_points; j++) {
		Eigen::Matrix3d C = Cinv[j] + damp * Eigen::Matrix3d::Identity();
		Cinv[j] = C.inverse();
		if (!Cinv[j].allFinite()) {
			return false;
		}
		for (const auto &a : Bj[j]) {
			Eigen::RowVector3d ac = a.second * Cinv[j];
			for (const auto &b : Bj[j]) {
				S(a.first, b.first) -= ac.dot(b.second);
			}
		}
	}
	S.diagonal().array() += damp;
	Eigen::LDLT<Eigen::MatrixXd> ldlt(S);
	if (ldlt.info() != Eigen::Success) {
		return false;
	}
	Eigen::MatrixXd E = Eigen::MatrixXd::Zero(na, 6);
	E.topLeftCorner<6, 6>().setIdentity();
	Eigen::MatrixXd ZA = ldlt.solve(E);
	ret_Z = Eigen::MatrixXd::Zero(n, 6);
	ret_Z.topRows(na) = ZA;
	for (size_t j = 0; j < n_points; j++) { // z_C = -C^-1 B^T z_A
		Eigen::Matrix<double, 3, 6> bt = Eigen::Matrix<double, 3, 6>::Zero();
		for (const auto &a : Bj[j]) {
			bt += a.second.transpose() * ZA.row(a.first);
		}
		ret_Z.middleRows(na + 3 * j, 3) = -Cinv[j] * bt;
	}
	return ret_Z.allFinite();
}

typedef Eigen::Matrix<double, 6, 6> M6;
typedef Eigen::Matrix<double, 6, 1> V6;

// Sum of g g^T over the clusters of a map, times G/(G-1) for G clusters (the
// small-sample factor of the cluster-robust covariance, Cameron, Gelbach &
// Miller 2011: the scores sum to zero at the optimum, which takes one of G
// degrees of freedom).
template <class K> M6 cluster_sum(const std::map<K, V6> &g, bool small_sample)
{
	M6 s = M6::Zero();
	for (const auto &kv : g) {
		s += kv.second * kv.second.transpose();
	}
	double G = (double)g.size();
	return small_sample && G > 1 ? s * (G / (G - 1)) : s;
}

// Two-way clustered covariance (Cameron, Gelbach & Miller 2011): V_a + V_b -
// V_ab; the sum need not be positive semi-definite, then V_a alone.
M6 two_way(const M6 &a, const M6 &b, const M6 &ab)
{
	M6 v = a + b - ab;
	Eigen::SelfAdjointEigenSolver<M6> es(v);
	return es.eigenvalues().minCoeff() < 0 ? a : v;
}

// Covariances of X (the first 6 parameters of blocks: angle-axis and
// translation) from the adjustment; see cluster_covariance.
struct CovParts {
	M6 track_frame = M6::Zero(); // clustered two-way by track and by frame
	M6 track_block = M6::Zero(); // by track and by time block of frames
	Eigen::Matrix<double, 6, 2> d_pp = Eigen::Matrix<double, 6, 2>::Zero(); // dX / d(cx, cy)
	int n_blocks = 0;
};

// Cluster-robust (sandwich) covariance of the first 6 parameters of blocks
// (X's angle-axis and translation): H^-1 (sum_c g_c g_c^T) H^-1 with H = J^T J
// and g_c = J_c^T r_c summed over the residuals of cluster c. Observations of
// one track share its KLT drift, and observations of one frame share what
// the frame got wrong (its exposure, the glare of that instant), so neither
// are independent; clustering two-way by track and by frame is track_frame.
// What the SfM shares across tracks and neighbouring frames (overlapping
// KLT windows, pyramid levels, the glare moving over several frames) is in
// neither: track_block clusters by track and by time block of frames
// instead, which takes in any correlation within a block (docs/sigma.md);
// it is the linearised delete-a-block jackknife of X. d_pp is the
// sensitivity of X to a shift of the principal point (pp, a constant
// parameter block of the observations): -B^T J_pp. False if H cannot be
// factored.
bool cluster_covariance(ceres::Problem &prob, const std::vector<double *> &blocks, size_t n_points,
                        const Clusters &cl, double *pp, CovParts &ret)
{
	ceres::Problem::EvaluateOptions eo;
	eo.parameter_blocks = blocks;
	eo.residual_blocks = cl.ids;
	double cost = 0;
	std::vector<double> res;
	ceres::CRSMatrix jc;
	if (!prob.Evaluate(eo, &cost, &res, nullptr, &jc)) {
		return false;
	}
	typedef Eigen::SparseMatrix<double, Eigen::RowMajor> SpR;
	std::vector<Eigen::Triplet<double>> tr;
	tr.reserve(jc.values.size());
	for (int r = 0; r < jc.num_rows; r++) {
		for (int q = jc.rows[r]; q < jc.rows[r + 1]; q++) {
			tr.emplace_back(r, jc.cols[q], jc.values[q]);
		}
	}
	SpR J(jc.num_rows, jc.num_cols);
	J.setFromTriplets(tr.begin(), tr.end());
	Eigen::SparseMatrix<double> Jc(J);
	Eigen::SparseMatrix<double> H = Jc.transpose() * Jc;
	Eigen::MatrixXd Z;
	if (!x_columns_of_inverse(H, n_points, Z)) {
		return false;
	}
	Eigen::MatrixXd B = J * Z; // rows: d X / d residual
	std::map<int, V6> g_track, g_frame, g_block;
	std::map<std::pair<int, int>, V6> g_track_block;
	M6 single = M6::Zero();
	size_t row = 0;
	for (size_t b = 0; b < cl.ids.size(); b++) {
		V6 u = V6::Zero();
		for (int k = 0; k < cl.rows[b]; k++, row++) {
			u += B.row(row).transpose() * res[row];
		}
		g_track.try_emplace(cl.of[b], V6::Zero()).first->second += u;
		g_frame.try_emplace(cl.of2[b], V6::Zero()).first->second += u;
		g_block.try_emplace(cl.of3[b], V6::Zero()).first->second += u;
		g_track_block.try_emplace({cl.of[b], cl.of3[b]}, V6::Zero()).first->second += u;
		single += u * u.transpose();
	}
	M6 v_track = cluster_sum(g_track, false);
	ret.track_frame = two_way(v_track, cluster_sum(g_frame, false), single);
	// the blocks are few: their small-sample factor matters (G/(G-1)); the
	// other terms have hundreds of clusters
	ret.track_block =
	    two_way(v_track, cluster_sum(g_block, true), cluster_sum(g_track_block, false));
	ret.n_blocks = 0;
	for (const auto &kv : g_block) {
		ret.n_blocks += kv.first >= 0;
	}
	// the principal point's Jacobian (the loss function's weights applied as
	// in J)
	ret.d_pp.setZero();
	if (pp) {
		prob.SetParameterBlockVariable(pp);
		ceres::Problem::EvaluateOptions ep;
		ep.parameter_blocks = {pp};
		ep.residual_blocks = cl.ids;
		ceres::CRSMatrix jp;
		bool ok = prob.Evaluate(ep, &cost, nullptr, nullptr, &jp);
		prob.SetParameterBlockConstant(pp);
		if (!ok || jp.num_rows != (int)B.rows()) {
			return false;
		}
		for (int r = 0; r < jp.num_rows; r++) {
			for (int q = jp.rows[r]; q < jp.rows[r + 1]; q++) {
				ret.d_pp.col(jp.cols[q]) -= B.row(r).transpose() * jp.values[q];
			}
		}
	}
	return ret.track_frame.allFinite() && ret.track_block.allFinite() && ret.d_pp.allFinite();
}

// Time block of every frame (-1: not tied): the tied frames in time order cut
// into n contiguous blocks of (nearly) equal counts.
std::vector<int> time_blocks(const std::vector<char> &tied, int n)
{
	std::vector<int> b(tied.size(), -1);
	int n_tied = 0;
	for (char c : tied) {
		n_tied += c != 0;
	}
	n = std::max(1, std::min(n, n_tied));
	for (size_t i = 0, u = 0; i < tied.size(); i++) {
		if (tied[i]) {
			b[i] = (int)(u * n / n_tied);
			u++;
		}
	}
	return b;
}

// How many time blocks (docs/sigma.md): as many as the tied span holds blocks
// of the median track's life (so that most tracks, and what the SfM shares
// across neighbouring frames, stay within one or two blocks), clamped to
// [TIME_BLOCKS_MIN, TIME_BLOCKS_MAX]; a fixed count if opt_n > 0.
int time_block_count(const std::vector<char> &tied, const TrackSet &ts, const Recon &r, int opt_n)
{
	if (opt_n > 0) {
		return opt_n;
	}
	int lo = INT_MAX, hi = -1;
	for (size_t i = 0; i < tied.size(); i++) {
		if (tied[i]) {
			lo = std::min(lo, (int)i);
			hi = std::max(hi, (int)i);
		}
	}
	std::vector<int> life;
	for (size_t t = 0; t < ts.tracks.size() && t < r.track_point.size(); t++) {
		if (r.track_point[t] >= 0 && ts.tracks[t].last() >= lo &&
		    ts.tracks[t].first <= hi) {
			life.push_back((int)ts.tracks[t].px.size());
		}
	}
	if (life.empty() || hi < lo) {
		return TIME_BLOCKS_MIN;
	}
	std::nth_element(life.begin(), life.begin() + life.size() / 2, life.end());
	int L = std::max(1, life[life.size() / 2]);
	return std::clamp((hi - lo + 1) / L, TIME_BLOCKS_MIN, TIME_BLOCKS_MAX);
}

// The covariance published (docs/sigma.md): the block-clustered one holds the
// frame-clustered one in expectation, but with few blocks it is the noisier;
// where it comes out below, that is its sampling noise, so the frame one is
// the floor: frames + the positive part of (blocks - frames).
M6 honest_covariance(const M6 &frames, const M6 &blocks)
{
	Eigen::SelfAdjointEigenSolver<M6> es(blocks - frames);
	M6 extra = es.eigenvectors() * es.eigenvalues().cwiseMax(0).asDiagonal() *
	           es.eigenvectors().transpose();
	return frames + extra;
}

// Delete-a-block jackknife of X (docs/sigma.md): the final adjustment solved
// again without the observations and priors of each time block's frames (a
// point keeps only its views elsewhere, and only if MIN_VIEWS remain), from
// the converged values; the spread of the K estimates, times (K - 1) / K.
// Unlike the block-clustered sandwich it lets the shared points follow the
// block left out, which is where an error common to a block's tracks goes.
// In the parameters of the adjustment (angle-axis, translation). ret_n: the
// re-solves that converged (the covariance is zero below 3).
M6 block_jackknife(const std::vector<Tied> &obs, const std::vector<int> &views,
                   const std::vector<Eigen::Isometry3d> &hand, const std::vector<Twist> &twist,
                   const Intrinsics &in, double sigma_px, const HandBAOptions &opt,
                   const std::vector<int> &block, int K, const double *xaa, const double *xt,
                   const std::vector<std::array<double, 7>> &e, const double *dd,
                   const std::vector<Eigen::Vector3d> &P, const double *k, bool k_free, int &ret_n)
{
	// the K re-solves, on opt.threads threads (one Ceres thread each)
	std::vector<V6> one(K, V6::Zero());
	std::vector<char> done(K, 0);
	auto solve_without = [&](int b) {
		double xa[3] = {xaa[0], xaa[1], xaa[2]}, xtt[3] = {xt[0], xt[1], xt[2]};
		double d1[2] = {dd[0], dd[1]}, kk[3] = {k[0], k[1], k[2]}, pp[2] = {0, 0};
		std::vector<std::array<double, 7>> ee = e;
		std::vector<Eigen::Vector3d> PP = P;
		std::vector<int> v2(P.size(), 0);
		for (const Tied &o : obs) {
			v2[o.o.point] +=
			    o.in && views[o.o.point] >= MIN_VIEWS && block[o.o.cam] != b;
		}
		ceres::Problem prob;
		std::vector<char> cam_in(e.size(), 0);
		for (const Tied &o : obs) {
			if (!o.in || views[o.o.point] < MIN_VIEWS || block[o.o.cam] == b ||
			    v2[o.o.point] < MIN_VIEWS) {
				continue;
			}
			prob.AddResidualBlock(
			    new ceres::AutoDiffCostFunction<TiedResidual, 2, 3, 3, 7, 2, 3, 3, 2>(
			        new TiedResidual(hand[o.o.cam].linear(),
			                         hand[o.o.cam].translation(), twist[o.o.cam], o.o,
			                         o.row, in, sigma_px)),
			    new ceres::HuberLoss(HUBER_WHITENED), xa, xtt, ee[o.o.cam].data(), d1,
			    PP[o.o.point].data(), kk, pp);
			cam_in[o.o.cam] = 1;
		}
		int n_cams = 0;
		for (size_t i = 0; i < e.size(); i++) {
			if (cam_in[i]) {
				prob.AddResidualBlock(
				    new ceres::AutoDiffCostFunction<HandPrior, 7, 7>(
				        new HandPrior(opt.hand_sigma_rot_rad, opt.hand_sigma_pos_m,
				                      opt.frame_sigma_s)),
				    nullptr, ee[i].data());
				n_cams++;
			}
		}
		if (n_cams < MIN_FRAMES) {
			return;
		}
		prob.AddResidualBlock(new ceres::AutoDiffCostFunction<OffsetPrior, 2, 2>(
		                          new OffsetPrior(readout_sigma(opt))),
		                      nullptr, d1);
		if (!k_free) {
			prob.SetParameterBlockConstant(kk);
		}
		prob.SetParameterBlockConstant(pp);
		ceres::Solver::Options so;
		so.linear_solver_type = ceres::SPARSE_SCHUR;
		so.max_num_iterations = JACKKNIFE_ITERATIONS;
		so.num_threads = 1;
		so.function_tolerance = FUNCTION_TOL;
		ceres::Solver::Summary sum;
		ceres::Solve(so, &prob, &sum);
		if (!sum.IsSolutionUsable()) {
			return;
		}
		V6 v;
		v << xa[0] - xaa[0], xa[1] - xaa[1], xa[2] - xaa[2], xtt[0] - xt[0], xtt[1] - xt[1],
		    xtt[2] - xt[2];
		one[b] = v;
		done[b] = 1;
	};
	int nt = std::max(1, std::min(opt.threads, K));
	std::vector<std::thread> pool;
	for (int t = 0; t < nt; t++) {
		pool.emplace_back([&, t]() {
			for (int b = t; b < K; b += nt) {
				solve_without(b);
			}
		});
	}
	for (std::thread &th : pool) {
		th.join();
	}
	std::vector<V6> est;
	for (int b = 0; b < K; b++) {
		if (done[b]) {
			est.push_back(one[b]);
		}
	}
	ret_n = (int)est.size();
	M6 c = M6::Zero();
	if (est.size() < 3) {
		return c;
	}
	V6 m = V6::Zero();
	for (const V6 &v : est) {
		m += v;
	}
	m /= (double)est.size();
	for (const V6 &v : est) {
		c += (v - m) * (v - m).transpose();
	}
	double n = (double)est.size();
	return c * ((n - 1) / n);
}

} // namespace

void pose_stream_noise(const he_pose *p, size_t n, double max_gap_s, double &ret_rot_rad,
                       double &ret_pos_m)
{
	const double CHI2_3DOF_MEDIAN = 2.3659738843753377; // median of chi-square, 3 dof
	const double MAX_UNEVEN = 0.25;                     // spacing ratio of a usable triple
	const size_t MIN_TRIPLES = 8;
	std::vector<double> rr, rp;
	for (size_t i = 1; i + 1 < n; i++) {
		double d0 = p[i].t - p[i - 1].t, d1 = p[i + 1].t - p[i].t;
		if (!(d0 > 0 && d1 > 0) || d0 > max_gap_s || d1 > max_gap_s ||
		    std::fabs(d0 - d1) > MAX_UNEVEN * std::max(d0, d1)) {
			continue;
		}
		double w = d0 / (d0 + d1); // weight of the later neighbour
		double var_gain = 1 + w * w + (1 - w) * (1 - w);
		Eigen::Vector3d pa(p[i - 1].p), pb(p[i + 1].p), pi(p[i].p);
		rp.push_back((pi - ((1 - w) * pa + w * pb)).squaredNorm() / var_gain);
		Eigen::Quaterniond qi = quat_of(p[i]);
		Eigen::Quaterniond qm = quat_of(p[i - 1]).slerp(w, quat_of(p[i + 1]));
		Eigen::AngleAxisd d(qi.inverse() * qm);
		rr.push_back(d.angle() * d.angle() / var_gain);
	}
	ret_rot_rad = ret_pos_m = 0;
	if (rr.size() < MIN_TRIPLES) {
		return;
	}
	auto med = [](std::vector<double> &v) {
		std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
		return v[v.size() / 2];
	};
	ret_rot_rad = std::sqrt(med(rr) / CHI2_3DOF_MEDIAN);
	ret_pos_m = std::sqrt(med(rp) / CHI2_3DOF_MEDIAN);
}

double stamp_jitter(const std::vector<double> &t)
{
	const double MAD_TO_SIGMA = 1.4826;
	const double NEAR_TYPICAL = 0.5; // intervals within this fraction of the median
	const size_t MIN_INTERVALS = 8;
	std::vector<double> d;
	for (size_t i = 1; i < t.size(); i++) {
		d.push_back(t[i] - t[i - 1]);
	}
	if (d.size() < MIN_INTERVALS) {
		return 0;
	}
	auto med = [](std::vector<double> v) {
		std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
		return v[v.size() / 2];
	};
	double m = med(d);
	std::vector<double> dev;
	for (double x : d) {
		if (std::fabs(x - m) <= NEAR_TYPICAL * m) {
			dev.push_back(std::fabs(x - m));
		}
	}
	if (dev.size() < MIN_INTERVALS) {
		return 0;
	}
	return MAD_TO_SIGMA * med(dev) / std::sqrt(2.0);
}

HandBAResult hand_bundle(const TrackSet &ts, const Recon &r, const std::vector<char> &has_hand,
                         const std::vector<Eigen::Isometry3d> &hand,
                         const std::vector<Twist> &twist, const Eigen::Isometry3d &X0,
                         double scale0, const HandBAOptions &opt)
{
	HandBAResult out;
	size_t nf = r.cams.size();
	std::vector<char> tied(nf, 0);
	int n_tied = 0, n_usable = 0;
	for (size_t i = 0; i < nf; i++) {
		n_usable += i < r.registered.size() && r.registered[i] && i < has_hand.size() &&
		            has_hand[i];
	}
	// neighbouring frames see nearly the same thing: an even subset of at
	// most max_frames keeps the cost bounded (every frame if fewer)
	double stride = std::max(1.0, (double)n_usable / std::max(opt.max_frames, MIN_FRAMES));
	double next = 0;
	for (size_t i = 0, u = 0; i < nf; i++) {
		if (i < r.registered.size() && r.registered[i] && i < has_hand.size() &&
		    has_hand[i]) {
			if (u + 1e-9 >= next) {
				tied[i] = 1;
				n_tied++;
				next += stride;
			}
			u++;
		}
	}
	if (n_tied < MIN_FRAMES) {
		out.why = "too few registered frames with a hand pose";
		return out;
	}
	// the time blocks of the tied frames (docs/sigma.md)
	std::vector<int> block = time_blocks(tied, time_block_count(tied, ts, r, opt.time_blocks));
	// cameras predicted by the tracker and X0; SfM world -> tracker
	std::vector<Eigen::Isometry3d> C(nf, Eigen::Isometry3d::Identity());
	for (size_t i = 0; i < nf; i++) {
		if (tied[i]) {
			C[i] = hand[i] * X0;
		}
	}
	Eigen::Matrix3d RG;
	Eigen::Vector3d tG;
	similarity(r, tied, C, scale0, RG, tG);

	// observations of reconstructed points in tied frames; metric points
	Intrinsics in = r.intr;
	double cx = in.known ? in.cam.cx : in.cx, cy = in.known ? in.cam.cy : in.cy;
	std::vector<Eigen::Vector3d> P(r.points.size());
	for (size_t k = 0; k < r.points.size(); k++) {
		P[k] = scale0 * RG * r.points[k] + tG;
	}
	std::vector<Tied> obs;
	std::vector<int> views(r.points.size(), 0);
	for (size_t tr = 0; tr < ts.tracks.size() && tr < r.track_point.size(); tr++) {
		int pt = r.track_point[tr];
		if (pt < 0) {
			continue;
		}
		const Track &t = ts.tracks[tr];
		std::vector<cv::Point2d> nrm;
		in.normalize(t.px, nrm);
		for (int f = t.first; f <= t.last(); f++) {
			if (f >= (int)nf || !tied[f]) {
				continue;
			}
			Tied o;
			o.track = (int)tr;
			o.o.cam = f;
			o.o.point = pt;
			o.o.n[0] = nrm[f - t.first].x;
			o.o.n[1] = nrm[f - t.first].y;
			o.o.px[0] = t.px[f - t.first].x - cx;
			o.o.px[1] = t.px[f - t.first].y - cy;
			o.row = ts.height > 0 ? o.o.px[1] / ts.height : 0;
			obs.push_back(o);
			views[pt]++;
		}
	}

	double xaa[3], xt[3];
	Eigen::AngleAxisd ax(X0.linear());
	Eigen::Vector3d v = ax.angle() * ax.axis();
	for (int i = 0; i < 3; i++) {
		xaa[i] = v[i];
		xt[i] = X0.translation()[i];
	}
	std::vector<std::array<double, 7>> e(nf, std::array<double, 7>{0, 0, 0, 0, 0, 0, 0});
	double dd[2] = {0, 0}; // offset correction, readout
	double k[3] = {in.f, in.k1, in.k2};
	double pp[2] = {0, 0}; // principal point shift: constant, for its sensitivity

	// the observation noise: from the residuals at the start
	auto residual_px = [&](const Tied &o, double sigma) -> double {
		TiedResidual f(hand[o.o.cam].linear(), hand[o.o.cam].translation(), twist[o.o.cam],
		               o.o, o.row, in, sigma);
		double res[2], pc[3];
		f.camera_point(xaa, xt, e[o.o.cam].data(), dd, P[o.o.point].data(), pc);
		if (!(pc[2] > 0)) {
			return INFINITY;
		}
		f(xaa, xt, e[o.o.cam].data(), dd, P[o.o.point].data(), k, pp, res);
		return sigma * std::hypot(res[0], res[1]);
	};
	std::vector<double> err;
	double sigma_px = 0;
	const int ROUNDS = 3; // solve, drop outliers of the noise found, solve again
	ceres::Solver::Summary sum;
	for (int round = 0; round < ROUNDS; round++) {
		err.clear();
		for (const Tied &o : obs) {
			if (o.in) {
				double x = residual_px(o, 1);
				if (std::isfinite(x)) {
					err.push_back(x);
				}
			}
		}
		sigma_px = robust_sigma(err);
		for (Tied &o : obs) {
			o.in = o.in && residual_px(o, 1) <=
			                   OUTLIER_WHITENED * sigma_px * (round == 0 ? 3.0 : 1.0);
		}
		if (round > 0) {
			drop_inconsistent_tracks(obs, ts.tracks.size(), [&](const Tied &o) {
				return residual_px(o, sigma_px);
			});
		}
		std::fill(views.begin(), views.end(), 0);
		for (const Tied &o : obs) {
			views[o.o.point] += o.in;
		}
		ceres::Problem prob;
		std::vector<char> cam_in(nf, 0);
		std::vector<char> pt_in(P.size(), 0);
		int n_res = 0;
		Clusters cl;
		for (const Tied &o : obs) {
			if (!o.in || views[o.o.point] < MIN_VIEWS) {
				continue;
			}
			auto *cost =
			    new ceres::AutoDiffCostFunction<TiedResidual, 2, 3, 3, 7, 2, 3, 3, 2>(
			        new TiedResidual(hand[o.o.cam].linear(),
			                         hand[o.o.cam].translation(), twist[o.o.cam], o.o,
			                         o.row, in, sigma_px));
			cl.ids.push_back(prob.AddResidualBlock(
			    cost, new ceres::HuberLoss(HUBER_WHITENED), xaa, xt, e[o.o.cam].data(),
			    dd, P[o.o.point].data(), k, pp));
			cl.of.push_back(o.track);
			cl.of2.push_back(o.o.cam);
			cl.of3.push_back(block[o.o.cam]);
			cl.rows.push_back(2);
			cam_in[o.o.cam] = 1;
			pt_in[o.o.point] = 1;
			n_res++;
		}
		int n_cams = 0;
		for (size_t i = 0; i < nf; i++) {
			if (cam_in[i]) {
				cl.ids.push_back(prob.AddResidualBlock(
				    new ceres::AutoDiffCostFunction<HandPrior, 7, 7>(
				        new HandPrior(opt.hand_sigma_rot_rad, opt.hand_sigma_pos_m,
				                      opt.frame_sigma_s)),
				    nullptr, e[i].data()));
				cl.of.push_back(-1 - (int)i);
				cl.of2.push_back(-1 - (int)i);
				cl.of3.push_back(block[i]);
				cl.rows.push_back(7);
				n_cams++;
			}
		}
		if (n_cams < MIN_FRAMES || n_res == 0) {
			out.why = "too few tied frames observe the reconstructed points";
			return out;
		}
		cl.ids.push_back(
		    prob.AddResidualBlock(new ceres::AutoDiffCostFunction<OffsetPrior, 2, 2>(
		                              new OffsetPrior(readout_sigma(opt))),
		                          nullptr, dd));
		cl.of.push_back(INT32_MIN);
		cl.of2.push_back(INT32_MIN);
		cl.of3.push_back(INT32_MIN);
		cl.rows.push_back(2);
		if (in.known || !opt.refine_intrinsics) {
			prob.SetParameterBlockConstant(k);
		}
		prob.SetParameterBlockConstant(pp);
		ceres::Solver::Options so;
		so.linear_solver_type = ceres::SPARSE_SCHUR;
		so.max_num_iterations = round == 0 ? MAX_ITERATIONS : REFINE_ITERATIONS;
		so.num_threads = opt.threads;
		so.function_tolerance = FUNCTION_TOL;
		ceres::Solve(so, &prob, &sum);
		if (getenv("HE_SFM_VERBOSE")) {
			fprintf(stderr,
			        "hand-ba round %d: sigma %.3f px, %d obs, %d cams, %d it, cost "
			        "%.1f -> %.1f\n",
			        round, sigma_px, n_res, n_cams, (int)sum.iterations.size(),
			        sum.initial_cost, sum.final_cost);
		}
		if (!sum.IsSolutionUsable()) {
			out.why = "bundle adjustment did not converge: " + sum.message;
			return out;
		}
		if (round + 1 < ROUNDS) {
			continue;
		}
		// covariance of X: cluster-robust (tracks are the clusters)
		std::vector<double *> blocks = {xaa, xt, dd};
		if (!in.known && opt.refine_intrinsics) {
			blocks.push_back(k);
		}
		for (size_t i = 0; i < nf; i++) {
			if (cam_in[i]) {
				blocks.push_back(e[i].data());
			}
		}
		size_t n_pts = 0;
		for (size_t j = 0; j < P.size(); j++) {
			if (pt_in[j]) {
				blocks.push_back(P[j].data());
				n_pts++;
			}
		}
		CovParts cp;
		if (!cluster_covariance(prob, blocks, n_pts, cl, pp, cp)) {
			out.why =
			    "the calibration is not determined by the observations (covariance)";
			return out;
		}
		out.cov_X_frames = cp.track_frame;
		int n_jack = 0;
		struct timespec j0, j1;
		clock_gettime(CLOCK_MONOTONIC, &j0);
		int K = 1 + *std::max_element(block.begin(), block.end());
		M6 jack =
		    block_jackknife(obs, views, hand, twist, in, sigma_px, opt, block, K, xaa, xt,
		                    e, dd, P, k, !in.known && opt.refine_intrinsics, n_jack);
		clock_gettime(CLOCK_MONOTONIC, &j1);
		double jack_ms = 1e3 * (j1.tv_sec - j0.tv_sec) + 1e-6 * (j1.tv_nsec - j0.tv_nsec);
		out.cov_X_sandwich_blocks = cp.track_block;
		out.cov_X_blocks = jack;
		out.time_blocks = n_jack;
		out.cov_X = honest_covariance(cp.track_frame, jack);
		if (getenv("HE_SFM_VERBOSE")) {
			fprintf(
			    stderr,
			    "hand-ba sigma: by track and frame %.4f deg %.3f mm; jackknife over %d "
			    "time blocks %.4f deg %.3f mm (%.0f ms); principal point %.3f deg %.3f "
			    "mm; block sandwich %.4f deg %.3f mm\n",
			    std::sqrt(cp.track_frame.topLeftCorner<3, 3>().trace()) * 180 / M_PI,
			    std::sqrt(cp.track_frame.bottomRightCorner<3, 3>().trace()) * 1e3,
			    n_jack, std::sqrt(jack.topLeftCorner<3, 3>().trace()) * 180 / M_PI,
			    std::sqrt(jack.bottomRightCorner<3, 3>().trace()) * 1e3, jack_ms,
			    opt.pp_sigma_px * cp.d_pp.topRows<3>().norm() * 180 / M_PI,
			    opt.pp_sigma_px * cp.d_pp.bottomRows<3>().norm() * 1e3,
			    std::sqrt(cp.track_block.topLeftCorner<3, 3>().trace()) * 180 / M_PI,
			    std::sqrt(cp.track_block.bottomRightCorner<3, 3>().trace()) * 1e3);
		}
		if (opt.pp_sigma_px > 0) {
			out.cov_X_pp =
			    cp.d_pp * (opt.pp_sigma_px * opt.pp_sigma_px) * cp.d_pp.transpose();
			out.cov_X += out.cov_X_pp;
		}
		out.observations = n_res;
		out.frames = n_cams;
	}

	// the result; the scale refitted from the SfM centres to the tied ones
	out.X = Eigen::Isometry3d::Identity();
	Eigen::Vector3d vx(xaa[0], xaa[1], xaa[2]);
	double ang = vx.norm();
	out.X.linear() = ang > 0 ? Eigen::AngleAxisd(ang, vx / ang).toRotationMatrix()
	                         : Eigen::Matrix3d::Identity();
	out.X.translation() = Eigen::Vector3d(xt[0], xt[1], xt[2]);
	// the covariance is of the angle-axis vector; near the identity that is
	// the rotation error vector, elsewhere mapped by the right Jacobian: the
	// rotation error of a perturbed aa is J_r(aa) d(aa)
	Eigen::Matrix3d Jr = Eigen::Matrix3d::Identity();
	if (ang > 1e-9) {
		Eigen::Vector3d a = vx / ang;
		Eigen::Matrix3d A;
		A << 0, -a[2], a[1], a[2], 0, -a[0], -a[1], a[0], 0;
		Jr = Eigen::Matrix3d::Identity() - (1 - std::cos(ang)) / ang * A +
		     (ang - std::sin(ang)) / ang * A * A;
	}
	Eigen::Matrix<double, 6, 6> J = Eigen::Matrix<double, 6, 6>::Identity();
	J.topLeftCorner<3, 3>() = Jr;
	out.cov_X = J * out.cov_X * J.transpose();
	out.cov_X_frames = J * out.cov_X_frames * J.transpose();
	out.cov_X_blocks = J * out.cov_X_blocks * J.transpose();
	out.cov_X_sandwich_blocks = J * out.cov_X_sandwich_blocks * J.transpose();
	out.cov_X_pp = J * out.cov_X_pp * J.transpose();

	std::vector<Eigen::Isometry3d> Cn(nf, Eigen::Isometry3d::Identity());
	Eigen::Vector3d mC = Eigen::Vector3d::Zero(), mE = Eigen::Vector3d::Zero();
	for (size_t i = 0; i < nf; i++) {
		if (tied[i]) {
			Twist et;
			for (int j = 0; j < 6; j++) {
				et[j] = e[i][j] + (e[i][6] + dd[0]) * twist[i][j];
			}
			Cn[i] = hand[i] * pose_of_error(et) * out.X;
		}
	}
	similarity(r, tied, Cn, scale0, RG, tG);
	double num = 0, den = 0;
	int n = 0;
	for (size_t i = 0; i < nf; i++) {
		if (tied[i]) {
			Eigen::Matrix3d RE;
			Eigen::Vector3d cE;
			world_camera(r.cams[i], RE, cE);
			mC += Cn[i].translation();
			mE += cE;
			n++;
		}
	}
	mC /= n;
	mE /= n;
	for (size_t i = 0; i < nf; i++) {
		if (tied[i]) {
			Eigen::Matrix3d RE;
			Eigen::Vector3d cE;
			world_camera(r.cams[i], RE, cE);
			num += (Cn[i].translation() - mC).dot(RG * (cE - mE));
			den += (cE - mE).squaredNorm();
		}
	}
	out.scale = den > 0 && num > 0 ? num / den : scale0;
	out.offset_correction_s = dd[0];
	out.readout_s = dd[1];
	out.sigma_px = sigma_px;
	err.clear();
	for (const Tied &o : obs) {
		if (o.in) {
			double x = residual_px(o, 1);
			if (std::isfinite(x)) {
				err.push_back(x * x);
			}
		}
	}
	double ss = 0;
	for (double x : err) {
		ss += x;
	}
	out.rms_px = err.empty() ? 0 : std::sqrt(ss / err.size());
	out.f = k[0];
	out.k1 = k[1];
	out.k2 = k[2];
	out.iterations = (int)sum.iterations.size();
	out.ok = true;
	return out;
}

} // namespace sfm
} // namespace he

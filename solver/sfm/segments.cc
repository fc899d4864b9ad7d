// segments.cc: the hand-eye solve over a broken reconstruction chain (see
// sfm.hh, solve_segments). Each segment is its own similarity frame; the
// tracker ties them together, since the images could not.
//
//   1. time offset: the angular-speed correlation of each segment against the
//      hand (rotation angles need no similarity), combined by inverse variance;
//   2. R_X from the relative movements within the segments, pooled (R_A R_X =
//      R_X R_B holds whatever each segment's similarity); t_X and one scale per
//      segment from (R_A - I) t_X = s_k R_X t_B - t_A in least squares;
//   3. each segment's similarity S_k (eye world -> tracker, metres) from
//      H_i X = S_k E_i: rotation the chordal mean of R(H_i X) R(E_i)^T, scale
//      and translation in least squares of the centres;
//   4. the joined stream S_k E_i (one frame, metres) through he_solve (offset,
//      selection, joint refinement, residual and gate as for any stream); its
//      X and offset refit the S_k, until X stops moving.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "pipeline.hh"
#include "robust.hh"
#include "sfm/sfm.hh"

namespace he
{
namespace sfm
{

namespace
{

const int MAX_ROUNDS = 4;                 // refits of the similarities on he_solve's X
const double CONVERGED_DEG = 1e-3;        // X moved less than this in a round: done
const double CONVERGED_M = 1e-5;          // (far below any sigma the solve reports)
const double OFFSET_SIGMA_FLOOR_S = 1e-4; // a segment's offset sigma is not below this
const double DEG = 180 / M_PI;

Eigen::Matrix3d nearest_rotation(const Eigen::Matrix3d &M)
{
	Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
	Eigen::Matrix3d U = svd.matrixU(), V = svd.matrixV();
	if ((U * V.transpose()).determinant() < 0) {
		U.col(2) *= -1;
	}
	return U * V.transpose();
}

Rigid rigid_of(const he_pose &p)
{
	return pose_rigid(p);
}

he_pose pose_of(const Rigid &g, double t)
{
	he_pose o;
	o.t = t;
	Eigen::Quaterniond q(g.R);
	q.normalize();
	if (q.w() < 0) {
		q.coeffs() *= -1;
	}
	o.q[0] = q.w();
	o.q[1] = q.x();
	o.q[2] = q.y();
	o.q[3] = q.z();
	for (int k = 0; k < 3; k++) {
		o.p[k] = g.t[k];
	}
	return o;
}

Rigid x_of(const he_result &r)
{
	Rigid X;
	for (int a = 0; a < 3; a++) {
		for (int b = 0; b < 3; b++) {
			X.R(a, b) = r.T_marker_camera[a][b];
		}
		X.t[a] = r.T_marker_camera[a][3];
	}
	return X;
}

// S (eye world -> tracker, metres) of one segment from its associated pairs
// and X: false if the centres cannot fix a positive scale.
bool fit_similarity(const Assoc &as, const Rigid &X, Similarity &ret)
{
	size_t n = as.hand.size();
	if (n < 2) {
		return false;
	}
	Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
	Eigen::Vector3d pm = Eigen::Vector3d::Zero(), cm = Eigen::Vector3d::Zero();
	std::vector<Eigen::Vector3d> p(n);
	for (size_t i = 0; i < n; i++) {
		Rigid C = rigid_compose(as.hand[i], X);
		M += C.R * as.eye[i].R.transpose();
		p[i] = C.t;
		pm += C.t;
		cm += as.eye[i].t;
	}
	pm /= (double)n;
	cm /= (double)n;
	ret.R = nearest_rotation(M);
	double num = 0, den = 0;
	for (size_t i = 0; i < n; i++) {
		Eigen::Vector3d c = ret.R * (as.eye[i].t - cm);
		num += (p[i] - pm).dot(c);
		den += c.squaredNorm();
	}
	if (!(den > 0) || !(num > 0)) {
		return false;
	}
	ret.s = num / den;
	ret.t = pm - ret.s * ret.R * cm;
	return std::isfinite(ret.s);
}

// Initial X from the movements within the segments: R_X by the quaternion
// method on all of them, t_X and the per-segment scales by least squares.
// It is only the start of the solve on the joined stream, which applies the
// gate's axis test (20 dB) to all its movements, across the segments too: a
// second axis 10 dB over the noise of the movements within the segments is
// enough to start from (with 20 dB the real session's join failed in one of
// three runs, on 12 deg about the second axis at 1.1 deg of SfM noise).
const double INITIAL_AXIS_SNR = 3.16;

bool initial_x(const std::vector<std::vector<Movement>> &mv, Rigid &ret, std::string &why)
{
	std::vector<Movement> all;
	for (const auto &m : mv) {
		all.insert(all.end(), m.begin(), m.end());
	}
	detail::Prepared p;
	if (!detail::prepare(all, false, 1.0, &p, &why, INITIAL_AXIS_SNR) ||
	    !detail::rotation_quaternion(p, &ret.R, &why)) {
		return false;
	}
	int K = (int)mv.size(), n = 3 + K;
	Eigen::MatrixXd N = Eigen::MatrixXd::Zero(n, n);
	Eigen::VectorXd b = Eigen::VectorXd::Zero(n);
	for (int k = 0; k < K; k++) {
		for (const Movement &m : mv[k]) {
			Eigen::MatrixXd J = Eigen::MatrixXd::Zero(3, n);
			J.leftCols<3>() = m.A.R - Eigen::Matrix3d::Identity();
			J.col(3 + k) = -ret.R * m.B.t;
			N += m.weight * J.transpose() * J;
			b += m.weight * J.transpose() * (-m.A.t);
		}
	}
	Eigen::VectorXd x = N.ldlt().solve(b);
	if (!x.allFinite()) {
		why = "translation and scales of the segments are not determined";
		return false;
	}
	ret.t = x.head<3>();
	return true;
}

} // namespace

SegmentSolve solve_segments(const he_solve_options &o, const std::vector<he_pose> &hand,
                            const std::vector<std::vector<he_pose>> &segs)
{
	SegmentSolve out;
	const size_t MIN_POSES = 10; // as he_solve's own minimum per stream
	// 1. offset
	double d = o.time_offset_s, wsum = 0, dsum = 0;
	std::vector<int> cand;
	for (size_t k = 0; k < segs.size(); k++) {
		if (segs[k].size() < MIN_POSES) {
			continue;
		}
		cand.push_back((int)k);
		if (!o.time_offset_auto) {
			continue;
		}
		OffsetOptions oo;
		oo.centre = o.time_offset_s;
		oo.range = o.time_offset_range_s;
		oo.max_gap_s = o.max_gap_s;
		OffsetResult r = estimate_offset(hand, segs[k], oo);
		if (r.ok) {
			double sg = std::max(r.sigma, OFFSET_SIGMA_FLOOR_S);
			wsum += 1 / (sg * sg);
			dsum += r.d / (sg * sg);
		}
	}
	if (cand.empty()) {
		out.err = "no reconstruction segment has " + std::to_string(MIN_POSES) + " poses";
		return out;
	}
	if (o.time_offset_auto && wsum > 0) {
		d = dsum / wsum;
	}
	// 2. initial X from the movements within the segments
	std::vector<std::vector<Movement>> mv;
	std::vector<int> used;
	std::vector<Assoc> as;
	for (int k : cand) {
		Assoc a = associate(hand, segs[k], d, o.max_gap_s);
		if (a.hand.size() < MIN_POSES) {
			continue;
		}
		int share = std::max((int)MIN_POSES, (int)(o.max_pairs * a.hand.size() /
		                                           std::max<size_t>(1, hand.size())));
		Selection sel =
		    select_vq(a, std::max(share, o.max_pairs / (int)cand.size()), o.seed);
		if (sel.moves.empty()) {
			continue;
		}
		mv.push_back(sel.moves);
		used.push_back(k);
		as.push_back(a);
	}
	Rigid X;
	std::string why;
	if (used.empty() || !initial_x(mv, X, why)) {
		out.err = used.empty() ? "no segment overlaps the hand stream"
		                       : "segments: initial X: " + why;
		return out;
	}
	he_solve_options so = o;
	he_solver *solver = he_solver_new(&so);
	if (!solver) {
		out.err = "cannot make a solver";
		return out;
	}
	// 3.-4. similarities, joined stream, he_solve; refit on its X
	for (int round = 0; round < MAX_ROUNDS; round++) {
		std::vector<Similarity> S;
		std::vector<int> ok_seg;
		for (size_t u = 0; u < used.size(); u++) {
			if (round > 0) {
				as[u] = associate(hand, segs[used[u]], d, o.max_gap_s);
			}
			Similarity sm;
			if (fit_similarity(as[u], X, sm)) {
				S.push_back(sm);
				ok_seg.push_back(used[u]);
			}
		}
		if (ok_seg.empty()) {
			out.err = "no segment's similarity could be fitted";
			break;
		}
		std::vector<he_pose> joined;
		std::vector<int> jseg;
		for (size_t u = 0; u < ok_seg.size(); u++) {
			for (const he_pose &e : segs[ok_seg[u]]) {
				Rigid E = rigid_of(e), J;
				J.R = S[u].R * E.R;
				J.t = S[u].s * S[u].R * E.t + S[u].t;
				joined.push_back(pose_of(J, e.t));
				jseg.push_back(ok_seg[u]);
			}
		}
		std::vector<size_t> ord(joined.size());
		for (size_t i = 0; i < ord.size(); i++) {
			ord[i] = i;
		}
		std::stable_sort(ord.begin(), ord.end(),
		                 [&](size_t a, size_t b) { return joined[a].t < joined[b].t; });
		out.joined.clear();
		out.joined_segment.clear();
		for (size_t i : ord) {
			if (!out.joined.empty() && !(joined[i].t > out.joined.back().t)) {
				continue;
			}
			out.joined.push_back(joined[i]);
			out.joined_segment.push_back(jseg[i]);
		}
		out.used = ok_seg;
		out.S = S;
		out.rounds = round + 1;
		he_result res;
		out.rc = he_solve(solver, hand.data(), hand.size(), out.joined.data(),
		                  out.joined.size(), &res);
		if (out.rc < 0) {
			out.err = he_solver_errmsg(solver);
			break;
		}
		out.res = res;
		out.ok = true;
		if (res.status == HE_STATUS_FAILED) {
			break;
		}
		Rigid Xn = x_of(res);
		double dr = Eigen::AngleAxisd(Xn.R * X.R.transpose()).angle() * DEG;
		double dt = (Xn.t - X.t).norm();
		X = Xn;
		d = res.time_offset_s;
		if (dr < CONVERGED_DEG && dt < CONVERGED_M) {
			break;
		}
	}
	he_solver_free(solver);
	if (getenv("HE_SFM_VERBOSE") && out.ok) {
		// each segment against the tracker at the final X: how well it fits
		Rigid Xf = x_of(out.res);
		for (size_t u = 0; u < out.used.size(); u++) {
			Assoc a =
			    associate(hand, segs[out.used[u]], out.res.time_offset_s, o.max_gap_s);
			Similarity sm;
			if (!fit_similarity(a, Xf, sm)) {
				continue;
			}
			std::vector<double> er, ep;
			for (size_t i = 0; i < a.hand.size(); i++) {
				Rigid C = rigid_compose(a.hand[i], Xf);
				er.push_back(
				    Eigen::AngleAxisd(C.R.transpose() * sm.R * a.eye[i].R).angle() *
				    DEG);
				ep.push_back((C.t - sm.s * sm.R * a.eye[i].t - sm.t).norm() * 1e3);
			}
			fprintf(stderr,
			        "segment %d: %zu poses, scale %.4g m/unit, misfit median %.3f deg "
			        "%.2f mm\n",
			        out.used[u], a.hand.size(), sm.s, median_of(er), median_of(ep));
		}
	}
	return out;
}

Recon join_parts(const Recon &r, const std::vector<int> &used, const std::vector<Similarity> &S)
{
	Recon m;
	const Recon &base = r.parts.empty() ? r : r.parts[r.segment];
	m.intr = base.intr;
	size_t nf = base.cams.size();
	m.cams.assign(nf, Cam());
	m.registered.assign(nf, 0);
	m.why_not = r.why_not;
	m.track_point.assign(base.track_point.size(), -1);
	m.segments = r.segments;
	m.segment_registered = r.segment_registered;
	m.segment = r.segment;
	m.init_a = r.init_a;
	m.init_b = r.init_b;
	m.rms_px = r.rms_px;
	// the segments with the most registered frames claim shared tracks first
	std::vector<size_t> ord(used.size());
	for (size_t u = 0; u < ord.size(); u++) {
		ord[u] = u;
	}
	std::stable_sort(ord.begin(), ord.end(), [&](size_t a, size_t b) {
		return r.parts[used[a]].n_registered > r.parts[used[b]].n_registered;
	});
	for (size_t u : ord) {
		const Recon &p = r.parts[used[u]];
		const Similarity &sm = S[u];
		for (size_t f = 0; f < nf && f < p.cams.size(); f++) {
			if (!p.registered[f]) {
				continue;
			}
			// world' = s R_S world + t_S; camera coordinates scaled by s
			Eigen::Matrix3d R = cam_R(p.cams[f]) * sm.R.transpose();
			Eigen::Vector3d t(p.cams[f].t[0], p.cams[f].t[1], p.cams[f].t[2]);
			t = sm.s * t - R * sm.t;
			m.cams[f] = cam_from_Rt(R, t);
			m.registered[f] = 1;
			m.why_not[f] = "";
			m.n_registered++;
		}
		std::vector<int> remap(p.points.size(), -1);
		for (size_t tr = 0; tr < p.track_point.size() && tr < m.track_point.size(); tr++) {
			int pt = p.track_point[tr];
			if (pt < 0 || m.track_point[tr] >= 0) {
				continue;
			}
			if (remap[pt] < 0) {
				remap[pt] = (int)m.points.size();
				m.points.push_back(sm.s * sm.R * p.points[pt] + sm.t);
			}
			m.track_point[tr] = remap[pt];
		}
		m.observations += p.observations;
	}
	return m;
}

} // namespace sfm
} // namespace he

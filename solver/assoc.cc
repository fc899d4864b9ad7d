// assoc.cc: association of the asynchronous hand and eye streams: the hand
// pose interpolated at every eye timestamp + d (linear + SLERP), refused
// across gaps and outside the hand stream.
#include "pipeline.hh"

namespace he
{

Assoc associate(const std::vector<he_pose> &hand, const std::vector<he_pose> &eye, double d,
                double max_gap_s)
{
	Assoc as;
	as.hand.reserve(eye.size());
	as.eye.reserve(eye.size());
	as.t.reserve(eye.size());
	as.eye_index.reserve(eye.size());
	for (size_t k = 0; k < eye.size(); k++) {
		he_pose h;
		if (he_interp_pose(hand.data(), hand.size(), eye[k].t + d, max_gap_s, &h) != 0) {
			as.refused++;
			continue;
		}
		as.hand.push_back(pose_rigid(h));
		as.eye.push_back(pose_rigid(eye[k]));
		as.t.push_back(eye[k].t);
		as.eye_index.push_back(static_cast<int>(k));
	}
	return as;
}

Movement assoc_movement(const Assoc &as, int i, int j)
{
	Movement m;
	m.A = rigid_between(as.hand[i], as.hand[j]);
	m.B = rigid_between(as.eye[i], as.eye[j]);
	m.i = i;
	m.j = j;
	return m;
}

} // namespace he

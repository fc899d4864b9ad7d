// robust.hh: the median and the MAD-to-sigma factor that the solver's
// outlier tests (methods, residual, select, timeoffset) share.
#pragma once

#include <algorithm>
#include <vector>

namespace he
{

// Median absolute deviation to standard deviation, for a normal distribution.
constexpr double MAD_TO_SIGMA = 1.4826;

// The median of v (the upper one of an even count); 0 for none.
inline double median_of(std::vector<double> v)
{
	if (v.empty()) {
		return 0;
	}
	std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
	return v[v.size() / 2];
}

} // namespace he

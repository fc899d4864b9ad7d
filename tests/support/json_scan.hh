// json_scan.hh: reading a number or a 4x4 matrix out of the tool's JSON
// output by key, for the C++ tests and benchmarks that run `handeye` (no
// JSON library: the keys they read are unique in that output).
#ifndef HE_TESTS_JSON_SCAN_HH
#define HE_TESTS_JSON_SCAN_HH

#include <Eigen/Core>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <string>

// The number after "key": at or after offset from, or NAN.
inline double json_num(const std::string &js, const char *key, size_t from = 0)
{
	std::string pat = std::string("\"") + key + "\":";
	size_t p = js.find(pat, from);
	return p == std::string::npos ? NAN : strtod(js.c_str() + p + pat.size(), nullptr);
}

// The 4x4 matrix (nested arrays, row-major) after "key":; false if absent or short.
inline bool json_mat4(const std::string &js, const char *key, Eigen::Matrix4d &m)
{
	std::string pat = std::string("\"") + key + "\":";
	size_t p = js.find(pat);
	if (p == std::string::npos) {
		return false;
	}
	const char *c = js.c_str() + p + pat.size();
	for (int i = 0; i < 16; i++) {
		while (*c && strchr(" \t\r\n[],", *c)) {
			c++;
		}
		char *end;
		m(i / 4, i % 4) = strtod(c, &end);
		if (end == c) {
			return false;
		}
		c = end;
	}
	return true;
}

#endif

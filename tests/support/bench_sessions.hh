// bench_sessions.hh: the simulated sessions the benchmarks share (made once
// with `handeye simulate` below $B/bench/sessions/NAME and reused while
// today's simulator wrote them), and running `handeye` from a benchmark.
// Header-only: the benchmark that includes it also includes
// sim_fingerprint.h ($(B)/gen, made by sim/module.mk) and must depend on it.
#ifndef HE_TESTS_BENCH_SESSIONS_HH
#define HE_TESTS_BENCH_SESSIONS_HH

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <sys/wait.h>
#include <time.h>
#include <vector>

namespace bench
{

// $B, the build directory (default build).
inline std::string build_dir()
{
	const char *b = getenv("B");
	return b && *b ? b : "build";
}

inline double now_s()
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

// Runs cmd, at most cap bytes of its stdout into out; returns the exit status
// (-1 if it could not run or did not exit).
inline int run(const std::string &cmd, std::string &out, size_t cap = 1 << 22)
{
	FILE *p = popen(cmd.c_str(), "r");
	if (!p) {
		return -1;
	}
	std::vector<char> buf(cap);
	size_t n = fread(buf.data(), 1, buf.size() - 1, p);
	out.assign(buf.data(), n);
	int st = pclose(p);
	return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

// The whole of a file ("" if unreadable).
inline std::string slurp(const std::string &path)
{
	std::string s;
	FILE *f = fopen(path.c_str(), "r");
	if (!f) {
		return s;
	}
	char buf[4096];
	size_t n;
	while ((n = fread(buf, 1, sizeof(buf), f)) > 0) {
		s.append(buf, n);
	}
	fclose(f);
	return s;
}

// HE_BENCH_CACHED_ONLY=1: use only the sessions already made (a shared
// machine: rendering a missing one costs minutes); the floors that need a
// count of sessions then fail.
inline bool cached_only()
{
	const char *e = getenv("HE_BENCH_CACHED_ONLY");
	return e && *e && strcmp(e, "0") != 0;
}

// Whether dir holds a session that the simulator of fingerprint wrote (its
// truth.json carries the simulator's source fingerprint).
inline bool session_current(const std::string &dir, const char *fingerprint)
{
	return slurp(dir + "/truth.json")
	           .find(std::string("\"generator_fingerprint\": \"") + fingerprint + "\"") !=
	       std::string::npos;
}

// Makes session name (`handeye simulate` flags) below $B/bench/sessions
// unless the simulator of fingerprint made it; its directory in dir.
inline bool make_session(const char *name, const std::string &flags, const char *fingerprint,
                         std::string &dir)
{
	std::string B = build_dir();
	dir = B + "/bench/sessions/" + name;
	if (session_current(dir, fingerprint)) {
		return true;
	}
	if (cached_only()) {
		return false;
	}
	std::string out, cmd = "mkdir -p " + B + "/bench/sessions && rm -rf " + dir + " && " + B +
	                       "/bin/handeye simulate " + dir + " " + flags;
	fprintf(stderr, "bench: simulating %s ...\n", name);
	return run(cmd, out) == 0;
}

// The calibrate-on-seeds sessions of bench_sfm: free-s1, trocar-s2, then
// seeds first..last of both motions (200 frames each, the two motions of a
// seed one after the other), as (name, flags).
inline std::vector<std::pair<std::string, std::string>> seed_sessions(int first, int last)
{
	std::vector<std::pair<std::string, std::string>> v = {
	    {"free-s1", "--seed 1 --frames 200"},
	    {"trocar-s2", "--seed 2 --frames 200 --motion trocar"}};
	for (int s = first; s <= last; s++) {
		for (const char *motion : {"free", "trocar"}) {
			v.push_back(
			    {std::string(motion) + "-s" + std::to_string(s),
			     "--seed " + std::to_string(s) + " --frames 200 --motion " + motion});
		}
	}
	return v;
}

// What broke the pipeline on real hand-held video (issue 12): fast sweeps
// (real footage: median 64 deg/s, 90th percentile 105), motion blur over
// the exposure, rolling-shutter readout and gain changes; 200 frames at 30
// fps each, as (name, flags). bench_sfm's floor on them: >= 90 % within 0.3
// deg / 2 mm, none ok and beyond 0.6 deg; bench_sigma's: their sigma.
inline std::vector<std::pair<std::string, std::string>> fast_sessions()
{
	return {
	    {"fast-free-s101", "--seed 101 --frames 200 --sweep 64 --exposure 10"},
	    {"fast-trocar-s102",
	     "--seed 102 --frames 200 --motion trocar --sweep 64 --exposure 10"},
	    {"fast-free-s103",
	     "--seed 103 --frames 200 --sweep 80 --exposure 12 --rolling-shutter 25"},
	    {"fast-trocar-s104", "--seed 104 --frames 200 --motion trocar --sweep 80 --exposure 12 "
	                         "--rolling-shutter 25"},
	    {"fast-free-s105", "--seed 105 --frames 200 --sweep 100 --exposure 8 --gain-change 1"},
	    {"fast-trocar-s106",
	     "--seed 106 --frames 200 --motion trocar --sweep 100 --exposure 8 --gain-change 1"},
	    {"fast-free-s107", "--seed 107 --frames 200 --sweep 64 --exposure 16 --rolling-shutter "
	                       "30 --gain-change 0.7"},
	    {"fast-trocar-s108", "--seed 108 --frames 200 --motion trocar --sweep 64 --exposure 16 "
	                         "--rolling-shutter 30 --gain-change 0.7"},
	    {"fast-free-s109",
	     "--seed 109 --frames 200 --sweep 120 --exposure 10 --rolling-shutter 20"},
	    {"fast-trocar-s110", "--seed 110 --frames 200 --motion trocar --sweep 120 --exposure "
	                         "10 --rolling-shutter 20"},
	    {"fast-free-s111", "--seed 111 --frames 200 --sweep 64"},
	    {"fast-trocar-s112", "--seed 112 --frames 200 --motion trocar --sweep 64"},
	};
}

} // namespace bench

#endif

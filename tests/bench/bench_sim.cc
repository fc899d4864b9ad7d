// bench_sim.cc: speed of the session simulator (make bench). Tissue
// generation, the renderer's per-camera precomputation, frames/s of the ray
// caster at 640x480 and 320x240 (one thread, and rows split over
// cv::parallel_for_), and a whole 3 s session written (render + PNG + the
// other files, frames spread over the cores). Prints a table.
//
// CPU time (getrusage) is printed beside wall time: on a shared, loaded
// machine the wall figures mean little, CPU ms per frame still do.
//
// Floor (the brief: a 3 s test session renders in seconds): the 3 s
// 640x480 session needs under FLOOR_SESSION_S of CPU time per core of the
// 2-core CI machine (its wall time when the machine is idle). Exit status
// 1 if it is missed.
#include <chrono>
#include <cstdio>
#include <cstring>
#include <sys/resource.h>
#include <cstdlib>
#include <string>
#include <thread>

#include "sim/render.hh"
#include "sim/session.hh"

using namespace he;
using namespace he::sim;

namespace
{

const double FLOOR_SESSION_S = 10;
const double CI_CORES = 2;
const int RENDER_FRAMES = 30;
const uint64_t SEED = 1;

double cpu_s()
{
	struct rusage ru;
	getrusage(RUSAGE_SELF, &ru);
	return ru.ru_utime.tv_sec + ru.ru_stime.tv_sec +
	       1e-6 * (ru.ru_utime.tv_usec + ru.ru_stime.tv_usec);
}

double now_s()
{
	return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch())
	    .count();
}

// Frames/s of the ray caster over the first RENDER_FRAMES poses of a plan.
void bench_render(int w, int h)
{
	SessionOptions o;
	o.seed = SEED;
	o.width = w;
	o.height = h;
	o.frames = RENDER_FRAMES;
	Plan p(o);
	double t0 = now_s();
	Tissue tissue(p.tissue_opt);
	double t1 = now_s();
	Renderer r(p.K, tissue, RenderOptions());
	double t2 = now_s();
	Rigid T_tissue_tracker = inverse(tissue_frame(p, tissue));
	cv::Mat img;
	double fps[2], cpu_ms = 0;
	for (int par = 0; par < 2; par++) {
		double a = now_s(), c = cpu_s();
		for (const PlanFrame &f : p.frames) {
			r.render(compose(T_tissue_tracker, f.T_tracker_camera), f.index, &img, par);
		}
		fps[par] = p.frames.size() / (now_s() - a);
		if (!par) {
			cpu_ms = (cpu_s() - c) * 1000 / p.frames.size();
		}
	}
	printf("%-9s %4dx%-4d %10.0f %12.0f %10.1f %10.1f %12.1f\n", "render", w, h,
	       (t1 - t0) * 1000, (t2 - t1) * 1000, fps[0], fps[1], cpu_ms);
}

// A whole session into a scratch directory; returns the wall time.
double bench_session(double duration_s)
{
	SessionOptions o;
	o.seed = SEED;
	o.duration_s = duration_s;
	char tmpl[] = "/tmp/bench_sim_XXXXXX";
	if (!mkdtemp(tmpl)) {
		perror("mkdtemp");
		exit(1);
	}
	std::string dir = std::string(tmpl) + "/s", err;
	SessionSummary s;
	double t0 = now_s(), c0 = cpu_s();
	int rc = write_session(dir, o, &s, &err);
	double wall = now_s() - t0, cpu = cpu_s() - c0;
	std::string du = "du -sm " + dir + " | cut -f1", mb = "?";
	if (FILE *f = popen(du.c_str(), "r")) {
		char buf[32] = "";
		if (fgets(buf, sizeof(buf), f)) {
			mb = std::string(buf, strcspn(buf, "\n"));
		}
		pclose(f);
	}
	std::string rm = std::string("rm -rf ") + tmpl;
	if (system(rm.c_str()) != 0) {
		fprintf(stderr, "bench_sim: cannot remove %s\n", tmpl);
	}
	if (rc != 0) {
		fprintf(stderr, "bench_sim: %s\n", err.c_str());
		return 1e9;
	}
	printf("%-9s %4dx%-4d %8.1f s wall %6.1f s cpu %5d fr %6.1f cpu-ms/fr %5s MB (%u thr)\n",
	       "session", o.width, o.height, wall, cpu, s.frames_written,
	       cpu * 1000 / s.frames_written, mb.c_str(), std::thread::hardware_concurrency());
	return cpu;
}

} // namespace

int main()
{
	printf("%-9s %-9s %10s %12s %10s %10s %12s\n", "what", "size", "tissue_ms", "precomp_ms",
	       "fps_1thr", "fps_par", "cpu_ms/frame");
	bench_render(640, 480);
	bench_render(320, 240);
	double per_core = bench_session(3.0) / CI_CORES;
	bool ok = per_core < FLOOR_SESSION_S;
	printf("floor: 3 s 640x480 session, %.1f cpu-s per core (< %.0f s): %s\n", per_core,
	       FLOOR_SESSION_S, ok ? "met" : "MISSED");
	return ok ? 0 : 1;
}

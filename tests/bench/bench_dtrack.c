/*
 * bench_dtrack.c: DTrack parse rate, and the CPU cost of a 300 Hz tracker
 * stream through the recorded-stream backend (pcap fake -> loopback UDP ->
 * the dtrack receive path -> samples), measured with getrusage. Prints a
 * table (make bench).
 */
#include <malloc.h>
#include <math.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

#include "drivers/dtrack.h"
#include "drivers/pcapfile.h"
#include "drivers/tracker.h"

#define STREAM_HZ 300
#define STREAM_S 5
#define PARSE_ITERS 200000
#define BUDGET_PCT 5.0 /* DESIGN.md: whole capture path under 5 % of one core */

static double now_s(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return ts.tv_sec + ts.tv_nsec / 1e9;
}

static double cpu_s(int who)
{
	struct rusage ru;
	getrusage(who, &ru);
	return ru.ru_utime.tv_sec + ru.ru_utime.tv_usec / 1e6 + ru.ru_stime.tv_sec +
	       ru.ru_stime.tv_usec / 1e6;
}

/* A frame like a cart's: n_bodies bodies, n_markers 3d markers. */
static int make_frame(int n_bodies, int n_markers, uint32_t fr, double ts, char *buf, size_t cap)
{
	struct dtrack_frame f;

	dtrack_frame_init(&f);
	f.has_fr = 1;
	f.frame = fr;
	f.has_ts = 1;
	f.ts = ts;
	f.n_cal = n_bodies;
	f.n_bodies = n_bodies;
	for (int i = 0; i < n_bodies; i++) {
		double a = 0.1 * i + fr * 1e-3;
		double R[9] = {cos(a), -sin(a), 0, sin(a), cos(a), 0, 0, 0, 1};
		f.bodies[i].id = i;
		f.bodies[i].quality = 0.9;
		f.bodies[i].pos_mm[0] = 100.0 + i;
		f.bodies[i].pos_mm[1] = -250.5;
		f.bodies[i].pos_mm[2] = 1500.25;
		memcpy(f.bodies[i].R, R, sizeof(R));
		dtrack_angles_from_R(R, f.bodies[i].angles_deg);
	}
	f.n_markers = n_markers;
	for (int i = 0; i < n_markers; i++) {
		f.markers[i].id = i + 1;
		f.markers[i].quality = 1.0;
		f.markers[i].pos_mm[0] = 10.0 * i;
	}
	return dtrack_format(&f, buf, cap);
}

static void parse_rate(const char *what, int n_bodies, int n_markers)
{
	static char buf[DTRACK_MAX_DATAGRAM];
	struct dtrack_frame f;
	int n = make_frame(n_bodies, n_markers, 1, 100.0, buf, sizeof(buf));
	double t0 = now_s();
	int ok = 0;

	for (int i = 0; i < PARSE_ITERS; i++) {
		ok += dtrack_parse(buf, (size_t)n, &f) == 0;
	}
	double dt = now_s() - t0;
	printf("| dtrack_parse, %-28s | %10.0f frames/s | %5d B/frame, %d/%d parsed |\n", what,
	       PARSE_ITERS / dt, n, ok, PARSE_ITERS);
}

static int write_stream(const char *path)
{
	char err[256], buf[4096];
	pcapw *w = pcapw_open(path, err, sizeof(err));

	if (w == NULL) {
		fprintf(stderr, "%s\n", err);
		return -1;
	}
	for (int i = 0; i < STREAM_HZ * STREAM_S; i++) {
		int n =
		    make_frame(2, 8, (uint32_t)i, 3600.0 + (double)i / STREAM_HZ, buf, sizeof(buf));
		int64_t ns = (int64_t)i * 1000000000LL / STREAM_HZ;
		struct timespec ts = {1765584000 + ns / 1000000000LL, ns % 1000000000LL};
		pcapw_write_udp(w, &ts, 0xc0a80a14, 50105, 0xc0a80a01, 5000, buf, (size_t)n);
	}
	return pcapw_close(w);
}

static int stream_cost(void)
{
	char path[64], spec[96];
	struct trk_config cfg = {.body = 0};
	struct trk *t = NULL;
	static struct trk_sample s[64];
	struct trk_stats st;
	size_t got = 0;

	snprintf(path, sizeof(path), "/tmp/bench_dtrack.%d.pcap", (int)getpid());
	snprintf(spec, sizeof(spec), "pcap:%s", path);
	if (write_stream(path) < 0 || trk_open(spec, &cfg, &t) < 0) {
		fprintf(stderr, "bench_dtrack: cannot set up the stream\n");
		return 1;
	}
	double wall0 = now_s(), self0 = cpu_s(RUSAGE_SELF), thr0 = cpu_s(RUSAGE_THREAD);
	size_t heap0 = 0;
	for (;;) {
		struct pollfd p = {trk_fd(t), POLLIN, 0};
		size_t k = 0;
		poll(&p, 1, 100);
		trk_read(t, s, 64, &k);
		got += k;
		if (heap0 == 0 && got >= STREAM_HZ) {
			heap0 = mallinfo2().uordblks; /* steady state: one second in */
		}
		trk_stats(t, &st);
		if (st.eof || now_s() - wall0 > 3 * STREAM_S) {
			break;
		}
	}
	double wall = now_s() - wall0;
	double self = cpu_s(RUSAGE_SELF) - self0, thr = cpu_s(RUSAGE_THREAD) - thr0;
	long heap = (long)mallinfo2().uordblks - (long)heap0;
	printf("| %d Hz stream, receive path (poll+recvmsg+parse+map) | %8.3f %% of a core | "
	       "budget < %.0f %% for the whole capture path |\n",
	       STREAM_HZ, 100.0 * thr / wall, BUDGET_PCT);
	printf("| %d Hz stream, with the pcap feeder thread           | %8.3f %% of a core | "
	       "the feeder stands in for the device |\n",
	       STREAM_HZ, 100.0 * self / wall);
	printf("| samples delivered / datagrams sent                  | %6zu / %-6d   | "
	       "drops %llu, bad %llu, map resets %llu |\n",
	       got, STREAM_HZ * STREAM_S, (unsigned long long)(STREAM_HZ * STREAM_S - got),
	       (unsigned long long)st.bad, (unsigned long long)st.map_resets);
	printf("| heap in use, change after the first second          | %10ld B      | "
	       "no allocation in steady state |\n",
	       heap);
	printf("| time map drift / offset                             | %+8.2f ppm      | "
	       "offset %.6f s |\n",
	       st.drift_ppm, st.offset_s);
	trk_close(t);
	unlink(path);
	return got == (size_t)(STREAM_HZ * STREAM_S) ? 0 : 1;
}

int main(void)
{
	printf("| benchmark | value | notes |\n|---|---|---|\n");
	parse_rate("2 bodies + 8 markers", 2, 8);
	parse_rate("32 bodies (DTRACK_MAX_BODIES)", DTRACK_MAX_BODIES, 0);
	return stream_cost();
}

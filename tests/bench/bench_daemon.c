/*
 * bench_daemon.c: the running daemon, measured from outside like a client.
 * Starts build/bin/handeyed on a simulated 24 s session (camera replay
 * backend, the tracker.pcap sent over UDP by `handeye replay`, LCM on
 * loopback), sends "calibrate now" for a 20 s window at t = 21 s and
 * measures: latency from the command to the published result (floor
 * below), camera frames dropped by the daemon during the solve (floor 0),
 * and the daemon's resident memory (VmRSS now, VmHWM peak). Prints a table.
 *
 * Two cameras over the same session: the replay backend (PNG, gray in the
 * ring), and the session's frames as an MJPEG V4L2 recording (JPEG quality
 * MJPEG_QUALITY) on the fake V4L2 device with the daemon's default [camera]
 * decode = deferred, so the worker decodes the window's JPEGs before SfM.
 * And, since the session is 640x480, the cost of deferred decoding for a
 * 1080p window timed apart: DECODE_FRAMES 1920x1080 JPEGs decoded at the
 * daemon's downscale auto (2, 960x540) with the worker's decoder call.
 *
 * And the shared real session (../shared/data/tum-fr1-rpy-first-half: real
 * hand-held Kinect video with real motion capture, its tracker.pcap over UDP,
 * the replay camera), calibrated now over the whole session as it ends, held
 * to the real-footage floors: status ok, >= 90 % of the window's frames in
 * the solve, X within 1.0 deg / 10 mm and the offset within 10 ms of its
 * truth.json.
 *
 * Pipelining (docs/pipeline.md): calibrate now -> result is held to 5 s
 * (issue 16; 8 s with another process keeping one core busy: part busy),
 * the pipelined tracker thread ("hed-track") to <= 60 % of a core from
 * t = 5 s to the command while the scope moves and to <= 2 % on a still
 * session (part still); part peer runs the same with pipeline = 0 (the
 * window tracked after the command) for comparison.
 *
 * bench_daemon [replay] [busy] [peer] [still] [mjpeg] [decode] [real]: those
 * parts only (default: all).
 */
#include <dirent.h>
#include <errno.h>
#include <linux/videodev2.h>
#include <math.h>
#include <stdint.h>
#include <time.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "daemon/config.h"
#include "daemon/pub.h"
#include "drivers/camera.h"
#include "drivers/imgconv.h"
#include "drivers/v4l2.h"
#include "drivers/v4l2_fake.h"

#define WINDOW_S 20.0
#define SESSION_S 24
#define FLOOR_LATENCY_S 5.0      /* issue 16: calibrate now -> result, load <= 1 */
#define FLOOR_LATENCY_BUSY_S 8.0 /* with another process keeping one core busy */
#define STILL_S 16               /* the still session */
#define CAPTURE_S 21
#define RESULT_TIMEOUT_S 180.0
#define MJPEG_QUALITY 85 /* as bench_capture's 1080p camera */
#define SESSION_FPS 30
#define DECODE_FRAMES 300 /* a 20 s window at keep_fps 15 */
#define DECODE_W 1920
#define DECODE_H 1080
#define DECODE_DISTINCT 8 /* distinct JPEGs cycled through */

static const char *bdir(void)
{
	const char *b = getenv("B");
	return b ? b : "build";
}

/* Starts argv in the background; its pid. */
static pid_t spawn(char *const argv[], const char *log)
{
	fflush(stdout); /* or the child's freopen would write our buffered table again */
	pid_t pid = fork();
	if (pid == 0) {
		FILE *f = freopen(log, "w", stderr);
		(void)f;
		if (!freopen("/dev/null", "w", stdout)) {
			_exit(127);
		}
		execv(argv[0], argv);
		_exit(127);
	}
	return pid;
}

/* VmRSS or VmHWM of pid in MiB, -1 if unknown. */
static double vm_mib(pid_t pid, const char *key)
{
	char path[64], line[256];
	double kb = -1;
	snprintf(path, sizeof(path), "/proc/%d/status", (int)pid);
	FILE *f = fopen(path, "r");
	if (!f) {
		return -1;
	}
	while (fgets(line, sizeof(line), f)) {
		if (!strncmp(line, key, strlen(key))) {
			sscanf(line + strlen(key) + 1, "%lf", &kb);
		}
	}
	fclose(f);
	return kb / 1024.0;
}

/* User + system CPU seconds of pid so far (all its threads), -1 if unknown. */
static double cpu_s(pid_t pid)
{
	char path[64], buf[1024];
	snprintf(path, sizeof(path), "/proc/%d/stat", (int)pid);
	FILE *f = fopen(path, "r");
	if (!f) {
		return -1;
	}
	size_t n = fread(buf, 1, sizeof(buf) - 1, f);
	fclose(f);
	buf[n] = '\0';
	const char *p = strrchr(buf, ')');
	unsigned long ut = 0, st = 0;
	/* after "pid (comm)": state ppid pgrp session tty tpgid flags minflt cminflt majflt cmajflt
	 * utime stime */
	if (!p ||
	    sscanf(p + 2, "%*c %*d %*d %*d %*d %*d %*u %*u %*u %*u %*u %lu %lu", &ut, &st) != 2) {
		return -1;
	}
	return (double)(ut + st) / (double)sysconf(_SC_CLK_TCK);
}

static double mono_s(void);

/* User + system CPU seconds so far of pid's thread named comm (the first), -1 if none. */
static double task_cpu_s(pid_t pid, const char *comm)
{
	char path[400], buf[1024];
	snprintf(path, sizeof(path), "/proc/%d/task", (int)pid);
	DIR *d = opendir(path);
	if (!d) {
		return -1;
	}
	double out = -1;
	struct dirent *e;
	while (out < 0 && (e = readdir(d)) != NULL) {
		if (e->d_name[0] == '.') {
			continue;
		}
		snprintf(path, sizeof(path), "/proc/%d/task/%s/stat", (int)pid, e->d_name);
		FILE *f = fopen(path, "r");
		if (!f) {
			continue;
		}
		size_t n = fread(buf, 1, sizeof(buf) - 1, f);
		fclose(f);
		buf[n] = '\0';
		const char *l = strchr(buf, '('), *r = strrchr(buf, ')');
		unsigned long ut = 0, st = 0;
		if (!l || !r || (size_t)(r - l - 1) != strlen(comm) ||
		    strncmp(l + 1, comm, strlen(comm)) ||
		    sscanf(r + 2, "%*c %*d %*d %*d %*d %*d %*u %*u %*u %*u %*u %lu %lu", &ut,
		           &st) != 2) {
			continue;
		}
		out = (double)(ut + st) / (double)sysconf(_SC_CLK_TCK);
	}
	closedir(d);
	return out;
}

/* Waits for a status or result; returns the message kind received (0: none). */
static int wait_message(struct pub *p, int64_t seq, const char *sender, double timeout_s,
                        handeye_result_t **ret_r, handeye_status_t **ret_s)
{
	int64_t end = pub_mono_ns() + (int64_t)(timeout_s * 1e9);
	while (pub_mono_ns() < end) {
		pub_handle(p, 100);
		if (ret_r && pub_take_result(p, ret_r) && (*ret_r)->command_seq == seq &&
		    !strcmp((*ret_r)->command_sender, sender)) {
			return 1;
		}
		if (ret_s && pub_take_status(p, ret_s) &&
		    (seq == 0 || (*ret_s)->command_seq == seq)) {
			return 2;
		}
	}
	return 0;
}

/* Writes the session's rgb.txt + PNG frames as an MJPEG V4L2 recording at rec. */
static int write_mjpeg_rec(const char *session, const char *rec)
{
	char path[600], line[512], name[256];
	int w = 0, h = 0, rc = -EIO;
	uint32_t seq = 0;
	size_t cap = 0, len = 0;
	uint8_t *gray = NULL, *rgb = NULL, *jpg = NULL;
	struct imgconv_jpeg *j = NULL;
	snprintf(path, sizeof(path), "%s/rgb.txt", session);
	FILE *in = fopen(path, "r"), *out = fopen(rec, "wb");
	if (!in || !out || imgconv_jpeg_new(&j) < 0) {
		goto done;
	}
	while (fgets(line, sizeof(line), in)) {
		double ts;
		if (line[0] == '#' || sscanf(line, "%lf %255s", &ts, name) != 2) {
			continue;
		}
		snprintf(path, sizeof(path), "%s/%s", session, name);
		if (!gray) {
			if (imgconv_png_size(path, &w, &h) < 0) {
				goto done;
			}
			cap = (size_t)w * h * 4 + 65536; /* >= tjBufSize() */
			gray = malloc((size_t)w * h);
			rgb = malloc((size_t)w * h * 3);
			jpg = malloc(cap);
			struct v4l2rec_header hd = {.driver = "v4l2-fake",
			                            .card = "bench_daemon MJPEG session",
			                            .bus_info = "bench",
			                            .fourcc = V4L2_PIX_FMT_MJPEG,
			                            .width = w,
			                            .height = h,
			                            .interval_num = 1,
			                            .interval_den = SESSION_FPS,
			                            .comment =
			                                "the simulated session's frames as JPEG "
			                                "(tests/bench/bench_daemon.c)"};
			if (!gray || !rgb || !jpg || v4l2rec_write_header(out, &hd) < 0) {
				goto done;
			}
		}
		if (imgconv_png_read_gray(path, gray, w, h, w) < 0) {
			goto done;
		}
		for (size_t i = 0; i < (size_t)w * h; i++) {
			rgb[3 * i] = rgb[3 * i + 1] = rgb[3 * i + 2] = gray[i];
		}
		if (imgconv_jpeg_encode_rgb(j, rgb, w, h, MJPEG_QUALITY, jpg, cap, &len) < 0 ||
		    v4l2rec_write_frame(out, 0, seq++, (int64_t)llround(ts * 1e6), jpg, len, len) <
		        0) {
			goto done;
		}
	}
	rc = seq > 0 ? 0 : -ENOENT;
done:
	if (in) {
		fclose(in);
	}
	if (out && fclose(out) != 0) {
		rc = -EIO;
	}
	imgconv_jpeg_free(j);
	free(gray);
	free(rgb);
	free(jpg);
	return rc;
}

/* What one daemon run measured. */
struct run_out {
	int ok; /* both floors met */
	int got;
	handeye_result_t res; /* the result (its strings not kept: status below) */
	char status[32];
	int64_t frames_kept_fast; /* the status after the solve */
};

/* One run: the session, how long to capture before "calibrate now", the window. */
struct run_in {
	double capture_s, window_s;
	double floor_latency_s;  /* 0: no floor (a peer, for comparison) */
	const char *calibration; /* more [calibration] lines ("" : none) */
	int busy_core;           /* another process keeps one core busy meanwhile */
	int track_floor;         /* judge the pipelined tracker's share while the scope moves */
};

#define FLOOR_TRACK_MOVING 0.60 /* the pipelined tracker, share of one core */
#define FLOOR_TRACK_STILL 0.02
#define TRACK_FROM_S 5.0 /* its share is measured from here to the command */
#define TRACK_THREAD "hed-track"

/*
 * Writes the daemon's configuration (the [camera] lines camera, more
 * [calibration] lines calibration), starts the daemon (its log named by
 * label) and the session's tracker.pcap replay over UDP. 0, or 1 if the
 * configuration cannot be written.
 */
static int start_daemon(const char *label, const char *session, const char *camera,
                        const char *calibration, int port, int trk, pid_t *ret_d, pid_t *ret_r)
{
	char conf[300], cmd[4096], log[300], url[128], pcap[300];
	const char *b = bdir();
	snprintf(url, sizeof(url), "udpm://239.255.76.67:%d?ttl=0", port);
	snprintf(conf, sizeof(conf), "%s/e2e/bench_daemon.conf", b);
	snprintf(
	    cmd, sizeof(cmd),
	    "rm -rf %s/e2e/bench_state && mkdir -p %s/e2e/bench_state && printf '[camera]\\n%s\\n"
	    "intrinsics = %s/camera.yaml\\n[tracker]\\nport = %d\\nbind = 127.0.0.1\\n"
	    "[lcm]\\nurl = %s\\n[calibration]\\nstate_dir = %s/e2e/bench_state\\n"
	    "time_offset_range_s = 1.0\\n%s' > %s",
	    b, b, camera, session, trk, url, b, calibration ? calibration : "", conf);
	if (system(cmd) != 0) {
		return 1;
	}
	char daemon[300], tool[300], to[64];
	snprintf(daemon, sizeof(daemon), "%s/bin/handeyed", b);
	snprintf(tool, sizeof(tool), "%s/bin/handeye", b);
	snprintf(pcap, sizeof(pcap), "%s/tracker.pcap", session);
	snprintf(to, sizeof(to), "127.0.0.1:%d", trk);
	snprintf(log, sizeof(log), "%s/e2e/bench_daemon.%s.log", b, label);
	char *dargv[] = {daemon, "-c", conf, NULL};
	char *rargv[] = {tool, "replay", pcap, "--to", to, NULL};
	*ret_d = spawn(dargv, log);
	*ret_r = spawn(rargv, "/dev/null");
	return 0;
}

/* Runs the daemon on the session with the [camera] lines given; prints its rows. */
static int measure(const char *label, const char *session, const char *camera, int port, int trk,
                   const struct run_in *in, struct run_out *o)
{
	char url[128];
	snprintf(url, sizeof(url), "udpm://239.255.76.67:%d?ttl=0", port);
	pid_t d, r;
	if (start_daemon(label, session, camera, in->calibration, port, trk, &d, &r)) {
		return 1;
	}
	pid_t busy = -1;
	if (in->busy_core) {
		char *bargv[] = {"/bin/sh", "-c", "while :; do :; done", NULL};
		busy = spawn(bargv, "/dev/null");
	}

	struct pub *p;
	char err[256];
	struct pub_channels ch = {"HANDEYE_COMMAND", "HANDEYE_RESULT", "HANDEYE_STATUS"};
	if (pub_open(url, &ch, 1, &p, err, sizeof(err)) < 0) {
		fprintf(stderr, "bench_daemon: %s\n", err);
		return 1;
	}
	usleep((useconds_t)(TRACK_FROM_S * 1e6));
	double trk0 = task_cpu_s(d, TRACK_THREAD), trk_t0 = mono_s();
	usleep((useconds_t)((in->capture_s - TRACK_FROM_S) * 1e6));
	double trk_share = (task_cpu_s(d, TRACK_THREAD) - trk0) / (mono_s() - trk_t0);
	handeye_status_t *st = NULL;
	handeye_result_t *res = NULL;
	int64_t drops0 = -1, drops1 = -1;
	if (wait_message(p, 0, "", 3.0, NULL, &st) == 2) {
		drops0 = st->drops[0];
	}
	double rss_before = vm_mib(d, "VmRSS");
	char sender[] = "bench_daemon";
	handeye_command_t c = {.utime = pub_utime_now(),
	                       .seq = pub_utime_now(),
	                       .sender = sender,
	                       .action = HANDEYE_COMMAND_T_CALIBRATE,
	                       .window_s = in->window_s};
	double cpu0 = cpu_s(d);
	int64_t t0 = pub_mono_ns();
	pub_command(p, &c);
	int got = wait_message(p, c.seq, sender, RESULT_TIMEOUT_S, &res, NULL);
	double latency = (double)(pub_mono_ns() - t0) * 1e-9;
	double cpu = cpu_s(d) - cpu0;
	double load = 0;
	FILE *lf = fopen("/proc/loadavg", "r");
	if (lf) {
		if (fscanf(lf, "%lf", &load) != 1) {
			load = 0;
		}
		fclose(lf);
	}
	char status[32] = "none";
	double solve_ms = 0;
	int frames = 0;
	o->got = got == 1;
	if (got == 1) {
		snprintf(status, sizeof(status), "%s", res->status);
		solve_ms = res->elapsed_ms;
		frames = res->frames_used;
		o->res = *res;
		snprintf(o->status, sizeof(o->status), "%s", res->status);
	}
	if (wait_message(p, 0, "", 3.0, NULL, &st) == 2) {
		drops1 = st->drops[0];
		o->frames_kept_fast = st->frames_kept_fast;
	}
	double rss = vm_mib(d, "VmRSS"), hwm = vm_mib(d, "VmHWM");
	kill(d, SIGTERM);
	kill(r, SIGTERM);
	waitpid(d, NULL, 0);
	waitpid(r, NULL, 0);
	if (busy > 0) {
		kill(busy, SIGKILL);
		waitpid(busy, NULL, 0);
	}
	pub_close(p);

	int ok_lat = got == 1 && (in->floor_latency_s <= 0 || latency < in->floor_latency_s);
	int ok_trk = !in->track_floor || (trk0 >= 0 && trk_share <= FLOOR_TRACK_MOVING);
	int ok_drop = drops0 >= 0 && drops1 == drops0;
	char floor[32] = "";
	if (in->floor_latency_s > 0) {
		snprintf(floor, sizeof(floor), "< %.0f s", in->floor_latency_s);
	}
	printf("| %s: calibrate now -> HANDEYE_RESULT, %.0f s window (%d frames), status %s | "
	       "%.2f s | %s | %s |\n",
	       label, in->window_s, frames, status, latency, floor,
	       ok_lat ? (floor[0] ? "ok" : "peer") : "MISSED");
	if (trk0 >= 0) {
		printf("| %s: pipelined tracker thread while the scope moves (t = %.0f-%.0f s) | "
		       "%.0f %% "
		       "of a core | %s | %s |\n",
		       label, TRACK_FROM_S, in->capture_s, 100 * trk_share,
		       in->track_floor ? "<= 60 %" : "",
		       in->track_floor ? (ok_trk ? "ok" : "MISSED") : "");
	}
	printf("| %s: of which decoding (if deferred) + SfM + hand-eye in the worker | %.2f s | | "
	       "|\n",
	       label, solve_ms / 1000.0);
	printf("| %s: daemon CPU time (all threads) meanwhile; machine load average | %.1f s; %.1f "
	       "| | |\n",
	       label, cpu, load);
	printf("| %s: camera frames dropped by the daemon during the solve | %lld | 0 | %s |\n",
	       label, (long long)(drops1 - drops0), ok_drop ? "ok" : "MISSED");
	printf("| %s: resident memory before / after the solve (VmRSS) | %.0f / %.0f MiB | | |\n",
	       label, rss_before, rss);
	printf("| %s: peak resident memory (VmHWM) | %.0f MiB | | |\n", label, hwm);
	fflush(stdout);
	o->ok = ok_lat && ok_drop && ok_trk;
	return 0;
}

/*
 * The pipelined tracker's share of a core while the scope is still: the
 * daemon on a still session (`handeye simulate --hold`), from TRACK_FROM_S
 * to the session's end less 2 s. No calibration.
 */
static int measure_still(const char *session, double session_s, int port, int trk)
{
	char cam[400];
	snprintf(cam, sizeof(cam), "source = replay:%s", session);
	pid_t d, r;
	if (start_daemon("still", session, cam, "", port, trk, &d, &r)) {
		return 1;
	}
	usleep((useconds_t)(TRACK_FROM_S * 1e6));
	double c0 = task_cpu_s(d, TRACK_THREAD), t0 = mono_s();
	usleep((useconds_t)((session_s - 2 - TRACK_FROM_S) * 1e6));
	double share = (task_cpu_s(d, TRACK_THREAD) - c0) / (mono_s() - t0);
	kill(d, SIGTERM);
	kill(r, SIGTERM);
	waitpid(d, NULL, 0);
	waitpid(r, NULL, 0);
	int ok = c0 >= 0 && share <= FLOOR_TRACK_STILL;
	printf("| still scope (`simulate --hold`): pipelined tracker thread (t = %.0f-%.0f s) | "
	       "%.1f %% of a core | <= 2 %% | %s |\n",
	       TRACK_FROM_S, session_s - 2, 100 * share, ok ? "ok" : "MISSED");
	fflush(stdout);
	return !ok;
}

static double thread_cpu_s(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
	return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

static double mono_s(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

/* Frame k of a 1080p endoscope-like picture (bench_capture's: shading, stripes, noise). */
static uint8_t luma(int x, int y, int k)
{
	unsigned h = (unsigned)(x * 2654435761u) ^ (unsigned)(y * 40503u + k * 977u);
	double v = 120 + 50 * sin((x + 6.0 * k) / 37.0) * cos((y - 3.0 * k) / 29.0) +
	           25 * sin((x + 2 * y) / 11.0 + k * 0.3) * (sin(y / 90.0) > 0.6);
	return (uint8_t)(v + (double)(h >> 13 & 3) - 1.5);
}

/*
 * The worker's deferred decoding of a 1080p window, timed apart: DECODE_FRAMES
 * JPEGs (DECODE_DISTINCT distinct ones cycled) decoded with imgconv_jpeg_gray
 * at the daemon's downscale auto into one buffer, as work.c does.
 */
static int measure_decode(void)
{
	struct cfg c;
	cfg_defaults(&c);
	c.camera_width = DECODE_W;
	c.camera_height = DECODE_H;
	int s = cfg_downscale_for(&c, DECODE_W, DECODE_H);
	size_t cap = (size_t)DECODE_W * DECODE_H * 4 + 65536, len[DECODE_DISTINCT], total = 0;
	uint8_t *rgb = malloc((size_t)DECODE_W * DECODE_H * 3), *jpg[DECODE_DISTINCT];
	uint8_t *gray = malloc(cfg_frame_pixels(&c));
	struct imgconv_jpeg *j = NULL;
	if (!rgb || !gray || imgconv_jpeg_new(&j) < 0) {
		return 1;
	}
	for (int k = 0; k < DECODE_DISTINCT; k++) {
		for (int i = 0; i < DECODE_W * DECODE_H; i++) {
			uint8_t y = luma(i % DECODE_W, i / DECODE_W, k);
			rgb[3 * i] = y;
			rgb[3 * i + 1] = (uint8_t)(y / 2 + 40);
			rgb[3 * i + 2] = (uint8_t)(255 - y);
		}
		jpg[k] = malloc(cap);
		if (!jpg[k] || imgconv_jpeg_encode_rgb(j, rgb, DECODE_W, DECODE_H, MJPEG_QUALITY,
		                                       jpg[k], cap, &len[k]) < 0) {
			return 1;
		}
		total += len[k];
	}
	double t0 = mono_s(), c0 = thread_cpu_s();
	int bad = 0;
	for (int i = 0; i < DECODE_FRAMES; i++) {
		int k = i % DECODE_DISTINCT;
		bad += imgconv_jpeg_gray(j, jpg[k], len[k], gray, DECODE_W, DECODE_H, DECODE_W / s,
		                         s) < 0;
	}
	double wall = mono_s() - t0, cpu = thread_cpu_s() - c0;
	printf("| deferred decoding of a 1080p window: %d JPEGs %dx%d (%zu kB, quality %d) -> "
	       "%dx%d (downscale %d), one thread | %.2f s wall, %.2f s CPU (%.1f ms a frame) | | "
	       "%s |\n",
	       DECODE_FRAMES, DECODE_W, DECODE_H, total / DECODE_DISTINCT / 1024, MJPEG_QUALITY,
	       DECODE_W / s, DECODE_H / s, s, wall, cpu, 1e3 * cpu / DECODE_FRAMES,
	       bad ? "DECODE FAILED" : "info");
	for (int k = 0; k < DECODE_DISTINCT; k++) {
		free(jpg[k]);
	}
	imgconv_jpeg_free(j);
	free(rgb);
	free(gray);
	return bad ? 1 : 0;
}

/* Simulates a session of duration_s at 30 fps into dir with the options given, unless it is there.
 */
static int simulate(const char *dir, const char *opts, int duration_s)
{
	char cmd[1024];
	const char *b = bdir();
	snprintf(cmd, sizeof(cmd),
	         "test -f %s/truth.json || { rm -rf %s; mkdir -p %s/e2e/sessions && "
	         "%s/bin/handeye simulate %s %s --duration %d --fps 30 > /dev/null; }",
	         dir, dir, b, b, dir, opts, duration_s);
	if (system(cmd) != 0) {
		fprintf(stderr, "bench_daemon: cannot simulate %s\n", dir);
		return -1;
	}
	return 0;
}

/* 1 if part is asked for on the command line (or nothing is). */
/* Reads n numbers following "key": [ in a JSON file (the truth's flat arrays). */
static int json_array(const char *path, const char *key, double *v, int n)
{
	char buf[8192], pat[80];
	FILE *f = fopen(path, "r");
	if (!f) {
		return -1;
	}
	size_t len = fread(buf, 1, sizeof(buf) - 1, f);
	fclose(f);
	buf[len] = '\0';
	snprintf(pat, sizeof(pat), "\"%s\":", key);
	char *p = strstr(buf, pat);
	if (!p) {
		return -1;
	}
	p += strlen(pat);
	for (int i = 0; i < n; i++) {
		p += strspn(p, " \t\r\n[,");
		char *end;
		v[i] = strtod(p, &end);
		if (end == p) {
			return -1;
		}
		p = end;
	}
	return 0;
}

/* Angle between two unit quaternions [w x y z], degrees. */
static double quat_angle_deg(const double *a, const double *b)
{
	double d = fabs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]);
	return 2 * acos(fmin(1.0, d)) * 180 / M_PI;
}

#define REAL_ROT_DEG 1.0
#define REAL_MM 10.0
#define REAL_OFFSET_MS 10.0
#define REAL_FRAMES 0.9

/* The shared real session through the daemon, against its truth.json. */
static int measure_real(int port, int trk)
{
	const char *real = getenv("HE_REAL_SESSION"); /* as test_sfm and bench_sfm */
	real = real ? real : "../shared/data/tum-fr1-rpy-first-half";
	char truth[300], cam[700], line[256];
	double q[4], t[3], d, first = 0, last = 0;
	int frames = 0;
	snprintf(truth, sizeof(truth), "%s/truth.json", real);
	if (json_array(truth, "q_marker_camera", q, 4) < 0 ||
	    json_array(truth, "t_marker_camera_m", t, 3) < 0 ||
	    json_array(truth, "time_offset_s", &d, 1) < 0) {
		printf("| real session: %s not readable: skipped | | | |\n", truth);
		return 0;
	}
	snprintf(cam, sizeof(cam), "%s/rgb.txt", real);
	FILE *f = fopen(cam, "r");
	if (!f) {
		return 1;
	}
	while (fgets(line, sizeof(line), f)) {
		double ts;
		if (line[0] != '#' && sscanf(line, "%lf", &ts) == 1) {
			first = frames++ ? first : ts;
			last = ts;
		}
	}
	fclose(f);
	/* calibrate now as the session ends, over all of it */
	struct run_in in = {.capture_s = last - first + 1.0,
	                    .window_s = last - first + 0.5,
	                    .floor_latency_s = FLOOR_LATENCY_S};
	struct run_out o = {0};
	snprintf(cam, sizeof(cam), "source = replay:%s", real);
	if (measure("real session (TUM fr1-rpy, replay)", real, cam, port, trk, &in, &o) != 0) {
		return 1;
	}
	if (!o.got) {
		printf("| real session: no result | | | MISSED |\n");
		return 1;
	}
	double rot = quat_angle_deg(o.res.q_marker_camera, q);
	double mm = 1000 * sqrt(pow(o.res.t_marker_camera_m[0] - t[0], 2) +
	                        pow(o.res.t_marker_camera_m[1] - t[1], 2) +
	                        pow(o.res.t_marker_camera_m[2] - t[2], 2));
	double dms = 1000 * fabs(o.res.time_offset_s - d);
	double frac = o.res.frames_used ? (double)o.res.frames_registered / o.res.frames_used : 0;
	int ok_status = !strcmp(o.status, "ok");
	printf("| real session: status | %s | ok | %s |\n", o.status, ok_status ? "ok" : "MISSED");
	printf("| real session: frames kept of the session's %d (beyond keep_fps while fast: %lld) "
	       "| %d | | |\n",
	       frames, (long long)o.frames_kept_fast, o.res.frames_used);
	printf("| real session: frames in the solve, of those kept | %.1f %% | >= %.0f %% | %s |\n",
	       100 * frac, 100 * REAL_FRAMES, frac >= REAL_FRAMES ? "ok" : "MISSED");
	printf("| real session: X rotation from truth.json (sigma %.3f deg) | %.3f deg | <= %.1f "
	       "deg | %s |\n",
	       o.res.sigma_rot_deg, rot, REAL_ROT_DEG, rot <= REAL_ROT_DEG ? "ok" : "MISSED");
	printf("| real session: X translation from truth.json (sigma %.1f mm) | %.1f mm | <= %.0f "
	       "mm | %s |\n",
	       o.res.sigma_trans_mm, mm, REAL_MM, mm <= REAL_MM ? "ok" : "MISSED");
	printf("| real session: time offset from truth.json | %.1f ms | <= %.0f ms | %s |\n", dms,
	       REAL_OFFSET_MS, dms <= REAL_OFFSET_MS ? "ok" : "MISSED");
	fflush(stdout);
	return !(o.ok && ok_status && frac >= REAL_FRAMES && rot <= REAL_ROT_DEG && mm <= REAL_MM &&
	         dms <= REAL_OFFSET_MS);
}

static int wanted(int argc, char **argv, const char *part)
{
	for (int a = 1; a < argc; a++) {
		if (!strcmp(argv[a], part)) {
			return 1;
		}
	}
	return argc < 2;
}

int main(int argc, char **argv)
{
	char session[256], rec[300], cam[700];
	const char *b = bdir();
	int port = 21000 + getpid() % 1000, trk = 23000 + getpid() % 1000, rc = 0;
	struct run_out o = {0};
	struct run_in in = {.capture_s = CAPTURE_S,
	                    .window_s = WINDOW_S,
	                    .floor_latency_s = FLOOR_LATENCY_S,
	                    .calibration = "",
	                    .track_floor = 1};
	snprintf(session, sizeof(session), "%s/e2e/sessions/bench24", b);
	if (system("ip route add 224.0.0.0/4 dev lo 2>/dev/null; true") != 0) {
		return 1;
	}
	if (simulate(session, "--seed 3", SESSION_S) < 0) {
		return 1;
	}
	printf("| measure | value | floor | |\n|---|---|---|---|\n");
	if (wanted(argc, argv, "replay")) {
		snprintf(cam, sizeof(cam), "source = replay:%s", session);
		rc |= measure("replay (PNG, gray ring)", session, cam, port, trk, &in, &o) || !o.ok;
	}
	if (wanted(argc, argv, "busy")) {
		/* the same with another process keeping one core busy */
		struct run_in bi = in;
		bi.busy_core = 1;
		bi.floor_latency_s = FLOOR_LATENCY_BUSY_S;
		bi.track_floor = 0;
		snprintf(cam, sizeof(cam), "source = replay:%s", session);
		rc |= measure("replay, one core kept busy", session, cam, port + 3, trk + 3, &bi,
		              &o) ||
		      !o.ok;
	}
	if (wanted(argc, argv, "peer")) {
		/* the peer: the same without pipelining (the window tracked after the command) */
		struct run_in pi = in;
		pi.calibration = "pipeline = 0\\n";
		pi.floor_latency_s = 0;
		pi.track_floor = 0;
		snprintf(cam, sizeof(cam), "source = replay:%s", session);
		rc |= measure("peer: replay, pipeline = 0", session, cam, port + 4, trk + 4, &pi,
		              &o) ||
		      !o.ok;
	}
	if (wanted(argc, argv, "still")) {
		char still[256];
		snprintf(still, sizeof(still), "%s/e2e/sessions/bench_still", b);
		if (simulate(still, "--seed 4 --hold", STILL_S) < 0) {
			return 1;
		}
		rc |= measure_still(still, STILL_S, port + 5, trk + 5);
	}
	if (wanted(argc, argv, "mjpeg")) {
		snprintf(rec, sizeof(rec), "%s/e2e/bench24_mjpg.rec", b);
		if (write_mjpeg_rec(session, rec) < 0) {
			fprintf(stderr, "bench_daemon: cannot write %s\n", rec);
			return 1;
		}
		snprintf(cam, sizeof(cam),
		         "source = v4l2-fake:%s\\nformat = MJPG\\ndecode = deferred", rec);
		rc |= measure("MJPEG (v4l2-fake, decode deferred)", session, cam, port + 1, trk + 1,
		              &in, &o) ||
		      !o.ok;
	}
	if (wanted(argc, argv, "decode")) {
		rc |= measure_decode();
	}
	if (wanted(argc, argv, "real")) {
		rc |= measure_real(port + 2, trk + 2);
	}
	return rc;
}

/*
 * bench_daemon.c: the running daemon, measured from outside like a client.
 * Starts build/bin/handeyed on a simulated 24 s session (camera replay
 * backend, the tracker.pcap sent over UDP by `handeye replay`, LCM on
 * loopback), sends "calibrate now" for a 20 s window at t = 21 s and
 * measures: latency from the command to the published result (floor
 * < 15 s), camera frames dropped by the daemon during the solve (floor 0),
 * and the daemon's resident memory (VmRSS now, VmHWM peak). Prints a table.
 */
#include <errno.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "daemon/pub.h"

#define WINDOW_S 20.0
#define SESSION_S 24
#define FLOOR_LATENCY_S 15.0
#define CAPTURE_S 21
#define RESULT_TIMEOUT_S 180.0

static const char *bdir(void)
{
	const char *b = getenv("B");
	return b ? b : "build";
}

/* Starts argv in the background; its pid. */
static pid_t spawn(char *const argv[], const char *log)
{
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

int main(void)
{
	char session[256], conf[300], cmd[4096], log[300], url[128], pcap[300];
	const char *b = bdir();
	int port = 21000 + getpid() % 1000, trk = 23000 + getpid() % 1000;
	snprintf(session, sizeof(session), "%s/e2e/sessions/bench24", b);
	snprintf(url, sizeof(url), "udpm://239.255.76.67:%d?ttl=0", port);
	if (system("ip route add 224.0.0.0/4 dev lo 2>/dev/null; true") != 0) {
		return 1;
	}
	snprintf(cmd, sizeof(cmd),
	         "test -f %s/truth.json || { rm -rf %s; mkdir -p %s/e2e/sessions && "
	         "%s/bin/handeye simulate %s --seed 3 --duration %d --fps 30 > /dev/null; }",
	         session, session, b, b, session, SESSION_S);
	if (system(cmd) != 0) {
		fprintf(stderr, "bench_daemon: cannot simulate %s\n", session);
		return 1;
	}
	snprintf(conf, sizeof(conf), "%s/e2e/bench_daemon.conf", b);
	snprintf(cmd, sizeof(cmd),
	         "mkdir -p %s/e2e/bench_state && printf '[camera]\\nsource = replay:%s\\n"
	         "intrinsics = %s/camera.yaml\\n[tracker]\\nport = %d\\nbind = 127.0.0.1\\n"
	         "[lcm]\\nurl = %s\\n[calibration]\\nstate_dir = %s/e2e/bench_state\\n"
	         "time_offset_range_s = 1.0\\nsfm_threads = 2\\n' > %s",
	         b, session, session, trk, url, b, conf);
	if (system(cmd) != 0) {
		return 1;
	}
	char daemon[300], tool[300], to[64];
	snprintf(daemon, sizeof(daemon), "%s/bin/handeyed", b);
	snprintf(tool, sizeof(tool), "%s/bin/handeye", b);
	snprintf(pcap, sizeof(pcap), "%s/tracker.pcap", session);
	snprintf(to, sizeof(to), "127.0.0.1:%d", trk);
	snprintf(log, sizeof(log), "%s/e2e/bench_daemon.log", b);
	char *dargv[] = {daemon, "-c", conf, NULL};
	char *rargv[] = {tool, "replay", pcap, "--to", to, NULL};
	pid_t d = spawn(dargv, log);
	pid_t r = spawn(rargv, "/dev/null");

	struct pub *p;
	char err[256];
	struct pub_channels ch = {"HANDEYE_COMMAND", "HANDEYE_RESULT", "HANDEYE_STATUS"};
	if (pub_open(url, &ch, 1, &p, err, sizeof(err)) < 0) {
		fprintf(stderr, "bench_daemon: %s\n", err);
		return 1;
	}
	sleep(CAPTURE_S);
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
	                       .window_s = WINDOW_S};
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
	if (got == 1) {
		snprintf(status, sizeof(status), "%s", res->status);
		solve_ms = res->elapsed_ms;
		frames = res->frames_used;
	}
	if (wait_message(p, 0, "", 3.0, NULL, &st) == 2) {
		drops1 = st->drops[0];
	}
	double rss = vm_mib(d, "VmRSS"), hwm = vm_mib(d, "VmHWM");
	kill(d, SIGTERM);
	kill(r, SIGTERM);
	waitpid(d, NULL, 0);
	waitpid(r, NULL, 0);
	pub_close(p);

	int ok_lat = got == 1 && latency < FLOOR_LATENCY_S;
	int ok_drop = drops0 >= 0 && drops1 == drops0;
	printf("| measure | value | floor | |\n|---|---|---|---|\n");
	printf("| calibrate now -> HANDEYE_RESULT, %.0f s window (%d frames), status %s | %.2f s | "
	       "< %.0f s | %s |\n",
	       WINDOW_S, frames, status, latency, FLOOR_LATENCY_S, ok_lat ? "ok" : "MISSED");
	printf("| of which SfM + hand-eye in the worker | %.2f s | | |\n", solve_ms / 1000.0);
	printf("| daemon CPU time (all threads) meanwhile; machine load average | %.1f s; %.1f | | "
	       "|\n",
	       cpu, load);
	printf("| camera frames dropped by the daemon during the solve | %lld | 0 | %s |\n",
	       (long long)(drops1 - drops0), ok_drop ? "ok" : "MISSED");
	printf("| resident memory before / after the solve (VmRSS) | %.0f / %.0f MiB | | |\n",
	       rss_before, rss);
	printf("| peak resident memory (VmHWM) | %.0f MiB | | |\n", hwm);
	return ok_lat && ok_drop ? 0 : 1;
}

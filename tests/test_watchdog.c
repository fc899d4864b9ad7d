/*
 * test_watchdog.c: the systemd watchdog guards handeyed, not its devices.
 * The real build/bin/handeyed runs under a notify socket of the test's own,
 * with a replay camera, a DTrack tracker on a UDP port that this test feeds
 * (or leaves silent), LCM over udpm on loopback, and a stored calibration in
 * its state directory. Three daemons run side by side for 75 s:
 *  - silent:   the tracker sends 5 s, is silent for 60 s, then comes back;
 *  - occluded: the tracker sends frames without the configured body for 60 s;
 *  - ended:    the replay camera ends after 8 s, the tracker keeps sending.
 * Each must send WATCHDOG=1 at least every WatchdogSec/2 (5 s of the unit's
 * 10 s) all along, keep its PID, keep the stored calibration valid in every
 * HANDEYE_STATUS, report the stream's state ("silent", "occluded", "ended"),
 * and, once the tracker is back, run a "calibrate now" (answered with a
 * calibration, not a refusal) without a restart. (A solve past solve_hang_s
 * stopping the watchdog: tests/e2e/daemon_hostile.sh, on a real session.)
 */
#include <arpa/inet.h>
#include <check.h>
#include <errno.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "daemon/persist.h"
#include "daemon/pub.h"
#include "drivers/dtrack.h"
#include "drivers/imgconv.h"

#define IMG_W 64
#define IMG_H 48
#define CAM_FPS 10
#define TRK_HZ 50
#define RUN_S 75.0
#define GAP_FROM 5.0 /* the tracker's trouble: [GAP_FROM, GAP_TO) */
#define GAP_TO 65.0
#define CAM_SHORT_S 8.0
#define WATCHDOG_SEC 10.0
#define N_DAEMONS 3

enum { SILENT, OCCLUDED, ENDED };
static const char *const names[N_DAEMONS] = {"silent", "occluded", "ended"};

static const char *bdir(void)
{
	const char *b = getenv("B");
	return b ? b : "build";
}

static double now_s(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* Writes dir/rgb/NNNN.png and dir/rgb.txt: a moving texture for dur seconds. */
static void make_frames(const char *dir, double dur, int fps)
{
	char path[600];
	uint8_t img[IMG_W * IMG_H];
	snprintf(path, sizeof(path), "%s/rgb", dir);
	ck_assert_int_eq(mkdir(dir, 0755) == 0 || errno == EEXIST, 1);
	ck_assert_int_eq(mkdir(path, 0755), 0);
	snprintf(path, sizeof(path), "%s/rgb.txt", dir);
	FILE *list = fopen(path, "w");
	ck_assert_ptr_nonnull(list);
	for (int i = 0; i < (int)(dur * fps); i++) {
		for (int y = 0; y < IMG_H; y++) {
			for (int x = 0; x < IMG_W; x++) {
				img[y * IMG_W + x] =
				    (uint8_t)(128 + 100 * sin(0.3 * (x + i) + 0.2 * y));
			}
		}
		snprintf(path, sizeof(path), "%s/rgb/%04d.png", dir, i);
		ck_assert_int_eq(imgconv_png_write_gray(path, img, IMG_W, IMG_H, IMG_W, 1), 0);
		fprintf(list, "%.6f rgb/%04d.png\n", 100.0 + (double)i / fps, i);
	}
	fclose(list);
}

/* A plausible stored calibration in state_dir (reloaded at start). */
static void seed_calibration(const char *state_dir)
{
	struct st_calib c;
	char err[256];
	memset(&c, 0, sizeof(c));
	c.r.status = HE_STATUS_OK;
	snprintf(c.r.method, sizeof(c.r.method), "joint");
	for (int i = 0; i < 4; i++) {
		c.r.T_marker_camera[i][i] = 1.0;
	}
	c.r.T_marker_camera[2][3] = c.r.t_marker_camera_m[2] = 0.25;
	c.r.q_marker_camera[0] = 1.0;
	c.r.scale_m_per_eye_unit = 0.01;
	c.r.sigma_rot_deg = 0.05;
	c.r.sigma_trans_mm = 0.5;
	c.r.pairs_used = 100;
	c.utime = pub_utime_now() - 60000000;
	c.command_seq = 1;
	snprintf(c.command_sender, sizeof(c.command_sender), "test_watchdog");
	ck_assert_int_eq(mkdir(state_dir, 0750), 0);
	ck_assert_msg(persist_save(state_dir, &c, err, sizeof(err)) == 0, "%s", err);
}

struct daemon {
	handeye_status_t last; /* scalars of the newest status (strings not kept) */
	pid_t pid;
	int notify_fd, trk_port;
	char url[80];
	struct pub *lcm;
	double last_watchdog, max_gap;
	int watchdogs;
	int statuses, invalid, state_seen, ok_after;
	int answered, refused;
	int64_t seq;
};

/* Starts one daemon; camera frames from cam_dir, its own port, LCM and state. */
static void start(struct daemon *d, const char *dir, const char *name, const char *cam_dir,
                  int port, int fps, int keep, const char *extra)
{
	char conf[700], sock[100], sdir[700], daemon[300], err[256];
	snprintf(sdir, sizeof(sdir), "%s/%s-state", dir, name);
	seed_calibration(sdir);
	snprintf(d->url, sizeof(d->url), "udpm://239.255.76.67:%d?ttl=0", port + 1);
	snprintf(conf, sizeof(conf), "%s/%s.conf", dir, name);
	FILE *f = fopen(conf, "w");
	ck_assert_ptr_nonnull(f);
	fprintf(f,
	        "[camera]\nsource = replay:%s\nwidth = %d\nheight = %d\nfps = %d\nkeep_fps = %d\n"
	        "[tracker]\nsource = dtrack\nport = %d\nbind = 127.0.0.1\nrate_hz = %d\n"
	        "[lcm]\nurl = %s\nstatus_hz = 2\ncommand_rate = 10\n"
	        "[calibration]\nstate_dir = %s\nmin_window_s = 3\n"
	        "[daemon]\nstream_timeout_s = 1\n%s",
	        cam_dir, IMG_W, IMG_H, fps, keep, port, TRK_HZ, d->url, sdir, extra);
	fclose(f);
	struct sockaddr_un sa = {.sun_family = AF_UNIX};
	snprintf(sock, sizeof(sock), "%s/%s.notify", dir, name);
	snprintf(sa.sun_path, sizeof(sa.sun_path), "%s", sock);
	d->notify_fd = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
	ck_assert_int_eq(bind(d->notify_fd, (struct sockaddr *)&sa, sizeof(sa)), 0);
	struct pub_channels ch = {"HANDEYE_COMMAND", "HANDEYE_RESULT", "HANDEYE_STATUS"};
	ck_assert_msg(pub_open(d->url, &ch, 1, &d->lcm, err, sizeof(err)) == 0, "%s", err);
	d->trk_port = port;
	snprintf(daemon, sizeof(daemon), "%s/bin/handeyed", bdir());
	d->pid = fork();
	if (d->pid == 0) {
		char usec[32];
		snprintf(usec, sizeof(usec), "%.0f", WATCHDOG_SEC * 1e6);
		setenv("NOTIFY_SOCKET", sock, 1);
		setenv("WATCHDOG_USEC", usec, 1);
		if (!freopen("/dev/null", "w", stdout)) {
			_exit(127);
		}
		execl(daemon, daemon, "-c", conf, (char *)NULL);
		_exit(127);
	}
	ck_assert_int_gt(d->pid, 0);
}

/* One DTrack frame to the daemon's port: body 0 turned by angle (rad) about z, or only body 1. */
static void send_pose(int fd, int port, uint32_t frame, double t, int body, double a)
{
	struct dtrack_frame f;
	char dgram[2048];
	dtrack_frame_init(&f);
	f.has_fr = 1;
	f.frame = frame;
	f.has_ts = 1;
	f.ts = 40000.0 + t;
	f.n_bodies = 1;
	f.has_6d = 1;
	struct dtrack_body *b = &f.bodies[0];
	memset(b, 0, sizeof(*b));
	b->id = body;
	b->quality = 1.0;
	double c = cos(a), s = sin(a);
	b->pos_mm[0] = 50.0 * sin(0.5 * t);
	b->pos_mm[1] = 30.0 * cos(0.7 * t);
	b->pos_mm[2] = 1000.0;
	b->R[0] = c, b->R[1] = -s, b->R[3] = s, b->R[4] = c, b->R[8] = 1.0;
	int len = dtrack_format(&f, dgram, sizeof(dgram));
	ck_assert_int_gt(len, 0);
	struct sockaddr_in sa = {.sin_family = AF_INET, .sin_port = htons((uint16_t)port)};
	sa.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
	(void)sendto(fd, dgram, (size_t)len, 0, (struct sockaddr *)&sa, sizeof(sa));
}

/* send_pose with a slow swing (at most 31 deg/s). */
static void send_frame(int fd, int port, uint32_t frame, double t, int body)
{
	send_pose(fd, port, frame, t, body, 0.6 * sin(0.9 * t));
}

/* Reads what the daemon said on its notify socket and over LCM. */
static void collect(struct daemon *d, double t, const char *trouble_state, int which)
{
	char buf[1024];
	ssize_t k;
	while ((k = recv(d->notify_fd, buf, sizeof(buf) - 1, 0)) > 0) {
		buf[k] = '\0';
		if (strstr(buf, "WATCHDOG=1")) {
			if (d->watchdogs++ > 0 && t - d->last_watchdog > d->max_gap) {
				d->max_gap = t - d->last_watchdog;
			}
			d->last_watchdog = t;
		}
	}
	(void)pub_handle(d->lcm, 0);
	handeye_status_t *s;
	while (pub_take_status(d->lcm, &s)) {
		d->statuses++;
		d->last = *s;
		d->invalid += !s->calibration_valid;
		int stream = which == ENDED ? 0 : 1;
		if (!strcmp(s->stream_state[stream], trouble_state)) {
			d->state_seen++;
		}
		if (t > GAP_TO + 3 && which != ENDED && !strcmp(s->stream_state[1], "ok")) {
			d->ok_after++;
		}
		(void)pub_handle(d->lcm, 0);
	}
	handeye_result_t *r;
	while (pub_take_result(d->lcm, &r)) {
		if (r->command_seq == d->seq && d->seq) {
			d->answered++;
			d->refused += !strcmp(r->kind, "refused");
		}
		(void)pub_handle(d->lcm, 0);
	}
}

/* Sends "calibrate now" (3 s window) to a daemon. */
static void calibrate(struct daemon *d)
{
	d->seq = pub_utime_now();
	handeye_command_t m = {.utime = d->seq,
	                       .seq = d->seq,
	                       .sender = (char *)"test_watchdog",
	                       .action = HANDEYE_COMMAND_T_CALIBRATE,
	                       .window_s = 3.0};
	ck_assert_int_eq(pub_command(d->lcm, &m), 0);
}

static void setup_route(void)
{
	int rc = system("ip route add 224.0.0.0/4 dev lo 2>/dev/null || "
	                "ip route show 224.0.0.0/4 | grep -q lo");
	(void)rc;
}

START_TEST(devices_never_stop_the_watchdog)
{
	char dir[] = "/tmp/test_watchdog.XXXXXX", cam_long[600], cam_short[600];
	ck_assert_ptr_nonnull(mkdtemp(dir));
	setup_route();
	snprintf(cam_long, sizeof(cam_long), "%s/cam-long", dir);
	snprintf(cam_short, sizeof(cam_short), "%s/cam-short", dir);
	make_frames(cam_long, RUN_S + 10, CAM_FPS);
	make_frames(cam_short, CAM_SHORT_S, CAM_FPS);
	int base = 21000 + (int)(getpid() % 500) * 8;
	struct daemon d[N_DAEMONS];
	memset(d, 0, sizeof(d));
	for (int i = 0; i < N_DAEMONS; i++) {
		start(&d[i], dir, names[i], i == ENDED ? cam_short : cam_long, base + 2 * i,
		      CAM_FPS, CAM_FPS, "");
	}
	int fd = socket(AF_INET, SOCK_DGRAM, 0);
	ck_assert_int_ge(fd, 0);
	double t0 = now_s(), next = 0;
	uint32_t frame = 0;
	int calibrated = 0;
	while (now_s() - t0 < RUN_S + 15) {
		double t = now_s() - t0;
		if (t >= next && t < RUN_S) {
			int gap = t >= GAP_FROM && t < GAP_TO;
			frame++;
			if (!gap) {
				send_frame(fd, d[SILENT].trk_port, frame, t, 0);
			}
			send_frame(fd, d[OCCLUDED].trk_port, frame, t, gap ? 1 : 0);
			send_frame(fd, d[ENDED].trk_port, frame, t, 0);
			next += 1.0 / TRK_HZ;
		}
		if (!calibrated && t > RUN_S - 4) {
			calibrate(&d[SILENT]);
			calibrate(&d[OCCLUDED]);
			calibrated = 1;
		}
		for (int i = 0; i < N_DAEMONS; i++) {
			collect(&d[i], t,
			        i == SILENT     ? "silent"
			        : i == OCCLUDED ? "occluded"
			                        : "ended",
			        i);
		}
		if (calibrated && d[SILENT].answered && d[OCCLUDED].answered) {
			break;
		}
		usleep(2000);
	}
	double end = now_s() - t0;
	for (int i = 0; i < N_DAEMONS; i++) {
		int status;
		ck_assert_msg(waitpid(d[i].pid, &status, WNOHANG) == 0, "%s: handeyed exited",
		              names[i]);
		double tail = end - d[i].last_watchdog;
		ck_assert_msg(d[i].watchdogs > 100, "%s: %d WATCHDOG=1", names[i], d[i].watchdogs);
		ck_assert_msg(d[i].max_gap <= WATCHDOG_SEC / 2 && tail <= WATCHDOG_SEC / 2,
		              "%s: WATCHDOG=1 gap %.1f s (last %.1f s ago)", names[i], d[i].max_gap,
		              tail);
		ck_assert_msg(d[i].statuses > 100 && d[i].invalid == 0,
		              "%s: %d statuses, %d without the valid calibration", names[i],
		              d[i].statuses, d[i].invalid);
		ck_assert_msg(d[i].state_seen > 60, "%s: the state was reported %d times", names[i],
		              d[i].state_seen);
		if (i != ENDED) {
			ck_assert_msg(d[i].ok_after > 0, "%s: the tracker did not come back",
			              names[i]);
			ck_assert_msg(
			    d[i].answered == 1 && d[i].refused == 0,
			    "%s: calibrate now after the tracker returned: %d answers, %d "
			    "refused",
			    names[i], d[i].answered, d[i].refused);
		}
		kill(d[i].pid, SIGTERM);
		ck_assert_int_eq(waitpid(d[i].pid, &status, 0), d[i].pid);
		ck_assert(WIFEXITED(status) && WEXITSTATUS(status) == 0);
		pub_close(d[i].lcm);
		close(d[i].notify_fd);
	}
	close(fd);
	char cmd[700];
	snprintf(cmd, sizeof(cmd), "rm -rf '%s'", dir);
	ck_assert_int_eq(system(cmd), 0);
}
END_TEST

/*
 * Fast motion keeps more frames: 30 fps from the camera, keep_fps 15; while
 * the tracker turns at 120 deg/s (8 deg between frames kept at 15 fps, more
 * than fast_step_deg = 3) the daemon keeps every frame, and says so in
 * status_t; at 20 deg/s it keeps 15 again.
 */
START_TEST(fast_motion_keeps_more_frames)
{
	char dir[] = "/tmp/test_watchdog.XXXXXX", cam[600];
	ck_assert_ptr_nonnull(mkdtemp(dir));
	setup_route();
	snprintf(cam, sizeof(cam), "%s/cam", dir);
	make_frames(cam, 30, 30);
	struct daemon d;
	memset(&d, 0, sizeof(d));
	start(&d, dir, "fast", cam, 24000 + (int)(getpid() % 500) * 4, 30, 15,
	      "[camera]\nfast_keep_fps = 30\nfast_step_deg = 3\n");
	int fd = socket(AF_INET, SOCK_DGRAM, 0);
	double t0 = now_s(), next = 0, angle = 0;
	uint32_t frame = 0;
	double slow_rate = 0, fast_rate = 0, slow_after = 0;
	int n_slow = 0, n_fast = 0, n_after = 0;
	int64_t fast_kept_slow = -1;
	while (now_s() - t0 < 22) {
		double t = now_s() - t0;
		int fast = t >= 8 && t < 16;
		if (t >= next) {
			angle += (fast ? 120.0 : 20.0) * M_PI / 180.0 / TRK_HZ;
			send_pose(fd, d.trk_port, ++frame, t, 0, angle);
			next += 1.0 / TRK_HZ;
		}
		int before = d.statuses;
		collect(&d, t, "none", SILENT);
		if (d.statuses > before) {
			if (t > 4 && t < 8) {
				slow_rate += d.last.rate_hz[0], n_slow++;
				fast_kept_slow = d.last.frames_kept_fast;
			} else if (t > 11 && t < 16) {
				fast_rate += d.last.rate_hz[0], n_fast++;
				ck_assert_msg(d.last.keep_fps_now > 29,
				              "keeping %.1f fps at 120 deg/s", d.last.keep_fps_now);
			} else if (t > 19) {
				slow_after += d.last.rate_hz[0], n_after++;
			}
		}
		usleep(2000);
	}
	ck_assert_int_gt(n_slow, 3);
	ck_assert_int_gt(n_fast, 3);
	ck_assert_int_gt(n_after, 1);
	slow_rate /= n_slow, fast_rate /= n_fast, slow_after /= n_after;
	ck_assert_msg(slow_rate > 12 && slow_rate < 18, "slow: %.1f fps kept", slow_rate);
	ck_assert_msg(fast_rate > 25, "fast: %.1f fps kept", fast_rate);
	ck_assert_msg(slow_after < 18, "slow again: %.1f fps kept", slow_after);
	ck_assert_msg(fast_kept_slow < 5, "%lld frames kept fast while slow",
	              (long long)fast_kept_slow);
	ck_assert_msg(d.last.frames_kept_fast > 80, "%lld frames kept fast",
	              (long long)d.last.frames_kept_fast);
	kill(d.pid, SIGTERM);
	int status;
	ck_assert_int_eq(waitpid(d.pid, &status, 0), d.pid);
	pub_close(d.lcm);
	close(d.notify_fd);
	close(fd);
	char cmd[700];
	snprintf(cmd, sizeof(cmd), "rm -rf '%s'", dir);
	ck_assert_int_eq(system(cmd), 0);
}
END_TEST

static Suite *watchdog_suite(void)
{
	Suite *s = suite_create("watchdog");
	TCase *tc = tcase_create("watchdog");
	tcase_set_timeout(tc, 180);
	tcase_add_test(tc, devices_never_stop_the_watchdog);
	tcase_add_test(tc, fast_motion_keeps_more_frames);
	suite_add_tcase(s, tc);
	return s;
}

int main(void)
{
	SRunner *sr = srunner_create(watchdog_suite());
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int nf = srunner_ntests_failed(sr);
	srunner_free(sr);
	return nf == 0 ? EXIT_SUCCESS : EXIT_FAILURE;
}

/*
 * test_systemd.c: handeyed under systemd's rules.
 *  - systemd/handeyed.service: `systemd-analyze security --offline=yes`
 *    exposure <= 2.0 (systemd-timesyncd scores 2.3), and the settings the
 *    issue asks for (Type=notify, WatchdogSec, Restart=on-failure, the
 *    sysusers user, StateDirectory, DevicePolicy=closed + DeviceAllow for
 *    video4linux/tty/hidraw/usb, IPAddressDeny=any + IPAddressAllow=localhost);
 *  - the sd_notify protocol of the real build/bin/handeyed, read from our
 *    own NOTIFY_SOCKET while it runs on a tiny generated recording (replay
 *    camera, pcap tracker, LCM memq://): READY=1 first, WATCHDOG=1 while both
 *    streams deliver and still once they stopped (the watchdog guards the
 *    daemon, not its devices; STATUS says the camera replay ended),
 *    RELOADING=1 + READY=1 on SIGHUP, STOPPING=1 and exit 0 on SIGTERM.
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

#include "drivers/dtrack.h"
#include "drivers/imgconv.h"
#include "drivers/pcapfile.h"

#define EXPOSURE_FLOOR 2.0
#define REC_S 3.0 /* length of the generated recording */
#define CAM_FPS 30
#define TRK_HZ 60
#define IMG_W 64
#define IMG_H 48
#define STREAM_TIMEOUT_S 1.0
#define STATUS_HZ 4

static const char *bdir(void)
{
	const char *b = getenv("B");
	return b ? b : "build";
}

START_TEST(security_exposure)
{
	char line[512];
	double level = -1;
	FILE *p =
	    popen("systemd-analyze security --offline=yes systemd/handeyed.service 2>&1", "r");
	ck_assert_ptr_nonnull(p);
	int unsupported = 0;
	while (fgets(line, sizeof(line), p)) {
		const char *k = strstr(line, "Overall exposure level for handeyed.service: ");
		if (k) {
			level = strtod(k + strlen("Overall exposure level for handeyed.service: "),
			               NULL);
		}
		if (strstr(line, "unrecognized option") || strstr(line, "Unknown command")) {
			unsupported = 1;
		}
	}
	pclose(p);
	if (unsupported) {
		fprintf(stderr, "systemd-analyze here has no --offline: exposure not checked\n");
		return;
	}
	ck_assert_msg(level >= 0, "no exposure level printed");
	ck_assert_msg(level <= EXPOSURE_FLOOR, "exposure %.1f > %.1f", level, EXPOSURE_FLOOR);
}
END_TEST

/* 1 if the unit file has this exact line. */
static int unit_has(const char *want)
{
	char line[512];
	int found = 0;
	FILE *f = fopen("systemd/handeyed.service", "r");
	ck_assert_ptr_nonnull(f);
	while (fgets(line, sizeof(line), f)) {
		line[strcspn(line, "\n")] = '\0';
		found |= !strcmp(line, want);
	}
	fclose(f);
	return found;
}

START_TEST(unit_settings)
{
	static const char *const want[] = {
	    "Type=notify",
	    "WatchdogSec=10",
	    "Wants=network-online.target", /* the DTrack controller is on the network */
	    "After=network-online.target systemd-udevd.service",
	    "Restart=on-failure",
	    "User=handeyed",
	    "StateDirectory=handeyed",
	    "DevicePolicy=closed",
	    "DeviceAllow=char-video4linux rw",
	    "DeviceAllow=char-ttyUSB rw",
	    "DeviceAllow=char-hidraw rw",
	    "DeviceAllow=char-usb_device rw",
	    "IPAddressDeny=any",
	    "IPAddressAllow=localhost",
	    "NoNewPrivileges=yes",
	    "CapabilityBoundingSet=",
	};
	for (size_t i = 0; i < sizeof(want) / sizeof(want[0]); i++) {
		ck_assert_msg(unit_has(want[i]), "unit lacks '%s'", want[i]);
	}
	/* the sysusers snippet makes the user the unit runs as */
	char line[256];
	FILE *f = fopen("systemd/handeyed.sysusers", "r");
	ck_assert_ptr_nonnull(f);
	int user = 0;
	while (fgets(line, sizeof(line), f)) {
		user |= !strncmp(line, "u handeyed ", 11);
	}
	fclose(f);
	ck_assert(user);
}
END_TEST

/* Writes the recording: frames (textured, moving) + rgb.txt, and tracker.pcap. */
static void make_recording(const char *dir)
{
	char path[512];
	uint8_t img[IMG_W * IMG_H];
	snprintf(path, sizeof(path), "%s/rgb", dir);
	ck_assert_int_eq(mkdir(path, 0755), 0);
	snprintf(path, sizeof(path), "%s/rgb.txt", dir);
	FILE *list = fopen(path, "w");
	ck_assert_ptr_nonnull(list);
	fprintf(list, "# test_systemd: generated frames\n");
	int n = (int)(REC_S * CAM_FPS);
	for (int i = 0; i < n; i++) {
		for (int y = 0; y < IMG_H; y++) {
			for (int x = 0; x < IMG_W; x++) {
				img[y * IMG_W + x] =
				    (uint8_t)(128 + 100 * sin(0.3 * (x + i) + 0.2 * y));
			}
		}
		snprintf(path, sizeof(path), "%s/rgb/%04d.png", dir, i);
		ck_assert_int_eq(imgconv_png_write_gray(path, img, IMG_W, IMG_H, IMG_W, 1), 0);
		fprintf(list, "%.6f rgb/%04d.png\n", 100.0 + (double)i / CAM_FPS, i);
	}
	fclose(list);
	char err[256];
	snprintf(path, sizeof(path), "%s/tracker.pcap", dir);
	pcapw *w = pcapw_open(path, err, sizeof(err));
	ck_assert_msg(w != NULL, "%s", err);
	char dgram[2048];
	for (int i = 0; i < (int)(REC_S * TRK_HZ); i++) {
		struct dtrack_frame f;
		dtrack_frame_init(&f);
		f.has_fr = 1;
		f.frame = (uint32_t)i;
		f.has_ts = 1;
		f.ts = 40000.0 + (double)i / TRK_HZ;
		f.n_bodies = 1;
		f.has_6d = 1;
		struct dtrack_body *b = &f.bodies[0];
		memset(b, 0, sizeof(*b));
		b->quality = 1.0;
		b->pos_mm[0] = 10.0 * i;
		b->R[0] = b->R[4] = b->R[8] = 1.0;
		int len = dtrack_format(&f, dgram, sizeof(dgram));
		ck_assert_int_gt(len, 0);
		struct timespec ts = {1767225600 + i / TRK_HZ,
		                      (long)(i % TRK_HZ) * (1000000000L / TRK_HZ)};
		ck_assert_int_eq(pcapw_write_udp(w, &ts, 0x0a000001, 40000, 0x7f000001, 5000, dgram,
		                                 (size_t)len),
		                 0);
	}
	ck_assert_int_eq(pcapw_close(w), 0);
}

/* Messages received on the notify socket, with when (s since start). */
struct notes {
	int fd;
	double t0;
	int ready, reloading, ready_after_reload, stopping;
	int watchdog_early, watchdog_late; /* during / well after the streams */
	int stalled_status;
};

static double now_s(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* Reads notifications for dur seconds and classifies them. */
static void collect(struct notes *n, double dur)
{
	double end = now_s() + dur;
	char buf[1024];
	while (now_s() < end) {
		struct pollfd p = {.fd = n->fd, .events = POLLIN};
		if (poll(&p, 1, 50) <= 0) {
			continue;
		}
		ssize_t k = recv(n->fd, buf, sizeof(buf) - 1, 0);
		if (k <= 0) {
			continue;
		}
		buf[k] = '\0';
		double t = now_s() - n->t0;
		if (strstr(buf, "READY=1")) {
			if (n->reloading) {
				n->ready_after_reload++;
			} else {
				n->ready++;
			}
		}
		n->reloading += strstr(buf, "RELOADING=1") != NULL;
		n->stopping += strstr(buf, "STOPPING=1") != NULL;
		n->stalled_status += strstr(buf, "camera 0.0 fps (ended") != NULL;
		if (strstr(buf, "WATCHDOG=1")) {
			/* the streams run [0, REC_S]; stalled after REC_S + timeout */
			if (t < REC_S - 0.5) {
				n->watchdog_early++;
			} else if (t > REC_S + STREAM_TIMEOUT_S + 1.0) {
				n->watchdog_late++;
			}
		}
	}
}

START_TEST(notify_protocol)
{
	char dir[] = "/tmp/test_systemd.XXXXXX", conf[600], sock[100], daemon[300];
	ck_assert_ptr_nonnull(mkdtemp(dir));
	make_recording(dir);
	snprintf(conf, sizeof(conf), "%s/handeyed.conf", dir);
	FILE *f = fopen(conf, "w");
	fprintf(f,
	        "[camera]\nsource = replay:%s\nwidth = %d\nheight = %d\n[tracker]\nsource = "
	        "pcap:%s/tracker.pcap\n"
	        "[lcm]\nurl = memq://\nstatus_hz = %d\n[calibration]\nstate_dir = %s/state\n"
	        "[daemon]\nstream_timeout_s = %g\n",
	        dir, IMG_W, IMG_H, dir, STATUS_HZ, dir, STREAM_TIMEOUT_S);
	fclose(f);
	struct notes n = {.fd = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0)};
	struct sockaddr_un sa = {.sun_family = AF_UNIX};
	snprintf(sock, sizeof(sock), "%s/notify", dir);
	snprintf(sa.sun_path, sizeof(sa.sun_path), "%s", sock);
	ck_assert_int_eq(bind(n.fd, (struct sockaddr *)&sa, sizeof(sa)), 0);
	snprintf(daemon, sizeof(daemon), "%s/bin/handeyed", bdir());
	n.t0 = now_s();
	pid_t pid = fork();
	if (pid == 0) {
		setenv("NOTIFY_SOCKET", sock, 1);
		if (!freopen("/dev/null", "w", stderr)) {
			_exit(127);
		}
		execl(daemon, daemon, "-c", conf, (char *)NULL);
		_exit(127);
	}
	collect(&n, REC_S + STREAM_TIMEOUT_S + 3.0);
	ck_assert_int_eq(n.ready, 1);
	ck_assert_int_gt(n.watchdog_early, 0);
	ck_assert_int_gt(n.watchdog_late, 0); /* devices never stop it (test_watchdog.c) */
	ck_assert_int_gt(n.stalled_status, 0);
	kill(pid, SIGHUP);
	collect(&n, 1.0);
	ck_assert_int_eq(n.reloading, 1);
	ck_assert_int_eq(n.ready_after_reload, 1);
	kill(pid, SIGTERM);
	int status;
	ck_assert_int_eq(waitpid(pid, &status, 0), pid);
	collect(&n, 0.2);
	ck_assert_int_eq(n.stopping, 1);
	ck_assert(WIFEXITED(status) && WEXITSTATUS(status) == 0);
	close(n.fd);
	char cmd[700];
	snprintf(cmd, sizeof(cmd), "rm -rf '%s'", dir);
	ck_assert_int_eq(system(cmd), 0);
}
END_TEST

static Suite *systemd_suite(void)
{
	Suite *s = suite_create("systemd");
	TCase *tc = tcase_create("systemd");
	tcase_set_timeout(tc, 60);
	tcase_add_test(tc, security_exposure);
	tcase_add_test(tc, unit_settings);
	tcase_add_test(tc, notify_protocol);
	suite_add_tcase(s, tc);
	return s;
}

int main(void)
{
	SRunner *sr = srunner_create(systemd_suite());
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int nf = srunner_ntests_failed(sr);
	srunner_free(sr);
	return nf == 0 ? EXIT_SUCCESS : EXIT_FAILURE;
}

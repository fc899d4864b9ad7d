/*
 * test_camreplay.c: the "replay:SESSION_DIR" camera (drivers/cam_replay.c)
 * on session directories written here: timeline, pixels, and bad input
 * (missing, corrupt and mis-sized PNGs, non-increasing and malformed lines).
 */
#include <check.h>
#include <errno.h>
#include <math.h>
#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "drivers/camera.h"
#include "drivers/pcapfile.h"
#include "drivers/imgconv.h"

#define W 64
#define H 48
#define FPS_DT 0.04          /* 25 fps */
#define LATE_NS 1000000000LL /* a frame may be read this late on a loaded machine */

static char dir[64];

static int64_t now_ns(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static uint8_t pix(int x, int y, int k)
{
	return (uint8_t)((x * 3 + y * 5 + k * 17) & 0xff);
}

static void write_png(int k, int w, int h)
{
	uint8_t img[W * 2 * H * 2];
	char p[128];
	for (int y = 0; y < h; y++) {
		for (int x = 0; x < w; x++) {
			img[y * w + x] = pix(x, y, k);
		}
	}
	snprintf(p, sizeof(p), "%s/rgb/%03d.png", dir, k);
	ck_assert_int_eq(imgconv_png_write_gray(p, img, w, h, w, 1), 0);
}

/*
 * 10 frames: 3 is missing, 5 is not a PNG, 7 is 32x24; one line repeats the
 * timestamp of the line before it.
 */
static void make_session(void)
{
	char p[128];
	strcpy(dir, "/tmp/test_camreplay_XXXXXX");
	ck_assert_ptr_nonnull(mkdtemp(dir));
	snprintf(p, sizeof(p), "%s/rgb", dir);
	ck_assert_int_eq(mkdir(p, 0755), 0);
	snprintf(p, sizeof(p), "%s/rgb.txt", dir);
	FILE *f = fopen(p, "w");
	fprintf(f, "# color images\n# file: 'test'\n# timestamp filename\n");
	for (int k = 0; k < 10; k++) {
		fprintf(f, "%.6f rgb/%03d.png\n", 1305031102.175304 + k * FPS_DT, k);
		if (k == 4) {
			fprintf(f, "%.6f rgb/%03d.png\n", 1305031102.175304 + k * FPS_DT, 0);
		}
		if (k == 3) {
			continue;
		} else if (k == 5) {
			snprintf(p, sizeof(p), "%s/rgb/005.png", dir);
			FILE *g = fopen(p, "w");
			fprintf(g, "\x89PNG\r\n\x1a\n but then garbage");
			fclose(g);
		} else {
			write_png(k, k == 7 ? W / 2 : W, k == 7 ? H / 2 : H);
		}
	}
	fclose(f);
}

static void cleanup(void)
{
	char cmd[128];
	snprintf(cmd, sizeof(cmd), "rm -rf %s", dir);
	ck_assert_int_eq(system(cmd), 0);
}

START_TEST(timeline_and_bad_frames)
{
	make_session();
	char spec[96], err[160] = "";
	struct cam_config cfg = {.err = err, .err_len = sizeof(err)};
	struct cam *c = NULL;
	snprintf(spec, sizeof(spec), "replay:%s", dir);
	int64_t t_open = now_ns();
	ck_assert_msg(cam_open(spec, &cfg, &c) == 0, "%s", err);
	ck_assert_str_eq(cam_backend(c), "replay");
	int got[10], n = 0, rc;
	(void)rc;
	int64_t first = 0;
	for (;;) {
		struct pollfd p = {.fd = cam_fd(c), .events = POLLIN};
		ck_assert_int_eq(poll(&p, 1, 2000), 1);
		struct cam_frame f;
		rc = cam_read(c, &f);
		if (rc == -ENODATA) {
			break;
		}
		ck_assert_int_ge(rc, 0);
		if (rc == 0) {
			continue;
		}
		int64_t t = now_ns();
		ck_assert_int_lt(n, 10);
		got[n++] = (int)f.sequence;
		first = first ? first : f.mono_ns;
		ck_assert(f.mono_ns >= t_open && f.mono_ns <= t && t - f.mono_ns < LATE_NS);
		/* mono_ns = start + (t - t0), cam_ts = the rgb.txt time */
		double dt = f.cam_ts - 1305031102.175304;
		ck_assert_msg(llabs(f.mono_ns - first - (int64_t)(dt * 1e9 + 0.5)) <= 1000,
		              "seq %u: %lld vs %.9f", f.sequence, (long long)(f.mono_ns - first),
		              dt);
		ck_assert(fabs(dt - f.sequence * FPS_DT) < 1e-6);
		ck_assert_int_eq(f.width, W);
		ck_assert_int_eq(f.height, H);
		ck_assert_int_eq(f.ts_source, CAM_TS_UNKNOWN);
		for (int i = 0; i < W * H; i++) {
			ck_assert_uint_eq(f.gray[(i / W) * f.stride + i % W],
			                  pix(i % W, i / W, (int)f.sequence));
		}
	}
	ck_assert_int_eq(n, 7);
	const int want[] = {0, 1, 2, 4, 6, 8, 9};
	for (int i = 0; i < 7; i++) {
		ck_assert_int_eq(got[i], want[i]);
	}
	struct cam_stats st;
	cam_stats(c, &st);
	ck_assert_uint_eq(st.frames, 7);
	ck_assert_uint_eq(st.errors, 4); /* 3 bad frames + 1 dropped line */
	ck_assert_str_ne(cam_last_error(c), "");
	ck_assert_int_eq(cam_read(c, &(struct cam_frame){0}), -ENODATA);
	cam_close(c);
	cleanup();
}
END_TEST

/*
 * cam_skip_until on the session above: after frame 0, skip 5.5 frame
 * periods. 1..5 are skipped without reading their PNG (the missing 3 and
 * the corrupt 5 are skipped, not errors); 6 decodes, the mis-sized 7 is an
 * error, 8 and 9 decode.
 */
START_TEST(skip_until)
{
	make_session();
	char spec[96], err[160] = "";
	struct cam_config cfg = {.err = err, .err_len = sizeof(err)};
	struct cam *c = NULL;
	snprintf(spec, sizeof(spec), "replay:%s", dir);
	ck_assert_msg(cam_open(spec, &cfg, &c) == 0, "%s", err);
	int got[10], n = 0;
	for (;;) {
		struct pollfd p = {.fd = cam_fd(c), .events = POLLIN};
		ck_assert_int_eq(poll(&p, 1, 2000), 1);
		struct cam_frame f;
		int rc = cam_read(c, &f);
		if (rc == -ENODATA) {
			break;
		}
		ck_assert_int_ge(rc, 0);
		if (rc == 0) {
			continue;
		}
		ck_assert_int_lt(n, 10);
		got[n++] = (int)f.sequence;
		for (int i = 0; i < W * H; i++) {
			ck_assert_uint_eq(f.gray[(i / W) * f.stride + i % W],
			                  pix(i % W, i / W, (int)f.sequence));
		}
		if (f.sequence == 0) {
			cam_skip_until(c, f.mono_ns + (int64_t)(5.5 * FPS_DT * 1e9));
		}
	}
	const int want[] = {0, 6, 8, 9};
	ck_assert_int_eq(n, 4);
	for (int i = 0; i < 4; i++) {
		ck_assert_int_eq(got[i], want[i]);
	}
	struct cam_stats st;
	cam_stats(c, &st);
	ck_assert_uint_eq(st.frames, 4);
	ck_assert_uint_eq(st.skipped, 5);
	ck_assert_uint_eq(st.errors, 2); /* the mis-sized 7 + the dropped line */
	cam_close(c);
	cleanup();
}
END_TEST

/* Reads the session's frames until the end; checks each against 2x2 (or sxs) means. */
static int read_downscaled(struct cam *c, int s)
{
	int n = 0;
	for (;;) {
		struct pollfd p = {.fd = cam_fd(c), .events = POLLIN};
		ck_assert_int_eq(poll(&p, 1, 2000), 1);
		struct cam_frame f;
		int rc = cam_read(c, &f);
		if (rc == -ENODATA) {
			return n;
		}
		ck_assert_int_ge(rc, 0);
		if (rc == 0) {
			continue;
		}
		ck_assert_int_eq(f.width, W / s);
		ck_assert_int_eq(f.height, H / s);
		for (int y = 0; y < f.height; y++) {
			for (int x = 0; x < f.width; x++) {
				unsigned sum = 0;
				for (int i = 0; i < s * s; i++) {
					sum += pix(s * x + i % s, s * y + i / s, (int)f.sequence);
				}
				ck_assert_uint_eq(f.gray[y * f.stride + x],
				                  (sum + (unsigned)(s * s) / 2) /
				                      (unsigned)(s * s));
			}
		}
		n++;
	}
}

/* Downscale: fixed and auto, block means, geometry; a factor that does not divide. */
START_TEST(downscale)
{
	make_session();
	char spec[96], err[160] = "";
	struct cam *c = NULL;
	struct cam_geometry g;
	snprintf(spec, sizeof(spec), "replay:%s", dir);
	struct cam_config fixed = {.downscale = 4, .err = err, .err_len = sizeof(err)};
	ck_assert_msg(cam_open(spec, &fixed, &c) == 0, "%s", err);
	cam_geometry(c, &g);
	ck_assert_int_eq(g.device_width, W);
	ck_assert_int_eq(g.width, W / 4);
	ck_assert_int_eq(g.height, H / 4);
	ck_assert_int_eq(g.scale, 4);
	ck_assert_int_eq(read_downscaled(c, 4), 7); /* 3, 5 and 7 are bad at any scale */
	cam_close(c);
	/* auto: 64/8 < 20 <= 64/2, and 48 is divisible by 2 */
	struct cam_config aut = {.downscale = CAM_DOWNSCALE_AUTO, .min_width = 20};
	ck_assert_int_eq(cam_open(spec, &aut, &c), 0);
	cam_geometry(c, &g);
	ck_assert_int_eq(g.scale, 2);
	ck_assert_int_eq(read_downscaled(c, 2), 7);
	cam_close(c);
	struct cam_config bad = {.downscale = 3, .err = err, .err_len = sizeof(err)};
	ck_assert_int_eq(cam_open(spec, &bad, &c), -EINVAL);
	struct cam_config no_min = {.downscale = CAM_DOWNSCALE_AUTO};
	ck_assert_int_eq(cam_open(spec, &no_min, &c), -EINVAL);
	struct cam_config odd = {.width = 62, .height = 48, .downscale = 4};
	ck_assert_int_eq(cam_open(spec, &odd, &c), -EINVAL); /* 62 is not divisible */
	cleanup();
}
END_TEST

static int open_with_index(const char *text, char *err, size_t len)
{
	char p[128], spec[96];
	make_session();
	snprintf(p, sizeof(p), "%s/rgb.txt", dir);
	FILE *f = fopen(p, "w");
	fputs(text, f);
	fclose(f);
	struct cam_config cfg = {.err = err, .err_len = len};
	struct cam *c = NULL;
	snprintf(spec, sizeof(spec), "replay:%s", dir);
	int rc = cam_open(spec, &cfg, &c);
	cam_close(c);
	cleanup();
	return rc;
}

START_TEST(bad_sessions)
{
	char err[200] = "";
	struct cam *c = NULL;
	struct cam_config cfg = {.err = err, .err_len = sizeof(err)};
	ck_assert_int_eq(cam_open("replay:/nonexistent/session", &cfg, &c), -ENOENT);
	ck_assert_ptr_nonnull(strstr(err, "/nonexistent/session/rgb.txt"));
	ck_assert_int_eq(open_with_index("0.1 rgb/000.png\nzero rgb/001.png\n", err, sizeof(err)),
	                 -EBADMSG);
	ck_assert_ptr_nonnull(strstr(err, "rgb.txt:2:"));
	ck_assert_int_eq(open_with_index("0.1 ../../etc/passwd\n", err, sizeof(err)), -EBADMSG);
	ck_assert_int_eq(open_with_index("0.1 /etc/passwd\n", err, sizeof(err)), -EBADMSG);
	ck_assert_int_eq(open_with_index("# only comments\n\n", err, sizeof(err)), -ENODATA);
	ck_assert_int_eq(open_with_index("0.1 rgb/003.png\n0.2 rgb/005.png\n", err, sizeof(err)),
	                 -EBADMSG); /* no readable frame at all */
	ck_assert_int_eq(open_with_index("0.1\trgb/000.png\r\n", err, sizeof(err)), 0);
	ck_assert_ptr_null(c);
}
END_TEST

/* imgconv's PNG path: round trip, size probe, refusals. */
START_TEST(png_shim)
{
	make_session();
	char p[128];
	uint8_t img[W * H];
	int w = 0, h = 0;
	snprintf(p, sizeof(p), "%s/rgb/001.png", dir);
	ck_assert_int_eq(imgconv_png_size(p, &w, &h), 0);
	ck_assert_int_eq(w, W);
	ck_assert_int_eq(h, H);
	ck_assert_int_eq(imgconv_png_read_gray(p, img, W, H, W), 0);
	ck_assert_uint_eq(img[5 * W + 7], pix(7, 5, 1));
	ck_assert_int_eq(imgconv_png_read_gray(p, img, W / 2, H / 2, W), -ERANGE);
	snprintf(p, sizeof(p), "%s/rgb/005.png", dir);
	ck_assert_int_eq(imgconv_png_size(p, &w, &h), -EBADMSG);
	ck_assert_int_eq(imgconv_png_read_gray(p, img, W, H, W), -EBADMSG);
	snprintf(p, sizeof(p), "%s/rgb/003.png", dir);
	ck_assert_int_eq(imgconv_png_read_gray(p, img, W, H, W), -ENOENT);
	ck_assert_int_eq(imgconv_png_write_gray("/nonexistent/dir/x.png", img, W, H, W, 1), -EIO);
	cleanup();
}
END_TEST

/* ---- handeye record: the replay camera plus a UDP sender on 127.0.0.1 ---- */

#define REC_DATAGRAMS 30
#define SPAWN_TRIES 50
#define SPAWN_RETRY_US 100000
#define REC_SPACING_US 15000

extern char **environ;

static int free_udp_port(void)
{
	int s = socket(AF_INET, SOCK_DGRAM, 0);
	struct sockaddr_in a = {.sin_family = AF_INET, .sin_addr.s_addr = htonl(INADDR_LOOPBACK)};
	socklen_t len = sizeof(a);
	ck_assert_int_eq(bind(s, (struct sockaddr *)&a, sizeof(a)), 0);
	ck_assert_int_eq(getsockname(s, (struct sockaddr *)&a, &len), 0);
	close(s);
	return ntohs(a.sin_port);
}

/* 1 once someone (the recorder) holds the port. */
static int port_taken(int port)
{
	int s = socket(AF_INET, SOCK_DGRAM, 0);
	struct sockaddr_in a = {.sin_family = AF_INET, .sin_port = htons((uint16_t)port)};
	int taken = bind(s, (struct sockaddr *)&a, sizeof(a)) < 0 && errno == EADDRINUSE;
	close(s);
	return taken;
}

static pid_t spawn_record(char **argv, const char *out)
{
	posix_spawn_file_actions_t fa;
	pid_t pid;
	posix_spawn_file_actions_init(&fa);
	posix_spawn_file_actions_addopen(&fa, 1, out, O_WRONLY | O_CREAT | O_TRUNC, 0644);
	if (!strcmp(out, "/dev/null")) {
		/* the refusals' usage text is expected: keep the log readable */
		posix_spawn_file_actions_addopen(&fa, 2, "/dev/null", O_WRONLY, 0);
	}
	int rc = ENOENT;
	/* in a shared build tree the binary may be mid-relink for a moment */
	for (int i = 0; i < SPAWN_TRIES && (rc == ENOENT || rc == ETXTBSY || rc == EACCES); i++) {
		rc = posix_spawn(&pid, argv[0], &fa, NULL, argv, environ);
		if (rc == ENOENT || rc == ETXTBSY || rc == EACCES) {
			usleep(SPAWN_RETRY_US);
		}
	}
	ck_assert_msg(rc == 0, "%s: %s", argv[0], strerror(rc));
	posix_spawn_file_actions_destroy(&fa);
	return pid;
}

static int wait_exit(pid_t pid)
{
	int st = 0;
	ck_assert_int_eq(waitpid(pid, &st, 0), pid);
	ck_assert(WIFEXITED(st));
	return WEXITSTATUS(st);
}

static void send_datagrams(int port)
{
	int s = socket(AF_INET, SOCK_DGRAM, 0);
	struct sockaddr_in a = {.sin_family = AF_INET,
	                        .sin_port = htons((uint16_t)port),
	                        .sin_addr.s_addr = htonl(INADDR_LOOPBACK)};
	for (int i = 0; i < REC_DATAGRAMS; i++) {
		char msg[64];
		int n = snprintf(msg, sizeof(msg), "fr %d\r\nts %.3f\r\n6dcal 0\r\n", i,
		                 100.0 + i / 60.0);
		ck_assert_int_eq(sendto(s, msg, (size_t)n, 0, (struct sockaddr *)&a, sizeof(a)), n);
		usleep(REC_SPACING_US);
	}
	close(s);
}

static void check_pcap(const char *out, int port, const struct timespec *t0)
{
	char p[160], err[160] = "";
	snprintf(p, sizeof(p), "%s/tracker.pcap", out);
	pcapr *r = pcapr_open(p, err, sizeof(err));
	ck_assert_msg(r != NULL, "%s", err);
	struct pcap_udp u;
	int n = 0;
	while (pcapr_next_udp(r, &u) == 1) {
		char want[64];
		int len = snprintf(want, sizeof(want), "fr %d\r\nts %.3f\r\n6dcal 0\r\n", n,
		                   100.0 + n / 60.0);
		ck_assert_uint_eq(u.len, (size_t)len);
		ck_assert_int_eq(memcmp(u.payload, want, u.len), 0);
		ck_assert_uint_eq(u.dport, port);
		ck_assert_uint_eq(u.src_ip, INADDR_LOOPBACK);
		ck_assert_uint_eq(u.dst_ip, INADDR_LOOPBACK);
		ck_assert(u.ts.tv_sec >= t0->tv_sec && u.ts.tv_sec < t0->tv_sec + 30);
		n++;
	}
	ck_assert_int_eq(n, REC_DATAGRAMS);
	ck_assert_uint_eq(pcapr_skipped(r), 0);
	pcapr_close(r);
}

/* The recorded session's frames: the 7 good ones, same times and pixels. */
static void check_frames(const char *out)
{
	char p[400], line[256];
	snprintf(p, sizeof(p), "%s/rgb.txt", out);
	FILE *f = fopen(p, "r");
	ck_assert_ptr_nonnull(f);
	const int want[] = {0, 1, 2, 4, 6, 8, 9};
	int n = 0;
	while (fgets(line, sizeof(line), f)) {
		double t;
		char rel[128];
		if (line[0] == '#' || sscanf(line, "%lf %127s", &t, rel) != 2) {
			continue;
		}
		ck_assert_int_lt(n, 7);
		ck_assert(fabs(t - (1305031102.175304 + want[n] * FPS_DT)) < 2e-6);
		uint8_t img[W * H];
		snprintf(p, sizeof(p), "%s/%s", out, rel);
		ck_assert_int_eq(imgconv_png_read_gray(p, img, W, H, W), 0);
		ck_assert_uint_eq(img[7 * W + 11], pix(11, 7, want[n]));
		n++;
	}
	fclose(f);
	ck_assert_int_eq(n, 7);
}

START_TEST(record_replay_and_udp)
{
	make_session();
	const char *b = getenv("B") ? getenv("B") : "build";
	char exe[128], out[96], spec[96], port_s[16], json[128];
	snprintf(exe, sizeof(exe), "%s/bin/handeye", b);
	snprintf(out, sizeof(out), "%s/recorded", dir);
	snprintf(spec, sizeof(spec), "replay:%s", dir);
	snprintf(json, sizeof(json), "%s/summary.json", dir);
	int port = free_udp_port();
	snprintf(port_s, sizeof(port_s), "%d", port);
	char *argv[] = {exe,    "record",     out, "--camera", spec, "--tracker-port",
	                port_s, "--duration", "3", NULL};
	struct timespec t0;
	clock_gettime(CLOCK_REALTIME, &t0);
	pid_t pid = spawn_record(argv, json);
	for (int i = 0; i < 200 && !port_taken(port); i++) {
		usleep(10000);
	}
	ck_assert(port_taken(port));
	send_datagrams(port);
	ck_assert_int_eq(wait_exit(pid), 0);
	check_pcap(out, port, &t0);
	check_frames(out);
	FILE *f = fopen(json, "r");
	char text[1024] = "";
	ck_assert_ptr_nonnull(f);
	ck_assert_ptr_nonnull(fgets(text, sizeof(text), f));
	fclose(f);
	ck_assert_ptr_nonnull(strstr(text, "\"frames\": 7,"));
	ck_assert_ptr_nonnull(strstr(text, "\"datagrams\": 30,"));
	/* bad usage and an unusable camera: exit status 2 */
	char *bad1[] = {exe, "record", NULL};
	ck_assert_int_eq(wait_exit(spawn_record(bad1, "/dev/null")), 2);
	char *bad2[] = {exe, "record", out, "--camera", "v4l2:/dev/no-such-video", NULL};
	ck_assert_int_eq(wait_exit(spawn_record(bad2, "/dev/null")), 2);
	char *bad3[] = {exe, "record", out, "--duration", "-1", NULL};
	ck_assert_int_eq(wait_exit(spawn_record(bad3, "/dev/null")), 2);
	cleanup();
}
END_TEST

int main(void)
{
	Suite *s = suite_create("camreplay");
	TCase *t = tcase_create("replay");
	tcase_set_timeout(t, 20);
	tcase_add_test(t, timeline_and_bad_frames);
	tcase_add_test(t, skip_until);
	tcase_add_test(t, bad_sessions);
	tcase_add_test(t, downscale);
	tcase_add_test(t, png_shim);
	tcase_add_test(t, record_replay_and_udp);
	suite_add_tcase(s, t);
	SRunner *sr = srunner_create(s);
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int failed = srunner_ntests_failed(sr);
	srunner_free(sr);
	return failed ? 1 : 0;
}

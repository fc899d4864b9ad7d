/*
 * test_config.c: handeyed's INI configuration (daemon/config.h): the shipped
 * daemon/handeyed.conf equals the built-in defaults, every kind of error
 * names the file and the right line, ranges and cross-key checks, and the
 * ring capacities derived from the configuration. [camera] downscale: the
 * key, auto's choice for several sizes, the intrinsics scaled for the
 * delivered size (checked against OpenCV's projection in /usr/bin/python3),
 * and the daemon's start with a replayed 1280x720 camera (delivered 640x360,
 * ring slots of that size, intrinsics of neither size refused at start).
 * [camera] decode: the key, and the daemon's frame ring over a fake MJPEG
 * camera (deferred: the recorded JPEGs byte for byte; capture: gray).
 */
#include <check.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <arpa/inet.h>
#include <linux/videodev2.h>
#include <netinet/in.h>
#include <pthread.h>
#include <signal.h>
#include <sys/socket.h>
#include <time.h>

#include "daemon/config.h"
#include "daemon/hed_private.h"
#include "drivers/camera.h"
#include "drivers/dtrack.h"
#include "drivers/v4l2_fake.h"
#include "drivers/imgconv.h"

#define ERRLEN 512
#define PROJ_TOL_PX 1e-9 /* pixel agreement of full-size and scaled projections */
#define N_POINTS 50      /* 3-D points projected through both cameras */
#define SEED 11
#define TRK_HZ 300.0 /* DTrack rate of the coalescing test */
#define TRK_N 300    /* datagrams it sends (1 s) */

/* Loads text and expects failure with exactly this message. */
static void expect_error(const char *text, const char *msg)
{
	struct cfg c;
	char err[ERRLEN] = "";
	int rc = cfg_load_string(text, "t.conf", &c, err, sizeof(err));
	ck_assert_int_eq(rc, -EINVAL);
	ck_assert_str_eq(err, msg);
}

START_TEST(shipped_file_is_the_defaults)
{
	struct cfg def, file;
	char err[ERRLEN] = "";
	cfg_defaults(&def);
	int rc = cfg_load("daemon/handeyed.conf", &file, err, sizeof(err));
	ck_assert_msg(rc == 0, "%s", err);
	/* every field, strings included: the documentation cannot drift */
	ck_assert_int_eq(memcmp(&def, &file, sizeof(def)), 0);
}
END_TEST

START_TEST(empty_is_the_defaults)
{
	struct cfg def, c;
	char err[ERRLEN];
	cfg_defaults(&def);
	ck_assert_int_eq(cfg_load_string("", "t.conf", &c, err, sizeof(err)), 0);
	ck_assert_int_eq(memcmp(&def, &c, sizeof(def)), 0);
	ck_assert_str_eq(c.lcm_url, "udpm://239.255.76.67:7667?ttl=0");
	ck_assert_str_eq(c.command_channel, "HANDEYE_COMMAND");
}
END_TEST

START_TEST(values_are_read)
{
	struct cfg c;
	char err[ERRLEN] = "";
	const char *text =
	    "; comment\n"
	    "[camera]\nsource = replay:/tmp/s\nwidth = 320\nheight=240\nkeep_fps = 15\n"
	    "[tracker]\nsource = pcap:/tmp/t.pcap\nbody = 3\nport = 0x1388\n"
	    "[console]\ncamera_head = 0c45:6366\nfootswitch = hidapi:0c45:7403\n"
	    "[lcm]\nurl = memq://\nstatus_hz = 5\n"
	    "[calibration]\nwindow_s = 10\nmethod = dq-scale-sep\n";
	int rc = cfg_load_string(text, "t.conf", &c, err, sizeof(err));
	ck_assert_msg(rc == 0, "%s", err);
	ck_assert_str_eq(c.camera_source, "replay:/tmp/s");
	ck_assert_int_eq(c.camera_width, 320);
	ck_assert_int_eq(c.camera_height, 240);
	ck_assert(c.keep_fps == 15.0);
	ck_assert_str_eq(c.tracker_source, "pcap:/tmp/t.pcap");
	ck_assert_int_eq(c.tracker_body, 3);
	ck_assert_int_eq(c.tracker_port, 5000);
	ck_assert_uint_eq(c.camera_head.vid, 0x0c45);
	ck_assert_uint_eq(c.camera_head.pid, 0x6366);
	ck_assert_str_eq(c.footswitch, "hidapi:0c45:7403");
	ck_assert_str_eq(c.lcm_url, "memq://");
	ck_assert(c.status_hz == 5.0);
	ck_assert(c.window_s == 10.0);
	ck_assert_str_eq(c.method, "dq-scale-sep");
}
END_TEST

START_TEST(unknown_key_names_line)
{
	expect_error("[camera]\nwidth = 320\nwidht = 320\n",
	             "t.conf:3: unknown key 'widht' in section [camera]");
	expect_error("[kamera]\nwidth = 320\n",
	             "t.conf:2: unknown key 'width' in section [kamera]");
	expect_error("width = 320\n", "t.conf:1: unknown key 'width' in section []");
}
END_TEST

START_TEST(bad_values_name_line)
{
	expect_error("[camera]\n\n\nfps = fast\n",
	             "t.conf:4: [camera] fps: 'fast' is not a number");
	expect_error("[tracker]\nbody = 1.5\n",
	             "t.conf:2: [tracker] body: '1.5' is not an integer");
	expect_error("[tracker]\nbody = 40\n", "t.conf:2: [tracker] body: 40 is outside [0, 31]");
	expect_error("[lcm]\nstatus_hz = 0.5\n",
	             "t.conf:2: [lcm] status_hz: 0.5 is outside [1, 100]");
	expect_error("[camera]\nformat = RGB3\n",
	             "t.conf:2: [camera] format: 'RGB3' is not auto, GREY, YUYV or MJPG");
	expect_error("[console]\ncamera_head = 46d:c52b\n",
	             "t.conf:2: [console] camera_head: '46d:c52b' is not VID:PID (4 hex digits "
	             "each) or none");
	expect_error("[calibration]\nwindow_s = nan\n",
	             "t.conf:2: [calibration] window_s: 'nan' is not a number");
	expect_error("[calibration]\nwindow_s = 1e999\n",
	             "t.conf:2: [calibration] window_s: '1e999' is not a number");
}
END_TEST

START_TEST(duplicate_and_syntax_name_line)
{
	expect_error("[camera]\nfps = 30\n[tracker]\n[camera]\nfps = 25\n",
	             "t.conf:5: [camera] fps: set again (first on line 2)");
	expect_error("[camera]\nfps 30\n",
	             "t.conf:2: syntax error (expected [section] or key = value)");
	expect_error("[camera\nfps = 30\n",
	             "t.conf:1: syntax error (expected [section] or key = value)");
}
END_TEST

START_TEST(cross_checks_name_line)
{
	expect_error("[calibration]\nmax_window_s = 25\nwindow_s = 26\n",
	             "t.conf:3: [calibration] needs min_window_s <= window_s <= max_window_s");
	expect_error("[camera]\nkeep_fps = 31\n", "t.conf:2: [camera] keep_fps is larger than fps");
	expect_error("[camera]\nsource =\n", "t.conf:2: [camera] source is empty");
}
END_TEST

START_TEST(too_long_string)
{
	char text[CFG_STR_MAX + 64];
	char want[128];
	int n = snprintf(text, sizeof(text), "[lcm]\ncommand_channel = ");
	memset(text + n, 'A', 64);
	text[n + 64] = '\n';
	text[n + 65] = '\0';
	snprintf(want, sizeof(want), "t.conf:2: [lcm] command_channel: value longer than 63 bytes");
	expect_error(text, want);
}
END_TEST

START_TEST(missing_file)
{
	struct cfg c;
	char err[ERRLEN] = "";
	ck_assert_int_eq(cfg_load("/nonexistent/handeyed.conf", &c, err, sizeof(err)), -ENOENT);
	ck_assert_str_eq(err, "/nonexistent/handeyed.conf: No such file or directory");
}
END_TEST

START_TEST(failure_leaves_output_untouched)
{
	struct cfg c;
	char err[ERRLEN];
	memset(&c, 0x5a, sizeof(c));
	ck_assert_int_eq(cfg_load_string("[camera]\nwidth = 1\n", "t.conf", &c, err, sizeof(err)),
	                 -EINVAL);
	unsigned char *p = (unsigned char *)&c;
	for (size_t i = 0; i < sizeof(c); i++) {
		ck_assert_uint_eq(p[i], 0x5a);
	}
}
END_TEST

START_TEST(ring_capacities)
{
	struct cfg c;
	cfg_defaults(&c);
	/* (25 s window + 10 s margin) x 15 frames/s + fast_keep_s 10 x (30 - 15) extra + 2 */
	ck_assert_uint_eq(cfg_frame_capacity(&c), 677);
	c.fast_keep_fps = 0; /* off: keep_fps only */
	ck_assert_uint_eq(cfg_frame_capacity(&c), 527);
	c.fast_keep_fps = 60; /* at most fps (30) */
	ck_assert_uint_eq(cfg_frame_capacity(&c), 677);
	cfg_defaults(&c);
	/* (25 + 10) s x 60 Hz x 1.25 jitter room + 16 */
	ck_assert_uint_eq(cfg_pose_capacity(&c), 2641);
	c.keep_fps = 15;
	c.max_window_s = 10;
	c.solve_margin_s = 5;
	ck_assert_uint_eq(cfg_frame_capacity(&c), 227 + 150);
}
END_TEST

START_TEST(downscale_key)
{
	struct cfg c;
	char err[ERRLEN] = "";
	cfg_defaults(&c);
	ck_assert_int_eq(c.camera_downscale, CFG_DOWNSCALE_AUTO);
	const char *vals[] = {"auto", "1", "2", "4", "8"};
	const int want[] = {CFG_DOWNSCALE_AUTO, 1, 2, 4, 8};
	for (int i = 0; i < 5; i++) {
		char text[128];
		snprintf(text, sizeof(text),
		         "[camera]\nwidth = 1920\nheight = 1080\ndownscale = %s\n", vals[i]);
		ck_assert_msg(cfg_load_string(text, "t.conf", &c, err, sizeof(err)) == 0, "%s",
		              err);
		ck_assert_int_eq(c.camera_downscale, want[i]);
	}
	expect_error("[camera]\n\ndownscale = 3\n",
	             "t.conf:3: [camera] downscale: '3' is not auto, 1, 2, 4 or 8");
	expect_error("[camera]\ndownscale = 0\n",
	             "t.conf:2: [camera] downscale: '0' is not auto, 1, 2, 4 or 8");
	expect_error("[camera]\ndownscale = 16\n",
	             "t.conf:2: [camera] downscale: '16' is not auto, 1, 2, 4 or 8");
	expect_error("[camera]\ndownscale = Auto\n",
	             "t.conf:2: [camera] downscale: 'Auto' is not auto, 1, 2, 4 or 8");
	expect_error("[camera]\ndownscale = 2.0\n",
	             "t.conf:2: [camera] downscale: '2.0' is not auto, 1, 2, 4 or 8");
	/* 750 is not divisible by 4: named on the later of the keys */
	expect_error("[camera]\ndownscale = 4\nwidth = 1000\nheight = 750\n",
	             "t.conf:4: [camera] downscale does not divide width and height");
	expect_error("[camera]\ndownscale = 2\ndownscale = 2\n",
	             "t.conf:3: [camera] downscale: set again (first on line 2)");
}
END_TEST

START_TEST(downscale_auto_sizes)
{
	struct cfg c;
	cfg_defaults(&c);
	static const struct {
		int w, h, s;
	} cases[] = {
	    {640, 480, 1},  {1280, 720, 2}, {1920, 1080, 2}, {3840, 2160, 4}, {7680, 4320, 8},
	    {320, 240, 1},  {1279, 720, 1}, {1280, 721, 1},  {1280, 1024, 2}, {2560, 1440, 4},
	    {1024, 768, 1}, {800, 600, 1},  {2592, 1944, 4}, {1296, 972, 2},
	};
	for (size_t i = 0; i < sizeof(cases) / sizeof(cases[0]); i++) {
		int s = cfg_downscale_for(&c, cases[i].w, cases[i].h);
		ck_assert_msg(s == cases[i].s, "%dx%d: %d, want %d", cases[i].w, cases[i].h, s,
		              cases[i].s);
		ck_assert_int_eq(cam_downscale_auto(cases[i].w, cases[i].h, CFG_SFM_MIN_WIDTH), s);
		ck_assert_int_ge(cases[i].w / s, s > 1 ? CFG_SFM_MIN_WIDTH : 1);
	}
	/* a factor that fits a frame slot of max_pixels (the daemon's ring slot) */
	ck_assert_int_eq(cam_downscale_fit(1024, 768, 640, 960 * 540), 2);
	ck_assert_int_eq(cam_downscale_fit(1024, 768, 640, 0), 1);
	ck_assert_int_eq(cam_downscale_fit(1920, 1080, 640, 960 * 540), 2);
	ck_assert_int_eq(cam_downscale_fit(1920, 1080, 640, 100000), 8);
	ck_assert_int_eq(cam_downscale_fit(1279, 720, 640, 960 * 540), 1); /* none divides */
	ck_assert_int_eq(cam_downscale_fit(640, 480, 640, 1), 8);          /* the last tried */
	ck_assert_int_eq(cam_downscale_auto(1920, 1080, 0), 1);
	ck_assert_int_eq(cam_downscale_auto(0, 1080, 640), 1);
	ck_assert_int_eq(cam_downscale_auto(1920, 1080, 100), 8);
	/* ring slots follow the delivered size */
	ck_assert_uint_eq(cfg_frame_pixels(&c), 640u * 480u);
	c.camera_width = 1920;
	c.camera_height = 1080;
	ck_assert_uint_eq(cfg_frame_pixels(&c), 960u * 540u);
	c.camera_downscale = 1;
	ck_assert_int_eq(cfg_downscale_for(&c, 1920, 1080), 1);
	ck_assert_uint_eq(cfg_frame_pixels(&c), 1920u * 1080u);
	c.camera_downscale = 4;
	ck_assert_int_eq(cfg_downscale_for(&c, 640, 480), 4);
	ck_assert_uint_eq(cfg_frame_pixels(&c), 480u * 270u);
}
END_TEST

/* A 1920x1080 camera with OpenCV's 5-coefficient distortion. */
static he_camera full_camera(void)
{
	he_camera k = {.width = 1920,
	               .height = 1080,
	               .fx = 1402.5,
	               .fy = 1398.25,
	               .cx = 963.375,
	               .cy = 537.625,
	               .dist = {-0.213, 0.057, 0.0011, -0.00052, 0.0093},
	               .n_dist = 5};
	return k;
}

/* Writes "fx fy cx cy d0..d4" of k to f. */
static void put_camera(FILE *f, const he_camera *k)
{
	fprintf(f, "%.17g %.17g %.17g %.17g", k->fx, k->fy, k->cx, k->cy);
	for (int i = 0; i < 5; i++) {
		fprintf(f, " %.17g", k->dist[i]);
	}
	fprintf(f, "\n");
}

START_TEST(intrinsics_scaled_agree_with_opencv)
{
	he_camera full = full_camera();
	char dir[] = "/tmp/test_config.XXXXXX", path[128], cmd[2048], err[ERRLEN] = "";
	ck_assert_ptr_nonnull(mkdtemp(dir));
	snprintf(path, sizeof(path), "%s/cams.txt", dir);
	FILE *f = fopen(path, "w");
	ck_assert_ptr_nonnull(f);
	put_camera(f, &full);
	for (int s = 2; s <= 8; s *= 2) {
		he_camera k;
		ck_assert_int_eq(cfg_intrinsics_for(&full, 1920, 1080, s, &k, err, sizeof(err)), 0);
		ck_assert_int_eq(k.width, 1920 / s);
		ck_assert_int_eq(k.height, 1080 / s);
		ck_assert_int_eq(k.n_dist, 5);
		ck_assert_int_eq(memcmp(k.dist, full.dist, sizeof(k.dist)), 0);
		fprintf(f, "%d ", s);
		put_camera(f, &k);
	}
	fclose(f);
	/*
	 * OpenCV projects seeded points in the field of view through each camera;
	 * x' = (x + 0.5)/s - 0.5 must hold (c/s instead of the centre convention
	 * would miss by 0.25-0.44 px)
	 */
	snprintf(
	    cmd, sizeof(cmd),
	    "/usr/bin/python3 -c 'import cv2, numpy as np\n"
	    "L = open(\"%s\").read().split(\"\\n\")\n"
	    "def KD(v): return np.array([[v[0],0,v[2]],[0,v[1],v[3]],[0,0,1.]]), np.array(v[4:9])\n"
	    "K, D = KD([float(x) for x in L[0].split()])\n"
	    "r = np.random.default_rng(%d)\n"
	    "z = r.uniform(0.3, 2.0, %d)\n"
	    "P = np.c_[r.uniform(-0.65, 0.65, %d) * z, r.uniform(-0.36, 0.36, %d) * z, z]\n"
	    "x, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K, D)\n"
	    "worst = 0\n"
	    "for l in L[1:4]:\n"
	    "  v = [float(t) for t in l.split()]; s = v[0]; Ks, Ds = KD(v[1:])\n"
	    "  y, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), Ks, Ds)\n"
	    "  worst = max(worst, np.abs((x + 0.5) / s - 0.5 - y).max())\n"
	    "print(repr(worst))' > %s/worst.txt",
	    path, SEED, N_POINTS, N_POINTS, N_POINTS, dir);
	ck_assert_int_eq(system(cmd), 0);
	snprintf(path, sizeof(path), "%s/worst.txt", dir);
	f = fopen(path, "r");
	double worst = 1;
	ck_assert_int_eq(fscanf(f, "%lf", &worst), 1);
	fclose(f);
	ck_assert_msg(worst < PROJ_TOL_PX, "full and scaled projections differ by %g px", worst);
	snprintf(cmd, sizeof(cmd), "rm -rf '%s'", dir);
	ck_assert_int_eq(system(cmd), 0);
}
END_TEST

START_TEST(intrinsics_size_mismatch)
{
	he_camera full = full_camera(), out, k;
	char err[ERRLEN] = "";
	memset(&out, 0x5a, sizeof(out));
	he_camera before = out;
	full.width = 1280;
	full.height = 720;
	ck_assert_int_eq(cfg_intrinsics_for(&full, 1920, 1080, 2, &out, err, sizeof(err)), -EINVAL);
	ck_assert_str_eq(err, "intrinsics are for 1280x720, but the camera delivers 960x540 "
	                      "(1920x1080 / 2): calibrate the camera at its size");
	ck_assert_int_eq(memcmp(&out, &before, sizeof(out)), 0);
	ck_assert_int_eq(cfg_intrinsics_for(&full, 1920, 1080, 3, &out, err, sizeof(err)), -EINVAL);
	/* intrinsics already of the delivered size are used as they are */
	full.width = 960;
	full.height = 540;
	ck_assert_int_eq(cfg_intrinsics_for(&full, 1920, 1080, 2, &k, err, sizeof(err)), 0);
	ck_assert_int_eq(memcmp(&k, &full, sizeof(k)), 0);
	/* and so are the full size's at scale 1 */
	full = full_camera();
	ck_assert_int_eq(cfg_intrinsics_for(&full, 1920, 1080, 1, &k, err, sizeof(err)), 0);
	ck_assert_int_eq(memcmp(&k, &full, sizeof(k)), 0);
}
END_TEST

/* Writes a camera.yaml of k (OpenCV FileStorage, as camera_from reads it). */
static void write_yaml(const char *path, const he_camera *k)
{
	FILE *f = fopen(path, "w");
	ck_assert_ptr_nonnull(f);
	fprintf(
	    f,
	    "%%YAML:1.0\n---\nimage_width: %d\nimage_height: %d\ncamera_matrix: !!opencv-matrix\n"
	    "   rows: 3\n   cols: 3\n   dt: d\n   data: [ %.17g, 0., %.17g, 0., %.17g, %.17g, 0., "
	    "0., 1. ]\n"
	    "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
	    "   data: [ %.17g, %.17g, %.17g, %.17g, %.17g ]\n",
	    k->width, k->height, k->fx, k->cx, k->fy, k->cy, k->dist[0], k->dist[1], k->dist[2],
	    k->dist[3], k->dist[4]);
	fclose(f);
}

/* A replay session of two 1280x720 frames and a daemon configuration for it. */
static void write_session(const char *dir, const char *yaml, char *conf, size_t len)
{
	static uint8_t img[1280 * 720];
	char p[256];
	snprintf(p, sizeof(p), "mkdir -p %s/rgb %s/state", dir, dir);
	ck_assert_int_eq(system(p), 0);
	for (int k = 0; k < 2; k++) {
		for (int i = 0; i < 1280 * 720; i++) {
			img[i] = (uint8_t)((i % 1280) * 7 + (i / 1280) * 3 + k);
		}
		snprintf(p, sizeof(p), "%s/rgb/%d.png", dir, k);
		ck_assert_int_eq(imgconv_png_write_gray(p, img, 1280, 720, 1280, 1), 0);
	}
	snprintf(p, sizeof(p), "%s/rgb.txt", dir);
	FILE *f = fopen(p, "w");
	fprintf(f, "# timestamp filename\n10.0 rgb/0.png\n10.1 rgb/1.png\n");
	fclose(f);
	snprintf(conf, len, "%s/handeyed.conf", dir);
	f = fopen(conf, "w");
	fprintf(f,
	        "[camera]\nsource = replay:%s\nintrinsics = %s\nwidth = 1280\nheight = 720\n"
	        "[tracker]\nport = %d\nbind = 127.0.0.1\n[lcm]\nurl = memq://\n"
	        "[calibration]\nstate_dir = %s/state\n",
	        dir, yaml, 31000 + (int)(getpid() % 1000), dir);
	fclose(f);
}

/*
 * [camera] 1920x1080 asked, the device settles on 1024x768: auto's 1 would
 * not fit the ring's 960x540 slot, so 2 (512x384), and the log says why.
 */
START_TEST(daemon_start_settled_smaller)
{
	char dir[] = "/tmp/test_config.XXXXXX", rec[128], conf[256], log[160], err[ERRLEN] = "";
	char line[1024];
	static uint8_t px[1024 * 768];
	ck_assert_ptr_nonnull(mkdtemp(dir));
	snprintf(rec, sizeof(rec), "%s/cam.rec", dir);
	FILE *f = fopen(rec, "wb");
	struct v4l2rec_header hd = {.driver = "t",
	                            .card = "t",
	                            .bus_info = "t",
	                            .fourcc = V4L2_PIX_FMT_GREY,
	                            .width = 1024,
	                            .height = 768,
	                            .interval_num = 1,
	                            .interval_den = 30,
	                            .comment = "written by test_config.c: a 1024x768 camera"};
	ck_assert_int_eq(v4l2rec_write_header(f, &hd), 0);
	ck_assert_int_eq(v4l2rec_write_frame(f, 0, 0, 1000000, px, sizeof(px), sizeof(px)), 0);
	fclose(f);
	snprintf(conf, sizeof(conf), "%s/handeyed.conf", dir);
	f = fopen(conf, "w");
	fprintf(f,
	        "[camera]\nsource = v4l2-fake:%s\nwidth = 1920\nheight = 1080\n[tracker]\n"
	        "port = %d\nbind = 127.0.0.1\n[lcm]\nurl = memq://\n[calibration]\n"
	        "state_dir = %s/state\n",
	        rec, 32000 + (int)(getpid() % 1000), dir);
	fclose(f);
	snprintf(log, sizeof(log), "%s/log.txt", dir);
	ck_assert_ptr_nonnull(freopen(log, "w", stderr));
	struct hed *h = NULL;
	ck_assert_msg(hed_new(conf, &h, err, sizeof(err)) == 0, "%s", err);
	ck_assert_uint_eq(h->frame_bytes, 960u * 540u);
	ck_assert_int_eq(h->cam_geom.scale, 2);
	ck_assert_int_eq(h->cam_geom.width, 512);
	ck_assert_int_eq(h->cam_geom.height, 384);
	hed_free(h);
	fflush(stderr);
	f = fopen(log, "r");
	int saw = 0;
	while (fgets(line, sizeof(line), f)) {
		saw += strstr(line, "1024x768, delivered 512x384 (downscale 2, auto: more, for the "
		                    "frame ring's slot") != NULL;
	}
	fclose(f);
	ck_assert_int_eq(saw, 1);
	snprintf(line, sizeof(line), "rm -rf '%s'", dir);
	ck_assert_int_eq(system(line), 0);
}
END_TEST

/*
 * A 1280x720 replay session in the temporary directory dir (made here) with
 * camera.yaml for the full size (written to yaml, returned in ret_k), its
 * configuration in conf, and stderr sent to log.
 */
static void setup_1280x720(char *dir, char *yaml, size_t yaml_len, char *conf, size_t conf_len,
                           char *log, size_t log_len, he_camera *ret_k)
{
	ck_assert_ptr_nonnull(mkdtemp(dir));
	*ret_k = full_camera();
	ret_k->width = 1280;
	ret_k->height = 720;
	snprintf(yaml, yaml_len, "%s/camera.yaml", dir);
	write_yaml(yaml, ret_k);
	write_session(dir, yaml, conf, conf_len);
	snprintf(log, log_len, "%s/log.txt", dir);
	ck_assert_ptr_nonnull(freopen(log, "w", stderr));
}

/* The daemon's start on a 1280x720 camera: auto delivers 640x360. */
START_TEST(daemon_start_downscaled)
{
	char dir[] = "/tmp/test_config.XXXXXX", yaml[128], conf[256], log[160], err[ERRLEN] = "";
	char line[1024];
	he_camera k;
	setup_1280x720(dir, yaml, sizeof(yaml), conf, sizeof(conf), log, sizeof(log), &k);
	struct hed *h = NULL;
	int rc = hed_new(conf, &h, err, sizeof(err));
	ck_assert_msg(rc == 0, "%s", err);
	ck_assert_int_eq(h->cam_geom.width, 640);
	ck_assert_int_eq(h->cam_geom.height, 360);
	ck_assert_int_eq(h->cam_geom.scale, 2);
	ck_assert_uint_eq(h->frame_bytes, 640u * 360u);
	ck_assert_int_eq(h->intrinsics.width, 640);
	ck_assert(h->intrinsics.fx == k.fx / 2 && h->intrinsics.cy == (k.cy + 0.5) / 2 - 0.5);
	hed_free(h);
	/* intrinsics of neither 1280x720 nor 640x360: refused at start */
	k.width = 800;
	k.height = 600;
	write_yaml(yaml, &k);
	h = NULL;
	rc = hed_new(conf, &h, err, sizeof(err));
	ck_assert_int_eq(rc, -EINVAL);
	ck_assert_ptr_null(h);
	ck_assert_msg(strstr(err, "intrinsics are for 800x600, but the camera delivers 640x360 "
	                          "(1280x720 / 2)") != NULL,
	              "%s", err);
	fflush(stderr);
	FILE *f = fopen(log, "r");
	int saw_open = 0, saw_ring = 0;
	while (fgets(line, sizeof(line), f)) {
		saw_open += strstr(line, "open (replay): 1280x720, delivered 640x360 (downscale 2, "
		                         "auto: ") != NULL &&
		            strstr(line, "intrinsics scaled to it") != NULL;
		saw_ring +=
		    strstr(line, "frame ring: 677 frames of 640x360 (1280x720 / 2)") != NULL;
	}
	fclose(f);
	ck_assert_int_eq(saw_open, 1);
	ck_assert_int_eq(saw_ring, 2);
	snprintf(line, sizeof(line), "rm -rf '%s'", dir);
	ck_assert_int_eq(system(line), 0);
}
END_TEST

struct sender {
	int port, n, sent;
	int64_t before[TRK_N], after[TRK_N]; /* CLOCK_MONOTONIC around each sendto */
};

/* Sends n DTrack frames (body 0) at about TRK_HZ to 127.0.0.1:port, then SIGTERM. */
static void *send_then_stop(void *arg)
{
	struct sender *s = arg;
	int fd = socket(AF_INET, SOCK_DGRAM, 0);
	struct sockaddr_in a = {.sin_family = AF_INET,
	                        .sin_port = htons((uint16_t)s->port),
	                        .sin_addr.s_addr = htonl(INADDR_LOOPBACK)};
	struct dtrack_frame fr;
	memset(&fr, 0, sizeof(fr));
	fr.has_ts = fr.has_fr = 1;
	fr.n_cal = fr.n_bodies = 1;
	fr.bodies[0] = (struct dtrack_body){
	    .id = 0, .quality = 0.9, .pos_mm = {100, 200, 1500}, .R = {1, 0, 0, 0, 1, 0, 0, 0, 1}};
	for (int i = 0; i < s->n; i++) {
		char buf[1024];
		fr.frame = (uint32_t)i + 1;
		fr.ts = 40000.0 + i / TRK_HZ;
		int len = dtrack_format(&fr, buf, sizeof(buf));
		s->before[i] = pub_mono_ns();
		s->sent += len > 0 &&
		           sendto(fd, buf, (size_t)len, 0, (struct sockaddr *)&a, sizeof(a)) == len;
		s->after[i] = pub_mono_ns();
		usleep((useconds_t)(1e6 / TRK_HZ));
	}
	close(fd);
	usleep(100000); /* the last hold is 10 ms */
	kill(getpid(), SIGTERM);
	return NULL;
}

/*
 * The loop reads a 300 Hz DTrack stream at most every HED_TRK_COALESCE_S,
 * yet every datagram arrives and keeps its kernel receive stamp. On loopback
 * the kernel stamps a datagram inside the sender's sendto, so each pose's
 * receive time lies between the sender's clock readings around its sendto;
 * had the read time been taken instead, it would lie up to 10 ms after
 * (5 ms on average). The sender's own pace does not matter (a loaded machine
 * wakes it late), only each datagram's window: at least 90 % of the stamps
 * within it (+-TRK_STAMP_TOL_NS for the realtime-to-monotonic conversion).
 */
#define TRK_STAMP_TOL_NS 300000
START_TEST(daemon_tracker_coalesced_keeps_stamps)
{
	char dir[] = "/tmp/test_config.XXXXXX", yaml[128], conf[256], log[160], err[ERRLEN] = "";
	he_camera k;
	setup_1280x720(dir, yaml, sizeof(yaml), conf, sizeof(conf), log, sizeof(log), &k);
	struct hed *h = NULL;
	ck_assert_msg(hed_new(conf, &h, err, sizeof(err)) == 0, "%s", err);
	ck_assert_int_eq(h->trk_coalesce_ns, (int64_t)(HED_TRK_COALESCE_S * NS_PER_S));
	struct sender snd = {.port = h->cfg.tracker_port, .n = TRK_N};
	pthread_t th;
	ck_assert_int_eq(pthread_create(&th, NULL, send_then_stop, &snd), 0);
	ck_assert_int_eq(hed_run(h), 0);
	pthread_join(th, NULL);
	ck_assert_int_eq(snd.sent, TRK_N);
	ck_assert_uint_eq(h->s[HED_TRK].samples, (uint64_t)TRK_N);
	uint64_t i0 = ring_tail(h->poses), i1 = ring_head(h->poses);
	ck_assert_uint_eq(i1 - i0, (uint64_t)TRK_N);
	int inside = 0;
	int64_t worst = 0;
	for (uint64_t i = i0; i < i1; i++) {
		int j = (int)(i - i0);
		int64_t rx = ((const struct pair_pose *)ring_get(h->poses, i))->rx_mono_ns;
		int64_t off = rx < snd.before[j]  ? snd.before[j] - rx
		              : rx > snd.after[j] ? rx - snd.after[j]
		                                  : 0;
		inside += off <= TRK_STAMP_TOL_NS;
		worst = off > worst ? off : worst;
	}
	ck_assert_msg(inside >= TRK_N * 9 / 10,
	              "%d of %d receive stamps within their sendto (worst %.2f ms outside)", inside,
	              TRK_N, (double)worst / 1e6);
	hed_free(h);
	char cmd[200];
	snprintf(cmd, sizeof(cmd), "rm -rf '%s'", dir);
	ck_assert_int_eq(system(cmd), 0);
}
END_TEST

START_TEST(decode_key)
{
	struct cfg c;
	char err[ERRLEN] = "";
	cfg_defaults(&c);
	ck_assert_int_eq(c.camera_decode, CFG_DECODE_DEFERRED);
	ck_assert_int_eq(
	    cfg_load_string("[camera]\ndecode = capture\n", "t.conf", &c, err, sizeof(err)), 0);
	ck_assert_int_eq(c.camera_decode, CFG_DECODE_CAPTURE);
	ck_assert_int_eq(
	    cfg_load_string("[camera]\ndecode = deferred\n", "t.conf", &c, err, sizeof(err)), 0);
	ck_assert_int_eq(c.camera_decode, CFG_DECODE_DEFERRED);
	expect_error("[camera]\n\ndecode = later\n",
	             "t.conf:3: [camera] decode: 'later' is not deferred or capture");
	expect_error("[camera]\ndecode = Deferred\n",
	             "t.conf:2: [camera] decode: 'Deferred' is not deferred or capture");
	expect_error("[camera]\ndecode = capture\ndecode = capture\n",
	             "t.conf:3: [camera] decode: set again (first on line 2)");
}
END_TEST

enum { DJ_W = 640, DJ_H = 480, DJ_N = 6, DJ_BAD = 1, DJ_CAP = 4 * DJ_W * DJ_H + 4096 };

/*
 * Stops the daemon (arg) once it has kept 2 frames and then 0.4 s more have
 * passed (the recording is 0.2 s long), or after 20 s: however late a loaded
 * machine starts its loop, the whole recording has been read.
 */
static void *stop_after_recording(void *arg)
{
	const struct hed *h = arg;
	for (int i = 0; i < 2000 && __atomic_load_n(&h->s[HED_CAM].samples, __ATOMIC_RELAXED) < 2;
	     i++) {
		usleep(10000);
	}
	usleep(400000);
	kill(getpid(), SIGTERM);
	return NULL;
}

/* Writes a 640x480 MJPEG recording of DJ_N frames (DJ_BAD without SOI). */
static void write_mjpeg_rec(const char *path, uint8_t **jpg, size_t *len)
{
	static uint8_t rgb[DJ_W * DJ_H * 3];
	struct imgconv_jpeg *j = NULL;
	ck_assert_int_eq(imgconv_jpeg_new(&j), 0);
	FILE *f = fopen(path, "wb");
	struct v4l2rec_header hd = {.driver = "t",
	                            .card = "t",
	                            .bus_info = "t",
	                            .fourcc = V4L2_PIX_FMT_MJPEG,
	                            .width = DJ_W,
	                            .height = DJ_H,
	                            .interval_num = 1,
	                            .interval_den = 30,
	                            .comment = "written by test_config.c: a 640x480 MJPEG camera"};
	ck_assert_int_eq(v4l2rec_write_header(f, &hd), 0);
	for (int k = 0; k < DJ_N; k++) {
		for (int i = 0; i < DJ_W * DJ_H; i++) {
			rgb[3 * i] = rgb[3 * i + 1] = rgb[3 * i + 2] =
			    (uint8_t)((i % DJ_W) / 5 + (i / DJ_W) / 3 + 9 * k);
		}
		jpg[k] = malloc(DJ_CAP);
		ck_assert_int_eq(
		    imgconv_jpeg_encode_rgb(j, rgb, DJ_W, DJ_H, 85, jpg[k], DJ_CAP, &len[k]), 0);
		if (k == DJ_BAD) {
			jpg[k][0] = 0; /* no SOI: the driver drops it */
		}
		ck_assert_int_eq(v4l2rec_write_frame(f, 0, (uint32_t)k, 1000000 + k * 33333, jpg[k],
		                                     len[k], len[k]),
		                 0);
	}
	fclose(f);
	imgconv_jpeg_free(j);
}

/* Runs handeyed on the recording with [camera] decode = mode; checks its frame ring. */
static void run_decode_mode(const char *dir, const char *rec, const char *mode, uint8_t **jpg,
                            const size_t *len)
{
	char conf[256], err[ERRLEN] = "";
	snprintf(conf, sizeof(conf), "%s/handeyed.conf", dir);
	FILE *f = fopen(conf, "w");
	fprintf(f,
	        "[camera]\nsource = v4l2-fake:%s\ndecode = %s\n[tracker]\n"
	        "port = %d\nbind = 127.0.0.1\n[lcm]\nurl = memq://\n[calibration]\n"
	        "state_dir = %s/state\n",
	        rec, mode, 33000 + (int)(getpid() % 1000), dir);
	fclose(f);
	struct hed *h = NULL;
	ck_assert_msg(hed_new(conf, &h, err, sizeof(err)) == 0, "%s", err);
	pthread_t th;
	ck_assert_int_eq(pthread_create(&th, NULL, stop_after_recording, h), 0);
	ck_assert_int_eq(hed_run(h), 0);
	pthread_join(th, NULL);
	/*
	 * keep_fps 15 of 30 keeps every other frame of 0, 2, 3, 4, 5 (1 has no
	 * SOI: the driver drops it). Which ones depends on when the loop read
	 * them: the recording's clock is not monotonic, so frames are placed by
	 * the lower envelope of (stamp, read time), and a loop that starts late
	 * reads the first frames in a burst. So: 2 or 3 frames, never two
	 * neighbours, never frame 1, each one the recording's own.
	 */
	uint64_t n = ring_head(h->frames);
	ck_assert_msg(n >= 2 && n <= 3, "%llu frames kept", (unsigned long long)n);
	int deferred = !strcmp(mode, "deferred");
	static uint8_t gray[DJ_W * DJ_H];
	struct imgconv_jpeg *j = NULL;
	ck_assert_int_eq(imgconv_jpeg_new(&j), 0);
	for (uint64_t i = 0; i < n; i++) {
		const struct pair_frame *fr = ring_get(h->frames, i);
		uint32_t k = fr->sequence;
		ck_assert_uint_lt(k, DJ_N);
		ck_assert_uint_ne(k, DJ_BAD);
		if (i > 0) {
			const struct pair_frame *prev = ring_get(h->frames, i - 1);
			ck_assert_uint_ge(k, prev->sequence + 2);
		}
		ck_assert_int_eq(fr->width, DJ_W);
		ck_assert_int_eq(fr->height, DJ_H);
		ck_assert_int_eq(fr->format, deferred ? PAIR_JPEG : PAIR_GRAY);
		if (deferred) {
			ck_assert_uint_eq(fr->payload_len, len[k]);
			ck_assert_mem_eq(pair_frame_pixels(fr), jpg[k], len[k]);
			continue;
		}
		ck_assert_uint_eq(fr->payload_len, (uint32_t)(DJ_W * DJ_H));
		ck_assert_int_eq(imgconv_jpeg_gray(j, jpg[k], len[k], gray, DJ_W, DJ_H, DJ_W, 1),
		                 0);
		ck_assert_mem_eq(pair_frame_pixels(fr), gray, sizeof(gray));
	}
	imgconv_jpeg_free(j);
	ck_assert_uint_eq(h->s[HED_CAM].samples, n);
	hed_free(h);
}

/*
 * handeyed over a fake MJPEG camera: deferred (the default) keeps each kept
 * frame's JPEG in the ring exactly as recorded; capture keeps gray pixels
 * equal to a decode of the same JPEG.
 */
START_TEST(daemon_ring_deferred_and_capture)
{
	char dir[] = "/tmp/test_config.XXXXXX", rec[128], log[160], cmd[200];
	uint8_t *jpg[DJ_N];
	size_t len[DJ_N];
	ck_assert_ptr_nonnull(mkdtemp(dir));
	snprintf(rec, sizeof(rec), "%s/cam.rec", dir);
	write_mjpeg_rec(rec, jpg, len);
	snprintf(log, sizeof(log), "%s/log.txt", dir);
	ck_assert_ptr_nonnull(freopen(log, "w", stderr));
	run_decode_mode(dir, rec, "deferred", jpg, len);
	run_decode_mode(dir, rec, "capture", jpg, len);
	fflush(stderr);
	FILE *f = fopen(log, "r");
	char line[1024];
	int said = 0, opened = 0;
	while (f && fgets(line, sizeof(line), f)) {
		said += strstr(line, "; MJPEG kept compressed, decoded by the worker (decode = "
		                     "deferred)") != NULL;
		opened += strstr(line, "open (v4l2-fake): 640x480") != NULL;
	}
	ck_assert_ptr_nonnull(f);
	fclose(f);
	ck_assert_int_eq(opened, 2);
	ck_assert_int_eq(said, 1); /* the deferred run's open only */
	for (int k = 0; k < DJ_N; k++) {
		free(jpg[k]);
	}
	snprintf(cmd, sizeof(cmd), "rm -rf '%s'", dir);
	ck_assert_int_eq(system(cmd), 0);
}
END_TEST

static Suite *config_suite(void)
{
	Suite *s = suite_create("config");
	TCase *tc = tcase_create("config");
	tcase_add_test(tc, shipped_file_is_the_defaults);
	tcase_add_test(tc, empty_is_the_defaults);
	tcase_add_test(tc, values_are_read);
	tcase_add_test(tc, unknown_key_names_line);
	tcase_add_test(tc, bad_values_name_line);
	tcase_add_test(tc, duplicate_and_syntax_name_line);
	tcase_add_test(tc, cross_checks_name_line);
	tcase_add_test(tc, too_long_string);
	tcase_add_test(tc, missing_file);
	tcase_add_test(tc, failure_leaves_output_untouched);
	tcase_add_test(tc, ring_capacities);
	tcase_add_test(tc, downscale_key);
	tcase_add_test(tc, downscale_auto_sizes);
	tcase_add_test(tc, intrinsics_scaled_agree_with_opencv);
	tcase_add_test(tc, intrinsics_size_mismatch);
	tcase_add_test(tc, daemon_start_downscaled);
	tcase_add_test(tc, daemon_start_settled_smaller);
	tcase_add_test(tc, daemon_tracker_coalesced_keeps_stamps);
	tcase_add_test(tc, decode_key);
	tcase_add_test(tc, daemon_ring_deferred_and_capture);
	/* Python's first import of cv2 on a cold machine, and the daemon runs */
	tcase_set_timeout(tc, 30);
	suite_add_tcase(s, tc);
	return s;
}

int main(void)
{
	SRunner *sr = srunner_create(config_suite());
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int nf = srunner_ntests_failed(sr);
	srunner_free(sr);
	return nf == 0 ? EXIT_SUCCESS : EXIT_FAILURE;
}

/*
 * test_config.c: handeyed's INI configuration (daemon/config.h): the shipped
 * daemon/handeyed.conf equals the built-in defaults, every kind of error
 * names the file and the right line, ranges and cross-key checks, and the
 * ring capacities derived from the configuration.
 */
#include <check.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "daemon/config.h"

#define ERRLEN 512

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
	/* (25 s window + 10 s margin) x 15 frames/s + 2 */
	ck_assert_uint_eq(cfg_frame_capacity(&c), 527);
	/* (25 + 10) s x 60 Hz x 1.25 jitter room + 16 */
	ck_assert_uint_eq(cfg_pose_capacity(&c), 2641);
	c.keep_fps = 15;
	c.max_window_s = 10;
	c.solve_margin_s = 5;
	ck_assert_uint_eq(cfg_frame_capacity(&c), 227);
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

/*
 * test_lcm.c: the daemon's LCM side (daemon/pub.h) and the generated types:
 * commands over memq:// and over loopback multicast (udpm, ttl=0, after
 * `ip route add 224.0.0.0/4 dev lo`), only the configured channel (a
 * regex-looking name is taken literally), undecodable and truncated
 * messages counted and dropped, the bounded queue, result/status reaching a
 * client, message sizes far below LCM's 64 kB fragmentation point, the
 * JSON checked by Python's json module, and the Java jar for lcm-spy.
 */
#include <check.h>
#include <errno.h>
#include <lcm/lcm.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "daemon/pub.h"
#include "daemon/wire.h"

#define ERRLEN 512
#define JSON_MAX 8192
#define UNFRAGMENTED_MAX 65000 /* udpm sends larger messages as fragments */
#define HANDLE_MS 200

static char url[128];

/* A loopback multicast URL on a port of our own (other suites run at once). */
static void setup_udpm(void)
{
	int rc = system("ip route add 224.0.0.0/4 dev lo 2>/dev/null || "
	                "ip route show 224.0.0.0/4 | grep -q lo");
	(void)rc;
	snprintf(url, sizeof(url), "udpm://239.255.76.67:%d?ttl=0", 17000 + (int)(getpid() % 2000));
}

static const struct pub_channels chans = {
    .command = "HANDEYE.CMD", .result = "HANDEYE_RESULT", .status = "HANDEYE_STATUS"};

static handeye_command_t command(int64_t seq, int action, const char *sender)
{
	handeye_command_t m = {.utime = 123,
	                       .seq = seq,
	                       .sender = (char *)sender,
	                       .action = (int8_t)action,
	                       .window_s = 12.5};
	return m;
}

START_TEST(memq_round_trip)
{
	struct pub *p;
	char err[ERRLEN];
	struct pub_command c;
	ck_assert_int_eq(pub_open("memq://", &chans, 0, &p, err, sizeof(err)), 0);
	ck_assert_int_ge(pub_fd(p), 0);
	handeye_command_t m = command(7, HANDEYE_COMMAND_T_CALIBRATE, "ctl:1");
	ck_assert_int_eq(pub_command(p, &m), 0);
	ck_assert_int_gt(pub_handle(p, HANDLE_MS), 0);
	ck_assert_int_eq(pub_next_command(p, &c), 1);
	ck_assert_int_eq(c.seq, 7);
	ck_assert_int_eq(c.action, HANDEYE_COMMAND_T_CALIBRATE);
	ck_assert(c.window_s == 12.5);
	ck_assert_str_eq(c.sender, "ctl:1");
	ck_assert_int_gt(c.rx_mono_ns, 0);
	ck_assert_int_eq(pub_next_command(p, &c), 0);
	ck_assert_uint_eq(pub_bad(p), 0);
	pub_close(p);
	pub_close(NULL);
}
END_TEST

START_TEST(bad_channel_names)
{
	struct pub *p = (struct pub *)0x1;
	char err[ERRLEN];
	struct pub_channels bad = chans;
	bad.command = "";
	ck_assert_int_eq(pub_open("memq://", &bad, 0, &p, err, sizeof(err)), -EINVAL);
	ck_assert_ptr_eq(p, (struct pub *)0x1);
	ck_assert_int_lt(pub_open("nosuchprovider://", &chans, 0, &p, err, sizeof(err)), 0);
}
END_TEST

/* Publishes raw bytes on a channel with our own LCM handle. */
static void raw_publish(lcm_t *l, const char *channel, const void *buf, size_t n)
{
	ck_assert_int_eq(lcm_publish(l, channel, buf, (unsigned)n), 0);
}

/* Handles until nothing more arrives within HANDLE_MS. */
static void drain(struct pub *p)
{
	while (pub_handle(p, HANDLE_MS) > 0) {
	}
}

START_TEST(udpm_only_our_channel_and_bad_input)
{
	struct pub *p;
	char err[ERRLEN];
	struct pub_command c;
	unsigned char buf[512];
	setup_udpm();
	ck_assert_msg(pub_open(url, &chans, 0, &p, err, sizeof(err)) == 0, "%s", err);
	lcm_t *l = lcm_create(url);
	ck_assert_ptr_nonnull(l);
	handeye_command_t m = command(9, HANDEYE_COMMAND_T_STATUS, "raw");
	int n = handeye_command_t_encode(buf, 0, sizeof(buf), &m);
	ck_assert_int_gt(n, 0);
	/* a name the regex "HANDEYE.CMD" would match, and a longer one: not ours */
	raw_publish(l, "HANDEYEXCMD", buf, (size_t)n);
	raw_publish(l, "HANDEYE.CMDS", buf, (size_t)n);
	/* garbage, a truncated message, trailing bytes: counted, dropped */
	unsigned char junk[64];
	for (size_t i = 0; i < sizeof(junk); i++) {
		junk[i] = (unsigned char)(i * 37 + 11);
	}
	raw_publish(l, "HANDEYE.CMD", junk, sizeof(junk));
	raw_publish(l, "HANDEYE.CMD", buf, (size_t)n - 3);
	memcpy(junk, buf, (size_t)n);
	junk[n] = 0;
	raw_publish(l, "HANDEYE.CMD", junk, (size_t)n + 1);
	/* and the real thing */
	raw_publish(l, "HANDEYE.CMD", buf, (size_t)n);
	drain(p);
	ck_assert_uint_eq(pub_bad(p), 3);
	ck_assert_int_eq(pub_next_command(p, &c), 1);
	ck_assert_int_eq(c.seq, 9);
	ck_assert_int_eq(pub_next_command(p, &c), 0);
	/* a sender longer than the 63 bytes command_t allows is not a command */
	char longname[200];
	memset(longname, 'x', sizeof(longname) - 1);
	longname[sizeof(longname) - 1] = '\0';
	m = command(10, HANDEYE_COMMAND_T_STATUS, longname);
	n = handeye_command_t_encode(buf, 0, sizeof(buf), &m);
	raw_publish(l, "HANDEYE.CMD", buf, (size_t)n);
	drain(p);
	ck_assert_int_eq(pub_next_command(p, &c), 0);
	ck_assert_uint_eq(pub_bad(p), 4);
	lcm_destroy(l);
	pub_close(p);
}
END_TEST

START_TEST(queue_is_bounded)
{
	struct pub *p;
	char err[ERRLEN];
	struct pub_command c;
	ck_assert_int_eq(pub_open("memq://", &chans, 0, &p, err, sizeof(err)), 0);
	for (int i = 0; i < PUB_QUEUE + 5; i++) {
		handeye_command_t m = command(100 + i, HANDEYE_COMMAND_T_STATUS, "flood");
		ck_assert_int_eq(pub_command(p, &m), 0);
	}
	for (int i = 0; i < PUB_QUEUE + 5; i++) {
		pub_handle(p, 0);
	}
	ck_assert_uint_eq(pub_overflow(p), 5);
	int got = 0;
	while (pub_next_command(p, &c) == 1) {
		ck_assert_int_eq(c.seq, 100 + got);
		got++;
	}
	ck_assert_int_eq(got, PUB_QUEUE);
	pub_close(p);
}
END_TEST

/* A result with every string at the largest length the daemon produces. */
static void big_result(handeye_result_t *m, struct st_calib *c, char *reason, char *note,
                       char *sender)
{
	memset(c, 0, sizeof(*c));
	memset(c->r.method, 'm', sizeof(c->r.method) - 1);
	c->r.status = HE_STATUS_OK;
	c->r.sigma_rot_deg = 0.05;
	c->camera_ts_first = 1.5;
	c->tracker_ts_last = 86400.25;
	c->frames_used = 201;
	memset(reason, 'r', ST_NOTE_MAX - 1);
	reason[ST_NOTE_MAX - 1] = '\0';
	memset(note, 'n', ST_NOTE_MAX - 1);
	note[ST_NOTE_MAX - 1] = '\0';
	memset(sender, 's', ST_SENDER_MAX - 1);
	sender[ST_SENDER_MAX - 1] = '\0';
	pub_fill_result(m, c, "calibration", "ok", reason, 42, sender);
	m->note = note;
}

START_TEST(messages_are_never_fragmented)
{
	handeye_result_t m;
	struct st_calib c;
	char reason[ST_NOTE_MAX], note[ST_NOTE_MAX], sender[ST_SENDER_MAX];
	big_result(&m, &c, reason, note, sender);
	int n = handeye_result_t_encoded_size(&m);
	ck_assert_int_lt(n, 2048);
	ck_assert_int_lt(n, UNFRAGMENTED_MAX);
	handeye_status_t s;
	memset(&s, 0, sizeof(s));
	s.command_sender = sender;
	s.command_outcome = note;
	s.state = (char *)"capturing";
	s.last_accepted_sender = sender;
	s.calibration_method = c.r.method;
	s.calibration_note = note;
	s.stream_state[0] = s.stream_state[1] = (char *)"occluded";
	s.motion_hint = (char *)"tilt the scope further";
	s.check_state = (char *)"consistent";
	ck_assert_int_lt(handeye_status_t_encoded_size(&s), 2048);
}
END_TEST

/* Runs python3's json module over text; returns its exit status. */
static int python_json_check(const char *text, const char *keys)
{
	char path[] = "/tmp/test_lcm_json.XXXXXX", cmd[512];
	int fd = mkstemp(path);
	ck_assert_int_ge(fd, 0);
	ck_assert_int_eq(write(fd, text, strlen(text)), (ssize_t)strlen(text));
	close(fd);
	snprintf(
	    cmd, sizeof(cmd),
	    "/usr/bin/python3 -c 'import json,sys; d=json.load(open(\"%s\")); "
	    "missing=[k for k in \"%s\".split() if k not in d]; "
	    "print(\"missing:\", missing) if missing else None; sys.exit(1 if missing else 0)'",
	    path, keys);
	int rc = system(cmd);
	unlink(path);
	return rc;
}

START_TEST(json_has_every_field)
{
	handeye_result_t m;
	struct st_calib c;
	char reason[ST_NOTE_MAX], note[ST_NOTE_MAX], sender[ST_SENDER_MAX], buf[JSON_MAX];
	big_result(&m, &c, reason, note, sender);
	reason[10] = '"';
	note[3] = '\\';
	note[4] = '\n';
	int n = pub_result_json(&m, buf, sizeof(buf));
	ck_assert_int_gt(n, 0);
	/* the INTERFACES.md result fields, then the daemon's */
	ck_assert_int_eq(python_json_check(buf,
	                                   "status reason method T_marker_camera q_marker_camera "
	                                   "t_marker_camera_m scale_m_per_eye_unit time_offset_s "
	                                   "residual sigma pairs_used elapsed_ms kind note "
	                                   "command_seq command_sender current window "
	                                   "time_offset_host_s"),
	                 0);
	ck_assert_int_eq(pub_result_json(&m, buf, 100), -ENOSPC);
	handeye_status_t s;
	memset(&s, 0, sizeof(s));
	s.command_sender = sender;
	s.command_outcome = (char *)"done";
	s.state = (char *)"solving";
	s.last_accepted_sender = sender;
	s.calibration_method = (char *)"joint";
	s.calibration_note = note;
	s.stream_state[0] = (char *)"ok";
	s.stream_state[1] = (char *)"silent";
	s.motion_hint = (char *)"keep moving the scope";
	s.check_state = (char *)"consistent";
	s.stream_stalled_s[1] = 12.5;
	s.rate_hz[0] = 30;
	ck_assert_int_gt(pub_status_json(&s, buf, sizeof(buf)), 0);
	ck_assert_int_eq(python_json_check(buf, "state command_seq rate_hz drops bad fill_s motion "
	                                        "calibration commands_bad streams watchdog_ok"),
	                 0);
}
END_TEST

START_TEST(client_receives_answers)
{
	struct pub *d, *cl;
	char err[ERRLEN];
	handeye_result_t *r;
	handeye_status_t *st;
	setup_udpm();
	ck_assert_msg(pub_open(url, &chans, 0, &d, err, sizeof(err)) == 0, "%s", err);
	ck_assert_msg(pub_open(url, &chans, 1, &cl, err, sizeof(err)) == 0, "%s", err);
	struct st_calib c;
	memset(&c, 0, sizeof(c));
	c.r.status = HE_STATUS_REJECTED;
	c.r.pairs_used = 12;
	c.tracker_ts_first = 86399.75;
	handeye_result_t m;
	pub_fill_result(&m, &c, "calibration", "rejected", "rotate the scope about its own axis",
	                77, "ctl:9");
	ck_assert_int_eq(pub_result(d, &m), 0);
	handeye_status_t s;
	memset(&s, 0, sizeof(s));
	s.command_seq = 78;
	s.command_sender = (char *)"ctl:9";
	s.command_outcome = (char *)"done";
	s.state = (char *)"capturing";
	s.last_accepted_sender = (char *)"";
	s.calibration_method = (char *)"";
	s.calibration_note = (char *)"no calibration yet";
	s.stream_state[0] = s.stream_state[1] = (char *)"ok";
	s.motion_hint = (char *)"enough motion: calibrate now";
	s.motion_ready = 1;
	s.motion_progress = 1;
	s.check_state = (char *)"consistent";
	ck_assert_int_eq(pub_status(d, &s), 0);
	drain(cl);
	ck_assert_int_eq(pub_take_result(cl, &r), 1);
	ck_assert_int_eq(r->command_seq, 77);
	ck_assert_str_eq(r->status, "rejected");
	ck_assert_str_eq(r->reason, "rotate the scope about its own axis");
	ck_assert_int_eq(r->pairs_used, 12);
	ck_assert(r->tracker_ts_first == 86399.75);
	ck_assert_int_eq(pub_take_result(cl, &r), 0);
	ck_assert_int_eq(pub_take_status(cl, &st), 1);
	ck_assert_int_eq(st->command_seq, 78);
	ck_assert_str_eq(st->calibration_note, "no calibration yet");
	ck_assert_str_eq(st->motion_hint, "enough motion: calibrate now");
	ck_assert(st->motion_ready && st->motion_progress == 1);
	pub_close(cl);
	pub_close(d);
}
END_TEST

START_TEST(java_jar_for_spy)
{
	/* built by `make` (proto/module.mk); run from the tree root like every suite */
	const char *jar = getenv("B") ? NULL : "build/share/handeye-lcm.jar";
	char path[256], cmd[512];
	snprintf(path, sizeof(path), "%s", jar ? jar : "");
	if (!jar) {
		snprintf(path, sizeof(path), "%s/share/handeye-lcm.jar", getenv("B"));
	}
	ck_assert_msg(access(path, R_OK) == 0, "%s missing: run make", path);
	snprintf(cmd, sizeof(cmd),
	         "unzip -l '%s' | grep -c 'handeye/\\(command_t\\|result_t\\|status_t\\).class' "
	         "| grep -qx 3",
	         path);
	ck_assert_int_eq(system(cmd), 0);
	/* the Java result_t has the fields of the .lcm (same source as the C) */
	snprintf(cmd, sizeof(cmd),
	         "javap -cp '/usr/share/java/lcm.jar:%s' handeye.result_t | "
	         "grep -c 'public \\(double\\[\\]\\[\\] T_marker_camera\\|java.lang.String note\\|"
	         "long command_seq\\|double tracker_ts_first\\);' | grep -qx 4",
	         path);
	ck_assert_int_eq(system(cmd), 0);
}
END_TEST

/* Writes a big-endian int32 at p. */
static void put_be32(unsigned char *p, int32_t v)
{
	uint32_t u = (uint32_t)v;
	p[0] = (unsigned char)(u >> 24);
	p[1] = (unsigned char)(u >> 16);
	p[2] = (unsigned char)(u >> 8);
	p[3] = (unsigned char)u;
}

/*
 * The forged commands that crashed lcm-gen's decoder or leaked memory: a
 * negative, huge or zero sender length, a sender without its NUL, a NUL
 * inside, trailing bytes, another type's fingerprint. Each is refused by
 * wire_decode_command (the daemon's decode path) with nothing allocated.
 */
START_TEST(forged_commands_refused)
{
	unsigned char buf[256], f[256];
	handeye_command_t m = command(5, HANDEYE_COMMAND_T_STATUS, "A"), d;
	int n = handeye_command_t_encode(buf, 0, sizeof(buf), &m);
	ck_assert_int_eq(n, 8 + 8 + 8 + 4 + 2 + 1 + 8);
	const char *why = NULL;
	ck_assert_int_eq(wire_decode_command(buf, (size_t)n, &d, &why), 0);
	ck_assert_str_eq(d.sender, "A");
	handeye_command_t_decode_cleanup(&d);
	const int32_t lens[] = {-1, INT32_MIN, 0, 3, 64, 1 << 30, INT32_MAX};
	for (size_t i = 0; i < sizeof(lens) / sizeof(lens[0]); i++) {
		memcpy(f, buf, (size_t)n);
		put_be32(f + 24, lens[i]);
		ck_assert_int_eq(wire_decode_command(f, (size_t)n, &d, &why), -EBADMSG);
		ck_assert_ptr_nonnull(why);
		ck_assert_ptr_null(d.sender);
	}
	/* "A" followed by 'B' where the NUL belongs (the out-of-bounds echo) */
	memcpy(f, buf, (size_t)n);
	f[29] = 'B';
	ck_assert_int_eq(wire_decode_command(f, (size_t)n, &d, &why), -EBADMSG);
	ck_assert_str_eq(why, "string not NUL-terminated (or a NUL inside)");
	/* a NUL inside: "A\0" as a 3-byte string (with the rest shifted) */
	memcpy(f, buf, 24);
	put_be32(f + 24, 3);
	f[28] = 'A';
	f[29] = 0;
	f[30] = 0;
	memcpy(f + 31, buf + 30, (size_t)n - 30);
	ck_assert_int_eq(wire_decode_command(f, (size_t)n + 1, &d, &why), -EBADMSG);
	/* every truncation, and a trailing byte */
	for (int k = 0; k < n; k++) {
		ck_assert_int_eq(wire_decode_command(buf, (size_t)k, &d, &why), -EBADMSG);
	}
	memcpy(f, buf, (size_t)n);
	f[n] = 0;
	ck_assert_int_eq(wire_decode_command(f, (size_t)n + 1, &d, &why), -EBADMSG);
	ck_assert_str_eq(why, "trailing bytes after the last field");
	/* a status_t is not a command */
	f[0] ^= 0x40;
	ck_assert_int_eq(wire_decode_command(f, (size_t)n, &d, &why), -EBADMSG);
	ck_assert_str_eq(why, "fingerprint of another type");
	ck_assert_int_eq(wire_decode_command(NULL, 0, &d, &why), -EBADMSG);
}
END_TEST

/*
 * Every field of result_t and status_t set: each decodes through wire.h to
 * what was sent (the layouts generated from proto/ agree with lcm-gen's
 * encoder: a field the generator missed would make the size check fail),
 * every truncation is refused, and a string over WIRE_STRING_MAX too.
 */
START_TEST(every_type_round_trips)
{
	static unsigned char buf[16384];
	handeye_result_t r, rd;
	memset(&r, 0, sizeof(r));
	r.command_sender = (char *)"ctl:1";
	r.kind = (char *)"calibration";
	r.status = (char *)"ok";
	r.reason = (char *)"";
	r.method = (char *)"nonlin-eq15";
	r.note = (char *)"n";
	r.report_path = (char *)"/var/lib/handeyed/report/index.html";
	r.T_marker_camera[3][3] = 1.0;
	r.poses_used = 77;
	r.current_utime = 99;
	int n = handeye_result_t_encode(buf, 0, sizeof(buf), &r);
	ck_assert_int_gt(n, 0);
	ck_assert_int_eq(wire_decode_result(buf, (size_t)n, &rd, NULL), 0);
	ck_assert_str_eq(rd.method, "nonlin-eq15");
	ck_assert_int_eq(rd.poses_used, 77);
	ck_assert_int_eq(rd.current_utime, 99);
	ck_assert_str_eq(rd.report_path, "/var/lib/handeyed/report/index.html");
	handeye_result_t_decode_cleanup(&rd);
	for (int k = 8; k < n; k += 7) {
		ck_assert_int_eq(wire_decode_result(buf, (size_t)k, &rd, NULL), -EBADMSG);
	}
	handeye_status_t st, sd;
	memset(&st, 0, sizeof(st));
	st.command_sender = st.command_outcome = st.last_accepted_sender = (char *)"";
	st.state = (char *)"capturing";
	st.calibration_method = (char *)"m";
	st.calibration_note = (char *)"";
	st.stream_state[0] = (char *)"ok";
	st.stream_state[1] = (char *)"occluded";
	st.motion_hint = (char *)"";
	st.check_state = (char *)"consistent";
	st.tracker_frames_without_body = 12;
	st.watchdog_ok = 1;
	n = handeye_status_t_encode(buf, 0, sizeof(buf), &st);
	ck_assert_int_gt(n, 0);
	ck_assert_int_eq(wire_decode_status(buf, (size_t)n, &sd, NULL), 0);
	ck_assert_str_eq(sd.stream_state[1], "occluded");
	ck_assert_int_eq(sd.tracker_frames_without_body, 12);
	ck_assert_int_eq(sd.watchdog_ok, 1);
	ck_assert_str_eq(sd.check_state, "consistent");
	handeye_status_t_decode_cleanup(&sd);
	static char big[WIRE_STRING_MAX + 2];
	memset(big, 'x', sizeof(big) - 1);
	st.calibration_note = big;
	n = handeye_status_t_encode(buf, 0, sizeof(buf), &st);
	ck_assert_int_gt(n, 0);
	ck_assert_int_eq(wire_decode_status(buf, (size_t)n, &sd, NULL), -EBADMSG);
}
END_TEST

/* Names from the network are logged escaped: no forged line, no terminal escape. */
START_TEST(escape_for_the_log)
{
	char out[64];
	ck_assert_str_eq(wire_escape("ctl:1", out, sizeof(out)), "ctl:1");
	ck_assert_str_eq(wire_escape("a\nhandeyed: ok", out, sizeof(out)), "a\\x0ahandeyed: ok");
	ck_assert_str_eq(wire_escape("\x1b[31m\\\xff", out, sizeof(out)), "\\x1b[31m\\x5c\\xff");
	ck_assert_str_eq(wire_escape(NULL, out, sizeof(out)), "");
	ck_assert_str_eq(wire_escape("\n\n", out, 6), "\\x0a"); /* whole escapes only */
}
END_TEST

/* The kernel's count of UDP datagrams dropped for a full socket buffer. */
static uint64_t udp_rcvbuf_errors(void)
{
	char head[512], vals[512];
	unsigned long long v = 0;
	FILE *f = fopen("/proc/net/snmp", "r");
	ck_assert_ptr_nonnull(f);
	while (fgets(head, sizeof(head), f) && fgets(vals, sizeof(vals), f)) {
		if (strncmp(head, "Udp:", 4)) {
			continue;
		}
		char *h = head, *v2 = vals, *hs, *vs;
		for (char *ht = strtok_r(h, " \n", &hs), *vt = strtok_r(v2, " \n", &vs); ht && vt;
		     ht = strtok_r(NULL, " \n", &hs), vt = strtok_r(NULL, " \n", &vs)) {
			if (!strcmp(ht, "RcvbufErrors")) {
				v = strtoull(vt, NULL, 10);
			}
		}
		break;
	}
	fclose(f);
	return v;
}

/*
 * A burst of junk never hides a valid command: 20 times 1000 junk messages
 * and then a command; every command comes out once, every junk message is
 * counted (LCM's own queue of 30 per subscription lost them before).
 */
START_TEST(burst_of_junk_loses_nothing)
{
	struct pub *p;
	char err[ERRLEN];
	struct pub_command c;
	unsigned char buf[256], junk[46];
	setup_udpm();
	ck_assert_msg(pub_open(url, &chans, 0, &p, err, sizeof(err)) == 0, "%s", err);
	lcm_t *l = lcm_create(url);
	ck_assert_ptr_nonnull(l);
	memset(junk, 0xa5, sizeof(junk));
	uint64_t drops0 = udp_rcvbuf_errors();
	int got = 0;
	for (int round = 0; round < 20; round++) {
		for (int i = 0; i < 1000; i++) {
			raw_publish(l, "HANDEYE.CMD", junk, sizeof(junk));
			if (i % 10 == 9) {
				usleep(
				    1000); /* paced: the socket buffer holds ~150 such datagrams */
			}
		}
		handeye_command_t m = command(1000 + round, HANDEYE_COMMAND_T_STATUS, "burst");
		int n = handeye_command_t_encode(buf, 0, sizeof(buf), &m);
		raw_publish(l, "HANDEYE.CMD", buf, (size_t)n);
		usleep(20000);
		drain(p);
		while (pub_next_command(p, &c) == 1) {
			ck_assert_int_eq(c.seq, 1000 + got);
			got++;
		}
		ck_assert_int_eq(got, round + 1);
	}
	/* every one the kernel delivered (on a loaded machine it may drop a few for a
	 * full socket buffer before LCM's thread reads them: those are not ours) */
	uint64_t kernel = udp_rcvbuf_errors() - drops0;
	ck_assert_msg(pub_bad(p) + kernel >= 20000 && pub_bad(p) <= 20000,
	              "%llu counted, %llu dropped by the kernel", (unsigned long long)pub_bad(p),
	              (unsigned long long)kernel);
	ck_assert_uint_eq(pub_overflow(p), 0);
	lcm_destroy(l);
	pub_close(p);
}
END_TEST

static Suite *lcm_suite(void)
{
	Suite *s = suite_create("lcm");
	TCase *tc = tcase_create("lcm");
	tcase_set_timeout(tc, 30);
	tcase_add_test(tc, memq_round_trip);
	tcase_add_test(tc, forged_commands_refused);
	tcase_add_test(tc, every_type_round_trips);
	tcase_add_test(tc, escape_for_the_log);
	tcase_add_test(tc, burst_of_junk_loses_nothing);
	tcase_add_test(tc, bad_channel_names);
	tcase_add_test(tc, udpm_only_our_channel_and_bad_input);
	tcase_add_test(tc, queue_is_bounded);
	tcase_add_test(tc, messages_are_never_fragmented);
	tcase_add_test(tc, json_has_every_field);
	tcase_add_test(tc, client_receives_answers);
	tcase_add_test(tc, java_jar_for_spy);
	suite_add_tcase(s, tc);
	return s;
}

int main(void)
{
	SRunner *sr = srunner_create(lcm_suite());
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int nf = srunner_ntests_failed(sr);
	srunner_free(sr);
	return nf == 0 ? EXIT_SUCCESS : EXIT_FAILURE;
}

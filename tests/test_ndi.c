/*
 * test_ndi.c: the NDI Combined API protocol functions and the serial driver
 * against a fake device on a pty that answers from a recorded conversation
 * (tests/data/ndi_session.txt, constructed from the API guide's formats; see
 * its header): CRC errors, an unsolicited reset, a failing port and a cable
 * pull included. A pty cannot carry a serial break, so the fake takes the
 * driver's tcflush() right before tcsendbreak() (reported to the master in
 * packet mode, TIOCPKT) as the break.
 */
#include <check.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "drivers/ndi.h"
#include "drivers/ndi_fake.h"
#include "drivers/tracker.h"

#define SESSION "tests/data/ndi_session"

START_TEST(crc_vectors)
{
	char buf[32];

	/* the replies every Combined API user knows */
	ck_assert_uint_eq(ndi_crc16("RESET", 5), 0xBE6F);
	ck_assert_uint_eq(ndi_crc16("OKAY", 4), 0xA896);
	ck_assert_uint_eq(ndi_crc16("INIT:", 5), 0xE3A5);
	ck_assert_int_eq(ndi_frame_command("TX:0001", buf, sizeof(buf)), 12);
	ck_assert_str_eq(buf, "TX:0001031A\r");
	ck_assert_int_eq(ndi_frame_command("INIT", buf, sizeof(buf)), -EINVAL);
	ck_assert_int_eq(ndi_frame_command("TX:0001", buf, 8), -ENOSPC);
	ck_assert_int_eq(ndi_check_reply("OKAYA896", 8), 4);
	ck_assert_int_eq(ndi_check_reply("OKAYa896", 8), 4);
	ck_assert_int_eq(ndi_check_reply("OKAYA897", 8), -EBADMSG);
	ck_assert_int_eq(ndi_check_reply("OKAYA89", 7), -EBADMSG);
	ck_assert_int_eq(ndi_check_reply("A89", 3), -EBADMSG);
	ck_assert(ndi_reply_is("OKAY", 4, "OKAY"));
	ck_assert(!ndi_reply_is("OKAYX", 5, "OKAY"));
	int code = -1;
	ck_assert(ndi_reply_error("ERROR0D", 7, &code));
	ck_assert_int_eq(code, 0x0D);
	ck_assert(!ndi_reply_error("ERROR0", 6, &code));
	ck_assert(!ndi_reply_error("ERROR0DX", 8, &code));
}
END_TEST

START_TEST(phsr_and_tx_parse)
{
	struct ndi_phsr ph;
	struct ndi_tx tx;
	const char *t = "04"
	                "01+05000+05000+05000+05000-012345+067890-175000+01234"
	                "0000003100000ABC\n"
	                "02MISSING0000007100000ABC\n"
	                "03DISABLED\n"
	                "0AUNOCCUPIED\n"
	                "0000";

	ck_assert_int_eq(ndi_parse_phsr("020100102001", 12, &ph), 0);
	ck_assert_int_eq(ph.n, 2);
	ck_assert_int_eq(ph.handle[1], 2);
	ck_assert_int_eq(ph.status[1], 1);
	ck_assert_int_eq(ndi_parse_phsr("0201001", 7, &ph), -EBADMSG);
	ck_assert_int_eq(ndi_parse_phsr("00", 2, &ph), 0);
	ck_assert_int_eq(ndi_parse_phsr("FF", 2, &ph), -EBADMSG);

	ck_assert_int_eq(ndi_parse_tx(t, strlen(t), &tx), 0);
	ck_assert_int_eq(tx.n, 3);
	ck_assert_int_eq(tx.tools[0].state, NDI_TOOL_OK);
	ck_assert_double_eq_tol(tx.tools[0].q[0], 0.5, 1e-12);
	ck_assert_double_eq_tol(tx.tools[0].t_mm[0], -123.45, 1e-9);
	ck_assert_double_eq_tol(tx.tools[0].t_mm[1], 678.90, 1e-9);
	ck_assert_double_eq_tol(tx.tools[0].t_mm[2], -1750.00, 1e-9);
	ck_assert_double_eq_tol(tx.tools[0].err_mm, 0.1234, 1e-12);
	ck_assert_uint_eq(tx.tools[0].frame, 0xABC);
	ck_assert_uint_eq(tx.tools[0].port_status, 0x31);
	ck_assert_int_eq(tx.tools[1].state, NDI_TOOL_MISSING);
	ck_assert_uint_eq(tx.tools[1].port_status, 0x71);
	ck_assert_int_eq(tx.tools[2].state, NDI_TOOL_DISABLED);
	ck_assert(!tx.tools[2].has_frame);
}
END_TEST

/* Each must be refused, and leave ret alone. */
static const char *const bad_tx[] = {
    "",
    "01",
    "0101+05000+05000+05000+05000-012345+067890-175000+012340000003100000ABC\n",     /* no sys */
    "0101+05000+05000+05000+05000-012345+067890-175000+012340000003100000ABC0000",   /* no LF */
    "0101+05000+05000+05000+05000-012345+067890-175000+01234000000310000ABC\n0000",  /* 7 hex */
    "0101+09000+05000+05000+05000-012345+067890-175000+012340000003100000ABC\n0000", /* |q| */
    "0101+05000+05000+05000+05000-012345+067890-175000-012340000003100000ABC\n0000", /* err<0 */
    "0101+05000+05000+05000+0500X-012345+067890-175000+012340000003100000ABC\n0000",
    "0101 05000+05000+05000+05000-012345+067890-175000+012340000003100000ABC\n0000",
    "0100MISSING0000007100000ABC\n0000", /* handle 0 */
    "0101MISSING\n0000",                 /* missing without status/frame */
    "0101MISSIN0000007100000ABC\n0000",
    "19", /* 25 handles */
    "0101MISSING0000007100000ABC\n00001",
};

START_TEST(tx_malformed)
{
	struct ndi_tx tx, before;

	memset(&tx, 0x3c, sizeof(tx));
	before = tx;
	ck_assert_msg(ndi_parse_tx(bad_tx[_i], strlen(bad_tx[_i]), &tx) == -EBADMSG, "accepted %s",
	              bad_tx[_i]);
	ck_assert(memcmp(&tx, &before, sizeof(tx)) == 0);
}
END_TEST

START_TEST(tx_format_round_trip)
{
	unsigned seed = 77;
	char buf[NDI_MAX_REPLY];

	for (int it = 0; it < 500; it++) {
		struct ndi_tx a = {0}, b;
		a.n = 1 + rand_r(&seed) % NDI_MAX_HANDLES;
		a.system_status = (uint16_t)rand_r(&seed);
		for (int i = 0; i < a.n; i++) {
			struct ndi_tool *t = &a.tools[i];
			double q[4], n = 0;
			t->handle = i + 1;
			t->state = rand_r(&seed) % 3;
			t->has_frame = 1;
			t->frame = (uint32_t)rand_r(&seed);
			t->port_status = (uint32_t)rand_r(&seed);
			for (int k = 0; k < 4; k++) {
				q[k] = rand_r(&seed) / (double)RAND_MAX - 0.5;
				n += q[k] * q[k];
			}
			for (int k = 0; k < 4; k++) {
				t->q[k] = round(q[k] / sqrt(n) * 1e4) / 1e4;
			}
			for (int k = 0; k < 3; k++) {
				t->t_mm[k] = (rand_r(&seed) % 1999999 - 999999) / 100.0;
			}
			t->err_mm = (rand_r(&seed) % 99999) / 1e4;
		}
		int len = ndi_format_tx(&a, buf, sizeof(buf));
		ck_assert_int_gt(len, 0);
		int blen = ndi_check_reply(buf, (size_t)len);
		ck_assert_int_eq(blen, len - 4);
		ck_assert_int_eq(ndi_parse_tx(buf, (size_t)blen, &b), 0);
		ck_assert_int_eq(b.n, a.n);
		ck_assert_uint_eq(b.system_status, a.system_status);
		for (int i = 0; i < a.n; i++) {
			ck_assert_int_eq(b.tools[i].state, a.tools[i].state);
			ck_assert_uint_eq(b.tools[i].frame, a.tools[i].frame);
			if (a.tools[i].state == NDI_TOOL_OK) {
				for (int k = 0; k < 3; k++) {
					ck_assert_double_eq_tol(b.tools[i].t_mm[k],
					                        a.tools[i].t_mm[k], 1e-9);
				}
				ck_assert_double_eq_tol(b.tools[i].q[3], a.tools[i].q[3], 1e-12);
			}
		}
	}
}
END_TEST

START_TEST(recording_lines)
{
	char esc[128], line[160];
	struct ndi_rec_entry e;
	const char raw[] = "01MISSING\n0000\\x\x01";

	ck_assert_int_gt(ndi_rec_escape(raw, sizeof(raw) - 1, esc, sizeof(esc)), 0);
	ck_assert_str_eq(esc, "01MISSING\\n0000\\\\x\\x01");
	snprintf(line, sizeof(line), "12.5 < %s", esc);
	ck_assert_int_eq(ndi_rec_parse(line, &e), 1);
	ck_assert_double_eq(e.t, 12.5);
	ck_assert_int_eq(e.dir, '<');
	ck_assert_uint_eq(e.len, sizeof(raw) - 1);
	ck_assert(memcmp(e.text, raw, e.len) == 0);
	strcpy(line, "# comment");
	ck_assert_int_eq(ndi_rec_parse(line, &e), 0);
	strcpy(line, "1.0 ! break");
	ck_assert_int_eq(ndi_rec_parse(line, &e), 1);
	ck_assert_str_eq(e.text, "break");
	const char *bad[] = {"x > INIT",  "1.0 ? INIT", "1.0 >INIT",
	                     "-1 > INIT", "1.0 < \\q",  "1.0 < \\x4"};
	for (int i = 0; i < 6; i++) {
		strcpy(line, bad[i]);
		ck_assert_msg(ndi_rec_parse(line, &e) == -EBADMSG, "%s", bad[i]);
	}
	ck_assert_int_eq(ndi_rec_escape("abc", 3, esc, 3), -ENOSPC);
}
END_TEST

static int64_t mono_ns(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static double json_num(const char *path, const char *key)
{
	static char buf[4096];
	char pat[64];
	FILE *f = fopen(path, "r");
	size_t n = fread(buf, 1, sizeof(buf) - 1, f);
	buf[n] = '\0';
	fclose(f);
	snprintf(pat, sizeof(pat), "\"%s\": ", key);
	char *p = strstr(buf, pat);
	ck_assert_msg(p != NULL, "%s", key);
	return strtod(p + strlen(pat), NULL);
}

/* Reads the golden TUM: n rows of 8 numbers. */
static int load_tum(const char *path, double (*rows)[8], int cap)
{
	FILE *f = fopen(path, "r");
	char line[256];
	int n = 0;

	while (fgets(line, sizeof(line), f) && n < cap) {
		if (line[0] != '#' && sscanf(line, "%lf %lf %lf %lf %lf %lf %lf %lf", &rows[n][0],
		                             &rows[n][1], &rows[n][2], &rows[n][3], &rows[n][4],
		                             &rows[n][5], &rows[n][6], &rows[n][7]) == 8) {
			n++;
		}
	}
	fclose(f);
	return n;
}

START_TEST(driver_against_fake_device)
{
	static double gold[256][8];
	static struct trk_sample s[256];
	struct ndi_fake *fake = NULL;
	struct ndi_fake_stats f;
	char link[64];
	struct trk *t = NULL;
	struct trk_stats st;
	char spec[96], recpath[64];
	int ng = load_tum(SESSION ".tum", gold, 256);
	size_t got = 0;

	snprintf(recpath, sizeof(recpath), "/tmp/test_ndi.%d.ndi", (int)getpid());
	snprintf(link, sizeof(link), "/tmp/test_ndi.%d.tty", (int)getpid());
	ck_assert_int_eq(ndi_fake_open(SESSION ".txt", link, 0, &fake), 0);
	struct trk_config cfg = {
	    .body = 1, .ndi_baud = 115200, .ndi_frame_hz = 60.0, .ndi_record = recpath};
	snprintf(spec, sizeof(spec), "ndi:%s", link);
	ck_assert_int_eq(trk_open(spec, &cfg, &t), 0);
	int64_t end = mono_ns() + 10000000000LL;
	while (got < (size_t)ng && mono_ns() < end) {
		struct pollfd p = {trk_fd(t), POLLIN, 0};
		size_t k = 0;
		poll(&p, 1, 50);
		ck_assert_int_eq(trk_read(t, s + got, 256 - got, &k), 0);
		got += k;
	}
	trk_stats(t, &st);
	trk_close(t);
	ndi_fake_stats(fake, &f);
	ndi_fake_close(fake);
	ck_assert_int_eq(f.mismatches, 0);
	ck_assert_int_eq(f.unplugs, 1);
	ck_assert_int_eq(f.breaks, 2);
	ck_assert_int_eq(ng, (int)json_num(SESSION ".json", "poses_written"));
	ck_assert_uint_eq(got, (size_t)ng);
	ck_assert_uint_eq(st.duplicates, json_num(SESSION ".json", "duplicates_dropped"));
	ck_assert_uint_eq(st.bad, json_num(SESSION ".json", "driver_bad"));
	ck_assert_uint_eq(st.device_resets, json_num(SESSION ".json", "device_resets"));
	ck_assert_uint_eq(st.frames, json_num(SESSION ".json", "frames"));
	/* the frame counter restarted twice: the time map started over each time */
	ck_assert_uint_eq(st.map_resets, 2);
	for (int i = 0; i < ng; i++) {
		ck_assert_int_eq(s[i].body, 1);
		for (int k = 0; k < 3; k++) {
			ck_assert_double_eq_tol(s[i].p[k], gold[i][1 + k], 1e-9);
		}
		/* TUM qx qy qz qw vs sample w x y z */
		ck_assert_double_eq_tol(s[i].q[0], gold[i][7], 1e-8);
		ck_assert_double_eq_tol(s[i].q[1], gold[i][4], 1e-8);
		ck_assert_double_eq_tol(s[i].q[3], gold[i][6], 1e-8);
		ck_assert_double_eq_tol(s[i].quality, 1.0 / 1.1234, 1e-12);
	}
	/* device time: frame / 60 Hz within an epoch */
	ck_assert_double_eq_tol(s[0].tracker_ts, 1001 / 60.0, 1e-9);

	/* the driver's own recording decodes to the same poses */
	struct trk_decode_summary ds;
	char err[256];
	FILE *tum = tmpfile();
	ck_assert_int_eq(trk_decode(recpath, 1, tum, &ds, err, sizeof(err)), 0);
	ck_assert_str_eq(ds.format, "ndi");
	ck_assert_uint_eq(ds.poses, (uint64_t)ng);
	ck_assert_uint_eq(ds.duplicates, st.duplicates);
	rewind(tum);
	double row[8];
	char line[256];
	int i = 0;
	while (fgets(line, sizeof(line), tum)) {
		ck_assert_int_eq(sscanf(line, "%lf %lf %lf %lf %lf %lf %lf %lf", &row[0], &row[1],
		                        &row[2], &row[3], &row[4], &row[5], &row[6], &row[7]),
		                 8);
		ck_assert_double_eq_tol(row[1], gold[i][1], 1e-9);
		ck_assert_double_eq_tol(row[7], gold[i][7], 1e-8);
		i++;
	}
	ck_assert_int_eq(i, ng);
	fclose(tum);
	unlink(recpath);
}
END_TEST

/* The recorded-stream backend: the same conversation, paced, behind "ndireplay:". */
START_TEST(ndireplay_backend)
{
	static struct trk_sample s[256];
	struct trk_config cfg = {.body = TRK_ANY_BODY, .ndi_baud = 115200, .ndi_frame_hz = 60.0};
	struct trk *t = NULL;
	struct trk_stats st;
	size_t got = 0, tool1 = 0;
	int64_t end = mono_ns() + 10000000000LL;

	ck_assert_int_eq(trk_open("ndireplay:/nonexistent.ndi", &cfg, &t), -ENOENT);
	ck_assert_int_eq(trk_open("ndireplay:" SESSION ".txt", &cfg, &t), 0);
	while (tool1 < 72 && mono_ns() < end) {
		struct pollfd p = {trk_fd(t), POLLIN, 0};
		size_t k = 0;
		poll(&p, 1, 50);
		ck_assert_int_eq(trk_read(t, s + got, 256 - got, &k), 0);
		for (size_t i = got; i < got + k; i++) {
			tool1 += s[i].body == 1;
		}
		got += k;
	}
	trk_stats(t, &st);
	trk_close(t);
	ck_assert_uint_eq(tool1, 72);
	/* tool 2 is tracked whenever it is not MISSING (every 5th poll from the 4th) */
	ck_assert_uint_gt(got, tool1);
	ck_assert_uint_eq(st.device_resets, 2);
}
END_TEST

/* BX (binary) polling at 9600 baud against the fake answering ndi_bx.txt. */
START_TEST(driver_bx_polling)
{
	static double gold[64][8];
	static struct trk_sample s[64];
	struct ndi_fake *fake = NULL;
	struct ndi_fake_stats f;
	struct trk_config cfg = {.body = 1, .ndi_baud = 9600, .ndi_frame_hz = 60.0, .ndi_bx = 1};
	struct trk *t = NULL;
	struct trk_stats st;
	char link[64], spec[96];
	int ng = load_tum("tests/data/ndi_bx.tum", gold, 64);
	size_t got = 0;

	snprintf(link, sizeof(link), "/tmp/test_ndi_bx.%d.tty", (int)getpid());
	ck_assert_int_eq(ndi_fake_open("tests/data/ndi_bx.txt", link, 0, &fake), 0);
	snprintf(spec, sizeof(spec), "ndi:%s", link);
	ck_assert_int_eq(trk_open(spec, &cfg, &t), 0);
	int64_t end = mono_ns() + 10000000000LL;
	while (got < (size_t)ng && mono_ns() < end) {
		struct pollfd p = {trk_fd(t), POLLIN, 0};
		size_t k = 0;
		poll(&p, 1, 50);
		ck_assert_int_eq(trk_read(t, s + got, 64 - got, &k), 0);
		got += k;
	}
	trk_stats(t, &st);
	trk_close(t);
	ndi_fake_stats(fake, &f);
	ndi_fake_close(fake);
	ck_assert_int_eq(f.mismatches, 0);
	ck_assert_int_eq(ng, (int)json_num("tests/data/ndi_bx.json", "poses_written"));
	ck_assert_uint_eq(got, (size_t)ng);
	ck_assert_uint_eq(st.bad, json_num("tests/data/ndi_bx.json", "bad"));
	ck_assert_uint_eq(st.duplicates, json_num("tests/data/ndi_bx.json", "duplicates_dropped"));
	for (int i = 0; i < ng; i++) {
		ck_assert_double_eq_tol(s[i].tracker_ts, gold[i][0], 1e-6);
		for (int k = 0; k < 3; k++) {
			ck_assert_double_eq_tol(s[i].p[k], gold[i][1 + k], 1e-6);
		}
		ck_assert_double_eq_tol(s[i].q[0], gold[i][7], 1e-8);
		ck_assert_double_eq_tol(s[i].q[2], gold[i][5], 1e-8);
		ck_assert_double_eq_tol(s[i].quality, 1.0 / 1.25, 1e-7);
	}
}
END_TEST

START_TEST(bx_malformed)
{
	static uint8_t fr[128];
	struct ndi_tx tx;
	size_t n = 0;

	/* header + body: 1 handle, missing, status, frame; system status */
	uint8_t body[] = {1, 5, 2, 0x71, 0, 0, 0, 0x10, 0, 0, 0, 0, 0};
	fr[n++] = NDI_BX_START0;
	fr[n++] = NDI_BX_START1;
	fr[n++] = sizeof(body);
	fr[n++] = 0;
	uint16_t h = ndi_crc16(fr, 4);
	fr[n++] = (uint8_t)h;
	fr[n++] = (uint8_t)(h >> 8);
	memcpy(fr + n, body, sizeof(body));
	n += sizeof(body);
	uint16_t c = ndi_crc16(body, sizeof(body));
	fr[n++] = (uint8_t)c;
	fr[n++] = (uint8_t)(c >> 8);
	ck_assert_int_eq(ndi_bx_frame_len(fr, 3), -EAGAIN);
	ck_assert_int_eq(ndi_bx_frame_len(fr, n), (int)n);
	ck_assert_int_eq(ndi_parse_bx(fr, n, &tx), 0);
	ck_assert_int_eq(tx.n, 1);
	ck_assert_int_eq(tx.tools[0].state, NDI_TOOL_MISSING);
	ck_assert_uint_eq(tx.tools[0].frame, 0x10);
	ck_assert_int_eq(ndi_parse_bx(fr, n - 1, &tx), -EBADMSG); /* short */
	fr[n - 1] ^= 1;
	ck_assert_int_eq(ndi_parse_bx(fr, n, &tx), -EBADMSG); /* body CRC */
	fr[n - 1] ^= 1;
	fr[4] ^= 1;
	ck_assert_int_eq(ndi_bx_frame_len(fr, n), -EBADMSG); /* header CRC */
	fr[4] ^= 1;
	fr[8] = 3; /* unknown handle status */
	ck_assert_int_eq(ndi_parse_bx(fr, n, &tx), -EBADMSG);
	fr[0] = 'E';
	ck_assert_int_eq(ndi_bx_frame_len(fr, 1), -EBADMSG);
}
END_TEST

START_TEST(decode_golden_recording)
{
	static double gold[256][8], got[256][8];
	struct trk_decode_summary ds;
	char err[256], path[64];
	int ng = load_tum(SESSION ".tum", gold, 256);

	snprintf(path, sizeof(path), "/tmp/test_ndi_dec.%d.tum", (int)getpid());
	FILE *tum = fopen(path, "w");
	ck_assert_int_eq(trk_decode(SESSION ".txt", -1, tum, &ds, err, sizeof(err)), 0);
	fclose(tum);
	ck_assert_int_eq(ds.body, 1);
	ck_assert_uint_eq(ds.poses, json_num(SESSION ".json", "poses_written"));
	ck_assert_uint_eq(ds.datagrams, json_num(SESSION ".json", "datagrams"));
	ck_assert_uint_eq(ds.bad, json_num(SESSION ".json", "bad"));
	ck_assert_uint_eq(ds.frames, json_num(SESSION ".json", "frames"));
	ck_assert_uint_eq(ds.duplicates, json_num(SESSION ".json", "duplicates_dropped"));
	ck_assert_int_eq(load_tum(path, got, 256), ng);
	for (int i = 0; i < ng; i++) {
		for (int k = 0; k < 8; k++) {
			ck_assert_double_eq_tol(got[i][k], gold[i][k], 1e-6);
		}
	}
	unlink(path);

	/* the BX recording: binary replies escaped in the same format */
	ng = load_tum("tests/data/ndi_bx.tum", gold, 256);
	tum = fopen(path, "w");
	ck_assert_int_eq(trk_decode("tests/data/ndi_bx.txt", 1, tum, &ds, err, sizeof(err)), 0);
	fclose(tum);
	ck_assert_uint_eq(ds.poses, json_num("tests/data/ndi_bx.json", "poses_written"));
	ck_assert_uint_eq(ds.bad, json_num("tests/data/ndi_bx.json", "bad"));
	ck_assert_uint_eq(ds.datagrams, json_num("tests/data/ndi_bx.json", "datagrams"));
	ck_assert_int_eq(load_tum(path, got, 256), ng);
	for (int i = 0; i < ng; i++) {
		for (int k = 0; k < 8; k++) {
			ck_assert_double_eq_tol(got[i][k], gold[i][k], 1e-6);
		}
	}
	unlink(path);
}
END_TEST

START_TEST(open_errors)
{
	struct trk *t = NULL;
	struct trk_config cfg = {.body = 1, .ndi_baud = 14400};

	ck_assert_int_eq(trk_open("ndi:/nonexistent/tty", NULL, &t), -ENOENT);
	ck_assert_int_eq(trk_open("ndi:", NULL, &t), -EINVAL);
	ck_assert_int_eq(trk_open("ndi:/dev/null", &cfg, &t), -EINVAL); /* no termios rate */
}
END_TEST

int main(void)
{
	Suite *s = suite_create("ndi");
	TCase *tp = tcase_create("protocol");
	TCase *td = tcase_create("device");
	int nf;

	tcase_add_test(tp, crc_vectors);
	tcase_add_test(tp, phsr_and_tx_parse);
	tcase_add_loop_test(tp, tx_malformed, 0, (int)(sizeof(bad_tx) / sizeof(bad_tx[0])));
	tcase_add_test(tp, tx_format_round_trip);
	tcase_add_test(tp, recording_lines);
	suite_add_tcase(s, tp);
	tcase_add_test(td, driver_against_fake_device);
	tcase_add_test(td, ndireplay_backend);
	tcase_add_test(td, driver_bx_polling);
	tcase_add_test(tp, bx_malformed);
	tcase_add_test(td, decode_golden_recording);
	tcase_add_test(td, open_errors);
	tcase_set_timeout(td, 30);
	suite_add_tcase(s, td);
	SRunner *sr = srunner_create(s);
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	nf = srunner_ntests_failed(sr);
	srunner_free(sr);
	return nf == 0 ? 0 : 1;
}

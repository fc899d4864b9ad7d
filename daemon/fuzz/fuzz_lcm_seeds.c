/*
 * fuzz_lcm_seeds.c: writes the seed corpus of the LCM fuzz targets into
 * DIR/{command_t,result_t,status_t}/: a valid message of each type, and the
 * forged commands of the hostile-input issue (a negative and a huge sender
 * length, a sender without its NUL, trailing bytes, a truncated message).
 */
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>

#include "handeye_command_t.h"
#include "handeye_result_t.h"
#include "handeye_status_t.h"

static int put(const char *dir, const char *type, const char *name, const void *buf, size_t n)
{
	char path[512];
	snprintf(path, sizeof(path), "%s/%s", dir, type);
	mkdir(path, 0755);
	snprintf(path, sizeof(path), "%s/%s/%s", dir, type, name);
	FILE *f = fopen(path, "wb");
	if (!f || fwrite(buf, 1, n, f) != n || fclose(f) != 0) {
		perror(path);
		return -1;
	}
	return 0;
}

static void be32(uint8_t *p, uint32_t v)
{
	p[0] = (uint8_t)(v >> 24);
	p[1] = (uint8_t)(v >> 16);
	p[2] = (uint8_t)(v >> 8);
	p[3] = (uint8_t)v;
}

int main(int argc, char **argv)
{
	static uint8_t buf[8192], f[8192];
	if (argc != 2) {
		fprintf(stderr, "usage: fuzz_lcm_seeds DIR\n");
		return 2;
	}
	const char *d = argv[1];
	int rc = 0;
	handeye_command_t c = {.utime = 1,
	                       .seq = 42,
	                       .sender = (char *)"handeyectl:1234",
	                       .action = 2,
	                       .window_s = 20.0};
	int n = handeye_command_t_encode(buf, 0, sizeof(buf), &c);
	rc |= put(d, "command_t", "valid", buf, (size_t)n);
	const uint32_t lens[] = {0xffffffffu, 0x80000000u, 0x7fffffffu, 0};
	for (int i = 0; i < 4; i++) {
		char name[32];
		memcpy(f, buf, (size_t)n);
		be32(f + 24, lens[i]);
		snprintf(name, sizeof(name), "sender_len_%08x", lens[i]);
		rc |= put(d, "command_t", name, f, (size_t)n);
	}
	memcpy(f, buf, (size_t)n);
	f[28 + strlen(c.sender)] = 'X'; /* the NUL overwritten */
	rc |= put(d, "command_t", "no_nul", f, (size_t)n);
	memcpy(f, buf, (size_t)n);
	f[n] = 0;
	rc |= put(d, "command_t", "trailing", f, (size_t)n + 1);
	rc |= put(d, "command_t", "truncated", buf, (size_t)n - 5);

	handeye_result_t r;
	memset(&r, 0, sizeof(r));
	r.command_sender = (char *)"handeyectl:1234";
	r.kind = (char *)"calibration";
	r.status = (char *)"rejected";
	r.reason = (char *)"rotate the scope about its own axis";
	r.method = (char *)"nonlin-eq15";
	r.note = (char *)"";
	r.report_path = (char *)"/var/lib/handeyed/report/index.html";
	n = handeye_result_t_encode(buf, 0, sizeof(buf), &r);
	rc |= put(d, "result_t", "valid", buf, (size_t)n);
	memcpy(f, buf, (size_t)n);
	be32(f + 24, 0xffffffffu);
	rc |= put(d, "result_t", "sender_len_neg", f, (size_t)n);

	handeye_status_t s;
	memset(&s, 0, sizeof(s));
	s.command_sender = s.command_outcome = s.last_accepted_sender = (char *)"";
	s.state = (char *)"capturing";
	s.calibration_method = (char *)"nonlin-eq15";
	s.calibration_note = (char *)"";
	s.stream_state[0] = (char *)"ok";
	s.stream_state[1] = (char *)"occluded";
	s.motion_hint = (char *)"tilt the scope further";
	s.check_state = (char *)"consistent";
	n = handeye_status_t_encode(buf, 0, sizeof(buf), &s);
	rc |= put(d, "status_t", "valid", buf, (size_t)n);
	memcpy(f, buf, (size_t)n);
	be32(f + 24, 0x80000000u);
	rc |= put(d, "status_t", "sender_len_min", f, (size_t)n);
	return rc ? 1 : 0;
}

/*
 * v4l2_gen.c: writes the synthetic V4L2 recordings tests/data/v4l2_*.rec and
 * their golden outputs tests/data/v4l2_*.chk. Not part of `make all`;
 * `make v4l2-data` (tests/v4l2data.mk) builds and runs it, and reproduces
 * the committed files byte for byte.
 *
 * The golden file lists, for every frame the driver must deliver, its
 * sequence number and its timestamp relative to the first record (µs), and
 * then the counters the driver must end with.
 */
#include <errno.h>
#include <linux/videodev2.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "drivers/imgconv.h"
#include "drivers/v4l2_fake.h"
#include "tests/data/v4l2_pattern.h"

#define INTERVAL_US 33333 /* 30 fps */

enum kind { OK, DROP, ERROR_BUF, SHORT, LONG, CORRUPT, WRONG_SIZE };

struct plan {
	const char *name;
	uint32_t fourcc;
	int w, h, frames, soe;
	enum kind kinds[64];
};

static const char *provenance =
    "Synthesized by tests/data/v4l2_gen.c (handeyed project), NOT captured from a device:\n"
    "no camera was available. It mimics a UVC endoscope camera head on uvcvideo at 30 fps\n"
    "(frame interval 1/30 s, monotonic timestamps), picture from tests/data/v4l2_pattern.h.\n"
    "Injected faults are listed in the golden file next to it (.chk).";

static void fill_yuyv(uint8_t *p, int w, int h, int k)
{
	for (int y = 0; y < h; y++) {
		for (int x = 0; x < w; x++) {
			p[(size_t)y * 2 * w + 2 * x] = v4l2_pattern(x, y, k);
			p[(size_t)y * 2 * w + 2 * x + 1] = (uint8_t)(x & 1 ? 120 : 136); /* V / U */
		}
	}
}

static void fill_grey(uint8_t *p, int w, int h, int k)
{
	for (int y = 0; y < h; y++) {
		for (int x = 0; x < w; x++) {
			p[(size_t)y * w + x] = v4l2_pattern(x, y, k);
		}
	}
}

static size_t fill_mjpg(uint8_t *out, size_t cap, int w, int h, int k)
{
	static struct imgconv_jpeg *j;
	uint8_t *rgb = malloc((size_t)w * h * 3);
	size_t len = 0;
	if (!j && imgconv_jpeg_new(&j) < 0) {
		exit(1);
	}
	for (int i = 0; i < w * h; i++) {
		uint8_t v = v4l2_pattern(i % w, i / w, k);
		rgb[3 * i] = rgb[3 * i + 1] = rgb[3 * i + 2] = v;
	}
	if (imgconv_jpeg_encode_rgb(j, rgb, w, h, 90, out, cap, &len) < 0) {
		exit(1);
	}
	free(rgb);
	return len;
}

/* Writes one record of plan p, frame k; returns 1 if the driver must deliver it. */
static int frame(FILE *f, const struct plan *p, int k, uint8_t *buf, size_t cap)
{
	size_t size = (size_t)p->w * p->h * (p->fourcc == V4L2_PIX_FMT_GREY ? 1 : 2);
	size_t len = size, used;
	enum kind kd = p->kinds[k];
	if (p->fourcc == V4L2_PIX_FMT_YUYV) {
		fill_yuyv(buf, p->w, p->h, k);
	} else if (p->fourcc == V4L2_PIX_FMT_GREY) {
		fill_grey(buf, p->w, p->h, k);
	} else {
		len = fill_mjpg(buf, cap, kd == WRONG_SIZE ? p->w / 2 : p->w,
		                kd == WRONG_SIZE ? p->h / 2 : p->h, k);
	}
	if (kd == CORRUPT) {
		for (size_t i = len / 3; i < len; i++) {
			buf[i] = (uint8_t)(i * 37);
		}
	}
	used = kd == SHORT ? len / 2 : kd == LONG ? 4 * size + 4096 : len;
	if (kd == DROP) {
		return 0;
	}
	v4l2rec_write_frame(f, kd == ERROR_BUF, (uint32_t)k, 1000000 + (int64_t)k * INTERVAL_US,
	                    buf, len, used);
	return kd == OK;
}

static const char *kind_name[] = {"ok", "drop", "error", "short", "long", "corrupt", "size"};

static int write_plan(const char *dir, const struct plan *p)
{
	char path[512], chk[512];
	snprintf(path, sizeof(path), "%s/v4l2_%s.rec", dir, p->name);
	snprintf(chk, sizeof(chk), "%s/v4l2_%s.chk", dir, p->name);
	FILE *f = fopen(path, "wb"), *g = fopen(chk, "w");
	size_t cap = (size_t)p->w * p->h * 4 + 65536;
	uint8_t *buf = malloc(cap);
	struct v4l2rec_header h = {.driver = "uvcvideo",
	                           .card = "Endoscope camera head (synthetic)",
	                           .bus_info = "usb-0000:00:14.0-3",
	                           .fourcc = p->fourcc,
	                           .width = p->w,
	                           .height = p->h,
	                           .interval_num = 1,
	                           .interval_den = 30,
	                           .ts_soe = p->soe,
	                           .comment = provenance};
	int counts[7] = {0};
	if (!f || !g || !buf || v4l2rec_write_header(f, &h) < 0) {
		return -EIO;
	}
	fprintf(g, "# golden output of %s: delivered frames 'seq SEQ dt_us DT', then counters\n",
	        path);
	for (int k = 0; k < p->frames; k++) {
		counts[p->kinds[k]]++;
		if (frame(f, p, k, buf, cap)) {
			fprintf(g, "seq %d dt_us %d\n", k, k * INTERVAL_US);
		}
	}
	for (int i = 1; i < 7; i++) {
		fprintf(g, "# injected %s: %d\n", kind_name[i], counts[i]);
	}
	fprintf(g, "frames %d drops %d errors %d bad %d\n", counts[OK], counts[DROP],
	        counts[ERROR_BUF],
	        counts[SHORT] + counts[LONG] + counts[CORRUPT] + counts[WRONG_SIZE]);
	free(buf);
	fclose(g);
	return fclose(f) == 0 ? 0 : -EIO;
}

/* A YUYV stream with an unplug after frame 9; frames restart at sequence 0. */
static int write_unplug(const char *dir)
{
	char path[512];
	snprintf(path, sizeof(path), "%s/v4l2_unplug.rec", dir);
	FILE *f = fopen(path, "wb");
	const int w = 64, h = 48;
	uint8_t *buf = malloc((size_t)w * h * 2);
	struct v4l2rec_header hd = {.driver = "uvcvideo",
	                            .card = "Endoscope camera head (synthetic)",
	                            .bus_info = "usb-0000:00:14.0-3",
	                            .fourcc = V4L2_PIX_FMT_YUYV,
	                            .width = w,
	                            .height = h,
	                            .interval_num = 1,
	                            .interval_den = 30,
	                            .comment =
	                                "Synthesized by tests/data/v4l2_gen.c, NOT captured "
	                                "from a device.\nYUYV 64x48 at 30 fps; the cable is "
	                                "pulled after frame 9 and\nplugged back 300 ms later; "
	                                "after that 30 frames with sequence from 0."};
	if (!f || !buf || v4l2rec_write_header(f, &hd) < 0) {
		return -EIO;
	}
	int64_t t = 1000000;
	for (int k = 0; k < 10; k++, t += INTERVAL_US) {
		fill_yuyv(buf, w, h, k);
		v4l2rec_write_frame(f, 0, (uint32_t)k, t, buf, (size_t)w * h * 2,
		                    (size_t)w * h * 2);
	}
	v4l2rec_write_unplug(f, t, 300);
	t += 300000;
	for (int k = 0; k < 30; k++, t += INTERVAL_US) {
		fill_yuyv(buf, w, h, k);
		v4l2rec_write_frame(f, 0, (uint32_t)k, t, buf, (size_t)w * h * 2,
		                    (size_t)w * h * 2);
	}
	free(buf);
	return fclose(f) == 0 ? 0 : -EIO;
}

int main(int argc, char **argv)
{
	const char *dir = argc > 1 ? argv[1] : "tests/data";
	struct plan yuyv = {
	    .name = "yuyv", .fourcc = V4L2_PIX_FMT_YUYV, .w = 96, .h = 72, .frames = 24};
	struct plan grey = {
	    .name = "grey", .fourcc = V4L2_PIX_FMT_GREY, .w = 96, .h = 72, .frames = 16, .soe = 1};
	struct plan mjpg = {
	    .name = "mjpg", .fourcc = V4L2_PIX_FMT_MJPEG, .w = 160, .h = 120, .frames = 16};
	yuyv.kinds[5] = DROP;
	yuyv.kinds[6] = DROP;
	yuyv.kinds[10] = ERROR_BUF;
	yuyv.kinds[14] = SHORT;
	yuyv.kinds[18] = DROP;
	yuyv.kinds[20] = ERROR_BUF;
	grey.kinds[4] = LONG;
	grey.kinds[9] = DROP;
	mjpg.kinds[3] = CORRUPT;
	mjpg.kinds[7] = WRONG_SIZE;
	mjpg.kinds[11] = ERROR_BUF;
	mjpg.kinds[12] = DROP;
	if (write_plan(dir, &yuyv) || write_plan(dir, &grey) || write_plan(dir, &mjpg) ||
	    write_unplug(dir)) {
		fprintf(stderr, "v4l2_gen: writing to %s failed\n", dir);
		return 1;
	}
	return 0;
}

/*
 * hid_hidapi.c: the real HID backend of con_switch, through hidapi
 * ("hidapi:VVVV:PPPP", USB ids in hex).
 */
#include <errno.h>
#include <hidapi/hidapi.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "drivers/hid_private.h"

struct hidapi_ctx {
	unsigned short vid, pid;
	hid_device *dev;
};

int64_t hid_now_ns(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/* Parses "VVVV:PPPP" (hex). */
static int parse_ids(const char *arg, unsigned short *vid, unsigned short *pid)
{
	unsigned v, p;
	char tail;
	if (sscanf(arg, "%4x:%4x%c", &v, &p, &tail) != 2) {
		return -EINVAL;
	}
	*vid = (unsigned short)v;
	*pid = (unsigned short)p;
	return 0;
}

static int hidapi_open(const char *arg, void **ret_ctx, char *err, size_t err_len)
{
	unsigned short vid, pid;
	if (parse_ids(arg, &vid, &pid) < 0) {
		snprintf(err, err_len, "hidapi:%s: expected VVVV:PPPP in hex", arg);
		return -EINVAL;
	}
	if (hid_init() != 0) {
		snprintf(err, err_len, "hid_init failed");
		return -EIO;
	}
	struct hidapi_ctx *c = calloc(1, sizeof(*c));
	if (!c) {
		return -ENOMEM;
	}
	c->vid = vid;
	c->pid = pid;
	c->dev = hid_open(vid, pid, NULL);
	if (!c->dev) {
		snprintf(err, err_len, "no HID device %04x:%04x (or no permission)", vid, pid);
		free(c);
		return -ENODEV;
	}
	*ret_ctx = c;
	return 0;
}

static int hidapi_read(void *ctx, uint8_t *buf, size_t len, int timeout_ms, int64_t *ret_ns)
{
	struct hidapi_ctx *c = ctx;
	if (!c->dev) {
		return -ENODEV;
	}
	int n = hid_read_timeout(c->dev, buf, len, timeout_ms);
	if (n < 0) {
		return -ENODEV; /* hidapi does not say more; unplug is the usual cause */
	}
	*ret_ns = hid_now_ns();
	return n;
}

static int hidapi_reopen(void *ctx)
{
	struct hidapi_ctx *c = ctx;
	if (c->dev) {
		hid_close(c->dev);
	}
	c->dev = hid_open(c->vid, c->pid, NULL);
	return c->dev ? 0 : -ENODEV;
}

static void hidapi_close(void *ctx)
{
	struct hidapi_ctx *c = ctx;
	if (!c) {
		return;
	}
	if (c->dev) {
		hid_close(c->dev);
	}
	free(c);
}

const struct hid_backend hid_backend_hidapi = {
    .name = "hidapi",
    .open = hidapi_open,
    .read = hidapi_read,
    .reopen = hidapi_reopen,
    .close = hidapi_close,
};

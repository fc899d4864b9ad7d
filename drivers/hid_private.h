/*
 * hid_private.h: the HID backends behind con_switch (console.h): an ops
 * table, so that the debouncing reader thread cannot tell hidapi from a
 * recorded report file.
 */
#ifndef HE_HID_PRIVATE_H
#define HE_HID_PRIVATE_H

#include <stddef.h>
#include <stdint.h>

struct hid_backend {
	const char *name; /* spec prefix: "hidapi", "replay" */
	/* Opens arg (after the ':'); *ret_ctx is the backend's state. */
	int (*open)(const char *arg, void **ret_ctx, char *err, size_t err_len);
	/*
	 * Waits up to timeout_ms for one input report: its length and
	 * *ret_ns (CLOCK_MONOTONIC of its arrival), 0 on timeout, -ENODEV if
	 * the device is gone, -ENODATA at the end of a recording.
	 */
	int (*read)(void *ctx, uint8_t *buf, size_t len, int timeout_ms, int64_t *ret_ns);
	/* After -ENODEV: 0 if the device is back, else -ENODEV. */
	int (*reopen)(void *ctx);
	void (*close)(void *ctx);
};

extern const struct hid_backend hid_backend_hidapi;
extern const struct hid_backend hid_backend_replay;

int64_t hid_now_ns(void);

#endif

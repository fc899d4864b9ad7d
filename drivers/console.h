/*
 * console.h: console hardware. Two small drivers behind one header, prefix
 * con_:
 *
 * - con_switch: a HID foot switch or button box. A reader thread reads its
 *   input reports (hidapi, or a recorded report file), debounces the
 *   configured button bit and queues one event per press edge ("calibrate
 *   now"). Specs: "hidapi:VVVV:PPPP" (hex USB ids) or "replay:FILE"
 *   (tests/data/hid_*.txt, format in the README).
 *
 * - con_hotplug: a libusb hotplug watcher for the camera head's VID:PID:
 *   arrival and removal are events (the daemon then invalidates the
 *   calibration). The libusb callback only queues; no device I/O in it.
 *   libusb's own descriptors are exposed for the caller's poll loop.
 *
 * Conventions: 0 or a negative errno; ret_* untouched on failure; everything
 * allocated at open; destructors accept NULL. Each object is used from one
 * thread (the switch's reader thread is internal).
 */
#ifndef HE_CONSOLE_H
#define HE_CONSOLE_H

#include <poll.h>
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ---- foot switch ---- */

struct con_switch;

struct con_switch_config {
	int report_byte; /* index of the button's byte in the report as hidapi
	                    returns it (byte 0 is the report id on devices with
	                    numbered reports) */
	int report_bit;  /* bit 0..7 of that byte */
	int active_low;  /* 1: the bit reads 0 while pressed */
	int debounce_ms; /* after an accepted edge, changes are ignored this
	                    long (0: CON_DEFAULT_DEBOUNCE_MS) */
	int reopen_ms;   /* retry interval after the device went away
	                    (0: CON_DEFAULT_REOPEN_MS) */
	char *err;       /* optional: a one-line reason for an open failure */
	size_t err_len;
};

#define CON_DEFAULT_DEBOUNCE_MS 30
#define CON_DEFAULT_REOPEN_MS 1000
#define CON_MAX_REPORT 64  /* longest HID input report read */
#define CON_EVENT_QUEUE 32 /* pending events kept; more are counted as overflow */

struct con_event {
	int64_t mono_ns; /* CLOCK_MONOTONIC when the report with the edge arrived
	                    (for a replay: replay start + recorded offset) */
	int pressed;     /* 1 press edge (calibrate now); con_switch only emits presses */
};

struct con_switch_stats {
	uint64_t reports;       /* input reports read */
	uint64_t short_reports; /* reports too short to hold report_byte: dropped */
	uint64_t bounces;       /* state changes ignored inside the debounce time */
	uint64_t presses;       /* press edges queued */
	uint64_t overflow;      /* presses dropped because the queue was full */
	uint64_t lost;          /* device read errors (unplug) */
	uint64_t reopens;       /* successful reopens */
};

/*
 * Opens the switch named by spec ("hidapi:0c45:7403", "replay:FILE") and
 * starts its reader thread. Returns 0 and *ret, or -EINVAL (bad spec or
 * config), -ENOENT/-ENODEV (no such device or file), -EBADMSG (a recorded
 * file that does not parse; cfg->err names the line), -ENOMEM.
 */
int con_switch_open(const char *spec, const struct con_switch_config *cfg, struct con_switch **ret);

/* An fd that is readable while events are queued (an eventfd). */
int con_switch_fd(const struct con_switch *s);

/* Non-blocking: 1 and *ret for the oldest queued event, 0 if none. */
int con_switch_read(struct con_switch *s, struct con_event *ret);

/* 1 once a replayed recording has been read to its end, else 0. */
int con_switch_done(const struct con_switch *s);

void con_switch_stats(const struct con_switch *s, struct con_switch_stats *ret);

/* Stops the reader thread and closes the device; NULL is fine. */
void con_switch_close(struct con_switch *s);

/*
 * The debouncer, exposed for tests: feed the raw button state at time t_ns
 * (also with an unchanged state when a wait times out, so that a change
 * seen during the lock-out is taken once it is over). Returns 1 for an
 * accepted press edge, -1 for an accepted release, 0 otherwise.
 */
struct con_debounce {
	int64_t lockout_ns;   /* debounce time */
	int64_t last_edge_ns; /* time of the last accepted edge */
	int state;            /* accepted state */
	int raw;              /* last raw state seen */
	int started;          /* a first state has been seen */
	uint64_t bounces;     /* raw changes seen inside the lock-out */
};
void con_debounce_init(struct con_debounce *d, int64_t lockout_ns);
int con_debounce_feed(struct con_debounce *d, int raw, int64_t t_ns);

/* ---- USB hotplug watcher ---- */

struct con_hotplug;

enum con_hotplug_kind {
	CON_USB_ARRIVED = 1,
	CON_USB_LEFT = 2,
};

struct con_usb_event {
	int64_t mono_ns; /* CLOCK_MONOTONIC when libusb reported it */
	enum con_hotplug_kind kind;
	uint16_t vid, pid;
	uint8_t bus, address; /* where the device is (or was) */
};

struct con_hotplug_stats {
	uint64_t arrivals;
	uint64_t removals;
	uint64_t overflow; /* events dropped because the queue was full */
};

#define CON_MAX_POLLFDS 16 /* libusb descriptors exposed at most */

/*
 * Starts watching for devices vid:pid (0xffff for pid: any product of the
 * vendor). Devices already present are queued as arrivals by the time it
 * returns (libusb's ENUMERATE). Returns 0 and *ret, -ENOTSUP if this libusb
 * has no hotplug support, -EIO if libusb cannot start, -ENOMEM.
 */
int con_hotplug_open(uint16_t vid, uint16_t pid, struct con_hotplug **ret);

/*
 * Fills up to cap pollfds with libusb's descriptors (they may change after
 * con_hotplug_handle(): fetch them before every poll). Returns the count.
 */
int con_hotplug_pollfds(struct con_hotplug *h, struct pollfd *fds, int cap);

/* Lets libusb process what is pending (call when a descriptor is ready,
 * or periodically); never blocks. Returns 0 or -EIO. */
int con_hotplug_handle(struct con_hotplug *h);

/* Non-blocking: 1 and *ret for the oldest queued event, 0 if none. */
int con_hotplug_read(struct con_hotplug *h, struct con_usb_event *ret);

/* 1 if a matching device is attached now (as far as events told). */
int con_hotplug_present(const struct con_hotplug *h);

void con_hotplug_stats(const struct con_hotplug *h, struct con_hotplug_stats *ret);

/* Deregisters and exits libusb; NULL is fine. */
void con_hotplug_close(struct con_hotplug *h);

#ifdef __cplusplus
}
#endif

#endif

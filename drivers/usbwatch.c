/*
 * usbwatch.c: con_hotplug of console.h, a libusb hotplug watcher for the
 * camera head's VID:PID. The libusb callback only reads what libusb has
 * cached (device descriptor, bus, address: no device I/O) and queues an
 * event. libusb's descriptors are tracked through its pollfd notifiers in a
 * fixed array, so that handing them to the poll loop allocates nothing.
 */
#include <errno.h>
#include <libusb-1.0/libusb.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "drivers/console.h"

#define USBW_ANY_PID 0xffff

struct con_hotplug {
	libusb_context *ctx;
	libusb_hotplug_callback_handle cb;
	int registered;
	uint16_t vid, pid;
	struct pollfd fds[CON_MAX_POLLFDS];
	int nfds;
	struct con_usb_event q[CON_EVENT_QUEUE];
	unsigned qhead, qn;
	int present;
	struct con_hotplug_stats st;
};

static int64_t mono_ns(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/* libusb calls this from libusb_handle_events* (our thread) or from inside
 * libusb_hotplug_register_callback for devices already there. */
static int LIBUSB_CALL on_hotplug(libusb_context *ctx, libusb_device *dev, libusb_hotplug_event ev,
                                  void *user)
{
	struct con_hotplug *h = user;
	struct libusb_device_descriptor d;
	memset(&d, 0, sizeof(d));
	libusb_get_device_descriptor(dev, &d); /* cached: no I/O */
	int arrived = ev == LIBUSB_HOTPLUG_EVENT_DEVICE_ARRIVED;
	if (arrived) {
		h->st.arrivals++;
		h->present++;
	} else {
		h->st.removals++;
		h->present -= h->present > 0;
	}
	if (h->qn == CON_EVENT_QUEUE) {
		h->st.overflow++;
		return 0;
	}
	h->q[(h->qhead + h->qn) % CON_EVENT_QUEUE] = (struct con_usb_event){
	    .mono_ns = mono_ns(),
	    .kind = arrived ? CON_USB_ARRIVED : CON_USB_LEFT,
	    .vid = d.idVendor,
	    .pid = d.idProduct,
	    .bus = libusb_get_bus_number(dev),
	    .address = libusb_get_device_address(dev),
	};
	h->qn++;
	return 0; /* stay registered */
}

static void LIBUSB_CALL fd_added(int fd, short events, void *user)
{
	struct con_hotplug *h = user;
	for (int i = 0; i < h->nfds; i++) {
		if (h->fds[i].fd == fd) {
			h->fds[i].events = events;
			return;
		}
	}
	if (h->nfds < CON_MAX_POLLFDS) {
		h->fds[h->nfds++] = (struct pollfd){.fd = fd, .events = events};
	}
}

static void LIBUSB_CALL fd_removed(int fd, void *user)
{
	struct con_hotplug *h = user;
	for (int i = 0; i < h->nfds; i++) {
		if (h->fds[i].fd == fd) {
			h->fds[i] = h->fds[--h->nfds];
			return;
		}
	}
}

/* Takes libusb's current descriptors and follows its changes. */
static int track_pollfds(struct con_hotplug *h)
{
	const struct libusb_pollfd **list = libusb_get_pollfds(h->ctx);
	if (!list) {
		return -EIO;
	}
	for (const struct libusb_pollfd **p = list; *p; p++) {
		fd_added((*p)->fd, (*p)->events, h);
	}
	libusb_free_pollfds(list);
	libusb_set_pollfd_notifiers(h->ctx, fd_added, fd_removed, h);
	return 0;
}

int con_hotplug_open(uint16_t vid, uint16_t pid, struct con_hotplug **ret)
{
	struct con_hotplug *h = calloc(1, sizeof(*h));
	if (!h) {
		return -ENOMEM;
	}
	h->vid = vid;
	h->pid = pid;
	int rc = libusb_init(&h->ctx) == 0 ? 0 : -EIO;
	if (rc == 0 && !libusb_has_capability(LIBUSB_CAP_HAS_HOTPLUG)) {
		rc = -ENOTSUP;
	}
	rc = rc < 0 ? rc : track_pollfds(h);
	if (rc == 0) {
		rc = libusb_hotplug_register_callback(
		         h->ctx,
		         LIBUSB_HOTPLUG_EVENT_DEVICE_ARRIVED | LIBUSB_HOTPLUG_EVENT_DEVICE_LEFT,
		         LIBUSB_HOTPLUG_ENUMERATE, vid,
		         pid == USBW_ANY_PID ? LIBUSB_HOTPLUG_MATCH_ANY : pid,
		         LIBUSB_HOTPLUG_MATCH_ANY, on_hotplug, h, &h->cb) == LIBUSB_SUCCESS
		         ? 0
		         : -EIO;
		h->registered = rc == 0;
	}
	if (rc < 0) {
		con_hotplug_close(h);
		return rc;
	}
	*ret = h;
	return 0;
}

int con_hotplug_pollfds(struct con_hotplug *h, struct pollfd *fds, int cap)
{
	int n = h->nfds < cap ? h->nfds : cap;
	memcpy(fds, h->fds, (size_t)n * sizeof(*fds));
	return n;
}

int con_hotplug_handle(struct con_hotplug *h)
{
	struct timeval zero = {0, 0};
	return libusb_handle_events_timeout_completed(h->ctx, &zero, NULL) == 0 ? 0 : -EIO;
}

int con_hotplug_read(struct con_hotplug *h, struct con_usb_event *ret)
{
	if (h->qn == 0) {
		return 0;
	}
	*ret = h->q[h->qhead];
	h->qhead = (h->qhead + 1) % CON_EVENT_QUEUE;
	h->qn--;
	return 1;
}

int con_hotplug_present(const struct con_hotplug *h)
{
	return h->present > 0;
}

void con_hotplug_stats(const struct con_hotplug *h, struct con_hotplug_stats *ret)
{
	*ret = h->st;
}

void con_hotplug_close(struct con_hotplug *h)
{
	if (!h) {
		return;
	}
	if (h->ctx) {
		if (h->registered) {
			libusb_hotplug_deregister_callback(h->ctx, h->cb);
		}
		libusb_set_pollfd_notifiers(h->ctx, NULL, NULL, NULL);
		libusb_exit(h->ctx);
	}
	free(h);
}

/*
 * test_console.c: console hardware drivers (drivers/console.h).
 * - the debouncer as a pure function;
 * - con_switch through its recorded-report backend (tests/data/hid_*.txt,
 *   golden .chk), bad specs and files, and the hidapi backend with no device;
 * - con_hotplug, the real libusb code, under umockdev: this binary re-runs
 *   itself under umockdev-run (LD_PRELOAD testbed) and adds, removes and
 *   re-adds a mocked camera head through libumockdev (dlopen'd).
 */
#include <check.h>
#include <dlfcn.h>
#include <errno.h>
#include <libusb-1.0/libusb.h>
#include <poll.h>
#include <spawn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "drivers/console.h"

#define DATA "tests/data/"
#define MS 1000000LL
#define WAIT_MS 5000
#define QUIET_MS 300 /* no further event expected within this */
#define CAMHEAD_VID 0x0c45
#define CAMHEAD_PID 0x6366

extern char **environ;

static int64_t now_ns(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

START_TEST(debounce_lockout)
{
	struct con_debounce d;
	con_debounce_init(&d, 30 * MS);
	ck_assert_int_eq(con_debounce_feed(&d, 1, 0), 0); /* held at start: baseline */
	ck_assert_int_eq(con_debounce_feed(&d, 0, 100 * MS), -1);
	ck_assert_int_eq(con_debounce_feed(&d, 1, 200 * MS), 1);
	ck_assert_int_eq(con_debounce_feed(&d, 0, 203 * MS), 0); /* bounce */
	ck_assert_int_eq(con_debounce_feed(&d, 1, 205 * MS), 0);
	ck_assert_int_eq(con_debounce_feed(&d, 1, 231 * MS), 0); /* settled pressed */
	ck_assert_uint_eq(d.bounces, 2);
	/* a change inside the lock-out is taken when it ends */
	ck_assert_int_eq(con_debounce_feed(&d, 0, 300 * MS), -1);
	ck_assert_int_eq(con_debounce_feed(&d, 1, 310 * MS), 0);
	ck_assert_int_eq(con_debounce_feed(&d, 1, 329 * MS), 0);
	ck_assert_int_eq(con_debounce_feed(&d, 1, 330 * MS), 1);
	ck_assert_int_eq(con_debounce_feed(&d, 0, 400 * MS), -1);
	ck_assert_int_eq(d.state, 0);
	/* a tap shorter than the lock-out, and no timeout before the next press:
	 * the release settles at the end of the lock-out, the next press counts */
	ck_assert_int_eq(con_debounce_feed(&d, 1, 500 * MS), 1);
	ck_assert_int_eq(con_debounce_feed(&d, 0, 510 * MS), 0);
	ck_assert_int_eq(con_debounce_feed(&d, 1, 700 * MS), 1);
	ck_assert_int_eq(d.state, 1);
}
END_TEST

/* Reads the golden file: press times (ms) and the final counters. */
static int golden(const char *path, long *press, int cap, struct con_switch_stats *want)
{
	FILE *f = fopen(path, "r");
	char line[256];
	int n = 0;
	unsigned long long a, b, c, d, e, g;
	ck_assert_ptr_nonnull(f);
	while (fgets(line, sizeof(line), f)) {
		if (n < cap && sscanf(line, "press %ld", &press[n]) == 1) {
			n++;
		} else if (sscanf(line,
		                  "reports %llu short_reports %llu presses %llu lost %llu "
		                  "reopens %llu bounces %llu",
		                  &a, &b, &c, &d, &e, &g) == 6) {
			*want = (struct con_switch_stats){.reports = a,
			                                  .short_reports = b,
			                                  .presses = c,
			                                  .lost = d,
			                                  .reopens = e,
			                                  .bounces = g};
		}
	}
	fclose(f);
	return n;
}

START_TEST(switch_replay_golden)
{
	long press[16];
	struct con_switch_stats want = {0}, st;
	int n = golden(DATA "hid_footswitch.chk", press, 16, &want);
	char err[160] = "";
	struct con_switch_config cfg = {.report_byte = 1,
	                                .report_bit = 0,
	                                .debounce_ms = 30,
	                                .reopen_ms = 50,
	                                .err = err,
	                                .err_len = sizeof(err)};
	struct con_switch *s = NULL;
	ck_assert_msg(con_switch_open("replay:" DATA "hid_footswitch.txt", &cfg, &s) == 0, "%s",
	              err);
	int64_t got[16];
	int m = 0;
	for (int64_t end = now_ns() + WAIT_MS * MS; now_ns() < end && !con_switch_done(s);) {
		struct pollfd p = {.fd = con_switch_fd(s), .events = POLLIN};
		poll(&p, 1, 50);
		struct con_event ev;
		while (con_switch_read(s, &ev) == 1) {
			ck_assert_int_lt(m, 16);
			ck_assert_int_eq(ev.pressed, 1);
			got[m++] = ev.mono_ns;
		}
	}
	ck_assert(con_switch_done(s));
	ck_assert_int_eq(m, n);
	for (int i = 1; i < m; i++) {
		/* event times are the reports' times on the recorded timeline */
		int64_t d = got[i] - got[0], w = (press[i] - press[0]) * MS;
		ck_assert_msg(llabs(d - w) < MS, "press %d at %lld ns, want %lld", i, (long long)d,
		              (long long)w);
	}
	con_switch_stats(s, &st);
	ck_assert_uint_eq(st.reports, want.reports);
	ck_assert_uint_eq(st.short_reports, want.short_reports);
	ck_assert_uint_eq(st.presses, want.presses);
	ck_assert_uint_eq(st.lost, want.lost);
	ck_assert_uint_eq(st.reopens, want.reopens);
	ck_assert_uint_eq(st.bounces, want.bounces);
	ck_assert_uint_eq(st.overflow, 0);
	struct pollfd p = {.fd = con_switch_fd(s), .events = POLLIN};
	ck_assert_int_eq(poll(&p, 1, 0), 0); /* drained: not readable */
	con_switch_close(s);
}
END_TEST

/* Active-low and another bit: the same file, pedal B inverted. */
START_TEST(switch_active_low_bit)
{
	struct con_switch_config cfg = {
	    .report_byte = 1, .report_bit = 1, .active_low = 1, .reopen_ms = 50};
	struct con_switch *s = NULL;
	ck_assert_int_eq(con_switch_open("replay:" DATA "hid_footswitch.txt", &cfg, &s), 0);
	while (!con_switch_done(s)) {
		usleep(20000);
	}
	struct con_switch_stats st;
	con_switch_stats(s, &st);
	/* B inverted: "pressed" while B is up. Baseline pressed; B goes down at 600
	 * (release), up at 700 (press), down at 1700 (release), up at 1800 (press). */
	ck_assert_uint_eq(st.presses, 2);
	con_switch_close(s);
}
END_TEST

static int try_file(const char *text, char *err, size_t len)
{
	char path[] = "/tmp/test_console_XXXXXX";
	int fd = mkstemp(path);
	ck_assert_int_ge(fd, 0);
	ck_assert_int_eq(write(fd, text, strlen(text)), (ssize_t)strlen(text));
	close(fd);
	char spec[64];
	snprintf(spec, sizeof(spec), "replay:%s", path);
	struct con_switch_config cfg = {.report_byte = 1, .err = err, .err_len = len};
	struct con_switch *s = NULL;
	int rc = con_switch_open(spec, &cfg, &s);
	con_switch_close(s);
	unlink(path);
	return rc;
}

START_TEST(switch_bad_input)
{
	char err[200] = "";
	struct con_switch *s = NULL;
	struct con_switch_config cfg = {.report_byte = 1, .err = err, .err_len = sizeof(err)};
	ck_assert_int_eq(con_switch_open("hidapi:zz", &cfg, &s), -EINVAL);
	ck_assert_int_eq(con_switch_open("usb:0c45:7403", &cfg, &s), -EINVAL);
	ck_assert_int_eq(con_switch_open("replay:/nonexistent/hid.txt", &cfg, &s), -ENOENT);
	struct con_switch_config badbit = {.report_byte = 1, .report_bit = 8};
	ck_assert_int_eq(con_switch_open("replay:" DATA "hid_footswitch.txt", &badbit, &s),
	                 -EINVAL);
	ck_assert_int_eq(try_file("HIDREC 2\n", err, sizeof(err)), -EBADMSG);
	ck_assert_int_eq(try_file("HIDREC 1\n0 01 0g\n", err, sizeof(err)), -EBADMSG);
	ck_assert_ptr_nonnull(strstr(err, ":2:"));
	ck_assert_int_eq(try_file("HIDREC 1\n5 01 00\n3 01 01\n", err, sizeof(err)), -EBADMSG);
	ck_assert_int_eq(try_file("HIDREC 1\n# ok\n0 01 00 ff\n", err, sizeof(err)), 0);
	/* hidapi itself: there is no such device here */
	ck_assert_int_eq(con_switch_open("hidapi:0c45:7403", &cfg, &s), -ENODEV);
	ck_assert_ptr_nonnull(strstr(err, "0c45:7403"));
	ck_assert_ptr_null(s);
	con_switch_close(NULL);
}
END_TEST

/* ---- hotplug under umockdev (child side) ---- */

/* A UVC camera head, as umockdev-record writes a device (attributes as the
 * kernel shows them; descriptors: device + one config, little endian). */
static const char camhead[] = "P: /devices/pci0000:00/0000:00:14.0/usb1/1-3\n"
                              "N: bus/usb/001/002\n"
                              "E: DEVNAME=/dev/bus/usb/001/002\n"
                              "E: SUBSYSTEM=usb\n"
                              "E: DEVTYPE=usb_device\n"
                              "E: BUSNUM=001\n"
                              "E: DEVNUM=002\n"
                              "A: idVendor=0c45\n"
                              "A: idProduct=6366\n"
                              "A: busnum=1\n"
                              "A: devnum=2\n"
                              "A: speed=480\n"
                              "H: descriptors=12010002EF000240450C6663000101020301"
                              "0902190001010080FA0904000001FF000000070581030800FF\n";

/* Another device on the bus (a mouse) that must not be reported. */
static const char mouse[] = "P: /devices/pci0000:00/0000:00:14.0/usb1/1-4\n"
                            "N: bus/usb/001/003\n"
                            "E: DEVNAME=/dev/bus/usb/001/003\n"
                            "E: SUBSYSTEM=usb\n"
                            "E: DEVTYPE=usb_device\n"
                            "E: BUSNUM=001\n"
                            "E: DEVNUM=003\n"
                            "A: idVendor=046d\n"
                            "A: idProduct=c52b\n"
                            "A: busnum=1\n"
                            "A: devnum=3\n"
                            "A: speed=12\n"
                            "H: descriptors=12010002000000086D042BC5001201020001"
                            "09021900010100A0320904000001030102000705810308000A\n";

#define CAMHEAD_SYSPATH "/sys/devices/pci0000:00/0000:00:14.0/usb1/1-3"

struct umock {
	void *(*testbed_new)(void);
	int (*add_from_string)(void *, const char *, void **);
	void (*uevent)(void *, const char *, const char *);
	void (*remove_device)(void *, const char *);
	void *tb;
};

#define CHILD_CHECK(c)                                                                             \
	do {                                                                                       \
		if (!(c)) {                                                                        \
			fprintf(stderr, "hotplug child: %s:%d: %s\n", __FILE__, __LINE__, #c);     \
			exit(1);                                                                   \
		}                                                                                  \
	} while (0)

static void umock_load(struct umock *u)
{
	void *lib = dlopen("libumockdev.so.0", RTLD_NOW);
	CHILD_CHECK(lib != NULL);
	*(void **)&u->testbed_new = dlsym(lib, "umockdev_testbed_new");
	*(void **)&u->add_from_string = dlsym(lib, "umockdev_testbed_add_from_string");
	*(void **)&u->uevent = dlsym(lib, "umockdev_testbed_uevent");
	*(void **)&u->remove_device = dlsym(lib, "umockdev_testbed_remove_device");
	CHILD_CHECK(u->testbed_new && u->add_from_string && u->uevent && u->remove_device);
	u->tb = u->testbed_new();
	CHILD_CHECK(u->tb != NULL);
}

/* Polls libusb's descriptors and handles events until one of ours is queued. */
static int wait_event(struct con_hotplug *h, struct con_usb_event *ev, int ms)
{
	for (int64_t end = now_ns() + ms * MS; now_ns() < end;) {
		struct pollfd fds[CON_MAX_POLLFDS];
		int n = con_hotplug_pollfds(h, fds, CON_MAX_POLLFDS);
		CHILD_CHECK(n > 0);
		poll(fds, (nfds_t)n, 100);
		CHILD_CHECK(con_hotplug_handle(h) == 0);
		if (con_hotplug_read(h, ev) == 1) {
			return 1;
		}
	}
	return 0;
}

static int hotplug_child(void)
{
	struct umock u;
	struct con_usb_event ev;
	struct con_hotplug *h = NULL;
	umock_load(&u);
	CHILD_CHECK(u.add_from_string(u.tb, camhead, NULL));
	CHILD_CHECK(u.add_from_string(u.tb, mouse, NULL));
	libusb_device **list = NULL;
	CHILD_CHECK(libusb_init(NULL) == 0);
	CHILD_CHECK(libusb_get_device_list(NULL, &list) == 2); /* both are on the bus */
	libusb_free_device_list(list, 1);
	libusb_exit(NULL);
	CHILD_CHECK(con_hotplug_open(CAMHEAD_VID, CAMHEAD_PID, &h) == 0);
	/* present at start: an arrival */
	CHILD_CHECK(wait_event(h, &ev, WAIT_MS));
	CHILD_CHECK(ev.kind == CON_USB_ARRIVED && ev.vid == CAMHEAD_VID && ev.pid == CAMHEAD_PID);
	CHILD_CHECK(ev.bus == 1 && ev.address == 2);
	CHILD_CHECK(con_hotplug_present(h));
	/* the camera head is pulled */
	u.uevent(u.tb, CAMHEAD_SYSPATH, "remove");
	u.remove_device(u.tb, CAMHEAD_SYSPATH);
	CHILD_CHECK(wait_event(h, &ev, WAIT_MS));
	CHILD_CHECK(ev.kind == CON_USB_LEFT && ev.vid == CAMHEAD_VID && ev.address == 2);
	CHILD_CHECK(!con_hotplug_present(h));
	/* and mounted again */
	CHILD_CHECK(u.add_from_string(u.tb, camhead, NULL));
	u.uevent(u.tb, CAMHEAD_SYSPATH, "add");
	CHILD_CHECK(wait_event(h, &ev, WAIT_MS));
	CHILD_CHECK(ev.kind == CON_USB_ARRIVED && con_hotplug_present(h));
	CHILD_CHECK(!wait_event(h, &ev, QUIET_MS)); /* the mouse never shows */
	struct con_hotplug_stats st;
	con_hotplug_stats(h, &st);
	CHILD_CHECK(st.arrivals == 2 && st.removals == 1 && st.overflow == 0);
	con_hotplug_close(h);
	printf("hotplug child: ok\n");
	return 0;
}

START_TEST(hotplug_umockdev)
{
	char self[512];
	ssize_t n = readlink("/proc/self/exe", self, sizeof(self) - 1);
	ck_assert_int_gt(n, 0);
	self[n] = '\0';
	char *argv[] = {"umockdev-run", "--", self, "--hotplug-child", NULL};
	/* umockdev-run preloads its library ahead of the ASan runtime (make asan) */
	const char *asan = getenv("ASAN_OPTIONS");
	char opts[512];
	snprintf(opts, sizeof(opts), "%s%sverify_asan_link_order=0", asan ? asan : "",
	         asan && *asan ? ":" : "");
	setenv("ASAN_OPTIONS", opts, 1);
	pid_t pid;
	int rc = posix_spawnp(&pid, "umockdev-run", NULL, NULL, argv, environ);
	ck_assert_msg(rc == 0, "umockdev-run (Debian package umockdev) not runnable: %s",
	              strerror(rc));
	int status = 0;
	ck_assert_int_eq(waitpid(pid, &status, 0), pid);
	ck_assert_msg(WIFEXITED(status) && WEXITSTATUS(status) == 0,
	              "hotplug scenario under umockdev failed (status %d)", status);
}
END_TEST

/* Without umockdev (no USB here at all) the watcher still opens: nothing present. */
START_TEST(hotplug_no_devices)
{
	struct con_hotplug *h = NULL;
	int rc = con_hotplug_open(CAMHEAD_VID, CAMHEAD_PID, &h);
	ck_assert_msg(rc == 0 || rc == -EIO, "rc %d", rc);
	if (rc == 0) {
		struct con_usb_event ev;
		ck_assert_int_eq(con_hotplug_handle(h), 0);
		ck_assert_int_eq(con_hotplug_read(h, &ev), 0);
		ck_assert(!con_hotplug_present(h));
	}
	con_hotplug_close(h);
}
END_TEST

int main(int argc, char **argv)
{
	if (argc > 1 && !strcmp(argv[1], "--hotplug-child")) {
		return hotplug_child();
	}
	Suite *s = suite_create("console");
	TCase *t = tcase_create("switch");
	tcase_set_timeout(t, 20);
	tcase_add_test(t, debounce_lockout);
	tcase_add_test(t, switch_replay_golden);
	tcase_add_test(t, switch_active_low_bit);
	tcase_add_test(t, switch_bad_input);
	suite_add_tcase(s, t);
	TCase *u = tcase_create("hotplug");
	tcase_set_timeout(u, 30);
	tcase_add_test(u, hotplug_umockdev);
	tcase_add_test(u, hotplug_no_devices);
	suite_add_tcase(s, u);
	SRunner *sr = srunner_create(s);
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	int failed = srunner_ntests_failed(sr);
	srunner_free(sr);
	return failed ? 1 : 0;
}

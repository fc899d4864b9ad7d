/*
 * hid_switch.c: con_switch of console.h. A reader thread takes input reports
 * from a HID backend (hid_private.h), extracts the configured button bit,
 * debounces it (lock-out after an accepted edge, with the state seen during
 * the lock-out taken when it ends) and queues press edges; an eventfd tells
 * the caller's poll loop. Everything is allocated at open.
 */
#include <errno.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/eventfd.h>
#include <unistd.h>

#include "drivers/console.h"
#include "drivers/hid_private.h"

#define SWITCH_IDLE_WAIT_MS 100 /* longest read wait: how soon close() is noticed */
#define SWITCH_NAME_MAX 16
#define NS_PER_MS 1000000LL

struct con_switch {
	const struct hid_backend *be;
	void *ctx;
	struct con_switch_config cfg;
	struct con_debounce deb;
	int efd;
	pthread_t thread;
	int started;
	pthread_mutex_t lock; /* guards what follows */
	int stop;
	int done;
	struct con_event q[CON_EVENT_QUEUE];
	unsigned qhead, qn;
	struct con_switch_stats st;
};

static const struct hid_backend *const hid_registry[] = {
    &hid_backend_hidapi,
    &hid_backend_replay,
    NULL,
};

void con_debounce_init(struct con_debounce *d, int64_t lockout_ns)
{
	memset(d, 0, sizeof(*d));
	d->lockout_ns = lockout_ns;
}

/* A change seen during the lock-out settles when the lock-out ends. */
static int settle(struct con_debounce *d, int64_t t_ns)
{
	if (d->raw == d->state || t_ns - d->last_edge_ns < d->lockout_ns) {
		return 0;
	}
	d->state = d->raw;
	d->last_edge_ns += d->lockout_ns;
	return d->state ? 1 : -1;
}

int con_debounce_feed(struct con_debounce *d, int raw, int64_t t_ns)
{
	raw = !!raw;
	if (!d->started) {
		/* the first state is the baseline: a pedal held at start is no press */
		d->started = 1;
		d->state = d->raw = raw;
		d->last_edge_ns = t_ns - d->lockout_ns;
		return 0;
	}
	/* first what the lock-out hid (also when no timeout came in between) */
	int before = settle(d, t_ns);
	int locked = t_ns - d->last_edge_ns < d->lockout_ns;
	if (raw != d->raw && locked) {
		d->bounces++;
	}
	d->raw = raw;
	int now = 0;
	if (raw != d->state && !locked) {
		d->state = raw;
		d->last_edge_ns = t_ns;
		now = raw ? 1 : -1;
	}
	if (before == 1 || now == 1) {
		return 1; /* a press happened (possibly after a settled release) */
	}
	return before ? before : now;
}

/* Queues a press (under the lock) and wakes the poll loop. */
static void push_press(struct con_switch *s, int64_t t)
{
	pthread_mutex_lock(&s->lock);
	if (s->qn == CON_EVENT_QUEUE) {
		s->st.overflow++;
	} else {
		s->q[(s->qhead + s->qn) % CON_EVENT_QUEUE] =
		    (struct con_event){.mono_ns = t, .pressed = 1};
		s->qn++;
		s->st.presses++;
		uint64_t one = 1;
		if (write(s->efd, &one, sizeof(one)) < 0) {
			/* the counter cannot overflow at one event per press */
		}
	}
	pthread_mutex_unlock(&s->lock);
}

/* How long to wait for the next report: until a pending lock-out ends. */
static int wait_ms(const struct con_switch *s, int64_t now)
{
	const struct con_debounce *d = &s->deb;
	if (!d->started || d->raw == d->state) {
		return SWITCH_IDLE_WAIT_MS;
	}
	int64_t left = d->last_edge_ns + d->lockout_ns - now;
	int ms = (int)(left / NS_PER_MS) + 1;
	return ms < 1 ? 1 : ms > SWITCH_IDLE_WAIT_MS ? SWITCH_IDLE_WAIT_MS : ms;
}

/* One report (or timeout, n == 0) through the debouncer. */
static void handle_report(struct con_switch *s, const uint8_t *buf, int n, int64_t t)
{
	int raw = s->deb.raw;
	if (n > 0) {
		pthread_mutex_lock(&s->lock);
		s->st.reports++;
		if (n <= s->cfg.report_byte) {
			s->st.short_reports++;
			pthread_mutex_unlock(&s->lock);
			return;
		}
		pthread_mutex_unlock(&s->lock);
		raw = ((buf[s->cfg.report_byte] >> s->cfg.report_bit) & 1) ^ !!s->cfg.active_low;
	} else if (!s->deb.started) {
		return;
	}
	if (con_debounce_feed(&s->deb, raw, t) == 1) {
		push_press(s, t);
	}
	pthread_mutex_lock(&s->lock);
	s->st.bounces = s->deb.bounces;
	pthread_mutex_unlock(&s->lock);
}

static int stopping(struct con_switch *s)
{
	pthread_mutex_lock(&s->lock);
	int stop = s->stop;
	pthread_mutex_unlock(&s->lock);
	return stop;
}

/* After -ENODEV: retry every reopen_ms until it is back or we stop. */
static void recover(struct con_switch *s)
{
	pthread_mutex_lock(&s->lock);
	s->st.lost++;
	pthread_mutex_unlock(&s->lock);
	while (!stopping(s)) {
		usleep((useconds_t)s->cfg.reopen_ms * 1000);
		if (s->be->reopen(s->ctx) == 0) {
			pthread_mutex_lock(&s->lock);
			s->st.reopens++;
			pthread_mutex_unlock(&s->lock);
			s->deb.started = 0; /* a new device: take its state as baseline */
			return;
		}
	}
}

static void *reader(void *arg)
{
	struct con_switch *s = arg;
	uint8_t buf[CON_MAX_REPORT];
	while (!stopping(s)) {
		int64_t t = 0;
		int n = s->be->read(s->ctx, buf, sizeof(buf), wait_ms(s, hid_now_ns()), &t);
		if (n == -ENODEV) {
			recover(s);
		} else if (n == -ENODATA) {
			break;
		} else if (n >= 0) {
			handle_report(s, buf, n, n > 0 ? t : hid_now_ns());
		}
	}
	pthread_mutex_lock(&s->lock);
	s->done = 1;
	pthread_mutex_unlock(&s->lock);
	return NULL;
}

static int check_config(struct con_switch_config *c)
{
	if (c->report_byte < 0 || c->report_byte >= CON_MAX_REPORT || c->report_bit < 0 ||
	    c->report_bit > 7 || c->debounce_ms < 0 || c->reopen_ms < 0) {
		return -EINVAL;
	}
	c->debounce_ms = c->debounce_ms ? c->debounce_ms : CON_DEFAULT_DEBOUNCE_MS;
	c->reopen_ms = c->reopen_ms ? c->reopen_ms : CON_DEFAULT_REOPEN_MS;
	return 0;
}

static const struct hid_backend *find_backend(const char *spec, const char **arg)
{
	const char *colon = strchr(spec, ':');
	if (!colon || colon - spec >= SWITCH_NAME_MAX) {
		return NULL;
	}
	for (const struct hid_backend *const *b = hid_registry; *b; b++) {
		if (strlen((*b)->name) == (size_t)(colon - spec) &&
		    !strncmp((*b)->name, spec, (size_t)(colon - spec))) {
			*arg = colon + 1;
			return *b;
		}
	}
	return NULL;
}

int con_switch_open(const char *spec, const struct con_switch_config *cfg, struct con_switch **ret)
{
	char scratch[8];
	struct con_switch_config c = cfg ? *cfg : (struct con_switch_config){0};
	char *err = c.err ? c.err : scratch;
	size_t err_len = c.err ? c.err_len : sizeof(scratch);
	const char *arg = NULL;
	const struct hid_backend *be = spec ? find_backend(spec, &arg) : NULL;
	if (!be || check_config(&c) < 0) {
		snprintf(err, err_len,
		         "foot switch: bad spec '%s' (hidapi:VVVV:PPPP or replay:FILE) "
		         "or report byte/bit",
		         spec ? spec : "(null)");
		return -EINVAL;
	}
	struct con_switch *s = calloc(1, sizeof(*s));
	if (!s) {
		return -ENOMEM;
	}
	s->be = be;
	s->cfg = c;
	s->cfg.err = NULL;
	con_debounce_init(&s->deb, (int64_t)c.debounce_ms * NS_PER_MS);
	pthread_mutex_init(&s->lock, NULL);
	s->efd = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
	int rc = s->efd < 0 ? -errno : be->open(arg, &s->ctx, err, err_len);
	if (rc == 0) {
		rc = -pthread_create(&s->thread, NULL, reader, s);
		s->started = rc == 0;
	}
	if (rc < 0) {
		con_switch_close(s);
		return rc;
	}
	*ret = s;
	return 0;
}

int con_switch_fd(const struct con_switch *s)
{
	return s->efd;
}

int con_switch_read(struct con_switch *s, struct con_event *ret)
{
	int got = 0;
	pthread_mutex_lock(&s->lock);
	if (s->qn > 0) {
		*ret = s->q[s->qhead];
		s->qhead = (s->qhead + 1) % CON_EVENT_QUEUE;
		s->qn--;
		got = 1;
	}
	if (s->qn == 0) {
		uint64_t v;
		if (read(s->efd, &v, sizeof(v)) < 0) {
			/* EAGAIN: already drained */
		}
	}
	pthread_mutex_unlock(&s->lock);
	return got;
}

int con_switch_done(const struct con_switch *s)
{
	struct con_switch *m = (struct con_switch *)s;
	pthread_mutex_lock(&m->lock);
	int d = m->done;
	pthread_mutex_unlock(&m->lock);
	return d;
}

void con_switch_stats(const struct con_switch *s, struct con_switch_stats *ret)
{
	struct con_switch *m = (struct con_switch *)s;
	pthread_mutex_lock(&m->lock);
	*ret = m->st;
	pthread_mutex_unlock(&m->lock);
}

void con_switch_close(struct con_switch *s)
{
	if (!s) {
		return;
	}
	if (s->started) {
		pthread_mutex_lock(&s->lock);
		s->stop = 1;
		pthread_mutex_unlock(&s->lock);
		pthread_join(s->thread, NULL);
	}
	if (s->ctx) {
		s->be->close(s->ctx);
	}
	if (s->efd >= 0) {
		close(s->efd);
	}
	pthread_mutex_destroy(&s->lock);
	free(s);
}

/*
 * trk_pcap.c: the recorded-stream DTrack backend ("pcap:PATH") and the
 * paced sender it shares with `handeye replay` (trk_replay).
 *
 * A feeder thread sends the recording's UDP payloads over loopback UDP with
 * their recorded spacing; the backend's descriptor is the receiving socket,
 * read by exactly the code of the live dtrack backend (trk_dtrack_drain), so
 * the caller cannot tell the recording from the device.
 */
#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "drivers/pcapfile.h"
#include "drivers/trk_private.h"

#define NS_PER_S 1000000000LL
#define RCVBUF_BYTES (1 << 20)
#define STOP_POLL_NS 50000000LL /* the feeder looks at its stop flag this often */

struct trk_pcap {
	struct trk base;
	int rx, tx; /* receiving socket (the caller's fd), sending socket */
	char *path;
	pthread_t thread;
	int started;
	volatile int stop;
	volatile int done;
	unsigned long sent;
	char buf[DTRACK_MAX_DATAGRAM + 1];
};

static int64_t mono_now(void)
{
	struct timespec ts;

	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (int64_t)ts.tv_sec * NS_PER_S + ts.tv_nsec;
}

/* Sleeps until CLOCK_MONOTONIC reaches due_ns or *stop is set. */
static void sleep_until(int64_t due_ns, const volatile int *stop)
{
	for (;;) {
		int64_t now = mono_now(), step = due_ns - now;
		if (step <= 0 || (stop != NULL && __atomic_load_n(stop, __ATOMIC_ACQUIRE))) {
			return;
		}
		if (step > STOP_POLL_NS) {
			step = STOP_POLL_NS;
		}
		int64_t until = now + step;
		struct timespec ts = {until / NS_PER_S, until % NS_PER_S};
		clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
	}
}

static int64_t ts_ns(const struct timespec *ts)
{
	return (int64_t)ts->tv_sec * NS_PER_S + ts->tv_nsec;
}

int trk_replay(const char *path, int fd, double speed, const volatile int *stop,
               unsigned long *ret_sent)
{
	char err[256];
	struct pcap_udp u;
	pcapr *r = pcapr_open(path, err, sizeof(err));
	int64_t start = mono_now(), first = 0, last_due = start;
	unsigned long sent = 0;
	int rc, have_first = 0, ret = 0;

	if (r == NULL) {
		return -EIO;
	}
	if (!(speed > 0)) {
		speed = 1.0;
	}
	while ((stop == NULL || !__atomic_load_n(stop, __ATOMIC_ACQUIRE)) &&
	       (rc = pcapr_next_udp(r, &u)) != 0) {
		if (rc == -EBADMSG) {
			continue; /* counted by the reader; the device would not have sent it */
		}
		if (rc < 0) {
			ret = -EIO;
			break;
		}
		if (!have_first) {
			first = ts_ns(&u.ts);
			have_first = 1;
		}
		int64_t due = start + (int64_t)((double)(ts_ns(&u.ts) - first) / speed);
		if (due < last_due) {
			due = last_due; /* a capture going back in time: send at once */
		}
		sleep_until(due, stop);
		last_due = due;
		if (send(fd, u.payload, u.len, 0) < 0 && errno != ECONNREFUSED) {
			ret = -errno;
			break;
		}
		sent++;
	}
	pcapr_close(r);
	*ret_sent = sent;
	return ret;
}

static void *feeder(void *arg)
{
	struct trk_pcap *p = arg;
	unsigned long sent = 0;

	trk_replay(p->path, p->tx, p->base.cfg.replay_speed, &p->stop, &sent);
	p->sent = sent;
	__atomic_store_n(&p->done, 1, __ATOMIC_RELEASE);
	return NULL;
}

/* A loopback UDP pair: rx bound to an ephemeral port, tx connected to it. */
static int loopback_pair(struct trk_pcap *p)
{
	struct sockaddr_in sa;
	socklen_t sl = sizeof(sa);

	p->rx = socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
	if (p->rx < 0) {
		return -errno;
	}
	int one = 1, rcvbuf = RCVBUF_BYTES;
	memset(&sa, 0, sizeof(sa));
	sa.sin_family = AF_INET;
	sa.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
	if (setsockopt(p->rx, SOL_SOCKET, SO_TIMESTAMPNS, &one, sizeof(one)) < 0 ||
	    bind(p->rx, (struct sockaddr *)&sa, sizeof(sa)) < 0 ||
	    getsockname(p->rx, (struct sockaddr *)&sa, &sl) < 0) {
		return -errno;
	}
	(void)setsockopt(p->rx, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof(rcvbuf));
	p->tx = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
	if (p->tx < 0 || connect(p->tx, (struct sockaddr *)&sa, sizeof(sa)) < 0) {
		return -errno;
	}
	return 0;
}

static void pc_close(struct trk *t);

static int pc_open(const char *arg, const struct trk_config *cfg, struct trk **ret)
{
	struct trk_pcap *p = calloc(1, sizeof(*p));
	char err[256];
	int r;

	if (p == NULL) {
		return -ENOMEM;
	}
	p->rx = p->tx = -1;
	r = trk_base_init(&p->base, &trk_pcap_ops, cfg);
	if (r < 0) {
		goto fail;
	}
	pcapr *probe = pcapr_open(arg, err, sizeof(err));
	if (probe == NULL) {
		r = -ENOENT;
		goto fail;
	}
	int link = pcapr_link(probe);
	pcapr_close(probe);
	if (!pcapr_link_supported(link)) {
		r = -EPROTONOSUPPORT; /* as trk_decode refuses it: nothing would be read */
		goto fail;
	}
	p->path = strdup(arg);
	if (p->path == NULL) {
		r = -ENOMEM;
		goto fail;
	}
	if ((r = loopback_pair(p)) < 0) {
		goto fail;
	}
	if ((r = -pthread_create(&p->thread, NULL, feeder, p)) < 0) {
		goto fail;
	}
	p->started = 1;
	*ret = &p->base;
	return 0;
fail:
	pc_close(&p->base);
	return r;
}

static int pc_fd(const struct trk *t)
{
	return trk_container_of(t, struct trk_pcap, base)->rx;
}

static int pc_pump(struct trk *t)
{
	struct trk_pcap *p = trk_container_of(t, struct trk_pcap, base);
	int done = __atomic_load_n(&p->done, __ATOMIC_ACQUIRE);
	int r = trk_dtrack_drain(t, p->rx, p->buf, sizeof(p->buf));
	char c;

	/* eof once the feeder finished and everything it sent has been read */
	if (done && r == 0 && recv(p->rx, &c, 1, MSG_PEEK | MSG_DONTWAIT) < 0 && errno == EAGAIN) {
		t->st.eof = 1;
	}
	return r;
}

static void pc_close(struct trk *t)
{
	struct trk_pcap *p = trk_container_of(t, struct trk_pcap, base);

	if (p->started) {
		__atomic_store_n(&p->stop, 1, __ATOMIC_RELEASE);
		pthread_join(p->thread, NULL);
	}
	if (p->rx >= 0) {
		close(p->rx);
	}
	if (p->tx >= 0) {
		close(p->tx);
	}
	free(p->path);
	trk_base_fini(t);
	free(p);
}

const struct trk_ops trk_pcap_ops = {
    .name = "pcap",    /* spec "pcap:PATH" (a tracker.pcap) */
    .open = pc_open,   /* loopback UDP pair + feeder thread on the recorded timeline */
    .fd = pc_fd,       /* the receiving socket */
    .pump = pc_pump,   /* the dtrack receive path; eof in the stats at the end */
    .close = pc_close, /* stops and joins the feeder */
};

/*
 * trk_dtrack.c: the ART DTrack UDP backend ("dtrack"), and the datagram
 * path it shares with the recorded-stream backend (trk_pcap.c).
 *
 * One datagram is one frame. It is stamped on receipt (SO_TIMESTAMPNS, which
 * the kernel takes in the receive path, converted from CLOCK_REALTIME to
 * CLOCK_MONOTONIC by the offset between the two clocks read right after
 * recvmsg; CLOCK_MONOTONIC itself if the stamp is missing or implausible),
 * parsed by dtrack_parse, filtered for duplicate frame counters, and its
 * `ts` (unwrapped across midnight) fed to the time map.
 */
#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "drivers/trk_private.h"

#define NS_PER_S 1000000000LL
#define RCVBUF_BYTES (1 << 20) /* ~2 s of a 300 Hz stream of 1.5 kB frames */
/*
 * A kernel stamp older than this is not believed: the socket buffer holds a
 * few seconds of a 300 Hz stream, so older means CLOCK_REALTIME was stepped
 * between the stamp and the read (then the read time is the better guess).
 */
#define STAMP_MAX_AGE_NS (10 * NS_PER_S)
#define MAX_DATAGRAMS_PER_PUMP 64 /* bounded work per trk_read call */

struct trk_dtrack {
	struct trk base;
	int fd;
	char buf[DTRACK_MAX_DATAGRAM + 1]; /* one more byte: truncation shows as MSG_TRUNC */
};

static int64_t now_ns(clockid_t clk)
{
	struct timespec ts;

	clock_gettime(clk, &ts);
	return (int64_t)ts.tv_sec * NS_PER_S + ts.tv_nsec;
}

/* Emits one sample of body b (a tracked 6d body) of frame f. */
static void push_body(struct trk *t, const struct dtrack_frame *f, const struct dtrack_body *b,
                      int64_t mono_ns, double dev_s, int64_t mapped)
{
	struct trk_sample s = {
	    .mono_ns = mono_ns,
	    .tracker_ts = dev_s,
	    .mapped_mono_ns = mapped,
	    .frame = f->frame,
	    .body = b->id,
	    .quality = b->quality,
	};

	for (int k = 0; k < 3; k++) {
		s.p[k] = b->pos_mm[k] / TRK_MM_PER_M;
	}
	trk_quat_from_R(b->R, s.q);
	trk_push(t, &s);
}

void trk_dtrack_datagram(struct trk *t, const char *buf, size_t len, int64_t mono_ns)
{
	struct dtrack_frame f;
	double dev_s;
	int64_t mapped;

	t->st.datagrams++;
	if (dtrack_parse(buf, len, &f) < 0) {
		t->st.bad++;
		return;
	}
	t->st.unknown_lines += (uint64_t)f.unknown_lines;
	if (f.has_fr && !trk_frame_is_new(t, f.frame)) {
		return;
	}
	t->st.frames++;
	if (f.has_ts) {
		trk_map_time(t, f.ts, 1, mono_ns, &dev_s, &mapped);
	} else {
		t->st.no_ts++;
		dev_s = (double)mono_ns / NS_PER_S;
		mapped = mono_ns;
	}
	if (t->cfg.body >= 0) {
		const struct dtrack_body *b = dtrack_find_body(&f, t->cfg.body);
		if (b == NULL || b->quality < 0) {
			t->st.no_body++;
			return;
		}
		push_body(t, &f, b, mono_ns, dev_s, mapped);
		return;
	}
	for (int i = 0; i < f.n_bodies; i++) {
		if (f.bodies[i].quality >= 0) {
			push_body(t, &f, &f.bodies[i], mono_ns, dev_s, mapped);
		}
	}
}

/* The receive time of a datagram: the kernel's stamp if there is a believable one. */
static int64_t receive_time(struct msghdr *mh)
{
	int64_t mono = now_ns(CLOCK_MONOTONIC), real = now_ns(CLOCK_REALTIME);

	for (struct cmsghdr *c = CMSG_FIRSTHDR(mh); c != NULL; c = CMSG_NXTHDR(mh, c)) {
		if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS &&
		    c->cmsg_len >= CMSG_LEN(sizeof(struct timespec))) {
			struct timespec ts;
			memcpy(&ts, CMSG_DATA(c), sizeof(ts));
			int64_t age = real - ((int64_t)ts.tv_sec * NS_PER_S + ts.tv_nsec);
			if (age >= 0 && age < STAMP_MAX_AGE_NS) {
				return mono - age;
			}
		}
	}
	return mono;
}

int trk_dtrack_drain(struct trk *t, int fd, char *buf, size_t cap)
{
	for (int i = 0; i < MAX_DATAGRAMS_PER_PUMP && trk_room(t) >= DTRACK_MAX_BODIES; i++) {
		union {
			char space[CMSG_SPACE(sizeof(struct timespec))];
			struct cmsghdr align;
		} ctl;
		struct iovec iov = {buf, cap};
		struct msghdr mh = {
		    .msg_iov = &iov,
		    .msg_iovlen = 1,
		    .msg_control = ctl.space,
		    .msg_controllen = sizeof(ctl.space),
		};
		ssize_t n = recvmsg(fd, &mh, MSG_DONTWAIT);
		if (n < 0) {
			if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) {
				return 0;
			}
			/* ICMP errors reported on a UDP socket are transient: ignore */
			if (errno == ECONNREFUSED) {
				continue;
			}
			return -errno;
		}
		int64_t mono = receive_time(&mh);
		if (mh.msg_flags & MSG_TRUNC) {
			t->st.datagrams++;
			t->st.bad++;
			continue;
		}
		trk_dtrack_datagram(t, buf, (size_t)n, mono);
	}
	return 0;
}

/* Joins group on fd (IPv4 multicast), on the interface of bind_addr if given. */
static int join_group(int fd, const char *group, const char *bind_addr)
{
	struct ip_mreq mr;

	memset(&mr, 0, sizeof(mr));
	if (inet_pton(AF_INET, group, &mr.imr_multiaddr) != 1 ||
	    !IN_MULTICAST(ntohl(mr.imr_multiaddr.s_addr))) {
		return -EINVAL;
	}
	mr.imr_interface.s_addr = htonl(INADDR_ANY);
	if (bind_addr != NULL && inet_pton(AF_INET, bind_addr, &mr.imr_interface) != 1) {
		return -EINVAL;
	}
	if (setsockopt(fd, IPPROTO_IP, IP_ADD_MEMBERSHIP, &mr, sizeof(mr)) < 0) {
		return -errno;
	}
	return 0;
}

int trk_dtrack_socket(const char *bind_addr, int port, const char *group, int *ret_fd)
{
	struct sockaddr_in sa = {.sin_family = AF_INET, .sin_port = htons((uint16_t)port)};
	int one = 1, rcvbuf = RCVBUF_BYTES, r;
	int fd;

	if (port <= 0 || port > UINT16_MAX) {
		return -EINVAL;
	}
	sa.sin_addr.s_addr = htonl(INADDR_ANY);
	if (group != NULL && (inet_pton(AF_INET, group, &sa.sin_addr) != 1 ||
	                      !IN_MULTICAST(ntohl(sa.sin_addr.s_addr)))) {
		return -EINVAL;
	}
	/* with a group, bind the group address so that only its datagrams arrive */
	const char *local = group != NULL ? group : bind_addr;
	if (local != NULL && inet_pton(AF_INET, local, &sa.sin_addr) != 1) {
		return -EINVAL;
	}
	fd = socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
	if (fd < 0) {
		return -errno;
	}
	/*
	 * Sharing the port is for a multicast group only, where every member
	 * receives each datagram. A unicast port stays ours alone: with
	 * SO_REUSEADDR a second process could bind it too and the kernel would
	 * hand each datagram to one of the two.
	 */
	if ((group != NULL && setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one)) < 0) ||
	    setsockopt(fd, SOL_SOCKET, SO_TIMESTAMPNS, &one, sizeof(one)) < 0) {
		r = -errno;
		goto fail;
	}
	/* best effort: the kernel caps it at net.core.rmem_max */
	(void)setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof(rcvbuf));
	if (bind(fd, (struct sockaddr *)&sa, sizeof(sa)) < 0) {
		r = -errno;
		goto fail;
	}
	if (group != NULL && (r = join_group(fd, group, bind_addr)) < 0) {
		goto fail;
	}
	*ret_fd = fd;
	return 0;
fail:
	close(fd);
	return r;
}

static int dt_open(const char *arg, const struct trk_config *cfg, struct trk **ret)
{
	struct trk_dtrack *d = calloc(1, sizeof(*d));
	int r;

	if (d == NULL) {
		return -ENOMEM;
	}
	d->fd = -1;
	r = trk_base_init(&d->base, &trk_dtrack_ops, cfg);
	if (r < 0) {
		goto fail;
	}
	if (*arg != '\0') {
		char *end;
		long port = strtol(arg, &end, 10);
		if (*end != '\0' || port <= 0 || port > UINT16_MAX) {
			r = -EINVAL;
			goto fail;
		}
		d->base.cfg.port = (int)port;
	}
	r = trk_dtrack_socket(d->base.cfg.bind_addr, d->base.cfg.port, d->base.cfg.mcast_group,
	                      &d->fd);
	if (r < 0) {
		goto fail;
	}
	*ret = &d->base;
	return 0;
fail:
	trk_dtrack_ops.close(&d->base);
	return r;
}

static int dt_fd(const struct trk *t)
{
	return trk_container_of(t, struct trk_dtrack, base)->fd;
}

static int dt_pump(struct trk *t)
{
	struct trk_dtrack *d = trk_container_of(t, struct trk_dtrack, base);

	return trk_dtrack_drain(t, d->fd, d->buf, sizeof(d->buf));
}

static void dt_close(struct trk *t)
{
	struct trk_dtrack *d = trk_container_of(t, struct trk_dtrack, base);

	if (d->fd >= 0) {
		close(d->fd);
	}
	trk_base_fini(t);
	free(d);
}

const struct trk_ops trk_dtrack_ops = {
    .name = "dtrack",  /* spec "dtrack" or "dtrack:PORT" */
    .open = dt_open,   /* UDP socket on cfg->port, joins cfg->mcast_group */
    .fd = dt_fd,       /* the socket */
    .pump = dt_pump,   /* recvmsg until EAGAIN, SO_TIMESTAMPNS stamps */
    .close = dt_close, /* closes the socket */
};

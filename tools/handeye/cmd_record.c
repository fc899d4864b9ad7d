/*
 * cmd_record.c: `handeye record SESSION [--camera SPEC] [--tracker-port P]
 * [--duration S]` captures the live streams into a session directory:
 * tracker UDP datagrams into SESSION/tracker.pcap (the bytes `tcpdump -w`
 * would write, stamped with the kernel's receive time, SO_TIMESTAMPNS) and
 * camera frames into SESSION/rgb.txt + SESSION/rgb/TIMESTAMP.png (TUM RGB-D
 * layout, camera clock). Stops after --duration seconds, on SIGINT/SIGTERM,
 * or when a replayed camera ends. Prints a JSON summary.
 */
#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/signalfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/timerfd.h>
#include <time.h>
#include <unistd.h>

#include "drivers/camera.h"
#include "drivers/imgconv.h"
#include "drivers/pcapfile.h"
#include "tools/handeye/cmd.h"

#define REC_DEFAULT_CAMERA "v4l2:/dev/video0"
#define REC_DEFAULT_PORT 5000 /* DTrack's usual output port */
#define REC_MAX_DATAGRAM 65536
#define REC_PATH 4096
#define REC_PNG_COMPRESSION 1 /* fast: capture must keep up */
#define REC_MAX_DURATION_S 86400.0
#define REC_UDP_RCVBUF (4 << 20)
#define REC_SLOTS 32   /* frames waiting for their PNG: ~1 s at 30 fps */
#define REC_WRITERS 2  /* PNG writer threads (the machine has 2 cores) */
#define REC_REAP_MS 50 /* longest poll wait: finished PNGs reach rgb.txt */

struct rec_opts {
	const char *session;
	const char *camera;
	int port;
	double duration_s; /* 0: until stopped */
};

/*
 * Frames are copied into a ring of slots and written as PNG by writer
 * threads, so that the capture loop never waits for zlib; rgb.txt lines are
 * written in order as slots complete. A frame that finds the ring full is
 * dropped and counted (the capture must not stall).
 */
enum slot_state { SLOT_FREE, SLOT_FILLED, SLOT_WRITING, SLOT_DONE };

struct slot {
	enum slot_state state;
	uint8_t *gray; /* width x height, allocated with the first frame */
	int width, height;
	double cam_ts;
	int failed;
};

struct writers {
	pthread_mutex_t lock;
	pthread_cond_t work;
	pthread_t th[REC_WRITERS];
	int started;
	int stop;
	const char *session;
	struct slot slots[REC_SLOTS];
	unsigned head, n;       /* oldest slot, slots in use */
	unsigned next, pending; /* next slot to hand to a writer, filled ones not handed */
};

struct recorder {
	struct rec_opts o;
	struct writers w;
	uint64_t ring_full;
	struct cam *cam;
	pcapw *pcap;
	FILE *rgb;
	int udp, sig, timer;
	uint64_t frames, png_errors, datagrams, truncated;
	uint8_t *dgram;
	int camera_ended;
};

static void record_usage(FILE *f)
{
	fprintf(
	    f,
	    "usage: handeye record SESSION [--camera SPEC] [--tracker-port P] [--duration S]\n"
	    "  --camera SPEC     v4l2:/dev/videoN (default %s), v4l2-fake:FILE, replay:DIR\n"
	    "  --tracker-port P  UDP port the tracker sends to (default %d)\n"
	    "  --duration S      stop after S seconds (default: SIGINT/SIGTERM or camera end)\n",
	    REC_DEFAULT_CAMERA, REC_DEFAULT_PORT);
}

static int parse_opts(int argc, char **argv, struct rec_opts *o)
{
	*o = (struct rec_opts){.camera = REC_DEFAULT_CAMERA, .port = REC_DEFAULT_PORT};
	for (int i = 1; i < argc; i++) {
		char *end = NULL;
		const char *v = i + 1 < argc ? argv[i + 1] : NULL;
		if (!strcmp(argv[i], "--camera") && v) {
			o->camera = v;
		} else if (!strcmp(argv[i], "--tracker-port") && v) {
			long p = strtol(v, &end, 10);
			if (*end || p <= 0 || p > 65535) {
				return -EINVAL;
			}
			o->port = (int)p;
		} else if (!strcmp(argv[i], "--duration") && v) {
			o->duration_s = strtod(v, &end);
			if (*end || !(o->duration_s > 0) || o->duration_s > REC_MAX_DURATION_S) {
				return -EINVAL;
			}
		} else if (argv[i][0] != '-' && !o->session) {
			o->session = argv[i];
			continue;
		} else {
			int known = !strcmp(argv[i], "--camera") ||
			            !strcmp(argv[i], "--tracker-port") ||
			            !strcmp(argv[i], "--duration");
			if (known) {
				fprintf(stderr, "handeye record: %s needs a value\n", argv[i]);
			} else if (argv[i][0] == '-') {
				fprintf(stderr, "handeye record: unknown option %s\n", argv[i]);
			} else {
				fprintf(stderr, "handeye record: one SESSION only ('%s')\n",
				        argv[i]);
			}
			return -EINVAL;
		}
		i++;
	}
	return o->session ? 0 : -EINVAL;
}

/* A UDP socket on the tracker port with kernel receive timestamps and the
 * destination address of each datagram. */
static int open_udp(int port)
{
	int one = 1, rcvbuf = REC_UDP_RCVBUF;
	int s = socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
	if (s < 0) {
		return -errno;
	}
	struct sockaddr_in a = {.sin_family = AF_INET,
	                        .sin_port = htons((uint16_t)port),
	                        .sin_addr.s_addr = htonl(INADDR_ANY)};
	setsockopt(s, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
	setsockopt(s, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof(rcvbuf));
	if (setsockopt(s, SOL_SOCKET, SO_TIMESTAMPNS, &one, sizeof(one)) < 0 ||
	    setsockopt(s, IPPROTO_IP, IP_PKTINFO, &one, sizeof(one)) < 0 ||
	    bind(s, (struct sockaddr *)&a, sizeof(a)) < 0) {
		int rc = -errno;
		close(s);
		return rc;
	}
	return s;
}

/* signalfd for SIGINT/SIGTERM, timerfd for the duration (or -1). */
static int open_control(struct recorder *r)
{
	sigset_t set;
	sigemptyset(&set);
	sigaddset(&set, SIGINT);
	sigaddset(&set, SIGTERM);
	sigprocmask(SIG_BLOCK, &set, NULL);
	r->sig = signalfd(-1, &set, SFD_NONBLOCK | SFD_CLOEXEC);
	r->timer = -1;
	if (r->sig < 0) {
		return -errno;
	}
	if (r->o.duration_s > 0) {
		r->timer = timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC);
		long long ns = (long long)(r->o.duration_s * 1e9);
		struct itimerspec its = {.it_value = {ns / 1000000000LL, ns % 1000000000LL}};
		if (r->timer < 0 || timerfd_settime(r->timer, 0, &its, NULL) < 0) {
			return -errno;
		}
	}
	return 0;
}

/* Creates SESSION, SESSION/rgb, rgb.txt and tracker.pcap. */
static int open_session(struct recorder *r)
{
	char p[REC_PATH], err[256] = "";
	if ((mkdir(r->o.session, 0755) < 0 && errno != EEXIST)) {
		fprintf(stderr, "handeye record: %s: %s\n", r->o.session, strerror(errno));
		return -errno;
	}
	snprintf(p, sizeof(p), "%s/rgb", r->o.session);
	if (mkdir(p, 0755) < 0 && errno != EEXIST) {
		fprintf(stderr, "handeye record: %s: %s\n", p, strerror(errno));
		return -errno;
	}
	snprintf(p, sizeof(p), "%s/rgb.txt", r->o.session);
	r->rgb = fopen(p, "w");
	if (!r->rgb) {
		fprintf(stderr, "handeye record: %s: %s\n", p, strerror(errno));
		return -errno;
	}
	fprintf(r->rgb,
	        "# color images (8-bit gray), recorded by handeye record\n"
	        "# camera: %s, timestamps in the camera clock (s)\n# timestamp filename\n",
	        r->o.camera);
	snprintf(p, sizeof(p), "%s/tracker.pcap", r->o.session);
	r->pcap = pcapw_open(p, err, sizeof(err));
	if (!r->pcap) {
		fprintf(stderr, "handeye record: %s: %s\n", p, err);
		return -EIO;
	}
	return 0;
}

/* Writes one slot's PNG (in a writer thread, lock not held). */
static int write_png(const char *session, const struct slot *sl)
{
	char path[REC_PATH];
	snprintf(path, sizeof(path), "%s/rgb/%.6f.png", session, sl->cam_ts);
	return imgconv_png_write_gray(path, sl->gray, sl->width, sl->height, sl->width,
	                              REC_PNG_COMPRESSION);
}

static void *writer(void *arg)
{
	struct writers *w = arg;
	pthread_mutex_lock(&w->lock);
	for (;;) {
		while (!w->stop && w->pending == 0) {
			pthread_cond_wait(&w->work, &w->lock);
		}
		if (w->pending == 0) {
			break; /* stopping and nothing left */
		}
		struct slot *sl = &w->slots[w->next];
		w->next = (w->next + 1) % REC_SLOTS;
		w->pending--;
		sl->state = SLOT_WRITING;
		pthread_mutex_unlock(&w->lock);
		int failed = write_png(w->session, sl) < 0;
		pthread_mutex_lock(&w->lock);
		sl->failed = failed;
		sl->state = SLOT_DONE;
	}
	pthread_mutex_unlock(&w->lock);
	return NULL;
}

static int start_writers(struct writers *w, const char *session)
{
	w->session = session;
	pthread_mutex_init(&w->lock, NULL);
	pthread_cond_init(&w->work, NULL);
	for (int i = 0; i < REC_WRITERS; i++) {
		if (pthread_create(&w->th[i], NULL, writer, w) != 0) {
			return -EAGAIN;
		}
		w->started++;
	}
	return 0;
}

/* Lets the writers finish what is queued and joins them. */
static void stop_writers(struct writers *w)
{
	pthread_mutex_lock(&w->lock);
	w->stop = 1;
	pthread_cond_broadcast(&w->work);
	pthread_mutex_unlock(&w->lock);
	for (int i = 0; i < w->started; i++) {
		pthread_join(w->th[i], NULL);
	}
	w->started = 0;
}

/* Appends finished slots to rgb.txt, oldest first, and frees them. */
static void reap(struct recorder *r)
{
	struct writers *w = &r->w;
	pthread_mutex_lock(&w->lock);
	while (w->n > 0 && w->slots[w->head].state == SLOT_DONE) {
		struct slot *sl = &w->slots[w->head];
		if (sl->failed) {
			r->png_errors++;
		} else {
			fprintf(r->rgb, "%.6f rgb/%.6f.png\n", sl->cam_ts, sl->cam_ts);
			r->frames++;
		}
		sl->state = SLOT_FREE;
		w->head = (w->head + 1) % REC_SLOTS;
		w->n--;
	}
	pthread_mutex_unlock(&w->lock);
}

/* Copies a frame into the next free slot for the writers (or counts it). */
static void enqueue(struct recorder *r, const struct cam_frame *f)
{
	struct writers *w = &r->w;
	pthread_mutex_lock(&w->lock);
	struct slot *sl = &w->slots[(w->head + w->n) % REC_SLOTS];
	size_t need = (size_t)f->width * (size_t)f->height;
	if (w->n == REC_SLOTS) {
		r->ring_full++;
		pthread_mutex_unlock(&w->lock);
		return;
	}
	if (!sl->gray || (size_t)sl->width * (size_t)sl->height < need) {
		free(sl->gray); /* first use, or a camera that came back larger */
		sl->gray = malloc(need);
	}
	if (!sl->gray) {
		r->png_errors++;
		pthread_mutex_unlock(&w->lock);
		return;
	}
	imgconv_grey_copy(f->gray, f->stride, f->width, f->height, sl->gray, f->width, 1);
	sl->width = f->width;
	sl->height = f->height;
	sl->cam_ts = f->cam_ts;
	sl->state = SLOT_FILLED;
	w->n++;
	w->pending++;
	pthread_cond_signal(&w->work);
	pthread_mutex_unlock(&w->lock);
}

/* Hands every frame the camera has ready to the writers. */
static void on_camera(struct recorder *r)
{
	struct cam_frame f;
	int rc;
	while ((rc = cam_read(r->cam, &f)) == 1) {
		enqueue(r, &f);
	}
	if (rc == -ENODATA) {
		r->camera_ended = 1;
	} else if (rc < 0) {
		fprintf(stderr, "handeye record: camera: %s, stopping\n", strerror(-rc));
		r->camera_ended = 1;
	}
}

/* Takes the receive timestamp and destination address from the control data. */
static void parse_cmsgs(struct msghdr *m, struct timespec *ts, uint32_t *dst)
{
	for (struct cmsghdr *c = CMSG_FIRSTHDR(m); c; c = CMSG_NXTHDR(m, c)) {
		if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS) {
			memcpy(ts, CMSG_DATA(c), sizeof(*ts));
		} else if (c->cmsg_level == IPPROTO_IP && c->cmsg_type == IP_PKTINFO) {
			struct in_pktinfo pi;
			memcpy(&pi, CMSG_DATA(c), sizeof(pi));
			*dst = ntohl(pi.ipi_addr.s_addr);
		}
	}
}

/* Appends every pending datagram to tracker.pcap. */
static int on_udp(struct recorder *r)
{
	for (;;) {
		struct sockaddr_in src;
		char ctl[CMSG_SPACE(sizeof(struct timespec)) +
		         CMSG_SPACE(sizeof(struct in_pktinfo))];
		struct iovec iov = {.iov_base = r->dgram, .iov_len = REC_MAX_DATAGRAM};
		struct msghdr m = {.msg_name = &src,
		                   .msg_namelen = sizeof(src),
		                   .msg_iov = &iov,
		                   .msg_iovlen = 1,
		                   .msg_control = ctl,
		                   .msg_controllen = sizeof(ctl)};
		ssize_t n = recvmsg(r->udp, &m, MSG_DONTWAIT);
		if (n < 0) {
			return errno == EAGAIN || errno == EINTR ? 0 : -errno;
		}
		struct timespec ts = {0, 0};
		uint32_t dst = INADDR_LOOPBACK;
		parse_cmsgs(&m, &ts, &dst);
		if (ts.tv_sec == 0) {
			clock_gettime(CLOCK_REALTIME, &ts); /* no kernel stamp: now */
		}
		r->truncated += (m.msg_flags & MSG_TRUNC) != 0;
		int rc =
		    pcapw_write_udp(r->pcap, &ts, ntohl(src.sin_addr.s_addr), ntohs(src.sin_port),
		                    dst, (uint16_t)r->o.port, r->dgram, (size_t)n);
		if (rc < 0) {
			return rc;
		}
		r->datagrams++;
	}
}

/* The poll loop. Returns 0 when told to stop, or a negative errno. */
static int run(struct recorder *r)
{
	struct pollfd fds[4] = {
	    {.fd = cam_fd(r->cam), .events = POLLIN},
	    {.fd = r->udp, .events = POLLIN},
	    {.fd = r->sig, .events = POLLIN},
	    {.fd = r->timer, .events = POLLIN},
	};
	while (!r->camera_ended || r->timer >= 0) {
		if (poll(fds, r->timer >= 0 ? 4 : 3, REC_REAP_MS) < 0 && errno != EINTR) {
			return -errno;
		}
		if (!r->camera_ended) {
			on_camera(r); /* also when not readable: reopen ticks live there */
		}
		reap(r);
		fds[0].fd = r->camera_ended ? -1 : cam_fd(r->cam);
		int rc = on_udp(r);
		if (rc < 0) {
			return rc;
		}
		if (fds[2].revents || fds[3].revents) {
			return 0;
		}
	}
	return 0;
}

static void print_summary(const struct recorder *r, int rc)
{
	struct cam_stats st;
	cam_stats(r->cam, &st);
	printf(
	    "{\"status\": \"%s\", \"session\": \"%s\", \"frames\": %llu, \"png_errors\": %llu, "
	    "\"dropped_writer_busy\": %llu, \"datagrams\": %llu, \"truncated_datagrams\": %llu, "
	    "\"camera\": {\"backend\": \"%s\", "
	    "\"frames\": %llu, \"drops\": %llu, \"errors\": %llu, \"bad\": %llu, \"lost\": %llu, "
	    "\"reopens\": %llu}}\n",
	    rc == 0 ? "ok" : "failed", r->o.session, (unsigned long long)r->frames,
	    (unsigned long long)r->png_errors, (unsigned long long)r->ring_full,
	    (unsigned long long)r->datagrams, (unsigned long long)r->truncated, cam_backend(r->cam),
	    (unsigned long long)st.frames, (unsigned long long)st.drops,
	    (unsigned long long)st.errors, (unsigned long long)st.bad, (unsigned long long)st.lost,
	    (unsigned long long)st.reopens);
}

static void close_recorder(struct recorder *r)
{
	cam_close(r->cam);
	if (r->udp >= 0) {
		close(r->udp);
	}
	if (r->sig >= 0) {
		close(r->sig);
	}
	if (r->timer >= 0) {
		close(r->timer);
	}
	free(r->dgram);
	if (r->w.started) {
		stop_writers(&r->w);
	}
	for (int i = 0; i < REC_SLOTS; i++) {
		free(r->w.slots[i].gray);
	}
}

/* Opens camera, socket, session files. Returns 0 or an exit status. */
static int setup(struct recorder *r)
{
	char err[256] = "";
	struct cam_config cc = {.err = err, .err_len = sizeof(err)};
	int rc = cam_open(r->o.camera, &cc, &r->cam);
	if (rc < 0) {
		fprintf(stderr, "handeye record: camera %s: %s\n", r->o.camera,
		        err[0] ? err : strerror(-rc));
		return HANDEYE_EXIT_USAGE;
	}
	r->udp = open_udp(r->o.port);
	if (r->udp < 0) {
		fprintf(stderr, "handeye record: UDP port %d: %s\n", r->o.port, strerror(-r->udp));
		return HANDEYE_EXIT_USAGE;
	}
	r->dgram = malloc(REC_MAX_DATAGRAM);
	if (!r->dgram || open_control(r) < 0 || open_session(r) < 0) {
		return HANDEYE_EXIT_USAGE;
	}
	if (start_writers(&r->w, r->o.session) < 0) {
		fprintf(stderr, "handeye record: cannot start PNG writer threads\n");
		return HANDEYE_EXIT_USAGE;
	}
	return 0;
}

HANDEYE_COMMAND(record, "capture camera frames and tracker UDP into a session directory")
{
	struct recorder r = {.udp = -1, .sig = -1, .timer = -1};
	if (argc > 1 && (!strcmp(argv[1], "--help") || !strcmp(argv[1], "-h"))) {
		record_usage(stdout);
		return HANDEYE_EXIT_OK;
	}
	if (parse_opts(argc, argv, &r.o) < 0) {
		record_usage(stderr);
		return HANDEYE_EXIT_USAGE;
	}
	int status = setup(&r);
	if (status == 0) {
		int rc = run(&r);
		if (rc < 0) {
			fprintf(stderr, "handeye record: %s\n", strerror(-rc));
		}
		stop_writers(&r.w); /* writes what is queued */
		reap(&r);
		int wrc = pcapw_close(r.pcap);
		int frc = fclose(r.rgb);
		r.pcap = NULL;
		r.rgb = NULL;
		rc = rc < 0 ? rc : wrc < 0 ? wrc : frc != 0 ? -EIO : 0;
		print_summary(&r, rc);
		status = rc == 0 ? HANDEYE_EXIT_OK : HANDEYE_EXIT_REJECTED;
	}
	if (r.pcap) {
		pcapw_close(r.pcap);
	}
	if (r.rgb) {
		fclose(r.rgb);
	}
	close_recorder(&r);
	return status;
}

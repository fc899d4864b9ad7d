/*
 * ndi_fake.c: a fake NDI device on a pty answering from a recording (see
 * ndi_fake.h).
 */
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "drivers/ndi.h"
#include "drivers/ndi_fake.h"

#define FAKE_POLL_MS 20
#define FAKE_IDLE_US 5000 /* no slave open: the master reports POLLHUP */
#define FAKE_CMD_MAX 256
#define FAKE_LINE_MAX (4 * NDI_MAX_REPLY + 64)
#define NS_PER_S 1000000000LL

struct fake_entry {
	double t;
	char dir;
	char *text;
	size_t len;
};

struct ndi_fake {
	char *link;
	int master;
	int paced;
	struct fake_entry *e;
	int n, i;
	double t_cmd; /* recorded time of the last matched command */
	struct ndi_fake_stats st;
	pthread_mutex_t lock;
	int stop; /* atomic */
	int started;
	pthread_t th;
};

/* Appends one parsed entry; -ENOMEM. */
static int add_entry(struct ndi_fake *f, const struct ndi_rec_entry *e, int *cap)
{
	if (f->n == *cap) {
		int nc = *cap ? 2 * *cap : 256;
		struct fake_entry *ne = realloc(f->e, (size_t)nc * sizeof(*ne));
		if (ne == NULL) {
			return -ENOMEM;
		}
		f->e = ne;
		*cap = nc;
	}
	f->e[f->n].text = malloc(e->len + 1);
	if (f->e[f->n].text == NULL) {
		return -ENOMEM;
	}
	memcpy(f->e[f->n].text, e->text, e->len + 1);
	f->e[f->n].len = e->len;
	f->e[f->n].dir = e->dir;
	f->e[f->n].t = e->t;
	f->n++;
	return 0;
}

static int load_script(struct ndi_fake *f, const char *path)
{
	static __thread char line[FAKE_LINE_MAX];
	FILE *in = fopen(path, "r");
	int cap = 0, r = 0;

	if (in == NULL) {
		return -ENOENT;
	}
	while (r == 0 && fgets(line, sizeof(line), in) != NULL) {
		struct ndi_rec_entry e;
		line[strcspn(line, "\n")] = '\0';
		int k = ndi_rec_parse(line, &e);
		if (k < 0) {
			r = -EBADMSG;
		} else if (k > 0) {
			r = add_entry(f, &e, &cap);
		}
	}
	fclose(in);
	f->st.entries = f->n;
	return r;
}

/* A new pty in packet mode, its slave reachable through f->link. */
static int new_pty(struct ndi_fake *f)
{
	int one = 1;

	f->master = posix_openpt(O_RDWR | O_NOCTTY | O_CLOEXEC);
	if (f->master < 0) {
		return -errno;
	}
	if (grantpt(f->master) < 0 || unlockpt(f->master) < 0 ||
	    ioctl(f->master, TIOCPKT, &one) < 0) {
		return -errno;
	}
	unlink(f->link);
	if (symlink(ptsname(f->master), f->link) < 0) {
		return -errno;
	}
	return 0;
}

/* Sleeps until the recorded delay after the last command has passed. */
static void pace(struct ndi_fake *f, double t_entry, const struct timespec *got_cmd)
{
	double d = t_entry - f->t_cmd;

	if (!f->paced || got_cmd == NULL || !(d > 0) || d > 1.0) {
		return;
	}
	int64_t due = (int64_t)got_cmd->tv_sec * NS_PER_S + got_cmd->tv_nsec + (int64_t)(d * 1e9);
	struct timespec ts = {due / NS_PER_S, due % NS_PER_S};
	clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
}

/* Plays the device's side up to the next command or break. */
static void play(struct ndi_fake *f, const struct timespec *got_cmd)
{
	while (f->i < f->n && f->e[f->i].dir != '>') {
		struct fake_entry *e = &f->e[f->i];
		if (e->dir == '<') {
			pace(f, e->t, got_cmd);
			/* BX replies are binary frames; everything else ends in CR */
			int bx = e->len > 1 && (unsigned char)e->text[0] == NDI_BX_START0 &&
			         (unsigned char)e->text[1] == NDI_BX_START1;
			if (write(f->master, e->text, e->len) < 0 ||
			    (!bx && write(f->master, "\r", 1) < 0)) {
				break;
			}
		} else if (!strcmp(e->text, "break")) {
			return;
		} else if (!strcmp(e->text, "unplug")) {
			close(f->master);
			f->st.unplugs++;
			if (new_pty(f) < 0) {
				__atomic_store_n(&f->stop, 1, __ATOMIC_RELEASE);
			}
		}
		f->i++;
	}
	f->st.done = f->i >= f->n;
}

/* A command line from the host: the script's next entry or a mismatch. */
static void on_command(struct ndi_fake *f, const char *cmd, size_t len)
{
	struct timespec now;
	char err[16];

	clock_gettime(CLOCK_MONOTONIC, &now);
	if (f->i >= f->n) {
		return; /* the script is over: the device went quiet */
	}
	struct fake_entry *e = &f->e[f->i];
	if (e->dir != '>' || e->len != len || memcmp(e->text, cmd, len) != 0) {
		f->st.mismatches++;
		int n = snprintf(err, sizeof(err), "ERROR01%04X\r", ndi_crc16("ERROR01", 7));
		if (write(f->master, err, (size_t)n) < 0) {
			return;
		}
		return;
	}
	f->t_cmd = e->t;
	f->i++;
	play(f, &now);
}

/* A packet-mode status byte: a flush stands for the host's break. */
static void on_status(struct ndi_fake *f, unsigned char status)
{
	struct timespec now;

	if (!(status & (TIOCPKT_FLUSHREAD | TIOCPKT_FLUSHWRITE)) || f->i >= f->n ||
	    f->e[f->i].dir != '!' || strcmp(f->e[f->i].text, "break") != 0) {
		return;
	}
	clock_gettime(CLOCK_MONOTONIC, &now);
	f->st.breaks++;
	f->t_cmd = f->e[f->i].t;
	f->i++;
	play(f, &now);
}

static void *fake_main(void *arg)
{
	struct ndi_fake *f = arg;
	char cmd[FAKE_CMD_MAX], buf[512];
	size_t cn = 0;

	pthread_mutex_lock(&f->lock);
	play(f, NULL);
	while (!__atomic_load_n(&f->stop, __ATOMIC_ACQUIRE)) {
		struct pollfd p = {f->master, POLLIN, 0};
		pthread_mutex_unlock(&f->lock);
		int k = poll(&p, 1, FAKE_POLL_MS);
		pthread_mutex_lock(&f->lock);
		if (k <= 0 || !(p.revents & POLLIN)) {
			if (p.revents & POLLHUP) {
				usleep(FAKE_IDLE_US);
			}
			continue;
		}
		ssize_t r = read(f->master, buf, sizeof(buf));
		if (r <= 0) {
			continue;
		}
		if (buf[0] != TIOCPKT_DATA) {
			cn = 0;
			on_status(f, (unsigned char)buf[0]);
			continue;
		}
		for (ssize_t j = 1; j < r; j++) {
			if (buf[j] == '\r') {
				on_command(f, cmd, cn);
				cn = 0;
			} else if (cn < sizeof(cmd)) {
				cmd[cn++] = buf[j];
			}
		}
	}
	pthread_mutex_unlock(&f->lock);
	return NULL;
}

int ndi_fake_open(const char *script_path, const char *link_path, int paced, struct ndi_fake **ret)
{
	struct ndi_fake *f = calloc(1, sizeof(*f));
	int r;

	if (f == NULL) {
		return -ENOMEM;
	}
	f->master = -1;
	f->paced = paced;
	pthread_mutex_init(&f->lock, NULL);
	f->link = strdup(link_path);
	if (f->link == NULL) {
		r = -ENOMEM;
		goto fail;
	}
	if ((r = load_script(f, script_path)) < 0 || (r = new_pty(f)) < 0) {
		goto fail;
	}
	if ((r = -pthread_create(&f->th, NULL, fake_main, f)) < 0) {
		goto fail;
	}
	f->started = 1;
	*ret = f;
	return 0;
fail:
	ndi_fake_close(f);
	return r;
}

void ndi_fake_stats(struct ndi_fake *f, struct ndi_fake_stats *ret)
{
	pthread_mutex_lock(&f->lock);
	*ret = f->st;
	ret->position = f->i;
	pthread_mutex_unlock(&f->lock);
}

void ndi_fake_close(struct ndi_fake *f)
{
	if (f == NULL) {
		return;
	}
	if (f->started) {
		__atomic_store_n(&f->stop, 1, __ATOMIC_RELEASE);
		pthread_join(f->th, NULL);
	}
	if (f->master >= 0) {
		close(f->master);
	}
	if (f->link != NULL) {
		unlink(f->link);
	}
	for (int i = 0; i < f->n; i++) {
		free(f->e[i].text);
	}
	free(f->e);
	free(f->link);
	pthread_mutex_destroy(&f->lock);
	free(f);
}

/*
 * trk_ndi.c: the NDI Combined API serial backend ("ndi:TTY").
 *
 * A non-blocking state machine driven by the caller's poll loop: the fd the
 * caller polls is an epoll set holding the tty and a timerfd (reply
 * timeouts, the settle time after COMM, reopen attempts after a cable pull).
 *
 *   serial break at 9600 8N1 -> "RESET" -> INIT -> COMM (switch rate) ->
 *   PHSR:02 + PINIT each -> PHSR:03 + PENA each (dynamic) -> TSTART ->
 *   TX:0001 polled, one command per reply.
 *
 * Every command carries a CRC and every reply's CRC is checked: a bad CRC or
 * a timeout resends the command (NDI_MAX_RETRIES), then resets with a break.
 * An unsolicited "RESET" (the device rebooted) restarts at INIT; a hangup
 * (read error or EOF: USB serial unplugged) closes the tty and retries
 * opening it every NDI_REOPEN_MS. With cfg->ndi_record the whole conversation
 * is written as a serial recording (ndi.h). Frame numbers / frame rate give
 * the device time; repeated frame numbers (polled faster than the camera
 * rate) are dropped as duplicates.
 */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/epoll.h>
#include <sys/timerfd.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "drivers/ndi.h"
#include "drivers/ndi_fake.h"
#include "drivers/trk_private.h"

#define NS_PER_S 1000000000LL
#define NS_PER_MS 1000000LL
#define NDI_START_BAUD 9600
#define NDI_RESET_TIMEOUT_MS 3000 /* the system answers a break within ~2 s */
#define NDI_REPLY_BASE_MS 500     /* processing time allowed before a reply starts */
#define NDI_REPLY_CHARS 2048      /* a long reply, for the transfer time at the rate */
#define NDI_BITS_PER_CHAR 10      /* 8N1: start + 8 data + stop */
#define NDI_COMM_SETTLE_MS 100    /* the device switches rate after its OKAY */
#define NDI_REOPEN_MS 500
#define NDI_MAX_RETRIES 3
#define NDI_CMD_MAX 64
#define NDI_READ_CHUNK 512
#define NDI_READS_PER_PUMP 64 /* bounded work per trk_read, even if the line floods */

enum step {
	ST_UNPLUGGED,
	ST_BREAK,
	ST_INIT,
	ST_COMM,
	ST_COMM_SETTLE,
	ST_PHSR_INIT,
	ST_PINIT,
	ST_PHSR_ENABLE,
	ST_PENA,
	ST_TSTART,
	ST_TX,
};

struct trk_ndi {
	struct trk base;
	char *path;
	int tty, ep, tfd;
	enum step step;
	int retries;
	char cmd[NDI_CMD_MAX];
	int cmd_len;
	char line[NDI_MAX_REPLY + 1];
	size_t line_n;
	int overflow;
	int binary;           /* collecting a BX frame rather than a CR-terminated line */
	struct ndi_phsr todo; /* handles to PINIT or PENA */
	int todo_i;
	int baud;              /* current host rate */
	struct ndi_fake *fake; /* ndireplay: the device answering from a recording */
	char *fake_dir;        /* ndireplay: private directory holding the pty link */
	FILE *rec;
};

/* The COMM rate codes the Combined API defines that termios can set. */
static const struct {
	int baud;
	speed_t speed;
	char code;
} rates[] = {
    {9600, B9600, '0'},     {19200, B19200, '2'},   {38400, B38400, '3'},   {57600, B57600, '4'},
    {115200, B115200, '5'}, {921600, B921600, '6'}, {230400, B230400, 'A'},
};

static int rate_index(int baud)
{
	for (size_t i = 0; i < sizeof(rates) / sizeof(rates[0]); i++) {
		if (rates[i].baud == baud) {
			return (int)i;
		}
	}
	return -1;
}

static int64_t now_ns(void)
{
	struct timespec ts;

	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (int64_t)ts.tv_sec * NS_PER_S + ts.tv_nsec;
}

/* Appends one entry to the recording, if there is one. */
static void rec(struct trk_ndi *n, char dir, const char *text, size_t len)
{
	char esc[4 * NDI_MAX_REPLY + 1];

	if (n->rec == NULL || ndi_rec_escape(text, len, esc, sizeof(esc)) < 0) {
		return;
	}
	fprintf(n->rec, "%.9f %c %s\n", (double)now_ns() / NS_PER_S, dir, esc);
	fflush(n->rec);
}

static void arm(struct trk_ndi *n, int64_t ms)
{
	struct itimerspec it = {{0, 0}, {ms / 1000, (ms % 1000) * NS_PER_MS}};

	timerfd_settime(n->tfd, 0, &it, NULL);
}

static int64_t reply_timeout_ms(const struct trk_ndi *n)
{
	return NDI_REPLY_BASE_MS + (int64_t)NDI_REPLY_CHARS * NDI_BITS_PER_CHAR * 1000 / n->baud;
}

/* Sets raw 8N1 at baud, no flow control, non-blocking reads. */
static int set_baud(struct trk_ndi *n, int baud)
{
	struct termios tio;
	int i = rate_index(baud);

	if (i < 0 || tcgetattr(n->tty, &tio) < 0) {
		return i < 0 ? -EINVAL : -errno;
	}
	cfmakeraw(&tio);
	tio.c_cflag |= CLOCAL | CREAD;
	tio.c_cflag &= ~(CRTSCTS | CSTOPB | PARENB);
	tio.c_cc[VMIN] = 1; /* with O_NONBLOCK: EAGAIN when empty, 0 only at hangup */
	tio.c_cc[VTIME] = 0;
	cfsetispeed(&tio, rates[i].speed);
	cfsetospeed(&tio, rates[i].speed);
	if (tcsetattr(n->tty, TCSANOW, &tio) < 0) {
		return -errno;
	}
	if (baud != n->baud) {
		char ev[32];
		int len = snprintf(ev, sizeof(ev), "baud %d", baud);
		rec(n, '!', ev, (size_t)len);
	}
	n->baud = baud;
	return 0;
}

static void tty_lost(struct trk_ndi *n);

/* Writes the framed command kept in n->cmd and arms the reply timeout. */
static void write_cmd(struct trk_ndi *n)
{
	ssize_t w = write(n->tty, n->cmd, (size_t)n->cmd_len);

	rec(n, '>', n->cmd, (size_t)n->cmd_len - 1);
	if (w < 0 && errno != EAGAIN) {
		tty_lost(n);
		return;
	}
	arm(n, reply_timeout_ms(n));
}

/* Sends a new command text (framed with its CRC) in the given step. */
static void send_cmd(struct trk_ndi *n, enum step step, const char *text)
{
	n->cmd_len = ndi_frame_command(text, n->cmd, sizeof(n->cmd));
	n->step = step;
	n->retries = 0;
	n->line_n = 0;
	write_cmd(n);
}

/* Serial break at 9600 baud; the device answers "RESET". */
static void go_break(struct trk_ndi *n)
{
	n->step = ST_BREAK;
	n->binary = 0;
	n->line_n = 0;
	n->overflow = 0;
	if (set_baud(n, NDI_START_BAUD) < 0) {
		tty_lost(n);
		return;
	}
	tcflush(n->tty, TCIOFLUSH);
	tcsendbreak(n->tty, 0);
	rec(n, '!', "break", 5);
	arm(n, NDI_RESET_TIMEOUT_MS);
}

/* The same command again, or a reset when it has failed too often. */
static void retry(struct trk_ndi *n)
{
	if (n->retries >= NDI_MAX_RETRIES || n->step == ST_BREAK || n->cmd_len <= 0) {
		go_break(n);
		return;
	}
	n->retries++;
	n->line_n = 0;
	write_cmd(n);
}

static void tty_lost(struct trk_ndi *n)
{
	if (n->tty >= 0) {
		epoll_ctl(n->ep, EPOLL_CTL_DEL, n->tty, NULL);
		close(n->tty);
		n->tty = -1;
		rec(n, '!', "unplug", 6);
	}
	n->step = ST_UNPLUGGED;
	arm(n, NDI_REOPEN_MS);
}

/* Opens the tty at 9600 8N1 and adds it to the epoll set. */
static int tty_open(struct trk_ndi *n)
{
	struct epoll_event ev = {.events = EPOLLIN};

	n->tty = open(n->path, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
	if (n->tty < 0) {
		return -errno;
	}
	n->baud = 0;
	ev.data.fd = n->tty;
	if (set_baud(n, NDI_START_BAUD) < 0 || epoll_ctl(n->ep, EPOLL_CTL_ADD, n->tty, &ev) < 0) {
		int r = -errno;
		close(n->tty);
		n->tty = -1;
		return r;
	}
	return 0;
}

/* PINIT/PENA the next handle of the PHSR list, or move on. */
static void next_handle(struct trk_ndi *n)
{
	char text[NDI_CMD_MAX];
	int h;

	if (n->todo_i >= n->todo.n) {
		if (n->step == ST_PINIT || n->step == ST_PHSR_INIT) {
			send_cmd(n, ST_PHSR_ENABLE, "PHSR:03");
		} else {
			send_cmd(n, ST_TSTART, "TSTART:");
		}
		return;
	}
	h = n->todo.handle[n->todo_i++];
	if (n->step == ST_PINIT || n->step == ST_PHSR_INIT) {
		snprintf(text, sizeof(text), "PINIT:%02X", (unsigned)h);
		send_cmd(n, ST_PINIT, text);
	} else {
		snprintf(text, sizeof(text), "PENA:%02XD", (unsigned)h);
		send_cmd(n, ST_PENA, text);
	}
}

/* INIT done: switch the rate if configured, else list the handles. */
static void after_init(struct trk_ndi *n)
{
	char text[NDI_CMD_MAX];
	int i = rate_index(n->base.cfg.ndi_baud);

	if (n->base.cfg.ndi_baud == NDI_START_BAUD || i < 0) {
		send_cmd(n, ST_PHSR_INIT, "PHSR:02");
		return;
	}
	snprintf(text, sizeof(text), "COMM:%c0000", rates[i].code);
	send_cmd(n, ST_COMM, text);
}

/* Turns a TX reply into samples. */
static void tx_samples(struct trk_ndi *n, const struct ndi_tx *tx, int64_t mono)
{
	struct trk *t = &n->base;
	uint32_t frame = 0;
	int have = 0, found = 0;
	double dev_s;
	int64_t mapped;

	for (int i = 0; i < tx->n; i++) {
		if (tx->tools[i].has_frame && (!have || tx->tools[i].frame > frame)) {
			frame = tx->tools[i].frame;
			have = 1;
		}
	}
	if (!have || !trk_frame_is_new(t, frame)) {
		return;
	}
	t->st.frames++;
	trk_map_time(t, frame / t->cfg.ndi_frame_hz, 0, mono, &dev_s, &mapped);
	for (int i = 0; i < tx->n; i++) {
		const struct ndi_tool *tool = &tx->tools[i];
		if (tool->state != NDI_TOOL_OK ||
		    (t->cfg.body >= 0 && tool->handle != t->cfg.body)) {
			continue;
		}
		double norm = sqrt(tool->q[0] * tool->q[0] + tool->q[1] * tool->q[1] +
		                   tool->q[2] * tool->q[2] + tool->q[3] * tool->q[3]);
		double sgn = tool->q[0] < 0 ? -1.0 : 1.0;
		struct trk_sample s = {
		    .mono_ns = mono,
		    .tracker_ts = dev_s,
		    .mapped_mono_ns = mapped,
		    .frame = tool->frame,
		    .body = tool->handle,
		    .quality = 1.0 / (1.0 + tool->err_mm),
		};
		for (int k = 0; k < 4; k++) {
			s.q[k] = sgn * tool->q[k] / norm;
		}
		for (int k = 0; k < 3; k++) {
			s.p[k] = tool->t_mm[k] / TRK_MM_PER_M;
		}
		trk_push(t, &s);
		found = 1;
	}
	if (t->cfg.body >= 0 && !found) {
		t->st.no_body++;
	}
}

/* The polling command: TX (ASCII) or BX (binary), option 0001. */
static const char *poll_cmd(const struct trk_ndi *n)
{
	return n->base.cfg.ndi_bx ? "BX:0001" : "TX:0001";
}

/* A complete BX frame (reply to a BX poll). */
static void on_bx(struct trk_ndi *n, const char *frame, size_t len, int64_t mono)
{
	struct ndi_tx tx;

	rec(n, '<', frame, len);
	n->base.st.datagrams++;
	if (ndi_parse_bx((const uint8_t *)frame, len, &tx) < 0) {
		n->base.st.bad++;
		retry(n);
		return;
	}
	tx_samples(n, &tx, mono);
	send_cmd(n, ST_TX, poll_cmd(n));
}

/*
 * Adds one byte of a BX frame; 1 when the frame was handled (complete or
 * refused), 0 while it needs more.
 */
static int bx_byte(struct trk_ndi *n, char c, int64_t mono)
{
	n->line[n->line_n++] = c;
	int total = ndi_bx_frame_len((const uint8_t *)n->line, n->line_n);
	if (total == -EAGAIN || (total > 0 && n->line_n < (size_t)total)) {
		return 0;
	}
	if (total < 0) {
		n->base.st.datagrams++;
		n->base.st.bad++;
		rec(n, '<', n->line, n->line_n);
		tcflush(n->tty, TCIFLUSH); /* the rest of the frame is garbage */
		retry(n);
	} else {
		on_bx(n, n->line, n->line_n, mono);
	}
	return 1;
}

/* An OKAY (or data) reply to the command of the current step. */
static void on_reply(struct trk_ndi *n, const char *body, size_t len, int64_t mono)
{
	struct ndi_tx tx;

	switch (n->step) {
	case ST_INIT:
		after_init(n);
		return;
	case ST_COMM:
		tcdrain(n->tty);
		n->step = ST_COMM_SETTLE;
		arm(n, NDI_COMM_SETTLE_MS);
		return;
	case ST_PHSR_INIT:
	case ST_PHSR_ENABLE:
		if (ndi_parse_phsr(body, len, &n->todo) < 0) {
			n->base.st.bad++;
			retry(n);
			return;
		}
		n->todo_i = 0;
		next_handle(n);
		return;
	case ST_PINIT:
	case ST_PENA:
		next_handle(n);
		return;
	case ST_TSTART:
		send_cmd(n, ST_TX, poll_cmd(n));
		return;
	case ST_TX:
		n->base.st.datagrams++;
		if (ndi_parse_tx(body, len, &tx) < 0) {
			n->base.st.bad++;
			retry(n);
			return;
		}
		tx_samples(n, &tx, mono);
		send_cmd(n, ST_TX, poll_cmd(n));
		return;
	default:
		return;
	}
}

/* One complete reply line (CR removed). */
static void on_line(struct trk_ndi *n, const char *line, size_t len, int64_t mono)
{
	int code, blen;

	rec(n, '<', line, len);
	blen = ndi_check_reply(line, len);
	if (blen >= 0 && ndi_reply_is(line, (size_t)blen, "RESET")) {
		if (n->step != ST_BREAK) {
			n->base.st.device_resets++; /* unsolicited: the device rebooted */
		}
		n->base.have_frame = 0;
		if (set_baud(n, NDI_START_BAUD) < 0) {
			tty_lost(n);
			return;
		}
		send_cmd(n, ST_INIT, "INIT:");
		return;
	}
	if (n->step == ST_BREAK || n->step == ST_UNPLUGGED || n->step == ST_COMM_SETTLE) {
		return; /* noise before the reset reply, or after COMM's OKAY */
	}
	if (blen < 0) {
		n->base.st.bad++;
		if (n->step == ST_TX) {
			n->base.st.datagrams++;
		}
		retry(n);
		return;
	}
	if (ndi_reply_error(line, (size_t)blen, &code)) {
		n->base.st.bad++;
		if (n->step == ST_PINIT || n->step == ST_PENA) {
			next_handle(n); /* that tool cannot be used; the others can */
		} else {
			go_break(n);
		}
		return;
	}
	on_reply(n, line, (size_t)blen, mono);
}

/* Splits received bytes into CR-terminated lines. */
static void on_bytes(struct trk_ndi *n, const char *b, size_t len, int64_t mono)
{
	for (size_t i = 0; i < len && n->tty >= 0; i++) {
		if (!n->binary && n->line_n == 0 && n->step == ST_TX && n->base.cfg.ndi_bx &&
		    (unsigned char)b[i] == NDI_BX_START0) {
			n->binary = 1;
		}
		if (n->binary) {
			if (bx_byte(n, b[i], mono)) {
				n->binary = 0;
				n->line_n = 0;
			}
			continue;
		}
		if (b[i] == '\r') {
			if (n->overflow) {
				n->base.st.bad++;
				n->overflow = 0;
				retry(n);
			} else {
				on_line(n, n->line, n->line_n, mono);
			}
			n->line_n = 0;
		} else if (n->line_n < NDI_MAX_REPLY) {
			n->line[n->line_n++] = b[i];
		} else {
			n->overflow = 1;
		}
	}
}

static void on_timer(struct trk_ndi *n)
{
	switch (n->step) {
	case ST_UNPLUGGED:
		if (tty_open(n) == 0) {
			rec(n, '!', "replug", 6);
			n->base.st.device_resets++;
			go_break(n);
		} else {
			arm(n, NDI_REOPEN_MS);
		}
		return;
	case ST_BREAK:
		go_break(n);
		return;
	case ST_COMM_SETTLE: {
		int i = rate_index(n->base.cfg.ndi_baud);
		if (set_baud(n, rates[i].baud) < 0) {
			tty_lost(n);
			return;
		}
		send_cmd(n, ST_PHSR_INIT, "PHSR:02");
		return;
	}
	default:
		retry(n); /* no reply in time */
		return;
	}
}

static int nd_pump(struct trk *t)
{
	struct trk_ndi *n = trk_container_of(t, struct trk_ndi, base);
	uint64_t expirations;
	char buf[NDI_READ_CHUNK];

	if (read(n->tfd, &expirations, sizeof(expirations)) == (ssize_t)sizeof(expirations)) {
		on_timer(n);
	}
	for (int i = 0; i < NDI_READS_PER_PUMP && n->tty >= 0 && trk_room(t) >= NDI_MAX_HANDLES;
	     i++) {
		ssize_t r = read(n->tty, buf, sizeof(buf));
		int64_t mono = now_ns();
		if (r < 0 && (errno == EAGAIN || errno == EINTR)) {
			break;
		}
		if (r <= 0) {
			tty_lost(n); /* EOF or EIO: the cable was pulled */
			break;
		}
		on_bytes(n, buf, (size_t)r, mono);
	}
	return 0;
}

static void nd_close(struct trk *t)
{
	struct trk_ndi *n = trk_container_of(t, struct trk_ndi, base);

	if (n->tty >= 0) {
		close(n->tty);
	}
	if (n->tfd >= 0) {
		close(n->tfd);
	}
	if (n->ep >= 0) {
		close(n->ep);
	}
	if (n->rec != NULL) {
		fclose(n->rec);
	}
	ndi_fake_close(n->fake);
	if (n->fake_dir != NULL) {
		rmdir(n->fake_dir);
		free(n->fake_dir);
	}
	free(n->path);
	trk_base_fini(t);
	free(n);
}

/* Creates the epoll set with the timer in it. */
static int nd_setup(struct trk_ndi *n)
{
	struct epoll_event ev = {.events = EPOLLIN};

	n->ep = epoll_create1(EPOLL_CLOEXEC);
	n->tfd = timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC);
	if (n->ep < 0 || n->tfd < 0) {
		return -errno;
	}
	ev.data.fd = n->tfd;
	if (epoll_ctl(n->ep, EPOLL_CTL_ADD, n->tfd, &ev) < 0) {
		return -errno;
	}
	return 0;
}

static int nd_open(const char *arg, const struct trk_config *cfg, struct trk **ret)
{
	struct trk_ndi *n = calloc(1, sizeof(*n));
	int r;

	if (n == NULL) {
		return -ENOMEM;
	}
	n->tty = n->ep = n->tfd = -1;
	if ((r = trk_base_init(&n->base, &trk_ndi_ops, cfg)) < 0 || (r = nd_setup(n)) < 0) {
		goto fail;
	}
	if (*arg == '\0' || rate_index(n->base.cfg.ndi_baud) < 0) {
		r = -EINVAL;
		goto fail;
	}
	n->path = strdup(arg);
	if (n->path == NULL) {
		r = -ENOMEM;
		goto fail;
	}
	if (n->base.cfg.ndi_record != NULL) {
		n->rec = fopen(n->base.cfg.ndi_record, "w");
		if (n->rec == NULL) {
			r = -errno;
			goto fail;
		}
		fprintf(n->rec,
		        "# handeyed NDI serial recording (tracker.ndi)\n# device %s\n"
		        "# frame_hz %g\n",
		        arg, n->base.cfg.ndi_frame_hz);
	}
	if ((r = tty_open(n)) < 0) {
		goto fail;
	}
	go_break(n);
	*ret = &n->base;
	return 0;
fail:
	nd_close(&n->base);
	return r;
}

/*
 * "ndireplay:RECORDING": a fake device on a pty answers from the recording
 * (paced by its timestamps) and the real driver talks to it.
 */
static int nd_replay_open(const char *arg, const struct trk_config *cfg, struct trk **ret)
{
	char dir[] = "/tmp/handeyed-ndi.XXXXXX", link[sizeof(dir) + 8];
	struct ndi_fake *fake = NULL;
	struct trk *t = NULL;
	int r;

	if (mkdtemp(dir) == NULL) {
		return -errno;
	}
	snprintf(link, sizeof(link), "%s/tty", dir);
	if ((r = ndi_fake_open(arg, link, 1, &fake)) < 0 || (r = nd_open(link, cfg, &t)) < 0) {
		ndi_fake_close(fake);
		rmdir(dir);
		return r;
	}
	struct trk_ndi *n = trk_container_of(t, struct trk_ndi, base);
	n->fake = fake;
	n->fake_dir = strdup(dir);
	*ret = t;
	return 0;
}

static int nd_fd(const struct trk *t)
{
	return trk_container_of(t, struct trk_ndi, base)->ep;
}

const struct trk_ops trk_ndi_ops = {
    .name = "ndi",     /* spec "ndi:/dev/ttyUSB0" */
    .open = nd_open,   /* opens the tty at 9600 8N1, sends a break */
    .fd = nd_fd,       /* epoll set: tty + timerfd */
    .pump = nd_pump,   /* timer and bytes through the state machine */
    .close = nd_close, /* closes tty, timer, recording */
};

const struct trk_ops trk_ndireplay_ops = {
    .name = "ndireplay",    /* spec "ndireplay:SESSION/tracker.ndi" */
    .open = nd_replay_open, /* fake device on a pty + the real driver on it */
    .fd = nd_fd,            /* as ndi */
    .pump = nd_pump,        /* as ndi */
    .close = nd_close,      /* also stops the fake device */
};

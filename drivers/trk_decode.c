/*
 * trk_decode.c: offline decoding of tracker recordings to TUM trajectories
 * (`handeye decode-tracker`) or to a callback (trk_decode_each, for
 * `handeye calibrate`), with the same parsing, duplicate rule and midnight
 * unwrapping as the live drivers.
 */
#include <errno.h>
#include <stdio.h>
#include <string.h>

#include <math.h>
#include <stdlib.h>
#include <sys/stat.h>

#include "drivers/ndi.h"
#include "drivers/pcapfile.h"
#include "drivers/trk_private.h"

/* A recording line: an escaped NDI reply (4 bytes a byte at most) plus its stamp. */
#define TRK_NDI_MAX_LINE (4 * NDI_MAX_REPLY + 64)
/* Lines looked at for the first entry when telling a serial recording apart. */
#define TRK_NDI_PROBE_LINES 64

/* Distinct body ids and how many frames tracked each. */
struct body_tally {
	int n;
	int id[64];
	uint64_t count[64];
};

static void tally(struct body_tally *b, int id)
{
	for (int i = 0; i < b->n; i++) {
		if (b->id[i] == id) {
			b->count[i]++;
			return;
		}
	}
	if (b->n < (int)(sizeof(b->id) / sizeof(b->id[0]))) {
		b->id[b->n] = id;
		b->count[b->n++] = 1;
	}
}

/* The body in the most frames, lowest id on a tie; -1 if none. */
static int most_tracked(const struct body_tally *b)
{
	int best = -1;
	uint64_t n = 0;

	for (int i = 0; i < b->n; i++) {
		if (b->count[i] > n || (b->count[i] == n && b->id[i] < best)) {
			best = b->id[i];
			n = b->count[i];
		}
	}
	return best;
}

/* trk_decode's callback: one TUM line "ts tx ty tz qx qy qz qw" (metres) a pose. */
static void write_tum(void *ctx, const struct trk_decode_frame *f)
{
	if (f->has_pose) {
		fprintf((FILE *)ctx, "%.6f %.6f %.6f %.6f %.9f %.9f %.9f %.9f\n", f->tracker_ts,
		        f->p[0], f->p[1], f->p[2], f->q[1], f->q[2], f->q[3], f->q[0]);
	}
}

/* A DTrack body's pose into a frame (metres, quaternion). */
static void dt_pose(const struct dtrack_body *b, struct trk_decode_frame *out)
{
	out->has_pose = 1;
	for (int k = 0; k < 3; k++) {
		out->p[k] = b->pos_mm[k] / TRK_MM_PER_M;
	}
	trk_quat_from_R(b->R, out->q);
	out->quality = b->quality;
}

/* State of one decoding pass over DTrack datagrams. */
struct dt_pass {
	struct trk_decode_summary *s;
	trk_decode_fn fn; /* NULL: count only */
	void *ctx;
	struct body_tally bodies;
	struct tmap_unwrap unwrap;
	int have_frame, have_pose;
	uint32_t last_frame;
	double last_ts;
};

/* One datagram (captured at capture_s): counts, filters, hands it to p->fn. */
static void dt_datagram(struct dt_pass *p, const struct pcap_udp *u, int body)
{
	struct trk_decode_summary *s = p->s;
	struct dtrack_frame f;

	s->datagrams++;
	if (dtrack_parse((const char *)u->payload, u->len, &f) < 0) {
		s->bad++;
		return;
	}
	s->unknown_lines += (uint64_t)f.unknown_lines;
	if (f.has_fr) {
		if (p->have_frame && (uint32_t)(p->last_frame - f.frame) < TRK_DUP_WINDOW) {
			s->duplicates++;
			return;
		}
		p->have_frame = 1;
		p->last_frame = f.frame;
	}
	s->frames++;
	for (int i = 0; i < f.n_bodies; i++) {
		if (f.bodies[i].quality >= 0) {
			tally(&p->bodies, f.bodies[i].id);
		}
	}
	if (!f.has_ts) {
		s->no_ts++;
		return;
	}
	struct trk_decode_frame out = {
	    .capture_s = (double)u->ts.tv_sec + 1e-9 * (double)u->ts.tv_nsec,
	    .tracker_ts = tmap_unwrap(&p->unwrap, f.ts),
	};
	const struct dtrack_body *b = dtrack_find_body(&f, body);
	if (b == NULL || b->quality < 0) {
		s->frames_without_body++;
	} else if (p->have_pose && !(out.tracker_ts > p->last_ts)) {
		s->not_increasing++;
	} else {
		if (!p->have_pose) {
			s->first_ts = out.tracker_ts;
		}
		p->have_pose = 1;
		p->last_ts = s->last_ts = out.tracker_ts;
		s->poses++;
		dt_pose(b, &out);
	}
	if (p->fn != NULL) {
		p->fn(p->ctx, &out);
	}
}

/*
 * One pass over a capture file; body < 0 only tallies bodies. Returns 0, or
 * -ENOENT if it cannot be opened (err filled).
 */
static int dt_pass_file(const char *path, int body, struct dt_pass *p, char *err, size_t errlen)
{
	pcapr *r = pcapr_open(path, err, errlen);
	struct pcap_udp u;
	int rc;

	if (r == NULL) {
		return -ENOENT;
	}
	while ((rc = pcapr_next_udp(r, &u)) != 0) {
		if (rc == -EBADMSG) {
			continue;
		}
		if (rc < 0) {
			p->s->truncated = 1;
			break;
		}
		dt_datagram(p, &u, body);
	}
	p->s->skipped_packets = pcapr_skipped(r);
	pcapr_close(r);
	return 0;
}

/* Runs the passes over a DTrack capture. */
static int decode_pcap(const char *path, int body, trk_decode_fn fn, void *ctx,
                       struct trk_decode_summary *ret, char *err, size_t errlen)
{
	static struct dt_pass p; /* the tally is big-ish; decoding is not reentrant-critical */
	struct trk_decode_summary s;
	int r;

	if (body < 0) {
		memset(&p, 0, sizeof(p));
		memset(&s, 0, sizeof(s));
		p.s = &s;
		tmap_unwrap_init(&p.unwrap);
		if ((r = dt_pass_file(path, -1, &p, err, errlen)) < 0) {
			return r;
		}
		body = most_tracked(&p.bodies);
	}
	memset(&p, 0, sizeof(p));
	memset(&s, 0, sizeof(s));
	p.s = &s;
	p.fn = fn;
	p.ctx = ctx;
	tmap_unwrap_init(&p.unwrap);
	if ((r = dt_pass_file(path, body, &p, err, errlen)) < 0) {
		return r;
	}
	s.format = "pcap";
	s.body = body;
	s.n_bodies = p.bodies.n;
	memcpy(s.bodies, p.bodies.id, sizeof(s.bodies));
	s.midnight_wraps = (int)(p.unwrap.add / DTRACK_DAY_S);
	*ret = s;
	return 0;
}

/* State of one pass over an NDI serial recording. */
struct ndi_pass {
	struct trk_decode_summary *s;
	trk_decode_fn fn; /* NULL: count only */
	void *ctx;
	struct body_tally bodies;
	double hz;
	int tx_pending; /* the last command was a TX */
	int have_frame, have_pose, new_epoch;
	uint32_t last_frame;
	double epoch;           /* device seconds added to frame / hz in this epoch */
	double last_ts, last_t; /* last pose: device time and host time */
};

/* An NDI tool's pose into a frame (metres, unit quaternion with w >= 0). */
static void ndi_pose(const struct ndi_tool *t, struct trk_decode_frame *out)
{
	double n =
	    sqrt(t->q[0] * t->q[0] + t->q[1] * t->q[1] + t->q[2] * t->q[2] + t->q[3] * t->q[3]);
	double sgn = t->q[0] < 0 ? -1.0 : 1.0;

	out->has_pose = 1;
	for (int k = 0; k < 3; k++) {
		out->p[k] = t->t_mm[k] / TRK_MM_PER_M;
	}
	for (int k = 0; k < 4; k++) {
		out->q[k] = sgn * t->q[k] / n;
	}
	out->quality = 1.0 / (1.0 + t->err_mm);
}

/* A TX reply (CRC checked) of the recording at host time t. */
static void ndi_tx_reply(struct ndi_pass *p, const struct ndi_tx *tx, double t, int body)
{
	struct trk_decode_summary *s = p->s;
	const struct ndi_tool *tool = NULL;
	uint32_t frame = 0;
	int have = 0;

	for (int i = 0; i < tx->n; i++) {
		if (tx->tools[i].has_frame && (!have || tx->tools[i].frame > frame)) {
			frame = tx->tools[i].frame;
			have = 1;
		}
		if (tx->tools[i].state == NDI_TOOL_OK) {
			tally(&p->bodies, tx->tools[i].handle);
			tool = tx->tools[i].handle == body ? &tx->tools[i] : tool;
		}
	}
	if (!have) {
		return;
	}
	if (p->have_frame && (uint32_t)(p->last_frame - frame) < TRK_DUP_WINDOW) {
		s->duplicates++;
		return;
	}
	p->have_frame = 1;
	p->last_frame = frame;
	s->frames++;
	if (p->new_epoch && p->have_pose) {
		/* the frame counter restarted: continue by the host time that passed */
		p->epoch = p->last_ts + (t - p->last_t) - frame / p->hz;
	}
	p->new_epoch = 0;
	struct trk_decode_frame out = {.capture_s = t, .tracker_ts = p->epoch + frame / p->hz};
	if (tool == NULL) {
		s->frames_without_body++;
	} else if (p->have_pose && !(out.tracker_ts > p->last_ts)) {
		s->not_increasing++;
	} else {
		if (!p->have_pose) {
			s->first_ts = out.tracker_ts;
		}
		p->have_pose = 1;
		p->last_ts = s->last_ts = out.tracker_ts;
		p->last_t = t;
		s->poses++;
		ndi_pose(tool, &out);
	}
	if (p->fn != NULL) {
		p->fn(p->ctx, &out);
	}
}

/* One entry of the recording. */
static void ndi_entry(struct ndi_pass *p, const struct ndi_rec_entry *e, int body)
{
	struct ndi_tx tx;
	int blen;

	if (e->dir == '>') {
		p->tx_pending =
		    e->len >= 3 && (!memcmp(e->text, "TX:", 3) || !memcmp(e->text, "BX:", 3));
		return;
	}
	if (e->dir != '<') {
		return;
	}
	if (p->tx_pending && e->len > 0 && (unsigned char)e->text[0] == NDI_BX_START0) {
		p->s->datagrams++;
		if (ndi_parse_bx((const uint8_t *)e->text, e->len, &tx) < 0) {
			p->s->bad++;
			return;
		}
		ndi_tx_reply(p, &tx, e->t, body);
		return;
	}
	blen = ndi_check_reply(e->text, e->len);
	if (blen >= 0 && ndi_reply_is(e->text, (size_t)blen, "RESET")) {
		p->have_frame = 0;
		p->new_epoch = 1;
		p->tx_pending = 0;
		return;
	}
	if (!p->tx_pending) {
		return;
	}
	p->s->datagrams++;
	if (blen < 0 || ndi_parse_tx(e->text, (size_t)blen, &tx) < 0) {
		p->s->bad++;
		return;
	}
	ndi_tx_reply(p, &tx, e->t, body);
}

/*
 * Reads one line (without its newline) into buf (cap bytes, NUL-terminated):
 * its length, -1 at the end of the file, -E2BIG for a line of cap - 1 bytes
 * or more, -EILSEQ for a NUL byte (not a text file), -EIO for a read error.
 */
static long read_line(FILE *f, char *buf, size_t cap)
{
	size_t n = 0;

	for (;;) {
		int c = getc_unlocked(f);
		if (c == EOF) {
			if (ferror(f)) {
				return -EIO;
			}
			buf[n] = '\0';
			return n > 0 ? (long)n : -1;
		}
		if (c == '\n') {
			buf[n] = '\0';
			return (long)n;
		}
		if (c == '\0') {
			return -EILSEQ;
		}
		if (n + 1 >= cap) {
			return -E2BIG;
		}
		buf[n++] = (char)c;
	}
}

/* One pass over the recording; -EIO with err for a malformed line. */
static int ndi_pass_file(const char *path, int body, struct ndi_pass *p, char *err, size_t errlen)
{
	static char line[TRK_NDI_MAX_LINE];
	FILE *f = fopen(path, "r");
	long len;
	int lineno = 0, r = 0;

	if (f == NULL) {
		snprintf(err, errlen, "%s: %s", path, strerror(errno));
		return -ENOENT;
	}
	p->hz = TRK_DEFAULT_NDI_HZ;
	while ((len = read_line(f, line, sizeof(line))) != -1) {
		struct ndi_rec_entry e;
		lineno++;
		if (len < 0) {
			snprintf(err, errlen, "%s:%d: %s", path, lineno,
			         len == -E2BIG    ? "line longer than a serial recording's "
			                            "lines can be"
			         : len == -EILSEQ ? "NUL byte: not a serial recording"
			                          : "read error");
			r = -EIO;
			break;
		}
		if (!strncmp(line, "# frame_hz ", 11) && atof(line + 11) > 0) {
			p->hz = atof(line + 11);
		}
		int k = ndi_rec_parse(line, &e);
		if (k < 0) {
			snprintf(err, errlen, "%s:%d: not a serial recording line", path, lineno);
			r = -EIO;
			break;
		}
		if (k > 0) {
			ndi_entry(p, &e, body);
		}
	}
	fclose(f);
	return r;
}

/* Runs the passes over an NDI recording. */
static int decode_ndi(const char *path, int body, trk_decode_fn fn, void *ctx,
                      struct trk_decode_summary *ret, char *err, size_t errlen)
{
	static struct ndi_pass p;
	struct trk_decode_summary s;
	int r;

	if (body < 0) {
		memset(&p, 0, sizeof(p));
		memset(&s, 0, sizeof(s));
		p.s = &s;
		if ((r = ndi_pass_file(path, -1, &p, err, errlen)) < 0) {
			return r;
		}
		body = most_tracked(&p.bodies);
	}
	memset(&p, 0, sizeof(p));
	memset(&s, 0, sizeof(s));
	p.s = &s;
	p.fn = fn;
	p.ctx = ctx;
	if ((r = ndi_pass_file(path, body, &p, err, errlen)) < 0) {
		return r;
	}
	s.format = "ndi";
	s.body = body;
	s.n_bodies = p.bodies.n;
	memcpy(s.bodies, p.bodies.id, sizeof(s.bodies));
	*ret = s;
	return 0;
}

/*
 * 1 if the first entry line of f parses as a serial recording entry; 0 if
 * it does not, or no entry comes within the first TRK_NDI_PROBE_LINES lines
 * (a file of NULs, of blank lines, of comments only).
 */
static int looks_like_ndi(FILE *f)
{
	static char line[TRK_NDI_MAX_LINE];

	for (int i = 0; i < TRK_NDI_PROBE_LINES; i++) {
		struct ndi_rec_entry e;
		long len = read_line(f, line, sizeof(line));
		if (len < 0) {
			return 0;
		}
		int k = ndi_rec_parse(line, &e);
		if (k != 0) {
			return k > 0;
		}
	}
	return 0;
}

int trk_decode_each(const char *path, int body, trk_decode_fn fn, void *ctx,
                    struct trk_decode_summary *ret, char *err, size_t errlen)
{
	char perr[256];
	struct stat st;

	/* a recording is read in two passes (the busiest body, then the poses) */
	if (stat(path, &st) != 0) {
		snprintf(err, errlen, "%s: %s", path, strerror(errno));
		return -ENOENT;
	}
	if (!S_ISREG(st.st_mode)) {
		snprintf(err, errlen, "%s: not a regular file (a recording is read twice)", path);
		return -EIO;
	}
	pcapr *probe = pcapr_open(path, perr, sizeof(perr));
	if (probe != NULL) {
		int link = pcapr_link(probe);
		pcapr_close(probe);
		if (!pcapr_link_supported(link)) {
			snprintf(err, errlen, "%s: capture link type %d (%s) is not supported (%s)",
			         path, link, pcapr_link_name(link), PCAPR_LINKS_SUPPORTED);
			return -EPROTONOSUPPORT;
		}
		return decode_pcap(path, body, fn, ctx, ret, err, errlen);
	}
	FILE *f = fopen(path, "r");
	if (f == NULL) {
		snprintf(err, errlen, "%s: %s", path, strerror(errno));
		return -ENOENT;
	}
	int ndi = looks_like_ndi(f);
	fclose(f);
	if (ndi) {
		return decode_ndi(path, body, fn, ctx, ret, err, errlen);
	}
	snprintf(err, errlen, "%s: neither a capture file (%s) nor a serial recording", path, perr);
	return -EIO;
}

int trk_decode(const char *path, int body, FILE *tum, struct trk_decode_summary *ret, char *err,
               size_t errlen)
{
	return trk_decode_each(path, body, tum != NULL ? write_tum : NULL, tum, ret, err, errlen);
}

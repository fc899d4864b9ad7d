/*
 * trk_decode.c: offline decoding of tracker recordings to TUM trajectories
 * (`handeye decode-tracker`), with the same parsing, duplicate rule and
 * midnight unwrapping as the live drivers.
 */
#include <errno.h>
#include <stdio.h>
#include <string.h>

#include <math.h>
#include <stdlib.h>

#include "drivers/ndi.h"
#include "drivers/pcapfile.h"
#include "drivers/trk_private.h"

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

/* Writes one TUM line: ts tx ty tz qx qy qz qw (metres). */
static void write_tum(FILE *tum, double ts, const struct dtrack_body *b)
{
	double q[4];

	trk_quat_from_R(b->R, q);
	fprintf(tum, "%.6f %.6f %.6f %.6f %.9f %.9f %.9f %.9f\n", ts, b->pos_mm[0] / TRK_MM_PER_M,
	        b->pos_mm[1] / TRK_MM_PER_M, b->pos_mm[2] / TRK_MM_PER_M, q[1], q[2], q[3], q[0]);
}

/* State of one decoding pass over DTrack datagrams. */
struct dt_pass {
	struct trk_decode_summary *s;
	struct body_tally bodies;
	struct tmap_unwrap unwrap;
	int have_frame, have_pose;
	uint32_t last_frame;
	double last_ts;
};

/* One datagram of the second pass: counts, filters, writes. */
static void dt_datagram(struct dt_pass *p, const uint8_t *buf, size_t len, int body, FILE *tum)
{
	struct trk_decode_summary *s = p->s;
	struct dtrack_frame f;

	s->datagrams++;
	if (dtrack_parse((const char *)buf, len, &f) < 0) {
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
	double ts = tmap_unwrap(&p->unwrap, f.ts);
	const struct dtrack_body *b = dtrack_find_body(&f, body);
	if (b == NULL || b->quality < 0) {
		s->frames_without_body++;
		return;
	}
	if (p->have_pose && !(ts > p->last_ts)) {
		s->not_increasing++;
		return;
	}
	if (!p->have_pose) {
		s->first_ts = ts;
	}
	p->have_pose = 1;
	p->last_ts = s->last_ts = ts;
	s->poses++;
	if (tum != NULL) {
		write_tum(tum, ts, b);
	}
}

/*
 * One pass over a capture file; body < 0 only tallies bodies. Returns 0, or
 * -ENOENT if it cannot be opened (err filled).
 */
static int dt_pass_file(const char *path, int body, FILE *tum, struct dt_pass *p, char *err,
                        size_t errlen)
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
		dt_datagram(p, u.payload, u.len, body, tum);
	}
	p->s->skipped_packets = pcapr_skipped(r);
	pcapr_close(r);
	return 0;
}

/* Runs the passes over a DTrack capture. */
static int decode_pcap(const char *path, int body, FILE *tum, struct trk_decode_summary *ret,
                       char *err, size_t errlen)
{
	static struct dt_pass p; /* the tally is big-ish; decoding is not reentrant-critical */
	struct trk_decode_summary s;
	int r;

	if (body < 0) {
		memset(&p, 0, sizeof(p));
		memset(&s, 0, sizeof(s));
		p.s = &s;
		tmap_unwrap_init(&p.unwrap);
		if ((r = dt_pass_file(path, -1, NULL, &p, err, errlen)) < 0) {
			return r;
		}
		body = most_tracked(&p.bodies);
	}
	memset(&p, 0, sizeof(p));
	memset(&s, 0, sizeof(s));
	p.s = &s;
	tmap_unwrap_init(&p.unwrap);
	if ((r = dt_pass_file(path, body, tum, &p, err, errlen)) < 0) {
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
	struct body_tally bodies;
	double hz;
	int tx_pending; /* the last command was a TX */
	int have_frame, have_pose, new_epoch;
	uint32_t last_frame;
	double epoch;           /* device seconds added to frame / hz in this epoch */
	double last_ts, last_t; /* last pose: device time and host time */
};

/* Writes one TUM line from an NDI tool. */
static void write_tum_ndi(FILE *tum, double ts, const struct ndi_tool *t)
{
	double n =
	    sqrt(t->q[0] * t->q[0] + t->q[1] * t->q[1] + t->q[2] * t->q[2] + t->q[3] * t->q[3]);
	double sgn = t->q[0] < 0 ? -1.0 : 1.0;

	fprintf(tum, "%.6f %.6f %.6f %.6f %.9f %.9f %.9f %.9f\n", ts, t->t_mm[0] / TRK_MM_PER_M,
	        t->t_mm[1] / TRK_MM_PER_M, t->t_mm[2] / TRK_MM_PER_M, sgn * t->q[1] / n,
	        sgn * t->q[2] / n, sgn * t->q[3] / n, sgn * t->q[0] / n);
}

/* A TX reply (CRC checked) of the recording at host time t. */
static void ndi_tx_reply(struct ndi_pass *p, const struct ndi_tx *tx, double t, int body, FILE *tum)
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
	double ts = p->epoch + frame / p->hz;
	if (tool == NULL) {
		s->frames_without_body++;
		return;
	}
	if (p->have_pose && !(ts > p->last_ts)) {
		s->not_increasing++;
		return;
	}
	if (!p->have_pose) {
		s->first_ts = ts;
	}
	p->have_pose = 1;
	p->last_ts = s->last_ts = ts;
	p->last_t = t;
	s->poses++;
	if (tum != NULL) {
		write_tum_ndi(tum, ts, tool);
	}
}

/* One entry of the recording. */
static void ndi_entry(struct ndi_pass *p, const struct ndi_rec_entry *e, int body, FILE *tum)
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
		ndi_tx_reply(p, &tx, e->t, body, tum);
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
	ndi_tx_reply(p, &tx, e->t, body, tum);
}

/* One pass over the recording; -EIO with err for a malformed line. */
static int ndi_pass_file(const char *path, int body, FILE *tum, struct ndi_pass *p, char *err,
                         size_t errlen)
{
	static char line[4 * NDI_MAX_REPLY + 64];
	FILE *f = fopen(path, "r");
	int lineno = 0, r = 0;

	if (f == NULL) {
		snprintf(err, errlen, "%s: %s", path, strerror(errno));
		return -ENOENT;
	}
	p->hz = TRK_DEFAULT_NDI_HZ;
	while (fgets(line, sizeof(line), f) != NULL) {
		struct ndi_rec_entry e;
		lineno++;
		line[strcspn(line, "\n")] = '\0';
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
			ndi_entry(p, &e, body, tum);
		}
	}
	fclose(f);
	return r;
}

/* Runs the passes over an NDI recording. */
static int decode_ndi(const char *path, int body, FILE *tum, struct trk_decode_summary *ret,
                      char *err, size_t errlen)
{
	static struct ndi_pass p;
	struct trk_decode_summary s;
	int r;

	if (body < 0) {
		memset(&p, 0, sizeof(p));
		memset(&s, 0, sizeof(s));
		p.s = &s;
		if ((r = ndi_pass_file(path, -1, NULL, &p, err, errlen)) < 0) {
			return r;
		}
		body = most_tracked(&p.bodies);
	}
	memset(&p, 0, sizeof(p));
	memset(&s, 0, sizeof(s));
	p.s = &s;
	if ((r = ndi_pass_file(path, body, tum, &p, err, errlen)) < 0) {
		return r;
	}
	s.format = "ndi";
	s.body = body;
	s.n_bodies = p.bodies.n;
	memcpy(s.bodies, p.bodies.id, sizeof(s.bodies));
	*ret = s;
	return 0;
}

/* 1 if the first entry line of path parses as a serial recording entry. */
static int looks_like_ndi(FILE *f)
{
	char line[512];

	while (fgets(line, sizeof(line), f) != NULL) {
		struct ndi_rec_entry e;
		line[strcspn(line, "\n")] = '\0';
		int k = ndi_rec_parse(line, &e);
		if (k != 0) {
			return k > 0;
		}
	}
	return 0;
}

int trk_decode(const char *path, int body, FILE *tum, struct trk_decode_summary *ret, char *err,
               size_t errlen)
{
	char perr[256];
	pcapr *probe = pcapr_open(path, perr, sizeof(perr));

	if (probe != NULL) {
		pcapr_close(probe);
		return decode_pcap(path, body, tum, ret, err, errlen);
	}
	FILE *f = fopen(path, "r");
	if (f == NULL) {
		snprintf(err, errlen, "%s: %s", path, strerror(errno));
		return -ENOENT;
	}
	int ndi = looks_like_ndi(f);
	fclose(f);
	if (ndi) {
		return decode_ndi(path, body, tum, ret, err, errlen);
	}
	snprintf(err, errlen, "%s: neither a capture file (%s) nor a serial recording", path, perr);
	return -EIO;
}

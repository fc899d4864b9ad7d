/*
 * trk_decode.c: offline decoding of tracker recordings to TUM trajectories
 * (`handeye decode-tracker`), with the same parsing, duplicate rule and
 * midnight unwrapping as the live drivers.
 */
#include <errno.h>
#include <stdio.h>
#include <string.h>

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
	fclose(f);
	snprintf(err, errlen, "%s: not a capture file (%s)", path, perr);
	return -EIO;
}

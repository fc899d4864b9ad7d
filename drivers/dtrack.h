/*
 * dtrack.h: ART DTrack ASCII output (DTrack2 manual, Appendix B): a pure
 * parser of one UDP datagram (one frame) and its inverse, the formatter
 * (used by the simulator and the tests).
 *
 * Positions are millimetres as on the wire; R is the body's rotation matrix
 * in row-major order, built from the column-wise b0..b8 of the datagram
 * (R = [[b0 b3 b6], [b1 b4 b7], [b2 b5 b8]]).
 */
#ifndef HE_DTRACK_H
#define HE_DTRACK_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define DTRACK_MAX_BODIES 32  /* 6d/6di bodies kept per frame; more is malformed */
#define DTRACK_MAX_MARKERS 64 /* 3d markers kept per frame; more are counted only */

struct dtrack_body {
	int id;           /* body id, 0-based as on the wire */
	double quality;   /* 0..1; -1 means not tracked */
	double pos_mm[3]; /* position, mm */
	double angles_deg[3]; /* eta theta phi as sent (6d only) */
	double R[9];      /* rotation, row-major */
};

struct dtrack_frame {
	uint32_t frame;   /* fr */
	int has_ts;       /* ts present */
	double ts;        /* seconds since 00:00 UTC, controller clock */
	int has_ts2;      /* ts2 present */
	int64_t ts2_sec;  /* ts2: epoch seconds, */
	int32_t ts2_usec; /*      microseconds, */
	int32_t ts2_latency_usec; /* latency */
	int n_cal;        /* 6dcal: number of calibrated bodies, -1 if absent */
	int n_bodies;     /* 6d bodies listed (tracked ones only, per the manual) */
	struct dtrack_body bodies[DTRACK_MAX_BODIES];
	int n_markers;    /* 3d markers (positions not kept beyond the count) */
	int unknown_lines;/* lines of unknown type, skipped */
};

/*
 * Parses one datagram of len bytes (need not be NUL-terminated). Returns 0,
 * or -EBADMSG if a known line is malformed (the whole frame is then to be
 * dropped, as the DTrackSDK does); never reads outside buf.
 */
int dtrack_parse(const char *buf, size_t len, struct dtrack_frame *ret);

/* Writes f as a datagram (CR LF line ends). Returns its length or -ENOSPC. */
int dtrack_format(const struct dtrack_frame *f, char *buf, size_t len);

#ifdef __cplusplus
}
#endif

#endif

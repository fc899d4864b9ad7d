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

#define DTRACK_MAX_BODIES 32      /* 6d/6di bodies kept per frame; more is malformed */
#define DTRACK_MAX_MARKERS 64     /* 3d markers kept per frame; more are counted only */
#define DTRACK_MAX_DATAGRAM 65507 /* largest UDP payload over IPv4 */
#define DTRACK_MAX_ID 9999        /* largest body/marker id accepted */
#define DTRACK_MAX_ABS_MM 1.0e7   /* |coordinate| beyond 10 km is malformed */
#define DTRACK_DAY_S 86400.0      /* ts wraps here (a leap second may reach 86400.x) */
/*
 * Largest |R^T R - I| element accepted for a tracked body. DTrack prints b0..b8
 * with 6 decimals (rounding error <= 5e-7 each, so <= ~3e-6 on R^T R); 1e-4
 * also admits controllers printing 5 decimals while rejecting anything that
 * is not a rotation.
 */
#define DTRACK_ORTHO_TOL 1.0e-4

struct dtrack_body {
	int id;               /* body id, 0-based as on the wire */
	double quality;       /* 0..1; -1 means not tracked */
	double pos_mm[3];     /* position, mm */
	double angles_deg[3]; /* eta theta phi as sent (6d only): R = Rx(phi) Ry(theta) Rz(eta) */
	double R[9];          /* rotation, row-major */
	int state;            /* 6di: 0 not tracked, 1 inertial, 2 optical, 3 both; 6d: -1 */
	double error_deg;     /* 6di: drift error estimate, degrees; 6d: 0 */
};

struct dtrack_marker {
	int id;           /* marker id, 1-based as on the wire */
	double quality;   /* 0..1 */
	double pos_mm[3]; /* position, mm */
};

struct dtrack_frame {
	int has_fr;               /* fr present */
	uint32_t frame;           /* fr */
	int has_ts;               /* ts present */
	double ts;                /* seconds since 00:00 UTC, controller clock */
	int has_ts2;              /* ts2 present */
	int64_t ts2_sec;          /* ts2: epoch seconds, */
	int32_t ts2_usec;         /*      microseconds, */
	int32_t ts2_latency_usec; /* latency */
	int n_cal;                /* 6dcal: number of calibrated bodies, -1 if absent */
	int n_bodies;             /* 6d bodies listed (tracked ones only, per the manual) */
	struct dtrack_body bodies[DTRACK_MAX_BODIES];
	int n_markers;     /* 3d markers (positions not kept beyond the count) */
	int unknown_lines; /* lines of unknown type, skipped */
	int n_inertial;    /* 6di bodies listed */
	struct dtrack_body inertial[DTRACK_MAX_BODIES];
	struct dtrack_marker markers[DTRACK_MAX_MARKERS]; /* first DTRACK_MAX_MARKERS of 3d */
	int has_6d; /* a 6d line was present (dtrack_format writes "6d 0" anyway) */
};

/*
 * Parses one datagram of len bytes (need not be NUL-terminated). Returns 0,
 * or -EBADMSG if a known line is malformed (the whole frame is then to be
 * dropped, as the DTrackSDK does); never reads outside buf.
 *
 * Known lines: fr, ts, ts2, 6dcal, 6d, 6di, 3d; each at most once. Malformed
 * means: bad syntax, a count that disagrees with its blocks, more than
 * DTRACK_MAX_BODIES bodies, a duplicate body id, a non-finite or out-of-range
 * number, or a tracked body whose matrix is not a rotation (DTRACK_ORTHO_TOL).
 * A datagram longer than DTRACK_MAX_DATAGRAM or without any known line is
 * malformed too. On failure *ret is left untouched.
 */
int dtrack_parse(const char *buf, size_t len, struct dtrack_frame *ret);

/*
 * Writes f as a datagram (CR LF line ends): fr, then ts, ts2, 6dcal when
 * present, "6d n" always, 6di and 3d when non-empty. Returns its length
 * (a NUL follows it when it fits) or -ENOSPC; -EINVAL for counts out of range.
 */
int dtrack_format(const struct dtrack_frame *f, char *buf, size_t len);

/*
 * Fills f as an empty frame: no fr/ts/ts2, n_cal -1, no bodies. For building
 * frames to format.
 */
void dtrack_frame_init(struct dtrack_frame *f);

/*
 * Computes DTrack's 6d angles [eta theta phi] in degrees from a row-major
 * rotation R, so that R = Rx(phi) Ry(theta) Rz(eta) (the manual's convention).
 */
void dtrack_angles_from_R(const double R[9], double ret_deg[3]);

/* Finds the body with the given id in f's 6d list; NULL if it is not listed. */
const struct dtrack_body *dtrack_find_body(const struct dtrack_frame *f, int id);

#ifdef __cplusplus
}
#endif

#endif

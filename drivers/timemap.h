/*
 * timemap.h: a robust running map from a tracker's own clock to
 * CLOCK_MONOTONIC, from pairs (tracker timestamp, receive time).
 *
 * Model: receive = tracker * (1 + drift) + offset + delay, with delay >= 0
 * (transmission, scheduling). Network delay spikes only ever make a sample
 * late, so the map follows the lower envelope of the points, not their mean:
 * samples are reduced to the earliest-arriving one per bucket (bucket_s of
 * tracker time, chrony/linuxptp-style minimum-delay filtering), and the line
 * is the lower convex hull edge that is tightest on average over the kept
 * buckets (the linear-programming skew estimate of Moon, Skelly and Towsley,
 * as used for NTP/PTP traces). Until two buckets exist, drift is taken as 0.
 *
 * A sample far below the envelope (the tracker clock stepped, the device
 * restarted, or the envelope so far was built from delayed samples only)
 * resets the map; so does tracker time going back by more than step_s. A
 * sample slightly behind the latest one (up to step_s) is ignored.
 *
 * Prefix tmap_. Memory is allocated once by tmap_new; adding and mapping
 * allocate nothing. Not thread-safe (one map per stream).
 */
#ifndef HE_TIMEMAP_H
#define HE_TIMEMAP_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define TMAP_DEFAULT_BUCKET_S 1.0 /* tracker seconds per minimum-delay bucket */
#define TMAP_DEFAULT_BUCKETS 64   /* buckets kept: the fit spans about a minute */
#define TMAP_DEFAULT_STEP_S 0.05  /* below the envelope by more than this: clock step */
#define TMAP_MAX_BUCKETS 4096

struct tmap_config {
	double bucket_s; /* > 0; 0 selects TMAP_DEFAULT_BUCKET_S */
	int n_buckets;   /* 2..TMAP_MAX_BUCKETS; 0 selects TMAP_DEFAULT_BUCKETS */
	double step_s;   /* > 0; 0 selects TMAP_DEFAULT_STEP_S */
};

struct tmap_state {
	int valid;           /* at least one sample since the last reset */
	double offset_s;     /* receive - tracker * (1 + drift) at the latest sample's time, s */
	double drift_ppm;    /* tracker clock rate error seen from CLOCK_MONOTONIC */
	double last_delay_s; /* the latest sample's delay above the envelope */
	uint64_t samples;    /* samples added since creation */
	uint64_t resets;     /* resets (clock steps, backwards time) */
	int buckets;         /* buckets in the current fit */
};

struct tmap;

/* Creates a map (cfg NULL or zero fields: defaults). NULL if out of memory or cfg invalid. */
struct tmap *tmap_new(const struct tmap_config *cfg);

/* Frees a map (NULL is fine). */
void tmap_free(struct tmap *m);

/*
 * Adds a pair: tracker time (s, already unwrapped, see tmap_unwrap) and the
 * CLOCK_MONOTONIC receive time (ns). Returns 0, 1 if the sample reset the map
 * first, or -EINVAL for a non-finite tracker time (ignored).
 */
int tmap_add(struct tmap *m, double tracker_s, int64_t mono_ns);

/* Maps a tracker time to CLOCK_MONOTONIC ns. -EAGAIN before the first sample. */
int tmap_map(const struct tmap *m, double tracker_s, int64_t *ret_mono_ns);

/* The current fit. */
void tmap_get(const struct tmap *m, struct tmap_state *ret);

/* Forgets every sample (counted as a reset). */
void tmap_reset(struct tmap *m);

/*
 * Midnight unwrapping of DTrack's ts (seconds since 00:00 UTC, wraps at
 * 86400): a drop of more than half a day is a new day.
 */
struct tmap_unwrap {
	int have;    /* a previous ts was seen */
	double last; /* previous raw ts */
	double add;  /* seconds added so far (whole days) */
};

/* Starts an unwrapper (no previous value). */
void tmap_unwrap_init(struct tmap_unwrap *u);

/* Returns ts_day plus the days that passed, continuous across midnight. */
double tmap_unwrap(struct tmap_unwrap *u, double ts_day);

#ifdef __cplusplus
}
#endif

#endif

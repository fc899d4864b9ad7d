/*
 * turns.h: two background computations taking turns (prefix turns_).
 *
 * The pipelined tracker (bgtrack.h) and the live check (livecheck.h) would
 * slow each other down side by side on this cart's two cores, so they hold
 * one mutex while they compute. The check has priority: it measures a pair
 * every 0.5 s at most and is late if it waits, while the tracker works
 * through a backlog whenever it may. A plain mutex would let the tracker,
 * which re-locks at once for its next frame, starve the check; so the
 * tracker waits while a check is waiting (turns_take), and the check
 * announces itself (turns_take_first) and so waits one frame at most.
 */
#ifndef HE_DAEMON_TURNS_H
#define HE_DAEMON_TURNS_H

#include <pthread.h>
#include <stdatomic.h>
#include <time.h>

struct turns {
	pthread_mutex_t m;
	atomic_int waiting; /* priority takers waiting for m */
};

static inline void turns_init(struct turns *t)
{
	pthread_mutex_init(&t->m, NULL);
	atomic_init(&t->waiting, 0);
}

static inline void turns_destroy(struct turns *t)
{
	pthread_mutex_destroy(&t->m);
}

/* The tracker's turn: after any priority taker that is waiting. */
static inline void turns_take(struct turns *t)
{
	const struct timespec ms = {0, 1000000};
	while (atomic_load(&t->waiting) > 0) {
		nanosleep(&ms, NULL);
	}
	pthread_mutex_lock(&t->m);
}

/* The check's turn: before the tracker's next one. */
static inline void turns_take_first(struct turns *t)
{
	atomic_fetch_add(&t->waiting, 1);
	pthread_mutex_lock(&t->m);
	atomic_fetch_sub(&t->waiting, 1);
}

static inline void turns_give(struct turns *t)
{
	pthread_mutex_unlock(&t->m);
}

#endif

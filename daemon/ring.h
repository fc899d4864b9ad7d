/*
 * ring.h: preallocated single-producer rings of fixed-size records.
 *
 * The capture path (main thread) appends; each of RING_READERS readers may
 * pin the oldest index it still needs (reader 0: the worker thread feeding a
 * window's frames to SfM; reader 1: the pipelined tracker, bgtrack.h), and
 * the producer then refuses to overwrite it: ring_reserve() returns NULL and the record is
 * counted as dropped, so capture never waits. Indices count records since
 * the ring was made (uint64_t, never wrap in practice); record i lives in
 * slot i % capacity while head - capacity <= i < head.
 *
 * Thread safety: one producer thread calls ring_reserve/ring_commit; any
 * thread may read head, pin and records it knows to be pinned or to be
 * accessed only by the producer.
 */
#ifndef HE_DAEMON_RING_H
#define HE_DAEMON_RING_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

struct ring;

#define RING_NO_PIN UINT64_MAX
#define RING_READERS 2

/* Makes a ring of capacity records of elem_size bytes, all allocated now (NULL: ENOMEM/EINVAL). */
struct ring *ring_new(size_t elem_size, size_t capacity);

/* Frees a ring (NULL is fine). */
void ring_free(struct ring *r);

/* Capacity in records. */
size_t ring_capacity(const struct ring *r);

/* Index one past the newest record (records appended so far). */
uint64_t ring_head(const struct ring *r);

/* Index of the oldest record still held (head - capacity, or 0). */
uint64_t ring_tail(const struct ring *r);

/*
 * Producer: the slot for record ring_head(), or NULL if writing it would
 * overwrite a pinned record (counted in ring_dropped()). The record becomes
 * visible only at ring_commit().
 */
void *ring_reserve(struct ring *r);

/* Producer: publishes the record returned by the last ring_reserve(). */
void ring_commit(struct ring *r);

/* Record i (tail <= i < head), or NULL outside that range. */
void *ring_get(const struct ring *r, uint64_t i);

/*
 * Pins index i (the producer will not overwrite records >= i); i at or
 * below head - capacity is -ERANGE (overwritten or being overwritten). The
 * producer itself pins before handing a range to a reader. ring_pin(r, RING_NO_PIN) unpins.
 * Only raise a pin while pinned (the reader moves forward).
 */
int ring_pin(struct ring *r, uint64_t i);

/* The same for reader 0 <= reader < RING_READERS (ring_pin is reader 0); -EINVAL for another. */
int ring_pin_reader(struct ring *r, int reader, uint64_t i);

/* Reader 0's pin, RING_NO_PIN if none. */
uint64_t ring_pinned(const struct ring *r);

/* Records refused by ring_reserve() because of a pin. */
uint64_t ring_dropped(const struct ring *r);

/*
 * The first index i in [lo, hi) whose record's int64 key at byte offset
 * key_off is >= key (records sorted by that key), or hi. Producer thread or
 * pinned range only.
 */
uint64_t ring_lower_bound(const struct ring *r, uint64_t lo, uint64_t hi, size_t key_off,
                          int64_t key);

#ifdef __cplusplus
}
#endif

#endif

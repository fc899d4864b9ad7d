/*
 * ring.c: preallocated single-producer rings with reader pins (ring.h).
 */
#include <errno.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>

#include "daemon/ring.h"

struct ring {
	size_t elem_size;
	size_t capacity;
	_Atomic uint64_t head; /* release-stored by the producer at commit */
	/* per reader: RING_NO_PIN or the oldest index it needs */
	_Atomic uint64_t pin[RING_READERS];
	_Atomic uint64_t dropped;
	unsigned char *data; /* capacity * elem_size bytes */
};

/* Record alignment: that of max_align_t, which malloc's block has too. */
#define RING_ALIGN _Alignof(max_align_t)

struct ring *ring_new(size_t elem_size, size_t capacity)
{
	struct ring *r = NULL;

	if (elem_size == 0 || elem_size > SIZE_MAX - RING_ALIGN) {
		return NULL;
	}
	/* Every record starts aligned for any type, whatever its size. */
	elem_size = (elem_size + RING_ALIGN - 1) / RING_ALIGN * RING_ALIGN;
	if (capacity == 0 || capacity > SIZE_MAX / elem_size) {
		return NULL;
	}
	r = calloc(1, sizeof(*r));
	if (!r) {
		goto fail;
	}
	r->elem_size = elem_size;
	r->capacity = capacity;
	atomic_init(&r->head, 0);
	for (int k = 0; k < RING_READERS; k++) {
		atomic_init(&r->pin[k], RING_NO_PIN);
	}
	atomic_init(&r->dropped, 0);
	/* Zeroed, all allocated now. Not resident yet: GCC turns malloc +
	 * memset into calloc, whose fresh pages fault in at their first write,
	 * i.e. during the first pass over the ring (and only as far as records
	 * reach: a JPEG slot touches its payload's pages). After that pass
	 * capture neither faults nor allocates. */
	r->data = calloc(capacity, elem_size);
	if (!r->data) {
		goto fail;
	}
	return r;
fail:
	ring_free(r);
	return NULL;
}

void ring_free(struct ring *r)
{
	if (!r) {
		return;
	}
	free(r->data);
	free(r);
}

size_t ring_capacity(const struct ring *r)
{
	return r->capacity;
}

uint64_t ring_head(const struct ring *r)
{
	return atomic_load_explicit(&r->head, memory_order_acquire);
}

uint64_t ring_tail(const struct ring *r)
{
	uint64_t h = ring_head(r);
	return h > r->capacity ? h - r->capacity : 0;
}

void *ring_reserve(struct ring *r)
{
	uint64_t h = atomic_load_explicit(&r->head, memory_order_relaxed);
	for (int k = 0; k < RING_READERS; k++) {
		uint64_t pin = atomic_load_explicit(&r->pin[k], memory_order_acquire);
		if (pin != RING_NO_PIN && h >= pin + r->capacity) {
			atomic_fetch_add_explicit(&r->dropped, 1, memory_order_relaxed);
			return NULL;
		}
	}
	return r->data + (size_t)(h % r->capacity) * r->elem_size;
}

void ring_commit(struct ring *r)
{
	uint64_t h = atomic_load_explicit(&r->head, memory_order_relaxed);
	atomic_store_explicit(&r->head, h + 1, memory_order_release);
}

void *ring_get(const struct ring *r, uint64_t i)
{
	uint64_t h = ring_head(r);
	uint64_t tail = h > r->capacity ? h - r->capacity : 0;

	if (i < tail || i >= h) {
		return NULL;
	}
	return r->data + (size_t)(i % r->capacity) * r->elem_size;
}

int ring_pin(struct ring *r, uint64_t i)
{
	return ring_pin_reader(r, 0, i);
}

int ring_pin_reader(struct ring *r, int reader, uint64_t i)
{
	if (reader < 0 || reader >= RING_READERS) {
		return -EINVAL;
	}
	_Atomic uint64_t *pin = &r->pin[reader];
	if (i == RING_NO_PIN) {
		atomic_store_explicit(pin, RING_NO_PIN, memory_order_release);
		return 0;
	}
	/* The producer may be writing record head (slot head % capacity)
	 * right now: pin first, then verify that i is above that slot's
	 * previous record, and undo if it was too late. */
	uint64_t old = atomic_exchange_explicit(pin, i, memory_order_acq_rel);
	if (i + r->capacity <= ring_head(r) && (old == RING_NO_PIN || old > i)) {
		atomic_store_explicit(pin, old, memory_order_release);
		return -ERANGE;
	}
	return 0;
}

uint64_t ring_pinned(const struct ring *r)
{
	return atomic_load_explicit(&r->pin[0], memory_order_acquire);
}

uint64_t ring_dropped(const struct ring *r)
{
	return atomic_load_explicit(&r->dropped, memory_order_relaxed);
}

uint64_t ring_lower_bound(const struct ring *r, uint64_t lo, uint64_t hi, size_t key_off,
                          int64_t key)
{
	while (lo < hi) {
		uint64_t mid = lo + (hi - lo) / 2;
		const unsigned char *rec = ring_get(r, mid);
		int64_t k;
		if (!rec) {
			return hi;
		}
		memcpy(&k, rec + key_off, sizeof(k));
		if (k < key) {
			lo = mid + 1;
		} else {
			hi = mid;
		}
	}
	return lo;
}

/*
 * bgtrack.c: pipelined feature tracking (bgtrack.h).
 */
#include <errno.h>
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/eventfd.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

#include "daemon/bgtrack.h"
#include "daemon/pair.h"
#include "daemon/work.h"
#include "drivers/imgconv.h"

#define NS_TO_S 1e-9
#define BGT_POLL_MS 250        /* the thread's wake-up without a kick (stop, missed kicks) */
#define BGT_FORGET_EVERY_S 1.0 /* he_sfm_forget_before at most this often */
#define BGT_UNDEC 16           /* the undecoded frames remembered with their reason */
#define BGT_MAX_LAG_FRAC 0.5   /* further behind than this share of the ring: skip ahead */
#define BGT_EXTRA_FRAMES 16    /* max_frames of the thread's he_sfm: the ring's capacity + this */

enum bgt_slot {
	BGT_NONE = 0,
	BGT_TRACKED,
	BGT_STILL,
	BGT_LOST,
	BGT_UNDECODED,
	BGT_REFUSED,
};

struct bgt_undec {
	uint64_t idx;
	uint32_t seq;
	char why[120];
};

struct bgt {
	struct ring *frames;
	size_t cap;
	struct turns *turns; /* taken while decoding and tracking a frame (or NULL) */
	pthread_t thread;
	int started;
	atomic_int stop;
	int efd;

	/* the options from the main thread, under cfg_lock (held for copies only) */
	pthread_mutex_t cfg_lock;
	struct bgt_config cfg_in;
	uint64_t cfg_gen;
	int cfg_set;

	/* everything below is under lock (the thread, or bgt_window) */
	pthread_mutex_t lock;
	struct bgt_config cfg;
	uint64_t cfg_used; /* cfg_gen of cfg; 0: none yet */
	he_sfm *sfm;
	int64_t base_ns; /* time base of sfm's frames */
	uint64_t next;   /* next ring index to look at */
	uint64_t epoch;  /* first ring index sfm accounts for */
	int have_last;   /* last_p/q: the marker at the last frame tracked */
	double last_p[3], last_q[4];
	double forgot_t;    /* when he_sfm_forget_before last ran (sfm time) */
	uint64_t *slot_idx; /* per ring slot: the index it describes ... */
	uint8_t *slot_st;   /* ... what became of it (enum bgt_slot) ... */
	float *slot_dec_ms; /* ... its decoding and tracking times */
	float *slot_trk_ms;
	struct bgt_undec undec[BGT_UNDEC];
	size_t n_undec;
	struct imgconv_jpeg *jpeg;
	uint8_t *gray;
	size_t gray_cap;
	uint64_t catching_from; /* bgt_window: indices >= this are its own catch-up */

	_Atomic uint64_t tot_tracked, tot_still, tot_lost, tot_undecoded, tot_resets;
};

static double bgt_now_ms(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

static int bgt_same_camera(const he_camera *a, int have_a, const he_camera *b, int have_b)
{
	if (have_a != have_b) {
		return 0;
	}
	if (!have_a) {
		return 1;
	}
	int same = a->width == b->width && a->height == b->height && a->fx == b->fx &&
	           a->fy == b->fy && a->cx == b->cx && a->cy == b->cy && a->n_dist == b->n_dist;
	for (int k = 0; k < 8 && same; k++) {
		same = a->dist[k] == b->dist[k];
	}
	return same;
}

/* The options that change what is tracked (max_frames is the thread's own). */
static int bgt_same_sfm(const he_sfm_options *a, const he_sfm_options *b)
{
	return a->max_features == b->max_features && a->seed == b->seed &&
	       a->threads == b->threads && a->pp_tolerance_px == b->pp_tolerance_px;
}

static void bgt_mark(struct bgt *b, uint64_t i, enum bgt_slot st, double dec_ms, double trk_ms)
{
	size_t k = (size_t)(i % b->cap);
	b->slot_idx[k] = i;
	b->slot_st[k] = (uint8_t)st;
	b->slot_dec_ms[k] = (float)dec_ms;
	b->slot_trk_ms[k] = (float)trk_ms;
}

/* Drops the tracking state: the next frame starts afresh. */
static void bgt_reset(struct bgt *b, uint64_t from)
{
	if (b->sfm) {
		atomic_fetch_add(&b->tot_resets, 1);
	}
	he_sfm_free(b->sfm);
	b->sfm = NULL;
	b->epoch = from;
	b->have_last = 0;
	b->forgot_t = -INFINITY;
}

/* Takes the main thread's options if they changed (a change resets). */
static void bgt_refresh(struct bgt *b, uint64_t i)
{
	pthread_mutex_lock(&b->cfg_lock);
	if (b->cfg_set && b->cfg_gen != b->cfg_used) {
		b->cfg = b->cfg_in;
		b->cfg_used = b->cfg_gen;
		bgt_reset(b, i);
	}
	pthread_mutex_unlock(&b->cfg_lock);
}

/* 1 if the marker is within the still limits of where it was at the last frame tracked. */
static int bgt_still(const struct bgt *b, const struct pair_frame *f)
{
	if (!f->trk_known || !b->have_last || !(b->cfg.still_deg > 0 || b->cfg.still_mm > 0)) {
		return 0;
	}
	const double *a = b->last_q, *q = f->trk_q;
	double dot = fabs(a[0] * q[0] + a[1] * q[1] + a[2] * q[2] + a[3] * q[3]);
	double ang = 2.0 * acos(dot < 1.0 ? dot : 1.0) * 180.0 / M_PI;
	double d2 = 0;
	for (int k = 0; k < 3; k++) {
		d2 += (f->trk_p[k] - b->last_p[k]) * (f->trk_p[k] - b->last_p[k]);
	}
	return ang < b->cfg.still_deg && sqrt(d2) * 1e3 < b->cfg.still_mm;
}

static void bgt_undecoded(struct bgt *b, uint64_t i, const struct pair_frame *f, const char *why)
{
	struct bgt_undec *u = &b->undec[b->n_undec++ % BGT_UNDEC];
	u->idx = i;
	u->seq = f->sequence;
	snprintf(u->why, sizeof(u->why), "%s", why);
	atomic_fetch_add(&b->tot_undecoded, 1);
}

/* The gray pixels of f (its payload, or the JPEG decoded), NULL if it does not decode. */
static const uint8_t *bgt_pixels(struct bgt *b, uint64_t i, const struct pair_frame *f,
                                 double *ret_ms)
{
	const char *why = "";
	const uint8_t *px = pair_frame_gray(f, b->jpeg, b->gray, b->gray_cap, &why, ret_ms);
	if (!px) {
		bgt_undecoded(b, i, f, why);
	}
	return px;
}

/* Opens the tracking state at frame f (index i). 0 or -ENOMEM. */
static int bgt_open(struct bgt *b, uint64_t i, const struct pair_frame *f)
{
	he_sfm_options o = b->cfg.sfm;
	o.max_frames = (int)b->cap + BGT_EXTRA_FRAMES;
	b->sfm = he_sfm_new(&o, b->cfg.have_camera ? &b->cfg.camera : NULL);
	if (!b->sfm) {
		return -ENOMEM;
	}
	b->base_ns = f->mono_ns;
	b->epoch = i;
	b->have_last = 0;
	b->forgot_t = -INFINITY;
	return 0;
}

static void bgt_track(struct bgt *b, uint64_t i, const struct pair_frame *f);

/* Looks at ring frame i: tracks it, or marks why not. Under lock. */
static void bgt_process(struct bgt *b, uint64_t i)
{
	bgt_refresh(b, i);
	if (!b->cfg_used) {
		b->epoch = i + 1; /* not configured yet: nothing is accounted for */
		return;
	}
	const struct pair_frame *f = ring_get(b->frames, i);
	if (!f || ring_pin_reader(b->frames, BGT_READER, i) < 0) {
		bgt_mark(b, i, BGT_LOST, 0, 0);
		atomic_fetch_add(&b->tot_lost, 1);
		return;
	}
	if (!b->sfm && bgt_open(b, i, f) < 0) {
		b->epoch = i + 1;
		goto out;
	}
	if (bgt_still(b, f)) {
		bgt_mark(b, i, BGT_STILL, 0, 0);
		atomic_fetch_add(&b->tot_still, 1);
		goto out;
	}
	if (b->turns) {
		turns_take(b->turns);
	}
	bgt_track(b, i, f);
	if (b->turns) {
		turns_give(b->turns);
	}
out:
	ring_pin_reader(b->frames, BGT_READER, RING_NO_PIN);
}

/* Decodes and tracks frame f (index i), marks what became of it. */
static void bgt_track(struct bgt *b, uint64_t i, const struct pair_frame *f)
{
	double dec_ms;
	const uint8_t *px = bgt_pixels(b, i, f, &dec_ms);
	if (!px) {
		bgt_mark(b, i, BGT_UNDECODED, dec_ms, 0);
		return;
	}
	he_image img = {
	    .t = (double)(f->mono_ns - b->base_ns) * NS_TO_S,
	    .width = f->width,
	    .height = f->height,
	    .stride = f->width,
	    .data = px,
	};
	double t0 = bgt_now_ms();
	int rc = he_sfm_add_frame(b->sfm, &img);
	if (rc < 0) {
		/* another frame size, or max_frames: start afresh with this frame */
		bgt_reset(b, i);
		if (bgt_open(b, i, f) == 0) {
			img.t = 0;
			rc = he_sfm_add_frame(b->sfm, &img);
		}
	}
	double trk_ms = bgt_now_ms() - t0;
	if (rc < 0) {
		bgt_mark(b, i, BGT_REFUSED, dec_ms, trk_ms);
		return;
	}
	bgt_mark(b, i, BGT_TRACKED, dec_ms, trk_ms);
	atomic_fetch_add(&b->tot_tracked, 1);
	b->have_last = f->trk_known;
	memcpy(b->last_p, f->trk_p, sizeof(b->last_p));
	memcpy(b->last_q, f->trk_q, sizeof(b->last_q));
	if (img.t - b->forgot_t >= BGT_FORGET_EVERY_S) {
		he_sfm_forget_before(b->sfm, img.t - b->cfg.keep_s);
		b->forgot_t = img.t;
	}
}

/* Moves b->next past what the ring no longer holds (or holds too close to its end). */
static void bgt_skip_lost(struct bgt *b, uint64_t head)
{
	uint64_t lag_max = (uint64_t)((double)b->cap * BGT_MAX_LAG_FRAC);
	if (head - b->next <= lag_max) {
		return;
	}
	uint64_t to = head - lag_max / 2;
	for (uint64_t i = b->next; i < to; i++) {
		bgt_mark(b, i, BGT_LOST, 0, 0);
	}
	atomic_fetch_add(&b->tot_lost, to - b->next);
	b->next = to;
	b->have_last = 0; /* the next frame tracked is compared with nothing */
}

static void *bgt_main(void *arg)
{
	struct bgt *b = arg;
	setpriority(PRIO_PROCESS, (id_t)syscall(SYS_gettid), WORK_NICE);
	pthread_setname_np(pthread_self(), "hed-track");
	struct pollfd pfd = {.fd = b->efd, .events = POLLIN};
	while (!atomic_load(&b->stop)) {
		if (poll(&pfd, 1, BGT_POLL_MS) > 0) {
			uint64_t v;
			if (read(b->efd, &v, sizeof(v)) < 0) {
				/* EAGAIN: another reader took it */
			}
		}
		while (!atomic_load(&b->stop)) {
			pthread_mutex_lock(&b->lock);
			uint64_t head = ring_head(b->frames);
			if (b->next >= head) {
				pthread_mutex_unlock(&b->lock);
				break;
			}
			bgt_skip_lost(b, head);
			bgt_process(b, b->next++);
			pthread_mutex_unlock(&b->lock);
		}
	}
	return NULL;
}

struct bgt *bgt_new(struct ring *frames, size_t max_pixels, struct turns *turns)
{
	struct bgt *b = calloc(1, sizeof(*b));
	if (!b) {
		return NULL;
	}
	b->efd = -1;
	b->frames = frames;
	b->turns = turns;
	b->cap = ring_capacity(frames);
	pthread_mutex_init(&b->lock, NULL);
	pthread_mutex_init(&b->cfg_lock, NULL);
	b->next = ring_head(frames);
	b->epoch = UINT64_MAX;
	b->slot_idx = calloc(b->cap, sizeof(*b->slot_idx));
	b->slot_st = calloc(b->cap, sizeof(*b->slot_st));
	b->slot_dec_ms = calloc(b->cap, sizeof(*b->slot_dec_ms));
	b->slot_trk_ms = calloc(b->cap, sizeof(*b->slot_trk_ms));
	b->gray = malloc(max_pixels ? max_pixels : 1);
	b->gray_cap = max_pixels;
	b->efd = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
	if (!b->slot_idx || !b->slot_st || !b->slot_dec_ms || !b->slot_trk_ms || !b->gray ||
	    b->efd < 0 || imgconv_jpeg_new(&b->jpeg) < 0) {
		goto fail;
	}
	memset(b->gray, 0, max_pixels ? max_pixels : 1); /* resident now */
	for (size_t k = 0; k < b->cap; k++) {
		b->slot_idx[k] = UINT64_MAX;
	}
	if (pthread_create(&b->thread, NULL, bgt_main, b) != 0) {
		goto fail;
	}
	b->started = 1;
	return b;
fail:
	bgt_free(b);
	return NULL;
}

void bgt_free(struct bgt *b)
{
	if (!b) {
		return;
	}
	if (b->started) {
		atomic_store(&b->stop, 1);
		bgt_kick(b);
		pthread_join(b->thread, NULL);
	}
	if (b->efd >= 0) {
		close(b->efd);
	}
	he_sfm_free(b->sfm);
	imgconv_jpeg_free(b->jpeg);
	pthread_mutex_destroy(&b->lock);
	pthread_mutex_destroy(&b->cfg_lock);
	free(b->slot_idx);
	free(b->slot_st);
	free(b->slot_dec_ms);
	free(b->slot_trk_ms);
	free(b->gray);
	free(b);
}

void bgt_configure(struct bgt *b, const struct bgt_config *c)
{
	pthread_mutex_lock(&b->cfg_lock);
	const struct bgt_config *o = &b->cfg_in;
	int same = b->cfg_set && bgt_same_sfm(&o->sfm, &c->sfm) &&
	           bgt_same_camera(&o->camera, o->have_camera, &c->camera, c->have_camera) &&
	           o->keep_s == c->keep_s && o->still_deg == c->still_deg &&
	           o->still_mm == c->still_mm;
	if (!same) {
		b->cfg_in = *c;
		b->cfg_gen++;
		b->cfg_set = 1;
	}
	pthread_mutex_unlock(&b->cfg_lock);
}

void bgt_kick(struct bgt *b)
{
	uint64_t one = 1;
	if (write(b->efd, &one, sizeof(one)) < 0) {
		/* only on counter overflow: the thread is awake anyway */
	}
}

/* Fills st from the slots of [first, end). Under lock. */
static void bgt_window_stats(const struct bgt *b, uint64_t first, uint64_t end,
                             struct bgt_stats *st)
{
	for (uint64_t i = first; i < end; i++) {
		size_t k = (size_t)(i % b->cap);
		if (b->slot_idx[k] != i) {
			continue;
		}
		const struct pair_frame *f = ring_get(b->frames, i);
		int jpeg = f && f->format == PAIR_JPEG;
		switch (b->slot_st[k]) {
		case BGT_TRACKED:
			st->frames_tracked++;
			st->frames_caught_up += i >= b->catching_from;
			st->frames_decoded += jpeg;
			break;
		case BGT_STILL:
			st->frames_still++;
			break;
		case BGT_LOST:
			st->frames_lost++;
			break;
		case BGT_UNDECODED:
			st->frames_undecoded++;
			break;
		case BGT_REFUSED:
			st->frames_decoded += jpeg;
			break;
		default:
			break;
		}
		st->decode_ms += b->slot_dec_ms[k];
		st->track_ms += b->slot_trk_ms[k];
		if (i >= b->catching_from) {
			st->caught_up_ms += b->slot_dec_ms[k] + b->slot_trk_ms[k];
		}
	}
	uint64_t best = UINT64_MAX;
	size_t n = b->n_undec < BGT_UNDEC ? b->n_undec : BGT_UNDEC;
	for (size_t k = 0; k < n; k++) {
		const struct bgt_undec *u = &b->undec[k];
		if (u->idx >= first && u->idx < end && u->idx < best) {
			best = u->idx;
			st->undecoded_seq = u->seq;
			snprintf(st->undecoded_why, sizeof(st->undecoded_why), "%s", u->why);
		}
	}
}

he_sfm *bgt_window(struct bgt *b, uint64_t first, uint64_t end, int64_t base_ns,
                   const he_sfm_options *o, const he_camera *cam, const atomic_int *cancel,
                   struct bgt_stats *st)
{
	he_sfm *w = NULL;
	memset(st, 0, sizeof(*st));
	if (first >= end) {
		return NULL;
	}
	pthread_mutex_lock(&b->lock);
	bgt_skip_lost(b, ring_head(b->frames));
	if (b->next < first) {
		/* behind the window's start: what lies before it is not needed now */
		for (uint64_t i = b->next; i < first; i++) {
			bgt_mark(b, i, BGT_LOST, 0, 0);
		}
		atomic_fetch_add(&b->tot_lost, first - b->next);
		bgt_reset(b, first);
		b->next = first;
	}
	b->catching_from = b->next;
	while (b->next < end && !atomic_load(&b->stop) && !(cancel && atomic_load(cancel))) {
		bgt_process(b, b->next++);
	}
	bgt_window_stats(b, first, end, st);
	b->catching_from = UINT64_MAX;
	const struct pair_frame *f0 = ring_get(b->frames, first);
	const struct pair_frame *f1 = ring_get(b->frames, end - 1);
	int covers = b->sfm && b->epoch <= first && b->next >= end && f0 && f1 &&
	             bgt_same_sfm(&b->cfg.sfm, o) &&
	             bgt_same_camera(&b->cfg.camera, b->cfg.have_camera, cam ? cam : &b->cfg.camera,
	                             cam != NULL);
	if (covers) {
		double t0 = (double)(f0->mono_ns - b->base_ns) * NS_TO_S;
		double t1 = (double)(f1->mono_ns - b->base_ns) * NS_TO_S;
		double shift = (double)(base_ns - b->base_ns) * NS_TO_S;
		w = he_sfm_window(b->sfm, t0, t1, shift, NULL);
	}
	pthread_mutex_unlock(&b->lock);
	return w;
}

void bgt_totals(struct bgt *b, struct bgt_totals *ret)
{
	ret->tracked = atomic_load(&b->tot_tracked);
	ret->still = atomic_load(&b->tot_still);
	ret->lost = atomic_load(&b->tot_lost);
	ret->undecoded = atomic_load(&b->tot_undecoded);
	ret->resets = atomic_load(&b->tot_resets);
}

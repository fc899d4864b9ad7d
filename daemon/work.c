/*
 * work.c: the solver worker thread (work.h).
 */
#include <errno.h>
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

#include "daemon/pair.h"
#include "daemon/work.h"

#define NS_TO_S 1e-9

struct work {
	pthread_t thread;
	int thread_started;
	pthread_mutex_t lock;
	pthread_cond_t cond;
	int efd;
	int pending; /* a job is submitted, the thread has not taken it */
	int busy;    /* submitted and not collected */
	int done;    /* the thread finished it */
	atomic_int stop;
	struct work_job job;
	size_t n_hand;
	he_pose *hand;
	size_t hand_cap;
	he_pose *eye;
	size_t eye_cap;
	struct work_out out;
};

static double work_now_ms(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

/* A failed result with a reason. */
static void work_fail(struct work_out *o, const char *why)
{
	o->result.status = HE_STATUS_FAILED;
	snprintf(o->result.reason, sizeof(o->result.reason), "%s", why);
}

/* Feeds the job's frames to s, releasing each from the pin. 0 or -ECANCELED. */
static int work_feed(struct work *w, he_sfm *s)
{
	struct work_job *j = &w->job;
	for (uint64_t i = j->first; i < j->end; i++) {
		if (atomic_load(&w->stop)) {
			return -ECANCELED;
		}
		const struct pair_frame *f = ring_get(j->frames, i);
		if (!f) {
			w->out.frames_refused++;
			continue;
		}
		he_image img = {
		    .t = (double)(f->mono_ns - j->base_ns) * NS_TO_S,
		    .width = f->width,
		    .height = f->height,
		    .stride = f->width,
		    .data = pair_frame_pixels(f),
		};
		if (he_sfm_add_frame(s, &img) == 0) {
			w->out.frames_fed++;
		} else {
			w->out.frames_refused++;
		}
		ring_pin(j->frames, i + 1); /* he_sfm copied what it keeps */
	}
	return 0;
}

/* Runs one job: SfM over the frames, then the extended hand-eye solve. */
static void work_run(struct work *w)
{
	struct work_job *j = &w->job;
	struct work_out *o = &w->out;
	double t0 = work_now_ms();
	he_sfm *sfm = NULL;
	he_solver *solver = NULL;
	size_t n_eye = 0;
	char why[sizeof(o->result.reason)];

	memset(o, 0, sizeof(*o));
	sfm = he_sfm_new(&j->sfm, j->have_camera ? &j->camera : NULL);
	if (!sfm) {
		work_fail(o, "out of memory for structure-from-motion");
		goto out;
	}
	if (work_feed(w, sfm) < 0) {
		work_fail(o, "cancelled: handeyed is stopping");
		goto out;
	}
	ring_pin(j->frames, RING_NO_PIN);
	int rc = he_sfm_run(sfm, w->eye, w->eye_cap, &n_eye, &o->sfm);
	if (rc < 0) {
		snprintf(
		    why, sizeof(why),
		    "structure-from-motion failed (%.160s): aim at textured tissue, move slowly",
		    o->sfm.message[0] ? o->sfm.message : he_sfm_errmsg(sfm));
		work_fail(o, why);
		goto out;
	}
	solver = he_solver_new(&j->solve);
	if (!solver) {
		work_fail(o, "bad solver options");
		goto out;
	}
	rc = he_solve(solver, w->hand, w->n_hand, w->eye, n_eye, &o->result);
	if (rc < 0) {
		snprintf(why, sizeof(why), "hand-eye solve refused its input: %.200s",
		         he_solver_errmsg(solver));
		work_fail(o, why);
		goto out;
	}
	/* the tracker-aided bundle adjustment; on any failure the solve's result stands */
	if (j->refine &&
	    he_sfm_refine(sfm, w->hand, w->n_hand, j->solve.max_gap_s, &o->result) < 0) {
		snprintf(o->result.refine_note, sizeof(o->result.refine_note), "%.120s",
		         he_sfm_errmsg(sfm));
	}
out:
	ring_pin(j->frames, RING_NO_PIN);
	he_solver_free(solver);
	he_sfm_free(sfm);
	o->elapsed_ms = work_now_ms() - t0;
}

static void *work_main(void *arg)
{
	struct work *w = arg;
	/* nice is per thread on Linux; threads made from here inherit it */
	setpriority(PRIO_PROCESS, (id_t)syscall(SYS_gettid), WORK_NICE);
	pthread_mutex_lock(&w->lock);
	for (;;) {
		while (!w->pending && !atomic_load(&w->stop)) {
			pthread_cond_wait(&w->cond, &w->lock);
		}
		if (atomic_load(&w->stop)) {
			break;
		}
		w->pending = 0;
		pthread_mutex_unlock(&w->lock);
		work_run(w);
		pthread_mutex_lock(&w->lock);
		w->done = 1;
		uint64_t one = 1;
		if (write(w->efd, &one, sizeof(one)) < 0) {
			/* an eventfd write fails only on counter overflow: impossible here */
		}
	}
	pthread_mutex_unlock(&w->lock);
	return NULL;
}

struct work *work_new(size_t hand_cap, size_t eye_cap)
{
	struct work *w = calloc(1, sizeof(*w));
	if (!w) {
		return NULL;
	}
	w->efd = -1;
	pthread_mutex_init(&w->lock, NULL);
	pthread_cond_init(&w->cond, NULL);
	w->hand = calloc(hand_cap ? hand_cap : 1, sizeof(*w->hand));
	w->eye = calloc(eye_cap ? eye_cap : 1, sizeof(*w->eye));
	w->efd = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
	if (!w->hand || !w->eye || w->efd < 0) {
		goto fail;
	}
	w->hand_cap = hand_cap;
	w->eye_cap = eye_cap;
	if (pthread_create(&w->thread, NULL, work_main, w) != 0) {
		goto fail;
	}
	w->thread_started = 1;
	return w;
fail:
	work_free(w);
	return NULL;
}

void work_free(struct work *w)
{
	if (!w) {
		return;
	}
	if (w->thread_started) {
		pthread_mutex_lock(&w->lock);
		atomic_store(&w->stop, 1);
		pthread_cond_signal(&w->cond);
		pthread_mutex_unlock(&w->lock);
		pthread_join(w->thread, NULL);
	}
	if (w->efd >= 0) {
		close(w->efd);
	}
	pthread_cond_destroy(&w->cond);
	pthread_mutex_destroy(&w->lock);
	free(w->hand);
	free(w->eye);
	free(w);
}

he_pose *work_hand_buffer(struct work *w, size_t *ret_cap)
{
	*ret_cap = w->hand_cap;
	return w->hand;
}

int work_submit(struct work *w, const struct work_job *job, size_t n_hand)
{
	if (n_hand > w->hand_cap) {
		return -EINVAL;
	}
	pthread_mutex_lock(&w->lock);
	if (w->busy) {
		pthread_mutex_unlock(&w->lock);
		return -EBUSY;
	}
	w->job = *job;
	w->n_hand = n_hand;
	w->busy = 1;
	w->done = 0;
	w->pending = 1;
	pthread_cond_signal(&w->cond);
	pthread_mutex_unlock(&w->lock);
	return 0;
}

int work_fd(const struct work *w)
{
	return w->efd;
}

int work_busy(const struct work *w)
{
	pthread_mutex_t *lock = (pthread_mutex_t *)&w->lock;
	pthread_mutex_lock(lock);
	int b = w->busy;
	pthread_mutex_unlock(lock);
	return b;
}

int work_collect(struct work *w, struct work_out *ret)
{
	uint64_t v;
	if (read(w->efd, &v, sizeof(v)) < 0) {
		/* EAGAIN: nothing signalled (yet) */
	}
	pthread_mutex_lock(&w->lock);
	if (!w->busy || !w->done) {
		pthread_mutex_unlock(&w->lock);
		return 0;
	}
	*ret = w->out;
	w->busy = 0;
	w->done = 0;
	pthread_mutex_unlock(&w->lock);
	return 1;
}

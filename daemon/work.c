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
#include "drivers/imgconv.h"
#include "report/report.h"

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
	struct imgconv_jpeg *jpeg; /* deferred decoding of PAIR_JPEG frames */
	uint8_t *gray;             /* their decoded pixels, gray_cap bytes */
	size_t gray_cap;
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

/* Counts a frame that did not decode; the first one's reason is kept. */
static void work_undecoded(struct work *w, const struct pair_frame *f, const char *why)
{
	struct work_out *o = &w->out;
	if (o->frames_undecoded++ == 0) {
		o->undecoded_seq = f->sequence;
		snprintf(o->undecoded_why, sizeof(o->undecoded_why), "%s", why);
	}
}

/*
 * The gray pixels of ring frame f: its payload (PAIR_GRAY), or the JPEG
 * decoded into w->gray. NULL (counted) if it does not decode.
 */
static const uint8_t *work_pixels(struct work *w, const struct pair_frame *f)
{
	const char *why = "";
	double ms = 0;
	const uint8_t *px = pair_frame_gray(f, w->jpeg, w->gray, w->gray_cap, &why, &ms);
	w->out.decode_ms += ms;
	if (!px) {
		work_undecoded(w, f, why);
		return NULL;
	}
	w->out.frames_decoded += f->format == PAIR_JPEG;
	return px;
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
		const uint8_t *px = work_pixels(w, f);
		if (!px) {
			ring_pin(j->frames, i + 1); /* skipped: the rest still calibrate */
			continue;
		}
		he_image img = {
		    .t = (double)(f->mono_ns - j->base_ns) * NS_TO_S,
		    .width = f->width,
		    .height = f->height,
		    .stride = f->width,
		    .data = px,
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

/*
 * The report of the job's calibration (report/report.h), whatever its status,
 * into job.report_dir; here in the worker, so that the loop never waits for
 * the file system. A report that cannot be written costs nothing else.
 */
static void work_report(struct work *w, size_t n_eye)
{
	const struct work_job *j = &w->job;
	struct work_out *o = &w->out;
	if (!j->report_dir[0]) {
		return;
	}
	char details[256];
	snprintf(details, sizeof(details),
	         "frames: %d fed to structure-from-motion, %d registered and solved in %d "
	         "segment(s); %zu tracker poses",
	         o->frames_fed, o->frames_solved > 0 ? o->frames_solved : o->sfm.frames_registered,
	         o->segments_used > 0 ? o->segments_used : 1, w->n_hand);
	he_report_input in = {
	    .title = "handeyed: the last calibration",
	    .source = "handeyed",
	    .hand = w->hand,
	    .n_hand = w->n_hand,
	    .eye = w->eye,
	    .n_eye = n_eye,
	    .result = &o->result,
	    .options = &j->solve,
	    .details = details,
	};
	o->report_written =
	    he_report_write(j->report_dir, &in, o->report_err, sizeof(o->report_err)) == 0;
}

/* Runs one job: SfM over the frames, then the extended hand-eye solve. */
static void work_run(struct work *w)
{
	struct work_job *j = &w->job;
	struct work_out *o = &w->out;
	double t0 = work_now_ms();
	he_sfm *sfm = NULL;
	size_t n_eye = 0;
	char why[sizeof(o->result.reason)];

	memset(o, 0, sizeof(*o));
	if (j->bgt) {
		/* the tracks of the frames as they came (bgtrack.h); NULL: track them here */
		sfm = bgt_window(j->bgt, j->first, j->end, j->base_ns, &j->sfm,
		                 j->have_camera ? &j->camera : NULL, &w->stop, &o->bgt);
		if (atomic_load(&w->stop)) {
			he_sfm_free(sfm);
			work_fail(o, "cancelled: handeyed is stopping");
			goto out;
		}
	}
	if (sfm) {
		o->pipelined = 1;
		o->frames_fed = o->bgt.frames_tracked;
		o->frames_decoded = o->bgt.frames_decoded;
		o->frames_undecoded = o->bgt.frames_undecoded;
		o->decode_ms = o->bgt.decode_ms;
		o->undecoded_seq = o->bgt.undecoded_seq;
		snprintf(o->undecoded_why, sizeof(o->undecoded_why), "%s", o->bgt.undecoded_why);
	} else {
		sfm = he_sfm_new(&j->sfm, j->have_camera ? &j->camera : NULL);
		if (!sfm) {
			work_fail(o, "out of memory for structure-from-motion");
			goto out;
		}
		if (work_feed(w, sfm) < 0) {
			work_fail(o, "cancelled: handeyed is stopping");
			goto out;
		}
	}
	ring_pin(j->frames, RING_NO_PIN);
	if (o->frames_fed < j->min_frames && o->bgt.frames_still > o->frames_undecoded) {
		snprintf(
		    why, sizeof(why),
		    "the scope was still for %d of the window's %d frames (%d moved), at least "
		    "%d needed: move the scope while it looks at the scene",
		    o->bgt.frames_still, (int)(j->end - j->first), o->frames_fed, j->min_frames);
		work_fail(o, why);
		goto out;
	}
	if (o->frames_fed < j->min_frames) {
		snprintf(why, sizeof(why),
		         "only %d of %d frames decoded and usable (%d did not decode: %.80s), "
		         "at least %d needed: check the camera's cable and format",
		         o->frames_fed, (int)(j->end - j->first), o->frames_undecoded,
		         o->frames_undecoded ? o->undecoded_why : "-", j->min_frames);
		work_fail(o, why);
		goto out;
	}
	int rc = he_sfm_run(sfm, w->eye, w->eye_cap, &n_eye, &o->sfm);
	if (rc < 0) {
		snprintf(
		    why, sizeof(why),
		    "structure-from-motion failed (%.160s): aim at textured tissue, move slowly",
		    o->sfm.message[0] ? o->sfm.message : he_sfm_errmsg(sfm));
		work_fail(o, why);
		goto out;
	}
	/* as handeye calibrate: a broken chain's segments each take part with a
	   similarity of their own, glued by the tracker (he_sfm_solve) */
	rc = he_sfm_solve(sfm, &j->solve, w->hand, w->n_hand, &o->result, &o->segments_used,
	                  &o->frames_solved);
	if (rc < 0) {
		snprintf(why, sizeof(why), "hand-eye solve refused its input: %.200s",
		         he_sfm_errmsg(sfm));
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
	he_sfm_free(sfm);
	o->elapsed_ms = work_now_ms() - t0;
	work_report(w, n_eye);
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

struct work *work_new(size_t hand_cap, size_t eye_cap, size_t max_pixels)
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
	w->gray = malloc(max_pixels ? max_pixels : 1);
	if (!w->hand || !w->eye || w->efd < 0 || !w->gray || imgconv_jpeg_new(&w->jpeg) < 0) {
		goto fail;
	}
	memset(w->gray, 0, max_pixels ? max_pixels : 1); /* resident now, like the rings */
	w->gray_cap = max_pixels;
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
	free(w->gray);
	imgconv_jpeg_free(w->jpeg);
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

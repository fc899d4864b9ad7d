/*
 * pair.c: window snapshots, frame/pose pairing and motion coverage (pair.h).
 */
#include <errno.h>
#include <math.h>
#include <stddef.h>
#include <string.h>
#include <time.h>

#include "daemon/pair.h"
#include "drivers/imgconv.h"

#define NS_TO_S 1e-9
#define RAD_TO_DEG (180.0 / M_PI)

int pair_collect_poses(const struct ring *poses, int64_t t0_ns, int64_t t1_ns, int64_t base_ns,
                       double min_quality, he_pose *out, size_t cap, size_t *ret_n,
                       double *ret_ts_first, double *ret_ts_last, double *ret_clock_s)
{
	uint64_t head = ring_head(poses);
	uint64_t i = ring_lower_bound(poses, ring_tail(poses), head,
	                              offsetof(struct pair_pose, mono_ns), t0_ns);
	size_t n = 0;
	double first = 0, last = 0, clock_sum = 0;

	if (t1_ns < t0_ns) {
		return -EINVAL;
	}
	for (; i < head && n < cap; i++) {
		const struct pair_pose *p = ring_get(poses, i);
		if (!p || p->mono_ns > t1_ns) {
			break;
		}
		if (!(p->quality >= min_quality)) {
			continue;
		}
		he_pose *o = &out[n];
		o->t = (double)(p->mono_ns - base_ns) * NS_TO_S;
		if (n > 0 && !(o->t > out[n - 1].t)) {
			continue; /* equal times (duplicate frame): keep the first */
		}
		memcpy(o->p, p->p, sizeof(o->p));
		memcpy(o->q, p->q, sizeof(o->q));
		if (n == 0) {
			first = p->tracker_ts;
		}
		last = p->tracker_ts;
		clock_sum += o->t - (p->tracker_ts - first);
		n++;
	}
	*ret_n = n;
	if (n > 0 && ret_ts_first) {
		*ret_ts_first = first;
	}
	if (n > 0 && ret_ts_last) {
		*ret_ts_last = last;
	}
	if (n > 0 && ret_clock_s) {
		*ret_clock_s = clock_sum / (double)n;
	}
	return 0;
}

int pair_frames(const struct ring *frames, int64_t t0_ns, int64_t t1_ns, int64_t base_ns,
                const he_pose *poses, size_t n_poses, double max_gap_s, uint64_t *ret_first,
                uint64_t *ret_end, size_t *ret_paired, size_t *ret_in_window)
{
	uint64_t head = ring_head(frames);
	uint64_t i = ring_lower_bound(frames, ring_tail(frames), head,
	                              offsetof(struct pair_frame, mono_ns), t0_ns);
	uint64_t first = 0, end = 0;
	size_t paired = 0, in_window = 0;
	he_pose tmp;

	for (; i < head; i++) {
		const struct pair_frame *f = ring_get(frames, i);
		if (!f || f->mono_ns > t1_ns) {
			break;
		}
		in_window++;
		double t = (double)(f->mono_ns - base_ns) * NS_TO_S;
		if (n_poses < 2 || he_interp_pose(poses, n_poses, t, max_gap_s, &tmp) != 0) {
			continue;
		}
		if (paired == 0) {
			first = i;
		}
		end = i + 1;
		paired++;
	}
	*ret_first = first;
	*ret_end = end;
	*ret_paired = paired;
	*ret_in_window = in_window;
	return 0;
}

/* Rotation angle (rad) and unit axis of q_a^-1 q_b. */
static double pair_relative(const double qa[4], const double qb[4], double axis[3])
{
	/* conj(qa) * qb */
	double w = qa[0] * qb[0] + qa[1] * qb[1] + qa[2] * qb[2] + qa[3] * qb[3];
	double x = qa[0] * qb[1] - qa[1] * qb[0] - qa[2] * qb[3] + qa[3] * qb[2];
	double y = qa[0] * qb[2] + qa[1] * qb[3] - qa[2] * qb[0] - qa[3] * qb[1];
	double z = qa[0] * qb[3] - qa[1] * qb[2] + qa[2] * qb[1] - qa[3] * qb[0];
	double s = sqrt(x * x + y * y + z * z);

	if (w < 0) {
		w = -w;
		x = -x;
		y = -y;
		z = -z;
	}
	if (s > 0) {
		axis[0] = x / s;
		axis[1] = y / s;
		axis[2] = z / s;
	} else {
		axis[0] = axis[1] = 0;
		axis[2] = 1;
	}
	return 2.0 * atan2(s, w);
}

/* Largest rotation and distance between any two of the sampled poses. */
static void pair_ranges(const he_pose *poses, size_t n, size_t stride, struct pair_motion *m)
{
	double ax[3];
	for (size_t i = 0; i < n; i += stride) {
		for (size_t j = i + stride; j < n; j += stride) {
			double d = sqrt(pow(poses[j].p[0] - poses[i].p[0], 2) +
			                pow(poses[j].p[1] - poses[i].p[1], 2) +
			                pow(poses[j].p[2] - poses[i].p[2], 2));
			double a = pair_relative(poses[i].q, poses[j].q, ax) * RAD_TO_DEG;
			m->trans_mm = fmax(m->trans_mm, d * 1000.0);
			m->rot_deg = fmax(m->rot_deg, a);
		}
	}
}

void pair_motion(const he_pose *poses, size_t n, double step_s, struct pair_motion *ret)
{
	double axes[PAIR_MOTION_SAMPLES][3];
	size_t n_axes = 0, stride = n > PAIR_MOTION_SAMPLES ? n / PAIR_MOTION_SAMPLES : 1;
	struct pair_motion m = {0, 0, 0};

	pair_ranges(poses, n, stride, &m);
	for (size_t i = 0; i < n; i += stride) {
		/* the movement from here to the pose step_s later */
		size_t j = i;
		while (j < n && poses[j].t < poses[i].t + step_s) {
			j += stride;
		}
		if (j < n && n_axes < PAIR_MOTION_SAMPLES &&
		    pair_relative(poses[i].q, poses[j].q, axes[n_axes]) * RAD_TO_DEG >
		        PAIR_MIN_AXIS_ROT_DEG) {
			n_axes++;
		}
	}
	for (size_t a = 0; a < n_axes; a++) {
		for (size_t b = a + 1; b < n_axes; b++) {
			double c = fabs(axes[a][0] * axes[b][0] + axes[a][1] * axes[b][1] +
			                axes[a][2] * axes[b][2]);
			double ang = acos(fmin(1.0, c)) * RAD_TO_DEG;
			m.axis_spread_deg = fmax(m.axis_spread_deg, ang);
		}
	}
	*ret = m;
}

const uint8_t *pair_frame_gray(const struct pair_frame *f, struct imgconv_jpeg *j, uint8_t *buf,
                               size_t cap, const char **ret_why, double *ret_ms)
{
	*ret_ms = 0;
	if (f->format == PAIR_GRAY) {
		return pair_frame_pixels(f);
	}
	if (f->format != PAIR_JPEG || f->scale < 1 || (size_t)f->width * (size_t)f->height > cap) {
		*ret_why = "not a frame this worker can hold";
		return NULL;
	}
	struct timespec t0, t1;
	clock_gettime(CLOCK_MONOTONIC, &t0);
	int rc = imgconv_jpeg_gray(j, pair_frame_pixels(f), f->payload_len, buf,
	                           f->width * f->scale, f->height * f->scale, f->width, f->scale);
	clock_gettime(CLOCK_MONOTONIC, &t1);
	*ret_ms = (double)(t1.tv_sec - t0.tv_sec) * 1e3 + (double)(t1.tv_nsec - t0.tv_nsec) * 1e-6;
	if (rc < 0) {
		*ret_why = imgconv_jpeg_error(j);
		return NULL;
	}
	return buf;
}

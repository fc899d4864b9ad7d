/*
 * trk_core.c: the tracker registry, sample queue, duplicate filter and time
 * mapping shared by every backend (see tracker.h, trk_private.h).
 */
#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "drivers/trk_private.h"

#define TRK_SPEC_NAME_MAX 32
#define NS_PER_S 1e9

/* The registry, picked by the spec's name; NULL-terminated. */
static const struct trk_ops *const backends[] = {
    &trk_dtrack_ops, &trk_pcap_ops, &trk_ndi_ops, &trk_ndireplay_ops, NULL,
};

const char *const *trk_backend_names(void)
{
	static const char *names[sizeof(backends) / sizeof(backends[0])];

	for (size_t i = 0; backends[i] != NULL; i++) {
		names[i] = backends[i]->name;
	}
	return names;
}

int trk_base_init(struct trk *t, const struct trk_ops *ops, const struct trk_config *cfg)
{
	t->ops = ops;
	if (cfg != NULL) {
		t->cfg = *cfg;
	} else {
		t->cfg.body = TRK_ANY_BODY;
	}
	if (t->cfg.port == 0) {
		t->cfg.port = TRK_DEFAULT_PORT;
	}
	if (t->cfg.ndi_baud == 0) {
		t->cfg.ndi_baud = TRK_DEFAULT_NDI_BAUD;
	}
	if (!(t->cfg.ndi_frame_hz > 0)) {
		t->cfg.ndi_frame_hz = TRK_DEFAULT_NDI_HZ;
	}
	if (!(t->cfg.replay_speed > 0)) {
		t->cfg.replay_speed = 1.0;
	}
	tmap_unwrap_init(&t->unwrap);
	t->map = tmap_new(NULL);
	return t->map != NULL ? 0 : -ENOMEM;
}

void trk_base_fini(struct trk *t)
{
	tmap_free(t->map);
	t->map = NULL;
}

size_t trk_room(const struct trk *t)
{
	return TRK_QUEUE - t->q_n;
}

int trk_frame_is_new(struct trk *t, uint32_t frame)
{
	if (t->have_frame && (uint32_t)(t->last_frame - frame) < TRK_DUP_WINDOW) {
		t->st.duplicates++;
		return 0;
	}
	t->have_frame = 1;
	t->last_frame = frame;
	return 1;
}

void trk_map_time(struct trk *t, double dev_s, int day_wraps, int64_t mono_ns, double *ret_s,
                  int64_t *ret_mapped)
{
	double s = day_wraps ? tmap_unwrap(&t->unwrap, dev_s) : dev_s;
	int64_t mapped = mono_ns;

	if (tmap_add(t->map, s, mono_ns) == 1) {
		t->st.map_resets++;
	}
	tmap_map(t->map, s, &mapped);
	*ret_s = s;
	*ret_mapped = mapped;
}

void trk_push(struct trk *t, const struct trk_sample *s)
{
	if (t->q_n == TRK_QUEUE) {
		return; /* callers check trk_room first; never overwrite */
	}
	t->queue[(t->q_head + t->q_n) % TRK_QUEUE] = *s;
	t->q_n++;
}

/* Splits "name:arg" into the backend and its argument. */
static const struct trk_ops *find_backend(const char *spec, const char **ret_arg)
{
	const char *colon = strchr(spec, ':');
	size_t n = colon ? (size_t)(colon - spec) : strlen(spec);

	for (size_t i = 0; backends[i] != NULL; i++) {
		if (strlen(backends[i]->name) == n && !strncmp(backends[i]->name, spec, n)) {
			*ret_arg = colon ? colon + 1 : "";
			return backends[i];
		}
	}
	return NULL;
}

int trk_open(const char *spec, const struct trk_config *cfg, struct trk **ret)
{
	const struct trk_ops *ops;
	const char *arg;

	if (spec == NULL || ret == NULL) {
		return -EINVAL;
	}
	ops = find_backend(spec, &arg);
	if (ops == NULL) {
		return -EINVAL;
	}
	return ops->open(arg, cfg, ret);
}

int trk_fd(const struct trk *t)
{
	return t->ops->fd(t);
}

/* Moves queued samples to out; returns how many. */
static size_t drain_queue(struct trk *t, struct trk_sample *out, size_t cap)
{
	size_t n = 0;

	while (n < cap && t->q_n > 0) {
		out[n++] = t->queue[t->q_head];
		t->q_head = (t->q_head + 1) % TRK_QUEUE;
		t->q_n--;
	}
	return n;
}

int trk_read(struct trk *t, struct trk_sample *out, size_t cap, size_t *ret_n)
{
	size_t n = drain_queue(t, out, cap);
	int r = 0;

	if (n < cap) {
		r = t->ops->pump(t);
		n += drain_queue(t, out + n, cap - n);
	}
	if (r < 0 && n == 0) {
		return r;
	}
	t->st.samples += n;
	*ret_n = n;
	return 0;
}

void trk_stats(const struct trk *t, struct trk_stats *ret)
{
	struct tmap_state ms;

	*ret = t->st;
	tmap_get(t->map, &ms);
	ret->offset_s = ms.offset_s;
	ret->drift_ppm = ms.drift_ppm;
}

void trk_close(struct trk *t)
{
	if (t == NULL) {
		return;
	}
	t->ops->close(t);
}

/* Shepperd's method: the largest of w, x, y, z is computed from the diagonal. */
void trk_quat_from_R(const double R[9], double ret_q[4])
{
	double tr = R[0] + R[4] + R[8], q[4], n;

	if (tr > R[0] && tr > R[4] && tr > R[8]) {
		double s = 2.0 * sqrt(1.0 + tr);
		q[0] = s / 4;
		q[1] = (R[7] - R[5]) / s;
		q[2] = (R[2] - R[6]) / s;
		q[3] = (R[3] - R[1]) / s;
	} else if (R[0] >= R[4] && R[0] >= R[8]) {
		double s = 2.0 * sqrt(1.0 + R[0] - R[4] - R[8]);
		q[0] = (R[7] - R[5]) / s;
		q[1] = s / 4;
		q[2] = (R[1] + R[3]) / s;
		q[3] = (R[2] + R[6]) / s;
	} else if (R[4] >= R[8]) {
		double s = 2.0 * sqrt(1.0 + R[4] - R[0] - R[8]);
		q[0] = (R[2] - R[6]) / s;
		q[1] = (R[1] + R[3]) / s;
		q[2] = s / 4;
		q[3] = (R[5] + R[7]) / s;
	} else {
		double s = 2.0 * sqrt(1.0 + R[8] - R[0] - R[4]);
		q[0] = (R[3] - R[1]) / s;
		q[1] = (R[2] + R[6]) / s;
		q[2] = (R[5] + R[7]) / s;
		q[3] = s / 4;
	}
	n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
	if (q[0] < 0) {
		n = -n;
	}
	for (int i = 0; i < 4; i++) {
		ret_q[i] = q[i] / n;
	}
}

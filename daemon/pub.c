/*
 * pub.c: LCM publishing and command reception for handeyed and handeyectl
 * (pub.h).
 */
#include <errno.h>
#include <lcm/lcm.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "daemon/pub.h"
#include "daemon/wire.h"

#define PUB_CHANNEL_MAX 64

struct pub {
	lcm_t *lcm;
	char ch_command[PUB_CHANNEL_MAX];
	char ch_result[PUB_CHANNEL_MAX];
	char ch_status[PUB_CHANNEL_MAX];
	lcm_subscription_t *subs[2];
	struct pub_command queue[PUB_QUEUE];
	unsigned q_head, q_len;
	uint64_t bad, overflow;
	/* client side: the newest decoded result / status */
	handeye_result_t result;
	handeye_status_t status;
	int have_result, have_status;
	int result_decoded, status_decoded; /* need _decode_cleanup */
};

int64_t pub_utime_now(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_REALTIME, &ts);
	return (int64_t)ts.tv_sec * 1000000 + ts.tv_nsec / 1000;
}

int64_t pub_mono_ns(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

/* LCM subscribes by regular expression: escape a literal channel name. */
static void pub_regex_escape(const char *in, char *out, size_t len)
{
	size_t o = 0;
	for (; *in && o + 3 < len; in++) {
		if (strchr(".^$|()[]{}*+?\\", *in)) {
			out[o++] = '\\';
		}
		out[o++] = *in;
	}
	out[o] = '\0';
}

/* LCM handler of the command channel: decode, check, queue. */
static void pub_on_command(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
	struct pub *p = user;
	handeye_command_t m;

	if (strcmp(channel, p->ch_command)) {
		return; /* the regex matched something else: not ours */
	}
	if (wire_decode_command(rbuf->data, rbuf->data_size, &m, NULL) < 0) {
		p->bad++;
		return;
	}
	if (p->q_len == PUB_QUEUE) {
		p->overflow++;
		handeye_command_t_decode_cleanup(&m);
		return;
	}
	struct pub_command *c = &p->queue[(p->q_head + p->q_len) % PUB_QUEUE];
	c->rx_mono_ns = pub_mono_ns();
	c->utime = m.utime;
	c->seq = m.seq;
	c->action = m.action;
	c->window_s = m.window_s;
	snprintf(c->sender, sizeof(c->sender), "%s", m.sender); /* <= 63 bytes (wire.h) */
	p->q_len++;
	handeye_command_t_decode_cleanup(&m);
}

/* Client side: keeps the newest result. */
static void pub_on_result(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
	struct pub *p = user;
	handeye_result_t m;
	if (strcmp(channel, p->ch_result)) {
		return;
	}
	if (wire_decode_result(rbuf->data, rbuf->data_size, &m, NULL) < 0) {
		p->bad++;
		return;
	}
	if (p->result_decoded) {
		handeye_result_t_decode_cleanup(&p->result);
	}
	p->result = m;
	p->result_decoded = 1;
	p->have_result = 1;
}

/* Client side: keeps the newest status. */
static void pub_on_status(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
	struct pub *p = user;
	handeye_status_t m;
	if (strcmp(channel, p->ch_status)) {
		return;
	}
	if (wire_decode_status(rbuf->data, rbuf->data_size, &m, NULL) < 0) {
		p->bad++;
		return;
	}
	if (p->status_decoded) {
		handeye_status_t_decode_cleanup(&p->status);
	}
	p->status = m;
	p->status_decoded = 1;
	p->have_status = 1;
}

/* Copies a channel name, refusing empty or too long ones. */
static int pub_set_channel(char *dst, const char *src)
{
	if (!src || !src[0] || strlen(src) >= PUB_CHANNEL_MAX) {
		return -EINVAL;
	}
	memcpy(dst, src, strlen(src) + 1);
	return 0;
}

/* Subscribes handler to the literal channel name; slot in p->subs. */
static int pub_subscribe(struct pub *p, int slot, const char *channel, lcm_msg_handler_t fn)
{
	char re[2 * PUB_CHANNEL_MAX + 1];
	pub_regex_escape(channel, re, sizeof(re));
	p->subs[slot] = lcm_subscribe(p->lcm, re, fn, p);
	if (!p->subs[slot]) {
		return -ENOMEM;
	}
	/* LCM drops what exceeds a subscription's queue, uncounted: a burst of junk
	 * would hide the valid command after it. */
	lcm_subscription_set_queue_capacity(p->subs[slot], PUB_LCM_QUEUE);
	return 0;
}

int pub_open(const char *url, const struct pub_channels *ch, int subscribe_results,
             struct pub **ret, char *err, size_t errlen)
{
	struct pub *p = calloc(1, sizeof(*p));
	int rc = -ENOMEM;

	if (!p) {
		goto fail;
	}
	rc = -EINVAL;
	if (pub_set_channel(p->ch_command, ch->command) < 0 ||
	    pub_set_channel(p->ch_result, ch->result) < 0 ||
	    pub_set_channel(p->ch_status, ch->status) < 0) {
		snprintf(err, errlen, "LCM channel names must be 1..%d bytes", PUB_CHANNEL_MAX - 1);
		goto fail;
	}
	p->lcm = lcm_create(url);
	if (!p->lcm) {
		snprintf(err, errlen,
		         "LCM: cannot open '%s' (for udpm on loopback: "
		         "ip route add 224.0.0.0/4 dev lo)",
		         url ? url : "(default)");
		rc = -EIO;
		goto fail;
	}
	if (subscribe_results) {
		rc = pub_subscribe(p, 0, p->ch_result, pub_on_result);
		rc = rc ? rc : pub_subscribe(p, 1, p->ch_status, pub_on_status);
	} else {
		rc = pub_subscribe(p, 0, p->ch_command, pub_on_command);
	}
	if (rc < 0) {
		snprintf(err, errlen, "LCM: cannot subscribe");
		goto fail;
	}
	*ret = p;
	return 0;
fail:
	pub_close(p);
	return rc;
}

int pub_fd(const struct pub *p)
{
	return lcm_get_fileno(p->lcm);
}

int pub_handle(struct pub *p, int timeout_ms)
{
	int n = 0; /* messages handled */
	while (n < PUB_DRAIN_MAX) {
		int rc = lcm_handle_timeout(p->lcm, n == 0 ? timeout_ms : 0);
		if (rc < 0) {
			return n > 0 ? n : -EIO;
		}
		if (rc == 0) {
			break;
		}
		n++;
		if (p->have_result || p->have_status) {
			break; /* client side: one at a time, for pub_take_*() */
		}
	}
	return n;
}

int pub_next_command(struct pub *p, struct pub_command *ret)
{
	if (p->q_len == 0) {
		return 0;
	}
	*ret = p->queue[p->q_head];
	p->q_head = (p->q_head + 1) % PUB_QUEUE;
	p->q_len--;
	return 1;
}

int pub_take_result(struct pub *p, handeye_result_t **ret)
{
	if (!p->have_result) {
		return 0;
	}
	p->have_result = 0;
	*ret = &p->result;
	return 1;
}

int pub_take_status(struct pub *p, handeye_status_t **ret)
{
	if (!p->have_status) {
		return 0;
	}
	p->have_status = 0;
	*ret = &p->status;
	return 1;
}

uint64_t pub_bad(const struct pub *p)
{
	return p->bad;
}

uint64_t pub_overflow(const struct pub *p)
{
	return p->overflow;
}

int pub_result(struct pub *p, const handeye_result_t *m)
{
	if (handeye_result_t_encoded_size(m) > PUB_MAX_MESSAGE) {
		return -EMSGSIZE;
	}
	return handeye_result_t_publish(p->lcm, p->ch_result, m) == 0 ? 0 : -EIO;
}

int pub_status(struct pub *p, const handeye_status_t *m)
{
	if (handeye_status_t_encoded_size(m) > PUB_MAX_MESSAGE) {
		return -EMSGSIZE;
	}
	return handeye_status_t_publish(p->lcm, p->ch_status, m) == 0 ? 0 : -EIO;
}

int pub_command(struct pub *p, const handeye_command_t *m)
{
	return handeye_command_t_publish(p->lcm, p->ch_command, m) == 0 ? 0 : -EIO;
}

void pub_close(struct pub *p)
{
	if (!p) {
		return;
	}
	if (p->lcm) {
		for (int i = 0; i < 2; i++) {
			if (p->subs[i]) {
				lcm_unsubscribe(p->lcm, p->subs[i]);
			}
		}
		lcm_destroy(p->lcm);
	}
	if (p->result_decoded) {
		handeye_result_t_decode_cleanup(&p->result);
	}
	if (p->status_decoded) {
		handeye_status_t_decode_cleanup(&p->status);
	}
	free(p);
}

void pub_fill_result(handeye_result_t *m, const struct st_calib *c, const char *kind,
                     const char *status, const char *reason, int64_t command_seq,
                     const char *command_sender)
{
	memset(m, 0, sizeof(*m));
	m->utime = pub_utime_now();
	m->command_seq = command_seq;
	m->command_sender = (char *)(command_sender ? command_sender : "");
	m->kind = (char *)kind;
	m->status = (char *)status;
	m->reason = (char *)(reason ? reason : "");
	m->method = (char *)"";
	m->note = (char *)"";
	m->report_path = (char *)"";
	for (int i = 0; i < 4; i++) {
		m->T_marker_camera[i][i] = 1.0;
	}
	m->q_marker_camera[0] = 1.0;
	if (!c) {
		return;
	}
	const he_result *r = &c->r;
	m->method = (char *)r->method;
	memcpy(m->T_marker_camera, r->T_marker_camera, sizeof(m->T_marker_camera));
	memcpy(m->q_marker_camera, r->q_marker_camera, sizeof(m->q_marker_camera));
	memcpy(m->t_marker_camera_m, r->t_marker_camera_m, sizeof(m->t_marker_camera_m));
	m->scale_m_per_eye_unit = r->scale_m_per_eye_unit;
	m->time_offset_s = r->time_offset_s;
	m->time_offset_host_s = c->time_offset_host_s;
	m->residual_rot_deg = r->residual_rot_deg;
	m->residual_trans_rel = r->residual_trans_rel;
	m->sigma_rot_deg = r->sigma_rot_deg;
	m->sigma_trans_mm = r->sigma_trans_mm;
	m->sigma_scale_rel = r->sigma_scale_rel;
	m->sigma_time_offset_s = r->sigma_time_offset_s;
	m->pairs_used = r->pairs_used;
	m->outliers = r->outliers;
	m->elapsed_ms = r->elapsed_ms;
	m->residual_pairs = r->residual_pairs;
	m->residual_excluded = r->residual_excluded;
	m->motion_rot_deg = r->motion_rot_deg;
	m->motion_axis_spread_deg = r->motion_axis_spread_deg;
	m->motion_info_min = r->motion_info_min;
	m->hand_refused = r->hand_refused;
	m->time_offset_peak = r->time_offset_peak;
	m->camera_ts_first = c->camera_ts_first;
	m->camera_ts_last = c->camera_ts_last;
	m->tracker_ts_first = c->tracker_ts_first;
	m->tracker_ts_last = c->tracker_ts_last;
	m->mono_first_ns = c->mono_first_ns;
	m->mono_last_ns = c->mono_last_ns;
	m->frames_used = c->frames_used;
	m->frames_registered = c->frames_registered;
	m->poses_used = c->poses_used;
}

/* Appends printf output to buf at *off; sets *overflow when it does not fit. */
static void pub_put(char *buf, size_t len, size_t *off, int *overflow, const char *fmt, ...)
    __attribute__((format(printf, 5, 6)));
static void pub_put(char *buf, size_t len, size_t *off, int *overflow, const char *fmt, ...)
{
	va_list ap;
	if (*overflow) {
		return;
	}
	va_start(ap, fmt);
	int n = vsnprintf(buf + *off, len - *off, fmt, ap);
	va_end(ap);
	if (n < 0 || (size_t)n >= len - *off) {
		*overflow = 1;
		return;
	}
	*off += (size_t)n;
}

/* Appends s as a JSON string. */
static void pub_put_string(char *buf, size_t len, size_t *off, int *overflow, const char *s)
{
	pub_put(buf, len, off, overflow, "\"");
	for (; s && *s; s++) {
		unsigned char ch = (unsigned char)*s;
		if (ch == '"' || ch == '\\') {
			pub_put(buf, len, off, overflow, "\\%c", ch);
		} else if (ch < 0x20 || ch >= 0x7f) { /* control, or not ASCII: not trusted UTF-8 */
			pub_put(buf, len, off, overflow, "\\u%04x", ch);
		} else {
			pub_put(buf, len, off, overflow, "%c", ch);
		}
	}
	pub_put(buf, len, off, overflow, "\"");
}

/* A JSON number; non-finite values (never expected) become null. */
static void pub_put_num(char *buf, size_t len, size_t *off, int *overflow, double v)
{
	if (isfinite(v)) {
		pub_put(buf, len, off, overflow, "%.10g", v);
	} else {
		pub_put(buf, len, off, overflow, "null");
	}
}

/* Maps a status string to enum he_status. */
static int pub_status_code(const char *s)
{
	if (s && !strcmp(s, "ok")) {
		return HE_STATUS_OK;
	}
	if (s && !strcmp(s, "rejected")) {
		return HE_STATUS_REJECTED;
	}
	return HE_STATUS_FAILED;
}

int pub_result_json(const handeye_result_t *m, char *buf, size_t len)
{
	he_result r;
	int n, ovf = 0;

	memset(&r, 0, sizeof(r));
	r.status = pub_status_code(m->status);
	snprintf(r.reason, sizeof(r.reason), "%s", m->reason ? m->reason : "");
	snprintf(r.method, sizeof(r.method), "%s", m->method ? m->method : "");
	memcpy(r.T_marker_camera, m->T_marker_camera, sizeof(r.T_marker_camera));
	memcpy(r.q_marker_camera, m->q_marker_camera, sizeof(r.q_marker_camera));
	memcpy(r.t_marker_camera_m, m->t_marker_camera_m, sizeof(r.t_marker_camera_m));
	r.scale_m_per_eye_unit = m->scale_m_per_eye_unit;
	r.time_offset_s = m->time_offset_s;
	r.residual_rot_deg = m->residual_rot_deg;
	r.residual_trans_rel = m->residual_trans_rel;
	r.sigma_rot_deg = m->sigma_rot_deg;
	r.sigma_trans_mm = m->sigma_trans_mm;
	r.sigma_scale_rel = m->sigma_scale_rel;
	r.sigma_time_offset_s = m->sigma_time_offset_s;
	r.pairs_used = m->pairs_used;
	r.outliers = m->outliers;
	r.elapsed_ms = m->elapsed_ms;
	r.residual_pairs = m->residual_pairs;
	r.residual_excluded = m->residual_excluded;
	r.motion_rot_deg = m->motion_rot_deg;
	r.motion_axis_spread_deg = m->motion_axis_spread_deg;
	r.motion_info_min = m->motion_info_min;
	r.hand_refused = m->hand_refused;
	r.time_offset_peak = m->time_offset_peak;
	r.t_first = m->camera_ts_first;
	r.t_last = m->camera_ts_last;
	n = he_result_to_json(&r, NULL, 0, buf, len);
	if (n < 0) {
		return n;
	}
	/* strip the closing brace (and whitespace) and append the daemon's fields */
	size_t off = (size_t)n;
	while (off > 0 && buf[off - 1] != '}') {
		off--;
	}
	if (off == 0) {
		return -EINVAL;
	}
	off--;
	pub_put(buf, len, &off, &ovf, ", \"kind\": ");
	pub_put_string(buf, len, &off, &ovf, m->kind);
	pub_put(buf, len, &off, &ovf, ", \"note\": ");
	pub_put_string(buf, len, &off, &ovf, m->note);
	pub_put(buf, len, &off, &ovf, ", \"report\": ");
	pub_put_string(buf, len, &off, &ovf, m->report_path);
	pub_put(buf, len, &off, &ovf, ", \"time_offset_host_s\": ");
	pub_put_num(buf, len, &off, &ovf, m->time_offset_host_s);
	pub_put(buf, len, &off, &ovf,
	        ", \"command_seq\": %lld, \"command_sender\": ", (long long)m->command_seq);
	pub_put_string(buf, len, &off, &ovf, m->command_sender);
	pub_put(buf, len, &off, &ovf, ", \"utime\": %lld, \"current\": %s, \"current_utime\": %lld",
	        (long long)m->utime, m->current ? "true" : "false", (long long)m->current_utime);
	pub_put(buf, len, &off, &ovf, ", \"window\": {\"camera_ts\": [");
	pub_put_num(buf, len, &off, &ovf, m->camera_ts_first);
	pub_put(buf, len, &off, &ovf, ", ");
	pub_put_num(buf, len, &off, &ovf, m->camera_ts_last);
	pub_put(buf, len, &off, &ovf, "], \"tracker_ts\": [");
	pub_put_num(buf, len, &off, &ovf, m->tracker_ts_first);
	pub_put(buf, len, &off, &ovf, ", ");
	pub_put_num(buf, len, &off, &ovf, m->tracker_ts_last);
	pub_put(buf, len, &off, &ovf,
	        "], \"mono_ns\": [%lld, %lld], \"frames_used\": %d, \"frames_registered\": %d, "
	        "\"poses_used\": %d}}",
	        (long long)m->mono_first_ns, (long long)m->mono_last_ns, m->frames_used,
	        m->frames_registered, m->poses_used);
	return ovf ? -ENOSPC : (int)off;
}

/* Appends one per-stream pair as {"camera": a, "tracker": b}. */
static void pub_put_pair(char *buf, size_t len, size_t *off, int *ovf, const char *name, double a,
                         double b)
{
	pub_put(buf, len, off, ovf, ", \"%s\": {\"camera\": ", name);
	pub_put_num(buf, len, off, ovf, a);
	pub_put(buf, len, off, ovf, ", \"tracker\": ");
	pub_put_num(buf, len, off, ovf, b);
	pub_put(buf, len, off, ovf, "}");
}

int pub_status_json(const handeye_status_t *m, char *buf, size_t len)
{
	size_t off = 0;
	int ovf = 0;

	pub_put(buf, len, &off, &ovf, "{\"state\": ");
	pub_put_string(buf, len, &off, &ovf, m->state);
	pub_put(buf, len, &off, &ovf,
	        ", \"utime\": %lld, \"command_seq\": %lld, \"command_outcome\": ",
	        (long long)m->utime, (long long)m->command_seq);
	pub_put_string(buf, len, &off, &ovf, m->command_outcome);
	pub_put(buf, len, &off, &ovf, ", \"solving_seq\": %lld, \"last_accepted_seq\": %lld",
	        (long long)m->solving_seq, (long long)m->last_accepted_seq);
	pub_put_pair(buf, len, &off, &ovf, "rate_hz", m->rate_hz[0], m->rate_hz[1]);
	pub_put_pair(buf, len, &off, &ovf, "samples", (double)m->samples[0], (double)m->samples[1]);
	pub_put_pair(buf, len, &off, &ovf, "drops", (double)m->drops[0], (double)m->drops[1]);
	pub_put_pair(buf, len, &off, &ovf, "bad", (double)m->bad[0], (double)m->bad[1]);
	pub_put_pair(buf, len, &off, &ovf, "fill_s", m->fill_s[0], m->fill_s[1]);
	pub_put_pair(buf, len, &off, &ovf, "last_hw_ts", m->last_hw_ts[0], m->last_hw_ts[1]);
	pub_put(buf, len, &off, &ovf,
	        ", \"commands_bad\": %lld, \"motion\": {\"rot_deg\": ", (long long)m->commands_bad);
	pub_put_num(buf, len, &off, &ovf, m->motion_rot_deg);
	pub_put(buf, len, &off, &ovf, ", \"axis_spread_deg\": ");
	pub_put_num(buf, len, &off, &ovf, m->motion_axis_spread_deg);
	pub_put(buf, len, &off, &ovf, ", \"trans_mm\": ");
	pub_put_num(buf, len, &off, &ovf, m->motion_trans_mm);
	pub_put(buf, len, &off, &ovf, ", \"tracked_fraction\": ");
	pub_put_num(buf, len, &off, &ovf, m->tracked_fraction);
	pub_put(buf, len, &off, &ovf, ", \"progress\": ");
	pub_put_num(buf, len, &off, &ovf, m->motion_progress);
	pub_put(buf, len, &off, &ovf,
	        ", \"ready\": %s, \"hint\": ", m->motion_ready ? "true" : "false");
	pub_put_string(buf, len, &off, &ovf, m->motion_hint);
	pub_put(buf, len, &off, &ovf, ", \"pairs\": %d, \"median_rot_deg\": ", m->motion_pairs);
	pub_put_num(buf, len, &off, &ovf, m->motion_median_rot_deg);
	pub_put(buf, len, &off, &ovf, ", \"baseline_mm\": ");
	pub_put_num(buf, len, &off, &ovf, m->motion_baseline_mm);
	pub_put(buf, len, &off, &ovf, "}, \"calibration\": {\"valid\": %s, \"age_s\": ",
	        m->calibration_valid ? "true" : "false");
	pub_put_num(buf, len, &off, &ovf, m->calibration_age_s);
	pub_put(buf, len, &off, &ovf, ", \"method\": ");
	pub_put_string(buf, len, &off, &ovf, m->calibration_method);
	pub_put(buf, len, &off, &ovf, ", \"note\": ");
	pub_put_string(buf, len, &off, &ovf, m->calibration_note);
	pub_put(buf, len, &off, &ovf, "}, \"streams\": {");
	for (int i = 0; i < 2; i++) {
		pub_put(buf, len, &off, &ovf, "%s\"%s\": {\"state\": ", i ? ", " : "",
		        i ? "tracker" : "camera");
		pub_put_string(buf, len, &off, &ovf, m->stream_state[i]);
		pub_put(buf, len, &off, &ovf, ", \"stalled_s\": ");
		pub_put_num(buf, len, &off, &ovf, m->stream_stalled_s[i]);
		pub_put(buf, len, &off, &ovf, ", \"stalled_since_utime\": %lld, \"reopens\": %d",
		        (long long)m->stream_stalled_since_utime[i], m->stream_reopens[i]);
		if (i == 1) {
			pub_put(buf, len, &off, &ovf,
			        ", \"datagrams\": %lld, \"frames_without_body\": %lld",
			        (long long)m->tracker_datagrams,
			        (long long)m->tracker_frames_without_body);
		}
		pub_put(buf, len, &off, &ovf, "}");
	}
	pub_put(buf, len, &off, &ovf, "}, \"keep_fps_now\": ");
	pub_put_num(buf, len, &off, &ovf, m->keep_fps_now);
	pub_put(buf, len, &off, &ovf,
	        ", \"frames_kept_fast\": %lld, \"tracker_angular_speed_dps\": ",
	        (long long)m->frames_kept_fast);
	pub_put_num(buf, len, &off, &ovf, m->tracker_angular_speed_dps);
	pub_put(buf, len, &off, &ovf, ", \"watchdog_ok\": %s", m->watchdog_ok ? "true" : "false");
	/* the live consistency check (docs/check.md) */
	pub_put(buf, len, &off, &ovf, ", \"check\": {\"state\": ");
	pub_put_string(buf, len, &off, &ovf, m->check_state);
	pub_put(buf, len, &off, &ovf, ", \"disagreement_deg\": ");
	pub_put_num(buf, len, &off, &ovf, m->check_disagreement_deg);
	pub_put(buf, len, &off, &ovf, ", \"sigma_deg\": ");
	pub_put_num(buf, len, &off, &ovf, m->check_sigma_deg);
	pub_put(buf, len, &off, &ovf, ", \"statistic\": ");
	pub_put_num(buf, len, &off, &ovf, m->check_statistic);
	pub_put(buf, len, &off, &ovf, ", \"threshold\": ");
	pub_put_num(buf, len, &off, &ovf, m->check_threshold);
	pub_put(buf, len, &off, &ovf,
	        ", \"samples\": %d, \"samples_total\": %lld, \"since_utime\": %lld, "
	        "\"cpu_share\": ",
	        m->check_samples, (long long)m->check_samples_total,
	        (long long)m->check_since_utime);
	pub_put_num(buf, len, &off, &ovf, m->check_cpu_share);
	pub_put(buf, len, &off, &ovf, "}}");
	return ovf ? -ENOSPC : (int)off;
}

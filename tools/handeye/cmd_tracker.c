/*
 * cmd_tracker.c: `handeye decode-tracker` (a tracker recording to a TUM
 * trajectory in the tracker's clock, JSON summary on stdout) and
 * `handeye replay` (a tracker.pcap sent over UDP with its recorded timing).
 */
#include <arpa/inet.h>
#include <errno.h>
#include <libgen.h>
#include <math.h>
#include <netdb.h>
#include <netinet/in.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "drivers/tracker.h"
#include "tools/handeye/cmd.h"

#define ERR_BYTES 512
#define PATH_BYTES 4096
#define MAX_BODY_ID 9999

static void decode_usage(FILE *f)
{
	fprintf(
	    f, "usage: handeye decode-tracker RECORDING [--body N] [-o HAND.tum|-]\n"
	       "  RECORDING  tracker.pcap (DTrack UDP) or an NDI serial recording (tracker.ndi)\n"
	       "  --body N   body id (DTrack) or port handle (NDI); default: the one tracked most\n"
	       "  -o PATH    TUM output (default: hand.tum next to RECORDING; '-' for stdout,\n"
	       "             the JSON summary then goes to stderr)\n");
}

/* Parses a non-negative integer up to max; 0 or -EINVAL. */
static int parse_uint(const char *s, long max, int *ret)
{
	char *end;
	long v;

	errno = 0;
	v = strtol(s, &end, 10);
	if (end == s || *end != '\0' || errno != 0 || v < 0 || v > max) {
		return -EINVAL;
	}
	*ret = (int)v;
	return 0;
}

/* Prints s as a JSON string (quotes, backslashes and control bytes escaped). */
static void json_str(FILE *f, const char *s)
{
	fputc('"', f);
	for (; *s; s++) {
		unsigned char c = (unsigned char)*s;
		if (c == '"' || c == '\\') {
			fprintf(f, "\\%c", c);
		} else if (c < 0x20) {
			fprintf(f, "\\u%04x", c);
		} else {
			fputc(c, f);
		}
	}
	fputc('"', f);
}

/* Why a decode gave no pose (reason, ERR_BYTES), or "" if it gave some. */
static void failure_reason(const struct trk_decode_summary *s, int asked, char *why)
{
	int n = 0;

	why[0] = '\0';
	if (s->poses > 0) {
		return;
	}
	if (s->datagrams == 0 && s->truncated) {
		n = snprintf(why, ERR_BYTES,
		             "the recording ends inside its first record: nothing "
		             "to decode");
	} else if (s->datagrams == 0) {
		n = snprintf(why, ERR_BYTES, "no %s in the recording",
		             !strcmp(s->format, "pcap") ? "UDP datagrams" : "replies to TX/BX");
	} else if (s->frames == 0) {
		n = snprintf(why, ERR_BYTES, "none of the %llu %s decoded as a tracker frame",
		             (unsigned long long)s->datagrams,
		             !strcmp(s->format, "pcap") ? "datagrams" : "replies");
	} else if (s->n_bodies == 0) {
		n = snprintf(why, ERR_BYTES, "no body tracked in any of the %llu frames",
		             (unsigned long long)s->frames);
	} else if (asked >= 0 && s->frames_without_body == s->frames - s->no_ts) {
		n = snprintf(why, ERR_BYTES,
		             "body %d is not tracked in any frame (bodies seen:", asked);
		for (int i = 0; i < s->n_bodies && n < ERR_BYTES - 16; i++) {
			n += snprintf(why + n, (size_t)(ERR_BYTES - n), "%s %d", i ? "," : "",
			              s->bodies[i]);
		}
		snprintf(why + n, (size_t)(ERR_BYTES - n), ")");
	} else if (s->no_ts == s->frames) {
		n = snprintf(why, ERR_BYTES, "no frame carries a device time (ts)");
	} else {
		n = snprintf(why, ERR_BYTES, "no pose of body %d with an increasing device time",
		             s->body);
	}
	(void)n;
}

/* The warning of a decode that read up to a cut ("" otherwise; ERR_BYTES). */
static void truncation_warning(const struct trk_decode_summary *s, char *warn)
{
	warn[0] = '\0';
	if (s->truncated) {
		snprintf(warn, ERR_BYTES,
		         "the recording is cut inside a record (a killed capture): read up to the "
		         "cut, %llu datagrams, %llu poses",
		         (unsigned long long)s->datagrams, (unsigned long long)s->poses);
	}
}

/* Prints the summary as one JSON object. */
static void print_summary(FILE *f, const char *rec, const char *out,
                          const struct trk_decode_summary *s, const char *why, const char *warn)
{
	fprintf(f, "{\"status\": \"%s\", \"reason\": ", s->poses > 0 ? "ok" : "failed");
	json_str(f, why);
	fprintf(f, ", \"warning\": ");
	json_str(f, warn);
	fprintf(f, ", \"recording\": ");
	json_str(f, rec);
	fprintf(f, ", \"format\": \"%s\", \"output\": ", s->format);
	json_str(f, s->poses > 0 ? out : "");
	fprintf(f, ", \"body\": %d, \"bodies\": [", s->body);
	for (int i = 0; i < s->n_bodies; i++) {
		fprintf(f, "%s%d", i ? ", " : "", s->bodies[i]);
	}
	fprintf(f,
	        "], \"datagrams\": %llu, \"frames\": %llu, \"poses_written\": %llu, "
	        "\"frames_without_body\": %llu, \"bad\": %llu, \"unknown_lines\": %llu, "
	        "\"duplicates_dropped\": %llu, \"not_increasing_dropped\": %llu, \"no_ts\": %llu, "
	        "\"skipped_packets\": %llu, \"midnight_wraps\": %d, \"truncated\": %s",
	        (unsigned long long)s->datagrams, (unsigned long long)s->frames,
	        (unsigned long long)s->poses, (unsigned long long)s->frames_without_body,
	        (unsigned long long)s->bad, (unsigned long long)s->unknown_lines,
	        (unsigned long long)s->duplicates, (unsigned long long)s->not_increasing,
	        (unsigned long long)s->no_ts, (unsigned long long)s->skipped_packets,
	        s->midnight_wraps, s->truncated ? "true" : "false");
	if (s->poses > 0) {
		fprintf(f, ", \"first_ts\": %.6f, \"last_ts\": %.6f", s->first_ts, s->last_ts);
	}
	fprintf(f, "}\n");
}

/* Formats a message into err (ERR_BYTES). */
static void errf(char *err, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

static void errf(char *err, const char *fmt, ...)
{
	va_list ap;

	va_start(ap, fmt);
	vsnprintf(err, ERR_BYTES, fmt, ap);
	va_end(ap);
}

/*
 * Decodes into a temporary file next to out, flushed to disk and renamed
 * into place only when poses were decoded: a failed decode (no poses, an
 * unreadable recording) leaves an existing out untouched.
 */
static int decode_to_file(const char *rec, int body, const char *out, struct trk_decode_summary *s,
                          char *err)
{
	char tmp[PATH_BYTES];
	FILE *f;
	int r;

	if (snprintf(tmp, sizeof(tmp), "%s.tmp.%d", out, (int)getpid()) >= (int)sizeof(tmp)) {
		errf(err, "%s: path too long", out);
		return -EIO;
	}
	f = fopen(tmp, "w");
	if (f == NULL) {
		errf(err, "%s: %s", out, strerror(errno));
		return -EIO;
	}
	fprintf(f,
	        "# decoded by handeye decode-tracker from %s\n"
	        "# timestamp tx ty tz qx qy qz qw (tracker clock, s; metres)\n",
	        rec);
	r = trk_decode(rec, body, f, s, err, ERR_BYTES);
	if (r == 0 && (fflush(f) != 0 || ferror(f) || fsync(fileno(f)) != 0)) {
		errf(err, "%s: write failed: %s", out, strerror(errno));
		r = -EIO;
	}
	if (fclose(f) != 0 && r == 0) {
		errf(err, "%s: write failed", out);
		r = -EIO;
	}
	if (r == 0 && s->poses > 0 && rename(tmp, out) != 0) {
		errf(err, "%s: %s", out, strerror(errno));
		r = -EIO;
	}
	if (r < 0 || s->poses == 0) {
		unlink(tmp);
	}
	return r;
}

HANDEYE_COMMAND(decode_tracker, "decode a tracker recording (pcap/NDI) to a TUM trajectory")
{
	const char *rec = NULL, *out = NULL;
	char err[ERR_BYTES] = "", def[PATH_BYTES], dir[PATH_BYTES], why[ERR_BYTES], warn[ERR_BYTES];
	struct trk_decode_summary s;
	int body = -1, r;

	for (int i = 1; i < argc; i++) {
		int has = i + 1 < argc;
		if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
			decode_usage(stdout);
			return HANDEYE_EXIT_OK;
		} else if (!strcmp(argv[i], "--body") || !strcmp(argv[i], "-o")) {
			if (!has) {
				fprintf(stderr, "handeye decode-tracker: %s needs a value\n",
				        argv[i]);
				return HANDEYE_EXIT_USAGE;
			}
			if (argv[i][1] == 'o') {
				out = argv[++i];
			} else if (parse_uint(argv[++i], MAX_BODY_ID, &body) < 0) {
				fprintf(stderr, "handeye decode-tracker: bad --body '%s'\n",
				        argv[i]);
				return HANDEYE_EXIT_USAGE;
			}
		} else if (argv[i][0] == '-' && argv[i][1] != '\0') {
			fprintf(stderr, "handeye decode-tracker: unknown option %s (see --help)\n",
			        argv[i]);
			return HANDEYE_EXIT_USAGE;
		} else if (rec == NULL) {
			rec = argv[i];
		} else {
			fprintf(stderr, "handeye decode-tracker: one RECORDING only ('%s')\n",
			        argv[i]);
			return HANDEYE_EXIT_USAGE;
		}
	}
	if (rec == NULL) {
		decode_usage(stderr);
		return HANDEYE_EXIT_USAGE;
	}
	if (out == NULL) {
		snprintf(dir, sizeof(dir), "%s", rec);
		if (snprintf(def, sizeof(def), "%s/hand.tum", dirname(dir)) >= (int)sizeof(def)) {
			fprintf(stderr, "handeye decode-tracker: %s: path too long\n", rec);
			return HANDEYE_EXIT_USAGE;
		}
		out = def;
	}
	if (!strcmp(out, "-")) {
		r = trk_decode(rec, body, stdout, &s, err, sizeof(err));
	} else {
		r = decode_to_file(rec, body, out, &s, err);
	}
	if (r < 0) {
		fprintf(stderr, "handeye decode-tracker: %s\n", err);
		return HANDEYE_EXIT_USAGE;
	}
	failure_reason(&s, body, why);
	truncation_warning(&s, warn);
	print_summary(!strcmp(out, "-") ? stderr : stdout, rec, out, &s, why, warn);
	return s.poses > 0 ? HANDEYE_EXIT_OK : HANDEYE_EXIT_REJECTED;
}

static void replay_usage(FILE *f)
{
	fprintf(f, "usage: handeye replay RECORDING --to HOST:PORT [--speed X]\n"
	           "  sends the UDP payloads of a tracker.pcap to HOST:PORT with their recorded\n"
	           "  spacing (divided by X, default 1); a multicast HOST is sent with TTL 1\n");
}

/* A UDP socket connected to "host:port" (IPv4). 0 and *ret_fd, or -errno. */
static int connect_udp(const char *to, int *ret_fd)
{
	char host[256];
	const char *colon = strrchr(to, ':');
	struct addrinfo hints = {.ai_family = AF_INET, .ai_socktype = SOCK_DGRAM}, *ai = NULL;
	int fd, ttl = 1, r;

	if (colon == NULL || colon == to || (size_t)(colon - to) >= sizeof(host)) {
		return -EINVAL;
	}
	memcpy(host, to, (size_t)(colon - to));
	host[colon - to] = '\0';
	if (getaddrinfo(host, colon + 1, &hints, &ai) != 0 || ai == NULL) {
		return -EINVAL;
	}
	fd = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
	if (fd < 0) {
		r = -errno;
		goto done;
	}
	(void)setsockopt(fd, IPPROTO_IP, IP_MULTICAST_TTL, &ttl, sizeof(ttl));
	if (connect(fd, ai->ai_addr, ai->ai_addrlen) < 0) {
		r = -errno;
		close(fd);
		goto done;
	}
	*ret_fd = fd;
	r = 0;
done:
	freeaddrinfo(ai);
	return r;
}

HANDEYE_COMMAND(replay, "send a tracker.pcap to HOST:PORT over UDP with its recorded timing")
{
	const char *rec = NULL, *to = NULL;
	double speed = 1.0;
	unsigned long sent = 0;
	struct timespec t0, t1;
	int fd = -1, r;

	for (int i = 1; i < argc; i++) {
		if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
			replay_usage(stdout);
			return HANDEYE_EXIT_OK;
		} else if (!strcmp(argv[i], "--to") && i + 1 < argc) {
			to = argv[++i];
		} else if (!strcmp(argv[i], "--speed") && i + 1 < argc) {
			char *end;
			speed = strtod(argv[++i], &end);
			if (*end != '\0' || !(speed > 0) || !isfinite(speed)) {
				fprintf(stderr, "handeye replay: bad --speed '%s'\n", argv[i]);
				return HANDEYE_EXIT_USAGE;
			}
		} else if (argv[i][0] != '-' && rec == NULL) {
			rec = argv[i];
		} else {
			replay_usage(stderr);
			return HANDEYE_EXIT_USAGE;
		}
	}
	if (rec == NULL || to == NULL) {
		replay_usage(stderr);
		return HANDEYE_EXIT_USAGE;
	}
	if ((r = connect_udp(to, &fd)) < 0) {
		fprintf(stderr, "handeye replay: %s: %s\n", to, strerror(-r));
		return HANDEYE_EXIT_USAGE;
	}
	clock_gettime(CLOCK_MONOTONIC, &t0);
	r = trk_replay(rec, fd, speed, NULL, &sent);
	clock_gettime(CLOCK_MONOTONIC, &t1);
	close(fd);
	if (r == -EIO && sent == 0) {
		fprintf(stderr, "handeye replay: %s: not a readable capture file\n", rec);
		return HANDEYE_EXIT_USAGE;
	}
	printf("{\"status\": \"%s\", \"reason\": \"%s\", \"recording\": ", r == 0 ? "ok" : "failed",
	       r == 0 ? "" : strerror(-r));
	json_str(stdout, rec);
	printf(", \"to\": ");
	json_str(stdout, to);
	printf(", \"sent\": %lu, \"elapsed_s\": %.3f}\n", sent,
	       (double)(t1.tv_sec - t0.tv_sec) + (t1.tv_nsec - t0.tv_nsec) / 1e9);
	return r == 0 ? HANDEYE_EXIT_OK : HANDEYE_EXIT_REJECTED;
}

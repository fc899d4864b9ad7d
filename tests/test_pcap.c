/*
 * test_pcap.c: the capture-file writer and reader (drivers/pcapfile.c).
 * Round trip, tcpdump's own checksum verdict as a second opinion, and
 * hand-built captures with other link types, non-UDP traffic, VLAN tags,
 * fragments, truncation and corrupt headers.
 */
#include <check.h>
#include <errno.h>
#include <pcap/pcap.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <arpa/inet.h>
#include <math.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <time.h>

#include "drivers/dtrack.h"
#include "drivers/pcapfile.h"
#include "drivers/tracker.h"

#define IP(a, b, c, d) ((uint32_t)(a) << 24 | (uint32_t)(b) << 16 | (uint32_t)(c) << 8 | (d))

static char path[64];

static void setup(void)
{
	snprintf(path, sizeof(path), "/tmp/test_pcap.%d.pcap", (int)getpid());
}

static void teardown(void)
{
	unlink(path);
}

START_TEST(round_trip)
{
	char err[256];
	pcapw *w = pcapw_open(path, err, sizeof(err));
	static char big[60000];

	ck_assert_ptr_nonnull(w);
	for (size_t i = 0; i < sizeof(big); i++) {
		big[i] = (char)('a' + i % 26);
	}
	for (int i = 0; i < 100; i++) {
		char msg[64];
		struct timespec ts = {1765497600 + i, 123456789};
		int n = snprintf(msg, sizeof(msg), "fr %d\r\n", i);
		ck_assert_int_eq(pcapw_write_udp(w, &ts, IP(192, 168, 0, 1), 40000,
		                                 IP(239, 1, 2, 3), 5000, msg, (size_t)n),
		                 0);
	}
	struct timespec t0 = {5, 0};
	ck_assert_int_eq(pcapw_write_udp(w, &t0, 1, 2, 3, 4, big, sizeof(big)), 0);
	ck_assert_int_eq(pcapw_write_udp(w, &t0, 1, 2, 3, 4, "", 0), 0);
	ck_assert_int_eq(pcapw_write_udp(w, &t0, 1, 2, 3, 4, big, 65508), -EMSGSIZE);
	ck_assert_int_eq(pcapw_close(w), 0);

	pcapr *r = pcapr_open(path, err, sizeof(err));
	struct pcap_udp u;
	ck_assert_ptr_nonnull(r);
	for (int i = 0; i < 100; i++) {
		char msg[64];
		int n = snprintf(msg, sizeof(msg), "fr %d\r\n", i);
		ck_assert_int_eq(pcapr_next_udp(r, &u), 1);
		ck_assert_int_eq(u.ts.tv_sec, 1765497600 + i);
		ck_assert_int_eq(u.ts.tv_nsec, 123456000); /* microseconds, as tcpdump -w */
		ck_assert_uint_eq(u.src_ip, IP(192, 168, 0, 1));
		ck_assert_uint_eq(u.dst_ip, IP(239, 1, 2, 3));
		ck_assert_uint_eq(u.sport, 40000);
		ck_assert_uint_eq(u.dport, 5000);
		ck_assert_uint_eq(u.len, (size_t)n);
		ck_assert(memcmp(u.payload, msg, (size_t)n) == 0);
	}
	ck_assert_int_eq(pcapr_next_udp(r, &u), 1);
	ck_assert_uint_eq(u.len, sizeof(big));
	ck_assert(memcmp(u.payload, big, sizeof(big)) == 0);
	ck_assert_int_eq(pcapr_next_udp(r, &u), 1);
	ck_assert_uint_eq(u.len, 0);
	ck_assert_int_eq(pcapr_next_udp(r, &u), 0);
	ck_assert_uint_eq(pcapr_skipped(r), 0);
	pcapr_close(r);
}
END_TEST

/* tcpdump -vv verifies the IP and UDP checksums we computed. */
START_TEST(tcpdump_agrees)
{
	char err[256], cmd[256], line[512];
	pcapw *w = pcapw_open(path, err, sizeof(err));
	int good = 0, n = 0;

	ck_assert_ptr_nonnull(w);
	for (int i = 0; i < 20; i++) {
		char msg[32];
		struct timespec ts = {1000 + i, 0};
		int len = snprintf(msg, sizeof(msg), "fr %d\r\nts %d.5\r\n", i, i);
		ck_assert_int_eq(pcapw_write_udp(w, &ts, IP(10, 0, 0, 7), 5001, IP(10, 0, 0, 9),
		                                 5000, msg, (size_t)len - (size_t)(i % 2)),
		                 0);
	}
	ck_assert_int_eq(pcapw_close(w), 0);
	snprintf(cmd, sizeof(cmd), "tcpdump -nn -vv -r %s 2>/dev/null", path);
	FILE *p = popen(cmd, "r");
	ck_assert_ptr_nonnull(p);
	while (fgets(line, sizeof(line), p)) {
		n += strstr(line, "10.0.0.7.5001 > 10.0.0.9.5000") != NULL;
		good += strstr(line, "[udp sum ok]") != NULL;
		ck_assert_msg(strstr(line, "bad") == NULL, "tcpdump: %s", line);
	}
	ck_assert_int_eq(pclose(p), 0);
	ck_assert_int_eq(n, 20);
	ck_assert_int_eq(good, 20);
}
END_TEST

/* Writes raw link-layer frames with a given DLT. */
static void write_raw(int dlt, const uint8_t *const *pk, const size_t *len, int n)
{
	pcap_t *d = pcap_open_dead(dlt, 65535);
	pcap_dumper_t *dump = pcap_dump_open(d, path);
	ck_assert_ptr_nonnull(dump);
	for (int i = 0; i < n; i++) {
		struct pcap_pkthdr h = {{i, 0}, (bpf_u_int32)len[i], (bpf_u_int32)len[i]};
		pcap_dump((u_char *)dump, &h, pk[i]);
	}
	pcap_dump_close(dump);
	pcap_close(d);
}

static uint16_t csum(const uint8_t *p, size_t n)
{
	uint32_t s = 0;
	for (size_t i = 0; i + 1 < n; i += 2) {
		s += (uint32_t)(p[i] << 8 | p[i + 1]);
	}
	while (s >> 16) {
		s = (s & 0xffff) + (s >> 16);
	}
	return (uint16_t)~s;
}

/* An IPv4 header at ip for proto, total length tot, fragment field frag. */
static void ipv4(uint8_t *ip, int proto, int tot, int id, int frag)
{
	memset(ip, 0, 20);
	ip[0] = 0x45;
	ip[2] = (uint8_t)(tot >> 8);
	ip[3] = (uint8_t)tot;
	ip[4] = (uint8_t)(id >> 8);
	ip[5] = (uint8_t)id;
	ip[6] = (uint8_t)(frag >> 8);
	ip[7] = (uint8_t)frag;
	ip[8] = 64;
	ip[9] = (uint8_t)proto;
	ip[12] = 10, ip[15] = 1, ip[16] = 10, ip[19] = 2;
	uint16_t c = csum(ip, 20);
	ip[10] = (uint8_t)(c >> 8);
	ip[11] = (uint8_t)c;
}

static void udp(uint8_t *u, int len)
{
	memset(u, 0, 8);
	u[0] = 0x13, u[1] = 0x88, u[2] = 0x13, u[3] = 0x89;
	u[4] = (uint8_t)((8 + len) >> 8);
	u[5] = (uint8_t)(8 + len);
}

START_TEST(ethernet_mixed_traffic)
{
	static uint8_t arp[42], tcp[54], vlan[18 + 28 + 4], good[14 + 28 + 5], trunc[14 + 28 + 5],
	    badsum[14 + 28 + 5], f1[14 + 20 + 16], f2[14 + 20 + 8];
	const uint8_t eth_ip[14] = {[12] = 0x08, [13] = 0x00};
	char err[256];
	struct pcap_udp u;

	memcpy(arp, eth_ip, 14);
	arp[12] = 0x08, arp[13] = 0x06;
	memcpy(tcp, eth_ip, 14);
	ipv4(tcp + 14, 6, 40, 1, 0);
	memcpy(vlan, eth_ip, 14);
	vlan[12] = 0x81, vlan[13] = 0x00, vlan[16] = 0x08, vlan[17] = 0x00;
	ipv4(vlan + 18, 17, 32, 2, 0x4000);
	udp(vlan + 38, 4);
	memcpy(vlan + 46, "vlan", 4);
	memcpy(good, eth_ip, 14);
	ipv4(good + 14, 17, 33, 3, 0);
	udp(good + 34, 5);
	memcpy(good + 42, "hello", 5);
	memcpy(trunc, good, sizeof(good));
	ipv4(trunc + 14, 17, 60, 4, 0); /* says 60 bytes, 33 captured */
	memcpy(badsum, good, sizeof(good));
	badsum[14 + 10] ^= 0xff;
	/* "fragmented" UDP datagram of 16 payload bytes: 16 + 8 in two pieces */
	memcpy(f1, eth_ip, 14);
	ipv4(f1 + 14, 17, 36, 9, 0x2000);
	udp(f1 + 34, 16);
	memcpy(f1 + 42, "ABCDEFGH", 8);
	memcpy(f2, eth_ip, 14);
	ipv4(f2 + 14, 17, 28, 9, 2); /* offset 2 units = 16 bytes */
	memcpy(f2 + 34, "IJKLMNOP", 8);
	const uint8_t *pk[] = {arp, tcp, vlan, good, trunc, badsum, f2, f1};
	const size_t len[] = {sizeof(arp),   sizeof(tcp),    sizeof(vlan), sizeof(good),
	                      sizeof(trunc), sizeof(badsum), sizeof(f2),   sizeof(f1)};
	write_raw(DLT_EN10MB, pk, len, 8);

	pcapr *r = pcapr_open(path, err, sizeof(err));
	ck_assert_ptr_nonnull(r);
	ck_assert_int_eq(pcapr_next_udp(r, &u), 1); /* ARP, TCP skipped */
	ck_assert_uint_eq(pcapr_skipped(r), 2);
	ck_assert_uint_eq(u.len, 4);
	ck_assert(memcmp(u.payload, "vlan", 4) == 0);
	ck_assert_int_eq(pcapr_next_udp(r, &u), 1);
	ck_assert(memcmp(u.payload, "hello", 5) == 0);
	ck_assert_uint_eq(u.sport, 5000);
	ck_assert_uint_eq(u.dport, 5001);
	ck_assert_int_eq(pcapr_next_udp(r, &u), -EBADMSG); /* truncated */
	ck_assert_int_eq(pcapr_next_udp(r, &u), -EBADMSG); /* bad IP checksum */
	ck_assert_int_eq(pcapr_next_udp(r, &u), 1);        /* fragments, last one first */
	ck_assert_uint_eq(u.len, 16);
	ck_assert(memcmp(u.payload, "ABCDEFGHIJKLMNOP", 16) == 0);
	ck_assert_int_eq(pcapr_next_udp(r, &u), 0);
	ck_assert_uint_eq(pcapr_skipped(r), 4);
	pcapr_close(r);
}
END_TEST

START_TEST(linux_cooked_and_raw)
{
	static uint8_t sll[16 + 28 + 2], sll2[20 + 28 + 2], raw[28 + 2];
	const int dlt[] = {DLT_LINUX_SLL, 276 /* LINUX_SLL2 */, DLT_RAW};
	uint8_t *pk[] = {sll, sll2, raw};
	const size_t len[] = {sizeof(sll), sizeof(sll2), sizeof(raw)};
	const size_t hl[] = {16, 20, 0};
	char err[256];

	sll[14] = 0x08;
	sll2[0] = 0x08;
	for (int i = 0; i < 3; i++) {
		struct pcap_udp u;
		ipv4(pk[i] + hl[i], 17, 30, 1, 0);
		udp(pk[i] + hl[i] + 20, 2);
		memcpy(pk[i] + hl[i] + 28, "ok", 2);
		write_raw(dlt[i], (const uint8_t *const *)&pk[i], &len[i], 1);
		pcapr *r = pcapr_open(path, err, sizeof(err));
		ck_assert_ptr_nonnull(r);
		ck_assert_int_eq(pcapr_next_udp(r, &u), 1);
		ck_assert(memcmp(u.payload, "ok", 2) == 0);
		ck_assert_int_eq(pcapr_next_udp(r, &u), 0);
		pcapr_close(r);
	}
}
END_TEST

START_TEST(broken_files)
{
	char err[256] = "";
	FILE *f;

	ck_assert_ptr_null(pcapr_open("/nonexistent/x.pcap", err, sizeof(err)));
	ck_assert(strlen(err) > 0);
	f = fopen(path, "w");
	fputs("this is not a capture file at all, no magic number\n", f);
	fclose(f);
	ck_assert_ptr_null(pcapr_open(path, err, sizeof(err)));
	ck_assert_ptr_null(pcapw_open("/nonexistent/dir/x.pcap", err, sizeof(err)));

	/* a record cut in the middle: the reader says -EIO, not a crash */
	pcapw *w = pcapw_open(path, err, sizeof(err));
	struct timespec ts = {1, 0};
	ck_assert_int_eq(pcapw_write_udp(w, &ts, 1, 2, 3, 4, "abcdefgh", 8), 0);
	ck_assert_int_eq(pcapw_write_udp(w, &ts, 1, 2, 3, 4, "abcdefgh", 8), 0);
	ck_assert_int_eq(pcapw_close(w), 0);
	ck_assert_int_eq(truncate(path, 24 + 16 + 50 + 16 + 20), 0);
	pcapr *r = pcapr_open(path, err, sizeof(err));
	struct pcap_udp u;
	ck_assert_ptr_nonnull(r);
	ck_assert_int_eq(pcapr_next_udp(r, &u), 1);
	ck_assert_int_eq(pcapr_next_udp(r, &u), -EIO);
	pcapr_close(r);
	pcapr_close(NULL);
	ck_assert_int_eq(pcapw_close(NULL), 0);
}
END_TEST

/* Scheduling slack on a loaded 2-core CI machine: the feeder sleeps to absolute
 * deadlines, so only the wake-up latency of the last datagram and of the
 * reading loop adds to these. */
#define SLACK_NS 500000000LL
#define SLACK_S 0.25
#define STREAM_HZ 300
#define STREAM_N 300

static int64_t mono_ns(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/* A 1 s, 300 Hz recording crossing midnight, one body moving along x. */
static void write_stream(void)
{
	char err[256], dg[2048];
	pcapw *w = pcapw_open(path, err, sizeof(err));
	struct dtrack_frame f;

	ck_assert_ptr_nonnull(w);
	for (int i = 0; i < STREAM_N; i++) {
		dtrack_frame_init(&f);
		f.has_fr = 1;
		f.frame = 5000 + (uint32_t)i;
		f.has_ts = 1;
		f.ts = fmod(86399.5 + (double)i / STREAM_HZ, 86400.0);
		f.n_bodies = 1;
		f.bodies[0].quality = 1.0;
		f.bodies[0].pos_mm[0] = i;
		f.bodies[0].R[0] = f.bodies[0].R[4] = f.bodies[0].R[8] = 1.0;
		int n = dtrack_format(&f, dg, sizeof(dg));
		ck_assert_int_gt(n, 0);
		/* capture times: 1 ms behind the tracker clock plus jitter */
		int64_t ns = 1765583999500000000LL + (int64_t)i * 1000000000LL / STREAM_HZ +
		             1000000 + (i % 7) * 100000;
		struct timespec ts = {ns / 1000000000LL, ns % 1000000000LL};
		ck_assert_int_eq(pcapw_write_udp(w, &ts, IP(192, 168, 1, 2), 50105,
		                                 IP(192, 168, 1, 9), 5000, dg, (size_t)n),
		                 0);
	}
	ck_assert_int_eq(pcapw_close(w), 0);
}

/* Walks the records of the capture at path: the file offset of record k. */
static long record_offset(int k)
{
	FILE *f = fopen(path, "rb");
	long off = 24;
	ck_assert_ptr_nonnull(f);
	for (int i = 0; i < k; i++) {
		uint8_t h[16];
		ck_assert_int_eq(fseek(f, off, SEEK_SET), 0);
		ck_assert_int_eq(fread(h, 1, 16, f), 16);
		off += 16 + (long)(h[8] | h[9] << 8 | h[10] << 16 | (uint32_t)h[11] << 24);
	}
	fclose(f);
	return off;
}

START_TEST(cut_recording_read_alike)
{
	/* one recording cut inside record CUT: the offline decoder (decode-tracker
	 * and calibrate) and the daemon's paced sender (the pcap backend) both read
	 * the CUT datagrams before the cut, and the decoder says it was cut */
	enum { CUT = 150 };
	char err[256] = "";
	struct trk_decode_summary s;
	write_stream();
	ck_assert_int_eq(truncate(path, record_offset(CUT) + 16 + 7), 0);
	ck_assert_int_eq(trk_decode_each(path, -1, NULL, NULL, &s, err, sizeof(err)), 0);
	ck_assert_int_eq(s.truncated, 1);
	ck_assert_uint_eq(s.datagrams, CUT);
	ck_assert_uint_eq(s.poses, CUT);

	int rx = socket(AF_INET, SOCK_DGRAM, 0), tx = socket(AF_INET, SOCK_DGRAM, 0);
	struct sockaddr_in sa = {.sin_family = AF_INET, .sin_addr.s_addr = htonl(INADDR_LOOPBACK)};
	socklen_t sl = sizeof(sa);
	int big = 1 << 20;
	setsockopt(rx, SOL_SOCKET, SO_RCVBUF, &big, sizeof(big));
	ck_assert_int_eq(bind(rx, (struct sockaddr *)&sa, sizeof(sa)), 0);
	ck_assert_int_eq(getsockname(rx, (struct sockaddr *)&sa, &sl), 0);
	ck_assert_int_eq(connect(tx, (struct sockaddr *)&sa, sizeof(sa)), 0);
	unsigned long sent = 0;
	/* the cut ends the sender's stream (-EIO after what it read) */
	ck_assert_int_eq(trk_replay(path, tx, 1e6, NULL, &sent), -EIO);
	ck_assert_uint_eq(sent, CUT);
	close(rx);
	close(tx);
}
END_TEST

START_TEST(unsupported_link_type_named)
{
	/* 802.11 frames: every packet would be skipped; the decoder says why */
	static const uint8_t frame[40] = {0x08, 0x02};
	const uint8_t *pk[1] = {frame};
	size_t len[1] = {sizeof(frame)};
	char err[256] = "";
	struct trk_decode_summary s;
	write_raw(DLT_IEEE802_11, pk, len, 1);
	ck_assert_int_eq(pcapr_link_supported(DLT_IEEE802_11), 0);
	ck_assert_int_eq(pcapr_link_supported(DLT_EN10MB), 1);
	ck_assert_int_eq(trk_decode_each(path, -1, NULL, NULL, &s, err, sizeof(err)),
	                 -EPROTONOSUPPORT);
	ck_assert_msg(strstr(err, "link type 105 (IEEE802_11) is not supported") != NULL, "%s",
	              err);
}
END_TEST

START_TEST(pcap_backend_recorded_timeline)
{
	struct trk_config cfg = {.body = 0};
	struct trk *t = NULL;
	static struct trk_sample s[STREAM_N + 1];
	struct trk_stats st;
	char spec[96];
	size_t got = 0;

	write_stream();
	snprintf(spec, sizeof(spec), "pcap:%s", path);
	ck_assert_int_eq(trk_open("pcap:/nonexistent.pcap", &cfg, &t), -ENOENT);
	int64_t start = mono_ns();
	ck_assert_int_eq(trk_open(spec, &cfg, &t), 0);
	for (;;) {
		struct pollfd pfd = {trk_fd(t), POLLIN, 0};
		size_t k = 0;
		poll(&pfd, 1, 20);
		ck_assert_int_eq(trk_read(t, s + got, STREAM_N + 1 - got, &k), 0);
		got += k;
		trk_stats(t, &st);
		if (st.eof || mono_ns() - start > 5000000000LL) {
			break;
		}
	}
	int64_t elapsed = mono_ns() - start;
	ck_assert(st.eof);
	ck_assert_uint_eq(got, STREAM_N);
	ck_assert_uint_eq(st.bad, 0);
	ck_assert_uint_eq(st.map_resets, 0);
	/* the recording spans (N-1)/300 s; served at that pace */
	ck_assert_int_ge(elapsed, (STREAM_N - 1) * 1000000000LL / STREAM_HZ);
	ck_assert_int_le(elapsed, (STREAM_N - 1) * 1000000000LL / STREAM_HZ + SLACK_NS);
	for (size_t i = 0; i < got; i++) {
		ck_assert_uint_eq(s[i].frame, 5000 + i);
		ck_assert_double_eq_tol(s[i].tracker_ts, 86399.5 + (double)i / STREAM_HZ, 1e-6);
		ck_assert_double_eq_tol(s[i].p[0], i / 1000.0, 1e-12);
		ck_assert_int_le(s[i].mapped_mono_ns, s[i].mono_ns + 1000);
	}
	/* receive spacing follows the recording: first to last as recorded */
	double span = (s[got - 1].mono_ns - s[0].mono_ns) / 1e9;
	ck_assert_double_eq_tol(span, (STREAM_N - 1.0) / STREAM_HZ, SLACK_S);
	trk_close(t);
}
END_TEST

START_TEST(replay_speed_and_stop)
{
	int sv[2];
	unsigned long sent = 0;
	volatile int stop = 0;
	char buf[4096];

	write_stream();
	/* loopback UDP (a full AF_UNIX queue would block the sender) */
	struct sockaddr_in sa = {.sin_family = AF_INET, .sin_addr.s_addr = htonl(0x7f000001)};
	socklen_t sl = sizeof(sa);
	sv[1] = socket(AF_INET, SOCK_DGRAM, 0);
	ck_assert_int_eq(bind(sv[1], (struct sockaddr *)&sa, sizeof(sa)), 0);
	ck_assert_int_eq(getsockname(sv[1], (struct sockaddr *)&sa, &sl), 0);
	sv[0] = socket(AF_INET, SOCK_DGRAM, 0);
	ck_assert_int_eq(connect(sv[0], (struct sockaddr *)&sa, sizeof(sa)), 0);
	int64_t t0 = mono_ns();
	ck_assert_int_eq(trk_replay(path, sv[0], 4.0, &stop, &sent), 0);
	int64_t dt = mono_ns() - t0;
	ck_assert_uint_eq(sent, STREAM_N);
	ck_assert_int_ge(dt, (STREAM_N - 1) * 1000000000LL / STREAM_HZ / 4);
	ck_assert_int_le(dt, (STREAM_N - 1) * 1000000000LL / STREAM_HZ / 4 + SLACK_NS);
	ssize_t n = recv(sv[1], buf, sizeof(buf), MSG_DONTWAIT);
	ck_assert_int_gt(n, 0);
	ck_assert(strncmp(buf, "fr 5000\r\n", 9) == 0);
	stop = 1;
	ck_assert_int_eq(trk_replay(path, sv[0], 1.0, &stop, &sent), 0);
	ck_assert_uint_eq(sent, 0);
	ck_assert_int_eq(trk_replay("/nonexistent", sv[0], 1.0, NULL, &sent), -EIO);
	close(sv[0]);
	close(sv[1]);
}
END_TEST

/* `handeye replay` over real UDP into the live dtrack backend (if the tool is built). */
START_TEST(replay_cli_into_udp_backend)
{
	char bin[256];
	snprintf(bin, sizeof(bin), "%s/bin/handeye", getenv("B") ? getenv("B") : "build");
	struct sockaddr_in sa = {.sin_family = AF_INET, .sin_addr.s_addr = htonl(0x7f000001)};
	socklen_t sl = sizeof(sa);
	static struct trk_sample s[400];
	struct trk_stats st;
	char cmd[1024];
	size_t got = 0;

	ck_assert_msg(access(bin, X_OK) == 0, "%s not built (make all, which make test runs first)",
	              bin);
	int probe = socket(AF_INET, SOCK_DGRAM, 0);
	ck_assert_int_eq(bind(probe, (struct sockaddr *)&sa, sizeof(sa)), 0);
	ck_assert_int_eq(getsockname(probe, (struct sockaddr *)&sa, &sl), 0);
	close(probe);
	struct trk_config cfg = {.port = ntohs(sa.sin_port), .body = 0};
	struct trk *t = NULL;
	ck_assert_int_eq(trk_open("dtrack", &cfg, &t), 0);
	snprintf(cmd, sizeof(cmd),
	         "%s replay tests/data/dtrack_session.pcap --to 127.0.0.1:%d --speed 4", bin,
	         cfg.port);
	FILE *p = popen(cmd, "r");
	int64_t end = mono_ns() + 5000000000LL;
	while (mono_ns() < end && got < 289) {
		struct pollfd pfd = {trk_fd(t), POLLIN, 0};
		size_t k = 0;
		poll(&pfd, 1, 50);
		ck_assert_int_eq(trk_read(t, s + got, 400 - got, &k), 0);
		got += k;
	}
	char line[512] = "";
	ck_assert_ptr_nonnull(fgets(line, sizeof(line), p));
	ck_assert_int_eq(pclose(p), 0);
	ck_assert(strstr(line, "\"sent\": 301") != NULL);
	trk_stats(t, &st);
	trk_close(t);
	/* live: 301 datagrams, 1 malformed, 1 duplicate, 10 without body 0; the
	 * repeated ts of frame 200 is a distinct frame and is delivered */
	ck_assert_uint_eq(st.datagrams, 301);
	ck_assert_uint_eq(st.bad, 1);
	ck_assert_uint_eq(st.duplicates, 1);
	ck_assert_uint_eq(st.no_body, 10);
	ck_assert_uint_eq(got, 289);
	ck_assert_double_eq_tol(s[288].tracker_ts, 86400.493333, 1e-6);
	/* recorded spacing / 4: 2 s of stream in about 0.5 s */
	double span = (s[288].mono_ns - s[0].mono_ns) / 1e9;
	ck_assert_double_eq_tol(span, (86400.493333 - 86398.5) / 4, SLACK_S);
}
END_TEST

int main(void)
{
	Suite *s = suite_create("pcap");
	TCase *tc = tcase_create("pcapfile");
	int nf;

	tcase_add_checked_fixture(tc, setup, teardown);
	tcase_add_test(tc, round_trip);
	tcase_add_test(tc, tcpdump_agrees);
	tcase_add_test(tc, ethernet_mixed_traffic);
	tcase_add_test(tc, linux_cooked_and_raw);
	tcase_add_test(tc, broken_files);
	tcase_add_test(tc, cut_recording_read_alike);
	tcase_add_test(tc, unsupported_link_type_named);
	tcase_add_test(tc, pcap_backend_recorded_timeline);
	tcase_add_test(tc, replay_speed_and_stop);
	tcase_add_test(tc, replay_cli_into_udp_backend);
	suite_add_tcase(s, tc);
	SRunner *sr = srunner_create(s);
	srunner_set_fork_status(sr, CK_FORK);
	srunner_run_all(sr, CK_NORMAL);
	nf = srunner_ntests_failed(sr);
	srunner_free(sr);
	return nf == 0 ? 0 : 1;
}

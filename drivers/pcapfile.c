/*
 * pcapfile.c: UDP datagrams in libpcap capture files (see pcapfile.h).
 *
 * Writing: pcap_open_dead(DLT_EN10MB) + pcap_dump_open, each datagram with a
 * hand-built Ethernet II / IPv4 (header checksum) / UDP (checksum over the
 * pseudo-header) frame, as tcpdump would capture it on the receiving host.
 *
 * Reading: pcap_open_offline with nanosecond precision; Ethernet (with
 * 802.1Q tags), Linux cooked (SLL, SLL2), raw IPv4 and BSD loopback link
 * types. Packets that are not IPv4/UDP (ARP, IPv6, TCP...) are skipped and
 * counted; a truncated or inconsistent IPv4/UDP packet, or one whose IP header
 * checksum is wrong, is returned as -EBADMSG (and counted). UDP checksums are
 * not verified: a capture taken on the sender shows them unfilled when the
 * NIC offloads them. IPv4 fragments are reassembled (one datagram at a time,
 * in any order, as tcpdump sees a DTrack frame larger than the MTU).
 */
#include <errno.h>
#include <pcap/pcap.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "drivers/pcapfile.h"

#define ETH_HLEN 14
#define ETH_P_IPV4 0x0800
#define ETH_P_VLAN 0x8100
#define ETH_P_QINQ 0x88a8
#define VLAN_HLEN 4
#define SLL_HLEN 16
#define SLL2_HLEN 20
#define NULL_HLEN 4
#define BSD_AF_INET 2
#define IPV4_HLEN 20
#define IPV4_MIN_IHL 5
#define IP_PROTO_UDP 17
#define IP_DEFAULT_TTL 64
#define IP_FLAG_DF 0x4000
#define IP_FLAG_MF 0x2000
#define IP_FRAG_MASK 0x1fff
#define IP_FRAG_UNIT 8
#define UDP_HLEN 8
#define IP_MAX_LEN 65535
#define UDP_MAX_PAYLOAD (IP_MAX_LEN - IPV4_HLEN - UDP_HLEN)
/* Header field offsets (RFC 894, RFC 791, RFC 768, libpcap's SLL/SLL2). */
#define ETH_OFF_SRC 6
#define ETH_OFF_TYPE 12
#define MAC_LEN 6
#define IP_OFF_TOTLEN 2
#define IP_OFF_ID 4
#define IP_OFF_FRAG 6
#define IP_OFF_TTL 8
#define IP_OFF_PROTO 9
#define IP_OFF_CSUM 10
#define IP_OFF_SRC 12
#define IP_OFF_DST 16
#define IP_ADDRS_LEN 8
#define IP_IHL_MASK 0x0f
#define IP_VERSION_4 0x40
#define IP_WORD 4
#define UDP_OFF_DPORT 2
#define UDP_OFF_LEN 4
#define UDP_OFF_CSUM 6
#define UDP_CSUM_NONE_AS 0xffff /* a computed 0 is sent as 0xffff: 0 means "none" */
#define PSEUDO_LEN 12
#define PSEUDO_OFF_ZERO 8
#define PSEUDO_OFF_PROTO 9
#define PSEUDO_OFF_LEN 10
#define SLL_OFF_PROTO 14
#define SLL2_OFF_PROTO 0
#define SNAPLEN 262144 /* tcpdump's default snapshot length */
#define NS_PER_US 1000
#define LINKTYPE_LINUX_SLL2 276
#ifndef DLT_LINUX_SLL2
#define DLT_LINUX_SLL2 LINKTYPE_LINUX_SLL2
#endif

struct pcapw {
	pcap_t *dead;
	pcap_dumper_t *dump;
	uint16_t ip_id;
	int failed;
	uint8_t frame[ETH_HLEN + IP_MAX_LEN];
};

/* One IPv4 datagram being reassembled from fragments. */
struct reasm {
	int active;
	uint32_t src, dst;
	uint16_t id;
	size_t covered; /* payload bytes received so far */
	size_t total;   /* payload length once the last fragment is seen, else 0 */
	uint8_t data[IP_MAX_LEN];
};

struct pcapr {
	pcap_t *p;
	int link;
	unsigned long skipped;
	struct reasm ra;
};

static uint16_t get16(const uint8_t *p)
{
	return (uint16_t)(p[0] << 8 | p[1]);
}

static uint32_t get32(const uint8_t *p)
{
	return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3];
}

static void put16(uint8_t *p, uint16_t v)
{
	p[0] = (uint8_t)(v >> 8);
	p[1] = (uint8_t)v;
}

static void put32(uint8_t *p, uint32_t v)
{
	put16(p, (uint16_t)(v >> 16));
	put16(p + 2, (uint16_t)v);
}

/* Ones'-complement sum of len bytes (RFC 1071), folded later. */
static uint32_t csum_add(uint32_t sum, const uint8_t *p, size_t len)
{
	for (size_t i = 0; i + 1 < len; i += 2) {
		sum += get16(p + i);
	}
	if (len & 1) {
		sum += (uint32_t)p[len - 1] << 8;
	}
	return sum;
}

static uint16_t csum_fold(uint32_t sum)
{
	while (sum >> 16) {
		sum = (sum & 0xffff) + (sum >> 16);
	}
	return (uint16_t)~sum;
}

pcapw *pcapw_open(const char *path, char *err, size_t errlen)
{
	pcapw *w = calloc(1, sizeof(*w));

	if (w == NULL) {
		snprintf(err, errlen, "%s: out of memory", path);
		return NULL;
	}
	w->dead = pcap_open_dead(DLT_EN10MB, SNAPLEN);
	if (w->dead == NULL) {
		snprintf(err, errlen, "%s: pcap_open_dead failed", path);
		goto fail;
	}
	w->dump = pcap_dump_open(w->dead, path);
	if (w->dump == NULL) {
		snprintf(err, errlen, "%s: %s", path, pcap_geterr(w->dead));
		goto fail;
	}
	return w;
fail:
	if (w->dead != NULL) {
		pcap_close(w->dead);
	}
	free(w);
	return NULL;
}

/* Ethernet header: multicast groups map to 01:00:5e + low 23 bits (RFC 1112). */
static void build_eth(uint8_t *f, uint32_t src_ip, uint32_t dst_ip)
{
	static const uint8_t src_mac[6] = {0x02, 0x00, 0x00, 0x00, 0x00, 0x01};
	static const uint8_t dst_mac[6] = {0x02, 0x00, 0x00, 0x00, 0x00, 0x02};

	if ((dst_ip >> 28) == 0xe) {
		uint8_t m[6] = {0x01,
		                0x00,
		                0x5e,
		                (uint8_t)(dst_ip >> 16 & 0x7f),
		                (uint8_t)(dst_ip >> 8),
		                (uint8_t)dst_ip};
		memcpy(f, m, MAC_LEN);
	} else {
		memcpy(f, dst_mac, MAC_LEN);
	}
	memcpy(f + ETH_OFF_SRC, src_mac, MAC_LEN);
	(void)src_ip;
	put16(f + ETH_OFF_TYPE, ETH_P_IPV4);
}

/* IPv4 + UDP headers in front of len payload bytes at ip + 28. */
static void build_ip_udp(uint8_t *ip, uint16_t id, uint32_t src_ip, uint16_t sport, uint32_t dst_ip,
                         uint16_t dport, size_t len)
{
	uint8_t *udp = ip + IPV4_HLEN;
	uint8_t pseudo[PSEUDO_LEN];
	uint16_t ulen = (uint16_t)(UDP_HLEN + len), sum;

	memset(ip, 0, IPV4_HLEN);
	ip[0] = IP_VERSION_4 | IPV4_MIN_IHL;
	put16(ip + IP_OFF_TOTLEN, (uint16_t)(IPV4_HLEN + ulen));
	put16(ip + IP_OFF_ID, id);
	put16(ip + IP_OFF_FRAG, IP_FLAG_DF);
	ip[IP_OFF_TTL] = IP_DEFAULT_TTL;
	ip[IP_OFF_PROTO] = IP_PROTO_UDP;
	put32(ip + IP_OFF_SRC, src_ip);
	put32(ip + IP_OFF_DST, dst_ip);
	put16(ip + IP_OFF_CSUM, csum_fold(csum_add(0, ip, IPV4_HLEN)));

	put16(udp, sport);
	put16(udp + UDP_OFF_DPORT, dport);
	put16(udp + UDP_OFF_LEN, ulen);
	put16(udp + UDP_OFF_CSUM, 0);
	memcpy(pseudo, ip + IP_OFF_SRC, IP_ADDRS_LEN);
	pseudo[PSEUDO_OFF_ZERO] = 0;
	pseudo[PSEUDO_OFF_PROTO] = IP_PROTO_UDP;
	put16(pseudo + PSEUDO_OFF_LEN, ulen);
	sum = csum_fold(csum_add(csum_add(0, pseudo, sizeof(pseudo)), udp, ulen));
	put16(udp + UDP_OFF_CSUM, sum == 0 ? UDP_CSUM_NONE_AS : sum);
}

int pcapw_write_udp(pcapw *w, const struct timespec *ts, uint32_t src_ip, uint16_t sport,
                    uint32_t dst_ip, uint16_t dport, const void *payload, size_t len)
{
	struct pcap_pkthdr h;
	size_t total = ETH_HLEN + IPV4_HLEN + UDP_HLEN + len;

	if (w == NULL || ts == NULL || (payload == NULL && len > 0)) {
		return -EINVAL;
	}
	if (len > UDP_MAX_PAYLOAD) {
		return -EMSGSIZE;
	}
	build_eth(w->frame, src_ip, dst_ip);
	if (len > 0) {
		memcpy(w->frame + ETH_HLEN + IPV4_HLEN + UDP_HLEN, payload, len);
	}
	build_ip_udp(w->frame + ETH_HLEN, w->ip_id++, src_ip, sport, dst_ip, dport, len);
	h.ts.tv_sec = ts->tv_sec;
	h.ts.tv_usec = ts->tv_nsec / NS_PER_US;
	h.caplen = (bpf_u_int32)total;
	h.len = (bpf_u_int32)total;
	pcap_dump((u_char *)w->dump, &h, w->frame);
	if (ferror(pcap_dump_file(w->dump))) {
		w->failed = 1;
		return -EIO;
	}
	return 0;
}

int pcapw_close(pcapw *w)
{
	int r = 0;

	if (w == NULL) {
		return 0;
	}
	if (w->dump != NULL) {
		if (pcap_dump_flush(w->dump) < 0 || ferror(pcap_dump_file(w->dump))) {
			r = -EIO;
		}
		pcap_dump_close(w->dump);
	}
	if (w->dead != NULL) {
		pcap_close(w->dead);
	}
	if (w->failed) {
		r = -EIO;
	}
	free(w);
	return r;
}

pcapr *pcapr_open(const char *path, char *err, size_t errlen)
{
	char perr[PCAP_ERRBUF_SIZE] = "";
	pcapr *r = calloc(1, sizeof(*r));

	if (r == NULL) {
		snprintf(err, errlen, "%s: out of memory", path);
		return NULL;
	}
	r->p = pcap_open_offline_with_tstamp_precision(path, PCAP_TSTAMP_PRECISION_NANO, perr);
	if (r->p == NULL) {
		snprintf(err, errlen, "%s", perr);
		free(r);
		return NULL;
	}
	r->link = pcap_datalink(r->p);
	return r;
}

/*
 * Finds the IPv4 header in a link-layer frame: 1 and *ret_off, 0 if the
 * frame carries something else (or a link type we do not know).
 */
static int link_ipv4(int link, const uint8_t *d, size_t n, size_t *ret_off)
{
	size_t off;

	switch (link) {
	case DLT_EN10MB:
		off = ETH_HLEN;
		if (n < off) {
			return 0;
		}
		while ((get16(d + off - 2) == ETH_P_VLAN || get16(d + off - 2) == ETH_P_QINQ) &&
		       n >= off + VLAN_HLEN) {
			off += VLAN_HLEN;
		}
		if (get16(d + off - 2) != ETH_P_IPV4) {
			return 0;
		}
		break;
	case DLT_LINUX_SLL:
		off = SLL_HLEN;
		if (n < off || get16(d + SLL_OFF_PROTO) != ETH_P_IPV4) {
			return 0;
		}
		break;
	case DLT_LINUX_SLL2:
		off = SLL2_HLEN;
		if (n < off || get16(d + SLL2_OFF_PROTO) != ETH_P_IPV4) {
			return 0;
		}
		break;
	case DLT_NULL:
	case DLT_LOOP:
		off = NULL_HLEN;
		/* the family is in the capturing host's byte order (DLT_NULL) or big-endian */
		if (n < off || (get32(d) != BSD_AF_INET && d[0] != BSD_AF_INET)) {
			return 0;
		}
		break;
	case DLT_RAW:
	case DLT_IPV4:
		off = 0;
		break;
	default:
		return 0;
	}
	if (n <= off || (d[off] >> 4) != 4) {
		return 0;
	}
	*ret_off = off;
	return 1;
}

/*
 * Adds one fragment (payload at frag, len bytes, at byte offset off) to the
 * reassembly buffer; 1 when the datagram is complete, 0 when more is needed,
 * -EBADMSG for an inconsistent fragment.
 */
static int reasm_add(struct reasm *ra, const uint8_t *ip, const uint8_t *frag, size_t len,
                     size_t off, int more)
{
	uint32_t src = get32(ip + IP_OFF_SRC), dst = get32(ip + IP_OFF_DST);
	uint16_t id = get16(ip + IP_OFF_ID);

	if (!ra->active || ra->src != src || ra->dst != dst || ra->id != id) {
		ra->active = 1;
		ra->src = src;
		ra->dst = dst;
		ra->id = id;
		ra->covered = 0;
		ra->total = 0;
	}
	if (off + len > IP_MAX_LEN - IPV4_HLEN || (more && len % IP_FRAG_UNIT != 0)) {
		ra->active = 0;
		return -EBADMSG;
	}
	memcpy(ra->data + off, frag, len);
	ra->covered += len; /* overlapping fragments (RFC 5722 forbids them) fail below */
	if (!more) {
		ra->total = off + len;
	}
	if (ra->total != 0 && ra->covered >= ra->total) {
		ra->active = 0;
		return ra->covered == ra->total ? 1 : -EBADMSG;
	}
	return 0;
}

/*
 * Decodes the IPv4/UDP packet at ip (n bytes captured): 1 and *ret filled,
 * 0 to skip silently (not UDP, or a fragment awaiting the rest), -EBADMSG.
 */
static int decode_ipv4(pcapr *r, const uint8_t *ip, size_t n, struct pcap_udp *ret)
{
	size_t ihl, tot, off;
	const uint8_t *udp;
	uint16_t frag;
	int rc;

	if (n < IPV4_HLEN || (ip[0] & IP_IHL_MASK) < IPV4_MIN_IHL) {
		return -EBADMSG;
	}
	ihl = (size_t)(ip[0] & IP_IHL_MASK) * IP_WORD;
	tot = get16(ip + IP_OFF_TOTLEN);
	if (tot < ihl || tot > n || csum_fold(csum_add(0, ip, ihl)) != 0) {
		return -EBADMSG;
	}
	if (ip[IP_OFF_PROTO] != IP_PROTO_UDP) {
		return 0;
	}
	frag = get16(ip + IP_OFF_FRAG);
	udp = ip + ihl;
	if (frag & (IP_FLAG_MF | IP_FRAG_MASK)) {
		off = (size_t)(frag & IP_FRAG_MASK) * IP_FRAG_UNIT;
		rc = reasm_add(&r->ra, ip, ip + ihl, tot - ihl, off, (frag & IP_FLAG_MF) != 0);
		if (rc <= 0) {
			return rc;
		}
		udp = r->ra.data;
		tot = r->ra.total + ihl;
	}
	if (tot - ihl < UDP_HLEN || get16(udp + UDP_OFF_LEN) < UDP_HLEN ||
	    get16(udp + UDP_OFF_LEN) > tot - ihl) {
		return -EBADMSG;
	}
	ret->src_ip = get32(ip + IP_OFF_SRC);
	ret->dst_ip = get32(ip + IP_OFF_DST);
	ret->sport = get16(udp);
	ret->dport = get16(udp + UDP_OFF_DPORT);
	ret->payload = udp + UDP_HLEN;
	ret->len = get16(udp + UDP_OFF_LEN) - UDP_HLEN;
	return 1;
}

int pcapr_next_udp(pcapr *r, struct pcap_udp *ret)
{
	for (;;) {
		struct pcap_pkthdr *h;
		const u_char *d;
		struct pcap_udp u;
		size_t off;
		int rc = pcap_next_ex(r->p, &h, &d);

		if (rc == PCAP_ERROR_BREAK) {
			return 0;
		}
		if (rc != 1) {
			return -EIO;
		}
		if (!link_ipv4(r->link, d, h->caplen, &off)) {
			r->skipped++;
			continue;
		}
		rc = decode_ipv4(r, d + off, h->caplen - off, &u);
		if (rc < 0) {
			r->skipped++;
			return -EBADMSG;
		}
		if (rc == 0) {
			r->skipped += !(get16(d + off + IP_OFF_FRAG) & (IP_FLAG_MF | IP_FRAG_MASK));
			continue;
		}
		u.ts.tv_sec = h->ts.tv_sec;
		u.ts.tv_nsec = h->ts.tv_usec; /* nanoseconds: opened with PRECISION_NANO */
		*ret = u;
		return 1;
	}
}

int pcapr_link(const pcapr *r)
{
	return r->link;
}

int pcapr_link_supported(int link)
{
	switch (link) {
	case DLT_EN10MB:
	case DLT_LINUX_SLL:
	case DLT_LINUX_SLL2:
	case DLT_NULL:
	case DLT_LOOP:
	case DLT_RAW:
	case DLT_IPV4:
		return 1;
	default:
		return 0;
	}
}

const char *pcapr_link_name(int link)
{
	const char *n = pcap_datalink_val_to_name(link);
	return n != NULL ? n : "unknown";
}

unsigned long pcapr_skipped(const pcapr *r)
{
	return r->skipped;
}

void pcapr_close(pcapr *r)
{
	if (r == NULL) {
		return;
	}
	if (r->p != NULL) {
		pcap_close(r->p);
	}
	free(r);
}

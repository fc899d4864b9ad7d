/*
 * pcapfile.h: UDP datagrams in libpcap capture files, the bytes `tcpdump -w`
 * writes (LINKTYPE_ETHERNET, IPv4/UDP), through libpcap itself.
 *
 * Used by `handeye record` (live tracker UDP into tracker.pcap), the session
 * simulator (synthetic DTrack datagrams into tracker.pcap), `handeye replay`
 * and `handeye decode-tracker` (reading them back).
 *
 * Conventions: 0 or a negative errno; constructors return NULL and write a
 * message to err. Timestamps in capture files are CLOCK_REALTIME as tcpdump
 * writes them (microsecond resolution). Addresses and ports in host order.
 */
#ifndef HE_PCAPFILE_H
#define HE_PCAPFILE_H

#include <stddef.h>
#include <stdint.h>
#include <time.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct pcapw pcapw;
typedef struct pcapr pcapr;

/* Creates (truncates) a capture file for writing. */
pcapw *pcapw_open(const char *path, char *err, size_t errlen);

/* Appends one UDP datagram captured at ts from src:sport to dst:dport. */
int pcapw_write_udp(pcapw *w, const struct timespec *ts, uint32_t src_ip, uint16_t sport,
                    uint32_t dst_ip, uint16_t dport, const void *payload, size_t len);

/* Flushes and closes (NULL is fine). Returns 0 or -EIO if a write failed. */
int pcapw_close(pcapw *w);

/* Opens a capture file for reading (any link type libpcap knows with IPv4/UDP). */
pcapr *pcapr_open(const char *path, char *err, size_t errlen);

/* One datagram read back. payload points into the reader until the next call. */
struct pcap_udp {
	struct timespec ts;      /* capture time */
	uint32_t src_ip, dst_ip; /* host order */
	uint16_t sport, dport;
	const uint8_t *payload;
	size_t len;
};

/*
 * Reads the next UDP datagram: 1 and *ret filled, 0 at the end of the file,
 * -EBADMSG for a packet that is not a well-formed IPv4/UDP datagram (counted
 * by the reader and skipped: call again), -EIO for a broken file.
 */
int pcapr_next_udp(pcapr *r, struct pcap_udp *ret);

/* The capture's link type (DLT_* / LINKTYPE_* value). */
int pcapr_link(const pcapr *r);

/* 1 if packets of that link type are decoded (else every packet is skipped). */
int pcapr_link_supported(int link);

/* libpcap's name of a link type ("EN10MB"), or "unknown". */
const char *pcapr_link_name(int link);

#define PCAPR_LINKS_SUPPORTED "Ethernet, Linux cooked v1/v2, raw IPv4, BSD loopback"

/* Packets skipped as not IPv4/UDP or malformed so far. */
unsigned long pcapr_skipped(const pcapr *r);

void pcapr_close(pcapr *r);

#ifdef __cplusplus
}
#endif

#endif

/*
 * ndi.h: the NDI Combined API (Polaris, Aurora) serial protocol as pure
 * functions: CRC16, command framing, reply checking and the parsers of the
 * replies the tracker driver uses (OKAY/RESET/ERROR, PHSR, TX option 0001),
 * plus the serial recording format (tracker.ndi). Prefix ndi_.
 *
 * Wire format (NDI Combined API guide): a command is ASCII "NAME:ARGS"
 * followed by the CRC16 of everything before it as 4 upper-case hex digits
 * and a CR; a reply is ASCII text, its CRC16 (4 hex digits) and a CR. The
 * CRC is CRC-16/ARC (polynomial 0x8005 reflected, initial value 0), e.g. the
 * reply to a serial break is "RESETBE6F\r" and "OKAYA896\r" acknowledges.
 *
 * TX option 0001 reply: nn (handles, 2 hex), then per handle: hh (2 hex),
 * then "MISSING", "DISABLED", "UNOCCUPIED" or a transform Q0 Qx Qy Qz (each
 * sign + 5 digits, 4 implied decimals), Tx Ty Tz (sign + 6 digits, 2 implied
 * decimals, mm), error (sign + 5 digits, 4 implied decimals, mm RMS); then
 * port status (8 hex) and frame number (8 hex) (absent after UNOCCUPIED,
 * optional after DISABLED); an LF ends each handle; then the system status
 * (4 hex). All parsers take the reply without its CRC and CR, never read
 * outside it, and leave ret untouched on failure.
 */
#ifndef HE_NDI_H
#define HE_NDI_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define NDI_MAX_HANDLES 24 /* ports/handles a system reports at most */
#define NDI_MAX_REPLY 4096 /* longest reply line accepted */
#define NDI_CRC_CHARS 4

enum ndi_tool_state {
	NDI_TOOL_OK = 0,       /* a transform was reported */
	NDI_TOOL_MISSING = 1,  /* tool seen by the system but not tracked */
	NDI_TOOL_DISABLED = 2, /* port handle disabled */
};

struct ndi_tool {
	int handle;           /* port handle, 1..0xFF */
	int state;            /* enum ndi_tool_state */
	double q[4];          /* Q0 Qx Qy Qz as sent (w, x, y, z), OK only */
	double t_mm[3];       /* position, mm, OK only */
	double err_mm;        /* RMS fit error, mm, OK only */
	uint32_t port_status; /* port status bits (0 if absent) */
	uint32_t frame;       /* frame number (0 if absent) */
	int has_frame;        /* port status and frame number were present */
};

struct ndi_tx {
	int n; /* tools listed (UNOCCUPIED ones are skipped) */
	struct ndi_tool tools[NDI_MAX_HANDLES];
	uint16_t system_status;
};

struct ndi_phsr {
	int n;                       /* handles listed */
	int handle[NDI_MAX_HANDLES]; /* port handles */
	int status[NDI_MAX_HANDLES]; /* 3 hex digits of status each */
};

/* CRC-16/ARC of len bytes, as the Combined API uses it. */
uint16_t ndi_crc16(const void *buf, size_t len);

/*
 * Frames a command: "NAME:ARGS" + CRC + CR into buf (NUL-terminated).
 * Returns its length (without the NUL) or -ENOSPC / -EINVAL (no ':').
 */
int ndi_frame_command(const char *text, char *buf, size_t cap);

/*
 * Checks a reply line (without the CR): its last 4 characters must be the
 * upper- or lower-case hex CRC16 of the rest. Returns the length of the rest
 * (the body) or -EBADMSG.
 */
int ndi_check_reply(const char *line, size_t len);

/* 1 if the body is exactly word (e.g. "OKAY", "RESET"), else 0. */
int ndi_reply_is(const char *body, size_t len, const char *word);

/* 1 and *ret_code if the body is "ERRORxx" (xx hex), else 0. */
int ndi_reply_error(const char *body, size_t len, int *ret_code);

/* Parses a PHSR reply body. 0 or -EBADMSG. */
int ndi_parse_phsr(const char *body, size_t len, struct ndi_phsr *ret);

/* Parses a TX option 0001 reply body. 0 or -EBADMSG. */
int ndi_parse_tx(const char *body, size_t len, struct ndi_tx *ret);

/*
 * BX (binary) replies, option 0001: C4 A5, body length (2 bytes), header CRC
 * (CRC16 of those 4 bytes), body, body CRC (all little-endian). Body: handle
 * count (1), then per handle: handle (1), status (1: 1 valid, 2 missing,
 * 4 disabled); valid: Q0 Qx Qy Qz Tx Ty Tz error as float32; valid and
 * missing: port status (4), frame number (4); then system status (2).
 */
#define NDI_BX_HEADER 6 /* start sequence, length, header CRC */
#define NDI_BX_START0 0xC4
#define NDI_BX_START1 0xA5

/*
 * The total length of the BX frame starting at buf: -EAGAIN while fewer than
 * NDI_BX_HEADER bytes are there, -EBADMSG for a bad start sequence, header
 * CRC or a length over NDI_MAX_REPLY.
 */
int ndi_bx_frame_len(const uint8_t *buf, size_t len);

/* Parses one complete BX option 0001 frame (body CRC checked). 0 or -EBADMSG. */
int ndi_parse_bx(const uint8_t *buf, size_t len, struct ndi_tx *ret);

/*
 * Formats a TX option 0001 reply body plus its CRC (no CR) for tx: the
 * device's side, for fakes and test vectors. Quaternion components must be in
 * [-1, 1], positions within +-9999.99 mm. Returns the length or -ENOSPC/-EINVAL.
 */
int ndi_format_tx(const struct ndi_tx *tx, char *buf, size_t cap);

/*
 * The serial recording (tracker.ndi): a text file, '#' comment lines (a
 * header "# frame_hz F" gives the frame rate), then one line per event:
 *
 *   T > TEXT     a command the host sent (CR omitted)
 *   T < TEXT     a reply the device sent (CRC included, CR omitted)
 *   T ! EVENT    break | baud N | unplug | replug
 *
 * T is CLOCK_MONOTONIC in seconds (9 decimals). In TEXT, LF is written \n,
 * CR \r, backslash \\ and other bytes below 0x20 or above 0x7e \xHH.
 */
struct ndi_rec_entry {
	double t;         /* seconds */
	char dir;         /* '>', '<' or '!' */
	const char *text; /* unescaped, NUL-terminated, inside the caller's line */
	size_t len;
};

/* Escapes len bytes for a recording line. Returns the length or -ENOSPC. */
int ndi_rec_escape(const char *in, size_t len, char *out, size_t cap);

/*
 * Parses one recording line in place (line is NUL-terminated, without its
 * newline). Returns 1 and *ret for an entry, 0 for a comment or blank line,
 * -EBADMSG for a malformed line.
 */
int ndi_rec_parse(char *line, struct ndi_rec_entry *ret);

#ifdef __cplusplus
}
#endif

#endif

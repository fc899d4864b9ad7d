/*
 * wire.c: validation of received LCM messages before decoding (wire.h).
 */
#include <errno.h>
#include <string.h>

#include "daemon/wire.h"
#include "handeye_wire.h"

/* Big-endian integer of n bytes at p. */
static uint64_t wire_be(const uint8_t *p, size_t n)
{
	uint64_t v = 0;
	for (size_t i = 0; i < n; i++) {
		v = v << 8 | p[i];
	}
	return v;
}

/* Bytes of one scalar of the layout letter c; 0 for a string or unknown. */
static size_t wire_scalar(char c)
{
	switch (c) {
	case 'L':
	case 'D':
		return 8;
	case 'I':
	case 'F':
		return 4;
	case 'H':
		return 2;
	case 'B':
		return 1;
	default:
		return 0;
	}
}

int wire_check(const char *layout, int64_t fingerprint, const void *buf, size_t len,
               size_t max_string, const char **why)
{
	const uint8_t *b = buf;
	size_t pos = 8;
	const char *dummy;
	why = why ? why : &dummy;

	if (!b || len < 8) {
		*why = "shorter than a fingerprint";
		return -EBADMSG;
	}
	if (len > WIRE_MESSAGE_MAX) {
		*why = "larger than any message of the type";
		return -EBADMSG;
	}
	if ((int64_t)wire_be(b, 8) != fingerprint) {
		*why = "fingerprint of another type";
		return -EBADMSG;
	}
	for (const char *c = layout; *c; c++) {
		if (*c != 'S') {
			size_t n = wire_scalar(*c);
			if (n == 0) {
				*why = "unknown layout letter";
				return -EBADMSG;
			}
			if (len - pos < n) {
				*why = "truncated";
				return -EBADMSG;
			}
			pos += n;
			continue;
		}
		if (len - pos < 4) {
			*why = "truncated before a string's length";
			return -EBADMSG;
		}
		int64_t slen = (int32_t)wire_be(b + pos, 4);
		pos += 4;
		if (slen < 1 || (uint64_t)slen > max_string + 1) {
			*why = "string length out of bounds";
			return -EBADMSG;
		}
		if ((uint64_t)slen > len - pos) {
			*why = "string longer than the message";
			return -EBADMSG;
		}
		if (b[pos + (size_t)slen - 1] != 0 || memchr(b + pos, 0, (size_t)slen - 1)) {
			*why = "string not NUL-terminated (or a NUL inside)";
			return -EBADMSG;
		}
		pos += (size_t)slen;
	}
	if (pos != len) {
		*why = "trailing bytes after the last field";
		return -EBADMSG;
	}
	return 0;
}

/*
 * Defines wire_decode_NAME for the LCM type handeye_T: check, then decode
 * (which cannot fail on a checked message; if it did, nothing stays allocated).
 */
#define WIRE_DEFINE_DECODE(NAME, T, MAXSTR)                                                        \
	int wire_decode_##NAME(const void *buf, size_t len, handeye_##T *m, const char **why)      \
	{                                                                                          \
		const char *dummy;                                                                 \
		why = why ? why : &dummy;                                                          \
		memset(m, 0, sizeof(*m));                                                          \
		if (wire_check(HANDEYE_WIRE_##T, __handeye_##T##_get_hash(), buf, len, MAXSTR,     \
		               why) < 0) {                                                         \
			return -EBADMSG;                                                           \
		}                                                                                  \
		if (handeye_##T##_decode(buf, 0, (int)len, m) != (int)len) {                       \
			handeye_##T##_decode_cleanup(m);                                           \
			memset(m, 0, sizeof(*m));                                                  \
			*why = "refused by the decoder";                                           \
			return -EBADMSG;                                                           \
		}                                                                                  \
		return 0;                                                                          \
	}

WIRE_DEFINE_DECODE(command, command_t, WIRE_COMMAND_STRING_MAX)
WIRE_DEFINE_DECODE(result, result_t, WIRE_STRING_MAX)
WIRE_DEFINE_DECODE(status, status_t, WIRE_STRING_MAX)

char *wire_escape(const char *s, char *out, size_t len)
{
	static const char hex[] = "0123456789abcdef";
	size_t o = 0;
	for (; s && *s; s++) {
		unsigned char ch = (unsigned char)*s;
		int plain = ch >= 0x20 && ch <= 0x7e && ch != '\\';
		size_t need = plain ? 1 : 4;
		if (o + need >= len) {
			break;
		}
		if (plain) {
			out[o++] = (char)ch;
		} else {
			out[o++] = '\\';
			out[o++] = 'x';
			out[o++] = hex[ch >> 4];
			out[o++] = hex[ch & 15];
		}
	}
	out[o] = '\0';
	return out;
}

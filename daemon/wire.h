/*
 * wire.h: every LCM message handeyed or handeyectl receives is checked here,
 * byte by byte, before lcm-gen's decoder sees it (prefix wire_).
 *
 * lcm-gen 1.3.1's C decoders trust the length prefix of each string: a
 * negative or huge length makes them malloc and memcpy out of bounds, and a
 * string without its terminating NUL is read past its end. wire_check()
 * walks the message with the layout of its type, generated from the .lcm sources
 * (proto/wire_spec.pl, build/gen/lcm/handeye_wire.h), and accepts it only if
 *   - it starts with the type's fingerprint,
 *   - every string's length prefix is in [1, max_string + 1] and within the
 *     message, its last byte is NUL and no other byte is,
 *   - the fields end exactly at the end of the message (no trailing bytes).
 * Only then is the generated decoder run, on input it handles safely.
 *
 * Strings that came from the network are printed or logged only through
 * wire_escape() (printable ASCII kept, every other byte as \xNN), so that a
 * sender name cannot forge a log line or carry terminal escapes.
 */
#ifndef HE_DAEMON_WIRE_H
#define HE_DAEMON_WIRE_H

#include <stddef.h>
#include <stdint.h>

#include "handeye_command_t.h"
#include "handeye_result_t.h"
#include "handeye_status_t.h"

#ifdef __cplusplus
extern "C" {
#endif

#define WIRE_COMMAND_STRING_MAX 63 /* bytes of command_t.sender (INTERFACES: <= 63) */
#define WIRE_STRING_MAX 4095       /* bytes of any string of result_t / status_t */
#define WIRE_MESSAGE_MAX 65000     /* larger ones would be fragmented (DESIGN.md) */

/*
 * Checks buf[0..len) against layout (HANDEYE_WIRE_*) and fingerprint. 0, or
 * -EBADMSG with *why (a static string) saying what was wrong.
 */
int wire_check(const char *layout, int64_t fingerprint, const void *buf, size_t len,
               size_t max_string, const char **why);

/*
 * wire_check, then the generated decoder. 0 and *m (free it with the type's
 * _decode_cleanup), or -EBADMSG with *why and nothing allocated.
 */
int wire_decode_command(const void *buf, size_t len, handeye_command_t *m, const char **why);
int wire_decode_result(const void *buf, size_t len, handeye_result_t *m, const char **why);
int wire_decode_status(const void *buf, size_t len, handeye_status_t *m, const char **why);

/*
 * Copies s into out[0..len) with every byte that is not printable ASCII
 * (0x20..0x7e) and every backslash written as \xNN; truncated to fit, always
 * NUL-terminated (len >= 1). NULL s gives "". Returns out.
 */
char *wire_escape(const char *s, char *out, size_t len);

#ifdef __cplusplus
}
#endif

#endif

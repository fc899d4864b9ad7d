/*
 * fuzz_lcm.c: libFuzzer target of one LCM type as handeyed and handeyectl
 * decode it (daemon/wire.h: the wire check, then lcm-gen's decoder), built
 * once per type with -DFUZZ_TYPE=command_t|result_t|status_t.
 *
 * Oracles beyond the sanitizers: a message accepted decodes to strings that
 * are NUL-terminated within the bounds, and re-encodes to exactly the input
 * (so nothing was read from outside it); wire_escape() of each string stays
 * within its buffer and printable.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "daemon/wire.h"

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define T CAT(handeye_, FUZZ_TYPE)

#if defined(FUZZ_COMMAND)
#define DECODE wire_decode_command
#define MAXSTR WIRE_COMMAND_STRING_MAX
#elif defined(FUZZ_RESULT)
#define DECODE wire_decode_result
#define MAXSTR WIRE_STRING_MAX
#else
#define DECODE wire_decode_status
#define MAXSTR WIRE_STRING_MAX
#endif

/* Every string of the decoded message is bounded and escapes cleanly. */
static void check_string(const char *s)
{
	char out[4 * (WIRE_STRING_MAX + 1) + 1];
	if (!s || strlen(s) > MAXSTR) {
		abort();
	}
	wire_escape(s, out, sizeof(out));
	for (const char *p = out; *p; p++) {
		if (*p < 0x20 || *p > 0x7e) {
			abort();
		}
	}
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	T m;
	const char *why = NULL;
	if (DECODE(data, size, &m, &why) < 0) {
		if (!why) {
			abort();
		}
		return 0;
	}
#if defined(FUZZ_COMMAND)
	check_string(m.sender);
#elif defined(FUZZ_RESULT)
	const char *strs[] = {m.command_sender, m.kind, m.status,     m.reason,
	                      m.method,         m.note, m.report_path};
	for (size_t i = 0; i < sizeof(strs) / sizeof(strs[0]); i++) {
		check_string(strs[i]);
	}
#else
	const char *strs[] = {m.command_sender,       m.command_outcome,    m.state,
	                      m.last_accepted_sender, m.calibration_method, m.calibration_note,
	                      m.stream_state[0],      m.stream_state[1],    m.motion_hint,
	                      m.check_state};
	for (size_t i = 0; i < sizeof(strs) / sizeof(strs[0]); i++) {
		check_string(strs[i]);
	}
#endif
	int n = CAT(T, _encoded_size)(&m);
	uint8_t *again = malloc((size_t)n);
	if (!again || n != (int)size || CAT(T, _encode)(again, 0, n, &m) != n ||
	    memcmp(again, data, size)) {
		abort();
	}
	free(again);
	CAT(T, _decode_cleanup)(&m);
	return 0;
}

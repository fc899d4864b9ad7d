/*
 * fuzz_ndi.c: libFuzzer target for the NDI reply parsers (make fuzz). The
 * first byte picks the parser: CRC check, TX, PHSR, ERROR, a recording line,
 * a BX frame.
 * Nothing may read outside the input; an accepted TX reply must format back
 * to a reply that parses to the same tools.
 */
#include <assert.h>
#include <errno.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "drivers/ndi.h"

static char out[1 << 16];

static void tx_round_trip(const struct ndi_tx *a)
{
	struct ndi_tx b;
	int len = ndi_format_tx(a, out, sizeof(out));

	if (len <= 0) {
		return; /* e.g. a component of 1.0001: valid on the wire, not formattable */
	}
	int blen = ndi_check_reply(out, (size_t)len);
	assert(blen == len - NDI_CRC_CHARS);
	assert(ndi_parse_tx(out, (size_t)blen, &b) == 0);
	assert(b.n == a->n && b.system_status == a->system_status);
	for (int i = 0; i < a->n; i++) {
		assert(b.tools[i].handle == a->tools[i].handle);
		assert(b.tools[i].state == a->tools[i].state);
		assert(b.tools[i].frame == a->tools[i].frame);
	}
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	const char *body = (const char *)data + 1;
	size_t len = size - 1;
	struct ndi_tx tx;
	struct ndi_phsr ph;
	int code;

	if (size < 1) {
		return 0;
	}
	switch (data[0] % 6) {
	case 5:
		if (ndi_parse_bx(data + 1, len, &tx) == 0) {
			assert(tx.n >= 0 && tx.n <= NDI_MAX_HANDLES);
			assert(ndi_bx_frame_len(data + 1, len) == (int)len);
		}
		break;
	case 0:
		assert(ndi_check_reply(body, len) >= -EBADMSG);
		break;
	case 1:
		if (ndi_parse_tx(body, len, &tx) == 0) {
			assert(tx.n >= 0 && tx.n <= NDI_MAX_HANDLES);
			tx_round_trip(&tx);
		}
		break;
	case 2:
		if (ndi_parse_phsr(body, len, &ph) == 0) {
			assert(ph.n >= 0 && ph.n <= NDI_MAX_HANDLES);
		}
		break;
	case 3:
		(void)ndi_reply_error(body, len, &code);
		break;
	default: {
		char *line = malloc(len + 1);
		struct ndi_rec_entry e;
		memcpy(line, body, len);
		line[len] = '\0';
		if (ndi_rec_parse(line, &e) == 1) {
			assert(e.len <= len);
		}
		free(line);
	}
	}
	return 0;
}

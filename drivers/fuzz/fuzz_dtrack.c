/*
 * fuzz_dtrack.c: libFuzzer target for dtrack_parse (make fuzz). Any input
 * must be parsed or refused with -EBADMSG without reading outside it; an
 * accepted frame must respect every bound and format back without error.
 */
#include <assert.h>
#include <errno.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#include "drivers/dtrack.h"

static char out[1 << 17];

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	struct dtrack_frame f;
	int r = dtrack_parse((const char *)data, size, &f);

	assert(r == 0 || r == -EBADMSG);
	if (r < 0) {
		return 0;
	}
	assert(f.n_bodies >= 0 && f.n_bodies <= DTRACK_MAX_BODIES);
	assert(f.n_inertial >= 0 && f.n_inertial <= DTRACK_MAX_BODIES);
	assert(f.n_markers >= 0 && f.unknown_lines >= 0);
	assert(!f.has_ts || (isfinite(f.ts) && f.ts >= 0 && f.ts <= DTRACK_DAY_S + 1));
	for (int i = 0; i < f.n_bodies; i++) {
		for (int k = 0; k < 3; k++) {
			assert(fabs(f.bodies[i].pos_mm[k]) <= DTRACK_MAX_ABS_MM);
		}
		assert(f.bodies[i].quality >= -1.0 && f.bodies[i].quality <= 1.0);
	}
	r = dtrack_format(&f, out, sizeof(out));
	assert(r > 0);
	return 0;
}

/*
 * v4l2_pattern.h: the synthetic picture in the tests/data/v4l2_*.rec
 * recordings (shared by their generator tests/data/v4l2_gen.c and by
 * tests/test_v4l2.c, which checks decoded pixels against it): smooth
 * stripes that move with frame number k, so that JPEG keeps them well.
 */
#ifndef HE_V4L2_PATTERN_H
#define HE_V4L2_PATTERN_H

#include <math.h>
#include <stdint.h>

static inline uint8_t v4l2_pattern(int x, int y, int k)
{
	double v = 128.0 + 70.0 * sin((x + 3.0 * k) / 9.0) * cos((y - 2.0 * k) / 7.0) +
	           20.0 * sin((x + y) / 23.0);
	return (uint8_t)(v < 0 ? 0 : v > 255 ? 255 : v + 0.5);
}

#endif

/*
 * imgconv.h: the C API over OpenCV and turbojpeg for the C drivers (C code
 * reaches OpenCV only through this shim). Pixel format conversion to 8-bit
 * gray (GREY, YUYV, MJPEG through libjpeg-turbo), PNG read and write.
 *
 * Conventions: 0 or a negative errno; outputs untouched on failure; no
 * function throws (every C++ body catches and maps to an errno). The
 * conversions write into caller-owned buffers and never allocate. PNG functions go through OpenCV
 * and may allocate internally (they are used on the replay/record paths, not on the V4L2 capture
 * path).
 */
#ifndef HE_IMGCONV_H
#define HE_IMGCONV_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/*
 * Y of packed YUYV (Y0 U Y1 V) rows into gray. width x height is the source
 * size; scale (1, 2, 4 or 8) averages scale x scale blocks, so dst is
 * width/scale x height/scale. src_stride, dst_stride in bytes.
 */
void imgconv_yuyv_gray(const uint8_t *src, int src_stride, int width, int height, uint8_t *dst,
                       int dst_stride, int scale);

/* 8-bit gray rows (GREY) between strides, with the same scale as above. */
void imgconv_grey_copy(const uint8_t *src, int src_stride, int width, int height, uint8_t *dst,
                       int dst_stride, int scale);

/* A JPEG decoder/encoder (one per camera; not shared between threads). */
struct imgconv_jpeg;

/* Returns 0 and *ret, or -ENOMEM. */
int imgconv_jpeg_new(struct imgconv_jpeg **ret);

/*
 * Decodes a JPEG (an MJPEG frame, which may lack the Huffman tables: libjpeg
 * supplies the standard ones) to gray, scaled by 1/scale (1, 2, 4 or 8) in
 * the DCT domain (libjpeg-turbo's scaled IDCT: cheaper than decoding in
 * full), so dst is width/scale x height/scale. Returns 0, or -EBADMSG if it
 * does not decode, -ERANGE if its size is not width x height. Never reads
 * past len. Nothing is allocated: libjpeg's memory manager is replaced by
 * arenas set up in imgconv_jpeg_new(). Progressive JPEG is refused.
 */
int imgconv_jpeg_gray(struct imgconv_jpeg *j, const uint8_t *jpeg, size_t len, uint8_t *dst,
                      int width, int height, int dst_stride, int scale);

/* The last decode error in words (turbojpeg's message). */
const char *imgconv_jpeg_error(const struct imgconv_jpeg *j);

/*
 * Encodes an RGB (3 bytes a pixel) image as a baseline JPEG with 4:2:2
 * chroma, as UVC cameras send; *ret_len bytes written to out (cap bytes).
 * Returns 0, -ENOSPC if it does not fit, -EIO if turbojpeg fails.
 */
int imgconv_jpeg_encode_rgb(struct imgconv_jpeg *j, const uint8_t *rgb, int width, int height,
                            int quality, uint8_t *out, size_t cap, size_t *ret_len);

void imgconv_jpeg_free(struct imgconv_jpeg *j);

/*
 * Reads a PNG's width and height from its IHDR chunk. Returns 0, -ENOENT or
 * -EIO if unreadable, -EBADMSG if it is not a PNG.
 */
int imgconv_png_size(const char *path, int *ret_width, int *ret_height);

/*
 * Reads a PNG (gray, RGB, RGBA, 8 or 16 bit) as 8-bit gray into dst, which
 * holds width x height pixels with dst_stride. Returns 0, -ENOENT if it does
 * not exist, -EBADMSG if it does not decode, -ERANGE if it is not width x
 * height.
 */
int imgconv_png_read_gray(const char *path, uint8_t *dst, int width, int height, int dst_stride);

/*
 * Writes gray pixels as an 8-bit PNG (compression 0..9; 1 is fast). Writes
 * PATH.tmp.png and renames it, so a reader never sees half a file.
 * Returns 0 or -EIO.
 */
int imgconv_png_write_gray(const char *path, const uint8_t *gray, int width, int height, int stride,
                           int compression);

#ifdef __cplusplus
}
#endif

#endif

/*
 * imgconv.cc: the C shim over OpenCV (PNG) and turbojpeg (MJPEG); see
 * imgconv.h. Every extern "C" body catches C++ exceptions and maps them to
 * an errno; inputs are checked before they reach OpenCV.
 */
#include "drivers/imgconv.h"

#include <errno.h>
#include <stdio.h>
#include <string.h>
#include <turbojpeg.h>
#ifdef __SSE2__
#include <emmintrin.h>
#endif

#include <exception>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#define PNG_SIG_LEN 8
#define PNG_IHDR_END 24 /* signature, chunk length, "IHDR", width, height */
#define IMGCONV_MAX_SIDE 16384

struct imgconv_jpeg {
	tjhandle dec;
	tjhandle enc;
	char error[128];
};

/* Averages scale x scale samples step bytes apart (one output pixel). */
static inline uint8_t box(const uint8_t *s, int stride, int step, int scale)
{
	unsigned sum = 0;
	for (int y = 0; y < scale; y++) {
		for (int x = 0; x < scale; x++) {
			sum += s[(size_t)y * stride + (size_t)x * step];
		}
	}
	return (uint8_t)((sum + (unsigned)(scale * scale) / 2) / (unsigned)(scale * scale));
}

/* Gray out of samples step bytes apart, scaled down by scale. */
static void gray_from(const uint8_t *src, int src_stride, int step, int width, int height,
		      uint8_t *dst, int dst_stride, int scale)
{
	int ow = width / scale, oh = height / scale;
	for (int y = 0; y < oh; y++) {
		const uint8_t *s = src + (size_t)y * scale * src_stride;
		uint8_t *d = dst + (size_t)y * dst_stride;
		if (scale == 1) {
			for (int x = 0; x < ow; x++) {
				d[x] = s[(size_t)x * step];
			}
			continue;
		}
		for (int x = 0; x < ow; x++) {
			d[x] = box(s + (size_t)x * scale * step, src_stride, step, scale);
		}
	}
}

/* One row of Y out of YUYV, 16 pixels a step where SSE2 is there. */
static void yuyv_row(const uint8_t *s, uint8_t *d, int width)
{
	int x = 0;
#ifdef __SSE2__
	const __m128i lo = _mm_set1_epi16(0x00ff);
	for (; x + 16 <= width; x += 16) {
		__m128i a = _mm_loadu_si128((const __m128i *)(s + 2 * x));
		__m128i b = _mm_loadu_si128((const __m128i *)(s + 2 * x + 16));
		__m128i y = _mm_packus_epi16(_mm_and_si128(a, lo), _mm_and_si128(b, lo));
		_mm_storeu_si128((__m128i *)(d + x), y);
	}
#endif
	for (; x < width; x++) {
		d[x] = s[2 * x];
	}
}

extern "C" void imgconv_yuyv_gray(const uint8_t *src, int src_stride, int width, int height,
				  uint8_t *dst, int dst_stride, int scale)
{
	if (scale != 1) {
		gray_from(src, src_stride, 2, width, height, dst, dst_stride, scale);
		return;
	}
	for (int y = 0; y < height; y++) {
		yuyv_row(src + (size_t)y * src_stride, dst + (size_t)y * dst_stride, width);
	}
}

extern "C" void imgconv_grey_copy(const uint8_t *src, int src_stride, int width, int height,
				  uint8_t *dst, int dst_stride, int scale)
{
	if (scale == 1) {
		for (int y = 0; y < height; y++) {
			memcpy(dst + (size_t)y * dst_stride, src + (size_t)y * src_stride,
			       (size_t)width);
		}
		return;
	}
	gray_from(src, src_stride, 1, width, height, dst, dst_stride, scale);
}

extern "C" int imgconv_jpeg_new(struct imgconv_jpeg **ret)
{
	struct imgconv_jpeg *j = (struct imgconv_jpeg *)calloc(1, sizeof(*j));
	if (!j) {
		return -ENOMEM;
	}
	j->dec = tjInitDecompress();
	if (!j->dec) {
		free(j);
		return -ENOMEM;
	}
	*ret = j;
	return 0;
}

/* Copies turbojpeg's message for handle h into j->error. */
static void jpeg_note_error(struct imgconv_jpeg *j, tjhandle h)
{
	snprintf(j->error, sizeof(j->error), "%s", tjGetErrorStr2(h));
}

extern "C" int imgconv_jpeg_gray(struct imgconv_jpeg *j, const uint8_t *jpeg, size_t len,
				 uint8_t *dst, int width, int height, int dst_stride, int scale)
{
	int w = 0, h = 0, subsamp = 0, colorspace = 0;

	if (!j || !jpeg || len == 0 || len > (size_t)INT32_MAX) {
		return -EBADMSG;
	}
	if (tjDecompressHeader3(j->dec, jpeg, (unsigned long)len, &w, &h, &subsamp, &colorspace)) {
		jpeg_note_error(j, j->dec);
		return -EBADMSG;
	}
	if (w != width || h != height) {
		snprintf(j->error, sizeof(j->error), "JPEG is %dx%d, expected %dx%d", w, h, width,
			 height);
		return -ERANGE;
	}
	if (scale != 1 && scale != 2 && scale != 4 && scale != 8) {
		return -EINVAL;
	}
	/* turbojpeg picks the largest scaling factor that fits: exactly 1/scale */
	if (tjDecompress2(j->dec, jpeg, (unsigned long)len, dst, width / scale, dst_stride,
			  height / scale, TJPF_GRAY, TJFLAG_FASTDCT) != 0) {
		/* Warnings (e.g. a truncated but displayable frame) are errors here too. */
		jpeg_note_error(j, j->dec);
		return -EBADMSG;
	}
	return 0;
}

extern "C" const char *imgconv_jpeg_error(const struct imgconv_jpeg *j)
{
	return j ? j->error : "";
}

extern "C" int imgconv_jpeg_encode_rgb(struct imgconv_jpeg *j, const uint8_t *rgb, int width,
				       int height, int quality, uint8_t *out, size_t cap,
				       size_t *ret_len)
{
	unsigned char *buf = out;
	unsigned long len = cap;

	if (!j || width <= 0 || height <= 0) {
		return -EINVAL;
	}
	if (!j->enc) {
		j->enc = tjInitCompress();
		if (!j->enc) {
			return -ENOMEM;
		}
	}
	if (cap < tjBufSize(width, height, TJSAMP_422)) {
		return -ENOSPC;
	}
	if (tjCompress2(j->enc, rgb, width, 0, height, TJPF_RGB, &buf, &len, TJSAMP_422, quality,
			TJFLAG_NOREALLOC) != 0) {
		jpeg_note_error(j, j->enc);
		return -EIO;
	}
	*ret_len = len;
	return 0;
}

extern "C" void imgconv_jpeg_free(struct imgconv_jpeg *j)
{
	if (!j) {
		return;
	}
	if (j->dec) {
		tjDestroy(j->dec);
	}
	if (j->enc) {
		tjDestroy(j->enc);
	}
	free(j);
}

/* Big-endian 32-bit value at p. */
static uint32_t be32(const unsigned char *p)
{
	return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3];
}

extern "C" int imgconv_png_size(const char *path, int *ret_width, int *ret_height)
{
	static const unsigned char sig[PNG_SIG_LEN] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
	unsigned char hdr[PNG_IHDR_END];
	FILE *f = fopen(path, "rb");
	if (!f) {
		return errno == ENOENT ? -ENOENT : -EIO;
	}
	size_t n = fread(hdr, 1, sizeof(hdr), f);
	fclose(f);
	if (n != sizeof(hdr) || memcmp(hdr, sig, PNG_SIG_LEN) || memcmp(hdr + 12, "IHDR", 4)) {
		return -EBADMSG;
	}
	uint32_t w = be32(hdr + 16), h = be32(hdr + 20);
	if (w == 0 || h == 0 || w > IMGCONV_MAX_SIDE || h > IMGCONV_MAX_SIDE) {
		return -EBADMSG;
	}
	*ret_width = (int)w;
	*ret_height = (int)h;
	return 0;
}

extern "C" int imgconv_png_read_gray(const char *path, uint8_t *dst, int width, int height,
				     int dst_stride)
{
	try {
		int w = 0, h = 0;
		int rc = imgconv_png_size(path, &w, &h);
		if (rc < 0) {
			return rc;
		}
		if (w != width || h != height) {
			return -ERANGE;
		}
		cv::Mat img = cv::imread(path, cv::IMREAD_GRAYSCALE);
		if (img.empty() || img.type() != CV_8UC1) {
			return -EBADMSG;
		}
		if (img.cols != width || img.rows != height) {
			return -ERANGE;
		}
		cv::Mat out(height, width, CV_8UC1, dst, (size_t)dst_stride);
		img.copyTo(out);
		return 0;
	} catch (const std::exception &) {
		return -EBADMSG;
	} catch (...) {
		return -EBADMSG;
	}
}

extern "C" int imgconv_png_write_gray(const char *path, const uint8_t *gray, int width, int height,
				      int stride, int compression)
{
	try {
		char tmp[4096];
		if (snprintf(tmp, sizeof(tmp), "%s.tmp.png", path) >= (int)sizeof(tmp)) {
			return -ENAMETOOLONG;
		}
		cv::Mat img(height, width, CV_8UC1, const_cast<uint8_t *>(gray), (size_t)stride);
		std::vector<int> params = {cv::IMWRITE_PNG_COMPRESSION, compression};
		if (!cv::imwrite(tmp, img, params)) {
			remove(tmp);
			return -EIO;
		}
		if (rename(tmp, path) != 0) {
			remove(tmp);
			return -EIO;
		}
		return 0;
	} catch (const std::exception &) {
		return -EIO;
	} catch (...) {
		return -EIO;
	}
}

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

#include <csetjmp>
extern "C" {
#include <jerror.h>
#include <jpeglib.h>
}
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

#define ARENA_ALIGN 64          /* libjpeg-turbo's SIMD wants 32; rows get 2x */
#define ARENA_PERM (256u << 10) /* tables, source manager: filled once */
#define ARENA_IMAGE (12u << 20) /* per-image pool: ~1 MB at 1080p, 8192 wide fits */
#define JPEG_MAX_ROWS 16        /* scanlines read per call */

/*
 * The MJPEG decoder is libjpeg-turbo's libjpeg API with its memory manager
 * replaced by two arenas allocated once: the per-image pool is reset after
 * every frame, so decoding allocates nothing. Virtual arrays (progressive
 * or multi-scan JPEG, which no UVC camera sends as MJPEG) are refused.
 */
struct arena_mgr {
	struct jpeg_memory_mgr pub; /* first: libjpeg casts cinfo->mem to it */
	struct jpeg_memory_mgr *orig;
	uint8_t *mem;
	size_t off[JPOOL_NUMPOOLS], cap[JPOOL_NUMPOOLS], used[JPOOL_NUMPOOLS];
};

struct jerr_jmp {
	struct jpeg_error_mgr pub;
	jmp_buf jb;
	int warnings;
};

struct imgconv_jpeg {
	struct jpeg_decompress_struct d;
	struct jerr_jmp jerr;
	struct arena_mgr arena;
	int created;
	tjhandle enc;
	char error[JMSG_LENGTH_MAX];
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

#ifdef __SSE2__
/* Y (even bytes) of 32 YUYV bytes at s: 16 bytes. */
static inline __m128i y_of_yuyv(const uint8_t *s)
{
	const __m128i lo = _mm_set1_epi16(0x00ff);
	__m128i a = _mm_loadu_si128((const __m128i *)s);
	__m128i b = _mm_loadu_si128((const __m128i *)(s + 16));
	return _mm_packus_epi16(_mm_and_si128(a, lo), _mm_and_si128(b, lo));
}

/* Sums of horizontal pairs of 16 bytes: 8 16-bit lanes. */
static inline __m128i pair_sums(__m128i v)
{
	return _mm_add_epi16(_mm_and_si128(v, _mm_set1_epi16(0x00ff)), _mm_srli_epi16(v, 8));
}

/* Rounded 2x2 means, as box(): rows a, b of 32 samples (a0 a1, b0 b1) -> 16 bytes. */
static inline __m128i mean2x2(__m128i a0, __m128i a1, __m128i b0, __m128i b1)
{
	const __m128i two = _mm_set1_epi16(2);
	__m128i s0 = _mm_add_epi16(_mm_add_epi16(pair_sums(a0), pair_sums(b0)), two);
	__m128i s1 = _mm_add_epi16(_mm_add_epi16(pair_sums(a1), pair_sums(b1)), two);
	return _mm_packus_epi16(_mm_srli_epi16(s0, 2), _mm_srli_epi16(s1, 2));
}

/*
 * One output row of 2x2 means out of rows s and s + stride (samples step 1
 * or 2 bytes apart), 16 outputs a step; returns how many were written.
 */
static int mean2x2_row(const uint8_t *s, int stride, int step, uint8_t *d, int ow)
{
	int x = 0;
	for (; x + 16 <= ow; x += 16) {
		const uint8_t *a = s + (size_t)x * 2 * step, *b = a + stride;
		__m128i m = step == 2 ? mean2x2(y_of_yuyv(a), y_of_yuyv(a + 32), y_of_yuyv(b),
		                                y_of_yuyv(b + 32))
		                      : mean2x2(_mm_loadu_si128((const __m128i *)a),
		                                _mm_loadu_si128((const __m128i *)(a + 16)),
		                                _mm_loadu_si128((const __m128i *)b),
		                                _mm_loadu_si128((const __m128i *)(b + 16)));
		_mm_storeu_si128((__m128i *)(d + x), m);
	}
	return x;
}
#endif

/* Gray out of samples step bytes apart, scaled down by scale (2x2: SSE2). */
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
		int x = 0;
#ifdef __SSE2__
		if (scale == 2) {
			x = mean2x2_row(s, src_stride, step, d, ow);
		}
#endif
		for (; x < ow; x++) {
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

static void *arena_alloc(j_common_ptr c, int pool, size_t n)
{
	struct arena_mgr *m = (struct arena_mgr *)c->mem;
	if (pool < 0 || pool >= JPOOL_NUMPOOLS) {
		ERREXIT1(c, JERR_BAD_POOL_ID, pool);
	}
	size_t at = (m->used[pool] + ARENA_ALIGN - 1) & ~(size_t)(ARENA_ALIGN - 1);
	if (n > m->cap[pool] || at > m->cap[pool] - n) {
		ERREXIT1(c, JERR_OUT_OF_MEMORY, pool);
	}
	m->used[pool] = at + n;
	return m->mem + m->off[pool] + at;
}

static JSAMPARRAY arena_sarray(j_common_ptr c, int pool, JDIMENSION per_row, JDIMENSION rows)
{
	/* rows padded as libjpeg-turbo pads them, for its SIMD code */
	size_t w = ((size_t)per_row + 2 * ARENA_ALIGN - 1) / (2 * ARENA_ALIGN) * (2 * ARENA_ALIGN);
	JSAMPARRAY a = (JSAMPARRAY)arena_alloc(c, pool, rows * sizeof(JSAMPROW));
	JSAMPLE *data = (JSAMPLE *)arena_alloc(c, pool, w * rows * sizeof(JSAMPLE));
	for (JDIMENSION r = 0; r < rows; r++) {
		a[r] = data + (size_t)r * w;
	}
	return a;
}

static JBLOCKARRAY arena_barray(j_common_ptr c, int pool, JDIMENSION per_row, JDIMENSION rows)
{
	JBLOCKARRAY a = (JBLOCKARRAY)arena_alloc(c, pool, rows * sizeof(JBLOCKROW));
	JBLOCK *data = (JBLOCK *)arena_alloc(c, pool, (size_t)per_row * rows * sizeof(JBLOCK));
	for (JDIMENSION r = 0; r < rows; r++) {
		a[r] = data + (size_t)r * per_row;
	}
	return a;
}

static jvirt_sarray_ptr arena_virt_s(j_common_ptr c, int, boolean, JDIMENSION, JDIMENSION,
                                     JDIMENSION)
{
	ERREXIT(c, JERR_NOT_COMPILED);
	return NULL;
}

static jvirt_barray_ptr arena_virt_b(j_common_ptr c, int, boolean, JDIMENSION, JDIMENSION,
                                     JDIMENSION)
{
	ERREXIT(c, JERR_NOT_COMPILED); /* progressive or multi-scan: not MJPEG */
	return NULL;
}

static void arena_realize(j_common_ptr)
{
}

static JSAMPARRAY arena_access_s(j_common_ptr c, jvirt_sarray_ptr, JDIMENSION, JDIMENSION, boolean)
{
	ERREXIT(c, JERR_BAD_VIRTUAL_ACCESS);
	return NULL;
}

static JBLOCKARRAY arena_access_b(j_common_ptr c, jvirt_barray_ptr, JDIMENSION, JDIMENSION, boolean)
{
	ERREXIT(c, JERR_BAD_VIRTUAL_ACCESS);
	return NULL;
}

static void arena_free_pool(j_common_ptr c, int pool)
{
	struct arena_mgr *m = (struct arena_mgr *)c->mem;
	if (pool >= 0 && pool < JPOOL_NUMPOOLS) {
		m->used[pool] = 0;
	}
}

/* jpeg_destroy: hand back to libjpeg's own manager, which frees what it holds. */
static void arena_destruct(j_common_ptr c)
{
	struct arena_mgr *m = (struct arena_mgr *)c->mem;
	c->mem = m->orig;
	(*c->mem->self_destruct)(c);
}

static void jerr_exit(j_common_ptr c)
{
	struct jerr_jmp *e = (struct jerr_jmp *)c->err;
	longjmp(e->jb, 1);
}

static void jerr_message(j_common_ptr c, int level)
{
	if (level < 0) {
		((struct jerr_jmp *)c->err)->warnings++; /* corrupt data: the frame is bad */
	}
}

/* Puts the arena manager in place of libjpeg's, keeping libjpeg's for destroy. */
static int arena_install(struct imgconv_jpeg *j)
{
	struct arena_mgr *m = &j->arena;
	m->mem = (uint8_t *)malloc(ARENA_PERM + ARENA_IMAGE);
	if (!m->mem) {
		return -ENOMEM;
	}
	m->off[JPOOL_PERMANENT] = 0;
	m->cap[JPOOL_PERMANENT] = ARENA_PERM;
	m->off[JPOOL_IMAGE] = ARENA_PERM;
	m->cap[JPOOL_IMAGE] = ARENA_IMAGE;
	m->orig = j->d.mem;
	m->pub = *m->orig;
	m->pub.alloc_small = arena_alloc;
	m->pub.alloc_large = arena_alloc;
	m->pub.alloc_sarray = arena_sarray;
	m->pub.alloc_barray = arena_barray;
	m->pub.request_virt_sarray = arena_virt_s;
	m->pub.request_virt_barray = arena_virt_b;
	m->pub.realize_virt_arrays = arena_realize;
	m->pub.access_virt_sarray = arena_access_s;
	m->pub.access_virt_barray = arena_access_b;
	m->pub.free_pool = arena_free_pool;
	m->pub.self_destruct = arena_destruct;
	j->d.mem = &m->pub;
	return 0;
}

extern "C" int imgconv_jpeg_new(struct imgconv_jpeg **ret)
{
	struct imgconv_jpeg *j = (struct imgconv_jpeg *)calloc(1, sizeof(*j));
	if (!j) {
		return -ENOMEM;
	}
	j->d.err = jpeg_std_error(&j->jerr.pub);
	j->jerr.pub.error_exit = jerr_exit;
	j->jerr.pub.emit_message = jerr_message;
	if (setjmp(j->jerr.jb)) {
		imgconv_jpeg_free(j);
		return -ENOMEM;
	}
	jpeg_create_decompress(&j->d);
	j->created = 1;
	int rc = arena_install(j);
	if (rc < 0) {
		imgconv_jpeg_free(j);
		return rc;
	}
	*ret = j;
	return 0;
}

/* Ends a failed decode: message, image pool back, errno. */
static int jpeg_fail(struct imgconv_jpeg *j, int rc)
{
	if (rc == -EBADMSG && j->jerr.pub.msg_code) {
		char msg[JMSG_LENGTH_MAX];
		(*j->jerr.pub.format_message)((j_common_ptr)&j->d, msg);
		snprintf(j->error, sizeof(j->error), "%s", msg);
	}
	jpeg_abort_decompress(&j->d);
	return rc;
}

/* Header checks and output settings. 0, -ERANGE or -EBADMSG. */
static int jpeg_setup(struct imgconv_jpeg *j, int width, int height, int scale)
{
	struct jpeg_decompress_struct *d = &j->d;
	if (jpeg_read_header(d, TRUE) != JPEG_HEADER_OK) {
		return -EBADMSG;
	}
	if ((int)d->image_width != width || (int)d->image_height != height) {
		snprintf(j->error, sizeof(j->error), "JPEG is %ux%u, expected %dx%d",
		         d->image_width, d->image_height, width, height);
		return -ERANGE;
	}
	d->out_color_space = JCS_GRAYSCALE; /* chroma is entropy-decoded only */
	d->dct_method = JDCT_IFAST;
	d->do_fancy_upsampling = FALSE;
	d->scale_num = 1;
	d->scale_denom = (unsigned)scale;
	return 0;
}

extern "C" int imgconv_jpeg_gray(struct imgconv_jpeg *j, const uint8_t *jpeg, size_t len,
                                 uint8_t *dst, int width, int height, int dst_stride, int scale)
{
	if (!j || !jpeg || len == 0 || len > (size_t)INT32_MAX) {
		return -EBADMSG;
	}
	struct jpeg_decompress_struct *d = &j->d;
	if (scale != 1 && scale != 2 && scale != 4 && scale != 8) {
		return -EINVAL;
	}
	j->jerr.warnings = 0;
	j->jerr.pub.msg_code = 0;
	if (setjmp(j->jerr.jb)) {
		return jpeg_fail(j, -EBADMSG);
	}
	jpeg_mem_src(d, jpeg, (unsigned long)len);
	int rc = jpeg_setup(j, width, height, scale);
	if (rc < 0) {
		return jpeg_fail(j, rc);
	}
	jpeg_start_decompress(d);
	if ((int)d->output_width != width / scale || (int)d->output_height != height / scale ||
	    d->output_components != 1) {
		return jpeg_fail(j, -ERANGE);
	}
	while (d->output_scanline < d->output_height) {
		JSAMPROW rows[JPEG_MAX_ROWS];
		JDIMENSION n = d->output_height - d->output_scanline;
		n = n < JPEG_MAX_ROWS ? n : JPEG_MAX_ROWS;
		for (JDIMENSION r = 0; r < n; r++) {
			rows[r] = dst + (size_t)(d->output_scanline + r) * dst_stride;
		}
		jpeg_read_scanlines(d, rows, n);
	}
	rc = j->jerr.warnings ? -EBADMSG : 0;
	if (rc < 0) {
		snprintf(j->error, sizeof(j->error), "corrupt JPEG data (%d warnings)",
		         j->jerr.warnings);
	}
	jpeg_abort_decompress(d); /* frees the image pool; the trailer is not needed */
	return rc;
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
		snprintf(j->error, sizeof(j->error), "%s", tjGetErrorStr2(j->enc));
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
	if (j->created) {
		jpeg_destroy_decompress(&j->d);
	}
	free(j->arena.mem);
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

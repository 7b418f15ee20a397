/* png16.c - 16-bit grey PNG (and the mosaic preview's 8-bit colour PNG)
 * through libpng, behind store.h.
 *
 * Not through OpenCV's imgcodecs: on Debian that module links some 140 shared
 * libraries (GDAL, GDCM, poppler, OpenEXR, video codecs) for the formats it
 * can read, and their relocated pages were over a third of the daemon's
 * resident memory; libpng is all the store needs.
 *
 * The header is parsed here before libpng sees the data: the signature, an
 * IHDR that comes first with a good CRC, the expected size, 16 bits and
 * colour type 0. So a hostile file never makes the decoder allocate more than
 * the caller's image, and the caller hears what is wrong in words. libpng
 * reports errors by longjmp: each function below keeps only plain C data in
 * the frame that calls setjmp, and frees it on both paths. */
#include <errno.h>
#include <inttypes.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <png.h>
#include <zlib.h>

#include "store/mosaic_private.h"
#include "store/store_private.h"
#include "tofmosaic/store/store.h"

static const unsigned char png_signature[8] = { 0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n' };
/* signature, IHDR length + type + 13 bytes of data + CRC */
#define PNG_HEADER_LEN (8 + 4 + 4 + 13 + 4)
#define PNG_MAX_SIDE 4096

static uint32_t be32(const unsigned char *p)
{
	return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | (uint32_t)p[3];
}

static const char *colour_name(unsigned t)
{
	switch (t) {
	case 0: return "grey";
	case 2: return "RGB";
	case 3: return "palette";
	case 4: return "grey+alpha";
	case 6: return "RGBA";
	default: return "invalid";
	}
}

static int check_header(const unsigned char *b, size_t len, int width, int height, char *err, size_t errlen)
{
	if (len < sizeof(png_signature) || memcmp(b, png_signature, sizeof(png_signature)) != 0) {
		tm_seterr(err, errlen, "not a PNG file (bad signature)");
		return -EINVAL;
	}
	if (len < PNG_HEADER_LEN) {
		tm_seterr(err, errlen, "truncated PNG (%zu bytes, no complete header)", len);
		return -EINVAL;
	}
	const unsigned char *chunk = b + 8;
	if (be32(chunk) != 13 || memcmp(chunk + 4, "IHDR", 4) != 0) {
		tm_seterr(err, errlen, "corrupt PNG: first chunk is not a 13-byte IHDR");
		return -EINVAL;
	}
	uint32_t crc = (uint32_t)crc32(0L, chunk + 4, 4 + 13);
	if (crc != be32(chunk + 8 + 13)) {
		tm_seterr(err, errlen, "corrupt PNG: IHDR CRC mismatch");
		return -EINVAL;
	}
	const unsigned char *h = chunk + 8;
	uint32_t w = be32(h), hh = be32(h + 4);
	unsigned depth = h[8], colour = h[9], compression = h[10], filter = h[11], interlace = h[12];
	if (w != (uint32_t)width || hh != (uint32_t)height) {
		tm_seterr(err, errlen, "%" PRIu32 "x%" PRIu32 ", expected %dx%d", w, hh, width, height);
		return -EINVAL;
	}
	if (depth != 16) {
		tm_seterr(err, errlen, "%u-bit, expected 16-bit", depth);
		return -EINVAL;
	}
	if (colour != 0) {
		tm_seterr(err, errlen, "colour type %u (%s), expected 0 (grey)", colour, colour_name(colour));
		return -EINVAL;
	}
	if (compression != 0 || filter != 0 || interlace > 1) {
		tm_seterr(err, errlen, "corrupt PNG: compression %u, filter %u, interlace %u", compression,
		       filter, interlace);
		return -EINVAL;
	}
	return 0;
}


/* ancillary chunks (text, ICC profiles) larger than this are refused: a
 * depth map has none, and a zTXt bomb must not allocate freely */
#define PNG_CHUNK_MAX (1u << 20)

/* libpng's error and warning callbacks: the message is kept for the caller */
struct png_ctx {
	char msg[160];
	bool oom;
};

static void on_error(png_structp png, png_const_charp msg)
{
	struct png_ctx *c = png_get_error_ptr(png);
	if (c)
		snprintf(c->msg, sizeof(c->msg), "%s", msg ? msg : "?");
	png_longjmp(png, 1);
}

static void on_warning(png_structp png, png_const_charp msg)
{
	(void)png;
	(void)msg;   /* e.g. a bad CRC on an ancillary chunk, which libpng drops */
}

static bool host_little_endian(void)
{
	const uint16_t one = 1;
	return *(const uint8_t *)&one == 1;
}

/* --- writing into memory --- */

struct png_out {
	unsigned char *p;
	size_t len, cap;
	struct png_ctx *ctx;
};

static void mem_write(png_structp png, png_bytep data, size_t n)
{
	struct png_out *o = png_get_io_ptr(png);
	if (n > o->cap - o->len) {
		size_t cap = o->cap ? o->cap : 65536;
		while (cap - o->len < n) {
			if (cap > SIZE_MAX / 2) {
				o->ctx->oom = true;
				png_error(png, "out of memory");
			}
			cap *= 2;
		}
		unsigned char *q = realloc(o->p, cap);
		if (!q) {
			o->ctx->oom = true;
			png_error(png, "out of memory");
		}
		o->p = q;
		o->cap = cap;
	}
	memcpy(o->p + o->len, data, n);
	o->len += n;
}

static void mem_flush(png_structp png)
{
	(void)png;
}

/* width x height pixels of `channels` samples of `depth` bits (8: bytes;
 * 16: host uint16), rows `stride` bytes apart. bgr: 3 channels in
 * OpenCV's order. One row filter for every row (PNG_FILTER_*), zlib at
 * level. 0, -ENOMEM, -EIO. */
static int encode(const void *px, int width, int height, size_t stride, int depth, int channels, bool bgr,
		  int filter, int level, void **out, size_t *len)
{
	struct png_ctx ctx = { "", false };
	struct png_out o = { NULL, 0, 0, &ctx };
	png_bytep *rows = malloc((size_t)height * sizeof(*rows));
	png_structp png = rows ? png_create_write_struct(PNG_LIBPNG_VER_STRING, &ctx, on_error, on_warning) : NULL;
	png_infop info = png ? png_create_info_struct(png) : NULL;
	if (!info) {
		png_destroy_write_struct(png ? &png : NULL, NULL);
		free(rows);
		return -ENOMEM;
	}
	if (setjmp(png_jmpbuf(png))) {
		png_destroy_write_struct(&png, &info);
		free(rows);
		free(o.p);
		return ctx.oom ? -ENOMEM : -EIO;
	}
	for (int y = 0; y < height; y++)
		rows[y] = (png_bytep)px + (size_t)y * stride;
	png_set_write_fn(png, &o, mem_write, mem_flush);
	png_set_IHDR(png, info, (png_uint_32)width, (png_uint_32)height, depth,
		     channels == 3 ? PNG_COLOR_TYPE_RGB : PNG_COLOR_TYPE_GRAY, PNG_INTERLACE_NONE,
		     PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
	png_set_filter(png, PNG_FILTER_TYPE_BASE, filter);
	png_set_compression_level(png, level);
	png_write_info(png, info);
	if (depth == 16 && host_little_endian())
		png_set_swap(png);
	if (bgr)
		png_set_bgr(png);
	png_write_image(png, rows);
	png_write_end(png, NULL);
	png_destroy_write_struct(&png, &info);
	free(rows);
	*out = o.p;
	*len = o.len;
	return 0;
}

int png16_encode(const uint16_t *px, int width, int height, void **out, size_t *len)
{
	*out = NULL;
	*len = 0;
	if (!px || width <= 0 || height <= 0 || width > PNG_MAX_SIDE || height > PNG_MAX_SIDE)
		return -EINVAL;
	/* one filter, Paeth, and zlib level 1: the mosaic's two 515 x 167
	 * images take 9 ms instead of 12-16 (libpng's choice of filter per row
	 * at level 3), for 3 % more bytes */
	return encode(px, width, height, (size_t)width * sizeof(uint16_t), 16, 1, false, PNG_FILTER_PAETH, 1, out,
		      len);
}

int png_rgb8_encode(const uint8_t *px, int width, int height, size_t stride, bool bgr, void **out, size_t *len)
{
	*out = NULL;
	*len = 0;
	if (!px || width <= 0 || height <= 0 || width > 2 * PNG_MAX_SIDE || height > 2 * PNG_MAX_SIDE ||
	    stride < (size_t)width * 3)
		return -EINVAL;
	/* the preview is 2x enlarged, so its rows repeat and Sub compresses
	 * it well: one filter at level 1 takes 7-10 ms for a 1030 x 446
	 * preview instead of 20-25 (per-row choice at level 6), for 18 % more
	 * bytes */
	return encode(px, width, height, stride, 8, 3, bgr, PNG_FILTER_SUB, 1, out, len);
}

/* --- reading from memory --- */

struct png_in {
	const unsigned char *p;
	size_t len, pos;
};

static void mem_read(png_structp png, png_bytep out, size_t n)
{
	struct png_in *in = png_get_io_ptr(png);
	if (n > in->len - in->pos)
		png_error(png, "unexpected end of file");
	memcpy(out, in->p + in->pos, n);
	in->pos += n;
}

int png16_decode(const void *buf, size_t len, int width, int height, uint16_t *px, char *err, size_t errlen)
{
	if (!buf || !px || width <= 0 || height <= 0 || width > PNG_MAX_SIDE || height > PNG_MAX_SIDE) {
		tm_seterr(err, errlen, "invalid arguments");
		return -EINVAL;
	}
	int r = check_header(buf, len, width, height, err, errlen);
	if (r < 0)
		return r;
	const size_t npx = (size_t)width * (size_t)height;
	/* decoded apart: px is the caller's and stays as it was on an error */
	struct png_ctx ctx = { "", false };
	struct png_in in = { buf, len, 0 };
	uint16_t *img = malloc(npx * sizeof(*img));
	png_bytep *rows = img ? malloc((size_t)height * sizeof(*rows)) : NULL;
	png_structp png = rows ? png_create_read_struct(PNG_LIBPNG_VER_STRING, &ctx, on_error, on_warning) : NULL;
	png_infop info = png ? png_create_info_struct(png) : NULL;
	if (!info) {
		png_destroy_read_struct(png ? &png : NULL, NULL, NULL);
		free(rows);
		free(img);
		tm_seterr(err, errlen, "out of memory decoding PNG");
		return -ENOMEM;
	}
	if (setjmp(png_jmpbuf(png))) {
		png_destroy_read_struct(&png, &info, NULL);
		free(rows);
		free(img);
		tm_seterr(err, errlen, "corrupt or truncated PNG data (%s)", ctx.msg);
		return -EINVAL;
	}
	for (int y = 0; y < height; y++)
		rows[y] = (png_bytep)(img + (size_t)y * (size_t)width);
	png_set_read_fn(png, &in, mem_read);
	png_set_user_limits(png, (png_uint_32)width, (png_uint_32)height);
	png_set_chunk_malloc_max(png, PNG_CHUNK_MAX);
	png_read_info(png, info);
	/* libpng read the same IHDR that check_header passed */
	if (png_get_image_width(png, info) != (png_uint_32)width ||
	    png_get_image_height(png, info) != (png_uint_32)height || png_get_bit_depth(png, info) != 16 ||
	    png_get_color_type(png, info) != PNG_COLOR_TYPE_GRAY)
		png_error(png, "header changed under the decoder");
	if (host_little_endian())
		png_set_swap(png);
	(void)png_set_interlace_handling(png);
	png_read_update_info(png, info);
	if (png_get_rowbytes(png, info) != (size_t)width * sizeof(uint16_t))
		png_error(png, "unexpected row size");
	png_read_image(png, rows);
	png_read_end(png, NULL);
	png_destroy_read_struct(&png, &info, NULL);
	memcpy(px, img, npx * sizeof(*img));
	free(rows);
	free(img);
	return 0;
}

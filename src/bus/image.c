/* image.c - GRAY16 images on the wire: little-endian pixels, optionally one
 * zlib stream. A frame's three images are ~50 KB each raw; zlib brings a
 * frame message under udpm's comfortable size on a quiet network. */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

#include "bus/image.h"

int image_pack16(tofmosaic_image_t *img, const uint16_t *px, int width, int height, bool zlib)
{
	size_t n = (size_t)width * (size_t)height, raw = n * 2;
	uint8_t *le = malloc(raw);
	if (!le)
		return -ENOMEM;
	for (size_t i = 0; i < n; i++) {
		le[2 * i] = (uint8_t)(px[i] & 0xff);
		le[2 * i + 1] = (uint8_t)(px[i] >> 8);
	}
	memset(img, 0, sizeof(*img));
	img->width = width;
	img->height = height;
	img->pixel_format = TOFMOSAIC_IMAGE_T_FORMAT_GRAY16;
	img->raw_size = (int32_t)raw;
	if (!zlib) {
		img->compression = TOFMOSAIC_IMAGE_T_COMPRESSION_NONE;
		img->size = (int32_t)raw;
		img->data = le;
		return 0;
	}
	uLongf clen = compressBound((uLong)raw);
	uint8_t *c = malloc(clen);
	if (!c) {
		free(le);
		return -ENOMEM;
	}
	/* level 1: on a Pi the difference to 6 is a few percent of size and
	 * several times the time */
	int rc = compress2(c, &clen, le, (uLong)raw, 1);
	free(le);
	if (rc != Z_OK) {
		free(c);
		return -EIO;
	}
	img->compression = TOFMOSAIC_IMAGE_T_COMPRESSION_ZLIB;
	img->size = (int32_t)clen;
	img->data = c;
	return 0;
}

int image_unpack16(const tofmosaic_image_t *img, int width, int height, uint16_t *px,
		   char *err, size_t errlen)
{
	size_t n = (size_t)width * (size_t)height, raw = n * 2;
	if (img->width != width || img->height != height) {
		snprintf(err, errlen, "image is %dx%d, expected %dx%d", img->width, img->height, width, height);
		return -EINVAL;
	}
	if (img->pixel_format != TOFMOSAIC_IMAGE_T_FORMAT_GRAY16) {
		snprintf(err, errlen, "pixel format %d, expected GRAY16", img->pixel_format);
		return -EINVAL;
	}
	if (img->raw_size != (int32_t)raw || img->size < 0 || (img->size > 0 && !img->data)) {
		snprintf(err, errlen, "raw size %d does not match %dx%d GRAY16", img->raw_size, width, height);
		return -EINVAL;
	}
	const uint8_t *le = img->data;
	uint8_t *tmp = NULL;
	if (img->compression == TOFMOSAIC_IMAGE_T_COMPRESSION_ZLIB) {
		tmp = malloc(raw);
		if (!tmp)
			return -ENOMEM;
		uLongf out = (uLongf)raw;
		int rc = uncompress(tmp, &out, img->data, (uLong)img->size);
		if (rc != Z_OK || out != raw) {
			snprintf(err, errlen, "zlib data is corrupt or of the wrong length");
			free(tmp);
			return -EINVAL;
		}
		le = tmp;
	} else if (img->compression != TOFMOSAIC_IMAGE_T_COMPRESSION_NONE) {
		snprintf(err, errlen, "unknown compression %d", img->compression);
		return -EINVAL;
	} else if (img->size != (int32_t)raw) {
		snprintf(err, errlen, "%d data bytes, expected %zu", img->size, raw);
		return -EINVAL;
	}
	for (size_t i = 0; i < n; i++)
		px[i] = (uint16_t)(le[2 * i] | (le[2 * i + 1] << 8));
	free(tmp);
	return 0;
}

void image_release(tofmosaic_image_t *img)
{
	free(img->data);
	img->data = NULL;
	img->size = 0;
}

/* fuzz_png16.c - png16_decode on arbitrary bytes, for the SR4000's 176x144
 * and for a tiny 3x2 (where the fuzzer can reach the pixel data quickly).
 * What decodes must encode and decode again to the same pixels.
 *
 * Each input is tried as it is and once more with every chunk CRC made
 * right: a mutated byte then gets past the CRC checks (ours on IHDR and
 * libpng's) into the code behind them. */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <zlib.h>

#include "tofmosaic/store/store.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static uint16_t px[176 * 144], again[176 * 144];

static void one(const uint8_t *data, size_t size, int w, int h)
{
	char err[256];
	err[0] = '\0';
	int r = png16_decode(data, size, w, h, px, err, sizeof(err));
	if (r < 0) {
		if (err[0] == '\0')
			abort(); /* every refusal says why */
		return;
	}
	void *png;
	size_t len;
	if (png16_encode(px, w, h, &png, &len) != 0)
		abort();
	if (png16_decode(png, len, w, h, again, err, sizeof(err)) != 0 ||
	    memcmp(px, again, (size_t)w * (size_t)h * sizeof(uint16_t)) != 0)
		abort();
	free(png);
}

static uint32_t be32(const uint8_t *p)
{
	return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3];
}

/* Rewrites the CRC of every whole chunk; false if none needed it. */
static int fix_crcs(uint8_t *b, size_t size)
{
	int changed = 0;
	for (size_t pos = 8; pos + 12 <= size;) {
		uint32_t n = be32(b + pos);
		if (n > size - pos - 12)
			break;
		uint32_t crc = (uint32_t)crc32(0L, b + pos + 4, 4 + n);
		uint8_t *c = b + pos + 8 + n;
		if (be32(c) != crc) {
			c[0] = (uint8_t)(crc >> 24);
			c[1] = (uint8_t)(crc >> 16);
			c[2] = (uint8_t)(crc >> 8);
			c[3] = (uint8_t)crc;
			changed = 1;
		}
		pos += 12 + (size_t)n;
	}
	return changed;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	one(data, size, 176, 144);
	one(data, size, 3, 2);
	uint8_t *copy = malloc(size ? size : 1);
	if (!copy)
		return 0;
	memcpy(copy, data, size);
	if (fix_crcs(copy, size)) {
		one(copy, size, 176, 144);
		one(copy, size, 3, 2);
	}
	free(copy);
	return 0;
}

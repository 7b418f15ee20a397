/* png16.cpp - 16-bit grey PNG through OpenCV's codec, behind a C interface.
 *
 * The header is parsed here before OpenCV sees the data: the signature, an
 * IHDR that comes first with a good CRC, the expected size, 16 bits and
 * colour type 0. So a hostile file never makes the decoder allocate more than
 * the caller's image, and the caller hears what is wrong in words. No C++
 * exception leaves this file. */
#include <cerrno>
#include <cinttypes>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <new>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <zlib.h>

extern "C" {
#include "tofmosaic/store.h"
}

namespace {

const unsigned char png_signature[8] = { 0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n' };
/* signature, IHDR length + type + 13 bytes of data + CRC */
const size_t png_header_len = 8 + 4 + 4 + 13 + 4;
const int png_max_side = 4096;

uint32_t be32(const unsigned char *p)
{
	return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | (uint32_t)p[3];
}

void seterr(char *err, size_t errlen, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
void seterr(char *err, size_t errlen, const char *fmt, ...)
{
	if (!err || errlen == 0)
		return;
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(err, errlen, fmt, ap);
	va_end(ap);
}

const char *colour_name(unsigned t)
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

int check_header(const unsigned char *b, size_t len, int width, int height, char *err, size_t errlen)
{
	if (len < sizeof(png_signature) || memcmp(b, png_signature, sizeof(png_signature)) != 0) {
		seterr(err, errlen, "not a PNG file (bad signature)");
		return -EINVAL;
	}
	if (len < png_header_len) {
		seterr(err, errlen, "truncated PNG (%zu bytes, no complete header)", len);
		return -EINVAL;
	}
	const unsigned char *chunk = b + 8;
	if (be32(chunk) != 13 || memcmp(chunk + 4, "IHDR", 4) != 0) {
		seterr(err, errlen, "corrupt PNG: first chunk is not a 13-byte IHDR");
		return -EINVAL;
	}
	uint32_t crc = (uint32_t)crc32(0L, chunk + 4, 4 + 13);
	if (crc != be32(chunk + 8 + 13)) {
		seterr(err, errlen, "corrupt PNG: IHDR CRC mismatch");
		return -EINVAL;
	}
	const unsigned char *h = chunk + 8;
	uint32_t w = be32(h), hh = be32(h + 4);
	unsigned depth = h[8], colour = h[9], compression = h[10], filter = h[11], interlace = h[12];
	if (w != (uint32_t)width || hh != (uint32_t)height) {
		seterr(err, errlen, "%" PRIu32 "x%" PRIu32 ", expected %dx%d", w, hh, width, height);
		return -EINVAL;
	}
	if (depth != 16) {
		seterr(err, errlen, "%u-bit, expected 16-bit", depth);
		return -EINVAL;
	}
	if (colour != 0) {
		seterr(err, errlen, "colour type %u (%s), expected 0 (grey)", colour, colour_name(colour));
		return -EINVAL;
	}
	if (compression != 0 || filter != 0 || interlace > 1) {
		seterr(err, errlen, "corrupt PNG: compression %u, filter %u, interlace %u", compression,
		       filter, interlace);
		return -EINVAL;
	}
	return 0;
}

} // namespace

extern "C" int png16_encode(const uint16_t *px, int width, int height, void **out, size_t *len)
{
	*out = nullptr;
	*len = 0;
	if (!px || width <= 0 || height <= 0 || width > png_max_side || height > png_max_side)
		return -EINVAL;
	try {
		const cv::Mat img(height, width, CV_16UC1, const_cast<uint16_t *>(px));
		std::vector<uchar> buf;
		/* zlib level 3: depth maps shrink nearly as much as at 9 for a
		 * fraction of the time on a Pi */
		const std::vector<int> params = { cv::IMWRITE_PNG_COMPRESSION, 3 };
		if (!cv::imencode(".png", img, buf, params) || buf.empty())
			return -EIO;
		void *p = malloc(buf.size());
		if (!p)
			return -ENOMEM;
		memcpy(p, buf.data(), buf.size());
		*out = p;
		*len = buf.size();
		return 0;
	} catch (const std::bad_alloc &) {
		return -ENOMEM;
	} catch (...) {
		return -EIO;
	}
}

extern "C" int png16_decode(const void *buf, size_t len, int width, int height, uint16_t *px,
			    char *err, size_t errlen)
{
	if (!buf || !px || width <= 0 || height <= 0 || width > png_max_side || height > png_max_side) {
		seterr(err, errlen, "invalid arguments");
		return -EINVAL;
	}
	int r = check_header(static_cast<const unsigned char *>(buf), len, width, height, err, errlen);
	if (r < 0)
		return r;
	/* cv::Mat counts in int */
	if (len > (size_t)INT32_MAX) {
		seterr(err, errlen, "file too large (%zu bytes)", len);
		return -EINVAL;
	}
	try {
		const cv::Mat raw(1, (int)len, CV_8UC1, const_cast<void *>(buf));
		const cv::Mat img = cv::imdecode(raw, cv::IMREAD_UNCHANGED);
		if (img.empty()) {
			seterr(err, errlen, "corrupt or truncated PNG data");
			return -EINVAL;
		}
		if (img.type() != CV_16UC1 || img.cols != width || img.rows != height) {
			seterr(err, errlen, "decoded as %dx%d with %d channel(s) of %d bits, expected %dx%d grey 16-bit",
			       img.cols, img.rows, img.channels(), img.depth() == CV_16U ? 16 : 8, width,
			       height);
			return -EINVAL;
		}
		const size_t row = (size_t)width * sizeof(uint16_t);
		for (int y = 0; y < height; y++)
			memcpy(px + (size_t)y * (size_t)width, img.ptr(y), row);
		return 0;
	} catch (const std::bad_alloc &) {
		seterr(err, errlen, "out of memory decoding PNG");
		return -ENOMEM;
	} catch (...) {
		seterr(err, errlen, "PNG decoder failed");
		return -EIO;
	}
}

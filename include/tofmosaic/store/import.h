/* import.h - real SR4000 recordings, parsed without trusting them.
 *
 * Two formats (../shared/data/sr4000/README.md):
 *
 *   bdat      raw little-endian, row-major 176 x 144, no header: z, x, y as
 *             float32 [m] (SR_CoordTrfFlt), then amplitude and confidence as
 *             uint16; exactly IMP_BDAT_SIZE bytes.
 *   mesa-dat  MESA SwissRanger's text export: sections headed
 *             "% Calibrated Distance" (z [m]), "% Calibrated xVector",
 *             "% Calibrated yVector" [m], "% Amplitude", "% Confidence map",
 *             each 144 lines of 176 tab-separated numbers, and optionally
 *             "% additional data / time stamp [ms]" (its first number).
 *
 * What a record holds, and how it differs from the file:
 *  - x, y, z per pixel in OpenCV camera axes: the files have x and y
 *    positive at column 0 and row 0 (the camera's own frame), so both are
 *    negated; z is as recorded. NaN stays NaN.
 *  - depth = z in mm, 0 where z is not finite, below TM_MIN_DEPTH_M (zero,
 *    negative, or the near-zero reading of a 30 MHz camera's range wrapped
 *    past 5 m) or beyond 16 bits (65.535 m).
 *  - amplitude and confidence as recorded. The text format's numbers are
 *    rounded and clipped to 16 bits (NaN and negatives to 0); an amplitude
 *    beyond 16 bits becomes 0x7FFF, not 0xFFFF, so that bit 15 (saturated)
 *    is set only where the data hold a 16-bit value with it set.
 *
 * The parsers never read outside [buf, buf + len) and never trust a count
 * from the data; every refusal is "NAME: what is wrong" (mesa-dat:
 * "NAME:LINE: ...") in err. No logging, no global state. */
#ifndef TOFMOSAIC_IMPORT_H
#define TOFMOSAIC_IMPORT_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define IMP_WIDTH 176
#define IMP_HEIGHT 144
#define IMP_PIXELS (IMP_WIDTH * IMP_HEIGHT)
#define IMP_BDAT_SIZE ((size_t)IMP_PIXELS * (3 * 4 + 2 * 2)) /* 405,504 */
/* A finite x, y or z beyond this is not an SR4000 reading (10 m is the
 * longest range, at 15 MHz): the file is damaged or in another format. */
#define IMP_MAX_COORD_M 100.0
/* A mesa-dat file larger than this is refused (a frame is about 0.7 MB). */
#define IMP_MAX_TEXT_SIZE (64u * 1024u * 1024u)

enum imp_format {
	IMP_BDAT = 1,
	IMP_MESA_DAT = 2,
};

struct imp_record {
	int width, height;        /* IMP_WIDTH x IMP_HEIGHT */
	float *x, *y, *z;         /* [m], OpenCV camera axes, row-major */
	uint16_t *depth;          /* z-depth [mm], 0 = no data */
	uint16_t *amplitude;      /* bit 15 = saturated, as recorded */
	uint16_t *confidence;
	bool has_time;
	double time_ms;           /* mesa-dat time stamp (bdat has none) */
	int invalid;              /* pixels whose depth is 0 */
	int saturated;            /* pixels with amplitude bit 15 set */
};

/* "bdat" / "mesa-dat" -> the format, or -EINVAL. */
int imp_format_from_name(const char *name);
const char *imp_format_name(enum imp_format f);

/* Parse len bytes at buf; name labels the messages (a file name). On
 * success *out owns malloc'd arrays (free with imp_record_free()); on
 * failure *out is empty (freeing it is harmless) and err says why.
 * 0, -EINVAL (the data are not a frame of that format) or -ENOMEM. */
int imp_parse_bdat(const void *buf, size_t len, const char *name, struct imp_record *out, char *err,
		   size_t errlen);
int imp_parse_mesa_dat(const void *buf, size_t len, const char *name, struct imp_record *out, char *err,
		       size_t errlen);
int imp_parse(enum imp_format f, const void *buf, size_t len, const char *name, struct imp_record *out,
	      char *err, size_t errlen);

/* Reads path (bounded by the format's size) and parses it, messages
 * labelled with path. 0 or -errno with "PATH: what is wrong" in err. */
int imp_read_file(enum imp_format f, const char *path, struct imp_record *out, char *err, size_t errlen);

void imp_record_free(struct imp_record *r);

#endif

/* fuzz_import.c - both SR4000 recording parsers on arbitrary bytes.
 *
 * Beyond "does not crash or read past the buffer": what a parser accepts
 * must keep the promises of import.h (depth 0 or z in mm within range,
 * counts that match the images, x and y finite or NaN), and a refusal must
 * leave nothing behind and say, naming the input, what is wrong. The seeds
 * (tests/fuzz/corpus/import/) come from tests/fuzz/make_import_corpus.py. */
#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/common/frame.h"
#include "tofmosaic/store/import.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static void check_record(const struct imp_record *r)
{
	if (r->width != IMP_WIDTH || r->height != IMP_HEIGHT || !r->x || !r->y || !r->z || !r->depth ||
	    !r->amplitude || !r->confidence)
		abort();
	int invalid = 0, saturated = 0;
	for (size_t i = 0; i < IMP_PIXELS; i++) {
		double z = r->z[i];
		if (r->depth[i] == 0) {
			invalid++;
		} else {
			/* a depth only where z is a distance, and equal to it in mm
			 * (z is a float of what the text said: 0.01 mm of slack) */
			if (!isfinite(z) || z < TM_MIN_DEPTH_M || fabs(z * 1000.0 - r->depth[i]) > 0.51)
				abort();
		}
		if ((isfinite(r->x[i]) && fabs(r->x[i]) > IMP_MAX_COORD_M) ||
		    (isfinite(r->y[i]) && fabs(r->y[i]) > IMP_MAX_COORD_M) || (isfinite(z) && fabs(z) > IMP_MAX_COORD_M))
			abort();
		saturated += (r->amplitude[i] & 0x8000) != 0;
	}
	if (invalid != r->invalid || saturated != r->saturated)
		abort();
	if (r->has_time && !(isfinite(r->time_ms) && r->time_ms >= 0))
		abort();
}

static void check_refusal(const struct imp_record *r, const char *err)
{
	static const struct imp_record empty;
	if (memcmp(r, &empty, sizeof(empty)) != 0)
		abort(); /* a refusal leaves nothing to free */
	if (strncmp(err, "fuzz", 4) != 0 || strlen(err) < 8)
		abort(); /* and says which input and why */
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	int (*const parsers[2])(const void *, size_t, const char *, struct imp_record *, char *, size_t) = {
		imp_parse_bdat, imp_parse_mesa_dat,
	};
	for (int k = 0; k < 2; k++) {
		struct imp_record r;
		char err[512] = "";
		int rc = parsers[k](data, size, "fuzz", &r, err, sizeof(err));
		if (rc == 0)
			check_record(&r);
		else if (rc == -ENOMEM)
			continue;
		else
			check_refusal(&r, err);
		imp_record_free(&r);
	}
	return 0;
}

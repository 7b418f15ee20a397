/* fuzz_calib.c - calib_parse_json (a turntable calibration file) on
 * arbitrary bytes. What it accepts must be usable as the prior's input as
 * it stands: a unit axis, a point on it nearest the camera centre, a scale
 * in range, finite residuals; a refusal says why and is not valid. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/store/calib.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	struct vis_turntable t;
	char err[512] = "";
	int r = calib_parse_json((const char *)data, size, &t, err, sizeof(err));
	if (r == 0) {
		double n = 0, d = 0;
		for (int k = 0; k < 3; k++) {
			if (!isfinite(t.axis[k]) || !isfinite(t.point[k]))
				abort();
			n += t.axis[k] * t.axis[k];
			d += t.axis[k] * t.point[k];
		}
		if (!t.valid || fabs(n - 1.0) > 1e-9 || fabs(d) > 1e-9 || calib_lever_m(&t) > CALIB_MAX_LEVER_M)
			abort();
		if (!(t.angle_scale >= 0.5 && t.angle_scale <= 2.0) || !(t.rms_deg >= 0) || !(t.rms_m >= 0) ||
		    t.poses < 0)
			abort();
	} else if (t.valid || strnlen(err, sizeof(err)) == 0) {
		abort();
	}
	return 0;
}

/* fuzz_rig_state.c - rig_state_parse_json (the box's learned rig
 * calibration, STORE_ROOT/.rig.json) on arbitrary bytes. What it accepts is
 * usable as it stands: a calibration that is either absent or a unit axis
 * with its point nearest the camera centre and uncertainties that are not
 * negative, a history no longer than its bound with terminated strings;
 * a refusal says why and leaves nothing behind. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/store/calib.h"
#include "tofmosaic/store/rig_state.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	struct rig_state s;
	char err[512] = "";
	int r = rig_state_parse_json((const char *)data, size, &s, err, sizeof(err));
	if (r == 0) {
		const struct vis_turntable *t = &s.calib;
		if (t->valid) {
			double n = 0;
			for (int k = 0; k < 3; k++) {
				if (!isfinite(t->axis[k]) || !isfinite(t->point[k]))
					abort();
				n += t->axis[k] * t->axis[k];
			}
			if (fabs(n - 1.0) > 1e-9 || calib_lever_m(t) > CALIB_MAX_LEVER_M)
				abort();
			if (!(t->sd_axis_deg >= 0) || !(t->sd_point_m >= 0) || !(t->sd_angle_deg >= 0) || t->scans < 0)
				abort();
		}
		if (s.nhistory < 0 || s.nhistory > RIG_HISTORY_MAX || s.since_utime < 0 || s.updated_utime < 0)
			abort();
		for (int i = 0; i < s.nhistory; i++)
			if (strnlen(s.history[i].scan, sizeof(s.history[i].scan)) == sizeof(s.history[i].scan) ||
			    strnlen(s.history[i].note, sizeof(s.history[i].note)) == sizeof(s.history[i].note) ||
			    !isfinite(s.history[i].sigmas))
				abort();
	} else if (s.calib.valid || s.nhistory != 0 || strnlen(err, sizeof(err)) == 0) {
		abort();
	}
	return 0;
}

/* rig_state.h - the box's own rig calibration, kept in STORE_ROOT/.rig.json
 * and refined by every good scan (store/rig_state.c):
 *
 *   {
 *     "format": "tofmosaic-rig-state", "version": 1,
 *     "calibration": { ... },    as calib.h's object, with its sd_* and scans
 *     "since_utime": t,          when this rig's estimate started [µs]
 *     "updated_utime": t,        when a scan last refined it
 *     "history": [ { "utime", "scan", "verdict", "tilt_deg", "lever_m",
 *                    "sd_axis_deg", "sigmas", "note" }, ... ]   newest last
 *   }
 *
 * A scan whose rig disagrees with the kept one beyond both uncertainties
 * (vis_rig_merge: VIS_RIG_CHANGED) starts a new estimate: the rig changed
 * (camera remounted, axis knocked), and the old one is not forced on it.
 * Readers trust nothing; a damaged file is an error naming the key, and
 * the daemon then starts without one rather than with a guess. */
#ifndef TOFMOSAIC_RIG_STATE_H
#define TOFMOSAIC_RIG_STATE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "tofmosaic/vision/scanreg.h"
#include "tofmosaic/vision/vision.h"

#define RIG_STATE_FORMAT "tofmosaic-rig-state"
#define RIG_STATE_VERSION 1
#define RIG_STATE_FILE ".rig.json"
#define RIG_HISTORY_MAX 32

struct rig_history {
	int64_t utime;
	char scan[64];               /* the scan's id */
	char verdict[16];            /* started | refined | changed | skipped */
	double tilt_deg, lever_m, sd_axis_deg;
	double sigmas;               /* disagreement with the kept calibration */
	char note[96];
};

struct rig_state {
	struct vis_turntable calib;  /* valid false: none yet */
	int64_t since_utime, updated_utime;
	int nhistory;
	struct rig_history history[RIG_HISTORY_MAX];
};

/* Reads path: 0, 1 when there is no such file (*out empty), or -errno
 * with "PATH: what is wrong" in err. */
int rig_state_load(const char *path, struct rig_state *out, char *err, size_t errlen);
int rig_state_parse_json(const char *text, size_t len, struct rig_state *out, char *err, size_t errlen);

/* Writes s atomically. 0 or -errno with "PATH: why". */
int rig_state_save(const char *path, const struct rig_state *s, bool do_fsync, char *err, size_t errlen);

/* Learns from one registered scan: a scan whose adjustment is well
 * constrained (a rig fit, at least 6 frames over 60 degrees, its axis
 * known to 1 degree and its point to 1 cm, at most a quarter of its poses
 * flagged) refines s, or starts a new estimate when the rig changed; any
 * other is recorded as skipped with the reason. Returns the verdict
 * (VIS_RIG_*), or -1 when skipped; note gets a sentence for the log. */
int rig_state_learn(struct rig_state *s, const struct scanreg_result *res, const char *scan_id, int64_t utime,
		    char *note, size_t notelen);

/* One line for people: "learned from 5 scans, 2.3 h old, axis known to
 * 0.13°, residual 0.02° / 0.3 mm", or "none yet". */
void rig_state_describe(const struct rig_state *s, int64_t now_utime, char *out, size_t outlen);

#endif

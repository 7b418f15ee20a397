/* calib.h - the turntable calibration on disk: a file of its own (what
 * `tofmosaic calibrate` writes and [turntable] calibration names) or the
 * "turntable" object of a scan's scan.json (optional; ARCHITECTURE.md, "The scan directory").
 *
 *   {
 *     "format": "tofmosaic-turntable", "version": 1,   (the file only)
 *     "axis": [x, y, z],        unit direction, camera axes (OpenCV)
 *     "point": [x, y, z],       [m] the axis point nearest the camera centre
 *     "angle_scale": s,         true angle = s * commanded
 *     "rms_deg": r, "rms_m": m, "poses": n,    the fit's residuals (optional)
 *     "tilt_deg": t, "lever_m": l              derived, for people (ignored on reading)
 *   }
 *
 * Readers trust nothing: every refusal names the file and the key. The
 * struct is vision.h's (POD). */
#ifndef TOFMOSAIC_CALIB_H
#define TOFMOSAIC_CALIB_H

#include <stdbool.h>
#include <stddef.h>

#include "tofmosaic/vision/vision.h"

#define CALIB_FORMAT "tofmosaic-turntable"
#define CALIB_VERSION 1
/* A lever arm beyond this is not a camera on a turntable: damage. */
#define CALIB_MAX_LEVER_M 10.0

/* The axis tilt from the camera's +y axis [deg] and the lever arm (the
 * camera centre's distance from the axis, |point|) [m]. */
double calib_tilt_deg(const struct vis_turntable *t);
double calib_lever_m(const struct vis_turntable *t);

/* Parses a calibration file's text (no file access). The axis is
 * renormalised (it must be within 1e-3 of unit length) and the point moved
 * along it to the one nearest the camera centre. 0 with out->valid true, or
 * -EINVAL (-ENOMEM) with "what is wrong" in err ("axis[2]: missing"). */
int calib_parse_json(const char *text, size_t len, struct vis_turntable *out, char *err, size_t errlen);

/* Reads a calibration file. 0, or -errno with "PATH: what is wrong". */
int calib_load(const char *path, struct vis_turntable *out, char *err, size_t errlen);

/* Writes t (which must be valid) to path atomically. 0 or -errno with
 * "PATH: why" in err. */
int calib_save(const char *path, const struct vis_turntable *t, bool do_fsync, char *err, size_t errlen);

/* The "turntable" object of DIR/scan.json: 0 (out valid), 1 when the scan
 * has none (out->valid false), or -errno with "DIR/scan.json: what". */
int calib_load_scan(const char *dir, struct vis_turntable *out, char *err, size_t errlen);

/* Sets DIR/scan.json's "turntable" object to t, keeping everything else,
 * atomically; the file must be a scan.json this build reads. 0 or -errno
 * with "DIR/scan.json: why" in err. */
int calib_save_scan(const char *dir, const struct vis_turntable *t, bool do_fsync, char *err, size_t errlen);

#endif

/* mosaic_io.h - the mosaic in the scan directory (ARCHITECTURE.md), the store's
 * half of the mosaic (the computation is mosaic.h's):
 *
 *   DIR/mosaic/depth.png      16-bit grey, range [mm] from the mosaic centre
 *                             along each pixel's ray (mosaic.h), 0 = empty
 *   DIR/mosaic/amplitude.png  16-bit grey, the fused amplitude (falloff and
 *                             exposure compensated, clamped to 65535), 0 = empty
 *   DIR/mosaic/preview.png    8-bit colour: the range colour-mapped, with a
 *                             legend, for people
 *   DIR/mosaic/cloud.ply      binary little-endian PLY, one vertex per valid
 *                             pixel in row order: float x, y, z [m, reference
 *                             frame], float amplitude, ushort u, v (its pixel)
 *   DIR/mosaic.json           "format": "tofmosaic-mosaic", "version": 1,
 *                             the geometry (projection, width, height,
 *                             full_turn, centre, axis, forward, u0, du, v0,
 *                             dv: see mosaic.h), axis_source ("calibration",
 *                             "scan_rig": the registration's fit to this scan,
 *                             "poses", "camera_y"), pixel_deg,
 *                             the pose file, frames_used [indices],
 *                             frames_left_out [{index, reason}], gains,
 *                             valid_pixels, the files
 *
 * Each file is written atomically (store_write_atomic), mosaic.json last:
 * a mosaic.json names files that are all there. */
#ifndef TOFMOSAIC_MOSAIC_IO_H
#define TOFMOSAIC_MOSAIC_IO_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "tofmosaic/vision/mosaic.h"

#define MOSAIC_FORMAT "tofmosaic-mosaic"
#define MOSAIC_VERSION 1

struct mosaic_save_info {
	const char *scan_id;      /* for the preview's title; may be NULL */
	const char *poses;        /* the pose file, as mosaic.json names it; may be NULL */
	bool do_fsync;
};

/* Writes the five files of m into DIR (which must exist; DIR/mosaic is
 * created). 0 or -errno with "FILE: why" in err. */
int mosaic_save(const char *dir, const struct mosaic *m, const struct mosaic_save_info *info,
		char *err, size_t errlen);

/* Reads DIR/mosaic.json into g, checking every field (a geometry that
 * mosaic_pixel_ray() refuses is refused here). 0 or -errno with
 * "FILE: what is wrong" in err. */
int mosaic_load_geom(const char *dir, struct mosaic_geom *g, char *err, size_t errlen);

/* Reads DIR/mosaic/depth.png, which must be g's size, into mm
 * (g->width * g->height). 0 or -errno with "FILE: why" in err. */
int mosaic_load_range(const char *dir, const struct mosaic_geom *g, uint16_t *mm, char *err, size_t errlen);

/* What mosaic_check() found. */
struct mosaic_check {
	struct mosaic_geom g;
	size_t valid;             /* pixels of depth.png with a range */
	size_t points;            /* vertices of cloud.ply (= valid) */
};
/* Checks every file DIR/mosaic.json names: mosaic.json itself (as
 * mosaic_load_geom), depth.png and amplitude.png (16-bit, its size),
 * preview.png (a PNG whole to its end) and cloud.ply (its header, one
 * vertex per valid pixel, its length). 0, or -errno with "FILE: what is
 * wrong" in err at the first defect. */
int mosaic_check(const char *dir, struct mosaic_check *out, char *err, size_t errlen);

/* What a mosaic's building and writing took (pipeline.h, scan_mosaic_save). */
struct scan_mosaic_result {
	char preview[1100];       /* path of preview.png */
	int width, height;
	int frames, frames_used;
	int poses_unmatched;      /* lines of the pose file that name no frame */
	double load_ms;           /* from disk: opening the scan, reading the poses and the frames */
	double build_ms;          /* mosaic_build alone */
	double save_ms;           /* writing the mosaic's files */
	double total_ms;          /* loading, building, writing */
};

/* Writes m's files into the scan directory dir (a path, or the
 * store_fd_path name of the descriptor held on it), held against a
 * daemon's sweep while written; mosaic.json names poses_path (NULL:
 * poses.txt) and the directory's name as the scan's id. Fills
 * res->save_ms and res->preview, adds to res->total_ms. 0 or -errno with a
 * sentence in err. */
int scan_mosaic_save(const char *dir, const char *poses_path, const struct mosaic *m, bool do_fsync,
		     struct scan_mosaic_result *res, char *err, size_t errlen);

#endif

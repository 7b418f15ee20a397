/* pipeline.h - a scan's processing, frames in, files out (the pipeline
 * room, src/pipeline/):
 *
 *   pipeline_add(frame k)    keeps a copy of the frame and registers it to
 *                            the one before (scanreg_add), while the
 *                            turntable moves on;
 *   pipeline_finish()        after the last: the whole-scan adjustment and a
 *                            full turn's loop (scanreg_finish);
 *   pipeline_mosaic()        the mosaic ray-cast from the frames it holds,
 *                            with the registration's poses and axis: nothing
 *                            is read back from disk;
 *   pipeline_write_*()       poses.txt and registration.json, the mosaic's
 *                            files, into the scan directory (store).
 *
 * The daemon's worker thread and `tofmosaic process` make the same calls;
 * the daemon publishes between them. One pipeline is one scan, used by one
 * thread at a time. pipeline_mosaic_dir() is `tofmosaic mosaic`: a scan
 * directory's frames and any pose file, from disk. */
#ifndef TOFMOSAIC_PIPELINE_H
#define TOFMOSAIC_PIPELINE_H

#include <stdbool.h>
#include <stddef.h>

#include "tofmosaic/common/frame.h"
#include "tofmosaic/vision/mosaic.h"
#include "tofmosaic/store/mosaic_io.h"
#include "tofmosaic/vision/scanreg.h"
#include "tofmosaic/vision/vision.h"

struct pipeline;

/* A scan of frames of intr's size, registered with p (NULL: the defaults)
 * against calib (NULL or not valid: the axis comes from the scan). NULL
 * with errno set and a sentence in err. */
struct pipeline *pipeline_new(const struct tm_intrinsics *intr, const struct vis_params *p,
			      const struct vis_turntable *calib, char *err, size_t errlen);
void pipeline_free(struct pipeline *pl);

/* Keeps a copy of f, then registers it (scanreg_add's st and return). A
 * frame that fails to register is still kept: the mosaic reports it with no
 * pose, as it does a frame on disk with none. -ENOMEM (neither kept nor
 * registered) or scanreg_add's -errno, with a sentence in err. */
int pipeline_add(struct pipeline *pl, const struct tm_frame *f, struct scanreg_step *st, char *err,
		 size_t errlen);

/* After the last frame: scanreg_finish. res points into pl and stays valid
 * until pipeline_free. 0 or -errno with a sentence in err. */
int pipeline_finish(struct pipeline *pl, struct scanreg_result *res, char *err, size_t errlen);

/* poses.txt, then registration.json, into dir (a path, or the store_fd_path
 * name of the descriptor held on it), from the finished registration. 0 or
 * -errno with "PATH: why" in err. */
int pipeline_write_registration(const struct pipeline *pl, const char *dir, bool do_fsync, char *err,
				size_t errlen);

/* The mosaic of every frame added, each at its registered pose (a frame
 * without one is left out, "no pose"), about the axis the registration
 * used when it had one (mp's own turntable otherwise). *out is the
 * caller's (mosaic_free). res gets the size, the frames and build_ms. 0 or
 * -errno (-EINVAL before pipeline_finish) with a sentence in err. */
int pipeline_mosaic(const struct pipeline *pl, const struct mosaic_params *mp, struct mosaic **out,
		    struct scan_mosaic_result *res, char *err, size_t errlen);

/* The mosaic's files into dir (as pipeline_write_registration), held
 * against a daemon's sweep while written; res->preview names preview.png.
 * 0 or -errno with a sentence in err. */
int pipeline_write_mosaic(const char *dir, const struct mosaic *m, bool do_fsync, struct scan_mosaic_result *res,
			  char *err, size_t errlen);

/* `tofmosaic mosaic`: opens the scan in DIR, loads every frame, reads the
 * poses (TUM; poses_path NULL = DIR/poses.txt; a line belongs to the frame
 * whose utime is its timestamp, within 0.5 ms; frames without a line are
 * left out), builds the mosaic with p and writes its files. keep: if not
 * NULL, *keep gets the mosaic (free with mosaic_free). 0 or -errno with a
 * sentence in err. */
int pipeline_mosaic_dir(const char *dir, const char *poses_path, const struct mosaic_params *p, bool do_fsync,
			struct mosaic **keep, struct scan_mosaic_result *res, char *err, size_t errlen);

#endif

/* registration.h - writing a registered scan's results into its directory:
 * DIR/poses.txt (TUM RGB-D, pose of frame i in frame 0, timestamp = the
 * frame's utime in seconds) and DIR/registration.json (how each pose was
 * decided). Both atomic, as every file of a scan. */
#ifndef TOFMOSAIC_REGISTRATION_H
#define TOFMOSAIC_REGISTRATION_H

#include <stdbool.h>
#include <stddef.h>

#include "tofmosaic/scanreg.h"

/* 0 or -errno with "PATH: why" in err. */
int registration_write_json(const char *path, const struct scanreg_result *res, const struct vis_params *p,
			    bool do_fsync, char *err, size_t errlen);
int registration_write_poses(const char *path, const struct scanreg_result *res, bool do_fsync,
			     char *err, size_t errlen);

#endif

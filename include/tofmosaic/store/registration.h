/* registration.h - writing a registered scan's results into its directory:
 * DIR/poses.txt (TUM RGB-D, pose of frame i in frame 0, timestamp = the
 * frame's utime in seconds) and DIR/registration.json (how each pose was
 * decided). Both atomic, as every file of a scan. */
#ifndef TOFMOSAIC_REGISTRATION_H
#define TOFMOSAIC_REGISTRATION_H

#include <stdbool.h>
#include <stddef.h>

#include "tofmosaic/vision/scanreg.h"

/* Both, into the scan directory dir (its path, or the store_fd_path name
 * of the descriptor held on it): poses.txt, then registration.json. What
 * the daemon's worker result and tofmosaic process each write. 0 or -errno
 * with "PATH: why" in err. */
int registration_write(const char *dir, const struct scanreg_result *res, const struct vis_params *p,
		       bool do_fsync, char *err, size_t errlen);
/* How DIR/registration.json says the scan was registered, for people: the
 * pairs and how many are flagged and why (the first few), the loop
 * closure, the rig fit, the flagged poses and where to look; lines split
 * by '\n', into buf (n bytes). 0, -ENOENT (no registration.json), or
 * -errno (-EINVAL: damaged) with "FILE: why" in err. */
int registration_summary(const char *dir, char *buf, size_t n, char *err, size_t errlen);

#endif

/* store_private.h - what the writer and the reader of scan directories share,
 * so that the writer never produces a file the reader would refuse. */
#ifndef TOFMOSAIC_STORE_PRIVATE_H
#define TOFMOSAIC_STORE_PRIVATE_H

#include <stdbool.h>
#include <stddef.h>

#include "tofmosaic/common/frame.h"

/* Files larger than this are refused as damaged: a 176x144 16-bit PNG is at
 * most ~51 KB, a scan.json of SCAN_MAX_FRAMES frames about 1 MB. */
#define STORE_MAX_FILE (16u * 1024u * 1024u)
#define STORE_MAX_SIDE 4096

#include "common/seterr.h"

/* 0, or -EINVAL with "camera.KEY: what is wrong" in err. */
int scan_check_intrinsics(const struct tm_intrinsics *intr, char *err, size_t errlen);

/* Checks a frame path relative to the scan directory: not empty, shorter
 * than the scan_frame_entry fields, not absolute, no ".." component.
 * Returns NULL if good, else why not. */
const char *scan_check_path(const char *path);

/* fsync of the directory holding path, so that a rename into it is
 * durable. 0 or -errno (EINVAL from a file system that cannot is 0). */
int store_sync_parent(const char *path);

/* The first half of store_write_atomic: data into PATH.tmp-XXXXXX (its
 * name into tmp, tmplen >= strlen(path) + 12), fsynced if do_fsync; the
 * caller renames it into place, or unlinks it, and syncs the directory.
 * 0, or -errno with nothing left behind. */
int store_write_temporary(const char *path, const void *data, size_t len, bool do_fsync, char *tmp,
			  size_t tmplen);

/* Creates PATH.tmp-XXXXXX (random, O_EXCL|O_NOFOLLOW, 0666 less the
 * umask) for writing, its name in tmp (tmplen >= strlen(path) + 12): the
 * descriptor, or -errno. */
int store_open_temporary(const char *path, char *tmp, size_t tmplen);

/* An exclusive flock on a scan directory, without waiting, never through
 * a symlink: the descriptor to close, -EBUSY while a writer holds it
 * (store_scan_hold), or -errno. */
int store_scan_try_exclusive(const char *dir);

struct json_t;
struct vis_turntable;

/* The calibration object's keys (calib.c), shared with the rig state's
 * file that embeds one: 0 with out->valid, or -EINVAL with why in err. */
int calib_object_parse(const struct json_t *o, struct vis_turntable *out, char *err, size_t errlen);
/* Sets the keys into o; false when out of memory. */
bool calib_object_fill(struct json_t *o, const struct vis_turntable *t);

/* Reads the JSON object in the file at path (at most STORE_MAX_FILE bytes,
 * duplicate keys refused): 0 with *out the caller's, or -errno (-ENOENT:
 * no file; -EINVAL: not a JSON object) with "PATH: why" or
 * "PATH:LINE: why" in err. */
int store_read_json(const char *path, struct json_t **out, char *err, size_t errlen);

/* Writes root as pretty JSON (2-space indent, reals with the fewest digits
 * that read back to the same values) plus a newline, atomically, to path.
 * 0 or -errno with "PATH: why" in err. root stays the caller's. */
int store_write_json(const char *path, const struct json_t *root, bool do_fsync, char *err, size_t errlen);

#endif

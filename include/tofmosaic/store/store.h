/* store.h - scan directories on disk, exactly as ARCHITECTURE.md ("The scan directory") defines them.
 *
 *   DIR/scan.json                     format, camera model, frame list, "complete"
 *   DIR/frames/NNNN_depth.png         16-bit grey, z-depth [mm], 0 = no data
 *   DIR/frames/NNNN_amplitude.png     16-bit grey, as the camera reports it
 *   DIR/frames/NNNN_confidence.png    16-bit grey (optional)
 *   DIR/ground_truth.txt              simulator only: TUM poses relative to frame 0
 *   DIR/bus.lcmlog                    the scan's own LCM traffic (an LCM event log)
 *
 * Every file is written to a temporary name in its directory, fsynced and
 * renamed, and the directory fsynced, so a scan cut off at any point is never
 * mistaken for a whole one: "complete": true is written last. Readers never
 * trust a file: every error names the file and what is wrong with it. */
#ifndef TOFMOSAIC_STORE_H
#define TOFMOSAIC_STORE_H

#include <limits.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <sys/stat.h>
#include <time.h>

#include "tofmosaic/common/frame.h"

#define SCAN_FORMAT "tofmosaic-scan"
#define SCAN_VERSION 1
/* A scan larger than this is refused as damaged (a full turn at 1° is 360). */
#define SCAN_MAX_FRAMES 4096

/* The scan directory's names (ARCHITECTURE.md, "The scan directory"),
 * spelled here once; the mosaic's files are in SCAN_MOSAIC_DIR. */
#define SCAN_JSON             "scan.json"
#define SCAN_FRAMES_DIR       "frames"
#define SCAN_POSES            "poses.txt"
#define SCAN_REGISTRATION     "registration.json"
#define SCAN_MOSAIC_JSON      "mosaic.json"
#define SCAN_MOSAIC_DIR       "mosaic"
#define SCAN_MOSAIC_DEPTH     "depth.png"
#define SCAN_MOSAIC_AMPLITUDE "amplitude.png"
#define SCAN_MOSAIC_PREVIEW   "preview.png"
#define SCAN_MOSAIC_CLOUD     "cloud.ply"

/* --- files ------------------------------------------------------------ */

/* Writes data to path atomically: PATH.tmp-XXXXXX, fsync (if do_fsync),
 * rename, fsync of the directory. Returns 0 or -errno; on failure nothing is
 * left at path that was not there before and the temporary file is gone. */
int store_write_atomic(const char *path, const void *data, size_t len, bool do_fsync);

/* Reads a whole file of at most max bytes. *out is malloc'd and
 * NUL-terminated (not counted in *len). 0, -EFBIG, or -errno. */
int store_read_file(const char *path, size_t max, char **out, size_t *len);

/* Removes the NAME.tmp-XXXXXX files a killed writer left in DIR, DIR/frames
 * and DIR/mosaic (either may be missing). Returns how many were removed, or
 * -errno. */
int store_clean_temporaries(const char *dir);

/* mkdir -p: path and its parents, each new one with mode (less the
 * umask); an existing directory is fine, an existing file is not
 * (-ENOTDIR). 0 or -errno. */
int store_mkdir_p(const char *path, mode_t mode);

/* A scan directory in use: a shared flock(2) on the directory, taken by
 * every writer (the daemon's scan from its start to its mosaic, tofmosaic
 * process, mosaic and import) for as long as it writes. store_recover and
 * store_prune leave a directory alone while anyone holds it, so a second
 * daemon or an offline command never loses its files to a starting one.
 * Returns the descriptor to release, or -errno. */
int store_scan_hold(const char *dir);
void store_scan_release(int fd);

/* --- a new scan directory ------------------------------------------------ */

/* A scan directory this process made and holds open (src/store/scan_claim.c):
 * its files are reached through fd, never again through ROOT/ID, so a
 * symlink swapped in for ROOT/ID redirects nothing. at names the directory
 * through the descriptor (/proc/self/fd/N) for the functions that take a
 * path; path (ROOT/ID) is for people. */
struct scan_dir {
	int fd, root_fd;
	struct stat st;         /* the directory as made, to know it again */
	char id[64];
	char path[PATH_MAX];
	char at[PATH_MAX];       /* /proc/self/fd/N, or path itself without /proc */
};

/* Creates ROOT (parents as needed) and claims in it the next free name for
 * a scan started at `when`: UTC YYYYmmdd-HHMMSS, then -2, -3, ...: mkdir()
 * itself decides (EEXIST: the next name). 0, or -errno with why in err. */
int store_scan_claim(const char *root, time_t when, struct scan_dir *sd, char *err, size_t errlen);
/* Undoes a claim whose scan never took a frame (scan.json, frames/,
 * temporaries, and ROOT/ID if it is still this directory), and closes it. */
void store_scan_unclaim(struct scan_dir *sd);
void store_scan_dir_close(struct scan_dir *sd);
/* /proc/self/fd/N for fd into out: 0, or -ENOENT without /proc. */
int store_fd_path(int fd, char *out, size_t outlen);
/* Opens the directory DIR names now (the caller's own, symlinks followed
 * once) and its store_fd_path name into at (DIR itself without /proc):
 * the descriptor to close, or -errno. What is written through at lands in
 * that directory whatever DIR's name points to later. */
int store_dir_open(const char *dir, char *at, size_t atlen);
/* Replaces `at` (a store_fd_path name) by `path` in text, for messages. */
void store_path_humanize(char *text, size_t len, const char *at, const char *path);

/* --- 16-bit PNG (through libpng) --------------------------------------- */

/* Encodes width*height uint16 as a 16-bit grey PNG; *out is malloc'd.
 * 0 or -ENOMEM / -EIO. */
int png16_encode(const uint16_t *px, int width, int height, void **out, size_t *len);
/* Decodes a 16-bit grey PNG that must be width x height into px (caller's
 * buffer of width*height). Checks the signature and header before decoding:
 * a wrong size, bit depth or colour type is refused without decoding.
 * 0 or -EINVAL with the reason in err ("8-bit, expected 16-bit"); -ENOMEM or
 * -EIO (also with a reason) if the decoder itself fails. */
int png16_decode(const void *buf, size_t len, int width, int height, uint16_t *px,
		 char *err, size_t errlen);

/* --- writing a scan --------------------------------------------------- */

struct scan_writer;

/* Creates DIR (parents as needed) and DIR/frames, removes temporaries a
 * killed writer left there, and writes a first scan.json with no frames and
 * "complete": false (replacing any scan.json already there). planned =
 * frames the scan means to take, 1..SCAN_MAX_FRAMES. NULL with errno set and
 * a sentence in err. */
struct scan_writer *scan_writer_create(const char *dir, const struct tm_intrinsics *intr,
				       int planned, bool do_fsync, char *err, size_t errlen);
struct vis_turntable;
/* The calibration the registration's priors use, written as scan.json's
 * "turntable" with the next scan.json (NULL or !valid: none), so that
 * reprocessing the scan needs nothing outside it. */
void scan_writer_set_turntable(struct scan_writer *w, const struct vis_turntable *t);
/* What the box did with the frames after taking them, for scan.json:
 * "processed": true (registered, mosaic written) or false with
 * "processing_error": why (the frames are whole: tofmosaic process makes
 * the rest from them). Not called: neither key (nothing was tried). */
void scan_writer_set_processed(struct scan_writer *w, bool processed, const char *why);
/* Writes the frame's PNGs, then scan.json listing it. The frame's index
 * names its files (frames/%04u_depth.png ...); a frame whose index was
 * already added replaces that entry in place (a stop grabbed again). The
 * frame must be the scan's size; confidence is written only if it has one.
 * 0 or -errno with a sentence in err; -EINVAL after scan_writer_finish(). */
int scan_writer_add_frame(struct scan_writer *w, const struct tm_frame *f, char *err, size_t errlen);
/* Writes ground_truth.txt (if every frame carried a true pose: each pose
 * relative to the first frame added) and the final scan.json; "complete" is
 * true only if complete is asked for and every planned frame is on disk.
 * 0 or -errno with a sentence in err. */
int scan_writer_finish(struct scan_writer *w, bool complete, char *err, size_t errlen);
const char *scan_writer_dir(const struct scan_writer *w);
void scan_writer_free(struct scan_writer *w);

/* --- the scan's own LCM traffic ---------------------------------------- */

#define SCAN_LOG_NAME "bus.lcmlog"

struct scan_log;

struct scan_log_stats {
	int64_t events, bytes;
	int64_t max_write_us;   /* the longest scan_log_write() */
};

/* Opens DIR/bus.lcmlog.tmp-XXXXXX for writing through liblcm's eventlog.
 * NULL with errno set and a sentence in err. */
struct scan_log *scan_log_open(const char *dir, bool do_fsync, char *err, size_t errlen);
/* Appends one event: a buffered write, flushed, never fsynced. 0 or -errno
 * ("DIR/bus.lcmlog: No space left on device" in err); after a failure
 * nothing more is written and every call returns the first error. */
int scan_log_write(struct scan_log *l, const char *channel, int64_t utime, const void *data, size_t len,
		   char *err, size_t errlen);
void scan_log_get_stats(const struct scan_log *l, struct scan_log_stats *out);
/* keep and no write failed: fsync (if asked at open), rename to
 * DIR/bus.lcmlog, fsync the directory. Otherwise the temporary file is
 * removed. Frees l (NULL is fine). 0 or -errno with a sentence in err. */
int scan_log_close(struct scan_log *l, bool keep, char *err, size_t errlen);

/* --- retention ---------------------------------------------------------- */

#define STORE_MB 1048576.0   /* the store's "MB", as df -m counts */

struct store_retention {
	int keep_scans;           /* newest scans kept, the protected one among them; 0: all */
	uint64_t min_free_bytes;  /* 0: no free-space check */
	const char *protect;      /* a scan (name under root) never removed, or NULL */
};

enum store_pruned { STORE_PRUNED_COUNT, STORE_PRUNED_SPACE };

/* Called for every scan removed (rc 0) or that could not be (rc -errno;
 * -EBUSY: held by a writer, store_scan_hold). */
typedef void (*store_removed_fn)(const char *name, bool complete, enum store_pruned why, int rc, void *ud);

/* Removes the oldest scans under root beyond keep_scans, then more of the
 * oldest while the free space is under min_free_bytes. Only scan
 * directories (a readable scan.json) count and are removed; complete and
 * incomplete alike, oldest scan.json first. 0; -ENOSPC when the free space
 * is still short with no scan left to remove; -errno; a sentence in err. */
int store_prune(const char *root, const struct store_retention *p, store_removed_fn fn, void *ud,
		char *err, size_t errlen);
/* Called for each scan under root that recovery found cut off: its
 * temporary files removed (or -errno; -EBUSY: held by a writer, left
 * alone), and whether scan.json says complete. */
typedef void (*store_recovered_fn)(const char *name, bool complete, int removed, void *ud);

/* After a crash or a power cut (the daemon's start): finishes removals
 * that were cut off and removes every scan directory's temporary files,
 * calling fn for each scan that had any or is incomplete. Touches only
 * scan directories, as store_prune. 0 or -errno (root unreadable). */
int store_recover(const char *root, store_recovered_fn fn, void *ud);

/* Bytes free to an unprivileged writer on path's file system. 0 or -errno. */
int store_free_bytes(const char *path, uint64_t *out);

/* --- reading a scan --------------------------------------------------- */

struct scan_frame_entry {
	int index;
	int64_t utime;
	char depth[256], amplitude[256], confidence[256]; /* relative paths; confidence may be "" */
	bool has_angle;
	double angle_deg;
};

struct scan {
	char dir[1024];
	int version;
	struct tm_intrinsics intr;
	int nframes;
	struct scan_frame_entry *frames;
	int planned;        /* frames the scan meant to take ("planned"; nframes if absent) */
	bool complete;      /* every planned frame was taken */
	int processed;      /* the box registered it and made its mosaic: 1, 0 (processing_error
			     * says why), -1 not said (imported, or made by an older box) */
	char processing_error[256];
};

/* Parses scan.json text (no file access). Checks format, version, types,
 * ranges, that paths stay inside the scan directory and that indices are
 * unique; unknown keys are ignored. 0 or -EINVAL (-ENOMEM) with "what is
 * wrong" in err ("frames[3].depth: missing"). dir is copied into out->dir.
 * out must be freed with scan_free_contents() (harmless after a failure,
 * which leaves no frames). */
int scan_parse_json(const char *text, size_t len, const char *dir, struct scan *out,
		    char *err, size_t errlen);
/* Opens DIR/scan.json. NULL with errno set and "FILE: what is wrong" in err. */
struct scan *scan_open(const char *dir, char *err, size_t errlen);
/* Loads frame i (0 .. nframes-1 in list order) into out, which must be
 * intr.width x intr.height. A frame listed without confidence fills
 * out->confidence (if any) with 0xFFFF. Sets index, utime and the angle;
 * has_truth is false. 0 or -errno with "FILE: what is wrong" in err. */
int scan_load_frame(const struct scan *s, int i, struct tm_frame *out, char *err, size_t errlen);
void scan_free_contents(struct scan *s);
void scan_close(struct scan *s);

/* --- poses (TUM RGB-D: "timestamp tx ty tz qx qy qz qw") -------------- */

struct tum_entry {
	double timestamp;   /* seconds */
	struct tm_pose pose;
};

/* Writes poses atomically: a "# timestamp tx ty tz qx qy qz qw" comment,
 * then one line each, %.6f timestamp and %.9f values (rounding noise around
 * zero printed as 0). 0, -EINVAL for a non-finite value, or -errno. */
int tum_write(const char *path, const struct tum_entry *e, int n, bool do_fsync);
/* Reads a TUM file ('#' comments and blank lines allowed; quaternions within
 * 1e-3 of unit length, renormalised). *out malloc'd (NULL when *n is 0).
 * 0 or -errno with "FILE:LINE: what is wrong" (or "FILE: why") in err. */
int tum_read(const char *path, struct tum_entry **out, int *n, char *err, size_t errlen);

/* A TUM timestamp within this of a frame's utime is that frame's pose. */
#define TUM_MATCH_S 5e-4
/* Each entry of e[0..n-1] to the frame whose utimes[i] [µs] is nearest its
 * timestamp within TUM_MATCH_S: match[i] is the entry of frame i (the last
 * such entry), or -1. Returns how many entries matched no frame. */
int tum_match(const struct tum_entry *e, int n, const int64_t *utimes, int nf, int *match);

#endif

/* scan_write.c - a scan directory written as the scan goes.
 *
 * Order matters for a reader that finds the directory after a crash: a
 * frame's PNGs are in place before scan.json lists them, ground_truth.txt
 * before the final scan.json, and "complete": true is the very last thing
 * written. Every file goes through store_write_atomic(). */
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <fcntl.h>
#include <unistd.h>

#include <jansson.h>

#include "store/store_private.h"
#include "tofmosaic/vision/vision.h"
#include "tofmosaic/common/geom.h"
#include "tofmosaic/store/store.h"

struct written_frame {
	struct scan_frame_entry e;
	bool has_truth;
	struct tm_pose truth;
};

struct scan_writer {
	char dir[1024];         /* as given, for messages */
	char at[PATH_MAX];      /* the directory through the hold's descriptor: every file goes there */
	struct tm_intrinsics intr;
	int planned;
	bool do_fsync;
	bool finished;
	int nframes, cap;
	struct written_frame *frames;
	int hold;               /* store_scan_hold: recovery and retention keep off */
	struct vis_turntable turntable;   /* the priors' calibration, into scan.json (valid false: none) */
	int processed;                    /* -1 not said, 0 processing failed (processing_error), 1 processed */
	char processing_error[256];
};

/* fsync of a directory, so that entries made in it survive a power cut. */
static int sync_dir(const char *dir)
{
	int fd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
	if (fd < 0)
		return -errno;
	int r = fsync(fd) < 0 && errno != EINVAL ? -errno : 0;
	close(fd);
	return r;
}

/* Sets key to v (taking the reference); false if either failed. */
static bool put(json_t *obj, const char *key, json_t *v)
{
	return v && json_object_set_new(obj, key, v) == 0;
}

static json_t *frame_json(const struct scan_frame_entry *e)
{
	json_t *o = json_object();
	if (!o)
		return NULL;
	bool ok = put(o, "index", json_integer(e->index)) && put(o, "utime", json_integer(e->utime)) &&
		  put(o, "depth", json_string(e->depth)) && put(o, "amplitude", json_string(e->amplitude));
	if (ok && e->confidence[0])
		ok = put(o, "confidence", json_string(e->confidence));
	if (ok && e->has_angle)
		ok = put(o, "angle_deg", json_real(e->angle_deg));
	if (!ok) {
		json_decref(o);
		return NULL;
	}
	return o;
}

/* The key order here is the file's order (jansson keeps insertion order). */
static json_t *scan_json(const struct scan_writer *w, bool complete)
{
	json_t *root = json_object(), *cam = json_object(), *dist = json_array(), *frames = json_array();
	bool ok = root && cam && dist && frames;
	for (int i = 0; ok && i < 5; i++)
		ok = json_array_append_new(dist, json_real(w->intr.dist[i])) == 0;
	ok = ok && put(cam, "width", json_integer(w->intr.width)) &&
	     put(cam, "height", json_integer(w->intr.height)) && put(cam, "fx", json_real(w->intr.fx)) &&
	     put(cam, "fy", json_real(w->intr.fy)) && put(cam, "cx", json_real(w->intr.cx)) &&
	     put(cam, "cy", json_real(w->intr.cy)) && put(cam, "distortion", json_incref(dist));
	for (int i = 0; ok && i < w->nframes; i++)
		ok = json_array_append_new(frames, frame_json(&w->frames[i].e)) == 0;
	ok = ok && put(root, "format", json_string(SCAN_FORMAT)) &&
	     put(root, "version", json_integer(SCAN_VERSION)) && put(root, "camera", json_incref(cam)) &&
	     put(root, "frames", json_incref(frames)) && put(root, "planned", json_integer(w->planned)) &&
	     put(root, "complete", json_boolean(complete));
	/* what the box did with the frames, apart from taking them */
	if (ok && w->processed >= 0)
		ok = put(root, "processed", json_boolean(w->processed > 0));
	if (ok && w->processed == 0)
		ok = put(root, "processing_error", json_string(w->processing_error));
	if (ok && w->turntable.valid) {
		json_t *t = json_object();
		if (!t || !calib_object_fill(t, &w->turntable)) {
			json_decref(t);
			ok = false;
		} else {
			ok = put(root, "turntable", t);   /* taken whatever happens */
		}
	}
	json_decref(dist);
	json_decref(cam);
	json_decref(frames);
	if (!ok) {
		json_decref(root);
		return NULL;
	}
	return root;
}

static int write_scan_json(const struct scan_writer *w, bool complete, char *err, size_t errlen)
{
	char path[sizeof(w->at) + sizeof("/" SCAN_JSON)];
	snprintf(path, sizeof(path), "%s/" SCAN_JSON, w->at);
	json_t *root = scan_json(w, complete);
	int r = store_write_json(path, root, w->do_fsync, err, errlen);
	json_decref(root);
	if (r < 0 && err)
		store_path_humanize(err, errlen, w->at, w->dir);
	return r;
}

struct scan_writer *scan_writer_create(const char *dir, const struct tm_intrinsics *intr, int planned,
				       bool do_fsync, char *err, size_t errlen)
{
	struct scan_writer *w = NULL;
	char frames[sizeof(w->at) + sizeof("/" SCAN_FRAMES_DIR)];
	int r;
	if (!dir || !*dir || !intr) {
		tm_seterr(err, errlen, "scan writer: no directory or camera model");
		r = -EINVAL;
		goto fail;
	}
	/* room for "/frames/NNNN_confidence.png.tmp-XXXXXX" and more below */
	if (strlen(dir) >= sizeof(w->dir) - 64) {
		tm_seterr(err, errlen, "%.64s...: scan directory name too long", dir);
		r = -ENAMETOOLONG;
		goto fail;
	}
	char why[256];
	if ((r = scan_check_intrinsics(intr, why, sizeof(why))) < 0) {
		tm_seterr(err, errlen, "%s: %s", dir, why);
		goto fail;
	}
	if (planned < 1 || planned > SCAN_MAX_FRAMES) {
		tm_seterr(err, errlen, "%s: %d planned frames, expected 1..%d", dir, planned,
			     SCAN_MAX_FRAMES);
		r = -EINVAL;
		goto fail;
	}
	w = calloc(1, sizeof(*w));
	if (!w) {
		tm_seterr(err, errlen, "%s: out of memory", dir);
		r = -ENOMEM;
		goto fail;
	}
	w->hold = -1;
	w->processed = -1;
	snprintf(w->dir, sizeof(w->dir), "%s", dir);
	/* "a/b/" and "a/b" are one scan; keep messages free of "//" */
	for (size_t n = strlen(w->dir); n > 1 && w->dir[n - 1] == '/'; n--)
		w->dir[n - 1] = '\0';
	w->intr = *intr;
	w->planned = planned;
	w->do_fsync = do_fsync;

	if ((r = store_mkdir_p(w->dir, 0777)) < 0) {
		tm_seterr(err, errlen, "%s: cannot create: %s", w->dir, strerror(-r));
		goto fail;
	}
	if ((w->hold = store_scan_hold(w->dir)) < 0) {
		r = w->hold;
		tm_seterr(err, errlen, "%s: cannot lock: %s", w->dir, strerror(-r));
		goto fail;
	}
	/* from here on the directory held, not its name: a rename or a
	 * symlink swapped in for it redirects nothing (store_fd_path) */
	if (store_fd_path(w->hold, w->at, sizeof(w->at)) < 0)
		snprintf(w->at, sizeof(w->at), "%s", w->dir);
	snprintf(frames, sizeof(frames), "%s/" SCAN_FRAMES_DIR, w->at);
	if ((r = store_mkdir_p(frames, 0777)) < 0) {
		tm_seterr(err, errlen, "%s/" SCAN_FRAMES_DIR ": cannot create: %s", w->dir, strerror(-r));
		goto fail;
	}
	r = store_clean_temporaries(w->at);
	if (r < 0) {
		tm_seterr(err, errlen, "%s: removing stale temporary files: %s", w->dir, strerror(-r));
		goto fail;
	}
	if (do_fsync) {
		/* the new directory's own entry in its parent */
		char parent[sizeof(w->at) + 4];
		snprintf(parent, sizeof(parent), "%s/..", w->at);
		(void)sync_dir(parent);
	}
	if ((r = write_scan_json(w, false, err, errlen)) < 0)
		goto fail;
	return w;
fail:
	scan_writer_free(w);
	errno = -r;
	return NULL;
}

static int write_png(const struct scan_writer *w, const char *rel, const uint16_t *px, char *err,
		     size_t errlen)
{
	char path[sizeof(w->at) + sizeof(((struct scan_frame_entry *)0)->depth) + 1];
	snprintf(path, sizeof(path), "%s/%s", w->at, rel);
	void *png = NULL;
	size_t len = 0;
	int r = png16_encode(px, w->intr.width, w->intr.height, &png, &len);
	if (r < 0) {
		tm_seterr(err, errlen, "%s/%s: PNG encoding failed: %s", w->dir, rel, strerror(-r));
		return r;
	}
	r = store_write_atomic(path, png, len, w->do_fsync);
	free(png);
	if (r < 0)
		tm_seterr(err, errlen, "%s/%s: %s", w->dir, rel, strerror(-r));
	return r;
}

void scan_writer_set_processed(struct scan_writer *w, bool processed, const char *why)
{
	if (!w)
		return;
	w->processed = processed ? 1 : 0;
	snprintf(w->processing_error, sizeof(w->processing_error), "%s", processed || !why ? "" : why);
	/* a JSON string: valid UTF-8 whatever the cut left (jansson refuses
	 * anything else) */
	size_t n = strlen(w->processing_error);
	json_t *probe;
	while (n > 0 && !(probe = json_stringn(w->processing_error, n)))
		n--;
	if (n > 0)
		json_decref(probe);
	w->processing_error[n] = '\0';
}

void scan_writer_set_turntable(struct scan_writer *w, const struct vis_turntable *t)
{
	if (t && t->valid)
		w->turntable = *t;
	else
		memset(&w->turntable, 0, sizeof(w->turntable));
}

int scan_writer_add_frame(struct scan_writer *w, const struct tm_frame *f, char *err, size_t errlen)
{
	if (!w || !f) {
		tm_seterr(err, errlen, "scan writer: no frame");
		return -EINVAL;
	}
	if (w->finished) {
		tm_seterr(err, errlen, "%s: frame %u: the scan is already finished", w->dir, f->index);
		return -EINVAL;
	}
	if (f->width != w->intr.width || f->height != w->intr.height || !f->depth || !f->amplitude) {
		tm_seterr(err, errlen, "%s: frame %u: %dx%d%s, the scan's frames are %dx%d", w->dir,
			     f->index, f->width, f->height, f->depth && f->amplitude ? "" : " without images",
			     w->intr.width, w->intr.height);
		return -EINVAL;
	}
	if (f->index > INT_MAX) {
		tm_seterr(err, errlen, "%s: frame index %u out of range", w->dir, f->index);
		return -EINVAL;
	}
	if (f->has_angle && !isfinite(f->angle_deg)) {
		tm_seterr(err, errlen, "%s: frame %u: turntable angle is not a finite number", w->dir,
			     f->index);
		return -EINVAL;
	}

	int slot = w->nframes;
	for (int i = 0; i < w->nframes; i++)
		if (w->frames[i].e.index == (int)f->index)
			slot = i;
	if (slot == w->nframes && w->nframes >= SCAN_MAX_FRAMES) {
		tm_seterr(err, errlen, "%s: frame %u: a scan holds at most %d frames", w->dir, f->index,
			     SCAN_MAX_FRAMES);
		return -E2BIG;
	}
	if (slot == w->nframes && w->nframes == w->cap) {
		int ncap = w->cap ? w->cap * 2 : 16;
		struct written_frame *nf = realloc(w->frames, (size_t)ncap * sizeof(*nf));
		if (!nf) {
			tm_seterr(err, errlen, "%s: out of memory", w->dir);
			return -ENOMEM;
		}
		w->frames = nf;
		w->cap = ncap;
	}

	struct written_frame wf;
	memset(&wf, 0, sizeof(wf));
	wf.e.index = (int)f->index;
	wf.e.utime = f->utime;
	wf.e.has_angle = f->has_angle;
	wf.e.angle_deg = f->has_angle ? f->angle_deg : 0.0;
	snprintf(wf.e.depth, sizeof(wf.e.depth), SCAN_FRAMES_DIR "/%04u_depth.png", f->index);
	snprintf(wf.e.amplitude, sizeof(wf.e.amplitude), SCAN_FRAMES_DIR "/%04u_amplitude.png", f->index);
	if (f->confidence)
		snprintf(wf.e.confidence, sizeof(wf.e.confidence), SCAN_FRAMES_DIR "/%04u_confidence.png", f->index);
	wf.has_truth = f->has_truth;
	wf.truth = f->truth;

	int r;
	if ((r = write_png(w, wf.e.depth, f->depth, err, errlen)) < 0 ||
	    (r = write_png(w, wf.e.amplitude, f->amplitude, err, errlen)) < 0)
		return r;
	if (f->confidence && (r = write_png(w, wf.e.confidence, f->confidence, err, errlen)) < 0)
		return r;

	/* on failure keep the list as the scan.json on disk still has it */
	bool appended = slot == w->nframes;
	struct written_frame old = wf;
	if (!appended)
		old = w->frames[slot];
	w->frames[slot] = wf;
	if (appended)
		w->nframes++;
	r = write_scan_json(w, false, err, errlen);
	if (r < 0) {
		if (appended)
			w->nframes--;
		else
			w->frames[slot] = old;
	}
	return r;
}

int scan_writer_finish(struct scan_writer *w, bool complete, char *err, size_t errlen)
{
	if (!w) {
		tm_seterr(err, errlen, "scan writer: none");
		return -EINVAL;
	}
	bool all_truth = w->nframes > 0;
	for (int i = 0; i < w->nframes; i++)
		all_truth = all_truth && w->frames[i].has_truth;
	if (all_truth) {
		struct tum_entry *te = calloc((size_t)w->nframes, sizeof(*te));
		if (!te) {
			tm_seterr(err, errlen, "%s: out of memory", w->dir);
			return -ENOMEM;
		}
		struct tm_pose inv0;
		geom_pose_inverse(&w->frames[0].truth, &inv0);
		for (int i = 0; i < w->nframes; i++) {
			te[i].timestamp = (double)w->frames[i].e.utime / 1e6;
			geom_pose_compose(&inv0, &w->frames[i].truth, &te[i].pose);
		}
		char path[sizeof(w->at) + sizeof("/ground_truth.txt")];
		snprintf(path, sizeof(path), "%s/ground_truth.txt", w->at);
		int r = tum_write(path, te, w->nframes, w->do_fsync);
		free(te);
		if (r < 0) {
			tm_seterr(err, errlen, "%s/ground_truth.txt: %s", w->dir, strerror(-r));
			return r;
		}
	}
	int r = write_scan_json(w, complete && w->nframes >= w->planned, err, errlen);
	if (r == 0)
		w->finished = true;
	return r;
}

const char *scan_writer_dir(const struct scan_writer *w)
{
	return w->dir;
}

void scan_writer_free(struct scan_writer *w)
{
	if (!w)
		return;
	store_scan_release(w->hold);
	free(w->frames);
	free(w);
}

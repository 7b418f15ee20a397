/* worker.h - the vision thread: registers each frame of a scan while the
 * turntable moves on to the next stop, and closes the loop at the end.
 *
 * The main thread fills a frame slot from a small preallocated pool, submits
 * it, and gets the slot back with the result through an eventfd in its
 * sd-event loop. The worker owns nothing global: only the scan's pipeline
 * (its registration and the frames kept for the mosaic), whose result it
 * lends to the main thread at the end. */
#ifndef TOFMOSAIC_DAEMON_WORKER_H
#define TOFMOSAIC_DAEMON_WORKER_H

#include <stdbool.h>
#include <stdint.h>
#include <systemd/sd-event.h>

#include "tofmosaic/vision/mosaic.h"
#include "tofmosaic/pipeline/pipeline.h"

struct worker;

enum worker_result_kind {
	WORKER_STEP,    /* one frame registered (or left out: err set) */
	WORKER_DONE,    /* the scan's registration is finished: res (and pl) lent to the
			 * caller until it calls worker_mosaic or worker_end */
	WORKER_MOSAIC_BUILT, /* the mosaic is built, its files not yet written: mosaic is
			      * lent for reading (publishing) until WORKER_MOSAIC */
	WORKER_MOSAIC,  /* the mosaic is on disk: mosaic is the caller's now (or rc < 0) */
};

struct worker_result {
	enum worker_result_kind kind;
	uint64_t scan_seq;           /* which scan it belongs to (worker_begin's return) */
	int rc;                      /* 0, or -errno with err */
	struct scanreg_step step;    /* WORKER_STEP */
	struct pipeline *pl;         /* WORKER_DONE: the scan's, lent (NULL on a cancel) */
	struct scanreg_result res;   /* WORKER_DONE: points into pl */
	struct mosaic *mosaic;       /* WORKER_MOSAIC: free with mosaic_free; _BUILT: lent */
	struct scan_mosaic_result mres;
	int64_t frame_utime;         /* WORKER_STEP: the registered frame's acquisition time */
	int64_t busy_from_us, busy_to_us; /* monotonic: when the worker ran the job */
	char err[256];
};

typedef void (*worker_result_fn)(const struct worker_result *r, void *ud);

/* Starts the thread. nslots frames of width x height are allocated now.
 * NULL with errno set. For tests only: TOFMOSAIC_TEST_WORKER_DELAY_MS in
 * the environment makes every frame job that much slower (a slow worker, so
 * that the queue fills and the scan must wait for a slot). */
struct worker *worker_new(sd_event *ev, int nslots, int width, int height, worker_result_fn fn, void *ud);
/* Stops the thread (dropping queued work) and frees everything. */
void worker_free(struct worker *w);

/* A free frame slot to fill, or NULL when the worker still holds them all
 * (the caller waits: a scan never drops one of its own frames). */
struct tm_frame *worker_slot(struct worker *w);
/* Begins a scan's registration; returns its sequence number. Any scan still
 * under way is dropped. */
uint64_t worker_begin(struct worker *w, const struct tm_intrinsics *intr, const struct vis_params *p,
		      const struct vis_turntable *calib);
/* Gives back a slot from worker_slot() that will not be submitted. */
void worker_release(struct worker *w, struct tm_frame *slot);
/* Hands the slot from worker_slot() over. The slot comes back to the pool
 * when its WORKER_STEP result has been handed to the callback. 0 or -EINVAL. */
int worker_submit(struct worker *w, struct tm_frame *slot);
/* After the last frame: close the loop and report WORKER_DONE, then build
 * the mosaic with p from the frames kept (the main thread meanwhile writes
 * the registration's files), for worker_mosaic to hand over. */
int worker_finish(struct worker *w, const struct mosaic_params *p);
/* After WORKER_DONE, once the caller is done with its result: report
 * WORKER_MOSAIC_BUILT with the mosaic built after the registration (it can
 * be published before its files are written), write its files into the
 * scan directory open as dirfd (-1: reached by its path, dir), report
 * WORKER_MOSAIC, and free the scan's frames; messages name dir. 0 or
 * -ENOBUFS / -ENAMETOOLONG / -errno. */
int worker_mosaic(struct worker *w, int dirfd, const char *dir, bool do_fsync);
/* After WORKER_DONE, when no mosaic follows: the scan's frames and
 * registration are freed (the result is not to be read any more). 0 or
 * -ENOBUFS. */
int worker_end(struct worker *w);
/* Drops the scan under way: its queued jobs go (their slots back to the
 * pool) and its results are not reported. */
void worker_cancel(struct worker *w);
/* The worker thread answered within max_age_us (for the watchdog). */
bool worker_alive(struct worker *w, int64_t max_age_us);
/* Frames waiting for or in registration. */
int worker_backlog(struct worker *w);

#endif

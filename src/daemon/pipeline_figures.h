/* pipeline_figures.h - how long a scan's pipeline took, on the daemon's
 * monotonic clock: what `make bench` (section 7) reads from the one
 * "pipeline:" line the daemon logs at each mosaic. The scan controller
 * marks the moments (the last frame, a stop waiting for a worker slot, the
 * publish) and hands over each worker result's busy time; this file keeps
 * the sums and words the line. */
#ifndef TOFMOSAIC_DAEMON_PIPELINE_FIGURES_H
#define TOFMOSAIC_DAEMON_PIPELINE_FIGURES_H

#include <stdint.h>

struct pipeline_figures {
	int64_t t_last_frame_us;        /* monotonic: the last frame taken, 0 before */
	double busy_ms, busy_after_ms;  /* the worker's time, and how much of it after the last frame */
	double last_pair_ms, finish_ms; /* the last frame's registration, the finish (loop closure) */
	double published_ms;            /* last frame to the mosaic published */
	double busy_after_pub_ms;       /* the worker's time after the last frame, up to the publish */
	double build_ms;                /* building the mosaic */
	int slot_waits;                 /* stops that waited for a free worker slot */
	int64_t wait_since_us, waited_us;   /* that wait: since when (0: none now); in all */
};

/* All to zero, for a new scan. */
void figures_reset(struct pipeline_figures *f);
/* The last frame is taken now. */
void figures_last_frame(struct pipeline_figures *f);
/* A stop waits for a worker slot (counted once per stop), and stops waiting. */
void figures_wait(struct pipeline_figures *f);
void figures_waited(struct pipeline_figures *f);
/* A worker job busy from from_us to to_us (monotonic), split at the last
 * frame: before it the worker ran while the table moved, after it the scan
 * waits for the worker. Returns the job's ms. */
double figures_busy(struct pipeline_figures *f, int64_t from_us, int64_t to_us);
/* The mosaic is published now, built in build_ms. */
void figures_published(struct pipeline_figures *f, double build_ms);
/* The "pipeline:" line, once the mosaic's files took save_ms. */
void figures_log(const struct pipeline_figures *f, const char *scan_id, double save_ms);

#endif

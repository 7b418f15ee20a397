/* worker.c - the vision thread.
 *
 * Threading, all of it:
 *  - The main thread owns the control state, LCM, the camera and the
 *    turntable. It takes a free slot from the pool (worker_slot), fills it,
 *    submits it, and goes on moving the table.
 *  - The worker thread pops jobs (begin, frame, finish, mosaic, end) from a
 *    bounded queue, runs the scan's pipeline on them (pipeline.h: each
 *    frame registered and kept, the whole-scan adjustment, the mosaic from
 *    the frames kept, its files) and pushes a result.
 *  - Results come back to the main thread through an eventfd watched by its
 *    sd-event loop; the callback runs there, never on the worker. A frame's
 *    slot returns to the pool only when the main thread has taken its
 *    result, so a slot has one owner at a time: the main thread filling
 *    it, the queue, the worker, or the result on its way back.
 *  - The queues are bounded by construction: a frame job or result holds a
 *    slot, and there are nslots slots; control jobs (begin, finish, mosaic
 *    or end) come at most one of each per scan, and a cancel purges the
 *    cancelled scan's queued jobs, leaving one end in their place to free
 *    its frames. When every slot is busy, the main thread waits for
 *    one (the scan loses no frame); nothing is dropped here.
 *  - One mutex guards the queues, the slot flags and the heartbeat; the
 *    vision work runs outside it. */
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/eventfd.h>
#include <time.h>
#include <unistd.h>

#include "daemon/worker.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/store/store.h"

enum job_kind { JOB_BEGIN, JOB_FRAME, JOB_FINISH, JOB_MOSAIC, JOB_END, JOB_QUIT };

struct job {
	enum job_kind kind;
	uint64_t seq;
	int slot;
	struct tm_intrinsics intr;
	struct vis_params params;
	struct vis_turntable calib;
	bool has_calib;
	struct mosaic_params mosaic;
	bool do_fsync;
	/* JOB_MOSAIC: the scan directory through a descriptor of the job's
	 * own (dirfd, named `at`): the scan's may be closed, and its number
	 * reused by the next scan's, before the job ends; dir, for messages */
	int dirfd;
	char at[1024];
	char dir[1024];
};

/* What a job holds beyond itself, given back once it has run or is dropped. */
static void job_release(struct job *j)
{
	if (j->kind == JOB_MOSAIC && j->dirfd >= 0)
		close(j->dirfd);
	j->dirfd = -1;
}

#define QUEUE_EXTRA 4   /* control jobs / results beyond one per slot */

struct pending {                 /* a result on its way to the main thread */
	struct worker_result r;
	int slot;                /* the frame slot it frees when taken, or -1 */
};

struct worker {
	pthread_t thread;
	bool started;
	pthread_mutex_t lock;
	pthread_cond_t wake;
	int nslots;
	struct tm_frame **slots;
	bool *slot_busy;
	struct job *jobs;
	int job_head, job_len, job_cap;
	struct pending *results;
	int res_head, res_len, res_cap;
	int efd;
	sd_event_source *src;
	worker_result_fn fn;
	void *ud;
	uint64_t seq;          /* the scan the main thread wants results of */
	int64_t beat_us;
	int backlog;
	int delay_ms;          /* test only: TOFMOSAIC_TEST_WORKER_DELAY_MS */
	int64_t stall_at_us, stall_us; /* tests only: TOFMOSAICD_TEST_STALL_WORKER */
	/* the scan's pipeline: the worker thread's, its result lent to the
	 * main thread from WORKER_DONE until it queues the mosaic or the end */
	struct pipeline *pl;
	uint64_t pl_seq;
	/* the scan's mosaic, built right after the registration while the
	 * main thread writes the registration's files, waiting for JOB_MOSAIC
	 * (which publishes and writes it) or for the scan's end */
	struct mosaic *built;
	int built_rc;
	struct scan_mosaic_result built_res;
	int64_t built_from_us, built_to_us;
	char built_err[256];
};

/* The scan's frames, registration and built mosaic, once nothing will
 * read them again. */
static void drop_scan(struct worker *w)
{
	pipeline_free(w->pl);
	w->pl = NULL;
	mosaic_free(w->built);
	w->built = NULL;
	/* nothing built: a JOB_MOSAIC now says so rather than hand over NULL */
	w->built_rc = -ECANCELED;
	snprintf(w->built_err, sizeof(w->built_err), "no mosaic was built");
}

/* The scan this job belongs to is still the one the main thread wants. */
static bool still_wanted(struct worker *w, const struct job *j)
{
	pthread_mutex_lock(&w->lock);
	bool yes = j->seq == w->seq;
	pthread_mutex_unlock(&w->lock);
	return yes;
}

static void push_result(struct worker *w, struct worker_result *r, int slot)
{
	if (!r->busy_to_us)
		r->busy_to_us = clock_mono_us();
	pthread_mutex_lock(&w->lock);
	if (w->res_len < w->res_cap) {
		w->results[(w->res_head + w->res_len) % w->res_cap] = (struct pending){ *r, slot };
		w->res_len++;
	} else {
		/* cannot happen with the bounds above; never leak the mosaic */
		if (r->kind != WORKER_MOSAIC_BUILT)
			mosaic_free(r->mosaic);
		if (slot >= 0)
			w->slot_busy[slot] = false;
	}
	pthread_mutex_unlock(&w->lock);
	uint64_t one = 1;
	(void)!write(w->efd, &one, sizeof(one));
}

static void run_job(struct worker *w, struct job *j)
{
	struct worker_result r;
	memset(&r, 0, sizeof(r));
	r.scan_seq = j->seq;
	r.busy_from_us = clock_mono_us();
	switch (j->kind) {
	case JOB_BEGIN:
		drop_scan(w);
		w->pl = pipeline_new(&j->intr, &j->params, j->has_calib ? &j->calib : NULL, r.err, sizeof(r.err));
		w->pl_seq = j->seq;
		if (!w->pl) {
			r.kind = WORKER_STEP;
			r.rc = -EINVAL;
			r.step.position = -1;
			push_result(w, &r, -1);
		}
		break;
	case JOB_FRAME:
		r.kind = WORKER_STEP;
		if (w->delay_ms > 0)
			nanosleep(&(struct timespec){ w->delay_ms / 1000, (w->delay_ms % 1000) * 1000000L }, NULL);
		if (!w->pl || w->pl_seq != j->seq) {
			r.rc = -ECANCELED;
			snprintf(r.err, sizeof(r.err), "no registration under way");
		} else {
			r.rc = pipeline_add(w->pl, w->slots[j->slot], &r.step, r.err, sizeof(r.err));
		}
		r.step.index = w->slots[j->slot]->index;
		r.frame_utime = w->slots[j->slot]->utime;
		pthread_mutex_lock(&w->lock);
		w->backlog--;
		pthread_mutex_unlock(&w->lock);
		push_result(w, &r, j->slot);   /* the slot stays busy until the result is taken */
		break;
	case JOB_FINISH:
		r.kind = WORKER_DONE;
		if (!w->pl || w->pl_seq != j->seq) {
			r.rc = -ECANCELED;
			snprintf(r.err, sizeof(r.err), "no registration under way");
		} else {
			r.rc = pipeline_finish(w->pl, &r.res, r.err, sizeof(r.err));
			r.pl = w->pl;   /* lent: from here on both threads only read it */
		}
		push_result(w, &r, -1);
		/* not for a scan aborted or failed meanwhile: the next scan's
		 * frames would wait behind it, and a shutdown too */
		if (r.rc < 0 || !still_wanted(w, j))
			break;
		/* the mosaic now, from the frames kept, while the main thread
		 * writes poses.txt and registration.json: it reads the same
		 * finished pipeline, and neither changes it */
		w->built_from_us = clock_mono_us();
		w->built_rc = pipeline_mosaic(w->pl, &j->mosaic, &w->built, &w->built_res, w->built_err,
					      sizeof(w->built_err));
		w->built_to_us = clock_mono_us();
		break;
	case JOB_MOSAIC:
		/* built after the registration, from the frames the pipeline
		 * kept: nothing is read back from disk; the one place the worker
		 * writes files, so that the main thread never waits on the disk
		 * for them */
		if (!w->pl || w->pl_seq != j->seq) {
			r.rc = -ECANCELED;
			snprintf(r.err, sizeof(r.err), "no registration under way");
		} else {
			r.rc = w->built_rc;
			r.mosaic = w->built;
			r.mres = w->built_res;
			snprintf(r.err, sizeof(r.err), "%s", w->built_err);
			w->built = NULL;
		}
		/* the frames are not needed any more, however it went */
		drop_scan(w);
		if (r.rc == 0) {
			/* lent to the main thread to publish while the files are
			 * written: both only read it until WORKER_MOSAIC */
			r.kind = WORKER_MOSAIC_BUILT;
			r.busy_from_us = w->built_from_us;   /* the building's time */
			r.busy_to_us = w->built_to_us;
			push_result(w, &r, -1);
			r.busy_from_us = clock_mono_us();
			r.busy_to_us = 0;
			r.rc = pipeline_write_mosaic(j->at, r.mosaic, j->do_fsync, &r.mres, r.err, sizeof(r.err));
		}
		store_path_humanize(r.err, sizeof(r.err), j->at, j->dir);
		store_path_humanize(r.mres.preview, sizeof(r.mres.preview), j->at, j->dir);
		r.kind = WORKER_MOSAIC;
		push_result(w, &r, -1);
		break;
	case JOB_END:
		drop_scan(w);
		break;
	case JOB_QUIT:
		break;
	}
}

/* Tests only: TOFMOSAICD_TEST_STALL_WORKER=AFTER_S,FOR_S makes the thread
 * stop answering AFTER_S seconds after it starts, for FOR_S seconds, as a
 * hung registration would: how tests/system/sd_notify.sh sees the watchdog
 * go unfed. Not in --help: nothing in the field should set it. */
static void stall_setup(struct worker *w)
{
	const char *v = getenv("TOFMOSAICD_TEST_STALL_WORKER");
	double after, len;
	if (v && sscanf(v, "%lf,%lf", &after, &len) == 2 && after >= 0 && len > 0) {
		w->stall_at_us = clock_mono_us() + (int64_t)(after * 1e6);
		w->stall_us = (int64_t)(len * 1e6);
	}
}

static void stall_maybe(struct worker *w)
{
	if (!w->stall_us || clock_mono_us() < w->stall_at_us)
		return;
	int64_t us = w->stall_us;
	w->stall_us = 0;
	struct timespec ts = { .tv_sec = us / 1000000, .tv_nsec = (us % 1000000) * 1000 };
	while (nanosleep(&ts, &ts) < 0 && errno == EINTR)
		;
}

static void *worker_main(void *arg)
{
	struct worker *w = arg;
	for (;;) {
		stall_maybe(w);
		pthread_mutex_lock(&w->lock);
		while (w->job_len == 0) {
			w->beat_us = clock_mono_us();
			struct timespec ts;
			/* the monotonic clock (the condition's, set at init): a wall
			 * clock set back an hour must not put the heartbeat to sleep
			 * for that hour (tests/system/clock_jump.sh) */
			clock_gettime(CLOCK_MONOTONIC, &ts);
			ts.tv_sec += 1;   /* wake up now and then to show it is alive */
			pthread_cond_timedwait(&w->wake, &w->lock, &ts);
			if (w->stall_us && clock_mono_us() >= w->stall_at_us)
				break;
		}
		if (w->job_len == 0) {
			pthread_mutex_unlock(&w->lock);
			continue;
		}
		struct job j = w->jobs[w->job_head];
		w->job_head = (w->job_head + 1) % w->job_cap;
		w->job_len--;
		w->beat_us = clock_mono_us();
		bool stale = j.seq != w->seq && j.kind != JOB_QUIT;
		if (stale && j.kind == JOB_FRAME) {
			w->slot_busy[j.slot] = false;
			w->backlog--;
		}
		pthread_mutex_unlock(&w->lock);
		if (j.kind == JOB_QUIT)
			break;
		if (!stale)
			run_job(w, &j);
		job_release(&j);
	}
	drop_scan(w);
	return NULL;
}

/* Queues j, the lock held. 0, or -ENOBUFS when the queue is full. */
static int push_job_locked(struct worker *w, const struct job *j)
{
	if (w->job_len == w->job_cap)
		return -ENOBUFS;
	w->jobs[(w->job_head + w->job_len) % w->job_cap] = *j;
	w->job_len++;
	pthread_cond_signal(&w->wake);
	return 0;
}

static int push_job(struct worker *w, const struct job *j)
{
	pthread_mutex_lock(&w->lock);
	int rc = push_job_locked(w, j);
	pthread_mutex_unlock(&w->lock);
	return rc;
}

static int on_results(sd_event_source *s, int fd, uint32_t revents, void *ud)
{
	struct worker *w = ud;
	uint64_t n;
	(void)!read(w->efd, &n, sizeof(n));
	for (;;) {
		pthread_mutex_lock(&w->lock);
		if (w->res_len == 0) {
			pthread_mutex_unlock(&w->lock);
			break;
		}
		struct pending p = w->results[w->res_head];
		struct worker_result r = p.r;
		w->res_head = (w->res_head + 1) % w->res_cap;
		w->res_len--;
		if (p.slot >= 0)
			w->slot_busy[p.slot] = false;
		uint64_t want = w->seq;
		pthread_mutex_unlock(&w->lock);
		if (r.scan_seq != want) {
			if (r.kind != WORKER_MOSAIC_BUILT)
				mosaic_free(r.mosaic);
			continue;
		}
		w->fn(&r, w->ud);
	}
	return 0;
}

struct worker *worker_new(sd_event *ev, int nslots, int width, int height, worker_result_fn fn, void *ud)
{
	struct worker *w = calloc(1, sizeof(*w));
	if (!w)
		goto nomem;
	w->efd = -1;
	pthread_mutex_init(&w->lock, NULL);
	pthread_condattr_t ca;
	pthread_condattr_init(&ca);
	pthread_condattr_setclock(&ca, CLOCK_MONOTONIC);
	pthread_cond_init(&w->wake, &ca);
	pthread_condattr_destroy(&ca);
	w->nslots = nslots;
	w->fn = fn;
	w->ud = ud;
	w->job_cap = nslots + QUEUE_EXTRA;
	w->res_cap = nslots + QUEUE_EXTRA;
	w->slots = calloc((size_t)nslots, sizeof(*w->slots));
	w->slot_busy = calloc((size_t)nslots, sizeof(*w->slot_busy));
	w->jobs = calloc((size_t)w->job_cap, sizeof(*w->jobs));
	w->results = calloc((size_t)w->res_cap, sizeof(*w->results));
	if (!w->slots || !w->slot_busy || !w->jobs || !w->results)
		goto nomem;
	for (int i = 0; i < nslots; i++)
		if (!(w->slots[i] = tm_frame_new(width, height, true)))
			goto nomem;
	w->efd = eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
	if (w->efd < 0)
		goto fail;
	int rc = sd_event_add_io(ev, &w->src, w->efd, EPOLLIN, on_results, w);
	if (rc < 0) {
		errno = -rc;
		goto fail;
	}
	w->beat_us = clock_mono_us();
	drop_scan(w);   /* nothing built yet: a mosaic job now says so */
	const char *delay = getenv("TOFMOSAIC_TEST_WORKER_DELAY_MS");
	if (delay)
		w->delay_ms = (int)strtol(delay, NULL, 10);
	if (w->delay_ms < 0 || w->delay_ms > 10000)
		w->delay_ms = 0;
	stall_setup(w);
	if ((rc = pthread_create(&w->thread, NULL, worker_main, w)) != 0) {
		errno = rc;
		goto fail;
	}
	w->started = true;
	return w;
nomem:
	errno = ENOMEM;
fail:;
	int e = errno;
	worker_free(w);
	errno = e;
	return NULL;
}

void worker_free(struct worker *w)
{
	if (!w)
		return;
	if (w->started) {
		pthread_mutex_lock(&w->lock);
		w->seq++;   /* everything queued is stale now */
		for (int i = 0; i < w->job_len; i++)
			job_release(&w->jobs[(w->job_head + i) % w->job_cap]);
		w->job_head = w->job_len = 0;
		pthread_mutex_unlock(&w->lock);
		struct job q = { .kind = JOB_QUIT };
		(void)push_job(w, &q);
		pthread_join(w->thread, NULL);
	}
	for (int i = 0; i < w->res_len; i++) {
		struct worker_result *r = &w->results[(w->res_head + i) % w->res_cap].r;
		if (r->kind != WORKER_MOSAIC_BUILT)
			mosaic_free(r->mosaic);
	}
	sd_event_source_unref(w->src);
	if (w->efd >= 0)
		close(w->efd);
	for (int i = 0; w->slots && i < w->nslots; i++)
		tm_frame_free(w->slots[i]);
	free(w->slots);
	free(w->slot_busy);
	free(w->jobs);
	free(w->results);
	pthread_cond_destroy(&w->wake);
	pthread_mutex_destroy(&w->lock);
	free(w);
}

struct tm_frame *worker_slot(struct worker *w)
{
	struct tm_frame *f = NULL;
	pthread_mutex_lock(&w->lock);
	for (int i = 0; i < w->nslots && !f; i++)
		if (!w->slot_busy[i]) {
			w->slot_busy[i] = true;
			f = w->slots[i];
		}
	pthread_mutex_unlock(&w->lock);
	return f;
}

uint64_t worker_begin(struct worker *w, const struct tm_intrinsics *intr, const struct vis_params *p,
		      const struct vis_turntable *calib)
{
	pthread_mutex_lock(&w->lock);
	uint64_t seq = ++w->seq;
	pthread_mutex_unlock(&w->lock);
	struct job j = { .kind = JOB_BEGIN, .seq = seq, .intr = *intr, .params = *p };
	if (calib && calib->valid) {
		j.calib = *calib;
		j.has_calib = true;
	}
	(void)push_job(w, &j);   /* cannot be full: a begin follows a finish or cancel */
	return seq;
}

void worker_release(struct worker *w, struct tm_frame *slot)
{
	pthread_mutex_lock(&w->lock);
	for (int i = 0; i < w->nslots; i++)
		if (w->slots[i] == slot)
			w->slot_busy[i] = false;
	pthread_mutex_unlock(&w->lock);
}

int worker_submit(struct worker *w, struct tm_frame *slot)
{
	int i;
	for (i = 0; i < w->nslots; i++)
		if (w->slots[i] == slot)
			break;
	if (i == w->nslots)
		return -EINVAL;
	pthread_mutex_lock(&w->lock);
	uint64_t seq = w->seq;
	w->backlog++;
	pthread_mutex_unlock(&w->lock);
	struct job j = { .kind = JOB_FRAME, .seq = seq, .slot = i };
	int rc = push_job(w, &j);
	if (rc < 0) {
		pthread_mutex_lock(&w->lock);
		w->slot_busy[i] = false;
		w->backlog--;
		pthread_mutex_unlock(&w->lock);
	}
	return rc;
}

int worker_finish(struct worker *w, const struct mosaic_params *p)
{
	pthread_mutex_lock(&w->lock);
	uint64_t seq = w->seq;
	pthread_mutex_unlock(&w->lock);
	struct job j = { .kind = JOB_FINISH, .seq = seq, .mosaic = *p };
	return push_job(w, &j);
}

int worker_mosaic(struct worker *w, int dirfd, const char *dir, bool do_fsync)
{
	pthread_mutex_lock(&w->lock);
	uint64_t seq = w->seq;
	pthread_mutex_unlock(&w->lock);
	struct job j = { .kind = JOB_MOSAIC, .seq = seq, .do_fsync = do_fsync, .dirfd = -1 };
	if (snprintf(j.dir, sizeof(j.dir), "%s", dir) >= (int)sizeof(j.dir))
		return -ENAMETOOLONG;
	if (dirfd < 0)
		snprintf(j.at, sizeof(j.at), "%s", j.dir);
	else if ((j.dirfd = fcntl(dirfd, F_DUPFD_CLOEXEC, 0)) < 0)
		return -errno;
	else if (store_fd_path(j.dirfd, j.at, sizeof(j.at)) < 0)
		snprintf(j.at, sizeof(j.at), "%s", j.dir);
	int rc = push_job(w, &j);
	if (rc < 0)
		job_release(&j);
	return rc;
}

int worker_end(struct worker *w)
{
	pthread_mutex_lock(&w->lock);
	uint64_t seq = w->seq;
	pthread_mutex_unlock(&w->lock);
	struct job j = { .kind = JOB_END, .seq = seq };
	return push_job(w, &j);
}

void worker_cancel(struct worker *w)
{
	pthread_mutex_lock(&w->lock);
	w->seq++;
	/* purge what is queued now, so that the queue's bound holds however
	 * often scans are started and aborted while the worker is busy */
	int kept = 0;
	for (int i = 0; i < w->job_len; i++) {
		struct job *j = &w->jobs[(w->job_head + i) % w->job_cap];
		if (j->kind == JOB_QUIT) {
			w->jobs[(w->job_head + kept++) % w->job_cap] = *j;
		} else if (j->kind == JOB_FRAME) {
			w->slot_busy[j->slot] = false;
			w->backlog--;
		} else
			job_release(j);
	}
	w->job_len = kept;
	/* and the cancelled scan's frames and mosaic go now, not at the next
	 * scan's begin (a JOB_END is never stale: it carries the new seq) */
	(void)push_job_locked(w, &(struct job){ .kind = JOB_END, .seq = w->seq, .dirfd = -1 });
	pthread_mutex_unlock(&w->lock);
}

bool worker_alive(struct worker *w, int64_t max_age_us)
{
	pthread_mutex_lock(&w->lock);
	/* a worker busy on a job updates the beat when it takes the next one;
	 * one that is idle updates it every second */
	bool ok = clock_mono_us() - w->beat_us <= max_age_us;
	pthread_mutex_unlock(&w->lock);
	return ok;
}

int worker_backlog(struct worker *w)
{
	pthread_mutex_lock(&w->lock);
	int n = w->backlog;
	pthread_mutex_unlock(&w->lock);
	return n;
}

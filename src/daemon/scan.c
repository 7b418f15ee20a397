/* scan.c - the scan state machine.
 *
 *   idle -> homing -> moving -> settling -> capturing -> moving ... -> finishing -> idle
 *
 * with error (and abort) reachable from every state. One timer drives it:
 * while the table moves the timer polls it (tt_poll never blocks longer than
 * one bus transaction); while settling the timer is the settle time; while
 * capturing it fires once per frame of the stop, so that the loop (an abort,
 * a status request) is served between the frames averaged at a stop.
 *
 * Pipelining: frame k goes to the worker (worker.c) as soon as it is
 * grabbed, before it is written, and the table moves on to stop k+1 while
 * the worker registers it; after the last frame the worker closes the loop
 * and builds the mosaic. The scan's own frames are never dropped: with
 * every slot in registration, the scan waits at its stop. The live frames
 * on LCM are another matter: a publish that fails is counted
 * (frames_dropped) and the scan goes on. */
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "daemon/health.h"
#include "daemon/pipeline_figures.h"
#include "daemon/retention.h"
#include "daemon/scan.h"
#include "daemon/worker.h"
#include "tofmosaic/bus/bus.h"
#include "tofmosaic/camera/camera.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/common/config.h"
#include "tofmosaic/common/log.h"
#include "tofmosaic/store/store.h"
#include "tofmosaic/turntable/turntable.h"

#define POLL_US 10000   /* turntable poll period while it moves */
#define SLOT_WAIT_US 5000 /* retry period while every frame slot is in registration */
#define WORKER_SLOTS 3    /* frames in flight between the main thread and the worker */

struct scan_ctl {
	sd_event *ev;
	struct scan_parts p;
	scan_done_fn done;
	void *done_ud;
	sd_event_source *tick;
	enum scan_state state;

	/* the scan under way (or the last one) */
	char id[64];
	char dir[PATH_MAX];           /* ROOT/ID, for messages; files go through sd */
	struct scan_dir sd;           /* the directory claimed for it, held open */
	int planned, next;
	double start_deg, step_deg;
	int projection;               /* of the mosaic, 0 = its default */
	int64_t deadline_us;          /* monotonic: the current motion must end by then */
	struct scan_writer *writer;
	struct scan_log *log;         /* the scan's own traffic, fed by the bus's recorder */
	int log_rc;                   /* its first write error, acted on by log_failed */
	char log_err[300];
	sd_event_source *log_failed;  /* defers that failure out of the publish that hit it */
	struct tm_frame *frame, *acc_frame;  /* the stop's frame; the one grabbed into, to average */
	struct tm_frame_avg *avg;
	char last_error[600];
	char no_camera[300];     /* why there is no camera (p.cam NULL) */
	int grab_tries;          /* timed-out grabs retried at this stop */
	char tt_fault[256];      /* the table's last fault, "" while it answers and has none */
	int64_t idle_poll_us;    /* when the table was last read between scans */
	bool unlogged;           /* what is being published now stays out of the scan's log */
	struct health *health;   /* each part's, the camera's and the turntable's reported here */
	struct health own_health;   /* when the daemon gives none */
	double angle_deg;
	struct worker *worker;
	struct vis_params vis;
	int poses_done;
	int last_reg_index;      /* the frame the next pose is relative to */
	struct tm_frame *slot;   /* the worker's slot the stop is grabbed for, NULL without */
	int grabbed;             /* frames grabbed at this stop so far */
	bool finish_queued;      /* the worker has the loop closure */
	int stop_frames;         /* of how many (latched: a reload must not change it mid-stop) */
	struct pipeline_figures fig;   /* the pipeline timed: make bench reads the log line */

	int scans_completed, scans_failed, frames_published, frames_dropped, commands_refused;
	int scans_unprocessed;   /* complete scans whose registration or mosaic failed */
	bool processed;          /* this scan's registration and mosaic were written */
	scan_state_fn observer;
	void *observer_ud;
	scan_changed_fn changed;      /* the daemon's STATUS= to systemd */
	void *changed_ud;
};

const char *scan_state_name(enum scan_state s)
{
	static const char *const names[] = { "idle", "homing", "moving", "settling",
					     "capturing", "finishing", "error", "starting", "no camera" };
	return (unsigned)s < sizeof(names) / sizeof(names[0]) ? names[s] : "?";
}

/* A store message names the scan's directory by ROOT/ID, not by the
 * descriptor it was reached through. */
static void report_camera(struct scan_ctl *c);

static void humanize(const struct scan_ctl *c, char *msg, size_t len)
{
	if (c->sd.fd >= 0)
		store_path_humanize(msg, len, c->sd.at, c->dir);
}

static void set_state(struct scan_ctl *c, enum scan_state s)
{
	if (c->state == s)
		return;
	log_debug("scan %s: %s -> %s", c->id, scan_state_name(c->state), scan_state_name(s));
	c->state = s;
	scanctl_publish_status(c);
	if (c->observer)
		c->observer(c, s, c->next, c->planned, c->observer_ud);
}

static bool active(const struct scan_ctl *c)
{
	return c->state >= SCAN_HOMING && c->state <= SCAN_CAPTURING;
}

static void arm(struct scan_ctl *c, uint64_t usec)
{
	/* an observer that aborted the scan from set_state must not re-arm it */
	if (!active(c))
		return;
	(void)sd_event_source_set_time_relative(c->tick, usec);
	(void)sd_event_source_set_enabled(c->tick, SD_EVENT_ONESHOT);
}

static bool disk_error(int rc)
{
	return rc == -ENOSPC || rc == -EDQUOT || rc == -EIO || rc == -EROFS;
}

/* The bus's recorder while a scan runs: its own traffic into its log. A
 * failure cannot fail the scan here (this may be the status that fail()
 * itself publishes), so it is deferred to the loop's next turn. */
static void on_publish(const char *channel, int64_t utime, const void *data, size_t len, void *ud)
{
	struct scan_ctl *c = ud;
	if (!c->log || c->log_rc < 0 || c->unlogged)
		return;
	int rc = scan_log_write(c->log, channel, utime, data, len, c->log_err, sizeof(c->log_err));
	if (rc < 0) {
		c->log_rc = rc;
		(void)sd_event_source_set_enabled(c->log_failed, SD_EVENT_ONESHOT);
	}
}

static void close_log(struct scan_ctl *c, char *err, size_t errlen, int *rc)
{
	if (c->p.bus)
		bus_set_recorder(c->p.bus, NULL, NULL);
	if (!c->log)
		return;
	struct scan_log_stats st;
	scan_log_get_stats(c->log, &st);
	/* kept for an incomplete scan too: it tells what happened */
	int64_t t0 = clock_mono_us();
	*rc = scan_log_close(c->log, c->log_rc == 0, err, errlen);
	c->log = NULL;
	/* what the log cost the event loop, for the field's own logs */
	if (*rc == 0)
		log_info("scan %s: " SCAN_LOG_NAME ": %lld messages, %.1f MB, longest write %.1f ms, closed in %.1f ms",
			 c->id, (long long)st.events, (double)st.bytes / STORE_MB, (double)st.max_write_us / 1000.0,
			 (double)(clock_mono_us() - t0) / 1000.0);
}

static void drop_slot(struct scan_ctl *c)
{
	if (c->slot)
		worker_release(c->worker, c->slot);
	c->slot = NULL;
}

/* The turntable's health: its name, and its fault while it has one. */
static void report_table(struct scan_ctl *c)
{
	(void)health_report(c->health, "turntable", c->tt_fault[0] ? BUS_HEALTH_FAILED : BUS_HEALTH_OK,
			    "%.20s%s%.100s", tt_name(c->p.tt), c->tt_fault[0] ? ": " : "", c->tt_fault);
}

/* Reads the table into *st and keeps what the status says of it: its
 * position, and its fault ("" while it answers and has none). 0, or the
 * poll's -errno. */
static int read_table(struct scan_ctl *c, struct tt_status *st)
{
	int rc = tt_poll(c->p.tt, st);
	if (rc < 0) {
		snprintf(c->tt_fault, sizeof(c->tt_fault), "poll: %s", strerror(-rc));
		report_table(c);
		return rc;
	}
	c->angle_deg = st->position_deg;
	snprintf(c->tt_fault, sizeof(c->tt_fault), "%s",
		 st->state == TT_FAULT ? (st->fault[0] ? st->fault : "fault") : "");
	report_table(c);
	return 0;
}

/* The end of a scan in the counters (sign -1 takes it back). */
static void count_scan(struct scan_ctl *c, bool complete, bool processed, int sign)
{
	c->scans_completed += sign * complete;
	c->scans_failed += sign * !complete;
	c->scans_unprocessed += sign * (complete && !processed);
}

static void close_scan(struct scan_ctl *c, bool complete)
{
	char err[400] = "";
	int lrc = 0;
	drop_slot(c);
	if (c->log && c->p.bus) {
		/* the scan's own log ends with the status it ends in, counters
		 * and all (as they will be if its last writes succeed), so that
		 * a replayed bus.lcmlog shows the scan counted; into the log
		 * only: a client on the bus that saw it would take the scan
		 * for ended before its scan.json and ground_truth.txt are */
		const bool ok = complete && (!c->worker || c->processed);
		count_scan(c, complete, ok, +1);
		bus_set_record_only(c->p.bus, true);
		scanctl_publish_status(c);
		bus_set_record_only(c->p.bus, false);
		count_scan(c, complete, ok, -1);
	}
	close_log(c, err, sizeof(err), &lrc);
	humanize(c, err, sizeof(err));
	if (lrc < 0 && c->log_rc == 0) {
		/* the last write of the scan: the log's fsync or rename */
		char fs[PATH_MAX + 64];
		snprintf(c->last_error, sizeof(c->last_error), "store: %s (%s)", err,
			 retention_free_space(c->p.cfg, fs, sizeof(fs)));
		log_err("scan %s: %s", c->id, c->last_error);
		complete = false;
		set_state(c, SCAN_ERROR);
	}
	/* taking the frames and processing them are two things: a scan whose
	 * registration or mosaic failed is complete, and says it is not
	 * processed (tofmosaic process makes the rest from its frames) */
	const bool tried = complete && c->worker;
	bool processed = complete && (!c->worker || c->processed);
	if (c->writer && tried)
		scan_writer_set_processed(c->writer, c->processed, c->last_error);
	if (c->writer) {
		if (scan_writer_finish(c->writer, complete, err, sizeof(err)) < 0) {
			humanize(c, err, sizeof(err));
			log_err("scan %s: closing %s: %s", c->id, c->dir, err);
			complete = false;
		}
		scan_writer_free(c->writer);
		c->writer = NULL;
	}
	if (!complete)
		processed = false;
	count_scan(c, complete, processed, +1);
	if (c->id[0] && retention_prune(c->p.cfg, c->id, err, sizeof(err)) == -ENOSPC)
		log_warn("store: %s, ignoring until the next scan", err);
	if (c->state == SCAN_ERROR && lrc < 0)
		set_state(c, SCAN_IDLE);
	/* the counters changed: a client waiting for the end reads them here */
	scanctl_publish_status(c);
	if (c->done)
		c->done(c, complete, processed, c->dir, c->done_ud);
}

static void fail(struct scan_ctl *c, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void fail(struct scan_ctl *c, const char *fmt, ...)
{
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(c->last_error, sizeof(c->last_error), fmt, ap);
	va_end(ap);
	log_err("scan %s: %s", c->id, c->last_error);
	/* the table stops before anything else happens */
	(void)tt_stop(c->p.tt);
	/* and the status says what the table is now: a failed command (not
	 * only a poll) may have left it faulted, and "turntable ok" beside
	 * this error would be a lie until the next poll */
	struct tt_status ts;
	(void)read_table(c, &ts);
	if (c->worker)
		worker_cancel(c->worker);
	drop_slot(c);
	(void)sd_event_source_set_enabled(c->tick, SD_EVENT_OFF);
	set_state(c, SCAN_ERROR);
	close_scan(c, false);
}

/* A write to the scan directory failed: the scan fails as any does (the
 * table stopped, scan.json left incomplete), and the box is idle again,
 * ready for the next scan once there is room. */
static void store_failed(struct scan_ctl *c, const char *what)
{
	char fs[PATH_MAX + 64], msg[1024];
	snprintf(msg, sizeof(msg), "%s", what);
	humanize(c, msg, sizeof(msg));
	fail(c, "store: %s (%s)", msg, retention_free_space(c->p.cfg, fs, sizeof(fs)));
	if (c->state == SCAN_ERROR)
		set_state(c, SCAN_IDLE);
}

static int on_log_failed(sd_event_source *s, void *ud)
{
	struct scan_ctl *c = ud;
	if (c->log && c->log_rc < 0)
		store_failed(c, c->log_err);
	return 0;
}

static void begin_move(struct scan_ctl *c)
{
	double target = c->start_deg + c->next * c->step_deg;
	int rc = tt_move_to(c->p.tt, target);
	if (rc < 0) {
		char why[256];
		fail(c, "turntable %s: move to %.2f°: %s", tt_name(c->p.tt), target,
		     tt_error(c->p.tt, rc, why, sizeof(why)));
		return;
	}
	c->deadline_us = clock_mono_us() + (int64_t)(c->p.cfg->turntable.move_timeout_s * 1e6);
	set_state(c, SCAN_MOVING);
	arm(c, POLL_US);
}

/* Frames averaged at a stop: a replayed scan's frames are one a stop
 * already, and averaging would mix stops. */
static int frames_per_stop(const struct scan_ctl *c)
{
	return (cam_caps(c->p.cfg) & CAM_CAP_RECORDED) ? 1 : c->p.cfg->scan.frames_per_stop;
}

/* Grabs the next of the stop's frames into c->frame (one a stop) or adds it
 * to the stop's average (common/frame.c). */
static int grab_one(struct scan_ctl *c)
{
	if (c->stop_frames == 1)
		return cam_grab(c->p.cam, c->frame);
	int rc = cam_grab(c->p.cam, c->acc_frame);
	if (rc == 0)
		tm_frame_avg_add(c->avg, c->grabbed, c->acc_frame, c->frame);
	return rc;
}

static void finish_scan(struct scan_ctl *c)
{
	set_state(c, SCAN_FINISHING);
	if (c->state != SCAN_FINISHING)
		return;   /* aborted by an observer */
	(void)sd_event_source_set_enabled(c->tick, SD_EVENT_OFF);
	if (c->worker) {
		/* the scan closes when the worker hands back the registration
		 * (the loop closure was queued with the last frame) */
		if (!c->finish_queued)
			fail(c, "registration: cannot queue the loop closure");
		return;
	}
	set_state(c, SCAN_IDLE);
	close_scan(c, true);
}

/* The table at a stop, read again: a drive can raise an alarm (or stop
 * answering) while it settles or while the camera grabs, after it said it
 * was in position. A stop counts only if the table was healthy from its
 * arrival to the end of its grab; else the scan fails here and the stop's
 * frame is not kept. true: healthy. */
static bool table_still_ok(struct scan_ctl *c, const char *when)
{
	struct tt_status st;
	int rc = read_table(c, &st);
	if (rc < 0) {
		fail(c, "turntable %s: %s stop %d: poll: %s", tt_name(c->p.tt), when, c->next, strerror(-rc));
		return false;
	}
	if (st.state == TT_FAULT) {
		fail(c, "turntable %s: %s stop %d: %s; the stop's frame is not kept", tt_name(c->p.tt), when,
		     c->next, c->tt_fault);
		return false;
	}
	return true;
}

/* Settled at the stop: take a slot for the worker, then capture. */
static void begin_capture(struct scan_ctl *c)
{
	if (c->worker && !c->slot && !(c->slot = worker_slot(c->worker))) {
		/* registration is behind: wait here, at the stop, rather than
		 * drop a frame of our own */
		figures_wait(&c->fig);
		arm(c, SLOT_WAIT_US);
		return;
	}
	figures_waited(&c->fig);
	if (!table_still_ok(c, "settling at"))
		return;
	c->grabbed = 0;
	c->stop_frames = frames_per_stop(c);
	set_state(c, SCAN_CAPTURING);
	arm(c, 0);
}

/* The stop's frame is whole in c->frame: to the worker, to disk, to LCM,
 * then on to the next stop. */
static void stop_done(struct scan_ctl *c)
{
	char err[512];
	struct tm_frame *f = c->frame;
	f->index = (uint32_t)c->next;
	f->has_angle = true;
	f->angle_deg = c->start_deg + c->next * c->step_deg;
	if (c->next + 1 == c->planned)
		figures_last_frame(&c->fig);
	/* registration first: it runs while the frame is written and the table
	 * moves on */
	if (c->slot) {
		if (tm_frame_copy(c->slot, f) < 0 || worker_submit(c->worker, c->slot) < 0) {
			worker_release(c->worker, c->slot);
			log_warn("scan %s: frame %d not handed to registration, ignoring", c->id, c->next);
		}
		c->slot = NULL;
	}
	/* and the loop closure right after the last frame, also while it is
	 * written; the mosaic follows it in the worker, from the frames it
	 * kept, about the axis the registration used */
	if (c->worker && c->next + 1 == c->planned) {
		struct mosaic_params mp;
		mosaic_params_default(&mp);
		if (c->projection)
			mp.projection = (enum mosaic_projection)c->projection;
		c->finish_queued = worker_finish(c->worker, &mp) == 0;
	}
	int rc = scan_writer_add_frame(c->writer, f, err, sizeof(err));
	if (rc < 0) {
		humanize(c, err, sizeof(err));
		store_failed(c, err);
		return;
	}
	if (c->p.bus && c->p.cfg->lcm.publish_frames) {
		bool zlib = c->p.cfg->lcm.frame_compression == CFG_COMPRESSION_ZLIB;
		rc = bus_publish_frame(c->p.bus, c->id, c->planned, f, &cam_get_info(c->p.cam)->intr, zlib);
		if (rc < 0) {
			/* live traffic may be lost; the frame is safe on disk */
			c->frames_dropped++;
			log_warn("scan %s: publishing frame %d: %s, ignoring", c->id, c->next, strerror(-rc));
		} else {
			c->frames_published++;
		}
	}
	/* frames count from 0 everywhere (files, poses, registration) */
	log_info("scan %s: frame %d (%d of %d) at %.2f°", c->id, c->next, c->next + 1, c->planned, f->angle_deg);
	c->next++;
	if (c->next < c->planned)
		begin_move(c);
	else
		finish_scan(c);
}

/* One frame of the stop; the timer brings the next. */
static void capture(struct scan_ctl *c)
{
	const int n = c->stop_frames;
	int rc = grab_one(c);
	if (rc == -EAGAIN && c->grab_tries < c->p.cfg->scan.grab_retries) {
		/* a camera that missed one frame usually delivers the next: the
		 * table is still at the stop, so take the stop again before giving up */
		c->grab_tries++;
		log_warn("scan %s: camera %s: grab at stop %d timed out, trying again (%d of %d)", c->id,
			 cam_get_info(c->p.cam)->backend, c->next, c->grab_tries, c->p.cfg->scan.grab_retries);
		c->grabbed = 0;
		arm(c, 0);
		return;
	}
	if (rc < 0) {
		c->grab_tries = 0;
		fail(c, "camera %s: grab at stop %d: %s", cam_get_info(c->p.cam)->backend, c->next,
		     rc == -ENODEV ? "the camera is gone" : rc == -EAGAIN ? "timed out" : strerror(-rc));
		if (rc == -ENODEV && c->p.camera_lost)
			c->p.camera_lost(c->p.camera_lost_ud);
		return;
	}
	if (++c->grabbed < n) {
		arm(c, 0);
		return;
	}
	c->grab_tries = 0;
	if (!table_still_ok(c, "capturing at"))
		return;
	if (n > 1)
		tm_frame_avg_end(c->avg, n, c->frame);
	stop_done(c);
}

static void on_worker_result(const struct worker_result *r, void *ud)
{
	struct scan_ctl *c = ud;
	char err[512];
	double job_ms = figures_busy(&c->fig, r->busy_from_us, r->busy_to_us);
	if (r->kind == WORKER_STEP) {
		if ((int)r->step.index + 1 == c->planned)
			c->fig.last_pair_ms = job_ms;
		if (r->rc < 0) {
			log_warn("scan %s: frame %u left out of the registration: %s", c->id, r->step.index, r->err);
			return;
		}
		c->poses_done++;
		const struct vis_quality *q = &r->step.q;
		int ref = c->last_reg_index;
		c->last_reg_index = (int)r->step.index;
		if (r->step.position > 0)
			log_info("scan %s: frame %u registered by %s%s (%d inliers, %.1f mm, %.1f ms)%s%s", c->id,
				 r->step.index, vis_method_name(q->method), q->flagged ? ", FLAGGED" : "", q->inliers,
				 q->residual_rms_m * 1000.0, q->ms, q->note[0] ? ": " : "", q->note);
		if (c->p.bus) {
			struct bus_pose bp = {
				.utime = r->frame_utime, .scan_id = c->id, .index = (int)r->step.index,
				.reference_index = r->step.position > 0 ? ref : -1,
				.local = r->step.local, .global = r->step.global, .method = q->method,
				.flagged = q->flagged, .tiepoints = q->tiepoints, .inliers = q->inliers,
				.residual_rms_m = q->residual_rms_m, .scale = q->scale,
				.prior_dev_deg = q->prior_dev_deg, .prior_dev_m = q->prior_dev_m,
				.compute_ms = q->ms, .note = q->note,
			};
			if (bus_publish_pose(c->p.bus, &bp) < 0)
				log_debug("scan %s: publishing pose %u failed, ignoring", c->id, r->step.index);
		}
		return;
	}
	if (r->kind == WORKER_MOSAIC_BUILT) {
		/* published now; the worker writes its files meanwhile */
		size_t bytes = 0;
		if (c->p.bus && bus_publish_mosaic(c->p.bus, c->id, r->mosaic, &bytes) < 0)
			log_warn("scan %s: publishing the mosaic (%zu bytes) failed, ignoring", c->id, bytes);
		figures_published(&c->fig, r->mres.build_ms);
		return;
	}
	if (r->kind == WORKER_MOSAIC) {
		if (r->rc < 0 && disk_error(r->rc)) {
			mosaic_free(r->mosaic);
			store_failed(c, r->err);
			return;
		}
		if (r->rc < 0) {
			snprintf(c->last_error, sizeof(c->last_error), "mosaic: %s", r->err);
			log_err("scan %s: %s", c->id, c->last_error);
		} else {
			c->processed = true;
			log_info("scan %s: mosaic %dx%d from %d of %d frames in %.1f ms: %s", c->id, r->mres.width,
				 r->mres.height, r->mres.frames_used, r->mres.frames, r->mres.build_ms, r->mres.preview);
			figures_log(&c->fig, c->id, job_ms);
		}
		mosaic_free(r->mosaic);
		set_state(c, SCAN_IDLE);
		close_scan(c, true);
		return;
	}
	/* WORKER_DONE: the frames are whole on disk whatever happens here */
	c->fig.finish_ms = job_ms;
	bool ok = r->rc == 0;
	if (!ok) {
		snprintf(c->last_error, sizeof(c->last_error), "registration: %s", r->err);
		log_err("scan %s: %s", c->id, c->last_error);
	} else {
		int rc = pipeline_write_registration(r->pl, c->sd.at, c->p.cfg->store.fsync, err, sizeof(err));
		if (rc < 0)   /* err is written only on a failure */
			humanize(c, err, sizeof(err));
		if (rc < 0 && disk_error(rc)) {
			(void)worker_end(c->worker);
			store_failed(c, err);
			return;
		}
		if (rc < 0) {
			snprintf(c->last_error, sizeof(c->last_error), "store: %s", err);
			log_err("scan %s: %s", c->id, c->last_error);
			ok = false;
		} else {
			if (r->res.loop_closed)
				log_info("scan %s: loop closed: %.3f° / %.1f mm -> %.3f° / %.1f mm", c->id,
					 r->res.loop.before_deg, r->res.loop.before_m * 1000, r->res.loop.after_deg,
					 r->res.loop.after_m * 1000);
			for (int i = 0; i < r->res.nposes; i++)
				if (r->res.pose_q[i].flagged)
					log_warn("scan %s: pose of frame %u flagged: %s", c->id, r->res.indices[i],
						 r->res.pose_q[i].note);
			if (c->p.registered)
				c->p.registered(&r->res, c->id, c->p.registered_ud);
		}
	}
	if (ok) {
		/* the worker has built the mosaic meanwhile (or is at it): it
		 * publishes and writes it now */
		if (worker_mosaic(c->worker, c->sd.fd, c->dir, c->p.cfg->store.fsync) == 0)
			return;
		snprintf(c->last_error, sizeof(c->last_error), "mosaic: cannot queue it");
		log_err("scan %s: %s", c->id, c->last_error);
	}
	(void)worker_end(c->worker);
	set_state(c, SCAN_IDLE);
	close_scan(c, true);
}

static int on_tick(sd_event_source *s, uint64_t usec, void *ud)
{
	struct scan_ctl *c = ud;
	struct tt_status st;

	if (!active(c))
		return 0;
	if (c->state == SCAN_SETTLING) {
		begin_capture(c);
		return 0;
	}
	if (c->state == SCAN_CAPTURING) {
		capture(c);
		return 0;
	}
	int rc = read_table(c, &st);
	if (rc < 0) {
		fail(c, "turntable %s: poll: %s", tt_name(c->p.tt), strerror(-rc));
		return 0;
	}
	if (st.state == TT_FAULT) {
		fail(c, "turntable %s: %s", tt_name(c->p.tt), c->tt_fault);
		return 0;
	}
	if (st.state == TT_IN_POSITION && (c->state == SCAN_MOVING || st.homed)) {
		if (c->state == SCAN_HOMING) {
			begin_move(c);
		} else {
			set_state(c, SCAN_SETTLING);
			arm(c, (uint64_t)c->p.cfg->scan.settle_ms * 1000);
		}
		return 0;
	}
	if (st.state == TT_IDLE) {
		fail(c, "turntable %s: stopped before reaching its target", tt_name(c->p.tt));
		return 0;
	}
	if (clock_mono_us() > c->deadline_us) {
		fail(c, "turntable %s: %s timed out", tt_name(c->p.tt),
		     c->state == SCAN_HOMING ? "homing" : "move");
		return 0;
	}
	arm(c, POLL_US);
	return 0;
}

struct scan_ctl *scanctl_new(sd_event *ev, const struct scan_parts *parts, scan_done_fn done, void *ud)
{
	struct scan_ctl *c = calloc(1, sizeof(*c));
	if (!c)
		goto nomem;
	c->ev = sd_event_ref(ev);
	c->sd.fd = c->sd.root_fd = -1;
	c->p = *parts;
	c->done = done;
	c->done_ud = ud;
	/* without a camera yet, the buffers are an SR4000's (all cameras are) */
	struct tm_intrinsics sr4k = { .width = TM_SR4K_WIDTH, .height = TM_SR4K_HEIGHT };
	const struct tm_intrinsics *in = parts->cam ? &cam_get_info(parts->cam)->intr : &sr4k;
	if (!parts->cam)
		snprintf(c->no_camera, sizeof(c->no_camera), "no camera yet");
	/* the camera and the turntable first: status_t's first two parts */
	c->health = parts->health ? parts->health : &c->own_health;
	report_camera(c);
	report_table(c);
	/* every buffer of a scan is allocated once, here */
	c->frame = tm_frame_new(in->width, in->height, true);
	c->acc_frame = tm_frame_new(in->width, in->height, true);
	c->avg = tm_frame_avg_new(in->width, in->height);
	if (!c->frame || !c->acc_frame || !c->avg)
		goto nomem;
	if (parts->vis)
		c->vis = *parts->vis;
	else
		vis_params_default(&c->vis);
	if (parts->register_frames &&
	    !(c->worker = worker_new(ev, WORKER_SLOTS, in->width, in->height, on_worker_result, c))) {
		int e = errno;
		scanctl_free(c);
		errno = e;
		return NULL;
	}
	int rc = sd_event_add_time_relative(ev, &c->tick, CLOCK_MONOTONIC, POLL_US, 1000, on_tick, c);
	if (rc < 0) {
		scanctl_free(c);
		errno = -rc;
		return NULL;
	}
	(void)sd_event_source_set_enabled(c->tick, SD_EVENT_OFF);
	rc = sd_event_add_defer(ev, &c->log_failed, on_log_failed, c);
	if (rc < 0) {
		scanctl_free(c);
		errno = -rc;
		return NULL;
	}
	(void)sd_event_source_set_enabled(c->log_failed, SD_EVENT_OFF);
	return c;
nomem:
	scanctl_free(c);
	errno = ENOMEM;
	return NULL;
}

void scanctl_free(struct scan_ctl *c)
{
	if (!c)
		return;
	if (c->writer)
		scan_writer_free(c->writer);
	if (c->p.bus)
		bus_set_recorder(c->p.bus, NULL, NULL);
	(void)scan_log_close(c->log, false, NULL, 0);
	worker_free(c->worker);
	store_scan_dir_close(&c->sd);
	sd_event_source_unref(c->tick);
	sd_event_source_unref(c->log_failed);
	sd_event_unref(c->ev);
	tm_frame_free(c->frame);
	tm_frame_free(c->acc_frame);
	tm_frame_avg_free(c->avg);
	free(c);
}

/* Scan ids sort by time: UTC YYYYmmdd-HHMMSS, with -2, -3... when two scans
 * start within one second (src/store/scan_claim.c claims the name). */
static int make_scan_dir(struct scan_ctl *c, char *why, size_t whylen)
{
	store_scan_dir_close(&c->sd);   /* the last scan's */
	char err[PATH_MAX + 128];
	int rc = store_scan_claim(c->p.cfg->store.root, time(NULL), &c->sd, err, sizeof(err));
	if (rc < 0) {
		snprintf(why, whylen, "store: %s", err);
		return rc;
	}
	snprintf(c->id, sizeof(c->id), "%s", c->sd.id);
	snprintf(c->dir, sizeof(c->dir), "%s", c->sd.path);
	return 0;
}

/* Undoes a start that failed before its first frame: the directory holds
 * at most an empty scan.json and frames/, nothing anyone could want, and
 * left behind it would only take a place among keep_scans. */
static void drop_scan_dir(struct scan_ctl *c)
{
	store_scan_unclaim(&c->sd);
	/* nor does status name a scan that never was */
	c->id[0] = c->dir[0] = '\0';
}

/* "no camera: WHY" into out, the cause whole: when it does not fit, each
 * absolute path in it gives way to its last part ("…/libmesasr.so"),
 * which is what names the cause; only a cause still too long is cut. */
static void say_no_camera(const struct scan_ctl *c, char *out, size_t len)
{
	if ((size_t)snprintf(out, len, "no camera: %s", c->no_camera) < len)
		return;
	char short_why[sizeof(c->no_camera)];
	size_t o = 0;
	for (const char *p = c->no_camera; *p && o + 1 < sizeof(short_why);) {
		bool starts = *p == '/' && (p == c->no_camera || p[-1] == ' ' || p[-1] == '(' || p[-1] == '\'');
		const char *end = starts ? p + strcspn(p, " :,;)'") : NULL;
		const char *last = NULL;
		for (const char *q = p; end && q < end; q++)
			if (*q == '/')
				last = q;
		if (starts && last && last > p) {
			o += (size_t)snprintf(short_why + o, sizeof(short_why) - o, "\u2026%.*s", (int)(end - last), last);
			o = o < sizeof(short_why) ? o : sizeof(short_why) - 1;
			p = end;
		} else
			short_why[o++] = *p++;
	}
	short_why[o] = '\0';
	snprintf(out, len, "no camera: %s", short_why);
}

static void report_camera(struct scan_ctl *c)
{
	const struct cam_info *ci = c->p.cam ? cam_get_info(c->p.cam) : NULL;
	char detail[sizeof(((struct health *)0)->part[0].detail)];
	/* what an operator needs; the serial is the journal's and selftest's
	 * (the bus may reach the LAN, and nobody there needs it) */
	if (ci)
		snprintf(detail, sizeof(detail), "%.31s on %.60s", ci->model, ci->device);
	else
		say_no_camera(c, detail, sizeof(detail));
	(void)health_report(c->health, "camera", ci ? BUS_HEALTH_OK : BUS_HEALTH_ABSENT, "%s", detail);
}

int scanctl_start(struct scan_ctl *c, const struct scan_request *req, char *why, size_t whylen)
{
	char err[512];
	if (c->state != SCAN_IDLE && c->state != SCAN_ERROR) {
		snprintf(why, whylen, "busy: scan %s is %s", c->id, scan_state_name(c->state));
		return -EBUSY;
	}
	if (!c->p.cam) {
		say_no_camera(c, why, whylen);
		return -ENODEV;
	}
	const struct tm_config *cfg = c->p.cfg;
	c->planned = req && req->stops > 0 ? req->stops : cfg->scan.stops;
	c->step_deg = req && req->step_deg > 0 ? req->step_deg : cfg->scan.step_deg;
	c->start_deg = cfg->scan.start_deg;
	c->projection = req ? req->projection : 0;
	/* a scan the table cannot go to all of is refused before it moves */
	const double last_deg = c->start_deg + (c->planned - 1) * c->step_deg;
	if (c->p.tt && tt_reaches(c->p.tt, c->start_deg, last_deg, err, sizeof(err)) < 0) {
		snprintf(why, whylen, "%d stops of %g° from %g° end at %.2f°: %s", c->planned, c->step_deg,
			 c->start_deg, last_deg, err);
		return -ERANGE;
	}
	c->next = 0;
	c->grab_tries = 0;
	c->poses_done = 0;
	figures_reset(&c->fig);
	c->finish_queued = false;
	c->processed = false;
	c->last_error[0] = '\0';
	int rc = make_scan_dir(c, why, whylen);
	if (rc < 0)
		return rc;
	if ((rc = retention_prune(c->p.cfg, c->id, err, sizeof(err))) < 0) {
		/* the box cannot scan until there is room: say so on status */
		snprintf(why, whylen, "store: %s", err);
		snprintf(c->last_error, sizeof(c->last_error), "scan refused: %s", why);
		log_err("%s", c->last_error);
		drop_scan_dir(c);
		scanctl_publish_status(c);
		return rc;
	}
	c->writer = scan_writer_create(c->sd.at, &cam_get_info(c->p.cam)->intr, c->planned,
				       cfg->store.fsync, err, sizeof(err));
	if (!c->writer) {
		rc = -errno;
		humanize(c, err, sizeof(err));
		char fs[PATH_MAX + 64];
		snprintf(why, whylen, "store: %s (%s)", err, retention_free_space(c->p.cfg, fs, sizeof(fs)));
		drop_scan_dir(c);
		return rc;
	}
	/* the priors' calibration goes with the scan: reprocessing it offline
	 * registers it as the box did */
	scan_writer_set_turntable(c->writer, c->p.calib);
	c->log_rc = 0;
	if (c->p.bus && !(c->log = scan_log_open(c->sd.at, cfg->store.fsync, err, sizeof(err)))) {
		rc = -errno;
		humanize(c, err, sizeof(err));
		char fs[PATH_MAX + 64];
		snprintf(why, whylen, "store: %s (%s)", err, retention_free_space(c->p.cfg, fs, sizeof(fs)));
		scan_writer_free(c->writer);
		c->writer = NULL;
		drop_scan_dir(c);
		return rc;
	}
	rc = tt_home(c->p.tt);
	if (rc < 0) {
		char tw[160];
		snprintf(why, whylen, "turntable %s: home: %s", tt_name(c->p.tt), tt_error(c->p.tt, rc, tw, sizeof(tw)));
		scan_writer_free(c->writer);
		c->writer = NULL;
		(void)scan_log_close(c->log, false, NULL, 0);
		c->log = NULL;
		drop_scan_dir(c);
		return rc;
	}
	if (c->log)
		bus_set_recorder(c->p.bus, on_publish, c);
	if (c->worker)
		(void)worker_begin(c->worker, &cam_get_info(c->p.cam)->intr, &c->vis, c->p.calib);
	log_info("scan %s: %d stops of %.2f° from %.2f° into %s", c->id, c->planned, c->step_deg,
		 c->start_deg, c->dir);
	c->deadline_us = clock_mono_us() + (int64_t)(cfg->turntable.home_timeout_s * 1e6);
	set_state(c, SCAN_HOMING);
	arm(c, POLL_US);
	return 0;
}

void scanctl_abort(struct scan_ctl *c, const char *reason)
{
	if (c->state == SCAN_IDLE || c->state == SCAN_ERROR)
		return;
	/* incomplete in every state, finishing too: the frames are whole on
	 * disk there, but the scan has no registration nor mosaic (tofmosaic
	 * process makes them from the directory) */
	(void)tt_stop(c->p.tt);
	(void)sd_event_source_set_enabled(c->tick, SD_EVENT_OFF);
	if (c->worker)
		worker_cancel(c->worker);
	drop_slot(c);
	snprintf(c->last_error, sizeof(c->last_error), "aborted: %s", reason);
	log_warn("scan %s: %s in %s", c->id, c->last_error, scan_state_name(c->state));
	set_state(c, SCAN_IDLE);
	close_scan(c, false);
}

void scanctl_set_camera(struct scan_ctl *c, struct cam *cam, const char *why_none)
{
	/* finishing needs no camera: the frames are on disk, the registration
	 * and the mosaic go on */
	if (c->p.cam && cam != c->p.cam && c->state != SCAN_FINISHING)
		scanctl_abort(c, cam ? "camera replaced" : why_none ? why_none : "camera gone");
	if (cam) {
		const struct tm_intrinsics *in = &cam_get_info(cam)->intr;
		if (in->width != c->frame->width || in->height != c->frame->height) {
			/* the buffers were sized once; a camera of another size cannot scan */
			snprintf(c->no_camera, sizeof(c->no_camera), "the camera's %dx%d frames are not %dx%d",
				 in->width, in->height, c->frame->width, c->frame->height);
			cam = NULL;
		}
	} else {
		snprintf(c->no_camera, sizeof(c->no_camera), "%s", why_none ? why_none : "camera gone");
	}
	c->p.cam = cam;
	report_camera(c);
	/* a camera back (or first found) re-arms the box: the failed scan's
	 * error stays in last_error, the state is ready for the next */
	if (cam && c->state == SCAN_ERROR)
		set_state(c, SCAN_IDLE);
	scanctl_publish_status(c);
}

enum scan_state scanctl_state(const struct scan_ctl *c)
{
	if (!c->p.cam && (c->state == SCAN_IDLE || c->state == SCAN_ERROR))
		return SCAN_NO_CAMERA;
	return c->state;
}

void scanctl_set_observer(struct scan_ctl *c, scan_state_fn fn, void *ud)
{
	c->observer = fn;
	c->observer_ud = ud;
}

void scanctl_set_changed_hook(struct scan_ctl *c, scan_changed_fn fn, void *ud)
{
	c->changed = fn;
	c->changed_ud = ud;
}

int scanctl_summary(const struct scan_ctl *c, char *buf, size_t len)
{
	enum scan_state s = scanctl_state(c);
	switch (s) {
	case SCAN_IDLE:
		/* the last scan's end stays in view until the next begins */
		if (c->last_error[0])
			return snprintf(buf, len, "idle; scan %s: %s", c->id, c->last_error);
		return snprintf(buf, len, "idle");
	case SCAN_NO_CAMERA:
		return snprintf(buf, len, "no camera: %s", c->no_camera);
	case SCAN_ERROR:
		return snprintf(buf, len, "error: scan %s: %s", c->id, c->last_error);
	case SCAN_HOMING:
		return snprintf(buf, len, "homing, scan %s", c->id);
	default:
		return snprintf(buf, len, "%s %d/%d, scan %s", scan_state_name(s), c->next, c->planned, c->id);
	}
}

bool scanctl_worker_alive(const struct scan_ctl *c, int64_t max_age_us)
{
	return !c->worker || worker_alive(c->worker, max_age_us);
}


static void publish(struct scan_ctl *c, int64_t command_seq, const char *reply);

/* A poll can take up to a bus timeout when the drive is silent, and it
 * blocks the loop meanwhile: rarely, then. */
#define IDLE_TABLE_POLL_US 5000000

void scanctl_check_idle_table(struct scan_ctl *c)
{
	if (!c || active(c) || c->state == SCAN_FINISHING || !c->p.tt)
		return;
	const int64_t now = clock_mono_us();
	if (c->idle_poll_us && now - c->idle_poll_us < IDLE_TABLE_POLL_US)
		return;
	c->idle_poll_us = now;
	struct tt_status st;
	(void)read_table(c, &st);
}

void scanctl_publish_status(struct scan_ctl *c)
{
	publish(c, -1, "");
}

void scanctl_count_refused(struct scan_ctl *c)
{
	c->commands_refused++;
}

void scanctl_publish_reply(struct scan_ctl *c, int64_t seq, const char *reply, bool refused)
{
	if (refused)
		c->commands_refused++;
	/* a refusal answers whoever sent it, live; the scan's own log is the
	 * scan's, and a flood of refusals (counted in commands_refused) would
	 * swell it tenfold */
	c->unlogged = refused;
	publish(c, seq, reply);
	c->unlogged = false;
}

static void publish(struct scan_ctl *c, int64_t command_seq, const char *reply)
{
	if (c->changed)
		c->changed(c, c->changed_ud);
	if (!c->p.bus)
		return;
	enum scan_state state = scanctl_state(c);
	struct bus_status st = {
		.state = (int)state,
		.state_name = scan_state_name(state),
		.scan_id = c->id,
		.scan_dir = c->dir,
		.frames_done = c->next,
		.frames_planned = c->planned,
		.angle_deg = c->angle_deg,
		.last_error = c->last_error,
		.command_seq = command_seq,
		.command_reply = reply,
		.commands_refused = c->commands_refused,
		.scans_completed = c->scans_completed,
		.scans_failed = c->scans_failed,
		.scans_unprocessed = c->scans_unprocessed,
		.frames_published = c->frames_published,
		.frames_dropped = c->frames_dropped,
	};
	st.nparts = health_parts(c->health, st.parts, BUS_MAX_PARTS);
	if (bus_publish_status(c->p.bus, &st) < 0)
		log_debug("status: publish failed, ignoring");
}

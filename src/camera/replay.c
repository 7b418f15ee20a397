/* replay.c - the frames of a scan directory served as if live: for field
 * bug reports (the operator's scan replayed on a desk) and for tests.
 *
 * Create reads [replay] scan_dir's scan.json and loads every frame it lists
 * once, so that a missing, damaged or wrongly sized file is refused then,
 * with its name, rather than in the middle of a scan. A grab loads the next
 * frame from disk (nothing is cached: a long scan costs no memory) and
 * returns when it is due at [replay] rate_hz after the previous one, as a
 * real camera's acquire blocks until its exposure is done; the wait is at
 * most one frame period. Frames get the time of the grab (live, as the
 * camera would stamp them), not the recorded one. After the last frame the
 * replay starts again ([replay] loop) or the camera is gone (-ENODEV).
 * The camera model is the scan's own. */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "camera/camera_private.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/common/config_rows.h"
#include "tofmosaic/store/store.h"

struct cam_replay {
	struct cam base;
	struct scan *scan;
	int next;              /* list position of the next frame */
	bool loop;
	int64_t period_us;
	int64_t due_us;        /* monotonic: when the next frame may be handed out */
	char last_err[512];    /* why the last grab failed */
};

static void replay_destroy(struct cam *c)
{
	struct cam_replay *cr = container_of(c, struct cam_replay, base);
	scan_close(cr->scan);
	free(cr);
}

static void replay_wait_until(int64_t due_us)
{
	for (;;) {
		int64_t left = due_us - clock_mono_us();
		if (left <= 0)
			return;
		struct timespec ts = { .tv_sec = (time_t)(left / 1000000), .tv_nsec = (long)(left % 1000000) * 1000 };
		(void)nanosleep(&ts, NULL);
	}
}

static int replay_grab(struct cam *c, struct tm_frame *out)
{
	struct cam_replay *cr = container_of(c, struct cam_replay, base);
	if (cr->next >= cr->scan->nframes) {
		if (!cr->loop)
			return -ENODEV;
		cr->next = 0;
	}
	replay_wait_until(cr->due_us);
	int rc = scan_load_frame(cr->scan, cr->next, out, cr->last_err, sizeof(cr->last_err));
	if (rc < 0)
		return rc;   /* the file changed since create; the next grab tries the same frame */
	int64_t now = clock_mono_us();
	cr->due_us = (cr->due_us + cr->period_us > now) ? cr->due_us + cr->period_us : now + cr->period_us;
	cr->next++;
	out->utime = clock_utime();
	out->has_angle = false;
	out->has_truth = false;
	return 0;
}

static struct cam *replay_create(const struct tm_config *cfg, struct sim_rig *rig, char *err, size_t errlen)
{
	char why[600];
	const char *dir = cfg->replay.scan_dir;
	struct tm_frame *f = NULL;
	int e = EINVAL;
	if (!dir[0]) {
		snprintf(err, errlen, "camera replay: [replay] scan_dir names no scan directory");
		errno = EINVAL;
		return NULL;
	}
	struct cam_replay *cr = calloc(1, sizeof(*cr));
	if (!cr) {
		snprintf(err, errlen, "camera replay: out of memory");
		errno = ENOMEM;
		return NULL;
	}
	cr->scan = scan_open(dir, why, sizeof(why));
	if (!cr->scan) {
		e = errno;
		snprintf(err, errlen, "camera replay: %s", why);
		goto fail;
	}
	const struct tm_intrinsics *in = &cr->scan->intr;
	if (cr->scan->nframes == 0) {
		snprintf(err, errlen, "camera replay: %s has no frames to replay", dir);
		goto fail;
	}
	if (in->width != TM_SR4K_WIDTH || in->height != TM_SR4K_HEIGHT) {
		/* the scan writer, the registration and the bus all take SR4000 frames */
		snprintf(err, errlen, "camera replay: %s holds %dx%d frames, not an SR4000's %dx%d", dir, in->width,
			 in->height, TM_SR4K_WIDTH, TM_SR4K_HEIGHT);
		goto fail;
	}
	f = tm_frame_new(in->width, in->height, true);
	if (!f) {
		e = ENOMEM;
		snprintf(err, errlen, "camera replay: out of memory");
		goto fail;
	}
	for (int i = 0; i < cr->scan->nframes; i++) {
		int rc = scan_load_frame(cr->scan, i, f, why, sizeof(why));
		if (rc < 0) {
			e = -rc;
			snprintf(err, errlen, "camera replay: frame %d of %s: %s", cr->scan->frames[i].index, dir, why);
			goto fail;
		}
	}
	tm_frame_free(f);

	cr->loop = cfg->replay.loop;
	cr->period_us = (int64_t)(1e6 / cfg->replay.rate_hz);
	cr->due_us = clock_mono_us();
	struct cam_info *info = &cr->base.info;
	info->intr = *in;
	info->frame_period_s = 1.0 / cfg->replay.rate_hz;
	snprintf(info->model, sizeof(info->model), "SR4000 (replay)");
	snprintf(info->serial, sizeof(info->serial), "REPLAY");
	snprintf(info->device, sizeof(info->device), "replay:%.110s", dir);
	snprintf(info->note, sizeof(info->note), "%d frames at %g Hz%s, the scan's lens model", cr->scan->nframes,
		 cfg->replay.rate_hz, cr->loop ? ", looping" : "");
	(void)rig;
	return &cr->base;

fail:
	tm_frame_free(f);
	replay_destroy(&cr->base);
	errno = e;
	return NULL;
}

static const char *replay_fix(const struct tm_config *cfg, int err)
{
	switch (err) {
	case EACCES:
	case EPERM:
	case ENOENT:
	case ENOTDIR:
		return "[replay] scan_dir must name a scan directory this user can read (tofmosaic info checks one)";
	default:
		return NULL;
	}
}

static const struct cfg_key replay_keys[] = {
	/* [replay]: frames of a recorded scan served as if live (src/camera/replay.c) */
	K_STR(replay, scan_dir, "", RESTART, "Scan directory whose frames the replay camera serves", NULL),
	K_DBL(replay, rate_hz, "10", 0.1, 100, RESTART, "Frames per second the replay camera delivers [1/s]"),
	K_BOOL(replay, loop, "true", RESTART,
	       "Start again after the last frame (false: the camera is gone after it)"),
	{ 0 }
};

const struct cam_ops cam_replay_ops = {
	.keys = replay_keys,
	.name = "replay",
	.caps = CAM_CAP_RECORDED,
	.fix = replay_fix,
	.create = replay_create,
	.grab = replay_grab,
	.destroy = replay_destroy,
};

/* scan_rig.c - the scan controller with the simulated rig (scan_rig.h). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <cmocka.h>

#include "scan_rig.h"
#include "tofmosaic/camera/camera.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/common/sim_rig.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/turntable/turntable.h"

static void on_done(struct scan_ctl *ctl, bool complete, bool processed, const char *dir, void *ud)
{
	struct scan_rig *r = ud;
	(void)ctl;
	(void)processed;
	r->done++;
	r->complete += complete;
	snprintf(r->dir, sizeof(r->dir), "%s", dir);
}

void scan_rig_init(struct scan_rig *r, const char *root)
{
	memset(r, 0, sizeof(*r));
	cfg_defaults(&r->cfg);
	snprintf(r->cfg.store.root, sizeof(r->cfg.store.root), "%.200s", root);
	r->cfg.store.fsync = false;
	assert_int_equal(sd_event_new(&r->ev), 0);
	r->sim = sim_rig_new();
	assert_non_null(r->sim);
}

void scan_rig_up(struct scan_rig *r, bool make_camera, const struct scan_parts *parts)
{
	char err[512];
	r->tt = tt_create(&r->cfg, r->sim, err, sizeof(err));
	if (!r->tt)
		fail_msg("turntable: %s", err);
	if (make_camera && !(r->cam = cam_create(&r->cfg, r->sim, err, sizeof(err))))
		fail_msg("camera: %s", err);
	struct scan_parts p = { .cam = r->cam, .register_frames = true };
	if (parts)
		p = *parts;
	if (!p.cfg)
		p.cfg = &r->cfg;
	if (!p.tt)
		p.tt = r->tt;
	r->scan = scanctl_new(r->ev, &p, on_done, r);
	assert_non_null(r->scan);
}

void scan_rig_down(struct scan_rig *r)
{
	scanctl_free(r->scan);
	cam_destroy(r->cam);
	tt_destroy(r->tt);
	sim_rig_free(r->sim);
	sd_event_unref(r->ev);
	memset(r, 0, sizeof(*r));
}

void scan_rig_run_until(struct scan_rig *r, bool (*cond)(struct scan_rig *r, int arg), int arg, int timeout_ms)
{
	int64_t end = clock_mono_us() + timeout_ms * 1000LL;
	while (!cond(r, arg) && clock_mono_us() < end)
		assert_true(sd_event_run(r->ev, 10000) >= 0);
	if (!cond(r, arg))
		fail_msg("state %s: the condition was not met in %d ms", scan_state_name(scanctl_state(r->scan)),
			 timeout_ms);
}

void scan_rig_run_for(struct scan_rig *r, int ms)
{
	int64_t end = clock_mono_us() + ms * 1000LL;
	while (clock_mono_us() < end)
		assert_true(sd_event_run(r->ev, 10000) >= 0);
}

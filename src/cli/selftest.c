/* selftest.c - tofmosaic selftest: is every configured part of this box
 * working, and if not, what to do about it.
 *
 * Reads the daemon's config (the same file and --set overrides) and checks
 * each part the way a scan will use it: the camera opens and acquires a
 * frame, the turntable answers, homes and makes a small move, the button
 * reads and the LED toggles. Each check prints one PASS/FAIL line with what
 * it saw, and every FAIL a line saying how to fix it. The daemon must not be
 * running: it holds the devices.
 *
 * Exit: 0 every part passed, 1 a part failed, 2 usage or a bad config. */
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "cli/commands.h"
#include "tofmosaic/store/calib.h"
#include "tofmosaic/camera/camera.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/common/frame.h"
#include "tofmosaic/common/log.h"
#include "tofmosaic/panel/panel.h"
#include "tofmosaic/store/rig_state.h"
#include "tofmosaic/common/sim_rig.h"
#include "tofmosaic/turntable/turntable.h"
#include "tofmosaic/vision/vision.h"

#define GRAB_TRIES 3
#define TEST_MOVE_DEG 1.0

struct report {
	int passed, failed;
};

static void pass(struct report *r, const char *part, const char *fmt, ...)
	__attribute__((format(printf, 3, 4)));
static void pass(struct report *r, const char *part, const char *fmt, ...)
{
	va_list ap;
	printf("PASS  %-10s ", part);
	va_start(ap, fmt);
	vprintf(fmt, ap);
	va_end(ap);
	putchar('\n');
	r->passed++;
}

/* what and fix are sentences; fix may be NULL when there is nothing to add */
static void fail(struct report *r, const char *part, const char *what, const char *fix)
{
	printf("FAIL  %-10s %s\n", part, what);
	if (fix && *fix)
		printf("      %-10s fix: %s\n", "", fix);
	r->failed++;
}

/* The fix for an error, from its errno and the part. Backends put the
 * specifics (device, library, register) in their message and their own fix
 * lines in their ops (cam_fix, tt_fix); this adds what a person does about
 * that kind of failure otherwise. */
static const char *fix_for(const char *part, int err, const struct tm_config *cfg)
{
	const char *own = strcmp(part, "camera") == 0      ? cam_fix(cfg, err)
			  : strcmp(part, "turntable") == 0 ? tt_fix(cfg, err, NULL)
							   : NULL;
	if (own)
		return own;
	switch (err) {
	case EACCES:
	case EPERM:
		return "no permission on the GPIO chip: add the user to group gpio (or the group owning "
		       "/dev/gpiochip*) and install the udev rule";
	case ENOENT:
	case ENODEV:
	case ENXIO:
		return "no such device: check the device, chip and line names in the config "
		       "(gpiodetect / gpioinfo list the chips and lines; ls /dev/serial/by-id for ports)";
	case ENOTSUP:
		return "this build lacks that backend: choose another in the config";
	case ETIMEDOUT:
	case EAGAIN:
		return "no answer in time: check the wiring and power";
	case EBUSY:
		return "the device is in use: stop tofmosaicd (systemctl stop tofmosaicd) and retry";
	case EINVAL:
		return "the config does not suit this device: check the values the message names";
	case EIO:
	case EPROTO:
		return "the device answered wrongly: check for a second master on the bus, cabling and "
		       "termination, and the device's own alarm or log";
	default:
		return "see the message above; tofmosaicd logs the same part's errors (journalctl -u tofmosaicd)";
	}
}

static void check_camera(struct report *r, const struct tm_config *cfg, struct sim_rig *rig)
{
	char err[512], what[640];
	struct cam *c = cam_create(cfg, rig, err, sizeof(err));
	if (!c) {
		int e = errno;
		fail(r, "camera", err, fix_for("camera", e, cfg));
		return;
	}
	const struct cam_info *ci = cam_get_info(c);
	struct tm_frame *f = tm_frame_new(ci->intr.width, ci->intr.height, true);
	if (!f) {
		fail(r, "camera", "out of memory", NULL);
		cam_destroy(c);
		return;
	}
	int rc = -EAGAIN;
	for (int i = 0; i < GRAB_TRIES && rc == -EAGAIN; i++)
		rc = cam_grab(c, f);
	if (rc < 0) {
		snprintf(what, sizeof(what), "%s %s (%s) opened, but no frame: %s", ci->model, ci->serial,
			 ci->device, strerror(-rc));
		fail(r, "camera", what, fix_for("camera", -rc, cfg));
	} else {
		size_t n = (size_t)f->width * f->height, valid = 0;
		for (size_t i = 0; i < n; i++)
			valid += f->depth[i] != 0;
		/* what the registration can use of it: valid, confident, not
		 * saturated, off depth edges (a covered lens reads noise) */
		struct vis_params vp;
		vis_params_default(&vp);
		char verr[256];
		struct vis_view *v = vis_view_new(&ci->intr, f, &vp, verr, sizeof(verr));
		int usable = v ? vis_view_points(v) : 0;
		vis_view_free(v);
		if (usable == 0) {
			/* a frame with nothing in it cannot be registered nor mosaicked */
			snprintf(what, sizeof(what),
				 "%s %s serial %s on %s: a %dx%d frame with no usable depth (%.1f %% of pixels with "
				 "a reading, none of them confident)",
				 ci->backend, ci->model, ci->serial[0] ? ci->serial : "?", ci->device, f->width,
				 f->height, 100.0 * (double)valid / (double)n);
			fail(r, "camera", what,
			     "take the cap off the lens and point the camera at a scene 0.3-5 m away; check "
			     "[camera] integration_time and modulation_mhz");
		} else {
			pass(r, "camera", "%s %s serial %s on %s: %dx%d frame, %.1f %% valid depth, %.1f %% usable",
			     ci->backend, ci->model, ci->serial[0] ? ci->serial : "?", ci->device, f->width, f->height,
			     100.0 * (double)valid / (double)n, 100.0 * (double)usable / (double)n);
		}
	}
	tm_frame_free(f);
	cam_destroy(c);
}

/* Polls until the table leaves `busy`; 0, or -ETIMEDOUT, or the fault. */
static int wait_done(struct tt *t, enum tt_state busy, double timeout_s, struct tt_status *st, char *why,
		     size_t whylen)
{
	int64_t end = clock_mono_us() + (int64_t)(timeout_s * 1e6);
	for (;;) {
		int rc = tt_poll(t, st);
		if (rc < 0) {
			snprintf(why, whylen, "the drive stopped answering: %s", strerror(-rc));
			return rc;
		}
		if (st->state == TT_FAULT) {
			snprintf(why, whylen, "%s", st->fault[0] ? st->fault : "fault");
			return -EIO;
		}
		if (st->state != busy && st->state != TT_IDLE)
			return 0;
		if (clock_mono_us() > end) {
			snprintf(why, whylen, "still %s after %.0f s", tt_state_name(st->state), timeout_s);
			return -ETIMEDOUT;
		}
		usleep(10000);
	}
}

/* The fix for a table that failed with this fault text (its own words:
 * a drive's alarm, an exception, no answer), else the errno's. */
static const char *fix_for_table(const char *fault, int e, const struct tm_config *cfg)
{
	const char *own = tt_fix(cfg, e, fault);
	if (own)
		return own;
	if (strstr(fault, "no answer"))
		return fix_for("turntable", ETIMEDOUT, cfg);
	return fix_for("turntable", e, cfg);
}

static void check_turntable(struct report *r, const struct tm_config *cfg, struct sim_rig *rig, bool move)
{
	char err[512], what[700];
	struct tt *t = tt_create(cfg, rig, err, sizeof(err));
	if (!t) {
		int e = errno;
		fail(r, "turntable", err, fix_for("turntable", e, cfg));
		return;
	}
	struct tt_status st;
	int rc = tt_poll(t, &st);
	if (rc < 0) {
		snprintf(what, sizeof(what), "%s: does not answer: %s", tt_name(t), strerror(-rc));
		fail(r, "turntable", what, fix_for("turntable", -rc, cfg));
		tt_destroy(t);
		return;
	}
	/* a drive that does not answer, or (without motion, which would reset
	 * it) one in alarm, fails here with its own words */
	if (st.state == TT_FAULT && (!move || strstr(st.fault, "no answer"))) {
		snprintf(what, sizeof(what), "%s: %s", tt_name(t), st.fault[0] ? st.fault : "fault");
		fail(r, "turntable", what, fix_for_table(st.fault, EIO, cfg));
		tt_destroy(t);
		return;
	}
	if (!move) {
		pass(r, "turntable", "%s answers: %s at %.2f deg (not moved: --no-motion)", tt_name(t),
		     tt_state_name(st.state), st.position_deg);
		tt_destroy(t);
		return;
	}
	char why[256] = "";
	int64_t t0 = clock_mono_us();
	if ((rc = tt_home(t)) < 0)
		tt_error(t, rc, why, sizeof(why));
	else
		rc = wait_done(t, TT_HOMING, cfg->turntable.home_timeout_s, &st, why, sizeof(why));
	if (rc < 0) {
		if (why[0] == '\0')
			snprintf(why, sizeof(why), "%s", strerror(-rc));
		snprintf(what, sizeof(what), "%s: homing failed: %s", tt_name(t), why);
		fail(r, "turntable", what, fix_for_table(why, -rc, cfg));
		(void)tt_stop(t);
		tt_destroy(t);
		return;
	}
	double home_s = (double)(clock_mono_us() - t0) / 1e6, home_deg = st.position_deg;
	why[0] = '\0';
	t0 = clock_mono_us();
	if ((rc = tt_move_to(t, home_deg + TEST_MOVE_DEG)) < 0)
		tt_error(t, rc, why, sizeof(why));
	else
		rc = wait_done(t, TT_MOVING, cfg->turntable.move_timeout_s, &st, why, sizeof(why));
	if (rc < 0) {
		if (why[0] == '\0')
			snprintf(why, sizeof(why), "%s", strerror(-rc));
		snprintf(what, sizeof(what), "%s: homed in %.1f s, but a %.0f deg move failed: %s", tt_name(t),
			 home_s, TEST_MOVE_DEG, why);
		fail(r, "turntable", what, fix_for_table(why, -rc, cfg));
		(void)tt_stop(t);
		tt_destroy(t);
		return;
	}
	double move_s = (double)(clock_mono_us() - t0) / 1e6, moved = st.position_deg - home_deg;
	(void)tt_move_to(t, home_deg);
	(void)wait_done(t, TT_MOVING, cfg->turntable.move_timeout_s, &st, why, sizeof(why));
	if (fabs(moved - TEST_MOVE_DEG) > 0.5) {
		snprintf(what, sizeof(what), "%s: commanded %.1f deg, the drive reports %.2f deg", tt_name(t),
			 TEST_MOVE_DEG, moved);
		fail(r, "turntable", what,
		     "check steps per revolution, microstepping and gear ratio in the config");
	} else {
		pass(r, "turntable", "%s homed in %.1f s; a %.0f deg move took %.2f s and reads %.3f deg",
		     tt_name(t), home_s, TEST_MOVE_DEG, move_s, moved);
	}
	tt_destroy(t);
}

static void check_panel(struct report *r, const struct tm_config *cfg)
{
	char err[512], what[640];
	if (!cfg->panel.chip[0]) {
		printf("SKIP  %-10s no panel configured ([panel] chip is empty)\n", "panel");
		return;
	}
	struct panel *p = panel_new(cfg, NULL, NULL, clock_mono_us(), err, sizeof(err));
	if (!p) {
		int e = errno;
		fail(r, "panel", err, fix_for("panel", e, cfg));
		return;
	}
	int rc = panel_check(p, what, sizeof(what));
	if (rc < 0)
		fail(r, "panel", what, fix_for("panel", -rc, cfg));
	else
		pass(r, "panel", "%s", what);
	panel_free(p);
}

/* The rig calibration the priors would use, and how old and well founded
 * the box's learned one is. A named calibration that does not load is a
 * failure (the daemon refuses to start); a damaged learned one is not (the
 * daemon sets it aside and starts anew), but it is said. */
static void check_rig(struct report *r, const struct tm_config *cfg)
{
	char err[600], line[300];
	if (cfg->turntable.calibration[0]) {
		struct vis_turntable t;
		if (calib_load(cfg->turntable.calibration, &t, err, sizeof(err)) < 0) {
			fail(r, "rig", err, "run 'tofmosaic calibrate' on a processed full turn, or empty [turntable] calibration");
			return;
		}
		pass(r, "rig", "calibration %s: axis tilt %.3f°, lever arm %.1f mm%s", cfg->turntable.calibration,
		     calib_tilt_deg(&t), calib_lever_m(&t) * 1e3, t.sd_axis_deg > 0 ? "" : " (no uncertainty recorded)");
		return;
	}
	if (!cfg->turntable.learn) {
		pass(r, "rig", "no calibration, none learned ([turntable] learn = false): each scan estimates its own axis");
		return;
	}
	char path[CFG_STR_MAX + 16];
	snprintf(path, sizeof(path), "%s/%s", cfg->store.root, RIG_STATE_FILE);
	struct rig_state s;
	int rc = rig_state_load(path, &s, err, sizeof(err));
	if (rc < 0) {
		snprintf(line, sizeof(line), "%.280s", err);
		fail(r, "rig", line, "nothing to do by hand: the daemon sets it aside (.rig.json.damaged) and the next good scan starts anew");
		return;
	}
	rig_state_describe(&s, clock_utime(), line, sizeof(line));
	pass(r, "rig", "%s: %s", path, rc == 1 ? "none learned yet: the first good scan starts one" : line);
}

static void selftest_usage(FILE *out)
{
	fprintf(out, "usage: tofmosaic selftest [--config FILE] [--set S.KEY=VALUE]... [--no-motion]\n"
		     "                          [--only camera|turntable|panel|rig]\n"
		     "  Checks every configured part of the box: the camera opens and acquires, the\n"
		     "  turntable answers, homes and moves 1 deg (not with --no-motion), the button reads\n"
		     "  and the LED toggles, the rig calibration in use loads. Prints PASS/FAIL per part\n"
		     "  and how to fix each failure.\n"
		     "  Stop tofmosaicd first: it holds the devices. Exit: 0 all passed, 1 a failure.\n");
}

int cmd_selftest(int argc, char **argv)
{
	const char *config = NULL, *only = NULL;
	const char *sets[32];
	int nsets = 0;
	bool move = true;
	for (int i = 1; i < argc; i++) {
		const char *a = argv[i];
		const char **val = strcmp(a, "--config") == 0 || strcmp(a, "-c") == 0 ? &config
				   : strcmp(a, "--only") == 0				       ? &only
											       : NULL;
		if (val || strcmp(a, "--set") == 0 || strcmp(a, "-s") == 0) {
			if (i + 1 >= argc) {
				fprintf(stderr, "tofmosaic selftest: %s needs a value\n", a);
				return 2;
			}
			if (val) {
				*val = argv[++i];
			} else if (nsets == (int)(sizeof(sets) / sizeof(sets[0]))) {
				fprintf(stderr, "tofmosaic selftest: too many --set\n");
				return 2;
			} else {
				sets[nsets++] = argv[++i];
			}
		} else if (strcmp(a, "--no-motion") == 0) {
			move = false;
		} else if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
			selftest_usage(stdout);
			return 0;
		} else {
			fprintf(stderr, "tofmosaic selftest: unexpected argument '%s'\n", a);
			selftest_usage(stderr);
			return 2;
		}
	}
	if (only && strcmp(only, "camera") && strcmp(only, "turntable") && strcmp(only, "panel") && strcmp(only, "rig")) {
		fprintf(stderr, "tofmosaic selftest: --only camera, turntable, panel or rig, not '%s'\n", only);
		return 2;
	}

	struct tm_config cfg;
	char err[512];
	int nerr = 0;
	cfg_defaults(&cfg);
	if (!config && access(TM_DEFAULT_CONFIG, R_OK) == 0)
		config = TM_DEFAULT_CONFIG;
	if (config && cfg_load(&cfg, config, err, sizeof(err), &nerr) < 0) {
		fprintf(stderr, "tofmosaic selftest: %s\n", err);
		if (nerr > 1)
			fprintf(stderr, "tofmosaic selftest: %d errors in %s; the first is shown\n", nerr, config);
		return 2;
	}
	for (int i = 0; i < nsets; i++) {
		if (cfg_set_assignment(&cfg, sets[i], err, sizeof(err)) < 0) {
			fprintf(stderr, "tofmosaic selftest: --set %s\n", err);
			return 2;
		}
	}
	/* the backends log their own details; a person reads the report */
	(void)log_set_level_name("error");
	printf("tofmosaic selftest: config %s; camera %s, turntable %s\n", config ? config : "(defaults)",
	       cam_backend_name(&cfg), tt_backend_name(&cfg));

	struct report r = { 0 };
	struct sim_rig *rig = NULL;
	if (((cam_caps(&cfg) & CAM_CAP_USES_RIG) || (tt_caps(&cfg) & TT_CAP_USES_RIG)) && !(rig = sim_rig_new())) {
		fprintf(stderr, "tofmosaic selftest: %s\n", strerror(errno));
		return 1;
	}
	if (!only || strcmp(only, "camera") == 0)
		check_camera(&r, &cfg, rig);
	if (!only || strcmp(only, "turntable") == 0)
		check_turntable(&r, &cfg, rig, move);
	if (!only || strcmp(only, "panel") == 0)
		check_panel(&r, &cfg);
	if (!only || strcmp(only, "rig") == 0)
		check_rig(&r, &cfg);
	sim_rig_free(rig);
	printf("%d passed, %d failed\n", r.passed, r.failed);
	return r.failed ? 1 : 0;
}

/* main.c - tofmosaicd: parts up in dependency order, one sd-event loop,
 * parts down in reverse.
 *
 * Threads: the main thread owns the control state, LCM, the turntable and
 * the camera; every event source (signals, the scan timer, the status
 * timer, LCM's fd, the worker's eventfd) is a file descriptor in its loop.
 * The registration worker (worker.c, which writes its threading down) is
 * the only other thread; the scan controller starts it. */
#include <errno.h>
#include <getopt.h>
#include <limits.h>
#include <malloc.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <systemd/sd-event.h>

#include "daemon/commands.h"
#include "daemon/health.h"
#include "daemon/notify.h"
#include "daemon/panel_glue.h"
#include "daemon/presence.h"
#include "daemon/scan.h"
#include "tofmosaic/bus/bus.h"
#include "tofmosaic/store/calib.h"
#include "tofmosaic/camera/camera.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/common/log.h"
#include "tofmosaic/store/rig_state.h"
#include "tofmosaic/store/store.h"
#include "tofmosaic/common/sim_rig.h"
#include "tofmosaic/turntable/turntable.h"

struct daemon {
	struct tm_config cfg;
	const char *config_path;
	bool scan_once;
	int exit_code;
	sd_event *ev;
	struct health health;   /* every part's, as status_t carries it */
	struct sim_rig *rig;
	struct presence *camera;      /* opens the camera, and again when it returns */
	struct tt *tt;
	struct bus *bus;
	struct scan_ctl *scan;
	struct daemon_panel *panel;   /* [panel]: button and LED, NULL without */
	struct daemon_commands *commands; /* PREFIX_COMMAND */
	struct notify *notify;        /* READY=1, STATUS=, WATCHDOG=1 to systemd */
	struct vis_turntable calib;   /* what the priors use: [turntable] calibration, else the learned one */
	struct vis_turntable given;   /* [turntable] calibration, valid false when none */
	struct rig_state learned;     /* [turntable] learn: the box's own, STORE_ROOT/.rig.json */
	sd_event_source *status_timer, *bus_io;
};

static int load_calibration(struct daemon *d);
static void rig_part(struct daemon *d);

/* [daemon] log_level, as the logger counts it. */
static void set_log_level(const struct tm_config *cfg)
{
	static const enum log_level levels[] = { [CFG_LOG_ERROR] = LOG_LVL_ERR, [CFG_LOG_WARNING] = LOG_LVL_WARNING,
						 [CFG_LOG_INFO] = LOG_LVL_INFO, [CFG_LOG_DEBUG] = LOG_LVL_DEBUG };
	const int i = cfg->daemon.log_level;
	log_set_level(i >= 0 && (size_t)i < sizeof(levels) / sizeof(levels[0]) ? levels[i] : LOG_LVL_INFO);
}

static void usage(FILE *out)
{
	fprintf(out,
		"Usage: tofmosaicd [OPTION]...\n"
		"Panoramic 3D scans from an SR4000 time-of-flight camera on a turntable.\n\n"
		"  -c, --config FILE      read FILE (default " TM_DEFAULT_CONFIG " if it exists)\n"
		"  -s, --set S.KEY=VALUE  override one key after the file, e.g. --set lcm.url=memq://\n"
		"      --print-config     print the effective configuration and exit\n"
		"      --print-default-config  print every key at its default, documented\n"
		"                         (what conf/tofmosaic.conf holds) and exit\n"
		"      --scan-once        run one scan, print its directory on stdout, exit\n"
		"                         (0 if the scan is complete and processed, 1 if frames\n"
		"                         are missing, 5 if every frame was taken but the\n"
		"                         registration or the mosaic failed)\n"
		"SIGUSR1 starts a scan as configured; SIGHUP reloads the config.\n"
		"  -h, --help             this text\n"
		"  -V, --version          the version\n");
}

static int apply_set(struct tm_config *cfg, const char *arg)
{
	char err[512];
	if (cfg_set_assignment(cfg, arg, err, sizeof(err)) < 0) {
		fprintf(stderr, "tofmosaicd: --set %s\n", err);
		return -EINVAL;
	}
	return 0;
}

static void on_scan_done(struct scan_ctl *ctl, bool complete, bool processed, const char *dir, void *ud)
{
	struct daemon *d = ud;
	dpanel_scan_done(d->panel, complete && processed);
	if (complete && processed)
		log_info("scan complete: %s", dir);
	else if (complete)
		log_warn("scan complete, not processed (tofmosaic process %s makes the rest): %s", dir, dir);
	else
		log_warn("scan incomplete: %s", dir);
	if (d->scan_once) {
		printf("%s\n", dir);
		fflush(stdout);
		d->exit_code = complete && processed ? 0 : complete ? 5 : 1;
		(void)sd_event_exit(d->ev, d->exit_code);
	}
}

static int on_status_timer(sd_event_source *s, uint64_t usec, void *ud)
{
	struct daemon *d = ud;
	scanctl_check_idle_table(d->scan);
	scanctl_publish_status(d->scan);
	dcmd_tick(d->commands);
	(void)sd_event_source_set_time_relative(s, (uint64_t)(d->cfg.lcm.status_period_s * 1e6));
	return 0;
}

static int on_bus(sd_event_source *s, int fd, uint32_t revents, void *ud)
{
	struct daemon *d = ud;
	if (bus_dispatch(d->bus) < 0)
		log_warn("lcm: receive failed, ignoring");
	return 0;
}

static int on_stop_signal(sd_event_source *s, const struct signalfd_siginfo *si, void *ud)
{
	struct daemon *d = ud;
	log_info("%s: stopping", strsignal((int)si->ssi_signo));
	notify_stopping(d->notify);
	scanctl_abort(d->scan, strsignal((int)si->ssi_signo));
	if (d->exit_code == 0 && d->scan_once)
		d->exit_code = 1;
	(void)sd_event_exit(d->ev, d->exit_code);
	return 0;
}

/* An operator's (or a test's) start: the scan as configured. */
static int on_usr1(sd_event_source *s, const struct signalfd_siginfo *si, void *ud)
{
	struct daemon *d = ud;
	char why[512];
	if (scanctl_start(d->scan, NULL, why, sizeof(why)) < 0)
		log_warn("SIGUSR1: scan not started: %s", why);
	return 0;
}

static void warn_restart(const char *section, const char *name, void *ud)
{
	log_warn("config: [%s] %s changes only on restart, ignoring", section, name);
}

/* The config as a part of the status: which file runs, and whether the last
 * reload was taken. */
static void config_part_ok(struct daemon *d, const char *how)
{
	char detail[300];
	snprintf(detail, sizeof(detail), "%s %s", how, d->config_path ? d->config_path : "(defaults)");
	(void)health_report(&d->health, "config", BUS_HEALTH_OK, "%s", detail);
}

static int on_hup(sd_event_source *s, const struct signalfd_siginfo *si, void *ud)
{
	struct daemon *d = ud;
	struct tm_config next;
	char err[512];
	int nerr = 0;
	notify_reloading(d->notify);
	cfg_defaults(&next);
	if (d->config_path && cfg_load(&next, d->config_path, err, sizeof(err), &nerr) < 0) {
		log_err("config: reload refused, keeping the running one: %s%s", err,
			nerr > 1 ? " (and more errors)" : "");
		/* on the status too: the operator who sent the reload may be
		 * watching the bus, not the journal */
		char detail[256];
		snprintf(detail, sizeof(detail), "reload refused, running the previous config: %.200s", err);
		(void)health_report(&d->health, "config", BUS_HEALTH_DEGRADED, "%s", detail);
	} else {
		struct vis_turntable old = d->calib, old_given = d->given;
		cfg_apply_reload(&d->cfg, &next, warn_restart, NULL);
		set_log_level(&d->cfg);
		if (load_calibration(d) < 0) {
			d->calib = old;
			d->given = old_given;
			log_warn("config: keeping the previous turntable calibration");
		}
		rig_part(d);
		log_info("config: reloaded %s", d->config_path ? d->config_path : "(defaults)");
		config_part_ok(d, "reloaded");
	}
	scanctl_publish_status(d->scan);
	notify_reloaded(d->notify);
	return 0;
}

/* The turntable calibration the registration priors use, if the config
 * names one. A named file that cannot be read is an error: the operator
 * asked for it. */
static int load_calibration(struct daemon *d)
{
	char err[512];
	struct vis_turntable c = { .valid = false };
	if (d->cfg.turntable.calibration[0] &&
	    calib_load(d->cfg.turntable.calibration, &c, err, sizeof(err)) < 0) {
		log_err("turntable calibration: %s", err);
		return -EINVAL;
	}
	if (c.valid)
		log_info("turntable calibration %s: axis tilt %.3f°, lever arm %.1f mm", d->cfg.turntable.calibration,
			 calib_tilt_deg(&c), calib_lever_m(&c) * 1000.0);
	d->given = c;
	d->calib = c.valid ? c : d->learned.calib;
	return 0;
}

static void rig_path(const struct daemon *d, char *out, size_t len)
{
	snprintf(out, len, "%s/%s", d->cfg.store.root, RIG_STATE_FILE);
}

/* The rig calibration as a part of the status: which one the priors use,
 * and how old and well founded the learned one is. */
static void rig_part(struct daemon *d)
{
	char detail[256], learned[200];
	rig_state_describe(&d->learned, clock_utime(), learned, sizeof(learned));
	if (d->given.valid)
		snprintf(detail, sizeof(detail), "calibration %s in use; learned: %s", d->cfg.turntable.calibration,
			 learned);
	else if (!d->cfg.turntable.learn)
		snprintf(detail, sizeof(detail), "no calibration, none learned ([turntable] learn = false)");
	else
		snprintf(detail, sizeof(detail), "learned: %s", learned);
	bool changed = d->learned.nhistory && !strcmp(d->learned.history[d->learned.nhistory - 1].verdict, "changed");
	(void)health_report(&d->health, "rig", d->calib.valid && !changed ? BUS_HEALTH_OK : BUS_HEALTH_DEGRADED,
			    "%s", detail);
}

/* The learned calibration, if [turntable] learn. A damaged file is set
 * aside (STORE_ROOT/.rig.json.damaged), not trusted and not lost. */
static void load_learned(struct daemon *d)
{
	memset(&d->learned, 0, sizeof(d->learned));
	if (!d->cfg.turntable.learn)
		return;
	char path[PATH_MAX], err[600];
	rig_path(d, path, sizeof(path));
	int rc = rig_state_load(path, &d->learned, err, sizeof(err));
	if (rc < 0) {
		char aside[PATH_MAX + 16];
		snprintf(aside, sizeof(aside), "%s.damaged", path);
		log_warn("rig calibration: %s; set aside as %s, starting anew", err,
			 rename(path, aside) == 0 ? aside : "(could not move it)");
		memset(&d->learned, 0, sizeof(d->learned));
	} else if (rc == 0 && d->learned.calib.valid) {
		log_info("rig calibration %s: from %d scan%s, axis tilt %.3f° known to %.3f°, lever arm %.1f mm", path,
			 d->learned.calib.scans, d->learned.calib.scans == 1 ? "" : "s",
			 calib_tilt_deg(&d->learned.calib), d->learned.calib.sd_axis_deg,
			 calib_lever_m(&d->learned.calib) * 1e3);
	}
}

static void on_registered(const struct scanreg_result *res, const char *scan_id, void *ud)
{
	struct daemon *d = ud;
	if (!d->cfg.turntable.learn)
		return;
	char note[300], path[PATH_MAX], err[600];
	struct rig_state next = d->learned;
	int v = rig_state_learn(&next, res, scan_id, clock_utime(), note, sizeof(note));
	rig_path(d, path, sizeof(path));
	if (rig_state_save(path, &next, d->cfg.store.fsync, err, sizeof(err)) < 0) {
		log_warn("rig calibration: %s, ignoring: the next scan uses the previous one", err);
		return;
	}
	d->learned = next;
	if (v == VIS_RIG_CHANGED)
		log_warn("scan %s: %s", scan_id, note);
	else
		log_info("scan %s: %s", scan_id, note);
	if (!d->given.valid)
		d->calib = d->learned.calib;
	rig_part(d);
}

static void on_recovered(const char *name, bool complete, int removed, void *ud)
{
	int *incomplete = ud;
	if (removed == -EBUSY)
		log_info("store: scan %s is being written by another process: left alone", name);
	else if (removed < 0)
		log_warn("store: scan %s: its temporary files cannot be removed: %s", name, strerror(-removed));
	else if (removed > 0)
		log_warn("store: scan %s was cut off (the daemon or the box stopped while writing it): %d temporary "
			 "file%s removed; scan.json says %s", name, removed, removed == 1 ? "" : "s",
			 complete ? "complete" : "incomplete");
	if (!complete)
		(*incomplete)++;
}

/* A daemon killed or a box losing power mid-scan leaves temporary files
 * (never a scan.json that claims more than is there): cleaned at start, so
 * that nothing half-written lingers for the operator or a copy. */
static void recover_store(struct daemon *d)
{
	int incomplete = 0;
	int rc = store_recover(d->cfg.store.root, on_recovered, &incomplete);
	if (rc < 0)
		log_warn("store: %s: %s, not checked for cut-off scans", d->cfg.store.root, strerror(-rc));
	else if (incomplete)
		log_info("store: %d incomplete scan%s under %s (their frames can still be registered with "
			 "tofmosaic process)", incomplete, incomplete == 1 ? "" : "s", d->cfg.store.root);
}

static int setup(struct daemon *d)
{
	char err[512];
	int rc;
	bool any_sim = (cam_caps(&d->cfg) & CAM_CAP_USES_RIG) || (tt_caps(&d->cfg) & TT_CAP_USES_RIG);

	sigset_t mask;
	sigemptyset(&mask);
	sigaddset(&mask, SIGTERM);
	sigaddset(&mask, SIGINT);
	sigaddset(&mask, SIGHUP);
	sigaddset(&mask, SIGUSR1);
	sigprocmask(SIG_BLOCK, &mask, NULL);
	if ((rc = sd_event_default(&d->ev)) < 0) {
		log_err("event loop: %s", strerror(-rc));
		return rc;
	}
	(void)sd_event_add_signal(d->ev, NULL, SIGTERM, on_stop_signal, d);
	(void)sd_event_add_signal(d->ev, NULL, SIGINT, on_stop_signal, d);
	(void)sd_event_add_signal(d->ev, NULL, SIGHUP, on_hup, d);
	(void)sd_event_add_signal(d->ev, NULL, SIGUSR1, on_usr1, d);

	load_learned(d);
	if ((rc = load_calibration(d)) < 0)
		return rc;
	if (any_sim && !(d->rig = sim_rig_new())) {
		log_err("sim: %s", strerror(errno));
		return -errno;
	}
	bool absent = false;
	/* a daemon waits for its camera; one scan needs it now */
	if (!(d->camera = presence_new(d->ev, &d->cfg, d->rig, !d->scan_once, err, sizeof(err), &absent))) {
		log_err("%s", err);
		return -errno;
	}
	if (!(d->tt = tt_create(&d->cfg, d->rig, err, sizeof(err)))) {
		log_err("%s", err);
		return -errno;
	}
	if (!(d->bus = bus_open(d->cfg.lcm.url, d->cfg.lcm.channel_prefix, err, sizeof(err)))) {
		log_err("%s", err);
		return -errno;
	}
	rc = sd_event_add_io(d->ev, &d->bus_io, bus_fileno(d->bus), EPOLLIN, on_bus, d);
	if (rc < 0) {
		log_err("lcm: watching its fd: %s", strerror(-rc));
		return rc;
	}
	recover_store(d);
	struct scan_parts parts = { .cfg = &d->cfg, .cam = presence_camera(d->camera), .tt = d->tt,
				    .bus = d->bus, .health = &d->health, .register_frames = true, .calib = &d->calib,
				    .camera_lost = presence_lost_cb, .camera_lost_ud = d->camera,
				    .registered = on_registered, .registered_ud = d };
	if (!(d->scan = scanctl_new(d->ev, &parts, on_scan_done, d))) {
		log_err("scan: %s", strerror(errno));
		return -errno;
	}
	if (d->cfg.panel.chip[0] && !(d->panel = dpanel_new(d->ev, &d->cfg, d->scan, &d->health, d->tt, err, sizeof(err)))) {
		log_err("%s", err);
		return -errno;
	}
	if (!(d->commands = dcmd_new(&d->cfg, d->bus, d->scan, d->tt, err, sizeof(err)))) {
		log_err("%s", err);
		return -errno;
	}
	presence_attach(d->camera, d->scan);
	rc = sd_event_add_time_relative(d->ev, &d->status_timer, CLOCK_MONOTONIC,
					(uint64_t)(d->cfg.lcm.status_period_s * 1e6), 10000, on_status_timer, d);
	if (rc < 0)
		return rc;
	(void)sd_event_source_set_enabled(d->status_timer, SD_EVENT_ON);
	/* last: READY=1 goes out from here once every part is up */
	if (!(d->notify = notify_new(d->ev, d->scan, d->scan_once ? 0 : d->cfg.daemon.ready_wait_s, err,
				     sizeof(err)))) {
		log_err("%s", err);
		return -errno;
	}
	return 0;
}

static void teardown(struct daemon *d)
{
	notify_free(d->notify);
	dpanel_free(d->panel);
	dcmd_free(d->commands);
	scanctl_free(d->scan);
	sd_event_source_unref(d->status_timer);
	sd_event_source_unref(d->bus_io);
	bus_close(d->bus);
	if (d->tt) {
		(void)tt_stop(d->tt);
		tt_destroy(d->tt);
	}
	presence_free(d->camera);
	sim_rig_free(d->rig);
	sd_event_unref(d->ev);
}

/* The box runs for months with a few large buffers coming and going per
 * scan (frames, the mosaic's rasters and images, the files' encodings).
 * glibc keeps freed heap memory resident, and by default gives each thread
 * that allocates (the worker, the mosaic's encoder) an arena of its own and
 * raises the mmap threshold after each large free, so that buffers freed
 * by one stage stay resident beside the next stage's: the peak was 41 MB
 * for a demo scan. One arena, and buffers over 128 KiB mapped and unmapped
 * whole, make the peak the memory really in use at once (38-39 MB; the
 * worker is the only thread that allocates much, so one arena costs no
 * waiting). An environment's MALLOC_ARENA_MAX / MALLOC_MMAP_THRESHOLD_
 * still wins. */
static void malloc_for_a_long_life(void)
{
#ifdef __GLIBC__
	if (!getenv("MALLOC_ARENA_MAX"))
		mallopt(M_ARENA_MAX, 1);
	if (!getenv("MALLOC_MMAP_THRESHOLD_"))
		mallopt(M_MMAP_THRESHOLD, 128 * 1024);
#endif
}

int main(int argc, char **argv)
{
	static const struct option opts[] = {
		{ "config", required_argument, NULL, 'c' },
		{ "set", required_argument, NULL, 's' },
		{ "print-config", no_argument, NULL, 'P' },
		{ "print-default-config", no_argument, NULL, 'D' },
		{ "scan-once", no_argument, NULL, 'O' },
		{ "help", no_argument, NULL, 'h' },
		{ "version", no_argument, NULL, 'V' },
		{ NULL, 0, NULL, 0 },
	};
	malloc_for_a_long_life();
	struct daemon d = { 0 };
	bool print_config = false;
	const char *sets[32];
	int nsets = 0, opt;

	while ((opt = getopt_long(argc, argv, "c:s:hV", opts, NULL)) != -1) {
		switch (opt) {
		case 'c': d.config_path = optarg; break;
		case 's':
			if (nsets == (int)(sizeof(sets) / sizeof(sets[0]))) {
				fprintf(stderr, "tofmosaicd: too many --set\n");
				return 2;
			}
			sets[nsets++] = optarg;
			break;
		case 'P': print_config = true; break;
		case 'D': {
			struct tm_config defaults;
			cfg_defaults(&defaults);
			cfg_print_documented(&defaults, stdout);
			return 0;
		}
		case 'O': d.scan_once = true; break;
		case 'h': usage(stdout); return 0;
		case 'V': printf("tofmosaicd %s\n", TM_VERSION); return 0;
		default: usage(stderr); return 2;
		}
	}
	if (optind < argc) {
		fprintf(stderr, "tofmosaicd: unexpected argument '%s'\n", argv[optind]);
		usage(stderr);
		return 2;
	}

	char err[512];
	int nerr = 0;
	cfg_defaults(&d.cfg);
	if (!d.config_path && access(TM_DEFAULT_CONFIG, R_OK) == 0)
		d.config_path = TM_DEFAULT_CONFIG;
	if (d.config_path && cfg_load(&d.cfg, d.config_path, err, sizeof(err), &nerr) < 0) {
		fprintf(stderr, "tofmosaicd: %s\n", err);
		if (nerr > 1)
			fprintf(stderr, "tofmosaicd: %d errors in %s; the first is shown\n", nerr, d.config_path);
		return 2;
	}
	for (int i = 0; i < nsets; i++)
		if (apply_set(&d.cfg, sets[i]) < 0)
			return 2;
	if (print_config) {
		cfg_print(&d.cfg, stdout);
		return 0;
	}
	set_log_level(&d.cfg);

	int rc = setup(&d);
	if (rc < 0) {
		teardown(&d);
		return 1;
	}
	config_part_ok(&d, "loaded");
	rig_part(&d);
	if (d.scan_once) {
		rc = scanctl_start(d.scan, NULL, err, sizeof(err));
		if (rc < 0) {
			log_err("scan: %s", err);
			teardown(&d);
			return 1;
		}
	}
	scanctl_publish_status(d.scan);
	rc = sd_event_loop(d.ev);
	teardown(&d);
	if (rc < 0) {
		log_err("event loop: %s", strerror(-rc));
		return 1;
	}
	return d.exit_code;
}

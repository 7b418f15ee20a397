/* panel_glue.c - see panel_glue.h. On the main thread, like everything
 * that touches the scan controller. */
#include <errno.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "daemon/panel_glue.h"
#include "daemon/health.h"
#include "daemon/scan.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/common/config.h"
#include "tofmosaic/common/gpio.h"
#include "tofmosaic/common/log.h"
#include "tofmosaic/panel/panel.h"
#include "tofmosaic/turntable/turntable.h"

struct daemon_panel {
	struct panel *panel;
	struct scan_ctl *scan;
	struct health *health;   /* the panel reports its own here */
	struct tt *tt;
	sd_event_source *io, *timer;
};

static void rearm(struct daemon_panel *dp)
{
	int64_t next = panel_next_us(dp->panel);
	if (next == INT64_MAX) {
		(void)sd_event_source_set_enabled(dp->timer, SD_EVENT_OFF);
		return;
	}
	(void)sd_event_source_set_time(dp->timer, next > 0 ? (uint64_t)next : 1);
	(void)sd_event_source_set_enabled(dp->timer, SD_EVENT_ONESHOT);
}

static bool scanning(enum scan_state s)
{
	return s != SCAN_IDLE && s != SCAN_ERROR;
}

static void on_press(struct panel *p, enum panel_press press, void *ud)
{
	struct daemon_panel *dp = ud;
	enum scan_state s = scanctl_state(dp->scan);
	char why[300];
	int rc;
	if (press == PANEL_PRESS_SHORT) {
		if (scanning(s)) {
			log_info("panel: button pressed during a scan, ignoring (hold it to abort)");
			return;
		}
		log_info("panel: button: starting a scan");
		if ((rc = scanctl_start(dp->scan, NULL, why, sizeof(why))) < 0) {
			log_err("panel: button: the scan did not start: %s", why);
			(void)panel_show(dp->panel, PANEL_ERROR, 0, 0, clock_mono_us());
		}
		return;
	}
	if (scanning(s)) {
		log_info("panel: long press: aborting the scan");
		scanctl_abort(dp->scan, "long press on the button");
		return;
	}
	log_info("panel: long press: homing the table");
	if ((rc = tt_home(dp->tt)) < 0) {
		char tw[160];
		log_err("panel: long press: turntable %s: home: %s", tt_name(dp->tt), tt_error(dp->tt, rc, tw, sizeof(tw)));
	}
}

static int on_io(sd_event_source *s, int fd, uint32_t revents, void *ud)
{
	struct daemon_panel *dp = ud;
	int rc = panel_dispatch(dp->panel, clock_mono_us());
	if (rc < 0) {
		char why[128];
		snprintf(why, sizeof(why), "reading the button: %s", strerror(-rc));
		log_warn("panel: %s, ignoring", why);
		(void)health_report(dp->health, "panel", BUS_HEALTH_DEGRADED, "%s", why);
	}
	rearm(dp);
	return 0;
}

static int on_timer(sd_event_source *s, uint64_t usec, void *ud)
{
	struct daemon_panel *dp = ud;
	int rc = panel_tick(dp->panel, clock_mono_us());
	if (rc < 0) {
		char why[128];
		snprintf(why, sizeof(why), "setting the LED: %s", strerror(-rc));
		log_warn("panel: %s, ignoring", why);
		(void)health_report(dp->health, "panel", BUS_HEALTH_DEGRADED, "%s", why);
	}
	rearm(dp);
	return 0;
}

static void on_state(struct scan_ctl *ctl, enum scan_state s, int done, int planned, void *ud)
{
	struct daemon_panel *dp = ud;
	enum panel_mode m = s == SCAN_IDLE ? PANEL_IDLE : s == SCAN_ERROR ? PANEL_ERROR
		: s == SCAN_FINISHING ? PANEL_PROCESSING : PANEL_SCANNING;
	log_debug("panel: LED %s (%d of %d)", panel_mode_name(m), done, planned);
	(void)panel_show(dp->panel, m, done, planned, clock_mono_us());
	rearm(dp);
}

void dpanel_scan_done(struct daemon_panel *dp, bool complete)
{
	if (!dp)
		return;
	if (complete) {
		log_debug("panel: LED done");
		(void)panel_show(dp->panel, PANEL_DONE, 0, 0, clock_mono_us());
	}
	rearm(dp);
}

struct daemon_panel *dpanel_new(sd_event *ev, const struct tm_config *cfg, struct scan_ctl *scan, struct health *health,
				struct tt *tt, char *err, size_t errlen)
{
	int rc;
	struct daemon_panel *dp = calloc(1, sizeof(*dp));
	if (!dp) {
		snprintf(err, errlen, "panel: out of memory");
		return NULL;
	}
	dp->scan = scan;
	dp->health = health;
	dp->tt = tt;
	if (!(dp->panel = panel_new(cfg, on_press, dp, clock_mono_us(), err, errlen))) {
		rc = -errno;
		goto fail;
	}
	if (panel_fd(dp->panel) >= 0 &&
	    (rc = sd_event_add_io(ev, &dp->io, panel_fd(dp->panel), EPOLLIN, on_io, dp)) < 0) {
		snprintf(err, errlen, "panel: watching the button: %s", strerror(-rc));
		goto fail;
	}
	if ((rc = sd_event_add_time(ev, &dp->timer, CLOCK_MONOTONIC, 1, 1000, on_timer, dp)) < 0) {
		snprintf(err, errlen, "panel: timer: %s", strerror(-rc));
		goto fail;
	}
	scanctl_set_observer(scan, on_state, dp);
	char detail[128];
	snprintf(detail, sizeof(detail), "button %.20s, LED %.20s on %.60s",
		 cfg->panel.button_line[0] ? cfg->panel.button_line : "none",
		 cfg->panel.led_line[0] ? cfg->panel.led_line : "none", cfg->panel.chip);
	(void)health_report(health, "panel", BUS_HEALTH_OK, "%s", detail);
	rearm(dp);
	log_info("panel: button %s, LED %s on %s (%s, %s debounce)", cfg->panel.button_line[0] ? cfg->panel.button_line : "none",
		 cfg->panel.led_line[0] ? cfg->panel.led_line : "none", cfg->panel.chip, gpio_implementation(),
		 panel_kernel_debounce(dp->panel) ? "kernel" : "software");
	return dp;
fail:
	dpanel_free(dp);
	errno = -rc;
	return NULL;
}

void dpanel_free(struct daemon_panel *dp)
{
	if (!dp)
		return;
	if (dp->scan)
		scanctl_set_observer(dp->scan, NULL, NULL);
	sd_event_source_unref(dp->io);
	sd_event_source_unref(dp->timer);
	panel_free(dp->panel);
	free(dp);
}

/* notify.c - the daemon's side of systemd's notify protocol (notify.h).
 *
 * Every message goes out from the main thread, on the events that change
 * what it says: the scan's changed hook (state, progress, camera), the
 * start-up wait running out, the watchdog timer, and the signal handlers
 * in main.c. STATUS= is sent only when its text changed, so the hook may
 * fire as often as status_t is published. */
#include <errno.h>
#include <inttypes.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <systemd/sd-daemon.h>

#include "daemon/notify.h"
#include "daemon/scan.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/common/log.h"

struct notify {
	sd_event *ev;
	struct scan_ctl *scan;
	bool ready;                 /* READY=1 sent */
	bool wait_over;             /* [daemon] ready_wait_s has passed */
	double wait_s;
	sd_event_source *wait_timer, *wd_timer;
	uint64_t wd_usec;           /* systemd's watchdog period, 0 without one */
	int64_t max_age_us;
	bool starved;               /* the last watchdog tick found the worker stale */
	char status[512];           /* the STATUS= last sent */
};

int64_t notify_max_age_us(uint64_t watchdog_usec)
{
	int64_t half = (int64_t)(watchdog_usec / 2), floor_us = 2000000;
	return half > floor_us ? half : floor_us;
}

static void send_status(struct notify *n, const char *text, bool ready)
{
	if (!ready && strcmp(text, n->status) == 0)
		return;
	snprintf(n->status, sizeof(n->status), "%s", text);
	int rc = sd_notifyf(0, "%sSTATUS=%s", ready ? "READY=1\n" : "", text);
	if (rc < 0)
		log_debug("sd_notify: %s, ignoring", strerror(-rc));
}

/* What start-up still waits for ("" when nothing), into buf. */
static void waiting_for(struct notify *n, char *buf, size_t len)
{
	buf[0] = '\0';
	if (!scanctl_worker_alive(n->scan, n->max_age_us))
		snprintf(buf, len, "the registration thread");
	else if (scanctl_state(n->scan) == SCAN_NO_CAMERA) {
		char s[400];
		scanctl_summary(n->scan, s, sizeof(s));
		/* s is "no camera: why" */
		snprintf(buf, len, "the camera (%s)", strncmp(s, "no camera: ", 11) == 0 ? s + 11 : s);
	}
}

static void update(struct notify *n)
{
	char text[512], summary[400], wait[450];
	scanctl_summary(n->scan, summary, sizeof(summary));
	if (n->ready) {
		send_status(n, summary, false);
		return;
	}
	waiting_for(n, wait, sizeof(wait));
	if (!wait[0]) {
		n->ready = true;
		send_status(n, summary, true);
		return;
	}
	if (n->wait_over && scanctl_state(n->scan) == SCAN_NO_CAMERA &&
	    scanctl_worker_alive(n->scan, n->max_age_us)) {
		/* the daemon serves without its camera (status, commands, the
		 * keeper reopening it); STATUS= and status_t say it is missing */
		log_warn("ready without the camera after %g s: %s", n->wait_s, summary);
		n->ready = true;
		send_status(n, summary, true);
		return;
	}
	snprintf(text, sizeof(text), "starting: waiting for %s", wait);
	send_status(n, text, false);
}

static void on_changed(struct scan_ctl *scan, void *ud)
{
	update(ud);
}

static int on_wait_over(sd_event_source *s, uint64_t usec, void *ud)
{
	struct notify *n = ud;
	n->wait_over = true;
	update(n);
	return 0;
}

static int on_watchdog(sd_event_source *s, uint64_t usec, void *ud)
{
	struct notify *n = ud;
	if (scanctl_worker_alive(n->scan, n->max_age_us)) {
		if (n->starved)
			log_info("watchdog: the registration thread answers again, feeding it");
		n->starved = false;
		(void)sd_notify(0, "WATCHDOG=1");
	} else if (!n->starved) {
		/* systemd restarts the daemon if this lasts (Restart=on-failure) */
		log_err("watchdog: the registration thread has not answered for %.1f s, not feeding it",
			(double)n->max_age_us / 1e6);
		n->starved = true;
	}
	(void)sd_event_source_set_time_relative(s, n->wd_usec / 4);
	return 0;
}

struct notify *notify_new(sd_event *ev, struct scan_ctl *scan, double ready_wait_s, char *err, size_t errlen)
{
	int rc;
	struct notify *n = calloc(1, sizeof(*n));
	if (!n) {
		snprintf(err, errlen, "sd_notify: out of memory");
		errno = ENOMEM;
		return NULL;
	}
	n->ev = sd_event_ref(ev);
	n->scan = scan;
	n->wait_s = ready_wait_s;
	n->wait_over = ready_wait_s <= 0;
	/* 0: not asked for; WATCHDOG_PID naming another process counts as not */
	if (sd_watchdog_enabled(0, &n->wd_usec) <= 0)
		n->wd_usec = 0;
	n->max_age_us = notify_max_age_us(n->wd_usec);
	if (!n->wait_over) {
		rc = sd_event_add_time_relative(ev, &n->wait_timer, CLOCK_MONOTONIC, (uint64_t)(ready_wait_s * 1e6),
						10000, on_wait_over, n);
		if (rc < 0) {
			snprintf(err, errlen, "sd_notify: start-up timer: %s", strerror(-rc));
			goto fail;
		}
	}
	if (n->wd_usec) {
		rc = sd_event_add_time_relative(ev, &n->wd_timer, CLOCK_MONOTONIC, n->wd_usec / 4, 10000,
						on_watchdog, n);
		if (rc < 0) {
			snprintf(err, errlen, "sd_notify: watchdog timer: %s", strerror(-rc));
			goto fail;
		}
		(void)sd_event_source_set_enabled(n->wd_timer, SD_EVENT_ON);
		log_info("watchdog: every %.1f s while the registration thread answers within %.1f s",
			 (double)n->wd_usec / 4e6, (double)n->max_age_us / 1e6);
	}
	scanctl_set_changed_hook(scan, on_changed, n);
	update(n);
	return n;
fail:
	notify_free(n);
	errno = -rc;
	return NULL;
}

void notify_reloading(struct notify *n)
{
	if (!n || !n->ready)
		return;
	/* MONOTONIC_USEC= lets systemd ≥ 253 (Type=notify-reload) match this
	 * RELOADING=1 to the reload it asked for; 252 ignores it */
	(void)sd_notifyf(0, "RELOADING=1\nSTATUS=reloading the configuration\nMONOTONIC_USEC=%" PRIu64,
			 (uint64_t)clock_mono_us());
	snprintf(n->status, sizeof(n->status), "reloading the configuration");
}

void notify_reloaded(struct notify *n)
{
	if (!n || !n->ready)
		return;
	char summary[400];
	scanctl_summary(n->scan, summary, sizeof(summary));
	send_status(n, summary, true);
}

void notify_stopping(struct notify *n)
{
	(void)sd_notify(0, "STOPPING=1\nSTATUS=stopping");
	if (n) {
		snprintf(n->status, sizeof(n->status), "stopping");
		/* what follows (the abort's state changes) must not say otherwise */
		scanctl_set_changed_hook(n->scan, NULL, NULL);
	}
}

void notify_free(struct notify *n)
{
	if (!n)
		return;
	if (n->scan)
		scanctl_set_changed_hook(n->scan, NULL, NULL);
	sd_event_source_unref(n->wait_timer);
	sd_event_source_unref(n->wd_timer);
	sd_event_unref(n->ev);
	free(n);
}

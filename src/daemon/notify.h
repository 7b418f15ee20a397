/* notify.h - what the daemon tells systemd through sd_notify(3):
 *
 *  - READY=1 once every configured part is up. All but the camera are up
 *    when setup() returns (it fails otherwise); the SR4000 may not be there
 *    yet, so READY=1 waits for it up to [daemon] ready_wait_s and is then
 *    sent without it, STATUS= saying so;
 *  - STATUS= on every change of the scan's state or progress, and of what
 *    start-up is waiting for;
 *  - WATCHDOG=1 from a timer in the event loop, at a quarter of the period
 *    systemd asks for (sd_watchdog_enabled), and only while the worker
 *    thread's heartbeat is fresh: a hung main thread sends nothing, a hung
 *    worker stops it;
 *  - RELOADING=1 with MONOTONIC_USEC= ... READY=1 around a reload, and
 *    STOPPING=1.
 * Main thread only. Without NOTIFY_SOCKET sd_notify sends nothing, and the
 * daemon runs as before. */
#ifndef TOFMOSAIC_DAEMON_NOTIFY_H
#define TOFMOSAIC_DAEMON_NOTIFY_H

#include <stddef.h>
#include <stdint.h>
#include <systemd/sd-event.h>

struct scan_ctl;
struct notify;

/* Installs itself as scan's changed hook and sends the first STATUS= (and
 * READY=1 if everything is up). NULL with errno set and the reason in err.
 * scan must outlive it. */
struct notify *notify_new(sd_event *ev, struct scan_ctl *scan, double ready_wait_s, char *err, size_t errlen);
/* SIGHUP: RELOADING=1 before the new config is read, READY=1 after
 * (whether it was taken or refused). Before READY=1, neither is sent. */
void notify_reloading(struct notify *n);
void notify_reloaded(struct notify *n);
/* SIGTERM/SIGINT: STOPPING=1. */
void notify_stopping(struct notify *n);
void notify_free(struct notify *n);

/* The heartbeat age up to which the worker counts as fresh, for a
 * watchdog period of usec: half of it, but never under two of the idle
 * worker's one-second beats. */
int64_t notify_max_age_us(uint64_t watchdog_usec);

#endif

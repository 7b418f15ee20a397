/* presence.h - the daemon's camera keeper: opens the camera, notices it
 * leave (USB departure, or a grab that says it is gone), aborts the scan it
 * was in, sits in "no camera" and reopens it when it returns (USB arrival,
 * or a retry every [sr4k] reopen_s). Main thread only. */
#ifndef TOFMOSAIC_DAEMON_PRESENCE_H
#define TOFMOSAIC_DAEMON_PRESENCE_H

#include <stdbool.h>
#include <stddef.h>
#include <systemd/sd-event.h>

struct cam;
struct scan_ctl;
struct sim_rig;
struct tm_config;
struct presence;

/* What the keeper is told, and what it then does: the decision alone, so
 * that a test can walk every case. */
enum presence_event {
	PRESENCE_USB_ARRIVED,  /* a matching device appeared on the bus */
	PRESENCE_USB_LEFT,     /* the last one left */
	PRESENCE_LOST,         /* a grab said -ENODEV */
	PRESENCE_RETRY,        /* the reopen timer fired */
};
enum presence_action {
	PRESENCE_NOTHING,
	PRESENCE_OPEN,         /* try to open the camera */
	PRESENCE_CLOSE,        /* abort the scan, close the camera, wait for it */
};
/* have_cam: a camera is open. usb_watch: USB presence is watched (then a
 * retry waits for the device to be on the bus); usb_present: it is. */
enum presence_action presence_decide(bool have_cam, bool usb_watch, bool usb_present, enum presence_event ev);

/* Opens the configured camera. Backends that are not hardware (sim, replay)
 * must open now: NULL with errno set and the sentence in err. With wait,
 * the SR4000 may be absent: the keeper then starts in "no camera" (err says
 * why, and *absent is set) and keeps trying; without, that is an error too.
 * The config and rig must outlive it. */
struct presence *presence_new(sd_event *ev, const struct tm_config *cfg, struct sim_rig *rig, bool wait,
			      char *err, size_t errlen, bool *absent);
/* From now on the keeper hands its camera to scan (and takes it away). */
void presence_attach(struct presence *p, struct scan_ctl *scan);
/* The camera now, or NULL. */
struct cam *presence_camera(const struct presence *p);
/* Feeds one event (the USB watch and scan_parts.camera_lost call this). */
void presence_event(struct presence *p, enum presence_event ev);
/* For scan_parts.camera_lost. */
void presence_lost_cb(void *ud);
void presence_free(struct presence *p);

#endif

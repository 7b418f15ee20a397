/* presence.c - the camera keeper (presence.h).
 *
 * Only the SR4000 comes and goes: for sim and replay the keeper opens the
 * camera once and ignores every event. For the SR4000 two sources say
 * where the camera is:
 *
 *  - the USB bus ([usb] presence, interface usb only): libusb hot-plug,
 *    its fds watched in this sd-event loop, or a bus scan every
 *    [usb] poll_s; an arrival opens the camera at once, a departure closes
 *    it (and with it the scan under way);
 *  - the camera itself: a grab that says -ENODEV (scan.c reports it through
 *    scan_parts.camera_lost) closes it too, which is all an Ethernet camera
 *    or a bus without libusb gives.
 *
 * While there is none, a timer tries to open it every [sr4k] reopen_s (when
 * the bus is watched, only while the device is on it: a camera just plugged
 * in takes a moment before it answers). Closing goes through
 * scanctl_set_camera(NULL), which aborts a scan the way every abort goes:
 * the table stops first and the scan directory is closed incomplete. */
#include <errno.h>
#include <poll.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/epoll.h>

#include "daemon/presence.h"
#include "daemon/scan.h"
#include "tofmosaic/camera/camera.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/common/config.h"
#include "tofmosaic/common/log.h"
#include "tofmosaic/camera/usb_presence.h"

#define MAX_USB_FDS 16

struct presence {
	sd_event *ev;
	const struct tm_config *cfg;
	struct sim_rig *rig;
	struct cam *cam;
	struct scan_ctl *scan;
	bool reopen;                 /* the backend is hardware that comes and goes */
	bool wait;                   /* an absent camera is waited for (not an error) */
	struct usbp *usb;
	sd_event_source *retry, *usb_poll;
	struct {
		int fd;
		sd_event_source *src;
	} fds[MAX_USB_FDS];
	char why[300];               /* why there is no camera */
	char logged[300];            /* the last open failure logged (each is logged once) */
	struct {                     /* what the camera's own library printed at an open */
		char text[1024];     /* the last shown */
		int64_t shown_us;    /* when (monotonic) */
		int again;           /* times said again since */
	} lib;
};

enum presence_action presence_decide(bool have_cam, bool usb_watch, bool usb_present, enum presence_event ev)
{
	switch (ev) {
	case PRESENCE_USB_ARRIVED:
		return have_cam ? PRESENCE_NOTHING : PRESENCE_OPEN;
	case PRESENCE_USB_LEFT:
	case PRESENCE_LOST:
		return have_cam ? PRESENCE_CLOSE : PRESENCE_NOTHING;
	case PRESENCE_RETRY:
		return have_cam || (usb_watch && !usb_present) ? PRESENCE_NOTHING : PRESENCE_OPEN;
	}
	return PRESENCE_NOTHING;
}

static void arm_retry(struct presence *p)
{
	if (!p->retry)
		return;
	(void)sd_event_source_set_time_relative(p->retry, (uint64_t)(p->cfg->sr4k.reopen_s * 1e6));
	(void)sd_event_source_set_enabled(p->retry, SD_EVENT_ONESHOT);
}

/* The camera library's own lines, caught at an open: each new text once,
 * as a warning a line; the same text again only once an hour, with how
 * often it came in between (MESA's library says the same two lines at
 * every failed open: at a reopen every 2 s, 86 000 journal lines a day). */
#define LIB_REPEAT_US (3600LL * 1000000)
static void lib_said(struct presence *p, const char *text)
{
	if (!*text)
		return;
	const int64_t now = clock_mono_us();
	const bool same = strcmp(text, p->lib.text) == 0;
	if (same && now - p->lib.shown_us < LIB_REPEAT_US) {
		if (p->lib.again++ == 0)
			log_info("camera %s: its library says the same at each open: shown again in an hour, with a count",
				 cam_backend_name(p->cfg));
		return;
	}
	if (same)
		log_info("camera %s: its library said this %d more times in the last hour:", cam_backend_name(p->cfg),
			 p->lib.again);
	for (const char *l = text; *l;) {
		size_t len = strcspn(l, "\n");
		if (len)
			log_warn("camera %s: its library says: %.*s", cam_backend_name(p->cfg), (int)len, l);
		l += len + (l[len] == '\n');
	}
	snprintf(p->lib.text, sizeof(p->lib.text), "%s", text);
	p->lib.shown_us = now;
	p->lib.again = 0;
}

static int try_open(struct presence *p, char *err, size_t errlen)
{
	struct log_catch lc;
	char said[1024];
	(void)log_catch_begin(&lc);   /* nothing caught: the library's lines go to the journal as they are */
	struct cam *c = cam_create(p->cfg, p->rig, err, errlen);
	int e = errno;
	log_catch_end(&lc, said, sizeof(said));
	lib_said(p, said);
	errno = e;
	if (!c && !p->wait)
		return -errno;   /* the caller reports it */
	if (!c) {
		snprintf(p->why, sizeof(p->why), "%s", err);
		if (strcmp(p->logged, err) != 0) {
			/* what it does next: with the USB watch and the camera not on
			 * the bus, it waits for the bus to show it, and only then tries */
			if (p->usb && !usbp_present(p->usb))
				log_warn("%s; waiting for %04x:%04x to appear on the USB bus (%s)", err,
					 (unsigned)cfg_number(p->cfg->usb.vendor), (unsigned)cfg_number(p->cfg->usb.product),
					 usbp_uses_hotplug(p->usb) ? "hot-plug" : "polled");
			else
				log_warn("%s; trying again every %g s", err, p->cfg->sr4k.reopen_s);
			snprintf(p->logged, sizeof(p->logged), "%s", err);
		}
		if (p->scan)
			scanctl_set_camera(p->scan, NULL, p->why);
		arm_retry(p);
		return -errno;
	}
	p->cam = c;
	p->why[0] = p->logged[0] = '\0';
	const struct cam_info *ci = cam_get_info(c);
	log_info("camera %s: %s %s on %s%s%s", ci->backend, ci->model, ci->serial, ci->device,
		 ci->note[0] ? "; " : "", ci->note);
	if (p->retry)
		(void)sd_event_source_set_enabled(p->retry, SD_EVENT_OFF);
	if (p->scan)
		scanctl_set_camera(p->scan, c, NULL);
	return 0;
}

static void close_cam(struct presence *p, const char *why)
{
	snprintf(p->why, sizeof(p->why), "%s", why);
	log_warn("camera %s: %s", cam_get_info(p->cam)->backend, why);
	/* the scan lets go of the camera (aborting what it was doing) first */
	if (p->scan)
		scanctl_set_camera(p->scan, NULL, why);
	cam_destroy(p->cam);
	p->cam = NULL;
	arm_retry(p);
}

void presence_event(struct presence *p, enum presence_event ev)
{
	if (!p->reopen)
		return;
	bool watch = p->usb != NULL, there = watch && usbp_present(p->usb);
	char err[512];
	switch (presence_decide(p->cam != NULL, watch, there, ev)) {
	case PRESENCE_OPEN:
		(void)try_open(p, err, sizeof(err));
		break;
	case PRESENCE_CLOSE:
		close_cam(p, ev == PRESENCE_USB_LEFT ? "unplugged: it left the USB bus" : "gone: it stopped answering");
		break;
	case PRESENCE_NOTHING:
		if (ev == PRESENCE_RETRY && !p->cam)
			arm_retry(p);   /* waiting for the bus to show it */
		break;
	}
}

void presence_lost_cb(void *ud)
{
	presence_event(ud, PRESENCE_LOST);
}

static int on_retry(sd_event_source *s, uint64_t usec, void *ud)
{
	presence_event(ud, PRESENCE_RETRY);
	return 0;
}

/* --- the USB watch ---------------------------------------------------- */

static void on_usb_change(bool present, void *ud)
{
	struct presence *p = ud;
	log_info("usb: %s %s:%s", present ? "arrived:" : "left:", p->cfg->usb.vendor, p->cfg->usb.product);
	presence_event(p, present ? PRESENCE_USB_ARRIVED : PRESENCE_USB_LEFT);
}

static int on_usb_fd(sd_event_source *s, int fd, uint32_t revents, void *ud)
{
	struct presence *p = ud;
	if (usbp_handle_events(p->usb) < 0)
		log_warn("usb: handling libusb's events failed, ignoring");
	return 0;
}

static void on_usb_fds(int fd, short events, bool added, void *ud)
{
	struct presence *p = ud;
	for (int i = 0; i < MAX_USB_FDS; i++) {
		if (!added && p->fds[i].src && p->fds[i].fd == fd) {
			p->fds[i].src = sd_event_source_unref(p->fds[i].src);
			return;
		}
		if (added && !p->fds[i].src) {
			uint32_t want = ((events & POLLIN) ? EPOLLIN : 0) | ((events & POLLOUT) ? EPOLLOUT : 0);
			int rc = sd_event_add_io(p->ev, &p->fds[i].src, fd, want, on_usb_fd, p);
			if (rc < 0)
				log_warn("usb: watching libusb's fd %d: %s, ignoring", fd, strerror(-rc));
			else
				p->fds[i].fd = fd;
			return;
		}
	}
	if (added)
		log_warn("usb: more than %d libusb fds, fd %d not watched", MAX_USB_FDS, fd);
}

static int on_usb_poll(sd_event_source *s, uint64_t usec, void *ud)
{
	struct presence *p = ud;
	if (usbp_poll(p->usb) < 0)
		log_warn("usb: scanning the bus failed, ignoring");
	(void)sd_event_source_set_time_relative(s, (uint64_t)(p->cfg->usb.poll_s * 1e6));
	return 0;
}

static void start_usb(struct presence *p)
{
	const struct tm_config *cfg = p->cfg;
	if (!(cam_caps(cfg) & CAM_CAP_MAY_LEAVE) || !cam_on_usb(cfg) || cfg->usb.presence == CFG_USB_OFF)
		return;
	char err[512];
	uint16_t vid = (uint16_t)cfg_number(cfg->usb.vendor), pid = (uint16_t)cfg_number(cfg->usb.product);
	p->usb = usbp_new(vid, pid, cfg->usb.presence, on_usb_change, on_usb_fds, p, err, sizeof(err));
	if (!p->usb) {
		/* the camera itself still says when it is gone */
		log_warn("%s; the camera's presence is not watched on USB, ignoring", err);
		return;
	}
	if (!usbp_uses_hotplug(p->usb)) {
		int rc = sd_event_add_time_relative(p->ev, &p->usb_poll, CLOCK_MONOTONIC,
						    (uint64_t)(cfg->usb.poll_s * 1e6), 100000, on_usb_poll, p);
		if (rc < 0) {
			log_warn("usb: poll timer: %s; the camera's presence is not watched on USB, ignoring",
				 strerror(-rc));
			usbp_free(p->usb);
			p->usb = NULL;
			return;
		}
		(void)sd_event_source_set_enabled(p->usb_poll, SD_EVENT_ON);
	}
	log_info("usb: watching for %04x:%04x by %s: %s", vid, pid, usbp_uses_hotplug(p->usb) ? "hot-plug" : "polling",
		 usbp_present(p->usb) ? "present" : "absent");
}

struct presence *presence_new(sd_event *ev, const struct tm_config *cfg, struct sim_rig *rig, bool wait,
			      char *err, size_t errlen, bool *absent)
{
	*absent = false;
	struct presence *p = calloc(1, sizeof(*p));
	if (!p) {
		snprintf(err, errlen, "camera: out of memory");
		errno = ENOMEM;
		return NULL;
	}
	p->ev = sd_event_ref(ev);
	p->cfg = cfg;
	p->rig = rig;
	p->reopen = (cam_caps(cfg) & CAM_CAP_MAY_LEAVE) != 0;
	p->wait = wait;
	if (!p->reopen) {
		if (!(p->cam = cam_create(cfg, rig, err, errlen))) {
			int e = errno;
			presence_free(p);
			errno = e;
			return NULL;
		}
		const struct cam_info *ci = cam_get_info(p->cam);
		log_info("camera %s: %s %s on %s%s%s", ci->backend, ci->model, ci->serial, ci->device,
			 ci->note[0] ? "; " : "", ci->note);
		return p;
	}
	int rc = sd_event_add_time_relative(ev, &p->retry, CLOCK_MONOTONIC, (uint64_t)(cfg->sr4k.reopen_s * 1e6),
					    100000, on_retry, p);
	if (rc < 0) {
		snprintf(err, errlen, "camera: reopen timer: %s", strerror(-rc));
		presence_free(p);
		errno = -rc;
		return NULL;
	}
	(void)sd_event_source_set_enabled(p->retry, SD_EVENT_OFF);
	start_usb(p);
	if (try_open(p, err, errlen) < 0) {
		if (!wait) {
			int e = errno;
			presence_free(p);
			errno = e;
			return NULL;
		}
		*absent = true;
	}
	return p;
}

void presence_attach(struct presence *p, struct scan_ctl *scan)
{
	p->scan = scan;
	scanctl_set_camera(scan, p->cam, p->cam ? NULL : p->why);
}

struct cam *presence_camera(const struct presence *p)
{
	return p->cam;
}

void presence_free(struct presence *p)
{
	if (!p)
		return;
	usbp_free(p->usb);   /* drops its fd watches through on_usb_fds */
	for (int i = 0; i < MAX_USB_FDS; i++)
		sd_event_source_unref(p->fds[i].src);
	sd_event_source_unref(p->usb_poll);
	sd_event_source_unref(p->retry);
	cam_destroy(p->cam);
	sd_event_unref(p->ev);
	free(p);
}

/* scan.h - the scan controller: the state machine that homes the table,
 * steps it through the stops, grabs a frame at each and writes the scan
 * directory. Driven entirely by sd-event timers on the main thread. */
#ifndef TOFMOSAIC_DAEMON_SCAN_H
#define TOFMOSAIC_DAEMON_SCAN_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <systemd/sd-event.h>

#include "tofmosaic/bus/bus.h"

struct cam;
struct tt;
struct vis_params;
struct vis_turntable;
struct bus;
struct tm_config;
struct health;
struct scan_ctl;

enum scan_state {
	SCAN_IDLE = 0,       /* the values are status_t's STATE_* */
	SCAN_HOMING = 1,
	SCAN_MOVING = 2,
	SCAN_SETTLING = 3,
	SCAN_CAPTURING = 4,
	SCAN_FINISHING = 5,
	SCAN_ERROR = 6,
	SCAN_NO_CAMERA = 8,  /* idle, but there is no camera to scan with */
};

struct scanreg_result;

struct scan_parts {
	const struct tm_config *cfg;
	struct cam *cam;
	struct tt *tt;
	struct bus *bus;      /* may be NULL: nothing is published */
	/* every part's health, which status_t carries: the controller reports
	 * the camera and the turntable into it (first), the daemon its other
	 * parts; NULL: the controller keeps its own */
	struct health *health;
	bool register_frames; /* run the registration worker during scans */
	const struct vis_params *vis;        /* registration parameters (NULL: defaults) */
	const struct vis_turntable *calib;   /* stored turntable calibration, or NULL */
	/* called (if not NULL) when a grab says the camera is gone (-ENODEV),
	 * after the scan has been closed */
	void (*camera_lost)(void *ud);
	void *camera_lost_ud;
	/* called (if not NULL) with a scan's registration once every frame is
	 * on disk and poses.txt and registration.json are written: what the
	 * box learns of its rig */
	void (*registered)(const struct scanreg_result *res, const char *scan_id, void *ud);
	void *registered_ud;
};

/* A start request; 0 means "as configured" (projection: the mosaic's
 * default, cylindrical). */
struct scan_request {
	int stops;
	double step_deg;
	int projection;       /* enum mosaic_projection */
};

/* Called when a scan ends (finished, failed or aborted), with its directory.
 * complete: every planned frame was taken. processed: and the box
 * registered them and wrote the mosaic (true when it does not register;
 * false on an incomplete scan). */
typedef void (*scan_done_fn)(struct scan_ctl *ctl, bool complete, bool processed, const char *dir, void *ud);

/* NULL with errno set. The parts must outlive the controller; parts->cam
 * may be NULL (no camera yet: see scanctl_set_camera). */
struct scan_ctl *scanctl_new(sd_event *ev, const struct scan_parts *parts, scan_done_fn done, void *ud);
void scanctl_free(struct scan_ctl *ctl);
/* Starts a scan. 0, or -EBUSY / -EINVAL / -errno with the reason in why. */
int scanctl_start(struct scan_ctl *ctl, const struct scan_request *req, char *why, size_t whylen);
/* Stops the table first, then closes the scan as incomplete. No-op when idle. */
void scanctl_abort(struct scan_ctl *ctl, const char *reason);
/* The camera to scan with from now on, or NULL and why there is none (for
 * status and refusals). A scan still taking frames is aborted first; one
 * that is finishing goes on without the camera. The camera must
 * be an SR4000-sized one and outlive its use here. */
void scanctl_set_camera(struct scan_ctl *ctl, struct cam *cam, const char *why_none);
enum scan_state scanctl_state(const struct scan_ctl *ctl);
/* Called on every state change with the progress (frames done of planned),
 * e.g. for the panel's LED. One observer; fn NULL removes it. */
typedef void (*scan_state_fn)(struct scan_ctl *ctl, enum scan_state s, int done, int planned, void *ud);
void scanctl_set_observer(struct scan_ctl *ctl, scan_state_fn fn, void *ud);
const char *scan_state_name(enum scan_state s);
/* Called whenever status_t is published (on every change, and from the
 * periodic timer), before it goes out; one hook, fn NULL removes it. */
typedef void (*scan_changed_fn)(struct scan_ctl *ctl, void *ud);
void scanctl_set_changed_hook(struct scan_ctl *ctl, scan_changed_fn fn, void *ud);
/* One line for people (systemd's STATUS=): "idle", "moving 3/8, scan ID",
 * "no camera: why", "error: scan ID: why". Returns what snprintf does. */
int scanctl_summary(const struct scan_ctl *ctl, char *buf, size_t len);
/* The registration thread answered within max_age_us (true without one). */
bool scanctl_worker_alive(const struct scan_ctl *ctl, int64_t max_age_us);
/* Publishes status_t now (on change and from the periodic timer). */
void scanctl_publish_status(struct scan_ctl *ctl);
/* Between scans: reads the table every 5 s at most, so that
 * the status shows a drive's alarm (or silence) while no scan runs. Call
 * it from a periodic timer; it does nothing during a scan. */
void scanctl_check_idle_table(struct scan_ctl *ctl);
/* Publishes status_t as the answer to command seq (-1: one whose seq could
 * not be read): reply is "accepted" or why not; a refusal counts in
 * commands_refused. */
void scanctl_publish_reply(struct scan_ctl *ctl, int64_t seq, const char *reply, bool refused);
/* A refused command counted (commands_refused) but not answered: a flood's. */
void scanctl_count_refused(struct scan_ctl *ctl);

#endif

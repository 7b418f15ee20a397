/* scan_rig.h - the scan controller on a real sd-event loop with the
 * simulated rig, for the tests of the daemon's parts (test_scan,
 * test_presence, test_notify): the config, the loop, the simulated table
 * (and camera), the controller, its scans counted as they end. Cmocka
 * asserts inside: a rig that cannot be built fails the test. */
#ifndef TOFMOSAIC_TEST_SCAN_RIG_H
#define TOFMOSAIC_TEST_SCAN_RIG_H

#include <stdbool.h>
#include <systemd/sd-event.h>

#include "daemon/scan.h"
#include "tofmosaic/common/config.h"

struct scan_rig {
	struct tm_config cfg;
	sd_event *ev;
	struct sim_rig *sim;
	struct cam *cam;           /* the simulated camera, when scan_rig_up made one */
	struct tt *tt;
	struct scan_ctl *scan;
	int done, complete;        /* scans ended, and how many of them complete */
	char dir[1024];            /* the last ended scan's directory */
};

/* The daemon's defaults with the store at root (fsync off), the loop and
 * the simulated rig. Set r->cfg further, then scan_rig_up. */
void scan_rig_init(struct scan_rig *r, const char *root);

/* The table, the simulated camera when make_camera, then the controller:
 * with parts as given (their cfg and tt filled in when NULL), or, parts
 * NULL, with the rig's camera and table, registering the frames. */
void scan_rig_up(struct scan_rig *r, bool make_camera, const struct scan_parts *parts);

/* Everything scan_rig_init and scan_rig_up made, in reverse. */
void scan_rig_down(struct scan_rig *r);

/* Runs the loop until cond(r, arg) holds, checked between iterations as an
 * event from outside would see the state; fails the test after timeout_ms. */
void scan_rig_run_until(struct scan_rig *r, bool (*cond)(struct scan_rig *r, int arg), int arg, int timeout_ms);
/* Runs the loop for ms. */
void scan_rig_run_for(struct scan_rig *r, int ms);

#endif

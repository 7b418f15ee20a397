/* health.h - the health of each part of the box, as status_t carries it:
 * the one interface every part reports through. The scan controller
 * reports the camera and the turntable, main.c the config and the rig
 * calibration, the panel glue the panel; whoever publishes the status
 * copies them all (health_parts). A part keeps the place it first reported
 * in; the daemon registers the camera and the turntable first, as
 * status_t's readers expect. */
#ifndef TOFMOSAIC_DAEMON_HEALTH_H
#define TOFMOSAIC_DAEMON_HEALTH_H

#include "tofmosaic/bus/bus.h"

struct health {
	struct {
		char name[16];
		enum bus_health health;
		char detail[256];    /* what is wrong, or what is there ("SR4000 on usb:…") */
	} part[BUS_MAX_PARTS];   /* status_t carries at most this many */
	int n;
};

/* Sets the health and detail of the part name (added at the end when new).
 * A detail too long is cut. 0, or -ENOSPC when BUS_MAX_PARTS parts are
 * already there. */
int health_report(struct health *h, const char *name, enum bus_health health, const char *fmt, ...)
	__attribute__((format(printf, 4, 5)));

/* Every part into out (at most max; their names point into h): how many. */
int health_parts(const struct health *h, struct bus_part *out, int max);

#endif

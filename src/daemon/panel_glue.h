/* panel_glue.h - the panel (button and LED) in the daemon's event loop:
 * the button's fd and the panel's one deadline as sd-event sources, presses
 * turned into scan starts, aborts and homing, scan states into LED modes. */
#ifndef TOFMOSAIC_DAEMON_PANEL_GLUE_H
#define TOFMOSAIC_DAEMON_PANEL_GLUE_H

#include <stdbool.h>
#include <stddef.h>
#include <systemd/sd-event.h>

struct daemon_panel;
struct health;
struct scan_ctl;
struct tt;
struct tm_config;

/* NULL with errno set and a sentence in err. The parts must outlive it. */
struct daemon_panel *dpanel_new(sd_event *ev, const struct tm_config *cfg, struct scan_ctl *scan, struct health *health,
				struct tt *tt, char *err, size_t errlen);
/* A scan ended (the daemon's scan_done callback): done, error or idle. */
void dpanel_scan_done(struct daemon_panel *dp, bool complete);
void dpanel_free(struct daemon_panel *dp);

#endif

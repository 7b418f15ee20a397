/* bus.h - the daemon's LCM traffic: what it publishes and how channels are
 * named (PREFIX_STATUS, PREFIX_FRAME, PREFIX_POSE, PREFIX_MOSAIC,
 * PREFIX_COMMAND), so that two boxes can share a network. */
#ifndef TOFMOSAIC_BUS_H
#define TOFMOSAIC_BUS_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "tofmosaic/common/frame.h"

struct mosaic;

struct bus;

#define BUS_MAX_PARTS 8

enum bus_health { BUS_HEALTH_OK = 0, BUS_HEALTH_DEGRADED = 1, BUS_HEALTH_FAILED = 2, BUS_HEALTH_ABSENT = 3 };

struct bus_part {
	const char *name;
	enum bus_health health;
	char detail[256];
};

/* What status_t carries; strings are borrowed for the call. */
struct bus_status {
	int state;                 /* status_t STATE_* */
	const char *state_name;
	const char *scan_id, *scan_dir;
	int frames_done, frames_planned;
	double angle_deg;
	const char *last_error;
	int64_t command_seq;
	const char *command_reply;
	int scans_completed, scans_failed, frames_published, frames_dropped, commands_refused;
	int scans_unprocessed;    /* of the completed, those whose registration or mosaic failed */
	int nparts;
	struct bus_part parts[BUS_MAX_PARTS];
};

/* What pose_t carries: one registered frame. */
struct bus_pose {
	int64_t utime;
	const char *scan_id;
	int index, reference_index;      /* reference -1 for the first frame */
	struct tm_pose local, global;    /* of index in reference, and in frame 0 */
	int method;                      /* pose_t METHOD_* (vis_method values) */
	bool flagged;
	int tiepoints, inliers;
	double residual_rms_m, scale, prior_dev_deg, prior_dev_m, compute_ms;
	const char *note;
};

/* Opens LCM at url. NULL with errno set and a sentence in err. */
struct bus *bus_open(const char *url, const char *prefix, char *err, size_t errlen);
void bus_close(struct bus *b);
/* The fd to watch for incoming traffic, and the call to make when it is
 * readable (never blocks). */
int bus_fileno(struct bus *b);
int bus_dispatch(struct bus *b);
/* The LCM instance, for subscribing (main thread only). */
struct _lcm_t *bus_lcm(struct bus *b);
/* Writes PREFIX_SUFFIX into out. */
void bus_channel(const struct bus *b, const char *suffix, char *out, size_t len);

/* Called with every message published from now on, before it goes out:
 * its channel, the time and the encoded bytes (borrowed for the call). For
 * a scan's own log (store.h, scan_log); one recorder, fn NULL removes it.
 * It must not publish. */
typedef void (*bus_recorder_fn)(const char *channel, int64_t utime, const void *data, size_t len, void *ud);
void bus_set_recorder(struct bus *b, bus_recorder_fn fn, void *ud);
/* While on, what is published goes to the recorder only, not on the bus:
 * for what a scan's log ends with before the scan is closed, which a
 * client on the bus must not take for the end. */
void bus_set_record_only(struct bus *b, bool on);

/* Each returns 0 or -errno. */
int bus_publish_frame(struct bus *b, const char *scan_id, int planned, const struct tm_frame *f,
		      const struct tm_intrinsics *intr, bool zlib);
int bus_publish_status(struct bus *b, const struct bus_status *st);
int bus_publish_pose(struct bus *b, const struct bus_pose *p);
/* mosaic_t on PREFIX_MOSAIC: the range [mm] and the amplitude as zlib'd
 * GRAY16 with the projection (mosaic.h). *bytes (if not NULL) gets the size
 * of the encoded message: about 0.6 MB for a full turn at the camera's
 * pixel, under udpm's practical limit (fragmented; ARCHITECTURE.md, "Facts", on rmem). */
int bus_publish_mosaic(struct bus *b, const char *scan_id, const struct mosaic *m, size_t *bytes);

#endif

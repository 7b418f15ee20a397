/* keys.c - the list of every room's config rows, and the config room's own.
 *
 * The parser walks the tables in the order below, which is also the order
 * of conf/tofmosaic.conf. The daemon's own sections are here: [daemon],
 * [lcm], [scan], [store] and [commands]. The camera and turntable rooms
 * bring [camera] and [turntable], and each backend its own sections, on its
 * ops (a new backend adds its rows there and its line to its room's backend
 * table; nothing here changes). The panel brings [panel]. */
#include <ctype.h>
#include <limits.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/camera/camera.h"
#include "tofmosaic/common/config_rows.h"
#include "tofmosaic/common/projection.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/panel/panel.h"
#include "tofmosaic/turntable/turntable.h"

CFG_LABELS(log_level_label, [CFG_LOG_ERROR] = "error", [CFG_LOG_WARNING] = "warning",
	   [CFG_LOG_INFO] = "info", [CFG_LOG_DEBUG] = "debug")
CFG_LABELS(compression_label, [CFG_COMPRESSION_NONE] = "none", [CFG_COMPRESSION_ZLIB] = "zlib")

static const char *check_url(const char *v)
{
	const char *p = v;
	while (isalnum((unsigned char)*p))
		p++;
	if (p == v || strncmp(p, "://", 3) != 0)
		return "expected PROVIDER://..., e.g. udpm://239.255.76.67:7667?ttl=0";
	return NULL;
}

static const char *check_channel_prefix(const char *v)
{
	if (!*v)
		return "must not be empty";
	for (const char *p = v; *p; p++)
		if (!isalnum((unsigned char)*p) && *p != '_')
			return "only letters, digits and '_' are allowed";
	return NULL;
}

/* "cylindrical,spherical": names mosaic_projection_parse knows, at least one. */
static const char *check_projections(const char *v)
{
	char list[64];
	if (snprintf(list, sizeof(list), "%s", v) >= (int)sizeof(list))
		return "too long";
	int n = 0;
	char *save = NULL;
	for (char *t = strtok_r(list, ", ", &save); t; t = strtok_r(NULL, ", ", &save), n++) {
		enum mosaic_projection p;
		if (mosaic_projection_parse(t, &p) < 0)
			return "expected a comma-separated list of cylindrical, spherical, planar";
	}
	return n ? NULL : "must name at least one projection";
}

static const struct cfg_key head_keys[] = {
	K_ENUM(daemon, log_level, "info", log_level_label, RELOAD,
	       "Least severe message that is logged"),
	/* systemd's READY=1 waits for every part; the camera is the one that
	 * may be unplugged for hours, so the wait for it is bounded (below the
	 * unit's TimeoutStartSec=) and then STATUS= says it is missing */
	K_DBL(daemon, ready_wait_s, "30", 0, 3600, RESTART,
	      "At start-up READY=1 waits this long for the camera, then is sent without it [s]"),

	K_STR(lcm, url, "udpm://239.255.76.67:7667?ttl=0", RESTART,
	      "LCM provider URL (udpm://GROUP:PORT?ttl=N, memq://, tcpq://HOST:PORT)", check_url),
	K_STR(lcm, channel_prefix, "TOFMOSAIC", RESTART,
	      "Channels are PREFIX_STATUS, PREFIX_FRAME, ... (letters, digits and _)",
	      check_channel_prefix),
	K_BOOL(lcm, publish_frames, "true", RELOAD, "Publish every frame grabbed on PREFIX_FRAME"),
	K_ENUM(lcm, frame_compression, "zlib", compression_label, RELOAD,
	       "Compression of the images in published frames"),
	K_DBL(lcm, status_period_s, "1", 0.1, 60, RELOAD, "Period of the status message [s]"),

	K_INT(scan, stops, "8", 1, 360, RELOAD, "Frames in one scan, one per turntable stop"),
	K_DBL(scan, step_deg, "10", 0.1, 360, RELOAD, "Turntable step between stops [deg]"),
	K_DBL(scan, start_deg, "0", -360, 360, RELOAD, "Turntable angle of stop 0 [deg]"),
	K_INT(scan, settle_ms, "300", 0, 10000, RELOAD,
	      "Wait after the table is in position, before grabbing [ms]"),
	/* 4: the SR4000's depth noise is what limits the registration (2-3 cm
	 * at 3 m); four frames halve it for 55 ms a stop at 54 fps, far less
	 * than the settling (README, "Registration") */
	K_INT(scan, frames_per_stop, "4", 1, 16, RELOAD,
	      "Frames averaged into the one stored at each stop (4 halves the depth noise; replay: always 1)"),
	K_INT(scan, grab_retries, "2", 0, 10, RELOAD,
	      "A grab that timed out is tried this many times more before the scan fails"),

	K_STR(store, root, "/var/lib/tofmosaic/scans", RESTART,
	      "Scans are written to ROOT/<scan id>/ (relative: to the working directory)",
	      cfg_check_not_empty),
	K_BOOL(store, fsync, "true", RELOAD,
	       "fsync every file and directory written (false only for tests)"),
	/* retention runs before a scan starts and after one ends; every scan
	 * directory under root counts, complete or not (README, "Scans on disk") */
	K_INT(store, keep_scans, "0", 0, 100000, RELOAD,
	      "Scans kept under root, the newest; older ones are removed (0: keep all)"),
	/* a scan of 8 stops takes about 4 MB, a full turn at 10 degrees about 15 MB */
	K_INT(store, min_free_mb, "64", 0, 1000000, RELOAD,
	      "Free space a scan needs to start [MB]; the oldest scans make room, else the start is refused (0: no check)"),
	{ 0 }
};

static const struct cfg_key commands_keys[] = {
	/* [commands]: command_t on PREFIX_COMMAND (README, "Commands") */
	K_BOOL(commands, network, "true", RESTART,
	       "Take (signed) commands when [lcm] url reaches other hosts (udpm ttl>0, tcpq); false: such a bus is "
	       "for watching only"),
	K_BOOL(commands, require_hmac, "true", RESTART,
	       "Commands but status requests must be signed with the box's key; false (lab bench, this-host URL "
	       "only): any local user or host reaching the group can move the table"),
	K_STR(commands, secret_file, "/etc/tofmosaic/command.key", RESTART,
	      "The HMAC-SHA256 key (tofmosaic keygen makes it): owned by root or the daemon's user, readable by "
	      "its group (the operators) at most",
	      NULL),
	K_STR(commands, seen_file, "/var/lib/tofmosaic/commands.seen", RESTART,
	      "Keeps the newest start, home or abort taken, so a replay after a restart is refused (empty: not kept)",
	      NULL),
	K_DBL(commands, max_age_s, "30", 1, 3600, RELOAD,
	      "A signed command's utime must be within this of the box's clock; its nonce is remembered as long [s]"),
	K_INT(commands, max_stops, "72", 1, 360, RELOAD, "Most stops a start command may ask for"),
	K_DBL(commands, min_step_deg, "1", 0.1, 360, RELOAD, "Smallest step a start command may ask for [deg]"),
	K_DBL(commands, max_step_deg, "90", 0.1, 360, RELOAD, "Largest step a start command may ask for [deg]"),
	K_STR(commands, projections, "cylindrical,spherical,planar", RELOAD,
	      "Mosaic projections a start command may ask for (comma-separated)", check_projections),
	{ 0 }
};

/* Room by room; a backend that brings no rows is skipped. */
#define MAX_TABLES 32

static const struct cfg_key *tables[MAX_TABLES + 1];
static pthread_once_t listed = PTHREAD_ONCE_INIT;

static void add(size_t *n, const struct cfg_key *t)
{
	if (!t)
		return;
	if (*n == MAX_TABLES)
		abort();	/* raise MAX_TABLES; tests/unit/test_config meets it first */
	tables[(*n)++] = t;
}

static void list(void)
{
	size_t n = 0;
	add(&n, head_keys);
	add(&n, cam_keys);
	for (size_t i = 0; i < cam_backend_count(); i++)
		add(&n, cam_backend_keys(i));
	add(&n, tt_keys);
	for (size_t i = 0; i < tt_backend_count(); i++)
		add(&n, tt_backend_keys(i));
	add(&n, panel_keys);
	add(&n, commands_keys);
}

const struct cfg_key *const *cfg_tables(void)
{
	pthread_once(&listed, list);
	return tables;
}

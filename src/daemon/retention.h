/* retention.h - the store's retention as the daemon runs it: which scans
 * go ([store] keep_scans, then min_free_mb), and how the journal says so.
 * The removing itself is the store's (store_prune). */
#ifndef TOFMOSAIC_DAEMON_RETENTION_H
#define TOFMOSAIC_DAEMON_RETENTION_H

#include <stddef.h>

#include "tofmosaic/common/config.h"

/* "N MB free on ROOT" (or that it is unknown) into buf; returns buf. */
const char *retention_free_space(const struct tm_config *cfg, char *buf, size_t n);

/* The oldest scans beyond keep_scans, then more of the oldest while space
 * is short, each removal logged with its reason; protect (a scan's id, or
 * NULL) is never removed. store_prune's return: 0, or -ENOSPC (space still
 * short: why says so) or another -errno with why. */
int retention_prune(const struct tm_config *cfg, const char *protect, char *why, size_t whylen);

#endif

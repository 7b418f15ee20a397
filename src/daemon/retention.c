/* retention.c - which scans the daemon lets go, and how it says so
 * (retention.h). */
#include <errno.h>
#include <limits.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "daemon/retention.h"
#include "tofmosaic/common/log.h"
#include "tofmosaic/store/store.h"

const char *retention_free_space(const struct tm_config *cfg, char *buf, size_t n)
{
	uint64_t b;
	const char *root = cfg->store.root;
	if (store_free_bytes(root, &b) == 0)
		snprintf(buf, n, "%.1f MB free on %s", (double)b / STORE_MB, root);
	else
		snprintf(buf, n, "free space on %s unknown", root);
	return buf;
}

static void on_pruned(const char *name, bool complete, enum store_pruned why, int rc, void *ud)
{
	const struct tm_config *cfg = ud;
	char reason[96];
	if (why == STORE_PRUNED_COUNT)
		snprintf(reason, sizeof(reason), "[store] keep_scans = %d", cfg->store.keep_scans);
	else
		snprintf(reason, sizeof(reason), "under [store] min_free_mb = %d", cfg->store.min_free_mb);
	if (rc == -EBUSY) {
		log_info("store: scan %s/%s is being written by another process: kept (%s)", cfg->store.root,
			 name, reason);
	} else if (rc < 0) {
		log_warn("store: cannot remove scan %s/%s (%s): %s, ignoring", cfg->store.root, name, reason,
			 strerror(-rc));
	} else {
		char fs[PATH_MAX + 64];
		log_info("store: removed %s scan %s/%s (%s); %s", complete ? "complete" : "incomplete",
			 cfg->store.root, name, reason, retention_free_space(cfg, fs, sizeof(fs)));
	}
}

int retention_prune(const struct tm_config *cfg, const char *protect, char *why, size_t whylen)
{
	struct store_retention rp = {
		.keep_scans = cfg->store.keep_scans,
		.min_free_bytes = (uint64_t)cfg->store.min_free_mb * (uint64_t)STORE_MB,
		.protect = protect,
	};
	return store_prune(cfg->store.root, &rp, on_pruned, (void *)cfg, why, whylen);
}

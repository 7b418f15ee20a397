/* scan_log.c - the scan's own LCM traffic as an LCM event log.
 *
 * Written with liblcm's eventlog API, so lcm-logplayer and every LCM log
 * reader take it as it is. Atomic in spirit, like every file of a scan: the
 * events go to DIR/bus.lcmlog.tmp-XXXXXX, which is fsynced and renamed to
 * DIR/bus.lcmlog when the scan closes; a log that could not be written
 * whole is removed instead, and a killed writer's temporary file is what
 * store_clean_temporaries() removes.
 *
 * Cost: the caller is the daemon's event loop, so an event is one buffered
 * write into the page cache (stdio flushed after each event, so that a full
 * disk is seen at the event that hit it, not at close) and never an fsync;
 * the one fsync comes at close. How long the longest write took is kept for
 * the caller to report. */
#include <errno.h>
#include <fcntl.h>
#include <lcm/eventlog.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "store/store_private.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/store/store.h"

struct scan_log {
	lcm_eventlog_t *el;
	char tmp[PATH_MAX];
	char path[PATH_MAX];
	bool do_fsync;
	int error;          /* the first write error (-errno), 0 while all is well */
	struct scan_log_stats st;
	int hold;           /* store_scan_hold: the log's temporary is live for the whole scan */
};

struct scan_log *scan_log_open(const char *dir, bool do_fsync, char *err, size_t errlen)
{
	struct scan_log *l = calloc(1, sizeof(*l));
	int r, fd = -1;
	if (!l) {
		tm_seterr(err, errlen, "%s/" SCAN_LOG_NAME ": out of memory", dir);
		errno = ENOMEM;
		return NULL;
	}
	if ((l->hold = store_scan_hold(dir)) < 0) {
		r = l->hold;
		tm_seterr(err, errlen, "%s/" SCAN_LOG_NAME ": cannot lock the scan directory: %s", dir,
			     strerror(-r));
		goto fail;
	}
	if (snprintf(l->path, sizeof(l->path), "%s/" SCAN_LOG_NAME, dir) >= (int)sizeof(l->path) ||
	    snprintf(l->tmp, sizeof(l->tmp), "%s.tmp-XXXXXX", l->path) >= (int)sizeof(l->tmp)) {
		tm_seterr(err, errlen, "%.64s...: path too long", dir);
		r = -ENAMETOOLONG;
		goto fail;
	}
	l->do_fsync = do_fsync;
	/* a name no one else has; liblcm then opens it by name (its API takes
	 * a path), truncating the empty file it finds */
	fd = store_open_temporary(l->path, l->tmp, sizeof(l->tmp));
	if (fd < 0) {
		r = fd;
		tm_seterr(err, errlen, "%s: %s", l->path, strerror(-r));
		goto fail;
	}
	l->el = lcm_eventlog_create(l->tmp, "w");
	if (!l->el) {
		r = errno ? -errno : -EIO;
		tm_seterr(err, errlen, "%s: %s", l->tmp, strerror(-r));
		goto fail;
	}
	close(fd);
	return l;
fail:
	if (fd >= 0) {
		close(fd);
		(void)unlink(l->tmp);
	}
	store_scan_release(l->hold);
	free(l);
	errno = -r;
	return NULL;
}

int scan_log_write(struct scan_log *l, const char *channel, int64_t utime, const void *data, size_t len,
		   char *err, size_t errlen)
{
	if (l->error < 0) {
		tm_seterr(err, errlen, "%s: %s", l->path, strerror(-l->error));
		return l->error;
	}
	size_t clen = strlen(channel);
	if (len > INT32_MAX || clen > INT32_MAX) {
		tm_seterr(err, errlen, "%s: a %zu-byte message is too long for an LCM log", l->path, len);
		return -EFBIG;
	}
	lcm_eventlog_event_t ev = {
		.timestamp = utime,
		.channellen = (int32_t)clen,
		.datalen = (int32_t)len,
		.channel = (char *)channel,
		.data = (void *)data,
	};
	int64_t t0 = clock_mono_us();
	errno = 0;
	int r = 0;
	if (lcm_eventlog_write_event(l->el, &ev) != 0 || fflush(l->el->f) != 0 || ferror(l->el->f))
		r = errno ? -errno : -EIO;
	int64_t dt = clock_mono_us() - t0;
	if (dt > l->st.max_write_us)
		l->st.max_write_us = dt;
	if (r < 0) {
		/* the tail may hold half an event: nothing more goes in, and close
		 * removes the file */
		l->error = r;
		tm_seterr(err, errlen, "%s: %s", l->path, strerror(-r));
		return r;
	}
	l->st.events++;
	l->st.bytes += (int64_t)(len + clen + 28);   /* the event header is 28 bytes */
	return 0;
}

void scan_log_get_stats(const struct scan_log *l, struct scan_log_stats *out)
{
	*out = l->st;
}

int scan_log_close(struct scan_log *l, bool keep, char *err, size_t errlen)
{
	if (!l)
		return 0;
	int r = l->error;
	FILE *f = l->el->f;
	if (keep && r == 0) {
		if (fflush(f) != 0 || (l->do_fsync && fsync(fileno(f)) < 0))
			r = -errno;
	}
	/* lcm_eventlog_destroy closes without telling how that went; a close
	 * error after a successful fsync cannot lose data on a local disk */
	lcm_eventlog_destroy(l->el);
	if (keep && r == 0 && rename(l->tmp, l->path) < 0)
		r = -errno;
	if (!keep || r < 0)
		(void)unlink(l->tmp);
	if (r < 0)
		tm_seterr(err, errlen, "%s: %s", l->path, strerror(-r));
	else if (keep && l->do_fsync)
		(void)store_sync_parent(l->path);
	store_scan_release(l->hold);
	free(l);
	return r;
}

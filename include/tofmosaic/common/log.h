/* log.h - one log line per event, instance first ("tt: move to 45.0°: ...").
 * To stderr; under systemd the lines carry <N> priority prefixes so the
 * journal keeps the level. Library modules do not log; callers do. */
#ifndef TOFMOSAIC_LOG_H
#define TOFMOSAIC_LOG_H

enum log_level { LOG_LVL_ERR = 3, LOG_LVL_WARNING = 4, LOG_LVL_INFO = 6, LOG_LVL_DEBUG = 7 };

/* Returns 0 or -EINVAL for an unknown name (error|warning|info|debug). */
int log_set_level_name(const char *name);
void log_set_level(enum log_level lvl);
void log_msg(enum log_level lvl, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* Another library's stderr, caught around a call into it (MESA's library
 * prints two lines at every failed open, which at a reopen every 2 s is
 * 86 000 journal lines a day): what is written to fd 2 between begin and
 * end goes to a memory file, and end hands it back, for the caller to log
 * as it sees fit. Log lines of other threads wait meanwhile (they would be
 * caught too); the calling thread must not log in between. begin: 0 or
 * -errno (nothing is caught; end is then a no-op). end: bytes written to
 * buf, which is always terminated. */
struct log_catch {
	int saved, mem;
};
int log_catch_begin(struct log_catch *lc);
size_t log_catch_end(struct log_catch *lc, char *buf, size_t n);

#define log_err(...) log_msg(LOG_LVL_ERR, __VA_ARGS__)
#define log_warn(...) log_msg(LOG_LVL_WARNING, __VA_ARGS__)
#define log_info(...) log_msg(LOG_LVL_INFO, __VA_ARGS__)
#define log_debug(...) log_msg(LOG_LVL_DEBUG, __VA_ARGS__)

#endif

/* wallclock_shift.c - an LD_PRELOAD for tests/system/clock_jump.sh: moves
 * the wall clock of one process, and nothing else.
 *
 * The file named by WALLCLOCK_SHIFT_FILE holds "+S" or "-S" (seconds added
 * to CLOCK_REALTIME) or "=S" (the wall clock stands at S seconds since the
 * epoch); it is read again every 20 ms, so a test moves the clock mid-run.
 * Only clock_gettime(CLOCK_REALTIME*), gettimeofday() and time() change:
 * the monotonic clock and every timer stay the kernel's. (libfaketime
 * 0.9.10 was tried first: with FAKETIME_DONT_FAKE_MONOTONIC it still adds
 * the wall-clock offset to absolute CLOCK_MONOTONIC timerfds, so an hour
 * back put every sd-event timer an hour away - its artefact, not a
 * wall-clock jump's.) */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/time.h>
#include <time.h>

typedef int (*clock_gettime_fn)(clockid_t, struct timespec *);

static clock_gettime_fn real_clock_gettime(void)
{
	static clock_gettime_fn fn;
	if (!fn)
		fn = (clock_gettime_fn)dlsym(RTLD_NEXT, "clock_gettime");
	return fn;
}

/* the shift now: mode '+' (offset) or '=' (frozen at value) */
static void shift(char *mode, double *value)
{
	static __thread struct timespec last;
	static __thread char m = '+';
	static __thread double v = 0;
	struct timespec now;
	real_clock_gettime()(CLOCK_MONOTONIC, &now);
	if ((now.tv_sec - last.tv_sec) * 1000000000LL + (now.tv_nsec - last.tv_nsec) > 20000000LL ||
	    (last.tv_sec == 0 && last.tv_nsec == 0)) {
		last = now;
		const char *path = getenv("WALLCLOCK_SHIFT_FILE");
		FILE *f = path ? fopen(path, "re") : NULL;
		char buf[64];
		if (f && fgets(buf, sizeof(buf), f)) {
			m = buf[0] == '=' ? '=' : '+';
			v = strtod(buf[0] == '=' ? buf + 1 : buf, NULL);
		}
		if (f)
			fclose(f);
	}
	*mode = m;
	*value = v;
}

int clock_gettime(clockid_t id, struct timespec *ts)
{
	int rc = real_clock_gettime()(id, ts);
	if (rc != 0 || (id != CLOCK_REALTIME && id != CLOCK_REALTIME_COARSE))
		return rc;
	char m;
	double v;
	shift(&m, &v);
	long long ns = m == '=' ? (long long)(v * 1e9)
				: (long long)ts->tv_sec * 1000000000LL + ts->tv_nsec + (long long)(v * 1e9);
	ts->tv_sec = (time_t)(ns / 1000000000LL);
	ts->tv_nsec = (long)(ns % 1000000000LL);
	return 0;
}

int gettimeofday(struct timeval *tv, void *tz)
{
	struct timespec ts;
	(void)tz;
	if (clock_gettime(CLOCK_REALTIME, &ts) != 0)
		return -1;
	tv->tv_sec = ts.tv_sec;   /* glibc declares tv nonnull */
	tv->tv_usec = ts.tv_nsec / 1000;
	return 0;
}

time_t time(time_t *t)
{
	struct timespec ts;
	clock_gettime(CLOCK_REALTIME, &ts);
	if (t)
		*t = ts.tv_sec;
	return ts.tv_sec;
}

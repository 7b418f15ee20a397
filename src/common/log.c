/* log.c - levelled lines on stderr. When stderr is the journal (systemd sets
 * JOURNAL_STREAM), each line starts with <N> so the journal keeps its level;
 * otherwise a level word is printed for people. */
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <unistd.h>

#include "tofmosaic/common/log.h"

static enum log_level max_level = LOG_LVL_INFO;
static int to_journal = -1;
/* held while a line is written, and while another library's stderr is
 * caught (log_catch_begin .. end), so no line of ours lands in the catch */
static pthread_mutex_t out_lock = PTHREAD_MUTEX_INITIALIZER;

void log_set_level(enum log_level lvl)
{
	max_level = lvl;
}

int log_set_level_name(const char *name)
{
	static const struct { const char *name; enum log_level lvl; } names[] = {
		{ "error", LOG_LVL_ERR }, { "warning", LOG_LVL_WARNING },
		{ "info", LOG_LVL_INFO }, { "debug", LOG_LVL_DEBUG },
	};
	for (size_t i = 0; i < sizeof(names) / sizeof(names[0]); i++)
		if (strcmp(name, names[i].name) == 0) {
			max_level = names[i].lvl;
			return 0;
		}
	return -EINVAL;
}

void log_msg(enum log_level lvl, const char *fmt, ...)
{
	if (lvl > max_level)
		return;
	if (to_journal < 0)
		to_journal = getenv("JOURNAL_STREAM") != NULL;
	char line[1024];
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(line, sizeof(line), fmt, ap);
	va_end(ap);
	pthread_mutex_lock(&out_lock);
	if (to_journal)
		fprintf(stderr, "<%d>%s\n", (int)lvl, line);
	else
		fprintf(stderr, "tofmosaicd: %s%s\n",
			lvl == LOG_LVL_ERR ? "error: " : lvl == LOG_LVL_WARNING ? "warning: " : "", line);
	pthread_mutex_unlock(&out_lock);
}

int log_catch_begin(struct log_catch *lc)
{
	lc->saved = lc->mem = -1;
	pthread_mutex_lock(&out_lock);
	fflush(stderr);
	/* a memory file, not a pipe: a library that writes more than a pipe
	 * holds would block in it with nobody reading */
	int e;
	if ((lc->mem = memfd_create("caught-stderr", MFD_CLOEXEC)) < 0 ||
	    (lc->saved = fcntl(STDERR_FILENO, F_DUPFD_CLOEXEC, 3)) < 0 || dup2(lc->mem, STDERR_FILENO) < 0) {
		e = errno;
		if (lc->saved >= 0)
			close(lc->saved);
		if (lc->mem >= 0)
			close(lc->mem);
		lc->saved = lc->mem = -1;
		pthread_mutex_unlock(&out_lock);
		return -e;
	}
	return 0;
}

size_t log_catch_end(struct log_catch *lc, char *buf, size_t n)
{
	size_t got = 0;
	if (n)
		buf[0] = '\0';
	if (lc->mem < 0)
		return 0;
	fflush(stderr);
	(void)dup2(lc->saved, STDERR_FILENO);
	close(lc->saved);
	pthread_mutex_unlock(&out_lock);
	while (n && got < n - 1) {
		ssize_t r = pread(lc->mem, buf + got, n - 1 - got, (off_t)got);
		if (r < 0 && errno == EINTR)
			continue;
		if (r <= 0)
			break;
		got += (size_t)r;
	}
	if (n)
		buf[got] = '\0';
	close(lc->mem);
	lc->saved = lc->mem = -1;
	return got;
}

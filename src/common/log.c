/* log.c - levelled lines on stderr. When stderr is the journal (systemd sets
 * JOURNAL_STREAM), each line starts with <N> so the journal keeps its level;
 * otherwise a level word is printed for people. */
#include <errno.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/log.h"

static enum log_level max_level = LOG_LVL_INFO;
static int to_journal = -1;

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
	if (to_journal)
		fprintf(stderr, "<%d>%s\n", (int)lvl, line);
	else
		fprintf(stderr, "tofmosaicd: %s%s\n",
			lvl == LOG_LVL_ERR ? "error: " : lvl == LOG_LVL_WARNING ? "warning: " : "", line);
}

/* tmpdir.c - see tmpdir.h. */
#include <ftw.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "tmpdir.h"

static int rm_one(const char *path, const struct stat *st, int flag, struct FTW *ftw)
{
	(void)st;
	(void)flag;
	(void)ftw;
	return remove(path);
}

int tmpdir_setup(void **state)
{
	char tmpl[] = "/tmp/tofmosaic-unit.XXXXXX";
	if (!mkdtemp(tmpl))
		return -1;
	*state = strdup(tmpl);
	return *state ? 0 : -1;
}

int tmpdir_teardown(void **state)
{
	char *dir = *state;
	(void)nftw(dir, rm_one, 16, FTW_DEPTH | FTW_PHYS);
	free(dir);
	return 0;
}

char *tmpdir_pathf(const char *fmt, ...)
{
	static char buf[8][2048];
	static int k;
	char *p = buf[k++ & 7];
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(p, sizeof(buf[0]), fmt, ap);
	va_end(ap);
	return p;
}

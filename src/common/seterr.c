/* seterr.c - an error worded into a caller's buffer (seterr.h). */
#include <stdarg.h>
#include <stdio.h>

#include "common/seterr.h"

void tm_seterr(char *err, size_t errlen, const char *fmt, ...)
{
	if (!err || errlen == 0)
		return;
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(err, errlen, fmt, ap);
	va_end(ap);
}

/* seterr.c - the store's one way to word an error into a caller's buffer
 * (store_private.h), below every file of the store that words one. */
#include <stdarg.h>
#include <stdio.h>

#include "store/store_private.h"

void store_seterr(char *err, size_t errlen, const char *fmt, ...)
{
	if (!err || errlen == 0)
		return;
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(err, errlen, fmt, ap);
	va_end(ap);
}

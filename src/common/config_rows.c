/* config_rows.c - what several rooms' config rows share: the checks of
 * string keys, the reading of a number key, the labels of a line's bias. */
#include <ctype.h>
#include <limits.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/common/config_rows.h"

const char *cfg_check_not_empty(const char *v)
{
	return *v ? NULL : "must not be empty";
}

/* A number as a label prints it: decimal, or hex with 0x (USB ids and
 * MESA serial numbers are written in hex). */
const char *cfg_check_number(const char *v, unsigned long max)
{
	const char *p = v;
	int base = 10;
	if (p[0] == '0' && (p[1] == 'x' || p[1] == 'X')) {
		p += 2;
		base = 16;
	}
	if (!*p)
		return "expected a decimal number or 0x and hex digits";
	for (const char *q = p; *q; q++)
		if (base == 16 ? !isxdigit((unsigned char)*q) : !isdigit((unsigned char)*q))
			return "expected a decimal number or 0x and hex digits";
	while (p[0] == '0' && p[1])
		p++;
	unsigned long x = strlen(p) > 10 ? ULONG_MAX : strtoul(p, NULL, base);
	if (x > max)
		return max == 0xffff ? "out of range: at most 0xffff" : "out of range: at most 0xffffffff";
	return NULL;
}

unsigned long cfg_number(const char *v)
{
	if (v[0] == '0' && (v[1] == 'x' || v[1] == 'X'))
		return strtoul(v + 2, NULL, 16);
	return strtoul(v, NULL, 10);
}

CFG_LABELS(pull_label, [CFG_PULL_NONE] = "none", [CFG_PULL_UP] = "up", [CFG_PULL_DOWN] = "down")

const char *cfg_pull_label(int i)
{
	return pull_label(i);
}

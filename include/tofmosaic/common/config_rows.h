/* config_rows.h - for the files that bring rows of the key table.
 *
 * A room's rows are an array of struct cfg_key ended by { 0 }; the rows of a
 * section sit together, in the order conf/tofmosaic.conf lists them. The
 * parser (config room) takes them from the list in src/config/keys.c: the
 * rows of a camera or turntable backend ride on its ops, so that a backend
 * brings its keys with its file. */
#ifndef TOFMOSAIC_CONFIG_ROWS_H
#define TOFMOSAIC_CONFIG_ROWS_H

#include <stddef.h>

#include "tofmosaic/common/config.h"

/* The offset of a field, and a compile error if its type is not T. */
#define CFG_FIELD(f, T) _Generic(((struct tm_config *)0)->f, T: offsetof(struct tm_config, f))
/* The offset of an enum field, and a compile error if it is not int-sized. */
#define CFG_ENUM_FIELD(f) \
	(offsetof(struct tm_config, f) + 0 * sizeof(char[sizeof(((struct tm_config *)0)->f) == sizeof(int) ? 1 : -1]))
#define CFG_FSIZE(f) sizeof(((struct tm_config *)0)->f)
#define CFG_ROW(sec, key, type, off, def, lo, hi, lab, rel, doc, chk) \
	{ #sec, #key, type, off, CFG_FSIZE(sec.key), def, lo, hi, lab, rel, doc, chk }

#define K_BOOL(sec, key, def, rel, doc) \
	CFG_ROW(sec, key, CFG_BOOL, CFG_FIELD(sec.key, bool), def, 0, 1, NULL, rel, doc, NULL)
#define K_INT(sec, key, def, lo, hi, rel, doc) \
	CFG_ROW(sec, key, CFG_INT, CFG_FIELD(sec.key, int), def, lo, hi, NULL, rel, doc, NULL)
#define K_UINT(sec, key, def, lo, hi, rel, doc) \
	CFG_ROW(sec, key, CFG_UINT, CFG_FIELD(sec.key, unsigned), def, lo, hi, NULL, rel, doc, NULL)
#define K_DBL(sec, key, def, lo, hi, rel, doc) \
	CFG_ROW(sec, key, CFG_DOUBLE, CFG_FIELD(sec.key, double), def, lo, hi, NULL, rel, doc, NULL)
#define K_STR(sec, key, def, rel, doc, chk) \
	CFG_ROW(sec, key, CFG_STRING, CFG_FIELD(sec.key, char *), def, 0, 0, NULL, rel, doc, chk)
/* lab: const char *lab(int i), the label of value i (NULL past the last) */
#define K_ENUM(sec, key, def, lab, rel, doc) \
	CFG_ROW(sec, key, CFG_ENUM, CFG_ENUM_FIELD(sec.key), def, 0, 0, lab, rel, doc, NULL)

#define RELOAD true
#define RESTART false

/* Defines static const char *fn(int i) over a list of labels; write them
 * with designated initializers, [CFG_PULL_UP] = "up", so each stays beside
 * its value. */
#define CFG_LABELS(fn, ...)                                                     \
	static const char *fn(int i)                                            \
	{                                                                       \
		static const char *const l[] = { __VA_ARGS__ };                 \
		return i >= 0 && (size_t)i < sizeof(l) / sizeof(l[0]) ? l[i] : NULL; \
	}

/* Checks several rooms' string keys share: NULL when v is acceptable, else
 * why not. */
const char *cfg_check_not_empty(const char *v);
/* A number as a label prints it: decimal, or 0x and hex, at most max. */
const char *cfg_check_number(const char *v, unsigned long max);

/* The labels of enum cfg_pull, which the GPIO turntable and the panel share. */
const char *cfg_pull_label(int i);

#endif

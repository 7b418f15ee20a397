/* config.h - the configuration's parser, printers and reload (the config
 * room). It sits above the rooms whose rows it walks: every program and
 * test that reads a config file, sets a key or prints them comes here; a
 * module that only reads its values needs tofmosaic/common/config.h. */
#ifndef TOFMOSAIC_CONFIG_CONFIG_H
#define TOFMOSAIC_CONFIG_CONFIG_H

#include <stddef.h>
#include <stdio.h>

#include "tofmosaic/common/config.h"

/* Every room's rows, in the order they are listed and printed: a
 * NULL-terminated list of tables, each ended by a row whose name is NULL
 * (src/config/keys.c). */
const struct cfg_key *const *cfg_tables(void);

/* The rows of all tables, one after the other: how many, and the i-th (NULL
 * past the last). */
size_t cfg_key_count(void);
const struct cfg_key *cfg_key_at(size_t i);

/* Fills cfg with every default. */
void cfg_defaults(struct tm_config *cfg);

/* Parses FILE over the defaults. Returns 0, or -EINVAL (or -errno when the
 * file cannot be read) with a message "FILE:LINE: [section] key: why" in err.
 * Every error in the file is found; err holds the first, and *nerrors (if not
 * NULL) how many there were. cfg is only written on success. */
int cfg_load(struct tm_config *cfg, const char *path, char *err, size_t errlen, int *nerrors);

/* The same over a string (used by the fuzzer and tests); name labels errors. */
int cfg_load_string(struct tm_config *cfg, const char *text, const char *name,
		    char *err, size_t errlen, int *nerrors);

/* cfg_load and cfg_load_string that also hand every error message, in line
 * order, to each (if not NULL), so that a caller can log them all. */
typedef void (*cfg_error_fn)(const char *msg, void *ud);
int cfg_load_each(struct tm_config *cfg, const char *path, cfg_error_fn each, void *ud,
		  char *err, size_t errlen, int *nerrors);
int cfg_load_string_each(struct tm_config *cfg, const char *text, const char *name,
			 cfg_error_fn each, void *ud, char *err, size_t errlen, int *nerrors);

/* Sets one key from text, as a line "key = value" in [section] would.
 * Returns 0 or -EINVAL with a message "[section] key: why" in err (cfg is
 * then unchanged). */
int cfg_set(struct tm_config *cfg, const char *section, const char *name, const char *value,
	    char *err, size_t errlen);

/* cfg_set for the text "SECTION.KEY=VALUE" (the daemon's and the tool's
 * --set). 0 or -EINVAL with the reason in err. */
int cfg_set_assignment(struct tm_config *cfg, const char *assignment, char *err, size_t errlen);

/* Writes every key with its effective value, grouped by section, as a valid
 * config file. */
void cfg_print(const struct tm_config *cfg, FILE *out);

/* The same with a header and, above every key, a comment line with its doc,
 * its range or choices and whether a reload changes it. conf/tofmosaic.conf
 * is this output for cfg_defaults(); a unit test keeps them identical. */
void cfg_print_documented(const struct tm_config *cfg, FILE *out);

/* The key [section] name, or NULL. */
const struct cfg_key *cfg_find(const char *section, const char *name);

/* The label of the enum key [section] name's value in cfg, as the file
 * would spell it; NULL when there is no such enum key. */
const char *cfg_label(const struct tm_config *cfg, const char *section, const char *name);

/* For a reload: copies into *running the keys that may change while running;
 * for every non-reloadable key that differs, calls warn (if not NULL) with
 * "[section] key" and leaves the running value. Returns how many keys
 * needed a restart. */
int cfg_apply_reload(struct tm_config *running, const struct tm_config *next,
		     void (*warn)(const char *section, const char *name, void *ud), void *ud);

#endif

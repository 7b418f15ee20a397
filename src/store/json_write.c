/* json_write.c - every JSON file of a scan leaves through here: the same
 * layout, the same exact reals, the same atomic write. */
#include <errno.h>
#include <jansson.h>
#include <stdbool.h>
#include <stdlib.h>
#include <string.h>

#include "store/store_private.h"
#include "tofmosaic/store/store.h"

/* Pretty text with the fewest significant digits (15, 16 or 17, one choice
 * for the whole file) that read back to the same values, so that 250.0 and
 * -0.85 stay readable and nothing is lost. */
static char *dump(const json_t *root)
{
	for (int prec = 15;; prec++) {
		char *s = json_dumps(root, JSON_INDENT(2) | JSON_REAL_PRECISION(prec));
		if (!s || prec == 17)
			return s;
		json_t *back = json_loads(s, 0, NULL);
		bool same = back && json_equal(root, back);
		json_decref(back);
		if (same)
			return s;
		free(s);
	}
}

int store_write_json(const char *path, const json_t *root, bool do_fsync, char *err, size_t errlen)
{
	char *text = root ? dump(root) : NULL;
	size_t len = text ? strlen(text) : 0;
	char *full = text ? realloc(text, len + 2) : NULL;
	if (!full) {
		free(text);
		tm_seterr(err, errlen, "%s: out of memory", path);
		return -ENOMEM;
	}
	full[len++] = '\n';
	full[len] = '\0';
	int r = store_write_atomic(path, full, len, do_fsync);
	free(full);
	if (r < 0)
		tm_seterr(err, errlen, "%s: %s", path, strerror(-r));
	return r;
}

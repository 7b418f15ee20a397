/* fuzz_scan_json.c - scan_parse_json on arbitrary bytes.
 *
 * Beyond "does not crash": whatever the parser accepts must hold the
 * promises readers rely on (counts in range, unique indices, NUL-terminated
 * relative paths without ".."), checked here so the fuzzer finds a breach. */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/store/store.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static void check_path(const char *p, size_t field)
{
	size_t n = strnlen(p, field);
	if (n == field)
		abort(); /* not NUL-terminated */
	if (n == 0 || p[0] == '/')
		abort();
	for (const char *s = p; (s = strstr(s, "..")); s++)
		if ((s == p || s[-1] == '/') && (s[2] == '\0' || s[2] == '/'))
			abort();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	struct scan s;
	char err[512];
	int r = scan_parse_json((const char *)data, size, "fuzz", &s, err, sizeof(err));
	if (r == 0) {
		if (s.nframes < 0 || s.nframes > SCAN_MAX_FRAMES || (s.nframes > 0 && !s.frames))
			abort();
		if (s.intr.width < 1 || s.intr.width > 4096 || s.intr.height < 1 || s.intr.height > 4096)
			abort();
		if (!(s.intr.fx > 0) || !(s.intr.fy > 0))
			abort();
		for (int i = 0; i < s.nframes; i++) {
			const struct scan_frame_entry *e = &s.frames[i];
			if (e->index < 0)
				abort();
			check_path(e->depth, sizeof(e->depth));
			check_path(e->amplitude, sizeof(e->amplitude));
			if (e->confidence[0])
				check_path(e->confidence, sizeof(e->confidence));
			for (int j = 0; j < i && s.nframes <= 64; j++)
				if (s.frames[j].index == e->index)
					abort();
		}
	} else if (s.nframes != 0 || s.frames || strnlen(err, sizeof(err)) == 0) {
		abort(); /* a refusal leaves nothing behind and says why */
	}
	scan_free_contents(&s);
	return 0;
}

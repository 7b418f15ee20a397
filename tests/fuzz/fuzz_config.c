/* fuzz_config.c - cfg_load_string on arbitrary bytes. Beyond not crashing,
 * it checks what the parser promises: success means no errors and a config
 * that cfg_print writes and cfg_load_string reads back byte for byte;
 * failure means a message and a count, and an untouched config. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/config/config.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	char *text = malloc(size + 1);
	if (!text)
		return 0;
	memcpy(text, data, size);
	text[size] = '\0';

	struct tm_config cfg, before;
	cfg_defaults(&cfg);
	cfg.scan.stops = -1;	/* no file can set this: it shows whether cfg was written */
	memcpy(&before, &cfg, sizeof(cfg));
	char err[512];
	int n = -1;
	int rc = cfg_load_string(&cfg, text, "fuzz", err, sizeof(err), &n);
	free(text);
	if (rc == 0) {
		if (n != 0 || err[0])
			abort();
		char *out = NULL;
		size_t len = 0;
		FILE *f = open_memstream(&out, &len);
		if (!f)
			return 0;
		cfg_print(&cfg, f);
		fclose(f);
		struct tm_config back;
		cfg_defaults(&back);
		if (cfg_load_string(&back, out, "printed", err, sizeof(err), &n) != 0 ||
		    memcmp(&back, &cfg, sizeof(cfg)) != 0)
			abort();
		free(out);
	} else {
		if (n < 1 || strncmp(err, "fuzz", 4) != 0 || memcmp(&cfg, &before, sizeof(cfg)) != 0)
			abort();
	}
	return 0;
}

/* fuzz_gpio.c - what the GPIO seam parses from outside: chip specs and
 * line specs from the config, and the fake chip's command language (its
 * control file). The first line of the input is a chip spec, the second a
 * line spec, the rest commands for a fake chip whose line 5 watches both
 * edges and whose line 6 is an output. Beyond not crashing: a spec that
 * parses has a kind and a name, a command that fails says why, and every
 * edge a command makes is read back from the line's fd. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/common/gpio.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	char *text = malloc(size + 1);
	if (!text)
		return 0;
	memcpy(text, data, size);
	text[size] = '\0';
	char *save = NULL, *spec = strtok_r(text, "\n", &save), *line = spec ? strtok_r(NULL, "\n", &save) : NULL;

	char kind = 0, name[128], ctl[256], err[512];
	unsigned num = 0;
	if (spec) {
		err[0] = '\0';
		int rc = gpio_parse_chip_spec(spec, &kind, &num, name, sizeof(name), ctl, sizeof(ctl), err, sizeof(err));
		if (rc == 0 && (!strchr("fpnl", kind) || !name[0]))
			abort();
		if (rc < 0 && !err[0])
			abort();
	}
	unsigned off;
	if (line && gpio_parse_offset(line, &off) == 0 && off >= 1024)
		abort();

	struct gpio_chip *c = gpio_chip_open("fake:fuzz", err, sizeof(err));
	if (!c)
		abort();
	struct gpio_line_config in = { .line = "GPIO5", .dir = GPIO_INPUT, .edge = GPIO_EDGE_BOTH };
	struct gpio_line_config out = { .line = "6", .dir = GPIO_OUTPUT };
	struct gpio_line *button = gpio_line_request(c, &in, err, sizeof(err));
	struct gpio_line *led = gpio_line_request(c, &out, err, sizeof(err));
	if (!button || !led)
		abort();
	if (line) {
		struct gpio_line_config any = { .line = line, .dir = GPIO_INPUT };
		struct gpio_line *l = gpio_line_request(c, &any, err, sizeof(err));
		if (!l && !err[0])
			abort();
		gpio_line_release(l);
	}
	for (char *cmd = strtok_r(NULL, "\n", &save); cmd; cmd = strtok_r(NULL, "\n", &save)) {
		int before = gpio_line_get(button), ms = -1;
		err[0] = '\0';
		if (gpio_fake_command(c, cmd, &ms, err, sizeof(err)) < 0) {
			if (!err[0])
				abort();
			continue;
		}
		if (ms < 0 || ms > 1023)
			abort();
		int after = gpio_line_get(button);
		struct gpio_event ev;
		int got = gpio_line_read_event(button, &ev);
		if ((after != before) != (got == 1) || (got == 1 && ev.rising != (after == 1)))
			abort();
	}
	gpio_line_release(led);
	gpio_line_release(button);
	gpio_chip_close(c);
	free(text);
	return 0;
}

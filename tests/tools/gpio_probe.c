/* gpio_probe - the GPIO seam from the command line, for the build check of
 * each libgpiod API and for a look at a real board:
 *
 *   gpio_probe                  print which implementation this build has
 *   gpio_probe CHIP [LINE...]   open CHIP (path, name, number, label or
 *                               fake:NAME), print its name, label and line
 *                               count, request each LINE as an input and
 *                               print its value
 *
 * Exit status 0 when everything opened, 1 with the seam's message when not. */
#include <stdio.h>

#include "tofmosaic/common/gpio.h"

int main(int argc, char **argv)
{
	char err[512];
	printf("implementation: %s\n", gpio_implementation());
	if (argc < 2)
		return 0;
	struct gpio_chip *c = gpio_chip_open(argv[1], err, sizeof(err));
	if (!c) {
		printf("error: %s\n", err);
		return 1;
	}
	printf("chip: %s label %s, %u lines\n", gpio_chip_name(c), gpio_chip_label(c), gpio_chip_num_lines(c));
	int status = 0;
	for (int i = 2; i < argc; i++) {
		struct gpio_line_config lc = { .line = argv[i], .dir = GPIO_INPUT, .consumer = "gpio_probe" };
		struct gpio_line *l = gpio_line_request(c, &lc, err, sizeof(err));
		if (!l) {
			printf("error: %s\n", err);
			status = 1;
			continue;
		}
		printf("line %s (offset %u): %d\n", argv[i], gpio_line_offset(l), gpio_line_get(l));
		gpio_line_release(l);
	}
	gpio_chip_close(c);
	return status;
}

/* gpio_spec.c - chip and line specs as the config writes them, parsed
 * (include/tofmosaic/common/gpio.h): pure text, no chip opened. Below both the seam
 * (gpio.c) and the fake chip (gpio_fake.c), which use it. */
#include <ctype.h>
#include <errno.h>
#include <stdbool.h>
#include <stdio.h>
#include <string.h>

#include "common/gpio_private.h"
#include "tofmosaic/common/gpio.h"

int gpio_parse_offset(const char *line, unsigned *offset)
{
	if (!line || !isdigit((unsigned char)line[0]))
		return -EINVAL;
	unsigned v = 0;
	for (const char *p = line; *p; p++) {
		if (!isdigit((unsigned char)*p))
			return -EINVAL;
		v = v * 10 + (unsigned)(*p - '0');
		if (v >= 1024)
			return -EINVAL;
	}
	*offset = v;
	return 0;
}

bool gpio_spec_printable(const char *s)
{
	for (; *s; s++)
		if ((unsigned char)*s < 0x20 || (unsigned char)*s >= 0x7f)
			return false;
	return true;
}

int gpio_parse_chip_spec(const char *spec, char *kind, unsigned *num, char *name, size_t namelen,
			 char *ctl, size_t ctllen, char *err, size_t errlen)
{
	ctl[0] = name[0] = '\0';
	if (!spec || !*spec) {
		snprintf(err, errlen, "no GPIO chip given");
		return -EINVAL;
	}
	size_t len = strlen(spec);
	if (len >= namelen || len >= 128 || !gpio_spec_printable(spec)) {
		snprintf(err, errlen, "GPIO chip spec is too long or holds control characters");
		return -EINVAL;
	}
	if (strncmp(spec, "fake:", 5) == 0) {
		const char *n = spec + 5, *colon = strchr(n, ':');
		size_t nl = colon ? (size_t)(colon - n) : strlen(n);
		if (nl == 0) {
			snprintf(err, errlen, "GPIO chip '%s': the fake chip needs a name (fake:NAME)", spec);
			return -EINVAL;
		}
		for (size_t i = 0; i < nl; i++)
			if (!isalnum((unsigned char)n[i]) && n[i] != '_' && n[i] != '-') {
				snprintf(err, errlen, "GPIO chip '%s': a fake chip's name has only letters, digits, '_' and '-'",
					 spec);
				return -EINVAL;
			}
		if (colon && (!colon[1] || strlen(colon + 1) >= ctllen)) {
			snprintf(err, errlen, "GPIO chip '%s': expected fake:NAME:CONTROL_FILE", spec);
			return -EINVAL;
		}
		memcpy(name, n, nl);
		name[nl] = '\0';
		if (colon)
			snprintf(ctl, ctllen, "%s", colon + 1);
		*kind = 'f';
		return 0;
	}
	snprintf(name, namelen, "%s", spec);
	if (spec[0] == '/') {
		*kind = 'p';
		return 0;
	}
	if (gpio_parse_offset(spec, num) == 0) {
		*kind = 'n';
		return 0;
	}
	if (isdigit((unsigned char)spec[0]) && strspn(spec, "0123456789") == len) {
		snprintf(err, errlen, "GPIO chip '%s': no chip has so high a number", spec);
		return -EINVAL;
	}
	if (strchr(spec, '/')) {
		snprintf(err, errlen, "GPIO chip '%s': a path must start with '/'", spec);
		return -EINVAL;
	}
	*kind = 'l';
	return 0;
}

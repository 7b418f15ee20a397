/* health.c - each part's health, in the order they first reported
 * (health.h). */
#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "daemon/health.h"

int health_report(struct health *h, const char *name, enum bus_health health, const char *fmt, ...)
{
	int i = 0;
	/* a name is kept cut to its field: compared as kept */
	while (i < h->n && strncmp(h->part[i].name, name, sizeof(h->part[i].name) - 1) != 0)
		i++;
	if (i == BUS_MAX_PARTS)
		return -ENOSPC;
	if (i == h->n)
		h->n++;
	snprintf(h->part[i].name, sizeof(h->part[i].name), "%s", name);
	h->part[i].health = health;
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(h->part[i].detail, sizeof(h->part[i].detail), fmt, ap);
	va_end(ap);
	return 0;
}

int health_parts(const struct health *h, struct bus_part *out, int max)
{
	int n = h->n < max ? h->n : max;
	for (int i = 0; i < n; i++) {
		out[i] = (struct bus_part){ .name = h->part[i].name, .health = h->part[i].health };
		snprintf(out[i].detail, sizeof(out[i].detail), "%s", h->part[i].detail);
	}
	return n;
}

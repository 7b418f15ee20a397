/* gpio_gpiod1.c - the GPIO seam over libgpiod 1.6 (the v1 API, Debian 12):
 * one gpiod_line_request() per line. The v1 API has no kernel debounce, so
 * lines report kernel_debounce false and the caller debounces. Built when
 * the Makefile found libgpiod < 2 (TM_LIBGPIOD_API == 1). */
#include "common/gpio_private.h"

#if defined(TM_LIBGPIOD_API) && TM_LIBGPIOD_API == 1

#include <errno.h>
#include <stdio.h>
#include <string.h>
#include <time.h>
#include <gpiod.h>

static int v1_chip_open(struct gpio_chip *c, const char *path)
{
	struct gpiod_chip *g = gpiod_chip_open(path);
	if (!g)
		return errno ? -errno : -EIO;
	c->impl = g;
	snprintf(c->name, sizeof(c->name), "%s", gpiod_chip_name(g));
	snprintf(c->label, sizeof(c->label), "%s", gpiod_chip_label(g));
	c->nlines = gpiod_chip_num_lines(g);
	return 0;
}

static void v1_chip_close(struct gpio_chip *c)
{
	gpiod_chip_close(c->impl);
	c->impl = NULL;
}

static int v1_find_line(struct gpio_chip *c, const char *name)
{
	errno = 0;
	struct gpiod_line *line = gpiod_chip_find_line(c->impl, name);
	if (!line)
		return errno && errno != ENOENT ? -errno : -ENOENT;
	return (int)gpiod_line_offset(line);
}

static int v1_request(struct gpio_line *l, const struct gpio_line_config *lc)
{
	struct gpiod_line *line = gpiod_chip_get_line(l->chip->impl, l->offset);
	if (!line)
		return errno ? -errno : -EIO;
	struct gpiod_line_request_config rc = { .consumer = lc->consumer ? lc->consumer : "tofmosaic" };
	if (lc->dir == GPIO_OUTPUT)
		rc.request_type = GPIOD_LINE_REQUEST_DIRECTION_OUTPUT;
	else if (lc->edge == GPIO_EDGE_RISING)
		rc.request_type = GPIOD_LINE_REQUEST_EVENT_RISING_EDGE;
	else if (lc->edge == GPIO_EDGE_FALLING)
		rc.request_type = GPIOD_LINE_REQUEST_EVENT_FALLING_EDGE;
	else if (lc->edge == GPIO_EDGE_BOTH)
		rc.request_type = GPIOD_LINE_REQUEST_EVENT_BOTH_EDGES;
	else
		rc.request_type = GPIOD_LINE_REQUEST_DIRECTION_INPUT;
	if (lc->active_low)
		rc.flags |= GPIOD_LINE_REQUEST_FLAG_ACTIVE_LOW;
	switch (lc->bias) {
	case GPIO_BIAS_DISABLE: rc.flags |= GPIOD_LINE_REQUEST_FLAG_BIAS_DISABLE; break;
	case GPIO_BIAS_PULL_UP: rc.flags |= GPIOD_LINE_REQUEST_FLAG_BIAS_PULL_UP; break;
	case GPIO_BIAS_PULL_DOWN: rc.flags |= GPIOD_LINE_REQUEST_FLAG_BIAS_PULL_DOWN; break;
	case GPIO_BIAS_AS_IS: break;
	}
	if (gpiod_line_request(line, &rc, lc->initial ? 1 : 0) < 0)
		return errno ? -errno : -EIO;
	l->impl = line;
	l->kernel_debounce = false;
	if (lc->dir == GPIO_INPUT && lc->edge != GPIO_EDGE_NONE)
		l->fd = gpiod_line_event_get_fd(line);
	return 0;
}

static void v1_release(struct gpio_line *l)
{
	gpiod_line_release(l->impl);
}

static int v1_set(struct gpio_line *l, int value)
{
	return gpiod_line_set_value(l->impl, value) < 0 ? -errno : 0;
}

static int v1_get(struct gpio_line *l)
{
	int v = gpiod_line_get_value(l->impl);
	return v < 0 ? -errno : v;
}

static int v1_read_event(struct gpio_line *l, struct gpio_event *ev)
{
	/* a zero timeout: only say whether one is pending, never block */
	struct timespec zero = { 0, 0 };
	int rc = gpiod_line_event_wait(l->impl, &zero);
	if (rc <= 0)
		return rc < 0 ? -errno : 0;
	struct gpiod_line_event e;
	if (gpiod_line_event_read(l->impl, &e) < 0)
		return -errno;
	ev->rising = e.event_type == GPIOD_LINE_EVENT_RISING_EDGE;
	/* the kernel stamps v1 events with CLOCK_MONOTONIC since Linux 5.7 */
	ev->t_ns = (int64_t)e.ts.tv_sec * 1000000000 + e.ts.tv_nsec;
	return 1;
}

const struct gpio_ops gpio_gpiod_ops = {
	.name = "libgpiod 1.6 (v1 API)",
	.chip_open = v1_chip_open,
	.chip_close = v1_chip_close,
	.find_line = v1_find_line,
	.request = v1_request,
	.release = v1_release,
	.set = v1_set,
	.get = v1_get,
	.read_event = v1_read_event,
};

#endif

/* gpio_gpiod2.c - the GPIO seam over libgpiod 2.x (the request API,
 * Debian 13): one gpiod_line_request of one line per gpio_line. Debounce
 * goes to the kernel (gpiod_line_settings_set_debounce_period_us), which
 * does it in hardware or in gpiolib's own software debouncer; the line info
 * after the request says whether it took. Built when the Makefile found
 * libgpiod >= 2 (TM_LIBGPIOD_API == 2). */
#include "common/gpio_private.h"

#if defined(TM_LIBGPIOD_API) && TM_LIBGPIOD_API == 2

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <gpiod.h>

struct v2_line {
	struct gpiod_line_request *req;
	struct gpiod_edge_event_buffer *events;
};

static int v2_chip_open(struct gpio_chip *c, const char *path)
{
	struct gpiod_chip *g = gpiod_chip_open(path);
	if (!g)
		return errno ? -errno : -EIO;
	struct gpiod_chip_info *info = gpiod_chip_get_info(g);
	if (!info) {
		int rc = errno ? -errno : -EIO;
		gpiod_chip_close(g);
		return rc;
	}
	c->impl = g;
	snprintf(c->name, sizeof(c->name), "%s", gpiod_chip_info_get_name(info));
	snprintf(c->label, sizeof(c->label), "%s", gpiod_chip_info_get_label(info));
	c->nlines = (unsigned)gpiod_chip_info_get_num_lines(info);
	gpiod_chip_info_free(info);
	return 0;
}

static void v2_chip_close(struct gpio_chip *c)
{
	gpiod_chip_close(c->impl);
	c->impl = NULL;
}

static int v2_find_line(struct gpio_chip *c, const char *name)
{
	errno = 0;
	int off = gpiod_chip_get_line_offset_from_name(c->impl, name);
	if (off < 0)
		return errno && errno != ENOENT ? -errno : -ENOENT;
	return off;
}

static int v2_request(struct gpio_line *l, const struct gpio_line_config *lc)
{
	int rc = -ENOMEM;
	struct v2_line *v = calloc(1, sizeof(*v));
	struct gpiod_line_settings *s = gpiod_line_settings_new();
	struct gpiod_line_config *cfg = gpiod_line_config_new();
	struct gpiod_request_config *req = gpiod_request_config_new();
	if (!v || !s || !cfg || !req)
		goto out;
	if (lc->dir == GPIO_OUTPUT) {
		gpiod_line_settings_set_direction(s, GPIOD_LINE_DIRECTION_OUTPUT);
		gpiod_line_settings_set_output_value(s, lc->initial ? GPIOD_LINE_VALUE_ACTIVE
							    : GPIOD_LINE_VALUE_INACTIVE);
	} else {
		static const enum gpiod_line_edge edges[] = {
			[GPIO_EDGE_NONE] = GPIOD_LINE_EDGE_NONE, [GPIO_EDGE_RISING] = GPIOD_LINE_EDGE_RISING,
			[GPIO_EDGE_FALLING] = GPIOD_LINE_EDGE_FALLING, [GPIO_EDGE_BOTH] = GPIOD_LINE_EDGE_BOTH,
		};
		gpiod_line_settings_set_direction(s, GPIOD_LINE_DIRECTION_INPUT);
		gpiod_line_settings_set_edge_detection(s, edges[lc->edge]);
		if (lc->edge != GPIO_EDGE_NONE) {
			gpiod_line_settings_set_event_clock(s, GPIOD_LINE_CLOCK_MONOTONIC);
			if (lc->debounce_us)
				gpiod_line_settings_set_debounce_period_us(s, lc->debounce_us);
		}
	}
	static const enum gpiod_line_bias biases[] = {
		[GPIO_BIAS_AS_IS] = GPIOD_LINE_BIAS_AS_IS, [GPIO_BIAS_DISABLE] = GPIOD_LINE_BIAS_DISABLED,
		[GPIO_BIAS_PULL_UP] = GPIOD_LINE_BIAS_PULL_UP, [GPIO_BIAS_PULL_DOWN] = GPIOD_LINE_BIAS_PULL_DOWN,
	};
	gpiod_line_settings_set_bias(s, biases[lc->bias]);
	gpiod_line_settings_set_active_low(s, lc->active_low);
	unsigned off = l->offset;
	if (gpiod_line_config_add_line_settings(cfg, &off, 1, s) < 0)
		goto err;
	gpiod_request_config_set_consumer(req, lc->consumer ? lc->consumer : "tofmosaic");
	v->req = gpiod_chip_request_lines(l->chip->impl, req, cfg);
	if (!v->req)
		goto err;
	if (lc->dir == GPIO_INPUT && lc->edge != GPIO_EDGE_NONE) {
		if (!(v->events = gpiod_edge_event_buffer_new(1)))
			goto err;
		l->fd = gpiod_line_request_get_fd(v->req);
		if (lc->debounce_us) {
			struct gpiod_line_info *info = gpiod_chip_get_line_info(l->chip->impl, off);
			l->kernel_debounce = info && gpiod_line_info_is_debounced(info);
			gpiod_line_info_free(info);
		}
	}
	l->impl = v;
	v = NULL;
	rc = 0;
	goto out;
err:
	rc = errno ? -errno : -EIO;
out:
	if (v) {
		if (v->req)
			gpiod_line_request_release(v->req);
		free(v);
	}
	gpiod_request_config_free(req);
	gpiod_line_config_free(cfg);
	gpiod_line_settings_free(s);
	return rc;
}

static void v2_release(struct gpio_line *l)
{
	struct v2_line *v = l->impl;
	gpiod_edge_event_buffer_free(v->events);
	gpiod_line_request_release(v->req);
	free(v);
}

static int v2_set(struct gpio_line *l, int value)
{
	struct v2_line *v = l->impl;
	return gpiod_line_request_set_value(v->req, l->offset, value ? GPIOD_LINE_VALUE_ACTIVE
								     : GPIOD_LINE_VALUE_INACTIVE) < 0 ? -errno : 0;
}

static int v2_get(struct gpio_line *l)
{
	struct v2_line *v = l->impl;
	enum gpiod_line_value val = gpiod_line_request_get_value(v->req, l->offset);
	return val == GPIOD_LINE_VALUE_ERROR ? -errno : val == GPIOD_LINE_VALUE_ACTIVE;
}

static int v2_read_event(struct gpio_line *l, struct gpio_event *ev)
{
	struct v2_line *v = l->impl;
	int rc = gpiod_line_request_wait_edge_events(v->req, 0);
	if (rc <= 0)
		return rc < 0 ? -errno : 0;
	if (gpiod_line_request_read_edge_events(v->req, v->events, 1) < 1)
		return errno ? -errno : -EIO;
	struct gpiod_edge_event *e = gpiod_edge_event_buffer_get_event(v->events, 0);
	ev->rising = gpiod_edge_event_get_event_type(e) == GPIOD_EDGE_EVENT_RISING_EDGE;
	ev->t_ns = (int64_t)gpiod_edge_event_get_timestamp_ns(e);
	return 1;
}

const struct gpio_ops gpio_gpiod_ops = {
	.name = "libgpiod 2.x (request API)",
	.chip_open = v2_chip_open,
	.chip_close = v2_chip_close,
	.find_line = v2_find_line,
	.request = v2_request,
	.release = v2_release,
	.set = v2_set,
	.get = v2_get,
	.read_event = v2_read_event,
};

#endif

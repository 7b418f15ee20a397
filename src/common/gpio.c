/* gpio.c - the GPIO seam: resolves chip and line specs, checks arguments
 * and words every error so that the operator can act on it (which chip,
 * which line, what this machine has, what to do about permissions). The
 * libraries are behind gpio_private.h. */
#include <ctype.h>
#include <dirent.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "common/gpio_private.h"

#define PERM_HINT "add the user to the 'gpio' group (or give it /dev/gpiochip* by a udev rule)"

const char *gpio_implementation(void)
{
	return gpio_gpiod_ops.name;
}

/* "gpiochip0 'pinctrl-bcm2711', gpiochip1 (no access)" for messages; the
 * count of chips that could not be opened for lack of permission. */
static int list_chips(char *buf, size_t n)
{
	int denied = 0, count = 0;
	size_t used = 0;
	buf[0] = '\0';
	DIR *d = opendir("/dev");
	if (!d)
		return 0;
	struct dirent *e;
	while ((e = readdir(d)) && used + 1 < n) {
		if (strncmp(e->d_name, "gpiochip", 8) != 0)
			continue;
		char path[300], what[80];
		snprintf(path, sizeof(path), "/dev/%s", e->d_name);
		struct gpio_chip probe = { .ops = &gpio_gpiod_ops };
		int rc = gpio_gpiod_ops.chip_open ? gpio_gpiod_ops.chip_open(&probe, path) : -ENOTSUP;
		if (rc == 0) {
			snprintf(what, sizeof(what), "'%s'", probe.label);
			gpio_gpiod_ops.chip_close(&probe);
		} else {
			if (rc == -EACCES || rc == -EPERM)
				denied++;
			snprintf(what, sizeof(what), "(%s)", strerror(-rc));
		}
		int w = snprintf(buf + used, n - used, "%s%s %s", count ? ", " : "", e->d_name, what);
		if (w > 0)
			used += (size_t)w < n - used ? (size_t)w : n - used - 1;
		count++;
	}
	closedir(d);
	if (!count)
		snprintf(buf, n, "this machine has no GPIO chips in /dev");
	return denied;
}

static void open_error(const char *spec, const char *path, int rc, char *err, size_t errlen)
{
	char chips[400];
	int denied = list_chips(chips, sizeof(chips));
	if (rc == -EACCES || rc == -EPERM)
		snprintf(err, errlen, "GPIO chip '%s': %s: permission denied; %s", spec, path, PERM_HINT);
	else if (rc == -ENOENT && path)
		snprintf(err, errlen, "GPIO chip '%s': %s does not exist (%s)", spec, path, chips);
	else if (rc == -ENOENT)
		snprintf(err, errlen, "GPIO chip '%s': no chip has that name or label (%s)%s%s", spec, chips,
			 denied ? "; some chips could not be read: " : "", denied ? PERM_HINT : "");
	else if (rc == -ENOTTY || rc == -EINVAL || rc == -ENODEV)
		snprintf(err, errlen, "GPIO chip '%s': %s is not a GPIO character device (%s)", spec, path,
			 strerror(-rc));
	else
		snprintf(err, errlen, "GPIO chip '%s': %s: %s", spec, path ? path : "open", strerror(-rc));
}

/* A chip by label: the first /dev/gpiochip* whose label is label. */
static int open_by_label(struct gpio_chip *c, const char *label)
{
	DIR *d = opendir("/dev");
	if (!d)
		return -errno;
	int rc = -ENOENT;
	struct dirent *e;
	while ((e = readdir(d))) {
		if (strncmp(e->d_name, "gpiochip", 8) != 0)
			continue;
		char path[300];
		snprintf(path, sizeof(path), "/dev/%s", e->d_name);
		if (c->ops->chip_open(c, path) < 0)
			continue;
		if (strcmp(c->label, label) == 0) {
			rc = 0;
			break;
		}
		c->ops->chip_close(c);
	}
	closedir(d);
	return rc;
}

struct gpio_chip *gpio_chip_open(const char *spec, char *err, size_t errlen)
{
	char kind = 0, name[128], ctl[256], path[160];
	unsigned num = 0;
	int rc = gpio_parse_chip_spec(spec, &kind, &num, name, sizeof(name), ctl, sizeof(ctl), err, errlen);
	if (rc < 0) {
		errno = -rc;
		return NULL;
	}
	struct gpio_chip *c = calloc(1, sizeof(*c));
	if (!c) {
		snprintf(err, errlen, "GPIO chip '%s': out of memory", spec);
		return NULL;
	}
	snprintf(c->spec, sizeof(c->spec), "%s", spec);
	c->ops = kind == 'f' ? &gpio_fake_ops : &gpio_gpiod_ops;
	if (!c->ops->chip_open) {
		snprintf(err, errlen, "GPIO chip '%s': this build has no libgpiod; only fake:NAME chips work", spec);
		rc = -ENOTSUP;
		goto fail;
	}
	const char *used = path;
	switch (kind) {
	case 'f':
		used = name;
		break;
	case 'p':
		used = spec;
		break;
	case 'n':
		snprintf(path, sizeof(path), "/dev/gpiochip%u", num);
		break;
	default:
		snprintf(path, sizeof(path), "/dev/%s", name);
		if (strncmp(name, "gpiochip", 8) != 0 || access(path, F_OK) != 0) {
			rc = open_by_label(c, name);
			if (rc < 0) {
				open_error(spec, NULL, rc, err, errlen);
				goto fail;
			}
			return c;
		}
	}
	rc = c->ops->chip_open(c, used);
	if (rc < 0) {
		open_error(spec, used, rc, err, errlen);
		goto fail;
	}
	if (kind == 'f' && ctl[0] && (rc = gpio_fake_attach_control(c, ctl)) < 0) {
		snprintf(err, errlen, "GPIO chip '%s': control file %s: %s", spec, ctl, strerror(-rc));
		c->ops->chip_close(c);
		goto fail;
	}
	return c;
fail:
	free(c);
	errno = -rc;
	return NULL;
}

void gpio_chip_close(struct gpio_chip *c)
{
	if (!c)
		return;
	c->ops->chip_close(c);
	free(c);
}

const char *gpio_chip_name(const struct gpio_chip *c)
{
	return c->name;
}

const char *gpio_chip_label(const struct gpio_chip *c)
{
	return c->label;
}

unsigned gpio_chip_num_lines(const struct gpio_chip *c)
{
	return c->nlines;
}

bool gpio_chip_is_fake(const struct gpio_chip *c)
{
	return c && c->ops == &gpio_fake_ops;
}

struct gpio_line *gpio_line_request(struct gpio_chip *c, const struct gpio_line_config *lc,
				    char *err, size_t errlen)
{
	const char *spec = lc->line ? lc->line : "";
	char chip[128];
	snprintf(chip, sizeof(chip), "%s [%s]", c->name, c->label);
	struct gpio_line *l = calloc(1, sizeof(*l));
	int rc;
	if (!l) {
		snprintf(err, errlen, "GPIO line '%s' on %s: out of memory", spec, chip);
		return NULL;
	}
	l->chip = c;
	l->fd = -1;
	snprintf(l->desc, sizeof(l->desc), "%s:%s", c->spec, spec);
	if (!*spec || !gpio_spec_printable(spec) || strlen(spec) > 63) {
		snprintf(err, errlen, "GPIO line on %s: expected an offset or a line name", chip);
		rc = -EINVAL;
		goto fail;
	}
	if (gpio_parse_offset(spec, &l->offset) == 0) {
		if (l->offset >= c->nlines) {
			snprintf(err, errlen, "GPIO line %u on %s: the chip has only %u lines (0..%u)", l->offset,
				 chip, c->nlines, c->nlines ? c->nlines - 1 : 0);
			rc = -ENOENT;
			goto fail;
		}
	} else {
		rc = c->ops->find_line(c, spec);
		if (rc < 0) {
			if (rc == -ENOENT)
				snprintf(err, errlen, "GPIO line '%s' on %s: no line has that name (gpioinfo %s lists them)",
					 spec, chip, c->name);
			else
				snprintf(err, errlen, "GPIO line '%s' on %s: %s", spec, chip, strerror(-rc));
			goto fail;
		}
		l->offset = (unsigned)rc;
	}
	rc = c->ops->request(l, lc);
	if (rc < 0) {
		const char *why = strerror(-rc);
		if (rc == -EBUSY)
			why = "in use by another consumer (gpioinfo shows which)";
		else if (rc == -EACCES || rc == -EPERM)
			why = "permission denied; " PERM_HINT;
		snprintf(err, errlen, "GPIO line '%s' (offset %u) on %s: %s", spec, l->offset, chip, why);
		goto fail;
	}
	return l;
fail:
	free(l);
	errno = -rc;
	return NULL;
}

void gpio_line_release(struct gpio_line *l)
{
	if (!l)
		return;
	l->chip->ops->release(l);
	free(l);
}

int gpio_line_set(struct gpio_line *l, int value)
{
	return l->chip->ops->set(l, value ? 1 : 0);
}

int gpio_line_get(struct gpio_line *l)
{
	return l->chip->ops->get(l);
}

int gpio_line_fd(const struct gpio_line *l)
{
	return l->fd;
}

int gpio_line_read_event(struct gpio_line *l, struct gpio_event *ev)
{
	if (l->fd < 0)
		return -EINVAL;
	return l->chip->ops->read_event(l, ev);
}

bool gpio_line_kernel_debounced(const struct gpio_line *l)
{
	return l->kernel_debounce;
}

unsigned gpio_line_offset(const struct gpio_line *l)
{
	return l->offset;
}

const char *gpio_line_describe(const struct gpio_line *l)
{
	return l->desc;
}

#ifndef TM_LIBGPIOD_API
/* A build without libgpiod: only the fake chip opens. */
const struct gpio_ops gpio_gpiod_ops = { .name = "no libgpiod (fake chips only)" };
#endif

enum gpio_bias gpio_bias_of(enum cfg_pull pull)
{
	return pull == CFG_PULL_UP ? GPIO_BIAS_PULL_UP : pull == CFG_PULL_DOWN ? GPIO_BIAS_PULL_DOWN : GPIO_BIAS_DISABLE;
}

/* gpio_private.h - what an implementation of the GPIO seam provides:
 * libgpiod v1 (gpio_gpiod1.c), libgpiod v2 (gpio_gpiod2.c) or the fake
 * chip (gpio_fake.c). gpio.c resolves specs, checks arguments and words the
 * errors; an implementation only talks to its library. */
#ifndef TOFMOSAIC_GPIO_PRIVATE_H
#define TOFMOSAIC_GPIO_PRIVATE_H

#include "tofmosaic/common/gpio.h"

struct gpio_ops {
	const char *name;
	/* Opens the chip at path (or, for the fake, the fake named path);
	 * fills c->impl, c->name, c->label, c->nlines. 0 or -errno. */
	int (*chip_open)(struct gpio_chip *c, const char *path);
	void (*chip_close)(struct gpio_chip *c);
	/* The offset of the line called name, or -ENOENT. */
	int (*find_line)(struct gpio_chip *c, const char *name);
	/* Requests l->offset per lc; fills l->impl, l->fd, l->kernel_debounce. */
	int (*request)(struct gpio_line *l, const struct gpio_line_config *lc);
	void (*release)(struct gpio_line *l);
	int (*set)(struct gpio_line *l, int value);
	int (*get)(struct gpio_line *l);
	int (*read_event)(struct gpio_line *l, struct gpio_event *ev);
};

struct gpio_chip {
	const struct gpio_ops *ops;
	void *impl;
	char name[32];
	char label[64];
	char spec[128];
	unsigned nlines;
};

struct gpio_line {
	struct gpio_chip *chip;
	void *impl;
	unsigned offset;
	int fd;
	bool kernel_debounce;
	char desc[160];
};

/* The libgpiod implementation this build has (v1 or v2), or NULL. */
extern const struct gpio_ops gpio_gpiod_ops;
extern const struct gpio_ops gpio_fake_ops;

/* gpio_fake.c: attaches a control file to an opened fake chip (a thread
 * reads commands from it until the chip's last close). 0 or -errno. */
int gpio_fake_attach_control(struct gpio_chip *c, const char *path);

/* Whether s holds only printable ASCII (gpio_spec.c): specs and line names
 * reach messages and the kernel. */
bool gpio_spec_printable(const char *s);

#endif

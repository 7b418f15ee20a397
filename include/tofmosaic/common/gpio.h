/* gpio.h - the GPIO seam: chips, lines, values and edge events, whatever
 * library is underneath.
 *
 * Three implementations sit behind it. Which libgpiod one is compiled is
 * chosen at build time (the v1 API of libgpiod 1.6 on Debian 12, the
 * request-based API of libgpiod 2.x on Debian 13; gpio_implementation()
 * says which). The third is a fake chip, always built, for tests: these
 * kernels have neither gpio-mockup nor gpio-sim. A chip spec "fake:NAME"
 * opens it; its edge events still come through a real file descriptor, so
 * the event-loop path is the one the hardware takes.
 *
 * Values are logical: 1 is "active", after active_low is applied.
 * Functions return 0 or -errno; constructors NULL with errno set and a
 * sentence in err that names the chip or line. Nothing here logs. */
#ifndef TOFMOSAIC_GPIO_H
#define TOFMOSAIC_GPIO_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "tofmosaic/common/config.h"

struct gpio_chip;
struct gpio_line;

enum gpio_dir { GPIO_INPUT, GPIO_OUTPUT };
enum gpio_edge { GPIO_EDGE_NONE, GPIO_EDGE_RISING, GPIO_EDGE_FALLING, GPIO_EDGE_BOTH };
enum gpio_bias { GPIO_BIAS_AS_IS, GPIO_BIAS_DISABLE, GPIO_BIAS_PULL_UP, GPIO_BIAS_PULL_DOWN };

struct gpio_line_config {
	const char *line;        /* an offset ("17") or a line name ("GPIO17") */
	enum gpio_dir dir;
	bool active_low;
	int initial;             /* outputs: the logical value at request time */
	enum gpio_edge edge;     /* inputs: which edges gpio_line_read_event reports */
	enum gpio_bias bias;
	unsigned debounce_us;    /* inputs: asked of the kernel where it can (2.x) */
	const char *consumer;    /* shown by gpioinfo; NULL: "tofmosaic" */
};

struct gpio_event {
	bool rising;             /* the logical value went to 1 */
	int64_t t_ns;            /* CLOCK_MONOTONIC */
};

/* The bias a config's pull key asks for. */
enum gpio_bias gpio_bias_of(enum cfg_pull pull);
/* "libgpiod 1.6 (v1 API)" or "libgpiod 2.x (request API)". */
const char *gpio_implementation(void);

/* Opens a chip by spec: a path ("/dev/gpiochip4"), a name ("gpiochip4"), a
 * number ("4"), a label ("pinctrl-rp1"; the Raspberry Pi 5 renumbered its
 * chips in kernel 6.6, its label stayed), or "fake:NAME" for the fake chip. */
struct gpio_chip *gpio_chip_open(const char *spec, char *err, size_t errlen);
void gpio_chip_close(struct gpio_chip *c);
/* The kernel's name and label ("gpiochip0", "pinctrl-rp1"); valid while open. */
const char *gpio_chip_name(const struct gpio_chip *c);
const char *gpio_chip_label(const struct gpio_chip *c);
unsigned gpio_chip_num_lines(const struct gpio_chip *c);

/* Requests one line. The line must be released before its chip is closed. */
struct gpio_line *gpio_line_request(struct gpio_chip *c, const struct gpio_line_config *lc,
				    char *err, size_t errlen);
void gpio_line_release(struct gpio_line *l);
/* Outputs: sets the logical value. */
int gpio_line_set(struct gpio_line *l, int value);
/* The logical value (0 or 1), or -errno. */
int gpio_line_get(struct gpio_line *l);
/* Inputs with edges: a file descriptor that is readable while an event is
 * pending (for the event loop); -1 for lines without edge detection. */
int gpio_line_fd(const struct gpio_line *l);
/* Reads one pending event without blocking: 1 with *ev filled, 0 when none
 * is pending, or -errno. */
int gpio_line_read_event(struct gpio_line *l, struct gpio_event *ev);
/* Whether the kernel debounces this line (debounce_us was asked and the
 * implementation could); if not, the caller debounces in software. */
bool gpio_line_kernel_debounced(const struct gpio_line *l);
unsigned gpio_line_offset(const struct gpio_line *l);
/* "chip:line" as the user wrote them, for messages. */
const char *gpio_line_describe(const struct gpio_line *l);

/* Splits a chip spec for gpio_chip_open: *kind is 'f' (fake, *name its
 * NAME), 'p' (a path), 'n' (a number, *num set), or 'l' (a name or a label,
 * tried in that order). A fake spec may end in ":PATH" (test-only: a file
 * or FIFO of commands, see gpio_fake_command), returned in *ctl (else "").
 * 0 or -EINVAL with the reason in err. Exposed for the fuzzer. */
int gpio_parse_chip_spec(const char *spec, char *kind, unsigned *num, char *name, size_t namelen,
			 char *ctl, size_t ctllen, char *err, size_t errlen);
/* A line spec as an offset: 0 with *offset set if it is a decimal number
 * below 1024, else -EINVAL (then it is a name). */
int gpio_parse_offset(const char *line, unsigned *offset);

/* --- the fake chip (tests only) ---------------------------------------------
 *
 * gpio_chip_open("fake:NAME") opens the fake chip NAME, creating it on the
 * first open; every open of the same NAME shares its lines, so a test opens
 * it once more to drive it. It has GPIO_FAKE_LINES lines named GPIO0,
 * GPIO1, ... Inputs idle at physical level 0 (1 with a pull-up). Every
 * change of an output is recorded with its CLOCK_MONOTONIC time. It is
 * thread-safe: a pulse thread may set lines while a test drives inputs. */
#define GPIO_FAKE_LINES 32

struct gpio_fake_edge {
	unsigned offset;
	int level;               /* physical level after the change */
	int64_t t_ns;            /* CLOCK_MONOTONIC when it was set */
};

/* Called (without the chip's lock held) after every output change, e.g.
 * by a test's motor model that counts step pulses. */
typedef void (*gpio_fake_output_fn)(struct gpio_chip *c, unsigned offset, int level, int64_t t_ns, void *ud);

bool gpio_chip_is_fake(const struct gpio_chip *c);
/* Sets the physical level of an input as a wire would; an edge event is
 * queued for a requested line watching that edge, stamped now or at t_ns
 * (when t_ns > 0, so that tests can script time). 0 or -errno. */
int gpio_fake_drive(struct gpio_chip *c, unsigned offset, int level, int64_t t_ns);
/* The physical level of a line (outputs: as last set). */
int gpio_fake_level(struct gpio_chip *c, unsigned offset);
/* A copy of the recorded output edges of one line (offset) or of all
 * (offset < 0), oldest first; the caller frees *out. The count, or -errno. */
long gpio_fake_edges(struct gpio_chip *c, int offset, struct gpio_fake_edge **out);
void gpio_fake_clear_edges(struct gpio_chip *c);
void gpio_fake_on_output(struct gpio_chip *c, gpio_fake_output_fn fn, void *ud);
/* One line of the fake's command language (what the control file of
 * "fake:NAME:PATH" carries, one command a line):
 *     drive LINE LEVEL     LINE an offset or a name, LEVEL 0 or 1 (physical)
 *     sleep MS             the reader waits MS milliseconds (0..60000)
 * Blank lines and lines starting with '#' do nothing. *sleep_ms is set to
 * the wait asked for (0 for other commands). 0, or -EINVAL with the reason
 * in err. */
int gpio_fake_command(struct gpio_chip *c, const char *cmd, int *sleep_ms, char *err, size_t errlen);

#endif

/* panel.c - the button and the status LED; see panel.h for what the
 * operator sees. Everything runs on the caller's thread from its event
 * loop: edges arrive on the button line's fd, and every timer (debounce,
 * long press, the next LED change) is one deadline, panel_next_us(). */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "tofmosaic/common/config_rows.h"
#include "tofmosaic/common/gpio.h"
#include "tofmosaic/panel/panel.h"

#define MS 1000

struct panel {
	const struct tm_config *cfg;
	panel_press_fn fn;
	void *ud;
	struct gpio_chip *chip;
	struct gpio_line *button, *led;
	bool kernel_debounce;
	int64_t debounce_us, long_us, done_us;

	/* the button: raw is the level of the last edge, stable the debounced
	 * one; a raw change becomes stable once nothing moved for debounce_us */
	int raw, stable;
	int64_t raw_since;          /* when raw last changed */
	bool settling;
	int64_t pressed_at;
	bool long_fired;

	/* the LED */
	enum panel_mode mode;
	int done, planned;
	int64_t mode_since;
	int led_level;              /* -1 unknown */
	int64_t led_next;           /* absolute, INT64_MAX never */
};

const char *panel_mode_name(enum panel_mode m)
{
	static const char *const names[] = { "off", "idle", "scanning", "processing", "done", "error" };
	return (unsigned)m < sizeof(names) / sizeof(names[0]) ? names[m] : "?";
}

/* The blinks of "scanning": the stop under way (1..N), in tenths when the
 * scan has more than 10 stops, so that a count stays readable. */
static int scan_blinks(int done, int planned)
{
	if (planned <= 0)
		return 1;
	int k = planned <= 10 ? done + 1 : 1 + done * 10 / planned;
	int top = planned <= 10 ? planned : 10;
	return k < 1 ? 1 : k > top ? top : k;
}

/* On and off durations [µs], alternating, starting with on. */
static int segments(enum panel_mode mode, int done, int planned, int64_t *d, int max)
{
	int n = 0;
	switch (mode) {
	case PANEL_IDLE:
		d[n++] = 100 * MS;
		d[n++] = 1900 * MS;
		break;
	case PANEL_SCANNING:
		for (int k = scan_blinks(done, planned); k > 0 && n + 2 <= max; k--) {
			d[n++] = 150 * MS;
			d[n++] = 250 * MS;
		}
		d[n - 1] += 1000 * MS;
		break;
	case PANEL_PROCESSING:
		d[n++] = 100 * MS;
		d[n++] = 100 * MS;
		break;
	case PANEL_ERROR:
		d[n++] = 120 * MS;
		d[n++] = 180 * MS;
		d[n++] = 120 * MS;
		d[n++] = 1080 * MS;
		break;
	default:
		break;
	}
	return n;
}

int panel_pattern(enum panel_mode mode, int done, int planned, int64_t done_us, int64_t t_us, int64_t *next_us)
{
	*next_us = INT64_MAX;
	if (t_us < 0)
		t_us = 0;
	if (mode == PANEL_OFF)
		return 0;
	if (mode == PANEL_DONE) {
		if (t_us < done_us) {
			*next_us = done_us;
			return 1;
		}
		return 0;
	}
	int64_t d[32], cycle = 0;
	int n = segments(mode, done, planned, d, 32);
	for (int i = 0; i < n; i++)
		cycle += d[i];
	int64_t phase = t_us % cycle, start = t_us - phase, at = 0;
	for (int i = 0; i < n; i++) {
		if (phase < at + d[i]) {
			*next_us = start + at + d[i];
			return i % 2 == 0;
		}
		at += d[i];
	}
	*next_us = start + cycle;
	return 1;
}

static int update_led(struct panel *p, int64_t now)
{
	if (p->mode == PANEL_DONE && now - p->mode_since >= p->done_us) {
		/* done has run its time */
		p->mode = PANEL_IDLE;
		p->mode_since = now;
	}
	int64_t next;
	int level = panel_pattern(p->mode, p->done, p->planned, p->done_us, now - p->mode_since, &next);
	p->led_next = next == INT64_MAX ? INT64_MAX : p->mode_since + next;
	if (!p->led || level == p->led_level)
		return 0;
	int rc = gpio_line_set(p->led, level);
	if (rc == 0)
		p->led_level = level;
	return rc;
}

int panel_show(struct panel *p, enum panel_mode mode, int done, int planned, int64_t now_us)
{
	if (mode == p->mode && done == p->done && planned == p->planned)
		return 0;
	/* progress within "scanning" keeps the cycle running; a new mode starts
	 * its pattern from the top, so that the change is seen at once */
	if (mode != p->mode)
		p->mode_since = now_us;
	p->mode = mode;
	p->done = done;
	p->planned = planned;
	return update_led(p, now_us);
}

enum panel_mode panel_mode(const struct panel *p)
{
	return p->mode;
}

bool panel_kernel_debounce(const struct panel *p)
{
	return p->kernel_debounce;
}

int panel_fd(const struct panel *p)
{
	return p->button ? gpio_line_fd(p->button) : -1;
}

/* The debounced button changed to stable at time t. */
static void stable_change(struct panel *p, int64_t t)
{
	if (p->stable) {
		p->pressed_at = t;
		p->long_fired = false;
	} else if (!p->long_fired) {
		p->fn(p, PANEL_PRESS_SHORT, p->ud);
	}
}

static void button_tick(struct panel *p, int64_t now)
{
	if (p->settling && now >= p->raw_since + p->debounce_us) {
		p->settling = false;
		if (p->raw != p->stable) {
			p->stable = p->raw;
			stable_change(p, p->raw_since);
		}
	}
	if (p->stable && !p->long_fired && now >= p->pressed_at + p->long_us) {
		p->long_fired = true;
		p->fn(p, PANEL_PRESS_LONG, p->ud);
	}
}

int panel_dispatch(struct panel *p, int64_t now_us)
{
	if (!p->button)
		return 0;
	struct gpio_event ev;
	int rc;
	while ((rc = gpio_line_read_event(p->button, &ev)) == 1) {
		int64_t t = ev.t_ns / 1000;
		/* a press held across a long-press deadline is judged before the
		 * edge that ends it */
		button_tick(p, t);
		/* every edge, a bounce too, restarts the wait for quiet */
		p->raw = ev.rising;
		p->raw_since = t;
		p->settling = true;
		if (p->debounce_us == 0)
			button_tick(p, t);
	}
	if (rc < 0)
		return rc;
	button_tick(p, now_us);
	return 0;
}

int panel_tick(struct panel *p, int64_t now_us)
{
	button_tick(p, now_us);
	return update_led(p, now_us);
}

int64_t panel_next_us(const struct panel *p)
{
	int64_t next = p->led_next;
	if (p->settling && p->raw_since + p->debounce_us < next)
		next = p->raw_since + p->debounce_us;
	if (p->stable && !p->long_fired && p->pressed_at + p->long_us < next)
		next = p->pressed_at + p->long_us;
	return next;
}

struct panel *panel_new(const struct tm_config *cfg, panel_press_fn fn, void *ud, int64_t now_us,
			char *err, size_t errlen)
{
	char why[400];
	int rc;
	struct panel *p = calloc(1, sizeof(*p));
	if (!p) {
		snprintf(err, errlen, "panel: out of memory");
		return NULL;
	}
	p->cfg = cfg;
	p->fn = fn;
	p->ud = ud;
	p->debounce_us = (int64_t)cfg->panel.debounce_ms * MS;
	p->long_us = (int64_t)cfg->panel.long_press_ms * MS;
	p->done_us = (int64_t)(cfg->panel.done_s * 1e6);
	p->led_level = -1;
	p->led_next = INT64_MAX;
	p->mode = PANEL_OFF;
	if (!(p->chip = gpio_chip_open(cfg->panel.chip, why, sizeof(why)))) {
		rc = errno;
		snprintf(err, errlen, "panel: %s", why);
		goto fail;
	}
	if (cfg->panel.button_line[0]) {
		struct gpio_line_config lc = {
			.line = cfg->panel.button_line, .dir = GPIO_INPUT, .active_low = cfg->panel.button_active_low,
			.edge = GPIO_EDGE_BOTH, .bias = gpio_bias_of(cfg->panel.button_pull),
			.debounce_us = (unsigned)p->debounce_us, .consumer = "tofmosaic-button",
		};
		if (!(p->button = gpio_line_request(p->chip, &lc, why, sizeof(why)))) {
			rc = errno;
			snprintf(err, errlen, "panel: button: %s", why);
			goto fail;
		}
		p->kernel_debounce = gpio_line_kernel_debounced(p->button);
		if (p->kernel_debounce)
			p->debounce_us = 0;   /* the kernel's edges are clean already */
		int v = gpio_line_get(p->button);
		/* held at start-up: not a press until it is let go and pressed again */
		p->raw = p->stable = v == 1;
		p->long_fired = true;
	}
	if (cfg->panel.led_line[0]) {
		struct gpio_line_config lc = { .line = cfg->panel.led_line, .dir = GPIO_OUTPUT,
					       .active_low = cfg->panel.led_active_low, .initial = 0,
					       .consumer = "tofmosaic-led" };
		if (!(p->led = gpio_line_request(p->chip, &lc, why, sizeof(why)))) {
			rc = errno;
			snprintf(err, errlen, "panel: LED: %s", why);
			goto fail;
		}
		p->led_level = 0;
	}
	(void)panel_show(p, PANEL_IDLE, 0, 0, now_us);
	return p;
fail:
	panel_free(p);
	errno = rc ? rc : EIO;
	return NULL;
}

void panel_free(struct panel *p)
{
	if (!p)
		return;
	if (p->led)
		(void)gpio_line_set(p->led, 0);
	gpio_line_release(p->led);
	gpio_line_release(p->button);
	gpio_chip_close(p->chip);
	free(p);
}

int panel_check(struct panel *p, char *what, size_t whatlen)
{
	char button[96] = "no button configured", led[160] = "no LED configured";
	int rc = 0;
	if (p->button) {
		int v = gpio_line_get(p->button);
		if (v < 0) {
			snprintf(what, whatlen, "button %s: cannot read it: %s", gpio_line_describe(p->button),
				 strerror(-v));
			return v;
		}
		snprintf(button, sizeof(button), "button %s reads %s%s", gpio_line_describe(p->button),
			 v ? "pressed" : "released", v ? " (held now, or wired the other way round?)" : "");
	}
	if (p->led) {
		/* on, off, on, off, each read back: a line another consumer drives
		 * or a chip that ignores us shows here */
		for (int i = 0; i < 4 && rc == 0; i++) {
			int want = !(i & 1);
			if ((rc = gpio_line_set(p->led, want)) == 0) {
				int got = gpio_line_get(p->led);
				if (got < 0)
					rc = got;
				else if (got != want)
					rc = -EIO;
			}
			if (rc == 0)
				(void)usleep(150000);
		}
		p->led_level = -1;   /* the pattern sets it again at its next tick */
		if (rc < 0) {
			snprintf(what, whatlen, "%s; LED %s: toggling it failed: %s", button,
				 gpio_line_describe(p->led), rc == -EIO ? "it does not read back" : strerror(-rc));
			return rc;
		}
		snprintf(led, sizeof(led), "LED %s toggled on, off, on, off", gpio_line_describe(p->led));
	}
	snprintf(what, whatlen, "%s; %s%s", button, led, panel_kernel_debounce(p) ? " (kernel debounce)" : "");
	return 0;
}

const struct cfg_key panel_keys[] = {
	/* [panel]: the operator's button and status LED */
	K_STR(panel, chip, "", RESTART,
	      "GPIO chip of the button and LED (empty: no panel); fake:NAME[:FILE] is the test-only fake chip",
	      NULL),
	K_STR(panel, button_line, "GPIO5", RESTART, "Button line: offset or name (empty: none)", NULL),
	K_BOOL(panel, button_active_low, "true", RESTART, "The button pulls its line low when pressed"),
	K_ENUM(panel, button_pull, "up", cfg_pull_label, RESTART, "Bias on the button line"),
	K_STR(panel, led_line, "GPIO6", RESTART, "Status LED line: offset or name (empty: none)", NULL),
	K_BOOL(panel, led_active_low, "false", RESTART, "The LED lights when its line is low"),
	K_INT(panel, debounce_ms, "30", 0, 1000, RESTART,
	      "Button debounce [ms] (by the kernel with libgpiod 2.x, else in software)"),
	K_INT(panel, long_press_ms, "1500", 100, 20000, RESTART,
	      "A press this long aborts a scan, or homes the table when idle [ms]"),
	K_DBL(panel, done_s, "5", 0, 600, RESTART, "The LED stays on this long after a complete scan [s]"),
	{ 0 }
};

/* test_panel.c - the button and the LED through the fake chip, on a
 * scripted clock: software debounce of a bouncing contact, short and long
 * presses, the LED pattern of every mode (timed by the panel's own
 * deadlines, as the event loop runs them), and the errors. */
#include <poll.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <cmocka.h>

#include "tm_test.h"

#include "tofmosaic/common/clock.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/common/gpio.h"
#include "tofmosaic/panel/panel.h"

enum { BUTTON = 5, LED = 6 };

static struct tm_config cfg;
static struct gpio_chip *drv;
static int64_t t0;   /* µs: the scripted clock's zero */
static int shorts, longs;
static int64_t long_at;
static int chip_seq;

static void on_press(struct panel *p, enum panel_press press, void *ud)
{
	if (press == PANEL_PRESS_SHORT)
		shorts++;
	else
		longs++;
	long_at = *(int64_t *)ud;
}

static int64_t now_ms;   /* what the press callback records */

static struct panel *setup(void)
{
	char spec[64], err[512];
	snprintf(spec, sizeof(spec), "fake:panel%d", chip_seq++);
	cfg_defaults(&cfg);
	snprintf(cfg.panel.chip, sizeof(cfg.panel.chip), "%s", spec);
	strcpy(cfg.panel.button_line, "GPIO5");
	strcpy(cfg.panel.led_line, "6");
	cfg.panel.debounce_ms = 30;
	cfg.panel.long_press_ms = 1500;
	cfg.panel.done_s = 3;
	shorts = longs = 0;
	drv = gpio_chip_open(spec, err, sizeof(err));
	assert_non_null(drv);
	/* a button to ground with the pull-up: released reads 1 */
	assert_int_equal(gpio_fake_drive(drv, BUTTON, 1, 0), 0);
	t0 = clock_mono_us();
	struct panel *p = panel_new(&cfg, on_press, &now_ms, t0, err, sizeof(err));
	if (!p)
		fail_msg("panel_new: %s", err);
	assert_false(panel_kernel_debounce(p));   /* the fake is like libgpiod 1.6 */
	return p;
}

static void teardown_panel(struct panel *p)
{
	panel_free(p);
	assert_int_equal(gpio_fake_level(drv, LED), 0);   /* dark on the way out */
	gpio_chip_close(drv);
}

/* The wire at ms on the scripted clock: pressed pulls it low. */
static void wire(int64_t ms, bool pressed)
{
	assert_int_equal(gpio_fake_drive(drv, BUTTON, pressed ? 0 : 1, (t0 + ms * 1000) * 1000), 0);
}

/* What the event loop does up to ms: dispatch the fd when readable, run
 * the deadlines as they come. */
static void run_until(struct panel *p, int64_t ms)
{
	struct pollfd pf = { panel_fd(p), POLLIN, 0 };
	if (poll(&pf, 1, 0) == 1) {
		now_ms = ms;
		assert_int_equal(panel_dispatch(p, t0 + ms * 1000), 0);
	}
	for (;;) {
		int64_t next = panel_next_us(p);
		if (next > t0 + ms * 1000)
			break;
		now_ms = (next - t0) / 1000;
		assert_int_equal(panel_tick(p, next), 0);
	}
	now_ms = ms;
	assert_int_equal(panel_tick(p, t0 + ms * 1000), 0);
}

static void test_debounce_bouncing_contact(void **state)
{
	struct panel *p = setup();
	/* a contact that bounces for 10 ms each way */
	wire(100, true);
	wire(103, false);
	wire(106, true);
	wire(108, false);
	wire(110, true);
	struct pollfd pf = { panel_fd(p), POLLIN, 0 };
	assert_int_equal(poll(&pf, 1, 0), 1);   /* a real fd, readable */
	run_until(p, 139);
	assert_int_equal(shorts + longs, 0);
	wire(400, false);
	wire(402, true);
	wire(405, false);
	run_until(p, 434);
	assert_int_equal(shorts, 0);             /* still settling */
	run_until(p, 436);
	assert_int_equal(shorts, 1);
	assert_int_equal(longs, 0);
	/* a glitch shorter than the debounce is no press */
	wire(600, true);
	wire(620, false);
	run_until(p, 1000);
	assert_int_equal(shorts, 1);
	/* without debounce every clean press counts at once */
	teardown_panel(p);
	p = setup();
	cfg.panel.debounce_ms = 0;
	panel_free(p);
	char err[256];
	p = panel_new(&cfg, on_press, &now_ms, t0, err, sizeof(err));
	assert_non_null(p);
	wire(100, true);
	wire(101, false);
	run_until(p, 101);
	assert_int_equal(shorts, 1);
	teardown_panel(p);
}

static void test_short_and_long_press(void **state)
{
	struct panel *p = setup();
	wire(100, true);
	run_until(p, 1599);
	assert_int_equal(longs, 0);
	run_until(p, 1700);
	assert_int_equal(longs, 1);      /* while still held, at 1.5 s */
	assert_int_equal(long_at, 1600);
	wire(3000, false);
	run_until(p, 4000);
	assert_int_equal(longs, 1);
	assert_int_equal(shorts, 0);     /* a long press is not also a short one */
	wire(5000, true);
	wire(5400, false);
	run_until(p, 6000);
	assert_int_equal(shorts, 1);
	assert_int_equal(longs, 1);
	teardown_panel(p);
}

static void test_held_at_start_is_no_press(void **state)
{
	char spec[64], err[512];
	snprintf(spec, sizeof(spec), "fake:panel%d", chip_seq++);
	cfg_defaults(&cfg);
	snprintf(cfg.panel.chip, sizeof(cfg.panel.chip), "%s", spec);
	drv = gpio_chip_open(spec, err, sizeof(err));
	assert_int_equal(gpio_fake_drive(drv, BUTTON, 0, 0), 0);   /* held */
	shorts = longs = 0;
	t0 = clock_mono_us();
	struct panel *p = panel_new(&cfg, on_press, &now_ms, t0, err, sizeof(err));
	assert_non_null(p);
	run_until(p, 3000);
	wire(3100, false);
	run_until(p, 3500);
	assert_int_equal(shorts + longs, 0);
	teardown_panel(p);
}

/* Runs the panel's deadlines from ms0 to ms1 and returns the LED's
 * changes: times [ms] since ms0, levels. */
static int led_trace(struct panel *p, int64_t ms0, int64_t ms1, int64_t *at, int *lv, int max)
{
	int n = 0, last = gpio_fake_level(drv, LED);
	at[n] = 0;
	lv[n++] = last;
	for (;;) {
		int64_t next = panel_next_us(p);
		if (next > t0 + ms1 * 1000)
			break;
		assert_int_equal(panel_tick(p, next), 0);
		int l = gpio_fake_level(drv, LED);
		if (l != last && n < max) {
			at[n] = (next - t0) / 1000 - ms0;
			lv[n++] = l;
			last = l;
		}
	}
	return n;
}

static void expect_trace(const int64_t *at, const int *lv, int n, const int64_t *want_at, int nwant)
{
	if (n < nwant)
		fail_msg("%d LED changes, expected at least %d", n, nwant);
	for (int i = 0; i < nwant; i++) {
		if (at[i] != want_at[i] || lv[i] != (i % 2 == 0))
			fail_msg("LED change %d: %d at %lld ms, expected %d at %lld ms", i, lv[i], (long long)at[i],
				 i % 2 == 0, (long long)want_at[i]);
	}
}

static void test_led_patterns(void **state)
{
	struct panel *p = setup();
	int64_t at[64];
	int lv[64], n;

	/* idle from panel_new: a 100 ms heartbeat every 2 s */
	n = led_trace(p, 0, 4500, at, lv, 64);
	expect_trace(at, lv, n, (const int64_t[]){ 0, 100, 2000, 2100, 4000, 4100 }, 6);

	/* scanning, stop 3 of 8 (2 done): three blinks, then the pause */
	assert_int_equal(panel_show(p, PANEL_SCANNING, 2, 8, t0 + 5000 * 1000), 0);
	assert_int_equal(panel_mode(p), PANEL_SCANNING);
	n = led_trace(p, 5000, 8000, at, lv, 64);
	expect_trace(at, lv, n, (const int64_t[]){ 0, 150, 400, 550, 800, 950, 2200, 2350 }, 8);
	/* a scan of 100 stops blinks tenths (from the top of its cycle) */
	assert_int_equal(panel_show(p, PANEL_IDLE, 0, 0, t0 + 8200 * 1000), 0);
	assert_int_equal(panel_show(p, PANEL_SCANNING, 49, 100, t0 + 8200 * 1000), 0);
	n = led_trace(p, 8200, 11000, at, lv, 64);
	int on = 0;
	for (int i = 0; i < n; i++)
		on += lv[i] == 1 && at[i] < 2000;
	assert_int_equal(on, 5);   /* 1 + 49 * 10 / 100 */

	/* processing: fast */
	assert_int_equal(panel_show(p, PANEL_PROCESSING, 0, 0, t0 + 12000 * 1000), 0);
	n = led_trace(p, 12000, 12500, at, lv, 64);
	expect_trace(at, lv, n, (const int64_t[]){ 0, 100, 200, 300, 400 }, 5);

	/* done: solid for done_s, then back to the idle heartbeat on its own */
	assert_int_equal(panel_show(p, PANEL_DONE, 0, 0, t0 + 13000 * 1000), 0);
	n = led_trace(p, 13000, 18500, at, lv, 64);
	expect_trace(at, lv, n, (const int64_t[]){ 0, 3100, 5000, 5100 }, 4);
	assert_int_equal(panel_mode(p), PANEL_IDLE);

	/* error: a double blink every 1.5 s */
	assert_int_equal(panel_show(p, PANEL_ERROR, 0, 0, t0 + 20000 * 1000), 0);
	n = led_trace(p, 20000, 23200, at, lv, 64);
	expect_trace(at, lv, n, (const int64_t[]){ 0, 120, 300, 420, 1500, 1620, 1800, 1920, 3000 }, 9);

	/* off */
	assert_int_equal(panel_show(p, PANEL_OFF, 0, 0, t0 + 24000 * 1000), 0);
	assert_int_equal(gpio_fake_level(drv, LED), 0);
	assert_true(panel_next_us(p) == INT64_MAX);
	teardown_panel(p);
}

static void test_led_active_low(void **state)
{
	struct panel *p = setup();
	panel_free(p);
	cfg.panel.led_active_low = true;
	char err[256];
	p = panel_new(&cfg, on_press, &now_ms, t0, err, sizeof(err));
	assert_non_null(p);
	assert_int_equal(gpio_fake_level(drv, LED), 0);   /* idle starts with the beat: lit = low */
	assert_int_equal(panel_tick(p, t0 + 150 * 1000), 0);
	assert_int_equal(gpio_fake_level(drv, LED), 1);
	panel_free(p);
	gpio_chip_close(drv);
}

static void test_errors(void **state)
{
	char err[512];
	cfg_defaults(&cfg);
	strcpy(cfg.panel.chip, "/dev/gpiochip-absent");
	assert_null(panel_new(&cfg, on_press, NULL, 0, err, sizeof(err)));
	assert_non_null(strstr(err, "panel: GPIO chip '/dev/gpiochip-absent': /dev/gpiochip-absent does not exist"));
	strcpy(cfg.panel.chip, "fake:panel-err");
	strcpy(cfg.panel.button_line, "BUTTON");
	assert_null(panel_new(&cfg, on_press, NULL, 0, err, sizeof(err)));
	assert_non_null(strstr(err, "panel: button: GPIO line 'BUTTON' on fake-panel-err [fake:panel-err]: no line has that name"));
	strcpy(cfg.panel.button_line, "GPIO6");   /* the LED's line */
	assert_null(panel_new(&cfg, on_press, NULL, 0, err, sizeof(err)));
	assert_non_null(strstr(err, "panel: LED: GPIO line 'GPIO6' (offset 6)"));
	assert_non_null(strstr(err, "in use"));
	/* a panel with only an LED has no fd */
	strcpy(cfg.panel.button_line, "");
	struct panel *p = panel_new(&cfg, on_press, NULL, 0, err, sizeof(err));
	assert_non_null(p);
	assert_int_equal(panel_fd(p), -1);
	assert_int_equal(panel_dispatch(p, 0), 0);
	panel_free(p);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_debounce_bouncing_contact),
		cmocka_unit_test(test_short_and_long_press),
		cmocka_unit_test(test_held_at_start_is_no_press),
		cmocka_unit_test(test_led_patterns),
		cmocka_unit_test(test_led_active_low),
		cmocka_unit_test(test_errors),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

/* panel.h - the operator's panel: one push button and one status LED on
 * GPIO ([panel] in the config).
 *
 * The button: a short press (released before long_press_ms) and a long
 * press (held for long_press_ms; reported while still held, so the operator
 * feels when it took) go to the press callback. Debounce is the kernel's
 * where the GPIO library can ask for it (libgpiod 2.x), else done here in
 * software over debounce_ms.
 *
 * The LED shows a mode, each with its own pattern:
 *   idle        a slow heartbeat: 100 ms on every 2 s
 *   scanning    k blinks (150 ms on, 250 ms off), then 1 s dark: k is the
 *               stop being worked on (1..N), in tenths of the scan when N > 10
 *   processing  fast: 100 ms on, 100 ms off
 *   done        solid for done_s, then idle
 *   error       a double blink every 1.5 s
 *
 * No thread and no sleeping: the caller's event loop watches panel_fd()
 * and calls panel_dispatch() when it is readable, and calls panel_tick() at
 * panel_next_us(). Times are CLOCK_MONOTONIC microseconds, passed in so
 * that tests can script them. */
#ifndef TOFMOSAIC_PANEL_H
#define TOFMOSAIC_PANEL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "tofmosaic/common/config.h"

struct panel;
struct tm_config;

enum panel_mode { PANEL_OFF, PANEL_IDLE, PANEL_SCANNING, PANEL_PROCESSING, PANEL_DONE, PANEL_ERROR };
enum panel_press { PANEL_PRESS_SHORT, PANEL_PRESS_LONG };

typedef void (*panel_press_fn)(struct panel *p, enum panel_press press, void *ud);

/* Opens [panel] chip and requests its lines; the LED starts idle. NULL with
 * errno set and a sentence in err. cfg must outlive the panel. */
/* The [panel] rows, for the config room. */
extern const struct cfg_key panel_keys[];

struct panel *panel_new(const struct tm_config *cfg, panel_press_fn fn, void *ud, int64_t now_us,
			char *err, size_t errlen);
void panel_free(struct panel *p);
/* The button's edge fd for the event loop, or -1 without a button. */
int panel_fd(const struct panel *p);
/* Reads every pending button edge. 0 or -errno. */
int panel_dispatch(struct panel *p, int64_t now_us);
/* Runs what is due by now_us: debounce settling, the long press, the LED
 * pattern. 0 or -errno (the LED could not be set). */
int panel_tick(struct panel *p, int64_t now_us);
/* When panel_tick must run next, or INT64_MAX for never. */
int64_t panel_next_us(const struct panel *p);
/* Shows a mode; done and planned are the scan's progress (scanning). A
 * call that changes nothing keeps the pattern's phase. 0 or -errno. */
int panel_show(struct panel *p, enum panel_mode mode, int done, int planned, int64_t now_us);
enum panel_mode panel_mode(const struct panel *p);
const char *panel_mode_name(enum panel_mode m);
/* Whether the kernel debounces the button (else this module does). */
bool panel_kernel_debounce(const struct panel *p);

/* For tofmosaic selftest: reads the button and toggles the LED four times
 * (about 0.6 s), reading each level back. 0 with what was seen in what, or
 * -errno with what failed. The LED's pattern resumes at the next tick. */
int panel_check(struct panel *p, char *what, size_t whatlen);

/* The pattern itself: the LED level of mode at t_us after it started, and
 * in *next_us when it changes next (INT64_MAX: never). done_us is the
 * length of "done". */
int panel_pattern(enum panel_mode mode, int done, int planned, int64_t done_us, int64_t t_us, int64_t *next_us);

#endif

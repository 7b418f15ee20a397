/* test_turntable_gpio.c - the GPIO stepper through the fake chip, against a
 * model of the motor and its home switch that counts the step pulses the
 * way a driver does (DIR sampled at each rising STEP edge): exact step
 * counts and direction, the shape of the speed profile, homing and its
 * timeout, backlash compensation, a stop in the middle of a move, and the
 * errors for lines that are missing or taken. */
#include <math.h>
#include <pthread.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <cmocka.h>

#include "../tools/trapezoid.h"

#include "tm_test.h"

#include "tofmosaic/config/config.h"
#include "tofmosaic/common/gpio.h"
#include "tofmosaic/turntable/turntable.h"
#include "turntable/turntable_private.h"

enum { STEP = 20, DIR = 21, EN = 16, HOME = 26 };
#define STEPS_PER_DEG (800.0 / 360.0)

/* the motor and switch model, fed by the fake chip's output hook */
struct model {
	pthread_mutex_t lock;
	bool invert;
	int64_t pos;              /* steps, positive = DIR high unless inverted */
	int64_t switch_at;        /* the switch is made at pos <= switch_at ... */
	int switch_side;          /* ... (-1), or at pos >= switch_at (+1) */
	bool has_switch;
	int64_t nsteps;
	int dirs[20000];
	int64_t t_ns[20000];
};

static struct model m;
static struct tm_config cfg;
static int chip_seq;

static void on_output(struct gpio_chip *c, unsigned off, int level, int64_t t, void *ud)
{
	if (off != STEP || level != 1)
		return;
	pthread_mutex_lock(&m.lock);
	int dir = (gpio_fake_level(c, DIR) == 1) != m.invert ? 1 : -1;
	m.pos += dir;
	if (m.nsteps < 20000) {
		m.dirs[m.nsteps] = dir;
		m.t_ns[m.nsteps] = t;
	}
	m.nsteps++;
	bool made = m.has_switch && m.switch_side * (m.pos - m.switch_at) >= 0;
	pthread_mutex_unlock(&m.lock);
	/* active low: a made switch pulls the line to 0 */
	(void)gpio_fake_drive(c, HOME, made ? 0 : 1, 0);
}

/* A fresh fake chip for each test (fake chips live while opened), and the
 * driver's handle to it. */
static struct gpio_chip *setup_chip(bool has_switch, int64_t switch_at)
{
	char spec[64], err[256];
	snprintf(spec, sizeof(spec), "fake:tt%d", chip_seq++);
	memset(&cfg, 0, sizeof(cfg));
	cfg_defaults(&cfg);
	assert_int_equal(cfg_set(&cfg, "turntable", "backend", "gpio", NULL, 0), 0);
	cfg.turntable.speed_dps = 360;      /* 800 steps/s */
	cfg.turntable.accel_dps2 = 3600;    /* 8000 steps/s^2: 40 steps to full speed */
	cfg.turntable.home_timeout_s = 10;
	snprintf(cfg.gpio_stepper.chip, sizeof(cfg.gpio_stepper.chip), "%s", spec);
	strcpy(cfg.gpio_stepper.step_line, "GPIO20");
	strcpy(cfg.gpio_stepper.dir_line, "21");
	strcpy(cfg.gpio_stepper.enable_line, "GPIO16");
	strcpy(cfg.gpio_stepper.home_line, has_switch ? "GPIO26" : "");
	cfg.gpio_stepper.steps_per_rev = 200;
	cfg.gpio_stepper.microsteps = 4;
	cfg.gpio_stepper.gear_ratio = 1;
	cfg.gpio_stepper.home_speed_dps = 90;
	cfg.gpio_stepper.home_slow_dps = 10;
	cfg.gpio_stepper.home_backoff_deg = 3;
	cfg.gpio_stepper.backlash_deg = 2;  /* 4 steps (4.44, rounded) */
	cfg.gpio_stepper.home_offset_deg = 0;
	pthread_mutex_lock(&m.lock);
	m.invert = false;
	m.pos = 0;
	m.switch_at = switch_at;
	m.switch_side = -1;
	m.has_switch = has_switch;
	m.nsteps = 0;
	pthread_mutex_unlock(&m.lock);
	struct gpio_chip *drv = gpio_chip_open(spec, err, sizeof(err));
	assert_non_null(drv);
	gpio_fake_on_output(drv, on_output, NULL);
	assert_int_equal(gpio_fake_drive(drv, HOME, has_switch && switch_at >= 0 ? 0 : 1, 0), 0);
	return drv;
}

static struct tt *create(void)
{
	char err[512];
	struct tt *t = tt_create(&cfg, NULL, err, sizeof(err));
	if (!t)
		fail_msg("tt_create: %s", err);
	assert_string_equal(tt_name(t), "gpio");
	return t;
}

static void wait_still(struct tt *t, struct tt_status *st)
{
	for (int i = 0; i < 4000; i++) {
		assert_int_equal(tt_poll(t, st), 0);
		if (st->state != TT_MOVING && st->state != TT_HOMING)
			return;
		nanosleep(&(struct timespec){ 0, 5000000 }, NULL);
	}
	fail_msg("the table never came to rest");
}

static int64_t model_pos(void)
{
	pthread_mutex_lock(&m.lock);
	int64_t p = m.pos;
	pthread_mutex_unlock(&m.lock);
	return p;
}

static void home_without_switch(struct tt *t)
{
	struct tt_status st;
	assert_int_equal(tt_home(t), 0);
	wait_still(t, &st);
	assert_int_equal(st.state, TT_IN_POSITION);
	assert_true(st.homed);
	m.nsteps = 0;
}

static void test_step_counts_and_direction(void **state)
{
	struct gpio_chip *drv = setup_chip(false, 0);
	struct tt *t = create();
	struct tt_status st;
	assert_int_equal(gpio_fake_level(drv, EN), 0);   /* enabled: active low */
	assert_int_equal(tt_move_to(t, 10), -EPERM);      /* not homed */
	home_without_switch(t);
	assert_int_equal(tt_move_to(t, 90), 0);
	assert_int_equal(tt_move_to(t, 80), -EBUSY);
	wait_still(t, &st);
	assert_int_equal(st.state, TT_IN_POSITION);
	assert_int_equal(m.nsteps, 200);                  /* 90° x 800/360 */
	assert_int_equal(model_pos(), 200);
	for (int i = 0; i < 200; i++)
		assert_int_equal(m.dirs[i], 1);
	assert_near(st.position_deg, 90, 1e-9);
	assert_near(st.commanded_deg, 90, 1e-9);
	/* STEP pulses are the configured width */
	struct gpio_fake_edge *e;
	long n = gpio_fake_edges(drv, STEP, &e);
	assert_int_equal(n, 400);
	for (long i = 0; i + 1 < n; i += 2) {
		assert_int_equal(e[i].level, 1);
		assert_true(e[i + 1].t_ns - e[i].t_ns >= 5000);
	}
	free(e);
	tt_destroy(t);
	assert_int_equal(gpio_fake_level(drv, EN), 1);   /* disabled on the way out */
	gpio_chip_close(drv);
}

static void test_inverted_direction(void **state)
{
	struct gpio_chip *drv = setup_chip(false, 0);
	cfg.gpio_stepper.invert_direction = true;
	m.invert = true;
	struct tt *t = create();
	struct tt_status st;
	home_without_switch(t);
	assert_int_equal(tt_move_to(t, 45), 0);
	wait_still(t, &st);
	assert_int_equal(model_pos(), 100);
	assert_int_equal(gpio_fake_level(drv, DIR), 0);   /* positive is DIR low now */
	tt_destroy(t);
	gpio_chip_close(drv);
}

static void test_backlash_approach(void **state)
{
	struct gpio_chip *drv = setup_chip(false, 0);
	struct tt *t = create();
	struct tt_status st;
	home_without_switch(t);
	assert_int_equal(tt_move_to(t, 90), 0);
	wait_still(t, &st);
	m.nsteps = 0;
	/* back to 45°: past it by the backlash (4 steps), then up to it */
	assert_int_equal(tt_move_to(t, 45), 0);
	wait_still(t, &st);
	assert_int_equal(st.state, TT_IN_POSITION);
	assert_int_equal(model_pos(), 100);
	assert_int_equal(m.nsteps, 100 + 4 + 4);
	for (int i = 0; i < 104; i++)
		assert_int_equal(m.dirs[i], -1);
	for (int i = 104; i < 108; i++)
		assert_int_equal(m.dirs[i], 1);
	assert_near(st.position_deg, 45, 1e-9);
	/* a positive move after that goes straight */
	m.nsteps = 0;
	assert_int_equal(tt_move_to(t, 46), 0);
	wait_still(t, &st);
	assert_int_equal(m.nsteps, 2);
	assert_int_equal(model_pos(), 102);
	/* approaching from the negative side instead */
	tt_destroy(t);
	gpio_chip_close(drv);
	drv = setup_chip(false, 0);
	assert_int_equal(cfg_set(&cfg, "gpio_stepper", "approach", "negative", NULL, 0), 0);
	t = create();
	home_without_switch(t);
	assert_int_equal(tt_move_to(t, 10), 0);   /* to 22 steps, up past it to 26, back */
	wait_still(t, &st);
	assert_int_equal(model_pos(), 22);
	assert_int_equal(m.nsteps, 26 + 4);
	assert_int_equal(m.dirs[m.nsteps - 1], -1);
	tt_destroy(t);
	gpio_chip_close(drv);
}

static int cmp_i64(const void *a, const void *b)
{
	int64_t x = *(const int64_t *)a, y = *(const int64_t *)b;
	return x < y ? -1 : x > y;
}

/* The median interval between steps i..j (indices into the model's
 * record): robust to one late wake-up on a loaded machine. */
static double median_interval_ms(int64_t i, int64_t j)
{
	int64_t dt[64];
	int n = 0;
	for (int64_t k = i; k < j && n < 64; k++)
		dt[n++] = m.t_ns[k + 1] - m.t_ns[k];
	qsort(dt, (size_t)n, sizeof(dt[0]), cmp_i64);
	return (double)dt[n / 2] * 1e-6;
}

static void test_profile_shape(void **state)
{
	struct gpio_chip *drv = setup_chip(false, 0);
	struct tt *t = create();
	struct tt_status st;
	home_without_switch(t);
	assert_int_equal(tt_move_to(t, 180), 0);  /* 400 steps: 40 up, 320 cruise, 40 down */
	wait_still(t, &st);
	assert_int_equal(m.nsteps, 400);
	/* never a burst: however late the machine woke the pulse thread, no
	 * interval is much shorter than the plan's (a late step shifts the
	 * rest instead of being caught up) */
	for (int k = 1; k < 400; k++) {
		double plan = trapezoid_time(k + 1, 400, 800, 8000) - trapezoid_time(k, 400, 800, 8000);
		double got = (double)(m.t_ns[k] - m.t_ns[k - 1]) * 1e-9;
		if (got < 0.6 * plan)
			fail_msg("step %d came %.3f ms after the last, the plan says %.3f ms", k + 1, got * 1e3, plan * 1e3);
	}
	/* and never sooner than the plan: 2 x 0.1 s + 320 / 800 s from rest,
	 * the first step due sqrt(2/a) = 15.8 ms after the start */
	assert_true((double)(m.t_ns[399] - m.t_ns[0]) * 1e-9 > 0.6 - 0.0158 - 0.001);
	tt_destroy(t);
	gpio_chip_close(drv);
}

/* The plan itself, exactly (the timing of its execution is what
 * bench_gpio_pulses measures; on a loaded machine a unit test cannot). */
static void test_profile_plan(void **state)
{
	/* 400 steps at 800 steps/s, 8000 steps/s^2: 40 steps up, 320 cruise, 40 down */
	for (int s = 1; s <= 40; s++)
		assert_near(tt_gpio_profile_time(400, 800, 8000, s), sqrt(2.0 * s / 8000), 1e-12);
	for (int s = 41; s <= 360; s++)
		assert_near(tt_gpio_profile_time(400, 800, 8000, s) - tt_gpio_profile_time(400, 800, 8000, s - 1),
			    1.0 / 800, 1e-12);
	for (int s = 361; s <= 400; s++)
		assert_near(tt_gpio_profile_time(400, 800, 8000, s), 0.6 - sqrt(2.0 * (400 - s) / 8000), 1e-12);
	/* intervals shrink up to cruise and grow after it */
	for (int s = 2; s <= 400; s++) {
		double d = tt_gpio_profile_time(400, 800, 8000, s) - tt_gpio_profile_time(400, 800, 8000, s - 1);
		double prev = s > 2 ? tt_gpio_profile_time(400, 800, 8000, s - 1) - tt_gpio_profile_time(400, 800, 8000, s - 2) : 1;
		if (s <= 41)
			assert_true(d <= prev + 1e-12);
		if (s > 361)
			assert_true(d >= prev - 1e-12);
	}
	/* a move too short to reach full speed is a triangle: 50 steps peak
	 * at step 25 with sqrt(a n) = 632 steps/s, 2 sqrt(n/a) = 0.158 s */
	assert_near(tt_gpio_profile_time(50, 800, 8000, 25), sqrt(2.0 * 25 / 8000), 1e-12);
	assert_near(tt_gpio_profile_time(50, 800, 8000, 50), 2 * sqrt(50.0 / 8000), 1e-12);
	assert_near(tt_gpio_profile_time(1, 800, 8000, 1), 2 * sqrt(1.0 / 8000), 1e-12);
}

static void test_homing(void **state)
{
	/* power-on 37° above the switch: made at motor step -82 and below */
	struct gpio_chip *drv = setup_chip(true, -82);
	struct tt *t = create();
	struct tt_status st;
	assert_int_equal(tt_home(t), 0);
	assert_int_equal(tt_home(t), -EBUSY);
	wait_still(t, &st);
	if (st.state != TT_IN_POSITION)
		fail_msg("homing ended %s: %s", tt_state_name(st.state), st.fault);
	assert_true(st.homed);
	assert_near(st.position_deg, 0, 1e-9);
	/* home is the step that made the switch on the slow approach from above */
	assert_int_equal(model_pos(), -82);
	int64_t n = m.nsteps;
	assert_true(n > 82 + 2 * 7 && n < 20000);
	/* the last steps came at the slow speed (10°/s = 22.2 steps/s, 45 ms) */
	assert_true(median_interval_ms(n - 5, n - 1) > 40);
	assert_int_equal(m.dirs[n - 1], -1);
	/* moves count from there */
	assert_int_equal(tt_move_to(t, 10), 0);
	wait_still(t, &st);
	assert_int_equal(model_pos(), -82 + 22);
	/* again from there, and from inside the switch: the same step */
	assert_int_equal(tt_home(t), 0);
	wait_still(t, &st);
	assert_int_equal(st.state, TT_IN_POSITION);
	assert_int_equal(model_pos(), -82);
	pthread_mutex_lock(&m.lock);
	m.pos = -90;
	pthread_mutex_unlock(&m.lock);
	assert_int_equal(gpio_fake_drive(drv, HOME, 0, 0), 0);
	assert_int_equal(tt_home(t), 0);
	wait_still(t, &st);
	assert_int_equal(st.state, TT_IN_POSITION);
	assert_int_equal(model_pos(), -82);
	tt_destroy(t);
	gpio_chip_close(drv);
}

static void test_home_offset_and_direction(void **state)
{
	/* a switch on the positive side, made from step 50 on; the switch sits
	 * at table angle 90°, so home reads 90° and 100° is 22 steps on */
	struct gpio_chip *drv = setup_chip(true, 50);
	m.switch_side = 1;
	assert_int_equal(gpio_fake_drive(drv, HOME, 1, 0), 0);
	assert_int_equal(cfg_set(&cfg, "gpio_stepper", "home_direction", "positive", NULL, 0), 0);
	cfg.gpio_stepper.home_offset_deg = 90;
	struct tt *t = create();
	struct tt_status st;
	assert_int_equal(tt_home(t), 0);
	wait_still(t, &st);
	if (st.state != TT_IN_POSITION)
		fail_msg("homing ended %s: %s", tt_state_name(st.state), st.fault);
	assert_int_equal(model_pos(), 50);
	assert_int_equal(m.dirs[m.nsteps - 1], 1);
	assert_near(st.position_deg, 90, 1e-9);
	assert_int_equal(tt_move_to(t, 100), 0);
	wait_still(t, &st);
	assert_int_equal(model_pos(), 50 + 22);
	tt_destroy(t);
	gpio_chip_close(drv);
}

static void test_home_timeout(void **state)
{
	struct gpio_chip *drv = setup_chip(true, -1000000);   /* never made */
	cfg.turntable.home_timeout_s = 1;
	cfg.gpio_stepper.home_search_deg = 3600;
	cfg.gpio_stepper.home_speed_dps = 30;
	struct tt *t = create();
	struct tt_status st;
	assert_int_equal(tt_home(t), 0);
	wait_still(t, &st);
	assert_int_equal(st.state, TT_FAULT);
	assert_false(st.homed);
	assert_non_null(strstr(st.fault, "home switch fake:tt"));
	assert_non_null(strstr(st.fault, "not found within 1 s"));
	assert_int_equal(tt_move_to(t, 10), -EPERM);
	tt_destroy(t);
	gpio_chip_close(drv);
	/* and a search that runs out of travel first */
	drv = setup_chip(true, -1000000);
	cfg.gpio_stepper.home_search_deg = 20;
	t = create();
	assert_int_equal(tt_home(t), 0);
	wait_still(t, &st);
	assert_int_equal(st.state, TT_FAULT);
	assert_non_null(strstr(st.fault, "not found within 20° of travel"));
	assert_int_equal(model_pos(), -(int64_t)ceil(20 * STEPS_PER_DEG));
	tt_destroy(t);
	gpio_chip_close(drv);
}

static void test_stop_mid_move(void **state)
{
	struct gpio_chip *drv = setup_chip(false, 0);
	struct tt *t = create();
	struct tt_status st;
	home_without_switch(t);
	assert_int_equal(tt_move_to(t, 360), 0);   /* 800 steps, 1.1 s */
	/* stop at cruise speed, past 150° */
	for (int i = 0; i < 2000; i++) {
		assert_int_equal(tt_poll(t, &st), 0);
		if (st.position_deg >= 150)
			break;
		nanosleep(&(struct timespec){ 0, 1000000 }, NULL);
	}
	assert_int_equal(tt_stop(t), 0);
	int64_t at_stop = model_pos();
	wait_still(t, &st);
	assert_int_equal(st.state, TT_IDLE);       /* stopped short, not in position */
	assert_true(st.homed);
	int64_t n = m.nsteps;
	assert_true(n >= 333 && n < 800);
	assert_int_equal(model_pos(), n);
	assert_near(st.position_deg, (double)n / STEPS_PER_DEG, 1e-9);
	/* it decelerated over v^2 / 2a = 40 steps (and the few the thread made
	 * before it saw the request), not stopping dead nor running on */
	if (n - at_stop < 39 || n - at_stop > 60)
		fail_msg("%lld steps after the stop", (long long)(n - at_stop));
	/* and moves on from where it stands */
	assert_int_equal(tt_move_to(t, 0), 0);
	wait_still(t, &st);
	assert_int_equal(st.state, TT_IN_POSITION);
	assert_int_equal(model_pos(), 0);
	tt_destroy(t);
	gpio_chip_close(drv);
}

static void test_create_errors(void **state)
{
	char err[512];
	struct gpio_chip *drv = setup_chip(false, 0);
	strcpy(cfg.gpio_stepper.step_line, "GPIO99");
	assert_null(tt_create(&cfg, NULL, err, sizeof(err)));
	assert_non_null(strstr(err, "turntable gpio: step line: GPIO line 'GPIO99' on fake-tt"));
	assert_non_null(strstr(err, "no line has that name"));
	strcpy(cfg.gpio_stepper.step_line, "GPIO21");   /* the dir line too */
	assert_null(tt_create(&cfg, NULL, err, sizeof(err)));
	assert_non_null(strstr(err, "direction line"));
	assert_non_null(strstr(err, "in use"));
	strcpy(cfg.gpio_stepper.step_line, "GPIO20");
	strcpy(cfg.gpio_stepper.chip, "/dev/gpiochip-missing");
	assert_null(tt_create(&cfg, NULL, err, sizeof(err)));
	assert_non_null(strstr(err, "turntable gpio: GPIO chip '/dev/gpiochip-missing'"));
	/* nothing was left requested: a good config opens now */
	snprintf(cfg.gpio_stepper.chip, sizeof(cfg.gpio_stepper.chip), "fake:tt%d", chip_seq - 1);
	struct tt *t = create();
	tt_destroy(t);
	gpio_chip_close(drv);
}

int main(void)
{
	pthread_mutex_init(&m.lock, NULL);
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_step_counts_and_direction),
		cmocka_unit_test(test_inverted_direction),
		cmocka_unit_test(test_backlash_approach),
		cmocka_unit_test(test_profile_shape),
		cmocka_unit_test(test_profile_plan),
		cmocka_unit_test(test_homing),
		cmocka_unit_test(test_home_offset_and_direction),
		cmocka_unit_test(test_home_timeout),
		cmocka_unit_test(test_stop_mid_move),
		cmocka_unit_test(test_create_errors),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

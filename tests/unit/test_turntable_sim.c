/* test_turntable_sim.c - the simulated turntable: homing before moves,
 * trapezoidal timing, backlash and stop error on the true angle. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <time.h>
#include <cmocka.h>

#include "tm_test.h"

#include "tofmosaic/common/clock.h"
#include "tofmosaic/common/sim_rig.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/turntable/turntable.h"

static struct tm_config cfg;

static void base_config(void)
{
	memset(&cfg, 0, sizeof(cfg));
	assert_int_equal(cfg_set(&cfg, "turntable", "backend", "sim", NULL, 0), 0);
	cfg.turntable.speed_dps = 30;
	cfg.turntable.accel_dps2 = 60;
	cfg.sim_turntable.time_scale = 50;   /* 1 simulated second = 20 ms */
	cfg.sim_turntable.home_offset_deg = 37;
	cfg.sim.seed = 7;
}

/* Polls until the table is in position; returns the wall time it took [s]. */
static double wait_in_position(struct tt *t, struct tt_status *st)
{
	int64_t t0 = clock_mono_us();
	for (int i = 0; i < 100000; i++) {
		assert_int_equal(tt_poll(t, st), 0);
		if (st->state == TT_IN_POSITION)
			return (double)(clock_mono_us() - t0) * 1e-6;
		nanosleep(&(struct timespec){ 0, 200000 }, NULL);
	}
	fail_msg("never in position");
	return 0;
}

static void test_move_needs_home(void **state)
{
	char err[256];
	base_config();
	struct sim_rig *rig = sim_rig_new();
	struct tt *t = tt_create(&cfg, rig, err, sizeof(err));
	assert_non_null(t);
	assert_string_equal(tt_name(t), "sim");
	assert_int_equal(tt_move_to(t, 10), -EPERM);
	assert_near(sim_rig_angle(rig), 37.0, 1e-9);
	assert_int_equal(tt_home(t), 0);
	struct tt_status st;
	wait_in_position(t, &st);
	assert_true(st.homed);
	assert_near(sim_rig_angle(rig), 0.0, 1e-9);
	assert_int_equal(tt_move_to(t, NAN), -EINVAL);
	tt_destroy(t);
	sim_rig_free(rig);
}

static void test_trapezoid_timing(void **state)
{
	char err[256];
	base_config();
	struct tt *t = tt_create(&cfg, NULL, err, sizeof(err));
	struct tt_status st;
	assert_int_equal(tt_home(t), 0);
	wait_in_position(t, &st);
	/* 90° at 30°/s with 60°/s²: 0.5 s up, 2.5 s cruise, 0.5 s down = 3.5 s,
	 * i.e. 70 ms at time scale 50 */
	assert_int_equal(tt_move_to(t, 90), 0);
	assert_int_equal(tt_move_to(t, 80), -EBUSY);
	double took = wait_in_position(t, &st);
	assert_true(took > 0.060);   /* never sooner than the profile allows */
	assert_near(st.position_deg, 90.0, 1e-9);
	assert_near(st.commanded_deg, 90.0, 1e-9);
	tt_destroy(t);
}

static void test_backlash_and_noise(void **state)
{
	char err[256];
	base_config();
	cfg.sim_turntable.backlash_deg = 0.3;
	struct sim_rig *rig = sim_rig_new();
	struct tt *t = tt_create(&cfg, rig, err, sizeof(err));
	struct tt_status st;
	tt_home(t);
	wait_in_position(t, &st);
	tt_move_to(t, 10);
	wait_in_position(t, &st);
	assert_near(sim_rig_angle(rig), 10.0, 1e-9);   /* same direction as homing */
	tt_move_to(t, 5);
	wait_in_position(t, &st);
	assert_near(sim_rig_angle(rig), 5.3, 1e-9);    /* reversal: the slack shows */
	tt_move_to(t, 20);
	wait_in_position(t, &st);
	assert_near(sim_rig_angle(rig), 20.0, 1e-9);
	tt_destroy(t);

	/* stop error: spread of where moves end matches the configured sigma */
	cfg.sim_turntable.backlash_deg = 0;
	cfg.sim_turntable.angle_noise_deg = 0.05;
	cfg.sim_turntable.time_scale = 1000;
	t = tt_create(&cfg, rig, err, sizeof(err));
	tt_home(t);
	wait_in_position(t, &st);
	double s2 = 0;
	const int n = 200;
	for (int i = 1; i <= n; i++) {
		tt_move_to(t, i * 0.5);
		wait_in_position(t, &st);
		double e = sim_rig_angle(rig) - i * 0.5;
		s2 += e * e;
	}
	double sigma = sqrt(s2 / n);
	assert_true(sigma > 0.04 && sigma < 0.06);
	tt_destroy(t);
	sim_rig_free(rig);
}

static void test_stop_mid_move(void **state)
{
	char err[256];
	base_config();
	cfg.sim_turntable.time_scale = 1;
	struct sim_rig *rig = sim_rig_new();
	struct tt *t = tt_create(&cfg, rig, err, sizeof(err));
	struct tt_status st;
	cfg.sim_turntable.time_scale = 1000;
	tt_home(t);
	wait_in_position(t, &st);
	cfg.sim_turntable.time_scale = 1;
	tt_move_to(t, 180);   /* ~6.5 s real */
	nanosleep(&(struct timespec){ 0, 100000000 }, NULL);
	assert_int_equal(tt_stop(t), 0);
	assert_int_equal(tt_poll(t, &st), 0);
	assert_int_equal(st.state, TT_IDLE);
	assert_true(st.position_deg > 0 && st.position_deg < 180);
	double a = sim_rig_angle(rig);
	nanosleep(&(struct timespec){ 0, 50000000 }, NULL);
	assert_int_equal(tt_poll(t, &st), 0);
	assert_near(sim_rig_angle(rig), a, 1e-12);   /* it really stopped */
	tt_destroy(t);
	sim_rig_free(rig);
}

static void test_unknown_and_missing_backends(void **state)
{
	char err[256];
	base_config();
	assert_int_equal(cfg_set(&cfg, "turntable", "backend", "warp", err, sizeof(err)), -EINVAL);
	assert_string_equal(err, "[turntable] backend: bad value 'warp': expected one of sim|gpio|modbus");
	cfg.turntable.backend = 99;	/* past the table: only a caller writing the field can do this */
	assert_null(tt_create(&cfg, NULL, err, sizeof(err)));
	assert_non_null(strstr(err, "unknown backend 99"));
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_move_needs_home),
		cmocka_unit_test(test_trapezoid_timing),
		cmocka_unit_test(test_backlash_and_noise),
		cmocka_unit_test(test_stop_mid_move),
		cmocka_unit_test(test_unknown_and_missing_backends),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

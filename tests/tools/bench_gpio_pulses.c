/* bench_gpio_pulses - how accurately the GPIO stepper times its pulses.
 *
 * Runs moves of the gpio turntable on the fake chip, which stamps every
 * STEP edge with CLOCK_MONOTONIC when the pulse thread set it, and compares
 * the rising edges with the trapezoid T(k) computed here independently of
 * the backend:
 *   - interval error: (edge_k - edge_k-1) - (T(k) - T(k-1)), the jitter
 *     between neighbouring pulses, which is what the motor feels;
 *   - edge error: edge_k - (t0 + T(k)), t0 the median offset, over the
 *     moves in which the backend did not slip its schedule (a wake-up so
 *     late that it shifted the rest of the segment; counted);
 *   - the pulse width above step_pulse_us.
 * Prints median, p99 and max of each |error|.
 *
 *   bench_gpio_pulses [--deg D] [--moves N] [--speed DPS] [--accel DPS2]
 *                     [--microsteps M] [--rt PRIO]
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "stats.h"
#include "trapezoid.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/common/gpio.h"
#include "tofmosaic/turntable/turntable.h"
#include "turntable/turntable_private.h"

static double pct(double *v, int n, double p)
{
	qsort(v, (size_t)n, sizeof(*v), stats_cmp_double);
	int i = (int)ceil(p * n) - 1;
	return v[i < 0 ? 0 : i >= n ? n - 1 : i];
}

int main(int argc, char **argv)
{
	double deg = 90, speed = 90, accel = 360;
	int moves = 4, micro = 16, rt = 0;
	for (int i = 1; i + 1 < argc; i += 2) {
		if (!strcmp(argv[i], "--deg")) deg = atof(argv[i + 1]);
		else if (!strcmp(argv[i], "--moves")) moves = atoi(argv[i + 1]);
		else if (!strcmp(argv[i], "--speed")) speed = atof(argv[i + 1]);
		else if (!strcmp(argv[i], "--accel")) accel = atof(argv[i + 1]);
		else if (!strcmp(argv[i], "--microsteps")) micro = atoi(argv[i + 1]);
		else if (!strcmp(argv[i], "--rt")) rt = atoi(argv[i + 1]);
		else { fprintf(stderr, "bench_gpio_pulses: unknown option %s\n", argv[i]); return 2; }
	}
	struct tm_config cfg;
	cfg_defaults(&cfg);
	if (cfg_set(&cfg, "turntable", "backend", "gpio", NULL, 0) < 0)
		abort();
	cfg.turntable.speed_dps = speed;
	cfg.turntable.accel_dps2 = accel;
	strcpy(cfg.gpio_stepper.chip, "fake:bench");
	strcpy(cfg.gpio_stepper.home_line, "");
	cfg.gpio_stepper.microsteps = micro;
	cfg.gpio_stepper.realtime_priority = rt;
	cfg.gpio_stepper.backlash_deg = 0;
	double spd = cfg.gpio_stepper.steps_per_rev * micro * cfg.gpio_stepper.gear_ratio / 360.0;

	char err[512];
	struct gpio_chip *drv = gpio_chip_open("fake:bench", err, sizeof(err));
	struct tt *t = drv ? tt_create(&cfg, NULL, err, sizeof(err)) : NULL;
	if (!t) {
		fprintf(stderr, "bench_gpio_pulses: %s\n", err);
		return 1;
	}
	struct tt_status st;
	(void)tt_home(t);
	do {
		nanosleep(&(struct timespec){ 0, 1000000 }, NULL);
		tt_poll(t, &st);
	} while (st.state == TT_HOMING);

	size_t cap = 0, nerr = 0, nw = 0, nint = 0;
	double *errs = NULL, *widths = NULL, *ints = NULL;
	long total_steps = 0, slips = 0;
	int clean_moves = 0;
	for (int mv = 0; mv < moves; mv++) {
		gpio_fake_clear_edges(drv);
		struct tt_gpio_timing before, after;
		tt_gpio_timing(t, &before);
		double target = (mv % 2 == 0) ? deg : 0;
		if (tt_move_to(t, target) < 0)
			return 1;
		do {
			nanosleep(&(struct timespec){ 0, 5000000 }, NULL);
			tt_poll(t, &st);
		} while (st.state == TT_MOVING);
		tt_gpio_timing(t, &after);
		long slipped = after.slips - before.slips;
		slips += slipped;
		struct gpio_fake_edge *e;
		long ne = gpio_fake_edges(drv, 20, &e);   /* GPIO20, the default step line */
		long n = ne / 2;
		if (n != (long)llround(deg * spd)) {
			fprintf(stderr, "bench_gpio_pulses: %ld steps, expected %ld\n", n, (long)llround(deg * spd));
			return 1;
		}
		total_steps += n;
		if (nw + (size_t)n > cap) {
			cap = 2 * (nw + (size_t)n);
			errs = realloc(errs, cap * sizeof(*errs));
			widths = realloc(widths, cap * sizeof(*widths));
			ints = realloc(ints, cap * sizeof(*ints));
		}
		double v = speed * spd, a = accel * spd;
		for (long k = 1; k < n; k++)
			ints[nint++] = fabs((double)(e[2 * k].t_ns - e[2 * k - 2].t_ns) * 1e-9 -
					    (trapezoid_time((double)(k + 1), (double)n, v, a) -
					     trapezoid_time((double)k, (double)n, v, a))) * 1e6;
		double *off = malloc((size_t)n * sizeof(*off));
		for (long k = 0; k < n; k++)
			off[k] = (double)e[2 * k].t_ns * 1e-9 - trapezoid_time((double)(k + 1), (double)n, speed * spd,
									       accel * spd);
		double t0 = stats_median(off, (int)n);
		clean_moves += slipped == 0;
		for (long k = 0; k < n; k++) {
			if (slipped == 0)
				errs[nerr++] = fabs(off[k] - t0) * 1e6;
			widths[nw++] = (double)(e[2 * k + 1].t_ns - e[2 * k].t_ns) * 1e-3 - cfg.gpio_stepper.step_pulse_us;
		}
		free(off);
		free(e);
	}
	tt_destroy(t);
	gpio_chip_close(drv);
	printf("moves %d x %.0f deg at %.0f deg/s, %.0f deg/s^2, %d microsteps (%.0f steps/s cruise), %s\n", moves, deg,
	       speed, accel, micro, speed * spd, rt ? "SCHED_FIFO" : "normal scheduling");
	printf("step edges %ld, slips %ld\n", total_steps, slips);
	double med = pct(ints, (int)nint, 0.5), p99 = pct(ints, (int)nint, 0.99), mx = pct(ints, (int)nint, 1.0);
	printf("interval error [us]: median %.1f p99 %.1f max %.1f\n", med, p99, mx);
	if (nerr) {
		med = pct(errs, (int)nerr, 0.5), p99 = pct(errs, (int)nerr, 0.99), mx = pct(errs, (int)nerr, 1.0);
		printf("edge time error [us] (%d of %d moves without a slip): median %.1f p99 %.1f max %.1f\n", clean_moves,
		       moves, med, p99, mx);
	} else {
		printf("edge time error: every move slipped\n");
	}
	med = pct(widths, (int)nw, 0.5), p99 = pct(widths, (int)nw, 0.99), mx = pct(widths, (int)nw, 1.0);
	printf("pulse width excess over %d us [us]: median %.1f p99 %.1f max %.1f\n", cfg.gpio_stepper.step_pulse_us,
	       med, p99, mx);
	free(errs);
	free(widths);
	free(ints);
	return 0;
}

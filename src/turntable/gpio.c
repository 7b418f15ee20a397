/* gpio.c - the turntable on a step/dir stepper driver (A4988, DRV8825,
 * TMC2209 in step/dir mode ...) through the GPIO seam: step, direction and
 * enable lines, a home switch.
 *
 * Threads: tt_* calls come from the main thread and only post a job (home,
 * move, stop) under the lock and return. One pulse thread per table, started
 * in create and joined in destroy, runs the jobs: it owns the step, dir and
 * home lines while it runs; the lock guards the job, the state and the
 * position, which tt_poll copies out.
 *
 * Timing: a stepper's speed is the rate of its pulses, and a late pulse is a
 * jerk the mount feels. Every edge time comes from the closed form of the
 * trapezoidal profile, counted from the start of the segment, and the thread
 * sleeps to it with clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME). Relative
 * sleeps would add every wake-up delay to all later pulses (the profile would
 * stretch and the speed drift low); with absolute deadlines one late wake-up
 * delays one pulse, and the next is on time again. A wake-up later than a
 * quarter of a step's interval (its own or the next one's, the shorter) shifts the rest of the segment instead
 * (counted as a slip), so that the motor is never asked for a burst. The
 * jitter that is left (the kernel's wake-up latency) is measured on the
 * fake chip by build/testtools/bench_gpio_pulses. The thread asks for no timer slack;
 * realtime_priority puts it in SCHED_FIFO where other load would delay it.
 *
 * Homing: seek the switch at home_speed_dps (decelerating after it makes),
 * back off until it releases and home_backoff_deg further, then re-seek at
 * home_slow_dps and stop at the step it makes: that step is home_offset_deg.
 * The slow re-seek always meets the switch from the same side at the same
 * low speed, so home repeats as well as the switch does, whatever the fast
 * seek overshot.
 *
 * Backlash: every move ends travelling in the approach direction. A move
 * that would end the other way overshoots by backlash_deg and comes back,
 * so that the gear's slack is always taken up on the same side. */
#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <sched.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <time.h>

#include "tofmosaic/common/config_rows.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/common/gpio.h"
#include "tofmosaic/common/sim_rig.h"
#include "turntable/turntable_private.h"

enum job { JOB_NONE, JOB_HOME, JOB_MOVE, JOB_QUIT };
enum seg_end { SEG_DONE, SEG_STOPPED, SEG_FOUND, SEG_TIMEOUT, SEG_FAILED };
enum seek { SEEK_NONE, SEEK_MAKE, SEEK_RELEASE };

struct tt_gpio {
	struct tt base;
	const struct tm_config *cfg;
	struct sim_rig *rig;             /* a simulated camera looks from where the table is */
	struct gpio_chip *chip;
	struct gpio_line *step, *dir, *enable, *home;
	double steps_per_deg;
	double vmax, acc;                /* steps/s, steps/s^2 */
	int approach, home_sign;         /* +1 or -1 */
	int64_t backlash_steps;

	pthread_t thread;
	bool thread_started;
	pthread_mutex_t lock;
	pthread_cond_t cond;
	atomic_bool stop_req;
	/* under lock */
	enum job job;
	int64_t job_target;              /* steps */
	double job_timeout_s;            /* homing; read on the main thread, which reloads the config */
	enum tt_state state;
	bool homed;
	double commanded_deg;
	int64_t pos;                     /* steps; pos / steps_per_deg is the angle */
	char fault[128];
	struct tt_gpio_timing timing;    /* under lock */
	/* pulse thread only */
	int dir_level;                   /* -1 unknown */
	int last_dir;                    /* the direction of the last step, 0 none yet */
	int64_t home_deadline_ns;
};

/* The high time of a step pulse is a few microseconds: shorter than a
 * sleep's own wake-up cost, so it is waited out on the clock. */
#define SPIN_BELOW_NS 100000

static void spin_until(int64_t t_ns)
{
	while (clock_mono_ns() < t_ns)
		;
}

static void sleep_until(int64_t t_ns)
{
	struct timespec ts = { .tv_sec = t_ns / 1000000000, .tv_nsec = t_ns % 1000000000 };
	while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR)
		;
}

/* A trapezoidal profile over n steps from and to rest: the time [s] at which
 * step s (1..n) is due, and the speed [steps/s] there. */
struct profile {
	double n, a, vp, sa, ta, tc, total;
};

static void profile_init(struct profile *p, int64_t n, double vmax, double a)
{
	p->n = (double)n;
	p->a = a;
	p->vp = vmax;
	p->sa = vmax * vmax / (2 * a);
	if (2 * p->sa > p->n) { /* triangular: the peak speed is never reached */
		p->sa = p->n / 2;
		p->vp = sqrt(a * p->n);
	}
	p->ta = p->vp / a;
	p->tc = (p->n - 2 * p->sa) / p->vp;
	p->total = 2 * p->ta + p->tc;
}

static double profile_time(const struct profile *p, double s)
{
	if (s <= p->sa)
		return sqrt(2 * s / p->a);
	if (s <= p->n - p->sa)
		return p->ta + (s - p->sa) / p->vp;
	double r = p->n - s;
	return p->total - sqrt(2 * (r > 0 ? r : 0) / p->a);
}

double tt_gpio_profile_time(int64_t n, double vmax, double a, double s)
{
	struct profile p;
	profile_init(&p, n, vmax, a);
	return profile_time(&p, s);
}

static double profile_speed(const struct profile *p, double s)
{
	if (s <= p->sa)
		return sqrt(2 * p->a * s);
	if (s <= p->n - p->sa)
		return p->vp;
	return sqrt(2 * p->a * (p->n - s > 0 ? p->n - s : 0));
}

static void set_fault(struct tt_gpio *g, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void set_fault(struct tt_gpio *g, const char *fmt, ...)
{
	va_list ap;
	pthread_mutex_lock(&g->lock);
	va_start(ap, fmt);
	vsnprintf(g->fault, sizeof(g->fault), fmt, ap);
	va_end(ap);
	g->state = TT_FAULT;
	g->homed = false;
	pthread_mutex_unlock(&g->lock);
}

static int home_made(struct tt_gpio *g)
{
	return gpio_line_get(g->home);
}

/* Runs up to n steps in direction sign (+1/-1) on a trapezoid to vmax. With
 * a seek, stops at the step where the switch makes (SEEK_MAKE) or releases
 * (SEEK_RELEASE): at once when the speed allows (slow seeks), else with a
 * deceleration (decel_on_find). A stop request decelerates from the present
 * speed. Returns how it ended; *found_at is the position where the switch
 * changed. */
static enum seg_end run_segment(struct tt_gpio *g, int sign, int64_t n, double vmax, enum seek seek,
				bool decel_on_find, int64_t *found_at)
{
	const struct tm_config *cfg = g->cfg;
	enum seg_end end = SEG_DONE;
	if (n <= 0)
		return SEG_DONE;
	int level = (sign > 0) != cfg->gpio_stepper.invert_direction;
	int64_t t0 = clock_mono_ns();
	if (level != g->dir_level) {
		if (gpio_line_set(g->dir, level) < 0)
			return SEG_FAILED;
		g->dir_level = level;
		t0 += (int64_t)cfg->gpio_stepper.dir_setup_us * 1000;
	}
	struct profile p;
	profile_init(&p, n, vmax, g->acc);
	/* after a stop or a find: the deceleration from speed v at step base,
	 * time tb [s] (counted from t0) */
	bool braking = false;
	double prev_ts = 0;
	double bv = 0, btb = 0;
	int64_t bbase = 0, bn = 0;
	int64_t pulse_ns = (int64_t)cfg->gpio_stepper.step_pulse_us * 1000;
	for (int64_t k = 1; k <= n; k++) {
		if (seek != SEEK_NONE && !braking) {
			int made = home_made(g);
			if (made < 0)
				return SEG_FAILED;
			if ((seek == SEEK_MAKE) == (made == 1)) {
				pthread_mutex_lock(&g->lock);
				*found_at = g->pos;
				pthread_mutex_unlock(&g->lock);
				end = SEG_FOUND;
				if (!decel_on_find)
					break;
			}
		}
		if (!braking && (end == SEG_FOUND || atomic_load(&g->stop_req))) {
			if (end != SEG_FOUND)
				end = SEG_STOPPED;
			braking = true;
			bbase = k - 1;
			bv = profile_speed(&p, (double)bbase);
			btb = profile_time(&p, (double)bbase);
			bn = (int64_t)floor(bv * bv / (2 * g->acc));
			n = bbase + bn;
			if (k > n)
				break;
		}
		double ts;
		if (braking) {
			double j = (double)(k - bbase), disc = bv * bv - 2 * g->acc * j;
			ts = btb + (bv - sqrt(disc > 0 ? disc : 0)) / g->acc;
		} else {
			ts = profile_time(&p, (double)k);
		}
		int64_t due = t0 + (int64_t)llround(ts * 1e9);
		sleep_until(due);
		/* late by more than a quarter of this step's interval or of the
		 * next one's, whichever is shorter (the machine was busy): shift
		 * the rest of the segment instead of firing the overdue steps back
		 * to back, which would ask the motor for a burst of speed it
		 * cannot follow. The next interval counts too: while accelerating
		 * it is the shorter one (the first step's is 2.4 times the
		 * second's), and the lateness comes out of it. */
		int64_t late = clock_mono_ns() - due, interval = (int64_t)((ts - prev_ts) * 1e9);
		if (k < n) {
			double ts_next;
			if (braking) {
				double j = (double)(k + 1 - bbase), disc = bv * bv - 2 * g->acc * j;
				ts_next = btb + (bv - sqrt(disc > 0 ? disc : 0)) / g->acc;
			} else {
				ts_next = profile_time(&p, (double)(k + 1));
			}
			int64_t next = (int64_t)((ts_next - ts) * 1e9);
			if (next > 0 && next < interval)
				interval = next;
		}
		prev_ts = ts;
		if (late > interval / 4) {
			t0 += late;
			pthread_mutex_lock(&g->lock);
			g->timing.slips++;
			pthread_mutex_unlock(&g->lock);
		}
		if (gpio_line_set(g->step, 1) < 0)
			return SEG_FAILED;
		/* the width counts from when the line went high: a late wake-up
		 * must not shorten the pulse below what the driver needs */
		int64_t high = clock_mono_ns();
		if (pulse_ns < SPIN_BELOW_NS)
			spin_until(high + pulse_ns);
		else
			sleep_until(high + pulse_ns);
		if (gpio_line_set(g->step, 0) < 0)
			return SEG_FAILED;
		pthread_mutex_lock(&g->lock);
		g->pos += sign;
		g->timing.steps++;
		pthread_mutex_unlock(&g->lock);
		g->last_dir = sign;
		if (g->home_deadline_ns && clock_mono_ns() > g->home_deadline_ns && !braking) {
			end = SEG_TIMEOUT;
			braking = true;
			bbase = k;
			bv = profile_speed(&p, (double)bbase);
			btb = profile_time(&p, (double)bbase);
			bn = (int64_t)floor(bv * bv / (2 * g->acc));
			n = bbase + bn;
		}
	}
	return end;
}

static void finish(struct tt_gpio *g, enum tt_state st, bool homed)
{
	pthread_mutex_lock(&g->lock);
	g->state = st;
	g->homed = homed;
	pthread_mutex_unlock(&g->lock);
}

static void do_home(struct tt_gpio *g)
{
	const struct tm_config *cfg = g->cfg;
	int64_t zero = (int64_t)llround(cfg->gpio_stepper.home_offset_deg * g->steps_per_deg);
	if (!g->home) {
		pthread_mutex_lock(&g->lock);
		g->pos = zero;
		g->commanded_deg = cfg->gpio_stepper.home_offset_deg;
		pthread_mutex_unlock(&g->lock);
		finish(g, TT_IN_POSITION, true);
		return;
	}
	int64_t search = (int64_t)ceil(cfg->gpio_stepper.home_search_deg * g->steps_per_deg);
	double fast = cfg->gpio_stepper.home_speed_dps * g->steps_per_deg;
	double slow = cfg->gpio_stepper.home_slow_dps * g->steps_per_deg;
	int64_t backoff = (int64_t)llround(cfg->gpio_stepper.home_backoff_deg * g->steps_per_deg);
	int64_t at = 0;
	enum seg_end e = SEG_FAILED;
	pthread_mutex_lock(&g->lock);
	double timeout_s = g->job_timeout_s;
	pthread_mutex_unlock(&g->lock);
	g->home_deadline_ns = clock_mono_ns() + (int64_t)(timeout_s * 1e9);

	int made = home_made(g);
	if (made < 0)
		goto failed;
	if (!made) {
		e = run_segment(g, g->home_sign, search, fast, SEEK_MAKE, true, &at);
		if (e != SEG_FOUND)
			goto ended;
	}
	/* back off until the switch releases, then backoff further */
	e = run_segment(g, -g->home_sign, search, slow * 4 < fast ? slow * 4 : fast, SEEK_RELEASE, true, &at);
	if (e != SEG_FOUND)
		goto ended;
	e = run_segment(g, -g->home_sign, backoff, fast, SEEK_NONE, false, &at);
	if (e != SEG_DONE)
		goto ended;
	/* the slow re-seek stops on the step that makes the switch */
	e = run_segment(g, g->home_sign, backoff + search, slow, SEEK_MAKE, false, &at);
	if (e != SEG_FOUND)
		goto ended;
	g->home_deadline_ns = 0;
	pthread_mutex_lock(&g->lock);
	g->pos = zero;
	g->commanded_deg = cfg->gpio_stepper.home_offset_deg;
	pthread_mutex_unlock(&g->lock);
	finish(g, TT_IN_POSITION, true);
	return;
ended:
	g->home_deadline_ns = 0;
	if (e == SEG_STOPPED) {
		finish(g, TT_IDLE, false);
	} else if (e == SEG_TIMEOUT) {
		set_fault(g, "home switch %s not found within %.0f s", gpio_line_describe(g->home), timeout_s);
	} else if (e == SEG_DONE) {
		set_fault(g, "home switch %s not found within %.0f° of travel", gpio_line_describe(g->home),
			  cfg->gpio_stepper.home_search_deg);
	} else {
failed:
		g->home_deadline_ns = 0;
		set_fault(g, "GPIO failed while homing: %s", strerror(errno));
	}
}

static void do_move(struct tt_gpio *g, int64_t target)
{
	pthread_mutex_lock(&g->lock);
	int64_t pos = g->pos;
	pthread_mutex_unlock(&g->lock);
	int64_t d = target - pos, at;
	int sign = d > 0 ? 1 : -1;
	/* a move that ends in the approach direction and takes up any slack
	 * left by a reversal goes straight; anything else overshoots */
	bool direct = g->backlash_steps == 0 ||
		      (d != 0 && sign == g->approach && (g->last_dir == g->approach || llabs(d) >= g->backlash_steps)) ||
		      (d == 0 && g->last_dir == g->approach);
	enum seg_end e = SEG_DONE;
	if (direct) {
		e = run_segment(g, sign, llabs(d), g->vmax, SEEK_NONE, false, &at);
	} else {
		int64_t via = target - g->approach * g->backlash_steps;
		e = run_segment(g, via > pos ? 1 : -1, llabs(via - pos), g->vmax, SEEK_NONE, false, &at);
		if (e == SEG_DONE)
			e = run_segment(g, g->approach, g->backlash_steps, g->vmax, SEEK_NONE, false, &at);
	}
	if (e == SEG_DONE)
		finish(g, TT_IN_POSITION, true);
	else if (e == SEG_STOPPED)
		finish(g, TT_IDLE, true);
	else
		set_fault(g, "GPIO failed while moving: %s", strerror(errno));
}

static void *pulse_main(void *arg)
{
	struct tt_gpio *g = arg;
	/* a normal thread's timer slack (50 us) would let the kernel wake it
	 * up to that late on purpose; a pulse train wants none */
	(void)prctl(PR_SET_TIMERSLACK, 1UL, 0UL, 0UL, 0UL);
	for (;;) {
		pthread_mutex_lock(&g->lock);
		while (g->job == JOB_NONE)
			pthread_cond_wait(&g->cond, &g->lock);
		enum job job = g->job;
		int64_t target = g->job_target;
		g->job = job == JOB_QUIT ? JOB_QUIT : JOB_NONE;
		pthread_mutex_unlock(&g->lock);
		if (job == JOB_QUIT)
			break;
		if (job == JOB_HOME)
			do_home(g);
		else
			do_move(g, target);
	}
	return NULL;
}

static int post(struct tt_gpio *g, enum job job, int64_t target, enum tt_state st)
{
	pthread_mutex_lock(&g->lock);
	if (g->state == TT_MOVING || g->state == TT_HOMING) {
		pthread_mutex_unlock(&g->lock);
		return -EBUSY;
	}
	if (job == JOB_MOVE && !g->homed) {
		pthread_mutex_unlock(&g->lock);
		return -EPERM;
	}
	atomic_store(&g->stop_req, false);
	g->job = job;
	g->job_target = target;
	g->job_timeout_s = g->cfg->turntable.home_timeout_s;
	g->state = st;
	g->fault[0] = '\0';
	if (job == JOB_HOME)
		g->homed = false;
	pthread_cond_signal(&g->cond);
	pthread_mutex_unlock(&g->lock);
	return 0;
}

static int gpio_home(struct tt *t)
{
	struct tt_gpio *g = container_of(t, struct tt_gpio, base);
	return post(g, JOB_HOME, 0, TT_HOMING);
}

static int gpio_move_to(struct tt *t, double deg)
{
	struct tt_gpio *g = container_of(t, struct tt_gpio, base);
	if (!isfinite(deg) || fabs(deg) > 1e6)
		return -EINVAL;
	int64_t target = (int64_t)llround(deg * g->steps_per_deg);
	pthread_mutex_lock(&g->lock);
	bool ok = g->homed && g->state != TT_MOVING && g->state != TT_HOMING;
	if (ok)
		g->commanded_deg = deg;
	pthread_mutex_unlock(&g->lock);
	return post(g, JOB_MOVE, target, TT_MOVING);
}

static int gpio_stop(struct tt *t)
{
	struct tt_gpio *g = container_of(t, struct tt_gpio, base);
	/* the pulse thread decelerates from its present speed; tt_poll says
	 * idle once the table stands */
	atomic_store(&g->stop_req, true);
	pthread_mutex_lock(&g->lock);
	if (g->job == JOB_HOME || g->job == JOB_MOVE) { /* posted, not yet taken */
		g->job = JOB_NONE;
		g->state = TT_IDLE;
	}
	pthread_mutex_unlock(&g->lock);
	return 0;
}

static int gpio_poll(struct tt *t, struct tt_status *out)
{
	struct tt_gpio *g = container_of(t, struct tt_gpio, base);
	memset(out, 0, sizeof(*out));
	pthread_mutex_lock(&g->lock);
	out->state = g->state;
	out->homed = g->homed;
	out->commanded_deg = g->commanded_deg;
	out->position_deg = (double)g->pos / g->steps_per_deg;
	snprintf(out->fault, sizeof(out->fault), "%s", g->fault);
	pthread_mutex_unlock(&g->lock);
	if (g->rig)
		sim_rig_set_angle(g->rig, out->position_deg);
	return 0;
}

static void gpio_destroy(struct tt *t)
{
	struct tt_gpio *g = container_of(t, struct tt_gpio, base);
	if (g->thread_started) {
		/* stop first (decelerating), then let the thread go */
		(void)gpio_stop(t);
		pthread_mutex_lock(&g->lock);
		g->job = JOB_QUIT;
		pthread_cond_signal(&g->cond);
		pthread_mutex_unlock(&g->lock);
		pthread_join(g->thread, NULL);
	}
	if (g->enable)
		(void)gpio_line_set(g->enable, 0);
	gpio_line_release(g->enable);
	gpio_line_release(g->home);
	gpio_line_release(g->dir);
	gpio_line_release(g->step);
	gpio_chip_close(g->chip);
	pthread_cond_destroy(&g->cond);
	pthread_mutex_destroy(&g->lock);
	free(g);
}

static struct gpio_line *request(struct tt_gpio *g, const char *line, const char *what, enum gpio_dir dir,
				 bool active_low, int initial, enum gpio_bias bias, char *err, size_t errlen)
{
	char why[400];
	struct gpio_line_config lc = { .line = line, .dir = dir, .active_low = active_low, .initial = initial,
				       .bias = dir == GPIO_INPUT ? bias : GPIO_BIAS_AS_IS,
				       .consumer = "tofmosaic-turntable" };
	struct gpio_line *l = gpio_line_request(g->chip, &lc, why, sizeof(why));
	if (!l)
		snprintf(err, errlen, "turntable gpio: %s: %s", what, why);
	return l;
}

static struct tt *gpio_create(const struct tm_config *cfg, struct sim_rig *rig, char *err, size_t errlen)
{
	const __typeof__(cfg->gpio_stepper) *c = &cfg->gpio_stepper;
	char why[400];
	int rc;
	struct tt_gpio *g = calloc(1, sizeof(*g));
	if (!g) {
		snprintf(err, errlen, "turntable gpio: out of memory");
		errno = ENOMEM;
		return NULL;
	}
	g->cfg = cfg;
	g->rig = rig;
	pthread_mutex_init(&g->lock, NULL);
	pthread_cond_init(&g->cond, NULL);
	g->steps_per_deg = (double)c->steps_per_rev * c->microsteps * c->gear_ratio / 360.0;
	g->vmax = cfg->turntable.speed_dps * g->steps_per_deg;
	g->acc = cfg->turntable.accel_dps2 * g->steps_per_deg;
	g->approach = c->approach == CFG_DIR_NEGATIVE ? -1 : 1;
	g->home_sign = c->home_direction == CFG_DIR_POSITIVE ? 1 : -1;
	g->backlash_steps = (int64_t)llround(c->backlash_deg * g->steps_per_deg);
	g->dir_level = -1;
	g->state = TT_IDLE;
	if (!(g->chip = gpio_chip_open(c->chip, why, sizeof(why)))) {
		rc = errno;
		snprintf(err, errlen, "turntable gpio: %s", why);
		goto fail;
	}
	if (!(g->step = request(g, c->step_line, "step line", GPIO_OUTPUT, false, 0, 0, err, errlen)) ||
	    !(g->dir = request(g, c->dir_line, "direction line", GPIO_OUTPUT, false, 0, 0, err, errlen)) ||
	    (c->enable_line[0] && !(g->enable = request(g, c->enable_line, "enable line", GPIO_OUTPUT,
							 c->enable_active_low, 1, 0, err, errlen))) ||
	    (c->home_line[0] && !(g->home = request(g, c->home_line, "home switch", GPIO_INPUT, c->home_active_low,
						     0, gpio_bias_of(c->home_pull), err, errlen)))) {
		rc = errno;
		goto fail;
	}
	if ((rc = pthread_create(&g->thread, NULL, pulse_main, g)) != 0) {
		snprintf(err, errlen, "turntable gpio: pulse thread: %s", strerror(rc));
		goto fail;
	}
	g->thread_started = true;
	if (c->realtime_priority > 0) {
		struct sched_param sp = { .sched_priority = c->realtime_priority };
		if ((rc = pthread_setschedparam(g->thread, SCHED_FIFO, &sp)) != 0) {
			snprintf(err, errlen,
				 "turntable gpio: realtime_priority %d: %s (needs LimitRTPRIO or CAP_SYS_NICE and, under "
				 "tofmosaicd.service, a drop-in with RestrictRealtime=no and SystemCallFilter=@resources: "
				 "the unit's header; 0 turns it off)",
				 c->realtime_priority, strerror(rc));
			goto fail;
		}
	}
	return &g->base;
fail:
	gpio_destroy(&g->base);
	errno = rc ? rc : EIO;
	return NULL;
}

int tt_gpio_timing(struct tt *t, struct tt_gpio_timing *out)
{
	if (t->ops != &tt_gpio_ops)
		return -EINVAL;
	struct tt_gpio *g = container_of(t, struct tt_gpio, base);
	pthread_mutex_lock(&g->lock);
	*out = g->timing;
	pthread_mutex_unlock(&g->lock);
	return 0;
}

/* selftest's fix lines for a step/dir table (src/cli/selftest.c gives the rest) */
static const char *gpio_fix(const struct tm_config *cfg, int err, const char *fault)
{
	if (err == ETIMEDOUT || err == EAGAIN)
		return "the table did not get there: check the home switch's wiring and polarity "
		       "([gpio_stepper] home_line, home_active_low), the driver's power and enable line, "
		       "and [turntable] home_timeout_s";
	return NULL;
}

CFG_LABELS(direction_label, [CFG_DIR_NEGATIVE] = "negative", [CFG_DIR_POSITIVE] = "positive")

static const struct cfg_key gpio_stepper_keys[] = {
	/* [gpio_stepper]: the turntable backend "gpio", a step/dir driver */
	K_STR(gpio_stepper, chip, "gpiochip0", RESTART,
	      "GPIO chip: path, name, number or label (Pi 5: pinctrl-rp1); fake:NAME is the test-only fake chip",
	      cfg_check_not_empty),
	K_STR(gpio_stepper, step_line, "GPIO20", RESTART, "Step line: offset or name", cfg_check_not_empty),
	K_STR(gpio_stepper, dir_line, "GPIO21", RESTART, "Direction line: offset or name", cfg_check_not_empty),
	K_STR(gpio_stepper, enable_line, "GPIO16", RESTART,
	      "Driver enable line: offset or name (empty: none, the driver is always on)", NULL),
	K_BOOL(gpio_stepper, enable_active_low, "true", RESTART,
	       "The enable line is active low (A4988, DRV8825, TMC2209 EN pins are)"),
	K_STR(gpio_stepper, home_line, "GPIO26", RESTART,
	      "Home switch line: offset or name (empty: none, homing takes the present position as home)", NULL),
	K_BOOL(gpio_stepper, home_active_low, "true", RESTART,
	       "The home switch pulls its line low when made (a switch to ground with a pull-up)"),
	K_ENUM(gpio_stepper, home_pull, "up", cfg_pull_label, RESTART, "Bias on the home switch line"),
	K_INT(gpio_stepper, steps_per_rev, "200", 1, 100000, RESTART, "Full steps per motor revolution"),
	K_INT(gpio_stepper, microsteps, "16", 1, 256, RESTART, "Microsteps per full step, as set on the driver"),
	K_DBL(gpio_stepper, gear_ratio, "1", 0.01, 1000, RESTART, "Motor revolutions per table revolution [1]"),
	K_BOOL(gpio_stepper, invert_direction, "false", RESTART,
	       "false: a positive (clockwise from above) turn drives the direction line high; true: low"),
	K_INT(gpio_stepper, step_pulse_us, "5", 1, 1000, RESTART, "Width of a step pulse [us]"),
	K_INT(gpio_stepper, dir_setup_us, "20", 0, 10000, RESTART,
	      "Wait between a direction change and the next step pulse [us]"),
	K_ENUM(gpio_stepper, home_direction, "negative", direction_label, RESTART,
	       "Which way homing seeks the switch"),
	K_DBL(gpio_stepper, home_speed_dps, "20", 0.1, 720, RESTART, "Speed of the first seek for the switch [deg/s]"),
	K_DBL(gpio_stepper, home_slow_dps, "2", 0.01, 100, RESTART,
	      "Speed of the slow re-seek that fixes the home position [deg/s]"),
	K_DBL(gpio_stepper, home_backoff_deg, "3", 0, 90, RESTART,
	      "Back off this far past the switch's release before the slow re-seek [deg]"),
	K_DBL(gpio_stepper, home_search_deg, "400", 1, 3600, RESTART,
	      "The switch must be found within this much travel [deg]"),
	K_DBL(gpio_stepper, home_offset_deg, "0", -360, 360, RESTART, "Table angle at the home switch [deg]"),
	K_DBL(gpio_stepper, backlash_deg, "0.5", 0, 10, RESTART,
	      "Overshoot so that every stop is approached from the same side (0: off) [deg]"),
	K_ENUM(gpio_stepper, approach, "positive", direction_label, RESTART,
	       "The side every stop is approached from"),
	K_INT(gpio_stepper, realtime_priority, "0", 0, 99, RESTART,
	      "SCHED_FIFO priority of the step pulse thread (0: normal scheduling; needs CAP_SYS_NICE)"),
	{ 0 }
};

const struct tt_ops tt_gpio_ops = {
	.keys = gpio_stepper_keys,
	.name = "gpio",
	.fix = gpio_fix,
	.create = gpio_create,
	.home = gpio_home,
	.move_to = gpio_move_to,
	.stop = gpio_stop,
	.poll = gpio_poll,
	.destroy = gpio_destroy,
};

/* sim.c - a simulated turntable: trapezoidal moves in (scaled) real time,
 * homing from an unknown power-on angle, and a true angle that differs from
 * the commanded one the way a geared table does: backlash on reversals and a
 * little random error where each move really stops. The true angle goes to
 * the sim rig, where the simulated camera looks from. */
#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/common/clock.h"
#include "tofmosaic/common/config_rows.h"
#include "tofmosaic/common/sim_rig.h"
#include "turntable/turntable_private.h"

struct tt_sim {
	struct tt base;
	const struct tm_config *cfg;
	struct sim_rig *rig;
	uint64_t rng;
	enum tt_state state;
	bool homed;
	/* the current (or last) move, in motor degrees */
	double from_deg, to_deg;
	double t_start_s, t_total_s;   /* sim seconds */
	double vmax, acc;              /* of this move */
	/* true = motor + slack + stop error; slack is 0 after a positive move
	 * (the approach direction of homing) and +backlash after a negative one */
	double slack_from, slack_to;
	double err_from, err_to;
	double motor_deg;              /* where the motor is now */
};

static double sim_now_s(const struct tt_sim *s)
{
	return (double)clock_mono_us() * 1e-6 * s->cfg->sim_turntable.time_scale;
}

static double rng_gauss(uint64_t *state)
{
	/* splitmix64 -> two uniforms -> Box-Muller */
	double u[2];
	for (int i = 0; i < 2; i++) {
		uint64_t z = (*state += 0x9e3779b97f4a7c15ull);
		z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
		z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
		z ^= z >> 31;
		u[i] = ((double)(z >> 11) + 0.5) / 9007199254740992.0;
	}
	return sqrt(-2.0 * log(u[0])) * cos(2.0 * M_PI * u[1]);
}

/* Distance covered after t seconds of a trapezoidal move of length d. */
static double profile(double d, double vmax, double acc, double t)
{
	double ta = vmax / acc;
	if (d < vmax * ta) { /* triangular: never reaches vmax */
		ta = sqrt(d / acc);
		vmax = acc * ta;
	}
	double tc = (d - vmax * ta) / vmax;
	if (t <= 0)
		return 0;
	if (t < ta)
		return 0.5 * acc * t * t;
	if (t < ta + tc)
		return 0.5 * acc * ta * ta + vmax * (t - ta);
	double tt = t - ta - tc;
	if (tt >= ta)
		return d;
	return d - 0.5 * acc * (ta - tt) * (ta - tt);
}

static double profile_duration(double d, double vmax, double acc)
{
	double ta = vmax / acc;
	if (d < vmax * ta)
		return 2.0 * sqrt(d / acc);
	return 2.0 * ta + (d - vmax * ta) / vmax;
}

static void start_motion(struct tt_sim *s, double to_deg, enum tt_state st)
{
	double now = sim_now_s(s);
	double d = fabs(to_deg - s->motor_deg);
	s->from_deg = s->motor_deg;
	s->to_deg = to_deg;
	s->vmax = s->cfg->turntable.speed_dps;
	s->acc = s->cfg->turntable.accel_dps2;
	s->t_start_s = now;
	s->t_total_s = d > 0 ? profile_duration(d, s->vmax, s->acc) : 0;
	s->slack_from = s->slack_to;
	s->err_from = s->err_to;
	if (to_deg > s->from_deg)
		s->slack_to = 0;
	else if (to_deg < s->from_deg)
		s->slack_to = s->cfg->sim_turntable.backlash_deg;
	s->err_to = s->cfg->sim_turntable.angle_noise_deg * rng_gauss(&s->rng);
	s->state = st;
}

static void update(struct tt_sim *s)
{
	if (s->state != TT_MOVING && s->state != TT_HOMING)
		return;
	double t = sim_now_s(s) - s->t_start_s;
	double d = fabs(s->to_deg - s->from_deg);
	double frac = 1.0;
	if (t < s->t_total_s && d > 0)
		frac = profile(d, s->vmax, s->acc, t) / d;
	s->motor_deg = s->from_deg + (s->to_deg - s->from_deg) * frac;
	double slack = s->slack_from + (s->slack_to - s->slack_from) * frac;
	double err = s->err_from + (s->err_to - s->err_from) * frac;
	if (s->rig)
		sim_rig_set_angle(s->rig, s->motor_deg + slack + err);
	if (frac >= 1.0) {
		if (s->state == TT_HOMING) {
			/* the switch is at true 0; homing defines the motor zero there */
			s->homed = true;
			s->motor_deg = 0;
			s->slack_to = s->slack_from = 0;
			s->err_to = s->err_from = 0;
			if (s->rig)
				sim_rig_set_angle(s->rig, 0);
		}
		s->state = TT_IN_POSITION;
	}
}

static struct tt *sim_create(const struct tm_config *cfg, struct sim_rig *rig, char *err, size_t errlen)
{
	struct tt_sim *s = calloc(1, sizeof(*s));
	if (!s) {
		snprintf(err, errlen, "turntable sim: out of memory");
		errno = ENOMEM;
		return NULL;
	}
	s->cfg = cfg;
	s->rig = rig;
	s->rng = 0x5eed0000u ^ cfg->sim.seed;
	s->state = TT_IDLE;
	/* before homing the motor count means nothing; the table sits at the
	 * power-on angle */
	s->motor_deg = cfg->sim_turntable.home_offset_deg;
	if (rig)
		sim_rig_set_angle(rig, s->motor_deg);
	return &s->base;
}

static int sim_home(struct tt *t)
{
	struct tt_sim *s = container_of(t, struct tt_sim, base);
	update(s);
	s->homed = false;
	start_motion(s, 0.0, TT_HOMING);
	return 0;
}

static int sim_move_to(struct tt *t, double deg)
{
	struct tt_sim *s = container_of(t, struct tt_sim, base);
	if (!isfinite(deg))
		return -EINVAL;
	update(s);
	if (!s->homed)
		return -EPERM;
	if (s->state == TT_HOMING || s->state == TT_MOVING)
		return -EBUSY;
	start_motion(s, deg, TT_MOVING);
	return 0;
}

static int sim_stop(struct tt *t)
{
	struct tt_sim *s = container_of(t, struct tt_sim, base);
	update(s);
	if (s->state == TT_MOVING || s->state == TT_HOMING) {
		/* an abrupt stop: wherever the motor is now */
		if (s->state == TT_HOMING)
			s->homed = false;
		s->to_deg = s->from_deg = s->motor_deg;
		s->state = TT_IDLE;
	}
	return 0;
}

static int sim_poll(struct tt *t, struct tt_status *out)
{
	struct tt_sim *s = container_of(t, struct tt_sim, base);
	update(s);
	memset(out, 0, sizeof(*out));
	out->state = s->state;
	out->homed = s->homed;
	out->commanded_deg = s->to_deg;
	out->position_deg = s->motor_deg;
	return 0;
}

static void sim_destroy(struct tt *t)
{
	free(container_of(t, struct tt_sim, base));
}

static const struct cfg_key sim_turntable_keys[] = {
	K_DBL(sim_turntable, time_scale, "1", 0.01, 1000, RESTART,
	      "The simulated mechanics run this many times faster than real time [1]"),
	K_DBL(sim_turntable, backlash_deg, "0.1", 0, 10, RESTART, "Lost motion on a reversal [deg]"),
	K_DBL(sim_turntable, angle_noise_deg, "0.02", 0, 5, RESTART,
	      "Sigma of where a move really stops [deg]"),
	K_DBL(sim_turntable, home_offset_deg, "37", -360, 360, RESTART,
	      "Table angle at power-on, before homing [deg]"),
	{ 0 }
};

const struct tt_ops tt_sim_ops = {
	.keys = sim_turntable_keys,
	.name = "sim",
	.caps = TT_CAP_USES_RIG,
	.create = sim_create,
	.home = sim_home,
	.move_to = sim_move_to,
	.stop = sim_stop,
	.poll = sim_poll,
	.destroy = sim_destroy,
};

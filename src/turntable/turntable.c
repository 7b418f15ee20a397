/* turntable.c - the backend table, the [turntable] rows and the one-line wrappers. */
#include <errno.h>
#include <stdio.h>
#include <string.h>

#include "tofmosaic/common/config_rows.h"
#include "turntable/turntable_private.h"

/* The backends, by their ops: a new one is its file and one line here.
 * [turntable] backend holds an index into this table, and its labels are
 * the ops' names. */
static const struct tt_ops *const backends[] = {
	&tt_sim_ops,
	&tt_gpio_ops,
	&tt_modbus_ops,
};
#define NBACKENDS (sizeof(backends) / sizeof(backends[0]))

static const char *tt_backend_label(int i)
{
	return i >= 0 && (size_t)i < NBACKENDS ? backends[i]->name : NULL;
}

const struct cfg_key tt_keys[] = {
	K_ENUM(turntable, backend, "sim", tt_backend_label, RESTART, "Turntable drive"),
	K_DBL(turntable, speed_dps, "30", 0.1, 720, RESTART, "Cruise speed [deg/s]"),
	K_DBL(turntable, accel_dps2, "60", 0.1, 10000, RESTART,
	      "Acceleration and deceleration [deg/s^2]"),
	K_DBL(turntable, home_timeout_s, "60", 1, 600, RELOAD, "Homing must finish within this [s]"),
	K_DBL(turntable, move_timeout_s, "30", 1, 600, RELOAD, "Each move must finish within this [s]"),
	K_STR(turntable, calibration, "", RELOAD,
	      "Calibration from 'tofmosaic calibrate' (JSON file; empty: none, the prior is a bare turn about camera y)",
	      NULL),
	K_BOOL(turntable, learn, "true", RELOAD,
	       "Keep the rig's calibration in [store] root/.rig.json, refined by every good scan (used when calibration is empty)"),
	{ 0 }
};

size_t tt_backend_count(void)
{
	return NBACKENDS;
}

const struct cfg_key *tt_backend_keys(size_t i)
{
	return i < NBACKENDS ? backends[i]->keys : NULL;
}

/* The ops of the backend cfg names, or NULL. */
static const struct tt_ops *configured(const struct tm_config *cfg)
{
	return tt_backend_label(cfg->turntable.backend) ? backends[cfg->turntable.backend] : NULL;
}

const char *tt_backend_name(const struct tm_config *cfg)
{
	const char *name = tt_backend_label(cfg->turntable.backend);
	return name ? name : "?";
}

unsigned tt_caps(const struct tm_config *cfg)
{
	const struct tt_ops *ops = configured(cfg);
	return ops ? ops->caps : 0;
}

const char *tt_fix(const struct tm_config *cfg, int err, const char *fault)
{
	const struct tt_ops *ops = configured(cfg);
	return ops && ops->fix ? ops->fix(cfg, err, fault) : NULL;
}

struct tt *tt_create(const struct tm_config *cfg, struct sim_rig *rig, char *err, size_t errlen)
{
	const struct tt_ops *ops = configured(cfg);
	if (!ops) {
		snprintf(err, errlen, "turntable: unknown backend %d", cfg->turntable.backend);
		errno = EINVAL;
		return NULL;
	}
	struct tt *t = ops->create(cfg, rig, err, errlen);
	if (t)
		t->ops = ops;
	return t;
}

int tt_home(struct tt *t)
{
	return t->ops->home(t);
}

int tt_move_to(struct tt *t, double deg)
{
	return t->ops->move_to(t, deg);
}

int tt_stop(struct tt *t)
{
	return t->ops->stop ? t->ops->stop(t) : 0;
}

int tt_poll(struct tt *t, struct tt_status *out)
{
	return t->ops->poll(t, out);
}

int tt_reaches(struct tt *t, double from_deg, double to_deg, char *why, size_t n)
{
	return t->ops->reaches ? t->ops->reaches(t, from_deg, to_deg, why, n) : 0;
}

const char *tt_name(const struct tt *t)
{
	return t->ops->name;
}

const char *tt_error(struct tt *t, int rc, char *buf, size_t n)
{
	struct tt_status st;
	if (t && tt_poll(t, &st) == 0 && st.state == TT_FAULT && st.fault[0])
		snprintf(buf, n, "%s", st.fault);
	else
		snprintf(buf, n, "%s", strerror(rc < 0 ? -rc : rc));
	return buf;
}

void tt_destroy(struct tt *t)
{
	if (t)
		t->ops->destroy(t);
}

const char *tt_state_name(enum tt_state s)
{
	switch (s) {
	case TT_IDLE: return "idle";
	case TT_HOMING: return "homing";
	case TT_MOVING: return "moving";
	case TT_IN_POSITION: return "in position";
	case TT_FAULT: return "fault";
	}
	return "?";
}

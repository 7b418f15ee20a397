/* turntable.c - the backend table and the one-line wrappers. */
#include <errno.h>
#include <stdio.h>
#include <string.h>

#include "tofmosaic/common/config.h"
#include "turntable/turntable_private.h"

static const struct backend {
	const char *name;
	const struct tt_ops *ops;
	const char *missing;
} backends[] = {
	{ "sim", &tt_sim_ops, NULL },
	{ "gpio", &tt_gpio_ops, NULL },
	{ "modbus", &tt_modbus_ops, NULL },
};

/* The row of the backend cfg names, or NULL. */
static const struct backend *row(const struct tm_config *cfg)
{
	for (size_t i = 0; i < sizeof(backends) / sizeof(backends[0]); i++)
		if (strcmp(backends[i].name, cfg->turntable.backend) == 0)
			return &backends[i];
	return NULL;
}

/* Its ops, or NULL (unknown, or not built in). */
static const struct tt_ops *configured(const struct tm_config *cfg)
{
	const struct backend *b = row(cfg);
	return b ? b->ops : NULL;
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
	const struct backend *b = row(cfg);
	if (!b) {
		snprintf(err, errlen, "turntable: unknown backend '%s'", cfg->turntable.backend);
		errno = EINVAL;
		return NULL;
	}
	if (!b->ops) {
		snprintf(err, errlen, "turntable %s: %s", b->name, b->missing);
		errno = ENOTSUP;
		return NULL;
	}
	struct tt *t = b->ops->create(cfg, rig, err, errlen);
	if (t)
		t->ops = b->ops;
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

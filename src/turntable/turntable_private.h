/* turntable_private.h - what a turntable backend implements; see
 * camera_private.h for the pattern. Optional ops may be NULL. */
#ifndef TOFMOSAIC_TURNTABLE_PRIVATE_H
#define TOFMOSAIC_TURNTABLE_PRIVATE_H

#include <stddef.h>
#include <stdint.h>

#include "common/container_of.h"
#include "tofmosaic/turntable/turntable.h"

struct tt_ops {
	const char *name;     /* [turntable] backend's label for it */
	unsigned caps;        /* TT_CAP_* (turntable.h) */
	const struct cfg_key *keys; /* the sections it brings (config_rows.h), or NULL */
	/* optional: what a person does about err (an errno) or fault (the
	 * table's own words, may be NULL) from this backend; NULL leaves it
	 * to the caller's general advice */
	const char *(*fix)(const struct tm_config *cfg, int err, const char *fault);
	struct tt *(*create)(const struct tm_config *cfg, struct sim_rig *rig, char *err, size_t errlen);
	int (*home)(struct tt *t);
	int (*move_to)(struct tt *t, double deg);
	/* optional: see tt_reaches; NULL reaches everywhere */
	int (*reaches)(struct tt *t, double from_deg, double to_deg, char *why, size_t n);
	int (*stop)(struct tt *t);
	int (*poll)(struct tt *t, struct tt_status *out);
	void (*destroy)(struct tt *t);
};

struct tt {
	const struct tt_ops *ops;
};

extern const struct tt_ops tt_sim_ops;
extern const struct tt_ops tt_gpio_ops;

/* The GPIO stepper's pulse statistics, for the bench: steps made, and
 * slips (wake-ups so late that the rest of the segment was shifted). */
struct tt_gpio_timing {
	long steps, slips;
};
/* 0, or -EINVAL if t is not a gpio table. */
int tt_gpio_timing(struct tt *t, struct tt_gpio_timing *out);
/* The plan: when step s (1..n) of an n-step trapezoid from rest to rest
 * at vmax [steps/s] and a [steps/s^2] is due [s after the start]. */
double tt_gpio_profile_time(int64_t n, double vmax, double a, double s);
extern const struct tt_ops tt_modbus_ops;

#endif

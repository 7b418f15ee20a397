/* turntable_private.h - what a turntable backend implements; see
 * camera_private.h for the pattern. Optional ops may be NULL. */
#ifndef TOFMOSAIC_TURNTABLE_PRIVATE_H
#define TOFMOSAIC_TURNTABLE_PRIVATE_H

#include <stddef.h>

#include "tofmosaic/turntable.h"

#ifndef container_of
#define container_of(ptr, type, member) ((type *)((char *)(ptr) - offsetof(type, member)))
#endif

struct tt_ops {
	const char *name;
	struct tt *(*create)(const struct tm_config *cfg, struct sim_rig *rig, char *err, size_t errlen);
	int (*home)(struct tt *t);
	int (*move_to)(struct tt *t, double deg);
	int (*stop)(struct tt *t);
	int (*poll)(struct tt *t, struct tt_status *out);
	void (*destroy)(struct tt *t);
};

struct tt {
	const struct tt_ops *ops;
};

extern const struct tt_ops tt_sim_ops;
extern const struct tt_ops tt_modbus_ops;

#endif

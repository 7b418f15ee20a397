/* turntable.h - the motorised table the camera turns on.
 *
 * Commands start motion and return at once; tt_poll() reports progress and
 * never blocks for long: at most a few bus transactions, each bounded by its
 * timeout (modbus.c holds the sum within 2 s). Backends: sim, gpio, modbus
 * ([turntable] backend). */
#ifndef TOFMOSAIC_TURNTABLE_H
#define TOFMOSAIC_TURNTABLE_H

#include <stdbool.h>
#include <stddef.h>

#include "tofmosaic/common/config.h"

struct tt;
struct sim_rig;
struct tm_config;

enum tt_state {
	TT_IDLE,        /* powered, not moving, not yet homed or stopped */
	TT_HOMING,
	TT_MOVING,
	TT_IN_POSITION, /* the last home or move finished */
	TT_FAULT,       /* see tt_status.fault; tt_home() clears it */
};

struct tt_status {
	enum tt_state state;
	bool homed;
	double commanded_deg;   /* where the last move was sent */
	double position_deg;    /* what the drive reports (its own estimate) */
	char fault[256];
};

/* What a backend can do: callers ask this, never the backend's name. */
enum tt_cap {
	TT_CAP_USES_RIG = 1u << 0,   /* moves the simulated rig's true angle */
};
/* The capabilities of the backend cfg->turntable.backend names (0: unknown). */
unsigned tt_caps(const struct tm_config *cfg);
/* What a person does about err (an errno) or fault (the table's own words:
 * tt_status.fault or tt_error's text; may be NULL) from the configured
 * table, or NULL when its backend has nothing more than the general advice. */
const char *tt_fix(const struct tm_config *cfg, int err, const char *fault);

/* The name of the configured backend, for messages ("?" if unknown). */
const char *tt_backend_name(const struct tm_config *cfg);

/* For the config room: the [turntable] rows, and those backend i brings
 * (NULL: none) of the tt_backend_count() there are. */
extern const struct cfg_key tt_keys[];
size_t tt_backend_count(void);
const struct cfg_key *tt_backend_keys(size_t i);

/* NULL with errno set and a sentence in err. cfg must outlive the table. */
struct tt *tt_create(const struct tm_config *cfg, struct sim_rig *rig, char *err, size_t errlen);
/* Start homing. 0 or -errno. */
int tt_home(struct tt *t);
/* Start a move to an absolute angle [deg]; needs a homed table (-EPERM). */
int tt_move_to(struct tt *t, double deg);
/* Whether the table can be sent to every angle from..to [deg]: 0, or
 * -ERANGE with a sentence in why naming the limit (a drive's target
 * register) and the keys that make it. Checked before a scan starts. */
int tt_reaches(struct tt *t, double from_deg, double to_deg, char *why, size_t n);
/* Stop now (decelerating if the backend can). 0 or -errno. */
int tt_stop(struct tt *t);
/* Update and read the state. 0 or -errno (the bus failed). */
int tt_poll(struct tt *t, struct tt_status *out);
const char *tt_name(const struct tt *t);
/* Why a command or poll failed with rc (-errno): the table's own reason
 * when it has one (a drive's alarm code and name, an exception, "no
 * answer"), else strerror(-rc). Written to buf (n bytes), returned. */
const char *tt_error(struct tt *t, int rc, char *buf, size_t n);
void tt_destroy(struct tt *t);
const char *tt_state_name(enum tt_state s);

#endif

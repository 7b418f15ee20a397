/* modbus.c - a stepper drive over Modbus RTU or TCP (libmodbus), its
 * register map a named profile (modbus_profiles.c).
 *
 * Timing. Every transaction waits at most [modbus] response_timeout_ms for
 * its answer and is tried retries + 1 times; a poll is one status read, one
 * position read and, when the drive reports an alarm, one read of its code,
 * so no poll blocks longer than (retries + 1) x 3 x the timeout (x 2 on
 * RTU, where each timeout is followed by as long a wait for a quiet line),
 * which create holds within 2 s (far below half of any sensible watchdog
 * period). A command (home, move, stop) is a few writes and returns
 * without waiting for the motion.
 *
 * Faults. A transaction that fails every try, an exception answer (not
 * retried: the drive has decided), or an alarm that the drive reports puts
 * the table in TT_FAULT with the reason in tt_status.fault; tt_home() resets
 * the drive's alarm and starts again. A link that dropped (TCP reset, serial
 * device gone) is closed and reopened by the next try. */
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <modbus.h>

#include "tofmosaic/common/config_rows.h"
#include "tofmosaic/common/log.h"
#include "tofmosaic/common/sim_rig.h"
#include "turntable/modbus_private.h"
#include "turntable/turntable_private.h"

#define MAX_BLOCKING_MS 2000   /* the longest any call may wait on the bus */

/* The turntable on a drive: the link (what the profiles see) and the
 * table's state. */
struct mb_table {
	struct tt base;
	struct mb_drive drive;
	const struct tm_config *cfg;
	const struct mb_profile *prof;
	struct sim_rig *rig;       /* the sim camera looks where the drive is, if given */

	double steps_per_deg;
	enum tt_state state;
	bool homed;
	bool seen_motion;          /* the drive said MOVE since the last command */
	int32_t target_steps;
	double commanded_deg, position_deg;
	char fault[256];
};

/* --- the turntable ------------------------------------------------------- */

static void set_fault(struct mb_table *d, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void set_fault(struct mb_table *d, const char *fmt, ...)
{
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(d->fault, sizeof(d->fault), fmt, ap);
	va_end(ap);
	d->state = TT_FAULT;
}

/* What a homing that failed on this drive needs, after "; " (or ""). */
static const char *home_hint(const struct mb_table *d, const char **sep)
{
	*sep = d->prof->home_hint ? "; " : "";
	return d->prof->home_hint ? d->prof->home_hint : "";
}

static void alarm_fault(struct mb_table *d, uint32_t code)
{
	const char *text = d->prof->alarm_text(code), *sep = "", *hint = "";
	/* an alarm while homing (or one that says the home is missing): the
	 * drive's own setup is what is wrong, and the only place to fix it */
	if (d->state == TT_HOMING)
		hint = home_hint(d, &sep);
	if (text)
		set_fault(d, "drive alarm 0x%02X: %s%s%s", code, text, sep, hint);
	else
		set_fault(d, "drive alarm 0x%02X%s%s", code, sep, hint);
}

/* Whether every angle from..to [deg] is a target the drive takes: 0, or
 * -ERANGE with a sentence in why (after "turntable modbus: "). */
static int reach(const struct mb_profile *prof, const struct tm_config *cfg, double from, double to, char *why,
		 size_t n)
{
	const char *what = "32-bit target register";
	const double max = prof->target_max ? prof->target_max(cfg, &what) : 2147483647.0;
	const double steps_per_deg = mb_steps_per_deg(cfg);
	const double deg = fabs(from) > fabs(to) ? from : to;
	if (fabs(deg) * steps_per_deg <= max)
		return 0;
	snprintf(why, n,
		 "%.2f° is %.0f steps with [modbus] steps_per_rev = %d and gear_ratio = %g, beyond the drive's %s "
		 "(±%.0f steps, ±%.2f°)",
		 deg, deg * steps_per_deg, cfg->modbus.steps_per_rev, cfg->modbus.gear_ratio, what, max,
		 max / steps_per_deg);
	return -ERANGE;
}

static struct tt *create(const struct tm_config *cfg, struct sim_rig *rig, const struct mb_fake_bus *fake,
			 char *err, size_t errlen)
{
	const struct mb_profile *prof = mb_profile_at(cfg->modbus.profile);
	struct mb_table *d = NULL;
	int e;
	if (!prof) {
		snprintf(err, errlen, "turntable modbus: unknown profile %d", cfg->modbus.profile);
		e = EINVAL;
		goto fail;
	}
	/* on RTU every timeout is followed by as long a wait for a quiet line */
	const int rtu_wait = cfg->modbus.transport == CFG_MB_RTU ? 2 : 1;
	long worst = (long)(cfg->modbus.retries + 1) * 3 * rtu_wait * cfg->modbus.response_timeout_ms;
	if (worst > MAX_BLOCKING_MS) {
		snprintf(err, errlen,
			 "turntable modbus: (retries + 1) x 3 x response_timeout_ms%s = %ld ms, more than the %d ms a poll "
			 "may block",
			 rtu_wait > 1 ? " x 2 (RTU: a quiet line after a timeout)" : "", worst, MAX_BLOCKING_MS);
		e = EINVAL;
		goto fail;
	}
	if (prof->check && prof->check(cfg, err, errlen) < 0) {
		e = EINVAL;
		goto fail;
	}
	/* the configured scan, at load; a commanded one is checked at its start */
	char why[240];
	const double last = cfg->scan.start_deg + (cfg->scan.stops - 1) * cfg->scan.step_deg;
	if (reach(prof, cfg, cfg->scan.start_deg, last, why, sizeof(why)) < 0) {
		snprintf(err, errlen,
			 "turntable modbus: the scan of [scan] start_deg = %g, stops = %d, step_deg = %g goes to %.2f°: %s",
			 cfg->scan.start_deg, cfg->scan.stops, cfg->scan.step_deg, last, why);
		e = EINVAL;
		goto fail;
	}
	if (!(d = calloc(1, sizeof(*d)))) {
		snprintf(err, errlen, "turntable modbus: out of memory");
		e = ENOMEM;
		goto fail;
	}
	d->cfg = d->drive.cfg = cfg;
	d->prof = prof;
	d->drive.words_high_first = prof->words_high_first;
	d->rig = rig;
	d->state = TT_IDLE;
	d->steps_per_deg = mb_steps_per_deg(cfg);
	if (fake) {
		d->drive.fake = fake;
		snprintf(d->drive.where, sizeof(d->drive.where), "slave %d on a stand-in bus", cfg->modbus.slave);
		d->drive.connected = true;
		return &d->base;
	}
	if (cfg->modbus.transport == CFG_MB_TCP) {
		char port[8];
		snprintf(port, sizeof(port), "%d", cfg->modbus.port);
		snprintf(d->drive.where, sizeof(d->drive.where), "slave %d on %.48s:%d", cfg->modbus.slave, cfg->modbus.host,
			 cfg->modbus.port);
		d->drive.ctx = modbus_new_tcp_pi(cfg->modbus.host, port);
	} else {
		const char parity = cfg->modbus.parity == CFG_MB_PARITY_EVEN ? 'E' : cfg->modbus.parity == CFG_MB_PARITY_ODD ? 'O' : 'N';
		snprintf(d->drive.where, sizeof(d->drive.where), "slave %d on %.64s", cfg->modbus.slave, cfg->modbus.device);
		d->drive.ctx = modbus_new_rtu(cfg->modbus.device, cfg->modbus.baud, parity, cfg->modbus.data_bits,
					cfg->modbus.stop_bits);
	}
	if (!d->drive.ctx) {
		e = errno ? errno : EINVAL;
		snprintf(err, errlen, "turntable modbus: %s: %s", d->drive.where, modbus_strerror(e));
		goto fail;
	}
	uint32_t to_us = (uint32_t)cfg->modbus.response_timeout_ms * 1000u;
	if (modbus_set_slave(d->drive.ctx, cfg->modbus.slave) < 0 ||
	    modbus_set_response_timeout(d->drive.ctx, to_us / 1000000u, to_us % 1000000u) < 0 ||
	    modbus_set_byte_timeout(d->drive.ctx, to_us / 1000000u, to_us % 1000000u) < 0) {
		e = errno;
		snprintf(err, errlen, "turntable modbus: %s: %s", d->drive.where, modbus_strerror(e));
		goto fail;
	}
	/* an absent drive is said at start-up; one that drops out later is
	 * reconnected by the next transaction */
	if ((e = -mb_link_open(&d->drive)) != 0) {
		snprintf(err, errlen, "turntable modbus: cannot open %s: %s", d->drive.where, modbus_strerror(e));
		goto fail;
	}
	return &d->base;

fail:
	if (d && d->drive.ctx) {
		mb_link_close(&d->drive);
		modbus_free(d->drive.ctx);
	}
	free(d);
	errno = e;
	return NULL;
}

static struct tt *mb_create(const struct tm_config *cfg, struct sim_rig *rig, char *err, size_t errlen)
{
	return create(cfg, rig, NULL, err, errlen);
}

struct tt *mb_create_on(const struct tm_config *cfg, const struct mb_fake_bus *bus, char *err, size_t errlen)
{
	struct tt *t = create(cfg, NULL, bus, err, errlen);
	if (t)
		t->ops = &tt_modbus_ops;
	return t;
}

/* The fault says which transaction failed; the caller says which command. */
static int command_failed(struct mb_table *d, int rc)
{
	set_fault(d, "%s", d->drive.why);
	return rc;
}

static int mb_home(struct tt *t)
{
	struct mb_table *d = container_of(t, struct mb_table, base);
	struct mb_status st;
	int rc;
	/* homing is the way out of a fault: the drive's alarm is reset first */
	if ((rc = d->prof->read_status(&d->drive, &st)) < 0)
		return command_failed(d, rc);
	if (st.alarm || d->state == TT_FAULT) {
		/* said before it is gone: the journal is where the alarm is kept */
		if (st.alarm) {
			uint32_t code = st.alarm_code;
			if (!st.have_code)
				(void)d->prof->read_alarm(&d->drive, &code);
			const char *text = d->prof->alarm_text(code);
			log_warn("tt modbus: %s: drive alarm 0x%02X%s%s reset by homing", d->drive.where, code,
				 text ? ": " : "", text ? text : "");
		} else {
			log_info("tt modbus: %s: the fault (%s) cleared by homing", d->drive.where, d->fault);
		}
		if ((rc = d->prof->reset_alarm(&d->drive)) < 0)
			return command_failed(d, rc);
		if ((rc = d->prof->read_status(&d->drive, &st)) < 0)
			return command_failed(d, rc);
		if (st.alarm) {
			uint32_t code = st.alarm_code;
			if (!st.have_code)
				(void)d->prof->read_alarm(&d->drive, &code);
			alarm_fault(d, code);
			return -EIO;
		}
	}
	d->fault[0] = '\0';
	if ((rc = d->prof->home(&d->drive)) < 0)
		return command_failed(d, rc);
	d->state = TT_HOMING;
	d->homed = false;
	d->seen_motion = false;
	d->target_steps = 0;
	d->commanded_deg = 0;
	return 0;
}

static int mb_move_to(struct tt *t, double deg)
{
	struct mb_table *d = container_of(t, struct mb_table, base);
	if (!isfinite(deg))
		return -EINVAL;
	if (d->state == TT_FAULT)
		return -EIO;
	if (!d->homed)
		return -EPERM;
	if (d->state == TT_HOMING || d->state == TT_MOVING)
		return -EBUSY;
	char why[240];
	if (reach(d->prof, d->cfg, deg, deg, why, sizeof(why)) < 0) {
		mb_why(&d->drive, "%s", why);
		return -ERANGE; /* not the drive's fault: the table is as it was */
	}
	double steps = deg * d->steps_per_deg;
	double speed = d->cfg->turntable.speed_dps * d->steps_per_deg;
	double accel = d->cfg->turntable.accel_dps2 * d->steps_per_deg;
	speed = speed < 1 ? 1 : speed > 4e9 ? 4e9 : speed;
	accel = accel < 1 ? 1 : accel > 4e9 ? 4e9 : accel;
	int32_t target = (int32_t)lround(steps);
	int rc = d->prof->move(&d->drive, target, (uint32_t)lround(speed), (uint32_t)lround(accel));
	if (rc < 0)
		return command_failed(d, rc);
	d->state = TT_MOVING;
	d->seen_motion = false;
	d->target_steps = target;
	d->commanded_deg = deg;
	return 0;
}

static int mb_stop(struct tt *t)
{
	struct mb_table *d = container_of(t, struct mb_table, base);
	/* sent whatever we believe the state is: on an abort the table must
	 * stop even if our picture of it is stale */
	int rc = d->prof->stop(&d->drive);
	if (d->state == TT_HOMING)
		d->homed = false;
	if (d->state == TT_MOVING || d->state == TT_HOMING)
		d->state = TT_IDLE;
	if (rc < 0 && d->state != TT_FAULT)
		set_fault(d, "%s", d->drive.why);
	return rc;
}

static void fill(const struct mb_table *d, struct tt_status *out)
{
	memset(out, 0, sizeof(*out));
	out->state = d->state;
	out->homed = d->homed;
	out->commanded_deg = d->commanded_deg;
	out->position_deg = d->position_deg;
	snprintf(out->fault, sizeof(out->fault), "%s", d->fault);
}

static int mb_poll(struct tt *t, struct tt_status *out)
{
	struct mb_table *d = container_of(t, struct mb_table, base);
	struct mb_status st;
	int32_t pos;

	/* a faulted table stays as it is until tt_home(); no traffic */
	if (d->state == TT_FAULT)
		goto done;
	if (d->prof->read_status(&d->drive, &st) < 0 || d->prof->read_position(&d->drive, &pos) < 0) {
		set_fault(d, "%s", d->drive.why);
		goto done;
	}
	d->position_deg = pos / d->steps_per_deg;
	if (d->rig)
		sim_rig_set_angle(d->rig, d->position_deg);
	if (st.alarm) {
		uint32_t code = st.alarm_code;
		if (!st.have_code && d->prof->read_alarm(&d->drive, &code) < 0) {
			set_fault(d, "drive alarm (code unread: %s)", d->drive.why);
			goto done;
		}
		alarm_fault(d, code);
		goto done;
	}
	if (st.moving)
		d->seen_motion = true;
	if (d->state == TT_HOMING && !st.moving) {
		/* right after the command the drive may not have started yet:
		 * done once it moved, or if it says it is home where home is */
		if (st.home_end && (d->seen_motion || pos == 0)) {
			d->homed = true;
			d->state = TT_IN_POSITION;
		} else if (d->seen_motion) {
			const char *sep, *hint = home_hint(d, &sep);
			set_fault(d, "homing ended at %.2f° without HOME-END%s%s", d->position_deg, sep, hint);
		}
	} else if (d->state == TT_MOVING && !st.moving) {
		long off = labs((long)pos - d->target_steps);
		if (st.in_position && (d->seen_motion || off <= 1)) {
			d->state = TT_IN_POSITION;
		} else if (d->seen_motion) {
			set_fault(d, "move to %.2f° ended at %.2f°", d->commanded_deg, d->position_deg);
		}
	}
done:
	fill(d, out);
	return 0;
}

static void mb_destroy(struct tt *t)
{
	struct mb_table *d = container_of(t, struct mb_table, base);
	mb_link_close(&d->drive);
	if (d->drive.ctx)
		modbus_free(d->drive.ctx);
	free(d);
}

static int mb_reaches(struct tt *t, double from_deg, double to_deg, char *why, size_t n)
{
	struct mb_table *d = container_of(t, struct mb_table, base);
	char w[240];
	int rc = reach(d->prof, d->cfg, from_deg, to_deg, w, sizeof(w));
	if (rc < 0)
		snprintf(why, n, "turntable modbus: %s", w);
	return rc;
}

/* selftest's fix lines for a drive (src/cli/selftest.c gives the rest):
 * first from the fault's own words (an alarm, an exception, no answer),
 * then from the errno */
static const char *mb_fix(const struct tm_config *cfg, int err, const char *fault)
{
	if (fault) {
		const bool az = mb_profile_at(cfg->modbus.profile) == &mb_profile_oriental_az;
		if (az && (strstr(fault, "alarm 0x62") || strstr(fault, "alarm 0x63") || strstr(fault, "alarm 0x4A") ||
			   strstr(fault, "without HOME-END")))
			return "ZHOME returns to the home preset on the drive: set it once (P-PRESET, e.g. in MEXE02 or "
			       "with the P-PRESET input, at the table's zero), then home again";
		if (strstr(fault, "drive alarm"))
			return "the drive is in alarm (named above): remove its cause (the drive manual's alarm list), "
			       "then home again (homing resets the alarm)";
		if (strstr(fault, "exception"))
			return "the drive refused a command (the exception above): check the value it names against the "
			       "drive's ranges ([modbus] and [turntable] speeds, gearing) and the profile";
		if (strstr(fault, "no answer"))
			err = ETIMEDOUT;
	}
	switch (err) {
	case EACCES:
	case EPERM:
		return "no permission on the serial port: add the user to group dialout";
	case ETIMEDOUT:
	case EAGAIN:
		return "the drive did not answer or get there: check the wiring, power, baud rate, "
		       "parity and slave id (a wrong slave id looks like silence), and the drive's alarm";
	case ECONNREFUSED:
	case EHOSTUNREACH:
	case ENETUNREACH:
		return "nothing answers at that address: check [modbus] host and port, the drive's network "
		       "settings and that its Modbus TCP server is enabled";
	default:
		return NULL;
	}
}

CFG_LABELS(transport_label, [CFG_MB_RTU] = "rtu", [CFG_MB_TCP] = "tcp")
CFG_LABELS(parity_label, [CFG_MB_PARITY_NONE] = "none", [CFG_MB_PARITY_EVEN] = "even",
	   [CFG_MB_PARITY_ODD] = "odd")
CFG_LABELS(serial_mode_label, [CFG_MB_SERIAL_KEEP] = "keep", [CFG_MB_SERIAL_RS232] = "rs232",
	   [CFG_MB_SERIAL_RS485] = "rs485")
CFG_LABELS(word_order_label, [CFG_MB_HIGH_FIRST] = "high-first", [CFG_MB_LOW_FIRST] = "low-first")

static const struct cfg_key modbus_keys[] = {
	/* [modbus]: the Modbus drive (turntable backend = modbus). Addresses are
	 * decimal register numbers, 0-based as on the wire. */
	K_ENUM(modbus, profile, "oriental-az", mb_profile_label, RESTART,
	       "Register map: Oriental Motor AZ direct data, CiA-402 over Modbus, or generic (all from the generic_* keys)"),
	K_ENUM(modbus, transport, "rtu", transport_label, RESTART, "Modbus RTU on a serial line or Modbus TCP"),
	K_STR(modbus, device, "/dev/ttyUSB0", RESTART, "RTU: serial device", cfg_check_not_empty),
	K_INT(modbus, baud, "115200", 1200, 4000000, RESTART, "RTU: bit rate [bit/s]"),
	K_ENUM(modbus, parity, "even", parity_label, RESTART, "RTU: parity (the AZ's default is 8E1)"),
	K_INT(modbus, data_bits, "8", 7, 8, RESTART, "RTU: data bits"),
	K_INT(modbus, stop_bits, "1", 1, 2, RESTART, "RTU: stop bits"),
	K_ENUM(modbus, serial_mode, "keep", serial_mode_label, RESTART,
	       "RTU: set the port to RS-232 or RS-485 mode (a failure, as on a pty, is logged and ignored), or keep it"),
	K_STR(modbus, host, "127.0.0.1", RESTART, "TCP: the drive's host name or address", cfg_check_not_empty),
	K_INT(modbus, port, "502", 1, 65535, RESTART, "TCP: port"),
	K_INT(modbus, slave, "1", 1, 247, RESTART, "Slave (unit) id of the drive"),
	K_INT(modbus, response_timeout_ms, "100", 10, 1000, RESTART,
	      "Wait this long for each answer [ms]; (retries + 1) x 3 x this must stay within 2000"),
	K_INT(modbus, retries, "2", 0, 5, RESTART,
	      "Tries after the first of one transaction before the table faults (exception answers are not retried)"),
	K_INT(modbus, steps_per_rev, "10000", 1, 10000000, RESTART,
	      "Drive steps per motor turn (the AZ's default resolution is 10000)"),
	K_DBL(modbus, gear_ratio, "1", 0.001, 1000, RESTART, "Motor turns per table turn [1]"),
	K_ENUM(modbus, word_order, "high-first", word_order_label, RESTART,
	       "32-bit values: which register holds the upper word (cia402 and generic; the AZ is always high-first)"),
	K_INT(modbus, az_current, "1000", 0, 1000, RESTART, "oriental-az: operating current [0.1 %]"),
	K_INT(modbus, generic_status_reg, "-1", -1, 65535, RESTART, "generic: status register (required)"),
	K_INT(modbus, generic_ready_bit, "-1", -1, 15, RESTART, "generic: status bit READY (-1: none)"),
	K_INT(modbus, generic_moving_bit, "-1", -1, 15, RESTART, "generic: status bit MOVING (required)"),
	K_INT(modbus, generic_in_position_bit, "-1", -1, 15, RESTART, "generic: status bit IN-POSITION (required)"),
	K_INT(modbus, generic_alarm_bit, "-1", -1, 15, RESTART, "generic: status bit ALARM (-1: none)"),
	K_INT(modbus, generic_home_end_bit, "-1", -1, 15, RESTART,
	      "generic: status bit HOME-END (-1: homing ends when the motion does)"),
	K_INT(modbus, generic_alarm_reg, "-1", -1, 65535, RESTART, "generic: alarm code register (-1: none)"),
	K_INT(modbus, generic_position_reg, "-1", -1, 65535, RESTART, "generic: actual position register [steps] (required)"),
	K_INT(modbus, generic_target_reg, "-1", -1, 65535, RESTART, "generic: target position register [steps] (required)"),
	K_INT(modbus, generic_speed_reg, "-1", -1, 65535, RESTART, "generic: speed register (required)"),
	K_INT(modbus, generic_accel_reg, "-1", -1, 65535, RESTART, "generic: acceleration register (-1: none)"),
	K_INT(modbus, generic_command_reg, "-1", -1, 65535, RESTART,
	      "generic: command register; a bit below is set, then cleared (required)"),
	K_INT(modbus, generic_start_bit, "-1", -1, 15, RESTART, "generic: command bit START (required)"),
	K_INT(modbus, generic_home_bit, "-1", -1, 15, RESTART, "generic: command bit HOME (required)"),
	K_INT(modbus, generic_stop_bit, "-1", -1, 15, RESTART, "generic: command bit STOP (required)"),
	K_INT(modbus, generic_reset_bit, "-1", -1, 15, RESTART, "generic: command bit ALARM-RESET (-1: none)"),
	K_BOOL(modbus, generic_wide, "true", RESTART,
	       "generic: position, target, speed and acceleration are 32-bit (two registers), else 16-bit"),
	K_DBL(modbus, generic_speed_scale, "1", 1e-6, 1e6, RESTART,
	      "generic: register units per step/s (and per step/s^2 for the acceleration) [1]"),
	{ 0 }
};

const struct tt_ops tt_modbus_ops = {
	.keys = modbus_keys,
	.name = "modbus",
	.fix = mb_fix,
	.create = mb_create,
	.home = mb_home,
	.move_to = mb_move_to,
	.reaches = mb_reaches,
	.stop = mb_stop,
	.poll = mb_poll,
	.destroy = mb_destroy,
};

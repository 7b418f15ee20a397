/* modbus_profiles.c - the register maps of the drives the Modbus backend
 * speaks to. Each profile says which registers start, stop and home a move
 * and where the drive tells its state; modbus.c does the rest.
 *
 *  oriental-az  Oriental Motor AZ series, direct data operation (ARCHITECTURE.md, "Facts"):
 *               holding registers, 32-bit values upper word first.
 *  cia402       CiA-402 drive profile over Modbus, objects at their index
 *               (integrated steppers such as JMC's): control word state
 *               machine, profile position and homing modes.
 *  generic      every register and bit from [modbus] generic_*. */
#include <errno.h>
#include <stdio.h>
#include <string.h>

#include "tofmosaic/common/config.h"
#include "turntable/modbus_private.h"

/* --- Oriental Motor AZ ----------------------------------------------------- */

enum {
	AZ_DIRECT = 0x0058,     /* 0058h-0069h: no., type, position, speed, rate, decel, current, trigger, dest */
	AZ_INPUT = 0x007C,      /* driver input command, lower word at 007Dh */
	AZ_STATUS = 0x007E,     /* driver output status, lower word at 007Fh; then the alarm */
	AZ_ALARM = 0x0080,
	AZ_ALARM_RESET = 0x0180,
	AZ_CMD_POS = 0x00C6,
	AZ_FB_POS = 0x00CC,
};
enum { AZ_IN_ZHOME = 4, AZ_IN_STOP = 5 };
enum { AZ_HOME_END = 4, AZ_READY = 5, AZ_ALM_A = 7, AZ_MOVE = 13, AZ_IN_POS = 14 };
enum { AZ_OP_ABSOLUTE = 1 };

/* An input bit on, then off again: the drive acts on the rising edge, and
 * the bit must be low before the next command can raise it. */
static int az_pulse(struct mb_drive *d, int bit, const char *what)
{
	uint16_t on[2] = { 0, (uint16_t)(1u << bit) }, off[2] = { 0, 0 };
	int rc = mb_write(d, AZ_INPUT, 2, on, what);
	if (rc == 0)
		rc = mb_write(d, AZ_INPUT, 2, off, what);
	return rc;
}

static int az_home(struct mb_drive *d)
{
	return az_pulse(d, AZ_IN_ZHOME, "ZHOME");
}

static int az_move(struct mb_drive *d, int32_t target, uint32_t speed, uint32_t accel)
{
	/* the whole block in one write, the trigger last in it: the drive
	 * starts with every field as written */
	uint32_t v[9] = {
		0,                        /* operation data number */
		AZ_OP_ABSOLUTE,           /* operation type */
		(uint32_t)target,         /* position [step] */
		speed,                    /* operating speed [Hz] */
		accel,                    /* starting/changing rate [0.001 kHz/s = Hz/s] */
		accel,                    /* stopping deceleration */
		(uint32_t)mb_config(d)->modbus.az_current, /* operating current [0.1 %] */
		1,                        /* trigger: start with all data */
		0,                        /* forwarding destination: none */
	};
	uint16_t w[18];
	for (int i = 0; i < 9; i++)
		mb_put32(d, &w[2 * i], v[i]);
	return mb_write(d, AZ_DIRECT, 18, w, "direct data");
}

static int az_stop(struct mb_drive *d)
{
	return az_pulse(d, AZ_IN_STOP, "STOP");
}

static int az_reset_alarm(struct mb_drive *d)
{
	uint16_t one[2] = { 0, 1 }, zero[2] = { 0, 0 };
	int rc = mb_write(d, AZ_ALARM_RESET, 2, one, "alarm reset");
	if (rc == 0)
		rc = mb_write(d, AZ_ALARM_RESET, 2, zero, "alarm reset");
	return rc;
}

static int az_read_status(struct mb_drive *d, struct mb_status *st)
{
	uint16_t r[4];
	int rc = mb_read(d, AZ_STATUS, 4, r, "status");
	if (rc < 0)
		return rc;
	unsigned s = r[1];
	memset(st, 0, sizeof(*st));
	st->home_end = s & 1u << AZ_HOME_END;
	st->ready = s & 1u << AZ_READY;
	st->alarm = s & 1u << AZ_ALM_A;
	st->moving = s & 1u << AZ_MOVE;
	st->in_position = s & 1u << AZ_IN_POS;
	st->alarm_code = mb_get32(d, &r[2]);
	st->have_code = true;
	return 0;
}

static int az_read_alarm(struct mb_drive *d, uint32_t *code)
{
	uint16_t r[2];
	int rc = mb_read(d, AZ_ALARM, 2, r, "present alarm");
	if (rc == 0)
		*code = mb_get32(d, r);
	return rc;
}

static int az_read_position(struct mb_drive *d, int32_t *steps)
{
	uint16_t r[2];
	int rc = mb_read(d, AZ_FB_POS, 2, r, "feedback position");
	if (rc == 0)
		*steps = (int32_t)mb_get32(d, r);
	return rc;
}

/* The AZ manual's alarm list (the codes the drive reports at 0080h). */
static const char *az_alarm_text(uint32_t code)
{
	static const struct { uint32_t code; const char *text; } t[] = {
		{ 0x10, "excessive position deviation" }, { 0x20, "overcurrent" },
		{ 0x21, "main circuit overheat" }, { 0x22, "overvoltage" }, { 0x23, "main power off" },
		{ 0x25, "undervoltage" }, { 0x26, "motor overheat" }, { 0x28, "sensor error" },
		{ 0x2A, "ABZO sensor communication error" }, { 0x30, "overload" }, { 0x31, "overspeed" },
		{ 0x33, "absolute position error" }, { 0x34, "command pulse error" },
		{ 0x41, "EEPROM error" }, { 0x42, "sensor error at power on" },
		{ 0x43, "rotation error at power on" }, { 0x44, "encoder EEPROM error" },
		{ 0x45, "motor combination error" }, { 0x4A, "return-to-home incomplete (the drive has no home yet: P-PRESET sets it)" },
		{ 0x51, "regeneration unit overheat" }, { 0x53, "HWTO input circuit error" },
		{ 0x60, "+LS and -LS both active" }, { 0x61, "reverse LS connection" },
		{ 0x62, "return-to-home operation error" }, { 0x63, "no HOMES" },
		{ 0x64, "TIM, Z or SLIT signal error" }, { 0x66, "hardware overtravel" },
		{ 0x67, "software overtravel" }, { 0x68, "HWTO input detection (the safe torque off input is open)" },
		{ 0x6A, "return-to-home operation offset error" }, { 0x6D, "mechanical overtravel" },
		{ 0x70, "operation data error" }, { 0x71, "electronic gear setting error" },
		{ 0x72, "wrap setting error" }, { 0x81, "network bus error" },
		{ 0x83, "communication switch setting error" }, { 0x84, "RS-485 communication error" },
		{ 0x85, "RS-485 communication timeout" }, { 0x8E, "network converter error" },
		{ 0xF0, "CPU error" },
	};
	for (size_t i = 0; i < sizeof(t) / sizeof(t[0]); i++)
		if (t[i].code == code)
			return t[i].text;
	return NULL;
}

/* The AZ's direct data ranges (its manual): operating speed up to
 * 4,000,000 Hz, starting/changing rate and stopping deceleration 1 to
 * 1,000,000,000 (0.001 kHz/s, i.e. Hz/s). The drive answers a value beyond
 * them with exception 04 at the first move; the config is refused instead,
 * naming the keys that make the value. */
#define AZ_SPEED_MAX_HZ 4000000.0
#define AZ_RATE_MAX 1000000000.0

/* One [turntable] key's value in the drive's steps against the drive's
 * limit: 0, or -EINVAL naming the keys that make it. */
static int az_limit(const struct tm_config *cfg, const char *key, double per_deg, const char *unit, double max,
		    const char *what, char *err, size_t errlen)
{
	const double v = per_deg * mb_steps_per_deg(cfg);
	if (v <= max)
		return 0;
	snprintf(err, errlen,
		 "turntable modbus: [turntable] %s = %g with [modbus] steps_per_rev = %d and gear_ratio = %g is %.0f %s, "
		 "beyond the AZ's %.0f %s %s: lower one of them",
		 key, per_deg, cfg->modbus.steps_per_rev, cfg->modbus.gear_ratio, v, unit, max, unit, what);
	return -EINVAL;
}

static int az_check(const struct tm_config *cfg, char *err, size_t errlen)
{
	if (az_limit(cfg, "speed_dps", cfg->turntable.speed_dps, "Hz", AZ_SPEED_MAX_HZ, "operating speed", err,
		     errlen) < 0)
		return -EINVAL;
	return az_limit(cfg, "accel_dps2", cfg->turntable.accel_dps2, "Hz/s", AZ_RATE_MAX, "acceleration rate", err,
			errlen);
}

const struct mb_profile mb_profile_oriental_az = {
	.name = "oriental-az",
	.words_high_first = true,
	.check = az_check,
	.home = az_home,
	.move = az_move,
	.stop = az_stop,
	.reset_alarm = az_reset_alarm,
	.read_status = az_read_status,
	.read_alarm = az_read_alarm,
	.read_position = az_read_position,
	.alarm_text = az_alarm_text,
	/* ZHOME goes to the position preset on the drive, which a new drive
	 * does not have (alarm 4Ah at the first absolute move, 62h homing) */
	.home_hint = "ZHOME returns to the home set on the drive: set it once with P-PRESET (MEXE02, or the "
		     "P-PRESET input) at the table's zero",
};

/* --- CiA-402 over Modbus ---------------------------------------------------- */

enum {
	CIA_ERROR = 0x603F,     /* error code */
	CIA_CW = 0x6040,        /* control word */
	CIA_SW = 0x6041,        /* status word */
	CIA_MODE = 0x6060,      /* modes of operation */
	CIA_ACTUAL = 0x6064,    /* position actual value, 32-bit */
	CIA_TARGET = 0x607A,    /* target position, 32-bit */
	CIA_VELOCITY = 0x6081,  /* profile velocity, 32-bit */
	CIA_ACCEL = 0x6083,     /* profile acceleration, 32-bit */
};
enum {
	CW_SHUTDOWN = 0x0006, CW_SWITCH_ON = 0x0007, CW_ENABLE = 0x000F,
	CW_NEW_SETPOINT = 0x0010, /* profile position: new set-point; homing: start */
	CW_FAULT_RESET = 0x0080, CW_HALT = 0x0100,
};
enum { SW_FAULT = 1u << 3, SW_TARGET_REACHED = 1u << 10, SW_ATTAINED = 1u << 12, SW_HOMING_ERROR = 1u << 13 };
enum { MODE_POSITION = 1, MODE_HOMING = 6 };

/* the device state from the status word (CiA-402's table of bit patterns) */
static bool cia_enabled(unsigned sw)
{
	return (sw & 0x6F) == 0x27;
}

#define CIA_MODE_SET (mb_scratch(d)[0]) /* the mode last written, 0: none */

static int cia_set_mode(struct mb_drive *d, int mode)
{
	if (CIA_MODE_SET == mode)
		return 0;
	int rc = mb_write1(d, CIA_MODE, (uint16_t)mode, "mode");
	CIA_MODE_SET = rc == 0 ? mode : 0;
	return rc;
}

/* shutdown -> switch on -> enable operation, from wherever it is */
static int cia_enable(struct mb_drive *d)
{
	uint16_t sw;
	int rc = mb_read(d, CIA_SW, 1, &sw, "status word");
	if (rc < 0 || cia_enabled(sw))
		return rc;
	if ((rc = mb_write1(d, CIA_CW, CW_SHUTDOWN, "control word")) < 0 ||
	    (rc = mb_write1(d, CIA_CW, CW_SWITCH_ON, "control word")) < 0 ||
	    (rc = mb_write1(d, CIA_CW, CW_ENABLE, "control word")) < 0)
		return rc;
	if ((rc = mb_read(d, CIA_SW, 1, &sw, "status word")) < 0)
		return rc;
	if (!cia_enabled(sw)) {
		mb_why(d, "the drive did not enable operation (status word 0x%04X)", sw);
		return -EIO;
	}
	return 0;
}

static int cia_home(struct mb_drive *d)
{
	int rc;
	if ((rc = cia_enable(d)) < 0 || (rc = cia_set_mode(d, MODE_HOMING)) < 0 ||
	    (rc = mb_write1(d, CIA_CW, CW_ENABLE, "control word")) < 0)
		return rc;
	return mb_write1(d, CIA_CW, CW_ENABLE | CW_NEW_SETPOINT, "control word");
}

static int cia_move(struct mb_drive *d, int32_t target, uint32_t speed, uint32_t accel)
{
	uint16_t w[2];
	int rc;
	if ((rc = cia_enable(d)) < 0 || (rc = cia_set_mode(d, MODE_POSITION)) < 0)
		return rc;
	mb_put32(d, w, (uint32_t)target);
	if ((rc = mb_write(d, CIA_TARGET, 2, w, "target position")) < 0)
		return rc;
	mb_put32(d, w, speed);
	if ((rc = mb_write(d, CIA_VELOCITY, 2, w, "profile velocity")) < 0)
		return rc;
	mb_put32(d, w, accel);
	if ((rc = mb_write(d, CIA_ACCEL, 2, w, "profile acceleration")) < 0)
		return rc;
	/* the set-point is taken on the rising edge of bit 4 (and clears halt) */
	if ((rc = mb_write1(d, CIA_CW, CW_ENABLE, "control word")) < 0)
		return rc;
	return mb_write1(d, CIA_CW, CW_ENABLE | CW_NEW_SETPOINT, "control word");
}

static int cia_stop(struct mb_drive *d)
{
	return mb_write1(d, CIA_CW, CW_ENABLE | CW_HALT, "control word");
}

static int cia_reset_alarm(struct mb_drive *d)
{
	int rc = mb_write1(d, CIA_CW, 0, "control word");
	if (rc == 0)
		rc = mb_write1(d, CIA_CW, CW_FAULT_RESET, "control word");
	return rc;
}

static int cia_read_status(struct mb_drive *d, struct mb_status *st)
{
	uint16_t sw;
	int rc = mb_read(d, CIA_SW, 1, &sw, "status word");
	if (rc < 0)
		return rc;
	memset(st, 0, sizeof(*st));
	st->alarm = sw & SW_FAULT;
	st->ready = cia_enabled(sw);
	st->in_position = st->ready && (sw & SW_TARGET_REACHED);
	st->moving = st->ready && !(sw & SW_TARGET_REACHED);
	/* bit 12 is "homing attained" only in homing mode */
	st->home_end = CIA_MODE_SET == MODE_HOMING && (sw & SW_ATTAINED) && !(sw & SW_HOMING_ERROR);
	return 0;
}

static int cia_read_alarm(struct mb_drive *d, uint32_t *code)
{
	uint16_t r;
	int rc = mb_read(d, CIA_ERROR, 1, &r, "error code");
	if (rc == 0)
		*code = r;
	return rc;
}

static int cia_read_position(struct mb_drive *d, int32_t *steps)
{
	uint16_t r[2];
	int rc = mb_read(d, CIA_ACTUAL, 2, r, "position actual");
	if (rc == 0)
		*steps = (int32_t)mb_get32(d, r);
	return rc;
}

/* CiA-301/402 emergency error codes, the common ones, else their class. */
static const char *cia_alarm_text(uint32_t code)
{
	static const struct { uint32_t code, mask; const char *text; } t[] = {
		{ 0x2310, 0xFFFF, "continuous overcurrent" }, { 0x2320, 0xFFFF, "short circuit" },
		{ 0x3210, 0xFFFF, "DC link overvoltage" }, { 0x3220, 0xFFFF, "DC link undervoltage" },
		{ 0x4210, 0xFFFF, "device overtemperature" }, { 0x4310, 0xFFFF, "drive overtemperature" },
		{ 0x7305, 0xFFFF, "incremental sensor fault" }, { 0x8611, 0xFFFF, "following error" },
		{ 0x8612, 0xFFFF, "reference limit" },
		{ 0x2000, 0xF000, "current" }, { 0x3000, 0xF000, "voltage" }, { 0x4000, 0xF000, "temperature" },
		{ 0x5000, 0xF000, "device hardware" }, { 0x6000, 0xF000, "device software" },
		{ 0x7000, 0xF000, "additional modules" }, { 0x8000, 0xF000, "monitoring" },
		{ 0x9000, 0xF000, "external error" }, { 0xFF00, 0xFF00, "device specific" },
	};
	for (size_t i = 0; i < sizeof(t) / sizeof(t[0]); i++)
		if ((code & t[i].mask) == t[i].code)
			return t[i].text;
	return NULL;
}

const struct mb_profile mb_profile_cia402 = {
	.name = "cia402",
	.home = cia_home,
	.move = cia_move,
	.stop = cia_stop,
	.reset_alarm = cia_reset_alarm,
	.read_status = cia_read_status,
	.read_alarm = cia_read_alarm,
	.read_position = cia_read_position,
	.alarm_text = cia_alarm_text,
};

/* --- generic ------------------------------------------------------------------ */

#define G (&mb_config(d)->modbus)

/* A speed or acceleration the config makes for the drive's register (16
 * bits with generic_wide = false): the write would be refused with ERANGE
 * at the first stop; the config is refused instead, naming its keys. */
static int gen_fits(const struct tm_config *cfg, const char *key, double per_deg, const char *what, char *err,
		    size_t errlen)
{
	const double v = per_deg * mb_steps_per_deg(cfg) * cfg->modbus.generic_speed_scale;
	const double max = cfg->modbus.generic_wide ? 4294967295.0 : 65535.0;
	if (v + 0.5 <= max)
		return 0;
	snprintf(err, errlen,
		 "turntable modbus: [turntable] %s = %g with [modbus] steps_per_rev = %d, gear_ratio = %g and "
		 "generic_speed_scale = %g is %.0f, beyond the %s register's %.0f%s",
		 key, per_deg, cfg->modbus.steps_per_rev, cfg->modbus.gear_ratio, cfg->modbus.generic_speed_scale, v,
		 what, max, cfg->modbus.generic_wide ? "" : " (16 bits: generic_wide = false)");
	return -EINVAL;
}

static double gen_target_max(const struct tm_config *cfg, const char **what)
{
	*what = cfg->modbus.generic_wide ? "32-bit target register" : "16-bit target register (generic_wide = false)";
	return cfg->modbus.generic_wide ? 2147483647.0 : 32767.0;
}

static int gen_check(const struct tm_config *cfg, char *err, size_t errlen)
{
	const struct { const char *name; int v; } need[] = {
		{ "generic_status_reg", cfg->modbus.generic_status_reg },
		{ "generic_moving_bit", cfg->modbus.generic_moving_bit },
		{ "generic_in_position_bit", cfg->modbus.generic_in_position_bit },
		{ "generic_position_reg", cfg->modbus.generic_position_reg },
		{ "generic_target_reg", cfg->modbus.generic_target_reg },
		{ "generic_speed_reg", cfg->modbus.generic_speed_reg },
		{ "generic_command_reg", cfg->modbus.generic_command_reg },
		{ "generic_start_bit", cfg->modbus.generic_start_bit },
		{ "generic_home_bit", cfg->modbus.generic_home_bit },
		{ "generic_stop_bit", cfg->modbus.generic_stop_bit },
	};
	for (size_t i = 0; i < sizeof(need) / sizeof(need[0]); i++) {
		if (need[i].v < 0) {
			snprintf(err, errlen, "turntable modbus: profile generic needs [modbus] %s", need[i].name);
			return -EINVAL;
		}
	}
	if (gen_fits(cfg, "speed_dps", cfg->turntable.speed_dps, "speed", err, errlen) < 0)
		return -EINVAL;
	if (cfg->modbus.generic_accel_reg >= 0 &&
	    gen_fits(cfg, "accel_dps2", cfg->turntable.accel_dps2, "acceleration", err, errlen) < 0)
		return -EINVAL;
	return 0;
}

static int gen_pulse(struct mb_drive *d, int bit, const char *what)
{
	int rc = mb_write1(d, G->generic_command_reg, (uint16_t)(1u << bit), what);
	if (rc == 0)
		rc = mb_write1(d, G->generic_command_reg, 0, what);
	return rc;
}

static int gen_write_value(struct mb_drive *d, int addr, uint32_t v, const char *what)
{
	uint16_t w[2];
	if (!G->generic_wide) {
		if (v > 0xFFFF && v < 0xFFFF8000u) { /* neither u16 nor a negative s16 */
			mb_why(d, "%s %u does not fit a 16-bit register (generic_wide = false)", what, v);
			return -ERANGE;
		}
		return mb_write1(d, addr, (uint16_t)v, what);
	}
	mb_put32(d, w, v);
	return mb_write(d, addr, 2, w, what);
}

static int gen_home(struct mb_drive *d)
{
	return gen_pulse(d, G->generic_home_bit, "command");
}

static int gen_move(struct mb_drive *d, int32_t target, uint32_t speed, uint32_t accel)
{
	double sc = G->generic_speed_scale;
	int rc;
	if ((rc = gen_write_value(d, G->generic_target_reg, (uint32_t)target, "target")) < 0 ||
	    (rc = gen_write_value(d, G->generic_speed_reg, (uint32_t)(speed * sc + 0.5), "speed")) < 0)
		return rc;
	if (G->generic_accel_reg >= 0 &&
	    (rc = gen_write_value(d, G->generic_accel_reg, (uint32_t)(accel * sc + 0.5), "acceleration")) < 0)
		return rc;
	return gen_pulse(d, G->generic_start_bit, "command");
}

static int gen_stop(struct mb_drive *d)
{
	return gen_pulse(d, G->generic_stop_bit, "command");
}

static int gen_reset_alarm(struct mb_drive *d)
{
	return G->generic_reset_bit >= 0 ? gen_pulse(d, G->generic_reset_bit, "command") : 0;
}

static bool bit(unsigned v, int b)
{
	return b >= 0 && (v >> b & 1u);
}

static int gen_read_status(struct mb_drive *d, struct mb_status *st)
{
	uint16_t s;
	int rc = mb_read(d, G->generic_status_reg, 1, &s, "status");
	if (rc < 0)
		return rc;
	memset(st, 0, sizeof(*st));
	st->ready = G->generic_ready_bit < 0 || bit(s, G->generic_ready_bit);
	st->moving = bit(s, G->generic_moving_bit);
	st->in_position = bit(s, G->generic_in_position_bit);
	st->alarm = bit(s, G->generic_alarm_bit);
	st->home_end = G->generic_home_end_bit < 0 ? st->in_position : bit(s, G->generic_home_end_bit);
	return 0;
}

static int gen_read_alarm(struct mb_drive *d, uint32_t *code)
{
	uint16_t r;
	if (G->generic_alarm_reg < 0) {
		*code = 0;
		return 0;
	}
	int rc = mb_read(d, G->generic_alarm_reg, 1, &r, "alarm code");
	if (rc == 0)
		*code = r;
	return rc;
}

static int gen_read_position(struct mb_drive *d, int32_t *steps)
{
	uint16_t r[2];
	int rc = mb_read(d, G->generic_position_reg, G->generic_wide ? 2 : 1, r, "position");
	if (rc == 0)
		*steps = G->generic_wide ? (int32_t)mb_get32(d, r) : (int16_t)r[0];
	return rc;
}

static const char *gen_alarm_text(uint32_t code)
{
	return NULL;
}

const struct mb_profile mb_profile_generic = {
	.name = "generic",
	.check = gen_check,
	.home = gen_home,
	.move = gen_move,
	.stop = gen_stop,
	.reset_alarm = gen_reset_alarm,
	.read_status = gen_read_status,
	.read_alarm = gen_read_alarm,
	.read_position = gen_read_position,
	.alarm_text = gen_alarm_text,
	.target_max = gen_target_max,
};

/* The profiles: [modbus] profile holds an index into this table, and its
 * labels are the profiles' names. */
static const struct mb_profile *const all[] = { &mb_profile_oriental_az, &mb_profile_cia402,
						 &mb_profile_generic };
#define NPROFILES (sizeof(all) / sizeof(all[0]))

const struct mb_profile *mb_profile_at(int i)
{
	return i >= 0 && (size_t)i < NPROFILES ? all[i] : NULL;
}

const char *mb_profile_label(int i)
{
	const struct mb_profile *p = mb_profile_at(i);
	return p ? p->name : NULL;
}

const struct mb_profile *mb_profile_find(const char *name)
{
	for (size_t i = 0; i < NPROFILES; i++)
		if (strcmp(all[i]->name, name) == 0)
			return all[i];
	return NULL;
}

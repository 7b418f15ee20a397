/* config.c - the configuration table and its parser.
 *
 * cfg_keys[] is the only place a key is named: the parser, cfg_set, the
 * printers, the reload and the documentation in conf/tofmosaic.conf all walk
 * it. inih splits "key = value" lines and strips comments; our reader in
 * front of it feeds it one line per call, so every handler call knows its
 * line number (Debian builds inih with INI_HANDLER_LINENO off), and does
 * what inih cannot report line by line:
 *
 *  - lines longer than inih's buffer are reported and handed on blank
 *    (inih would silently split them);
 *  - leading whitespace is stripped, so an indented line is an ordinary line
 *    and never a Python-style continuation of the previous value;
 *  - section headers are checked and tracked here (inih would accept
 *    "[scan] junk" and truncate long names) and handed on blank;
 *  - a "key = value" line for which inih never called the handler is a
 *    syntax error; inih itself only reports the first one.
 *
 * Values are parsed into a copy of the config, so a file with any error
 * changes nothing. Every string value is one that a config line can carry
 * (no control characters, no surrounding blanks, no " ;", not too long for
 * a line), which is what makes cfg_print's output load back identically. */
#include <ctype.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <ini.h>

#include "tofmosaic/common/config.h"
#include "tofmosaic/common/projection.h"

/* The longest line inih takes whole: its buffer also holds "\r\n\0". */
#define LINE_MAX_CHARS (INI_MAX_LINE - 3)

/* --- the table ---------------------------------------------------------- */

/* The offset of a field, and a compile error if its type is not T. */
#define FIELD(f, T) _Generic(((struct tm_config *)0)->f, T: offsetof(struct tm_config, f))
#define FSIZE(f) sizeof(((struct tm_config *)0)->f)
#define ROW(sec, key, type, T, def, lo, hi, ch, rel, doc, chk) \
	{ #sec, #key, type, FIELD(sec.key, T), FSIZE(sec.key), def, lo, hi, ch, rel, doc, chk }

#define K_BOOL(sec, key, def, rel, doc) \
	ROW(sec, key, CFG_BOOL, bool, def, 0, 1, NULL, rel, doc, NULL)
#define K_INT(sec, key, def, lo, hi, rel, doc) \
	ROW(sec, key, CFG_INT, int, def, lo, hi, NULL, rel, doc, NULL)
#define K_UINT(sec, key, def, lo, hi, rel, doc) \
	ROW(sec, key, CFG_UINT, unsigned, def, lo, hi, NULL, rel, doc, NULL)
#define K_DBL(sec, key, def, lo, hi, rel, doc) \
	ROW(sec, key, CFG_DOUBLE, double, def, lo, hi, NULL, rel, doc, NULL)
#define K_STR(sec, key, def, rel, doc, chk) \
	ROW(sec, key, CFG_STRING, char *, def, 0, 0, NULL, rel, doc, chk)
#define K_ENUM(sec, key, def, ch, rel, doc) \
	ROW(sec, key, CFG_ENUM, char *, def, 0, 0, ch, rel, doc, NULL)

#define RELOAD true
#define RESTART false

static const char *const log_levels[] = { "error", "warning", "info", "debug", NULL };
static const char *const compressions[] = { "none", "zlib", NULL };
static const char *const cam_backends[] = { "sim", "sr4k", "replay", NULL };
static const char *const scenes[] = { "room", "lowtex", "wall", NULL };
static const char *const tt_backends[] = { "sim", "gpio", "modbus", NULL };
static const char *const pulls[] = { "none", "up", "down", NULL };
static const char *const directions[] = { "negative", "positive", NULL };
static const char *const mb_profiles[] = { "oriental-az", "cia402", "generic", NULL };
static const char *const mb_transports[] = { "rtu", "tcp", NULL };
static const char *const mb_parities[] = { "none", "even", "odd", NULL };
static const char *const mb_serial_modes[] = { "keep", "rs232", "rs485", NULL };
static const char *const mb_word_orders[] = { "high-first", "low-first", NULL };
static const char *const sr4k_interfaces[] = { "usb", "eth", NULL };
static const char *const usb_presences[] = { "auto", "hotplug", "poll", "off", NULL };

static const char *check_url(const char *v)
{
	const char *p = v;
	while (isalnum((unsigned char)*p))
		p++;
	if (p == v || strncmp(p, "://", 3) != 0)
		return "expected PROVIDER://..., e.g. udpm://239.255.76.67:7667?ttl=0";
	return NULL;
}

static const char *check_channel_prefix(const char *v)
{
	if (!*v)
		return "must not be empty";
	for (const char *p = v; *p; p++)
		if (!isalnum((unsigned char)*p) && *p != '_')
			return "only letters, digits and '_' are allowed";
	return NULL;
}

static const char *check_not_empty(const char *v)
{
	return *v ? NULL : "must not be empty";
}

/* A number as a label prints it: decimal, or hex with 0x (USB ids and
 * MESA serial numbers are written in hex). */
static const char *check_number(const char *v, unsigned long max)
{
	const char *p = v;
	int base = 10;
	if (p[0] == '0' && (p[1] == 'x' || p[1] == 'X')) {
		p += 2;
		base = 16;
	}
	if (!*p)
		return "expected a decimal number or 0x and hex digits";
	for (const char *q = p; *q; q++)
		if (base == 16 ? !isxdigit((unsigned char)*q) : !isdigit((unsigned char)*q))
			return "expected a decimal number or 0x and hex digits";
	while (p[0] == '0' && p[1])
		p++;
	unsigned long x = strlen(p) > 10 ? ULONG_MAX : strtoul(p, NULL, base);
	if (x > max)
		return max == 0xffff ? "out of range: at most 0xffff" : "out of range: at most 0xffffffff";
	return NULL;
}

unsigned long cfg_number(const char *v)
{
	if (v[0] == '0' && (v[1] == 'x' || v[1] == 'X'))
		return strtoul(v + 2, NULL, 16);
	return strtoul(v, NULL, 10);
}

static const char *check_serial(const char *v)
{
	return check_number(v, 0xffffffffUL);
}

static const char *check_usb_id(const char *v)
{
	const char *why = check_number(v, 0xffff);
	if (!why && cfg_number(v) == 0)
		why = "must not be 0";
	return why;
}

/* "cylindrical,spherical": names mosaic_projection_parse knows, at least one. */
static const char *check_projections(const char *v)
{
	char list[64];
	if (snprintf(list, sizeof(list), "%s", v) >= (int)sizeof(list))
		return "too long";
	int n = 0;
	char *save = NULL;
	for (char *t = strtok_r(list, ", ", &save); t; t = strtok_r(NULL, ", ", &save), n++) {
		enum mosaic_projection p;
		if (mosaic_projection_parse(t, &p) < 0)
			return "expected a comma-separated list of cylindrical, spherical, planar";
	}
	return n ? NULL : "must name at least one projection";
}

const struct cfg_key cfg_keys[] = {
	K_ENUM(daemon, log_level, "info", log_levels, RELOAD,
	       "Least severe message that is logged"),
	/* systemd's READY=1 waits for every part; the camera is the one that
	 * may be unplugged for hours, so the wait for it is bounded (below the
	 * unit's TimeoutStartSec=) and then STATUS= says it is missing */
	K_DBL(daemon, ready_wait_s, "30", 0, 3600, RESTART,
	      "At start-up READY=1 waits this long for the camera, then is sent without it [s]"),

	K_STR(lcm, url, "udpm://239.255.76.67:7667?ttl=0", RESTART,
	      "LCM provider URL (udpm://GROUP:PORT?ttl=N, memq://, tcpq://HOST:PORT)", check_url),
	K_STR(lcm, channel_prefix, "TOFMOSAIC", RESTART,
	      "Channels are PREFIX_STATUS, PREFIX_FRAME, ... (letters, digits and _)",
	      check_channel_prefix),
	K_BOOL(lcm, publish_frames, "true", RELOAD, "Publish every frame grabbed on PREFIX_FRAME"),
	K_ENUM(lcm, frame_compression, "zlib", compressions, RELOAD,
	       "Compression of the images in published frames"),
	K_DBL(lcm, status_period_s, "1", 0.1, 60, RELOAD, "Period of the status message [s]"),

	K_INT(scan, stops, "8", 1, 360, RELOAD, "Frames in one scan, one per turntable stop"),
	K_DBL(scan, step_deg, "10", 0.1, 360, RELOAD, "Turntable step between stops [deg]"),
	K_DBL(scan, start_deg, "0", -360, 360, RELOAD, "Turntable angle of stop 0 [deg]"),
	K_INT(scan, settle_ms, "300", 0, 10000, RELOAD,
	      "Wait after the table is in position, before grabbing [ms]"),
	/* 4: the SR4000's depth noise is what limits the registration (2-3 cm
	 * at 3 m); four frames halve it for 55 ms a stop at 54 fps, far less
	 * than the settling (README, "Registration") */
	K_INT(scan, frames_per_stop, "4", 1, 16, RELOAD,
	      "Frames averaged into the one stored at each stop (4 halves the depth noise; replay: always 1)"),
	K_INT(scan, grab_retries, "2", 0, 10, RELOAD,
	      "A grab that timed out is tried this many times more before the scan fails"),

	K_STR(store, root, "/var/lib/tofmosaic/scans", RESTART,
	      "Scans are written to ROOT/<scan id>/ (relative: to the working directory)",
	      check_not_empty),
	K_BOOL(store, fsync, "true", RELOAD,
	       "fsync every file and directory written (false only for tests)"),
	/* retention runs before a scan starts and after one ends; every scan
	 * directory under root counts, complete or not (README, "Scans on disk") */
	K_INT(store, keep_scans, "0", 0, 100000, RELOAD,
	      "Scans kept under root, the newest; older ones are removed (0: keep all)"),
	/* a scan of 8 stops takes about 4 MB, a full turn at 10 degrees about 15 MB */
	K_INT(store, min_free_mb, "64", 0, 1000000, RELOAD,
	      "Free space a scan needs to start [MB]; the oldest scans make room, else the start is refused (0: no check)"),

	K_ENUM(camera, backend, "sim", cam_backends, RESTART, "Where frames come from"),
	K_DBL(camera, fx, "250", 50, 2000, RESTART, "Focal length along x [px]"),
	K_DBL(camera, fy, "250", 50, 2000, RESTART, "Focal length along y [px]"),
	K_DBL(camera, cx, "89.5", 0, 176, RESTART, "Principal point x [px]"),
	K_DBL(camera, cy, "71.5", 0, 144, RESTART, "Principal point y [px]"),
	K_DBL(camera, k1, "-0.85", -5, 5, RESTART, "Radial distortion, r^2 term [1]"),
	K_DBL(camera, k2, "0.54", -5, 5, RESTART, "Radial distortion, r^4 term [1]"),
	K_DBL(camera, p1, "0", -5, 5, RESTART, "Tangential distortion p1 [1]"),
	K_DBL(camera, p2, "0", -5, 5, RESTART, "Tangential distortion p2 [1]"),
	K_DBL(camera, k3, "0", -5, 5, RESTART, "Radial distortion, r^6 term [1]"),
	K_DBL(camera, modulation_mhz, "30", 10, 60, RESTART,
	      "Modulation frequency [MHz] (5.0 m non-ambiguity range at 30 MHz)"),

	K_UINT(sim, seed, "1", 0, UINT_MAX, RESTART, "Seed of the simulator's random numbers"),
	K_ENUM(sim, scene, "room", scenes, RESTART, "Simulated scene (lowtex: little texture)"),
	K_DBL(sim, lever_x, "0.02", -1, 1, RESTART,
	      "Camera centre from the axis at angle 0, x [m], turntable frame"),
	K_DBL(sim, lever_y, "0", -1, 1, RESTART,
	      "Camera centre from the axis at angle 0, y [m], turntable frame"),
	K_DBL(sim, lever_z, "0.05", -1, 1, RESTART,
	      "Camera centre from the axis at angle 0, z [m], turntable frame"),
	K_DBL(sim, axis_tilt_deg, "1", 0, 30, RESTART, "Tilt of the rotation axis from vertical [deg]"),
	K_DBL(sim, axis_tilt_azimuth_deg, "30", -360, 360, RESTART,
	      "Direction of that tilt about the vertical [deg]"),
	K_DBL(sim, pitch_deg, "3", -90, 90, RESTART, "Camera pitched down (+) about its x axis [deg]"),
	K_DBL(sim, roll_deg, "0.5", -45, 45, RESTART, "Camera roll about its optical axis [deg]"),
	K_DBL(sim, noise_mm, "4", 0, 100, RESTART,
	      "Depth sigma on white at 1.3 m, image centre, normal incidence [mm]"),
	K_BOOL(sim, noise, "true", RESTART, "Add depth noise"),
	K_BOOL(sim, flying_pixels, "true", RESTART, "Add flying pixels at depth edges"),
	K_BOOL(sim, wrap, "true", RESTART, "Wrap distances beyond the non-ambiguity range"),
	K_BOOL(sim, saturation, "true", RESTART, "Saturate the amplitude of near bright surfaces"),
	K_BOOL(sim, distortion, "true", RESTART, "Render through the lens distortion of [camera]"),
	K_BOOL(sim, falloff, "true", RESTART, "The illumination dims towards the image corners (cos^4 of the off-axis angle)"),
	K_DBL(sim, amplitude_gain, "20000", 1, 60000, RESTART,
	      "Raw amplitude of white at 1 m, normal incidence, image centre [counts]"),

	K_ENUM(turntable, backend, "sim", tt_backends, RESTART, "Turntable drive"),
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

	K_DBL(sim_turntable, time_scale, "1", 0.01, 1000, RESTART,
	      "The simulated mechanics run this many times faster than real time [1]"),
	K_DBL(sim_turntable, backlash_deg, "0.1", 0, 10, RESTART, "Lost motion on a reversal [deg]"),
	K_DBL(sim_turntable, angle_noise_deg, "0.02", 0, 5, RESTART,
	      "Sigma of where a move really stops [deg]"),
	K_DBL(sim_turntable, home_offset_deg, "37", -360, 360, RESTART,
	      "Table angle at power-on, before homing [deg]"),

	/* [gpio_stepper]: the turntable backend "gpio", a step/dir driver */
	K_STR(gpio_stepper, chip, "gpiochip0", RESTART,
	      "GPIO chip: path, name, number or label (Pi 5: pinctrl-rp1); fake:NAME is the test-only fake chip",
	      check_not_empty),
	K_STR(gpio_stepper, step_line, "GPIO20", RESTART, "Step line: offset or name", check_not_empty),
	K_STR(gpio_stepper, dir_line, "GPIO21", RESTART, "Direction line: offset or name", check_not_empty),
	K_STR(gpio_stepper, enable_line, "GPIO16", RESTART,
	      "Driver enable line: offset or name (empty: none, the driver is always on)", NULL),
	K_BOOL(gpio_stepper, enable_active_low, "true", RESTART,
	       "The enable line is active low (A4988, DRV8825, TMC2209 EN pins are)"),
	K_STR(gpio_stepper, home_line, "GPIO26", RESTART,
	      "Home switch line: offset or name (empty: none, homing takes the present position as home)", NULL),
	K_BOOL(gpio_stepper, home_active_low, "true", RESTART,
	       "The home switch pulls its line low when made (a switch to ground with a pull-up)"),
	K_ENUM(gpio_stepper, home_pull, "up", pulls, RESTART, "Bias on the home switch line"),
	K_INT(gpio_stepper, steps_per_rev, "200", 1, 100000, RESTART, "Full steps per motor revolution"),
	K_INT(gpio_stepper, microsteps, "16", 1, 256, RESTART, "Microsteps per full step, as set on the driver"),
	K_DBL(gpio_stepper, gear_ratio, "1", 0.01, 1000, RESTART, "Motor revolutions per table revolution [1]"),
	K_BOOL(gpio_stepper, invert_direction, "false", RESTART,
	       "false: a positive (clockwise from above) turn drives the direction line high; true: low"),
	K_INT(gpio_stepper, step_pulse_us, "5", 1, 1000, RESTART, "Width of a step pulse [us]"),
	K_INT(gpio_stepper, dir_setup_us, "20", 0, 10000, RESTART,
	      "Wait between a direction change and the next step pulse [us]"),
	K_ENUM(gpio_stepper, home_direction, "negative", directions, RESTART,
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
	K_ENUM(gpio_stepper, approach, "positive", directions, RESTART,
	       "The side every stop is approached from"),
	K_INT(gpio_stepper, realtime_priority, "0", 0, 99, RESTART,
	      "SCHED_FIFO priority of the step pulse thread (0: normal scheduling; needs CAP_SYS_NICE)"),

	/* [panel]: the operator's button and status LED */
	K_STR(panel, chip, "", RESTART,
	      "GPIO chip of the button and LED (empty: no panel); fake:NAME[:FILE] is the test-only fake chip",
	      NULL),
	K_STR(panel, button_line, "GPIO5", RESTART, "Button line: offset or name (empty: none)", NULL),
	K_BOOL(panel, button_active_low, "true", RESTART, "The button pulls its line low when pressed"),
	K_ENUM(panel, button_pull, "up", pulls, RESTART, "Bias on the button line"),
	K_STR(panel, led_line, "GPIO6", RESTART, "Status LED line: offset or name (empty: none)", NULL),
	K_BOOL(panel, led_active_low, "false", RESTART, "The LED lights when its line is low"),
	K_INT(panel, debounce_ms, "30", 0, 1000, RESTART,
	      "Button debounce [ms] (by the kernel with libgpiod 2.x, else in software)"),
	K_INT(panel, long_press_ms, "1500", 100, 20000, RESTART,
	      "A press this long aborts a scan, or homes the table when idle [ms]"),
	K_DBL(panel, done_s, "5", 0, 600, RESTART, "The LED stays on this long after a complete scan [s]"),
	/* [modbus]: the Modbus drive (turntable backend = modbus). Addresses are
	 * decimal register numbers, 0-based as on the wire. */
	K_ENUM(modbus, profile, "oriental-az", mb_profiles, RESTART,
	       "Register map: Oriental Motor AZ direct data, CiA-402 over Modbus, or generic (all from the generic_* keys)"),
	K_ENUM(modbus, transport, "rtu", mb_transports, RESTART, "Modbus RTU on a serial line or Modbus TCP"),
	K_STR(modbus, device, "/dev/ttyUSB0", RESTART, "RTU: serial device", check_not_empty),
	K_INT(modbus, baud, "115200", 1200, 4000000, RESTART, "RTU: bit rate [bit/s]"),
	K_ENUM(modbus, parity, "even", mb_parities, RESTART, "RTU: parity (the AZ's default is 8E1)"),
	K_INT(modbus, data_bits, "8", 7, 8, RESTART, "RTU: data bits"),
	K_INT(modbus, stop_bits, "1", 1, 2, RESTART, "RTU: stop bits"),
	K_ENUM(modbus, serial_mode, "keep", mb_serial_modes, RESTART,
	       "RTU: set the port to RS-232 or RS-485 mode (a failure, as on a pty, is logged and ignored), or keep it"),
	K_STR(modbus, host, "127.0.0.1", RESTART, "TCP: the drive's host name or address", check_not_empty),
	K_INT(modbus, port, "502", 1, 65535, RESTART, "TCP: port"),
	K_INT(modbus, slave, "1", 1, 247, RESTART, "Slave (unit) id of the drive"),
	K_INT(modbus, response_timeout_ms, "100", 10, 1000, RESTART,
	      "Wait this long for each answer [ms]; (retries + 1) x 3 x this must stay within 2000"),
	K_INT(modbus, retries, "2", 0, 5, RESTART,
	      "Tries after the first of one transaction before the table faults (exception answers are not retried)"),
	K_INT(modbus, steps_per_rev, "10000", 1, 10000000, RESTART,
	      "Drive steps per motor turn (the AZ's default resolution is 10000)"),
	K_DBL(modbus, gear_ratio, "1", 0.001, 1000, RESTART, "Motor turns per table turn [1]"),
	K_ENUM(modbus, word_order, "high-first", mb_word_orders, RESTART,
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
	/* [sr4k]: the real camera through MESA's libmesasr (src/camera/sr4k.c) */
	K_STR(sr4k, library, "libmesasr.so", RESTART,
	      "MESA's libmesasr, opened at run time (a name the loader finds, or a path)", check_not_empty),
	K_ENUM(sr4k, interface, "usb", sr4k_interfaces, RESTART, "How the camera is connected"),
	K_STR(sr4k, serial, "0", RESTART,
	      "USB: serial number of the camera to open (as on its label, e.g. 0x4000002f), 0 = the first",
	      check_serial),
	K_STR(sr4k, address, "", RESTART, "Ethernet: the camera's IPv4 address", NULL),
	K_INT(sr4k, timeout_ms, "1000", 50, 60000, RESTART,
	      "Bound of every exchange with the camera (SR_SetTimeout) [ms]"),
	K_INT(sr4k, integration_time, "30", 0, 255, RESTART,
	      "Integration time code N: 0.3 ms + N x 0.1 ms (unused with auto_exposure)"),
	K_BOOL(sr4k, auto_exposure, "false", RESTART, "Let the camera choose the integration time"),
	K_INT(sr4k, ae_min, "1", 0, 254, RESTART, "Auto-exposure: shortest integration time code"),
	K_INT(sr4k, ae_max, "150", 1, 255, RESTART, "Auto-exposure: longest integration time code"),
	K_INT(sr4k, ae_percent, "5", 0, 100, RESTART,
	      "Auto-exposure: percentage of pixels above the histogram position it steers [%]"),
	K_INT(sr4k, ae_desired, "70", 0, 255, RESTART, "Auto-exposure: where that position should sit [0..255]"),
	K_INT(sr4k, amplitude_threshold, "0", 0, 32767, RESTART,
	      "Pixels of lower amplitude read distance 0 (no data) [counts]"),
	K_BOOL(sr4k, fix_pattern, "true", RESTART, "Fixed-pattern noise correction (AM_COR_FIX_PTRN)"),
	K_BOOL(sr4k, denoise_anf, "false", RESTART, "The camera's 5x5 adaptive neighbourhood filter (AM_DENOISE_ANF)"),
	K_BOOL(sr4k, median, "false", RESTART, "The camera's 3x3 median filter (AM_MEDIAN)"),
	K_DBL(sr4k, reopen_s, "2", 0.1, 3600, RESTART,
	      "While there is no camera, try to open it this often [s]"),

	/* [usb]: the camera's arrival and departure on the bus (src/camera/usb_presence.c) */
	K_ENUM(usb, presence, "auto", usb_presences, RESTART,
	       "Watch the camera on USB: hotplug, poll, auto (hotplug where libusb has it), off"),
	K_STR(usb, vendor, "0x1ad2", RESTART, "USB vendor id of the camera (MESA Imaging)", check_usb_id),
	K_STR(usb, product, "0x0075", RESTART, "USB product id of the camera (SR4000)", check_usb_id),
	K_DBL(usb, poll_s, "1", 0.1, 60, RESTART, "Period of the bus scan when polling [s]"),

	/* [replay]: frames of a recorded scan served as if live (src/camera/replay.c) */
	K_STR(replay, scan_dir, "", RESTART, "Scan directory whose frames the replay camera serves", NULL),
	K_DBL(replay, rate_hz, "10", 0.1, 100, RESTART, "Frames per second the replay camera delivers [1/s]"),
	K_BOOL(replay, loop, "true", RESTART,
	       "Start again after the last frame (false: the camera is gone after it)"),

	/* [commands]: command_t on PREFIX_COMMAND (README, "Commands") */
	K_BOOL(commands, network, "true", RESTART,
	       "Take (signed) commands when [lcm] url reaches other hosts (udpm ttl>0, tcpq); false: such a bus is "
	       "for watching only"),
	K_BOOL(commands, require_hmac, "true", RESTART,
	       "Commands but status requests must be signed with the box's key; false (lab bench, this-host URL "
	       "only): any local user or host reaching the group can move the table"),
	K_STR(commands, secret_file, "/etc/tofmosaic/command.key", RESTART,
	      "The HMAC-SHA256 key (tofmosaic keygen makes it): owned by root or the daemon's user, readable by "
	      "its group (the operators) at most",
	      NULL),
	K_STR(commands, seen_file, "/var/lib/tofmosaic/commands.seen", RESTART,
	      "Keeps the newest start, home or abort taken, so a replay after a restart is refused (empty: not kept)",
	      NULL),
	K_DBL(commands, max_age_s, "30", 1, 3600, RELOAD,
	      "A signed command's utime must be within this of the box's clock; its nonce is remembered as long [s]"),
	K_INT(commands, max_stops, "72", 1, 360, RELOAD, "Most stops a start command may ask for"),
	K_DBL(commands, min_step_deg, "1", 0.1, 360, RELOAD, "Smallest step a start command may ask for [deg]"),
	K_DBL(commands, max_step_deg, "90", 0.1, 360, RELOAD, "Largest step a start command may ask for [deg]"),
	K_STR(commands, projections, "cylindrical,spherical,planar", RELOAD,
	      "Mosaic projections a start command may ask for (comma-separated)", check_projections),

	{ 0 }
};

#define NKEYS (sizeof(cfg_keys) / sizeof(cfg_keys[0]) - 1)

/* --- small helpers ------------------------------------------------------ */

static void *field(struct tm_config *cfg, const struct cfg_key *k)
{
	return (char *)cfg + k->offset;
}

static const void *cfield(const struct tm_config *cfg, const struct cfg_key *k)
{
	return (const char *)cfg + k->offset;
}

/* The shortest %g text that reads back to v, without an exponent where
 * plain digits are as exact (so 12000, not 1.2e+04). */
static void fmt_double(char *buf, size_t n, double v)
{
	int prec = 1;
	for (; prec < 17; prec++) {
		snprintf(buf, n, "%.*g", prec, v);
		if (strtod(buf, NULL) == v)
			break;
	}
	snprintf(buf, n, "%.*g", prec, v);
	const char *e = strchr(buf, 'e');
	if (e) {
		int x = atoi(e + 1);
		if (x >= 0 && x < 17)
			snprintf(buf, n, "%.*g", x + 1, v);
	}
}

/* s made safe and short for a message: printable ASCII, at most 48 chars. */
static const char *shown(const char *s, char *buf, size_t n)
{
	size_t i = 0, j = 0;
	for (; s[i] && j + 4 < n; i++, j++) {
		if (i == 48) {
			memcpy(buf + j, "...", 3);
			j += 3;
			break;
		}
		unsigned char c = (unsigned char)s[i];
		buf[j] = c >= 0x20 && c < 0x7f ? (char)c : '?';
	}
	buf[j] = '\0';
	return buf;
}

/* The longest string k takes: its field, and one config line "name = value". */
static size_t string_max(const struct cfg_key *k)
{
	size_t max = k->size - 1, room = LINE_MAX_CHARS - strlen(k->name) - 3;
	return room < max ? room : max;
}

static bool starts_section(const struct cfg_key *k)
{
	return k == cfg_keys || strcmp(k[-1].section, k->section) != 0;
}

static void fmt_range(const struct cfg_key *k, char *buf, size_t n)
{
	char lo[32], hi[32];
	fmt_double(lo, sizeof(lo), k->min);
	fmt_double(hi, sizeof(hi), k->max);
	snprintf(buf, n, "%s..%s", lo, hi);
}

static void fmt_choices(const struct cfg_key *k, char *buf, size_t n, const char *sep)
{
	size_t len = 0;
	buf[0] = '\0';
	for (const char *const *c = k->choices; *c; c++) {
		int w = snprintf(buf + len, n - len, "%s%s", c == k->choices ? "" : sep, *c);
		if (w < 0 || (size_t)w >= n - len)
			break;
		len += (size_t)w;
	}
}

/* Case-insensitive edit distance, or SIZE_MAX for long strings. */
static size_t distance(const char *a, const char *b)
{
	size_t la = strlen(a), lb = strlen(b), row[65];
	if (la > 64 || lb > 64)
		return SIZE_MAX;
	for (size_t j = 0; j <= lb; j++)
		row[j] = j;
	for (size_t i = 1; i <= la; i++) {
		size_t diag = row[0];
		row[0] = i;
		for (size_t j = 1; j <= lb; j++) {
			size_t up = row[j];
			size_t cost = tolower((unsigned char)a[i - 1]) != tolower((unsigned char)b[j - 1]);
			size_t best = diag + cost;
			if (up + 1 < best)
				best = up + 1;
			if (row[j - 1] + 1 < best)
				best = row[j - 1] + 1;
			row[j] = best;
			diag = up;
		}
	}
	return row[lb];
}

/* The edit distance when near enough to suggest (about half of the shorter
 * name may differ), else SIZE_MAX. */
static size_t near_distance(const char *typed, const char *known)
{
	size_t lt = strlen(typed), lk = strlen(known);
	size_t m = lt < lk ? lt : lk, limit = m / 2 > 1 ? m / 2 : 1;
	if ((lt > lk ? lt - lk : lk - lt) > limit)
		return SIZE_MAX;	/* the distance is at least the length difference */
	size_t d = distance(typed, known);
	return d <= limit ? d : SIZE_MAX;
}

/* The section's canonical name (a pointer into the table), or NULL. */
static const char *find_section(const char *name)
{
	for (const struct cfg_key *k = cfg_keys; k->name; k++)
		if (strcmp(k->section, name) == 0)
			return k->section;
	return NULL;
}

const struct cfg_key *cfg_find(const char *section, const char *name)
{
	if (!section || !name)
		return NULL;
	for (const struct cfg_key *k = cfg_keys; k->name; k++)
		if (strcmp(k->section, section) == 0 && strcmp(k->name, name) == 0)
			return k;
	return NULL;
}

static void suggest_section(const char *typed, char *buf, size_t n)
{
	const char *best = NULL;
	size_t bestd = SIZE_MAX;
	buf[0] = '\0';
	for (const struct cfg_key *k = cfg_keys; k->name; k++) {
		if (!starts_section(k))
			continue;
		size_t d = near_distance(typed, k->section);
		if (d < bestd) {
			best = k->section;
			bestd = d;
		}
	}
	if (best)
		snprintf(buf, n, ", did you mean [%s]?", best);
}

/* After "unknown key": the nearest key of the section, else the section that
 * has this key, else the nearest key anywhere. */
static void suggest_key(const char *section, const char *typed, char *buf, size_t n)
{
	const struct cfg_key *best = NULL;
	size_t bestd = SIZE_MAX;
	buf[0] = '\0';
	for (const struct cfg_key *k = cfg_keys; k->name; k++) {
		if (strcmp(k->section, section) != 0)
			continue;
		size_t d = near_distance(typed, k->name);
		if (d < bestd) {
			best = k;
			bestd = d;
		}
	}
	if (best) {
		snprintf(buf, n, ", did you mean '%s'?", best->name);
		return;
	}
	for (const struct cfg_key *k = cfg_keys; k->name; k++) {
		size_t d = near_distance(typed, k->name);
		if (d < bestd) {
			best = k;
			bestd = d;
		}
	}
	if (best)
		snprintf(buf, n, ", did you mean '%s' in [%s]?", best->name, best->section);
}

/* --- values ------------------------------------------------------------- */

static int parse_bool(const char *v, bool *out)
{
	static const char *const yes[] = { "true", "yes", "on", "1" };
	static const char *const no[] = { "false", "no", "off", "0" };
	for (size_t i = 0; i < sizeof(yes) / sizeof(yes[0]); i++) {
		if (strcasecmp(v, yes[i]) == 0) {
			*out = true;
			return 0;
		}
		if (strcasecmp(v, no[i]) == 0) {
			*out = false;
			return 0;
		}
	}
	return -EINVAL;
}

/* Decimal integers only: an optional sign, digits, nothing after them.
 * 0, -EINVAL or -ERANGE. */
static int parse_integer(const char *v, bool is_unsigned, long long *out)
{
	const char *p = v;
	if (*p == '+' || *p == '-')
		p++;
	if (!isdigit((unsigned char)*p))
		return -EINVAL;
	for (const char *q = p; *q; q++)
		if (!isdigit((unsigned char)*q))
			return -EINVAL;
	if (is_unsigned && *v == '-')
		return -ERANGE;
	errno = 0;
	long long x = strtoll(v, NULL, 10);
	if (errno == ERANGE)
		return -ERANGE;
	*out = x;
	return 0;
}

/* Decimal numbers only: no hex, no nan or inf. 0, -EINVAL or -ERANGE. */
static int parse_double(const char *v, double *out)
{
	bool digit = false;
	for (const char *p = v; *p; p++) {
		if (isdigit((unsigned char)*p))
			digit = true;
		else if (!strchr("+-.eE", *p))
			return -EINVAL;
	}
	if (!digit)
		return -EINVAL;
	char *end;
	errno = 0;
	double x = strtod(v, &end);
	if (end == v || *end)
		return -EINVAL;
	if (!isfinite(x))
		return -ERANGE;
	*out = x;	/* an underflow to a denormal or 0 is kept: it is in no range's way */
	return 0;
}

/* Why a string cannot be written as a config value, or NULL. */
static const char *unwritable(const char *v)
{
	size_t len = strlen(v);
	if (len && (isspace((unsigned char)v[0]) || isspace((unsigned char)v[len - 1])))
		return "leading or trailing blanks would be lost";
	for (const char *p = v; *p; p++) {
		unsigned char c = (unsigned char)*p;
		if (c < 0x20 || c == 0x7f)
			return "control characters are not allowed";
		if (*p == ';' && p > v && isspace((unsigned char)p[-1]))
			return "a ';' after a blank would start a comment";
	}
	return NULL;
}

/* Parses v for k into cfg; writes nothing on error and says why. */
static int parse_value(const struct cfg_key *k, const char *v, struct tm_config *cfg,
		       char *why, size_t n)
{
	char sv[64], range[80];
	void *dst = field(cfg, k);
	switch (k->type) {
	case CFG_BOOL: {
		bool b;
		if (parse_bool(v, &b) < 0) {
			snprintf(why, n, "bad value '%s': expected true or false (or yes/no, on/off, 1/0)",
				 shown(v, sv, sizeof(sv)));
			return -EINVAL;
		}
		memcpy(dst, &b, sizeof(b));
		return 0;
	}
	case CFG_INT:
	case CFG_UINT: {
		long long x = 0;
		int r = parse_integer(v, k->type == CFG_UINT, &x);
		bool bad = r < 0 || (double)x < k->min || (double)x > k->max;
		if (bad)	/* only then: shortest-form doubles cost ~30 snprintf calls */
			fmt_range(k, range, sizeof(range));
		if (r == -EINVAL) {
			snprintf(why, n, "bad value '%s': expected a decimal integer in %s",
				 shown(v, sv, sizeof(sv)), range);
			return -EINVAL;
		}
		if (bad) {
			snprintf(why, n, "out of range: %s (%s)", shown(v, sv, sizeof(sv)), range);
			return -EINVAL;
		}
		if (k->type == CFG_INT) {
			int i = (int)x;
			memcpy(dst, &i, sizeof(i));
		} else {
			unsigned u = (unsigned)x;
			memcpy(dst, &u, sizeof(u));
		}
		return 0;
	}
	case CFG_DOUBLE: {
		double x = 0;
		int r = parse_double(v, &x);
		bool bad = r < 0 || x < k->min || x > k->max;
		if (bad)
			fmt_range(k, range, sizeof(range));
		if (r == -EINVAL) {
			snprintf(why, n, "bad value '%s': expected a decimal number in %s",
				 shown(v, sv, sizeof(sv)), range);
			return -EINVAL;
		}
		if (bad) {
			snprintf(why, n, "out of range: %s (%s)", shown(v, sv, sizeof(sv)), range);
			return -EINVAL;
		}
		memcpy(dst, &x, sizeof(x));
		return 0;
	}
	case CFG_STRING: {
		size_t len = strlen(v), max = string_max(k);
		if (len > max) {
			snprintf(why, n, "value too long (%zu characters; at most %zu)", len, max);
			return -EINVAL;
		}
		const char *bad = unwritable(v);
		if (!bad && k->check)
			bad = k->check(v);
		if (bad) {
			snprintf(why, n, "bad value '%s': %s", shown(v, sv, sizeof(sv)), bad);
			return -EINVAL;
		}
		memset(dst, 0, k->size);
		memcpy(dst, v, len);
		return 0;
	}
	case CFG_ENUM:
		for (const char *const *c = k->choices; *c; c++)
			if (strcasecmp(v, *c) == 0) {
				memset(dst, 0, k->size);
				memcpy(dst, *c, strlen(*c));
				return 0;
			}
		fmt_choices(k, range, sizeof(range), "|");
		snprintf(why, n, "bad value '%s': expected one of %s", shown(v, sv, sizeof(sv)), range);
		return -EINVAL;
	}
	snprintf(why, n, "key of unknown type");
	return -EINVAL;
}

static void format_value(const struct tm_config *cfg, const struct cfg_key *k, char *buf, size_t n)
{
	const void *src = cfield(cfg, k);
	switch (k->type) {
	case CFG_BOOL: {
		bool b;
		memcpy(&b, src, sizeof(b));
		snprintf(buf, n, "%s", b ? "true" : "false");
		return;
	}
	case CFG_INT: {
		int i;
		memcpy(&i, src, sizeof(i));
		snprintf(buf, n, "%d", i);
		return;
	}
	case CFG_UINT: {
		unsigned u;
		memcpy(&u, src, sizeof(u));
		snprintf(buf, n, "%u", u);
		return;
	}
	case CFG_DOUBLE: {
		double d;
		memcpy(&d, src, sizeof(d));
		fmt_double(buf, n, d);
		return;
	}
	case CFG_STRING:
	case CFG_ENUM:
		snprintf(buf, n, "%.*s", (int)strnlen(src, k->size), (const char *)src);
		return;
	}
	buf[0] = '\0';
}

/* --- defaults, set, print, reload --------------------------------------- */

void cfg_defaults(struct tm_config *cfg)
{
	char why[256];
	memset(cfg, 0, sizeof(*cfg));
	for (const struct cfg_key *k = cfg_keys; k->name; k++)
		if (parse_value(k, k->def, cfg, why, sizeof(why)) < 0)
			abort();	/* a broken table; tests/unit/test_config catches it first */
}

int cfg_set(struct tm_config *cfg, const char *section, const char *name, const char *value,
	    char *err, size_t errlen)
{
	char why[256], hint[96], s1[64], s2[64];
	if (!err || !errlen) {
		err = why;
		errlen = sizeof(why);
	}
	err[0] = '\0';
	if (!section || !name || !value) {
		snprintf(err, errlen, "section, key and value are all needed");
		return -EINVAL;
	}
	if (!find_section(section)) {
		suggest_section(section, hint, sizeof(hint));
		snprintf(err, errlen, "[%s] %s: unknown section%s", shown(section, s1, sizeof(s1)),
			 shown(name, s2, sizeof(s2)), hint);
		return -EINVAL;
	}
	const struct cfg_key *k = cfg_find(section, name);
	if (!k) {
		suggest_key(section, name, hint, sizeof(hint));
		snprintf(err, errlen, "[%s] %s: unknown key%s", section, shown(name, s2, sizeof(s2)), hint);
		return -EINVAL;
	}
	if (parse_value(k, value, cfg, why, sizeof(why)) < 0) {
		snprintf(err, errlen, "[%s] %s: %s", k->section, k->name, why);
		return -EINVAL;
	}
	return 0;
}

int cfg_set_assignment(struct tm_config *cfg, const char *assignment, char *err, size_t errlen)
{
	char buf[CFG_STR_MAX + 128];
	if (snprintf(buf, sizeof(buf), "%s", assignment) >= (int)sizeof(buf)) {
		snprintf(err, errlen, "%.40s...: too long", assignment);
		return -EINVAL;
	}
	char *dot = strchr(buf, '.'), *eq = strchr(buf, '=');
	if (!dot || !eq || dot > eq) {
		snprintf(err, errlen, "%s: expected SECTION.KEY=VALUE", assignment);
		return -EINVAL;
	}
	*dot = *eq = '\0';
	return cfg_set(cfg, buf, dot + 1, eq + 1, err, errlen);
}

static void print(const struct tm_config *cfg, FILE *out, bool documented)
{
	char val[CFG_STR_MAX + 32], range[128];
	for (const struct cfg_key *k = cfg_keys; k->name; k++) {
		if (starts_section(k))
			fprintf(out, "%s[%s]\n", k == cfg_keys ? "" : "\n", k->section);
		else if (documented)
			fputc('\n', out);
		if (documented) {
			char what[160];
			switch (k->type) {
			case CFG_BOOL:
				snprintf(what, sizeof(what), "Boolean");
				break;
			case CFG_INT:
			case CFG_UINT:
			case CFG_DOUBLE:
				fmt_range(k, range, sizeof(range));
				snprintf(what, sizeof(what), "Range %s", range);
				break;
			case CFG_STRING:
				snprintf(what, sizeof(what), "Text, at most %zu characters", string_max(k));
				break;
			case CFG_ENUM:
				fmt_choices(k, range, sizeof(range), " | ");
				snprintf(what, sizeof(what), "One of %s", range);
				break;
			}
			fprintf(out, "# %s. %s. Reload: %s.\n", k->doc, what,
				k->reloadable ? "yes" : "no, restart");
		}
		format_value(cfg, k, val, sizeof(val));
		fprintf(out, "%s = %s\n", k->name, val);
	}
}

void cfg_print(const struct tm_config *cfg, FILE *out)
{
	print(cfg, out, false);
}

void cfg_print_documented(const struct tm_config *cfg, FILE *out)
{
	fprintf(out,
		"# tofmosaicd configuration: every key, with what it does, its range or\n"
		"# choices and whether a reload (SIGHUP, systemctl reload) changes it.\n"
		"#\n"
		"# \"key = value\" lines under [section] headers. A line that starts with '#'\n"
		"# or ';' is a comment, and so is the rest of a line from a ';' after a\n"
		"# blank. Lines are at most %d characters; indentation is ignored (there are\n"
		"# no continuation lines). Booleans: true|false, yes|no, on|off, 1|0.\n"
		"# Numbers are decimal. Unknown keys and bad values are errors.\n"
		"#\n"
		"# conf/tofmosaic.conf is this listing at the defaults, as printed by\n"
		"# cfg_print_documented() from the table in src/common/config.c; change the\n"
		"# table, not the file (tests/unit/test_config fails when they differ).\n"
		"\n", LINE_MAX_CHARS);
	print(cfg, out, true);
}

static bool same(const struct tm_config *a, const struct tm_config *b, const struct cfg_key *k)
{
	const void *x = cfield(a, k), *y = cfield(b, k);
	if (k->type == CFG_STRING || k->type == CFG_ENUM)
		return strncmp(x, y, k->size) == 0;
	if (k->type == CFG_DOUBLE) {
		double dx, dy;
		memcpy(&dx, x, sizeof(dx));
		memcpy(&dy, y, sizeof(dy));
		return dx == dy;
	}
	return memcmp(x, y, k->size) == 0;
}

int cfg_apply_reload(struct tm_config *running, const struct tm_config *next,
		     void (*warn)(const char *section, const char *name, void *ud), void *ud)
{
	int restart = 0;
	for (const struct cfg_key *k = cfg_keys; k->name; k++) {
		if (same(running, next, k))
			continue;
		if (k->reloadable) {
			memcpy(field(running, k), cfield(next, k), k->size);
		} else {
			restart++;
			if (warn)
				warn(k->section, k->name, ud);
		}
	}
	return restart;
}

/* --- the parser ---------------------------------------------------------- */

struct parser {
	struct tm_config cfg;           /* what the file makes of the defaults */
	const char *name;               /* of the file, for messages */
	FILE *f;                        /* read from f, or else from s */
	const char *s;
	int read_errno;
	int line;                       /* of the line inih is working on */
	bool pair;                      /* it should reach the handler */
	bool handled;                   /* it did */
	int first_unsplit;              /* the first key line inih could not split */
	const char *section;            /* the current known section, or NULL */
	bool skip;                      /* in a bad or unknown section: ignore keys */
	int set_line[NKEYS];            /* where each key was set in this file */
	int nerrors;
	char *err;
	size_t errlen;
	cfg_error_fn each;
	void *ud;
	char buf[1024];                 /* one raw line, of which we keep this much */
};

static void add_error(struct parser *p, int line, const char *fmt, ...)
	__attribute__((format(printf, 3, 4)));

static void add_error(struct parser *p, int line, const char *fmt, ...)
{
	char msg[512];
	int len = line > 0 ? snprintf(msg, sizeof(msg), "%s:%d: ", p->name, line)
			   : snprintf(msg, sizeof(msg), "%s: ", p->name);
	if (len < 0 || (size_t)len >= sizeof(msg))
		len = 0;
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(msg + len, sizeof(msg) - (size_t)len, fmt, ap);
	va_end(ap);
	if (p->nerrors++ == 0 && p->err && p->errlen)
		snprintf(p->err, p->errlen, "%s", msg);
	if (p->each)
		p->each(msg, p->ud);
}

/* The line inih just finished: a key line the handler never saw is one
 * inih could not split. */
static void end_line(struct parser *p)
{
	if (p->pair && !p->handled) {
		if (!p->first_unsplit)
			p->first_unsplit = p->line;
		add_error(p, p->line, "syntax error: expected 'key = value', '[section]' or a comment");
	}
	p->pair = p->handled = false;
}

static int next_char(struct parser *p)
{
	if (p->f) {
		int c = getc(p->f);
		if (c == EOF && ferror(p->f) && !p->read_errno)
			p->read_errno = errno ? errno : EIO;
		return c;
	}
	if (!*p->s)
		return EOF;
	return (unsigned char)*p->s++;
}

static char *skip_blanks(char *s)
{
	while (*s && isspace((unsigned char)*s))
		s++;
	return s;
}

/* A "[section]" line, which inih is not shown. */
static void section_line(struct parser *p, char *t)
{
	char sv[64], hint[96];
	char *close = strchr(t, ']');
	p->section = NULL;
	p->skip = true;
	if (!close) {
		add_error(p, p->line, "syntax error: no ']' after '['");
		return;
	}
	char *rest = skip_blanks(close + 1);
	if (*rest && *rest != ';' && *rest != '#') {
		add_error(p, p->line, "syntax error: text after ']'");
		return;
	}
	*close = '\0';
	char *name = skip_blanks(t + 1);
	for (char *e = name + strlen(name); e > name && isspace((unsigned char)e[-1]); e--)
		e[-1] = '\0';
	if (!*name) {
		add_error(p, p->line, "syntax error: empty section name");
		return;
	}
	const char *known = find_section(name);
	if (!known) {
		suggest_section(name, hint, sizeof(hint));
		add_error(p, p->line, "[%s]: unknown section%s", shown(name, sv, sizeof(sv)), hint);
		return;
	}
	p->section = known;
	p->skip = false;
}

/* inih's fgets: one line per call, as described at the top. */
static char *reader(char *str, int num, void *stream)
{
	struct parser *p = stream;
	size_t len = 0, keep = sizeof(p->buf) - 1;
	bool nul = false;
	int c;

	end_line(p);
	while ((c = next_char(p)) != EOF && c != '\n') {
		if (len < keep)
			p->buf[len] = (char)c;
		nul |= c == '\0';
		len++;
	}
	if (c == EOF && len == 0)
		return NULL;
	p->line++;
	if (len <= keep && len > 0 && p->buf[len - 1] == '\r')
		len--;
	p->buf[len < keep ? len : keep] = '\0';

	char *t = p->buf;
	if (p->line == 1 && len >= 3 && memcmp(t, "\xEF\xBB\xBF", 3) == 0) {
		t += 3;
		len -= 3;
	}
	size_t limit = num > 3 ? (size_t)num - 3 : 0;
	if (limit > LINE_MAX_CHARS)
		limit = LINE_MAX_CHARS;
	str[0] = '\0';
	if (len > limit || nul) {
		if (nul)
			add_error(p, p->line, "NUL byte in line");
		else
			add_error(p, p->line, "line too long (%zu characters; at most %zu)", len, limit);
		if (*skip_blanks(t) == '[') {	/* a section we cannot read: ignore its keys */
			p->section = NULL;
			p->skip = true;
		}
		return str;
	}
	t = skip_blanks(t);
	if (*t == '[') {
		section_line(p, t);
		return str;
	}
	if (*t && *t != ';' && *t != '#')
		p->pair = true;
	memcpy(str, t, strlen(t) + 1);
	return str;
}

static void where_key_lives(const char *name, char *buf, size_t n)
{
	size_t len = 0;
	buf[0] = '\0';
	for (const struct cfg_key *k = cfg_keys; k->name; k++) {
		if (strcmp(k->name, name) != 0)
			continue;
		int w = snprintf(buf + len, n - len, "%s[%s]", len ? " or " : " (it belongs in ",
				 k->section);
		if (w < 0 || (size_t)w >= n - len)
			return;
		len += (size_t)w;
	}
	if (len && len + 1 < n)
		memcpy(buf + len, ")", 2);
}

static int handler(void *user, const char *section, const char *name, const char *value)
{
	struct parser *p = user;
	char why[256], hint[96], sv[64];
	(void)section;	/* ours, tracked in the reader, is the one we trust */

	p->handled = true;
	if (p->skip)
		return 1;
	if (!*name) {
		add_error(p, p->line, "syntax error: no key before '='");
		return 1;
	}
	if (!p->section) {
		where_key_lives(name, hint, sizeof(hint));
		add_error(p, p->line, "%s: key outside any section%s", shown(name, sv, sizeof(sv)), hint);
		return 1;
	}
	const struct cfg_key *k = cfg_find(p->section, name);
	if (!k) {
		suggest_key(p->section, name, hint, sizeof(hint));
		add_error(p, p->line, "[%s] %s: unknown key%s", p->section, shown(name, sv, sizeof(sv)),
			  hint);
		return 1;
	}
	size_t i = (size_t)(k - cfg_keys);
	if (p->set_line[i]) {
		add_error(p, p->line, "[%s] %s: duplicate key (first set on line %d)", k->section,
			  k->name, p->set_line[i]);
		return 1;
	}
	p->set_line[i] = p->line;
	if (parse_value(k, value, &p->cfg, why, sizeof(why)) < 0)
		add_error(p, p->line, "[%s] %s: %s", k->section, k->name, why);
	return 1;	/* we count errors ourselves; inih's count would stop at one */
}

static int run(struct parser *p, struct tm_config *cfg, int *nerrors)
{
	if (p->err && p->errlen)
		p->err[0] = '\0';
	cfg_defaults(&p->cfg);
	int rv = ini_parse_stream(reader, p, handler, p);
	end_line(p);
	int ret = 0;
	if (rv > 0 && rv != p->first_unsplit)	/* inih's first error must be ours */
		add_error(p, rv, "syntax error: inih could not parse this line");
	if (rv == -2) {
		add_error(p, 0, "out of memory");
		ret = -ENOMEM;
	} else if (p->read_errno) {
		add_error(p, 0, "read failed: %s", strerror(p->read_errno));
		ret = -p->read_errno;
	} else if (p->nerrors) {
		ret = -EINVAL;
	}
	if (nerrors)
		*nerrors = p->nerrors;
	if (ret == 0)
		memcpy(cfg, &p->cfg, sizeof(*cfg));
	return ret;
}

int cfg_load_string_each(struct tm_config *cfg, const char *text, const char *name,
			 cfg_error_fn each, void *ud, char *err, size_t errlen, int *nerrors)
{
	struct parser *p = calloc(1, sizeof(*p));
	if (!p) {
		if (err && errlen)
			snprintf(err, errlen, "%s: out of memory", name ? name : "(string)");
		if (nerrors)
			*nerrors = 1;
		return -ENOMEM;
	}
	p->name = name ? name : "(string)";
	p->s = text ? text : "";
	p->err = err;
	p->errlen = errlen;
	p->each = each;
	p->ud = ud;
	int ret = run(p, cfg, nerrors);
	free(p);
	return ret;
}

int cfg_load_each(struct tm_config *cfg, const char *path, cfg_error_fn each, void *ud,
		  char *err, size_t errlen, int *nerrors)
{
	FILE *f = fopen(path, "re");
	if (!f) {
		int e = errno;
		char msg[512];
		snprintf(msg, sizeof(msg), "%s: %s", path, strerror(e));
		if (err && errlen)
			snprintf(err, errlen, "%s", msg);
		if (each)
			each(msg, ud);
		if (nerrors)
			*nerrors = 1;
		return -e;
	}
	struct parser *p = calloc(1, sizeof(*p));
	if (!p) {
		fclose(f);
		if (err && errlen)
			snprintf(err, errlen, "%s: out of memory", path);
		if (nerrors)
			*nerrors = 1;
		return -ENOMEM;
	}
	p->name = path;
	p->f = f;
	p->err = err;
	p->errlen = errlen;
	p->each = each;
	p->ud = ud;
	int ret = run(p, cfg, nerrors);
	free(p);
	fclose(f);
	return ret;
}

int cfg_load(struct tm_config *cfg, const char *path, char *err, size_t errlen, int *nerrors)
{
	return cfg_load_each(cfg, path, NULL, NULL, err, errlen, nerrors);
}

int cfg_load_string(struct tm_config *cfg, const char *text, const char *name,
		    char *err, size_t errlen, int *nerrors)
{
	return cfg_load_string_each(cfg, text, name, NULL, NULL, err, errlen, nerrors);
}

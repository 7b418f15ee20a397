/* config.h - the daemon's configuration: one table names every key.
 *
 * Every key has a section, a type, a default, a range or an enum, and says
 * whether a reload (SIGHUP) may change it. The parsed values land in the plain
 * struct tm_config below; modules read their fields directly. */
#ifndef TOFMOSAIC_CONFIG_H
#define TOFMOSAIC_CONFIG_H

#include <stdbool.h>
#include <stdio.h>

#define CFG_STR_MAX 256

/* The file the programs read when no --config names one:
 * SYSCONFDIR/tofmosaic/tofmosaic.conf, where `make install` puts it (the
 * Makefile passes its SYSCONFDIR, /etc unless told otherwise). */
#ifndef TM_SYSCONFDIR
#define TM_SYSCONFDIR "/etc"
#endif
#define TM_DEFAULT_CONFIG TM_SYSCONFDIR "/tofmosaic/tofmosaic.conf"

struct tm_config {
	struct {
		char log_level[16];       /* error | warning | info | debug */
		double ready_wait_s;      /* READY=1 waits this long for the camera */
	} daemon;
	struct {
		char url[CFG_STR_MAX];    /* LCM provider URL */
		char channel_prefix[64];  /* channels are PREFIX_STATUS, PREFIX_FRAME, ... */
		bool publish_frames;
		char frame_compression[8]; /* none | zlib */
		double status_period_s;
	} lcm;
	struct {
		int stops;                /* frames per scan */
		double step_deg;          /* turntable step between stops */
		double start_deg;         /* angle of stop 0 */
		int settle_ms;            /* wait after in-position before grabbing */
		int frames_per_stop;      /* frames averaged into one */
		int grab_retries;         /* a grab that timed out is tried this many times more */
	} scan;
	struct {
		char root[CFG_STR_MAX];   /* scans go to ROOT/<scan id>/ */
		bool fsync;               /* fsync files and directories (off only for tests) */
		int keep_scans;           /* newest scans kept under root (0: all) */
		int min_free_mb;          /* free space a scan needs to start (0: no check) */
	} store;
	struct {
		char backend[16];         /* sim | sr4k | replay */
		double fx, fy, cx, cy;    /* lens model (sim renders with it; sr4k falls back to it) */
		double k1, k2, p1, p2, k3;
		double modulation_mhz;    /* 30 MHz -> 5.0 m non-ambiguity range */
	} camera;
	struct {
		unsigned seed;
		char scene[16];           /* room | lowtex | wall */
		double lever_x, lever_y, lever_z; /* camera centre relative to the axis at angle 0 [m], turntable frame */
		double axis_tilt_deg;     /* tilt of the rotation axis from vertical */
		double axis_tilt_azimuth_deg; /* direction of that tilt about the vertical */
		double pitch_deg;         /* camera pitched down (+) about its x axis */
		double roll_deg;          /* camera roll about its optical axis */
		double noise_mm;          /* depth sigma on white at 1.3 m, image centre, normal incidence */
		bool noise, flying_pixels, wrap, saturation, distortion, falloff;
		double amplitude_gain;    /* raw amplitude of white at 1 m, normal incidence, image centre */
	} sim;
	struct {
		char backend[16];         /* sim | gpio | modbus */
		double speed_dps;         /* cruise speed [deg/s] */
		double accel_dps2;        /* acceleration and deceleration [deg/s^2] */
		double home_timeout_s;
		double move_timeout_s;
		char calibration[CFG_STR_MAX]; /* turntable calibration file (JSON), "" = none */
		bool learn;               /* keep and refine the rig's calibration in store root/.rig.json */
	} turntable;
	struct {
		double time_scale;        /* >1 runs the simulated mechanics faster than real time */
		double backlash_deg;      /* lost motion on a reversal */
		double angle_noise_deg;   /* sigma of where a move really stops */
		double home_offset_deg;   /* where the table sits at power-on, before homing */
	} sim_turntable;
	struct {
		char chip[CFG_STR_MAX];   /* path, name, number or label; fake:NAME in tests */
		char step_line[64], dir_line[64], enable_line[64], home_line[64]; /* offset or name; "" = none */
		bool enable_active_low;
		bool home_active_low;
		char home_pull[8];        /* none | up | down */
		int steps_per_rev;        /* full steps of the motor */
		int microsteps;
		double gear_ratio;        /* motor turns per table turn */
		bool invert_direction;    /* false: positive angles drive DIR high */
		int step_pulse_us;
		int dir_setup_us;
		char home_direction[12];  /* negative | positive */
		double home_speed_dps, home_slow_dps, home_backoff_deg, home_search_deg;
		double home_offset_deg;   /* table angle at the home switch */
		double backlash_deg;      /* overshoot, so every stop is approached from one side */
		char approach[12];        /* positive | negative */
		int realtime_priority;    /* SCHED_FIFO priority of the pulse thread, 0 = none */
	} gpio_stepper;
	struct {
		char chip[CFG_STR_MAX];   /* "" = no panel */
		char button_line[64], led_line[64];
		bool button_active_low, led_active_low;
		char button_pull[8];      /* none | up | down */
		int debounce_ms;
		int long_press_ms;
		double done_s;            /* the LED stays solid this long after a scan */
	} panel;
	struct {                      /* [turntable] backend = modbus */
		char profile[16];         /* oriental-az | cia402 | generic */
		char transport[8];        /* rtu | tcp */
		char device[CFG_STR_MAX]; /* RTU: serial device */
		int baud;
		char parity[8];           /* none | even | odd */
		int data_bits, stop_bits;
		char serial_mode[8];      /* keep | rs232 | rs485 */
		char host[CFG_STR_MAX];   /* TCP: host name or address */
		int port;
		int slave;                /* unit id */
		int response_timeout_ms;
		int retries;              /* after the first try of a transaction */
		int steps_per_rev;        /* motor steps (drive resolution) per motor turn */
		double gear_ratio;        /* motor turns per table turn */
		char word_order[16];      /* high-first | low-first (cia402, generic) */
		int az_current;           /* oriental-az operating current [0.1 %] */
		/* generic: register addresses (-1: none) and bit numbers (-1: none) */
		int generic_status_reg, generic_ready_bit, generic_moving_bit, generic_in_position_bit,
		    generic_alarm_bit, generic_home_end_bit;
		int generic_alarm_reg, generic_position_reg, generic_target_reg, generic_speed_reg,
		    generic_accel_reg;
		int generic_command_reg, generic_start_bit, generic_home_bit, generic_stop_bit,
		    generic_reset_bit;
		bool generic_wide;        /* position, target, speed, acceleration are 32-bit */
		double generic_speed_scale; /* register units per step/s (and per step/s^2) */
	} modbus;
	struct {
		char library[CFG_STR_MAX]; /* libmesasr to dlopen (a name for the loader, or a path) */
		char interface[8];        /* usb | eth */
		char serial[16];          /* USB: serial number to open (decimal or 0x hex), 0 = the first camera */
		char address[64];         /* ETH: the camera's IPv4 address */
		int timeout_ms;           /* SR_SetTimeout: bound of every call that talks to the camera */
		int integration_time;     /* SR_SetIntegrationTime code: 0.3 ms + N x 0.1 ms */
		bool auto_exposure;
		int ae_min, ae_max, ae_percent, ae_desired; /* SR_SetAutoExposure's four parameters */
		int amplitude_threshold;  /* SR_SetAmplitudeThreshold: distance 0 below it */
		bool fix_pattern, denoise_anf, median; /* acquire mode flags */
		double reopen_s;          /* while there is no camera, try to open it this often */
	} sr4k;
	struct {
		char presence[8];         /* auto | hotplug | poll | off */
		char vendor[8], product[8]; /* the camera's USB ids, 0x hex or decimal */
		double poll_s;            /* bus scan period when polling */
	} usb;
	struct {
		char scan_dir[CFG_STR_MAX]; /* the scan directory whose frames are served */
		double rate_hz;           /* frames per second, as if live */
		bool loop;                /* start over after the last frame (else the camera is gone) */
	} replay;
	struct {                      /* PREFIX_COMMAND (src/daemon/commands.c) */
		bool network;             /* accept commands when the LCM URL reaches other hosts */
		bool require_hmac;        /* every command signed, even on a local URL */
		char secret_file[CFG_STR_MAX]; /* the HMAC key; root and the daemon's group */
		char seen_file[CFG_STR_MAX];   /* the newest start or home taken, across restarts */
		double max_age_s;         /* a signed command's utime within this of now */
		int max_stops;            /* START overrides: limits */
		double min_step_deg, max_step_deg;
		char projections[64];     /* comma-separated mosaic projections START may ask for */
	} commands;
};

enum cfg_type { CFG_BOOL, CFG_INT, CFG_UINT, CFG_DOUBLE, CFG_STRING, CFG_ENUM };

struct cfg_key {
	const char *section;
	const char *name;
	enum cfg_type type;
	size_t offset;            /* into struct tm_config */
	size_t size;              /* of the field; for a string, with its NUL */
	const char *def;          /* default, as it would be written in the file */
	double min, max;          /* numbers: inclusive range */
	const char *const *choices; /* enums: NULL-terminated */
	bool reloadable;
	const char *doc;          /* one line, unit included */
	/* strings: NULL when value is acceptable, else why not (a static
	 * sentence). NULL for keys with no rule beyond their length. */
	const char *(*check)(const char *value);
};

/* The table, terminated by an entry whose name is NULL. */
extern const struct cfg_key cfg_keys[];

/* Fills cfg with every default. */
void cfg_defaults(struct tm_config *cfg);

/* Parses FILE over the defaults. Returns 0, or -EINVAL (or -errno when the
 * file cannot be read) with a message "FILE:LINE: [section] key: why" in err.
 * Every error in the file is found; err holds the first, and *nerrors (if not
 * NULL) how many there were. cfg is only written on success. */
int cfg_load(struct tm_config *cfg, const char *path, char *err, size_t errlen, int *nerrors);

/* The same over a string (used by the fuzzer and tests); name labels errors. */
int cfg_load_string(struct tm_config *cfg, const char *text, const char *name,
		    char *err, size_t errlen, int *nerrors);

/* cfg_load and cfg_load_string that also hand every error message, in line
 * order, to each (if not NULL), so that a caller can log them all. */
typedef void (*cfg_error_fn)(const char *msg, void *ud);
int cfg_load_each(struct tm_config *cfg, const char *path, cfg_error_fn each, void *ud,
		  char *err, size_t errlen, int *nerrors);
int cfg_load_string_each(struct tm_config *cfg, const char *text, const char *name,
			 cfg_error_fn each, void *ud, char *err, size_t errlen, int *nerrors);

/* Sets one key from text, as a line "key = value" in [section] would.
 * Returns 0 or -EINVAL with a message "[section] key: why" in err (cfg is
 * then unchanged). */
int cfg_set(struct tm_config *cfg, const char *section, const char *name, const char *value,
	    char *err, size_t errlen);

/* cfg_set for the text "SECTION.KEY=VALUE" (the daemon's and the tool's
 * --set). 0 or -EINVAL with the reason in err. */
int cfg_set_assignment(struct tm_config *cfg, const char *assignment, char *err, size_t errlen);

/* Writes every key with its effective value, grouped by section, as a valid
 * config file. */
void cfg_print(const struct tm_config *cfg, FILE *out);

/* The same with a header and, above every key, a comment line with its doc,
 * its range or choices and whether a reload changes it. conf/tofmosaic.conf
 * is this output for cfg_defaults(); a unit test keeps them identical. */
void cfg_print_documented(const struct tm_config *cfg, FILE *out);

/* The number a key such as [sr4k] serial or [usb] vendor holds: decimal,
 * or hex after 0x (a leading 0 is not octal), as its check accepted it. */
unsigned long cfg_number(const char *v);

/* The key [section] name, or NULL. */
const struct cfg_key *cfg_find(const char *section, const char *name);

/* For a reload: copies into *running the keys that may change while running;
 * for every non-reloadable key that differs, calls warn (if not NULL) with
 * "[section] key" and leaves the running value. Returns how many keys
 * needed a restart. */
int cfg_apply_reload(struct tm_config *running, const struct tm_config *next,
		     void (*warn)(const char *section, const char *name, void *ud), void *ud);

#endif

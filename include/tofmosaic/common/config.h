/* config.h - the daemon's configuration: its values and the shape of a key.
 *
 * Every key has a section, a type, a default, a range or an enum, and says
 * whether a reload (SIGHUP) may change it. The room a section belongs to
 * brings its rows (tofmosaic/common/config_rows.h; a backend's ride on its
 * ops), and the parser in the config room (tofmosaic/config/config.h) walks
 * them all. The parsed values land in the plain struct tm_config below;
 * modules read their fields directly. */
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

/* The enum keys' values: the parser stores the index of the choice, and the
 * rows' label tables spell them (designated initializers keep the two in
 * step). Keys that name a backend, a profile or a scene hold an index into
 * the table of the room that owns them instead, and only that room names
 * its entries. */
enum cfg_log_level { CFG_LOG_ERROR, CFG_LOG_WARNING, CFG_LOG_INFO, CFG_LOG_DEBUG };
enum cfg_compression { CFG_COMPRESSION_NONE, CFG_COMPRESSION_ZLIB };
enum cfg_pull { CFG_PULL_NONE, CFG_PULL_UP, CFG_PULL_DOWN };
enum cfg_direction { CFG_DIR_NEGATIVE, CFG_DIR_POSITIVE };
enum cfg_mb_transport { CFG_MB_RTU, CFG_MB_TCP };
enum cfg_mb_parity { CFG_MB_PARITY_NONE, CFG_MB_PARITY_EVEN, CFG_MB_PARITY_ODD };
enum cfg_mb_serial_mode { CFG_MB_SERIAL_KEEP, CFG_MB_SERIAL_RS232, CFG_MB_SERIAL_RS485 };
enum cfg_mb_word_order { CFG_MB_HIGH_FIRST, CFG_MB_LOW_FIRST };
enum cfg_sr4k_interface { CFG_SR4K_USB, CFG_SR4K_ETH };
enum cfg_usb_presence { CFG_USB_AUTO, CFG_USB_HOTPLUG, CFG_USB_POLL, CFG_USB_OFF };

struct tm_config {
	struct {
		enum cfg_log_level log_level;
		double ready_wait_s;      /* READY=1 waits this long for the camera */
	} daemon;
	struct {
		char url[CFG_STR_MAX];    /* LCM provider URL */
		char channel_prefix[64];  /* channels are PREFIX_STATUS, PREFIX_FRAME, ... */
		bool publish_frames;
		enum cfg_compression frame_compression;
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
		int backend;              /* a row of the camera room's backend table (camera.c) */
		double fx, fy, cx, cy;    /* lens model (sim renders with it; sr4k falls back to it) */
		double k1, k2, p1, p2, k3;
		double modulation_mhz;    /* 30 MHz -> 5.0 m non-ambiguity range */
	} camera;
	struct {
		unsigned seed;
		int scene;                /* an index into scene_names() (sim/scene.c) */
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
		int backend;              /* a row of the turntable room's backend table (turntable.c) */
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
		enum cfg_pull home_pull;
		int steps_per_rev;        /* full steps of the motor */
		int microsteps;
		double gear_ratio;        /* motor turns per table turn */
		bool invert_direction;    /* false: positive angles drive DIR high */
		int step_pulse_us;
		int dir_setup_us;
		enum cfg_direction home_direction;
		double home_speed_dps, home_slow_dps, home_backoff_deg, home_search_deg;
		double home_offset_deg;   /* table angle at the home switch */
		double backlash_deg;      /* overshoot, so every stop is approached from one side */
		enum cfg_direction approach;
		int realtime_priority;    /* SCHED_FIFO priority of the pulse thread, 0 = none */
	} gpio_stepper;
	struct {
		char chip[CFG_STR_MAX];   /* "" = no panel */
		char button_line[64], led_line[64];
		bool button_active_low, led_active_low;
		enum cfg_pull button_pull;
		int debounce_ms;
		int long_press_ms;
		double done_s;            /* the LED stays solid this long after a scan */
	} panel;
	struct {                      /* [turntable] backend = modbus */
		int profile;              /* a row of the profile table (modbus_profiles.c) */
		enum cfg_mb_transport transport;
		char device[CFG_STR_MAX]; /* RTU: serial device */
		int baud;
		enum cfg_mb_parity parity;
		int data_bits, stop_bits;
		enum cfg_mb_serial_mode serial_mode;
		char host[CFG_STR_MAX];   /* TCP: host name or address */
		int port;
		int slave;                /* unit id */
		int response_timeout_ms;
		int retries;              /* after the first try of a transaction */
		int steps_per_rev;        /* motor steps (drive resolution) per motor turn */
		double gear_ratio;        /* motor turns per table turn */
		enum cfg_mb_word_order word_order; /* cia402, generic */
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
		enum cfg_sr4k_interface interface;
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
		enum cfg_usb_presence presence;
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
	/* enums: the label of choice i, NULL past the last; the value stored
	 * is the index (an int-sized field) */
	const char *(*label)(int i);
	bool reloadable;
	const char *doc;          /* one line, unit included */
	/* strings: NULL when value is acceptable, else why not (a static
	 * sentence). NULL for keys with no rule beyond their length. */
	const char *(*check)(const char *value);
};

/* The number a key such as [sr4k] serial or [usb] vendor holds: decimal,
 * or hex after 0x (a leading 0 is not octal), as its check accepted it. */
unsigned long cfg_number(const char *v);

#endif

/* modbus_private.h - between the Modbus drive backend (modbus.c: faults and
 * the turntable state), its register-map profiles (modbus_profiles.c: which
 * registers mean what on one kind of drive) and the link both use
 * (modbus_link.c: transactions, retries, word order). */
#ifndef TOFMOSAIC_TURNTABLE_MODBUS_PRIVATE_H
#define TOFMOSAIC_TURNTABLE_MODBUS_PRIVATE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include <modbus.h>

struct tm_config;
struct mb_drive;

/* The drive's steps per table degree ([modbus] steps_per_rev and gear_ratio). */
double mb_steps_per_deg(const struct tm_config *cfg);

/* What one status read tells. */
struct mb_status {
	bool ready;           /* powered and able to take a command */
	bool moving;
	bool in_position;     /* at rest at the commanded position */
	bool home_end;        /* homing finished (what the drive says) */
	bool alarm;
	bool have_code;       /* alarm_code was read with the status */
	uint32_t alarm_code;
};

/* One register map. Every op is a few transactions through mb_read and
 * mb_write and returns 0 or their -errno (the reason is in the drive's
 * error text). */
struct mb_profile {
	const char *name;
	/* NULL, or why the config cannot drive this profile (a sentence in err) */
	int (*check)(const struct tm_config *cfg, char *err, size_t errlen);
	int (*home)(struct mb_drive *d);
	/* absolute target [steps], speed [steps/s], acceleration [steps/s^2] */
	int (*move)(struct mb_drive *d, int32_t target, uint32_t speed, uint32_t accel);
	int (*stop)(struct mb_drive *d);
	int (*reset_alarm)(struct mb_drive *d);
	int (*read_status)(struct mb_drive *d, struct mb_status *st);
	int (*read_alarm)(struct mb_drive *d, uint32_t *code);
	int (*read_position)(struct mb_drive *d, int32_t *steps);
	bool words_high_first;   /* 32-bit values upper word first, whatever [modbus] word_order says */
	/* the drive's name for an alarm code, or NULL */
	const char *(*alarm_text)(uint32_t code);
	/* what a failed homing needs on this drive (set up once on it), or NULL */
	const char *home_hint;
	/* optional: the largest |target| [steps] the drive takes, and the
	 * register's name for a message; NULL is a signed 32-bit register */
	double (*target_max)(const struct tm_config *cfg, const char **what);
};

extern const struct mb_profile mb_profile_oriental_az;
extern const struct mb_profile mb_profile_cia402;
extern const struct mb_profile mb_profile_generic;

/* The profile called NAME, or NULL. */
const struct mb_profile *mb_profile_find(const char *name);
/* Profile i of [modbus] profile's table, and its label; NULL past the last. */
const struct mb_profile *mb_profile_at(int i);
const char *mb_profile_label(int i);

/* The drive's link, as the profiles and the backend both see it
 * (modbus_link.c): libmodbus's context or the fuzzer's stand-in bus, and
 * the last transaction's failure. */
struct mb_fake_bus;
struct mb_drive {
	const struct tm_config *cfg;
	modbus_t *ctx;
	const struct mb_fake_bus *fake; /* in place of ctx, for the fuzzer */
	bool connected;
	bool words_high_first;     /* the profile's: 32-bit values upper word first whatever the config */
	char where[96];            /* "slave 1 on /dev/ttyUSB0" */
	char why[256];             /* the last transaction's failure */
	int scratch[4];
};
/* Opens the link if it is not (0 or -errno); closes it (reopened by the
 * next transaction). */
int mb_link_open(struct mb_drive *d);
void mb_link_close(struct mb_drive *d);

/* The drive as the profiles see it. */
const struct tm_config *mb_config(const struct mb_drive *d);
bool mb_high_first(const struct mb_drive *d);
/* Per-profile memory that survives between calls (e.g. the CiA-402 mode
 * last written); zero at create. */
int *mb_scratch(struct mb_drive *d);

/* One read of holding registers (function 03) / one write (06 for one
 * register, 16 for more), each with the retry policy. what names the
 * registers in the error text ("status"). 0 or -errno. */
int mb_read(struct mb_drive *d, int addr, int n, uint16_t *out, const char *what);
int mb_write(struct mb_drive *d, int addr, int n, const uint16_t *v, const char *what);
int mb_write1(struct mb_drive *d, int addr, uint16_t v, const char *what);
/* Sets the error text for a failure a profile found itself. */
void mb_why(struct mb_drive *d, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* 32-bit values as two registers, in the drive's word order. */
void mb_put32(const struct mb_drive *d, uint16_t *w, uint32_t v);
uint32_t mb_get32(const struct mb_drive *d, const uint16_t *w);

/* A stand-in for libmodbus, for the fuzzer: every read is answered and
 * every write taken by these, which return 0 or the errno value libmodbus
 * would set (ETIMEDOUT, EMBXILADD, EMBBADCRC, ECONNRESET, ...). */
struct mb_fake_bus {
	int (*read)(void *ud, int addr, int n, uint16_t *out);
	int (*write)(void *ud, int addr, int n, const uint16_t *v);
	void *ud;
};

/* tt_create for [turntable] backend = modbus, over bus instead of the
 * configured link. NULL with errno set and a sentence in err. */
struct tt *mb_create_on(const struct tm_config *cfg, const struct mb_fake_bus *bus, char *err, size_t errlen);

#endif

/* modbus_link.c - the drive's link as the Modbus backend (modbus.c) and its
 * register-map profiles (modbus_profiles.c) both use it: one transaction
 * with the retry policy, the word order of 32-bit values, the error text.
 * Below both, so that neither file reaches into the other.
 *
 * Retries. Every transaction waits at most [modbus] response_timeout_ms for
 * its answer and is tried retries + 1 times. An exception answer is not
 * retried (the drive has decided). A link that dropped (TCP reset, serial
 * device gone) is closed and reopened by the next try. */
#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>

#include <modbus.h>

#include "tofmosaic/common/config.h"
#include "tofmosaic/common/log.h"
#include "turntable/modbus_private.h"

double mb_steps_per_deg(const struct tm_config *cfg)
{
	return cfg->modbus.steps_per_rev * cfg->modbus.gear_ratio / 360.0;
}

const struct tm_config *mb_config(const struct mb_drive *d)
{
	return d->cfg;
}

bool mb_high_first(const struct mb_drive *d)
{
	return d->cfg->modbus.word_order == CFG_MB_HIGH_FIRST;
}

int *mb_scratch(struct mb_drive *d)
{
	return d->scratch;
}

void mb_put32(const struct mb_drive *d, uint16_t *w, uint32_t v)
{
	bool hf = d->words_high_first || mb_high_first(d);
	w[hf ? 0 : 1] = (uint16_t)(v >> 16);
	w[hf ? 1 : 0] = (uint16_t)(v & 0xffff);
}

uint32_t mb_get32(const struct mb_drive *d, const uint16_t *w)
{
	bool hf = d->words_high_first || mb_high_first(d);
	return (uint32_t)w[hf ? 0 : 1] << 16 | w[hf ? 1 : 0];
}

/* --- the link ------------------------------------------------------------ */

static bool is_exception(int e)
{
	return e >= EMBXILFUN && e <= EMBXGTAR;
}

/* The link is unusable and must be reopened (as opposed to one bad frame). */
static bool is_link_error(int e)
{
	return e == ECONNRESET || e == EPIPE || e == ECONNREFUSED || e == ENOTCONN || e == EBADF ||
	       e == EIO || e == ENXIO || e == ENODEV || e == ECONNABORTED || e == EHOSTUNREACH ||
	       e == ENETUNREACH;
}

void mb_link_close(struct mb_drive *d)
{
	if (d->connected && d->ctx)
		modbus_close(d->ctx);
	d->connected = false;
}

int mb_link_open(struct mb_drive *d)
{
	if (d->connected)
		return 0;
	if (d->fake) {
		d->connected = true;
		return 0;
	}
	if (modbus_connect(d->ctx) < 0)
		return -errno;
	d->connected = true;
	const enum cfg_mb_serial_mode mode = d->cfg->modbus.serial_mode;
	if (d->cfg->modbus.transport == CFG_MB_RTU && mode != CFG_MB_SERIAL_KEEP) {
		int m = mode == CFG_MB_SERIAL_RS485 ? MODBUS_RTU_RS485 : MODBUS_RTU_RS232;
		/* a pseudo-terminal or a plain UART has no RS-485 ioctl; the line
		 * still works as it is wired */
		if (modbus_rtu_set_serial_mode(d->ctx, m) < 0)
			log_warn("tt modbus: %s: setting %s mode: %s, ignoring", d->where,
				 m == MODBUS_RTU_RS485 ? "rs485" : "rs232",
				 modbus_strerror(errno));
	}
	return 0;
}

/* One transaction with the retry policy. op returns what libmodbus does
 * (-1 with errno on failure). */
typedef int (*xfer_fn)(modbus_t *ctx, int addr, int n, uint16_t *buf);

static int xfer_read(modbus_t *ctx, int addr, int n, uint16_t *buf)
{
	return modbus_read_registers(ctx, addr, n, buf);
}

static int xfer_write(modbus_t *ctx, int addr, int n, uint16_t *buf)
{
	return n == 1 ? modbus_write_register(ctx, addr, buf[0]) : modbus_write_registers(ctx, addr, n, buf);
}

static int xfer(struct mb_drive *d, xfer_fn op, const char *verb, int addr, int n, uint16_t *buf,
		const char *what)
{
	int tries = d->cfg->modbus.retries + 1, e = 0, i;
	for (i = 0; i < tries; i++) {
		if ((e = -mb_link_open(d)) != 0) {
			/* no address: this goes into the status on the bus; the
			 * start's log and selftest name it */
			snprintf(d->why, sizeof(d->why), "cannot reach the drive (slave %d over %s): %s",
				 d->cfg->modbus.slave, d->cfg->modbus.transport == CFG_MB_TCP ? "tcp" : "rtu",
				 modbus_strerror(e));
			continue;
		}
		if (d->fake) {
			e = op == xfer_read ? d->fake->read(d->fake->ud, addr, n, buf)
					    : d->fake->write(d->fake->ud, addr, n, buf);
			if (e == 0)
				return 0;
		} else if (op(d->ctx, addr, n, buf) >= 0) {
			return 0;
		} else {
			e = errno;
		}
		if (is_exception(e)) {
			snprintf(d->why, sizeof(d->why), "%s %s 0x%04X: exception %02X (%s)", verb, what, addr,
				 e - MODBUS_ENOBASE, modbus_strerror(e));
			return -EPROTO;
		}
		if (is_link_error(e)) {
			mb_link_close(d);
		} else {
			/* a late or damaged answer must not be taken for the next
			 * one; on TCP the stream itself may be out of step. On a
			 * serial line a reply can still be on its way after its
			 * timeout, and would answer the next request of the same
			 * shape: wait one more timeout for the line to go quiet,
			 * then drop what came (the worst case of a poll counts it) */
			if (d->ctx && e == ETIMEDOUT && d->cfg->modbus.transport == CFG_MB_RTU)
				usleep((useconds_t)d->cfg->modbus.response_timeout_ms * 1000u);
			if (d->ctx)
				(void)modbus_flush(d->ctx);
			if (d->cfg->modbus.transport == CFG_MB_TCP && e != ETIMEDOUT)
				mb_link_close(d);
		}
	}
	snprintf(d->why, sizeof(d->why), "%s %s 0x%04X: %s (%d %s)", verb, what, addr,
		 e == ETIMEDOUT ? "no answer" : modbus_strerror(e), tries, tries == 1 ? "try" : "tries");
	return e == ETIMEDOUT ? -ETIMEDOUT : -EIO;
}

int mb_read(struct mb_drive *d, int addr, int n, uint16_t *out, const char *what)
{
	return xfer(d, xfer_read, "read", addr, n, out, what);
}

int mb_write(struct mb_drive *d, int addr, int n, const uint16_t *v, const char *what)
{
	uint16_t buf[MODBUS_MAX_WRITE_REGISTERS];
	if (n < 1 || n > MODBUS_MAX_WRITE_REGISTERS)
		return -EINVAL;
	memcpy(buf, v, (size_t)n * sizeof(*v));
	return xfer(d, xfer_write, "write", addr, n, buf, what);
}

int mb_write1(struct mb_drive *d, int addr, uint16_t v, const char *what)
{
	return mb_write(d, addr, 1, &v, what);
}

void mb_why(struct mb_drive *d, const char *fmt, ...)
{
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(d->why, sizeof(d->why), fmt, ap);
	va_end(ap);
}

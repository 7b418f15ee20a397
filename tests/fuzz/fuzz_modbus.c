/* fuzz_modbus.c - the Modbus drive backend with arbitrary answers from the
 * drive: every register a read returns, and whether a transaction fails
 * (and how), comes from the input, as do the commands given between polls.
 * Whatever the drive says, the backend must stay within its contract: polls
 * return 0, the state is one of tt_state's, a fault has a reason, positions
 * are finite, and a move needs a home.
 *
 * Input: byte 0 picks the profile and word order; then records of
 * [command byte, angle byte] interleaved with what the bus hands out. */
#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <modbus.h>

#include "tofmosaic/config/config.h"
#include "tofmosaic/turntable/turntable.h"
#include "turntable/modbus_private.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

struct input {
	const uint8_t *p;
	size_t left;
};

static unsigned take(struct input *in)
{
	if (!in->left)
		return 0;
	in->left--;
	return *in->p++;
}

/* One byte says whether the transaction fails, and how. */
static int outcome(struct input *in)
{
	static const int errs[] = { ETIMEDOUT, EMBXILADD, EMBXSFAIL, EMBXSBUSY, EMBBADCRC, EMBBADDATA,
				    ECONNRESET, EMBMDATA, EMBXILVAL, EPIPE };
	unsigned b = take(in);
	return b < sizeof(errs) / sizeof(errs[0]) ? errs[b] : 0;
}

static int fake_read(void *ud, int addr, int n, uint16_t *out)
{
	struct input *in = ud;
	int e = outcome(in);
	for (int i = 0; i < n; i++) {
		unsigned hi = take(in);
		out[i] = (uint16_t)(hi << 8 | take(in));
	}
	return e;
}

static int fake_write(void *ud, int addr, int n, const uint16_t *v)
{
	return outcome(ud);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	static struct tm_config cfg;
	static const char *const profiles[] = { "oriental-az", "cia402", "generic" };
	struct input in = { data, size };
	char err[256];

	cfg_defaults(&cfg);
	if (cfg_set(&cfg, "turntable", "backend", "modbus", NULL, 0) < 0)
		abort();
	unsigned sel = take(&in);
	if (cfg_set(&cfg, "modbus", "profile", profiles[sel % 3], NULL, 0) < 0)
		abort();
	if (cfg_set(&cfg, "modbus", "word_order", sel & 4 ? "low-first" : "high-first", NULL, 0) < 0)
		abort();
	cfg.modbus.generic_wide = !(sel & 8);
	cfg.modbus.gear_ratio = sel & 16 ? 3.5 : 1;
	cfg.modbus.generic_status_reg = 10;
	cfg.modbus.generic_moving_bit = 1;
	cfg.modbus.generic_in_position_bit = 2;
	cfg.modbus.generic_alarm_bit = sel & 32 ? -1 : 3;
	cfg.modbus.generic_home_end_bit = sel & 64 ? -1 : 4;
	cfg.modbus.generic_alarm_reg = 11;
	cfg.modbus.generic_position_reg = 12;
	cfg.modbus.generic_target_reg = 20;
	cfg.modbus.generic_speed_reg = 22;
	cfg.modbus.generic_command_reg = 30;
	cfg.modbus.generic_start_bit = 0;
	cfg.modbus.generic_home_bit = 1;
	cfg.modbus.generic_stop_bit = 2;

	struct mb_fake_bus bus = { fake_read, fake_write, &in };
	struct tt *t = mb_create_on(&cfg, &bus, err, sizeof(err));
	if (!t)
		abort();
	bool homed = false;
	for (int step = 0; step < 256 && in.left; step++) {
		unsigned cmd = take(&in), arg = take(&in);
		int rc = 0;
		switch (cmd % 8) {
		case 0:
			rc = tt_home(t);
			break;
		case 1:
			rc = tt_move_to(t, ((int)arg - 128) * 3.0);
			if (!homed && rc == 0)
				abort();   /* never a move from an unhomed table */
			break;
		case 2:
			rc = tt_stop(t);
			break;
		default:
			break;
		}
		if (rc > 0)
			abort();
		struct tt_status st;
		if (tt_poll(t, &st) != 0)
			abort();
		if (st.state > TT_FAULT || !isfinite(st.position_deg) || !isfinite(st.commanded_deg))
			abort();
		if (memchr(st.fault, '\0', sizeof(st.fault)) == NULL)
			abort();
		if ((st.state == TT_FAULT) != (st.fault[0] != '\0'))
			abort();
		homed = st.homed;
	}
	tt_destroy(t);
	return 0;
}

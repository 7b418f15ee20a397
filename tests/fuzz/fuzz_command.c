/* fuzz_command.c - cmd_parse and cmd_auth on arbitrary bytes, as the daemon
 * runs them on every packet of PREFIX_COMMAND. Beyond not crashing: a
 * command that parses is inside the limits and encodes back to exactly the
 * bytes it came from (nothing was read but what is there), and a refusal
 * says why. The seeds signed_fuzz_key_* are signed with this target's key
 * at its clock, so that mutations start inside the HMAC and replay paths. */
#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/bus/command.h"
#include "tofmosaic/config/config.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static struct cmd_replay cache;

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	static const uint8_t key[] = "fuzzing-key-of-some-length";
	struct tm_config cfg;
	cfg_defaults(&cfg);
	struct cmd_limits lim;
	if (cmd_limits_from_config(&cfg, &lim) < 0)
		abort();
	struct cmd c;
	char why[512] = "";
	int rc = cmd_parse(data, size, &lim, &c, why, sizeof(why));
	if (rc != 0 && (!why[0] || (rc != -EPROTO && rc != -EINVAL)))
		abort();
	if (rc == -EPROTO)
		return 0;
	char awhy[256];
	/* the daemon's clock is sane; the sender's utime is whatever came */
	(void)cmd_auth(&c, data, size, key, sizeof(key) - 1, 1765600000000000LL, 1000000000LL, 30000000, &cache, awhy, sizeof(awhy));
	if (rc != 0)
		return 0;
	if (c.code < CMD_START || c.code > CMD_STATUS || c.stops < 0 || c.stops > lim.max_stops ||
	    !isfinite(c.step_deg) || !c.sender[0] || c.seq < 0)
		abort();
	void *out;
	size_t len;
	if (cmd_encode(&c, NULL, 0, &out, &len) < 0)
		return 0;
	if (len != size || memcmp(out, data, size) != 0)
		abort();
	free(out);
	return 0;
}

/* status_wire.c - status_t walked before lcm-gen's decoder (status_wire.h).
 *
 * The layout: fingerprint, utime, seq, state, state_name, scan_id,
 * scan_dir, frames_done, frames_planned, angle_deg, last_error,
 * command_seq, command_reply, six int32 counters, nparts, then nparts
 * names, nparts health bytes, nparts details; exactly len bytes. */
#include <errno.h>
#include <stdint.h>
#include <string.h>

#include "tofmosaic/bus/status_wire.h"
#include "bus/wire.h"

static int walk(const uint8_t *b, size_t len, char *why, size_t whylen)
{
	static const char W[] = "status";
	size_t pos = 0;
	int rc;
	if (len > STATUS_MAX_BYTES) {
		snprintf(why, whylen, "malformed status: %zu bytes, more than a status (%d)", len, STATUS_MAX_BYTES);
		return -EPROTO;
	}
	if ((rc = wire_need(W, len, pos, 8 + 8 + 8 + 1, "state_name", why, whylen)) < 0)
		return rc;
	pos = 25;
	static const char *const strs[] = { "state_name", "scan_id", "scan_dir" };
	for (int i = 0; i < 3; i++)
		if ((rc = wire_string(W, b, len, &pos, strs[i], why, whylen)) < 0)
			return rc;
	if ((rc = wire_need(W, len, pos, 4 + 4 + 8, "last_error", why, whylen)) < 0)
		return rc;
	pos += 16;
	if ((rc = wire_string(W, b, len, &pos, "last_error", why, whylen)) < 0)
		return rc;
	if ((rc = wire_need(W, len, pos, 8, "command_reply", why, whylen)) < 0)
		return rc;
	pos += 8;
	if ((rc = wire_string(W, b, len, &pos, "command_reply", why, whylen)) < 0)
		return rc;
	if ((rc = wire_need(W, len, pos, 6 * 4 + 2, "nparts", why, whylen)) < 0)
		return rc;
	pos += 24;
	int64_t n = wire_be(b + pos, 2);
	pos += 2;
	if (n < 0 || n > STATUS_MAX_PARTS) {
		snprintf(why, whylen, "malformed status: nparts %lld (0..%d)", (long long)n, STATUS_MAX_PARTS);
		return -EPROTO;
	}
	for (int64_t i = 0; i < n; i++)
		if ((rc = wire_string(W, b, len, &pos, "part_name", why, whylen)) < 0)
			return rc;
	if ((rc = wire_need(W, len, pos, (size_t)n, "part_health", why, whylen)) < 0)
		return rc;
	pos += (size_t)n;
	for (int64_t i = 0; i < n; i++)
		if ((rc = wire_string(W, b, len, &pos, "part_detail", why, whylen)) < 0)
			return rc;
	if (pos != len) {
		snprintf(why, whylen, "malformed status: %zu bytes after its last field", len - pos);
		return -EPROTO;
	}
	return 0;
}

int status_decode(const void *buf, size_t len, tofmosaic_status_t *out, char *why, size_t whylen)
{
	memset(out, 0, sizeof(*out));
	int rc = walk(buf, len, why, whylen);
	if (rc < 0)
		return rc;
	if (tofmosaic_status_t_decode(buf, 0, (int)len, out) != (int)len) {
		/* a wrong fingerprint: another type on this channel */
		tofmosaic_status_t_decode_cleanup(out);
		memset(out, 0, sizeof(*out));
		snprintf(why, whylen, "malformed status: not a tofmosaic.status_t (fingerprint)");
		return -EPROTO;
	}
	return 0;
}

/* wire.h - walking LCM's wire format before lcm-gen's decoder sees it.
 *
 * lcm-gen 1.3.1's C decoder trusts the lengths on the wire: a negative
 * string or array length becomes a memcpy of ~2^64 bytes, and a string
 * without its NUL is later read past its end by strlen. Whatever decodes
 * bytes from the network (the daemon's commands, the client's status)
 * first walks them with these, then lets the generated decoder do the real
 * work into a zeroed struct. `what` names the message in the errors
 * ("malformed status: ..."). */
#ifndef TOFMOSAIC_BUS_WIRE_H
#define TOFMOSAIC_BUS_WIRE_H

#include <errno.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

/* A big-endian integer of n bytes, sign-extended. */
static inline int64_t wire_be(const uint8_t *p, int n)
{
	uint64_t v = 0;
	for (int i = 0; i < n; i++)
		v = v << 8 | p[i];
	if (n < 8 && (v >> (8 * n - 1)))
		v |= ~(uint64_t)0 << (8 * n);
	return (int64_t)v;
}

/* n more bytes at pos, or -EPROTO naming the field they were for. */
static inline int wire_need(const char *what, size_t len, size_t pos, size_t n, const char *name, char *why,
			    size_t whylen)
{
	if (pos <= len && len - pos >= n)
		return 0;
	snprintf(why, whylen, "malformed %s: truncated before %s", what, name);
	return -EPROTO;
}

/* A string at *pos: its length (with the NUL) within the buffer, the NUL
 * last and nowhere else; *pos moves past it. */
static inline int wire_string(const char *what, const uint8_t *b, size_t len, size_t *pos, const char *name,
			      char *why, size_t whylen)
{
	int rc = wire_need(what, len, *pos, 4, name, why, whylen);
	if (rc < 0)
		return rc;
	int64_t n = wire_be(b + *pos, 4);
	*pos += 4;
	if (n < 1 || (uint64_t)n > len - *pos) {
		snprintf(why, whylen, "malformed %s: %s length %lld outside the message", what, name, (long long)n);
		return -EPROTO;
	}
	if (memchr(b + *pos, '\0', (size_t)n) != b + *pos + n - 1) {
		snprintf(why, whylen, "malformed %s: %s is not one NUL-terminated string", what, name);
		return -EPROTO;
	}
	*pos += (size_t)n;
	return 0;
}

#endif

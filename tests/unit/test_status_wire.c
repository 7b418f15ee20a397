/* test_status_wire.c - status_decode: what lcm-gen encodes comes back
 * whole; every truncation, a negative or overlong length, a string
 * without its NUL, a part count out of range and trailing bytes are
 * refused with a reason, never handed to the generated decoder. */
#include <errno.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <cmocka.h>

#include "tofmosaic/bus/status_wire.h"

static uint8_t *encode(int *n)
{
	char n0[] = "camera", n1[] = "turntable", d0[] = "sim 0001", d1[] = "sim: fault";
	char st[] = "moving", id[] = "20261213-120000", dir[] = "/var/lib/tofmosaic/scans/20261213-120000";
	char none[] = "", reply[] = "accepted";
	char *names[2] = { n0, n1 }, *details[2] = { d0, d1 };
	int8_t health[2] = { 0, 2 };
	tofmosaic_status_t s = {
		.utime = 1765600000000000LL, .seq = 7, .state = 2, .state_name = st, .scan_id = id, .scan_dir = dir,
		.frames_done = 3, .frames_planned = 8, .angle_deg = 30.0, .last_error = none, .command_seq = 5,
		.command_reply = reply, .scans_completed = 1, .nparts = 2, .part_name = names, .part_health = health,
		.part_detail = details,
	};
	*n = tofmosaic_status_t_encoded_size(&s);
	uint8_t *b = malloc((size_t)*n);
	assert_int_equal(tofmosaic_status_t_encode(b, 0, *n, &s), *n);
	return b;
}

static void test_round_trip(void **state)
{
	int n;
	uint8_t *b = encode(&n);
	tofmosaic_status_t m;
	char why[256];
	assert_int_equal(status_decode(b, (size_t)n, &m, why, sizeof(why)), 0);
	assert_string_equal(m.state_name, "moving");
	assert_int_equal(m.nparts, 2);
	assert_string_equal(m.part_detail[1], "sim: fault");
	tofmosaic_status_t_decode_cleanup(&m);
	free(b);
}

static void refused(const uint8_t *b, size_t n, const char *expect)
{
	tofmosaic_status_t m;
	char why[256] = "";
	assert_int_equal(status_decode(b, n, &m, why, sizeof(why)), -EPROTO);
	if (!strstr(why, expect))
		fail_msg("expected '%s' in '%s'", expect, why);
}

static void test_hostile(void **state)
{
	int n;
	uint8_t *b = encode(&n);
	for (int k = 0; k < n; k++)
		refused(b, (size_t)k, "malformed status");
	uint8_t *c = malloc((size_t)n + 1);
	memcpy(c, b, (size_t)n);
	c[n] = 0;
	refused(c, (size_t)n + 1, "after its last field");
	/* state_name's length (at byte 25): negative, then past the end */
	memcpy(c, b, (size_t)n);
	c[25] = 0xff, c[26] = 0xff, c[27] = 0xff, c[28] = 0xf0;
	refused(c, (size_t)n, "state_name length");
	memcpy(c, b, (size_t)n);
	c[25] = 0, c[26] = 0x10;
	refused(c, (size_t)n, "state_name length");
	/* "moving" without its NUL: the length one short */
	memcpy(c, b, (size_t)n);
	c[28] = 6;
	refused(c, (size_t)n, "state_name");
	/* another type's fingerprint */
	memcpy(c, b, (size_t)n);
	c[0] ^= 0x55;
	refused(c, (size_t)n, "fingerprint");
	/* the part count (2 bytes before the parts: names 11 + 14, health 2,
	 * details 13 + 15): negative, and beyond any status */
	memcpy(c, b, (size_t)n);
	c[n - 57] = 0xff, c[n - 56] = 0xff;
	refused(c, (size_t)n, "nparts -1");
	c[n - 57] = 0x7f;
	refused(c, (size_t)n, "nparts 32767");
	free(c);
	free(b);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_round_trip),
		cmocka_unit_test(test_hostile),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

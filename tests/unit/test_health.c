/* test_health.c - the parts' health as status_t carries it: each part keeps
 * the place it first reported in, a report updates it there, a ninth part
 * is refused and a long detail is cut, not overrun. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <errno.h>
#include <string.h>
#include <cmocka.h>

#include "daemon/health.h"

static void test_parts_keep_their_place(void **state)
{
	struct health h = { .n = 0 };
	assert_int_equal(health_report(&h, "camera", BUS_HEALTH_ABSENT, "no camera: %s", "unplugged"), 0);
	assert_int_equal(health_report(&h, "turntable", BUS_HEALTH_OK, "%s", "sim"), 0);
	assert_int_equal(health_report(&h, "config", BUS_HEALTH_OK, "loaded %s", "/etc/tofmosaic/tofmosaic.conf"), 0);
	/* the camera comes back: same place, new health and detail */
	assert_int_equal(health_report(&h, "camera", BUS_HEALTH_OK, "SR4000 on %s", "usb:003/004"), 0);
	struct bus_part parts[BUS_MAX_PARTS];
	assert_int_equal(health_parts(&h, parts, BUS_MAX_PARTS), 3);
	assert_string_equal(parts[0].name, "camera");
	assert_int_equal(parts[0].health, BUS_HEALTH_OK);
	assert_string_equal(parts[0].detail, "SR4000 on usb:003/004");
	assert_string_equal(parts[1].name, "turntable");
	assert_string_equal(parts[2].name, "config");
	assert_string_equal(parts[2].detail, "loaded /etc/tofmosaic/tofmosaic.conf");
	/* a reader with room for fewer gets the first ones */
	assert_int_equal(health_parts(&h, parts, 2), 2);
}

static void test_no_room_for_a_ninth(void **state)
{
	struct health h = { .n = 0 };
	char name[16];
	for (int i = 0; i < BUS_MAX_PARTS; i++) {
		snprintf(name, sizeof(name), "part%d", i);
		assert_int_equal(health_report(&h, name, BUS_HEALTH_OK, "%d", i), 0);
	}
	assert_int_equal(health_report(&h, "one-more", BUS_HEALTH_FAILED, "x"), -ENOSPC);
	assert_int_equal(h.n, BUS_MAX_PARTS);
	/* those there still update */
	assert_int_equal(health_report(&h, "part3", BUS_HEALTH_DEGRADED, "late"), 0);
	assert_int_equal(h.part[3].health, BUS_HEALTH_DEGRADED);
}

static void test_long_detail_is_cut(void **state)
{
	struct health h = { .n = 0 };
	char big[1000];
	memset(big, 'x', sizeof(big) - 1);
	big[sizeof(big) - 1] = '\0';
	assert_int_equal(health_report(&h, "a-name-longer-than-fifteen", BUS_HEALTH_OK, "%s", big), 0);
	assert_int_equal(strlen(h.part[0].detail), sizeof(h.part[0].detail) - 1);
	assert_int_equal(strlen(h.part[0].name), sizeof(h.part[0].name) - 1);
	struct bus_part p;
	assert_int_equal(health_parts(&h, &p, 1), 1);
	assert_int_equal(strlen(p.detail), sizeof(p.detail) - 1);
	/* and the same long name again is the same part */
	assert_int_equal(health_report(&h, "a-name-longer-than-fifteen", BUS_HEALTH_FAILED, "again"), 0);
	assert_int_equal(h.n, 1);
	assert_int_equal(h.part[0].health, BUS_HEALTH_FAILED);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_parts_keep_their_place),
		cmocka_unit_test(test_no_room_for_a_ninth),
		cmocka_unit_test(test_long_detail_is_cut),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

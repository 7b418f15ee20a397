/* test_frame.c - a stop's average of several frames (common/frame.c). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "tm_test.h"

#include "tofmosaic/common/frame.h"

/* Three frames of 4 pixels: a pixel valid in all, one valid in one of
 * three (not trusted), one saturated in one frame, one with no data. */
static void test_average_of_three(void **state)
{
	(void)state;
	struct tm_frame *in = tm_frame_new(4, 1, true), *out = tm_frame_new(4, 1, true);
	struct tm_frame_avg *a = tm_frame_avg_new(4, 1);
	assert_non_null(in);
	assert_non_null(out);
	assert_non_null(a);
	const uint16_t depth[3][4] = { { 1000, 0, 2000, 0 }, { 1001, 0, 2002, 0 }, { 1003, 1500, 2004, 0 } };
	const uint16_t amp[3][4] = { { 300, 100, 400, 0 }, { 303, 100, 400 | TM_AMP_SATURATED, 0 }, { 306, 100, 400, 0 } };
	const uint16_t conf[3][4] = { { 900, 10, 50, 0 }, { 800, 20, 60, 0 }, { 950, 5, 70, 0 } };
	for (int k = 0; k < 3; k++) {
		for (int i = 0; i < 4; i++) {
			in->depth[i] = depth[k][i];
			in->amplitude[i] = amp[k][i];
			in->confidence[i] = conf[k][i];
		}
		in->utime = 1000 + k;
		tm_frame_avg_add(a, k, in, out);
	}
	tm_frame_avg_end(a, 3, out);
	assert_int_equal(out->depth[0], 1001);       /* (1000 + 1001 + 1003 + 1) / 3, rounded */
	assert_int_equal(out->amplitude[0], 303);
	assert_int_equal(out->confidence[0], 800);   /* the lowest */
	assert_int_equal(out->depth[1], 0);          /* valid in 1 of 3: not trusted */
	assert_int_equal(out->confidence[1], 5);
	assert_int_equal(out->depth[2], 0);          /* saturated in one frame */
	assert_true(out->amplitude[2] & TM_AMP_SATURATED);
	assert_int_equal(out->amplitude[2] & 0x7fff, 400);
	assert_int_equal(out->depth[3], 0);
	assert_int_equal(out->utime, 1000);          /* the first frame's time */

	/* a new stop starts from nothing */
	for (int i = 0; i < 4; i++) {
		in->depth[i] = 500;
		in->amplitude[i] = 50;
		in->confidence[i] = 1000;
	}
	in->utime = 2000;
	tm_frame_avg_add(a, 0, in, out);
	tm_frame_avg_end(a, 1, out);
	for (int i = 0; i < 4; i++) {
		assert_int_equal(out->depth[i], 500);
		assert_int_equal(out->amplitude[i], 50);
		assert_int_equal(out->confidence[i], 1000);
	}
	assert_int_equal(out->utime, 2000);
	tm_frame_avg_free(a);
	tm_frame_free(in);
	tm_frame_free(out);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_average_of_three),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

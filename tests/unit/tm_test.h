/* tm_test.h - what the unit tests share on top of cmocka 1.1.5 (Debian 12),
 * which has no floating-point asserts. Include after <cmocka.h>. */
#ifndef TOFMOSAIC_TM_TEST_H
#define TOFMOSAIC_TM_TEST_H

#include <errno.h>
#include <math.h>
#include <stdio.h>

#define assert_near(a, b, tol)                                                              \
	do {                                                                                \
		double a_ = (a), b_ = (b), t_ = (tol);                                      \
		if (!(fabs(a_ - b_) <= t_))                                                 \
			fail_msg("%s = %.9g, expected %s = %.9g within %.3g", #a, a_, #b, b_, t_); \
	} while (0)

#endif

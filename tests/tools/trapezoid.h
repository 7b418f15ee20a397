/* trapezoid.h - the trapezoidal move written out independently of the GPIO
 * stepper backend, so that its test and its bench check the backend's plan
 * against something other than itself. */
#ifndef TOFMOSAIC_TESTS_TRAPEZOID_H
#define TOFMOSAIC_TESTS_TRAPEZOID_H

#include <math.h>

/* When step s of an n-step move from rest to rest is due [s], cruising at v
 * [steps/s] with acceleration a [steps/s^2] (a triangle when n is too short
 * to reach v). */
static inline double trapezoid_time(double s, double n, double v, double a)
{
	double sa = v * v / (2 * a);
	if (2 * sa > n) {
		sa = n / 2;
		v = sqrt(a * n);
	}
	double ta = v / a, total = 2 * ta + (n - 2 * sa) / v;
	if (s <= sa)
		return sqrt(2 * s / a);
	if (s <= n - sa)
		return ta + (s - sa) / v;
	return total - sqrt(2 * (n - s) / a);
}

#endif

/* lens.c - the OpenCV distortion and its inverse. */
#include <errno.h>
#include <math.h>
#include <stddef.h>

#include "sim/lens.h"

/* Distorted coordinates of xy and, if jac is not NULL, the Jacobian
 * d(out)/d(xy), row-major. */
static void distort_jac(const double *k, const double xy[2], double out[2], double jac[4])
{
	double x = xy[0], y = xy[1];
	double k1 = k[0], k2 = k[1], p1 = k[2], p2 = k[3], k3 = k[4];
	double r2 = x * x + y * y;
	double rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
	out[0] = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
	out[1] = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
	if (!jac)
		return;
	double drad = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);   /* d rad / d r2 */
	jac[0] = rad + 2.0 * x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x;
	jac[1] = 2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y;
	jac[2] = jac[1];
	jac[3] = rad + 2.0 * y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x;
}

static double norm2(double x, double y)
{
	return sqrt(x * x + y * y);
}

void lens_distort(const struct tm_intrinsics *in, const double xy[2], double out[2])
{
	distort_jac(in->dist, xy, out, NULL);
}

void lens_project(const struct tm_intrinsics *in, const double p[3], double uv[2])
{
	double xy[2] = { p[0] / p[2], p[1] / p[2] }, d[2];
	distort_jac(in->dist, xy, d, NULL);
	uv[0] = in->fx * d[0] + in->cx;
	uv[1] = in->fy * d[1] + in->cy;
}

int lens_unproject(const struct tm_intrinsics *in, double u, double v, double ray[3])
{
	double target[2] = { (u - in->cx) / in->fx, (v - in->cy) / in->fy };
	double xy[2] = { target[0], target[1] };
	double f[2], jac[4];
	distort_jac(in->dist, xy, f, jac);
	double res = norm2(f[0] - target[0], f[1] - target[1]);
	int it;
	for (it = 0; it < 100 && res > 1e-13; it++) {
		double det = jac[0] * jac[3] - jac[1] * jac[2];
		if (!(det > 1e-9))
			return -EDOM;
		double ex = f[0] - target[0], ey = f[1] - target[1];
		double dx = (jac[3] * ex - jac[1] * ey) / det;
		double dy = (-jac[2] * ex + jac[0] * ey) / det;
		/* Damped: a full step may overshoot where the barrel is strong. */
		double step = 1.0;
		for (int half = 0; half < 30; half++, step *= 0.5) {
			double trial[2] = { xy[0] - step * dx, xy[1] - step * dy }, ft[2];
			distort_jac(in->dist, trial, ft, NULL);
			double rt = norm2(ft[0] - target[0], ft[1] - target[1]);
			if (rt < res || half == 29) {
				xy[0] = trial[0];
				xy[1] = trial[1];
				break;
			}
		}
		distort_jac(in->dist, xy, f, jac);
		res = norm2(f[0] - target[0], f[1] - target[1]);
	}
	if (res > 1e-12 || !(jac[0] * jac[3] - jac[1] * jac[2] > 0))
		return -EDOM;
	double n = sqrt(xy[0] * xy[0] + xy[1] * xy[1] + 1.0);
	ray[0] = xy[0] / n;
	ray[1] = xy[1] / n;
	ray[2] = 1.0 / n;
	return 0;
}

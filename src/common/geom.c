/* geom.c - rotations, quaternions and rigid poses for the C modules. */
#include <math.h>
#include <string.h>

#include "tofmosaic/common/geom.h"

void geom_mat_mul(const double a[9], const double b[9], double out[9])
{
	double r[9];
	for (int i = 0; i < 3; i++)
		for (int j = 0; j < 3; j++)
			r[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
	memcpy(out, r, sizeof(r));
}

void geom_mat_transpose(const double a[9], double out[9])
{
	double r[9] = { a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8] };
	memcpy(out, r, sizeof(r));
}

void geom_mat_vec(const double a[9], const double v[3], double out[3])
{
	double r[3];
	for (int i = 0; i < 3; i++)
		r[i] = a[3 * i] * v[0] + a[3 * i + 1] * v[1] + a[3 * i + 2] * v[2];
	memcpy(out, r, sizeof(r));
}

void geom_axis_angle(const double axis[3], double angle, double out[9])
{
	double n = sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]);
	double x = axis[0] / n, y = axis[1] / n, z = axis[2] / n;
	double c = cos(angle), s = sin(angle), C = 1.0 - c;
	double r[9] = {
		c + x * x * C,     x * y * C - z * s, x * z * C + y * s,
		y * x * C + z * s, c + y * y * C,     y * z * C - x * s,
		z * x * C - y * s, z * y * C + x * s, c + z * z * C,
	};
	memcpy(out, r, sizeof(r));
}

/* Shepperd's method: pick the largest diagonal term so the square root never
 * sees a tiny or negative number. */
void geom_mat_to_quat(const double m[9], double q[4])
{
	double tr = m[0] + m[4] + m[8];
	double x, y, z, w;
	if (tr > 0) {
		double s = sqrt(tr + 1.0) * 2;
		w = 0.25 * s;
		x = (m[7] - m[5]) / s;
		y = (m[2] - m[6]) / s;
		z = (m[3] - m[1]) / s;
	} else if (m[0] > m[4] && m[0] > m[8]) {
		double s = sqrt(1.0 + m[0] - m[4] - m[8]) * 2;
		w = (m[7] - m[5]) / s;
		x = 0.25 * s;
		y = (m[1] + m[3]) / s;
		z = (m[2] + m[6]) / s;
	} else if (m[4] > m[8]) {
		double s = sqrt(1.0 + m[4] - m[0] - m[8]) * 2;
		w = (m[2] - m[6]) / s;
		x = (m[1] + m[3]) / s;
		y = 0.25 * s;
		z = (m[5] + m[7]) / s;
	} else {
		double s = sqrt(1.0 + m[8] - m[0] - m[4]) * 2;
		w = (m[3] - m[1]) / s;
		x = (m[2] + m[6]) / s;
		y = (m[5] + m[7]) / s;
		z = 0.25 * s;
	}
	/* one sign for one rotation, so files compare equal */
	double sgn = w < 0 ? -1.0 : 1.0;
	double n = sqrt(x * x + y * y + z * z + w * w) * sgn;
	q[0] = x / n;
	q[1] = y / n;
	q[2] = z / n;
	q[3] = w / n;
}

void geom_quat_to_mat(const double q[4], double r[9])
{
	double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
	double x = q[0] / n, y = q[1] / n, z = q[2] / n, w = q[3] / n;
	double m[9] = {
		1 - 2 * (y * y + z * z), 2 * (x * y - z * w),     2 * (x * z + y * w),
		2 * (x * y + z * w),     1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
		2 * (x * z - y * w),     2 * (y * z + x * w),     1 - 2 * (x * x + y * y),
	};
	memcpy(r, m, sizeof(m));
}

void geom_pose_identity(struct tm_pose *out)
{
	*out = (struct tm_pose){ .t = { 0, 0, 0 }, .q = { 0, 0, 0, 1 } };
}

void geom_pose_compose(const struct tm_pose *a, const struct tm_pose *b, struct tm_pose *out)
{
	double ra[9], rb[9], r[9], t[3];
	geom_quat_to_mat(a->q, ra);
	geom_quat_to_mat(b->q, rb);
	geom_mat_mul(ra, rb, r);
	geom_mat_vec(ra, b->t, t);
	for (int i = 0; i < 3; i++)
		out->t[i] = t[i] + a->t[i];
	geom_mat_to_quat(r, out->q);
}

void geom_pose_inverse(const struct tm_pose *a, struct tm_pose *out)
{
	double r[9], rt[9], t[3];
	geom_quat_to_mat(a->q, r);
	geom_mat_transpose(r, rt);
	geom_mat_vec(rt, a->t, t);
	for (int i = 0; i < 3; i++)
		out->t[i] = -t[i];
	geom_mat_to_quat(rt, out->q);
}

void geom_pose_apply(const struct tm_pose *a, const double p[3], double out[3])
{
	double r[9], v[3];
	geom_quat_to_mat(a->q, r);
	geom_mat_vec(r, p, v);
	for (int i = 0; i < 3; i++)
		out[i] = v[i] + a->t[i];
}

double geom_rotation_angle_between(const struct tm_pose *a, const struct tm_pose *b)
{
	/* |<qa, qb>| = cos(angle / 2) */
	double d = fabs(a->q[0] * b->q[0] + a->q[1] * b->q[1] + a->q[2] * b->q[2] + a->q[3] * b->q[3]);
	if (d > 1.0)
		d = 1.0;
	return 2.0 * acos(d);
}

double geom_translation_between(const struct tm_pose *a, const struct tm_pose *b)
{
	double dx = a->t[0] - b->t[0], dy = a->t[1] - b->t[1], dz = a->t[2] - b->t[2];
	return sqrt(dx * dx + dy * dy + dz * dz);
}

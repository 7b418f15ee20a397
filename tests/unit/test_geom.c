/* test_geom.c - rotations, quaternions and pose algebra. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "tm_test.h"

#include "tofmosaic/common/geom.h"

static void test_axis_angle_and_quaternions(void **state)
{
	const double axes[][3] = { { 0, 1, 0 }, { 1, 0, 0 }, { 0.3, -0.8, 0.52 }, { -1, -1, -1 } };
	const double angles[] = { 0.0, 1e-7, 0.1, 1.0, 3.1, M_PI, -2.5 };
	for (size_t i = 0; i < 4; i++)
		for (size_t j = 0; j < 7; j++) {
			double r[9], r2[9], q[4];
			geom_axis_angle(axes[i], angles[j], r);
			geom_mat_to_quat(r, q);
			assert_true(q[3] >= 0);
			assert_near(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3], 1.0, 1e-12);
			geom_quat_to_mat(q, r2);
			for (int k = 0; k < 9; k++)
				assert_near(r2[k], r[k], 1e-12);
			struct tm_pose a, b;
			geom_pose_identity(&a);
			geom_pose_identity(&b);
			for (int k = 0; k < 4; k++)
				b.q[k] = q[k];
			assert_near(geom_rotation_angle_between(&a, &b), fabs(angles[j]) > M_PI ? 0 : fabs(angles[j]), 1e-7);
		}
}

static void test_pan_right_is_positive_about_y(void **state)
{
	/* The scan directory's contract: the angle grows as the camera pans right, a positive
	 * rotation about +y (down): the optical axis turns towards +x */
	double r[9], z[3] = { 0, 0, 1 }, out[3];
	geom_axis_angle((double[]){ 0, 1, 0 }, TM_DEG2RAD(10), r);
	geom_mat_vec(r, z, out);
	assert_true(out[0] > 0.17 && out[0] < 0.18);
	assert_near(out[2], cos(TM_DEG2RAD(10)), 1e-12);
}

static void test_compose_inverse(void **state)
{
	struct tm_pose a = { .t = { 0.1, -0.2, 0.3 } }, b = { .t = { -1, 2, 0.5 } }, ab, inv, id;
	double r[9];
	geom_axis_angle((double[]){ 0.2, 1, 0.1 }, 0.7, r);
	geom_mat_to_quat(r, a.q);
	geom_axis_angle((double[]){ 1, 0, 0.3 }, -0.4, r);
	geom_mat_to_quat(r, b.q);
	geom_pose_compose(&a, &b, &ab);
	double p[3] = { 0.5, 0.6, 2.0 }, p1[3], p2[3];
	geom_pose_apply(&b, p, p1);
	geom_pose_apply(&a, p1, p1);
	geom_pose_apply(&ab, p, p2);
	for (int k = 0; k < 3; k++)
		assert_near(p2[k], p1[k], 1e-12);
	geom_pose_inverse(&ab, &inv);
	geom_pose_compose(&inv, &ab, &id);
	for (int k = 0; k < 3; k++)
		assert_near(id.t[k], 0, 1e-12);
	assert_near(id.q[3], 1, 1e-12);
	assert_near(geom_translation_between(&a, &b), sqrt(1.21 + 4.84 + 0.04), 1e-12);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_axis_angle_and_quaternions),
		cmocka_unit_test(test_pan_right_is_positive_about_y),
		cmocka_unit_test(test_compose_inverse),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

/* geom.h - the little rigid-body algebra the C side needs (the vision
 * module uses Eigen). Matrices are row-major double[9]; poses as frame.h. */
#ifndef TOFMOSAIC_GEOM_H
#define TOFMOSAIC_GEOM_H

#include "tofmosaic/common/frame.h"

#define TM_DEG2RAD(d) ((d) * 0.017453292519943295)
#define TM_RAD2DEG(r) ((r) * 57.29577951308232)

void geom_mat_mul(const double a[9], const double b[9], double out[9]);
void geom_mat_transpose(const double a[9], double out[9]);
void geom_mat_vec(const double a[9], const double v[3], double out[3]);
/* Rotation by angle [rad] about a unit axis (right hand). */
void geom_axis_angle(const double axis[3], double angle, double out[9]);
void geom_mat_to_quat(const double r[9], double q[4]);
void geom_quat_to_mat(const double q[4], double r[9]);
/* out = a * b (apply b first). out may alias a or b. */
void geom_pose_compose(const struct tm_pose *a, const struct tm_pose *b, struct tm_pose *out);
void geom_pose_inverse(const struct tm_pose *a, struct tm_pose *out);
void geom_pose_apply(const struct tm_pose *a, const double p[3], double out[3]);
void geom_pose_identity(struct tm_pose *out);
/* Angle of the relative rotation between two poses [rad], and the distance
 * between their translations [m]. */
double geom_rotation_angle_between(const struct tm_pose *a, const struct tm_pose *b);
double geom_translation_between(const struct tm_pose *a, const struct tm_pose *b);

#endif

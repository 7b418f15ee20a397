/* lie.h - the few SO(3) / SE(3) pieces the global vision code shares
 * (posegraph.cpp, turntable.cpp): conversion from and to struct tm_pose,
 * the rotation exponential and logarithm, and the inverse right Jacobian.
 * Header-only, Eigen inside, nothing here throws on its own. */
#ifndef TOFMOSAIC_VISION_LIE_H
#define TOFMOSAIC_VISION_LIE_H

#include <cmath>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "tofmosaic/common/frame.h"

namespace tm_lie {

struct Pose {
	Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
	Eigen::Vector3d t = Eigen::Vector3d::Zero();
};

inline Eigen::Matrix3d hat(const Eigen::Vector3d &w)
{
	Eigen::Matrix3d m;
	m << 0, -w.z(), w.y(), w.z(), 0, -w.x(), -w.y(), w.x(), 0;
	return m;
}

inline Eigen::Matrix3d exp_so3(const Eigen::Vector3d &w)
{
	double th = w.norm();
	if (th < 1e-12)
		return Eigen::Matrix3d::Identity() + hat(w);
	return Eigen::AngleAxisd(th, w / th).toRotationMatrix();
}

/* The rotation vector of R, angle in [0, pi]. Through the quaternion, so
 * that small angles keep their precision. */
inline Eigen::Vector3d log_so3(const Eigen::Matrix3d &R)
{
	Eigen::Quaterniond q(R);
	q.normalize();
	if (q.w() < 0)
		q.coeffs() *= -1.0;
	Eigen::Vector3d v = q.vec();
	double n = v.norm();
	if (n < 1e-12)
		return 2.0 * v / q.w();
	return (2.0 * std::atan2(n, q.w()) / n) * v;
}

/* Jr^-1(w): d Log(R Exp(dw)) = Jr^-1(Log R) dw. */
inline Eigen::Matrix3d jr_inv(const Eigen::Vector3d &w)
{
	double th = w.norm();
	Eigen::Matrix3d W = hat(w);
	if (th < 1e-6)
		return Eigen::Matrix3d::Identity() + 0.5 * W + (1.0 / 12.0) * W * W;
	double c = 1.0 / (th * th) - (1.0 + std::cos(th)) / (2.0 * th * std::sin(th));
	return Eigen::Matrix3d::Identity() + 0.5 * W + c * W * W;
}

/* false when the quaternion or translation is not finite or the quaternion
 * has no length to normalise. */
inline bool from_c(const struct tm_pose &p, Pose *out)
{
	for (double v : p.t)
		if (!std::isfinite(v))
			return false;
	for (double v : p.q)
		if (!std::isfinite(v))
			return false;
	Eigen::Quaterniond q(p.q[3], p.q[0], p.q[1], p.q[2]);
	if (!(q.norm() > 1e-9))
		return false;
	q.normalize();
	out->R = q.toRotationMatrix();
	out->t = Eigen::Vector3d(p.t[0], p.t[1], p.t[2]);
	return true;
}

inline void to_c(const Pose &p, struct tm_pose *out)
{
	Eigen::Quaterniond q(p.R);
	q.normalize();
	/* one sign for one rotation, as geom_mat_to_quat does */
	if (q.w() < 0)
		q.coeffs() *= -1.0;
	out->q[0] = q.x();
	out->q[1] = q.y();
	out->q[2] = q.z();
	out->q[3] = q.w();
	for (int i = 0; i < 3; i++)
		out->t[i] = p.t[i];
}

inline Pose inverse(const Pose &a)
{
	Pose r;
	r.R = a.R.transpose();
	r.t = -(r.R * a.t);
	return r;
}

inline Pose compose(const Pose &a, const Pose &b)
{
	Pose r;
	r.R = a.R * b.R;
	r.t = a.R * b.t + a.t;
	return r;
}

/* The rigid motion that turns by angle [rad] about the line through point
 * with unit direction axis: x -> R (x - point) + point. */
inline Pose about_line(const Eigen::Vector3d &axis, const Eigen::Vector3d &point, double angle)
{
	Pose r;
	r.R = Eigen::AngleAxisd(angle, axis).toRotationMatrix();
	r.t = (Eigen::Matrix3d::Identity() - r.R) * point;
	return r;
}

} // namespace tm_lie

#endif

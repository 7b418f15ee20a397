/* turntable.cpp - the turntable prior and the fit of its calibration.
 *
 * The camera turns with the table, so the rotation axis is one fixed line in
 * camera coordinates: direction a (unit), through the point p nearest the
 * camera centre (p . a = 0, |p| = the lever arm). The camera at commanded
 * angle theta, seen from the reference camera, is the turn about that line
 *     T(theta) = ( Rot(a, s theta + c),  (I - Rot(a, s theta + c)) p )
 * with s the angle scale (gearing error) and c the true table angle of the
 * reference frame (the offset makes the fit indifferent to where the
 * reference frame's own stop landed). The prior for a move from -> to is
 * T's relative motion, Rot(a, s (to - from)) about the same line; c cancels.
 *
 * The fit: six unknowns (a: 2 on the sphere, p: 2 in the plane normal to a,
 * s, c), residuals Log(R_model^T R_i) and t_i - t_model scaled by what a
 * pairwise registration achieves (ARCHITECTURE.md, "The targets": 0.05 deg, 2 mm), Levenberg-
 * Marquardt from a closed-form start: a from the scatter of the poses'
 * rotation vectors, s and c from a line through the unwrapped angles, p
 * from the stacked linear equations (I - R_i) p = t_i, a . p = 0. */
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <Eigen/SVD>

#include "tofmosaic/vision/vision.h"
#include "vision/lie.h"

namespace {

using tm_lie::Pose;

const double kDeg = M_PI / 180.0;
const double kSigmaRot = 0.05 * kDeg; /* [rad] */
const double kSigmaTrans = 0.002;      /* [m] */
/* The fit needs at least 3 poses spanning 20 degrees (the README's calibration section). */
const int kMinPoses = 3;
const double kMinSpanDeg = 20.0;
/* A table whose true angles are not within a factor of 2 of the commanded
 * ones is not a gearing error: the input is wrong (units, another scan). */
const double kMinScale = 0.5, kMaxScale = 2.0;

struct Model {
	Eigen::Vector3d a, p;
	double s, c;
};

/* Two unit vectors completing a to an orthonormal basis. */
void basis(const Eigen::Vector3d &a, Eigen::Vector3d *b1, Eigen::Vector3d *b2)
{
	Eigen::Vector3d helper = std::fabs(a.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
	*b1 = a.cross(helper).normalized();
	*b2 = a.cross(*b1).normalized();
}

/* The model moved by d = (a1, a2, p1, p2, ds, dc). */
Model moved(const Model &m, const Eigen::Matrix<double, 6, 1> &d)
{
	Eigen::Vector3d b1, b2;
	basis(m.a, &b1, &b2);
	Model r;
	r.a = (m.a + d[0] * b1 + d[1] * b2).normalized();
	Eigen::Vector3d p = m.p + d[2] * b1 + d[3] * b2;
	r.p = p - p.dot(r.a) * r.a;
	r.s = m.s + d[4];
	r.c = m.c + d[5];
	return r;
}

Pose model_pose(const Model &m, double theta)
{
	return tm_lie::about_line(m.a, m.p, m.s * theta + m.c);
}

/* 6 residuals per pose, scaled to be comparable. */
Eigen::VectorXd residuals(const Model &m, const std::vector<Pose> &T, const std::vector<double> &theta)
{
	Eigen::VectorXd r(6 * T.size());
	for (size_t i = 0; i < T.size(); i++) {
		Pose M = model_pose(m, theta[i]);
		r.segment<3>(6 * i) = tm_lie::log_so3(M.R.transpose() * T[i].R) / kSigmaRot;
		r.segment<3>(6 * i + 3) = (T[i].t - M.t) / kSigmaTrans;
	}
	return r;
}

double wrap_pi(double x)
{
	x = std::fmod(x + M_PI, 2 * M_PI);
	if (x < 0)
		x += 2 * M_PI;
	return x - M_PI;
}

/* The closed-form start. -EINVAL if the poses do not turn. */
int initial(const std::vector<Pose> &T, const std::vector<double> &theta, Model *m)
{
	size_t n = T.size();
	std::vector<Eigen::Vector3d> w(n);
	size_t ref = 0;
	double ref_angle = INFINITY;
	Eigen::Matrix3d S = Eigen::Matrix3d::Zero();
	for (size_t i = 0; i < n; i++) {
		w[i] = tm_lie::log_so3(T[i].R);
		S += w[i] * w[i].transpose();
		if (w[i].norm() < ref_angle) {
			ref_angle = w[i].norm();
			ref = i;
		}
	}
	Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(S);
	if (es.info() != Eigen::Success)
		return -EINVAL;
	/* the largest rotation must be a few degrees at least */
	if (!(es.eigenvalues()[2] > std::pow(2.0 * kDeg, 2)))
		return -EINVAL;
	Eigen::Vector3d a = es.eigenvectors().col(2).normalized();
	double sgn = 0;
	for (size_t i = 0; i < n; i++) {
		double d = wrap_pi(theta[i] - theta[ref]);
		if (std::fabs(d) < 170 * kDeg)
			sgn += w[i].dot(a) * d;
	}
	if (sgn < 0)
		a = -a;

	/* s, c: a line through the angles, each unwrapped next to the commanded one */
	double sx = 0, sy = 0, sxx = 0, sxy = 0;
	for (size_t i = 0; i < n; i++) {
		double x = theta[i] - theta[ref];
		double phi = w[i].dot(a);
		phi += 2 * M_PI * std::round((x - phi) / (2 * M_PI));
		sx += x;
		sy += phi;
		sxx += x * x;
		sxy += x * phi;
	}
	double det = (double)n * sxx - sx * sx;
	if (!(det > 0))
		return -EINVAL;
	m->s = ((double)n * sxy - sx * sy) / det;
	m->c = (sy - m->s * sx) / (double)n - m->s * theta[ref];
	if (!std::isfinite(m->s) || !std::isfinite(m->c))
		return -EINVAL;
	m->a = a;

	/* p: (I - R_i) p = t_i for every pose, and a . p = 0 */
	Eigen::MatrixXd A(3 * n + 1, 3);
	Eigen::VectorXd b(3 * n + 1);
	for (size_t i = 0; i < n; i++) {
		A.block<3, 3>(3 * i, 0) = Eigen::Matrix3d::Identity() - T[i].R;
		b.segment<3>(3 * i) = T[i].t;
	}
	A.row(3 * n) = a.transpose();
	b[3 * n] = 0;
	Eigen::Vector3d p = A.colPivHouseholderQr().solve(b);
	if (!p.allFinite())
		return -EINVAL;
	m->p = p - p.dot(a) * a;
	return 0;
}

int fit(const struct tm_pose *poses, const double *angles_deg, int n, struct vis_turntable *out)
{
	std::memset(out, 0, sizeof(*out));
	out->valid = false;
	if (!poses || !angles_deg || n < kMinPoses)
		return -EINVAL;
	std::vector<Pose> T(n);
	std::vector<double> theta(n);
	double lo = INFINITY, hi = -INFINITY;
	for (int i = 0; i < n; i++) {
		if (!tm_lie::from_c(poses[i], &T[i]) || !std::isfinite(angles_deg[i]))
			return -EINVAL;
		theta[i] = angles_deg[i] * kDeg;
		lo = std::min(lo, angles_deg[i]);
		hi = std::max(hi, angles_deg[i]);
	}
	if (hi - lo < kMinSpanDeg)
		return -EINVAL;

	Model m;
	int r = initial(T, theta, &m);
	if (r < 0)
		return r;

	Eigen::VectorXd res = residuals(m, T, theta);
	double cost = res.squaredNorm(), lambda = 1e-4;
	Eigen::Matrix<double, 6, 6> JtJ;
	for (int it = 0; it < 200; it++) {
		/* central differences: six unknowns, a few dozen poses */
		Eigen::MatrixXd J(res.size(), 6);
		for (int k = 0; k < 6; k++) {
			Eigen::Matrix<double, 6, 1> d = Eigen::Matrix<double, 6, 1>::Zero();
			const double h = 1e-7;
			d[k] = h;
			Eigen::VectorXd rp = residuals(moved(m, d), T, theta);
			d[k] = -h;
			Eigen::VectorXd rm = residuals(moved(m, d), T, theta);
			J.col(k) = (rp - rm) / (2 * h);
		}
		JtJ = J.transpose() * J;
		Eigen::Matrix<double, 6, 1> g = J.transpose() * res;
		bool accepted = false, done = false;
		for (int tries = 0; tries < 20 && !accepted; tries++) {
			Eigen::Matrix<double, 6, 6> A = JtJ;
			A.diagonal() += lambda * JtJ.diagonal().cwiseMax(1e-12);
			Eigen::Matrix<double, 6, 1> dx = A.llt().solve(-g);
			if (!dx.allFinite())
				return -EINVAL;
			Model m2 = moved(m, dx);
			Eigen::VectorXd res2 = residuals(m2, T, theta);
			double cost2 = res2.squaredNorm();
			if (cost2 <= cost) {
				accepted = true;
				done = dx.cwiseAbs().maxCoeff() < 1e-13 || cost - cost2 <= 1e-15 * cost;
				m = m2;
				res = res2;
				cost = cost2;
				lambda = std::max(lambda * 0.1, 1e-12);
			} else {
				lambda *= 10;
			}
		}
		if (!accepted || done)
			break;
	}

	/* refuse what the data do not determine */
	/* (an SVD: GCC 12 warns falsely inside Eigen's tridiagonalisation) */
	Eigen::JacobiSVD<Eigen::Matrix<double, 6, 6>> svd(JtJ);
	const Eigen::Matrix<double, 6, 1> &sv = svd.singularValues();
	if (!sv.allFinite() || !(sv[5] > 1e-12 * sv[0]))
		return -EINVAL;
	if (!(m.s > kMinScale && m.s < kMaxScale) || !m.a.allFinite() || !m.p.allFinite())
		return -EINVAL;

	double sr = 0, st = 0, sa = 0, sx = 0;
	for (int i = 0; i < n; i++) {
		Pose M = model_pose(m, theta[i]);
		const Eigen::Vector3d w = tm_lie::log_so3(M.R.transpose() * T[i].R);
		sr += w.squaredNorm();
		sa += std::pow(w.dot(m.a), 2);
		sx += (w - w.dot(m.a) * m.a).squaredNorm();
		st += (T[i].t - M.t).squaredNorm();
	}
	/* what the fit knows: its covariance scaled by how well the model
	 * explains the poses (the residuals' own variance, not the nominal
	 * one the residuals were scaled by) */
	const int dof = std::max(1, 6 * n - 6);
	const double s2 = std::max(1.0, res.squaredNorm() / dof);
	Eigen::Matrix<double, 6, 6> cov = JtJ.inverse() * s2;
	/* The poses of one scan share their errors (one registration made
	 * them all), which the formal covariance treats as independent: a
	 * single scan knows its axis no better than VIS_CALIB_SD_* whatever
	 * the fit says; more scans (the box's own calibration) do better. */
	out->sd_axis_deg = std::hypot(std::sqrt(std::max(0.0, std::max(cov(0, 0), cov(1, 1)))) / kDeg,
				      VIS_CALIB_SD_AXIS_DEG);
	out->sd_point_m = std::hypot(std::sqrt(std::max(0.0, std::max(cov(2, 2), cov(3, 3)))), VIS_CALIB_SD_POINT_M);
	out->sd_angle_deg = std::sqrt(sa / n) / kDeg;
	out->sd_wobble_deg = std::sqrt(sx / (2.0 * n)) / kDeg;
	out->sd_wobble_m = std::sqrt(st / (3.0 * n));
	out->scans = 1;
	for (int k = 0; k < 3; k++) {
		out->axis[k] = m.a[k];
		out->point[k] = m.p[k];
	}
	out->angle_scale = m.s;
	out->rms_deg = std::sqrt(sr / n) / kDeg;
	out->rms_m = std::sqrt(st / n);
	out->poses = n;
	out->valid = true;
	return 0;
}

void prior(const struct vis_turntable *calib, double from_deg, double to_deg, struct tm_pose *out)
{
	Pose P;
	double d = (to_deg - from_deg) * kDeg;
	Eigen::Vector3d a(0, 0, 0), p(0, 0, 0);
	bool calibrated = calib && calib->valid;
	if (calibrated) {
		a = Eigen::Vector3d(calib->axis[0], calib->axis[1], calib->axis[2]);
		p = Eigen::Vector3d(calib->point[0], calib->point[1], calib->point[2]);
		calibrated = a.allFinite() && p.allFinite() && a.norm() > 1e-9 && std::isfinite(calib->angle_scale);
	}
	if (calibrated)
		P = tm_lie::about_line(a.normalized(), p, calib->angle_scale * d);
	else
		P = tm_lie::about_line(Eigen::Vector3d::UnitY(), Eigen::Vector3d::Zero(), d);
	tm_lie::to_c(P, out);
}

/* The covariance of the prior for a turn by d [rad] (see vision.h). */
void prior_cov(const struct vis_turntable *calib, double d, double cov[36])
{
	Eigen::Vector3d a = Eigen::Vector3d::UnitY(), p = Eigen::Vector3d::Zero();
	bool calibrated = false;
	if (calib && calib->valid) {
		const Eigen::Vector3d ca(calib->axis[0], calib->axis[1], calib->axis[2]);
		const Eigen::Vector3d cp(calib->point[0], calib->point[1], calib->point[2]);
		calibrated = ca.allFinite() && cp.allFinite() && ca.norm() > 1e-9;
		if (calibrated) {
			a = ca.normalized();
			p = cp;
		}
	}
	auto pick = [&](double v, double fallback) { return calibrated && v > 0 && std::isfinite(v) ? v : fallback; };
	/* what is not known of the axis: across it, the rotation and the
	 * translation of a turn by d are off by about |d| times the tilt and
	 * the lever arm (t = (I - R) p ~ d p x a) */
	const double tilt = pick(calib ? calib->sd_axis_deg : 0, calibrated ? VIS_CALIB_SD_AXIS_DEG : VIS_RIG_TILT_DEG) * kDeg;
	const double lever = pick(calib ? calib->sd_point_m : 0, calibrated ? VIS_CALIB_SD_POINT_M : VIS_RIG_LEVER_M);
	/* a stop's angle: two stops make a pair */
	/* a stop's angle as the calibration measured it; its wobble never
	 * less than any table does */
	const double ang = std::sqrt(2.0) * pick(calib ? calib->sd_angle_deg : 0, VIS_RIG_ANGLE_DEG) * kDeg;
	const double wr = std::sqrt(2.0) * std::max(pick(calib ? calib->sd_wobble_deg : 0, 0), VIS_RIG_WOBBLE_DEG) * kDeg;
	const double wt = std::sqrt(2.0) * std::max(pick(calib ? calib->sd_wobble_m : 0, 0), VIS_RIG_WOBBLE_M);
	const double ad = std::fabs(d);
	Eigen::Matrix<double, 6, 6> C = Eigen::Matrix<double, 6, 6>::Zero();
	/* the angle moves the pose along the turn itself: (a, p x a) */
	Eigen::Matrix<double, 6, 1> J;
	J.head<3>() = a;
	J.tail<3>() = p.cross(a);
	C += ang * ang * J * J.transpose();
	const Eigen::Matrix3d across = Eigen::Matrix3d::Identity() - a * a.transpose();
	C.topLeftCorner<3, 3>() += (ad * tilt) * (ad * tilt) * across + wr * wr * Eigen::Matrix3d::Identity();
	C.bottomRightCorner<3, 3>() += (ad * lever) * (ad * lever) * across + wt * wt * Eigen::Matrix3d::Identity();
	/* the uncalibrated axis may also tilt the turn's translation out of
	 * the plane across y: a lever of up to VIS_RIG_LEVER_M on an axis
	 * VIS_RIG_TILT_DEG off */
	if (!calibrated)
		C.bottomRightCorner<3, 3>() += std::pow(ad * lever * tilt, 2) * a * a.transpose();
	for (int i = 0; i < 6; i++)
		for (int j = 0; j < 6; j++)
			cov[6 * i + j] = C(i, j);
}

} // namespace

void vis_turntable_prior_cov(const struct vis_turntable *calib, double from_deg, double to_deg, double cov[36])
{
	if (!cov)
		return;
	try {
		prior_cov(calib, (to_deg - from_deg) * kDeg, cov);
	} catch (...) {
		for (int i = 0; i < 36; i++)
			cov[i] = i % 7 == 0 ? 1.0 : 0.0;
	}
}

void vis_turntable_prior(const struct vis_turntable *calib, double from_deg, double to_deg, struct tm_pose *out)
{
	if (!out)
		return;
	try {
		prior(calib, from_deg, to_deg, out);
	} catch (...) {
		/* nothing in there allocates; keep the promise of a filled pose anyway */
		*out = tm_pose{ { 0, 0, 0 }, { 0, 0, 0, 1 } };
	}
}

int vis_fit_turntable(const struct tm_pose *poses, const double *angles_deg, int n, struct vis_turntable *out)
{
	if (!out)
		return -EINVAL;
	try {
		return fit(poses, angles_deg, n, out);
	} catch (...) {
		std::memset(out, 0, sizeof(*out));
		return -EIO;
	}
}

extern "C" enum vis_rig_verdict vis_rig_merge(const struct vis_turntable *stored, const struct vis_turntable *scan,
					      struct vis_turntable *out, double *sigmas)
{
	if (sigmas)
		*sigmas = 0;
	if (!out)
		return VIS_RIG_STARTED;
	if (!scan || !scan->valid) {
		if (stored && stored->valid)
			*out = *stored;
		else
			std::memset(out, 0, sizeof(*out));
		return VIS_RIG_STARTED;
	}
	vis_turntable f = *scan;
	f.sd_axis_deg = std::hypot(f.sd_axis_deg, VIS_CALIB_SD_AXIS_DEG);
	f.sd_point_m = std::hypot(f.sd_point_m, VIS_CALIB_SD_POINT_M);
	f.scans = std::max(1, f.scans);
	const Eigen::Vector3d a2(f.axis[0], f.axis[1], f.axis[2]), p2(f.point[0], f.point[1], f.point[2]);
	if (!stored || !stored->valid || !a2.allFinite() || !p2.allFinite()) {
		*out = f;
		return VIS_RIG_STARTED;
	}
	const vis_turntable &s0 = *stored;
	const double sa1 = s0.sd_axis_deg > 0 ? s0.sd_axis_deg : VIS_CALIB_SD_AXIS_DEG;
	const double sp1 = s0.sd_point_m > 0 ? s0.sd_point_m : VIS_CALIB_SD_POINT_M;
	const Eigen::Vector3d a1 = Eigen::Vector3d(s0.axis[0], s0.axis[1], s0.axis[2]).normalized();
	const Eigen::Vector3d p1(s0.point[0], s0.point[1], s0.point[2]);
	const double da = std::atan2(a1.cross(a2.normalized()).norm(), a1.dot(a2.normalized())) / kDeg;
	const double dp = (p1 - p2).norm();
	const double sig = std::max(da / std::hypot(sa1, f.sd_axis_deg), dp / std::hypot(sp1, f.sd_point_m));
	if (sigmas)
		*sigmas = sig;
	if (sig > VIS_RIG_CHANGED_SIGMAS) {
		*out = f;
		return VIS_RIG_CHANGED;
	}
	/* information-weighted: w = 1 / sd^2 */
	const double wa1 = 1 / (sa1 * sa1), wa2 = 1 / (f.sd_axis_deg * f.sd_axis_deg);
	const double wp1 = 1 / (sp1 * sp1), wp2 = 1 / (f.sd_point_m * f.sd_point_m);
	Eigen::Vector3d a = (wa1 * a1 + wa2 * a2.normalized()).normalized();
	Eigen::Vector3d p = (wp1 * p1 + wp2 * p2) / (wp1 + wp2);
	p -= p.dot(a) * a;
	vis_turntable m = f;
	for (int k = 0; k < 3; k++) {
		m.axis[k] = a[k];
		m.point[k] = p[k];
	}
	m.sd_axis_deg = 1 / std::sqrt(wa1 + wa2);
	m.sd_point_m = 1 / std::sqrt(wp1 + wp2);
	const int n1 = std::max(1, s0.scans), n2 = f.scans;
	auto pooled = [&](double x1, double x2) {
		return std::sqrt((n1 * x1 * x1 + n2 * x2 * x2) / (n1 + n2));
	};
	m.sd_angle_deg = pooled(s0.sd_angle_deg, f.sd_angle_deg);
	m.sd_wobble_deg = pooled(s0.sd_wobble_deg, f.sd_wobble_deg);
	m.sd_wobble_m = pooled(s0.sd_wobble_m, f.sd_wobble_m);
	m.angle_scale = (n1 * s0.angle_scale + n2 * f.angle_scale) / (n1 + n2);
	m.rms_deg = pooled(s0.rms_deg, f.rms_deg);
	m.rms_m = pooled(s0.rms_m, f.rms_m);
	m.poses = s0.poses + f.poses;
	m.scans = n1 + n2;
	m.valid = true;
	*out = m;
	return VIS_RIG_REFINED;
}

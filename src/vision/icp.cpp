/* icp.cpp - dense refinement: point-to-plane ICP on the organised grids.
 *
 * Association is projective (as KinectFusion's): a point of cur, moved by
 * the current estimate, is projected through prev's lens and meets the
 * point of prev at that pixel; no k-d tree, O(1) per point. A pair counts
 * if both points are valid, their normals agree, and they are closer than a
 * distance gate that shrinks over the iterations (the estimate gets better,
 * so far pairs become outliers). Residuals are n . (T p - q) along prev's
 * normal, in units of the pair's own depth noise, under Geman-McClure's
 * kernel; each Gauss-Newton step is a 6 x 6 solve about the current
 * estimate (left perturbation: d r / d(w, t) = (q x n, n)).
 *
 * Degenerate geometry (a plain wall fixes only its normal translation and
 * two rotations) shows as weak directions of the Hessian, measured with the
 * rotations scaled by the scene's median range so that both kinds of
 * direction are in metres. Directions weaker than degenerate_ratio of the
 * strongest are not moved: there the estimate stays where it started (the
 * tiepoints' solution or the prior), and the result reports how many were
 * held. */
#include <algorithm>
#include <cmath>

/* GCC 12 reports a false -Wmaybe-uninitialized inside Eigen's 6 x 6
 * tridiagonalisation (Eigen 3.4); the warning is Eigen's, not ours. */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <Eigen/Eigenvalues>
#pragma GCC diagnostic pop

#include "vision/vision_internal.hpp"

namespace tmv {

namespace {

using Mat6 = Eigen::Matrix<double, 6, 6>;
using Vec6 = Eigen::Matrix<double, 6, 1>;

/* What one pass over the source points gathers */
struct Pass {
	Mat6 H = Mat6::Zero();
	Vec6 b = Vec6::Zero();
	int pairs = 0, inl = 0;
	double ss_inl = 0;         /* sum of squared point-to-plane residuals of the inliers [m^2] */
	double cost = 0;           /* truncated quadratic cost, every source point counted */
	int sources = 0;
	double range_sum = 0;
};

/* The projection of camera point q into lens l, to the nearest pixel */
inline bool project_px(const Lens &l, double r2max, const Eigen::Vector3d &q, int *iu, int *iv)
{
	if (!(q.z() > 0.05))
		return false;
	double iz = 1.0 / q.z(), x = q.x() * iz, y = q.y() * iz;
	double r2 = x * x + y * y;
	if (r2 > r2max)
		return false;
	const double *k = l.k;
	double rad = 1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[4]));
	double xd = x * rad + 2.0 * k[2] * x * y + k[3] * (r2 + 2.0 * x * x);
	double yd = y * rad + k[2] * (r2 + 2.0 * y * y) + 2.0 * k[3] * x * y;
	double u = l.fx * xd + l.cx, v = l.fy * yd + l.cy;
	int a = (int)std::lround(u), b = (int)std::lround(v);
	if (a < 0 || b < 0 || a >= l.width || b >= l.height)
		return false;
	*iu = a;
	*iv = b;
	return true;
}

Pass one_pass(const vis_view &prev, const vis_view &cur, const Iso3 &T, double gate_m, const IcpParams &ip,
	      int stride, bool build)
{
	Pass ps;
	const Grid &gp = prev.grid, &gc = cur.grid;
	const double r2max = lens_max_r2(prev.lens);
	const Mat3 R = T.linear();
	const Vec3 t = T.translation();
	const double k = ip.kernel_k, k2 = k * k;
	for (int v = 0; v < gc.h; v += stride)
		for (int u = 0; u < gc.w; u += stride) {
			size_t i = gc.idx(u, v);
			if (!(gc.flags[i] & PX_NORMAL))
				continue;
			ps.sources++;
			Vec3 q = R * gc.p[i].cast<double>() + t;
			int pu, pv;
			if (!project_px(prev.lens, r2max, q, &pu, &pv)) {
				ps.cost += k2;
				continue;
			}
			size_t j = gp.idx(pu, pv);
			if (!(gp.flags[j] & PX_NORMAL)) {
				ps.cost += k2;
				continue;
			}
			Vec3 P = gp.p[j].cast<double>(), n = gp.n[j].cast<double>();
			Vec3 d = q - P;
			double s2 = (double)gp.sigma[j] * gp.sigma[j] + (double)gc.sigma[i] * gc.sigma[i];
			/* the gate on the distance, widened by the pair's own noise */
			double g = gate_m + 3.0 * std::sqrt(s2);
			if (d.squaredNorm() > g * g || n.dot(R * gc.n[i].cast<double>()) < ip.normal_cos) {
				ps.cost += k2;
				continue;
			}
			double r = n.dot(d);
			double e2 = r * r / s2;
			ps.pairs++;
			ps.range_sum += q.norm();
			if (e2 < k2) {
				ps.inl++;
				ps.ss_inl += r * r;
				ps.cost += e2;
			} else {
				ps.cost += k2;
			}
			if (!build)
				continue;
			double gm = 1.0 + e2 / k2;
			double w = 1.0 / (gm * gm * s2);
			Vec6 J;
			J.head<3>() = q.cross(n);
			J.tail<3>() = n;
			ps.H.selfadjointView<Eigen::Upper>().rankUpdate(J, w);
			ps.b += w * r * J;
		}
	ps.H = ps.H.selfadjointView<Eigen::Upper>();
	return ps;
}

Iso3 se3_exp(const Vec6 &x)
{
	Iso3 T = Iso3::Identity();
	Vec3 w = x.head<3>();
	double a = w.norm();
	if (a > 1e-12)
		T.linear() = Eigen::AngleAxisd(a, w / a).toRotationMatrix();
	T.translation() = x.tail<3>();
	return T;
}

} /* namespace */

double icp_cost(const vis_view &prev, const vis_view &cur, const Iso3 &T, const IcpParams &ip, int stride)
{
	Pass ps = one_pass(prev, cur, T, ip.dist_min_m, ip, stride, false);
	return ps.sources ? ps.cost / ps.sources : INFINITY;
}

IcpResult icp_point_to_plane(const vis_view &prev, const vis_view &cur, const Iso3 &T_start, const IcpParams &ip)
{
	IcpResult res;
	Iso3 T = T_start;
	double gate = ip.dist0_m;
	Pass ps;
	for (int it = 0; it < ip.iterations; it++) {
		ps = one_pass(prev, cur, T, gate, ip, ip.stride, true);
		res.iterations = it + 1;
		if (ps.pairs < 30)
			return res;
		double L = std::max(0.5, ps.range_sum / ps.pairs);
		/* variables (L w, t): both in metres */
		Vec6 sc;
		sc << 1.0 / L, 1.0 / L, 1.0 / L, 1, 1, 1;
		Mat6 Hs = sc.asDiagonal() * ps.H * sc.asDiagonal();
		Vec6 bs = sc.asDiagonal() * ps.b;
		Eigen::SelfAdjointEigenSolver<Mat6> es(Hs);
		const Vec6 &lam = es.eigenvalues();
		double lmax = lam(5);
		if (!(lmax > 0))
			return res;
		Vec6 xs = Vec6::Zero();
		int frozen = 0;
		for (int e = 0; e < 6; e++) {
			if (lam(e) < ip.degenerate_ratio * lmax) {
				frozen++;
				continue;
			}
			Vec6 ve = es.eigenvectors().col(e);
			xs -= ve * (ve.dot(bs) / lam(e));
		}
		res.frozen = frozen;
		res.min_eig_ratio = lam(0) / lmax;
		Vec6 x = sc.asDiagonal() * xs;
		T = se3_exp(x) * T;
		gate = std::max(ip.dist_min_m, gate * 0.6);
		if (x.head<3>().norm() < ip.min_step_rad && x.tail<3>().norm() < ip.min_step_m && gate <= ip.dist_min_m)
			break;
	}
	/* the figures of the result itself */
	ps = one_pass(prev, cur, T, gate, ip, ip.stride, false);
	res.points = ps.inl;
	res.rms = ps.inl ? std::sqrt(ps.ss_inl / ps.inl) : 0.0;
	res.T = T;
	res.ok = ps.inl >= 30;
	return res;
}

} /* namespace tmv */

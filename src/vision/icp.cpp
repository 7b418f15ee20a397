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
 * two rotations) shows as weak directions of the Hessian, which, with every
 * residual in units of its own noise, is the information matrix: with the
 * rotations scaled by the scene's mean range both kinds of direction are in
 * metres, and 1 / sqrt(eigenvalue) is how well the data fix it. The start
 * is kept as a weak prior (hold_m in every direction): where the data say
 * less than that, the estimate stays where it started (the tiepoints'
 * solution or the prior), and the result reports how many directions were
 * so held.
 *
 * Tiepoints. The depth of a single pixel is noisy (2 cm at 3 m is common)
 * but where a keypoint sits in the image is not (about 0.4 px): the inlier
 * tiepoints of the feature step stay in the refinement as reprojection
 * terms, cur's 3D point projected into prev against prev's keypoint. They
 * hold the directions the surfaces leave free (the in-plane motion on a
 * wall), and the surfaces hold the depth that the tiepoints only know
 * badly; the rotation-translation trade-off of a far, bunched set of
 * tiepoints goes with it. */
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
	int pairs = 0, inl = 0, ties = 0;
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
	/* rounding by truncation of u + 0.5 (llround's library call was a
	 * sixth of the registration's time); anything left of -0.5 is out */
	if (!(u >= -0.5 && v >= -0.5))
		return false;
	int a = (int)(u + 0.5), b = (int)(v + 0.5);
	if (a >= l.width || b >= l.height)
		return false;
	*iu = a;
	*iv = b;
	return true;
}

/* per: if not NULL, each source point's robust cost (NAN: no pair), in
 * order, then each tiepoint's. noise2: the noise model's variances times
 * this for the gate and the kernel (the weights stay the model's); e2m: if
 * not NULL, every fourth pair's squared residual in the model's own units */
Pass one_pass(const vis_view &prev, const vis_view &cur, const Iso3 &T, double gate_m, const IcpParams &ip,
	      int stride, bool build, std::vector<float> *per = nullptr, double noise2 = 1.0,
	      std::vector<float> *e2m = nullptr)
{
	Pass ps;
	const Grid &gp = prev.grid, &gc = cur.grid;
	const double r2max = lens_max_r2(prev.lens);
	const Mat3 R = T.linear();
	const Vec3 t = T.translation();
	const double k = ip.kernel_k, k2 = k * k, ik2 = 1.0 / k2;
	/* the sums in locals, not in ps: the stores through per (and ps's own
	 * fields) would otherwise force them out to memory at every point */
	double H[21] = { 0 }, b[6] = { 0 };
	double cost = 0, range_sum = 0, ss_inl = 0;
	int sources = 0, pairs = 0, inl = 0;
	for (int v = 0; v < gc.h; v += stride)
		for (int u = 0; u < gc.w; u += stride) {
			size_t i = gc.idx(u, v);
			if (!(gc.flags[i] & PX_NORMAL))
				continue;
			sources++;
			if (per)
				per->push_back(NAN);
			Vec3 q = R * gc.p[i].cast<double>() + t;
			int pu, pv;
			if (!project_px(prev.lens, r2max, q, &pu, &pv)) {
				cost += k2;
				continue;
			}
			size_t j = gp.idx(pu, pv);
			if (!(gp.flags[j] & PX_NORMAL)) {
				cost += k2;
				continue;
			}
			/* prev's plane through its smoothed point: the raw point's noise
			 * would be drawn afresh whenever the estimate moves it to
			 * another pixel, and the iterations would wander by it */
			Vec3 P = gp.ps[j].cast<double>(), n = gp.n[j].cast<double>();
			const double sp = gp.sigma_s[j];
			Vec3 d = q - P;
			const double s2m = sp * sp + (double)gc.sigma[i] * gc.sigma[i];
			double s2 = s2m * noise2;
			/* the gate on the distance, widened by the pair's own noise */
			double g = gate_m + 3.0 * std::sqrt(s2);
			if (d.squaredNorm() > g * g || n.dot(R * gc.n[i].cast<double>()) < ip.normal_cos) {
				cost += k2;
				continue;
			}
			double r = n.dot(d);
			if (e2m)
				e2m->push_back((float)(r * r / s2m));
			double is2 = 1.0 / s2;
			double e2 = r * r * is2;
			pairs++;
			range_sum += q.norm();
			double gm = 1.0 + e2 * ik2;
			double rho = e2 / gm;   /* k2 e2 / (k2 + e2) */
			cost += rho;
			if (per)
				per->back() = (float)rho;
			if (e2 < k2) {
				inl++;
				ss_inl += r * r;
			}
			if (!build)
				continue;
			double w = noise2 * is2 / (gm * gm);
			const Vec3 c = q.cross(n);
			const double J[6] = { c.x(), c.y(), c.z(), n.x(), n.y(), n.z() };
			/* the upper triangle by hand: Eigen's rankUpdate of one
			 * vector is a general kernel, several times slower here */
			int e = 0;
			for (int a = 0; a < 6; a++) {
				const double wa = w * J[a];
				for (int b2 = a; b2 < 6; b2++)
					H[e++] += wa * J[b2];
				b[a] += wa * r;
			}
		}
	{
		int e = 0;
		for (int a = 0; a < 6; a++) {
			for (int b2 = a; b2 < 6; b2++)
				ps.H(a, b2) = H[e++];
			ps.b(a) = b[a];
		}
	}
	ps.cost = cost;
	ps.range_sum = range_sum;
	ps.ss_inl = ss_inl;
	ps.sources = sources;
	ps.pairs = pairs;
	ps.inl = inl;
	if (ip.ties) {
		for (const Tie &tie : *ip.ties) {
			Vec3 q = R * tie.x_cur + t;
			if (per)
				per->push_back(NAN);
			if (!(q.z() > 0.05)) {
				ps.cost += k2;
				continue;
			}
			double iz = 1.0 / q.z();
			Vec2 e(q.x() * iz - tie.obs_prev.x(), q.y() * iz - tie.obs_prev.y());
			double s2 = tie.sigma_n * tie.sigma_n * ip.tie_sigma_scale * ip.tie_sigma_scale;
			double e2 = e.squaredNorm() / s2;
			ps.cost += k2 * e2 / (k2 + e2);
			if (per)
				per->back() = (float)(k2 * e2 / (k2 + e2));
			if (e2 < k2)
				ps.ties++;
			if (!build)
				continue;
			double gm = 1.0 + e2 / k2;
			double w = 1.0 / (gm * gm * s2);
			/* d e / d q, then d q / d(w, t) = (-[q]x, I) */
			Eigen::Matrix<double, 2, 3> A;
			A << iz, 0, -q.x() * iz * iz, 0, iz, -q.y() * iz * iz;
			Mat3 qx;
			qx << 0, -q.z(), q.y(), q.z(), 0, -q.x(), -q.y(), q.x(), 0;
			Eigen::Matrix<double, 2, 6> J;
			J.leftCols<3>() = -A * qx;
			J.rightCols<3>() = A;
			ps.H.noalias() += w * J.transpose() * J;
			ps.b.noalias() += w * J.transpose() * e;
		}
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

namespace {

/* The information as a proper one: symmetric, no negative directions
 * (rounding), with the rotations in metres at the scene's mean range while
 * it is decomposed, as the steps take them. */
Mat6 kept_information(const Mat6 &H, double L)
{
	Vec6 sc;
	sc << 1.0 / L, 1.0 / L, 1.0 / L, 1, 1, 1;
	Mat6 Hs = sc.asDiagonal() * H * sc.asDiagonal();
	Eigen::SelfAdjointEigenSolver<Mat6> es(0.5 * (Hs + Hs.transpose()));
	if (es.info() != Eigen::Success)
		return Mat6::Zero();
	Vec6 ev = es.eigenvalues().cwiseMax(0.0);
	Mat6 K = es.eigenvectors() * ev.asDiagonal() * es.eigenvectors().transpose();
	Vec6 inv = sc.cwiseInverse();
	return inv.asDiagonal() * K * inv.asDiagonal();
}

} /* namespace */

Eigen::Matrix<double, 6, 6> icp_information(const vis_view &prev, const vis_view &cur, const Iso3 &T,
					     const IcpParams &ip)
{
	Pass ps = one_pass(prev, cur, T, ip.dist_min_m, ip, 1, true);
	return kept_information(ps.H, ps.pairs ? std::max(0.5, ps.range_sum / ps.pairs) : 2.0);
}

void icp_compare(const vis_view &prev, const vis_view &cur, const Iso3 &T0, const Iso3 &T1, const IcpParams &ip,
		 double *c0, double *c1)
{
	std::vector<float> a, b;
	one_pass(prev, cur, T0, ip.dist_min_m, ip, ip.stride, false, &a);
	one_pass(prev, cur, T1, ip.dist_min_m, ip, ip.stride, false, &b);
	double s0 = 0, s1 = 0;
	for (size_t i = 0; i < a.size() && i < b.size(); i++)
		if (std::isfinite(a[i]) && std::isfinite(b[i])) {
			s0 += a[i];
			s1 += b[i];
		}
	*c0 = s0;
	*c1 = s1;
}

IcpResult icp_point_to_plane(const vis_view &prev, const vis_view &cur, const Iso3 &T_start, const IcpParams &ip)
{
	IcpResult res;
	Iso3 T = T_start;
	double gate = ip.dist0_m;
	int fine_done = 0;
	bool coarse_done = false, ended_fine = false;
	Pass ps;
	double noise2 = 1.0;
	std::vector<float> e2b;
	for (int it = 0; it < ip.iterations; it++) {
		/* coarse while the gate shrinks, then every pixel until converged */
		bool fine = it >= ip.iterations - ip.fine_iterations || coarse_done;
		ended_fine = fine;
		int stride = fine ? ip.fine_stride : ip.stride;
		e2b.clear();
		ps = one_pass(prev, cur, T, gate, ip, stride, true, nullptr, noise2, &e2b);
		res.iterations = it + 1;
		/* the noise scale of the gate and the kernel for the next pass.
		 * Gaussian residuals (the simulator's: a few in a hundred beyond
		 * three robust sigmas at most) are best served by the model's own
		 * scale; heavy tails (the real corridor's: 3.5-5 % beyond, against
		 * 0.27 % for a Gaussian) by the robust one, the median squared
		 * residual against chi-square(1)'s 0.455 (as a MAD). A quarter of
		 * the pairs is a sample large enough for both. */
		if (e2b.size() >= 30) {
			auto mid = e2b.begin() + (std::ptrdiff_t)(e2b.size() / 2);
			std::nth_element(e2b.begin(), mid, e2b.end());
			const double s2r = (double)*mid / 0.455;
			size_t beyond = 0;
			for (float e : e2b)
				beyond += e > 9.0 * s2r;
			const bool heavy = (double)beyond > ip.heavy_tail * (double)e2b.size();
			noise2 = heavy ? std::clamp(s2r, ip.noise2_min, ip.noise2_max) : 1.0;
		}
		if (ps.pairs < 30 && ps.ties < 6)
			return res;
		double L = ps.pairs ? std::max(0.5, ps.range_sum / ps.pairs) : 2.0;
		/* variables (L w, t): both in metres */
		Vec6 sc;
		sc << 1.0 / L, 1.0 / L, 1.0 / L, 1, 1, 1;
		Mat6 Hs = sc.asDiagonal() * ps.H * sc.asDiagonal();
		Vec6 bs = sc.asDiagonal() * ps.b;
		/* the start as a weak prior (ip.hold_m in every scaled direction) */
		Iso3 D = T * T_start.inverse();
		Eigen::AngleAxisd aa(D.linear());
		Vec6 xs0;
		xs0.head<3>() = L * aa.angle() * aa.axis();
		xs0.tail<3>() = D.translation();
		const bool map = ip.prior_T && ip.prior_info;
		const double lreg = map ? 0.0 : 1.0 / (ip.hold_m * ip.hold_m);
		Eigen::SelfAdjointEigenSolver<Mat6> es(Hs);
		int held = 0;
		for (int e = 0; e < 6; e++)
			if (es.eigenvalues()(e) < lreg)
				held++;
		res.frozen = held;
		int weak = 0;
		for (int e = 0; e < 6; e++)
			if (es.eigenvalues()(e) < 1.0 / (ip.weak_m * ip.weak_m))
				weak++;
		res.weak = weak;
		res.min_eig_ratio = es.eigenvalues()(0) / std::max(1e-300, es.eigenvalues()(5));
		Mat6 A = Hs + lreg * Mat6::Identity();
		Vec6 bp = bs + lreg * xs0;
		if (map) {
			/* the prior: T' = exp(x) T, and T' prior^-1 = exp(x) exp(x0)
			 * ~ exp(x + x0) to first order, x0 = log(T prior^-1) */
			const Iso3 D0 = T * ip.prior_T->inverse();
			Eigen::AngleAxisd a0(D0.linear());
			Vec6 x0;
			x0.head<3>() = a0.angle() * a0.axis();
			x0.tail<3>() = D0.translation();
			A.noalias() += sc.asDiagonal() * (*ip.prior_info) * sc.asDiagonal();
			bp.noalias() += sc.asDiagonal() * ((*ip.prior_info) * x0);
		} else if (ip.t_prior && ip.prior_sigma_t > 0) {
			/* the turntable's translation: t' = t - [t]x w + dt after the step */
			const Vec3 tc = T.translation();
			Mat3 tx;
			tx << 0, -tc.z(), tc.y(), tc.z(), 0, -tc.x(), -tc.y(), tc.x(), 0;
			Eigen::Matrix<double, 3, 6> J;
			J.leftCols<3>() = -tx / L;   /* scaled rotation variables */
			J.rightCols<3>() = Mat3::Identity();
			const double wp = 1.0 / (ip.prior_sigma_t * ip.prior_sigma_t);
			A.noalias() += wp * J.transpose() * J;
			bp.noalias() += wp * J.transpose() * (tc - ip.t_prior->translation());
		}
		Vec6 xs = -A.ldlt().solve(bp);
		Vec6 x = sc.asDiagonal() * xs;
		T = se3_exp(x) * T;
		gate = std::max(ip.dist_min_m, gate * 0.6);
		const bool small = x.head<3>().norm() < ip.min_step_rad && x.tail<3>().norm() < ip.min_step_m;
		if (fine) {
			if (++fine_done >= ip.fine_iterations && (small || fine_done >= ip.fine_max))
				break;
		} else if (x.head<3>().norm() < ip.coarse_step_rad && x.tail<3>().norm() < ip.coarse_step_m &&
			   gate <= ip.dist_min_m) {
			coarse_done = true;
		}
	}
	/* the figures of the result: the last pass's, when it was a fine one
	 * (its step, from a converging estimate, changes them by less than
	 * their own noise; a pass over every pixel saved) */
	if (!ended_fine)
		ps = one_pass(prev, cur, T, gate, ip, ip.fine_stride, true);
	res.info = kept_information(ps.H, ps.pairs ? std::max(0.5, ps.range_sum / ps.pairs) : 2.0);
	res.points = ps.inl;
	res.ties = ps.ties;
	res.rms = ps.inl ? std::sqrt(ps.ss_inl / ps.inl) : 0.0;
	res.T = T;
	res.ok = ps.inl >= 30;
	return res;
}

} /* namespace tmv */

/* similarity.cpp - the 3D similarity between two tiepoint sets: Umeyama's
 * closed form (IEEE PAMI 13(4), 1991), weighted, with or without scale, and
 * LO-RANSAC around it (Chum, Matas & Kittler 2003): minimal samples of 3,
 * MSAC's truncated quadratic cost in units of each pair's own noise, a local
 * optimisation (weighted least squares on the inliers) whenever a sample
 * wins, and a final least-squares fit on the inliers. The random stream is
 * seeded, so a pair registers the same way every time. */
#include <algorithm>
#include <cmath>
#include <random>

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>

#include "vision/vision_internal.hpp"

namespace tmv {

bool umeyama(const std::vector<Vec3> &x, const std::vector<Vec3> &y, const std::vector<double> *w, bool rigid,
	     Sim3 *out)
{
	const size_t n = x.size();
	if (n < 3 || y.size() != n || (w && w->size() != n))
		return false;
	double W = 0;
	Vec3 mx = Vec3::Zero(), my = Vec3::Zero();
	for (size_t i = 0; i < n; i++) {
		double wi = w ? (*w)[i] : 1.0;
		if (!(wi >= 0) || !std::isfinite(wi))
			return false;
		W += wi;
		mx += wi * x[i];
		my += wi * y[i];
	}
	if (!(W > 0))
		return false;
	mx /= W;
	my /= W;
	Mat3 C = Mat3::Zero(), Cxx = Mat3::Zero();
	double vx = 0;
	for (size_t i = 0; i < n; i++) {
		double wi = w ? (*w)[i] : 1.0;
		Vec3 dx = x[i] - mx, dy = y[i] - my;
		C += wi * dy * dx.transpose();
		Cxx += wi * dx * dx.transpose();
		vx += wi * dx.squaredNorm();
	}
	C /= W;
	Cxx /= W;
	vx /= W;
	if (!(vx > 0))
		return false;
	/* collinear (or coincident) source points leave a rotation free */
	Eigen::SelfAdjointEigenSolver<Mat3> es(Cxx);
	if (!(es.eigenvalues()(1) > 1e-12 * std::max(1.0, es.eigenvalues()(2))))
		return false;
	Eigen::JacobiSVD<Mat3> svd(C, Eigen::ComputeFullU | Eigen::ComputeFullV);
	Mat3 U = svd.matrixU(), V = svd.matrixV();
	Vec3 D = svd.singularValues();
	Vec3 S(1, 1, 1);
	if (U.determinant() * V.determinant() < 0)
		S(2) = -1;
	Mat3 R = U * S.asDiagonal() * V.transpose();
	double s = rigid ? 1.0 : D.dot(S) / vx;
	if (!(s > 0) || !std::isfinite(s))
		return false;
	out->R = R;
	out->s = s;
	out->t = my - s * R * mx;
	return true;
}

namespace {

struct Scored {
	double cost = INFINITY;
	int inliers = 0;
};

Scored score(const Sim3 &T, const std::vector<Vec3> &x, const std::vector<Vec3> &y, const std::vector<double> &sig,
	     double k, std::vector<int> *in)
{
	Scored s;
	s.cost = 0;
	const double k2 = k * k;
	if (in)
		in->clear();
	for (size_t i = 0; i < x.size(); i++) {
		double e2 = (T.apply(x[i]) - y[i]).squaredNorm() / (sig[i] * sig[i]);
		if (e2 < k2) {
			s.cost += e2;
			s.inliers++;
			if (in)
				in->push_back((int)i);
		} else {
			s.cost += k2;
		}
	}
	return s;
}

bool fit_subset(const std::vector<Vec3> &x, const std::vector<Vec3> &y, const std::vector<double> &sig,
		const std::vector<int> &idx, bool rigid, Sim3 *out)
{
	std::vector<Vec3> a, b;
	std::vector<double> w;
	a.reserve(idx.size());
	b.reserve(idx.size());
	w.reserve(idx.size());
	for (int i : idx) {
		a.push_back(x[(size_t)i]);
		b.push_back(y[(size_t)i]);
		w.push_back(1.0 / (sig[(size_t)i] * sig[(size_t)i]));
	}
	return umeyama(a, b, &w, rigid, out);
}

bool plausible(const Sim3 &T, const RansacParams &rp)
{
	if (!rp.rigid && std::fabs(T.s - 1.0) > rp.max_scale_dev)
		return false;
	if (!rp.prior)
		return true;
	double ang = rot_angle(rp.prior->linear().transpose() * T.R);
	double dt = (T.t - rp.prior->translation()).norm();
	return ang <= rp.gate_rot_rad && dt <= rp.gate_trans_m;
}

} /* namespace */

RansacResult ransac_similarity(const std::vector<Vec3> &x, const std::vector<Vec3> &y,
			       const std::vector<double> &sigma, const RansacParams &rp)
{
	RansacResult res;
	const int n = (int)x.size();
	if (n < 3 || (int)y.size() != n || (int)sigma.size() != n)
		return res;
	std::mt19937 rng(rp.seed);
	std::uniform_int_distribution<int> pick(0, n - 1);
	Scored best;
	Sim3 bestT;
	std::vector<int> in;
	int needed = rp.max_iterations;
	int it = 0;
	for (; it < needed && it < rp.max_iterations; it++) {
		int a = pick(rng), b = pick(rng), c = pick(rng);
		if (a == b || b == c || a == c)
			continue;
		/* a thin triangle fixes the rotation about its long side badly */
		Vec3 e1 = x[(size_t)b] - x[(size_t)a], e2 = x[(size_t)c] - x[(size_t)a];
		double area2 = e1.cross(e2).norm();
		double longest = std::max({ e1.norm(), e2.norm(), (x[(size_t)c] - x[(size_t)b]).norm() });
		if (!(area2 > 0.1 * longest * longest) || longest < 0.05)
			continue;
		Sim3 T;
		if (!umeyama({ x[(size_t)a], x[(size_t)b], x[(size_t)c] }, { y[(size_t)a], y[(size_t)b], y[(size_t)c] },
			     nullptr, rp.rigid, &T))
			continue;
		if (!plausible(T, rp))
			continue;
		Scored s = score(T, x, y, sigma, rp.k_sigma, &in);
		if (s.cost >= best.cost || s.inliers < 3)
			continue;
		/* local optimisation: least squares on the inliers, a few rounds */
		for (int lo = 0; lo < 4; lo++) {
			Sim3 T2;
			if (!fit_subset(x, y, sigma, in, rp.rigid, &T2) || !plausible(T2, rp))
				break;
			std::vector<int> in2;
			Scored s2 = score(T2, x, y, sigma, rp.k_sigma, &in2);
			if (s2.cost >= s.cost)
				break;
			s = s2;
			T = T2;
			in.swap(in2);
		}
		if (s.cost < best.cost) {
			best = s;
			bestT = T;
			double ratio = (double)best.inliers / n;
			double p3 = ratio * ratio * ratio;
			if (p3 > 1.0 - 1e-12)
				needed = rp.min_iterations;
			else
				needed = std::max(rp.min_iterations,
						  (int)std::ceil(std::log(1.0 - rp.confidence) / std::log(1.0 - p3)));
		}
	}
	res.iterations = it;
	if (best.inliers < 3)
		return res;
	Sim3 T = bestT;
	score(T, x, y, sigma, rp.k_sigma, &in);
	for (int round = 0; round < 3; round++) {
		Sim3 T2;
		if (!fit_subset(x, y, sigma, in, rp.rigid, &T2))
			break;
		std::vector<int> in2;
		score(T2, x, y, sigma, rp.k_sigma, &in2);
		T = T2;
		bool same = in2 == in;
		in.swap(in2);
		if (same)
			break;
	}
	if (in.size() < 3)
		return res;
	double ss = 0;
	for (int i : in)
		ss += (T.apply(x[(size_t)i]) - y[(size_t)i]).squaredNorm();
	res.ok = true;
	res.T = T;
	res.inliers = in;
	res.rms = std::sqrt(ss / (double)in.size());
	return res;
}

} /* namespace tmv */

/* register.cpp - one pair: the decisions and the fallbacks, and the C entry
 * points that make them (vis_params_default, vis_register, vis_method_name).
 *
 *   1. tiepoints: cur's keypoints matched into prev inside windows the prior
 *      predicts; a similarity by LO-RANSAC, gated by the prior; its scale is
 *      the health signal (a ToF camera does not change scale: a scale far
 *      from 1 means the tiepoints are wrong), and the pose is the rigid
 *      least-squares fit on the inliers (the similarity's own when rigid);
 *   2. dense refinement (point-to-plane ICP) from that pose, or from the
 *      prior when the tiepoints did not decide; accepted only if it lowers
 *      the robust cost and stays within the prior's gate;
 *   3. the method that decided is FEATURES when the tiepoints gave the start
 *      (refined or not: q->refined says), DENSE when the dense step alone
 *      moved the prior, PRIOR (flagged, return 1) when neither did. A dense
 *      result that could not fix every direction (a plain wall) is flagged:
 *      those directions are the start's.
 *
 * Every failure is a sentence in q->note. */
#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <new>

#include <Eigen/Eigenvalues>
#include <opencv2/core/utility.hpp>

#include "vision/vision_internal.hpp"

namespace tmv {

Iso3 iso_from_pose(const tm_pose &p)
{
	Eigen::Quaterniond q(p.q[3], p.q[0], p.q[1], p.q[2]);
	q.normalize();
	Iso3 T = Iso3::Identity();
	T.linear() = q.toRotationMatrix();
	T.translation() = Vec3(p.t[0], p.t[1], p.t[2]);
	return T;
}

tm_pose pose_from_iso(const Iso3 &T)
{
	tm_pose p;
	Eigen::Quaterniond q(T.linear());
	q.normalize();
	if (q.w() < 0)
		q.coeffs() = -q.coeffs();
	p.q[0] = q.x();
	p.q[1] = q.y();
	p.q[2] = q.z();
	p.q[3] = q.w();
	for (int i = 0; i < 3; i++)
		p.t[i] = T.translation()(i);
	return p;
}

double rot_angle(const Mat3 &R)
{
	double c = 0.5 * (R.trace() - 1.0);
	c = std::clamp(c, -1.0, 1.0);
	/* acos is poor near 0: use the skew part there */
	Vec3 s(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
	return std::atan2(0.5 * s.norm(), c);
}

void single_thread_opencv()
{
	if (cv::getNumThreads() > 1)
		cv::setNumThreads(0);
}

} /* namespace tmv */

using namespace tmv;

namespace {

void note(vis_quality *q, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
void note(vis_quality *q, const char *fmt, ...)
{
	size_t len = strlen(q->note);
	if (len + 3 >= sizeof(q->note))
		return;
	if (len) {
		q->note[len++] = ';';
		q->note[len++] = ' ';
		q->note[len] = 0;
	}
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(q->note + len, sizeof(q->note) - len, fmt, ap);
	va_end(ap);
}

bool prior_ok(const tm_pose &p)
{
	double n2 = 0;
	for (int i = 0; i < 4; i++) {
		if (!std::isfinite(p.q[i]))
			return false;
		n2 += p.q[i] * p.q[i];
	}
	for (int i = 0; i < 3; i++)
		if (!std::isfinite(p.t[i]) || std::fabs(p.t[i]) > 100.0)
			return false;
	return std::fabs(std::sqrt(n2) - 1.0) < 1e-3;
}

bool params_ok(const vis_params &p)
{
	return std::isfinite(p.gate_rot_deg) && p.gate_rot_deg > 0 && p.gate_rot_deg <= 90 &&
	       std::isfinite(p.gate_trans_m) && p.gate_trans_m > 0 && p.gate_trans_m <= 10 && p.min_tiepoints >= 3 &&
	       p.icp_iterations >= 0 && p.icp_iterations <= 1000 && std::isfinite(p.min_confidence);
}

void deviation(const Iso3 &T, const Iso3 &prior, double *deg, double *m)
{
	*deg = rot_angle(prior.linear().transpose() * T.linear()) * 57.29577951308232;
	*m = (T.translation() - prior.translation()).norm();
}

using Mat6 = Eigen::Matrix<double, 6, 6>;
using Vec6 = Eigen::Matrix<double, 6, 1>;

/* The data's information as the normal equations give it counts every
 * pixel as an independent measurement; SR4000 pixels are not (the camera's
 * own denoising filter spreads each over its neighbours, and multipath,
 * flying pixels and the lens model's error are shared by whole regions).
 * The information the pair reports, and against which the prior is
 * weighed, is the normal equations' times this. Chosen on the project's
 * own simulator (the tuned family) alone: at 0.01 rotations that the data
 * fix to 0.05 deg looked ten times worse and most pairs were flagged; 1
 * and 0.25 gave the same per-pair medians there (0.013-0.025 deg); the
 * smaller trusts the pixels less, as real frames with their correlated
 * errors ask. */
constexpr double kInfoScale = 0.25;
/* The result and the prior disagree: chi-square of 6 degrees of freedom
 * beyond its 0.999 quantile. */
constexpr double kChi2Flag = 22.46;
/* A pair known worse than this (its largest standard deviation, data and
 * prior together) is flagged: the targets' worst pair (ARCHITECTURE.md). */
constexpr double kPostSdFlagDeg = 0.3, kPostSdFlagM = 0.010;

/* The prior of a MAP estimate, as the ICP weighs it. */
struct MapPrior {
	bool on = false;
	Mat6 info_icp = Mat6::Zero();  /* the prior's information over kInfoScale */
	Mat6 info = Mat6::Zero();      /* ... and as it is */
	Mat6 cov = Mat6::Zero();       /* its covariance */
};

Vec6 tangent(const Iso3 &T, const Iso3 &prior)
{
	const Iso3 D = T * prior.inverse();
	Eigen::AngleAxisd a(D.linear());
	Vec6 x;
	x.head<3>() = a.angle() * a.axis();
	x.tail<3>() = D.translation();
	return x;
}

void set_map(IcpParams *ip, const Iso3 &prior, const MapPrior &mp)
{
	if (!mp.on)
		return;
	ip->prior_T = &prior;
	ip->prior_info = &mp.info_icp;
	ip->t_prior = nullptr;
}

/* How far the data alone would move the MAP result T (vis_quality's
 * data_pose). At the MAP optimum the data's gradient balances the prior's,
 * so the data alone, to first order, want T moved by
 * delta = info^-1 * prior_info * tangent(T, prior) (info: the data's,
 * scaled as the prior was weighed against it). Solved in the eigenbasis of
 * the data's information, rotations scaled to metres at 2 m: a direction
 * the data know nothing of keeps the MAP's value, and a direction whose
 * move would be larger than kDataMoveMax (beyond where one linearisation
 * holds) keeps it too; both weigh next to nothing in the adjustment.
 * (Keeping the MAP's value wherever the data know a direction worse than
 * 5 mm, too, made the tuned family's low-texture room 0.11 deg a pair
 * worse.) Seen
 * on the tuned family: with priors from an incremental rig fit, pairs
 * followed the prior's axis error (0.03 deg a pair in roll on a 24 x 15 deg
 * scan), and the adjustment, taking the pairs for data, kept it. */
constexpr double kDataMoveMax = 0.01;   /* [m, and rad x 2 m] */

Iso3 without_prior(const Iso3 &T, const Iso3 &prior, const Mat6 &info, const MapPrior &mp)
{
	const double L = 2.0;
	Vec6 sc;
	sc << 1.0 / L, 1.0 / L, 1.0 / L, 1, 1, 1;
	const Mat6 Hs = sc.asDiagonal() * info * sc.asDiagonal();
	const Vec6 gs = sc.asDiagonal() * (mp.info * tangent(T, prior));
	Eigen::SelfAdjointEigenSolver<Mat6> es(0.5 * (Hs + Hs.transpose()));
	if (es.info() != Eigen::Success)
		return T;
	const double floor_info = 1e-9 * std::max(1e-300, es.eigenvalues()(5));
	Vec6 ds = Vec6::Zero();
	for (int k = 0; k < 6; k++) {
		const double lam = es.eigenvalues()(k);
		if (!(lam > floor_info))
			continue;
		const double step = es.eigenvectors().col(k).dot(gs) / lam;
		if (std::fabs(step) <= kDataMoveMax)
			ds += step * es.eigenvectors().col(k);
	}
	const Vec6 dx = sc.asDiagonal() * ds;
	Iso3 E = Iso3::Identity();
	const double a = dx.head<3>().norm();
	if (a > 1e-15)
		E.linear() = Eigen::AngleAxisd(a, dx.head<3>() / a).toRotationMatrix();
	E.translation() = dx.tail<3>();
	return E * T;
}

/* Whether the prior holds what the data leave weak: the pose known from
 * the data's strong directions alone (those the ICP does not call weak,
 * rotations at 2 m) and the prior, to the flag's limits. A loose prior in
 * a direction the data fix well (the angle along the turn, usually) does
 * not matter. */
bool prior_holds_weak(const Mat6 &info, const MapPrior &mp)
{
	const double L = 2.0;
	const double weak_m = IcpParams().weak_m;
	Vec6 sc;
	sc << 1.0 / L, 1.0 / L, 1.0 / L, 1, 1, 1;
	const Mat6 Hs = sc.asDiagonal() * info * sc.asDiagonal();
	Eigen::SelfAdjointEigenSolver<Mat6> es(0.5 * (Hs + Hs.transpose()));
	if (es.info() != Eigen::Success)
		return false;
	Vec6 ev = es.eigenvalues();
	for (int k = 0; k < 6; k++)
		if (!(ev(k) * weak_m * weak_m >= kInfoScale))
			ev(k) = 0;
	const Mat6 strong = sc.cwiseInverse().asDiagonal() * (es.eigenvectors() * ev.asDiagonal() *
							      es.eigenvectors().transpose()) *
			    sc.cwiseInverse().asDiagonal();
	const Mat6 post = (strong + mp.info).inverse();
	Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> pr(post.topLeftCorner<3, 3>()), pt(post.bottomRightCorner<3, 3>());
	return std::sqrt(std::max(0.0, pr.eigenvalues()(2))) * 57.29577951308232 <= kPostSdFlagDeg &&
	       std::sqrt(std::max(0.0, pt.eigenvalues()(2))) <= kPostSdFlagM;
}

struct FeatOut {
	bool ok = false;
	Iso3 T = Iso3::Identity();
	std::vector<Tie> ties;   /* the inliers, for the refinement */
};

FeatOut features_step(const vis_view &prev, const vis_view &cur, const Iso3 &prior, const vis_params &p,
		      vis_quality *q)
{
	FeatOut fo;
	MatchParams mp;
	const double gate_rot = p.gate_rot_deg * M_PI / 180.0;
	mp.window_px = prev.lens.fx * std::tan(gate_rot) + 2.0;
	mp.window_trans_m = p.gate_trans_m;
	std::vector<Match> m = match_guided(prev, cur, prior, mp);
	q->tiepoints = (int)m.size();
	if ((int)m.size() < p.min_tiepoints) {
		note(q, "%d tiepoints, %d needed", (int)m.size(), p.min_tiepoints);
		return fo;
	}
	std::vector<Vec3> x, y;
	std::vector<double> s;
	for (const Match &mm : m) {
		x.push_back(cur.keys.xyz[(size_t)mm.cur]);
		y.push_back(prev.keys.xyz[(size_t)mm.prev]);
		double a = cur.keys.sigma[(size_t)mm.cur], b = prev.keys.sigma[(size_t)mm.prev];
		s.push_back(std::sqrt(a * a + b * b));
	}
	RansacParams rp;
	rp.rigid = p.rigid;
	rp.prior = &prior;
	rp.gate_rot_rad = gate_rot;
	rp.gate_trans_m = p.gate_trans_m;
	RansacResult rr = ransac_similarity(x, y, s, rp);
	if (!rr.ok || (int)rr.inliers.size() < p.min_tiepoints) {
		q->inliers = rr.ok ? (int)rr.inliers.size() : 0;
		note(q, "%d of %d tiepoints agree, %d needed", q->inliers, q->tiepoints, p.min_tiepoints);
		return fo;
	}
	q->inliers = (int)rr.inliers.size();
	q->scale = rr.T.s;
	/* inliers bunched in one spot fix the rotation badly */
	std::vector<Vec3> xi, yi;
	std::vector<double> wi;
	Vec3 mean = Vec3::Zero();
	for (int i : rr.inliers) {
		xi.push_back(x[(size_t)i]);
		yi.push_back(y[(size_t)i]);
		wi.push_back(1.0 / (s[(size_t)i] * s[(size_t)i]));
		mean += x[(size_t)i];
	}
	mean /= (double)xi.size();
	Mat3 C = Mat3::Zero();
	for (const Vec3 &v : xi)
		C += (v - mean) * (v - mean).transpose();
	C /= (double)xi.size();
	Eigen::SelfAdjointEigenSolver<Mat3> es(C);
	double spread = std::sqrt(std::max(0.0, es.eigenvalues()(1)));
	if (spread < 0.05) {
		note(q, "the %d inlier tiepoints span %.0f mm: too little", q->inliers, spread * 1e3);
		return fo;
	}
	if (!p.rigid && std::fabs(rr.T.s - 1.0) > 0.03) {
		note(q, "tiepoint scale %.4f: not a rigid motion", rr.T.s);
		return fo;
	}
	Sim3 rig = rr.T;
	if (!p.rigid && !umeyama(xi, yi, &wi, true, &rig)) {
		note(q, "the rigid fit on the inliers failed");
		return fo;
	}
	double ss = 0;
	for (size_t k = 0; k < xi.size(); k++)
		ss += (rig.apply(xi[k]) - yi[k]).squaredNorm();
	q->feature_rms_m = std::sqrt(ss / (double)xi.size());
	fo.T = Iso3::Identity();
	fo.T.linear() = rig.R;
	fo.T.translation() = rig.t;
	double dd, dm;
	deviation(fo.T, prior, &dd, &dm);
	if (dd > p.gate_rot_deg || dm > p.gate_trans_m) {
		note(q, "tiepoints %.2f deg / %.1f mm from the prior: outside the gate", dd, dm * 1e3);
		return fo;
	}
	for (int i : rr.inliers) {
		const Match &mm = m[(size_t)i];
		fo.ties.push_back(Tie{ cur.keys.xyz[(size_t)mm.cur], prev.keys.xn[(size_t)mm.prev],
				       (double)prev.keys.sigma_n[(size_t)mm.prev] });
	}
	fo.ok = true;
	return fo;
}

struct DenseOut {
	bool ok = false;
	Iso3 T = Iso3::Identity();
	int frozen = 0;
	Mat6 info = Mat6::Zero();
	bool info_full = false;   /* info from a pass over every pixel */
};

DenseOut dense_step(const vis_view &prev, const vis_view &cur, const Iso3 &start, const std::vector<Tie> *ties,
		    const Iso3 &prior, const vis_params &p, const MapPrior &mp, vis_quality *q)
{
	DenseOut d;
	if (p.icp_iterations <= 0)
		return d;
	const bool from_prior = !ties;
	IcpParams ip;
	ip.ties = ties;
	ip.iterations = p.icp_iterations;
	ip.dist0_m = from_prior ? std::max(0.1, p.gate_trans_m + 2.0 * p.gate_rot_deg * M_PI / 180.0) : 0.05;
	/* the table's lever arm is unknown but short: the translation the
	 * prior predicts is off by about lever x step angle */
	const double th = rot_angle(prior.linear());
	if (!p.prior_unknown) {
		ip.t_prior = &prior;
		ip.prior_sigma_t = 0.05 * th + 0.003;   /* [m]: 5 cm of lever, 3 mm of play */
	}
	if (from_prior) {
		/* from the prior, along directions the surfaces fix loosely, the
		 * estimate creeps by small steps that add up, and the passes over
		 * every pixel count: the whole schedule, to the iteration limit
		 * (cut to the coarse stage as from the tiepoints, the low-texture
		 * room's first pair ended at 1.17 deg instead of 0.35) */
		ip.coarse_step_rad = ip.min_step_rad;
		ip.coarse_step_m = ip.min_step_m;
	} else {
		/* coarse only: polish_step or retie_step takes it to every pixel */
		ip.fine_stride = ip.stride;
		ip.fine_iterations = ip.fine_max = 1;
	}
	set_map(&ip, prior, mp);
	IcpResult r = icp_point_to_plane(prev, cur, start, ip);
	q->dense_points = r.points;
	q->dense_rms_m = r.rms;
	if (!r.ok) {
		note(q, "dense: %d correspondences", r.points);
		return d;
	}
	double c0, c1;
	icp_compare(prev, cur, start, r.T, ip, &c0, &c1);
	if (mp.on) {
		/* a MAP estimate is better when data and prior together say so */
		const Vec6 x0 = tangent(start, prior), x1 = tangent(r.T, prior);
		c0 += x0.dot(mp.info_icp * x0);
		c1 += x1.dot(mp.info_icp * x1);
	}
	if (!(c1 <= c0) && mp.on) {
		/* data and prior together like the start best: it stands, as
		 * the surfaces saw it (from the prior, a verified prior) */
		r.T = start;
	} else if (!(c1 <= c0)) {
		note(q, "dense: no better than its start (cost %.3f vs %.3f)", c1, c0);
		return d;
	}
	double dd, dm;
	deviation(r.T, prior, &dd, &dm);
	if (dd > p.gate_rot_deg || dm > p.gate_trans_m) {
		note(q, "dense: %.2f deg / %.1f mm from the prior, outside the gate", dd, dm * 1e3);
		return d;
	}
	d.ok = true;
	d.T = r.T;
	d.frozen = r.weak;
	d.info = r.info;
	d.info_full = ip.fine_stride == 1;
	return d;
}

/* Tiepoints matched again around a refined pose. The first matching had to
 * search the prior's whole uncertainty (degrees: tens of pixels), where the
 * ratio test throws out what repeats nearby and a pair with few tiepoints
 * fails RANSAC outright; around a pose that the surfaces already fixed to a
 * pixel or so, the window is a few pixels, more of them pass, and those whose
 * reprojection agrees are tiepoints that no RANSAC has to vouch for. */
constexpr double kRematchPx = 4.0;       /* window about the refined pose's prediction [px] */
constexpr double kRematchM = 0.01;       /* ... plus this translation at the keypoint's range */
constexpr double kRematchSigmas = 7.5;   /* reprojection within this many keypoint sigmas */
constexpr int kRematchMin = 8;           /* fewer than this: the refinement stands as it is */
constexpr int kOnePassTies = 30;         /* this many tiepoints: one pass over every pixel suffices */

std::vector<Tie> rematch(const vis_view &prev, const vis_view &cur, const Iso3 &T)
{
	MatchParams mp;
	mp.window_px = kRematchPx;
	mp.window_trans_m = kRematchM;
	std::vector<Match> m = match_guided(prev, cur, T, mp);
	std::vector<Tie> ties;
	for (const Match &mm : m) {
		Vec3 q = T * cur.keys.xyz[(size_t)mm.cur];
		const Vec2 &obs = prev.keys.xn[(size_t)mm.prev];
		double sn = prev.keys.sigma_n[(size_t)mm.prev];
		if (!(q.z() > 0.05) || (Vec2(q.x() / q.z(), q.y() / q.z()) - obs).norm() > kRematchSigmas * sn)
			continue;
		ties.push_back(Tie{ cur.keys.xyz[(size_t)mm.cur], obs, sn });
	}
	return ties;
}

/* The refinement over every pixel from a coarse estimate T (the dense
 * step's, or the tiepoints'), holding ties (or none) */
bool polish_step(const vis_view &prev, const vis_view &cur, const Iso3 &T, const std::vector<Tie> *ties,
		 const Iso3 &prior, const vis_params &p, const MapPrior &mp, vis_quality *q, DenseOut *d)
{
	if (p.icp_iterations <= 0)
		return false;
	IcpParams ip;
	ip.ties = ties;
	ip.iterations = p.icp_iterations;
	ip.dist0_m = ip.dist_min_m;   /* T is converged at the coarse stride already */
	/* many tiepoints hold the pose while the surfaces come in at every
	 * pixel: one pass over them is as good as two (measured on the bench
	 * scans); with few, the second pass still moves it */
	if (ties && (int)ties->size() >= kOnePassTies)
		ip.fine_iterations = ip.fine_max = 1;
	const double th = rot_angle(prior.linear());
	if (!p.prior_unknown) {
		ip.t_prior = &prior;
		ip.prior_sigma_t = 0.05 * th + 0.003;
	}
	set_map(&ip, prior, mp);
	IcpResult r = icp_point_to_plane(prev, cur, T, ip);
	if (!r.ok)
		return false;
	double dd, dm;
	deviation(r.T, prior, &dd, &dm);
	if (dd > p.gate_rot_deg || dm > p.gate_trans_m)
		return false;
	q->dense_points = r.points;
	q->dense_rms_m = r.rms;
	d->ok = true;
	d->T = r.T;
	d->frozen = r.weak;
	d->info = r.info;
	d->info_full = ip.fine_stride == 1;
	return true;
}

/* polish_step with the tiepoints matched again about T */
bool retie_step(const vis_view &prev, const vis_view &cur, const Iso3 &T, const Iso3 &prior, const vis_params &p,
		const MapPrior &mp, vis_quality *q, DenseOut *d)
{
	std::vector<Tie> ties = rematch(prev, cur, T);
	if ((int)ties.size() < kRematchMin || !polish_step(prev, cur, T, &ties, prior, p, mp, q, d))
		return false;
	q->refine_ties = (int)ties.size();
	return true;
}

} /* namespace */

extern "C" void vis_params_default(struct vis_params *p)
{
	if (!p)
		return;
	p->rigid = false;
	p->gate_rot_deg = 4.0;
	p->gate_trans_m = 0.08;
	p->min_tiepoints = 12;
	p->icp_iterations = 20;
	p->min_confidence = 8000;
	p->prior_unknown = false;
}

extern "C" const char *vis_method_name(enum vis_method m)
{
	switch (m) {
	case VIS_METHOD_FEATURES: return "features";
	case VIS_METHOD_DENSE: return "dense";
	case VIS_METHOD_PRIOR: return "prior";
	case VIS_METHOD_LOOP: return "loop";
	}
	return "unknown";
}

extern "C" int vis_register(const struct vis_view *prev, const struct vis_view *cur, const struct tm_pose *prior,
			    const struct vis_params *pp, struct tm_pose *out, struct vis_quality *q)
{
	return vis_register_map(prev, cur, prior, nullptr, pp, out, q);
}

extern "C" int vis_register_map(const struct vis_view *prev, const struct vis_view *cur,
				const struct tm_pose *prior, const double *prior_cov, const struct vis_params *pp,
				struct tm_pose *out, struct vis_quality *q)
{
	auto t0 = std::chrono::steady_clock::now();
	vis_quality dummy_q;
	tm_pose dummy_out;
	if (!q)
		q = &dummy_q;
	if (!out)
		out = &dummy_out;
	memset(q, 0, sizeof(*q));
	q->method = VIS_METHOD_PRIOR;
	q->flagged = true;
	q->scale = 1.0;
	*out = tm_pose{ { 0, 0, 0 }, { 0, 0, 0, 1 } };
	bool data_pose_set = false;
	auto finish = [&](int rc) {
		q->ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
		if (!data_pose_set)
			q->data_pose = *out;
		return rc;
	};
	if (!prior || !prior_ok(*prior)) {
		note(q, "the prior is missing or not a finite pose with a unit quaternion");
		return finish(-EINVAL);
	}
	*out = *prior;
	{
		/* the prior as given, renormalised */
		*out = pose_from_iso(iso_from_pose(*prior));
	}
	if (!prev || !cur) {
		note(q, "a view is missing");
		return finish(-EINVAL);
	}
	vis_params p;
	if (pp)
		p = *pp;
	else
		vis_params_default(&p);
	if (!params_ok(p)) {
		note(q, "a parameter is out of range or not finite");
		return finish(-EINVAL);
	}
	if (prev->grid.w != cur->grid.w || prev->grid.h != cur->grid.h) {
		note(q, "the views differ in size (%dx%d, %dx%d)", prev->grid.w, prev->grid.h, cur->grid.w, cur->grid.h);
		return finish(-EINVAL);
	}
	try {
		single_thread_opencv();
		const Iso3 T_prior = iso_from_pose(*prior);
		MapPrior mp;
		if (!p.prior_unknown) {
			double cov[36];
			if (prior_cov)
				std::memcpy(cov, prior_cov, sizeof(cov));
			else
				vis_turntable_prior_cov(nullptr, 0.0, rot_angle(T_prior.linear()) * 57.29577951308232, cov);
			Mat6 C = Eigen::Map<const Eigen::Matrix<double, 6, 6, Eigen::RowMajor>>(cov);
			if (!C.allFinite()) {
				note(q, "the prior's covariance is not finite");
				return finish(-EINVAL);
			}
			C = 0.5 * (C + C.transpose());
			Eigen::SelfAdjointEigenSolver<Mat6> es(C);
			if (es.info() != Eigen::Success || !(es.eigenvalues()(0) > 0)) {
				note(q, "the prior's covariance is not positive definite");
				return finish(-EINVAL);
			}
			mp.on = true;
			mp.cov = C;
			mp.info = es.eigenvectors() * es.eigenvalues().cwiseInverse().asDiagonal() *
				  es.eigenvectors().transpose();
			mp.info_icp = mp.info / kInfoScale;
		}
		FeatOut fo = features_step(*prev, *cur, T_prior, p, q);
		DenseOut d = dense_step(*prev, *cur, fo.ok ? fo.T : T_prior, fo.ok ? &fo.ties : nullptr, T_prior, p, mp, q);
		/* Matching again wants a start good to a pixel or so: the tiepoints'
		 * pose, or a dense one. A dense estimate the surfaces left loose (a
		 * wall) stays flagged whatever the new tiepoints do: that is the
		 * geometry's verdict, and no RANSAC vouched for them. (On the bench's
		 * low-texture room they halve the error of such pairs; on the unit
		 * test's wall they make it worse, 0.58 -> 0.97 deg: flagged either way.) */
		const int loose = fo.ok ? 0 : d.frozen;
		if ((d.ok || fo.ok) && !retie_step(*prev, *cur, d.ok ? d.T : fo.T, T_prior, p, mp, q, &d) && d.ok) {
			/* no new tiepoints: the coarse estimate polished with the old ones */
			DenseOut f;
			if (polish_step(*prev, *cur, d.T, fo.ok ? &fo.ties : nullptr, T_prior, p, mp, q, &f))
				d = f;
		}
		Iso3 T;
		int rc = 0;
		if (fo.ok) {
			q->method = VIS_METHOD_FEATURES;
			q->flagged = false;
			T = d.ok ? d.T : fo.T;
			q->refined = d.ok;
			q->residual_rms_m = d.ok ? q->dense_rms_m : q->feature_rms_m;
			if (d.ok)
				q->note[0] = 0;   /* the features decided, refined: nothing fell back */
			else
				note(q, "the tiepoints' pose kept");
		} else if (d.ok) {
			d.frozen = std::max(d.frozen, loose);
			q->method = VIS_METHOD_DENSE;
			q->flagged = d.frozen > 0;
			q->refined = true;
			T = d.T;
			q->residual_rms_m = q->dense_rms_m;
			note(q, "dense refinement from the prior");
			if (d.frozen)
				note(q, "%d of 6 directions weakly constrained (plain geometry), near the prior", d.frozen);
		} else {
			q->method = VIS_METHOD_PRIOR;
			q->flagged = true;
			T = T_prior;
			note(q, "the turntable prior, unverified");
			rc = 1;
		}
		if (fo.ok && d.ok && d.frozen)   /* the tiepoints hold them: a remark, no flag */
			note(q, "surfaces constrain %d of 6 directions weakly", d.frozen);
		/* what the data say of the result, scaled to what they are worth */
		Mat6 info = Mat6::Zero();
		if (rc == 0) {
			/* tiepoints that no RANSAC vouched for (matched again about
			 * a dense estimate from the prior) are not information: on
			 * a wall they fix in-plane motion wrongly and confidently */
			if (d.ok && d.info_full && fo.ok) {
				info = d.info;
			} else {
				IcpParams ip;
				ip.ties = fo.ok ? &fo.ties : nullptr;
				info = icp_information(*prev, *cur, T, ip);
			}
			info *= kInfoScale;
		}
		Eigen::Map<Eigen::Matrix<double, 6, 6, Eigen::RowMajor>>(q->info) = 0.5 * (info + info.transpose());
		if (mp.on) {
			const Vec6 x0 = tangent(T, T_prior);
			q->prior_chi2 = x0.dot(mp.info * x0);
			Mat6 post = (info + mp.info).inverse();
			double sr = 0, st = 0;
			Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> er(post.topLeftCorner<3, 3>()),
				et(post.bottomRightCorner<3, 3>());
			sr = std::sqrt(std::max(0.0, er.eigenvalues()(2)));
			st = std::sqrt(std::max(0.0, et.eigenvalues()(2)));
			q->post_sd_deg = sr * 57.29577951308232;
			q->post_sd_m = st;
			/* with the prior's uncertainty known, what the surfaces leave
			 * free is the prior's, and flagged only if the prior itself is
			 * too loose to hold it: a plain wall's normals are noise that
			 * the information counts as structure (on the simulator's wall
			 * a pair claimed 0.26 deg and was 0.65 deg off), so a weak
			 * direction is not trusted to the data */
			if (rc == 0 && q->method == VIS_METHOD_DENSE)
				q->flagged = d.frozen > 0 && !prior_holds_weak(info, mp);
			if (rc == 0 && q->prior_chi2 > kChi2Flag) {
				q->flagged = true;
				note(q, "the data and the prior disagree (chi2 %.0f, %.0f allowed)", q->prior_chi2,
				     kChi2Flag);
			}
			if (rc == 0 && (q->post_sd_deg > kPostSdFlagDeg || q->post_sd_m > kPostSdFlagM)) {
				q->flagged = true;
				note(q, "known to %.2f deg / %.1f mm only", q->post_sd_deg, q->post_sd_m * 1e3);
			}
		}
		*out = pose_from_iso(T);
		deviation(T, T_prior, &q->prior_dev_deg, &q->prior_dev_m);
		if (rc == 0 && mp.on && d.ok) {
			q->data_pose = pose_from_iso(without_prior(T, T_prior, info, mp));
			data_pose_set = true;
		}
		return finish(rc);
	} catch (const std::bad_alloc &) {
		note(q, "out of memory");
		return finish(-EIO);
	} catch (const std::exception &e) {
		note(q, "failed: %s", e.what());
		return finish(-EIO);
	} catch (...) {
		note(q, "failed");
		return finish(-EIO);
	}
}

/* rig.cpp - the whole scan as one mechanism: the kinematic adjustment
 * (vis_adjust_rig, vision.h).
 *
 * A turntable scan is one axis (direction a, point p nearest the camera
 * centre, both in camera coordinates and the same in every frame: the
 * camera turns with the table), N true angles phi_i and, per stop, a small
 * deviation D_i from the ideal turn (wobble, play):
 *     pose_i = Turn(a, p, phi_i) D_i,   pose_0 = identity, phi_0 = 0.
 * The unknowns are the poses themselves (6 each), the angles (1 each) and
 * the axis (a: 2 on the sphere, p: 2 across a); the residuals are
 *   - every registered pair (i, j): x = log(pose_i^-1 pose_j Z_ij^-1),
 *     weighed by the pair's data information (x^T Lambda x) under Cauchy's
 *     kernel, so that one bad pair is down-weighted, not spread;
 *   - each stop's deviation log(Turn(phi_i)^-1 pose_i) against the wobble
 *     the rig allows;
 *   - each angle against the commanded one (noise, backlash);
 *   - the axis against the calibration given, or, without one, against the
 *     camera's y axis by as much as an uncalibrated rig may be off.
 * The directions a pair's surfaces leave free are thereby fixed by the
 * other pairs through the shared axis, and a full turn closes inside the
 * model. Gauss-Newton with Levenberg damping on the dense normal equations
 * (7 N unknowns: 165 for 24 stops, a millisecond a solve); the Jacobians
 * by central differences per residual block (each touches at most 12
 * unknowns). The covariance is the inverse of the final normal matrix. */
#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Eigenvalues>

#include "tofmosaic/vision/vision.h"
#include "vision/lie.h"

namespace {

using tm_lie::Pose;
using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using MatX = Eigen::MatrixXd;
using VecX = Eigen::VectorXd;

const double kDeg = M_PI / 180.0;
/* Cauchy's scale on an edge's chi-square (6 degrees of freedom): a pair
 * whose misfit is this far beyond its own information counts half. */
const double kCauchyC2 = 25.0;
const int kMaxIterations = 30;

struct State {
	Vec3 a = Vec3::UnitY(), p = Vec3::Zero();
	std::vector<double> phi;   /* [rad], phi[0] = 0 */
	std::vector<Pose> T;       /* T[0] = identity */
};

void basis(const Vec3 &a, Vec3 *b1, Vec3 *b2)
{
	Vec3 helper = std::fabs(a.x()) < 0.9 ? Vec3::UnitX() : Vec3::UnitY();
	*b1 = a.cross(helper).normalized();
	*b2 = a.cross(*b1).normalized();
}

Vec6 log6(const Pose &D)
{
	Vec6 x;
	x.head<3>() = tm_lie::log_so3(D.R);
	x.tail<3>() = D.t;
	return x;
}

/* T <- exp(d) T, the ICP's left perturbation */
Pose left(const Vec6 &d, const Pose &T)
{
	Pose E;
	E.R = tm_lie::exp_so3(d.head<3>());
	E.t = d.tail<3>();
	return tm_lie::compose(E, T);
}

/* Which unknowns a state moves: rig at 0..3, frame i (>= 1) at 4 + 7 (i-1):
 * its pose (6), then its angle. */
inline int pose_ix(int i) { return 4 + 7 * (i - 1); }
inline int angle_ix(int i) { return 4 + 7 * (i - 1) + 6; }

/* The state moved by dx along the unknowns, with the rig's basis b1, b2. */
State moved(const State &s, const VecX &dx, const Vec3 &b1, const Vec3 &b2)
{
	State r = s;
	r.a = (s.a + dx[0] * b1 + dx[1] * b2).normalized();
	Vec3 p = s.p + dx[2] * b1 + dx[3] * b2;
	r.p = p - p.dot(r.a) * r.a;
	for (size_t i = 1; i < s.T.size(); i++) {
		r.T[i] = left(dx.segment<6>(pose_ix((int)i)), s.T[i]);
		r.phi[i] = s.phi[i] + dx[angle_ix((int)i)];
	}
	return r;
}

struct Problem {
	int n = 0;
	const vis_rig_edge *edges = nullptr;
	int nedges = 0;
	std::vector<Pose> Z;
	std::vector<Mat6> L;          /* each edge's information */
	std::vector<double> cmd;      /* commanded angle about frame 0's [rad] */
	double scale = 1.0;           /* angle scale of the prior */
	double sd_phi = 0;            /* [rad] of an angle about the commanded one */
	double sd_wr = 0, sd_wt = 0;  /* of a stop's deviation */
	Vec3 a0 = Vec3::UnitY(), p0 = Vec3::Zero();
	double sd_a = 0, sd_p = 0;
	bool robust = false;          /* Cauchy's kernel on the edges (else least squares) */
};

/* Unknown v of s moved by h, in the scratch copy t (equal to s elsewhere),
 * and put back. */
void nudge(State &t, const State &s, int v, double h, const Vec3 &b1, const Vec3 &b2)
{
	if (v < 4) {
		Vec3 da = Vec3::Zero(), dp = Vec3::Zero();
		if (v == 0)
			da = h * b1;
		else if (v == 1)
			da = h * b2;
		else
			dp = (v == 2 ? b1 : b2) * h;
		t.a = (s.a + da).normalized();
		Vec3 p = s.p + dp;
		t.p = p - p.dot(t.a) * t.a;
		return;
	}
	const int i = (v - 4) / 7 + 1, k = (v - 4) % 7;
	if (k == 6) {
		t.phi[(size_t)i] = s.phi[(size_t)i] + h;
	} else {
		Vec6 d = Vec6::Zero();
		d[k] = h;
		t.T[(size_t)i] = left(d, s.T[(size_t)i]);
	}
}

void restore(State &t, const State &s, int v)
{
	if (v < 4) {
		t.a = s.a;
		t.p = s.p;
		return;
	}
	const int i = (v - 4) / 7 + 1;
	t.phi[(size_t)i] = s.phi[(size_t)i];
	t.T[(size_t)i] = s.T[(size_t)i];
}

/* One residual block's contribution, by central differences over the
 * unknowns it touches: H += w J^T W J, g += w J^T W r. t: a scratch copy
 * of s. */
template <typename F>
void add_block(const State &s, State &t, const Vec3 &b1, const Vec3 &b2, const std::vector<int> &vars,
	       const MatX &W, double w, F resid, MatX &H, VecX &g)
{
	const VecX r0 = resid(s);
	const int m = (int)r0.size(), k = (int)vars.size();
	MatX J(m, k);
	const double h = 1e-6;
	for (int c = 0; c < k; c++) {
		const int v = vars[(size_t)c];
		nudge(t, s, v, h, b1, b2);
		VecX rp = resid(t);
		nudge(t, s, v, -h, b1, b2);
		VecX rm = resid(t);
		restore(t, s, v);
		J.col(c) = (rp - rm) / (2 * h);
	}
	const MatX JW = J.transpose() * W * w;
	const MatX Hb = JW * J;
	const VecX gb = JW * r0;
	for (int a = 0; a < k; a++) {
		g[vars[(size_t)a]] += gb[a];
		for (int b = 0; b < k; b++)
			H(vars[(size_t)a], vars[(size_t)b]) += Hb(a, b);
	}
}

VecX edge_resid(const Problem &pb, const State &s, int e)
{
	const vis_rig_edge &E = pb.edges[e];
	Pose P = tm_lie::compose(tm_lie::inverse(s.T[(size_t)E.from]), s.T[(size_t)E.to]);
	return log6(tm_lie::compose(P, tm_lie::inverse(pb.Z[(size_t)e])));
}

/* A stop's deviation from the ideal turn, log(Turn(phi_i)^-1 pose_i),
 * whitened: across the axis and in
 * translation by the wobble the rig allows; about the axis it must be
 * nothing (the turn is the angle's: were it the deviation's too, the two
 * would trade, and the angle would drift to its prior). */
constexpr double kAboutAxisShare = 1e-3;

VecX dev_raw(const State &s, int i)
{
	Pose M = tm_lie::about_line(s.a, s.p, s.phi[(size_t)i]);
	return log6(tm_lie::compose(tm_lie::inverse(M), s.T[(size_t)i]));
}

VecX dev_resid(const Problem &pb, const State &s, int i)
{
	VecX d = dev_raw(s, i), r(7);
	const Vec3 w = d.head<3>();
	const double along = w.dot(s.a);
	r.head<3>() = (w - along * s.a) / pb.sd_wr;
	r[3] = along / (kAboutAxisShare * pb.sd_wr);
	r.tail<3>() = d.tail<3>() / pb.sd_wt;
	return r;
}

VecX rig_resid(const Problem &pb, const State &s, const Vec3 &c1, const Vec3 &c2)
{
	VecX r(5);
	Vec3 da = s.a - pb.a0;
	r[0] = c1.dot(da);
	r[1] = c2.dot(da);
	r.tail<3>() = s.p - pb.p0;
	return r;
}

double edge_chi2(const Problem &pb, const State &s, int e)
{
	VecX x = edge_resid(pb, s, e);
	return x.dot(pb.L[(size_t)e] * x);
}

double cauchy_w(double chi2)
{
	return 1.0 / (1.0 + chi2 / kCauchyC2);
}

double edge_w(const Problem &pb, double chi2)
{
	return pb.robust ? cauchy_w(chi2) : 1.0;
}

double edge_cost(const Problem &pb, double chi2)
{
	return pb.robust ? kCauchyC2 * std::log1p(chi2 / kCauchyC2) : chi2;
}

/* The robust cost with the weights each edge has at this state. */
double cost(const Problem &pb, const State &s, const Vec3 &c1, const Vec3 &c2)
{
	double c = 0;
	for (int e = 0; e < pb.nedges; e++)
		c += edge_cost(pb, edge_chi2(pb, s, e));
	for (int i = 1; i < pb.n; i++) {
		c += dev_resid(pb, s, i).squaredNorm();
		double da = s.phi[(size_t)i] - pb.scale * pb.cmd[(size_t)i];
		c += da * da / (pb.sd_phi * pb.sd_phi);
	}
	VecX rr = rig_resid(pb, s, c1, c2);
	c += rr.head<2>().squaredNorm() / (pb.sd_a * pb.sd_a) + rr.tail<3>().squaredNorm() / (pb.sd_p * pb.sd_p);
	return c;
}

void normal_equations(const Problem &pb, const State &s, const Vec3 &c1, const Vec3 &c2, MatX &H, VecX &g)
{
	const int N = (int)g.size();
	H.setZero(N, N);
	g.setZero(N);
	Vec3 b1, b2;
	basis(s.a, &b1, &b2);
	State t = s;
	for (int e = 0; e < pb.nedges; e++) {
		const vis_rig_edge &E = pb.edges[e];
		std::vector<int> vars;
		for (int f : { E.from, E.to })
			if (f > 0)
				for (int k = 0; k < 6; k++)
					vars.push_back(pose_ix(f) + k);
		if (vars.empty())
			continue;
		const double w = edge_w(pb, edge_chi2(pb, s, e));
		add_block(s, t, b1, b2, vars, pb.L[(size_t)e], w, [&](const State &x) { return edge_resid(pb, x, e); }, H, g);
	}
	const MatX Wd = MatX::Identity(7, 7);
	for (int i = 1; i < pb.n; i++) {
		std::vector<int> vars = { 0, 1, 2, 3 };
		for (int k = 0; k < 7; k++)
			vars.push_back(pose_ix(i) + k);
		add_block(s, t, b1, b2, vars, Wd, 1.0, [&](const State &x) { return dev_resid(pb, x, i); }, H, g);
		/* the angle's prior: linear, by hand */
		const int ai = angle_ix(i);
		const double wa = 1.0 / (pb.sd_phi * pb.sd_phi);
		H(ai, ai) += wa;
		g[ai] += wa * (s.phi[(size_t)i] - pb.scale * pb.cmd[(size_t)i]);
	}
	MatX Wr = MatX::Zero(5, 5);
	Wr.diagonal() << 1 / (pb.sd_a * pb.sd_a), 1 / (pb.sd_a * pb.sd_a), 1 / (pb.sd_p * pb.sd_p),
		1 / (pb.sd_p * pb.sd_p), 1 / (pb.sd_p * pb.sd_p);
	add_block(s, t, b1, b2, { 0, 1, 2, 3 }, Wr, 1.0, [&](const State &x) { return rig_resid(pb, x, c1, c2); }, H, g);
}

void misfit(const Problem &pb, const State &s, double *worst_deg, double *worst_m, double *rms_deg, double *rms_m)
{
	double wd = 0, wm = 0, sd = 0, sm = 0;
	for (int e = 0; e < pb.nedges; e++) {
		VecX x = edge_resid(pb, s, e);
		double d = x.head<3>().norm() / kDeg, m = x.tail<3>().norm();
		wd = std::max(wd, d);
		wm = std::max(wm, m);
		sd += d * d;
		sm += m * m;
	}
	*worst_deg = wd;
	*worst_m = wm;
	if (rms_deg)
		*rms_deg = pb.nedges ? std::sqrt(sd / pb.nedges) : 0;
	if (rms_m)
		*rms_m = pb.nedges ? std::sqrt(sm / pb.nedges) : 0;
}

double largest_sd(const Mat3 &C)
{
	Eigen::SelfAdjointEigenSolver<Mat3> es(0.5 * (C + C.transpose()));
	return std::sqrt(std::max(0.0, es.eigenvalues()(2)));
}

int adjust(struct tm_pose *poses, const double *angles_deg, int n, const struct vis_rig_edge *edges, int nedges,
	   const struct vis_turntable *calib, struct vis_rig_report *rep, struct vis_rig_frame *frames,
	   double *edge_chi2_out)
{
	auto t0 = std::chrono::steady_clock::now();
	if (!poses || !angles_deg || n < 2 || (nedges > 0 && !edges) || nedges < 1)
		return -EINVAL;
	Problem pb;
	pb.n = n;
	pb.edges = edges;
	pb.nedges = nedges;
	State s;
	s.T.resize((size_t)n);
	s.phi.assign((size_t)n, 0.0);
	std::vector<bool> reached((size_t)n, false);
	reached[0] = true;
	for (int i = 0; i < n; i++) {
		if (!std::isfinite(angles_deg[i]) || !tm_lie::from_c(poses[i], &s.T[(size_t)i]))
			return -EINVAL;
		pb.cmd.push_back((angles_deg[i] - angles_deg[0]) * kDeg);
	}
	s.T[0] = Pose();
	for (int e = 0; e < nedges; e++) {
		const vis_rig_edge &E = edges[e];
		Pose Z;
		if (E.from < 0 || E.from >= n || E.to < 0 || E.to >= n || E.from == E.to || !tm_lie::from_c(E.rel, &Z))
			return -EINVAL;
		Mat6 L = Eigen::Map<const Eigen::Matrix<double, 6, 6, Eigen::RowMajor>>(E.info);
		if (!L.allFinite())
			return -EINVAL;
		pb.Z.push_back(Z);
		pb.L.push_back(0.5 * (L + L.transpose()));
		reached[(size_t)E.from] = reached[(size_t)E.to] = true;
	}
	/* every frame needs a pair: the rig alone would place it, unverified */
	for (int i = 0; i < n; i++)
		if (!reached[(size_t)i])
			return -EINVAL;

	const bool cal = calib && calib->valid;
	if (cal) {
		pb.a0 = Vec3(calib->axis[0], calib->axis[1], calib->axis[2]);
		pb.p0 = Vec3(calib->point[0], calib->point[1], calib->point[2]);
		if (!pb.a0.allFinite() || !pb.p0.allFinite() || !(pb.a0.norm() > 1e-9))
			return -EINVAL;
		pb.a0.normalize();
		pb.scale = std::isfinite(calib->angle_scale) && calib->angle_scale > 0 ? calib->angle_scale : 1.0;
	}
	auto pick = [&](double v, double fallback) { return cal && v > 0 && std::isfinite(v) ? v : fallback; };
	pb.sd_a = pick(calib ? calib->sd_axis_deg : 0, cal ? VIS_CALIB_SD_AXIS_DEG : VIS_RIG_TILT_DEG) * kDeg;
	pb.sd_p = pick(calib ? calib->sd_point_m : 0, cal ? VIS_CALIB_SD_POINT_M : VIS_RIG_LEVER_M);
	/* a stop's angle and deviation: sqrt(2) looser than the per-stop
	 * figures (the calibration's, or the floors). Exactly per stop was
	 * tried and was no better on the tuned family (the 8 x 10 deg
	 * uncalibrated scan 0.012 -> 0.026 deg a pair, the full turns a few
	 * thousandths better): the looser deviations let a short scan's pairs
	 * keep what their data say when its axis is known badly. */
	pb.sd_phi = std::sqrt(2.0) * pick(calib ? calib->sd_angle_deg : 0, VIS_RIG_ANGLE_DEG) * kDeg;
	pb.sd_wr = std::sqrt(2.0) * std::max(VIS_RIG_WOBBLE_DEG, pick(calib ? calib->sd_wobble_deg : 0, 0)) * kDeg;
	pb.sd_wt = std::sqrt(2.0) * std::max(VIS_RIG_WOBBLE_M, pick(calib ? calib->sd_wobble_m : 0, 0));
	Vec3 c1, c2;
	basis(pb.a0, &c1, &c2);

	/* the start: the rig's prior, each angle the given pose's turn about it */
	s.a = pb.a0;
	s.p = pb.p0 - pb.p0.dot(s.a) * s.a;
	for (int i = 1; i < n; i++) {
		double phi = tm_lie::log_so3(s.T[(size_t)i].R).dot(s.a);
		/* beyond pi the logarithm wraps: keep the commanded turn's side */
		phi += 2 * M_PI * std::round((pb.scale * pb.cmd[(size_t)i] - phi) / (2 * M_PI));
		s.phi[(size_t)i] = phi;
	}
	vis_rig_report r;
	std::memset(&r, 0, sizeof(r));
	misfit(pb, s, &r.before_deg, &r.before_m, nullptr, nullptr);

	const int N = 4 + 7 * (n - 1);
	MatX H(N, N);
	VecX g(N);
	int it = 0;
	/* least squares first, from wherever the chain left the poses, then
	 * Cauchy's kernel from there: started robust from far off, every
	 * edge looks like an outlier and a wrong one can hold its frames */
	for (int phase = 0; phase < 2; phase++) {
	pb.robust = phase == 1;
	double c = cost(pb, s, c1, c2), lambda = 1e-6;
	for (int pit = 0; pit < kMaxIterations; pit++, it++) {
		normal_equations(pb, s, c1, c2, H, g);
		Vec3 b1, b2;
		basis(s.a, &b1, &b2);
		bool accepted = false, done = false;
		for (int tries = 0; tries < 12 && !accepted; tries++) {
			MatX A = H;
			A.diagonal() += lambda * H.diagonal().cwiseMax(1e-9);
			VecX dx = A.ldlt().solve(-g);
			if (!dx.allFinite())
				return -EINVAL;
			State s2 = moved(s, dx, b1, b2);
			double c2n = cost(pb, s2, c1, c2);
			if (c2n <= c) {
				accepted = true;
				done = dx.cwiseAbs().maxCoeff() < 1e-10 || c - c2n <= 1e-12 * std::max(1.0, c);
				s = s2;
				c = c2n;
				lambda = std::max(lambda * 0.1, 1e-12);
			} else {
				lambda *= 10;
			}
		}
		if (!accepted || done) {
			it++;
			break;
		}
	}
	}
	/* the covariance at the solution, with the weights it ends with */
	normal_equations(pb, s, c1, c2, H, g);
	Eigen::LDLT<MatX> ldlt(H);
	if (ldlt.info() != Eigen::Success)
		return -EINVAL;
	MatX C = ldlt.solve(MatX::Identity(N, N));
	if (!C.allFinite())
		return -EINVAL;

	/* the fit as a calibration */
	vis_turntable &rig = r.rig;
	rig.valid = true;
	for (int k = 0; k < 3; k++) {
		rig.axis[k] = s.a[k];
		rig.point[k] = s.p[k];
	}
	rig.sd_axis_deg = std::sqrt(std::max(0.0, std::max(C(0, 0), C(1, 1)))) / kDeg;
	rig.sd_point_m = std::sqrt(std::max(0.0, std::max(C(2, 2), C(3, 3))));
	double scc = 0, spc = 0, sdr = 0, sdt = 0;
	for (int i = 1; i < n; i++) {
		scc += pb.cmd[(size_t)i] * pb.cmd[(size_t)i];
		spc += s.phi[(size_t)i] * pb.cmd[(size_t)i];
		VecX d = dev_raw(s, i);
		sdr += d.head<3>().squaredNorm();
		sdt += d.tail<3>().squaredNorm();
	}
	/* the gearing, only from a span that shows it over the angle noise */
	double span = 0;
	for (int i = 0; i < n; i++)
		span = std::max(span, std::fabs(pb.cmd[(size_t)i]));
	rig.angle_scale = span >= 90 * kDeg && scc > 0 ? spc / scc : pb.scale;
	double sa = 0, mean = 0;
	for (int i = 1; i < n; i++)
		mean += s.phi[(size_t)i] - rig.angle_scale * pb.cmd[(size_t)i];
	mean /= std::max(1, n - 1);
	for (int i = 1; i < n; i++) {
		double d = s.phi[(size_t)i] - rig.angle_scale * pb.cmd[(size_t)i] - mean;
		sa += d * d;
	}
	rig.sd_angle_deg = n > 2 ? std::sqrt(sa / (n - 2)) / kDeg : 0;
	rig.sd_wobble_deg = n > 1 ? std::sqrt(sdr / (3.0 * (n - 1))) / kDeg : 0;
	rig.sd_wobble_m = n > 1 ? std::sqrt(sdt / (3.0 * (n - 1))) : 0;
	rig.rms_deg = rig.sd_wobble_deg;
	rig.rms_m = rig.sd_wobble_m;
	rig.poses = n;
	rig.scans = 1;

	std::vector<double> chi2((size_t)nedges);
	for (int e = 0; e < nedges; e++) {
		chi2[(size_t)e] = edge_chi2(pb, s, e);
		if (edge_chi2_out)
			edge_chi2_out[e] = chi2[(size_t)e];
		if (cauchy_w(chi2[(size_t)e]) < 0.5)
			r.outliers++;
	}
	if (frames) {
		for (int i = 0; i < n; i++) {
			vis_rig_frame &f = frames[i];
			std::memset(&f, 0, sizeof(f));
			f.angle_deg = s.phi[(size_t)i] / kDeg;
			if (i > 0) {
				const int b = pose_ix(i);
				f.sd_deg = largest_sd(C.block<3, 3>(b, b)) / kDeg;
				f.sd_m = largest_sd(C.block<3, 3>(b + 3, b + 3));
				VecX d = dev_raw(s, i);
				f.dev_deg = d.head<3>().norm() / kDeg;
				f.dev_m = d.tail<3>().norm();
			}
		}
		for (int e = 0; e < nedges; e++) {
			const double x2 = chi2[(size_t)e];
			for (int fi : { edges[e].from, edges[e].to }) {
				vis_rig_frame &f = frames[fi];
				f.worst_chi2 = std::max(f.worst_chi2, x2);
				if (cauchy_w(x2) < 0.5)
					f.outlier = true;
			}
		}
	}
	misfit(pb, s, &r.after_deg, &r.after_m, &r.rms_deg, &r.rms_m);
	r.iterations = it;
	for (int i = 0; i < n; i++)
		tm_lie::to_c(s.T[(size_t)i], &poses[i]);
	r.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
	if (rep)
		*rep = r;
	return 0;
}

} // namespace

extern "C" int vis_adjust_rig(struct tm_pose *poses, const double *angles_deg, int n, const struct vis_rig_edge *edges,
			      int nedges, const struct vis_turntable *calib, struct vis_rig_report *rep,
			      struct vis_rig_frame *frames, double *edge_chi2)
{
	if (!poses || n < 2)
		return -EINVAL;
	try {
		std::vector<tm_pose> copy(poses, poses + n);
		int rc = adjust(copy.data(), angles_deg, n, edges, nedges, calib, rep, frames, edge_chi2);
		if (rc == 0)
			std::copy(copy.begin(), copy.end(), poses);
		return rc;
	} catch (...) {
		return -EIO;
	}
}

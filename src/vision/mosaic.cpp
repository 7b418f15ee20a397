// mosaic.cpp - the panoramic depth mosaic (include/tofmosaic/mosaic.h says
// what it makes; this file says how).
//
// 1. Lens: every camera pixel's undistorted ray (Newton on the OpenCV
//    model), its illumination falloff and its border taper, once per call.
// 2. Axis and centre: the calibration, else a rotation axis fitted to the
//    poses (the relative rotations' axes, averaged; the point from
//    t_i = (I - R_i) p in least squares), else the reference camera's y.
// 3. Pass 1 over the frames: every valid pixel a vertex in the mosaic basis,
//    triangles between neighbours that are no depth edge; the extent is
//    what those triangles' vertices cover (an azimuth histogram finds the
//    largest empty gap, or that there is none: a full turn).
// 4. Pass 2: each frame's triangles rasterised into its own window of the
//    grid (the exact ray-plane hit, nearest per frame), the hits kept.
// 5. Fusion per pixel (consensus, weighted mean), exposure gains from the
//    agreeing overlaps, then the amplitude.
// Single-threaded; every buffer is sized by the frames, not by the scene.
#include <algorithm>
#include <cerrno>
#include <cstdarg>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <limits>
#include <memory>
#include <new>
#include <vector>

#include <Eigen/Dense>

#include "tofmosaic/mosaic.h"

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kTwoPi = 2.0 * kPi;
constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr int kHistBins = 4096;          // azimuth histogram for the extent
constexpr double kPlanarMaxDeg = 75.0;   // planar: clipped this far off frame 0's axis
constexpr double kCylMaxDeg = 80.0;      // cylindrical: slopes beyond tan(80 deg) are dropped
constexpr double kSphMaxDeg = 89.0;
constexpr int kMaxTriPx = 48;            // a triangle wider than this in the mosaic is not a surface
constexpr double kMinAxisAngle = 0.5 * kPi / 180.0;  // rotations smaller than this say nothing of the axis
constexpr double kAxisFitMaxRms = 0.05;  // [m] poses further off one rotation axis than this: not a turntable
constexpr int kMaxGainFrames = 512;      // exposure gains are estimated for scans up to this many frames

double now_ms()
{
	timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

// wrap into [-pi, pi)
inline double wrap_pi(double a)
{
	a = std::fmod(a + kPi, kTwoPi);
	if (a < 0)
		a += kTwoPi;
	return a - kPi;
}

// wrap into [0, 2 pi)
inline double wrap_2pi(double a)
{
	a = std::fmod(a, kTwoPi);
	if (a < 0)
		a += kTwoPi;
	return a >= kTwoPi ? 0.0 : a;
}

void seterr(char *err, size_t errlen, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
void seterr(char *err, size_t errlen, const char *fmt, ...)
{
	if (!err || !errlen)
		return;
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(err, errlen, fmt, ap);
	va_end(ap);
}

// --- the lens --------------------------------------------------------------

struct Lens {
	int w = 0, h = 0;
	std::vector<float> xn, yn;   // undistorted normalised coordinates X/Z, Y/Z
	std::vector<float> fall;     // falloff to divide amplitudes by
	std::vector<float> feather;  // border taper of the weights
	std::vector<uint8_t> ok;     // the model inverts here
};

void distort(const tm_intrinsics &in, double x, double y, double &xd, double &yd, double J[4])
{
	const double k1 = in.dist[0], k2 = in.dist[1], p1 = in.dist[2], p2 = in.dist[3], k3 = in.dist[4];
	double r2 = x * x + y * y;
	double rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3));
	double drad = k1 + r2 * (2 * k2 + 3 * k3 * r2);   // d rad / d r2
	xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
	yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
	J[0] = rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x;
	J[1] = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y;
	J[2] = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y;
	J[3] = rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x;
}

// Newton from the distorted point; false where the model folds over.
bool undistort(const tm_intrinsics &in, double u, double v, double &x, double &y)
{
	const double xd = (u - in.cx) / in.fx, yd = (v - in.cy) / in.fy;
	x = xd;
	y = yd;
	for (int it = 0; it < 50; it++) {
		double fx, fy, J[4];
		distort(in, x, y, fx, fy, J);
		double ex = fx - xd, ey = fy - yd;
		if (ex * ex + ey * ey < 1e-24)
			break;
		double det = J[0] * J[3] - J[1] * J[2];
		if (!(det > 1e-6))
			return false;
		x -= (J[3] * ex - J[1] * ey) / det;
		y -= (-J[2] * ex + J[0] * ey) / det;
	}
	double fx, fy, J[4];
	distort(in, x, y, fx, fy, J);
	return std::isfinite(x) && std::isfinite(y) && std::hypot(fx - xd, fy - yd) < 1e-9 &&
	       J[0] * J[3] - J[1] * J[2] > 1e-6;
}

void build_lens(const tm_intrinsics &in, const mosaic_params &p, Lens &L)
{
	L.w = in.width;
	L.h = in.height;
	size_t n = (size_t)L.w * (size_t)L.h;
	L.xn.assign(n, 0);
	L.yn.assign(n, 0);
	L.fall.assign(n, 1);
	L.feather.assign(n, 1);
	L.ok.assign(n, 0);
	for (int y = 0; y < L.h; y++)
		for (int x = 0; x < L.w; x++) {
			size_t i = (size_t)y * (size_t)L.w + (size_t)x;
			double xu, yu;
			if (!undistort(in, x, y, xu, yu))
				continue;
			L.ok[i] = 1;
			L.xn[i] = (float)xu;
			L.yn[i] = (float)yu;
			double cosang = 1.0 / std::sqrt(1 + xu * xu + yu * yu);
			L.fall[i] = p.falloff_power > 0 ? (float)std::pow(cosang, p.falloff_power) : 1.0f;
			if (p.feather_px > 0) {
				int d = std::min(std::min(x, L.w - 1 - x), std::min(y, L.h - 1 - y));
				L.feather[i] = (float)std::min(1.0, (1.0 + d) / p.feather_px);
			}
		}
}

// --- poses, axis, basis ------------------------------------------------------

using Mat3 = Eigen::Matrix3d;
using Vec3 = Eigen::Vector3d;

bool pose_ok(const tm_pose &ps, Mat3 &R, Vec3 &t)
{
	double qn = 0;
	for (int k = 0; k < 4; k++) {
		if (!std::isfinite(ps.q[k]))
			return false;
		qn += ps.q[k] * ps.q[k];
	}
	for (int k = 0; k < 3; k++)
		if (!std::isfinite(ps.t[k]) || std::fabs(ps.t[k]) > 1e4)
			return false;
	if (std::fabs(std::sqrt(qn) - 1.0) > 1e-2)
		return false;
	Eigen::Quaterniond q(ps.q[3], ps.q[0], ps.q[1], ps.q[2]);
	q.normalize();
	R = q.toRotationMatrix();
	t = Vec3(ps.t[0], ps.t[1], ps.t[2]);
	return true;
}

struct Axis {
	Vec3 dir, point;
	mosaic_axis_source source;
	double rms = 0;
};

// The axis the frames turned about. poses: the used frames' (R, t).
Axis fit_axis(const std::vector<Mat3> &R, const std::vector<Vec3> &t, const mosaic_params &p)
{
	Axis a;
	if (p.turntable.valid) {
		Vec3 d(p.turntable.axis[0], p.turntable.axis[1], p.turntable.axis[2]);
		if (d.allFinite() && d.norm() > 1e-9) {
			a.dir = d.normalized();
			a.point = Vec3(p.turntable.point[0], p.turntable.point[1], p.turntable.point[2]);
			if (!a.point.allFinite())
				a.point.setZero();
			a.source = MOSAIC_AXIS_CALIBRATION;
			if (a.dir.y() < 0)
				a.dir = -a.dir;
			return a;
		}
	}
	a.dir = Vec3(0, 1, 0);
	a.point.setZero();
	a.source = MOSAIC_AXIS_CAMERA_Y;

	// every rotation's axis, pointing along the reference camera's +y,
	// weighted by its angle (small rotations have noisy axes)
	Vec3 sum = Vec3::Zero();
	int nrot = 0;
	for (size_t i = 0; i < R.size(); i++) {
		Eigen::AngleAxisd aa(R[i]);
		if (!(aa.angle() > kMinAxisAngle))
			continue;
		Vec3 ax = aa.axis();
		if (ax.y() < 0)
			ax = -ax;
		sum += aa.angle() * ax;
		nrot++;
	}
	if (nrot == 0 || sum.norm() < 1e-9)
		return a;
	Vec3 dir = sum.normalized();
	// the point: t_i = (I - R_i) p for a rotation about an axis through p;
	// its component along the axis is fixed by a small pull to p . dir = 0
	Mat3 M = 1e-9 * dir * dir.transpose();
	Vec3 rhs = Vec3::Zero();
	for (size_t i = 0; i < R.size(); i++) {
		Mat3 A = Mat3::Identity() - R[i];
		M += A.transpose() * A;
		rhs += A.transpose() * t[i];
	}
	Eigen::SelfAdjointEigenSolver<Mat3> es(M);
	if (es.info() != Eigen::Success || es.eigenvalues()(1) < 1e-5)  // two directions must be seen
		return a;
	Vec3 pt = M.ldlt().solve(rhs);
	pt -= pt.dot(dir) * dir;
	double ss = 0;
	for (size_t i = 0; i < R.size(); i++) {
		Vec3 res = t[i] - (Mat3::Identity() - R[i]) * pt;
		res -= res.dot(dir) * dir;   // height changes are not the axis's fault
		ss += res.squaredNorm();
	}
	double rms = std::sqrt(ss / (double)R.size());
	if (!pt.allFinite() || !(rms < kAxisFitMaxRms))
		return a;
	a.dir = dir;
	a.point = pt;
	a.source = MOSAIC_AXIS_POSES;
	a.rms = rms;
	return a;
}

// --- per-frame vertices ------------------------------------------------------

struct Grid {
	mosaic_projection proj;
	int W = 0, H = 0;
	bool full = false;
	double u0 = 0, du = 0, v0 = 0, dv = 0;
	double theta_mid = 0;             // partial cylindrical/spherical: azimuth of the middle column
	std::vector<float> cs, cc;        // per column: sin, cos (planar: x)
	std::vector<float> rh, rn;        // per row: h / sin(phi) / y, and |D| / cos(phi)
};

struct Used {
	int input;                        // position in in[]
	const tm_frame *f;
	Mat3 A;                           // camera -> mosaic basis
	Vec3 b;                           // camera centre in the mosaic basis
	double theta_axis = 0;            // azimuth of the frame's optical axis
};

struct Verts {
	std::vector<float> qx, qy, qz;    // mosaic basis, relative to the centre
	std::vector<float> n1, n2;        // native coordinates (theta, h | theta, phi | x/z, y/z)
	std::vector<float> z;             // camera z-depth [m], 0 = invalid
	std::vector<float> sig, amp;
	std::vector<uint8_t> tri;         // per quad (x, y): bit 0 (a b c), bit 1 (b d c)
	std::vector<uint8_t> used;        // vertex of at least one triangle
};

struct Ctx {
	const tm_intrinsics *in;
	const mosaic_params *p;
	Lens lens;
	Mat3 B;                           // rows: right, down, forward (reference -> mosaic basis)
	Vec3 c;                           // centre, reference frame
	Mat3 Rbasis;                      // planar: identity; else B
};

// The vertices of one frame; returns how many triangles survived.
long frame_vertices(const Ctx &C, const Used &u, Verts &V)
{
	const tm_frame *f = u.f;
	const int w = C.lens.w, h = C.lens.h;
	const size_t n = (size_t)w * (size_t)h;
	V.qx.resize(n);
	V.qy.resize(n);
	V.qz.resize(n);
	V.n1.resize(n);
	V.n2.resize(n);
	V.z.resize(n);
	V.sig.resize(n);
	V.amp.resize(n);
	V.tri.assign(n, 0);
	V.used.assign(n, 0);
	const mosaic_params &p = *C.p;
	const float A[9] = { (float)u.A(0, 0), (float)u.A(0, 1), (float)u.A(0, 2), (float)u.A(1, 0), (float)u.A(1, 1),
			     (float)u.A(1, 2), (float)u.A(2, 0), (float)u.A(2, 1), (float)u.A(2, 2) };
	const float b[3] = { (float)u.b(0), (float)u.b(1), (float)u.b(2) };
	const float hmax = (float)std::tan(kCylMaxDeg * kPi / 180.0);
	const float pmax = (float)std::tan(kPlanarMaxDeg * kPi / 180.0) * 1.2f;  // margin: clipped later
	const float sphmax = (float)(kSphMaxDeg * kPi / 180.0);
	const float minconf = (float)p.min_confidence;
	const float sfloor = (float)p.sigma_floor_m;
	for (size_t i = 0; i < n; i++) {
		V.z[i] = 0;
		uint16_t d = f->depth[i];
		uint16_t a = f->amplitude[i];
		uint16_t cf = f->confidence ? f->confidence[i] : 0xffff;
		if (!d || (a & TM_AMP_SATURATED) || cf < minconf || !C.lens.ok[i])
			continue;
		float z = d * 1e-3f;
		float X = z * C.lens.xn[i], Y = z * C.lens.yn[i];
		float qx = A[0] * X + A[1] * Y + A[2] * z + b[0];
		float qy = A[3] * X + A[4] * Y + A[5] * z + b[1];
		float qz = A[6] * X + A[7] * Y + A[8] * z + b[2];
		float n1, n2;
		if (C.p->projection == MOSAIC_PLANAR) {
			float r = std::sqrt(qx * qx + qy * qy + qz * qz);
			if (!(qz > 0.05f * r))
				continue;
			n1 = qx / qz;
			n2 = qy / qz;
			if (std::fabs(n1) > pmax || std::fabs(n2) > pmax)
				continue;
		} else {
			float rho = std::sqrt(qx * qx + qz * qz);
			if (!(rho > 1e-4f))
				continue;
			n1 = std::atan2(qx, qz);
			if (C.p->projection == MOSAIC_CYLINDRICAL) {
				n2 = qy / rho;
				if (std::fabs(n2) > hmax)
					continue;
			} else {
				n2 = std::atan2(qy, rho);
				if (std::fabs(n2) > sphmax)
					continue;
			}
		}
		V.qx[i] = qx;
		V.qy[i] = qy;
		V.qz[i] = qz;
		V.n1[i] = n1;
		V.n2[i] = n2;
		V.z[i] = z;
		// the confidence as the SR4000 (and the simulator) define it: one
		// half where sigma = 5 cm, 0xFFFF / (1 + (sigma / 5 cm)^2)
		float s = cf >= 65535 ? 0.0f : 0.05f * std::sqrt(65535.0f / std::max<float>(cf, 1.0f) - 1.0f);
		V.sig[i] = std::max(s, sfloor);
		V.amp[i] = (float)(a & 0x7fff) / C.lens.fall[i];
	}
	long ntri = 0;
	const float er = (float)p.edge_rel, ea = (float)p.edge_abs_m;
	auto edge_ok = [&](size_t i0, size_t i1, size_t i2) {
		float a = V.z[i0], b2 = V.z[i1], c = V.z[i2];
		if (a <= 0 || b2 <= 0 || c <= 0)
			return false;
		float lo = std::min(a, std::min(b2, c)), hi = std::max(a, std::max(b2, c));
		return hi - lo <= er * lo + ea;
	};
	for (int y = 0; y + 1 < h; y++)
		for (int x = 0; x + 1 < w; x++) {
			size_t ia = (size_t)y * (size_t)w + (size_t)x, ib = ia + 1, ic = ia + (size_t)w, id = ic + 1;
			uint8_t t = 0;
			if (edge_ok(ia, ib, ic)) {
				t |= 1;
				V.used[ia] = V.used[ib] = V.used[ic] = 1;
				ntri++;
			}
			if (edge_ok(ib, id, ic)) {
				t |= 2;
				V.used[ib] = V.used[id] = V.used[ic] = 1;
				ntri++;
			}
			V.tri[ia] = t;
		}
	return ntri;
}

// --- the extent -----------------------------------------------------------------

struct Extent {
	// cylindrical/spherical: histogram of azimuths with the extreme values per bin
	std::vector<uint8_t> hit;
	std::vector<double> lo, hi;
	double n2min = INFINITY, n2max = -INFINITY;
	double n1min = INFINITY, n1max = -INFINITY;  // planar
	double first_rel_min = INFINITY;  // the first frame: azimuth of its left edge, relative to its axis
	double first_axis = 0;
	bool any = false;
	Extent() : hit(kHistBins, 0), lo(kHistBins, INFINITY), hi(kHistBins, -INFINITY) {}
};

void extent_add(const Ctx &C, const Verts &V, const Used &u, bool first, Extent &E)
{
	const size_t n = V.z.size();
	for (size_t i = 0; i < n; i++) {
		if (!V.used[i])
			continue;
		E.any = true;
		double a = V.n1[i], b = V.n2[i];
		E.n2min = std::min(E.n2min, b);
		E.n2max = std::max(E.n2max, b);
		if (C.p->projection == MOSAIC_PLANAR) {
			E.n1min = std::min(E.n1min, a);
			E.n1max = std::max(E.n1max, a);
			continue;
		}
		int bin = (int)((a + kPi) / kTwoPi * kHistBins);
		bin = std::min(std::max(bin, 0), kHistBins - 1);
		E.hit[bin] = 1;
		E.lo[bin] = std::min(E.lo[bin], a);
		E.hi[bin] = std::max(E.hi[bin], a);
		if (first)
			E.first_rel_min = std::min(E.first_rel_min, wrap_pi(a - u.theta_axis));
	}
	if (first)
		E.first_axis = u.theta_axis;
}

int make_grid(const Ctx &C, const Extent &E, Grid &G, double pix, char *err, size_t errlen)
{
	const mosaic_params &p = *C.p;
	G.proj = p.projection;
	const double d2r = kPi / 180.0;
	double n1lo = 0, n1hi = 0, n2lo = 0, n2hi = 0;
	bool full = false;
	if (p.projection == MOSAIC_PLANAR) {
		double lim = std::tan(kPlanarMaxDeg * d2r);
		if (p.extent_set) {
			n1lo = std::tan(p.az_min_deg * d2r);
			n1hi = std::tan(p.az_max_deg * d2r);
			n2lo = std::tan(p.el_min_deg * d2r);
			n2hi = std::tan(p.el_max_deg * d2r);
		} else {
			n1lo = E.n1min;
			n1hi = E.n1max;
			n2lo = E.n2min;
			n2hi = E.n2max;
		}
		n1lo = std::max(n1lo, -lim);
		n1hi = std::min(n1hi, lim);
		n2lo = std::max(n2lo, -lim);
		n2hi = std::min(n2hi, lim);
	} else {
		if (p.extent_set) {
			n1lo = p.az_min_deg * d2r;
			n1hi = p.az_max_deg * d2r;
			if (p.projection == MOSAIC_CYLINDRICAL) {
				n2lo = std::tan(std::max(p.el_min_deg, -kCylMaxDeg) * d2r);
				n2hi = std::tan(std::min(p.el_max_deg, kCylMaxDeg) * d2r);
			} else {
				n2lo = std::max(p.el_min_deg, -kSphMaxDeg) * d2r;
				n2hi = std::min(p.el_max_deg, kSphMaxDeg) * d2r;
			}
			full = p.full_turn == 1 || n1hi - n1lo >= kTwoPi - 1e-9;
		} else {
			n2lo = E.n2min;
			n2hi = E.n2max;
			// the largest run of empty azimuth bins, circularly
			int best_len = 0, best_start = -1;
			int start = -1;
			for (int k = 0; k < 2 * kHistBins; k++) {
				int b = k % kHistBins;
				if (!E.hit[b]) {
					if (start < 0)
						start = k;
					int len = k - start + 1;
					if (len > best_len && len <= kHistBins) {
						best_len = len;
						best_start = start % kHistBins;
					}
				} else {
					start = -1;
				}
			}
			if (best_len >= kHistBins) {
				seterr(err, errlen, "mosaic: no frame has a surface to show");
				return -EINVAL;
			}
			// a gap narrower than two pixels is sampling, not an edge of the scan
			double gap = best_len * kTwoPi / kHistBins;
			full = p.full_turn == 1 || (p.full_turn == -1 && gap < 2 * pix);
			if (!full) {
				int after = (best_start + best_len) % kHistBins;
				int before = (best_start + kHistBins - 1) % kHistBins;
				n1lo = E.lo[after];
				n1hi = E.hi[before];
				if (n1hi < n1lo)
					n1hi += kTwoPi;   // across +-pi
			}
		}
	}
	if (!(n2hi > n2lo) && !(n2hi == n2lo)) {
		seterr(err, errlen, "mosaic: the extent is empty");
		return -EINVAL;
	}
	double dv;
	if (p.projection == MOSAIC_PLANAR) {
		// the camera's pixel at the centre of the plane: focal 1/tan(pix)
		double fpx = 1.0 / std::tan(pix);
		double wspan = (n1hi - n1lo) * fpx, hspan = (n2hi - n2lo) * fpx;
		if (!(wspan >= 0) || !(hspan >= 0)) {
			seterr(err, errlen, "mosaic: the extent is empty");
			return -EINVAL;
		}
		if (wspan > p.max_width || hspan > p.max_height) {
			seterr(err, errlen, "mosaic: %.0f x %.0f pixels is over the limit %d x %d (a larger pixel_deg?)",
			       wspan, hspan, p.max_width, p.max_height);
			return -E2BIG;
		}
		G.W = std::max(1, (int)std::ceil(wspan - 1e-9));
		G.H = std::max(1, (int)std::ceil(hspan - 1e-9));
		G.du = G.dv = fpx;
		// centre the grid on the extent
		G.u0 = -(0.5 * (n1lo + n1hi)) * fpx + 0.5 * (G.W - 1);
		G.v0 = -(0.5 * (n2lo + n2hi)) * fpx + 0.5 * (G.H - 1);
	} else {
		dv = pix;
		double hspan = (n2hi - n2lo) / dv;
		if (full) {
			double wf = std::round(kTwoPi / pix);
			if (wf > p.max_width || hspan > p.max_height) {
				seterr(err, errlen, "mosaic: %.0f x %.0f pixels is over the limit %d x %d (a larger pixel_deg?)",
				       wf, hspan, p.max_width, p.max_height);
				return -E2BIG;
			}
			G.W = std::max(3, (int)wf);
			G.du = kTwoPi / G.W;
			// column 0 starts where the first frame starts: the scan reads left to right
			double start = E.first_rel_min < INFINITY ? E.first_axis + E.first_rel_min : -kPi;
			if (p.extent_set)
				start = n1lo;
			G.u0 = wrap_pi(start + 0.5 * G.du);
			G.theta_mid = G.u0;
		} else {
			double wspan = (n1hi - n1lo) / pix;
			if (!(wspan >= 0)) {
				seterr(err, errlen, "mosaic: the extent is empty");
				return -EINVAL;
			}
			if (wspan > p.max_width || hspan > p.max_height) {
				seterr(err, errlen, "mosaic: %.0f x %.0f pixels is over the limit %d x %d (a larger pixel_deg?)",
				       wspan, hspan, p.max_width, p.max_height);
				return -E2BIG;
			}
			G.W = std::max(1, (int)std::ceil(wspan - 1e-9));
			G.du = pix;
			G.theta_mid = wrap_pi(0.5 * (n1lo + n1hi));
			G.u0 = wrap_pi(G.theta_mid - 0.5 * (G.W - 1) * G.du);
		}
		G.H = std::max(1, (int)std::ceil(hspan - 1e-9));
		G.dv = dv;
		G.v0 = 0.5 * (n2lo + n2hi) - 0.5 * (G.H - 1) * dv;
	}
	G.full = full;
	G.cs.resize((size_t)G.W);
	G.cc.resize((size_t)G.W);
	G.rh.resize((size_t)G.H);
	G.rn.resize((size_t)G.H);
	for (int i = 0; i < G.W; i++) {
		if (p.projection == MOSAIC_PLANAR) {
			G.cs[(size_t)i] = (float)((i - G.u0) / G.du);
			G.cc[(size_t)i] = 1;
		} else {
			double th = G.u0 + i * G.du;
			G.cs[(size_t)i] = (float)std::sin(th);
			G.cc[(size_t)i] = (float)std::cos(th);
		}
	}
	for (int j = 0; j < G.H; j++) {
		if (p.projection == MOSAIC_PLANAR) {
			G.rh[(size_t)j] = (float)((j - G.v0) / G.dv);
			G.rn[(size_t)j] = 1;
		} else if (p.projection == MOSAIC_CYLINDRICAL) {
			double hh = G.v0 + j * G.dv;
			G.rh[(size_t)j] = (float)hh;
			G.rn[(size_t)j] = (float)std::sqrt(1 + hh * hh);
		} else {
			double ph = G.v0 + j * G.dv;
			G.rh[(size_t)j] = (float)std::sin(ph);
			G.rn[(size_t)j] = (float)std::cos(ph);
		}
	}
	return 0;
}

// --- rasterisation ------------------------------------------------------------

struct Hit {
	uint32_t pix;
	uint16_t frame;   // position among the used frames
	float r, sig, amp, w;
};

struct Window {
	int i0 = 0, j0 = 0, bw = 0, bh = 0;
	std::vector<float> r, sig, amp, w;
};

struct Tv {
	float u, v;       // mosaic pixel coordinates (unwrapped for the frame)
	float x, y, z;    // mosaic basis
	float sig, amp, fe;
};

inline void raster_tri(const Grid &G, Window &Wd, const Tv &a, const Tv &b, const Tv &c)
{
	float area = (b.u - a.u) * (c.v - a.v) - (b.v - a.v) * (c.u - a.u);
	if (!(std::fabs(area) > 1e-12f))
		return;
	float umin = std::min(a.u, std::min(b.u, c.u)), umax = std::max(a.u, std::max(b.u, c.u));
	float vmin = std::min(a.v, std::min(b.v, c.v)), vmax = std::max(a.v, std::max(b.v, c.v));
	if (umax - umin > kMaxTriPx || vmax - vmin > kMaxTriPx)
		return;
	int i0 = (int)std::ceil(umin), i1 = (int)std::floor(umax);
	int j0 = (int)std::ceil(vmin), j1 = (int)std::floor(vmax);
	i0 = std::max(i0, Wd.i0);
	j0 = std::max(j0, Wd.j0);
	i1 = std::min(i1, Wd.i0 + Wd.bw - 1);
	j1 = std::min(j1, Wd.j0 + Wd.bh - 1);
	if (i0 > i1 || j0 > j1)
		return;
	// the triangle's plane, n . q = k, in the mosaic basis
	float e1x = b.x - a.x, e1y = b.y - a.y, e1z = b.z - a.z;
	float e2x = c.x - a.x, e2y = c.y - a.y, e2z = c.z - a.z;
	float nx = e1y * e2z - e1z * e2y, ny = e1z * e2x - e1x * e2z, nz = e1x * e2y - e1y * e2x;
	float k = nx * a.x + ny * a.y + nz * a.z;
	float inv = 1.0f / area;
	const bool planar = G.proj == MOSAIC_PLANAR, sph = G.proj == MOSAIC_SPHERICAL;
	for (int j = j0; j <= j1; j++) {
		float pv = (float)j;
		float rh = G.rh[(size_t)j], rn = G.rn[(size_t)j];
		for (int i = i0; i <= i1; i++) {
			float pu = (float)i;
			float l0 = ((b.u - pu) * (c.v - pv) - (b.v - pv) * (c.u - pu)) * inv;
			float l1 = ((c.u - pu) * (a.v - pv) - (c.v - pv) * (a.u - pu)) * inv;
			float l2 = 1.0f - l0 - l1;
			if (l0 < 0 || l1 < 0 || l2 < -1e-6f)
				continue;
			int g = i;
			if (G.full) {
				g %= G.W;
				if (g < 0)
					g += G.W;
			}
			float dx, dy, dz, dn;
			if (planar) {
				dx = G.cs[(size_t)g];
				dy = rh;
				dz = 1;
				dn = std::sqrt(dx * dx + dy * dy + 1);
			} else if (sph) {
				dx = rn * G.cs[(size_t)g];
				dy = rh;
				dz = rn * G.cc[(size_t)g];
				dn = 1;
			} else {
				dx = G.cs[(size_t)g];
				dy = rh;
				dz = G.cc[(size_t)g];
				dn = rn;
			}
			float den = nx * dx + ny * dy + nz * dz;
			if (den == 0)
				continue;
			float t = k / den;
			if (!(t > 0))
				continue;
			float r = t * dn;
			size_t o = (size_t)(j - Wd.j0) * (size_t)Wd.bw + (size_t)(i - Wd.i0);
			if (r < Wd.r[o]) {
				Wd.r[o] = r;
				Wd.sig[o] = l0 * a.sig + l1 * b.sig + l2 * c.sig;
				Wd.amp[o] = l0 * a.amp + l1 * b.amp + l2 * c.amp;
				Wd.w[o] = l0 * a.fe + l1 * b.fe + l2 * c.fe;
			}
		}
	}
}

// Rasterises one frame into its window and appends its hits.
int raster_frame(const Ctx &C, const Grid &G, const Used &u, uint16_t fpos, Verts &V, Window &Wd,
		 std::vector<float> &uu, std::vector<float> &vv, std::vector<Hit> &hits)
{
	const int w = C.lens.w, h = C.lens.h;
	const size_t n = (size_t)w * (size_t)h;
	uu.resize(n);
	vv.resize(n);
	float umin = INFINITY, umax = -INFINITY, vmin = INFINITY, vmax = -INFINITY;
	const bool planar = G.proj == MOSAIC_PLANAR;
	double uref = 0;
	if (G.full)
		uref = wrap_2pi(u.theta_axis - G.u0) / G.du;
	for (size_t i = 0; i < n; i++) {
		if (!V.used[i])
			continue;
		float pu, pv;
		if (planar) {
			pu = (float)(G.u0 + G.du * V.n1[i]);
			pv = (float)(G.v0 + G.dv * V.n2[i]);
		} else {
			if (G.full)
				pu = (float)(uref + wrap_pi(V.n1[i] - u.theta_axis) / G.du);
			else
				pu = (float)(wrap_pi(V.n1[i] - G.theta_mid) / G.du + 0.5 * (G.W - 1));
			pv = (float)((V.n2[i] - G.v0) / G.dv);
		}
		uu[i] = pu;
		vv[i] = pv;
		umin = std::min(umin, pu);
		umax = std::max(umax, pu);
		vmin = std::min(vmin, pv);
		vmax = std::max(vmax, pv);
	}
	if (!(umin <= umax))
		return 0;
	int i0 = (int)std::ceil(umin), i1 = (int)std::floor(umax);
	int j0 = std::max(0, (int)std::ceil(vmin)), j1 = std::min(G.H - 1, (int)std::floor(vmax));
	if (!G.full) {
		i0 = std::max(i0, 0);
		i1 = std::min(i1, G.W - 1);
	} else if (i1 - i0 + 1 > G.W) {
		i1 = i0 + G.W - 1;
	}
	if (i0 > i1 || j0 > j1)
		return 0;
	Wd.i0 = i0;
	Wd.j0 = j0;
	Wd.bw = i1 - i0 + 1;
	Wd.bh = j1 - j0 + 1;
	size_t nb = (size_t)Wd.bw * (size_t)Wd.bh;
	Wd.r.assign(nb, kInf);
	Wd.sig.resize(nb);
	Wd.amp.resize(nb);
	Wd.w.resize(nb);
	auto tv = [&](size_t i) {
		return Tv{ uu[i], vv[i], V.qx[i], V.qy[i], V.qz[i], V.sig[i], V.amp[i], C.lens.feather[i] };
	};
	for (int y = 0; y + 1 < h; y++)
		for (int x = 0; x + 1 < w; x++) {
			size_t ia = (size_t)y * (size_t)w + (size_t)x;
			uint8_t t = V.tri[ia];
			if (!t)
				continue;
			size_t ib = ia + 1, ic = ia + (size_t)w, id = ic + 1;
			Tv B = tv(ib), Cc = tv(ic);
			if (t & 1)
				raster_tri(G, Wd, tv(ia), B, Cc);
			if (t & 2)
				raster_tri(G, Wd, B, tv(id), Cc);
		}
	int nh = 0;
	for (int j = 0; j < Wd.bh; j++)
		for (int i = 0; i < Wd.bw; i++) {
			size_t o = (size_t)j * (size_t)Wd.bw + (size_t)i;
			if (!(Wd.r[o] < kInf))
				continue;
			int g = i + Wd.i0;
			if (G.full) {
				g %= G.W;
				if (g < 0)
					g += G.W;
			}
			Hit hh;
			hh.pix = (uint32_t)((size_t)(j + Wd.j0) * (size_t)G.W + (size_t)g);
			hh.frame = fpos;
			hh.r = Wd.r[o];
			hh.sig = Wd.sig[o];
			hh.amp = Wd.amp[o];
			hh.w = Wd.w[o];
			hits.push_back(hh);
			nh++;
		}
	return nh;
}

// --- fusion -----------------------------------------------------------------------

// The consensus of hits[0..n): marks the inliers, returns the fused range.
float fuse_pixel(const Hit *hs, int n, const mosaic_params &p, uint8_t *inl)
{
	const float k = (float)p.gate_sigma, ab = (float)p.gate_abs_m;
	if (n == 1) {
		inl[0] = 1;
		return hs[0].r;
	}
	int best = 0;
	float best_s = -1;
	for (int i = 0; i < n; i++) {
		float s = 0;
		for (int j = 0; j < n; j++) {
			float g = k * std::sqrt(hs[i].sig * hs[i].sig + hs[j].sig * hs[j].sig) + ab;
			if (std::fabs(hs[j].r - hs[i].r) <= g)
				s += 1.0f / (hs[j].sig * hs[j].sig);
		}
		// more support wins; on a near tie the nearer surface
		if (s > best_s * 1.0001f || (s >= best_s * 0.9999f && hs[i].r < hs[best].r)) {
			best_s = s;
			best = i;
		}
	}
	// mean of the agreeing hits, then once more about that mean
	float mean = hs[best].r;
	for (int pass = 0; pass < 2; pass++) {
		double sw = 0, swr = 0;
		for (int j = 0; j < n; j++) {
			float g = pass == 0 ? k * std::sqrt(hs[best].sig * hs[best].sig + hs[j].sig * hs[j].sig) + ab
					    : k * hs[j].sig + ab;
			inl[j] = std::fabs(hs[j].r - mean) <= g;
			if (!inl[j])
				continue;
			double wj = std::max(hs[j].w, 1e-3f) / ((double)hs[j].sig * hs[j].sig);
			sw += wj;
			swr += wj * hs[j].r;
		}
		if (sw > 0)
			mean = (float)(swr / sw);
		else {
			for (int j = 0; j < n; j++)
				inl[j] = j == best;
			return hs[best].r;
		}
	}
	return mean;
}

int build(const tm_intrinsics &intr, const mosaic_input *in, int n, const mosaic_params &p, mosaic **out,
	  char *err, size_t errlen)
{
	double t_start = now_ms();
	if (intr.width < 2 || intr.height < 2 || intr.width > 4096 || intr.height > 4096 || !(intr.fx > 0) ||
	    !(intr.fy > 0)) {
		seterr(err, errlen, "mosaic: bad camera model (%dx%d, fx %g, fy %g)", intr.width, intr.height, intr.fx,
		       intr.fy);
		return -EINVAL;
	}
	if (n < 0 || (n > 0 && !in) || n > 65535) {
		seterr(err, errlen, "mosaic: bad frame list (%d frames)", n);
		return -EINVAL;
	}
	if (p.projection != MOSAIC_CYLINDRICAL && p.projection != MOSAIC_SPHERICAL && p.projection != MOSAIC_PLANAR) {
		seterr(err, errlen, "mosaic: unknown projection %d", (int)p.projection);
		return -EINVAL;
	}
	if (!(p.pixel_deg >= 0 && p.pixel_deg <= 10) || !(p.edge_rel >= 0) || !(p.edge_abs_m >= 0) ||
	    !(p.gate_sigma > 0) || !(p.gate_abs_m >= 0) || !(p.sigma_floor_m > 0) || !(p.feather_px >= 0) ||
	    !(p.falloff_power >= 0 && p.falloff_power <= 16) || p.max_width < 1 || p.max_height < 1 ||
	    (p.extent_set && !(p.az_max_deg > p.az_min_deg && p.el_max_deg > p.el_min_deg))) {
		seterr(err, errlen, "mosaic: a parameter is out of range");
		return -EINVAL;
	}

	std::unique_ptr<mosaic, void (*)(mosaic *)> m((mosaic *)calloc(1, sizeof(mosaic)), mosaic_free);
	if (!m)
		return -ENOMEM;
	m->nframes = n;
	m->frames = (mosaic_frame_report *)calloc((size_t)std::max(n, 1), sizeof(mosaic_frame_report));
	if (!m->frames)
		return -ENOMEM;

	// frames and poses
	std::vector<Used> used;
	std::vector<Mat3> Rs;
	std::vector<Vec3> ts;
	for (int i = 0; i < n; i++) {
		mosaic_frame_report &fr = m->frames[i];
		fr.gain = 1;
		const tm_frame *f = in[i].frame;
		fr.index = f ? f->index : (uint32_t)i;
		Mat3 R;
		Vec3 t;
		if (!f || f->width != intr.width || f->height != intr.height || !f->depth || !f->amplitude)
			fr.status = MOSAIC_FRAME_BAD_SIZE;
		else if (in[i].missing)
			fr.status = MOSAIC_FRAME_NO_POSE;
		else if (!pose_ok(in[i].pose, R, t))
			fr.status = MOSAIC_FRAME_BAD_POSE;
		else {
			Used u;
			u.input = i;
			u.f = f;
			u.A = R;
			u.b = t;
			used.push_back(u);
			Rs.push_back(R);
			ts.push_back(t);
		}
	}
	if (used.empty()) {
		seterr(err, errlen, "mosaic: none of the %d frames has a usable pose", n);
		return -EINVAL;
	}
	// the axis, the basis, the centre
	Axis ax = fit_axis(Rs, ts, p);
	Ctx C;
	C.in = &intr;
	C.p = &p;
	Vec3 down = ax.dir;
	Vec3 fwd = Vec3(0, 0, 1) - down.z() * down;
	if (fwd.norm() < 0.1)
		fwd = Vec3(1, 0, 0) - down.x() * down;  // looking along the axis
	fwd.normalize();
	Vec3 right = down.cross(fwd);
	if (p.projection == MOSAIC_PLANAR)
		C.B = Mat3::Identity();
	else {
		C.B.row(0) = right.transpose();
		C.B.row(1) = down.transpose();
		C.B.row(2) = fwd.transpose();
	}
	if (p.centre_set) {
		C.c = Vec3(p.centre[0], p.centre[1], p.centre[2]);
		if (!C.c.allFinite()) {
			seterr(err, errlen, "mosaic: the centre given is not finite");
			return -EINVAL;
		}
	} else {
		double hsum = 0;
		for (const Vec3 &t : ts)
			hsum += down.dot(t - ax.point);
		C.c = ax.point + down * (hsum / (double)ts.size());
	}
	for (Used &u : used) {
		Mat3 R = u.A;
		Vec3 t = u.b;
		u.A = C.B * R;
		u.b = C.B * (t - C.c);
		Vec3 zc = u.A.col(2);
		u.theta_axis = std::atan2(zc.x(), zc.z());
	}

	build_lens(intr, p, C.lens);
	double pix = p.pixel_deg > 0 ? p.pixel_deg * kPi / 180.0 : std::atan(1.0 / intr.fx);

	// pass 1: surfaces and the extent
	Verts V;
	Extent E;
	std::vector<Used> live;
	bool first = true;
	for (const Used &u : used) {
		if (frame_vertices(C, u, V) == 0) {
			m->frames[u.input].status = MOSAIC_FRAME_NO_SURFACE;
			continue;
		}
		extent_add(C, V, u, first, E);
		first = false;
		live.push_back(u);
	}
	if (live.empty() || !E.any) {
		seterr(err, errlen, "mosaic: none of the %zu frames with a pose has a valid surface", used.size());
		return -EINVAL;
	}
	Grid G;
	int rc = make_grid(C, E, G, pix, err, errlen);
	if (rc < 0)
		return rc;

	// pass 2: rasterise
	std::vector<Hit> hits;
	hits.reserve(std::min<size_t>((size_t)live.size() * (size_t)intr.width * (size_t)intr.height, (size_t)1 << 22));
	Window Wd;
	std::vector<float> uu, vv;
	for (size_t k = 0; k < live.size(); k++) {
		frame_vertices(C, live[k], V);
		raster_frame(C, G, live[k], (uint16_t)k, V, Wd, uu, vv, hits);
	}

	// fusion: hits sorted by pixel (counting sort)
	const size_t np = (size_t)G.W * (size_t)G.H;
	std::vector<uint32_t> off(np + 1, 0);
	for (const Hit &h : hits)
		off[h.pix + 1]++;
	for (size_t i = 0; i < np; i++)
		off[i + 1] += off[i];
	std::vector<Hit> sorted(hits.size());
	{
		std::vector<uint32_t> pos(off.begin(), off.end() - 1);
		for (const Hit &h : hits)
			sorted[pos[h.pix]++] = h;
	}
	std::vector<Hit>().swap(hits);
	std::vector<uint8_t> inl(sorted.size(), 0);

	m->g.projection = p.projection;
	m->g.width = G.W;
	m->g.height = G.H;
	m->g.full_turn = G.full;
	for (int k = 0; k < 3; k++) {
		m->g.centre[k] = C.c(k);
		m->g.axis[k] = down(k);
		m->g.forward[k] = fwd(k);
	}
	m->g.u0 = G.u0;
	m->g.du = G.du;
	m->g.v0 = G.v0;
	m->g.dv = G.dv;
	m->axis_source = ax.source;
	m->axis_fit_rms_m = ax.rms;
	m->pixel_rad = pix;
	m->range = (float *)calloc(np, sizeof(float));
	m->amplitude = (float *)calloc(np, sizeof(float));
	m->count = (uint8_t *)calloc(np, 1);
	m->frame_lo = (uint16_t *)calloc(np, sizeof(uint16_t));
	m->frame_hi = (uint16_t *)calloc(np, sizeof(uint16_t));
	if (!m->range || !m->amplitude || !m->count || !m->frame_lo || !m->frame_hi)
		return -ENOMEM;

	const size_t nl = live.size();
	const bool gains = p.exposure && nl >= 2 && nl <= (size_t)kMaxGainFrames;
	Eigen::MatrixXd Lsum, Ncnt;
	if (gains) {
		Lsum = Eigen::MatrixXd::Zero((Eigen::Index)nl, (Eigen::Index)nl);
		Ncnt = Eigen::MatrixXd::Zero((Eigen::Index)nl, (Eigen::Index)nl);
	}
	std::vector<int> contrib(nl, 0);
	int rejected = 0, valid = 0;
	for (size_t px = 0; px < np; px++) {
		uint32_t a = off[px], b = off[px + 1];
		if (a == b)
			continue;
		const Hit *hs = &sorted[a];
		int cnt = (int)(b - a);
		float r = fuse_pixel(hs, cnt, p, &inl[a]);
		int ni = 0;
		uint16_t lo = 0xffff, hi = 0;
		for (int j = 0; j < cnt; j++) {
			if (!inl[a + (uint32_t)j]) {
				rejected++;
				continue;
			}
			ni++;
			contrib[hs[j].frame]++;
			lo = std::min(lo, hs[j].frame);
			hi = std::max(hi, hs[j].frame);
			if (!gains || hs[j].amp < 1)
				continue;
			for (int q = j + 1; q < cnt; q++) {
				if (!inl[a + (uint32_t)q] || hs[q].amp < 1)
					continue;
				double lr = std::log((double)hs[j].amp / hs[q].amp);
				if (std::fabs(lr) > 1.5)
					continue;   // a specular glint or a mismatch, not exposure
				Lsum(hs[j].frame, hs[q].frame) += lr;
				Ncnt(hs[j].frame, hs[q].frame) += 1;
			}
		}
		m->range[px] = r;
		m->count[px] = (uint8_t)std::min(ni, 255);
		m->frame_lo[px] = (uint16_t)live[lo].input;
		m->frame_hi[px] = (uint16_t)live[hi].input;
		valid++;
	}
	m->valid = valid;
	m->rejected_hits = rejected;

	// exposure: log gains g with g_i - g_j = mean log(a_i / a_j), g_0 = 0
	std::vector<double> gain(nl, 1.0);
	if (gains) {
		const Eigen::Index N = (Eigen::Index)nl;
		Eigen::MatrixXd M = Eigen::MatrixXd::Zero(N, N);
		Eigen::VectorXd rhs = Eigen::VectorXd::Zero(N);
		double total = 0;
		for (Eigen::Index i = 0; i < N; i++)
			for (Eigen::Index j = 0; j < N; j++) {
				double c = Ncnt(i, j);
				if (c <= 0)
					continue;
				double mlr = Lsum(i, j) / c;
				M(i, i) += c;
				M(j, j) += c;
				M(i, j) -= c;
				M(j, i) -= c;
				rhs(i) += c * mlr;
				rhs(j) -= c * mlr;
				total += c;
			}
		if (total > 0) {
			double ridge = 1e-6 * total / (double)N;
			for (Eigen::Index i = 0; i < N; i++)
				M(i, i) += ridge;   // frames with no overlap keep gain 1
			M(0, 0) += 1e3 * total;  // the first frame used is the reference
			Eigen::VectorXd g = M.ldlt().solve(rhs);
			if (g.allFinite())
				for (Eigen::Index i = 0; i < N; i++)
					gain[(size_t)i] = std::exp(std::max(-5.0, std::min(5.0, g(i))));
		}
	}
	for (size_t k = 0; k < nl; k++) {
		mosaic_frame_report &fr = m->frames[live[k].input];
		fr.status = MOSAIC_FRAME_USED;
		fr.gain = gain[k];
		fr.pixels = contrib[k];
	}
	m->frames_used = (int)nl;
	// the amplitude, with the gains, feathered
	for (size_t px = 0; px < np; px++) {
		uint32_t a = off[px], b = off[px + 1];
		double sw = 0, swa = 0;
		for (uint32_t j = a; j < b; j++) {
			if (!inl[j])
				continue;
			double wj = std::max(sorted[j].w, 1e-3f);
			sw += wj;
			swa += wj * sorted[j].amp / gain[sorted[j].frame];
		}
		m->amplitude[px] = sw > 0 ? (float)(swa / sw) : 0.0f;
	}
	m->ms = now_ms() - t_start;
	*out = m.release();
	return 0;
}

} // namespace

// --- the C face ---------------------------------------------------------------------

extern "C" {

const char *mosaic_projection_name(enum mosaic_projection p)
{
	switch (p) {
	case MOSAIC_CYLINDRICAL:
		return "cylindrical";
	case MOSAIC_SPHERICAL:
		return "spherical";
	case MOSAIC_PLANAR:
		return "planar";
	}
	return "?";
}

int mosaic_projection_parse(const char *name, enum mosaic_projection *out)
{
	static const enum mosaic_projection all[] = { MOSAIC_CYLINDRICAL, MOSAIC_SPHERICAL, MOSAIC_PLANAR };
	if (!name)
		return -EINVAL;
	for (enum mosaic_projection p : all)
		if (strcmp(name, mosaic_projection_name(p)) == 0) {
			*out = p;
			return 0;
		}
	return -EINVAL;
}

const char *mosaic_axis_source_name(enum mosaic_axis_source s)
{
	switch (s) {
	case MOSAIC_AXIS_CALIBRATION:
		return "calibration";
	case MOSAIC_AXIS_POSES:
		return "poses";
	case MOSAIC_AXIS_CAMERA_Y:
		return "camera_y";
	}
	return "?";
}

const char *mosaic_frame_status_name(enum mosaic_frame_status s)
{
	switch (s) {
	case MOSAIC_FRAME_USED:
		return "used";
	case MOSAIC_FRAME_NO_POSE:
		return "no pose";
	case MOSAIC_FRAME_BAD_POSE:
		return "bad pose";
	case MOSAIC_FRAME_BAD_SIZE:
		return "wrong size";
	case MOSAIC_FRAME_NO_SURFACE:
		return "no surface";
	}
	return "?";
}

void mosaic_params_default(struct mosaic_params *p)
{
	memset(p, 0, sizeof(*p));
	p->projection = MOSAIC_CYLINDRICAL;
	p->pixel_deg = 0;
	p->full_turn = -1;
	p->min_confidence = 16384;
	p->edge_rel = 0.05;
	p->edge_abs_m = 0.02;
	p->gate_sigma = 3.0;
	p->gate_abs_m = 0.005;
	p->sigma_floor_m = 0.001;
	p->feather_px = 8;
	p->falloff_power = 4;
	p->exposure = true;
	p->max_width = 4096;
	p->max_height = 4096;
}

int mosaic_build(const struct tm_intrinsics *intr, const struct mosaic_input *in, int n,
		 const struct mosaic_params *p, struct mosaic **out, char *err, size_t errlen)
{
	if (!intr || !p || !out) {
		seterr(err, errlen, "mosaic: missing argument");
		return -EINVAL;
	}
	*out = nullptr;
	try {
		return build(*intr, in, n, *p, out, err, errlen);
	} catch (const std::bad_alloc &) {
		seterr(err, errlen, "mosaic: out of memory");
		return -ENOMEM;
	} catch (...) {
		seterr(err, errlen, "mosaic: internal error");
		return -EIO;
	}
}

void mosaic_free(struct mosaic *m)
{
	if (!m)
		return;
	free(m->range);
	free(m->amplitude);
	free(m->count);
	free(m->frame_lo);
	free(m->frame_hi);
	free(m->frames);
	free(m);
}

static bool geom_ok(const struct mosaic_geom *g)
{
	if (!g || g->width < 1 || g->height < 1 || !std::isfinite(g->u0) || !std::isfinite(g->v0) ||
	    !std::isfinite(g->du) || !std::isfinite(g->dv) || g->du == 0 || g->dv == 0)
		return false;
	for (int k = 0; k < 3; k++)
		if (!std::isfinite(g->centre[k]) || !std::isfinite(g->axis[k]) || !std::isfinite(g->forward[k]))
			return false;
	if (g->projection == MOSAIC_PLANAR)
		return true;
	if (g->projection != MOSAIC_CYLINDRICAL && g->projection != MOSAIC_SPHERICAL)
		return false;
	Vec3 a(g->axis), f(g->forward);
	return std::fabs(a.norm() - 1) < 1e-6 && std::fabs(f.norm() - 1) < 1e-6 && std::fabs(a.dot(f)) < 1e-6;
}

int mosaic_pixel_ray(const struct mosaic_geom *g, double u, double v, double dir[3])
{
	if (!geom_ok(g) || !dir || !std::isfinite(u) || !std::isfinite(v))
		return -EINVAL;
	Vec3 d;
	if (g->projection == MOSAIC_PLANAR) {
		d = Vec3((u - g->u0) / g->du, (v - g->v0) / g->dv, 1.0);
	} else {
		Vec3 down(g->axis), fwd(g->forward);
		Vec3 right = down.cross(fwd);
		double th = g->u0 + u * g->du;
		if (g->projection == MOSAIC_CYLINDRICAL) {
			double h = g->v0 + v * g->dv;
			d = std::sin(th) * right + h * down + std::cos(th) * fwd;
		} else {
			double ph = g->v0 + v * g->dv;
			d = std::cos(ph) * (std::sin(th) * right + std::cos(th) * fwd) + std::sin(ph) * down;
		}
	}
	double nrm = d.norm();
	if (!std::isfinite(nrm) || nrm == 0)
		return -EINVAL;
	d /= nrm;
	for (int k = 0; k < 3; k++)
		dir[k] = d(k);
	return 0;
}

int mosaic_pixel_point(const struct mosaic_geom *g, double u, double v, double range_m, double p[3])
{
	double d[3];
	int rc = mosaic_pixel_ray(g, u, v, d);
	if (rc < 0)
		return rc;
	if (!std::isfinite(range_m) || !p)
		return -EINVAL;
	for (int k = 0; k < 3; k++)
		p[k] = g->centre[k] + range_m * d[k];
	return 0;
}

int mosaic_point_pixel(const struct mosaic_geom *g, const double p[3], double *u, double *v, double *range_m)
{
	if (!geom_ok(g) || !p)
		return -EINVAL;
	Vec3 q = Vec3(p[0], p[1], p[2]) - Vec3(g->centre);
	double r = q.norm();
	if (!std::isfinite(r))
		return -EINVAL;
	if (r < 1e-12)
		return -EDOM;
	double uu, vv;
	if (g->projection == MOSAIC_PLANAR) {
		if (!(q.z() > 1e-12 * r))
			return -EDOM;
		uu = g->u0 + g->du * q.x() / q.z();
		vv = g->v0 + g->dv * q.y() / q.z();
	} else {
		Vec3 down(g->axis), fwd(g->forward);
		Vec3 right = down.cross(fwd);
		double x = right.dot(q), y = down.dot(q), z = fwd.dot(q);
		double rho = std::hypot(x, z);
		if (rho < 1e-12 * r)
			return -EDOM;
		double th = std::atan2(x, z);
		double rel = g->full_turn ? wrap_2pi(th - g->u0) : wrap_pi(th - g->u0 - 0.5 * (g->width - 1) * g->du) +
									 0.5 * (g->width - 1) * g->du;
		uu = rel / g->du;
		if (g->full_turn && uu >= g->width - 0.5)
			uu -= g->width;  // nearest to column 0
		if (g->full_turn && uu < -0.5)
			uu += g->width;
		double sv = g->projection == MOSAIC_CYLINDRICAL ? y / rho : std::atan2(y, rho);
		vv = (sv - g->v0) / g->dv;
	}
	if (u)
		*u = uu;
	if (v)
		*v = vv;
	if (range_m)
		*range_m = r;
	return 0;
}

} // extern "C"

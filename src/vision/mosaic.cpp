// mosaic.cpp - the panoramic depth mosaic (include/tofmosaic/vision/mosaic.h says
// what it makes; this file says how).
//
// 1. Lens (lens_for): every camera pixel's undistorted ray (the
//    registration's own camera model and ray table, lens.cpp), its
//    illumination falloff and its border taper, once per camera and
//    parameters.
// 2. Axis and centre (place): the calibration, else a rotation axis fitted
//    to the poses (the relative rotations' axes, averaged; the point from
//    t_i = (I - R_i) p in least squares), else the reference camera's y.
// 3. Pass 1 over the frames (raster_frames, plan_grid): every valid pixel a
//    vertex in the mosaic basis, triangles between neighbours that are no
//    depth edge; the extent is what those triangles' vertices cover (an
//    azimuth histogram finds the largest empty gap, or that there is none:
//    a full turn).
// 4. Pass 2 (raster_frames, raster_frame): each frame's triangles
//    rasterised into its own window of the grid (the exact ray-plane hit,
//    nearest per frame), the hits kept; lay_out places the mosaic in it.
// 5. Fusion per pixel (fuse_ranges: consensus, weighted mean), exposure
//    gains from the agreeing overlaps (solve_gains), then the amplitude
//    (fuse_amplitude).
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

#include "common/seterr.h"
#include "vision/vision_internal.hpp"
#include "tofmosaic/vision/mosaic.h"
#include "tofmosaic/common/clock.h"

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
constexpr int kMaxGainFrames = 512;
constexpr size_t kKeepCells = (size_t)1 << 19;  // z-buffer cells kept between mosaics (16 bytes each: 8 MB)      // exposure gains are estimated for scans up to this many frames

// wrap into [-pi, pi); the hot paths pass |a| < 3 pi and need no fmod
inline double wrap_pi(double a)
{
	if (a >= -kPi && a < kPi)
		return a;
	if (a >= kPi && a < 3 * kPi)
		return a - kTwoPi;
	if (a < -kPi && a >= -3 * kPi)
		return a + kTwoPi;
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

// floor and ceil without libm calls (x86-64 without SSE4.1 has no rounding
// instruction); |x| < 2^31
inline int ifloor(float x)
{
	int i = (int)x;
	return i - (x < (float)i);
}

inline int iceil(float x)
{
	int i = (int)x;
	return i + (x > (float)i);
}

// atan2 by Cephes' atanf (range reduction to |x| < tan(pi/8), a degree-9
// polynomial): within 2e-7 rad, several times faster than libm's.
inline float fast_atan2(float y, float x)
{
	const float ax = std::fabs(x), ay = std::fabs(y);
	const float mx = std::max(ax, ay), mn = std::min(ax, ay);
	if (!(mx > 0))
		return 0.0f;
	float t = mn / mx, base = 0.0f;
	if (t > 0.4142135623730950f) {
		base = (float)(kPi / 4);
		t = (t - 1.0f) / (t + 1.0f);
	}
	float z = t * t;
	float a = base + (((8.05374449538e-2f * z - 1.38776856032e-1f) * z + 1.99777106478e-1f) * z -
			  3.33329491539e-1f) * z * t + t;
	if (ay > ax)
		a = (float)(kPi / 2) - a;
	if (x < 0)
		a = (float)kPi - a;
	return y < 0 ? -a : a;
}

// --- the lens --------------------------------------------------------------

struct Lens {
	int w = 0, h = 0;
	std::vector<float> xn, yn;   // undistorted normalised coordinates X/Z, Y/Z
	std::vector<float> fall;     // falloff to divide amplitudes by
	std::vector<float> feather;  // border taper of the weights
	std::vector<uint8_t> ok;     // the model inverts here
};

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
	// the camera model the registration uses (lens.cpp), and its ray
	// table, which the registration has built already on this thread
	tmv::Lens cam;
	cam.width = in.width;
	cam.height = in.height;
	cam.fx = in.fx;
	cam.fy = in.fy;
	cam.cx = in.cx;
	cam.cy = in.cy;
	for (int k = 0; k < 5; k++)
		cam.k[k] = in.dist[k];
	const std::vector<Eigen::Vector2f> &rays = tmv::lens_ray_table(cam);
	for (int y = 0; y < L.h; y++)
		for (int x = 0; x < L.w; x++) {
			size_t i = (size_t)y * (size_t)L.w + (size_t)x;
			if (!std::isfinite(rays[i].x()) || !std::isfinite(rays[i].y()))
				continue;
			double xu = rays[i].x(), yu = rays[i].y();
			L.ok[i] = 1;
			L.xn[i] = rays[i].x();
			L.yn[i] = rays[i].y();
			double cosang = 1.0 / std::sqrt(1 + xu * xu + yu * yu);
			double c2 = cosang * cosang;
			L.fall[i] = p.falloff_power == 4 ? (float)(c2 * c2)
				    : p.falloff_power > 0 ? (float)std::pow(cosang, p.falloff_power) : 1.0f;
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
			a.source = p.turntable_from_scan ? MOSAIC_AXIS_SCAN_RIG : MOSAIC_AXIS_CALIBRATION;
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

struct Used {
	int input;                        // position in in[]
	const tm_frame *f;
	Mat3 A;                           // camera -> mosaic basis
	Vec3 b;                           // camera centre in the mosaic basis
	double theta_axis = 0;            // azimuth of the frame's optical axis
};

// The quartile of the wrap test by a radix select: a histogram over the top
// bits of the values' IEEE patterns (monotone for non-negative floats), then
// std::nth_element within the one bin that holds the rank. The same value as
// nth_element over all of them, at a fraction of its passes over the data.
constexpr int kSelShift = 20;
constexpr size_t kSelBins = (size_t)1 << (32 - kSelShift);

inline size_t sel_bin(float x)
{
	uint32_t bits;
	memcpy(&bits, &x, sizeof(bits));
	return bits >> kSelShift;   // negative or NaN: bins past 0x7f8 >> .., never the rank's below
}

// The q-th smallest (from 0) of the values of refl that are >= 0, hist their
// histogram by sel_bin; tmp is scratch.
float select_rank(const std::vector<float> &refl, const std::vector<uint32_t> &hist, size_t q, std::vector<float> &tmp)
{
	size_t bin = 0, below = 0;
	while (bin + 1 < kSelBins && below + hist[bin] <= q)
		below += hist[bin++];
	tmp.clear();
	for (float x : refl)
		if (x >= 0 && sel_bin(x) == bin)
			tmp.push_back(x);
	size_t k = q - below;
	if (k >= tmp.size())   // cannot happen: the histogram counted them
		return tmp.empty() ? 0.0f : *std::max_element(tmp.begin(), tmp.end());
	std::nth_element(tmp.begin(), tmp.begin() + (std::ptrdiff_t)k, tmp.end());
	return tmp[k];
}

// One vertex as the rasteriser reads it: its provisional pixel (filled by
// raster_frame), its point in the mosaic basis and what is interpolated.
// One record per camera pixel, so that a triangle's three vertices are
// three loads, not 24 from separate arrays.
struct Tv {
	float u, v;       // provisional pixel coordinates
	float x, y, z;    // mosaic basis, relative to the centre
	float sig, amp, fe;
};

struct Verts {
	std::vector<Tv> tv;               // per camera pixel
	std::vector<float> n1, n2;        // native coordinates (theta, h | theta, phi | x/z, y/z)
	std::vector<float> z;             // camera z-depth [m], 0 = invalid
	std::vector<float> refl, vals;    // wrap test: reflectance proxy per pixel (-1: not valid), a bin's values
	std::vector<uint32_t> hist;       // wrap test: histogram of refl (sel_bin)
	std::vector<uint8_t> tri;         // per quad (x, y): bit 0 (a b c), bit 1 (b d c)
	std::vector<uint8_t> used;        // vertex of at least one triangle
};

struct Ctx {
	const tm_intrinsics *in;
	const mosaic_params *p;
	const Lens *lensp = nullptr;
	const Lens &lens() const { return *lensp; }
	Mat3 B;                           // rows: right, down, forward (reference -> mosaic basis)
	Vec3 c;                           // centre, reference frame
};

// The native coordinates of q (mosaic basis); false where the projection
// cannot show it.
inline bool native(mosaic_projection proj, float qx, float qy, float qz, float &n1, float &n2)
{
	static const float hmax = (float)std::tan(kCylMaxDeg * kPi / 180.0);
	static const float pmax = (float)std::tan(kPlanarMaxDeg * kPi / 180.0) * 1.2f;  // margin: clipped later
	static const float sphmax = (float)(kSphMaxDeg * kPi / 180.0);
	if (proj == MOSAIC_PLANAR) {
		float r2 = qx * qx + qy * qy + qz * qz;
		if (!(qz > 0) || !(qz * qz > 0.0025f * r2))
			return false;
		n1 = qx / qz;
		n2 = qy / qz;
		return std::fabs(n1) <= pmax && std::fabs(n2) <= pmax;
	}
	float rho = std::sqrt(qx * qx + qz * qz);
	if (!(rho > 1e-4f))
		return false;
	n1 = fast_atan2(qx, qz);
	if (proj == MOSAIC_CYLINDRICAL) {
		n2 = qy / rho;
		return std::fabs(n2) <= hmax;
	}
	n2 = fast_atan2(qy, rho);
	return std::fabs(n2) <= sphmax;
}

inline bool pixel_valid(const Ctx &C, const tm_frame *f, size_t i)
{
	uint16_t cf = f->confidence ? f->confidence[i] : 0xffff;
	return f->depth[i] && !(f->amplitude[i] & TM_AMP_SATURATED) && cf >= C.p->min_confidence && C.lens().ok[i];
}

// The vertices of one frame; returns how many triangles survived.
long frame_vertices(const Ctx &C, const Used &u, Verts &V)
{
	const tm_frame *f = u.f;
	const Lens &L = C.lens();
	const int w = L.w, h = L.h;
	const size_t n = (size_t)w * (size_t)h;
	V.tv.resize(n);
	V.n1.resize(n);
	V.n2.resize(n);
	V.z.resize(n);
	V.tri.assign(n, 0);
	V.used.assign(n, 0);
	const mosaic_params &p = *C.p;
	const float A[9] = { (float)u.A(0, 0), (float)u.A(0, 1), (float)u.A(0, 2), (float)u.A(1, 0), (float)u.A(1, 1),
			     (float)u.A(1, 2), (float)u.A(2, 0), (float)u.A(2, 1), (float)u.A(2, 2) };
	const float b[3] = { (float)u.b(0), (float)u.b(1), (float)u.b(2) };
	const float sfloor = (float)p.sigma_floor_m;
	// Range wrap (as the registration's view, view.cpp): past the
	// non-ambiguity range a surface reads nearer than it is while its
	// amplitude stays that of the far surface, so amplitude x range^2 /
	// falloff (the reflectance) comes out far below the frame's: below 1/40
	// of its upper quartile no real surface of the simulated room falls,
	// every wrapped pixel does. Several frames agree on the same wrong
	// range, so fusion alone cannot reject them. The threshold needs every
	// valid pixel first: the vertices are made in the same pass and the
	// wrapped ones dropped after it.
	std::vector<float> &refl = V.refl;
	std::vector<uint32_t> &hist = V.hist;
	if (p.wrap_reject) {
		refl.resize(n);
		hist.assign(kSelBins, 0);
	}
	size_t nvalid = 0;
	Tv *tv = V.tv.data();
	float *zz = V.z.data(), *n1s = V.n1.data(), *n2s = V.n2.data();
	const float *xns = L.xn.data(), *yns = L.yn.data(), *falls = L.fall.data(), *fes = L.feather.data();
	for (size_t i = 0; i < n; i++) {
		zz[i] = 0;
		if (!pixel_valid(C, f, i)) {
			if (p.wrap_reject)
				refl[i] = -1;
			continue;
		}
		const float z = f->depth[i] * 1e-3f, xn = xns[i], yn = yns[i];
		const float a15 = (float)(f->amplitude[i] & 0x7fff);
		if (p.wrap_reject) {
			float r2 = z * z * (1.0f + xn * xn + yn * yn);
			float rf = a15 * r2 / falls[i];
			refl[i] = rf;
			hist[sel_bin(rf)]++;
			nvalid++;
		}
		float X = z * xn, Y = z * yn;
		float qx = A[0] * X + A[1] * Y + A[2] * z + b[0];
		float qy = A[3] * X + A[4] * Y + A[5] * z + b[1];
		float qz = A[6] * X + A[7] * Y + A[8] * z + b[2];
		float n1, n2;
		if (!native(p.projection, qx, qy, qz, n1, n2))
			continue;
		n1s[i] = n1;
		n2s[i] = n2;
		zz[i] = z;
		// the confidence as the SR4000 (and the simulator) define it: one
		// half where sigma = 5 cm, 0xFFFF / (1 + (sigma / 5 cm)^2)
		uint16_t cf = f->confidence ? f->confidence[i] : 0xffff;
		float sg = cf >= 65535 ? 0.0f : 0.05f * std::sqrt(65535.0f / std::max<float>(cf, 1.0f) - 1.0f);
		Tv &t = tv[i];
		t.x = qx;
		t.y = qy;
		t.z = qz;
		t.sig = std::max(sg, sfloor);
		t.amp = a15 / falls[i];
		t.fe = fes[i];
	}
	if (p.wrap_reject && nvalid > 0) {
		const float wrap_thr = select_rank(refl, hist, (nvalid * 3) / 4, V.vals) / 40.0f;
		if (wrap_thr > 0)
			for (size_t i = 0; i < n; i++)
				if (zz[i] > 0 && refl[i] < wrap_thr)
					zz[i] = 0;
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

// --- the grid ------------------------------------------------------------------
//
// Frames are rasterised on a provisional grid whose pixel size is final
// and whose phase is fixed by a reference (a_ref, b_ref): provisional pixel
// (I, J) has native coordinates (a_ref + I du, b_ref + J dv) (planar: I / f
// + a_ref). Which pixels the hits cover then gives the extent exactly (no
// empty margin, nothing clipped), and a hit's final pixel is an integer
// shift of its provisional one (modulo the width for a full turn).

struct Grid {
	mosaic_projection proj;
	bool full = false;
	bool clip = false;                // extent_set: clip to [0, W) x [0, H)
	int W = 0, H = 0;                 // full turn or clip: known in advance
	double a_ref = 0, b_ref = 0;
	double du = 0, dv = 0;            // angles [rad] (cylindrical dv: slope); planar: 1 / f
	double f = 0;                     // planar focal length [px]
};

// Coarse azimuth coverage of every frame (every third pixel), to tell a
// full turn and where a partial one leaves its gap.
void coarse_cover(const Ctx &C, const Used &u, std::vector<uint8_t> &hist)
{
	const tm_frame *f = u.f;
	const int w = C.lens().w, h = C.lens().h;
	for (int y = 0; y < h; y += (y + 3 < h || y == h - 1) ? 3 : h - 1 - y)
		for (int x = 0; x < w; x += (x + 3 < w || x == w - 1) ? 3 : w - 1 - x) {
			size_t i = (size_t)y * (size_t)w + (size_t)x;
			if (!pixel_valid(C, f, i))
				continue;
			double z = f->depth[i] * 1e-3;
			Vec3 q = u.A * Vec3(z * C.lens().xn[i], z * C.lens().yn[i], z) + u.b;
			double th = std::atan2(q.x(), q.z());
			int bin = (int)((th + kPi) / kTwoPi * kHistBins);
			hist[(size_t)std::min(std::max(bin, 0), kHistBins - 1)] = 1;
			if (x == w - 1)
				break;
		}
}

int plan_grid(const Ctx &C, const std::vector<Used> &live, double pix, Grid &G, char *err, size_t errlen)
{
	const mosaic_params &p = *C.p;
	const double d2r = kPi / 180.0;
	G.proj = p.projection;
	if (p.projection == MOSAIC_PLANAR) {
		G.f = 1.0 / std::tan(pix);
		G.du = G.dv = 1.0 / G.f;
		if (p.extent_set) {
			double lim = kPlanarMaxDeg;
			double a0 = std::tan(std::max(p.az_min_deg, -lim) * d2r), a1 = std::tan(std::min(p.az_max_deg, lim) * d2r);
			double b0 = std::tan(std::max(p.el_min_deg, -lim) * d2r), b1 = std::tan(std::min(p.el_max_deg, lim) * d2r);
			G.clip = true;
			G.W = std::max(1, (int)std::ceil((a1 - a0) * G.f - 1e-9));
			G.H = std::max(1, (int)std::ceil((b1 - b0) * G.f - 1e-9));
			G.a_ref = a0 + 0.5 / G.f;
			G.b_ref = b0 + 0.5 / G.f;
		}
		return 0;
	}
	G.dv = pix;
	if (p.extent_set) {
		double span = (p.az_max_deg - p.az_min_deg) * d2r;
		G.full = p.full_turn == 1 || span >= kTwoPi - 1e-9;
		double el0 = p.el_min_deg, el1 = p.el_max_deg;
		double lim = p.projection == MOSAIC_CYLINDRICAL ? kCylMaxDeg : kSphMaxDeg;
		el0 = std::max(el0, -lim);
		el1 = std::min(el1, lim);
		double b0 = p.projection == MOSAIC_CYLINDRICAL ? std::tan(el0 * d2r) : el0 * d2r;
		double b1 = p.projection == MOSAIC_CYLINDRICAL ? std::tan(el1 * d2r) : el1 * d2r;
		G.clip = true;
		G.H = std::max(1, (int)std::ceil((b1 - b0) / G.dv - 1e-9));
		G.b_ref = b0 + 0.5 * G.dv;
		if (G.full) {
			G.W = std::max(3, (int)std::lround(kTwoPi / pix));
			G.du = kTwoPi / G.W;
			G.a_ref = p.az_min_deg * d2r + 0.5 * G.du;
		} else {
			G.du = pix;
			G.W = std::max(1, (int)std::ceil(span / G.du - 1e-9));
			G.a_ref = p.az_min_deg * d2r + 0.5 * G.du;
		}
		return 0;
	}
	std::vector<uint8_t> hist(kHistBins, 0);
	for (const Used &u : live)
		coarse_cover(C, u, hist);
	// the largest run of empty bins, circularly
	int best_len = 0, best_start = 0, start = -1;
	for (int k = 0; k < 2 * kHistBins; k++) {
		if (!hist[(size_t)(k % kHistBins)]) {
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
		tm_seterr(err, errlen, "mosaic: no frame has a surface to show");
		return -EINVAL;
	}
	// gaps up to this are the coarse sampling (and a scan that stopped a
	// hair short of a whole turn): they wrap
	double gap = best_len * kTwoPi / kHistBins;
	double wrap_gap = std::max(1.5 * d2r, 6 * pix);
	G.full = p.full_turn == 1 || (p.full_turn == -1 && gap <= wrap_gap);
	if (G.full) {
		G.W = std::max(3, (int)std::lround(kTwoPi / pix));
		G.du = kTwoPi / G.W;
		G.a_ref = live[0].theta_axis;
	} else {
		G.du = pix;
		double gap_mid = -kPi + (best_start + 0.5 * best_len) * kTwoPi / kHistBins;
		G.a_ref = wrap_pi(gap_mid + kPi);   // the covered arc never crosses +-pi about it
	}
	G.b_ref = 0;
	return 0;
}

// --- rasterisation ------------------------------------------------------------

// One frame's hit at one mosaic pixel, gathered for the fusion.
struct Hit {
	uint16_t frame;   // position among the live frames
	float r, sig, amp, w;
};

// One frame's z-buffer over the part of the provisional grid it covers.
// Kept for the fusion: 16 bytes per pixel of the frame's footprint, one
// record per pixel so that a hit is one cache line.
struct Cell {
	float r, sig, amp, w;
};

struct Window {
	int i0 = 0, j0 = 0, bw = 0, bh = 0;
	int hi0 = 0, hi1 = -1, hj0 = 0, hj1 = -1;  // bounding box of the pixels hit
	std::vector<Cell> cell;
	std::vector<float> cs, cc;        // per window column: sin, cos of theta (planar: x, 1)
	std::vector<float> rh, rn;        // per window row: h, |D| (sph: sin, cos of phi; planar: y, 1)
};

// One triangle into the z-buffer. The projection is a template argument:
// the per-pixel ray needs no branch.
template <mosaic_projection P>
inline void raster_tri(Window &Wd, const Tv &a, const Tv &b, const Tv &c)
{
	float area = (b.u - a.u) * (c.v - a.v) - (b.v - a.v) * (c.u - a.u);
	if (!(std::fabs(area) > 1e-12f))
		return;
	float umin = std::min(a.u, std::min(b.u, c.u)), umax = std::max(a.u, std::max(b.u, c.u));
	float vmin = std::min(a.v, std::min(b.v, c.v)), vmax = std::max(a.v, std::max(b.v, c.v));
	if (umax - umin > kMaxTriPx || vmax - vmin > kMaxTriPx)
		return;
	int i0 = std::max(iceil(umin), Wd.i0), i1 = std::min(ifloor(umax), Wd.i0 + Wd.bw - 1);
	int j0 = std::max(iceil(vmin), Wd.j0), j1 = std::min(ifloor(vmax), Wd.j0 + Wd.bh - 1);
	if (i0 > i1 || j0 > j1)
		return;
	float inv = 1.0f / area;
	// the triangle's plane, n . q = k, in the mosaic basis: made at the
	// first pixel inside (most triangles are under a pixel in size, and
	// many hold no pixel centre at all)
	bool plane = false;
	float nx = 0, ny = 0, nz = 0, k = 0;
	for (int j = j0; j <= j1; j++) {
		float pv = (float)j;
		size_t jr = (size_t)(j - Wd.j0);
		float rh = Wd.rh[jr], rn = Wd.rn[jr];
		for (int i = i0; i <= i1; i++) {
			float pu = (float)i;
			float l0 = ((b.u - pu) * (c.v - pv) - (b.v - pv) * (c.u - pu)) * inv;
			float l1 = ((c.u - pu) * (a.v - pv) - (c.v - pv) * (a.u - pu)) * inv;
			float l2 = 1.0f - l0 - l1;
			// one branch, not three: the outcome is a coin toss at the
			// edges, and a mispredicted branch costs more than the tests
			if ((l0 < 0) | (l1 < 0) | (l2 < -1e-6f))
				continue;
			if (!plane) {
				float e1x = b.x - a.x, e1y = b.y - a.y, e1z = b.z - a.z;
				float e2x = c.x - a.x, e2y = c.y - a.y, e2z = c.z - a.z;
				nx = e1y * e2z - e1z * e2y;
				ny = e1z * e2x - e1x * e2z;
				nz = e1x * e2y - e1y * e2x;
				k = nx * a.x + ny * a.y + nz * a.z;
				plane = true;
			}
			size_t ic = (size_t)(i - Wd.i0);
			float dx, dy = rh, dz, dn;
			if (P == MOSAIC_CYLINDRICAL) {
				dx = Wd.cs[ic];
				dz = Wd.cc[ic];
				dn = rn;
			} else if (P == MOSAIC_SPHERICAL) {
				dx = rn * Wd.cs[ic];
				dz = rn * Wd.cc[ic];
				dn = 1;
			} else {
				dx = Wd.cs[ic];
				dz = 1;
				dn = std::sqrt(dx * dx + dy * dy + 1);
			}
			float den = nx * dx + ny * dy + nz * dz;
			if (den == 0)
				continue;
			float t = k / den;
			if (!(t > 0))
				continue;
			float r = t * dn;
			Cell &cl = Wd.cell[jr * (size_t)Wd.bw + ic];
			if (r < cl.r)
				cl = Cell{ r, l0 * a.sig + l1 * b.sig + l2 * c.sig, l0 * a.amp + l1 * b.amp + l2 * c.amp,
					   l0 * a.fe + l1 * b.fe + l2 * c.fe };
		}
	}
}

template <mosaic_projection P>
void raster_tris(const Verts &V, int w, int h, Window &Wd)
{
	const Tv *tv = V.tv.data();
	const uint8_t *tri = V.tri.data();
	for (int y = 0; y + 1 < h; y++)
		for (int x = 0; x + 1 < w; x++) {
			size_t ia = (size_t)y * (size_t)w + (size_t)x;
			uint8_t t = tri[ia];
			if (!t)
				continue;
			size_t ib = ia + 1, ic = ia + (size_t)w, id = ic + 1;
			if (t & 1)
				raster_tri<P>(Wd, tv[ia], tv[ib], tv[ic]);
			if (t & 2)
				raster_tri<P>(Wd, tv[ib], tv[id], tv[ic]);
		}
}

// Rasterises one frame into Wd: 1, 0 when nothing was hit, -E2BIG when its
// window alone would be over the size limits. Fills V's provisional pixels.
int raster_frame(const Ctx &C, const Grid &G, const Used &u, Verts &V, Window &Wd)
{
	const int w = C.lens().w, h = C.lens().h;
	const size_t n = (size_t)w * (size_t)h;
	float umin = INFINITY, umax = -INFINITY, vmin = INFINITY, vmax = -INFINITY;
	const bool planar = G.proj == MOSAIC_PLANAR;
	// a full turn: continuous about the frame's own axis
	double uaxis = G.full ? wrap_pi(u.theta_axis - G.a_ref) / G.du : 0;
	Tv *tv = V.tv.data();
	for (size_t i = 0; i < n; i++) {
		if (!V.used[i])
			continue;
		float pu, pv;
		if (planar) {
			pu = (float)((V.n1[i] - G.a_ref) * G.f);
			pv = (float)((V.n2[i] - G.b_ref) * G.f);
		} else {
			if (G.full)
				pu = (float)(uaxis + wrap_pi(V.n1[i] - u.theta_axis) / G.du);
			else
				pu = (float)(wrap_pi(V.n1[i] - G.a_ref) / G.du);
			pv = (float)((V.n2[i] - G.b_ref) / G.dv);
		}
		tv[i].u = pu;
		tv[i].v = pv;
		umin = std::min(umin, pu);
		umax = std::max(umax, pu);
		vmin = std::min(vmin, pv);
		vmax = std::max(vmax, pv);
	}
	if (!(umin <= umax))
		return 0;
	if (umax - umin > C.p->max_width || vmax - vmin > C.p->max_height)
		return -E2BIG;
	int i0 = (int)std::ceil(umin), i1 = (int)std::floor(umax);
	int j0 = (int)std::ceil(vmin), j1 = (int)std::floor(vmax);
	if (G.clip) {
		j0 = std::max(j0, 0);
		j1 = std::min(j1, G.H - 1);
		if (!G.full) {
			i0 = std::max(i0, 0);
			i1 = std::min(i1, G.W - 1);
		}
	}
	if (G.full && i1 - i0 + 1 > G.W)
		i1 = i0 + G.W - 1;
	if (i0 > i1 || j0 > j1)
		return 0;
	Wd.i0 = i0;
	Wd.j0 = j0;
	Wd.bw = i1 - i0 + 1;
	Wd.bh = j1 - j0 + 1;
	size_t nb = (size_t)Wd.bw * (size_t)Wd.bh;
	Wd.cell.assign(nb, Cell{ kInf, 0, 0, 0 });
	Wd.cs.resize((size_t)Wd.bw);
	Wd.cc.resize((size_t)Wd.bw);
	Wd.rh.resize((size_t)Wd.bh);
	Wd.rn.resize((size_t)Wd.bh);
	for (int i = 0; i < Wd.bw; i++) {
		int I = i + i0;
		if (planar) {
			Wd.cs[(size_t)i] = (float)(G.a_ref + I / G.f);
			Wd.cc[(size_t)i] = 1;
		} else {
			double th = G.a_ref + I * G.du;
			Wd.cs[(size_t)i] = (float)std::sin(th);
			Wd.cc[(size_t)i] = (float)std::cos(th);
		}
	}
	for (int j = 0; j < Wd.bh; j++) {
		int J = j + j0;
		if (planar) {
			Wd.rh[(size_t)j] = (float)(G.b_ref + J / G.f);
			Wd.rn[(size_t)j] = 1;
		} else if (G.proj == MOSAIC_CYLINDRICAL) {
			double hh = G.b_ref + J * G.dv;
			Wd.rh[(size_t)j] = (float)hh;
			Wd.rn[(size_t)j] = (float)std::sqrt(1 + hh * hh);
		} else {
			double ph = G.b_ref + J * G.dv;
			Wd.rh[(size_t)j] = (float)std::sin(ph);
			Wd.rn[(size_t)j] = (float)std::cos(ph);
		}
	}
	switch (G.proj) {
	case MOSAIC_CYLINDRICAL:
		raster_tris<MOSAIC_CYLINDRICAL>(V, w, h, Wd);
		break;
	case MOSAIC_SPHERICAL:
		raster_tris<MOSAIC_SPHERICAL>(V, w, h, Wd);
		break;
	case MOSAIC_PLANAR:
		raster_tris<MOSAIC_PLANAR>(V, w, h, Wd);
		break;
	}
	// the bounding box of the pixels hit
	int hi0 = INT32_MAX, hi1 = INT32_MIN, hj0 = INT32_MAX, hj1 = INT32_MIN;
	for (int j = 0; j < Wd.bh; j++) {
		const Cell *row = Wd.cell.data() + (size_t)j * (size_t)Wd.bw;
		int a = 0, e = Wd.bw - 1;
		while (a <= e && !(row[a].r < kInf))
			a++;
		if (a > e)
			continue;
		while (!(row[e].r < kInf))
			e--;
		hi0 = std::min(hi0, a + Wd.i0);
		hi1 = std::max(hi1, e + Wd.i0);
		hj0 = std::min(hj0, j + Wd.j0);
		hj1 = std::max(hj1, j + Wd.j0);
	}
	Wd.hi0 = hi0;
	Wd.hi1 = hi1;
	Wd.hj0 = hj0;
	Wd.hj1 = hj1;
	return Wd.hi0 <= Wd.hi1 ? 1 : 0;
}

// Per-thread scratch of build(): see there.
struct Scratch {
	Verts V;
	std::vector<Window> wins;
};

// --- fusion -----------------------------------------------------------------------

// The consensus of hits[0..n): marks the inliers, returns the fused range.
float fuse_pixel(const Hit *hs, int n, const mosaic_params &p, uint8_t *inl)
{
	const float k = (float)p.gate_sigma, ab = (float)p.gate_abs_m;
	if (n == 1) {
		inl[0] = 1;
		return hs[0].r;
	}
	// |r_i - r_j| <= k sqrt(s_i^2 + s_j^2) + ab, without the square root
	const float k2 = k * k;
	auto agree = [&](const Hit &x, const Hit &y) {
		float d = std::fabs(x.r - y.r) - ab;
		return d <= 0 || d * d <= k2 * (x.sig * x.sig + y.sig * y.sig);
	};
	int best = 0;
	float best_s = -1;
	for (int i = 0; i < n; i++) {
		float s = 0;
		for (int j = 0; j < n; j++)
			if (agree(hs[i], hs[j]))
				s += 1.0f / (hs[j].sig * hs[j].sig);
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
			float d = std::fabs(hs[j].r - mean) - ab;
			if (pass == 0)   // about the consensus hit, with both sigmas
				inl[j] = j == best || d <= 0 ||
					 d * d <= k2 * (hs[best].sig * hs[best].sig + hs[j].sig * hs[j].sig);
			else             // about the mean, with the hit's own
				inl[j] = d <= k * hs[j].sig;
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

// --- the stages -----------------------------------------------------------------
//
// build() runs them in order on one Build; each stage fills what the next
// reads, and any of them may stop the mosaic with -errno and a sentence.

struct Build {
	const tm_intrinsics &intr;
	const mosaic_params &p;
	mosaic *m;                        // the result, filled stage by stage
	std::vector<Used> used;           // the frames with a usable pose
	std::vector<Mat3> Rs;             // their poses, reference frame
	std::vector<Vec3> ts;
	Axis ax;
	Vec3 down, fwd;                   // the mosaic basis' axis and forward
	Ctx C;
	double pix = 0;                   // the angular pixel size
	Grid G;
	std::vector<Window> *wins = nullptr;   // one per live frame (the thread's scratch)
	std::vector<Used> live;           // the used frames that left a surface
	int W = 0, H = 0, ishift = 0, jshift = 0;   // the mosaic in the provisional grid
	// which windows cover each mosaic column (coff: offsets into cwin and
	// ccol, per column), and at which window column
	std::vector<uint32_t> coff;
	std::vector<uint16_t> cwin;
	std::vector<int32_t> ccol;
	// exposure: pairwise sums of log amplitude ratios, their counts, the gains
	bool gains = false;
	std::vector<double> Lsum, Ncnt, gain;
	std::vector<int> contrib;         // pixels each live frame is fused into

	Build(const tm_intrinsics &in, const mosaic_params &pp, mosaic *mm) : intr(in), p(pp), m(mm) {}

	// window column of mosaic column u in window Wd, or -1
	int win_col(const Window &Wd, int u) const
	{
		int I = u + ishift;
		if (G.full)
			I = Wd.i0 + ((I - Wd.i0) % W + W) % W;
		int c = I - Wd.i0;
		return c >= 0 && c < Wd.bw ? c : -1;
	}

	// the hits of pixel (u, v) into hs, in a fixed order: how many
	int gather(int u, int v, Hit *hs) const
	{
		int n_ = 0, J = v + jshift;
		for (uint32_t e = coff[(size_t)u]; e < coff[(size_t)u + 1]; e++) {
			const Window &Wd = (*wins)[cwin[e]];
			int rr = J - Wd.j0;
			if (rr < 0 || rr >= Wd.bh)
				continue;
			size_t o = (size_t)rr * (size_t)Wd.bw + (size_t)ccol[e];
			const Cell &cl = Wd.cell[o];
			if (!(cl.r < kInf))
				continue;
			hs[n_++] = Hit{ cwin[e], cl.r, cl.sig, cl.amp, cl.w };
		}
		return n_;
	}
};

int check_inputs(const tm_intrinsics &intr, const mosaic_input *in, int n, const mosaic_params &p, char *err,
		 size_t errlen)
{
	if (intr.width < 2 || intr.height < 2 || intr.width > 4096 || intr.height > 4096 || !(intr.fx > 0) ||
	    !(intr.fy > 0)) {
		tm_seterr(err, errlen, "mosaic: bad camera model (%dx%d, fx %g, fy %g)", intr.width, intr.height, intr.fx,
		       intr.fy);
		return -EINVAL;
	}
	if (n < 0 || (n > 0 && !in) || n > 65535) {
		tm_seterr(err, errlen, "mosaic: bad frame list (%d frames)", n);
		return -EINVAL;
	}
	if (p.projection != MOSAIC_CYLINDRICAL && p.projection != MOSAIC_SPHERICAL && p.projection != MOSAIC_PLANAR) {
		tm_seterr(err, errlen, "mosaic: unknown projection %d", (int)p.projection);
		return -EINVAL;
	}
	if (!(p.pixel_deg >= 0 && p.pixel_deg <= 10) || !(p.edge_rel >= 0) || !(p.edge_abs_m >= 0) ||
	    !(p.gate_sigma > 0) || !(p.gate_abs_m >= 0) || !(p.sigma_floor_m > 0) || !(p.feather_px >= 0) ||
	    !(p.falloff_power >= 0 && p.falloff_power <= 16) || p.max_width < 1 || p.max_height < 1 ||
	    (p.extent_set && !(p.az_max_deg > p.az_min_deg && p.el_max_deg > p.el_min_deg &&
			       std::isfinite(p.az_min_deg) && std::isfinite(p.az_max_deg) &&
			       std::isfinite(p.el_min_deg) && std::isfinite(p.el_max_deg) &&
			       p.az_max_deg - p.az_min_deg <= 360 + 1e-9))) {
		tm_seterr(err, errlen, "mosaic: a parameter is out of range");
		return -EINVAL;
	}
	return 0;
}

// Each input's report; the frames with a usable pose into B.used.
int take_frames(Build &B, const mosaic_input *in, int n, char *err, size_t errlen)
{
	for (int i = 0; i < n; i++) {
		mosaic_frame_report &fr = B.m->frames[i];
		fr.gain = 1;
		const tm_frame *f = in[i].frame;
		fr.index = f ? f->index : (uint32_t)i;
		Mat3 R;
		Vec3 t;
		if (!f || f->width != B.intr.width || f->height != B.intr.height || !f->depth || !f->amplitude)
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
			B.used.push_back(u);
			B.Rs.push_back(R);
			B.ts.push_back(t);
		}
	}
	if (B.used.empty()) {
		tm_seterr(err, errlen, "mosaic: none of the %d frames has a usable pose", n);
		return -EINVAL;
	}
	return 0;
}

// Stage 2: the axis, the basis, the centre; every used frame's pose into
// the mosaic basis.
int place(Build &B, char *err, size_t errlen)
{
	const mosaic_params &p = B.p;
	B.ax = fit_axis(B.Rs, B.ts, p);
	Ctx &C = B.C;
	C.in = &B.intr;
	C.p = &p;
	B.down = B.ax.dir;
	B.fwd = Vec3(0, 0, 1) - B.down.z() * B.down;
	if (B.fwd.norm() < 0.1)
		B.fwd = Vec3(1, 0, 0) - B.down.x() * B.down;  // looking along the axis
	B.fwd.normalize();
	Vec3 right = B.down.cross(B.fwd);
	if (p.projection == MOSAIC_PLANAR)
		C.B = Mat3::Identity();
	else {
		C.B.row(0) = right.transpose();
		C.B.row(1) = B.down.transpose();
		C.B.row(2) = B.fwd.transpose();
	}
	if (p.centre_set) {
		C.c = Vec3(p.centre[0], p.centre[1], p.centre[2]);
		if (!C.c.allFinite()) {
			tm_seterr(err, errlen, "mosaic: the centre given is not finite");
			return -EINVAL;
		}
	} else {
		double hsum = 0;
		for (const Vec3 &t : B.ts)
			hsum += B.down.dot(t - B.ax.point);
		C.c = B.ax.point + B.down * (hsum / (double)B.ts.size());
	}
	for (Used &u : B.used) {
		Mat3 R = u.A;
		Vec3 t = u.b;
		u.A = C.B * R;
		u.b = C.B * (t - C.c);
		Vec3 zc = u.A.col(2);
		u.theta_axis = std::atan2(zc.x(), zc.z());
	}
	return 0;
}

// Stage 1: the lens table, kept per thread for the next mosaic of the same
// camera (the worker makes one per scan): about 17 bytes per camera pixel.
const Lens &lens_for(const tm_intrinsics &intr, const mosaic_params &p)
{
	static thread_local Lens lens_cache;
	static thread_local tm_intrinsics lens_intr;
	static thread_local double lens_fall = -1, lens_feather = -1;
	if (lens_cache.w != intr.width || lens_cache.h != intr.height ||
	    memcmp(&lens_intr, &intr, sizeof(intr)) != 0 || lens_fall != p.falloff_power ||
	    lens_feather != p.feather_px) {
		lens_cache = Lens();
		build_lens(intr, p, lens_cache);
		lens_intr = intr;
		lens_fall = p.falloff_power;
		lens_feather = p.feather_px;
	}
	return lens_cache;
}

// The thread's vertex records and z-buffers, kept for the next mosaic as
// the lens table is: a mosaic of 8 frames otherwise faults in some 5 MB of
// fresh pages each time (a tenth of its time). Z-buffers of more than
// kKeepCells cells in all are given back after the mosaic (release_scratch),
// so that a large one (a full turn, a fine pixel) is not held for ever.
Scratch &scratch()
{
	static thread_local Scratch s;
	return s;
}

void release_scratch()
{
	std::vector<Window> &wins = scratch().wins;
	size_t cells = 0;
	for (const Window &Wd : wins)
		cells += Wd.cell.capacity();
	if (cells > kKeepCells)
		std::vector<Window>().swap(wins);
}

// Stages 3 and 4: the provisional grid from every frame's vertices (pass
// 1), then every frame's surface into it, one window each (pass 2).
int raster_frames(Build &B, char *err, size_t errlen)
{
	const mosaic_params &p = B.p;
	B.pix = p.pixel_deg > 0 ? p.pixel_deg * kPi / 180.0 : std::atan(1.0 / B.intr.fx);
	int rc = plan_grid(B.C, B.used, B.pix, B.G, err, errlen);
	if (rc < 0)
		return rc;
	Verts &V = scratch().V;
	std::vector<Window> &wins = scratch().wins;
	B.wins = &wins;
	size_t nw = 0;
	for (const Used &u : B.used) {
		if (wins.size() <= nw)
			wins.emplace_back();
		Window &Wd = wins[nw];
		int got = frame_vertices(B.C, u, V) == 0 ? 0 : raster_frame(B.C, B.G, u, V, Wd);
		if (got == -E2BIG) {
			tm_seterr(err, errlen, "mosaic: frame %u alone is over the limit %d x %d pixels (a larger pixel_deg?)",
			       u.f->index, p.max_width, p.max_height);
			return -E2BIG;
		}
		if (got == 0) {
			B.m->frames[u.input].status = MOSAIC_FRAME_NO_SURFACE;
			continue;
		}
		B.live.push_back(u);
		nw++;
	}
	wins.resize(nw);
	if (B.live.empty()) {
		tm_seterr(err, errlen, "mosaic: none of the %zu frames with a pose has a valid surface%s", B.used.size(),
		       B.G.clip ? " inside the extent" : "");
		return -EINVAL;
	}
	return 0;
}

// The extent (what the hits cover), the geometry, the output images.
int lay_out(Build &B, char *err, size_t errlen)
{
	const mosaic_params &p = B.p;
	const Grid &G = B.G;
	const std::vector<Window> &wins = *B.wins;
	int imin = INT32_MAX, imax = INT32_MIN, jmin = INT32_MAX, jmax = INT32_MIN;
	for (const Window &Wd : wins) {
		imin = std::min(imin, Wd.hi0);
		imax = std::max(imax, Wd.hi1);
		jmin = std::min(jmin, Wd.hj0);
		jmax = std::max(jmax, Wd.hj1);
	}
	int W, H, ishift, jshift;
	if (G.clip) {
		W = G.W;
		H = G.H;
		ishift = 0;
		jshift = 0;
	} else {
		H = jmax - jmin + 1;
		jshift = jmin;
		if (G.full) {
			W = G.W;
			ishift = wins[0].hi0;   // column 0: where the first frame begins
		} else {
			W = imax - imin + 1;
			ishift = imin;
		}
	}
	if ((long)W > p.max_width || (long)H > p.max_height) {
		tm_seterr(err, errlen, "mosaic: %d x %d pixels is over the limit %d x %d (a larger pixel_deg?)", W, H,
		       p.max_width, p.max_height);
		return -E2BIG;
	}
	B.W = W;
	B.H = H;
	B.ishift = ishift;
	B.jshift = jshift;
	mosaic *m = B.m;
	mosaic_geom &g = m->g;
	g.projection = p.projection;
	g.width = W;
	g.height = H;
	g.full_turn = G.full;
	for (int k = 0; k < 3; k++) {
		g.centre[k] = B.C.c(k);
		g.axis[k] = B.down(k);
		g.forward[k] = B.fwd(k);
	}
	if (p.projection == MOSAIC_PLANAR) {
		// x = a_ref + I / f and u = I - ishift: u0 = -ishift - a_ref f
		g.du = g.dv = G.f;
		g.u0 = -ishift - G.a_ref * G.f;
		g.v0 = -jshift - G.b_ref * G.f;
	} else {
		g.du = G.du;
		g.dv = G.dv;
		g.u0 = G.full ? wrap_pi(G.a_ref + ishift * G.du) : G.a_ref + ishift * G.du;
		g.v0 = G.b_ref + jshift * G.dv;
	}

	m->axis_source = B.ax.source;
	m->axis_fit_rms_m = B.ax.rms;
	m->pixel_rad = B.pix;
	const size_t np = (size_t)W * (size_t)H;
	m->range = (float *)calloc(np, sizeof(float));
	m->amplitude = (float *)calloc(np, sizeof(float));
	m->count = (uint8_t *)calloc(np, 1);
	m->frame_lo = (uint16_t *)calloc(np, sizeof(uint16_t));
	m->frame_hi = (uint16_t *)calloc(np, sizeof(uint16_t));
	if (!m->range || !m->amplitude || !m->count || !m->frame_lo || !m->frame_hi)
		return -ENOMEM;

	// which windows cover each mosaic column, and at which window column
	const size_t nl = B.live.size();
	B.coff.assign((size_t)W + 1, 0);
	for (size_t k = 0; k < nl; k++)
		for (int u = 0; u < W; u++)
			B.coff[(size_t)u + 1] += B.win_col(wins[k], u) >= 0;
	for (int u = 0; u < W; u++)
		B.coff[(size_t)u + 1] += B.coff[(size_t)u];
	B.cwin.assign(B.coff[(size_t)W], 0);
	B.ccol.assign(B.coff[(size_t)W], 0);
	std::vector<uint32_t> pos(B.coff.begin(), B.coff.end() - 1);
	for (size_t k = 0; k < nl; k++)
		for (int u = 0; u < W; u++) {
			int c = B.win_col(wins[k], u);
			if (c < 0)
				continue;
			B.cwin[pos[(size_t)u]] = (uint16_t)k;
			B.ccol[pos[(size_t)u]++] = c;
		}
	return 0;
}

// Stage 5a: each pixel's range from its hits (consensus, weighted mean),
// and, for the exposure gains, the log amplitude ratios of the hits that
// agree.
void fuse_ranges(Build &B)
{
	const mosaic_params &p = B.p;
	const Grid &G = B.G;
	mosaic *m = B.m;
	const int W = B.W, H = B.H;
	const size_t nl = B.live.size();
	// for the exposure gains: the camera centres in the mosaic basis, and
	// each column's and row's share of the pixels' rays (as the windows')
	std::vector<float> camc(3 * nl), colx((size_t)W), colz((size_t)W), rowy((size_t)H), rown((size_t)H);
	for (size_t k = 0; k < nl; k++)
		for (int a = 0; a < 3; a++)
			camc[3 * k + (size_t)a] = (float)B.live[k].b(a);
	for (int u = 0; u < W; u++) {
		int I = u + B.ishift;
		if (G.proj == MOSAIC_PLANAR) {
			colx[(size_t)u] = (float)(G.a_ref + I / G.f);
			colz[(size_t)u] = 1;
		} else {
			colx[(size_t)u] = (float)std::sin(G.a_ref + I * G.du);
			colz[(size_t)u] = (float)std::cos(G.a_ref + I * G.du);
		}
	}
	for (int v = 0; v < H; v++) {
		int J = v + B.jshift;
		if (G.proj == MOSAIC_PLANAR) {
			rowy[(size_t)v] = (float)(G.b_ref + J / G.f);
			rown[(size_t)v] = 1;
		} else if (G.proj == MOSAIC_CYLINDRICAL) {
			double hh = G.b_ref + J * G.dv;
			rowy[(size_t)v] = (float)hh;
			rown[(size_t)v] = (float)std::sqrt(1 + hh * hh);
		} else {
			rowy[(size_t)v] = (float)std::sin(G.b_ref + J * G.dv);
			rown[(size_t)v] = (float)std::cos(G.b_ref + J * G.dv);
		}
	}

	B.gains = p.exposure && nl >= 2 && nl <= (size_t)kMaxGainFrames;
	if (B.gains) {
		B.Lsum.assign(nl * nl, 0.0);
		B.Ncnt.assign(nl * nl, 0.0);
	}
	B.contrib.assign(nl, 0);
	std::vector<Hit> hs(nl);
	std::vector<uint8_t> inl(nl);
	std::vector<float> la(nl);
	int rejected = 0, valid = 0;
	for (int v = 0; v < H; v++)
		for (int u = 0; u < W; u++) {
			int cnt = B.gather(u, v, hs.data());
			if (!cnt)
				continue;
			size_t px = (size_t)v * (size_t)W + (size_t)u;
			float r = fuse_pixel(hs.data(), cnt, p, inl.data());
			int ni = 0;
			uint16_t lo = 0xffff, hi = 0;
			for (int j = 0; j < cnt; j++) {
				if (!inl[(size_t)j]) {
					rejected++;
					continue;
				}
				ni++;
				B.contrib[hs[(size_t)j].frame]++;
				lo = std::min(lo, hs[(size_t)j].frame);
				hi = std::max(hi, hs[(size_t)j].frame);
			}
			if (B.gains && ni >= 2) {
				// Each hit's amplitude times its squared range from its own
				// camera: the same surface seen from two stops differs by
				// the range (the lens sits a lever arm off the axis), not
				// only by the exposure.
				float dx = colx[(size_t)u], dy = rowy[(size_t)v], dz = colz[(size_t)u], dn = rown[(size_t)v];
				if (G.proj == MOSAIC_SPHERICAL) {
					dx *= dn;
					dz *= dn;
					dn = 1;
				} else if (G.proj == MOSAIC_PLANAR) {
					dn = std::sqrt(dx * dx + dy * dy + 1);
				}
				const float sr = r / dn, px_ = sr * dx, py_ = sr * dy, pz_ = sr * dz;
				for (int j = 0; j < cnt; j++) {
					if (!inl[(size_t)j])
						continue;
					const float *cc = &camc[3 * (size_t)hs[(size_t)j].frame];
					float ex = px_ - cc[0], ey = py_ - cc[1], ez = pz_ - cc[2];
					const float a = hs[(size_t)j].amp;
					la[(size_t)j] = a >= 1 ? std::log(a * (ex * ex + ey * ey + ez * ez)) : NAN;
				}
				for (int j = 0; j < cnt; j++) {
					if (!inl[(size_t)j] || std::isnan(la[(size_t)j]))
						continue;
					for (int q = j + 1; q < cnt; q++) {
						if (!inl[(size_t)q] || std::isnan(la[(size_t)q]))
							continue;
						float lr = la[(size_t)j] - la[(size_t)q];
						if (std::fabs(lr) > 1.5f)
							continue;   // a glint or a mismatch, not exposure
						size_t e = (size_t)hs[(size_t)j].frame * nl + hs[(size_t)q].frame;
						B.Lsum[e] += lr;
						B.Ncnt[e] += 1;
					}
				}
			}
			m->range[px] = r;
			m->count[px] = (uint8_t)std::min(ni, 255);
			m->frame_lo[px] = (uint16_t)B.live[lo].input;
			m->frame_hi[px] = (uint16_t)B.live[hi].input;
			valid++;
		}
	m->valid = valid;
	m->rejected_hits = rejected;
}

// Stage 5b: exposure, log gains g with g_i - g_j = mean log(a_i / a_j),
// g_0 = 0; every live frame's report.
void solve_gains(Build &B)
{
	const size_t nl = B.live.size();
	B.gain.assign(nl, 1.0);
	if (B.gains) {
		const Eigen::Index N = (Eigen::Index)nl;
		Eigen::MatrixXd M = Eigen::MatrixXd::Zero(N, N);
		Eigen::VectorXd rhs = Eigen::VectorXd::Zero(N);
		double total = 0;
		for (Eigen::Index i = 0; i < N; i++)
			for (Eigen::Index j = 0; j < N; j++) {
				double c = B.Ncnt[(size_t)(i * N + j)];
				if (c <= 0)
					continue;
				double mlr = B.Lsum[(size_t)(i * N + j)] / c;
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
			Eigen::VectorXd gv = M.ldlt().solve(rhs);
			if (gv.allFinite())
				for (Eigen::Index i = 0; i < N; i++)
					B.gain[(size_t)i] = std::exp(std::max(-5.0, std::min(5.0, gv(i))));
		}
	}
	for (size_t k = 0; k < nl; k++) {
		mosaic_frame_report &fr = B.m->frames[B.live[k].input];
		fr.status = MOSAIC_FRAME_USED;
		fr.gain = B.gain[k];
		fr.pixels = B.contrib[k];
	}
	B.m->frames_used = (int)nl;
}

// Stage 5c: the amplitude, with the gains, feathered, from the hits that
// agree with the fused range (the fusion's last test), swept window by
// window: each window cell is one mosaic pixel's hit, and windows in order
// add up at every pixel in the order the fusion gathers them (no second
// gather).
void fuse_amplitude(Build &B)
{
	const mosaic_params &p = B.p;
	mosaic *m = B.m;
	const int W = B.W, H = B.H;
	const size_t nl = B.live.size(), np = (size_t)W * (size_t)H;
	std::vector<float> igain(nl);
	for (size_t k = 0; k < nl; k++)
		igain[k] = (float)(1.0 / B.gain[k]);
	const float gk = (float)p.gate_sigma, gab = (float)p.gate_abs_m;
	std::vector<float> swv(np, 0.0f);
	float *swa = m->amplitude;
	for (size_t k = 0; k < nl; k++) {
		const Window &Wd = (*B.wins)[k];
		const float ig = igain[k];
		for (int rr = 0; rr < Wd.bh; rr++) {
			int v = rr + Wd.j0 - B.jshift;
			if (v < 0 || v >= H)
				continue;
			const Cell *row = Wd.cell.data() + (size_t)rr * (size_t)Wd.bw;
			for (int c = 0; c < Wd.bw; c++) {
				const Cell &h = row[c];
				if (!(h.r < kInf))
					continue;
				int u = c + Wd.i0 - B.ishift;
				if (B.G.full)
					u = (u % W + W) % W;
				else if (u < 0 || u >= W)
					continue;
				size_t px = (size_t)v * (size_t)W + (size_t)u;
				float r = m->range[px];
				if (!(r > 0) || !(std::fabs(h.r - r) <= gk * h.sig + gab + 1e-4f))
					continue;
				float wj = std::max(h.w, 1e-3f);
				swv[px] += wj;
				swa[px] += wj * h.amp * ig;
			}
		}
	}
	for (size_t px = 0; px < np; px++)
		swa[px] = swv[px] > 0 ? swa[px] / swv[px] : 0.0f;
}

int build(const tm_intrinsics &intr, const mosaic_input *in, int n, const mosaic_params &p, mosaic **out,
	  char *err, size_t errlen)
{
	double t_start = clock_mono_ms();
	int rc = check_inputs(intr, in, n, p, err, errlen);
	if (rc < 0)
		return rc;
	std::unique_ptr<mosaic, void (*)(mosaic *)> m((mosaic *)calloc(1, sizeof(mosaic)), mosaic_free);
	if (!m)
		return -ENOMEM;
	m->nframes = n;
	m->frames = (mosaic_frame_report *)calloc((size_t)std::max(n, 1), sizeof(mosaic_frame_report));
	if (!m->frames)
		return -ENOMEM;
	Build B(intr, p, m.get());
	if ((rc = take_frames(B, in, n, err, errlen)) < 0 || (rc = place(B, err, errlen)) < 0)
		return rc;
	B.C.lensp = &lens_for(intr, p);
	if ((rc = raster_frames(B, err, errlen)) < 0 || (rc = lay_out(B, err, errlen)) < 0)
		return rc;
	fuse_ranges(B);
	solve_gains(B);
	fuse_amplitude(B);
	release_scratch();
	m->ms = clock_mono_ms() - t_start;
	*out = m.release();
	return 0;
}

} // namespace

// --- the C face ---------------------------------------------------------------------

extern "C" {

const char *mosaic_axis_source_name(enum mosaic_axis_source s)
{
	switch (s) {
	case MOSAIC_AXIS_CALIBRATION:
		return "calibration";
	case MOSAIC_AXIS_POSES:
		return "poses";
	case MOSAIC_AXIS_CAMERA_Y:
		return "camera_y";
	case MOSAIC_AXIS_SCAN_RIG:
		return "scan_rig";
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
	p->wrap_reject = true;
	p->max_width = 4096;
	p->max_height = 4096;
}

int mosaic_build(const struct tm_intrinsics *intr, const struct mosaic_input *in, int n,
		 const struct mosaic_params *p, struct mosaic **out, char *err, size_t errlen)
{
	if (!intr || !p || !out) {
		tm_seterr(err, errlen, "mosaic: missing argument");
		return -EINVAL;
	}
	*out = nullptr;
	try {
		return build(*intr, in, n, *p, out, err, errlen);
	} catch (const std::bad_alloc &) {
		tm_seterr(err, errlen, "mosaic: out of memory");
		return -ENOMEM;
	} catch (...) {
		tm_seterr(err, errlen, "mosaic: internal error");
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

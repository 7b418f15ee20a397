/* intrinsics.cpp - the OpenCV camera model from an SR4000's own rays.
 *
 * MESA's SR_CoordTrfFlt turns each pixel's distance into x, y, z with the
 * camera's factory calibration, so x/z and y/z of a recorded frame are that
 * calibration's undistorted ray of every pixel. Fitting
 *     r2 = X^2 + Y^2,  k = 1 + k1 r2 + k2 r2^2 + k3 r2^3
 *     u = fx (X k + 2 p1 X Y + p2 (r2 + 2 X^2)) + cx
 *     v = fy (Y k + p1 (r2 + 2 Y^2) + 2 p2 X Y) + cy
 * to (column, row) recovers the model in OpenCV's terms. u is linear in
 * (fx, fx k1, fx k2, fx k3, fx p1, fx p2, cx) and v likewise, which gives a
 * closed-form start; Levenberg-Marquardt then fits the nine together.
 * Pixels whose ray disagrees with the fit (wrapped or near-zero readings,
 * where x/z is noise, or a damaged value) are dropped and the fit repeated. */
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/QR>

#include "tofmosaic/vision/vision.h"

namespace {

struct Obs {
	double X, Y, u, v;
};

/* fx, fy, cx, cy, k1, k2, p1, p2, k3: the order of tm_intrinsics */
using Params = Eigen::Matrix<double, 9, 1>;

const int kMinPixels = 100;
/* Slopes beyond this (76 degrees off axis) are not rays of this camera. */
const double kMaxSlope = 4.0;
/* Residuals above max(kOutlierSigmas robust sigma, kOutlierFloorPx) are
 * dropped; the floor keeps a near-perfect fit from trimming good pixels. */
const double kOutlierSigmas = 5.0, kOutlierFloorPx = 0.5;
/* One lens's rays fit the model to a fraction of a pixel (an SR4000's to
 * about 0.1 px); a fit worse than this explains nothing. */
const double kMaxRmsPx = 1.0;

void project(const Params &P, const Obs &o, double *u, double *v, Eigen::Matrix<double, 2, 9> *J)
{
	double X = o.X, Y = o.Y, r2 = X * X + Y * Y, r4 = r2 * r2, r6 = r4 * r2;
	double k = 1 + P[4] * r2 + P[5] * r4 + P[8] * r6;
	double xd = X * k + 2 * P[6] * X * Y + P[7] * (r2 + 2 * X * X);
	double yd = Y * k + P[6] * (r2 + 2 * Y * Y) + 2 * P[7] * X * Y;
	*u = P[0] * xd + P[2];
	*v = P[1] * yd + P[3];
	if (!J)
		return;
	J->setZero();
	(*J)(0, 0) = xd;
	(*J)(0, 2) = 1;
	(*J)(0, 4) = P[0] * X * r2;
	(*J)(0, 5) = P[0] * X * r4;
	(*J)(0, 6) = P[0] * 2 * X * Y;
	(*J)(0, 7) = P[0] * (r2 + 2 * X * X);
	(*J)(0, 8) = P[0] * X * r6;
	(*J)(1, 1) = yd;
	(*J)(1, 3) = 1;
	(*J)(1, 4) = P[1] * Y * r2;
	(*J)(1, 5) = P[1] * Y * r4;
	(*J)(1, 6) = P[1] * (r2 + 2 * Y * Y);
	(*J)(1, 7) = P[1] * 2 * X * Y;
	(*J)(1, 8) = P[1] * Y * r6;
}

double sq_error(const Params &P, const Obs &o)
{
	double u, v;
	project(P, o, &u, &v, nullptr);
	return (u - o.u) * (u - o.u) + (v - o.v) * (v - o.v);
}

double cost(const Params &P, const std::vector<Obs> &obs)
{
	double c = 0;
	for (const Obs &o : obs)
		c += sq_error(P, o);
	return c;
}

/* The closed-form start: two linear least-squares problems. */
bool linear_start(const std::vector<Obs> &obs, Params *P)
{
	size_t n = obs.size();
	Eigen::MatrixXd A(n, 7), B(n, 7);
	Eigen::VectorXd bu(n), bv(n);
	for (size_t i = 0; i < n; i++) {
		double X = obs[i].X, Y = obs[i].Y, r2 = X * X + Y * Y;
		A.row(i) << X, X * r2, X * r2 * r2, X * r2 * r2 * r2, 2 * X * Y, r2 + 2 * X * X, 1;
		B.row(i) << Y, Y * r2, Y * r2 * r2, Y * r2 * r2 * r2, r2 + 2 * Y * Y, 2 * X * Y, 1;
		bu[i] = obs[i].u;
		bv[i] = obs[i].v;
	}
	Eigen::VectorXd a = A.colPivHouseholderQr().solve(bu), b = B.colPivHouseholderQr().solve(bv);
	if (!a.allFinite() || !b.allFinite() || !(std::fabs(a[0]) > 1e-9) || !(std::fabs(b[0]) > 1e-9))
		return false;
	(*P)[0] = a[0];
	(*P)[1] = b[0];
	(*P)[2] = a[6];
	(*P)[3] = b[6];
	(*P)[4] = 0.5 * (a[1] / a[0] + b[1] / b[0]);
	(*P)[5] = 0.5 * (a[2] / a[0] + b[2] / b[0]);
	(*P)[6] = 0.5 * (a[4] / a[0] + b[4] / b[0]);
	(*P)[7] = 0.5 * (a[5] / a[0] + b[5] / b[0]);
	(*P)[8] = 0.5 * (a[3] / a[0] + b[3] / b[0]);
	return P->allFinite();
}

bool levenberg_marquardt(const std::vector<Obs> &obs, Params *P)
{
	double c = cost(*P, obs), lambda = 1e-3;
	for (int it = 0; it < 100; it++) {
		Eigen::Matrix<double, 9, 9> H = Eigen::Matrix<double, 9, 9>::Zero();
		Params g = Params::Zero();
		for (const Obs &o : obs) {
			double u, v;
			Eigen::Matrix<double, 2, 9> J;
			project(*P, o, &u, &v, &J);
			Eigen::Vector2d r(u - o.u, v - o.v);
			H.noalias() += J.transpose() * J;
			g.noalias() += J.transpose() * r;
		}
		bool accepted = false, done = false;
		for (int tries = 0; tries < 20 && !accepted; tries++) {
			Eigen::Matrix<double, 9, 9> A = H;
			A.diagonal() += lambda * H.diagonal().cwiseMax(1e-12);
			Params dx = A.ldlt().solve(-g);
			if (!dx.allFinite())
				return false;
			Params P2 = *P + dx;
			double c2 = cost(P2, obs);
			if (c2 <= c) {
				accepted = true;
				done = c - c2 <= 1e-13 * c;
				*P = P2;
				c = c2;
				lambda = std::max(lambda * 0.1, 1e-12);
			} else {
				lambda *= 10;
			}
		}
		if (!accepted || done)
			break;
	}
	return P->allFinite();
}

int fit(const float *x, const float *y, const float *z, int width, int height, struct tm_intrinsics *out,
	double *rms_px)
{
	if (!x || !y || !z || !out || width < 1 || height < 1 || width > 4096 || height > 4096)
		return -EINVAL;
	std::vector<Obs> all;
	all.reserve((size_t)width * height);
	for (int v = 0; v < height; v++) {
		for (int u = 0; u < width; u++) {
			size_t i = (size_t)v * width + u;
			double X = (double)x[i] / z[i], Y = (double)y[i] / z[i];
			if (!(z[i] > 0) || !std::isfinite(X) || !std::isfinite(Y) || std::fabs(X) > kMaxSlope ||
			    std::fabs(Y) > kMaxSlope)
				continue;
			all.push_back(Obs{ X, Y, (double)u, (double)v });
		}
	}
	if ((int)all.size() < kMinPixels)
		return -EINVAL;

	Params P;
	if (!linear_start(all, &P))
		return -EINVAL;
	std::vector<Obs> kept = all;
	for (int round = 0; round < 5; round++) {
		if (!levenberg_marquardt(kept, &P))
			return -EINVAL;
		std::vector<double> e(all.size());
		for (size_t i = 0; i < all.size(); i++)
			e[i] = std::sqrt(sq_error(P, all[i]));
		std::vector<double> sorted = e;
		std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
		double limit = std::max(kOutlierSigmas * 1.4826 * sorted[sorted.size() / 2], kOutlierFloorPx);
		std::vector<Obs> next;
		next.reserve(all.size());
		for (size_t i = 0; i < all.size(); i++)
			if (e[i] <= limit)
				next.push_back(all[i]);
		bool same = next.size() == kept.size();
		kept.swap(next);
		/* most pixels must agree on one lens, or these are not one camera's rays */
		if (kept.size() < std::max((size_t)kMinPixels, all.size() / 2))
			return -EINVAL;
		if (same && round > 0)
			break;
	}
	if (!levenberg_marquardt(kept, &P))
		return -EINVAL;
	if (!(P[0] > 0) || !(P[1] > 0))
		return -EINVAL; /* rays that shrink as the column grows: axes not OpenCV's */
	double rms = std::sqrt(cost(P, kept) / (double)kept.size());
	if (!(rms <= kMaxRmsPx))
		return -EINVAL;

	out->width = width;
	out->height = height;
	out->fx = P[0];
	out->fy = P[1];
	out->cx = P[2];
	out->cy = P[3];
	out->dist[0] = P[4];
	out->dist[1] = P[5];
	out->dist[2] = P[6];
	out->dist[3] = P[7];
	out->dist[4] = P[8];
	if (rms_px)
		*rms_px = rms;
	return 0;
}

} // namespace

int vis_fit_intrinsics(const float *x, const float *y, const float *z, int width, int height,
		       struct tm_intrinsics *out, double *rms_px)
{
	try {
		return fit(x, y, z, width, height, out, rms_px);
	} catch (...) {
		return -EIO;
	}
}

/* lens.cpp - the OpenCV camera model (pinhole + k1 k2 p1 p2 k3), pixel (0,0)
 * the centre of the top-left pixel. The SR4000's barrel is strong (k1 about
 * -0.85), so the inverse is Newton's method with a damped step, and the
 * forward map is only trusted inside the radius the image itself reaches
 * (beyond it the polynomial folds back into the image). */
#include <cerrno>
#include <cmath>
#include <new>
#include <string>

#include "tofmosaic/vision/vision.h"
#include "vision/vision_internal.hpp"

namespace tmv {

namespace {

void distort_jac(const double *k, double x, double y, double *ox, double *oy, double jac[4])
{
	double k1 = k[0], k2 = k[1], p1 = k[2], p2 = k[3], k3 = k[4];
	double r2 = x * x + y * y;
	double rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
	*ox = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
	*oy = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
	if (!jac)
		return;
	double drad = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
	jac[0] = rad + 2.0 * x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x;
	jac[1] = 2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y;
	jac[2] = jac[1];
	jac[3] = rad + 2.0 * y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x;
}

bool finite(double v)
{
	return std::isfinite(v);
}

struct RayCache {
	Lens lens;
	bool have = false;
	std::vector<Eigen::Vector2f> rays;
	double max_r2 = 0;
};

bool same_lens(const Lens &a, const Lens &b)
{
	if (a.width != b.width || a.height != b.height || a.fx != b.fx || a.fy != b.fy || a.cx != b.cx ||
	    a.cy != b.cy)
		return false;
	for (int i = 0; i < 5; i++)
		if (a.k[i] != b.k[i])
			return false;
	return true;
}

/* One cache per thread: the worker builds it once per camera model. */
RayCache &cache_for(const Lens &l)
{
	thread_local RayCache c;
	if (c.have && same_lens(c.lens, l))
		return c;
	c.have = false;
	c.lens = l;
	c.rays.assign((size_t)l.width * (size_t)l.height, Eigen::Vector2f(NAN, NAN));
	double r2max = 0;
	for (int v = 0; v < l.height; v++)
		for (int u = 0; u < l.width; u++) {
			Vec2 xy;
			if (!lens_unproject(l, u, v, &xy))
				continue;
			c.rays[(size_t)v * (size_t)l.width + (size_t)u] = xy.cast<float>();
			r2max = std::max(r2max, xy.squaredNorm());
		}
	c.max_r2 = r2max * 1.21;
	c.have = true;
	return c;
}

} /* namespace */

bool lens_from_intrinsics(const tm_intrinsics &in, Lens *out, std::string *why)
{
	if (in.width < 16 || in.height < 16 || in.width > 4096 || in.height > 4096) {
		*why = "the camera model's size " + std::to_string(in.width) + "x" + std::to_string(in.height) +
		       " is not plausible";
		return false;
	}
	bool ok = finite(in.fx) && finite(in.fy) && finite(in.cx) && finite(in.cy);
	for (int i = 0; i < 5; i++)
		ok = ok && finite(in.dist[i]) && std::fabs(in.dist[i]) < 100;
	if (!ok) {
		*why = "the camera model has a value that is not finite (or a distortion term over 100)";
		return false;
	}
	if (!(in.fx > 1 && in.fy > 1 && in.fx < 1e5 && in.fy < 1e5)) {
		*why = "the camera model's focal lengths must be between 1 and 1e5 px";
		return false;
	}
	if (!(std::fabs(in.cx) < 4.0 * in.width && std::fabs(in.cy) < 4.0 * in.height)) {
		*why = "the camera model's principal point is far outside the image";
		return false;
	}
	out->width = in.width;
	out->height = in.height;
	out->fx = in.fx;
	out->fy = in.fy;
	out->cx = in.cx;
	out->cy = in.cy;
	for (int i = 0; i < 5; i++)
		out->k[i] = in.dist[i];
	return true;
}

Vec2 lens_distort(const Lens &l, const Vec2 &xy)
{
	double ox, oy;
	distort_jac(l.k, xy.x(), xy.y(), &ox, &oy, nullptr);
	return Vec2(ox, oy);
}

bool lens_project(const Lens &l, const Vec3 &p, Vec2 *uv, double margin)
{
	if (!(p.z() > 1e-6))
		return false;
	double x = p.x() / p.z(), y = p.y() / p.z();
	if (x * x + y * y > lens_max_r2(l))
		return false;
	double ox, oy;
	distort_jac(l.k, x, y, &ox, &oy, nullptr);
	double u = l.fx * ox + l.cx, v = l.fy * oy + l.cy;
	if (!(u >= -margin && v >= -margin && u <= l.width - 1 + margin && v <= l.height - 1 + margin))
		return false;
	*uv = Vec2(u, v);
	return true;
}

bool lens_unproject(const Lens &l, double u, double v, Vec2 *xy)
{
	double tx = (u - l.cx) / l.fx, ty = (v - l.cy) / l.fy;
	double x = tx, y = ty, fx, fy, jac[4];
	distort_jac(l.k, x, y, &fx, &fy, jac);
	double res = std::hypot(fx - tx, fy - ty);
	for (int it = 0; it < 60 && res > 1e-12; it++) {
		double det = jac[0] * jac[3] - jac[1] * jac[2];
		if (!(det > 1e-9))
			return false;
		double ex = fx - tx, ey = fy - ty;
		double dx = (jac[3] * ex - jac[1] * ey) / det, dy = (-jac[2] * ex + jac[0] * ey) / det;
		double step = 1.0;
		for (int half = 0; half < 30; half++, step *= 0.5) {
			double nx = x - step * dx, ny = y - step * dy, gx, gy;
			distort_jac(l.k, nx, ny, &gx, &gy, nullptr);
			if (std::hypot(gx - tx, gy - ty) < res || half == 29) {
				x = nx;
				y = ny;
				break;
			}
		}
		distort_jac(l.k, x, y, &fx, &fy, jac);
		res = std::hypot(fx - tx, fy - ty);
	}
	if (!(res < 1e-10) || !(jac[0] * jac[3] - jac[1] * jac[2] > 0))
		return false;
	*xy = Vec2(x, y);
	return true;
}

const std::vector<Eigen::Vector2f> &lens_ray_table(const Lens &l)
{
	return cache_for(l).rays;
}

double lens_max_r2(const Lens &l)
{
	return cache_for(l).max_r2;
}

} /* namespace tmv */

extern "C" int vis_pixel_rays(const struct tm_intrinsics *intr, float *xy)
{
	if (!intr || !xy)
		return -EINVAL;
	try {
		tmv::Lens l;
		std::string why;
		if (!tmv::lens_from_intrinsics(*intr, &l, &why))
			return -EINVAL;
		const std::vector<Eigen::Vector2f> &rays = tmv::lens_ray_table(l);
		for (size_t i = 0; i < rays.size(); i++) {
			xy[2 * i] = rays[i].x();
			xy[2 * i + 1] = rays[i].y();
		}
		return 0;
	} catch (const std::bad_alloc &) {
		return -ENOMEM;
	}
}

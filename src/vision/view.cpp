/* view.cpp - one frame made ready for registration (struct vis_view): the
 * organised grid of undistorted 3D points with their noise, masks and
 * normals, the feature image, and the keypoints lifted to 3D.
 *
 * Masks. A pixel is used only with a depth, amplitude bit 15 clear,
 * enough confidence and an amplitude that fits its range (not wrapped past
 * the non-ambiguity range, see build_grid). Flying pixels (a mixture of two surfaces at a depth
 * edge) and the pixels next to them are dropped: wherever two 4-neighbours
 * differ by more than a steep surface and the noise explain (1.5 % of the
 * range + 3.5 sigma), both are edge pixels, and the band is grown by one
 * pixel on either side.
 *
 * Normals. One pixel's neighbours are too noisy for a normal (4 mm of noise
 * over a 5 mm pixel footprint), so the points are first averaged over 5 x 5
 * valid pixels (the edge band keeps the average on one surface), and the
 * normal is the cross product of central differences 2 pixels apart on the
 * averaged grid: a 9 x 9 support. */
#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <new>

#include <opencv2/imgproc.hpp>

#include "vision/vision_internal.hpp"

namespace tmv {

float depth_sigma(double z, int conf)
{
	double floor_m = 0.001 * (z / 1.3) * (z / 1.3) + 0.0005;
	if (conf < 0)
		return (float)std::max(0.004 * (z / 1.3) * (z / 1.3), floor_m);
	if (conf <= 0)
		return INFINITY;
	double q = 65535.0 / (double)conf - 1.0;
	double s = 0.05 * std::sqrt(std::max(q, 0.0));
	return (float)std::max(s, floor_m);
}

namespace {

void build_grid(const Lens &lens, const tm_frame &f, const vis_params &p, Grid *g, std::vector<float> *radial,
		std::vector<float> *cos_off, std::vector<uint8_t> *ampok)
{
	const int w = f.width, h = f.height;
	const size_t n = (size_t)w * (size_t)h;
	const auto &rays = lens_ray_table(lens);
	g->w = w;
	g->h = h;
	g->p.assign(n, Vec3f::Zero());
	g->n.assign(n, Vec3f::Zero());
	g->sigma.assign(n, INFINITY);
	g->flags.assign(n, 0);
	radial->assign(n, 0.0f);
	cos_off->assign(n, 1.0f);
	ampok->assign(n, 0);
	const double minc = p.min_confidence;
	for (size_t i = 0; i < n; i++) {
		const Eigen::Vector2f &r = rays[i];
		if (!std::isfinite(r.x()))
			continue;
		float rn = std::sqrt(r.squaredNorm() + 1.0f);
		(*cos_off)[i] = 1.0f / rn;
		uint16_t d = f.depth[i];
		if (!d || (f.amplitude[i] & TM_AMP_SATURATED))
			continue;
		int conf = f.confidence ? (int)f.confidence[i] : -1;
		if (conf >= 0 && conf < minc)
			continue;
		float z = (float)d * 1e-3f;
		g->p[i] = Vec3f(r.x() * z, r.y() * z, z);
		g->sigma[i] = depth_sigma(z, conf);
		if (!std::isfinite(g->sigma[i]))
			continue;
		g->flags[i] = PX_DEPTH;
		(*radial)[i] = z * rn;
		(*ampok)[i] = 1;
	}

	/* range wrap: past the non-ambiguity range a surface reads nearer than
	 * it is, while its amplitude stays that of the far surface, so A r^2 / F
	 * (the reflectance, see amplitude.cpp) comes out 1/100 .. 1/1000 of
	 * the frame's. Real surfaces reach 1/70 of its upper quartile only when
	 * both dark (5 %) and grazing (75 degrees); the simulated room's wrapped
	 * pixels stay below 1/48, its real ones above 1/36 (all but 0.1 %). */
	{
		std::vector<float> refl(n, 0.0f), vals;
		vals.reserve(n);
		for (size_t i = 0; i < n; i++) {
			if (!(g->flags[i] & PX_DEPTH))
				continue;
			float c2 = (*cos_off)[i] * (*cos_off)[i];
			refl[i] = (float)(f.amplitude[i] & 0x7fffu) * (*radial)[i] * (*radial)[i] / (c2 * c2);
			vals.push_back(refl[i]);
		}
		if (!vals.empty()) {
			size_t q = (vals.size() * 3) / 4;
			std::nth_element(vals.begin(), vals.begin() + (std::ptrdiff_t)q, vals.end());
			float thr = vals[q] / 40.0f;
			for (size_t i = 0; i < n; i++)
				if ((g->flags[i] & PX_DEPTH) && refl[i] < thr) {
					g->flags[i] = 0;
					(*ampok)[i] = 0;
				}
		}
	}

	/* depth edges: both sides of every jump, grown by one pixel */
	cv::Mat edge_m = cv::Mat::zeros(h, w, CV_8U);
	uint8_t *edge = edge_m.ptr<uint8_t>(0);
	auto jump = [&](size_t a, size_t b) {
		if (!(g->flags[a] & PX_DEPTH) || !(g->flags[b] & PX_DEPTH))
			return;
		float za = g->p[a].z(), zb = g->p[b].z();
		float sa = g->sigma[a], sb = g->sigma[b];
		float thr = 0.015f * std::max(za, zb) + 3.5f * std::sqrt(sa * sa + sb * sb);
		if (std::fabs(za - zb) > thr)
			edge[a] = edge[b] = 1;
	};
	for (int v = 0; v < h; v++)
		for (int u = 0; u < w; u++) {
			size_t i = g->idx(u, v);
			if (u + 1 < w)
				jump(i, i + 1);
			if (v + 1 < h)
				jump(i, i + (size_t)w);
		}
	/* the band grown by one pixel: a 3 x 3 dilation (the image's border
	 * adds nothing) */
	cv::Mat near_m;
	cv::dilate(edge_m, near_m, cv::Mat(), cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, cv::Scalar(0));
	const uint8_t *near_edge = near_m.ptr<uint8_t>(0);
	int valid = 0;
	for (int v = 0; v < h; v++)
		for (int u = 0; u < w; u++) {
			size_t i = g->idx(u, v);
			if (!(g->flags[i] & PX_DEPTH))
				continue;
			if (!near_edge[i]) {
				g->flags[i] |= PX_VALID;
				valid++;
			}
		}
	g->valid = valid;

	/* normals from the 5 x 5 average */
	cv::Mat acc(h, w, CV_32FC4);
	for (int v = 0; v < h; v++) {
		cv::Vec4f *row = acc.ptr<cv::Vec4f>(v);
		for (int u = 0; u < w; u++) {
			size_t i = g->idx(u, v);
			if (g->flags[i] & PX_VALID)
				row[u] = cv::Vec4f(g->p[i].x(), g->p[i].y(), g->p[i].z(), 1.0f);
			else
				row[u] = cv::Vec4f(0, 0, 0, 0);
		}
	}
	cv::Mat sm;
	cv::blur(acc, sm, cv::Size(5, 5), cv::Point(-1, -1), cv::BORDER_CONSTANT);
	auto smooth = [&](int u, int v, Vec3f *out) {
		const cv::Vec4f &s = sm.at<cv::Vec4f>(v, u);
		if (s[3] < 0.5f || !(g->flags[g->idx(u, v)] & PX_VALID))
			return false;
		*out = Vec3f(s[0], s[1], s[2]) / s[3];
		return true;
	};
	cv::Mat sm3;
	cv::blur(acc, sm3, cv::Size(3, 3), cv::Point(-1, -1), cv::BORDER_CONSTANT);
	g->ps.assign(n, Vec3f::Zero());
	g->sigma_s.assign(n, INFINITY);
	const int d = 2;
	for (int v = d; v < h - d; v++)
		for (int u = d; u < w - d; u++) {
			size_t i = g->idx(u, v);
			if (!(g->flags[i] & PX_VALID))
				continue;
			Vec3f l, r, t, b;
			if (!smooth(u - d, v, &l) || !smooth(u + d, v, &r) || !smooth(u, v - d, &t) ||
			    !smooth(u, v + d, &b))
				continue;
			Vec3f nn = (r - l).cross(b - t);
			float len = nn.norm();
			if (!(len > 1e-12f))
				continue;
			nn /= len;
			if (nn.dot(g->p[i]) > 0)
				nn = -nn;
			g->n[i] = nn;
			g->flags[i] |= PX_NORMAL;
			/* the average of the valid points of the 3 x 3 window: on the
			 * pixel's plane, its noise that of the mean */
			const cv::Vec4f &sa = sm3.at<cv::Vec4f>(v, u);
			g->ps[i] = Vec3f(sa[0], sa[1], sa[2]) / sa[3];
			g->sigma_s[i] = g->sigma[i] / std::sqrt(9.0f * sa[3]);
			/* off the pixel's own plane by more than its noise (a crease, a
			 * step the edge mask let through): the raw point */
			if (std::fabs(nn.dot(g->p[i] - g->ps[i])) > 2.0f * g->sigma[i]) {
				g->ps[i] = g->p[i];
				g->sigma_s[i] = g->sigma[i];
			}
		}
}

} /* namespace */

bool lift_point(const Lens &l, const Grid &g, double u, double v, Vec3 *xyz, float *sigma)
{
	int iu = (int)std::lround(u), iv = (int)std::lround(v);
	if (iu < 1 || iv < 1 || iu >= g.w - 1 || iv >= g.h - 1)
		return false;
	/* a plane z = a + b du + c dv fitted to the 5 x 5 pixels around (or the
	 * 3 x 3 near the border of the valid area): on a full symmetric window
	 * the least-squares fit is three sums, and it averages the depth noise
	 * down by the window's side while a slanted plane stays unbiased */
	for (int rad = 2; rad >= 1; rad--) {
		if (iu < rad || iv < rad || iu >= g.w - rad || iv >= g.h - rad)
			continue;
		double sz = 0, su = 0, sv = 0, suu = 0, smax = 0;
		bool ok = true;
		for (int dv = -rad; dv <= rad && ok; dv++)
			for (int du = -rad; du <= rad; du++) {
				size_t i = g.idx(iu + du, iv + dv);
				if (!(g.flags[i] & PX_VALID)) {
					ok = false;
					break;
				}
				double z = g.p[i].z();
				sz += z;
				su += du * z;
				sv += dv * z;
				suu += du * du;
				smax = std::max(smax, (double)g.sigma[i]);
			}
		if (!ok)
			continue;
		int side = 2 * rad + 1, cnt = side * side;
		double a = sz / cnt, b = su / suu, c = sv / suu;
		/* every pixel on that plane within its noise: no edge, no step */
		double worst = 0;
		for (int dv = -rad; dv <= rad; dv++)
			for (int du = -rad; du <= rad; du++) {
				double z = g.p[g.idx(iu + du, iv + dv)].z();
				worst = std::max(worst, std::fabs(z - (a + b * du + c * dv)));
			}
		if (worst > 4.0 * smax + 0.01 * a)
			return false;
		double z = a + b * (u - iu) + c * (v - iv);
		Vec2 xy;
		if (!(z > 0) || !lens_unproject(l, u, v, &xy))
			return false;
		*xyz = Vec3(xy.x() * z, xy.y() * z, z);
		*sigma = (float)(g.sigma[g.idx(iu, iv)] / side);
		return true;
	}
	return false;
}

bool view_build(const tm_intrinsics &intr, const tm_frame &f, const vis_params &p, const ViewOptions &o,
		vis_view *out, std::string *why)
{
	auto t0 = std::chrono::steady_clock::now();
	if (!lens_from_intrinsics(intr, &out->lens, why))
		return false;
	if (f.width != intr.width || f.height != intr.height) {
		*why = "the frame is " + std::to_string(f.width) + "x" + std::to_string(f.height) +
		       ", the camera model " + std::to_string(intr.width) + "x" + std::to_string(intr.height);
		return false;
	}
	if (!f.depth || !f.amplitude) {
		*why = "the frame has no depth or no amplitude image";
		return false;
	}
	if (!std::isfinite(p.min_confidence)) {
		*why = "min_confidence is not finite";
		return false;
	}
	out->intr = intr;
	std::vector<float> radial, cos_off;
	std::vector<uint8_t> ampok;
	build_grid(out->lens, f, p, &out->grid, &radial, &cos_off, &ampok);
	if (out->grid.valid < 100) {
		*why = "the frame has " + std::to_string(out->grid.valid) +
		       " usable depth pixels (valid, confident, not saturated, off depth edges): too few";
		return false;
	}
	amplitude_prepare(f.amplitude, radial.data(), cos_off.data(), ampok.data(), f.width, f.height, o.amp,
			  &out->img8, &out->mask8);
	detect_and_describe(out->img8, out->mask8, o.detector, o.max_keypoints, o.amp.scale, &out->keys);
	Keypoints &k = out->keys;
	size_t nk = k.kp.size();
	k.xyz.assign(nk, Vec3::Zero());
	k.sigma.assign(nk, INFINITY);
	k.ok.assign(nk, 0);
	k.xn.assign(nk, Vec2::Zero());
	k.sigma_n.assign(nk, INFINITY);
	k.lifted = 0;
	for (size_t i = 0; i < nk; i++) {
		Vec3 x;
		float s;
		double u = k.kp[i].pt.x, v = k.kp[i].pt.y;
		if (!lift_point(out->lens, out->grid, u, v, &x, &s))
			continue;
		/* where the keypoint is: 0.4 px at its own pyramid level, in
		 * undistorted units (the barrel stretches them towards the corners) */
		Vec2 a, b;
		if (!lens_unproject(out->lens, u - 0.5, v, &a) || !lens_unproject(out->lens, u + 0.5, v, &b))
			continue;
		double spx = 0.4 * std::pow(1.25, std::max(0, k.kp[i].octave));
		k.xn[i] = Vec2(x.x() / x.z(), x.y() / x.z());
		k.sigma_n[i] = (float)(spx * (b - a).norm());
		double lat = k.sigma_n[i] * x.z();
		k.xyz[i] = x;
		k.sigma[i] = (float)std::sqrt((double)s * s + lat * lat);
		k.ok[i] = 1;
		k.lifted++;
	}
	out->ms_build = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
	return true;
}

} /* namespace tmv */

/* --- the C entry points of a view -------------------------------------------- */

namespace {

void put_err(char *err, size_t errlen, const std::string &s)
{
	if (err && errlen)
		snprintf(err, errlen, "%s", s.c_str());
}

} /* namespace */

extern "C" struct vis_view *vis_view_new(const struct tm_intrinsics *intr, const struct tm_frame *f,
					 const struct vis_params *p, char *err, size_t errlen)
{
	if (!intr || !f) {
		put_err(err, errlen, "vision: no camera model or no frame");
		errno = EINVAL;
		return nullptr;
	}
	vis_view *v = nullptr;
	try {
		tmv::single_thread_opencv();
		vis_params dp;
		if (!p) {
			vis_params_default(&dp);
			p = &dp;
		}
		v = new vis_view();
		std::string why;
		if (!tmv::view_build(*intr, *f, *p, tmv::ViewOptions(), v, &why)) {
			delete v;
			put_err(err, errlen, "vision: " + why);
			errno = EINVAL;
			return nullptr;
		}
		return v;
	} catch (const std::bad_alloc &) {
		delete v;
		put_err(err, errlen, "vision: out of memory");
		errno = ENOMEM;
	} catch (const std::exception &e) {
		delete v;
		put_err(err, errlen, std::string("vision: ") + e.what());
		errno = EIO;
	} catch (...) {
		delete v;
		put_err(err, errlen, "vision: unknown failure");
		errno = EIO;
	}
	return nullptr;
}

extern "C" void vis_view_free(struct vis_view *v)
{
	delete v;
}

extern "C" int vis_view_points(const struct vis_view *v)
{
	return v ? v->grid.valid : 0;
}

extern "C" int vis_view_keypoints(const struct vis_view *v)
{
	return v ? v->keys.lifted : 0;
}

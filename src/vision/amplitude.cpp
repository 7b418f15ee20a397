/* amplitude.cpp - the SR4000's amplitude made fit for feature detection.
 *
 * What the camera reports falls with r^2 and towards the corners (its LEDs
 * light the centre best): A ~ rho cos(g) F(off-axis) / r^2. A r^2 / F leaves
 * the reflectance rho (times the incidence cosine), which is what stays put
 * on a surface from one view to the next. It is noisy where little light
 * came back, so a bilateral filter smooths it without blurring the texture's
 * edges, and percentiles stretch it to 8 bits. Pixels without a good depth
 * (no return, saturated, low confidence) carry no information: they are
 * filled from their neighbourhood so that their border makes no edge, and
 * the mask keeps features away from them. */
#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "vision/vision_internal.hpp"

namespace tmv {

namespace {

/* The value at fraction q of the sorted finite samples */
float percentile(std::vector<float> &v, double q)
{
	if (v.empty())
		return 0.0f;
	size_t k = (size_t)std::lround(q * (double)(v.size() - 1));
	std::nth_element(v.begin(), v.begin() + (std::ptrdiff_t)k, v.end());
	return v[k];
}

} /* namespace */

void amplitude_prepare(const uint16_t *amp, const float *radial, const float *cos_off, const uint8_t *valid,
		       int w, int h, const AmpParams &ap, cv::Mat *img8, cv::Mat *mask8)
{
	cv::Mat f(h, w, CV_32F), m(h, w, CV_8U);
	std::vector<float> vals;
	vals.reserve((size_t)w * (size_t)h);
	for (int v = 0; v < h; v++) {
		float *fr = f.ptr<float>(v);
		uint8_t *mr = m.ptr<uint8_t>(v);
		for (int u = 0; u < w; u++) {
			size_t i = (size_t)v * (size_t)w + (size_t)u;
			float a = (float)(amp[i] & 0x7fffu);
			if (!valid[i]) {
				fr[u] = 0.0f;
				mr[u] = 0;
				continue;
			}
			if (ap.range_comp)
				a *= radial[i] * radial[i];
			if (ap.falloff_comp) {
				float c2 = cos_off[i] * cos_off[i];
				a /= c2 * c2;
			}
			fr[u] = a;
			mr[u] = 1;
			vals.push_back(a);
		}
	}
	if (vals.empty()) {
		*img8 = cv::Mat::zeros(h, w, CV_8U);
		*mask8 = cv::Mat::zeros(h, w, CV_8U);
		return;
	}
	/* normalise to about 0..1 first: the bilateral filter's colour sigma is absolute */
	float lo = percentile(vals, 0.01), hi = percentile(vals, 0.99);
	if (!(hi > lo))
		hi = lo + 1.0f;
	float med = percentile(vals, 0.5);
	float inv = 1.0f / (hi - lo);
	cv::Mat mf;
	m.convertTo(mf, CV_32F);
	for (int v = 0; v < h; v++) {
		float *fr = f.ptr<float>(v);
		const uint8_t *mr = m.ptr<uint8_t>(v);
		for (int u = 0; u < w; u++)
			fr[u] = mr[u] ? (fr[u] - lo) * inv : 0.0f;
	}
	/* fill the holes from their neighbourhood (normalised convolution) */
	cv::Mat num, den;
	cv::blur(f, num, cv::Size(9, 9));
	cv::blur(mf, den, cv::Size(9, 9));
	float fillv = (med - lo) * inv;
	for (int v = 0; v < h; v++) {
		float *fr = f.ptr<float>(v);
		const uint8_t *mr = m.ptr<uint8_t>(v);
		const float *nr = num.ptr<float>(v), *dr = den.ptr<float>(v);
		for (int u = 0; u < w; u++)
			if (!mr[u])
				fr[u] = dr[u] > 0.05f ? nr[u] / dr[u] : fillv;
	}
	cv::Mat g;
	if (ap.bilateral)
		cv::bilateralFilter(f, g, 5, 0.08, 1.5);
	else
		g = f;
	cv::Mat out8;
	g.convertTo(out8, CV_8U, 255.0, 0.0);   /* saturating */

	/* features stay 2 px away from pixels without depth */
	cv::Mat mk;
	cv::erode(m, mk, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(5, 5)));
	mk *= 255;
	if (ap.scale != 1.0) {
		cv::resize(out8, *img8, cv::Size(), ap.scale, ap.scale, cv::INTER_LINEAR);
		cv::resize(mk, *mask8, img8->size(), 0, 0, cv::INTER_NEAREST);
	} else {
		*img8 = out8;
		*mask8 = mk;
	}
}

} /* namespace tmv */

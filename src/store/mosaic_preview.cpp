// mosaic_preview.cpp - mosaic/preview.png: the range colour-mapped for a
// person, with its scale. The colour scale runs over the 1st to 99th
// percentile of the ranges in whole mm, widened to whole ticks, so that one far window
// does not wash out the room; ranges beyond it take the end colours. The
// amplitude shades the colours lightly (surface detail the range alone does
// not show); the legend says so. No C++ exception leaves this file.
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <new>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "store/mosaic_private.h"

namespace {

const cv::Scalar kBackground(34, 34, 34);
const cv::Scalar kEmpty(70, 70, 70);
const cv::Scalar kText(235, 235, 235);
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;

// A tick step of 1, 2 or 5 times a power of ten giving 4..10 ticks over span.
double nice_step(double span)
{
	double raw = span / 6.0;
	double p = std::pow(10.0, std::floor(std::log10(raw)));
	for (double m : { 1.0, 2.0, 5.0, 10.0 })
		if (m * p >= raw)
			return m * p;
	return 10 * p;
}

std::string metres(double v, double step)
{
	char b[32];
	snprintf(b, sizeof(b), step < 0.1 ? "%.2f m" : step < 1 ? "%.1f m" : "%.0f m", v);
	return b;
}

// r [m] in the whole mm mosaic/depth.png stores it as (mosaic_io.c), in m.
double whole_mm(float r)
{
	double mm = r * 1000.0;
	return (mm >= 65535.0 ? 65535.0 : mm < 1.0 ? 1.0 : (double)std::lround(mm)) / 1000.0;
}

// BGR of the colour map at t in [0, 1] (0 = near).
cv::Vec3b colour_at(const cv::Mat &lut, double t)
{
	int k = (int)std::lround(255.0 * (1.0 - std::min(1.0, std::max(0.0, t))));
	return lut.at<cv::Vec3b>(0, k);
}

int render(const mosaic *m, const char *title, void **out, size_t *len)
{
	const int W = m->g.width, H = m->g.height;
	if (W < 1 || H < 1 || !m->range)
		return -EINVAL;
	std::vector<float> vals;
	vals.reserve((size_t)m->valid);
	std::vector<float> amps;
	for (size_t i = 0; i < (size_t)W * (size_t)H; i++)
		if (m->range[i] > 0) {
			vals.push_back(m->range[i]);
			amps.push_back(m->amplitude[i]);
		}
	double lo = 0.5, hi = 5.0;
	float alo = 0, ahi = 1;
	if (!vals.empty()) {
		std::vector<float> v = vals;
		size_t a = v.size() / 100, b = v.size() - 1 - v.size() / 100;
		// the ends in whole mm, as depth.png and mosaic_t carry the range
		// (rounding keeps the order, so this is the percentile of those mm):
		// a reader of either draws this same scale (the lcm-spy view does)
		std::nth_element(v.begin(), v.begin() + (long)a, v.end());
		lo = whole_mm(v[a]);
		std::nth_element(v.begin(), v.begin() + (long)b, v.end());
		hi = whole_mm(v[b]);
		std::vector<float> w = amps;
		std::nth_element(w.begin(), w.begin() + (long)a, w.end());
		alo = w[a];
		std::nth_element(w.begin(), w.begin() + (long)b, w.end());
		ahi = w[b];
	}
	if (!(hi > lo + 0.05))
		hi = lo + 0.1;
	double step = nice_step(hi - lo);
	// out to whole ticks; a percentile on a tick is that tick, whatever
	// the last bit of the division says
	lo = std::floor(lo / step + 1e-9) * step;
	hi = std::ceil(hi / step - 1e-9) * step;

	// the colour map as a 256-entry table: index 255 is near (red), 0 far (blue)
	cv::Mat ramp(1, 256, CV_8UC1), lut;
	for (int k = 0; k < 256; k++)
		ramp.at<uint8_t>(0, k) = (uint8_t)k;
	cv::applyColorMap(ramp, lut, cv::COLORMAP_TURBO);

	cv::Mat img(H, W, CV_8UC3);
	const bool shade = ahi > alo;
	for (int v = 0; v < H; v++)
		for (int u = 0; u < W; u++) {
			size_t i = (size_t)v * (size_t)W + (size_t)u;
			float r = m->range[i];
			if (!(r > 0)) {
				img.at<cv::Vec3b>(v, u) = cv::Vec3b((uint8_t)kEmpty[0], (uint8_t)kEmpty[1], (uint8_t)kEmpty[2]);
				continue;
			}
			cv::Vec3b c = colour_at(lut, (r - lo) / (hi - lo));
			if (shade) {
				double s = (m->amplitude[i] - alo) / (ahi - alo);
				double f = 0.7 + 0.3 * std::min(1.0, std::max(0.0, s));
				for (int k = 0; k < 3; k++)
					c[k] = (uint8_t)std::lround(c[k] * f);
			}
			img.at<cv::Vec3b>(v, u) = c;
		}
	// enlarged so that a person can see pixels and read the text
	int scale = std::max(1, std::min(4, (int)std::lround(1000.0 / W)));
	while (scale > 1 && H * scale > 1400)
		scale--;
	cv::Mat big;
	cv::resize(img, big, cv::Size(W * scale, H * scale), 0, 0, cv::INTER_NEAREST);

	const int cw = std::max(big.cols, 720), legend_h = 112, pad = 16;
	cv::Mat canvas(big.rows + legend_h, cw, CV_8UC3, kBackground);
	big.copyTo(canvas(cv::Rect((cw - big.cols) / 2, 0, big.cols, big.rows)));
	int y0 = big.rows;
	double fs = 0.5;
	cv::putText(canvas, title ? title : "", cv::Point(pad, y0 + 22), kFont, fs, kText, 1, cv::LINE_AA);
	// the colour bar with its ticks
	int bx = pad, bw = std::min(cw - 2 * pad - 150, 640), by = y0 + 36, bh = 16;
	for (int x = 0; x < bw; x++) {
		cv::Vec3b c = colour_at(lut, (double)x / (bw - 1));
		cv::line(canvas, cv::Point(bx + x, by), cv::Point(bx + x, by + bh - 1), cv::Scalar(c[0], c[1], c[2]));
	}
	cv::rectangle(canvas, cv::Rect(bx - 1, by - 1, bw + 2, bh + 2), kText, 1);
	for (double t = lo; t <= hi + 1e-9; t += step) {
		int x = bx + (int)std::lround((t - lo) / (hi - lo) * (bw - 1));
		cv::line(canvas, cv::Point(x, by + bh), cv::Point(x, by + bh + 4), kText, 1);
		std::string s = metres(t, step);
		int base = 0;
		cv::Size ts = cv::getTextSize(s, kFont, 0.42, 1, &base);
		int tx = std::min(std::max(x - ts.width / 2, 0), cw - ts.width);
		cv::putText(canvas, s, cv::Point(tx, by + bh + 20), kFont, 0.42, kText, 1, cv::LINE_AA);
	}
	// no data swatch
	int sx = bx + bw + 24;
	cv::rectangle(canvas, cv::Rect(sx, by, 22, bh), kEmpty, cv::FILLED);
	cv::rectangle(canvas, cv::Rect(sx - 1, by - 1, 24, bh + 2), kText, 1);
	cv::putText(canvas, "no data", cv::Point(sx + 30, by + 13), kFont, 0.42, kText, 1, cv::LINE_AA);
	cv::putText(canvas, "range from the mosaic centre (brightness: amplitude)", cv::Point(pad, by + bh + 42),
		    kFont, 0.42, kText, 1, cv::LINE_AA);

	// libpng, not OpenCV's imgcodecs (see png16.c)
	return png_rgb8_encode(canvas.ptr(0), canvas.cols, canvas.rows, canvas.step[0], true, out, len);
}

} // namespace

extern "C" int mosaic_preview_png(const struct mosaic *m, const char *title, void **out, size_t *len)
{
	if (!m || !out || !len)
		return -EINVAL;
	*out = nullptr;
	*len = 0;
	try {
		return render(m, title, out, len);
	} catch (const std::bad_alloc &) {
		return -ENOMEM;
	} catch (...) {
		return -EIO;
	}
}

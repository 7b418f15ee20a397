/* features.cpp - tiepoints: keypoints and descriptors in the feature image,
 * matched between two views with the turntable prior as a guide.
 *
 * The detector was chosen by measurement: build/testtools/bench_features
 * [--scale S] on simulated scans 8 x 10 deg, 12 x 30 deg and lowtex (26
 * pairs), medians per frame or pair; "true %" = tiepoints whose 3D points
 * agree under the true pose within 3.5 sigma; "ransac" = its inliers (0 =
 * fewer than needed); the errors are of RANSAC alone, before refinement;
 * ms = the whole vis_view_new with that detector (one core, a loaded box):
 *
 *   detector  image  keypoints lifted tiepoints true% ransac  deg    mm   ms
 *   ORB        1x      237      177      16     72.2     5   0.84  30.3  7.0
 *   FAST+ORB   1x      128       88       8     58.5     0   0.93  46.2  2.7
 *   AKAZE      1x       32       24       1      0       0   0.97  25.9  5.6
 *   SIFT       1x      124      102      13    100      12   0.92  42.3 10.2
 *   BRISK      1x       92       64       4     75.0     0   1.04  29.5 37.9
 *   ORB        2x      558      408      30     70.6    17   0.52  20.9  5.1
 *   FAST+ORB   2x      203      176      21     51.7     8   0.58  26.6  2.9
 *   AKAZE      2x      149      108       9     70.6     5   0.67  37.1 24.3
 *   SIFT       2x      190      148      13    100      12   0.94  49.6 31.3
 *   BRISK      2x      232      168      11     71.4     0   0.67  25.9 42.7
 *
 * On 176 x 144 px every detector starves at 1x (their borders and scales
 * eat the image); ORB (Harris score, 5 levels of 1.25, 21 px patches) on the
 * image doubled gives the most tiepoints and inliers within the time
 * budget. SIFT's tiepoints are all right but few, and it costs 6x the time.
 *
 * Matching. Every keypoint of cur that has a 3D point is moved into prev
 * by the prior and projected; only prev's keypoints inside a window around
 * that prediction (the prior's rotation uncertainty in pixels, plus its
 * translation at the keypoint's range) whose 3D points lie within the same
 * uncertainty are candidates. Of those the nearest descriptor wins if it
 * passes Lowe's ratio test against the second and is also the nearest for
 * its prev keypoint (mutual check). */
#include <algorithm>
#include <cmath>

#include <opencv2/core/hal/hal.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "vision/vision_internal.hpp"

namespace tmv {

const char *detector_name(Detector d)
{
	switch (d) {
	case Detector::ORB: return "ORB";
	case Detector::AKAZE: return "AKAZE";
	case Detector::SIFT: return "SIFT";
	case Detector::BRISK: return "BRISK";
	case Detector::FAST_BRIEF_ORB: return "FAST+ORB";
	}
	return "?";
}

void detect_and_describe(const cv::Mat &img8, const cv::Mat &mask8, Detector d, int max_keypoints,
			 double scale, Keypoints *out)
{
	cv::Ptr<cv::Feature2D> f;
	switch (d) {
	case Detector::ORB:
		f = cv::ORB::create(3 * max_keypoints, 1.25f, 5, 15, 0, 2, cv::ORB::HARRIS_SCORE, 21, 8);
		break;
	case Detector::FAST_BRIEF_ORB:
		f = cv::ORB::create(3 * max_keypoints, 1.25f, 1, 15, 0, 2, cv::ORB::FAST_SCORE, 21, 8);
		break;
	case Detector::AKAZE:
		f = cv::AKAZE::create(cv::AKAZE::DESCRIPTOR_MLDB, 0, 3, 0.0003f, 3, 3);
		break;
	case Detector::SIFT:
		f = cv::SIFT::create(3 * max_keypoints, 3, 0.02, 10, 1.2);
		break;
	case Detector::BRISK:
		f = cv::BRISK::create(15, 2, 1.0f);
		break;
	}
	std::vector<cv::KeyPoint> kp;
	cv::Mat desc;
	/* ORB describes every keypoint it found in one go, from the pyramid it
	 * detected them on; describing only the kept ones afterwards (compute)
	 * built that pyramid a second time, which cost more than the extra
	 * descriptors. The others' descriptors are the same either way. */
	const bool all_at_once = d == Detector::ORB || d == Detector::FAST_BRIEF_ORB;
	if (all_at_once)
		f->detectAndCompute(img8, mask8, kp, desc);
	else
		f->detect(img8, kp, mask8);
	/* The strongest corners bunch on the one poster of a wall; tiepoints
	 * all in one spot fix the rotation badly. So the image is cut into
	 * 4 x 3 cells, each keeps its strongest share, and what is left over
	 * goes to the strongest of the rest. */
	if ((int)kp.size() > max_keypoints) {
		const int cx = 4, cy = 3, per = max_keypoints / (cx * cy);
		std::vector<int> order(kp.size());
		for (size_t i = 0; i < kp.size(); i++)
			order[i] = (int)i;
		std::sort(order.begin(), order.end(), [&](int a, int b) { return kp[(size_t)a].response > kp[(size_t)b].response; });
		std::vector<int> taken(cx * cy, 0);
		std::vector<uint8_t> keep(kp.size(), 0);
		int kept = 0;
		for (int i : order) {
			int bx = std::clamp((int)(kp[(size_t)i].pt.x * cx / img8.cols), 0, cx - 1);
			int by = std::clamp((int)(kp[(size_t)i].pt.y * cy / img8.rows), 0, cy - 1);
			if (taken[(size_t)(by * cx + bx)] < per) {
				taken[(size_t)(by * cx + bx)]++;
				keep[(size_t)i] = 1;
				kept++;
			}
		}
		for (int i : order) {
			if (kept >= max_keypoints)
				break;
			if (!keep[(size_t)i]) {
				keep[(size_t)i] = 1;
				kept++;
			}
		}
		std::vector<cv::KeyPoint> k2;
		cv::Mat d2;
		for (size_t i = 0; i < kp.size(); i++)
			if (keep[i]) {
				k2.push_back(kp[i]);
				if (all_at_once)
					d2.push_back(desc.row((int)i));
			}
		kp.swap(k2);
		if (all_at_once)
			desc = d2;
	}
	if (!all_at_once)
		f->compute(img8, kp, desc);
	/* back to frame pixels: the image was scaled about pixel centres */
	for (auto &k : kp) {
		k.pt.x = (float)((k.pt.x + 0.5) / scale - 0.5);
		k.pt.y = (float)((k.pt.y + 0.5) / scale - 0.5);
		k.size = (float)(k.size / scale);
	}
	out->kp.swap(kp);
	out->desc = desc;
}

namespace {

inline float desc_dist(const cv::Mat &a, int i, const cv::Mat &b, int j)
{
	if (a.type() == CV_8U) {
		/* OpenCV's Hamming distance picks the popcount instructions of the
		 * processor it runs on; __builtin_popcountll, built for the
		 * baseline x86-64 (and any ARM), was a libgcc call per word */
		return (float)cv::hal::normHamming(a.ptr<uint8_t>(i), b.ptr<uint8_t>(j), a.cols);
	}
	const float *pa = a.ptr<float>(i), *pb = b.ptr<float>(j);
	float s = 0;
	for (int k = 0; k < a.cols; k++) {
		float e = pa[k] - pb[k];
		s += e * e;
	}
	return std::sqrt(s);
}

} /* namespace */

std::vector<Match> match_guided(const vis_view &prev, const vis_view &cur, const Iso3 &T, const MatchParams &mp)
{
	std::vector<Match> out;
	const Keypoints &kp = prev.keys, &kc = cur.keys;
	if (kp.lifted == 0 || kc.lifted == 0 || kp.desc.empty() || kc.desc.empty() || kp.desc.type() != kc.desc.type() ||
	    kp.desc.cols != kc.desc.cols)
		return out;
	const int cell = 16;
	const int gw = prev.lens.width / cell + 1, gh = prev.lens.height / cell + 1;
	std::vector<std::vector<int>> bucket((size_t)gw * (size_t)gh);
	for (size_t j = 0; j < kp.kp.size(); j++) {
		if (!kp.ok[j])
			continue;
		int bx = std::clamp((int)(kp.kp[j].pt.x / cell), 0, gw - 1);
		int by = std::clamp((int)(kp.kp[j].pt.y / cell), 0, gh - 1);
		bucket[(size_t)by * (size_t)gw + (size_t)bx].push_back((int)j);
	}
	const float inf = INFINITY;
	std::vector<float> best_c(kc.kp.size(), inf), second_c(kc.kp.size(), inf);
	std::vector<int> arg_c(kc.kp.size(), -1);
	std::vector<float> best_p(kp.kp.size(), inf);
	std::vector<int> arg_p(kp.kp.size(), -1);
	const double rot_unc = mp.window_px / prev.lens.fx;   /* [rad] */
	for (size_t i = 0; i < kc.kp.size(); i++) {
		if (!kc.ok[i])
			continue;
		Vec3 x = T * kc.xyz[i];
		Vec2 uv;
		double z = std::max(x.z(), 0.3);
		double r = mp.window_px + prev.lens.fx * mp.window_trans_m / z;
		if (!lens_project(prev.lens, x, &uv, r))
			continue;
		double d3 = mp.window_trans_m + rot_unc * x.norm() + 4.0 * kc.sigma[i];
		int bx0 = std::max(0, (int)((uv.x() - r) / cell)), bx1 = std::min(gw - 1, (int)((uv.x() + r) / cell));
		int by0 = std::max(0, (int)((uv.y() - r) / cell)), by1 = std::min(gh - 1, (int)((uv.y() + r) / cell));
		for (int by = by0; by <= by1; by++)
			for (int bx = bx0; bx <= bx1; bx++)
				for (int j : bucket[(size_t)by * (size_t)gw + (size_t)bx]) {
					double du = kp.kp[(size_t)j].pt.x - uv.x(), dv = kp.kp[(size_t)j].pt.y - uv.y();
					if (du * du + dv * dv > r * r)
						continue;
					if ((kp.xyz[(size_t)j] - x).norm() > d3 + 4.0 * kp.sigma[(size_t)j])
						continue;
					float dd = desc_dist(kc.desc, (int)i, kp.desc, j);
					if (dd < best_c[i]) {
						second_c[i] = best_c[i];
						best_c[i] = dd;
						arg_c[i] = j;
					} else if (dd < second_c[i]) {
						second_c[i] = dd;
					}
					if (dd < best_p[(size_t)j]) {
						best_p[(size_t)j] = dd;
						arg_p[(size_t)j] = (int)i;
					}
				}
	}
	for (size_t i = 0; i < kc.kp.size(); i++) {
		int j = arg_c[i];
		if (j < 0)
			continue;
		if (mp.mutual && arg_p[(size_t)j] != (int)i)
			continue;
		if (std::isfinite(second_c[i]) && !(best_c[i] < mp.ratio * second_c[i]))
			continue;
		out.push_back(Match{ j, (int)i, best_c[i] });
	}
	return out;
}

} /* namespace tmv */

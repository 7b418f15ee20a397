/* bench_features - the measurements behind the choice of detector and the
 * tuning of the dense step, on simulated scan directories with ground truth.
 *
 *   bench_features [--scale S] SCAN_DIR...        every detector: keypoints,
 *       tiepoints, true inliers among them (3D agreement under the true pose
 *       within 3.5 sigma), RANSAC inliers and its error, time of the view
 *   bench_features --icp SCAN_DIR...               dense step alone, from the
 *       truth and from the bare prior: error, points, iterations, time
 *
 * It uses the module's C++ level (src/vision/vision_internal.hpp). */
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "vision/vision_internal.hpp"

extern "C" {
#include "tofmosaic/common/geom.h"
#include "tofmosaic/store/store.h"
}

using namespace tmv;

namespace {

double now_ms()
{
	return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

double median(std::vector<double> v)
{
	if (v.empty())
		return NAN;
	std::sort(v.begin(), v.end());
	size_t n = v.size();
	return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

struct Scan {
	scan *s = nullptr;
	std::vector<tum_entry> gt;
	std::vector<tm_frame *> frames;
};

bool load(const char *dir, Scan *out)
{
	char err[512];
	out->s = scan_open(dir, err, sizeof(err));
	if (!out->s) {
		fprintf(stderr, "%s\n", err);
		return false;
	}
	std::string gp = std::string(dir) + "/ground_truth.txt";
	tum_entry *gt = nullptr;
	int n = 0;
	if (tum_read(gp.c_str(), &gt, &n, err, sizeof(err)) < 0) {
		fprintf(stderr, "%s\n", err);
		return false;
	}
	out->gt.assign(gt, gt + n);
	free(gt);
	for (int i = 0; i < out->s->nframes; i++) {
		tm_frame *f = tm_frame_new(out->s->intr.width, out->s->intr.height, true);
		if (scan_load_frame(out->s, i, f, err, sizeof(err)) < 0) {
			fprintf(stderr, "%s\n", err);
			return false;
		}
		out->frames.push_back(f);
	}
	return true;
}

Iso3 truth(const Scan &s, int k)
{
	return iso_from_pose(s.gt[(size_t)k - 1].pose).inverse() * iso_from_pose(s.gt[(size_t)k].pose);
}

Iso3 bare_prior(const Scan &s, int k)
{
	double th = (s.s->frames[k].angle_deg - s.s->frames[k - 1].angle_deg) * M_PI / 180.0;
	Iso3 T = Iso3::Identity();
	T.linear() = Eigen::AngleAxisd(th, Vec3::UnitY()).toRotationMatrix();
	return T;
}

void errs(const Iso3 &a, const Iso3 &b, double *deg, double *mm)
{
	*deg = rot_angle(a.linear().transpose() * b.linear()) * 180.0 / M_PI;
	*mm = (a.translation() - b.translation()).norm() * 1e3;
}

void bench_detectors(const std::vector<Scan> &scans, double scale)
{
	const Detector dets[] = { Detector::ORB, Detector::FAST_BRIEF_ORB, Detector::AKAZE, Detector::SIFT, Detector::BRISK };
	vis_params p;
	vis_params_default(&p);
	printf("%-9s %6s %7s %7s %8s %8s %8s %8s %8s %8s\n", "detector", "scale", "kp", "lifted", "tiep", "true%", "ransac",
	       "rot_deg", "tr_mm", "ms_view");
	for (Detector d : dets) {
		ViewOptions o;
		o.detector = d;
		o.amp.scale = scale;
		std::vector<double> kp, lifted, tiep, truep, inl, er, et, ms;
		for (const Scan &s : scans) {
			std::vector<vis_view *> v;
			for (tm_frame *f : s.frames) {
				vis_view *vv = new vis_view();
				std::string why;
				double t0 = now_ms();
				if (!view_build(s.s->intr, *f, p, o, vv, &why)) {
					fprintf(stderr, "view: %s\n", why.c_str());
					exit(1);
				}
				ms.push_back(now_ms() - t0);
				kp.push_back((double)vv->keys.kp.size());
				lifted.push_back(vv->keys.lifted);
				v.push_back(vv);
			}
			for (size_t k = 1; k < v.size(); k++) {
				Iso3 Tp = bare_prior(s, (int)k), Tt = truth(s, (int)k);
				MatchParams mp;
				mp.window_px = v[k]->lens.fx * std::tan(p.gate_rot_deg * M_PI / 180.0) + 2.0;
				mp.window_trans_m = p.gate_trans_m;
				auto m = match_guided(*v[k - 1], *v[k], Tp, mp);
				std::vector<Vec3> x, y;
				std::vector<double> sg;
				int good = 0;
				for (auto &mm : m) {
					Vec3 a = v[k]->keys.xyz[(size_t)mm.cur], b = v[k - 1]->keys.xyz[(size_t)mm.prev];
					double sa = v[k]->keys.sigma[(size_t)mm.cur], sb = v[k - 1]->keys.sigma[(size_t)mm.prev];
					double sig = std::sqrt(sa * sa + sb * sb);
					if ((Tt * a - b).norm() < 3.5 * sig)
						good++;
					x.push_back(a);
					y.push_back(b);
					sg.push_back(sig);
				}
				tiep.push_back((double)m.size());
				truep.push_back(m.empty() ? 0 : 100.0 * good / (double)m.size());
				RansacParams rp;
				rp.prior = &Tp;
				rp.gate_rot_rad = p.gate_rot_deg * M_PI / 180;
				rp.gate_trans_m = p.gate_trans_m;
				RansacResult rr = ransac_similarity(x, y, sg, rp);
				inl.push_back(rr.ok ? (double)rr.inliers.size() : 0);
				if (rr.ok) {
					Iso3 T = Iso3::Identity();
					T.linear() = rr.T.R;
					T.translation() = rr.T.t;
					double a, b;
					errs(T, Tt, &a, &b);
					er.push_back(a);
					et.push_back(b);
				}
			}
			for (vis_view *vv : v)
				delete vv;
		}
		printf("%-9s %6.1f %7.0f %7.0f %8.0f %8.1f %8.0f %8.3f %8.1f %8.2f\n", detector_name(d), scale, median(kp),
		       median(lifted), median(tiep), median(truep), median(inl), median(er), median(et), median(ms));
	}
}

void bench_icp(const std::vector<Scan> &scans)
{
	vis_params p;
	vis_params_default(&p);
	for (const Scan &s : scans) {
		std::vector<vis_view *> v;
		for (tm_frame *f : s.frames) {
			vis_view *vv = new vis_view();
			std::string why;
			if (!view_build(s.s->intr, *f, p, ViewOptions(), vv, &why)) {
				fprintf(stderr, "view: %s\n", why.c_str());
				exit(1);
			}
			v.push_back(vv);
		}
		printf("%s: %d valid, normals in frame 0: ", s.s->dir, v[0]->grid.valid);
		int nn = 0;
		for (uint8_t fl : v[0]->grid.flags)
			nn += (fl & PX_NORMAL) ? 1 : 0;
		printf("%d\n", nn);
		for (size_t k = 1; k < v.size(); k++) {
			Iso3 Tp = bare_prior(s, (int)k), Tt = truth(s, (int)k);
			double a0, b0;
			errs(Tp, Tt, &a0, &b0);
			IcpParams ip;
			ip.iterations = p.icp_iterations;
			double t0 = now_ms();
			IcpResult rt = icp_point_to_plane(*v[k - 1], *v[k], Tt, ip);
			double t1 = now_ms();
			ip.dist0_m = 0.2;
			IcpResult rp = icp_point_to_plane(*v[k - 1], *v[k], Tp, ip);
			double t2 = now_ms();
			double a1, b1, a2, b2;
			errs(rt.T, Tt, &a1, &b1);
			errs(rp.T, Tt, &a2, &b2);
			double ct, cr;
			icp_compare(*v[k - 1], *v[k], Tt, rp.T, ip, &ct, &cr);
			printf("  %zu: prior off %.3f deg %.1f mm | from truth: %.4f deg %.2f mm pts %d rms %.2f mm it %d fz %d "
			       "eig %.1e %.2f ms | from prior: %.4f deg %.2f mm pts %d it %d fz %d %.2f ms | cost truth %.3f "
			       "prior-res %.3f\n",
			       k, a0, b0, a1, b1, rt.points, rt.rms * 1e3, rt.iterations, rt.frozen, rt.min_eig_ratio,
			       t1 - t0, a2, b2, rp.points, rp.iterations, rp.frozen, t2 - t1,
			       ct, cr);
		}
		for (vis_view *vv : v)
			delete vv;
	}
}

} /* namespace */

int main(int argc, char **argv)
{
	bool icp = false;
	double scale = 2.0;
	std::vector<Scan> scans;
	for (int i = 1; i < argc; i++) {
		if (!strcmp(argv[i], "--icp")) {
			icp = true;
			continue;
		}
		if (!strcmp(argv[i], "--scale") && i + 1 < argc) {
			scale = atof(argv[++i]);
			continue;
		}
		Scan s;
		if (!load(argv[i], &s))
			return 1;
		scans.push_back(s);
	}
	if (scans.empty()) {
		fprintf(stderr, "usage: bench_features [--icp] [--scale S] SCAN_DIR...\n");
		return 2;
	}
	single_thread_opencv();
	if (icp)
		bench_icp(scans);
	else
		bench_detectors(scans, scale);
	return 0;
}

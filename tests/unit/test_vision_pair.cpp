/* test_vision_pair.cpp - the pairwise registration: Umeyama, RANSAC, ICP,
 * whole pairs from the simulated SR4000, the fallbacks on a plain wall, and
 * bad input. Accuracy bounds here are looser than the targets (ARCHITECTURE.md) (so a
 * test does not flake); the real figures are printed, and eval_pairs
 * measures them on whole scans. No timing is asserted. */
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>
#include <vector>

/* every C++ header before cmocka.h, whose fail() macro breaks libstdc++ */
#include <Eigen/Eigenvalues>

#include "vision/vision_internal.hpp"

extern "C" {
#include "tofmosaic/camera/camera.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/common/geom.h"
#include "tofmosaic/common/sim_rig.h"
}

/* Debian's cmocka 1.1.5 header has no extern "C" of its own */
extern "C" {
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>
}

#include "tm_test.h"

using namespace tmv;

namespace {

Sim3 known_similarity(double s)
{
	Sim3 T;
	T.R = Eigen::AngleAxisd(0.3, Vec3(0.2, -0.9, 0.4).normalized()).toRotationMatrix();
	T.t = Vec3(0.12, -0.05, 0.33);
	T.s = s;
	return T;
}

std::vector<Vec3> cloud(int n, unsigned seed)
{
	std::mt19937 rng(seed);
	std::uniform_real_distribution<double> u(-1.5, 1.5), z(0.8, 4.5);
	std::vector<Vec3> x;
	for (int i = 0; i < n; i++)
		x.push_back(Vec3(u(rng), u(rng), z(rng)));
	return x;
}

double rot_err_deg(const Mat3 &a, const Mat3 &b)
{
	return rot_angle(a.transpose() * b) * 180.0 / M_PI;
}

void test_umeyama_exact(void **)
{
	for (bool rigid : { false, true }) {
		Sim3 T = known_similarity(rigid ? 1.0 : 1.07);
		std::vector<Vec3> x = cloud(50, 3), y;
		for (const Vec3 &p : x)
			y.push_back(T.apply(p));
		Sim3 E;
		assert_true(umeyama(x, y, nullptr, rigid, &E));
		assert_near((E.R - T.R).norm(), 0.0, 1e-9);
		assert_near((E.t - T.t).norm(), 0.0, 1e-9);
		assert_near(E.s, T.s, 1e-9);
		/* weights change nothing on exact data */
		std::vector<double> w(x.size());
		for (size_t i = 0; i < w.size(); i++)
			w[i] = 0.5 + (double)i;
		assert_true(umeyama(x, y, &w, rigid, &E));
		assert_near((E.R - T.R).norm(), 0.0, 1e-9);
		assert_near((E.t - T.t).norm(), 0.0, 1e-9);
	}
	/* collinear points leave a rotation free: refused */
	std::vector<Vec3> x, y;
	for (int i = 0; i < 5; i++) {
		x.push_back(Vec3(i, 2 * i, 3 * i));
		y.push_back(x.back());
	}
	Sim3 E;
	assert_false(umeyama(x, y, nullptr, false, &E));
	assert_false(umeyama({ Vec3(1, 0, 0), Vec3(0, 1, 0) }, { Vec3(1, 0, 0), Vec3(0, 1, 0) }, nullptr, true, &E));
}

void test_ransac_half_outliers(void **)
{
	for (bool rigid : { false, true }) {
		Sim3 T = known_similarity(rigid ? 1.0 : 0.98);
		std::vector<Vec3> x = cloud(200, 7), y;
		std::vector<double> sig(x.size(), 0.004);
		std::mt19937 rng(11);
		std::normal_distribution<double> g(0.0, 0.002);
		std::uniform_real_distribution<double> far(-2.0, 2.0);
		for (size_t i = 0; i < x.size(); i++) {
			if (i % 2)   /* every other pair is an outlier */
				y.push_back(T.apply(x[i]) + Vec3(far(rng), far(rng), far(rng)));
			else
				y.push_back(T.apply(x[i]) + Vec3(g(rng), g(rng), g(rng)));
		}
		RansacParams rp;
		rp.rigid = rigid;
		RansacResult r = ransac_similarity(x, y, sig, rp);
		assert_true(r.ok);
		int wrong = 0;
		for (int i : r.inliers)
			wrong += i % 2;
		printf("ransac (%s): %zu inliers, %d of them outliers, %d iterations, rot err %.4f deg, scale %.5f\n",
		       rigid ? "rigid" : "similarity", r.inliers.size(), wrong, r.iterations, rot_err_deg(r.T.R, T.R), r.T.s);
		assert_true(r.inliers.size() >= 95 && r.inliers.size() <= 105);
		assert_true(wrong <= 3);
		assert_true(rot_err_deg(r.T.R, T.R) < 0.05);
		assert_true((r.T.t - T.t).norm() < 0.005);
		assert_near(r.T.s, T.s, 2e-3);
	}
}

/* --- simulated frames ------------------------------------------------------- */

struct Sim {
	tm_config cfg;
	sim_rig *rig = nullptr;
	cam *c = nullptr;
};

void sim_open(Sim *s, const char *scene, bool noise)
{
	cfg_defaults(&s->cfg);
	assert_int_equal(cfg_set(&s->cfg, "sim", "scene", scene, NULL, 0), 0);
	s->cfg.sim.noise = noise;
	s->rig = sim_rig_new();
	char err[256] = "";
	s->c = cam_create(&s->cfg, s->rig, err, sizeof(err));
	if (!s->c)
		fail_msg("cam_create: %s", err);
}

void sim_close(Sim *s)
{
	cam_destroy(s->c);
	sim_rig_free(s->rig);
}

tm_frame *grab(Sim *s, double deg)
{
	tm_frame *f = tm_frame_new(TM_SR4K_WIDTH, TM_SR4K_HEIGHT, true);
	sim_rig_set_angle(s->rig, deg);
	assert_int_equal(cam_grab(s->c, f), 0);
	f->has_angle = true;
	f->angle_deg = deg;
	return f;
}

vis_view *view_of(Sim *s, const tm_frame *f)
{
	char err[256] = "";
	vis_view *v = vis_view_new(&cam_get_info(s->c)->intr, f, nullptr, err, sizeof(err));
	if (!v)
		fail_msg("vis_view_new: %s", err);
	return v;
}

Iso3 true_pair(const tm_frame *a, const tm_frame *b)
{
	return iso_from_pose(a->truth).inverse() * iso_from_pose(b->truth);
}

tm_pose bare_prior(double from_deg, double to_deg)
{
	double th = (to_deg - from_deg) * M_PI / 180.0;
	return tm_pose{ { 0, 0, 0 }, { 0, std::sin(0.5 * th), 0, std::cos(0.5 * th) } };
}

void test_icp_converges(void **)
{
	Sim s;
	sim_open(&s, "room", false);
	tm_frame *a = grab(&s, 100), *b = grab(&s, 110);
	vis_view *va = view_of(&s, a), *vb = view_of(&s, b);
	Iso3 T = true_pair(a, b);
	/* perturbed: half a degree about a skew axis, 1.5 cm */
	Iso3 start = T;
	start.linear() = Eigen::AngleAxisd(0.5 * M_PI / 180, Vec3(0.3, 1, 0.2).normalized()).toRotationMatrix() * T.linear();
	start.translation() += Vec3(0.01, -0.005, 0.01);
	IcpParams ip;
	ip.iterations = 20;
	ip.dist0_m = 0.1;
	IcpResult r = icp_point_to_plane(*va, *vb, start, ip);
	double er = rot_err_deg(r.T.linear(), T.linear()), et = (r.T.translation() - T.translation()).norm();
	printf("icp from 0.5 deg / 15 mm off: %.4f deg, %.2f mm, %d points, %d iterations, rms %.2f mm\n", er, et * 1e3,
	       r.points, r.iterations, r.rms * 1e3);
	assert_true(r.ok);
	assert_true(er < 0.05);
	assert_true(et < 0.007);   /* the smoothed target planes cost this low-noise case ~4 mm (raw: 0.6) */
	vis_view_free(va);
	vis_view_free(vb);
	tm_frame_free(a);
	tm_frame_free(b);
	sim_close(&s);
}

void test_room_pairs(void **)
{
	Sim s;
	sim_open(&s, "room", true);
	/* the true table angles; the prior is the bare commanded step */
	const double ang[] = { 10, 20, 30 };
	tm_frame *f[3];
	vis_view *v[3];
	for (int i = 0; i < 3; i++) {
		f[i] = grab(&s, ang[i]);
		v[i] = view_of(&s, f[i]);
		assert_true(vis_view_points(v[i]) > 15000);
		assert_true(vis_view_keypoints(v[i]) > 100);
	}
	for (int i = 1; i < 3; i++) {
		tm_pose prior = bare_prior(ang[i - 1], ang[i]), out;
		vis_quality q;
		int rc = vis_register(v[i - 1], v[i], &prior, nullptr, &out, &q);
		Iso3 T = true_pair(f[i - 1], f[i]), E = iso_from_pose(out);
		double er = rot_err_deg(E.linear(), T.linear()), et = (E.translation() - T.translation()).norm();
		printf("room %g -> %g: %s, %d tiepoints, %d inliers, scale %.4f, %.4f deg, %.2f mm, %.2f ms; %s\n",
		       ang[i - 1], ang[i], vis_method_name(q.method), q.tiepoints, q.inliers, q.scale, er, et * 1e3, q.ms,
		       q.note);
		assert_int_equal(rc, 0);
		assert_int_equal(q.method, VIS_METHOD_FEATURES);
		assert_true(q.inliers >= 12);
		assert_near(q.scale, 1.0, 0.03);
		assert_true(er < 0.15);
		assert_true(et < 0.005);
	}
	for (int i = 0; i < 3; i++) {
		vis_view_free(v[i]);
		tm_frame_free(f[i]);
	}
	sim_close(&s);
}

void test_wall_falls_back(void **)
{
	Sim s;
	sim_open(&s, "wall", true);
	tm_frame *a = grab(&s, 0), *b = grab(&s, 10);
	vis_view *va = view_of(&s, a), *vb = view_of(&s, b);
	tm_pose prior = bare_prior(0, 10), out;
	vis_quality q;
	int rc = vis_register(va, vb, &prior, nullptr, &out, &q);
	Iso3 T = true_pair(a, b), E = iso_from_pose(out);
	printf("wall: rc %d, %s, flagged %d, %d tiepoints, %d inliers, %.3f deg, %.1f mm, sd %.3f deg / %.1f mm; %s\n",
	       rc, vis_method_name(q.method), q.flagged, q.tiepoints, q.inliers, rot_err_deg(E.linear(), T.linear()),
	       (E.translation() - T.translation()).norm() * 1e3, q.post_sd_deg, q.post_sd_m * 1e3, q.note);
	assert_true(rc == 0 || rc == 1);
	assert_true(q.method == VIS_METHOD_DENSE || q.method == VIS_METHOD_PRIOR);
	assert_true(q.flagged);
	assert_true(q.note[0] != 0);
	if (q.method == VIS_METHOD_PRIOR) {
		assert_int_equal(rc, 1);
		assert_true(memcmp(&out, &prior, sizeof(out)) == 0 || rot_err_deg(E.linear(), iso_from_pose(prior).linear()) < 1e-9);
	}
	/* whatever decided stays within the gate of the prior */
	vis_params p;
	vis_params_default(&p);
	assert_true(q.prior_dev_deg <= p.gate_rot_deg && q.prior_dev_m <= p.gate_trans_m);
	vis_view_free(va);
	vis_view_free(vb);
	tm_frame_free(a);
	tm_frame_free(b);
	sim_close(&s);
}

/* The MAP step on a plane-only pair. A plain wall fixes its normal
 * translation and two rotations; the in-plane translations and the turn
 * about the normal are the data's to leave free. Started 3 cm off along
 * the wall, ICP without a prior (and no hold) stays wherever it slid to;
 * with the prior (the truth, known to a millimetre and a few hundredths of
 * a degree, as a calibrated rig knows it) the free directions come back to
 * it while the wall still decides its normal. */
void test_map_plane_holds(void **)
{
	Sim s;
	sim_open(&s, "wall", true);
	tm_frame *a = grab(&s, 0), *b = grab(&s, 10);
	vis_view *va = view_of(&s, a), *vb = view_of(&s, b);
	const Iso3 T = true_pair(a, b);
	Iso3 start = T;
	start.translation() += Vec3(0.03, 0.02, 0.0);   /* along the wall z = 2 m */
	IcpParams free_ip;
	free_ip.iterations = 20;
	free_ip.dist0_m = 0.05;
	free_ip.hold_m = 1e6;   /* no hold: only the data */
	IcpResult r0 = icp_point_to_plane(*va, *vb, start, free_ip);
	const double slide = (r0.T.translation() - T.translation()).head<2>().norm();

	Eigen::Matrix<double, 6, 6> C = Eigen::Matrix<double, 6, 6>::Zero();
	C.diagonal() << std::pow(0.03 * M_PI / 180, 2), std::pow(0.03 * M_PI / 180, 2), std::pow(0.03 * M_PI / 180, 2),
		1e-6, 1e-6, 1e-6;
	Eigen::Matrix<double, 6, 6> L = C.inverse();
	IcpParams map_ip = free_ip;
	map_ip.prior_T = &T;
	map_ip.prior_info = &L;
	IcpResult r1 = icp_point_to_plane(*va, *vb, start, map_ip);
	const double held = (r1.T.translation() - T.translation()).norm();
	printf("plane only, started 36 mm off along the wall: %.1f mm off without the prior, %.2f mm with it"
	       " (%.4f deg); %d of 6 directions weak\n",
	       slide * 1e3, held * 1e3, rot_err_deg(r1.T.linear(), T.linear()), r1.weak);
	assert_true(r0.ok && r1.ok);
	assert_true(r0.weak >= 1);           /* the wall leaves directions free */
	assert_true(slide > 0.02);           /* and without a prior they stay off */
	assert_true(held < 0.002);           /* with it, they come from the prior */
	assert_true(rot_err_deg(r1.T.linear(), T.linear()) < 0.05);
	/* the information reported is the data's alone: the free directions
	 * show as (nearly) nothing there */
	Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> es(r1.info);
	assert_true(es.eigenvalues()(0) < 1e-3 * es.eigenvalues()(5));

	/* the same through vis_register_map with the calibrated covariance:
	 * not flagged (the prior knows what the wall does not), a wrong prior
	 * 2 cm across the wall's normal (the direction the data fix) is */
	tm_pose prior = pose_from_iso(T), out;
	double cov[36];
	for (int i = 0; i < 36; i++)
		cov[i] = C(i / 6, i % 6);
	vis_quality q;
	int rc = vis_register_map(va, vb, &prior, cov, nullptr, &out, &q);
	Iso3 E = iso_from_pose(out);
	printf("wall, calibrated MAP: rc %d, %s, flagged %d, %.3f deg, %.2f mm, chi2 %.1f, sd %.3f deg / %.2f mm; %s\n", rc,
	       vis_method_name(q.method), q.flagged, rot_err_deg(E.linear(), T.linear()),
	       (E.translation() - T.translation()).norm() * 1e3, q.prior_chi2, q.post_sd_deg, q.post_sd_m * 1e3, q.note);
	assert_int_equal(rc, 0);
	assert_false(q.flagged);
	assert_true(rot_err_deg(E.linear(), T.linear()) < 0.05);
	assert_true((E.translation() - T.translation()).norm() < 0.002);
	Iso3 Tw = T;
	Tw.translation() += T.linear() * Vec3(0, 0, 0.0) + Vec3(0, 0, 0.02);
	prior = pose_from_iso(Tw);
	rc = vis_register_map(va, vb, &prior, cov, nullptr, &out, &q);
	printf("wall, prior 20 mm off the wall's normal: rc %d, flagged %d, chi2 %.0f; %s\n", rc, q.flagged, q.prior_chi2,
	       q.note);
	assert_true(rc == 0 || rc == 1);
	assert_true(q.flagged);
	vis_view_free(va);
	vis_view_free(vb);
	tm_frame_free(a);
	tm_frame_free(b);
	sim_close(&s);
}

void test_bad_input(void **)
{
	Sim s;
	sim_open(&s, "room", true);
	const tm_intrinsics *intr = &cam_get_info(s.c)->intr;
	tm_frame *a = grab(&s, 0), *b = grab(&s, 10);
	char err[256];

	/* a frame of the wrong size */
	tm_frame *small = tm_frame_new(100, 80, true);
	errno = 0;
	assert_null(vis_view_new(intr, small, nullptr, err, sizeof(err)));
	assert_int_equal(errno, EINVAL);
	assert_non_null(strstr(err, "100x80"));
	tm_frame_free(small);

	/* no valid depth at all */
	tm_frame *dark = tm_frame_new(TM_SR4K_WIDTH, TM_SR4K_HEIGHT, true);
	errno = 0;
	assert_null(vis_view_new(intr, dark, nullptr, err, sizeof(err)));
	assert_int_equal(errno, EINVAL);
	assert_non_null(strstr(err, "usable depth"));
	tm_frame_free(dark);

	/* NaN and absurd intrinsics */
	tm_intrinsics bad = *intr;
	bad.fx = NAN;
	assert_null(vis_view_new(&bad, a, nullptr, err, sizeof(err)));
	assert_int_equal(errno, EINVAL);
	bad = *intr;
	bad.dist[0] = INFINITY;
	assert_null(vis_view_new(&bad, a, nullptr, err, sizeof(err)));
	bad = *intr;
	bad.cx = 1e9;
	assert_null(vis_view_new(&bad, a, nullptr, err, sizeof(err)));
	assert_null(vis_view_new(nullptr, a, nullptr, err, sizeof(err)));

	/* NaN, huge and non-unit priors: -EINVAL, the pose filled, flagged */
	vis_view *va = view_of(&s, a), *vb = view_of(&s, b);
	tm_pose out;
	vis_quality q;
	tm_pose p = bare_prior(0, 10);
	p.q[1] = NAN;
	assert_int_equal(vis_register(va, vb, &p, nullptr, &out, &q), -EINVAL);
	assert_true(q.flagged);
	assert_int_equal(q.method, VIS_METHOD_PRIOR);
	assert_true(std::isfinite(out.q[3]) && std::isfinite(out.t[0]));
	p = bare_prior(0, 10);
	p.t[2] = 1e12;
	assert_int_equal(vis_register(va, vb, &p, nullptr, &out, &q), -EINVAL);
	p = bare_prior(0, 10);
	p.q[3] = 5;
	assert_int_equal(vis_register(va, vb, &p, nullptr, &out, &q), -EINVAL);
	assert_int_equal(vis_register(va, vb, nullptr, nullptr, &out, &q), -EINVAL);
	p = bare_prior(0, 10);
	assert_int_equal(vis_register(nullptr, vb, &p, nullptr, &out, &q), -EINVAL);
	/* parameters out of range */
	vis_params pp;
	vis_params_default(&pp);
	pp.gate_rot_deg = NAN;
	assert_int_equal(vis_register(va, vb, &p, &pp, &out, &q), -EINVAL);
	/* a prior far from the truth (30 deg off): no garbage pose from the
	 * features; whatever decides stays within the gate of what was given */
	tm_pose wrong = bare_prior(0, 40);
	int rc = vis_register(va, vb, &wrong, nullptr, &out, &q);
	printf("prior 30 deg off: rc %d, %s, flagged %d; %s\n", rc, vis_method_name(q.method), q.flagged, q.note);
	assert_true(rc == 0 || rc == 1);
	vis_params_default(&pp);
	assert_true(q.prior_dev_deg <= pp.gate_rot_deg);
	vis_view_free(va);
	vis_view_free(vb);
	tm_frame_free(a);
	tm_frame_free(b);
	sim_close(&s);
}

void test_method_names(void **)
{
	assert_string_equal(vis_method_name(VIS_METHOD_FEATURES), "features");
	assert_string_equal(vis_method_name(VIS_METHOD_DENSE), "dense");
	assert_string_equal(vis_method_name(VIS_METHOD_PRIOR), "prior");
	assert_string_equal(vis_method_name(VIS_METHOD_LOOP), "loop");
	assert_string_equal(vis_method_name((vis_method)99), "unknown");
	assert_int_equal(vis_view_points(nullptr), 0);
	vis_view_free(nullptr);
}

} /* namespace */

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_umeyama_exact),
		cmocka_unit_test(test_ransac_half_outliers),
		cmocka_unit_test(test_icp_converges),
		cmocka_unit_test(test_room_pairs),
		cmocka_unit_test(test_wall_falls_back),
		cmocka_unit_test(test_map_plane_holds),
		cmocka_unit_test(test_bad_input),
		cmocka_unit_test(test_method_names),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

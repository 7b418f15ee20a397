/* test_vision_global.cpp - the pose graph, the turntable prior and the fit
 * of its calibration (src/vision/posegraph.cpp, turntable.cpp).
 *
 * Written in the C side's terms on purpose: the truth is built with geom.h,
 * not with the Eigen code under test. */
#include <errno.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

extern "C" {
#include <cmocka.h>

#include "tofmosaic/common/frame.h"
#include "tofmosaic/common/geom.h"
}
#include "tofmosaic/vision/vision.h"
#include "sim/rng.h"
#include "tm_test.h"

/* --- helpers ------------------------------------------------------------------ */

static void normalize(double v[3])
{
	double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
	for (int k = 0; k < 3; k++)
		v[k] /= n;
}

/* A pose from a rotation vector [rad] and a translation [m]. */
static struct tm_pose pose_rv(const double rv[3], const double t[3])
{
	struct tm_pose p;
	geom_pose_identity(&p);
	double th = sqrt(rv[0] * rv[0] + rv[1] * rv[1] + rv[2] * rv[2]), r[9];
	if (th > 0) {
		geom_axis_angle(rv, th, r);
		geom_mat_to_quat(r, p.q);
	}
	for (int k = 0; k < 3; k++)
		p.t[k] = t[k];
	return p;
}

/* The turn by angle [rad] about the line through point with direction axis. */
static struct tm_pose turn(const double axis[3], const double point[3], double angle)
{
	struct tm_pose p;
	double r[9], rp[3];
	geom_axis_angle(axis, angle, r);
	geom_mat_to_quat(r, p.q);
	geom_mat_vec(r, point, rp);
	for (int k = 0; k < 3; k++)
		p.t[k] = point[k] - rp[k];
	return p;
}

static struct tm_pose relative(const struct tm_pose *a, const struct tm_pose *b)
{
	struct tm_pose inv, out;
	geom_pose_inverse(a, &inv);
	geom_pose_compose(&inv, b, &out);
	return out;
}

/* p * (Exp(rv), t): a perturbation in p's own frame */
static struct tm_pose perturb(const struct tm_pose *p, const double rv[3], const double t[3])
{
	struct tm_pose d = pose_rv(rv, t), out;
	geom_pose_compose(p, &d, &out);
	return out;
}

static double deg(double rad)
{
	return TM_RAD2DEG(rad);
}

/* The simulator's rig: axis tilted 1 degree towards azimuth 30 degrees,
 * seen from a camera that is not pitched (so the tilt is from camera y). */
static void sim_axis(double a[3])
{
	double t = TM_DEG2RAD(1.0), z = TM_DEG2RAD(30.0);
	a[0] = -sin(t) * sin(z);
	a[1] = cos(t);
	a[2] = -sin(t) * cos(z);
}

/* A point on the axis line at distance lever from the camera centre. */
static void lever_point(const double a[3], double lever, double p[3])
{
	double v[3] = { 0.4, 0.0, 1.0 }, d = v[0] * a[0] + v[1] * a[1] + v[2] * a[2];
	for (int k = 0; k < 3; k++)
		p[k] = v[k] - d * a[k];
	normalize(p);
	for (int k = 0; k < 3; k++)
		p[k] *= -lever; /* the axis behind the camera */
}

static void gauss3(struct rng *r, double sigma, double out[3])
{
	double g[4];
	rng_gauss2(r, &g[0], &g[1]);
	rng_gauss2(r, &g[2], &g[3]);
	for (int k = 0; k < 3; k++)
		out[k] = sigma * g[k];
}

/* --- the pose graph ---------------------------------------------------------- */

#define NLOOP 24
#define STEP_DEG 15.0

struct loop {
	struct tm_pose truth[NLOOP];
	struct tm_pose chained[NLOOP];
	struct vis_edge edges[3 * NLOOP];
	int nedges;
};

/* 24 stops of 15 degrees on a tilted axis with a lever arm: k->k+1 edges
 * with noise and a drift (a registration bias), k->k+2 edges and the loop
 * edge last->first with noise only; the starting poses are the chain. */
static void make_loop(struct loop *L, double drift_deg, double drift_m, double sig_deg, double sig_m)
{
	double a[3], p[3];
	sim_axis(a);
	lever_point(a, 0.05, p);
	for (int k = 0; k < NLOOP; k++)
		L->truth[k] = turn(a, p, TM_DEG2RAD(STEP_DEG * k));
	struct rng r;
	rng_seed(&r, 42, 7);
	const double drift_rv_axis[3] = { 0.3, 1.0, 0.2 };
	double drv[3], dt[3] = { drift_m, 0.0, -0.5 * drift_m };
	double n = sqrt(0.09 + 1.0 + 0.04);
	for (int k = 0; k < 3; k++)
		drv[k] = TM_DEG2RAD(drift_deg) * drift_rv_axis[k] / n;
	L->nedges = 0;
	for (int span = 1; span <= 2; span++) {
		for (int k = 0; k + span < NLOOP; k++) {
			struct vis_edge *e = &L->edges[L->nedges++];
			e->from = k;
			e->to = k + span;
			struct tm_pose rel = relative(&L->truth[k], &L->truth[k + span]);
			double nr[3], nt[3];
			gauss3(&r, TM_DEG2RAD(sig_deg), nr);
			gauss3(&r, sig_m, nt);
			if (span == 1)
				for (int j = 0; j < 3; j++)
					nr[j] += drv[j], nt[j] += dt[j];
			e->rel = perturb(&rel, nr, nt);
			e->w_rot = 1.0 / pow(TM_DEG2RAD(sig_deg > 0 ? sig_deg : 0.05), 2);
			e->w_trans = 1.0 / pow(sig_m > 0 ? sig_m : 0.002, 2);
		}
	}
	struct vis_edge *e = &L->edges[L->nedges++];
	e->from = NLOOP - 1;
	e->to = 0;
	struct tm_pose rel = relative(&L->truth[NLOOP - 1], &L->truth[0]);
	double nr[3], nt[3];
	gauss3(&r, TM_DEG2RAD(sig_deg), nr);
	gauss3(&r, sig_m, nt);
	e->rel = perturb(&rel, nr, nt);
	e->w_rot = L->edges[0].w_rot;
	e->w_trans = L->edges[0].w_trans;

	L->chained[0] = L->truth[0];
	for (int k = 1; k < NLOOP; k++)
		geom_pose_compose(&L->chained[k - 1], &L->edges[k - 1].rel, &L->chained[k]);
}

/* The angle between two rotations [rad], precise near zero (acos of the
 * quaternion dot product is not: its error is 1e-8 rad). */
static double rot_between(const struct tm_pose *a, const struct tm_pose *b)
{
	struct tm_pose r = relative(a, b);
	return 2.0 * atan2(sqrt(r.q[0] * r.q[0] + r.q[1] * r.q[1] + r.q[2] * r.q[2]), fabs(r.q[3]));
}

static void max_error(const struct tm_pose *poses, const struct tm_pose *truth, int n, double *rot_deg, double *trans_m)
{
	*rot_deg = *trans_m = 0;
	for (int k = 0; k < n; k++) {
		*rot_deg = fmax(*rot_deg, deg(rot_between(&poses[k], &truth[k])));
		*trans_m = fmax(*trans_m, geom_translation_between(&poses[k], &truth[k]));
	}
}

static void test_loop_closure_spreads_drift(void **state)
{
	static struct loop L;
	make_loop(&L, 0.1, 0.002, 0.03, 0.001);
	struct tm_pose poses[NLOOP];
	memcpy(poses, L.chained, sizeof(poses));
	double rot0, trans0, rot1, trans1;
	max_error(poses, L.truth, NLOOP, &rot0, &trans0);

	struct vis_loop_report rep;
	assert_int_equal(vis_optimize_poses(poses, NLOOP, L.edges, L.nedges, &rep), 0);
	max_error(poses, L.truth, NLOOP, &rot1, &trans1);
	printf("loop 24 x 15 deg, drift 0.1 deg + 2 mm per edge: closure %.3f deg %.1f mm -> worst edge %.3f deg %.1f mm "
	       "(%d iterations); worst pose vs truth %.3f deg %.1f mm -> %.3f deg %.1f mm\n",
	       rep.before_deg, rep.before_m * 1e3, rep.after_deg, rep.after_m * 1e3, rep.iterations, rot0,
	       trans0 * 1e3, rot1, trans1 * 1e3);

	/* the chain drifted 23 x 0.1 degrees: the loop edge sees it */
	assert_true(rep.before_deg > 2.0);
	assert_true(rep.before_m > 0.005);
	/* after: spread over the chain; what is left on the worst edge is about
	 * one edge's drift, which the k->k+2 edges do not share */
	/* measured (deterministic): 2.069 -> 0.127 deg, the worst pose 2.089 -> 0.123 */
	assert_true(rep.after_deg < rep.before_deg / 12);
	assert_true(rep.after_m < rep.before_m / 2);
	/* and every pose nearer the truth */
	assert_true(rot1 < rot0 / 12);
	assert_true(trans1 < trans0 / 3);
	assert_true(rep.iterations >= 1 && rep.iterations < 100);
	/* the reference stays */
	assert_memory_equal(&poses[0], &L.chained[0], sizeof(poses[0]));

	/* the chain and the loop edge alone: the loop's misfit ends up spread
	 * evenly, each of the 24 edges taking about 1/24 of it */
	struct vis_edge ring[NLOOP];
	memcpy(ring, L.edges, (NLOOP - 1) * sizeof(ring[0]));
	ring[NLOOP - 1] = L.edges[L.nedges - 1];
	memcpy(poses, L.chained, sizeof(poses));
	assert_int_equal(vis_optimize_poses(poses, NLOOP, ring, NLOOP, &rep), 0);
	double lo = INFINITY, hi = 0;
	for (int k = 0; k < NLOOP; k++) {
		struct tm_pose est = relative(&poses[ring[k].from], &poses[ring[k].to]);
		double m = deg(rot_between(&est, &ring[k].rel));
		lo = fmin(lo, m);
		hi = fmax(hi, m);
	}
	printf("chain + loop edge only: closure %.3f deg -> every edge off by %.4f..%.4f deg (1/24 = %.4f)\n",
	       rep.before_deg, lo, hi, rep.before_deg / NLOOP);
	assert_true(lo > 0.7 * rep.before_deg / NLOOP);
	assert_true(hi < 1.3 * rep.before_deg / NLOOP);
}

static void test_consistent_graph_left_alone(void **state)
{
	static struct loop L;
	make_loop(&L, 0, 0, 0, 0);
	struct tm_pose poses[NLOOP];
	memcpy(poses, L.truth, sizeof(poses));
	struct vis_loop_report rep;
	assert_int_equal(vis_optimize_poses(poses, NLOOP, L.edges, L.nedges, &rep), 0);
	assert_true(rep.before_deg < 1e-9 && rep.before_m < 1e-9);
	assert_true(rep.after_deg < 1e-9 && rep.after_m < 1e-9);
	double rot, trans;
	max_error(poses, L.truth, NLOOP, &rot, &trans);
	assert_true(rot < 1e-9);
	assert_true(trans < 1e-11);

	/* a chain without a loop is consistent with itself as well */
	memcpy(poses, L.chained, sizeof(poses));
	assert_int_equal(vis_optimize_poses(poses, NLOOP, L.edges, NLOOP - 1, &rep), 0);
	max_error(poses, L.chained, NLOOP, &rot, &trans);
	assert_true(rot < 1e-9 && trans < 1e-11);

	/* one pose: nothing to do, no edge needed */
	assert_int_equal(vis_optimize_poses(poses, 1, NULL, 0, &rep), 0);
}

static void test_first_pose_fixed(void **state)
{
	/* the reference anywhere (not the identity), exact edges, a poor start */
	static struct loop L;
	make_loop(&L, 0, 0, 0, 0);
	double rv0[3] = { 0.1, -0.3, 0.2 }, t0[3] = { 1.0, -2.0, 0.5 };
	struct tm_pose ref = pose_rv(rv0, t0), truth[NLOOP], poses[NLOOP];
	for (int k = 0; k < NLOOP; k++)
		geom_pose_compose(&ref, &L.truth[k], &truth[k]);
	struct rng r;
	rng_seed(&r, 3, 3);
	poses[0] = ref;
	for (int k = 1; k < NLOOP; k++) {
		double nr[3], nt[3];
		gauss3(&r, TM_DEG2RAD(3), nr);
		gauss3(&r, 0.05, nt);
		poses[k] = perturb(&truth[k], nr, nt);
	}
	struct vis_loop_report rep;
	assert_int_equal(vis_optimize_poses(poses, NLOOP, L.edges, L.nedges, &rep), 0);
	assert_memory_equal(&poses[0], &ref, sizeof(ref));
	double rot, trans;
	max_error(poses, truth, NLOOP, &rot, &trans);
	assert_true(rot < 1e-7);
	assert_true(trans < 1e-9);
	assert_true(rep.after_deg < 1e-7);
}

static void test_graph_refusals(void **state)
{
	static struct loop L;
	make_loop(&L, 0, 0, 0, 0);
	struct tm_pose poses[NLOOP];
	memcpy(poses, L.chained, sizeof(poses));
	struct vis_edge e[3] = { L.edges[0], L.edges[1], L.edges[2] };

	/* an edge to a pose that does not exist */
	e[1].to = NLOOP;
	assert_int_equal(vis_optimize_poses(poses, NLOOP, e, 3, NULL), -EINVAL);
	e[1] = L.edges[1];
	/* a weight that is no weight */
	e[2].w_trans = 0;
	assert_int_equal(vis_optimize_poses(poses, 4, e, 3, NULL), -EINVAL);
	e[2].w_trans = NAN;
	assert_int_equal(vis_optimize_poses(poses, 4, e, 3, NULL), -EINVAL);
	e[2] = L.edges[2];
	/* a self loop, a broken quaternion */
	e[0].to = e[0].from;
	assert_int_equal(vis_optimize_poses(poses, 4, e, 3, NULL), -EINVAL);
	e[0] = L.edges[0];
	e[0].rel.q[0] = e[0].rel.q[1] = e[0].rel.q[2] = e[0].rel.q[3] = 0;
	assert_int_equal(vis_optimize_poses(poses, 4, e, 3, NULL), -EINVAL);
	e[0] = L.edges[0];
	/* pose 4 has no edge: it could be anywhere */
	assert_int_equal(vis_optimize_poses(poses, 5, e, 3, NULL), -EINVAL);
	assert_int_equal(vis_optimize_poses(NULL, 4, e, 3, NULL), -EINVAL);
	/* and nothing was touched */
	assert_memory_equal(poses, L.chained, sizeof(poses));
	assert_int_equal(vis_optimize_poses(poses, 4, e, 3, NULL), 0);
}

/* --- the turntable ----------------------------------------------------------- */

/* n poses at commanded angles start_deg + k step, true angle scale * commanded */
static void make_turns(const double a[3], const double p[3], double scale, double start_deg, double step_deg, int n,
		       struct tm_pose *poses, double *angles)
{
	for (int k = 0; k < n; k++) {
		angles[k] = start_deg + step_deg * k;
		poses[k] = turn(a, p, TM_DEG2RAD(scale * (angles[k] - start_deg)));
	}
}

static double tilt_from_y_deg(const double a[3])
{
	return deg(acos(fmin(1.0, a[1])));
}

static double norm3(const double v[3])
{
	return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
}

static void test_fit_exact(void **state)
{
	double a[3], p[3];
	sim_axis(a);
	lever_point(a, 0.05, p);
	const double scale = 1.0025;
	struct tm_pose poses[NLOOP];
	double angles[NLOOP];
	make_turns(a, p, scale, 10.0, STEP_DEG, NLOOP, poses, angles);

	struct vis_turntable tt;
	assert_int_equal(vis_fit_turntable(poses, angles, NLOOP, &tt), 0);
	assert_true(tt.valid);
	assert_int_equal(tt.poses, NLOOP);
	for (int k = 0; k < 3; k++) {
		assert_near(tt.axis[k], a[k], 1e-6);
		assert_near(tt.point[k], p[k], 1e-6);
	}
	assert_near(tt.angle_scale, scale, 1e-6);
	assert_near(tilt_from_y_deg(tt.axis), 1.0, 1e-6);
	assert_near(norm3(tt.point), 0.05, 1e-6);
	assert_true(tt.rms_deg < 1e-6 && tt.rms_m < 1e-8);

	/* the least the fit takes: 3 poses over 20 degrees, and a reference
	 * that is not the first pose */
	struct tm_pose three[3], inv;
	double ang3[3] = { -10.0, 0.0, 10.0 };
	for (int k = 0; k < 3; k++)
		three[k] = turn(a, p, TM_DEG2RAD(scale * ang3[k]));
	geom_pose_inverse(&three[1], &inv);
	for (int k = 0; k < 3; k++)
		geom_pose_compose(&inv, &three[k], &three[k]);
	assert_int_equal(vis_fit_turntable(three, ang3, 3, &tt), 0);
	for (int k = 0; k < 3; k++) {
		assert_near(tt.axis[k], a[k], 1e-6);
		assert_near(tt.point[k], p[k], 1e-6);
	}
	assert_near(tt.angle_scale, scale, 1e-6);
}

static void test_fit_noisy(void **state)
{
	double a[3], p[3];
	sim_axis(a);
	lever_point(a, 0.05, p);
	const double scale = 0.998;
	struct tm_pose poses[NLOOP];
	double angles[NLOOP];
	make_turns(a, p, scale, 0.0, STEP_DEG, NLOOP, poses, angles);
	/* what a registration delivers: 0.05 degrees, 2 mm (not on the reference) */
	struct rng r;
	rng_seed(&r, 11, 5);
	for (int k = 1; k < NLOOP; k++) {
		double nr[3], nt[3];
		gauss3(&r, TM_DEG2RAD(0.05), nr);
		gauss3(&r, 0.002, nt);
		const double zero[3] = { 0, 0, 0 };
		poses[k] = perturb(&poses[k], nr, zero);
		for (int j = 0; j < 3; j++)
			poses[k].t[j] += nt[j];
	}
	struct vis_turntable tt;
	assert_int_equal(vis_fit_turntable(poses, angles, NLOOP, &tt), 0);
	double cosang = tt.axis[0] * a[0] + tt.axis[1] * a[1] + tt.axis[2] * a[2];
	double axis_err = deg(acos(fmin(1.0, cosang)));
	double pt_err = sqrt(pow(tt.point[0] - p[0], 2) + pow(tt.point[1] - p[1], 2) + pow(tt.point[2] - p[2], 2));
	printf("noisy fit (0.05 deg, 2 mm): axis off by %.4f deg, tilt %.4f deg, lever %.2f mm (point off %.2f mm), "
	       "scale %.6f, rms %.4f deg %.2f mm\n",
	       axis_err, tilt_from_y_deg(tt.axis), norm3(tt.point) * 1e3, pt_err * 1e3, tt.angle_scale, tt.rms_deg,
	       tt.rms_m * 1e3);
	assert_true(axis_err < 0.1);
	assert_near(tilt_from_y_deg(tt.axis), 1.0, 0.1);
	assert_near(norm3(tt.point), 0.05, 0.003);
	assert_true(pt_err < 0.004);
	assert_near(tt.angle_scale, scale, 5e-4);
	/* residuals of the noise's size: |3D noise| is sqrt(3) sigma */
	assert_true(tt.rms_deg > 0.03 && tt.rms_deg < 0.2);
	assert_true(tt.rms_m > 0.001 && tt.rms_m < 0.006);
}

static void test_prior_round_trip(void **state)
{
	double a[3], p[3];
	sim_axis(a);
	lever_point(a, 0.05, p);
	struct tm_pose poses[NLOOP];
	double angles[NLOOP];
	make_turns(a, p, 1.01, 5.0, STEP_DEG, NLOOP, poses, angles);
	struct vis_turntable tt;
	assert_int_equal(vis_fit_turntable(poses, angles, NLOOP, &tt), 0);
	for (int i = 0; i < NLOOP; i += 5) {
		for (int j = 0; j < NLOOP; j += 3) {
			struct tm_pose pr, want = relative(&poses[i], &poses[j]);
			vis_turntable_prior(&tt, angles[i], angles[j], &pr);
			assert_true(rot_between(&pr, &want) < 1e-9);
			assert_true(geom_translation_between(&pr, &want) < 1e-8);
		}
	}
	/* the prior formula itself: Rot(axis, scale d), t = (I - R) point */
	struct vis_turntable c;
	memset(&c, 0, sizeof(c));
	c.valid = true;
	c.axis[2] = 1;
	c.point[0] = 0.1;
	c.angle_scale = 2.0;
	struct tm_pose pr;
	vis_turntable_prior(&c, 10.0, 55.0, &pr);
	assert_near(pr.q[2], sin(TM_DEG2RAD(45)), 1e-12); /* 90 degrees about z */
	assert_near(pr.q[3], cos(TM_DEG2RAD(45)), 1e-12);
	assert_near(pr.t[0], 0.1, 1e-12);
	assert_near(pr.t[1], -0.1, 1e-12);
	assert_near(pr.t[2], 0.0, 1e-12);
}

static void test_prior_uncalibrated(void **state)
{
	struct tm_pose pr;
	struct vis_turntable invalid;
	memset(&invalid, 0, sizeof(invalid));
	invalid.axis[0] = 1; /* ignored: not valid */
	const struct vis_turntable *calibs[2] = { NULL, &invalid };
	for (int c = 0; c < 2; c++) {
		vis_turntable_prior(calibs[c], 30.0, 40.0, &pr);
		/* a bare turn about camera +y, no translation */
		assert_near(pr.q[0], 0, 1e-15);
		assert_near(pr.q[1], sin(TM_DEG2RAD(5)), 1e-12);
		assert_near(pr.q[2], 0, 1e-15);
		assert_near(pr.q[3], cos(TM_DEG2RAD(5)), 1e-12);
		assert_true(pr.t[0] == 0 && pr.t[1] == 0 && pr.t[2] == 0);
		/* a growing angle pans right: the new optical axis points to +x */
		double z[3] = { 0, 0, 1 }, out[3], r[9];
		geom_quat_to_mat(pr.q, r);
		geom_mat_vec(r, z, out);
		assert_true(out[0] > 0.17);
	}
	vis_turntable_prior(NULL, 40.0, 30.0, &pr);
	assert_near(pr.q[1], -sin(TM_DEG2RAD(5)), 1e-12);
}

static void test_fit_refusals(void **state)
{
	double a[3], p[3];
	sim_axis(a);
	lever_point(a, 0.05, p);
	struct tm_pose poses[NLOOP];
	double angles[NLOOP];
	struct vis_turntable tt;

	make_turns(a, p, 1.0, 0.0, STEP_DEG, NLOOP, poses, angles);
	/* too few */
	assert_int_equal(vis_fit_turntable(poses, angles, 2, &tt), -EINVAL);
	assert_false(tt.valid);
	/* too narrow: 3 poses over 15 degrees */
	make_turns(a, p, 1.0, 0.0, 7.5, 3, poses, angles);
	assert_int_equal(vis_fit_turntable(poses, angles, 3, &tt), -EINVAL);
	assert_false(tt.valid);
	/* poses that do not turn although the table did */
	for (int k = 0; k < 5; k++) {
		geom_pose_identity(&poses[k]);
		angles[k] = 10.0 * k;
	}
	assert_int_equal(vis_fit_turntable(poses, angles, 5, &tt), -EINVAL);
	assert_false(tt.valid);
	/* poses that turn 1/3 as far as commanded: not a gearing error */
	make_turns(a, p, 1.0 / 3.0, 0.0, 10.0, 7, poses, angles);
	assert_int_equal(vis_fit_turntable(poses, angles, 7, &tt), -EINVAL);
	assert_false(tt.valid);
	/* not finite */
	make_turns(a, p, 1.0, 0.0, STEP_DEG, NLOOP, poses, angles);
	angles[3] = NAN;
	assert_int_equal(vis_fit_turntable(poses, angles, NLOOP, &tt), -EINVAL);
	angles[3] = 45.0;
	poses[5].t[1] = INFINITY;
	assert_int_equal(vis_fit_turntable(poses, angles, NLOOP, &tt), -EINVAL);
	assert_int_equal(vis_fit_turntable(NULL, angles, NLOOP, &tt), -EINVAL);
	assert_int_equal(vis_fit_turntable(poses, angles, NLOOP, NULL), -EINVAL);
}

/* --- the rig adjustment ------------------------------------------------------ */

/* A full turn of NLOOP stops on the simulator's tilted axis with a 5 cm
 * lever; the true angles are the commanded ones plus 0.15 deg of noise and
 * a 0.2 deg backlash; exact k->k+1, k->k+2 and loop edges. */
struct rig_case {
	double a[3], p[3];
	double cmd[NLOOP], phi[NLOOP];   /* [deg]; phi about frame 0's */
	struct tm_pose truth[NLOOP], start[NLOOP];
	struct vis_rig_edge edges[3 * NLOOP];
	int nedges;
};

static void make_rig_case(struct rig_case *c, double info_rot, double info_trans)
{
	struct rng r;
	rng_seed(&r, 12, 34);
	sim_axis(c->a);
	lever_point(c->a, 0.05, c->p);
	double true0 = 0;
	for (int k = 0; k < NLOOP; k++) {
		double g[2];
		rng_gauss2(&r, &g[0], &g[1]);
		c->cmd[k] = 10.0 + STEP_DEG * k;
		double truth = c->cmd[k] + 0.15 * g[0] + (k ? 0.2 : 0.0);
		if (k == 0)
			true0 = truth;
		c->phi[k] = truth - true0;
		c->truth[k] = turn(c->a, c->p, TM_DEG2RAD(c->phi[k]));
		/* the start: a bare turn about the camera's y axis by the command */
		double y[3] = { 0, 1, 0 }, o[3] = { 0, 0, 0 };
		c->start[k] = turn(y, o, TM_DEG2RAD(c->cmd[k] - c->cmd[0]));
	}
	c->nedges = 0;
	for (int k = 0; k < NLOOP; k++)
		for (int d = 1; d <= 2; d++) {
			int from = k, to = (k + d) % NLOOP;
			if (k + d >= NLOOP && !(d == 1 && k == NLOOP - 1))
				continue;
			struct vis_rig_edge *e = &c->edges[c->nedges++];
			e->from = from;
			e->to = to;
			e->rel = relative(&c->truth[from], &c->truth[to]);
			memset(e->info, 0, sizeof(e->info));
			for (int j = 0; j < 3; j++) {
				e->info[7 * j] = info_rot;
				e->info[7 * (j + 3)] = info_trans;
			}
		}
}

static void test_rig_exact(void **state)
{
	(void)state;
	static struct rig_case c;
	make_rig_case(&c, 1e10, 1e10);
	struct tm_pose poses[NLOOP];
	memcpy(poses, c.start, sizeof(poses));
	struct vis_rig_report rep;
	struct vis_rig_frame fr[NLOOP];
	assert_int_equal(vis_adjust_rig(poses, c.cmd, NLOOP, c.edges, c.nedges, NULL, &rep, fr, NULL), 0);
	printf("rig, exact: %d iterations, %.2f ms; axis err %.2e, point err %.2e m\n", rep.iterations, rep.ms,
	       fabs(rep.rig.axis[0] - c.a[0]) + fabs(rep.rig.axis[1] - c.a[1]) + fabs(rep.rig.axis[2] - c.a[2]),
	       fabs(rep.rig.point[0] - c.p[0]) + fabs(rep.rig.point[1] - c.p[1]) + fabs(rep.rig.point[2] - c.p[2]));
	assert_true(rep.rig.valid);
	for (int k = 0; k < 3; k++) {
		assert_near(rep.rig.axis[k], c.a[k], 1e-6);
		assert_near(rep.rig.point[k], c.p[k], 1e-6);
	}
	for (int i = 0; i < NLOOP; i++) {
		assert_near(TM_DEG2RAD(fr[i].angle_deg), TM_DEG2RAD(c.phi[i]), 1e-6);
		assert_true(rot_between(&poses[i], &c.truth[i]) < 1e-6);
		assert_true(geom_translation_between(&poses[i], &c.truth[i]) < 1e-6);
		assert_false(fr[i].outlier);
	}
	assert_int_equal(rep.outliers, 0);
	/* what is left: the rig's prior pulling the axis towards y, a few
	 * hundredths of a microradian against edges known to 1e-5 */
	assert_true(rep.after_deg < 1e-4 && rep.after_m < 1e-6);
	/* the start was a bare turn about y: the loop misfit before */
	assert_true(rep.before_deg > 0.5);
	/* the backlash and the noise are the angles' spread about the command */
	assert_true(rep.rig.sd_angle_deg > 0.05 && rep.rig.sd_angle_deg < 0.4);
}

/* One pair off by 1.5 degrees: down-weighted and its frames flagged as
 * outliers, the rest of the scan as if it were not there. */
static void test_rig_outlier(void **state)
{
	(void)state;
	static struct rig_case c;
	/* a registration's real worth: 0.02 deg, 0.3 mm */
	make_rig_case(&c, 1.0 / pow(TM_DEG2RAD(0.02), 2), 1.0 / pow(0.0003, 2));
	int bad = 7;   /* a k -> k+2 edge */
	assert_int_equal(c.edges[bad].to, c.edges[bad].from + 2);
	double rv[3] = { 0, TM_DEG2RAD(1.5), 0 }, t0[3] = { 0, 0, 0 };
	c.edges[bad].rel = perturb(&c.edges[bad].rel, rv, t0);
	struct tm_pose poses[NLOOP];
	memcpy(poses, c.start, sizeof(poses));
	struct vis_rig_report rep;
	struct vis_rig_frame fr[NLOOP];
	double chi2[3 * NLOOP];
	assert_int_equal(vis_adjust_rig(poses, c.cmd, NLOOP, c.edges, c.nedges, NULL, &rep, fr, chi2), 0);
	double wr, wt;
	max_error(poses, c.truth, NLOOP, &wr, &wt);

	printf("rig, one pair 1.5 deg off: worst pose %.4f deg / %.3f mm, %d outliers, its chi2 %.0f\n", wr,
	       wt * 1e3, rep.outliers, chi2[bad]);
	assert_int_equal(rep.outliers, 1);
	assert_true(chi2[bad] > 100);
	assert_true(fr[c.edges[bad].from].outlier && fr[c.edges[bad].to].outlier);
	int flagged = 0;
	for (int i = 0; i < NLOOP; i++)
		flagged += fr[i].outlier;
	assert_int_equal(flagged, 2);
	assert_true(wr < 0.01);
	assert_true(wt < 0.0005);
}

static void test_rig_refusals(void **state)
{
	(void)state;
	static struct rig_case c;
	make_rig_case(&c, 1e8, 1e8);
	struct tm_pose poses[NLOOP];
	memcpy(poses, c.start, sizeof(poses));
	assert_int_equal(vis_adjust_rig(poses, c.cmd, 1, c.edges, c.nedges, NULL, NULL, NULL, NULL), -EINVAL);
	assert_int_equal(vis_adjust_rig(NULL, c.cmd, NLOOP, c.edges, c.nedges, NULL, NULL, NULL, NULL), -EINVAL);
	c.edges[3].to = NLOOP;
	assert_int_equal(vis_adjust_rig(poses, c.cmd, NLOOP, c.edges, c.nedges, NULL, NULL, NULL, NULL), -EINVAL);
	c.edges[3].to = 4;
	c.edges[5].info[0] = NAN;
	assert_int_equal(vis_adjust_rig(poses, c.cmd, NLOOP, c.edges, c.nedges, NULL, NULL, NULL, NULL), -EINVAL);
	c.edges[5].info[0] = 1e8;
	double cmd[NLOOP];
	memcpy(cmd, c.cmd, sizeof(cmd));
	cmd[2] = INFINITY;
	assert_int_equal(vis_adjust_rig(poses, cmd, NLOOP, c.edges, c.nedges, NULL, NULL, NULL, NULL), -EINVAL);
	/* refused: the poses untouched */
	assert_memory_equal(poses, c.start, sizeof(poses));
}

/* The prior's covariance: with a calibration, a pair is one angle (the
 * turn, moving the translation with it) plus small motion; without one,
 * the rotation across y and the translation grow with the step. */
static void cross3(const double a[3], const double b[3], double out[3])
{
	out[0] = a[1] * b[2] - a[2] * b[1];
	out[1] = a[2] * b[0] - a[0] * b[2];
	out[2] = a[0] * b[1] - a[1] * b[0];
}

static void test_prior_covariance(void **state)
{
	(void)state;
	double cov[36];
	vis_turntable_prior_cov(NULL, 0, 10, cov);
	double th = TM_DEG2RAD(10);
	/* across y: tilt times the step */
	assert_true(sqrt(cov[0]) > 0.8 * th * TM_DEG2RAD(VIS_RIG_TILT_DEG));
	assert_true(sqrt(cov[21]) > 0.8 * th * VIS_RIG_LEVER_M);
	/* about y: the angle's noise, not the tilt */
	assert_true(sqrt(cov[7]) < 2 * TM_DEG2RAD(VIS_RIG_ANGLE_DEG));
	struct vis_turntable t;
	memset(&t, 0, sizeof(t));
	t.valid = true;
	sim_axis(t.axis);
	lever_point(t.axis, 0.05, t.point);
	t.angle_scale = 1;
	t.sd_axis_deg = 0.05;
	t.sd_point_m = 0.001;
	t.sd_angle_deg = 0.15;
	t.sd_wobble_deg = 0.01;
	t.sd_wobble_m = 0.0002;
	vis_turntable_prior_cov(&t, 0, 10, cov);
	/* the largest direction is the turn (a, p x a) */
	double J[6] = { t.axis[0], t.axis[1], t.axis[2] }, pxa[3];
	cross3(t.point, t.axis, pxa);
	for (int k = 0; k < 3; k++)
		J[3 + k] = pxa[k];
	double jcj = 0, jj = 0;
	for (int i = 0; i < 6; i++) {
		jj += J[i] * J[i];
		for (int j = 0; j < 6; j++)
			jcj += J[i] * cov[6 * i + j] * J[j];
	}
	double sd_turn = sqrt(jcj / (jj * jj));
	assert_near(sd_turn, sqrt(2.0) * TM_DEG2RAD(0.15), 0.1 * TM_DEG2RAD(0.15));
	/* across the axis, a few hundredths of a degree: the axis known to
	 * 0.05 deg over a 10 deg turn, and any table's wobble */
	double c[3];
	const double ex[3] = { 1, 0, 0 };
	cross3(t.axis, ex, c);
	normalize(c);
	double ccc = 0;
	for (int i = 0; i < 3; i++)
		for (int j = 0; j < 3; j++)
			ccc += c[i] * cov[6 * i + j] * c[j];
	assert_true(sqrt(ccc) < sqrt(2.0) * TM_DEG2RAD(VIS_RIG_WOBBLE_DEG) + TM_DEG2RAD(0.01));
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_loop_closure_spreads_drift),
		cmocka_unit_test(test_consistent_graph_left_alone),
		cmocka_unit_test(test_first_pose_fixed),
		cmocka_unit_test(test_graph_refusals),
		cmocka_unit_test(test_fit_exact),
		cmocka_unit_test(test_fit_noisy),
		cmocka_unit_test(test_prior_round_trip),
		cmocka_unit_test(test_prior_uncalibrated),
		cmocka_unit_test(test_fit_refusals),
		cmocka_unit_test(test_rig_exact),
		cmocka_unit_test(test_rig_outlier),
		cmocka_unit_test(test_rig_refusals),
		cmocka_unit_test(test_prior_covariance),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

/* test_mosaic.c - the depth mosaic: every projection's pixel -> ray ->
 * point -> pixel round trip; a simulated plane gives a plane; overlap lowers
 * the noise; holes stay holes; depth edges are not bridged; a full turn
 * wraps without a duplicated or missing column; the axis from the poses;
 * exposure gains; frames without poses, a single frame and bad input; the
 * files written and read back. Scans come from the simulated SR4000
 * (helpers/sim_scan.c) or are made here by hand. */
#include <jansson.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <cmocka.h>

#include "tm_test.h"

#include "helpers/sim_scan.h"
#include "sim/lens.h"
#include "tofmosaic/common/geom.h"
#include "tofmosaic/vision/mosaic.h"
#include "tofmosaic/store/mosaic_io.h"
#include "tofmosaic/store/store.h"

#define D2R 0.017453292519943295

static struct mosaic *build(const struct sim_scan *s, const struct mosaic_params *p)
{
	char err[256] = "";
	struct mosaic *m = NULL;
	int rc = mosaic_build(&s->intr, s->in, s->n, p, &m, err, sizeof(err));
	if (rc < 0)
		fail_msg("mosaic_build: %d %s", rc, err);
	return m;
}

/* The point of a mosaic pixel in the simulator's world. */
static void world_point(const struct sim_scan *s, const struct mosaic *m, int u, int v, double out[3])
{
	double p[3];
	size_t i = (size_t)v * (size_t)m->g.width + (size_t)u;
	assert_int_equal(mosaic_pixel_point(&m->g, u, v, m->range[i], p), 0);
	geom_pose_apply(&s->world[0], p, out);
}

/* --- geometry ------------------------------------------------------------- */

static void check_round_trip(const struct mosaic_geom *g)
{
	for (double v = 0; v < g->height; v += 7.3)
		for (double u = 0; u < g->width; u += 11.7) {
			double d[3], p[3], u2, v2, r2;
			assert_int_equal(mosaic_pixel_ray(g, u, v, d), 0);
			assert_near(d[0] * d[0] + d[1] * d[1] + d[2] * d[2], 1.0, 1e-12);
			double range = 0.5 + 0.01 * u + 0.02 * v;
			assert_int_equal(mosaic_pixel_point(g, u, v, range, p), 0);
			assert_int_equal(mosaic_point_pixel(g, p, &u2, &v2, &r2), 0);
			assert_near(u2, u, 1e-7);
			assert_near(v2, v, 1e-7);
			assert_near(r2, range, 1e-9);
		}
}

static void test_round_trip_every_projection(void **state)
{
	/* an axis tilted 4 deg, a centre off the origin, as a real set-up has */
	double a[3] = { 0.02, 0.997, 0.07 }, n = sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
	for (int k = 0; k < 3; k++)
		a[k] /= n;
	double f[3] = { 0, 0, 1 }, dot = a[2];
	for (int k = 0; k < 3; k++)
		f[k] -= dot * a[k];
	n = sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
	for (int k = 0; k < 3; k++)
		f[k] /= n;
	struct mosaic_geom g = { .projection = MOSAIC_CYLINDRICAL, .width = 500, .height = 150,
				 .centre = { -0.02, 0.003, -0.05 }, .u0 = -0.4, .du = 0.004, .v0 = -0.3, .dv = 0.004 };
	memcpy(g.axis, a, sizeof(a));
	memcpy(g.forward, f, sizeof(f));
	check_round_trip(&g);
	g.projection = MOSAIC_SPHERICAL;
	g.v0 = -1.2;
	g.dv = 0.016;
	check_round_trip(&g);
	g.projection = MOSAIC_PLANAR;
	g.u0 = 250;
	g.v0 = 75;
	g.du = g.dv = 250;
	check_round_trip(&g);
	/* a full turn: column W is column 0, and the inverse answers the column near 0 */
	g.projection = MOSAIC_CYLINDRICAL;
	g.full_turn = true;
	g.width = 1571;
	g.du = 2 * M_PI / g.width;
	g.u0 = 2.9;
	g.v0 = -0.3;
	g.dv = 0.004;
	check_round_trip(&g);
	double d0[3], dW[3], p[3], u, v, r;
	mosaic_pixel_ray(&g, 0, 10, d0);
	mosaic_pixel_ray(&g, g.width, 10, dW);
	for (int k = 0; k < 3; k++)
		assert_near(d0[k], dW[k], 1e-12);
	mosaic_pixel_point(&g, g.width - 0.2, 10, 2.0, p);
	assert_int_equal(mosaic_point_pixel(&g, p, &u, &v, &r), 0);
	assert_near(u, -0.2, 1e-7);
	/* what a projection cannot show */
	g.projection = MOSAIC_PLANAR;
	double behind[3] = { g.centre[0], g.centre[1], g.centre[2] - 1 };
	assert_int_equal(mosaic_point_pixel(&g, behind, &u, &v, &r), -EDOM);
	g.forward[0] = 0.5;   /* no longer a unit vector: refused */
	g.projection = MOSAIC_CYLINDRICAL;
	assert_int_equal(mosaic_pixel_ray(&g, 0, 0, d0), -EINVAL);
}

/* --- a plane gives a plane ---------------------------------------------------- */

/* The last frames of 8 x 10 deg see the wall's far end beyond the 5 m
 * non-ambiguity range; the sensor's wrapped ranges there are its own lie, not
 * the mosaic's: turned off where a test compares with the true plane. */
static void no_noise(struct tm_config *c)
{
	c->sim.noise = false;
	c->sim.wrap = false;
}

static void no_wrap(struct tm_config *c)
{
	c->sim.wrap = false;
}

/* Least squares z = a x + b y + c over the mosaic's points in the world;
 * returns the RMS residual. */
static double fit_plane(const struct sim_scan *s, const struct mosaic *m, double *a, double *b, double *c)
{
	double S[3][3] = { { 0 } }, r[3] = { 0 };
	long n = 0;
	for (int v = 0; v < m->g.height; v++)
		for (int u = 0; u < m->g.width; u++) {
			if (!(m->range[(size_t)v * (size_t)m->g.width + (size_t)u] > 0))
				continue;
			double w[3];
			world_point(s, m, u, v, w);
			double x[3] = { w[0], w[1], 1 };
			for (int i = 0; i < 3; i++) {
				for (int j = 0; j < 3; j++)
					S[i][j] += x[i] * x[j];
				r[i] += x[i] * w[2];
			}
			n++;
		}
	assert_true(n > 1000);
	/* Cramer's rule */
	double det = S[0][0] * (S[1][1] * S[2][2] - S[1][2] * S[2][1]) - S[0][1] * (S[1][0] * S[2][2] - S[1][2] * S[2][0]) +
		     S[0][2] * (S[1][0] * S[2][1] - S[1][1] * S[2][0]);
	double sol[3];
	for (int k = 0; k < 3; k++) {
		double M[3][3];
		memcpy(M, S, sizeof(M));
		for (int i = 0; i < 3; i++)
			M[i][k] = r[i];
		sol[k] = (M[0][0] * (M[1][1] * M[2][2] - M[1][2] * M[2][1]) - M[0][1] * (M[1][0] * M[2][2] - M[1][2] * M[2][0]) +
			  M[0][2] * (M[1][0] * M[2][1] - M[1][1] * M[2][0])) / det;
	}
	*a = sol[0];
	*b = sol[1];
	*c = sol[2];
	double ss = 0;
	for (int v = 0; v < m->g.height; v++)
		for (int u = 0; u < m->g.width; u++) {
			if (!(m->range[(size_t)v * (size_t)m->g.width + (size_t)u] > 0))
				continue;
			double w[3];
			world_point(s, m, u, v, w);
			double e = w[2] - (sol[0] * w[0] + sol[1] * w[1] + sol[2]);
			ss += e * e;
		}
	return sqrt(ss / (double)n);
}

static void test_plane_gives_plane(void **state)
{
	/* without noise: exact up to the sensor's own area average; with: near the noise */
	struct sim_scan *s = sim_scan_make("wall", 8, 10, no_noise);
	assert_non_null(s);
	struct mosaic_params p;
	mosaic_params_default(&p);
	for (int proj = MOSAIC_CYLINDRICAL; proj <= MOSAIC_PLANAR; proj++) {
		p.projection = (enum mosaic_projection)proj;
		struct mosaic *m = build(s, &p);
		double a, b, c;
		double rms = fit_plane(s, m, &a, &b, &c);
		print_message("%s %dx%d: z = %.5f x + %.5f y + %.4f, rms %.3f mm\n", mosaic_projection_name(m->g.projection),
			      m->g.width, m->g.height, a, b, c, rms * 1e3);
		assert_near(a, 0, 2e-4);
		assert_near(b, 0, 2e-4);
		assert_near(c, 2.0, 5e-4);
		assert_true(rms < 1e-3);
		/* planar: rotated frames on one plane make a bow tie */
		assert_true(m->valid > (proj == MOSAIC_PLANAR ? 0.5 : 0.85) * m->g.width * m->g.height);
		mosaic_free(m);
	}
	sim_scan_free(s);

	s = sim_scan_make("wall", 8, 10, no_wrap);
	assert_non_null(s);
	p.projection = MOSAIC_CYLINDRICAL;
	struct mosaic *m = build(s, &p);
	double a, b, c;
	double rms = fit_plane(s, m, &a, &b, &c);
	print_message("noisy wall: z = %.5f x + %.5f y + %.4f, rms %.2f mm\n", a, b, c, rms * 1e3);
	assert_near(a, 0, 1e-3);
	assert_near(b, 0, 1e-3);
	assert_near(c, 2.0, 2e-3);
	assert_true(rms < 0.02);
	mosaic_free(m);
	sim_scan_free(s);
}

/* --- overlap lowers the noise -------------------------------------------------- */

/* Range along the ray from o (world) in direction d to the plane z = 2. */
static double wall_range(const double o[3], const double d[3])
{
	return (2.0 - o[2]) / d[2];
}

static void test_overlap_lowers_noise(void **state)
{
	struct sim_scan *s = sim_scan_make("wall", 8, 10, no_wrap);
	assert_non_null(s);
	struct mosaic_params p;
	mosaic_params_default(&p);
	struct mosaic *m = build(s, &p);
	/* frame 0 alone against the truth, over the right half of its image
	 * (what frames 1 and 2 see too) */
	const int x0 = s->intr.width / 2 + 8, x1 = s->intr.width - 12, y0 = 20, y1 = s->intr.height - 20;
	double R[9], ss1 = 0;
	long n1 = 0;
	geom_quat_to_mat(s->world[0].q, R);
	for (int y = y0; y < y1; y++)
		for (int x = x0; x < x1; x++) {
			uint16_t d = s->f[0]->depth[(size_t)y * (size_t)s->intr.width + (size_t)x];
			double ray[3], dw[3];
			if (!d || lens_unproject(&s->intr, x, y, ray) < 0)
				continue;
			geom_mat_vec(R, ray, dw);
			double e = d * 1e-3 / ray[2] - wall_range(s->world[0].t, dw);
			ss1 += e * e;
			n1++;
		}
	/* the mosaic over the same part of the wall */
	double c0[3], ssm = 0, sc = 0;
	long nm = 0;
	geom_pose_apply(&s->world[0], m->g.centre, c0);
	struct tm_pose inv0;
	geom_pose_inverse(&s->world[0], &inv0);
	for (int v = 0; v < m->g.height; v++)
		for (int u = 0; u < m->g.width; u++) {
			size_t i = (size_t)v * (size_t)m->g.width + (size_t)u;
			if (!(m->range[i] > 0))
				continue;
			double d[3], dw[3], pw[3], pc[3], uv[2];
			mosaic_pixel_ray(&m->g, u, v, d);
			geom_mat_vec(R, d, dw);
			double t = wall_range(c0, dw);
			for (int k = 0; k < 3; k++)
				pw[k] = c0[k] + t * dw[k];
			geom_pose_apply(&inv0, pw, pc);
			lens_project(&s->intr, pc, uv);
			if (uv[0] < x0 || uv[0] > x1 - 1 || uv[1] < y0 || uv[1] > y1 - 1)
				continue;
			double e = m->range[i] - t;
			ssm += e * e;
			sc += m->count[i];
			nm++;
		}
	double r1 = sqrt(ss1 / n1), rm = sqrt(ssm / nm);
	print_message("frame 0 %.2f mm (%ld px), the mosaic there %.2f mm (%ld px, %.1f frames each)\n", r1 * 1e3,
		      n1, rm * 1e3, nm, sc / nm);
	assert_true(nm > 0.8 * n1);
	assert_true(sc / nm > 2.5);
	assert_true(rm < 0.75 * r1);
	mosaic_free(m);
	sim_scan_free(s);
}

/* --- holes and edges, on frames made by hand ---------------------------------------- */

/* A pinhole SR4000-sized camera and one frame whose depth is z(x, y). */
static struct tm_frame *hand_frame(const struct tm_intrinsics *in, double (*z)(int x, int y))
{
	struct tm_frame *f = tm_frame_new(in->width, in->height, true);
	assert_non_null(f);
	for (int y = 0; y < in->height; y++)
		for (int x = 0; x < in->width; x++) {
			size_t i = (size_t)y * (size_t)in->width + (size_t)x;
			double d = z(x, y);
			f->depth[i] = d > 0 ? (uint16_t)lround(d * 1000) : 0;
			f->amplitude[i] = 1000;
			f->confidence[i] = 0xffff;
		}
	return f;
}

static double z_flat(int x, int y)
{
	return 2.0;
}

static double z_step(int x, int y)
{
	return x < 88 ? 1.0 : 3.0;
}

static void pinhole(struct tm_intrinsics *in)
{
	tm_intrinsics_sr4000(in);
	memset(in->dist, 0, sizeof(in->dist));
}

static void test_holes_stay_holes(void **state)
{
	struct tm_intrinsics in;
	pinhole(&in);
	struct tm_frame *f = hand_frame(&in, z_flat);
	/* a 20 x 20 hole */
	for (int y = 60; y < 80; y++)
		for (int x = 80; x < 100; x++)
			f->depth[(size_t)y * (size_t)in.width + (size_t)x] = 0;
	struct mosaic_input mi = { .frame = f, .pose = { .q = { 0, 0, 0, 1 } } };
	struct mosaic_params p;
	mosaic_params_default(&p);
	for (int proj = MOSAIC_CYLINDRICAL; proj <= MOSAIC_PLANAR; proj++) {
		p.projection = (enum mosaic_projection)proj;
		char err[256];
		struct mosaic *m = NULL;
		assert_int_equal(mosaic_build(&in, &mi, 1, &p, &m, err, sizeof(err)), 0);
		assert_int_equal(m->axis_source, MOSAIC_AXIS_CAMERA_Y);
		long inside = 0, filled = 0;
		for (int v = 0; v < m->g.height; v++)
			for (int u = 0; u < m->g.width; u++) {
				/* where this pixel's ray meets z = 2 in the camera */
				double d[3], q[3], uv[2];
				mosaic_pixel_ray(&m->g, u, v, d);
				double t = (2.0 - m->g.centre[2]) / d[2];
				for (int k = 0; k < 3; k++)
					q[k] = m->g.centre[k] + t * d[k];
				lens_project(&in, q, uv);
				/* between the hole's own pixel centres: no triangle of valid
				 * pixels reaches there (the squares around it may be half
				 * covered by a triangle of three valid corners) */
				if (uv[0] > 80.02 && uv[0] < 98.98 && uv[1] > 60.02 && uv[1] < 78.98) {
					inside++;
					bool f_ = m->range[(size_t)v * (size_t)m->g.width + (size_t)u] > 0;
					filled += f_;
					if (f_)
						print_message("filled: (%d, %d) at (%.3f, %.3f)\n", u, v, uv[0], uv[1]);
				}
			}
		print_message("%s: %ld pixels inside the hole, %ld filled\n", mosaic_projection_name(m->g.projection),
			      inside, filled);
		assert_true(inside > 250);
		assert_int_equal(filled, 0);
		mosaic_free(m);
	}
	tm_frame_free(f);
}

static void test_depth_edges_not_bridged(void **state)
{
	struct tm_intrinsics in;
	pinhole(&in);
	struct tm_frame *f = hand_frame(&in, z_step);
	struct mosaic_input mi = { .frame = f, .pose = { .q = { 0, 0, 0, 1 } } };
	struct mosaic_params p;
	mosaic_params_default(&p);
	for (int proj = MOSAIC_CYLINDRICAL; proj <= MOSAIC_PLANAR; proj++) {
		p.projection = (enum mosaic_projection)proj;
		char err[256];
		struct mosaic *m = NULL;
		assert_int_equal(mosaic_build(&in, &mi, 1, &p, &m, err, sizeof(err)), 0);
		long near = 0, far = 0, between = 0;
		for (int v = 0; v < m->g.height; v++)
			for (int u = 0; u < m->g.width; u++) {
				size_t i = (size_t)v * (size_t)m->g.width + (size_t)u;
				if (!(m->range[i] > 0))
					continue;
				double q[3];
				mosaic_pixel_point(&m->g, u, v, m->range[i], q);   /* reference = the camera */
				if (fabs(q[2] - 1.0) < 0.002)
					near++;
				else if (fabs(q[2] - 3.0) < 0.002)
					far++;
				else
					between++;
			}
		print_message("%s: near %ld far %ld between %ld\n", mosaic_projection_name(m->g.projection), near, far,
			      between);
		assert_true(near > 5000 && far > 5000);
		assert_int_equal(between, 0);
		mosaic_free(m);
	}
	tm_frame_free(f);
}

/* --- a full turn ---------------------------------------------------------------------- */

static void test_full_turn_wraps(void **state)
{
	struct sim_scan *s = sim_scan_make("room", 24, 15, no_noise);
	assert_non_null(s);
	struct mosaic_params p;
	mosaic_params_default(&p);
	struct mosaic *m = build(s, &p);
	const struct mosaic_geom *g = &m->g;
	assert_true(g->full_turn);
	assert_int_equal(g->width, (int)lround(2 * M_PI / atan(1.0 / s->intr.fx)));
	assert_near(g->du * g->width, 2 * M_PI, 1e-12);
	/* the step from the last column to the first is like any step between
	 * neighbours: no column is missing or there twice */
	double seam = 0, inner = 0;
	long ns = 0, ni = 0;
	for (int v = 0; v < g->height; v++)
		for (int u = 0; u < g->width; u++) {
			int u2 = (u + 1) % g->width;
			float a = m->range[(size_t)v * (size_t)g->width + (size_t)u];
			float b = m->range[(size_t)v * (size_t)g->width + (size_t)u2];
			if (!(a > 0) || !(b > 0) || fabs(a - b) > 0.1)
				continue;
			/* the world points of neighbours are one pixel apart, never 0 or 2 */
			double pa[3], pb[3];
			mosaic_pixel_point(g, u, v, a, pa);
			mosaic_pixel_point(g, u2, v, b, pb);
			double dx = pa[0] - pb[0], dy = pa[1] - pb[1], dz = pa[2] - pb[2];
			double step = sqrt(dx * dx + dy * dy + dz * dz) / ((a + b) / 2 * g->du);
			/* across the wrap, and the steps just beside it (the same walls) */
			if (u == g->width - 1) {
				seam += step;
				ns++;
			} else if (u >= g->width - 4 || u < 3) {
				inner += step;
				ni++;
			}
		}
	print_message("%dx%d: lateral step across the wrap %.3f px (%ld rows), elsewhere %.3f px\n", g->width,
		      g->height, seam / ns, ns, inner / ni);
	assert_true(ns > g->height / 2);
	assert_near(seam / ns, inner / ni, 0.15);
	assert_near(seam / ns, 1.0, 0.25);   /* a duplicated column would be 0, a missing one 2 */
	/* a point seen in column 0 maps back to column 0, not to width */
	int u0 = -1;
	for (int v = 0; v < g->height && u0 < 0; v++)
		if (m->range[(size_t)v * (size_t)g->width] > 0) {
			double q[3], u, vv, r;
			mosaic_pixel_point(g, 0, v, m->range[(size_t)v * (size_t)g->width], q);
			assert_int_equal(mosaic_point_pixel(g, q, &u, &vv, &r), 0);
			assert_near(u, 0, 1e-6);
			u0 = 0;
		}
	assert_int_equal(u0, 0);
	/* the first frame begins at column 0 */
	assert_true(m->frame_lo[(size_t)(g->height / 2) * (size_t)g->width] <= 1 ||
		    m->frame_hi[(size_t)(g->height / 2) * (size_t)g->width] >= 22);
	/* never a full turn when told so */
	p.full_turn = 0;
	struct mosaic *m2 = build(s, &p);
	assert_false(m2->g.full_turn);
	mosaic_free(m2);
	mosaic_free(m);
	sim_scan_free(s);
}

/* --- the axis -------------------------------------------------------------------------------- */

static void test_axis_from_poses_and_calibration(void **state)
{
	struct sim_scan *s = sim_scan_make("room", 8, 10, no_noise);
	assert_non_null(s);
	struct mosaic_params p;
	mosaic_params_default(&p);
	struct mosaic *m = build(s, &p);
	assert_int_equal(m->axis_source, MOSAIC_AXIS_POSES);
	/* the simulator's axis (sim.c) in frame 0's camera */
	double t = s->cfg.sim.axis_tilt_deg * D2R, z = s->cfg.sim.axis_tilt_azimuth_deg * D2R;
	double aw[3] = { -sin(t) * sin(z), cos(t), -sin(t) * cos(z) }, R[9], Rt[9], ac[3];
	geom_quat_to_mat(s->world[0].q, R);
	geom_mat_transpose(R, Rt);
	geom_mat_vec(Rt, aw, ac);
	double dot = ac[0] * m->g.axis[0] + ac[1] * m->g.axis[1] + ac[2] * m->g.axis[2];
	assert_true(acos(fmin(1, dot)) < 0.05 * D2R);
	/* the centre lies on the true axis, which passes the world origin */
	double cw[3];
	geom_pose_apply(&s->world[0], m->g.centre, cw);
	double along = cw[0] * aw[0] + cw[1] * aw[1] + cw[2] * aw[2], off = 0;
	for (int k = 0; k < 3; k++)
		off += (cw[k] - along * aw[k]) * (cw[k] - along * aw[k]);
	assert_true(sqrt(off) < 1e-3);
	mosaic_free(m);
	/* a calibration wins */
	p.turntable.valid = true;
	p.turntable.axis[1] = 1;
	p.turntable.point[2] = -0.05;
	m = build(s, &p);
	assert_int_equal(m->axis_source, MOSAIC_AXIS_CALIBRATION);
	assert_near(m->g.axis[1], 1, 1e-12);
	assert_near(m->g.centre[2], -0.05, 1e-12);
	mosaic_free(m);
	/* the same axis, fitted to this scan by its registration, says so */
	p.turntable_from_scan = true;
	m = build(s, &p);
	assert_int_equal(m->axis_source, MOSAIC_AXIS_SCAN_RIG);
	assert_string_equal(mosaic_axis_source_name(m->axis_source), "scan_rig");
	assert_near(m->g.axis[1], 1, 1e-12);
	mosaic_free(m);
	sim_scan_free(s);
}

/* --- exposure ------------------------------------------------------------------------------- */

static void test_exposure_gain(void **state)
{
	struct sim_scan *s = sim_scan_make("wall", 8, 10, NULL);
	assert_non_null(s);
	struct mosaic_params p;
	mosaic_params_default(&p);
	struct mosaic *ref = build(s, &p);
	/* frame 3 exposed 1.5 times longer */
	size_t npx = (size_t)s->intr.width * (size_t)s->intr.height;
	for (size_t i = 0; i < npx; i++)
		s->f[3]->amplitude[i] = (uint16_t)fmin(32767, s->f[3]->amplitude[i] * 1.5);
	struct mosaic *m = build(s, &p);
	print_message("gain of frame 3: %.4f (frame 2 %.4f, frame 4 %.4f)\n", m->frames[3].gain, m->frames[2].gain,
		      m->frames[4].gain);
	assert_near(m->frames[3].gain / ref->frames[3].gain, 1.5, 0.03);
	assert_near(m->frames[4].gain / ref->frames[4].gain, 1.0, 0.02);
	/* and the amplitude mosaic is as if nothing had happened */
	double sd = 0, sa = 0;
	for (size_t i = 0; i < (size_t)m->g.width * (size_t)m->g.height; i++) {
		if (!(m->range[i] > 0) || !(ref->range[i] > 0))
			continue;
		sd += fabs(m->amplitude[i] - ref->amplitude[i]);
		sa += ref->amplitude[i];
	}
	assert_true(sd / sa < 0.01);
	/* without compensation it is not */
	p.exposure = false;
	struct mosaic *raw = build(s, &p);
	double sdr = 0;
	for (size_t i = 0; i < (size_t)m->g.width * (size_t)m->g.height; i++)
		if (raw->range[i] > 0 && ref->range[i] > 0)
			sdr += fabs(raw->amplitude[i] - ref->amplitude[i]);
	assert_true(sdr / sa > 0.03);
	mosaic_free(raw);
	mosaic_free(m);
	mosaic_free(ref);
	sim_scan_free(s);
}

/* --- bad input ------------------------------------------------------------------------------- */

static void test_missing_poses_and_single_frame(void **state)
{
	struct sim_scan *s = sim_scan_make("room", 8, 10, NULL);
	assert_non_null(s);
	struct mosaic_params p;
	mosaic_params_default(&p);
	s->in[2].missing = true;
	s->in[5].missing = true;
	s->in[6].pose.q[3] = NAN;
	struct mosaic *m = build(s, &p);
	assert_int_equal(m->frames_used, 5);
	assert_int_equal(m->frames[2].status, MOSAIC_FRAME_NO_POSE);
	assert_int_equal(m->frames[5].status, MOSAIC_FRAME_NO_POSE);
	assert_int_equal(m->frames[6].status, MOSAIC_FRAME_BAD_POSE);
	assert_int_equal(m->frames[7].status, MOSAIC_FRAME_USED);
	assert_int_equal(m->frames[7].index, 7);
	assert_true(m->frames[7].pixels > 1000);

	/* mosaic.json says which and why */
	char dir[] = "/tmp/test_mosaic.XXXXXX", err[512];
	assert_non_null(mkdtemp(dir));
	struct mosaic_save_info info = { .scan_id = "t", .poses = "poses.txt", .do_fsync = false };
	assert_int_equal(mosaic_save(dir, m, &info, err, sizeof(err)), 0);
	char path[600];
	snprintf(path, sizeof(path), "%s/mosaic.json", dir);
	json_error_t je;
	json_t *root = json_load_file(path, 0, &je);
	assert_non_null(root);
	json_t *out = json_object_get(root, "frames_left_out");
	assert_int_equal(json_array_size(out), 3);
	assert_int_equal(json_integer_value(json_object_get(json_array_get(out, 0), "index")), 2);
	assert_string_equal(json_string_value(json_object_get(json_array_get(out, 0), "reason")), "no pose");
	assert_string_equal(json_string_value(json_object_get(json_array_get(out, 2), "reason")), "bad pose");
	assert_int_equal(json_array_size(json_object_get(root, "frames_used")), 5);
	json_decref(root);
	mosaic_free(m);

	/* a single frame: that frame's mosaic, about its own size */
	m = NULL;
	assert_int_equal(mosaic_build(&s->intr, &s->in[0], 1, &p, &m, err, sizeof(err)), 0);
	assert_int_equal(m->frames_used, 1);
	assert_int_equal(m->axis_source, MOSAIC_AXIS_CAMERA_Y);
	assert_true(m->g.width > 150 && m->g.width < 220);
	assert_false(m->g.full_turn);
	assert_int_equal(mosaic_save(dir, m, &info, err, sizeof(err)), 0);
	mosaic_free(m);
	char cmd[700];
	snprintf(cmd, sizeof(cmd), "rm -rf '%s'", dir);
	assert_int_equal(system(cmd), 0);
	sim_scan_free(s);
}

static void test_bad_input(void **state)
{
	struct tm_intrinsics in;
	pinhole(&in);
	struct tm_frame *f = hand_frame(&in, z_flat);
	struct mosaic_input mi = { .frame = f, .pose = { .q = { 0, 0, 0, 1 } } };
	struct mosaic_params p;
	mosaic_params_default(&p);
	struct mosaic *m = (struct mosaic *)0x1;
	char err[256];
	/* nothing */
	assert_int_equal(mosaic_build(&in, NULL, 0, &p, &m, err, sizeof(err)), -EINVAL);
	assert_null(m);
	assert_non_null(strstr(err, "none of the 0 frames"));
	/* every pose missing */
	mi.missing = true;
	assert_int_equal(mosaic_build(&in, &mi, 1, &p, &m, err, sizeof(err)), -EINVAL);
	mi.missing = false;
	/* a frame of the wrong size */
	struct tm_intrinsics big = in;
	big.width = 200;
	assert_int_equal(mosaic_build(&big, &mi, 1, &p, &m, err, sizeof(err)), -EINVAL);
	/* no valid pixel */
	struct tm_frame *empty = tm_frame_new(in.width, in.height, true);
	struct mosaic_input me = { .frame = empty, .pose = { .q = { 0, 0, 0, 1 } } };
	assert_int_equal(mosaic_build(&in, &me, 1, &p, &m, err, sizeof(err)), -EINVAL);
	assert_non_null(strstr(err, "surface"));
	/* a pixel too small for the limits */
	p.pixel_deg = 0.002;
	assert_int_equal(mosaic_build(&in, &mi, 1, &p, &m, err, sizeof(err)), -E2BIG);
	assert_non_null(strstr(err, "over the limit"));
	/* parameters out of range */
	mosaic_params_default(&p);
	p.extent_set = true;
	p.az_min_deg = 10;
	p.az_max_deg = -10;
	assert_int_equal(mosaic_build(&in, &mi, 1, &p, &m, err, sizeof(err)), -EINVAL);
	p.az_min_deg = -5;
	p.az_max_deg = 5;
	p.el_min_deg = -3;
	p.el_max_deg = 3;
	/* a fixed extent: exactly that size, frames clipped to it */
	assert_int_equal(mosaic_build(&in, &mi, 1, &p, &m, err, sizeof(err)), 0);
	assert_int_equal(m->g.width, (int)ceil(10 * D2R / atan(1 / in.fx) - 1e-9));
	assert_true(m->valid == m->g.width * m->g.height);
	mosaic_free(m);
	/* an extent outside the frame: nothing to show, said so */
	p.az_min_deg = 100;
	p.az_max_deg = 110;
	assert_int_equal(mosaic_build(&in, &mi, 1, &p, &m, err, sizeof(err)), -EINVAL);
	/* planar on a wide scan: clipped at 75 deg, no crash */
	mosaic_params_default(&p);
	p.projection = MOSAIC_PLANAR;
	struct mosaic_input two[2] = { mi, mi };
	double r[9], ax[3] = { 0, 1, 0 };
	geom_axis_angle(ax, 70 * D2R, r);
	geom_mat_to_quat(r, two[1].pose.q);
	assert_int_equal(mosaic_build(&in, two, 2, &p, &m, err, sizeof(err)), 0);
	assert_true(m->g.width <= 2 * tan(75 * D2R) * in.fx + 2);
	mosaic_free(m);
	tm_frame_free(empty);
	tm_frame_free(f);
}

/* --- files ------------------------------------------------------------------------------------ */

static void test_files_read_back(void **state)
{
	struct sim_scan *s = sim_scan_make("room", 3, 10, NULL);
	assert_non_null(s);
	struct mosaic_params p;
	mosaic_params_default(&p);
	p.projection = MOSAIC_SPHERICAL;
	struct mosaic *m = build(s, &p);
	char dir[] = "/tmp/test_mosaic.XXXXXX", err[512];
	assert_non_null(mkdtemp(dir));
	struct mosaic_save_info info = { .scan_id = "20261213-000000", .poses = "poses.txt", .do_fsync = false };
	assert_int_equal(mosaic_save(dir, m, &info, err, sizeof(err)), 0);
	struct mosaic_geom g;
	assert_int_equal(mosaic_load_geom(dir, &g, err, sizeof(err)), 0);
	assert_int_equal(g.projection, MOSAIC_SPHERICAL);
	assert_int_equal(g.width, m->g.width);
	assert_int_equal(g.height, m->g.height);
	assert_near(g.u0, m->g.u0, 0);
	assert_near(g.dv, m->g.dv, 0);
	assert_near(g.forward[2], m->g.forward[2], 0);
	uint16_t *mm = malloc((size_t)g.width * (size_t)g.height * 2);
	assert_int_equal(mosaic_load_range(dir, &g, mm, err, sizeof(err)), 0);
	long valid = 0;
	for (size_t i = 0; i < (size_t)g.width * (size_t)g.height; i++) {
		assert_true((mm[i] != 0) == (m->range[i] > 0));
		if (mm[i])
			assert_near(mm[i], m->range[i] * 1000, 0.5);
		valid += mm[i] != 0;
	}
	assert_int_equal(valid, m->valid);
	/* the PLY: its header and size */
	char path[600], *text = NULL;
	size_t len = 0;
	snprintf(path, sizeof(path), "%s/mosaic/cloud.ply", dir);
	assert_int_equal(store_read_file(path, 64u << 20, &text, &len), 0);
	char want[64];
	snprintf(want, sizeof(want), "element vertex %ld\n", valid);
	assert_non_null(strstr(text, "format binary_little_endian 1.0\n"));
	assert_non_null(strstr(text, want));
	const char *end = strstr(text, "end_header\n");
	assert_non_null(end);
	assert_int_equal(len - (size_t)(end + 11 - text), (size_t)valid * 20);
	free(text);
	snprintf(path, sizeof(path), "%s/mosaic/preview.png", dir);
	assert_int_equal(access(path, R_OK), 0);
	/* a damaged mosaic.json is refused with a reason */
	snprintf(path, sizeof(path), "%s/mosaic.json", dir);
	assert_int_equal(store_write_atomic(path, "{\"format\": \"tofmosaic-mosaic\", \"version\": 1}", 44, false), 0);
	assert_int_equal(mosaic_load_geom(dir, &g, err, sizeof(err)), -EINVAL);
	assert_non_null(strstr(err, "projection"));
	free(mm);
	mosaic_free(m);
	char cmd[700];
	snprintf(cmd, sizeof(cmd), "rm -rf '%s'", dir);
	assert_int_equal(system(cmd), 0);
	sim_scan_free(s);
}

/* The four files are written on two threads; whichever fails, the error
 * names it, mosaic.json (which names all four) is not written, and what
 * was written is whole. A directory in a file's place makes its rename
 * fail. */
static void test_a_file_that_cannot_be_written(void **state)
{
	struct sim_scan *s = sim_scan_make("room", 3, 10, NULL);
	assert_non_null(s);
	struct mosaic_params p;
	mosaic_params_default(&p);
	struct mosaic *m = build(s, &p);
	const char *names[] = { "depth.png", "amplitude.png", "preview.png", "cloud.ply" };
	for (int k = 0; k < 4; k++) {
		char dir[] = "/tmp/test_mosaic.XXXXXX", err[512] = "", path[600];
		assert_non_null(mkdtemp(dir));
		snprintf(path, sizeof(path), "%s/mosaic", dir);
		assert_int_equal(mkdir(path, 0755), 0);
		snprintf(path, sizeof(path), "%s/mosaic/%s", dir, names[k]);
		assert_int_equal(mkdir(path, 0755), 0);
		struct mosaic_save_info info = { .scan_id = "t", .poses = "poses.txt", .do_fsync = true };
		assert_true(mosaic_save(dir, m, &info, err, sizeof(err)) < 0);
		if (!strstr(err, names[k]))
			fail_msg("%s in the way: the error does not name it: %s", names[k], err);
		snprintf(path, sizeof(path), "%s/mosaic.json", dir);
		assert_int_equal(access(path, F_OK), -1);
		/* the depth image, when it was written, reads back whole */
		struct mosaic_geom g = m->g;
		uint16_t *mm = malloc((size_t)g.width * (size_t)g.height * 2);
		snprintf(path, sizeof(path), "%s/mosaic/depth.png", dir);
		struct stat st;
		if (k != 0 && stat(path, &st) == 0 && S_ISREG(st.st_mode)) {
			char *buf = NULL;
			size_t len = 0;
			assert_int_equal(store_read_file(path, 64u << 20, &buf, &len), 0);
			assert_int_equal(png16_decode(buf, len, g.width, g.height, mm, err, sizeof(err)), 0);
			free(buf);
		}
		free(mm);
		char cmd[700];
		snprintf(cmd, sizeof(cmd), "rm -rf '%s'", dir);
		assert_int_equal(system(cmd), 0);
	}
	mosaic_free(m);
	sim_scan_free(s);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_round_trip_every_projection),
		cmocka_unit_test(test_plane_gives_plane),
		cmocka_unit_test(test_overlap_lowers_noise),
		cmocka_unit_test(test_holes_stay_holes),
		cmocka_unit_test(test_depth_edges_not_bridged),
		cmocka_unit_test(test_full_turn_wraps),
		cmocka_unit_test(test_axis_from_poses_and_calibration),
		cmocka_unit_test(test_exposure_gain),
		cmocka_unit_test(test_missing_poses_and_single_frame),
		cmocka_unit_test(test_bad_input),
		cmocka_unit_test(test_files_read_back),
		cmocka_unit_test(test_a_file_that_cannot_be_written),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

/* test_cam_sim.c - the simulated SR4000: determinism, the noise model,
 * the lens and its inverse, range wrap, flying pixels, saturation, the
 * amplitude model, the true pose, and texture where texture is promised.
 *
 * Includes the backend's .c (chrony's way) to read the samples behind each
 * pixel (the library's copy is then never linked: its one global symbol,
 * cam_sim_ops, is defined here); every other check goes through the public
 * camera interface. The
 * expected values restate the model of sim.c's header comment here, so a
 * change of the model shows up as a failure, not as a silent agreement. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <cmocka.h>

#include "tm_test.h"

#include "camera/sim.c"

#include "sim/lens.h"
#include "sim/scene.h"
#include "tofmosaic/camera/camera.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/common/geom.h"
#include "tofmosaic/common/sim_rig.h"

#define W TM_SR4K_WIDTH
#define H TM_SR4K_HEIGHT
#define NPIX (W * H)

static struct tm_config cfg;

/* The documented defaults, filled by hand (the test does not need the
 * config parser). */
static void base_config(const char *scene)
{
	memset(&cfg, 0, sizeof(cfg));
	assert_int_equal(cfg_set(&cfg, "camera", "backend", "sim", NULL, 0), 0);
	cfg.camera.fx = 250;
	cfg.camera.fy = 250;
	cfg.camera.cx = 89.5;
	cfg.camera.cy = 71.5;
	cfg.camera.k1 = -0.85;
	cfg.camera.k2 = 0.54;
	cfg.camera.modulation_mhz = 30;
	cfg.sim.seed = 1;
	assert_int_equal(cfg_set(&cfg, "sim", "scene", scene, NULL, 0), 0);
	cfg.sim.lever_x = 0.02;
	cfg.sim.lever_z = 0.05;
	cfg.sim.axis_tilt_deg = 1.0;
	cfg.sim.axis_tilt_azimuth_deg = 30;
	cfg.sim.pitch_deg = 3.0;
	cfg.sim.roll_deg = 0.5;
	cfg.sim.noise_mm = 4.0;
	cfg.sim.noise = cfg.sim.flying_pixels = cfg.sim.wrap = true;
	cfg.sim.saturation = cfg.sim.distortion = cfg.sim.falloff = true;
	cfg.sim.amplitude_gain = 12000;
}

/* The camera on the axis, level, the axis vertical: on "wall" every pixel
 * then looks at the plane z = 2 m from the optical centre. */
static void bare_mount(void)
{
	cfg.sim.lever_x = cfg.sim.lever_y = cfg.sim.lever_z = 0;
	cfg.sim.axis_tilt_deg = 0;
	cfg.sim.pitch_deg = cfg.sim.roll_deg = 0;
}

static struct cam *make_cam(struct sim_rig *rig)
{
	char err[256] = "";
	struct cam *c = cam_create(&cfg, rig, err, sizeof(err));
	if (!c)
		fail_msg("cam_create: %s", err);
	return c;
}

static struct tm_frame *grab_at(struct cam *c, struct sim_rig *rig, double deg, struct tm_frame *f)
{
	if (rig)
		sim_rig_set_angle(rig, deg);
	assert_int_equal(cam_grab(c, f), 0);
	return f;
}

/* Radial distance [m] a pixel reports, through the camera's own rays. */
static double radial_m(const struct cam *c, const struct tm_frame *f, int p)
{
	const struct cam_sim *cs = container_of(c, const struct cam_sim, base);
	return f->depth[p] * 1e-3 / cs->cz[p];
}

/* --- the interface ------------------------------------------------------- */

static void test_create_and_info(void **state)
{
	base_config("room");
	cfg.sim.seed = 42;
	struct cam *c = make_cam(NULL);
	const struct cam_info *info = cam_get_info(c);
	assert_string_equal(info->backend, "sim");
	assert_string_equal(info->model, "SR4000 (simulated)");
	assert_string_equal(info->serial, "SIM-42");
	assert_string_equal(info->device, "sim:room");
	assert_int_equal(info->intr.width, W);
	assert_int_equal(info->intr.height, H);
	assert_near(info->intr.fx, 250, 0);
	assert_near(info->intr.cx, 89.5, 0);
	assert_near(info->intr.dist[0], -0.85, 0);
	assert_near(info->intr.dist[1], 0.54, 0);
	assert_near(info->frame_period_s, 1.0 / 54.0, 1e-12);

	struct tm_frame *f = tm_frame_new(W, H, true);
	assert_int_equal(cam_grab(c, f), 0);
	assert_true(f->has_truth);
	assert_true(f->utime > 1500000000000000LL);
	int valid = 0;
	for (int p = 0; p < NPIX; p++)
		valid += f->depth[p] != 0;
	assert_true(valid > NPIX * 9 / 10);
	struct tm_frame *small = tm_frame_new(W - 1, H, true), *noconf = tm_frame_new(W, H, false);
	assert_int_equal(cam_grab(c, small), -EINVAL);
	assert_int_equal(cam_grab(c, noconf), -EINVAL);
	tm_frame_free(small);
	tm_frame_free(noconf);
	tm_frame_free(f);
	cam_destroy(c);

	/* distortion off: the same pinhole, reported without distortion */
	cfg.sim.distortion = false;
	c = make_cam(NULL);
	info = cam_get_info(c);
	for (int i = 0; i < 5; i++)
		assert_near(info->intr.dist[i], 0, 0);
	assert_near(info->intr.fy, 250, 0);
	cam_destroy(c);

	char err[256] = "";
	/* a scene the simulator does not know is the parser's error; past the
	 * table (a caller writing the field), the camera's */
	base_config("room");
	assert_int_equal(cfg_set(&cfg, "sim", "scene", "atrium", err, sizeof(err)), -EINVAL);
	assert_string_equal(err, "[sim] scene: bad value 'atrium': expected one of room|lowtex|wall");
	cfg.sim.scene = 99;
	errno = 0;
	assert_null(cam_create(&cfg, NULL, err, sizeof(err)));
	assert_int_equal(errno, EINVAL);
	assert_non_null(strstr(err, "unknown scene 99"));
	base_config("room");
	cfg.camera.modulation_mhz = 0;
	assert_null(cam_create(&cfg, NULL, err, sizeof(err)));
	assert_int_equal(errno, EINVAL);
	/* a lens that folds over inside the image cannot be inverted */
	base_config("room");
	cfg.camera.k1 = -3.0;
	cfg.camera.k2 = 0;
	assert_null(cam_create(&cfg, NULL, err, sizeof(err)));
	assert_int_equal(errno, EINVAL);
	assert_non_null(strstr(err, "does not invert"));
}

/* The shipped defaults give the demo's camera, and the scene names of the
 * config table are the ones the simulator knows. */
static void test_defaults(void **state)
{
	cfg_defaults(&cfg);
	assert_string_equal(cam_backend_name(&cfg), "sim");
	struct cam *c = make_cam(NULL);
	assert_string_equal(cam_get_info(c)->device, "sim:room");
	struct tm_frame *f = tm_frame_new(W, H, true);
	assert_int_equal(cam_grab(c, f), 0);
	tm_frame_free(f);
	cam_destroy(c);
	const char *const *names = scene_names();
	int n = 0;
	for (; names[n]; n++) {
		char err[256];
		assert_int_equal(cfg_set(&cfg, "sim", "scene", names[n], err, sizeof(err)), 0);
	}
	assert_int_equal(n, 3);
}

/* --- determinism ------------------------------------------------------------ */

static bool frames_equal(const struct tm_frame *a, const struct tm_frame *b)
{
	size_t n = NPIX * sizeof(uint16_t);
	return memcmp(a->depth, b->depth, n) == 0 && memcmp(a->amplitude, b->amplitude, n) == 0 &&
	       memcmp(a->confidence, b->confidence, n) == 0;
}

static void test_determinism(void **state)
{
	base_config("room");
	cfg.sim.seed = 5;
	struct sim_rig *ra = sim_rig_new(), *rb = sim_rig_new();
	struct cam *a = make_cam(ra), *b = make_cam(rb);
	struct tm_frame *fa = tm_frame_new(W, H, true), *fb = tm_frame_new(W, H, true);
	const double angles[] = { 0, 10, 10, 200 };
	for (int i = 0; i < 4; i++) {
		grab_at(a, ra, angles[i], fa);
		grab_at(b, rb, angles[i], fb);
		assert_true(frames_equal(fa, fb));
		assert_memory_equal(&fa->truth, &fb->truth, sizeof(fa->truth));
	}
	/* the same pose twice: new noise, same scene */
	grab_at(a, ra, 10, fa);
	grab_at(a, ra, 10, fb);
	assert_false(frames_equal(fa, fb));
	cam_destroy(a);
	cam_destroy(b);

	/* another seed: other noise, and other textures even without noise */
	cfg.sim.noise = false;
	a = make_cam(ra);
	cfg.sim.seed = 6;
	b = make_cam(rb);
	grab_at(a, ra, 10, fa);
	grab_at(b, rb, 10, fb);
	assert_false(frames_equal(fa, fb));
	int differ = 0;
	for (int p = 0; p < NPIX; p++)
		differ += abs((int)fa->amplitude[p] - (int)fb->amplitude[p]) > 20;
	assert_true(differ > NPIX / 20);
	/* ... while the layout is the scene's, not the seed's (within the
	 * amplitude weighting of each pixel's samples, and the books) */
	int same_depth = 0;
	for (int p = 0; p < NPIX; p++)
		same_depth += abs((int)fa->depth[p] - (int)fb->depth[p]) <= 2;
	assert_true(same_depth > NPIX * 99 / 100);
	/* without noise, two cameras of one seed agree whatever their frame count */
	cfg.sim.seed = 5;
	struct cam *a2 = make_cam(ra);
	grab_at(a2, ra, 10, fb);
	grab_at(a, ra, 10, fa);
	assert_true(frames_equal(fa, fb));

	cam_destroy(a2);
	cam_destroy(a);
	cam_destroy(b);
	tm_frame_free(fa);
	tm_frame_free(fb);
	sim_rig_free(ra);
	sim_rig_free(rb);
}

/* --- noise ---------------------------------------------------------------------- */

/* The documented model, restated: sigma_d [m] for amplitude a. */
static double model_sigma(double a)
{
	double gain = cfg.sim.amplitude_gain, a_ref = gain / (1.3 * 1.3), bg = gain / 20.0;
	return cfg.sim.noise_mm * 1e-3 * (a_ref / a) * sqrt((a + bg) / (a_ref + bg));
}

struct noise_stats {
	double depth_std_mm, model_std_mm;  /* RMS over the patch */
	double amp_std, model_amp_std;
	double amp_mean;
};

/* Per-pixel statistics over n frames of a 12 x 12 patch at the centre. */
static void measure_noise(struct cam *c, struct sim_rig *rig, double deg, int n, struct noise_stats *out)
{
	enum { PS = 12, U0 = 84, V0 = 66 };
	static double sd[PS * PS], sd2[PS * PS], sa[PS * PS], sa2[PS * PS];
	memset(sd, 0, sizeof(sd));
	memset(sd2, 0, sizeof(sd2));
	memset(sa, 0, sizeof(sa));
	memset(sa2, 0, sizeof(sa2));
	struct tm_frame *f = tm_frame_new(W, H, true);
	for (int k = 0; k < n; k++) {
		grab_at(c, rig, deg, f);
		for (int i = 0; i < PS * PS; i++) {
			int p = (V0 + i / PS) * W + U0 + i % PS;
			assert_true(f->depth[p] > 0);
			sd[i] += f->depth[p];
			sd2[i] += (double)f->depth[p] * f->depth[p];
			sa[i] += f->amplitude[p];
			sa2[i] += (double)f->amplitude[p] * f->amplitude[p];
		}
	}
	const struct cam_sim *cs = container_of(c, const struct cam_sim, base);
	double vd = 0, vm = 0, va = 0, vam = 0, am = 0;
	for (int i = 0; i < PS * PS; i++) {
		int p = (V0 + i / PS) * W + U0 + i % PS;
		double md = sd[i] / n, ma = sa[i] / n;
		vd += (sd2[i] / n - md * md) * n / (n - 1);
		va += (sa2[i] / n - ma * ma) * n / (n - 1);
		double sig = model_sigma(ma);
		vm += pow(sig * cs->cz[p] * 1e3, 2) + 1.0 / 12;   /* + rounding to mm */
		vam += pow(sig * ma * 2.0 * M_PI / cs->nar, 2) + 1.0 / 12;
		am += ma;
	}
	out->depth_std_mm = sqrt(vd / (PS * PS));
	out->model_std_mm = sqrt(vm / (PS * PS));
	out->amp_std = sqrt(va / (PS * PS));
	out->model_amp_std = sqrt(vam / (PS * PS));
	out->amp_mean = am / (PS * PS);
	tm_frame_free(f);
}

static void test_noise_model(void **state)
{
	struct sim_rig *rig = sim_rig_new();
	struct noise_stats near, far;

	/* the calibration distance: the wall 1.3 m in front of the camera */
	base_config("wall");
	bare_mount();
	cfg.sim.lever_z = 0.7;
	struct cam *c = make_cam(rig);
	measure_noise(c, rig, 0, 30, &near);
	cam_destroy(c);
	print_message("noise at 1.3 m: A = %.0f, depth std %.2f mm (model %.2f), amplitude std %.1f (model %.1f)\n",
		      near.amp_mean, near.depth_std_mm, near.model_std_mm, near.amp_std, near.model_amp_std);
	assert_near(near.depth_std_mm / near.model_std_mm, 1.0, 0.2);
	assert_near(near.amp_std / near.model_amp_std, 1.0, 0.2);
	/* a grey (0.6) wall at 1.3 m: a bit above noise_mm, as the model says */
	assert_true(near.depth_std_mm > cfg.sim.noise_mm && near.depth_std_mm < 2 * cfg.sim.noise_mm);

	/* farther and oblique: less light, more noise, still the model */
	cfg.sim.lever_z = 0;
	c = make_cam(rig);
	measure_noise(c, rig, 40, 30, &far);
	cam_destroy(c);
	print_message("noise at 2.6 m, 40 deg: A = %.0f, depth std %.2f mm (model %.2f)\n", far.amp_mean,
		      far.depth_std_mm, far.model_std_mm);
	assert_near(far.depth_std_mm / far.model_std_mm, 1.0, 0.2);
	assert_true(far.depth_std_mm > 2.0 * near.depth_std_mm);

	/* noise off: nothing varies from frame to frame */
	cfg.sim.noise = false;
	c = make_cam(rig);
	measure_noise(c, rig, 40, 4, &far);
	cam_destroy(c);
	assert_near(far.depth_std_mm, 0, 1e-9);
	assert_near(far.amp_std, 0, 1e-9);
	sim_rig_free(rig);
}

/* Confidence is a non-decreasing function of the amplitude, 0xFFFF for a
 * strong return and low where sigma is several cm. */
static void test_confidence(void **state)
{
	base_config("room");
	struct sim_rig *rig = sim_rig_new();
	struct cam *c = make_cam(rig);
	struct tm_frame *f = tm_frame_new(W, H, true);
	static int best_for_amp[0x8000];
	for (int i = 0; i < 0x8000; i++)
		best_for_amp[i] = -1;
	const double angles[] = { 0, 45, 135 };
	for (int k = 0; k < 3; k++) {
		grab_at(c, rig, angles[k], f);
		for (int p = 0; p < NPIX; p++) {
			if (!f->depth[p])
				continue;
			int a = f->amplitude[p] & 0x7fff;
			if (best_for_amp[a] >= 0)
				assert_int_equal(best_for_amp[a], f->confidence[p]);
			best_for_amp[a] = f->confidence[p];
		}
	}
	int last = 0, nlow = 0, nhigh = 0;
	for (int a = 0; a < 0x8000; a++) {
		if (best_for_amp[a] < 0)
			continue;
		assert_true(best_for_amp[a] >= last);
		last = best_for_amp[a];
		nlow += best_for_amp[a] < 0x8000;
		nhigh += best_for_amp[a] > 0xF000;
	}
	assert_true(nlow > 0 && nhigh > 0);
	tm_frame_free(f);
	cam_destroy(c);
	sim_rig_free(rig);
}

/* --- the lens ---------------------------------------------------------------------- */

static void test_lens_roundtrip(void **state)
{
	struct tm_intrinsics in;
	tm_intrinsics_sr4000(&in);
	double worst = 0;
	for (double y = -0.45; y <= 0.45; y += 0.05)
		for (double x = -0.6; x <= 0.6; x += 0.05) {
			double p[3] = { x * 2.5, y * 2.5, 2.5 }, uv[2], ray[3];
			lens_project(&in, p, uv);
			if (uv[0] < -0.5 || uv[0] > W - 0.5 || uv[1] < -0.5 || uv[1] > H - 0.5)
				continue;
			assert_int_equal(lens_unproject(&in, uv[0], uv[1], ray), 0);
			double n = sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
			for (int k = 0; k < 3; k++)
				worst = fmax(worst, fabs(ray[k] - p[k] / n));
		}
	assert_true(worst < 1e-6);
	/* with tangential and k3 terms too */
	in.dist[2] = 0.002;
	in.dist[3] = -0.003;
	in.dist[4] = 0.27;
	for (int v = 0; v < H; v += 11)
		for (int u = 0; u < W; u += 7) {
			double ray[3], uv[2];
			assert_int_equal(lens_unproject(&in, u, v, ray), 0);
			lens_project(&in, ray, uv);
			assert_near(uv[0], u, 1e-6);
			assert_near(uv[1], v, 1e-6);
		}

	/* the camera's sample rays are those of the reported intrinsics */
	base_config("wall");
	struct cam *c = make_cam(NULL);
	const struct cam_sim *cs = container_of(c, const struct cam_sim, base);
	const struct tm_intrinsics *ci = &cam_get_info(c)->intr;
	for (int j = 0; j < cs->sh; j += 13)
		for (int i = 0; i < cs->sw; i += 17) {
			const float *r = &cs->ray[((size_t)j * (size_t)cs->sw + (size_t)i) * 3];
			double p[3] = { r[0], r[1], r[2] }, uv[2];
			lens_project(ci, p, uv);
			assert_near(uv[0], 0.5 * i - 0.5, 1e-4);
			assert_near(uv[1], 0.5 * j - 0.5, 1e-4);
		}
	/* the corner looks ~31 deg off axis through the barrel, ~24.5 deg through a pinhole */
	assert_near(TM_RAD2DEG(acos(cs->cz[0])), 31.0, 1.0);
	cam_destroy(c);
}

/* For each row, the column (+0.5) of the largest depth jump within [u0, u1). */
static int edge_columns(const struct tm_frame *f, int u0, int u1, double *col)
{
	int n = 0;
	for (int v = 0; v < H; v++) {
		int best = -1, jump = 0;
		for (int u = u0; u < u1 - 1; u++) {
			int a = f->depth[v * W + u], b = f->depth[v * W + u + 1];
			if (a && b && abs(a - b) > jump) {
				jump = abs(a - b);
				best = u;
			}
		}
		col[v] = best >= 0 && jump > 300 ? best + 0.5 : NAN;
		n += best >= 0 && jump > 300;
	}
	return n;
}

/* Largest distance of the edge points from their least-squares line, and
 * the sag: edge column at mid height minus the mean at top and bottom. */
static double line_residual(const double *col, double *sag)
{
	double s = 0, sv = 0, su = 0, svv = 0, suv = 0;
	for (int v = 0; v < H; v++) {
		if (isnan(col[v]))
			continue;
		s++;
		sv += v;
		su += col[v];
		svv += (double)v * v;
		suv += v * col[v];
	}
	double b = (s * suv - sv * su) / (s * svv - sv * sv), a = (su - b * sv) / s, worst = 0;
	for (int v = 0; v < H; v++)
		if (!isnan(col[v]))
			worst = fmax(worst, fabs(col[v] - (a + b * v)));
	double top = 0, bottom = 0, mid = 0;
	int nt = 0, nb = 0, nm = 0;
	for (int v = 0; v < H; v++) {
		if (isnan(col[v]))
			continue;
		if (v < 12) { top += col[v]; nt++; }
		if (v >= H - 12) { bottom += col[v]; nb++; }
		if (abs(v - H / 2) < 6) { mid += col[v]; nm++; }
	}
	*sag = nt && nb && nm ? mid / nm - 0.5 * (top / nt + bottom / nb) : NAN;
	return worst;
}

/* A straight vertical edge (the pillar's silhouette, a vertical line in
 * the room) near the image side: straight through the pinhole, bowed
 * outwards at mid height through the barrel. */
static void test_barrel_bends_straight_edges(void **state)
{
	static double col[H];
	struct sim_rig *rig = sim_rig_new();
	struct tm_frame *f = tm_frame_new(W, H, true);
	double sag;
	base_config("room");
	bare_mount();
	cfg.sim.noise = false;
	cfg.sim.distortion = false;
	struct cam *c = make_cam(rig);
	/* the pillar's left silhouette, a vertical line, at about u = 25 */
	grab_at(c, rig, -28, f);
	assert_true(edge_columns(f, 2, 60, col) > H - 4);
	double straight = line_residual(col, &sag);
	print_message("pinhole: edge residual %.2f px, sag %.2f px\n", straight, sag);
	assert_true(straight < 0.75);
	cam_destroy(c);

	cfg.sim.distortion = true;
	c = make_cam(rig);
	grab_at(c, rig, -26, f);
	assert_true(edge_columns(f, 2, 60, col) > H - 4);
	double bent = line_residual(col, &sag);
	print_message("barrel: edge residual %.2f px, sag %.2f px\n", bent, sag);
	assert_true(bent > 1.5);
	assert_true(sag < -3.0);   /* left of centre: mid height further out to the left */
	cam_destroy(c);
	tm_frame_free(f);
	sim_rig_free(rig);
}

/* The depth image, back-projected with the reported intrinsics and the
 * truth pose, lands on the true surface: lens, depth and pose agree. */
static void test_backprojection_matches_truth(void **state)
{
	base_config("wall");
	cfg.sim.noise = false;
	cfg.sim.wrap = false;                /* at -50 deg the far side is past 5 m */
	struct sim_rig *rig = sim_rig_new();
	struct cam *c = make_cam(rig);
	const struct tm_intrinsics *in = &cam_get_info(c)->intr;
	struct tm_frame *f = tm_frame_new(W, H, true);
	const double angles[] = { 0, 30, -50 };
	for (int k = 0; k < 3; k++) {
		grab_at(c, rig, angles[k], f);
		double worst = 0, worst_pinhole = 0;
		int n = 0;
		for (int v = 0; v < H; v++)
			for (int u = 0; u < W; u++) {
				int p = v * W + u;
				if (!f->depth[p])
					continue;
				double ray[3], pc[3], pw[3];
				assert_int_equal(lens_unproject(in, u, v, ray), 0);
				double z = f->depth[p] * 1e-3;
				for (int i = 0; i < 3; i++)
					pc[i] = ray[i] / ray[2] * z;
				geom_pose_apply(&f->truth, pc, pw);
				worst = fmax(worst, fabs(pw[2] - 2.0));
				/* the same through a pinhole: the wall comes out curved */
				double pp[3] = { (u - in->cx) / in->fx * z, (v - in->cy) / in->fy * z, z };
				geom_pose_apply(&f->truth, pp, pw);
				worst_pinhole = fmax(worst_pinhole, fabs(pw[2] - 2.0));
				n++;
			}
		assert_true(n > NPIX * 9 / 10);
		/* mm rounding, the flat-pixel phasor average, flying pixels: none here */
		assert_true(worst < 0.003);
		if (angles[k] != 0)
			assert_true(worst_pinhole > 0.1);
	}
	tm_frame_free(f);
	cam_destroy(c);
	sim_rig_free(rig);
}

/* --- range wrap ---------------------------------------------------------------------- */

static void test_range_wrap(void **state)
{
	const int centre = 71 * W + 89;
	struct tm_frame *f = tm_frame_new(W, H, true);
	base_config("wall");
	bare_mount();
	cfg.sim.noise = false;
	cfg.sim.lever_z = -3.5;              /* the wall 5.5 m away */
	struct cam *c = make_cam(NULL);
	double nar = 299792458.0 / (2 * 30e6);
	const struct cam_sim *cs = container_of(c, const struct cam_sim, base);
	double d_true = 5.5 / cs->cz[centre];
	assert_int_equal(cam_grab(c, f), 0);
	assert_near(radial_m(c, f, centre), d_true - nar, 0.002);
	int far_amp = f->amplitude[centre];
	/* the whole image wraps, each pixel by the same radial distance */
	for (int p = 0; p < NPIX; p += 97)
		assert_near(radial_m(c, f, p), 5.5 / cs->cz[p] - nar, 0.003);
	cam_destroy(c);

	cfg.sim.wrap = false;
	c = make_cam(NULL);
	assert_int_equal(cam_grab(c, f), 0);
	assert_near(radial_m(c, f, centre), d_true, 0.002);
	cam_destroy(c);

	cfg.sim.wrap = true;
	cfg.camera.modulation_mhz = 15;      /* 10 m of unambiguous range */
	c = make_cam(NULL);
	assert_int_equal(cam_grab(c, f), 0);
	assert_near(f->depth[centre], 5500, 2);
	cam_destroy(c);

	/* a wall just past the unambiguous range comes back nearer than the
	 * SR4000's 0.1 m: no data, as the real camera's backend says, never a
	 * depth of a few centimetres */
	cfg.camera.modulation_mhz = 30;
	cfg.sim.lever_z = -(nar + 0.05 - 2.0);
	c = make_cam(NULL);
	assert_int_equal(cam_grab(c, f), 0);
	assert_int_equal(f->depth[centre], 0);
	assert_int_equal(f->confidence[centre], 0);
	int near = 0, kept = 0;
	for (int p = 0; p < NPIX; p++) {
		near += f->depth[p] > 0 && f->depth[p] < TM_MIN_DEPTH_M * 1000.0;
		kept += f->depth[p] >= TM_MIN_DEPTH_M * 1000.0;
	}
	assert_int_equal(near, 0);
	assert_true(kept > 0);   /* the corners, farther, wrap past 0.1 m */
	cam_destroy(c);

	/* what wraps is dim: the same wall at 2 m is (5.5/2)^2 brighter */
	cfg.camera.modulation_mhz = 30;
	cfg.sim.lever_z = 0;
	c = make_cam(NULL);
	assert_int_equal(cam_grab(c, f), 0);
	assert_near((double)f->amplitude[centre] / far_amp, (5.5 / 2.0) * (5.5 / 2.0), 0.3);
	cam_destroy(c);
	tm_frame_free(f);
}

/* --- flying pixels ---------------------------------------------------------------------- */

struct flying_count {
	int flying;           /* pixels > 3 cm from all their samples */
	int flying_at_edges;  /* of those, with a sample depth spread > 6 cm */
	int flat;             /* pixels whose samples all lie on one face */
	int flat_flying;      /* of those, flying */
	int flat_outside;     /* of those, outside their samples' depth range */
};

static void count_flying(struct cam *c, const struct tm_frame *f, struct flying_count *fc)
{
	const struct cam_sim *cs = container_of(c, const struct cam_sim, base);
	const double thr = 0.03;
	for (int v = 0; v < H; v++)
		for (int u = 0; u < W; u++) {
			int p = v * W + u;
			if (!f->depth[p])
				continue;
			struct sim_px px;
			sim_pixel_samples(cs, u, v, &px);
			double d = radial_m(c, f, p), lo = INFINITY, hi = -INFINITY, nearest = INFINITY;
			bool one_face = true;
			for (int i = 0; i < SIM_NSUB; i++) {
				one_face = one_face && px.s[i].surf == px.s[0].surf;
				if (px.s[i].surf == SIM_NONE)
					continue;
				lo = fmin(lo, px.s[i].d);
				hi = fmax(hi, px.s[i].d);
				nearest = fmin(nearest, fabs(d - px.s[i].d));
			}
			if (nearest > thr) {
				fc->flying++;
				fc->flying_at_edges += hi - lo > 2 * thr;
			}
			if (one_face) {
				fc->flat++;
				fc->flat_flying += nearest > thr;
				fc->flat_outside += d < lo - 0.001 || d > hi + 0.001;   /* 1 mm: rounding */
			}
		}
}

static void test_flying_pixels(void **state)
{
	const double angles[] = { 0, 20, 90, 135, 300, 315 };
	struct tm_frame *f = tm_frame_new(W, H, true);
	struct sim_rig *rig = sim_rig_new();
	base_config("room");
	cfg.sim.noise = false;
	cfg.sim.wrap = false;
	struct cam *c = make_cam(rig);
	struct flying_count on = { 0 }, off = { 0 };
	for (int k = 0; k < 6; k++) {
		grab_at(c, rig, angles[k], f);
		count_flying(c, f, &on);
	}
	cam_destroy(c);
	print_message("flying pixels: %d (%d at edges); pixels on one face %d, flying %d, outside %d\n",
		      on.flying, on.flying_at_edges, on.flat, on.flat_flying, on.flat_outside);
	assert_true(on.flying > 100);
	assert_int_equal(on.flying_at_edges, on.flying);
	assert_true(on.flat > 5 * NPIX);
	assert_int_equal(on.flat_flying, 0);
	assert_int_equal(on.flat_outside, 0);

	cfg.sim.flying_pixels = false;
	c = make_cam(rig);
	for (int k = 0; k < 6; k++) {
		grab_at(c, rig, angles[k], f);
		count_flying(c, f, &off);
	}
	cam_destroy(c);
	assert_int_equal(off.flying, 0);
	assert_int_equal(off.flat_outside, 0);
	tm_frame_free(f);
	sim_rig_free(rig);
}

/* --- saturation and amplitude ---------------------------------------------------------------------- */

static void test_saturation(void **state)
{
	const int centre = 71 * W + 89;
	struct tm_frame *f = tm_frame_new(W, H, true);
	base_config("wall");
	bare_mount();
	cfg.sim.lever_z = 1.7;               /* the wall 0.3 m away: far too bright */
	struct cam *c = make_cam(NULL);
	assert_int_equal(cam_grab(c, f), 0);
	int sat = 0;
	for (int p = 0; p < NPIX; p++) {
		if (f->amplitude[p] & TM_AMP_SATURATED) {
			sat++;
			assert_int_equal(f->depth[p], 0);
			assert_int_equal(f->confidence[p], 0);
		}
	}
	assert_true(f->amplitude[centre] & TM_AMP_SATURATED);
	assert_true(sat > NPIX / 2);
	cam_destroy(c);

	cfg.sim.saturation = false;
	c = make_cam(NULL);
	assert_int_equal(cam_grab(c, f), 0);
	for (int p = 0; p < NPIX; p++)
		assert_false(f->amplitude[p] & TM_AMP_SATURATED);
	assert_int_equal(f->amplitude[centre], 0x7fff);
	assert_near(f->depth[centre], 300, 3);
	cam_destroy(c);

	/* at 2 m nothing saturates */
	cfg.sim.saturation = true;
	cfg.sim.lever_z = 0;
	c = make_cam(NULL);
	assert_int_equal(cam_grab(c, f), 0);
	for (int p = 0; p < NPIX; p++)
		assert_false(f->amplitude[p] & TM_AMP_SATURATED);
	cam_destroy(c);
	tm_frame_free(f);
}

/* Mean amplitude of a 5 x 5 patch centred on (u, v). */
static double patch_amp(const struct tm_frame *f, int u, int v)
{
	double s = 0;
	for (int dv = -2; dv <= 2; dv++)
		for (int du = -2; du <= 2; du++)
			s += f->amplitude[(v + dv) * W + u + du] & 0x7fff;
	return s / 25;
}

/* Mean scene reflectance under the centre rays of that patch (camera on
 * the axis at angle 0, so camera rays are world rays). */
static double patch_rho(const struct cam_sim *cs, int u, int v)
{
	double s = 0, o[3] = { 0, 0, 0 };
	for (int dv = -2; dv <= 2; dv++)
		for (int du = -2; du <= 2; du++) {
			size_t i = (size_t)(2 * (u + du) + 1), j = (size_t)(2 * (v + dv) + 1);
			const float *r = &cs->ray[(j * (size_t)cs->sw + i) * 3];
			double d[3] = { r[0], r[1], r[2] };
			struct scene_hit hit;
			assert_int_equal(scene_raycast(cs->scene, o, d, &hit), 1);
			s += hit.reflectance;
		}
	return s / 25;
}

static void test_amplitude_model(void **state)
{
	struct tm_frame *f = tm_frame_new(W, H, true);
	base_config("wall");
	bare_mount();
	cfg.sim.noise = false;
	struct cam *c = make_cam(NULL);
	assert_int_equal(cam_grab(c, f), 0);
	double at2 = patch_amp(f, 89, 71);
	/* reflectance 0.6 +- 0.04 at 2 m */
	assert_near(at2, 12000 * 0.6 / 4.0, 12000 * 0.06 / 4.0);
	double corner_on = patch_amp(f, 4, 4), centre_on = at2;
	cam_destroy(c);

	/* r^2: the same wall 3 m away */
	cfg.sim.lever_z = -1.0;
	c = make_cam(NULL);
	assert_int_equal(cam_grab(c, f), 0);
	assert_near(at2 / patch_amp(f, 89, 71), 2.25, 0.03 * 2.25);
	cam_destroy(c);

	/* towards the corners: cos^3 from the geometry of a flat wall (distance
	 * and incidence), times cos^4 of the illumination falloff */
	cfg.sim.lever_z = 0;
	cfg.sim.falloff = false;
	c = make_cam(NULL);
	assert_int_equal(cam_grab(c, f), 0);
	const struct cam_sim *cs = container_of(c, const struct cam_sim, base);
	double cz = cs->cz[4 * W + 4];
	double corner_off = patch_amp(f, 4, 4), centre_off = patch_amp(f, 89, 71);
	double rho_ratio = patch_rho(cs, 4, 4) / patch_rho(cs, 89, 71);
	print_message("corner/centre amplitude: %.3f with falloff, %.3f without (cos %.3f, reflectance ratio %.3f)\n",
		      corner_on / centre_on, corner_off / centre_off, cz, rho_ratio);
	assert_near(corner_off / centre_off / rho_ratio, pow(cz, 3), 0.03 * pow(cz, 3));
	assert_near((corner_on / centre_on) / (corner_off / centre_off), pow(cz, 4), 0.02 * pow(cz, 4));
	assert_true(corner_on / centre_on < 0.45);
	cam_destroy(c);
	tm_frame_free(f);
}

/* --- the true pose ---------------------------------------------------------------------- */

static void test_truth_pose(void **state)
{
	base_config("wall");
	struct sim_rig *rig = sim_rig_new();
	struct cam *c = make_cam(rig);
	struct tm_frame *f = tm_frame_new(W, H, true);
	grab_at(c, rig, 0, f);
	struct tm_pose p0 = f->truth;
	/* at 0: the mount alone, pitched down 3 deg, at the lever arm */
	double r0[9];
	geom_quat_to_mat(p0.q, r0);
	assert_near(r0[5], sin(TM_DEG2RAD(3.0)), 1e-3);    /* optical axis' y (down) */
	assert_near(p0.t[0], 0.02, 1e-12);
	assert_near(p0.t[2], 0.05, 1e-12);

	double tilt = TM_DEG2RAD(1.0), az = TM_DEG2RAD(30.0);
	double axis[3] = { -sin(tilt) * sin(az), cos(tilt), -sin(tilt) * cos(az) };
	double lever[3] = { 0.02, 0, 0.05 };
	double la = lever[0] * axis[0] + lever[2] * axis[2];
	double radius = sqrt(0.02 * 0.02 + 0.05 * 0.05 - la * la);
	assert_near(radius, sqrt(0.02 * 0.02 + 0.05 * 0.05), 1e-3);

	const double angles[] = { 10, 90, -45, 180, 359 };
	for (int k = 0; k < 5; k++) {
		grab_at(c, rig, angles[k], f);
		/* relative rotation R(theta) R(0)^T: theta about the tilted axis */
		struct tm_pose inv0, rel;
		geom_pose_inverse(&p0, &inv0);
		geom_pose_compose(&f->truth, &inv0, &rel);
		double want = fmod(fabs(angles[k]) + 360.0, 360.0);
		want = want > 180 ? 360 - want : want;
		assert_near(TM_RAD2DEG(geom_rotation_angle_between(&rel, &(struct tm_pose){ .q = { 0, 0, 0, 1 } })),
			    want, 1e-6);
		double s = sqrt(rel.q[0] * rel.q[0] + rel.q[1] * rel.q[1] + rel.q[2] * rel.q[2]);
		double sgn = angles[k] > 0 && angles[k] < 180 ? 1 : -1;
		if (angles[k] == 180)
			sgn = rel.q[1] > 0 ? 1 : -1;
		for (int i = 0; i < 3; i++)
			assert_near(sgn * rel.q[i] / s, axis[i], 1e-9);
		/* the centre on a circle about the axis, in a plane normal to it */
		const double *t = f->truth.t;
		double ta = t[0] * axis[0] + t[1] * axis[1] + t[2] * axis[2];
		double dist = sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2] - ta * ta);
		assert_near(dist, radius, 1e-9);
		assert_near(ta, la, 1e-9);
	}
	/* a growing angle pans right: the optical axis turns towards +x */
	grab_at(c, rig, 10, f);
	double r[9];
	geom_quat_to_mat(f->truth.q, r);
	assert_true(r[2] > 0.15);
	/* no rig: angle 0 */
	cam_destroy(c);
	c = make_cam(NULL);
	assert_int_equal(cam_grab(c, f), 0);
	assert_near(geom_rotation_angle_between(&f->truth, &p0), 0, 1e-12);
	assert_near(geom_translation_between(&f->truth, &p0), 0, 1e-12);
	cam_destroy(c);
	tm_frame_free(f);
	sim_rig_free(rig);
}

/* --- texture ---------------------------------------------------------------------- */

/* Harris corners (k = 0.05, 5 x 5 box window) on the log amplitude, a local
 * maximum over 5 x 5 and above thr. */
static int harris_corners(const struct tm_frame *f, double thr)
{
	static double L[NPIX], gxx[NPIX], gyy[NPIX], gxy[NPIX], R[NPIX];
	for (int p = 0; p < NPIX; p++)
		L[p] = log(1.0 + (f->amplitude[p] & 0x7fff));
	memset(gxx, 0, sizeof(gxx));
	memset(gyy, 0, sizeof(gyy));
	memset(gxy, 0, sizeof(gxy));
	memset(R, 0, sizeof(R));
	for (int v = 1; v < H - 1; v++)
		for (int u = 1; u < W - 1; u++) {
			int p = v * W + u;
			double gx = 0.5 * (L[p + 1] - L[p - 1]), gy = 0.5 * (L[p + W] - L[p - W]);
			gxx[p] = gx * gx;
			gyy[p] = gy * gy;
			gxy[p] = gx * gy;
		}
	for (int v = 3; v < H - 3; v++)
		for (int u = 3; u < W - 3; u++) {
			double a = 0, b = 0, c = 0;
			for (int dv = -2; dv <= 2; dv++)
				for (int du = -2; du <= 2; du++) {
					int q = (v + dv) * W + u + du;
					a += gxx[q];
					b += gyy[q];
					c += gxy[q];
				}
			R[v * W + u] = a * b - c * c - 0.05 * (a + b) * (a + b);
		}
	int n = 0;
	for (int v = 5; v < H - 5; v++)
		for (int u = 5; u < W - 5; u++) {
			double r = R[v * W + u];
			if (r < thr)
				continue;
			bool max = true;
			for (int dv = -2; dv <= 2 && max; dv++)
				for (int du = -2; du <= 2; du++)
					if ((du || dv) && R[(v + dv) * W + u + du] >= r) {
						max = false;
						break;
					}
			n += max;
		}
	return n;
}

static int corners_over_turn(const char *scene, int *per_view, int nviews)
{
	base_config(scene);
	struct sim_rig *rig = sim_rig_new();
	struct cam *c = make_cam(rig);
	struct tm_frame *f = tm_frame_new(W, H, true);
	int total = 0;
	for (int k = 0; k < nviews; k++) {
		grab_at(c, rig, k * 360.0 / nviews, f);
		per_view[k] = harris_corners(f, 0.2);
		total += per_view[k];
	}
	tm_frame_free(f);
	cam_destroy(c);
	sim_rig_free(rig);
	return total;
}

static void test_texture(void **state)
{
	enum { NV = 8 };
	int room[NV], low[NV];
	int nroom = corners_over_turn("room", room, NV), nlow = corners_over_turn("lowtex", low, NV);
	print_message("strong corners over a turn: room %d, lowtex %d\n", nroom, nlow);
	for (int k = 0; k < NV; k++)
		print_message("  %3d deg: room %3d lowtex %3d\n", k * 360 / NV, room[k], low[k]);
	assert_true(nroom > 500);
	assert_true(nroom > 4 * nlow);
	/* the textured part of the room is rich */
	assert_true(room[0] > 30 && room[1] > 30 && room[2] > 30);

	/* plain means plain: the whole left wall has one reflectance */
	base_config("room");
	struct scene *s = scene_create("room", 3);
	assert_non_null(s);
	double o[3] = { 0, 0, 0 }, rho = -1, up_left[3] = { -0.8 / 0.9434, -0.4 / 0.9434, -0.3 / 0.9434 };
	struct scene_hit wall;
	assert_int_equal(scene_raycast(s, o, up_left, &wall), 1);
	assert_near(wall.point[0], -2.6, 1e-9);
	int n = 0;
	for (double z = -1.85; z < 3.55; z += 0.05)
		for (double y = -1.35; y < 1.25; y += 0.05) {
			double d[3] = { -2.6, y, z }, l = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
			for (int k = 0; k < 3; k++)
				d[k] /= l;
			struct scene_hit hit;
			assert_int_equal(scene_raycast(s, o, d, &hit), 1);
			if (hit.surface != wall.surface)
				continue;        /* furniture in front of the wall */
			if (rho < 0)
				rho = hit.reflectance;
			assert_near(hit.reflectance, rho, 0);
			assert_near(hit.normal[0], 1, 1e-12);
			n++;
		}
	print_message("left wall: %d points, reflectance %.3f\n", n, rho);
	assert_true(n > 2000);
	scene_free(s);

	/* "wall" is lightly textured: 0.6 +- 0.04, no edges */
	s = scene_create("wall", 3);
	double lo = 1, hi = 0;
	for (double x = -3; x < 3; x += 0.01) {
		double d[3] = { x, 0.3 * x, 2.0 }, l = sqrt(d[0] * d[0] + d[1] * d[1] + 4.0);
		for (int k = 0; k < 3; k++)
			d[k] /= l;
		struct scene_hit hit;
		assert_int_equal(scene_raycast(s, o, d, &hit), 1);
		assert_near(hit.dist, l, 1e-9);
		lo = fmin(lo, hit.reflectance);
		hi = fmax(hi, hit.reflectance);
	}
	assert_true(lo >= 0.56 && hi <= 0.64 && hi - lo > 0.01);
	scene_free(s);
	assert_null(scene_create("hall", 1));
}

/* A cast against a cull list gives the whole scene's answer. */
static void test_scene_casts_agree(void **state)
{
	struct scene *s = scene_create("room", 9);
	double o[3] = { 0.02, -0.01, 0.05 };
	struct rng r;
	rng_seed(&r, 1, 2);
	int agree = 0;
	for (int i = 0; i < 20000; i++) {
		double d[3], l;
		do {
			for (int k = 0; k < 3; k++)
				d[k] = rng_range(&r, -1, 1);
			l = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
		} while (l > 1 || l < 0.1);
		for (int k = 0; k < 3; k++)
			d[k] /= l;
		struct scene_hit a, b;
		assert_int_equal(scene_raycast(s, o, d, &a), 1);
		assert_true(a.reflectance >= 0.05 && a.reflectance <= 0.95);
		assert_true(a.dist >= 0.75 && a.dist < 6.0);
		struct scene_cull cull;
		scene_cull_cone(s, o, d, 0.01, &cull);
		assert_int_equal(scene_raycast_culled(s, &cull, o, d, &b), 1);
		assert_int_equal(a.surface, b.surface);
		assert_near(a.dist, b.dist, 0);
		assert_near(a.reflectance, b.reflectance, 0);
		agree++;
	}
	assert_int_equal(agree, 20000);
	scene_free(s);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_create_and_info),
		cmocka_unit_test(test_defaults),
		cmocka_unit_test(test_determinism),
		cmocka_unit_test(test_noise_model),
		cmocka_unit_test(test_confidence),
		cmocka_unit_test(test_lens_roundtrip),
		cmocka_unit_test(test_barrel_bends_straight_edges),
		cmocka_unit_test(test_backprojection_matches_truth),
		cmocka_unit_test(test_range_wrap),
		cmocka_unit_test(test_flying_pixels),
		cmocka_unit_test(test_saturation),
		cmocka_unit_test(test_amplitude_model),
		cmocka_unit_test(test_truth_pose),
		cmocka_unit_test(test_texture),
		cmocka_unit_test(test_scene_casts_agree),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

/* sim.c - the simulated SR4000: renders a procedural scene (sim/scene.h)
 * from the simulated turntable's true angle, with the artefacts that make
 * real time-of-flight data hard. It is the demo's camera and the ground
 * truth of every registration benchmark, so the model is written down here.
 *
 * Pose. The table turns about a unit axis a through the world origin:
 * vertical (world +y, down) tilted by axis_tilt_deg t, its upper end leaning
 * towards azimuth axis_tilt_azimuth_deg z (measured from +z towards +x, the
 * pan direction): a = (-sin t sin z, cos t, -sin t cos z). A growing angle
 * pans the camera to its right (right-handed about a, which points down).
 * The camera sits at the lever arm L from the axis, pitched down by p (a
 * rotation of -p about camera x) and rolled by r about its optical axis:
 *     T_world_cam(theta) = Rot(a, theta) * (Rx(-p) Rz(r), L)
 * and that pose is the frame's truth.
 *
 * Lens. The OpenCV model from [camera] (pinhole with the same fx..cy when
 * sim.distortion is off). Rays are cast on a grid at half-pixel steps, found
 * once by inverting the distortion: each pixel integrates the 3 x 3 samples
 * at its corners, edge midpoints and centre (offsets -1/2, 0, +1/2 px) with
 * the trapezoid weights w = (1 2 1) x (1 2 1) / 16 over its square
 * footprint; neighbouring pixels share their border samples, so a frame is
 * 353 x 289 rays, not 9 per pixel.
 *
 * Returns. Each sample i meeting a surface at radial distance d_i with
 * reflectance rho_i and incidence angle g_i returns
 *     a_i = gain * rho_i * cos(g_i) / d_i^2 * F_i,   F_i = cos^4(off-axis angle)
 * (F = 1 with sim.falloff off), gain = sim.amplitude_gain (white at 1 m).
 * The pixel sees the phasor P = sum w_i a_i exp(j 4 pi f d_i / c), as a
 * continuous-wave ToF pixel does: distance = arg(P) c / (4 pi f), modulo the
 * non-ambiguity range NAR = c / 2f when sim.wrap is on (otherwise unwrapped
 * next to the strongest sample), amplitude = |P|. Mixed depths at edges
 * give flying pixels; surfaces past NAR read at d - NAR. With
 * sim.flying_pixels off only the samples of the surface that sent the most
 * light are summed (no mixing, still an area average on that surface).
 *
 * Noise. Shot noise on the collected charge: P gets complex Gaussian noise
 * of sigma_n = K sqrt(I + B) per component, I = sum w_i a_i the signal and
 * B = gain / 20 the background (ambient and dark charge, the signal of white
 * at 4.5 m). The resulting distance noise is
 *     sigma_d(A) = noise_mm * (A_ref / A) * sqrt((A + B) / (A_ref + B)),
 * A_ref = gain / 1.3^2, i.e. sigma_d = noise_mm on white at 1.3 m, normal
 * incidence, image centre, at the configured modulation; K follows from
 * that. The amplitude noise is sigma_n (e.g. 0.5 % of A_ref). Noise is drawn
 * for every pixel from xoshiro256** seeded by (seed, frame number), so a
 * seed gives the same frames on every run.
 *
 * Saturation. When I exceeds 32767 (the largest amplitude the 15 bits
 * carry), the pixel is saturated: amplitude bit 15 set, depth 0,
 * confidence 0. White at normal incidence saturates closer than
 * sqrt(gain / 32767) m (0.61 m at the default gain). With sim.saturation
 * off the amplitude is clipped to 0x7FFF and the depth kept.
 *
 * Output. depth = measured distance * z of the pixel's centre ray, in mm
 * (z-depth), 0 for no return, saturation or > 65535 mm. confidence =
 * 0xFFFF / (1 + (sigma_d(A) / 5 cm)^2) of the reported amplitude A: near
 * 0xFFFF for a strong return, half at sigma_d = 5 cm (about A = 300 at
 * gain 20000, where the real camera's confidence map falls to half too). */
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "camera/camera_private.h"
#include "sim/lens.h"
#include "sim/rng.h"
#include "sim/scene.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/common/config_rows.h"
#include "tofmosaic/common/geom.h"
#include "tofmosaic/common/sim_rig.h"

static const char *scene_label(int i);

#define SIM_C 299792458.0          /* [m/s] */
#define SIM_NSUB 9                 /* samples per pixel: 3 x 3 */
#define SIM_REF_DIST 1.3           /* [m] where noise_mm holds */
#define SIM_BG_FRAC 0.05           /* background charge B = gain * this */
#define SIM_SAT_LEVEL 32767.0      /* charge at which a pixel saturates (amplitude units) */
#define SIM_CONF_SIGMA 0.05        /* [m] depth sigma at which confidence is one half */
#define SIM_TILE 16                /* pixels per side of a culling tile */
#define SIM_NONE UINT32_MAX        /* surface of a sample that met nothing */

/* One sample's return: amplitude, radial distance, surface (SIM_NONE: none). */
struct sim_ret {
	double a, d;
	uint32_t surf;
};

/* Samples (see "Lens" above) are (2W+1) x (2H+1), sample (i, j) at image
 * position (i/2 - 1/2, j/2 - 1/2); pixel (u, v) integrates i = 2u..2u+2,
 * j = 2v..2v+2. */
struct cam_sim {
	struct cam base;
	struct sim_rig *rig;
	struct scene *scene;
	int w, h, sw, sh;          /* pixels; samples */
	float *ray;                /* [sample][3] unit rays, camera frame */
	float *fall;               /* [sample] illumination falloff */
	double *cz;                /* [pixel] z of the centre ray: radial -> z-depth */
	int tiles_x, tiles_y;
	double (*tile_axis)[3];    /* [tile] mean ray, camera frame */
	double *tile_half;         /* [tile] half angle of the cone holding its samples [rad] */
	struct scene_cull *cull;   /* [tile] the frame's candidate primitives */
	struct sim_ret *ret;       /* [sample] the frame's returns */
	double mount_r[9], lever[3], axis[3];
	double gain, nar, k_phase; /* k_phase = 2 pi / NAR [rad/m] */
	double a_ref, bg, k_noise, noise_m;
	bool noise, flying, wrap, saturation;
	unsigned seed;
	uint64_t frames;           /* grabs so far: the noise stream's index */
};

/* sigma_d of the module comment [m] for a measured amplitude a */
static double sim_sigma(const struct cam_sim *cs, double a)
{
	if (!(a > 0))
		return INFINITY;
	return cs->noise_m * (cs->a_ref / a) * sqrt((a + cs->bg) / (cs->a_ref + cs->bg));
}

static uint16_t sim_confidence(const struct cam_sim *cs, double a)
{
	double q = sim_sigma(cs, a) / SIM_CONF_SIGMA;
	if (!isfinite(q))
		return 0;
	return (uint16_t)lround(65535.0 / (1.0 + q * q));
}

/* exp(j x) for the small phase differences inside a pixel, without libm */
static inline void sim_cis(double x, double *c, double *s)
{
	if (fabs(x) < 0.25) {
		double x2 = x * x;
		*c = 1.0 - x2 * (0.5 - x2 * (1.0 / 24.0 - x2 * (1.0 / 720.0)));
		*s = x * (1.0 - x2 * (1.0 / 6.0 - x2 * (1.0 / 120.0 - x2 * (1.0 / 5040.0))));
	} else {
		*c = cos(x);
		*s = sin(x);
	}
}

/* The true pose at table angle theta [rad]; r gets its rotation. */
static void sim_pose(const struct cam_sim *cs, double theta, struct tm_pose *out, double r[9])
{
	double ra[9];
	geom_axis_angle(cs->axis, theta, ra);
	geom_mat_mul(ra, cs->mount_r, r);
	geom_mat_vec(ra, cs->lever, out->t);
	geom_mat_to_quat(r, out->q);
}

static int sim_tile_of(const struct cam_sim *cs, int i, int j)
{
	int u = i / 2 < cs->w ? i / 2 : cs->w - 1, v = j / 2 < cs->h ? j / 2 : cs->h - 1;
	return (v / SIM_TILE) * cs->tiles_x + u / SIM_TILE;
}

/* Casts sample s against the candidates of its tile. */
static void sim_cast(const struct cam_sim *cs, size_t s, const struct scene_cull *cull, const double r[9],
		     const double o[3], struct sim_ret *out)
{
	const float *ray = &cs->ray[s * 3];
	double dir[3];
	for (int k = 0; k < 3; k++)
		dir[k] = r[3 * k] * ray[0] + r[3 * k + 1] * ray[1] + r[3 * k + 2] * ray[2];
	struct scene_hit hit;
	if (!scene_raycast_culled(cs->scene, cull, o, dir, &hit)) {
		*out = (struct sim_ret){ .a = 0, .d = 0, .surf = SIM_NONE };
		return;
	}
	double cosi = fabs(hit.normal[0] * dir[0] + hit.normal[1] * dir[1] + hit.normal[2] * dir[2]);
	out->a = cs->gain * hit.reflectance * cosi / (hit.dist * hit.dist) * cs->fall[s];
	out->d = hit.dist;
	out->surf = hit.surface;
}

/* All returns of the frame. Each culling tile first gathers the few
 * primitives its cone of rays can meet. */
static void sim_cast_all(struct cam_sim *cs, const double r[9], const double o[3])
{
	for (int t = 0; t < cs->tiles_x * cs->tiles_y; t++) {
		double axis[3];
		geom_mat_vec(r, cs->tile_axis[t], axis);
		scene_cull_cone(cs->scene, o, axis, cs->tile_half[t], &cs->cull[t]);
	}
	for (int j = 0; j < cs->sh; j++)
		for (int i = 0; i < cs->sw; i++) {
			size_t s = (size_t)j * (size_t)cs->sw + (size_t)i;
			sim_cast(cs, s, &cs->cull[sim_tile_of(cs, i, j)], r, o, &cs->ret[s]);
		}
}

/* The 3 x 3 samples of pixel (u, v) with their weights. */
struct sim_px {
	struct sim_ret s[SIM_NSUB];
	double w[SIM_NSUB];
};

static void sim_pixel_samples(const struct cam_sim *cs, int u, int v, struct sim_px *px)
{
	static const double w1[3] = { 0.25, 0.5, 0.25 };
	for (int dj = 0; dj < 3; dj++)
		for (int di = 0; di < 3; di++) {
			size_t s = (size_t)(2 * v + dj) * (size_t)cs->sw + (size_t)(2 * u + di);
			px->s[dj * 3 + di] = cs->ret[s];
			px->w[dj * 3 + di] = w1[di] * w1[dj];
		}
}

static void sim_render(struct cam_sim *cs, const double r[9], const double o[3], struct tm_frame *out)
{
	sim_cast_all(cs, r, o);
	struct rng rng;
	rng_seed(&rng, cs->seed, cs->frames);
	for (int v = 0; v < cs->h; v++) {
		for (int u = 0; u < cs->w; u++) {
			size_t p = (size_t)v * (size_t)cs->w + (size_t)u;
			double g0 = 0, g1 = 0;
			if (cs->noise)    /* drawn for every pixel: the stream never depends on the scene */
				rng_gauss2(&rng, &g0, &g1);
			struct sim_px px;
			sim_pixel_samples(cs, u, v, &px);
			double a[SIM_NSUB], charge = 0;
			int ref = -1;
			for (int i = 0; i < SIM_NSUB; i++) {
				a[i] = px.w[i] * px.s[i].a;
				charge += a[i];
				if (a[i] > 0 && (ref < 0 || a[i] > a[ref]))
					ref = i;
			}
			double sn = cs->noise ? cs->k_noise * sqrt(charge + cs->bg) : 0.0;
			if (ref < 0) {
				double amp = sn * sqrt(g0 * g0 + g1 * g1);
				out->amplitude[p] = (uint16_t)(amp < 32767.0 ? lround(amp) : 0x7fff);
				out->depth[p] = 0;
				out->confidence[p] = 0;
				continue;
			}
			if (!cs->flying) {
				/* the dominant return: the one surface that sent the most light */
				double best = -1;
				uint32_t keep = px.s[ref].surf;
				for (int i = 0; i < SIM_NSUB; i++) {
					if (a[i] <= 0)
						continue;
					double tot = 0;
					for (int k = 0; k < SIM_NSUB; k++)
						if (px.s[k].surf == px.s[i].surf)
							tot += a[k];
					if (tot > best) {
						best = tot;
						keep = px.s[i].surf;
					}
				}
				ref = -1;
				for (int i = 0; i < SIM_NSUB; i++) {
					if (px.s[i].surf != keep)
						a[i] = 0;
					else if (ref < 0 || a[i] > a[ref])
						ref = i;
				}
			}
			/* the phasor, relative to the strongest sample */
			double re = 0, im = 0, dref = px.s[ref].d;
			for (int i = 0; i < SIM_NSUB; i++) {
				if (a[i] <= 0)
					continue;
				double c, s;
				sim_cis(cs->k_phase * (px.s[i].d - dref), &c, &s);
				re += a[i] * c;
				im += a[i] * s;
			}
			re += sn * g0;
			im += sn * g1;
			double amp = sqrt(re * re + im * im);
			double dist = dref + atan2(im, re) / cs->k_phase;
			if (cs->wrap) {
				dist = fmod(dist, cs->nar);
				if (dist < 0)
					dist += cs->nar;
			}
			double zmm = dist * cs->cz[p] * 1000.0;
			out->amplitude[p] = (uint16_t)(amp < 32767.0 ? lround(amp) : 0x7fff);
			/* a wrapped far surface comes back near: no data, as the real
			 * camera's backend and the importer say (TM_MIN_DEPTH_M) */
			out->depth[p] = zmm >= TM_MIN_DEPTH_M * 1000.0 && zmm < 65535.5 ? (uint16_t)lround(zmm) : 0;
			/* from the amplitude as reported, as a camera would */
			out->confidence[p] = out->depth[p] ? sim_confidence(cs, out->amplitude[p]) : 0;
			if (cs->saturation && charge > SIM_SAT_LEVEL) {
				out->amplitude[p] |= TM_AMP_SATURATED;
				out->depth[p] = 0;
				out->confidence[p] = 0;
			}
		}
	}
}

static int sim_grab(struct cam *c, struct tm_frame *out)
{
	struct cam_sim *cs = container_of(c, struct cam_sim, base);
	if (out->width != cs->w || out->height != cs->h || !out->confidence)
		return -EINVAL;
	int64_t utime = clock_utime();
	double theta = cs->rig ? TM_DEG2RAD(sim_rig_angle(cs->rig)) : 0.0;
	double r[9];
	struct tm_pose pose;
	sim_pose(cs, theta, &pose, r);
	sim_render(cs, r, pose.t, out);
	cs->frames++;
	out->utime = utime;
	out->has_truth = true;
	out->truth = pose;
	return 0;
}

static void sim_destroy(struct cam *c)
{
	struct cam_sim *cs = container_of(c, struct cam_sim, base);
	scene_free(cs->scene);
	free(cs->ray);
	free(cs->fall);
	free(cs->cz);
	free(cs->tile_axis);
	free(cs->tile_half);
	free(cs->cull);
	free(cs->ret);
	free(cs);
}

/* The ray of every sample, through the inverse of the lens, and the cone
 * of every culling tile. */
static int sim_make_rays(struct cam_sim *cs, const struct tm_intrinsics *lens, bool falloff,
			 char *err, size_t errlen)
{
	for (int j = 0; j < cs->sh; j++) {
		for (int i = 0; i < cs->sw; i++) {
			size_t s = (size_t)j * (size_t)cs->sw + (size_t)i;
			double x = 0.5 * i - 0.5, y = 0.5 * j - 0.5, ray[3];
			if (lens_unproject(lens, x, y, ray) < 0) {
				snprintf(err, errlen, "camera sim: the lens model (k1 %g, k2 %g, p1 %g, "
					 "p2 %g, k3 %g) does not invert at pixel (%.1f, %.1f)",
					 lens->dist[0], lens->dist[1], lens->dist[2], lens->dist[3],
					 lens->dist[4], x, y);
				return -EINVAL;
			}
			for (int k = 0; k < 3; k++)
				cs->ray[s * 3 + (size_t)k] = (float)ray[k];
			double z2 = ray[2] * ray[2];
			cs->fall[s] = falloff ? (float)(z2 * z2) : 1.0f;
			if ((i & 1) && (j & 1))
				cs->cz[(size_t)(j / 2) * (size_t)cs->w + (size_t)(i / 2)] = ray[2];
			double *ax = cs->tile_axis[sim_tile_of(cs, i, j)];
			for (int k = 0; k < 3; k++)
				ax[k] += ray[k];
		}
	}
	for (int t = 0; t < cs->tiles_x * cs->tiles_y; t++) {
		double *ax = cs->tile_axis[t];
		double l = sqrt(ax[0] * ax[0] + ax[1] * ax[1] + ax[2] * ax[2]);
		for (int k = 0; k < 3; k++)
			ax[k] /= l;
	}
	for (int j = 0; j < cs->sh; j++) {
		for (int i = 0; i < cs->sw; i++) {
			int t = sim_tile_of(cs, i, j);
			const float *ray = &cs->ray[((size_t)j * (size_t)cs->sw + (size_t)i) * 3];
			const double *ax = cs->tile_axis[t];
			double c = ax[0] * ray[0] + ax[1] * ray[1] + ax[2] * ray[2];
			double a = acos(c > 1.0 ? 1.0 : c);
			if (a > cs->tile_half[t])
				cs->tile_half[t] = a;
		}
	}
	for (int t = 0; t < cs->tiles_x * cs->tiles_y; t++)
		cs->tile_half[t] += 1e-3;   /* float rays, rotation rounding */
	return 0;
}

static struct cam *sim_create(const struct tm_config *cfg, struct sim_rig *rig, char *err, size_t errlen)
{
	const char *why = NULL;
	if (!(cfg->camera.fx > 0) || !(cfg->camera.fy > 0))
		why = "focal lengths must be positive";
	else if (!(cfg->camera.modulation_mhz > 0))
		why = "the modulation frequency must be positive";
	else if (!(cfg->sim.amplitude_gain > 0))
		why = "sim.amplitude_gain must be positive";
	else if (!(cfg->sim.noise_mm >= 0))
		why = "sim.noise_mm must not be negative";
	if (why) {
		snprintf(err, errlen, "camera sim: %s", why);
		errno = EINVAL;
		return NULL;
	}

	struct cam_sim *cs = calloc(1, sizeof(*cs));
	if (!cs)
		goto nomem;
	cs->w = TM_SR4K_WIDTH;
	cs->h = TM_SR4K_HEIGHT;
	cs->sw = 2 * cs->w + 1;
	cs->sh = 2 * cs->h + 1;
	size_t n = (size_t)cs->w * (size_t)cs->h, ns = (size_t)cs->sw * (size_t)cs->sh;
	cs->ray = malloc(ns * 3 * sizeof(float));
	cs->fall = malloc(ns * sizeof(float));
	cs->cz = malloc(n * sizeof(double));
	cs->ret = malloc(ns * sizeof(*cs->ret));
	cs->tiles_x = (cs->w + SIM_TILE - 1) / SIM_TILE;
	cs->tiles_y = (cs->h + SIM_TILE - 1) / SIM_TILE;
	size_t ntiles = (size_t)cs->tiles_x * (size_t)cs->tiles_y;
	cs->tile_axis = calloc(ntiles, sizeof(*cs->tile_axis));
	cs->tile_half = calloc(ntiles, sizeof(*cs->tile_half));
	cs->cull = calloc(ntiles, sizeof(*cs->cull));
	if (!cs->ray || !cs->fall || !cs->cz || !cs->ret || !cs->tile_axis || !cs->tile_half || !cs->cull)
		goto nomem;
	cs->scene = scene_create(scene_label(cfg->sim.scene), cfg->sim.seed);
	if (!cs->scene) {
		if (errno == EINVAL) {
			snprintf(err, errlen, "camera sim: unknown scene %d (room, lowtex or wall)",
				 cfg->sim.scene);
			sim_destroy(&cs->base);
			errno = EINVAL;
			return NULL;
		}
		goto nomem;
	}

	struct tm_intrinsics *in = &cs->base.info.intr;
	*in = (struct tm_intrinsics){ .width = cs->w, .height = cs->h, .fx = cfg->camera.fx,
				      .fy = cfg->camera.fy, .cx = cfg->camera.cx, .cy = cfg->camera.cy };
	if (cfg->sim.distortion) {
		in->dist[0] = cfg->camera.k1;
		in->dist[1] = cfg->camera.k2;
		in->dist[2] = cfg->camera.p1;
		in->dist[3] = cfg->camera.p2;
		in->dist[4] = cfg->camera.k3;
	}
	if (sim_make_rays(cs, in, cfg->sim.falloff, err, errlen) < 0) {
		sim_destroy(&cs->base);
		errno = EINVAL;
		return NULL;
	}

	double tilt = TM_DEG2RAD(cfg->sim.axis_tilt_deg), az = TM_DEG2RAD(cfg->sim.axis_tilt_azimuth_deg);
	cs->axis[0] = -sin(tilt) * sin(az);
	cs->axis[1] = cos(tilt);
	cs->axis[2] = -sin(tilt) * cos(az);
	double rp[9], rr[9];
	geom_axis_angle((const double[3]){ 1, 0, 0 }, -TM_DEG2RAD(cfg->sim.pitch_deg), rp);
	geom_axis_angle((const double[3]){ 0, 0, 1 }, TM_DEG2RAD(cfg->sim.roll_deg), rr);
	geom_mat_mul(rp, rr, cs->mount_r);
	cs->lever[0] = cfg->sim.lever_x;
	cs->lever[1] = cfg->sim.lever_y;
	cs->lever[2] = cfg->sim.lever_z;

	cs->rig = rig;
	cs->seed = cfg->sim.seed;
	cs->gain = cfg->sim.amplitude_gain;
	cs->nar = SIM_C / (2.0 * cfg->camera.modulation_mhz * 1e6);
	cs->k_phase = 2.0 * M_PI / cs->nar;
	cs->a_ref = cs->gain / (SIM_REF_DIST * SIM_REF_DIST);
	cs->bg = SIM_BG_FRAC * cs->gain;
	cs->noise_m = cfg->sim.noise_mm * 1e-3;
	cs->k_noise = cs->noise_m * cs->k_phase * cs->a_ref / sqrt(cs->a_ref + cs->bg);
	cs->noise = cfg->sim.noise && cfg->sim.noise_mm > 0;
	cs->flying = cfg->sim.flying_pixels;
	cs->wrap = cfg->sim.wrap;
	cs->saturation = cfg->sim.saturation;

	struct cam_info *info = &cs->base.info;
	snprintf(info->model, sizeof(info->model), "SR4000 (simulated)");
	snprintf(info->serial, sizeof(info->serial), "SIM-%u", cfg->sim.seed);
	snprintf(info->device, sizeof(info->device), "sim:%s", scene_label(cfg->sim.scene));
	info->frame_period_s = 1.0 / 54.0;
	return &cs->base;

nomem:
	if (cs)
		sim_destroy(&cs->base);
	snprintf(err, errlen, "camera sim: out of memory");
	errno = ENOMEM;
	return NULL;
}

/* [sim]: the simulated camera's scene, rig and sensor; the simulated
 * turntable moves the same rig. */
static const char *scene_label(int i)
{
	const char *const *names = scene_names();
	for (int n = 0; names[n]; n++)
		if (n == i)
			return names[n];
	return NULL;
}

static const struct cfg_key sim_keys[] = {
	K_UINT(sim, seed, "1", 0, UINT_MAX, RESTART, "Seed of the simulator's random numbers"),
	K_ENUM(sim, scene, "room", scene_label, RESTART, "Simulated scene (lowtex: little texture)"),
	K_DBL(sim, lever_x, "0.02", -1, 1, RESTART,
	      "Camera centre from the axis at angle 0, x [m], turntable frame"),
	K_DBL(sim, lever_y, "0", -1, 1, RESTART,
	      "Camera centre from the axis at angle 0, y [m], turntable frame"),
	K_DBL(sim, lever_z, "0.05", -1, 1, RESTART,
	      "Camera centre from the axis at angle 0, z [m], turntable frame"),
	K_DBL(sim, axis_tilt_deg, "1", 0, 30, RESTART, "Tilt of the rotation axis from vertical [deg]"),
	K_DBL(sim, axis_tilt_azimuth_deg, "30", -360, 360, RESTART,
	      "Direction of that tilt about the vertical [deg]"),
	K_DBL(sim, pitch_deg, "3", -90, 90, RESTART, "Camera pitched down (+) about its x axis [deg]"),
	K_DBL(sim, roll_deg, "0.5", -45, 45, RESTART, "Camera roll about its optical axis [deg]"),
	K_DBL(sim, noise_mm, "4", 0, 100, RESTART,
	      "Depth sigma on white at 1.3 m, image centre, normal incidence [mm]"),
	K_BOOL(sim, noise, "true", RESTART, "Add depth noise"),
	K_BOOL(sim, flying_pixels, "true", RESTART, "Add flying pixels at depth edges"),
	K_BOOL(sim, wrap, "true", RESTART, "Wrap distances beyond the non-ambiguity range"),
	K_BOOL(sim, saturation, "true", RESTART, "Saturate the amplitude of near bright surfaces"),
	K_BOOL(sim, distortion, "true", RESTART, "Render through the lens distortion of [camera]"),
	K_BOOL(sim, falloff, "true", RESTART, "The illumination dims towards the image corners (cos^4 of the off-axis angle)"),
	K_DBL(sim, amplitude_gain, "20000", 1, 60000, RESTART,
	      "Raw amplitude of white at 1 m, normal incidence, image centre [counts]"),
	{ 0 }
};

const struct cam_ops cam_sim_ops = {
	.keys = sim_keys,
	.name = "sim",
	.caps = CAM_CAP_USES_RIG,
	.create = sim_create,
	.grab = sim_grab,
	.destroy = sim_destroy,
};

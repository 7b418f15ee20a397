/* bench_mosaic - the mosaic's figures on simulated scans (ARCHITECTURE.md's
 * targets: speed on one thread, point-to-surface RMS below one frame's).
 *
 *   bench_mosaic [--stops N] [--step DEG] [--projection P] [--repeat K]
 *                [--exposure-jitter J] [--no-exposure]
 *                [--set SECTION.KEY=VALUE]... [--save DIR] [--quiet]
 *
 * The scan is rendered in this process by the simulated SR4000 of the
 * daemon's config (defaults, then each --set), with the table exactly at
 * k * step: every frame then carries its true pose in the simulator's world
 * (the turntable frame at angle 0), which ground_truth.txt does not have for
 * frame 0 (it is relative to frame 0). The mosaic is built from the true
 * poses relative to frame 0, as `tofmosaic mosaic --poses ground_truth.txt`
 * would, K times; the median wall time is reported.
 *
 * Truth. Each valid mosaic pixel's ray goes from the mosaic centre into the
 * world (frame 0's true pose) and scene_raycast() gives the true range along
 * it; error = mosaic range - true range (along the ray; "normal" is the same
 * times |cos| of the incidence: the distance to the true surface's tangent
 * plane). For one raw frame the same: each valid pixel's ray (through the
 * lens) from the camera centre, measured range = z-depth / z of the ray.
 * "all" is every valid pixel; "in" leaves out the pixels more than 10 cm off
 * (range wrap, flying pixels, edges) and says how many those were.
 *
 * Coverage: valid pixels of the mosaic, and of the pixels whose true surface
 * point some frame saw (inside its image), those that have a range.
 * Surfaces farther than the modulation's non-ambiguity range (5 m at
 * 30 MHz) from the camera that saw them come back wrapped (d - 5 m): those
 * pixels are counted apart and left out of every RMS, frame and mosaic alike.
 * Seams: neighbouring valid pixels between which some frame's image border
 * passes (the sets of frames whose image holds their true points differ)
 * against all other neighbours: RMS of the difference of their errors, pairs
 * across a true depth step (> 5 cm) or differing by > 20 cm (an edge pixel)
 * left out. A seam step shows as seam RMS above the interior RMS.
 *
 * Amplitude. The simulated camera has one exposure for every frame; a real
 * SR4000 on auto-exposure changes its integration time from stop to stop.
 * --exposure-jitter J scales frame k's amplitudes by a known gain between
 * 1 - J and 1 + J (what clips at 0x7fff becomes saturated, as on the
 * camera); the estimated gains are then compared with the true ones
 * relative to frame 0 ("gain error"). The amplitude seam step: each mosaic
 * pixel's amplitude against the simulator's (gain x reflectance x cos of
 * incidence / range^2, falloff left out as the mosaic leaves it out), as
 * e = ln(mosaic / true), so that texture cancels; per column the median of
 * e (noise cancels), and the RMS and maximum of its change over 20 columns
 * (the feather's width and a little, either side of each column): the
 * frames' borders run down the columns of a turntable's mosaic, and an
 * exposure step between two frames shows there. --no-exposure turns the
 * gain estimation off, for the before and after. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "sim/lens.h"
#include "sim/scene.h"
#include "store/mosaic_private.h"
#include "stats.h"
#include "tofmosaic/camera/camera.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/common/geom.h"
#include "tofmosaic/vision/mosaic.h"
#include "tofmosaic/common/sim_rig.h"
#include "tofmosaic/store/mosaic_io.h"
#include "tofmosaic/store/store.h"

#define AMP_STEP_COLS 10   /* the feather (8 camera pixels) and a little */

struct stats {
	double ss, ss_n, ss_in, sabs;
	long n, n_in;
};

static void stat_add(struct stats *s, double e, double cosi)
{
	s->ss += e * e;
	s->ss_n += e * e * cosi * cosi;
	s->n++;
	if (fabs(e) < 0.10) {
		s->ss_in += e * e;
		s->n_in++;
	}
}

static double rms(double ss, long n)
{
	return n ? sqrt(ss / (double)n) : NAN;
}

static int set_key(struct tm_config *cfg, const char *arg)
{
	char buf[256], err[256];
	snprintf(buf, sizeof(buf), "%s", arg);
	char *dot = strchr(buf, '.'), *eq = strchr(buf, '=');
	if (!dot || !eq || eq < dot) {
		fprintf(stderr, "bench_mosaic: --set %s: expected SECTION.KEY=VALUE\n", arg);
		return -1;
	}
	*dot = *eq = '\0';
	if (cfg_set(cfg, buf, dot + 1, eq + 1, err, sizeof(err)) < 0) {
		fprintf(stderr, "bench_mosaic: --set %s: %s\n", arg, err);
		return -1;
	}
	return 0;
}

int main(int argc, char **argv)
{
	struct tm_config cfg;
	cfg_defaults(&cfg);
	int stops = 8, repeat = 15;
	double step = 10, jitter = 0;
	bool quiet = false;
	const char *dump = NULL, *save = NULL;
	struct mosaic_params p;
	mosaic_params_default(&p);
	for (int i = 1; i < argc; i++) {
		if (strcmp(argv[i], "--stops") == 0 && i + 1 < argc)
			stops = atoi(argv[++i]);
		else if (strcmp(argv[i], "--step") == 0 && i + 1 < argc)
			step = atof(argv[++i]);
		else if (strcmp(argv[i], "--repeat") == 0 && i + 1 < argc)
			repeat = atoi(argv[++i]);
		else if (strcmp(argv[i], "--exposure-jitter") == 0 && i + 1 < argc)
			jitter = atof(argv[++i]);
		else if (strcmp(argv[i], "--no-exposure") == 0)
			p.exposure = false;
		else if (strcmp(argv[i], "--projection") == 0 && i + 1 < argc) {
			if (mosaic_projection_parse(argv[++i], &p.projection) < 0) {
				fprintf(stderr, "bench_mosaic: unknown projection %s\n", argv[i]);
				return 2;
			}
		} else if (strcmp(argv[i], "--set") == 0 && i + 1 < argc) {
			if (set_key(&cfg, argv[++i]) < 0)
				return 2;
		} else if (strcmp(argv[i], "--save") == 0 && i + 1 < argc)
			save = argv[++i];
		else if (strcmp(argv[i], "--dump") == 0 && i + 1 < argc)
			dump = argv[++i];
		else if (strcmp(argv[i], "--quiet") == 0)
			quiet = true;
		else {
			fprintf(stderr, "usage: bench_mosaic [--stops N] [--step DEG] [--projection P] [--repeat K] "
					"[--exposure-jitter J] [--no-exposure] [--set SECTION.KEY=VALUE]... [--quiet]\n");
			return 2;
		}
	}
	if (stops < 1 || stops > 360 || repeat < 1 || !(jitter >= 0 && jitter < 0.9)) {
		fprintf(stderr, "bench_mosaic: --stops 1..360, --repeat >= 1, --exposure-jitter 0..0.9\n");
		return 2;
	}
	if (cfg_set(&cfg, "camera", "backend", "sim", NULL, 0) < 0)
		abort();
	char err[512];
	struct sim_rig *rig = sim_rig_new();
	struct cam *cam = rig ? cam_create(&cfg, rig, err, sizeof(err)) : NULL;
	struct scene *sc = scene_create(cfg_label(&cfg, "sim", "scene"), cfg.sim.seed);
	if (!cam || !sc) {
		fprintf(stderr, "bench_mosaic: %s\n", cam ? "scene" : err);
		return 1;
	}
	const struct tm_intrinsics *intr = &cam_get_info(cam)->intr;
	struct tm_frame **f = calloc((size_t)stops, sizeof(*f));
	struct mosaic_input *in = calloc((size_t)stops, sizeof(*in));
	struct tm_pose inv0;
	double *gtrue = calloc((size_t)stops, sizeof(double));
	for (int k = 0; k < stops; k++) {
		f[k] = tm_frame_new(intr->width, intr->height, true);
		sim_rig_set_angle(rig, k * step);
		if (!f[k] || cam_grab(cam, f[k]) < 0) {
			fprintf(stderr, "bench_mosaic: grab %d failed\n", k);
			return 1;
		}
		/* a fixed, uneven sequence of exposures in [1 - J, 1 + J] */
		gtrue[k] = 1.0 + jitter * ((double)((k * 7 + 3) % 11) / 5.0 - 1.0);
		if (jitter > 0) {
			size_t npx = (size_t)intr->width * (size_t)intr->height;
			for (size_t i = 0; i < npx; i++) {
				uint16_t a = f[k]->amplitude[i];
				if (a & TM_AMP_SATURATED)
					continue;
				double s = a * gtrue[k];
				f[k]->amplitude[i] = s >= 0x7fff ? (uint16_t)(0x7fff | TM_AMP_SATURATED) : (uint16_t)lround(s);
			}
		}
		f[k]->index = (uint32_t)k;
		f[k]->has_angle = true;
		f[k]->angle_deg = k * step;
		if (k == 0)
			geom_pose_inverse(&f[0]->truth, &inv0);
		in[k].frame = f[k];
		geom_pose_compose(&inv0, &f[k]->truth, &in[k].pose);
	}

	double *ms = calloc((size_t)repeat, sizeof(double)), *cpu = calloc((size_t)repeat, sizeof(double));
	struct mosaic *m = NULL;
	for (int r = 0; r < repeat; r++) {
		mosaic_free(m);
		m = NULL;
		struct timespec c0, c1;
		clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c0);
		if (mosaic_build(intr, in, stops, &p, &m, err, sizeof(err)) < 0) {
			fprintf(stderr, "bench_mosaic: %s\n", err);
			return 1;
		}
		clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c1);
		ms[r] = m->ms;
		cpu[r] = (double)(c1.tv_sec - c0.tv_sec) * 1e3 + (double)(c1.tv_nsec - c0.tv_nsec) * 1e-6;
	}
	/* --save DIR: the mosaic's files written into DIR as the daemon writes
	 * them (fsync on), and the preview alone, each the median wall time of
	 * --repeat runs: what "the mosaic's files" cost apart from the scan */
	if (save) {
		double *w = calloc((size_t)repeat, sizeof(double)), *pv = calloc((size_t)repeat, sizeof(double));
		const struct mosaic_save_info info = { .scan_id = "bench", .do_fsync = true };
		for (int r = 0; r < repeat; r++) {
			struct timespec t0, t1, t2;
			clock_gettime(CLOCK_MONOTONIC, &t0);
			if (mosaic_save(save, m, &info, err, sizeof(err)) < 0) {
				fprintf(stderr, "bench_mosaic: --save: %s\n", err);
				return 1;
			}
			clock_gettime(CLOCK_MONOTONIC, &t1);
			void *png = NULL;
			size_t len = 0;
			(void)mosaic_preview_png(m, "bench", &png, &len);
			clock_gettime(CLOCK_MONOTONIC, &t2);
			free(png);
			w[r] = (double)(t1.tv_sec - t0.tv_sec) * 1e3 + (double)(t1.tv_nsec - t0.tv_nsec) * 1e-6;
			pv[r] = (double)(t2.tv_sec - t1.tv_sec) * 1e3 + (double)(t2.tv_nsec - t1.tv_nsec) * 1e-6;
		}
		qsort(w, (size_t)repeat, sizeof(double), stats_cmp_double);
		qsort(pv, (size_t)repeat, sizeof(double), stats_cmp_double);
		printf("files: %.2f ms to write the mosaic's files, fsync on (median of %d; min %.2f); the preview alone "
		       "%.2f ms (min %.2f)\n", w[repeat / 2], repeat, w[0], pv[repeat / 2], pv[0]);
		free(w);
		free(pv);
	}
	/* the first build also makes the lens table and faults in the scratch
	 * that later ones reuse: a daemon's first scan pays it */
	const double cpu_first = cpu[0];
	qsort(ms, (size_t)repeat, sizeof(double), stats_cmp_double);
	qsort(cpu, (size_t)repeat, sizeof(double), stats_cmp_double);
	const struct mosaic_geom *g = &m->g;
	const int W = g->width, H = g->height;
	const size_t np = (size_t)W * (size_t)H;

	/* the mosaic against the truth */
	double R0[9], cw[3];
	geom_quat_to_mat(f[0]->truth.q, R0);
	geom_pose_apply(&f[0]->truth, g->centre, cw);
	double *err_px = malloc(np * sizeof(double)), *tru = malloc(np * sizeof(double));
	double *lamp = malloc(np * sizeof(double));   /* ln(mosaic amplitude / the true one) */
	uint64_t *foot = calloc(np, sizeof(uint64_t));
	struct stats sm = { 0 };
	long seen = 0, seen_valid = 0, beyond_m = 0, beyond_f = 0;
	/* surfaces past the non-ambiguity range come back wrapped by the sensor:
	 * reported apart, not mixed into the noise */
	const double nar = 299792458.0 / (2.0 * cfg.camera.modulation_mhz * 1e6);
	for (int v = 0; v < H; v++)
		for (int u = 0; u < W; u++) {
			size_t i = (size_t)v * (size_t)W + (size_t)u;
			err_px[i] = NAN;
			tru[i] = NAN;
			lamp[i] = NAN;
			double d[3], dw[3];
			mosaic_pixel_ray(g, u, v, d);
			geom_mat_vec(R0, d, dw);
			struct scene_hit hit;
			if (!scene_raycast(sc, cw, dw, &hit))
				continue;
			tru[i] = hit.dist;
			/* which frames saw this surface point (inside their image)? */
			bool s = false, far = false;
			for (int k = 0; k < stops; k++) {
				struct tm_pose ik;
				double pc[3], uv[2];
				geom_pose_inverse(&f[k]->truth, &ik);
				geom_pose_apply(&ik, hit.point, pc);
				if (pc[2] <= 0.05)
					continue;
				lens_project(intr, pc, uv);
				if (uv[0] >= -0.5 && uv[0] <= intr->width - 0.5 && uv[1] >= -0.5 && uv[1] <= intr->height - 0.5) {
					s = true;
					foot[i] |= (uint64_t)1 << (k % 64);
					far = far || sqrt(pc[0] * pc[0] + pc[1] * pc[1] + pc[2] * pc[2]) > nar;
				}
			}
			seen += s;
			if (!(m->range[i] > 0))
				continue;
			seen_valid += s;
			if (far) {
				beyond_m++;
				continue;
			}
			double e = m->range[i] - hit.dist;
			err_px[i] = e;
			double cosi = fabs(hit.normal[0] * dw[0] + hit.normal[1] * dw[1] + hit.normal[2] * dw[2]);
			/* the simulator's amplitude without falloff, seen from the
			 * mosaic centre (the cameras are a lever arm off it: a smooth
			 * difference, which neighbour pairs cancel) */
			double at = cfg.sim.amplitude_gain * hit.reflectance * cosi / (hit.dist * hit.dist);
			if (m->amplitude[i] > 0 && at > 0)
				lamp[i] = log(m->amplitude[i] / at);
			stat_add(&sm, e, cosi);
		}
	/* single raw frames against the truth: frame 0, and all frames pooled */
	struct stats s0 = { 0 }, sa = { 0 };
	for (int k = 0; k < stops; k++) {
		double Rk[9];
		geom_quat_to_mat(f[k]->truth.q, Rk);
		for (int y = 0; y < intr->height; y++)
			for (int x = 0; x < intr->width; x++) {
				size_t i = (size_t)y * (size_t)intr->width + (size_t)x;
				uint16_t dmm = f[k]->depth[i];
				if (!dmm || f[k]->confidence[i] < p.min_confidence)
					continue;
				double ray[3], dw[3];
				if (lens_unproject(intr, x, y, ray) < 0)
					continue;
				geom_mat_vec(Rk, ray, dw);
				struct scene_hit hit;
				if (!scene_raycast(sc, f[k]->truth.t, dw, &hit))
					continue;
				if (hit.dist > nar) {
					beyond_f++;
					continue;
				}
				double e = dmm * 1e-3 / ray[2] - hit.dist;
				double cosi = fabs(hit.normal[0] * dw[0] + hit.normal[1] * dw[1] + hit.normal[2] * dw[2]);
				if (k == 0)
					stat_add(&s0, e, cosi);
				stat_add(&sa, e, cosi);
			}
	}
	/* seams */
	double ss_seam = 0, ss_int = 0;
	long n_seam = 0, n_int = 0;
	for (int v = 0; v < H; v++)
		for (int u = 0; u < W; u++) {
			size_t i = (size_t)v * (size_t)W + (size_t)u;
			if (isnan(err_px[i]))
				continue;
			size_t nb[2];
			int nn = 0;
			if (u + 1 < W || g->full_turn)
				nb[nn++] = (size_t)v * (size_t)W + (size_t)((u + 1) % W);
			if (v + 1 < H)
				nb[nn++] = i + (size_t)W;
			for (int k = 0; k < nn; k++) {
				size_t j = nb[k];
				if (isnan(err_px[j]) || fabs(tru[i] - tru[j]) > 0.05)
					continue;
				double dd = err_px[i] - err_px[j];
				if (fabs(dd) > 0.2)
					continue;   /* an edge pixel, not a seam */
				/* a frame's image border passes between the two */
				bool seam = foot[i] != foot[j];
				if (seam) {
					ss_seam += dd * dd;
					n_seam++;
				} else {
					ss_int += dd * dd;
					n_int++;
				}

			}
		}

	if (dump) {
		/* |error| as grey, 0 .. 20 mm; no data black */
		uint16_t *px = calloc(np, sizeof(uint16_t));
		for (size_t i = 0; i < np; i++)
			px[i] = isnan(err_px[i]) ? 0 : (uint16_t)fmin(65535, 8000 + fabs(err_px[i]) / 0.02 * 57535);
		void *buf;
		size_t len;
		if (png16_encode(px, W, H, &buf, &len) == 0) {
			store_write_atomic(dump, buf, len, false);
			free(buf);
		}
		free(px);
	}
	double med = ms[repeat / 2];
	printf("scan: %d x %.1f deg, scene %s seed %u, %s %dx%d%s, %d of %d frames, axis from %s\n", stops, step,
	       cfg_label(&cfg, "sim", "scene"), cfg.sim.seed, mosaic_projection_name(g->projection), W, H,
	       g->full_turn ? " (full turn)" : "", m->frames_used, m->nframes, mosaic_axis_source_name(m->axis_source));
	printf("time: %.2f ms per mosaic, thread CPU time (median of %d; min %.2f; the first %.2f); wall %.2f ms (min %.2f)\n",
	       cpu[repeat / 2], repeat, cpu[0], cpu_first, med, ms[0]);
	printf("coverage: %.1f %% of the mosaic, %.1f %% of what the frames saw (%ld of %ld pixels empty)\n",
	       100.0 * (double)m->valid / (double)np, seen ? 100.0 * (double)seen_valid / (double)seen : 0.0,
	       seen - seen_valid, seen);
	printf("past the %.2f m non-ambiguity range (wrapped by the sensor, left out): %ld mosaic pixels, %ld frame pixels\n",
	       nar, beyond_m, beyond_f);
	printf("rms mosaic:  all %.2f mm (normal %.2f mm), in %.2f mm, %.2f %% of %ld pixels beyond 10 cm\n",
	       1e3 * rms(sm.ss, sm.n), 1e3 * rms(sm.ss_n, sm.n), 1e3 * rms(sm.ss_in, sm.n_in),
	       100.0 * (double)(sm.n - sm.n_in) / (double)(sm.n ? sm.n : 1), sm.n);
	printf("rms frame 0: all %.2f mm (normal %.2f mm), in %.2f mm, %.2f %% of %ld pixels beyond 10 cm\n",
	       1e3 * rms(s0.ss, s0.n), 1e3 * rms(s0.ss_n, s0.n), 1e3 * rms(s0.ss_in, s0.n_in),
	       100.0 * (double)(s0.n - s0.n_in) / (double)(s0.n ? s0.n : 1), s0.n);
	printf("rms frames:  all %.2f mm (normal %.2f mm), in %.2f mm, %.2f %% of %ld pixels beyond 10 cm\n",
	       1e3 * rms(sa.ss, sa.n), 1e3 * rms(sa.ss_n, sa.n), 1e3 * rms(sa.ss_in, sa.n_in),
	       100.0 * (double)(sa.n - sa.n_in) / (double)(sa.n ? sa.n : 1), sa.n);
	printf("ratio mosaic / frames: all %.3f, normal %.3f, in %.3f (below 1: the mosaic is less noisy)\n",
	       rms(sm.ss, sm.n) / rms(sa.ss, sa.n), rms(sm.ss_n, sm.n) / rms(sa.ss_n, sa.n),
	       rms(sm.ss_in, sm.n_in) / rms(sa.ss_in, sa.n_in));
	printf("seams: step rms %.2f mm over %ld pixel pairs across frame borders, %.2f mm over %ld inside\n",
	       1e3 * rms(ss_seam, n_seam), n_seam, 1e3 * rms(ss_int, n_int), n_int);
	/* the amplitude's column profile: per column the median of
	 * ln(mosaic / true) (texture and noise gone), and its change over
	 * 2 x AMP_STEP_COLS columns: an exposure step between frames shows there,
	 * spread over the feather; the lever arm's smooth part hardly does */
	double *prof = malloc((size_t)W * sizeof(double)), *col = malloc((size_t)H * sizeof(double));
	for (int u = 0; u < W; u++) {
		int nc = 0;
		for (int v = 0; v < H; v++)
			if (!isnan(lamp[(size_t)v * (size_t)W + (size_t)u]))
				col[nc++] = lamp[(size_t)v * (size_t)W + (size_t)u];
		prof[u] = nc >= H / 8 ? stats_median(col, (size_t)nc) : NAN;
	}
	double st_ss = 0, st_max = 0;
	long st_n = 0;
	for (int u = 0; u < W; u++) {
		int a = u - AMP_STEP_COLS, b = u + AMP_STEP_COLS;
		if (g->full_turn) {
			a = (a + W) % W;
			b = b % W;
		} else if (a < 0 || b >= W)
			continue;
		if (isnan(prof[a]) || isnan(prof[b]))
			continue;
		double d = prof[b] - prof[a];
		st_ss += d * d;
		st_max = fmax(st_max, fabs(d));
		st_n++;
	}
	printf("amplitude seams: profile step rms %.2f %%, max %.2f %% over %ld columns (%d columns either side)\n",
	       100 * rms(st_ss, st_n), 100 * st_max, st_n, AMP_STEP_COLS);
	free(prof);
	free(col);
	/* the gains against the exposures applied, both relative to frame 0 */
	double gmax = 0, gss = 0;
	int gn = 0, ref = -1;
	for (int k = 0; k < m->nframes; k++) {
		if (m->frames[k].status != MOSAIC_FRAME_USED)
			continue;
		if (ref < 0)
			ref = k;
		double e = log(m->frames[k].gain / m->frames[ref].gain) - log(gtrue[k] / gtrue[ref]);
		gmax = fmax(gmax, fabs(e));
		gss += e * e;
		gn++;
	}
	printf("gain error: rms %.2f %%, max %.2f %% (exposure jitter %.0f %%, estimation %s)\n",
	       100 * sqrt(gss / (gn ? gn : 1)), 100 * gmax, 100 * jitter, p.exposure ? "on" : "off");
	if (!quiet) {
		printf("gains:");
		for (int k = 0; k < m->nframes; k++)
			printf(" %.3f", m->frames[k].gain);
		printf("\nrejected hits: %d\n", m->rejected_hits);
	}
	free(err_px);
	free(lamp);
	free(foot);
	free(tru);
	free(ms);
	free(cpu);
	free(gtrue);
	mosaic_free(m);
	for (int k = 0; k < stops; k++)
		tm_frame_free(f[k]);
	free(f);
	free(in);
	scene_free(sc);
	cam_destroy(cam);
	sim_rig_free(rig);
	return 0;
}

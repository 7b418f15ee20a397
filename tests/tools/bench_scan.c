/* bench_scan - the registration figures of ARCHITECTURE.md's targets, on one scan
 * directory with a ground truth (simulated) or without (real frames):
 *
 *   bench_scan [--json OUT] [--rigid] SCAN_DIR
 *
 * 1. Pairs: for each consecutive pair, vis_view_new of the new frame plus
 *    vis_register from the turntable prior, timed; rotation and translation
 *    error against ground_truth.txt; which method decided.
 * 2. The whole scan through scanreg (the daemon's and `tofmosaic process`'s
 *    path): chained and final errors, loop closure before/after, the time
 *    after the last frame.
 * Run it on one core (taskset -c 0) for the per-core figures. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "stats.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/common/geom.h"
#include "tofmosaic/vision/scanreg.h"
#include "tofmosaic/store/store.h"
#include "tofmosaic/vision/vision.h"

/* The pose of b in a, from two poses in frame 0. */
static void relative(const struct tm_pose *a, const struct tm_pose *b, struct tm_pose *out)
{
	struct tm_pose inv;
	geom_pose_inverse(a, &inv);
	geom_pose_compose(&inv, b, out);
}

int main(int argc, char **argv)
{
	const char *json_path = NULL, *dir = NULL;
	struct vis_params params;
	vis_params_default(&params);
	for (int i = 1; i < argc; i++) {
		if (strcmp(argv[i], "--json") == 0 && i + 1 < argc)
			json_path = argv[++i];
		else if (strcmp(argv[i], "--rigid") == 0)
			params.rigid = true;
		else if (!dir && argv[i][0] != '-')
			dir = argv[i];
		else {
			fprintf(stderr, "usage: bench_scan [--json OUT] [--rigid] SCAN_DIR\n");
			return 2;
		}
	}
	if (!dir) {
		fprintf(stderr, "usage: bench_scan [--json OUT] [--rigid] SCAN_DIR\n");
		return 2;
	}
	char err[1024], path[2048];
	struct scan *s = scan_open(dir, err, sizeof(err));
	if (!s) {
		fprintf(stderr, "bench_scan: %s\n", err);
		return 1;
	}
	int n = s->nframes;
	struct tum_entry *gt = NULL;
	int ngt = 0;
	snprintf(path, sizeof(path), "%s/ground_truth.txt", dir);
	bool truth = tum_read(path, &gt, &ngt, err, sizeof(err)) == 0 && ngt == n;
	struct tm_frame **frames = calloc((size_t)n, sizeof(*frames));
	for (int i = 0; i < n; i++) {
		frames[i] = tm_frame_new(s->intr.width, s->intr.height, true);
		if (scan_load_frame(s, i, frames[i], err, sizeof(err)) < 0) {
			fprintf(stderr, "bench_scan: %s\n", err);
			return 1;
		}
	}

	/* --- 1. pairs ------------------------------------------------------ */
	double *ms_view = calloc((size_t)n, sizeof(double)), *ms_reg = calloc((size_t)n, sizeof(double));
	double *ms_pair = calloc((size_t)n, sizeof(double));
	double *err_rot = calloc((size_t)n, sizeof(double)), *err_tr = calloc((size_t)n, sizeof(double));
	int methods[5] = { 0 }, flagged = 0, np = 0;
	FILE *js = json_path ? fopen(json_path, "w") : NULL;
	if (js)
		fprintf(js, "{\n  \"scan\": \"%s\",\n  \"pairs\": [", dir);
	printf("%s: %d frames%s\n", dir, n, truth ? ", ground truth" : ", no ground truth");
	printf(truth ? "  pair       method     tiepts inliers  rot err   trans err   view ms  reg ms  pair ms\n"
		     : "  pair       method     tiepts inliers  rotation  translation view ms  reg ms  pair ms\n");
	struct vis_view *prev = NULL;
	int64_t t0 = clock_mono_us();
	prev = vis_view_new(&s->intr, frames[0], &params, err, sizeof(err));
	double first_view_ms = (double)(clock_mono_us() - t0) / 1000.0;
	if (!prev) {
		fprintf(stderr, "bench_scan: frame 0: %s\n", err);
		return 1;
	}
	for (int k = 1; k < n; k++) {
		t0 = clock_mono_us();
		struct vis_view *cur = vis_view_new(&s->intr, frames[k], &params, err, sizeof(err));
		int64_t t1 = clock_mono_us();
		if (!cur) {
			fprintf(stderr, "bench_scan: frame %d: %s\n", k, err);
			continue;
		}
		struct tm_pose prior, est;
		struct vis_quality q;
		struct vis_params pp;
		bool known = frames[k]->has_angle && frames[k - 1]->has_angle;
		if (known)
			vis_turntable_prior(NULL, frames[k - 1]->angle_deg, frames[k]->angle_deg, &prior);
		else
			geom_pose_identity(&prior);
		scanreg_pair_params(&params, known, &pp);
		int rc = vis_register(prev, cur, &prior, &pp, &est, &q);
		int64_t t2 = clock_mono_us();
		ms_view[np] = (double)(t1 - t0) / 1000.0;
		ms_reg[np] = (double)(t2 - t1) / 1000.0;
		ms_pair[np] = ms_view[np] + ms_reg[np];
		if (rc >= 0 && (unsigned)q.method < 5)
			methods[q.method]++;
		flagged += q.flagged;
		double er = NAN, et = NAN;
		if (truth) {
			struct tm_pose want;
			relative(&gt[k - 1].pose, &gt[k].pose, &want);
			er = TM_RAD2DEG(geom_rotation_angle_between(&want, &est));
			et = geom_translation_between(&want, &est) * 1000.0;
		}
		if (!truth) {
			/* no truth: show the motion found instead (what real-data checks read) */
			struct tm_pose id;
			geom_pose_identity(&id);
			er = TM_RAD2DEG(geom_rotation_angle_between(&id, &est));
			et = sqrt(est.t[0] * est.t[0] + est.t[1] * est.t[1] + est.t[2] * est.t[2]) * 1000.0;
		}
		err_rot[np] = er;
		err_tr[np] = et;
		printf("  %4u->%-4u %-10s %6d %7d  %7.4f°  %8.2f mm  %7.2f %7.2f %8.2f%s%s\n", frames[k - 1]->index,
		       frames[k]->index, vis_method_name(q.method), q.tiepoints, q.inliers, er, et, ms_view[np],
		       ms_reg[np], ms_pair[np], q.flagged ? "  FLAGGED " : "  ", q.note);
		if (js)
			fprintf(js, "%s\n    {\"from\": %u, \"to\": %u, \"method\": \"%s\", \"flagged\": %s, "
				    "\"tiepoints\": %d, \"inliers\": %d, \"rot_err_deg\": %.6f, \"trans_err_mm\": %.4f, "
				    "\"view_ms\": %.4f, \"register_ms\": %.4f, \"pair_ms\": %.4f}",
				np ? "," : "", frames[k - 1]->index, frames[k]->index, vis_method_name(q.method),
				q.flagged ? "true" : "false", q.tiepoints, q.inliers, truth ? er : -1.0, truth ? et : -1.0,
				ms_view[np], ms_reg[np], ms_pair[np]);
		np++;
		vis_view_free(prev);
		prev = cur;
	}
	vis_view_free(prev);

	/* --- 2. the whole scan through scanreg --------------------------------- */
	struct scanreg *reg = scanreg_new(&s->intr, &params, NULL, err, sizeof(err));
	double last_frame_ms = 0;
	struct tm_pose *chained = calloc((size_t)n, sizeof(*chained));
	for (int k = 0; k < n; k++) {
		struct scanreg_step st;
		t0 = clock_mono_us();
		if (scanreg_add(reg, frames[k], &st, err, sizeof(err)) < 0)
			fprintf(stderr, "bench_scan: scanreg frame %d: %s\n", k, err);
		last_frame_ms = (double)(clock_mono_us() - t0) / 1000.0;
		chained[k] = st.global;
	}
	struct scanreg_result res;
	int frc = scanreg_finish(reg, &res, err, sizeof(err));
	double chain_last_deg = NAN, chain_last_mm = NAN, final_last_deg = NAN, final_last_mm = NAN;
	double final_max_deg = 0, final_max_mm = 0;
	if (truth && frc == 0 && res.nposes == n) {
		chain_last_deg = TM_RAD2DEG(geom_rotation_angle_between(&gt[n - 1].pose, &chained[n - 1]));
		chain_last_mm = geom_translation_between(&gt[n - 1].pose, &chained[n - 1]) * 1000.0;
		final_last_deg = TM_RAD2DEG(geom_rotation_angle_between(&gt[n - 1].pose, &res.poses[n - 1]));
		final_last_mm = geom_translation_between(&gt[n - 1].pose, &res.poses[n - 1]) * 1000.0;
		for (int k = 0; k < n; k++) {
			double d = TM_RAD2DEG(geom_rotation_angle_between(&gt[k].pose, &res.poses[k]));
			double m = geom_translation_between(&gt[k].pose, &res.poses[k]) * 1000.0;
			final_max_deg = d > final_max_deg ? d : final_max_deg;
			final_max_mm = m > final_max_mm ? m : final_max_mm;
		}
	}

	printf("  pairs: %d; ms per pair median %.2f max %.2f (view %.2f + register %.2f median; first view %.2f)\n", np,
	       stats_median(ms_pair, np), stats_max(ms_pair, np), stats_median(ms_view, np), stats_median(ms_reg, np), first_view_ms);
	if (truth)
		printf("  pair error: rotation median %.4f° max %.4f°; translation median %.2f mm max %.2f mm\n",
		       stats_median(err_rot, np), stats_max(err_rot, np), stats_median(err_tr, np), stats_max(err_tr, np));
	printf("  decided by: features %d, dense %d, prior %d (flagged %d)\n", methods[VIS_METHOD_FEATURES],
	       methods[VIS_METHOD_DENSE], methods[VIS_METHOD_PRIOR], flagged);
	printf("  scan: %.1f ms registration in all; last frame %.2f ms + finish %.2f ms after it\n", res.total_ms,
	       last_frame_ms, res.finish_ms);
	if (res.loop_closed)
		printf("  loop closure: misfit %.4f° / %.2f mm before, %.4f° / %.2f mm after (%d iterations)\n",
		       res.loop.before_deg, res.loop.before_m * 1000, res.loop.after_deg, res.loop.after_m * 1000,
		       res.loop.iterations);
	if (truth)
		printf("  last frame vs truth: chained %.4f° / %.2f mm, final %.4f° / %.2f mm; worst frame %.4f° / %.2f mm\n",
		       chain_last_deg, chain_last_mm, final_last_deg, final_last_mm, final_max_deg, final_max_mm);
	if (js) {
		fprintf(js, "\n  ],\n  \"summary\": {\"pairs\": %d, \"pair_ms_median\": %.4f, \"pair_ms_max\": %.4f, "
			    "\"view_ms_median\": %.4f, \"register_ms_median\": %.4f, \"rot_err_median_deg\": %.6f, "
			    "\"rot_err_max_deg\": %.6f, \"trans_err_median_mm\": %.4f, \"trans_err_max_mm\": %.4f, "
			    "\"features\": %d, \"dense\": %d, \"prior\": %d, \"flagged\": %d, \"scan_ms\": %.3f, "
			    "\"after_last_frame_ms\": %.3f, \"loop_closed\": %s, \"loop_before_deg\": %.6f, "
			    "\"loop_after_deg\": %.6f, \"chain_last_deg\": %.6f, \"final_last_deg\": %.6f, "
			    "\"final_last_mm\": %.4f, \"final_max_deg\": %.6f, \"final_max_mm\": %.4f}\n}\n",
			np, stats_median(ms_pair, np), stats_max(ms_pair, np), stats_median(ms_view, np), stats_median(ms_reg, np),
			truth ? stats_median(err_rot, np) : -1, truth ? stats_max(err_rot, np) : -1,
			truth ? stats_median(err_tr, np) : -1, truth ? stats_max(err_tr, np) : -1,
			methods[VIS_METHOD_FEATURES], methods[VIS_METHOD_DENSE], methods[VIS_METHOD_PRIOR], flagged,
			res.total_ms, last_frame_ms + res.finish_ms, res.loop_closed ? "true" : "false",
			res.loop.before_deg, res.loop.after_deg, truth ? chain_last_deg : -1, truth ? final_last_deg : -1,
			truth ? final_last_mm : -1, truth ? final_max_deg : -1, truth ? final_max_mm : -1);
		fclose(js);
	}
	scanreg_free(reg);
	for (int i = 0; i < n; i++)
		tm_frame_free(frames[i]);
	free(frames);
	free(chained);
	free(ms_view);
	free(ms_reg);
	free(ms_pair);
	free(err_rot);
	free(err_tr);
	free(gt);
	scan_close(s);
	return frc == 0 ? 0 : 1;
}

/* eval_pairs - registers the consecutive frames of a scan directory with the
 * bare turntable prior and compares with its ground truth.
 *
 *   eval_pairs [--rigid] [--repeat N] [--quiet] SCAN_DIR
 *
 * The prior of pair (k-1, k) is a rotation about the camera's +y axis by
 * angle_k - angle_(k-1) degrees, no translation (the uncalibrated
 * turntable). The truth is SCAN_DIR/ground_truth.txt (TUM, pose of frame i
 * in frame 0): pair = gt[k-1]^-1 gt[k]. One line per pair, then a summary:
 * median and max of the time per pair (vis_view_new of the new frame, and
 * vis_register) and of the errors, and how often each method decided.
 * --repeat N times every view and registration N times and keeps the
 * fastest of each (the figures are about the code, not the machine's
 * hiccups). Exit 1 on any error (a frame that does not load, a view or a
 * registration that fails), 2 on bad usage. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "stats.h"
#include "tofmosaic/common/geom.h"
#include "tofmosaic/store/store.h"
#include "tofmosaic/vision/vision.h"

static double now_ms(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

static void usage(void)
{
	fprintf(stderr, "usage: eval_pairs [--rigid] [--repeat N] [--quiet] SCAN_DIR\n");
}

int main(int argc, char **argv)
{
	const char *dir = NULL;
	int repeat = 1;
	bool rigid = false, quiet = false;
	for (int i = 1; i < argc; i++) {
		if (!strcmp(argv[i], "--rigid"))
			rigid = true;
		else if (!strcmp(argv[i], "--quiet"))
			quiet = true;
		else if (!strcmp(argv[i], "--repeat") && i + 1 < argc)
			repeat = atoi(argv[++i]);
		else if (argv[i][0] == '-' || dir) {
			usage();
			return 2;
		} else
			dir = argv[i];
	}
	if (!dir || repeat < 1) {
		usage();
		return 2;
	}
	char err[512] = "";
	struct scan *s = scan_open(dir, err, sizeof(err));
	if (!s) {
		fprintf(stderr, "eval_pairs: %s\n", err);
		return 1;
	}
	char gtpath[1200];
	snprintf(gtpath, sizeof(gtpath), "%s/ground_truth.txt", dir);
	struct tum_entry *gt = NULL;
	int ngt = 0;
	if (tum_read(gtpath, &gt, &ngt, err, sizeof(err)) < 0) {
		fprintf(stderr, "eval_pairs: %s\n", err);
		scan_close(s);
		return 1;
	}
	int n = s->nframes, rc = 0;
	if (ngt != n) {
		fprintf(stderr, "eval_pairs: %s has %d poses for %d frames\n", gtpath, ngt, n);
		free(gt);
		scan_close(s);
		return 1;
	}
	struct vis_params p;
	vis_params_default(&p);
	p.rigid = rigid;
	struct tm_frame *f = tm_frame_new(s->intr.width, s->intr.height, true);
	struct vis_view **views = calloc((size_t)n, sizeof(*views));
	double *angle = calloc((size_t)n, sizeof(*angle));
	double *ms_view = calloc((size_t)n, sizeof(double)), *ms_reg = calloc((size_t)n, sizeof(double));
	double *ms_tot = calloc((size_t)n, sizeof(double));
	double *erot = calloc((size_t)n, sizeof(double)), *etr = calloc((size_t)n, sizeof(double));
	int counts[5] = { 0 }, npairs = 0, flagged = 0;
	if (!f || !views || !angle || !ms_view || !ms_reg || !ms_tot || !erot || !etr) {
		fprintf(stderr, "eval_pairs: out of memory\n");
		rc = 1;
		goto out;
	}
	printf("# %s: %d frames, %s\n", dir, n, rigid ? "rigid" : "similarity");
	printf("# pair     method   tiep  inl  scale    rot_err_deg  trans_err_mm  ms_view  ms_reg  note\n");
	for (int k = 0; k < n; k++) {
		if (scan_load_frame(s, k, f, err, sizeof(err)) < 0) {
			fprintf(stderr, "eval_pairs: %s\n", err);
			rc = 1;
			goto out;
		}
		if (!s->frames[k].has_angle) {
			fprintf(stderr, "eval_pairs: frame %d has no angle_deg\n", k);
			rc = 1;
			goto out;
		}
		angle[k] = s->frames[k].angle_deg;
		double best = INFINITY;
		for (int r = 0; r < repeat; r++) {
			double t0 = now_ms();
			struct vis_view *v = vis_view_new(&s->intr, f, &p, err, sizeof(err));
			double t1 = now_ms();
			if (!v) {
				fprintf(stderr, "eval_pairs: frame %d: %s\n", k, err);
				rc = 1;
				goto out;
			}
			if (t1 - t0 < best)
				best = t1 - t0;
			if (views[k])
				vis_view_free(views[k]);
			views[k] = v;
		}
		double vms = best;
		if (k == 0)
			continue;
		double th = TM_DEG2RAD(angle[k] - angle[k - 1]);
		struct tm_pose prior = { { 0, 0, 0 }, { 0, sin(0.5 * th), 0, cos(0.5 * th) } };
		struct tm_pose outp, inv, truth;
		struct vis_quality q;
		int ret = 0;
		best = INFINITY;
		for (int r = 0; r < repeat; r++) {
			double t0 = now_ms();
			ret = vis_register(views[k - 1], views[k], &prior, &p, &outp, &q);
			double t1 = now_ms();
			if (t1 - t0 < best)
				best = t1 - t0;
		}
		if (ret < 0) {
			fprintf(stderr, "eval_pairs: pair %d-%d: %s (%s)\n", k - 1, k, strerror(-ret), q.note);
			rc = 1;
			goto out;
		}
		geom_pose_inverse(&gt[k - 1].pose, &inv);
		geom_pose_compose(&inv, &gt[k].pose, &truth);
		int i = npairs++;
		ms_reg[i] = best;
		ms_view[i] = vms;
		ms_tot[i] = vms + best;
		erot[i] = TM_RAD2DEG(geom_rotation_angle_between(&outp, &truth));
		etr[i] = geom_translation_between(&outp, &truth) * 1e3;
		if (q.method >= 1 && q.method <= 4)
			counts[q.method]++;
		if (q.flagged)
			flagged++;
		if (!quiet)
			printf("%3d-%-3d  %-8s %5d %4d  %.4f  %9.4f  %11.3f  %7.2f  %6.2f  %s%s%s\n", k - 1, k,
			       vis_method_name(q.method), q.tiepoints, q.inliers, q.scale, erot[i], etr[i],
			       ms_view[i], ms_reg[i], q.flagged ? "[flagged] " : "", q.refined ? "[refined] " : "",
			       q.note);
	}
	printf("summary: %d pairs; ms per pair: view median %.2f max %.2f, register median %.2f max %.2f, "
	       "total median %.2f max %.2f\n",
	       npairs, stats_median(ms_view, npairs), stats_max(ms_view, npairs), stats_median(ms_reg, npairs), stats_max(ms_reg, npairs),
	       stats_median(ms_tot, npairs), stats_max(ms_tot, npairs));
	printf("summary: rotation error median %.4f max %.4f deg; translation error median %.3f max %.3f mm\n",
	       stats_median(erot, npairs), stats_max(erot, npairs), stats_median(etr, npairs), stats_max(etr, npairs));
	printf("summary: methods features %d, dense %d, prior %d; flagged %d\n", counts[1], counts[2], counts[3],
	       flagged);
out:
	if (views)
		for (int k = 0; k < n; k++)
			vis_view_free(views[k]);
	free(views);
	free(angle);
	free(ms_view);
	free(ms_reg);
	free(ms_tot);
	free(erot);
	free(etr);
	tm_frame_free(f);
	free(gt);
	scan_close(s);
	return rc;
}

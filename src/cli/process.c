/* process.c - tofmosaic process SCAN_DIR: a scan directory's frames through
 * the pipeline the daemon's worker runs during a scan (pipeline.h): each
 * frame registered, the scan adjusted, poses.txt and registration.json
 * written, the mosaic built from the same frames in memory and written. */
#include <errno.h>
#include <getopt.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "cli/commands.h"
#include "tofmosaic/store/calib.h"
#include "tofmosaic/common/geom.h"
#include "tofmosaic/vision/mosaic.h"
#include "tofmosaic/pipeline/pipeline.h"
#include "tofmosaic/store/store.h"

static void usage(FILE *out)
{
	fprintf(out, "usage: tofmosaic process [--rigid] [--calibration FILE] [--projection P] [--no-mosaic]\n"
		     "                         [--quiet] SCAN_DIR\n"
		     "  registers the frames of SCAN_DIR, writes SCAN_DIR/poses.txt and\n"
		     "  SCAN_DIR/registration.json, then the mosaic (SCAN_DIR/mosaic/, mosaic.json)\n"
		     "  --projection P       cylindrical (default) | spherical | planar\n"
		     "  --no-mosaic          registration only\n"
		     "  --rigid              fix the scale to 1 (a 6-parameter rigid transform)\n"
		     "  --calibration FILE   the turntable calibration for the priors (tofmosaic\n"
		     "                       calibrate); default: the scan's own \"turntable\" in\n"
		     "                       scan.json, else the axis estimated from the scan\n");
}

int cmd_process(int argc, char **argv)
{
	static const struct option opts[] = {
		{ "rigid", no_argument, NULL, 'r' },
		{ "quiet", no_argument, NULL, 'q' },
		{ "calibration", required_argument, NULL, 'c' },
		{ "projection", required_argument, NULL, 'p' },
		{ "no-mosaic", no_argument, NULL, 'n' },
		{ "help", no_argument, NULL, 'h' },
		{ NULL, 0, NULL, 0 },
	};
	struct vis_params params;
	vis_params_default(&params);
	bool quiet = false;
	const char *calib_path = NULL;
	struct mosaic_params mp;
	mosaic_params_default(&mp);
	bool want_mosaic = true;
	int opt;
	optind = 1;
	while ((opt = getopt_long(argc, argv, "rqc:p:nh", opts, NULL)) != -1) {
		switch (opt) {
		case 'p':
			if (mosaic_projection_parse(optarg, &mp.projection) < 0) {
				fprintf(stderr, "tofmosaic: --projection %s: cylindrical, spherical or planar\n", optarg);
				return 2;
			}
			break;
		case 'n': want_mosaic = false; break;
		case 'r': params.rigid = true; break;
		case 'c': calib_path = optarg; break;
		case 'q': quiet = true; break;
		case 'h': usage(stdout); return 0;
		default: usage(stderr); return 2;
		}
	}
	if (optind != argc - 1) {
		usage(stderr);
		return 2;
	}
	const char *dir = argv[optind];
	char err[1024];
	int status = 1;
	struct tm_frame *f = NULL;
	struct pipeline *pl = NULL;
	struct mosaic *m = NULL;
	int hold = -1, dfd = -1;
	char at[PATH_MAX] = "";
	struct scan *s = scan_open(dir, err, sizeof(err));
	if (!s)
		goto fail;
	if (s->nframes < 1) {
		snprintf(err, sizeof(err), "%s: the scan has no frames", dir);
		goto fail;
	}
	struct vis_turntable calib = { .valid = false };
	if (calib_path) {
		if (calib_load(calib_path, &calib, err, sizeof(err)) < 0)
			goto fail;
	} else if (calib_load_scan(s->dir, &calib, err, sizeof(err)) < 0) {
		goto fail;
	}
	f = tm_frame_new(s->intr.width, s->intr.height, true);
	if (!f) {
		snprintf(err, sizeof(err), "out of memory");
		goto fail;
	}
	pl = pipeline_new(&s->intr, &params, &calib, err, sizeof(err));
	if (!pl)
		goto fail;
	int skipped = 0;
	uint32_t prev_index = 0;
	for (int i = 0; i < s->nframes; i++) {
		struct scanreg_step st;
		if (scan_load_frame(s, i, f, err, sizeof(err)) < 0 || pipeline_add(pl, f, &st, err, sizeof(err)) < 0) {
			fprintf(stderr, "tofmosaic: %s; frame left out\n", err);
			skipped++;
			continue;
		}
		uint32_t from = prev_index;
		prev_index = st.index;
		if (quiet || st.position == 0)
			continue;
		printf("frame %4u -> %4u  %-8s %s tiepoints %4d inliers %4d  rms %6.2f mm  scale %.4f  %6.2f ms%s%s\n",
		       from, st.index, vis_method_name(st.q.method),
		       st.q.flagged ? "FLAGGED" : "       ", st.q.tiepoints, st.q.inliers,
		       st.q.residual_rms_m * 1000.0, st.q.scale, st.q.ms,
		       st.q.note[0] ? "  " : "", st.q.note);
	}
	struct scanreg_result res;
	if (pipeline_finish(pl, &res, err, sizeof(err)) < 0)
		goto fail;
	if (res.nposes == 0) {
		snprintf(err, sizeof(err), "%s: no frame could be registered", dir);
		goto fail;
	}
	/* held while written: a daemon starting on this store now leaves the
	 * temporaries alone */
	hold = store_scan_hold(s->dir);
	if (hold < 0) {
		snprintf(err, sizeof(err), "%.900s: cannot lock: %s", s->dir, strerror(-hold));
		goto fail;
	}
	/* written through the directory held, not its name: a symlink swapped
	 * in for it since redirects nothing */
	dfd = store_dir_open(s->dir, at, sizeof(at));
	if (dfd < 0) {
		snprintf(err, sizeof(err), "%.900s: %s", s->dir, strerror(-dfd));
		goto fail;
	}
	if (pipeline_write_registration(pl, at, true, err, sizeof(err)) < 0)
		goto fail;
	int flagged = res.flagged_poses;
	if (res.rig_adjusted)
		printf("rig adjusted over %d pairs in %.1f ms: axis (%.4f, %.4f, %.4f) ± %.3f°, point (%.1f, %.1f, %.1f) mm"
		       " ± %.1f mm; %d outlier pair%s\n",
		       res.nedges, res.rig.ms, res.rig.rig.axis[0], res.rig.rig.axis[1], res.rig.rig.axis[2],
		       res.rig.rig.sd_axis_deg, res.rig.rig.point[0] * 1e3, res.rig.rig.point[1] * 1e3,
		       res.rig.rig.point[2] * 1e3, res.rig.rig.sd_point_m * 1e3, res.rig.outliers,
		       res.rig.outliers == 1 ? "" : "s");
	for (int i = 0; i < res.nposes; i++)
		if (res.pose_q[i].flagged)
			printf("pose of frame %u FLAGGED: %s\n", res.indices[i], res.pose_q[i].note);
	if (res.loop_closed)
		printf("loop closed: %.3f° / %.1f mm before, %.3f° / %.1f mm after\n", res.loop.before_deg,
		       res.loop.before_m * 1000, res.loop.after_deg, res.loop.after_m * 1000);
	if (res.calib.valid)
		printf("turntable axis %s: (%.4f, %.4f, %.4f)\n",
		       res.calib_from_scan ? "estimated from this scan" : "from calibration",
		       res.calib.axis[0], res.calib.axis[1], res.calib.axis[2]);
	printf("registered %d of %d frames in %.1f ms (%d flagged, %d left out): %s/" SCAN_POSES ", %s/" SCAN_REGISTRATION "\n",
	       res.nposes, s->nframes, res.total_ms, flagged, skipped, s->dir, s->dir);
	if (want_mosaic) {
		struct scan_mosaic_result mres;
		char why[900];
		if (pipeline_mosaic(pl, &mp, &m, &mres, why, sizeof(why)) < 0) {
			snprintf(err, sizeof(err), "%s: %s", s->dir, why);
			goto fail;
		}
		if (pipeline_write_mosaic(at, m, true, &mres, err, sizeof(err)) < 0)
			goto fail;
		store_path_humanize(mres.preview, sizeof(mres.preview), at, s->dir);
		printf("mosaic %dx%d from %d of %d frames in %.1f ms: %s\n", mres.width, mres.height, mres.frames_used,
		       mres.frames, mres.build_ms, mres.preview);
	}
	status = 0;
	goto out;
fail:
	if (at[0])
		store_path_humanize(err, sizeof(err), at, s->dir);
	fprintf(stderr, "tofmosaic: %s\n", err);
out:
	if (dfd >= 0)
		close(dfd);
	if (hold >= 0)
		store_scan_release(hold);
	mosaic_free(m);
	pipeline_free(pl);
	tm_frame_free(f);
	scan_close(s);
	return status;
}

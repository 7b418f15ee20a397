/* mosaic.c - tofmosaic mosaic SCAN_DIR [--poses FILE] [--projection P]
 * [--pixel-deg D]: the scan's depth mosaic from its poses, written into the
 * scan directory (mosaic_io.h); prints the path of preview.png. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli/commands.h"
#include "tofmosaic/vision/mosaic.h"
#include "tofmosaic/pipeline/pipeline.h"

static int usage_to(FILE *out, int rc)
{
	fprintf(out, "usage: tofmosaic mosaic SCAN_DIR [--poses FILE] "
		     "[--projection cylindrical|spherical|planar] [--pixel-deg DEG] [--no-fsync]\n"
		     "  poses default to SCAN_DIR/poses.txt (TUM: timestamp tx ty tz qx qy qz qw)\n");
	return rc;
}

static int usage(void)
{
	return usage_to(stderr, 2);
}

int cmd_mosaic(int argc, char **argv)
{
	const char *dir = NULL, *poses = NULL;
	struct mosaic_params p;
	mosaic_params_default(&p);
	bool do_fsync = true;
	for (int i = 1; i < argc; i++) {
		const char *a = argv[i];
		if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
			return usage_to(stdout, 0);
		} else if (strcmp(a, "--poses") == 0 && i + 1 < argc) {
			poses = argv[++i];
		} else if (strcmp(a, "--projection") == 0 && i + 1 < argc) {
			if (mosaic_projection_parse(argv[++i], &p.projection) < 0) {
				fprintf(stderr, "tofmosaic mosaic: unknown projection '%s'\n", argv[i]);
				return usage();
			}
		} else if (strcmp(a, "--pixel-deg") == 0 && i + 1 < argc) {
			char *end;
			p.pixel_deg = strtod(argv[++i], &end);
			if (*end || !(p.pixel_deg > 0 && p.pixel_deg <= 10)) {
				fprintf(stderr, "tofmosaic mosaic: --pixel-deg wants a number in (0, 10]\n");
				return usage();
			}
		} else if (strcmp(a, "--no-fsync") == 0) {
			do_fsync = false;
		} else if (a[0] == '-' || dir) {
			return usage();
		} else {
			dir = a;
		}
	}
	if (!dir)
		return usage();
	char err[2048];
	struct mosaic *m = NULL;
	struct scan_mosaic_result res;
	if (pipeline_mosaic_dir(dir, poses, &p, do_fsync, &m, &res, err, sizeof(err)) < 0) {
		fprintf(stderr, "tofmosaic: %s\n", err);
		return 1;
	}
	fprintf(stderr, "mosaic: %s %dx%d, %d of %d frames, %.1f %% of the pixels, %.1f ms (%.1f ms with files)\n",
		mosaic_projection_name(m->g.projection), m->g.width, m->g.height, m->frames_used, m->nframes,
		100.0 * m->valid / ((double)m->g.width * m->g.height), res.build_ms, res.total_ms);
	for (int i = 0; i < m->nframes; i++)
		if (m->frames[i].status != MOSAIC_FRAME_USED)
			fprintf(stderr, "mosaic: frame %u left out: %s\n", m->frames[i].index,
				mosaic_frame_status_name(m->frames[i].status));
	if (res.poses_unmatched)
		fprintf(stderr, "mosaic: %d pose line(s) name no frame of the scan, ignoring\n", res.poses_unmatched);
	mosaic_free(m);
	printf("%s\n", res.preview);
	return 0;
}

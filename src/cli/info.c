/* info.c - tofmosaic info SCAN_DIR: check a scan directory and summarise it. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "cli/commands.h"
#include "tofmosaic/common/frame.h"
#include "tofmosaic/vision/mosaic.h"
#include "tofmosaic/store/mosaic_io.h"
#include "tofmosaic/store/registration.h"
#include "tofmosaic/store/store.h"

/* Every file of the results (poses.txt, registration.json, mosaic.json and
 * the mosaic's four files): each is checked if present, and required when
 * the box says it processed the scan. Prints what they say; returns the
 * number of defects. */
static int check_results(const struct scan *s)
{
	char err[1200], path[1100], sum[2048];
	int bad = 0;
	const bool required = s->processed == 1;
	if (s->processed == 0)
		printf("processed: no: %s (tofmosaic process %s makes the rest)\n", s->processing_error, s->dir);
	else if (s->processed == 1)
		printf("processed: yes\n");
	/* poses.txt: one pose per registered frame, each a frame's time */
	snprintf(path, sizeof(path), "%s/" SCAN_POSES, s->dir);
	struct tum_entry *te = NULL;
	int n = 0;
	if (access(path, F_OK) != 0) {
		if (required) {
			fprintf(stderr, "tofmosaic: %s: missing, though scan.json says the scan was processed\n", path);
			bad++;
		} else {
			printf("poses: none (not registered: tofmosaic process %s)\n", s->dir);
		}
	} else if (tum_read(path, &te, &n, err, sizeof(err)) < 0) {
		fprintf(stderr, "tofmosaic: %s\n", err);
		bad++;
	} else {
		int unmatched = 0;
		for (int i = 0; i < n; i++) {
			bool found = false;
			for (int k = 0; k < s->nframes && !found; k++)
				found = fabs((double)s->frames[k].utime / 1e6 - te[i].timestamp) < 5e-7;
			unmatched += !found;
		}
		if (n > s->nframes || unmatched) {
			fprintf(stderr, "tofmosaic: %s: %d poses, %d of them at no frame's time (the scan has %d frames)\n",
				path, n, unmatched, s->nframes);
			bad++;
		} else {
			printf("poses: %d of %d frames registered (" SCAN_POSES ")\n", n, s->nframes);
		}
		free(te);
	}
	int r = registration_summary(s->dir, sum, sizeof(sum), err, sizeof(err));
	if (r == -ENOENT && !required) {
		;
	} else if (r < 0) {
		fprintf(stderr, "tofmosaic: %s\n", err);
		bad++;
	} else {
		printf("%s\n", sum);
	}
	snprintf(path, sizeof(path), "%s/" SCAN_MOSAIC_JSON, s->dir);
	struct mosaic_check mc;
	if (access(path, F_OK) != 0 && !required) {
		printf("mosaic: none (tofmosaic mosaic %s)\n", s->dir);
	} else if (mosaic_check(s->dir, &mc, err, sizeof(err)) < 0) {
		fprintf(stderr, "tofmosaic: %s\n", err);
		bad++;
	} else {
		printf("mosaic: %dx%d %s, %.1f %% of it valid, " SCAN_MOSAIC_CLOUD " %zu points, preview %s/" SCAN_MOSAIC_DIR "/" SCAN_MOSAIC_PREVIEW "\n",
		       mc.g.width, mc.g.height, mosaic_projection_name(mc.g.projection),
		       100.0 * (double)mc.valid / ((double)mc.g.width * mc.g.height), mc.points, s->dir);
	}
	return bad;
}

/* Opens the scan and loads every frame, so that a damaged file anywhere is
 * found; prints one summary line per frame, then checks the results. */
int cmd_info(int argc, char **argv)
{
	if (argc == 2 && (strcmp(argv[1], "--help") == 0 || strcmp(argv[1], "-h") == 0)) {
		printf("usage: tofmosaic info SCAN_DIR\n  checks every file of the scan directory and summarises it\n");
		return 0;
	}
	if (argc != 2 || argv[1][0] == '-') {
		fprintf(stderr, "usage: tofmosaic info SCAN_DIR\n");
		return 2;
	}
	char err[1024];
	struct scan *s = scan_open(argv[1], err, sizeof(err));
	if (!s) {
		fprintf(stderr, "tofmosaic: %s\n", err);
		return 1;
	}
	const struct tm_intrinsics *in = &s->intr;
	printf("scan %s: %d frames, %s\n", s->dir, s->nframes, s->complete ? "complete" : "INCOMPLETE");
	printf("camera %dx%d fx %.2f fy %.2f cx %.2f cy %.2f k1 %.3f k2 %.3f p1 %.4f p2 %.4f k3 %.3f\n",
	       in->width, in->height, in->fx, in->fy, in->cx, in->cy,
	       in->dist[0], in->dist[1], in->dist[2], in->dist[3], in->dist[4]);
	struct tm_frame *f = tm_frame_new(in->width, in->height, true);
	if (!f) {
		scan_close(s);
		return 1;
	}
	int bad = 0;
	size_t npx = (size_t)in->width * (size_t)in->height;
	for (int i = 0; i < s->nframes; i++) {
		if (scan_load_frame(s, i, f, err, sizeof(err)) < 0) {
			fprintf(stderr, "tofmosaic: %s\n", err);
			bad++;
			continue;
		}
		size_t valid = 0;
		for (size_t p = 0; p < npx; p++)
			valid += f->depth[p] != 0;
		printf("frame %4u  utime %lld  angle %s%8.3f  valid depth %5.1f %%\n", f->index,
		       (long long)f->utime, f->has_angle ? "" : "(none)", f->has_angle ? f->angle_deg : 0.0,
		       100.0 * (double)valid / (double)npx);
	}
	tm_frame_free(f);
	bad += check_results(s);
	scan_close(s);
	return bad ? 1 : 0;
}


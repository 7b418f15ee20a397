/* info.c - tofmosaic info SCAN_DIR: check a scan directory and summarise it. */
#include <stdio.h>
#include <string.h>

#include "cli/commands.h"
#include "tofmosaic/frame.h"
#include "tofmosaic/store.h"

/* Opens the scan and loads every frame, so that a damaged file anywhere is
 * found; prints one summary line per frame. */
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
	scan_close(s);
	return bad ? 1 : 0;
}


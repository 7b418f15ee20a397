/* sim_bdat - simulated SR4000 frames written as bdat recordings (the raw
 * format of ../shared/data/sr4000/README.md), for the libmesasr stand-in:
 * a daemon test with the sr4k backend then sees a room turning by the
 * configured steps, not one recording over and over.
 *
 *   sim_bdat OUTDIR FRAMES STEP_DEG    writes OUTDIR/0000.bdat ... FRAMES.bdat
 *
 * 0000.bdat and 0001.bdat are both the frame at 0°: the sr4k backend's
 * first acquire at start-up (the lens probe) takes one, so that stop k of a
 * scan then gets the frame at k * STEP_DEG.
 *
 * z is the simulator's z-depth, x and y follow from the lens model, in the
 * camera's own axes (positive at column 0 and row 0, as recorded); pixels
 * without depth are written as 0. */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sim/lens.h"
#include "tofmosaic/camera/camera.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/store/import.h"
#include "tofmosaic/common/sim_rig.h"

int main(int argc, char **argv)
{
	if (argc != 4) {
		fprintf(stderr, "usage: sim_bdat OUTDIR FRAMES STEP_DEG\n");
		return 2;
	}
	int n = atoi(argv[2]);
	double step = atof(argv[3]);
	struct tm_config cfg;
	cfg_defaults(&cfg);
	char err[512];
	struct sim_rig *rig = sim_rig_new();
	struct cam *c = rig ? cam_create(&cfg, rig, err, sizeof(err)) : NULL;
	if (!c) {
		fprintf(stderr, "sim_bdat: %s\n", rig ? err : strerror(errno));
		return 1;
	}
	const struct tm_intrinsics *in = &cam_get_info(c)->intr;
	struct tm_frame *f = tm_frame_new(in->width, in->height, true);
	size_t np = (size_t)in->width * (size_t)in->height;
	float *xyz = malloc(np * 3 * sizeof(float));
	uint16_t *ac = malloc(np * 2 * sizeof(uint16_t));
	if (!f || !xyz || !ac)
		return 1;
	int rc = 0;
	for (int file = 0; file <= n && rc == 0; file++) {
		int k = file > 0 ? file - 1 : 0;
		sim_rig_set_angle(rig, k * step);
		if (cam_grab(c, f) < 0) {
			fprintf(stderr, "sim_bdat: grab failed\n");
			rc = 1;
			break;
		}
		for (int v = 0; v < in->height; v++)
			for (int u = 0; u < in->width; u++) {
				size_t i = (size_t)v * (size_t)in->width + (size_t)u;
				double ray[3], z = f->depth[i] / 1000.0;
				if (!f->depth[i] || lens_unproject(in, u, v, ray) < 0)
					ray[0] = ray[1] = 0, ray[2] = 1, z = 0;
				xyz[i] = (float)z;
				xyz[np + i] = (float)(-z * ray[0] / ray[2]);
				xyz[2 * np + i] = (float)(-z * ray[1] / ray[2]);
				ac[i] = f->amplitude[i];
				ac[np + i] = f->confidence[i];
			}
		char path[4096];
		snprintf(path, sizeof(path), "%s/%04d.bdat", argv[1], file);
		FILE *o = fopen(path, "wb");
		if (!o || fwrite(xyz, sizeof(float), np * 3, o) != np * 3 || fwrite(ac, 2, np * 2, o) != np * 2 ||
		    fclose(o) != 0) {
			fprintf(stderr, "sim_bdat: %s: %s\n", path, strerror(errno));
			rc = 1;
		}
	}
	free(xyz);
	free(ac);
	tm_frame_free(f);
	cam_destroy(c);
	sim_rig_free(rig);
	return rc;
}

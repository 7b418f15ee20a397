/* pixel.c - tofmosaic pixel SCAN_DIR U V: the 3D point of a mosaic pixel,
 * from mosaic.json and mosaic/depth.png. Prints "x y z" [m, reference frame:
 * frame 0's camera], then the range and the ray; exit 1 for an empty pixel. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <stdlib.h>

#include "cli/commands.h"
#include "tofmosaic/vision/mosaic.h"
#include "tofmosaic/store/mosaic_io.h"

int cmd_pixel(int argc, char **argv)
{
	if (argc == 2 && (strcmp(argv[1], "--help") == 0 || strcmp(argv[1], "-h") == 0)) {
		printf("usage: tofmosaic pixel SCAN_DIR U V   (U column, V row, from 0)\n"
		       "  the 3D point of the mosaic's pixel (U, V)\n");
		return 0;
	}
	if (argc != 4) {
		fprintf(stderr, "usage: tofmosaic pixel SCAN_DIR U V   (U column, V row, from 0)\n");
		return 2;
	}
	char *e1, *e2;
	long u = strtol(argv[2], &e1, 10), v = strtol(argv[3], &e2, 10);
	if (*e1 || *e2 || e1 == argv[2] || e2 == argv[3]) {
		fprintf(stderr, "tofmosaic pixel: U and V are whole pixel numbers\n");
		return 2;
	}
	char err[2048];
	struct mosaic_geom g;
	if (mosaic_load_geom(argv[1], &g, err, sizeof(err)) < 0) {
		fprintf(stderr, "tofmosaic: %s\n", err);
		return 1;
	}
	if (u < 0 || v < 0 || u >= g.width || v >= g.height) {
		fprintf(stderr, "tofmosaic pixel: (%ld, %ld) is outside the %dx%d mosaic\n", u, v, g.width, g.height);
		return 2;
	}
	uint16_t *mm = malloc((size_t)g.width * (size_t)g.height * sizeof(uint16_t));
	if (!mm)
		return 1;
	if (mosaic_load_range(argv[1], &g, mm, err, sizeof(err)) < 0) {
		fprintf(stderr, "tofmosaic: %s\n", err);
		free(mm);
		return 1;
	}
	unsigned r = mm[(size_t)v * (size_t)g.width + (size_t)u];
	free(mm);
	double d[3], p[3];
	if (mosaic_pixel_ray(&g, (double)u, (double)v, d) < 0) {
		fprintf(stderr, "tofmosaic pixel: (%ld, %ld) has no ray\n", u, v);
		return 1;
	}
	if (!r) {
		printf("empty (no depth at pixel %ld %ld; ray %.6f %.6f %.6f)\n", u, v, d[0], d[1], d[2]);
		return 1;
	}
	mosaic_pixel_point(&g, (double)u, (double)v, r * 1e-3, p);
	printf("%.4f %.4f %.4f\n", p[0], p[1], p[2]);
	printf("range %.3f m along %.6f %.6f %.6f from %.4f %.4f %.4f\n", r * 1e-3, d[0], d[1], d[2], g.centre[0],
	       g.centre[1], g.centre[2]);
	return 0;
}

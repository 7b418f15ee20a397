/* projection.c - the mosaic's projections by name (projection.h). */
#include <errno.h>
#include <stddef.h>
#include <string.h>

#include "tofmosaic/common/projection.h"

const char *mosaic_projection_name(enum mosaic_projection p)
{
	switch (p) {
	case MOSAIC_CYLINDRICAL:
		return "cylindrical";
	case MOSAIC_SPHERICAL:
		return "spherical";
	case MOSAIC_PLANAR:
		return "planar";
	}
	return "?";
}

int mosaic_projection_parse(const char *name, enum mosaic_projection *out)
{
	static const enum mosaic_projection all[] = { MOSAIC_CYLINDRICAL, MOSAIC_SPHERICAL, MOSAIC_PLANAR };
	if (!name)
		return -EINVAL;
	for (size_t i = 0; i < sizeof(all) / sizeof(all[0]); i++)
		if (strcmp(name, mosaic_projection_name(all[i])) == 0) {
			*out = all[i];
			return 0;
		}
	return -EINVAL;
}

/* projection.h - the mosaic's projections by name (common): what the
 * config's [commands] projections and a start command name, and what the
 * mosaic (mosaic.h) draws. Here, below both, so that the config table need
 * not reach up into vision to check a name. */
#ifndef TOFMOSAIC_PROJECTION_H
#define TOFMOSAIC_PROJECTION_H

#ifdef __cplusplus
extern "C" {
#endif

enum mosaic_projection {
	MOSAIC_CYLINDRICAL = 1,
	MOSAIC_SPHERICAL = 2,
	MOSAIC_PLANAR = 3,
};

/* "cylindrical", "spherical", "planar"; "?" for anything else. */
const char *mosaic_projection_name(enum mosaic_projection p);
/* 0 and *out set, or -EINVAL for an unknown name. */
int mosaic_projection_parse(const char *name, enum mosaic_projection *out);

#ifdef __cplusplus
}
#endif

#endif

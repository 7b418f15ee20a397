/* scene.h - the procedural worlds the simulated SR4000 looks at, and the
 * ray caster that answers "what is the true surface along this ray".
 *
 * Coordinates are the turntable frame at angle 0 (world), OpenCV-like:
 * x right, y down (the floor is at positive y), z forward, metres.
 *
 *   room    a furnished room, 7.0 x 5.5 x 2.7 m; the turntable axis (world
 *           origin) stands 1.3 m above the floor, off centre: surfaces from
 *           0.8 m (a cabinet behind and to the right) to 5.7 m (the front
 *           right corner). Walls, floor, ceiling, cabinets, a table with a
 *           box, a bookcase with books, a pillar, a whiteboard, a radiator.
 *           Textured in surface coordinates: posters, a checkerboard, a
 *           window, bricks, tiles, wood, spots; the left wall and parts of
 *           the front and right walls are plain (uniform reflectance, no
 *           features at all).
 *   lowtex  the same room with almost every surface plain: only two
 *           low-contrast posters remain, and the bookcase has closed doors
 *           (rows of books are texture too).
 *   wall    one plane z = 2.0 m, 40 m x 40 m, lightly textured (smooth
 *           +-4 % reflectance blotches, no strong features): it fills the
 *           view for pans up to +-60 deg.
 *
 * A scene is a pure function of (name, seed): the same pair gives the same
 * surfaces and textures everywhere. The layout of a named scene is fixed;
 * the seed chooses its textures (poster content, brick and tile shades,
 * wood grain, wall colours) and the books on the shelves. Read-only after creation, so any number of
 * threads may cast rays into one scene. */
#ifndef TOFMOSAIC_SIM_SCENE_H
#define TOFMOSAIC_SIM_SCENE_H

#include <stdint.h>

struct scene;

struct scene_hit {
	double dist;          /* along the ray to the surface [m] (dir is a unit vector) */
	double point[3];      /* where, world frame */
	double normal[3];     /* unit surface normal, turned to face the ray's origin */
	double reflectance;   /* diffuse (Lambertian) reflectance at the SR4000's 850 nm, 0.05 .. 0.95 */
	uint32_t surface;     /* stable id of the face that was hit (one per box face / cylinder part) */
};

/* Builds scene name ("room", "lowtex", "wall") for seed. Returns NULL with
 * errno EINVAL for an unknown name, ENOMEM when out of memory. Free with
 * scene_free(). */
struct scene *scene_create(const char *name, unsigned seed);
void scene_free(struct scene *s);

/* The names scene_create() knows, NULL-terminated. */
const char *const *scene_names(void);

/* Casts the ray origin + t dir (dir a unit vector, t > 1e-9) and reports
 * the nearest surface. Returns 1 with *hit filled, 0 when the ray leaves
 * the scene without meeting anything (*hit untouched). */
int scene_raycast(const struct scene *s, const double origin[3], const double dir[3],
		  struct scene_hit *hit);

/* For many rays from one origin (a camera tile): the primitives whose
 * bounding sphere meets the cone (origin, unit axis, half angle [rad]).
 * Rays inside that cone may then be cast against this list only. When more
 * than SCENE_CULL_MAX primitives qualify, n is -1 and casts against the list
 * fall back to the whole scene. */
#define SCENE_CULL_MAX 96

struct scene_cull {
	int n;
	uint16_t prim[SCENE_CULL_MAX];
};

void scene_cull_cone(const struct scene *s, const double origin[3], const double axis[3],
		     double half_angle, struct scene_cull *out);

/* scene_raycast() restricted to a cull list made for this origin and a
 * cone that contains dir. Same result, fewer tests. */
int scene_raycast_culled(const struct scene *s, const struct scene_cull *c, const double origin[3],
			 const double dir[3], struct scene_hit *hit);

#endif

/* scene.c - procedural scenes for the simulated SR4000 and the ray caster.
 *
 * Geometry is boxes and vertical cylinders. One "enclosure" box (the room
 * itself) is seen from inside and tested on every ray; everything else sits
 * in a bounding-volume hierarchy, so a ray costs a handful of slab tests
 * however much furniture there is.
 *
 * Textures are functions of surface coordinates (u, v) in metres: a base
 * pattern (plain, checker, brick, tile, wood, spots, blotches) with optional
 * decals on top (posters of random shapes, a checkerboard, a window). Every
 * random choice comes from the scene's own xoshiro stream (while building)
 * or from a stateless hash of the texture key and a lattice cell (while
 * shading), so a (name, seed) pair always gives the same world. */
#include <errno.h>
#include <math.h>
#include <stdbool.h>
#include <stdlib.h>
#include <string.h>

#include "sim/rng.h"
#include "sim/scene.h"

#define MAX_PRIMS 256
#define MAX_TEX 256
#define MAX_DECALS 64
#define MAX_SHAPES 1024
#define MAX_BVH (2 * MAX_PRIMS)
#define BVH_LEAF 4
#define RHO_MIN 0.05
#define RHO_MAX 0.95
#define T_MIN 1e-9

enum prim_kind { PRIM_BOX, PRIM_CYL };

struct prim {
	enum prim_kind kind;
	double lo[3], hi[3];      /* the box; for a cylinder its bounding box (y from lo[1] to hi[1]) */
	double cx, cz, r;         /* cylinder about a vertical axis */
	uint16_t tex[6];          /* box: faces -x +x -y +y -z +z; cylinder: [0] side, [1] caps */
};

enum tex_kind { TEX_PLAIN, TEX_CHECKER, TEX_BRICK, TEX_TILE, TEX_WOOD, TEX_SPOTS, TEX_BLOTCH };

struct tex {
	enum tex_kind kind;
	double base;              /* field reflectance */
	double alt;               /* second colour: checker, mortar, grout, seams, dots */
	double sx, sy;            /* cell size [m] (brick/tile/plank length, height) */
	double line;              /* mortar / grout / seam width [m] */
	double var;               /* per-cell reflectance spread (+-) */
	uint64_t key;             /* hash key for per-cell randomness */
	int dec_first, dec_count; /* decals, drawn over the pattern */
};

enum shape_kind { SHAPE_RECT, SHAPE_ELLIPSE, SHAPE_RING };

struct shape {
	enum shape_kind kind;
	double cu, cv;            /* centre */
	double hu, hv;            /* half sizes (semi-axes) */
	double c, s;              /* rotation */
	double refl;
};

struct decal {
	double u0, v0, u1, v1;    /* rectangle in the face's (u, v) */
	double bg;                /* reflectance behind the shapes */
	double border, border_refl; /* frame width [m] (0: none) */
	double checker, alt;      /* > 0: the inside is a checkerboard bg / alt of this cell size */
	int shape_first, shape_count; /* later shapes are drawn over earlier ones */
};

struct bvh_node {
	double lo[3], hi[3];
	int first;                /* leaf: into order[]; inner: left child (right = first + 1) */
	int count;                /* > 0: leaf */
	int axis;                 /* inner: split axis */
};

struct scene {
	int nprims, ntex, ndecals, nshapes, nnodes;
	int enclosure;            /* prim seen from inside, tested on every ray; -1 if none */
	bool overflow;
	struct rng rng;           /* used while building only */
	struct prim prims[MAX_PRIMS];
	struct tex tex[MAX_TEX];
	struct decal decals[MAX_DECALS];
	struct shape shapes[MAX_SHAPES];
	struct bvh_node nodes[MAX_BVH];
	int order[MAX_PRIMS];
};

static const char *const names[] = { "room", "lowtex", "wall", NULL };

const char *const *scene_names(void)
{
	return names;
}

/* --- shading ------------------------------------------------------------ */

static double clamp_rho(double r)
{
	return r < RHO_MIN ? RHO_MIN : r > RHO_MAX ? RHO_MAX : r;
}

/* floor() without the libm call (the hot path shades ~200k points a frame);
 * exact for |x| < 2^52 */
static inline double ffloor(double x)
{
	double t = (double)(int64_t)x;
	return t > x ? t - 1.0 : t;
}

/* A smooth periodic wave of period 1 in -1 .. 1, sine-like (a smoothed
 * triangle), for wood grain without sin(). */
static inline double wave(double x)
{
	double f = x - ffloor(x);                 /* 0 .. 1 */
	double y = f < 0.5 ? 4.0 * f - 1.0 : 3.0 - 4.0 * f;   /* triangle -1 .. 1 */
	return y * (1.5 - 0.5 * y * y);           /* smoothed to a sine-like shape */
}

/* A cheaper lattice hash than rng_hash2 for the noise octaves (lowbias32). */
static inline double lattice(uint32_t key, int64_t i, int64_t j)
{
	uint32_t x = key + (uint32_t)i * 0x9e3779b1u + (uint32_t)j * 0x85ebca77u;
	x ^= x >> 16;
	x *= 0x7feb352du;
	x ^= x >> 15;
	x *= 0x846ca68bu;
	x ^= x >> 16;
	return (double)x * 0x1p-32;
}

static double value_noise(uint64_t key, double x, double y)
{
	double fx = ffloor(x), fy = ffloor(y);
	int64_t i = (int64_t)fx, j = (int64_t)fy;
	double tx = x - fx, ty = y - fy;
	tx = tx * tx * (3.0 - 2.0 * tx);
	ty = ty * ty * (3.0 - 2.0 * ty);
	uint32_t k = (uint32_t)(key ^ (key >> 32));
	double a = lattice(k, i, j), b = lattice(k, i + 1, j);
	double c = lattice(k, i, j + 1), d = lattice(k, i + 1, j + 1);
	return a + (b - a) * tx + (c - a) * ty + (a - b - c + d) * tx * ty;
}

/* 0 .. 1, smooth, three octaves */
static double fbm(uint64_t key, double x, double y)
{
	return 0.5 * value_noise(key, x, y) + 0.3 * value_noise(key ^ 0x51, 2.03 * x, 2.03 * y) +
	       0.2 * value_noise(key ^ 0xa7, 4.11 * x, 4.11 * y);
}

static bool in_shape(const struct shape *sh, double u, double v)
{
	double du = u - sh->cu, dv = v - sh->cv;
	double lu = sh->c * du + sh->s * dv, lv = -sh->s * du + sh->c * dv;
	if (sh->kind == SHAPE_RECT)
		return fabs(lu) <= sh->hu && fabs(lv) <= sh->hv;
	double q = (lu * lu) / (sh->hu * sh->hu) + (lv * lv) / (sh->hv * sh->hv);
	return sh->kind == SHAPE_ELLIPSE ? q <= 1.0 : q <= 1.0 && q >= 0.36;
}

static double decal_eval(const struct scene *s, const struct decal *d, double u, double v)
{
	if (d->border > 0 && (u - d->u0 < d->border || d->u1 - u < d->border ||
			      v - d->v0 < d->border || d->v1 - v < d->border))
		return d->border_refl;
	for (int i = d->shape_count - 1; i >= 0; i--) {
		const struct shape *sh = &s->shapes[d->shape_first + i];
		if (in_shape(sh, u, v))
			return sh->refl;
	}
	if (d->checker > 0) {
		int64_t i = (int64_t)ffloor((u - d->u0 - d->border) / d->checker);
		int64_t j = (int64_t)ffloor((v - d->v0 - d->border) / d->checker);
		return ((i + j) & 1) ? d->alt : d->bg;
	}
	return d->bg;
}

static double tex_eval(const struct scene *s, const struct tex *t, double u, double v)
{
	for (int i = 0; i < t->dec_count; i++) {
		const struct decal *d = &s->decals[t->dec_first + i];
		if (u >= d->u0 && u <= d->u1 && v >= d->v0 && v <= d->v1)
			return clamp_rho(decal_eval(s, d, u, v));
	}
	double r = t->base;
	switch (t->kind) {
	case TEX_PLAIN:
		break;
	case TEX_CHECKER: {
		int64_t i = (int64_t)ffloor(u / t->sx), j = (int64_t)ffloor(v / t->sy);
		r = ((i + j) & 1) ? t->alt : t->base;
		break;
	}
	case TEX_BRICK:
	case TEX_TILE: {
		double fr = ffloor(v / t->sy);
		int64_t row = (int64_t)fr;
		double uu = u + (t->kind == TEX_BRICK && (row & 1) ? 0.5 * t->sx : 0.0);
		double fc = ffloor(uu / t->sx);
		double fu = uu - fc * t->sx, fv = v - fr * t->sy;
		if (fu < t->line || fv < t->line)
			r = t->alt;
		else
			r = t->base + t->var * (2.0 * rng_hash2(t->key, (int64_t)fc, row) - 1.0);
		break;
	}
	case TEX_WOOD: {
		/* planks of height sy running along u, staggered ends every sx */
		double fp = ffloor(v / t->sy);
		int64_t plank = (int64_t)fp;
		double fv = v - fp * t->sy;
		double uu = u + t->sx * rng_hash2(t->key, plank, 7);
		double fs = ffloor(uu / t->sx);
		double fu = uu - fs * t->sx;
		if (fv < t->line || fu < t->line) {
			r = t->alt;
			break;
		}
		double grain = wave(3.0 * fv / t->sy + 1.7 * value_noise(t->key, 0.9 * u, 0.37 * (double)plank));
		r = t->base * (1.0 + 0.14 * grain) + t->var * (2.0 * rng_hash2(t->key ^ 0x33, (int64_t)fs, plank) - 1.0);
		break;
	}
	case TEX_SPOTS: {
		double fi = ffloor(u / t->sx), fj = ffloor(v / t->sx);
		int64_t i = (int64_t)fi, j = (int64_t)fj;
		if (rng_hash2(t->key, i, j) < 0.65) {
			double cu = (fi + 0.3 + 0.4 * rng_hash2(t->key ^ 1, i, j)) * t->sx;
			double cv = (fj + 0.3 + 0.4 * rng_hash2(t->key ^ 2, i, j)) * t->sx;
			double rad = (0.14 + 0.16 * rng_hash2(t->key ^ 3, i, j)) * t->sx;
			if ((u - cu) * (u - cu) + (v - cv) * (v - cv) < rad * rad)
				r = rng_hash2(t->key ^ 4, i, j) < 0.75 ? t->alt : 1.0 - t->alt;
		}
		break;
	}
	case TEX_BLOTCH:
		r = t->base + t->var * (2.0 * fbm(t->key, u / t->sx, v / t->sx) - 1.0);
		break;
	}
	return clamp_rho(r);
}

/* Surface coordinates: walls (u horizontal, v = y down), floors (x, z). */
static void face_uv(const struct prim *p, int face, const double x[3], double *u, double *v)
{
	if (p->kind == PRIM_CYL) {
		if (face == 0) {
			*u = p->r * atan2(x[0] - p->cx, x[2] - p->cz);
			*v = x[1];
		} else {
			*u = x[0];
			*v = x[2];
		}
		return;
	}
	switch (face / 2) {
	case 0: *u = x[2]; *v = x[1]; break;
	case 1: *u = x[0]; *v = x[2]; break;
	default: *u = x[0]; *v = x[1]; break;
	}
}

/* --- intersection ---------------------------------------------------------- */

/* Slab test; returns whether the ray's line meets the box, with the entry
 * and exit parameters and the axes that set them. Branch-free min/max (the
 * compiler's minsd/maxsd), the axes found afterwards. */
static inline bool slab(const double lo[3], const double hi[3], const double o[3], const double inv[3],
			double *tn, double *tf, int *an, int *af)
{
	double a[3], b[3];
	for (int k = 0; k < 3; k++) {
		double t0 = (lo[k] - o[k]) * inv[k], t1 = (hi[k] - o[k]) * inv[k];
		a[k] = t0 < t1 ? t0 : t1;
		b[k] = t0 < t1 ? t1 : t0;
	}
	double tnear = a[0] > a[1] ? a[0] : a[1];
	tnear = a[2] > tnear ? a[2] : tnear;
	double tfar = b[0] < b[1] ? b[0] : b[1];
	tfar = b[2] < tfar ? b[2] : tfar;
	*tn = tnear;
	*tf = tfar;
	*an = tnear == a[0] ? 0 : tnear == a[1] ? 1 : 2;
	*af = tfar == b[0] ? 0 : tfar == b[1] ? 1 : 2;
	return tnear <= tfar;
}

static inline bool node_hit(const struct bvh_node *n, const double o[3], const double inv[3], double best)
{
	/* ternaries, not fmin/fmax: those are libm calls for their NaN rules */
	double tnear = T_MIN, tfar = best;
	for (int k = 0; k < 3; k++) {
		double t0 = (n->lo[k] - o[k]) * inv[k], t1 = (n->hi[k] - o[k]) * inv[k];
		double a = t0 < t1 ? t0 : t1, b = t0 < t1 ? t1 : t0;
		tnear = a > tnear ? a : tnear;
		tfar = b < tfar ? b : tfar;
	}
	return tnear <= tfar;
}

static bool hit_box(const struct prim *p, const double o[3], const double inv[3], double best,
		    double *t, int *face)
{
	double tn, tf;
	int an, af;
	if (!slab(p->lo, p->hi, o, inv, &tn, &tf, &an, &af) || tf <= T_MIN)
		return false;
	if (tn > T_MIN) {           /* from outside: the entry face */
		if (tn >= best)
			return false;
		*t = tn;
		*face = 2 * an + (inv[an] < 0 ? 1 : 0);
	} else {                    /* from inside (the room): the exit face */
		if (tf >= best)
			return false;
		*t = tf;
		*face = 2 * af + (inv[af] >= 0 ? 1 : 0);
	}
	return true;
}

static bool hit_cyl(const struct prim *p, const double o[3], const double d[3], double best,
		    double *t, int *part)
{
	double ox = o[0] - p->cx, oz = o[2] - p->cz;
	double tb = best;
	bool found = false;
	double a = d[0] * d[0] + d[2] * d[2];
	if (a > 1e-18) {
		double b = ox * d[0] + oz * d[2], c = ox * ox + oz * oz - p->r * p->r;
		double disc = b * b - a * c;
		if (disc >= 0) {
			double sq = sqrt(disc);
			double roots[2] = { (-b - sq) / a, (-b + sq) / a };
			for (int i = 0; i < 2; i++) {
				double tt = roots[i];
				if (tt <= T_MIN || tt >= tb)
					continue;
				double y = o[1] + tt * d[1];
				if (y >= p->lo[1] && y <= p->hi[1]) {
					tb = tt;
					*part = 0;
					found = true;
					break;
				}
			}
		}
	}
	if (fabs(d[1]) > 1e-18) {
		for (int i = 0; i < 2; i++) {
			double y = i ? p->hi[1] : p->lo[1];
			double tt = (y - o[1]) / d[1];
			if (tt <= T_MIN || tt >= tb)
				continue;
			double px = ox + tt * d[0], pz = oz + tt * d[2];
			if (px * px + pz * pz <= p->r * p->r) {
				tb = tt;
				*part = 1;
				found = true;
			}
		}
	}
	*t = tb;
	return found;
}

static bool hit_prim(const struct prim *p, const double o[3], const double d[3], const double inv[3],
		     double best, double *t, int *face)
{
	return p->kind == PRIM_BOX ? hit_box(p, o, inv, best, t, face) : hit_cyl(p, o, d, best, t, face);
}

/* Fills hit for the nearest intersection t with face bf of prim bp. */
static void shade(const struct scene *s, int bp, int bf, double t, const double o[3], const double d[3],
		  struct scene_hit *hit)
{
	const struct prim *p = &s->prims[bp];
	hit->dist = t;
	for (int k = 0; k < 3; k++)
		hit->point[k] = o[k] + t * d[k];
	double *nrm = hit->normal;
	if (p->kind == PRIM_CYL && bf == 0) {
		nrm[0] = (hit->point[0] - p->cx) / p->r;
		nrm[1] = 0;
		nrm[2] = (hit->point[2] - p->cz) / p->r;
	} else {
		int axis = p->kind == PRIM_CYL ? 1 : bf / 2;
		nrm[0] = nrm[1] = nrm[2] = 0;
		nrm[axis] = 1;
	}
	if (nrm[0] * d[0] + nrm[1] * d[1] + nrm[2] * d[2] > 0)
		for (int k = 0; k < 3; k++)
			nrm[k] = -nrm[k];
	double u, v;
	face_uv(p, bf, hit->point, &u, &v);
	hit->reflectance = tex_eval(s, &s->tex[p->tex[bf]], u, v);
	hit->surface = (uint32_t)bp * 8u + (uint32_t)bf;
}

static void inverse_dir(const double d[3], double inv[3])
{
	for (int k = 0; k < 3; k++)
		inv[k] = 1.0 / (d[k] != 0.0 ? d[k] : 1e-300);
}

int scene_raycast(const struct scene *s, const double o[3], const double d[3], struct scene_hit *hit)
{
	double inv[3];
	inverse_dir(d, inv);
	double best = INFINITY, t;
	int bp = -1, bf = 0, face;

	if (s->enclosure >= 0 && hit_prim(&s->prims[s->enclosure], o, d, inv, best, &t, &face)) {
		best = t;
		bp = s->enclosure;
		bf = face;
	}
	int stack[64], sp = 0;
	if (s->nnodes > 0)
		stack[sp++] = 0;
	while (sp > 0) {
		const struct bvh_node *n = &s->nodes[stack[--sp]];
		if (!node_hit(n, o, inv, best))
			continue;
		if (n->count > 0) {
			for (int i = 0; i < n->count; i++) {
				int pi = s->order[n->first + i];
				if (hit_prim(&s->prims[pi], o, d, inv, best, &t, &face)) {
					best = t;
					bp = pi;
					bf = face;
				}
			}
			continue;
		}
		/* near child last, so it is popped first */
		bool neg = d[n->axis] < 0;
		stack[sp++] = n->first + (neg ? 0 : 1);
		stack[sp++] = n->first + (neg ? 1 : 0);
	}
	if (bp < 0)
		return 0;
	shade(s, bp, bf, best, o, d, hit);
	return 1;
}

void scene_cull_cone(const struct scene *s, const double o[3], const double axis[3], double half_angle,
		     struct scene_cull *out)
{
	out->n = 0;
	for (int i = 0; i < s->nprims; i++) {
		if (i == s->enclosure)
			continue;
		const struct prim *p = &s->prims[i];
		double v[3], r2 = 0, l2 = 0, dot = 0;
		for (int k = 0; k < 3; k++) {
			double h = 0.5 * (p->hi[k] - p->lo[k]);
			v[k] = 0.5 * (p->hi[k] + p->lo[k]) - o[k];
			r2 += h * h;
			l2 += v[k] * v[k];
			dot += v[k] * axis[k];
		}
		bool in = l2 <= r2;
		if (!in) {
			double l = sqrt(l2);
			double ang = acos(fmax(-1.0, fmin(1.0, dot / l)));
			in = ang <= half_angle + asin(sqrt(r2) / l);
		}
		if (!in)
			continue;
		if (out->n >= SCENE_CULL_MAX) {
			out->n = -1;
			return;
		}
		out->prim[out->n++] = (uint16_t)i;
	}
}

int scene_raycast_culled(const struct scene *s, const struct scene_cull *c, const double o[3],
			 const double d[3], struct scene_hit *hit)
{
	if (c->n < 0)
		return scene_raycast(s, o, d, hit);
	double inv[3];
	inverse_dir(d, inv);
	double best = INFINITY, t;
	int bp = -1, bf = 0, face;
	if (s->enclosure >= 0 && hit_prim(&s->prims[s->enclosure], o, d, inv, best, &t, &face)) {
		best = t;
		bp = s->enclosure;
		bf = face;
	}
	for (int i = 0; i < c->n; i++) {
		int pi = c->prim[i];
		if (hit_prim(&s->prims[pi], o, d, inv, best, &t, &face)) {
			best = t;
			bp = pi;
			bf = face;
		}
	}
	if (bp < 0)
		return 0;
	shade(s, bp, bf, best, o, d, hit);
	return 1;
}

/* --- building ---------------------------------------------------------------- */

static int add_tex(struct scene *s, struct tex t)
{
	if (s->ntex >= MAX_TEX) {
		s->overflow = true;
		return 0;
	}
	t.key = rng_next(&s->rng);
	t.dec_first = s->ndecals;
	t.dec_count = 0;
	s->tex[s->ntex] = t;
	return s->ntex++;
}

static int plain(struct scene *s, double rho)
{
	return add_tex(s, (struct tex){ .kind = TEX_PLAIN, .base = rho });
}

/* Decals of one texture must be added one after the other. */
static struct decal *add_decal(struct scene *s, int ti, struct decal d)
{
	struct tex *t = &s->tex[ti];
	if (s->ndecals >= MAX_DECALS || (t->dec_count > 0 && t->dec_first + t->dec_count != s->ndecals)) {
		s->overflow = true;
		return NULL;
	}
	if (t->dec_count == 0)
		t->dec_first = s->ndecals;
	t->dec_count++;
	d.shape_first = s->nshapes;
	d.shape_count = 0;
	s->decals[s->ndecals] = d;
	return &s->decals[s->ndecals++];
}

static void add_shape(struct scene *s, struct decal *d, struct shape sh)
{
	if (!d || s->nshapes >= MAX_SHAPES || d->shape_first + d->shape_count != s->nshapes) {
		s->overflow = true;
		return;
	}
	s->shapes[s->nshapes++] = sh;
	d->shape_count++;
}

static struct shape rect(double u0, double v0, double u1, double v1, double refl)
{
	return (struct shape){ .kind = SHAPE_RECT, .cu = 0.5 * (u0 + u1), .cv = 0.5 * (v0 + v1),
			       .hu = 0.5 * fabs(u1 - u0), .hv = 0.5 * fabs(v1 - v0), .c = 1, .s = 0,
			       .refl = refl };
}

/* A poster or painting: high-contrast blobs, rings and rectangles on a
 * light or dark ground, in a dark frame. contrast < 1 fades every shape
 * towards the ground (lowtex). */
static void add_poster(struct scene *s, int ti, double u0, double v0, double u1, double v1,
		       int nshapes, double contrast)
{
	struct rng *r = &s->rng;
	double bg = rng_uniform(r) < 0.5 ? rng_range(r, 0.12, 0.3) : rng_range(r, 0.7, 0.9);
	double border = contrast >= 0.5 ? 0.025 : 0;
	struct decal *d = add_decal(s, ti, (struct decal){ .u0 = u0, .v0 = v0, .u1 = u1, .v1 = v1, .bg = bg,
							   .border = border, .border_refl = 0.1 });
	for (int i = 0; i < nshapes; i++) {
		struct shape sh;
		double k = rng_uniform(r);
		sh.kind = k < 0.45 ? SHAPE_RECT : k < 0.85 ? SHAPE_ELLIPSE : SHAPE_RING;
		sh.hu = rng_range(r, 0.03, 0.13);
		sh.hv = sh.hu * rng_range(r, 0.5, 1.6);
		sh.cu = rng_range(r, u0 + 0.5 * sh.hu, u1 - 0.5 * sh.hu);
		sh.cv = rng_range(r, v0 + 0.5 * sh.hv, v1 - 0.5 * sh.hv);
		double ang = rng_uniform(r) < 0.4 ? 0.0 : rng_range(r, 0, M_PI);
		sh.c = cos(ang);
		sh.s = sin(ang);
		double target = rng_uniform(r) < 0.5 ? rng_range(r, 0.06, 0.2) : rng_range(r, 0.75, 0.94);
		if (fabs(target - bg) < 0.3)      /* keep every shape visible against the ground */
			target = bg > 0.5 ? rng_range(r, 0.06, 0.2) : rng_range(r, 0.75, 0.94);
		sh.refl = bg + contrast * (target - bg);
		add_shape(s, d, sh);
	}
}

static void prim_bounds(struct prim *p)
{
	if (p->kind != PRIM_CYL)
		return;
	p->lo[0] = p->cx - p->r;
	p->hi[0] = p->cx + p->r;
	p->lo[2] = p->cz - p->r;
	p->hi[2] = p->cz + p->r;
}

static struct prim *add_box(struct scene *s, double x0, double y0, double z0, double x1, double y1,
			    double z1, int ti)
{
	if (s->nprims >= MAX_PRIMS) {
		s->overflow = true;
		return &s->prims[MAX_PRIMS - 1];
	}
	struct prim *p = &s->prims[s->nprims++];
	*p = (struct prim){ .kind = PRIM_BOX, .lo = { fmin(x0, x1), fmin(y0, y1), fmin(z0, z1) },
			    .hi = { fmax(x0, x1), fmax(y0, y1), fmax(z0, z1) } };
	for (int f = 0; f < 6; f++)
		p->tex[f] = (uint16_t)ti;
	return p;
}

static struct prim *add_cyl(struct scene *s, double cx, double cz, double r, double y0, double y1,
			    int side, int caps)
{
	if (s->nprims >= MAX_PRIMS) {
		s->overflow = true;
		return &s->prims[MAX_PRIMS - 1];
	}
	struct prim *p = &s->prims[s->nprims++];
	*p = (struct prim){ .kind = PRIM_CYL, .cx = cx, .cz = cz, .r = r,
			    .lo = { 0, fmin(y0, y1), 0 }, .hi = { 0, fmax(y0, y1), 0 } };
	p->tex[0] = (uint16_t)side;
	p->tex[1] = (uint16_t)caps;
	prim_bounds(p);
	return p;
}

enum { FACE_NX, FACE_PX, FACE_NY, FACE_PY, FACE_NZ, FACE_PZ };

/* Median split on the longest axis of the centroids; node ni covers
 * order[first .. first + count). */
static void bvh_build(struct scene *s, int ni, int first, int count)
{
	struct bvh_node *n = &s->nodes[ni];
	double clo[3] = { INFINITY, INFINITY, INFINITY }, chi[3] = { -INFINITY, -INFINITY, -INFINITY };
	for (int k = 0; k < 3; k++) {
		n->lo[k] = INFINITY;
		n->hi[k] = -INFINITY;
	}
	for (int i = first; i < first + count; i++) {
		const struct prim *p = &s->prims[s->order[i]];
		for (int k = 0; k < 3; k++) {
			n->lo[k] = fmin(n->lo[k], p->lo[k]);
			n->hi[k] = fmax(n->hi[k], p->hi[k]);
			double c = 0.5 * (p->lo[k] + p->hi[k]);
			clo[k] = fmin(clo[k], c);
			chi[k] = fmax(chi[k], c);
		}
	}
	n->first = first;
	n->count = count;
	n->axis = 0;
	if (count <= BVH_LEAF)
		return;
	int axis = 0;
	for (int k = 1; k < 3; k++)
		if (chi[k] - clo[k] > chi[axis] - clo[axis])
			axis = k;
	/* insertion sort by centroid: a few hundred prims at most, once */
	for (int i = first + 1; i < first + count; i++) {
		int pi = s->order[i], j = i - 1;
		double c = s->prims[pi].lo[axis] + s->prims[pi].hi[axis];
		while (j >= first && s->prims[s->order[j]].lo[axis] + s->prims[s->order[j]].hi[axis] > c) {
			s->order[j + 1] = s->order[j];
			j--;
		}
		s->order[j + 1] = pi;
	}
	int half = count / 2, child = s->nnodes;
	s->nnodes += 2;             /* the two children sit side by side */
	n->first = child;
	n->count = 0;
	n->axis = axis;
	bvh_build(s, child, first, half);
	bvh_build(s, child + 1, first + half, count - half);
}

static void build_wall(struct scene *s)
{
	int t = add_tex(s, (struct tex){ .kind = TEX_BLOTCH, .base = 0.6, .var = 0.04, .sx = 0.25 });
	add_box(s, -20, -20, 2.0, 20, 20, 2.2, t);
}

/* The room. World origin = the turntable axis, 1.3 m above the floor. */
static void build_room(struct scene *s, bool lowtex)
{
	struct rng *r = &s->rng;
	const double X0 = -2.6, X1 = 4.4, Y0 = -1.4, Y1 = 1.3, Z0 = -1.9, Z1 = 3.6;

	/* walls, floor, ceiling */
	int left = plain(s, rng_range(r, 0.68, 0.78));
	int right = plain(s, rng_range(r, 0.62, 0.72));
	int front = plain(s, rng_range(r, 0.72, 0.82));
	int back, floor_t, ceil_t;
	if (lowtex) {
		back = plain(s, 0.55);
		floor_t = plain(s, 0.42);
		ceil_t = plain(s, 0.8);
	} else {
		back = add_tex(s, (struct tex){ .kind = TEX_BRICK, .base = 0.42, .alt = 0.8, .sx = 0.24,
						.sy = 0.075, .line = 0.012, .var = 0.16 });
		floor_t = add_tex(s, (struct tex){ .kind = TEX_TILE, .base = 0.45, .alt = 0.75, .sx = 0.4,
						   .sy = 0.4, .line = 0.01, .var = 0.15 });
		ceil_t = add_tex(s, (struct tex){ .kind = TEX_TILE, .base = 0.8, .alt = 0.5, .sx = 0.6,
						  .sy = 0.6, .line = 0.02, .var = 0.03 });
	}
	/* each texture's decals are added one after the other (add_decal) */
	if (lowtex) {
		add_poster(s, front, -1.4, -0.75, -0.5, 0.0, 8, 0.08);
		add_poster(s, front, 0.4, -0.95, 1.3, -0.15, 8, 0.08);
	} else {
		add_poster(s, front, -1.4, -0.75, -0.5, 0.0, 14, 1.0);
		add_poster(s, front, 0.4, -0.95, 1.3, -0.15, 14, 1.0);
		/* a window: dark glass, light frame and mullions */
		struct decal *w = add_decal(s, front, (struct decal){ .u0 = 2.3, .v0 = -0.95, .u1 = 3.7, .v1 = 0.25,
								      .bg = 0.08, .border = 0.06, .border_refl = 0.88 });
		add_shape(s, w, rect(2.97, -0.95, 3.03, 0.25, 0.88));
		add_shape(s, w, rect(2.3, -0.38, 3.7, -0.32, 0.88));
		add_poster(s, right, 1.9, -0.95, 3.1, -0.05, 18, 1.0);
		/* a checkerboard target, 9 x 7 squares of 8 cm in a white margin */
		add_decal(s, right, (struct decal){ .u0 = -1.34, .v0 = -0.54, .u1 = -0.54, .v1 = 0.1,
						    .bg = 0.9, .alt = 0.08, .checker = 0.08, .border = 0.04,
						    .border_refl = 0.9 });
	}
	struct prim *room = add_box(s, X0, Y0, Z0, X1, Y1, Z1, left);
	room->tex[FACE_PX] = (uint16_t)right;
	room->tex[FACE_NY] = (uint16_t)ceil_t;
	room->tex[FACE_PY] = (uint16_t)floor_t;
	room->tex[FACE_NZ] = (uint16_t)back;
	room->tex[FACE_PZ] = (uint16_t)front;
	s->enclosure = (int)(room - s->prims);

	/* a wardrobe against the left wall, two doors with handles */
	int wood_light = lowtex ? plain(s, 0.5)
				: add_tex(s, (struct tex){ .kind = TEX_WOOD, .base = 0.5, .alt = 0.22, .sx = 2.5,
							   .sy = 0.5, .line = 0.006, .var = 0.03 });
	if (!lowtex) {
		struct decal *d = add_decal(s, wood_light, (struct decal){ .u0 = 0.4, .v0 = -0.65, .u1 = 1.9,
									   .v1 = 1.3, .bg = 0.52 });
		add_shape(s, d, rect(1.142, -0.65, 1.158, 1.3, 0.12));
		add_shape(s, d, rect(1.06, 0.05, 1.1, 0.35, 0.1));
		add_shape(s, d, rect(1.2, 0.05, 1.24, 0.35, 0.1));
		add_shape(s, d, rect(0.4, 1.15, 1.9, 1.17, 0.15));
	}
	struct prim *wardrobe = add_box(s, -2.6, -0.65, 0.4, -2.05, 1.3, 1.9, plain(s, 0.45));
	wardrobe->tex[FACE_PX] = (uint16_t)wood_light;

	/* a sideboard under the posters, three drawers; a vase on it */
	int drawers = plain(s, 0.36);
	if (!lowtex) {
		struct decal *d = add_decal(s, drawers, (struct decal){ .u0 = -1.55, .v0 = 0.45, .u1 = 0.35,
									.v1 = 1.3, .bg = 0.36 });
		for (int i = 0; i < 3; i++) {
			double a = -1.55 + i * (1.9 / 3.0);
			add_shape(s, d, rect(a + 0.02, 0.5, a + 1.9 / 3.0 - 0.02, 1.2, 0.16));
			add_shape(s, d, rect(a + 0.035, 0.515, a + 1.9 / 3.0 - 0.035, 1.185, rng_range(r, 0.3, 0.45)));
			add_shape(s, d, (struct shape){ .kind = SHAPE_ELLIPSE, .cu = a + 0.95 / 3.0 + 0.01, .cv = 0.64,
							.hu = 0.035, .hv = 0.035, .c = 1, .refl = 0.9 });
		}
	}
	struct prim *sideboard = add_box(s, -1.55, 0.45, 3.1, 0.35, 1.3, 3.6, plain(s, 0.58));
	sideboard->tex[FACE_NZ] = (uint16_t)drawers;
	add_cyl(s, -0.9, 3.35, 0.08, 0.13, 0.45, lowtex ? plain(s, 0.6)
							: add_tex(s, (struct tex){ .kind = TEX_CHECKER, .base = 0.85,
										   .alt = 0.2, .sx = 0.1, .sy = 0.08 }),
		plain(s, 0.6));

	/* a table with a printed box on it */
	int table_top = lowtex ? plain(s, 0.4)
			       : add_tex(s, (struct tex){ .kind = TEX_WOOD, .base = 0.4, .alt = 0.18, .sx = 1.3,
							  .sy = 0.2, .line = 0.005, .var = 0.04 });
	int legs = plain(s, 0.22);
	struct prim *top = add_box(s, 0.6, 0.51, 1.4, 1.8, 0.55, 2.2, legs);
	top->tex[FACE_NY] = (uint16_t)table_top;
	for (int i = 0; i < 4; i++) {
		double x = i & 1 ? 1.7 : 0.65, z = i & 2 ? 2.1 : 1.45;
		add_box(s, x, 0.55, z, x + 0.05, 1.3, z + 0.05, legs);
	}
	add_box(s, 1.0, 0.3, 1.65, 1.3, 0.51, 1.9,
		lowtex ? plain(s, 0.5)
		       : add_tex(s, (struct tex){ .kind = TEX_CHECKER, .base = 0.88, .alt = 0.1, .sx = 0.05,
						  .sy = 0.05 }));

	/* a bookcase against the right wall, four shelves of books */
	int shelf_t = plain(s, 0.5);
	const double bx0 = 4.05, bz0 = 0.1, bz1 = 1.5;
	add_box(s, bx0, -0.75, bz0, X1, Y1, bz0 + 0.03, shelf_t);
	add_box(s, bx0, -0.75, bz1 - 0.03, X1, Y1, bz1, shelf_t);
	add_box(s, bx0, -0.75, bz0 + 0.03, X1, -0.725, bz1 - 0.03, shelf_t);
	add_box(s, bx0, 1.2, bz0 + 0.03, X1, Y1, bz1 - 0.03, shelf_t);
	const double boards[3] = { -0.25, 0.25, 0.75 };
	for (int i = 0; i < 3; i++)
		add_box(s, bx0, boards[i], bz0 + 0.03, X1, boards[i] + 0.025, bz1 - 0.03, shelf_t);
	const double bottoms[4] = { -0.25, 0.25, 0.75, 1.2 };
	const double tops[4] = { -0.725, -0.225, 0.275, 0.775 };
	if (lowtex)                 /* closed doors: rows of books are texture too */
		add_box(s, bx0 - 0.02, -0.725, bz0 + 0.03, bx0, 1.2, bz1 - 0.03, shelf_t);
	for (int sh = 0; sh < 4 && !lowtex; sh++) {
		double z = bz0 + 0.03 + rng_range(r, 0.0, 0.05);
		for (;;) {
			double w = rng_range(r, 0.025, 0.075);
			if (rng_uniform(r) < 0.12)
				z += rng_range(r, 0.03, 0.12);
			if (z + w > bz1 - 0.035)
				break;
			double h = rng_range(r, 0.17, fmin(0.38, bottoms[sh] - tops[sh] - 0.03));
			double depth = rng_range(r, 0.16, 0.26);
			int bt = plain(s, rng_range(r, 0.08, 0.92));
			add_box(s, X1 - 0.02 - depth, bottoms[sh] - h, z, X1 - 0.02, bottoms[sh], z + w, bt);
			z += w + 0.002;
		}
	}

	/* a pillar */
	add_cyl(s, -1.0, 1.3, 0.16, Y0, Y1,
		lowtex ? plain(s, 0.7)
		       : add_tex(s, (struct tex){ .kind = TEX_CHECKER, .base = 0.78, .alt = 0.25, .sx = 0.1,
						  .sy = 0.1 }),
		plain(s, 0.7));

	/* a cabinet behind the camera and to its right, 0.8 m from it */
	int spots = lowtex ? plain(s, 0.55)
			   : add_tex(s, (struct tex){ .kind = TEX_SPOTS, .base = 0.55, .alt = 0.1, .sx = 0.12 });
	struct prim *cab = add_box(s, 0.45, -0.2, -1.35, 1.25, Y1, -0.75, plain(s, 0.5));
	cab->tex[FACE_PZ] = (uint16_t)spots;

	/* a radiator under the plain part of the left wall: vertical fins */
	add_box(s, X0, 0.45, -1.3, X0 + 0.1, 1.05, -0.1,
		lowtex ? plain(s, 0.7)
		       : add_tex(s, (struct tex){ .kind = TEX_CHECKER, .base = 0.8, .alt = 0.3, .sx = 0.05,
						  .sy = 100.0 }));

	/* a whiteboard on the back wall, with marker scribbles */
	int board = plain(s, 0.86);
	if (!lowtex) {
		struct decal *d = add_decal(s, board, (struct decal){ .u0 = -2.2, .v0 = -0.7, .u1 = -0.9,
								      .v1 = 0.2, .bg = 0.86, .border = 0.03,
								      .border_refl = 0.3 });
		for (int i = 0; i < 10; i++) {
			double cu = rng_range(r, -2.05, -1.05), cv = rng_range(r, -0.55, 0.05);
			double ang = rng_range(r, 0, M_PI);
			add_shape(s, d, (struct shape){ .kind = SHAPE_RECT, .cu = cu, .cv = cv,
							.hu = rng_range(r, 0.05, 0.15), .hv = 0.012, .c = cos(ang),
							.s = sin(ang), .refl = 0.12 });
		}
	}
	add_box(s, -2.2, -0.7, Z0 + 0.01, -0.9, 0.2, Z0 + 0.03, board);
}

struct scene *scene_create(const char *name, unsigned seed)
{
	int which = -1;
	for (int i = 0; names[i]; i++)
		if (name && strcmp(name, names[i]) == 0)
			which = i;
	if (which < 0) {
		errno = EINVAL;
		return NULL;
	}
	struct scene *s = calloc(1, sizeof(*s));
	if (!s) {
		errno = ENOMEM;
		return NULL;
	}
	s->enclosure = -1;
	rng_seed(&s->rng, seed, 0x5ce4e000u + (unsigned)which);
	switch (which) {
	case 0: build_room(s, false); break;
	case 1: build_room(s, true); break;
	default: build_wall(s); break;
	}
	if (s->overflow) {          /* a builder bug, not a runtime condition */
		free(s);
		errno = ENOMEM;
		return NULL;
	}
	int n = 0;
	for (int i = 0; i < s->nprims; i++)
		if (i != s->enclosure)
			s->order[n++] = i;
	if (n > 0) {
		s->nnodes = 1;
		bvh_build(s, 0, 0, n);
	}
	return s;
}

void scene_free(struct scene *s)
{
	free(s);
}

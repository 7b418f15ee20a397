/* rng.h - the simulator's own random numbers: splitmix64 to seed,
 * xoshiro256** to draw, and a stateless hash for procedural textures.
 *
 * Never rand(): a scene and its frames must be the same on every machine and
 * every run for one seed. Header-only (static inline) so that the scene and
 * the camera share one definition without a link-time symbol. */
#ifndef TOFMOSAIC_SIM_RNG_H
#define TOFMOSAIC_SIM_RNG_H

#include <math.h>
#include <stdint.h>

struct rng {
	uint64_t s[4];
};

static inline uint64_t rng_splitmix64(uint64_t *x)
{
	uint64_t z = (*x += 0x9e3779b97f4a7c15ull);
	z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
	z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
	return z ^ (z >> 31);
}

/* A stream per (a, b): e.g. (seed, frame number) or (seed, scene name hash). */
static inline void rng_seed(struct rng *r, uint64_t a, uint64_t b)
{
	uint64_t x = a * 0xd1342543de82ef95ull ^ rng_splitmix64(&b);
	for (int i = 0; i < 4; i++)
		r->s[i] = rng_splitmix64(&x);
}

static inline uint64_t rng_rotl(uint64_t x, int k)
{
	return (x << k) | (x >> (64 - k));
}

static inline uint64_t rng_next(struct rng *r)
{
	uint64_t *s = r->s;
	uint64_t out = rng_rotl(s[1] * 5, 7) * 9;
	uint64_t t = s[1] << 17;
	s[2] ^= s[0];
	s[3] ^= s[1];
	s[1] ^= s[2];
	s[0] ^= s[3];
	s[2] ^= t;
	s[3] = rng_rotl(s[3], 45);
	return out;
}

/* [0, 1) with 53 random bits */
static inline double rng_uniform(struct rng *r)
{
	return (double)(rng_next(r) >> 11) * 0x1p-53;
}

static inline double rng_range(struct rng *r, double lo, double hi)
{
	return lo + (hi - lo) * rng_uniform(r);
}

/* Two independent standard normals (Marsaglia's polar method). */
static inline void rng_gauss2(struct rng *r, double *g0, double *g1)
{
	double u, v, s;
	do {
		u = 2.0 * rng_uniform(r) - 1.0;
		v = 2.0 * rng_uniform(r) - 1.0;
		s = u * u + v * v;
	} while (s >= 1.0 || s == 0.0);
	double f = sqrt(-2.0 * log(s) / s);
	*g0 = u * f;
	*g1 = v * f;
}

/* Stateless: a uniform [0, 1) value for a lattice cell (i, j) under key. */
static inline double rng_hash2(uint64_t key, int64_t i, int64_t j)
{
	uint64_t x = key ^ ((uint64_t)i * 0x9e3779b97f4a7c15ull) ^ ((uint64_t)j * 0xc2b2ae3d27d4eb4full);
	return (double)(rng_splitmix64(&x) >> 11) * 0x1p-53;
}

#endif

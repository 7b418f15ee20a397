/* stats.h - the medians and maxima the bench tools print. Header-only:
 * every file in tests/tools is a program of its own. */
#ifndef TOFMOSAIC_TOOLS_STATS_H
#define TOFMOSAIC_TOOLS_STATS_H

#include <math.h>
#include <stdlib.h>
#include <string.h>

static inline int stats_cmp_double(const void *a, const void *b)
{
	double x = *(const double *)a, y = *(const double *)b;
	return x < y ? -1 : x > y;
}

/* Median of v[0..n-1] (v is not changed); NAN when n is 0. */
static inline double stats_median(const double *v, int n)
{
	if (n <= 0)
		return NAN;
	double *c = malloc((size_t)n * sizeof(*c));
	if (!c)
		return NAN;
	memcpy(c, v, (size_t)n * sizeof(*c));
	qsort(c, (size_t)n, sizeof(*c), stats_cmp_double);
	double m = n % 2 ? c[n / 2] : 0.5 * (c[n / 2 - 1] + c[n / 2]);
	free(c);
	return m;
}

static inline double stats_max(const double *v, int n)
{
	double m = n ? v[0] : NAN;
	for (int i = 1; i < n; i++)
		if (v[i] > m)
			m = v[i];
	return m;
}

#endif

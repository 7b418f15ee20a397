/* scanreg.c - a whole scan's registration: chain, extra edges, self
 * calibration, loop closure. The pairwise work is vis_register's; this
 * file decides which pairs to register and with which prior, and how much
 * each edge counts in the graph. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/clock.h"
#include "tofmosaic/geom.h"
#include "tofmosaic/scanreg.h"

/* A frame further than this from another (in commanded angle) shares too
 * little of the SR4000's 43.6° field of view to register to it. */
#define MAX_PAIR_DEG 30.0
/* The axis is estimated from this many good poses at most (a few pairs pin
 * it down; later ones only cost time). */
#define SELF_CALIB_MAX_POSES 8

struct scanreg {
	struct tm_intrinsics intr;
	struct vis_params p;
	struct vis_turntable calib;
	bool calib_given, calib_from_scan;
	struct vis_view *first, *prev, *prev2;
	int n, cap;
	struct tm_pose *poses;
	uint32_t *indices;
	int64_t *utimes;
	double *angles;
	bool *has_angle;
	int nedges, edge_cap;
	struct scanreg_edge *edges;
	bool chain_good;              /* every chain pair so far was decided by data */
	double total_ms, finish_ms;
	bool loop_closed;
	struct vis_loop_report loop;
};

struct scanreg *scanreg_new(const struct tm_intrinsics *intr, const struct vis_params *p,
			    const struct vis_turntable *calib, char *err, size_t errlen)
{
	if (!intr || intr->width <= 0 || intr->height <= 0 || !(intr->fx > 0) || !(intr->fy > 0)) {
		snprintf(err, errlen, "registration: camera model is not usable");
		errno = EINVAL;
		return NULL;
	}
	struct scanreg *r = calloc(1, sizeof(*r));
	if (!r) {
		snprintf(err, errlen, "registration: out of memory");
		errno = ENOMEM;
		return NULL;
	}
	r->intr = *intr;
	if (p)
		r->p = *p;
	else
		vis_params_default(&r->p);
	if (calib && calib->valid) {
		r->calib = *calib;
		r->calib_given = true;
	}
	r->chain_good = true;
	return r;
}

void scanreg_free(struct scanreg *r)
{
	if (!r)
		return;
	vis_view_free(r->first);
	if (r->prev != r->first)
		vis_view_free(r->prev);
	if (r->prev2 != r->first && r->prev2 != r->prev)
		vis_view_free(r->prev2);
	free(r->poses);
	free(r->indices);
	free(r->utimes);
	free(r->angles);
	free(r->has_angle);
	free(r->edges);
	free(r);
}

static int grow(struct scanreg *r)
{
	if (r->n < r->cap)
		return 0;
	int cap = r->cap ? r->cap * 2 : 32;
	struct tm_pose *p = realloc(r->poses, (size_t)cap * sizeof(*p));
	if (p)
		r->poses = p;
	uint32_t *ix = realloc(r->indices, (size_t)cap * sizeof(*ix));
	if (ix)
		r->indices = ix;
	int64_t *ut = realloc(r->utimes, (size_t)cap * sizeof(*ut));
	if (ut)
		r->utimes = ut;
	double *a = realloc(r->angles, (size_t)cap * sizeof(*a));
	if (a)
		r->angles = a;
	bool *h = realloc(r->has_angle, (size_t)cap * sizeof(*h));
	if (h)
		r->has_angle = h;
	if (!p || !ix || !ut || !a || !h)
		return -ENOMEM;
	r->cap = cap;
	return 0;
}

static int add_edge(struct scanreg *r, const struct scanreg_edge *e)
{
	if (r->nedges == r->edge_cap) {
		int cap = r->edge_cap ? r->edge_cap * 2 : 64;
		struct scanreg_edge *n = realloc(r->edges, (size_t)cap * sizeof(*n));
		if (!n)
			return -ENOMEM;
		r->edges = n;
		r->edge_cap = cap;
	}
	r->edges[r->nedges++] = *e;
	return 0;
}

/* The turntable's idea of frame b's pose in frame a. Frames without an
 * angle: "no motion", the best guess a replayed recording allows. */
static void prior_between(const struct scanreg *r, int a, double angle_b, bool has_b, struct tm_pose *out)
{
	if (!r->has_angle[a] || !has_b) {
		geom_pose_identity(out);
		return;
	}
	vis_turntable_prior(r->calib.valid ? &r->calib : NULL, r->angles[a], angle_b, out);
}

/* Frames without a commanded angle (imported recordings) come with no real
 * prior: "no motion" is only a starting point, so the search windows and the
 * gates open up to what a hand-held move between two recordings may be. */
#define UNKNOWN_PRIOR_GATE_DEG 30.0
#define UNKNOWN_PRIOR_GATE_M 0.5

void scanreg_pair_params(const struct vis_params *base, bool prior_known, struct vis_params *out)
{
	*out = *base;
	out->prior_unknown = !prior_known;
	if (!prior_known) {
		out->gate_rot_deg = fmax(base->gate_rot_deg, UNKNOWN_PRIOR_GATE_DEG);
		out->gate_trans_m = fmax(base->gate_trans_m, UNKNOWN_PRIOR_GATE_M);
	}
}

static int register_edge(struct scanreg *r, const struct vis_view *va, int a, const struct vis_view *vb, int b,
			 const struct tm_pose *prior, bool prior_known, struct scanreg_edge *e)
{
	struct vis_params p;
	scanreg_pair_params(&r->p, prior_known, &p);
	memset(e, 0, sizeof(*e));
	e->from = a;
	e->to = b;
	e->prior = *prior;
	e->status = vis_register(va, vb, prior, &p, &e->rel, &e->q);
	return e->status;
}

/* Until a calibration exists, fit one to the scan's own poses as soon as a
 * few pairs decided by data span enough angle. */
static bool maybe_self_calibrate(struct scanreg *r)
{
	if (r->calib_given || !r->chain_good || r->n < 4 || r->n > SELF_CALIB_MAX_POSES)
		return false;
	for (int i = 0; i < r->n; i++)
		if (!r->has_angle[i])
			return false;
	struct vis_turntable fit;
	if (vis_fit_turntable(r->poses, r->angles, r->n, &fit) < 0 || !fit.valid)
		return false;
	/* a fit that does not explain the poses is worse than the bare prior */
	if (fit.rms_deg > 0.3 || fit.rms_m > 0.01)
		return false;
	r->calib = fit;
	r->calib_from_scan = true;
	return true;
}

int scanreg_add(struct scanreg *r, const struct tm_frame *f, struct scanreg_step *out,
		char *err, size_t errlen)
{
	int64_t t0 = clock_mono_us();
	memset(out, 0, sizeof(*out));
	if (grow(r) < 0) {
		snprintf(err, errlen, "registration: out of memory");
		return -ENOMEM;
	}
	struct vis_view *v = vis_view_new(&r->intr, f, &r->p, err, errlen);
	if (!v)
		return -errno ? -errno : -EINVAL;

	int k = r->n;
	bool has = f->has_angle && isfinite(f->angle_deg);
	out->position = k;
	out->index = f->index;
	geom_pose_identity(&out->local);
	if (k == 0) {
		geom_pose_identity(&r->poses[0]);
		r->first = r->prev = v;
	} else {
		struct tm_pose prior;
		struct scanreg_edge e;
		prior_between(r, k - 1, f->angle_deg, has, &prior);
		int rc = register_edge(r, r->prev, k - 1, v, k, &prior, has && r->has_angle[k - 1], &e);
		if (rc < 0) {
			snprintf(err, errlen, "registration: frame %u to %u failed: %s", f->index,
				 r->indices[k - 1], strerror(-rc));
			vis_view_free(v);
			return rc;
		}
		e.used = true;
		if (add_edge(r, &e) < 0) {
			vis_view_free(v);
			snprintf(err, errlen, "registration: out of memory");
			return -ENOMEM;
		}
		if (rc != 0)
			r->chain_good = false;
		out->local = e.rel;
		out->q = e.q;
		geom_pose_compose(&r->poses[k - 1], &e.rel, &r->poses[k]);

		/* the frame before the previous one, when it still overlaps:
		 * started from the chain, which is better than the table */
		if (k >= 2 && r->prev2 && (!has || !r->has_angle[k - 2] ||
					   fabs(f->angle_deg - r->angles[k - 2]) <= MAX_PAIR_DEG)) {
			struct tm_pose guess, inv;
			geom_pose_inverse(&r->poses[k - 2], &inv);
			geom_pose_compose(&inv, &r->poses[k], &guess);
			rc = register_edge(r, r->prev2, k - 2, v, k, &guess, true, &e);
			e.used = rc == 0;
			if (rc >= 0)
				(void)add_edge(r, &e);
		}
		if (r->prev2 && r->prev2 != r->first)
			vis_view_free(r->prev2);
		r->prev2 = r->prev;
		r->prev = v;
	}
	r->indices[k] = f->index;
	r->utimes[k] = f->utime;
	r->angles[k] = has ? f->angle_deg : 0.0;
	r->has_angle[k] = has;
	r->n++;
	out->global = r->poses[k];
	out->self_calibrated = maybe_self_calibrate(r);
	r->total_ms += (double)(clock_mono_us() - t0) / 1000.0;
	return 0;
}

/* How much an edge counts: one decided by data is worth far more than the
 * turntable's word, so that loop closure moves the fallbacks, not the rest. */
static void edge_weights(const struct scanreg_edge *e, double *w_rot, double *w_trans)
{
	double sr = TM_DEG2RAD(0.02), st = 0.001;
	if (e->status != 0) {
		sr = TM_DEG2RAD(1.0);
		st = 0.02;
	}
	*w_rot = 1.0 / (sr * sr);
	*w_trans = 1.0 / (st * st);
}

static double median_step(const struct scanreg *r)
{
	double steps[64];
	int m = 0;
	for (int i = 1; i < r->n && m < 64; i++)
		steps[m++] = r->angles[i] - r->angles[i - 1];
	for (int i = 1; i < m; i++)
		for (int j = i; j > 0 && steps[j] < steps[j - 1]; j--) {
			double t = steps[j];
			steps[j] = steps[j - 1];
			steps[j - 1] = t;
		}
	return m ? steps[m / 2] : 0.0;
}

int scanreg_finish(struct scanreg *r, struct scanreg_result *out, char *err, size_t errlen)
{
	int64_t t0 = clock_mono_us();
	memset(out, 0, sizeof(*out));
	int n = r->n;
	bool angles = n >= 3;
	for (int i = 0; i < n && angles; i++)
		angles = r->has_angle[i];
	double step = angles ? median_step(r) : 0.0;
	bool full_turn = angles && step > 0 && r->angles[n - 1] - r->angles[0] + step >= 360.0 - 0.5 * step;

	if (full_turn && !r->loop_closed) {
		struct tm_pose prior;
		struct scanreg_edge e;
		prior_between(r, n - 1, r->angles[0] + 360.0, true, &prior);
		int rc = register_edge(r, r->prev, n - 1, r->first, 0, &prior, true, &e);
		if (rc < 0) {
			snprintf(err, errlen, "registration: loop closure failed: %s", strerror(-rc));
			return rc;
		}
		e.used = rc == 0;
		if (add_edge(r, &e) < 0)
			return -ENOMEM;
		if (rc == 0) {
			struct vis_edge *ge = calloc((size_t)r->nedges, sizeof(*ge));
			if (!ge)
				return -ENOMEM;
			int m = 0;
			for (int i = 0; i < r->nedges; i++) {
				if (!r->edges[i].used)
					continue;
				ge[m].from = r->edges[i].from;
				ge[m].to = r->edges[i].to;
				ge[m].rel = r->edges[i].rel;
				edge_weights(&r->edges[i], &ge[m].w_rot, &ge[m].w_trans);
				m++;
			}
			rc = vis_optimize_poses(r->poses, n, ge, m, &r->loop);
			free(ge);
			if (rc < 0) {
				snprintf(err, errlen, "registration: pose graph: %s", strerror(-rc));
				return rc;
			}
			r->loop_closed = true;
		}
	}
	r->finish_ms = (double)(clock_mono_us() - t0) / 1000.0;
	out->nposes = n;
	out->poses = r->poses;
	out->indices = r->indices;
	out->utimes = r->utimes;
	out->nedges = r->nedges;
	out->edges = r->edges;
	out->loop_closed = r->loop_closed;
	out->loop = r->loop;
	out->calib = r->calib;
	out->calib_from_scan = r->calib_from_scan;
	out->total_ms = r->total_ms + r->finish_ms;
	out->finish_ms = r->finish_ms;
	return 0;
}

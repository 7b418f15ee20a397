/* scanreg.c - a whole scan's registration: chain, extra edges, the rig
 * adjustment (which calibrates the scan's own axis and closes a full
 * turn), every pose's flag. The pairwise work is vis_register_map's and the
 * adjustment vis_adjust_rig's; this file decides which pairs to register,
 * with which prior and uncertainty, and what a pose's flag says. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/common/clock.h"
#include "tofmosaic/common/geom.h"
#include "tofmosaic/vision/scanreg.h"

/* A frame further than this from another (in commanded angle) shares too
 * little of the SR4000's 43.6° field of view to register to it. */
#define MAX_PAIR_DEG 30.0
/* The axis is estimated from this many good poses at most (a few pairs pin
 * it down; later ones only cost time). */
#define SELF_CALIB_MAX_POSES 8

/* The rig adjustment while frames arrive: after each of the first frames,
 * then every few (scanreg_add). */
#define INCREMENTAL_EVERY_AFTER 8
#define INCREMENTAL_EVERY 4

/* A pose known worse than this after the adjustment is flagged (the
 * targets' worst pair, ARCHITECTURE.md). */
#define FLAG_SD_DEG 0.3
#define FLAG_SD_M 0.010

struct scanreg {
	struct tm_intrinsics intr;
	struct vis_params p;
	struct vis_turntable calib;   /* what the priors use */
	struct vis_turntable given;   /* the stored calibration, if any */
	bool calib_given, calib_from_scan;
	struct vis_view *first, *second, *prev, *prev2;
	int n, cap;
	struct tm_pose *poses;
	uint32_t *indices;
	int64_t *utimes;
	double *angles;
	bool *has_angle;
	int nedges, edge_cap;
	struct scanreg_edge *edges;
	double total_ms, finish_ms;
	bool loop_closed;
	struct vis_loop_report loop;
	bool rig_adjusted;
	struct vis_rig_report rig;
	struct vis_rig_frame *frames;
	struct scanreg_pose_q *pose_q;
	int flagged_poses;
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
		r->given = *calib;
		r->calib_given = true;
	}
	return r;
}

void scanreg_free(struct scanreg *r)
{
	if (!r)
		return;
	/* each view once: first and second are kept, prev and prev2 may be them */
	vis_view_free(r->first);
	if (r->second != r->first)
		vis_view_free(r->second);
	if (r->prev != r->first && r->prev != r->second)
		vis_view_free(r->prev);
	if (r->prev2 != r->first && r->prev2 != r->second && r->prev2 != r->prev)
		vis_view_free(r->prev2);
	free(r->frames);
	free(r->pose_q);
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
	struct vis_rig_frame *fr = realloc(r->frames, (size_t)cap * sizeof(*fr));
	if (fr)
		r->frames = fr;
	struct scanreg_pose_q *pq = realloc(r->pose_q, (size_t)cap * sizeof(*pq));
	if (pq)
		r->pose_q = pq;
	if (!p || !ix || !ut || !a || !h || !fr || !pq)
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

/* Registers b to a about prior; the prior's uncertainty is the turntable's
 * for a move from a's commanded angle to angle_b (NAN: unknown, the
 * uncalibrated rig's about the prior's own turn). */
static int register_edge(struct scanreg *r, const struct vis_view *va, int a, const struct vis_view *vb, int b,
			 const struct tm_pose *prior, bool prior_known, double angle_b, struct scanreg_edge *e)
{
	struct vis_params p;
	scanreg_pair_params(&r->p, prior_known, &p);
	memset(e, 0, sizeof(*e));
	e->from = a;
	e->to = b;
	e->prior = *prior;
	double cov[36];
	bool have_cov = prior_known && r->has_angle[a] && isfinite(angle_b);
	if (have_cov)
		vis_turntable_prior_cov(r->calib.valid ? &r->calib : NULL, r->angles[a], angle_b, cov);
	e->status = vis_register_map(va, vb, prior, have_cov ? cov : NULL, &p, &e->rel, &e->q);
	return e->status;
}

/* The rig adjustment over the edges so far (every frame with a commanded
 * angle). Without a stored calibration its fit becomes the priors' rig
 * once it knows the axis better than an uncalibrated guess. 0, or -errno
 * (the poses are then the chain's). */
static int adjust_rig(struct scanreg *r, bool *adopted)
{
	int n = r->n;
	if (adopted)
		*adopted = false;
	if (n < 2)
		return -EINVAL;
	for (int i = 0; i < n; i++)
		if (!r->has_angle[i])
			return -EINVAL;
	struct vis_rig_edge *ge = calloc((size_t)(r->nedges ? r->nedges : 1), sizeof(*ge));
	if (!ge)
		return -ENOMEM;
	int m = 0;
	for (int i = 0; i < r->nedges; i++) {
		if (!r->edges[i].used)
			continue;
		ge[m].from = r->edges[i].from;
		ge[m].to = r->edges[i].to;
		/* what the data alone say: the adjustment weighs the rig's prior
		 * itself, and a pair pulled towards it would count it twice */
		ge[m].rel = r->edges[i].q.data_pose;
		memcpy(ge[m].info, r->edges[i].q.info, sizeof(ge[m].info));
		m++;
	}
	struct vis_rig_report rep;
	int rc = m ? vis_adjust_rig(r->poses, r->angles, n, ge, m, r->calib_given ? &r->given : NULL, &rep,
				    r->frames, NULL)
		   : -EINVAL;
	free(ge);
	if (rc < 0) {
		r->rig_adjusted = false;
		return rc;
	}
	r->rig = rep;
	r->rig_adjusted = true;
	if (!r->calib_given && rep.rig.valid && rep.rig.sd_axis_deg < 0.5 * VIS_RIG_TILT_DEG &&
	    rep.rig.sd_point_m < 0.5 * VIS_RIG_LEVER_M) {
		/* a stop's angle and wobble as the rig is known to do them, not
		 * as a handful of stops happened to show */
		struct vis_turntable c = rep.rig;
		c.sd_angle_deg = fmax(c.sd_angle_deg, VIS_RIG_ANGLE_DEG);
		c.sd_wobble_deg = fmax(c.sd_wobble_deg, VIS_RIG_WOBBLE_DEG);
		c.sd_wobble_m = fmax(c.sd_wobble_m, VIS_RIG_WOBBLE_M);
		if (adopted)
			*adopted = !r->calib_from_scan;
		r->calib = c;
		r->calib_from_scan = true;
	}
	return 0;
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
		int rc = register_edge(r, r->prev, k - 1, v, k, &prior, has && r->has_angle[k - 1],
				       has ? f->angle_deg : NAN, &e);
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
			rc = register_edge(r, r->prev2, k - 2, v, k, &guess, true, has ? f->angle_deg : NAN, &e);
			e.used = rc == 0;
			if (rc >= 0)
				(void)add_edge(r, &e);
		}
		if (r->prev2 && r->prev2 != r->first && r->prev2 != r->second)
			vis_view_free(r->prev2);
		r->prev2 = r->prev;
		r->prev = v;
		if (k == 1)
			r->second = v;
	}
	r->indices[k] = f->index;
	r->utimes[k] = f->utime;
	r->angles[k] = has ? f->angle_deg : 0.0;
	r->has_angle[k] = has;
	r->n++;
	/* the whole scan so far as one rig, so that later priors know the
	 * axis: while it is being learnt (the first INCREMENTAL_EVERY_AFTER
	 * frames), then every INCREMENTAL_EVERY frames; a scan with a stored
	 * calibration has its priors already and is adjusted once, at the end.
	 * (A dense solve each frame grew to 30-70 ms a frame by the 36th.) */
	bool adopted = false;
	if (r->n >= 3 && !r->calib_given &&
	    (r->n <= INCREMENTAL_EVERY_AFTER || r->n % INCREMENTAL_EVERY == 0))
		(void)adjust_rig(r, &adopted);
	out->global = r->poses[k];
	out->self_calibrated = adopted;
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

/* The frames before the first that a full turn brings back into view:
 * (from, to) with `to` one of the first two frames, registered about the
 * chain's idea of their relative pose (the loop's error is what is left). */
static int loop_edge(struct scanreg *r, int a, const struct vis_view *va, int b, const struct vis_view *vb)
{
	int n = r->n;
	double angle_b = r->angles[b] + 360.0;
	if (!va || !vb || angle_b - r->angles[a] > MAX_PAIR_DEG + 1e-9 || angle_b - r->angles[a] <= 0)
		return 0;
	struct tm_pose prior;
	struct scanreg_edge e;
	prior_between(r, a, angle_b, true, &prior);
	int rc = register_edge(r, va, a, vb, b, &prior, true, angle_b, &e);
	if (rc < 0)
		return a == n - 1 && b == 0 ? rc : 0;
	e.used = rc == 0;
	if (add_edge(r, &e) < 0)
		return -ENOMEM;
	return rc;
}

/* The worst misfit of the pairs that close the loop (from the last frames
 * to the first two, as registration.json lists them) against the poses as
 * they stand. Not what the rig adjustment minimises: it weighs what the
 * data alone say (vis_quality.data_pose) by their information, every
 * direction on its own, so the worst angle of a loop pair can grow a
 * little where the pair knows a direction poorly. */
static void loop_misfit(const struct scanreg *r, double *deg, double *m)
{
	*deg = *m = 0;
	for (int k = 0; k < r->nedges; k++) {
		const struct scanreg_edge *e = &r->edges[k];
		if (!e->used || e->to > 1 || e->from < r->n - 2)
			continue;
		struct tm_pose inv, pred;
		geom_pose_inverse(&r->poses[e->from], &inv);
		geom_pose_compose(&inv, &r->poses[e->to], &pred);
		*deg = fmax(*deg, TM_RAD2DEG(geom_rotation_angle_between(&pred, &e->rel)));
		*m = fmax(*m, geom_translation_between(&pred, &e->rel));
	}
}

/* Every pose's flag after the adjustment. */
static void flag_poses(struct scanreg *r)
{
	int n = r->n;
	r->flagged_poses = 0;
	for (int i = 0; i < n; i++) {
		struct scanreg_pose_q *pq = &r->pose_q[i];
		memset(pq, 0, sizeof(*pq));
		if (i == 0)
			continue;
		bool reached = false, chain_fallback = false;
		for (int k = 0; k < r->nedges; k++) {
			const struct scanreg_edge *e = &r->edges[k];
			if (e->to != i && e->from != i)
				continue;
			reached |= e->used;
			if (e->to == i && e->from == i - 1 && e->status != 0)
				chain_fallback = true;
		}
		size_t len = 0;
#define ADD_NOTE(...)                                                                                  \
	do {                                                                                           \
		if (len < sizeof(pq->note))                                                            \
			len += (size_t)snprintf(pq->note + len, sizeof(pq->note) - len, "%s", len ? "; " : ""); \
		if (len < sizeof(pq->note))                                                            \
			len += (size_t)snprintf(pq->note + len, sizeof(pq->note) - len, __VA_ARGS__);  \
		pq->flagged = true;                                                                    \
	} while (0)
		if (!reached)
			ADD_NOTE("no pair registered it: the turntable's word alone");
		else if (chain_fallback && !r->rig_adjusted)
			ADD_NOTE("its pair fell back to the turntable prior");
		if (r->rig_adjusted) {
			const struct vis_rig_frame *f = &r->frames[i];
			if (f->outlier)
				ADD_NOTE("its pairs disagree with the rest of the scan (chi2 %.0f)", f->worst_chi2);
			if (f->sd_deg > FLAG_SD_DEG || f->sd_m > FLAG_SD_M)
				ADD_NOTE("known to %.2f deg / %.1f mm only", f->sd_deg, f->sd_m * 1e3);
		}
#undef ADD_NOTE
		r->flagged_poses += pq->flagged;
	}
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
		/* the last frames back to the first two, as far as they overlap */
		int rc = loop_edge(r, n - 1, r->prev, 0, r->first);
		if (rc < 0) {
			snprintf(err, errlen, "registration: loop closure failed: %s", strerror(-rc));
			return rc;
		}
		if (n >= 4) {
			if (loop_edge(r, n - 2, r->prev2, 0, r->first) == -ENOMEM ||
			    loop_edge(r, n - 1, r->prev, 1, r->second) == -ENOMEM)
				return -ENOMEM;
		}
		int used = 0;
		for (int i = 0; i < r->nedges; i++)
			used += r->edges[i].used && r->edges[i].to <= 1 && r->edges[i].from >= n - 2;
		/* the closure misfit: the loop pairs' against the poses */
		double bd, bm;
		loop_misfit(r, &bd, &bm);
		if (used && adjust_rig(r, NULL) == 0) {
			r->loop_closed = true;
			r->loop.before_deg = bd;
			r->loop.before_m = bm;
			loop_misfit(r, &r->loop.after_deg, &r->loop.after_m);
			r->loop.iterations = r->rig.iterations;
		} else if (used) {
			/* no rig model (the adjustment failed): the plain pose graph */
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
	} else if (angles) {
		(void)adjust_rig(r, NULL);
	}
	flag_poses(r);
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
	out->rig_adjusted = r->rig_adjusted;
	out->rig = r->rig;
	out->frames = r->rig_adjusted ? r->frames : NULL;
	out->pose_q = r->pose_q;
	out->flagged_poses = r->flagged_poses;
	out->total_ms = r->total_ms + r->finish_ms;
	out->finish_ms = r->finish_ms;
	return 0;
}

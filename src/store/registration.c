/* registration.c - DIR/registration.json: how every pose of a scan was
 * decided (ARCHITECTURE.md, "The scan directory"): per pair and per loop closure the tiepoints,
 * inliers, residual RMS, scale, the method that decided and the time. */
#include <errno.h>
#include <jansson.h>
#include <stdarg.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "store/store_private.h"
#include "tofmosaic/common/geom.h"
#include "tofmosaic/store/registration.h"
#include "tofmosaic/store/store.h"

static json_t *vec(const double *v, int n)
{
	json_t *a = json_array();
	for (int i = 0; a && i < n; i++)
		json_array_append_new(a, json_real(v[i]));
	return a;
}

static json_t *pose_json(const struct tm_pose *p)
{
	return json_pack("{s:o, s:o}", "t", vec(p->t, 3), "q", vec(p->q, 4));
}

static json_t *edge_base_json(const struct scanreg_result *res, const struct scanreg_edge *e);

static const char *edge_kind(const struct scanreg_result *res, const struct scanreg_edge *e)
{
	if (e->to == 0 && e->from == res->nposes - 1)
		return "loop";
	return e->to == e->from + 1 ? "chain" : "skip";
}

static json_t *edge_json(const struct scanreg_result *res, const struct scanreg_edge *e)
{
	const struct vis_quality *q = &e->q;
	json_t *o = edge_base_json(res, e);
	if (o) {
		/* the MAP view: how far from the prior in its own metric, and
		 * how well the pair is known with the prior */
		json_object_set_new(o, "prior_chi2", json_real(q->prior_chi2));
		json_object_set_new(o, "sd_deg", json_real(q->post_sd_deg));
		json_object_set_new(o, "sd_m", json_real(q->post_sd_m));
	}
	return o;
}

static json_t *edge_base_json(const struct scanreg_result *res, const struct scanreg_edge *e)
{
	const struct vis_quality *q = &e->q;
	return json_pack("{s:i, s:i, s:s, s:s, s:b, s:b, s:i, s:i, s:f, s:f, s:i, s:f, s:i, s:f, s:f, s:f, s:f, s:s, s:o, s:o}",
			 "from", (int)res->indices[e->from], "to", (int)res->indices[e->to],
			 "kind", edge_kind(res, e), "method", vis_method_name(q->method),
			 "flagged", q->flagged, "used_in_graph", e->used,
			 "tiepoints", q->tiepoints, "inliers", q->inliers,
			 "feature_rms_m", q->feature_rms_m, "scale", q->scale,
			 "dense_points", q->dense_points, "dense_rms_m", q->dense_rms_m, "refine_tiepoints", q->refine_ties,
			 "residual_rms_m", q->residual_rms_m,
			 "prior_deviation_deg", q->prior_dev_deg, "prior_deviation_m", q->prior_dev_m,
			 "ms", q->ms, "note", q->note,
			 "pose", pose_json(&e->rel), "prior", pose_json(&e->prior));
}

static json_t *turntable_json(const struct scanreg_result *res)
{
	const struct vis_turntable *c = &res->calib;
	if (!c->valid)
		return json_pack("{s:s}", "source", "none (bare rotation about the camera's y axis)");
	return json_pack("{s:s, s:o, s:o, s:f, s:f, s:f, s:i, s:f, s:f, s:f}",
			 "source", res->calib_from_scan ? "estimated from this scan" : "stored calibration",
			 "axis", vec(c->axis, 3), "point", vec(c->point, 3), "angle_scale", c->angle_scale,
			 "rms_deg", c->rms_deg, "rms_m", c->rms_m, "poses", c->poses,
			 "sd_axis_deg", c->sd_axis_deg, "sd_point_m", c->sd_point_m, "sd_angle_deg", c->sd_angle_deg);
}

/* The whole-scan adjustment: the rig it fitted with its uncertainty, and
 * every frame's angle, uncertainty and flag. */
static json_t *rig_json(const struct scanreg_result *res)
{
	json_t *frames = json_array();
	for (int i = 0; frames && i < res->nposes; i++) {
		const struct scanreg_pose_q *pq = res->pose_q ? &res->pose_q[i] : NULL;
		json_t *f = json_pack("{s:i, s:b, s:s}", "index", (int)res->indices[i], "flagged",
				      pq ? pq->flagged : 0, "note", pq ? pq->note : "");
		if (f && res->frames) {
			const struct vis_rig_frame *rf = &res->frames[i];
			json_object_set_new(f, "angle_deg", json_real(rf->angle_deg));
			json_object_set_new(f, "sd_deg", json_real(rf->sd_deg));
			json_object_set_new(f, "sd_m", json_real(rf->sd_m));
			json_object_set_new(f, "deviation_deg", json_real(rf->dev_deg));
			json_object_set_new(f, "deviation_m", json_real(rf->dev_m));
			json_object_set_new(f, "worst_chi2", json_real(rf->worst_chi2));
		}
		json_array_append_new(frames, f);
	}
	if (!res->rig_adjusted)
		return json_pack("{s:b, s:o}", "adjusted", 0, "frames", frames);
	const struct vis_rig_report *r = &res->rig;
	const struct vis_turntable *c = &r->rig;
	return json_pack("{s:b, s:o, s:o, s:f, s:f, s:f, s:f, s:f, s:f, s:i, s:f, s:f, s:i, s:f, s:o}",
			 "adjusted", 1, "axis", vec(c->axis, 3), "point", vec(c->point, 3),
			 "angle_scale", c->angle_scale, "sd_axis_deg", c->sd_axis_deg, "sd_point_m", c->sd_point_m,
			 "sd_angle_deg", c->sd_angle_deg, "sd_wobble_deg", c->sd_wobble_deg,
			 "sd_wobble_m", c->sd_wobble_m, "iterations", r->iterations, "rms_deg", r->rms_deg,
			 "rms_m", r->rms_m, "outliers", r->outliers, "ms", r->ms, "frames", frames);
}

/* 0 or -errno with "PATH: why" in err (both writers). */
static int write_json(const char *path, const struct scanreg_result *res, const struct vis_params *p,
		      bool do_fsync, char *err, size_t errlen)
{
	json_t *pairs = json_array();
	for (int i = 0; pairs && i < res->nedges; i++)
		json_array_append_new(pairs, edge_json(res, &res->edges[i]));
	json_t *loop = res->loop_closed
		? json_pack("{s:b, s:f, s:f, s:f, s:f, s:i}", "closed", 1,
			    "before_deg", res->loop.before_deg, "before_m", res->loop.before_m,
			    "after_deg", res->loop.after_deg, "after_m", res->loop.after_m,
			    "iterations", res->loop.iterations)
		: json_pack("{s:b}", "closed", 0);
	json_t *root = json_pack("{s:s, s:i, s:i, s:{s:b, s:f, s:f, s:i, s:i, s:f}, s:o, s:o, s:o, s:o, s:i, s:f, s:f}",
				 "format", "tofmosaic-registration", "version", 1, "frames", res->nposes,
				 "params", "rigid", p->rigid, "gate_rot_deg", p->gate_rot_deg,
				 "gate_trans_m", p->gate_trans_m, "min_tiepoints", p->min_tiepoints,
				 "icp_iterations", p->icp_iterations, "min_confidence", p->min_confidence,
				 "turntable", turntable_json(res), "pairs", pairs, "loop_closure", loop,
				 "rig", rig_json(res), "flagged_poses", res->flagged_poses,
				 "total_ms", res->total_ms, "finish_ms", res->finish_ms);
	int rc = store_write_json(path, root, do_fsync, err, errlen);
	json_decref(root);
	return rc;
}

static int write_poses(const char *path, const struct scanreg_result *res, bool do_fsync, char *err,
		       size_t errlen)
{
	struct tum_entry *e = calloc((size_t)(res->nposes ? res->nposes : 1), sizeof(*e));
	if (!e)
		return -ENOMEM;
	for (int i = 0; i < res->nposes; i++) {
		e[i].timestamp = (double)res->utimes[i] * 1e-6;
		e[i].pose = res->poses[i];
	}
	int rc = tum_write(path, e, res->nposes, do_fsync);
	free(e);
	if (rc < 0)
		tm_seterr(err, errlen, "%s: %s", path, strerror(-rc));
	return rc;
}

int registration_write(const char *dir, const struct scanreg_result *res, const struct vis_params *p,
		       bool do_fsync, char *err, size_t errlen)
{
	char path[PATH_MAX + 32];
	snprintf(path, sizeof(path), "%s/" SCAN_POSES, dir);
	int rc = write_poses(path, res, do_fsync, err, errlen);
	if (rc == 0) {
		snprintf(path, sizeof(path), "%s/" SCAN_REGISTRATION, dir);
		rc = write_json(path, res, p, do_fsync, err, errlen);
	}
	return rc;
}

/* --- reading it back: the summary that info and scan print ------------------ */

/* Appends to buf (size n, used *at) what fits, printf-style. */
static void add(char *buf, size_t n, size_t *at, const char *fmt, ...) __attribute__((format(printf, 4, 5)));
static void add(char *buf, size_t n, size_t *at, const char *fmt, ...)
{
	if (*at >= n)
		return;
	va_list ap;
	va_start(ap, fmt);
	int w = vsnprintf(buf + *at, n - *at, fmt, ap);
	va_end(ap);
	if (w > 0)
		*at = *at + (size_t)w < n ? *at + (size_t)w : n;
}

int registration_summary(const char *dir, char *buf, size_t n, char *err, size_t errlen)
{
	char path[1100];
	if (!dir || strlen(dir) > 1000 || !buf || n == 0) {
		tm_seterr(err, errlen, "registration: bad arguments");
		return -EINVAL;
	}
	buf[0] = '\0';
	snprintf(path, sizeof(path), "%s/" SCAN_REGISTRATION, dir);
	json_t *root;
	int r = store_read_json(path, &root, err, errlen);
	if (r < 0)
		return r;
	const char *fmt = json_string_value(json_object_get(root, "format"));
	json_t *pairs = json_object_get(root, "pairs");
	if (!fmt || strcmp(fmt, "tofmosaic-registration") != 0 || !json_is_array(pairs)) {
		tm_seterr(err, errlen, "%s: not a tofmosaic registration (format, pairs)", path);
		json_decref(root);
		return -EINVAL;
	}
	size_t at = 0, np = json_array_size(pairs), flagged = 0;
	for (size_t i = 0; i < np; i++)
		flagged += json_is_true(json_object_get(json_array_get(pairs, i), "flagged"));
	add(buf, n, &at, "registration: %zu pairs, %zu flagged", np, flagged);
	/* the flagged ones, with why: the first few */
	size_t shown = 0;
	for (size_t i = 0; i < np && shown < 4; i++) {
		json_t *p = json_array_get(pairs, i);
		if (!json_is_true(json_object_get(p, "flagged")))
			continue;
		const char *note = json_string_value(json_object_get(p, "note"));
		add(buf, n, &at, "%s %lld->%lld (%s)", shown ? ";" : ":",
		    (long long)json_integer_value(json_object_get(p, "from")),
		    (long long)json_integer_value(json_object_get(p, "to")), note && note[0] ? note : "no note");
		shown++;
	}
	if (flagged > shown)
		add(buf, n, &at, "; and %zu more", flagged - shown);
	json_t *loop = json_object_get(root, "loop_closure");
	if (json_is_true(json_object_get(loop, "closed")))
		add(buf, n, &at, "\nloop closed: %.3f deg / %.1f mm before, %.3f deg / %.1f mm after",
		    json_number_value(json_object_get(loop, "before_deg")),
		    1e3 * json_number_value(json_object_get(loop, "before_m")),
		    json_number_value(json_object_get(loop, "after_deg")),
		    1e3 * json_number_value(json_object_get(loop, "after_m")));
	json_t *rig = json_object_get(root, "rig");
	if (json_is_true(json_object_get(rig, "adjusted"))) {
		json_t *t = json_object_get(root, "turntable");
		const char *src = json_string_value(json_object_get(t, "source"));
		add(buf, n, &at, "\nrig: axis known to %.2f deg, point to %.1f mm (%s)",
		    json_number_value(json_object_get(rig, "sd_axis_deg")),
		    1e3 * json_number_value(json_object_get(rig, "sd_point_m")), src ? src : "?");
	}
	json_t *frames = json_object_get(rig, "frames");
	long long nflag = json_integer_value(json_object_get(root, "flagged_poses"));
	if (nflag > 0) {
		add(buf, n, &at, "\n%lld poses flagged", nflag);
		shown = 0;
		for (size_t i = 0; i < json_array_size(frames) && shown < 4; i++) {
			json_t *f = json_array_get(frames, i);
			if (!json_is_true(json_object_get(f, "flagged")))
				continue;
			const char *note = json_string_value(json_object_get(f, "note"));
			add(buf, n, &at, "%s frame %lld (%s)", shown ? ";" : ":",
			    (long long)json_integer_value(json_object_get(f, "index")), note && note[0] ? note : "no note");
			shown++;
		}
		if ((size_t)nflag > shown)
			add(buf, n, &at, "; and %lld more", nflag - (long long)shown);
	}
	if (flagged || nflag > 0)
		add(buf, n, &at, "\n(%s has every pair and pose, and why)", path);
	json_decref(root);
	return 0;
}

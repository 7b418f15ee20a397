/* registration.c - DIR/registration.json: how every pose of a scan was
 * decided (DESIGN.md): per pair and per loop closure the tiepoints,
 * inliers, residual RMS, scale, the method that decided and the time. */
#include <errno.h>
#include <jansson.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "store/store_private.h"
#include "tofmosaic/geom.h"
#include "tofmosaic/registration.h"
#include "tofmosaic/store.h"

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

int registration_write_json(const char *path, const struct scanreg_result *res, const struct vis_params *p,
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

int registration_write_poses(const char *path, const struct scanreg_result *res, bool do_fsync,
			     char *err, size_t errlen)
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
		store_seterr(err, errlen, "%s: %s", path, strerror(-rc));
	return rc;
}

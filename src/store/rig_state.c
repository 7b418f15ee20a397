/* rig_state.c - the box's own rig calibration on disk and how a scan
 * refines it (include/tofmosaic/store/rig_state.h). The combining itself is
 * vis_rig_merge's; this file decides which scans may teach it and keeps
 * the record. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <jansson.h>

#include "store/store_private.h"
#include "tofmosaic/store/calib.h"
#include "tofmosaic/store/rig_state.h"
#include "tofmosaic/store/store.h"

/* What a scan must show to teach the rig (rig_state.h) */
#define LEARN_MIN_FRAMES 6
#define LEARN_MIN_SPAN_DEG 60.0
#define LEARN_MAX_SD_AXIS_DEG 1.0
#define LEARN_MAX_SD_POINT_M 0.01

static const char *const verdict_names[] = { "started", "refined", "changed" };

/* --- reading ------------------------------------------------------------ */

static int get_int64(const json_t *o, const char *key, int64_t *out, char *err, size_t errlen)
{
	json_t *v = json_object_get(o, key);
	if (!v)
		return 0;
	if (!json_is_integer(v) || json_integer_value(v) < 0) {
		tm_seterr(err, errlen, "%s: expected a non-negative integer", key);
		return -EINVAL;
	}
	*out = json_integer_value(v);
	return 0;
}

static int get_str(const json_t *o, const char *key, char *out, size_t outlen, char *err, size_t errlen)
{
	json_t *v = json_object_get(o, key);
	if (!v)
		return 0;
	if (!json_is_string(v) || json_string_length(v) >= outlen) {
		tm_seterr(err, errlen, "%s: expected a string of at most %zu characters", key, outlen - 1);
		return -EINVAL;
	}
	snprintf(out, outlen, "%s", json_string_value(v));
	return 0;
}

static int get_real(const json_t *o, const char *key, double *out, char *err, size_t errlen)
{
	json_t *v = json_object_get(o, key);
	if (!v)
		return 0;
	if (!json_is_number(v) || !isfinite(json_number_value(v))) {
		tm_seterr(err, errlen, "%s: expected a finite number", key);
		return -EINVAL;
	}
	*out = json_number_value(v);
	return 0;
}

static int parse_history(const json_t *h, struct rig_state *s, char *err, size_t errlen)
{
	if (!h)
		return 0;
	if (!json_is_array(h)) {
		tm_seterr(err, errlen, "history: expected an array");
		return -EINVAL;
	}
	size_t n = json_array_size(h), first = n > RIG_HISTORY_MAX ? n - RIG_HISTORY_MAX : 0;
	for (size_t i = first; i < n; i++) {
		const json_t *e = json_array_get(h, i);
		struct rig_history *r = &s->history[s->nhistory];
		memset(r, 0, sizeof(*r));
		char why[256] = "";
		int rc;
		if (!json_is_object(e)) {
			tm_seterr(err, errlen, "history[%zu]: expected an object", i);
			return -EINVAL;
		}
		if ((rc = get_int64(e, "utime", &r->utime, why, sizeof(why))) < 0 ||
		    (rc = get_str(e, "scan", r->scan, sizeof(r->scan), why, sizeof(why))) < 0 ||
		    (rc = get_str(e, "verdict", r->verdict, sizeof(r->verdict), why, sizeof(why))) < 0 ||
		    (rc = get_real(e, "tilt_deg", &r->tilt_deg, why, sizeof(why))) < 0 ||
		    (rc = get_real(e, "lever_m", &r->lever_m, why, sizeof(why))) < 0 ||
		    (rc = get_real(e, "sd_axis_deg", &r->sd_axis_deg, why, sizeof(why))) < 0 ||
		    (rc = get_real(e, "sigmas", &r->sigmas, why, sizeof(why))) < 0 ||
		    (rc = get_str(e, "note", r->note, sizeof(r->note), why, sizeof(why))) < 0) {
			tm_seterr(err, errlen, "history[%zu].%s", i, why);
			return rc;
		}
		s->nhistory++;
	}
	return 0;
}

int rig_state_parse_json(const char *text, size_t len, struct rig_state *out, char *err, size_t errlen)
{
	memset(out, 0, sizeof(*out));
	if (!text) {
		tm_seterr(err, errlen, "no text");
		return -EINVAL;
	}
	json_error_t jerr;
	json_t *root = json_loadb(text, len, JSON_REJECT_DUPLICATES, &jerr);
	if (!root) {
		tm_seterr(err, errlen, "not valid JSON: line %d, column %d: %s", jerr.line, jerr.column, jerr.text);
		return json_error_code(&jerr) == json_error_out_of_memory ? -ENOMEM : -EINVAL;
	}
	struct rig_state s;
	memset(&s, 0, sizeof(s));
	int r = 0;
	json_t *f = json_object_get(root, "format"), *v = json_object_get(root, "version");
	json_t *c = json_object_get(root, "calibration");
	char why[384] = "";
	if (!json_is_object(root)) {
		tm_seterr(err, errlen, "top level: expected an object");
		r = -EINVAL;
	} else if (!json_is_string(f) || strcmp(json_string_value(f), RIG_STATE_FORMAT) != 0) {
		tm_seterr(err, errlen, "format: expected \"%s\"", RIG_STATE_FORMAT);
		r = -EINVAL;
	} else if (!json_is_integer(v) || json_integer_value(v) != RIG_STATE_VERSION) {
		tm_seterr(err, errlen, "version: expected %d", RIG_STATE_VERSION);
		r = -EINVAL;
	} else if (c && !json_is_null(c) && (r = calib_object_parse(c, &s.calib, why, sizeof(why))) < 0) {
		tm_seterr(err, errlen, "calibration.%s", why);
	} else if ((r = get_int64(root, "since_utime", &s.since_utime, err, errlen)) < 0 ||
		   (r = get_int64(root, "updated_utime", &s.updated_utime, err, errlen)) < 0 ||
		   (r = parse_history(json_object_get(root, "history"), &s, err, errlen)) < 0) {
		/* err says which */
	}
	json_decref(root);
	if (r == 0)
		*out = s;
	return r;
}

int rig_state_load(const char *path, struct rig_state *out, char *err, size_t errlen)
{
	memset(out, 0, sizeof(*out));
	char *text = NULL;
	size_t len = 0;
	int r = store_read_file(path, STORE_MAX_FILE, &text, &len);
	if (r == -ENOENT)
		return 1;
	if (r < 0) {
		tm_seterr(err, errlen, "%s: %s", path, r == -EFBIG ? "too large, refused as damaged" : strerror(-r));
		return r;
	}
	char why[512] = "";
	r = rig_state_parse_json(text, len, out, why, sizeof(why));
	free(text);
	if (r < 0)
		tm_seterr(err, errlen, "%s: %s", path, why);
	return r;
}

/* --- writing ------------------------------------------------------------- */

static json_t *history_json(const struct rig_state *s)
{
	json_t *a = json_array();
	for (int i = 0; a && i < s->nhistory; i++) {
		const struct rig_history *h = &s->history[i];
		json_array_append_new(a, json_pack("{s:I, s:s, s:s, s:f, s:f, s:f, s:f, s:s}", "utime", (json_int_t)h->utime,
						   "scan", h->scan, "verdict", h->verdict, "tilt_deg", h->tilt_deg,
						   "lever_m", h->lever_m, "sd_axis_deg", h->sd_axis_deg, "sigmas",
						   h->sigmas, "note", h->note));
	}
	return a;
}

int rig_state_save(const char *path, const struct rig_state *s, bool do_fsync, char *err, size_t errlen)
{
	json_t *root = json_pack("{s:s, s:i, s:I, s:I}", "format", RIG_STATE_FORMAT, "version", RIG_STATE_VERSION,
				 "since_utime", (json_int_t)s->since_utime, "updated_utime",
				 (json_int_t)s->updated_utime);
	json_t *c = s->calib.valid ? json_object() : json_null();
	if (c && s->calib.valid && !calib_object_fill(c, &s->calib)) {
		json_decref(c);
		c = NULL;
	}
	/* json_object_set_new takes c whatever it returns */
	bool ok = root && c && json_object_set_new(root, "calibration", c) == 0;
	if (!root)
		json_decref(c);
	json_t *h = ok ? history_json(s) : NULL;
	ok = ok && h && json_object_set_new(root, "history", h) == 0;
	int r = store_write_json(path, ok ? root : NULL, do_fsync, err, errlen);
	json_decref(root);
	return r;
}

/* --- learning ------------------------------------------------------------ */

static void record(struct rig_state *s, int64_t utime, const char *scan_id, const char *verdict,
		   const struct vis_turntable *fit, double sigmas, const char *note)
{
	if (s->nhistory == RIG_HISTORY_MAX) {
		memmove(&s->history[0], &s->history[1], (RIG_HISTORY_MAX - 1) * sizeof(s->history[0]));
		s->nhistory--;
	}
	struct rig_history *h = &s->history[s->nhistory++];
	memset(h, 0, sizeof(*h));
	h->utime = utime;
	snprintf(h->scan, sizeof(h->scan), "%s", scan_id ? scan_id : "");
	snprintf(h->verdict, sizeof(h->verdict), "%s", verdict);
	if (fit && fit->valid) {
		h->tilt_deg = calib_tilt_deg(fit);
		h->lever_m = calib_lever_m(fit);
		h->sd_axis_deg = fit->sd_axis_deg;
	}
	h->sigmas = sigmas;
	snprintf(h->note, sizeof(h->note), "%s", note);
}

/* Why a scan may not teach the rig, or NULL. */
static const char *unfit(const struct scanreg_result *res, char *buf, size_t len)
{
	if (!res->rig_adjusted || !res->rig.rig.valid || !res->frames)
		return "no rig adjustment (frames without commanded angles?)";
	if (res->nposes < LEARN_MIN_FRAMES) {
		snprintf(buf, len, "%d frames, %d needed", res->nposes, LEARN_MIN_FRAMES);
		return buf;
	}
	double lo = INFINITY, hi = -INFINITY;
	for (int i = 0; i < res->nposes; i++) {
		lo = fmin(lo, res->frames[i].angle_deg);
		hi = fmax(hi, res->frames[i].angle_deg);
	}
	if (hi - lo < LEARN_MIN_SPAN_DEG) {
		snprintf(buf, len, "a span of %.0f°, %.0f° needed", hi - lo, LEARN_MIN_SPAN_DEG);
		return buf;
	}
	const struct vis_turntable *t = &res->rig.rig;
	if (!(t->sd_axis_deg <= LEARN_MAX_SD_AXIS_DEG) || !(t->sd_point_m <= LEARN_MAX_SD_POINT_M)) {
		snprintf(buf, len, "the axis known to %.2f° / %.1f mm only", t->sd_axis_deg, t->sd_point_m * 1e3);
		return buf;
	}
	if (4 * res->flagged_poses > res->nposes) {
		snprintf(buf, len, "%d of %d poses flagged", res->flagged_poses, res->nposes);
		return buf;
	}
	return NULL;
}

int rig_state_learn(struct rig_state *s, const struct scanreg_result *res, const char *scan_id, int64_t utime,
		    char *note, size_t notelen)
{
	char buf[96];
	const char *why = unfit(res, buf, sizeof(buf));
	if (why) {
		record(s, utime, scan_id, "skipped", NULL, 0, why);
		snprintf(note, notelen, "rig calibration not refined: %s", why);
		return -1;
	}
	double sig = 0;
	struct vis_turntable merged;
	enum vis_rig_verdict v = vis_rig_merge(s->calib.valid ? &s->calib : NULL, &res->rig.rig, &merged, &sig);
	char line[96];
	switch (v) {
	case VIS_RIG_STARTED:
		snprintf(line, sizeof(line), "a new estimate from this scan");
		break;
	case VIS_RIG_REFINED:
		snprintf(line, sizeof(line), "refined: %d scans, agreeing to %.1f sigma", merged.scans, sig);
		break;
	case VIS_RIG_CHANGED:
	default:
		snprintf(line, sizeof(line), "the rig changed (%.1f sigma from the kept one): a new estimate", sig);
		break;
	}
	if (v != VIS_RIG_REFINED)
		s->since_utime = utime;
	s->calib = merged;
	s->updated_utime = utime;
	record(s, utime, scan_id, verdict_names[v], &res->rig.rig, sig, line);
	snprintf(note, notelen, "rig calibration %s; axis tilt %.3f° known to %.3f°, lever arm %.1f mm", line,
		 calib_tilt_deg(&merged), merged.sd_axis_deg, calib_lever_m(&merged) * 1e3);
	return (int)v;
}

void rig_state_describe(const struct rig_state *s, int64_t now_utime, char *out, size_t outlen)
{
	if (!s->calib.valid) {
		snprintf(out, outlen, "none yet: each scan estimates its own axis");
		return;
	}
	double age_h = (double)(now_utime - s->updated_utime) / 3.6e9;
	snprintf(out, outlen, "learned from %d scan%s, last %.1f h ago; axis known to %.3f°, residual %.3f° / %.2f mm",
		 s->calib.scans, s->calib.scans == 1 ? "" : "s", age_h > 0 ? age_h : 0.0, s->calib.sd_axis_deg,
		 s->calib.rms_deg, s->calib.rms_m * 1e3);
	if (s->nhistory && strcmp(s->history[s->nhistory - 1].verdict, "changed") == 0)
		snprintf(out + strlen(out), outlen - strlen(out), "; the rig changed at the last scan");
}

/* calib.c - the turntable calibration as JSON (include/tofmosaic/store/calib.h):
 * a file of its own, or the "turntable" object inside scan.json. One
 * parser for the object serves both, so they never disagree. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <jansson.h>

#include "store/store_private.h"
#include "tofmosaic/store/calib.h"
#include "tofmosaic/store/store.h"

double calib_tilt_deg(const struct vis_turntable *t)
{
	double n = sqrt(t->axis[0] * t->axis[0] + t->axis[1] * t->axis[1] + t->axis[2] * t->axis[2]);
	if (!(n > 0))
		return NAN;
	/* atan2 of the sideways part over the y part: exact near 0 as well */
	double side = sqrt(t->axis[0] * t->axis[0] + t->axis[2] * t->axis[2]);
	return atan2(side, t->axis[1]) * 57.29577951308232;
}

double calib_lever_m(const struct vis_turntable *t)
{
	return sqrt(t->point[0] * t->point[0] + t->point[1] * t->point[1] + t->point[2] * t->point[2]);
}

/* --- reading ------------------------------------------------------------ */

static int get_vec3(const json_t *obj, const char *key, double out[3], char *err, size_t errlen)
{
	json_t *v = json_object_get(obj, key);
	if (!v) {
		tm_seterr(err, errlen, "%s: missing", key);
		return -EINVAL;
	}
	if (!json_is_array(v) || json_array_size(v) != 3) {
		tm_seterr(err, errlen, "%s: expected an array of 3 numbers", key);
		return -EINVAL;
	}
	for (size_t i = 0; i < 3; i++) {
		json_t *x = json_array_get(v, i);
		if (!json_is_number(x) || !isfinite(json_number_value(x))) {
			tm_seterr(err, errlen, "%s[%zu]: expected a finite number", key, i);
			return -EINVAL;
		}
		out[i] = json_number_value(x);
	}
	return 0;
}

/* A number in [lo, hi]; absent is fine when !required (out untouched). */
static int get_num(const json_t *obj, const char *key, double lo, double hi, bool required, double *out,
		   char *err, size_t errlen)
{
	json_t *v = json_object_get(obj, key);
	if (!v) {
		if (!required)
			return 0;
		tm_seterr(err, errlen, "%s: missing", key);
		return -EINVAL;
	}
	if (!json_is_number(v) || !isfinite(json_number_value(v))) {
		tm_seterr(err, errlen, "%s: expected a finite number", key);
		return -EINVAL;
	}
	double x = json_number_value(v);
	if (x < lo || x > hi) {
		tm_seterr(err, errlen, "%s: %g out of range %g..%g", key, x, lo, hi);
		return -EINVAL;
	}
	*out = x;
	return 0;
}

/* The object's keys into out (out->valid true on success). */
int calib_object_parse(const json_t *o, struct vis_turntable *out, char *err, size_t errlen)
{
	memset(out, 0, sizeof(*out));
	if (!json_is_object(o)) {
		tm_seterr(err, errlen, "expected an object");
		return -EINVAL;
	}
	struct vis_turntable t;
	memset(&t, 0, sizeof(t));
	int r;
	if ((r = get_vec3(o, "axis", t.axis, err, errlen)) < 0 || (r = get_vec3(o, "point", t.point, err, errlen)) < 0)
		return r;
	double n = sqrt(t.axis[0] * t.axis[0] + t.axis[1] * t.axis[1] + t.axis[2] * t.axis[2]);
	if (!(fabs(n - 1.0) <= 1e-3)) {
		tm_seterr(err, errlen, "axis: length %g, expected a unit vector", n);
		return -EINVAL;
	}
	double d = 0;
	for (int k = 0; k < 3; k++)
		t.axis[k] /= n;
	for (int k = 0; k < 3; k++)
		d += t.point[k] * t.axis[k];
	for (int k = 0; k < 3; k++)
		t.point[k] -= d * t.axis[k];
	if (calib_lever_m(&t) > CALIB_MAX_LEVER_M) {
		tm_seterr(err, errlen, "point: %g m from the camera, at most %g", calib_lever_m(&t),
			     CALIB_MAX_LEVER_M);
		return -EINVAL;
	}
	double poses = 0;
	/* the fit's own bounds on the scale (src/vision/turntable.cpp) */
	if ((r = get_num(o, "angle_scale", 0.5, 2.0, true, &t.angle_scale, err, errlen)) < 0 ||
	    (r = get_num(o, "rms_deg", 0, 360, false, &t.rms_deg, err, errlen)) < 0 ||
	    (r = get_num(o, "rms_m", 0, 1000, false, &t.rms_m, err, errlen)) < 0 ||
	    (r = get_num(o, "poses", 0, SCAN_MAX_FRAMES, false, &poses, err, errlen)) < 0)
		return r;
	/* its uncertainty: optional (older files have none; the prior then
	 * takes VIS_CALIB_SD_*) */
	double scans = 0;
	if ((r = get_num(o, "sd_axis_deg", 0, 90, false, &t.sd_axis_deg, err, errlen)) < 0 ||
	    (r = get_num(o, "sd_point_m", 0, 10, false, &t.sd_point_m, err, errlen)) < 0 ||
	    (r = get_num(o, "sd_angle_deg", 0, 90, false, &t.sd_angle_deg, err, errlen)) < 0 ||
	    (r = get_num(o, "sd_wobble_deg", 0, 90, false, &t.sd_wobble_deg, err, errlen)) < 0 ||
	    (r = get_num(o, "sd_wobble_m", 0, 10, false, &t.sd_wobble_m, err, errlen)) < 0 ||
	    (r = get_num(o, "scans", 0, 1e9, false, &scans, err, errlen)) < 0)
		return r;
	json_t *sv = json_object_get(o, "scans");
	if (sv && !json_is_integer(sv)) {
		tm_seterr(err, errlen, "scans: expected an integer");
		return -EINVAL;
	}
	t.scans = (int)scans;
	json_t *pv = json_object_get(o, "poses");
	if (pv && !json_is_integer(pv)) {
		tm_seterr(err, errlen, "poses: expected an integer");
		return -EINVAL;
	}
	t.poses = (int)poses;
	t.valid = true;
	*out = t;
	return 0;
}

static json_t *load_json(const char *text, size_t len, char *err, size_t errlen, int *rc)
{
	json_error_t jerr;
	json_t *root = json_loadb(text, len, JSON_REJECT_DUPLICATES, &jerr);
	if (!root) {
		*rc = json_error_code(&jerr) == json_error_out_of_memory ? -ENOMEM : -EINVAL;
		tm_seterr(err, errlen, "not valid JSON: line %d, column %d: %s", jerr.line, jerr.column, jerr.text);
	}
	return root;
}

int calib_parse_json(const char *text, size_t len, struct vis_turntable *out, char *err, size_t errlen)
{
	memset(out, 0, sizeof(*out));
	if (!text) {
		tm_seterr(err, errlen, "no text");
		return -EINVAL;
	}
	int r = 0;
	json_t *root = load_json(text, len, err, errlen, &r);
	if (!root)
		return r;
	json_t *f = json_object_get(root, "format"), *v = json_object_get(root, "version");
	if (!json_is_object(root)) {
		tm_seterr(err, errlen, "top level: expected an object");
		r = -EINVAL;
	} else if (!json_is_string(f) || strcmp(json_string_value(f), CALIB_FORMAT) != 0) {
		tm_seterr(err, errlen, "format: expected \"%s\"", CALIB_FORMAT);
		r = -EINVAL;
	} else if (!json_is_integer(v) || json_integer_value(v) != CALIB_VERSION) {
		tm_seterr(err, errlen, "version: expected %d", CALIB_VERSION);
		r = -EINVAL;
	} else {
		r = calib_object_parse(root, out, err, errlen);
	}
	json_decref(root);
	return r;
}

/* "PATH: " in front of a reason. */
static void prefix_err(char *err, size_t errlen, const char *path, const char *why)
{
	tm_seterr(err, errlen, "%s: %s", path, why);
}

static int read_text(const char *path, char **text, size_t *len, char *err, size_t errlen)
{
	int r = store_read_file(path, STORE_MAX_FILE, text, len);
	if (r == -EFBIG)
		tm_seterr(err, errlen, "%s: larger than %u MB, refused as damaged", path, STORE_MAX_FILE >> 20);
	else if (r < 0)
		tm_seterr(err, errlen, "%s: %s", path, strerror(-r));
	return r;
}

int calib_load(const char *path, struct vis_turntable *out, char *err, size_t errlen)
{
	memset(out, 0, sizeof(*out));
	char *text = NULL;
	size_t len = 0;
	int r = read_text(path, &text, &len, err, errlen);
	if (r < 0)
		return r;
	char why[512] = "";
	r = calib_parse_json(text, len, out, why, sizeof(why));
	free(text);
	if (r < 0)
		prefix_err(err, errlen, path, why);
	return r;
}

int calib_load_scan(const char *dir, struct vis_turntable *out, char *err, size_t errlen)
{
	memset(out, 0, sizeof(*out));
	char path[1100];
	snprintf(path, sizeof(path), "%s/" SCAN_JSON, dir);
	char *text = NULL;
	size_t len = 0;
	int r = read_text(path, &text, &len, err, errlen);
	if (r < 0)
		return r;
	char why[512] = "";
	json_t *root = load_json(text, len, why, sizeof(why), &r);
	free(text);
	if (!root) {
		prefix_err(err, errlen, path, why);
		return r;
	}
	json_t *o = json_is_object(root) ? json_object_get(root, "turntable") : NULL;
	if (!json_is_object(root)) {
		prefix_err(err, errlen, path, "top level: expected an object");
		r = -EINVAL;
	} else if (!o) {
		r = 1;
	} else if ((r = calib_object_parse(o, out, why, sizeof(why))) < 0) {
		tm_seterr(err, errlen, "%s: turntable.%s", path, why);
	}
	json_decref(root);
	return r;
}

/* --- writing ------------------------------------------------------------- */

static bool put(json_t *obj, const char *key, json_t *v)
{
	return v && json_object_set_new(obj, key, v) == 0;
}

static json_t *vec3(const double v[3])
{
	return json_pack("[f,f,f]", v[0], v[1], v[2]);
}

/* The object's keys into o (which may hold others). */
bool calib_object_fill(json_t *o, const struct vis_turntable *t)
{
	return put(o, "axis", vec3(t->axis)) && put(o, "point", vec3(t->point)) &&
	       put(o, "angle_scale", json_real(t->angle_scale)) && put(o, "rms_deg", json_real(t->rms_deg)) &&
	       put(o, "rms_m", json_real(t->rms_m)) && put(o, "poses", json_integer(t->poses)) &&
	       put(o, "tilt_deg", json_real(calib_tilt_deg(t))) && put(o, "lever_m", json_real(calib_lever_m(t))) &&
	       put(o, "sd_axis_deg", json_real(t->sd_axis_deg)) && put(o, "sd_point_m", json_real(t->sd_point_m)) &&
	       put(o, "sd_angle_deg", json_real(t->sd_angle_deg)) && put(o, "sd_wobble_deg", json_real(t->sd_wobble_deg)) &&
	       put(o, "sd_wobble_m", json_real(t->sd_wobble_m)) && put(o, "scans", json_integer(t->scans));
}

static bool writable(const struct vis_turntable *t)
{
	if (!t || !t->valid)
		return false;
	for (int k = 0; k < 3; k++)
		if (!isfinite(t->axis[k]) || !isfinite(t->point[k]))
			return false;
	double n = sqrt(t->axis[0] * t->axis[0] + t->axis[1] * t->axis[1] + t->axis[2] * t->axis[2]);
	return fabs(n - 1.0) <= 1e-3 && isfinite(t->angle_scale) && isfinite(t->rms_deg) && isfinite(t->rms_m);
}

int calib_save(const char *path, const struct vis_turntable *t, bool do_fsync, char *err, size_t errlen)
{
	if (!writable(t)) {
		tm_seterr(err, errlen, "%s: not a valid calibration", path);
		return -EINVAL;
	}
	json_t *root = json_object();
	bool ok = root && put(root, "format", json_string(CALIB_FORMAT)) &&
		  put(root, "version", json_integer(CALIB_VERSION)) && calib_object_fill(root, t);
	int r = store_write_json(path, ok ? root : NULL, do_fsync, err, errlen);
	json_decref(root);
	return r;
}

int calib_save_scan(const char *dir, const struct vis_turntable *t, bool do_fsync, char *err, size_t errlen)
{
	char path[1100];
	snprintf(path, sizeof(path), "%s/" SCAN_JSON, dir);
	if (!writable(t)) {
		tm_seterr(err, errlen, "%s: not a valid calibration", path);
		return -EINVAL;
	}
	char *text = NULL;
	size_t len = 0;
	int r = read_text(path, &text, &len, err, errlen);
	if (r < 0)
		return r;
	/* only into a scan.json this build would read */
	struct scan s;
	char why[512] = "";
	r = scan_parse_json(text, len, dir, &s, why, sizeof(why));
	scan_free_contents(&s);
	json_t *root = NULL;
	if (r == 0)
		root = load_json(text, len, why, sizeof(why), &r);
	free(text);
	if (r < 0 || !root) {
		prefix_err(err, errlen, path, why);
		json_decref(root);
		return r < 0 ? r : -EINVAL;
	}
	json_t *o = json_object();
	bool ok = o && calib_object_fill(o, t);
	if (!ok)
		json_decref(o);
	if (!ok || json_object_set_new(root, "turntable", o) != 0) {
		json_decref(root);
		tm_seterr(err, errlen, "%s: out of memory", path);
		return -ENOMEM;
	}
	r = store_write_json(path, root, do_fsync, err, errlen);
	json_decref(root);
	return r;
}

/* scan_read.c - scan.json and the frames it lists, read without trusting
 * either. Every refusal names the key (or the file) and what is wrong, in
 * the order a person fixing the file by hand would want: format and version
 * first, so that a newer format is reported as such and not as a missing key. */
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <jansson.h>

#include "store/store_private.h"
#include "tofmosaic/store/store.h"

int store_read_json(const char *path, json_t **out, char *err, size_t errlen)
{
	*out = NULL;
	char *text = NULL;
	size_t len = 0;
	int r = store_read_file(path, STORE_MAX_FILE, &text, &len);
	if (r < 0) {
		tm_seterr(err, errlen, "%s: %s", path, r == -EFBIG ? "too large, refused as damaged" : strerror(-r));
		return r;
	}
	json_error_t jerr;
	json_t *root = json_loadb(text, len, JSON_REJECT_DUPLICATES, &jerr);
	free(text);
	if (!root || !json_is_object(root)) {
		tm_seterr(err, errlen, "%s:%d: %s", path, root ? 1 : jerr.line, root ? "not an object" : jerr.text);
		r = root || json_error_code(&jerr) != json_error_out_of_memory ? -EINVAL : -ENOMEM;
		json_decref(root);
		return r;
	}
	*out = root;
	return 0;
}

int scan_check_intrinsics(const struct tm_intrinsics *intr, char *err, size_t errlen)
{
	if (intr->width < 1 || intr->width > STORE_MAX_SIDE) {
		tm_seterr(err, errlen, "camera.width: %d out of range 1..%d", intr->width, STORE_MAX_SIDE);
		return -EINVAL;
	}
	if (intr->height < 1 || intr->height > STORE_MAX_SIDE) {
		tm_seterr(err, errlen, "camera.height: %d out of range 1..%d", intr->height, STORE_MAX_SIDE);
		return -EINVAL;
	}
	const struct { const char *name; double v; bool positive; } vals[] = {
		{ "fx", intr->fx, true }, { "fy", intr->fy, true },
		{ "cx", intr->cx, false }, { "cy", intr->cy, false },
	};
	for (size_t i = 0; i < sizeof(vals) / sizeof(vals[0]); i++) {
		if (!isfinite(vals[i].v) || (vals[i].positive && !(vals[i].v > 0))) {
			tm_seterr(err, errlen, "camera.%s: %g, expected a finite%s number", vals[i].name,
				     vals[i].v, vals[i].positive ? " positive" : "");
			return -EINVAL;
		}
	}
	for (int i = 0; i < 5; i++) {
		if (!isfinite(intr->dist[i])) {
			tm_seterr(err, errlen, "camera.distortion[%d]: %g, expected a finite number", i,
				     intr->dist[i]);
			return -EINVAL;
		}
	}
	return 0;
}

const char *scan_check_path(const char *path)
{
	size_t len = strnlen(path, sizeof(((struct scan_frame_entry *)0)->depth));
	if (len == 0)
		return "empty path";
	if (len >= sizeof(((struct scan_frame_entry *)0)->depth))
		return "path longer than 255 bytes";
	if (path[0] == '/')
		return "absolute path, expected one relative to the scan directory";
	for (const char *p = path; *p;) {
		const char *end = strchr(p, '/');
		size_t n = end ? (size_t)(end - p) : strlen(p);
		if (n == 2 && p[0] == '.' && p[1] == '.')
			return "path leaves the scan directory (\"..\")";
		p += n;
		if (*p == '/')
			p++;
	}
	return NULL;
}

/* --- JSON access with a name for every key ------------------------------ */

static const char *type_name(const json_t *v)
{
	switch (json_typeof(v)) {
	case JSON_OBJECT: return "an object";
	case JSON_ARRAY: return "an array";
	case JSON_STRING: return "a string";
	case JSON_INTEGER: return "an integer";
	case JSON_REAL: return "a real";
	case JSON_TRUE:
	case JSON_FALSE: return "a boolean";
	case JSON_NULL: return "null";
	}
	return "something";
}

/* A value from the file quoted in a message: short and printable. */
static void quote(const char *s, char *out, size_t outlen)
{
	size_t j = 0;
	for (size_t i = 0; s[i] && j + 4 < outlen; i++) {
		unsigned char c = (unsigned char)s[i];
		out[j++] = c < 0x20 || c == 0x7f ? '?' : (char)c;
		if (i == 40 && s[i + 1]) {
			memcpy(out + j, "...", 3);
			j += 3;
			break;
		}
	}
	out[j] = '\0';
}

enum { KEY_OK = 0, KEY_ABSENT = 1 };

/* Looks up prefix+key of the wanted kind. KEY_OK, KEY_ABSENT (only when
 * !required) or -EINVAL with the reason in err. */
static int member(const json_t *obj, const char *prefix, const char *key, json_type want,
		  bool required, json_t **out, char *err, size_t errlen)
{
	json_t *v = json_object_get(obj, key);
	*out = v;
	if (!v) {
		if (!required)
			return KEY_ABSENT;
		tm_seterr(err, errlen, "%s%s: missing", prefix, key);
		return -EINVAL;
	}
	bool ok;
	const char *what;
	switch (want) {
	case JSON_REAL:
		ok = json_is_number(v);
		what = "a number";
		break;
	case JSON_TRUE:
		ok = json_is_boolean(v);
		what = "a boolean";
		break;
	case JSON_INTEGER:
		ok = json_is_integer(v);
		what = "an integer";
		break;
	case JSON_STRING:
		ok = json_is_string(v);
		what = "a string";
		break;
	case JSON_ARRAY:
		ok = json_is_array(v);
		what = "an array";
		break;
	default:
		ok = json_is_object(v);
		what = "an object";
		break;
	}
	if (!ok) {
		tm_seterr(err, errlen, "%s%s: expected %s, got %s", prefix, key, what, type_name(v));
		return -EINVAL;
	}
	return KEY_OK;
}

static int get_int(const json_t *obj, const char *prefix, const char *key, long long min,
		   long long max, bool required, long long *out, char *err, size_t errlen)
{
	json_t *v;
	int r = member(obj, prefix, key, JSON_INTEGER, required, &v, err, errlen);
	if (r != KEY_OK)
		return r;
	long long x = json_integer_value(v);
	if (x < min || x > max) {
		tm_seterr(err, errlen, "%s%s: %lld out of range %lld..%lld", prefix, key, x, min, max);
		return -EINVAL;
	}
	*out = x;
	return KEY_OK;
}

static int get_double(const json_t *obj, const char *prefix, const char *key, bool required,
		      double *out, char *err, size_t errlen)
{
	json_t *v;
	int r = member(obj, prefix, key, JSON_REAL, required, &v, err, errlen);
	if (r != KEY_OK)
		return r;
	double x = json_number_value(v);
	if (!isfinite(x)) {
		tm_seterr(err, errlen, "%s%s: not a finite number", prefix, key);
		return -EINVAL;
	}
	*out = x;
	return KEY_OK;
}

/* A frame path: copied into field (256 bytes) after scan_check_path. */
static int get_path(const json_t *obj, const char *prefix, const char *key, bool required,
		    char *field, size_t fieldlen, char *err, size_t errlen)
{
	json_t *v;
	int r = member(obj, prefix, key, JSON_STRING, required, &v, err, errlen);
	if (r != KEY_OK)
		return r;
	const char *s = json_string_value(v);
	size_t n = json_string_length(v);
	if (n >= fieldlen) {
		tm_seterr(err, errlen, "%s%s: path longer than %zu bytes", prefix, key, fieldlen - 1);
		return -EINVAL;
	}
	memcpy(field, s, n);
	field[n] = '\0';
	const char *why = scan_check_path(field);
	if (why) {
		char q[64];
		quote(field, q, sizeof(q));
		tm_seterr(err, errlen, "%s%s: \"%s\": %s", prefix, key, q, why);
		return -EINVAL;
	}
	return KEY_OK;
}

/* --- the parts of scan.json ---------------------------------------------- */

static int parse_camera(const json_t *root, struct tm_intrinsics *intr, char *err, size_t errlen)
{
	json_t *cam, *dist;
	int r = member(root, "", "camera", JSON_OBJECT, true, &cam, err, errlen);
	if (r != KEY_OK)
		return r;
	long long w = 0, h = 0;
	if ((r = get_int(cam, "camera.", "width", 1, STORE_MAX_SIDE, true, &w, err, errlen)) != KEY_OK ||
	    (r = get_int(cam, "camera.", "height", 1, STORE_MAX_SIDE, true, &h, err, errlen)) != KEY_OK ||
	    (r = get_double(cam, "camera.", "fx", true, &intr->fx, err, errlen)) != KEY_OK ||
	    (r = get_double(cam, "camera.", "fy", true, &intr->fy, err, errlen)) != KEY_OK ||
	    (r = get_double(cam, "camera.", "cx", true, &intr->cx, err, errlen)) != KEY_OK ||
	    (r = get_double(cam, "camera.", "cy", true, &intr->cy, err, errlen)) != KEY_OK)
		return r < 0 ? r : -EINVAL;
	intr->width = (int)w;
	intr->height = (int)h;
	r = member(cam, "camera.", "distortion", JSON_ARRAY, true, &dist, err, errlen);
	if (r != KEY_OK)
		return r;
	if (json_array_size(dist) != 5) {
		tm_seterr(err, errlen, "camera.distortion: expected 5 numbers [k1, k2, p1, p2, k3], got %zu",
			     json_array_size(dist));
		return -EINVAL;
	}
	for (size_t i = 0; i < 5; i++) {
		json_t *v = json_array_get(dist, i);
		if (!json_is_number(v)) {
			tm_seterr(err, errlen, "camera.distortion[%zu]: expected a number, got %s", i,
				     type_name(v));
			return -EINVAL;
		}
		intr->dist[i] = json_number_value(v);
	}
	return scan_check_intrinsics(intr, err, errlen);
}

static int parse_frame(const json_t *fr, size_t i, struct scan_frame_entry *e, char *err, size_t errlen)
{
	char prefix[32];
	snprintf(prefix, sizeof(prefix), "frames[%zu].", i);
	if (!json_is_object(fr)) {
		tm_seterr(err, errlen, "frames[%zu]: expected an object, got %s", i, type_name(fr));
		return -EINVAL;
	}
	long long index = 0, utime = 0;
	int r;
	if ((r = get_int(fr, prefix, "index", 0, INT_MAX, true, &index, err, errlen)) != KEY_OK ||
	    (r = get_int(fr, prefix, "utime", LLONG_MIN, LLONG_MAX, true, &utime, err, errlen)) != KEY_OK ||
	    (r = get_path(fr, prefix, "depth", true, e->depth, sizeof(e->depth), err, errlen)) != KEY_OK ||
	    (r = get_path(fr, prefix, "amplitude", true, e->amplitude, sizeof(e->amplitude), err,
			  errlen)) != KEY_OK)
		return r < 0 ? r : -EINVAL;
	e->index = (int)index;
	e->utime = utime;
	r = get_path(fr, prefix, "confidence", false, e->confidence, sizeof(e->confidence), err, errlen);
	if (r < 0)
		return r;
	if (r == KEY_ABSENT)
		e->confidence[0] = '\0';
	r = get_double(fr, prefix, "angle_deg", false, &e->angle_deg, err, errlen);
	if (r < 0)
		return r;
	e->has_angle = r == KEY_OK;
	if (!e->has_angle)
		e->angle_deg = 0.0;
	return 0;
}

struct index_pos {
	int index;
	size_t pos;
};

static int cmp_index_pos(const void *a, const void *b)
{
	const struct index_pos *x = a, *y = b;
	if (x->index != y->index)
		return x->index < y->index ? -1 : 1;
	return x->pos < y->pos ? -1 : x->pos > y->pos;
}

static int check_unique(const struct scan *s, char *err, size_t errlen)
{
	if (s->nframes < 2)
		return 0;
	struct index_pos *ip = malloc((size_t)s->nframes * sizeof(*ip));
	if (!ip) {
		tm_seterr(err, errlen, "out of memory");
		return -ENOMEM;
	}
	for (int i = 0; i < s->nframes; i++)
		ip[i] = (struct index_pos){ s->frames[i].index, (size_t)i };
	qsort(ip, (size_t)s->nframes, sizeof(*ip), cmp_index_pos);
	int r = 0;
	for (int i = 1; i < s->nframes; i++) {
		if (ip[i].index == ip[i - 1].index) {
			tm_seterr(err, errlen, "frames[%zu].index: duplicate index %d (also frames[%zu])",
				     ip[i].pos, ip[i].index, ip[i - 1].pos);
			r = -EINVAL;
			break;
		}
	}
	free(ip);
	return r;
}

static int parse_root(const json_t *root, struct scan *out, char *err, size_t errlen)
{
	json_t *v, *frames;
	int r;
	if (!json_is_object(root)) {
		tm_seterr(err, errlen, "top level: expected an object, got %s", type_name(root));
		return -EINVAL;
	}
	if ((r = member(root, "", "format", JSON_STRING, true, &v, err, errlen)) != KEY_OK)
		return r;
	if (strcmp(json_string_value(v), SCAN_FORMAT) != 0 || json_string_length(v) != strlen(SCAN_FORMAT)) {
		char q[64];
		quote(json_string_value(v), q, sizeof(q));
		tm_seterr(err, errlen, "format: \"%s\", expected \"%s\"", q, SCAN_FORMAT);
		return -EINVAL;
	}
	if ((r = member(root, "", "version", JSON_INTEGER, true, &v, err, errlen)) != KEY_OK)
		return r;
	if (json_integer_value(v) != SCAN_VERSION) {
		tm_seterr(err, errlen, "version: %lld is not supported (this build reads version %d)",
			     (long long)json_integer_value(v), SCAN_VERSION);
		return -EINVAL;
	}
	out->version = SCAN_VERSION;
	if ((r = parse_camera(root, &out->intr, err, errlen)) < 0)
		return r;

	if ((r = member(root, "", "frames", JSON_ARRAY, true, &frames, err, errlen)) != KEY_OK)
		return r;
	size_t n = json_array_size(frames);
	if (n > SCAN_MAX_FRAMES) {
		tm_seterr(err, errlen, "frames: %zu entries, at most %d", n, SCAN_MAX_FRAMES);
		return -EINVAL;
	}
	out->frames = calloc(n ? n : 1, sizeof(*out->frames));
	if (!out->frames) {
		tm_seterr(err, errlen, "out of memory");
		return -ENOMEM;
	}
	for (size_t i = 0; i < n; i++) {
		if ((r = parse_frame(json_array_get(frames, i), i, &out->frames[i], err, errlen)) < 0)
			return r;
		out->nframes = (int)i + 1;
	}
	if ((r = check_unique(out, err, errlen)) < 0)
		return r;

	long long planned = out->nframes;
	r = get_int(root, "", "planned", 0, SCAN_MAX_FRAMES, false, &planned, err, errlen);
	if (r < 0)
		return r;
	out->planned = (int)planned;
	if ((r = member(root, "", "complete", JSON_TRUE, true, &v, err, errlen)) != KEY_OK)
		return r;
	out->complete = json_is_true(v);
	out->processed = -1;
	if ((r = member(root, "", "processed", JSON_TRUE, false, &v, err, errlen)) == KEY_OK)
		out->processed = json_is_true(v) ? 1 : 0;
	else if (r != KEY_ABSENT)
		return r;
	if ((r = member(root, "", "processing_error", JSON_STRING, false, &v, err, errlen)) == KEY_OK)
		snprintf(out->processing_error, sizeof(out->processing_error), "%s", json_string_value(v));
	else if (r != KEY_ABSENT)
		return r;
	return 0;
}

int scan_parse_json(const char *text, size_t len, const char *dir, struct scan *out, char *err,
		    size_t errlen)
{
	memset(out, 0, sizeof(*out));
	if (!dir)
		dir = "";
	if (strlen(dir) >= sizeof(out->dir)) {
		tm_seterr(err, errlen, "scan directory name longer than %zu bytes", sizeof(out->dir) - 1);
		return -EINVAL;
	}
	snprintf(out->dir, sizeof(out->dir), "%s", dir);
	if (!text) {
		tm_seterr(err, errlen, "no text");
		return -EINVAL;
	}

	json_error_t jerr;
	json_t *root = json_loadb(text, len, JSON_REJECT_DUPLICATES, &jerr);
	if (!root) {
		if (json_error_code(&jerr) == json_error_invalid_utf8)
			tm_seterr(err, errlen, "invalid UTF-8 at line %d, column %d", jerr.line, jerr.column);
		else if (json_error_code(&jerr) == json_error_out_of_memory)
			tm_seterr(err, errlen, "out of memory");
		else
			tm_seterr(err, errlen, "not valid JSON: line %d, column %d: %s", jerr.line,
				     jerr.column, jerr.text);
		return json_error_code(&jerr) == json_error_out_of_memory ? -ENOMEM : -EINVAL;
	}
	int r = parse_root(root, out, err, errlen);
	json_decref(root);
	if (r < 0) {
		free(out->frames);
		out->frames = NULL;
		out->nframes = 0;
	}
	return r;
}

struct scan *scan_open(const char *dir, char *err, size_t errlen)
{
	char path[sizeof(((struct scan *)0)->dir) + sizeof("/" SCAN_JSON)];
	if (!dir || strlen(dir) >= sizeof(((struct scan *)0)->dir)) {
		tm_seterr(err, errlen, "%s: scan directory name too long", dir ? dir : "(null)");
		errno = ENAMETOOLONG;
		return NULL;
	}
	snprintf(path, sizeof(path), "%s/" SCAN_JSON, dir);

	char *text = NULL;
	size_t len = 0;
	int r = store_read_file(path, STORE_MAX_FILE, &text, &len);
	if (r < 0) {
		if (r == -EFBIG)
			tm_seterr(err, errlen, "%s: larger than %u MB, refused as damaged", path,
				     STORE_MAX_FILE >> 20);
		else
			tm_seterr(err, errlen, "%s: %s", path, strerror(-r));
		errno = -r;
		return NULL;
	}
	struct scan *s = calloc(1, sizeof(*s));
	if (!s) {
		free(text);
		tm_seterr(err, errlen, "%s: out of memory", path);
		errno = ENOMEM;
		return NULL;
	}
	char why[512];
	why[0] = '\0';
	r = scan_parse_json(text, len, dir, s, why, sizeof(why));
	free(text);
	if (r < 0) {
		tm_seterr(err, errlen, "%s: %s", path, why);
		free(s);
		errno = -r;
		return NULL;
	}
	return s;
}

/* Reads DIR/rel into px (w x h). 0 or -errno with "FILE: why" in err. */
static int load_png(const struct scan *s, const char *rel, uint16_t *px, char *err, size_t errlen)
{
	char path[sizeof(s->dir) + sizeof(((struct scan_frame_entry *)0)->depth) + 1];
	const char *why = scan_check_path(rel);
	if (why) {
		tm_seterr(err, errlen, "%s/%.255s: %s", s->dir, rel, why);
		return -EINVAL;
	}
	snprintf(path, sizeof(path), "%s/%s", s->dir, rel);

	char *buf = NULL;
	size_t len = 0;
	int r = store_read_file(path, STORE_MAX_FILE, &buf, &len);
	if (r < 0) {
		if (r == -EFBIG)
			tm_seterr(err, errlen, "%s: larger than %u MB, refused as damaged", path,
				     STORE_MAX_FILE >> 20);
		else
			tm_seterr(err, errlen, "%s: %s", path, strerror(-r));
		return r;
	}
	char reason[256];
	reason[0] = '\0';
	r = png16_decode(buf, len, s->intr.width, s->intr.height, px, reason, sizeof(reason));
	free(buf);
	if (r < 0)
		tm_seterr(err, errlen, "%s: %s", path, reason);
	return r;
}

int scan_load_frame(const struct scan *s, int i, struct tm_frame *out, char *err, size_t errlen)
{
	if (!s || !out || i < 0 || i >= s->nframes) {
		tm_seterr(err, errlen, "%s: frame %d: no such frame (the scan lists %d)", s ? s->dir : "",
			     i, s ? s->nframes : 0);
		return -EINVAL;
	}
	if (out->width != s->intr.width || out->height != s->intr.height || !out->depth ||
	    !out->amplitude) {
		tm_seterr(err, errlen, "%s: frame %d: buffer is %dx%d, the scan's frames are %dx%d", s->dir,
			     i, out->width, out->height, s->intr.width, s->intr.height);
		return -EINVAL;
	}
	const struct scan_frame_entry *e = &s->frames[i];
	int r = load_png(s, e->depth, out->depth, err, errlen);
	if (r < 0)
		return r;
	r = load_png(s, e->amplitude, out->amplitude, err, errlen);
	if (r < 0)
		return r;
	if (out->confidence) {
		if (e->confidence[0]) {
			r = load_png(s, e->confidence, out->confidence, err, errlen);
			if (r < 0)
				return r;
		} else {
			memset(out->confidence, 0xff,
			       (size_t)out->width * (size_t)out->height * sizeof(uint16_t));
		}
	}
	out->index = (uint32_t)e->index;
	out->utime = e->utime;
	out->has_angle = e->has_angle;
	out->angle_deg = e->has_angle ? e->angle_deg : 0.0;
	out->has_truth = false;
	return 0;
}

void scan_free_contents(struct scan *s)
{
	if (!s)
		return;
	free(s->frames);
	s->frames = NULL;
	s->nframes = 0;
}

void scan_close(struct scan *s)
{
	if (!s)
		return;
	scan_free_contents(s);
	free(s);
}

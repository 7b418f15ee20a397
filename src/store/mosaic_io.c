/* mosaic_io.c - the mosaic's files in the scan directory (mosaic_io.h). */
#include <errno.h>
#include <fcntl.h>
#include <jansson.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "store/mosaic_private.h"
#include "store/store_private.h"
#include "tofmosaic/store/mosaic_io.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/store/store.h"


static bool put(json_t *obj, const char *key, json_t *v)
{
	return v && json_object_set_new(obj, key, v) == 0;
}

static json_t *vec3(const double v[3])
{
	return json_pack("[fff]", v[0], v[1], v[2]);
}

static uint16_t to_u16(double v)
{
	if (!(v > 0))
		return 0;
	return v >= 65535.0 ? 65535 : (uint16_t)lround(v);
}

/* One of the mosaic's four files, written to a temporary beside its place
 * and renamed into it only once all four are written: a mosaic_save that
 * fails leaves the files that were there, never a mix of two mosaics. */
struct staged {
	const char *name;        /* under the mosaic directory */
	bool have;               /* tmp holds it, whole (and fsynced) */
	char tmp[1420];
};

static int stage_file(const char *dir, struct staged *st, const void *data, size_t len, bool do_fsync, char *err,
		      size_t errlen)
{
	char path[1400];
	snprintf(path, sizeof(path), "%s/%s", dir, st->name);
	int r = store_write_temporary(path, data, len, do_fsync, st->tmp, sizeof(st->tmp));
	st->have = r == 0;
	if (r < 0)
		tm_seterr(err, errlen, "%s: %s", path, strerror(-r));
	return r;
}

/* Little-endian on every host. */
static void put_f32(unsigned char *p, float f)
{
	uint32_t u;
	memcpy(&u, &f, 4);
	p[0] = (unsigned char)u;
	p[1] = (unsigned char)(u >> 8);
	p[2] = (unsigned char)(u >> 16);
	p[3] = (unsigned char)(u >> 24);
}

static void put_u16(unsigned char *p, unsigned v)
{
	p[0] = (unsigned char)v;
	p[1] = (unsigned char)(v >> 8);
}

#define PLY_VERTEX 20   /* 4 floats + 2 ushorts */

/* mdir: the mosaic's directory (DIR/mosaic) */
/* cloud.ply in memory: *out (malloc'd) and *len. 0, -ENOMEM, or -EINVAL
 * for a broken geometry. */
static int encode_ply(const struct mosaic *m, unsigned char **out, size_t *len)
{
	const struct mosaic_geom *g = &m->g;
	size_t np = (size_t)g->width * (size_t)g->height, n = 0;
	*out = NULL;
	for (size_t i = 0; i < np; i++)
		n += m->range[i] > 0;
	char head[512];
	int hl = snprintf(head, sizeof(head),
			  "ply\nformat binary_little_endian 1.0\n"
			  "comment tofmosaic %s mosaic, reference frame (frame 0's camera: x right, y down, "
			  "z forward), metres\n"
			  "element vertex %zu\nproperty float x\nproperty float y\nproperty float z\n"
			  "property float amplitude\nproperty ushort u\nproperty ushort v\nend_header\n",
			  mosaic_projection_name(g->projection), n);
	*len = (size_t)hl + n * PLY_VERTEX;
	unsigned char *buf = malloc(*len);
	if (!buf)
		return -ENOMEM;
	memcpy(buf, head, (size_t)hl);
	unsigned char *p = buf + hl;
	for (int v = 0; v < g->height; v++)
		for (int u = 0; u < g->width; u++) {
			size_t i = (size_t)v * (size_t)g->width + (size_t)u;
			if (!(m->range[i] > 0))
				continue;
			double q[3];
			if (mosaic_pixel_point(g, u, v, m->range[i], q) < 0) {
				free(buf);
				return -EINVAL;
			}
			put_f32(p, (float)q[0]);
			put_f32(p + 4, (float)q[1]);
			put_f32(p + 8, (float)q[2]);
			put_f32(p + 12, m->amplitude[i]);
			put_u16(p + 16, (unsigned)u);
			put_u16(p + 18, (unsigned)v);
			p += PLY_VERTEX;
		}
	*out = buf;
	return 0;
}

/* The depth and amplitude PNGs and the PLY, each encoded and staged as
 * soon as it is ready: the part of mosaic_save that runs on a thread of its
 * own beside the preview's, so that one file's fsync waits while the next
 * is encoded. */
struct encoded {
	const struct mosaic *m;
	const char *mdir;        /* where the files go */
	bool do_fsync;
	struct staged *depth, *amplitude, *cloud;
	int rc;                  /* 0 or -errno */
	const char *what;        /* the file it failed on */
	bool encoding;           /* it failed encoding (else writing, with err) */
	char err[1600];
};

/* Stages the encoded file st and frees it; stops the thread's work at the
 * first failure. */
static int write_encoded(struct encoded *e, struct staged *st, int rc, void *data, size_t len)
{
	e->what = st->name;
	if (rc == 0)
		rc = stage_file(e->mdir, st, data, len, e->do_fsync, e->err, sizeof(e->err));
	else
		e->encoding = true;
	free(data);
	e->rc = rc;
	return rc;
}

static void *encode_files(void *arg)
{
	struct encoded *e = arg;
	const struct mosaic *m = e->m;
	size_t np = (size_t)m->g.width * (size_t)m->g.height;
	uint16_t *px = malloc(np * sizeof(uint16_t));
	void *buf = NULL;
	size_t len = 0;
	e->what = SCAN_MOSAIC_DEPTH;
	if (!px) {
		e->rc = -ENOMEM;
		e->encoding = true;
		return NULL;
	}
	for (size_t i = 0; i < np; i++) {
		uint16_t mm = to_u16(m->range[i] * 1000.0);
		px[i] = m->range[i] > 0 && mm == 0 ? 1 : mm;   /* a range under 0.5 mm is still a range */
	}
	int rc = png16_encode(px, m->g.width, m->g.height, &buf, &len);
	if (write_encoded(e, e->depth, rc, buf, len) == 0) {
		for (size_t i = 0; i < np; i++)
			px[i] = m->range[i] > 0 ? to_u16(m->amplitude[i]) : 0;
		rc = png16_encode(px, m->g.width, m->g.height, &buf, &len);
		(void)write_encoded(e, e->amplitude, rc, buf, len);
	}
	free(px);
	if (e->rc == 0) {
		unsigned char *ply = NULL;
		size_t ply_len = 0;
		rc = encode_ply(m, &ply, &ply_len);
		(void)write_encoded(e, e->cloud, rc, ply, ply_len);
	}
	return NULL;
}

/* The frames used whose pose the registration flagged, from
 * DIR/registration.json ("rig" "frames"), as [{"index", "note"}]: a mosaic
 * says which of its frames stand on a pose not to be trusted blindly. Only
 * for the scan's own poses.txt; a registration.json that is missing or
 * unreadable gives an empty list (the mosaic does not depend on it). */
static json_t *flagged_poses_json(const char *dir, const struct mosaic *m, const struct mosaic_save_info *info)
{
	json_t *list = json_array();
	if (!list || !dir || (info && info->poses && strcmp(info->poses, SCAN_POSES) != 0))
		return list;
	char path[1100], *text = NULL;
	size_t len = 0;
	snprintf(path, sizeof(path), "%s/" SCAN_REGISTRATION, dir);
	if (store_read_file(path, STORE_MAX_FILE, &text, &len) < 0)
		return list;
	json_t *reg = json_loadb(text, len, 0, NULL);
	free(text);
	json_t *frames = json_object_get(json_object_get(reg, "rig"), "frames");
	for (size_t i = 0; json_is_array(frames) && i < json_array_size(frames); i++) {
		json_t *f = json_array_get(frames, i), *ix = json_object_get(f, "index"),
		       *note = json_object_get(f, "note");
		if (!json_is_true(json_object_get(f, "flagged")) || !json_is_integer(ix))
			continue;
		bool used = false;
		for (int k = 0; k < m->nframes && !used; k++)
			used = m->frames[k].status == MOSAIC_FRAME_USED &&
			       (json_int_t)m->frames[k].index == json_integer_value(ix);
		if (used)
			json_array_append_new(list, json_pack("{sIss}", "index", json_integer_value(ix), "note",
							      json_is_string(note) ? json_string_value(note) : ""));
	}
	json_decref(reg);
	return list;
}

static json_t *mosaic_json(const char *dir, const struct mosaic *m, const struct mosaic_save_info *info)
{
	const struct mosaic_geom *g = &m->g;
	json_t *root = json_object(), *used = json_array(), *out = json_array(), *gains = json_array();
	json_t *files = json_pack("{ssssssss}", "depth", SCAN_MOSAIC_DIR "/" SCAN_MOSAIC_DEPTH, "amplitude", SCAN_MOSAIC_DIR "/" SCAN_MOSAIC_AMPLITUDE,
				  "preview", SCAN_MOSAIC_DIR "/" SCAN_MOSAIC_PREVIEW, "cloud", SCAN_MOSAIC_DIR "/" SCAN_MOSAIC_CLOUD);
	bool ok = root && used && out && gains && files;
	for (int i = 0; ok && i < m->nframes; i++) {
		const struct mosaic_frame_report *f = &m->frames[i];
		if (f->status == MOSAIC_FRAME_USED) {
			ok = json_array_append_new(used, json_integer(f->index)) == 0 &&
			     json_array_append_new(gains, json_real(f->gain)) == 0;
		} else {
			ok = json_array_append_new(out, json_pack("{sIss}", "index", (json_int_t)f->index, "reason",
								  mosaic_frame_status_name(f->status))) == 0;
		}
	}
	ok = ok && put(root, "format", json_string(MOSAIC_FORMAT)) &&
	     put(root, "version", json_integer(MOSAIC_VERSION)) &&
	     put(root, "projection", json_string(mosaic_projection_name(g->projection))) &&
	     put(root, "width", json_integer(g->width)) && put(root, "height", json_integer(g->height)) &&
	     put(root, "full_turn", json_boolean(g->full_turn)) && put(root, "centre", vec3(g->centre)) &&
	     put(root, "axis", vec3(g->axis)) && put(root, "forward", vec3(g->forward)) &&
	     put(root, "u0", json_real(g->u0)) && put(root, "du", json_real(g->du)) &&
	     put(root, "v0", json_real(g->v0)) && put(root, "dv", json_real(g->dv)) &&
	     put(root, "pixel_deg", json_real(m->pixel_rad * 57.29577951308232)) &&
	     put(root, "range_unit", json_string("mm from centre along the pixel's ray, 0 = empty")) &&
	     put(root, "axis_source", json_string(mosaic_axis_source_name(m->axis_source))) &&
	     put(root, "axis_fit_rms_m", json_real(m->axis_fit_rms_m)) &&
	     put(root, "poses", json_string(info && info->poses ? info->poses : "")) &&
	     put(root, "frames_used", json_incref(used)) && put(root, "frames_left_out", json_incref(out)) &&
	     put(root, "flagged_poses", flagged_poses_json(dir, m, info)) &&
	     put(root, "gains", json_incref(gains)) && put(root, "valid_pixels", json_integer(m->valid)) &&
	     put(root, "files", json_incref(files));
	json_decref(used);
	json_decref(out);
	json_decref(gains);
	json_decref(files);
	if (!ok) {
		json_decref(root);
		return NULL;
	}
	return root;
}

int mosaic_save(const char *dir, const struct mosaic *m, const struct mosaic_save_info *info, char *err,
		size_t errlen)
{
	if (!dir || !m || !m->range || !m->amplitude || m->g.width < 1 || m->g.height < 1) {
		tm_seterr(err, errlen, "mosaic: nothing to save");
		return -EINVAL;
	}
	if (strlen(dir) > 1000) {
		tm_seterr(err, errlen, "%.64s...: directory name too long", dir);
		return -ENAMETOOLONG;
	}
	bool do_fsync = info ? info->do_fsync : true;
	char sub[1100];
	snprintf(sub, sizeof(sub), "%s/" SCAN_MOSAIC_DIR, dir);
	if (mkdir(sub, 0777) < 0 && errno != EEXIST) {
		int e = errno;
		tm_seterr(err, errlen, "%s: %s", sub, strerror(e));
		return -e;
	}
	/* the files go into the directory made (or found) here, never through
	 * a symlink someone put in its place */
	int subfd = open(sub, O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
	if (subfd < 0) {
		int e = errno;
		struct stat st;
		bool link = (e == ELOOP || e == ENOTDIR) && lstat(sub, &st) == 0 && S_ISLNK(st.st_mode);
		tm_seterr(err, errlen, "%s: %s", sub,
			     link ? "a symlink, not the scan's own directory: refused (remove it)" : strerror(e));
		return -e;
	}
	char mdir[sizeof(sub)];
	if (store_fd_path(subfd, mdir, sizeof(mdir)) < 0)
		snprintf(mdir, sizeof(mdir), "%s", sub);   /* no /proc: the path is all there is */
	(void)store_clean_temporaries(mdir);   /* a stale temporary costs room, not the mosaic */
	const struct mosaic_geom *g = &m->g;
	/* the PNGs and the PLY are encoded and written on a second thread while
	 * this one renders and writes the preview (together they are most of
	 * the time), each to a temporary; only when all four are whole do they
	 * take their places, and mosaic.json, which names them, comes last */
	struct staged files[] = { { .name = SCAN_MOSAIC_DEPTH }, { .name = SCAN_MOSAIC_AMPLITUDE },
				  { .name = SCAN_MOSAIC_PREVIEW }, { .name = SCAN_MOSAIC_CLOUD } };
	struct encoded enc = { .m = m, .mdir = mdir, .do_fsync = do_fsync, .depth = &files[0],
			       .amplitude = &files[1], .cloud = &files[3] };
	pthread_t th;
	bool threaded = pthread_create(&th, NULL, encode_files, &enc) == 0;
	if (!threaded)
		encode_files(&enc);
	void *png = NULL;
	size_t len = 0;
	char title[256];
	snprintf(title, sizeof(title), "%s%s%s %dx%d, %d of %d frames, %.3f deg/px",
		 info && info->scan_id ? info->scan_id : "", info && info->scan_id ? "  " : "",
		 mosaic_projection_name(g->projection), g->width, g->height, m->frames_used, m->nframes,
		 m->pixel_rad * 57.29577951308232);
	int pr = mosaic_preview_png(m, title, &png, &len);
	char perr[1600] = "";
	if (pr == 0)
		pr = stage_file(mdir, &files[2], png, len, do_fsync, perr, sizeof(perr));
	else
		snprintf(perr, sizeof(perr), "%s/preview.png: cannot render: %s", sub, strerror(-pr));
	free(png);
	if (threaded)
		pthread_join(th, NULL);
	/* the other thread's failure first: its files come first in the list */
	int r = enc.rc;
	if (r < 0 && enc.encoding && r == -EINVAL && strcmp(enc.what, SCAN_MOSAIC_CLOUD) == 0)
		tm_seterr(err, errlen, "%s/%s: the mosaic's geometry is broken", sub, enc.what);
	else if (r < 0 && enc.encoding)
		tm_seterr(err, errlen, "%s/%s: cannot encode: %s", sub, enc.what, strerror(-r));
	else if (r < 0)
		tm_seterr(err, errlen, "%s", enc.err);
	if (r == 0 && pr < 0) {
		r = pr;
		tm_seterr(err, errlen, "%s", perr);
	}
	for (size_t i = 0; i < sizeof(files) / sizeof(files[0]); i++) {
		if (!files[i].have)
			continue;
		char path[1400];
		snprintf(path, sizeof(path), "%s/%s", mdir, files[i].name);
		if (r == 0 && rename(files[i].tmp, path) < 0) {
			r = -errno;
			tm_seterr(err, errlen, "%s: %s", path, strerror(-r));
		}
		if (r < 0)
			(void)unlink(files[i].tmp);
	}
	/* the four renames durable at once, before mosaic.json names them */
	if (r == 0 && do_fsync && fsync(subfd) < 0 && errno != EINVAL) {
		r = -errno;
		tm_seterr(err, errlen, "%s: fsync: %s", sub, strerror(-r));
	}
	close(subfd);
	if (r < 0) {
		if (err)
			store_path_humanize(err, errlen, mdir, sub);
		return r;
	}
	json_t *root = mosaic_json(dir, m, info);
	char path[1400];
	snprintf(path, sizeof(path), "%s/" SCAN_MOSAIC_JSON, dir);
	r = store_write_json(path, root, do_fsync, err, errlen);
	json_decref(root);
	return r;
}

/* --- reading ------------------------------------------------------------- */

static int get_num(json_t *root, const char *key, double *out, const char *path, char *err, size_t errlen)
{
	json_t *v = json_object_get(root, key);
	if (!v || !json_is_number(v) || !isfinite(json_number_value(v))) {
		tm_seterr(err, errlen, "%s: %s: %s", path, key, v ? "expected a finite number" : "missing");
		return -EINVAL;
	}
	*out = json_number_value(v);
	return 0;
}

static int get_vec(json_t *root, const char *key, double out[3], const char *path, char *err, size_t errlen)
{
	json_t *v = json_object_get(root, key);
	if (!v || !json_is_array(v) || json_array_size(v) != 3) {
		tm_seterr(err, errlen, "%s: %s: %s", path, key, v ? "expected 3 numbers" : "missing");
		return -EINVAL;
	}
	for (size_t k = 0; k < 3; k++) {
		json_t *x = json_array_get(v, k);
		if (!json_is_number(x) || !isfinite(json_number_value(x))) {
			tm_seterr(err, errlen, "%s: %s[%zu]: expected a finite number", path, key, k);
			return -EINVAL;
		}
		out[k] = json_number_value(x);
	}
	return 0;
}

int mosaic_load_geom(const char *dir, struct mosaic_geom *g, char *err, size_t errlen)
{
	char path[1100];
	if (!dir || strlen(dir) > 1000) {
		tm_seterr(err, errlen, "mosaic: bad directory name");
		return -EINVAL;
	}
	snprintf(path, sizeof(path), "%s/" SCAN_MOSAIC_JSON, dir);
	json_t *root;
	int r = store_read_json(path, &root, err, errlen);
	if (r < 0)
		return r;
	memset(g, 0, sizeof(*g));
	r = -EINVAL;
	json_t *fmt = json_object_get(root, "format"), *ver = json_object_get(root, "version");
	json_t *proj = json_object_get(root, "projection"), *w = json_object_get(root, "width");
	json_t *h = json_object_get(root, "height"), *full = json_object_get(root, "full_turn");
	if (!json_is_string(fmt) || strcmp(json_string_value(fmt), MOSAIC_FORMAT) != 0)
		tm_seterr(err, errlen, "%s: format: expected \"%s\"", path, MOSAIC_FORMAT);
	else if (!json_is_integer(ver) || json_integer_value(ver) != MOSAIC_VERSION)
		tm_seterr(err, errlen, "%s: version: expected %d", path, MOSAIC_VERSION);
	else if (!json_is_string(proj) || mosaic_projection_parse(json_string_value(proj), &g->projection) < 0)
		tm_seterr(err, errlen, "%s: projection: expected cylindrical, spherical or planar", path);
	else if (!json_is_integer(w) || json_integer_value(w) < 1 || json_integer_value(w) > STORE_MAX_SIDE)
		tm_seterr(err, errlen, "%s: width: expected an integer 1..%d", path, STORE_MAX_SIDE);
	else if (!json_is_integer(h) || json_integer_value(h) < 1 || json_integer_value(h) > STORE_MAX_SIDE)
		tm_seterr(err, errlen, "%s: height: expected an integer 1..%d", path, STORE_MAX_SIDE);
	else if (!json_is_boolean(full))
		tm_seterr(err, errlen, "%s: full_turn: expected a boolean", path);
	else if (get_vec(root, "centre", g->centre, path, err, errlen) == 0 &&
		 get_vec(root, "axis", g->axis, path, err, errlen) == 0 &&
		 get_vec(root, "forward", g->forward, path, err, errlen) == 0 &&
		 get_num(root, "u0", &g->u0, path, err, errlen) == 0 && get_num(root, "du", &g->du, path, err, errlen) == 0 &&
		 get_num(root, "v0", &g->v0, path, err, errlen) == 0 && get_num(root, "dv", &g->dv, path, err, errlen) == 0) {
		g->width = (int)json_integer_value(w);
		g->height = (int)json_integer_value(h);
		g->full_turn = json_is_true(full);
		double d[3];
		if (mosaic_pixel_ray(g, 0, 0, d) < 0)
			tm_seterr(err, errlen, "%s: the geometry does not give rays (axis and forward must be "
				     "perpendicular unit vectors, du and dv not 0)", path);
		else
			r = 0;
	}
	json_decref(root);
	return r;
}

int mosaic_load_range(const char *dir, const struct mosaic_geom *g, uint16_t *mm, char *err, size_t errlen)
{
	char path[1100];
	if (!dir || strlen(dir) > 1000 || !g || !mm) {
		tm_seterr(err, errlen, "mosaic: bad arguments");
		return -EINVAL;
	}
	snprintf(path, sizeof(path), "%s/" SCAN_MOSAIC_DIR "/" SCAN_MOSAIC_DEPTH, dir);
	char *buf = NULL;
	size_t len = 0;
	int r = store_read_file(path, STORE_MAX_FILE, &buf, &len);
	if (r < 0) {
		tm_seterr(err, errlen, "%s: %s", path, r == -EFBIG ? "too large, refused as damaged" : strerror(-r));
		return r;
	}
	char why[256] = "";
	r = png16_decode(buf, len, g->width, g->height, mm, why, sizeof(why));
	free(buf);
	if (r < 0)
		tm_seterr(err, errlen, "%s: %s", path, why);
	return r;
}

/* --- checking what a scan's mosaic.json names ------------------------------- */

/* A PNG file whole to its end: the signature, an IHDR of this size (w, h
 * 0: any) and the IEND chunk last. */
static int check_png_file(const char *path, int w, int h, char *err, size_t errlen)
{
	static const unsigned char sig[8] = { 0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n' };
	static const unsigned char iend[12] = { 0, 0, 0, 0, 'I', 'E', 'N', 'D', 0xae, 0x42, 0x60, 0x82 };
	char *buf = NULL;
	size_t len = 0;
	int r = store_read_file(path, STORE_MAX_FILE, &buf, &len);
	if (r < 0) {
		tm_seterr(err, errlen, "%s: %s", path, strerror(-r));
		return r;
	}
	const unsigned char *b = (const unsigned char *)buf;
	r = 0;
	if (len < 8 + 25 + 12 || memcmp(b, sig, 8) != 0 || memcmp(b + 12, "IHDR", 4) != 0) {
		tm_seterr(err, errlen, "%s: not a PNG", path);
		r = -EINVAL;
	} else if (memcmp(b + len - 12, iend, 12) != 0) {
		tm_seterr(err, errlen, "%s: cut short (no IEND at its end)", path);
		r = -EINVAL;
	} else {
		long pw = (long)b[16] << 24 | b[17] << 16 | b[18] << 8 | b[19];
		long ph = (long)b[20] << 24 | b[21] << 16 | b[22] << 8 | b[23];
		if ((w && pw != w) || (h && ph != h)) {
			tm_seterr(err, errlen, "%s: %ldx%ld, the mosaic is %dx%d", path, pw, ph, w, h);
			r = -EINVAL;
		}
	}
	free(buf);
	return r;
}

int mosaic_check(const char *dir, struct mosaic_check *out, char *err, size_t errlen)
{
	char path[1100];
	memset(out, 0, sizeof(*out));
	int r = mosaic_load_geom(dir, &out->g, err, errlen);
	if (r < 0)
		return r;
	const size_t np = (size_t)out->g.width * (size_t)out->g.height;
	uint16_t *px = malloc(np * sizeof(*px));
	if (!px) {
		tm_seterr(err, errlen, "%s: out of memory", dir);
		return -ENOMEM;
	}
	if ((r = mosaic_load_range(dir, &out->g, px, err, errlen)) < 0)
		goto done;
	for (size_t i = 0; i < np; i++)
		out->valid += px[i] > 0;
	/* the amplitude: 16-bit, the mosaic's size */
	snprintf(path, sizeof(path), "%s/" SCAN_MOSAIC_DIR "/" SCAN_MOSAIC_AMPLITUDE, dir);
	char *buf = NULL;
	size_t len = 0;
	if ((r = store_read_file(path, STORE_MAX_FILE, &buf, &len)) < 0) {
		tm_seterr(err, errlen, "%s: %s", path, strerror(-r));
		goto done;
	}
	char why[256] = "";
	r = png16_decode(buf, len, out->g.width, out->g.height, px, why, sizeof(why));
	free(buf);
	if (r < 0) {
		tm_seterr(err, errlen, "%s: %s", path, why);
		goto done;
	}
	snprintf(path, sizeof(path), "%s/" SCAN_MOSAIC_DIR "/" SCAN_MOSAIC_PREVIEW, dir);
	if ((r = check_png_file(path, 0, 0, err, errlen)) < 0)
		goto done;
	/* the cloud: one vertex per valid pixel, the header's count, the
	 * file's length to the byte */
	snprintf(path, sizeof(path), "%s/" SCAN_MOSAIC_DIR "/" SCAN_MOSAIC_CLOUD, dir);
	if ((r = store_read_file(path, STORE_MAX_FILE, &buf, &len)) < 0) {
		tm_seterr(err, errlen, "%s: %s", path, strerror(-r));
		goto done;
	}
	const char *end = len > 4 ? memmem(buf, len, "end_header\n", 11) : NULL;
	const char *ve = end ? memmem(buf, (size_t)(end - buf), "element vertex ", 15) : NULL;
	unsigned long long nv = 0;
	r = 0;
	if (len < 4 || memcmp(buf, "ply\n", 4) != 0 || !end || !ve || sscanf(ve + 15, "%llu", &nv) != 1 ||
	    !memmem(buf, (size_t)(end - buf), "format binary_little_endian 1.0\n", 32)) {
		tm_seterr(err, errlen, "%s: not the PLY the mosaic writes", path);
		r = -EINVAL;
	} else if ((size_t)(end + 11 - buf) + nv * PLY_VERTEX != len) {
		tm_seterr(err, errlen, "%s: %zu bytes, its header says %llu vertices (%llu bytes)", path, len, nv,
			     (unsigned long long)(end + 11 - buf) + nv * PLY_VERTEX);
		r = -EINVAL;
	} else if (nv != out->valid) {
		tm_seterr(err, errlen, "%s: %llu points, the depth mosaic has %zu valid pixels", path, nv, out->valid);
		r = -EINVAL;
	}
	free(buf);
	out->points = (size_t)nv;
done:
	free(px);
	return r;
}

int scan_mosaic_save(const char *dir, const char *poses_path, const struct mosaic *m, bool do_fsync,
		     struct scan_mosaic_result *res, char *err, size_t errlen)
{
	double t0 = clock_mono_ms();
	/* the scan's id is its directory's name; a directory reached through
	 * a descriptor (store_fd_path) has it from the kernel */
	char real[PATH_MAX];
	ssize_t rl = strncmp(dir, "/proc/self/fd/", 14) == 0 ? readlink(dir, real, sizeof(real) - 1) : -1;
	if (rl > 0)
		real[rl] = '\0';
	const char *named = rl > 0 ? real : dir;
	const char *base = strrchr(named, '/');
	base = base && base[1] ? base + 1 : named;
	const char *pname = poses_path ? poses_path : SCAN_POSES;
	struct mosaic_save_info info = { .scan_id = base, .poses = pname, .do_fsync = do_fsync };
	int hold = store_scan_hold(dir);
	if (hold < 0) {
		tm_seterr(err, errlen, "%s: cannot lock: %s", dir, strerror(-hold));
		return hold;
	}
	int r = mosaic_save(dir, m, &info, err, errlen);
	store_scan_release(hold);
	res->save_ms = clock_mono_ms() - t0;
	res->total_ms += res->save_ms;
	if (r == 0)
		snprintf(res->preview, sizeof(res->preview), "%s/" SCAN_MOSAIC_DIR "/" SCAN_MOSAIC_PREVIEW, dir);
	return r;
}

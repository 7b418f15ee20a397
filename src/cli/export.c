/* export.c - tofmosaic export --points SCAN_DIR OUT_DIR: every frame's points
 * and the mosaic's, as packed records and a JSON manifest, for tools that
 * write other formats (tools/tofmosaic-e57 writes ASTM E57 from them) and
 * for NumPy (np.fromfile with the manifest's dtype).
 *
 * A frame's records are its pixels with a depth, in row-major order, in its
 * own camera frame (OpenCV axes, metres: x = ray_x z, y = ray_y z, z the
 * depth), from the lens model the registration uses; its pose (from
 * poses.txt or --poses, matched by time stamp) maps them into frame 0's
 * camera frame, the reference of the scan. The mosaic's records are its
 * pixels with a range, in spherical coordinates about the mosaic centre in
 * a frame whose z is up (against the mosaic's axis) and whose x is the
 * mosaic's forward (azimuth 0); its pose maps that frame into the
 * reference. Intensities are the amplitudes without the SR4000's saturation
 * flag. OUT_DIR must not exist: nothing is overwritten, and a failed export
 * leaves none behind. */
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include <jansson.h>

#include "cli/commands.h"
#include "tofmosaic/common/frame.h"
#include "tofmosaic/common/geom.h"
#include "tofmosaic/store/mosaic_io.h"
#include "tofmosaic/store/store.h"
#include "tofmosaic/vision/mosaic.h"
#include "tofmosaic/vision/vision.h"

#define FORMAT "tofmosaic-points"
#define VERSION 1
#define RECORD_SIZE 40   /* four little-endian float64, two int32 */

static const char *const usage_text =
	"usage: tofmosaic export --points SCAN_DIR OUT_DIR [--poses FILE]\n"
	"  every frame's points (its own camera frame, with its pose) and the mosaic's\n"
	"  (spherical about its centre) as packed records and OUT_DIR/manifest.json;\n"
	"  OUT_DIR must not exist. tools/tofmosaic-e57 makes an E57 file of them.\n";

static void put_f64(unsigned char *p, double v)
{
	uint64_t u;
	memcpy(&u, &v, 8);
	for (int i = 0; i < 8; i++)
		p[i] = (unsigned char)(u >> (8 * i));
}

static void put_i32(unsigned char *p, int32_t v)
{
	uint32_t u = (uint32_t)v;
	for (int i = 0; i < 4; i++)
		p[i] = (unsigned char)(u >> (8 * i));
}

static void put_record(unsigned char *p, double a, double b, double c, double intensity, int row, int col)
{
	put_f64(p, a);
	put_f64(p + 8, b);
	put_f64(p + 16, c);
	put_f64(p + 24, intensity);
	put_i32(p + 32, row);
	put_i32(p + 36, col);
}

/* Writes n records to OUT/name. 0 or -errno with the reason in err. */
static int write_records(const char *out, const char *name, const unsigned char *rec, size_t n, char *err,
			 size_t errlen)
{
	char path[1400];
	snprintf(path, sizeof(path), "%s/%s", out, name);
	FILE *f = fopen(path, "wbx");
	if (!f) {
		int e = errno;
		snprintf(err, errlen, "%s: %s", path, strerror(e));
		return -e;
	}
	bool ok = fwrite(rec, RECORD_SIZE, n, f) == n;
	ok = fclose(f) == 0 && ok;
	if (!ok) {
		int e = errno ? errno : EIO;
		snprintf(err, errlen, "%s: %s", path, strerror(e));
		return -e;
	}
	return 0;
}

static json_t *pose_json(const struct tm_pose *p)
{
	/* E57's order: w, x, y, z */
	return json_pack("{s[fff]s[ffff]}", "translation", p->t[0], p->t[1], p->t[2], "rotation_wxyz", p->q[3],
			 p->q[0], p->q[1], p->q[2]);
}

static json_t *fields_json(const char *a, const char *b, const char *c)
{
	return json_pack("[ssssss]", a, b, c, "intensity", "row", "column");
}

/* The frames: one record file each, and their entries in scans. */
static int export_frames(const struct scan *s, const struct tum_entry *te, int nte, const char *out, json_t *scans,
			 json_t *skipped, char *err, size_t errlen)
{
	const int W = s->intr.width, H = s->intr.height, nf = s->nframes;
	const size_t np = (size_t)W * (size_t)H;
	float *xy = malloc(np * 2 * sizeof(float));
	unsigned char *rec = malloc(np * RECORD_SIZE);
	int64_t *utimes = malloc((size_t)(nf > 0 ? nf : 1) * sizeof(*utimes));
	int *match = malloc((size_t)(nf > 0 ? nf : 1) * sizeof(*match));
	struct tm_frame *f = tm_frame_new(W, H, true);
	int r = 0;
	if (!xy || !rec || !utimes || !match || !f) {
		snprintf(err, errlen, "out of memory");
		r = -ENOMEM;
		goto out;
	}
	if ((r = vis_pixel_rays(&s->intr, xy)) < 0) {
		snprintf(err, errlen, "%s: the camera model in scan.json gives no rays", s->dir);
		goto out;
	}
	for (int i = 0; i < nf; i++)
		utimes[i] = s->frames[i].utime;
	(void)tum_match(te, nte, utimes, nf, match);
	for (int i = 0; i < nf; i++) {
		const struct scan_frame_entry *fe = &s->frames[i];
		if (match[i] < 0) {
			json_array_append_new(skipped, json_pack("{sis}", "index", (int)fe->index, "why", "no pose"));
			continue;
		}
		char why[1200];
		if ((r = scan_load_frame(s, i, f, why, sizeof(why))) < 0) {
			snprintf(err, errlen, "%s", why);
			goto out;
		}
		size_t n = 0;
		int no_ray = 0;
		for (int v = 0; v < H; v++)
			for (int u = 0; u < W; u++) {
				size_t k = (size_t)v * (size_t)W + (size_t)u;
				double z = f->depth[k] * 1e-3;
				if (!f->depth[k])
					continue;
				if (!isfinite(xy[2 * k]) || !isfinite(xy[2 * k + 1])) {
					no_ray++;   /* beyond the radius the lens model reaches */
					continue;
				}
				/* the amplitude without the camera's saturation flag (bit 15) */
				put_record(rec + n * RECORD_SIZE, xy[2 * k] * z, xy[2 * k + 1] * z, z,
					   f->amplitude[k] & 0x7fff, v, u);
				n++;
			}
		char name[64];
		snprintf(name, sizeof(name), "frame_%04u.bin", fe->index);
		if ((r = write_records(out, name, rec, n, err, errlen)) < 0)
			goto out;
		char title[64];
		snprintf(title, sizeof(title), "frame %u", fe->index);
		json_t *e = json_pack("{sssssisIsssisisisoso}", "kind", "frame", "name", title, "index", (int)fe->index,
				      "utime", (json_int_t)fe->utime, "file", name, "count", (int)n, "rows", H,
				      "columns", W, "fields", fields_json("x", "y", "z"), "pose",
				      pose_json(&te[match[i]].pose));
		if (!e || json_array_append_new(scans, e) < 0) {
			snprintf(err, errlen, "out of memory");
			r = -ENOMEM;
			goto out;
		}
		if (fe->has_angle)
			json_object_set_new(e, "angle_deg", json_real(fe->angle_deg));
		json_object_set_new(e, "no_ray", json_integer(no_ray));
	}
out:
	free(xy);
	free(rec);
	free(utimes);
	free(match);
	tm_frame_free(f);
	return r;
}

/* The mosaic, when the scan has one: spherical records and its entry. */
static int export_mosaic(const char *dir, const char *out, json_t *scans, json_t *skipped, char *err, size_t errlen)
{
	struct mosaic_geom g;
	char why[600], path[1100];
	snprintf(path, sizeof(path), "%s/" SCAN_MOSAIC_JSON, dir);
	if (access(path, F_OK) != 0) {
		json_array_append_new(skipped, json_pack("{ss}", "mosaic", "the scan has no mosaic.json"));
		return 0;
	}
	if (mosaic_load_geom(dir, &g, why, sizeof(why)) < 0) {
		snprintf(err, errlen, "%s", why);
		return -EINVAL;
	}
	const size_t np = (size_t)g.width * (size_t)g.height;
	uint16_t *mm = malloc(np * sizeof(uint16_t)), *amp = malloc(np * sizeof(uint16_t));
	unsigned char *rec = malloc(np * RECORD_SIZE);
	char *png = NULL;
	size_t len = 0;
	int r = 0;
	if (!mm || !amp || !rec) {
		snprintf(err, errlen, "out of memory");
		r = -ENOMEM;
		goto out;
	}
	if ((r = mosaic_load_range(dir, &g, mm, why, sizeof(why))) < 0) {
		snprintf(err, errlen, "%s", why);
		goto out;
	}
	snprintf(path, sizeof(path), "%s/" SCAN_MOSAIC_DIR "/" SCAN_MOSAIC_AMPLITUDE, dir);
	if ((r = store_read_file(path, (64u << 20), &png, &len)) < 0) {
		snprintf(err, errlen, "%s: %s", path, strerror(-r));
		goto out;
	}
	if ((r = png16_decode(png, len, g.width, g.height, amp, why, sizeof(why))) < 0) {
		snprintf(err, errlen, "%s: %s", path, why);
		goto out;
	}
	/* the local frame: x forward, z up (the axis points down), y = z x x */
	double ex[3] = { g.forward[0], g.forward[1], g.forward[2] }, ez[3] = { -g.axis[0], -g.axis[1], -g.axis[2] };
	double ey[3] = { ez[1] * ex[2] - ez[2] * ex[1], ez[2] * ex[0] - ez[0] * ex[2], ez[0] * ex[1] - ez[1] * ex[0] };
	double R[9] = { ex[0], ey[0], ez[0], ex[1], ey[1], ez[1], ex[2], ey[2], ez[2] };   /* columns ex ey ez */
	struct tm_pose pose;
	memcpy(pose.t, g.centre, sizeof(pose.t));
	geom_mat_to_quat(R, pose.q);
	size_t n = 0;
	for (int v = 0; v < g.height; v++)
		for (int u = 0; u < g.width; u++) {
			size_t k = (size_t)v * (size_t)g.width + (size_t)u;
			double p[3];
			if (!mm[k] || mosaic_pixel_point(&g, u, v, mm[k] * 1e-3, p) < 0)
				continue;
			double d[3] = { p[0] - g.centre[0], p[1] - g.centre[1], p[2] - g.centre[2] };
			double lx = d[0] * ex[0] + d[1] * ex[1] + d[2] * ex[2];
			double ly = d[0] * ey[0] + d[1] * ey[1] + d[2] * ey[2];
			double lz = d[0] * ez[0] + d[1] * ez[1] + d[2] * ez[2];
			double range = sqrt(lx * lx + ly * ly + lz * lz);
			put_record(rec + n * RECORD_SIZE, range, atan2(ly, lx), atan2(lz, hypot(lx, ly)), amp[k], v, u);
			n++;
		}
	if ((r = write_records(out, "mosaic.bin", rec, n, err, errlen)) < 0)
		goto out;
	json_t *e = json_pack("{sssssssisisisssoso}", "kind", "mosaic", "name", "mosaic", "projection",
					      mosaic_projection_name(g.projection), "count", (int)n, "rows", g.height,
					      "columns", g.width, "file", "mosaic.bin", "fields",
					      fields_json("range", "azimuth", "elevation"), "pose", pose_json(&pose));
	if (!e || json_array_append_new(scans, e) < 0) {
		snprintf(err, errlen, "out of memory");
		r = -ENOMEM;
	}
out:
	free(mm);
	free(amp);
	free(rec);
	free(png);
	return r;
}

/* A failed export removes what it made: OUT_DIR is its own (it did not
 * exist), and holds only files it wrote. */
static void remove_out(const char *out)
{
	DIR *d = opendir(out);
	if (d) {
		struct dirent *de;
		while ((de = readdir(d)))
			if (strcmp(de->d_name, ".") != 0 && strcmp(de->d_name, "..") != 0)
				(void)unlinkat(dirfd(d), de->d_name, 0);
		closedir(d);
	}
	(void)rmdir(out);
}

static int run(const char *dir, const char *out, const char *poses)
{
	char err[2048] = "", ppath[1200];
	struct scan *s = scan_open(dir, err, sizeof(err));
	if (!s) {
		fprintf(stderr, "tofmosaic export: %s\n", err);
		return 1;
	}
	if (poses)
		snprintf(ppath, sizeof(ppath), "%s", poses);
	else
		snprintf(ppath, sizeof(ppath), "%s/" SCAN_POSES, dir);
	struct tum_entry *te = NULL;
	int nte = 0;
	if (tum_read(ppath, &te, &nte, err, sizeof(err)) < 0) {
		fprintf(stderr, "tofmosaic export: %s%s\n", err,
			poses ? "" : " (tofmosaic process SCAN_DIR writes it)");
		scan_close(s);
		return 1;
	}
	if (mkdir(out, 0755) < 0) {
		fprintf(stderr, "tofmosaic export: %s: %s%s\n", out, strerror(errno),
			errno == EEXIST ? " (OUT_DIR must not exist: nothing is overwritten)" : "");
		free(te);
		scan_close(s);
		return 1;
	}
	/* the scan's id is its directory's name */
	char id[256];
	snprintf(id, sizeof(id), "%s", dir);
	for (size_t l = strlen(id); l > 1 && id[l - 1] == '/'; l--)
		id[l - 1] = '\0';
	const char *base = strrchr(id, '/');
	if (base && base[1])
		memmove(id, base + 1, strlen(base + 1) + 1);
	const struct tm_intrinsics *in = &s->intr;
	json_t *scans = json_array(), *skipped = json_array();
	json_t *root = json_pack(
		"{sssisssss{sisisfsfsfsfs[fffff]}s{sis[[ss][ss][ss][ss][ss][ss]]}}", "format", FORMAT, "version",
		VERSION, "scan_id", id, "reference",
		"frame 0's camera: x right, y down, z forward (OpenCV), metres", "camera", "width", in->width,
		"height", in->height, "fx", in->fx, "fy", in->fy, "cx", in->cx, "cy", in->cy, "distortion",
		in->dist[0], in->dist[1], in->dist[2], in->dist[3], in->dist[4], "record", "size", RECORD_SIZE,
		"dtype", "a", "<f8", "b", "<f8", "c", "<f8", "intensity", "<f8", "row", "<i4", "column", "<i4");
	/* a, b, c: each scan's "fields" name them (x y z, or range azimuth elevation) */
	int r = root && scans && skipped ? 0 : -ENOMEM;
	if (r == 0)
		r = export_frames(s, te, nte, out, scans, skipped, err, sizeof(err));
	if (r == 0)
		r = export_mosaic(dir, out, scans, skipped, err, sizeof(err));
	if (r == 0) {
		json_object_set(root, "scans", scans);
		json_object_set(root, "skipped", skipped);
		char mpath[1400];
		snprintf(mpath, sizeof(mpath), "%s/manifest.json", out);
		if (json_dump_file(root, mpath, JSON_INDENT(1)) < 0) {
			snprintf(err, sizeof(err), "%s: cannot write", mpath);
			r = -EIO;
		}
	}
	if (r < 0) {
		fprintf(stderr, "tofmosaic export: %s\n", err[0] ? err : strerror(-r));
		remove_out(out);
	} else
		printf("%s: %zu scans, %zu left out (manifest.json says which and why)\n", out, json_array_size(scans),
		       json_array_size(skipped));
	json_decref(root);
	json_decref(scans);
	json_decref(skipped);
	free(te);
	scan_close(s);
	return r < 0 ? 1 : 0;
}

int cmd_export(int argc, char **argv)
{
	const char *dir = NULL, *out = NULL, *poses = NULL;
	bool points = false;
	for (int i = 1; i < argc; i++) {
		const char *a = argv[i];
		if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
			fputs(usage_text, stdout);
			return 0;
		} else if (strcmp(a, "--points") == 0) {
			points = true;
		} else if (strcmp(a, "--poses") == 0 && i + 1 < argc) {
			poses = argv[++i];
		} else if (a[0] == '-') {
			fprintf(stderr, "tofmosaic export: unknown option %s\n%s", a, usage_text);
			return 2;
		} else if (!dir) {
			dir = a;
		} else if (!out) {
			out = a;
		} else {
			fprintf(stderr, "tofmosaic export: too many arguments\n%s", usage_text);
			return 2;
		}
	}
	if (!points || !dir || !out) {
		fprintf(stderr, "%s", usage_text);
		return 2;
	}
	return run(dir, out, poses);
}

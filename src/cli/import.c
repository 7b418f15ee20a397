/* import.c - tofmosaic import --from bdat|mesa-dat FILE... --out SCAN_DIR:
 * real SR4000 recordings into a scan directory.
 *
 * Two passes: every file is parsed first (and the camera model fitted to
 * the first one's rays), so that a damaged file anywhere stops the import
 * before anything is written; the second pass parses each file again and
 * writes it through the scan writer, which marks the scan complete only
 * after the last frame. Frames are numbered in the order given; their time
 * is the mesa-dat time stamp when every file has one, else the file order
 * x 1 s; they carry no turntable angle (it is unknown). */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "cli/commands.h"
#include "tofmosaic/common/frame.h"
#include "tofmosaic/store/import.h"
#include "tofmosaic/store/store.h"
#include "tofmosaic/vision/vision.h"

static void import_usage(FILE *out)
{
	fprintf(out, "usage: tofmosaic import --from bdat|mesa-dat FILE... --out SCAN_DIR\n"
		     "  Writes the recorded SR4000 frames, in the order given, as a new scan\n"
		     "  directory, with the camera model fitted to the first file's rays.\n");
}

/* The first file's rays where its depth is valid: the fit's input. */
static int fit_camera(const struct imp_record *r, struct tm_intrinsics *intr, double *rms)
{
	float *z = malloc(IMP_PIXELS * sizeof(*z));
	if (!z)
		return -ENOMEM;
	for (size_t i = 0; i < IMP_PIXELS; i++)
		z[i] = r->depth[i] ? r->z[i] : NAN;
	int ret = vis_fit_intrinsics(r->x, r->y, z, r->width, r->height, intr, rms);
	free(z);
	return ret;
}

int cmd_import(int argc, char **argv)
{
	const char *from = NULL, *out = NULL;
	char **files = calloc((size_t)argc, sizeof(*files));
	int nfiles = 0, ret = 1;
	struct scan_writer *w = NULL;
	struct imp_record rec;
	memset(&rec, 0, sizeof(rec));
	if (!files) {
		fprintf(stderr, "tofmosaic import: out of memory\n");
		return 1;
	}
	bool only_files = false;
	for (int i = 1; i < argc; i++) {
		const char *a = argv[i];
		if (!only_files && (strcmp(a, "--from") == 0 || strcmp(a, "--out") == 0)) {
			if (i + 1 >= argc) {
				fprintf(stderr, "tofmosaic import: %s needs a value\n", a);
				goto usage;
			}
			*(a[2] == 'f' ? &from : &out) = argv[++i];
		} else if (!only_files && strncmp(a, "--from=", 7) == 0) {
			from = a + 7;
		} else if (!only_files && strncmp(a, "--out=", 6) == 0) {
			out = a + 6;
		} else if (!only_files && (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0)) {
			import_usage(stdout);
			free(files);
			return 0;
		} else if (!only_files && strcmp(a, "--") == 0) {
			only_files = true;
		} else if (!only_files && a[0] == '-' && a[1]) {
			fprintf(stderr, "tofmosaic import: unknown option '%s'\n", a);
			goto usage;
		} else {
			files[nfiles++] = argv[i];
		}
	}
	int fmt = imp_format_from_name(from);
	if (!from || !out || nfiles == 0) {
		fprintf(stderr, "tofmosaic import: %s\n",
			!from ? "--from is required" : !out ? "--out is required" : "no FILE to import");
		goto usage;
	}
	if (fmt < 0) {
		fprintf(stderr, "tofmosaic import: --from %s: expected bdat or mesa-dat\n", from);
		goto usage;
	}
	if (nfiles > SCAN_MAX_FRAMES) {
		fprintf(stderr, "tofmosaic import: %d files, a scan holds at most %d frames\n", nfiles,
			SCAN_MAX_FRAMES);
		goto usage;
	}
	char path[4096];
	snprintf(path, sizeof(path), "%s/" SCAN_JSON, out);
	struct stat st;
	if (stat(path, &st) == 0) {
		fprintf(stderr, "tofmosaic import: %s: already holds a scan (scan.json); choose a new directory\n",
			out);
		goto done;
	}

	/* pass 1: every file must parse; the camera from the first */
	char err[1024];
	struct tm_intrinsics intr;
	double rms = 0;
	bool all_timed = true;
	for (int i = 0; i < nfiles; i++) {
		if (imp_read_file(fmt, files[i], &rec, err, sizeof(err)) < 0) {
			fprintf(stderr, "tofmosaic import: %s\n", err);
			goto done;
		}
		all_timed = all_timed && rec.has_time;
		if (i == 0) {
			int r = fit_camera(&rec, &intr, &rms);
			if (r == -EINVAL) {
				fprintf(stderr,
					"tofmosaic import: %s: its rays fit no camera model (too few valid pixels, "
					"or x, y, z that are not SR_CoordTrfFlt output)\n",
					files[0]);
				goto done;
			}
			if (r < 0) {
				fprintf(stderr, "tofmosaic import: %s: fitting the camera model: %s\n", files[0],
					strerror(-r));
				goto done;
			}
		}
		imp_record_free(&rec);
	}

	w = scan_writer_create(out, &intr, nfiles, true, err, sizeof(err));
	if (!w) {
		fprintf(stderr, "tofmosaic import: %s\n", err);
		goto done;
	}
	printf("import: %d %s file%s into %s\n", nfiles, imp_format_name(fmt), nfiles == 1 ? "" : "s",
	       scan_writer_dir(w));
	printf("camera fitted to %s: fx %.3f fy %.3f cx %.3f cy %.3f k1 %.4f k2 %.4f p1 %.5f p2 %.5f k3 %.4f, "
	       "residual %.3f px RMS\n",
	       files[0], intr.fx, intr.fy, intr.cx, intr.cy, intr.dist[0], intr.dist[1], intr.dist[2],
	       intr.dist[3], intr.dist[4], rms);

	/* pass 2: write */
	for (int i = 0; i < nfiles; i++) {
		if (imp_read_file(fmt, files[i], &rec, err, sizeof(err)) < 0) {
			fprintf(stderr, "tofmosaic import: %s (the scan in %s stays incomplete)\n", err, out);
			goto done;
		}
		struct tm_frame f;
		memset(&f, 0, sizeof(f));
		f.index = (uint32_t)i;
		f.utime = all_timed ? llround(rec.time_ms * 1000.0) : (int64_t)i * 1000000;
		f.width = rec.width;
		f.height = rec.height;
		f.depth = rec.depth;
		f.amplitude = rec.amplitude;
		f.confidence = rec.confidence;
		if (scan_writer_add_frame(w, &f, err, sizeof(err)) < 0) {
			fprintf(stderr, "tofmosaic import: %s\n", err);
			goto done;
		}
		printf("frame %4d  %s  utime %lld  valid depth %5.1f %%  saturated %d\n", i, files[i],
		       (long long)f.utime, 100.0 * (IMP_PIXELS - rec.invalid) / IMP_PIXELS, rec.saturated);
		imp_record_free(&rec);
	}
	if (scan_writer_finish(w, true, err, sizeof(err)) < 0) {
		fprintf(stderr, "tofmosaic import: %s\n", err);
		goto done;
	}
	printf("scan directory: %s\n", scan_writer_dir(w));
	ret = 0;
	goto done;
usage:
	import_usage(stderr);
	ret = 2;
done:
	imp_record_free(&rec);
	scan_writer_free(w);
	free(files);
	return ret;
}

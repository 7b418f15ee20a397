/* calibrate.c - tofmosaic calibrate SCAN_DIR [--out FILE] [--in-scan]:
 * the turntable's axis, lever arm and angle scale from a processed scan.
 *
 * Reads SCAN_DIR/poses.txt (TUM: the pose of frame i in frame 0, written by
 * `tofmosaic process`) and the commanded angle of each frame from
 * scan.json, matching the two by time stamp (a TUM line's timestamp is its
 * frame's utime in seconds); frames without an angle are left out. Writes
 * the calibration to SCAN_DIR/turntable.json (or FILE), and with --in-scan
 * also as scan.json's "turntable" object. */
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "cli/commands.h"
#include "tofmosaic/store/calib.h"
#include "tofmosaic/store/store.h"
#include "tofmosaic/vision/vision.h"

/* TUM timestamps are printed to the microsecond: allow for the rounding */
#define MATCH_TOLERANCE_US 2

static void calibrate_usage(FILE *out)
{
	fprintf(out, "usage: tofmosaic calibrate SCAN_DIR [--out FILE] [--in-scan]\n"
		     "  Fits the turntable axis, lever arm and angle scale to SCAN_DIR/poses.txt and the\n"
		     "  frames' commanded angles; writes SCAN_DIR/turntable.json (or FILE), and with\n"
		     "  --in-scan also the \"turntable\" object of SCAN_DIR/scan.json.\n");
}

int cmd_calibrate(int argc, char **argv)
{
	const char *dir = NULL, *out = NULL;
	bool in_scan = false;
	for (int i = 1; i < argc; i++) {
		const char *a = argv[i];
		if (strcmp(a, "--out") == 0) {
			if (i + 1 >= argc) {
				fprintf(stderr, "tofmosaic calibrate: --out needs a value\n");
				calibrate_usage(stderr);
				return 2;
			}
			out = argv[++i];
		} else if (strncmp(a, "--out=", 6) == 0) {
			out = a + 6;
		} else if (strcmp(a, "--in-scan") == 0) {
			in_scan = true;
		} else if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
			calibrate_usage(stdout);
			return 0;
		} else if (a[0] == '-' && a[1]) {
			fprintf(stderr, "tofmosaic calibrate: unknown option '%s'\n", a);
			calibrate_usage(stderr);
			return 2;
		} else if (!dir) {
			dir = a;
		} else {
			fprintf(stderr, "tofmosaic calibrate: one SCAN_DIR only ('%s')\n", a);
			calibrate_usage(stderr);
			return 2;
		}
	}
	if (!dir || !*dir || (out && !*out)) {
		calibrate_usage(stderr);
		return 2;
	}
	/* "a/b/" and "a/b" are one scan; keep messages free of "//" */
	char dirbuf[1024];
	if (strlen(dir) >= sizeof(dirbuf)) {
		fprintf(stderr, "tofmosaic calibrate: %.64s...: scan directory name too long\n", dir);
		return 1;
	}
	snprintf(dirbuf, sizeof(dirbuf), "%s", dir);
	for (size_t l = strlen(dirbuf); l > 1 && dirbuf[l - 1] == '/'; l--)
		dirbuf[l - 1] = '\0';
	dir = dirbuf;

	int ret = 1;
	char err[1024], path[1100], outpath[1100];
	struct tum_entry *te = NULL;
	struct tm_pose *poses = NULL;
	double *angles = NULL;
	int *frame_of = NULL;
	int n = 0;
	struct scan *s = scan_open(dir, err, sizeof(err));
	if (!s) {
		fprintf(stderr, "tofmosaic calibrate: %s\n", err);
		return 1;
	}
	snprintf(path, sizeof(path), "%s/" SCAN_POSES, s->dir);
	if (tum_read(path, &te, &n, err, sizeof(err)) < 0) {
		fprintf(stderr, "tofmosaic calibrate: %s\n", err);
		goto done;
	}
	poses = calloc((size_t)(n ? n : 1), sizeof(*poses));
	angles = calloc((size_t)(n ? n : 1), sizeof(*angles));
	frame_of = calloc((size_t)(n ? n : 1), sizeof(*frame_of));
	if (!poses || !angles || !frame_of) {
		fprintf(stderr, "tofmosaic calibrate: out of memory\n");
		goto done;
	}
	int used = 0, no_angle = 0;
	double lo = INFINITY, hi = -INFINITY;
	for (int i = 0; i < n; i++) {
		long long us = llround(te[i].timestamp * 1e6);
		int f = -1;
		for (int k = 0; k < s->nframes; k++) {
			if (llabs(s->frames[k].utime - us) <= MATCH_TOLERANCE_US) {
				f = k;
				break;
			}
		}
		if (f < 0) {
			fprintf(stderr, "tofmosaic calibrate: %s: pose %d (timestamp %.6f): no frame of %s/" SCAN_JSON " "
					"has that time\n",
				path, i + 1, te[i].timestamp, s->dir);
			goto done;
		}
		frame_of[i] = f;
		for (int j = 0; j < i; j++) {
			if (frame_of[j] == f) {
				fprintf(stderr, "tofmosaic calibrate: %s: poses %d and %d are both frame %d\n", path,
					j + 1, i + 1, s->frames[f].index);
				goto done;
			}
		}
		if (!s->frames[f].has_angle) {
			no_angle++;
			continue;
		}
		poses[used] = te[i].pose;
		angles[used] = s->frames[f].angle_deg;
		lo = fmin(lo, angles[used]);
		hi = fmax(hi, angles[used]);
		used++;
	}
	struct vis_turntable tt;
	int r = vis_fit_turntable(poses, angles, used, &tt);
	if (r < 0) {
		if (r == -EINVAL)
			fprintf(stderr,
				"tofmosaic calibrate: %s: %d poses with a turntable angle%s do not determine the "
				"turntable (needed: 3 or more over 20 degrees or more, turning with the angle)\n",
				s->dir, used, used ? "" : " (imported scans have none)");
		else
			fprintf(stderr, "tofmosaic calibrate: %s: the fit failed: %s\n", s->dir, strerror(-r));
		goto done;
	}
	printf("calibrate: %d poses of %s at commanded angles %.2f..%.2f deg", used, path, lo, hi);
	if (no_angle)
		printf(" (%d without an angle left out)", no_angle);
	printf("\n");
	printf("axis (%.6f, %.6f, %.6f): tilt %.3f deg from the camera's y axis\n", tt.axis[0], tt.axis[1],
	       tt.axis[2], calib_tilt_deg(&tt));
	printf("lever arm %.2f mm (the axis passes (%.4f, %.4f, %.4f) m)\n", calib_lever_m(&tt) * 1e3, tt.point[0],
	       tt.point[1], tt.point[2]);
	printf("angle scale %.6f\n", tt.angle_scale);
	printf("residuals %.3f deg, %.2f mm RMS over %d poses\n", tt.rms_deg, tt.rms_m * 1e3, tt.poses);
	printf("known to: axis %.3f deg, point %.2f mm; a stop's angle %.3f deg, its wobble %.3f deg / %.2f mm\n",
	       tt.sd_axis_deg, tt.sd_point_m * 1e3, tt.sd_angle_deg, tt.sd_wobble_deg, tt.sd_wobble_m * 1e3);

	if (out) {
		snprintf(outpath, sizeof(outpath), "%s", out);
		if (calib_save(outpath, &tt, true, err, sizeof(err)) < 0) {
			fprintf(stderr, "tofmosaic calibrate: %s\n", err);
			goto done;
		}
		printf("calibration: %s\n", outpath);
	}
	if (!out || in_scan) {
		/* into the scan: held while written (a daemon starting on this
		 * store leaves the temporaries alone), and through the directory
		 * held, not its name, so a symlink swapped in redirects nothing */
		int hold = store_scan_hold(s->dir);
		if (hold < 0) {
			fprintf(stderr, "tofmosaic calibrate: %s: cannot lock: %s\n", s->dir, strerror(-hold));
			goto done;
		}
		char at[PATH_MAX] = "";
		int dfd = store_dir_open(s->dir, at, sizeof(at));
		int wr = dfd;
		if (dfd < 0) {
			snprintf(err, sizeof(err), "%.900s: %s", s->dir, strerror(-dfd));
		} else {
			wr = 0;
			snprintf(outpath, sizeof(outpath), "%s/turntable.json", at);
			if (!out)
				wr = calib_save(outpath, &tt, true, err, sizeof(err));
			if (wr == 0 && in_scan)
				wr = calib_save_scan(at, &tt, true, err, sizeof(err));
			store_path_humanize(err, sizeof(err), at, s->dir);
			close(dfd);
		}
		store_scan_release(hold);
		if (wr < 0) {
			fprintf(stderr, "tofmosaic calibrate: %s\n", err);
			goto done;
		}
		if (!out)
			printf("calibration: %s/turntable.json\n", s->dir);
		if (in_scan)
			printf("calibration: %s/" SCAN_JSON " (\"turntable\")\n", s->dir);
	}
	ret = 0;
done:
	free(te);
	free(poses);
	free(angles);
	free(frame_of);
	scan_close(s);
	return ret;
}

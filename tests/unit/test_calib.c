/* test_calib.c - the turntable calibration on disk (src/store/calib.c) and
 * `tofmosaic calibrate` (src/cli/calibrate.c, included to run in-process)
 * on a synthetic scan whose poses.txt comes from a known turntable. The
 * same command on a simulated scan is tests/system/calibrate_sim.sh. */
#include <errno.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmocka.h>

#include "helpers/tmpdir.h"

#include "tm_test.h"

#include "cli/calibrate.c"

#include "tofmosaic/calib.h"
#include "tofmosaic/frame.h"
#include "tofmosaic/geom.h"
#include "tofmosaic/store.h"
#include "tofmosaic/vision.h"

/* --- fixtures and helpers ------------------------------------------------------ */


static void write_text(const char *path, const char *text)
{
	FILE *f = fopen(path, "wb");
	assert_non_null(f);
	fputs(text, f);
	assert_int_equal(fclose(f), 0);
}

/* A rig: the axis 2 degrees from camera y, 4 cm from the camera centre. */
static struct vis_turntable rig(void)
{
	struct vis_turntable t;
	memset(&t, 0, sizeof(t));
	double tilt = TM_DEG2RAD(2.0), az = TM_DEG2RAD(-60.0);
	t.axis[0] = sin(tilt) * sin(az);
	t.axis[1] = cos(tilt);
	t.axis[2] = sin(tilt) * cos(az);
	double v[3] = { 1.0, 0.0, 0.5 }, d = 0, n = 0;
	for (int k = 0; k < 3; k++)
		d += v[k] * t.axis[k];
	for (int k = 0; k < 3; k++) {
		t.point[k] = v[k] - d * t.axis[k];
		n += t.point[k] * t.point[k];
	}
	for (int k = 0; k < 3; k++)
		t.point[k] *= 0.04 / sqrt(n);
	t.angle_scale = 1.002;
	t.rms_deg = 0.01;
	t.rms_m = 0.0005;
	t.poses = 12;
	t.valid = true;
	return t;
}

static void assert_same_calib(const struct vis_turntable *a, const struct vis_turntable *b, double tol)
{
	assert_true(a->valid && b->valid);
	for (int k = 0; k < 3; k++) {
		assert_near(a->axis[k], b->axis[k], tol);
		assert_near(a->point[k], b->point[k], tol);
	}
	assert_near(a->angle_scale, b->angle_scale, tol);
}

/* A refusal whose message starts with prefix and contains what. */
static void assert_load_refused(const char *path, const char *what)
{
	struct vis_turntable t;
	char err[512] = "";
	int r = calib_load(path, &t, err, sizeof(err));
	if (r >= 0)
		fail_msg("%s: accepted", path);
	assert_false(t.valid);
	if (strncmp(err, path, strlen(path)) != 0 || !strstr(err, what))
		fail_msg("message \"%s\": expected \"%s: ...%s...\"", err, path, what);
}

/* --- the file ------------------------------------------------------------------ */

static void test_file_round_trip(void **state)
{
	const char *dir = *state;
	struct vis_turntable t = rig(), back;
	const char *path = tmpdir_pathf("%s/turntable.json", dir);
	char err[512];
	assert_int_equal(calib_save(path, &t, false, err, sizeof(err)), 0);
	assert_int_equal(calib_load(path, &back, err, sizeof(err)), 0);
	/* the shortest digits that read back the same: exact */
	assert_memory_equal(back.axis, t.axis, sizeof(t.axis));
	assert_memory_equal(back.point, t.point, sizeof(t.point));
	assert_true(back.angle_scale == t.angle_scale && back.rms_deg == t.rms_deg && back.rms_m == t.rms_m);
	assert_int_equal(back.poses, 12);
	assert_near(calib_tilt_deg(&back), 2.0, 1e-12);
	assert_near(calib_lever_m(&back), 0.04, 1e-15);
	/* the derived figures are in the file, for people */
	char *text = NULL;
	size_t len = 0;
	assert_int_equal(store_read_file(path, 1 << 20, &text, &len), 0);
	assert_non_null(strstr(text, "\"format\": \"tofmosaic-turntable\""));
	assert_non_null(strstr(text, "\"tilt_deg\": 2"));
	assert_non_null(strstr(text, "\"lever_m\": 0.04"));
	free(text);
	/* an invalid calibration is not written */
	t.valid = false;
	assert_int_equal(calib_save(tmpdir_pathf("%s/no.json", dir), &t, false, err, sizeof(err)), -EINVAL);
	assert_int_equal(access(tmpdir_pathf("%s/no.json", dir), F_OK), -1);

	/* only the geometry is required; the axis is renormalised, the point
	 * moved along the axis to the one nearest the camera centre */
	write_text(path, "{\"format\": \"tofmosaic-turntable\", \"version\": 1, \"axis\": [0, 1.0005, 0],"
			 " \"point\": [0.05, 0.3, 0], \"angle_scale\": 1}");
	assert_int_equal(calib_load(path, &back, err, sizeof(err)), 0);
	assert_near(back.axis[1], 1.0, 1e-15);
	assert_near(back.point[0], 0.05, 1e-15);
	assert_near(back.point[1], 0.0, 1e-15);
	assert_int_equal(back.poses, 0);
}

static void test_file_refusals(void **state)
{
	const char *dir = *state;
	char p[1024];
	snprintf(p, sizeof(p), "%s/c.json", dir);
	const char *head = "{\"format\": \"tofmosaic-turntable\", \"version\": 1, ";
	char text[1024];
	assert_load_refused(tmpdir_pathf("%s/missing.json", dir), "No such file");
	assert_load_refused(dir, "directory");
	write_text(p, "{\"axis\": [0, 1, 0");
	assert_load_refused(p, "not valid JSON: line 1");
	write_text(p, "{\"format\": \"tofmosaic-scan\", \"version\": 1}");
	assert_load_refused(p, "format: expected \"tofmosaic-turntable\"");
	write_text(p, "{\"format\": \"tofmosaic-turntable\", \"version\": 2}");
	assert_load_refused(p, "version: expected 1");
	const struct {
		const char *body, *what;
	} cases[] = {
		{ "\"point\": [0, 0, 0], \"angle_scale\": 1}", "axis: missing" },
		{ "\"axis\": [0, \"1\", 0], \"point\": [0, 0, 0], \"angle_scale\": 1}", "axis[1]: expected a finite number" },
		{ "\"axis\": [0, 1], \"point\": [0, 0, 0], \"angle_scale\": 1}", "axis: expected an array of 3 numbers" },
		{ "\"axis\": [0, 0.5, 0], \"point\": [0, 0, 0], \"angle_scale\": 1}", "axis: length 0.5" },
		{ "\"axis\": [0, 1, 0], \"angle_scale\": 1}", "point: missing" },
		{ "\"axis\": [0, 1, 0], \"point\": [20, 0, 0], \"angle_scale\": 1}", "point: 20 m" },
		{ "\"axis\": [0, 1, 0], \"point\": [0, 0, 0]}", "angle_scale: missing" },
		{ "\"axis\": [0, 1, 0], \"point\": [0, 0, 0], \"angle_scale\": 3}", "angle_scale: 3 out of range" },
		{ "\"axis\": [0, 1, 0], \"point\": [0, 0, 0], \"angle_scale\": 1, \"rms_deg\": -1}", "rms_deg: -1 out of range" },
		{ "\"axis\": [0, 1, 0], \"point\": [0, 0, 0], \"angle_scale\": 1, \"poses\": 2.5}", "poses: expected an integer" },
		{ "\"axis\": [0, 1, 0], \"axis\": [0, 1, 0], \"point\": [0, 0, 0], \"angle_scale\": 1}", "duplicate" },
	};
	for (size_t i = 0; i < sizeof(cases) / sizeof(cases[0]); i++) {
		snprintf(text, sizeof(text), "%s%s", head, cases[i].body);
		write_text(p, text);
		assert_load_refused(p, cases[i].what);
	}
}

/* --- inside scan.json ------------------------------------------------------------ */

/* A finished scan of n zero frames at angles 0, step, ...; the frame at
 * index no_angle (if >= 0) has no angle. */
static void make_scan(const char *dir, int n, double step, int no_angle)
{
	struct tm_intrinsics in;
	tm_intrinsics_sr4000(&in);
	char err[512];
	struct scan_writer *w = scan_writer_create(dir, &in, n, false, err, sizeof(err));
	if (!w)
		fail_msg("%s", err);
	struct tm_frame *f = tm_frame_new(in.width, in.height, false);
	assert_non_null(f);
	for (int i = 0; i < n; i++) {
		f->index = (uint32_t)i;
		f->utime = 1700000000000000 + 250123 * (int64_t)i;
		f->has_angle = i != no_angle;
		f->angle_deg = step * i;
		if (scan_writer_add_frame(w, f, err, sizeof(err)) < 0)
			fail_msg("%s", err);
	}
	assert_int_equal(scan_writer_finish(w, true, err, sizeof(err)), 0);
	scan_writer_free(w);
	tm_frame_free(f);
}

static void test_in_scan_json(void **state)
{
	char dir[1024];
	snprintf(dir, sizeof(dir), "%s/scan", (const char *)*state);
	make_scan(dir, 3, 10, -1);
	struct vis_turntable t = rig(), back;
	char err[512];
	assert_int_equal(calib_load_scan(dir, &back, err, sizeof(err)), 1);
	assert_false(back.valid);
	assert_int_equal(calib_save_scan(dir, &t, false, err, sizeof(err)), 0);
	assert_int_equal(calib_load_scan(dir, &back, err, sizeof(err)), 0);
	assert_same_calib(&back, &t, 0);
	/* the scan is as it was */
	struct scan *s = scan_open(dir, err, sizeof(err));
	if (!s)
		fail_msg("%s", err);
	assert_int_equal(s->nframes, 3);
	assert_true(s->complete);
	assert_near(s->frames[2].angle_deg, 20, 0);
	scan_close(s);
	/* a second calibration replaces the first */
	t.angle_scale = 0.999;
	assert_int_equal(calib_save_scan(dir, &t, false, err, sizeof(err)), 0);
	assert_int_equal(calib_load_scan(dir, &back, err, sizeof(err)), 0);
	assert_near(back.angle_scale, 0.999, 0);
	char *text = NULL;
	size_t len = 0;
	assert_int_equal(store_read_file(tmpdir_pathf("%s/scan.json", dir), 1 << 20, &text, &len), 0);
	char *first = strstr(text, "\"turntable\"");
	assert_non_null(first);
	assert_null(strstr(first + 1, "\"turntable\""));
	free(text);

	/* a damaged object is named in full */
	char bad[1024];
	snprintf(bad, sizeof(bad), "%s/bad", (const char *)*state);
	assert_int_equal(mkdir(bad, 0755), 0);
	write_text(tmpdir_pathf("%s/scan.json", bad), "{\"turntable\": {\"point\": [0, 0, 0], \"angle_scale\": 1}}");
	assert_true(calib_load_scan(bad, &back, err, sizeof(err)) < 0);
	assert_string_equal(err, tmpdir_pathf("%s/scan.json: turntable.axis: missing", bad));
	/* nothing is written into a file that is not a scan */
	assert_true(calib_save_scan(bad, &t, false, err, sizeof(err)) < 0);
	assert_true(strncmp(err, tmpdir_pathf("%s/scan.json: ", bad), strlen(bad) + 12) == 0);
	assert_true(calib_save_scan(tmpdir_pathf("%s/none", (const char *)*state), &t, false, err, sizeof(err)) < 0);
	assert_non_null(strstr(err, "No such file"));
}

/* --- tofmosaic calibrate ------------------------------------------------------------ */

static int run_calibrate(const char *first, ...)
{
	char *argv[16];
	int argc = 0;
	argv[argc++] = (char *)"calibrate";
	va_list ap;
	va_start(ap, first);
	for (const char *a = first; a && argc < 15; a = va_arg(ap, const char *))
		argv[argc++] = (char *)a;
	va_end(ap);
	argv[argc] = NULL;
	fflush(stdout);
	int r = cmd_calibrate(argc, argv);
	fflush(stdout);
	return r;
}

/* poses.txt of the scan in dir from the rig t (frame 0 the reference) */
static void write_poses(const char *dir, const struct vis_turntable *t, int n, double step, int skip)
{
	struct tum_entry e[64];
	int k = 0;
	for (int i = 0; i < n; i++) {
		if (i == skip)
			continue;
		e[k].timestamp = (1700000000000000 + 250123 * (int64_t)i) / 1e6;
		struct vis_turntable exact = *t;
		vis_turntable_prior(&exact, 0.0, step * i, &e[k].pose);
		k++;
	}
	assert_int_equal(tum_write(tmpdir_pathf("%s/poses.txt", dir), e, k, false), 0);
}

static void test_cli_calibrate(void **state)
{
	char dir[1024];
	snprintf(dir, sizeof(dir), "%s/scan", (const char *)*state);
	/* 12 stops of 30 degrees and a 13th frame without an angle */
	make_scan(dir, 13, 30, 12);
	struct vis_turntable t = rig(), back;
	write_poses(dir, &t, 13, 30, -1);
	assert_int_equal(run_calibrate(dir, NULL), 0);
	char err[512];
	if (calib_load(tmpdir_pathf("%s/turntable.json", dir), &back, err, sizeof(err)) < 0)
		fail_msg("%s", err);
	/* poses.txt has 9 decimals: the fit is as exact as that */
	assert_same_calib(&back, &t, 1e-6);
	assert_int_equal(back.poses, 12);
	assert_true(back.rms_deg < 1e-5 && back.rms_m < 1e-7);
	assert_int_equal(calib_load_scan(dir, &back, err, sizeof(err)), 1);

	/* elsewhere, and into scan.json */
	char out[1024];
	snprintf(out, sizeof(out), "%s/elsewhere.json", (const char *)*state);
	assert_int_equal(run_calibrate("--out", out, tmpdir_pathf("%s/", dir), "--in-scan", NULL), 0);
	assert_int_equal(calib_load(out, &back, err, sizeof(err)), 0);
	assert_same_calib(&back, &t, 1e-6);
	assert_int_equal(calib_load_scan(dir, &back, err, sizeof(err)), 0);
	assert_same_calib(&back, &t, 1e-6);

	/* a pose of no frame */
	write_poses(dir, &t, 13, 30, -1);
	char *text = NULL;
	size_t len = 0;
	assert_int_equal(store_read_file(tmpdir_pathf("%s/poses.txt", dir), 1 << 20, &text, &len), 0);
	char *line = strstr(text, "\n1700000000.250123");
	assert_non_null(line);
	memcpy(line + 1, "1600000000", 10);
	write_text(tmpdir_pathf("%s/poses.txt", dir), text);
	free(text);
	assert_int_equal(run_calibrate(dir, NULL), 1);
	/* too few poses with an angle (an imported scan has none) */
	write_poses(dir, &t, 2, 30, -1);
	assert_int_equal(run_calibrate(dir, NULL), 1);
	/* poses.txt missing, scan missing */
	assert_int_equal(unlink(tmpdir_pathf("%s/poses.txt", dir)), 0);
	assert_int_equal(run_calibrate(dir, NULL), 1);
	assert_int_equal(run_calibrate(tmpdir_pathf("%s/none", (const char *)*state), NULL), 1);
	/* usage */
	assert_int_equal(run_calibrate(NULL), 2);
	assert_int_equal(run_calibrate(dir, dir, NULL), 2);
	assert_int_equal(run_calibrate(dir, "--out", NULL), 2);
	assert_int_equal(run_calibrate(dir, "--bogus", NULL), 2);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test_setup_teardown(test_file_round_trip, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_file_refusals, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_in_scan_json, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_cli_calibrate, tmpdir_setup, tmpdir_teardown),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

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

#include "tofmosaic/store/calib.h"
#include "tofmosaic/common/frame.h"
#include "tofmosaic/common/geom.h"
#include "tofmosaic/store/rig_state.h"
#include "tofmosaic/store/store.h"
#include "tofmosaic/vision/vision.h"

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

/* --- the box's own calibration --------------------------------------------- */

/* t with its axis tilted further by deg about the camera's x axis */
static struct vis_turntable tilted(struct vis_turntable t, double deg)
{
	double c = cos(TM_DEG2RAD(deg)), sn = sin(TM_DEG2RAD(deg)), y = t.axis[1], z = t.axis[2];
	t.axis[1] = c * y - sn * z;
	t.axis[2] = sn * y + c * z;
	double d = 0;
	for (int k = 0; k < 3; k++)
		d += t.point[k] * t.axis[k];
	for (int k = 0; k < 3; k++)
		t.point[k] -= d * t.axis[k];
	return t;
}

static double axis_angle_deg(const struct vis_turntable *a, const struct vis_turntable *b)
{
	double d = 0;
	for (int k = 0; k < 3; k++)
		d += a->axis[k] * b->axis[k];
	return TM_RAD2DEG(acos(fmin(1.0, d)));
}

/* Scans that agree refine the kept calibration, whose uncertainty falls as
 * they add up; a scan 3 degrees off (the camera remounted) is another rig:
 * flagged as changed, and the new estimate is that scan's, not a blend. */
static void test_rig_merge_and_change(void **state)
{
	(void)state;
	struct vis_turntable a = rig(), fit = a, kept;
	fit.sd_axis_deg = 0.05; /* what one scan says of itself: floored at VIS_CALIB_SD_AXIS_DEG */
	fit.sd_point_m = 0.001;
	fit.scans = 1;
	double sig = -1;
	assert_int_equal(vis_rig_merge(NULL, &fit, &kept, &sig), VIS_RIG_STARTED);
	assert_near(kept.sd_axis_deg, hypot(0.05, VIS_CALIB_SD_AXIS_DEG), 1e-12);
	assert_int_equal(kept.scans, 1);
	double sd1 = kept.sd_axis_deg;
	for (int i = 0; i < 3; i++) {
		struct vis_turntable f = tilted(fit, i % 2 ? 0.1 : -0.1), next;
		assert_int_equal(vis_rig_merge(&kept, &f, &next, &sig), VIS_RIG_REFINED);
		assert_true(sig < 1.0);
		kept = next;
	}
	assert_int_equal(kept.scans, 4);
	assert_near(kept.sd_axis_deg, sd1 / 2, 1e-9); /* four scans of the same worth */
	assert_true(axis_angle_deg(&kept, &a) < 0.05);
	struct vis_turntable moved = tilted(fit, 3.0), next;
	assert_int_equal(vis_rig_merge(&kept, &moved, &next, &sig), VIS_RIG_CHANGED);
	assert_true(sig > VIS_RIG_CHANGED_SIGMAS);
	assert_true(axis_angle_deg(&next, &moved) < 1e-9);
	assert_int_equal(next.scans, 1);
}

/* A result as scanreg_finish leaves it for a scan of n frames over span. */
struct fake_res {
	struct scanreg_result res;
	struct vis_rig_frame frames[32];
	struct scanreg_pose_q pq[32];
};

static void fake_scan(struct fake_res *f, int n, double span, const struct vis_turntable *fit)
{
	memset(f, 0, sizeof(*f));
	f->res.nposes = n;
	f->res.rig_adjusted = true;
	f->res.rig.rig = *fit;
	f->res.frames = f->frames;
	f->res.pose_q = f->pq;
	for (int i = 0; i < n; i++)
		f->frames[i].angle_deg = span * i / (n - 1);
}

/* The record: learnt, saved, read back whole; a bad scan is skipped with
 * its reason; a changed rig is in the history and in the description. */
static void test_rig_state_learns(void **state)
{
	const char *dir = *state;
	struct rig_state s;
	memset(&s, 0, sizeof(s));
	char note[300], err[512], text[256];
	rig_state_describe(&s, 0, text, sizeof(text));
	assert_non_null(strstr(text, "none yet"));
	struct vis_turntable fit = rig();
	fit.sd_axis_deg = 0.05;
	fit.sd_point_m = 0.001;
	fit.sd_angle_deg = 0.1;
	fit.scans = 1;
	static struct fake_res f;
	fake_scan(&f, 8, 70, &fit);
	assert_int_equal(rig_state_learn(&s, &f.res, "scan-1", 1000000, note, sizeof(note)), VIS_RIG_STARTED);
	fake_scan(&f, 24, 345, &fit);
	assert_int_equal(rig_state_learn(&s, &f.res, "scan-2", 2000000, note, sizeof(note)), VIS_RIG_REFINED);
	assert_non_null(strstr(note, "refined"));
	/* too short a span: not a lesson */
	fake_scan(&f, 8, 35, &fit);
	assert_int_equal(rig_state_learn(&s, &f.res, "scan-3", 3000000, note, sizeof(note)), -1);
	assert_non_null(strstr(note, "span"));
	/* half the poses flagged: neither */
	fake_scan(&f, 8, 70, &fit);
	for (int i = 0; i < 4; i++)
		f.pq[i].flagged = true;
	f.res.flagged_poses = 4;
	assert_int_equal(rig_state_learn(&s, &f.res, "scan-4", 4000000, note, sizeof(note)), -1);
	assert_int_equal(s.calib.scans, 2);
	assert_int_equal(s.nhistory, 4);

	const char *path = tmpdir_pathf("%s/%s", dir, RIG_STATE_FILE);
	struct rig_state back;
	assert_int_equal(rig_state_load(path, &back, err, sizeof(err)), 1); /* none yet */
	assert_int_equal(rig_state_save(path, &s, false, err, sizeof(err)), 0);
	assert_int_equal(rig_state_load(path, &back, err, sizeof(err)), 0);
	assert_same_calib(&back.calib, &s.calib, 0);
	assert_true(back.calib.sd_axis_deg == s.calib.sd_axis_deg && back.calib.scans == 2);
	assert_int_equal(back.nhistory, 4);
	assert_string_equal(back.history[1].verdict, "refined");
	assert_string_equal(back.history[3].verdict, "skipped");
	assert_string_equal(back.history[2].scan, "scan-3");
	assert_true(back.updated_utime == 2000000 && back.since_utime == 1000000);

	/* the camera remounted 3 degrees off */
	struct vis_turntable moved = tilted(fit, 3.0);
	fake_scan(&f, 24, 345, &moved);
	assert_int_equal(rig_state_learn(&back, &f.res, "scan-5", 5000000, note, sizeof(note)), VIS_RIG_CHANGED);
	assert_non_null(strstr(note, "rig changed"));
	assert_int_equal(back.calib.scans, 1);
	assert_true(back.since_utime == 5000000);
	rig_state_describe(&back, 5000000 + 3600000000LL, text, sizeof(text));
	assert_non_null(strstr(text, "rig changed"));
	assert_non_null(strstr(text, "1.0 h ago"));

	/* a damaged file names its key */
	write_text(path, "{\"format\": \"tofmosaic-rig-state\", \"version\": 1, \"history\": [{\"utime\": \"x\"}]}");
	assert_true(rig_state_load(path, &back, err, sizeof(err)) < 0);
	assert_non_null(strstr(err, "history[0].utime"));
	assert_false(back.calib.valid);
	/* the history keeps the newest RIG_HISTORY_MAX */
	for (int i = 0; i < RIG_HISTORY_MAX + 5; i++) {
		fake_scan(&f, 24, 345, &moved);
		(void)rig_state_learn(&s, &f.res, "again", 6000000 + i, note, sizeof(note));
	}
	assert_int_equal(s.nhistory, RIG_HISTORY_MAX);
	assert_true(s.history[RIG_HISTORY_MAX - 1].utime == 6000000 + RIG_HISTORY_MAX + 4);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test_setup_teardown(test_file_round_trip, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_file_refusals, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_in_scan_json, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_cli_calibrate, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test(test_rig_merge_and_change),
		cmocka_unit_test_setup_teardown(test_rig_state_learns, tmpdir_setup, tmpdir_teardown),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

/* test_scan.c - the scan state machine and its pipeline, in a real sd-event
 * loop with the simulated camera and turntable and the registration worker
 * (the module's .c is included to read its counters):
 *
 *  - a start while a scan is under way is refused with a reason;
 *  - an abort in each state (homing, moving, settling, capturing,
 *    finishing) stops the table, closes the scan incomplete and leaves the
 *    controller idle, and nothing of the aborted scan comes back later;
 *  - with a slow worker (TOFMOSAIC_TEST_WORKER_DELAY_MS) every slot fills,
 *    the scan waits at its stops instead of dropping a frame, and its
 *    frames, poses and mosaic equal those of the same scan at full speed. */
/* before cmocka.h, whose fail() macro would rename scan.c's fail() */
#include "daemon/scan.c"

#include <dirent.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <cmocka.h>

#include "tm_test.h"

#include "helpers/scan_rig.h"
#include "helpers/tmpdir.h"
#include "tofmosaic/common/sim_rig.h"
#include "turntable/turntable_private.h"

static struct scan_rig *rig_new(const char *root, int stops)
{
	struct scan_rig *r = calloc(1, sizeof(*r));
	assert_non_null(r);
	scan_rig_init(r, root);
	r->cfg.scan.stops = stops;
	r->cfg.scan.settle_ms = 30;
	r->cfg.scan.frames_per_stop = 2;   /* capturing lasts two ticks */
	r->cfg.sim_turntable.time_scale = 20;
	scan_rig_up(r, true, NULL);
	return r;
}

static void rig_free(struct scan_rig *r)
{
	scan_rig_down(r);
	free(r);
}

/* Runs the loop until cond or 120 s. */
static void run_until(struct scan_rig *r, bool (*cond)(struct scan_rig *, int), int arg)
{
	scan_rig_run_until(r, cond, arg, 120 * 1000);
}

/* In the state asked for; past the first frame (with frames in the worker)
 * for the states that come back at every stop. */
static bool in_state(struct scan_rig *r, int s)
{
	return (int)r->scan->state == s && (s == SCAN_HOMING || r->scan->next >= 1);
}

static bool scan_done(struct scan_rig *r, int n)
{
	return r->done >= n;
}

static int failing_home(struct tt *t)
{
	(void)t;
	return -EIO;
}

/* A drive whose move command is not answered: the command fails, and the
 * table is faulted from then on, as the Modbus backend's is. */
static bool move_broke;
static int (*real_poll)(struct tt *t, struct tt_status *out);
static int failing_move(struct tt *t, double deg)
{
	(void)t;
	(void)deg;
	move_broke = true;
	return -EIO;
}

static int poll_after_move(struct tt *t, struct tt_status *out)
{
	int rc = real_poll(t, out);
	if (rc == 0 && move_broke) {
		out->state = TT_FAULT;
		snprintf(out->fault, sizeof(out->fault), "write 0x0058: no answer");
	}
	return rc;
}

/* A drive whose target register reaches ±100°. */
static int reaches_100(struct tt *t, double from, double to, char *why, size_t n)
{
	(void)t;
	if (fabs(from) <= 100 && fabs(to) <= 100)
		return 0;
	snprintf(why, n, "turntable test: beyond ±100°");
	return -ERANGE;
}

/* directories right under dir, hidden ones aside */
static int count_dirs(const char *dir)
{
	DIR *d = opendir(dir);
	int n = 0;
	for (struct dirent *e; d && (e = readdir(d));)
		n += e->d_name[0] != '.' && e->d_type == DT_DIR;
	if (d)
		closedir(d);
	return n;
}

static void test_busy_refused(void **state)
{
	char err[512];
	struct scan_rig *r = rig_new(tmpdir_pathf("%s/scans", (const char *)*state), 3);
	assert_int_equal(scanctl_start(r->scan, NULL, err, sizeof(err)), 0);
	char id[64];
	snprintf(id, sizeof(id), "%s", r->scan->id);
	assert_int_equal(scanctl_start(r->scan, NULL, err, sizeof(err)), -EBUSY);
	assert_non_null(strstr(err, "busy: scan "));
	assert_non_null(strstr(err, id));
	assert_non_null(strstr(err, "homing"));
	/* refused later in the scan too, and the scan under way is untouched */
	run_until(r, in_state, SCAN_MOVING);
	assert_int_equal(scanctl_start(r->scan, NULL, err, sizeof(err)), -EBUSY);
	assert_non_null(strstr(err, "moving"));
	assert_string_equal(r->scan->id, id);
	run_until(r, scan_done, 1);
	assert_int_equal(r->complete, 1);

	/* no camera: the refusal and the status give the cause whole, a long
	 * library path shortened to its last part to make room (issue 13) */
	struct cam *cam = r->scan->p.cam;
	char why[300], path[200];
	snprintf(path, sizeof(path), "/opt/%0150d/mesa/lib/libmesasr.so.1.0.14", 0);
	snprintf(why, sizeof(why), "sr4k: cannot load %s: undefined symbol SR_OpenETH, "
		 "an older libmesasr than 1.0.14 (install MESA's)", path);
	scanctl_set_camera(r->scan, NULL, why);
	assert_int_equal(scanctl_start(r->scan, NULL, err, sizeof(err)), -ENODEV);
	assert_string_equal(err, tmpdir_pathf("no camera: %s", why));
	char detail[256];
	say_no_camera(r->scan, detail, sizeof(detail));
	assert_string_equal(detail, "no camera: sr4k: cannot load \u2026/libmesasr.so.1.0.14: undefined symbol "
				    "SR_OpenETH, an older libmesasr than 1.0.14 (install MESA's)");
	scanctl_set_camera(r->scan, cam, NULL);

	/* a start refused after its directory was claimed (the table cannot
	 * home) leaves no directory, and no id for status to name */
	struct tt_ops broken = *r->tt->ops;
	const struct tt_ops *ops = r->tt->ops;
	broken.home = failing_home;
	r->tt->ops = &broken;
	int before = count_dirs(tmpdir_pathf("%s/scans", (const char *)*state));
	assert_true(scanctl_start(r->scan, NULL, err, sizeof(err)) < 0);
	assert_non_null(strstr(err, "home"));
	assert_string_equal(r->scan->id, "");
	assert_string_equal(r->scan->dir, "");
	assert_int_equal(count_dirs(tmpdir_pathf("%s/scans", (const char *)*state)), before);

	/* a scan that fails on a command the drive did not answer: the status
	 * the scan ends with names the table's fault, not "ok" (issue 13) */
	broken = *ops;
	broken.move_to = failing_move;
	real_poll = ops->poll;
	broken.poll = poll_after_move;
	move_broke = false;
	int done = r->done;
	assert_int_equal(scanctl_start(r->scan, NULL, err, sizeof(err)), 0);
	run_until(r, scan_done, done + 1);
	assert_non_null(strstr(r->scan->last_error, "move to"));
	assert_string_equal(r->scan->tt_fault, "write 0x0058: no answer");

	/* a commanded scan the drive cannot go all the way through is refused
	 * before anything moves or a directory is made */
	broken = *ops;
	broken.reaches = reaches_100;
	before = count_dirs(tmpdir_pathf("%s/scans", (const char *)*state));
	struct scan_request far = { .stops = 12, .step_deg = 10 };
	assert_int_equal(scanctl_start(r->scan, &far, err, sizeof(err)), -ERANGE);
	assert_string_equal(err, "12 stops of 10° from 0° end at 110.00°: turntable test: beyond ±100°");
	assert_int_equal(count_dirs(tmpdir_pathf("%s/scans", (const char *)*state)), before);
	far.stops = 11;
	done = r->done;
	assert_int_equal(scanctl_start(r->scan, &far, err, sizeof(err)), 0);
	run_until(r, scan_done, done + 1);
	r->tt->ops = ops;
	rig_free(r);
}

static bool worker_idle(struct scan_rig *r, int arg)
{
	(void)arg;
	return worker_backlog(r->scan->worker) == 0;
}

static void test_abort_each_state(void **state)
{
	static const enum scan_state states[] = { SCAN_HOMING, SCAN_MOVING, SCAN_SETTLING, SCAN_CAPTURING,
						  SCAN_FINISHING };
	char err[512];
	struct scan_rig *r = rig_new(tmpdir_pathf("%s/scans", (const char *)*state), 4);
	for (size_t i = 0; i < sizeof(states) / sizeof(states[0]); i++) {
		const char *name = scan_state_name(states[i]);
		/* the previous abort left the controller ready for the next scan */
		if (scanctl_start(r->scan, NULL, err, sizeof(err)) < 0)
			fail_msg("start after the abort before %s: %s", name, err);
		run_until(r, in_state, (int)states[i]);
		int frames = r->scan->next;
		scanctl_abort(r->scan, "test");
		assert_int_equal(r->done, (int)i + 1);
		assert_int_equal(r->complete, 0);
		assert_int_equal(scanctl_state(r->scan), SCAN_IDLE);
		assert_non_null(strstr(r->scan->last_error, "aborted: test"));
		struct tt_status st;
		assert_int_equal(tt_poll(r->tt, &st), 0);
		if (st.state == TT_MOVING || st.state == TT_HOMING)
			fail_msg("abort in %s: the table still moves", name);
		double angle = sim_rig_angle(r->sim);
		struct scan *s = scan_open(r->dir, err, sizeof(err));
		if (!s)
			fail_msg("abort in %s: %s", name, err);
		if (s->complete)
			fail_msg("abort in %s: scan.json says complete", name);
		assert_int_equal(s->nframes, frames);
		scan_close(s);
		/* nothing of the aborted scan comes back: no late result closes
		 * it again, the table stays where it stopped, the slots return */
		scan_rig_run_for(r, 300);
		/* a job the worker had begun ends in its own time (a pair can take
		 * a second under load and ASan): wait for it, then nothing of it
		 * may have come back */
		run_until(r, worker_idle, 0);
		assert_int_equal(r->done, (int)i + 1);
		assert_int_equal(scanctl_state(r->scan), SCAN_IDLE);
		assert_near(sim_rig_angle(r->sim), angle, 1e-9);
		assert_int_equal(worker_backlog(r->scan->worker), 0);
		assert_null(r->scan->slot);
		/* finishing: every frame on disk, and still incomplete (no
		 * registration, no mosaic) */
		if (states[i] == SCAN_FINISHING)
			assert_int_equal(frames, 4);
	}
	/* and a whole scan after all that */
	assert_int_equal(scanctl_start(r->scan, NULL, err, sizeof(err)), 0);
	run_until(r, scan_done, 6);
	assert_int_equal(r->complete, 1);
	rig_free(r);
}

/* --- the slow worker ------------------------------------------------------ */

static char *slurp(const char *path, size_t *len)
{
	FILE *f = fopen(path, "rb");
	if (!f)
		fail_msg("%s: %s", path, strerror(errno));
	char *buf = NULL;
	size_t cap = 0, n = 0, got;
	do {
		if (n == cap)
			assert_non_null(buf = realloc(buf, cap = cap ? 2 * cap : 65536));
		got = fread(buf + n, 1, cap - n, f);
		n += got;
	} while (got > 0);
	fclose(f);
	*len = n;
	return buf;
}

static void assert_same_file(const char *a, const char *b)
{
	size_t na, nb;
	char *da = slurp(a, &na), *db = slurp(b, &nb);
	if (na != nb || memcmp(da, db, na) != 0)
		fail_msg("%s and %s differ", a, b);
	free(da);
	free(db);
}

/* poses.txt without its timestamps (each run grabs at its own time). */
static void assert_same_poses(const char *a, const char *b, int want)
{
	FILE *fa = fopen(a, "r"), *fb = fopen(b, "r");
	assert_non_null(fa);
	assert_non_null(fb);
	char la[512], lb[512];
	int n = 0;
	while (fgets(la, sizeof(la), fa)) {
		assert_non_null(fgets(lb, sizeof(lb), fb));
		if (la[0] == '#')
			continue;
		const char *pa = strchr(la, ' '), *pb = strchr(lb, ' ');
		assert_non_null(pa);
		assert_non_null(pb);
		if (strcmp(pa, pb) != 0)
			fail_msg("pose %d: %s against %s", n, la, lb);
		n++;
	}
	assert_null(fgets(lb, sizeof(lb), fb));
	fclose(fa);
	fclose(fb);
	assert_int_equal(n, want);
}

/* One whole scan of stops in a fresh rig (the simulator's frames depend on
 * the seed and the frame's number only); its directory into dir. */
static int one_scan(const char *root, int stops, char *dir, size_t dirlen)
{
	char err[512];
	struct scan_rig *r = rig_new(root, stops);
	if (scanctl_start(r->scan, NULL, err, sizeof(err)) < 0)
		fail_msg("%s", err);
	run_until(r, scan_done, 1);
	assert_int_equal(r->complete, 1);
	assert_int_equal(r->scan->poses_done, stops);
	int waits = r->scan->fig.slot_waits;
	snprintf(dir, dirlen, "%s", r->dir);
	rig_free(r);
	return waits;
}

static void test_slow_worker(void **state)
{
	const int stops = 5;
	char fast[1100], slow[1100], err[512];
	/* a worker at its own speed: how often the scan waited for it is a
	 * timing (a loaded 2-core box makes it wait now and then), not a
	 * property; that every frame is kept is */
	double t0 = clock_mono_ms();
	int waits = one_scan(tmpdir_pathf("%s/fast", (const char *)*state), stops, fast, sizeof(fast));
	double per_stop = (clock_mono_ms() - t0) / stops;
	print_message("a worker at its own speed: the scan waited %d times for a slot, %.0f ms a stop\n", waits,
		      per_stop);
	struct scan *sf = scan_open(fast, err, sizeof(err));
	if (!sf)
		fail_msg("%s", err);
	assert_true(sf->complete);
	assert_int_equal(sf->nframes, stops);
	scan_close(sf);
	/* a worker four times slower than a whole stop took above, and at
	 * least 0.8 s a frame: the three slots are full long before the first
	 * is free again, whatever the machine's speed (an emulated arm64 grabs
	 * a simulated frame in over a second) */
	char delay[32];
	snprintf(delay, sizeof(delay), "%.0f", per_stop * 4 > 800 ? per_stop * 4 : 800);
	setenv("TOFMOSAIC_TEST_WORKER_DELAY_MS", delay, 1);
	waits = one_scan(tmpdir_pathf("%s/slow", (const char *)*state), stops, slow, sizeof(slow));
	unsetenv("TOFMOSAIC_TEST_WORKER_DELAY_MS");
	if (waits < 1)
		fail_msg("the slow worker never made the scan wait");

	struct scan *s = scan_open(slow, err, sizeof(err));
	if (!s)
		fail_msg("%s", err);
	assert_true(s->complete);
	assert_int_equal(s->nframes, stops);
	scan_close(s);
	for (int i = 0; i < stops; i++)
		for (int k = 0; k < 3; k++) {
			static const char *const what[] = { "depth", "amplitude", "confidence" };
			assert_same_file(tmpdir_pathf("%s/frames/%04d_%s.png", fast, i, what[k]),
					 tmpdir_pathf("%s/frames/%04d_%s.png", slow, i, what[k]));
		}
	assert_same_poses(tmpdir_pathf("%s/poses.txt", fast), tmpdir_pathf("%s/poses.txt", slow), stops);
	assert_same_file(tmpdir_pathf("%s/mosaic/depth.png", fast), tmpdir_pathf("%s/mosaic/depth.png", slow));
	assert_same_file(tmpdir_pathf("%s/mosaic/amplitude.png", fast),
			 tmpdir_pathf("%s/mosaic/amplitude.png", slow));
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test_setup_teardown(test_busy_refused, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_abort_each_state, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_slow_worker, tmpdir_setup, tmpdir_teardown),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

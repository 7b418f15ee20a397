/* test_cam_replay.c - the replay camera: a scan directory's frames served
 * in order, as stored, at the configured rate, looping or ending; the scan's
 * lens; and the refusals at create that name what is wrong (no directory,
 * no scan.json, a missing or wrongly sized file, a scan of another size,
 * a scan without frames). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <cmocka.h>

#include "tm_test.h"

#include "helpers/sim_scan.h"
#include "helpers/tmpdir.h"
#include "tofmosaic/camera/camera.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/store/store.h"

#define NF 3

static struct sim_scan *sim;
static struct tm_config cfg;

/* NF simulated frames written as a scan under DIR/scan. */
static void write_scan(const char *dir, int width, int height)
{
	char err[512];
	struct tm_intrinsics in = sim->intr;
	in.width = width;
	in.height = height;
	struct scan_writer *w = scan_writer_create(dir, &in, NF, false, err, sizeof(err));
	if (!w)
		fail_msg("%s", err);
	for (int k = 0; k < NF; k++) {
		struct tm_frame *f = tm_frame_new(width, height, true);
		assert_non_null(f);
		for (int v = 0; v < height; v++)
			for (int u = 0; u < width; u++) {
				size_t i = (size_t)v * (size_t)width + (size_t)u, j = (size_t)v * TM_SR4K_WIDTH + (size_t)u;
				f->depth[i] = sim->f[k]->depth[j];
				f->amplitude[i] = sim->f[k]->amplitude[j];
				f->confidence[i] = sim->f[k]->confidence[j];
			}
		f->index = (uint32_t)k;
		f->utime = 1000000 * (int64_t)(k + 1);
		f->has_angle = true;
		f->angle_deg = 10.0 * k;
		if (scan_writer_add_frame(w, f, err, sizeof(err)) < 0)
			fail_msg("%s", err);
		tm_frame_free(f);
	}
	assert_int_equal(scan_writer_finish(w, true, err, sizeof(err)), 0);
	scan_writer_free(w);
}

static int group_setup(void **state)
{
	sim = sim_scan_make("room", NF, 10.0, NULL);
	return sim ? 0 : -1;
}

static int group_teardown(void **state)
{
	sim_scan_free(sim);
	return 0;
}

static int setup(void **state)
{
	if (tmpdir_setup(state) < 0)
		return -1;
	cfg_defaults(&cfg);
	assert_int_equal(cfg_set(&cfg, "camera", "backend", "replay", NULL, 0), 0);
	snprintf(cfg.replay.scan_dir, sizeof(cfg.replay.scan_dir), "%s/scan", (char *)*state);
	cfg.replay.rate_hz = 100;
	write_scan(cfg.replay.scan_dir, TM_SR4K_WIDTH, TM_SR4K_HEIGHT);
	return 0;
}

static void assert_frame_is(const struct tm_frame *f, int k)
{
	size_t n = (size_t)TM_SR4K_WIDTH * TM_SR4K_HEIGHT;
	assert_memory_equal(f->depth, sim->f[k]->depth, n * sizeof(uint16_t));
	assert_memory_equal(f->amplitude, sim->f[k]->amplitude, n * sizeof(uint16_t));
	assert_memory_equal(f->confidence, sim->f[k]->confidence, n * sizeof(uint16_t));
}

static void test_serves_in_order_and_loops(void **state)
{
	char err[512];
	struct cam *c = cam_create(&cfg, NULL, err, sizeof(err));
	if (!c)
		fail_msg("%s", err);
	const struct cam_info *ci = cam_get_info(c);
	assert_string_equal(ci->backend, "replay");
	assert_non_null(strstr(ci->device, "/scan"));
	assert_near(ci->intr.fx, sim->intr.fx, 1e-9);
	assert_near(ci->intr.dist[0], sim->intr.dist[0], 1e-9);
	assert_near(ci->frame_period_s, 0.01, 1e-12);
	struct tm_frame *f = tm_frame_new(TM_SR4K_WIDTH, TM_SR4K_HEIGHT, true);
	int64_t t0 = clock_utime();
	for (int k = 0; k < 2 * NF; k++) {
		assert_int_equal(cam_grab(c, f), 0);
		assert_frame_is(f, k % NF);
		/* live: stamped now, and no angle of its own (the scan sets it) */
		assert_true(f->utime >= t0);
		assert_false(f->has_angle);
		assert_false(f->has_truth);
	}
	tm_frame_free(f);
	cam_destroy(c);
}

static void test_ends_without_loop(void **state)
{
	char err[512];
	cfg.replay.loop = false;
	struct cam *c = cam_create(&cfg, NULL, err, sizeof(err));
	assert_non_null(c);
	struct tm_frame *f = tm_frame_new(TM_SR4K_WIDTH, TM_SR4K_HEIGHT, true);
	for (int k = 0; k < NF; k++)
		assert_int_equal(cam_grab(c, f), 0);
	assert_int_equal(cam_grab(c, f), -ENODEV);
	tm_frame_free(f);
	cam_destroy(c);
}

static void test_rate(void **state)
{
	char err[512];
	cfg.replay.rate_hz = 20;
	struct cam *c = cam_create(&cfg, NULL, err, sizeof(err));
	assert_non_null(c);
	struct tm_frame *f = tm_frame_new(TM_SR4K_WIDTH, TM_SR4K_HEIGHT, true);
	int64_t t0 = clock_mono_us();
	for (int k = 0; k < 4; k++)
		assert_int_equal(cam_grab(c, f), 0);
	/* the first at once, then one every 50 ms: never faster */
	assert_true(clock_mono_us() - t0 >= 150000 - 1000);
	tm_frame_free(f);
	cam_destroy(c);
}

static void test_refusals(void **state)
{
	char err[512];
	const char *dir = *state;
	cfg.replay.scan_dir[0] = '\0';
	assert_null(cam_create(&cfg, NULL, err, sizeof(err)));
	assert_string_equal(err, "camera replay: [replay] scan_dir names no scan directory");

	snprintf(cfg.replay.scan_dir, sizeof(cfg.replay.scan_dir), "%s/nothing", dir);
	assert_null(cam_create(&cfg, NULL, err, sizeof(err)));
	assert_non_null(strstr(err, "nothing/scan.json"));

	/* a frame file gone */
	snprintf(cfg.replay.scan_dir, sizeof(cfg.replay.scan_dir), "%s/scan", dir);
	assert_int_equal(unlink(tmpdir_pathf("%s/scan/frames/0001_amplitude.png", dir)), 0);
	assert_null(cam_create(&cfg, NULL, err, sizeof(err)));
	assert_non_null(strstr(err, "camera replay: frame 1 of "));
	assert_non_null(strstr(err, "0001_amplitude.png"));

	/* a frame file of the wrong size: another scan's PNG copied over it */
	write_scan(tmpdir_pathf("%s/small", dir), 100, 80);
	char cmd[1024];
	snprintf(cmd, sizeof(cmd), "cp %s/small/frames/0000_amplitude.png %s/scan/frames/0001_amplitude.png", dir, dir);
	assert_int_equal(system(cmd), 0);
	assert_null(cam_create(&cfg, NULL, err, sizeof(err)));
	assert_non_null(strstr(err, "0001_amplitude.png"));
	assert_non_null(strstr(err, "100"));

	/* a scan whose frames are not an SR4000's */
	snprintf(cfg.replay.scan_dir, sizeof(cfg.replay.scan_dir), "%s/small", dir);
	assert_null(cam_create(&cfg, NULL, err, sizeof(err)));
	assert_non_null(strstr(err, "holds 100x80 frames, not an SR4000's 176x144"));

	/* a scan without frames */
	struct scan_writer *w = scan_writer_create(tmpdir_pathf("%s/empty", dir), &sim->intr, 1, false, err, sizeof(err));
	assert_non_null(w);
	assert_int_equal(scan_writer_finish(w, false, err, sizeof(err)), 0);
	scan_writer_free(w);
	snprintf(cfg.replay.scan_dir, sizeof(cfg.replay.scan_dir), "%s/empty", dir);
	assert_null(cam_create(&cfg, NULL, err, sizeof(err)));
	assert_non_null(strstr(err, "has no frames to replay"));
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test_setup_teardown(test_serves_in_order_and_loops, setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_ends_without_loop, setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_rate, setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_refusals, setup, tmpdir_teardown),
	};
	return cmocka_run_group_tests(tests, group_setup, group_teardown);
}

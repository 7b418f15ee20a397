/* test_pipeline.c - a scan through the pipeline room: the mosaic built from
 * the frames it kept is the one their registered poses give, a frame that
 * fails to register stays in the mosaic's report with no pose, the calls
 * out of order are refused, and the files it writes are whole. Frames come
 * from the simulated SR4000 on a simulated table. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <cmocka.h>

#include "tm_test.h"
#include "helpers/tmpdir.h"

#include "tofmosaic/camera/camera.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/store/mosaic_io.h"
#include "tofmosaic/pipeline/pipeline.h"
#include "tofmosaic/store/registration.h"
#include "tofmosaic/common/sim_rig.h"
#include "tofmosaic/store/store.h"

#define NFRAMES 4

struct fixture {
	struct tm_config cfg;
	struct sim_rig *rig;
	struct cam *cam;
	struct tm_frame *f[NFRAMES];
	struct pipeline *pl;
};

/* NFRAMES frames of the simulated room, 10° apart, grabbed once. */
static struct fixture *fixture_new(void)
{
	char err[256];
	struct fixture *x = calloc(1, sizeof(*x));
	cfg_defaults(&x->cfg);
	x->rig = sim_rig_new();
	x->cam = cam_create(&x->cfg, x->rig, err, sizeof(err));
	assert_non_null(x->cam);
	for (int k = 0; k < NFRAMES; k++) {
		x->f[k] = tm_frame_new(TM_SR4K_WIDTH, TM_SR4K_HEIGHT, true);
		sim_rig_set_angle(x->rig, 10.0 * k + 0.1 * sin(1.7 * k));
		assert_int_equal(cam_grab(x->cam, x->f[k]), 0);
		x->f[k]->index = (uint32_t)k;
		x->f[k]->has_angle = true;
		x->f[k]->angle_deg = 10.0 * k;
	}
	x->pl = pipeline_new(&cam_get_info(x->cam)->intr, NULL, NULL, err, sizeof(err));
	assert_non_null(x->pl);
	return x;
}

static void fixture_free(struct fixture *x)
{
	pipeline_free(x->pl);
	for (int k = 0; k < NFRAMES; k++)
		tm_frame_free(x->f[k]);
	cam_destroy(x->cam);
	sim_rig_free(x->rig);
	free(x);
}

static void test_mosaic_from_memory_is_the_frames_at_their_poses(void **state)
{
	struct fixture *x = fixture_new();
	char err[512];
	struct scanreg_step st;
	for (int k = 0; k < NFRAMES; k++)
		assert_int_equal(pipeline_add(x->pl, x->f[k], &st, err, sizeof(err)), 0);
	/* the pipeline holds copies: what the caller does with its frame
	 * afterwards (the worker reuses its slots) changes nothing */
	struct tm_frame *given = tm_frame_new(TM_SR4K_WIDTH, TM_SR4K_HEIGHT, true);
	assert_int_equal(tm_frame_copy(given, x->f[0]), 0);
	memset(x->f[0]->depth, 0, sizeof(uint16_t) * TM_SR4K_WIDTH * TM_SR4K_HEIGHT);
	struct scanreg_result res;
	assert_int_equal(pipeline_finish(x->pl, &res, err, sizeof(err)), 0);
	assert_int_equal(res.nposes, NFRAMES);

	struct mosaic_params mp;
	mosaic_params_default(&mp);
	struct mosaic *m = NULL;
	struct scan_mosaic_result mres;
	assert_int_equal(pipeline_mosaic(x->pl, &mp, &m, &mres, err, sizeof(err)), 0);
	assert_int_equal(mres.frames, NFRAMES);
	assert_int_equal(mres.frames_used, NFRAMES);
	assert_int_equal(mres.width, m->g.width);
	assert_near(mres.load_ms, 0, 0);

	/* the same mosaic from mosaic_build on the frames and poses, about the
	 * axis the registration used */
	struct mosaic_input in[NFRAMES];
	for (int k = 0; k < NFRAMES; k++)
		in[k] = (struct mosaic_input){ .frame = x->f[k], .pose = res.poses[k] };
	assert_int_equal(tm_frame_copy(x->f[0], given), 0);   /* frame 0 as it was given */
	tm_frame_free(given);
	assert_true(res.calib.valid);
	mp.turntable = res.calib;
	mp.turntable_from_scan = res.calib_from_scan;
	struct mosaic *ref = NULL;
	assert_int_equal(mosaic_build(&cam_get_info(x->cam)->intr, in, NFRAMES, &mp, &ref, err, sizeof(err)), 0);
	assert_int_equal(ref->g.width, m->g.width);
	assert_int_equal(ref->g.height, m->g.height);
	assert_int_equal(ref->axis_source, m->axis_source);
	assert_memory_equal(ref->range, m->range, sizeof(float) * (size_t)m->g.width * (size_t)m->g.height);
	assert_memory_equal(ref->amplitude, m->amplitude, sizeof(float) * (size_t)m->g.width * (size_t)m->g.height);
	mosaic_free(ref);
	mosaic_free(m);
	fixture_free(x);
}

static void test_frame_left_out_is_reported_without_a_pose(void **state)
{
	struct fixture *x = fixture_new();
	char err[512];
	struct scanreg_step st;
	/* frame 2 sees nothing: it cannot register, but it was taken */
	memset(x->f[2]->depth, 0, sizeof(uint16_t) * TM_SR4K_WIDTH * TM_SR4K_HEIGHT);
	for (int k = 0; k < NFRAMES; k++) {
		int rc = pipeline_add(x->pl, x->f[k], &st, err, sizeof(err));
		if (k == 2)
			assert_true(rc < 0);
		else
			assert_int_equal(rc, 0);
	}
	struct scanreg_result res;
	assert_int_equal(pipeline_finish(x->pl, &res, err, sizeof(err)), 0);
	assert_int_equal(res.nposes, NFRAMES - 1);
	struct mosaic_params mp;
	mosaic_params_default(&mp);
	struct mosaic *m = NULL;
	struct scan_mosaic_result mres;
	assert_int_equal(pipeline_mosaic(x->pl, &mp, &m, &mres, err, sizeof(err)), 0);
	assert_int_equal(m->nframes, NFRAMES);
	assert_int_equal(m->frames_used, NFRAMES - 1);
	assert_int_equal(m->frames[2].index, 2);
	assert_int_equal(m->frames[2].status, MOSAIC_FRAME_NO_POSE);
	assert_int_equal(m->frames[3].status, MOSAIC_FRAME_USED);
	mosaic_free(m);
	fixture_free(x);
}

static void test_calls_out_of_order_are_refused(void **state)
{
	struct fixture *x = fixture_new();
	char err[512] = "";
	struct scanreg_step st;
	struct mosaic_params mp;
	mosaic_params_default(&mp);
	struct mosaic *m = NULL;
	struct scan_mosaic_result mres;
	assert_int_equal(pipeline_add(x->pl, x->f[0], &st, err, sizeof(err)), 0);
	assert_int_equal(pipeline_mosaic(x->pl, &mp, &m, &mres, err, sizeof(err)), -EINVAL);
	assert_null(m);
	assert_non_null(strstr(err, "not finished"));
	assert_int_equal(pipeline_write_registration(x->pl, "/nonexistent", false, err, sizeof(err)), -EINVAL);
	struct scanreg_result res;
	assert_int_equal(pipeline_add(x->pl, x->f[1], &st, err, sizeof(err)), 0);
	assert_int_equal(pipeline_finish(x->pl, &res, err, sizeof(err)), 0);
	assert_int_equal(pipeline_add(x->pl, x->f[2], &st, err, sizeof(err)), -EINVAL);
	assert_non_null(strstr(err, "finished"));
	/* finishing twice gives the same result, not a second adjustment */
	struct scanreg_result again;
	assert_int_equal(pipeline_finish(x->pl, &again, err, sizeof(err)), 0);
	assert_ptr_equal(again.poses, res.poses);
	assert_int_equal(again.nposes, 2);
	fixture_free(x);
}

static void test_files_written_are_whole(void **state)
{
	const char *dir = *state;
	struct fixture *x = fixture_new();
	char err[512];
	struct scanreg_step st;
	for (int k = 0; k < NFRAMES; k++)
		assert_int_equal(pipeline_add(x->pl, x->f[k], &st, err, sizeof(err)), 0);
	struct scanreg_result res;
	assert_int_equal(pipeline_finish(x->pl, &res, err, sizeof(err)), 0);
	assert_int_equal(pipeline_write_registration(x->pl, dir, false, err, sizeof(err)), 0);
	struct tum_entry *te = NULL;
	int n = 0;
	assert_int_equal(tum_read(tmpdir_pathf("%s/" SCAN_POSES, dir), &te, &n, err, sizeof(err)), 0);
	assert_int_equal(n, NFRAMES);
	free(te);
	char sum[512];
	assert_int_equal(registration_summary(dir, sum, sizeof(sum), err, sizeof(err)), 0);

	struct mosaic_params mp;
	mosaic_params_default(&mp);
	struct mosaic *m = NULL;
	struct scan_mosaic_result mres;
	assert_int_equal(pipeline_mosaic(x->pl, &mp, &m, &mres, err, sizeof(err)), 0);
	assert_int_equal(pipeline_write_mosaic(dir, m, false, &mres, err, sizeof(err)), 0);
	assert_string_equal(mres.preview, tmpdir_pathf("%s/" SCAN_MOSAIC_DIR "/" SCAN_MOSAIC_PREVIEW, dir));
	struct mosaic_check chk;
	assert_int_equal(mosaic_check(dir, &chk, err, sizeof(err)), 0);
	assert_int_equal(chk.valid, m->valid);
	assert_int_equal(chk.points, m->valid);
	mosaic_free(m);
	fixture_free(x);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_mosaic_from_memory_is_the_frames_at_their_poses),
		cmocka_unit_test(test_frame_left_out_is_reported_without_a_pose),
		cmocka_unit_test(test_calls_out_of_order_are_refused),
		cmocka_unit_test_setup_teardown(test_files_written_are_whole, tmpdir_setup, tmpdir_teardown),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

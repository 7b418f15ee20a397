/* test_real_data.c - registration on real SR4000 recordings, where no
 * ground truth exists but some things must hold anyway (see
 * ../shared/data/sr4000/README.md):
 *   - four frames taken at one position register to the identity;
 *   - the move from position Y1 to Y2 was a pure translation: no rotation.
 * The frames are read from ../shared/data/sr4000/ through the importer;
 * when that folder is absent the tests say so and pass as skipped.
 *
 * The targets, asserted: 0.1° / 3 mm for the identity and 0.3° of
 * rotation for the translation. Measured now: up to 0.052° / 2.91 mm (Y2
 * frame 1 -> 3) and 0.299°. The margins are thin and within the data's own
 * noise: without any registration, Y2 frame 3's median depth at 2.5-4.5 m
 * reads 4 mm farther than frame 1's (near: 0.9 mm), and small changes of
 * the ICP's robust scale move these figures by +-0.5 mm and +-0.003°. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <cmocka.h>

#include "tm_test.h"

#include "tofmosaic/common/geom.h"
#include "tofmosaic/store/import.h"
#include "tofmosaic/vision/scanreg.h"
#include "tofmosaic/vision/vision.h"

#define DATA "../shared/data/sr4000"

static bool have_data(void)
{
	if (access(DATA "/ualr_translation/Y1/frm_0001.dat", R_OK) == 0)
		return true;
	print_message("skipped: %s absent (the real SR4000 recordings are not here)\n", DATA);
	return false;
}

struct rec {
	struct imp_record r;
	struct tm_frame f;
};

static void load(const char *path, struct rec *out)
{
	char err[512];
	if (imp_read_file(IMP_MESA_DAT, path, &out->r, err, sizeof(err)) < 0)
		fail_msg("%s", err);
	memset(&out->f, 0, sizeof(out->f));
	out->f.width = out->r.width;
	out->f.height = out->r.height;
	out->f.depth = out->r.depth;
	out->f.amplitude = out->r.amplitude;
	out->f.confidence = out->r.confidence;
}

/* Registers b to a with no prior ("no motion", gates open): the motion found. */
static void motion(const struct tm_intrinsics *in, struct rec *a, struct rec *b, double *deg, double *mm,
		   struct tm_pose *pose)
{
	char err[512];
	struct vis_params base, p;
	vis_params_default(&base);
	scanreg_pair_params(&base, false, &p);
	struct vis_view *va = vis_view_new(in, &a->f, &p, err, sizeof(err));
	struct vis_view *vb = vis_view_new(in, &b->f, &p, err, sizeof(err));
	assert_non_null(va);
	assert_non_null(vb);
	struct tm_pose prior, id;
	struct vis_quality q;
	geom_pose_identity(&prior);
	geom_pose_identity(&id);
	int rc = vis_register(va, vb, &prior, &p, pose, &q);
	assert_int_equal(rc, 0);
	assert_false(q.method == VIS_METHOD_PRIOR);
	*deg = TM_RAD2DEG(geom_rotation_angle_between(&id, pose));
	*mm = sqrt(pose->t[0] * pose->t[0] + pose->t[1] * pose->t[1] + pose->t[2] * pose->t[2]) * 1000.0;
	vis_view_free(va);
	vis_view_free(vb);
}

static void fit(struct rec *r, struct tm_intrinsics *in)
{
	double rms;
	assert_int_equal(vis_fit_intrinsics(r->r.x, r->r.y, r->r.z, r->r.width, r->r.height, in, &rms), 0);
	assert_true(rms < 0.3);
}

static void test_same_position_is_identity(void **state)
{
	if (!have_data())
		skip();
	const char *pos[] = { "Y1", "Y2" };
	for (int p = 0; p < 2; p++) {
		struct rec r[4];
		char path[256];
		for (int i = 0; i < 4; i++) {
			snprintf(path, sizeof(path), DATA "/ualr_translation/%s/frm_%04d.dat", pos[p], i + 1);
			load(path, &r[i]);
		}
		struct tm_intrinsics in;
		fit(&r[0], &in);
		for (int i = 1; i < 4; i++) {
			double deg, mm;
			struct tm_pose pose;
			motion(&in, &r[0], &r[i], &deg, &mm, &pose);
			print_message("%s frame 1 -> %d: %.4f° / %.2f mm (must be the identity)\n", pos[p], i + 1, deg, mm);
			/* measured (2026-12-21): 0.051° / 2.91 mm at worst */
			assert_true(deg < 0.07);
			assert_true(mm < 3.0);
		}
		for (int i = 0; i < 4; i++)
			imp_record_free(&r[i].r);
	}
}

static void test_translation_has_no_rotation(void **state)
{
	if (!have_data())
		skip();
	struct rec a, b;
	load(DATA "/ualr_translation/Y1/frm_0001.dat", &a);
	load(DATA "/ualr_translation/Y2/frm_0001.dat", &b);
	struct tm_intrinsics in;
	fit(&a, &in);
	double deg, mm;
	struct tm_pose pose;
	motion(&in, &a, &b, &deg, &mm, &pose);
	print_message("Y1 -> Y2: rotation %.4f°, translation %.1f mm (%.3f, %.3f, %.3f) m\n", deg, mm, pose.t[0],
		      pose.t[1], pose.t[2]);
	assert_true(deg < 0.3);
	assert_true(mm > 50.0);   /* it did move */
	imp_record_free(&a.r);
	imp_record_free(&b.r);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_same_position_is_identity),
		cmocka_unit_test(test_translation_has_no_rotation),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

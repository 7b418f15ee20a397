/* test_cam_sr4k.c - the SR4000 backend against the libmesasr stand-in
 * (tests/standin, built beside this program): a missing library, a missing
 * symbol, open failures, what a frame becomes (z-depth in mm, saturated,
 * wrapped and thresholded pixels masked, confidence), the lens fitted to
 * the camera's rays, an acquire timeout, an unplugged camera and its
 * return, and the real UALR recordings served through the stand-in.
 *
 * Includes the backend's .c to test its conversion on its own (the
 * library's copy is then never linked: its one global symbol, cam_sr4k_ops,
 * is defined here). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <cmocka.h>

#include "tm_test.h"

#include "camera/sr4k.c"

#include "helpers/tmpdir.h"
#include "sim/lens.h"
#include "tofmosaic/camera/camera.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/common/frame.h"
#include "tofmosaic/store/import.h"

#define W TM_SR4K_WIDTH
#define H TM_SR4K_HEIGHT
#define NPIX (W * H)
#define REAL "../shared/data/sr4000/ualr_pair"

static char standin[CFG_STR_MAX], nocoord[CFG_STR_MAX];
static struct tm_config cfg;

/* The stand-ins sit beside this program in its build tree. */
static void find_standins(void)
{
	char self[200];
	ssize_t n = readlink("/proc/self/exe", self, sizeof(self) - 1);
	assert_true(n > 0);
	self[n] = '\0';
	*strrchr(self, '/') = '\0';
	snprintf(standin, sizeof(standin), "%.200s/libmesasr.so", self);
	snprintf(nocoord, sizeof(nocoord), "%.200s/libmesasr_nocoord.so", self);
	if (access(standin, R_OK) != 0)
		fail_msg("%s is missing: make tests builds it", standin);
}

static void clear_env(void)
{
	unsetenv("MESASR_STANDIN_DATA");
	unsetenv("MESASR_STANDIN_OPEN_FAIL");
	unsetenv("MESASR_STANDIN_PRESENT_FILE");
	unsetenv("MESASR_STANDIN_UNPLUG_AFTER");
	unsetenv("MESASR_STANDIN_TIMEOUTS");
	unsetenv("MESASR_STANDIN_SERIAL");
}

static int setup(void **state)
{
	if (tmpdir_setup(state) < 0)
		return -1;
	find_standins();
	clear_env();
	cfg_defaults(&cfg);
	assert_int_equal(cfg_set(&cfg, "camera", "backend", "sr4k", NULL, 0), 0);
	memcpy(cfg.sr4k.library, standin, sizeof(standin));
	cfg.sr4k.timeout_ms = 200;
	return 0;
}

static int teardown(void **state)
{
	clear_env();
	return tmpdir_teardown(state);
}

/* A recording of a plane tilted about y, z = 1.5 m + 0.5 m * x_n, seen
 * through the published SR4000 lens (x, y in the camera's own axes).
 * Pixel 100 is saturated, pixel 200 reads at 5.02 m (it wraps at 30 MHz),
 * pixel 300 has a weak return of amplitude 50; amplitudes are otherwise
 * 1000 + column, confidence 40000 + row. */
static void write_plane(const char *path, struct tm_intrinsics *lens)
{
	tm_intrinsics_sr4000(lens);
	float *zxy = calloc(3 * NPIX, sizeof(float));
	uint16_t *ac = calloc(2 * NPIX, sizeof(uint16_t));
	assert_non_null(zxy);
	assert_non_null(ac);
	for (int v = 0; v < H; v++)
		for (int u = 0; u < W; u++) {
			int i = v * W + u;
			double ray[3];
			assert_int_equal(lens_unproject(lens, u, v, ray), 0);
			double xn = ray[0] / ray[2], yn = ray[1] / ray[2];
			double z = 1.5 / (1.0 - 0.5 * xn);
			if (i == 200)
				z = 5.02 / sqrt(1 + xn * xn + yn * yn);
			zxy[i] = (float)z;
			zxy[NPIX + i] = (float)(-z * xn);
			zxy[2 * NPIX + i] = (float)(-z * yn);
			ac[i] = (uint16_t)(i == 100 ? 0x8000u | 30000u : i == 300 ? 50u : 1000u + (unsigned)u);
			ac[NPIX + i] = (uint16_t)(40000 + v);
		}
	FILE *f = fopen(path, "wb");
	assert_non_null(f);
	assert_int_equal(fwrite(zxy, sizeof(float), 3 * NPIX, f), 3 * NPIX);
	assert_int_equal(fwrite(ac, sizeof(uint16_t), 2 * NPIX, f), 2 * NPIX);
	assert_int_equal(fclose(f), 0);
	free(zxy);
	free(ac);
}

static struct cam *open_plane(void **state, struct tm_intrinsics *lens, char *err, size_t errlen)
{
	const char *path = tmpdir_pathf("%s/plane.bdat", (char *)*state);
	write_plane(path, lens);
	setenv("MESASR_STANDIN_DATA", path, 1);
	return cam_create(&cfg, NULL, err, errlen);
}

static void test_missing_library(void **state)
{
	char err[512];
	snprintf(cfg.sr4k.library, sizeof(cfg.sr4k.library), "%s/no-libmesasr.so", (char *)*state);
	errno = 0;
	assert_null(cam_create(&cfg, NULL, err, sizeof(err)));
	assert_int_equal(errno, ELIBACC);
	assert_non_null(strstr(err, "camera sr4k: cannot load MESA's library"));
	assert_non_null(strstr(err, "no-libmesasr.so"));
	/* a bare name goes through the loader's search, and says so too */
	snprintf(cfg.sr4k.library, sizeof(cfg.sr4k.library), "libmesasr-not-installed.so");
	assert_null(cam_create(&cfg, NULL, err, sizeof(err)));
	assert_non_null(strstr(err, "libmesasr-not-installed.so"));
}

static void test_missing_symbol(void **state)
{
	char err[512];
	struct tm_intrinsics lens;
	memcpy(cfg.sr4k.library, nocoord, sizeof(nocoord));
	assert_null(open_plane(state, &lens, err, sizeof(err)));
	assert_int_equal(errno, ELIBBAD);
	assert_non_null(strstr(err, "has no symbol SR_CoordTrfFlt"));
}

static void test_open_failures(void **state)
{
	char err[512];
	struct tm_intrinsics lens;
	setenv("MESASR_STANDIN_OPEN_FAIL", "1", 1);
	assert_null(open_plane(state, &lens, err, sizeof(err)));
	assert_int_equal(errno, ENODEV);
	assert_string_equal(err, "camera sr4k: no camera at usb:first (SR_OpenUSB returned -1)");
	unsetenv("MESASR_STANDIN_OPEN_FAIL");

	/* another camera's serial */
	snprintf(cfg.sr4k.serial, sizeof(cfg.sr4k.serial), "0x40000030");
	assert_null(open_plane(state, &lens, err, sizeof(err)));
	assert_non_null(strstr(err, "no camera at usb:0x40000030"));
	snprintf(cfg.sr4k.serial, sizeof(cfg.sr4k.serial), "0x4000002f");
	struct cam *c = open_plane(state, &lens, err, sizeof(err));
	assert_non_null(c);
	cam_destroy(c);

	/* what the config cannot ask of the camera */
	cfg.camera.modulation_mhz = 25;
	assert_null(cam_create(&cfg, NULL, err, sizeof(err)));
	assert_int_equal(errno, EINVAL);
	assert_non_null(strstr(err, "no 25 MHz modulation"));
	cfg.camera.modulation_mhz = 30;
	assert_int_equal(cfg_set(&cfg, "sr4k", "interface", "eth", NULL, 0), 0);
	assert_null(cam_create(&cfg, NULL, err, sizeof(err)));
	assert_non_null(strstr(err, "needs [sr4k] address"));
	strcpy(cfg.sr4k.address, "192.0.2.1");   /* the stand-in never touches a network */
	c = cam_create(&cfg, NULL, err, sizeof(err));
	assert_non_null(c);
	assert_non_null(strstr(cam_get_info(c)->device, "eth:192.0.2.1"));
	cam_destroy(c);
}

static void test_frame(void **state)
{
	char err[512];
	struct tm_intrinsics lens;
	cfg.sr4k.amplitude_threshold = 100;
	struct cam *c = open_plane(state, &lens, err, sizeof(err));
	if (!c)
		fail_msg("%s", err);
	const struct cam_info *ci = cam_get_info(c);
	assert_string_equal(ci->backend, "sr4k");
	assert_string_equal(ci->model, "SR4000");
	assert_string_equal(ci->serial, "0x4000002f");
	assert_non_null(strstr(ci->device, "usb:first VendorID:0x1ad2, ProductID:0x0075"));
	/* the lens is the recording's own */
	assert_non_null(strstr(ci->note, "fitted"));
	assert_near(ci->intr.fx, lens.fx, 0.5);
	assert_near(ci->intr.fy, lens.fy, 0.5);
	assert_near(ci->intr.cx, lens.cx, 0.2);
	assert_near(ci->intr.cy, lens.cy, 0.2);
	assert_near(ci->intr.dist[0], lens.dist[0], 0.03);

	struct tm_frame *f = tm_frame_new(W, H, true);
	assert_non_null(f);
	assert_int_equal(cam_grab(c, f), 0);
	assert_true(f->utime > 0);
	assert_false(f->has_truth);
	int checked = 0;
	for (int v = 0; v < H; v++)
		for (int u = 0; u < W; u++) {
			int i = v * W + u;
			double ray[3];
			lens_unproject(&lens, u, v, ray);
			double z = 1500.0 / (1.0 - 0.5 * ray[0] / ray[2]);
			if (i == 100) {
				/* saturated: no depth, the flag kept for the registration */
				assert_int_equal(f->depth[i], 0);
				assert_int_equal(f->amplitude[i], 0x8000u | 30000u);
				assert_int_equal(f->confidence[i], 0);
			} else if (i == 200 || i == 300) {
				/* wrapped past 5 m reads about 2 cm: no depth; below the threshold: none */
				assert_int_equal(f->depth[i], 0);
				assert_int_equal(f->confidence[i], 0);
			} else {
				/* 16-bit raw distance: 5 m / 65535 = 0.08 mm steps */
				if (fabs(f->depth[i] - z) > 1.0)
					fail_msg("pixel (%d, %d): depth %u mm, expected %.1f", u, v, f->depth[i], z);
				assert_int_equal(f->amplitude[i], 1000 + u);
				assert_int_equal(f->confidence[i], 40000 + v);
				checked++;
			}
		}
	assert_int_equal(checked, NPIX - 3);
	/* the wrong frame size is refused before the camera is asked */
	struct tm_frame *small = tm_frame_new(W / 2, H, true);
	assert_int_equal(cam_grab(c, small), -EINVAL);
	tm_frame_free(small);
	tm_frame_free(f);
	cam_destroy(c);
}

static void test_conversion_edges(void **state)
{
	/* the conversion alone: what a camera could hand over */
	static uint16_t dist[4] = { 0, 1000, 1000, 1000 }, amp[4] = { 10, 10, 0x8000u, 10 }, conf[4] = { 9, 9, 9, 9 };
	static float z[4] = { 1.0f, NAN, 1.0f, 70.0f };
	uint16_t d[4], a[4], c[4];
	struct tm_frame f = { .width = 4, .height = 1, .depth = d, .amplitude = a, .confidence = c };
	struct sr4k_images im = { .distance = dist, .amplitude = amp, .confidence = conf, .z = z };
	assert_int_equal(sr4k_convert(&im, 4, 1, &f), 0);
	for (int i = 0; i < 4; i++) {
		assert_int_equal(d[i], 0);
		assert_int_equal(c[i], 0);
	}
	assert_int_equal(a[2], 0x8000u);
	/* without a confidence map valid pixels are fully trusted */
	z[1] = 0.5f;
	im.confidence = NULL;
	assert_int_equal(sr4k_convert(&im, 4, 1, &f), 1);
	assert_int_equal(d[1], 500);
	assert_int_equal(c[1], 0xffff);
}

static void test_timeout(void **state)
{
	char err[512];
	struct tm_intrinsics lens;
	struct cam *c = open_plane(state, &lens, err, sizeof(err));
	assert_non_null(c);
	struct tm_frame *f = tm_frame_new(W, H, true);
	assert_int_equal(cam_grab(c, f), 0);
	setenv("MESASR_STANDIN_TIMEOUTS", "1", 1);
	int64_t t0 = clock_mono_us();
	assert_int_equal(cam_grab(c, f), -EAGAIN);
	/* it waited the configured 200 ms: a timeout, not a departure */
	assert_true(clock_mono_us() - t0 >= 190000);
	/* a timeout is not the end of the camera */
	assert_int_equal(cam_grab(c, f), 0);
	tm_frame_free(f);
	cam_destroy(c);
}

static void test_unplug_and_return(void **state)
{
	char err[512];
	struct tm_intrinsics lens;
	const char *present = tmpdir_pathf("%s/plugged", (char *)*state);
	FILE *p = fopen(present, "w");
	assert_non_null(p);
	fclose(p);
	setenv("MESASR_STANDIN_PRESENT_FILE", present, 1);
	struct cam *c = open_plane(state, &lens, err, sizeof(err));
	assert_non_null(c);
	struct tm_frame *f = tm_frame_new(W, H, true);
	assert_int_equal(cam_grab(c, f), 0);
	/* pulled out: the next acquire fails at once */
	assert_int_equal(unlink(present), 0);
	int64_t t0 = clock_mono_us();
	assert_int_equal(cam_grab(c, f), -ENODEV);
	assert_true(clock_mono_us() - t0 < 100000);
	/* plugged in again, the old handle stays dead: only a new one works */
	p = fopen(present, "w");
	fclose(p);
	assert_int_equal(cam_grab(c, f), -ENODEV);
	cam_destroy(c);
	/* and while it is out, nothing opens */
	unlink(present);
	assert_null(cam_create(&cfg, NULL, err, sizeof(err)));
	assert_int_equal(errno, ENODEV);
	p = fopen(present, "w");
	fclose(p);
	c = cam_create(&cfg, NULL, err, sizeof(err));
	assert_non_null(c);
	assert_int_equal(cam_grab(c, f), 0);
	/* MESASR_STANDIN_UNPLUG_AFTER: the stand-in pulls itself out */
	setenv("MESASR_STANDIN_UNPLUG_AFTER", "0", 1);
	assert_int_equal(cam_grab(c, f), -ENODEV);
	assert_int_not_equal(access(present, F_OK), 0);
	tm_frame_free(f);
	cam_destroy(c);
}

/* The real recordings through the stand-in: what the backend makes of them
 * is what the importer makes of the same files. */
static void test_real_recording(void **state)
{
	const char *file = REAL "/d1_0724.bdat";
	if (access(file, R_OK) != 0) {
		print_message("skipped: %s absent (the real SR4000 recordings are not here)\n", REAL);
		skip();
	}
	char err[512];
	setenv("MESASR_STANDIN_DATA", file, 1);
	struct cam *c = cam_create(&cfg, NULL, err, sizeof(err));
	if (!c)
		fail_msg("%s", err);
	const struct cam_info *ci = cam_get_info(c);
	/* README: about fx = fy = 249.5, cx = 91.0, cy = 71.5 */
	assert_near(ci->intr.fx, 249.5, 1.5);
	assert_near(ci->intr.cx, 91.0, 1.0);
	assert_near(ci->intr.cy, 71.5, 1.0);
	struct tm_frame *f = tm_frame_new(W, H, true);
	assert_int_equal(cam_grab(c, f), 0);
	struct imp_record r;
	assert_int_equal(imp_read_file(IMP_BDAT, file, &r, err, sizeof(err)), 0);
	int both = 0, differ = 0;
	for (int i = 0; i < NPIX; i++) {
		if (r.depth[i] && f->depth[i]) {
			both++;
			differ += abs((int)r.depth[i] - (int)f->depth[i]) > 1;
		}
		assert_int_equal(f->amplitude[i], r.amplitude[i]);
	}
	/* the stand-in re-quantises the range to 16 bits (0.08 mm) */
	assert_true(both > NPIX * 9 / 10);
	assert_int_equal(differ, 0);
	imp_record_free(&r);
	tm_frame_free(f);
	cam_destroy(c);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test_setup_teardown(test_missing_library, setup, teardown),
		cmocka_unit_test_setup_teardown(test_missing_symbol, setup, teardown),
		cmocka_unit_test_setup_teardown(test_open_failures, setup, teardown),
		cmocka_unit_test_setup_teardown(test_frame, setup, teardown),
		cmocka_unit_test_setup_teardown(test_conversion_edges, setup, teardown),
		cmocka_unit_test_setup_teardown(test_timeout, setup, teardown),
		cmocka_unit_test_setup_teardown(test_unplug_and_return, setup, teardown),
		cmocka_unit_test_setup_teardown(test_real_recording, setup, teardown),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

/* test_store.c - scan directories: writing, reading, refusing.
 *
 * Every test runs in its own mkdtemp directory under /tmp, removed after. */
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <setjmp.h>
#include <signal.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include <cmocka.h>

#include "helpers/tmpdir.h"
#include <jansson.h>
#include <lcm/eventlog.h>
#include <zlib.h>

#include "tofmosaic/common/frame.h"
#include "tofmosaic/common/geom.h"
#include "tofmosaic/store/store.h"

#define W TM_SR4K_WIDTH
#define H TM_SR4K_HEIGHT
#define NPX ((size_t)W * H)

/* --- helpers --------------------------------------------------------------- */


static void write_file(const char *path, const void *data, size_t len)
{
	FILE *f = fopen(path, "wb");
	assert_non_null(f);
	assert_int_equal(fwrite(data, 1, len, f), len);
	assert_int_equal(fclose(f), 0);
}

static char *slurp(const char *path, size_t *len)
{
	char *buf;
	size_t n;
	assert_int_equal(store_read_file(path, 1 << 26, &buf, &n), 0);
	if (len)
		*len = n;
	return buf;
}

/* Names containing ".tmp-" in dir and dir/frames. */
static int count_tmp_in(const char *dir)
{
	DIR *d = opendir(dir);
	if (!d)
		return 0;
	int n = 0;
	struct dirent *de;
	while ((de = readdir(d)))
		n += strstr(de->d_name, ".tmp-") != NULL;
	closedir(d);
	return n;
}

static int count_tmp(const char *dir)
{
	return count_tmp_in(dir) + count_tmp_in(tmpdir_pathf("%s/frames", dir));
}

static bool file_exists(const char *path)
{
	struct stat st;
	return stat(path, &st) == 0;
}

/* A file size limit of 64 KB makes write() stop short and then fail with
 * EFBIG, just as a full disk stops it with ENOSPC. */
static struct rlimit fsize_old;
static void (*fsize_prev)(int);

static void fsize_limit(void)
{
	struct rlimit lim;
	assert_int_equal(getrlimit(RLIMIT_FSIZE, &fsize_old), 0);
	fsize_prev = signal(SIGXFSZ, SIG_IGN);
	lim = fsize_old;
	lim.rlim_cur = 64 * 1024;
	assert_int_equal(setrlimit(RLIMIT_FSIZE, &lim), 0);
}

static void fsize_unlimit(void)
{
	assert_int_equal(setrlimit(RLIMIT_FSIZE, &fsize_old), 0);
	signal(SIGXFSZ, fsize_prev);
}

static uint32_t rng_state = 12345;
static uint16_t rnd16(void)
{
	rng_state = rng_state * 1664525u + 1013904223u;
	return (uint16_t)(rng_state >> 16);
}

static struct tm_frame *make_frame(uint32_t index, bool with_conf)
{
	struct tm_frame *f = tm_frame_new(W, H, with_conf);
	assert_non_null(f);
	f->index = index;
	f->utime = 1700000000000000 + (int64_t)index * 250000;
	for (size_t i = 0; i < NPX; i++) {
		f->depth[i] = (uint16_t)(i % 7 == 0 ? 0 : rnd16());
		f->amplitude[i] = rnd16();
		if (with_conf)
			f->confidence[i] = rnd16();
	}
	return f;
}

static void be32put(unsigned char *p, uint32_t v)
{
	p[0] = (unsigned char)(v >> 24);
	p[1] = (unsigned char)(v >> 16);
	p[2] = (unsigned char)(v >> 8);
	p[3] = (unsigned char)v;
}

static size_t put_chunk(unsigned char *out, const char *type, const unsigned char *data, uint32_t n)
{
	be32put(out, n);
	memcpy(out + 4, type, 4);
	if (n)
		memcpy(out + 8, data, n);
	be32put(out + 8 + n, (uint32_t)crc32(0L, out + 4, 4 + n));
	return 12 + n;
}

/* A PNG made by hand (no OpenCV), of any depth and colour type; all-zero
 * pixels. malloc'd. */
static unsigned char *make_png(uint32_t w, uint32_t h, int depth, int colour, size_t *len)
{
	int channels = colour == 2 ? 3 : colour == 4 ? 2 : colour == 6 ? 4 : 1;
	size_t row = 1 + ((size_t)w * (size_t)channels * (size_t)depth + 7) / 8;
	size_t raw_len = row * h;
	unsigned char *raw = calloc(raw_len, 1);
	uLongf zlen = compressBound(raw_len);
	unsigned char *z = malloc(zlen);
	assert_non_null(raw);
	assert_non_null(z);
	assert_int_equal(compress2(z, &zlen, raw, raw_len, 9), Z_OK);
	unsigned char *png = malloc(8 + 25 + 12 + zlen + 12);
	assert_non_null(png);
	static const unsigned char sig[8] = { 0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n' };
	memcpy(png, sig, 8);
	unsigned char ihdr[13];
	be32put(ihdr, w);
	be32put(ihdr + 4, h);
	ihdr[8] = (unsigned char)depth;
	ihdr[9] = (unsigned char)colour;
	ihdr[10] = ihdr[11] = ihdr[12] = 0;
	size_t n = 8;
	n += put_chunk(png + n, "IHDR", ihdr, 13);
	n += put_chunk(png + n, "IDAT", z, (uint32_t)zlen);
	n += put_chunk(png + n, "IEND", NULL, 0);
	free(raw);
	free(z);
	*len = n;
	return png;
}

/* A 3-frame scan in dir: frames 0 and 2 with angle and confidence, frame 1
 * with neither. frames[] receives the frames written (caller frees). */
static void write_scan3(const char *dir, struct tm_frame *frames[3], bool finish)
{
	struct tm_intrinsics intr;
	tm_intrinsics_sr4000(&intr);
	char err[512] = "";
	struct scan_writer *w = scan_writer_create(dir, &intr, 3, true, err, sizeof(err));
	assert_non_null(w);
	for (uint32_t i = 0; i < 3; i++) {
		frames[i] = make_frame(i, i != 1);
		frames[i]->has_angle = i != 1;
		frames[i]->angle_deg = 10.0 * i + 0.1;
		assert_int_equal(scan_writer_add_frame(w, frames[i], err, sizeof(err)), 0);
	}
	if (finish)
		assert_int_equal(scan_writer_finish(w, true, err, sizeof(err)), 0);
	scan_writer_free(w);
}

static void free3(struct tm_frame *frames[3])
{
	for (int i = 0; i < 3; i++)
		tm_frame_free(frames[i]);
}

/* --- writing and reading back ------------------------------------------------ */

static void test_round_trip(void **state)
{
	const char *dir = *state;
	struct tm_frame *fr[3];
	write_scan3(dir, fr, true);
	assert_int_equal(count_tmp(dir), 0);

	char err[512] = "";
	struct scan *s = scan_open(dir, err, sizeof(err));
	if (!s)
		fail_msg("%s", err);
	struct tm_intrinsics intr;
	tm_intrinsics_sr4000(&intr);
	assert_int_equal(s->version, 1);
	assert_int_equal(s->intr.width, intr.width);
	assert_int_equal(s->intr.height, intr.height);
	assert_true(s->intr.fx == intr.fx && s->intr.fy == intr.fy);
	assert_true(s->intr.cx == intr.cx && s->intr.cy == intr.cy);
	for (int k = 0; k < 5; k++)
		assert_true(s->intr.dist[k] == intr.dist[k]);
	assert_int_equal(s->nframes, 3);
	assert_int_equal(s->planned, 3);
	assert_true(s->complete);
	assert_string_equal(s->dir, dir);

	struct tm_frame *in = tm_frame_new(W, H, true);
	assert_non_null(in);
	for (int i = 0; i < 3; i++) {
		const struct scan_frame_entry *e = &s->frames[i];
		assert_int_equal(e->index, i);
		assert_int_equal(e->utime, fr[i]->utime);
		assert_string_equal(e->depth, tmpdir_pathf("frames/%04d_depth.png", i));
		assert_string_equal(e->amplitude, tmpdir_pathf("frames/%04d_amplitude.png", i));
		assert_string_equal(e->confidence, i == 1 ? "" : tmpdir_pathf("frames/%04d_confidence.png", i));
		assert_int_equal(e->has_angle, i != 1);

		memset(in->depth, 0x55, NPX * 2);
		if (scan_load_frame(s, i, in, err, sizeof(err)) != 0)
			fail_msg("%s", err);
		assert_int_equal(in->index, (uint32_t)i);
		assert_int_equal(in->utime, fr[i]->utime);
		assert_int_equal(in->has_angle, i != 1);
		if (i != 1)
			assert_true(in->angle_deg == fr[i]->angle_deg);
		assert_memory_equal(in->depth, fr[i]->depth, NPX * 2);
		assert_memory_equal(in->amplitude, fr[i]->amplitude, NPX * 2);
		if (i != 1) {
			assert_memory_equal(in->confidence, fr[i]->confidence, NPX * 2);
		} else {
			for (size_t p = 0; p < NPX; p++)
				assert_int_equal(in->confidence[p], 0xFFFF);
		}
	}
	/* a frame without a confidence buffer loads too */
	struct tm_frame *noconf = tm_frame_new(W, H, false);
	assert_int_equal(scan_load_frame(s, 2, noconf, err, sizeof(err)), 0);
	assert_memory_equal(noconf->depth, fr[2]->depth, NPX * 2);
	/* out of range and wrong buffer size */
	assert_int_equal(scan_load_frame(s, 3, in, err, sizeof(err)), -EINVAL);
	struct tm_frame *small = tm_frame_new(10, 10, false);
	assert_int_equal(scan_load_frame(s, 0, small, err, sizeof(err)), -EINVAL);
	assert_non_null(strstr(err, "176x144"));

	tm_frame_free(small);
	tm_frame_free(noconf);
	tm_frame_free(in);
	scan_close(s);
	free3(fr);
}

static void test_json_layout(void **state)
{
	const char *dir = *state;
	struct tm_frame *fr[3];
	write_scan3(dir, fr, true);
	char *text = slurp(tmpdir_pathf("%s/scan.json", dir), NULL);
	/* stable key order, 2-space indent, readable reals */
	const char *keys[] = { "\"format\"", "\"version\"", "\"camera\"", "\"frames\"", "\"planned\"",
			       "\"complete\"" };
	const char *prev = text;
	for (size_t k = 0; k < sizeof(keys) / sizeof(keys[0]); k++) {
		const char *p = strstr(text, keys[k]);
		assert_non_null(p);
		assert_true(p >= prev);
		prev = p;
	}
	assert_non_null(strstr(text, "{\n  \"format\": \"tofmosaic-scan\",\n  \"version\": 1,\n"));
	assert_non_null(strstr(text, "\"fx\": 250.0"));
	assert_non_null(strstr(text, "-0.85,"));
	assert_non_null(strstr(text, "\"depth\": \"frames/0000_depth.png\""));
	assert_null(strstr(text, "\"confidence\": \"frames/0001_confidence.png\""));
	assert_int_equal(text[strlen(text) - 1], '\n');
	free(text);
	free3(fr);
}

static bool scan_complete(const char *dir, int *nframes)
{
	char err[512];
	struct scan *s = scan_open(dir, err, sizeof(err));
	if (!s)
		fail_msg("%s", err);
	bool c = s->complete;
	*nframes = s->nframes;
	scan_close(s);
	return c;
}

static void test_complete_flag(void **state)
{
	const char *dir = *state;
	struct tm_intrinsics intr;
	tm_intrinsics_sr4000(&intr);
	char err[512];
	int n;

	/* fewer frames than planned: never complete */
	char a[2048];
	snprintf(a, sizeof(a), "%s/a", dir);
	struct scan_writer *w = scan_writer_create(a, &intr, 3, false, err, sizeof(err));
	assert_non_null(w);
	assert_string_equal(scan_writer_dir(w), a);
	assert_false(scan_complete(a, &n));
	assert_int_equal(n, 0);
	struct tm_frame *f = make_frame(0, true);
	for (uint32_t i = 0; i < 2; i++) {
		f->index = i;
		assert_int_equal(scan_writer_add_frame(w, f, err, sizeof(err)), 0);
		assert_false(scan_complete(a, &n));
		assert_int_equal(n, (int)i + 1);
	}
	assert_int_equal(scan_writer_finish(w, true, err, sizeof(err)), 0);
	assert_false(scan_complete(a, &n));
	assert_int_equal(n, 2);
	/* a finished scan takes no more frames */
	f->index = 2;
	assert_int_equal(scan_writer_add_frame(w, f, err, sizeof(err)), -EINVAL);
	scan_writer_free(w);

	/* all planned frames, but complete not asked for */
	char b[2048]; /* parents made as needed */
	snprintf(b, sizeof(b), "%s/b/c/d", dir);
	w = scan_writer_create(b, &intr, 3, false, err, sizeof(err));
	assert_non_null(w);
	for (uint32_t i = 0; i < 3; i++) {
		f->index = i;
		assert_int_equal(scan_writer_add_frame(w, f, err, sizeof(err)), 0);
	}
	assert_false(scan_complete(b, &n));
	assert_int_equal(scan_writer_finish(w, false, err, sizeof(err)), 0);
	assert_false(scan_complete(b, &n));
	scan_writer_free(w);

	/* all planned frames and complete asked for; a frame grabbed again
	 * replaces its entry instead of listing it twice */
	char c[2048];
	snprintf(c, sizeof(c), "%s/c", dir);
	w = scan_writer_create(c, &intr, 3, true, err, sizeof(err));
	assert_non_null(w);
	for (uint32_t i = 0; i < 3; i++) {
		f->index = i;
		assert_int_equal(scan_writer_add_frame(w, f, err, sizeof(err)), 0);
	}
	f->index = 1;
	f->utime = 42;
	assert_int_equal(scan_writer_add_frame(w, f, err, sizeof(err)), 0);
	assert_false(scan_complete(c, &n));
	assert_int_equal(n, 3);
	assert_int_equal(scan_writer_finish(w, true, err, sizeof(err)), 0);
	assert_true(scan_complete(c, &n));
	assert_int_equal(n, 3);
	scan_writer_free(w);
	struct scan *s = scan_open(c, err, sizeof(err));
	assert_non_null(s);
	assert_int_equal(s->frames[1].utime, 42);
	scan_close(s);
	assert_false(file_exists(tmpdir_pathf("%s/ground_truth.txt", c)));
	tm_frame_free(f);
}

static void test_writer_refuses(void **state)
{
	const char *dir = *state;
	struct tm_intrinsics intr;
	tm_intrinsics_sr4000(&intr);
	char err[512];

	/* stale temporaries from a killed writer are removed at create */
	char d[2048];
	snprintf(d, sizeof(d), "%s/s", dir);
	assert_int_equal(mkdir(d, 0755), 0);
	assert_int_equal(mkdir(tmpdir_pathf("%s/frames", d), 0755), 0);
	write_file(tmpdir_pathf("%s/scan.json.tmp-abcdef", d), "x", 1);
	write_file(tmpdir_pathf("%s/frames/0000_depth.png.tmp-123456", d), "x", 1);
	struct scan_writer *w = scan_writer_create(d, &intr, 2, false, err, sizeof(err));
	assert_non_null(w);
	assert_int_equal(count_tmp(d), 0);

	struct tm_frame *small = tm_frame_new(10, 10, false);
	assert_int_equal(scan_writer_add_frame(w, small, err, sizeof(err)), -EINVAL);
	assert_non_null(strstr(err, "10x10"));
	tm_frame_free(small);
	struct tm_frame *f = make_frame(0, false);
	f->has_angle = true;
	f->angle_deg = NAN;
	assert_int_equal(scan_writer_add_frame(w, f, err, sizeof(err)), -EINVAL);
	/* frames/ gone under the writer: the error names the file, scan.json
	 * still lists nothing, and no temporary is left */
	f->has_angle = false;
	assert_int_equal(rmdir(tmpdir_pathf("%s/frames", d)), 0);
	assert_int_equal(scan_writer_add_frame(w, f, err, sizeof(err)), -ENOENT);
	assert_string_equal(err, tmpdir_pathf("%s/frames/0000_depth.png: No such file or directory", d));
	int n;
	assert_false(scan_complete(d, &n));
	assert_int_equal(n, 0);
	assert_int_equal(count_tmp(d), 0);
	/* and the writer goes on once it is back */
	assert_int_equal(mkdir(tmpdir_pathf("%s/frames", d), 0755), 0);
	assert_int_equal(scan_writer_add_frame(w, f, err, sizeof(err)), 0);
	assert_false(scan_complete(d, &n));
	assert_int_equal(n, 1);
	scan_writer_free(w);
	tm_frame_free(f);

	/* a file where the directory should be */
	write_file(tmpdir_pathf("%s/file", dir), "x", 1);
	errno = 0;
	assert_null(scan_writer_create(tmpdir_pathf("%s/file", dir), &intr, 2, false, err, sizeof(err)));
	assert_int_equal(errno, ENOTDIR);
	assert_non_null(strstr(err, "cannot create"));
	/* a bad camera model */
	intr.fx = -1;
	assert_null(scan_writer_create(tmpdir_pathf("%s/x", dir), &intr, 2, false, err, sizeof(err)));
	assert_int_equal(errno, EINVAL);
	assert_non_null(strstr(err, "camera.fx"));
	tm_intrinsics_sr4000(&intr);
	assert_null(scan_writer_create(tmpdir_pathf("%s/x", dir), &intr, 0, false, err, sizeof(err)));
	assert_int_equal(errno, EINVAL);
}

/* --- ground truth ----------------------------------------------------------- */

static void rot_y(double deg, double q[4])
{
	double h = TM_DEG2RAD(deg) / 2;
	q[0] = 0;
	q[1] = sin(h);
	q[2] = 0;
	q[3] = cos(h);
}

static void test_ground_truth(void **state)
{
	const char *dir = *state;
	struct tm_intrinsics intr;
	tm_intrinsics_sr4000(&intr);
	char err[512];
	struct scan_writer *w = scan_writer_create(dir, &intr, 3, false, err, sizeof(err));
	assert_non_null(w);
	struct tm_frame *f = make_frame(0, false);
	/* frame 0 turned 90° about y at (1, 0, 0); frame 1 turned 180° at
	 * (1, 0, 1); frame 2 like frame 0 but 2 m higher (y down: -2) */
	const struct { int64_t utime; double deg; double t[3]; } poses[3] = {
		{ 1000000500000, 90, { 1, 0, 0 } },
		{ 1000000750000, 180, { 1, 0, 1 } },
		{ 1000001000001, 90, { 1, -2, 0 } },
	};
	for (uint32_t i = 0; i < 3; i++) {
		f->index = i;
		f->utime = poses[i].utime;
		f->has_truth = true;
		memcpy(f->truth.t, poses[i].t, sizeof(f->truth.t));
		rot_y(poses[i].deg, f->truth.q);
		assert_int_equal(scan_writer_add_frame(w, f, err, sizeof(err)), 0);
	}
	assert_int_equal(scan_writer_finish(w, true, err, sizeof(err)), 0);
	scan_writer_free(w);
	tm_frame_free(f);

	/* relative to frame 0: R0^T (t1 - t0) = R_y(-90°) (0, 0, 1) = (-1, 0, 0),
	 * a further 90° about y; frame 2: R_y(-90°) (0, -2, 0), no rotation */
	char *text = slurp(tmpdir_pathf("%s/ground_truth.txt", dir), NULL);
	assert_string_equal(text,
			    "# timestamp tx ty tz qx qy qz qw\n"
			    "1000000.500000 0.000000000 0.000000000 0.000000000 0.000000000 0.000000000 0.000000000 1.000000000\n"
			    "1000000.750000 -1.000000000 0.000000000 0.000000000 0.000000000 0.707106781 0.000000000 0.707106781\n"
			    "1000001.000001 0.000000000 -2.000000000 0.000000000 0.000000000 0.000000000 0.000000000 1.000000000\n");
	free(text);

	struct tum_entry *e;
	int n;
	assert_int_equal(tum_read(tmpdir_pathf("%s/ground_truth.txt", dir), &e, &n, err, sizeof(err)), 0);
	assert_int_equal(n, 3);
	assert_true(fabs(e[1].pose.t[0] + 1.0) < 1e-9);
	free(e);
}

static void test_no_ground_truth_without_all_truth(void **state)
{
	const char *dir = *state;
	struct tm_intrinsics intr;
	tm_intrinsics_sr4000(&intr);
	char err[512];
	struct scan_writer *w = scan_writer_create(dir, &intr, 2, false, err, sizeof(err));
	struct tm_frame *f = make_frame(0, false);
	f->has_truth = true;
	geom_pose_identity(&f->truth);
	assert_int_equal(scan_writer_add_frame(w, f, err, sizeof(err)), 0);
	f->index = 1;
	f->has_truth = false;
	assert_int_equal(scan_writer_add_frame(w, f, err, sizeof(err)), 0);
	assert_int_equal(scan_writer_finish(w, true, err, sizeof(err)), 0);
	assert_false(file_exists(tmpdir_pathf("%s/ground_truth.txt", dir)));
	int n;
	assert_true(scan_complete(dir, &n));
	scan_writer_free(w);
	tm_frame_free(f);
}

/* --- damaged frames ---------------------------------------------------------- */

static void expect_load_error(const char *dir, int i, const char *file, const char *why)
{
	char err[512] = "";
	struct scan *s = scan_open(dir, err, sizeof(err));
	if (!s)
		fail_msg("%s", err);
	struct tm_frame *in = tm_frame_new(W, H, true);
	int r = scan_load_frame(s, i, in, err, sizeof(err));
	assert_true(r < 0);
	char want[1024];
	snprintf(want, sizeof(want), "%s/%s: %s", dir, file, why);
	if (strncmp(err, want, strlen(want)) != 0)
		fail_msg("got \"%s\", expected \"%s...\"", err, want);
	tm_frame_free(in);
	scan_close(s);
}

static void test_truncated_png(void **state)
{
	const char *dir = *state;
	struct tm_frame *fr[3];
	write_scan3(dir, fr, true);
	char p[2048];
	snprintf(p, sizeof(p), "%s/frames/0000_depth.png", dir);
	struct stat st;
	assert_int_equal(stat(p, &st), 0);
	assert_int_equal(truncate(p, st.st_size / 2), 0);
	expect_load_error(dir, 0, "frames/0000_depth.png", "corrupt or truncated PNG data");
	assert_int_equal(truncate(p, 20), 0);
	expect_load_error(dir, 0, "frames/0000_depth.png", "truncated PNG (20 bytes");
	assert_int_equal(truncate(p, 0), 0);
	expect_load_error(dir, 0, "frames/0000_depth.png", "not a PNG file");
	/* missing file */
	assert_int_equal(unlink(tmpdir_pathf("%s/frames/0002_confidence.png", dir)), 0);
	expect_load_error(dir, 2, "frames/0002_confidence.png", "No such file or directory");
	/* larger than any frame could be (sparse, costs no disk) */
	assert_int_equal(truncate(tmpdir_pathf("%s/frames/0001_amplitude.png", dir), 17 << 20), 0);
	expect_load_error(dir, 1, "frames/0001_amplitude.png", "larger than 16 MB");
	free3(fr);
}

static void test_8bit_png(void **state)
{
	const char *dir = *state;
	struct tm_frame *fr[3];
	write_scan3(dir, fr, true);
	size_t len;
	unsigned char *png = make_png(W, H, 8, 0, &len);
	write_file(tmpdir_pathf("%s/frames/0001_amplitude.png", dir), png, len);
	free(png);
	expect_load_error(dir, 1, "frames/0001_amplitude.png", "8-bit, expected 16-bit");

	png = make_png(W, H, 16, 2, &len);
	write_file(tmpdir_pathf("%s/frames/0001_amplitude.png", dir), png, len);
	free(png);
	expect_load_error(dir, 1, "frames/0001_amplitude.png", "colour type 2 (RGB), expected 0 (grey)");
	free3(fr);
}

static void test_wrong_size_png(void **state)
{
	const char *dir = *state;
	struct tm_frame *fr[3];
	write_scan3(dir, fr, true);
	uint16_t px[100 * 100] = { 0 };
	void *png;
	size_t len;
	assert_int_equal(png16_encode(px, 100, 100, &png, &len), 0);
	write_file(tmpdir_pathf("%s/frames/0002_depth.png", dir), png, len);
	free(png);
	expect_load_error(dir, 2, "frames/0002_depth.png", "100x100, expected 176x144");
	free3(fr);
}

static void test_png16_direct(void **state)
{
	(void)state;
	uint16_t px[4 * 3], back[4 * 3];
	for (int i = 0; i < 12; i++)
		px[i] = (uint16_t)(i * 5000 + 1);
	void *png;
	size_t len;
	char err[256];
	assert_int_equal(png16_encode(px, 4, 3, &png, &len), 0);
	assert_int_equal(png16_decode(png, len, 4, 3, back, err, sizeof(err)), 0);
	assert_memory_equal(px, back, sizeof(px));
	assert_int_equal(png16_decode(png, len, 3, 4, back, err, sizeof(err)), -EINVAL);
	assert_string_equal(err, "4x3, expected 3x4");

	/* a corrupted IHDR: the CRC gives it away before any decoding */
	unsigned char *b = png;
	b[16 + 3] ^= 0x40; /* width */
	assert_int_equal(png16_decode(png, len, 4, 3, back, err, sizeof(err)), -EINVAL);
	assert_string_equal(err, "corrupt PNG: IHDR CRC mismatch");
	b[16 + 3] ^= 0x40;
	/* a flipped byte in the image data */
	b[len - 20] ^= 0xff;
	assert_int_equal(png16_decode(png, len, 4, 3, back, err, sizeof(err)), -EINVAL);
	b[len - 20] ^= 0xff;
	b[0] = 'X';
	assert_int_equal(png16_decode(png, len, 4, 3, back, err, sizeof(err)), -EINVAL);
	assert_string_equal(err, "not a PNG file (bad signature)");
	free(png);

	/* an absurd header is refused without a decoder allocating for it */
	size_t hl;
	unsigned char *huge = make_png(1, 1, 16, 0, &hl);
	be32put(huge + 16, 0x7fffffff);
	be32put(huge + 20, 0x7fffffff);
	be32put(huge + 29, (uint32_t)crc32(0L, huge + 12, 17));
	assert_int_equal(png16_decode(huge, hl, W, H, back, err, sizeof(err)), -EINVAL);
	assert_string_equal(err, "2147483647x2147483647, expected 176x144");
	free(huge);
	assert_int_equal(png16_encode(px, 0, 3, &png, &len), -EINVAL);
}

/* --- scan.json refused ------------------------------------------------------- */

static json_t *base_doc(void)
{
	json_t *root = json_pack(
		"{s:s, s:i, s:{s:i, s:i, s:f, s:f, s:f, s:f, s:[f,f,f,f,f]}, s:[{s:i, s:I, s:s, s:s, s:s, s:f},"
		" {s:i, s:I, s:s, s:s}, {s:i, s:I, s:s, s:s}], s:i, s:b}",
		"format", "tofmosaic-scan", "version", 1,
		"camera", "width", 176, "height", 144, "fx", 250.0, "fy", 250.0, "cx", 89.5, "cy", 71.5,
		"distortion", -0.85, 0.54, 0.0, 0.0, 0.0,
		"frames",
		"index", 0, "utime", (json_int_t)1700000000000000, "depth", "frames/0000_depth.png",
		"amplitude", "frames/0000_amplitude.png", "confidence", "frames/0000_confidence.png",
		"angle_deg", 0.0,
		"index", 1, "utime", (json_int_t)1700000000250000, "depth", "frames/0001_depth.png",
		"amplitude", "frames/0001_amplitude.png",
		"index", 2, "utime", (json_int_t)1700000000500000, "depth", "frames/0002_depth.png",
		"amplitude", "frames/0002_amplitude.png",
		"planned", 3, "complete", true);
	assert_non_null(root);
	return root;
}

static json_t *frame_of(json_t *root, size_t i)
{
	return json_array_get(json_object_get(root, "frames"), i);
}

static int parse_doc(json_t *root, char *err, size_t errlen)
{
	char *text = json_dumps(root, 0);
	assert_non_null(text);
	struct scan s;
	int r = scan_parse_json(text, strlen(text), "/scans/x", &s, err, errlen);
	if (r == 0)
		assert_int_equal(s.nframes, (int)json_array_size(json_object_get(root, "frames")));
	else
		assert_int_equal(s.nframes, 0);
	scan_free_contents(&s);
	free(text);
	json_decref(root);
	return r;
}

static void expect_refused(json_t *root, const char *want)
{
	char err[512] = "";
	int r = parse_doc(root, err, sizeof(err));
	if (r != -EINVAL || strcmp(err, want) != 0)
		fail_msg("got %d \"%s\", expected \"%s\"", r, err, want);
}

static void test_json_valid(void **state)
{
	(void)state;
	char err[512] = "";
	assert_int_equal(parse_doc(base_doc(), err, sizeof(err)), 0);
	/* unknown keys (a later turntable calibration) are ignored */
	json_t *d = base_doc();
	json_object_set_new(d, "turntable", json_pack("{s:[f,f,f], s:f}", "axis", 0.0, 1.0, 0.0, "lever", 0.03));
	json_object_set_new(frame_of(d, 1), "exposure_us", json_integer(3000));
	assert_int_equal(parse_doc(d, err, sizeof(err)), 0);
	/* integers where reals go, no "planned", a dotted but harmless name */
	d = base_doc();
	json_object_set_new(json_object_get(d, "camera"), "fx", json_integer(250));
	json_object_del(d, "planned");
	json_object_set_new(frame_of(d, 2), "depth", json_string("frames/a..b.png"));
	char *text = json_dumps(d, 0);
	struct scan s;
	assert_int_equal(scan_parse_json(text, strlen(text), "/scans/x", &s, err, sizeof(err)), 0);
	assert_true(s.intr.fx == 250.0);
	assert_int_equal(s.planned, 3);
	assert_true(s.frames[0].has_angle);
	assert_false(s.frames[1].has_angle);
	assert_string_equal(s.frames[1].confidence, "");
	assert_string_equal(s.frames[2].depth, "frames/a..b.png");
	assert_string_equal(s.dir, "/scans/x");
	assert_int_equal(s.processed, -1);   /* not said: an older box, an import */
	scan_free_contents(&s);
	free(text);
	json_decref(d);
	/* processed, and not, with why */
	d = base_doc();
	json_object_set_new(d, "processed", json_false());
	json_object_set_new(d, "processing_error", json_string("mosaic: no frame has a surface to show"));
	text = json_dumps(d, 0);
	assert_int_equal(scan_parse_json(text, strlen(text), "/scans/x", &s, err, sizeof(err)), 0);
	assert_int_equal(s.processed, 0);
	assert_string_equal(s.processing_error, "mosaic: no frame has a surface to show");
	scan_free_contents(&s);
	free(text);
	json_decref(d);
	d = base_doc();
	json_object_set_new(d, "processed", json_string("yes"));
	expect_refused(d, tmpdir_pathf("processed: expected a boolean, got a string"));
}

static void test_json_missing_keys(void **state)
{
	(void)state;
	const char *top[] = { "format", "version", "camera", "frames", "complete" };
	for (size_t i = 0; i < sizeof(top) / sizeof(top[0]); i++) {
		json_t *d = base_doc();
		json_object_del(d, top[i]);
		expect_refused(d, tmpdir_pathf("%s: missing", top[i]));
	}
	const char *cam[] = { "width", "height", "fx", "fy", "cx", "cy", "distortion" };
	for (size_t i = 0; i < sizeof(cam) / sizeof(cam[0]); i++) {
		json_t *d = base_doc();
		json_object_del(json_object_get(d, "camera"), cam[i]);
		expect_refused(d, tmpdir_pathf("camera.%s: missing", cam[i]));
	}
	const char *fr[] = { "index", "utime", "depth", "amplitude" };
	for (size_t i = 0; i < sizeof(fr) / sizeof(fr[0]); i++) {
		json_t *d = base_doc();
		json_object_del(frame_of(d, 1), fr[i]);
		expect_refused(d, tmpdir_pathf("frames[1].%s: missing", fr[i]));
	}
}

static void test_json_wrong_types(void **state)
{
	(void)state;
	json_t *d = base_doc();
	json_object_set_new(json_object_get(d, "camera"), "fx", json_string("250"));
	expect_refused(d, "camera.fx: expected a number, got a string");

	d = base_doc();
	json_object_set_new(d, "frames", json_object());
	expect_refused(d, "frames: expected an array, got an object");

	d = base_doc();
	json_object_set_new(frame_of(d, 0), "index", json_real(1.5));
	expect_refused(d, "frames[0].index: expected an integer, got a real");

	d = base_doc();
	json_object_set_new(d, "complete", json_integer(1));
	expect_refused(d, "complete: expected a boolean, got an integer");

	d = base_doc();
	json_array_set_new(json_object_get(d, "frames"), 2, json_integer(7));
	expect_refused(d, "frames[2]: expected an object, got an integer");

	d = base_doc();
	json_object_set_new(frame_of(d, 0), "angle_deg", json_null());
	expect_refused(d, "frames[0].angle_deg: expected a number, got null");

	d = base_doc();
	json_object_set_new(frame_of(d, 0), "confidence", json_false());
	expect_refused(d, "frames[0].confidence: expected a string, got a boolean");

	d = base_doc();
	json_object_set_new(d, "camera", json_array());
	expect_refused(d, "camera: expected an object, got an array");

	expect_refused(json_array(), "top level: expected an object, got an array");
}

static void test_json_bad_values(void **state)
{
	(void)state;
	json_t *d = base_doc();
	json_object_set_new(d, "format", json_string("tofmosaic-scam"));
	expect_refused(d, "format: \"tofmosaic-scam\", expected \"tofmosaic-scan\"");

	d = base_doc();
	json_object_set_new(d, "version", json_integer(2));
	json_object_del(d, "camera"); /* a newer format is reported as such */
	expect_refused(d, "version: 2 is not supported (this build reads version 1)");

	d = base_doc();
	json_object_set_new(json_object_get(d, "camera"), "width", json_integer(0));
	expect_refused(d, "camera.width: 0 out of range 1..4096");

	d = base_doc();
	json_object_set_new(json_object_get(d, "camera"), "height", json_integer(4097));
	expect_refused(d, "camera.height: 4097 out of range 1..4096");

	d = base_doc();
	json_object_set_new(json_object_get(d, "camera"), "fy", json_real(-250));
	expect_refused(d, "camera.fy: -250, expected a finite positive number");

	d = base_doc();
	json_object_set_new(json_object_get(d, "camera"), "fx", json_integer(0));
	expect_refused(d, "camera.fx: 0, expected a finite positive number");

	d = base_doc();
	json_array_remove(json_object_get(json_object_get(d, "camera"), "distortion"), 4);
	expect_refused(d, "camera.distortion: expected 5 numbers [k1, k2, p1, p2, k3], got 4");

	d = base_doc();
	json_array_set_new(json_object_get(json_object_get(d, "camera"), "distortion"), 1, json_string("x"));
	expect_refused(d, "camera.distortion[1]: expected a number, got a string");

	d = base_doc();
	json_object_set_new(frame_of(d, 1), "index", json_integer(-1));
	expect_refused(d, "frames[1].index: -1 out of range 0..2147483647");

	d = base_doc();
	json_object_set_new(d, "planned", json_integer(5000));
	expect_refused(d, "planned: 5000 out of range 0..4096");

	/* real overflow is the parser's to refuse */
	const char *inf = "{\"format\": \"tofmosaic-scan\", \"version\": 1, \"x\": 1e999}";
	struct scan s;
	char err[512];
	assert_int_equal(scan_parse_json(inf, strlen(inf), "d", &s, err, sizeof(err)), -EINVAL);
	assert_non_null(strstr(err, "not valid JSON: line 1"));
}

static void test_json_not_json(void **state)
{
	(void)state;
	struct scan s;
	char err[512];
	const char *t = "{\n  \"format\": \"tofmosaic-scan\",\n  \"version\": 1,\n  oops\n}";
	assert_int_equal(scan_parse_json(t, strlen(t), "d", &s, err, sizeof(err)), -EINVAL);
	assert_non_null(strstr(err, "not valid JSON: line 4, column"));
	assert_int_equal(scan_parse_json("", 0, "d", &s, err, sizeof(err)), -EINVAL);
	assert_non_null(strstr(err, "not valid JSON: line"));
	/* a NUL inside the text, and duplicate keys */
	assert_int_equal(scan_parse_json("{\"a\":\0 1}", 9, "d", &s, err, sizeof(err)), -EINVAL);
	t = "{\"format\": \"tofmosaic-scan\", \"format\": \"tofmosaic-scan\"}";
	assert_int_equal(scan_parse_json(t, strlen(t), "d", &s, err, sizeof(err)), -EINVAL);
	assert_non_null(strstr(err, "duplicate"));
	/* deep nesting */
	size_t depth = 100000;
	char *deep = malloc(2 * depth);
	memset(deep, '[', depth);
	memset(deep + depth, ']', depth);
	assert_int_equal(scan_parse_json(deep, 2 * depth, "d", &s, err, sizeof(err)), -EINVAL);
	free(deep);
	scan_free_contents(&s);
}

static void test_json_not_utf8(void **state)
{
	(void)state;
	struct scan s;
	char err[512];
	const char *t = "{\n  \"format\": \"tofmosaic-\xff\xfe\",\n  \"version\": 1\n}";
	assert_int_equal(scan_parse_json(t, strlen(t), "d", &s, err, sizeof(err)), -EINVAL);
	assert_non_null(strstr(err, "invalid UTF-8 at line 2"));
	/* an overlong encoding of '/' in a path */
	t = "{\"format\": \"tofmosaic-scan\", \"version\": 1, \"p\": \"..\xc0\xaf\"}";
	assert_int_equal(scan_parse_json(t, strlen(t), "d", &s, err, sizeof(err)), -EINVAL);
	assert_non_null(strstr(err, "invalid UTF-8"));
}

static void test_json_paths(void **state)
{
	(void)state;
	const struct { const char *path, *why; } bad[] = {
		{ "../x.png", "path leaves the scan directory (\"..\")" },
		{ "frames/../../x.png", "path leaves the scan directory (\"..\")" },
		{ "frames/..", "path leaves the scan directory (\"..\")" },
		{ "/etc/passwd", "absolute path, expected one relative to the scan directory" },
		{ "", "empty path" },
	};
	for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
		json_t *d = base_doc();
		json_object_set_new(frame_of(d, 1), "depth", json_string(bad[i].path));
		expect_refused(d, tmpdir_pathf("frames[1].depth: \"%s\": %s", bad[i].path, bad[i].why));
	}
	json_t *d = base_doc();
	json_object_set_new(frame_of(d, 0), "confidence", json_string("/etc/shadow"));
	expect_refused(d, "frames[0].confidence: \"/etc/shadow\": absolute path, expected one relative to the scan directory");

	char longp[300];
	memset(longp, 'a', sizeof(longp) - 1);
	longp[sizeof(longp) - 1] = '\0';
	d = base_doc();
	json_object_set_new(frame_of(d, 2), "amplitude", json_string(longp));
	expect_refused(d, "frames[2].amplitude: path longer than 255 bytes");
	/* 255 bytes fit */
	longp[255] = '\0';
	d = base_doc();
	json_object_set_new(frame_of(d, 2), "amplitude", json_string(longp));
	char err[512];
	assert_int_equal(parse_doc(d, err, sizeof(err)), 0);
}

static void test_json_duplicate_index(void **state)
{
	(void)state;
	json_t *d = base_doc();
	json_object_set_new(frame_of(d, 2), "index", json_integer(0));
	expect_refused(d, "frames[2].index: duplicate index 0 (also frames[0])");
}

static json_t *doc_with_frames(size_t n)
{
	json_t *d = base_doc();
	json_t *frames = json_array();
	for (size_t i = 0; i < n; i++)
		json_array_append_new(frames, json_pack("{s:i, s:i, s:s, s:s}", "index", (int)i, "utime", 0,
							"depth", "d.png", "amplitude", "a.png"));
	json_object_set_new(d, "frames", frames);
	json_object_set_new(d, "planned", json_integer(n > SCAN_MAX_FRAMES ? SCAN_MAX_FRAMES : (int)n));
	return d;
}

static void test_json_huge_frame_count(void **state)
{
	(void)state;
	char err[512];
	assert_int_equal(parse_doc(doc_with_frames(SCAN_MAX_FRAMES), err, sizeof(err)), 0);
	expect_refused(doc_with_frames(SCAN_MAX_FRAMES + 1), "frames: 4097 entries, at most 4096");
}

static void test_scan_open_errors(void **state)
{
	const char *dir = *state;
	char err[512];
	errno = 0;
	assert_null(scan_open(dir, err, sizeof(err)));
	assert_int_equal(errno, ENOENT);
	assert_string_equal(err, tmpdir_pathf("%s/scan.json: No such file or directory", dir));

	json_t *d = base_doc();
	json_object_del(frame_of(d, 1), "depth");
	assert_int_equal(json_dump_file(d, tmpdir_pathf("%s/scan.json", dir), JSON_INDENT(2)), 0);
	json_decref(d);
	errno = 0;
	assert_null(scan_open(dir, err, sizeof(err)));
	assert_int_equal(errno, EINVAL);
	assert_string_equal(err, tmpdir_pathf("%s/scan.json: frames[1].depth: missing", dir));

	write_file(tmpdir_pathf("%s/scan.json", dir), "{\"format\": \"tofmosaic-scan\"\n,,", 31);
	assert_null(scan_open(dir, err, sizeof(err)));
	assert_non_null(strstr(err, tmpdir_pathf("%s/scan.json: not valid JSON: line 2, column", dir)));

	/* scan.json that is a directory, or huge */
	assert_int_equal(unlink(tmpdir_pathf("%s/scan.json", dir)), 0);
	assert_int_equal(mkdir(tmpdir_pathf("%s/scan.json", dir), 0755), 0);
	assert_null(scan_open(dir, err, sizeof(err)));
	assert_int_equal(errno, EISDIR);
	assert_int_equal(rmdir(tmpdir_pathf("%s/scan.json", dir)), 0);
	write_file(tmpdir_pathf("%s/scan.json", dir), "{}", 2);
	assert_int_equal(truncate(tmpdir_pathf("%s/scan.json", dir), 17 << 20), 0);
	assert_null(scan_open(dir, err, sizeof(err)));
	assert_int_equal(errno, EFBIG);
	assert_string_equal(err, tmpdir_pathf("%s/scan.json: larger than 16 MB, refused as damaged", dir));
}

/* --- files ----------------------------------------------------------------- */

static void test_atomic_write(void **state)
{
	const char *dir = *state;
	char p[2048];
	snprintf(p, sizeof(p), "%s/f.txt", dir);
	assert_int_equal(store_write_atomic(p, "hello", 5, true), 0);
	assert_int_equal(count_tmp_in(dir), 0);
	size_t len;
	char *t = slurp(p, &len);
	assert_int_equal(len, 5);
	assert_string_equal(t, "hello");
	free(t);
	struct stat st;
	assert_int_equal(stat(p, &st), 0);
	assert_int_equal(st.st_mode & 0777, 0666 & ~0022);
	/* 0666 less the umask, as the unit's UMask=0027 means it */
	mode_t old = umask(0027);
	assert_int_equal(store_write_atomic(p, "hello", 5, false), 0);
	umask(old);
	assert_int_equal(stat(p, &st), 0);
	assert_int_equal(st.st_mode & 0777, 0640);
	/* replaces, and an empty file is a file */
	assert_int_equal(store_write_atomic(p, NULL, 0, false), 0);
	t = slurp(p, &len);
	assert_int_equal(len, 0);
	free(t);

	/* a directory that does not exist */
	assert_int_equal(store_write_atomic(tmpdir_pathf("%s/nodir/f.txt", dir), "x", 1, true), -ENOENT);
	assert_false(file_exists(tmpdir_pathf("%s/nodir", dir)));
	/* the target is a directory: rename fails, the temporary goes */
	assert_int_equal(mkdir(tmpdir_pathf("%s/sub", dir), 0755), 0);
	write_file(tmpdir_pathf("%s/sub/keep", dir), "k", 1);
	assert_true(store_write_atomic(tmpdir_pathf("%s/sub", dir), "x", 1, false) < 0);
	assert_int_equal(count_tmp_in(dir), 0);
}

/* Issue 14's symlink swap: after the claim, ROOT/ID replaced by a symlink
 * to a directory outside the root. The writer and the undo of a failed
 * start reach the directory claimed; the outside one is never touched. */
static void test_claim_survives_swap(void **state)
{
	const char *dir = *state;
	char root[1024], outside[1024], moved[1100], p[1200], err[512] = "";
	snprintf(root, sizeof(root), "%s/root/scans", dir);
	snprintf(outside, sizeof(outside), "%s/outside", dir);
	assert_int_equal(mkdir(outside, 0755), 0);
	write_file(tmpdir_pathf("%s/scan.json", outside), "precious", 8);

	struct scan_dir sd, sd2;
	const time_t when = 1766620800;   /* 2025-12-25 00:00:00 UTC */
	if (store_scan_claim(root, when, &sd, err, sizeof(err)) < 0)
		fail_msg("%s", err);
	assert_string_equal(sd.id, "20251225-000000");
	assert_string_equal(sd.path, tmpdir_pathf("%s/20251225-000000", root));
	/* the same second again: mkdir itself refuses the name, the next is taken */
	assert_int_equal(store_scan_claim(root, when, &sd2, err, sizeof(err)), 0);
	assert_string_equal(sd2.id, "20251225-000000-2");
	store_scan_unclaim(&sd2);
	assert_false(file_exists(sd2.path));

	snprintf(moved, sizeof(moved), "%s/moved", root);
	assert_int_equal(rename(sd.path, moved), 0);
	assert_int_equal(symlink(outside, sd.path), 0);
	struct tm_intrinsics intr;
	tm_intrinsics_sr4000(&intr);
	struct scan_writer *w = scan_writer_create(sd.at, &intr, 1, false, err, sizeof(err));
	if (!w)
		fail_msg("%s", err);
	scan_writer_free(w);
	snprintf(p, sizeof(p), "%s/scan.json", moved);
	assert_true(file_exists(p));
	snprintf(p, sizeof(p), "%s/frames", moved);
	assert_true(file_exists(p));
	store_scan_unclaim(&sd);
	size_t len = 0;
	char *t = slurp(tmpdir_pathf("%s/scan.json", outside), &len);
	assert_int_equal(len, 8);
	assert_memory_equal(t, "precious", 8);
	free(t);
	assert_false(file_exists(tmpdir_pathf("%s/frames", outside)));
	/* the claimed directory emptied; the symlink, not ours, left alone */
	snprintf(p, sizeof(p), "%s/scan.json", moved);
	assert_false(file_exists(p));
	struct stat st;
	assert_int_equal(lstat(sd.path, &st), 0);
	assert_true(S_ISLNK(st.st_mode));
	assert_int_equal(sd.fd, -1);

	/* a writer on a path (tofmosaic import's): the swap after it was made
	 * redirects nothing either */
	char plain[1100], moved2[1100];
	snprintf(plain, sizeof(plain), "%s/plain", root);
	snprintf(moved2, sizeof(moved2), "%s/moved2", root);
	w = scan_writer_create(plain, &intr, 1, false, err, sizeof(err));
	if (!w)
		fail_msg("%s", err);
	assert_int_equal(rename(plain, moved2), 0);
	assert_int_equal(symlink(outside, plain), 0);
	assert_int_equal(scan_writer_finish(w, false, err, sizeof(err)), 0);
	scan_writer_free(w);
	snprintf(p, sizeof(p), "%s/scan.json", moved2);
	assert_true(file_exists(p));
	t = slurp(tmpdir_pathf("%s/scan.json", outside), &len);
	assert_memory_equal(t, "precious", 8);
	free(t);
}

static void test_atomic_write_full(void **state)
{
	/* a write that fails as on a full disk (fsize_limit): the error must
	 * come through and the old file must stay whole */
	const char *dir = *state;
	char p[2048];
	snprintf(p, sizeof(p), "%s/big.bin", dir);
	assert_int_equal(store_write_atomic(p, "old", 3, false), 0);
	size_t n = 1 << 20;
	char *data = calloc(1, n);
	fsize_limit();
	int r = store_write_atomic(p, data, n, true);
	fsize_unlimit();
	free(data);
	assert_int_equal(r, -EFBIG);
	assert_int_equal(count_tmp_in(dir), 0);
	size_t len;
	char *t = slurp(p, &len);
	assert_string_equal(t, "old");
	free(t);
}

static void test_read_file(void **state)
{
	const char *dir = *state;
	char p[2048];
	snprintf(p, sizeof(p), "%s/r.bin", dir);
	write_file(p, "ab\0cd", 5);
	char *buf;
	size_t len;
	assert_int_equal(store_read_file(p, 5, &buf, &len), 0);
	assert_int_equal(len, 5);
	assert_memory_equal(buf, "ab\0cd", 6); /* NUL-terminated too */
	free(buf);
	assert_int_equal(store_read_file(p, 4, &buf, &len), -EFBIG);
	assert_null(buf);
	assert_int_equal(store_read_file(tmpdir_pathf("%s/none", dir), 4, &buf, &len), -ENOENT);
	assert_int_equal(store_read_file(dir, 4, &buf, &len), -EISDIR);
	assert_int_equal(mkfifo(tmpdir_pathf("%s/fifo", dir), 0600), 0);
	assert_int_equal(store_read_file(tmpdir_pathf("%s/fifo", dir), 4, &buf, &len), -EINVAL);
}

static void test_clean_temporaries(void **state)
{
	const char *dir = *state;
	assert_int_equal(mkdir(tmpdir_pathf("%s/frames", dir), 0755), 0);
	write_file(tmpdir_pathf("%s/scan.json.tmp-Ab12Cd", dir), "x", 1);
	write_file(tmpdir_pathf("%s/scan.json", dir), "x", 1);
	write_file(tmpdir_pathf("%s/frames/0003_depth.png.tmp-zzzzzz", dir), "x", 1);
	write_file(tmpdir_pathf("%s/frames/0003_depth.png", dir), "x", 1);
	assert_int_equal(mkdir(tmpdir_pathf("%s/frames/odd.tmp-dir", dir), 0755), 0);
	assert_int_equal(store_clean_temporaries(dir), 2);
	assert_true(file_exists(tmpdir_pathf("%s/scan.json", dir)));
	assert_true(file_exists(tmpdir_pathf("%s/frames/0003_depth.png", dir)));
	assert_true(file_exists(tmpdir_pathf("%s/frames/odd.tmp-dir", dir)));
	assert_false(file_exists(tmpdir_pathf("%s/scan.json.tmp-Ab12Cd", dir)));
	assert_int_equal(store_clean_temporaries(dir), 0);
	assert_int_equal(store_clean_temporaries(tmpdir_pathf("%s/none", dir)), -ENOENT);
	/* no frames/ is fine; only mkstemp's NAME.tmp-XXXXXX is ours */
	assert_int_equal(mkdir(tmpdir_pathf("%s/bare", dir), 0755), 0);
	write_file(tmpdir_pathf("%s/bare/notes.tmp-1", dir), "x", 1);
	write_file(tmpdir_pathf("%s/bare/poses.txt.tmp-Q1w2E3", dir), "x", 1);
	assert_int_equal(store_clean_temporaries(tmpdir_pathf("%s/bare", dir)), 1);
	assert_true(file_exists(tmpdir_pathf("%s/bare/notes.tmp-1", dir)));
	/* a mosaic/ that is a symlink is not followed */
	assert_int_equal(mkdir(tmpdir_pathf("%s/shared", dir), 0755), 0);
	write_file(tmpdir_pathf("%s/shared/other.png.tmp-aaaaaa", dir), "x", 1);
	assert_int_equal(symlink(tmpdir_pathf("%s/shared", dir), tmpdir_pathf("%s/bare/mosaic", dir)), 0);
	assert_int_equal(store_clean_temporaries(tmpdir_pathf("%s/bare", dir)), 0);
	assert_true(file_exists(tmpdir_pathf("%s/shared/other.png.tmp-aaaaaa", dir)));
}

/* --- TUM ------------------------------------------------------------------- */

static void test_tum_round_trip(void **state)
{
	const char *dir = *state;
	char p[2048];
	snprintf(p, sizeof(p), "%s/poses.txt", dir);
	struct tum_entry e[3];
	for (int i = 0; i < 3; i++) {
		e[i].timestamp = 1700000000.25 + i;
		e[i].pose.t[0] = 0.123456789 * i;
		e[i].pose.t[1] = -1.5;
		e[i].pose.t[2] = 2e-3;
		rot_y(10.0 * i, e[i].pose.q);
	}
	assert_int_equal(tum_write(p, e, 3, true), 0);
	struct tum_entry *back;
	int n;
	char err[512];
	assert_int_equal(tum_read(p, &back, &n, err, sizeof(err)), 0);
	assert_int_equal(n, 3);
	for (int i = 0; i < 3; i++) {
		assert_true(fabs(back[i].timestamp - e[i].timestamp) < 1e-6);
		for (int k = 0; k < 3; k++)
			assert_true(fabs(back[i].pose.t[k] - e[i].pose.t[k]) < 1e-9);
		for (int k = 0; k < 4; k++)
			assert_true(fabs(back[i].pose.q[k] - e[i].pose.q[k]) < 1e-8);
	}
	free(back);
	/* nothing to write is an empty trajectory */
	assert_int_equal(tum_write(p, NULL, 0, false), 0);
	assert_int_equal(tum_read(p, &back, &n, err, sizeof(err)), 0);
	assert_int_equal(n, 0);
	assert_null(back);
	e[1].pose.t[1] = NAN;
	assert_int_equal(tum_write(p, e, 3, false), -EINVAL);
}

static void expect_tum_error(const char *dir, const char *text, const char *want_suffix)
{
	char p[2048];
	snprintf(p, sizeof(p), "%s/bad.txt", dir);
	write_file(p, text, strlen(text));
	struct tum_entry *e = (struct tum_entry *)1;
	int n = -1;
	char err[512] = "";
	assert_int_equal(tum_read(p, &e, &n, err, sizeof(err)), -EINVAL);
	assert_null(e);
	assert_int_equal(n, 0);
	char want[4096];
	snprintf(want, sizeof(want), "%s:%s", p, want_suffix);
	if (strcmp(err, want) != 0)
		fail_msg("got \"%s\", expected \"%s\"", err, want);
}

static void test_tum_bad_lines(void **state)
{
	const char *dir = *state;
	const char *good = "# header\n\n  \t\n1.0 0 0 0 0 0 0 1\r\n";
	char buf[512];
	char p[2048];
	snprintf(p, sizeof(p), "%s/ok.txt", dir);
	write_file(p, good, strlen(good));
	struct tum_entry *e;
	int n;
	char err[512];
	assert_int_equal(tum_read(p, &e, &n, err, sizeof(err)), 0);
	assert_int_equal(n, 1);
	free(e);

	snprintf(buf, sizeof(buf), "%s2.0 0 0 0 0 0 1\n", good);
	expect_tum_error(dir, buf, "5: expected 8 fields (timestamp tx ty tz qx qy qz qw), got 7");
	snprintf(buf, sizeof(buf), "%s2.0 0 0 0 0 0 0 1 9\n", good);
	expect_tum_error(dir, buf, "5: expected 8 fields (timestamp tx ty tz qx qy qz qw), got more than 8");
	snprintf(buf, sizeof(buf), "%s2.0 0 abc 0 0 0 0 1\n", good);
	expect_tum_error(dir, buf, "5: ty: \"abc\" is not a number");
	snprintf(buf, sizeof(buf), "%s2.0 0 0 1.5x 0 0 0 1\n", good);
	expect_tum_error(dir, buf, "5: tz: \"1.5x\" is not a number");
	snprintf(buf, sizeof(buf), "%s# c\n2.0 nan 0 0 0 0 0 1\n", good);
	expect_tum_error(dir, buf, "6: tx: \"nan\" is not a finite number");
	snprintf(buf, sizeof(buf), "%s2.0 0 0 0 0 0 0 1e999\n", good);
	expect_tum_error(dir, buf, "5: qw: \"1e999\" is not a finite number");
	snprintf(buf, sizeof(buf), "%s2.0 0 0 0 0 0 0 0.5\n", good);
	expect_tum_error(dir, buf, "5: quaternion (qx qy qz qw) has norm 0.5, expected 1");
	snprintf(buf, sizeof(buf), "%s2.0 0 0 0 0 0 0 0\n", good);
	expect_tum_error(dir, buf, "5: quaternion (qx qy qz qw) has norm 0, expected 1");

	/* within 1e-3 of unit length is taken and renormalised */
	snprintf(p, sizeof(p), "%s/near.txt", dir);
	write_file(p, "3 0 0 0 0 0 0 1.0009\n", 21);
	assert_int_equal(tum_read(p, &e, &n, err, sizeof(err)), 0);
	assert_true(e[0].pose.q[3] == 1.0);
	free(e);

	assert_int_equal(tum_read(tmpdir_pathf("%s/none.txt", dir), &e, &n, err, sizeof(err)), -ENOENT);
	assert_string_equal(err, tmpdir_pathf("%s/none.txt: No such file or directory", dir));
}

/* --- the scan's own LCM log ------------------------------------------------ */

static void test_scan_log_round_trip(void **state)
{
	const char *dir = *state;
	char err[512] = "";
	struct scan_log *l = scan_log_open(dir, true, err, sizeof(err));
	assert_non_null(l);
	static const char *const ch[] = { "TOF_STATUS", "TOF_FRAME", "TOF_STATUS" };
	uint8_t data[3][300];
	for (int i = 0; i < 3; i++) {
		memset(data[i], 'a' + i, sizeof(data[i]));
		assert_int_equal(scan_log_write(l, ch[i], 1000 + i, data[i], sizeof(data[i]) - (size_t)i, err,
						sizeof(err)), 0);
	}
	/* under its temporary name until the scan closes */
	assert_int_equal(count_tmp_in(dir), 1);
	assert_false(file_exists(tmpdir_pathf("%s/" SCAN_LOG_NAME, dir)));
	struct scan_log_stats st;
	scan_log_get_stats(l, &st);
	assert_int_equal(st.events, 3);
	assert_int_equal(scan_log_close(l, true, err, sizeof(err)), 0);
	assert_int_equal(count_tmp_in(dir), 0);

	/* liblcm reads it back as written */
	lcm_eventlog_t *el = lcm_eventlog_create(tmpdir_pathf("%s/" SCAN_LOG_NAME, dir), "r");
	assert_non_null(el);
	for (int i = 0; i < 3; i++) {
		lcm_eventlog_event_t *ev = lcm_eventlog_read_next_event(el);
		assert_non_null(ev);
		assert_int_equal(ev->eventnum, i);
		assert_int_equal(ev->timestamp, 1000 + i);
		assert_string_equal(ev->channel, ch[i]);
		assert_int_equal(ev->datalen, sizeof(data[i]) - (size_t)i);
		assert_memory_equal(ev->data, data[i], ev->datalen);
		lcm_eventlog_free_event(ev);
	}
	assert_null(lcm_eventlog_read_next_event(el));
	lcm_eventlog_destroy(el);
}

static void test_scan_log_write_fails(void **state)
{
	/* a file size limit fails the write as a full disk does (EFBIG for
	 * ENOSPC): the error is the write's, the later ones repeat it, and
	 * nothing is left behind */
	const char *dir = *state;
	char err[512] = "";
	struct scan_log *l = scan_log_open(dir, true, err, sizeof(err));
	assert_non_null(l);
	assert_int_equal(scan_log_write(l, "TOF_STATUS", 1, "x", 1, err, sizeof(err)), 0);
	size_t n = 1 << 20;
	char *big = calloc(1, n);
	fsize_limit();
	int r = scan_log_write(l, "TOF_FRAME", 2, big, n, err, sizeof(err));
	fsize_unlimit();
	free(big);
	assert_int_equal(r, -EFBIG);
	assert_non_null(strstr(err, SCAN_LOG_NAME ": File too large"));
	err[0] = '\0';
	assert_int_equal(scan_log_write(l, "TOF_STATUS", 3, "y", 1, err, sizeof(err)), -EFBIG);
	assert_non_null(strstr(err, SCAN_LOG_NAME));
	assert_int_equal(scan_log_close(l, true, err, sizeof(err)), -EFBIG);
	assert_int_equal(count_tmp_in(dir), 0);
	assert_false(file_exists(tmpdir_pathf("%s/" SCAN_LOG_NAME, dir)));

	/* dropped on purpose: gone too */
	l = scan_log_open(dir, false, err, sizeof(err));
	assert_non_null(l);
	assert_int_equal(scan_log_write(l, "TOF_STATUS", 1, "x", 1, err, sizeof(err)), 0);
	assert_int_equal(scan_log_close(l, false, err, sizeof(err)), 0);
	assert_int_equal(count_tmp_in(dir), 0);
	assert_false(file_exists(tmpdir_pathf("%s/" SCAN_LOG_NAME, dir)));
	assert_null(scan_log_open(tmpdir_pathf("%s/missing", dir), false, err, sizeof(err)));
	assert_non_null(strstr(err, "missing/" SCAN_LOG_NAME));
}

/* --- retention ------------------------------------------------------------- */

struct pruned {
	int n;
	char names[16][64];
	bool complete[16];
	enum store_pruned why[16];
};

static void on_pruned(const char *name, bool complete, enum store_pruned why, int rc, void *ud)
{
	struct pruned *p = ud;
	assert_int_equal(rc, 0);
	assert_true(p->n < 16);
	snprintf(p->names[p->n], sizeof(p->names[0]), "%s", name);
	p->complete[p->n] = complete;
	p->why[p->n++] = why;
}

/* A scan in root/name whose scan.json was last written age seconds ago. */
static void aged_scan(const char *root, const char *name, bool complete, int age)
{
	struct tm_frame *fr[3];
	char d[2048];
	snprintf(d, sizeof(d), "%s/%s", root, name);
	write_scan3(d, fr, complete);
	free3(fr);
	struct timespec ts[2] = { { .tv_sec = time(NULL) - age }, { .tv_sec = time(NULL) - age } };
	assert_int_equal(utimensat(AT_FDCWD, tmpdir_pathf("%s/scan.json", d), ts, 0), 0);
}

/* What is not a scan: never touched, whatever the retention asks. */
static void not_scans(const char *root)
{
	assert_int_equal(mkdir(tmpdir_pathf("%s/notes", root), 0755), 0);
	write_file(tmpdir_pathf("%s/notes/readme.txt", root), "mine", 4);
	assert_int_equal(mkdir(tmpdir_pathf("%s/other", root), 0755), 0);
	write_file(tmpdir_pathf("%s/other/scan.json", root), "{\"format\": \"else\"}", 18);
	/* a scan outside root reached through a symlink inside it */
	aged_scan(root, "../outside", true, 5000);
	assert_int_equal(symlink(tmpdir_pathf("%s/../outside", root), tmpdir_pathf("%s/link", root)), 0);
	write_file(tmpdir_pathf("%s/file.json", root), "{}", 2);
}

static void check_not_scans(const char *root)
{
	assert_true(file_exists(tmpdir_pathf("%s/notes/readme.txt", root)));
	assert_true(file_exists(tmpdir_pathf("%s/other/scan.json", root)));
	assert_true(file_exists(tmpdir_pathf("%s/link/scan.json", root)));
	assert_true(file_exists(tmpdir_pathf("%s/file.json", root)));
}

/* A scan another process is writing (store_scan_hold): recovery and
 * retention leave it and its temporaries alone, and take it once free. */
static void on_recovered_count(const char *name, bool complete, int removed, void *ud)
{
	(void)name;
	(void)complete;
	int *v = ud;
	if (removed == -EBUSY)
		v[0]++;
	else if (removed > 0)
		v[1] += removed;
}

static void test_held_scan_left_alone(void **state)
{
	char root[2048], d[2100];
	snprintf(root, sizeof(root), "%s/scans", (const char *)*state);
	assert_int_equal(mkdir(root, 0755), 0);
	struct tm_frame *fr[3];
	snprintf(d, sizeof(d), "%s/live", root);
	write_scan3(d, fr, false);
	free3(fr);
	write_file(tmpdir_pathf("%s/bus.lcmlog.tmp-Zx9Yw8", d), "x", 1);
	int hold = store_scan_hold(d);
	assert_true(hold >= 0);
	int seen[2] = { 0, 0 };
	assert_int_equal(store_recover(root, on_recovered_count, seen), 0);
	assert_int_equal(seen[0], 1);
	assert_true(file_exists(tmpdir_pathf("%s/bus.lcmlog.tmp-Zx9Yw8", d)));
	/* a second holder shares; retention keeps it too */
	int hold2 = store_scan_hold(d);
	assert_true(hold2 >= 0);
	struct store_retention rp = { .keep_scans = 1 };
	char err[256];
	aged_scan(root, "newer", true, 0);
	struct timespec ts[2] = { { .tv_sec = time(NULL) - 500 }, { .tv_sec = time(NULL) - 500 } };
	assert_int_equal(utimensat(AT_FDCWD, tmpdir_pathf("%s/scan.json", d), ts, 0), 0);
	assert_int_equal(store_prune(root, &rp, NULL, NULL, err, sizeof(err)), 0);
	assert_true(file_exists(tmpdir_pathf("%s/scan.json", d)));
	store_scan_release(hold2);
	store_scan_release(hold);
	seen[0] = seen[1] = 0;
	assert_int_equal(store_recover(root, on_recovered_count, seen), 0);
	assert_int_equal(seen[0], 0);
	assert_int_equal(seen[1], 1);
	assert_false(file_exists(tmpdir_pathf("%s/bus.lcmlog.tmp-Zx9Yw8", d)));
	assert_int_equal(store_prune(root, &rp, NULL, NULL, err, sizeof(err)), 0);
	assert_false(file_exists(tmpdir_pathf("%s/scan.json", d)));
	assert_true(file_exists(tmpdir_pathf("%s/newer/scan.json", root)));
}

static void test_prune_count(void **state)
{
	char root[2048];
	snprintf(root, sizeof(root), "%s/scans", (const char *)*state);
	assert_int_equal(mkdir(root, 0755), 0);
	aged_scan(root, "a", true, 400);
	aged_scan(root, "b", false, 300);   /* incomplete: counts like any */
	aged_scan(root, "c", true, 500);    /* the oldest, whatever its name */
	aged_scan(root, "d", true, 100);
	not_scans(root);
	/* a removal a power cut interrupted is finished */
	assert_int_equal(mkdir(tmpdir_pathf("%s/.tofmosaic-removing-x", root), 0755), 0);
	write_file(tmpdir_pathf("%s/.tofmosaic-removing-x/f", root), "x", 1);
	/* symlinks inside a scan being removed are unlinked, never followed
	 * (the walk goes by descriptor: check_not_scans finds notes/ whole) */
	assert_int_equal(mkdir(tmpdir_pathf("%s/.tofmosaic-removing-x/sub", root), 0755), 0);
	assert_int_equal(symlink(tmpdir_pathf("%s/notes", root), tmpdir_pathf("%s/.tofmosaic-removing-x/sub/n", root)), 0);
	assert_int_equal(symlink(tmpdir_pathf("%s/notes", root), tmpdir_pathf("%s/c/frames-link", root)), 0);

	struct pruned p = { 0 };
	char err[512] = "";
	struct store_retention rp = { .keep_scans = 0 };
	assert_int_equal(store_prune(root, &rp, on_pruned, &p, err, sizeof(err)), 0);
	assert_int_equal(p.n, 0);   /* 0: keep all */

	rp.keep_scans = 2;
	assert_int_equal(store_prune(root, &rp, on_pruned, &p, err, sizeof(err)), 0);
	assert_int_equal(p.n, 2);
	assert_string_equal(p.names[0], "c");
	assert_string_equal(p.names[1], "a");
	assert_true(p.complete[0] && p.why[0] == STORE_PRUNED_COUNT);
	assert_false(file_exists(tmpdir_pathf("%s/c", root)));
	assert_false(file_exists(tmpdir_pathf("%s/a", root)));
	assert_true(file_exists(tmpdir_pathf("%s/b/scan.json", root)));
	assert_false(file_exists(tmpdir_pathf("%s/.tofmosaic-removing-x", root)));
	check_not_scans(root);

	/* the protected one (the scan just closed) is among the kept, even
	 * when it is the oldest */
	p.n = 0;
	rp.keep_scans = 1;
	rp.protect = "b";
	assert_int_equal(store_prune(root, &rp, on_pruned, &p, err, sizeof(err)), 0);
	assert_int_equal(p.n, 1);
	assert_string_equal(p.names[0], "d");
	assert_true(file_exists(tmpdir_pathf("%s/b/scan.json", root)));
	check_not_scans(root);
}

static void test_prune_space(void **state)
{
	char root[2048];
	snprintf(root, sizeof(root), "%s/scans", (const char *)*state);
	assert_int_equal(mkdir(root, 0755), 0);
	aged_scan(root, "old", true, 300);
	aged_scan(root, "mid", false, 200);
	aged_scan(root, "new", true, 100);
	not_scans(root);
	struct pruned p = { 0 };
	char err[512] = "";
	/* room enough already: nothing goes */
	struct store_retention rp = { .min_free_bytes = 1 };
	assert_int_equal(store_prune(root, &rp, on_pruned, &p, err, sizeof(err)), 0);
	assert_int_equal(p.n, 0);
	/* more room than any disk has: every scan but the protected goes, oldest
	 * first, and it still says no */
	rp.min_free_bytes = UINT64_MAX / 2;
	rp.protect = "new";
	assert_int_equal(store_prune(root, &rp, on_pruned, &p, err, sizeof(err)), -ENOSPC);
	assert_int_equal(p.n, 2);
	assert_string_equal(p.names[0], "old");
	assert_string_equal(p.names[1], "mid");
	assert_false(p.complete[1]);
	assert_true(p.why[0] == STORE_PRUNED_SPACE);
	assert_non_null(strstr(err, "MB free, [store] min_free_mb = "));
	assert_true(file_exists(tmpdir_pathf("%s/new/scan.json", root)));
	check_not_scans(root);
	uint64_t b;
	assert_int_equal(store_free_bytes(root, &b), 0);
	assert_true(b > 0);
	assert_int_equal(store_prune(tmpdir_pathf("%s/none", root), &rp, NULL, NULL, err, sizeof(err)), -ENOENT);
	assert_non_null(strstr(err, "/none: free space unknown"));
	rp.min_free_bytes = 0;
	rp.keep_scans = 1;
	assert_int_equal(store_prune(tmpdir_pathf("%s/none", root), &rp, NULL, NULL, err, sizeof(err)), -ENOENT);
	assert_non_null(strstr(err, "/none: cannot list the scans"));
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test_setup_teardown(test_round_trip, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_json_layout, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_complete_flag, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_writer_refuses, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_ground_truth, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_no_ground_truth_without_all_truth, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_truncated_png, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_8bit_png, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_wrong_size_png, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test(test_png16_direct),
		cmocka_unit_test(test_json_valid),
		cmocka_unit_test(test_json_missing_keys),
		cmocka_unit_test(test_json_wrong_types),
		cmocka_unit_test(test_json_bad_values),
		cmocka_unit_test(test_json_not_json),
		cmocka_unit_test(test_json_not_utf8),
		cmocka_unit_test(test_json_paths),
		cmocka_unit_test(test_json_duplicate_index),
		cmocka_unit_test(test_json_huge_frame_count),
		cmocka_unit_test_setup_teardown(test_scan_open_errors, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_atomic_write, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_claim_survives_swap, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_atomic_write_full, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_read_file, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_clean_temporaries, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_tum_round_trip, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_tum_bad_lines, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_scan_log_round_trip, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_scan_log_write_fails, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_prune_count, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_prune_space, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_held_scan_left_alone, tmpdir_setup, tmpdir_teardown),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

/* test_import.c - real SR4000 recordings: the bdat and mesa-dat parsers
 * (src/store/import_sr4000.c), the camera fit on their rays
 * (src/vision/intrinsics.cpp) and `tofmosaic import` (src/cli/import.c,
 * included here to reach it in-process).
 *
 * The synthetic frames are a known lens looking at a known scene, written in
 * each format by this file. The real recordings are read from
 * ../shared/data/sr4000/ relative to the project root (tests run there);
 * without that folder their test says so and passes. */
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

#include "cli/import.c"

#include "tofmosaic/common/frame.h"
#include "tofmosaic/store/import.h"
#include "tofmosaic/store/store.h"
#include "tofmosaic/vision/vision.h"

#define W IMP_WIDTH
#define H IMP_HEIGHT
#define N IMP_PIXELS
#define REAL_DATA "../shared/data/sr4000"

/* --- a synthetic recording -------------------------------------------------- */

/* The lens the synthetic rays come from: not the defaults anywhere. */
static const struct tm_intrinsics lens = {
	W, H, 248.0, 249.0, 90.2, 70.8, { -0.86, 0.52, 0.001, -0.0005, 0.1 },
};

/* As a file holds it: the camera's own axes (x, y positive at column 0 and
 * row 0), metres. */
struct synth {
	float z[N], x[N], y[N];
	double amp[N], conf[N]; /* what the text format prints (may be out of range) */
	uint16_t amp16[N], conf16[N];
};

/* Pixels with something an importer must refuse or keep as it is. */
enum {
	PX_ZERO = W * 10 + 3, PX_NEG, PX_NAN, PX_WRAPPED, PX_FAR, PX_EDGE_FAR, PX_EDGE_NEAR, PX_NAN_RAY,
	PX_SAT = W * 30 + 7, PX_AMP_HUGE, PX_AMP_NEG, PX_AMP_FRAC, PX_CONF_HUGE,
};

static void undistort(const struct tm_intrinsics *in, double u, double v, double *x, double *y)
{
	double xd = (u - in->cx) / in->fx, yd = (v - in->cy) / in->fy, X = xd, Y = yd;
	const double *d = in->dist;
	for (int it = 0; it < 200; it++) {
		double r2 = X * X + Y * Y, k = 1 + d[0] * r2 + d[1] * r2 * r2 + d[4] * r2 * r2 * r2;
		double dx = 2 * d[2] * X * Y + d[3] * (r2 + 2 * X * X), dy = d[2] * (r2 + 2 * Y * Y) + 2 * d[3] * X * Y;
		X = (xd - dx) / k;
		Y = (yd - dy) / k;
	}
	*x = X;
	*y = Y;
}

static void make_synth(struct synth *s, int seed)
{
	for (int v = 0; v < H; v++) {
		for (int u = 0; u < W; u++) {
			size_t i = (size_t)v * W + u;
			double X, Y;
			undistort(&lens, u, v, &X, &Y);
			double z = 1.2 + 0.004 * u + 0.01 * v + 0.05 * sin(0.2 * u + seed) * cos(0.15 * v);
			s->z[i] = (float)z;
			s->x[i] = (float)(-X * z);
			s->y[i] = (float)(-Y * z);
			s->amp16[i] = (uint16_t)((u * 131 + v * 17 + seed * 1000) % 20000 + 50);
			s->conf16[i] = (uint16_t)((u * 977 + v * 313 + seed) % 65536);
			s->amp[i] = s->amp16[i];
			s->conf[i] = s->conf16[i];
		}
	}
	s->z[PX_ZERO] = 0.0f;
	s->z[PX_NEG] = -0.25f;
	s->z[PX_NAN] = NAN;
	s->z[PX_WRAPPED] = 0.0123f;  /* a far wall, wrapped past 5 m at 30 MHz */
	s->z[PX_FAR] = 70.0f;        /* beyond 16 bits of mm */
	s->z[PX_EDGE_FAR] = 65.535f; /* the last representable mm */
	s->z[PX_EDGE_NEAR] = 0.1f;
	s->x[PX_NAN_RAY] = NAN;      /* no ray, but a depth */
	s->amp16[PX_SAT] = 0x8000 | 1234;
	s->amp[PX_SAT] = s->amp16[PX_SAT];
	s->amp[PX_AMP_HUGE] = 70000; /* text only: beyond 16 bits */
	s->amp[PX_AMP_NEG] = -5;
	s->amp[PX_AMP_FRAC] = 12.6;
	s->conf[PX_CONF_HUGE] = 1e6;
}

/* The depth the importer must make of a z that reads back as zr. */
static uint16_t want_depth(double zr)
{
	if (!isfinite(zr) || zr < 0.1 || round(zr * 1000) > 65535)
		return 0;
	return (uint16_t)round(zr * 1000);
}

static void put_le32(FILE *f, float v)
{
	uint32_t u;
	memcpy(&u, &v, 4);
	unsigned char b[4] = { (unsigned char)u, (unsigned char)(u >> 8), (unsigned char)(u >> 16),
			       (unsigned char)(u >> 24) };
	assert_int_equal(fwrite(b, 1, 4, f), 4);
}

static void put_le16(FILE *f, uint16_t v)
{
	unsigned char b[2] = { (unsigned char)v, (unsigned char)(v >> 8) };
	assert_int_equal(fwrite(b, 1, 2, f), 2);
}

static void write_bdat(const char *path, const struct synth *s)
{
	FILE *f = fopen(path, "wb");
	assert_non_null(f);
	for (size_t i = 0; i < N; i++)
		put_le32(f, s->z[i]);
	for (size_t i = 0; i < N; i++)
		put_le32(f, s->x[i]);
	for (size_t i = 0; i < N; i++)
		put_le32(f, s->y[i]);
	for (size_t i = 0; i < N; i++)
		put_le16(f, s->amp16[i]);
	for (size_t i = 0; i < N; i++)
		put_le16(f, s->conf16[i]);
	assert_int_equal(fclose(f), 0);
}

/* Metres as MESA prints them: 4 decimals ("nan" for NaN). */
static void fmt_m(char *buf, size_t n, double v)
{
	if (isnan(v))
		snprintf(buf, n, "nan");
	else
		snprintf(buf, n, "%.4f", v);
}

static double read_back_m(double v)
{
	char b[64];
	fmt_m(b, sizeof(b), v);
	return strtod(b, NULL);
}

static void write_section(FILE *f, const char *title, const float *fv, const double *dv, const char *eol)
{
	fprintf(f, "%% %s%s", title, eol);
	for (int v = 0; v < H; v++) {
		for (int u = 0; u < W; u++) {
			size_t i = (size_t)v * W + u;
			char b[64];
			if (fv)
				fmt_m(b, sizeof(b), fv[i]);
			else
				snprintf(b, sizeof(b), "%g", dv[i]);
			fprintf(f, "%s\t", b);
		}
		fputs(eol, f);
	}
}

static void write_mesa(const char *path, const struct synth *s, double stamp_ms, bool crlf)
{
	const char *eol = crlf ? "\r\n" : "\n";
	FILE *f = fopen(path, "wb");
	assert_non_null(f);
	write_section(f, "Calibrated Distance", s->z, NULL, eol);
	write_section(f, "Calibrated xVector", s->x, NULL, eol);
	write_section(f, "Calibrated yVector", s->y, NULL, eol);
	write_section(f, "Amplitude", NULL, s->amp, eol);
	write_section(f, "Confidence map", NULL, s->conf, eol);
	if (stamp_ms >= 0) {
		fprintf(f, "%% additional data / time stamp [ms]%s%g", eol, stamp_ms);
		for (int u = 1; u < W; u++)
			fputs("\tnan", f);
		fputs(eol, f);
	}
	assert_int_equal(fclose(f), 0);
}

/* --- fixtures ---------------------------------------------------------------- */


static bool exists(const char *path)
{
	struct stat st;
	return stat(path, &st) == 0;
}

/* Runs `tofmosaic import ARGS...` in-process; returns its exit code. */
static int run_import(const char *first, ...)
{
	char *argv[64];
	int argc = 0;
	argv[argc++] = (char *)"import";
	va_list ap;
	va_start(ap, first);
	for (const char *a = first; a && argc < 63; a = va_arg(ap, const char *))
		argv[argc++] = (char *)a;
	va_end(ap);
	argv[argc] = NULL;
	fflush(stdout);
	int r = cmd_import(argc, argv);
	fflush(stdout);
	return r;
}

static void assert_empty_record(const struct imp_record *r)
{
	assert_null(r->x);
	assert_null(r->z);
	assert_null(r->depth);
	assert_null(r->amplitude);
	assert_int_equal(r->invalid, 0);
}

/* --- the parsers ---------------------------------------------------------------- */

static void test_bdat_round_trip(void **state)
{
	const char *dir = *state;
	static struct synth s;
	make_synth(&s, 1);
	const char *path = tmpdir_pathf("%s/frame.bdat", dir);
	write_bdat(path, &s);

	struct imp_record r;
	char err[512];
	assert_int_equal(imp_read_file(IMP_BDAT, path, &r, err, sizeof(err)), 0);
	assert_int_equal(r.width, W);
	assert_int_equal(r.height, H);
	assert_false(r.has_time);
	int invalid = 0;
	for (size_t i = 0; i < N; i++) {
		uint16_t d = want_depth(s.z[i]);
		invalid += d == 0;
		if (r.depth[i] != d)
			fail_msg("pixel %zu: depth %u, expected %u (z %g)", i, r.depth[i], d, (double)s.z[i]);
		assert_int_equal(r.amplitude[i], s.amp16[i]);
		assert_int_equal(r.confidence[i], s.conf16[i]);
		/* the axis flip: OpenCV's x and y are the file's negated; z as is */
		if (!isnan(s.x[i]))
			assert_true(r.x[i] == -s.x[i]);
		assert_true(r.y[i] == -s.y[i]);
		assert_true(r.z[i] == s.z[i] || (isnan(r.z[i]) && isnan(s.z[i])));
	}
	/* what each special pixel became */
	assert_int_equal(r.depth[PX_ZERO], 0);
	assert_int_equal(r.depth[PX_NEG], 0);
	assert_int_equal(r.depth[PX_NAN], 0);
	assert_int_equal(r.depth[PX_WRAPPED], 0);
	assert_int_equal(r.depth[PX_FAR], 0);
	assert_int_equal(r.depth[PX_EDGE_FAR], 65535);
	assert_int_equal(r.depth[PX_EDGE_NEAR], 100);
	assert_true(r.depth[PX_NAN_RAY] > 0 && isnan(r.x[PX_NAN_RAY]));
	assert_int_equal(invalid, 5);
	assert_int_equal(r.invalid, 5);
	assert_int_equal(r.saturated, 1);
	assert_int_equal(r.amplitude[PX_SAT], 0x8000 | 1234);
	/* the camera's x grows towards column 0: OpenCV's away from it */
	assert_true(r.x[W * 72] < 0 && r.x[W * 72 + W - 1] > 0);
	assert_true(r.y[5] < 0 && r.y[W * (H - 1) + 5] > 0);
	imp_record_free(&r);
	imp_record_free(&r); /* twice is harmless */
}

static void test_mesa_round_trip(void **state)
{
	const char *dir = *state;
	static struct synth s;
	make_synth(&s, 2);
	for (int crlf = 0; crlf < 2; crlf++) {
		const char *path = tmpdir_pathf("%s/frm_%d.dat", dir, crlf);
		write_mesa(path, &s, crlf ? 94 : 1234.5, crlf);
		struct imp_record r;
		char err[512];
		if (imp_read_file(IMP_MESA_DAT, path, &r, err, sizeof(err)) < 0)
			fail_msg("%s", err);
		assert_true(r.has_time);
		assert_near(r.time_ms, crlf ? 94 : 1234.5, 1e-9);
		for (size_t i = 0; i < N; i++) {
			uint16_t d = want_depth(read_back_m(s.z[i]));
			if (r.depth[i] != d)
				fail_msg("pixel %zu: depth %u, expected %u", i, r.depth[i], d);
			if (i != PX_AMP_HUGE && i != PX_AMP_NEG && i != PX_AMP_FRAC)
				assert_int_equal(r.amplitude[i], s.amp16[i]);
			if (i != PX_CONF_HUGE)
				assert_int_equal(r.confidence[i], s.conf16[i]);
			if (!isnan(s.x[i]))
				assert_near(r.x[i], -read_back_m(s.x[i]), 1e-6);
			assert_near(r.y[i], -read_back_m(s.y[i]), 1e-6);
		}
		assert_int_equal(r.depth[PX_WRAPPED], 0);
		assert_int_equal(r.depth[PX_FAR], 0);
		assert_int_equal(r.depth[PX_EDGE_FAR], 65535);
		assert_int_equal(r.depth[PX_EDGE_NEAR], 100);
		assert_int_equal(r.invalid, 5);
		/* clipped to 16 bits without inventing saturation */
		assert_int_equal(r.amplitude[PX_AMP_HUGE], 0x7fff);
		assert_int_equal(r.amplitude[PX_AMP_NEG], 0);
		assert_int_equal(r.amplitude[PX_AMP_FRAC], 13);
		assert_int_equal(r.amplitude[PX_SAT], 0x8000 | 1234);
		assert_int_equal(r.saturated, 1);
		assert_int_equal(r.confidence[PX_CONF_HUGE], 0xffff);
		imp_record_free(&r);
	}
	/* without a time stamp section */
	const char *path = tmpdir_pathf("%s/nostamp.dat", dir);
	write_mesa(path, &s, -1, false);
	struct imp_record r;
	char err[512];
	assert_int_equal(imp_read_file(IMP_MESA_DAT, path, &r, err, sizeof(err)), 0);
	assert_false(r.has_time);
	imp_record_free(&r);
}

static void test_fit_needs_opencv_axes(void **state)
{
	const char *dir = *state;
	static struct synth s;
	make_synth(&s, 3);
	const char *path = tmpdir_pathf("%s/frame.bdat", dir);
	write_bdat(path, &s);
	struct imp_record r;
	char err[512];
	assert_int_equal(imp_read_file(IMP_BDAT, path, &r, err, sizeof(err)), 0);

	struct tm_intrinsics in;
	double rms = -1;
	assert_int_equal(vis_fit_intrinsics(r.x, r.y, r.z, W, H, &in, &rms), 0);
	printf("synthetic lens recovered: fx %.4f fy %.4f cx %.4f cy %.4f k1 %.5f k2 %.5f p1 %.6f p2 %.6f k3 %.5f, "
	       "%.4f px\n",
	       in.fx, in.fy, in.cx, in.cy, in.dist[0], in.dist[1], in.dist[2], in.dist[3], in.dist[4], rms);
	assert_int_equal(in.width, W);
	assert_int_equal(in.height, H);
	assert_near(in.fx, lens.fx, 0.01);
	assert_near(in.fy, lens.fy, 0.01);
	assert_near(in.cx, lens.cx, 0.01);
	assert_near(in.cy, lens.cy, 0.01);
	for (int k = 0; k < 5; k++)
		assert_near(in.dist[k], lens.dist[k], k == 4 ? 0.01 : 0.002);
	assert_true(rms < 0.01);

	/* the file's own axes (no flip) are a mirrored lens: refused */
	for (size_t i = 0; i < N; i++) {
		r.x[i] = -r.x[i];
		r.y[i] = -r.y[i];
	}
	assert_int_equal(vis_fit_intrinsics(r.x, r.y, r.z, W, H, &in, &rms), -EINVAL);
	/* no usable pixel */
	for (size_t i = 0; i < N; i++)
		r.z[i] = i % 2 ? NAN : 0.0f;
	assert_int_equal(vis_fit_intrinsics(r.x, r.y, r.z, W, H, &in, &rms), -EINVAL);
	/* rays of no lens */
	for (size_t i = 0; i < N; i++) {
		r.z[i] = 1.0f;
		r.x[i] = (float)((i * 7919) % 1000) / 1000.0f - 0.5f;
		r.y[i] = (float)((i * 104729) % 1000) / 1000.0f - 0.5f;
	}
	assert_int_equal(vis_fit_intrinsics(r.x, r.y, r.z, W, H, &in, &rms), -EINVAL);
	assert_int_equal(vis_fit_intrinsics(NULL, r.y, r.z, W, H, &in, &rms), -EINVAL);
	imp_record_free(&r);
}

/* A refusal: rc < 0, an empty record, and a message that starts with the
 * file's name and contains what. */
static void assert_refused(enum imp_format f, const char *path, const char *what)
{
	struct imp_record r;
	char err[512] = "";
	int rc = imp_read_file(f, path, &r, err, sizeof(err));
	if (rc >= 0)
		fail_msg("%s: accepted", path);
	assert_empty_record(&r);
	if (strncmp(err, path, strlen(path)) != 0 || !strstr(err, what))
		fail_msg("message \"%s\": expected \"%s: ...%s...\"", err, path, what);
	imp_record_free(&r);
}

static void write_bytes(const char *path, const void *data, size_t len)
{
	FILE *f = fopen(path, "wb");
	assert_non_null(f);
	assert_int_equal(fwrite(data, 1, len, f), len);
	assert_int_equal(fclose(f), 0);
}

static char *slurp(const char *path, size_t *len)
{
	FILE *f = fopen(path, "rb");
	assert_non_null(f);
	assert_int_equal(fseek(f, 0, SEEK_END), 0);
	long n = ftell(f);
	assert_true(n >= 0);
	rewind(f);
	char *b = malloc((size_t)n + 1);
	assert_non_null(b);
	assert_int_equal(fread(b, 1, (size_t)n, f), (size_t)n);
	fclose(f);
	b[n] = '\0';
	*len = (size_t)n;
	return b;
}

/* path's text with the first occurrence of from replaced by to, as dst */
static void edit_copy(const char *src, const char *dst, const char *from, const char *to)
{
	size_t len;
	char *t = slurp(src, &len);
	char *at = strstr(t, from);
	assert_non_null(at);
	FILE *f = fopen(dst, "wb");
	assert_non_null(f);
	fwrite(t, 1, (size_t)(at - t), f);
	fputs(to, f);
	fputs(at + strlen(from), f);
	assert_int_equal(fclose(f), 0);
	free(t);
}

static void test_damaged_files_refused(void **state)
{
	const char *dir = *state;
	static struct synth s;
	make_synth(&s, 4);
	const char *bdat = tmpdir_pathf("%s/good.bdat", dir), *mesa = tmpdir_pathf("%s/good.dat", dir);
	write_bdat(bdat, &s);
	write_mesa(mesa, &s, 10, false);
	size_t blen, mlen;
	char *b = slurp(bdat, &blen), *m = slurp(mesa, &mlen);
	assert_int_equal(blen, IMP_BDAT_SIZE);

	/* bdat: short, long, garbled */
	const char *p = tmpdir_pathf("%s/short.bdat", dir);
	write_bytes(p, b, blen - 2);
	assert_refused(IMP_BDAT, p, "405502 bytes, expected 405504");
	p = tmpdir_pathf("%s/long.bdat", dir);
	FILE *f = fopen(p, "wb");
	assert_non_null(f);
	fwrite(b, 1, blen, f);
	fputc(0, f);
	fclose(f);
	assert_refused(IMP_BDAT, p, "larger than 405504 bytes");
	p = tmpdir_pathf("%s/garbled.bdat", dir);
	memset(b + 4 * (W * 50 + 20), 0x7e, 4); /* z = 8.4e37 m */
	write_bytes(p, b, blen);
	assert_refused(IMP_BDAT, p, "pixel (20, 50): z = ");
	p = tmpdir_pathf("%s/text.bdat", dir);
	write_bytes(p, m, IMP_BDAT_SIZE); /* a mesa-dat file cut to bdat's size */
	assert_refused(IMP_BDAT, p, "no SR4000 reading");
	assert_refused(IMP_BDAT, tmpdir_pathf("%s/missing.bdat", dir), "No such file");
	assert_refused(IMP_BDAT, dir, "directory");

	/* mesa-dat: cut short inside the third section */
	p = tmpdir_pathf("%s/cut.dat", dir);
	const char *third = strstr(m, "% Calibrated yVector");
	assert_non_null(third);
	const char *cut = third;
	for (int k = 0; k < 11; k++)
		cut = strchr(cut, '\n') + 1; /* the header and 10 rows */
	write_bytes(p, m, (size_t)(cut - m));
	assert_refused(IMP_MESA_DAT, p, "\"% Calibrated yVector\" has 10 rows, expected 144");
	/* cut in the middle of a line */
	write_bytes(p, m, (size_t)(third - m) + 2000 + 1);
	struct imp_record r;
	char err[512];
	assert_true(imp_read_file(IMP_MESA_DAT, p, &r, err, sizeof(err)) < 0);
	assert_true(strncmp(err, p, strlen(p)) == 0);
	/* garbled numbers, with the line and column */
	p = tmpdir_pathf("%s/garbled.dat", dir);
	edit_copy(mesa, p, "\n", "\n1.2x\t");
	assert_refused(IMP_MESA_DAT, p, ":2: column 1: \"1.2x\" is not a number");
	edit_copy(mesa, p, "% Amplitude\n", "% Amplitude\n7\t");
	assert_refused(IMP_MESA_DAT, p, "more than 176 numbers");
	edit_copy(mesa, p, "% Confidence map", "% Confidence");
	assert_refused(IMP_MESA_DAT, p, "unknown section \"% Confidence\"");
	edit_copy(mesa, p, "% Calibrated xVector", "% Calibrated yVector");
	assert_refused(IMP_MESA_DAT, p, "a second \"% Calibrated yVector\" section");
	char *amp = strstr(m, "% Amplitude");
	char *conf = strstr(m, "% Confidence map");
	assert_non_null(amp);
	assert_non_null(conf);
	f = fopen(p, "wb");
	assert_non_null(f);
	fwrite(m, 1, (size_t)(amp - m), f);
	fputs(conf, f);
	fclose(f);
	assert_refused(IMP_MESA_DAT, p, "no \"% Amplitude\" section");
	char first[128], tok[64];
	fmt_m(tok, sizeof(tok), s.z[0]);
	snprintf(first, sizeof(first), "%% Calibrated Distance\n%s\t", tok);
	edit_copy(mesa, p, first, "% Calibrated Distance\n1e9\t");
	assert_refused(IMP_MESA_DAT, p, ":2: column 1: 1e+09 m is no SR4000 reading");
	/* NUL bytes and binary junk */
	p = tmpdir_pathf("%s/binary.dat", dir);
	write_bytes(p, b, 1000);
	assert_refused(IMP_MESA_DAT, p, "");
	write_bytes(p, "", 0);
	assert_refused(IMP_MESA_DAT, p, "the file is empty");
	free(b);
	free(m);
}

/* --- tofmosaic import -------------------------------------------------------------- */

static void test_cli_import(void **state)
{
	const char *dir = *state;
	static struct synth s[3];
	const char *files[3];
	for (int i = 0; i < 3; i++) {
		make_synth(&s[i], 10 + i);
		files[i] = tmpdir_pathf("%s/frm_%d.dat", dir, i);
		write_mesa(files[i], &s[i], 100.0 + 31.5 * i, i == 1);
	}
	const char *out = tmpdir_pathf("%s/scan", dir);
	assert_int_equal(run_import("--from", "mesa-dat", files[0], files[1], files[2], "--out", out, NULL), 0);

	char err[1024];
	struct scan *sc = scan_open(out, err, sizeof(err));
	if (!sc)
		fail_msg("%s", err);
	assert_true(sc->complete);
	assert_int_equal(sc->nframes, 3);
	/* the camera fitted to the first file's 4-decimal rays */
	assert_near(sc->intr.fx, lens.fx, 0.05);
	assert_near(sc->intr.fy, lens.fy, 0.05);
	assert_near(sc->intr.cx, lens.cx, 0.05);
	assert_near(sc->intr.cy, lens.cy, 0.05);
	assert_near(sc->intr.dist[0], lens.dist[0], 0.01);
	struct tm_frame *f = tm_frame_new(W, H, true);
	assert_non_null(f);
	for (int i = 0; i < 3; i++) {
		if (scan_load_frame(sc, i, f, err, sizeof(err)) < 0)
			fail_msg("%s", err);
		struct imp_record r;
		assert_int_equal(imp_read_file(IMP_MESA_DAT, files[i], &r, err, sizeof(err)), 0);
		assert_int_equal(f->index, i);
		assert_int_equal(f->utime, (int64_t)llround((100.0 + 31.5 * i) * 1000));
		assert_false(f->has_angle);
		assert_memory_equal(f->depth, r.depth, N * sizeof(uint16_t));
		assert_memory_equal(f->amplitude, r.amplitude, N * sizeof(uint16_t));
		assert_memory_equal(f->confidence, r.confidence, N * sizeof(uint16_t));
		imp_record_free(&r);
	}
	scan_close(sc);

	/* bdat has no time stamps: the file order, 1 s apart */
	const char *b0 = tmpdir_pathf("%s/a.bdat", dir), *b1 = tmpdir_pathf("%s/b.bdat", dir);
	write_bdat(b0, &s[0]);
	write_bdat(b1, &s[1]);
	const char *out2 = tmpdir_pathf("%s/scan2", dir);
	assert_int_equal(run_import("--out", out2, "--from=bdat", b0, b1, NULL), 0);
	sc = scan_open(out2, err, sizeof(err));
	assert_non_null(sc);
	assert_true(sc->complete);
	assert_int_equal(sc->frames[0].utime, 0);
	assert_int_equal(sc->frames[1].utime, 1000000);
	assert_near(sc->intr.fx, lens.fx, 0.01);
	assert_int_equal(scan_load_frame(sc, 1, f, err, sizeof(err)), 0);
	assert_int_equal(f->depth[PX_FAR], 0);
	assert_int_equal(f->amplitude[PX_SAT], 0x8000 | 1234);
	scan_close(sc);
	tm_frame_free(f);

	/* a damaged file anywhere: refused before anything is written */
	const char *bad = tmpdir_pathf("%s/bad.bdat", dir), *out3 = tmpdir_pathf("%s/scan3", dir);
	write_bytes(bad, "short", 5);
	assert_int_equal(run_import("--from", "bdat", b0, b1, bad, "--out", out3, NULL), 1);
	assert_false(exists(out3));
	/* an existing scan is not overwritten */
	assert_int_equal(run_import("--from", "bdat", b0, "--out", out2, NULL), 1);
	sc = scan_open(out2, err, sizeof(err));
	assert_non_null(sc);
	assert_int_equal(sc->nframes, 2);
	scan_close(sc);
	/* usage */
	assert_int_equal(run_import("--from", "png", b0, "--out", out3, NULL), 2);
	assert_int_equal(run_import("--from", "bdat", "--out", out3, NULL), 2);
	assert_int_equal(run_import("--from", "bdat", b0, NULL), 2);
	assert_int_equal(run_import("--from", "bdat", b0, "--out", NULL), 2);
	assert_int_equal(run_import("--frmo", "bdat", b0, "--out", out3, NULL), 2);
	assert_false(exists(out3));
}

/* --- the real recordings ------------------------------------------------------------- */

static void fit_file(enum imp_format fmt, const char *path, struct tm_intrinsics *in, double *rms)
{
	struct imp_record r;
	char err[512];
	if (imp_read_file(fmt, path, &r, err, sizeof(err)) < 0)
		fail_msg("%s", err);
	for (size_t i = 0; i < N; i++)
		if (!r.depth[i])
			r.z[i] = NAN;
	assert_int_equal(vis_fit_intrinsics(r.x, r.y, r.z, W, H, in, rms), 0);
	imp_record_free(&r);
}

static void test_real_recordings(void **state)
{
	const char *dir = *state;
	struct stat st;
	if (stat(REAL_DATA, &st) < 0 || !S_ISDIR(st.st_mode)) {
		print_message("skipped: %s absent (the real SR4000 recordings are not here)\n", REAL_DATA);
		skip();
	}
	/* ualr_pair: two bdat frames; the README's fit */
	const char *p0 = REAL_DATA "/ualr_pair/d1_0724.bdat", *p1 = REAL_DATA "/ualr_pair/d1_0726.bdat";
	struct tm_intrinsics in;
	double rms;
	fit_file(IMP_BDAT, p0, &in, &rms);
	printf("ualr_pair fit: fx %.3f fy %.3f cx %.3f cy %.3f k1 %.4f k2 %.4f p1 %.5f p2 %.5f k3 %.4f, %.3f px RMS\n",
	       in.fx, in.fy, in.cx, in.cy, in.dist[0], in.dist[1], in.dist[2], in.dist[3], in.dist[4], rms);
	assert_true(rms < 0.3);
	assert_near(in.fx, 249.5, 1.0);
	assert_near(in.fy, 249.5, 1.0);
	assert_near(in.cx, 91.0, 0.5);
	assert_near(in.cy, 71.5, 0.5);
	assert_near(in.dist[0], -0.87, 0.05);
	assert_near(in.dist[1], 0.54, 0.1);
	assert_near(in.dist[2], 0.0, 0.005);
	assert_near(in.dist[3], 0.0, 0.005);
	assert_near(in.dist[4], 0.27, 0.15);

	const char *out = tmpdir_pathf("%s/pair", dir);
	assert_int_equal(run_import("--from", "bdat", p0, p1, "--out", out, NULL), 0);
	char err[1024];
	struct scan *sc = scan_open(out, err, sizeof(err));
	if (!sc)
		fail_msg("%s", err);
	assert_true(sc->complete);
	assert_int_equal(sc->nframes, 2);
	assert_near(sc->intr.fx, in.fx, 1e-9);
	struct tm_frame *f = tm_frame_new(W, H, true);
	assert_non_null(f);
	assert_int_equal(scan_load_frame(sc, 0, f, err, sizeof(err)), 0);
	/* the README's scene: 1.0 - 4.15 m */
	int valid = 0, lo = 65535, hi = 0;
	for (size_t i = 0; i < N; i++) {
		if (!f->depth[i])
			continue;
		valid++;
		lo = f->depth[i] < lo ? f->depth[i] : lo;
		hi = f->depth[i] > hi ? f->depth[i] : hi;
	}
	assert_true(valid > N * 95 / 100);
	assert_true(lo >= 1000 && hi <= 4200);
	scan_close(sc);

	/* ualr_translation: mesa-dat text, another camera unit at 30 MHz */
	const char *y1[4];
	for (int i = 0; i < 4; i++)
		y1[i] = tmpdir_pathf(REAL_DATA "/ualr_translation/Y1/frm_%04d.dat", i + 1);
	fit_file(IMP_MESA_DAT, y1[0], &in, &rms);
	printf("ualr_translation Y1 fit: fx %.3f fy %.3f cx %.3f cy %.3f k1 %.4f k2 %.4f p1 %.5f p2 %.5f k3 %.4f, "
	       "%.3f px RMS\n",
	       in.fx, in.fy, in.cx, in.cy, in.dist[0], in.dist[1], in.dist[2], in.dist[3], in.dist[4], rms);
	assert_true(rms < 0.3);
	assert_near(in.fx, 250, 5);
	assert_near(in.fy, 250, 5);
	assert_near(in.cx, 89.5, 3);
	assert_near(in.cy, 71.5, 3);
	out = tmpdir_pathf("%s/y1", dir);
	assert_int_equal(run_import("--from", "mesa-dat", y1[0], y1[1], y1[2], y1[3], "--out", out, NULL), 0);
	sc = scan_open(out, err, sizeof(err));
	assert_non_null(sc);
	assert_true(sc->complete);
	assert_int_equal(sc->nframes, 4);
	/* the recorded time stamps: 0, 32, 63, 94 ms */
	const int64_t want[4] = { 0, 32000, 63000, 94000 };
	for (int i = 0; i < 4; i++)
		assert_int_equal(sc->frames[i].utime, want[i]);
	assert_int_equal(scan_load_frame(sc, 3, f, err, sizeof(err)), 0);
	valid = 0;
	for (size_t i = 0; i < N; i++)
		valid += f->depth[i] != 0;
	assert_true(valid > N * 95 / 100);
	scan_close(sc);
	tm_frame_free(f);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test_setup_teardown(test_bdat_round_trip, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_mesa_round_trip, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_fit_needs_opencv_axes, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_damaged_files_refused, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_cli_import, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_real_recordings, tmpdir_setup, tmpdir_teardown),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

/* test_config.c - the key table, the parser's errors (each with its line),
 * print -> load round trips, the documented conf file and reloads. Run from
 * the project root: conf/ and tests/fuzz/corpus/ are read from there. */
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

#include "tofmosaic/camera/camera.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/turntable/turntable.h"

static const char *argv0 = "test_config";

/* --- helpers ------------------------------------------------------------ */

#define MAX_MSGS 64
struct msgs {
	int n;
	char m[MAX_MSGS][512];
};

static void collect(const char *msg, void *ud)
{
	struct msgs *ms = ud;
	if (ms->n < MAX_MSGS)
		snprintf(ms->m[ms->n], sizeof(ms->m[0]), "%s", msg);
	ms->n++;
}

static void defaults(struct tm_config *c)
{
	memset(c, 0, sizeof(*c));
	cfg_defaults(c);
}

/* Loads text that must be valid. */
static void load_ok(const char *text, struct tm_config *c)
{
	char err[512] = "";
	int n = -1;
	defaults(c);
	int rc = cfg_load_string(c, text, "t.conf", err, sizeof(err), &n);
	if (rc != 0)
		fail_msg("expected success, got %d: %s", rc, err);
	assert_int_equal(n, 0);
	assert_string_equal(err, "");
}

/* Loads text that must fail with nerr errors, the first being first; the
 * config must come out byte for byte as it went in. */
static void load_bad(const char *text, int nerr, const char *first)
{
	struct tm_config c, before;
	memset(&c, 0x5a, sizeof(c));
	memcpy(&before, &c, sizeof(c));
	char err[512] = "";
	struct msgs ms = { 0 };
	int n = -1;
	int rc = cfg_load_string_each(&c, text, "t.conf", collect, &ms, err, sizeof(err), &n);
	assert_int_equal(rc, -EINVAL);
	assert_string_equal(err, first);
	assert_int_equal(n, nerr);
	assert_int_equal(ms.n, nerr);
	assert_string_equal(ms.m[0], first);
	assert_memory_equal(&c, &before, sizeof(c));
}

static char *print_to_string(const struct tm_config *c, bool documented)
{
	char *buf = NULL;
	size_t len = 0;
	FILE *f = open_memstream(&buf, &len);
	assert_non_null(f);
	if (documented)
		cfg_print_documented(c, f);
	else
		cfg_print(c, f);
	assert_int_equal(fclose(f), 0);
	return buf;
}

static char *read_whole(const char *path)
{
	FILE *f = fopen(path, "rb");
	if (!f)
		fail_msg("%s: cannot open (run from the project root)", path);
	char *buf = NULL;
	size_t len = 0;
	FILE *out = open_memstream(&buf, &len);
	char chunk[4096];
	size_t got;
	while ((got = fread(chunk, 1, sizeof(chunk), f)) > 0)
		fwrite(chunk, 1, got, out);
	fclose(f);
	fclose(out);
	return buf;
}

static void *fieldp(struct tm_config *c, const struct cfg_key *k)
{
	return (char *)c + k->offset;
}

static void round_trip(const struct tm_config *c)
{
	char *text = print_to_string(c, false), err[512];
	struct tm_config back;
	int n;
	defaults(&back);
	if (cfg_load_string(&back, text, "printed", err, sizeof(err), &n) != 0)
		fail_msg("printed config does not load: %s\n%s", err, text);
	assert_memory_equal(&back, c, sizeof(back));
	free(text);

	text = print_to_string(c, true);
	defaults(&back);
	if (cfg_load_string(&back, text, "documented", err, sizeof(err), &n) != 0)
		fail_msg("documented config does not load: %s", err);
	assert_memory_equal(&back, c, sizeof(back));
	free(text);
}

/* --- the table ---------------------------------------------------------- */

static void test_defaults_are_as_specified(void **state)
{
	struct tm_config c;
	defaults(&c);
	assert_int_equal(c.daemon.log_level, CFG_LOG_INFO);
	assert_string_equal(c.lcm.url, "udpm://239.255.76.67:7667?ttl=0");
	assert_string_equal(c.lcm.channel_prefix, "TOFMOSAIC");
	assert_true(c.lcm.publish_frames);
	assert_int_equal(c.lcm.frame_compression, CFG_COMPRESSION_ZLIB);
	assert_true(c.lcm.status_period_s == 1.0);
	assert_int_equal(c.scan.stops, 8);
	assert_true(c.scan.step_deg == 10);
	assert_true(c.scan.start_deg == 0);
	assert_int_equal(c.scan.settle_ms, 300);
	assert_int_equal(c.scan.frames_per_stop, 4);
	assert_string_equal(c.store.root, "/var/lib/tofmosaic/scans");
	assert_true(c.store.fsync);
	assert_string_equal(cam_backend_name(&c), "sim");
	assert_true(c.camera.fx == 250 && c.camera.fy == 250);
	assert_true(c.camera.cx == 89.5 && c.camera.cy == 71.5);
	assert_true(c.camera.k1 == -0.85 && c.camera.k2 == 0.54);
	assert_true(c.camera.p1 == 0 && c.camera.p2 == 0 && c.camera.k3 == 0);
	assert_true(c.camera.modulation_mhz == 30);
	assert_int_equal(c.sim.seed, 1);
	assert_string_equal(cfg_label(&c, "sim", "scene"), "room");
	assert_true(c.sim.lever_x == 0.02 && c.sim.lever_y == 0.0 && c.sim.lever_z == 0.05);
	assert_true(c.sim.axis_tilt_deg == 1.0 && c.sim.axis_tilt_azimuth_deg == 30);
	assert_true(c.sim.pitch_deg == 3.0 && c.sim.roll_deg == 0.5);
	assert_true(c.sim.noise_mm == 4.0);
	assert_true(c.sim.noise && c.sim.flying_pixels && c.sim.wrap && c.sim.saturation &&
		    c.sim.distortion && c.sim.falloff);
	assert_true(c.sim.amplitude_gain == 20000);
	assert_string_equal(tt_backend_name(&c), "sim");
	assert_true(c.turntable.speed_dps == 30 && c.turntable.accel_dps2 == 60);
	assert_true(c.turntable.home_timeout_s == 60 && c.turntable.move_timeout_s == 30);
	assert_string_equal(c.turntable.calibration, "");
	assert_true(c.turntable.learn);
	assert_true(c.sim_turntable.time_scale == 1 && c.sim_turntable.backlash_deg == 0.1);
	assert_true(c.sim_turntable.angle_noise_deg == 0.02);
	assert_true(c.sim_turntable.home_offset_deg == 37);

	/* the reload split the brief asks for */
	const char *reloadable[] = { "daemon.log_level", "lcm.publish_frames", "lcm.frame_compression",
				     "lcm.status_period_s", "scan.stops", "scan.step_deg", "scan.start_deg",
				     "scan.settle_ms", "scan.frames_per_stop" };
	const char *restart[] = { "lcm.url", "lcm.channel_prefix", "store.root", "camera.backend",
				  "turntable.backend" };
	for (size_t i = 0; i < sizeof(reloadable) / sizeof(reloadable[0]); i++) {
		char s[64];
		snprintf(s, sizeof(s), "%s", reloadable[i]);
		*strchr(s, '.') = '\0';
		const struct cfg_key *k = cfg_find(s, s + strlen(s) + 1);
		assert_non_null(k);
		assert_true(k->reloadable);
	}
	for (size_t i = 0; i < sizeof(restart) / sizeof(restart[0]); i++) {
		char s[64];
		snprintf(s, sizeof(s), "%s", restart[i]);
		*strchr(s, '.') = '\0';
		const struct cfg_key *k = cfg_find(s, s + strlen(s) + 1);
		assert_non_null(k);
		assert_false(k->reloadable);
	}
}

static size_t type_align(enum cfg_type t)
{
	switch (t) {
	case CFG_BOOL: return _Alignof(bool);
	case CFG_INT:
	case CFG_ENUM: return _Alignof(int);
	case CFG_UINT: return _Alignof(unsigned);
	case CFG_DOUBLE: return _Alignof(double);
	default: return 1;
	}
}

static void test_table_is_consistent(void **state)
{
	struct tm_config c;
	defaults(&c);
	int n = 0;
	const struct cfg_key *k;
	for (; (k = cfg_key_at((size_t)n)); n++) {
		assert_non_null(k->section);
		assert_non_null(k->def);
		assert_non_null(k->doc);
		assert_true(strlen(k->doc) > 0 && !strchr(k->doc, '\n'));
		/* one row per key */
		for (int j = 0; j < n; j++)
			if (strcmp(cfg_key_at((size_t)j)->section, k->section) == 0 &&
			    strcmp(cfg_key_at((size_t)j)->name, k->name) == 0)
				fail_msg("[%s] %s twice", k->section, k->name);
		/* a section's rows are together, even across the rooms' tables,
		 * so printing groups them */
		if (n && strcmp(cfg_key_at((size_t)n - 1)->section, k->section) != 0)
			for (int j = 0; j < n; j++)
				if (strcmp(cfg_key_at((size_t)j)->section, k->section) == 0)
					fail_msg("[%s] is split in the table", k->section);
		assert_ptr_equal(cfg_find(k->section, k->name), k);
		if (k->type == CFG_ENUM) {
			/* an int-sized field, labels from 0 up with no hole, none twice */
			assert_int_equal(k->size, sizeof(int));
			assert_non_null(k->label);
			assert_non_null(k->label(0));
			assert_null(k->label(-1));
			int nl = 0;
			for (; k->label(nl); nl++)
				for (int j = 0; j < nl; j++)
					assert_true(strcasecmp(k->label(j), k->label(nl)) != 0);
			for (int j = nl; j < nl + 64; j++)
				assert_null(k->label(j));
		} else {
			assert_null(k->label);
		}
		if (k->type == CFG_INT || k->type == CFG_UINT || k->type == CFG_DOUBLE)
			assert_true(k->min <= k->max);
		if (k->type != CFG_STRING)
			assert_null(k->check);
		/* the default text is the canonical one: printing it gives it back */
		struct tm_config one;
		defaults(&one);
		char err[256];
		assert_int_equal(cfg_set(&one, k->section, k->name, k->def, err, sizeof(err)), 0);
		assert_memory_equal(&one, &c, sizeof(c));
		char *text = print_to_string(&c, false), line[400];
		snprintf(line, sizeof(line), "\n%s = %s\n", k->name, k->def);
		if (!strstr(text, line))
			fail_msg("[%s] %s: default '%s' is not printed as written", k->section, k->name, k->def);
		free(text);
	}
	assert_int_equal(n, 155);   /* 56 + [gpio_stepper] 23 + [panel] 9 + [modbus] 35 + [sr4k] [usb] [replay] 23 + [commands] 9 */
	assert_int_equal(cfg_key_count(), (size_t)n);

	/* every field of struct tm_config has a row: sorted by offset, the rows
	 * neither overlap nor leave a gap a field could hide in */
	const struct cfg_key *sorted[256] = { 0 };
	assert_true(n <= 256);
	for (int i = 0; i < n; i++)
		sorted[i] = cfg_key_at((size_t)i);
	for (int i = 1; i < n; i++)
		for (int j = i; j > 0 && sorted[j]->offset < sorted[j - 1]->offset; j--) {
			const struct cfg_key *t = sorted[j];
			sorted[j] = sorted[j - 1];
			sorted[j - 1] = t;
		}
	assert_int_equal(sorted[0]->offset, 0);
	for (int i = 1; i < n; i++) {
		size_t end = sorted[i - 1]->offset + sorted[i - 1]->size, gap = sorted[i]->offset - end;
		assert_true(sorted[i]->offset >= end);
		/* between sections: the padding before a struct aligned for a double */
		size_t allowed = strcmp(sorted[i - 1]->section, sorted[i]->section) != 0
					 ? _Alignof(double) : type_align(sorted[i]->type);
		if (gap >= allowed)
			fail_msg("%zu bytes before [%s] %s have no key", gap, sorted[i]->section,
				 sorted[i]->name);
	}
	size_t end = sorted[n - 1]->offset + sorted[n - 1]->size;
	assert_true(sizeof(struct tm_config) - end < _Alignof(double));
}

/* --- the files in conf/ --------------------------------------------------- */

static void test_conf_file_is_the_documented_defaults(void **state)
{
	struct tm_config want, got;
	defaults(&want);
	defaults(&got);
	got.scan.stops = 99;	/* loads over the defaults, not over what was there */
	char err[512];
	int n = -1;
	int rc = cfg_load(&got, "conf/tofmosaic.conf", err, sizeof(err), &n);
	if (rc != 0)
		fail_msg("conf/tofmosaic.conf: %s", err);
	assert_int_equal(n, 0);
	assert_memory_equal(&got, &want, sizeof(got));

	char *file = read_whole("conf/tofmosaic.conf");
	char *doc = print_to_string(&want, true);
	if (strcmp(file, doc) != 0) {
		char path[1024];
		snprintf(path, sizeof(path), "%s.tofmosaic.conf", argv0);
		FILE *f = fopen(path, "w");
		if (f) {
			fputs(doc, f);
			fclose(f);
		}
		fail_msg("conf/tofmosaic.conf differs from cfg_print_documented(); the current "
			 "output is in %s: cp %s conf/tofmosaic.conf", path, path);
	}
	free(file);
	free(doc);

	/* every key is documented with its range and reload behaviour */
	file = read_whole("conf/tofmosaic.conf");
	const struct cfg_key *k;
	for (size_t i = 0; (k = cfg_key_at(i)); i++) {
		char line[512];
		snprintf(line, sizeof(line), "# %s. ", k->doc);
		char *at = strstr(file, line);
		assert_non_null(at);
		char *eol = strchr(at, '\n');
		assert_non_null(eol);
		assert_true(strncmp(eol + 1, k->name, strlen(k->name)) == 0);
		*eol = '\0';
		assert_non_null(strstr(at, k->reloadable ? "Reload: yes." : "Reload: no, restart."));
		if (k->type == CFG_ENUM)
			for (int ch = 0; k->label(ch); ch++)
				assert_non_null(strstr(at, k->label(ch)));
		if (k->type == CFG_INT || k->type == CFG_DOUBLE || k->type == CFG_UINT)
			assert_non_null(strstr(at, "Range "));
		*eol = '\n';
	}
	free(file);
}

static void test_demo_conf(void **state)
{
	struct tm_config c;
	defaults(&c);
	char err[512];
	int n = -1;
	int rc = cfg_load(&c, "conf/demo.conf", err, sizeof(err), &n);
	if (rc != 0)
		fail_msg("conf/demo.conf: %s", err);
	assert_string_equal(cam_backend_name(&c), "sim");
	assert_string_equal(tt_backend_name(&c), "sim");
	assert_true(c.sim_turntable.time_scale == 20);
	assert_int_equal(c.scan.settle_ms, 20);
	assert_string_equal(c.store.root, "build/demo/scans");
	assert_true(c.store.fsync);
	assert_string_equal(c.lcm.url, "udpm://239.255.76.67:7667?ttl=0");
	assert_int_equal(c.scan.stops, 8);
	assert_true(c.scan.step_deg == 10);
}

/* --- syntax --------------------------------------------------------------- */

static void test_syntax_accepted(void **state)
{
	struct tm_config c;
	/* BOM, CRLF, comments of both kinds, inline ';' comments, indentation,
	 * blanks inside brackets, ':' as separator, a last line with no newline */
	load_ok("\xEF\xBB\xBF# comment\r\n"
		"; another\r\n"
		"[ scan ]   ; the scan\r\n"
		"   stops = 12 ; twelve\r\n"
		"\tstep_deg=2.5\r\n"
		"\n"
		"[lcm] # the bus\n"
		"url = memq://\n"
		"publish_frames: off\n"
		"[sim]\n"
		"scene = LowTex\n"
		"seed = 4294967295", &c);
	assert_int_equal(c.scan.stops, 12);
	assert_true(c.scan.step_deg == 2.5);
	assert_string_equal(c.lcm.url, "memq://");
	assert_false(c.lcm.publish_frames);
	assert_string_equal(cfg_label(&c, "sim", "scene"), "lowtex");	/* the label as the table spells it */
	assert_int_equal(c.sim.seed, 4294967295u);

	/* the same key in a repeated section is still one key */
	load_ok("[scan]\nstops = 2\n[lcm]\n[scan]\nsettle_ms = 1\n", &c);
	assert_int_equal(c.scan.stops, 2);
	assert_int_equal(c.scan.settle_ms, 1);

	/* an empty file and one of comments are the defaults */
	struct tm_config d;
	defaults(&d);
	load_ok("", &c);
	assert_memory_equal(&c, &d, sizeof(c));
	load_ok("# nothing\n\n;\n", &c);
	assert_memory_equal(&c, &d, sizeof(c));
}

static void test_bools(void **state)
{
	const char *yes[] = { "true", "TRUE", "Yes", "on", "ON", "1" };
	const char *no[] = { "false", "False", "no", "NO", "off", "Off", "0" };
	for (size_t i = 0; i < sizeof(yes) / sizeof(yes[0]); i++) {
		char text[64];
		struct tm_config c;
		snprintf(text, sizeof(text), "[store]\nfsync = %s\n", yes[i]);
		load_ok(text, &c);
		assert_true(c.store.fsync);
	}
	for (size_t i = 0; i < sizeof(no) / sizeof(no[0]); i++) {
		char text[64];
		struct tm_config c;
		snprintf(text, sizeof(text), "[store]\nfsync = %s\n", no[i]);
		load_ok(text, &c);
		assert_false(c.store.fsync);
	}
	load_bad("[store]\nfsync = maybe\n", 1,
		 "t.conf:2: [store] fsync: bad value 'maybe': expected true or false (or yes/no, on/off, 1/0)");
	load_bad("[store]\nfsync = 2\n", 1,
		 "t.conf:2: [store] fsync: bad value '2': expected true or false (or yes/no, on/off, 1/0)");
	load_bad("[store]\nfsync =\n", 1,
		 "t.conf:2: [store] fsync: bad value '': expected true or false (or yes/no, on/off, 1/0)");
}

static void test_numbers(void **state)
{
	struct tm_config c;
	load_ok("[scan]\nstops = +7\nsettle_ms = 0010\nstart_deg = -1.5e2\nstep_deg = .5\n", &c);
	assert_int_equal(c.scan.stops, 7);
	assert_int_equal(c.scan.settle_ms, 10);	/* decimal, not octal */
	assert_true(c.scan.start_deg == -150);
	assert_true(c.scan.step_deg == 0.5);
	load_ok("[scan]\nstops = 1\n[scan]\nsettle_ms = 10000\n", &c);	/* both ends inclusive */

	load_bad("[scan]\nstops = 8x\n", 1,
		 "t.conf:2: [scan] stops: bad value '8x': expected a decimal integer in 1..360");
	load_bad("[scan]\nstops = 0x10\n", 1,
		 "t.conf:2: [scan] stops: bad value '0x10': expected a decimal integer in 1..360");
	load_bad("[scan]\nstops = 8.0\n", 1,
		 "t.conf:2: [scan] stops: bad value '8.0': expected a decimal integer in 1..360");
	load_bad("[scan]\nstops = 8 8\n", 1,
		 "t.conf:2: [scan] stops: bad value '8 8': expected a decimal integer in 1..360");
	load_bad("[scan]\nstops =\n", 1,
		 "t.conf:2: [scan] stops: bad value '': expected a decimal integer in 1..360");
	load_bad("[scan]\nstops = 99999999999999999999999\n", 1,
		 "t.conf:2: [scan] stops: out of range: 99999999999999999999999 (1..360)");
	load_bad("[scan]\nstops = 4294967304\n", 1,	/* 2^32 + 8 must not wrap to 8 */
		 "t.conf:2: [scan] stops: out of range: 4294967304 (1..360)");
	load_bad("[scan]\nstops = 0\n", 1, "t.conf:2: [scan] stops: out of range: 0 (1..360)");
	load_bad("[scan]\nstops = 361\n", 1, "t.conf:2: [scan] stops: out of range: 361 (1..360)");
	load_bad("[sim]\nseed = -1\n", 1, "t.conf:2: [sim] seed: out of range: -1 (0..4294967295)");
	load_bad("[sim]\nseed = 4294967296\n", 1,
		 "t.conf:2: [sim] seed: out of range: 4294967296 (0..4294967295)");

	load_bad("[scan]\nstep_deg = nan\n", 1,
		 "t.conf:2: [scan] step_deg: bad value 'nan': expected a decimal number in 0.1..360");
	load_bad("[scan]\nstep_deg = inf\n", 1,
		 "t.conf:2: [scan] step_deg: bad value 'inf': expected a decimal number in 0.1..360");
	load_bad("[scan]\nstep_deg = -Infinity\n", 1,
		 "t.conf:2: [scan] step_deg: bad value '-Infinity': expected a decimal number in 0.1..360");
	load_bad("[scan]\nstep_deg = 0x1p3\n", 1,
		 "t.conf:2: [scan] step_deg: bad value '0x1p3': expected a decimal number in 0.1..360");
	load_bad("[scan]\nstep_deg = 10deg\n", 1,
		 "t.conf:2: [scan] step_deg: bad value '10deg': expected a decimal number in 0.1..360");
	load_bad("[scan]\nstep_deg = 1e\n", 1,
		 "t.conf:2: [scan] step_deg: bad value '1e': expected a decimal number in 0.1..360");
	load_bad("[scan]\nstep_deg = 1e999\n", 1,
		 "t.conf:2: [scan] step_deg: out of range: 1e999 (0.1..360)");
	load_bad("[scan]\nstep_deg = 0.09\n", 1,
		 "t.conf:2: [scan] step_deg: out of range: 0.09 (0.1..360)");
	load_bad("[lcm]\nstatus_period_s = 61\n", 1,
		 "t.conf:2: [lcm] status_period_s: out of range: 61 (0.1..60)");
	load_bad("[camera]\nk1 = -5.000001\n", 1, "t.conf:2: [camera] k1: out of range: -5.000001 (-5..5)");
}

static void test_strings_and_enums(void **state)
{
	struct tm_config c;
	/* the longest root a line can carry: 197 - strlen("root = ") */
	char text[400], root[300];
	memset(root, 'r', 190);
	root[190] = '\0';
	snprintf(text, sizeof(text), "[store]\nroot = %s\n", root);
	load_ok(text, &c);
	assert_string_equal(c.store.root, root);

	/* longer than the field: an error, never a silent truncation */
	char prefix[80];
	memset(prefix, 'P', 64);
	prefix[64] = '\0';
	snprintf(text, sizeof(text), "[lcm]\nchannel_prefix = %s\n", prefix);
	load_bad(text, 1, "t.conf:2: [lcm] channel_prefix: value too long (64 characters; at most 63)");
	prefix[63] = '\0';
	snprintf(text, sizeof(text), "[lcm]\nchannel_prefix = %s\n", prefix);
	load_ok(text, &c);
	assert_string_equal(c.lcm.channel_prefix, prefix);

	load_bad("[lcm]\nchannel_prefix = TOF-MOSAIC\n", 1,
		 "t.conf:2: [lcm] channel_prefix: bad value 'TOF-MOSAIC': only letters, digits and '_' are allowed");
	load_bad("[lcm]\nchannel_prefix = TOF.*\n", 1,
		 "t.conf:2: [lcm] channel_prefix: bad value 'TOF.*': only letters, digits and '_' are allowed");
	load_bad("[lcm]\nchannel_prefix =\n", 1,
		 "t.conf:2: [lcm] channel_prefix: bad value '': must not be empty");
	load_bad("[lcm]\nurl = 239.255.76.67:7667\n", 1,
		 "t.conf:2: [lcm] url: bad value '239.255.76.67:7667': expected PROVIDER://..., e.g. udpm://239.255.76.67:7667?ttl=0");
	load_bad("[store]\nroot =\n", 1, "t.conf:2: [store] root: bad value '': must not be empty");
	load_bad("[store]\nroot = a\tb\n", 1,
		 "t.conf:2: [store] root: bad value 'a?b': control characters are not allowed");

	load_bad("[lcm]\nframe_compression = lzma\n", 1,
		 "t.conf:2: [lcm] frame_compression: bad value 'lzma': expected one of none|zlib");
	load_bad("[camera]\nbackend = sr4000\n", 1,
		 "t.conf:2: [camera] backend: bad value 'sr4000': expected one of sim|sr4k|replay");
	load_bad("[daemon]\nlog_level = warn\n", 1,
		 "t.conf:2: [daemon] log_level: bad value 'warn': expected one of error|warning|info|debug");
	load_ok("[daemon]\nlog_level = DEBUG\n", &c);
	assert_int_equal(c.daemon.log_level, CFG_LOG_DEBUG);
}

/* --- errors, each with its line ------------------------------------------- */

static void test_unknown_section(void **state)
{
	load_bad("[scan]\nstops = 3\n[sacn]\nsettle_ms = 5\nfoo = 1\n", 1,
		 "t.conf:3: [sacn]: unknown section, did you mean [scan]?");
	load_bad("# a\n[sim-turntable]\ntime_scale = 2\n", 1,
		 "t.conf:2: [sim-turntable]: unknown section, did you mean [sim_turntable]?");
	load_bad("\n\n\n[network]\nport = 1\n", 1, "t.conf:4: [network]: unknown section");
	/* its keys are not reported again, nor applied to the section before */
	load_bad("[scan]\n[bogus]\nstops = 1000\n[scan]\nstops = 1000\n", 2,
		 "t.conf:2: [bogus]: unknown section");
}

static void test_unknown_key(void **state)
{
	load_bad("[scan]\nstops = 3\n\nsettle = 5\n", 1,
		 "t.conf:4: [scan] settle: unknown key, did you mean 'settle_ms'?");
	load_bad("[scan]\nsetle_ms = 5\n", 1,
		 "t.conf:2: [scan] setle_ms: unknown key, did you mean 'settle_ms'?");
	load_bad("[scan]\nStops = 5\n", 1, "t.conf:2: [scan] Stops: unknown key, did you mean 'stops'?");
	load_bad("[scan]\nseed = 5\n", 1, "t.conf:2: [scan] seed: unknown key, did you mean 'seed' in [sim]?");
	load_bad("[scan]\nwhatever = 5\n", 1, "t.conf:2: [scan] whatever: unknown key");
}

static void test_bad_value_and_range_lines(void **state)
{
	load_bad("# header\n\n[camera]\nfx = 250\nfy = 10\n", 1,
		 "t.conf:5: [camera] fy: out of range: 10 (50..2000)");
	load_bad("[sim]\n\n\n\n\n\n\n\n\nnoise = perhaps\n", 1,
		 "t.conf:10: [sim] noise: bad value 'perhaps': expected true or false (or yes/no, on/off, 1/0)");
}

static void test_duplicate_key(void **state)
{
	load_bad("[scan]\nstops = 3\nsettle_ms = 1\nstops = 4\n", 1,
		 "t.conf:4: [scan] stops: duplicate key (first set on line 2)");
	/* across repeated sections too, and even when the first was bad */
	load_bad("[scan]\nstops = x\n[lcm]\n[scan]\nstops = 4\n", 2,
		 "t.conf:2: [scan] stops: bad value 'x': expected a decimal integer in 1..360");
	struct msgs ms = { 0 };
	struct tm_config c;
	defaults(&c);
	char err[512];
	int n;
	assert_int_equal(cfg_load_string_each(&c, "[scan]\nstops = x\n[lcm]\n[scan]\nstops = 4\n", "t.conf",
					      collect, &ms, err, sizeof(err), &n), -EINVAL);
	assert_int_equal(ms.n, 2);
	assert_string_equal(ms.m[1], "t.conf:5: [scan] stops: duplicate key (first set on line 2)");
}

static void test_key_outside_section(void **state)
{
	load_bad("stops = 3\n[scan]\n", 1, "t.conf:1: stops: key outside any section (it belongs in [scan])");
	load_bad("# x\nbackend = sim\n", 1,
		 "t.conf:2: backend: key outside any section (it belongs in [camera] or [turntable])");
	load_bad("\nfrobnicate = 1\n", 1, "t.conf:2: frobnicate: key outside any section");
}

static void test_syntax_errors(void **state)
{
	load_bad("[scan]\nstops 3\n", 1,
		 "t.conf:2: syntax error: expected 'key = value', '[section]' or a comment");
	load_bad("[scan]\nstops ; = 3\n", 1,	/* the comment starts before the '=' */
		 "t.conf:2: syntax error: expected 'key = value', '[section]' or a comment");
	load_bad("[scan\nstops = 3\n", 1, "t.conf:1: syntax error: no ']' after '['");
	/* a bad header, then a line inih cannot split: two errors, each once */
	load_bad("[scan\n[scan]\nstops 3\nstops x\n", 3, "t.conf:1: syntax error: no ']' after '['");
	load_bad("[scan] stops = 3\n", 1, "t.conf:1: syntax error: text after ']'");
	load_bad("[]\nstops = 3\n", 1, "t.conf:1: syntax error: empty section name");
	load_bad("[scan]\n= 3\n", 1, "t.conf:2: syntax error: no key before '='");
	/* what a Python-style continuation line becomes: an error, not a value */
	load_bad("[store]\nroot = /srv\n  /scans\n", 1,
		 "t.conf:3: syntax error: expected 'key = value', '[section]' or a comment");
}

static void test_long_lines(void **state)
{
	/* a 197-character line is fine, 198 is not; the lines after keep their numbers */
	char text[2048], comment[300];
	memset(comment, 'c', sizeof(comment));
	comment[0] = '#';
	comment[197] = '\0';
	snprintf(text, sizeof(text), "%s\n[scan]\nstops = 3\n", comment);
	struct tm_config c;
	load_ok(text, &c);
	assert_int_equal(c.scan.stops, 3);

	comment[197] = 'c';
	comment[198] = '\0';
	snprintf(text, sizeof(text), "[scan]\n%s\nstops = 3\nstops = 4\n", comment);
	load_bad(text, 2, "t.conf:2: line too long (198 characters; at most 197)");
	struct msgs ms = { 0 };
	char err[512];
	int n;
	defaults(&c);
	assert_int_equal(cfg_load_string_each(&c, text, "t.conf", collect, &ms, err, sizeof(err), &n), -EINVAL);
	assert_string_equal(ms.m[1], "t.conf:4: [scan] stops: duplicate key (first set on line 3)");

	/* a long key line is not split into a key and a stray rest */
	char big[1200];
	memset(big, '1', sizeof(big));
	memcpy(big, "stops = ", 8);
	big[1000] = '\0';
	snprintf(text, sizeof(text), "[scan]\n%s\nsettle_ms = x\n", big);
	load_bad(text, 2, "t.conf:2: line too long (1000 characters; at most 197)");
	/* a section header too long to read: its keys are ignored */
	char sect[300];
	memset(sect, 'a', 250);
	sect[0] = '[';
	sect[249] = ']';
	sect[250] = '\0';
	snprintf(text, sizeof(text), "[scan]\n%s\nstops = 1000\n", sect);
	load_bad(text, 1, "t.conf:2: line too long (250 characters; at most 197)");
}

static void test_many_errors_counted(void **state)
{
	const char *text =
		"stops = 1\n"                  /* 1: outside */
		"[scan]\n"
		"stops = 0\n"                  /* 3: range */
		"steps = 2\n"                  /* 4: unknown key */
		"stops = 2\n"                  /* 5: duplicate */
		"what is this\n"               /* 6: syntax */
		"[camera\n"                    /* 7: syntax */
		"fx = 1\n"                     /* ignored: no section */
		"[camera]\n"
		"fx = abc\n"                   /* 10: bad value */
		"[nope]\n"                     /* 11: unknown section */
		"x = 1\n"
		"[lcm]\n"
		"frame_compression = gzip\n";  /* 14: enum */
	struct msgs ms = { 0 };
	struct tm_config c, before;
	defaults(&c);
	c.scan.stops = 77;
	memcpy(&before, &c, sizeof(c));
	char err[512];
	int n = -1;
	assert_int_equal(cfg_load_string_each(&c, text, "many.conf", collect, &ms, err, sizeof(err), &n),
			 -EINVAL);
	const char *want[] = {
		"many.conf:1: stops: key outside any section (it belongs in [scan])",
		"many.conf:3: [scan] stops: out of range: 0 (1..360)",
		"many.conf:4: [scan] steps: unknown key, did you mean 'stops'?",
		"many.conf:5: [scan] stops: duplicate key (first set on line 3)",
		"many.conf:6: syntax error: expected 'key = value', '[section]' or a comment",
		"many.conf:7: syntax error: no ']' after '['",
		"many.conf:10: [camera] fx: bad value 'abc': expected a decimal number in 50..2000",
		"many.conf:11: [nope]: unknown section",
		"many.conf:14: [lcm] frame_compression: bad value 'gzip': expected one of none|zlib",
	};
	const int nwant = (int)(sizeof(want) / sizeof(want[0]));
	assert_int_equal(n, nwant);
	assert_int_equal(ms.n, nwant);
	assert_string_equal(err, want[0]);
	for (int i = 0; i < nwant; i++)	/* every one, in line order */
		assert_string_equal(ms.m[i], want[i]);
	assert_memory_equal(&c, &before, sizeof(c));
	/* without the collector and without nerrors the result is the same */
	assert_int_equal(cfg_load_string(&c, text, "many.conf", err, sizeof(err), NULL), -EINVAL);
	assert_string_equal(err, want[0]);
	assert_int_equal(cfg_load_string(&c, text, "many.conf", NULL, 0, NULL), -EINVAL);
	assert_memory_equal(&c, &before, sizeof(c));
}

static void test_file_errors(void **state)
{
	struct tm_config c, before;
	defaults(&c);
	memcpy(&before, &c, sizeof(c));
	char err[512];
	int n = -1;
	assert_int_equal(cfg_load(&c, "tests/no/such.conf", err, sizeof(err), &n), -ENOENT);
	assert_string_equal(err, "tests/no/such.conf: No such file or directory");
	assert_int_equal(n, 1);
	assert_int_equal(cfg_load(&c, "conf", err, sizeof(err), &n), -EISDIR);
	assert_string_equal(err, "conf: read failed: Is a directory");
	assert_memory_equal(&c, &before, sizeof(c));

	/* a NUL byte only a file can carry */
	char path[] = "/tmp/test_config.XXXXXX";
	int fd = mkstemp(path);
	assert_true(fd >= 0);
	static const char body[] = "[scan]\nstops = 3\nsettle_ms = 1\0 0\nstops = 4\n";
	assert_int_equal(write(fd, body, sizeof(body) - 1), (ssize_t)(sizeof(body) - 1));
	close(fd);
	assert_int_equal(cfg_load(&c, path, err, sizeof(err), &n), -EINVAL);
	char want[600];
	snprintf(want, sizeof(want), "%s:3: NUL byte in line", path);
	assert_string_equal(err, want);
	assert_int_equal(n, 2);	/* and line 4's duplicate */
	assert_memory_equal(&c, &before, sizeof(c));
	unlink(path);
}

/* --- set, print, reload --------------------------------------------------- */

static void test_set(void **state)
{
	struct tm_config c, before;
	defaults(&c);
	char err[512];
	assert_int_equal(cfg_set(&c, "scan", "stops", "12", err, sizeof(err)), 0);
	assert_int_equal(c.scan.stops, 12);
	assert_int_equal(cfg_set(&c, "lcm", "url", "memq://", err, sizeof(err)), 0);
	assert_string_equal(c.lcm.url, "memq://");
	memcpy(&before, &c, sizeof(c));

	assert_int_equal(cfg_set(&c, "scan", "stops", "1000", err, sizeof(err)), -EINVAL);
	assert_string_equal(err, "[scan] stops: out of range: 1000 (1..360)");
	assert_int_equal(cfg_set(&c, "scna", "stops", "1", err, sizeof(err)), -EINVAL);
	assert_string_equal(err, "[scna] stops: unknown section, did you mean [scan]?");
	assert_int_equal(cfg_set(&c, "scan", "stop", "1", err, sizeof(err)), -EINVAL);
	assert_string_equal(err, "[scan] stop: unknown key, did you mean 'stops'?");
	assert_int_equal(cfg_set(&c, "scan", "stops", NULL, err, sizeof(err)), -EINVAL);
	/* values no config line could carry are refused, so cfg_print stays loadable */
	assert_int_equal(cfg_set(&c, "store", "root", " /srv", err, sizeof(err)), -EINVAL);
	assert_string_equal(err, "[store] root: bad value ' /srv': leading or trailing blanks would be lost");
	assert_int_equal(cfg_set(&c, "store", "root", "/srv ;x", err, sizeof(err)), -EINVAL);
	assert_string_equal(err, "[store] root: bad value '/srv ;x': a ';' after a blank would start a comment");
	assert_int_equal(cfg_set(&c, "store", "root", "/srv\n[scan]", err, sizeof(err)), -EINVAL);
	char root[CFG_STR_MAX];
	memset(root, 'r', 200);
	root[200] = '\0';
	assert_int_equal(cfg_set(&c, "store", "root", root, err, sizeof(err)), -EINVAL);
	assert_string_equal(err, "[store] root: value too long (200 characters; at most 190)");
	assert_int_equal(cfg_set(&c, "scan", "stops", "x", NULL, 0), -EINVAL);
	assert_memory_equal(&c, &before, sizeof(c));
}

static void test_print_load_round_trip(void **state)
{
	struct tm_config c;
	defaults(&c);
	round_trip(&c);

	/* every key at its minimum, then its maximum */
	for (int end = 0; end < 2; end++) {
		defaults(&c);
		const struct cfg_key *k;
		for (size_t at = 0; (k = cfg_key_at(at)); at++) {
			double v = end ? k->max : k->min;
			if (k->type == CFG_INT) {
				int i = (int)v;
				memcpy(fieldp(&c, k), &i, sizeof(i));
			} else if (k->type == CFG_UINT) {
				unsigned u = (unsigned)v;
				memcpy(fieldp(&c, k), &u, sizeof(u));
			} else if (k->type == CFG_DOUBLE) {
				memcpy(fieldp(&c, k), &v, sizeof(v));
			} else if (k->type == CFG_BOOL) {
				bool b = end;
				memcpy(fieldp(&c, k), &b, sizeof(b));
			} else if (k->type == CFG_ENUM) {
				int ch = 0;
				while (end && k->label(ch + 1))
					ch++;
				memcpy(fieldp(&c, k), &ch, sizeof(ch));
			}
		}
		round_trip(&c);
	}

	/* awkward doubles: random, next to the ends, -0, denormals */
	uint64_t x = 0x9e3779b97f4a7c15u;
	for (int iter = 0; iter < 2000; iter++) {
		defaults(&c);
		const struct cfg_key *k;
		for (size_t i = 0; (k = cfg_key_at(i)); i++) {
			if (k->type != CFG_DOUBLE)
				continue;
			x ^= x << 13;
			x ^= x >> 7;
			x ^= x << 17;
			double u = (double)(x >> 11) / 9007199254740992.0, v;
			switch (iter % 5) {
			case 0: v = nextafter(k->min, k->max); break;
			case 1: v = nextafter(k->max, k->min); break;
			case 2: v = k->min <= 0 && k->max >= 0 ? -0.0 : k->min; break;
			case 3: v = k->min <= 0 && k->max >= 0 ? 4.9e-324 * (double)(x % 1000) : k->max; break;
			default: v = k->min + (k->max - k->min) * u; break;
			}
			memcpy(fieldp(&c, k), &v, sizeof(v));
		}
		round_trip(&c);
	}

	/* strings at their limits, through cfg_set */
	defaults(&c);
	char err[512], root[200];
	memset(root, '/', 190);
	root[190] = '\0';
	assert_int_equal(cfg_set(&c, "store", "root", root, err, sizeof(err)), 0);
	assert_int_equal(cfg_set(&c, "lcm", "url", "udpm://239.255.76.67:7667?ttl=1;recv_buf_size=2097152",
				 err, sizeof(err)), 0);
	assert_int_equal(cfg_set(&c, "lcm", "channel_prefix", "A_1", err, sizeof(err)), 0);
	round_trip(&c);

	/* a few printed forms */
	defaults(&c);
	c.scan.step_deg = 0.1 + 0.2;
	c.sim.amplitude_gain = 12000;
	c.camera.fx = 1e3;
	char *text = print_to_string(&c, false);
	assert_non_null(strstr(text, "\nstep_deg = 0.30000000000000004\n"));
	assert_non_null(strstr(text, "\namplitude_gain = 12000\n"));
	assert_non_null(strstr(text, "\nfx = 1000\n"));
	const char *head = "[daemon]\nlog_level = info\nready_wait_s = 30\n\n[lcm]\n";
	assert_true(strncmp(text, head, strlen(head)) == 0);
	free(text);
}

struct warned {
	int n;
	char keys[16][64];
};

static void on_warn(const char *section, const char *name, void *ud)
{
	struct warned *w = ud;
	if (w->n < 16)
		snprintf(w->keys[w->n], sizeof(w->keys[0]), "[%s] %s", section, name);
	w->n++;
}

static void test_reload(void **state)
{
	struct tm_config running, next, want;
	defaults(&running);
	defaults(&next);
	struct warned w = { 0 };

	/* the same config: nothing changes, no warning */
	assert_int_equal(cfg_apply_reload(&running, &next, on_warn, &w), 0);
	assert_int_equal(w.n, 0);

	char err[512];
	const char *text = "[daemon]\nlog_level = debug\n"
			   "[lcm]\nurl = memq://\nchannel_prefix = OTHER\npublish_frames = no\n"
			   "frame_compression = none\nstatus_period_s = 0.5\n"
			   "[scan]\nstops = 36\nstep_deg = 10.5\nstart_deg = -5\nsettle_ms = 0\nframes_per_stop = 2\n"
			   "[store]\nroot = /tmp/x\nfsync = off\n"
			   "[camera]\nbackend = sr4k\nfx = 300\n"
			   "[sim]\nseed = 9\n"
			   "[turntable]\nspeed_dps = 10\nmove_timeout_s = 5\n";
	assert_int_equal(cfg_load_string(&next, text, "next", err, sizeof(err), NULL), 0);
	assert_int_equal(cfg_apply_reload(&running, &next, on_warn, &w), 7);
	assert_int_equal(w.n, 7);
	const char *restart[] = { "[lcm] url", "[lcm] channel_prefix", "[store] root", "[camera] backend",
				  "[camera] fx", "[sim] seed", "[turntable] speed_dps" };
	for (int i = 0; i < 7; i++)
		assert_string_equal(w.keys[i], restart[i]);

	/* what a reload may change changed; the rest kept its running value */
	defaults(&want);
	assert_int_equal(cfg_set(&want, "daemon", "log_level", "debug", NULL, 0), 0);
	want.lcm.publish_frames = false;
	assert_int_equal(cfg_set(&want, "lcm", "frame_compression", "none", NULL, 0), 0);
	want.lcm.status_period_s = 0.5;
	want.scan.stops = 36;
	want.scan.step_deg = 10.5;
	want.scan.start_deg = -5;
	want.scan.settle_ms = 0;
	want.scan.frames_per_stop = 2;
	want.store.fsync = false;
	want.turntable.move_timeout_s = 5;
	assert_memory_equal(&running, &want, sizeof(want));

	/* a string that got shorter is copied whole: nothing of the old one stays */
	defaults(&next);
	memcpy(&running, &want, sizeof(want));
	assert_int_equal(cfg_apply_reload(&running, &next, NULL, NULL), 0);
	defaults(&want);
	assert_memory_equal(&running, &want, sizeof(want));
}

/* --- the fuzz corpus -------------------------------------------------------- */

static void test_fuzz_corpus(void **state)
{
	const char *dir = "tests/fuzz/corpus/config";
	DIR *d = opendir(dir);
	if (!d)
		fail_msg("%s: cannot open (run from the project root)", dir);
	int files = 0, valid = 0, broken = 0;
	struct dirent *e;
	while ((e = readdir(d))) {
		if (e->d_name[0] == '.')
			continue;
		char path[1024], err[512];
		snprintf(path, sizeof(path), "%s/%s", dir, e->d_name);
		struct tm_config c;
		defaults(&c);
		int n = -1;
		int rc = cfg_load(&c, path, err, sizeof(err), &n);
		assert_true(rc == 0 || rc == -EINVAL);
		assert_true((rc == 0) == (n == 0));
		if (strncmp(e->d_name, "valid", 5) == 0) {
			if (rc != 0)
				fail_msg("%s", err);
			round_trip(&c);
			valid++;
		} else if (strncmp(e->d_name, "broken", 6) == 0) {
			if (rc == 0)
				fail_msg("%s loads", path);
			assert_true(strncmp(err, path, strlen(path)) == 0);
			broken++;
		}
		files++;
	}
	closedir(d);
	assert_true(valid >= 2);
	assert_true(broken >= 4);
	assert_int_equal(files, valid + broken);
}

int main(int argc, char **argv)
{
	if (argc > 0)
		argv0 = argv[0];
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_defaults_are_as_specified),
		cmocka_unit_test(test_table_is_consistent),
		cmocka_unit_test(test_conf_file_is_the_documented_defaults),
		cmocka_unit_test(test_demo_conf),
		cmocka_unit_test(test_syntax_accepted),
		cmocka_unit_test(test_bools),
		cmocka_unit_test(test_numbers),
		cmocka_unit_test(test_strings_and_enums),
		cmocka_unit_test(test_unknown_section),
		cmocka_unit_test(test_unknown_key),
		cmocka_unit_test(test_bad_value_and_range_lines),
		cmocka_unit_test(test_duplicate_key),
		cmocka_unit_test(test_key_outside_section),
		cmocka_unit_test(test_syntax_errors),
		cmocka_unit_test(test_long_lines),
		cmocka_unit_test(test_many_errors_counted),
		cmocka_unit_test(test_file_errors),
		cmocka_unit_test(test_set),
		cmocka_unit_test(test_print_load_round_trip),
		cmocka_unit_test(test_reload),
		cmocka_unit_test(test_fuzz_corpus),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

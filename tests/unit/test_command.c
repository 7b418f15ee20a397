/* test_command.c - command_t checks: decoding hostile bytes, every field
 * against the limits, HMAC, freshness, the replay cache, the secret file's
 * rules and which LCM URLs count as local. */
#include <errno.h>
#include <fcntl.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <time.h>
#include <cmocka.h>

#include "tm_test.h"

#include "helpers/tmpdir.h"
#include "tofmosaic/bus/command.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/vision/mosaic.h"

static const uint8_t KEY[] = "0123456789abcdef0123456789abcdef";
#define KEYLEN 32
#define NOW 1765600000000000LL
#define AGE 30000000LL
#define MONO 5000000000LL   /* the monotonic clock's now, beside NOW */

static struct cmd_limits limits(void)
{
	struct tm_config cfg;
	cfg_defaults(&cfg);
	struct cmd_limits lim;
	assert_int_equal(cmd_limits_from_config(&cfg, &lim), 0);
	return lim;
}

static struct cmd start(void)
{
	struct cmd c = { .utime = NOW, .seq = 7, .nonce = 42, .code = CMD_START, .stops = 12, .step_deg = 30 };
	snprintf(c.sender, sizeof(c.sender), "test");
	snprintf(c.projection_name, sizeof(c.projection_name), "spherical");
	return c;
}

/* Encodes c (signed when key), parses it back: cmd_parse's result. */
static int round_trip(const struct cmd *c, const uint8_t *key, size_t keylen, struct cmd *out, char *why,
		      void **bytes, size_t *len)
{
	struct cmd_limits lim = limits();
	void *b;
	size_t n;
	assert_int_equal(cmd_encode(c, key, keylen, &b, &n), 0);
	int rc = cmd_parse(b, n, &lim, out, why, 256);
	if (bytes) {
		*bytes = b;
		*len = n;
	} else {
		free(b);
	}
	return rc;
}

static void test_round_trip(void **state)
{
	struct cmd c = start(), out;
	char why[256];
	assert_int_equal(round_trip(&c, NULL, 0, &out, why, NULL, NULL), 0);
	assert_int_equal(out.seq, 7);
	assert_int_equal(out.nonce, 42);
	assert_int_equal(out.code, CMD_START);
	assert_int_equal(out.stops, 12);
	assert_near(out.step_deg, 30, 0);
	assert_int_equal(out.projection, MOSAIC_SPHERICAL);
	assert_string_equal(out.sender, "test");
	assert_false(out.has_hmac);
	/* as configured */
	c.stops = 0;
	c.step_deg = 0;
	c.projection_name[0] = '\0';
	assert_int_equal(round_trip(&c, NULL, 0, &out, why, NULL, NULL), 0);
	assert_int_equal(out.projection, 0);
}

/* Every field outside its limits: refused, with its name and the sender's seq. */
static void test_fields_refused(void **state)
{
	struct { struct cmd c; const char *word; } bad[16];
	int n = 0;
	bad[n].c = start(); bad[n].c.seq = -3; bad[n++].word = "seq";
	bad[n].c = start(); bad[n].c.sender[0] = '\0'; bad[n++].word = "sender";
	bad[n].c = start(); bad[n].c.sender[1] = '\n'; bad[n++].word = "sender";
	bad[n].c = start(); bad[n].c.code = 0; bad[n++].word = "command 0";
	bad[n].c = start(); bad[n].c.code = 5; bad[n++].word = "command 5";
	bad[n].c = start(); bad[n].c.code = -128; bad[n++].word = "unknown";
	bad[n].c = start(); bad[n].c.stops = 73; bad[n++].word = "max_stops";
	bad[n].c = start(); bad[n].c.stops = -1; bad[n++].word = "stops -1";
	bad[n].c = start(); bad[n].c.step_deg = 0.5; bad[n++].word = "step_deg";
	bad[n].c = start(); bad[n].c.step_deg = 91; bad[n++].word = "step_deg";
	bad[n].c = start(); bad[n].c.step_deg = -10; bad[n++].word = "step_deg";
	bad[n].c = start(); bad[n].c.step_deg = NAN; bad[n++].word = "step_deg";
	bad[n].c = start(); bad[n].c.step_deg = INFINITY; bad[n++].word = "step_deg";
	bad[n].c = start(); snprintf(bad[n].c.projection_name, 16, "fisheye"); bad[n++].word = "projection";
	bad[n].c = start(); bad[n].c.code = CMD_ABORT; bad[n++].word = "for start only";
	for (int i = 0; i < n; i++) {
		struct cmd out;
		char why[256] = "";
		int rc = round_trip(&bad[i].c, NULL, 0, &out, why, NULL, NULL);
		if (rc != -EINVAL || !strstr(why, bad[i].word))
			fail_msg("case %d (%s): rc %d, why '%s'", i, bad[i].word, rc, why);
		assert_int_equal(out.seq, bad[i].c.seq);
	}
}

static void test_projection_limit(void **state)
{
	struct tm_config cfg;
	cfg_defaults(&cfg);
	char err[256];
	assert_int_equal(cfg_set(&cfg, "commands", "projections", "cylindrical", err, sizeof(err)), 0);
	assert_int_not_equal(cfg_set(&cfg, "commands", "projections", "cylindrical,fisheye", err, sizeof(err)), 0);
	assert_int_not_equal(cfg_set(&cfg, "commands", "projections", ",", err, sizeof(err)), 0);
	struct cmd_limits lim;
	assert_int_equal(cmd_limits_from_config(&cfg, &lim), 0);
	struct cmd c = start(), out;
	void *b;
	size_t n;
	assert_int_equal(cmd_encode(&c, NULL, 0, &b, &n), 0);
	assert_int_equal(cmd_parse(b, n, &lim, &out, err, sizeof(err)), -EINVAL);
	assert_non_null(strstr(err, "projection 'spherical'"));
	free(b);
}

/* Every prefix of a valid command, and every single-byte change of it:
 * refused or accepted, never a crash (ASan watches the reads). */
static void test_hostile_bytes(void **state)
{
	struct cmd c = start(), out;
	struct cmd_limits lim = limits();
	char why[256];
	void *b;
	size_t n;
	assert_int_equal(cmd_encode(&c, KEY, KEYLEN, &b, &n), 0);
	for (size_t len = 0; len < n; len++) {
		uint8_t *cut = malloc(len ? len : 1);
		memcpy(cut, b, len);
		assert_int_equal(cmd_parse(cut, len, &lim, &out, why, sizeof(why)), -EPROTO);
		assert_int_equal(out.seq, -1);
		free(cut);
	}
	uint8_t *m = malloc(n + 1);
	for (size_t i = 0; i < n; i++) {
		for (int v = 0; v < 256; v += 51) {
			memcpy(m, b, n);
			m[i] = (uint8_t)v;
			int rc = cmd_parse(m, n, &lim, &out, why, sizeof(why));
			assert_true(rc == 0 || rc == -EINVAL || rc == -EPROTO);
		}
	}
	/* a trailing byte is not part of any command */
	memcpy(m, b, n);
	m[n] = 0;
	assert_int_equal(cmd_parse(m, n + 1, &lim, &out, why, sizeof(why)), -EPROTO);
	/* the sender's length made negative: what lcm-gen's decoder would memcpy */
	memcpy(m, b, n);
	m[32] = 0xff;
	assert_int_equal(cmd_parse(m, n, &lim, &out, why, sizeof(why)), -EPROTO);
	assert_non_null(strstr(why, "sender length"));
	/* the sender's NUL replaced: a string strlen would run off */
	memcpy(m, b, n);
	m[32 + 4 + 4] = 'x';
	assert_int_equal(cmd_parse(m, n, &lim, &out, why, sizeof(why)), -EPROTO);
	/* hmac_len 33 */
	memcpy(m, b, n);
	m[n - CMD_HMAC_LEN - 1] = 33;
	assert_int_equal(cmd_parse(m, n, &lim, &out, why, sizeof(why)), -EPROTO);
	/* another type's fingerprint */
	memcpy(m, b, n);
	m[0] ^= 0x80;
	assert_int_equal(cmd_parse(m, n, &lim, &out, why, sizeof(why)), -EPROTO);
	assert_non_null(strstr(why, "fingerprint"));
	free(m);
	free(b);
}

static void test_hmac(void **state)
{
	struct cmd c = start(), out;
	struct cmd_replay *cache = calloc(1, sizeof(*cache));
	char why[256];
	void *b;
	size_t n;
	assert_int_equal(round_trip(&c, KEY, KEYLEN, &out, why, &b, &n), 0);
	assert_true(out.has_hmac);
	assert_int_equal(cmd_auth(&out, b, n, KEY, KEYLEN, NOW, MONO, AGE, cache, why, sizeof(why)), 0);
	/* the same bytes again: a replay */
	assert_int_equal(cmd_auth(&out, b, n, KEY, KEYLEN, NOW + 1000000, MONO + 1000000, AGE, cache, why, sizeof(why)), -EALREADY);
	assert_non_null(strstr(why, "replayed"));
	/* another key */
	struct cmd o2;
	c.nonce = 43;
	free(b);
	assert_int_equal(round_trip(&c, KEY, KEYLEN, &o2, why, &b, &n), 0);
	static const uint8_t other[] = "fedcba9876543210fedcba9876543210";
	assert_int_equal(cmd_auth(&o2, b, n, other, KEYLEN, NOW, MONO, AGE, cache, why, sizeof(why)), -EPERM);
	/* one bit of the signed part changed (stops 12 -> 13): the HMAC no longer fits */
	uint8_t *m = malloc(n);
	memcpy(m, b, n);
	size_t stops_at = 32 + 4 + strlen(c.sender) + 1 + 1;
	assert_int_equal(m[stops_at + 3], 12);
	m[stops_at + 3] = 13;
	assert_int_equal(cmd_parse(m, n, &(struct cmd_limits){ 72, 1, 90, ~0u }, &o2, why, sizeof(why)), 0);
	assert_int_equal(o2.stops, 13);
	assert_int_equal(cmd_auth(&o2, m, n, KEY, KEYLEN, NOW, MONO, AGE, cache, why, sizeof(why)), -EPERM);
	assert_non_null(strstr(why, "bad HMAC"));
	free(m);
	free(b);
	/* unsigned */
	c.nonce = 44;
	assert_int_equal(round_trip(&c, NULL, 0, &o2, why, &b, &n), 0);
	assert_int_equal(cmd_auth(&o2, b, n, KEY, KEYLEN, NOW, MONO, AGE, cache, why, sizeof(why)), -EPERM);
	assert_non_null(strstr(why, "unsigned"));
	free(b);
	free(cache);
}

static void test_freshness_and_cache(void **state)
{
	struct cmd_replay *cache = calloc(1, sizeof(*cache));
	char why[256];
	struct cmd c = start(), out;
	void *b;
	size_t n;
	/* 31 s old, 31 s ahead: stale; 29 s either way: fresh */
	for (int k = 0; k < 4; k++) {
		static const double ages[] = { 31, -31, 29, -29 };
		c.utime = NOW - (int64_t)(ages[k] * 1e6);
		c.nonce = 100 + k;
		assert_int_equal(round_trip(&c, KEY, KEYLEN, &out, why, &b, &n), 0);
		int rc = cmd_auth(&out, b, n, KEY, KEYLEN, NOW, MONO, AGE, cache, why, sizeof(why));
		assert_int_equal(rc, k < 2 ? -ETIME : 0);
		if (k < 2)
			assert_non_null(strstr(why, "stale"));
		free(b);
	}
	assert_int_equal(cache->n, 2);
	/* a utime at the end of the range: refused, no overflow (UBSan watches) */
	c.utime = INT64_MIN;
	c.nonce = 99;
	assert_int_equal(round_trip(&c, KEY, KEYLEN, &out, why, &b, &n), 0);
	assert_int_equal(cmd_auth(&out, b, n, KEY, KEYLEN, NOW, MONO, AGE, cache, why, sizeof(why)), -ETIME);
	free(b);
	/* the cache forgets what has left the window, and is bounded */
	for (int i = 0; i < CMD_REPLAY_SLOTS + 1; i++) {
		c.utime = NOW + 61000000;
		c.nonce = 1000 + i;
		assert_int_equal(round_trip(&c, KEY, KEYLEN, &out, why, &b, &n), 0);
		int rc = cmd_auth(&out, b, n, KEY, KEYLEN, NOW + 61000000, MONO + 61000000, AGE, cache, why, sizeof(why));
		assert_int_equal(rc, i < CMD_REPLAY_SLOTS ? 0 : -ENOSPC);
		free(b);
	}
	assert_int_equal(cache->n, CMD_REPLAY_SLOTS);
	free(cache);
}

/* The wall clock stepped back (issue 14): a command taken 40 s ago, out of
 * the window by then and so prunable by its utime, comes back into the
 * window when the clock steps back 25 s; its nonce is still remembered on
 * the monotonic clock, and the replay refused. After 2 x the window on the
 * monotonic clock it is forgotten. */
static void test_replay_after_clock_step(void **state)
{
	struct cmd_replay *cache = calloc(1, sizeof(*cache));
	char why[256];
	struct cmd c = start(), out;
	void *b;
	size_t n;
	assert_int_equal(round_trip(&c, KEY, KEYLEN, &out, why, &b, &n), 0);
	assert_int_equal(cmd_auth(&out, b, n, KEY, KEYLEN, NOW, MONO, AGE, cache, why, sizeof(why)), 0);
	/* 40 s later another command prunes the cache */
	struct cmd c2 = start(), out2;
	c2.nonce = 7;
	c2.utime = NOW + 40000000;
	void *b2;
	size_t n2;
	assert_int_equal(round_trip(&c2, KEY, KEYLEN, &out2, why, &b2, &n2), 0);
	assert_int_equal(cmd_auth(&out2, b2, n2, KEY, KEYLEN, NOW + 40000000, MONO + 40000000, AGE, cache, why,
				  sizeof(why)), 0);
	assert_int_equal(cache->n, 2);
	/* the wall clock steps back 25 s: the first command is fresh again */
	assert_int_equal(cmd_auth(&out, b, n, KEY, KEYLEN, NOW + 15000000, MONO + 40000000, AGE, cache, why,
				  sizeof(why)), -EALREADY);
	assert_non_null(strstr(why, "replayed"));
	free(b2);
	free(b);
	free(cache);
}

static void write_secret(const char *path, const char *text, mode_t mode)
{
	int fd = open(path, O_WRONLY | O_CREAT | O_TRUNC, 0600);
	assert_true(fd >= 0);
	assert_int_equal(write(fd, text, strlen(text)), (ssize_t)strlen(text));
	close(fd);
	assert_int_equal(chmod(path, mode), 0);
}

static void test_secret_file(void **state)
{
	const char *dir = *state;
	uint8_t key[CMD_SECRET_MAX];
	size_t len = 0;
	char why[512];
	char *p = tmpdir_pathf("%s/secret", dir);
	write_secret(p, "a-secret-of-24-bytes-ok\n", 0600);
	assert_int_equal(cmd_secret_load(p, true, geteuid(), key, &len, why, sizeof(why)), 0);
	assert_int_equal(len, 23);
	assert_memory_equal(key, "a-secret-of-24-bytes-ok", 23);
	/* readable by its group, the daemon's own (the operators sign with
	 * it): taken; writable by the group: refused */
	chmod(p, 0640);
	assert_int_equal(cmd_secret_load(p, true, geteuid(), key, &len, why, sizeof(why)), 0);
	chmod(p, 0660);
	assert_int_equal(cmd_secret_load(p, true, geteuid(), key, &len, why, sizeof(why)), -EPERM);
	assert_non_null(strstr(why, "its group write it"));
	/* readable by a group the daemon is not in (root can make one so) */
	if (geteuid() == 0 && getegid() != 65534) {
		assert_int_equal(chown(p, 0, 65534), 0);
		chmod(p, 0640);
		assert_int_equal(cmd_secret_load(p, true, geteuid(), key, &len, why, sizeof(why)), -EPERM);
		assert_non_null(strstr(why, "a group the daemon is not in"));
		assert_int_equal(chown(p, 0, getegid()), 0);
	}
	chmod(p, 0604);
	assert_int_equal(cmd_secret_load(p, true, geteuid(), key, &len, why, sizeof(why)), -EPERM);
	/* the client only needs to read it */
	assert_int_equal(cmd_secret_load(p, false, geteuid(), key, &len, why, sizeof(why)), 0);
	/* short */
	char *s = tmpdir_pathf("%s/short", dir);
	write_secret(s, "short\n", 0600);
	assert_int_equal(cmd_secret_load(s, true, geteuid(), key, &len, why, sizeof(why)), -EINVAL);
	/* not random: sixteen 'a's, a two-letter pattern; a random key passes */
	char *w = tmpdir_pathf("%s/weak", dir);
	write_secret(w, "aaaaaaaaaaaaaaaa\n", 0600);
	assert_int_equal(cmd_secret_load(w, true, geteuid(), key, &len, why, sizeof(why)), -EINVAL);
	assert_non_null(strstr(why, "too little entropy to be random (1 distinct bytes"));
	write_secret(w, "abababababababababababab\n", 0600);
	assert_int_equal(cmd_secret_load(w, true, geteuid(), key, &len, why, sizeof(why)), -EINVAL);
	write_secret(w, "Xq3vJ9kL0pZr7TbN2mW5sYc8\n", 0600);
	assert_int_equal(cmd_secret_load(w, true, geteuid(), key, &len, why, sizeof(why)), 0);
	/* a FIFO in the secret's place: refused at once, never waited on */
	char *f = tmpdir_pathf("%s/fifo", dir);
	assert_int_equal(mkfifo(f, 0600), 0);
	struct timespec t0, t1;
	clock_gettime(CLOCK_MONOTONIC, &t0);
	assert_int_equal(cmd_secret_load(f, true, geteuid(), key, &len, why, sizeof(why)), -EINVAL);
	clock_gettime(CLOCK_MONOTONIC, &t1);
	assert_non_null(strstr(why, "not a regular file"));
	assert_true((t1.tv_sec - t0.tv_sec) * 1000 + (t1.tv_nsec - t0.tv_nsec) / 1000000 < 1000);
	/* a symlink, a directory, nothing */
	char *l = tmpdir_pathf("%s/link", dir);
	assert_int_equal(symlink(p, l), 0);
	chmod(p, 0600);
	assert_int_equal(cmd_secret_load(l, true, geteuid(), key, &len, why, sizeof(why)), -ELOOP);
	assert_int_equal(cmd_secret_load(dir, true, geteuid(), key, &len, why, sizeof(why)), -EINVAL);
	assert_int_equal(cmd_secret_load(tmpdir_pathf("%s/none", dir), true, geteuid(), key, &len, why, sizeof(why)),
			 -ENOENT);
	/* owned by someone else (as root, give it away) */
	if (geteuid() == 0) {
		assert_int_equal(chown(p, 12345, 12345), 0);
		assert_int_equal(cmd_secret_load(p, true, 0, key, &len, why, sizeof(why)), -EPERM);
		assert_non_null(strstr(why, "owned by uid 12345"));
		assert_int_equal(cmd_secret_load(p, true, 12345, key, &len, why, sizeof(why)), 0);
	}
}

static void test_local_urls(void **state)
{
	assert_true(cmd_url_is_local("memq://"));
	assert_true(cmd_url_is_local("udpm://239.255.76.67:7667"));
	assert_true(cmd_url_is_local("udpm://239.255.76.67:7667?ttl=0"));
	assert_true(cmd_url_is_local("udpm://239.255.76.67:7667?recv_buf_size=2097152&ttl=0"));
	assert_false(cmd_url_is_local("udpm://239.255.76.67:7667?ttl=1"));
	assert_false(cmd_url_is_local("udpm://239.255.76.67:7667?ttl=0&ttl=1"));
	assert_false(cmd_url_is_local("udpm://239.255.76.67:7667?ttl=00x"));
	assert_false(cmd_url_is_local("tcpq://127.0.0.1:7700"));
	assert_false(cmd_url_is_local("file:///tmp/x.lcmlog"));
	assert_false(cmd_url_is_local("udpmx://1.2.3.4"));
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_round_trip),
		cmocka_unit_test(test_fields_refused),
		cmocka_unit_test(test_projection_limit),
		cmocka_unit_test(test_hostile_bytes),
		cmocka_unit_test(test_hmac),
		cmocka_unit_test(test_freshness_and_cache),
		cmocka_unit_test(test_replay_after_clock_step),
		cmocka_unit_test_setup_teardown(test_secret_file, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test(test_local_urls),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

/* command_send.c - crafted commands for the system tests and the fuzz
 * corpus: what a careless or hostile sender would put on PREFIX_COMMAND.
 *
 *   command_send [options]
 *     --url URL --prefix P       where to send (default: the test network, TOFMOSAIC)
 *     --code N                   command code (1 start .. 4 status; anything)
 *     --stops N --step DEG --projection TEXT --sender TEXT --seq N --nonce N
 *     --age S                    utime this many seconds in the past (negative: future)
 *     --key FILE                 sign with the secret in FILE
 *     --bad-hmac                 sign, then flip a bit of the HMAC
 *     --fake-hmac                32 zero bytes as the HMAC, unsigned
 *     --raw FILE                 send FILE's bytes instead of a command (the answer
 *                                awaited: --seq's, or -1's, an undecodable one's)
 *     --repeat N                 send the same bytes N times (a replay)
 *     --write FILE               write the bytes to FILE and send nothing
 *     --timeout S                wait this long for each answer (default 3)
 *
 * For each send it prints the answer as "SEQ REFUSED_COUNT REPLY" (the
 * command_seq the status carries, commands_refused, command_reply), or
 * "timeout", and exits 0 if every send got an answer. */
#include <errno.h>
#include <getopt.h>
#include <lcm/lcm.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/random.h>

#include "tofmosaic/common/clock.h"
#include "tofmosaic/bus/command.h"
#include "tofmosaic_status_t.h"

struct ctx {
	int64_t want_seq;
	bool got;
	char line[700];
};

static void on_status(const lcm_recv_buf_t *rbuf, const char *ch, const tofmosaic_status_t *s, void *ud)
{
	struct ctx *x = ud;
	/* the answer carries our seq; an undecodable command's answer -1 and a reason */
	if (s->command_seq != x->want_seq || (x->want_seq == -1 && !s->command_reply[0]))
		return;
	snprintf(x->line, sizeof(x->line), "%lld %d %s", (long long)s->command_seq, s->commands_refused,
		 s->command_reply);
	x->got = true;
}

static void *read_file(const char *path, size_t *len)
{
	FILE *f = fopen(path, "rb");
	if (!f)
		return NULL;
	static unsigned char buf[1 << 16];
	*len = fread(buf, 1, sizeof(buf), f);
	fclose(f);
	void *out = malloc(*len ? *len : 1);
	if (out)
		memcpy(out, buf, *len);
	return out;
}

int main(int argc, char **argv)
{
	static const struct option opts[] = {
		{ "url", 1, NULL, 'u' },      { "prefix", 1, NULL, 'P' },   { "code", 1, NULL, 'c' },
		{ "stops", 1, NULL, 'n' },    { "step", 1, NULL, 's' },     { "projection", 1, NULL, 'p' },
		{ "sender", 1, NULL, 'S' },   { "seq", 1, NULL, 'q' },      { "nonce", 1, NULL, 'N' },
		{ "age", 1, NULL, 'a' },      { "key", 1, NULL, 'k' },      { "bad-hmac", 0, NULL, 'b' },
		{ "fake-hmac", 0, NULL, 'f' }, { "raw", 1, NULL, 'r' },     { "repeat", 1, NULL, 'R' },
		{ "write", 1, NULL, 'w' },    { "timeout", 1, NULL, 't' },  { NULL, 0, NULL, 0 },
	};
	const char *url = "udpm://239.255.76.67:7667?ttl=0", *prefix = "TOFMOSAIC", *keyfile = NULL;
	const char *raw = NULL, *out = NULL;
	double age = 0, timeout = 3;
	bool bad = false, fake = false, seq_given = false;
	int repeat = 1, opt;
	struct cmd c = { .code = 4, .seq = 1 };
	snprintf(c.sender, sizeof(c.sender), "command_send");
	if (getrandom(&c.nonce, sizeof(c.nonce), 0) != sizeof(c.nonce))
		c.nonce = clock_utime();
	while ((opt = getopt_long(argc, argv, "", opts, NULL)) != -1) {
		switch (opt) {
		case 'u': url = optarg; break;
		case 'P': prefix = optarg; break;
		case 'c': c.code = atoi(optarg); break;
		case 'n': c.stops = atoi(optarg); break;
		case 's': c.step_deg = strtod(optarg, NULL); break;
		case 'p': snprintf(c.projection_name, sizeof(c.projection_name), "%s", optarg); break;
		case 'S': snprintf(c.sender, sizeof(c.sender), "%s", optarg); break;
		case 'q': c.seq = strtoll(optarg, NULL, 10); seq_given = true; break;
		case 'N': c.nonce = strtoll(optarg, NULL, 10); break;
		case 'a': age = strtod(optarg, NULL); break;
		case 'k': keyfile = optarg; break;
		case 'b': bad = true; break;
		case 'f': fake = true; break;
		case 'r': raw = optarg; break;
		case 'R': repeat = atoi(optarg); break;
		case 'w': out = optarg; break;
		case 't': timeout = strtod(optarg, NULL); break;
		default: return 2;
		}
	}
	c.utime = clock_utime() - (int64_t)(age * 1e6);
	uint8_t key[CMD_SECRET_MAX];
	size_t keylen = 0;
	char why[512];
	if (keyfile && cmd_secret_load(keyfile, false, 0, key, &keylen, why, sizeof(why)) < 0) {
		fprintf(stderr, "command_send: %s\n", why);
		return 1;
	}
	void *buf = NULL;
	size_t len = 0;
	struct ctx x = { .want_seq = c.seq };
	if (raw) {
		if (!(buf = read_file(raw, &len))) {
			fprintf(stderr, "command_send: %s: %s\n", raw, strerror(errno));
			return 1;
		}
		if (!seq_given)
			x.want_seq = -1;
	} else {
		c.has_hmac = fake;
		if (cmd_encode(&c, key, keylen, &buf, &len) < 0)
			return 1;
		if (bad)
			((uint8_t *)buf)[len - 1] ^= 1;
	}
	if (out) {
		FILE *f = fopen(out, "wb");
		if (!f || fwrite(buf, 1, len, f) != len || fclose(f) != 0)
			return 1;
		free(buf);
		return 0;
	}
	lcm_t *lcm = lcm_create(url);
	if (!lcm)
		return 1;
	char ch[96];
	snprintf(ch, sizeof(ch), "%s_STATUS", prefix);
	tofmosaic_status_t_subscription_t *sub = tofmosaic_status_t_subscribe(lcm, ch, on_status, &x);
	snprintf(ch, sizeof(ch), "%s_COMMAND", prefix);
	int rc = 0;
	for (int i = 0; i < repeat; i++) {
		x.got = false;
		lcm_publish(lcm, ch, buf, (unsigned)len);
		int64_t end = clock_mono_us() + (int64_t)(timeout * 1e6);
		while (!x.got && clock_mono_us() < end)
			(void)lcm_handle_timeout(lcm, 50);
		printf("%s\n", x.got ? x.line : "timeout");
		fflush(stdout);
		if (!x.got)
			rc = 1;
	}
	free(buf);
	tofmosaic_status_t_unsubscribe(lcm, sub);
	lcm_destroy(lcm);
	return rc;
}

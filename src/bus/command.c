/* command.c - command_t: safe decoding, field checks, HMAC-SHA256, the
 * replay cache, the secret file and the client's encoder.
 *
 * The bytes are walked once (wire_check, with bus/wire.h: lcm-gen 1.3.1's
 * decoder trusts the lengths on the wire) before the generated decoder
 * sees them; the decoder then does the real work into a zeroed struct,
 * cleaned up on every path. */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>

#include "bus/wire.h"
#include "tofmosaic/bus/command.h"
#include "tofmosaic/common/config.h"
#include "tofmosaic/vision/mosaic.h"
#include "tofmosaic_command_t.h"

const char *cmd_code_name(int code)
{
	static const char *const names[] = { "?", "start", "abort", "home", "status" };
	return code >= CMD_START && code <= CMD_STATUS ? names[code] : names[0];
}

int cmd_limits_from_config(const struct tm_config *cfg, struct cmd_limits *out)
{
	out->max_stops = cfg->commands.max_stops;
	out->min_step_deg = cfg->commands.min_step_deg;
	out->max_step_deg = cfg->commands.max_step_deg;
	out->projections = 0;
	char list[sizeof(cfg->commands.projections)];
	snprintf(list, sizeof(list), "%s", cfg->commands.projections);
	char *save = NULL;
	for (char *t = strtok_r(list, ", ", &save); t; t = strtok_r(NULL, ", ", &save)) {
		enum mosaic_projection p;
		if (mosaic_projection_parse(t, &p) < 0)
			return -EINVAL;
		out->projections |= 1u << p;
	}
	return 0;
}

/* The layout of command_t: fingerprint, utime, seq, nonce, sender, command,
 * stops, step_deg, projection, hmac_len, hmac. Exactly len bytes. */
static int wire_check(const uint8_t *b, size_t len, char *why, size_t whylen)
{
	size_t pos = 0;
	int rc;
	if (len > CMD_MAX_BYTES) {
		snprintf(why, whylen, "malformed command: %zu bytes, more than a command (%d)", len, CMD_MAX_BYTES);
		return -EPROTO;
	}
	if ((rc = wire_need("command", len, pos, 32, "sender", why, whylen)) < 0)
		return rc;
	pos = 32;
	if ((rc = wire_string("command", b, len, &pos, "sender", why, whylen)) < 0)
		return rc;
	if ((rc = wire_need("command", len, pos, 1 + 4 + 8, "projection", why, whylen)) < 0)
		return rc;
	pos += 1 + 4 + 8;
	if ((rc = wire_string("command", b, len, &pos, "projection", why, whylen)) < 0)
		return rc;
	if ((rc = wire_need("command", len, pos, 2, "hmac_len", why, whylen)) < 0)
		return rc;
	int64_t h = wire_be(b + pos, 2);
	pos += 2;
	if (h != 0 && h != CMD_HMAC_LEN) {
		snprintf(why, whylen, "malformed command: hmac_len %lld (0 or %d)", (long long)h, CMD_HMAC_LEN);
		return -EPROTO;
	}
	if (len - pos != (size_t)h) {
		snprintf(why, whylen, "malformed command: %zu bytes after hmac_len, expected %lld", len - pos,
			 (long long)h);
		return -EPROTO;
	}
	return 0;
}

static bool printable(const char *s)
{
	for (; *s; s++)
		if (*s < 0x20 || *s > 0x7e)
			return false;
	return true;
}

int cmd_parse(const void *buf, size_t len, const struct cmd_limits *lim, struct cmd *out, char *why,
	      size_t whylen)
{
	memset(out, 0, sizeof(*out));
	out->seq = -1;
	int rc = wire_check(buf, len, why, whylen);
	if (rc < 0)
		return rc;
	tofmosaic_command_t m;
	memset(&m, 0, sizeof(m));
	if (tofmosaic_command_t_decode(buf, 0, (int)len, &m) != (int)len) {
		/* a wrong fingerprint: another type on this channel */
		tofmosaic_command_t_decode_cleanup(&m);
		snprintf(why, whylen, "malformed command: not a tofmosaic.command_t (fingerprint)");
		return -EPROTO;
	}
	out->utime = m.utime;
	out->seq = m.seq;
	out->nonce = m.nonce;
	out->code = m.command;
	out->stops = m.stops;
	out->step_deg = m.step_deg;
	out->has_hmac = m.hmac_len == CMD_HMAC_LEN;
	if (out->has_hmac)
		memcpy(out->hmac, m.hmac, CMD_HMAC_LEN);

	rc = -EINVAL;
	size_t slen = strlen(m.sender);
	bool sender_ok = slen > 0 && slen < CMD_SENDER_MAX && printable(m.sender);
	if (sender_ok)
		memcpy(out->sender, m.sender, slen + 1);   /* for the log, even when a later field is wrong */
	if (m.seq < 0) {
		snprintf(why, whylen, "seq %lld: must not be negative", (long long)m.seq);
	} else if (!sender_ok) {
		snprintf(why, whylen, "sender: 1 to %d printable ASCII characters", CMD_SENDER_MAX - 1);
	} else if (m.command < CMD_START || m.command > CMD_STATUS) {
		snprintf(why, whylen, "command %d: unknown (1 start, 2 abort, 3 home, 4 status)", m.command);
	} else if (m.command != CMD_START && (m.stops || m.step_deg != 0.0 || m.projection[0])) {
		snprintf(why, whylen, "%s: stops, step_deg and projection are for start only", cmd_code_name(m.command));
	} else if (m.stops < 0 || m.stops > lim->max_stops) {
		snprintf(why, whylen, "stops %d: outside 1..%d ([commands] max_stops; 0 = configured)", m.stops,
			 lim->max_stops);
	} else if (!isfinite(m.step_deg) ||
		   (m.step_deg != 0.0 && (m.step_deg < lim->min_step_deg || m.step_deg > lim->max_step_deg))) {
		snprintf(why, whylen, "step_deg %g: outside %g..%g ([commands] min_step_deg, max_step_deg; 0 = configured)",
			 m.step_deg, lim->min_step_deg, lim->max_step_deg);
	} else {
		enum mosaic_projection p = 0;
		if (m.projection[0] && (strlen(m.projection) > 15 || mosaic_projection_parse(m.projection, &p) < 0 ||
					!(lim->projections & (1u << p)))) {
			snprintf(why, whylen, "projection '%.15s%s': not one of [commands] projections",
				 printable(m.projection) ? m.projection : "?", strlen(m.projection) > 15 ? "..." : "");
		} else {
			out->projection = (int)p;
			snprintf(out->projection_name, sizeof(out->projection_name), "%s", m.projection);
			rc = 0;
		}
	}
	tofmosaic_command_t_decode_cleanup(&m);
	return rc;
}

/* HMAC-SHA256 of c encoded with hmac_len = 0. */
static int mac_of(const struct cmd *c, const char *projection, const uint8_t *key, size_t keylen,
		  uint8_t mac[CMD_HMAC_LEN])
{
	tofmosaic_command_t m = {
		.utime = c->utime, .seq = c->seq, .nonce = c->nonce, .sender = (char *)c->sender,
		.command = (int8_t)c->code, .stops = c->stops, .step_deg = c->step_deg,
		.projection = (char *)projection, .hmac_len = 0, .hmac = NULL,
	};
	uint8_t buf[CMD_MAX_BYTES];
	int n = tofmosaic_command_t_encoded_size(&m);
	if (n < 0 || n > (int)sizeof(buf) || tofmosaic_command_t_encode(buf, 0, n, &m) != n)
		return -EMSGSIZE;
	unsigned maclen = 0;
	if (!HMAC(EVP_sha256(), key, (int)keylen, buf, (size_t)n, mac, &maclen) || maclen != CMD_HMAC_LEN)
		return -EIO;
	return 0;
}

int cmd_auth(const struct cmd *c, const void *buf, size_t len, const uint8_t *key, size_t keylen,
	     int64_t now_us, int64_t mono_us, int64_t max_age_us, struct cmd_replay *cache, char *why,
	     size_t whylen)
{
	if (!c->has_hmac) {
		snprintf(why, whylen, "unsigned: this daemon takes only commands with an HMAC");
		return -EPERM;
	}
	/* The signed bytes are the received ones with the hmac cut off and
	 * hmac_len 0: the projection text is taken from them as sent, not as
	 * parsed, so nothing is normalised before the check. */
	if (len < 2 + CMD_HMAC_LEN || len > CMD_MAX_BYTES) {
		snprintf(why, whylen, "malformed command: %zu bytes", len);
		return -EPROTO;
	}
	uint8_t signed_part[CMD_MAX_BYTES];
	size_t n = len - CMD_HMAC_LEN;
	memcpy(signed_part, buf, n);
	signed_part[n - 2] = signed_part[n - 1] = 0;
	uint8_t mac[CMD_HMAC_LEN];
	unsigned maclen = 0;
	if (!HMAC(EVP_sha256(), key, (int)keylen, signed_part, n, mac, &maclen) || maclen != CMD_HMAC_LEN) {
		snprintf(why, whylen, "HMAC: cannot compute");
		return -EIO;
	}
	if (CRYPTO_memcmp(mac, c->hmac, CMD_HMAC_LEN) != 0) {
		snprintf(why, whylen, "bad HMAC: not signed with this box's secret");
		return -EPERM;
	}
	/* compared against bounds, not subtracted: utime is the sender's and
	 * may be INT64_MIN (now and the window are sane) */
	if (c->utime < now_us - max_age_us || c->utime > now_us + max_age_us) {
		double age = (double)now_us - (double)c->utime;
		snprintf(why, whylen, "stale: sent %.1f s %s, more than %.0f s (clocks apart?)", fabs(age) / 1e6,
			 age > 0 ? "ago" : "ahead", (double)max_age_us / 1e6);
		return -ETIME;
	}
	/* forget the nonces whose command can no longer pass the age test:
	 * outside the window by the wall clock, and taken longer ago than the
	 * window is wide by the monotonic one (the wall clock may step back) */
	int k = 0;
	for (int i = 0; i < cache->n; i++) {
		int64_t u = cache->slot[i].utime;
		bool in_window = u >= now_us - max_age_us && u <= now_us + max_age_us;
		bool recent = mono_us - cache->slot[i].mono <= 2 * max_age_us;
		if (in_window || recent)
			cache->slot[k++] = cache->slot[i];
	}
	cache->n = k;
	for (int i = 0; i < cache->n; i++) {
		if (cache->slot[i].nonce == c->nonce) {
			snprintf(why, whylen, "replayed: nonce %lld already used by a command sent %.1f s ago",
				 (long long)c->nonce, ((double)now_us - (double)cache->slot[i].utime) / 1e6);
			return -EALREADY;
		}
	}
	if (cache->n == CMD_REPLAY_SLOTS) {
		snprintf(why, whylen, "too many commands: %d within %.0f s", CMD_REPLAY_SLOTS, (double)max_age_us / 1e6);
		return -ENOSPC;
	}
	cache->slot[cache->n].nonce = c->nonce;
	cache->slot[cache->n].utime = c->utime;
	cache->slot[cache->n].mono = mono_us;
	cache->n++;
	return 0;
}

int cmd_encode(const struct cmd *c, const uint8_t *key, size_t keylen, void **out, size_t *len)
{
	const char *proj = c->projection_name;
	uint8_t mac[CMD_HMAC_LEN];
	memcpy(mac, c->hmac, sizeof(mac));
	bool has = c->has_hmac;
	if (keylen > 0) {
		int rc = mac_of(c, proj, key, keylen, mac);
		if (rc < 0)
			return rc;
		has = true;
	}
	tofmosaic_command_t m = {
		.utime = c->utime, .seq = c->seq, .nonce = c->nonce, .sender = (char *)c->sender,
		.command = (int8_t)c->code, .stops = c->stops, .step_deg = c->step_deg,
		.projection = (char *)proj, .hmac_len = has ? CMD_HMAC_LEN : 0, .hmac = mac,
	};
	int n = tofmosaic_command_t_encoded_size(&m);
	void *b = n > 0 ? malloc((size_t)n) : NULL;
	if (!b)
		return -ENOMEM;
	if (tofmosaic_command_t_encode(b, 0, n, &m) != n) {
		free(b);
		return -EMSGSIZE;
	}
	*out = b;
	*len = (size_t)n;
	return 0;
}

/* The bits the key's own byte counts carry (n x the Shannon entropy of its
 * byte distribution): a crude bound, but a key of 16 'a's has 0 and any
 * random key of 16 bytes or more well over kSecretMinBits. */
static double secret_bits(const uint8_t *b, size_t n, int *distinct)
{
	unsigned count[256] = { 0 };
	for (size_t i = 0; i < n; i++)
		count[b[i]]++;
	double bits = 0;
	*distinct = 0;
	for (int v = 0; v < 256; v++)
		if (count[v]) {
			const double p = (double)count[v] / (double)n;
			bits -= (double)count[v] * log2(p);
			(*distinct)++;
		}
	return bits;
}

/* Whether gid is this process's group or one of its supplementary ones. */
static bool in_my_groups(gid_t gid)
{
	/* the overflow group (a file whose owner has no mapping in this user
	 * namespace, PrivateUsers=): anyone's, never ours */
	if (gid == 65534)
		return false;
	if (gid == getegid())
		return true;
	gid_t groups[256];
	int n = getgroups(256, groups);
	for (int i = 0; i < n; i++)
		if (groups[i] == gid)
			return true;
	return false;
}

int cmd_secret_load(const char *path, bool strict, uid_t owner, uint8_t *key, size_t *keylen, char *why,
		    size_t whylen)
{
	/* O_NONBLOCK: a FIFO (or a device) in its place must not hang the
	 * daemon in open(); it is refused below as not a regular file */
	int fd = open(path, O_RDONLY | O_CLOEXEC | O_NOFOLLOW | O_NOCTTY | O_NONBLOCK);
	if (fd < 0) {
		int e = errno;
		snprintf(why, whylen, "%s: %s", path, e == ELOOP ? "a symbolic link (refused)" : strerror(e));
		return -e;
	}
	struct stat st;
	int rc = 0;
	if (fstat(fd, &st) < 0) {
		rc = -errno;
		snprintf(why, whylen, "%s: %s", path, strerror(errno));
	} else if (!S_ISREG(st.st_mode)) {
		rc = -EINVAL;
		snprintf(why, whylen, "%s: not a regular file", path);
	} else if (strict && st.st_uid != 0 && st.st_uid != owner) {
		rc = -EPERM;
		snprintf(why, whylen, "%s: owned by uid %u; must be root's or the daemon's (uid %u)", path,
			 (unsigned)st.st_uid, (unsigned)owner);
	} else if (strict && ((st.st_mode & 037) || ((st.st_mode & 040) && !in_my_groups(st.st_gid)))) {
		/* group-readable is the operators' way to sign: only for a
		 * group the daemon is in itself (tofmosaic keygen makes it
		 * root:tofmosaic 0640), and never writable */
		rc = -EPERM;
		snprintf(why, whylen, "%s: mode %04o lets %s; chmod 640 %s (group: the daemon's) or 600", path,
			 (unsigned)(st.st_mode & 07777),
			 st.st_mode & 007 ? "others read it" : st.st_mode & 037 ? "its group write it"
									 : "a group the daemon is not in read it",
			 path);
	}
	ssize_t n = 0;
	uint8_t buf[CMD_SECRET_MAX + 2];
	if (rc == 0 && (n = read(fd, buf, sizeof(buf))) < 0) {
		rc = -errno;
		snprintf(why, whylen, "%s: %s", path, strerror(errno));
	}
	close(fd);
	if (rc < 0)
		return rc;
	while (n > 0 && (buf[n - 1] == '\n' || buf[n - 1] == '\r'))
		n--;
	if (n < CMD_SECRET_MIN || n > CMD_SECRET_MAX) {
		snprintf(why, whylen, "%s: the secret must be %d to %d bytes (e.g. head -c 32 /dev/urandom | base64)",
			 path, CMD_SECRET_MIN, CMD_SECRET_MAX);
		OPENSSL_cleanse(buf, sizeof(buf));
		return -EINVAL;
	}
	int distinct = 0;
	const double bits = secret_bits(buf, (size_t)n, &distinct);
	if (distinct < CMD_SECRET_MIN_DISTINCT || bits < CMD_SECRET_MIN_BITS) {
		snprintf(why, whylen,
			 "%s: the secret has too little entropy to be random (%d distinct bytes, about %.0f bits by "
			 "their counts; at least %d and %d): make one with head -c 32 /dev/urandom | base64",
			 path, distinct, bits, CMD_SECRET_MIN_DISTINCT, CMD_SECRET_MIN_BITS);
		OPENSSL_cleanse(buf, sizeof(buf));
		return -EINVAL;
	}
	memcpy(key, buf, (size_t)n);
	*keylen = (size_t)n;
	OPENSSL_cleanse(buf, sizeof(buf));
	return 0;
}

bool cmd_url_is_local(const char *url)
{
	if (strncmp(url, "memq://", 7) == 0)
		return true;
	if (strncmp(url, "udpm://", 7) != 0)
		return false;
	/* LCM's udpm defaults to ttl=0 */
	const char *q = strchr(url, '?');
	if (!q)
		return true;
	const char *ttl = NULL;
	for (const char *p = q + 1; p && *p; p = strchr(p, '&') ? strchr(p, '&') + 1 : NULL)
		if (strncmp(p, "ttl=", 4) == 0)
			ttl = p + 4;
	if (!ttl)
		return true;
	char *end;
	long v = strtol(ttl, &end, 10);
	return end != ttl && (*end == '\0' || *end == '&') && v == 0;
}

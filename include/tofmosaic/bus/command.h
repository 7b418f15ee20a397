/* command.h - command_t on PREFIX_COMMAND: the daemon's checks and the
 * client's encoder, in one place so that both sides agree on the bytes.
 *
 * A command arrives as bytes from a network nobody vouches for. cmd_parse
 * decodes them safely and checks every field against the configured limits;
 * cmd_auth checks the HMAC-SHA256 (over the message encoded with
 * hmac_len = 0), the timestamp and the nonce. Nothing here logs or acts:
 * the daemon (src/daemon/commands.c) does. */
#ifndef TOFMOSAIC_COMMAND_H
#define TOFMOSAIC_COMMAND_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <sys/types.h>

struct tm_config;

#define CMD_HMAC_LEN 32
#define CMD_SENDER_MAX 64        /* with the NUL */
#define CMD_SECRET_MIN 16        /* bytes: shorter keys are refused */
/* A key whose bytes are too few kinds or carry too few bits by their
 * counts (sixteen 'a's, "abab...") is not random: refused. */
#define CMD_SECRET_MIN_DISTINCT 8
#define CMD_SECRET_MIN_BITS 64
#define CMD_SECRET_MAX 1024
#define CMD_MAX_BYTES 4096       /* a command_t is ~100 bytes; more is not one */

enum cmd_code { CMD_START = 1, CMD_ABORT = 2, CMD_HOME = 3, CMD_STATUS = 4 };

/* What the START overrides may be ([commands] in the config). */
struct cmd_limits {
	int max_stops;
	double min_step_deg, max_step_deg;
	unsigned projections;    /* bit (1 << mosaic_projection) per allowed one */
};

/* A decoded command. stops 0, step_deg 0 and projection 0 mean "as
 * configured"; projection is a mosaic_projection otherwise. */
struct cmd {
	int64_t utime, seq, nonce;
	char sender[CMD_SENDER_MAX];
	int code;
	int stops;
	double step_deg;
	int projection;          /* parsed from projection_name */
	char projection_name[16]; /* as on the wire; what cmd_encode sends */
	bool has_hmac;
	uint8_t hmac[CMD_HMAC_LEN];
};

/* The limits the config sets. 0, or -EINVAL if [commands] projections
 * names an unknown projection (the config's check already refuses that). */
int cmd_limits_from_config(const struct tm_config *cfg, struct cmd_limits *out);

/* Decodes len bytes and checks every field against lim. 0 with *out set; or
 * -EPROTO when the bytes are no command_t (why says so, out->seq is -1), or
 * -EINVAL when a field is wrong (why names it, out->seq is the sender's).
 * Never reads past buf + len; frees what the decoder allocated. */
int cmd_parse(const void *buf, size_t len, const struct cmd_limits *lim, struct cmd *out, char *why,
	      size_t whylen);

/* The replay cache: the nonces of accepted signed commands. A nonce is
 * forgotten only when its command could pass the age test neither now
 * (utime against the wall clock) nor after any later step of the wall
 * clock within 2 x max_age of it being taken (on the monotonic clock): a
 * wall clock stepped back must not bring a replay back into the window.
 * Bounded: when every slot holds a nonce still remembered, the command
 * is refused. */
#define CMD_REPLAY_SLOTS 1024
struct cmd_replay {
	struct { int64_t nonce, utime, mono; } slot[CMD_REPLAY_SLOTS];
	int n;
};

/* Authenticates c (parsed from buf, len): the HMAC under key, |now - utime|
 * within max_age_us, and a nonce not in the cache (which then records it
 * with mono_us, the monotonic clock's now). 0, or -EPERM / -ETIME /
 * -EALREADY / -ENOSPC with the reason in why. The cache is only written
 * when everything else passed. */
int cmd_auth(const struct cmd *c, const void *buf, size_t len, const uint8_t *key, size_t keylen,
	     int64_t now_us, int64_t mono_us, int64_t max_age_us, struct cmd_replay *cache, char *why,
	     size_t whylen);

/* Encodes c (its projection_name, not projection) into a malloc'd buffer
 * (*out, *len), signed with key when keylen > 0 (c->has_hmac and c->hmac
 * are then ignored). 0 or -errno. */
int cmd_encode(const struct cmd *c, const uint8_t *key, size_t keylen, void **out, size_t *len);

/* Reads the secret from path into key (trailing newline stripped). The
 * file must be a regular file (a FIFO is refused, never waited on) and the
 * key random-looking (CMD_SECRET_MIN_*). With strict, it must be owned by
 * root or by owner, nothing for others, and at most readable by its group
 * when that group is one of this process's (the operators'). 0, or -errno
 * with the reason in why. */
int cmd_secret_load(const char *path, bool strict, uid_t owner, uint8_t *key, size_t *keylen, char *why,
		    size_t whylen);

/* Whether packets on this LCM URL can come only from this host: memq, and
 * udpm with ttl=0 (LCM's default when the URL has none). tcpq and anything
 * else may carry another host's packets. */
bool cmd_url_is_local(const char *url);

/* "start", "abort", "home", "status", or "?" */
const char *cmd_code_name(int code);

#endif

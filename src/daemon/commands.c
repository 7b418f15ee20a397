/* commands.c - commands from LCM: who may send them, and what they do.
 *
 * LCM cannot tell where a packet came from, so only the box's key can say
 * who sent one: by default every command must carry a valid HMAC-SHA256
 * under [commands] secret_file (made at install by `tofmosaic keygen`,
 * readable by root and the operators' group), a fresh utime and an unseen
 * nonce. The one exception is a status request, which changes nothing and
 * is answered with what the bus shows anyway. [commands] require_hmac =
 * false is a lab bench's opt-out, taken only on a URL that stays on this
 * host (udpm ttl=0, memq), and said loudly at every start: ttl=0 limits
 * what the daemon sends, not what it receives (README, "Commands").
 *
 * Replays: a signed command's nonce is remembered while it could pass the
 * age test (src/bus/command.c); a start, home or abort sent before this
 * daemon started is refused; and each must be newer than the last one
 * accepted, a mark kept in [commands] seen_file across restarts
 * (a box without a real-time clock may boot with its clock behind).
 *
 * Every command gets one answer: a status_t with its seq and "accepted" or
 * the reason it was refused; under a flood, as many as the limits below
 * allow. A refused command changes nothing. */
#include <errno.h>
#include <limits.h>
#include <lcm/lcm.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <openssl/crypto.h>

#include "daemon/commands.h"
#include "daemon/scan.h"
#include "tofmosaic/bus/bus.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/bus/command.h"
#include "tofmosaic/common/config.h"
#include "tofmosaic/common/log.h"
#include "tofmosaic/store/store.h"
#include "tofmosaic/turntable/turntable.h"

#define RECENT 16	/* decided commands kept, per ring, to answer their copies */

struct daemon_commands {
	const struct tm_config *cfg;
	struct bus *bus;
	struct scan_ctl *scan;
	struct tt *tt;
	lcm_subscription_t *sub;
	bool accept;            /* false: the URL reaches other hosts and network = false */
	bool need_auth;
	uint8_t key[CMD_SECRET_MAX];
	size_t keylen;
	char no_key[400];       /* why there is no key when one is needed ("": there is one) */
	struct cmd_replay replay;
	int64_t started_mono_us;
	/* the newest signed start, home or abort accepted, this run or an earlier
	 * one (seen_file): a replay of one is never newer */
	int64_t newest_motion_us;
	/* commands in the current second: a flood (hostile or a runaway
	 * script) must not fill the journal or turn every packet into a
	 * status on the network; what is not said is counted and summed up */
	int64_t window_us;
	struct budget {
		int logged, answered, unlogged, unanswered;
	} refusals, accepts;
	struct recent {
		uint8_t *bytes;
		size_t len;
		char reply[512];
		bool ok;
	} recent[2][RECENT];	/* [0] start, abort, home; [1] status requests */
	unsigned nrecent[2];
};

#define REFUSALS_LOGGED_PER_S 5
#define REFUSALS_ANSWERED_PER_S 50
#define ACCEPTED_LOGGED_PER_S 10
#define ACCEPTED_ANSWERED_PER_S 50	/* apart from refusals: a flood of those starves no client */

/* Within the budget's limit for this second: spend one; else count one
 * that was not said. */
static bool spend(int *used, int *over, int limit)
{
	if (*used < limit) {
		(*used)++;
		return true;
	}
	(*over)++;
	return false;
}

/* Closes the second that is over, if it is: what was not said in it is
 * summed up in one line. Called for every command and from the status
 * timer (dcmd_tick), so a flood's last second is reported when it ends,
 * not at the next command. */
static void close_window(struct daemon_commands *dc)
{
	int64_t now = clock_mono_us();
	if (now - dc->window_us < 1000000)
		return;
	double secs = (double)(now - dc->window_us) / 1e6;
	const struct budget *r = &dc->refusals, *a = &dc->accepts;
	if (r->unlogged || r->unanswered)
		log_warn("commands: %d more refused in the last %.1f s not logged, %d not answered (a flood?)",
			 r->unlogged, secs, r->unanswered);
	if (a->unlogged || a->unanswered)
		log_warn("commands: %d more accepted in the last %.1f s not logged, %d not answered (a runaway script?)",
			 a->unlogged, secs, a->unanswered);
	dc->window_us = now;
	dc->refusals = dc->accepts = (struct budget){ 0 };
}

void dcmd_tick(struct daemon_commands *dc)
{
	if (dc)
		close_window(dc);
}

/* A refusal: logged and answered, up to the rates above; always counted
 * (status_t.commands_refused). */
static void refused(struct daemon_commands *dc, int64_t seq, const char *logline, const char *why)
{
	struct budget *b = &dc->refusals;
	close_window(dc);
	if (spend(&b->logged, &b->unlogged, REFUSALS_LOGGED_PER_S))
		log_warn("%s", logline);
	if (spend(&b->answered, &b->unanswered, REFUSALS_ANSWERED_PER_S))
		scanctl_publish_reply(dc->scan, seq, why, true);
	else
		scanctl_count_refused(dc->scan);
}

static void refuse(struct daemon_commands *dc, const struct cmd *c, const char *why)
{
	char line[768];
	snprintf(line, sizeof(line), "command %s (seq %lld) from %.63s refused: %.600s", cmd_code_name(c->code),
		 (long long)c->seq, c->sender[0] ? c->sender : "?", why);
	refused(dc, c->seq, line, why);
}

static bool busy(enum scan_state s)
{
	return s != SCAN_IDLE && s != SCAN_ERROR && s != SCAN_NO_CAMERA;
}

/* What a command decided, kept to answer its retransmissions: the client
 * sends the same bytes again while no answer comes (UDP loses packets,
 * most under a flood), and a start whose "accepted" was lost must not be
 * refused as "busy" by its own second copy, nor a signed one as replayed. */
static void remember(struct daemon_commands *dc, enum cmd_code code, const void *data, size_t len,
		     const char *reply, bool ok)
{
	/* status requests in a ring of their own: pollers must not churn out
	 * the start whose answer a client is still waiting for */
	int ring = code == CMD_STATUS;
	struct recent *r = &dc->recent[ring][dc->nrecent[ring]++ % RECENT];
	free(r->bytes);
	r->bytes = malloc(len);
	r->len = r->bytes ? len : 0;
	if (r->bytes)
		memcpy(r->bytes, data, len);
	snprintf(r->reply, sizeof(r->reply), "%s", reply);
	r->ok = ok;
}

static const struct recent *recalled(const struct daemon_commands *dc, const void *data, size_t len)
{
	for (int ring = 0; ring < 2; ring++)
		for (int i = 0; i < RECENT; i++) {
			const struct recent *r = &dc->recent[ring][i];
			if (r->bytes && r->len == len && memcmp(r->bytes, data, len) == 0)
				return r;
		}
	return NULL;
}

/* An accepted command's answer (log: first time, not a copy), within the
 * limits above: only status requests can come fast enough to meet them. */
static void accepted(struct daemon_commands *dc, const struct cmd *c, const char *reply, bool log)
{
	struct budget *b = &dc->accepts;
	close_window(dc);
	if (log && spend(&b->logged, &b->unlogged, ACCEPTED_LOGGED_PER_S))
		log_info("command %s (seq %lld) from %.63s: accepted", cmd_code_name(c->code), (long long)c->seq,
			 c->sender);
	if (spend(&b->answered, &b->unanswered, ACCEPTED_ANSWERED_PER_S))
		scanctl_publish_reply(dc->scan, c->seq, reply, false);
}

/* The wall-clock time of this daemon's start as the wall clock now
 * reads it: a step of the clock since then moves it along. */
static int64_t started_us(const struct daemon_commands *dc)
{
	return clock_utime() - (clock_mono_us() - dc->started_mono_us);
}

static bool is_motion(int code)
{
	return code == CMD_START || code == CMD_HOME || code == CMD_ABORT;
}

/* A signed command that moves the table or stops it must have been sent
 * after this daemon started, and after the newest one taken (by this
 * daemon or, through seen_file, an earlier one): an abort replayed would
 * stop the operator's next scan. */
static bool new_enough(const struct daemon_commands *dc, const struct cmd *c, char *why, size_t whylen)
{
	if (!is_motion(c->code))
		return true;
	int64_t start = started_us(dc);
	if (c->utime < start) {
		snprintf(why, whylen, "sent %.1f s before this daemon started: a replay, or sent while it restarted "
			 "(send it again)", (double)(start - c->utime) / 1e6);
		return false;
	}
	if (c->utime <= dc->newest_motion_us) {
		double ahead = ((double)dc->newest_motion_us - (double)clock_utime()) / 1e6;
		if (ahead > dc->cfg->commands.max_age_s)
			/* the mark itself is wrong (kept while the clock ran ahead):
			 * say where it is, or nothing would move until the clock
			 * catches up */
			snprintf(why, whylen, "not newer than the last start, home or abort this box took, which was sent "
				 "%.0f s ahead of this clock: if the clock was wrong then, remove %.200s", ahead,
				 dc->cfg->commands.seen_file);
		else
			snprintf(why, whylen, "not newer than the last start, home or abort this box took (%.3f s before "
				 "it): a replay, or this client's clock behind the one that sent that",
				 (double)(dc->newest_motion_us - c->utime) / 1e6);
		return false;
	}
	return true;
}

/* Records a start, home or abort's time, here and in seen_file, before it is
 * acted on. A file that cannot be written costs only the mark's survival
 * across a restart (the command is still taken: it may be the one that
 * frees the disk); the warning says so. */
static void keep_newest(struct daemon_commands *dc, int64_t utime)
{
	if (utime > dc->newest_motion_us)
		dc->newest_motion_us = utime;
	const char *file = dc->cfg->commands.seen_file;
	if (!file[0])
		return;
	char text[32];
	int n = snprintf(text, sizeof(text), "%lld\n", (long long)dc->newest_motion_us);
	int rc = store_write_atomic(file, text, (size_t)n, dc->cfg->store.fsync);
	if (rc < 0)
		log_warn("commands: [commands] seen_file %s: %s; a restart will not know this command was taken",
			 file, strerror(-rc));
}

/* The mark an earlier run left: 0 when there is none; a file that is not
 * one number is said and ignored (the age test and the nonces still
 * hold). */
static void load_newest(struct daemon_commands *dc)
{
	const char *file = dc->cfg->commands.seen_file;
	char *text = NULL;
	size_t len = 0;
	if (!file[0])
		return;
	int rc = store_read_file(file, 64, &text, &len);
	if (rc == -ENOENT)
		return;
	char *end = NULL;
	long long v = rc == 0 ? strtoll(text, &end, 10) : 0;
	if (rc < 0 || end == text || (*end && *end != '\n') || v < 0)
		log_warn("commands: [commands] seen_file %s: %s; ignored", file,
			 rc < 0 ? strerror(-rc) : "not a time in microseconds");
	else {
		dc->newest_motion_us = v;
		double ahead = ((double)v - (double)clock_utime()) / 1e6;
		if (ahead > 0)
			log_warn("commands: the last start, home or abort taken was sent %.0f s ahead of this clock: until "
				 "the clock passes it, those are refused (remove %s if that clock was wrong)",
				 ahead, file);
	}
	free(text);
}

static void act(struct daemon_commands *dc, const struct cmd *c, const void *data, size_t len)
{
	char why[512] = "";
	int rc;
	enum scan_state s = scanctl_state(dc->scan);
	if (c->has_hmac && is_motion(c->code))
		keep_newest(dc, c->utime);
	switch (c->code) {
	case CMD_START: {
		struct scan_request req = { .stops = c->stops, .step_deg = c->step_deg, .projection = c->projection };
		(void)scanctl_start(dc->scan, &req, why, sizeof(why));
		break;
	}
	case CMD_ABORT:
		if (!busy(s)) {
			snprintf(why, sizeof(why), "nothing to abort: no scan is running");
			break;
		}
		/* who sent it is the journal's (the accepted line), not the
		 * status's: the bus may reach the LAN */
		scanctl_abort(dc->scan, "abort command");
		break;
	case CMD_HOME:
		if (busy(s))
			snprintf(why, sizeof(why), "busy: the table is %s; abort first", scan_state_name(s));
		else if ((rc = tt_home(dc->tt)) < 0) {
			char tw[160];
			snprintf(why, sizeof(why), "turntable %s: home: %s", tt_name(dc->tt),
				 tt_error(dc->tt, rc, tw, sizeof(tw)));
		}
		break;
	case CMD_STATUS:
		break;
	}
	remember(dc, c->code, data, len, why[0] ? why : "accepted", !why[0]);
	if (why[0]) {
		refuse(dc, c, why);
		return;
	}
	accepted(dc, c, "accepted", true);
}

static void on_command(const lcm_recv_buf_t *rbuf, const char *channel, void *ud)
{
	struct daemon_commands *dc = ud;
	char why[512];
	struct cmd c;
	struct cmd_limits lim;
	if (cmd_limits_from_config(dc->cfg, &lim) < 0) {
		/* the config's check makes this unreachable; refuse rather than guess */
		memset(&lim, 0, sizeof(lim));
	}
	int rc = cmd_parse(rbuf->data, rbuf->data_size, &lim, &c, why, sizeof(why));
	if (rc == -EPROTO) {
		/* no seq to answer: the reply says -1 and what was wrong */
		char line[768];
		snprintf(line, sizeof(line), "command on %.96s: %.600s (%u bytes), refused", channel, why,
			 rbuf->data_size);
		refused(dc, -1, line, why);
		return;
	}
	/* a retransmission of a command already decided: its answer again,
	 * nothing done twice (exact bytes: a signed one was checked then) */
	const struct recent *r = rc == 0 ? recalled(dc, rbuf->data, rbuf->data_size) : NULL;
	if (r) {
		if (r->ok) {
			accepted(dc, &c, r->reply, false);
		} else {
			/* a copy of a refusal is a refusal: counted, and answered
			 * and logged only within the flood limits */
			char line[768];
			snprintf(line, sizeof(line), "command %s (seq %lld) from %.63s refused again: %.600s",
				 cmd_code_name(c.code), (long long)c.seq, c.sender[0] ? c.sender : "?", r->reply);
			refused(dc, c.seq, line, r->reply);
		}
		return;
	}
	/* who may send comes before what was sent */
	if (!dc->accept) {
		refuse(dc, &c, "commands from the network are disabled ([commands] network = false)");
		return;
	}
	/* a status request changes nothing: it may come unsigned */
	bool open_request = c.code == CMD_STATUS && !c.has_hmac;
	if (!open_request && (dc->need_auth || c.has_hmac)) {
		if (!dc->keylen) {
			refuse(dc, &c, dc->no_key[0] ? dc->no_key : "no key: [commands] secret_file is not set");
			return;
		}
		char awhy[400];
		if (cmd_auth(&c, rbuf->data, rbuf->data_size, dc->key, dc->keylen, clock_utime(), clock_mono_us(),
			     (int64_t)(dc->cfg->commands.max_age_s * 1e6), &dc->replay, awhy, sizeof(awhy)) < 0 ||
		    !new_enough(dc, &c, awhy, sizeof(awhy))) {
			refuse(dc, &c, awhy);
			return;
		}
	}
	if (rc < 0) {
		refuse(dc, &c, why);
		return;
	}
	act(dc, &c, rbuf->data, rbuf->data_size);
}

struct daemon_commands *dcmd_new(const struct tm_config *cfg, struct bus *bus, struct scan_ctl *scan,
				 struct tt *tt, char *err, size_t errlen)
{
	struct daemon_commands *dc = calloc(1, sizeof(*dc));
	if (!dc) {
		snprintf(err, errlen, "commands: out of memory");
		errno = ENOMEM;
		return NULL;
	}
	dc->cfg = cfg;
	dc->bus = bus;
	dc->scan = scan;
	dc->tt = tt;
	dc->started_mono_us = clock_mono_us();
	bool local = cmd_url_is_local(cfg->lcm.url);
	dc->accept = local || cfg->commands.network;
	dc->need_auth = cfg->commands.require_hmac || !local;
	const char *file = cfg->commands.secret_file;
	if (dc->accept && dc->need_auth && !file[0])
		snprintf(dc->no_key, sizeof(dc->no_key), "no key: [commands] secret_file is empty; every command "
			 "must be signed (tofmosaic keygen makes the key)");
	if (file[0]) {
		char why[512], cred[PATH_MAX];
		/* A root-only key (mode 0600) is handed over by a drop-in's
		 * LoadCredential=NAME:PATH as $CREDENTIALS_DIRECTORY/NAME (the
		 * daemon's, mode 0400). A credential named as the file is
		 * taken in its place. */
		const char *cdir = getenv("CREDENTIALS_DIRECTORY");
		const char *base = strrchr(file, '/') ? strrchr(file, '/') + 1 : file;
		if (cdir && cdir[0] && base[0] && (size_t)snprintf(cred, sizeof(cred), "%s/%s", cdir, base) < sizeof(cred) &&
		    access(cred, F_OK) == 0) {
			log_info("commands: the secret from the credential %s", cred);
			file = cred;
		}
		int rc = cmd_secret_load(file, true, geteuid(), dc->key, &dc->keylen, why, sizeof(why));
		if (rc == -ENOENT && dc->need_auth) {
			/* no key yet: the daemon runs (the button is not on the
			 * bus), and every command says what is missing */
			snprintf(dc->no_key, sizeof(dc->no_key),
				 "no key: [commands] secret_file %.300s; `tofmosaic keygen` makes it", why);
			if (strncmp(cfg->lcm.url, "memq://", 7) != 0) /* memq: nobody else can send */
				log_warn("commands: %s: every command on the bus is refused until it exists (then "
					 "restart)", dc->no_key);
		} else if (rc < 0 && rc != -ENOENT) {
			snprintf(err, errlen, "commands: [commands] secret_file %s", why);
			dcmd_free(dc);
			errno = -rc;
			return NULL;
		}
	}
	load_newest(dc);
	char ch[96];
	bus_channel(bus, "COMMAND", ch, sizeof(ch));
	if (!(dc->sub = lcm_subscribe(bus_lcm(bus), ch, on_command, dc))) {
		snprintf(err, errlen, "commands: cannot subscribe to %s", ch);
		dcmd_free(dc);
		errno = EIO;
		return NULL;
	}
	if (!dc->accept)
		log_info("commands: %s refuses them: [lcm] url %s reaches other hosts and [commands] network = false",
			 ch, cfg->lcm.url);
	else if (dc->need_auth)
		log_info("commands: on %s, each signed (HMAC-SHA256) with the box's key, fresh and unreplayed", ch);
	else
		log_warn("commands: on %s UNSIGNED commands are taken ([commands] require_hmac = false): any user of "
			 "this host, and any host whose packets reach %s, can start, abort and home the table", ch,
			 cfg->lcm.url);
	return dc;
}

void dcmd_free(struct daemon_commands *dc)
{
	if (!dc)
		return;
	if (dc->sub)
		lcm_unsubscribe(bus_lcm(dc->bus), dc->sub);
	OPENSSL_cleanse(dc->key, sizeof(dc->key));
	for (int ring = 0; ring < 2; ring++)
		for (int i = 0; i < RECENT; i++)
			free(dc->recent[ring][i].bytes);
	free(dc);
}

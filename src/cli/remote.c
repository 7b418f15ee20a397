/* remote.c - tofmosaic scan | abort | home | status | watch | list: the
 * daemon driven over LCM, and the scans it left on disk.
 *
 * Each reads the daemon's config (--config FILE, else the default file if
 * it exists) for the LCM URL, the channel prefix, the store root and the
 * secret; a command is signed when a secret is configured and readable.
 * A command is answered by one status_t carrying its seq.
 *
 * Exit codes (README, "The tofmosaic client"):
 *   0 done, 1 refused or failed, 2 usage or a bad config,
 *   3 no daemon answered within --timeout, 4 the scan failed or was aborted,
 *   5 every frame taken but the registration or the mosaic failed,
 *   130 interrupted (Ctrl-C) while a scan goes on. */
#include <dirent.h>
#include <errno.h>
#include <getopt.h>
#include <jansson.h>
#include <lcm/lcm.h>
#include <openssl/crypto.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/random.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "tofmosaic/bus/status_wire.h"
#include "cli/commands.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/bus/command.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/vision/mosaic.h"
#include "tofmosaic/store/store.h"
#include "tofmosaic/store/registration.h"
#include "tofmosaic_status_t.h"

enum { EXIT_DONE = 0, EXIT_FAILED = 1, EXIT_USAGE = 2, EXIT_NO_DAEMON = 3, EXIT_SCAN_FAILED = 4,
       EXIT_NOT_PROCESSED = 5, EXIT_INTERRUPTED = 130 };

struct client {
	const char *name;            /* the subcommand, for messages */
	struct tm_config cfg;
	bool json;
	double timeout_s;
	int count;                   /* watch: statuses to print, 0 = until Ctrl-C */
	struct cmd cmd;              /* start overrides */
	lcm_t *lcm;
	bool said_bad;               /* a malformed status was reported */
	lcm_subscription_t *sub;     /* raw bytes: walked by status_decode before decoding */
	char status_ch[96], command_ch[96];
	uint8_t key[CMD_SECRET_MAX];
	size_t keylen;
	tofmosaic_status_t *st;      /* the latest status */
	bool got;
};

static volatile sig_atomic_t interrupted;

static void on_sigint(int sig)
{
	interrupted = 1;
}

static void usage(FILE *out, const char *name)
{
	const bool is_list = strcmp(name, "list") == 0;   /* reads the disk: no daemon, no timeout */
	fprintf(out, "usage: tofmosaic %s [--config FILE]%s", name, is_list ? "" : " [--timeout S]");
	if (strcmp(name, "scan") == 0)
		fprintf(out, " [--stops N] [--step DEG] [--projection P]");
	if (strcmp(name, "watch") == 0)
		fprintf(out, " [--count N]");
	fprintf(out, " [--json]\n");
	if (is_list)
		fprintf(out, "exit: 0 done, 1 failed, 2 usage\n");
	else
		fprintf(out, "exit: 0 done, 1 refused or failed, 2 usage, 3 no daemon answered within --timeout (default 5 s),\n"
			"      4 the scan failed or was aborted, 5 every frame taken but not processed\n");
}

static bool parse_double(const char *s, double *out)
{
	char *end;
	errno = 0;
	*out = strtod(s, &end);
	return errno == 0 && end != s && !*end && isfinite(*out);
}

/* Options and config. 0, or an exit code. */
static int setup(struct client *cl, int argc, char **argv)
{
	static const struct option opts[] = {
		{ "config", required_argument, NULL, 'c' }, { "timeout", required_argument, NULL, 't' },
		{ "json", no_argument, NULL, 'j' },          { "stops", required_argument, NULL, 'n' },
		{ "step", required_argument, NULL, 's' },    { "projection", required_argument, NULL, 'p' },
		{ "count", required_argument, NULL, 'k' },   { "help", no_argument, NULL, 'h' },
		{ NULL, 0, NULL, 0 },
	};
	const char *config = NULL;
	bool is_scan = strcmp(cl->name, "scan") == 0, is_watch = strcmp(cl->name, "watch") == 0;
	cl->timeout_s = 5;
	int opt;
	double v;
	optind = 1;
	while ((opt = getopt_long(argc, argv, "c:t:jh", opts, NULL)) != -1) {
		switch (opt) {
		case 'c': config = optarg; break;
		case 'j': cl->json = true; break;
		case 't':
			if (strcmp(cl->name, "list") == 0) {
				fprintf(stderr, "tofmosaic list: --timeout: list reads the disk, it asks no daemon\n");
				return EXIT_USAGE;
			}
			if (!parse_double(optarg, &cl->timeout_s) || cl->timeout_s <= 0 || cl->timeout_s > 86400) {
				fprintf(stderr, "tofmosaic %s: --timeout %s: expected seconds > 0\n", cl->name, optarg);
				return EXIT_USAGE;
			}
			break;
		case 'n':
			if (!is_scan || !parse_double(optarg, &v) || v < 1 || v > 100000 || v != floor(v)) {
				fprintf(stderr, "tofmosaic %s: --stops %s: expected a whole number of stops\n", cl->name,
					optarg);
				return EXIT_USAGE;
			}
			cl->cmd.stops = (int)v;
			break;
		case 's':
			if (!is_scan || !parse_double(optarg, &cl->cmd.step_deg) || cl->cmd.step_deg <= 0) {
				fprintf(stderr, "tofmosaic %s: --step %s: expected degrees > 0\n", cl->name, optarg);
				return EXIT_USAGE;
			}
			break;
		case 'p': {
			enum mosaic_projection p;
			if (!is_scan || mosaic_projection_parse(optarg, &p) < 0) {
				fprintf(stderr, "tofmosaic %s: --projection %s: cylindrical, spherical or planar\n",
					cl->name, optarg);
				return EXIT_USAGE;
			}
			snprintf(cl->cmd.projection_name, sizeof(cl->cmd.projection_name), "%s", optarg);
			break;
		}
		case 'k':
			if (!is_watch || !parse_double(optarg, &v) || v < 1 || v > 1e9 || v != floor(v)) {
				fprintf(stderr, "tofmosaic %s: --count %s: expected a number of statuses\n", cl->name, optarg);
				return EXIT_USAGE;
			}
			cl->count = (int)v;
			break;
		case 'h': usage(stdout, cl->name); return -1;
		default: usage(stderr, cl->name); return EXIT_USAGE;
		}
	}
	if (optind < argc) {
		fprintf(stderr, "tofmosaic %s: unexpected argument '%s'\n", cl->name, argv[optind]);
		usage(stderr, cl->name);
		return EXIT_USAGE;
	}
	char err[512];
	int nerr = 0;
	cfg_defaults(&cl->cfg);
	if (!config && access(TM_DEFAULT_CONFIG, R_OK) == 0)
		config = TM_DEFAULT_CONFIG;
	if (config && cfg_load(&cl->cfg, config, err, sizeof(err), &nerr) < 0) {
		fprintf(stderr, "tofmosaic %s: %s\n", cl->name, err);
		return EXIT_USAGE;
	}
	return 0;
}

/* A status from the network: anyone on the LAN may send one, so its bytes
 * are walked before they are decoded; a bad one is skipped, said once. */
static void on_status(const lcm_recv_buf_t *rbuf, const char *channel, void *ud)
{
	struct client *cl = ud;
	tofmosaic_status_t m;
	char why[256];
	if (status_decode(rbuf->data, rbuf->data_size, &m, why, sizeof(why)) < 0) {
		if (!cl->said_bad)
			fprintf(stderr, "tofmosaic %s: %s: %s, ignoring\n", cl->name, channel, why);
		cl->said_bad = true;
		return;
	}
	if (cl->st)
		tofmosaic_status_t_destroy(cl->st);
	cl->st = tofmosaic_status_t_copy(&m);
	tofmosaic_status_t_decode_cleanup(&m);
	cl->got = cl->st != NULL;
}

/* LCM up and the status channel subscribed. 0 or an exit code. */
static int connect_bus(struct client *cl)
{
	if (!(cl->lcm = lcm_create(cl->cfg.lcm.url))) {
		fprintf(stderr, "tofmosaic %s: cannot open LCM at '%s'\n", cl->name, cl->cfg.lcm.url);
		return EXIT_FAILED;
	}
	snprintf(cl->status_ch, sizeof(cl->status_ch), "%s_STATUS", cl->cfg.lcm.channel_prefix);
	snprintf(cl->command_ch, sizeof(cl->command_ch), "%s_COMMAND", cl->cfg.lcm.channel_prefix);
	if (!(cl->sub = lcm_subscribe(cl->lcm, cl->status_ch, on_status, cl))) {
		fprintf(stderr, "tofmosaic %s: cannot subscribe to %s\n", cl->name, cl->status_ch);
		return EXIT_FAILED;
	}
	return 0;
}

static void disconnect(struct client *cl)
{
	if (cl->st)
		tofmosaic_status_t_destroy(cl->st);
	if (cl->sub)
		lcm_unsubscribe(cl->lcm, cl->sub);
	if (cl->lcm)
		lcm_destroy(cl->lcm);
	OPENSSL_cleanse(cl->key, sizeof(cl->key));
}

/* Waits for the next status. 1 got one, 0 timed out, -1 interrupted. */
static int next_status(struct client *cl, double timeout_s)
{
	int64_t end = clock_mono_us() + (int64_t)(timeout_s * 1e6);
	cl->got = false;
	while (!cl->got) {
		if (interrupted)
			return -1;
		int64_t left = end - clock_mono_us();
		if (left <= 0)
			return 0;
		(void)lcm_handle_timeout(cl->lcm, (int)(left / 1000) + 1);
	}
	return 1;
}

static int64_t random64(void)
{
	int64_t v = 0;
	if (getrandom(&v, sizeof(v), 0) != sizeof(v))
		v = clock_utime() ^ ((int64_t)getpid() << 40);
	return v;
}

/* Sends command code (with cl->cmd's overrides for start) and waits for
 * its answer. 0 accepted, or an exit code with the reason printed. */
static int send_command(struct client *cl, int code)
{
	char why[512] = "";
	/* what the daemon with this config asks for: every command but a
	 * status request signed (src/daemon/commands.c) */
	const bool must_sign = code != CMD_STATUS &&
			       (cl->cfg.commands.require_hmac || !cmd_url_is_local(cl->cfg.lcm.url));
	cl->keylen = 0;
	int krc = -ENOENT;
	if (cl->cfg.commands.secret_file[0]) {
		krc = cmd_secret_load(cl->cfg.commands.secret_file, false, 0, cl->key, &cl->keylen, why, sizeof(why));
		struct stat st;
		if (krc < 0)
			cl->keylen = 0;
		else if (stat(cl->cfg.commands.secret_file, &st) == 0 && (st.st_mode & S_IROTH))
			/* signed, but anyone on this host could sign as well */
			fprintf(stderr,
				"tofmosaic %s: warning: the secret %s is readable by every user of this host (mode %04o): "
				"any of them can command the box; chmod o-r it (operators read it through their group)\n",
				cl->name, cl->cfg.commands.secret_file, (unsigned)(st.st_mode & 07777));
	} else {
		snprintf(why, sizeof(why), "[commands] secret_file is empty");
	}
	if (krc < 0 && must_sign) {
		fprintf(stderr,
			"tofmosaic %s: cannot sign the command, and the box takes only signed ones: %s\n"
			"  Root and the key's group (tofmosaic) may command the box: sudo usermod -aG tofmosaic $USER, "
			"then log in again%s\n",
			cl->name, why, krc == -ENOENT ? "; a box without a key: sudo tofmosaic keygen" : "");
		return EXIT_FAILED;
	}
	if (krc < 0 && code != CMD_STATUS)
		fprintf(stderr, "tofmosaic %s: the secret: %s; sending the command unsigned (require_hmac = false)\n",
			cl->name, why);
	struct cmd c = cl->cmd;
	c.code = code;
	c.utime = clock_utime();
	c.seq = random64() & INT64_MAX;
	c.nonce = random64();
	char host[32] = "?";
	(void)gethostname(host, sizeof(host) - 1);
	snprintf(c.sender, sizeof(c.sender), "tofmosaic %s, pid %d on %.24s", cl->name, (int)getpid(), host);
	for (char *p = c.sender; *p; p++)
		if (*p < 0x20 || *p > 0x7e)
			*p = '?';
	void *buf = NULL;
	size_t len = 0;
	int rc = cmd_encode(&c, cl->key, cl->keylen, &buf, &len);
	if (rc < 0) {
		fprintf(stderr, "tofmosaic %s: encoding the command: %s\n", cl->name, strerror(-rc));
		return EXIT_FAILED;
	}
	rc = lcm_publish(cl->lcm, cl->command_ch, buf, (unsigned)len);
	if (rc < 0) {
		free(buf);
		fprintf(stderr, "tofmosaic %s: publishing on %s failed\n", cl->name, cl->command_ch);
		return EXIT_FAILED;
	}
	/* UDP may lose the command or its answer (most under a flood): the same
	 * bytes again every RESEND_S while none came; the daemon answers a copy
	 * of a command it already decided with that decision, doing nothing twice */
	const double RESEND_S = 0.5;
	int64_t end = clock_mono_us() + (int64_t)(cl->timeout_s * 1e6);
	int64_t resend = clock_mono_us() + (int64_t)(RESEND_S * 1e6);
	for (;;) {
		int64_t now = clock_mono_us();
		if (now >= end) {
			free(buf);
			fprintf(stderr, "tofmosaic %s: no daemon answered on %s within %g s (LCM %s)\n", cl->name,
				cl->status_ch, cl->timeout_s, cl->cfg.lcm.url);
			return EXIT_NO_DAEMON;
		}
		if (now >= resend) {
			(void)lcm_publish(cl->lcm, cl->command_ch, buf, (unsigned)len);
			resend = now + (int64_t)(RESEND_S * 1e6);
		}
		int64_t until = (resend < end ? resend : end) - now;
		int got = next_status(cl, (double)until / 1e6);
		if (got < 0) {
			free(buf);
			return EXIT_INTERRUPTED;
		}
		if (got == 0 || cl->st->command_seq != c.seq)
			continue;
		free(buf);
		if (strcmp(cl->st->command_reply, "accepted") == 0)
			return 0;
		if (!cl->json)
			fprintf(stderr, "tofmosaic %s: refused: %s\n", cl->name, cl->st->command_reply);
		return EXIT_FAILED;
	}
}

static const char *health_name(int h)
{
	static const char *const names[] = { "ok", "degraded", "failed", "absent" };
	return h >= 0 && h < 4 ? names[h] : "?";
}

static json_t *status_json(const tofmosaic_status_t *s)
{
	json_t *parts = json_array();
	for (int i = 0; i < s->nparts; i++)
		json_array_append_new(parts, json_pack("{s:s, s:s, s:s}", "name", s->part_name[i], "health",
						       health_name(s->part_health[i]), "detail", s->part_detail[i]));
	return json_pack("{s:I, s:I, s:i, s:s, s:s, s:s, s:i, s:i, s:f, s:s, s:I, s:s, s:i, s:i, s:i, s:i, s:i, s:i, s:o}",
			 "utime", (json_int_t)s->utime, "seq", (json_int_t)s->seq, "state", s->state, "state_name",
			 s->state_name, "scan_id", s->scan_id, "scan_dir", s->scan_dir, "frames_done", s->frames_done,
			 "frames_planned", s->frames_planned, "angle_deg", s->angle_deg, "last_error", s->last_error,
			 "command_seq", (json_int_t)s->command_seq, "command_reply", s->command_reply,
			 "scans_completed", s->scans_completed, "scans_failed", s->scans_failed, "scans_unprocessed",
			 s->scans_unprocessed, "frames_published",
			 s->frames_published, "frames_dropped", s->frames_dropped, "commands_refused",
			 s->commands_refused, "parts", parts);
}

static void print_json(json_t *j)
{
	char *text = j ? json_dumps(j, JSON_COMPACT) : NULL;
	if (text)
		printf("%s\n", text);
	free(text);
	json_decref(j);
	fflush(stdout);
}

static void print_status(const tofmosaic_status_t *s)
{
	printf("state       %s\n", s->state_name);
	if (s->scan_id[0])
		printf("scan        %s  %d/%d frames\ndirectory   %s\n", s->scan_id, s->frames_done, s->frames_planned,
		       s->scan_dir);
	printf("turntable   %.2f°\n", s->angle_deg);
	if (s->last_error[0])
		printf("last error  %s\n", s->last_error);
	printf("counters    %d scans completed (%d of them not processed), %d failed; %d frames published, %d dropped; "
	       "%d commands refused\n",
	       s->scans_completed, s->scans_unprocessed, s->scans_failed, s->frames_published, s->frames_dropped,
	       s->commands_refused);
	for (int i = 0; i < s->nparts; i++)
		printf("%-11s %s%s%s\n", s->part_name[i], health_name(s->part_health[i]), s->part_detail[i][0] ? ": " : "",
		       s->part_detail[i]);
}

static void print_line(const tofmosaic_status_t *s)
{
	time_t t = (time_t)(s->utime / 1000000);
	struct tm tm;
	char stamp[16];
	localtime_r(&t, &tm);
	strftime(stamp, sizeof(stamp), "%H:%M:%S", &tm);
	printf("%s %-10s", stamp, s->state_name);
	if (s->scan_id[0])
		printf(" scan %s %d/%d", s->scan_id, s->frames_done, s->frames_planned);
	printf(" %.2f°", s->angle_deg);
	if (s->command_seq >= 0 || s->command_reply[0])
		printf(" reply(%lld): %s", (long long)s->command_seq, s->command_reply);
	if (s->last_error[0])
		printf(" error: %s", s->last_error);
	printf("\n");
	fflush(stdout);
}

static bool scanning(int state)
{
	return state >= 1 && state <= 5;   /* homing .. finishing */
}

static void progress(const struct client *cl, const tofmosaic_status_t *s, bool tty, int *last_state,
		     int *last_done)
{
	if (cl->json)
		return;
	if (tty) {
		enum { W = 30 };
		int n = s->frames_planned > 0 ? s->frames_done * W / s->frames_planned : 0;
		char bar[W + 1];
		for (int i = 0; i < W; i++)
			bar[i] = i < n ? '#' : '-';
		bar[W] = '\0';
		printf("\r[%s] %3d/%-3d %-10s %7.2f°", bar, s->frames_done, s->frames_planned, s->state_name,
		       s->angle_deg);
		fflush(stdout);
	} else if (s->state != *last_state || s->frames_done != *last_done) {
		printf("%s %d/%d %s\n", s->scan_id, s->frames_done, s->frames_planned, s->state_name);
		fflush(stdout);
	}
	*last_state = s->state;
	*last_done = s->frames_done;
}

static int do_scan(struct client *cl)
{
	int rc = send_command(cl, CMD_START);
	if (rc) {
		if (cl->json && cl->st && rc == EXIT_FAILED)
			print_json(json_pack("{s:b, s:s}", "started", 0, "reason", cl->st->command_reply));
		return rc;
	}
	char id[64], dir[1024];
	snprintf(id, sizeof(id), "%s", cl->st->scan_id);
	snprintf(dir, sizeof(dir), "%s", cl->st->scan_dir);
	int completed0 = cl->st->scans_completed, failed0 = cl->st->scans_failed,
	    unprocessed0 = cl->st->scans_unprocessed;
	bool tty = isatty(STDOUT_FILENO);
	int last_state = -1, last_done = -1;
	if (!cl->json && !tty)
		printf("scan %s started: %s\n", id, dir);
	progress(cl, cl->st, tty, &last_state, &last_done);
	/* the daemon publishes at least every status_period_s */
	double quiet_s = fmax(cl->timeout_s, 3 * cl->cfg.lcm.status_period_s);
	for (;;) {
		int got = next_status(cl, quiet_s);
		if (got < 0) {
			if (tty && !cl->json)
				printf("\n");
			fprintf(stderr, "tofmosaic scan: interrupted; scan %s goes on (tofmosaic abort stops it)\n", id);
			return EXIT_INTERRUPTED;
		}
		if (got == 0) {
			if (tty && !cl->json)
				printf("\n");
			fprintf(stderr, "tofmosaic scan: the daemon went quiet for %g s during scan %s\n", quiet_s, id);
			return EXIT_NO_DAEMON;
		}
		const tofmosaic_status_t *s = cl->st;
		if (strcmp(s->scan_id, id) != 0)
			continue;
		progress(cl, s, tty, &last_state, &last_done);
		if (scanning(s->state) || (s->scans_completed == completed0 && s->scans_failed == failed0))
			continue;
		break;
	}
	const tofmosaic_status_t *s = cl->st;
	bool complete = s->scans_completed > completed0;
	/* every frame taken, but the registration or the mosaic failed */
	bool processed = complete && s->scans_unprocessed == unprocessed0;
	char preview[1100];
	snprintf(preview, sizeof(preview), "%s/" SCAN_MOSAIC_DIR "/" SCAN_MOSAIC_PREVIEW, dir);
	bool has_preview = access(preview, R_OK) == 0;
	if (tty && !cl->json)
		printf("\n");
	if (cl->json) {
		char sum[2048], serr[1200];
		bool has_sum = registration_summary(dir, sum, sizeof(sum), serr, sizeof(serr)) == 0;
		print_json(json_pack("{s:b, s:s, s:s, s:b, s:b, s:i, s:i, s:s?, s:s, s:s?}", "started", 1, "scan_id", id,
				     "scan_dir", dir, "complete", complete, "processed", processed, "frames_done",
				     s->frames_done, "frames_planned", s->frames_planned, "preview",
				     has_preview ? preview : NULL, "last_error", s->last_error, "registration",
				     has_sum ? sum : NULL));
	} else {
		printf("scan %s %s: %d/%d frames\n", id,
		       processed ? "complete" : complete ? "captured, NOT PROCESSED" : "FAILED", s->frames_done,
		       s->frames_planned);
		printf("directory %s\n", dir);
		if (has_preview)
			printf("preview %s\n", preview);
		if (s->last_error[0])
			printf("%s %s\n", processed ? "note:" : "error:", s->last_error);
		if (complete && !processed)
			printf("the frames are whole: tofmosaic process %s makes the registration and the mosaic\n", dir);
		/* how the frames were registered, when the directory is here to
		 * read (a client on another machine sees only the bus) */
		char sum[2048], serr[1200];
		if (registration_summary(dir, sum, sizeof(sum), serr, sizeof(serr)) == 0)
			printf("%s\n", sum);
	}
	return processed ? EXIT_DONE : complete ? EXIT_NOT_PROCESSED : EXIT_SCAN_FAILED;
}

static int do_simple(struct client *cl, int code)
{
	int rc = send_command(cl, code);
	if (cl->json && cl->st && (rc == 0 || rc == EXIT_FAILED)) {
		json_t *j = status_json(cl->st);
		json_object_set_new(j, "accepted", json_boolean(rc == 0));
		print_json(j);
	} else if (rc == 0) {
		printf("%s: accepted (%s)\n", cmd_code_name(code), cl->st->state_name);
	}
	return rc;
}

/* The first status there is: a STATUS command asks for one at once (the
 * answer of a daemon that refuses the command is a status all the same). */
static int do_status(struct client *cl)
{
	struct cmd c = { 0 };
	cl->cmd = c;
	int rc = send_command(cl, CMD_STATUS);
	if (rc == EXIT_NO_DAEMON || rc == EXIT_INTERRUPTED || !cl->st)
		return rc ? rc : EXIT_FAILED;
	if (cl->json)
		print_json(status_json(cl->st));
	else
		print_status(cl->st);
	return EXIT_DONE;
}

static int do_watch(struct client *cl)
{
	double quiet_s = fmax(cl->timeout_s, 3 * cl->cfg.lcm.status_period_s);
	for (int n = 0; cl->count == 0 || n < cl->count; n++) {
		int got = next_status(cl, quiet_s);
		if (got < 0)
			return EXIT_DONE;
		if (got == 0) {
			fprintf(stderr, "tofmosaic watch: no status on %s for %g s\n", cl->status_ch, quiet_s);
			return EXIT_NO_DAEMON;
		}
		if (cl->json)
			print_json(status_json(cl->st));
		else
			print_line(cl->st);
	}
	return EXIT_DONE;
}

static int by_name(const void *a, const void *b)
{
	return strcmp(*(char *const *)a, *(char *const *)b);
}

static int do_list(struct client *cl)
{
	const char *root = cl->cfg.store.root;
	DIR *d = opendir(root);
	if (!d) {
		if (errno != ENOENT) {
			fprintf(stderr, "tofmosaic list: %s: %s\n", root, strerror(errno));
			return EXIT_FAILED;
		}
	}
	char **names = NULL;
	size_t n = 0, cap = 0;
	for (struct dirent *e; d && (e = readdir(d));) {
		if (e->d_name[0] == '.')
			continue;
		if (n == cap) {
			cap = cap ? 2 * cap : 64;
			char **nn = realloc(names, cap * sizeof(*names));
			if (!nn)
				break;
			names = nn;
		}
		if (!(names[n] = strdup(e->d_name)))
			break;
		n++;
	}
	if (d)
		closedir(d);
	qsort(names, n, sizeof(*names), by_name);
	json_t *arr = json_array();
	if (!cl->json)
		printf("%-24s %7s  %-10s %s\n", "ID", "FRAMES", "COMPLETE", "MOSAIC");
	for (size_t i = 0; i < n; i++) {
		char dir[2048], path[2100], err[512];
		snprintf(dir, sizeof(dir), "%s/%s", root, names[i]);
		struct stat sb;
		if (stat(dir, &sb) < 0 || !S_ISDIR(sb.st_mode)) {
			free(names[i]);
			continue;
		}
		snprintf(path, sizeof(path), "%s/" SCAN_MOSAIC_JSON, dir);
		bool mosaic = access(path, R_OK) == 0;
		struct scan *s = scan_open(dir, err, sizeof(err));
		if (cl->json) {
			json_array_append_new(arr, s ? json_pack("{s:s, s:s, s:i, s:i, s:b, s:b}", "id", names[i], "dir", dir,
								 "frames", s->nframes, "planned", s->planned, "complete",
								 s->complete, "mosaic", mosaic)
						     : json_pack("{s:s, s:s, s:s}", "id", names[i], "dir", dir, "error", err));
		} else if (s) {
			char fr[32];
			snprintf(fr, sizeof(fr), "%d/%d", s->nframes, s->planned);
			printf("%-24s %7s  %-10s %s\n", names[i], fr, s->complete ? "yes" : "no", mosaic ? "yes" : "no");
		} else {
			printf("%-24s unreadable: %s\n", names[i], err);
		}
		scan_close(s);
		free(names[i]);
	}
	free(names);
	if (cl->json)
		print_json(arr);
	else
		json_decref(arr);
	return EXIT_DONE;
}

static int run(int argc, char **argv, int code)
{
	struct client cl = { .name = argv[0] };
	int rc = setup(&cl, argc, argv);
	if (rc)
		return rc < 0 ? 0 : rc;
	if (strcmp(cl.name, "list") == 0)
		return do_list(&cl);
	struct sigaction sa = { .sa_handler = on_sigint };   /* no SA_RESTART: the wait returns */
	sigemptyset(&sa.sa_mask);
	(void)sigaction(SIGINT, &sa, NULL);
	(void)sigaction(SIGTERM, &sa, NULL);
	if ((rc = connect_bus(&cl)) == 0) {
		if (strcmp(cl.name, "watch") == 0)
			rc = do_watch(&cl);
		else if (code == CMD_START)
			rc = do_scan(&cl);
		else if (code == CMD_STATUS)
			rc = do_status(&cl);
		else
			rc = do_simple(&cl, code);
	}
	disconnect(&cl);
	return rc;
}

int cmd_scan(int argc, char **argv) { return run(argc, argv, CMD_START); }
int cmd_abort(int argc, char **argv) { return run(argc, argv, CMD_ABORT); }
int cmd_home(int argc, char **argv) { return run(argc, argv, CMD_HOME); }
int cmd_status(int argc, char **argv) { return run(argc, argv, CMD_STATUS); }
int cmd_watch(int argc, char **argv) { return run(argc, argv, 0); }
int cmd_list(int argc, char **argv) { return run(argc, argv, 0); }

/* keygen.c - tofmosaic keygen: the box's command key, made once.
 *
 * 32 random bytes from the kernel, base64 (44 characters and a newline)
 * into [commands] secret_file. Run as root (the unit's ExecStartPre= does,
 * before the daemon's first start) it is root:GROUP 0640, GROUP being the
 * daemon's and the operators' (tofmosaic): they can sign, nobody else can.
 * Run by another user (a bench, the tests) it is that user's, 0600.
 *
 * The key appears whole or not at all: written under a temporary name in
 * the same directory, then link()ed to its name, which fails if a key is
 * already there (two keygens at once: one wins, the other keeps it). An
 * existing key is never replaced without --force: every client holding it
 * would be refused. */
#include <errno.h>
#include <fcntl.h>
#include <grp.h>
#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/random.h>
#include <sys/stat.h>
#include <unistd.h>

#include "cli/commands.h"
#include "tofmosaic/bus/command.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/store/store.h"

static void keygen_usage(FILE *out)
{
	fprintf(out, "usage: tofmosaic keygen [--config FILE] [--out FILE] [--group NAME] [--force]\n"
		     "  Makes the box's command key, [commands] secret_file (or FILE): 32 random bytes,\n"
		     "  base64. As root: root:NAME (default tofmosaic, the daemon's and the operators'\n"
		     "  group) mode 0640; else the caller's, 0600. A key already there is kept (exit 0,\n"
		     "  it says so); --force replaces it, and every client then needs the new one.\n"
		     "  Its directory is made if missing. An empty secret_file (a lab bench's) makes nothing.\n"
		     "  Exit: 0 made, kept or nothing to make, 1 failed, 2 usage or a bad config.\n");
}

/* Writes the key text to a temporary file beside path with mode and
 * group, then links it to path (-EEXIST if a key is there) or renames it
 * over path (replace). 0 or -errno, why set. */
static int put_key(const char *path, const char *text, size_t len, mode_t mode, gid_t gid, bool replace,
		   char *why, size_t whylen)
{
	char tmp[PATH_MAX];
	uint32_t r = 0;
	(void)getrandom(&r, sizeof(r), 0);
	if ((size_t)snprintf(tmp, sizeof(tmp), "%s.tmp-%08x", path, r) >= sizeof(tmp)) {
		snprintf(why, whylen, "%s: path too long", path);
		return -ENAMETOOLONG;
	}
	/* its directory too (/etc/tofmosaic on a box installed with another
	 * SYSCONFDIR), readable by all: the key's own mode guards it */
	char dir[PATH_MAX];
	snprintf(dir, sizeof(dir), "%s", tmp);
	char *slash = strrchr(dir, '/');
	int dir_rc = 0;
	if (slash && slash != dir) {
		*slash = '\0';
		dir_rc = store_mkdir_p(dir, 0755);
	}
	if (dir_rc < 0) {
		snprintf(why, whylen, "%s: cannot create its directory: %s", path, strerror(-dir_rc));
		return dir_rc;
	}
	int fd = open(tmp, O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0600);
	if (fd < 0) {
		int e = errno;
		snprintf(why, whylen, "%s: %s", tmp, strerror(e));
		return -e;
	}
	int rc = 0;
	if (gid != (gid_t)-1 && fchown(fd, 0, gid) < 0)
		rc = -errno;
	else if (fchmod(fd, mode) < 0 || write(fd, text, len) != (ssize_t)len || fsync(fd) < 0)
		rc = errno ? -errno : -EIO;
	if (close(fd) < 0 && rc == 0)
		rc = -errno;
	if (rc == 0 && (replace ? rename(tmp, path) : link(tmp, path)) < 0)
		rc = -errno;
	if (rc < 0 && rc != -EEXIST)
		snprintf(why, whylen, "%s: %s", path, strerror(-rc));
	(void)unlink(tmp);
	return rc;
}

int cmd_keygen(int argc, char **argv)
{
	const char *config = NULL, *out = NULL, *group = "tofmosaic";
	bool force = false;
	for (int i = 1; i < argc; i++) {
		const char *a = argv[i];
		const char **val = strcmp(a, "--config") == 0 || strcmp(a, "-c") == 0 ? &config
				   : strcmp(a, "--out") == 0				       ? &out
				   : strcmp(a, "--group") == 0				       ? &group
											       : NULL;
		if (val) {
			if (i + 1 >= argc) {
				fprintf(stderr, "tofmosaic keygen: %s needs a value\n", a);
				return 2;
			}
			*val = argv[++i];
		} else if (strcmp(a, "--force") == 0) {
			force = true;
		} else if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
			keygen_usage(stdout);
			return 0;
		} else {
			fprintf(stderr, "tofmosaic keygen: unexpected argument '%s'\n", a);
			keygen_usage(stderr);
			return 2;
		}
	}
	struct tm_config cfg;
	char err[512];
	int nerr = 0;
	cfg_defaults(&cfg);
	if (!config && !out && access(TM_DEFAULT_CONFIG, R_OK) == 0)
		config = TM_DEFAULT_CONFIG;
	if (config && cfg_load(&cfg, config, err, sizeof(err), &nerr) < 0) {
		fprintf(stderr, "tofmosaic keygen: %s\n", err);
		return 2;
	}
	const char *path = out ? out : cfg.commands.secret_file;
	if (!path[0]) {
		/* a lab bench's config (require_hmac = false, no key): nothing to
		 * make, and the unit's ExecStartPre= must not stop the start */
		printf("tofmosaic keygen: [commands] secret_file is empty in %s: no key to make (--out FILE makes one "
		       "elsewhere)\n", config ? config : "the defaults");
		return 0;
	}
	struct stat st;
	if (!force && lstat(path, &st) == 0) {
		printf("tofmosaic keygen: %s is there already: kept (--force replaces it)\n", path);
		return 0;
	}
	gid_t gid = (gid_t)-1;
	mode_t mode = 0600;
	if (geteuid() == 0) {
		const struct group *g = getgrnam(group);
		if (!g) {
			fprintf(stderr, "tofmosaic keygen: no group '%s' (systemd-sysusers makes tofmosaic; --group NAME)\n",
				group);
			return 1;
		}
		gid = g->gr_gid;
		mode = 0640;
	}
	uint8_t raw[32];
	if (getrandom(raw, sizeof(raw), 0) != (ssize_t)sizeof(raw)) {
		fprintf(stderr, "tofmosaic keygen: getrandom: %s\n", strerror(errno));
		return 1;
	}
	char text[64];
	int n = EVP_EncodeBlock((unsigned char *)text, raw, (int)sizeof(raw));
	OPENSSL_cleanse(raw, sizeof(raw));
	text[n++] = '\n';
	char why[PATH_MAX + 64];
	int rc = put_key(path, text, (size_t)n, mode, gid, force, why, sizeof(why));
	OPENSSL_cleanse(text, sizeof(text));
	if (rc == -EEXIST) {
		printf("tofmosaic keygen: %s is there already: kept (--force replaces it)\n", path);
		return 0;
	}
	if (rc < 0) {
		fprintf(stderr, "tofmosaic keygen: %s\n", why);
		return 1;
	}
	printf("tofmosaic keygen: %s: a new key, mode %04o%s%s; restart tofmosaicd to take it\n", path,
	       (unsigned)mode, gid != (gid_t)-1 ? ", group " : "", gid != (gid_t)-1 ? group : "");
	return 0;
}

/* scan_claim.c - a new scan directory, claimed and then reached only
 * through its descriptor.
 *
 * Whoever can write to the store root (the daemon's user, root, or a
 * store.root an admin shared) could swap ROOT/ID for a symlink between two
 * path lookups. So the name is claimed by mkdir() itself (EEXIST: the
 * next name; no stat() before it), the directory is opened O_NOFOLLOW at
 * once, and from then on every file of the scan is created, renamed and
 * removed through that descriptor: directly (unlinkat) or, for the writers
 * that take a path (liblcm's event log among them), through the kernel's
 * name for the descriptor, /proc/self/fd/N, which resolves to the
 * directory itself whatever ROOT/ID has become. */
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "store/store_private.h"
#include "tofmosaic/store/store.h"

int store_mkdir_p(const char *path, mode_t mode)
{
	char tmp[PATH_MAX];
	if (snprintf(tmp, sizeof(tmp), "%s", path) >= (int)sizeof(tmp))
		return -ENAMETOOLONG;
	for (char *p = tmp + 1; *p; p++) {
		if (*p != '/')
			continue;
		*p = '\0';
		if (mkdir(tmp, mode) < 0 && errno != EEXIST)
			return -errno;
		*p = '/';
	}
	if (mkdir(tmp, mode) < 0) {
		struct stat st;
		if (errno != EEXIST)
			return -errno;
		if (stat(tmp, &st) < 0)
			return -errno;
		if (!S_ISDIR(st.st_mode))
			return -ENOTDIR;
	}
	return 0;
}

int store_fd_path(int fd, char *out, size_t outlen)
{
	/* absent only in a chroot without /proc: then the path is all there is */
	static int have_proc = -1;
	if (have_proc < 0)
		have_proc = access("/proc/self/fd", X_OK) == 0;
	if (!have_proc)
		return -ENOENT;
	return snprintf(out, outlen, "/proc/self/fd/%d", fd) < (int)outlen ? 0 : -ENAMETOOLONG;
}

void store_path_humanize(char *text, size_t len, const char *at, const char *path)
{
	size_t alen = strlen(at), plen = strlen(path);
	if (!alen || strcmp(at, path) == 0)
		return;
	char out[2048];
	size_t o = 0;
	for (const char *p = text; *p && o + 1 < sizeof(out);) {
		if (strncmp(p, at, alen) == 0 && (p[alen] == '/' || p[alen] == '\0' || p[alen] == ':' ||
						  p[alen] == ' ' || p[alen] == ',')) {
			size_t n = plen < sizeof(out) - 1 - o ? plen : sizeof(out) - 1 - o;
			memcpy(out + o, path, n);
			o += n;
			p += alen;
		} else
			out[o++] = *p++;
	}
	out[o] = '\0';
	snprintf(text, len, "%s", out);
}

int store_scan_claim(const char *root, time_t when, struct scan_dir *sd, char *err, size_t errlen)
{
	memset(sd, 0, sizeof(*sd));
	sd->fd = sd->root_fd = -1;
	int r = store_mkdir_p(root, 0777);
	if (r < 0) {
		tm_seterr(err, errlen, "cannot create %s: %s", root, strerror(-r));
		return r;
	}
	if ((sd->root_fd = open(root, O_RDONLY | O_DIRECTORY | O_CLOEXEC)) < 0) {
		r = -errno;
		tm_seterr(err, errlen, "cannot open %s: %s", root, strerror(-r));
		return r;
	}
	struct tm tm;
	gmtime_r(&when, &tm);
	char stamp[32];
	strftime(stamp, sizeof(stamp), "%Y%m%d-%H%M%S", &tm);
	for (int n = 1; n < 100; n++) {
		if (n == 1)
			snprintf(sd->id, sizeof(sd->id), "%s", stamp);
		else
			snprintf(sd->id, sizeof(sd->id), "%s-%d", stamp, n);
		if (snprintf(sd->path, sizeof(sd->path), "%s/%s", root, sd->id) >= (int)sizeof(sd->path) - 64) {
			tm_seterr(err, errlen, "path too long under %s", root);
			r = -ENAMETOOLONG;
			goto fail;
		}
		/* 0777 less the umask: the unit's 0027 leaves it to the group */
		if (mkdirat(sd->root_fd, sd->id, 0777) < 0) {
			if (errno == EEXIST)
				continue;
			r = -errno;
			tm_seterr(err, errlen, "cannot create %s: %s", sd->path, strerror(-r));
			goto fail;
		}
		if ((sd->fd = openat(sd->root_fd, sd->id, O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC)) < 0) {
			r = -errno;
			tm_seterr(err, errlen, "%s: swapped as it was made (%s): refused", sd->path, strerror(-r));
			goto fail;
		}
		if (fstat(sd->fd, &sd->st) < 0 || sd->st.st_uid != geteuid()) {
			r = -EPERM;
			tm_seterr(err, errlen, "%s: not the directory this process made: refused", sd->path);
			goto fail;
		}
		if (store_fd_path(sd->fd, sd->at, sizeof(sd->at)) < 0)
			snprintf(sd->at, sizeof(sd->at), "%s", sd->path);
		return 0;
	}
	tm_seterr(err, errlen, "too many scans started in one second under %s", root);
	r = -EEXIST;
fail:
	store_scan_dir_close(sd);
	return r;
}

void store_scan_unclaim(struct scan_dir *sd)
{
	if (sd->fd < 0)
		return;
	(void)store_clean_temporaries(sd->at);
	(void)unlinkat(sd->fd, SCAN_JSON, 0);
	(void)unlinkat(sd->fd, SCAN_FRAMES_DIR, AT_REMOVEDIR);
	/* the entry in ROOT only while it is still this directory: a symlink
	 * or another directory put there since is left alone */
	struct stat now;
	if (sd->root_fd >= 0 && fstatat(sd->root_fd, sd->id, &now, AT_SYMLINK_NOFOLLOW) == 0 &&
	    S_ISDIR(now.st_mode) && now.st_dev == sd->st.st_dev && now.st_ino == sd->st.st_ino)
		(void)unlinkat(sd->root_fd, sd->id, AT_REMOVEDIR);
	store_scan_dir_close(sd);
}

void store_scan_dir_close(struct scan_dir *sd)
{
	if (sd->fd >= 0)
		close(sd->fd);
	if (sd->root_fd >= 0)
		close(sd->root_fd);
	sd->fd = sd->root_fd = -1;
}

int store_dir_open(const char *dir, char *at, size_t atlen)
{
	int fd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
	if (fd < 0)
		return -errno;
	if (store_fd_path(fd, at, atlen) < 0 && snprintf(at, atlen, "%s", dir) >= (int)atlen) {
		close(fd);
		return -ENAMETOOLONG;
	}
	return fd;
}

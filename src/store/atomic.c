/* atomic.c - whole files in, whole files out.
 *
 * A file is written under PATH.tmp-XXXXXX in its own directory (rename is
 * atomic only within one file system), fsynced, renamed over PATH, and the
 * directory fsynced so the rename itself survives a power cut. Whatever
 * fails, the temporary file is unlinked, so a writer that returns leaves
 * either the old file or the new one, never half of one. New files are
 * 0666 less the umask (the unit's 0027: the operators' group reads the
 * scans, nobody else), never a fixed mode. */
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/random.h>
#include <sys/stat.h>
#include <unistd.h>

#include "store/store_private.h"
#include "tofmosaic/store/store.h"

#define TMP_SUFFIX ".tmp-XXXXXX"

static int write_all(int fd, const void *data, size_t len)
{
	const char *p = data;
	while (len > 0) {
		ssize_t n = write(fd, p, len);
		if (n < 0) {
			if (errno == EINTR)
				continue;
			return -errno;
		}
		if (n == 0)
			return -EIO;
		p += n;
		len -= (size_t)n;
	}
	return 0;
}

/* fsync of the directory holding path, so that a rename into it is durable.
 * File systems that cannot sync a directory say EINVAL; that is not a
 * failure of ours. */
int store_sync_parent(const char *path)
{
	const char *slash = strrchr(path, '/');
	char *dir;
	if (!slash)
		dir = strdup(".");
	else if (slash == path)
		dir = strdup("/");
	else
		dir = strndup(path, (size_t)(slash - path));
	if (!dir)
		return -ENOMEM;
	int r = 0;
	int fd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
	if (fd < 0)
		r = -errno;
	else {
		if (fsync(fd) < 0 && errno != EINVAL)
			r = -errno;
		close(fd);
	}
	free(dir);
	return r;
}

int store_open_temporary(const char *path, char *tmp, size_t tmplen)
{
	static const char alnum[] = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789";
	size_t plen = strlen(path);
	if (plen + sizeof(TMP_SUFFIX) > tmplen)
		return -ENAMETOOLONG;
	for (int tries = 0; tries < 100; tries++) {
		unsigned char rnd[6];
		if (getrandom(rnd, sizeof(rnd), 0) != (ssize_t)sizeof(rnd))
			return -EIO;
		memcpy(tmp, path, plen);
		memcpy(tmp + plen, TMP_SUFFIX, sizeof(TMP_SUFFIX));
		for (int i = 0; i < 6; i++)
			tmp[plen + sizeof(TMP_SUFFIX) - 7 + i] = alnum[rnd[i] % (sizeof(alnum) - 1)];
		/* O_EXCL|O_NOFOLLOW: never a file or link someone put there */
		int fd = open(tmp, O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0666);
		if (fd >= 0 || errno != EEXIST)
			return fd >= 0 ? fd : -errno;
	}
	return -EEXIST;
}

int store_write_temporary(const char *path, const void *data, size_t len, bool do_fsync, char *tmp,
			  size_t tmplen)
{
	if (!path || !*path || (!data && len > 0) || tmplen < strlen(path) + sizeof(TMP_SUFFIX))
		return -EINVAL;
	int r;
	int fd = store_open_temporary(path, tmp, tmplen);
	if (fd < 0)
		return fd;
	r = write_all(fd, data, len);
	if (r == 0 && do_fsync && fsync(fd) < 0)
		r = -errno;
	/* close reports deferred write errors on some file systems (NFS); on
	 * Linux the descriptor is gone even when it says EINTR */
	if (close(fd) < 0 && errno != EINTR && r == 0)
		r = -errno;
	if (r < 0)
		(void)unlink(tmp);
	return r;
}

int store_write_atomic(const char *path, const void *data, size_t len, bool do_fsync)
{
	if (!path || !*path || (!data && len > 0))
		return -EINVAL;
	size_t tmplen = strlen(path) + sizeof(TMP_SUFFIX);
	char *tmp = malloc(tmplen);
	if (!tmp)
		return -ENOMEM;
	int r = store_write_temporary(path, data, len, do_fsync, tmp, tmplen);
	if (r == 0 && rename(tmp, path) < 0) {
		r = -errno;
		(void)unlink(tmp);
	}
	free(tmp);
	/* The data are in place from here on; a failing directory sync only
	 * means the rename may not survive a power cut. */
	return r == 0 && do_fsync ? store_sync_parent(path) : r;
}

int store_read_file(const char *path, size_t max, char **out, size_t *len)
{
	*out = NULL;
	*len = 0;
	/* O_NONBLOCK: a FIFO planted where a file should be must not hang us */
	int fd = open(path, O_RDONLY | O_CLOEXEC | O_NONBLOCK | O_NOCTTY);
	if (fd < 0)
		return -errno;
	int r;
	char *buf = NULL;
	struct stat st;
	if (fstat(fd, &st) < 0) {
		r = -errno;
		goto fail;
	}
	if (S_ISDIR(st.st_mode)) {
		r = -EISDIR;
		goto fail;
	}
	if (!S_ISREG(st.st_mode)) {
		r = -EINVAL;
		goto fail;
	}
	if (st.st_size < 0 || (unsigned long long)st.st_size > max) {
		r = -EFBIG;
		goto fail;
	}
	/* The file may grow or shrink while we read: read to EOF, never past max. */
	size_t cap = (size_t)st.st_size + 1, used = 0;
	buf = malloc(cap + 1);
	if (!buf) {
		r = -ENOMEM;
		goto fail;
	}
	for (;;) {
		if (used == cap) {
			if (cap > max) {
				r = -EFBIG;
				goto fail;
			}
			size_t ncap = cap > max / 2 ? max + 1 : cap * 2;
			char *nbuf = realloc(buf, ncap + 1);
			if (!nbuf) {
				r = -ENOMEM;
				goto fail;
			}
			buf = nbuf;
			cap = ncap;
		}
		ssize_t n = read(fd, buf + used, cap - used);
		if (n < 0) {
			if (errno == EINTR)
				continue;
			r = -errno;
			goto fail;
		}
		if (n == 0)
			break;
		used += (size_t)n;
	}
	if (used > max) {
		r = -EFBIG;
		goto fail;
	}
	close(fd);
	buf[used] = '\0';
	*out = buf;
	*len = used;
	return 0;
fail:
	free(buf);
	close(fd);
	return r;
}

/* NAME.tmp-XXXXXX as mkstemp makes it, and nothing looser: an operator's
 * notes.tmp-1 is not ours to remove. */
static bool is_temporary(const char *name)
{
	size_t n = strlen(name), s = sizeof(TMP_SUFFIX) - 1;
	if (n <= s || strncmp(name + n - s, ".tmp-", 5) != 0)
		return false;
	for (size_t i = n - 6; i < n; i++)
		if (!((name[i] >= 'a' && name[i] <= 'z') || (name[i] >= 'A' && name[i] <= 'Z') ||
		      (name[i] >= '0' && name[i] <= '9')))
			return false;
	return true;
}

/* O_NOFOLLOW for a directory named by path; none for one named through a
 * descriptor of ours (store_fd_path: /proc/self/fd/N is a link by nature,
 * to the very directory that descriptor holds). */
static int nofollow(const char *dir)
{
	if (strncmp(dir, "/proc/self/fd/", 14) != 0 || !dir[14])
		return O_NOFOLLOW;
	/* only the descriptor itself: /proc/self/fd/N/sub goes on by path */
	for (const char *p = dir + 14; *p; p++)
		if (*p < '0' || *p > '9')
			return O_NOFOLLOW;
	return 0;
}

/* Removes NAME.tmp-XXXXXX regular files (and stray symlinks) in one
 * directory, never through a symlink to it. Returns how many, or -errno. */
static int clean_one(const char *dir)
{
	int fd = open(dir, O_RDONLY | O_DIRECTORY | nofollow(dir) | O_CLOEXEC);
	if (fd < 0)
		return errno == ELOOP ? -ENOTDIR : -errno;
	DIR *d = fdopendir(fd);
	if (!d) {
		int e = errno;
		close(fd);
		return -e;
	}
	int dfd = dirfd(d);
	int n = 0, r = 0;
	for (;;) {
		errno = 0;
		struct dirent *de = readdir(d);
		if (!de) {
			if (errno != 0 && r == 0)
				r = -errno;
			break;
		}
		if (!is_temporary(de->d_name))
			continue;
		struct stat st;
		if (fstatat(dfd, de->d_name, &st, AT_SYMLINK_NOFOLLOW) < 0) {
			if (errno != ENOENT)
				r = -errno;
			continue;
		}
		if (S_ISDIR(st.st_mode))
			continue;
		if (unlinkat(dfd, de->d_name, 0) == 0)
			n++;
		else if (errno != ENOENT)
			r = -errno;
	}
	closedir(d);
	return r < 0 ? r : n;
}

int store_clean_temporaries(const char *dir)
{
	int n = clean_one(dir);
	if (n < 0)
		return n;
	size_t dlen = strlen(dir);
	char *frames = malloc(dlen + sizeof("/" SCAN_FRAMES_DIR));
	if (!frames)
		return -ENOMEM;
	memcpy(frames, dir, dlen);
	memcpy(frames + dlen, "/" SCAN_FRAMES_DIR, sizeof("/" SCAN_FRAMES_DIR));
	int m = clean_one(frames);
	if (m == -ENOENT || m == -ENOTDIR)
		m = 0;
	/* and the mosaic's, a sibling of the same length */
	memcpy(frames + dlen, "/mosaic", sizeof("/mosaic"));
	int k = clean_one(frames);
	free(frames);
	if (k == -ENOENT || k == -ENOTDIR)
		k = 0;
	if (m < 0 || k < 0)
		return m < 0 ? m : k;
	return n + m + k;
}

/* DIR opened (flags: O_NOFOLLOW or 0) and flock(op) on it, retried
 * across signals: the descriptor, or -errno (-EBUSY for LOCK_NB). */
static int lock_dir(const char *dir, int flags, int op)
{
	int fd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC | flags);
	if (fd < 0)
		return -errno;
	while (flock(fd, op) < 0) {
		if (errno != EINTR) {
			int e = errno == EWOULDBLOCK ? EBUSY : errno;
			close(fd);
			return -e;
		}
	}
	return fd;
}

int store_scan_hold(const char *dir)
{
	/* waits only while a recovery cleans this directory (milliseconds) */
	return lock_dir(dir, 0, LOCK_SH);
}

void store_scan_release(int fd)
{
	if (fd >= 0)
		close(fd);
}

int store_scan_try_exclusive(const char *dir)
{
	return lock_dir(dir, nofollow(dir), LOCK_EX | LOCK_NB);
}

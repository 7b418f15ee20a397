/* retention.c - which scans stay under the store's root.
 *
 * Only scan directories are ever removed: a directory right under root
 * (not a symlink, not hidden) whose scan.json reads as a tofmosaic scan.
 * Anything else there - a damaged scan.json, a newer format, an operator's
 * notes - is left alone. Complete and incomplete scans count alike: both
 * take room, and an incomplete scan's frames can still be reprocessed, so it
 * is neither kept longer nor dropped sooner. Oldest first by the time its
 * scan.json was last written (when the scan closed), then by name.
 *
 * A scan is removed by renaming it to .tofmosaic-removing-NAME first and
 * deleting that: a removal cut off by a power cut leaves a hidden directory
 * (finished on the next run) and never a half scan that looks like one. */
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include "store/store_private.h"
#include "tofmosaic/store/store.h"

#define REMOVING_PREFIX ".tofmosaic-removing-"

struct found {
	char name[NAME_MAX + 1];
	struct timespec mtime;
	bool complete;
};

int store_free_bytes(const char *path, uint64_t *out)
{
	struct statvfs sv;
	if (statvfs(path, &sv) < 0)
		return -errno;
	*out = (uint64_t)sv.f_bavail * (uint64_t)sv.f_frsize;
	return 0;
}

/* Deletes NAME in DFD and all under it, by descriptor: each directory is
 * opened relative to its parent with O_NOFOLLOW and checked to be the one
 * just looked at, so a directory swapped for a symlink while the walk runs
 * (an rm -rf race) takes it nowhere outside; symlinks themselves are
 * unlinked, never followed; another mount (st_dev not dev) is not entered.
 * 0 or -errno (the first failure; what could be removed is gone). */
static int rm_tree_at(int dfd, const char *name, dev_t dev, int depth)
{
	struct stat st, held;
	if (fstatat(dfd, name, &st, AT_SYMLINK_NOFOLLOW) < 0)
		return errno == ENOENT ? 0 : -errno;
	if (!S_ISDIR(st.st_mode))
		return unlinkat(dfd, name, 0) < 0 && errno != ENOENT ? -errno : 0;
	if (st.st_dev != dev)
		return -EXDEV;
	if (depth > 64)
		return -ELOOP;   /* deeper than any scan: not one of ours */
	int fd = openat(dfd, name, O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
	if (fd < 0)
		return -errno;
	if (fstat(fd, &held) < 0 || held.st_dev != st.st_dev || held.st_ino != st.st_ino) {
		close(fd);
		return -ESTALE;
	}
	DIR *d = fdopendir(fd);
	if (!d) {
		int e = errno;
		close(fd);
		return -e;
	}
	int first = 0;
	for (struct dirent *de; (de = readdir(d));) {
		if (strcmp(de->d_name, ".") == 0 || strcmp(de->d_name, "..") == 0)
			continue;
		int r = rm_tree_at(dirfd(d), de->d_name, dev, depth + 1);
		if (r < 0 && !first)
			first = r;
	}
	closedir(d);
	if (unlinkat(dfd, name, AT_REMOVEDIR) < 0 && errno != ENOENT && !first)
		first = -errno;
	return first;
}

static int cmp_found(const void *a, const void *b)
{
	const struct found *x = a, *y = b;
	if (x->mtime.tv_sec != y->mtime.tv_sec)
		return x->mtime.tv_sec < y->mtime.tv_sec ? -1 : 1;
	if (x->mtime.tv_nsec != y->mtime.tv_nsec)
		return x->mtime.tv_nsec < y->mtime.tv_nsec ? -1 : 1;
	return strcmp(x->name, y->name);
}

/* The scans under root, oldest first, without protect; finishes removals
 * a power cut interrupted. *out malloc'd. */
static int list_scans(const char *root, const char *protect, struct found **out, int *n)
{
	*out = NULL;
	*n = 0;
	DIR *d = opendir(root);
	if (!d)
		return -errno;
	int dfd = dirfd(d), cap = 0, r = 0;
	struct found *v = NULL;
	char path[PATH_MAX];
	for (;;) {
		errno = 0;
		struct dirent *de = readdir(d);
		if (!de) {
			r = errno ? -errno : 0;
			break;
		}
		if (snprintf(path, sizeof(path), "%s/%s", root, de->d_name) >= (int)sizeof(path))
			continue;
		if (strncmp(de->d_name, REMOVING_PREFIX, strlen(REMOVING_PREFIX)) == 0) {
			struct stat rs;
			if (fstat(dfd, &rs) == 0)
				(void)rm_tree_at(dfd, de->d_name, rs.st_dev, 0);
			continue;
		}
		if (de->d_name[0] == '.' || (protect && strcmp(de->d_name, protect) == 0))
			continue;
		struct stat st;
		if (fstatat(dfd, de->d_name, &st, AT_SYMLINK_NOFOLLOW) < 0 || !S_ISDIR(st.st_mode))
			continue;
		char why[256];
		struct scan *s = scan_open(path, why, sizeof(why));
		if (!s)
			continue;   /* not ours to remove */
		bool complete = s->complete;
		scan_close(s);
		if (snprintf(path, sizeof(path), "%s/%s/" SCAN_JSON, root, de->d_name) >= (int)sizeof(path) ||
		    stat(path, &st) < 0)
			continue;
		if (*n == cap) {
			int ncap = cap ? cap * 2 : 32;
			struct found *nv = realloc(v, (size_t)ncap * sizeof(*nv));
			if (!nv) {
				r = -ENOMEM;
				break;
			}
			v = nv;
			cap = ncap;
		}
		snprintf(v[*n].name, sizeof(v[*n].name), "%s", de->d_name);
		v[*n].mtime = st.st_mtim;
		v[*n].complete = complete;
		(*n)++;
	}
	closedir(d);
	if (r < 0) {
		free(v);
		*n = 0;
		return r;
	}
	if (*n > 1)
		qsort(v, (size_t)*n, sizeof(*v), cmp_found);
	*out = v;
	return 0;
}

static int remove_scan(const char *root, const struct found *f)
{
	char from[PATH_MAX], to[NAME_MAX + sizeof(REMOVING_PREFIX)];
	if (snprintf(from, sizeof(from), "%s/%s", root, f->name) >= (int)sizeof(from) ||
	    snprintf(to, sizeof(to), REMOVING_PREFIX "%s", f->name) >= (int)sizeof(to))
		return -ENAMETOOLONG;
	int rfd = open(root, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
	if (rfd < 0)
		return -errno;
	/* a scan someone is writing (an offline command, another daemon)
	 * stays; the lock goes with the directory through the rename */
	int lk = store_scan_try_exclusive(from);
	if (lk < 0) {
		close(rfd);
		return lk;
	}
	/* what is renamed and deleted must be the directory locked: a name
	 * swapped since (for a symlink, another directory) is left alone */
	struct stat held, st;
	int r = fstat(lk, &held) < 0 ? -errno : 0;
	if (r == 0 && renameat(rfd, f->name, rfd, to) < 0)
		r = -errno;
	if (r == 0 && (fstatat(rfd, to, &st, AT_SYMLINK_NOFOLLOW) < 0 || st.st_dev != held.st_dev ||
		       st.st_ino != held.st_ino)) {
		(void)renameat(rfd, to, rfd, f->name);
		r = -ESTALE;
	}
	if (r == 0)
		r = rm_tree_at(rfd, to, held.st_dev, 0);
	close(lk);
	close(rfd);
	return r;
}

int store_prune(const char *root, const struct store_retention *p, store_removed_fn fn, void *ud,
		char *err, size_t errlen)
{
	struct found *v;
	int n, r;
	uint64_t need = p->min_free_bytes, have = 0;
	if (need > 0 && (r = store_free_bytes(root, &have)) < 0) {
		tm_seterr(err, errlen, "%s: free space unknown: %s", root, strerror(-r));
		return r;
	}
	/* no count to keep and room enough: no need to read a thousand
	 * scan.json files on the event loop (with a count, the listing is
	 * as long as the count) */
	if (p->keep_scans <= 0 && have >= need)
		return 0;
	r = list_scans(root, p->protect, &v, &n);
	if (r < 0) {
		tm_seterr(err, errlen, "%s: cannot list the scans: %s", root, strerror(-r));
		return r;
	}
	/* the protected scan is one of the keep_scans newest */
	int keep = p->keep_scans > 0 ? p->keep_scans - (p->protect ? 1 : 0) : INT_MAX;
	int i = 0;
	for (; i < n && n - i > keep; i++) {
		int rc = remove_scan(root, &v[i]);
		if (fn)
			fn(v[i].name, v[i].complete, STORE_PRUNED_COUNT, rc, ud);
	}
	if (i > 0 && need > 0 && (r = store_free_bytes(root, &have)) < 0) {
		tm_seterr(err, errlen, "%s: free space unknown: %s", root, strerror(-r));
		goto out;
	}
	for (; need > 0 && have < need && i < n; i++) {
		int rc = remove_scan(root, &v[i]);
		if (fn)
			fn(v[i].name, v[i].complete, STORE_PRUNED_SPACE, rc, ud);
		if ((r = store_free_bytes(root, &have)) < 0) {
			tm_seterr(err, errlen, "%s: free space unknown: %s", root, strerror(-r));
			goto out;
		}
	}
	r = 0;
	if (need > 0 && have < need) {
		tm_seterr(err, errlen, "%s: %.1f MB free, [store] min_free_mb = %.0f, and no older scan is left to remove",
			     root, (double)have / STORE_MB, (double)need / STORE_MB);
		r = -ENOSPC;
	}
out:
	free(v);
	return r;
}

int store_recover(const char *root, store_recovered_fn fn, void *ud)
{
	struct found *v;
	int n;
	int r = list_scans(root, NULL, &v, &n);
	if (r < 0)
		return r == -ENOENT ? 0 : r;   /* no store yet: nothing to recover */
	char path[PATH_MAX];
	for (int i = 0; i < n; i++) {
		if (snprintf(path, sizeof(path), "%s/%s", root, v[i].name) >= (int)sizeof(path))
			continue;
		/* held: being written by another process (a second daemon on
		 * this root, tofmosaic process): its temporaries are live */
		int lk = store_scan_try_exclusive(path);
		int removed = lk < 0 ? lk : store_clean_temporaries(path);
		if (lk >= 0)
			close(lk);
		if ((removed != 0 || !v[i].complete) && fn)
			fn(v[i].name, v[i].complete, removed, ud);
	}
	free(v);
	return 0;
}

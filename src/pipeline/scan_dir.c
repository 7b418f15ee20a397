/* scan_dir.c - `tofmosaic mosaic`: the mosaic of a scan directory's frames,
 * read from disk, at the poses of a pose file (pipeline.h). */
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "common/seterr.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/pipeline/pipeline.h"
#include "tofmosaic/store/store.h"


static int build_from_dir(const char *dir, const char *poses_path, const struct mosaic_params *p,
			  struct mosaic **keep, struct scan_mosaic_result *res, char *err, size_t errlen)
{
	double t0 = clock_mono_ms();
	*keep = NULL;
	memset(res, 0, sizeof(*res));
	char ppath[1100];
	if (!dir || strlen(dir) > 1000) {
		tm_seterr(err, errlen, "mosaic: bad directory name");
		return -EINVAL;
	}
	if (poses_path)
		snprintf(ppath, sizeof(ppath), "%s", poses_path);
	else
		snprintf(ppath, sizeof(ppath), "%s/" SCAN_POSES, dir);

	int r = 0;
	struct scan *s = NULL;
	struct tm_frame **frames = NULL;
	struct mosaic_input *in = NULL;
	struct tum_entry *te = NULL;
	struct mosaic *m = NULL;
	int64_t *utimes = NULL;
	int *match = NULL;
	int nte = 0, nf = 0;
	char why[1200];

	s = scan_open(dir, why, sizeof(why));
	if (!s) {
		r = -errno;
		tm_seterr(err, errlen, "%s", why);
		goto out;
	}
	r = tum_read(ppath, &te, &nte, why, sizeof(why));
	if (r < 0) {
		tm_seterr(err, errlen, "%s", why);
		goto out;
	}
	nf = s->nframes;
	frames = calloc((size_t)(nf > 0 ? nf : 1), sizeof(*frames));
	in = calloc((size_t)(nf > 0 ? nf : 1), sizeof(*in));
	if (!frames || !in) {
		r = -ENOMEM;
		tm_seterr(err, errlen, "%s: out of memory", dir);
		goto out;
	}
	for (int i = 0; i < nf; i++) {
		frames[i] = tm_frame_new(s->intr.width, s->intr.height, true);
		if (!frames[i]) {
			r = -ENOMEM;
			tm_seterr(err, errlen, "%s: out of memory", dir);
			goto out;
		}
		r = scan_load_frame(s, i, frames[i], why, sizeof(why));
		if (r < 0) {
			tm_seterr(err, errlen, "%s", why);
			goto out;
		}
		in[i].frame = frames[i];
		in[i].missing = true;
	}
	/* each pose line to the frame it names */
	utimes = malloc((size_t)(nf > 0 ? nf : 1) * sizeof(*utimes));
	match = malloc((size_t)(nf > 0 ? nf : 1) * sizeof(*match));
	if (!utimes || !match) {
		r = -ENOMEM;
		tm_seterr(err, errlen, "%s: out of memory", dir);
		goto out;
	}
	for (int i = 0; i < nf; i++)
		utimes[i] = frames[i]->utime;
	res->poses_unmatched += tum_match(te, nte, utimes, nf, match);
	for (int i = 0; i < nf; i++)
		if (match[i] >= 0) {
			in[i].pose = te[match[i]].pose;
			in[i].missing = false;
		}
	double tb = clock_mono_ms();
	res->load_ms = tb - t0;
	r = mosaic_build(&s->intr, in, nf, p, &m, why, sizeof(why));
	res->build_ms = clock_mono_ms() - tb;
	if (r < 0) {
		tm_seterr(err, errlen, "%s: %s", dir, why);
		goto out;
	}
	res->width = m->g.width;
	res->height = m->g.height;
	res->frames = m->nframes;
	res->frames_used = m->frames_used;
	*keep = m;
	m = NULL;
out:
	mosaic_free(m);
	for (int i = 0; frames && i < nf; i++)
		tm_frame_free(frames[i]);
	free(frames);
	free(in);
	free(utimes);
	free(match);
	free(te);
	scan_close(s);
	res->total_ms = clock_mono_ms() - t0;
	return r;
}

int pipeline_mosaic_dir(const char *dir, const char *poses_path, const struct mosaic_params *p, bool do_fsync,
			struct mosaic **keep, struct scan_mosaic_result *res, char *err, size_t errlen)
{
	struct scan_mosaic_result dummy;
	struct mosaic *m = NULL;
	if (keep)
		*keep = NULL;
	if (!res)
		res = &dummy;
	/* the directory named once, then reached through its descriptor: a
	 * rename or a symlink swapped in meanwhile redirects nothing */
	char at[PATH_MAX];
	int fd = store_dir_open(dir, at, sizeof(at));
	if (fd < 0) {
		tm_seterr(err, errlen, "%s: %s", dir, strerror(-fd));
		return fd;
	}
	int r = build_from_dir(at, poses_path, p, &m, res, err, errlen);
	if (r == 0)
		r = scan_mosaic_save(at, poses_path, m, do_fsync, res, err, errlen);
	close(fd);
	if (err)
		store_path_humanize(err, errlen, at, dir);
	store_path_humanize(res->preview, sizeof(res->preview), at, dir);
	if (r == 0 && keep)
		*keep = m;
	else
		mosaic_free(m);
	return r;
}

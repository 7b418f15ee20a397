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

#define POSE_MATCH_S 5e-4   /* a TUM timestamp within this of a frame's utime is that frame's */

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
	for (int k = 0; k < nte; k++) {
		int best = -1;
		double bd = POSE_MATCH_S;
		for (int i = 0; i < nf; i++) {
			double d = fabs(te[k].timestamp - (double)frames[i]->utime * 1e-6);
			if (d <= bd) {
				bd = d;
				best = i;
			}
		}
		if (best < 0) {
			res->poses_unmatched++;
			continue;
		}
		in[best].pose = te[k].pose;
		in[best].missing = false;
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

/* pipeline.c - a scan's processing from frames in memory (pipeline.h):
 * registration as the frames come, the whole-scan adjustment, the mosaic
 * from the same frames, the files. */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "common/seterr.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/pipeline/pipeline.h"
#include "tofmosaic/store/registration.h"

struct pipeline {
	struct tm_intrinsics intr;
	struct vis_params params;
	struct scanreg *reg;
	struct tm_frame **frames;   /* every frame added, in order: the mosaic's input */
	int nframes, cap;
	bool finished;
	struct scanreg_result res;  /* once finished; points into reg */
};

struct pipeline *pipeline_new(const struct tm_intrinsics *intr, const struct vis_params *p,
			      const struct vis_turntable *calib, char *err, size_t errlen)
{
	struct pipeline *pl = calloc(1, sizeof(*pl));
	if (!pl) {
		tm_seterr(err, errlen, "out of memory");
		errno = ENOMEM;
		return NULL;
	}
	pl->intr = *intr;
	if (p)
		pl->params = *p;
	else
		vis_params_default(&pl->params);
	pl->reg = scanreg_new(intr, &pl->params, calib && calib->valid ? calib : NULL, err, errlen);
	if (!pl->reg) {
		int e = errno;
		free(pl);
		errno = e;
		return NULL;
	}
	return pl;
}

void pipeline_free(struct pipeline *pl)
{
	if (!pl)
		return;
	scanreg_free(pl->reg);
	for (int i = 0; i < pl->nframes; i++)
		tm_frame_free(pl->frames[i]);
	free(pl->frames);
	free(pl);
}

/* A copy of f at the end of pl->frames. */
static int keep(struct pipeline *pl, const struct tm_frame *f)
{
	if (pl->nframes == pl->cap) {
		int cap = pl->cap ? 2 * pl->cap : 16;
		struct tm_frame **fr = realloc(pl->frames, (size_t)cap * sizeof(*fr));
		if (!fr)
			return -ENOMEM;
		pl->frames = fr;
		pl->cap = cap;
	}
	struct tm_frame *c = tm_frame_new(f->width, f->height, f->confidence != NULL);
	if (!c)
		return -ENOMEM;
	if (tm_frame_copy(c, f) < 0) {
		tm_frame_free(c);
		return -EINVAL;
	}
	pl->frames[pl->nframes++] = c;
	return 0;
}

int pipeline_add(struct pipeline *pl, const struct tm_frame *f, struct scanreg_step *st, char *err,
		 size_t errlen)
{
	if (pl->finished) {
		tm_seterr(err, errlen, "frame %u: the scan's registration is finished", f->index);
		return -EINVAL;
	}
	int rc = keep(pl, f);
	if (rc < 0) {
		tm_seterr(err, errlen, "frame %u: %s", f->index,
				rc == -ENOMEM ? "out of memory" : "not the scan's frame size");
		return rc;
	}
	return scanreg_add(pl->reg, f, st, err, errlen);
}

int pipeline_finish(struct pipeline *pl, struct scanreg_result *res, char *err, size_t errlen)
{
	if (pl->finished) {
		*res = pl->res;
		return 0;
	}
	int rc = scanreg_finish(pl->reg, &pl->res, err, errlen);
	if (rc < 0)
		return rc;
	pl->finished = true;
	*res = pl->res;
	return 0;
}

int pipeline_write_registration(const struct pipeline *pl, const char *dir, bool do_fsync, char *err,
				size_t errlen)
{
	if (!pl->finished) {
		tm_seterr(err, errlen, "%s: the registration is not finished", dir);
		return -EINVAL;
	}
	return registration_write(dir, &pl->res, &pl->params, do_fsync, err, errlen);
}

int pipeline_mosaic(const struct pipeline *pl, const struct mosaic_params *mp, struct mosaic **out,
		    struct scan_mosaic_result *res, char *err, size_t errlen)
{
	*out = NULL;
	memset(res, 0, sizeof(*res));
	if (!pl->finished) {
		tm_seterr(err, errlen, "mosaic: the registration is not finished");
		return -EINVAL;
	}
	double t0 = clock_mono_ms();
	struct mosaic_params p = *mp;
	if (pl->res.calib.valid) {
		p.turntable = pl->res.calib;
		p.turntable_from_scan = pl->res.calib_from_scan;
	}
	int n = pl->nframes;
	struct mosaic_input *in = calloc((size_t)(n > 0 ? n : 1), sizeof(*in));
	if (!in) {
		tm_seterr(err, errlen, "mosaic: out of memory");
		return -ENOMEM;
	}
	/* each registered pose to the frame of its index; a frame left out of
	 * the registration has none */
	for (int i = 0; i < n; i++) {
		in[i].frame = pl->frames[i];
		in[i].missing = true;
		for (int k = 0; k < pl->res.nposes && in[i].missing; k++)
			if (pl->res.indices[k] == pl->frames[i]->index) {
				in[i].pose = pl->res.poses[k];
				in[i].missing = false;
			}
	}
	char why[512];
	int rc = mosaic_build(&pl->intr, in, n, &p, out, why, sizeof(why));
	free(in);
	res->build_ms = clock_mono_ms() - t0;
	res->total_ms = res->build_ms;
	if (rc < 0) {
		tm_seterr(err, errlen, "%s", why);
		return rc;
	}
	res->width = (*out)->g.width;
	res->height = (*out)->g.height;
	res->frames = (*out)->nframes;
	res->frames_used = (*out)->frames_used;
	return 0;
}

int pipeline_write_mosaic(const char *dir, const struct mosaic *m, bool do_fsync, struct scan_mosaic_result *res,
			  char *err, size_t errlen)
{
	return scan_mosaic_save(dir, NULL, m, do_fsync, res, err, errlen);
}

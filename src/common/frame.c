/* frame.c - frame allocation and the published SR4000 lens. */
#include <errno.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/frame.h"

struct tm_frame *tm_frame_new(int width, int height, bool with_confidence)
{
	if (width <= 0 || height <= 0 || width > 4096 || height > 4096) {
		errno = EINVAL;
		return NULL;
	}
	size_t n = (size_t)width * (size_t)height;
	struct tm_frame *f = calloc(1, sizeof(*f));
	if (!f)
		goto fail;
	f->width = width;
	f->height = height;
	f->depth = calloc(n, sizeof(uint16_t));
	f->amplitude = calloc(n, sizeof(uint16_t));
	if (!f->depth || !f->amplitude)
		goto fail;
	if (with_confidence) {
		f->confidence = calloc(n, sizeof(uint16_t));
		if (!f->confidence)
			goto fail;
	}
	return f;
fail:
	tm_frame_free(f);
	errno = ENOMEM;
	return NULL;
}

void tm_frame_free(struct tm_frame *f)
{
	if (!f)
		return;
	free(f->depth);
	free(f->amplitude);
	free(f->confidence);
	free(f);
}

int tm_frame_copy(struct tm_frame *dst, const struct tm_frame *src)
{
	if (dst->width != src->width || dst->height != src->height)
		return -EINVAL;
	if (src->confidence && !dst->confidence)
		return -EINVAL;
	size_t bytes = (size_t)src->width * (size_t)src->height * sizeof(uint16_t);
	uint16_t *d = dst->depth, *a = dst->amplitude, *c = dst->confidence;
	memcpy(d, src->depth, bytes);
	memcpy(a, src->amplitude, bytes);
	if (src->confidence)
		memcpy(c, src->confidence, bytes);
	else if (c)
		memset(c, 0xff, bytes);
	*dst = *src;
	dst->depth = d;
	dst->amplitude = a;
	dst->confidence = c;
	return 0;
}

void tm_intrinsics_sr4000(struct tm_intrinsics *out)
{
	*out = (struct tm_intrinsics){
		.width = TM_SR4K_WIDTH, .height = TM_SR4K_HEIGHT,
		.fx = 250.0, .fy = 250.0, .cx = 89.5, .cy = 71.5,
		.dist = { -0.85, 0.54, 0.0, 0.0, 0.0 },
	};
}

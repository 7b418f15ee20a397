/* frame.c - frame allocation, a stop's average and the published SR4000 lens. */
#include <errno.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/common/frame.h"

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

struct tm_frame_avg {
	size_t npx;
	uint32_t *depth, *amp;   /* sums of the valid depths, of the amplitudes */
	uint16_t *n;             /* valid depths counted; bit 15: saturated in a frame */
};

struct tm_frame_avg *tm_frame_avg_new(int width, int height)
{
	struct tm_frame_avg *a = calloc(1, sizeof(*a));
	if (!a)
		return NULL;
	a->npx = (size_t)width * (size_t)height;
	a->depth = calloc(a->npx, sizeof(uint32_t));
	a->amp = calloc(a->npx, sizeof(uint32_t));
	a->n = calloc(a->npx, sizeof(uint16_t));
	if (!a->depth || !a->amp || !a->n) {
		tm_frame_avg_free(a);
		errno = ENOMEM;
		return NULL;
	}
	return a;
}

void tm_frame_avg_free(struct tm_frame_avg *a)
{
	if (!a)
		return;
	free(a->depth);
	free(a->amp);
	free(a->n);
	free(a);
}

void tm_frame_avg_add(struct tm_frame_avg *a, int k, const struct tm_frame *in, struct tm_frame *out)
{
	if (k == 0) {
		memset(a->depth, 0, a->npx * sizeof(uint32_t));
		memset(a->amp, 0, a->npx * sizeof(uint32_t));
		memset(a->n, 0, a->npx * sizeof(uint16_t));
		for (size_t i = 0; i < a->npx; i++)
			out->confidence[i] = 0xffff;
		out->utime = in->utime;
		out->has_truth = in->has_truth;
		out->truth = in->truth;
	}
	for (size_t i = 0; i < a->npx; i++) {
		uint16_t d = in->depth[i], amp = in->amplitude[i];
		a->amp[i] += amp & 0x7fffu;
		if (amp & TM_AMP_SATURATED)
			a->n[i] |= 0x8000u;
		if (d) {
			a->depth[i] += d;
			a->n[i]++;
		}
		if (in->confidence[i] < out->confidence[i])
			out->confidence[i] = in->confidence[i];
	}
}

void tm_frame_avg_end(const struct tm_frame_avg *a, int n, struct tm_frame *out)
{
	for (size_t i = 0; i < a->npx; i++) {
		unsigned valid = a->n[i] & 0x7fffu;
		bool sat = a->n[i] & 0x8000u;
		/* a pixel valid in fewer than half the frames is not trusted */
		out->depth[i] = (!sat && valid * 2 > (unsigned)n) ? (uint16_t)((a->depth[i] + valid / 2) / valid) : 0;
		out->amplitude[i] = (uint16_t)((a->amp[i] / (unsigned)n) | (sat ? TM_AMP_SATURATED : 0));
	}
}

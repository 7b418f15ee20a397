/* mosaic_private.h - what the store's mosaic files share with the preview
 * renderer (C++, OpenCV) and its PNG encoder (png16.c). */
#ifndef TOFMOSAIC_STORE_MOSAIC_PRIVATE_H
#define TOFMOSAIC_STORE_MOSAIC_PRIVATE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "tofmosaic/vision/mosaic.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The preview of m as an 8-bit colour PNG: the range colour-mapped (near
 * red, far blue; empty dark grey), enlarged to about 1000 pixels wide, a
 * legend with the scale in metres and a title line below. *out is malloc'd.
 * 0, -EINVAL (no valid pixel is fine: an all-empty picture), -ENOMEM, -EIO. */
int mosaic_preview_png(const struct mosaic *m, const char *title, void **out, size_t *len);

/* Encodes width x height 8-bit RGB pixels (rows stride bytes apart; bgr:
 * in OpenCV's blue-green-red order) as a PNG; *out is malloc'd.
 * 0, -EINVAL, -ENOMEM, -EIO. */
int png_rgb8_encode(const uint8_t *px, int width, int height, size_t stride, bool bgr, void **out, size_t *len);

#ifdef __cplusplus
}
#endif

#endif

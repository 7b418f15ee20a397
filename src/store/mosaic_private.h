/* mosaic_private.h - what the store's mosaic files share with the preview
 * renderer (C++, OpenCV). */
#ifndef TOFMOSAIC_STORE_MOSAIC_PRIVATE_H
#define TOFMOSAIC_STORE_MOSAIC_PRIVATE_H

#include <stddef.h>

#include "tofmosaic/mosaic.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The preview of m as an 8-bit colour PNG: the range colour-mapped (near
 * red, far blue; empty dark grey), enlarged to about 1000 pixels wide, a
 * legend with the scale in metres and a title line below. *out is malloc'd.
 * 0, -EINVAL (no valid pixel is fine: an all-empty picture), -ENOMEM, -EIO. */
int mosaic_preview_png(const struct mosaic *m, const char *title, void **out, size_t *len);

#ifdef __cplusplus
}
#endif

#endif

/* image.h - packing 16-bit images into tofmosaic_image_t and back.
 * Private to the bus module and its tests: it exposes an lcm-gen type. */
#ifndef TOFMOSAIC_BUS_IMAGE_H
#define TOFMOSAIC_BUS_IMAGE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "tofmosaic_image_t.h"

/* Fills img with width*height GRAY16 pixels, zlib-compressed if asked;
 * img->data is malloc'd (free with image_release). 0 or -ENOMEM/-EIO. */
int image_pack16(tofmosaic_image_t *img, const uint16_t *px, int width, int height, bool zlib);
/* Unpacks a GRAY16 image that must be width x height into px. Checks every
 * field against the data it describes. 0 or -EINVAL with the reason in err. */
int image_unpack16(const tofmosaic_image_t *img, int width, int height, uint16_t *px,
		   char *err, size_t errlen);
void image_release(tofmosaic_image_t *img);

#endif

/* container_of.h - from a member's pointer back to the struct around it:
 * how a backend reaches its own state from the struct cam or struct tt it
 * embeds first (camera_private.h, turntable_private.h). */
#ifndef TOFMOSAIC_COMMON_CONTAINER_OF_H
#define TOFMOSAIC_COMMON_CONTAINER_OF_H

#include <stddef.h>

#define container_of(ptr, type, member) ((type *)((char *)(ptr) - offsetof(type, member)))

#endif

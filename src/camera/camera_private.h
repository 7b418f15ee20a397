/* camera_private.h - what a camera backend implements.
 *
 * Each backend embeds struct cam first in its own struct and recovers it
 * with container_of. Adding a backend is one file and one line in
 * camera.c's table. */
#ifndef TOFMOSAIC_CAMERA_PRIVATE_H
#define TOFMOSAIC_CAMERA_PRIVATE_H

#include <stddef.h>

#include "tofmosaic/camera.h"

#ifndef container_of
#define container_of(ptr, type, member) ((type *)((char *)(ptr) - offsetof(type, member)))
#endif

struct cam_ops {
	const char *name;
	/* NULL with errno set and a sentence in err on failure */
	struct cam *(*create)(const struct tm_config *cfg, struct sim_rig *rig, char *err, size_t errlen);
	int (*grab)(struct cam *c, struct tm_frame *out);
	void (*destroy)(struct cam *c);
};

struct cam {
	const struct cam_ops *ops;
	struct cam_info info;     /* filled by the backend's create */
};

extern const struct cam_ops cam_sim_ops;
extern const struct cam_ops cam_sr4k_ops;
extern const struct cam_ops cam_replay_ops;

#endif

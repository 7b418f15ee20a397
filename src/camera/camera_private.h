/* camera_private.h - what a camera backend implements.
 *
 * Each backend embeds struct cam first in its own struct and recovers it
 * with container_of. Adding a backend is one file and one line in
 * camera.c's table; its ops say what it can do (caps, on_usb, fix), so that
 * no caller outside its file names it. */
#ifndef TOFMOSAIC_CAMERA_PRIVATE_H
#define TOFMOSAIC_CAMERA_PRIVATE_H

#include <stdbool.h>
#include <stddef.h>

#include "common/container_of.h"
#include "tofmosaic/camera/camera.h"

struct cam_ops {
	const char *name;         /* [camera] backend's label for it */
	unsigned caps;            /* CAM_CAP_* (camera.h): what callers may count on */
	const struct cfg_key *keys; /* the sections it brings (config_rows.h), or NULL */
	/* NULL with errno set and a sentence in err on failure */
	struct cam *(*create)(const struct tm_config *cfg, struct sim_rig *rig, char *err, size_t errlen);
	int (*grab)(struct cam *c, struct tm_frame *out);
	void (*destroy)(struct cam *c);
	/* optional: whether the configured camera is on USB (its presence
	 * there is then watched); NULL: never */
	bool (*on_usb)(const struct tm_config *cfg);
	/* optional: what a person does about err from this backend; NULL
	 * (or a NULL answer) leaves it to the caller's general advice */
	const char *(*fix)(const struct tm_config *cfg, int err);
};

struct cam {
	const struct cam_ops *ops;
	struct cam_info info;     /* filled by the backend's create */
};

extern const struct cam_ops cam_sim_ops;
extern const struct cam_ops cam_sr4k_ops;
extern const struct cam_ops cam_replay_ops;

#endif

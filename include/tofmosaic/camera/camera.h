/* camera.h - a source of depth/amplitude/confidence frames.
 *
 * One interface, several backends (sim, sr4k, replay) chosen by the config
 * key [camera] backend. The caller owns the frames it passes in. */
#ifndef TOFMOSAIC_CAMERA_H
#define TOFMOSAIC_CAMERA_H

#include <stdbool.h>
#include <stddef.h>

#include "tofmosaic/common/config.h"
#include "tofmosaic/common/frame.h"

struct cam;
struct sim_rig;
struct tm_config;

struct cam_info {
	char backend[16];
	char model[32];          /* e.g. "SR4000" */
	char serial[32];
	char device[128];        /* what the backend opened, for status and logs */
	struct tm_intrinsics intr;
	double frame_period_s;   /* the camera's own frame period */
	char note[128];          /* where the lens model came from, or "" */
};

/* Creates the backend named by cfg->camera.backend. rig carries the simulated
 * turntable's true angle to the simulated camera; it may be NULL (the sim
 * then renders at angle 0). Returns NULL with errno set and a sentence in
 * err. The config must outlive the camera. */
struct cam *cam_create(const struct tm_config *cfg, struct sim_rig *rig, char *err, size_t errlen);

/* Grabs one frame into out, which must have the camera's width and height
 * and a confidence image. Sets utime, the images and (sim only) the true
 * pose; leaves index and angle to the caller. Returns 0, -EAGAIN on a
 * timeout, -ENODEV when the camera is gone, or another -errno. */
int cam_grab(struct cam *c, struct tm_frame *out);

const struct cam_info *cam_get_info(const struct cam *c);

void cam_destroy(struct cam *c);

/* What a backend can do: callers ask this, never the backend's name. */
enum cam_cap {
	CAM_CAP_USES_RIG  = 1u << 0, /* renders from the simulated rig's true angle */
	CAM_CAP_MAY_LEAVE = 1u << 1, /* hardware: may be absent at start, leave and come back (the
				      * daemon waits for it and reopens it) */
	CAM_CAP_RECORDED  = 1u << 2, /* serves recorded frames, already one a stop: never averaged */
};
/* The capabilities of the backend cfg->camera.backend names (0: unknown). */
unsigned cam_caps(const struct tm_config *cfg);
/* Whether the configured camera is on USB, where its presence is watched. */
bool cam_on_usb(const struct tm_config *cfg);
/* What a person does about err (an errno) from the configured camera, or
 * NULL when its backend has nothing more to say than the general advice. */
const char *cam_fix(const struct tm_config *cfg, int err);

/* The name of the configured backend, for messages ("?" if unknown). */
const char *cam_backend_name(const struct tm_config *cfg);

/* For the config room: the [camera] rows, and those backend i brings
 * (NULL: none) of the cam_backend_count() there are. */
extern const struct cfg_key cam_keys[];
size_t cam_backend_count(void);
const struct cfg_key *cam_backend_keys(size_t i);

#endif

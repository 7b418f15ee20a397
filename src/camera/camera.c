/* camera.c - the backend table, the [camera] rows and the one-line wrappers. */
#include <errno.h>
#include <stdio.h>
#include <string.h>

#include "camera/camera_private.h"
#include "tofmosaic/common/config_rows.h"

/* The backends, by their ops: a new one is its file and one line here.
 * [camera] backend holds an index into this table, and its labels are the
 * ops' names. */
static const struct cam_ops *const backends[] = {
	&cam_sim_ops,
	&cam_sr4k_ops,
	&cam_replay_ops,
};
#define NBACKENDS (sizeof(backends) / sizeof(backends[0]))

static const char *cam_backend_label(int i)
{
	return i >= 0 && (size_t)i < NBACKENDS ? backends[i]->name : NULL;
}

const struct cfg_key cam_keys[] = {
	K_ENUM(camera, backend, "sim", cam_backend_label, RESTART, "Where frames come from"),
	K_DBL(camera, fx, "250", 50, 2000, RESTART, "Focal length along x [px]"),
	K_DBL(camera, fy, "250", 50, 2000, RESTART, "Focal length along y [px]"),
	K_DBL(camera, cx, "89.5", 0, 176, RESTART, "Principal point x [px]"),
	K_DBL(camera, cy, "71.5", 0, 144, RESTART, "Principal point y [px]"),
	K_DBL(camera, k1, "-0.85", -5, 5, RESTART, "Radial distortion, r^2 term [1]"),
	K_DBL(camera, k2, "0.54", -5, 5, RESTART, "Radial distortion, r^4 term [1]"),
	K_DBL(camera, p1, "0", -5, 5, RESTART, "Tangential distortion p1 [1]"),
	K_DBL(camera, p2, "0", -5, 5, RESTART, "Tangential distortion p2 [1]"),
	K_DBL(camera, k3, "0", -5, 5, RESTART, "Radial distortion, r^6 term [1]"),
	K_DBL(camera, modulation_mhz, "30", 10, 60, RESTART,
	      "Modulation frequency [MHz] (5.0 m non-ambiguity range at 30 MHz)"),
	{ 0 }
};

size_t cam_backend_count(void)
{
	return NBACKENDS;
}

const struct cfg_key *cam_backend_keys(size_t i)
{
	return i < NBACKENDS ? backends[i]->keys : NULL;
}

/* The ops of the backend cfg names, or NULL. */
static const struct cam_ops *configured(const struct tm_config *cfg)
{
	return cam_backend_label(cfg->camera.backend) ? backends[cfg->camera.backend] : NULL;
}

const char *cam_backend_name(const struct tm_config *cfg)
{
	const char *name = cam_backend_label(cfg->camera.backend);
	return name ? name : "?";
}

unsigned cam_caps(const struct tm_config *cfg)
{
	const struct cam_ops *ops = configured(cfg);
	return ops ? ops->caps : 0;
}

bool cam_on_usb(const struct tm_config *cfg)
{
	const struct cam_ops *ops = configured(cfg);
	return ops && ops->on_usb && ops->on_usb(cfg);
}

const char *cam_fix(const struct tm_config *cfg, int err)
{
	const struct cam_ops *ops = configured(cfg);
	return ops && ops->fix ? ops->fix(cfg, err) : NULL;
}

struct cam *cam_create(const struct tm_config *cfg, struct sim_rig *rig, char *err, size_t errlen)
{
	const struct cam_ops *ops = configured(cfg);
	if (!ops) {
		snprintf(err, errlen, "camera: unknown backend %d", cfg->camera.backend);
		errno = EINVAL;
		return NULL;
	}
	struct cam *c = ops->create(cfg, rig, err, errlen);
	if (c) {
		c->ops = ops;
		snprintf(c->info.backend, sizeof(c->info.backend), "%s", ops->name);
	}
	return c;
}

int cam_grab(struct cam *c, struct tm_frame *out)
{
	if (out->width != c->info.intr.width || out->height != c->info.intr.height || !out->confidence)
		return -EINVAL;
	return c->ops->grab(c, out);
}

const struct cam_info *cam_get_info(const struct cam *c)
{
	return &c->info;
}

void cam_destroy(struct cam *c)
{
	if (c)
		c->ops->destroy(c);
}

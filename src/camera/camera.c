/* camera.c - the backend table and the one-line wrappers. */
#include <errno.h>
#include <stdio.h>
#include <string.h>

#include "camera/camera_private.h"
#include "tofmosaic/common/config.h"

/* A backend not built in keeps its row with a NULL ops and a sentence. */
static const struct backend {
	const char *name;
	const struct cam_ops *ops;
	const char *missing;
} backends[] = {
	{ "sim", &cam_sim_ops, NULL },
	{ "sr4k", &cam_sr4k_ops, NULL },
	{ "replay", &cam_replay_ops, NULL },
};

const char *const *cam_backend_names(void)
{
	static const char *names[sizeof(backends) / sizeof(backends[0]) + 1];
	for (size_t i = 0; i < sizeof(backends) / sizeof(backends[0]); i++)
		names[i] = backends[i].name;
	return names;
}

/* The row of the backend cfg names, or NULL. */
static const struct backend *row(const struct tm_config *cfg)
{
	for (size_t i = 0; i < sizeof(backends) / sizeof(backends[0]); i++)
		if (strcmp(backends[i].name, cfg->camera.backend) == 0)
			return &backends[i];
	return NULL;
}

/* Its ops, or NULL (unknown, or not built in). */
static const struct cam_ops *configured(const struct tm_config *cfg)
{
	const struct backend *b = row(cfg);
	return b ? b->ops : NULL;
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
	const struct backend *b = row(cfg);
	if (!b) {
		snprintf(err, errlen, "camera: unknown backend '%s'", cfg->camera.backend);
		errno = EINVAL;
		return NULL;
	}
	if (!b->ops) {
		snprintf(err, errlen, "camera %s: %s", b->name, b->missing);
		errno = ENOTSUP;
		return NULL;
	}
	struct cam *c = b->ops->create(cfg, rig, err, errlen);
	if (c) {
		c->ops = b->ops;
		snprintf(c->info.backend, sizeof(c->info.backend), "%s", b->name);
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

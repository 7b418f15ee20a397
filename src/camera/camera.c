/* camera.c - the backend table and the one-line wrappers. */
#include <errno.h>
#include <stdio.h>
#include <string.h>

#include "camera/camera_private.h"
#include "tofmosaic/config.h"

/* A backend not built in keeps its row with a NULL ops and a sentence. */
static const struct {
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

static const struct cam_ops *configured(const struct tm_config *cfg)
{
	for (size_t i = 0; i < sizeof(backends) / sizeof(backends[0]); i++)
		if (strcmp(backends[i].name, cfg->camera.backend) == 0)
			return backends[i].ops;
	return NULL;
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
	for (size_t i = 0; i < sizeof(backends) / sizeof(backends[0]); i++) {
		if (strcmp(backends[i].name, cfg->camera.backend) != 0)
			continue;
		if (!backends[i].ops) {
			snprintf(err, errlen, "camera %s: %s", backends[i].name, backends[i].missing);
			errno = ENOTSUP;
			return NULL;
		}
		struct cam *c = backends[i].ops->create(cfg, rig, err, errlen);
		if (c) {
			c->ops = backends[i].ops;
			snprintf(c->info.backend, sizeof(c->info.backend), "%s", backends[i].name);
		}
		return c;
	}
	snprintf(err, errlen, "camera: unknown backend '%s'", cfg->camera.backend);
	errno = EINVAL;
	return NULL;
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

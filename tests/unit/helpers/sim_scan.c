/* sim_scan.c - see sim_scan.h. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sim_scan.h"
#include "tofmosaic/camera/camera.h"
#include "tofmosaic/common/geom.h"
#include "tofmosaic/common/sim_rig.h"
#include "tofmosaic/config/config.h"

struct sim_scan *sim_scan_make(const char *scene, int stops, double step_deg, void (*tweak)(struct tm_config *))
{
	struct sim_scan *s = calloc(1, sizeof(*s));
	if (!s)
		return NULL;
	cfg_defaults(&s->cfg);
	if (cfg_set(&s->cfg, "camera", "backend", "sim", NULL, 0) < 0)
		abort();
	if (cfg_set(&s->cfg, "sim", "scene", scene, NULL, 0) < 0)
		abort();
	if (tweak)
		tweak(&s->cfg);
	char err[256];
	struct sim_rig *rig = sim_rig_new();
	struct cam *cam = rig ? cam_create(&s->cfg, rig, err, sizeof(err)) : NULL;
	if (!cam) {
		fprintf(stderr, "sim_scan: %s\n", rig ? err : "no rig");
		sim_rig_free(rig);
		free(s);
		return NULL;
	}
	s->intr = cam_get_info(cam)->intr;
	s->n = stops;
	s->f = calloc((size_t)stops, sizeof(*s->f));
	s->world = calloc((size_t)stops, sizeof(*s->world));
	s->in = calloc((size_t)stops, sizeof(*s->in));
	struct tm_pose inv0;
	for (int k = 0; s->f && s->world && s->in && k < stops; k++) {
		s->f[k] = tm_frame_new(s->intr.width, s->intr.height, true);
		sim_rig_set_angle(rig, k * step_deg);
		if (!s->f[k] || cam_grab(cam, s->f[k]) < 0)
			break;
		s->f[k]->index = (uint32_t)k;
		s->f[k]->has_angle = true;
		s->f[k]->angle_deg = k * step_deg;
		s->world[k] = s->f[k]->truth;
		if (k == 0)
			geom_pose_inverse(&s->world[0], &inv0);
		s->in[k].frame = s->f[k];
		geom_pose_compose(&inv0, &s->world[k], &s->in[k].pose);
	}
	cam_destroy(cam);
	sim_rig_free(rig);
	for (int k = 0; k < stops; k++)
		if (!s->f || !s->in || !s->world || !s->f[k] || s->in[k].frame != s->f[k]) {
			sim_scan_free(s);
			return NULL;
		}
	return s;
}

void sim_scan_free(struct sim_scan *s)
{
	if (!s)
		return;
	for (int k = 0; s->f && k < s->n; k++)
		tm_frame_free(s->f[k]);
	free(s->f);
	free(s->world);
	free(s->in);
	free(s);
}

/* sim_rig.c - the simulated table's true angle, shared by the simulated
 * turntable (which writes it) and the simulated camera (which renders from
 * it). The grab may run on another thread than the turntable, hence the lock. */
#include <errno.h>
#include <pthread.h>
#include <stdlib.h>

#include "tofmosaic/common/sim_rig.h"

struct sim_rig {
	pthread_mutex_t lock;
	double angle_deg;
};

struct sim_rig *sim_rig_new(void)
{
	struct sim_rig *r = calloc(1, sizeof(*r));
	if (!r) {
		errno = ENOMEM;
		return NULL;
	}
	pthread_mutex_init(&r->lock, NULL);
	return r;
}

void sim_rig_free(struct sim_rig *r)
{
	if (!r)
		return;
	pthread_mutex_destroy(&r->lock);
	free(r);
}

void sim_rig_set_angle(struct sim_rig *r, double true_deg)
{
	pthread_mutex_lock(&r->lock);
	r->angle_deg = true_deg;
	pthread_mutex_unlock(&r->lock);
}

double sim_rig_angle(struct sim_rig *r)
{
	pthread_mutex_lock(&r->lock);
	double a = r->angle_deg;
	pthread_mutex_unlock(&r->lock);
	return a;
}

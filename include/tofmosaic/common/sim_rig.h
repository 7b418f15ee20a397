/* sim_rig.h - the simulated mechanics that the simulated turntable moves and
 * the simulated camera looks from: the table's true angle, which differs from
 * the commanded one by backlash and noise. Thread-safe. */
#ifndef TOFMOSAIC_SIM_RIG_H
#define TOFMOSAIC_SIM_RIG_H

struct sim_rig;

/* NULL with errno set */
struct sim_rig *sim_rig_new(void);
void sim_rig_free(struct sim_rig *rig);
void sim_rig_set_angle(struct sim_rig *rig, double true_deg);
/* The table's true angle [deg]; 0 until the turntable sets it. */
double sim_rig_angle(struct sim_rig *rig);

#endif

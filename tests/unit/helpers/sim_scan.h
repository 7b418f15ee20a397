/* sim_scan.h - a scan rendered in-process by the simulated SR4000 for the
 * tests: frames with their true poses in the simulator's world and relative
 * to frame 0 (what ground_truth.txt holds), ready for mosaic_build(). */
#ifndef TOFMOSAIC_TEST_SIM_SCAN_H
#define TOFMOSAIC_TEST_SIM_SCAN_H

#include "tofmosaic/common/config.h"
#include "tofmosaic/common/frame.h"
#include "tofmosaic/vision/mosaic.h"

struct sim_scan {
	struct tm_config cfg;
	struct tm_intrinsics intr;
	int n;
	struct tm_frame **f;
	struct tm_pose *world;     /* true pose of frame k in the world */
	struct mosaic_input *in;   /* frame k with its pose relative to frame 0 */
};

/* The daemon's default config with scene, then tweak (may be NULL); the
 * table exactly at k * step_deg. NULL on failure (a message on stderr). */
struct sim_scan *sim_scan_make(const char *scene, int stops, double step_deg, void (*tweak)(struct tm_config *));
void sim_scan_free(struct sim_scan *s);

#endif

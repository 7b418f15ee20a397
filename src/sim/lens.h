/* lens.h - the OpenCV camera model (pinhole + Brown-Conrady k1 k2 p1 p2 k3),
 * forward and inverse, for the simulator and the benchmarks that need the
 * true ray through a pixel. Pixel (0,0) is the centre of the top-left pixel;
 * camera axes x right, y down, z forward. */
#ifndef TOFMOSAIC_SIM_LENS_H
#define TOFMOSAIC_SIM_LENS_H

#include "tofmosaic/common/frame.h"

/* Pixel coordinates of the camera-frame point p (p[2] > 0). */
void lens_project(const struct tm_intrinsics *in, const double p[3], double uv[2]);

/* Distorts normalised pinhole coordinates xy = (X/Z, Y/Z). */
void lens_distort(const struct tm_intrinsics *in, const double xy[2], double out[2]);

/* The unit ray (camera frame, z > 0) whose projection is pixel (u, v):
 * Newton's method on the distortion, converged to < 1e-12 in normalised
 * coordinates. Returns 0, or -EDOM when the model does not invert there
 * (the distortion folds over or Newton does not converge). */
int lens_unproject(const struct tm_intrinsics *in, double u, double v, double ray[3]);

#endif

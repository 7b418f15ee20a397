/* frame.h - one SR4000-style frame and the camera model it was taken with.
 *
 * Pixel (0,0) is the centre of the top-left pixel; images are row-major,
 * width*height uint16 each. Camera axes are OpenCV's: x right, y down,
 * z forward (the optical axis). */
#ifndef TOFMOSAIC_FRAME_H
#define TOFMOSAIC_FRAME_H

#include <stdbool.h>
#include <stdint.h>

#define TM_SR4K_WIDTH 176
#define TM_SR4K_HEIGHT 144
/* Amplitude bit 15: the pixel was saturated; its depth is not valid. */
#define TM_AMP_SATURATED 0x8000u
/* Nearer than this an SR4000 reading is not a distance (its operating
 * range starts at 0.1 m): a wrapped far surface, or nothing. Every source
 * of frames (camera backends, the simulator, the importer) writes depth 0
 * there. */
#define TM_MIN_DEPTH_M 0.1

/* OpenCV pinhole + Brown-Conrady model: dist = k1, k2, p1, p2, k3. */
struct tm_intrinsics {
	int width, height;
	double fx, fy, cx, cy;
	double dist[5];
};

/* A rigid pose: translation in metres and a unit quaternion (x, y, z, w),
 * the order of a TUM RGB-D line. Maps points of the posed frame into the
 * reference frame: p_ref = R p + t. */
struct tm_pose {
	double t[3];
	double q[4];
};

struct tm_frame {
	uint32_t index;          /* stop number in its scan, from 0 */
	int64_t utime;           /* acquisition time, µs since the Unix epoch */
	int width, height;
	uint16_t *depth;         /* z-depth along the optical axis [mm], 0 = no data */
	uint16_t *amplitude;     /* raw as the camera reports it (bit 15 = saturated) */
	uint16_t *confidence;    /* 0xFFFF = best; NULL when the source has none */
	bool has_angle;
	double angle_deg;        /* commanded turntable angle [deg], grows panning right */
	bool has_truth;
	struct tm_pose truth;    /* simulator only: true camera pose in the turntable frame */
};

/* Returns a zeroed frame with its three images allocated (confidence only if
 * asked), or NULL with errno set. Free with tm_frame_free(). */
struct tm_frame *tm_frame_new(int width, int height, bool with_confidence);
void tm_frame_free(struct tm_frame *f);
/* Copies pixels and metadata; both frames must have the same size.
 * Returns 0 or -EINVAL. */
int tm_frame_copy(struct tm_frame *dst, const struct tm_frame *src);

/* A stop's average of several frames ([scan] frames_per_stop): each depth
 * the mean of the frames where it is valid (no data where it is valid in
 * half of them or fewer, or saturated in any), the amplitudes' mean with
 * saturation kept, the lowest confidence; utime and truth the first's. */
struct tm_frame_avg;
/* NULL with errno set. Free with tm_frame_avg_free(). */
struct tm_frame_avg *tm_frame_avg_new(int width, int height);
void tm_frame_avg_free(struct tm_frame_avg *a);
/* Adds in (the stop's k-th frame, from 0) to the sums; k = 0 starts a new
 * average into out (its confidence, utime and truth). Same sizes. */
void tm_frame_avg_add(struct tm_frame_avg *a, int k, const struct tm_frame *in, struct tm_frame *out);
/* The average of the n frames added into out's depth and amplitude. */
void tm_frame_avg_end(const struct tm_frame_avg *a, int n, struct tm_frame *out);

/* The published SR4000 calibration (ARCHITECTURE.md, "Facts"): f = 250 px, strong barrel. */
void tm_intrinsics_sr4000(struct tm_intrinsics *out);

#endif

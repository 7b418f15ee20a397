/* mosaic.h - one panoramic depth mosaic from registered frames: the pure
 * computation (C++17 inside, src/vision/mosaic.cpp; none of its types here,
 * no exception crosses this header). Nothing here reads or writes files,
 * logs or knows about LCM: the daemon's worker may call any of it.
 * Files are mosaic_io.h's, the bus message bus.h's.
 *
 * Conventions as vision.h: the reference frame is frame 0's camera (x right,
 * y down, z forward), metres; a pose maps points of its frame into the
 * reference frame, p_ref = R p + t.
 *
 * The mosaic. Every pixel (u, v) (u the column, v the row; (0,0) the centre
 * of the top-left pixel) is a ray from the mosaic centre c, in the basis
 *     down = axis, forward = the reference camera's z made perpendicular to
 *     the axis (azimuth 0), right = down x forward,
 * and holds the range [m] along that ray to the first surface: the point is
 * c + range * dir(u, v). The projections (the values are mosaic_t's):
 *   cylindrical  azimuth theta = u0 + u du [rad], growing to the right;
 *                h = v0 + v dv, the slope (tan of the angle below the
 *                horizontal plane, positive down like the rows):
 *                dir ~ sin(theta) right + h down + cos(theta) forward.
 *   spherical    theta as cylindrical; phi = v0 + v dv [rad] below the
 *                horizontal plane: dir = cos(phi) (sin(theta) right +
 *                cos(theta) forward) + sin(phi) down.
 *   planar       the image plane of frame 0 (the reference camera's own axes,
 *                whatever the axis): x = (u - u0) / du, y = (v - v0) / dv
 *                (u0, v0 the principal point, du, dv the focal lengths
 *                [px]): dir ~ (x, y, 1) in the reference frame.
 * A full turn (cylindrical and spherical only) has du = 2 pi / width exactly
 * and column `width` is column 0 again.
 *
 * How it is made. Each frame's depth map becomes a surface of triangles
 * between neighbouring valid pixels (never across a depth edge: a triangle
 * whose z-depths differ by more than edge_rel * z + edge_abs_m is dropped,
 * which also isolates flying pixels). Each frame's triangles are rasterised
 * into the mosaic grid (the exact hit of the pixel's ray with the triangle's
 * plane; the nearest hit per frame wins, a z-buffer). The hits of all frames
 * at a pixel are fused: the hit with the largest support of hits agreeing
 * within gate_sigma (their combined sensor sigma, from the confidence) plus
 * gate_abs_m is the consensus; the agreeing hits are averaged with weights
 * 1/sigma^2 (tapered over the outer feather_px pixels of each frame so that
 * seams blend), the others rejected as outliers. A pixel that no frame's
 * surface covers stays empty (range 0): no depth is invented.
 *
 * Amplitude. Each frame's amplitude is divided by the illumination falloff
 * cos^falloff_power of each pixel's off-axis angle (through the lens model)
 * and by the frame's exposure gain, estimated from the overlaps (least
 * squares on the mean log ratios, per pair of frames, of their agreeing hits'
 * amplitudes times the squared range from each hit's own camera, the first
 * frame used fixed at 1); the result is in that frame's counts at the image
 * centre. */
#ifndef TOFMOSAIC_MOSAIC_H
#define TOFMOSAIC_MOSAIC_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "tofmosaic/common/frame.h"
#include "tofmosaic/common/projection.h"
#include "tofmosaic/vision/vision.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Where the axis came from (mosaic.json "axis_source"). */
enum mosaic_axis_source {
	MOSAIC_AXIS_CALIBRATION = 1,  /* params.turntable */
	MOSAIC_AXIS_POSES = 2,        /* fitted to the frames' poses */
	MOSAIC_AXIS_CAMERA_Y = 3,     /* neither: the reference camera's y axis */
	MOSAIC_AXIS_SCAN_RIG = 4,     /* params.turntable, fitted to this scan (turntable_from_scan) */
};
const char *mosaic_axis_source_name(enum mosaic_axis_source s);

/* Everything that turns a pixel into a ray (mosaic.json holds the same). */
struct mosaic_geom {
	enum mosaic_projection projection;
	int width, height;
	bool full_turn;
	double centre[3];         /* [m] ray origin, reference frame */
	double axis[3];           /* unit: the rotation axis, "down" of the mosaic */
	double forward[3];        /* unit, perpendicular to axis: azimuth 0 */
	double u0, du, v0, dv;    /* see the top of this file */
};

struct mosaic_params {
	enum mosaic_projection projection;  /* default cylindrical */
	double pixel_deg;         /* angular pixel size; 0 = the camera's own, atan(1/fx) */
	int full_turn;            /* -1: when the frames cover every azimuth; 0 never; 1 always */
	/* A fixed extent instead of the frames' own: azimuth right of forward
	 * and elevation below the horizon [deg] (planar: the angles whose
	 * tangents bound the image plane). Pixels outside every frame stay
	 * empty; frames outside it are clipped. */
	bool extent_set;
	double az_min_deg, az_max_deg, el_min_deg, el_max_deg;
	struct vis_turntable turntable;  /* .valid: the calibrated axis (camera coordinates) */
	bool turntable_from_scan; /* turntable is the registration's fit to this scan, not a stored calibration */
	bool centre_set;          /* use centre[] instead of the one on the axis */
	double centre[3];
	double min_confidence;    /* pixels below it (0..65535) are not used */
	double edge_rel, edge_abs_m;  /* depth-edge threshold (see the top) */
	double gate_sigma, gate_abs_m; /* agreement of hits: k sigma + abs */
	double sigma_floor_m;     /* smallest sensor sigma believed */
	double feather_px;        /* weight taper at frame borders [camera px], 0 = none */
	double falloff_power;     /* cos^N falloff compensation, 0 = none */
	bool exposure;            /* estimate per-frame gains from the overlaps */
	bool wrap_reject;         /* leave out pixels whose amplitude says their range wrapped */
	int max_width, max_height; /* a larger mosaic is refused (-E2BIG) */
};

/* cylindrical, the camera's pixel, extent from the frames, a full turn when
 * covered, min_confidence 16384, edge 0.05 z + 2 cm, gate 3 sigma + 5 mm,
 * sigma floor 1 mm, feather 8 px, cos^4, exposure on, at most 4096 x 4096
 * (what the 16-bit PNG reader takes). */
void mosaic_params_default(struct mosaic_params *p);

/* One frame and its pose. A frame with missing set (no pose) is left out. */
struct mosaic_input {
	const struct tm_frame *frame;
	struct tm_pose pose;      /* of the frame in the reference frame */
	bool missing;
};

enum mosaic_frame_status {
	MOSAIC_FRAME_USED = 0,
	MOSAIC_FRAME_NO_POSE = 1,     /* missing */
	MOSAIC_FRAME_BAD_POSE = 2,    /* not finite, or not a rotation */
	MOSAIC_FRAME_BAD_SIZE = 3,    /* not the intrinsics' size */
	MOSAIC_FRAME_NO_SURFACE = 4,  /* no triangle survives (no valid pixels) */
};
/* "used", "no pose", "bad pose", "wrong size", "no surface" */
const char *mosaic_frame_status_name(enum mosaic_frame_status s);

struct mosaic_frame_report {
	uint32_t index;           /* the frame's own index */
	enum mosaic_frame_status status;
	double gain;              /* exposure relative to the first frame used (1 if not estimated) */
	int pixels;               /* mosaic pixels where it is among the fused hits */
};

struct mosaic {
	struct mosaic_geom g;
	enum mosaic_axis_source axis_source;
	double axis_fit_rms_m;    /* MOSAIC_AXIS_POSES: residual of the fit */
	double pixel_rad;         /* the angular pixel size used */
	float *range;             /* [width*height] [m] from the centre, 0 = empty */
	float *amplitude;         /* [width*height] compensated amplitude, 0 where empty */
	uint8_t *count;           /* [width*height] hits fused (saturates at 255), 0 = empty */
	uint16_t *frame_lo, *frame_hi; /* [width*height] lowest and highest input
					* position among the fused hits (seams are where they change) */
	int valid;                /* pixels with a range */
	int nframes;              /* inputs */
	int frames_used;
	struct mosaic_frame_report *frames;  /* [nframes], in input order */
	int rejected_hits;        /* hits refused as outliers */
	double ms;                /* wall time of mosaic_build */
};

/* Builds the mosaic of in[0..n-1] (all frames intr's size). *out is
 * allocated (free with mosaic_free). Returns 0; -EINVAL with a sentence in
 * err for no usable frame, bad parameters or an extent that does not work
 * out (planar beyond 75 deg off frame 0's axis is clipped to it, not
 * refused); -E2BIG for a mosaic over max_width x max_height; -ENOMEM; -EIO
 * for anything unexpected inside. A single frame gives that frame's mosaic. */
int mosaic_build(const struct tm_intrinsics *intr, const struct mosaic_input *in, int n,
		 const struct mosaic_params *p, struct mosaic **out, char *err, size_t errlen);
void mosaic_free(struct mosaic *m);

/* The unit ray of pixel (u, v) (real-valued) in the reference frame.
 * 0, or -EINVAL for a bad geometry or a pixel with no ray (planar or
 * cylindrical values that overflow). */
int mosaic_pixel_ray(const struct mosaic_geom *g, double u, double v, double dir[3]);
/* centre + range * ray: the 3D point of pixel (u, v) at range [m]. */
int mosaic_pixel_point(const struct mosaic_geom *g, double u, double v, double range_m, double p[3]);
/* The inverse: the pixel (u, v) whose ray passes through p (reference frame)
 * and the range to it. For a full turn u is in [-0.5, width - 0.5): the
 * nearest column is round(u). -EDOM for a point
 * the projection cannot show (behind the plane, on the axis, at the centre). */
int mosaic_point_pixel(const struct mosaic_geom *g, const double p[3], double *u, double *v, double *range_m);

#ifdef __cplusplus
}
#endif

#endif

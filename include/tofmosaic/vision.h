/* vision.h - registration of SR4000 frames, the C face of the C++17 vision
 * module (OpenCV, Eigen inside; none of their types here, no exception
 * crosses this header: every function catches and returns -EIO).
 *
 * Conventions: camera axes as OpenCV (x right, y down, z forward), metres.
 * A pose "of B in A" maps points of frame B into frame A: p_A = R p_B + t.
 * Pure functions and value types: nothing here logs, reads files or knows
 * about LCM; the worker thread may call any of it. */
#ifndef TOFMOSAIC_VISION_H
#define TOFMOSAIC_VISION_H

#include <stdbool.h>
#include <stddef.h>

#include "tofmosaic/frame.h"

#ifdef __cplusplus
extern "C" {
#endif

/* --- parameters ----------------------------------------------------------- */

struct vis_params {
	bool rigid;               /* fix scale = 1 (otherwise a 7-parameter similarity) */
	double gate_rot_deg;      /* a result further than this from the prior is refused */
	double gate_trans_m;      /* the same for translation */
	int min_tiepoints;        /* fewer inlier tiepoints: the features do not decide */
	int icp_iterations;       /* dense refinement, at most */
	double min_confidence;    /* pixels below this confidence (0..65535) are not used */
	bool prior_unknown;       /* the prior is only a starting point (frames without a
				     commanded angle): nothing is held to it */
};

/* The defaults: gates wide enough for an uncalibrated turntable (DESIGN.md:
 * a bare-rotation prior is off by 1-2° and 1-4 cm). */
void vis_params_default(struct vis_params *p);

/* --- one frame, prepared --------------------------------------------------- */

/* A frame made ready for registration: undistorted 3D points and normals,
 * validity masks (low confidence, saturated, flying pixels at depth edges),
 * the preprocessed amplitude and its keypoints and descriptors. Built once per
 * frame (in the worker, while the table moves on) and reused for every pair
 * the frame is in. */
struct vis_view;

/* Copies what it needs from f. NULL with errno set and a sentence in err:
 * EINVAL for a frame whose size differs from intr, or with no usable pixel. */
struct vis_view *vis_view_new(const struct tm_intrinsics *intr, const struct tm_frame *f,
			      const struct vis_params *p, char *err, size_t errlen);
void vis_view_free(struct vis_view *v);
/* Valid 3D points and keypoints in the view (for reports and tests). */
int vis_view_points(const struct vis_view *v);
int vis_view_keypoints(const struct vis_view *v);

/* --- a pair ---------------------------------------------------------------- */

enum vis_method {
	VIS_METHOD_FEATURES = 1,  /* tiepoints + robust 3D similarity */
	VIS_METHOD_DENSE = 2,     /* dense refinement (point-to-plane ICP) decided */
	VIS_METHOD_PRIOR = 3,     /* both failed: the turntable prior itself, flagged */
	VIS_METHOD_LOOP = 4,      /* a pose moved by loop closure */
};

/* How a pose was decided. Every pose carries one. */
struct vis_quality {
	enum vis_method method;
	bool flagged;             /* the pose is a fallback or failed a check: do not trust it blindly */
	int tiepoints;            /* matched tiepoints with valid 3D on both sides */
	int inliers;              /* tiepoints consistent with the similarity */
	double feature_rms_m;     /* RMS 3D residual of the inliers */
	double scale;             /* of the similarity (1 when rigid or not estimated) */
	bool refined;             /* dense refinement was accepted (from the tiepoints or the prior) */
	int dense_points;         /* correspondences in the last ICP iteration */
	double dense_rms_m;       /* their point-to-plane RMS */
	int refine_ties;          /* tiepoints matched again about the refined pose and held in a last refinement (0: none) */
	double residual_rms_m;    /* of the deciding method */
	double prior_dev_deg;     /* rotation between the result and the prior */
	double prior_dev_m;       /* translation between them */
	double ms;                /* wall time of the registration */
	char note[128];           /* why a fallback fired, "" otherwise */
};

const char *vis_method_name(enum vis_method m);

/* Registers cur to prev: *out = pose of cur in prev, starting from *prior
 * (the same meaning, from the turntable). Always fills *out and *q (on
 * -EINVAL *out is the prior, or the identity when the prior itself is bad).
 * Returns 0 when features or dense refinement decided, 1 when it fell back to
 * the prior (q->flagged), or -EINVAL (bad prior, parameters or views, with
 * the reason in q->note) / -EIO. q->flagged may also be set with 0: a dense
 * result on plain geometry that left some directions at the prior. p NULL:
 * the defaults. */
int vis_register(const struct vis_view *prev, const struct vis_view *cur, const struct tm_pose *prior,
		 const struct vis_params *p, struct tm_pose *out, struct vis_quality *q);

/* --- the turntable --------------------------------------------------------- */

/* The rotation axis in camera coordinates (the same for every table angle:
 * the camera turns with the table) and how angles map onto it. */
struct vis_turntable {
	bool valid;
	double axis[3];           /* unit direction; a growing angle turns the camera right about it */
	double point[3];          /* [m] the point of the axis nearest the camera centre */
	double angle_scale;       /* true angle = angle_scale * commanded (gearing error) */
	double rms_deg, rms_m;    /* fit residuals */
	int poses;                /* poses the fit used */
};

/* The prior for a move from from_deg to to_deg: the pose of the camera at
 * to_deg in the camera at from_deg. calib NULL or !valid: a bare rotation
 * about the camera's +y axis (DESIGN.md's uncalibrated case). */
void vis_turntable_prior(const struct vis_turntable *calib, double from_deg, double to_deg, struct tm_pose *out);

/* Fits axis, point and angle scale to poses[i] (of frame i in frame 0) taken
 * at commanded angles_deg[i]. Needs at least 3 poses spanning 20° or more.
 * 0, or -EINVAL (too few or degenerate) with *out->valid false. */
int vis_fit_turntable(const struct tm_pose *poses, const double *angles_deg, int n, struct vis_turntable *out);

/* --- the pose graph ---------------------------------------------------------- */

struct vis_edge {
	int from, to;
	struct tm_pose rel;       /* pose of `to` in `from` */
	double w_rot;             /* information weight of the rotation [1/rad^2] */
	double w_trans;           /* of the translation [1/m^2] */
};

/* Misfit of an edge: the rotation angle and the translation length of
 * rel^-1 * poses[from]^-1 * poses[to]. With poses chained from the k->k+1
 * edges, the worst edge is the loop edge: the closure error. */
struct vis_loop_report {
	double before_deg, before_m;  /* the worst edge misfit with the poses as given */
	double after_deg, after_m;    /* the same with the optimised poses */
	int iterations;               /* linearisations (Levenberg-Marquardt steps) */
};

/* Optimises poses[1..n-1] (poses[0] stays fixed: the reference) so that they
 * agree best with the edges in the weighted least-squares sense, spreading a
 * loop's error over the chain; poses[] is the starting point (chain the
 * k->k+1 edges for it). rep may be NULL. 0, or -EINVAL (an edge out of
 * range, a weight not positive, a pose not finite, a pose no edge connects
 * to pose 0; poses[] is then untouched) / -EIO. */
int vis_optimize_poses(struct tm_pose *poses, int n, const struct vis_edge *edges, int nedges,
		       struct vis_loop_report *rep);

/* --- the camera model ---------------------------------------------------------- */

/* Fits the OpenCV model (fx, fy, cx, cy and dist = k1, k2, p1, p2, k3) to
 * recorded per-pixel rays: pixel (u, v) = (column, row) of the row-major
 * width x height arrays sees the ray (x/z, y/z), camera axes as OpenCV's
 * (x grows with the column, y with the row; any unit). Pixels with z <= 0,
 * a non-finite value or a ray far outside any lens are skipped; pixels that
 * disagree with a first fit (wrapped or near-zero readings, whose slopes
 * are noise) are dropped and the model refitted. Fills *out (width and
 * height too) and *rms_px (may be NULL): the RMS reprojection error [px] of
 * the pixels kept. 0, -EINVAL (fewer than 100 usable pixels, most pixels
 * not fitting one model, an RMS error above 1 px, or fx or fy <= 0: axes
 * not OpenCV's), or -EIO. */
int vis_fit_intrinsics(const float *x, const float *y, const float *z, int width, int height,
		       struct tm_intrinsics *out, double *rms_px);

#ifdef __cplusplus
}
#endif

#endif

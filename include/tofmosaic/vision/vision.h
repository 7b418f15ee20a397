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

#include "tofmosaic/common/frame.h"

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

/* The defaults: gates wide enough for an uncalibrated turntable (ARCHITECTURE.md,
 * "Facts": a bare-rotation prior is off by 1-2° and 1-4 cm). */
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
	char note[128];           /* why a fallback fired or why flagged, or a remark; "" when plain */
	/* The MAP view of the pair (vis_register_map). info: the data's own
	 * information about the result (surfaces and tiepoints, no prior), a
	 * 6 x 6 row-major matrix in the left tangent of the result (rotation
	 * vector [rad], then translation [m]): what the whole-scan adjustment
	 * weighs the pair by. prior_chi2: the result's distance from the prior
	 * in the prior's own metric (6 degrees of freedom). post_sd_deg/m: the
	 * largest standard deviation of the result, data and prior together.
	 * data_pose: the pose the data alone favour, the result with the
	 * prior's pull taken out (to first order, in the directions the data
	 * fix; elsewhere the result's): what the whole-scan adjustment, which
	 * weighs the rig's prior itself, measures the pair by, so that a prior
	 * is not counted twice (once in the pair, once in the adjustment). */
	double info[36];
	double prior_chi2;
	double post_sd_deg, post_sd_m;
	struct tm_pose data_pose;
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

/* The same as a MAP estimate: the data's information plus the prior's,
 * prior_cov its 6 x 6 covariance (vis_turntable_prior_cov), so that the
 * directions the surfaces leave free (a plain wall) come from the prior
 * and not from ICP sliding. The result is flagged, beside vis_register's
 * reasons, when it and the prior disagree beyond the prior's uncertainty.
 * prior_cov NULL: the uncalibrated rig's about the prior's own turn.
 * vis_register is this with p->prior_unknown's behaviour kept (no prior
 * held at all) and otherwise the uncalibrated covariance. */
int vis_register_map(const struct vis_view *prev, const struct vis_view *cur, const struct tm_pose *prior,
		     const double *prior_cov, const struct vis_params *p, struct tm_pose *out,
		     struct vis_quality *q);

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
	/* What the calibration knows, as standard deviations (0: not known;
	 * the prior then falls back to VIS_RIG_* below): of the axis direction,
	 * of the point across the axis, of one stop's true angle about the
	 * commanded one (noise and backlash), and of one stop's pose about the
	 * ideal turn (wobble, play). scans: how many scans it rests on. */
	double sd_axis_deg, sd_point_m, sd_angle_deg, sd_wobble_deg, sd_wobble_m;
	int scans;
};

/* How far an uncalibrated rig may plausibly be from a bare rotation about
 * the camera's y axis (ARCHITECTURE.md, "Facts": a camera pitched a few degrees on an axis
 * tilted a degree, a lens centre a few centimetres off the axis), and what
 * one stop of any table does about its commanded angle. */
#define VIS_RIG_TILT_DEG 6.0        /* the axis from the camera's y axis */
#define VIS_RIG_LEVER_M 0.08        /* the axis from the camera centre */
#define VIS_RIG_ANGLE_DEG 0.3       /* a stop's angle: noise and backlash */
#define VIS_RIG_WOBBLE_DEG 0.03     /* a stop's pose about the ideal turn */
#define VIS_RIG_WOBBLE_M 0.0005
/* How well one scan knows its rig at best (its poses share their errors):
 * a one-scan calibration is never said to be better, and one that says
 * nothing of its own uncertainty (written before calibrations did) is
 * taken as this. */
#define VIS_CALIB_SD_AXIS_DEG 0.3
#define VIS_CALIB_SD_POINT_M 0.005

/* The prior for a move from from_deg to to_deg: the pose of the camera at
 * to_deg in the camera at from_deg. calib NULL or !valid: a bare rotation
 * about the camera's +y axis (the uncalibrated case). */
void vis_turntable_prior(const struct vis_turntable *calib, double from_deg, double to_deg, struct tm_pose *out);

/* The prior's uncertainty for the same move: a 6 x 6 row-major covariance
 * in the left tangent of the prior pose (rotation vector [rad], then
 * translation [m]). With a calibration, a pair is one angle (the turn about
 * the axis, moving the translation with it) plus small residual motion;
 * without one, the axis itself may be VIS_RIG_TILT_DEG and VIS_RIG_LEVER_M
 * off, so the rotation across it and the translation grow with the step. */
void vis_turntable_prior_cov(const struct vis_turntable *calib, double from_deg, double to_deg, double cov[36]);

/* Fits axis, point and angle scale to poses[i] (of frame i in frame 0) taken
 * at commanded angles_deg[i]. Needs at least 3 poses spanning 20° or more.
 * 0, or -EINVAL (too few or degenerate) with *out->valid false. */
int vis_fit_turntable(const struct tm_pose *poses, const double *angles_deg, int n, struct vis_turntable *out);

/* What one scan does to a calibration kept over many (vis_rig_merge). */
enum vis_rig_verdict {
	VIS_RIG_STARTED = 0,      /* there was none: the scan's fit starts it */
	VIS_RIG_REFINED = 1,      /* the scan agrees: the two are combined */
	VIS_RIG_CHANGED = 2,      /* it disagrees beyond both uncertainties: the rig changed
				     (camera remounted, axis knocked), a new estimate starts */
};
/* Disagreement (in joint standard deviations of the axis or the point)
 * beyond which a scan's rig is another rig. */
#define VIS_RIG_CHANGED_SIGMAS 4.0

/* Combines a stored calibration (NULL or !valid: none) with one scan's
 * rig fit (vis_rig_report.rig, its sd_* figures floored at what one scan
 * can know, VIS_CALIB_SD_*): the axis and point weighted by their
 * information, the angle noise, wobble and gearing by the scans each rests
 * on. *out is the calibration to keep; *sigmas (may be NULL) the
 * disagreement. The scan's fit must be valid (else VIS_RIG_STARTED with
 * *out a copy of stored). */
enum vis_rig_verdict vis_rig_merge(const struct vis_turntable *stored, const struct vis_turntable *scan,
				   struct vis_turntable *out, double *sigmas);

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

/* --- the rig: the whole scan as one mechanism ------------------------------- */

/* A turntable scan is not N free poses: it is one axis, the camera's place
 * on it and N angles. vis_adjust_rig refines all poses jointly as
 *     pose_i = Turn(axis, point, phi_i) * D_i
 * (phi_0 = 0 and pose_0 = identity: frame 0 is the reference), phi_i the
 * true angle of stop i about the commanded one, D_i a small deviation of
 * the stop (wobble, play), from every registered pair, each weighed by its
 * data information (vis_quality.info) under a robust (Cauchy) kernel. The
 * rig's prior is the calibration given (with its sd_* figures) or, without
 * one, the uncalibrated VIS_RIG_* figures about the camera's y axis. A
 * full turn closes inside the model: the loop pair is one more edge. */
struct vis_rig_edge {
	int from, to;             /* frame positions */
	struct tm_pose rel;       /* pose of `to` in `from`, measured */
	double info[36];          /* its data information (row-major, left tangent) */
};

/* What the adjustment reports per frame and for the whole. */
struct vis_rig_frame {
	double angle_deg;         /* the true angle estimated, about frame 0's */
	double sd_deg, sd_m;      /* the largest standard deviation of its pose */
	double dev_deg, dev_m;    /* its deviation from the ideal turn */
	double worst_chi2;        /* the largest normalised misfit of an edge it is in */
	bool outlier;             /* an edge it is in was down-weighted as an outlier */
};

struct vis_rig_report {
	struct vis_turntable rig; /* the fitted axis, point and their sd_* (valid on success) */
	int iterations;
	double rms_deg, rms_m;    /* the edges' misfit after the adjustment */
	double before_deg, before_m;  /* the worst edge misfit with the poses as given */
	double after_deg, after_m;    /* ... and after */
	int outliers;             /* edges down-weighted below half */
	double ms;
};

/* Adjusts poses[0..n-1] (in: a start such as the chained pairs; out: the
 * adjusted poses; poses[0] stays the identity) given the commanded angles
 * (angles_deg, n of them) and the edges. frames may be NULL, else n of
 * them are filled; edge_chi2 may be NULL, else nedges normalised misfits.
 * 0, or -EINVAL (fewer than 2 frames, an edge out of range, a frame no
 * edge reaches, a pose or angle not finite; poses untouched) / -EIO. */
int vis_adjust_rig(struct tm_pose *poses, const double *angles_deg, int n, const struct vis_rig_edge *edges,
		   int nedges, const struct vis_turntable *calib, struct vis_rig_report *rep,
		   struct vis_rig_frame *frames, double *edge_chi2);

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

/* The ray (x/z, y/z) of every pixel, row-major into xy[2 * width * height],
 * from the one lens model the registration and the mosaic use; NAN for a
 * pixel the model gives no ray (beyond the radius the image reaches). A
 * pixel's point at depth z [m] is (x z, y z, z). 0, or -EINVAL for a model
 * the lens refuses, -ENOMEM. */
int vis_pixel_rays(const struct tm_intrinsics *intr, float *xy);

#ifdef __cplusplus
}
#endif

#endif

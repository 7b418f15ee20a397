/* scanreg.h - registering a whole scan, frame by frame as the frames
 * arrive: each pair a MAP estimate against the turntable prior, chained
 * into poses against frame 0, then the whole scan adjusted as one rig
 * (axis + point + per-stop angles over every pair, vis_adjust_rig), which
 * also closes a full turn's loop.
 *
 * The same code runs in the daemon's worker thread while the table moves on
 * and in `tofmosaic process` on a scan directory. Pure: no files, no logs.
 *
 *   scanreg_add(frame k)   prepares frame k, registers it to frame k-1 (the
 *                          turntable prior from the commanded angles) and to
 *                          frame k-2 (an extra edge for the graph); chains.
 *                          Without a stored calibration, the rig
 *                          adjustment runs over the pairs so far (after
 *                          each of the first 8 frames, then every 4th) and
 *                          its axis, with its uncertainty, becomes the
 *                          prior of the next pairs.
 *   scanreg_finish()       a scan that came round to its start: registers the
 *                          last frames to the first; then the whole-scan
 *                          adjustment and every pose's flag. */
#ifndef TOFMOSAIC_SCANREG_H
#define TOFMOSAIC_SCANREG_H

#include <stdbool.h>
#include <stddef.h>

#include "tofmosaic/common/frame.h"
#include "tofmosaic/vision/vision.h"

struct scanreg;

/* One edge of the graph: frame `to` registered to frame `from`. */
struct scanreg_edge {
	int from, to;               /* positions in the scan (0 = first frame added) */
	struct tm_pose rel;         /* pose of `to` in `from` */
	struct tm_pose prior;       /* what the turntable said */
	struct vis_quality q;
	int status;                 /* vis_register's: 0 decided, 1 prior fallback */
	bool used;                  /* went into the pose graph */
};

/* What scanreg_add reports for the frame just added. */
struct scanreg_step {
	int position;               /* 0, 1, ... in the order added */
	uint32_t index;             /* the frame's own index */
	struct tm_pose local;       /* pose of this frame in the previous one (identity for the first) */
	struct tm_pose global;      /* pose in frame 0, chained */
	struct vis_quality q;       /* of the pair with the previous frame (method 0 for the first) */
	bool self_calibrated;       /* the turntable axis was estimated from this scan just now */
};

/* How far each final pose may be trusted. */
struct scanreg_pose_q {
	bool flagged;               /* do not trust this pose blindly: note says why */
	char note[112];
};

struct scanreg_result {
	int nposes;
	const struct tm_pose *poses;      /* pose of each frame in frame 0, final; owned by the scanreg */
	const uint32_t *indices;          /* each frame's own index */
	const int64_t *utimes;
	int nedges;
	const struct scanreg_edge *edges; /* every registration made, in order */
	bool loop_closed;                 /* a full turn: last -> first registered and the graph optimised */
	struct vis_loop_report loop;
	struct vis_turntable calib;       /* the calibration the priors used (valid false: bare rotation) */
	bool calib_from_scan;             /* estimated from this scan rather than given */
	/* the whole-scan kinematic adjustment (axis + point + angles, every
	 * pair): what it fitted, and per frame; rig_adjusted false when the
	 * frames had no commanded angles or the adjustment failed (the poses
	 * are then the chained pairs, or the pose graph's for a full turn) */
	bool rig_adjusted;
	struct vis_rig_report rig;
	const struct vis_rig_frame *frames;   /* nposes of them, or NULL */
	const struct scanreg_pose_q *pose_q;  /* nposes of them: every pose's flag */
	int flagged_poses;
	double total_ms;                  /* registration compute, all frames */
	double finish_ms;                 /* of scanreg_finish alone */
};

/* calib may be NULL (no stored calibration). NULL with errno set and a
 * sentence in err. */
struct scanreg *scanreg_new(const struct tm_intrinsics *intr, const struct vis_params *p,
			    const struct vis_turntable *calib, char *err, size_t errlen);
void scanreg_free(struct scanreg *r);

/* Adds the next frame (its angle_deg gives the prior; without one the prior
 * is "no motion"). 0, or -EINVAL / -ENOMEM / -EIO with a sentence in err; a
 * frame that fails is not added and the scan goes on without it. */
int scanreg_add(struct scanreg *r, const struct tm_frame *f, struct scanreg_step *out,
		char *err, size_t errlen);

/* Loop closure when the frames came round to the first (the last angle plus
 * one step reaches 360° past the first), then the final poses. The result
 * points into r and stays valid until scanreg_free. 0 or -errno. */
int scanreg_finish(struct scanreg *r, struct scanreg_result *out, char *err, size_t errlen);

/* The parameters for one pair: base, with the gates (and so the search
 * windows) opened up when the prior is not known (frames without a
 * commanded angle, such as imported recordings). */
void scanreg_pair_params(const struct vis_params *base, bool prior_known, struct vis_params *out);

#endif

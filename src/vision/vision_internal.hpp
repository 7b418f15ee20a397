/* vision_internal.hpp - the C++ level of the pairwise registration, behind
 * include/tofmosaic/vision/vision.h: plain structs and free functions (KISS-ICP's
 * core is the model), Eigen and OpenCV types inside. Unit tests and the
 * measuring tools include it; nothing outside src/vision and tests does.
 *
 *   lens.cpp        the OpenCV camera model, forward and inverse; the ray table
 *   amplitude.cpp   amplitude -> the 8-bit image features are found in
 *   view.cpp        struct vis_view: the organised grid of points, normals,
 *                   noise and masks; the keypoints lifted to 3D
 *   features.cpp    detection, description and matching guided by the prior
 *   similarity.cpp  Umeyama's closed form, inside LO-RANSAC
 *   icp.cpp         point-to-plane ICP with projective association
 *   register.cpp    the decisions and fallbacks; the C entry points
 *
 * Threading: every function runs on the calling thread only. OpenCV's own
 * thread pool is switched off (cv::setNumThreads(0), a process-wide OpenCV
 * setting) by vis_view_new and vis_register: the targets are per core, and
 * the worker thread is the only place this code runs. The ray table is cached
 * per thread (thread_local), so two workers never share mutable state.
 *
 * Nothing here logs or reads files. Functions below may throw (std::bad_alloc,
 * cv::Exception); the C entry points catch everything. */
#ifndef TOFMOSAIC_VISION_INTERNAL_HPP
#define TOFMOSAIC_VISION_INTERNAL_HPP

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>

extern "C" {
#include "tofmosaic/common/frame.h"
#include "tofmosaic/vision/vision.h"
}

namespace tmv {

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Vec3f = Eigen::Vector3f;
using Mat3 = Eigen::Matrix3d;
using Iso3 = Eigen::Isometry3d;

/* --- lens.cpp ---------------------------------------------------------------- */

struct Lens {
	int width = 0, height = 0;
	double fx = 0, fy = 0, cx = 0, cy = 0;
	double k[5] = { 0, 0, 0, 0, 0 };   /* k1 k2 p1 p2 k3 */
};

/* false (with a sentence in *why) for a model that is not finite, has a
 * non-positive focal length or an absurd size. */
bool lens_from_intrinsics(const tm_intrinsics &in, Lens *out, std::string *why);
/* Distorted normalised coordinates of undistorted ones. */
Vec2 lens_distort(const Lens &l, const Vec2 &xy);
/* Pixel of camera point p; false behind the camera or outside the image
 * grown by margin pixels (and where the distortion model folds over). */
bool lens_project(const Lens &l, const Vec3 &p, Vec2 *uv, double margin = 0.0);
/* Undistorted normalised coordinates (x/z, y/z) of pixel (u, v); false
 * where the model does not invert. */
bool lens_unproject(const Lens &l, double u, double v, Vec2 *xy);

/* Undistorted (x/z, y/z) for every pixel centre, row-major; NaN where the
 * model does not invert. Cached per thread for the last lens asked. */
const std::vector<Eigen::Vector2f> &lens_ray_table(const Lens &l);
/* The largest r^2 = x^2 + y^2 (undistorted) the image reaches, with 10 %
 * to spare: beyond it the polynomial may fold back into the image. */
double lens_max_r2(const Lens &l);

/* --- amplitude.cpp ------------------------------------------------------------ */

struct AmpParams {
	bool range_comp = true;    /* A * r^2 */
	bool falloff_comp = true;  /* / cos^4 of the off-axis angle */
	bool bilateral = true;
	double scale = 2.0;        /* the image features are found in, relative to the frame */
};

/* The 8-bit feature image (scale times the frame's size) and its mask (255
 * where features may be found: valid depth, not saturated, away from the
 * mask's border). radial[p] = radial distance [m] of pixel p, 0 if none;
 * cos_off[p] = cosine of its off-axis angle. */
void amplitude_prepare(const uint16_t *amp, const float *radial, const float *cos_off, const uint8_t *valid,
		       int w, int h, const AmpParams &ap, cv::Mat *img8, cv::Mat *mask8);

/* --- view.cpp ------------------------------------------------------------------ */

/* Per-pixel state bits of the organised grid */
enum : uint8_t {
	PX_DEPTH = 1,       /* a depth with good confidence, not saturated */
	PX_VALID = 2,       /* and not a flying pixel: a 3D point to use */
	PX_NORMAL = 4,      /* and a normal */
};

struct Grid {
	int w = 0, h = 0;
	std::vector<Vec3f> p;       /* camera frame [m] */
	std::vector<Vec3f> n;       /* unit normal facing the camera, where PX_NORMAL */
	std::vector<float> sigma;   /* depth noise [m] (1 sigma) */
	std::vector<uint8_t> flags;
	std::vector<Vec3f> ps;      /* the 3 x 3 average about the pixel, where PX_NORMAL: on its plane, 3x less noisy */
	std::vector<float> sigma_s; /* its noise along the normal [m] */
	int valid = 0;
	size_t idx(int u, int v) const { return (size_t)v * (size_t)w + (size_t)u; }
};

/* Depth noise from the confidence map when there is one (the SR4000's map
 * and the simulator: conf = 65535 / (1 + (sigma / 5 cm)^2)), from the range
 * otherwise (4 mm at 1.3 m, growing with r^2). */
float depth_sigma(double z, int conf);

struct Keypoints {
	std::vector<cv::KeyPoint> kp;   /* in frame pixels (not the feature image's) */
	cv::Mat desc;                   /* row i describes kp[i] */
	std::vector<Vec3> xyz;          /* lifted; valid where ok[i] */
	std::vector<float> sigma;       /* 3D position noise [m] */
	std::vector<Vec2> xn;           /* undistorted normalised coordinates (x/z, y/z) */
	std::vector<float> sigma_n;     /* their noise (about 0.4 px at the keypoint's scale) */
	std::vector<uint8_t> ok;
	int lifted = 0;
};

enum class Detector { ORB, AKAZE, SIFT, BRISK, FAST_BRIEF_ORB };
const char *detector_name(Detector d);

struct ViewOptions {
	Detector detector = Detector::ORB;
	AmpParams amp;
	int max_keypoints = 600;
};

} /* namespace tmv */

struct vis_view {
	tm_intrinsics intr;
	tmv::Lens lens;
	tmv::Grid grid;
	tmv::Keypoints keys;
	cv::Mat img8, mask8;      /* the feature image and its mask (for tests and tools) */
	double ms_build = 0;      /* wall time of vis_view_new */
};

namespace tmv {

/* Builds a view; false with a sentence in *why for bad input (EINVAL). */
bool view_build(const tm_intrinsics &intr, const tm_frame &f, const vis_params &p, const ViewOptions &o,
		vis_view *out, std::string *why);

/* Lifts image point (u, v) [frame pixels] to 3D: z from the nearest pixel's
 * 3x3 neighbourhood, which must all be valid and agree within their noise.
 * false where it does not (a depth edge, low confidence). */
bool lift_point(const Lens &l, const Grid &g, double u, double v, Vec3 *xyz, float *sigma);

/* --- features.cpp --------------------------------------------------------------- */

void detect_and_describe(const cv::Mat &img8, const cv::Mat &mask8, Detector d, int max_keypoints,
			 double scale, Keypoints *out);

struct MatchParams {
	double ratio = 0.85;         /* Lowe's ratio test (within the window) */
	double window_px = 30;       /* the prior's uncertainty at 1 m, in pixels, plus a margin */
	double window_trans_m = 0.08;/* translation uncertainty: adds f * t / z pixels */
	bool mutual = true;
};

struct Match {
	int prev, cur;
	float dist;
};

/* cur's keypoints predicted into prev through T_prev_cur; each matched
 * inside its window, ratio test and mutual check. Only keypoints with valid
 * 3D on both sides take part. */
std::vector<Match> match_guided(const vis_view &prev, const vis_view &cur, const Iso3 &T_prev_cur,
				const MatchParams &mp);

/* --- similarity.cpp -------------------------------------------------------------- */

struct Sim3 {
	Mat3 R = Mat3::Identity();
	Vec3 t = Vec3::Zero();
	double s = 1.0;
	Vec3 apply(const Vec3 &x) const { return s * (R * x) + t; }
};

/* Weighted Umeyama: minimises sum w_i |s R x_i + t - y_i|^2. w NULL: all 1.
 * false for fewer than 3 points or a degenerate (collinear) set. */
bool umeyama(const std::vector<Vec3> &x, const std::vector<Vec3> &y, const std::vector<double> *w, bool rigid,
	     Sim3 *out);

struct RansacParams {
	bool rigid = false;
	double k_sigma = 3.5;        /* inlier: |residual| < k * sigma_i */
	int max_iterations = 400;
	int min_iterations = 20;
	double confidence = 0.999;
	unsigned seed = 1;
	/* hypotheses further than this from the prior are not scored */
	const Iso3 *prior = nullptr;
	double gate_rot_rad = 1e9, gate_trans_m = 1e9;
	double max_scale_dev = 0.1;
};

struct RansacResult {
	bool ok = false;
	Sim3 T;
	std::vector<int> inliers;
	double rms = 0;            /* of the inliers [m] */
	int iterations = 0;
};

/* sigma[i]: noise of the residual of pair i (both points) [m]. */
RansacResult ransac_similarity(const std::vector<Vec3> &x, const std::vector<Vec3> &y,
			       const std::vector<double> &sigma, const RansacParams &rp);

/* --- icp.cpp ---------------------------------------------------------------------- */

/* A tiepoint in the refinement: cur's 3D point must project onto prev's
 * keypoint (undistorted normalised coordinates, noise sigma_n). */
struct Tie {
	Vec3 x_cur;
	Vec2 obs_prev;
	double sigma_n;
};

struct IcpParams {
	int iterations = 12;
	int stride = 2;              /* source subsampling (pixels) while the gate shrinks */
	int fine_iterations = 2;     /* then at least this many over every pixel */
	int fine_max = 2;            /* ... and at most this many */
	int fine_stride = 1;         /* their stride: 2 for a coarse estimate that a later run polishes */
	double dist0_m = 0.10;       /* correspondence distance gate at the start */
	double dist_min_m = 0.02;    /* ... shrinking to (plus 3 sigma) */
	double kernel_k = 3.0;       /* Geman-McClure scale, in sigmas */
	/* The sigmas of the gate and the kernel are the noise model's, or, when
	 * the residuals are heavy-tailed (more than heavy_tail of them beyond
	 * three robust sigmas), the model's times a scale each pass estimates
	 * from the residuals (their median), kept within these (in variance).
	 * The model is far off on the real corridor (a text export's confidence
	 * has three bits): its residuals' median is 0.15-0.16 of the model's,
	 * and 3.5-5 % lie beyond three robust sigmas (a Gaussian: 0.27 %); the
	 * bench scans' are 0.13-0.16 and 0.5 % (median; 5.8 % at worst). Always
	 * scaled (floor 0.35), the corridor gained (worst same-position pair
	 * 3.7 -> 3.4 mm, the translation's rotation 0.345 -> 0.309 deg) and the
	 * paper scene lost 0.3 mm of median translation; scaled on heavy tails
	 * only, the bench scans' medians are unchanged and the corridor, with
	 * the floor at 0.15, reaches 2.9 mm and 0.299 deg (at 0.05 the paper
	 * scene's worst pair went 2.6 -> 4.0 mm). The weights stay the model's:
	 * scaled too, the tiepoints and the hold lost against the surfaces and
	 * the bench scans' rotation got worse (lowtex 0.038 -> 0.07 deg). */
	double noise2_min = 0.15, noise2_max = 100.0;
	double heavy_tail = 0.03;
	double normal_cos = 0.7;     /* source and target normals must agree this well */
	double hold_m = 0.05;        /* the start's weight: directions the data fix worse than this keep it */
	double weak_m = 0.005;       /* directions the data fix worse than this are reported weak */
	double min_step_rad = 2e-5, min_step_m = 3e-5;   /* converged: a step smaller than both */
	/* the coarse stage is done with a step smaller than both: at a stride
	 * the association changes from step to step and the estimate jitters
	 * about its minimum by more than the fine limits above, so it never
	 * met them and ran every iteration (an order below the 0.05 deg and
	 * 2 mm the result aims at; the fine passes go on from there) */
	double coarse_step_rad = 1e-4, coarse_step_m = 1e-4;
	const std::vector<Tie> *ties = nullptr;   /* inlier tiepoints held in the solution, or none */
	double tie_sigma_scale = 1.0;   /* > 1 trusts the keypoints less than their noise model says */
	const Iso3 *t_prior = nullptr;  /* the turntable's prediction: its translation held, softly, */
	double prior_sigma_t = 0;       /* ... to this [m] (0: not at all) */
	/* The MAP form: the prior pose with its information matrix (6 x 6, left
	 * tangent about prior_T: rotation vector [rad], then translation [m]),
	 * added to every step's normal equations. Set, it replaces the hold
	 * and t_prior: the directions the data leave free come from the prior
	 * in proportion to what each side knows, not from where ICP started. */
	const Iso3 *prior_T = nullptr;
	const Eigen::Matrix<double, 6, 6> *prior_info = nullptr;
};

struct IcpResult {
	bool ok = false;
	Iso3 T = Iso3::Identity();
	int iterations = 0;
	int points = 0;            /* correspondences in the last iteration */
	int ties = 0;              /* tiepoints within 3 sigma there */
	double rms = 0;            /* their point-to-plane RMS [m] */
	int frozen = 0;            /* directions the data fix worse than hold_m: held at the start */
	int weak = 0;              /* directions the data fix worse than weak_m */
	double min_eig_ratio = 0;
	/* the data's information at T (surfaces and tiepoints, no prior), in
	 * the left tangent (rotation [rad], translation [m]) */
	Eigen::Matrix<double, 6, 6> info = Eigen::Matrix<double, 6, 6>::Zero();
};

/* Registers cur to prev from T_start (pose of cur in prev). */
IcpResult icp_point_to_plane(const vis_view &prev, const vis_view &cur, const Iso3 &T_start, const IcpParams &ip);
/* The robust cost of two estimates over the pairs and tiepoints that both
 * have (the overlap changes as the estimate moves; the fit is compared on
 * what both explain). */
/* The data's information at T: one pass over every pixel (and ip.ties),
 * the normal equations' matrix in the left tangent (rotation [rad],
 * translation [m]), each residual in units of its own noise. */
Eigen::Matrix<double, 6, 6> icp_information(const vis_view &prev, const vis_view &cur, const Iso3 &T,
					     const IcpParams &ip);
void icp_compare(const vis_view &prev, const vis_view &cur, const Iso3 &T0, const Iso3 &T1, const IcpParams &ip,
		 double *c0, double *c1);

/* --- register.cpp -------------------------------------------------------------------- */

Iso3 iso_from_pose(const tm_pose &p);
tm_pose pose_from_iso(const Iso3 &T);
double rot_angle(const Mat3 &R);   /* [rad] */

/* Forces cv::setNumThreads(0) once on this process (see the top). */
void single_thread_opencv();

} /* namespace tmv */

#endif

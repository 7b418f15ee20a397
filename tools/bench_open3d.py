#!/usr/bin/env python3
"""bench_open3d.py - the Open3D side of `make bench`.

What a competent user would assemble from Open3D 0.19 to register the
consecutive frames of a tofmosaic scan, run on exactly the frame pairs that
our own registration gets, timed on one thread and scored against the
simulator's ground truth, so that the bench can print time and error ratios.

    bench_open3d.py [--json OUT] [options] SCAN_DIR...

Run it with the python of tools/bench-venv, pinned to one core:
    taskset -c 0 "$(tools/bench-venv)" tools/bench_open3d.py --json OUT DIR...

For each scan directory (scan.json, frames/, ground_truth.txt) it builds one
point cloud per frame, then for every pair k-1 -> k runs

  icp_raw     point-to-plane ICP from the turntable prior on the full cloud
  icp_voxel   the same on a voxel-downsampled cloud (what most users do)
  fpfh_ransac FPFH + RANSAC on a coarse voxel cloud (no prior), then the
              point-to-plane ICP of icp_voxel from its result

and compares each estimated pose of frame k in frame k-1 with the truth,
gt[k-1]^-1 gt[k]. Timing (time.perf_counter, one thread):

  prep_ms     per frame, once: everything a method does to a built cloud
              before registering it (downsampling, normals, FPFH); a frame
              is prepared once and used in two pairs, as in a scan
  register_ms per pair: the registration call(s) themselves
  pair_ms     prep of both frames + register: a pair on its own
  stream_ms   prep of the new frame + register: the cost per frame in a scan

Building the clouds (PNG decoding, back-projection) is timed and reported
apart. A registration further than 1 deg or 5 cm from the truth counts as a
failure; it is a result, not an error: the exit status is non-zero only for
a real error (a missing or unreadable file, a bad argument).
"""

# One thread. Open3D's legacy pipelines (normals, FPFH, ICP, RANSAC) are
# parallelised with OpenMP and have no thread setting of their own, so
# OMP_NUM_THREADS must be set before libgomp is loaded, i.e. before numpy
# and open3d are imported. The caller also pins the process (taskset -c 0),
# which also holds TBB, and every figure carries cpu_ms beside its wall time
# as the check: cpu/wall well above 1 would mean more than one thread ran.
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"
os.environ.setdefault("OPEN3D_DISABLE_WEB_VISUALIZER", "true")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

with warnings.catch_warnings():
    # the CUDA build's "no CUDA device, falling back to the CPU" notice
    warnings.simplefilter("ignore", ImportWarning)
    import open3d as o3d  # noqa: E402

reg = o3d.pipelines.registration

FAIL_ROT_DEG = 1.0
FAIL_TRANS_MM = 50.0
METHODS = ("icp_raw", "icp_voxel", "fpfh_ransac")


class BenchError(Exception):
    """A real error: a missing or malformed input file."""


# --- reading a scan ---------------------------------------------------------


def read_json(path):
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except OSError as e:
        raise BenchError(f"{path}: {e.strerror}") from None
    except ValueError as e:
        raise BenchError(f"{path}: not JSON: {e}") from None


def read_png16(path, width, height):
    if not os.path.isfile(path):
        raise BenchError(f"{path}: no such file")
    img = np.asarray(o3d.io.read_image(path))
    if img.dtype != np.uint16 or img.shape != (height, width):
        raise BenchError(f"{path}: expected a {width}x{height} 16-bit grey PNG, "
                         f"got {img.dtype} {img.shape}")
    return img


def read_tum(path):
    """TUM lines 'timestamp tx ty tz qx qy qz qw' -> list of 4x4 matrices."""
    poses = []
    try:
        with open(path, encoding="utf-8") as f:
            lines = f.readlines()
    except OSError as e:
        raise BenchError(f"{path}: {e.strerror}") from None
    for n, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            v = [float(x) for x in line.split()]
        except ValueError:
            v = []
        if len(v) != 8:
            raise BenchError(f"{path}:{n}: expected 'timestamp tx ty tz qx qy qz qw'")
        q = np.array(v[4:8])
        qn = np.linalg.norm(q)
        if abs(qn - 1.0) > 1e-3:
            raise BenchError(f"{path}:{n}: quaternion of norm {qn:.6f}")
        x, y, z, w = q / qn
        T = np.eye(4)
        T[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
        T[:3, 3] = v[1:4]
        poses.append(T)
    return poses


def load_scan(d):
    s = read_json(os.path.join(d, "scan.json"))
    if s.get("format") != "tofmosaic-scan":
        raise BenchError(f"{d}/scan.json: not a tofmosaic scan")
    try:
        cam = s["camera"]
        intr = {k: float(cam[k]) for k in ("fx", "fy", "cx", "cy")}
        intr["width"], intr["height"] = int(cam["width"]), int(cam["height"])
        dist = [float(x) for x in cam.get("distortion", [0, 0, 0, 0, 0])]
        intr["dist"] = (dist + [0.0] * 5)[:5]
        frames = sorted(s["frames"], key=lambda f: f["index"])
    except (KeyError, TypeError, ValueError) as e:
        raise BenchError(f"{d}/scan.json: camera or frames: {e!r}") from None
    for f in frames:
        if "angle_deg" not in f:
            raise BenchError(f"{d}/scan.json: frame {f.get('index')}: no angle_deg "
                             "(the ICP prior needs the commanded angle)")
        if not f.get("confidence"):
            raise BenchError(f"{d}/scan.json: frame {f.get('index')}: no confidence image")
    gt = read_tum(os.path.join(d, "ground_truth.txt"))
    if len(gt) != len(frames):
        raise BenchError(f"{d}/ground_truth.txt: {len(gt)} poses for {len(frames)} frames")
    if len(frames) < 2:
        raise BenchError(f"{d}: {len(frames)} frame(s), no pair to register")
    return intr, frames, gt, bool(s.get("complete"))


# --- the camera model -------------------------------------------------------


def pixel_rays(intr):
    """Undistorted normalised coordinates (x, y) of every pixel centre, so that
    a pixel of z-depth z is the point (x z, y z, z).

    Open3D's PinholeCameraIntrinsic (create_from_depth_image) has no
    distortion at all; with the SR4000's k1 = -0.85 that would bend every wall
    by centimetres towards the image corners, and Open3D would lose on our
    data for a reason that is no fault of its registration. So the rays are
    computed here, exactly: Newton's method on the OpenCV model (k1 k2 p1 p2
    k3), to 1e-12 in normalised coordinates, the same inverse as the
    simulator's lens_unproject()."""
    w, h = intr["width"], intr["height"]
    k1, k2, p1, p2, k3 = intr["dist"]
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    xd = (u - intr["cx"]) / intr["fx"]
    yd = (v - intr["cy"]) / intr["fy"]
    x, y = xd.copy(), yd.copy()
    for _ in range(100):
        r2 = x * x + y * y
        rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        drad = k1 + r2 * (2 * k2 + 3 * k3 * r2)          # d rad / d r2
        ex = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - xd
        ey = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - yd
        if max(np.abs(ex).max(), np.abs(ey).max()) < 1e-12:
            break
        a = rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x   # d ex / dx
        b = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y          # d ex / dy = d ey / dx
        c = rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x   # d ey / dy
        det = a * c - b * b
        x -= (c * ex - b * ey) / det
        y -= (a * ey - b * ex) / det
    else:
        raise BenchError("the camera's distortion does not invert over the image "
                         f"(residual {max(np.abs(ex).max(), np.abs(ey).max()):.2e})")
    return x, y


def build_cloud(depth, conf, rays, min_conf):
    """Valid pixels only: depth 0 is no data (the SR4000, and our simulator,
    also zero the depth of saturated pixels) and confidence below min_conf is
    dropped. Nothing else (no range gate, no edge filter): the same pixels our
    own pipeline starts from."""
    x, y = rays
    m = (depth > 0) & (conf >= min_conf)
    z = depth[m].astype(np.float64) * 1e-3
    pts = np.stack((x[m] * z, y[m] * z, z), axis=1)
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))


# --- poses ------------------------------------------------------------------


def rot_y(deg):
    """The turntable prior: a bare rotation about the camera's +y axis (down).
    The angle grows as the camera pans right: positive about +y."""
    t = math.radians(deg)
    T = np.eye(4)
    T[0, 0], T[0, 2], T[2, 0], T[2, 2] = math.cos(t), math.sin(t), -math.sin(t), math.cos(t)
    return T


def pose_error(T_est, T_true):
    """Rotation [deg] and translation [mm] of T_true^-1 T_est."""
    E = np.linalg.inv(T_true) @ T_est
    c = np.clip((np.trace(E[:3, :3]) - 1) / 2, -1.0, 1.0)
    return math.degrees(math.acos(c)), float(np.linalg.norm(E[:3, 3])) * 1e3


# --- the Open3D methods -------------------------------------------------------


class Timer:
    """Wall and CPU time of a block, in ms."""

    def __enter__(self):
        self.w0, self.c0 = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.ms = (time.perf_counter() - self.w0) * 1e3
        self.cpu_ms = (time.process_time() - self.c0) * 1e3


def timed(repeat, fn, *args, fresh=None):
    """fn(*args) run repeat times: the first run's result and the fastest
    run's Timer (on a shared machine the fastest is the least disturbed).
    fresh, if given, makes the arguments anew for each run, outside the
    timing (for a method that changes its input)."""
    result, best = None, None
    for i in range(repeat):
        if fresh is not None:
            args = fresh()
        with Timer() as t:
            r = fn(*args)
        if i == 0:
            result = r
        if best is None or t.ms < best.ms:
            best = t
    return result, best


def make_methods(a):
    """Each method: prep(cloud) -> prepared frame (it may change the cloud it
    is given), register(src, tgt, prior) ->
    (T, fitness, rmse, note). Settings are those of the Open3D tutorials
    scaled to the SR4000 (1-5 m, pixel footprint 4-20 mm, sigma 4 mm at 1.3 m
    growing with distance)."""
    normals = o3d.geometry.KDTreeSearchParamHybrid(radius=a.normal_radius, max_nn=30)
    icp_criteria = reg.ICPConvergenceCriteria(relative_fitness=1e-6, relative_rmse=1e-6,
                                              max_iteration=a.icp_iterations)
    # Tukey: correspondences well beyond the noise (edges, flying pixels,
    # surfaces seen by one frame only) get no weight.
    p2plane = reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=a.tukey_k))

    def with_normals(pcd):
        pcd.estimate_normals(normals)
        # a depth camera's normals face the camera (the origin of its cloud)
        pcd.orient_normals_towards_camera_location(np.zeros(3))
        return pcd

    def icp(src, tgt, init):
        r = reg.registration_icp(src, tgt, a.max_corr, init, p2plane, icp_criteria)
        return r.transformation, r.fitness, r.inlier_rmse

    def prep_raw(pcd):
        return {"icp": with_normals(pcd)}

    def prep_voxel(pcd):
        return {"icp": with_normals(pcd.voxel_down_sample(a.voxel))}

    def reg_icp(s, t, prior):
        T, fit, rmse = icp(s["icp"], t["icp"], prior)
        return T, fit, rmse, ""

    fv = a.fpfh_voxel
    fpfh_normals = o3d.geometry.KDTreeSearchParamHybrid(radius=2 * fv, max_nn=30)
    fpfh_param = o3d.geometry.KDTreeSearchParamHybrid(radius=5 * fv, max_nn=100)
    ransac_dist = 1.5 * fv
    checkers = [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
                reg.CorrespondenceCheckerBasedOnDistance(ransac_dist)]
    ransac_criteria = reg.RANSACConvergenceCriteria(a.ransac_iterations, a.ransac_confidence)

    def prep_global(pcd):
        down = pcd.voxel_down_sample(fv)
        down.estimate_normals(fpfh_normals)
        down.orient_normals_towards_camera_location(np.zeros(3))
        feat = reg.compute_fpfh_feature(down, fpfh_param)
        return {"down": down, "fpfh": feat, **prep_voxel(pcd)}

    def reg_global(s, t, prior):
        # no prior: the global method must find the pose from features alone
        r = reg.registration_ransac_based_on_feature_matching(
            s["down"], t["down"], s["fpfh"], t["fpfh"], True, ransac_dist,
            reg.TransformationEstimationPointToPoint(False), 3, checkers, ransac_criteria)
        T, fit, rmse = icp(s["icp"], t["icp"], r.transformation)
        return T, fit, rmse, f"ransac fitness {r.fitness:.3f}"

    return {"icp_raw": (prep_raw, reg_icp),
            "icp_voxel": (prep_voxel, reg_icp),
            "fpfh_ransac": (prep_global, reg_global)}


def npoints(prepped):
    return {k: len(v.points) for k, v in prepped.items() if isinstance(v, o3d.geometry.PointCloud)}


# --- one scan -----------------------------------------------------------------


def bench_scan(d, a, methods):
    intr, frames, gt, complete = load_scan(d)
    with Timer() as t_rays:
        rays = pixel_rays(intr)
    clouds, cloud_info = [], []
    for f in frames:
        with Timer() as t_dec:
            depth = read_png16(os.path.join(d, f["depth"]), intr["width"], intr["height"])
            conf = read_png16(os.path.join(d, f["confidence"]), intr["width"], intr["height"])
        with Timer() as t_build:
            pcd = build_cloud(depth, conf, rays, a.min_confidence)
        clouds.append(pcd)
        cloud_info.append({"index": f["index"], "angle_deg": f["angle_deg"],
                           "points": len(pcd.points), "valid_depth": int((depth > 0).sum()),
                           "decode_ms": t_dec.ms, "build_ms": t_build.ms})

    pairs = []
    for k in range(1, len(frames)):
        step = frames[k]["angle_deg"] - frames[k - 1]["angle_deg"]
        truth = np.linalg.inv(gt[k - 1]) @ gt[k]
        pr, pt = pose_error(rot_y(step), truth)
        pairs.append({"from": frames[k - 1]["index"], "to": frames[k]["index"],
                      "angle_step_deg": step, "prior": rot_y(step), "truth": truth,
                      "prior_rot_err_deg": pr, "prior_trans_err_mm": pt, "methods": {}})

    for name in a.methods:
        prep, register = methods[name]
        prepped, prep_t = [], []
        for pcd in clouds:
            # a copy for each method: estimate_normals changes its cloud
            p, t = timed(a.repeat, prep, fresh=lambda: (o3d.geometry.PointCloud(pcd),))
            prepped.append(p)
            prep_t.append(t)
        for k, pr in enumerate(pairs, 1):
            s, t = prepped[k], prepped[k - 1]
            (T, fit, rmse, note), best = timed(a.repeat, register, s, t, pr["prior"])
            rot, trans = pose_error(T, pr["truth"])
            pr["methods"][name] = {
                "pair_ms": prep_t[k].ms + prep_t[k - 1].ms + best.ms,
                "stream_ms": prep_t[k].ms + best.ms,
                "register_ms": best.ms,
                "prep_source_ms": prep_t[k].ms, "prep_target_ms": prep_t[k - 1].ms,
                "cpu_ms": prep_t[k].cpu_ms + prep_t[k - 1].cpu_ms + best.cpu_ms,
                "rot_err_deg": rot, "trans_err_mm": trans,
                "failed": bool(rot > FAIL_ROT_DEG or trans > FAIL_TRANS_MM),
                "fitness": fit, "inlier_rmse_mm": rmse * 1e3,
                "source_points": npoints(s), "target_points": npoints(t),
                "transformation": T.tolist(), "note": note,
            }

    for pr in pairs:
        for key in ("prior", "truth"):
            pr[key] = pr[key].tolist()
    return {"name": os.path.basename(os.path.normpath(d)), "dir": os.path.abspath(d),
            "complete": complete, "frames": len(frames), "camera": intr,
            "rays_ms": t_rays.ms, "clouds": cloud_info, "pairs": pairs,
            "summary": summarise(pairs, a.methods)}


def stats(v):
    v = np.asarray(v, dtype=np.float64)
    return {"median": float(np.median(v)), "max": float(v.max()), "mean": float(v.mean())}


def summarise(pairs, names):
    out = {}
    for n in names:
        r = [p["methods"][n] for p in pairs]
        out[n] = {key: stats([x[key] for x in r])
                  for key in ("pair_ms", "stream_ms", "register_ms", "prep_source_ms", "cpu_ms",
                              "rot_err_deg", "trans_err_mm")}
        out[n]["failures"] = sum(x["failed"] for x in r)
        out[n]["pairs"] = len(r)
        wall = sum(x["pair_ms"] for x in r)
        out[n]["cpu_per_wall"] = sum(x["cpu_ms"] for x in r) / wall if wall > 0 else 0.0
    out["prior"] = {"rot_err_deg": stats([p["prior_rot_err_deg"] for p in pairs]),
                    "trans_err_mm": stats([p["prior_trans_err_mm"] for p in pairs])}
    return out


def print_table(sc, out):
    S = sc["summary"]
    pts = [c["points"] for c in sc["clouds"]]
    med = lambda key: float(np.median([c[key] for c in sc["clouds"]]))  # noqa: E731
    w = out.write
    w(f"\n{sc['name']}: {sc['frames']} frames, {len(sc['pairs'])} pairs  ({sc['dir']})\n")
    w(f"  clouds: {int(np.median(pts))} points median ({min(pts)}..{max(pts)}); "
      f"per frame {med('decode_ms'):.1f} ms PNG decoding, {med('build_ms'):.1f} ms back-projection; "
      f"rays {sc['rays_ms']:.1f} ms once per scan\n")
    w(f"  prior (bare rotation): rotation error {S['prior']['rot_err_deg']['median']:.3f} deg median, "
      f"translation {S['prior']['trans_err_mm']['median']:.1f} mm median\n")
    w("  %-12s %15s %11s %11s %9s %9s %17s %17s %5s %8s\n" % (
        "method", "pair ms", "stream ms", "reg ms", "prep ms", "pair cpu", "rot err deg",
        "trans err mm", "fail", "cpu/wall"))
    w("  %-12s %15s %11s %11s %9s %9s %17s %17s\n" % (
        "", "med / max", "median", "median", "median", "ms med", "med / max", "med / max"))
    for n in METHODS:
        if n not in S:
            continue
        m = S[n]
        w("  %-12s %7.1f / %6.1f %11.1f %11.1f %9.1f %9.1f %8.3f / %6.3f %8.2f / %6.1f %2d/%-2d %8.2f\n" % (
            n, m["pair_ms"]["median"], m["pair_ms"]["max"], m["stream_ms"]["median"],
            m["register_ms"]["median"], m["prep_source_ms"]["median"], m["cpu_ms"]["median"],
            m["rot_err_deg"]["median"], m["rot_err_deg"]["max"],
            m["trans_err_mm"]["median"], m["trans_err_mm"]["max"],
            m["failures"], m["pairs"], m["cpu_per_wall"]))


def warm_up(d, a, methods):
    """One untimed run of every method on the first pair: the first calls
    into Open3D pay for lazy initialisation that no later pair sees."""
    intr, frames, _, _ = load_scan(d)
    rays = pixel_rays(intr)
    pc = []
    for f in frames[:2]:
        depth = read_png16(os.path.join(d, f["depth"]), intr["width"], intr["height"])
        conf = read_png16(os.path.join(d, f["confidence"]), intr["width"], intr["height"])
        pc.append(build_cloud(depth, conf, rays, a.min_confidence))
    prior = rot_y(frames[1]["angle_deg"] - frames[0]["angle_deg"])
    for n in a.methods:
        prep, register = methods[n]
        register(prep(pc[1]), prep(pc[0]), prior)


def affinity_of():
    return sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None


def main(argv):
    ap = argparse.ArgumentParser(
        description="Open3D registration of the consecutive frame pairs of tofmosaic scans.")
    ap.add_argument("scans", nargs="+", metavar="SCAN_DIR")
    ap.add_argument("--json", metavar="OUT", help="write every per-pair figure here")
    ap.add_argument("--methods", default=",".join(METHODS),
                    help="comma-separated subset of " + ", ".join(METHODS))
    ap.add_argument("--min-confidence", type=float, default=8000,
                    help="pixels of lower confidence (0..65535) are dropped; default 8000, "
                    "the default of our own registration (vis_params.min_confidence)")
    ap.add_argument("--voxel", type=float, default=0.02,
                    help="voxel of icp_voxel and of fpfh_ransac's refinement [m] (0.02)")
    ap.add_argument("--normal-radius", type=float, default=0.1,
                    help="normal estimation radius for ICP, max 30 neighbours [m] (0.1)")
    ap.add_argument("--max-corr", type=float, default=0.05,
                    help="ICP max correspondence distance [m] (0.05)")
    ap.add_argument("--tukey-k", type=float, default=0.02,
                    help="Tukey kernel width of the point-to-plane ICP [m] (0.02)")
    ap.add_argument("--icp-iterations", type=int, default=30,
                    help="at most (30, Open3D's default; our scans converge by then)")
    ap.add_argument("--fpfh-voxel", type=float, default=0.05,
                    help="voxel of FPFH + RANSAC [m]; normals 2x, FPFH 5x, inlier 1.5x it (0.05)")
    ap.add_argument("--ransac-iterations", type=int, default=100000,
                    help="RANSAC budget (100000, Open3D's default)")
    ap.add_argument("--ransac-confidence", type=float, default=0.999,
                    help="RANSAC stops early at this confidence (0.999)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="time each step this many times and keep the fastest (1)")
    ap.add_argument("--seed", type=int, default=0, help="Open3D's random seed (RANSAC)")
    a = ap.parse_args(argv)
    a.methods = [m for m in a.methods.split(",") if m]
    bad = [m for m in a.methods if m not in METHODS]
    if bad or not a.methods or a.repeat < 1:
        ap.error(f"--methods: one or more of {', '.join(METHODS)}; --repeat >= 1")

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    o3d.utility.random.seed(a.seed)
    methods = make_methods(a)
    print(f"Open3D {o3d.__version__} (numpy {np.__version__}, python {platform.python_version()}), "
          f"OMP_NUM_THREADS=1, cpus {affinity_of()}\n"
          f"  clouds: depth > 0 and confidence >= {a.min_confidence:g}, rays through the lens distortion\n"
          f"  icp_raw, icp_voxel (voxel {a.voxel * 100:g} cm): point-to-plane, Tukey k = "
          f"{a.tukey_k * 100:g} cm, max correspondence {a.max_corr * 100:g} cm, <= {a.icp_iterations} "
          f"iterations, normals r {a.normal_radius * 100:g} cm / 30 nn; from the turntable prior\n"
          f"  fpfh_ransac: voxel {a.fpfh_voxel * 100:g} cm, FPFH r {5 * a.fpfh_voxel * 100:g} cm, "
          f"mutual filter, RANSAC <= {a.ransac_iterations} iterations / confidence "
          f"{a.ransac_confidence:g}, then icp_voxel; no prior\n"
          f"  failure: > {FAIL_ROT_DEG:g} deg or > {FAIL_TRANS_MM / 10:g} cm from the truth; "
          f"times in ms, the fastest of {a.repeat} run(s)")
    sys.stdout.flush()
    try:
        # every input first: a missing file is reported before minutes of work
        for d in a.scans:
            _, frames, _, _ = load_scan(d)
            for f in frames:
                for key in ("depth", "confidence"):
                    if not os.path.isfile(os.path.join(d, f[key])):
                        raise BenchError(f"{os.path.join(d, f[key])}: no such file")
        warm_up(a.scans[0], a, methods)
        results = []
        for d in a.scans:
            t0 = time.perf_counter()
            sc = bench_scan(d, a, methods)
            sc["run_s"] = time.perf_counter() - t0
            results.append(sc)
            print_table(sc, sys.stdout)
            sys.stdout.flush()
    except BenchError as e:
        print(f"bench_open3d: {e}", file=sys.stderr)
        return 1

    ratios = [sc["summary"][n]["cpu_per_wall"] for sc in results for n in a.methods]
    if ratios and min(ratios) < 0.9:
        print(f"bench_open3d: note: cpu/wall down to {min(ratios):.2f}: the core was shared "
              "with other work and wall times are inflated (cpu_ms is the steadier figure)",
              file=sys.stderr)
    affinity = affinity_of()
    if affinity is not None and len(affinity) > 1:
        print(f"bench_open3d: note: not pinned to one core (cpus {affinity}); "
              "use taskset -c 0", file=sys.stderr)
    if a.json:
        doc = {
            "tool": "bench_open3d", "version": 1,
            "open3d": o3d.__version__, "numpy": np.__version__,
            "python": platform.python_version(), "machine": platform.machine(),
            "threads": {"OMP_NUM_THREADS": os.environ["OMP_NUM_THREADS"], "affinity": affinity},
            "units": {"time": "ms", "rotation": "deg", "translation": "mm"},
            "failure": {"rot_err_deg": FAIL_ROT_DEG, "trans_err_mm": FAIL_TRANS_MM},
            "pose": "transformation = estimated pose of frame 'to' in frame 'from' "
                    "(p_from = R p_to + t, metres); truth = gt[from]^-1 gt[to]",
            "settings": {k: v for k, v in vars(a).items() if k not in ("scans", "json")},
            "scans": results,
        }
        tmp = a.json + ".tmp"
        try:
            with open(tmp, "w", encoding="utf-8") as f:
                json.dump(doc, f, indent=1)
                f.write("\n")
            os.replace(tmp, a.json)
        except OSError as e:
            print(f"bench_open3d: {a.json}: {e.strerror}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

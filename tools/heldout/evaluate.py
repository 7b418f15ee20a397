#!/usr/bin/python3
"""evaluate.py - score one `tofmosaic process`ed scan against its ground truth.

    tools/heldout/evaluate.py [--calibration FILE] [--run LABEL] [--time S] [--json OUT] [--quiet] SCAN

SCAN is a processed scan directory (poses.txt, registration.json, mosaic/)
holding ground_truth.txt (TUM, pose of frame i in frame 0's camera). With
--calibration the calibrated prior (that file's axis, point, angle_scale) is
scored as well.

What it measures (angles in degrees, lengths in mm):
  pairs      per consecutive pair (k-1, k): est_rel = P[k-1]^-1 P[k] against
             gt_rel; error = rotation angle and translation length of
             gt_rel^-1 est_rel. A frame missing from poses.txt makes its
             pairs "missing" (counted, and bad).
  absolute   (full turns only, stops * step >= 360): every frame's pose against
             the truth (both relative to frame 0).
  priors     the bare turntable prior (rotation by the commanded step about
             the camera's +y, no translation) and, with --calibration, the
             calibrated prior (rotation by angle_scale * step about the line
             (axis, point)), scored like the pairs.
  flags      registration.json's "chain" entry (k-1 -> k) "flagged"; a silent
             bad pose is a pair with error > 0.5 deg or > 20 mm that is not
             flagged. Pairs worse than 0.3 deg / 10 mm are listed.
  mosaic     (when SCAN/scene.json holds the analytic scene: the held-out
             family) the point-to-surface distance of mosaic/cloud.ply's points
             and of frame 0's own back-projected points to the true scene.
             Robust trim: the points within 0.1 m of the truth; their RMS,
             and the fraction beyond. ratio = mosaic RMS / frame 0 RMS (the
             target's). For context only, ratio_vs_all_frames: against every
             frame's raw points (every 3rd pixel, placed with the true poses).
"""
import argparse
import json
import math
import os
import sys

import numpy as np
import png

HERE = os.path.dirname(os.path.abspath(__file__))
sys.dont_write_bytecode = True  # no __pycache__ in the tree
sys.path.insert(0, HERE)
import geom  # noqa: E402

TRIM_M = 0.1
BAD_DEG, BAD_MM = 0.5, 20.0
WORSE_DEG, WORSE_MM = 0.3, 10.0


def read_png16(path):
    w, h, rows, info = png.Reader(filename=path).read()
    return np.array([np.asarray(r, dtype=np.uint16) for r in rows]).reshape(h, w)


def read_ply(path):
    with open(path, 'rb') as f:
        data = f.read()
    end = data.index(b'end_header\n') + len(b'end_header\n')
    header = data[:end].decode('ascii').splitlines()
    if 'format binary_little_endian 1.0' not in header:
        raise ValueError('%s: only binary_little_endian PLY is read' % path)
    types = {'float': '<f4', 'float32': '<f4', 'double': '<f8', 'float64': '<f8', 'uchar': 'u1', 'uint8': 'u1',
             'char': 'i1', 'int8': 'i1', 'ushort': '<u2', 'uint16': '<u2', 'short': '<i2', 'int16': '<i2',
             'uint': '<u4', 'uint32': '<u4', 'int': '<i4', 'int32': '<i4'}
    n, props, in_vertex = 0, [], False
    for line in header:
        s = line.split()
        if s[:2] == ['element', 'vertex']:
            n, in_vertex = int(s[2]), True
        elif s and s[0] == 'element':
            in_vertex = False
        elif s and s[0] == 'property' and in_vertex:
            props.append((s[2], types[s[1]]))
    arr = np.frombuffer(data, dtype=np.dtype(props), count=n, offset=end)
    return np.c_[arr['x'], arr['y'], arr['z']].astype(float)


def pose_err(gt, est):
    E = geom.T_inv(gt) @ est
    return geom.rot_angle_deg(E[:3, :3]), float(np.linalg.norm(E[:3, 3]) * 1000.0)


def by_frame(tum, utimes):
    """TUM entries matched to frame indices by timestamp (utime seconds)."""
    out = {}
    for ts, T in tum:
        k = int(np.argmin(np.abs(utimes - ts)))
        if abs(utimes[k] - ts) < 5e-4:
            out[k] = T
    return out


def about_line(axis, point, ang_rad):
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    R = geom.rot_axis_angle(a, ang_rad)
    p = np.asarray(point, float)
    return geom.T_from(R, p - R @ p)


def summarise(errs):
    """errs: list of (rot_deg, trans_mm) or None (missing)."""
    ok = [e for e in errs if e is not None]
    if not ok:
        return dict(n=len(errs), missing=len(errs))
    r = np.array([e[0] for e in ok])
    t = np.array([e[1] for e in ok])
    return dict(n=len(errs), missing=len(errs) - len(ok),
                rot_median_deg=float(np.median(r)), rot_worst_deg=float(r.max()),
                trans_median_mm=float(np.median(t)), trans_worst_mm=float(t.max()))


def surface_rms(prims, pts_world):
    d = geom.scene_distance(prims, pts_world)
    keep = d <= TRIM_M
    return dict(points=int(d.size), rms_mm=float(np.sqrt(np.mean(d[keep] ** 2)) * 1000.0) if keep.any() else None,
                median_mm=float(np.median(d[keep]) * 1000.0) if keep.any() else None,
                frac_beyond_trim=float(1.0 - keep.mean()) if d.size else None)


def evaluate(scan_dir, calib_path=None, name=None):
    with open(os.path.join(scan_dir, 'scan.json')) as f:
        scan = json.load(f)
    frames = scan['frames']
    n = len(frames)
    utimes = np.array([fr['utime'] / 1e6 for fr in frames])
    angles = [fr.get('angle_deg') for fr in frames]
    gt = by_frame(geom.read_tum(os.path.join(scan_dir, 'ground_truth.txt')), utimes)
    est = by_frame(geom.read_tum(os.path.join(scan_dir, 'poses.txt')), utimes) \
        if os.path.exists(os.path.join(scan_dir, 'poses.txt')) else {}
    step = (angles[1] - angles[0]) if n > 1 and angles[0] is not None else None
    full_turn = step is not None and n * abs(step) >= 360.0 - 1e-6
    res = dict(scan=name or os.path.basename(os.path.normpath(scan_dir)), frames=n, registered=len(est),
               step_deg=step, full_turn=full_turn)

    reg = {}
    rp = os.path.join(scan_dir, 'registration.json')
    if os.path.exists(rp):
        with open(rp) as f:
            reg = json.load(f)
    chain = {}
    for p in reg.get('pairs', []):
        if p.get('kind') == 'chain':
            chain[(p['from'], p['to'])] = p

    calib = None
    if calib_path:
        with open(calib_path) as f:
            c = json.load(f)
        calib = c.get('turntable', c) if 'axis' not in c else c
        res['calibration'] = dict(file=calib_path, axis=calib['axis'], point=calib['point'],
                                  angle_scale=calib['angle_scale'])

    pairs, errs, bare, cal = [], [], [], []
    silent, worse, flagged = [], [], 0
    for k in range(1, n):
        g = geom.T_inv(gt[k - 1]) @ gt[k]
        e = None
        if k - 1 in est and k in est:
            e = pose_err(g, geom.T_inv(est[k - 1]) @ est[k])
        errs.append(e)
        d = angles[k] - angles[k - 1]
        bare.append(pose_err(g, about_line([0, 1, 0], [0, 0, 0], math.radians(d))))
        if calib:
            cal.append(pose_err(g, about_line(calib['axis'], calib['point'], calib['angle_scale'] * math.radians(d))))
        cp = chain.get((k - 1, k), {})
        fl = bool(cp.get('flagged', False))
        flagged += fl
        rec = dict(pair=[k - 1, k], rot_deg=e[0] if e else None, trans_mm=e[1] if e else None, flagged=fl,
                   method=cp.get('method'), note=cp.get('note', ''))
        pairs.append(rec)
        bad = e is None or e[0] > BAD_DEG or e[1] > BAD_MM
        if bad and not fl:
            silent.append([k - 1, k])
        if e is None or e[0] > WORSE_DEG or e[1] > WORSE_MM:
            worse.append(dict(pair=[k - 1, k], rot_deg=e[0] if e else None, trans_mm=e[1] if e else None,
                              flagged=fl))
    res['pairs'] = summarise(errs)
    res['prior_bare'] = summarise(bare)
    if calib:
        res['prior_calibrated'] = summarise(cal)
    res['flagged_pairs'] = flagged
    res['silent_bad'] = len(silent)
    res['silent_bad_pairs'] = silent
    res['pairs_worse_than_0.3deg_10mm'] = worse
    res['per_pair'] = pairs
    if full_turn:
        ab = [pose_err(gt[k], est[k]) if k in est else None for k in range(n)]
        res['absolute'] = summarise(ab)
    lc = reg.get('loop_closure')
    if lc is not None:
        res['loop_closure'] = lc

    sp = os.path.join(scan_dir, 'scene.json')
    ply = os.path.join(scan_dir, 'mosaic', 'cloud.ply')
    if os.path.exists(sp) and os.path.exists(ply):
        with open(sp) as f:
            scene = json.load(f)
        prims = scene['primitives']
        T = np.array(scene['T_world_cam0'])
        P = read_ply(ply)
        P = P[np.all(np.isfinite(P), 1)]
        m = surface_rms(prims, P @ T[:3, :3].T + T[:3, 3])
        z0 = read_png16(os.path.join(scan_dir, frames[0]['depth'])).astype(float) / 1000.0
        F = geom.backproject(z0, scan['camera'])
        f0 = surface_rms(prims, F @ T[:3, :3].T + T[:3, 3])
        ratio = m['rms_mm'] / f0['rms_mm'] if m['rms_mm'] and f0['rms_mm'] else None
        # context, not a target: every frame's own points (every 3rd pixel,
        # placed with the true poses), since frame 0 alone may be a near wall
        allp = []
        for k, fr in enumerate(frames):
            if k not in gt:
                continue
            z = read_png16(os.path.join(scan_dir, fr['depth'])).astype(float) / 1000.0
            sub = np.zeros_like(z)
            sub[::3, ::3] = z[::3, ::3]
            Tk = T @ gt[k]
            Q = geom.backproject(sub, scan['camera'])
            allp.append(Q @ Tk[:3, :3].T + Tk[:3, 3])
        fa = surface_rms(prims, np.concatenate(allp))
        res['mosaic'] = dict(trim_m=TRIM_M, mosaic=m, frame0=f0, ratio=ratio, all_frames=fa,
                             ratio_vs_all_frames=m['rms_mm'] / fa['rms_mm'] if m['rms_mm'] and fa['rms_mm'] else None)
    elif os.path.exists(ply):
        res['mosaic'] = dict(ratio=None, note='no analytic scene (scene.json) for this scan: not measured here')
    else:
        res['mosaic'] = dict(ratio=None, note='no mosaic/cloud.ply')
    return res


def fmt(x, spec='%.3f'):
    return '-' if x is None else spec % x


def line(res, run=''):
    p = res['pairs']
    s = '%-16s %-5s pair %s (%s) deg %s (%s) mm' % (
        res['scan'], run, fmt(p.get('rot_median_deg')), fmt(p.get('rot_worst_deg')),
        fmt(p.get('trans_median_mm'), '%.1f'), fmt(p.get('trans_worst_mm'), '%.1f'))
    if 'absolute' in res:
        a = res['absolute']
        s += '  abs %s (%s) deg %s (%s) mm' % (fmt(a.get('rot_median_deg')), fmt(a.get('rot_worst_deg')),
                                               fmt(a.get('trans_median_mm'), '%.1f'), fmt(a.get('trans_worst_mm'), '%.1f'))
    s += '  mosaic %s  flagged %d  silent-bad %d' % (fmt(res['mosaic'].get('ratio'), '%.2f'), res['flagged_pairs'],
                                                   res['silent_bad'])
    return s


def main():
    ap = argparse.ArgumentParser(description='score a processed scan against ground truth')
    ap.add_argument('scan')
    ap.add_argument('--calibration')
    ap.add_argument('--run', default='')
    ap.add_argument('--name', help='the scan\'s name in the results (default: the directory\'s)')
    ap.add_argument('--time', type=float, help='wall time of process [s], recorded')
    ap.add_argument('--json')
    ap.add_argument('--quiet', action='store_true')
    args = ap.parse_args()
    res = evaluate(args.scan, args.calibration, args.name)
    res['run'] = args.run
    if args.time is not None:
        res['process_s'] = args.time
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(res, f, indent=1)
            f.write('\n')
    if not args.quiet:
        print(line(res, args.run))
    return 0


if __name__ == '__main__':
    sys.exit(main())

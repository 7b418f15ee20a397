#!/usr/bin/python3
"""make_scans.py - the held-out family of simulated SR4000 turntable scans.

    tools/heldout/make_scans.py [--only NAME[,NAME..]] [--force] [--list] OUTDIR

Writes OUTDIR/NAME/ for every scenario below, each a complete scan directory
(ARCHITECTURE.md, "The scan directory"): scan.json, frames/NNNN_{depth,amplitude,
confidence}.png, ground_truth.txt (TUM, pose of frame i in frame 0's camera),
scene.json (the analytic scene in world coordinates and the camera poses in
the world) and heldout-scenario.txt (what made it; a scan whose
heldout-scenario.txt matches is kept unless --force). A scan is written
under OUTDIR/.tmp-NAME and renamed into place when whole.

Nothing here comes from the project's own simulator: another lens, other
rooms and textures, its own noise/confidence model (fitted to real frames by
noise_model.py, read from noise_model.json) and its own rig. No parameter of
the registration was chosen on these scans: it is the held-out family.

The sensor model, per pixel (176 x 144), with 2 x 2 sub-rays per pixel:
  - each sub-ray is undistorted through the lens below (Newton inversion of
    the OpenCV model) and cast against the analytic scene (geom.py);
  - its return is a phasor a * exp(i 2 pi r / 5.0 m) (30 MHz: the phase wraps
    every 5 m of range), a = K * reflectance * cos(incidence) * V * (r_ref/r)^2
    with a vignetting/illumination falloff V = 1 / (1 + (tan(field)/0.75)^2);
    glass (window holes) passes the ray to an outside plane beyond (far,
    dark: it wraps); concave room corners add a weak second path
    (kappa 0.06 * exp(-d / 0.15 m) at 2 d extra range, d = distance to the
    nearest perpendicular room face): multipath bias;
  - the 4 sub-rays' phasors are summed and blurred with a 3 x 3 optical
    scatter kernel (0.76 centre): at depth edges this mixes fore- and
    background into flying pixels along the edge;
  - the pixel's measured range is the phasor's phase (mod 5 m), its raw
    amplitude the phasor's length; then noise from noise_model.json:
    sigma_z(A, r) with A = raw * (r / r_ref)^2 (the "grey" amplitude the model
    was fitted on), the amplitude's own noise, and the confidence
    1/(1 + (sigma_z/s50)^m) + N(0, frame_sd), 16-bit;
  - saturation: raw amplitude over 30000 sets bit 15 (value clamped), the
    range gets 5 cm of extra noise and the confidence is 0;
  - z = range * cos(ray angle) in mm; z < 0.1 m is written as 0 (no data).

The rig (one for every scan of the family; frozen here, see RIG):
  turntable axis tilted 0.8 deg from vertical (towards azimuth 30 deg); the
  lens centre 3.6 cm ahead of and 3.0 cm to the left of the axis (4.7 cm) and
  11.5 cm above the table top; the camera pitched 3.5 deg down and rolled
  1.1 deg; true angle = 1.0008 * commanded + 0.2 deg backlash after the first
  move + N(0, 0.15 deg) per stop; per-stop wobble N(0, 0.015 deg) per axis and
  N(0, 0.15 mm) per axis. World frame: z up; the table frame: its axis is z.
"""
import argparse
import hashlib
import json
import math
import os
import shutil
import sys
import time
import zlib

import numpy as np
import png

HERE = os.path.dirname(os.path.abspath(__file__))
sys.dont_write_bytecode = True  # no __pycache__ in the tree
sys.path.insert(0, HERE)
import geom  # noqa: E402

# --------------------------------------------------------------------------- camera and rig

CAMERA = {'width': 176, 'height': 144, 'fx': 247.3, 'fy': 248.9, 'cx': 87.4, 'cy': 73.2,
          'distortion': [-0.79, 0.47, 0.0012, -0.0008, 0.21]}

RIG = {
    'axis_tilt_deg': 0.8, 'axis_tilt_azimuth_deg': 30.0,
    'lens_in_table_m': [0.036, 0.030, 0.115],     # table frame: x = the camera's nominal forward, y = its left, z = up
    'pitch_down_deg': 3.5, 'roll_deg': 1.1,
    'angle_scale': 1.0008, 'backlash_deg': 0.2, 'stop_sigma_deg': 0.15,
    'wobble_rot_deg': 0.015, 'wobble_trans_m': 0.00015,
    'table_height_m': 1.2,
}

SENSOR = {
    'ambiguity_m': 5.0,            # 30 MHz
    'r_ref_m': 2.0,                # raw amplitude == the model's grey amplitude at this range
    'K': 2700.0,                   # amplitude scale: grey amplitude at 1-3 m like the raw-amplitude real camera (ualr_pair), see noise_model.json
    'vignette_tan': 0.75,
    'saturation_raw': 30000.0,
    'psf': [[0.01, 0.05, 0.01], [0.05, 0.76, 0.05], [0.01, 0.05, 0.01]],
    'multipath_kappa': 0.06, 'multipath_len_m': 0.15,
    'glass_transmission': 0.8, 'glass_reflectance': 0.03,
    'min_z_m': 0.1,
    'frame_period_s': 1.35,
}

SCENARIOS = [
    # name, scene, stops, step, seed, table x, y, heading deg, reported
    ('ho_paper_8x10', 'office', 8, 10.0, 101, 2.3, 3.6, 165.0, True),
    ('ho_turn_24x15', 'office', 24, 15.0, 102, 2.6, 4.9, 35.0, True),
    ('ho_sparse_12x30', 'office', 12, 30.0, 103, 1.9, 5.6, 120.0, True),
    ('ho_dense_36x10', 'corridor', 36, 10.0, 104, 1.1, 4.8, 60.0, True),
    ('ho_plain_8x10', 'plain', 8, 10.0, 105, 2.0, 2.6, 70.0, True),
    ('ho_calib_24x15', 'office', 24, 15.0, 199, 3.4, 2.4, 300.0, False),
]


def deg(x):
    return math.radians(x)


def table_to_camera():
    """T_table_cam of the mount."""
    Rnom = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=float)
    R = Rnom @ geom.rot_axis_angle([1, 0, 0], -deg(RIG['pitch_down_deg'])) @ \
        geom.rot_axis_angle([0, 0, 1], deg(RIG['roll_deg']))
    return geom.T_from(R, np.array(RIG['lens_in_table_m']))


def camera_poses(stops, step, seed, tx, ty, heading_deg):
    """Commanded angles, true angles and T_world_cam per stop."""
    rng = np.random.default_rng([seed, 7])
    az = deg(RIG['axis_tilt_azimuth_deg'])
    tilt_axis = [math.cos(az + math.pi / 2), math.sin(az + math.pi / 2), 0.0]  # horizontal, across the tilt
    R_tilt = geom.rot_axis_angle(tilt_axis, deg(RIG['axis_tilt_deg']))
    T_w_t = geom.T_from(R_tilt @ geom.rot_axis_angle([0, 0, 1], deg(heading_deg)),
                        np.array([tx, ty, RIG['table_height_m']]))
    T_t_c = table_to_camera()
    cmd, true, poses = [], [], []
    for k in range(stops):
        c = k * step
        th = RIG['angle_scale'] * c + (RIG['backlash_deg'] if k > 0 else 0.0) + \
            rng.normal(0, RIG['stop_sigma_deg'])
        wr = rng.normal(0, deg(RIG['wobble_rot_deg']), 3)
        wt = rng.normal(0, RIG['wobble_trans_m'], 3)
        ang = np.linalg.norm(wr)
        Rw = geom.rot_axis_angle(wr / ang, ang) if ang > 0 else np.eye(3)
        W = geom.T_from(Rw, wt)
        T = T_w_t @ geom.T_from(geom.rot_axis_angle([0, 0, 1], -deg(th)), np.zeros(3)) @ W @ T_t_c
        cmd.append(c)
        true.append(th)
        poses.append(T)
    return cmd, true, poses


# --------------------------------------------------------------------------- scenes


def shell(x1, y1, h, tex, holes=None, outside_m=9.0):
    """The six inward faces of the room [0,x1] x [0,y1] x [0,h]; tex: dict face -> texture."""
    holes = holes or {}
    F = []
    def q(name, axis, value, lo, hi, facing):
        p = {'type': 'quad', 'name': name, 'axis': axis, 'value': value, 'lo': lo, 'hi': hi,
             'facing': facing, 'tex': tex[name], 'shell': True}
        if name in holes:
            p['holes'] = holes[name]
            p['outside_m'] = outside_m
        F.append(p)
    q('floor', 2, 0.0, [0, 0], [x1, y1], 1)
    q('ceiling', 2, h, [0, 0], [x1, y1], -1)
    q('wall_w', 0, 0.0, [0, 0], [y1, h], 1)
    q('wall_e', 0, x1, [0, 0], [y1, h], -1)
    q('wall_s', 1, 0.0, [0, 0], [x1, h], 1)
    q('wall_n', 1, y1, [0, 0], [x1, h], -1)
    return F


def box(name, lo, hi, tex):
    return {'type': 'box', 'name': name, 'lo': list(map(float, lo)), 'hi': list(map(float, hi)), 'tex': tex}


def cyl(name, cx, cy, r, z0, z1, tex):
    return {'type': 'cyl', 'name': name, 'c': [float(cx), float(cy)], 'r': float(r), 'z': [float(z0), float(z1)],
            'tex': tex}


def rand_blobs(rng, n, ulo, uhi, vlo, vhi, rmin, rmax, amp):
    return [[float(rng.uniform(ulo, uhi)), float(rng.uniform(vlo, vhi)), float(rng.uniform(rmin, rmax)),
             float(rng.uniform(-amp, amp))] for _ in range(n)]


def rand_rects(rng, n, ulo, uhi, vlo, vhi, smin, smax, vals):
    out = []
    for _ in range(n):
        w, h = rng.uniform(smin, smax), rng.uniform(smin, smax)
        u0, v0 = rng.uniform(ulo, uhi - w), rng.uniform(vlo, vhi - h)
        out.append([float(u0), float(v0), float(u0 + w), float(v0 + h), float(rng.uniform(*vals))])
    return out


def wall_tex(rng, base, ulen, vlen, amp=0.05):
    return {'kind': 'blobs', 'base': base, 'blobs': rand_blobs(rng, 14, 0, ulen, 0, vlen, 0.2, 0.9, amp)}


def poster(rng, u0, v0, u1, v1, n=9):
    return {'kind': 'rects', 'base': float(rng.uniform(0.75, 0.9)),
            'rects': rand_rects(rng, n, u0, u1, v0, v1, 0.06, min(0.45, (u1 - u0) / 2, (v1 - v0) / 2), (0.08, 0.7))}


def wood(rng, base=0.42):
    return {'kind': 'wood', 'base': base + float(rng.uniform(-0.05, 0.05)), 'period': float(rng.uniform(0.03, 0.06)),
            'amp': 0.1, 'angle': float(rng.uniform(-0.1, 0.1)), 'wobble': 0.012}


def desk(rng, name, x0, y0, x1, y1, P):
    top = 0.74
    P.append(box(name + '_top', [x0, y0, top - 0.03], [x1, y1, top], wood(rng, 0.5)))
    for i, (lx, ly) in enumerate([(x0 + 0.05, y0 + 0.05), (x1 - 0.05, y0 + 0.05), (x0 + 0.05, y1 - 0.05),
                                  (x1 - 0.05, y1 - 0.05)]):
        P.append(cyl('%s_leg%d' % (name, i), lx, ly, 0.022, 0.0, top - 0.03, {'kind': 'uniform', 'base': 0.25}))


def chair(rng, name, cx, cy, facing_deg, P):
    s = 0.23
    P.append(cyl(name + '_base', cx, cy, 0.3, 0.04, 0.09, {'kind': 'uniform', 'base': 0.12}))
    P.append(cyl(name + '_column', cx, cy, 0.03, 0.09, 0.44, {'kind': 'uniform', 'base': 0.5}))
    P.append(box(name + '_seat', [cx - s, cy - s, 0.44], [cx + s, cy + s, 0.50],
                 {'kind': 'checker', 'size': 0.04, 'a': 0.22, 'b': 0.3}))
    f = deg(facing_deg)
    bx, by = cx - math.cos(f) * (s - 0.03), cy - math.sin(f) * (s - 0.03)
    hx = 0.03 + abs(math.sin(f)) * 0.19
    hy = 0.03 + abs(math.cos(f)) * 0.19
    P.append(box(name + '_back', [bx - hx, by - hy, 0.56], [bx + hx, by + hy, 1.02],
                 {'kind': 'stripes', 'period': 0.05, 'a': 0.18, 'b': 0.3, 'angle': 1.5708}))


def plant(rng, name, cx, cy, P):
    P.append(cyl(name + '_pot', cx, cy, 0.17, 0.0, 0.36,
                 {'kind': 'stripes', 'period': 0.09, 'a': 0.5, 'b': 0.38, 'angle': 1.5708, 'duty': 0.3}))
    P.append(cyl(name + '_leaves', cx, cy, 0.3, 0.36, 1.15,
                 {'kind': 'blobs', 'base': 0.2, 'blobs': rand_blobs(rng, 30, -1.0, 1.0, 0.36, 1.15, 0.03, 0.08, 0.15)}))


def office(rng):
    X, Y, H = 5.2, 8.4, 3.0
    tex = {'floor': {'kind': 'tiles', 'base': 0.28, 'size': 0.5, 'grout': 0.008, 'jitter': 0.12,
                     'grout_r': 0.18, 'seed': int(rng.integers(1 << 20)),
                     'over': [{'kind': 'blobs', 'base': 0.0, 'blobs': rand_blobs(rng, 10, 0, X, 0, Y, 0.1, 0.4, 0.05)}]},
           'ceiling': {'kind': 'tiles', 'base': 0.82, 'size': 0.6, 'grout': 0.02, 'jitter': 0.04, 'grout_r': 0.45,
                       'seed': int(rng.integers(1 << 20))},
           'wall_w': wall_tex(rng, 0.7, Y, H), 'wall_e': wall_tex(rng, 0.72, Y, H),
           'wall_s': wall_tex(rng, 0.68, X, H), 'wall_n': wall_tex(rng, 0.7, X, H)}
    tex['wall_n']['over'] = [poster(rng, 2.2, 1.3, 3.0, 2.4)]
    tex['wall_s']['over'] = [poster(rng, 2.6, 1.2, 4.2, 2.2, 14)]
    windows = [[1.4, 0.9, 2.9, 2.3], [4.6, 0.9, 6.1, 2.3]]       # in wall_e's (y, z)
    P = shell(X, Y, H, tex, holes={'wall_e': windows})
    for i, (y0, z0, y1, z1) in enumerate(windows):
        P.append(box('sill%d' % i, [X - 0.18, y0 - 0.05, z0 - 0.05], [X, y1 + 0.05, z0], {'kind': 'uniform', 'base': 0.85}))
        P.append(box('mullion%d' % i, [X - 0.06, (y0 + y1) / 2 - 0.03, z0], [X, (y0 + y1) / 2 + 0.03, z1],
                     {'kind': 'uniform', 'base': 0.8}))
        P.append(box('radiator%d' % i, [X - 0.1, y0 + 0.1, 0.15], [X - 0.02, y1 - 0.1, 0.72],
                     {'kind': 'stripes', 'period': 0.06, 'a': 0.75, 'b': 0.45, 'duty': 0.6}))
    # door in the south wall, frame around it
    P.append(box('door', [0.6, 0.0, 0.0], [1.5, 0.045, 2.1], wood(rng, 0.4)))
    P.append(box('door_frame_l', [0.52, 0.0, 0.0], [0.6, 0.06, 2.18], {'kind': 'uniform', 'base': 0.9}))
    P.append(box('door_frame_r', [1.5, 0.0, 0.0], [1.58, 0.06, 2.18], {'kind': 'uniform', 'base': 0.9}))
    P.append(box('door_frame_t', [0.52, 0.0, 2.1], [1.58, 0.06, 2.18], {'kind': 'uniform', 'base': 0.9}))
    # whiteboard on the west wall
    P.append(box('whiteboard', [0.0, 2.0, 0.9], [0.025, 4.0, 2.1],
                 {'kind': 'rects', 'base': 0.88, 'rects': rand_rects(rng, 12, 2.1, 3.9, 1.0, 2.0, 0.03, 0.25, (0.2, 0.6))}))
    # skirting boards
    for nm, lo, hi in (('skirt_w', [0, 0, 0], [0.015, Y, 0.09]), ('skirt_n', [0, Y - 0.015, 0], [X, Y, 0.09]),
                       ('skirt_s', [1.58, 0, 0], [X, 0.015, 0.09])):
        P.append(box(nm, lo, hi, {'kind': 'uniform', 'base': 0.55}))
    # desks, monitors, chairs
    desk(rng, 'desk_w', 0.05, 4.6, 0.85, 6.2, P)
    desk(rng, 'desk_n', 1.6, 7.6, 3.2, 8.35, P)
    desk(rng, 'desk_island', 3.4, 6.0, 4.2, 7.6, P)
    P.append(box('monitor_w', [0.2, 5.1, 0.76], [0.26, 5.65, 1.1], {'kind': 'uniform', 'base': 0.08}))
    P.append(box('monitor_n', [2.1, 8.15, 0.76], [2.65, 8.21, 1.1], {'kind': 'uniform', 'base': 0.08}))
    P.append(box('pc_tower', [2.9, 7.8, 0.0], [3.1, 8.25, 0.45], {'kind': 'uniform', 'base': 0.15}))
    chair(rng, 'chair_w', 1.15, 5.3, 180.0, P)
    chair(rng, 'chair_n', 2.4, 7.05, 90.0, P)
    chair(rng, 'chair_i', 3.8, 5.45, 90.0, P)
    # tall shelf against the north wall, west corner: carcass, boards, books on its face
    books = []
    for lvl in range(4):
        z0 = 0.1 + lvl * 0.47
        u = 0.12
        while u < 1.0:
            w = float(rng.uniform(0.02, 0.06))
            books.append([u, z0 + 0.02, u + w, z0 + float(rng.uniform(0.2, 0.36)), float(rng.uniform(0.1, 0.85))])
            u += w + 0.003
    P.append(box('shelf', [0.1, Y - 0.36, 0.0], [1.05, Y - 0.015, 1.95],
                 {'kind': 'rects', 'base': 0.35, 'rects': books}))
    for lvl in range(5):
        z0 = 0.08 + lvl * 0.47
        P.append(box('shelf_board%d' % lvl, [0.1, Y - 0.39, z0 - 0.02], [1.05, Y - 0.36, z0], wood(rng, 0.55)))
    # cabinet with drawers, plants, a pillar, ceiling lights
    P.append(box('cabinet', [4.45, Y - 0.75, 0.0], [X - 0.02, Y - 0.02, 1.1],
                 {'kind': 'tiles', 'base': 0.6, 'size': 0.36, 'grout': 0.012, 'jitter': 0.05, 'grout_r': 0.15, 'seed': 3}))
    plant(rng, 'plant_se', 4.75, 0.45, P)
    plant(rng, 'plant_door', 1.95, 0.4, P)
    P.append(cyl('pillar', 3.9, 2.6, 0.16, 0.0, H, {'kind': 'uniform', 'base': 0.66}))
    for i, (lx, ly) in enumerate([(1.6, 2.0), (3.6, 2.0), (1.6, 5.0), (3.6, 5.0), (2.6, 7.2)]):
        P.append(box('light%d' % i, [lx - 0.6, ly - 0.15, H - 0.05], [lx + 0.6, ly + 0.15, H], {'kind': 'uniform', 'base': 0.9}))
    return P


def corridor(rng):
    X, Y, H = 2.2, 15.0, 2.6
    lino = {'kind': 'stripes', 'period': 2.2, 'a': 0.3, 'b': 0.3, 'angle': 0.0,
            'over': [{'kind': 'tiles', 'base': 0.0, 'size': 0.3, 'grout': 0.004, 'jitter': 0.08, 'grout_r': -0.1,
                      'seed': int(rng.integers(1 << 20))},
                     {'kind': 'rects', 'rects': [[0.0, 0.0, 0.25, Y, 0.18], [X - 0.25, 0.0, X, Y, 0.18]]}]}
    tex = {'floor': lino,
           'ceiling': {'kind': 'tiles', 'base': 0.8, 'size': 0.6, 'grout': 0.015, 'jitter': 0.03, 'grout_r': 0.5, 'seed': 9},
           'wall_w': wall_tex(rng, 0.64, Y, H, 0.04), 'wall_e': wall_tex(rng, 0.66, Y, H, 0.04),
           'wall_s': wall_tex(rng, 0.7, X, H), 'wall_n': wall_tex(rng, 0.7, X, H)}
    P = shell(X, Y, H, tex, holes={'wall_n': [[0.4, 0.8, 1.8, 2.2]]}, outside_m=12.0)
    # doors with frames; west wall (x = 0) and east wall (x = X); u along y
    def door(nm, side, yc):
        x0, x1 = (0.0, 0.04) if side == 'w' else (X - 0.04, X)
        f0, f1 = (0.0, 0.07) if side == 'w' else (X - 0.07, X)
        P.append(box(nm, [x0, yc - 0.45, 0.0], [x1, yc + 0.45, 2.05],
                     {'kind': 'wood', 'base': float(rng.uniform(0.3, 0.55)), 'period': 0.05, 'amp': 0.08,
                      'over': [{'kind': 'rects', 'rects': [[yc + 0.28, 0.95, yc + 0.36, 1.1, 0.85]]}]}))
        for s, (a, b) in (('l', (yc - 0.52, yc - 0.45)), ('r', (yc + 0.45, yc + 0.52))):
            P.append(box(nm + '_frame' + s, [f0, a, 0.0], [f1, b, 2.12], {'kind': 'uniform', 'base': 0.5}))
        P.append(box(nm + '_frame_t', [f0, yc - 0.52, 2.05], [f1, yc + 0.52, 2.12], {'kind': 'uniform', 'base': 0.5}))
    for i, yc in enumerate([1.5, 4.5, 7.5, 10.5, 13.5]):
        door('door_w%d' % i, 'w', yc)
    for i, yc in enumerate([3.0, 9.0, 12.0]):
        door('door_e%d' % i, 'e', yc)
    # notice boards (cork with paper on), a dado rail, skirting, extinguisher, lights
    for i, (side, y0, y1) in enumerate([('e', 5.2, 6.6), ('w', 2.3, 3.3), ('e', 0.6, 1.6), ('w', 8.5, 9.5)]):
        x0, x1 = (0.0, 0.02) if side == 'w' else (X - 0.02, X)
        t = {'kind': 'blobs', 'base': 0.45, 'blobs': rand_blobs(rng, 8, y0, y1, 1.0, 1.8, 0.05, 0.2, 0.06),
             'over': [{'kind': 'rects', 'rects': rand_rects(rng, 7, y0 + 0.02, y1 - 0.02, 1.02, 1.78, 0.12, 0.3, (0.75, 0.95))}]}
        P.append(box('notice%d' % i, [x0, y0, 1.0], [x1, y1, 1.8], t))
    for side in ('w', 'e'):
        x0, x1 = (0.0, 0.018) if side == 'w' else (X - 0.018, X)
        P.append(box('dado_' + side, [x0, 0.0, 0.92], [x1, Y, 0.98], {'kind': 'uniform', 'base': 0.45}))
        P.append(box('skirt_' + side, [x0, 0.0, 0.0], [x1, Y, 0.1], {'kind': 'uniform', 'base': 0.2}))
    P.append(cyl('extinguisher', X - 0.12, 7.1, 0.08, 0.25, 0.8,
                 {'kind': 'stripes', 'period': 0.3, 'a': 0.35, 'b': 0.7, 'angle': 1.5708, 'duty': 0.85}))
    P.append(box('radiator', [0.0, 5.6, 0.15], [0.09, 6.8, 0.7], {'kind': 'stripes', 'period': 0.05, 'a': 0.8, 'b': 0.5}))
    for i, ly in enumerate(np.arange(1.25, Y, 2.5)):
        P.append(box('light%d' % i, [0.8, ly - 0.6, H - 0.06], [1.4, ly + 0.6, H], {'kind': 'uniform', 'base': 0.92}))
    return P


def plain(rng):
    X, Y, H = 4.6, 6.0, 2.8
    def smooth(base, amp):
        return {'kind': 'smooth', 'base': base,
                'waves': [[float(rng.uniform(-1.2, 1.2)), float(rng.uniform(-1.2, 1.2)), float(rng.uniform(0, 6.28)),
                           amp] for _ in range(3)]}
    tex = {'floor': smooth(0.36, 0.008), 'ceiling': smooth(0.8, 0.005),
           'wall_w': smooth(0.7, 0.008), 'wall_e': smooth(0.7, 0.008),
           'wall_s': smooth(0.7, 0.008), 'wall_n': smooth(0.7, 0.008)}
    # one flush door, 2 % darker than its wall, no relief
    tex['wall_s']['over'] = [{'kind': 'rects', 'rects': [[1.2, 0.0, 2.1, 2.05, 0.686]]}]
    return shell(X, Y, H, tex)


SCENES = {'office': office, 'corridor': corridor, 'plain': plain}

# --------------------------------------------------------------------------- the sensor


class Sensor:
    def __init__(self, model):
        self.m = model
        c = CAMERA
        subs = [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)]
        self.sub = []
        for du, dv in subs:
            xu, yu = geom.pixel_rays(c, du, dv)
            d = np.stack([xu, yu, np.ones_like(xu)], -1)
            n = np.linalg.norm(d, axis=-1)
            self.sub.append((d / n[..., None]).reshape(-1, 3))
        self.slope = [np.c_[s[:, 0] / s[:, 2], s[:, 1] / s[:, 2]] for s in self.sub]
        xu, yu = geom.pixel_rays(c)
        self.norm_c = np.sqrt(xu ** 2 + yu ** 2 + 1)           # |ray| at z = 1 of the pixel centre
        self.vig = [1.0 / (1.0 + ((np.linalg.norm(s[:, :2], axis=1) / s[:, 2]) / SENSOR['vignette_tan']) ** 2)
                    for s in self.sub]

    def sigma_z(self, A, r):
        d = self.m['depth_sigma']
        A = np.maximum(A, 1e-3)
        return np.sqrt(d['a'] ** 2 + (d['b'] * r ** d['p'] / A ** d['q']) ** 2)

    def render(self, prims, T_w_c, rng):
        h, w = CAMERA['height'], CAMERA['width']
        R, o = T_w_c[:3, :3], T_w_c[:3, 3]
        lam = SENSOR['ambiguity_m']
        K, rref = SENSOR['K'], SENSOR['r_ref_m']
        acc = np.zeros(h * w, dtype=complex)
        shells = [p for p in prims if p.get('shell')]
        for dcam, vig, slope in zip(self.sub, self.vig, self.slope):
            d = dcam @ R.T
            t, pid, face = geom.cast(prims, o, d, R, slope)
            ph = np.zeros(h * w, dtype=complex)
            for i in np.unique(pid):
                m = pid == i
                pr = prims[i]
                tt = t[m]
                dd = d[m]
                p = o + tt[:, None] * dd
                n, u, v = geom.surface(pr, p, face[m], dd)
                rho = geom.texture(pr['tex'], u, v)
                cosi = np.abs(np.sum(n * dd, 1))
                a = K * rho * cosi * vig[m] * (rref / tt) ** 2
                contrib = a * np.exp(2j * math.pi * tt / lam)
                if 'holes' in pr:
                    glass = np.zeros(tt.shape, dtype=bool)
                    for (u0, v0, u1, v1) in pr['holes']:
                        glass |= (u >= u0) & (u <= u1) & (v >= v0) & (v <= v1)
                    if glass.any():
                        tout = tt[glass] + pr['outside_m'] / np.maximum(cosi[glass], 0.2)
                        ao = K * 0.3 * SENSOR['glass_transmission'] ** 2 * cosi[glass] * vig[m][glass] * (rref / tout) ** 2
                        ag = K * SENSOR['glass_reflectance'] * cosi[glass] ** 4 * vig[m][glass] * (rref / tt[glass]) ** 2
                        contrib[glass] = ao * np.exp(2j * math.pi * tout / lam) + \
                            ag * np.exp(2j * math.pi * tt[glass] / lam)
                if pr.get('shell'):
                    k = pr['axis']
                    dmin = np.full(tt.shape, np.inf)
                    for s in shells:
                        if s['axis'] != k:
                            dmin = np.minimum(dmin, np.abs(p[:, s['axis']] - s['value']))
                    mp = SENSOR['multipath_kappa'] * np.exp(-dmin / SENSOR['multipath_len_m'])
                    contrib = contrib + mp * a * np.exp(2j * math.pi * (tt + 2 * dmin) / lam)
                ph[m] = contrib
            acc += ph
        acc = (acc / len(self.sub)).reshape(h, w)
        # optical scatter / blur in the phasor domain
        k = np.array(SENSOR['psf'])
        pad = np.pad(acc, 1, mode='edge')
        P = np.zeros_like(acc)
        for dy in range(3):
            for dx in range(3):
                P += k[dy, dx] * pad[dy:dy + h, dx:dx + w]
        raw = np.abs(P)
        r = (np.angle(P) % (2 * math.pi)) * lam / (2 * math.pi)
        r = np.maximum(r, 1e-3)
        # noise, in the model's grey amplitude
        A = raw * (r / rref) ** 2
        sz = self.sigma_z(A, r)
        sz = np.minimum(sz, 1.5)
        sat = raw > SENSOR['saturation_raw']
        rn = r + rng.standard_normal((h, w)) * sz * self.norm_c + sat * rng.standard_normal((h, w)) * 0.05
        rn = rn % lam
        am = self.m['amplitude_sigma']
        sa = am['e0'] * r ** am['e1'] * np.maximum(A, 1.0) ** am['e2'] * (rref / r) ** 2
        amp = np.maximum(raw + rng.standard_normal((h, w)) * sa, 0.0)
        cm = self.m['confidence']
        conf = 1.0 / (1.0 + (sz / cm['s50']) ** cm['m']) + rng.standard_normal((h, w)) * cm['frame_sd']
        conf = np.clip(conf, 0.0, 1.0)
        z = rn / self.norm_c
        depth = np.round(z * 1000.0)
        nodata = z < SENSOR['min_z_m']
        depth[nodata] = 0
        conf[sat | nodata] = 0.0
        amp16 = np.minimum(np.round(amp), 0x7FFF).astype(np.uint32)
        amp16[sat] = 0x8000 | np.minimum(np.round(amp[sat]), 0x7FFF).astype(np.uint32)
        return (np.clip(depth, 0, 65535).astype(np.uint16), amp16.astype(np.uint16),
                np.round(conf * 65535).astype(np.uint16))


def write_png16(path, a):
    with open(path, 'wb') as f:
        png.Writer(a.shape[1], a.shape[0], greyscale=True, bitdepth=16, compression=6).write(f, a.tolist())


# --------------------------------------------------------------------------- scans


def code_hash():
    h = hashlib.sha256()
    for fn in ('make_scans.py', 'geom.py', 'noise_model.json'):
        with open(os.path.join(HERE, fn), 'rb') as f:
            h.update(f.read())
    return h.hexdigest()[:16]


def scenario_text(sc, chash):
    name, scene, stops, step, seed, tx, ty, hd, reported = sc
    return ('held-out scenario %s\nscene %s\nstops %d\nstep_deg %g\nseed %d\ntable_xy %g %g\nheading_deg %g\n'
            'reported %s\ncamera %s\nrig %s\nsensor %s\ngenerator tools/heldout/make_scans.py, code+model hash %s\n' %
            (name, scene, stops, step, seed, tx, ty, hd, 'yes' if reported else 'no (calibration only)',
             json.dumps(CAMERA, sort_keys=True), json.dumps(RIG, sort_keys=True), json.dumps(SENSOR, sort_keys=True),
             chash))


def make_scan(sc, outdir, sensor, chash, log):
    name, scene, stops, step, seed, tx, ty, hd, reported = sc
    t0 = time.time()
    rng_scene = np.random.default_rng([seed, 1])
    rng_noise = np.random.default_rng([seed, 2])
    prims = SCENES[scene](rng_scene)
    cmd, true, poses = camera_poses(stops, step, seed, tx, ty, hd)
    tmp = os.path.join(outdir, '.tmp-' + name)
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(os.path.join(tmp, 'frames'))
    utime0 = 1800000000000000 + seed * 1000000000
    frames, gt = [], ['# timestamp tx ty tz qx qy qz qw']
    T0inv = geom.T_inv(poses[0])
    for i in range(stops):
        dep, amp, conf = sensor.render(prims, poses[i], rng_noise)
        for kind, img in (('depth', dep), ('amplitude', amp), ('confidence', conf)):
            write_png16(os.path.join(tmp, 'frames', '%04d_%s.png' % (i, kind)), img)
        ut = utime0 + int(round(i * SENSOR['frame_period_s'] * 1e6)) + int(zlib.crc32(b'%d' % i) % 20000)
        frames.append({'index': i, 'utime': ut, 'depth': 'frames/%04d_depth.png' % i,
                       'amplitude': 'frames/%04d_amplitude.png' % i, 'confidence': 'frames/%04d_confidence.png' % i,
                       'angle_deg': float(cmd[i])})
        rel = T0inv @ poses[i]
        q = geom.quat_from_R(rel[:3, :3])
        gt.append('%d.%06d %.9f %.9f %.9f %.9f %.9f %.9f %.9f' % (ut // 1000000, ut % 1000000, rel[0, 3], rel[1, 3],
                                                                    rel[2, 3], q[0], q[1], q[2], q[3]))
    scan = {'format': 'tofmosaic-scan', 'version': 1,
            'camera': dict(CAMERA), 'frames': frames, 'planned': stops, 'complete': True}
    with open(os.path.join(tmp, 'scan.json'), 'w') as f:
        json.dump(scan, f, indent=2)
        f.write('\n')
    with open(os.path.join(tmp, 'ground_truth.txt'), 'w') as f:
        f.write('\n'.join(gt) + '\n')
    # the true rig in frame 0's camera: axis, a point on it, and the true angles
    T_t_c = table_to_camera()
    T_c_t = geom.T_inv(T_t_c)
    # the table turns clockwise seen from above (about -z_table): as the
    # product's calibration states it, a growing angle turns the camera
    # right about +axis, which is then the table's down direction (~ camera +y)
    axis_c = T_c_t[:3, :3] @ np.array([0, 0, -1.0])
    pt = T_c_t[:3, 3]
    pt = pt - axis_c * (pt @ axis_c)
    scene_doc = {'format': 'tofmosaic-heldout-scene', 'version': 1, 'scene': scene,
                 'world': 'metres, z up, floor z = 0; primitives as tools/heldout/geom.py describes',
                 'primitives': prims,
                 'T_world_cam0': poses[0].tolist(),
                 'T_world_cam': [p.tolist() for p in poses],
                 'commanded_deg': cmd, 'true_deg': true,
                 'true_axis_in_camera': {'axis': axis_c.tolist(), 'point': pt.tolist(),
                                         'angle_scale': RIG['angle_scale'],
                                         'note': 'without the per-stop wobble'},
                 'rig': RIG, 'sensor': SENSOR}
    with open(os.path.join(tmp, 'scene.json'), 'w') as f:
        json.dump(scene_doc, f, indent=1)
        f.write('\n')
    with open(os.path.join(tmp, 'heldout-scenario.txt'), 'w') as f:
        f.write(scenario_text(sc, chash))
    out = os.path.join(outdir, name)
    shutil.rmtree(out, ignore_errors=True)
    os.rename(tmp, out)
    log('make_scans: %s: %d frames in %.1f s' % (name, stops, time.time() - t0))
    return out


def is_current(path, sc, chash):
    try:
        with open(os.path.join(path, 'heldout-scenario.txt')) as f:
            if f.read() != scenario_text(sc, chash):
                return False
        with open(os.path.join(path, 'scan.json')) as f:
            s = json.load(f)
        return s.get('complete') is True and len(s.get('frames', [])) == sc[2]
    except (OSError, ValueError):
        return False


def read_png16(path):
    w, h, rows, info = png.Reader(filename=path).read()
    return np.array([np.asarray(r, dtype=np.uint16) for r in rows]).reshape(h, w).astype(float)


def print_stats(outdir):
    """The frames' statistics next to the real frames' (noise_model.json)."""
    with open(os.path.join(HERE, 'noise_model.json')) as f:
        model = json.load(f)
    xu, yu = geom.pixel_rays(CAMERA)
    nrm = np.sqrt(xu ** 2 + yu ** 2 + 1)
    for nm, st in model['real_frame_stats'].items():
        print('real %-12s valid (z > 0.1 m) %.3f  amplitude 1/50/99 %% %s  confidence >= 2/7 %.3f' %
              (nm, st['frac_z_over_0p1'], st['amp_percentiles_1_50_99'], st['frac_conf_ge_2_of_7']))
    pr = model.get('other_camera_check_ualr_pair', {})
    if pr:
        print('real ualr_pair     grey amplitude at 1-3 m 5/25/50/75/95 %% %s' %
              np.round(pr['grey_amp_percentiles_5_25_50_75_95_at_1_to_3m']).tolist())
    for sc in SCENARIOS:
        d = os.path.join(outdir, sc[0])
        if not os.path.exists(os.path.join(d, 'scan.json')):
            continue
        with open(os.path.join(d, 'scan.json')) as f:
            frames = json.load(f)['frames']
        val, sat, amps, grey, conf = [], [], [], [], []
        for fr in frames[:8]:
            z = read_png16(os.path.join(d, fr['depth'])) / 1000.0
            a = read_png16(os.path.join(d, fr['amplitude']))
            c = read_png16(os.path.join(d, fr['confidence'])) / 65535.0
            s = a >= 32768
            a = np.where(s, a - 32768, a)
            r = z * nrm
            m = (r >= 1) & (r <= 3)
            val.append((z > 0.1).mean())
            sat.append(s.mean())
            amps.append(a.ravel())
            grey.append((a * (r / SENSOR['r_ref_m']) ** 2)[m])
            conf.append(c.ravel())
        a, g, c = np.concatenate(amps), np.concatenate(grey), np.concatenate(conf)
        print('sim  %-16s valid %.3f  saturated %.4f  raw amplitude 1/50/99 %% %s  grey at 1-3 m 5/25/50/75/95 %% %s  '
              'confidence >= 2/7 %.3f' % (sc[0], np.mean(val), np.mean(sat), np.round(np.percentile(a, [1, 50, 99])).tolist(),
                                          np.round(np.percentile(g, [5, 25, 50, 75, 95])).tolist() if g.size else '-',
                                          (c >= 2 / 7).mean()))
    return 0


def main():
    ap = argparse.ArgumentParser(description='the held-out family of simulated scans')
    ap.add_argument('outdir', nargs='?')
    ap.add_argument('--only', default='')
    ap.add_argument('--force', action='store_true')
    ap.add_argument('--list', action='store_true', help='print name, reported (yes/no) per scenario and exit')
    ap.add_argument('--stats', action='store_true', help='compare the frames in OUTDIR with the real frames and exit')
    args = ap.parse_args()
    if args.list:
        for sc in SCENARIOS:
            print(sc[0], 'yes' if sc[8] else 'no')
        return 0
    if not args.outdir:
        ap.error('OUTDIR is required')
    if args.stats:
        return print_stats(args.outdir)
    log = lambda s: print(s, file=sys.stderr)
    with open(os.path.join(HERE, 'noise_model.json')) as f:
        model = json.load(f)
    os.makedirs(args.outdir, exist_ok=True)
    only = [s for s in args.only.split(',') if s]
    chash = code_hash()
    sensor = None
    for sc in SCENARIOS:
        if only and sc[0] not in only:
            continue
        path = os.path.join(args.outdir, sc[0])
        if not args.force and is_current(path, sc, chash):
            log('make_scans: %s: already there' % sc[0])
        else:
            sensor = sensor or Sensor(model)
            make_scan(sc, args.outdir, sensor, chash, log)
        print(os.path.abspath(path))
    return 0


if __name__ == '__main__':
    sys.exit(main())

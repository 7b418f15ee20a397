"""geom.py - geometry shared by the held-out generator and its evaluator:
the OpenCV lens (forward and inverse), rigid transforms, and the analytic
scene primitives (ray casting, point-to-surface distance, procedural
reflectance). numpy only.

World frame: metres, z up, the floor at z = 0. Primitives (all axis-aligned
in the world):
  quad     {"type":"quad","axis":k,"value":c,"lo":[a0,b0],"hi":[a1,b1],"facing":+1|-1}
           the rectangle x_k = c, the other two coordinates (in increasing
           axis order) within lo..hi; it is seen from the side its normal
           (facing * e_k) points to. Room shells are six inward quads.
  box      {"type":"box","lo":[x,y,z],"hi":[x,y,z]}   a solid, seen from outside
  cyl      {"type":"cyl","c":[x,y],"r":R,"z":[z0,z1]}  a solid vertical capped cylinder
Each carries "tex" (reflectance as a function of surface coordinates u, v in
metres) and optionally "holes" (quads: rectangles in (u, v) that are glass:
the ray goes through to "outside_m" beyond).
"""
import math

import numpy as np

# --------------------------------------------------------------------------- rigid transforms


def rot_axis_angle(axis, ang):
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * (K @ K)


def T_from(R, t):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def T_inv(T):
    R, t = T[:3, :3], T[:3, 3]
    return T_from(R.T, -R.T @ t)


def quat_from_R(R):
    """(qx, qy, qz, qw), qw >= 0."""
    m = R
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[3] >= 0 else -q


def R_from_quat(q):
    x, y, z, w = [float(v) for v in q]
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def rot_angle_deg(R):
    c = (np.trace(R) - 1) / 2
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def read_tum(path):
    """{timestamp string: 4x4} in file order (list of (ts, T))."""
    out = []
    with open(path) as f:
        for line in f:
            s = line.split()
            if not s or s[0].startswith('#'):
                continue
            v = [float(x) for x in s[1:8]]
            out.append((float(s[0]), T_from(R_from_quat(v[3:7]), v[0:3])))
    return out


# --------------------------------------------------------------------------- the lens (OpenCV)


def distort(xu, yu, dist):
    k1, k2, p1, p2, k3 = dist
    r2 = xu * xu + yu * yu
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = xu * rad + 2 * p1 * xu * yu + p2 * (r2 + 2 * xu * xu)
    yd = yu * rad + p1 * (r2 + 2 * yu * yu) + 2 * p2 * xu * yu
    return xd, yd


def undistort(xd, yd, dist, iters=30):
    """Inverse of distort by Newton's method (numerical 2x2 Jacobian); returns
    (xu, yu, max residual)."""
    xu, yu = xd.copy(), yd.copy()
    h = 1e-7
    for _ in range(iters):
        fx, fy = distort(xu, yu, dist)
        ex, ey = fx - xd, fy - yd
        ax, ay = distort(xu + h, yu, dist)
        bx, by = distort(xu, yu + h, dist)
        j11, j21 = (ax - fx) / h, (ay - fy) / h
        j12, j22 = (bx - fx) / h, (by - fy) / h
        det = j11 * j22 - j12 * j21
        dx = (j22 * ex - j12 * ey) / det
        dy = (-j21 * ex + j11 * ey) / det
        xu, yu = xu - dx, yu - dy
        if max(np.max(np.abs(dx)), np.max(np.abs(dy))) < 1e-13:
            break
    fx, fy = distort(xu, yu, dist)
    return xu, yu, float(max(np.max(np.abs(fx - xd)), np.max(np.abs(fy - yd))))


def pixel_rays(cam, du=0.0, dv=0.0):
    """Undistorted normalised coordinates (xu, yu) of every pixel centre (+ du,
    dv pixels), shape (h, w); pixel (0,0) is the centre of the top-left pixel."""
    w, h = cam['width'], cam['height']
    u, v = np.meshgrid(np.arange(w, dtype=float) + du, np.arange(h, dtype=float) + dv)
    xd = (u - cam['cx']) / cam['fx']
    yd = (v - cam['cy']) / cam['fy']
    xu, yu, res = undistort(xd, yd, cam['distortion'])
    if res > 1e-9:
        raise RuntimeError('lens inversion did not converge (residual %g)' % res)
    return xu, yu


def backproject(depth_m, cam):
    """(N, 3) camera points of the valid pixels of a z-depth image (metres)."""
    xu, yu = pixel_rays(cam)
    m = depth_m > 0
    z = depth_m[m]
    return np.c_[xu[m] * z, yu[m] * z, z]


# --------------------------------------------------------------------------- primitives: rays

EPS = 1e-6


def _other(axis):
    return [k for k in range(3) if k != axis]


def intersect(prim, o, d):
    """Ray parameter t (inf where missed), face index, u, v for every ray.
    o: (3,) origin, d: (N, 3) unit directions."""
    N = d.shape[0]
    t = np.full(N, np.inf)
    face = np.zeros(N, dtype=np.int8)
    typ = prim['type']
    if typ == 'quad':
        k = prim['axis']
        a, b = _other(k)
        dk = d[:, k]
        with np.errstate(divide='ignore', invalid='ignore'):
            tt = (prim['value'] - o[k]) / dk
        # seen only from the side the normal points to
        ok = (tt > EPS) & (dk * prim['facing'] < 0)
        pa = o[a] + tt * d[:, a]
        pb = o[b] + tt * d[:, b]
        ok &= (pa >= prim['lo'][0]) & (pa <= prim['hi'][0]) & (pb >= prim['lo'][1]) & (pb <= prim['hi'][1])
        t[ok] = tt[ok]
        face[:] = 0
    elif typ == 'box':
        lo, hi = np.array(prim['lo']), np.array(prim['hi'])
        with np.errstate(divide='ignore', invalid='ignore'):
            inv = 1.0 / d
            t1 = (lo - o) * inv
            t2 = (hi - o) * inv
        tn = np.minimum(t1, t2)
        tf = np.maximum(t1, t2)
        tn = np.where(np.isnan(tn), -np.inf, tn)
        tf = np.where(np.isnan(tf), np.inf, tf)
        tnear = tn.max(1)
        tfar = tf.min(1)
        ok = (tnear <= tfar) & (tnear > EPS)
        t[ok] = tnear[ok]
        ax = tn.argmax(1)
        # face: 2*axis + (0 low side, 1 high side)
        sgn = d[np.arange(N), ax] < 0
        face = (2 * ax + sgn).astype(np.int8)
    elif typ == 'cyl':
        cx, cy = prim['c']
        R = prim['r']
        z0, z1 = prim['z']
        ox, oy = o[0] - cx, o[1] - cy
        A = d[:, 0] ** 2 + d[:, 1] ** 2
        B = 2 * (ox * d[:, 0] + oy * d[:, 1])
        C = ox * ox + oy * oy - R * R
        disc = B * B - 4 * A * C
        with np.errstate(divide='ignore', invalid='ignore'):
            sq = np.sqrt(np.maximum(disc, 0))
            ts = (-B - sq) / (2 * A)
        zs = o[2] + ts * d[:, 2]
        side = (disc > 0) & (A > 1e-12) & (ts > EPS) & (zs >= z0) & (zs <= z1)
        t[side] = ts[side]
        face[side] = 0
        for fz, fi, fsgn in ((z1, 1, -1), (z0, 2, 1)):  # top seen from above, bottom from below
            with np.errstate(divide='ignore', invalid='ignore'):
                tc = (fz - o[2]) / d[:, 2]
            ok = (tc > EPS) & (d[:, 2] * fsgn > 0)
            px, py = ox + tc * d[:, 0], oy + tc * d[:, 1]
            ok &= (px * px + py * py <= R * R) & (tc < t)
            t[ok] = tc[ok]
            face[ok] = fi
    else:
        raise ValueError('unknown primitive %r' % typ)
    return t, face


def surface(prim, p, face, d):
    """Normal (N,3), surface coordinates u, v at hit points p (N,3)."""
    N = p.shape[0]
    n = np.zeros((N, 3))
    typ = prim['type']
    if typ == 'quad':
        k = prim['axis']
        a, b = _other(k)
        n[:, k] = prim['facing']
        u, v = p[:, a], p[:, b]
    elif typ == 'box':
        ax = face // 2
        hi = face % 2 == 0   # ray came from the low side when d>0: hit the low face
        n[np.arange(N), ax] = np.where(hi, -1.0, 1.0)
        # u, v: the two other coordinates
        u = np.where(ax == 0, p[:, 1], p[:, 0])
        v = np.where(ax == 2, p[:, 1], p[:, 2])
    elif typ == 'cyl':
        cx, cy = prim['c']
        rx, ry = p[:, 0] - cx, p[:, 1] - cy
        rr = np.maximum(np.sqrt(rx * rx + ry * ry), 1e-12)
        sidem = face == 0
        n[:, 0] = np.where(sidem, rx / rr, 0)
        n[:, 1] = np.where(sidem, ry / rr, 0)
        n[:, 2] = np.where(face == 1, 1.0, np.where(face == 2, -1.0, 0.0))
        u = np.where(sidem, np.arctan2(ry, rx) * prim['r'], p[:, 0])
        v = np.where(sidem, p[:, 2], p[:, 1])
    return n, u, v


def bbox(prim):
    typ = prim['type']
    if typ == 'quad':
        k = prim['axis']
        a, b = _other(k)
        lo, hi = np.zeros(3), np.zeros(3)
        lo[k] = hi[k] = prim['value']
        lo[a], lo[b] = prim['lo']
        hi[a], hi[b] = prim['hi']
        return lo, hi
    if typ == 'box':
        return np.array(prim['lo'], float), np.array(prim['hi'], float)
    cx, cy = prim['c']
    r = prim['r']
    return np.array([cx - r, cy - r, prim['z'][0]]), np.array([cx + r, cy + r, prim['z'][1]])


def cast(prims, o, d, R=None, slope=None):
    """Nearest hit over all primitives: t, primitive index, face. With R (the
    camera's rotation, world from camera) and slope ((N,2) x/z, y/z of the
    rays in the camera), primitives are culled to the rays inside their
    bounding box's image."""
    N = d.shape[0]
    best = np.full(N, np.inf)
    pid = np.full(N, -1, dtype=np.int32)
    pface = np.zeros(N, dtype=np.int8)
    for i, pr in enumerate(prims):
        sel = None
        if R is not None:
            lo, hi = bbox(pr)
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
            pc = (corners - o) @ R
            if np.all(pc[:, 2] <= 1e-3):
                continue
            if np.all(pc[:, 2] > 1e-3):
                sx, sy = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
                m = (slope[:, 0] >= sx.min() - 1e-3) & (slope[:, 0] <= sx.max() + 1e-3) & \
                    (slope[:, 1] >= sy.min() - 1e-3) & (slope[:, 1] <= sy.max() + 1e-3)
                sel = np.flatnonzero(m)
                if sel.size == 0:
                    continue
        if sel is None:
            t, face = intersect(pr, o, d)
            m = t < best
            best[m] = t[m]
            pid[m] = i
            pface[m] = face[m]
        else:
            t, face = intersect(pr, o, d[sel])
            m = t < best[sel]
            idx = sel[m]
            best[idx] = t[m]
            pid[idx] = i
            pface[idx] = face[m]
    return best, pid, pface


# --------------------------------------------------------------------------- primitives: distance


def sdf(prim, p):
    """Unsigned distance of points p (N,3) to the primitive's surface."""
    typ = prim['type']
    if typ == 'quad':
        k = prim['axis']
        a, b = _other(k)
        da = np.maximum(np.maximum(prim['lo'][0] - p[:, a], p[:, a] - prim['hi'][0]), 0)
        db = np.maximum(np.maximum(prim['lo'][1] - p[:, b], p[:, b] - prim['hi'][1]), 0)
        dk = p[:, k] - prim['value']
        return np.sqrt(da * da + db * db + dk * dk)
    if typ == 'box':
        lo, hi = np.array(prim['lo']), np.array(prim['hi'])
        c, h = (lo + hi) / 2, (hi - lo) / 2
        q = np.abs(p - c) - h
        outside = np.linalg.norm(np.maximum(q, 0), axis=1)
        inside = np.minimum(q.max(1), 0)
        return np.abs(outside + inside)
    if typ == 'cyl':
        cx, cy = prim['c']
        z0, z1 = prim['z']
        rr = np.sqrt((p[:, 0] - cx) ** 2 + (p[:, 1] - cy) ** 2)
        dr = rr - prim['r']
        dz = np.abs(p[:, 2] - (z0 + z1) / 2) - (z1 - z0) / 2
        outside = np.sqrt(np.maximum(dr, 0) ** 2 + np.maximum(dz, 0) ** 2)
        inside = np.minimum(np.maximum(dr, dz), 0)
        return np.abs(outside + inside)
    raise ValueError(typ)


def scene_distance(prims, p, chunk=200000):
    out = np.empty(p.shape[0])
    for s in range(0, p.shape[0], chunk):
        q = p[s:s + chunk]
        best = np.full(q.shape[0], np.inf)
        for pr in prims:
            best = np.minimum(best, sdf(pr, q))
        out[s:s + chunk] = best
    return out


# --------------------------------------------------------------------------- reflectance


def _hash2(i, j, seed):
    """Deterministic pseudo-random in [0,1) of integer lattice cells."""
    h = (i.astype(np.int64) * 73856093) ^ (j.astype(np.int64) * 19349663) ^ (seed * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF).astype(float) / float(0x1000000)


def texture(tex, u, v):
    """Reflectance in [0.02, 0.98] of surface coordinates (metres)."""
    return np.clip(_texture(tex, u, v), 0.02, 0.98)


def _texture(tex, u, v):
    kind = tex['kind']
    base = tex.get('base', 0.5)
    if kind == 'uniform':
        r = np.full(u.shape, base)
    elif kind == 'smooth':          # very low-contrast, long-wave variation
        r = np.full(u.shape, base)
        for (ku, kv, ph, am) in tex['waves']:
            r = r + am * np.sin(ku * u + kv * v + ph)
    elif kind == 'stripes':
        ang = tex.get('angle', 0.0)
        s = u * math.cos(ang) + v * math.sin(ang)
        ph = (s / tex['period']) % 1.0
        r = np.where(ph < tex.get('duty', 0.5), tex['a'], tex['b'])
    elif kind == 'tiles':
        sz, gr = tex['size'], tex['grout']
        iu, iv = np.floor(u / sz), np.floor(v / sz)
        fu, fv = u / sz - iu, v / sz - iv
        jitter = (_hash2(iu, iv, tex.get('seed', 0)) - 0.5) * tex.get('jitter', 0.1)
        r = base + jitter
        g = (fu < gr / sz) | (fv < gr / sz)
        r = np.where(g, tex.get('grout_r', 0.2), r)
    elif kind == 'blobs':
        r = np.full(u.shape, base)
        for (bu, bv, rad, am) in tex['blobs']:
            r = r + am * np.exp(-((u - bu) ** 2 + (v - bv) ** 2) / (2 * rad * rad))
    elif kind == 'rects':           # posters, notice boards, book spines, labels
        r = np.full(u.shape, base)
        for (u0, v0, u1, v1, val) in tex['rects']:
            m = (u >= u0) & (u <= u1) & (v >= v0) & (v <= v1)
            r = np.where(m, val, r)
    elif kind == 'wood':
        s = v * math.cos(tex.get('angle', 0.0)) - u * math.sin(tex.get('angle', 0.0))
        wav = s + tex.get('wobble', 0.01) * np.sin(u * 7.3 + 1.1) + 0.004 * np.sin(u * 31.0)
        r = base + tex.get('amp', 0.12) * np.sin(2 * math.pi * wav / tex['period']) ** 3
    elif kind == 'checker':
        sz = tex['size']
        c = (np.floor(u / sz) + np.floor(v / sz)) % 2
        r = np.where(c > 0, tex['a'], tex['b'])
    else:
        raise ValueError('unknown texture %r' % kind)
    for over in tex.get('over', []):   # texture layers painted on top (rects, blobs)
        r2 = _texture(over, u, v)
        if over['kind'] == 'rects':
            m = np.zeros(u.shape, dtype=bool)
            for (u0, v0, u1, v1, val) in over['rects']:
                m |= (u >= u0) & (u <= u1) & (v >= v0) & (v <= v1)
            r = np.where(m, r2, r)
        else:
            r = r + (r2 - over.get('base', 0.0))
    return r

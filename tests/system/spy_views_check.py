"""spy_views_check.py - what lcm-spy's tofmosaic views showed, checked
against the scan on disk, for tests/system/spy_xvfb.sh.

    python3 spy_views_check.py ROWS SCANS_ROOT TURBO_LUT

ROWS.views and ROWS.NAME.png are what tests/tools/SpyProbe.java read from
the views' windows. The screenshots are checked pixel by pixel:
- the frame view's depth against the frame's depth PNG in the scan
  directory: the no-data colour exactly where depth is 0, and elsewhere
  the colour map's entry for the depth on preview.png's scale (the 1st to
  99th percentile widened to whole ticks), within one entry of 256;
- the mosaic view against the scan's mosaic/preview.png, which
  src/store/mosaic_preview.cpp drew with OpenCV: the same no-data pixels,
  the same colours elsewhere within a few levels (the bus carries the range
  in whole mm, the preview was drawn from the unrounded range);
- the colour bar starts at the near end of the colour map.
The images are read with pypng, nothing of the project's. Prints one line
per check; exits 1 at the first that fails.
"""
import math
import os
import re
import sys

import png

rows, root, lut_path = sys.argv[1:4]
NO_DATA = (70, 70, 70)


def fail(msg):
    print("FAIL: " + msg)
    sys.exit(1)


views = {}
for line in open(rows + ".views", encoding="utf-8"):
    name, kind, value = (line.rstrip("\n").split("\t") + ["", ""])[:3]
    views[name] = (kind, value)


def view(name, kind):
    if name not in views or views[name][0] != kind:
        fail("the views show no %s %s (they show: %s)" % (kind, name, ", ".join(sorted(views))))
    return views[name][1]


def rgb_image(path):
    """A PNG as rows of (r, g, b) tuples."""
    w, h, it, info = png.Reader(filename=path).asRGB8()
    return w, h, [[tuple(r[3 * x:3 * x + 3]) for x in range(w)] for r in it]


def grey16(path):
    w, h, it, info = png.Reader(filename=path).read()
    if info["bitdepth"] != 16 or info["planes"] != 1:
        fail(path + " is not a 16-bit grey PNG")
    return w, h, [list(r) for r in it]


lut = open(lut_path, "rb").read()
turbo = [tuple(lut[3 * k:3 * k + 3]) for k in range(256)]
turbo_index = {c: k for k, c in enumerate(turbo)}


def nice_step(span):
    raw = span / 6.0
    p = 10.0 ** math.floor(math.log10(raw))
    for m in (1, 2, 5, 10):
        if m * p >= raw:
            return m * p
    return 10 * p


def scale_of(values_mm):
    """preview.png's colour scale of the valid values [mm]: lo, hi [m]
    (the 1st and 99th percentile, out to whole ticks; one on a tick is it)."""
    v = sorted(values_mm)
    lo, hi = (v[len(v) // 100] / 1000.0, v[len(v) - 1 - len(v) // 100] / 1000.0) if v else (0.5, 5.0)
    if not hi > lo + 0.05:
        hi = lo + 0.1
    step = nice_step(hi - lo)
    return math.floor(lo / step + 1e-9) * step, math.ceil(hi / step - 1e-9) * step


def picture(name):
    """The screenshot of a picture view: its size, scale and pixels."""
    d = view(name, "picture").split()
    if len(d) != 3:
        fail(name + " shows no picture yet")
    w, h, s = map(int, d)
    sw, sh, px = rgb_image(rows + "." + name + ".png")
    if sw < w * s or sh < h * s:
        fail("%s: the screenshot is %d x %d, smaller than the picture %d x %d at %d" % (name, sw, sh, w, h, s))
    # each data pixel is an s x s square of one colour
    for v in range(h):
        for u in range(w):
            c = px[v * s][u * s]
            if px[v * s + s - 1][u * s + s - 1] != c or px[v * s][u * s + s - 1] != c:
                fail("%s: pixel (%d, %d) is not one %d x %d square on screen" % (name, u, v, s, s))
    return w, h, s, [[px[v * s][u * s] for u in range(w)] for v in range(h)]


# --- the frame's depth -----------------------------------------------------
cap = view("tofmosaic.frame.caption", "text")
m = re.match(r"scan (\S+), frame (\d+) \(stop (\d+) of (\d+)\)", cap)
if not m:
    fail("the frame view's caption: " + cap)
scan_id, index = m.group(1), int(m.group(2))
w, h, s, shown = picture("tofmosaic.frame.depth")
dw, dh, depth = grey16(os.path.join(root, scan_id, "frames", "%04d_depth.png" % index))
if (dw, dh) != (w, h):
    fail("the frame view shows %d x %d, frame %d is %d x %d" % (w, h, index, dw, dh))
lo, hi = scale_of([d for r in depth for d in r if d > 0])
nodata = valid = 0
for v in range(h):
    for u in range(w):
        c, d = shown[v][u], depth[v][u]
        if d == 0:
            if c != NO_DATA:
                fail("frame %d pixel (%d, %d) has no depth but shows %s" % (index, u, v, c))
            nodata += 1
            continue
        t = min(1.0, max(0.0, (d / 1000.0 - lo) / (hi - lo)))
        want = round(255 * (1 - t))
        if c not in turbo_index or abs(turbo_index[c] - want) > 1:
            fail("frame %d pixel (%d, %d), depth %d mm: shows %s, the colour map's entry %d is %s"
                 % (index, u, v, d, c, want, turbo[want]))
        valid += 1
if valid == 0 or nodata == 0:
    fail("frame %d has %d pixels with depth and %d without: the check needs both" % (index, valid, nodata))
print("ok: frame %d of %s as lcm-spy's view draws it at %dx: %d pixels in the colour map for "
      "their depth (%.2f-%.2f m), %d in the no-data colour where the PNG has no depth"
      % (index, scan_id, s, valid, lo, hi, nodata))

bw, bh, bar = rgb_image(rows + ".tofmosaic.frame.scale.png")
if bar[6 + 7][8] != turbo[255] or bar[6 + 7][8 + 1] not in turbo_index:
    fail("the colour bar does not start at the near end of the colour map: %s" % (bar[13][8],))
print("ok: the frame view's colour bar starts with the near colour")

for name in ("tofmosaic.frame.amplitude", "tofmosaic.frame.confidence"):
    aw, ah, sa, a = picture(name)
    if (aw, ah) != (w, h):
        fail("%s is %d x %d, not the depth's %d x %d" % (name, aw, ah, w, h))
    if any(c[0] != c[1] or c[1] != c[2] for r in a for c in r if c != (255, 0, 255)):
        fail(name + " is not grey")
print("ok: amplitude and confidence shown grey, %d x %d each" % (w, h))

# --- the mosaic ------------------------------------------------------------
cap = view("tofmosaic.mosaic.caption", "text")
m = re.match(r"scan (\S+): (\d+) of (\d+) frames", cap)
if not m:
    fail("the mosaic view's caption: " + cap)
mid = m.group(1)
w, h, s, shown = picture("tofmosaic.mosaic.range")
pw, ph, prev = rgb_image(os.path.join(root, mid, "mosaic", "preview.png"))
x0 = (max(w * s, 720) - w * s) // 2
if pw < x0 + w * s or ph < h * s:
    fail("preview.png (%d x %d) is smaller than the view's %d x %d at %d" % (pw, ph, w, h, s))
same = near = 0
worst = 0
for v in range(h):
    for u in range(w):
        c, p = shown[v][u], prev[v * s][x0 + u * s]
        if (c == NO_DATA) != (p == NO_DATA):
            fail("mosaic pixel (%d, %d): the view shows %s, preview.png %s" % (u, v, c, p))
        dmax = max(abs(a - b) for a, b in zip(c, p))
        worst = max(worst, dmax)
        same += dmax == 0
        near += dmax <= 8
n = w * h
if near < 0.995 * n:
    fail("the mosaic view matches preview.png within 8 levels on %d of %d pixels only" % (near, n))
print("ok: the mosaic of %s as lcm-spy's view draws it matches preview.png: %d x %d at %dx, "
      "%d of %d pixels equal, %d within 8 levels, worst %d" % (mid, w, h, s, same, n, near, worst))

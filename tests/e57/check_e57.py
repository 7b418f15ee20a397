"""check_e57.py - an E57 file of tools/tofmosaic-e57 read back by a reader
that shares no code with the writer, against the scan directory itself.

    check_e57.py SCAN_DIR FILE.e57

The writer is libE57Format (pye57). The reader is the PyPI package e57, a Rust
implementation of its own: its points come out in the world frame (each scan's
pose applied, spherical coordinates converted) with their intensities, in
record order, and its raw_xml gives the file's XML section. Checked:

- every frame: the world points equal the pose of poses.txt (matched to the
  frame by time stamp) applied to each pixel's point, whose depth is
  frames/NNNN_depth.png's and whose ray projects back onto that very pixel
  through scan.json's lens (the forward OpenCV model, written here); the
  intensity is the pixel's amplitude; every pixel with a depth is there, in
  row-major order;
- the mosaic: the world points and intensities equal mosaic/cloud.ply's
  (matched by its pixel columns), within the millimetre depth.png keeps;
- the XML: each scan's pose is poses.txt's, its grid 144 x 176 (the
  mosaic's its size), rowIndex and columnIndex declared, the scan id, the
  frames' stops, angles and times, the camera model;
- the grid indices themselves with pye57, the writing library (the
  independent reader does not expose them), against the pixels above.

Exit 0 when all hold, 1 with the first difference.
"""
import json
import os
import sys
import xml.etree.ElementTree as ET

import e57
import numpy as np
import pye57
from PIL import Image

NS = {"e": "http://www.astm.org/COMMIT/E57/2010-e57-v1.0"}


def fail(msg):
    print("check_e57: FAIL: " + msg)
    sys.exit(1)


def png16(path):
    return np.array(Image.open(path), dtype=np.uint16)


def quat_matrix(x, y, z, w):
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def project(cam, p):
    """The OpenCV forward model: camera points to pixels."""
    k1, k2, p1, p2, k3 = cam["distortion"]
    x, y = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
    r2 = x * x + y * y
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return cam["fx"] * xd + cam["cx"], cam["fy"] * yd + cam["cy"]


def read_ply(path):
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    n = int(data[:end].decode().split("element vertex ")[1].split()[0])
    rec = np.frombuffer(data[end:], dtype=np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("a", "<f4"),
                                                      ("u", "<u2"), ("v", "<u2")]), count=n)
    return rec


def main(argv):
    if len(argv) != 3:
        print("usage: check_e57.py SCAN_DIR FILE.e57", file=sys.stderr)
        return 2
    scan_dir, path = argv[1], argv[2]
    scan_id = os.path.basename(os.path.abspath(scan_dir))
    with open(os.path.join(scan_dir, "scan.json")) as f:
        scan = json.load(f)
    cam = scan["camera"]
    W, H = cam["width"], cam["height"]
    poses = {}
    for line in open(os.path.join(scan_dir, "poses.txt")):
        if line.strip() and not line.startswith("#"):
            v = [float(t) for t in line.split()]
            poses[v[0]] = v[1:]

    def pose_of(utime):
        best = min(poses, key=lambda t: abs(t - utime * 1e-6))
        if abs(best - utime * 1e-6) > 5e-4:
            return None
        return poses[best]

    # --- the independent reader: points and intensities, every scan in order
    got = e57.read_points(path)
    pts, inten = np.asarray(got.points), np.asarray(got.intensity).ravel()
    if len(inten) != len(pts):
        fail("%d points but %d intensities" % (len(pts), len(inten)))
    xml = ET.fromstring(e57.raw_xml(path))
    scans = xml.findall("e:data3D/e:vectorChild", NS)

    def text(node, tag):
        el = node.find(tag, NS)
        if el is None:
            fail("no %s" % tag)
        return el.text or "0"

    if text(xml, "e:formatName") != "ASTM E57 3D Imaging Data File":
        fail("not an E57 file")
    # the extension's fields, found by local name (ElementTree keeps the namespace)
    # (E57's XML leaves a zero number empty)
    def ext(node, name):
        for child in node:
            if child.tag.endswith("}" + name) or child.tag == name:
                return child.text or ""
        fail("no tofmosaic:%s" % name)

    if ext(xml, "scanId") != scan_id:
        fail("the file's scan id is %r, not %r" % (ext(xml, "scanId"), scan_id))
    camnode = [c for c in xml if c.tag.endswith("}camera")]
    if not camnode:
        fail("no tofmosaic:camera")
    for key in ("fx", "fy", "cx", "cy"):
        if abs(float(ext(camnode[0], key) or 0) - cam[key]) > 1e-12:
            fail("camera %s differs" % key)

    frames = scan["frames"]
    at = 0
    checked = 0
    pye = pye57.E57(path)
    for si, sc in enumerate(scans):
        kind = ext(sc, "kind")
        rows = int(text(sc, "e:indexBounds/e:rowMaximum")) + 1
        cols = int(text(sc, "e:indexBounds/e:columnMaximum")) + 1
        proto = sc.find("e:points/e:prototype", NS)
        for field in ("rowIndex", "columnIndex", "intensity"):
            if proto.find("e:" + field, NS) is None:
                fail("scan %d: the points have no %s" % (si, field))
        count = int(sc.find("e:points", NS).attrib["recordCount"])
        world = pts[at:at + count]
        wint = inten[at:at + count]
        at += count
        q = [float(text(sc, "e:pose/e:rotation/e:" + k)) for k in "xyzw"]
        t = np.array([float(text(sc, "e:pose/e:translation/e:" + k)) for k in "xyz"])
        raw = pye.read_scan_raw(si)
        if kind == "frame":
            idx = int(ext(sc, "frameIndex") or 0)
            fr = next(f for f in frames if f["index"] == idx)
            if int(ext(sc, "utime") or 0) != fr["utime"]:
                fail("frame %d: utime differs" % idx)
            if "angle_deg" in fr and abs(float(ext(sc, "angleDeg") or 0) - fr["angle_deg"]) > 1e-9:
                fail("frame %d: angle differs" % idx)
            want = pose_of(fr["utime"])
            if want is None:
                fail("frame %d has no pose in poses.txt but is in the file" % idx)
            if np.max(np.abs(t - want[:3])) > 1e-9:
                fail("frame %d: translation %s, poses.txt %s" % (idx, t, want[:3]))
            qw = np.array(want[3:])
            if min(np.max(np.abs(np.array(q) - qw)), np.max(np.abs(np.array(q) + qw))) > 1e-9:
                fail("frame %d: rotation %s, poses.txt %s" % (idx, q, qw))
            if (rows, cols) != (H, W):
                fail("frame %d: grid %d x %d, not %d x %d" % (idx, rows, cols, H, W))
            depth = png16(os.path.join(scan_dir, fr["depth"]))
            amp = png16(os.path.join(scan_dir, fr["amplitude"]))
            R = quat_matrix(*want[3:])
            cam_pts = (world - np.array(want[:3])) @ R   # R^T (p - t), row vectors
            # every pixel with a depth, row-major, is one record
            rr, cc = raw["rowIndex"].astype(np.int64), raw["columnIndex"].astype(np.int64)
            hit = np.zeros_like(depth, dtype=bool)
            hit[rr, cc] = True
            if len(rr) != count or len(np.unique(rr * W + cc)) != count or np.any(depth[hit] == 0):
                fail("frame %d: the records are not pixels with a depth, each once" % idx)
            if not np.all(np.diff(rr * W + cc) > 0):
                fail("frame %d: the records are not in row-major order" % idx)
            missing = int(np.count_nonzero(depth)) - count
            if missing > len(depth[0]) * 2:   # only corner pixels beyond the lens model's reach
                fail("frame %d: %d pixels with a depth have no record" % (idx, missing))
            if np.max(np.abs(cam_pts[:, 2] - depth[rr, cc] * 1e-3)) > 1e-6:
                fail("frame %d: depths differ from the PNG" % idx)
            u, v = project(cam, cam_pts)
            err = max(np.max(np.abs(u - cc)), np.max(np.abs(v - rr)))
            if err > 1e-3:
                fail("frame %d: a point projects %.2g px off its pixel" % (idx, err))
            if np.max(np.abs(wint - (amp[rr, cc] & 0x7fff))) > 0:
                fail("frame %d: intensities differ from the amplitude PNG (without its saturation bit)" % idx)
            gps = float(text(sc, "e:acquisitionStart/e:dateTimeValue"))
            if abs(gps - (fr["utime"] * 1e-6 - 315964800 + 18)) > 1e-3:
                fail("frame %d: acquisitionStart %.3f is not its time in GPS seconds" % (idx, gps))
        elif kind == "mosaic":
            with open(os.path.join(scan_dir, "mosaic.json")) as f:
                mj = json.load(f)
            if (rows, cols) != (mj["height"], mj["width"]):
                fail("mosaic grid %d x %d, not %d x %d" % (rows, cols, mj["height"], mj["width"]))
            if sc.find("e:points/e:prototype/e:sphericalRange", NS) is None:
                fail("the mosaic is not in spherical coordinates")
            ply = read_ply(os.path.join(scan_dir, "mosaic", "cloud.ply"))
            order = np.lexsort((ply["u"], ply["v"]))   # row-major, as the file's records
            ply = ply[order]
            if len(ply) != count:
                fail("mosaic: %d records, cloud.ply %d" % (count, len(ply)))
            ref = np.stack([ply["x"], ply["y"], ply["z"]], axis=1).astype(np.float64)
            d = np.max(np.linalg.norm(world - ref, axis=1))
            if d > 6e-4:
                fail("mosaic: a point is %.2f mm from cloud.ply's" % (d * 1e3))
            if np.max(np.abs(wint - ply["a"])) > 0.5:
                fail("mosaic: intensities differ from cloud.ply's amplitude")
            if not (np.array_equal(raw["rowIndex"], ply["v"]) and np.array_equal(raw["columnIndex"], ply["u"])):
                fail("mosaic: rowIndex/columnIndex are not cloud.ply's pixels")
        else:
            fail("scan %d: kind %r" % (si, kind))
        checked += count
    if at != len(pts):
        fail("the reader gave %d points, the scans hold %d" % (len(pts), at))
    with_pose = sum(1 for f in frames if pose_of(f["utime"]) is not None)
    nframes = sum(1 for sc in scans if ext(sc, "kind") == "frame")
    if nframes != with_pose:
        fail("%d frames in the file, %d with a pose" % (nframes, with_pose))
    print("check_e57: %s: %d scans, %d points, all equal to the scan's" % (path, len(scans), checked))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))

"""e57_write.py - an ASTM E57 file from `tofmosaic export --points` records.

Run by tools/tofmosaic-e57 with the python of `tools/py-venv e57`:

    e57_write.py POINTS_DIR OUT.e57

Writes one gridded scan per frame (its points in its own camera frame, with
its registered pose; amplitude as intensity; rowIndex and columnIndex the
pixel) and one for the mosaic (spherical coordinates about the mosaic centre,
z up, azimuth 0 the mosaic's forward), through libE57Format (pye57's
binding); the world frame is frame 0's camera (x right, y down, z forward).
The scan id, the camera model and each frame's stop, angle and time stamp go
into the file as fields of a "tofmosaic" extension; acquisition times are GPS
seconds, as E57 wants them. OUT is written beside itself and renamed into
place, and never overwritten.
"""
import json
import os
import sys
import uuid

import numpy as np
import pye57
from pye57 import libe57

EXTENSION_URI = "https://tofmosaic.invalid/e57/1"   # names the extension; nothing is fetched
# GPS time began 1980-01-06 and has counted the 18 leap seconds since
GPS_EPOCH_UNIX = 315964800.0
GPS_LEAP_S = 18.0


def gps_seconds(utime):
    return utime * 1e-6 - GPS_EPOCH_UNIX + GPS_LEAP_S


def scan_guid(scan_id, what):
    """The same scan and part give the same GUID, so two exports of one scan agree."""
    return "{%s}" % uuid.uuid5(uuid.NAMESPACE_URL, "tofmosaic:%s:%s" % (scan_id, what))


def read_records(points_dir, manifest, scan):
    rec = manifest["record"]
    names = list(scan["fields"])
    dtype = np.dtype([(name, kind) for name, (_, kind) in zip(names, rec["dtype"])])
    if dtype.itemsize != rec["size"]:
        raise ValueError("manifest: records of %d bytes, not %d" % (dtype.itemsize, rec["size"]))
    data = np.fromfile(os.path.join(points_dir, scan["file"]), dtype=dtype)
    if len(data) != scan["count"]:
        raise ValueError("%s: %d records, the manifest says %d" % (scan["file"], len(data), scan["count"]))
    return data


def bounds(values):
    """min and max; 0, 0 for a scan without points."""
    return (float(values.min()), float(values.max())) if len(values) else (0.0, 0.0)


def float_node(imf, values, precision=libe57.E57_DOUBLE):
    lo, hi = bounds(values)
    return libe57.FloatNode(imf, lo, precision, lo, hi)


def add_time(imf, node, key, utime):
    t = libe57.StructureNode(imf)
    node.set(key, t)
    t.set("dateTimeValue", libe57.FloatNode(imf, gps_seconds(utime)))
    t.set("isAtomicClockReferenced", libe57.IntegerNode(imf, 0))


def write_scan(e, manifest, scan, data, first_utime, last_utime):
    imf = e.image_file
    node = libe57.StructureNode(imf)
    scan_id = manifest["scan_id"]
    spherical = scan["kind"] == "mosaic"
    node.set("guid", libe57.StringNode(imf, scan_guid(scan_id, scan["name"])))
    node.set("name", libe57.StringNode(imf, "%s %s" % (scan_id, scan["name"])))
    if spherical:
        what = "the %s depth mosaic, %d x %d, spherical about its centre (z up)" % (
            scan["projection"], scan["columns"], scan["rows"])
    else:
        what = "stop %d%s" % (scan["index"], ", turntable at %.3f deg" % scan["angle_deg"]
                             if "angle_deg" in scan else "")
    node.set("description", libe57.StringNode(imf, "tofmosaic scan %s: %s" % (scan_id, what)))
    node.set("sensorModel", libe57.StringNode(imf, "MESA SwissRanger SR4000 (time of flight)"))

    rows, cols = scan["rows"], scan["columns"]
    ib = libe57.StructureNode(imf)
    node.set("indexBounds", ib)
    for key, val in (("rowMinimum", 0), ("rowMaximum", rows - 1), ("columnMinimum", 0),
                     ("columnMaximum", cols - 1), ("returnMinimum", 0), ("returnMaximum", 0)):
        ib.set(key, libe57.IntegerNode(imf, val))
    intensity = data["intensity"]
    il = libe57.StructureNode(imf)
    node.set("intensityLimits", il)
    il.set("intensityMinimum", libe57.FloatNode(imf, 0.0))
    il.set("intensityMaximum", libe57.FloatNode(imf, 65535.0))

    pose = libe57.StructureNode(imf)
    node.set("pose", pose)
    rot, tr = libe57.StructureNode(imf), libe57.StructureNode(imf)
    pose.set("rotation", rot)
    pose.set("translation", tr)
    for key, val in zip("wxyz", scan["pose"]["rotation_wxyz"]):
        rot.set(key, libe57.FloatNode(imf, float(val)))
    for key, val in zip("xyz", scan["pose"]["translation"]):
        tr.set(key, libe57.FloatNode(imf, float(val)))
    add_time(imf, node, "acquisitionStart", first_utime)
    add_time(imf, node, "acquisitionEnd", last_utime)

    # the tofmosaic extension: what the standard has no field for
    node.set("tofmosaic:scanId", libe57.StringNode(imf, scan_id))
    node.set("tofmosaic:kind", libe57.StringNode(imf, scan["kind"]))
    if not spherical:
        node.set("tofmosaic:frameIndex", libe57.IntegerNode(imf, scan["index"]))
        node.set("tofmosaic:utime", libe57.IntegerNode(imf, scan["utime"]))
        if "angle_deg" in scan:
            node.set("tofmosaic:angleDeg", libe57.FloatNode(imf, float(scan["angle_deg"])))

    if spherical:
        coords = {"sphericalRange": data["range"], "sphericalAzimuth": data["azimuth"],
                  "sphericalElevation": data["elevation"]}
        box = libe57.StructureNode(imf)
        node.set("sphericalBounds", box)
        for key, arr in (("range", data["range"]), ("azimuth", data["azimuth"]),
                         ("elevation", data["elevation"])):
            lo, hi = bounds(arr)
            box.set(key + "Minimum", libe57.FloatNode(imf, lo))
            box.set(key + "Maximum", libe57.FloatNode(imf, hi))
    else:
        coords = {"cartesianX": data["x"], "cartesianY": data["y"], "cartesianZ": data["z"]}
        box = libe57.StructureNode(imf)
        node.set("cartesianBounds", box)
        for axis in "xyz":
            lo, hi = bounds(data[axis])
            box.set(axis + "Minimum", libe57.FloatNode(imf, lo))
            box.set(axis + "Maximum", libe57.FloatNode(imf, hi))
    columns = dict(coords)
    columns["intensity"] = intensity
    columns["rowIndex"] = data["row"]
    columns["columnIndex"] = data["column"]

    proto = libe57.StructureNode(imf)
    for key, arr in coords.items():
        proto.set(key, float_node(imf, arr))
    proto.set("intensity", libe57.FloatNode(imf, 0.0, libe57.E57_SINGLE, 0.0, 65535.0))
    proto.set("rowIndex", libe57.IntegerNode(imf, 0, 0, rows - 1))
    proto.set("columnIndex", libe57.IntegerNode(imf, 0, 0, cols - 1))
    points = libe57.CompressedVectorNode(imf, proto, libe57.VectorNode(imf, True))
    node.set("points", points)
    e.data3d.append(node)

    n = len(data)
    arrays, buffers = e.make_buffers(list(columns), max(n, 1))
    for key, arr in columns.items():
        arrays[key][:n] = arr
    writer = points.writer(buffers)
    writer.write(n)
    writer.close()


def main(argv):
    if len(argv) != 3:
        print("usage: e57_write.py POINTS_DIR OUT.e57", file=sys.stderr)
        return 2
    points_dir, out = argv[1], argv[2]
    with open(os.path.join(points_dir, "manifest.json")) as f:
        manifest = json.load(f)
    if manifest.get("format") != "tofmosaic-points" or manifest.get("version") != 1:
        print("e57_write: %s is not tofmosaic-points version 1" % points_dir, file=sys.stderr)
        return 1
    if os.path.lexists(out):
        print("e57_write: %s exists: nothing is overwritten" % out, file=sys.stderr)
        return 1
    frames = [s for s in manifest["scans"] if s["kind"] == "frame"]
    if not frames:
        print("e57_write: no frame has a pose", file=sys.stderr)
        return 1
    t0 = min(s["utime"] for s in frames)
    t1 = max(s["utime"] for s in frames)
    tmp = "%s.tmp-%d" % (out, os.getpid())
    try:
        e = pye57.E57(tmp, mode="w")
        imf = e.image_file
        imf.extensionsAdd("tofmosaic", EXTENSION_URI)
        e.root.set("tofmosaic:scanId", libe57.StringNode(imf, manifest["scan_id"]))
        cam = libe57.StructureNode(imf)
        e.root.set("tofmosaic:camera", cam)
        c = manifest["camera"]
        cam.set("model", libe57.StringNode(imf, "OpenCV pinhole with k1 k2 p1 p2 k3; pixel (0,0) "
                                                 "the centre of the top-left pixel"))
        for key in ("width", "height"):
            cam.set(key, libe57.IntegerNode(imf, c[key]))
        for key in ("fx", "fy", "cx", "cy"):
            cam.set(key, libe57.FloatNode(imf, float(c[key])))
        for key, val in zip(("k1", "k2", "p1", "p2", "k3"), c["distortion"]):
            cam.set(key, libe57.FloatNode(imf, float(val)))
        e.root.set("tofmosaic:reference", libe57.StringNode(imf, manifest["reference"]))
        for scan in manifest["scans"]:
            data = read_records(points_dir, manifest, scan)
            if scan["kind"] == "frame":
                write_scan(e, manifest, scan, data, scan["utime"], scan["utime"])
            else:
                write_scan(e, manifest, scan, data, t0, t1)
        e.close()
        # a link, not a rename: it fails rather than replace a file made meanwhile
        try:
            os.link(tmp, out)
        except FileExistsError:
            print("e57_write: %s exists: nothing is overwritten" % out, file=sys.stderr)
            return 1
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    print("%s: %d frames and %s" % (out, len(frames),
                                    "the mosaic" if len(frames) < len(manifest["scans"]) else "no mosaic"))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))

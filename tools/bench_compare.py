#!/usr/bin/env python3
"""bench_compare - our registration against Open3D's on the same pairs.

    tools/bench_compare.py OPEN3D_JSON OURS_JSON...

OURS_JSON are bench_scan --json files, OPEN3D_JSON is bench_open3d.py's.
Scans are matched by directory name. Times compared are per new frame:
ours = vis_view_new of the new frame + vis_register; Open3D = preparing the
new frame (normals, features) + the registration call ("stream_ms"). A
ratio above 1 means we are faster (time) or more accurate (error).
Standard library only, so it runs with the system python3.
"""
import json
import os
import statistics
import sys


def main(argv):
    if len(argv) < 3:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    o3d = json.load(open(argv[1]))
    theirs = {s["name"]: s for s in o3d["scans"]}
    print(f"side by side with Open3D {o3d.get('open3d', '?')} on the same pairs, one core "
          "(median over the pairs; time ratio = Open3D / ours; error ratio = Open3D / ours)")
    print(f"{'scan':<14} {'method':<12} {'ms':>8} {'rot med°':>9} {'rot max°':>9} "
          f"{'mm med':>7} {'mm max':>7} {'fail':>5}   {'x faster':>8} {'x rot':>6} {'x mm':>6}")
    worst_speed = None
    for path in argv[2:]:
        ours = json.load(open(path))
        name = os.path.basename(os.path.normpath(ours["scan"]))
        pairs = ours["pairs"]
        if not pairs:
            continue
        ms = statistics.median(p["pair_ms"] for p in pairs)
        rot = [p["rot_err_deg"] for p in pairs]
        mm = [p["trans_err_mm"] for p in pairs]
        fails = sum(1 for p in pairs if p["rot_err_deg"] > 1 or p["trans_err_mm"] > 50)
        rmed, mmed = statistics.median(rot), statistics.median(mm)
        print(f"{name:<14} {'tofmosaic':<12} {ms:8.2f} {rmed:9.4f} {max(rot):9.4f} "
              f"{mmed:7.2f} {max(mm):7.2f} {fails:5d}")
        sc = theirs.get(name)
        if not sc:
            print(f"{'':<14} (no Open3D run for this scan)")
            continue
        for method in sc["pairs"][0]["methods"] if sc["pairs"] else []:
            r = [p["methods"][method] for p in sc["pairs"]]
            oms = statistics.median(x["stream_ms"] for x in r)
            orot = [x["rot_err_deg"] for x in r]
            omm = [x["trans_err_mm"] for x in r]
            ofail = sum(1 for x in r if x["failed"])
            speed = oms / ms if ms > 0 else float("inf")
            worst_speed = speed if worst_speed is None else min(worst_speed, speed)
            print(f"{'':<14} {method:<12} {oms:8.1f} {statistics.median(orot):9.4f} {max(orot):9.4f} "
                  f"{statistics.median(omm):7.2f} {max(omm):7.2f} {ofail:5d}   {speed:8.1f} "
                  f"{statistics.median(orot) / max(rmed, 1e-9):6.2f} {statistics.median(omm) / max(mmed, 1e-9):6.2f}")
    if worst_speed is not None:
        print(f"target: >= 10x faster at equal or better error; slowest ratio seen {worst_speed:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))

#!/bin/bash
# tofmosaic export --points: a simulated scan's frames and mosaic as records
# and a manifest, checked against the scan with Python's standard library
# (struct, json, zlib: the depth PNGs decoded here, not by our reader); then
# what must be refused: an existing OUT_DIR (nothing overwritten), a scan
# with no poses, a damaged scan.json, bad usage.
. "$(dirname "$0")/lib.bash"

make_config "$T/demo.conf" lcm.url=memq:// sim_turntable.time_scale=1000 store.fsync=false
dir=$("$DAEMON" --config "$T/demo.conf" --scan-once 2>"$T/daemon.log") || { cat "$T/daemon.log"; fail "scan failed"; }
ok "scan $dir"

out=$("$CLI" export --points "$dir" "$T/pts" 2>"$T/err") || { cat "$T/err"; fail "export --points"; }
echo "$out" | grep -q "9 scans" || fail "export said: $out"
python3 - "$dir" "$T/pts" <<'PY' || fail "the records do not match the scan"
import json, struct, sys, math
sys.path.insert(0, "tests/system")
from png_gray16 import samples as png16
scan_dir, pts = sys.argv[1], sys.argv[2]
m = json.load(open(pts + "/manifest.json"))
scan = json.load(open(scan_dir + "/scan.json"))
assert m["format"] == "tofmosaic-points" and m["version"] == 1
assert m["scan_id"] == scan_dir.rstrip("/").split("/")[-1]
assert m["record"]["size"] == 40 and [t for _, t in m["record"]["dtype"]] == ["<f8"] * 4 + ["<i4"] * 2
poses = {}
for line in open(scan_dir + "/poses.txt"):
    if line.strip() and not line.startswith("#"):
        v = [float(t) for t in line.split()]
        poses[round(v[0] * 1e6)] = v[1:]

frames = {f["index"]: f for f in scan["frames"]}
saturated = 0
kinds = [s["kind"] for s in m["scans"]]
assert kinds == ["frame"] * len(frames) + ["mosaic"], kinds
for s in m["scans"]:
    data = open(pts + "/" + s["file"], "rb").read()
    assert len(data) == 40 * s["count"], s["file"]
    recs = list(struct.iter_unpack("<4d2i", data))
    keys = [(r[4], r[5]) for r in recs]
    assert keys == sorted(keys) and len(set(keys)) == len(keys), "not row-major, or a pixel twice"
    assert all(0 <= r < s["rows"] and 0 <= c < s["columns"] for r, c in keys)
    if s["kind"] == "frame":
        fr = frames[s["index"]]
        assert s["utime"] == fr["utime"] and s["rows"] == 144 and s["columns"] == 176
        want = poses[fr["utime"]]
        assert max(abs(a - b) for a, b in zip(s["pose"]["translation"], want[:3])) < 1e-12
        qx, qy, qz, qw = want[3:]
        # tum_read renormalises the quaternion: within 1e-8 of the file's 9 decimals
        assert max(abs(a - b) for a, b in zip(s["pose"]["rotation_wxyz"], (qw, qx, qy, qz))) < 1e-8
        depth = png16(scan_dir + "/" + fr["depth"])
        amp = png16(scan_dir + "/" + fr["amplitude"])
        with_depth = [(v, u) for v in range(144) for u in range(176) if depth[v][u]]
        assert len(keys) + s["no_ray"] == len(with_depth) and set(keys) <= set(with_depth), \
            "%d records (and %d without a ray) for %d pixels with a depth" % (len(keys), s["no_ray"], len(with_depth))
        saturated += sum(1 for v, u in keys if amp[v][u] & 0x8000)
        for x, y, z, a, v, u in recs:
            assert abs(z - depth[v][u] * 1e-3) < 1e-12 and a == amp[v][u] & 0x7fff   # no saturation flag
            # the barrel: rays spread wider than the pinhole's at the corners, never narrower
            assert (x / z) * (u - 89.5) >= 0 and (y / z) * (v - 71.5) >= 0
    else:
        mj = json.load(open(scan_dir + "/mosaic.json"))
        assert s["rows"] == mj["height"] and s["columns"] == mj["width"]
        depth = png16(scan_dir + "/mosaic/depth.png")
        assert keys == [(v, u) for v in range(mj["height"]) for u in range(mj["width"]) if depth[v][u]]
        for rng, az, el, a, v, u in recs:
            assert abs(rng - depth[v][u] * 1e-3) < 1e-9, (rng, depth[v][u])
            assert -math.pi <= az <= math.pi and -math.pi / 2 <= el <= math.pi / 2
print("records: %d scans, %d points, %d of them from saturated pixels" % (
    len(m["scans"]), sum(s["count"] for s in m["scans"]), saturated))
PY
ok "the records equal the frames' depths and amplitudes, row-major, with poses.txt's poses; the mosaic's ranges"

# a saturated pixel (bit 15 of the amplitude, as the SR4000 flags it): its
# intensity is the amplitude without the flag
cp -r "$dir" "$T/sat"
python3 - "$T/sat/frames/0000_amplitude.png" <<'PY' || fail "could not flag a pixel"
import sys
sys.path.insert(0, "tests/system")
import png_gray16
rows = png_gray16.read(sys.argv[1])
rows[72][2 * 88] |= 0x80
png_gray16.write(sys.argv[1], rows, sys.argv[1])
PY
"$CLI" export --points "$T/sat" "$T/sat-pts" >/dev/null 2>"$T/err" || { cat "$T/err"; fail "export of the flagged scan"; }
python3 - "$T/pts" "$T/sat-pts" <<'PY' || fail "a saturated pixel's intensity kept its flag"
import struct, sys
rec = lambda d: {(r[4], r[5]): r[3] for r in struct.iter_unpack("<4d2i", open(d + "/frame_0000.bin", "rb").read())}
a, b = rec(sys.argv[1]), rec(sys.argv[2])
assert (72, 88) in a and a == b, "the flagged pixel's intensity changed"
PY
ok "a saturated pixel's intensity is its amplitude without the flag"

# refused, and nothing lost
before=$(cksum "$T/pts/manifest.json")
! "$CLI" export --points "$dir" "$T/pts" 2>"$T/err" || fail "an existing OUT_DIR was accepted"
grep -q "must not exist" "$T/err" || fail "existing OUT_DIR: $(cat "$T/err")"
[ "$(cksum "$T/pts/manifest.json")" = "$before" ] || fail "the existing OUT_DIR was changed"
ok "an existing OUT_DIR: $(cat "$T/err")"

mkdir "$T/raw" && cp -r "$dir/scan.json" "$dir/frames" "$T/raw/"
! "$CLI" export --points "$T/raw" "$T/raw-pts" 2>"$T/err" || fail "a scan with no poses was exported"
grep -q "poses.txt" "$T/err" && [ ! -e "$T/raw-pts" ] || fail "no poses: $(cat "$T/err")"
ok "no poses: $(cat "$T/err")"

printf '{"format": "tofmosaic-scan", "version": 1, "camera": 5}' >"$T/raw/scan.json"
! "$CLI" export --points "$T/raw" "$T/raw-pts" 2>"$T/err" || fail "a damaged scan.json was accepted"
grep -q "scan.json" "$T/err" && [ ! -e "$T/raw-pts" ] || fail "damaged scan.json: $(cat "$T/err")"
ok "damaged scan.json: $(cat "$T/err")"

rc=0; "$CLI" export "$dir" "$T/x" >/dev/null 2>&1 || rc=$?
[ $rc -eq 2 ] && [ ! -e "$T/x" ] || fail "export without --points gave exit $rc, not 2"
rc=0; "$CLI" export --points "$dir" 2>/dev/null || rc=$?
[ $rc -eq 2 ] || fail "a missing OUT_DIR gave exit $rc, not 2"
"$CLI" export --help | grep -q "export --points SCAN_DIR OUT_DIR" || fail "--help"
ok "usage errors exit 2"

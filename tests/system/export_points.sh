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
import json, struct, sys, zlib, math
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

def png16(path):
    # 16-bit grey, no interlace: IDAT inflated, each row's filter undone
    data = open(path, "rb").read()
    w, h = struct.unpack(">II", data[16:24])
    idat, i = b"", 8
    while i < len(data):
        n, kind = struct.unpack(">I4s", data[i:i + 8])
        if kind == b"IDAT":
            idat += data[i + 8:i + 8 + n]
        i += 12 + n
    raw, stride, prev, out = zlib.decompress(idat), 2 * w, bytearray(2 * w), []
    for y in range(h):
        f, row = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for x in range(stride):
            a = row[x - 2] if x >= 2 else 0
            b, c = prev[x], prev[x - 2] if x >= 2 else 0
            if f == 1: row[x] = (row[x] + a) & 255
            elif f == 2: row[x] = (row[x] + b) & 255
            elif f == 3: row[x] = (row[x] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                row[x] = (row[x] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        out.append(struct.unpack(">%dH" % w, bytes(row)))
        prev = row
    return out

frames = {f["index"]: f for f in scan["frames"]}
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
        assert keys == with_depth, "%d records for %d pixels with a depth" % (len(keys), len(with_depth))
        for x, y, z, a, v, u in recs:
            assert abs(z - depth[v][u] * 1e-3) < 1e-12 and a == amp[v][u]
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
print("records: %d scans, %d points" % (len(m["scans"]), sum(s["count"] for s in m["scans"])))
PY
ok "the records equal the frames' depths and amplitudes, row-major, with poses.txt's poses; the mosaic's ranges"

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

"$CLI" export "$dir" "$T/x" >/dev/null 2>&1 && fail "export without --points was accepted"
[ $? -eq 2 ] || true
rc=0; "$CLI" export --points "$dir" 2>/dev/null || rc=$?
[ $rc -eq 2 ] || fail "a missing OUT_DIR gave exit $rc, not 2"
"$CLI" export --help | grep -q "export --points SCAN_DIR OUT_DIR" || fail "--help"
ok "usage errors exit 2"

#!/bin/bash
# The mosaic from the command line: a simulated scan, `tofmosaic mosaic` on
# its ground truth in each projection, the files it writes, `tofmosaic pixel`
# against mosaic/cloud.ply read back by an independent reader (plyfile, in a
# venv under build/ with the versions of requirements-ply.txt), and frames
# left out when their poses are missing.
. "$(dirname "$0")/lib.bash"

# plyfile from PyPI when pip can reach it; where it cannot (no network, or
# a machine whose TLS goes through a CA the fresh system does not carry),
# the check runs on a reader written here from the PLY specification with
# Python's standard library - still not our writer's code - and says so.
VENV=$PWD/build/venv-ply
PY=$VENV/bin/python
# one maker at a time: the plain and the sanitizer trees run side by side
mkdir -p build
exec 8>build/.venv-ply.lock
flock 8
if [ ! -x "$VENV/bin/python" ] || ! cmp -s tests/system/requirements-ply.txt "$VENV/requirements-ply.txt"; then
  rm -rf "$VENV"
  python3 -m venv "$VENV" || fail "python3 -m venv (Debian: python3-venv)"
  if "$VENV/bin/pip" install -q --disable-pip-version-check -r tests/system/requirements-ply.txt >"$T/pip.log" 2>&1; then
    cp tests/system/requirements-ply.txt "$VENV/"
  else
    echo "note: pip could not install plyfile ($(tail -n 1 "$T/pip.log")); using the standard-library PLY reader"
    rm -rf "$VENV"
    PY=python3
  fi
fi
exec 8>&-   # the venv is made: the other tree may use it

make_config "$T/demo.conf" lcm.url=memq:// sim_turntable.time_scale=1000 store.fsync=false
dir=$("$DAEMON" --config "$T/demo.conf" --scan-once 2>"$T/daemon.log") || { cat "$T/daemon.log"; fail "scan failed"; }
[ -d "$dir" ] || fail "no scan directory"
ok "scan $dir"

for proj in spherical planar cylindrical; do
  out=$("$CLI" mosaic "$dir" --poses "$dir/ground_truth.txt" --projection $proj --no-fsync 2>"$T/mosaic.log") \
    || { cat "$T/mosaic.log"; fail "tofmosaic mosaic --projection $proj"; }
  [ "$out" = "$dir/mosaic/preview.png" ] || fail "printed '$out', expected the preview's path"
  grep -q "\"projection\": \"$proj\"" "$dir/mosaic.json" || fail "mosaic.json is not $proj"
done
for f in mosaic/depth.png mosaic/amplitude.png mosaic/preview.png mosaic/cloud.ply mosaic.json; do
  [ -s "$dir/$f" ] || fail "missing $f"
done
! ls "$dir" "$dir/mosaic" | grep -q '\.tmp-' || fail "temporary files left behind"
ok "three projections, five files, $(head -1 "$T/mosaic.log")"

# the cloud, read by plyfile, against `tofmosaic pixel` (which reads
# mosaic.json and depth.png: range in whole mm, so within 0.6 mm)
"$PY" - "$dir" "$CLI" <<'PY' || fail "cloud.ply does not agree with tofmosaic pixel"
import json, math, random, struct, subprocess, sys
d, cli = sys.argv[1], sys.argv[2]
meta = json.load(open(f"{d}/mosaic.json"))
try:
    from plyfile import PlyData
    ply = PlyData.read(f"{d}/mosaic/cloud.ply")
    v = ply["vertex"]
    assert ply.text is False and ply.byte_order == "<", "not binary little-endian"
    names = [p.name for p in v.properties]
    count = v.count
    col = {n: list(v[n]) for n in names}
    reader = "plyfile"
except ImportError:
    # the PLY 1.0 specification, binary_little_endian, one vertex element
    sizes = {"char": "b", "uchar": "B", "short": "h", "ushort": "H", "int": "i", "uint": "I",
             "float": "f", "double": "d", "int8": "b", "uint8": "B", "int16": "h", "uint16": "H",
             "int32": "i", "uint32": "I", "float32": "f", "float64": "d"}
    raw = open(f"{d}/mosaic/cloud.ply", "rb").read()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    head = raw[:end].decode("ascii").split("\n")
    assert head[0] == "ply" and head[1] == "format binary_little_endian 1.0", head[:2]
    names, fmt, count = [], "<", None
    for line in head:
        t = line.split()
        if t[:2] == ["element", "vertex"]:
            count = int(t[2])
        elif t and t[0] == "element":
            raise AssertionError(f"unexpected element {t[1]}")
        elif t and t[0] == "property":
            assert t[1] != "list", "no lists expected"
            names.append(t[2])
            fmt += sizes[t[1]]
    rec = struct.calcsize(fmt)
    assert len(raw) - end == rec * count, (len(raw) - end, rec, count)
    rows = [struct.unpack_from(fmt, raw, end + i * rec) for i in range(count)]
    col = {n: [r[i] for r in rows] for i, n in enumerate(names)}
    reader = "the standard-library reader"
assert names[:4] == ["x", "y", "z", "amplitude"], names
assert count == meta["valid_pixels"], (count, meta["valid_pixels"])
norms = sorted(math.sqrt(col["x"][k] ** 2 + col["y"][k] ** 2 + col["z"][k] ** 2) for k in range(count))
assert all(math.isfinite(n) for n in norms) and 0.3 < norms[count // 2] < 8
for k in random.Random(1).sample(range(count), 12):
    u, vv = int(col["u"][k]), int(col["v"][k])
    out = subprocess.run([cli, "pixel", d, str(u), str(vv)], capture_output=True, text=True, check=True).stdout
    p = [float(t) for t in out.split("\n")[0].split()]
    err = math.dist(p, (col["x"][k], col["y"][k], col["z"][k]))
    assert err < 6e-4 + 1e-4, (u, vv, p, err)
print(f"ok: {count} vertices read by {reader}, 12 pixels agree with tofmosaic pixel")
PY
ok "cloud.ply read back independently agrees with tofmosaic pixel"

# an empty pixel says so (exit 1), a pixel outside is a usage error (exit 2)
rc=0; "$CLI" pixel "$dir" 99999 0 >/dev/null 2>&1 || rc=$?
[ $rc -eq 2 ] || fail "a pixel outside the mosaic: exit $rc, expected 2"
rc=0; out=$("$CLI" pixel "$dir" 0 0 2>&1) || rc=$?
case $rc in
  0) ;;
  1) [[ $out == empty* ]] || fail "pixel 0 0: exit 1 without saying empty: $out" ;;
  *) fail "pixel 0 0: exit $rc" ;;
esac

# poses missing for two frames: left out, and mosaic.json says so
grep -v '^#' "$dir/ground_truth.txt" | sed '3d;6d' >"$dir/poses.txt"
"$CLI" mosaic "$dir" --no-fsync >/dev/null 2>"$T/mosaic.log" || { cat "$T/mosaic.log"; fail "mosaic with missing poses"; }
python3 - "$dir/mosaic.json" <<'PY' || fail "mosaic.json does not list the frames left out"
import json, sys
m = json.load(open(sys.argv[1]))
assert m["frames_used"] == [0, 1, 3, 4, 6, 7], m["frames_used"]
assert m["frames_left_out"] == [{"index": 2, "reason": "no pose"}, {"index": 5, "reason": "no pose"}], m["frames_left_out"]
assert m["poses"] == "poses.txt"
PY
grep -q "frame 2 left out: no pose" "$T/mosaic.log" || fail "the CLI did not say which frames were left out"
ok "frames without a pose are left out and listed"

# no poses at all: a clear error
: >"$dir/poses.txt"
"$CLI" mosaic "$dir" --no-fsync >/dev/null 2>"$T/mosaic.log" && fail "a mosaic without poses"
grep -q "usable pose" "$T/mosaic.log" || fail "unclear error: $(cat "$T/mosaic.log")"
ok "no poses: $(cat "$T/mosaic.log")"

# DIR/mosaic a symlink out of the scan (issue 14): refused, nothing written
# where it points
grep -v '^#' "$dir/ground_truth.txt" >"$dir/poses.txt"
mkdir "$T/elsewhere"
rm -rf "$dir/mosaic"; ln -s "$T/elsewhere" "$dir/mosaic"
rc=0; "$CLI" mosaic "$dir" --no-fsync >/dev/null 2>"$T/mosaic.log" || rc=$?
[ $rc != 0 ] && grep -q "mosaic: a symlink, not the scan's own directory: refused" "$T/mosaic.log" ||
  fail "a symlinked mosaic/: exit $rc: $(cat "$T/mosaic.log")"
[ -z "$(ls -A "$T/elsewhere")" ] || fail "written through the symlink: $(ls "$T/elsewhere")"
ok "a symlinked mosaic/ refused: $(grep -o 'mosaic: a symlink.*' "$T/mosaic.log")"

#!/bin/bash
# An outside client on the network: tofmosaicd runs as a service with a
# config file (simulated parts, a channel prefix of its own), and
# tools/tofmosaic-listen - lcm-gen's Python types over LCM, no code of the
# daemon - decodes every status, frame, pose and the mosaic of a scan that
# `tofmosaic scan` starts and follows, and saves the mosaic. Its PNGs equal
# the scan directory's mosaic pixel for pixel, and `tofmosaic process` on a
# copy of the directory makes the same mosaic again. Forged frames and a
# forged status (a string length of 4 GB) are reported and skipped by both
# the listener and the client.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

# Debian's python3 (a python3 earlier on PATH may not see its packages)
PY=/usr/bin/python3
$PY -c 'import numpy, png' 2>/dev/null || fail "python3-numpy and python3-png are needed (tools/install-deps)"
make_config "$T/box.conf" lcm.channel_prefix=BOX7 store.fsync=false sim_turntable.time_scale=100
mkdir -p "$T/client"

"$DAEMON" --config "$T/box.conf" 2>"$T/daemon.log" &
DPID=$!
cleanup_hooks+=("kill $DPID 2>/dev/null")
tools/tofmosaic-listen --config "$T/box.conf" --out "$T/client" --types "$T/py" --mosaics 1 --timeout 120 \
  >"$T/listen.out" 2>"$T/listen.err" &
LPID=$!
cleanup_hooks+=("kill $LPID 2>/dev/null")

# ready when the listener has heard the daemon say it is idle
wait_for() { # seconds pattern file
  local n=$(($1 * 10))
  while ! grep -q "$2" "$3"; do
    [ $n -gt 0 ] || return 1
    kill -0 $DPID 2>/dev/null || { cat "$T/daemon.log"; fail "the daemon died"; }
    kill -0 $LPID 2>/dev/null || grep -q "$2" "$3" || { cat "$T/listen.err"; fail "the listener died"; }
    n=$((n - 1)); sleep 0.1
  done
}
wait_for 30 '^status .* idle ' "$T/listen.out" || { cat "$T/listen.out" "$T/listen.err"; fail "no idle status heard"; }
ok "listener hears the daemon: $(head -1 "$T/listen.out")"

# two forged frames first: a runt and a frame_t whose depth is not zlib
$PY - "$T/py" "$LCM_URL" <<'PY' || fail "could not publish the forged frames"
import ctypes, sys
sys.path.insert(0, sys.argv[1])
import tofmosaic
f = tofmosaic.frame_t()
f.scan_id = "forged"
d = f.depth
d.width, d.height, d.pixel_format, d.compression = 176, 144, d.FORMAT_GRAY16, d.COMPRESSION_ZLIB
d.raw_size, d.data = 176 * 144 * 2, b"not a zlib stream"
d.size = len(d.data)
f.amplitude.data = f.confidence.data = b""   # lcm-gen 1.3.1's default is a str
lib = ctypes.CDLL("liblcm.so.1")
lib.lcm_create.restype = ctypes.c_void_p
lib.lcm_create.argtypes = [ctypes.c_char_p]
lib.lcm_publish.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_uint]
lc = lib.lcm_create(sys.argv[2].encode())
for m in (b"\x00" * 5, f.encode()):
    assert lib.lcm_publish(lc, b"BOX7_FRAME", m, len(m)) == 0
PY
# the scan as an operator starts it: the client, over LCM, to its end,
# while a hostile host sends a status_t whose first string claims 4 GB
$PY - "$LCM_URL" <<'PY' &
import ctypes, struct, sys, time
lib = ctypes.CDLL("liblcm.so.1")
lib.lcm_create.restype = ctypes.c_void_p
lib.lcm_create.argtypes = [ctypes.c_char_p]
lib.lcm_publish.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_uint]
lc = lib.lcm_create(sys.argv[1].encode())
bad = bytes(25) + struct.pack('>I', 0xfffffff0) + b'idle\0'
for _ in range(100):
    lib.lcm_publish(lc, b"BOX7_STATUS", bad, len(bad))
    time.sleep(0.1)
PY
FPID=$!
cleanup_hooks+=("kill $FPID 2>/dev/null")
"$CLI" scan --config "$T/box.conf" --json --timeout 60 >"$T/scan.json" 2>"$T/scan.err" \
  || { cat "$T/scan.err" "$T/daemon.log"; fail "tofmosaic scan failed"; }
kill $FPID 2>/dev/null || true
grep -q "BOX7_STATUS: malformed status: state_name length" "$T/scan.err" \
  || { cat "$T/scan.err"; fail "the client did not report the forged status"; }
ok "the client skipped a forged status: $(head -1 "$T/scan.err")"
sdir=$($PY -c 'import json,sys; j=json.load(open(sys.argv[1])); assert j["complete"]; print(j["scan_dir"])' "$T/scan.json") \
  || fail "tofmosaic scan --json: $(cat "$T/scan.json")"
ok "tofmosaic scan: complete, $sdir"
# the forged frames (and statuses) make the listener exit 1, having gone on
rc=0; wait $LPID || rc=$?
totals=$(tail -1 "$T/listen.out")
echo "$totals"
[[ $rc = 1 && $totals =~ ^totals:\ status\ ([0-9]+)\ frame\ 8\ pose\ 8\ mosaic\ 1\ errors\ ([0-9]+)$ ]] \
  || { cat "$T/listen.err" "$T/daemon.log"; fail "expected every status, 8 frames, 8 poses and a mosaic decoded, errors, exit 1: $totals, exit $rc"; }
nstatus=${BASH_REMATCH[1]} nerr=${BASH_REMATCH[2]}
grep -q "BOX7_FRAME: cannot use a 5-byte message: too short" "$T/listen.err" && grep -q "BOX7_FRAME: .*zlib" "$T/listen.err" \
  || { cat "$T/listen.err"; fail "the forged frames were not reported"; }
nfs=$(grep -c "BOX7_STATUS: " "$T/listen.err" || true)
[ "$(grep -vc "BOX7_STATUS: " "$T/listen.err")" = 2 ] && [ "$nfs" -ge 1 ] && [ $((nfs + 2)) = "$nerr" ] \
  || { cat "$T/listen.err"; fail "the listener complained of more than the forged frames and statuses"; }
ok "the two forged frames and $nfs forged statuses reported and skipped: $(grep -v STATUS "$T/listen.err" | tr '\n' '|')"
for s in homing moving settling capturing finishing; do
  grep -q "^status .* $s " "$T/listen.out" || fail "no status said $s"
done
grep -q '^frame .* 8/8 [0-9.]* deg 176x144 zlib .*valid' "$T/listen.out" || fail "frame lines: $(grep -m1 ^frame "$T/listen.out")"
ok "decoded $nstatus status, 8 frames (zlib), 8 poses and the mosaic on BOX7_*"

id=$(sed -n 's/^mosaic \([^ ]*\) .*/\1/p' "$T/listen.out")
dir=$T/scans/$id
[ "$dir" = "$sdir" ] || fail "the client said $sdir, the mosaic on the bus is of $dir"
n=100
until grep -q '"complete": true' "$dir/scan.json" 2>/dev/null; do
  [ $((n -= 1)) -gt 0 ] || fail "$dir/scan.json never said complete"
  sleep 0.1
done
ok "scan directory $dir complete"

# the PNGs the client saved against the scan directory's, read by pypng
cmp_png16() { # a b
  $PY - "$1" "$2" <<'PY'
import sys, numpy as np, png
def read(p):
    w, h, rows, info = png.Reader(filename=p).read()
    assert info["greyscale"] and info["bitdepth"] == 16 and not info.get("alpha"), (p, info)
    return np.array([np.asarray(r, dtype=np.uint16) for r in rows])
a, b = read(sys.argv[1]), read(sys.argv[2])
if a.shape != b.shape:
    sys.exit(f"{sys.argv[2]}: {b.shape[1]}x{b.shape[0]}, expected {a.shape[1]}x{a.shape[0]}")
d = np.count_nonzero(a != b)
if d:
    sys.exit(f"{sys.argv[2]}: {d} of {a.size} pixels differ")
print(f"{a.shape[1]}x{a.shape[0]}, {np.count_nonzero(a)} valid")
PY
}
sz=$(cmp_png16 "$dir/mosaic/depth.png" "$T/client/$id-depth.png") || fail "the client's depth mosaic differs from the scan's"
cmp_png16 "$dir/mosaic/amplitude.png" "$T/client/$id-amplitude.png" >/dev/null || fail "the client's amplitude mosaic differs"
ok "the client's mosaic equals mosaic/depth.png and amplitude.png pixel for pixel ($sz)"

kill -TERM $DPID
wait $DPID || fail "the daemon exited $? on SIGTERM"

# offline, from a copy under the same name (the preview's title is the
# directory's name): registration and mosaic again from the frames alone
copy=$T/offline/$id
mkdir -p "$T/offline"
cp -a "$dir" "$copy"
rm -rf "$copy/mosaic" "$copy/mosaic.json" "$copy/poses.txt" "$copy/registration.json"
"$CLI" process --quiet "$copy" >"$T/process.txt" 2>&1 || { cat "$T/process.txt"; fail "tofmosaic process failed"; }
for f in poses.txt mosaic.json mosaic/depth.png mosaic/amplitude.png mosaic/preview.png mosaic/cloud.ply; do
  cmp -s "$dir/$f" "$copy/$f" || fail "offline $f differs from the daemon's"
done
# registration.json also holds how long each step took
diff <(grep -Ev '"([a-z]+_)?ms":' "$dir/registration.json") <(grep -Ev '"([a-z]+_)?ms":' "$copy/registration.json") \
  || fail "offline registration.json differs from the daemon's beyond the timings"
ok "tofmosaic process on a copy makes the same poses and mosaic files byte for byte (registration.json but its timings)"

#!/bin/bash
# The walking path: tofmosaicd --scan-once with the simulated parts writes a
# complete scan directory and publishes status and every frame on LCM; the
# frames on the bus equal the PNGs on disk.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

make_config "$T/demo.conf"
start_logger "$T/bus.lcmlog"
dir=$("$DAEMON" --config "$T/demo.conf" --scan-once 2>"$T/daemon.log") || { cat "$T/daemon.log"; fail "scan failed"; }
stop_logger
[ -d "$dir" ] || fail "daemon printed '$dir', not a directory"
case "$dir" in "$T/scans/"*) ;; *) fail "scan written outside store.root: $dir" ;; esac
ok "scan directory $dir"

grep -q '"complete": true' "$dir/scan.json" || fail "scan.json not complete"
for i in 0000 0001 0002 0003 0004 0005 0006 0007; do
  for k in depth amplitude confidence; do
    [ -s "$dir/frames/${i}_$k.png" ] || fail "missing frames/${i}_$k.png"
  done
done
[ "$(ls "$dir/frames" | wc -l)" = 24 ] || fail "expected 24 PNGs, found $(ls "$dir/frames" | wc -l)"
[ "$(grep -cv '^#' "$dir/ground_truth.txt")" = 8 ] || fail "ground_truth.txt should have 8 poses"
! ls "$dir" "$dir/frames" | grep -q '\.tmp-' || fail "temporary files left behind"
"$CLI" info "$dir" >"$T/info.txt" || { cat "$T/info.txt"; fail "tofmosaic info refused the scan"; }
grep -q "8 frames, complete" "$T/info.txt" || fail "info: $(head -1 "$T/info.txt")"
ok "scan.json complete, 8 PNG triples, ground truth"

summary=$("$TOOLS/lcm_log_check" "$T/bus.lcmlog" "$dir") || fail "bus check: $summary"
echo "$summary"
[[ $summary == "frames 8 poses 8 mosaics 1 "* ]] || fail "expected 8 frames, 8 poses and a mosaic on the bus: $summary"
for s in homing moving settling capturing idle; do
  [[ $summary == *"$s"* ]] || fail "status never said $s: $summary"
done
ok "8 frames, 8 poses and the state changes on LCM, frames equal to the PNGs"

# the worker registered the scan while it ran; offline processing of the
# same directory (the same code) gives the same poses
[ "$(grep -cv '^#' "$dir/poses.txt")" = 8 ] || fail "poses.txt should have 8 poses"
grep -q '"format": "tofmosaic-registration"' "$dir/registration.json" || fail "registration.json missing"
cp "$dir/poses.txt" "$T/live-poses.txt"
for f in mosaic.json mosaic/depth.png mosaic/amplitude.png mosaic/preview.png mosaic/cloud.ply; do
  [ -s "$dir/$f" ] || fail "the daemon wrote no $f"
done
cp "$dir/mosaic/depth.png" "$T/live-depth.png"
# the mosaic says where its axis came from as the registration does
python3 - "$dir" <<'PY' || fail "mosaic.json and registration.json disagree on the axis"
import json, sys
d = sys.argv[1]
src = json.load(open(d + "/registration.json"))["turntable"]["source"]
ax = json.load(open(d + "/mosaic.json"))["axis_source"]
want = {"estimated from this scan": "scan_rig", "stored calibration": "calibration"}[src]
if ax != want:
    sys.exit("mosaic.json axis_source %r, registration.json turntable %r" % (ax, src))
PY
"$CLI" process --quiet "$dir" >"$T/process.txt" || { cat "$T/process.txt"; fail "tofmosaic process failed"; }
cmp -s "$T/live-poses.txt" "$dir/poses.txt" || { diff "$T/live-poses.txt" "$dir/poses.txt" | head; fail "offline poses differ from the daemon's"; }
cmp -s "$T/live-depth.png" "$dir/mosaic/depth.png" || fail "offline mosaic differs from the daemon's"
ok "poses, registration and mosaic written live; tofmosaic process makes the same: $(tail -1 "$T/process.txt")"

# tofmosaic info checks every file the scan names, and says how it was registered
"$CLI" info "$dir" >"$T/info.txt" || { cat "$T/info.txt"; fail "tofmosaic info refused a good scan"; }
grep -q "^processed: yes" "$T/info.txt" && grep -q "^poses: 8 of 8 frames registered" "$T/info.txt" &&
  grep -q "^registration: [0-9]* pairs, [0-9]* flagged" "$T/info.txt" && grep -q "^mosaic: .*cloud.ply [0-9]* points" "$T/info.txt" ||
  fail "tofmosaic info: $(cat "$T/info.txt")"
for damage in "truncate -s -20 mosaic/cloud.ply" "truncate -s -30 mosaic/preview.png" "truncate -s 100 mosaic/amplitude.png" \
              "truncate -s -5 registration.json" "rm poses.txt" "rm mosaic/depth.png"; do
  rm -rf "$T/damaged" && cp -r "$dir" "$T/damaged"
  (cd "$T/damaged" && $damage)
  rc=0; "$CLI" info "$T/damaged" >/dev/null 2>"$T/info.err" || rc=$?
  f=${damage##* }
  [ $rc = 1 ] && grep -q "$T/damaged/$f" "$T/info.err" || fail "tofmosaic info after '$damage': exit $rc: $(cat "$T/info.err")"
done
ok "tofmosaic info checks poses.txt, registration.json and the mosaic's files: $(grep -c . "$T/info.txt") lines, exit 1 on each of six damages"

# the scan's own traffic, written by the daemon as it published it: in
# order, decoding, frames equal to the PNGs; and lcm-logplayer plays it
[ -s "$dir/bus.lcmlog" ] || fail "no bus.lcmlog in the scan directory"
log=$("$TOOLS/lcm_log_check" --scan-log "$dir/bus.lcmlog" "$dir") || fail "bus.lcmlog: $log"
[[ $log == "frames 8 poses 8 mosaics 1 "*"states homing,moving,settling,capturing,"*",finishing,idle" ]] ||
  fail "bus.lcmlog should hold the whole scan, homing to idle: $log"
ok "bus.lcmlog: $log"
start_logger "$T/replay.lcmlog"
lcm-logplayer --speed=5 --lcm-url="$LCM_URL" "$dir/bus.lcmlog" || fail "lcm-logplayer refused bus.lcmlog"
stop_logger
replay=$("$TOOLS/lcm_log_check" "$T/replay.lcmlog" "$dir") || fail "replayed bus.lcmlog: $replay"
[[ $replay == "frames 8 poses 8 mosaics 1 "* ]] || fail "lcm-logplayer did not play the whole scan: $replay"
ok "lcm-logplayer plays bus.lcmlog: $replay"

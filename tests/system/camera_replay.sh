#!/bin/bash
# The replay camera in the daemon: a simulated scan is recorded, then
# replayed as the camera of a second scan; the second scan's frames are the
# first one's, byte for byte, and it registers and closes like a live one.
# A replay of a damaged scan stops the daemon at start with the file named.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

make_config "$T/sim.conf" store.fsync=false lcm.publish_frames=false
src=$("$DAEMON" --config "$T/sim.conf" --scan-once 2>"$T/sim.log") || { cat "$T/sim.log"; fail "recording scan failed"; }
ok "recorded $src"

make_config "$T/replay.conf" store.fsync=false camera.backend=replay "replay.scan_dir=$src" replay.rate_hz=50 \
  replay.loop=false
dir=$("$DAEMON" --config "$T/replay.conf" --scan-once 2>"$T/replay.log") || { cat "$T/replay.log"; fail "replayed scan failed"; }
grep -q "camera replay: SR4000 (replay) REPLAY on replay:$src; 8 frames at 50 Hz, the scan's lens model" "$T/replay.log" \
  || { cat "$T/replay.log"; fail "the replay camera did not say what it serves"; }
[ "$dir" != "$src" ] || fail "the replay wrote over its source"
grep -q '"complete": true' "$dir/scan.json" || fail "replayed scan not complete"
for i in 0000 0001 0002 0003 0004 0005 0006 0007; do
  for k in depth amplitude confidence; do
    cmp -s "$src/frames/${i}_$k.png" "$dir/frames/${i}_$k.png" || fail "frames/${i}_$k.png differs from the recording"
  done
done
[ "$(grep -cv '^#' "$dir/poses.txt")" = 8 ] || fail "the replayed scan has no 8 poses"
[ -s "$dir/mosaic/depth.png" ] || fail "the replayed scan has no mosaic"
ok "replayed at 50 Hz: 24 PNGs identical to the recording, 8 poses, a mosaic"

# the camera model is the recording's, whatever [camera] says
python3 - "$src/scan.json" "$dir/scan.json" <<'PY'
import json, sys
a, b = (json.load(open(p))['camera'] for p in sys.argv[1:])
assert a == b, (a, b)
PY
ok "the replayed scan keeps the recording's camera model"

rm "$src/frames/0005_depth.png"
if "$DAEMON" --config "$T/replay.conf" --scan-once >/dev/null 2>"$T/broken.log"; then fail "replayed a damaged scan"; fi
grep -q "camera replay: frame 5 of $src: .*0005_depth.png" "$T/broken.log" || { cat "$T/broken.log"; fail "the missing file is not named"; }
ok "damaged recording refused at start: $(grep -m1 'camera replay' "$T/broken.log" | sed 's/^tofmosaicd: //')"

#!/bin/bash
# The pipeline with a registration worker slower than the table (the
# test-only TOFMOSAIC_TEST_WORKER_DELAY_MS): the daemon's scan waits at its
# stops for a free slot instead of dropping a frame, every frame reaches
# disk, the bus and the registration, and the poses and mosaic equal what
# `tofmosaic process` makes offline from the same directory.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

make_config "$T/slow.conf"
start_logger "$T/bus.lcmlog"
dir=$(TOFMOSAIC_TEST_WORKER_DELAY_MS=700 "$DAEMON" --config "$T/slow.conf" --scan-once 2>"$T/daemon.log") ||
  { cat "$T/daemon.log"; fail "scan failed"; }
stop_logger
grep -q '"complete": true' "$dir/scan.json" || fail "scan.json not complete"
line=$(grep -m1 ': pipeline: ' "$T/daemon.log") || { cat "$T/daemon.log"; fail "no pipeline line"; }
waits=$(sed -n 's/.*; \([0-9]*\) stops waited.*/\1/p' <<<"$line")
[ "${waits:-0}" -ge 1 ] || fail "the slow worker never made the scan wait: $line"
ok "the scan waited for the worker at $waits stops"

[ "$(ls "$dir/frames" | wc -l)" = 24 ] || fail "expected 24 PNGs, found $(ls "$dir/frames" | wc -l)"
[ "$(grep -cv '^#' "$dir/poses.txt")" = 8 ] || fail "poses.txt should have 8 poses"
summary=$("$TOOLS/lcm_log_check" "$T/bus.lcmlog" "$dir") || fail "bus check: $summary"
[[ $summary == "frames 8 poses 8 mosaics 1 "* ]] || fail "expected 8 frames, 8 poses and a mosaic on the bus: $summary"
ok "no frame lost: 8 on disk, 8 on the bus, 8 poses, the mosaic"

cp "$dir/poses.txt" "$T/live-poses.txt"
cp "$dir/mosaic/depth.png" "$T/live-depth.png"
"$CLI" process --quiet "$dir" >"$T/process.txt" || { cat "$T/process.txt"; fail "tofmosaic process failed"; }
cmp -s "$T/live-poses.txt" "$dir/poses.txt" || { diff "$T/live-poses.txt" "$dir/poses.txt" | head; fail "offline poses differ"; }
cmp -s "$T/live-depth.png" "$dir/mosaic/depth.png" || fail "offline mosaic differs from the daemon's"
ok "the slow worker's poses and mosaic equal tofmosaic process's"

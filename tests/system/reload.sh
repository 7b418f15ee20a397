#!/bin/bash
# SIGHUP: a good new config is taken (a reloadable key changes the next
# scan, a restart-only key is named and left as it was); a bad one is
# refused with its FILE:LINE and the daemon runs on with the old config.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

make_config "$T/d.conf" scan.stops=3
"$DAEMON" --config "$T/d.conf" 2>"$T/daemon.log" &
pid=$!
cleanup_hooks+=("kill $pid 2>/dev/null")
for _ in $(seq 50); do grep -q "ready\|idle" "$T/daemon.log" 2>/dev/null && break; sleep 0.1; done
sleep 0.5

# one scan, then the number of frames it wrote
scan_frames() {
  local before; before=$(ls "$T/scans" 2>/dev/null | wc -l)
  kill -USR1 $pid
  local dir=""
  for _ in $(seq 300); do
    if [ "$(ls "$T/scans" 2>/dev/null | wc -l)" -gt "$before" ]; then
      dir=$(ls -td "$T"/scans/* | head -1)
      grep -q '"complete": true' "$dir/scan.json" 2>/dev/null && break
    fi
    sleep 0.1
  done
  [ -n "$dir" ] && grep -q '"complete": true' "$dir/scan.json" || fail "scan did not complete: $(tail -3 "$T/daemon.log")"
  ls "$dir/frames" | grep -c '_depth.png'
}

[ "$(scan_frames)" = 3 ] || fail "first scan: expected 3 frames"
ok "scan with stops = 3"

# a bad value: refused with file:line, the old config runs on
cp "$T/d.conf" "$T/good.conf"
make_config "$T/d.conf" scan.stops=3 scan.settle_ms=soon
line=$(grep -n '^settle_ms' "$T/d.conf" | cut -d: -f1)
kill -HUP $pid
for _ in $(seq 30); do grep -q "reload refused" "$T/daemon.log" && break; sleep 0.1; done
grep -q "reload refused.*d.conf:$line" "$T/daemon.log" || fail "refusal does not name d.conf:$line: $(grep -i config "$T/daemon.log" | tail -2)"
kill -0 $pid || fail "daemon died on a bad reload"
[ "$(scan_frames)" = 3 ] || fail "after the refused reload the scan changed"
ok "bad reload refused: $(grep -o 'reload refused.*' "$T/daemon.log" | head -1)"

# a missing file: refused too
mv "$T/d.conf" "$T/d.conf.away"
kill -HUP $pid
for _ in $(seq 30); do [ "$(grep -c "reload refused" "$T/daemon.log")" -ge 2 ] && break; sleep 0.1; done
[ "$(grep -c "reload refused" "$T/daemon.log")" -ge 2 ] || fail "missing config file not refused"
kill -0 $pid || fail "daemon died on a missing config"
ok "missing config refused"

# a good change: stops 3 -> 5 (reloadable), camera.fx (restart only) named and ignored
make_config "$T/d.conf" scan.stops=5 camera.fx=260
kill -HUP $pid
for _ in $(seq 30); do grep -q "config: reloaded" "$T/daemon.log" && break; sleep 0.1; done
grep -q "config: reloaded" "$T/daemon.log" || fail "good reload not taken"
grep -q "\[camera\] fx changes only on restart" "$T/daemon.log" || fail "restart-only key not named"
[ "$(scan_frames)" = 5 ] || fail "after the reload the scan did not take stops = 5"
ok "good reload: stops = 5 taken, camera.fx left for a restart"

kill -TERM $pid
rc=0; wait $pid || rc=$?
[ $rc = 0 ] || fail "daemon exit $rc after SIGTERM at idle"
ok "SIGTERM at idle: exit 0"

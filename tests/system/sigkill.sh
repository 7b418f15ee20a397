#!/bin/bash
# SIGKILL mid-scan, then a restart (issue 7's fault): killed at five points
# of a scan, no scan directory claims to be complete unless every file it
# names is there; on restart the daemon removes the temporary files a
# killed writer left (one planted mid-PNG as well, for a kill that landed
# inside a write), says which scan was cut off, and carries on: the next
# scan completes, and the cut-off scans' frames still register offline.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

make_config "$T/k.conf" sim_turntable.time_scale=2 store.fsync=true
start() { "$DAEMON" --config "$T/k.conf" 2>>"$T/daemon.log" & DPID=$!; cleanup_hooks+=("kill -9 $DPID 2>/dev/null");
          for _ in $(seq 50); do "$CLI" status --config "$T/k.conf" --timeout 1 >/dev/null 2>&1 && return; sleep 0.1; done
          fail "daemon not answering: $(tail -3 "$T/daemon.log")"; }
check_claims() { # every scan that says complete is whole
  local d
  for d in "$T"/scans/*/; do
    [ -f "$d/scan.json" ] || continue
    if grep -q '"complete": true' "$d/scan.json"; then
      "$CLI" info "$d" >"$T/info.txt" 2>&1 || { cat "$T/info.txt"; fail "$d claims complete and is not"; }
    fi
  done
}

for delay in 0.3 0.9 1.7 2.6 3.4; do
  start
  kill -USR1 $DPID
  sleep $delay
  kill -KILL $DPID; wait $DPID 2>/dev/null || true
  check_claims
done
n=$(ls -d "$T"/scans/*/ | wc -l)
ncomplete=$(grep -l '"complete": true' "$T"/scans/*/scan.json 2>/dev/null | wc -l || true)
[ "$n" -ge 4 ] || fail "expected a scan directory per kill, found $n"
ok "5 kills: $n scan directories, $ncomplete complete, none claiming more than is there"

# a kill inside a PNG's write leaves NAME.tmp-XXXXXX: plant one to be sure
victim=$(ls -d "$T"/scans/*/ | head -1)
mkdir -p "$victim/frames" "$victim/mosaic"
head -c 1000 /dev/urandom >"$victim/frames/0005_depth.png.tmp-AbC123"
head -c 1000 /dev/urandom >"$victim/mosaic/depth.png.tmp-XyZ789"
start
! find "$T/scans" -name '*.tmp-*' | grep -q . || fail "temporary files left after restart: $(find "$T/scans" -name '*.tmp-*')"
grep -q "store: scan $(basename "$victim") was cut off .* 2 temporary files removed" "$T/daemon.log" ||
  fail "the restart did not say which scan was cut off: $(grep store: "$T/daemon.log" | tail -3)"
ok "restart: $(grep -o "store: scan $(basename "$victim") was cut off.*" "$T/daemon.log" | tail -1)"

# the daemon carries on: a whole scan, by the client
"$CLI" scan --config "$T/k.conf" --timeout 60 >"$T/scan.txt" 2>&1 || { cat "$T/scan.txt"; fail "scan after the restart"; }
ok "a scan after the restart: $(grep -m1 complete "$T/scan.txt")"
check_claims

# a cut-off scan with frames is still worth something offline
for d in "$T"/scans/*/; do
  grep -q '"complete": false' "$d/scan.json" 2>/dev/null || continue
  [ "$(ls "$d/frames" 2>/dev/null | grep -c '_depth.png$')" -ge 2 ] || continue
  "$CLI" process --quiet "$d" >"$T/process.txt" 2>&1 || { cat "$T/process.txt"; fail "process on cut-off $d"; }
  ok "tofmosaic process registers the cut-off scan $(basename "$d")"
  cutoff_checked=1
  break
done
[ -n "${cutoff_checked:-}" ] || fail "no cut-off scan with two frames or more to process: the kills came too early or too late"
# the daemon's own exit: 0 on SIGTERM, and no sanitizer report at it
kill -TERM $DPID; rc=0; wait $DPID || rc=$?
[ $rc = 0 ] || { tail -5 "$T/daemon.log"; fail "the daemon exited $rc on SIGTERM"; }
! grep -q "Sanitizer\|runtime error" "$T/daemon.log" || { cat "$T/daemon.log"; fail "the daemon's sanitizer report"; }

#!/bin/bash
# The wall clock jumping during a scan (issue 7's fault), for the daemon
# alone through tests/standin/wallclock_shift.c, an LD_PRELOAD (the host's
# clock is never touched; why not libfaketime: see that file): an hour
# back in the middle of a scan, then a day forward. The scan goes on and
# completes (motion, settling, timeouts and the watchdog run on the
# monotonic clock), and its messages carry the wall clock as it is. Then
# the clock stands still: two scans started in the same wall-clock second
# get two directories, neither overwriting the other.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

SHIFT=$PWD/$BUILD/tests/wallclock_shift.so
[ -f "$SHIFT" ] || fail "$SHIFT not built (make tests)"
echo "+0" >"$T/clock"
export WALLCLOCK_SHIFT_FILE=$T/clock
# ASan wants its runtime first in the list; the shim only wraps clock reads
export ASAN_OPTIONS=${ASAN_OPTIONS:+$ASAN_OPTIONS:}verify_asan_link_order=0

make_config "$T/c.conf" sim_turntable.time_scale=2 store.fsync=false
LD_PRELOAD=$SHIFT "$DAEMON" --config "$T/c.conf" 2>"$T/daemon.log" &
DPID=$!
cleanup_hooks+=("kill $DPID 2>/dev/null")
for _ in $(seq 50); do "$CLI" status --config "$T/c.conf" --timeout 1 >/dev/null 2>&1 && break; sleep 0.1; done
start_logger "$T/bus.lcmlog"

wait_complete() { # the newest scan directory complete
  local d
  for _ in $(seq 300); do
    d=$(ls -td "$T"/scans/*/ 2>/dev/null | head -1)
    [ -n "$d" ] && grep -q '"complete": true' "$d/scan.json" 2>/dev/null && { echo "$d"; return 0; }
    sleep 0.1
  done
  return 1
}
kill -USR1 $DPID
sleep 1.2
echo "-3600" >"$T/clock"
sleep 1.2
echo "+86400" >"$T/clock"
d=$(wait_complete) || fail "the scan did not complete across the jumps: $(tail -3 "$T/daemon.log")"
stop_logger
[ "$(ls "$d/frames" | grep -c '_depth.png$')" = 8 ] || fail "expected 8 frames in $d"
"$CLI" info "$d" >/dev/null || fail "tofmosaic info refused $d"
ok "a scan across an hour back and a day forward: complete, 8 frames ($(basename "$d"))"

# the jumps as the bus saw them: status utimes an hour back, then a day on
/usr/bin/python3 - "$T/bus.lcmlog" <<'PY' || fail "the status utimes do not show the jumps"
import struct, sys
b = open(sys.argv[1], 'rb').read(); pos = 0; u = []
while pos + 28 <= len(b):
    sync, num, t, cl, dl = struct.unpack('>IqqII', b[pos:pos+28])
    ch = b[pos+28:pos+28+cl]; data = b[pos+28+cl:pos+28+cl+dl]; pos += 28 + cl + dl
    if ch.endswith(b'_STATUS'):
        u.append(struct.unpack('>q', data[8:16])[0])
steps = [(b - a) / 1e6 for a, b in zip(u, u[1:])]
back, fwd = min(steps), max(steps)
print(f"ok: status utimes stepped {back:+.0f} s and {fwd:+.0f} s")
sys.exit(0 if back < -3000 and fwd > 80000 else 1)
PY

# the clock standing still: two scans in one wall-clock second
echo "=1893456000" >"$T/clock"   # 2030-01-01 00:00:00 UTC
kill -USR1 $DPID
a=$(wait_complete) || fail "first frozen-clock scan"
kill -USR1 $DPID
sleep 0.5
b=$(wait_complete) || fail "second frozen-clock scan"
[ "$(basename "$a")" = 20300101-000000 ] && [ "$(basename "$b")" = 20300101-000000-2 ] ||
  fail "frozen clock: scans $(basename "$a") and $(basename "$b")"
[ "$(ls "$a/frames" | grep -c '_depth.png$')" = 8 ] && [ "$(ls "$b/frames" | grep -c '_depth.png$')" = 8 ] ||
  fail "a frozen-clock scan lost frames"
ok "two scans in one frozen second: $(basename "$a") and $(basename "$b"), both whole"
kill -TERM $DPID; wait $DPID || true

#!/bin/bash
# The wall clock jumping (issue 7's fault), for the daemon alone through
# tests/standin/wallclock_shift.c, an LD_PRELOAD (the host's clock is never
# touched; why not libfaketime: see that file). The daemon runs under a fake
# NOTIFY_SOCKET with WATCHDOG_USEC=2 s (as tests/system/sd_notify.sh plays
# systemd), so what is proved is what systemd would see:
#  - idle, the clock an hour back: WATCHDOG=1 keeps coming every 0.5 s and
#    the daemon does not spin (a worker waiting for a realtime deadline taken
#    from the shifted clock would find it always past: 100 % CPU);
#  - a scan across an hour back and then a day forward: it completes, and
#    its messages carry the wall clock as it is;
#  - idle for three watchdog periods with the clock a day forward: WATCHDOG=1
#    keeps coming, no gap of WATCHDOG_USEC. This is the check that fails if
#    the worker's idle wait goes back to CLOCK_REALTIME (src/daemon/worker.c):
#    its deadline, a day away for the kernel, would let its heartbeat go
#    stale, the daemon would stop feeding the watchdog and systemd would kill
#    it. (A scan completes either way: posting a job wakes the worker.)
#  - the clock standing still: two scans started in the same wall-clock
#    second get two directories, neither overwriting the other.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

SHIFT=$BUILD_ABS/tests/wallclock_shift.so
[ -f "$SHIFT" ] || fail "$SHIFT not built (make tests)"
echo "+0" >"$T/clock"
export WALLCLOCK_SHIFT_FILE=$T/clock
# ASan wants its runtime first in the list; the shim only wraps clock reads
export ASAN_OPTIONS=${ASAN_OPTIONS:+$ASAN_OPTIONS:}verify_asan_link_order=0

# systemd's side of the notify socket (as tests/system/notify_check.py does):
# every datagram, with its CLOCK_MONOTONIC arrival time, a line in notify.log
/usr/bin/python3 - "$T/notify.sock" "$T/notify.log" <<'PY' &
import socket, sys, time
s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
s.bind(sys.argv[1])
with open(sys.argv[2], "w") as log:
    while True:
        data = s.recv(4096)
        log.write(f"{time.monotonic():.3f} {data.decode().replace(chr(10), ' ')}\n")
        log.flush()
PY
NPID=$!
cleanup_hooks+=("kill $NPID 2>/dev/null")
for _ in $(seq 50); do [ -S "$T/notify.sock" ] && break; sleep 0.1; done
[ -S "$T/notify.sock" ] || fail "the notify socket did not come up"

WATCHDOG_US=2000000   # a WATCHDOG=1 every 0.5 s; systemd acts on a 2 s gap
make_config "$T/c.conf" sim_turntable.time_scale=2 store.fsync=false
(unset WATCHDOG_PID; NOTIFY_SOCKET=$T/notify.sock WATCHDOG_USEC=$WATCHDOG_US LD_PRELOAD=$SHIFT \
   exec "$DAEMON" --config "$T/c.conf" 2>"$T/daemon.log") &
DPID=$!
cleanup_hooks+=("kill $DPID 2>/dev/null")
for _ in $(seq 50); do "$CLI" status --config "$T/c.conf" --timeout 1 >/dev/null 2>&1 && break; sleep 0.1; done

# idle_watchdog WHAT SECONDS: with no scan running, for SECONDS, WATCHDOG=1
# never leaves a gap of WATCHDOG_USEC, and the daemon uses under a quarter
# of a CPU (an idle wait whose deadline is always past spins instead)
idle_watchdog() {
  /usr/bin/python3 - "$1" "$2" "$DPID" "$T/notify.log" "$WATCHDOG_US" <<'PY' ||
import os, sys, time
what, secs, pid, log, wd = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4], int(sys.argv[5]) / 1e6
def cpu():
    f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
t0, c0 = time.monotonic(), cpu()
time.sleep(secs)
t1, c1 = time.monotonic(), cpu()
ticks = [float(l.split()[0]) for l in open(log) if "WATCHDOG=1" in l.split()[1:]]
ticks = [t for t in ticks if t0 <= t <= t1]
pts = [t0] + ticks + [t1]
gap = max(b - a for a, b in zip(pts, pts[1:]))
load = (c1 - c0) / (t1 - t0)
print(f"{what}: {len(ticks)} WATCHDOG=1 in {t1 - t0:.1f} s idle, longest gap {gap:.2f} s, CPU {100 * load:.0f} %")
if gap >= wd or len(ticks) < secs / wd * 2:
    print(f"FAIL: {what}: WATCHDOG=1 starved (gap {gap:.2f} s of at most {wd:.1f} s): "
          f"ticks at {[round(t - t0, 2) for t in ticks]}", file=sys.stderr)
    sys.exit(1)
if load > 0.25:
    print(f"FAIL: {what}: the idle daemon used {100 * load:.0f} % of a CPU: a spin", file=sys.stderr)
    sys.exit(1)
PY
    fail "$1 (the daemon's log: $(grep -E 'not feeding|answers again' "$T/daemon.log" | tail -1))"
}

# an hour back while idle: the worker's 1 s idle wait must neither sleep the
# hour nor return at once forever
sleep 1
echo "-3600" >"$T/clock"
idle_watchdog "an hour back, idle" 3
ok "an hour back, idle: WATCHDOG=1 kept coming, no spin"
echo "+0" >"$T/clock"

start_logger "$T/bus.lcmlog"

nscans() { ls -d "$T"/scans/*/ 2>/dev/null | wc -l; }
wait_complete() { # [N]: the newest scan directory complete, once there are more than N (a new one)
  local d n0=${1:--1}
  for _ in $(seq 600); do
    if [ "$(nscans)" -gt "$n0" ]; then
      d=$(ls -td "$T"/scans/*/ 2>/dev/null | head -1)
      [ -n "$d" ] && grep -q '"complete": true' "$d/scan.json" 2>/dev/null && { echo "$d"; return 0; }
    fi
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

# a day forward, idle for three watchdog periods: the worker still wakes
# every second to refresh its heartbeat, so WATCHDOG=1 keeps coming
idle_watchdog "a day forward, idle" 6
ok "a day forward, idle for 3 watchdog periods: WATCHDOG=1 kept coming"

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
sleep 0.1   # the shim reads the file again only after 20 ms
# (each wait for a new directory: under load the daemon may not have made
# it yet when the wait starts, and the last complete scan is an older one)
n0=$(nscans); kill -USR1 $DPID
a=$(wait_complete "$n0") || fail "first frozen-clock scan"
n0=$(nscans); kill -USR1 $DPID
b=$(wait_complete "$n0") || fail "second frozen-clock scan"
[ "$(basename "$a")" = 20300101-000000 ] && [ "$(basename "$b")" = 20300101-000000-2 ] ||
  fail "frozen clock: scans $(basename "$a") and $(basename "$b")"
[ "$(ls "$a/frames" | grep -c '_depth.png$')" = 8 ] && [ "$(ls "$b/frames" | grep -c '_depth.png$')" = 8 ] ||
  fail "a frozen-clock scan lost frames"
ok "two scans in one frozen second: $(basename "$a") and $(basename "$b"), both whole"
kill -TERM $DPID; rc=0; wait $DPID || rc=$?
[ $rc = 0 ] || { tail -5 "$T/daemon.log"; fail "the daemon exited $rc on SIGTERM"; }
! grep -q "Sanitizer\|runtime error" "$T/daemon.log" || { cat "$T/daemon.log"; fail "the daemon's sanitizer report"; }

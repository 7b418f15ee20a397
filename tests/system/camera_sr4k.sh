#!/bin/bash
# The SR4000 backend in the daemon, against the libmesasr stand-in
# (tests/standin) serving simulated frames as bdat recordings: a missing
# library and a missing symbol are named; a camera that does not open leaves
# the daemon in "no camera" and a scan refused; an acquire timeout ends the
# scan incomplete; a camera unplugged in the middle of a scan aborts it
# cleanly (scan.json incomplete, the frames before it kept), the daemon
# lives on in "no camera" and re-arms when the camera is back: the next
# scan is complete.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

STANDIN=$BUILD_ABS/tests/libmesasr.so
NOCOORD=$BUILD_ABS/tests/libmesasr_nocoord.so
[ -f "$STANDIN" ] && [ -f "$NOCOORD" ] || fail "no stand-in libmesasr in $BUILD/tests (make tests builds it)"
mkdir -p "$T/bdat"
"$TOOLS/sim_bdat" "$T/bdat" 8 10 || fail "sim_bdat"
export MESASR_STANDIN_DATA=$T/bdat

conf() { # out, then section.key=value overrides
  local out=$1; shift
  make_config "$out" camera.backend=sr4k "sr4k.library=$STANDIN" sr4k.timeout_ms=300 sr4k.reopen_s=0.3 \
    usb.presence=off store.fsync=false lcm.publish_frames=false scan.frames_per_stop=1 "$@"
}
# (one frame a stop: the stand-in's failures are counted in acquisitions, stop k = frame k)

# waits up to $2 s for the pattern $1 in the daemon log $3
wait_log() {
  local i
  for i in $(seq $(( $2 * 10 ))); do grep -q "$1" "$3" && return 0; sleep 0.1; done
  cat "$3"; fail "waited $2 s for '$1'"
}

# --- the library, its symbols, the camera --------------------------------
conf "$T/nolib.conf" "sr4k.library=$T/nowhere/libmesasr.so"
if "$DAEMON" --config "$T/nolib.conf" --scan-once >/dev/null 2>"$T/nolib.log"; then fail "scanned without a library"; fi
grep -q "camera sr4k: cannot load MESA's library $T/nowhere/libmesasr.so" "$T/nolib.log" || { cat "$T/nolib.log"; fail "missing library not named"; }
[ "$(grep -c "cannot load" "$T/nolib.log")" = 1 ] || { cat "$T/nolib.log"; fail "expected the one sentence"; }
ok "a missing library is named: $(grep -m1 'cannot load' "$T/nolib.log")"

conf "$T/nosym.conf" "sr4k.library=$NOCOORD"
if "$DAEMON" --config "$T/nosym.conf" --scan-once >/dev/null 2>"$T/nosym.log"; then fail "scanned without SR_CoordTrfFlt"; fi
grep -q "has no symbol SR_CoordTrfFlt" "$T/nosym.log" || { cat "$T/nosym.log"; fail "missing symbol not named"; }
ok "a missing symbol is named"

conf "$T/sr4k.conf"
if MESASR_STANDIN_OPEN_FAIL=1 "$DAEMON" --config "$T/sr4k.conf" --scan-once >/dev/null 2>"$T/open.log"; then fail "scanned without a camera"; fi
grep -q "no camera at usb:first (SR_OpenUSB returned -1)" "$T/open.log" || { cat "$T/open.log"; fail "open failure not said"; }
ok "open failure: $(grep -m1 'no camera at' "$T/open.log")"

# --- a daemon without a camera waits, and says so --------------------------
start_logger "$T/nocam.lcmlog"
MESASR_STANDIN_OPEN_FAIL=1 "$DAEMON" --config "$T/sr4k.conf" 2>"$T/nocam.log" &
pid=$!
cleanup_hooks+=("kill $pid 2>/dev/null")
wait_log "trying again every 0.3 s" 10 "$T/nocam.log"
sleep 1.2
kill -USR1 $pid
wait_log "scan not started: no camera: camera sr4k: no camera at usb:first" 10 "$T/nocam.log"
kill -0 $pid || fail "the daemon died without a camera"
kill -TERM $pid; wait $pid || fail "the daemon without a camera did not stop cleanly"
stop_logger
[ "$(grep -c "no camera at usb:first" "$T/nocam.log")" = 2 ] || { cat "$T/nocam.log"; fail "the open failure should be logged once (and once in the refusal)"; }
# the library's own two lines at each of the ~5 opens: shown once, then a
# note that they repeat (an hour later once more, with a count)
[ "$(grep -c "camera sr4k: its library says: libmesasr stand-in: usb_open: no SwissRanger on the bus" "$T/nocam.log")" = 1 ] &&
  [ "$(grep -c "camera sr4k: its library says: libmesasr stand-in: SR_Open failed" "$T/nocam.log")" = 1 ] &&
  [ "$(grep -c "its library says the same at each open: shown again in an hour" "$T/nocam.log")" = 1 ] &&
  [ "$(grep -c "stand-in" "$T/nocam.log")" = 2 ] || { cat "$T/nocam.log"; fail "the library's lines at each reopen are not shown once"; }
summary=$("$TOOLS/lcm_log_check" "$T/nocam.lcmlog") || fail "bus check: $summary"
[[ $summary == *"states no camera"* ]] || fail "status did not say 'no camera': $summary"
ok "no camera: the daemon waits, refuses a scan, says so in status ($summary)"

# --- timeouts in the middle of a scan ----------------------------------------
# acquire 1 is the lens probe; 1 + 3 good ones, then stop 3 times out. One
# timeout is tried again ([scan] grab_retries = 2) and the scan completes.
set +e
dir=$(MESASR_STANDIN_TIMEOUT_AFTER=4 "$DAEMON" --config "$T/sr4k.conf" --scan-once 2>"$T/timeout.log"); rc=$?
set -e
[ $rc = 0 ] || { cat "$T/timeout.log"; fail "a scan with one timeout exited $rc, not 0"; }
grep -q "grab at stop 3 timed out, trying again (1 of 2)" "$T/timeout.log" || { cat "$T/timeout.log"; fail "retry not said"; }
grep -q '"complete": true' "$dir/scan.json" || fail "a retried timeout left the scan incomplete"
ok "one timeout at stop 3: tried again, scan complete"

# three in a row outlast the retries: the scan fails at that stop, frames 0-2 kept
set +e
dir=$(MESASR_STANDIN_TIMEOUT_AFTER=4 MESASR_STANDIN_TIMEOUT_COUNT=3 "$DAEMON" --config "$T/sr4k.conf" --scan-once \
  2>"$T/timeout.log"); rc=$?
set -e
[ $rc = 1 ] || { cat "$T/timeout.log"; fail "a timed-out scan exited $rc, not 1"; }
grep -q "camera sr4k: grab at stop 3: timed out" "$T/timeout.log" || { cat "$T/timeout.log"; fail "timeout not said"; }
grep -q '"complete": false' "$dir/scan.json" || fail "timed-out scan not marked incomplete"
[ "$(ls "$dir/frames" | wc -l)" = 9 ] || fail "expected the 3 frames before the timeout on disk: $(ls "$dir/frames")"
# an incomplete scan is not a damaged one: info passes it, and says what it holds
"$CLI" info "$dir" >"$T/info.txt" 2>&1 || { cat "$T/info.txt"; fail "info refused the incomplete scan"; }
grep -q "3 frames" "$T/info.txt" || { cat "$T/info.txt"; fail "info: $(head -1 "$T/info.txt")"; }
ok "three timeouts at stop 3: scan incomplete with frames 0-2 kept"

# --- unplugged in the middle of a scan, then back ---------------------------
touch "$T/plugged"
start_logger "$T/unplug.lcmlog"
MESASR_STANDIN_PRESENT_FILE=$T/plugged MESASR_STANDIN_UNPLUG_AFTER=4 \
  "$DAEMON" --config "$T/sr4k.conf" 2>"$T/unplug.log" &
pid=$!
cleanup_hooks+=("kill $pid 2>/dev/null")
wait_log "camera sr4k: SR4000 0x4000002f on usb:first" 10 "$T/unplug.log"
kill -USR1 $pid
wait_log "scan incomplete" 30 "$T/unplug.log"
[ ! -e "$T/plugged" ] || fail "the stand-in did not unplug itself"
kill -0 $pid || fail "the daemon died with the camera"
grep -q "grab at stop 3: the camera is gone" "$T/unplug.log" || { cat "$T/unplug.log"; fail "the scan's end does not say the camera is gone"; }
grep -q "camera sr4k: gone: it stopped answering" "$T/unplug.log" || { cat "$T/unplug.log"; fail "the keeper did not close the camera"; }
first=$(sed -n 's/.*scan incomplete: //p' "$T/unplug.log" | head -1)
grep -q '"complete": false' "$first/scan.json" || fail "unplugged scan not marked incomplete"
[ "$(ls "$first/frames" | wc -l)" = 9 ] || fail "expected frames 0-2 kept: $(ls "$first/frames")"
ok "unplugged at stop 3: $first incomplete, frames 0-2 kept, daemon alive"

# while it is out: refused, and the keeper keeps trying
kill -USR1 $pid
wait_log "scan not started: no camera" 10 "$T/unplug.log"
touch "$T/plugged"
for i in $(seq 50); do [ "$(grep -c 'camera sr4k: SR4000 0x4000002f' "$T/unplug.log")" = 2 ] && break; sleep 0.1; done
[ "$(grep -c 'camera sr4k: SR4000 0x4000002f' "$T/unplug.log")" = 2 ] || { cat "$T/unplug.log"; fail "the camera was not reopened"; }
kill -USR1 $pid
wait_log "scan complete" 60 "$T/unplug.log"
kill -TERM $pid; wait $pid || fail "the daemon did not stop cleanly"
stop_logger
second=$(sed -n 's/.*scan complete: //p' "$T/unplug.log" | head -1)
grep -q '"complete": true' "$second/scan.json" || fail "the scan after the return is not complete"
"$CLI" info "$second" | grep -q "8 frames, complete" || fail "info on $second"
summary=$("$TOOLS/lcm_log_check" "$T/unplug.lcmlog") || fail "bus check: $summary"
[[ $summary == *"no camera"*"homing"* ]] || fail "status should go through 'no camera' and scan again: $summary"
ok "replugged: reopened, re-armed, $second complete ($summary)"

# --- the USB watch itself, as far as this machine has USB ------------------
conf "$T/usb.conf" usb.presence=auto
dir=$("$DAEMON" --config "$T/usb.conf" --scan-once 2>"$T/usb.log") || { cat "$T/usb.log"; fail "scan with the USB watch on failed"; }
grep -Eq "usb: watching for 1ad2:0075 by (hot-plug|polling): absent" "$T/usb.log" || { cat "$T/usb.log"; fail "the USB watch did not start"; }
grep -q '"complete": true' "$dir/scan.json" || fail "scan with the USB watch on not complete"
ok "USB watch: $(grep -m1 'usb: watching' "$T/usb.log" | sed 's/^tofmosaicd: //'), the scan completes"
# with the watch on and no camera on the bus, it says it waits for the bus,
# not that it tries every reopen_s
MESASR_STANDIN_OPEN_FAIL=1 "$DAEMON" --config "$T/usb.conf" 2>"$T/usbwait.log" &
pid=$!
cleanup_hooks+=("kill $pid 2>/dev/null")
wait_log "waiting for 1ad2:0075 to appear on the USB bus (" 10 "$T/usbwait.log"
kill -TERM $pid; wait $pid || fail "the daemon waiting for the USB bus did not stop cleanly"
! grep -q "trying again every" "$T/usbwait.log" || fail "said it tries again while it waits for the bus"
ok "USB watch, no camera: $(grep -o 'waiting for 1ad2:0075 .*' "$T/usbwait.log" | head -1)"

# --- tofmosaic selftest on the same camera ---------------------------------
"$CLI" selftest --config "$T/sr4k.conf" --only camera >"$T/self.txt" 2>&1 || { cat "$T/self.txt"; fail "selftest of the stand-in camera"; }
grep -q '^PASS  camera     sr4k SR4000 serial 0x4000002f' "$T/self.txt" || fail "selftest: $(cat "$T/self.txt")"
rc=0; "$CLI" selftest --config "$T/nolib.conf" --only camera >"$T/self.txt" 2>&1 || rc=$?
[ $rc = 1 ] && grep -q "fix: MESA's libmesasr is missing" "$T/self.txt" || fail "selftest without the library: rc $rc $(cat "$T/self.txt")"
ok "selftest: the stand-in camera passes; without the library: $(grep -m1 'fix:' "$T/self.txt" | sed 's/^ *//')"

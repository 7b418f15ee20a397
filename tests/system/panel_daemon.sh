#!/bin/bash
# The panel in the running daemon: tofmosaicd with [panel] on the fake chip
# (test-only), whose wires this script drives through the chip's control
# FIFO (fake:NAME:FIFO). A short press starts a scan that completes; a long
# press during the next scan aborts it; the LED follows the states.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

mkfifo "$T/wires"
make_config "$T/panel.conf" "panel.chip=fake:panel:$T/wires" "daemon.log_level=debug" "sim_turntable.time_scale=5" "scan.settle_ms=800"
"$DAEMON" --config "$T/panel.conf" 2>"$T/daemon.log" &
pid=$!
cleanup_hooks+=("kill $pid 2>/dev/null")
exec 3>"$T/wires"

wait_log() { # PATTERN SECONDS [COUNT]: until the log holds COUNT (1) lines with PATTERN
  for _ in $(seq $(($2 * 10))); do
    [ "$(grep -c -- "$1" "$T/daemon.log")" -ge "${3:-1}" ] && return 0
    kill -0 $pid 2>/dev/null || { cat "$T/daemon.log"; fail "the daemon died"; }
    sleep 0.1
  done
  cat "$T/daemon.log"; fail "no '$1' in the daemon's log within $2 s"
}

wait_log "panel: button GPIO5, LED GPIO6 on fake:panel" 10
ok "the daemon opened the panel: $(grep -o 'panel: button.*' "$T/daemon.log")"

# a short press, bouncing as a real contact does: one scan
printf 'drive GPIO5 0\ndrive GPIO5 1\ndrive GPIO5 0\nsleep 200\ndrive GPIO5 1\ndrive GPIO5 0\ndrive GPIO5 1\n' >&3
wait_log "panel: button: starting a scan" 5
wait_log "scan complete: " 60
[ "$(grep -c 'panel: button: starting a scan' "$T/daemon.log")" = 1 ] || fail "one bouncing press started more than one scan"
dir=$(sed -n 's/.*scan complete: //p' "$T/daemon.log" | head -1)
grep -q '"complete": true' "$dir/scan.json" || fail "the scan the button started is not complete"
for m in "scanning (0 of 8)" "scanning (7 of 8)" "processing" "done"; do
  grep -q "panel: LED $m" "$T/daemon.log" || fail "the LED never showed $m"
done
ok "a press started a complete scan $dir; the LED went scanning, processing, done"

# a long press during the next scan aborts it, the table stopped first (settle_ms
# keeps each stop longer than a long press, so the scan is still capturing)
printf 'drive GPIO5 0\nsleep 100\ndrive GPIO5 1\n' >&3
wait_log "panel: button: starting a scan" 5 2
wait_log "frame 0 (1 of 8)" 30 2
printf 'drive GPIO5 0\nsleep 1000\nsleep 700\ndrive GPIO5 1\n' >&3
wait_log "panel: long press: aborting the scan" 10
wait_log "aborted: long press on the button" 5
wait_log "scan incomplete: " 5
grep -q "panel: LED idle" "$T/daemon.log" || fail "the LED did not go back to idle after the abort"
ok "a long press aborted the running scan"

# a long press when idle homes the table
sleep 0.5
printf 'drive GPIO5 0\nsleep 1000\nsleep 700\ndrive GPIO5 1\n' >&3
wait_log "panel: long press: homing the table" 10
ok "a long press when idle homes the table"

kill -TERM $pid; wait $pid || fail "the daemon did not stop cleanly"
exec 3>&-
grep -E "ERROR|error:" "$T/daemon.log" && fail "errors in the daemon's log"
ok "stopped cleanly"

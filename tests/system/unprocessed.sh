#!/bin/bash
# "The frames were taken" and "the scan was processed" are two things: a scan
# whose every frame is on disk but whose mosaic failed (here the camera sees
# nothing: a covered lens) is complete, says "processed": false and why in
# scan.json, counts in status_t's scans_unprocessed, and makes the client
# and --scan-once exit 5, not 0; a good scan says "processed": true.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

json() { python3 -c "import json,sys; print(json.load(open(sys.argv[1]))$2)" "$1"; }

# --scan-once, a good scan and a covered lens
make_config "$T/good.conf" sim_turntable.time_scale=100 store.fsync=false
dir=$("$DAEMON" --config "$T/good.conf" --set lcm.url=memq:// --scan-once 2>"$T/good.log") ||
  { cat "$T/good.log"; fail "a good scan did not exit 0"; }
[ "$(json "$dir/scan.json" "['processed']")" = True ] || fail "a good scan is not processed: $(cat "$dir/scan.json")"
ok "a good scan: complete and processed, exit 0"

make_config "$T/covered.conf" sim_turntable.time_scale=100 store.fsync=false sim.amplitude_gain=1
rc=0; dir=$("$DAEMON" --config "$T/covered.conf" --set lcm.url=memq:// --scan-once 2>"$T/covered.log") || rc=$?
[ $rc = 5 ] || { cat "$T/covered.log"; fail "--scan-once of an unprocessed scan exits $rc, not 5"; }
[ "$(json "$dir/scan.json" "['complete']")" = True ] && [ "$(json "$dir/scan.json" "['processed']")" = False ] ||
  fail "scan.json: $(cat "$dir/scan.json")"
json "$dir/scan.json" "['processing_error']" | grep -q "^mosaic: .*usable pose" || fail "no processing_error: $(cat "$dir/scan.json")"
grep -q "scan complete, not processed" "$T/covered.log" || fail "the log says: $(tail -3 "$T/covered.log")"
"$CLI" info "$dir" >"$T/info.txt" 2>&1 || { cat "$T/info.txt"; fail "info refused the unprocessed scan"; }
grep -q "^processed: no: mosaic: " "$T/info.txt" || fail "info does not say it is unprocessed: $(cat "$T/info.txt")"
ok "--scan-once of a covered lens: exit 5, $(json "$dir/scan.json" "['processing_error']")"

# the client against the running daemon
"$DAEMON" --config "$T/covered.conf" 2>"$T/daemon.log" &
dpid=$!
cleanup_hooks+=("kill $dpid 2>/dev/null")
for _ in $(seq 50); do grep -q "commands: on" "$T/daemon.log" && break; sleep 0.1; done
rc=0; "$CLI" scan --config "$T/covered.conf" --json >"$T/scan.json" 2>"$T/scan.err" || rc=$?
[ $rc = 5 ] || fail "tofmosaic scan of an unprocessed scan exits $rc, not 5: $(cat "$T/scan.json" "$T/scan.err")"
[ "$(json "$T/scan.json" "['complete']")" = True ] && [ "$(json "$T/scan.json" "['processed']")" = False ] ||
  fail "tofmosaic scan --json: $(cat "$T/scan.json")"
rc=0; "$CLI" scan --config "$T/covered.conf" >"$T/scan.txt" 2>&1 || rc=$?
[ $rc = 5 ] && grep -q "captured, NOT PROCESSED: 8/8 frames" "$T/scan.txt" && grep -q "tofmosaic process" "$T/scan.txt" ||
  fail "tofmosaic scan: exit $rc: $(cat "$T/scan.txt")"
"$CLI" status --config "$T/covered.conf" --json >"$T/status.json"
[ "$(json "$T/status.json" "['scans_unprocessed']")" = 2 ] && [ "$(json "$T/status.json" "['scans_completed']")" = 2 ] ||
  fail "status: $(cat "$T/status.json")"
kill -TERM $dpid; rc=0; wait $dpid || rc=$?
[ $rc = 0 ] || fail "the daemon exited $rc on SIGTERM"
! grep -q "Sanitizer\|runtime error" "$T/daemon.log" || { cat "$T/daemon.log"; fail "the daemon's sanitizer report"; }
ok "tofmosaic scan: exit 5, '$(grep "NOT PROCESSED" "$T/scan.txt")'; status counts 2 of 2 completed scans unprocessed"

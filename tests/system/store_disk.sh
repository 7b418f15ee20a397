#!/bin/bash
# Scans on disk, on a real small file system: a tmpfs of a few MB as
# store.root, inside a private mount namespace. A scan that cannot fit fails
# with a status naming the file and the free space, leaves scan.json
# incomplete and no temporary file, and the daemon scans again once there is
# room; retention keeps the newest [store] keep_scans and frees room for
# [store] min_free_mb, never touching what is not a scan; with no room left
# the start is refused on status.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

if [ "${TM_IN_MOUNTNS:-}" != 1 ]; then
  prop=$(mountns_propagation)
  if [ -z "$prop" ]; then
    echo "SKIP: no mount namespace of its own here (unshare -m failed: needs CAP_SYS_ADMIN;" \
         "or its mounts would reach this namespace); the disk-full and retention test did not run"
    exit 77
  fi
  rm -rf "$T"; trap - EXIT
  TM_IN_MOUNTNS=1 exec unshare -m --propagation "$prop" bash "$0" "$@"
fi

S=$T/scans
mkdir -p "$S"
mount -t tmpfs -o size=16m tofmosaic-test "$S" || fail "cannot mount a tmpfs on $S"
cleanup_hooks+=("umount -l '$S'")
# what is not a scan, which retention must leave alone
mkdir "$S/notes" "$S/other" "$T/elsewhere"
echo "the operator's" >"$S/notes/readme.txt"
echo '{"format": "something-else"}' >"$S/other/scan.json"
ln -s "$T/elsewhere" "$S/link"

conf() { make_config "$T/store.conf" store.fsync=true "$@"; }
conf store.keep_scans=0 store.min_free_mb=0
"$DAEMON" --config "$T/store.conf" 2>"$T/daemon.log" &
pid=$!
cleanup_hooks+=("kill $pid 2>/dev/null")
# the camera is opened after the signals are blocked for the loop's signalfd
for _ in $(seq 100); do grep -q "camera" "$T/daemon.log" 2>/dev/null && break; sleep 0.05; done

ends() { grep -c "scan complete:\|scan incomplete:" "$T/daemon.log" || true; }
# Starts a scan with SIGUSR1 and waits until it has ended (or was refused).
scan() {
  local n0; n0=$(ends)
  local r0; r0=$(grep -c "scan refused" "$T/daemon.log" || true)
  kill -USR1 $pid
  for _ in $(seq 300); do
    [ "$(ends)" -gt "$n0" ] && return 0
    [ "$(grep -c "scan refused" "$T/daemon.log" || true)" -gt "$r0" ] && return 0
    sleep 0.1
  done
  cat "$T/daemon.log"; fail "the scan did not end in 30 s"
}
reload() { conf "$@"; kill -HUP $pid; sleep 0.3; }
scans() { find "$S" -mindepth 1 -maxdepth 1 -type d -name '20*' | sort; }
no_tmp() { ! find "$S" -name '*.tmp-*' | grep -q . || fail "temporary files left: $(find "$S" -name '*.tmp-*')"; }
alive() { kill -0 $pid 2>/dev/null || { cat "$T/daemon.log"; fail "the daemon died"; }; }
others_intact() {
  [ -f "$S/notes/readme.txt" ] && [ -f "$S/other/scan.json" ] && [ -L "$S/link" ] && [ -d "$T/elsewhere" ] ||
    fail "retention touched what is not a scan: $(ls -la "$S")"
}

# 1. a scan that fits
scan
first=$(scans | tail -1)
grep -q '"complete": true' "$first/scan.json" || fail "first scan incomplete: $(tail -5 "$T/daemon.log")"
[ -s "$first/bus.lcmlog" ] || fail "no bus.lcmlog"
no_tmp
used_k=$(df -k --output=used "$S" | tail -1)
ok "a scan fits: $(du -sh "$first" | cut -f1) in $first"

# 2. a disk that fills up during the scan: 1 MB left, a scan needs 3.4
mount -o remount,size=$((used_k + 1024))k "$S"
start_logger "$T/full.lcmlog"
scan
stop_logger
alive
second=$(scans | tail -1)
[ "$second" != "$first" ] || fail "no second scan directory"
grep -q '"complete": false' "$second/scan.json" || fail "a scan that did not fit says complete"
no_tmp
grep -q "scan incomplete: $second" "$T/daemon.log" || fail "daemon log: $(tail -5 "$T/daemon.log")"
summary=$("$TOOLS/lcm_log_check" "$T/full.lcmlog") || fail "status check: $summary"
echo "$summary"
err=$(sed -n 's/^last_error: //p' <<<"$summary" | tail -1)
[[ $err == "store: $second/"*": No space left on device ("*" MB free on $S)" ]] ||
  fail "last_error does not say what could not be written and the free space: '$err'"
[[ $(head -1 <<<"$summary") == *",error,idle" ]] || fail "status should go error -> idle: $summary"
# the turntable stopped: no frame was taken after the failure
k=$(grep -c "scan $(basename "$second"): frame [0-9]*/" "$T/daemon.log" || true)
[ "$k" -lt 8 ] || fail "all 8 frames taken on a full disk?"
ok "disk full: $err; scan.json incomplete after $k frames, no temporary file, daemon idle"

# ... and when the frames fit but the registration and the mosaic do not
mount -o remount,size=$(( $(df -k --output=used "$S" | tail -1) + 2600 ))k "$S"
scan
alive
late=$(scans | tail -1)
grep -q '"complete": false' "$late/scan.json" || fail "a scan whose mosaic did not fit says complete"
no_tmp
err=$(grep "scan $(basename "$late"): store: " "$T/daemon.log" | tail -1)
[[ $err == *": No space left on device ("*" MB free on $S)" ]] || fail "late failure: '$err'"
ok "disk full later in the scan: ${err#*: store: }"

# 3. room again: the next scan completes
mount -o remount,size=64m "$S"
scan
third=$(scans | tail -1)
grep -q '"complete": true' "$third/scan.json" || fail "scan after the disk was freed: $(tail -5 "$T/daemon.log")"
"$TOOLS/lcm_log_check" --scan-log "$third/bus.lcmlog" "$third" >/dev/null || fail "bus.lcmlog of the third scan"
no_tmp
ok "space back: $third complete"

# 4. keep the newest 2: the first (complete) and second (incomplete, they
# count too) go before the scan, the late one after it
reload store.keep_scans=2 store.min_free_mb=0
scan
fourth=$(scans | tail -1)
grep -q '"complete": true' "$fourth/scan.json" || fail "fourth scan"
[ "$(scans | tr '\n' ' ')" = "$third $fourth " ] || fail "keep_scans = 2 left: $(scans | tr '\n' ' ')"
for gone in "complete scan $first" "incomplete scan $second" "incomplete scan $late"; do
  grep -q "removed $gone (\[store\] keep_scans = 2)" "$T/daemon.log" || fail "removal of $gone not logged"
done
others_intact
ok "keep_scans = 2: $(grep -c 'store: removed' "$T/daemon.log") removals logged, the rest untouched"

# 5. more free space asked for than the disk has: every scan goes to make
# room, and still the start is refused, on status
reload store.keep_scans=0 store.min_free_mb=100
start_logger "$T/refused.lcmlog"
scan
stop_logger
alive
[ -z "$(scans)" ] || fail "scans left after making room: $(scans)"
grep -q "removed complete scan $third (under \[store\] min_free_mb = 100)" "$T/daemon.log" || fail "removal of $third not logged"
others_intact
summary=$("$TOOLS/lcm_log_check" "$T/refused.lcmlog") || fail "status check: $summary"
err=$(sed -n 's/^last_error: //p' <<<"$summary" | tail -1)
[[ $err == "scan refused: store: $S: "*" MB free, [store] min_free_mb = 100, and no older scan is left to remove" ]] ||
  fail "refusal not on status: '$err'"
ok "min_free_mb = 100 on a 64 MB disk: $err"

kill -TERM $pid
rc=0; wait $pid || rc=$?
[ $rc = 0 ] || fail "daemon exit $rc"
grep -q "ERROR\|AddressSanitizer" "$T/daemon.log" && fail "sanitizer: $(grep -m3 'ERROR' "$T/daemon.log")"
ok "the daemon ran six scans and a refusal and stopped cleanly"

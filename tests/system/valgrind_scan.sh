#!/bin/bash
# The daemon's scan path under valgrind memcheck (issue 7): tofmosaicd with
# the simulated parts started under valgrind, a scan run by `tofmosaic scan`
# over LCM (commands, capture, registration in the worker, loop closure,
# mosaic, store, event log), a status request, SIGTERM. No invalid read or
# write, no use of uninitialised memory, no definite leak: valgrind's exit
# code says so. (The ASan tree is checked by ASan itself: valgrind cannot
# run ASan binaries.)
# tests/run: plain tree only (valgrind cannot run ASan binaries)
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

case $BUILD in *san*) echo "SKIP: valgrind cannot run ASan binaries: the plain tree's run is the valgrind one"; exit 77 ;; esac
command -v valgrind >/dev/null || fail "valgrind is missing (tools/install-deps installs it)"
# generous timeouts: valgrind is 20-50x slower, and the other tree's tests run beside it
make_config "$T/v.conf" sim_turntable.time_scale=100 store.fsync=false turntable.home_timeout_s=600 turntable.move_timeout_s=600
valgrind --suppressions=tests/system/valgrind.supp --error-exitcode=99 --leak-check=full --errors-for-leak-kinds=definite --show-leak-kinds=definite \
  --log-file="$T/valgrind.log" "$DAEMON" --config "$T/v.conf" 2>"$T/daemon.log" &
VPID=$!
cleanup_hooks+=("kill $VPID 2>/dev/null")
for _ in $(seq 300); do "$CLI" status --config "$T/v.conf" --timeout 1 >/dev/null 2>&1 && break; sleep 0.2; done
"$CLI" scan --config "$T/v.conf" --timeout 300 >"$T/scan.txt" 2>&1 || { cat "$T/scan.txt"; fail "scan under valgrind"; }
"$CLI" status --config "$T/v.conf" --timeout 30 >/dev/null || fail "status under valgrind"
kill -TERM $VPID
rc=0; wait $VPID || rc=$?
[ $rc = 0 ] || { cat "$T/valgrind.log"; fail "valgrind: exit $rc"; }
grep -q "ERROR SUMMARY: 0 errors" "$T/valgrind.log" || { cat "$T/valgrind.log"; fail "valgrind reported errors"; }
ok "a scan under valgrind memcheck: $(grep -m1 complete "$T/scan.txt"); $(grep -o 'ERROR SUMMARY: [0-9]* errors' "$T/valgrind.log"), $(grep -o 'definitely lost: [0-9,]* bytes' "$T/valgrind.log" || echo 'no definite leak')"

#!/bin/bash
# The daemon's command line and config errors: bad files stop it with
# FILE:LINE and the key; --print-config round-trips; SIGTERM mid-scan stops
# within 2 s and leaves the scan marked incomplete.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

"$DAEMON" --version | grep -q '^tofmosaicd [0-9]' || fail "--version"
"$DAEMON" --help | grep -q -- '--scan-once' || fail "--help"
rc=0; "$DAEMON" --bogus 2>/dev/null || rc=$?; [ $rc = 2 ] || fail "unknown option exit $rc"

printf '[scan]\nstops = 8\nsettle_ms = fast\n' >"$T/bad.conf"
rc=0; "$DAEMON" --config "$T/bad.conf" --print-config >"$T/out" 2>"$T/err" || rc=$?
[ $rc != 0 ] || fail "bad value accepted"
grep -q "$T/bad.conf:3" "$T/err" || fail "error does not name file:line: $(cat "$T/err")"
grep -q "settle_ms" "$T/err" || fail "error does not name the key: $(cat "$T/err")"
ok "bad value: $(cat "$T/err")"

printf '[scan]\nstops = 8\n[sim]\nnoise_mmm = 4\n' >"$T/bad2.conf"
rc=0; "$DAEMON" --config "$T/bad2.conf" 2>"$T/err" || rc=$?
[ $rc != 0 ] && grep -q "bad2.conf:4" "$T/err" && grep -q "noise_mmm" "$T/err" || fail "unknown key: $(cat "$T/err")"
ok "unknown key: $(cat "$T/err")"

printf '[scan]\nstops = 100000\n' >"$T/bad3.conf"
rc=0; "$DAEMON" --config "$T/bad3.conf" 2>"$T/err" || rc=$?
[ $rc != 0 ] && grep -q "bad3.conf:2" "$T/err" || fail "out of range: $(cat "$T/err")"
ok "out of range: $(cat "$T/err")"

# a FIFO where the secret should be: a clear error at once, no hang in open()
mkfifo "$T/fifo"
make_config "$T/fifo.conf" lcm.url=memq:// commands.network=true "commands.secret_file=$T/fifo"
rc=0; timeout 20 "$DAEMON" --config "$T/fifo.conf" --scan-once >/dev/null 2>"$T/err" || rc=$?
[ $rc = 1 ] && grep -q "secret_file $T/fifo: not a regular file" "$T/err" || fail "a FIFO secret: exit $rc: $(cat "$T/err")"
ok "a FIFO secret: $(grep -o 'commands:.*' "$T/err")"
# a key too regular to be random is refused, naming why
printf 'aaaaaaaaaaaaaaaa\n' >"$T/weak" && chmod 600 "$T/weak"
make_config "$T/weak.conf" lcm.url=memq:// commands.network=true "commands.secret_file=$T/weak"
rc=0; timeout 20 "$DAEMON" --config "$T/weak.conf" --scan-once >/dev/null 2>"$T/err" || rc=$?
[ $rc = 1 ] && grep -q "too little entropy to be random" "$T/err" || fail "a weak secret: exit $rc: $(cat "$T/err")"
ok "a weak secret: $(grep -o 'the secret has.*bits' "$T/err")"

rc=0; "$DAEMON" --config "$T/missing.conf" 2>"$T/err" || rc=$?
[ $rc != 0 ] && grep -q "missing.conf" "$T/err" || fail "missing file: $(cat "$T/err")"

# --print-config output is itself a config that loads to the same values
make_config "$T/demo.conf"
"$DAEMON" --config "$T/demo.conf" --print-config >"$T/p1.conf"
"$DAEMON" --config "$T/p1.conf" --print-config >"$T/p2.conf"
cmp -s "$T/p1.conf" "$T/p2.conf" || fail "--print-config does not round-trip"
grep -q "^root = $T/scans" "$T/p1.conf" || fail "--print-config lost store.root"
ok "--print-config round-trips"

# SIGTERM in the middle of a scan: out within 2 s, scan left incomplete
make_config "$T/slow.conf" sim_turntable.time_scale=1 scan.stops=8
"$DAEMON" --config "$T/slow.conf" --scan-once >"$T/dir" 2>"$T/daemon.log" &
pid=$!
for _ in $(seq 50); do [ -n "$(ls "$T/scans" 2>/dev/null)" ] && break; sleep 0.1; done
sleep 1
t0=$(date +%s%N)
kill -TERM $pid
rc=0; wait $pid || rc=$?
ms=$(( ($(date +%s%N) - t0) / 1000000 ))
[ $rc = 1 ] || fail "SIGTERM mid-scan: exit $rc, expected 1 (scan incomplete)"
[ $ms -lt 2000 ] || fail "took $ms ms to stop"
dir=$(ls -d "$T"/scans/*)
grep -q '"complete": false' "$dir/scan.json" || fail "interrupted scan not marked incomplete"
! ls "$dir" "$dir/frames" | grep -q '\.tmp-' || fail "temporary files left behind"
"$CLI" info "$dir" | grep -q INCOMPLETE || fail "tofmosaic info does not flag the incomplete scan"
ok "SIGTERM: stopped in $ms ms, scan incomplete and readable"

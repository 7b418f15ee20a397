#!/bin/bash
# tofmosaic selftest: a box whose parts work passes every check; a part that
# fails is named with a fix and the exit code says so; bad arguments and a
# bad config are usage errors. (The hardware backends' own failures are
# tested with their stand-ins in their own tests.)
. "$(dirname "$0")/lib.bash"

make_config "$T/box.conf" sim_turntable.time_scale=100
"$CLI" selftest --config "$T/box.conf" >"$T/out" || fail "selftest of the simulated box: $(cat "$T/out")"
grep -q '^PASS  camera .*176x144 frame' "$T/out" || fail "no camera line: $(cat "$T/out")"
grep -q '^PASS  turntable .*homed in .* deg move' "$T/out" || fail "no turntable line: $(cat "$T/out")"
grep -q '^[0-9]* passed, 0 failed$' "$T/out" || fail "no summary: $(cat "$T/out")"
ok "simulated box passes: $(tail -1 "$T/out")"

"$CLI" selftest --config "$T/box.conf" --only turntable --no-motion >"$T/out" || fail "--no-motion"
grep -q '^PASS  turntable .*not moved' "$T/out" && ! grep -q '^PASS  camera' "$T/out" ||
  fail "--only turntable --no-motion: $(cat "$T/out")"
ok "--only and --no-motion"

# a part that cannot work: the backend's reason, a fix, exit 1, the other parts still checked
rc=0; "$CLI" selftest --config "$T/box.conf" --set turntable.backend=modbus --set modbus.host=127.0.0.1 \
  --set modbus.port=1 >"$T/out" 2>&1 || rc=$?
if grep -q 'unknown section' "$T/out"; then  # a build without the modbus keys: use any failing part
  rc=0; "$CLI" selftest --config "$T/box.conf" --set turntable.backend=gpio >"$T/out" 2>&1 || rc=$?
fi
[ $rc = 1 ] || fail "a failing part exits $rc: $(cat "$T/out")"
grep -q '^FAIL  turntable ' "$T/out" && grep -q '^ *fix: ' "$T/out" || fail "no FAIL line with a fix: $(cat "$T/out")"
grep -q '^PASS  camera ' "$T/out" || fail "the camera was not checked after the turntable failed"
ok "failing part named with a fix: $(grep -A1 '^FAIL' "$T/out" | tr -s ' ' | tr '\n' ' ')"

rc=0; "$CLI" selftest --only lens >/dev/null 2>&1 || rc=$?; [ $rc = 2 ] || fail "bad --only exits $rc"
printf '[scan]\nstops = many\n' >"$T/bad.conf"
rc=0; "$CLI" selftest --config "$T/bad.conf" 2>"$T/err" || rc=$?
[ $rc = 2 ] && grep -q 'bad.conf:2' "$T/err" || fail "bad config: rc $rc $(cat "$T/err")"
ok "usage errors exit 2"

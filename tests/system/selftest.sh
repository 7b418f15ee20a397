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
rc=0; "$CLI" selftest --config "$T/box.conf" --set turntable.backend=modbus --set modbus.transport=tcp \
  --set modbus.host=127.0.0.1 --set modbus.port=1 >"$T/out" 2>&1 || rc=$?
[ $rc = 1 ] || fail "a failing part exits $rc: $(cat "$T/out")"
grep -q '^FAIL  turntable ' "$T/out" && grep -q '^ *fix: ' "$T/out" || fail "no FAIL line with a fix: $(cat "$T/out")"
grep -q '^PASS  camera ' "$T/out" || fail "the camera was not checked after the turntable failed"
ok "failing part named with a fix: $(grep -A1 '^FAIL' "$T/out" | tr -s ' ' | tr '\n' ' ')"

# a camera that answers with nothing in range (a covered lens) fails: its frames cannot make a scan
rc=0; "$CLI" selftest --config "$T/box.conf" --only camera --set sim.amplitude_gain=1 >"$T/out" 2>&1 || rc=$?
[ $rc = 1 ] && grep -q '^FAIL  camera .*no usable depth' "$T/out" && grep -q 'fix: take the cap off the lens' "$T/out" ||
  fail "a camera with no valid depth: exit $rc: $(cat "$T/out")"
ok "a camera with no valid depth fails: $(grep '^FAIL' "$T/out" | tr -s ' ')"

# the panel on the fake chip: the button reads, the LED toggles and reads back
"$CLI" selftest --config "$T/box.conf" --only panel --set panel.chip=fake:box --set panel.button_line=3 \
  --set panel.led_line=4 >"$T/out" || fail "panel: $(cat "$T/out")"
grep -q '^PASS  panel .*button fake:box:3 reads released; LED fake:box:4 toggled' "$T/out" || fail "panel: $(cat "$T/out")"
"$CLI" selftest --config "$T/box.conf" --only panel >"$T/out" && grep -q '^SKIP  panel' "$T/out" ||
  fail "no panel configured is not a skip: $(cat "$T/out")"
rc=0; "$CLI" selftest --config "$T/box.conf" --only panel --set panel.chip=/dev/gpiochip77 >"$T/out" || rc=$?
[ $rc = 1 ] && grep -q 'gpiochip77' "$T/out" && grep -q 'fix: ' "$T/out" || fail "missing chip: $(cat "$T/out")"
ok "panel: fake chip passes, no panel skips, a missing chip fails with a fix"

rc=0; "$CLI" selftest --only lens >/dev/null 2>&1 || rc=$?; [ $rc = 2 ] || fail "bad --only exits $rc"
printf '[scan]\nstops = many\n' >"$T/bad.conf"
rc=0; "$CLI" selftest --config "$T/bad.conf" 2>"$T/err" || rc=$?
[ $rc = 2 ] && grep -q 'bad.conf:2' "$T/err" || fail "bad config: rc $rc $(cat "$T/err")"
ok "usage errors exit 2"

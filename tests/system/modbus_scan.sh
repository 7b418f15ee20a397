#!/bin/bash
# tofmosaicd --scan-once with the Modbus turntable against the pymodbus drive
# emulator (tests/modbus/drive_emulator.py): an Oriental AZ over loopback TCP
# and a CiA-402 drive over RTU on a socat pty pair each carry a whole scan;
# an alarm raised in the middle of a scan stops it with the alarm named in
# the log, and the frames already written stay on disk.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

PY=$(tests/modbus/pyenv) || fail "no Python with pymodbus (tests/modbus/pyenv)"
EMU=tests/modbus/drive_emulator.py

emu_pid=
stop_emulator() { [ -z "$emu_pid" ] || { kill "$emu_pid" 2>/dev/null; wait "$emu_pid" 2>/dev/null || true; emu_pid=; }; }
cleanup_hooks+=("stop_emulator")
start_emulator() { # ARGS...: waits until it serves
  rm -f "$T/ready"
  "$PY" "$EMU" --ctl "$T/ctl" --ready "$T/ready" "$@" 2>"$T/emulator.log" &
  emu_pid=$!
  for _ in $(seq 100); do [ -s "$T/ready" ] && return 0; sleep 0.1; done
  cat "$T/emulator.log"; fail "the emulator did not start"
}
ctl() { printf '%s\n' "$*" | socat - "UNIX-CONNECT:$T/ctl"; }
emu_field() { ctl status | python3 -c "import json,sys; print(json.load(sys.stdin)['$1'])"; }

check_scan() { # DIR
  local dir=$1
  [ -d "$dir" ] || fail "daemon printed '$dir', not a directory"
  grep -q '"complete": true' "$dir/scan.json" || fail "scan.json not complete"
  [ "$(ls "$dir/frames" | wc -l)" = 24 ] || fail "expected 24 PNGs, found $(ls "$dir/frames" | wc -l)"
  "$CLI" info "$dir" >"$T/info.txt" || { cat "$T/info.txt"; fail "tofmosaic info refused the scan"; }
  grep -q "8 frames, complete" "$T/info.txt" || fail "info: $(head -1 "$T/info.txt")"
  [ "$(grep -cv '^#' "$dir/poses.txt")" = 8 ] || fail "poses.txt should have 8 poses"
}

# --- Oriental AZ over Modbus TCP ------------------------------------------
start_emulator --profile oriental-az --tcp 0
port=$(cat "$T/ready")
make_config "$T/az.conf" turntable.backend=modbus turntable.speed_dps=90 turntable.accel_dps2=360 \
  modbus.profile=oriental-az modbus.transport=tcp modbus.host=127.0.0.1 modbus.port="$port"
dir=$("$DAEMON" --config "$T/az.conf" --scan-once 2>"$T/daemon-az.log") || { cat "$T/daemon-az.log"; fail "AZ scan failed"; }
check_scan "$dir"
az_dir=$dir
# the drive homed, made the moves and ended at the last stop: 70° = 1944 steps
[ "$(emu_field homed)" = True ] || fail "the drive was never homed"
[ "$(emu_field position)" = 1944 ] || fail "the drive ended at $(emu_field position) steps, not 1944"
[ "$(emu_field moves)" -ge 8 ] || fail "the drive made $(emu_field moves) moves"
ok "oriental-az over TCP: a complete 8-frame scan, the drive at 70° (1944 steps) after $(emu_field moves) moves"
stop_emulator

# --- CiA-402 over Modbus RTU on a pty pair ----------------------------------
socat -d -d "pty,raw,echo=0,link=$T/drive" "pty,raw,echo=0,link=$T/client" 2>"$T/socat.log" &
socat_pid=$!
cleanup_hooks+=("kill $socat_pid 2>/dev/null")
for _ in $(seq 50); do [ -e "$T/client" ] && [ -e "$T/drive" ] && break; sleep 0.1; done
[ -e "$T/client" ] || fail "socat made no pty pair"
start_emulator --profile cia402 --rtu "$T/drive" --slave 3
make_config "$T/cia.conf" turntable.backend=modbus turntable.speed_dps=90 turntable.accel_dps2=360 \
  modbus.profile=cia402 modbus.transport=rtu modbus.device="$T/client" modbus.parity=none \
  modbus.baud=115200 modbus.slave=3 modbus.serial_mode=rs485
dir=$("$DAEMON" --config "$T/cia.conf" --scan-once 2>"$T/daemon-cia.log") || { cat "$T/daemon-cia.log"; fail "CiA-402 scan failed"; }
check_scan "$dir"
grep -q "setting rs485 mode: .*, ignoring" "$T/daemon-cia.log" || fail "the failed RS-485 ioctl on the pty was not logged"
[ "$(emu_field position)" = 1944 ] || fail "the drive ended at $(emu_field position) steps, not 1944"
[ "$(emu_field device_state)" = "operation enabled" ] || fail "drive state: $(emu_field device_state)"
ok "cia402 over RTU (slave 3, a pty pair): a complete 8-frame scan; RS-485 mode refused by the pty, logged"
stop_emulator

# --- an alarm in the middle of a scan ---------------------------------------
start_emulator --profile oriental-az --tcp 0
port=$(cat "$T/ready")
make_config "$T/alarm.conf" turntable.backend=modbus turntable.speed_dps=20 turntable.accel_dps2=360 \
  modbus.profile=oriental-az modbus.transport=tcp modbus.host=127.0.0.1 modbus.port="$port"
# homing is the first motion, the move to stop 0 (0°) the second: the third
# (to 10°, half a second at 20°/s) is where the drive raises the alarm,
# 0.2 s into it
ctl inmove 0x30 $(( $(emu_field moves) + 3 )) 0.2 >/dev/null
if dir=$("$DAEMON" --config "$T/alarm.conf" --scan-once 2>"$T/daemon-alarm.log"); then
  fail "the scan went on through a drive alarm"
fi
grep -q "turntable modbus: drive alarm 0x30: overload" "$T/daemon-alarm.log" || { cat "$T/daemon-alarm.log"; fail "the alarm is not named in the log"; }
[ -d "$dir" ] || fail "no scan directory for the failed scan"
grep -q '"complete": false' "$dir/scan.json" || fail "the failed scan is not marked incomplete"
[ -s "$dir/frames/0000_depth.png" ] || fail "the frame taken before the alarm was lost"
ok "drive alarm mid-scan: '$(grep -o 'drive alarm 0x30: overload' "$T/daemon-alarm.log" | head -1)', scan kept and marked incomplete"

# --- an alarm while the table is at a stop ---------------------------------
# Raised after the drive said "in position", while the table settles (the
# scan polls the drive only while it moves, so this is what it must read
# again): the stop's frame is not kept and the scan is not complete, at the
# first, a middle and the last stop, over TCP and over RTU.
alarm_at_stop() { # CONF STOP LABEL [WHEN DELAY_S]: WHEN settling (default) or capturing
  local conf=$1 k=$2 label=$3 when=${4:-settling} delay=${5:-0.3} dir
  ctl alarm 0 now >/dev/null
  # homing is motion 1 of the scan, the move to stop 0 motion 2: the drive
  # raises the alarm DELAY s after motion k + 2 has ended, in the settle
  # (0.8 s) or the grab that follows it; the drive itself keeps the time,
  # so no watcher races the settle on a loaded machine
  local base; base=$(emu_field moves)
  ctl arrival 0x30 $((base + k + 2)) "$delay" >/dev/null
  if dir=$("$DAEMON" --config "$conf" --scan-once 2>"$T/daemon-stop$k.log"); then
    cat "$T/daemon-stop$k.log"; fail "$label: the scan ended complete through an alarm at stop $k"
  fi
  [ "$(emu_field alarm)" = 48 ] || fail "$label: the alarm was never raised at stop $k"
  grep -q "turntable modbus: $when at stop $k: drive alarm 0x30: overload; the stop's frame is not kept" "$T/daemon-stop$k.log" ||
    { cat "$T/daemon-stop$k.log" >&2; fail "$label: the alarm $when at stop $k is not named in the log"; }
  grep -q '"complete": false' "$dir/scan.json" || fail "$label: an alarm at stop $k left scan.json complete"
  [ "$(ls "$dir/frames" | grep -c '_depth.png$')" = "$k" ] ||
    fail "$label: alarm at stop $k: $(ls "$dir/frames" | grep -c '_depth.png$') frames kept, not $k"
}
make_config "$T/stop.conf" turntable.backend=modbus turntable.speed_dps=90 turntable.accel_dps2=360 \
  scan.settle_ms=800 modbus.profile=oriental-az modbus.transport=tcp modbus.host=127.0.0.1 modbus.port="$port"
for k in 0 4 7; do alarm_at_stop "$T/stop.conf" $k "oriental-az over TCP"; done
ok "oriental-az over TCP: an alarm while settling at the first, a middle and the last stop fails the scan, that stop's frame not kept"
# an alarm in the grab itself: a replayed camera at 0.5 frames/s takes
# its frame about 1.7 s after the table arrives (the frame is due 2 s after
# the last one) and no settle comes first, so an alarm the drive raises 0.5 s after arrival
# strikes while the camera grabs; only the read after the grab can see it
make_config "$T/grab.conf" turntable.backend=modbus turntable.speed_dps=90 turntable.accel_dps2=360 \
  scan.settle_ms=0 camera.backend=replay replay.scan_dir="$az_dir" replay.rate_hz=0.5 \
  modbus.profile=oriental-az modbus.transport=tcp modbus.host=127.0.0.1 modbus.port="$port"
alarm_at_stop "$T/grab.conf" 2 "oriental-az over TCP" capturing 0.5
ok "oriental-az over TCP: an alarm while the camera grabs at a stop fails the scan, that stop's frame not kept"

# --- a drive that answers nothing -----------------------------------------
ctl alarm 0 now >/dev/null   # (a reset drive for the next scan)
ctl silent on >/dev/null
start=$(date +%s%N)
if "$DAEMON" --config "$T/alarm.conf" --scan-once >/dev/null 2>"$T/daemon-silent.log"; then
  fail "a scan started on a silent drive"
fi
took_ms=$(( ($(date +%s%N) - start) / 1000000 ))
grep -q "turntable modbus: home: read status 0x007E: no answer (3 tries)" "$T/daemon-silent.log" ||
  { cat "$T/daemon-silent.log"; fail "the silent drive is not named in the log"; }
ok "silent drive: '$(grep -o 'home: read status.*' "$T/daemon-silent.log" | head -1)' (daemon exited after $took_ms ms)"

# --- an alarm at a stop over RTU (an AZ on the pty pair) ---------------------
stop_emulator
start_emulator --profile oriental-az --rtu "$T/drive" --slave 1
make_config "$T/stop-rtu.conf" turntable.backend=modbus turntable.speed_dps=90 turntable.accel_dps2=360 \
  scan.settle_ms=800 modbus.profile=oriental-az modbus.transport=rtu modbus.device="$T/client" \
  modbus.parity=none modbus.baud=115200 modbus.slave=1
for k in 0 4 7; do alarm_at_stop "$T/stop-rtu.conf" $k "oriental-az over RTU"; done
ok "oriental-az over RTU: an alarm while settling at the first, a middle and the last stop fails the scan, that stop's frame not kept"

# --- an alarm between scans shows in the status ------------------------------
ctl alarm 0 now >/dev/null
"$DAEMON" --config "$T/stop-rtu.conf" 2>"$T/daemon-idle.log" &
dpid=$!
cleanup_hooks+=("kill $dpid 2>/dev/null")
for _ in $(seq 50); do grep -q "commands: on" "$T/daemon-idle.log" && break; sleep 0.1; done
turntable_part() { "$CLI" status --config "$T/stop-rtu.conf" --json |
  python3 -c "import json,sys; print([p['health'] + ' ' + p['detail'] for p in json.load(sys.stdin)['parts'] if p['name'] == 'turntable'][0])"; }
[[ $(turntable_part) == ok* ]] || fail "idle turntable not ok before the alarm: $(turntable_part)"
ctl alarm 0x30 now >/dev/null
seen=
for _ in $(seq 40); do   # the daemon reads the idle table every 5 s
  p=$(turntable_part) || true
  [[ $p == *"drive alarm 0x30: overload"* ]] && { seen=$p; break; }
  sleep 0.25
done
[ -n "$seen" ] || { cat "$T/daemon-idle.log"; fail "an alarm between scans never showed in the status: $(turntable_part 2>&1)"; }
# tofmosaic home names the drive's reason, not an errno's
ctl silent on >/dev/null
rc=0; "$CLI" home --config "$T/stop-rtu.conf" --timeout 10 >"$T/home.out" 2>&1 || rc=$?
ctl silent off >/dev/null
[ $rc = 1 ] && grep -q "turntable modbus: home: read status 0x007E: no answer" "$T/home.out" ||
  fail "tofmosaic home on a silent drive: exit $rc: $(cat "$T/home.out")"
ok "tofmosaic home on a silent drive: $(grep -o 'turntable modbus: home:.*' "$T/home.out" | head -1)"
kill -TERM $dpid; rc=0; wait $dpid || rc=$?
! grep -q "Sanitizer\|runtime error" "$T/daemon-idle.log" || { cat "$T/daemon-idle.log"; fail "the daemon's sanitizer report"; }
[ $rc = 0 ] || fail "the idle daemon exited $rc on SIGTERM"
ok "an alarm between scans shows in the status: turntable $seen"

# --- selftest says what the drive says ---------------------------------------
ctl alarm 0x30 now >/dev/null
rc=0; "$CLI" selftest --config "$T/stop-rtu.conf" --only turntable --no-motion >"$T/st.out" 2>&1 || rc=$?
[ $rc = 1 ] && grep -q '^FAIL  turntable  *modbus: drive alarm 0x30: overload' "$T/st.out" &&
  grep -q 'fix: the drive is in alarm' "$T/st.out" || fail "selftest of a drive in alarm: exit $rc: $(cat "$T/st.out")"
ok "selftest of a drive in alarm: $(grep '^FAIL' "$T/st.out")"
ctl alarm 0 now >/dev/null
ctl alarm 0x62 0.05 >/dev/null    # into the homing: the AZ's return-to-home error
rc=0; "$CLI" selftest --config "$T/stop-rtu.conf" --only turntable >"$T/st.out" 2>&1 || rc=$?
[ $rc = 1 ] && grep -q '^FAIL  turntable  *modbus: homing failed: drive alarm 0x62: return-to-home operation error; ZHOME returns to the home set on the drive: set it once with P-PRESET' "$T/st.out" &&
  grep -q 'fix: ZHOME returns to the home preset on the drive: set it once (P-PRESET' "$T/st.out" ||
  fail "selftest of a failed ZHOME: exit $rc: $(cat "$T/st.out")"
ok "selftest of a failed ZHOME: $(grep '^FAIL' "$T/st.out")"
ctl alarm 0 now >/dev/null
ctl silent on >/dev/null
rc=0; "$CLI" selftest --config "$T/stop-rtu.conf" --only turntable >"$T/st.out" 2>&1 || rc=$?
ctl silent off >/dev/null
[ $rc = 1 ] && grep -q '^FAIL  turntable  *modbus: .*no answer' "$T/st.out" && grep -q 'fix: the drive did not answer' "$T/st.out" &&
  ! grep -q 'Input/output error\|Protocol error' "$T/st.out" || fail "selftest of a silent drive: exit $rc: $(cat "$T/st.out")"
ok "selftest of a silent drive: $(grep '^FAIL' "$T/st.out")"

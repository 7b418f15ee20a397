#!/bin/bash
# Commands over LCM and the tofmosaic client, signed with the test's key as
# a box's are. On the local URL (ttl=0): `tofmosaic scan` end to end,
# overrides, an unsigned start refused, start while busy, abort mid-scan,
# malformed bytes and out-of-range fields refused with the reason on status
# and nothing changed, list/status/watch, exit 3 without a daemon. On a
# network URL (ttl=1): refused with [commands] network = false; a daemon
# without its key runs and refuses every command but a status request;
# unsigned, wrongly signed, stale and replayed commands are refused and a
# signed one runs; a secret file others can read stops the daemon.
# (Other users and hosts, replays across restarts: forged_commands.sh.)
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

SEND=$TOOLS/command_send
nscans() { ls "$T/scans" 2>/dev/null | wc -l; }
start_daemon() { # CONFIG LOG
  DLOG=$2
  "$DAEMON" --config "$1" 2>"$2" &
  pid=$!
  cleanup_hooks+=("kill $pid 2>/dev/null")
  for _ in $(seq 50); do
    grep -q "commands: on" "$2" && return 0
    kill -0 $pid 2>/dev/null || { cat "$2"; fail "the daemon died at start"; }
    sleep 0.1
  done
  cat "$2"; fail "the daemon did not subscribe to commands"
}
# a sanitizer's report in the daemon's log fails the test (build/san)
stop_daemon() {
  local rc=0; kill -TERM $pid; wait $pid || rc=$?
  ! grep -q "Sanitizer\|runtime error" "$DLOG" || { cat "$DLOG"; fail "the daemon's sanitizer report"; }
  [ $rc = 0 ] || { tail -n 20 "$DLOG"; fail "the daemon exited $rc on SIGTERM"; }
}
state() { "$CLI" status --config "$C" --json | python3 -c "import json,sys; print(json.load(sys.stdin)['$1'])"; }
expect_reply() { # WHAT PATTERN COMMAND_SEND_ARGS...
  local what=$1 pat=$2; shift 2
  out=$("$SEND" "$@") || fail "$what: no answer: $out"
  [[ $out == *"$pat"* ]] || fail "$what: expected '$pat' in the answer: $out"
  ok "$what: ${out#* * }"
}

# --- local URL -----------------------------------------------------------
C=$T/local.conf
make_config "$C" store.fsync=false sim_turntable.time_scale=4
start_daemon "$C" "$T/daemon.log"
"$CLI" status --config "$C" >"$T/status.txt" || fail "status: exit $?"
grep -q "^state *idle" "$T/status.txt" || fail "status: $(cat "$T/status.txt")"
ok "tofmosaic status: idle"

rc=0; "$CLI" scan --config "$C" >"$T/scan.txt" 2>&1 || rc=$?
[ $rc = 0 ] || { cat "$T/scan.txt" "$T/daemon.log"; fail "tofmosaic scan: exit $rc"; }
dir=$(sed -n 's/^directory //p' "$T/scan.txt")
[ -d "$dir" ] && grep -q '"complete": true' "$dir/scan.json" || fail "scan printed '$dir', not a complete scan"
preview=$(sed -n 's/^preview //p' "$T/scan.txt")
[ "$preview" = "$dir/mosaic/preview.png" ] && [ -s "$preview" ] || fail "no preview path: $(cat "$T/scan.txt")"
grep -q " 8/8 capturing\| 7/8 moving" "$T/scan.txt" || fail "no progress lines: $(cat "$T/scan.txt")"
grep -q "^registration: 13 pairs, [0-9]* flagged" "$T/scan.txt" || fail "scan does not say how it registered: $(cat "$T/scan.txt")"
"$CLI" info "$dir" | grep -q "8 frames, complete" || fail "tofmosaic info disagrees"
ok "tofmosaic scan: exit 0, $dir complete, preview $preview"

out=$("$CLI" scan --config "$C" --json --stops 3 --step 20 --projection planar) || fail "scan --json: exit $?: $out"
python3 - "$out" <<'PY' || fail "scan --json: $out"
import json, sys
j = json.loads(sys.argv[1])
assert j["complete"] and j["frames_done"] == 3 and j["frames_planned"] == 3, j
assert j["preview"].endswith("/mosaic/preview.png"), j
assert j["processed"] is True and j["registration"].startswith("registration: "), j
m = json.load(open(j["scan_dir"] + "/mosaic.json"))
assert m["projection"] == "planar", m["projection"]
PY
ok "tofmosaic scan --json with overrides: 3 stops of 20°, planar mosaic"

# start while busy, then abort mid-scan. 36 stops (a dozen seconds) so that
# the scan outlasts the four commands below even when each client is slow
# (the sanitizer tree beside the plain one); any state but idle is busy (a
# poll can miss the short "moving" of every stop)
"$CLI" scan --config "$C" --stops 36 >"$T/bg.txt" 2>&1 &
bg=$!
for _ in $(seq 100); do [ "$(state state_name)" != idle ] && break; sleep 0.1; done
n=$(nscans)
rc=0; "$CLI" scan --config "$C" 2>"$T/busy.txt" || rc=$?
[ $rc = 1 ] && grep -q "refused: busy: scan .* is " "$T/busy.txt" || fail "start while busy: exit $rc: $(cat "$T/busy.txt")"
[ "$(nscans)" = "$n" ] || fail "a refused start made a scan directory"
ok "start while busy: exit 1, $(cat "$T/busy.txt")"
expect_reply "unsigned start from this host" "unsigned: this daemon takes only commands with an HMAC" --code 1 --seq 10
[ "$(nscans)" = "$n" ] || fail "an unsigned start made a scan directory"
expect_reply "home while busy" "busy: the table is" --code 3 --seq 11 --key "$T/command.key"
"$CLI" abort --config "$C" >"$T/abort.txt" || fail "abort: exit $?"
rc=0; wait $bg || rc=$?
[ $rc = 4 ] || { cat "$T/bg.txt"; fail "the aborted scan's client: exit $rc, expected 4"; }
grep -q "FAILED" "$T/bg.txt" && grep -q "error: aborted: abort command" "$T/bg.txt" && ! grep -q "pid" "$T/bg.txt" ||
  fail "aborted scan: $(cat "$T/bg.txt")"
adir=$(sed -n 's/^directory //p' "$T/bg.txt")
grep -q '"complete": false' "$adir/scan.json" || fail "aborted scan not marked incomplete"
ok "abort mid-scan: the scan's client exits 4, $adir incomplete"
rc=0; "$CLI" abort --config "$C" 2>"$T/abort2.txt" || rc=$?
[ $rc = 1 ] && grep -q "nothing to abort" "$T/abort2.txt" || fail "abort when idle: exit $rc"
"$CLI" home --config "$C" | grep -q "home: accepted" || fail "home when idle"
for _ in $(seq 50); do [ "$(state state_name)" = idle ] && break; sleep 0.1; done

# malformed and out-of-range commands: refused with the reason, nothing changed
n=$(nscans); r0=$(state commands_refused)
head -c 300 /dev/urandom >"$T/noise"
expect_reply "random bytes" "-1 " --raw "$T/noise"
printf 'x' >"$T/one"
expect_reply "one byte" "malformed command: truncated" --raw "$T/one"
"$SEND" --code 1 --write "$T/valid.bin"
python3 - "$T/valid.bin" "$T/neglen.bin" <<'PY'
import sys
b = bytearray(open(sys.argv[1], 'rb').read()); b[32:36] = b'\xff\xff\xff\xfe'
open(sys.argv[2], 'wb').write(b)
PY
expect_reply "negative string length" "sender length -2" --raw "$T/neglen.bin"
expect_reply "too many stops" "stops 1000: outside 1..72" --code 1 --stops 1000 --seq 21 --key "$T/command.key"
expect_reply "step too small" "step_deg 0.01: outside" --code 1 --step 0.01 --seq 22 --key "$T/command.key"
expect_reply "unknown projection" "projection 'fisheye'" --code 1 --projection fisheye --seq 23 --key "$T/command.key"
expect_reply "unknown command" "command 9: unknown" --code 9 --seq 24 --key "$T/command.key"
expect_reply "empty sender" "sender:" --code 4 --sender "" --seq 25 --key "$T/command.key"
expect_reply "overrides on abort" "for start only" --code 2 --stops 3 --seq 26 --key "$T/command.key"
[ "$(nscans)" = "$n" ] && [ "$(state state_name)" = idle ] || fail "a refused command changed something"
r1=$(state commands_refused)
[ $((r1 - r0)) = 9 ] || fail "commands_refused went from $r0 to $r1, expected +9"
rc=0; "$CLI" scan --config "$C" --stops 1000 2>"$T/err.txt" || rc=$?
[ $rc = 1 ] && grep -q "stops 1000" "$T/err.txt" || fail "scan --stops 1000: exit $rc: $(cat "$T/err.txt")"
ok "9 bad commands refused with their reasons, commands_refused +9, no scan, still idle"

# list, watch
"$CLI" list --config "$C" --json >"$T/list.json"
python3 - "$T/list.json" "$dir" "$adir" <<'PY' || fail "list: $(cat "$T/list.json")"
import json, sys
rows = {r["dir"]: r for r in json.load(open(sys.argv[1]))}
assert len(rows) == 3, rows
assert rows[sys.argv[2]]["complete"] and rows[sys.argv[2]]["mosaic"] and rows[sys.argv[2]]["frames"] == 8
assert not rows[sys.argv[3]]["complete"] and not rows[sys.argv[3]]["mosaic"]
PY
"$CLI" list --config "$C" | grep -q "^${dir##*/} *8/8 *yes *yes" || fail "list: $("$CLI" list --config "$C")"
[ "$("$CLI" watch --config "$C" --count 3 | grep -c ' idle ')" = 3 ] || fail "watch --count 3"
ok "list (text and --json) and watch --count"

stop_daemon
rc=0; "$CLI" status --config "$C" --timeout 1 2>"$T/err.txt" || rc=$?
[ $rc = 3 ] && grep -q "no daemon answered" "$T/err.txt" || fail "status without a daemon: exit $rc"
rc=0; "$CLI" scan --config "$C" --timeout 1 2>/dev/null || rc=$?
[ $rc = 3 ] || fail "scan without a daemon: exit $rc"
rc=0; "$CLI" scan --config "$C" --stops many 2>/dev/null || rc=$?
[ $rc = 2 ] || fail "scan --stops many: exit $rc"
ok "no daemon: exit 3; bad option: exit 2"

# --- network URL -----------------------------------------------------------
NET="lcm.url=udpm://239.255.76.67:7667?ttl=1"
C=$T/net-off.conf
make_config "$C" store.fsync=false "$NET" commands.network=false
DLOG=$T/daemon-off.log
"$DAEMON" --config "$C" 2>"$DLOG" &
pid=$!
cleanup_hooks+=("kill $pid 2>/dev/null")
for _ in $(seq 50); do grep -q "commands: .*refuses them" "$T/daemon-off.log" && break; sleep 0.1; done
expect_reply "network = false" "commands from the network are disabled" --url "udpm://239.255.76.67:7667?ttl=1" --code 4
stop_daemon

C=$T/net.conf
printf 'tofmosaic-test-secret-0123456789\n' >"$T/secret"
chmod 644 "$T/secret"
make_config "$C" store.fsync=false "$NET" commands.network=true "commands.secret_file=$T/secret"
rc=0; timeout 10 "$DAEMON" --config "$C" 2>"$T/err.txt" || rc=$?
[ $rc = 1 ] && grep -q "secret_file $T/secret: mode 0644 lets others read it" "$T/err.txt" ||
  fail "world-readable secret: exit $rc: $(cat "$T/err.txt")"
ok "world-readable secret refused at start: $(grep secret "$T/err.txt")"
# under systemd a drop-in's LoadCredential=secret:PATH hands the key over as
# $CREDENTIALS_DIRECTORY/secret, the daemon's own and 0400: taken instead
mkdir -p "$T/creds"; cp "$T/secret" "$T/creds/secret"; chmod 400 "$T/creds/secret"
CREDENTIALS_DIRECTORY=$T/creds "$DAEMON" --config "$C" 2>"$T/err.txt" &
cpid=$!
for _ in $(seq 50); do grep -q "from the credential" "$T/err.txt" && break; sleep 0.1; done
sleep 0.5
kill -0 $cpid 2>/dev/null && grep -q "the secret from the credential $T/creds/secret" "$T/err.txt" ||
  fail "the credential was not taken: $(cat "$T/err.txt")"
rc=0; kill -TERM $cpid; wait $cpid || rc=$?
[ $rc = 0 ] && ! grep -q "Sanitizer\|runtime error" "$T/err.txt" || { cat "$T/err.txt"; fail "the daemon with the credential exited $rc"; }
ok "the key as a systemd credential is taken in the file's place"
# no key yet (keygen not run): the daemon runs, and refuses every command
# that must be signed, saying what is missing; a status request is answered
make_config "$T/nokey.conf" "$NET" "commands.secret_file=$T/none.key"
start_daemon "$T/nokey.conf" "$T/daemon-nokey.log"
grep -q "warning: commands: no key: .*$T/none.key.*tofmosaic keygen. makes it" "$T/daemon-nokey.log" ||
  fail "no word of the missing key: $(cat "$T/daemon-nokey.log")"
expect_reply "no key on the box" "no key: [commands] secret_file" --url "udpm://239.255.76.67:7667?ttl=1" --code 1 \
  --key "$T/command.key" --seq 30
"$CLI" status --config "$T/nokey.conf" >/dev/null || fail "status without a key on the box"
stop_daemon

chmod 600 "$T/secret"
printf 'some-other-secret-of-the-wrong-box\n' >"$T/wrong"
start_daemon "$C" "$T/daemon-net.log"
U=(--url "udpm://239.255.76.67:7667?ttl=1")
expect_reply "unsigned home" "unsigned" "${U[@]}" --code 3 --seq 31
expect_reply "unsigned status request (changes nothing)" "accepted" "${U[@]}" --code 4 --seq 39
expect_reply "signed with another key" "bad HMAC" "${U[@]}" --code 4 --seq 32 --key "$T/wrong"
expect_reply "HMAC bit flipped" "bad HMAC" "${U[@]}" --code 4 --seq 33 --key "$T/secret" --bad-hmac
expect_reply "stale" "stale: sent 100.0 s ago" "${U[@]}" --code 4 --seq 34 --key "$T/secret" --age 100
expect_reply "from the future" "ahead" "${U[@]}" --code 4 --seq 35 --key "$T/secret" --age -100
# the same bytes twice: a retransmission (a client resends while no answer
# comes), answered with the first decision and not acted on again; another
# command with that nonce is a replay, refused
out=$("$SEND" "${U[@]}" --code 4 --seq 36 --key "$T/secret" --nonce 777 --repeat 2) || fail "replay: $out"
[[ $(sed -n 1p <<<"$out") == "36 "*" accepted" && $(sed -n 2p <<<"$out") == "36 "*" accepted" ]] ||
  fail "retransmission: $out"
[ "$(grep -c "command status (seq 36)" "$T/daemon-net.log")" = 1 ] || fail "the retransmission was acted on again"
expect_reply "the nonce again, another command" "replayed: nonce 777" "${U[@]}" --code 4 --seq 38 --key "$T/secret" --nonce 777
ok "signed once accepted, its copy answered alike and not acted on, its nonce in another command refused"
expect_reply "signed but out of range" "stops 1000" "${U[@]}" --code 1 --stops 1000 --seq 37 --key "$T/secret"
[ "$(nscans)" = 3 ] || fail "a refused network command made a scan"
rc=0; "$CLI" scan --config "$C" --stops 3 >"$T/scan-net.txt" 2>&1 || rc=$?
[ $rc = 0 ] || { cat "$T/scan-net.txt"; fail "signed tofmosaic scan over the network URL: exit $rc"; }
grep -q "command start (seq [0-9]*) from tofmosaic scan" "$T/daemon-net.log" || fail "no accepted start in the log"
ok "tofmosaic scan signed with the secret: $(grep '^scan .* complete' "$T/scan-net.txt")"
# a client that signs with a key every user can read says so
chmod 644 "$T/secret"
"$CLI" status --config "$C" >/dev/null 2>"$T/warn.txt" || fail "status with a world-readable key: $(cat "$T/warn.txt")"
chmod 600 "$T/secret"
grep -q "warning: the secret $T/secret is readable by every user of this host (mode 0644)" "$T/warn.txt" ||
  fail "no word of a world-readable key: $(cat "$T/warn.txt")"
ok "the client warns of a world-readable key"
stop_daemon

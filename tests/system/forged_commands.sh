#!/bin/bash
# The command path attacked as issue 14 found it open; every attack is
# refused and nothing moves:
#  - another user of this host (uid nobody, not in the key's group): an
#    unsigned start and one signed with a guessed key are refused, and
#    `tofmosaic scan` says it cannot sign; its status request is answered;
#  - another host: a second network namespace joined by a veth pair, the
#    bus at ttl=1 across it: unsigned and wrongly signed starts refused, a
#    start signed with the box's key runs;
#  - a captured signed home replayed after the daemon restarted (sent
#    before it started), and after a restart with the wall clock 20 s
#    behind (not newer than the last one taken: [commands] seen_file);
#  - a captured signed home replayed after its nonce's wall-clock window
#    passed and the wall clock stepped back into it (the nonce is kept on
#    the monotonic clock, the high-water mark refuses it too);
#  - the key's path a FIFO: a clear error at start, no hang.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

SEND=$TOOLS/command_send
SHIFT=$BUILD_ABS/tests/wallclock_shift.so
[ -f "$SHIFT" ] || fail "$SHIFT not built (make tests)"
export ASAN_OPTIONS=${ASAN_OPTIONS:+$ASAN_OPTIONS:}verify_asan_link_order=0
echo "+0" >"$T/clock"
export WALLCLOCK_SHIFT_FILE=$T/clock
URL="udpm://239.255.76.67:7667?ttl=1"
U=(--url "$URL")
nscans() { { find "$T/scans" -mindepth 1 -maxdepth 1 -type d ! -name '.*' 2>/dev/null || true; } | wc -l; }

# --- a second host: a network namespace over a veth pair ---------------------
ip link add tm-box type veth peer name tm-peer
ip addr add 10.77.0.1/24 dev tm-box
ip link set tm-box up
ip route replace 224.0.0.0/4 dev tm-box
unshare -n sleep 600 &
PEER=$!
cleanup_hooks+=("kill $PEER 2>/dev/null")
for _ in $(seq 50); do [ "$(readlink /proc/$PEER/ns/net)" != "$(readlink /proc/self/ns/net)" ] && break; sleep 0.05; done
ip link set tm-peer netns $PEER
peer() { nsenter -t $PEER -n "$@"; }
peer ip link set lo up
peer ip addr add 10.77.0.2/24 dev tm-peer
peer ip link set tm-peer up
peer ip route add 224.0.0.0/4 dev tm-peer

C=$T/box.conf
make_config "$C" store.fsync=false sim_turntable.time_scale=4 "lcm.url=$URL"
DLOG=$T/daemon.log
start_daemon() { # [SHIFT]: the daemon, its wall clock shifted by SHIFT seconds
  echo "${1:-+0}" >"$T/clock"
  LD_PRELOAD=$SHIFT "$DAEMON" --config "$C" 2>>"$DLOG" &
  pid=$!
  cleanup_hooks+=("kill $pid 2>/dev/null")
  for _ in $(seq 100); do
    [ "$(grep -c "commands: on" "$DLOG")" -ge "$starts" ] && return 0
    kill -0 $pid 2>/dev/null || { cat "$DLOG"; fail "the daemon died at start"; }
    sleep 0.1
  done
  cat "$DLOG"; fail "the daemon did not subscribe to commands"
}
stop_daemon() {
  local rc=0; kill -TERM $pid; wait $pid || rc=$?
  ! grep -q "Sanitizer\|runtime error" "$DLOG" || { cat "$DLOG"; fail "the daemon's sanitizer report"; }
  [ $rc = 0 ] || { tail -n 20 "$DLOG"; fail "the daemon exited $rc on SIGTERM"; }
}
starts=1; : >"$DLOG"
start_daemon
expect_reply() { # WHAT PATTERN COMMAND_SEND_ARGS... (the first may be "peer")
  local what=$1 pat=$2 run=; shift 2
  [ "$1" = peer ] && { run=peer; shift; }
  out=$($run "$SEND" "$@") || fail "$what: no answer: $out"
  [[ $out == *"$pat"* ]] || fail "$what: expected '$pat' in the answer: $out"
  ok "$what: ${out#* * }"
}
homes() { grep -c "command home (seq [0-9]*) from .*: accepted" "$DLOG" || true; }
idle() { for _ in $(seq 100); do "$CLI" status --config "$C" | grep -q "^state *idle" && return 0; sleep 0.1; done
         fail "the table did not come back to idle"; }

n=$(nscans)
expect_reply "another host, unsigned start" "unsigned: this daemon takes only commands with an HMAC" \
  peer "${U[@]}" --code 1 --stops 2 --seq 11
printf 'a-guess-at-the-key-of-this-box-0123456789\n' >"$T/guess"; chmod 600 "$T/guess"
expect_reply "another host, a guessed key" "bad HMAC" peer "${U[@]}" --code 1 --stops 2 --seq 12 --key "$T/guess"
[ "$(nscans)" = "$n" ] || fail "a forged start from the other host made a scan"
expect_reply "another host, signed with the box's key" "accepted" peer "${U[@]}" --code 1 --stops 2 --seq 13 \
  --key "$T/command.key"
idle
[ "$(nscans)" = $((n + 1)) ] || fail "the signed start from the other host made no scan"
ok "over a veth pair from another network namespace: forged starts refused, the signed one scanned"

# --- another user of this host -------------------------------------------------
pub=$(mktemp -d /tmp/tofmosaic-pub.XXXXXX); cleanup_hooks+=("rm -rf '$pub'")
chmod 755 "$pub"; cp "$C" "$pub/box.conf"; chmod 644 "$pub/box.conf"
nobody() { setpriv --reuid=65534 --regid=65534 --clear-groups "$@"; }
rc=0; nobody cat "$T/command.key" >/dev/null 2>&1 || rc=$?
[ $rc != 0 ] || fail "uid nobody can read the key"
out=$(nobody "$SEND" "${U[@]}" --code 1 --stops 2 --seq 21) || fail "nobody's start: no answer"
[[ $out == *"unsigned"* ]] || fail "nobody's unsigned start: $out"
out=$(nobody "$SEND" "${U[@]}" --code 3 --seq 22 --fake-hmac) || fail "nobody's home: no answer"
[[ $out == *"bad HMAC"* ]] || fail "nobody's home with a made-up HMAC: $out"
rc=0; nobody "$CLI" scan --config "$pub/box.conf" >"$T/nobody.txt" 2>&1 || rc=$?
[ $rc = 1 ] && grep -q "cannot sign the command" "$T/nobody.txt" || fail "tofmosaic scan as nobody: exit $rc: $(cat "$T/nobody.txt")"
nobody "$CLI" status --config "$pub/box.conf" >/dev/null || fail "nobody's status request was not answered"
[ "$(nscans)" = $((n + 1)) ] && [ "$(homes)" = 0 ] || fail "another user moved the table"
ok "uid nobody: unsigned and made-up starts and homes refused, the client $(grep -o 'cannot sign the command[^:]*' "$T/nobody.txt"), status answered"

# --- replay after a restart ------------------------------------------------------
"$SEND" "${U[@]}" --code 3 --seq 31 --key "$T/command.key" --write "$T/home1.bin"
expect_reply "a signed home" "accepted" "${U[@]}" --seq 31 --raw "$T/home1.bin"
idle
stop_daemon; starts=2; start_daemon
expect_reply "the same home after a restart" "before this daemon started" "${U[@]}" --seq 31 --raw "$T/home1.bin"
[ "$(homes)" = 1 ] || { cat "$DLOG"; fail "the replayed home ran: $(homes) homes"; }

# the box boots with its clock behind (no real-time clock): the daemon's
# start looks older than the captured command, and the nonces are gone
"$SEND" "${U[@]}" --code 3 --seq 32 --key "$T/command.key" --write "$T/home2.bin"
expect_reply "another signed home" "accepted" "${U[@]}" --seq 32 --raw "$T/home2.bin"
idle
# an abort too: replayed, it would stop the operator's next scan
"$SEND" "${U[@]}" --code 2 --seq 33 --key "$T/command.key" --write "$T/abort2.bin"
expect_reply "a signed abort" "nothing to abort" "${U[@]}" --seq 33 --raw "$T/abort2.bin"
[ "$(cat "$T/commands.seen")" -gt 0 ] || fail "no mark in seen_file: $(cat "$T/commands.seen")"
stop_daemon; starts=3; start_daemon -20
expect_reply "that home after a restart 20 s behind" "not newer than the last start, home or abort this box took" \
  "${U[@]}" --seq 32 --raw "$T/home2.bin"
expect_reply "that abort after a restart 20 s behind" "not newer than the last start, home or abort this box took" \
  "${U[@]}" --seq 33 --raw "$T/abort2.bin"
[ "$(homes)" = 2 ] || { cat "$DLOG"; fail "the replayed home ran: $(homes) homes"; }
ok "replays after a restart refused: sent before it started; behind the mark kept in $(basename "$T/commands.seen")"
# the window made short, to outwait it
stop_daemon; rm -f "$T/commands.seen"
make_config "$C" store.fsync=false sim_turntable.time_scale=4 "lcm.url=$URL" commands.max_age_s=5
starts=4; start_daemon

# --- replay after the wall clock stepped back ----------------------------------
"$SEND" "${U[@]}" --code 3 --seq 41 --key "$T/command.key" --write "$T/home3.bin"
expect_reply "a signed home" "accepted" "${U[@]}" --seq 41 --raw "$T/home3.bin"
idle
# 16 other decisions push it out of the retransmission ring, whose answer
# would otherwise be the first one's (and nothing done)
for i in $(seq 16); do "$SEND" "${U[@]}" --code 2 --seq $((100 + i)) --key "$T/command.key" >/dev/null; done
sleep 5.5   # past max_age_s = 5 by the wall clock: the command itself is stale now
expect_reply "the same home, stale" "stale" "${U[@]}" --seq 41 --raw "$T/home3.bin"
# a fresh signed command makes the daemon forget the nonces it may: by the
# wall clock alone the home's would go now, and the step back below would
# let it in again
expect_reply "a fresh signed abort" "nothing to abort" "${U[@]}" --code 2 --seq 42 --key "$T/command.key"
echo "-5" >"$T/clock"; sleep 0.2
expect_reply "the same home, the clock 5 s back: its nonce kept on the monotonic clock" "replayed: nonce" "${U[@]}" --seq 41 --raw "$T/home3.bin"
[ "$(homes)" = 3 ] || fail "the replayed home ran: $(homes) homes"
ok "a home replayed after the clock stepped back into its window: refused, ran once"
stop_daemon

# --- the key's path a FIFO ---------------------------------------------------------
mkfifo "$T/fifo.key"
make_config "$T/fifo.conf" "lcm.url=$URL" "commands.secret_file=$T/fifo.key"
rc=0; timeout 10 "$DAEMON" --config "$T/fifo.conf" 2>"$T/fifo.log" || rc=$?
[ $rc = 1 ] && grep -q "secret_file $T/fifo.key: not a regular file" "$T/fifo.log" ||
  fail "a FIFO as the key: exit $rc (124: it hung): $(tail -1 "$T/fifo.log")"
ok "a FIFO as the key: $(grep -o 'secret_file .*' "$T/fifo.log")"

# --- tofmosaic keygen ------------------------------------------------------------
"$CLI" keygen --out "$T/new/dir/command.key" --group "$(id -gn)" >"$T/keygen.txt" || fail "keygen into a new directory"
[ "$(stat -c '%a %U' "$T/new/dir/command.key")" = "640 root" ] || fail "keygen: $(stat -c '%a %U:%G' "$T/new/dir/command.key")"
[ "$(base64 -d "$T/new/dir/command.key" | wc -c)" = 32 ] || fail "the key is not 32 bytes in base64"
cp "$T/new/dir/command.key" "$T/first.key"
"$CLI" keygen --out "$T/new/dir/command.key" --group "$(id -gn)" | grep -q "there already: kept" || fail "keygen replaced a key"
cmp -s "$T/first.key" "$T/new/dir/command.key" || fail "the kept key changed"
make_config "$T/bench.conf" commands.require_hmac=false "commands.secret_file="
"$CLI" keygen --config "$T/bench.conf" | grep -q "no key to make" || fail "keygen with an empty secret_file"
ok "keygen: its directory made, root:group 0640, 32 random bytes; a key there kept; nothing to make on a lab bench"

#!/bin/bash
# lcm-spy that works: tools/tofmosaic-spy, started under Xvfb with only the
# daemon's config file, finds the project's LCM types and decodes the
# traffic of a running daemon's scan. What lcm-spy shows is read from its
# own window by a Java agent (tests/tools/SpyProbe.java): per channel the
# type it decoded as, the number of messages and how many were undecodable.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

for p in Xvfb java javac jar; do
  command -v $p >/dev/null || fail "no $p (tools/install-deps)"
done
# a port of its own: the spy has only the config file to find it by
make_config "$T/box.conf" "lcm.url=udpm://239.255.76.67:7691?ttl=0" lcm.channel_prefix=SPY \
  store.fsync=false sim_turntable.time_scale=100

# the probe agent
mkdir -p "$T/probe"
javac -nowarn -d "$T/probe" tests/tools/SpyProbe.java || fail "javac SpyProbe"
printf 'Premain-Class: SpyProbe\n' >"$T/probe/manifest"
jar cfm "$T/probe.jar" "$T/probe/manifest" -C "$T/probe" SpyProbe.class || fail "jar SpyProbe"

# Xvfb picks a free display and writes its number to fd 3; -nolisten tcp,
# and its abstract socket is inside this network namespace
timeout -k 5 300 Xvfb -displayfd 3 -screen 0 1024x768x24 -nolisten tcp 3>"$T/display" 2>"$T/xvfb.log" &
cleanup_hooks+=("kill $! 2>/dev/null")
n=100
until [ -s "$T/display" ]; do
  [ $((n -= 1)) -gt 0 ] || { cat "$T/xvfb.log"; fail "Xvfb did not start"; }
  sleep 0.1
done
export DISPLAY=:$(cat "$T/display")

"$DAEMON" --config "$T/box.conf" 2>"$T/daemon.log" &
DPID=$!
cleanup_hooks+=("kill $DPID 2>/dev/null")

rows=$T/spy.rows
# what lcm-spy's window looked like last, kept with the test's log
cleanup_hooks+=("[ ! -d $BUILD/test-logs ] || cp $rows.png $BUILD/test-logs/spy_xvfb.png 2>/dev/null")
JAVA_TOOL_OPTIONS="-javaagent:$T/probe.jar=$rows" \
  timeout -k 5 300 tools/tofmosaic-spy --config "$T/box.conf" >"$T/spy.out" 2>"$T/spy.err" &
SPID=$!
cleanup_hooks+=("kill $SPID 2>/dev/null")

# row CHANNEL TYPE MIN: lcm-spy shows CHANNEL decoded as TYPE, at least MIN
# messages, none undecodable
row() {
  awk -F'\t' -v c="$1" -v t="$2" -v m="$3" \
    '$1 == c && $2 == t && $3 + 0 >= m && $4 == "0" { f = 1 } END { exit !f }' "$rows" 2>/dev/null
}
wait_rows() { # seconds, then CHANNEL TYPE MIN triples
  local n=$(($1 * 10)); shift
  while :; do
    local all=1 i
    for ((i = 1; i <= $#; i += 3)); do
      row "${@:i:1}" "${@:i+1:1}" "${@:i+2:1}" || { all=0; break; }
    done
    [ $all = 1 ] && return 0
    kill -0 $SPID 2>/dev/null || { cat "$T/spy.out" "$T/spy.err"; fail "tofmosaic-spy exited"; }
    kill -0 $DPID 2>/dev/null || { cat "$T/daemon.log"; fail "the daemon died"; }
    [ $((n -= 1)) -gt 0 ] || return 1
    sleep 0.1
  done
}
show() { echo "lcm-spy's table:"; sed 's/^/  /' "$rows" 2>/dev/null; cat "$T/spy.err"; }

# started and listening: the daemon's 1 Hz status shows up decoded
wait_rows 90 SPY_STATUS status_t 1 || { show; fail "lcm-spy never showed SPY_STATUS as status_t"; }
ntypes=$(ls lcmtypes/*.lcm | wc -l)
grep -qx "Found $ntypes LCM types" "$T/spy.out" || { cat "$T/spy.out"; fail "lcm-spy did not find the $ntypes types"; }
grep -q "lcm-spy on udpm://239.255.76.67:7691?ttl=0 " "$T/spy.err" || { cat "$T/spy.err"; fail "not the config's URL"; }
! grep -q -- '-Xincgc\|Could not create the Java Virtual Machine\|NoClassDefFoundError' "$T/spy.err" \
  || { cat "$T/spy.err"; fail "the JVM complained"; }
ok "lcm-spy up on the config's URL, found $ntypes LCM types, decodes SPY_STATUS"

kill -USR1 $DPID
wait_rows 120 SPY_FRAME frame_t 8 SPY_POSE pose_t 8 SPY_MOSAIC mosaic_t 1 SPY_STATUS status_t 5 \
  || { show; fail "lcm-spy did not decode the scan's traffic"; }
sleep 0.6   # one more probe round: nothing turned undecodable late
wait_rows 1 SPY_FRAME frame_t 8 SPY_POSE pose_t 8 SPY_MOSAIC mosaic_t 1 || { show; fail "late decode errors"; }
ok "lcm-spy decoded the scan: $(awk -F'\t' '{ printf "%s%s %s x%s", s, $1, $2, $3; s = ", " }' "$rows")"

kill $SPID
wait $SPID 2>/dev/null || true
kill -TERM $DPID
wait $DPID || fail "the daemon exited $? on SIGTERM"

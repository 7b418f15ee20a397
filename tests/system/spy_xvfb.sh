#!/bin/bash
# lcm-spy that works: tools/tofmosaic-spy, started under Xvfb with only the
# daemon's config file, finds the project's LCM types and decodes the
# traffic of a running daemon's scan. What lcm-spy shows is read from its
# own window by a Java agent (tests/tools/SpyProbe.java): per channel the
# type it decoded as, the number of messages and how many were undecodable.
# Then the project's views (tools/spy/) are opened on the frame, mosaic and
# status channels by double-clicking their rows, and their screenshots are
# checked against the scan on disk (spy_views_check.py).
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
( cd "$T/probe" && jar cfm ../probe.jar manifest *.class ) || fail "jar SpyProbe"

# Xvfb picks a free display and writes its number to fd 3; -nolisten tcp,
# and its abstract socket is inside this network namespace
timeout -k 5 300 Xvfb -displayfd 3 -screen 0 1920x1200x24 -nolisten tcp 3>"$T/display" 2>"$T/xvfb.log" &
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
cleanup_hooks+=("[ ! -d $BUILD/test-logs ] || for f in $rows.tofmosaic.*.png; do cp \$f $BUILD/test-logs/spy_xvfb.\${f#$rows.} 2>/dev/null; done")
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

# the views on good, bad and damaged messages, headless (the jars are the
# ones tofmosaic-spy just built and runs)
jars=build/java/tofmosaic_types.jar:build/java/tofmosaic_spy.jar:/usr/share/java/lcm.jar
mkdir -p "$T/check"
javac -nowarn -cp "$jars" -d "$T/check" tests/tools/SpyViewsCheck.java || fail "javac SpyViewsCheck"
JAVA_TOOL_OPTIONS= java -Djava.awt.headless=true -cp "$jars:$T/check" tofmosaic.spy.SpyViewsCheck >"$T/views-check.out" 2>&1 \
  || { cat "$T/views-check.out"; fail "the views on bad messages"; }
ok "the views decode image_t, and refuse bad images and messages with a reason: $(grep -c '^ok' "$T/views-check.out") checks"

# the views, opened as an operator does, by a double click on the channel's
# row: the status now, the frame and the mosaic as soon as lcm-spy lists
# them, so that the frame view follows the scan
printf '%s\n' SPY_STATUS SPY_FRAME SPY_MOSAIC >"$rows.open"
kill -USR1 $DPID
wait_rows 120 SPY_FRAME frame_t 8 SPY_POSE pose_t 8 SPY_MOSAIC mosaic_t 1 SPY_STATUS status_t 5 \
  || { show; fail "lcm-spy did not decode the scan's traffic"; }
sleep 0.6   # one more probe round: nothing turned undecodable late
wait_rows 1 SPY_FRAME frame_t 8 SPY_POSE pose_t 8 SPY_MOSAIC mosaic_t 1 || { show; fail "late decode errors"; }
ok "lcm-spy decoded the scan: $(awk -F'\t' '{ printf "%s%s %s x%s", s, $1, $2, $3; s = ", " }' "$rows")"

views=$rows.views
view_line() { awk -F'\t' -v n="$1" '$1 == n { print $2 "\t" $3 }' "$views" 2>/dev/null; }
shows() { # NAME REGEX: the view's line for NAME matches
  [[ $(view_line "$1") =~ $2 ]]
}
# the scan's last frame: stop N of N
last_frame() {
  [[ $(view_line tofmosaic.frame.caption) =~ frame\ ([0-9]+)\ \(stop\ ([0-9]+)\ of\ ([0-9]+)\) ]] &&
    [ "${BASH_REMATCH[2]}" = "${BASH_REMATCH[3]}" ] && planned=${BASH_REMATCH[3]}
}
mosaic_scan() { [[ $(view_line tofmosaic.mosaic.caption) =~ ^text.scan\ ([^:]+): ]] && echo "${BASH_REMATCH[1]}"; }
# wait_views WHY SCAN: wait until the views show a finished scan other than $2 (its last
# frame, its mosaic, the daemon idle)
wait_views() {
  local n=600
  until last_frame && shows tofmosaic.frame.depth $'^picture\t[0-9]+ [0-9]+ [0-9]+$' &&
        shows tofmosaic.mosaic.range $'^picture\t[0-9]+ [0-9]+ [0-9]+$' &&
        [ -n "$(mosaic_scan)" ] && [ "$(mosaic_scan)" != "$2" ] &&
        [[ $(view_line tofmosaic.frame.caption) == *"scan $(mosaic_scan),"* ]] &&
        shows tofmosaic.status.state $'^text\tidle$'; do
    [ $((n -= 1)) -gt 0 ] || { echo "the views:"; cat "$views" 2>/dev/null; cat "$T/spy.err"; fail "$1"; }
    kill -0 $SPID 2>/dev/null || { cat "$T/spy.out" "$T/spy.err"; fail "tofmosaic-spy exited"; }
    sleep 0.1
  done
}
wait_views "the views did not open" ""
grep -q "Found 3 plugins" "$T/spy.out" || { cat "$T/spy.out"; fail "lcm-spy did not find the 3 views"; }
first=$(mosaic_scan)
# the views open: a second scan, which they follow from its first frame
# (the first scan may be over before lcm-spy lists its frames, on a loaded
# machine)
kill -USR1 $DPID
wait_views "the views did not follow a second scan" "$first"
sleep 1   # a whole probe round after the last frame and mosaic were drawn
/usr/bin/python3 tests/system/spy_views_check.py "$rows" "$T/scans" build/spy/turbo.lut \
  || { cat "$views"; fail "the views' pixels"; }

# the status view: the finished scan, its progress and every part's health
for want in "tofmosaic.status.stop	text	stop $planned of $planned, turntable at" \
            "tofmosaic.status.progress	progress	$planned $planned" \
            "tofmosaic.status.error	text	no error"; do
  grep -qF "$want" "$views" || { cat "$views"; fail "the status view does not show '$want'"; }
done
for part in camera turntable config; do
  shows "tofmosaic.status.health.$part" $'^text\t(ok|absent|degraded|failed)$' \
    || { cat "$views"; fail "the status view shows no health of the $part"; }
done
# the frame view followed the second scan: it drew more than its last frame
[[ $(view_line tofmosaic.frame.count) =~ ^text.([0-9]+)\ frames?\ shown ]] && [ "${BASH_REMATCH[1]}" -ge 3 ] ||
  { cat "$views"; fail "the frame view did not follow the scan: $(view_line tofmosaic.frame.count)"; }
ok "the frame view followed the scans: $(view_line tofmosaic.frame.count | cut -f2)"
ok "the status view: idle, stop $planned of $planned, progress $planned/$planned," \
   "$(awk -F'\t' '$1 ~ /^tofmosaic.status.health./ { sub(/.*\./, "", $1); printf "%s%s %s", s, $1, $3; s = ", " }' "$views")"

kill $SPID
wait $SPID 2>/dev/null || true
kill -TERM $DPID
wait $DPID || fail "the daemon exited $? on SIGTERM"

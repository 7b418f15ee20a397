#!/bin/bash
# A flood on the command channel (issue 7's fault): for 5 s a sender
# publishes as fast as it can, garbage of three kinds and starts (refused:
# a scan is running), while a scan runs. The scan completes, a client's
# status request is answered in the middle of it (the client resends while
# no answer comes), the periodic status keeps coming, the refusals are
# counted, and the journal gets a summary a second, not a line a packet.
# Then a runaway script's valid requests: logged and answered within limits.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

make_config "$T/f.conf" sim_turntable.time_scale=4 store.fsync=false
"$DAEMON" --config "$T/f.conf" 2>"$T/daemon.log" &
DPID=$!
cleanup_hooks+=("kill $DPID 2>/dev/null")
for _ in $(seq 50); do "$CLI" status --config "$T/f.conf" --timeout 1 >/dev/null 2>&1 && break; sleep 0.1; done
"$TOOLS/command_send" --code 1 --seq 9 --sender flood --write "$T/start.bin" >/dev/null
start_logger "$T/bus.lcmlog"

kill -USR1 $DPID
sleep 0.5
/usr/bin/python3 - "$LCM_URL" "$T/start.bin" >"$T/flood.txt" <<'PY' &
import ctypes, os, sys, time
lib = ctypes.CDLL("liblcm.so.1")
lib.lcm_create.restype = ctypes.c_void_p
lib.lcm_create.argtypes = [ctypes.c_char_p]
lib.lcm_publish.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_uint]
lc = lib.lcm_create(sys.argv[1].encode())
start = open(sys.argv[2], 'rb').read()       # a start: refused, a scan is running
msgs = [start, os.urandom(40), b'\x00' * 3, start[:-5], os.urandom(300)]
n, t0 = 0, time.time()
while time.time() - t0 < 5:
    for m in msgs:
        lib.lcm_publish(lc, b"TOFMOSAIC_COMMAND", m, len(m))
        n += 1
print(n, round(n / (time.time() - t0)))
PY
FPID=$!
sleep 2
"$CLI" status --config "$T/f.conf" --json --timeout 5 >"$T/mid.json" || fail "no status answer in the middle of the flood"
ok "a client's status request answered mid-flood: $(head -c 120 "$T/mid.json")"
wait $FPID
read -r sent rate <"$T/flood.txt"
ok "flood: $sent packets in 5 s ($rate/s)"

# the scan ends complete
for _ in $(seq 300); do
  d=$(ls -d "$T"/scans/*/ 2>/dev/null | head -1)
  [ -n "$d" ] && grep -q '"complete": true' "$d/scan.json" 2>/dev/null && break
  sleep 0.1
done
grep -q '"complete": true' "$d/scan.json" || fail "the scan did not complete under the flood: $(tail -3 "$T/daemon.log")"
ok "the scan completed under the flood"
sleep 1.5
stop_logger

# every refusal counted, the journal summed up
refused=$("$CLI" status --config "$T/f.conf" --json --timeout 5 | /usr/bin/python3 -c 'import json,sys; print(json.load(sys.stdin)["commands_refused"])')
[ "$refused" -ge 1000 ] && [ "$refused" -le "$sent" ] || fail "$refused refusals counted of $sent sent"
lines=$(grep -c "refused" "$T/daemon.log" || true)
grep -q "more refused in the last .* not logged" "$T/daemon.log" || fail "no flood summary in the log"
[ "$lines" -lt 200 ] || fail "$lines log lines for the flood"
ok "$refused refusals counted (of $sent sent: the socket drops what the daemon cannot read in time), $lines log lines"
# the scan's own log holds the scan, not the flood's refusals
scanlog=$(/usr/bin/python3 - "$d/bus.lcmlog" <<'PY'
import struct, sys
data = open(sys.argv[1], 'rb').read()
i = n = replies = 0
while i + 28 <= len(data):
    magic, num, ts, clen, dlen = struct.unpack('>IqqII', data[i:i + 28])
    ch = data[i + 28:i + 28 + clen].decode()
    body = data[i + 28 + clen:i + 28 + clen + dlen]
    n += 1
    replies += ch.endswith('_STATUS') and b'refused' in body
    i += 28 + clen + dlen
print(n, replies)
PY
)
read -r nlog nref <<<"$scanlog"
[ "$nref" = 0 ] && [ "$nlog" -lt 300 ] || fail "the scan's bus.lcmlog holds $nlog messages, $nref of them refusals"
ok "the scan's bus.lcmlog: $nlog messages, no refusal among them"

# periodic status: no silence longer than 4 periods of 1 s while it
# lasted (the times are the logger's receipts: on a loaded 2-core box, four
# test lanes beside it, 2.54 s was seen; a loop the flood starved stays
# silent for the flood's whole length); and no storm either: the refusals, copies of a refused start
# among them, are answered at most 50 a second (a wall-clock second may
# hold the tail of the daemon's previous one-second window: 120)
read -r gap busiest < <(/usr/bin/python3 - "$T/bus.lcmlog" <<'PY'
import collections, struct, sys
b = open(sys.argv[1], 'rb').read(); pos = 0; ts = []
while pos + 28 <= len(b):
    sync, num, t, cl, dl = struct.unpack('>IqqII', b[pos:pos+28])
    ch = b[pos+28:pos+28+cl]; pos += 28 + cl + dl
    if ch == b'TOFMOSAIC_STATUS': ts.append(t)
gap = round(max(b - a for a, b in zip(ts, ts[1:])) / 1e6, 2) if len(ts) > 1 else 99
per_s = collections.Counter(t // 1000000 for t in ts)
print(gap, max(per_s.values()) if per_s else 0)
PY
)
/usr/bin/python3 -c "import sys; sys.exit(0 if $gap <= 4.0 else 1)" || fail "status went silent for $gap s"
[ "$busiest" -le 120 ] || fail "$busiest status messages in one second of the flood (answers unlimited?)"
ok "status kept coming: longest gap $gap s; at most $busiest status messages in a second"

# a runaway script: distinct, valid status requests as fast as it can for
# 2 s. Each is accepted, but the journal gets at most 10 lines a second
# and a summary, and the answers stay within 50 a second.
for i in $(seq 40); do
  "$TOOLS/command_send" --code 4 --seq $((1000 + i)) --sender runaway --write "$T/status$i.bin" >/dev/null
done
start_logger "$T/bus2.lcmlog"
/usr/bin/python3 - "$LCM_URL" "$T" <<'PY'
import ctypes, sys, time
lib = ctypes.CDLL("liblcm.so.1")
lib.lcm_create.restype = ctypes.c_void_p
lib.lcm_create.argtypes = [ctypes.c_char_p]
lib.lcm_publish.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_uint]
lc = lib.lcm_create(sys.argv[1].encode())
msgs = [open(f"{sys.argv[2]}/status{i}.bin", 'rb').read() for i in range(1, 41)]
t0 = time.time()
while time.time() - t0 < 2:
    for m in msgs:
        lib.lcm_publish(lc, b"TOFMOSAIC_COMMAND", m, len(m))
PY
sleep 1.5
stop_logger
accepted_lines=$(grep -c "from runaway: accepted" "$T/daemon.log" || true)
grep -q "more accepted in the last .* not logged" "$T/daemon.log" || fail "no summary of the runaway's commands"
[ "$accepted_lines" -le 40 ] || fail "$accepted_lines log lines for 2 s of status requests"
busiest=$(/usr/bin/python3 - "$T/bus2.lcmlog" <<'PY'
import collections, struct, sys
b = open(sys.argv[1], 'rb').read(); pos = 0; n = collections.Counter()
while pos + 28 <= len(b):
    sync, num, t, cl, dl = struct.unpack('>IqqII', b[pos:pos+28])
    ch = b[pos+28:pos+28+cl]; pos += 28 + cl + dl
    if ch == b'TOFMOSAIC_STATUS': n[t // 1000000] += 1
print(max(n.values()) if n else 0)
PY
)
[ "$busiest" -le 120 ] || fail "$busiest status answers in one second of the runaway"
"$CLI" status --config "$T/f.conf" --timeout 5 >/dev/null || fail "no status answer after the runaway"
ok "runaway status requests: $accepted_lines log lines and a summary, at most $busiest answers a second"

#!/bin/bash
# The box keeps its own rig calibration: a full turn teaches it
# (STORE_ROOT/.rig.json), the next scan's priors use it and say so in
# scan.json and registration.json, `tofmosaic process` reprocesses that
# scan exactly as the box registered it, and its poses are nearer the truth;
# the camera remounted (the simulated camera pitched 3 degrees more) is
# noticed as "the rig changed" and starts a new estimate.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

make_config "$T/d.conf" scan.stops=24 scan.step_deg=15 sim_turntable.time_scale=1000 store.fsync=false
scan() { # LOG [--set ...]: one scan, its directory on stdout
  local log=$1; shift
  "$DAEMON" --config "$T/d.conf" "$@" --scan-once 2>"$log" || { cat "$log" >&2; fail "scan failed"; }
}
# the largest per-frame error against the simulator's truth, "DEG MM"
abs_error() {
  python3 - "$1/poses.txt" "$1/ground_truth.txt" <<'PY'
import math, sys
def load(p):
    out = []
    for l in open(p):
        if l.strip() and not l.startswith('#'):
            v = [float(x) for x in l.split()]
            out.append((v[1:4], v[4:8]))
    return out
def conj(q): return [-q[0], -q[1], -q[2], q[3]]
def mul(a, b):
    ax, ay, az, aw = a; bx, by, bz, bw = b
    return [aw*bx + ax*bw + ay*bz - az*by, aw*by - ax*bz + ay*bw + az*bx,
            aw*bz + ax*by - ay*bx + az*bw, aw*bw - ax*bx - ay*by - az*bz]
est, gt = load(sys.argv[1]), load(sys.argv[2])
assert len(est) == len(gt) > 0
wd = wm = 0
for (te, qe), (tg, qg) in zip(est, gt):
    d = mul(conj(qg), qe)
    wd = max(wd, math.degrees(2 * math.atan2(math.sqrt(d[0]**2 + d[1]**2 + d[2]**2), abs(d[3]))))
    wm = max(wm, 1000 * math.dist(te, tg))
print(f"{wd:.3f} {wm:.2f}")
PY
}

dir1=$(scan "$T/d1.log")
[ -s "$T/scans/.rig.json" ] || fail "no .rig.json after a full turn"
grep -q "rig calibration a new estimate from this scan" "$T/d1.log" || { grep rig "$T/d1.log"; fail "the first scan did not start an estimate"; }
grep -q '"verdict": "started"' "$T/scans/.rig.json" || fail ".rig.json: no 'started' in the history"
grep -q '"source": "estimated from this scan"' "$dir1/registration.json" || fail "scan 1 should estimate its own axis"
! grep -q '"turntable"' "$dir1/scan.json" || fail "scan 1 had no calibration to record"
read -r d1 m1 <<<"$(abs_error "$dir1")"
ok "a full turn starts the box's calibration: .rig.json; scan 1 worst frame $d1° / $m1 mm"

dir2=$(scan "$T/d2.log")
grep -q "rig calibration refined: 2 scans" "$T/d2.log" || { grep rig "$T/d2.log"; fail "the second scan did not refine it"; }
grep -q '"scans": 2' "$T/scans/.rig.json" || fail ".rig.json should rest on 2 scans"
grep -q '"turntable"' "$dir2/scan.json" || fail "scan 2's scan.json does not record the calibration its priors used"
grep -q '"source": "stored calibration"' "$dir2/registration.json" || fail "scan 2 did not use the learned calibration"
read -r d2 m2 <<<"$(abs_error "$dir2")"
python3 -c "import sys; sys.exit(0 if $d2 <= 0.1 and $m2 <= 3 else 1)" ||
  fail "with the learned calibration the worst frame is $d2° / $m2 mm (target 0.1° / 3 mm)"
ok "scan 2 uses the learned calibration (recorded in scan.json): worst frame $d2° / $m2 mm"

cp "$dir2/poses.txt" "$T/live-poses.txt"
"$CLI" process --quiet --no-mosaic "$dir2" >"$T/process.txt" || { cat "$T/process.txt"; fail "tofmosaic process failed"; }
cmp -s "$T/live-poses.txt" "$dir2/poses.txt" || { diff "$T/live-poses.txt" "$dir2/poses.txt" | head; fail "offline poses differ from the box's"; }
ok "tofmosaic process reprocesses scan 2 as the box did, from the scan directory alone"

# the camera remounted: pitched 3 degrees more
dir3=$(scan "$T/d3.log" --set sim.pitch_deg=6)
grep -q "the rig changed" "$T/d3.log" || { grep rig "$T/d3.log"; fail "a remounted camera went unnoticed"; }
python3 - "$T/scans/.rig.json" <<'PY' || fail ".rig.json after the change: $(cat "$T/scans/.rig.json" | head -c 400)"
import json, sys
s = json.load(open(sys.argv[1]))
h = s["history"]
assert [e["verdict"] for e in h] == ["started", "refined", "changed"], h
assert s["calibration"]["scans"] == 1
PY
ok "a remounted camera: 'the rig changed', a new estimate from that scan"

# a damaged .rig.json is set aside, not trusted and not lost
echo '{"format": "tofmosaic-rig-state", "version": 1, "calibration": {"axis": [0, 0' >"$T/scans/.rig.json"
dir4=$(scan "$T/d4.log" --set scan.stops=8 --set scan.step_deg=10)
[ -d "$dir4" ] || fail "no scan directory: $dir4"
grep -q ".rig.json.damaged" "$T/d4.log" || { cat "$T/d4.log"; fail "a damaged .rig.json was not set aside"; }
[ -s "$T/scans/.rig.json.damaged" ] || fail "the damaged .rig.json is gone"
ok "a damaged .rig.json is set aside as .rig.json.damaged and the scan goes on"

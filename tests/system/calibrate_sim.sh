#!/bin/bash
# tofmosaic calibrate on a simulated full turn: the fit from the simulator's
# ground truth (copied to poses.txt, as `tofmosaic process` would write it)
# recovers the rig. The axis in camera coordinates is the simulator's axis
# (tilted 1 degree from vertical) seen from a camera pitched by sim.pitch_deg
# and rolled by sim.roll_deg: with both 0 the tilt from the camera's y axis is
# the 1.0 degrees itself; with the defaults (3, 0.5) it is what the model in
# src/camera/sim.c gives, computed here independently. The lever arm is
# |(0.02, 0, 0.05)| m less its tiny part along the axis: 53.84 mm.
# Stop noise (0.02 deg) and backlash keep the angle scale and residuals
# from being perfect.
. "$(dirname "$0")/lib.bash"

# expected tilt [deg] and lever arm [mm] of the simulator's model
expect() { # pitch_deg roll_deg
  python3 - "$1" "$2" <<'PY'
import math, sys
d = math.radians
p, r = d(float(sys.argv[1])), d(float(sys.argv[2]))
t, z = d(1.0), d(30.0)
a = [-math.sin(t) * math.sin(z), math.cos(t), -math.sin(t) * math.cos(z)]
def rx(h): c, s = math.cos(h), math.sin(h); return [[1, 0, 0], [0, c, -s], [0, s, c]]
def rz(h): c, s = math.cos(h), math.sin(h); return [[c, -s, 0], [s, c, 0], [0, 0, 1]]
A, B = rx(-p), rz(r)
M = [[sum(A[i][k] * B[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
ac = [sum(M[k][i] * a[k] for k in range(3)) for i in range(3)]  # M^T a
L = [0.02, 0.0, 0.05]
la = sum(L[i] * a[i] for i in range(3))
print("%.6f %.6f" % (math.degrees(math.atan2(math.hypot(ac[0], ac[2]), ac[1])),
                     1e3 * math.sqrt(sum(v * v for v in L) - la * la)))
PY
}

# near VALUE WANT TOL
near() { python3 -c "import sys; sys.exit(0 if abs($1 - $2) <= $3 else 1)"; }

run_case() { # name pitch roll
  local name=$1 pitch=$2 roll=$3 dir out tilt lever scale rdeg rmm want
  dir=$("$DAEMON" --config conf/demo.conf --set lcm.url=memq:// --set "store.root=$T/$name" \
        --set sim_turntable.time_scale=1000 --set scan.stops=24 --set scan.step_deg=15 \
        --set "sim.pitch_deg=$pitch" --set "sim.roll_deg=$roll" --scan-once 2>"$T/$name.log") ||
    { cat "$T/$name.log"; fail "$name: scan failed"; }
  [ -f "$dir/ground_truth.txt" ] || fail "$name: no ground_truth.txt in '$dir'"
  cp "$dir/ground_truth.txt" "$dir/poses.txt"
  out=$("$CLI" calibrate "$dir" --in-scan) || fail "$name: calibrate failed: $out"
  echo "$out"
  tilt=$(sed -n 's/.*: tilt \([0-9.]*\) deg.*/\1/p' <<<"$out")
  lever=$(sed -n 's/^lever arm \([0-9.]*\) mm.*/\1/p' <<<"$out")
  scale=$(sed -n 's/^angle scale \([0-9.]*\)$/\1/p' <<<"$out")
  read -r rdeg rmm < <(sed -n 's/^residuals \([0-9.]*\) deg, \([0-9.]*\) mm.*/\1 \2/p' <<<"$out")
  read -r want_tilt want_lever < <(expect "$pitch" "$roll")
  near "$tilt" "$want_tilt" 0.02 || fail "$name: tilt $tilt deg, the simulator's is $want_tilt"
  near "$lever" "$want_lever" 0.5 || fail "$name: lever arm $lever mm, the simulator's is $want_lever"
  near "$scale" 1.0 0.001 || fail "$name: angle scale $scale"
  near "$rdeg" 0.0 0.1 || fail "$name: residual $rdeg deg"
  near "$rmm" 0.0 0.5 || fail "$name: residual $rmm mm"
  [ -s "$dir/turntable.json" ] || fail "$name: no turntable.json"
  grep -q '"format": "tofmosaic-turntable"' "$dir/turntable.json" || fail "$name: turntable.json format"
  grep -q '"turntable": {' "$dir/scan.json" || fail "$name: scan.json has no turntable object"
  "$CLI" info "$dir" >/dev/null || fail "$name: tofmosaic info refuses the scan.json with a turntable"
  ok "$name: tilt $tilt deg (simulator $want_tilt), lever arm $lever mm (simulator $want_lever), scale $scale, residuals $rdeg deg $rmm mm"
}

run_case level 0 0
run_case mounted 3 0.5

# --out elsewhere; the errors name the file
dir=$(ls -d "$T"/level/*/)
"$CLI" calibrate "$dir" --out "$T/cal.json" >/dev/null || fail "--out"
grep -q '"angle_scale"' "$T/cal.json" || fail "--out wrote nothing"
rm "$dir/poses.txt"
rc=0; "$CLI" calibrate "$dir" 2>"$T/err" || rc=$?
[ $rc = 1 ] && grep -q "poses.txt" "$T/err" || fail "missing poses.txt: rc $rc, $(cat "$T/err")"
rc=0; "$CLI" calibrate 2>/dev/null || rc=$?
[ $rc = 2 ] || fail "no SCAN_DIR: exit $rc"
ok "--out, and refusals: $(cat "$T/err")"

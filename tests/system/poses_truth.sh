#!/bin/bash
# The daemon's poses against the simulator's truth: a full turn of 24 x 15 deg
# with --scan-once, poses.txt against ground_truth.txt (both TUM, frame i in
# frame 0): per pair (k-1 -> k) and every frame absolutely. The guards sit
# near what is measured (README "How well": the tuned family's full turn),
# so that a registration that got worse fails here, not only in the bench.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

make_config "$T/turn.conf" sim_turntable.time_scale=100 store.fsync=false scan.stops=24 scan.step_deg=15 sim.seed=21
dir=$("$DAEMON" --config "$T/turn.conf" --set lcm.url=memq:// --scan-once 2>"$T/daemon.log") ||
  { tail -5 "$T/daemon.log"; fail "the 24 x 15 deg scan did not complete"; }
python3 - "$dir" <<'PY' >"$T/acc.txt" || { cat "$T/acc.txt"; fail "poses against the truth"; }
import math, sys
d = sys.argv[1]
def tum(path):
    rows = [l.split() for l in open(path) if l.strip() and not l.startswith('#')]
    return {round(float(r[0]), 6): [float(x) for x in r[1:]] for r in rows}
def mat(v):
    x, y, z, qx, qy, qz, qw = v
    n = math.sqrt(qx*qx + qy*qy + qz*qz + qw*qw); qx, qy, qz, qw = qx/n, qy/n, qz/n, qw/n
    R = [[1-2*(qy*qy+qz*qz), 2*(qx*qy-qz*qw), 2*(qx*qz+qy*qw)],
         [2*(qx*qy+qz*qw), 1-2*(qx*qx+qz*qz), 2*(qy*qz-qx*qw)],
         [2*(qx*qz-qy*qw), 2*(qy*qz+qx*qw), 1-2*(qx*qx+qy*qy)]]
    return R, [x, y, z]
def inv(T):
    R, t = T; Rt = [[R[j][i] for j in range(3)] for i in range(3)]
    return Rt, [-sum(Rt[i][k]*t[k] for k in range(3)) for i in range(3)]
def mul(A, B):
    Ra, ta = A; Rb, tb = B
    return ([[sum(Ra[i][k]*Rb[k][j] for k in range(3)) for j in range(3)] for i in range(3)],
            [sum(Ra[i][k]*tb[k] for k in range(3)) + ta[i] for i in range(3)])
def err(A, B):  # angle [deg] and length [mm] of A^-1 B
    R, t = mul(inv(A), B)
    c = max(-1.0, min(1.0, (R[0][0] + R[1][1] + R[2][2] - 1) / 2))
    return math.degrees(math.acos(c)), 1000 * math.sqrt(sum(x*x for x in t))
gt, est = tum(d + '/ground_truth.txt'), tum(d + '/poses.txt')
keys = sorted(gt)
if sorted(est) != keys or len(keys) != 24:
    sys.exit("poses.txt has %d poses at the frames' times of %d" % (len(set(est) & set(keys)), len(keys)))
G = [mat(gt[k]) for k in keys]; E = [mat(est[k]) for k in keys]
pair = [err(mul(inv(G[k-1]), G[k]), mul(inv(E[k-1]), E[k])) for k in range(1, 24)]
absl = [err(G[k], E[k]) for k in range(1, 24)]
med = lambda v: sorted(v)[len(v)//2]
pr, pm = med([p[0] for p in pair]), med([p[1] for p in pair])
ar, am = max(a[0] for a in absl), max(a[1] for a in absl)
print("per pair median %.4f deg / %.2f mm, worst %.3f deg / %.2f mm; absolute worst %.3f deg / %.2f mm"
      % (pr, pm, max(p[0] for p in pair), max(p[1] for p in pair), ar, am))
# measured (2026-12-21): 0.014 deg / 0.27 mm per pair median, 0.046 deg / 0.92 mm absolute worst
bad = []
if pr > 0.03 or pm > 0.6: bad.append("per-pair median beyond 0.03 deg / 0.6 mm")
if ar > 0.1 or am > 2.0: bad.append("absolute worst beyond 0.1 deg / 2 mm")
if bad: sys.exit("; ".join(bad))
PY
ok "24 x 15 deg, the daemon's poses against the truth: $(cat "$T/acc.txt")"

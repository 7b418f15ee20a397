#!/bin/bash
# run.sh - the E57 export end to end (make check-e57): two simulated scans
# made by the daemon (the paper's 8 x 10 deg and a full turn of 12 x 30 deg),
# each through tools/tofmosaic-e57, read back by an independent reader
# (check_e57.py) and compared with the scan directory; then what must be
# refused. Needs PyPI for the pinned venv (tools/py-venv e57), so it stays
# outside `make check`; .ci/run runs it.
#
#   tests/e57/run.sh [O]     O: the build directory (default build)
set -euo pipefail
cd "$(dirname "$0")/../.."
O=${1:-build}
py=$(tools/py-venv e57 "$O")
case $O in /*) ;; *) O=$PWD/$O ;; esac
export TOFMOSAIC=$O/tofmosaic TOFMOSAIC_VENV_DIR=$O
tmp=$(mktemp -d "${TMPDIR:-/tmp}/check-e57.XXXXXX")
trap 'rm -rf "$tmp"' EXIT
fails=0
ok() { echo "  ok    $*"; }
bad() { echo "  FAIL  $*"; fails=$((fails + 1)); }

scan() {   # scan NAME STOPS STEP: a processed scan's directory on stdout
  "$O/tofmosaicd" --config conf/demo.conf --set lcm.url=memq:// --set store.root="$tmp/$1" \
    --set sim_turntable.time_scale=50 --set scan.stops="$2" --set scan.step_deg="$3" --scan-once \
    >"$tmp/$1.log" 2>&1 || { cat "$tmp/$1.log" >&2; return 1; }
  ls -d "$tmp/$1"/*/
}

for spec in "paper 8 10" "turn 12 30"; do
  set -- $spec
  dir=$(scan "$@")
  if tools/tofmosaic-e57 "$dir" --out "$tmp/$1.e57" >"$tmp/$1.e57.log" 2>&1 &&
     "$py" tests/e57/check_e57.py "$dir" "$tmp/$1.e57" >"$tmp/$1.check" 2>&1; then
    ok "$1 ($2 x $3 deg): $(tail -1 "$tmp/$1.check")"
  else
    bad "$1 ($2 x $3 deg):"; cat "$tmp/$1.e57.log" "$tmp/$1.check" 2>/dev/null | sed 's/^/        /'
  fi
done

# refused, with the reason, and nothing written or lost
dir=$(ls -d "$tmp/paper"/*/)
echo keep >"$tmp/exists.e57"
if ! tools/tofmosaic-e57 "$dir" --out "$tmp/exists.e57" 2>"$tmp/err" && grep -q "nothing is overwritten" "$tmp/err" &&
   [ "$(cat "$tmp/exists.e57")" = keep ]; then
  ok "an existing file is not overwritten"
else
  bad "an existing file: $(cat "$tmp/err")"
fi
mkdir "$tmp/raw" && cp -r "$dir/scan.json" "$dir/frames" "$tmp/raw/"
if ! tools/tofmosaic-e57 "$tmp/raw" --out "$tmp/raw.e57" 2>"$tmp/err" && grep -q "poses.txt" "$tmp/err" &&
   [ ! -e "$tmp/raw.e57" ]; then
  ok "a scan not yet processed: $(head -1 "$tmp/err")"
else
  bad "a scan not yet processed: $(cat "$tmp/err")"
fi
if ! "$O/tofmosaic" export --points "$dir" "$tmp" 2>"$tmp/err" && grep -q "must not exist" "$tmp/err"; then
  ok "export --points into an existing directory is refused"
else
  bad "export --points into an existing directory: $(cat "$tmp/err")"
fi
if ! tools/tofmosaic-e57 "$tmp/nowhere" 2>"$tmp/err" && grep -q "not a scan directory" "$tmp/err"; then
  ok "not a scan directory"
else
  bad "not a scan directory: $(cat "$tmp/err")"
fi
echo "check-e57: $fails failed"
[ "$fails" -eq 0 ]

#!/bin/bash
# A short soak (tools/soak; `make soak` runs 1000): 30 scans back to back
# through the running daemon with `tofmosaic scan`, none failing, with no
# file descriptor or thread more after the last than after the first, a
# peak RSS within the targets' 64 MB and no growth past 8 MB after the
# fifth scan (RSS not judged under ASan).
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

tools/soak --scans 30 --build "$BUILD" --out "$T/soak.csv" --check 2>"$T/soak.err" | tee "$T/soak.out" ||
  { cat "$T/soak.err"; fail "soak: $(tail -1 "$T/soak.out")"; }
ok "$(head -1 "$T/soak.out")"

# lib.bash - what the system tests share. Source it first thing:
#
#   . "$(dirname "$0")/lib.bash"; netns_reexec "$@"
#
# BUILD is the build tree under test (tests/run sets it); T is a fresh
# temporary directory, removed on exit; every daemon runs with the project's
# binaries from BUILD.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
BUILD=${BUILD:-build}
case $BUILD in /*) BUILD_ABS=$BUILD ;; *) BUILD_ABS=$PWD/$BUILD ;; esac
DAEMON=$BUILD_ABS/tofmosaicd
CLI=$BUILD_ABS/tofmosaic
TOOLS=$BUILD_ABS/testtools
T=$(mktemp -d -t tofmosaic-test.XXXXXX)
LCM_URL="udpm://239.255.76.67:7667?ttl=0"
cleanup_hooks=()
on_exit() { for h in "${cleanup_hooks[@]}"; do eval "$h" || true; done; rm -rf "$T"; }
trap on_exit EXIT

fail() { echo "FAIL: $*" >&2; exit 1; }
ok() { echo "ok: $*"; }

# Re-run this script inside a private network namespace (LCM udpm stays
# inside it).
netns_reexec() {
  if [ "${TM_IN_NETNS:-}" != 1 ]; then
    rm -rf "$T"; trap - EXIT
    exec tools/netns-run bash "$0" "$@"
  fi
}

# How unshare can give this script a mount namespace whose mounts stay in it:
# "private" where every mount can be made private (a machine), "unchanged"
# where / is no mount point and cannot be (a chroot, such as the fresh-root
# check) but a tmpfs mounted in a new namespace is seen not to reach this
# one; empty when neither holds (no CAP_SYS_ADMIN, or mounts that propagate).
mountns_propagation() {
  if unshare -m --propagation private true 2>/dev/null; then echo private; return; fi
  local probe
  probe=$(mktemp -d /tmp/tofmosaic-mountns.XXXXXX) || return 0
  if unshare -m --propagation unchanged sh -c 'mount -t tmpfs tofmosaic-probe "$1" && touch "$1/inside"' \
       sh "$probe" 2>/dev/null; then
    # the namespace is gone: a mount still seen here came back through a peer
    if mountpoint -q "$probe"; then umount -l "$probe" 2>/dev/null || true
    else echo unchanged; fi
  fi
  rmdir "$probe" 2>/dev/null || true
}

# A copy of the demo config writing under $T (scans, the command key made
# here, the replay mark), with extra "section.key=value" lines as arguments.
make_config() {
  local out=$1; shift
  sed -e "s|^root *=.*|root = $T/scans|" -e "s|^secret_file *=.*|secret_file = $T/command.key|" \
    -e "s|^seen_file *=.*|seen_file = $T/commands.seen|" conf/demo.conf >"$out"
  # the test's own key, as a box has one: commands are signed
  [ -e "$T/command.key" ] || "$CLI" keygen --out "$T/command.key" --group "$(id -gn)" >/dev/null
  local kv sec key val
  for kv in "$@"; do
    sec=${kv%%.*}; key=${kv#*.}; key=${key%%=*}; val=${kv#*=}
    # replace the key inside its section, or append the section
    python3 - "$out" "$sec" "$key" "$val" <<'PY'
import sys, re
path, sec, key, val = sys.argv[1:]
lines = open(path).read().split('\n')
out, cur, done = [], None, False
for l in lines:
    m = re.match(r'\s*\[(\w+)\]', l)
    if m:
        if cur == sec and not done:
            out.append(f'{key} = {val}'); done = True
        cur = m.group(1)
    elif cur == sec and re.match(rf'\s*{re.escape(key)}\s*=', l):
        l = f'{key} = {val}'; done = True
    out.append(l)
if not done:
    if cur != sec:
        out.append(f'[{sec}]')
    out.append(f'{key} = {val}')
open(path, 'w').write('\n'.join(out))
PY
  done
}

# Runs lcm-logger on the test network into $1 until stop_logger.
start_logger() {
  # lcm-logger 1.3.1 lists -l but its getopt string lacks it: use the long form
  lcm-logger -q -f --lcm-url="$LCM_URL" "$1" &
  LOGGER_PID=$!
  cleanup_hooks+=("kill $LOGGER_PID 2>/dev/null")
  sleep 0.3
}
stop_logger() { sleep 0.3; kill -INT "$LOGGER_PID"; wait "$LOGGER_PID" || true; }

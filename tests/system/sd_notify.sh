#!/bin/bash
# systemd's notify protocol without systemd: the daemon runs under a fake
# NOTIFY_SOCKET and WATCHDOG_USEC (tests/system/notify_check.py plays
# systemd): READY=1 only once the camera is there (or [daemon] ready_wait_s
# has passed, saying it is not), STATUS= following the scan, WATCHDOG=1 only
# while the worker answers, RELOADING=1 ... READY=1 on SIGHUP, STOPPING=1.
# The camera is the libmesasr stand-in, plugged in by a file. LCM is memq://:
# nothing here goes on a network.
. "$(dirname "$0")/lib.bash"

STANDIN=$BUILD_ABS/tests/libmesasr.so
[ -f "$STANDIN" ] || fail "no stand-in libmesasr in $BUILD/tests (make tests builds it)"
mkdir -p "$T/bdat"
"$TOOLS/sim_bdat" "$T/bdat" 8 10 || fail "sim_bdat"
export MESASR_STANDIN_DATA=$T/bdat

common=(lcm.url=memq:// store.fsync=false lcm.publish_frames=false scan.frames_per_stop=1)
make_config "$T/sr4k.conf" camera.backend=sr4k "sr4k.library=$STANDIN" sr4k.reopen_s=0.2 usb.presence=off \
  "${common[@]}"
make_config "$T/sr4k_wait.conf" camera.backend=sr4k "sr4k.library=$STANDIN" sr4k.reopen_s=0.2 usb.presence=off \
  daemon.ready_wait_s=2 "${common[@]}"
make_config "$T/sim.conf" "${common[@]}"

python3 tests/system/notify_check.py "$DAEMON" "$T"

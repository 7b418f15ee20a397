#!/usr/bin/env python3
"""notify_check.py - the daemon's notify protocol, without systemd.

Plays systemd's part: an AF_UNIX datagram socket as NOTIFY_SOCKET and
WATCHDOG_USEC in the daemon's environment, every datagram kept with its
arrival time. Run by sd_notify.sh (which makes the configs and the stand-in
camera's data); arguments: DAEMON T (the test's temporary directory).

Checks, each on a daemon started as a process:
 1. camera absent at start: STATUS= says what is waited for and READY=1 does
    not come; the camera plugged in: READY=1 with STATUS=idle; WATCHDOG=1
    keeps coming; a scan's STATUS= goes homing, moving k/8 ... finishing,
    idle; SIGHUP: RELOADING=1 with MONOTONIC_USEC=, then READY=1 (also
    when the new config is bad); SIGTERM: STOPPING=1 and exit 0.
 2. camera absent for good: READY=1 after [daemon] ready_wait_s, STATUS=
    saying there is no camera.
 3. the worker stalled (TOFMOSAICD_TEST_STALL_WORKER): WATCHDOG=1 stops
    while its heartbeat is stale and comes back after.
"""
import os
import re
import signal
import socket
import subprocess
import sys
import time

DAEMON, T = sys.argv[1], sys.argv[2]


def fail(msg):
    print(f"FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def ok(msg):
    print(f"ok: {msg}", flush=True)


class Daemon:
    """The daemon under a fake NOTIFY_SOCKET; msgs is [(t, {key: value})]."""

    def __init__(self, name, conf, env, watchdog_usec):
        self.name = name
        self.path = os.path.join(T, f"{name}.sock")
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.path)
        self.sock.settimeout(0.05)
        self.msgs = []
        e = dict(os.environ, NOTIFY_SOCKET=self.path, WATCHDOG_USEC=str(watchdog_usec), **env)
        e.pop("WATCHDOG_PID", None)
        self.log = open(os.path.join(T, f"{name}.log"), "w+")
        self.t0 = time.monotonic()
        self.proc = subprocess.Popen([DAEMON, "--config", conf], env=e, stdout=subprocess.DEVNULL,
                                     stderr=self.log)

    def pump(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data = self.sock.recv(4096)
            except socket.timeout:
                continue
            kv = dict(l.split("=", 1) for l in data.decode().split("\n") if "=" in l)
            self.msgs.append((time.monotonic() - self.t0, kv))

    def wait_for(self, pred, seconds, what):
        """Pumps until a message satisfies pred; returns its index."""
        start = len(self.msgs)
        end = time.monotonic() + seconds
        while True:
            for i in range(start, len(self.msgs)):
                if pred(self.msgs[i][1]):
                    return i
            start = len(self.msgs)
            if time.monotonic() > end:
                self.dump()
                fail(f"{self.name}: waited {seconds} s for {what}")
            if self.proc.poll() is not None:
                # what it sent before it exited may still be in the socket
                self.pump(0.2)
                for i in range(start, len(self.msgs)):
                    if pred(self.msgs[i][1]):
                        return i
                self.dump()
                fail(f"{self.name}: the daemon exited ({self.proc.returncode}) while waiting for {what}")
            self.pump(0.1)

    def statuses(self, since=0):
        return [kv["STATUS"] for _, kv in self.msgs[since:] if "STATUS" in kv]

    def dump(self):
        for t, kv in self.msgs:
            if kv != {"WATCHDOG": "1"}:
                print(f"  {t:7.2f} {kv}", file=sys.stderr)
        self.log.seek(0)
        sys.stderr.write(self.log.read()[-3000:])

    def stop(self):
        self.proc.send_signal(signal.SIGTERM)
        i = self.wait_for(lambda kv: kv.get("STOPPING") == "1", 5, "STOPPING=1")
        rc = self.proc.wait(5)
        self.pump(0.1)
        self.sock.close()
        return i, rc


def watchdogs(d, since=0):
    return [t for t, kv in d.msgs[since:] if kv.get("WATCHDOG") == "1"]


stand_in = {"MESASR_STANDIN_PRESENT_FILE": os.path.join(T, "plugged")}

# --- 1. READY=1 once the camera is there; STATUS= follows the scan --------
d = Daemon("plug", os.path.join(T, "sr4k.conf"), stand_in, 4000000)
d.wait_for(lambda kv: kv.get("STATUS", "").startswith("starting: waiting for the camera"), 10,
           "STATUS=starting: waiting for the camera")
d.pump(1.5)
if any("READY" in kv for _, kv in d.msgs):
    d.dump()
    fail("READY=1 without a camera")
ok(f"camera absent: no READY=1, STATUS={d.statuses()[-1]!r}")

open(os.path.join(T, "plugged"), "w").close()
t_plug = time.monotonic() - d.t0
i = d.wait_for(lambda kv: kv.get("READY") == "1", 10, "READY=1 after the camera came")
if d.msgs[i][1].get("STATUS") != "idle":
    d.dump()
    fail(f"READY=1 came with STATUS={d.msgs[i][1].get('STATUS')!r}, not idle")
ok(f"camera plugged in: READY=1 {d.msgs[i][0] - t_plug:.2f} s later, STATUS=idle")

d.pump(2.5)
wd = watchdogs(d)
if len(wd) < 3:
    d.dump()
    fail(f"only {len(wd)} WATCHDOG=1 in {d.msgs[-1][0]:.1f} s (expected one a second)")
gaps = sorted(b - a for a, b in zip(wd, wd[1:]))
# a tick every WATCHDOG_USEC / 4; systemd acts on a gap of WATCHDOG_USEC. (The
# main thread may be late by what opening the camera takes: ~1 s under ASan
# on a loaded machine.)
if not 0.8 <= gaps[len(gaps) // 2] <= 1.3 or gaps[-1] >= 4.0:
    fail(f"WATCHDOG=1 gaps {gaps}: expected ~1 s (WATCHDOG_USEC / 4), none of 4 s")
ok(f"{len(wd)} WATCHDOG=1 so far, gaps {gaps[0]:.2f}-{gaps[-1]:.2f} s")

n0 = len(d.msgs)
d.proc.send_signal(signal.SIGUSR1)
d.wait_for(lambda kv: kv.get("STATUS", "").startswith("idle") and d.statuses(n0)[0] != "idle", 60,
           "STATUS back to idle after the scan")
seq = d.statuses(n0)
if not seq[0].startswith("homing, scan "):
    fail(f"the scan's first STATUS= is {seq[0]!r}")
moving = [int(m.group(1)) for s in seq for m in [re.match(r"moving (\d+)/8, scan ", s)] if m]
if moving != list(range(0, 8)):   # frames done of planned, as status_t counts
    fail(f"moving k/8 went {moving}, expected 0..7: {seq}")
if not any(s.startswith("capturing 7/8") for s in seq) or not any(s.startswith("finishing 8/8") for s in seq):
    fail(f"no capturing 7/8 or finishing 8/8: {seq}")
if seq[-1] != "idle":
    fail(f"the scan ended in STATUS={seq[-1]!r}")
ok(f"scan: {len(seq)} STATUS= changes, {seq[0]!r} ... {seq[-2]!r}, {seq[-1]!r}")
n0 = len(d.msgs)
d.pump(2.5)
if not watchdogs(d, n0):
    fail("WATCHDOG=1 stopped after the scan")

n0 = len(d.msgs)
d.proc.send_signal(signal.SIGHUP)
i = d.wait_for(lambda kv: kv.get("READY") == "1", 5, "READY=1 after SIGHUP")
rel = [kv for _, kv in d.msgs[n0:i] if kv.get("RELOADING") == "1"]
if not rel:
    d.dump()
    fail("no RELOADING=1 before READY=1")
mono = int(rel[0].get("MONOTONIC_USEC", "0"))
now = time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000
if not 0 < now - mono < 5_000_000:
    fail(f"MONOTONIC_USEC={mono} is not CLOCK_MONOTONIC a moment ago ({now})")
ok(f"SIGHUP: RELOADING=1 MONOTONIC_USEC={mono} ({(now - mono) / 1000:.0f} ms ago), READY=1")

good = open(os.path.join(T, "sr4k.conf")).read()
with open(os.path.join(T, "sr4k.conf"), "a") as f:
    f.write("\n[scan]\nstops = many\n")
n0 = len(d.msgs)
d.proc.send_signal(signal.SIGHUP)
i = d.wait_for(lambda kv: kv.get("READY") == "1", 5, "READY=1 after SIGHUP with a bad config")
if not any(kv.get("RELOADING") == "1" for _, kv in d.msgs[n0:i]):
    fail("no RELOADING=1 before the refused reload's READY=1")
d.pump(0.3)
d.log.seek(0)
if "reload refused" not in d.log.read():
    fail("the bad config was not refused")
open(os.path.join(T, "sr4k.conf"), "w").write(good)
ok("SIGHUP with a bad config: RELOADING=1, refused, READY=1 with the old one")

i, rc = d.stop()
if rc != 0:
    fail(f"SIGTERM: exit {rc}")
if d.msgs[i][1].get("STATUS") != "stopping":
    fail(f"STOPPING=1 came with STATUS={d.msgs[i][1].get('STATUS')!r}")
after = [kv for _, kv in d.msgs[i + 1:] if "STATUS" in kv or "READY" in kv]
if after:
    fail(f"messages after STOPPING=1: {after}")
ok("SIGTERM: STOPPING=1, exit 0")

# --- 2. no camera for good: READY=1 after the wait, saying so --------------
os.unlink(os.path.join(T, "plugged"))
d = Daemon("absent", os.path.join(T, "sr4k_wait.conf"), stand_in, 4000000)
i = d.wait_for(lambda kv: kv.get("READY") == "1", 15, "READY=1 after ready_wait_s")
t = d.msgs[i][0]
st = d.msgs[i][1].get("STATUS", "")
if t < 1.9:
    fail(f"READY=1 after {t:.2f} s, before ready_wait_s = 2")
if not st.startswith("no camera: "):
    fail(f"READY=1 without the camera came with STATUS={st!r}")
d.log.seek(0)
if "ready without the camera after 2 s" not in d.log.read():
    fail("the log does not say it is ready without the camera")
ok(f"camera absent for good: READY=1 after {t:.2f} s, STATUS={st!r}")
_, rc = d.stop()
if rc != 0:
    fail(f"SIGTERM without a camera: exit {rc}")

# --- 3. a stalled worker starves the watchdog ------------------------------
# WATCHDOG_USEC 2 s: a tick every 0.5 s; fresh is a heartbeat under 2 s old
# (notify_max_age_us's floor). The worker stops answering at 2 s for 5 s.
d = Daemon("stall", os.path.join(T, "sim.conf"), {"TOFMOSAICD_TEST_STALL_WORKER": "2,5"}, 2000000)
d.wait_for(lambda kv: kv.get("READY") == "1", 10, "READY=1 (sim camera)")
d.pump(11 - (time.monotonic() - d.t0))
wd = watchdogs(d)
gaps = [(b - a, a) for a, b in zip(wd, wd[1:])]
big = [(g, a) for g, a in gaps if g > 2.5]   # ticks are 0.5 s apart, or late by a loaded machine
if len(big) != 1:
    d.dump()
    fail(f"expected one gap in WATCHDOG=1 while the worker stalled, got {big}; ticks at {wd}")
g, a = big[0]
# the stall runs 2..7 s after the worker starts; its last beat before it is
# up to one idle beat (1 s) old, so the beat is stale from 3-4 s to 7 s
# (plus the start-up, slower under ASan)
if not (2.5 <= g <= 6.0 and 2.0 <= a <= 6.0):
    fail(f"the gap is {g:.2f} s from {a:.2f} s; expected 3-5 s from 2.5-4.5 s")
if len([t for t in wd if t > a + g]) < 2:
    fail(f"WATCHDOG=1 did not come back after the stall: ticks at {wd}")
d.log.seek(0)
log = d.log.read()
if "not feeding it" not in log or "answers again" not in log:
    fail("the starved watchdog is not logged")
ok(f"worker stalled 2-7 s: no WATCHDOG=1 from {a:.2f} s for {g:.2f} s, then again ({len(wd)} in all)")
_, rc = d.stop()
if rc != 0:
    fail(f"SIGTERM after the stall: exit {rc}")

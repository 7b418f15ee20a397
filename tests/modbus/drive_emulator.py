#!/usr/bin/env python3
"""drive_emulator.py - a Modbus stepper drive for the tests, written from the
drives' register maps (ARCHITECTURE.md, "Facts the code relies on"), not from
tofmosaic's client. Built on pymodbus 3.0.0 (the version Debian 12 ships and
requirements.txt pins).

    drive_emulator.py --profile oriental-az|cia402|generic
                      (--tcp PORT | --rtu DEVICE) [--slave N] [--ctl SOCKET]
                      [--ready FILE] [--word-order high-first|low-first]
                      [--start-steps N] [--home-speed HZ]

--tcp 0 picks a free port on 127.0.0.1; the port actually bound is written
to the --ready file (the device for RTU) once the server listens. The
motor starts at an unknown angle (--start-steps) and moves at the speed it
was commanded, in real time.

The control channel (--ctl, a UNIX socket) takes one command per line and
answers one line:

    status                  JSON: position, target, moving, homed, alarm, requests, ...
    alarm CODE [DELAY]      raise alarm CODE DELAY s (default 0.1) into the move
                            under way, or into the next one; "now" raises it at once
    arrival CODE MOVE DELAY raise alarm CODE DELAY s after move MOVE (as status
                            counts moves) has ended: at a stop, without a
                            watcher's race against the settle
    inmove CODE MOVE DELAY  raise alarm CODE DELAY s into move MOVE
    silent on|off           read requests and answer nothing
    exception CODE [N]      answer the next N requests (default: all) with exception CODE;
                            "exception off" stops
    corrupt N|on|off        corrupt the next N answers (bad CRC on RTU, a foreign
                            protocol id and garbled PDU on TCP)
    delay MS                answer every request MS ms late (0: on time); the
                            server does nothing else meanwhile, as a slow drive
    quit                    stop the server

The answers are manipulated after the request was carried out, as when a
reply is lost or damaged on the wire. An unknown register answers exception
02, an out-of-range value exception 04 (what the AZ manual says its drives
do), a wrong slave id nothing at all.
"""
import argparse
import asyncio
import json
import logging
import os
import struct
import sys
import time

from pymodbus.datastore import ModbusServerContext
from pymodbus.factory import ServerDecoder
from pymodbus.interfaces import IModbusSlaveContext
from pymodbus.pdu import ExceptionResponse
from pymodbus.server.async_io import ModbusSerialServer, ModbusSingleRequestHandler, ModbusTcpServer
from pymodbus.transaction import ModbusRtuFramer, ModbusSocketFramer

log = logging.getLogger("drive")


class OutOfRange(Exception):
    """pymodbus answers an exception raised by the datastore with 04."""


class Motor:
    """The mechanics shared by every profile: a position in steps that moves
    towards a target at a commanded speed, homing to 0, and an alarm that
    stops everything until it is reset."""

    def __init__(self, start_steps):
        self.pos = float(start_steps)
        self.cmd = float(start_steps)   # command position
        self.target = float(start_steps)
        self.speed = 0.0                # steps/s of the motion under way
        self.moving = False
        self.homing = False
        self.homed = False
        self.alarm = 0
        self.armed_alarm = None         # (code, delay) for the current or next move
        self.alarm_at = None            # monotonic time the armed alarm fires
        self.t = time.monotonic()
        self.moves = 0
        self.stops = 0
        self.resets = 0
        self.arrival = None             # [code, move, delay, time the move ended]
        self.move_alarm = None          # (code, move, delay): an alarm into that move

    def update(self):
        now = time.monotonic()
        dt, self.t = now - self.t, now
        if self.moving and self.alarm_at is not None and now >= self.alarm_at:
            self.advance(dt - (now - self.alarm_at))
            self.raise_alarm(self.armed_alarm[0])
            return
        if self.moving:
            self.advance(dt)
        if self.arrival and self.moves >= self.arrival[1] and not self.moving:
            if self.arrival[3] is None:
                self.arrival[3] = now
            if now - self.arrival[3] >= self.arrival[2]:
                code = self.arrival[0]
                self.arrival = None
                self.raise_alarm(code)

    def advance(self, dt):
        step = self.speed * max(dt, 0.0)
        d = self.target - self.pos
        if abs(d) <= step:
            self.pos = self.target
            self.moving = False
            if self.homing:
                self.homing = False
                self.homed = True
        else:
            self.pos += step if d > 0 else -step

    def start(self, target, speed, homing=False):
        if self.alarm:
            log.info("start refused: alarm 0x%x", self.alarm)
            return False
        self.update()
        self.target = float(target)
        self.cmd = float(target)
        self.speed = float(speed)
        self.moving = self.pos != self.target
        self.homing = homing
        if homing:
            self.homed = False
            if not self.moving:
                self.homed = True
        self.moves += 1
        if self.move_alarm and self.moves == self.move_alarm[1]:
            self.armed_alarm = (self.move_alarm[0], self.move_alarm[2])
            self.move_alarm = None
        if self.armed_alarm and self.alarm_at is None:
            self.alarm_at = time.monotonic() + self.armed_alarm[1]
        log.info("%s to %d at %d steps/s", "home" if homing else "move", target, speed)
        return True

    def stop(self):
        self.update()
        self.moving = False
        self.target = self.cmd = self.pos
        if self.homing:
            self.homing = False
        self.stops += 1

    def raise_alarm(self, code):
        self.moving = False
        self.homing = False
        self.target = self.cmd = self.pos
        self.alarm = code
        self.armed_alarm = None
        self.alarm_at = None
        log.info("alarm 0x%x at %d steps", code, self.pos)

    def arm_alarm(self, code, delay):
        self.update()
        self.armed_alarm = (code, delay)
        self.alarm_at = time.monotonic() + delay if self.moving else None

    def reset_alarm(self):
        if self.alarm:
            log.info("alarm 0x%x reset", self.alarm)
        self.alarm = 0
        self.resets += 1


def split32(v, high_first):
    v &= 0xFFFFFFFF
    hi, lo = v >> 16, v & 0xFFFF
    return [hi, lo] if high_first else [lo, hi]


def join32(words, high_first, signed=True):
    hi, lo = (words[0], words[1]) if high_first else (words[1], words[0])
    v = (hi << 16) | lo
    if signed and v & 0x80000000:
        v -= 1 << 32
    return v


class Registers(IModbusSlaveContext):
    """Holding registers of one profile. Subclasses name the registers
    (self.regs: address -> value, only those exist) and react to writes."""

    def __init__(self, motor, high_first=True):
        self.m = motor
        self.high_first = high_first
        self.regs = {}
        self.requests = 0

    # IModbusSlaveContext
    def reset(self):
        pass

    def validate(self, fx, address, count=1):
        self.requests += 1
        if fx not in (3, 6, 16):
            return False
        return all(a in self.regs for a in range(address, address + count))

    def getValues(self, fx, address, count=1):
        self.m.update()
        self.refresh()
        return [self.regs[a] for a in range(address, address + count)]

    def setValues(self, fx, address, values):
        self.m.update()
        old = {a: self.regs[a] for a in range(address, address + len(values))}
        for i, v in enumerate(values):
            self.regs[address + i] = v & 0xFFFF
        try:
            self.written(address, len(values), old)
        except OutOfRange:
            for a, v in old.items():
                self.regs[a] = v
            raise
        self.refresh()

    # helpers
    def get32(self, a, signed=True):
        return join32([self.regs[a], self.regs[a + 1]], self.high_first, signed)

    def put32(self, a, v):
        self.regs[a], self.regs[a + 1] = split32(int(v), self.high_first)

    def touched(self, a, first, count, width=1):
        return first < a + width and a < first + count

    def refresh(self):
        raise NotImplementedError

    def written(self, first, count, old):
        raise NotImplementedError

    def state(self):
        return {}


class OrientalAZ(Registers):
    """Oriental Motor AZ: direct data operation at 0058h-0069h, driver input
    command 007Ch-007Dh, driver output status 007Eh-007Fh, present alarm
    0080h-0081h, alarm reset 0180h-0181h, command position 00C6h, feedback
    position 00CCh. Every value is 32 bits, upper word first."""

    DD = 0x0058        # operation data no., type, position, speed, rate, decel, current, trigger, forward
    INPUT = 0x007C
    STATUS = 0x007E
    ALARM = 0x0080
    ALARM_RESET = 0x0180
    CMD_POS = 0x00C6
    FB_POS = 0x00CC
    IN_START, IN_ZHOME, IN_STOP, IN_FREE, IN_ALM_RST = 3, 4, 5, 6, 7
    HOME_END, READY, ALM_A, SYS_BSY, MOVE, IN_POS = 4, 5, 7, 8, 13, 14
    HOME_SPEED = 20000  # Hz: the drive's own return-to-home speed (--home-speed)

    def __init__(self, motor, high_first=True):
        super().__init__(motor, True)   # the AZ's order is fixed
        for a in list(range(self.DD, self.DD + 18)) + list(range(self.INPUT, self.ALARM + 2)) + \
                [self.ALARM_RESET, self.ALARM_RESET + 1, self.CMD_POS, self.CMD_POS + 1,
                 self.FB_POS, self.FB_POS + 1]:
            self.regs[a] = 0
        self.refresh()

    def refresh(self):
        m = self.m
        s = 0
        if m.homed and not m.moving:
            s |= 1 << self.HOME_END
        if not m.moving and not m.alarm:
            s |= 1 << self.READY
        if m.alarm:
            s |= 1 << self.ALM_A
        if m.moving:
            s |= 1 << self.MOVE
        if not m.moving and abs(m.pos - m.cmd) < 1:
            s |= 1 << self.IN_POS
        self.put32(self.STATUS, s)
        self.put32(self.ALARM, m.alarm)
        self.put32(self.CMD_POS, round(m.cmd))
        self.put32(self.FB_POS, round(m.pos))

    def written(self, first, count, old):
        if any(self.touched(a, first, count, 2) for a in (self.STATUS, self.ALARM, self.CMD_POS, self.FB_POS)):
            raise OutOfRange("read-only register written")
        if self.touched(self.DD + 14, first, count, 2) and self.get32(self.DD + 14) == 1:
            self.regs[self.DD + 14] = self.regs[self.DD + 15] = 0   # the trigger is consumed
            self.direct_operation()
        if self.touched(self.INPUT, first, count, 2):
            was = join32([old.get(self.INPUT, self.regs[self.INPUT]),
                          old.get(self.INPUT + 1, self.regs[self.INPUT + 1])], True, False)
            now = self.get32(self.INPUT, False)
            rising = now & ~was
            if rising & (1 << self.IN_ALM_RST):
                self.m.reset_alarm()
            if rising & (1 << self.IN_STOP):
                self.m.stop()
            if rising & (1 << self.IN_ZHOME):
                self.m.start(0, self.HOME_SPEED, homing=True)
        if self.touched(self.ALARM_RESET, first, count, 2):
            was = join32([old.get(self.ALARM_RESET, self.regs[self.ALARM_RESET]),
                          old.get(self.ALARM_RESET + 1, self.regs[self.ALARM_RESET + 1])], True, False)
            if self.get32(self.ALARM_RESET, False) == 1 and was != 1:
                self.m.reset_alarm()

    def direct_operation(self):
        d = [self.get32(self.DD + 2 * i) for i in range(9)]
        _no, op, pos, speed, rate, decel, current, _trig, _fwd = d
        if op not in (1, 2, 3):
            raise OutOfRange(f"operation type {op}")
        if not 1 <= speed <= 4000000 or not 1 <= rate <= 1000000000 or not 1 <= decel <= 1000000000:
            raise OutOfRange(f"speed {speed} rate {rate} decel {decel}")
        if not 0 <= current <= 1000:
            raise OutOfRange(f"current {current}")
        target = pos if op == 1 else (self.m.cmd + pos if op == 2 else self.m.pos + pos)
        self.m.start(target, speed)

    def state(self):
        return {"input": self.get32(self.INPUT, False), "operation_type": self.get32(self.DD + 2)}


class CiA402(Registers):
    """CiA-402 over Modbus: control word 6040h, status word 6041h, mode 6060h
    (1 profile position, 6 homing), target 607Ah, actual position 6064h,
    profile velocity 6081h, acceleration 6083h, error code 603Fh; 32-bit
    objects as two registers."""

    CW, SW, MODE, MODE_DISPLAY, TARGET, ACTUAL, VELOCITY, ACCEL, ERROR = \
        0x6040, 0x6041, 0x6060, 0x6061, 0x607A, 0x6064, 0x6081, 0x6083, 0x603F
    DISABLED, READY, SWITCHED_ON, ENABLED, FAULT = "switch on disabled", "ready to switch on", \
        "switched on", "operation enabled", "fault"
    HOME_SPEED = 20000

    def __init__(self, motor, high_first=True):
        super().__init__(motor, high_first)
        for a in (self.CW, self.SW, self.MODE, self.MODE_DISPLAY, self.ERROR):
            self.regs[a] = 0
        for a in (self.TARGET, self.ACTUAL, self.VELOCITY, self.ACCEL):
            self.regs[a] = self.regs[a + 1] = 0
        self.ds = self.DISABLED
        self.halted = False
        self.refresh()

    def refresh(self):
        m = self.m
        if m.alarm:
            self.ds = self.FAULT
        base = {self.DISABLED: 0x0040, self.READY: 0x0021, self.SWITCHED_ON: 0x0023,
                self.ENABLED: 0x0027, self.FAULT: 0x0008}[self.ds]
        s = base | (1 << 4 if self.ds != self.DISABLED else 0) | (1 << 5 if self.ds != self.FAULT else 0)
        s |= 1 << 9  # remote
        if not m.moving:
            s |= 1 << 10   # target reached (or halted and at rest)
        mode = self.regs[self.MODE] & 0xFF
        if mode == 6 and m.homed and not m.moving:
            s |= 1 << 12   # homing attained
        self.regs[self.SW] = s
        self.regs[self.MODE_DISPLAY] = self.regs[self.MODE]
        self.regs[self.ERROR] = m.alarm & 0xFFFF
        self.put32(self.ACTUAL, round(m.pos))

    def written(self, first, count, old):
        if any(self.touched(a, first, count, w) for a, w in
               ((self.SW, 1), (self.ACTUAL, 2), (self.MODE_DISPLAY, 1), (self.ERROR, 1))):
            raise OutOfRange("read-only object written")
        if self.touched(self.MODE, first, count) and self.regs[self.MODE] & 0xFF not in (1, 6):
            raise OutOfRange(f"mode {self.regs[self.MODE]}")
        if self.touched(self.VELOCITY, first, count, 2) and not 0 < self.get32(self.VELOCITY, False) <= 4000000:
            raise OutOfRange("profile velocity")
        if self.touched(self.CW, first, count):
            self.control(old.get(self.CW, self.regs[self.CW]), self.regs[self.CW])

    def control(self, was, cw):
        m = self.m
        if self.ds == self.FAULT:
            if cw & 0x80 and not was & 0x80:
                m.reset_alarm()
                self.ds = self.DISABLED
            return
        if cw & 0x82 == 0x00:                   # disable voltage
            m.stop()
            self.ds = self.DISABLED
        elif cw & 0x87 == 0x06:                 # shutdown
            if self.ds == self.ENABLED:
                m.stop()
            self.ds = self.READY
        elif cw & 0x8F == 0x07:                 # switch on
            if self.ds in (self.READY, self.ENABLED):
                if self.ds == self.ENABLED:
                    m.stop()
                self.ds = self.SWITCHED_ON
        elif cw & 0x8F == 0x0F:                 # enable operation
            if self.ds in (self.SWITCHED_ON, self.ENABLED):
                self.ds = self.ENABLED
        if self.ds != self.ENABLED:
            return
        if cw & 0x100:                          # halt
            if m.moving:
                m.stop()
            return
        if cw & 0x10 and not was & 0x10:        # new set-point / start homing
            mode = self.regs[self.MODE] & 0xFF
            if mode == 6:
                m.start(0, self.HOME_SPEED, homing=True)
            elif mode == 1:
                v = self.get32(self.VELOCITY, False)
                if v <= 0:
                    raise OutOfRange("no profile velocity")
                m.start(self.get32(self.TARGET), v)

    def state(self):
        return {"device_state": self.ds, "mode": self.regs[self.MODE]}


class Generic(Registers):
    """A drive with a plain register map of its own (the addresses below are
    this emulated drive's, as a manual would list them): status 0100h (bit 0
    ready, 1 moving, 2 in position, 3 alarm, 4 home end), alarm code 0101h,
    actual position 0102h-0103h, target 0110h-0111h, speed [steps/s]
    0112h-0113h, acceleration 0114h-0115h, command 0120h (bit 0 start, 1
    home, 2 stop, 3 alarm reset; acted on when a bit goes from 0 to 1)."""

    STATUS, ALARM, POS, TARGET, SPEED, ACCEL, CMD = 0x100, 0x101, 0x102, 0x110, 0x112, 0x114, 0x120
    HOME_SPEED = 20000

    def __init__(self, motor, high_first=True):
        super().__init__(motor, high_first)
        for a in (self.STATUS, self.ALARM, self.CMD):
            self.regs[a] = 0
        for a in (self.POS, self.TARGET, self.SPEED, self.ACCEL):
            self.regs[a] = self.regs[a + 1] = 0
        self.refresh()

    def refresh(self):
        m = self.m
        s = 0
        if not m.moving and not m.alarm:
            s |= 1
        if m.moving:
            s |= 2
        if not m.moving and abs(m.pos - m.cmd) < 1:
            s |= 4
        if m.alarm:
            s |= 8
        if m.homed and not m.moving:
            s |= 16
        self.regs[self.STATUS] = s
        self.regs[self.ALARM] = m.alarm & 0xFFFF
        self.put32(self.POS, round(m.pos))

    def written(self, first, count, old):
        if any(self.touched(a, first, count, w) for a, w in ((self.STATUS, 1), (self.ALARM, 1), (self.POS, 2))):
            raise OutOfRange("read-only register written")
        if self.touched(self.CMD, first, count):
            was, now = old.get(self.CMD, 0), self.regs[self.CMD]
            rising = now & ~was
            if rising & 8:
                self.m.reset_alarm()
            if rising & 4:
                self.m.stop()
            if rising & 2:
                self.m.start(0, self.HOME_SPEED, homing=True)
            if rising & 1:
                v = self.get32(self.SPEED, False)
                if not 0 < v <= 4000000:
                    raise OutOfRange("speed")
                self.m.start(self.get32(self.TARGET), v)


class SerialHandler(ModbusSingleRequestHandler):
    """pymodbus 3.0.0 from PyPI hands create_serial_connection a handler
    instance where a protocol factory belongs (Debian's 3.0.0-7 passes a
    factory); an instance that returns itself when called serves both."""

    def __call__(self):
        return self


PROFILES = {"oriental-az": OrientalAZ, "cia402": CiA402, "generic": Generic}


class Faults:
    """What the control channel asked the answers to suffer."""

    def __init__(self, rtu):
        self.rtu = rtu
        self.silent = False
        self.exception = 0
        self.exception_left = -1   # -1: until told otherwise
        self.corrupt_left = 0
        self.delay_s = 0.0
        self.answered = self.dropped = self.excepted = self.corrupted = 0
        self.framer = ModbusRtuFramer(ServerDecoder()) if rtu else ModbusSocketFramer(ServerDecoder())

    def manipulate(self, response):
        if self.delay_s > 0:
            time.sleep(self.delay_s)
        if self.silent:
            self.dropped += 1
            response.should_respond = False   # (an empty write upsets serial_asyncio)
            return response, False
        if self.exception:
            code = self.exception
            if self.exception_left > 0:
                self.exception_left -= 1
                if self.exception_left == 0:
                    self.exception = 0
            self.excepted += 1
            exc = ExceptionResponse(response.function_code & 0x7F, code)
            exc.transaction_id = response.transaction_id
            exc.unit_id = response.unit_id
            return exc, False
        if self.corrupt_left:
            if self.corrupt_left > 0:
                self.corrupt_left -= 1
            self.corrupted += 1
            pkt = bytearray(self.framer.buildPacket(response))
            if self.rtu:
                pkt[-1] ^= 0xA5                      # the CRC no longer matches
            else:
                pkt[2:4] = b"\x5a\x5a"               # not protocol 0
                for i in range(7, len(pkt)):
                    pkt[i] ^= 0x3C
            return bytes(pkt), True
        self.answered += 1
        return response, False


async def control_channel(path, motor, regs, faults, stop):
    async def client(reader, writer):
        while line := await reader.readline():
            words = line.decode(errors="replace").split()
            try:
                answer = command(words)
            except (ValueError, IndexError) as exc:
                answer = f"error: {exc}"
            writer.write((answer + "\n").encode())
            await writer.drain()
            if words and words[0] == "quit":
                stop.set()
        writer.close()

    def onoff(w):
        if w not in ("on", "off"):
            raise ValueError("expected on or off")
        return w == "on"

    def command(w):
        if not w:
            return "error: empty command"
        if w[0] == "status":
            motor.update()
            st = {"position": round(motor.pos), "target": round(motor.target), "moving": motor.moving,
                  "homing": motor.homing, "homed": motor.homed, "alarm": motor.alarm,
                  "moves": motor.moves, "stops": motor.stops, "resets": motor.resets,
                  "requests": regs.requests, "answered": faults.answered, "dropped": faults.dropped,
                  "excepted": faults.excepted, "corrupted": faults.corrupted}
            st.update(regs.state())
            return json.dumps(st)
        if w[0] == "alarm":
            code = int(w[1], 0)
            if len(w) > 2 and w[2] == "now":
                motor.update()
                motor.raise_alarm(code)
            else:
                motor.arm_alarm(code, float(w[2]) if len(w) > 2 else 0.1)
            return "ok"
        if w[0] == "arrival" and len(w) == 4:
            motor.update()
            motor.arrival = [int(w[1], 0), int(w[2]), float(w[3]), None]
            return "ok"
        if w[0] == "inmove" and len(w) == 4:
            motor.move_alarm = (int(w[1], 0), int(w[2]), float(w[3]))
            return "ok"
        if w[0] == "silent":
            faults.silent = onoff(w[1])
            return "ok"
        if w[0] == "exception":
            if w[1] == "off":
                faults.exception = 0
            else:
                faults.exception = int(w[1], 0)
                faults.exception_left = int(w[2]) if len(w) > 2 else -1
            return "ok"
        if w[0] == "corrupt":
            faults.corrupt_left = {"on": -1, "off": 0}.get(w[1]) if w[1] in ("on", "off") else int(w[1])
            return "ok"
        if w[0] == "delay":
            faults.delay_s = max(0.0, float(w[1]) / 1000.0)
            return "ok"
        if w[0] == "quit":
            return "ok"
        return f"error: unknown command {w[0]}"

    if os.path.exists(path):
        os.unlink(path)
    return await asyncio.start_unix_server(client, path)


async def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", choices=sorted(PROFILES), required=True)
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument("--tcp", type=int, metavar="PORT", help="listen on 127.0.0.1:PORT (0: any free port)")
    where.add_argument("--rtu", metavar="DEVICE", help="serve RTU on this serial device (one end of a pty pair)")
    ap.add_argument("--baud", type=int, default=115200)
    ap.add_argument("--slave", type=int, default=1)
    ap.add_argument("--word-order", choices=("high-first", "low-first"), default="high-first",
                    help="32-bit values (cia402, generic; the AZ is always high-first)")
    ap.add_argument("--start-steps", type=int, default=12345, help="position at power-on, before homing")
    ap.add_argument("--home-speed", type=int, default=20000, help="the drive's own homing speed [steps/s]")
    ap.add_argument("--ctl", metavar="SOCKET", help="UNIX socket of the control channel")
    ap.add_argument("--ready", metavar="FILE", help="written with the TCP port (or the device) once serving")
    ap.add_argument("-v", "--verbose", action="store_true")
    a = ap.parse_args()
    logging.basicConfig(level=logging.INFO if a.verbose else logging.WARNING,
                        format="drive: %(message)s", stream=sys.stderr)
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)

    motor = Motor(a.start_steps)
    for cls in PROFILES.values():
        cls.HOME_SPEED = a.home_speed
    regs = PROFILES[a.profile](motor, a.word_order == "high-first")
    context = ModbusServerContext(slaves={a.slave: regs}, single=False)
    faults = Faults(a.rtu is not None)
    stop = asyncio.Event()
    ctl = await control_channel(a.ctl, motor, regs, faults, stop) if a.ctl else None

    if a.rtu:
        server = ModbusSerialServer(context, framer=ModbusRtuFramer, port=a.rtu, baudrate=a.baud,
                                    bytesize=8, parity="N", stopbits=1, timeout=0.05, handler=SerialHandler,
                                    ignore_missing_slaves=True, response_manipulator=faults.manipulate)
        await server.start()
        where_ready = a.rtu
        task = asyncio.create_task(server.serve_forever())
    else:
        server = ModbusTcpServer(context, framer=ModbusSocketFramer, address=("127.0.0.1", a.tcp),
                                 allow_reuse_address=True, ignore_missing_slaves=True,
                                 response_manipulator=faults.manipulate)
        task = asyncio.create_task(server.serve_forever())
        await server.serving
        where_ready = str(server.server.sockets[0].getsockname()[1])
    if a.ready:
        tmp = a.ready + ".tmp"
        with open(tmp, "w") as f:
            f.write(where_ready + "\n")
        os.rename(tmp, a.ready)
    log.info("%s serving on %s", a.profile, where_ready)
    await stop.wait()
    task.cancel()
    if ctl:
        ctl.close()
    if a.rtu:
        await server.shutdown()
    else:
        await server.server_close()


if __name__ == "__main__":
    try:
        asyncio.run(main())
    except KeyboardInterrupt:
        pass

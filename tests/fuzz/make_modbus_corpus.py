#!/usr/bin/env python3
"""make_modbus_corpus.py - writes the seed corpus of fuzz_modbus: the drive's
answers for a home, moves, an alarm, silence and exceptions, in the input
layout fuzz_modbus.c describes (a record per command, then one outcome
byte per transaction, 0xff = answered, and two bytes per register read)."""
import os
import random

D = os.path.join(os.path.dirname(__file__), "corpus", "modbus")
OK = [0xFF]


def read(vals, err=0xFF):
    out = [err]
    for v in vals:
        out += [v >> 8, v & 0xFF]
    return out


def w(name, b):
    with open(os.path.join(D, name), "wb") as f:
        f.write(bytes(b))


os.makedirs(D, exist_ok=True)
# oriental-az: home (status, ZHOME on and off), moving, home end; a move; an alarm in a move
seq = [0]
seq += [0, 0] + read([0, 0x0020, 0, 0]) + OK + OK
seq += [3, 0] + read([0, 0x2000, 0, 0]) + read([0, 500])
seq += [3, 0] + read([0, 0x4030, 0, 0]) + read([0, 0])
seq += [1, 138] + OK + read([0, 0x2000, 0, 0]) + read([0, 400])
seq += [3, 0] + read([0, 0x4020, 0, 0]) + read([0, 833])
seq += [1, 140] + OK + read([0, 0x2080, 0, 0x30]) + read([0, 900])
w("az_home_move_alarm.bin", seq)
# oriental-az: every try of a poll times out
w("az_silent.bin", [0] + [3, 0] + [0] * 3 + [0] * 16)
# cia402, low word first: the enable sequence, homing, a move, a fault with its error code
seq = [1 | 4]
seq += [0, 0] + read([0x0040]) + read([0x0040]) + OK * 3 + read([0x0027]) + OK * 3
seq += [3, 0] + read([0x0027]) + read([100, 0])
seq += [3, 0] + read([0x1427]) + read([0, 0])
seq += [1, 130] + read([0x0027]) + OK * 5 + read([0x0027]) + read([50, 0])
seq += [3, 0] + read([0x0427]) + read([0x0056, 0])
seq += [3, 0] + read([0x0008]) + read([0x0056, 0]) + read([0x2310])
w("cia402_home_move_fault.bin", seq)
# generic, 16-bit registers: exception answers
seq = [2 | 8]
seq += [0, 0] + read([0x01]) + OK + OK
seq += [3, 0] + [1] + [0, 0] + [3, 0] + read([0x16]) + read([0])
seq += [1, 129] + OK + [2]
w("generic_narrow_exceptions.bin", seq)
random.seed(5)
for i in range(6):
    w(f"random_{i}.bin", [random.randrange(256) for _ in range(300)])

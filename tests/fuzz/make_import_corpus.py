#!/usr/bin/env python3
"""make_import_corpus.py - writes the seed corpus of fuzz_import.c into
tests/fuzz/corpus/import/ (run from the project root; the output is
committed, so run it again only to change the seeds).

Every seed is synthetic: the real SR4000 recordings carry no licence and
never enter the repository. One valid frame of each format (a plane seen
through the published SR4000 lens, with the pixels an importer must refuse:
zero, negative, NaN, wrapped near-zero, beyond 16 bits, a saturated
amplitude) and small damaged files that stop the parsers at each check.
"""
import math
import os
import struct

W, H = 176, 144
OUT = "tests/fuzz/corpus/import"
FX, FY, CX, CY, K1, K2 = 250.0, 250.0, 89.5, 71.5, -0.85, 0.54


def undistort(u, v):
    """The ray (x/z, y/z) of pixel (u, v), by fixed-point iteration."""
    xd, yd = (u - CX) / FX, (v - CY) / FY
    x, y = xd, yd
    for _ in range(50):
        r2 = x * x + y * y
        k = 1 + K1 * r2 + K2 * r2 * r2
        x, y = xd / k, yd / k
    return x, y


def frame():
    """z, x, y [m] in the camera's own axes (x, y positive at column 0 and
    row 0), amplitude, confidence."""
    z, x, y, amp, conf = [], [], [], [], []
    for v in range(H):
        for u in range(W):
            rx, ry = undistort(u, v)
            d = 2.0 + 0.3 * rx  # a slanted wall
            z.append(d)
            x.append(-rx * d)
            y.append(-ry * d)
            amp.append((u * 37 + v * 11) % 30000 + 100)
            conf.append((u * 13 + v * 7) % 65536)
    special = {0: 0.0, 1: -0.01, 2: float("nan"), 3: 0.004, 4: 70.0}
    for i, val in special.items():
        z[W * 10 + i] = val
    amp[W * 20 + 5] |= 0x8000
    return z, x, y, amp, conf


def write(name, data):
    with open(os.path.join(OUT, name), "wb") as f:
        f.write(data)


def bdat(z, x, y, amp, conf):
    n = W * H
    return (struct.pack("<%df" % n, *z) + struct.pack("<%df" % n, *x) + struct.pack("<%df" % n, *y) +
            struct.pack("<%dH" % n, *amp) + struct.pack("<%dH" % n, *conf))


def fmt_m(v):
    if math.isnan(v):
        return "nan"
    return ("%.4f" % v).rstrip("0").rstrip(".") or "0"


def section(title, values, fmt):
    lines = ["% " + title]
    for v in range(H):
        lines.append("\t".join(fmt(values[v * W + u]) for u in range(W)) + "\t")
    return "\n".join(lines) + "\n"


def mesa(z, x, y, amp, conf, stamp="1234"):
    text = (section("Calibrated Distance", z, fmt_m) + section("Calibrated xVector", x, fmt_m) +
            section("Calibrated yVector", y, fmt_m) + section("Amplitude", amp, str) +
            section("Confidence map", conf, str))
    if stamp is not None:
        text += "% additional data / time stamp [ms]\n" + stamp + "\tnan\tnan\n"
    return text.encode()


def main():
    os.makedirs(OUT, exist_ok=True)
    z, x, y, amp, conf = frame()
    b = bdat(z, x, y, amp, conf)
    write("valid_frame.bdat", b)
    write("truncated_4096.bdat", b[:4096])
    write("empty", b"")

    # the text format: a coarse frame (whole metres) keeps the seed small
    zc = [float(round(v)) if not math.isnan(v) else v for v in z]
    zc[W * 10 + 3] = 0.004
    xc = [float(round(v)) for v in x]
    yc = [float(round(v)) for v in y]
    ac = [v % 10 for v in amp]
    ac[W * 20 + 5] = 40000
    cc = [v % 10 for v in conf]
    write("valid_frame.dat", mesa(zc, xc, yc, ac, cc))
    row = "\t".join(["1"] * W)
    write("mesa_short_row.dat", ("% Calibrated Distance\n" + "\t".join(["1"] * (W - 1)) + "\n").encode())
    write("mesa_long_row.dat", ("% Calibrated Distance\n" + row + "\t2\n").encode())
    write("mesa_bad_number.dat", ("% Calibrated Distance\n1.2.3\t" + row + "\n").encode())
    write("mesa_nul.dat", ("% Calibrated Distance\n1\t\0\t" + row + "\n").encode())
    write("mesa_huge_value.dat", ("% Calibrated Distance\n1e300\t" + "\t".join(["1"] * (W - 1)) + "\n").encode())
    write("mesa_unknown_section.dat", b"% Calibrated zVector\n1\t2\n")
    write("mesa_no_header.dat", (row + "\n").encode())
    write("mesa_few_rows.dat", ("% Calibrated Distance\n" + (row + "\n") * 3 + "% Amplitude\n").encode())
    write("mesa_too_many_rows.dat", ("% Amplitude\r\n" + (row + "\r\n") * (H + 1)).encode())
    write("mesa_time_only.dat", b"% additional data / time stamp [ms]\n42\tnan\n")
    write("mesa_long_token.dat", ("% Amplitude\n" + "1" * 100 + "\n").encode())


if __name__ == "__main__":
    main()

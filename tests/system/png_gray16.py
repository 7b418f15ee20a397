"""png_gray16.py - 16-bit grey PNGs with Python's standard library alone
(zlib, struct): the system tests' reader of the store's PNGs, written from
the PNG specification, so that a check does not rest on our own decoder.

    rows = read(path)          # a list of rows, each a bytearray, big-endian samples
    value(rows, v, u)          # the sample at row v, column u
    write(path, rows, header)  # rows back, unfiltered, with the original IHDR
"""
import struct
import zlib


def read(path):
    data = open(path, "rb").read()
    w, h = struct.unpack(">II", data[16:24])
    idat, i = b"", 8
    while i < len(data):
        n, kind = struct.unpack(">I4s", data[i:i + 8])
        if kind == b"IDAT":
            idat += data[i + 8:i + 8 + n]
        i += 12 + n
    raw, stride, prev, rows = zlib.decompress(idat), 2 * w, bytearray(2 * w), []
    for y in range(h):
        f, row = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for x in range(stride):
            a = row[x - 2] if x >= 2 else 0
            b, c = prev[x], prev[x - 2] if x >= 2 else 0
            if f == 1:
                row[x] = (row[x] + a) & 255
            elif f == 2:
                row[x] = (row[x] + b) & 255
            elif f == 3:
                row[x] = (row[x] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                row[x] = (row[x] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(row)
        prev = row
    return rows


def value(rows, v, u):
    return (rows[v][2 * u] << 8) | rows[v][2 * u + 1]


def samples(path):
    """The image as a list of rows of ints."""
    rows = read(path)
    return [struct.unpack(">%dH" % (len(r) // 2), bytes(r)) for r in rows]


def write(path, rows, like):
    """rows into path, unfiltered, with the IHDR of the PNG file like."""
    ihdr = open(like, "rb").read()[16:29]
    chunk = lambda k, d: struct.pack(">I", len(d)) + k + d + struct.pack(">I", zlib.crc32(k + d))
    body = zlib.compress(b"".join(b"\0" + bytes(r) for r in rows))
    open(path, "wb").write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", body) + chunk(b"IEND", b""))

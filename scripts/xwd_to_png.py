#!/usr/bin/env python3
"""Converts an X window dump (xwd, TrueColor, 32 bits a pixel) to an RGB PNG, with the
standard library only: xwd IN.xwd OUT.png."""
import struct
import sys
import zlib


def main(src, dst):
    d = open(src, "rb").read()
    v = struct.unpack(">25I", d[:100])
    header, width, height = v[0], v[4], v[5]
    byte_order, bpp, bpl = v[7], v[11], v[12]
    masks, colours = v[14:17], v[19]
    if bpp != 32:
        sys.exit(f"{src}: {bpp} bits a pixel, expected 32")
    shifts = [(m & -m).bit_length() - 1 for m in masks]
    start = header + colours * 12
    fmt = "<I" if byte_order == 0 else ">I"
    rows = []
    for y in range(height):
        line = bytearray(b"\0")
        base = start + y * bpl
        for x in range(width):
            (p,) = struct.unpack_from(fmt, d, base + 4 * x)
            line += bytes(((p & m) >> s) & 255 for m, s in zip(masks, shifts))
        rows.append(bytes(line))

    def chunk(tag, body):
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body))

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(b"".join(rows), 9)) + chunk(b"IEND", b"")
    open(dst, "wb").write(png)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

#!/usr/bin/env python3
"""Independent PNG reading for tests/train.rs (standard library only): checks the signature and
every chunk's CRC, inflates the 8-bit RGB image data (filter type 0 rows) and prints JSON with
the size and how many pixels are close to each colour given as r,g,b arguments."""

import json
import struct
import sys
import zlib

data = open(sys.argv[1], "rb").read()
assert data[:8] == b"\x89PNG\r\n\x1a\n", "bad signature"
at, chunks = 8, {}
while at < len(data):
    (n,) = struct.unpack(">I", data[at : at + 4])
    kind, body = data[at + 4 : at + 8], data[at + 8 : at + 8 + n]
    (crc,) = struct.unpack(">I", data[at + 8 + n : at + 12 + n])
    assert zlib.crc32(kind + body) == crc, f"bad CRC in {kind}"
    chunks.setdefault(kind, b"")
    chunks[kind] += body
    at += 12 + n
w, h, depth, ctype = struct.unpack(">IIBB", chunks[b"IHDR"][:10])
assert (depth, ctype) == (8, 2), "expected 8-bit RGB"
raw = zlib.decompress(chunks[b"IDAT"])
assert len(raw) == h * (1 + 3 * w)
counts = {}
for spec in sys.argv[2:]:
    want = [int(v) for v in spec.split(",")]
    k = 0
    for y in range(h):
        row = raw[y * (1 + 3 * w) + 1 : (y + 1) * (1 + 3 * w)]
        for x in range(w):
            if all(abs(row[3 * x + c] - want[c]) <= 8 for c in range(3)):
                k += 1
    counts[spec] = k
print(json.dumps({"width": w, "height": h, "counts": counts}))

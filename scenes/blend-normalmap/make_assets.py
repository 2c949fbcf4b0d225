"""Writes textures/normalmap.png for scenes/blend-normalmap (CC0): a tangent-space normal map
of a tiled egg-crate height field h = sin(2 pi k x) sin(2 pi k y), k = 3 over the texture,
encoded as c = (n + 1) / 2 in 8-bit RGB (read with raw=true). Standard library only."""
import math
import struct
import zlib

SIZE, K, STRENGTH = 96, 3, 0.09


def normal(x, y):
    w = 2 * math.pi * K
    dhdx = w * math.cos(w * x) * math.sin(w * y)
    dhdy = w * math.sin(w * x) * math.cos(w * y)
    n = (-STRENGTH * dhdx, -STRENGTH * dhdy, 1.0)
    length = math.sqrt(sum(c * c for c in n))
    return [c / length for c in n]


def png(path, width, height, rows):
    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    raw = b"".join(b"\x00" + bytes(row) for row in rows)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n")
        f.write(chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)))
        f.write(chunk(b"IDAT", zlib.compress(raw, 9)))
        f.write(chunk(b"IEND", b""))


rows = []
for j in range(SIZE):
    row = []
    for i in range(SIZE):
        n = normal((i + 0.5) / SIZE, (j + 0.5) / SIZE)
        row += [min(255, max(0, round((c + 1) / 2 * 255))) for c in n]
    rows.append(row)
png("textures/normalmap.png", SIZE, SIZE, rows)

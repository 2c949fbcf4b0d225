#!/usr/bin/env python3
"""Write the assets of scenes/rings: meshes/torus.obj (a torus of major radius 1 and minor radius
0.22 about the y axis, 96 x 32 quads split into triangles, with its exact vertex normals and uvs)
and textures/roughness.png (256 x 256, 8-bit grey, read with raw=true: the floor's microfacet alpha
is texel / 255). The roughness is a checkerboard of 8 x 8 tiles, polished (alpha ~0.03) and matte
(~0.45), crossed by a smooth diagonal gradient, so that the floor's glossy lobe changes from
texel to texel and between tiles. Deterministic; needs only the standard library.
Usage: python3 make_assets.py  (from the scene's folder)"""
import math
import struct
import zlib

R_MAJOR, R_MINOR = 1.0, 0.22
N_U, N_V = 96, 32
TEX = 256


def torus(path):
    lines = ["# torus: major radius %g, minor radius %g, about the y axis" % (R_MAJOR, R_MINOR)]
    for i in range(N_U + 1):
        u = 2.0 * math.pi * i / N_U
        for j in range(N_V + 1):
            v = 2.0 * math.pi * j / N_V
            n = (math.cos(v) * math.cos(u), math.sin(v), -math.cos(v) * math.sin(u))
            r = R_MAJOR + R_MINOR * math.cos(v)
            p = (r * math.cos(u), R_MINOR * math.sin(v), -r * math.sin(u))
            lines.append("v %.6f %.6f %.6f" % p)
            lines.append("vn %.6f %.6f %.6f" % n)
            lines.append("vt %.6f %.6f" % (i / N_U, j / N_V))
    idx = lambda i, j: 1 + i * (N_V + 1) + j
    for i in range(N_U):
        for j in range(N_V):
            a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
            # Counter-clockwise seen from outside (the normal's side).
            for tri in ((a, b, c), (a, c, d)):
                lines.append("f " + " ".join("%d/%d/%d" % (k, k, k) for k in tri))
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def roughness_png(path):
    rows = []
    for y in range(TEX):
        row = bytearray([0])  # filter type: none
        for x in range(TEX):
            tile = ((x * 8) // TEX + (y * 8) // TEX) % 2
            base = 0.03 if tile == 0 else 0.45
            grad = 0.5 + 0.5 * math.sin(2.0 * math.pi * (x + y) / TEX)
            alpha = base * (0.6 + 0.8 * grad)
            row.append(max(1, min(255, round(alpha * 255.0))))
        rows.append(bytes(row))

    def chunk(kind, data):
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n"
    png += chunk(b"IHDR", struct.pack(">IIBBBBB", TEX, TEX, 8, 0, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(b"".join(rows), 9))
    png += chunk(b"IEND", b"")
    with open(path, "wb") as f:
        f.write(png)


if __name__ == "__main__":
    torus("meshes/torus.obj")
    roughness_png("textures/roughness.png")

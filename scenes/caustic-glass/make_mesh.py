#!/usr/bin/env python3
"""Write meshes/blob.obj, the glass blob of scenes/caustic-glass: a lumpy sphere tessellated as
a latitude/longitude grid (coarse on purpose), with smooth vertex normals (the normalised sum of
the area-weighted normals of the faces around each vertex), so that the shading normals differ
from the geometric ones by several degrees. No uvs. Deterministic; needs only the standard
library.  Usage: python3 make_mesh.py [OUT.obj]"""
import math
import sys

N_LON, N_LAT = 40, 20  # 40 x 20 grid: 1520 triangles


def radius(theta, phi):
    # A lumpy sphere: three bumps around the equator, a flatter top.
    return 1.0 + 0.12 * math.sin(3.0 * phi) * math.sin(theta) ** 2 + 0.08 * math.cos(2.0 * theta)


def main(out):
    verts = [(0.0, radius(0.0, 0.0), 0.0)]  # north pole (y up)
    for i in range(1, N_LAT):
        theta = math.pi * i / N_LAT
        for j in range(N_LON):
            phi = 2.0 * math.pi * j / N_LON
            r = radius(theta, phi)
            verts.append((r * math.sin(theta) * math.cos(phi), r * math.cos(theta), -r * math.sin(theta) * math.sin(phi)))
    verts.append((0.0, -radius(math.pi, 0.0), 0.0))  # south pole
    south = len(verts) - 1

    def ring(i, j):  # vertex index of latitude ring i (1..N_LAT-1), longitude j
        return 1 + (i - 1) * N_LON + j % N_LON

    faces = []
    for j in range(N_LON):
        faces.append((0, ring(1, j), ring(1, j + 1)))
    for i in range(1, N_LAT - 1):
        for j in range(N_LON):
            a, b, c, d = ring(i, j), ring(i + 1, j), ring(i + 1, j + 1), ring(i, j + 1)
            faces.append((a, b, c))
            faces.append((a, c, d))
    for j in range(N_LON):
        faces.append((south, ring(N_LAT - 1, j + 1), ring(N_LAT - 1, j)))

    normals = [[0.0, 0.0, 0.0] for _ in verts]
    for f in faces:
        p0, p1, p2 = (verts[k] for k in f)
        e1 = [p1[k] - p0[k] for k in range(3)]
        e2 = [p2[k] - p0[k] for k in range(3)]
        n = (e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0])
        for k in f:
            for c in range(3):
                normals[k][c] += n[c]
    for n in normals:
        length = math.sqrt(sum(c * c for c in n))
        for c in range(3):
            n[c] /= length

    with open(out, "w") as fh:
        fh.write("# scenes/caustic-glass glass blob, written by make_mesh.py (CC0)\n")
        for v in verts:
            fh.write("v %.6f %.6f %.6f\n" % v)
        for n in normals:
            fh.write("vn %.6f %.6f %.6f\n" % tuple(n))
        for f in faces:
            fh.write("f %d//%d %d//%d %d//%d\n" % (f[0] + 1, f[0] + 1, f[1] + 1, f[1] + 1, f[2] + 1, f[2] + 1))
    print(f"{out}: {len(verts)} vertices, {len(faces)} triangles")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "meshes/blob.obj")

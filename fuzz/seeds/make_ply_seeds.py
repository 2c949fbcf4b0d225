#!/usr/bin/env python3
"""Write the PLY seed files of the `ply` fuzz target (run from this folder: python3 make_ply_seeds.py)."""
import struct

QUAD = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, 0.0), (0.0, 1.0, 0.0)]
UV = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]


def header(fmt, elements, eol="\n", comments=()):
    h = ["ply", f"format {fmt} 1.0"] + [f"comment {c}" for c in comments]
    for name, count, props in elements:
        h.append(f"element {name} {count}")
        h += [f"property {p}" for p in props]
    h.append("end_header")
    return (eol.join(h) + eol).encode()


def write(name, data):
    with open(f"ply/{name}", "wb") as f:
        f.write(data)


# ASCII: normals, (u, v), an extra vertex property, a quad and a triangle, an extra element.
body = "".join(f"{x} {y} {z} 0 0 1 {u} {v} 7\n" for (x, y, z), (u, v) in zip(QUAD, UV))
body += "4 0 1 2 3\n3 0 2 1\n2 1.5 -2\n"
write("ascii_normals_uv.ply", header("ascii", [
    ("vertex", 4, ["float x", "float y", "float z", "float nx", "float ny", "float nz", "float u", "float v", "uchar red"]),
    ("face", 2, ["list uchar int vertex_indices"]),
    ("other", 1, ["short a", "double b"]),
], comments=["ascii seed"]) + body.encode())

# ASCII with CRLF, s/t coordinates, int coordinates and vertex_index.
body = "".join(f"{int(x)} {int(y)} {int(z)} {u} {v}\r\n" for (x, y, z), (u, v) in zip(QUAD, UV)) + "3 0 1 2\r\n"
write("ascii_crlf_int.ply", header("ascii", [
    ("vertex", 4, ["int x", "int y", "int z", "float s", "float t"]),
    ("face", 1, ["list ushort uint vertex_index"]),
], eol="\r\n") + body.encode())


def binary(endian, name):
    e = "<" if endian == "little" else ">"
    fmt = f"binary_{endian}_endian"
    # vertex: float xyz, texture_u/v, junk short; edge: list with floats; face: list uint ushort.
    d = header(fmt, [
        ("vertex", 4, ["float x", "float y", "float z", "float texture_u", "float texture_v", "short junk"]),
        ("edge", 1, ["list uchar float stuff"]),
        ("face", 2, ["list uint ushort vertex_index", "uchar flags"]),
    ])
    for (x, y, z), (u, v) in zip(QUAD, UV):
        d += struct.pack(e + "fffffh", x, y, z, u, v, -7)
    d += struct.pack(e + "Bff", 2, 1.5, 2.5)
    d += struct.pack(e + "IHHHB", 3, 0, 1, 2, 0)
    d += struct.pack(e + "IHHHHB", 4, 0, 1, 2, 3, 1)
    write(name, d)


binary("little", "binary_le.ply")
binary("big", "binary_be.ply")

# Big endian doubles with normals, int64/uint8 types, half-float uvs.
d = header("binary_big_endian", [
    ("vertex", 3, ["double x", "double y", "double z", "float32 nx", "float32 ny", "float32 nz",
                   "float16 u", "half v", "int64 id"]),
    ("face", 1, ["list uint8 int32 vertex_indices"]),
])
for i, (x, y, z) in enumerate(QUAD[:3]):
    d += struct.pack(">dddfffeeq", x, y, z, 0.0, 0.0, 1.0, UV[i][0], UV[i][1], i)
d += struct.pack(">Biii", 3, 0, 1, 2)
write("binary_be_double_half.ply", d)

# Little endian, uint64 list counts, float64 names, zero-length and short faces.
d = header("binary_little_endian", [
    ("vertex", 3, ["float64 x", "float64 y", "float64 z"]),
    ("face", 3, ["list uint64 uint32 vertex_indices"]),
])
for x, y, z in QUAD[:3]:
    d += struct.pack("<ddd", x, y, z)
d += struct.pack("<QIII", 3, 2, 1, 0) + struct.pack("<Q", 0) + struct.pack("<QII", 2, 0, 1)
write("binary_le_u64.ply", d)

# Headers that promise far more data than the file holds.
write("huge_counts_le.ply", header("binary_little_endian", [
    ("vertex", 4000000000, ["float x", "float y", "float z"]),
    ("face", 18446744073709551615, ["list uint uint vertex_indices"]),
]))
write("huge_empty_element.ply", header("binary_little_endian", [
    ("vertex", 1, ["float x", "float y", "float z"]),
    ("nothing", 4000000000000, []),
]) + struct.pack("<fff", 0, 0, 0))

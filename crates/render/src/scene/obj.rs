//! Wavefront OBJ mesh loader (`<shape type="obj">`), following Mitsuba 3's `src/shapes/obj.cpp`.
//!
//! Parameters of the plugin:
//! - `filename` (string, required): the OBJ file, relative to the scene file.
//! - `face_normals` (boolean, default false): drop the file's normals (Mitsuba does not even read
//!   them) and shade with face normals; nothing is recomputed.
//! - `flip_tex_coords` (boolean, default **true**, as in Mitsuba): store `1 - v` for every
//!   texture coordinate.
//! - `flip_normals` (boolean, default false): handled by the shape.
//! - `to_world` (transform, default identity): applied to positions and (inverse transpose) normals.
//!
//! The reader handles `v` (extra `w`/colour values ignored), `vt` (two values required, a third
//! ignored), `vn`, and `f` with corners `v`, `v/vt`, `v//vn`, `v/vt/vn`; polygons are fan
//! triangulated around their first corner as Mitsuba does ((0,1,2), (0,2,3), ...); faces with fewer
//! than three corners are skipped; every other statement (`o`, `g`, `s`, `usemtl`, `mtllib`, `l`,
//! comments) is ignored. Output vertices are deduplicated on the (v, vt, vn) index triple and
//! numbered in order of first use, like Mitsuba's.
//!
//! Normals: if the file has no `vn` at all (and `face_normals` is false), smooth vertex normals are
//! recomputed after `to_world` (Mitsuba's angle-weighted `recompute_vertex_normals`; degenerate
//! triangles contribute nothing and a vertex with no valid neighbour gets (1, 0, 0), as Mitsuba).
//! Degenerate triangles are kept, as in Mitsuba.
//!
//! Differences from Mitsuba (all where Mitsuba is undefined or refuses):
//! - negative (relative) indices are accepted (Mitsuba reads them as huge indices and fails);
//! - when only some corners reference normals or texture coordinates, Mitsuba leaves the others
//!   uninitialised; here, missing normals make the mesh recompute all its normals, and missing
//!   texture coordinates become (0, 0) (before flipping: so (0, 1) with `flip_tex_coords`);
//! - non-finite texture coordinates and malformed face corners (`1x`, `1/2/3/4`) are errors.
//!
//! Errors (out-of-range or zero indices, unparsable or non-finite numbers) name the file and line.

use std::collections::HashMap;
use std::path::Path;

use crate::error::{Error, Location, Result};
use crate::geometry::{builders, TriangleMesh};
use crate::math::{Mat4, Vec2, Vec3};

/// How to read an OBJ file.
#[derive(Clone, Copy, Debug)]
pub struct ObjOptions {
    /// Ignore the file's normals (flat shading).
    pub face_normals: bool,
    /// Store `1 - v` for texture coordinates (Mitsuba's default for OBJ: true).
    pub flip_tex_coords: bool,
}

impl Default for ObjOptions {
    fn default() -> Self {
        ObjOptions { face_normals: false, flip_tex_coords: true }
    }
}

/// Read an OBJ file, transform it to world space and recompute missing normals, as Mitsuba's
/// `obj` shape does.
pub fn load_obj(path: &Path, to_world: &Mat4, opts: ObjOptions) -> Result<TriangleMesh> {
    let mut mesh = read_obj(path, opts)?;
    builders::transform_mesh(&mut mesh, to_world).map_err(|e| e.with_file(path))?;
    if !opts.face_normals && mesh.normals.is_empty() {
        recompute_vertex_normals(&mut mesh);
    }
    Ok(mesh)
}

/// Read an OBJ file in object space. `normals` is empty when the file gave none (or not for every
/// corner) or when `face_normals` is set.
pub fn read_obj(path: &Path, opts: ObjOptions) -> Result<TriangleMesh> {
    let data = std::fs::read(path).map_err(|e| Error::in_file(path, format!("cannot read OBJ file: {e}")))?;
    parse_obj(&data, path, opts)
}

/// Indices referring to data not yet seen (checked at the end, as Mitsuba does for vt/vn).
struct Pending {
    line: u32,
    what: &'static str,
    index: u32,
}

/// Parse OBJ text; `path` is only used in error messages.
pub fn parse_obj(data: &[u8], path: &Path, opts: ObjOptions) -> Result<TriangleMesh> {
    let err = |line: usize, msg: String| Error::at(Location::new(path, Some(line as u32)), msg);

    let mut positions: Vec<Vec3> = Vec::new();
    let mut texcoords: Vec<Vec2> = Vec::new();
    let mut normals: Vec<Vec3> = Vec::new();
    // (v, vt, vn), 1-based, 0 = absent.
    let mut keys: Vec<[u32; 3]> = Vec::new();
    let mut map: HashMap<[u32; 3], u32> = HashMap::new();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let mut pending: Vec<Pending> = Vec::new();
    let mut corner: Vec<u32> = Vec::with_capacity(8);

    for (li, raw) in data.split(|&b| b == b'\n').enumerate() {
        let line = li + 1;
        let mut toks = raw.split(|b| b.is_ascii_whitespace()).filter(|t| !t.is_empty());
        let Some(kw) = toks.next() else { continue };
        let mut floats = |n: usize, what: &str| -> Result<Vec<f32>> {
            let mut out = Vec::with_capacity(n);
            for _ in 0..n {
                let t = toks.next().ok_or_else(|| err(line, format!("{what}: expected {n} numbers")))?;
                let v = std::str::from_utf8(t).ok().and_then(|s| s.parse::<f32>().ok()).ok_or_else(|| {
                    err(line, format!("{what}: cannot parse \"{}\" as a number", String::from_utf8_lossy(t)))
                })?;
                if !v.is_finite() {
                    return Err(err(
                        line,
                        format!("{what}: invalid (non-finite) value \"{}\"", String::from_utf8_lossy(t)),
                    ));
                }
                out.push(v);
            }
            Ok(out)
        };
        match kw {
            b"v" => {
                let v = floats(3, "vertex position")?;
                positions.push(Vec3::new(v[0], v[1], v[2]));
            }
            b"vt" => {
                let v = floats(2, "texture coordinate")?;
                let mut uv = Vec2::new(v[0], v[1]);
                if opts.flip_tex_coords {
                    uv.y = 1.0 - uv.y;
                }
                texcoords.push(uv);
            }
            // With face_normals, Mitsuba does not even read the normals.
            b"vn" if !opts.face_normals => {
                let v = floats(3, "vertex normal")?;
                let n = Vec3::new(v[0], v[1], v[2]).normalize();
                if !n.is_finite() {
                    return Err(err(line, "invalid vertex normal (zero length)".into()));
                }
                normals.push(n);
            }
            b"f" => {
                corner.clear();
                for t in toks {
                    let key = parse_corner(t, [positions.len(), texcoords.len(), normals.len()], opts.face_normals)
                        .map_err(|m| err(line, m))?;
                    for (k, what) in key.1 {
                        pending.push(Pending { line: line as u32, what, index: k });
                    }
                    let key = key.0;
                    let next = keys.len() as u32;
                    let id = *map.entry(key).or_insert_with(|| {
                        keys.push(key);
                        next
                    });
                    corner.push(id);
                }
                for i in 2..corner.len() {
                    triangles.push([corner[0], corner[i - 1], corner[i]]);
                }
            }
            _ => {}
        }
    }

    for p in &pending {
        let count = if p.what == "texture coordinate" { texcoords.len() } else { normals.len() };
        if p.index as usize > count {
            return Err(err(p.line as usize, format!("reference to invalid {} {}", p.what, p.index)));
        }
    }

    let mut mesh = TriangleMesh {
        positions: keys.iter().map(|k| positions[k[0] as usize - 1]).collect(),
        normals: Vec::new(),
        uvs: Vec::new(),
        indices: triangles,
    };
    if !texcoords.is_empty() {
        let missing = if opts.flip_tex_coords { Vec2::new(0.0, 1.0) } else { Vec2::ZERO };
        mesh.uvs = keys.iter().map(|k| if k[1] > 0 { texcoords[k[1] as usize - 1] } else { missing }).collect();
    }
    if !opts.face_normals && !normals.is_empty() && keys.iter().all(|k| k[2] > 0) {
        mesh.normals = keys.iter().map(|k| normals[k[2] as usize - 1]).collect();
    }
    Ok(mesh)
}

/// A face corner `v[/vt][/vn]` as 1-based indices (0 = absent), plus forward references to check
/// later. `counts` are the numbers of v, vt, vn read so far.
#[allow(clippy::type_complexity)]
fn parse_corner(
    t: &[u8],
    counts: [usize; 3],
    face_normals: bool,
) -> std::result::Result<([u32; 3], Vec<(u32, &'static str)>), String> {
    let s = std::str::from_utf8(t).map_err(|_| "face: invalid characters".to_string())?;
    let parts: Vec<&str> = s.split('/').collect();
    if parts.len() > 3 {
        return Err(format!("face: cannot parse corner \"{s}\""));
    }
    let names = ["vertex", "texture coordinate", "normal"];
    let mut key = [0u32; 3];
    let mut forward = Vec::new();
    for (i, p) in parts.iter().enumerate() {
        if p.is_empty() {
            if i == 0 {
                return Err(format!("face: corner \"{s}\" has no vertex index"));
            }
            continue;
        }
        let v: i64 = p.parse().map_err(|_| format!("face: cannot parse corner \"{s}\""))?;
        let count = counts[i] as i64;
        let idx = if v > 0 {
            v
        } else if v < 0 {
            count + 1 + v
        } else {
            return Err(format!("reference to invalid {} 0", names[i]));
        };
        if idx < 1 || idx > u32::MAX as i64 {
            return Err(format!("reference to invalid {} {v}", names[i]));
        }
        if idx > count {
            // Vertices must come first (as in Mitsuba); texture coordinates and normals are
            // checked once the whole file is read. Normals are not checked with face_normals.
            if i == 0 {
                return Err(format!("reference to invalid vertex {v}"));
            }
            if !(i == 2 && face_normals) {
                forward.push((idx as u32, names[i]));
            }
        }
        key[i] = idx as u32;
    }
    Ok((key, forward))
}

/// The angle between unit vectors `a` and `b`, accurate near 0 and π (Mitsuba's `unit_angle`).
fn unit_angle(a: Vec3, b: Vec3) -> f32 {
    let d = a.dot(b);
    if d < 0.0 {
        std::f32::consts::PI - 2.0 * (0.5 * (a + b).length()).min(1.0).asin()
    } else {
        2.0 * (0.5 * (a - b).length()).min(1.0).asin()
    }
}

/// Replace the mesh's normals by smooth vertex normals: face normals weighted by the corner angle
/// (Thürmer and Wüthrich 1998), as Mitsuba's `recompute_vertex_normals`. Degenerate triangles add
/// nothing; a vertex without any valid triangle gets (1, 0, 0). Never produces NaN.
pub fn recompute_vertex_normals(mesh: &mut TriangleMesh) {
    let mut acc = vec![Vec3::ZERO; mesh.positions.len()];
    for tri in &mesh.indices {
        let [i0, i1, i2] = tri.map(|i| i as usize);
        let (Some(&p0), Some(&p1), Some(&p2)) =
            (mesh.positions.get(i0), mesh.positions.get(i1), mesh.positions.get(i2))
        else {
            continue;
        };
        let n = (p1 - p0).cross(p2 - p0);
        let len2 = n.length_squared();
        if !(len2 > 0.0 && len2.is_finite()) {
            continue;
        }
        let n = n / len2.sqrt();
        let p = [p0, p1, p2];
        for j in 0..3 {
            let d0 = (p[(j + 1) % 3] - p[j]).normalize();
            let d1 = (p[(j + 2) % 3] - p[j]).normalize();
            let angle = unit_angle(d0, d1);
            if angle.is_finite() {
                acc[tri[j] as usize] += n * angle;
            }
        }
    }
    mesh.normals = acc
        .into_iter()
        .map(|n| {
            let len = n.length();
            if len > 0.0 && len.is_finite() {
                n / len
            } else {
                Vec3::X
            }
        })
        .collect();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str, opts: ObjOptions) -> Result<TriangleMesh> {
        parse_obj(s.as_bytes(), Path::new("test.obj"), opts)
    }

    const QUAD: &str = "# a quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 2\n\
                        o thing\ng group\ns 1\nusemtl red\nf 1/1/1 2/2/1 3/3/1 4/4/1\n";

    #[test]
    fn quad_with_all_attributes() {
        let m = parse(QUAD, ObjOptions::default()).unwrap();
        assert_eq!(m.positions.len(), 4);
        assert_eq!(m.indices, vec![[0, 1, 2], [0, 2, 3]]);
        // Flipped v by default.
        assert_eq!(m.uvs, vec![Vec2::new(0.0, 1.0), Vec2::new(1.0, 1.0), Vec2::new(1.0, 0.0), Vec2::new(0.0, 0.0)]);
        // Normals are normalised.
        assert_eq!(m.normals, vec![Vec3::Z; 4]);
        let m = parse(QUAD, ObjOptions { face_normals: false, flip_tex_coords: false }).unwrap();
        assert_eq!(m.uvs[0], Vec2::new(0.0, 0.0));
        assert_eq!(m.uvs[2], Vec2::new(1.0, 1.0));
        let m = parse(QUAD, ObjOptions { face_normals: true, flip_tex_coords: true }).unwrap();
        assert!(m.normals.is_empty());
        assert_eq!(m.uvs.len(), 4);
    }

    #[test]
    fn corner_forms_negative_indices_and_dedup() {
        let s = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0.5 0.5\nvn 0 0 1\n\
                 f 1 2 3\nf -3 -1 -2\nf 1//1 2//1 3//1\nf 1/1 2/1 3/1\nf 1/1/1 2/1/1 3/1/1\nf 1/1 2/1 3/1\n";
        let m = parse(s, ObjOptions::default()).unwrap();
        // Keys: (1,0,0) (2,0,0) (3,0,0) (4,0,0) | (1,0,1) (2,0,1) (3,0,1) | (1,1,0)... | (1,1,1)...
        assert_eq!(m.indices[0], [0, 1, 2]);
        // -3 -1 -2 = vertices 2 4 3.
        assert_eq!(m.indices[1], [1, 3, 2]);
        assert_eq!(m.indices[2], [4, 5, 6]);
        assert_eq!(m.indices[3], [7, 8, 9]);
        assert_eq!(m.indices[4], [10, 11, 12]);
        // The repeated face reuses its vertices.
        assert_eq!(m.indices[5], [7, 8, 9]);
        assert_eq!(m.positions.len(), 13);
        assert_eq!(m.positions[3], Vec3::new(1.0, 1.0, 0.0));
        // Some corners lack normals: none are kept (recomputed later).
        assert!(m.normals.is_empty());
        // Corners without vt get (0, 0) before flipping.
        assert_eq!(m.uvs[0], Vec2::new(0.0, 1.0));
        assert_eq!(m.uvs[7], Vec2::new(0.5, 0.5));
    }

    #[test]
    fn pentagon_is_fan_triangulated() {
        let s = "v 0 0 0\nv 1 0 0\nv 2 1 0\nv 1 2 0\nv 0 1 0\nf 1 2 3 4 5\nf 1 2\n";
        let m = parse(s, ObjOptions::default()).unwrap();
        assert_eq!(m.indices, vec![[0, 1, 2], [0, 2, 3], [0, 3, 4]]);
        assert!(m.uvs.is_empty() && m.normals.is_empty());
    }

    #[test]
    fn errors_name_file_and_line() {
        let cases: &[(&str, u32, &str)] = &[
            ("v 0 0 0\nv 1 0 0\nf 1 2 3\n", 3, "invalid vertex 3"),
            ("v 0 0 0\nf 0 1 1\n", 2, "invalid vertex 0"),
            ("v 0 0 0\nf -2 1 1\n", 2, "invalid vertex -2"),
            ("v 0 0 0\nv 1 nan 0\n", 2, "non-finite"),
            ("v 0 0 0\nv 1 inf 0\n", 2, "non-finite"),
            ("v 0 0\n", 1, "expected 3 numbers"),
            ("v 0 0 abc\n", 1, "cannot parse \"abc\""),
            ("vt 0.5\n", 1, "expected 2 numbers"),
            ("vn 0 0 0\n", 1, "zero length"),
            ("v 0 0 0\nf 1/2 1/2 1/2\nvt 0 0\n", 2, "invalid texture coordinate 2"),
            ("v 0 0 0\nvn 0 0 1\nf 1//2 1//1 1//1\n", 3, "invalid normal 2"),
            ("v 0 0 0\nf 1x 1 1\n", 2, "cannot parse corner"),
            ("v 0 0 0\nf 1/1/1/1 1 1\n", 2, "cannot parse corner"),
            ("v 0 0 0\nf /1 1 1\n", 2, "no vertex index"),
        ];
        for (s, line, needle) in cases {
            let e = parse(s, ObjOptions::default()).unwrap_err();
            assert_eq!(e.location.line, Some(*line), "{s:?}: {e}");
            assert_eq!(e.location.file.as_deref(), Some(Path::new("test.obj")));
            assert!(e.message.contains(needle), "{s:?}: '{e}' lacks '{needle}'");
        }
        // With face_normals, normals are neither read nor checked.
        assert!(parse(
            "v 0 0 0\nvn 0 0 0\nf 1//5 1//5 1//5\n",
            ObjOptions { face_normals: true, flip_tex_coords: true }
        )
        .is_ok());
        // Forward references to texture coordinates are fine once they exist.
        assert!(parse("v 0 0 0\nf 1/1 1/1 1/1\nvt 0 0\n", ObjOptions::default()).is_ok());
        // A missing file.
        let e = read_obj(Path::new("/nonexistent/x.obj"), ObjOptions::default()).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/x.obj"), "{e}");
    }

    #[test]
    fn mutated_files_never_panic() {
        let base = QUAD.as_bytes();
        let alphabet = b" /-0123456789.vtnfe\n";
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut rand = move |n: usize| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % n as u64) as usize
        };
        for _ in 0..3000 {
            let mut b = base.to_vec();
            for _ in 0..1 + rand(4) {
                let i = rand(b.len());
                match rand(3) {
                    0 => b[i] = alphabet[rand(alphabet.len())],
                    1 => {
                        b.remove(i);
                    }
                    _ => b.insert(i, alphabet[rand(alphabet.len())]),
                }
            }
            for face_normals in [false, true] {
                if let Ok(mut m) = parse_obj(&b, Path::new("m.obj"), ObjOptions { face_normals, flip_tex_coords: true })
                {
                    assert!(m.indices.iter().flatten().all(|&i| (i as usize) < m.positions.len()));
                    assert!(m.normals.is_empty() || m.normals.len() == m.positions.len());
                    assert!(m.uvs.is_empty() || m.uvs.len() == m.positions.len());
                    recompute_vertex_normals(&mut m);
                    assert!(m.normals.iter().all(|n| n.is_finite()));
                }
            }
        }
    }

    #[test]
    fn crlf_and_garbage_bytes_are_tolerated() {
        let s = b"# caf\xe9\r\nv 0 0 0\r\nv 1 0 0\r\nv 0 1 0\r\nf 1 2 3\r\n";
        let m = parse_obj(s, Path::new("x.obj"), ObjOptions::default()).unwrap();
        assert_eq!(m.indices, vec![[0, 1, 2]]);
    }

    #[test]
    fn recomputed_normals_are_angle_weighted_and_finite() {
        // A vertex at the apex of a "roof": two faces meeting at the ridge with different angles.
        // Vertex 0 at the origin touches triangle A (normal +z, corner angle 90°) and triangle B
        // (normal +x, corner angle 45°).
        let mut m = TriangleMesh {
            positions: vec![
                Vec3::ZERO,
                Vec3::new(1.0, 0.0, 0.0),
                Vec3::new(0.0, 1.0, 0.0),
                Vec3::new(0.0, 0.0, 1.0),
                Vec3::new(0.0, 1.0, 1.0),
                Vec3::new(5.0, 5.0, 5.0), // unused vertex
                Vec3::new(2.0, 0.0, 0.0),
            ],
            normals: vec![],
            uvs: vec![],
            // A: (0,1,2) -> +z, 90° at 0. B: (0,4,3)... normal of (4-0)×(3-0) = (0,1,1)×(0,0,1) = (1,0,0); angle 45°.
            // C: degenerate (0, 1, 6) collinear.
            indices: vec![[0, 1, 2], [0, 4, 3], [0, 1, 6]],
        };
        recompute_vertex_normals(&mut m);
        let w_a = std::f32::consts::FRAC_PI_2;
        let w_b = std::f32::consts::FRAC_PI_4;
        let expect = (Vec3::Z * w_a + Vec3::X * w_b).normalize();
        assert!((m.normals[0] - expect).length() < 1e-5, "{:?} vs {expect:?}", m.normals[0]);
        assert!((m.normals[1] - Vec3::Z).length() < 1e-6);
        assert!((m.normals[3] - Vec3::X).length() < 1e-6);
        // Unused and degenerate-only vertices get Mitsuba's (1, 0, 0).
        assert_eq!(m.normals[5], Vec3::X);
        assert_eq!(m.normals[6], Vec3::X);
        assert!(m.normals.iter().all(|n| n.is_finite()));
    }

    #[test]
    fn unit_angle_is_accurate() {
        let a = Vec3::X;
        for deg in [0.0f32, 1e-3, 30.0, 90.0, 150.0, 179.999, 180.0] {
            let r = deg.to_radians();
            let b = Vec3::new(r.cos(), r.sin(), 0.0);
            assert!((unit_angle(a, b) - r).abs() < 1e-4, "{deg}");
        }
    }

    #[test]
    fn shared_scene_meshes_load() {
        // Every OBJ file of the shared scenes reads without error and gives sane meshes.
        let root = Path::new("/work/shared/scenes");
        let Ok(scenes) = std::fs::read_dir(root) else {
            return;
        };
        let mut count = 0;
        for s in scenes.flatten() {
            for sub in ["meshes", "models"] {
                let Ok(files) = std::fs::read_dir(s.path().join(sub)) else {
                    continue;
                };
                for f in files.flatten() {
                    let p = f.path();
                    if p.extension().and_then(|e| e.to_str()) != Some("obj") {
                        continue;
                    }
                    let m = load_obj(&p, &Mat4::IDENTITY, ObjOptions::default()).unwrap_or_else(|e| panic!("{e}"));
                    assert!(!m.indices.is_empty(), "{}", p.display());
                    assert_eq!(m.normals.len(), m.positions.len());
                    assert!(m.uvs.is_empty() || m.uvs.len() == m.positions.len());
                    assert!(m.indices.iter().flatten().all(|&i| (i as usize) < m.positions.len()));
                    assert!(m.normals.iter().all(|n| n.is_finite() && (n.length() - 1.0).abs() < 1e-3));
                    count += 1;
                }
            }
        }
        // cbox (8) + cbox-glossy (7) + living-room (65) meshes.
        assert!(count >= 80, "{count}");
    }
}

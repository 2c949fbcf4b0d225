//! Stanford PLY mesh loader (`<shape type="ply">`), after Mitsuba 3's `src/shapes/ply.cpp`.
//!
//! Parameters of the plugin:
//! - `filename` (string, required): the PLY file, relative to the scene file.
//! - `face_normals` (boolean, default false): ignore the file's normals and shade with face
//!   normals; nothing is recomputed.
//! - `flip_tex_coords` (boolean, default **false** for PLY, as in Mitsuba): store `1 - v`.
//! - `flip_normals` (boolean, default false): handled by the shape.
//! - `to_world` (transform, default identity).
//!
//! Formats `ascii`, `binary_little_endian`, `binary_big_endian` (version 1.0). Property types
//! `char uchar short ushort int uint float double` and the aliases `int8 uint8 int16 uint16 int32
//! uint32 int64 uint64 long ulong half float16 float32 float64`. The `vertex` element supplies
//! `x y z` (required), `nx ny nz` (all three, optional), and texture coordinates from `u v`,
//! `texture_u texture_v` or `s t`; the `face` element supplies `vertex_indices` (or
//! `vertex_index`) lists with any integer count and index types. Other properties and elements
//! are skipped. Polygons are fan triangulated ((0,1,2), (0,2,3), ...); faces with fewer than three
//! indices are skipped.
//!
//! As in Mitsuba, vertex normals are recomputed (after `to_world`, angle-weighted) when the file
//! has none and `face_normals` is false, and binary files with trailing bytes are refused.
//! Differences: Mitsuba only reads triangles; integer-typed vertex coordinates are read as their
//! numeric value (Mitsuba normalises integer types to [0, 1]); files whose normals include a zero
//! vector get all normals recomputed instead of NaN normals.
//!
//! Errors (bad header, truncated data, out-of-range indices, non-finite values) name the file and,
//! for the header, the line.

use std::collections::HashSet;
use std::path::Path;

use crate::error::{Error, Location, Result};
use crate::geometry::{builders, TriangleMesh};
use crate::math::{Mat4, Vec2, Vec3};
use crate::scene::obj::recompute_vertex_normals;

/// How to read a PLY file.
#[derive(Clone, Copy, Debug, Default)]
pub struct PlyOptions {
    /// Ignore the file's normals (flat shading).
    pub face_normals: bool,
    /// Store `1 - v` for texture coordinates (Mitsuba's default for PLY: false).
    pub flip_tex_coords: bool,
}

/// Read a PLY file, transform it to world space and recompute missing normals, as Mitsuba's `ply`
/// shape does.
pub fn load_ply(path: &Path, to_world: &Mat4, opts: PlyOptions) -> Result<TriangleMesh> {
    let mut mesh = read_ply(path, opts)?;
    builders::transform_mesh(&mut mesh, to_world).map_err(|e| e.with_file(path))?;
    if !opts.face_normals && mesh.normals.is_empty() {
        recompute_vertex_normals(&mut mesh);
    }
    Ok(mesh)
}

/// Read a PLY file in object space (`normals` empty when absent or with `face_normals`).
pub fn read_ply(path: &Path, opts: PlyOptions) -> Result<TriangleMesh> {
    let data = std::fs::read(path).map_err(|e| Error::in_file(path, format!("cannot read PLY file: {e}")))?;
    parse_ply(&data, path, opts)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Ty {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F16,
    F32,
    F64,
}

impl Ty {
    fn parse(s: &str) -> Option<Ty> {
        Some(match s {
            "char" | "int8" => Ty::I8,
            "uchar" | "uint8" => Ty::U8,
            "short" | "int16" => Ty::I16,
            "ushort" | "uint16" => Ty::U16,
            "int" | "int32" => Ty::I32,
            "uint" | "uint32" => Ty::U32,
            "long" | "int64" => Ty::I64,
            "ulong" | "uint64" => Ty::U64,
            "half" | "float16" => Ty::F16,
            "float" | "float32" => Ty::F32,
            "double" | "float64" => Ty::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Ty::I8 | Ty::U8 => 1,
            Ty::I16 | Ty::U16 | Ty::F16 => 2,
            Ty::I32 | Ty::U32 | Ty::F32 => 4,
            Ty::I64 | Ty::U64 | Ty::F64 => 8,
        }
    }
    fn is_int(self) -> bool {
        !matches!(self, Ty::F16 | Ty::F32 | Ty::F64)
    }
}

#[derive(Clone, Debug)]
enum Prop {
    Scalar { name: String, ty: Ty },
    List { name: String, count: Ty, item: Ty },
}

impl Prop {
    fn name(&self) -> &str {
        match self {
            Prop::Scalar { name, .. } | Prop::List { name, .. } => name,
        }
    }
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Prop>,
}

impl Element {
    /// The fewest bytes one record can take: its scalars and list counts in binary files (lists
    /// may be empty), one character per value in ASCII files.
    fn min_record_bytes(&self, format: Format) -> usize {
        match format {
            Format::Ascii => self.props.len(),
            Format::Little | Format::Big => self
                .props
                .iter()
                .map(|p| match p {
                    Prop::Scalar { ty, .. } => ty.size(),
                    Prop::List { count, .. } => count.size(),
                })
                .sum(),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Format {
    Ascii,
    Little,
    Big,
}

/// IEEE half to f32.
fn f16_to_f32(h: u16) -> f32 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = ((h >> 10) & 0x1f) as i32;
    let frac = (h & 0x3ff) as f32;
    match exp {
        0 => sign * frac * (2.0f32).powi(-24),
        31 => {
            if frac == 0.0 {
                sign * f32::INFINITY
            } else {
                f32::NAN
            }
        }
        _ => sign * (1.0 + frac / 1024.0) * (2.0f32).powi(exp - 15),
    }
}

/// Reads values from the body, binary or ASCII.
struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
    format: Format,
}

impl Reader<'_> {
    /// Read one value of type `ty` as f64 (integers exactly up to 2^53).
    fn value(&mut self, ty: Ty) -> std::result::Result<f64, String> {
        if self.format == Format::Ascii {
            return self.ascii_value(ty);
        }
        let n = ty.size();
        let Some(b) = self.data.get(self.pos..self.pos + n) else {
            return Err("unexpected end of file (truncated data)".into());
        };
        self.pos += n;
        let mut a = [0u8; 8];
        a[..n].copy_from_slice(b);
        if self.format == Format::Big {
            a[..n].reverse();
        }
        Ok(match ty {
            Ty::I8 => a[0] as i8 as f64,
            Ty::U8 => a[0] as f64,
            Ty::I16 => i16::from_le_bytes([a[0], a[1]]) as f64,
            Ty::U16 => u16::from_le_bytes([a[0], a[1]]) as f64,
            Ty::I32 => i32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            Ty::U32 => u32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            Ty::I64 => i64::from_le_bytes(a) as f64,
            Ty::U64 => u64::from_le_bytes(a) as f64,
            Ty::F16 => f16_to_f32(u16::from_le_bytes([a[0], a[1]])) as f64,
            Ty::F32 => f32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            Ty::F64 => f64::from_le_bytes(a),
        })
    }

    fn ascii_value(&mut self, ty: Ty) -> std::result::Result<f64, String> {
        while self.pos < self.data.len() && self.data[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        let start = self.pos;
        while self.pos < self.data.len() && !self.data[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        if start == self.pos {
            return Err("unexpected end of file (truncated data)".into());
        }
        let tok =
            std::str::from_utf8(&self.data[start..self.pos]).map_err(|_| "invalid characters in data".to_string())?;
        let bad = || format!("cannot parse \"{tok}\" as {ty:?}");
        if ty.is_int() {
            let v: i128 = tok.parse().map_err(|_| bad())?;
            let (lo, hi): (i128, i128) = match ty {
                Ty::I8 => (i8::MIN as i128, i8::MAX as i128),
                Ty::U8 => (0, u8::MAX as i128),
                Ty::I16 => (i16::MIN as i128, i16::MAX as i128),
                Ty::U16 => (0, u16::MAX as i128),
                Ty::I32 => (i32::MIN as i128, i32::MAX as i128),
                Ty::U32 => (0, u32::MAX as i128),
                Ty::I64 => (i64::MIN as i128, i64::MAX as i128),
                _ => (0, u64::MAX as i128),
            };
            if v < lo || v > hi {
                return Err(format!("value {v} out of range for {ty:?}"));
            }
            Ok(v as f64)
        } else {
            tok.parse::<f64>().map_err(|_| bad())
        }
    }

    fn skip(&mut self, ty: Ty, n: usize) -> std::result::Result<(), String> {
        if self.format == Format::Ascii {
            for _ in 0..n {
                self.ascii_value(ty)?;
            }
            return Ok(());
        }
        // Lengths come from the file: neither product nor sum may overflow (in release builds
        // the sum would wrap and move the reader backwards).
        match ty.size().checked_mul(n).and_then(|b| self.pos.checked_add(b)) {
            Some(end) if end <= self.data.len() => {
                self.pos = end;
                Ok(())
            }
            _ => Err("unexpected end of file (truncated data)".into()),
        }
    }
}

fn parse_header(data: &[u8], path: &Path) -> Result<(Format, Vec<Element>, usize)> {
    let err = |line: usize, msg: String| {
        Error::at(Location::new(path, Some(line as u32)), format!("invalid PLY header: {msg}"))
    };
    let mut pos = 0usize;
    let mut line_no = 0usize;
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    // Names seen so far, to find duplicates in constant time: (element index, property name), and
    // element names under usize::MAX.
    let mut names: HashSet<(usize, &str)> = HashSet::new();
    loop {
        line_no += 1;
        let Some(len) = data[pos..].iter().position(|&b| b == b'\n') else {
            return Err(err(line_no, "missing \"end_header\"".into()));
        };
        let raw = &data[pos..pos + len];
        pos += len + 1;
        let text = std::str::from_utf8(raw).map_err(|_| err(line_no, "invalid characters".into()))?;
        let toks: Vec<&str> = text.split_ascii_whitespace().collect();
        if line_no == 1 {
            if toks != ["ply"] {
                return Err(err(1, "the file does not start with \"ply\"".into()));
            }
            continue;
        }
        let Some(&kw) = toks.first() else { continue };
        match kw {
            "comment" | "obj_info" => {}
            "format" => {
                if format.is_some() {
                    return Err(err(line_no, "duplicate \"format\"".into()));
                }
                if toks.len() != 3 {
                    return Err(err(line_no, "expected \"format <type> 1.0\"".into()));
                }
                format = Some(match toks[1] {
                    "ascii" => Format::Ascii,
                    "binary_little_endian" => Format::Little,
                    "binary_big_endian" => Format::Big,
                    f => return Err(err(line_no, format!("unknown format \"{f}\""))),
                });
                if toks[2] != "1.0" {
                    return Err(err(line_no, format!("unknown version \"{}\"", toks[2])));
                }
            }
            "element" => {
                if toks.len() != 3 {
                    return Err(err(line_no, "expected \"element <name> <count>\"".into()));
                }
                let count: usize =
                    toks[2].parse().map_err(|_| err(line_no, format!("bad element count \"{}\"", toks[2])))?;
                if !names.insert((usize::MAX, toks[1])) {
                    return Err(err(line_no, format!("duplicate element \"{}\"", toks[1])));
                }
                elements.push(Element { name: toks[1].to_string(), count, props: Vec::new() });
            }
            "property" => {
                if format.is_none() {
                    return Err(err(line_no, "\"property\" before \"format\"".into()));
                }
                let el_index = elements.len().wrapping_sub(1);
                let Some(el) = elements.last_mut() else {
                    return Err(err(line_no, "\"property\" before \"element\"".into()));
                };
                let ty = |s: &str| Ty::parse(s).ok_or_else(|| err(line_no, format!("unknown type \"{s}\"")));
                let prop = if toks.get(1) == Some(&"list") {
                    if toks.len() != 5 {
                        return Err(err(line_no, "expected \"property list <count type> <item type> <name>\"".into()));
                    }
                    let count = ty(toks[2])?;
                    if !count.is_int() {
                        return Err(err(line_no, format!("list count type \"{}\" is not an integer type", toks[2])));
                    }
                    Prop::List { name: toks[4].to_string(), count, item: ty(toks[3])? }
                } else {
                    if toks.len() != 3 {
                        return Err(err(line_no, "expected \"property <type> <name>\"".into()));
                    }
                    Prop::Scalar { name: toks[2].to_string(), ty: ty(toks[1])? }
                };
                // The name is the last token (checked above).
                if !names.insert((el_index, toks[toks.len() - 1])) {
                    return Err(err(line_no, format!("duplicate property \"{}\"", prop.name())));
                }
                el.props.push(prop);
            }
            "end_header" => {
                if toks.len() != 1 {
                    return Err(err(line_no, "extra tokens after \"end_header\"".into()));
                }
                break;
            }
            t => return Err(err(line_no, format!("unknown keyword \"{t}\""))),
        }
    }
    let Some(format) = format else {
        return Err(err(line_no, "no \"format\" line".into()));
    };
    Ok((format, elements, pos))
}

/// Parse PLY data; `path` is only used in error messages.
pub fn parse_ply(data: &[u8], path: &Path, opts: PlyOptions) -> Result<TriangleMesh> {
    let (format, elements, body) = parse_header(data, path)?;
    let fail = |msg: String| Error::in_file(path, format!("PLY: {msg}"));

    let Some(vertex_el) = elements.iter().find(|e| e.name == "vertex") else {
        return Err(fail("no \"vertex\" element".into()));
    };
    let find = |n: &str| vertex_el.props.iter().position(|p| p.name() == n && matches!(p, Prop::Scalar { .. }));
    let (Some(ix), Some(iy), Some(iz)) = (find("x"), find("y"), find("z")) else {
        return Err(fail("the vertex element lacks x, y or z".into()));
    };
    let normal_idx = match (find("nx"), find("ny"), find("nz")) {
        (Some(a), Some(b), Some(c)) if !opts.face_normals => Some([a, b, c]),
        _ => None,
    };
    let uv_idx =
        [("u", "v"), ("texture_u", "texture_v"), ("s", "t")].iter().find_map(|(a, b)| Some([find(a)?, find(b)?]));

    // Check the declared record counts against the size of the body before reading anything, so
    // a lying header can neither make the loops below run for ages (records of an element with no
    // properties take no bytes) nor reserve memory the file cannot fill.
    let available = data.len() - body;
    let mut needed = 0usize;
    for el in &elements {
        let min = el.min_record_bytes(format);
        let total = el.count.checked_mul(min).and_then(|t| t.checked_add(needed));
        match total {
            Some(t) if t <= available => needed = t,
            _ => {
                return Err(fail(format!(
                    "element \"{}\" declares {} records of at least {min} bytes, more than the file's {available} bytes of data \
                     (truncated data)",
                    el.name, el.count
                )))
            }
        }
    }

    let nv = vertex_el.count;
    // Already bounded by the file size above; the cap is belt and braces.
    let cap = |n: usize| n.min(data.len());
    let mut positions = Vec::with_capacity(cap(nv));
    let mut normals = Vec::with_capacity(if normal_idx.is_some() { cap(nv) } else { 0 });
    let mut uvs = Vec::with_capacity(if uv_idx.is_some() { cap(nv) } else { 0 });
    let mut indices: Vec<[u32; 3]> = Vec::new();
    let mut normals_valid = true;

    let mut r = Reader { data, pos: body, format };
    let mut vals = Vec::new();
    let mut poly: Vec<f64> = Vec::new();
    for el in &elements {
        if el.props.is_empty() {
            // Records without properties hold no data.
            continue;
        }
        let is_vertex = el.name == "vertex";
        let is_face = el.name == "face";
        let face_list = if is_face {
            let i = el.props.iter().position(
                |p| matches!(p, Prop::List { name, .. } if name == "vertex_indices" || name == "vertex_index"),
            );
            match i {
                Some(i) => Some(i),
                None => return Err(fail("the face element has no vertex_indices/vertex_index list".into())),
            }
        } else {
            None
        };
        for rec in 0..el.count {
            let at = |m: String| fail(format!("element \"{}\" record {}: {m}", el.name, rec));
            vals.clear();
            for (pi, p) in el.props.iter().enumerate() {
                match p {
                    Prop::Scalar { ty, .. } => {
                        let v = r.value(*ty).map_err(at)?;
                        vals.push(v);
                    }
                    Prop::List { count, item, name } => {
                        let n = r.value(*count).map_err(at)?;
                        if n < 0.0 {
                            return Err(at(format!("negative list length in \"{name}\"")));
                        }
                        let n = n as usize;
                        if Some(pi) == face_list {
                            if !item.is_int() {
                                return Err(at(format!("\"{name}\" must have an integer type")));
                            }
                            poly.clear();
                            for _ in 0..n {
                                poly.push(r.value(*item).map_err(at)?);
                            }
                            let mut idx = Vec::with_capacity(poly.len());
                            for &i in &poly {
                                if !(i >= 0.0 && i < nv as f64) {
                                    return Err(at(format!(
                                        "vertex index {i} out of range (the file has {nv} vertices)"
                                    )));
                                }
                                idx.push(i as u32);
                            }
                            for k in 2..idx.len() {
                                indices.push([idx[0], idx[k - 1], idx[k]]);
                            }
                        } else {
                            r.skip(*item, n).map_err(at)?;
                        }
                        vals.push(f64::NAN);
                    }
                }
            }
            if is_vertex {
                let p = Vec3::new(vals[ix] as f32, vals[iy] as f32, vals[iz] as f32);
                if !p.is_finite() {
                    return Err(at("invalid (non-finite) vertex position".into()));
                }
                positions.push(p);
                if let Some([a, b, c]) = normal_idx {
                    let n = Vec3::new(vals[a] as f32, vals[b] as f32, vals[c] as f32);
                    if !n.is_finite() {
                        return Err(at("invalid (non-finite) vertex normal".into()));
                    }
                    let n = n.normalize();
                    if !n.is_finite() {
                        normals_valid = false;
                    }
                    normals.push(n);
                }
                if let Some([a, b]) = uv_idx {
                    let mut uv = Vec2::new(vals[a] as f32, vals[b] as f32);
                    if !uv.is_finite() {
                        return Err(at("invalid (non-finite) texture coordinate".into()));
                    }
                    if opts.flip_tex_coords {
                        uv.y = 1.0 - uv.y;
                    }
                    uvs.push(uv);
                }
            }
        }
    }
    if format != Format::Ascii && r.pos != data.len() {
        return Err(fail(format!("invalid file: {} bytes of trailing content", data.len() - r.pos)));
    }
    if !normals_valid {
        normals.clear();
    }
    Ok(TriangleMesh { positions, normals, uvs, indices })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(d: &[u8]) -> Result<TriangleMesh> {
        parse_ply(d, Path::new("t.ply"), PlyOptions::default())
    }

    const ASCII: &str = "ply\nformat ascii 1.0\ncomment made by hand\nelement vertex 4\nproperty float x\nproperty float y\n\
        property float z\nproperty uchar red\nproperty float nx\nproperty float ny\nproperty float nz\nproperty float s\nproperty float t\n\
        element face 2\nproperty list uchar int vertex_indices\nproperty uchar flags\nend_header\n\
        0 0 0 255 0 0 3 0 0\n1 0 0 1 0 0 1 1 0\n1 1 0 2 0 0 1 1 1\n0 1 0 3 0 0 1 0 1\n4 0 1 2 3 7\n3 0 2 1 0\n";

    #[test]
    fn ascii_with_extra_properties() {
        let m = parse(ASCII.as_bytes()).unwrap();
        assert_eq!(m.positions, vec![Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y]);
        assert_eq!(m.normals, vec![Vec3::Z; 4]);
        assert_eq!(m.uvs[1], Vec2::new(1.0, 0.0));
        assert_eq!(m.indices, vec![[0, 1, 2], [0, 2, 3], [0, 2, 1]]);
        let m =
            parse_ply(ASCII.as_bytes(), Path::new("t.ply"), PlyOptions { face_normals: true, flip_tex_coords: true })
                .unwrap();
        assert!(m.normals.is_empty());
        assert_eq!(m.uvs[1], Vec2::new(1.0, 1.0));
    }

    /// Build a binary file: vertices (double x y z, float u v, short junk), faces with a uint count
    /// and ushort indices, plus an unknown element with a list.
    fn binary(big: bool, faces: &[&[u16]]) -> Vec<u8> {
        let fmt = if big { "binary_big_endian" } else { "binary_little_endian" };
        let mut d = format!(
            "ply\r\nformat {fmt} 1.0\r\nelement vertex 3\r\nproperty double x\r\nproperty double y\r\nproperty double z\r\n\
             property float texture_u\r\nproperty float texture_v\r\nproperty short junk\r\nelement edge 1\r\nproperty list uchar float stuff\r\n\
             element face {}\r\nproperty list uint ushort vertex_index\r\nend_header\r\n",
            faces.len()
        )
        .into_bytes();
        fn put<const N: usize>(d: &mut Vec<u8>, le: [u8; N], big: bool) {
            let mut b = le;
            if big {
                b.reverse();
            }
            d.extend_from_slice(&b);
        }
        for (i, p) in [[0.0f64, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]].iter().enumerate() {
            for c in p {
                put(&mut d, c.to_le_bytes(), big);
            }
            put(&mut d, (i as f32 * 0.5).to_le_bytes(), big);
            put(&mut d, 0.25f32.to_le_bytes(), big);
            put(&mut d, (-7i16).to_le_bytes(), big);
        }
        d.push(2);
        put(&mut d, 1.5f32.to_le_bytes(), big);
        put(&mut d, 2.5f32.to_le_bytes(), big);
        for f in faces {
            put(&mut d, (f.len() as u32).to_le_bytes(), big);
            for &i in *f {
                put(&mut d, i.to_le_bytes(), big);
            }
        }
        d
    }

    #[test]
    fn binary_both_endians() {
        for big in [false, true] {
            let m = parse(&binary(big, &[&[0, 1, 2], &[2, 1, 0]])).unwrap();
            assert_eq!(m.positions, vec![Vec3::ZERO, Vec3::new(2.0, 0.0, 0.0), Vec3::new(0.0, 2.0, 0.0)]);
            assert_eq!(m.uvs, vec![Vec2::new(0.0, 0.25), Vec2::new(0.5, 0.25), Vec2::new(1.0, 0.25)]);
            assert!(m.normals.is_empty());
            assert_eq!(m.indices, vec![[0, 1, 2], [2, 1, 0]]);
        }
    }

    #[test]
    fn load_recomputes_normals() {
        let dir = std::env::temp_dir().join(format!("pathguide-ply-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("tri.ply");
        std::fs::write(&p, binary(false, &[&[0, 1, 2]])).unwrap();
        let m = load_ply(&p, &Mat4::IDENTITY, PlyOptions::default()).unwrap();
        assert_eq!(m.normals, vec![Vec3::Z; 3]);
        let m = load_ply(&p, &Mat4::IDENTITY, PlyOptions { face_normals: true, flip_tex_coords: false }).unwrap();
        assert!(m.normals.is_empty());
        std::fs::remove_dir_all(&dir).ok();
        assert!(read_ply(&dir.join("missing.ply"), PlyOptions::default()).is_err());
    }

    #[test]
    fn half_floats() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x3555), 0.33325195);
        assert_eq!(f16_to_f32(0x0001), 2.0f32.powi(-24));
        assert!(f16_to_f32(0x7e00).is_nan());
    }

    #[test]
    fn errors() {
        let good = binary(false, &[&[0, 1, 2]]);
        // Truncated data.
        for cut in [1, 5, 20, 40] {
            let e = parse(&good[..good.len() - cut]).unwrap_err();
            assert!(e.message.contains("truncated"), "{e}");
            assert_eq!(e.location.file.as_deref(), Some(Path::new("t.ply")));
        }
        // Trailing bytes.
        let mut t = good.clone();
        t.push(0);
        assert!(parse(&t).unwrap_err().message.contains("trailing"));
        // Out-of-range index.
        let e = parse(&binary(false, &[&[0, 1, 3]])).unwrap_err();
        assert!(e.message.contains("out of range"), "{e}");
        let header_cases: &[(&str, u32, &str)] = &[
            ("plx\n", 1, "does not start"),
            ("ply\nformat ascii 2.0\nend_header\n", 2, "unknown version"),
            ("ply\nformat binary_middle_endian 1.0\nend_header\n", 2, "unknown format"),
            ("ply\nformat ascii 1.0\nelement vertex 1\nproperty flot x\nend_header\n", 4, "unknown type"),
            ("ply\nformat ascii 1.0\nproperty float x\nend_header\n", 3, "before \"element\""),
            ("ply\nelement vertex 1\nproperty float x\nend_header\n", 3, "before \"format\""),
            ("ply\nformat ascii 1.0\nelement vertex x\nend_header\n", 3, "bad element count"),
            ("ply\nformat ascii 1.0\nbogus\nend_header\n", 3, "unknown keyword"),
            ("ply\nformat ascii 1.0\nelement vertex 1\n", 4, "missing \"end_header\""),
            ("ply\nend_header\n", 2, "no \"format\""),
            (
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty list float int v\nend_header\n",
                4,
                "not an integer type",
            ),
        ];
        for (h, line, needle) in header_cases {
            let e = parse(h.as_bytes()).unwrap_err();
            assert_eq!(e.location.line, Some(*line), "{h:?}: {e}");
            assert!(e.message.contains(needle), "{h:?}: '{e}' lacks '{needle}'");
        }
        let body_cases: &[(&str, &str)] = &[
            ("element vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n", "lacks x, y or z"),
            ("element vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 nan 0\n", "non-finite"),
            ("element vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 inf 0\n", "non-finite"),
            ("element vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 abc 0\n", "cannot parse"),
            ("element vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n", "truncated"),
            (
                "element vertex 1\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n3 0 0 -1\n",
                "out of range",
            ),
            (
                "element vertex 1\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n300 0 0 0\n",
                "out of range for U8",
            ),
            (
                "element vertex 1\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar float vertex_indices\nend_header\n0 0 0\n3 0 0 0\n",
                "integer type",
            ),
            ("element vertex 1\nproperty float x\nproperty float y\nproperty float z\nelement face 0\nproperty int foo\nend_header\n0 0 0\n", "no vertex_indices"),
            ("element face 0\nproperty list uchar int vertex_indices\nend_header\n", "no \"vertex\" element"),
        ];
        for (b, needle) in body_cases {
            let s = format!("ply\nformat ascii 1.0\n{b}");
            let e = parse(s.as_bytes()).unwrap_err();
            assert!(e.message.contains(needle), "{b:?}: '{e}' lacks '{needle}'");
            assert_eq!(e.location.file.as_deref(), Some(Path::new("t.ply")));
        }
        // A lying header with a huge count fails cleanly.
        let e = parse(b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n").unwrap_err();
        assert!(e.message.contains("truncated"), "{e}");
    }

    #[test]
    fn mutated_files_never_panic() {
        let mut state = 0xdead_beef_cafe_f00du64;
        let mut rand = move |n: usize| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % n as u64) as usize
        };
        for base in
            [ASCII.as_bytes().to_vec(), binary(false, &[&[0, 1, 2], &[2, 1, 0, 1]]), binary(true, &[&[0, 1, 2]])]
        {
            for cut in 0..base.len() {
                let _ = parse(&base[..cut]);
            }
            for _ in 0..2000 {
                let mut b = base.clone();
                for _ in 0..1 + rand(3) {
                    let i = rand(b.len());
                    b[i] = rand(256) as u8;
                }
                if let Ok(m) = parse(&b) {
                    assert!(m.indices.iter().flatten().all(|&i| (i as usize) < m.positions.len()));
                    assert!(m.positions.iter().all(|p| p.is_finite()));
                    assert!(m.normals.iter().all(|n| n.is_finite()));
                }
            }
        }
    }

    /// Fuzzing regression (`ply_binary` timeout): an element without properties and a count of
    /// 2^48 made the record loop spin for hours. Such records hold no data and are skipped.
    #[test]
    fn empty_records_with_huge_counts_are_skipped() {
        for fmt in ["ascii", "binary_little_endian"] {
            let mut d = format!(
                "ply\nformat {fmt} 1.0\nelement vertex 3\nproperty uchar x\nproperty uchar y\nproperty uchar z\n\
                 element material 281474976542560\nelement face 1\nproperty list uchar uchar vertex_indices\nend_header\n"
            )
            .into_bytes();
            if fmt == "ascii" {
                d.extend_from_slice(b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
            } else {
                d.extend_from_slice(&[0, 0, 0, 1, 0, 0, 0, 1, 0, 3, 0, 1, 2]);
            }
            let start = std::time::Instant::now();
            let m = parse(&d).unwrap_or_else(|e| panic!("{fmt}: {e}"));
            assert!(start.elapsed().as_secs_f64() < 1.0, "{fmt}: {:?}", start.elapsed());
            assert_eq!(m.positions, vec![Vec3::ZERO, Vec3::X, Vec3::Y], "{fmt}");
            assert_eq!(m.indices, vec![[0, 1, 2]], "{fmt}");
        }
    }

    /// Fuzzing regression (`ply_binary` crash, "attempt to add with overflow" in `Reader::skip`):
    /// a skipped list whose 64-bit length is near 2^64.
    #[test]
    fn huge_skipped_list_lengths_are_truncation_errors() {
        for (count_ty, len) in
            [("uint64", u64::MAX), ("uint64", 1 << 62), ("int64", i64::MAX as u64), ("uint", 1 << 31)]
        {
            for item in ["uchar", "double"] {
                let mut d = format!(
                    "ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty uchar x\nproperty uchar y\n\
                     property uchar z\nproperty list {count_ty} {item} junk\nend_header\n"
                )
                .into_bytes();
                d.extend_from_slice(&[1, 2, 3]);
                let n = if count_ty == "uint" { 4 } else { 8 };
                d.extend_from_slice(&len.to_le_bytes()[..n]);
                d.extend_from_slice(&[0; 16]);
                let e = parse(&d).unwrap_err();
                assert!(e.message.contains("truncated"), "{count_ty} {item} {len}: {e}");
            }
        }
    }

    /// Duplicate names are found in constant time: a header with 200 000 properties (3 MB) took
    /// quadratic time before.
    #[test]
    fn long_headers_parse_in_linear_time() {
        let mut h = String::from(
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n",
        );
        for i in 0..200_000 {
            h += &format!("property uchar p{i}\n");
        }
        for i in 0..1000 {
            h += &format!("element e{i} 0\n");
        }
        let start = std::time::Instant::now();
        let m = parse(format!("{h}end_header\n1 2 3 {}\n", "0 ".repeat(200_000)).as_bytes()).unwrap();
        assert!(start.elapsed().as_secs_f64() < 2.0, "{:?}", start.elapsed());
        assert_eq!(m.positions, vec![Vec3::new(1.0, 2.0, 3.0)]);
        // Duplicates are still found; properties of different elements may share names.
        let e = parse(format!("{h}property uchar p7\nproperty uchar p7\nend_header\n").as_bytes()).unwrap_err();
        assert!(e.message.contains("duplicate property \"p7\""), "{e}");
        assert_eq!(e.location.line, Some(200_000 + 1000 + 8));
        let e = parse(format!("{h}element e5 0\nend_header\n").as_bytes()).unwrap_err();
        assert!(e.message.contains("duplicate element \"e5\""), "{e}");
    }

    /// Declared record counts are checked against the file size before any record is read (and
    /// before memory is reserved for them).
    #[test]
    fn record_counts_are_checked_against_the_file_size() {
        let header = |fmt: &str, n: u64| {
            format!(
                "ply\nformat {fmt} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\n\
                 property list uint int junk\nend_header\n"
            )
        };
        // 16 bytes per binary record at least: 2 records need 32 bytes.
        let mut d = header("binary_little_endian", 2).into_bytes();
        d.extend_from_slice(&[0; 31]);
        let e = parse(&d).unwrap_err();
        assert!(e.message.contains("declares 2 records of at least 16 bytes"), "{e}");
        assert!(e.message.contains("31 bytes"), "{e}");
        // The same for counts whose byte size overflows.
        let e = parse(header("binary_big_endian", u64::MAX).as_bytes()).unwrap_err();
        assert!(e.message.contains("declares 18446744073709551615 records"), "{e}");
        // ASCII: at least one character per value (4 per record here).
        let e = parse(format!("{}0 0 0\n", header("ascii", 2)).as_bytes()).unwrap_err();
        assert!(e.message.contains("declares 2 records of at least 4 bytes"), "{e}");
        // Exactly enough bytes is fine.
        let mut d = header("binary_little_endian", 2).into_bytes();
        d.extend_from_slice(&[0; 32]);
        assert_eq!(parse(&d).unwrap().positions, vec![Vec3::ZERO; 2]);
    }

    #[test]
    fn zero_normals_fall_back_to_recomputation() {
        let s = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\n\
                 element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0 0 0 0\n1 0 0 0 0 1\n0 1 0 0 0 1\n3 0 1 2\n";
        let m = parse(s.as_bytes()).unwrap();
        assert!(m.normals.is_empty());
    }
}

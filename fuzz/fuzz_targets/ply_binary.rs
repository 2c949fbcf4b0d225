//! Stanford PLY with a structured header: the input chooses a well-formed header (format,
//! elements with any counts, including huge ones, and properties of every type) and the rest of
//! it is the body, so the fuzzer spends its time in the binary (and ASCII) readers rather than on
//! header syntax. Accepted meshes must be valid (see `render_fuzz::check_mesh`).
#![no_main]

use std::path::Path;
use std::sync::OnceLock;

use libfuzzer_sys::arbitrary::{Result, Unstructured};
use libfuzzer_sys::fuzz_target;
use render::scene::ply::{parse_ply, PlyOptions};

const FORMATS: &[&str] = &["binary_little_endian", "binary_big_endian", "binary_little_endian", "ascii"];
const ELEMENTS: &[&str] = &["vertex", "face", "edge", "material"];
const TYPES: &[&str] = &[
    "char", "uchar", "short", "ushort", "int", "uint", "float", "double", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "float16", "float32", "float64",
];
const INT_TYPES: &[&str] = &["uchar", "uint8", "ushort", "int", "uint", "char", "int64", "uint64"];
const NAMES: &[&str] = &[
    "x",
    "y",
    "z",
    "nx",
    "ny",
    "nz",
    "u",
    "v",
    "s",
    "t",
    "texture_u",
    "texture_v",
    "vertex_indices",
    "vertex_index",
    "red",
    "flags",
];

/// Render a header chosen by `u`; returns the file (header then the remaining bytes as body).
fn build(u: &mut Unstructured) -> Result<Vec<u8>> {
    let eol = if u.ratio(1, 8)? { "\r\n" } else { "\n" };
    let mut h = format!("ply{eol}format {} 1.0{eol}", u.choose(FORMATS)?);
    let n_elements = u.int_in_range(0..=4)?;
    for _ in 0..n_elements {
        let name = u.choose(ELEMENTS)?;
        let count: u64 = match u.int_in_range(0..=7)? {
            0 => u.arbitrary()?,
            1 => u.arbitrary::<u32>()? as u64,
            _ => u.int_in_range(0..=16)?,
        };
        h += &format!("element {name} {count}{eol}");
        let n_props = u.int_in_range(0..=8)?;
        for _ in 0..n_props {
            let pname = u.choose(NAMES)?;
            if u.ratio(1, 4)? {
                let count_ty = u.choose(INT_TYPES)?;
                let item_ty = if u.ratio(7, 8)? { u.choose(INT_TYPES)? } else { u.choose(TYPES)? };
                h += &format!("property list {count_ty} {item_ty} {pname}{eol}");
            } else {
                h += &format!("property {} {pname}{eol}", u.choose(TYPES)?);
            }
        }
    }
    h += &format!("end_header{eol}");
    let mut d = h.into_bytes();
    let n = u.len();
    d.extend_from_slice(u.bytes(n)?);
    Ok(d)
}

fuzz_target!(|data: &[u8]| {
    let mut u = Unstructured::new(data);
    let Ok(file) = build(&mut u) else {
        return;
    };
    // `PLY_DUMP=out.ply cargo fuzz run ply_binary <artifact>` writes the file an input stands for.
    static DUMP: OnceLock<Option<std::ffi::OsString>> = OnceLock::new();
    if let Some(path) = DUMP.get_or_init(|| std::env::var_os("PLY_DUMP")) {
        std::fs::write(path, &file).expect("cannot write PLY_DUMP");
    }
    for (face_normals, flip_tex_coords) in [(false, false), (true, true)] {
        match parse_ply(&file, Path::new("fuzz.ply"), PlyOptions { face_normals, flip_tex_coords }) {
            Ok(mesh) => render_fuzz::check_mesh(&mesh),
            Err(e) => assert_eq!(e.location.file.as_deref(), Some(Path::new("fuzz.ply")), "{e}"),
        }
    }
});

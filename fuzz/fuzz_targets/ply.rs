//! Stanford PLY, whole files (ASCII and binary): `ply::parse_ply` with both `face_normals`
//! settings; accepted meshes must be valid (see `render_fuzz::check_mesh`).
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use render::scene::ply::{parse_ply, PlyOptions};

fuzz_target!(|data: &[u8]| {
    for (face_normals, flip_tex_coords) in [(false, false), (true, true)] {
        match parse_ply(data, Path::new("fuzz.ply"), PlyOptions { face_normals, flip_tex_coords }) {
            Ok(mesh) => {
                assert!(!face_normals || mesh.normals.is_empty());
                render_fuzz::check_mesh(&mesh);
            }
            Err(e) => assert_eq!(e.location.file.as_deref(), Some(Path::new("fuzz.ply")), "{e}"),
        }
    }
});

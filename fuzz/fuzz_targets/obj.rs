//! Wavefront OBJ: `obj::parse_obj` with both `face_normals` settings; accepted meshes must be
//! valid (see `render_fuzz::check_mesh`).
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use render::scene::obj::{parse_obj, ObjOptions};

fuzz_target!(|data: &[u8]| {
    for (face_normals, flip_tex_coords) in [(false, true), (true, false)] {
        match parse_obj(data, Path::new("fuzz.obj"), ObjOptions { face_normals, flip_tex_coords }) {
            Ok(mesh) => {
                assert!(!face_normals || mesh.normals.is_empty());
                render_fuzz::check_mesh(&mesh);
            }
            Err(e) => assert_eq!(e.location.file.as_deref(), Some(Path::new("fuzz.obj")), "{e}"),
        }
    }
});

//! Checks shared by the fuzz targets: what a successful parse must guarantee.
//!
//! A parser may refuse any input (with an error), but it must never panic, hang or allocate
//! without bound, and whatever it accepts must be usable by the renderer as it is.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use render::geometry::{builders, TriangleMesh};
use render::math::Mat4;
use render::scene::obj::recompute_vertex_normals;
use render::scene::xml::{ObjectKind, XmlTree, XmlValue};

/// An empty directory to use as the base of XML scenes given as strings, so that every relative
/// file reference (includes, meshes, images) fails cleanly.
pub fn empty_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("pathguide-fuzz-empty-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("cannot create the fuzzers' empty base directory");
        d
    })
}

/// A mesh a loader returned: counts, index ranges and finiteness, as the renderer relies on them;
/// then the loaders' own post-processing (`to_world`, normal recomputation) must accept it.
pub fn check_mesh(mesh: &TriangleMesh) {
    let nv = mesh.positions.len();
    assert!(mesh.normals.is_empty() || mesh.normals.len() == nv, "{} normals, {nv} vertices", mesh.normals.len());
    assert!(mesh.uvs.is_empty() || mesh.uvs.len() == nv, "{} uvs, {nv} vertices", mesh.uvs.len());
    assert!(mesh.indices.iter().flatten().all(|&i| (i as usize) < nv), "index out of range");
    assert!(mesh.positions.iter().all(|p| p.is_finite()), "non-finite position");
    assert!(mesh.normals.iter().all(|n| n.is_finite()), "non-finite normal");
    assert!(mesh.uvs.iter().all(|uv| uv.is_finite()), "non-finite uv");
    let mut m = mesh.clone();
    if let Err(e) = builders::transform_mesh(&mut m, &Mat4::IDENTITY) {
        panic!("a parsed mesh fails validation: {e}");
    }
    if m.normals.is_empty() {
        recompute_vertex_normals(&mut m);
        assert_eq!(m.normals.len(), nv);
        assert!(m.normals.iter().all(|n| n.is_finite()), "recomputed normal is not finite");
    }
}

/// A parsed XML tree: the root is a scene, every reference is resolved, every index is in range.
pub fn check_tree(t: &XmlTree) {
    assert!(!t.nodes.is_empty() && !t.files.is_empty());
    assert_eq!(t.root().kind, ObjectKind::Scene);
    for n in &t.nodes {
        assert!(n.file < t.files.len());
        assert!(n.line >= 1);
        for p in &n.props {
            assert!(p.file < t.files.len());
            assert!(p.line >= 1);
            assert!(!p.name.is_empty());
            match &p.value {
                XmlValue::Object(i) => assert!(*i < t.nodes.len() && *i != 0),
                XmlValue::Ref { id, target } => {
                    assert!(*target < t.nodes.len(), "unresolved reference '{id}'");
                    assert_eq!(t.ids.get(id), Some(target));
                }
                XmlValue::Transform(m) => assert!(m.is_finite()),
                XmlValue::Rgb(c) => assert!(c.is_finite()),
                XmlValue::Point(v) | XmlValue::Vector(v) => assert!(v.is_finite()),
                XmlValue::Float(f) => assert!(!f.is_nan()),
                _ => {}
            }
        }
    }
    assert!(t.ids.values().all(|&i| i < t.nodes.len()));
}

//! Mitsuba XML scenes: `xml::parse_str`, then the whole scene build (`Scene::load_from_str` is
//! exactly `loader::build_scene(&xml::parse_str(..)?)`; the two steps are called separately so the
//! parsed tree can be checked in between). The base directory is empty, so every file reference
//! fails cleanly.
#![no_main]

use libfuzzer_sys::fuzz_target;
use render::scene::{loader, xml};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let dir = render_fuzz::empty_dir();
    let tree = match xml::parse_str(text, dir, &[]) {
        Ok(t) => t,
        Err(e) => {
            assert!(e.location.file.is_some(), "parse error without a file: {e}");
            return;
        }
    };
    render_fuzz::check_tree(&tree);
    if let Err(e) = loader::build_scene(&tree) {
        assert!(e.location.file.is_some(), "scene error without a file: {e}");
    }
});

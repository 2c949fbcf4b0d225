// Link Debian's Embree 3 (libembree-dev).
fn main() {
    println!("cargo:rustc-link-lib=dylib=embree3");
    println!("cargo:rerun-if-changed=build.rs");
}

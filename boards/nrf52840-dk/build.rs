//! Places `memory.x` for the linker and copies the weight file to serve (`ITD3_WEIGHTS`,
//! relative to the repository root; see `itd3-firmware/embed_weights.rs`) into `OUT_DIR`.
include!("../../itd3-firmware/embed_weights.rs");

fn main() {
    place_memory_x();
    let manifest = std::env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets it");
    embed_weights(&std::path::Path::new(&manifest).join("../.."));
    println!("cargo:rerun-if-changed=../../itd3-firmware/embed_weights.rs");
}

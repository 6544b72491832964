//! Places `memory.x` for the linker and copies the weight file the `hil` binary serves
//! (`ITD3_WEIGHTS`, see `embed_weights.rs`) into `OUT_DIR`.
include!("embed_weights.rs");

fn main() {
    place_memory_x();
    let manifest = std::env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets it");
    embed_weights(&std::path::Path::new(&manifest).join(".."));
    println!("cargo:rerun-if-changed=embed_weights.rs");
}

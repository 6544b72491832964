// Shared by the build scripts of `itd3-firmware` and `boards/*` (`include!`d, not a module).

/// Copies the weight file a `hil` firmware serves into `OUT_DIR/hil-weights.itd3`:
/// `ITD3_WEIGHTS` (a path relative to the repository root, or absolute), by default the shipped
/// ITD3 compact f32 file. `root` is the repository root.
fn embed_weights(root: &std::path::Path) {
    let out = std::path::PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let weights = std::env::var_os("ITD3_WEIGHTS")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| "weights/itd3-compact-f32.itd3".into());
    let weights = root.join(weights);
    if let Err(e) = std::fs::copy(&weights, out.join("hil-weights.itd3")) {
        panic!("ITD3_WEIGHTS: cannot read {}: {e}", weights.display());
    }
    println!("cargo:rerun-if-env-changed=ITD3_WEIGHTS");
    println!("cargo:rerun-if-changed={}", weights.display());
}

/// Puts `memory.x` where cortex-m-rt's `link.x` finds it.
fn place_memory_x() {
    let out = std::path::PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::copy("memory.x", out.join("memory.x")).expect("copy memory.x");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
}

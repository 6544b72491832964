//! Puts `memory.x` where cortex-m-rt's `link.x` finds it, and copies the weight file the `hil`
//! binary serves into `OUT_DIR`: `ITD3_WEIGHTS` (a path relative to the repository root, or
//! absolute), by default the shipped ITD3 compact f32 file.
use std::{env, fs, path::PathBuf};

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    fs::copy("memory.x", out.join("memory.x")).expect("copy memory.x");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");

    let root = PathBuf::from(env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets it")).join("..");
    let weights = env::var_os("ITD3_WEIGHTS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("weights/itd3-compact-f32.itd3"));
    let weights = root.join(weights);
    if let Err(e) = fs::copy(&weights, out.join("hil-weights.itd3")) {
        panic!("ITD3_WEIGHTS: cannot read {}: {e}", weights.display());
    }
    println!("cargo:rerun-if-env-changed=ITD3_WEIGHTS");
    println!("cargo:rerun-if-changed={}", weights.display());
}

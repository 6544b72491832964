//! Prints the sizes `itd3-core` derives for every architecture and preset.

use itd3_core::{Arch, ModelSpec, ObsSpec, Preset};

fn main() {
    let n = ObsSpec::DEFAULT.obs_dim();
    println!("| model | inference params | f32 bytes | int8 bytes | activation bytes | MACs |");
    for arch in [Arch::Itd3, Arch::Td3] {
        for preset in [Preset::Paper, Preset::Compact] {
            let s = ModelSpec::new(arch, preset, n);
            println!(
                "| {arch:?} {} | {} | {} | {} | {} | {} |",
                preset.name(),
                s.inference_params(),
                s.f32_bytes(),
                s.int8_bytes(),
                s.activation_bytes(),
                s.inference_macs()
            );
        }
    }
}

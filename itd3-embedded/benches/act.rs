//! `Policy::act` on the host, batch 1, one thread, for both presets and encodings (weights
//! deterministic pseudo-random; the speed does not depend on their values), and the time to
//! merely read the paper preset's f32 file once. The group is named after the kernel the
//! build runs (`act/sse2` by default on x86-64, `act/avx2` with
//! `RUSTFLAGS="-C target-cpu=native"` on a CPU that has AVX2).

use criterion::{criterion_group, criterion_main, Criterion};
use itd3_core::weights::synthetic;
use itd3_core::{Arch, Encoding, ModelSpec, ObsSpec, Preset};
use itd3_embedded::{Policy, KERNEL};
use std::hint::black_box;

fn file(model: &ModelSpec, encoding: Encoding) -> &'static [u8] {
    let bytes = synthetic(model, &ObsSpec::DEFAULT, encoding, 1, 0.2).expect("valid model");
    Box::leak(bytes.into_boxed_slice())
}

fn bench_act(c: &mut Criterion) {
    let obs: Vec<f32> = (0..29).map(|i| (i as f32 * 0.37).sin()).collect();
    let mut group = c.benchmark_group(format!("act/{KERNEL}"));
    for (name, preset) in [("paper", Preset::Paper), ("compact", Preset::Compact)] {
        for (ename, enc) in [("f32", Encoding::F32), ("int8", Encoding::Int8)] {
            let model = ModelSpec::new(Arch::Itd3, preset, 29);
            let mut policy = Policy::<'static, 2048>::new(file(&model, enc)).unwrap();
            group.bench_function(format!("itd3_{name}_{ename}"), |b| {
                b.iter(|| policy.act(black_box(&obs)))
            });
        }
    }
    group.finish();
}

/// The floor under any kernel that reads the paper preset's weights at batch 1: one pass over
/// the file as 64-bit words (integer XORs, no float work at all).
/// The f32 file (1.38 MB) is larger than this machine's 1 MB per-core L2 and streams from L3;
/// the int8 file (355 KB) stays in L2.
fn bench_weight_stream(c: &mut Criterion) {
    for (name, preset, enc) in [
        ("paper_f32", Preset::Paper, Encoding::F32),
        ("paper_int8", Preset::Paper, Encoding::Int8),
    ] {
        let bytes = file(&ModelSpec::new(Arch::Itd3, preset, 29), enc);
        c.bench_function(&format!("stream/itd3_{name}_file"), |b| {
            b.iter(|| {
                black_box(bytes).chunks_exact(8).fold(0u64, |acc, w| {
                    acc ^ u64::from_le_bytes(w.try_into().unwrap_or([0; 8]))
                })
            })
        });
    }
}

criterion_group!(benches, bench_act, bench_weight_stream);
criterion_main!(benches);

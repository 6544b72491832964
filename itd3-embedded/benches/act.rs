//! `Policy::act` on the host, batch 1, one thread, for both presets and encodings (weights
//! deterministic pseudo-random; the speed does not depend on their values).

use criterion::{criterion_group, criterion_main, Criterion};
use itd3_core::weights::synthetic;
use itd3_core::{Arch, Encoding, ModelSpec, ObsSpec, Preset};
use itd3_embedded::Policy;
use std::hint::black_box;

fn file(model: &ModelSpec, encoding: Encoding) -> &'static [u8] {
    let bytes = synthetic(model, &ObsSpec::DEFAULT, encoding, 1, 0.2).expect("valid model");
    Box::leak(bytes.into_boxed_slice())
}

fn bench_act(c: &mut Criterion) {
    let obs: Vec<f32> = (0..29).map(|i| (i as f32 * 0.37).sin()).collect();
    let mut group = c.benchmark_group("act");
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

criterion_group!(benches, bench_act);
criterion_main!(benches);

//! Throughput of one `step` of the default world (ray casts, collision, reward, observation).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use itd3_train::env::Env;
use itd3_train::world::NavWorld;
use std::hint::black_box;

fn bench_step(c: &mut Criterion) {
    let mut world = NavWorld::default_world();
    let mut obs = vec![0.0; world.obs_dim()];
    let mut seed = 0;
    world.reset(seed, &mut obs);
    let mut k = 0u32;
    let mut group = c.benchmark_group("world");
    group.throughput(Throughput::Elements(1));
    group.bench_function("step", |b| {
        b.iter(|| {
            k = k.wrapping_add(1);
            // a wandering action so episodes end in all three ways
            let action = [0.8, ((k % 17) as f32 / 8.0) - 1.0];
            let step = world.step(black_box(&action), &mut obs);
            if step.done() {
                seed += 1;
                world.reset(seed, &mut obs);
            }
            black_box(step.reward)
        })
    });
    group.finish();
}

criterion_group!(benches, bench_step);
criterion_main!(benches);

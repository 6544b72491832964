//! The GRU cell's forward pass and its backward pass through time, at the shapes a learned
//! memory of the policy would train with: 16 sequences of 32 steps (512 transitions, twice the
//! update's batch of 256), and one step of a batch of 256 (what acting on a batch costs). The
//! cell reads the 64-wide latent and keeps 64 features. Throughput is the FLOP of its matrix
//! products (criterion prints it as elem/s, so the figures read as GFLOP/s).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use faer::Par;
use itd3_train::nn::{Gru, ParamLayout};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const INP: usize = 64;
const HIDDEN: usize = 64;

/// FLOP of the cell's products over `steps × rows` transitions: forward.
fn forward_flops(steps: usize, rows: usize) -> u64 {
    (2 * steps * rows * 3 * HIDDEN * (INP + HIDDEN)) as u64
}

fn gru(c: &mut Criterion) {
    let mut rng = StdRng::seed_from_u64(0);
    let mut layout = ParamLayout::new();
    let cell = Gru::new(&mut layout, INP, HIDDEN);
    let p: Vec<f32> = (0..layout.len())
        .map(|_| rng.random_range(-0.1..0.1))
        .collect();
    let mut g = vec![0.0f32; layout.len()];
    let mut group = c.benchmark_group("gru");
    for (steps, rows) in [(32, 16), (1, 256)] {
        let n = steps * rows;
        let x: Vec<f32> = (0..n * INP).map(|_| rng.random_range(-1.0..1.0)).collect();
        let h0 = vec![0.0f32; rows * HIDDEN];
        let dy: Vec<f32> = (0..n * HIDDEN)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let mut tape = cell.tape(steps, rows);
        let (mut dh, mut dx) = (dy.clone(), vec![0.0f32; n * INP]);
        let shape = format!("{steps}x{rows}");
        group.throughput(Throughput::Elements(forward_flops(steps, rows)));
        group.bench_function(BenchmarkId::new("forward", &shape), |b| {
            b.iter(|| cell.forward(&p, &x, &h0, &mut tape, steps, rows, Par::Seq))
        });
        // backward: the weight and the input products of both layers, twice the forward's
        group.throughput(Throughput::Elements(3 * forward_flops(steps, rows)));
        group.bench_function(BenchmarkId::new("forward_backward", &shape), |b| {
            b.iter(|| {
                cell.forward(&p, &x, &h0, &mut tape, steps, rows, Par::Seq);
                dh.copy_from_slice(&dy);
                cell.backward(
                    &p,
                    Some(&mut g),
                    &x,
                    &h0,
                    &mut tape,
                    &mut dh,
                    Some(&mut dx),
                    None,
                    steps,
                    rows,
                    Par::Seq,
                );
            })
        });
    }
    group.finish();
}

criterion_group!(benches, gru);
criterion_main!(benches);

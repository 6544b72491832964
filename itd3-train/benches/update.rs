//! One TD3 update at batch 256 with the paper's widths (actor 29→256→256→2, critics
//! 31→256→256→1), on one thread and on two. One update is about 0.44 GFLOP of matrix
//! products (forward and backward of the actor and both critics and their targets).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use itd3_train::agent::Agent;
use itd3_train::replay::Batch;
use itd3_train::td3::{Td3, Td3Config};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const OBS: usize = 29;

fn random_batch(rows: usize) -> Batch {
    let mut rng = StdRng::seed_from_u64(0);
    let mut b = Batch::new(rows, OBS, 2);
    for v in [&mut b.obs, &mut b.act, &mut b.rew, &mut b.next_obs] {
        v.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
    }
    b
}

fn bench_td3(c: &mut Criterion) {
    let batch = random_batch(256);
    let mut group = c.benchmark_group("td3_update_paper_b256");
    group.throughput(Throughput::Elements(1));
    group.sample_size(30);
    for (name, threads) in [("1_thread", 1), ("2_threads", 2)] {
        // as the trainer runs: inside a pool of exactly `threads` workers
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        let mut agent = Td3::new(OBS, 2, Td3Config::default(), 0, threads);
        group.bench_function(name, |b| b.iter(|| pool.install(|| agent.update(&batch))));
    }
    group.finish();
}

criterion_group!(benches, bench_td3);
criterion_main!(benches);

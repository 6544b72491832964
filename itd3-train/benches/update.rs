//! One update at batch 256, on one thread and on two, for the three configurations the
//! trainer's speed is judged by: TD3 with the paper's widths, ITD3 with the paper's widths and
//! ITD3 compact; and the compact presets with and without the action search. Throughput is in
//! FLOP of matrix products (criterion prints it as elem/s), so the figures read as GFLOP/s;
//! the `faer_matmul` group measures faer's own f32 product at the shapes the updates use, in
//! the same run, for the fraction of the machine's peak. Each timing loop runs inside its
//! rayon pool, as the trainer's loop does. `mirror_rows` times the mirror images the loop
//! writes into half of every batch before an update (`train --mirror`). `learned_memory`
//! times ITD3 compact's update (with the default command's action search) without a memory
//! and with one of 32 features (`--recurrent-units 32`), on a batch drawn as sequences from
//! episodes of random states, drawing that batch against a uniform one, and one action of
//! the policy (what exploration and every validation step pay).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use itd3_core::Preset;
use itd3_train::rl::agent::{Agent, Policy};
use itd3_train::rl::itd3::{Itd3, Itd3Config};
use itd3_train::rl::replay::{Batch, ReplayBuffer, Transition};
use itd3_train::rl::td3::Td3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const OBS: usize = 29;
const ACT: usize = 2;
const BATCH: usize = 256;

fn random_batch(rows: usize) -> Batch {
    let mut rng = StdRng::seed_from_u64(0);
    let mut b = Batch::new(rows, OBS, ACT);
    for v in [&mut b.obs, &mut b.act, &mut b.rew, &mut b.next_obs] {
        v.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
    }
    b
}

/// FLOP of one dense layer's forward pass over the batch.
fn layer(inp: usize, out: usize) -> f64 {
    2.0 * (BATCH * inp * out) as f64
}

/// Matrix-product FLOP of one update as the code performs it: every forward pass, every
/// trained layer's weight gradient, and input gradients only for the features a gradient flows
/// on to; the delayed actor step at one update in two.
fn update_flops(itd3: bool, h: usize, d: usize) -> f64 {
    let (n, m, l) = (OBS, ACT, layer);
    if !itd3 {
        let actor = l(n, h) + l(h, h) + l(h, m);
        let critic = l(n + m, h) + l(h, h) + l(h, 1);
        // forward, weights, the inputs of every layer but the first
        let fit = 2.0 * critic + l(h, h) + l(h, 1);
        // the actor's forward, weights and inputs; Q₁'s forward and inputs (to [s, a])
        let actor_step = 2.0 * actor + l(h, h) + l(h, m) + 2.0 * critic;
        // target actor and critics, two fits, the delayed actor step
        return actor + 2.0 * critic + 2.0 * fit + 0.5 * actor_step;
    }
    let enc = l(n, h) + l(h, h) + l(h, d);
    let pred = l(d + m, h) + l(h, h) + l(h, d);
    let actor = l(n, h) + l(h + d, h) + l(h, h) + l(h, m);
    let critic = l(n + m, h) + l(h + 2 * d, h) + l(h, h) + l(h, 1);
    // online E(s), E(s'), P(z_s, a); target E_t(s'), π_t, P_t, both Q_t
    let forward = 3.0 * enc + 2.0 * pred + actor + 2.0 * critic;
    // each fit: forward, weights, inputs of Q3, Q2 and Q1's head
    let fit = 2.0 * critic + l(h, 1) + l(h, h) + l(h, h);
    // the latent loss's gradient: P's weights and inputs to z, E's weights and inputs
    let latent = pred + l(h, d) + l(h, h) + l(d, h) + enc + l(h, d) + l(h, h);
    // the MMD: three B×B×d Gram products forward, four backward
    let mmd = 7.0 * 2.0 * (BATCH * BATCH * d) as f64;
    // π, P(z_s, π), Q₁ forward; Q₁'s inputs (Q1's head and z_sa, [s, a]); P's inputs to the
    // action; the actor's weights and inputs
    let actor_step = actor
        + pred
        + critic
        + (l(h, 1) + l(h, h) + l(h + d, h) + l(n + m, h))
        + (l(h, d) + l(h, h) + l(m, h))
        + actor
        + (l(h, m) + l(h, h) + l(h, h));
    forward + 2.0 * fit + latent + mmd + 0.5 * actor_step
}

fn bench_updates(c: &mut Criterion) {
    let batch = random_batch(BATCH);
    for (name, itd3, preset) in [
        ("td3_paper", false, Preset::Paper),
        ("itd3_paper", true, Preset::Paper),
        ("itd3_compact", true, Preset::Compact),
    ] {
        let (h, d) = (preset.hidden(), preset.latent());
        let mut group = c.benchmark_group(format!("update_{name}_b256"));
        group.throughput(Throughput::Elements(update_flops(itd3, h, d) as u64));
        group.sample_size(if h == 256 && itd3 { 10 } else { 30 });
        for threads in [1, 2] {
            let pool = pool(threads);
            let mut cfg = Itd3Config::default();
            cfg.td3.hidden = h;
            cfg.latent = d;
            let mut agent: Box<dyn Agent + Send> = if itd3 {
                Box::new(Itd3::new(OBS, ACT, cfg, 0, threads))
            } else {
                Box::new(Td3::new(OBS, ACT, cfg.td3, 0, threads))
            };
            // the timing loop runs inside the pool, as the trainer's loop does: a pool entry
            // per call would add a thread wake-up to every update
            group.bench_function(BenchmarkId::new("threads", threads), |b| {
                pool.install(|| b.iter(|| agent.update(&batch)))
            });
        }
        group.finish();
    }
}

/// What the action search (`agent.td3.action_search`, 8 candidates) adds to one update of the
/// compact presets, TD3 and ITD3, on one thread: the same update with and without it.
fn bench_action_search(c: &mut Criterion) {
    let batch = random_batch(BATCH);
    let mut group = c.benchmark_group("action_search_compact_b256");
    group.sample_size(30);
    let pool = pool(1);
    for itd3 in [false, true] {
        for candidates in [0, 8] {
            let mut cfg = Itd3Config::default();
            cfg.td3.hidden = Preset::Compact.hidden();
            cfg.latent = Preset::Compact.latent();
            cfg.td3.action_search = candidates;
            let mut agent: Box<dyn Agent + Send> = if itd3 {
                Box::new(Itd3::new(OBS, ACT, cfg, 0, 1))
            } else {
                Box::new(Td3::new(OBS, ACT, cfg.td3, 0, 1))
            };
            let algo = if itd3 { "itd3" } else { "td3" };
            let id = BenchmarkId::new(algo, format!("candidates_{candidates}"));
            group.bench_function(id, |b| pool.install(|| b.iter(|| agent.update(&batch))));
        }
    }
    group.finish();
}

/// Mirroring half of a batch of 256 (the default world's observation, n-step states kept), as
/// the loop does before every update with `train.mirror`; against the compact update above.
fn bench_mirror(c: &mut Criterion) {
    let world = itd3_train::env::world::NavWorld::default_world();
    let mirror = itd3_train::env::Env::mirror(&world).expect("the world has a mirror");
    let mut batch = random_batch(BATCH);
    batch.step_obs = batch.next_obs.clone();
    c.bench_function("mirror_rows_b256", |b| {
        b.iter(|| batch.mirror_rows(BATCH / 2..BATCH, &mirror))
    });
}

/// A replay buffer of episodes of 20 to 499 steps of random states, 50,000 transitions.
fn episodes() -> ReplayBuffer {
    let mut rng = StdRng::seed_from_u64(1);
    let mut rb = ReplayBuffer::new(50_000, OBS, ACT).with_step_states();
    while rb.len() < 50_000 {
        let len = rng.random_range(20..500u32);
        for step in 0..len {
            let mut draw =
                |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0..1.0)).collect() };
            let (obs, act, next) = (draw(OBS), draw(ACT), draw(OBS));
            rb.push(Transition {
                obs: &obs,
                act: &act,
                rew: 0.0,
                next_obs: &next,
                step_obs: &next,
                terminal: step + 1 == len,
                horizon: 8.min(len - step),
                step,
            });
        }
    }
    rb
}

fn bench_learned_memory(c: &mut Criterion) {
    let rb = episodes();
    let mut group = c.benchmark_group("learned_memory_compact_b256");
    group.sample_size(20);
    let pool = pool(1);
    for units in [0, 32] {
        let mut cfg = Itd3Config::default();
        cfg.td3.hidden = Preset::Compact.hidden();
        cfg.latent = Preset::Compact.latent();
        cfg.td3.action_search = 8;
        cfg.td3.batch_size = BATCH;
        cfg.td3.recurrent_units = units;
        let mut agent = Itd3::new(OBS, ACT, cfg, 0, 1);
        let mut batch = Batch::new(BATCH, OBS, ACT);
        let mut rng = StdRng::seed_from_u64(2);
        match agent.sequence_spec(8) {
            Some(spec) => rb.sample_sequences(&mut rng, &mut batch, spec),
            None => rb.sample(&mut rng, &mut batch),
        }
        let id = BenchmarkId::new("update_units", units);
        group.bench_function(id, |b| pool.install(|| b.iter(|| agent.update(&batch))));
        let obs: Vec<f32> = (0..OBS).map(|j| (j as f32 * 0.3).sin()).collect();
        let mut action = [0.0f32; ACT];
        let id = BenchmarkId::new("act_units", units);
        group.bench_function(id, |b| b.iter(|| agent.act(&obs, &mut action)));
        let id = BenchmarkId::new("sample_units", units);
        group.bench_function(id, |b| {
            b.iter(|| match agent.sequence_spec(8) {
                Some(spec) => rb.sample_sequences(&mut rng, &mut batch, spec),
                None => rb.sample(&mut rng, &mut batch),
            })
        });
    }
    group.finish();
}

/// A rayon pool of exactly `threads` workers, as the trainer runs.
fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool")
}

/// `out = a · b` on one thread.
fn product(out: &mut Mat<f32>, a: &Mat<f32>, b: &Mat<f32>, par: Par) {
    matmul(
        out.as_mut(),
        Accum::Replace,
        a.as_ref(),
        b.as_ref(),
        1.0,
        par,
    );
}

/// faer's own product `(m, k) · (k, n)` at the updates' shapes: the whole batch (256 rows)
/// and one of two shards (128 rows) against a 256-wide layer (paper widths) and a 64-wide one
/// (compact), on one thread and on two.
fn bench_faer(c: &mut Criterion) {
    let mut group = c.benchmark_group("faer_matmul");
    for (m, k, n) in [
        (256, 256, 256),
        (128, 256, 256),
        (128, 512, 256),
        (256, 64, 64),
        (128, 64, 64),
    ] {
        let a = Mat::<f32>::from_fn(m, k, |i, j| ((i * 7 + j) % 13) as f32 * 0.1);
        let b = Mat::<f32>::from_fn(k, n, |i, j| ((i + 3 * j) % 11) as f32 * 0.1);
        let mut out = Mat::<f32>::zeros(m, n);
        group.throughput(Throughput::Elements((2 * m * k * n) as u64));
        for threads in [1, 2] {
            let par = if threads == 1 {
                Par::Seq
            } else {
                Par::rayon(threads)
            };
            let pool = pool(threads);
            let id = BenchmarkId::new(format!("{m}x{k}x{n}"), format!("threads_{threads}"));
            group.bench_function(id, |bench| {
                pool.install(|| bench.iter(|| product(&mut out, &a, &b, par)))
            });
        }
        // two single-threaded products side by side: what two shards get
        if m == 128 {
            let pool = pool(2);
            let mut out2 = Mat::<f32>::zeros(m, n);
            group.throughput(Throughput::Elements((4 * m * k * n) as u64));
            let id = BenchmarkId::new(format!("{m}x{k}x{n}"), "two_side_by_side");
            group.bench_function(id, |bench| {
                pool.install(|| {
                    bench.iter(|| {
                        rayon::join(
                            || product(&mut out, &a, &b, Par::Seq),
                            || product(&mut out2, &a, &b, Par::Seq),
                        )
                    })
                })
            });
        }
    }
    group.finish();
}

criterion_group!(
    benches,
    bench_updates,
    bench_action_search,
    bench_mirror,
    bench_faer,
    bench_learned_memory
);
criterion_main!(benches);

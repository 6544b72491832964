use itd3_train::rl::agent::Agent;
use itd3_train::rl::itd3::{Itd3, Itd3Config};
use itd3_train::rl::replay::Batch;
use itd3_train::rl::td3::Td3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

fn batch(seed: u64, rows: usize) -> Batch {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut b = Batch::new(rows, 29, 2);
    for v in [&mut b.obs, &mut b.act, &mut b.rew, &mut b.next_obs] {
        v.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
    }
    for t in b.terminal.iter_mut() {
        *t = if rng.random_range(0.0..1.0) < 0.1 {
            1.0
        } else {
            0.0
        };
    }
    b
}
fn hash(v: &[f32]) -> u64 {
    let mut h = 0xcbf29ce484222325u64;
    for x in v {
        h ^= x.to_bits() as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}
fn main() {
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut cfg = Itd3Config::default();
            cfg.td3.hidden = 64;
            cfg.latent = 64;
            cfg.td3.saturation_penalty = 0.01;
            cfg.intrinsic_max_decay = 0.999;
            let mut a = Td3::new(29, 2, cfg.td3, 5, threads);
            let mut b = Itd3::new(29, 2, cfg, 5, threads);
            let mut sa = Vec::new();
            let mut sb = Vec::new();
            for k in 0..20 {
                let bt = batch(k, 256);
                sa.push(a.update(&bt));
                sb.push(b.update(&bt));
            }
            let ha: Vec<u64> = a
                .snapshot()
                .nets
                .iter()
                .map(|n| hash(&n.params) ^ hash(&n.target).rotate_left(1))
                .collect();
            let hb: Vec<u64> = b
                .snapshot()
                .nets
                .iter()
                .map(|n| hash(&n.params) ^ hash(&n.target).rotate_left(1))
                .collect();
            println!(
                "threads {threads} td3 {ha:x?} itd3 {hb:x?} M {}",
                b.snapshot().intrinsic_max
            );
            println!("  td3 last {:?}", sa.last().unwrap());
            println!("  itd3 last {:?}", sb.last().unwrap());
        });
    }
}

//! TD3 on the default navigation world, a quick learning check:
//! `cargo run -p itd3-train --release --example nav_td3 -- [steps] [hidden] [seed] [world.toml] [threads]`.

use itd3_train::env::world::NavWorld;
use itd3_train::env::Env;
use itd3_train::rl::td3::{Td3, Td3Config};
use itd3_train::rl::train::{LoopState, TrainConfig, Trainer};

fn main() {
    let mut args = std::env::args().skip(1);
    let steps: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(100_000);
    let hidden: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(64);
    let seed: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(0);
    let world = match args.next() {
        Some(p) if p != "-" => NavWorld::new(
            itd3_train::env::world::WorldConfig::from_path(p.as_ref()).expect("world"),
        )
        .expect("world"),
        _ => NavWorld::default_world(),
    };
    let threads: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(2);
    let cfg = TrainConfig {
        total_steps: steps,
        warmup_steps: 5_000,
        eval_every: 10_000,
        eval_episodes: 100,
        seed,
        ..TrainConfig::default()
    };
    let td3 = Td3Config {
        hidden,
        ..Td3Config::default()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    pool.install(|| {
        let agent = Td3::new(world.obs_dim(), 2, td3, seed, threads);
        let obs_spec = *world.obs_spec();
        let mut t = Trainer::new(cfg, agent, world, None, LoopState::default());
        while !t.finished() {
            if let Some(r) = t.step() {
                println!(
                    "step {:>7} ep {:>5} train-succ {:.2} eval succ {:.2} coll {:.2} timeout {:.2} ret {:>7.1} Q {:>6.1} closs {:.3} {:.0}s",
                    r.step, r.episodes, r.train_success, r.eval.success_rate, r.eval.collision_rate, r.eval.timeout_rate,
                    r.eval.mean_return, r.q_mean, r.critic_loss, r.wall_seconds
                );
            }
        }
        let out = std::env::temp_dir().join("nav_td3.itd3");
        let bytes = itd3_train::run::export::weight_file(&t.agent, &obs_spec, itd3_core::Encoding::F32).expect("export");
        std::fs::write(&out, bytes).expect("write");
        println!("wrote {}", out.display());
    });
}

//! TD3 on Pendulum-v1, the known-answer check of the trainer:
//! `cargo run -p itd3-train --release --example pendulum -- [steps] [seed]`.
//! Prints the mean held-out return (10 episodes) every 2,000 steps and the wall time; exits with
//! failure if the final mean return over 100 held-out episodes is below -200 (CI runs it).

use itd3_train::env::pendulum::Pendulum;
use itd3_train::rl::td3::{Td3, Td3Config};
use itd3_train::rl::train::{LoopState, TrainConfig, Trainer};

fn main() -> std::process::ExitCode {
    let mut args = std::env::args().skip(1);
    let steps: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(20_000);
    let seed: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(0);
    let cfg = TrainConfig {
        total_steps: steps,
        warmup_steps: 1_000,
        eval_every: 2_000,
        eval_episodes: 10,
        seed,
        ..TrainConfig::default()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("thread pool");
    pool.install(|| run(cfg, seed))
}

fn run(cfg: TrainConfig, seed: u64) -> std::process::ExitCode {
    let agent = Td3::new(3, 1, Td3Config::default(), seed, 2);
    let mut trainer = Trainer::new(cfg, agent, Pendulum::default(), None, LoopState::default());
    while !trainer.finished() {
        if let Some(row) = trainer.step() {
            println!(
                "step {:>6}  eval return {:>8.1}  critic loss {:>8.3}  Q {:>8.2}  wall {:>6.1}s",
                row.step, row.eval.mean_return, row.critic_loss, row.q_mean, row.wall_seconds
            );
        }
    }
    let final_eval = trainer.evaluate(100, itd3_train::rl::seeds::EpisodeSet::Test(1));
    println!(
        "final: mean return over 100 held-out episodes {:.1}, training wall time {:.1}s",
        final_eval.mean_return,
        trainer.wall_seconds()
    );
    if final_eval.mean_return >= -200.0 {
        std::process::ExitCode::SUCCESS
    } else {
        eprintln!("TD3 did not solve Pendulum (mean return below -200)");
        std::process::ExitCode::FAILURE
    }
}

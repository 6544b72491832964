//! What does a policy do when it stands? Over the held-out test episodes of each world, takes
//! the timeouts `eval --failures` calls standing (under 0.5 m covered in the last 100 steps)
//! and sorts them by the angular actions of those 100 steps: **still** (mean |turn| under
//! 0.2), **back and forth** (turning, but the turns cancel: |mean turn| under half the mean
//! |turn|), or **one way** (turning on the spot):
//! `cargo run -p itd3-train --release --example standing -- policy.itd3 WORLD... [--episodes N]`
//! (a world is a file or `default` / `generated`). Actions are normalised: linear −1 is
//! standing, angular ±1 is the full turn rate.
mod probe;

use itd3_train::env::world::{NavWorld, WorldConfig};
use itd3_train::env::{Env, Outcome};
use itd3_train::report::failures::{timeout_cause, Cause};
use itd3_train::rl::agent::Policy;
use itd3_train::rl::seeds::EpisodeSet;
use itd3_train::run::{world_for_weights, RuntimePolicy};

/// The window `timeout_cause` judges standing by.
const WINDOW: usize = 100;

fn main() {
    let (args, episodes) = probe::args_and_episodes();
    let (path, worlds) = args.split_first().expect("policy.itd3 WORLD...");
    let bytes = std::fs::read(path).expect("read the weight file");
    println!("| world | standing | still | back and forth | one way | mean linear action | mean abs turn |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for name in worlds {
        let world = WorldConfig::from_name_or_path(std::path::Path::new(name)).expect("world");
        let (world, _) = world_for_weights(&world, &bytes).expect("weights for the world");
        let mut env = NavWorld::new(world).expect("world");
        let mut policy = RuntimePolicy::load(&bytes, env.obs_spec()).expect("policy");
        let mut obs = vec![0.0; env.obs_dim()];
        let mut a = [0.0f32; 2];
        let [mut still, mut back_and_forth, mut one_way] = [0usize; 3];
        let (mut linear, mut abs_turn) = (0.0f32, 0.0f32);
        for k in 0..episodes as u64 {
            env.reset(EpisodeSet::Test(0).episode(k), &mut obs);
            let mut path = vec![env.pose().position];
            let mut actions = Vec::new();
            let outcome = loop {
                policy.act(&obs, &mut a);
                actions.push(a);
                let step = env.step(&a, &mut obs);
                path.push(env.pose().position);
                if step.outcome != Outcome::Running {
                    break step.outcome;
                }
            };
            if outcome != Outcome::Timeout || timeout_cause(&path) != Cause::Standing {
                continue;
            }
            let tail = &actions[actions.len().saturating_sub(WINDOW)..];
            let n = tail.len().max(1) as f32;
            let mean_abs = tail.iter().map(|x| x[1].abs()).sum::<f32>() / n;
            let mean = tail.iter().map(|x| x[1]).sum::<f32>() / n;
            linear += tail.iter().map(|x| x[0]).sum::<f32>() / n;
            abs_turn += mean_abs;
            if mean_abs < 0.2 {
                still += 1;
            } else if mean.abs() < 0.5 * mean_abs {
                back_and_forth += 1;
            } else {
                one_way += 1;
            }
        }
        let standing = still + back_and_forth + one_way;
        let pct = |c: usize| format!("{:.1} %", 100.0 * c as f64 / episodes as f64);
        let per = standing.max(1) as f32;
        println!(
            "| {name} | {} | {} | {} | {} | {:.2} | {:.2} |",
            pct(standing),
            pct(still),
            pct(back_and_forth),
            pct(one_way),
            linear / per,
            abs_turn / per
        );
    }
}

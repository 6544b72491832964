//! How closely does one weight file act like another (an int8 file like its f32 one, say)?
//! Over the held-out test episodes of each world, two figures:
//! - the action difference: at every step of A's own episodes, the larger of the two
//!   normalised action components' differences between A and B on A's observation (mean,
//!   median, 99th percentile);
//! - the outcomes: each file drives its own episodes; the episodes A reaches the goal in and
//!   B does not (lost), and the other way round (gained).
//!
//! `cargo run -p itd3-train --release --example agreement -- A.itd3 B.itd3 WORLD... [--episodes N]`
//! (a world is a file or `default` / `generated`). A probe, not a test.
mod probe;

use itd3_train::env::world::{NavWorld, WorldConfig};
use itd3_train::env::{Env, Outcome};
use itd3_train::rl::agent::Policy;
use itd3_train::rl::seeds::EpisodeSet;
use itd3_train::run::{world_for_weights, RuntimePolicy};

/// Whether each episode reached the goal, the file driving.
fn successes(env: &mut NavWorld, policy: &mut RuntimePolicy<'_>, episodes: u64) -> Vec<bool> {
    let mut obs = vec![0.0; env.obs_dim()];
    let mut a = [0.0f32; 2];
    (0..episodes)
        .map(|k| {
            env.reset(EpisodeSet::Test(0).episode(k), &mut obs);
            loop {
                policy.act(&obs, &mut a);
                match env.step(&a, &mut obs).outcome {
                    Outcome::Running => continue,
                    outcome => break outcome == Outcome::Goal,
                }
            }
        })
        .collect()
}

fn main() {
    let (args, episodes) = probe::args_and_episodes();
    let episodes = episodes as u64;
    let [a_path, b_path, worlds @ ..] = &args[..] else {
        panic!("usage: A.itd3 B.itd3 WORLD...");
    };
    let a = std::fs::read(a_path).expect("read file A");
    let b = std::fs::read(b_path).expect("read file B");
    println!(
        "| world | mean action difference | median | 99th percentile | successes lost | gained |"
    );
    println!("|---|---:|---:|---:|---:|---:|");
    for name in worlds {
        let world = WorldConfig::from_name_or_path(std::path::Path::new(name)).expect("world");
        let (world, _) = world_for_weights(&world, &a).expect("file A for the world");
        let mut env = NavWorld::new(world).expect("world");
        let mut pa = RuntimePolicy::load(&a, env.obs_spec()).expect("file A");
        let mut pb = RuntimePolicy::load(&b, env.obs_spec()).expect("file B (same observation)");
        let mut obs = vec![0.0; env.obs_dim()];
        let (mut x, mut y) = ([0.0f32; 2], [0.0f32; 2]);
        let mut diffs = Vec::new();
        // A drives: its outcomes come with the differences
        let sa: Vec<bool> = (0..episodes)
            .map(|k| {
                env.reset(EpisodeSet::Test(0).episode(k), &mut obs);
                loop {
                    pa.act(&obs, &mut x);
                    pb.act(&obs, &mut y);
                    diffs.push((x[0] - y[0]).abs().max((x[1] - y[1]).abs()));
                    match env.step(&x, &mut obs).outcome {
                        Outcome::Running => continue,
                        outcome => break outcome == Outcome::Goal,
                    }
                }
            })
            .collect();
        diffs.sort_by(f32::total_cmp);
        let at = |q: f64| diffs[((diffs.len() - 1) as f64 * q) as usize];
        let mean = diffs.iter().sum::<f32>() / diffs.len() as f32;
        let sb = successes(&mut env, &mut pb, episodes);
        let lost = sa.iter().zip(&sb).filter(|(a, b)| **a && !**b).count();
        let gained = sa.iter().zip(&sb).filter(|(a, b)| !**a && **b).count();
        println!(
            "| {name} | {mean:.4} | {:.4} | {:.4} | {lost} | {gained} |",
            at(0.5),
            at(0.99)
        );
    }
}

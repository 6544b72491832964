//! Draws six episodes of a naive go-to-goal law (no obstacle avoidance) in a world:
//! `cargo run -p itd3-train --example draw_world -- [world.toml] [out.png]`.

use itd3_train::env::world::{NavWorld, WorldConfig};
use itd3_train::env::{Env, Outcome};
use itd3_train::report::render::{draw_episodes, EpisodeTrace};
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let config = match args.next() {
        Some(p) => WorldConfig::from_path(&PathBuf::from(p))?,
        None => WorldConfig::default(),
    };
    let out = PathBuf::from(args.next().unwrap_or_else(|| "world.png".into()));
    let mut world = NavWorld::new(config)?;
    let beams = world.obs_spec().beams;
    let mut obs = vec![0.0; world.obs_dim()];
    let mut traces = Vec::new();
    for seed in 0..6 {
        world.reset(seed, &mut obs);
        let mut trace = EpisodeTrace::begin(&world);
        while trace.outcome == Outcome::Running {
            let (c, s) = (obs[beams + 1], obs[beams + 2]);
            let step = world.step(
                &[2.0 * c.max(0.0) - 1.0, (2.0 * s.atan2(c)).clamp(-1.0, 1.0)],
                &mut obs,
            );
            trace.record(&world);
            trace.outcome = step.outcome;
        }
        traces.push(trace);
    }
    draw_episodes(&traces, &out)?;
    println!("wrote {}", out.display());
    Ok(())
}

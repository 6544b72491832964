//! Why do episodes time out? For a weight file, prints per timed-out episode the final goal
//! distance, the nearest obstacle, and the mean actions over the last 50 steps:
//! `cargo run -p itd3-train --release --example diagnose -- policy.itd3 [episodes]`.
use itd3_train::env::world::NavWorld;
use itd3_train::env::{Env, Outcome};
use itd3_train::rl::agent::Policy;
use itd3_train::run::RuntimePolicy;

fn main() {
    let mut args = std::env::args().skip(1);
    let path = args.next().expect("weight file");
    let episodes: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(50);
    let mut world = NavWorld::default_world();
    let bytes = std::fs::read(path).expect("read");
    let mut policy = RuntimePolicy::load(&bytes, world.obs_spec()).expect("load");
    let mut obs = vec![0.0; world.obs_dim()];
    let mut a = [0.0f32; 2];
    for k in 0..episodes {
        world.reset(itd3_train::rl::seeds::eval_episode(0, k), &mut obs);
        let mut recent: Vec<[f32; 2]> = Vec::new();
        let outcome = loop {
            policy.act(&obs, &mut a);
            recent.push(a);
            let s = world.step(&a, &mut obs);
            if s.outcome != Outcome::Running {
                break s.outcome;
            }
        };
        if outcome == Outcome::Timeout {
            let tail = &recent[recent.len() - 50..];
            let mv: f32 = tail.iter().map(|x| x[0]).sum::<f32>() / 50.0;
            let mw: f32 = tail.iter().map(|x| x[1]).sum::<f32>() / 50.0;
            let d = (world.goal() - world.pose().position).norm();
            let b = world.obs_spec().beams;
            let bearing = obs[b + 2].atan2(obs[b + 1]).to_degrees();
            let near = world.ranges().iter().cloned().fold(f32::INFINITY, f32::min);
            println!("episode {k}: goal distance {d:.2} m at bearing {bearing:.0}°, nearest obstacle {near:.2} m, last-50 mean action v {mv:.2} w {mw:.2}");
        }
    }
}

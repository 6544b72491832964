//! How much of what fails is a policy standing still? Evaluates a weight file on the held-out
//! test episodes of each world three ways: as `eval` does; with a turn forced whenever the
//! policy stands (under 0.05 m/s and turning at under half its rate: turn left at full rate);
//! and with Gaussian noise of σ = 0.1 on both actions (seeded), as in training:
//! `cargo run -p itd3-train --release --example unstick -- policy.itd3 WORLD... [--episodes N]`
//! (a world is a file or `default` / `generated`). A probe, not a controller: the policy is
//! what ships.
mod probe;

use itd3_train::env::world::{NavWorld, WorldConfig};
use itd3_train::rl::agent::Policy;
use itd3_train::rl::eval::evaluate;
use itd3_train::rl::seeds::EpisodeSet;
use itd3_train::run::{world_for_weights, RuntimePolicy};
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

/// What is done to the policy's action.
#[derive(Clone, Copy, Debug)]
enum Probe {
    AsIs,
    TurnWhenStanding,
    Noise,
}

struct Probed<'a> {
    policy: RuntimePolicy<'a>,
    probe: Probe,
    rng: StdRng,
}

impl Policy for Probed<'_> {
    fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        self.policy.act(obs, action);
        match self.probe {
            Probe::AsIs => {}
            // forward-only bounds: a normalised linear action under −0.9 is under 0.05 m/s
            Probe::TurnWhenStanding => {
                if action[0] < -0.9 && action[1].abs() < 0.5 {
                    action[1] = 1.0;
                }
            }
            Probe::Noise => {
                for a in action.iter_mut().take(2) {
                    let n: f32 = StandardNormal.sample(&mut self.rng);
                    *a = (*a + 0.1 * n).clamp(-1.0, 1.0);
                }
            }
        }
    }
}

fn main() {
    let (args, episodes) = probe::args_and_episodes();
    let (path, worlds) = args.split_first().expect("policy.itd3 WORLD...");
    let bytes = std::fs::read(path).expect("read the weight file");
    println!("| world | as is | turn when standing | action noise 0.1 |");
    println!("|---|---|---|---|");
    for name in worlds {
        let world = WorldConfig::from_name_or_path(std::path::Path::new(name)).expect("world");
        let (world, _) = world_for_weights(&world, &bytes).expect("weights for the world");
        let cells: Vec<String> = [Probe::AsIs, Probe::TurnWhenStanding, Probe::Noise]
            .into_iter()
            .map(|probe| {
                let mut env = NavWorld::new(world.clone()).expect("world");
                let policy = RuntimePolicy::load(&bytes, env.obs_spec()).expect("policy");
                let mut p = Probed {
                    policy,
                    probe,
                    rng: StdRng::seed_from_u64(1),
                };
                let r = evaluate(
                    &mut p,
                    &mut env,
                    episodes,
                    EpisodeSet::Test(0),
                    |_, _, _| {},
                );
                format!(
                    "{:.1} / {:.1} / {:.1}",
                    100.0 * r.success_rate,
                    100.0 * r.collision_rate,
                    100.0 * r.timeout_rate
                )
            })
            .collect();
        println!("| {name} | {} |", cells.join(" | "));
    }
}

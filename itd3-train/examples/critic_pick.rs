//! Whose failure is it, the actor's or the critics'? Evaluates a TD3 run's last agent (its
//! checkpoint's: the kept policy is a weight file, without critics) on the held-out test
//! episodes of each world twice: as its actor acts; and acting by its own
//! critics, picking at every step the action of highest `min(Q₁, Q₂)` among the actor's, 31
//! around it (σ = 0.3) and 32 drawn uniformly (seeded). If the critics' pick succeeds where the
//! actor fails, the actor is stuck in a local optimum of a critic that knows the way; if not,
//! the critics do not know it either.
//! `cargo run -p itd3-train --release --example critic_pick -- RUN_DIR WORLD... [--episodes N]`
//! (a world is a file or `default` / `generated`; the run directory must hold its
//! `checkpoint.bin`). A probe, not a controller: the runtime has no critics.
mod probe;

use faer::Par;
use itd3_train::env::world::{NavWorld, WorldConfig};
use itd3_train::nn::MlpTape;
use itd3_train::rl::agent::Policy;
use itd3_train::rl::eval::evaluate;
use itd3_train::rl::seeds::EpisodeSet;
use itd3_train::rl::td3::Td3;
use itd3_train::run::{read_checkpoint, AnyAgent, RunDir};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// Candidates scored per step.
const CANDIDATES: usize = 64;

struct CriticPick<'a> {
    agent: &'a mut Td3,
    pick: bool,
    rng: StdRng,
    input: Vec<f32>,
    tapes: [MlpTape<f32>; 2],
}

impl Policy for CriticPick<'_> {
    fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        self.agent.act(obs, action);
        if !self.pick {
            return;
        }
        let n = obs.len();
        // column-major (K, n + 2): feature j of every candidate is one contiguous run
        let k_all = CANDIDATES;
        let around = Normal::new(0.0f32, 0.3).expect("σ > 0");
        for k in 0..k_all {
            let a = if k == 0 {
                [action[0], action[1]]
            } else if k < k_all / 2 {
                [
                    (action[0] + around.sample(&mut self.rng)).clamp(-1.0, 1.0),
                    (action[1] + around.sample(&mut self.rng)).clamp(-1.0, 1.0),
                ]
            } else {
                [
                    self.rng.random_range(-1.0..=1.0),
                    self.rng.random_range(-1.0..=1.0),
                ]
            };
            for (j, &o) in obs.iter().enumerate() {
                self.input[j * k_all + k] = o;
            }
            self.input[n * k_all + k] = a[0];
            self.input[(n + 1) * k_all + k] = a[1];
        }
        let net = self.agent.critic_net().clone();
        for (tape, critic) in self.tapes.iter_mut().zip(&self.agent.critics) {
            net.forward(&critic.params, &self.input, tape, Par::Seq);
        }
        let (q1, q2) = (self.tapes[0].output(), self.tapes[1].output());
        let best = (0..CANDIDATES)
            .max_by(|&i, &j| q1[i].min(q2[i]).total_cmp(&q1[j].min(q2[j])))
            .unwrap_or(0);
        action[0] = self.input[n * k_all + best];
        action[1] = self.input[(n + 1) * k_all + best];
    }
}

fn main() {
    let (args, episodes) = probe::args_and_episodes();
    let (run, worlds) = args.split_first().expect("RUN_DIR WORLD...");
    let ck = read_checkpoint(&RunDir(run.into()).checkpoint()).expect("checkpoint");
    println!("the run's agent at step {}", ck.state.step);
    println!("| world | actor | critics' pick of {CANDIDATES} |");
    println!("|---|---|---|");
    for name in worlds {
        let world = WorldConfig::from_name_or_path(std::path::Path::new(name)).expect("world");
        let cells: Vec<String> = [false, true]
            .into_iter()
            .map(|pick| {
                let mut env = NavWorld::new(world.clone()).expect("world");
                let obs_dim = env.obs_spec().obs_dim();
                let mut any = AnyAgent::new(&ck.config, obs_dim);
                any.restore(ck.agent.clone()).expect("restore");
                let AnyAgent::Td3(agent) = &mut any else {
                    panic!("a TD3 run");
                };
                let net = agent.critic_net().clone();
                let tapes = [
                    MlpTape::new(&net, CANDIDATES),
                    MlpTape::new(&net, CANDIDATES),
                ];
                let mut p = CriticPick {
                    agent,
                    pick,
                    rng: StdRng::seed_from_u64(1),
                    input: vec![0.0; CANDIDATES * (obs_dim + 2)],
                    tapes,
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

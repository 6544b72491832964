//! TD3 (Fujimoto, van Hoof, Meger 2018), exactly as docs/design.md §3: clipped double-Q, target
//! policy smoothing, delayed policy and target updates. The update itself is the shared
//! [`ActorCritic`] core; this module gives it TD3's networks, plain MLPs on `s` and `[s, a]`.

use faer::Par;
use rand::rngs::StdRng;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::nn::{Mlp, MlpTape, OutputActivation, ParamLayout};
use crate::rl::core::{ActorCritic, InitialParams, Networks, Weights};
use crate::rl::memory::Memory;
use crate::rl::replay::Batch;
use crate::rl::seeds::Stream;

/// TD3's hyper-parameters (defaults: docs/design.md §3).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Td3Config {
    /// Width of both hidden layers of actor and critics.
    pub hidden: usize,
    /// Discount γ.
    pub gamma: f32,
    /// Polyak factor τ of the target updates.
    pub tau: f32,
    /// Standard deviation of the target policy noise.
    pub policy_noise: f32,
    /// Clip of the target policy noise.
    pub noise_clip: f32,
    /// Critic updates per actor (and target) update.
    pub policy_delay: usize,
    /// Adam learning rate of the actor.
    pub actor_lr: f32,
    /// Adam learning rate of the critics.
    pub critic_lr: f32,
    /// Minibatch size.
    pub batch_size: usize,
    /// Weight `c` of the saturation penalty `c · mean u²` on the actor's pre-tanh outputs `u`,
    /// added to the actor loss (0: plain TD3). It keeps the actor out of tanh's flat tails,
    /// where the critic's gradient cannot reach it: a navigation policy saturated at "stop"
    /// otherwise never starts again.
    #[serde(default)]
    pub saturation_penalty: f32,
    /// Updates between refreshes of the value clipping's range (TD7's value clipping,
    /// [`crate::rl::core::ValueRange`]); 0: no clipping, as in the paper's TD3.
    #[serde(default)]
    pub value_clip_every: usize,
    /// Gives the critics (never the actor) the environment's privileged features after the
    /// observation (an asymmetric actor-critic; docs/design.md §3). Off: the paper's critics.
    #[serde(default)]
    pub privileged_critic: bool,
    /// Rate of the policy average (ours; docs/design.md §3): every actor update, an average of
    /// the deployed networks' parameters moves towards them by this fraction, and validation
    /// and the exported policy use the average, exploration and learning the online
    /// parameters. 0, the default: no average, the paper's deployed actor.
    #[serde(default)]
    pub policy_average: f32,
    /// Candidate actions of the action search (ours; docs/design.md §3): at every actor
    /// update each row's `π(s)` is compared by `min(Q₁, Q₂)` with this many others (half
    /// drawn around it, σ = [`SEARCH_SIGMA`], half uniform over the action box), and the actor
    /// is also pulled towards the best of them where it beats `π(s)`. 0, the default: the
    /// paper's actor loss.
    #[serde(default)]
    pub action_search: usize,
    /// Weight `w` of the action search's pull `w · mean|Q₁| · mean ‖π(s) − a*‖²` (scaled by
    /// the batch's mean |Q₁(s, π(s))| so that it does not depend on the reward's scale).
    #[serde(default = "default_search_weight")]
    pub search_weight: f32,
    /// State features of a learned memory (ours; docs/design.md §3): a GRU cell reads every
    /// observation of the episode, and the actor and the critics read its state after the
    /// observation; the actor's loss trains it through time ([`crate::rl::memory`]). 0, the
    /// default: no memory, the paper's memoryless actor.
    #[serde(default)]
    pub recurrent_units: usize,
    /// Steps of the episode before a block of rows that the memory's window starts with
    /// (fewer near the episode's start): how far back training sees.
    #[serde(default = "default_recurrent_burn_in")]
    pub recurrent_burn_in: usize,
    /// Consecutive rows of one episode that share a window of the memory, at most.
    #[serde(default = "default_recurrent_block")]
    pub recurrent_block: usize,
}

/// The default of [`Td3Config::recurrent_burn_in`] (and of `train --recurrent-burn-in`).
pub const DEFAULT_RECURRENT_BURN_IN: usize = 64;
/// The default of [`Td3Config::recurrent_block`] (and of `train --recurrent-block`).
pub const DEFAULT_RECURRENT_BLOCK: usize = 16;

fn default_recurrent_burn_in() -> usize {
    DEFAULT_RECURRENT_BURN_IN
}

fn default_recurrent_block() -> usize {
    DEFAULT_RECURRENT_BLOCK
}

/// Spread of the action search's candidates drawn around `π(s)`.
pub const SEARCH_SIGMA: f32 = 0.3;

fn default_search_weight() -> f32 {
    1.0
}

impl Default for Td3Config {
    fn default() -> Self {
        Self {
            hidden: 256,
            gamma: 0.99,
            tau: 0.005,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_delay: 2,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            batch_size: 256,
            saturation_penalty: 0.0,
            value_clip_every: 0,
            privileged_critic: false,
            policy_average: 0.0,
            action_search: 0,
            search_weight: default_search_weight(),
            recurrent_units: 0,
            recurrent_burn_in: default_recurrent_burn_in(),
            recurrent_block: default_recurrent_block(),
        }
    }
}

/// Copies `s: (B, n)` and `a: (B, m)` into `sa: (B, n + m)`: the critic's input `[s, a]`.
fn concat_columns(sa: &mut [f32], s: &[f32], a: &[f32]) {
    let (left, right) = sa.split_at_mut(s.len());
    left.copy_from_slice(s);
    right[..a.len()].copy_from_slice(a);
}

/// TD3's networks: the actor `s → h → h → m` (tanh) and two critics `[s, a] → h → h → 1`,
/// where the critics' `s` may carry privileged columns after the actor's.
pub struct PlainNets {
    /// The actor's shape.
    pub actor: Mlp,
    /// Each critic's shape.
    pub critic: Mlp,
    /// Width of a stored state: the observation, then any privileged columns. The actor is
    /// handed whole states and reads only the observation: a layer views the first
    /// `rows × inp` floats of its input ([`crate::nn::view`]), and in a column-major batch
    /// those are the first `inp` columns.
    pub state: usize,
}

/// One shard's activations for [`PlainNets`].
pub struct PlainTapes {
    actor: MlpTape<f32>,
    critics: [MlpTape<f32>; 2],
    /// Critic input `[s, a]`: `(b, n + m)`, and its gradient.
    sa: Vec<f32>,
    dsa: Vec<f32>,
}

impl Networks for PlainNets {
    type Tapes = PlainTapes;
    type Whole = ();

    fn tapes(&self, rows: usize) -> PlainTapes {
        let width = rows * self.critic.in_dim();
        PlainTapes {
            actor: MlpTape::new(&self.actor, rows),
            critics: [
                MlpTape::new(&self.critic, rows),
                MlpTape::new(&self.critic, rows),
            ],
            sa: vec![0.0; width],
            dsa: vec![0.0; width],
        }
    }

    fn whole(&self, _rows: usize) {}

    fn obs_dim(&self) -> usize {
        self.state
    }

    fn act_dim(&self) -> usize {
        self.actor.out_dim()
    }

    fn latents(&self, _: &Weights<'_>, _: &Batch, _: &mut PlainTapes, _: &mut [f32]) {}

    fn target_action(
        &self,
        w: &Weights<'_>,
        next_obs: &[f32],
        t: &mut PlainTapes,
        out: &mut [f32],
    ) {
        self.actor
            .forward(w.actor, next_obs, &mut t.actor, Par::Seq);
        out.copy_from_slice(t.actor.output());
    }

    fn target_values(
        &self,
        w: &Weights<'_>,
        next_obs: &[f32],
        next_action: &[f32],
        t: &mut PlainTapes,
        q: [&mut [f32]; 2],
    ) {
        concat_columns(&mut t.sa, next_obs, next_action);
        for ((critic, tape), q) in w.critics.iter().zip(&mut t.critics).zip(q) {
            self.critic.forward(critic, &t.sa, tape, Par::Seq);
            q.copy_from_slice(tape.output());
        }
    }

    fn latent_loss(&self, _: &mut [&mut PlainTapes], _: &mut (), _: usize, _: Par) -> Option<f32> {
        None
    }

    fn critic_value(
        &self,
        critic: &[f32],
        i: usize,
        rows: &Batch,
        t: &mut PlainTapes,
        q: &mut [f32],
    ) {
        concat_columns(&mut t.sa, &rows.obs, &rows.act);
        self.critic
            .forward(critic, &t.sa, &mut t.critics[i], Par::Seq);
        q.copy_from_slice(t.critics[i].output());
    }

    fn critic_gradient(
        &self,
        critic: &[f32],
        i: usize,
        t: &mut PlainTapes,
        dq: &[f32],
        g: &mut [f32],
    ) {
        let tape = &mut t.critics[i];
        self.critic
            .backward(critic, Some(g), &t.sa, tape, dq, None, Par::Seq);
    }

    fn latent_gradient(&self, _: &[f32], _: &Batch, _: &mut PlainTapes, _: &mut [f32]) {}

    fn policy_value(&self, w: &Weights<'_>, obs: &[f32], t: &mut PlainTapes, q: &mut [f32]) {
        self.actor.forward(w.actor, obs, &mut t.actor, Par::Seq);
        concat_columns(&mut t.sa, obs, t.actor.output());
        let tape = &mut t.critics[0];
        self.critic.forward(w.critics[0], &t.sa, tape, Par::Seq);
        q.copy_from_slice(tape.output());
    }

    fn policy_action<'t>(&self, t: &'t PlainTapes) -> &'t [f32] {
        t.actor.output()
    }

    fn probe_value(
        &self,
        w: &Weights<'_>,
        obs: &[f32],
        action: &[f32],
        t: &mut PlainTapes,
        q: &mut [f32],
    ) {
        // the second critic's tape and the input gradient's buffer are free after step 6
        concat_columns(&mut t.dsa, obs, action);
        let tape = &mut t.critics[1];
        self.critic.forward(w.critics[0], &t.dsa, tape, Par::Seq);
        q.copy_from_slice(tape.output());
        self.critic.forward(w.critics[1], &t.dsa, tape, Par::Seq);
        for (q, &q2) in q.iter_mut().zip(tape.output()) {
            *q = q.min(q2);
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn policy_gradient(
        &self,
        w: &Weights<'_>,
        obs: &[f32],
        t: &mut PlainTapes,
        dq: &[f32],
        pull: Option<&[f32]>,
        c: f32,
        g: &mut [f32],
        ds: Option<&mut [f32]>,
    ) {
        t.dsa.fill(0.0);
        let tape = &mut t.critics[0];
        self.critic.backward(
            w.critics[0],
            None,
            &t.sa,
            tape,
            dq,
            Some(&mut t.dsa),
            Par::Seq,
        );
        // ∂Q/∂a is the action block of ∂Q/∂[s, a]
        let da = &mut t.dsa[obs.len()..];
        if let Some(pull) = pull {
            for (d, &p) in da.iter_mut().zip(pull) {
                *d += p;
            }
        }
        let da = &*da;
        self.actor
            .backward_with_penalty(w.actor, Some(g), obs, &mut t.actor, da, c, ds, Par::Seq);
    }

    fn act(&self, w: &Weights<'_>, obs: &[f32], t: &mut PlainTapes, action: &mut [f32]) {
        self.actor.forward(w.actor, obs, &mut t.actor, Par::Seq);
        action.copy_from_slice(t.actor.output());
    }
}

/// The TD3 learner.
pub type Td3 = ActorCritic<PlainNets>;

impl Td3 {
    /// A freshly initialised learner; `seed` fixes initial weights and target noise; the batch
    /// is split across `threads` shards.
    pub fn new(obs_dim: usize, act_dim: usize, cfg: Td3Config, seed: u64, threads: usize) -> Self {
        Self::with_privileged(obs_dim, 0, act_dim, cfg, seed, threads)
    }

    /// [`Td3::new`] whose critics also read `privileged` columns stored after each
    /// observation's `obs_dim` (the actor never does).
    pub fn with_privileged(
        obs_dim: usize,
        privileged: usize,
        act_dim: usize,
        cfg: Td3Config,
        seed: u64,
        threads: usize,
    ) -> Self {
        let mut rng = StdRng::seed_from_u64(crate::rl::seeds::stream(seed, Stream::Init, 0));
        let h = cfg.hidden;
        // the actor's state: the observation and any memory (docs/design.md §3)
        let state = obs_dim + cfg.recurrent_units;
        let mut actor_layout = ParamLayout::new();
        let actor = Mlp::new(
            &mut actor_layout,
            &[state, h, h, act_dim],
            OutputActivation::Tanh,
        );
        let mut critic_layout = ParamLayout::new();
        let critic = Mlp::new(
            &mut critic_layout,
            &[state + privileged + act_dim, h, h, 1],
            OutputActivation::Identity,
        );
        let mut init = |net: &Mlp, n: usize| {
            let mut p = vec![0.0f32; n];
            net.init(&mut p, &mut rng);
            p
        };
        let init = InitialParams {
            memory: None,
            latent: None,
            actor: init(&actor, actor_layout.len()),
            critics: [
                init(&critic, critic_layout.len()),
                init(&critic, critic_layout.len()),
            ],
        };
        let nets = PlainNets {
            actor,
            critic,
            state: state + privileged,
        };
        let memory = (cfg.recurrent_units > 0).then(|| {
            let cell = Memory::new(obs_dim, privileged, cfg.recurrent_units, cfg.batch_size);
            let p = cell.init(&mut rng);
            (cell, p)
        });
        ActorCritic::from_parts(
            nets,
            InitialParams { memory, ..init },
            cfg,
            None,
            seed,
            threads,
        )
    }

    /// The configuration.
    pub fn config(&self) -> &Td3Config {
        self.td3_config()
    }

    /// The actor's network shape.
    pub fn actor_net(&self) -> &Mlp {
        &self.nets.actor
    }

    /// The critics' network shape.
    pub fn critic_net(&self) -> &Mlp {
        &self.nets.critic
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::{assert_gradients_close, numeric_gradient};
    use crate::rl::agent::{Agent, Policy};

    #[test]
    fn restore_refuses_a_second_critic_or_optimiser_of_another_size() {
        let cfg = |hidden| Td3Config {
            hidden,
            batch_size: 8,
            ..Td3Config::default()
        };
        let mut agent = Td3::new(5, 2, cfg(16), 1, 1);
        let other = Td3::new(5, 2, cfg(32), 1, 1).snapshot();
        let mut state = agent.snapshot();
        state.nets[2] = other.nets[2].clone();
        let e = agent.restore(state).unwrap_err();
        assert!(e.contains("parameters"), "{e}");
        let mut state = agent.snapshot();
        state.nets[1].adam = crate::nn::adam::Adam::new(3, 3e-4);
        let e = agent.restore(state).unwrap_err();
        assert!(e.contains("Adam first moments"), "{e}");
        let mut state = agent.snapshot();
        state.nets[0].target.pop();
        assert!(agent.restore(state).unwrap_err().contains("target"));
        assert!(agent.restore(agent.snapshot()).is_ok());
    }

    /// The actor's gradient through the critic: analytic vs finite differences of
    /// `−mean Q₁(s, π(s)) + c Σ atanh(π(s))²` in the actor's parameters, in f64.
    #[test]
    fn actor_gradient_through_the_critic() {
        let (n, m, h, b) = (4, 2, 8, 3);
        let mut rng = StdRng::seed_from_u64(5);
        let mut la = ParamLayout::new();
        let actor = Mlp::new(&mut la, &[n, h, h, m], OutputActivation::Tanh);
        let mut lc = ParamLayout::new();
        let critic = Mlp::new(&mut lc, &[n + m, h, h, 1], OutputActivation::Identity);
        let mut pa = vec![0.0f64; la.len()];
        actor.init(&mut pa, &mut rng);
        let mut pc = vec![0.0f64; lc.len()];
        critic.init(&mut pc, &mut rng);
        let s = crate::nn::gradcheck::random_vec(&mut rng, b * n);
        let c = 0.05;
        let loss = |pa: &[f64]| {
            let mut at = MlpTape::new(&actor, b);
            actor.forward(pa, &s, &mut at, Par::Seq);
            let mut sa = vec![0.0; b * (n + m)];
            sa[..b * n].copy_from_slice(&s);
            sa[b * n..].copy_from_slice(at.output());
            let mut ct = MlpTape::new(&critic, b);
            critic.forward(&pc, &sa, &mut ct, Par::Seq);
            let penalty: f64 = at.output().iter().map(|a| a.atanh().powi(2)).sum();
            -ct.output().iter().sum::<f64>() / b as f64 + c * penalty
        };
        let mut at = MlpTape::new(&actor, b);
        actor.forward(&pa, &s, &mut at, Par::Seq);
        let mut sa = vec![0.0; b * (n + m)];
        sa[..b * n].copy_from_slice(&s);
        sa[b * n..].copy_from_slice(at.output());
        let mut ct = MlpTape::new(&critic, b);
        critic.forward(&pc, &sa, &mut ct, Par::Seq);
        let mut dsa = vec![0.0; sa.len()];
        critic.backward(
            &pc,
            None,
            &sa,
            &mut ct,
            &vec![-1.0 / b as f64; b],
            Some(&mut dsa),
            Par::Seq,
        );
        let mut g = vec![0.0; pa.len()];
        actor.backward_with_penalty(
            &pa,
            Some(&mut g),
            &s,
            &mut at,
            &dsa[b * n..],
            c,
            None,
            Par::Seq,
        );
        assert_gradients_close("actor through critic", &g, &numeric_gradient(&pa, loss));
    }

    fn filled_batch(b: usize, n: usize, m: usize, seed: u64) -> Batch {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut batch = Batch::new(b, n, m);
        let mut fill = |v: &mut Vec<f32>| {
            for x in v.iter_mut() {
                *x = rand::Rng::random_range(&mut rng, -1.0..1.0);
            }
        };
        fill(&mut batch.obs);
        fill(&mut batch.act);
        fill(&mut batch.rew);
        fill(&mut batch.next_obs);
        for (i, t) in batch.terminal.iter_mut().enumerate() {
            *t = if i % 5 == 0 { 1.0 } else { 0.0 };
        }
        batch
    }

    #[test]
    fn same_seed_gives_bit_identical_weights() {
        let cfg = Td3Config {
            hidden: 32,
            batch_size: 16,
            ..Td3Config::default()
        };
        let run = || {
            let mut agent = Td3::new(5, 2, cfg, 11, 1);
            for k in 0..10 {
                agent.update(&filled_batch(16, 5, 2, k));
            }
            (agent.actor.params.clone(), agent.critics[1].target.clone())
        };
        assert_eq!(run(), run());
        let other = Td3::new(5, 2, cfg, 12, 1);
        assert_ne!(other.actor.params, run().0);
    }

    #[test]
    fn sharded_update_equals_the_whole_batch_update() {
        let cfg = Td3Config {
            hidden: 32,
            batch_size: 33,
            ..Td3Config::default()
        };
        let run = |threads| {
            let mut agent = Td3::new(5, 2, cfg, 4, threads);
            let mut stats = Vec::new();
            for k in 0..6 {
                stats.push(agent.update(&filled_batch(33, 5, 2, k)));
            }
            (agent, stats)
        };
        let (one, s1) = run(1);
        let (three, s3) = run(3);
        for (a, b) in one.actor.params.iter().zip(&three.actor.params) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        for (a, b) in one.critics[1].params.iter().zip(&three.critics[1].params) {
            assert!((a - b).abs() < 1e-5);
        }
        for (k, (a, b)) in s1.iter().zip(&s3).enumerate() {
            assert!((a.critic_loss - b.critic_loss).abs() < 1e-4 * a.critic_loss.abs().max(1.0));
            // the first update sees identical weights, so the max is the same value; later
            // ones see weights that differ in summation order only
            if k == 0 {
                assert_eq!(a.q_max, b.q_max);
            } else {
                assert!((a.q_max - b.q_max).abs() < 1e-5 * a.q_max.abs().max(1.0));
            }
        }
        assert_ne!(
            one.actor.params,
            Td3::new(5, 2, cfg, 4, 1).actor.params,
            "training moved the actor"
        );
    }

    /// The action search only adds its pull: with weight 0 an update is the one without it,
    /// bit for bit (its draws come from their own stream); with weight 1 the actor moves
    /// differently; the update is the same on any number of shards.
    #[test]
    fn an_action_search_of_weight_zero_is_plain_td3_and_any_other_pulls_the_actor() {
        let cfg = |action_search, search_weight| Td3Config {
            hidden: 32,
            batch_size: 24,
            action_search,
            search_weight,
            ..Td3Config::default()
        };
        let run = |cfg: Td3Config, threads| {
            let mut agent = Td3::new(5, 2, cfg, 8, threads);
            for k in 0..6 {
                agent.update(&filled_batch(24, 5, 2, k));
            }
            (agent.actor.params.clone(), agent.critics[1].params.clone())
        };
        let plain = run(cfg(0, 1.0), 1);
        assert_eq!(run(cfg(16, 0.0), 1), plain);
        let pulled = run(cfg(16, 1.0), 1);
        assert_ne!(pulled.0, plain.0);
        let sharded = run(cfg(16, 1.0), 3);
        for (a, b) in pulled.0.iter().zip(&sharded.0) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn policy_delay_and_targets() {
        let cfg = Td3Config {
            hidden: 16,
            batch_size: 8,
            ..Td3Config::default()
        };
        let mut agent = Td3::new(3, 2, cfg, 1, 1);
        let actor0 = agent.actor.params.clone();
        let target0 = agent.critics[0].target.clone();
        let s1 = agent.update(&filled_batch(8, 3, 2, 0));
        assert!(s1.actor_loss.is_none());
        assert_eq!(agent.actor.params, actor0, "actor waits for the delay");
        assert_eq!(
            agent.critics[0].target, target0,
            "targets wait for the delay"
        );
        let s2 = agent.update(&filled_batch(8, 3, 2, 1));
        assert!(s2.actor_loss.is_some());
        assert_ne!(agent.actor.params, actor0);
        assert_ne!(agent.critics[0].target, target0);
    }

    /// A target critic that extrapolates to 10⁶ cannot reach the TD target once value clipping
    /// is on: before the first refresh the bootstrap is clipped to `[0, 0]` (so `y = r`), then
    /// to the extremes of the targets seen, which grow only as the rewards allow. Without
    /// clipping the 10⁶ goes straight into `y`. The range is training state: a snapshot
    /// carries it.
    #[test]
    fn value_clipping_keeps_an_extrapolating_critic_out_of_its_targets() {
        let batch = filled_batch(8, 3, 2, 3);
        let mean_r = batch.rew.iter().sum::<f32>() / 8.0;
        let cfg = |every| Td3Config {
            hidden: 8,
            batch_size: 8,
            value_clip_every: every,
            ..Td3Config::default()
        };
        let run = |every| {
            let mut agent = Td3::new(3, 2, cfg(every), 1, 1);
            for c in &mut agent.critics {
                *c.target.last_mut().expect("a bias") = 1e6;
            }
            let first = agent.update(&batch).target_q_mean;
            let second = agent.update(&batch).target_q_mean;
            (first, second, agent)
        };
        let (first, second, agent) = run(1);
        assert!(
            (first - mean_r).abs() < 1e-5,
            "{first} vs mean reward {mean_r}"
        );
        // |r| < 1, so after two updates every target lies within ±(1 + γ)
        assert!(second.abs() < 2.0, "{second}");
        let range = agent.value_range;
        assert!(
            range.lo >= -2.0 && range.hi <= 2.0 && range.lo < range.hi,
            "{range:?}"
        );
        let mut resumed = Td3::new(3, 2, cfg(1), 1, 1);
        resumed.restore(agent.snapshot()).expect("same shapes");
        assert_eq!(resumed.value_range, range);

        let (unclipped, _, _) = run(0);
        assert!(unclipped > 1e5, "{unclipped}");
    }

    /// A reward that is a function of a privileged column alone: critics that read it learn
    /// it, critics without it cannot; the actor's action never depends on it.
    #[test]
    fn privileged_columns_reach_the_critics_and_never_the_actor() {
        let cfg = Td3Config {
            hidden: 32,
            batch_size: 64,
            gamma: 0.0,
            critic_lr: 1e-3,
            ..Td3Config::default()
        };
        let (b, n, m) = (64, 3, 2);
        let final_loss = |privileged: usize| {
            let mut agent = Td3::with_privileged(n, privileged, m, cfg, 2, 1);
            assert_eq!(agent.critic_net().in_dim(), n + privileged + m);
            assert_eq!(agent.actor_net().in_dim(), n);
            let mut losses = Vec::new();
            for k in 0..600 {
                // a fresh batch each time: nothing to memorise
                let mut batch = filled_batch(b, n + privileged, m, k);
                let hidden = filled_batch(b, 1, m, 1000 + k).obs;
                let column = if privileged > 0 {
                    &batch.obs[n * b..(n + 1) * b]
                } else {
                    &hidden[..]
                };
                batch.rew = column.to_vec();
                batch.terminal.fill(1.0);
                losses.push(agent.update(&batch).critic_loss);
            }
            let state = |tail: f32| [0.3, -0.2, 0.5, tail];
            let (mut a0, mut a1) = ([0.0; 2], [0.0; 2]);
            agent.act(&state(-0.9)[..n + privileged], &mut a0);
            agent.act(&state(0.9)[..n + privileged], &mut a1);
            assert_eq!(a0, a1);
            losses[500..].iter().sum::<f32>() / 100.0
        };
        // r ~ U(−1, 1) has variance 1/3
        let (with, without) = (final_loss(1), final_loss(0));
        assert!(with < 0.05, "with the privileged column: {with}");
        assert!(without > 0.2, "without it: {without}");
    }

    #[test]
    fn critics_fit_a_fixed_target() {
        // γ = 0 and terminal everywhere make y = r: the critic loss must fall.
        let cfg = Td3Config {
            hidden: 32,
            batch_size: 32,
            gamma: 0.0,
            critic_lr: 1e-3,
            ..Td3Config::default()
        };
        let mut agent = Td3::new(3, 2, cfg, 2, 1);
        let batch = filled_batch(32, 3, 2, 9);
        let first = agent.update(&batch).critic_loss;
        let mut last = first;
        for _ in 0..300 {
            last = agent.update(&batch).critic_loss;
        }
        assert!(last < 0.1 * first, "critic loss {first} → {last}");
    }
}

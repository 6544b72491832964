//! TD3 (Fujimoto, van Hoof, Meger 2018), exactly as docs/design.md §3: clipped double-Q, target policy
//! smoothing, delayed policy and target updates.

use faer::Par;
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::adam::{soft_update, Adam};
use crate::agent::{Agent, Policy, UpdateStats};
use crate::nn::{Mlp, MlpTape, OutputActivation, ParamLayout};
use crate::replay::{split_rows, Batch};
use crate::seeds::Stream;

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
        }
    }
}

/// A network's parameters, target copy and optimiser, in one flat layout (gradients live in
/// the batch shards, in the same layout).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Trainable {
    /// Parameters.
    pub params: Vec<f32>,
    /// Target copy (soft-updated).
    pub target: Vec<f32>,
    /// Optimiser state.
    pub adam: Adam,
}

impl Trainable {
    /// Initialised parameters, target equal to them, fresh optimiser.
    pub fn new(params: Vec<f32>, lr: f32) -> Self {
        Self {
            target: params.clone(),
            adam: Adam::new(params.len(), lr),
            params,
        }
    }

    /// An Adam step on the sum `grad(0) + … + grad(count − 1)` of the shards' gradients, on
    /// `threads` threads.
    pub fn step_with<'g>(
        &mut self,
        count: usize,
        grad: impl Fn(usize) -> &'g [f32] + Sync,
        threads: usize,
    ) {
        self.adam
            .step_summed(&mut self.params, count, grad, threads);
    }

    /// Soft update of the target copy, on `threads` threads.
    pub fn update_target(&mut self, tau: f32, threads: usize) {
        soft_update(&mut self.target, &self.params, tau, threads);
    }
}

/// An agent's learnable state: every network (parameters, target, optimiser), the update
/// count (which seeds the target noise) and, for ITD3, the intrinsic reward's running maximum.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AgentState {
    /// Networks in a fixed order (TD3: actor, critics; ITD3: encoder/predictor, actor, critics).
    pub nets: Vec<Trainable>,
    /// Updates done.
    pub updates: u64,
    /// ITD3's running maximum `M` of the predictor error (0 for TD3).
    pub intrinsic_max: f32,
}

/// Refuses a restored network whose parameters, target or optimiser moments differ in size
/// from the configured network's.
pub fn check_len(restored: &Trainable, current: &Trainable) -> Result<(), String> {
    let want = current.params.len();
    let (m, v) = restored.adam.moment_lens();
    for (what, len) in [
        ("parameters", restored.params.len()),
        ("target parameters", restored.target.len()),
        ("Adam first moments", m),
        ("Adam second moments", v),
    ] {
        if len != want {
            return Err(format!(
                "checkpoint network has {len} {what}, the configuration gives {want}"
            ));
        }
    }
    Ok(())
}

/// Copies `s: (B, n)` and `a: (B, m)` into `sa: (B, n + m)`: the critic's input `[s, a]`.
pub fn concat_columns(sa: &mut [f32], s: &[f32], a: &[f32]) {
    let (left, right) = sa.split_at_mut(s.len());
    left.copy_from_slice(s);
    right[..a.len()].copy_from_slice(a);
}

/// Runs `f` on every shard, in parallel when there is more than one.
pub fn for_each_shard<S: Send>(shards: &mut [S], f: impl Fn(&mut S) + Sync + Send) {
    if shards.len() > 1 {
        use rayon::prelude::*;
        shards.par_iter_mut().for_each(f);
    } else {
        shards.iter_mut().for_each(f);
    }
}

/// The networks' shapes, shared read-only by all shards.
struct Nets {
    actor: Mlp,
    critic: Mlp,
}

/// One thread's slice of the batch, with its own activations and gradients. Gradients are
/// normalised by the full batch size, so summing the shards' gives the full-batch gradient.
struct Shard {
    batch: Batch,
    /// Target-policy noise for these rows: `(b, m)`.
    noise: Vec<f32>,
    actor_tape: MlpTape<f32>,
    critic_tapes: [MlpTape<f32>; 2],
    /// Critic input `[s, a]`: `(b, n + m)`, and its gradient.
    sa: Vec<f32>,
    dsa: Vec<f32>,
    /// TD target `(b)` and the critics' output gradients.
    y: Vec<f32>,
    dq: [Vec<f32>; 2],
    critic_grads: [Vec<f32>; 2],
    actor_grad: Vec<f32>,
    /// Sums over the shard's rows: squared errors of each critic, Q₁, y, Q₁(s, π(s)); max Q₁.
    sq_err: [f32; 2],
    q_sum: f32,
    y_sum: f32,
    q_max: f32,
    actor_q_sum: f32,
}

impl Shard {
    fn new(
        nets: &Nets,
        rows: usize,
        n: usize,
        m: usize,
        critic_len: usize,
        actor_len: usize,
    ) -> Self {
        Self {
            batch: Batch::new(rows, n, m),
            noise: vec![0.0; rows * m],
            actor_tape: MlpTape::new(&nets.actor, rows),
            critic_tapes: [
                MlpTape::new(&nets.critic, rows),
                MlpTape::new(&nets.critic, rows),
            ],
            sa: vec![0.0; rows * (n + m)],
            dsa: vec![0.0; rows * (n + m)],
            y: vec![0.0; rows],
            dq: [vec![0.0; rows], vec![0.0; rows]],
            critic_grads: [vec![0.0; critic_len], vec![0.0; critic_len]],
            actor_grad: vec![0.0; actor_len],
            sq_err: [0.0; 2],
            q_sum: 0.0,
            y_sum: 0.0,
            q_max: f32::NEG_INFINITY,
            actor_q_sum: 0.0,
        }
    }

    /// Steps 1-3 of the update on this shard: target actions, TD targets, critic gradients.
    fn critic_phase(
        &mut self,
        nets: &Nets,
        actor: &Trainable,
        critics: &[Trainable; 2],
        cfg: &Td3Config,
        full: usize,
    ) {
        let (b, n) = (self.batch.rows, self.batch.obs.len() / self.batch.rows);
        let seq = Par::Seq;
        // 1. Target action a' = clip(π_targ(s') + clip(ε, −c, c), −1, 1).
        nets.actor.forward(
            &actor.target,
            &self.batch.next_obs,
            &mut self.actor_tape,
            seq,
        );
        let (s_part, a_part) = self.sa.split_at_mut(b * n);
        s_part.copy_from_slice(&self.batch.next_obs);
        for ((dst, &a), &eps) in a_part
            .iter_mut()
            .zip(self.actor_tape.output())
            .zip(&self.noise)
        {
            *dst = (a + eps).clamp(-1.0, 1.0);
        }
        // 2. TD target y = r + γ (1 − terminal) min_i Q_targ,i(s', a').
        for (c, tape) in critics.iter().zip(&mut self.critic_tapes) {
            nets.critic.forward(&c.target, &self.sa, tape, seq);
        }
        let (q1t, q2t) = (self.critic_tapes[0].output(), self.critic_tapes[1].output());
        for i in 0..b {
            let min_q = q1t[i].min(q2t[i]);
            self.y[i] = self.batch.rew[i] + cfg.gamma * (1.0 - self.batch.terminal[i]) * min_q;
        }
        // 3. Critic regression: gradient of mean_B (Q_i(s, a) − y)² for each critic.
        concat_columns(&mut self.sa, &self.batch.obs, &self.batch.act);
        let scale = 2.0 / full as f32;
        for (i, critic) in critics.iter().enumerate() {
            let tape = &mut self.critic_tapes[i];
            nets.critic.forward(&critic.params, &self.sa, tape, seq);
            let mut sq = 0.0;
            for ((d, &q), &y) in self.dq[i].iter_mut().zip(tape.output()).zip(&self.y) {
                sq += (q - y) * (q - y);
                *d = scale * (q - y);
            }
            self.sq_err[i] = sq;
            self.critic_grads[i].fill(0.0);
            nets.critic.backward(
                &critic.params,
                Some(&mut self.critic_grads[i]),
                &self.sa,
                tape,
                &self.dq[i],
                None,
                seq,
            );
        }
        let q1 = self.critic_tapes[0].output();
        self.q_sum = q1.iter().sum();
        self.q_max = q1.iter().fold(f32::NEG_INFINITY, |a, &q| a.max(q));
        self.y_sum = self.y.iter().sum();
    }

    /// Step 4 on this shard: gradient of `−mean_B Q₁(s, π(s)) + c · mean u²` in the actor's parameters.
    fn actor_phase(
        &mut self,
        nets: &Nets,
        actor: &Trainable,
        critic1: &Trainable,
        full: usize,
        penalty: f32,
    ) {
        let (b, n) = (self.batch.rows, self.batch.obs.len() / self.batch.rows);
        let seq = Par::Seq;
        nets.actor
            .forward(&actor.params, &self.batch.obs, &mut self.actor_tape, seq);
        concat_columns(&mut self.sa, &self.batch.obs, self.actor_tape.output());
        let tape = &mut self.critic_tapes[0];
        nets.critic.forward(&critic1.params, &self.sa, tape, seq);
        self.actor_q_sum = tape.output().iter().sum();
        // ∂(−mean Q)/∂Q = −1/B; the critic's parameters get no gradient here.
        self.dq[0].fill(-1.0 / full as f32);
        self.dsa.fill(0.0);
        nets.critic.backward(
            &critic1.params,
            None,
            &self.sa,
            tape,
            &self.dq[0],
            Some(&mut self.dsa),
            seq,
        );
        self.actor_grad.fill(0.0);
        // c · mean over the full batch and the action dimensions
        let m = nets.actor.out_dim();
        nets.actor.backward_with_penalty(
            &actor.params,
            Some(&mut self.actor_grad),
            &self.batch.obs,
            &mut self.actor_tape,
            &self.dsa[b * n..],
            penalty / (full * m) as f32,
            None,
            seq,
        );
    }
}

/// The TD3 learner. Each update splits the batch into one shard per thread; shards compute
/// their gradients in parallel (every matmul single-threaded, which uses cores far better than
/// splitting small matmuls), and the summed gradient takes one Adam step. Results are
/// deterministic for a given seed and thread count.
pub struct Td3 {
    cfg: Td3Config,
    obs_dim: usize,
    act_dim: usize,
    nets: Nets,
    /// Actor parameters and state.
    pub actor: Trainable,
    /// Both critics' parameters and state.
    pub critics: [Trainable; 2],
    /// Updates done.
    pub updates: u64,
    /// Seed of the target-noise stream (drawn per update from `(seed, updates)`).
    seed: u64,
    act_tape: MlpTape<f32>,
    noise: Vec<f32>,
    shards: Vec<Shard>,
}

impl Td3 {
    /// A freshly initialised learner; `seed` fixes initial weights and target noise; the batch
    /// is split across `threads` shards.
    pub fn new(obs_dim: usize, act_dim: usize, cfg: Td3Config, seed: u64, threads: usize) -> Self {
        let mut rng = StdRng::seed_from_u64(crate::seeds::stream(seed, Stream::Init, 0));
        let h = cfg.hidden;
        let mut actor_layout = ParamLayout::new();
        let actor_net = Mlp::new(
            &mut actor_layout,
            &[obs_dim, h, h, act_dim],
            OutputActivation::Tanh,
        );
        let mut critic_layout = ParamLayout::new();
        let critic_net = Mlp::new(
            &mut critic_layout,
            &[obs_dim + act_dim, h, h, 1],
            OutputActivation::Identity,
        );
        let mut init = |net: &Mlp, n: usize, lr: f32| {
            let mut p = vec![0.0f32; n];
            net.init(&mut p, &mut rng);
            Trainable::new(p, lr)
        };
        let actor = init(&actor_net, actor_layout.len(), cfg.actor_lr);
        let critics = [
            init(&critic_net, critic_layout.len(), cfg.critic_lr),
            init(&critic_net, critic_layout.len(), cfg.critic_lr),
        ];
        let nets = Nets {
            actor: actor_net,
            critic: critic_net,
        };
        let shards = split_rows(cfg.batch_size, threads)
            .into_iter()
            .map(|(_, rows)| {
                Shard::new(
                    &nets,
                    rows,
                    obs_dim,
                    act_dim,
                    critic_layout.len(),
                    actor_layout.len(),
                )
            })
            .collect();
        Self {
            act_tape: MlpTape::new(&nets.actor, 1),
            noise: vec![0.0; cfg.batch_size * act_dim],
            shards,
            nets,
            cfg,
            obs_dim,
            act_dim,
            actor,
            critics,
            updates: 0,
            seed,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &Td3Config {
        &self.cfg
    }

    /// Everything an update depends on, for checkpoints.
    pub fn snapshot(&self) -> AgentState {
        AgentState {
            nets: [&self.actor, &self.critics[0], &self.critics[1]]
                .map(Clone::clone)
                .to_vec(),
            updates: self.updates,
            intrinsic_max: 0.0,
        }
    }

    /// Restores a [`Self::snapshot`] of an agent built with the same configuration.
    pub fn restore(&mut self, state: AgentState) -> Result<(), String> {
        let [actor, c0, c1]: [Trainable; 3] = state
            .nets
            .try_into()
            .map_err(|_| "not a TD3 checkpoint".to_string())?;
        check_len(&actor, &self.actor)?;
        check_len(&c0, &self.critics[0])?;
        check_len(&c1, &self.critics[1])?;
        self.actor = actor;
        self.critics = [c0, c1];
        self.updates = state.updates;
        Ok(())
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

impl Policy for Td3 {
    fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        self.nets.actor.forward(
            &self.actor.params,
            &obs[..self.obs_dim],
            &mut self.act_tape,
            Par::Seq,
        );
        action[..self.act_dim].copy_from_slice(self.act_tape.output());
    }
}

impl Agent for Td3 {
    fn batch_size(&self) -> usize {
        self.cfg.batch_size
    }

    fn update(&mut self, batch: &Batch) -> UpdateStats {
        let cfg = self.cfg;
        let full = batch.rows;
        debug_assert_eq!(full, cfg.batch_size);

        // Target-policy noise ε ~ N(0, σ) for the whole batch, drawn in one stream so that the
        // result does not depend on the number of shards.
        let normal = Normal::new(0.0f32, cfg.policy_noise).expect("policy_noise is finite and ≥ 0");
        let mut rng = StdRng::seed_from_u64(crate::seeds::stream(
            self.seed,
            Stream::TargetNoise,
            self.updates,
        ));
        for e in &mut self.noise {
            *e = normal
                .sample(&mut rng)
                .clamp(-cfg.noise_clip, cfg.noise_clip);
        }
        let m = self.act_dim;
        let mut start = 0;
        for shard in &mut self.shards {
            batch.copy_rows_into(start, &mut shard.batch);
            let rows = shard.batch.rows;
            for j in 0..m {
                shard.noise[j * rows..(j + 1) * rows]
                    .copy_from_slice(&self.noise[j * full + start..j * full + start + rows]);
            }
            start += rows;
        }

        // Steps 1-3 in parallel over shards, then one Adam step per critic.
        let Td3 {
            nets,
            actor,
            critics,
            shards,
            ..
        } = self;
        for_each_shard(shards, |s| s.critic_phase(nets, actor, critics, &cfg, full));
        let threads = shards.len();
        for (i, c) in critics.iter_mut().enumerate() {
            c.step_with(threads, |k| &shards[k].critic_grads[i], threads);
        }
        let sum = |shards: &[Shard], f: fn(&Shard) -> f32| shards.iter().map(f).sum::<f32>();
        let mut stats = UpdateStats {
            critic_loss: 0.5 * (sum(shards, |s| s.sq_err[0]) + sum(shards, |s| s.sq_err[1]))
                / full as f32,
            q_mean: sum(shards, |s| s.q_sum) / full as f32,
            target_q_mean: sum(shards, |s| s.y_sum) / full as f32,
            q_max: shards.iter().fold(f32::NEG_INFINITY, |a, s| a.max(s.q_max)),
            ..UpdateStats::default()
        };

        // 4. Every `policy_delay` updates: actor ascent on the updated Q₁, then the targets.
        self.updates += 1;
        if self.updates.is_multiple_of(cfg.policy_delay as u64) {
            let critic1 = &critics[0];
            for_each_shard(shards, |s| {
                s.actor_phase(nets, actor, critic1, full, cfg.saturation_penalty)
            });
            actor.step_with(threads, |k| &shards[k].actor_grad, threads);
            stats.actor_loss = Some(-sum(shards, |s| s.actor_q_sum) / full as f32);
            actor.update_target(cfg.tau, threads);
            for c in critics.iter_mut() {
                c.update_target(cfg.tau, threads);
            }
        }
        stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::{assert_gradients_close, numeric_gradient};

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
        state.nets[1].adam = Adam::new(3, 3e-4);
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

//! Improved TD3 (docs/design.md §4): TD3 plus a latent encoder `E`, a next-latent predictor `P` sharing
//! the encoder's W2, a curiosity reward from `P`'s error, and MMD regularisation of the latents.
//!
//! One update, in order:
//! 1. latents with the online `E`/`P`: `z_s = E(s)`, `ẑ = P(z_s, a)`, `z' = E(s')` (no grad);
//! 2. intrinsic reward `e = ‖ẑ − z'‖²`, normaliser `M ← max(ρ M, max e)`,
//!    `R = r + β e / (M + 1e-8)`; `ρ = 1` is the paper's running maximum, read literally, and
//!    `ρ < 1` lets `M` forget an early spike (`intrinsic_max_decay`, docs/design.md §4);
//! 3. TD target from the **target** copies of every network (E/P included, soft-updated with τ):
//!    `a' = clip(π_t(s', E_t(s')) + ε)`, `y = R + γ (1 − terminal) min_i Q_t,i(s', a', E_t(s'),
//!    P_t(E_t(s'), a'))`;
//! 4. critic regression on `Q_i(s, a, z_s, ẑ)`;
//! 5. every `policy_delay` updates, the actor ascends `Q₁(s, π(s, z_s), z_s, P(z_s, π))`; its
//!    gradient flows through `P` with respect to the action, never into `E`/`P`'s parameters;
//! 6. the encoder loss `mean ‖ẑ − sg(z')‖² + λ MMD²(z_s, ẑ)` trains `E` and `P` alone (their
//!    parameters are disjoint from the actor's and critics', as the paper says);
//! 7. every `policy_delay` updates, all target copies move by τ.
//!
//! Critics and actor see the latents of `E`/`P` as they were at the start of the update, since
//! `E`/`P` are updated last.

use faer::Par;
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::agent::{Agent, Policy, UpdateStats};
use crate::latent::{
    ActorTape, CriticTape, EncoderPredictor, EncoderTape, LatentActor, LatentCritic, PredictorTape,
};
use crate::nn::{mean_bandwidth, mmd2_backward, mmd2_forward, Linear, MmdTape};
use crate::replay::Batch;
use crate::seeds::Stream;
use crate::td3::{check_len, AgentState, Td3Config, Trainable};

/// Floor of the intrinsic reward's running maximum `M₀` and of its denominator.
pub const INTRINSIC_EPS: f32 = 1e-8;

/// ITD3's hyper-parameters: TD3's plus the latent ones (defaults: docs/design.md §4).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Itd3Config {
    /// The TD3 part (widths, γ, τ, noise, delay, learning rates, batch).
    pub td3: Td3Config,
    /// Latent width `d`.
    pub latent: usize,
    /// Adam learning rate of the encoder and predictor.
    pub encoder_lr: f32,
    /// Weight β of the intrinsic reward (0 disables it: the `itd3-no-intrinsic` ablation).
    pub beta: f32,
    /// Weight λ of the MMD term (0 disables it: the `itd3-no-mmd` ablation).
    pub lambda: f32,
    /// Per-update decay ρ of the intrinsic reward's normaliser `M ← max(ρ M, max e)`:
    /// 1 is the paper's running maximum (one early spike of the predictor's error then mutes
    /// the curiosity signal for the rest of the run); below 1, `M` tracks the recent errors
    /// (half-life `ln 2 / (1 − ρ)` updates). Default 1, the paper's reading.
    #[serde(default = "one")]
    pub intrinsic_max_decay: f32,
}

fn one() -> f32 {
    1.0
}

/// Our intrinsic normaliser decay (`--intrinsic-norm decaying`): a half-life of about 700
/// updates, so `M` follows the predictor's error as it falls during training.
pub const DECAYING_MAX: f32 = 0.999;

impl Default for Itd3Config {
    fn default() -> Self {
        Self {
            td3: Td3Config::default(),
            latent: 256,
            encoder_lr: 3e-4,
            beta: 0.1,
            lambda: 1.0,
            intrinsic_max_decay: 1.0,
        }
    }
}

/// Runs two jobs on two threads when `threads > 1` (each single-threaded inside).
fn both<RA: Send, RB: Send>(
    threads: usize,
    a: impl FnOnce(Par) -> RA + Send,
    b: impl FnOnce(Par) -> RB + Send,
) -> (RA, RB) {
    if threads > 1 {
        rayon::join(|| a(Par::Seq), || b(Par::Seq))
    } else {
        (a(Par::Seq), b(Par::Seq))
    }
}

/// Buffers of the encoder side of an update (latents, predictor, MMD, encoder gradient).
struct EncoderWork {
    enc_s: EncoderTape<f32>,
    enc_next: EncoderTape<f32>,
    pred: PredictorTape<f32>,
    mmd: MmdTape<f32>,
    dzhat: Vec<f32>,
    dz: Vec<f32>,
    grad: Vec<f32>,
}

/// Buffers of the control side of an update (targets, critics, actor).
struct ControlWork {
    /// Copies of `z_s` and `ẑ = P(z_s, a)`, read while the encoder side works on its own.
    zs: Vec<f32>,
    zsa: Vec<f32>,
    enc_target: EncoderTape<f32>,
    pred_target: PredictorTape<f32>,
    pred_pi: PredictorTape<f32>,
    actor_target: ActorTape<f32>,
    actor_pi: ActorTape<f32>,
    critics: [CriticTape<f32>; 2],
    next_action: Vec<f32>,
    reward: Vec<f32>,
    y: Vec<f32>,
    dq: [Vec<f32>; 2],
    da: Vec<f32>,
    critic_grads: [Vec<f32>; 2],
    actor_grad: Vec<f32>,
}

/// The ITD3 learner.
pub struct Itd3 {
    cfg: Itd3Config,
    obs_dim: usize,
    act_dim: usize,
    threads: usize,
    /// Layout of the encoder and predictor.
    pub ep_net: EncoderPredictor,
    /// Layout of the actor.
    pub actor_net: LatentActor,
    /// Layout of each critic.
    pub critic_net: LatentCritic,
    /// Encoder and predictor parameters (W1…W5) and state.
    pub ep: Trainable,
    /// Actor parameters and state.
    pub actor: Trainable,
    /// Critics' parameters and state.
    pub critics: [Trainable; 2],
    /// Updates done.
    pub updates: u64,
    /// Running maximum `M` of the predictor's error (training state: checkpointed).
    pub intrinsic_max: f32,
    seed: u64,
    enc_work: EncoderWork,
    ctl_work: ControlWork,
    act_enc: EncoderTape<f32>,
    act_actor: ActorTape<f32>,
}

impl Itd3 {
    /// A freshly initialised learner on `threads` threads; `seed` fixes weights and noise.
    pub fn new(obs_dim: usize, act_dim: usize, cfg: Itd3Config, seed: u64, threads: usize) -> Self {
        let (h, d, b) = (cfg.td3.hidden, cfg.latent, cfg.td3.batch_size);
        let mut rng = StdRng::seed_from_u64(crate::seeds::stream(seed, Stream::Init, 0));
        let ep_net = EncoderPredictor::new(obs_dim, act_dim, h, d);
        let actor_net = LatentActor::new(obs_dim, act_dim, h, d);
        let critic_net = LatentCritic::new(obs_dim, act_dim, h, d);
        let mut p = vec![0.0; ep_net.params];
        ep_net.init(&mut p, &mut rng);
        let ep = Trainable::new(p, cfg.encoder_lr);
        let mut p = vec![0.0; actor_net.params];
        actor_net.init(&mut p, &mut rng);
        let actor = Trainable::new(p, cfg.td3.actor_lr);
        let mut critic = || {
            let mut p = vec![0.0; critic_net.params];
            critic_net.init(&mut p, &mut rng);
            Trainable::new(p, cfg.td3.critic_lr)
        };
        let critics = [critic(), critic()];
        let (e, pr) = (&ep_net.encoder, &ep_net.predictor);
        let enc_work = EncoderWork {
            enc_s: EncoderTape::new(e, b),
            enc_next: EncoderTape::new(e, b),
            pred: PredictorTape::new(pr, b),
            mmd: MmdTape::new(b),
            dzhat: vec![0.0; b * d],
            dz: vec![0.0; b * d],
            grad: vec![0.0; ep.params.len()],
        };
        let ctl_work = ControlWork {
            zs: vec![0.0; b * d],
            zsa: vec![0.0; b * d],
            enc_target: EncoderTape::new(e, b),
            pred_target: PredictorTape::new(pr, b),
            pred_pi: PredictorTape::new(pr, b),
            actor_target: ActorTape::new(&actor_net, b),
            actor_pi: ActorTape::new(&actor_net, b),
            critics: [
                CriticTape::new(&critic_net, b),
                CriticTape::new(&critic_net, b),
            ],
            next_action: vec![0.0; b * act_dim],
            reward: vec![0.0; b],
            y: vec![0.0; b],
            dq: [vec![0.0; b], vec![0.0; b]],
            da: vec![0.0; b * act_dim],
            critic_grads: [vec![0.0; critic_net.params], vec![0.0; critic_net.params]],
            actor_grad: vec![0.0; actor.params.len()],
        };
        Self {
            act_enc: EncoderTape::new(e, 1),
            act_actor: ActorTape::new(&actor_net, 1),
            enc_work,
            ctl_work,
            cfg,
            obs_dim,
            act_dim,
            threads: threads.max(1),
            ep_net,
            actor_net,
            critic_net,
            ep,
            actor,
            critics,
            updates: 0,
            intrinsic_max: INTRINSIC_EPS,
            seed,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &Itd3Config {
        &self.cfg
    }

    /// The inference layers (encoder W1-W3, then actor A0-A3) as `(layer, parameter buffer)`,
    /// in weight-file order.
    pub fn inference_layers(&self) -> Vec<(Linear, &[f32])> {
        let e = &self.ep_net.encoder;
        let mut v: Vec<(Linear, &[f32])> = [e.l1, e.l2, e.l3]
            .into_iter()
            .map(|l| (l, self.ep.params.as_slice()))
            .collect();
        v.extend(
            self.actor_net
                .layers()
                .into_iter()
                .map(|l| (l, self.actor.params.as_slice())),
        );
        v
    }

    /// Everything an update depends on, for checkpoints.
    pub fn snapshot(&self) -> AgentState {
        AgentState {
            nets: [&self.ep, &self.actor, &self.critics[0], &self.critics[1]]
                .map(Clone::clone)
                .to_vec(),
            updates: self.updates,
            intrinsic_max: self.intrinsic_max,
        }
    }

    /// Restores a [`Self::snapshot`] of an agent built with the same configuration.
    pub fn restore(&mut self, state: AgentState) -> Result<(), String> {
        let [ep, actor, c0, c1]: [Trainable; 4] = state
            .nets
            .try_into()
            .map_err(|_| "not an ITD3 checkpoint".to_string())?;
        for (a, b) in [
            (&ep, &self.ep),
            (&actor, &self.actor),
            (&c0, &self.critics[0]),
            (&c1, &self.critics[1]),
        ] {
            check_len(a, b)?;
        }
        self.ep = ep;
        self.actor = actor;
        self.critics = [c0, c1];
        self.updates = state.updates;
        self.intrinsic_max = state.intrinsic_max;
        Ok(())
    }

    /// Parallelism for a chain of matmuls.
    fn par(&self) -> Par {
        if self.threads > 1 {
            Par::rayon(self.threads)
        } else {
            Par::Seq
        }
    }
}

impl Policy for Itd3 {
    fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        let s = &obs[..self.obs_dim];
        self.ep_net
            .encoder
            .forward(&self.ep.params, s, &mut self.act_enc, Par::Seq);
        self.actor_net.forward(
            &self.actor.params,
            s,
            &self.act_enc.z,
            &mut self.act_actor,
            Par::Seq,
        );
        action[..self.act_dim].copy_from_slice(&self.act_actor.out);
    }
}

impl Agent for Itd3 {
    fn batch_size(&self) -> usize {
        self.cfg.td3.batch_size
    }

    fn update(&mut self, batch: &Batch) -> UpdateStats {
        let cfg = self.cfg;
        let b = batch.rows;
        let (par, threads) = (self.par(), self.threads);
        let Itd3 {
            ep_net,
            actor_net,
            critic_net,
            ep,
            actor,
            critics,
            enc_work: ew,
            ctl_work: cw,
            ..
        } = self;
        let (enc, pred) = (&ep_net.encoder, &ep_net.predictor);

        // 1. Latents with the online encoder/predictor.
        let (s, a, s2) = (&batch.obs, &batch.act, &batch.next_obs);
        let (enc_s, enc_next) = (&mut ew.enc_s, &mut ew.enc_next);
        both(
            threads,
            |p| enc.forward(&ep.params, s, enc_s, p),
            |p| enc.forward(&ep.params, s2, enc_next, p),
        );
        pred.forward(&ep.params, &ew.enc_s.z, a, &mut ew.pred, par);
        cw.zs.copy_from_slice(&ew.enc_s.z);
        cw.zsa.copy_from_slice(&ew.pred.out);

        // 2. Intrinsic reward from the predictor's error, normalised by its running maximum.
        // e_i = Σ_j (ẑ[i, j] − z'[i, j])², column by column (the layout is (B, d))
        cw.reward.fill(0.0);
        for (pc, zc) in ew
            .pred
            .out
            .chunks_exact(b)
            .zip(ew.enc_next.z.chunks_exact(b))
        {
            for ((e, &p), &z) in cw.reward.iter_mut().zip(pc).zip(zc) {
                *e += (p - z) * (p - z);
            }
        }
        let batch_max = cw.reward.iter().fold(0.0f32, |m, &e| m.max(e));
        self.intrinsic_max = (cfg.intrinsic_max_decay * self.intrinsic_max)
            .max(batch_max)
            .max(INTRINSIC_EPS);
        let denom = self.intrinsic_max + INTRINSIC_EPS;
        let mut intrinsic_sum = 0.0;
        for (r, &ext) in cw.reward.iter_mut().zip(&batch.rew) {
            let bonus = cfg.beta * (*r / denom);
            intrinsic_sum += bonus;
            *r = ext + bonus;
        }

        // 3-5 (critics, actor) and 6 (encoder gradient) touch disjoint parameters and buffers:
        // on two threads they run side by side.
        let noise_seed = crate::seeds::stream(self.seed, Stream::TargetNoise, self.updates);
        let delayed = (self.updates + 1).is_multiple_of(cfg.td3.policy_delay as u64);
        let ep_ro: &Trainable = ep;
        let (enc_loss, mut stats) = both(
            threads,
            |p| encoder_gradient(ep_net, &ep_ro.params, ew, s, cfg.lambda, p),
            |p| {
                let nets = Nets {
                    ep: ep_net,
                    actor: actor_net,
                    critic: critic_net,
                };
                control_step(
                    &nets, ep_ro, actor, critics, cw, batch, &cfg, noise_seed, delayed, threads, p,
                )
            },
        );
        ep.adam.step(&mut ep.params, &ew.grad);
        stats.encoder_loss = Some(enc_loss);
        stats.intrinsic_mean = Some(intrinsic_sum / b as f32);

        // 7. Delayed soft update of every target copy.
        self.updates += 1;
        if delayed {
            let [c0, c1] = critics;
            for net in [actor, c0, c1, ep] {
                net.update_target(cfg.td3.tau, threads);
            }
        }
        stats
    }
}

/// The network layouts, shared read-only by both sides of an update.
struct Nets<'a> {
    ep: &'a EncoderPredictor,
    actor: &'a LatentActor,
    critic: &'a LatentCritic,
}

/// Step 6: the gradient of `mean ‖ẑ − sg(z')‖² + λ MMD²(z_s, ẑ)` in `E`/`P`'s parameters, into
/// `w.grad`; returns the loss.
fn encoder_gradient(
    net: &EncoderPredictor,
    p: &[f32],
    w: &mut EncoderWork,
    s: &[f32],
    lambda: f32,
    par: Par,
) -> f32 {
    let (enc, pred) = (&net.encoder, &net.predictor);
    let b = s.len() / enc.l1.inp;
    let d = enc.l3.out;
    let mut loss = 0.0;
    for ((dz, &zh), &zn) in w.dzhat.iter_mut().zip(&w.pred.out).zip(&w.enc_next.z) {
        loss += (zh - zn) * (zh - zn);
        *dz = 2.0 * (zh - zn) / b as f32;
    }
    loss /= b as f32;
    w.dz.fill(0.0);
    if lambda > 0.0 {
        let h = mean_bandwidth(&w.enc_s.z, &w.pred.out, b);
        let mmd = mmd2_forward(&w.enc_s.z, &w.pred.out, d, h, &mut w.mmd, par);
        loss += lambda * mmd;
        mmd2_backward(
            &w.enc_s.z,
            &w.pred.out,
            d,
            &mut w.mmd,
            lambda,
            &mut w.dz,
            &mut w.dzhat,
            par,
        );
    }
    w.grad.fill(0.0);
    pred.backward(p, Some(&mut w.grad), &mut w.pred, &w.dzhat, true, par);
    for (dz, &v) in w.dz.iter_mut().zip(&w.pred.dinput[..b * d]) {
        *dz += v;
    }
    enc.backward(p, &mut w.grad, s, &mut w.enc_s, &w.dz, par);
    loss
}

/// Steps 3-5: TD target from the target networks, critic regression, delayed actor ascent.
#[allow(clippy::too_many_arguments)]
fn control_step(
    nets: &Nets<'_>,
    ep: &Trainable,
    actor: &mut Trainable,
    critics: &mut [Trainable; 2],
    w: &mut ControlWork,
    batch: &Batch,
    cfg: &Itd3Config,
    noise_seed: u64,
    delayed: bool,
    threads: usize,
    par: Par,
) -> UpdateStats {
    let tc = cfg.td3;
    let (b, n, d) = (batch.rows, nets.actor.l0.inp, cfg.latent);
    let (enc, pred) = (&nets.ep.encoder, &nets.ep.predictor);
    let (actor_net, critic_net) = (nets.actor, nets.critic);
    let (s, a, s2) = (&batch.obs, &batch.act, &batch.next_obs);

    // 3. TD target: a' = clip(π_t(s', E_t(s')) + ε), y = R + γ (1 − terminal) min_i Q_t,i.
    enc.forward(&ep.target, s2, &mut w.enc_target, par);
    actor_net.forward(&actor.target, s2, &w.enc_target.z, &mut w.actor_target, par);
    let normal = Normal::new(0.0f32, tc.policy_noise).expect("policy_noise is finite and ≥ 0");
    let mut rng = StdRng::seed_from_u64(noise_seed);
    for (na, &pa) in w.next_action.iter_mut().zip(&w.actor_target.out) {
        let e = normal.sample(&mut rng).clamp(-tc.noise_clip, tc.noise_clip);
        *na = (pa + e).clamp(-1.0, 1.0);
    }
    pred.forward(
        &ep.target,
        &w.enc_target.z,
        &w.next_action,
        &mut w.pred_target,
        par,
    );
    let [c0, c1] = critics;
    let [t0, t1] = &mut w.critics;
    let (zt, zsat, na) = (&w.enc_target.z, &w.pred_target.out, &w.next_action);
    both(
        threads,
        |p| critic_net.forward(&c0.target, s2, na, zt, zsat, t0, p),
        |p| critic_net.forward(&c1.target, s2, na, zt, zsat, t1, p),
    );
    for i in 0..b {
        let min_q = t0.q[i].min(t1.q[i]);
        w.y[i] = w.reward[i] + tc.gamma * (1.0 - batch.terminal[i]) * min_q;
    }

    // 4. Critic regression on Q_i(s, a, z_s, ẑ), the two critics side by side.
    let (zs, zsa, y) = (&w.zs, &w.zsa, &w.y);
    let fit = |c: &mut Trainable,
               tape: &mut CriticTape<f32>,
               g: &mut Vec<f32>,
               dq: &mut Vec<f32>,
               p: Par| {
        critic_net.forward(&c.params, s, a, zs, zsa, tape, p);
        let mut sq = 0.0;
        for ((dv, &q), &yv) in dq.iter_mut().zip(&tape.q).zip(y) {
            sq += (q - yv) * (q - yv);
            *dv = 2.0 * (q - yv) / b as f32;
        }
        g.fill(0.0);
        critic_net.backward(&c.params, Some(g), tape, dq, false, p);
        c.adam.step(&mut c.params, g);
        sq / b as f32
    };
    let ([g0, g1], [d0, d1]) = (&mut w.critic_grads, &mut w.dq);
    let losses = both(
        threads,
        |p| fit(c0, t0, g0, d0, p),
        |p| fit(c1, t1, g1, d1, p),
    );
    let losses = [losses.0, losses.1];
    let q1 = &t0.q;
    let mut stats = UpdateStats {
        critic_loss: 0.5 * (losses[0] + losses[1]),
        q_mean: q1.iter().sum::<f32>() / b as f32,
        target_q_mean: w.y.iter().sum::<f32>() / b as f32,
        q_max: q1.iter().fold(f32::NEG_INFINITY, |m, &q| m.max(q)),
        ..UpdateStats::default()
    };

    // 5. Delayed actor ascent on Q₁(s, π(s, z_s), z_s, P(z_s, π)); P's parameters get nothing.
    if delayed {
        actor_net.forward(&actor.params, s, zs, &mut w.actor_pi, par);
        pred.forward(&ep.params, zs, &w.actor_pi.out, &mut w.pred_pi, par);
        critic_net.forward(&c0.params, s, &w.actor_pi.out, zs, &w.pred_pi.out, t0, par);
        stats.actor_loss = Some(-t0.q.iter().sum::<f32>() / b as f32);
        w.dq[0].fill(-1.0 / b as f32);
        critic_net.backward(&c0.params, None, t0, &w.dq[0], true, par);
        // ∂Q/∂a = through [s, a] + through z_sa = P(z_s, a)
        pred.backward(&ep.params, None, &mut w.pred_pi, t0.dzsa(), true, par);
        for (j, da) in w.da.chunks_exact_mut(b).enumerate() {
            let via_sa = &t0.dsa[(n + j) * b..(n + j + 1) * b];
            let via_p = &w.pred_pi.dinput[(d + j) * b..(d + j + 1) * b];
            for ((o, &x), &yv) in da.iter_mut().zip(via_sa).zip(via_p) {
                *o = x + yv;
            }
        }
        w.actor_grad.fill(0.0);
        // c · mean over the batch and the action dimensions
        let c = cfg.td3.saturation_penalty / w.da.len() as f32;
        actor_net.backward(
            &actor.params,
            &mut w.actor_grad,
            s,
            &mut w.actor_pi,
            &w.da,
            c,
            par,
        );
        actor.adam.step(&mut actor.params, &w.actor_grad);
    }
    stats
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> Itd3Config {
        Itd3Config {
            td3: Td3Config {
                hidden: 16,
                batch_size: 12,
                ..Td3Config::default()
            },
            latent: 8,
            ..Itd3Config::default()
        }
    }

    fn batch(seed: u64) -> Batch {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut b = Batch::new(12, 5, 2);
        for v in [&mut b.obs, &mut b.act, &mut b.rew, &mut b.next_obs] {
            v.iter_mut()
                .for_each(|x| *x = rand::Rng::random_range(&mut rng, -1.0..1.0));
        }
        b
    }

    #[test]
    fn critic_and_actor_steps_leave_the_encoder_untouched() {
        // With the encoder's learning rate at 0, only the critic and actor steps could move
        // E/P: they must not.
        let cfg = Itd3Config {
            encoder_lr: 0.0,
            ..small()
        };
        let mut agent = Itd3::new(5, 2, cfg, 3, 1);
        let (ep0, actor0) = (agent.ep.params.clone(), agent.actor.params.clone());
        for k in 0..4 {
            agent.update(&batch(k));
        }
        assert_eq!(agent.ep.params, ep0);
        assert_ne!(agent.actor.params, actor0);
        // with a learning rate, the encoder loss does move them
        let mut agent = Itd3::new(5, 2, small(), 3, 1);
        agent.update(&batch(0));
        assert_ne!(agent.ep.params, ep0);
    }

    #[test]
    fn intrinsic_reward_is_normalised_and_its_max_persists() {
        let mut agent = Itd3::new(5, 2, small(), 1, 1);
        assert_eq!(agent.intrinsic_max, INTRINSIC_EPS);
        let s = agent.update(&batch(0));
        let bonus = s.intrinsic_mean.unwrap();
        assert!(bonus > 0.0 && bonus <= 0.1, "β·r̃ with r̃ ∈ [0, 1]: {bonus}");
        let m = agent.intrinsic_max;
        assert!(m > INTRINSIC_EPS);
        agent.update(&batch(1));
        assert!(agent.intrinsic_max >= m, "running max never decreases");
        let off = Itd3Config {
            beta: 0.0,
            ..small()
        };
        let s = Itd3::new(5, 2, off, 1, 1).update(&batch(0));
        assert_eq!(s.intrinsic_mean, Some(0.0));
    }

    #[test]
    fn a_decaying_normaliser_forgets_a_spike_and_the_literal_one_does_not() {
        for (decay, forgets) in [(1.0, false), (0.5, true)] {
            let cfg = Itd3Config {
                intrinsic_max_decay: decay,
                ..small()
            };
            let mut agent = Itd3::new(5, 2, cfg, 1, 1);
            agent.update(&batch(0));
            agent.intrinsic_max = 1e6; // a spike
            let s = agent.update(&batch(1));
            let alive = s.intrinsic_mean.unwrap() > 1e-3;
            assert!(!alive, "a fresh spike mutes the bonus in both readings");
            for k in 2..40 {
                agent.update(&batch(k));
            }
            let s = agent.update(&batch(40));
            let alive = s.intrinsic_mean.unwrap() > 1e-3;
            assert_eq!(
                alive, forgets,
                "decay {decay}: bonus {:?}",
                s.intrinsic_mean
            );
        }
    }

    #[test]
    fn seeded_runs_are_bit_identical_and_threads_agree() {
        let run = |threads| {
            let mut agent = Itd3::new(5, 2, small(), 9, threads);
            let mut losses = Vec::new();
            for k in 0..5 {
                losses.push(agent.update(&batch(k)).encoder_loss.unwrap());
            }
            (agent.actor.params.clone(), agent.ep.target.clone(), losses)
        };
        assert_eq!(run(1), run(1));
        let (a1, e1, _) = run(1);
        let (a2, e2, _) = run(2);
        for (x, y) in a1.iter().zip(&a2).chain(e1.iter().zip(&e2)) {
            assert!((x - y).abs() < 1e-5);
        }
    }

    #[test]
    fn encoder_loss_falls_on_a_fixed_batch() {
        let cfg = Itd3Config {
            encoder_lr: 1e-3,
            ..small()
        };
        let mut agent = Itd3::new(5, 2, cfg, 2, 1);
        let b = batch(4);
        let first = agent.update(&b).encoder_loss.unwrap();
        let mut last = first;
        for _ in 0..200 {
            last = agent.update(&b).encoder_loss.unwrap();
        }
        assert!(last < 0.5 * first, "encoder loss {first} → {last}");
    }
}

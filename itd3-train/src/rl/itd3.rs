//! Improved TD3 (docs/design.md §4): TD3 plus a latent encoder `E`, a next-latent predictor `P`
//! sharing the encoder's W2, a curiosity reward from `P`'s error, and MMD regularisation of the
//! latents. The update is the shared [`ActorCritic`] core (its module lists the steps); this
//! module gives it ITD3's networks:
//!
//! - the online `E`/`P` give `z_s = E(s)`, `ẑ = P(z_s, a)`, `z' = E(s')` (no grad) and the
//!   prediction error `e = ‖ẑ − z'‖²` behind the intrinsic reward;
//! - the TD target uses the **target** copies of every network (E/P included, soft-updated with
//!   τ): `a' = clip(π_t(s', E_t(s')) + ε)`, `Q_t,i(s', a', E_t(s'), P_t(E_t(s'), a'))`;
//! - the critics regress `Q_i(s, a, z_s, ẑ)`;
//! - the actor ascends `Q₁(s, π(s, z_s), z_s, P(z_s, π))`; its gradient flows through `P` with
//!   respect to the action, never into `E`/`P`'s parameters;
//! - the latent loss `mean ‖ẑ − sg(z')‖² + λ MMD²(z_s, ẑ)` trains `E` and `P` alone (their
//!   parameters are disjoint from the actor's and critics', as the paper says).

use faer::Par;
use rand::rngs::StdRng;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::nn::{
    mean_bandwidth, mmd2_backward, mmd2_forward, variance_floor_backward, variance_floor_forward,
    Linear, MmdTape,
};
use crate::rl::core::{ActorCritic, Curiosity, InitialParams, Networks, Weights};
use crate::rl::latent::{
    ActorTape, CriticTape, EncoderPredictor, EncoderTape, LatentActor, LatentCritic, PredictorTape,
};
use crate::rl::memory::Memory;
use crate::rl::replay::Batch;
use crate::rl::seeds::Stream;
use crate::rl::td3::Td3Config;

pub use crate::rl::core::INTRINSIC_EPS;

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
    /// Updates over which β anneals linearly to 0 (ours; docs/design.md §4): update `u`
    /// weighs the bonus by `β · max(0, 1 − u / T)`, so that the curiosity that drives early
    /// exploration no longer pays for turning once the policy exploits. 0, the default, keeps
    /// β constant, the paper's bonus.
    #[serde(default)]
    pub beta_anneal: u64,
    /// Weight μ of a floor under the latent's spread (ours; docs/design.md §4): the encoder
    /// loss gains `μ · mean_j max(0, γ − σ_j)`, `σ_j` the batch's standard deviation of latent
    /// feature `j` and γ [`Self::latent_std_floor`] (VICReg's variance term), so that the
    /// latent cannot collapse to one point, which the paper's loss allows and our runs reach.
    /// 0, the default, is the paper's encoder loss.
    #[serde(default)]
    pub latent_variance_weight: f32,
    /// The floor γ under each latent feature's standard deviation (with
    /// [`Self::latent_variance_weight`] above 0).
    #[serde(default = "default_std_floor")]
    pub latent_std_floor: f32,
}

/// The default of [`Itd3Config::latent_std_floor`]: about the spread the latent of our
/// 128-wide run had at its widest (500k steps), before it collapsed.
fn default_std_floor() -> f32 {
    0.5
}

fn one() -> f32 {
    1.0
}

/// Our intrinsic normaliser decay (docs/design.md §4): a half-life of about 700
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
            beta_anneal: 0,
            latent_variance_weight: 0.0,
            latent_std_floor: default_std_floor(),
        }
    }
}

/// ITD3's networks: the encoder/predictor in one buffer, the latent-conditioned actor and
/// critics, and the MMD weight λ of the latent loss.
pub struct LatentNets {
    /// Layout of the encoder and predictor.
    pub ep: EncoderPredictor,
    /// Layout of the actor.
    pub actor: LatentActor,
    /// Layout of each critic.
    pub critic: LatentCritic,
    /// Width of a stored state: the observation, then any privileged columns, read by the
    /// critics' `[s, a]` layer only. The encoder and actor are handed whole states and read
    /// only the observation: a layer views the first `rows × inp` floats of its input
    /// ([`crate::nn::view`]), and in a column-major batch those are the first `inp` columns.
    pub state: usize,
    cfg: Itd3Config,
}

/// One shard's activations for [`LatentNets`].
pub struct LatentTapes {
    /// Online `E(s)`, `E(s')`, `P(z_s, a)`.
    enc_s: EncoderTape<f32>,
    enc_next: EncoderTape<f32>,
    pred: PredictorTape<f32>,
    /// Target-side `E_t(s')`, `P_t(E_t(s'), a')`, `π_t(s')`.
    enc_target: EncoderTape<f32>,
    pred_target: PredictorTape<f32>,
    actor_target: ActorTape<f32>,
    /// The policy's `π(s, z_s)` and `P(z_s, π)`.
    actor_pi: ActorTape<f32>,
    pred_pi: PredictorTape<f32>,
    critics: [CriticTape<f32>; 2],
    /// The latent loss's gradients `∂L/∂ẑ`, `∂L/∂z_s` for these rows: `(b, d)`.
    dzhat: Vec<f32>,
    dz: Vec<f32>,
    /// `∂Q₁/∂a` through `[s, a]` and through `P`: `(b, m)`.
    da: Vec<f32>,
}

/// The whole batch's latents and MMD buffers, gathered from the shards.
pub struct LatentWhole {
    zs: Vec<f32>,
    zhat: Vec<f32>,
    znext: Vec<f32>,
    dzhat: Vec<f32>,
    dz: Vec<f32>,
    mmd: MmdTape<f32>,
    std: Vec<f32>,
}

impl Networks for LatentNets {
    type Tapes = LatentTapes;
    type Whole = LatentWhole;

    fn tapes(&self, rows: usize) -> LatentTapes {
        let (e, p) = (&self.ep.encoder, &self.ep.predictor);
        let (d, m) = (self.cfg.latent, self.act_dim());
        LatentTapes {
            enc_s: EncoderTape::new(e, rows),
            enc_next: EncoderTape::new(e, rows),
            pred: PredictorTape::new(p, rows),
            enc_target: EncoderTape::new(e, rows),
            pred_target: PredictorTape::new(p, rows),
            actor_target: ActorTape::new(&self.actor, rows),
            actor_pi: ActorTape::new(&self.actor, rows),
            pred_pi: PredictorTape::new(p, rows),
            critics: [
                CriticTape::new(&self.critic, rows),
                CriticTape::new(&self.critic, rows),
            ],
            dzhat: vec![0.0; rows * d],
            dz: vec![0.0; rows * d],
            da: vec![0.0; rows * m],
        }
    }

    fn whole(&self, rows: usize) -> LatentWhole {
        let n = rows * self.cfg.latent;
        LatentWhole {
            zs: vec![0.0; n],
            zhat: vec![0.0; n],
            znext: vec![0.0; n],
            dzhat: vec![0.0; n],
            dz: vec![0.0; n],
            mmd: MmdTape::new(rows),
            std: vec![0.0; self.cfg.latent],
        }
    }

    fn obs_dim(&self) -> usize {
        self.state
    }

    fn act_dim(&self) -> usize {
        self.actor.l3.out
    }

    fn latents(&self, w: &Weights<'_>, rows: &Batch, t: &mut LatentTapes, err: &mut [f32]) {
        let (enc, pred) = (&self.ep.encoder, &self.ep.predictor);
        enc.forward(w.latent, &rows.obs, &mut t.enc_s, Par::Seq);
        // the one-step pair (s, a, s₊₁), also when s' is n steps on (docs/design.md §3)
        enc.forward(w.latent, rows.one_step_next(), &mut t.enc_next, Par::Seq);
        pred.forward(w.latent, &t.enc_s.z, &rows.act, &mut t.pred, Par::Seq);
        // e_i = Σ_j (ẑ[i, j] − z'[i, j])², column by column (the layout is (b, d))
        err.fill(0.0);
        let b = rows.rows;
        for (pc, zc) in t.pred.out.chunks_exact(b).zip(t.enc_next.z.chunks_exact(b)) {
            for ((e, &p), &z) in err.iter_mut().zip(pc).zip(zc) {
                *e += (p - z) * (p - z);
            }
        }
    }

    fn target_action(
        &self,
        w: &Weights<'_>,
        next_obs: &[f32],
        t: &mut LatentTapes,
        out: &mut [f32],
    ) {
        self.ep
            .encoder
            .forward(w.latent, next_obs, &mut t.enc_target, Par::Seq);
        self.actor.forward(
            w.actor,
            next_obs,
            &t.enc_target.z,
            &mut t.actor_target,
            Par::Seq,
        );
        out.copy_from_slice(&t.actor_target.out);
    }

    fn target_values(
        &self,
        w: &Weights<'_>,
        next_obs: &[f32],
        next_action: &[f32],
        t: &mut LatentTapes,
        q: [&mut [f32]; 2],
    ) {
        let zt = &t.enc_target.z;
        self.ep
            .predictor
            .forward(w.latent, zt, next_action, &mut t.pred_target, Par::Seq);
        let zsat = &t.pred_target.out;
        for ((critic, tape), q) in w.critics.iter().zip(&mut t.critics).zip(q) {
            self.critic
                .forward(critic, next_obs, next_action, zt, zsat, tape, Par::Seq);
            q.copy_from_slice(&tape.q);
        }
    }

    fn latent_loss(
        &self,
        tapes: &mut [&mut LatentTapes],
        w: &mut LatentWhole,
        full: usize,
        par: Par,
    ) -> Option<f32> {
        let d = self.cfg.latent;
        // gather the shards' rows into (B, d) matrices
        let mut start = 0;
        for t in tapes.iter() {
            let rows = t.dz.len() / d;
            for (dst, src) in [
                (&mut w.zs, &t.enc_s.z),
                (&mut w.zhat, &t.pred.out),
                (&mut w.znext, &t.enc_next.z),
            ] {
                for (j, col) in src.chunks_exact(rows).enumerate() {
                    dst[j * full + start..j * full + start + rows].copy_from_slice(col);
                }
            }
            start += rows;
        }
        // mean ‖ẑ − sg(z')‖² + λ MMD²(z_s, ẑ)
        let mut loss = 0.0;
        for ((dz, &zh), &zn) in w.dzhat.iter_mut().zip(&w.zhat).zip(&w.znext) {
            loss += (zh - zn) * (zh - zn);
            *dz = 2.0 * (zh - zn) / full as f32;
        }
        loss /= full as f32;
        w.dz.fill(0.0);
        let lambda = self.cfg.lambda;
        if lambda > 0.0 {
            let h = mean_bandwidth(&w.zs, &w.zhat, full);
            loss += lambda * mmd2_forward(&w.zs, &w.zhat, d, h, &mut w.mmd, par);
            mmd2_backward(
                &w.zs,
                &w.zhat,
                d,
                &mut w.mmd,
                lambda,
                &mut w.dz,
                &mut w.dzhat,
                par,
            );
        }
        // + μ mean_j max(0, γ − σ_j) over the online latents (ours; 0 by default)
        let mu = self.cfg.latent_variance_weight;
        if mu > 0.0 {
            let floor = self.cfg.latent_std_floor;
            loss += mu * variance_floor_forward(&w.zs, full, floor, &mut w.std);
            variance_floor_backward(&w.zs, full, floor, &w.std, mu, &mut w.dz);
        }
        // scatter the gradients back to the shards
        let mut start = 0;
        for t in tapes.iter_mut() {
            let rows = t.dz.len() / d;
            for (src, dst) in [(&w.dzhat, &mut t.dzhat), (&w.dz, &mut t.dz)] {
                for (j, col) in dst.chunks_exact_mut(rows).enumerate() {
                    col.copy_from_slice(&src[j * full + start..j * full + start + rows]);
                }
            }
            start += rows;
        }
        Some(loss)
    }

    fn critic_value(
        &self,
        critic: &[f32],
        i: usize,
        rows: &Batch,
        t: &mut LatentTapes,
        q: &mut [f32],
    ) {
        let tape = &mut t.critics[i];
        self.critic.forward(
            critic,
            &rows.obs,
            &rows.act,
            &t.enc_s.z,
            &t.pred.out,
            tape,
            Par::Seq,
        );
        q.copy_from_slice(&tape.q);
    }

    fn critic_gradient(
        &self,
        critic: &[f32],
        i: usize,
        t: &mut LatentTapes,
        dq: &[f32],
        g: &mut [f32],
    ) {
        self.critic
            .backward(critic, Some(g), &mut t.critics[i], dq, false, Par::Seq);
    }

    fn latent_gradient(&self, latent: &[f32], rows: &Batch, t: &mut LatentTapes, g: &mut [f32]) {
        let (enc, pred) = (&self.ep.encoder, &self.ep.predictor);
        let d = self.cfg.latent;
        pred.backward(latent, Some(g), &mut t.pred, &t.dzhat, 0..d, Par::Seq);
        let zd = t.dz.len();
        for (dz, &v) in t.dz.iter_mut().zip(&t.pred.dinput[..zd]) {
            *dz += v;
        }
        enc.backward(latent, g, &rows.obs, &mut t.enc_s, &t.dz, Par::Seq);
    }

    fn policy_value(&self, w: &Weights<'_>, obs: &[f32], t: &mut LatentTapes, q: &mut [f32]) {
        let zs = &t.enc_s.z;
        self.actor
            .forward(w.actor, obs, zs, &mut t.actor_pi, Par::Seq);
        self.ep
            .predictor
            .forward(w.latent, zs, &t.actor_pi.out, &mut t.pred_pi, Par::Seq);
        let tape = &mut t.critics[0];
        self.critic.forward(
            w.critics[0],
            obs,
            &t.actor_pi.out,
            zs,
            &t.pred_pi.out,
            tape,
            Par::Seq,
        );
        q.copy_from_slice(&tape.q);
    }

    fn policy_action<'t>(&self, t: &'t LatentTapes) -> &'t [f32] {
        &t.actor_pi.out
    }

    fn probe_value(
        &self,
        w: &Weights<'_>,
        obs: &[f32],
        action: &[f32],
        t: &mut LatentTapes,
        q: &mut [f32],
    ) {
        // the target-side predictor tape and the second critic's are free after step 6
        let zs = &t.enc_s.z;
        self.ep
            .predictor
            .forward(w.latent, zs, action, &mut t.pred_target, Par::Seq);
        let tape = &mut t.critics[1];
        for (i, critic) in w.critics.iter().enumerate() {
            self.critic
                .forward(critic, obs, action, zs, &t.pred_target.out, tape, Par::Seq);
            if i == 0 {
                q.copy_from_slice(&tape.q);
            } else {
                for (q, &q2) in q.iter_mut().zip(&tape.q) {
                    *q = q.min(q2);
                }
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn policy_gradient(
        &self,
        w: &Weights<'_>,
        obs: &[f32],
        t: &mut LatentTapes,
        dq: &[f32],
        pull: Option<&[f32]>,
        c: f32,
        g: &mut [f32],
        ds: Option<&mut [f32]>,
    ) {
        let tape = &mut t.critics[0];
        self.critic
            .backward(w.critics[0], None, tape, dq, true, Par::Seq);
        // ∂Q/∂a = through [s, a] + through z_sa = P(z_s, a); P's parameters get nothing
        let (d, m) = (self.cfg.latent, self.act_dim());
        self.ep.predictor.backward(
            w.latent,
            None,
            &mut t.pred_pi,
            tape.dzsa(),
            d..d + m,
            Par::Seq,
        );
        let (b, n) = (t.enc_s.z.len() / d, self.obs_dim());
        for (j, da) in t.da.chunks_exact_mut(b).enumerate() {
            let via_sa = &tape.dsa[(n + j) * b..(n + j + 1) * b];
            let via_p = &t.pred_pi.dinput[(d + j) * b..(d + j + 1) * b];
            for ((o, &x), &y) in da.iter_mut().zip(via_sa).zip(via_p) {
                *o = x + y;
            }
        }
        if let Some(pull) = pull {
            for (d, &p) in t.da.iter_mut().zip(pull) {
                *d += p;
            }
        }
        self.actor
            .backward(w.actor, g, obs, &mut t.actor_pi, &t.da, c, ds, Par::Seq);
    }

    fn act(&self, w: &Weights<'_>, obs: &[f32], t: &mut LatentTapes, action: &mut [f32]) {
        self.ep
            .encoder
            .forward(w.latent, obs, &mut t.enc_s, Par::Seq);
        self.actor
            .forward(w.actor, obs, &t.enc_s.z, &mut t.actor_pi, Par::Seq);
        action.copy_from_slice(&t.actor_pi.out);
    }
}

/// The ITD3 learner.
pub type Itd3 = ActorCritic<LatentNets>;

impl Itd3 {
    /// A freshly initialised learner on `threads` threads; `seed` fixes weights and noise.
    pub fn new(obs_dim: usize, act_dim: usize, cfg: Itd3Config, seed: u64, threads: usize) -> Self {
        Self::with_privileged(obs_dim, 0, act_dim, cfg, seed, threads)
    }

    /// [`Itd3::new`] whose critics' `[s, a]` layer also reads `privileged` columns stored
    /// after each observation's `obs_dim` (the encoder, predictor and actor never do).
    pub fn with_privileged(
        obs_dim: usize,
        privileged: usize,
        act_dim: usize,
        cfg: Itd3Config,
        seed: u64,
        threads: usize,
    ) -> Self {
        let (h, d) = (cfg.td3.hidden, cfg.latent);
        let mut rng = StdRng::seed_from_u64(crate::rl::seeds::stream(seed, Stream::Init, 0));
        // the actor's state: the observation and any memory (docs/design.md §3); the encoder
        // reads the observation alone
        let state = obs_dim + cfg.td3.recurrent_units;
        let nets = LatentNets {
            ep: EncoderPredictor::new(obs_dim, act_dim, h, d),
            actor: LatentActor::new(state, act_dim, h, d),
            critic: LatentCritic::new(state + privileged, act_dim, h, d),
            state: state + privileged,
            cfg,
        };
        let mut ep = vec![0.0; nets.ep.params];
        nets.ep.init(&mut ep, &mut rng);
        let mut actor = vec![0.0; nets.actor.params];
        nets.actor.init(&mut actor, &mut rng);
        let mut critic = || {
            let mut p = vec![0.0; nets.critic.params];
            nets.critic.init(&mut p, &mut rng);
            p
        };
        let critics = [critic(), critic()];
        let memory = (cfg.td3.recurrent_units > 0).then(|| {
            let units = cfg.td3.recurrent_units;
            let cell = Memory::new(obs_dim, privileged, units, cfg.td3.batch_size);
            let p = cell.init(&mut rng);
            (cell, p)
        });
        let init = InitialParams {
            latent: Some((ep, cfg.encoder_lr)),
            actor,
            critics,
            memory,
        };
        let curiosity = Curiosity {
            beta: cfg.beta,
            decay: cfg.intrinsic_max_decay,
            anneal: cfg.beta_anneal,
        };
        ActorCritic::from_parts(nets, init, cfg.td3, Some(curiosity), seed, threads)
    }

    /// The configuration.
    pub fn config(&self) -> &Itd3Config {
        &self.nets.cfg
    }

    /// The encoder/predictor buffer (parameters, target, optimiser).
    pub fn encoder_predictor(&self) -> &[f32] {
        self.latent.as_ref().map_or(&[], |l| l.params.as_slice())
    }

    /// The inference layers (encoder W1-W3, then actor A0-A3) as `(layer, parameter buffer)`,
    /// in weight-file order.
    pub fn inference_layers(&self) -> Vec<(Linear, &[f32])> {
        let e = &self.nets.ep.encoder;
        let ep = self.encoder_predictor();
        let mut v: Vec<(Linear, &[f32])> =
            [e.l1, e.l2, e.l3].into_iter().map(|l| (l, ep)).collect();
        v.extend(
            self.nets
                .actor
                .layers()
                .into_iter()
                .map(|l| (l, self.actor.params.as_slice())),
        );
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::agent::{Agent, Policy};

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

    /// The variance floor (ours) changes the encoder's update, and in that update nothing
    /// else: the critics and the actor read the latents of before the step.
    #[test]
    fn a_variance_floor_moves_the_encoder_only() {
        assert_eq!(
            Itd3Config::default().latent_variance_weight,
            0.0,
            "off by default"
        );
        let one_update = |weight| {
            let mut cfg = small();
            cfg.latent_variance_weight = weight;
            cfg.latent_std_floor = 5.0;
            let mut agent = Itd3::new(5, 2, cfg, 6, 1);
            agent.update(&batch(0));
            let latent = agent.latent.as_ref().map(|l| l.params.clone());
            (latent, agent.critics[0].params.clone())
        };
        let (paper, with) = (one_update(0.0), one_update(1.0));
        assert_ne!(with.0, paper.0, "the floor moves the encoder");
        assert_eq!(with.1, paper.1, "the critics' step is the same");
    }

    /// ITD3's action search reads the latent networks on spare tapes: with weight 0 an
    /// update is the one without a search, bit for bit; with weight 1 the actor moves
    /// differently.
    #[test]
    fn an_action_search_of_weight_zero_is_plain_itd3() {
        let run = |action_search, search_weight| {
            let mut cfg = small();
            cfg.td3.action_search = action_search;
            cfg.td3.search_weight = search_weight;
            let mut agent = Itd3::new(5, 2, cfg, 6, 1);
            for k in 0..6 {
                agent.update(&batch(k));
            }
            let latent = agent.latent.as_ref().map(|l| l.params.clone());
            (
                agent.actor.params.clone(),
                agent.critics[0].params.clone(),
                latent,
            )
        };
        let plain = run(0, 1.0);
        assert_eq!(run(8, 0.0), plain);
        assert_ne!(run(8, 1.0).0, plain.0);
    }

    /// Privileged columns after the observation widen the critics' `[s, a]` layer only: the
    /// latent networks and the actor keep the observation's width, their updates never read
    /// the columns, and the action does not depend on them.
    #[test]
    fn privileged_columns_reach_only_the_critics() {
        let update = |tail: f32| {
            let mut agent = Itd3::with_privileged(5, 3, 2, small(), 3, 1);
            assert_eq!(agent.nets.critic.l0.inp, 5 + 3 + 2);
            assert_eq!(agent.nets.actor.l0.inp, 5);
            let mut rng = StdRng::seed_from_u64(7);
            let mut b = Batch::new(12, 8, 2);
            for v in [&mut b.obs, &mut b.act, &mut b.rew, &mut b.next_obs] {
                v.iter_mut()
                    .for_each(|x| *x = rand::Rng::random_range(&mut rng, -1.0..1.0));
            }
            // the privileged columns are the last 3 × 12 of each state buffer
            b.obs[60..].fill(tail);
            b.next_obs[60..].fill(-tail);
            for _ in 0..4 {
                agent.update(&b);
            }
            let (mut a0, mut a1) = ([0.0; 2], [0.0; 2]);
            let state = |t: f32| [0.1, -0.4, 0.7, 0.2, -0.3, t, t, t];
            agent.act(&state(-1.0), &mut a0);
            agent.act(&state(1.0), &mut a1);
            assert_eq!(a0, a1);
            (
                agent.encoder_predictor().to_vec(),
                agent.critics[0].params.clone(),
            )
        };
        let (a, b) = (update(0.5), update(-0.5));
        // the latent networks' update never read the privileged columns; the critics' did
        assert_eq!(a.0, b.0);
        assert_ne!(a.1, b.1);
    }

    /// With n-step transitions the encoder and predictor learn from the one-step pair
    /// `(s, a, s₊₁)`: their update reads the batch's `step_obs`, never its `s'`, and a batch
    /// without `step_obs` is the one whose `s'` is that state.
    #[test]
    fn the_latent_model_learns_from_the_one_step_pair() {
        let update = |b: &Batch| {
            let mut agent = Itd3::new(5, 2, small(), 3, 1);
            for _ in 0..3 {
                agent.update(b);
            }
            (
                agent.encoder_predictor().to_vec(),
                agent.critics[0].params.clone(),
            )
        };
        let one_step = batch(0);
        let mut kept = one_step.clone();
        kept.step_obs = one_step.next_obs.clone();
        assert_eq!(
            update(&kept),
            update(&one_step),
            "the same pairs, the same bits"
        );
        // s' three steps on: the critics' target moves, the latent model does not
        let mut n_step = kept.clone();
        n_step.next_obs = batch(1).next_obs;
        let (base, moved) = (update(&kept), update(&n_step));
        assert_eq!(moved.0, base.0);
        assert_ne!(moved.1, base.1);
        // and another one-step state does move it
        let mut other = kept.clone();
        other.step_obs = batch(2).next_obs;
        assert_ne!(update(&other).0, base.0);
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
        let (ep0, actor0) = (
            agent.encoder_predictor().to_vec(),
            agent.actor.params.clone(),
        );
        for k in 0..4 {
            agent.update(&batch(k));
        }
        assert_eq!(agent.encoder_predictor(), ep0);
        assert_ne!(agent.actor.params, actor0);
        // with a learning rate, the encoder loss does move them
        let mut agent = Itd3::new(5, 2, small(), 3, 1);
        agent.update(&batch(0));
        assert_ne!(agent.encoder_predictor(), ep0);
    }

    /// The policy average follows the deployed networks (the latent networks and the actor)
    /// at its rate after every actor update, never feeds back into learning, and is what the
    /// agent acts with while swapped in; a checkpoint carries it, and one without it is refused.
    #[test]
    fn a_policy_average_follows_the_deployed_networks_and_never_feeds_back() {
        let rate = 0.25;
        let averaged = Itd3Config {
            td3: Td3Config {
                policy_average: rate,
                ..small().td3
            },
            ..small()
        };
        let (mut plain, mut avg) = (
            Itd3::new(5, 2, small(), 3, 1),
            Itd3::new(5, 2, averaged, 3, 1),
        );
        assert!(
            plain.actor.average.is_empty() && plain.latent.as_ref().unwrap().average.is_empty()
        );
        let mut want_actor = avg.actor.params.clone();
        let mut want_latent = avg.encoder_predictor().to_vec();
        for k in 0..6 {
            plain.update(&batch(k));
            let stats = avg.update(&batch(k));
            if stats.actor_loss.is_some() {
                for (w, &p) in want_actor.iter_mut().zip(&avg.actor.params) {
                    *w += rate * (p - *w);
                }
                for (w, &p) in want_latent.iter_mut().zip(avg.encoder_predictor()) {
                    *w += rate * (p - *w);
                }
            }
        }
        assert_eq!(
            avg.actor.params, plain.actor.params,
            "no feedback into learning"
        );
        assert_eq!(avg.critics[1].params, plain.critics[1].params);
        assert_eq!(avg.encoder_predictor(), plain.encoder_predictor());
        assert_eq!(avg.actor.average, want_actor);
        assert_eq!(avg.latent.as_ref().unwrap().average, want_latent);
        assert_ne!(want_actor, avg.actor.params);

        // swapped in, the agent acts as one whose parameters are the average
        let obs = [0.3, -0.2, 0.9, 0.1, -0.5];
        let mut by_hand = Itd3::new(5, 2, small(), 3, 1);
        by_hand.actor.params = want_actor.clone();
        by_hand.latent.as_mut().unwrap().params = want_latent.clone();
        let (mut a, mut b, mut online) = ([0.0; 2], [0.0; 2], [0.0; 2]);
        by_hand.act(&obs, &mut b);
        plain.act(&obs, &mut online);
        avg.swap_deployed();
        avg.act(&obs, &mut a);
        assert_eq!(a, b);
        assert_ne!(a, online);
        avg.swap_deployed();
        avg.act(&obs, &mut a);
        assert_eq!(a, online, "a second swap restores the online parameters");
        plain.swap_deployed();
        plain.act(&obs, &mut b);
        assert_eq!(b, online, "without an average, nothing to swap");

        let mut resumed = Itd3::new(5, 2, averaged, 3, 1);
        resumed.restore(avg.snapshot()).unwrap();
        assert_eq!(resumed.actor.average, want_actor);
        let e = resumed.restore(plain.snapshot()).unwrap_err();
        assert!(e.contains("policy_average"), "{e}");
    }

    #[test]
    fn a_td3_checkpoint_is_refused_by_name() {
        let td3 = crate::rl::td3::Td3::new(5, 2, small().td3, 1, 1).snapshot();
        let e = Itd3::new(5, 2, small(), 1, 1).restore(td3).unwrap_err();
        assert!(e.contains("not an ITD3 checkpoint"), "{e}");
        let mut agent = Itd3::new(5, 2, small(), 1, 1);
        let mut state = agent.snapshot();
        state.intrinsic_max = 3.5;
        agent.restore(state).unwrap();
        assert_eq!(agent.intrinsic_max, 3.5, "the normaliser is training state");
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

    /// With `beta_anneal = T` the bonus of update `u` is the constant-β bonus times
    /// `1 − u / T`, and 0 from update `T` on: the latent networks learn from their own loss,
    /// so both agents see the same errors and normaliser.
    #[test]
    fn an_annealed_bonus_falls_linearly_to_zero() {
        let mut constant = Itd3::new(5, 2, small(), 3, 1);
        let annealed_cfg = Itd3Config {
            beta_anneal: 4,
            ..small()
        };
        let mut annealed = Itd3::new(5, 2, annealed_cfg, 3, 1);
        for u in 0..7u64 {
            let c = constant.update(&batch(u)).intrinsic_mean.unwrap();
            let a = annealed.update(&batch(u)).intrinsic_mean.unwrap();
            assert_eq!(constant.intrinsic_max, annealed.intrinsic_max, "update {u}");
            assert!(c > 0.0, "update {u}: the constant bonus is alive");
            let left = (1.0 - u as f32 / 4.0).max(0.0);
            if left == 0.0 {
                assert_eq!(a, 0.0, "update {u}: annealed away");
            } else {
                let want = c * left;
                assert!(
                    (a - want).abs() <= 1e-5 * want,
                    "update {u}: {a} against {want}"
                );
            }
        }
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
            (
                agent.actor.params.clone(),
                agent.latent.as_ref().unwrap().target.clone(),
                losses,
            )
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

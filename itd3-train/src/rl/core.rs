//! The actor-critic core that TD3 and ITD3 share (docs/design.md §3): clipped double-Q, target
//! policy smoothing, delayed policy and target updates, one snapshot format and one parallel
//! strategy. What the two algorithms differ in, the networks and ITD3's latent parts, is a
//! [`Networks`] implementation: [`crate::rl::td3::PlainNets`] or [`crate::rl::itd3::LatentNets`].
//!
//! One update, in order (steps the networks leave empty are marked ITD3):
//! 1. (ITD3) online latents `z_s = E(s)`, `ẑ = P(z_s, a)`, `z' = E(s')` and each row's
//!    prediction error `e`;
//! 2. target action `a' = clip(π_t(s') + clip(ε, −c, c), −1, 1)`, `ε ~ N(0, σ)`;
//! 3. (ITD3) the intrinsic reward `β e / (M + 1e-8)` with `M ← max(ρ M, max e)`, added to `r`;
//! 4. TD target `y = R + γ^h (1 − terminal) min_i Q_t,i(s', a')` (`h` the transition's
//!    horizon, 1 unless n-step returns), the bootstrapped value
//!    clipped to the range of targets seen so far when `value_clip_every > 0` ([`ValueRange`]);
//! 5. (ITD3) the latent loss over the whole batch (the MMD term couples every row);
//! 6. critic regression on `mean (Q_i(s, a) − y)²`, one Adam step per critic;
//!    (ITD3) the latent loss's gradient, taken in the same pass;
//! 7. every `policy_delay` updates, the actor ascends `Q₁(s, π(s))` (through the updated Q₁)
//!    plus the saturation penalty, and with an action search (`action_search > 0`, ours) is
//!    also pulled towards the best of `K` sampled actions by `min(Q₁, Q₂)`
//!    ([`Networks::probe_value`]), one Adam step;
//! 8. (ITD3) one Adam step of the latent networks, last, so every earlier step saw the latents
//!    as they were at the start of the update;
//! 9. every `policy_delay` updates, every target copy moves by τ, and with a policy average
//!    (`policy_average > 0`, ours) the average of the deployed networks (ITD3's latent
//!    networks and the actor) moves towards them by that rate: [`Agent::swap_deployed`].
//!
//! With a learned memory ([`crate::rl::memory`], ours) the cell runs over the batch's windows
//! first and each row's state is joined to its `s` and `s'` as extra columns, which every
//! step above reads as part of the state; after step 7 the actor's loss flows back from
//! those columns through time into the cell, which takes its Adam step with the actor's.
//!
//! **Parallel strategy:** the batch is split into one shard of rows per thread. Every per-row
//! step runs on all shards at once, each matmul single-threaded (which uses small matmuls far
//! better than splitting them); each shard's gradients are normalised by the full batch size,
//! so their sum, taken inside the Adam step, is the full-batch gradient. The only whole-batch
//! steps are the reductions between shard phases: the normaliser `M` and ITD3's MMD, whose
//! kernel matrices are computed in one block per thread. Results are deterministic for a given
//! seed and thread count, and one thread gives the whole-batch update exactly.

use faer::Par;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::nn::adam::{soft_update, Adam};
use crate::nn::GruTape;
use crate::rl::agent::{Agent, Policy, UpdateStats};
use crate::rl::memory::{join_one, Memory};
use crate::rl::replay::{split_rows, Batch, SequenceSpec};
use crate::rl::seeds::Stream;
use crate::rl::td3::{Td3Config, SEARCH_SIGMA};

/// Floor of the intrinsic reward's normaliser `M₀` and of its denominator.
pub const INTRINSIC_EPS: f32 = 1e-8;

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
    /// Slow average of the parameters, the policy validation and export read with a policy
    /// average (`agent.td3.policy_average`; docs/design.md §3); empty without one, and always
    /// for the critics, which are never deployed.
    pub average: Vec<f32>,
}

impl Trainable {
    /// Initialised parameters, target equal to them, fresh optimiser, no average.
    pub fn new(params: Vec<f32>, lr: f32) -> Self {
        Self {
            target: params.clone(),
            adam: Adam::new(params.len(), lr),
            average: Vec::new(),
            params,
        }
    }

    /// The same, with an average starting at the initial parameters.
    fn averaged(params: Vec<f32>, lr: f32) -> Self {
        Self {
            average: params.clone(),
            ..Self::new(params, lr)
        }
    }

    /// Swaps the parameters with their average (a second call swaps them back); without an
    /// average, nothing.
    fn swap_average(&mut self) {
        if !self.average.is_empty() {
            std::mem::swap(&mut self.params, &mut self.average);
        }
    }

    /// Refuses a restored network whose parameters, target or optimiser moments differ in
    /// size from this one's.
    fn check_same_shape(&self, restored: &Trainable) -> Result<(), String> {
        let want = self.params.len();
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
        let (have, want) = (restored.average.len(), self.average.len());
        if have != want {
            return Err(format!(
                "checkpoint network has {have} averaged parameters, the configuration gives \
                 {want} (agent.td3.policy_average differs)"
            ));
        }
        Ok(())
    }
}

/// An agent's learnable state: every network (parameters, target, optimiser), the update
/// count (which seeds the target noise), for ITD3 the intrinsic reward's normaliser, and the
/// value clipping's range.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AgentState {
    /// Networks in a fixed order (TD3: actor, critics; ITD3: encoder/predictor, actor, critics).
    pub nets: Vec<Trainable>,
    /// Updates done.
    pub updates: u64,
    /// ITD3's normaliser `M` of the predictor error (0 for TD3).
    pub intrinsic_max: f32,
    /// The value clipping's range and extremes seen.
    pub value_range: ValueRange,
    /// With a learned memory, the acting policy's state in the episode in progress (the
    /// memory's network is the last of `nets`); empty without one.
    #[serde(default)]
    pub memory_state: Vec<f32>,
}

/// Value clipping, from TD7 (Fujimoto et al. 2023; docs/design.md §3): the bootstrapped value
/// `min_i Q_t,i(s', a')` of the TD target is clipped to `[lo, hi]`, the extremes of every TD
/// target computed up to the last refresh (every `value_clip_every` updates). A critic that
/// starts to extrapolate beyond any return the data has shown then cannot feed its error back
/// into its own targets: the bound grows only as fast as the rewards allow
/// (`hi ← max(hi, r + γ hi)` per refresh), not geometrically.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValueRange {
    /// Lower end of the range in force.
    pub lo: f32,
    /// Upper end of the range in force.
    pub hi: f32,
    /// Least TD target seen so far.
    pub seen_lo: f32,
    /// Greatest TD target seen so far.
    pub seen_hi: f32,
}

impl ValueRange {
    /// Before the first refresh the range is `[0, 0]`, as in TD7.
    pub const START: ValueRange = ValueRange {
        lo: 0.0,
        hi: 0.0,
        seen_lo: f32::INFINITY,
        seen_hi: f32::NEG_INFINITY,
    };

    /// `q` clipped to the range in force (NaN stays NaN; never panics).
    fn clip(&self, q: f32) -> f32 {
        q.max(self.lo).min(self.hi)
    }

    /// Takes the extremes seen as the range in force (if any target has been seen).
    fn refresh(&mut self) {
        if self.seen_lo <= self.seen_hi {
            (self.lo, self.hi) = (self.seen_lo, self.seen_hi);
        }
    }
}

/// The curiosity bonus of ITD3 (docs/design.md §4): weight β, normaliser decay ρ and the
/// updates over which β anneals to 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Curiosity {
    /// Weight β of the normalised prediction error.
    pub beta: f32,
    /// Per-update decay ρ of the normaliser `M ← max(ρ M, max e)` (1: a running maximum).
    pub decay: f32,
    /// Updates `T` over which β falls linearly to 0 (ours; [`Self::weight`]); 0 keeps β
    /// constant, the paper's bonus.
    pub anneal: u64,
}

impl Curiosity {
    /// The weight of the bonus at update `u` (counted from 0): β, or with an anneal
    /// `β · max(0, 1 − u / T)`.
    pub fn weight(&self, u: u64) -> f32 {
        if self.anneal == 0 {
            return self.beta;
        }
        let left = 1.0 - u as f64 / self.anneal as f64;
        (self.beta as f64 * left.max(0.0)) as f32
    }
}

/// One view of every network's parameters: the online ones or the target copies.
#[derive(Clone, Copy)]
pub struct Weights<'a> {
    /// The latent networks' buffer (ITD3's encoder/predictor; empty for TD3).
    pub latent: &'a [f32],
    /// The actor's.
    pub actor: &'a [f32],
    /// Each critic's.
    pub critics: [&'a [f32]; 2],
}

/// What distinguishes an algorithm inside the core: its actor and critics, and the latent
/// networks that feed them (none for TD3). Every method works on one shard's rows and writes
/// into that shard's [`Networks::Tapes`]; a method the algorithm has no use for does nothing.
pub trait Networks: Sync {
    /// One shard's activations and input gradients.
    type Tapes: Send + Sync;
    /// Buffers of the whole-batch latent step.
    type Whole: Send;

    /// Buffers for a shard of `rows` rows.
    fn tapes(&self, rows: usize) -> Self::Tapes;
    /// Buffers for the whole-batch step over `rows` rows.
    fn whole(&self, rows: usize) -> Self::Whole;
    /// Observation width `n`.
    fn obs_dim(&self) -> usize;
    /// Action width `m`.
    fn act_dim(&self) -> usize;

    /// Step 1: online latents of the shard's rows, and each row's prediction error into `err`.
    fn latents(&self, online: &Weights<'_>, rows: &Batch, t: &mut Self::Tapes, err: &mut [f32]);
    /// Step 2: the target policy's action `π_t(s')` into `next_action`.
    fn target_action(
        &self,
        target: &Weights<'_>,
        next_obs: &[f32],
        t: &mut Self::Tapes,
        next_action: &mut [f32],
    );
    /// Step 4: `Q_t,i(s', a')` of both target critics into `q`.
    fn target_values(
        &self,
        target: &Weights<'_>,
        next_obs: &[f32],
        next_action: &[f32],
        t: &mut Self::Tapes,
        q: [&mut [f32]; 2],
    );
    /// Step 5 over all shards' tapes (in row order): the latent loss, with its gradients left
    /// in the tapes; `full` is the batch size. `None` when there are no latent networks.
    fn latent_loss(
        &self,
        tapes: &mut [&mut Self::Tapes],
        whole: &mut Self::Whole,
        full: usize,
        par: Par,
    ) -> Option<f32>;
    /// Step 6: `Q_i(s, a)` of online critic `i` into `q`, kept on the tape for the backward pass.
    fn critic_value(
        &self,
        critic: &[f32],
        i: usize,
        rows: &Batch,
        t: &mut Self::Tapes,
        q: &mut [f32],
    );
    /// Step 6: adds critic `i`'s parameter gradient for `dq = ∂L/∂Q` into `g`.
    fn critic_gradient(
        &self,
        critic: &[f32],
        i: usize,
        t: &mut Self::Tapes,
        dq: &[f32],
        g: &mut [f32],
    );
    /// Step 6: adds the latent loss's parameter gradient into `g`.
    fn latent_gradient(&self, latent: &[f32], rows: &Batch, t: &mut Self::Tapes, g: &mut [f32]);
    /// Step 7: `Q₁(s, π(s))` into `q`, kept on the tape.
    fn policy_value(&self, online: &Weights<'_>, obs: &[f32], t: &mut Self::Tapes, q: &mut [f32]);
    /// Step 7: the policy's action `π(s)` of the latest [`Networks::policy_value`]: `(b, m)`.
    fn policy_action<'t>(&self, t: &'t Self::Tapes) -> &'t [f32];
    /// Step 7 with an action search: `min(Q₁, Q₂)(s, a)` of the online critics at actions
    /// `a: (b, m)` into `q`, on buffers that leave the tape of [`Networks::policy_value`] as it
    /// was.
    fn probe_value(
        &self,
        online: &Weights<'_>,
        obs: &[f32],
        action: &[f32],
        t: &mut Self::Tapes,
        q: &mut [f32],
    );
    /// Step 7: adds the actor's gradient for `dq = ∂L/∂Q₁`, plus `pull = ∂L/∂π(s)` of any
    /// other actor loss, plus the saturation penalty `c Σ u²` on its pre-tanh outputs into
    /// `g`, and (if given) the same loss's gradient in the actor's input state into `ds`
    /// (`(b, inputs)`, for a learned memory to train through); no other network gets a
    /// gradient.
    #[allow(clippy::too_many_arguments)]
    fn policy_gradient(
        &self,
        online: &Weights<'_>,
        obs: &[f32],
        t: &mut Self::Tapes,
        dq: &[f32],
        pull: Option<&[f32]>,
        c: f32,
        g: &mut [f32],
        ds: Option<&mut [f32]>,
    );
    /// The deterministic action `π(s)` for one observation, on a one-row tape.
    fn act(&self, online: &Weights<'_>, obs: &[f32], t: &mut Self::Tapes, action: &mut [f32]);
}

/// One thread's rows of the batch, with their activations, gradients and partial sums.
struct Shard<T> {
    batch: Batch,
    tapes: T,
    /// Target-policy noise for these rows, then the target action `a'`: `(b, m)`.
    noise: Vec<f32>,
    next_action: Vec<f32>,
    /// Prediction error (ITD3): `(b)`.
    err: Vec<f32>,
    /// `Q_t,i(s', a')`, the TD target `y`, `Q` of the critic being fitted, `∂L/∂Q`: `(b)`.
    target_q: [Vec<f32>; 2],
    y: Vec<f32>,
    q: Vec<f32>,
    dq: Vec<f32>,
    critic_grads: [Vec<f32>; 2],
    actor_grad: Vec<f32>,
    latent_grad: Vec<f32>,
    /// With a learned memory, the actor loss's gradient in the actor's input state,
    /// `(b, inputs)`; empty without one.
    d_state: Vec<f32>,
    /// The action search's draws for these rows `(k, b, m)`, `min(Q₁, Q₂)` at `π(s)`, a
    /// candidate and its value, the best action so far and its value, and the pull
    /// `∂L/∂π(s)` towards it: empty without a search.
    search_noise: Vec<f32>,
    policy_q: Vec<f32>,
    candidate: Vec<f32>,
    candidate_q: Vec<f32>,
    best: Vec<f32>,
    best_q: Vec<f32>,
    pull: Vec<f32>,
    /// Rows where a candidate beat `π(s)`.
    improved: usize,
    /// Sums over the rows: squared errors of each critic, Q₁, y, bonus, Q₁(s, π(s)); max Q₁.
    sq_err: [f32; 2],
    q_sum: f32,
    y_sum: f32,
    q_max: f32,
    bonus_sum: f32,
    actor_q_sum: f32,
}

impl<T> Shard<T> {
    fn new(tapes: T, rows: usize, n: usize, m: usize, lens: [usize; 3], search: usize) -> Self {
        let [latent, actor, critic] = lens;
        let col = || vec![0.0; rows];
        let searched = |len: usize| {
            if search > 0 {
                vec![0.0; len]
            } else {
                Vec::new()
            }
        };
        Self {
            batch: Batch::new(rows, n, m),
            tapes,
            noise: vec![0.0; rows * m],
            next_action: vec![0.0; rows * m],
            err: col(),
            target_q: [col(), col()],
            y: col(),
            q: col(),
            dq: col(),
            critic_grads: [vec![0.0; critic], vec![0.0; critic]],
            actor_grad: vec![0.0; actor],
            latent_grad: vec![0.0; latent],
            d_state: Vec::new(),
            search_noise: searched(search * rows * m),
            policy_q: searched(rows),
            candidate: searched(rows * m),
            candidate_q: searched(rows),
            best: searched(rows * m),
            best_q: searched(rows),
            pull: searched(rows * m),
            improved: 0,
            sq_err: [0.0; 2],
            q_sum: 0.0,
            y_sum: 0.0,
            q_max: f32::NEG_INFINITY,
            bonus_sum: 0.0,
            actor_q_sum: 0.0,
        }
    }
}

/// The action search of one shard (step 7): each row's best action by `min(Q₁, Q₂)` among
/// `π(s)` and `search` candidates into `best` and `best_q`, and the number of rows where a
/// candidate beat `π(s)` (the rows the actor is pulled in) into `improved`.
fn action_search<N: Networks>(
    nets: &N,
    on: &Weights<'_>,
    s: &mut Shard<N::Tapes>,
    search: usize,
    m: usize,
) {
    let rows = s.batch.rows;
    s.best.copy_from_slice(nets.policy_action(&s.tapes));
    nets.probe_value(on, &s.batch.obs, &s.best, &mut s.tapes, &mut s.policy_q);
    s.best_q.copy_from_slice(&s.policy_q);
    for k in 0..search {
        let draw = &s.search_noise[k * rows * m..(k + 1) * rows * m];
        let pi = nets.policy_action(&s.tapes);
        for ((c, &d), &p) in s.candidate.iter_mut().zip(draw).zip(pi) {
            *c = if k < search / 2 {
                (p + d).clamp(-1.0, 1.0)
            } else {
                d
            };
        }
        nets.probe_value(
            on,
            &s.batch.obs,
            &s.candidate,
            &mut s.tapes,
            &mut s.candidate_q,
        );
        let rows_q = s.candidate_q.iter().zip(s.best_q.iter_mut()).enumerate();
        for (i, (&q, best_q)) in rows_q {
            if q > *best_q {
                *best_q = q;
                for j in 0..m {
                    s.best[j * rows + i] = s.candidate[j * rows + i];
                }
            }
        }
    }
    // the best value only ever rises strictly: above π(s)'s where a candidate beat it
    s.improved = s
        .best_q
        .iter()
        .zip(&s.policy_q)
        .filter(|(b, p)| b > p)
        .count();
}

/// Runs `f` on every shard, in parallel when there is more than one.
fn for_each_shard<S: Send>(shards: &mut [S], f: impl Fn(&mut S) + Sync + Send) {
    if shards.len() > 1 {
        use rayon::prelude::*;
        shards.par_iter_mut().for_each(f);
    } else {
        shards.iter_mut().for_each(f);
    }
}

/// The shared learner: TD3 is `ActorCritic<PlainNets>`, ITD3 `ActorCritic<LatentNets>`.
pub struct ActorCritic<N: Networks> {
    cfg: Td3Config,
    curiosity: Option<Curiosity>,
    /// The networks' shapes.
    pub nets: N,
    /// The latent networks' parameters and state (ITD3's encoder/predictor).
    pub latent: Option<Trainable>,
    /// Actor parameters and state.
    pub actor: Trainable,
    /// Both critics' parameters and state.
    pub critics: [Trainable; 2],
    /// The learned memory, if any (docs/design.md §3).
    pub recurrence: Option<Recurrence>,
    /// Updates done.
    pub updates: u64,
    /// The normaliser `M` of the prediction error (training state: checkpointed).
    pub intrinsic_max: f32,
    /// The value clipping's state (checkpointed; unused when `value_clip_every` is 0).
    pub value_range: ValueRange,
    /// Seed of the target-noise stream (drawn per update).
    seed: u64,
    target_noise: Normal<f32>,
    noise: Vec<f32>,
    /// The action search's draws of one update for the whole batch, `(k, B, m)` (empty
    /// without a search).
    search_draws: Vec<f32>,
    shards: Vec<Shard<N::Tapes>>,
    whole: N::Whole,
    act_tapes: N::Tapes,
}

/// Initial parameters: the latent networks' (if any), the actor's, each critic's, and the
/// learned memory's (if any).
pub struct InitialParams {
    /// The latent buffer and its learning rate.
    pub latent: Option<(Vec<f32>, f32)>,
    /// The actor's.
    pub actor: Vec<f32>,
    /// Each critic's.
    pub critics: [Vec<f32>; 2],
    /// The memory's cell and parameters (trained at the actor's learning rate).
    pub memory: Option<(Memory, Vec<f32>)>,
}

/// A learned memory inside the learner: its cell, its network (deployed with the actor, and
/// trained with it), and its buffers.
pub struct Recurrence {
    /// The cell.
    pub memory: Memory,
    /// Its parameters, optimiser and (with a policy average) average. Its target copy is not
    /// used: the TD target reads the online cell's state ([`crate::rl::memory`]).
    pub net: Trainable,
    /// The batch with each row's memory joined to its states.
    joined: Batch,
    /// `∂L/∂h_t` of every row, `(B, H)`, and the cell's parameter gradient.
    dh: Vec<f32>,
    grad: Vec<f32>,
    /// The acting policy's state in the episode in progress, its one-step tape, and the
    /// observation joined with it.
    state: Vec<f32>,
    tape: GruTape<f32>,
    joined_obs: Vec<f32>,
}

impl Recurrence {
    fn new(memory: Memory, net: Trainable, m: usize) -> Self {
        let (rows, units) = (memory.rows(), memory.units());
        Self {
            joined: Batch::new(rows, memory.state_width(), m),
            dh: vec![0.0; rows * units],
            grad: vec![0.0; net.params.len()],
            state: vec![0.0; units],
            tape: memory.step_tape(),
            joined_obs: vec![0.0; memory.state_width()],
            memory,
            net,
        }
    }

    /// How the replay must draw this learner's batches.
    pub fn spec(&self, cfg: &Td3Config, n_step: usize) -> SequenceSpec {
        SequenceSpec {
            block: cfg.recurrent_block,
            burn_in: cfg.recurrent_burn_in,
            lookahead: n_step.max(1) - 1,
        }
    }
}

impl<N: Networks> ActorCritic<N> {
    /// A learner over `nets` starting from `init`, its batch split across `threads` shards;
    /// `seed` fixes the target noise.
    pub fn from_parts(
        nets: N,
        init: InitialParams,
        cfg: Td3Config,
        curiosity: Option<Curiosity>,
        seed: u64,
        threads: usize,
    ) -> Self {
        // the deployed networks carry an average with a policy average
        let deployed = if cfg.policy_average > 0.0 {
            Trainable::averaged
        } else {
            Trainable::new
        };
        let latent = init.latent.map(|(p, lr)| deployed(p, lr));
        let actor = deployed(init.actor, cfg.actor_lr);
        let [c0, c1] = init.critics;
        let critics = [
            Trainable::new(c0, cfg.critic_lr),
            Trainable::new(c1, cfg.critic_lr),
        ];
        let (n, m) = (nets.obs_dim(), nets.act_dim());
        let recurrence = init
            .memory
            .map(|(memory, p)| Recurrence::new(memory, deployed(p, cfg.actor_lr), m));
        let lens = [
            latent.as_ref().map_or(0, |l| l.params.len()),
            actor.params.len(),
            critics[0].params.len(),
        ];
        let inputs = n - recurrence.as_ref().map_or(0, |r| r.memory.privileged);
        let shards = split_rows(cfg.batch_size, threads.max(1))
            .into_iter()
            .map(|(_, rows)| {
                let mut s = Shard::new(nets.tapes(rows), rows, n, m, lens, cfg.action_search);
                if recurrence.is_some() {
                    s.d_state = vec![0.0; rows * inputs];
                }
                s
            })
            .collect();
        // a validated configuration has a finite σ ≥ 0; anything else gets no noise
        let no_noise = Normal::new(0.0, 0.0).expect("σ = 0 is a valid normal");
        Self {
            target_noise: Normal::new(0.0, cfg.policy_noise).unwrap_or(no_noise),
            whole: nets.whole(cfg.batch_size),
            act_tapes: nets.tapes(1),
            noise: vec![0.0; cfg.batch_size * m],
            search_draws: vec![0.0; cfg.action_search * cfg.batch_size * m],
            shards,
            nets,
            cfg,
            curiosity,
            latent,
            actor,
            critics,
            recurrence,
            updates: 0,
            intrinsic_max: INTRINSIC_EPS,
            value_range: ValueRange::START,
            seed,
        }
    }

    /// The TD3 hyper-parameters.
    pub fn td3_config(&self) -> &Td3Config {
        &self.cfg
    }

    /// The networks in checkpoint order: the latent networks (if any), actor, critics, the
    /// memory (if any).
    fn networks(&self) -> impl Iterator<Item = &Trainable> {
        self.latent
            .iter()
            .chain([&self.actor, &self.critics[0], &self.critics[1]])
            .chain(self.recurrence.iter().map(|r| &r.net))
    }

    /// Everything an update depends on, for checkpoints.
    pub fn snapshot(&self) -> AgentState {
        AgentState {
            nets: self.networks().cloned().collect(),
            updates: self.updates,
            intrinsic_max: if self.curiosity.is_some() {
                self.intrinsic_max
            } else {
                0.0
            },
            value_range: self.value_range,
            memory_state: self
                .recurrence
                .as_ref()
                .map_or_else(Vec::new, |r| r.state.clone()),
        }
    }

    /// Restores a [`Self::snapshot`] of an agent built with the same configuration.
    pub fn restore(&mut self, state: AgentState) -> Result<(), String> {
        let want = self.networks().count();
        if state.nets.len() != want {
            let kind = match (self.latent.is_some(), self.recurrence.is_some()) {
                (true, false) => "an ITD3",
                (false, false) => "a TD3",
                (true, true) => "an ITD3-with-memory",
                (false, true) => "a TD3-with-memory",
            };
            return Err(format!(
                "not {kind} checkpoint: it holds {} networks, {kind} agent has {want}",
                state.nets.len()
            ));
        }
        for (current, restored) in self.networks().zip(&state.nets) {
            current.check_same_shape(restored)?;
        }
        let units = self.recurrence.as_ref().map_or(0, |r| r.state.len());
        if state.memory_state.len() != units {
            return Err(format!(
                "checkpoint holds a memory state of {} features, the configuration gives {units}",
                state.memory_state.len()
            ));
        }
        let mut nets = state.nets.into_iter();
        if let Some(latent) = &mut self.latent {
            *latent = nets.next().expect("counted above");
        }
        self.actor = nets.next().expect("counted above");
        self.critics = [
            nets.next().expect("counted above"),
            nets.next().expect("counted above"),
        ];
        if let Some(r) = &mut self.recurrence {
            r.net = nets.next().expect("counted above");
            r.state = state.memory_state;
        }
        self.updates = state.updates;
        if self.curiosity.is_some() {
            self.intrinsic_max = state.intrinsic_max;
        }
        self.value_range = state.value_range;
        Ok(())
    }

    /// Draws the action search's candidates of this update (`(k, B, m)`: offsets around
    /// `π(s)` for the first half of `k`, uniform actions for the rest) in one stream, and
    /// hands each shard its rows.
    fn draw_search(&mut self) {
        let k_all = self.cfg.action_search;
        let (full, m) = (self.cfg.batch_size, self.nets.act_dim());
        let mut rng = StdRng::seed_from_u64(crate::rl::seeds::stream(
            self.seed,
            Stream::ActionSearch,
            self.updates,
        ));
        let around = Normal::new(0.0, SEARCH_SIGMA).expect("a positive constant σ");
        let block = full * m;
        for (i, d) in self.search_draws.iter_mut().enumerate() {
            *d = if i / block < k_all / 2 {
                around.sample(&mut rng)
            } else {
                rng.random_range(-1.0..=1.0)
            };
        }
        // (k, B, m) is k·m columns of B rows
        hand_out_rows(&self.search_draws, full, &mut self.shards, |s| {
            &mut s.search_noise
        });
    }

    /// Draws the target-policy noise of this update for the whole batch, in one stream so
    /// that it does not depend on the number of shards, and hands each shard its rows.
    fn draw_target_noise(&mut self) {
        let (cfg, normal) = (&self.cfg, &self.target_noise);
        let mut rng = StdRng::seed_from_u64(crate::rl::seeds::stream(
            self.seed,
            Stream::TargetNoise,
            self.updates,
        ));
        for e in &mut self.noise {
            *e = normal
                .sample(&mut rng)
                .clamp(-cfg.noise_clip, cfg.noise_clip);
        }
        hand_out_rows(&self.noise, cfg.batch_size, &mut self.shards, |s| {
            &mut s.noise
        });
    }
}

/// Copies each shard its rows of `whole`, columns of `full` rows each (column-major, as every
/// batch buffer), into the shard's buffer `dst` of the same columns over its own rows.
fn hand_out_rows<T>(
    whole: &[f32],
    full: usize,
    shards: &mut [Shard<T>],
    dst: impl Fn(&mut Shard<T>) -> &mut Vec<f32>,
) {
    let mut start = 0;
    for shard in shards {
        let rows = shard.batch.rows;
        for (j, column) in whole.chunks_exact(full).enumerate() {
            dst(shard)[j * rows..(j + 1) * rows].copy_from_slice(&column[start..start + rows]);
        }
        start += rows;
    }
}

/// The online parameters of every network, or (`target`) their target copies.
fn weights<'a>(
    latent: &'a Option<Trainable>,
    actor: &'a Trainable,
    critics: &'a [Trainable; 2],
    target: bool,
) -> Weights<'a> {
    let pick = |t: &'a Trainable| if target { &t.target[..] } else { &t.params[..] };
    Weights {
        latent: latent.as_ref().map_or(&[], pick),
        actor: pick(actor),
        critics: [pick(&critics[0]), pick(&critics[1])],
    }
}

impl<N: Networks> Policy for ActorCritic<N> {
    fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        let w = weights(&self.latent, &self.actor, &self.critics, false);
        let (n, m) = (self.nets.obs_dim(), self.nets.act_dim());
        match &mut self.recurrence {
            Some(r) => {
                let (k, p) = (r.memory.obs, r.memory.privileged);
                r.memory
                    .step(&r.net.params, &obs[..k], &mut r.state, &mut r.tape);
                join_one(&obs[..k + p], &r.state, k, &mut r.joined_obs);
                self.nets
                    .act(&w, &r.joined_obs, &mut self.act_tapes, &mut action[..m]);
            }
            None => self
                .nets
                .act(&w, &obs[..n], &mut self.act_tapes, &mut action[..m]),
        }
    }

    fn reset(&mut self) {
        if let Some(r) = &mut self.recurrence {
            r.state.fill(0.0);
        }
    }
}

impl<N: Networks> Agent for ActorCritic<N> {
    fn batch_size(&self) -> usize {
        self.cfg.batch_size
    }

    fn gamma(&self) -> f32 {
        self.cfg.gamma
    }

    fn sequence_spec(&self, n_step: usize) -> Option<SequenceSpec> {
        self.recurrence.as_ref().map(|r| r.spec(&self.cfg, n_step))
    }

    fn memory_state(&self) -> Vec<f32> {
        self.recurrence
            .as_ref()
            .map_or_else(Vec::new, |r| r.state.clone())
    }

    fn set_memory_state(&mut self, state: &[f32]) {
        if let Some(r) = &mut self.recurrence {
            r.state.copy_from_slice(state);
        }
    }

    fn update(&mut self, batch: &Batch) -> UpdateStats {
        let cfg = self.cfg;
        let full = batch.rows;
        debug_assert_eq!(full, cfg.batch_size);
        self.draw_target_noise();
        // the actor updates at the end of this update when the count it reaches is a
        // multiple of the delay; its action search is drawn before the networks are borrowed
        if cfg.action_search > 0 && (self.updates + 1).is_multiple_of(cfg.policy_delay as u64) {
            self.draw_search();
        }
        let threads = self.shards.len();
        let ActorCritic {
            nets,
            latent,
            actor,
            critics,
            recurrence,
            shards,
            whole,
            curiosity,
            value_range,
            ..
        } = self;
        // Memory steps 1-2 (crate::rl::memory): each row's states joined with its memory.
        let source = match recurrence {
            Some(r) => {
                r.memory
                    .forward(&r.net.params, batch, &mut r.joined, Par::Seq);
                &r.joined
            }
            None => batch,
        };
        let mut start = 0;
        for shard in shards.iter_mut() {
            source.copy_rows_into(start, &mut shard.batch);
            start += shard.batch.rows;
        }
        let nets = &*nets;

        // Steps 1, 2 and the target critics of step 4, on every shard.
        {
            let on = weights(latent, actor, critics, false);
            let tg = weights(latent, actor, critics, true);
            for_each_shard(shards, |s| {
                nets.latents(&on, &s.batch, &mut s.tapes, &mut s.err);
                nets.target_action(&tg, &s.batch.next_obs, &mut s.tapes, &mut s.next_action);
                for (a, &eps) in s.next_action.iter_mut().zip(&s.noise) {
                    *a = (*a + eps).clamp(-1.0, 1.0);
                }
                let [q0, q1] = &mut s.target_q;
                nets.target_values(
                    &tg,
                    &s.batch.next_obs,
                    &s.next_action,
                    &mut s.tapes,
                    [q0, q1],
                );
            });
        }

        // Step 3: the normaliser over the whole batch, then each row's reward.
        let bonus = curiosity.map(|c| {
            let batch_max = shards
                .iter()
                .flat_map(|s| &s.err)
                .fold(0.0f32, |m, &e| m.max(e));
            self.intrinsic_max = (c.decay * self.intrinsic_max)
                .max(batch_max)
                .max(INTRINSIC_EPS);
            (c.weight(self.updates), self.intrinsic_max + INTRINSIC_EPS)
        });

        // Step 5: the latent loss over the whole batch.
        let latent_loss = {
            let mut tapes: Vec<&mut N::Tapes> = shards.iter_mut().map(|s| &mut s.tapes).collect();
            let par = if threads > 1 {
                Par::rayon(threads)
            } else {
                Par::Seq
            };
            nets.latent_loss(&mut tapes, whole, full, par)
        };

        // Steps 3-4 (per row) and 6 on every shard, then one Adam step per network.
        let scale = 2.0 / full as f32;
        let latent_params = latent.as_ref().map(|l| l.params.as_slice());
        let clip = (cfg.value_clip_every > 0).then_some(*value_range);
        for_each_shard(shards, |s| {
            s.bonus_sum = 0.0;
            for i in 0..s.batch.rows {
                let reward = match bonus {
                    Some((beta, denom)) => {
                        let b = beta * (s.err[i] / denom);
                        s.bonus_sum += b;
                        s.batch.rew[i] + b
                    }
                    None => s.batch.rew[i],
                };
                let mut min_q = s.target_q[0][i].min(s.target_q[1][i]);
                if let Some(range) = &clip {
                    min_q = range.clip(min_q);
                }
                // γ^horizon: γ itself, bit for bit, for a single step
                let discount = cfg.gamma.powi(s.batch.horizon[i] as i32);
                s.y[i] = reward + discount * (1.0 - s.batch.terminal[i]) * min_q;
            }
            for (i, critic) in critics.iter().enumerate() {
                nets.critic_value(&critic.params, i, &s.batch, &mut s.tapes, &mut s.q);
                let mut sq = 0.0;
                for ((d, &q), &y) in s.dq.iter_mut().zip(&s.q).zip(&s.y) {
                    sq += (q - y) * (q - y);
                    *d = scale * (q - y);
                }
                s.sq_err[i] = sq;
                if i == 0 {
                    s.q_sum = s.q.iter().sum();
                    s.q_max = s.q.iter().fold(f32::NEG_INFINITY, |a, &q| a.max(q));
                }
                s.critic_grads[i].fill(0.0);
                nets.critic_gradient(
                    &critic.params,
                    i,
                    &mut s.tapes,
                    &s.dq,
                    &mut s.critic_grads[i],
                );
            }
            s.y_sum = s.y.iter().sum();
            if let Some(l) = latent_params {
                s.latent_grad.fill(0.0);
                nets.latent_gradient(l, &s.batch, &mut s.tapes, &mut s.latent_grad);
            }
        });
        for (i, c) in critics.iter_mut().enumerate() {
            c.adam.step_summed(
                &mut c.params,
                threads,
                |k| &shards[k].critic_grads[i],
                threads,
            );
        }
        let sum = |shards: &[Shard<N::Tapes>], f: fn(&Shard<N::Tapes>) -> f32| {
            shards.iter().map(f).sum::<f32>() / full as f32
        };
        let mut stats = UpdateStats {
            critic_loss: 0.5 * (sum(shards, |s| s.sq_err[0]) + sum(shards, |s| s.sq_err[1])),
            q_mean: sum(shards, |s| s.q_sum),
            target_q_mean: sum(shards, |s| s.y_sum),
            q_max: shards.iter().fold(f32::NEG_INFINITY, |a, s| a.max(s.q_max)),
            encoder_loss: latent_loss,
            intrinsic_mean: bonus.map(|_| sum(shards, |s| s.bonus_sum)),
            ..UpdateStats::default()
        };

        // Step 4's range: the extremes of this update's targets, the range in force refreshed
        // every `value_clip_every` updates.
        self.updates += 1;
        if cfg.value_clip_every > 0 {
            for &y in shards.iter().flat_map(|s| &s.y) {
                value_range.seen_lo = value_range.seen_lo.min(y);
                value_range.seen_hi = value_range.seen_hi.max(y);
            }
            if self.updates.is_multiple_of(cfg.value_clip_every as u64) {
                value_range.refresh();
            }
        }

        // Step 7, every `policy_delay` updates: actor ascent on the updated Q₁.
        let delayed = self.updates.is_multiple_of(cfg.policy_delay as u64);
        if delayed {
            // c · mean over the full batch and the action dimensions
            let c = cfg.saturation_penalty / (full * nets.act_dim()) as f32;
            let search = cfg.action_search;
            let on = weights(latent, actor, critics, false);
            let m = nets.act_dim();
            for_each_shard(shards, |s| {
                nets.policy_value(&on, &s.batch.obs, &mut s.tapes, &mut s.q);
                s.actor_q_sum = s.q.iter().sum();
                if search > 0 {
                    action_search(nets, &on, s, search, m);
                }
            });
            // the pull `w · mean|Q₁| · mean ‖π(s) − a*‖²` over the rows a candidate beat
            let pull = (search > 0).then(|| {
                let mean_abs_q = shards
                    .iter()
                    .flat_map(|s| &s.q)
                    .map(|q| q.abs())
                    .sum::<f32>()
                    / full as f32;
                2.0 * cfg.search_weight * mean_abs_q / full as f32
            });
            for_each_shard(shards, |s| {
                // ∂(−mean Q)/∂Q = −1/B; the critic's parameters get no gradient here.
                s.dq.fill(-1.0 / full as f32);
                let pull = pull.map(|scale| {
                    let pi = nets.policy_action(&s.tapes);
                    for (idx, p) in s.pull.iter_mut().enumerate() {
                        // zero where no candidate beat π(s): its best is π(s) itself
                        *p = scale * (pi[idx] - s.best[idx]);
                    }
                    &s.pull[..]
                });
                s.actor_grad.fill(0.0);
                s.d_state.fill(0.0);
                let ds = (!s.d_state.is_empty()).then_some(&mut s.d_state[..]);
                nets.policy_gradient(
                    &on,
                    &s.batch.obs,
                    &mut s.tapes,
                    &s.dq,
                    pull,
                    c,
                    &mut s.actor_grad,
                    ds,
                );
            });
            actor.adam.step_summed(
                &mut actor.params,
                threads,
                |k| &shards[k].actor_grad,
                threads,
            );
            // Memory step 3: the actor's loss through time into the cell.
            if let Some(r) = recurrence {
                let (k, units) = (r.memory.obs, r.memory.units());
                let mut start = 0;
                for s in shards.iter() {
                    let rows = s.batch.rows;
                    for j in 0..units {
                        r.dh[j * full + start..][..rows]
                            .copy_from_slice(&s.d_state[(k + j) * rows..][..rows]);
                    }
                    start += rows;
                }
                r.grad.fill(0.0);
                r.memory
                    .backward(&r.net.params, batch, &r.dh, &mut r.grad, Par::Seq);
                r.net
                    .adam
                    .step_summed(&mut r.net.params, 1, |_| &r.grad, threads);
            }
            stats.actor_loss = Some(-sum(shards, |s| s.actor_q_sum));
        }

        // Step 8: the latent networks, last.
        if let Some(l) = latent {
            l.adam
                .step_summed(&mut l.params, threads, |k| &shards[k].latent_grad, threads);
        }

        // Step 9: the delayed soft update of every target copy.
        if delayed {
            let [c0, c1] = critics;
            for net in latent.iter_mut().chain([&mut *actor, c0, c1]) {
                soft_update(&mut net.target, &net.params, cfg.tau, threads);
            }
            if cfg.policy_average > 0.0 {
                let memory = recurrence.iter_mut().map(|r| &mut r.net);
                for net in latent.iter_mut().chain([actor]).chain(memory) {
                    soft_update(&mut net.average, &net.params, cfg.policy_average, threads);
                }
            }
        }
        stats
    }

    fn swap_deployed(&mut self) {
        if let Some(l) = &mut self.latent {
            l.swap_average();
        }
        self.actor.swap_average();
        if let Some(r) = &mut self.recurrence {
            r.net.swap_average();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::MlpTape;
    use crate::rl::td3::Td3;

    fn filled(rows: usize, n: usize, m: usize, seed: u64) -> Batch {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut b = Batch::new(rows, n, m);
        for v in [&mut b.obs, &mut b.act, &mut b.rew, &mut b.next_obs] {
            v.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
        }
        b
    }

    /// Step 7 up to the actor's gradient (`dq = −0.1` everywhere, no penalty), with the action
    /// search first when `search`: the shard's rows, `π(s)`, `Q₁(s, π(s))` and the gradient.
    fn actor_step(agent: &mut Td3, batch: &Batch, search: bool) -> (Vec<f32>, Vec<f32>) {
        batch.copy_rows_into(0, &mut agent.shards[0].batch);
        if search {
            agent.draw_search();
        }
        let k_all = agent.cfg.action_search;
        let ActorCritic {
            nets,
            latent,
            actor,
            critics,
            shards,
            ..
        } = agent;
        let on = weights(latent, actor, critics, false);
        let s = &mut shards[0];
        nets.policy_value(&on, &s.batch.obs, &mut s.tapes, &mut s.q);
        let pi = nets.policy_action(&s.tapes).to_vec();
        if search {
            action_search(&*nets, &on, s, k_all, 2);
        }
        s.dq.fill(-0.1);
        s.actor_grad.fill(0.0);
        nets.policy_gradient(
            &on,
            &s.batch.obs,
            &mut s.tapes,
            &s.dq,
            None,
            0.0,
            &mut s.actor_grad,
            None,
        );
        (pi, s.actor_grad.clone())
    }

    /// The search finds each row's best action by `min(Q₁, Q₂)` among `π(s)` and the
    /// candidates (recomputed here one candidate at a time), counts the rows a candidate beats
    /// `π(s)` in, and leaves the policy's tape as it was: the actor's gradient after a search
    /// is the one without, bit for bit.
    #[test]
    fn the_action_search_finds_each_rows_best_candidate_and_leaves_the_policy_tape_alone() {
        let (n, m, rows, k_all) = (5, 2, 10, 8);
        let cfg = Td3Config {
            hidden: 16,
            batch_size: rows,
            action_search: k_all,
            ..Td3Config::default()
        };
        let batch = filled(rows, n, m, 4);
        let mut plain = Td3::new(n, m, cfg, 3, 1);
        let (pi_plain, grad_plain) = actor_step(&mut plain, &batch, false);
        let mut agent = Td3::new(n, m, cfg, 3, 1);
        let (pi, grad) = actor_step(&mut agent, &batch, true);
        assert_eq!(pi, pi_plain);
        assert_eq!(grad, grad_plain, "the search disturbed the policy's tape");

        let s = &agent.shards[0];
        let critic = agent.critic_net().clone();
        let mut tape = MlpTape::new(&critic, rows);
        let mut value = |a: &[f32]| -> Vec<f32> {
            let sa: Vec<f32> = batch.obs.iter().chain(a).copied().collect();
            let mut q = vec![0.0; rows];
            for (i, c) in agent.critics.iter().enumerate() {
                critic.forward(&c.params, &sa, &mut tape, Par::Seq);
                for (q, &v) in q.iter_mut().zip(tape.output()) {
                    *q = if i == 0 { v } else { q.min(v) };
                }
            }
            q
        };
        let mut best_q = value(&pi);
        let mut best = pi.clone();
        let mut beaten = vec![false; rows];
        for k in 0..k_all {
            let draw = &s.search_noise[k * rows * m..(k + 1) * rows * m];
            let cand: Vec<f32> = if k < k_all / 2 {
                pi.iter()
                    .zip(draw)
                    .map(|(p, d)| (p + d).clamp(-1.0, 1.0))
                    .collect()
            } else {
                draw.to_vec()
            };
            assert!(cand.iter().all(|a| (-1.0..=1.0).contains(a)));
            let q = value(&cand);
            for i in 0..rows {
                if q[i] > best_q[i] {
                    best_q[i] = q[i];
                    best[i] = cand[i];
                    best[rows + i] = cand[rows + i];
                    beaten[i] = true;
                }
            }
        }
        assert_eq!(s.best_q, best_q);
        assert_eq!(s.best, best);
        let improved = beaten.iter().filter(|&&b| b).count();
        assert_eq!(s.improved, improved);
        assert!(
            improved > 0,
            "an untrained critic prefers some candidate to π(s)"
        );
    }
}

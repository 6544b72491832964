//! The training loop, top to bottom as in CleanRL's `td3_continuous_action.py`: act (uniform
//! during warm-up, then policy plus Gaussian noise), step, store, reset on episode end, update,
//! evaluate on the run's validation episodes every `eval_every` steps.
//!
//! All randomness is drawn from streams derived from `(seed, stream, counter)`
//! ([`seeds::stream`]), so the loop's state is its counters, the replay buffer, the agent and
//! the episode in progress: a resumed run continues exactly as the uninterrupted one would have.

use std::collections::VecDeque;
use std::time::Instant;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::env::{Env, Mirror, Outcome};
use crate::rl::agent::{Agent, UpdateStats};
use crate::rl::eval::{evaluate, EvalReport};
use crate::rl::replay::{Batch, Fnv64, ReplayBuffer, Transition};
use crate::rl::seeds::{self, EpisodeSet, Stream};

/// Standard deviation of the Gaussian exploration noise unless a run says otherwise: 0.1, TD3's
/// and the paper's. `--exploration-noise 0.2` is our option (docs/design.md §3).
pub const DEFAULT_EXPLORATION_NOISE: f32 = 0.1;

/// The loop's settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Environment steps in all.
    pub total_steps: usize,
    /// Steps of uniform random actions before learning starts.
    pub warmup_steps: usize,
    /// Standard deviation of the Gaussian exploration noise (actions in `[-1, 1]`).
    pub exploration_noise: f32,
    /// Replay buffer capacity (transitions).
    pub replay_capacity: usize,
    /// Steps between evaluations (and metrics rows).
    pub eval_every: usize,
    /// Validation episodes per evaluation during training.
    pub eval_episodes: usize,
    /// Run seed: weights, exploration, sampling and training episodes derive from it.
    pub seed: u64,
    /// Steps per stored transition (n-step returns, ours; docs/design.md §3): each transition's
    /// reward is the discounted sum of the next `n_step` rewards and its target bootstraps
    /// `n_step` steps on, or fewer where the episode ends first. 1, the default, is TD3's and
    /// the paper's one-step target.
    #[serde(default = "one_step")]
    pub n_step: usize,
    /// Learn from mirror images too (ours; docs/design.md §3): the second half of every
    /// sampled batch is replaced by its image under the environment's mirror symmetry
    /// ([`Env::mirror`]), as if those transitions had happened in the mirrored room; an
    /// environment without one trains as if this were false. False (for files written before
    /// it) is the paper's sampling.
    #[serde(default)]
    pub mirror: bool,
    /// Best evaluations kept as candidates for the policy the run keeps (docs/design.md §2):
    /// at the end each is validated again on [`Self::final_validation_episodes`] unseen
    /// validation episodes and the best there is kept. 1 (for files written before it) keeps
    /// the best evaluation.
    #[serde(default = "one_finalist")]
    pub finalists: usize,
    /// Episodes of the finalists' second validation (0, for files written before it: none).
    #[serde(default)]
    pub final_validation_episodes: usize,
}

/// The default of [`TrainConfig::n_step`].
fn one_step() -> usize {
    1
}

/// The default of [`TrainConfig::finalists`].
fn one_finalist() -> usize {
    1
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            total_steps: 100_000,
            warmup_steps: 5_000,
            exploration_noise: DEFAULT_EXPLORATION_NOISE,
            replay_capacity: 1_000_000,
            eval_every: 5_000,
            eval_episodes: 50,
            seed: 0,
            n_step: 1,
            mirror: false,
            finalists: 1,
            final_validation_episodes: 0,
        }
    }
}

/// One row of the training curves (the paper's figures 1-4), averaged over a window.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricsRow {
    /// Environment steps so far.
    pub step: usize,
    /// Wall-clock seconds of training so far.
    pub wall_seconds: f64,
    /// Training episodes finished so far.
    pub episodes: u64,
    /// Fraction of the window's finished training episodes that reached the goal.
    pub train_success: f64,
    /// Evaluation on the run's validation episodes at this step (not held out: it picks the
    /// kept policy).
    pub eval: EvalReport,
    /// Window mean critic loss.
    pub critic_loss: f64,
    /// Window mean actor loss.
    pub actor_loss: f64,
    /// Window mean Q₁(s, a).
    pub q_mean: f64,
    /// Window mean TD target.
    pub target_q_mean: f64,
    /// Window maximum Q₁(s, a).
    pub q_max: f64,
    /// Window mean encoder loss (ITD3).
    pub encoder_loss: f64,
    /// Window mean intrinsic reward (ITD3).
    pub intrinsic_mean: f64,
}

/// Running sums of update statistics between two metrics rows.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize)]
struct Window {
    updates: u64,
    actor_updates: u64,
    critic_loss: f64,
    actor_loss: f64,
    q_mean: f64,
    target_q_mean: f64,
    q_max: f64,
    encoder_loss: f64,
    intrinsic_mean: f64,
    episodes: u64,
    goals: u64,
}

impl Window {
    fn add(&mut self, s: &UpdateStats) {
        if self.updates == 0 {
            self.q_max = f64::NEG_INFINITY;
        }
        self.updates += 1;
        self.critic_loss += s.critic_loss as f64;
        self.q_mean += s.q_mean as f64;
        self.target_q_mean += s.target_q_mean as f64;
        self.q_max = self.q_max.max(s.q_max as f64);
        self.encoder_loss += s.encoder_loss.unwrap_or(0.0) as f64;
        self.intrinsic_mean += s.intrinsic_mean.unwrap_or(0.0) as f64;
        if let Some(a) = s.actor_loss {
            self.actor_updates += 1;
            self.actor_loss += a as f64;
        }
    }

    fn row(&self, step: usize, wall_seconds: f64, episodes: u64, eval: EvalReport) -> MetricsRow {
        let n = self.updates.max(1) as f64;
        MetricsRow {
            step,
            wall_seconds,
            episodes,
            train_success: self.goals as f64 / self.episodes.max(1) as f64,
            eval,
            critic_loss: self.critic_loss / n,
            actor_loss: self.actor_loss / self.actor_updates.max(1) as f64,
            q_mean: self.q_mean / n,
            target_q_mean: self.target_q_mean / n,
            q_max: if self.updates == 0 { 0.0 } else { self.q_max },
            encoder_loss: self.encoder_loss / n,
            intrinsic_mean: self.intrinsic_mean / n,
        }
    }
}

/// Where a run stands: everything besides the agent and the replay buffer that a checkpoint
/// must hold to resume.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct LoopState {
    /// Environment steps taken.
    pub step: usize,
    /// Training episodes finished.
    pub episode: u64,
    /// Wall-clock seconds spent before this process (for resumed runs: the last metrics row's).
    pub wall_seconds_before: f64,
    /// Metrics rows so far.
    pub metrics: Vec<MetricsRow>,
    window: Window,
    /// The training episode in progress ([`Env::save_episode`]); empty in checkpoints written
    /// before exact resume, whose episode in progress restarts from its seed.
    #[serde(default)]
    pub episode_in_progress: Vec<u8>,
    /// Its steps not yet stored as n-step transitions (fewer than `n_step`).
    #[serde(default)]
    pub pending: Vec<PendingStep>,
    /// Steps taken in the training episode in progress.
    #[serde(default)]
    pub episode_steps: u32,
}

/// A step of the episode in progress whose n-step transition is not complete yet.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PendingStep {
    /// The state it acted in.
    pub obs: Vec<f32>,
    /// The action taken.
    pub act: Vec<f32>,
    /// The reward it earned.
    pub rew: f32,
    /// Its step in the episode (0 for the first).
    #[serde(default)]
    pub step: u32,
}

/// A run's experience as a checkpoint keeps it (docs/design.md §6).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum Experience {
    /// The replay buffer itself; the episode in progress is the [`LoopState`]'s. What a run
    /// whose buffer has overwritten transitions keeps, and what older checkpoints hold.
    Buffer(ReplayBuffer),
    /// Every action the run has taken: replayed in its training episodes they rebuild the
    /// replay buffer, the episode in progress and its pending steps exactly (the world and
    /// the episode seeds are deterministic), in about 2 % of a buffer's bytes.
    Actions(ActionLog),
}

/// Every action a run has taken, in order, and the digest of what replaying them rebuilds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionLog {
    /// `steps × act_dim` actions, the first step's first.
    pub actions: Vec<f32>,
    /// [`Trainer::experience_digest`] when the log was taken.
    pub digest: u64,
}

/// Why a run could not be rebuilt from its [`ActionLog`].
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ResumeError {
    /// The log does not hold one action per step the loop state counts.
    #[error("the checkpoint's action log holds {actions} values, not {steps} steps of {act_dim}")]
    ActionCount {
        /// Values in the log.
        actions: usize,
        /// Steps the loop state counts.
        steps: usize,
        /// Values per action.
        act_dim: usize,
    },
    /// Replaying the actions did not give back the run's experience: the world or the episode
    /// seeds are not the ones that produced it (another version of the trainer, or a changed
    /// world).
    #[error(
        "replaying the checkpoint's {steps} actions gives {episodes} episodes and digest \
         {digest:016x}, not the run's {expected_episodes} and {expected_digest:016x}: the world \
         differs from the one that trained it"
    )]
    Diverged {
        /// Steps replayed.
        steps: usize,
        /// Episodes the replay finished.
        episodes: u64,
        /// Episodes the loop state counts.
        expected_episodes: u64,
        /// Digest of the rebuilt experience.
        digest: u64,
        /// The log's digest.
        expected_digest: u64,
    },
}

/// A training run of one agent on one environment.
pub struct Trainer<A, E> {
    /// Settings.
    pub cfg: TrainConfig,
    /// The learner.
    pub agent: A,
    /// The training environment.
    pub env: E,
    /// A second copy of the environment for evaluation.
    pub eval_env: E,
    /// Experience.
    pub replay: ReplayBuffer,
    /// Counters and curves.
    pub state: LoopState,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    action: Vec<f32>,
    batch: Batch,
    started: Instant,
    /// The episode's latest steps, oldest first, until their n-step transitions are complete.
    pending: VecDeque<PendingStep>,
    /// The environment's mirror symmetry when `cfg.mirror` asks for it.
    mirror: Option<Mirror>,
}

impl<A: Agent, E: Env + Clone> Trainer<A, E> {
    /// A new run (or, with a restored `state` and `replay`, a resumed one).
    pub fn new(
        cfg: TrainConfig,
        agent: A,
        env: E,
        replay: Option<ReplayBuffer>,
        mut state: LoopState,
    ) -> Self {
        // a checkpoint follows every metrics row, so a resumed run has trained for as long as
        // its last row says
        if let Some(last) = state.metrics.last() {
            state.wall_seconds_before = last.wall_seconds;
        }
        let (n, m) = (env.obs_dim(), env.act_dim());
        // n-step transitions keep the state one step on too, for the latent model's one-step
        // pairs (docs/design.md §3)
        let replay = replay.unwrap_or_else(|| {
            let fresh = ReplayBuffer::new(cfg.replay_capacity, n, m);
            if cfg.n_step > 1 {
                fresh.with_step_states()
            } else {
                fresh
            }
        });
        let batch = Batch::new(agent.batch_size(), n, m);
        let mirror = if cfg.mirror { env.mirror() } else { None };
        let mut t = Self {
            cfg,
            eval_env: env.clone(),
            env,
            agent,
            replay,
            obs: vec![0.0; n],
            next_obs: vec![0.0; n],
            action: vec![0.0; m],
            batch,
            started: Instant::now(),
            pending: VecDeque::new(),
            mirror,
            state,
        };
        // A resumed run continues the episode in progress at its checkpoint, exactly, with its
        // pending steps.
        let saved = std::mem::take(&mut t.state.episode_in_progress);
        let pending = std::mem::take(&mut t.state.pending);
        if saved.is_empty() || t.env.load_episode(&saved, &mut t.obs).is_err() {
            let seed = seeds::train_episode(cfg.seed, t.state.episode);
            t.env.reset(seed, &mut t.obs);
        } else {
            t.pending = pending.into();
        }
        t
    }

    /// Resumes a run from a checkpoint's loop state and experience. Experience kept as
    /// actions is replayed in the run's training episodes (no agent call, no update) and must
    /// rebuild the digest it was saved with.
    pub fn resume(
        cfg: TrainConfig,
        agent: A,
        env: E,
        experience: Experience,
        state: LoopState,
    ) -> Result<Self, ResumeError> {
        let log = match experience {
            Experience::Buffer(replay) => {
                return Ok(Self::new(cfg, agent, env, Some(replay), state))
            }
            Experience::Actions(log) => log,
        };
        let mut t = Self::new(cfg, agent, env, None, LoopState::default());
        let m = t.action.len();
        if log.actions.len() != state.step * m {
            return Err(ResumeError::ActionCount {
                actions: log.actions.len(),
                steps: state.step,
                act_dim: m,
            });
        }
        for action in log.actions.chunks_exact(m.max(1)) {
            t.action.copy_from_slice(action);
            t.act_in_world();
        }
        let digest = t.experience_digest();
        if digest != log.digest || t.state.episode != state.episode {
            return Err(ResumeError::Diverged {
                steps: state.step,
                episodes: t.state.episode,
                expected_episodes: state.episode,
                digest,
                expected_digest: log.digest,
            });
        }
        t.state = LoopState {
            wall_seconds_before: state.metrics.last().map_or(0.0, |r| r.wall_seconds),
            episode_in_progress: Vec::new(),
            pending: Vec::new(),
            // what the replay counted (checkpoints written before the count hold 0)
            episode_steps: t.state.episode_steps,
            ..state
        };
        Ok(t)
    }

    /// The run's experience for a checkpoint: its actions while the replay buffer still holds
    /// every transition, else the buffer itself.
    pub fn experience(&self) -> Experience {
        self.action_log().map_or_else(
            || Experience::Buffer(self.replay.clone()),
            Experience::Actions,
        )
    }

    /// Every action taken so far, if the replay buffer has not overwritten any transition:
    /// the stored transitions' actions (one per step, in order) and then the pending steps'.
    pub fn action_log(&self) -> Option<ActionLog> {
        let pushed = self.state.step.checked_sub(self.pending.len())?;
        if !self.replay.holds_all_of(pushed) {
            return None;
        }
        let mut actions = self.replay.actions().to_vec();
        for p in &self.pending {
            actions.extend_from_slice(&p.act);
        }
        Some(ActionLog {
            actions,
            digest: self.experience_digest(),
        })
    }

    /// A digest of the experience: the replay buffer, the pending steps, the current state and
    /// the episode in progress ([`Env::save_episode`]), bit for bit.
    pub fn experience_digest(&self) -> u64 {
        let mut h = Fnv64::default();
        self.replay.hash_into(&mut h);
        h.usizes(&[self.pending.len()]);
        for p in &self.pending {
            h.f32s(&p.obs);
            h.f32s(&p.act);
            h.f32s(&[p.rew]);
        }
        h.f32s(&self.obs);
        h.bytes(&self.env.save_episode());
        h.finish()
    }

    /// Stores the pending steps whose transitions are complete, with `s'` the newest state:
    /// the oldest once `n_step` are pending, every one when the episode has ended (a terminal
    /// `s'` is not bootstrapped from; after a timeout the target bootstraps over the steps
    /// that are left). A transition's reward is `Σ_j γ^j r_j` over its steps.
    fn store_complete(&mut self, terminated: bool, done: bool) {
        let gamma = self.agent.gamma();
        let n = self.cfg.n_step.max(1);
        while self.pending.len() >= n || (done && !self.pending.is_empty()) {
            let horizon = self.pending.len().min(n);
            let mut steps = self.pending.iter().take(horizon);
            let Some(first) = steps.next() else {
                break;
            };
            // a single step's reward is its own, bit for bit
            let mut ret = first.rew;
            for (j, p) in steps.enumerate() {
                ret += gamma.powi(j as i32 + 1) * p.rew;
            }
            // the state one step after the first: the window's second step's, or the newest
            let second = self.pending.iter().take(horizon).nth(1);
            let step_obs = second.map_or(&self.next_obs, |p| &p.obs);
            self.replay.push(Transition {
                obs: &first.obs,
                act: &first.act,
                rew: ret,
                next_obs: &self.next_obs,
                step_obs,
                terminal: terminated,
                horizon: horizon as u32,
                step: first.step,
            });
            self.pending.pop_front();
        }
    }

    /// The loop's state for a checkpoint, the episode in progress included.
    pub fn checkpoint_state(&self) -> LoopState {
        LoopState {
            episode_in_progress: self.env.save_episode(),
            pending: self.pending.iter().cloned().collect(),
            ..self.state.clone()
        }
    }

    /// Wall-clock seconds of training, across resumes.
    pub fn wall_seconds(&self) -> f64 {
        self.state.wall_seconds_before + self.started.elapsed().as_secs_f64()
    }

    /// True once `total_steps` are done.
    pub fn finished(&self) -> bool {
        self.state.step >= self.cfg.total_steps
    }

    /// One environment step, one update, and an evaluation row when one is due (returned).
    pub fn step(&mut self) -> Option<MetricsRow> {
        let cfg = self.cfg;
        let step = self.state.step;
        let mut rng =
            StdRng::seed_from_u64(seeds::stream(cfg.seed, Stream::Exploration, step as u64));

        // 1. Act: uniform during warm-up, then the policy plus Gaussian exploration noise.
        if step < cfg.warmup_steps {
            for a in &mut self.action {
                *a = rng.random_range(-1.0..=1.0);
            }
        } else {
            self.agent.act(&self.obs, &mut self.action);
            let noise = Normal::new(0.0, cfg.exploration_noise).expect("exploration_noise ≥ 0");
            for a in &mut self.action {
                *a = (*a + noise.sample(&mut rng)).clamp(-1.0, 1.0);
            }
        }

        // 2-3. Step, store, and start the next episode when this one ends (a policy with a
        // memory forgets the last one).
        if self.act_in_world() {
            self.agent.reset();
        }

        // 4. Learn from a uniformly sampled batch once warm-up is over.
        if step >= cfg.warmup_steps && self.replay.len() >= self.batch.rows {
            let mut sampler =
                StdRng::seed_from_u64(seeds::stream(cfg.seed, Stream::Replay, step as u64));
            match self.agent.sequence_spec(cfg.n_step) {
                Some(spec) => self
                    .replay
                    .sample_sequences(&mut sampler, &mut self.batch, spec),
                None => self.replay.sample(&mut sampler, &mut self.batch),
            }
            if let Some(mirror) = &self.mirror {
                let rows = self.batch.rows;
                self.batch.mirror_rows(rows / 2..rows, mirror);
                self.batch.sequences.mirror_windows_from(rows / 2, mirror);
            }
            let stats = self.agent.update(&self.batch);
            self.state.window.add(&stats);
        }
        self.state.step += 1;

        // 5. Evaluate on the validation episodes.
        let due = self.state.step.is_multiple_of(cfg.eval_every.max(1)) || self.finished();
        due.then(|| {
            let row = self.evaluate_now();
            self.state.metrics.push(row);
            self.state.window = Window::default();
            row
        })
    }

    /// Takes `self.action` in the world and stores the step; only goal and collision are
    /// terminal, a timeout is not. On episode end, starts the next training episode and
    /// returns true.
    fn act_in_world(&mut self) -> bool {
        let out = self.env.step(&self.action, &mut self.next_obs);
        self.pending.push_back(PendingStep {
            obs: self.obs.clone(),
            act: self.action.clone(),
            rew: out.reward,
            step: self.state.episode_steps,
        });
        self.state.episode_steps += 1;
        self.store_complete(out.terminated, out.done());
        std::mem::swap(&mut self.obs, &mut self.next_obs);
        if out.done() {
            self.state.window.episodes += 1;
            self.state.window.goals += (out.outcome == Outcome::Goal) as u64;
            self.state.episode += 1;
            let seed = seeds::train_episode(self.cfg.seed, self.state.episode);
            self.env.reset(seed, &mut self.obs);
            self.state.episode_steps = 0;
        }
        out.done()
    }

    /// Evaluates the current policy on the run's validation episodes and builds the metrics row
    /// for this step.
    fn evaluate_now(&mut self) -> MetricsRow {
        let set = EpisodeSet::Validation(self.cfg.seed);
        let report = self.evaluate(self.cfg.eval_episodes, set);
        let (step, episodes) = (self.state.step, self.state.episode);
        self.state
            .window
            .row(step, self.wall_seconds(), episodes, report)
    }

    /// Deterministic evaluation of the current deployed policy ([`Agent::swap_deployed`]) on
    /// the first `episodes` of `set`.
    pub fn evaluate(&mut self, episodes: usize, set: EpisodeSet) -> EvalReport {
        let env = &mut self.eval_env;
        // the training episode in progress keeps its memory through the evaluation
        let kept = self.agent.memory_state();
        let report = self
            .agent
            .with_deployed(|agent| evaluate(agent, env, episodes, set, |_, _, _| {}));
        self.agent.set_memory_state(&kept);
        report
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::pendulum::Pendulum;
    use crate::rl::td3::{Td3, Td3Config};

    fn short_run(total: usize) -> Trainer<Td3, Pendulum> {
        let cfg = TrainConfig {
            total_steps: total,
            warmup_steps: 300,
            eval_every: 200,
            eval_episodes: 2,
            ..TrainConfig::default()
        };
        let td3 = Td3Config {
            hidden: 32,
            batch_size: 32,
            ..Td3Config::default()
        };
        let agent = Td3::new(3, 1, td3, cfg.seed, 1);
        Trainer::new(cfg, agent, Pendulum::default(), None, LoopState::default())
    }

    /// Validation runs the deployed policy: with a policy average, an agent holding the
    /// average as its parameters scores the same, the online policy does not, and the online
    /// parameters are back after it.
    #[test]
    fn validation_runs_the_policy_average() {
        let cfg = TrainConfig {
            total_steps: 700,
            warmup_steps: 300,
            eval_every: 1_000,
            ..TrainConfig::default()
        };
        let td3 = Td3Config {
            hidden: 32,
            batch_size: 32,
            policy_average: 0.05,
            ..Td3Config::default()
        };
        let mut t = Trainer::new(
            cfg,
            Td3::new(3, 1, td3, cfg.seed, 1),
            Pendulum::default(),
            None,
            LoopState::default(),
        );
        while !t.finished() {
            t.step();
        }
        let online = t.agent.actor.params.clone();
        let validated = t.evaluate(3, EpisodeSet::Test(7));
        assert_eq!(t.agent.actor.params, online);
        let mut by_hand = Td3::new(3, 1, td3, cfg.seed, 1);
        by_hand.actor.params = t.agent.actor.average.clone();
        let mut env = Pendulum::default();
        let averaged = evaluate(&mut by_hand, &mut env, 3, EpisodeSet::Test(7), |_, _, _| {});
        by_hand.actor.params = online;
        let raw = evaluate(&mut by_hand, &mut env, 3, EpisodeSet::Test(7), |_, _, _| {});
        assert_eq!(validated.mean_return, averaged.mean_return);
        assert_ne!(validated.mean_return, raw.mean_return);
    }

    #[test]
    fn a_short_itd3_run_improves_over_the_untrained_policy() {
        use crate::env::world::NavWorld;
        use crate::rl::itd3::{Itd3, Itd3Config};
        let world = NavWorld::default_world();
        let n = crate::env::Env::obs_dim(&world);
        let cfg = TrainConfig {
            total_steps: 8_000,
            warmup_steps: 1_000,
            eval_every: 8_000,
            eval_episodes: 1,
            ..TrainConfig::default()
        };
        let agent_cfg = Itd3Config {
            td3: Td3Config {
                hidden: 32,
                batch_size: 64,
                ..Td3Config::default()
            },
            latent: 16,
            ..Itd3Config::default()
        };
        let agent = Itd3::new(n, 2, agent_cfg, 0, 1);
        let mut t = Trainer::new(cfg, agent, world, None, LoopState::default());
        let before = t.evaluate(40, EpisodeSet::Test(7));
        while !t.finished() {
            t.step();
        }
        let after = t.evaluate(40, EpisodeSet::Test(7));
        println!(
            "held-out return {:.1} → {:.1}",
            before.mean_return, after.mean_return
        );
        assert!(
            after.mean_return > before.mean_return + 20.0,
            "held-out return {:.1} → {:.1}",
            before.mean_return,
            after.mean_return
        );
    }

    /// The same random-action steps stored one by one and as 3-step transitions: each 3-step
    /// transition is the three one-step ones folded, `r₀ + γ r₁ + γ² r₂` to the state three
    /// steps on, and keeps the state one step on; where an episode ends sooner, it folds what
    /// is left, terminal if the episode ended in a goal or a collision.
    #[test]
    fn n_step_transitions_fold_the_one_step_ones() {
        use crate::env::world::NavWorld;
        let run = |n_step| {
            let cfg = TrainConfig {
                total_steps: 3_000,
                warmup_steps: 3_000,
                eval_every: 3_000,
                eval_episodes: 1,
                n_step,
                ..TrainConfig::default()
            };
            // short episodes, so that some end in a timeout
            let mut c = crate::env::world::WorldConfig::default();
            c.episode.max_steps = 40;
            let world = NavWorld::new(c).unwrap();
            let n = crate::env::Env::obs_dim(&world);
            let agent = Td3::new(n, 2, Td3Config::default(), 0, 1);
            let mut t = Trainer::new(cfg, agent, world, None, LoopState::default());
            for _ in 0..3_000 {
                t.step();
            }
            t
        };
        let (one, three) = (run(1), run(3));
        let gamma = Td3Config::default().gamma;
        let mut ends = (0, 0);
        for i in 0..three.replay.len() {
            let t3 = three.replay.transition(i);
            let h = t3.horizon;
            let steps: Vec<_> = (i..i + h as usize)
                .map(|j| one.replay.transition(j))
                .collect();
            let last = steps[steps.len() - 1];
            // the window's steps follow one another in one episode…
            for w in steps.windows(2) {
                assert_eq!(w[0].next_obs, w[1].obs, "transition {i}");
            }
            // …and it is short only where that episode ends
            if h < 3 && i + (h as usize) < one.replay.len() {
                assert_ne!(
                    last.next_obs,
                    one.replay.transition(i + h as usize).obs,
                    "transition {i}"
                );
            }
            assert!((1..=3).contains(&h), "transition {i}: horizon {h}");
            assert_eq!(
                (t3.obs, t3.act),
                (steps[0].obs, steps[0].act),
                "transition {i}"
            );
            let mut folded = steps[0].rew;
            for (j, t) in steps.iter().enumerate().skip(1) {
                folded += gamma.powi(j as i32) * t.rew;
            }
            assert_eq!(t3.rew.to_bits(), folded.to_bits(), "transition {i}");
            assert_eq!(t3.next_obs, last.next_obs, "transition {i}");
            // the latent model's one-step pair is the first step's
            assert_eq!(t3.step_obs, steps[0].next_obs, "transition {i}");
            assert_eq!(t3.terminal, last.terminal, "transition {i}");
            if h < 3 {
                ends.0 += 1;
                ends.1 += usize::from(t3.terminal);
            }
        }
        // the pending steps of the episode in progress are all that is missing
        assert!(one.replay.len() - three.replay.len() <= 2);
        assert!(
            ends.1 > 0 && ends.0 > ends.1,
            "short windows {ends:?}: goals or collisions, and timeouts too"
        );
    }

    #[test]
    fn rows_arrive_every_eval_interval_and_runs_are_reproducible() {
        let mut a = short_run(1000);
        let mut rows = Vec::new();
        while !a.finished() {
            rows.extend(a.step());
        }
        assert_eq!(
            rows.iter().map(|r| r.step).collect::<Vec<_>>(),
            vec![200, 400, 600, 800, 1000]
        );
        assert_eq!(a.state.episode, 5);
        assert_eq!(rows[0].critic_loss, 0.0, "no updates during warm-up");
        assert!(rows[4].critic_loss > 0.0);
        let mut b = short_run(1000);
        while !b.finished() {
            b.step();
        }
        assert_eq!(a.agent.actor.params, b.agent.actor.params);
    }
}

//! A training run on disk: its configuration, agent, checkpoints, metrics, weights and report.
//!
//! ```text
//! <run dir>/config.toml       everything needed to rerun (algorithm, widths, world, seeds)
//! <run dir>/metrics.csv       one row per evaluation window (the paper's figures 1-4)
//! <run dir>/checkpoint.bin    agent + loop state + the run's actions (which rebuild the
//!                             replay buffer and the episode in progress; docs/design.md §6),
//!                             written atomically (temp + rename): a run killed at any point
//!                             and resumed ends with the same weights, byte for byte; its copy
//!                             of the configuration is TOML, so it survives new config fields
//! <run dir>/policy.itd3       the exported f32 weight file; policy-int8.itd3 the int8 one
//! <run dir>/report.json       held-out results; report.md the same for people
//! <run dir>/plots/*.png       curves and evaluation trajectories
//! ```

pub mod export;
pub mod finalists;
pub mod quantize;

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use itd3_core::{Encoding, ObsSpec, Preset};
use serde::{Deserialize, Serialize};

use crate::env::world::{
    GeneratorConfig, NavWorld, ProgressMetric, WorldConfig, WorldError, PRIVILEGED_DIM,
};
use crate::nn::Linear;
use crate::rl::agent::{Agent, Policy, UpdateStats};
use crate::rl::core::AgentState;
use crate::rl::eval::{evaluate, EvalReport};
use crate::rl::itd3::{Itd3, Itd3Config};
use crate::rl::replay::{Batch, ReplayBuffer, SequenceSpec};
use crate::rl::seeds::{EpisodeSet, FINAL_VALIDATION_START};
use crate::rl::td3::Td3;
use crate::rl::train::{Experience, LoopState, MetricsRow, TrainConfig};
use crate::run::export::{weight_file, Exportable};
use crate::run::finalists::{Finalist, Finalists};

/// Share of training (and validation) episodes in procedural rooms unless a run says otherwise:
/// 0.625, so that with the dead-end offices each of the other four kinds keeps the eighth of
/// all episodes it had at 0.5 without them (docs/design.md §1; runs before it had 0.5).
pub const DEFAULT_GENERATED_SHARE: f32 = 0.625;

/// Whether a run's procedural rooms include dead-end offices (offices off a corridor, each a
/// dead end, as in `office.toml`) unless it says otherwise (`train_generator.dead_end_offices`,
/// ours; docs/design.md §1). Measured in the README over three seeds of ITD3 and of TD3, with
/// the share at 0.625: `office` 77.8 → 84.9 % for ITD3, every other room at the bar.
pub const DEFAULT_DEAD_END_OFFICES: bool = true;

/// How a run's progress reward measures the goal distance unless it says otherwise: along the
/// free path (docs/design.md §1); `straight` is the paper's reading.
pub const DEFAULT_PROGRESS_METRIC: ProgressMetric = ProgressMetric::Geodesic;

/// Updates between refreshes of the value clipping's range unless a run says otherwise: 0,
/// the paper's unclipped target. TD7 refreshes every 250 updates (its target-update period),
/// which is what `--value-clip-every 250` gives (docs/design.md §3).
pub const DEFAULT_VALUE_CLIP_EVERY: usize = 0;

/// Steps per stored transition unless a run says otherwise: 8-step returns (ours; the paper's
/// target is one-step, `--n-step 1`). Measured in the README: far fewer collisions in rooms
/// never trained on, at the same success (docs/design.md §3).
pub const DEFAULT_N_STEP: usize = 8;

/// The longest training episode a run may ask for (`training_episode_steps`).
pub const MAX_TRAINING_EPISODE_STEPS: usize = 100_000;

/// The longest n-step return a run may ask for (`train.n_step`): past a few hundred steps
/// the "return" is a whole episode's and the pending window a whole episode's states.
pub const MAX_N_STEP: usize = 500;

/// Candidate actions of the action search unless a run says otherwise: 8 (ours; the paper's
/// actor loss has none, `--action-search 0`). Measured in the README over three seeds of the
/// default command: success higher in eight of nine rooms, inside the seeds' spread
/// (docs/design.md §3).
pub const DEFAULT_ACTION_SEARCH: usize = 8;

/// Whether runs learn from mirror images of their transitions unless they say otherwise
/// (`train.mirror`, ours; docs/design.md §3; the README measures it).
pub const DEFAULT_MIRROR: bool = true;

/// Weight of the variance floor under ITD3's latent unless a run says otherwise
/// (`agent.latent_variance_weight`, ours; docs/design.md §4): 1, so that the latent cannot
/// collapse to one point as it does under the paper's loss (0). TD3 has no latent and keeps 0.
/// Measured in the README ("The latent collapses …").
pub const DEFAULT_LATENT_VARIANCE_WEIGHT: f32 = 1.0;

/// Best evaluations a run validates again at its end to pick the policy it keeps, unless it
/// says otherwise (`train.finalists`, ours; docs/design.md §2): 1, the best evaluation is
/// kept. The README measures 5 (`--finalists 5`).
pub const DEFAULT_FINALISTS: usize = 1;

/// Episodes of that second validation when a run has more than one finalist, unless it says
/// otherwise (`train.final_validation_episodes`).
pub const DEFAULT_FINAL_VALIDATION_EPISODES: usize = 2000;

/// The most finalists a run may ask for (`train.finalists`): each is a weight file in memory
/// and in every checkpoint.
pub const MAX_FINALISTS: usize = 100;

/// Most candidate actions the action search may compare (`agent.td3.action_search`).
pub const MAX_ACTION_SEARCH: usize = 1024;

/// The exploration noise unless a run says otherwise (the training loop's own default).
pub use crate::rl::train::DEFAULT_EXPLORATION_NOISE;

/// Which algorithm (and ablation) a run trains.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// Plain TD3.
    Td3,
    /// ITD3 as in the paper.
    Itd3,
    /// ITD3 without the intrinsic reward (β = 0).
    Itd3NoIntrinsic,
    /// ITD3 without the MMD term (λ = 0).
    Itd3NoMmd,
    /// ITD3 with the paper's intrinsic normaliser read literally: a running maximum that never
    /// decays (`intrinsic_max_decay = 1`, docs/design.md §4).
    Itd3RunningMax,
}

impl Algo {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Td3 => "td3",
            Algo::Itd3 => "itd3",
            Algo::Itd3NoIntrinsic => "itd3-no-intrinsic",
            Algo::Itd3NoMmd => "itd3-no-mmd",
            Algo::Itd3RunningMax => "itd3-running-max",
        }
    }
}

/// Everything that defines a run; saved as `config.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Algorithm.
    pub algo: Algo,
    /// Width preset (`paper` or `compact`), recorded for reports; the widths themselves are in
    /// `agent`.
    pub preset: PresetName,
    /// Threads for the updates (results depend on it only through float summation order).
    pub threads: usize,
    /// Held-out episodes of the final evaluation.
    pub final_eval_episodes: usize,
    /// Steps before a training or validation episode is cut short (a truncation, as a timeout
    /// is), in place of the world's `episode.max_steps`, which the held-out test episodes keep
    /// (ours, an option; docs/design.md §2). Absent, the default: the world's own limit
    /// everywhere, as in the paper's protocol.
    #[serde(default)]
    pub training_episode_steps: Option<usize>,
    /// The loop.
    pub train: TrainConfig,
    /// Hyper-parameters (TD3 uses its `td3` part).
    pub agent: Itd3Config,
    /// The world the run validates and tests on, written out in full.
    pub world: WorldConfig,
    /// Procedural rooms mixed into the training episodes (and the validation episodes that
    /// pick the kept policy): `share` of them are generated rooms, the rest the world's own.
    /// Absent: train on the world alone, as the paper does.
    #[serde(default)]
    pub train_generator: Option<GeneratorConfig>,
}

/// A serialisable preset name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum PresetName {
    /// Hidden 256, latent 256.
    Paper,
    /// Hidden 128, latent 64.
    Compact,
}

impl PresetName {
    /// The core preset.
    pub fn preset(self) -> Preset {
        match self {
            PresetName::Paper => Preset::Paper,
            PresetName::Compact => Preset::Compact,
        }
    }

    /// Threads a run of `algo` at this preset updates on unless it says otherwise: two, except
    /// TD3 at the compact widths, whose products are too small to split (one thread is as fast
    /// as two and leaves the other core free). ITD3's encoder, predictor and action search make
    /// its compact update about four times TD3's, and a second thread makes it 1.8 times as
    /// fast (README, "Twice the width").
    pub fn default_threads(self, algo: Algo) -> usize {
        match (self, algo) {
            (PresetName::Compact, Algo::Td3) => 1,
            _ => 2,
        }
    }
}

impl RunConfig {
    /// A run of `algo` at `preset` widths with the defaults of docs/design.md §3–4.
    pub fn new(algo: Algo, preset: PresetName, mut world: WorldConfig) -> Self {
        let p = preset.preset();
        let mut agent = Itd3Config::default();
        agent.td3.hidden = p.hidden();
        agent.latent = p.latent();
        // every navigation policy gets the same saturation penalty (see Td3Config)
        agent.td3.saturation_penalty = 0.1;
        // our intrinsic normaliser (docs/design.md §4); 1.0 is the paper's literal reading
        agent.intrinsic_max_decay = crate::rl::itd3::DECAYING_MAX;
        world.reward.progress_metric = DEFAULT_PROGRESS_METRIC;
        agent.td3.value_clip_every = DEFAULT_VALUE_CLIP_EVERY;
        agent.td3.action_search = DEFAULT_ACTION_SEARCH;
        if algo != Algo::Td3 {
            agent.latent_variance_weight = DEFAULT_LATENT_VARIANCE_WEIGHT;
        }
        let train = TrainConfig {
            n_step: DEFAULT_N_STEP,
            mirror: DEFAULT_MIRROR,
            ..TrainConfig::default()
        };
        match algo {
            Algo::Itd3NoIntrinsic => agent.beta = 0.0,
            Algo::Itd3NoMmd => agent.lambda = 0.0,
            Algo::Itd3RunningMax => agent.intrinsic_max_decay = 1.0,
            Algo::Td3 | Algo::Itd3 => {}
        }
        Self {
            algo,
            preset,
            threads: preset.default_threads(algo),
            final_eval_episodes: 1000,
            training_episode_steps: None,
            train,
            agent,
            world,
            train_generator: Some(GeneratorConfig {
                share: DEFAULT_GENERATED_SHARE,
                dead_end_offices: DEFAULT_DEAD_END_OFFICES,
                ..GeneratorConfig::default()
            }),
        }
    }
}

impl RunConfig {
    /// Checks every field's range (the world's included); the error names the field, as in
    /// the configuration file (`train.exploration_noise`, `agent.td3.policy_delay`, …).
    pub fn validate(&self) -> Result<(), RunError> {
        let bad = |field: &str, message: String| {
            Err(RunError::Config {
                field: field.to_string(),
                message,
            })
        };
        // (field, value, lowest allowed, whether the lowest is allowed itself)
        let reals = [
            (
                "train.exploration_noise",
                self.train.exploration_noise,
                0.0,
                true,
            ),
            ("agent.td3.gamma", self.agent.td3.gamma, 0.0, true),
            ("agent.td3.tau", self.agent.td3.tau, 0.0, false),
            (
                "agent.td3.policy_noise",
                self.agent.td3.policy_noise,
                0.0,
                true,
            ),
            ("agent.td3.noise_clip", self.agent.td3.noise_clip, 0.0, true),
            ("agent.td3.actor_lr", self.agent.td3.actor_lr, 0.0, false),
            ("agent.td3.critic_lr", self.agent.td3.critic_lr, 0.0, false),
            (
                "agent.td3.saturation_penalty",
                self.agent.td3.saturation_penalty,
                0.0,
                true,
            ),
            (
                "agent.td3.policy_average",
                self.agent.td3.policy_average,
                0.0,
                true,
            ),
            (
                "agent.td3.search_weight",
                self.agent.td3.search_weight,
                0.0,
                true,
            ),
            ("agent.encoder_lr", self.agent.encoder_lr, 0.0, false),
            ("agent.beta", self.agent.beta, 0.0, true),
            ("agent.lambda", self.agent.lambda, 0.0, true),
            (
                "agent.intrinsic_max_decay",
                self.agent.intrinsic_max_decay,
                0.0,
                false,
            ),
            (
                "agent.latent_variance_weight",
                self.agent.latent_variance_weight,
                0.0,
                true,
            ),
            (
                "agent.latent_std_floor",
                self.agent.latent_std_floor,
                0.0,
                false,
            ),
        ];
        for (field, v, lo, inclusive) in reals {
            if !v.is_finite() || v < lo || (!inclusive && v == lo) {
                let op = if inclusive { "≥" } else { ">" };
                return bad(field, format!("must be finite and {op} {lo}, got {v}"));
            }
        }
        if self.agent.td3.gamma >= 1.0 {
            return bad(
                "agent.td3.gamma",
                format!("must be below 1, got {}", self.agent.td3.gamma),
            );
        }
        if self.agent.intrinsic_max_decay > 1.0 {
            return bad(
                "agent.intrinsic_max_decay",
                format!("must be at most 1, got {}", self.agent.intrinsic_max_decay),
            );
        }
        for (field, v) in [
            ("agent.td3.tau", self.agent.td3.tau),
            ("agent.td3.policy_average", self.agent.td3.policy_average),
        ] {
            if v > 1.0 {
                return bad(field, format!("must be at most 1, got {v}"));
            }
        }
        let max_width = itd3_core::spec::MAX_WIDTH;
        let counts = [
            ("threads", self.threads, 1, 1024),
            (
                "final_eval_episodes",
                self.final_eval_episodes,
                1,
                usize::MAX,
            ),
            ("train.total_steps", self.train.total_steps, 1, usize::MAX),
            (
                "train.replay_capacity",
                self.train.replay_capacity,
                self.agent.td3.batch_size,
                usize::MAX,
            ),
            ("train.eval_every", self.train.eval_every, 1, usize::MAX),
            ("train.n_step", self.train.n_step, 1, MAX_N_STEP),
            (
                "train.eval_episodes",
                self.train.eval_episodes,
                1,
                FINAL_VALIDATION_START as usize,
            ),
            ("train.finalists", self.train.finalists, 1, MAX_FINALISTS),
            (
                "train.final_validation_episodes",
                self.train.final_validation_episodes,
                0,
                usize::MAX,
            ),
            ("agent.td3.hidden", self.agent.td3.hidden, 1, max_width),
            (
                "agent.td3.policy_delay",
                self.agent.td3.policy_delay,
                1,
                usize::MAX,
            ),
            (
                "agent.td3.batch_size",
                self.agent.td3.batch_size,
                1,
                1 << 20,
            ),
            ("agent.latent", self.agent.latent, 1, max_width),
            (
                "agent.td3.action_search",
                self.agent.td3.action_search,
                0,
                MAX_ACTION_SEARCH,
            ),
            (
                "agent.td3.recurrent_units",
                self.agent.td3.recurrent_units,
                0,
                max_width,
            ),
            (
                "agent.td3.recurrent_burn_in",
                self.agent.td3.recurrent_burn_in,
                0,
                MAX_TRAINING_EPISODE_STEPS,
            ),
            (
                "agent.td3.recurrent_block",
                self.agent.td3.recurrent_block,
                1,
                self.agent.td3.batch_size,
            ),
        ];
        // an absent training episode length is the world's own, checked with the world
        let training_episode_steps = self
            .training_episode_steps
            .map(|n| ("training_episode_steps", n, 1, MAX_TRAINING_EPISODE_STEPS));
        for (field, v, lo, hi) in counts.into_iter().chain(training_episode_steps) {
            if v < lo || v > hi {
                let range = if hi == usize::MAX {
                    format!("at least {lo}")
                } else {
                    format!("{lo}..={hi}")
                };
                return bad(field, format!("must be {range}, got {v}"));
            }
        }
        if self.threads > self.agent.td3.batch_size {
            return bad(
                "threads",
                format!(
                    "must not exceed the batch size {} (each thread takes a slice of it), got {}",
                    self.agent.td3.batch_size, self.threads
                ),
            );
        }
        self.world.validate()?;
        if let Some(g) = &self.train_generator {
            g.validate()?;
        }
        Ok(())
    }

    /// Width of the privileged tail the training world appends for the critics
    /// (`agent.td3.privileged_critic`; 0 without it).
    pub fn privileged_dim(&self) -> usize {
        if self.agent.td3.privileged_critic {
            PRIVILEGED_DIM
        } else {
            0
        }
    }

    /// The world training and validation episodes are drawn from: [`Self::world`] with
    /// [`Self::train_generator`]'s rooms mixed in and episodes of
    /// [`Self::training_episode_steps`].
    pub fn training_world(&self) -> WorldConfig {
        let mut w = self.world.clone();
        if self.train_generator.is_some() {
            w.generator = self.train_generator;
        }
        if let Some(n) = self.training_episode_steps {
            w.episode.max_steps = n;
        }
        w
    }
}

/// Why a run could not go on; every message is a sentence for the user.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// A file operation failed.
    #[error("{what} {path}: {source}")]
    Io {
        /// What was being done.
        what: &'static str,
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The world is invalid.
    #[error(transparent)]
    World(#[from] WorldError),
    /// A configuration or checkpoint file could not be read.
    #[error("{path} is not a valid {what}: {message}")]
    Format {
        /// What the file should have been.
        what: &'static str,
        /// The file.
        path: String,
        /// The parser's message.
        message: String,
    },
    /// A run configuration field is out of range.
    #[error("run configuration: `{field}` {message}")]
    Config {
        /// The field, as in `config.toml`.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A weight file could not be written or used.
    #[error("weight file: {0}")]
    Weights(String),
    /// A run, checkpoint or configuration problem not covered above (a checkpoint from another
    /// configuration, a thread pool that cannot start, a plot that cannot be drawn).
    #[error("{0}")]
    Run(String),
    /// A checkpoint's experience could not be rebuilt from its actions.
    #[error("cannot resume: {0}")]
    Resume(#[from] crate::rl::train::ResumeError),
    /// A hardware-in-the-loop run failed.
    #[error(transparent)]
    Hil(#[from] crate::hil::HilError),
    /// The run directory exists already.
    #[error("run directory {0} already exists; pass --resume {0} to continue it, or choose another --out")]
    Exists(String),
}

/// Maps an I/O error on `path` to [`RunError::Io`].
pub(crate) fn io<'p>(
    what: &'static str,
    path: &'p Path,
) -> impl FnOnce(std::io::Error) -> RunError + 'p {
    move |source| RunError::Io {
        what,
        path: path.display().to_string(),
        source,
    }
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, synced, then
/// renamed over the target, so a run killed mid-write leaves the previous file intact.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), RunError> {
    let tmp = path.with_extension("tmp");
    let mut f = fs::File::create(&tmp).map_err(io("cannot create", &tmp))?;
    f.write_all(bytes).map_err(io("cannot write", &tmp))?;
    f.sync_all().map_err(io("cannot sync", &tmp))?;
    fs::rename(&tmp, path).map_err(io("cannot replace", path))
}

/// TD3 or ITD3 behind one interface.
pub enum AnyAgent {
    /// Plain TD3.
    Td3(Box<Td3>),
    /// ITD3 and its ablations.
    Itd3(Box<Itd3>),
}

impl AnyAgent {
    /// A fresh agent for a configuration.
    pub fn new(cfg: &RunConfig, obs_dim: usize) -> Self {
        let seed = cfg.train.seed;
        let privileged = cfg.privileged_dim();
        match cfg.algo {
            Algo::Td3 => AnyAgent::Td3(Box::new(Td3::with_privileged(
                obs_dim,
                privileged,
                2,
                cfg.agent.td3,
                seed,
                cfg.threads,
            ))),
            _ => AnyAgent::Itd3(Box::new(Itd3::with_privileged(
                obs_dim,
                privileged,
                2,
                cfg.agent,
                seed,
                cfg.threads,
            ))),
        }
    }

    /// The learnable state.
    pub fn snapshot(&self) -> AgentState {
        match self {
            AnyAgent::Td3(a) => a.snapshot(),
            AnyAgent::Itd3(a) => a.snapshot(),
        }
    }

    /// Restores a snapshot.
    pub fn restore(&mut self, s: AgentState) -> Result<(), String> {
        match self {
            AnyAgent::Td3(a) => a.restore(s),
            AnyAgent::Itd3(a) => a.restore(s),
        }
    }

    /// The deployed policy ([`Agent::with_deployed`]: the policy average, if the run keeps
    /// one) as an f32 weight file: what a snapshot, a finalist and the kept policy are.
    pub fn deployed_weight_file(&mut self, obs: &ObsSpec) -> Result<Vec<u8>, RunError> {
        self.with_deployed(|a| weight_file(a, obs, Encoding::F32))
            .map_err(|e| RunError::Weights(e.to_string()))
    }
}

impl Policy for AnyAgent {
    fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        match self {
            AnyAgent::Td3(a) => a.act(obs, action),
            AnyAgent::Itd3(a) => a.act(obs, action),
        }
    }

    fn reset(&mut self) {
        match self {
            AnyAgent::Td3(a) => a.reset(),
            AnyAgent::Itd3(a) => a.reset(),
        }
    }
}

impl Agent for AnyAgent {
    fn update(&mut self, batch: &Batch) -> UpdateStats {
        match self {
            AnyAgent::Td3(a) => a.update(batch),
            AnyAgent::Itd3(a) => a.update(batch),
        }
    }

    fn batch_size(&self) -> usize {
        match self {
            AnyAgent::Td3(a) => a.batch_size(),
            AnyAgent::Itd3(a) => a.batch_size(),
        }
    }

    fn gamma(&self) -> f32 {
        match self {
            AnyAgent::Td3(a) => a.gamma(),
            AnyAgent::Itd3(a) => a.gamma(),
        }
    }

    fn swap_deployed(&mut self) {
        match self {
            AnyAgent::Td3(a) => a.swap_deployed(),
            AnyAgent::Itd3(a) => a.swap_deployed(),
        }
    }

    fn sequence_spec(&self, n_step: usize) -> Option<SequenceSpec> {
        match self {
            AnyAgent::Td3(a) => a.sequence_spec(n_step),
            AnyAgent::Itd3(a) => a.sequence_spec(n_step),
        }
    }

    fn memory_state(&self) -> Vec<f32> {
        match self {
            AnyAgent::Td3(a) => a.memory_state(),
            AnyAgent::Itd3(a) => a.memory_state(),
        }
    }

    fn set_memory_state(&mut self, state: &[f32]) {
        match self {
            AnyAgent::Td3(a) => a.set_memory_state(state),
            AnyAgent::Itd3(a) => a.set_memory_state(state),
        }
    }
}

impl Exportable for AnyAgent {
    fn model_spec(&self) -> itd3_core::ModelSpec {
        match self {
            AnyAgent::Td3(a) => a.model_spec(),
            AnyAgent::Itd3(a) => a.model_spec(),
        }
    }

    fn inference_layers(&self) -> Vec<(Linear, &[f32])> {
        match self {
            AnyAgent::Td3(a) => Exportable::inference_layers(a.as_ref()),
            AnyAgent::Itd3(a) => Exportable::inference_layers(a.as_ref()),
        }
    }
}

/// What a checkpoint holds ([`read_checkpoint`], [`write_checkpoint`]; docs/design.md §6).
pub struct Checkpoint {
    /// The run's configuration (a resumed run must match it).
    pub config: RunConfig,
    /// Networks and counters.
    pub agent: AgentState,
    /// Loop counters and metrics so far.
    pub state: LoopState,
    /// Experience: the run's actions, or its replay buffer once that has wrapped.
    pub experience: Experience,
    /// The run's best evaluations so far, with their policies (none before the first).
    pub finalists: Finalists,
}

/// The oldest checkpoint layout, the whole struct in postcard, still read.
#[derive(Deserialize)]
struct CheckpointV1 {
    config: RunConfig,
    agent: AgentState,
    state: LoopState,
    replay: ReplayBuffer,
    #[serde(default)]
    best: Option<BestPolicy>,
}

/// What checkpoints before the finalists kept of the policy a run keeps: its best evaluation,
/// with the whole agent of that step.
#[derive(Deserialize)]
#[cfg_attr(test, derive(Serialize))]
struct BestPolicy {
    step: usize,
    validation: EvalReport,
    agent: AgentState,
}

impl BestPolicy {
    /// The one finalist it stands for: its agent's deployed policy as an f32 weight file.
    fn into_finalists(best: Option<BestPolicy>, cfg: &RunConfig) -> Result<Finalists, RunError> {
        let Some(b) = best else {
            return Ok(Finalists::default());
        };
        let mut agent = AnyAgent::new(cfg, obs_dim(&cfg.world));
        agent.restore(b.agent).map_err(RunError::Run)?;
        let weights = agent.deployed_weight_file(&cfg.world.obs_spec())?;
        Ok(Finalists(vec![Finalist {
            step: b.step,
            validation: b.validation,
            weights,
        }]))
    }
}

/// Paths inside a run directory.
pub struct RunDir(pub PathBuf);

impl RunDir {
    /// `config.toml`.
    pub fn config(&self) -> PathBuf {
        self.0.join("config.toml")
    }
    /// `checkpoint.bin`.
    pub fn checkpoint(&self) -> PathBuf {
        self.0.join("checkpoint.bin")
    }
    /// `metrics.csv`.
    pub fn metrics(&self) -> PathBuf {
        self.0.join("metrics.csv")
    }
    /// `report.json`: written when the run has finished (its held-out results).
    pub fn report(&self) -> PathBuf {
        self.0.join("report.json")
    }
    /// `report.md`: the same for people.
    pub fn report_md(&self) -> PathBuf {
        self.0.join("report.md")
    }
    /// `policy.itd3` or `policy-int8.itd3`.
    pub fn weights(&self, encoding: Encoding) -> PathBuf {
        match encoding {
            Encoding::F32 => self.0.join("policy.itd3"),
            Encoding::Int8 => self.0.join("policy-int8.itd3"),
        }
    }
    /// `finalists.csv`: the finalists' second validation, when there was one.
    pub fn finalists(&self) -> PathBuf {
        self.0.join("finalists.csv")
    }
    /// `plots/`.
    pub fn plots(&self) -> PathBuf {
        self.0.join("plots")
    }
    /// `policies/`: the policy of every evaluation (`train --snapshots`).
    pub fn policies(&self) -> PathBuf {
        self.0.join("policies")
    }
    /// `snapshots-WORLD.csv`: every snapshot's rates on a world (`sweep`); characters of the
    /// world's name other than letters, digits, `-` and `_` become `_`.
    pub fn sweep(&self, world: &str) -> PathBuf {
        let name: String = world
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        self.0.join(format!("snapshots-{name}.csv"))
    }
    /// `policies/step-NNNNNNN.itd3`: the f32 policy evaluated at `step`.
    pub fn snapshot(&self, step: usize) -> PathBuf {
        self.policies().join(format!("step-{step:07}.itd3"))
    }
}

/// First bytes of a checkpoint whose configuration is TOML, whose experience is an
/// [`Experience`] (the run's actions, or its replay buffer) and which keeps the run's
/// [`Finalists`].
const CHECKPOINT_MAGIC: &[u8; 8] = b"ITD3CK04";

/// First bytes of the layout before it, still read: as today's, with the best evaluation's
/// whole agent in place of the finalists.
const CHECKPOINT_MAGIC_V3: &[u8; 8] = b"ITD3CK03";

/// First bytes of the layout before that, still read: the configuration as TOML and the
/// replay buffer itself. A checkpoint with no magic is the oldest layout, the whole
/// [`CheckpointV1`] in postcard, which begins with the algorithm's variant index (0 or 1).
const CHECKPOINT_MAGIC_V2: &[u8; 8] = b"ITD3CK02";

/// What follows [`CHECKPOINT_MAGIC`]: the configuration as `config.toml` text, then the rest
/// of the [`Checkpoint`] in postcard.
type CheckpointBody = (String, AgentState, LoopState, Experience, Finalists);

/// What follows [`CHECKPOINT_MAGIC_V3`].
type CheckpointBodyV3 = (
    String,
    AgentState,
    LoopState,
    Experience,
    Option<BestPolicy>,
);

/// What follows [`CHECKPOINT_MAGIC_V2`].
type CheckpointBodyV2 = (
    String,
    AgentState,
    LoopState,
    ReplayBuffer,
    Option<BestPolicy>,
);

/// Reads a checkpoint file of any layout. Its configuration is TOML, so a checkpoint written
/// before a configuration field was added still resumes (the field takes its documented
/// default, as in an older `config.toml`). An older layout's best evaluation becomes the one
/// finalist.
pub fn read_checkpoint(path: &Path) -> Result<Checkpoint, RunError> {
    let bytes = fs::read(path).map_err(io("cannot read checkpoint", path))?;
    let bad = |message: String| RunError::Format {
        what: "checkpoint (written by another version, or damaged)",
        path: path.display().to_string(),
        message,
    };
    let toml = |config: String| {
        toml::from_str::<RunConfig>(&config).map_err(|e| bad(format!("its configuration: {e}")))
    };
    let (config, agent, state, experience, best) =
        if let Some(body) = bytes.strip_prefix(CHECKPOINT_MAGIC) {
            let (config, agent, state, experience, finalists): CheckpointBody =
                postcard::from_bytes(body).map_err(|e| bad(e.to_string()))?;
            return Ok(Checkpoint {
                config: toml(config)?,
                agent,
                state,
                experience,
                finalists,
            });
        } else if let Some(body) = bytes.strip_prefix(CHECKPOINT_MAGIC_V3) {
            let (config, agent, state, experience, best): CheckpointBodyV3 =
                postcard::from_bytes(body).map_err(|e| bad(e.to_string()))?;
            (toml(config)?, agent, state, experience, best)
        } else if let Some(body) = bytes.strip_prefix(CHECKPOINT_MAGIC_V2) {
            let (config, agent, state, replay, best): CheckpointBodyV2 =
                postcard::from_bytes(body).map_err(|e| bad(e.to_string()))?;
            (
                toml(config)?,
                agent,
                state,
                Experience::Buffer(replay),
                best,
            )
        } else {
            let v1: CheckpointV1 = postcard::from_bytes(&bytes).map_err(|e| bad(e.to_string()))?;
            let replay = Experience::Buffer(v1.replay);
            (v1.config, v1.agent, v1.state, replay, v1.best)
        };
    let finalists = BestPolicy::into_finalists(best, &config)?;
    Ok(Checkpoint {
        config,
        agent,
        state,
        experience,
        finalists,
    })
}

/// Whether the checkpoint at `path` is of today's layout (`ITD3CK04`).
pub fn is_current_checkpoint(path: &Path) -> Result<bool, RunError> {
    let mut magic = [0u8; 8];
    let mut f = fs::File::open(path).map_err(io("cannot read checkpoint", path))?;
    use std::io::Read;
    Ok(f.read_exact(&mut magic).is_ok() && &magic == CHECKPOINT_MAGIC)
}

/// Writes a checkpoint atomically: eight magic bytes (`ITD3CK04`), the configuration as TOML,
/// the rest in postcard.
pub fn write_checkpoint(path: &Path, ck: &Checkpoint) -> Result<(), RunError> {
    let config = config_toml(&ck.config)?;
    let body = (&config, &ck.agent, &ck.state, &ck.experience, &ck.finalists);
    let mut bytes = CHECKPOINT_MAGIC.to_vec();
    postcard::to_io(&body, &mut bytes)
        .map_err(|e| RunError::Run(format!("cannot encode checkpoint: {e}")))?;
    write_atomic(path, &bytes)
}

/// What a comparison needs of one `metrics.csv` row: the step, the wall time and the
/// validation success.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetricsPoint {
    /// Environment steps so far.
    pub step: usize,
    /// Wall-clock seconds of training so far.
    pub wall_seconds: f64,
    /// Validation success at this step.
    pub eval_success: f64,
}

/// Reads [`MetricsPoint`]s from a `metrics.csv` that [`write_metrics`] wrote. A comparison
/// reads these rather than the checkpoint, which also holds the replay buffer and whose
/// binary format changes when the agent's state does.
pub fn read_metrics(path: &Path) -> Result<Vec<MetricsPoint>, RunError> {
    let text = fs::read_to_string(path).map_err(io("cannot read metrics", path))?;
    let bad = |line: usize, message: String| RunError::Format {
        what: "metrics file",
        path: path.display().to_string(),
        message: format!("line {line}: {message}"),
    };
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let column = |name: &str| {
        header
            .iter()
            .position(|c| *c == name)
            .ok_or_else(|| bad(1, format!("no column `{name}`")))
    };
    let (step, wall, success) = (
        column("step")?,
        column("wall_seconds")?,
        column("eval_success")?,
    );
    lines
        .enumerate()
        .map(|(k, line)| {
            let fields: Vec<&str> = line.split(',').collect();
            let field = |c: usize, name: &str| {
                fields
                    .get(c)
                    .ok_or_else(|| bad(k + 2, format!("no `{name}` field")))
            };
            let number = |c: usize, name: &str| {
                field(c, name)?
                    .parse::<f64>()
                    .map_err(|e| bad(k + 2, format!("`{name}`: {e}")))
            };
            Ok(MetricsPoint {
                step: field(step, "step")?
                    .parse()
                    .map_err(|e| bad(k + 2, format!("`step`: {e}")))?,
                wall_seconds: number(wall, "wall_seconds")?,
                eval_success: number(success, "eval_success")?,
            })
        })
        .collect()
}

/// Writes the metrics rows as CSV.
pub fn write_metrics(path: &Path, rows: &[MetricsRow]) -> Result<(), RunError> {
    let mut s = String::from(
        "step,wall_seconds,episodes,train_success,eval_success,eval_collision,eval_timeout,eval_return,eval_mean_steps_to_goal,critic_loss,actor_loss,q_mean,target_q_mean,q_max,encoder_loss,intrinsic_mean\n",
    );
    for r in rows {
        s.push_str(&format!(
            "{},{:.3},{},{:.4},{:.4},{:.4},{:.4},{:.4},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}\n",
            r.step,
            r.wall_seconds,
            r.episodes,
            r.train_success,
            r.eval.success_rate,
            r.eval.collision_rate,
            r.eval.timeout_rate,
            r.eval.mean_return,
            r.eval.mean_steps_to_goal.map(|v| format!("{v:.2}")).unwrap_or_default(),
            r.critic_loss,
            r.actor_loss,
            r.q_mean,
            r.target_q_mean,
            r.q_max,
            r.encoder_loss,
            r.intrinsic_mean,
        ));
    }
    write_atomic(path, s.as_bytes())
}

/// Floats of runtime scratch the trainer's evaluation allows: any preset up to widths of about
/// 1,000 fits.
pub(crate) const EVAL_SCRATCH: usize = 8192;

/// A weight file evaluated through `itd3-embedded`, the code that runs on the robot.
pub struct RuntimePolicy<'a> {
    runtime: itd3_embedded::Policy<'a, EVAL_SCRATCH>,
}

impl<'a> RuntimePolicy<'a> {
    /// Loads a weight file, requiring the world's observation spec.
    pub fn load(bytes: &'a [u8], obs: &ObsSpec) -> Result<Self, RunError> {
        let runtime =
            itd3_embedded::Policy::new(bytes).map_err(|e| RunError::Weights(e.to_string()))?;
        if runtime.obs_spec() != obs {
            return Err(RunError::Weights(format!(
                "the file was trained for another observation spec ({:?}) than this world's ({:?})",
                runtime.obs_spec(),
                obs
            )));
        }
        Ok(Self { runtime })
    }

    /// The learned memory's state (empty without one).
    pub fn memory_state(&self) -> &[f32] {
        self.runtime.memory_state()
    }
}

impl Policy for RuntimePolicy<'_> {
    fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        let a = self.runtime.act(obs);
        action[..2].copy_from_slice(&a.normalized);
    }

    fn reset(&mut self) {
        self.runtime.reset();
    }
}

/// What [`world_for_weights`] changed in a world's sensor to feed a weight file's policy.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorAdapted {
    /// The world's own bin count, if its scan is binned into the file's other count.
    pub beams: Option<usize>,
    /// The world's own LiDAR range (m), if it reaches farther than the file's: the policy's
    /// `bin_scan` clips every return to its own range, so the world is simulated at that.
    pub max_range: Option<f32>,
}

/// The world as a weight file's policy reads it: the world's LiDAR (its returns per turn,
/// range, noise, dropout) binned into the file's observation bins, as a robot's runtime bins
/// its own scan with the file's spec, with the file's observation memory and goal-distance
/// scale. The bin count, the memory and the goal scale belong to the policy, not to the room
/// (docs/design.md §1); a LiDAR that reaches farther than the file's range reads, after the
/// policy's `bin_scan`, as one of the file's range, and is simulated so. Any other difference
/// of observation spec (a shorter range, other action bounds) is still refused by
/// [`RuntimePolicy::load`]. Returns the world and what was changed in its sensor.
pub fn world_for_weights(
    world: &WorldConfig,
    bytes: &[u8],
) -> Result<(WorldConfig, SensorAdapted), RunError> {
    let file = itd3_core::weights::WeightFile::decode(bytes)
        .map_err(|e| RunError::Weights(e.to_string()))?;
    let obs = file.header.obs;
    let mut world = world.clone();
    let sensor = &mut world.sensor;
    sensor.memory = crate::env::world::MemoryConfig::of(obs.memory);
    sensor.goal_distance_scale = obs.goal_distance_scale;
    let mut adapted = SensorAdapted::default();
    if sensor.beams != obs.beams {
        adapted.beams = Some(std::mem::replace(&mut sensor.beams, obs.beams));
    }
    if sensor.max_range > obs.max_range {
        adapted.max_range = Some(std::mem::replace(&mut sensor.max_range, obs.max_range));
    }
    world.validate()?;
    Ok((world, adapted))
}

/// Evaluates a weight file through the runtime on held-out episodes of a world.
pub fn evaluate_file(
    bytes: &[u8],
    world: &WorldConfig,
    episodes: usize,
    seed: u64,
) -> Result<EvalReport, RunError> {
    evaluate_file_on(bytes, world, episodes, EpisodeSet::Test(seed))
}

/// Evaluates a weight file through the runtime on the first `episodes` of `set` in a world.
pub fn evaluate_file_on(
    bytes: &[u8],
    world: &WorldConfig,
    episodes: usize,
    set: EpisodeSet,
) -> Result<EvalReport, RunError> {
    let mut env = NavWorld::new(world.clone())?;
    let mut policy = RuntimePolicy::load(bytes, env.obs_spec())?;
    Ok(evaluate(&mut policy, &mut env, episodes, set, |_, _, _| {}))
}

/// Writes a run's kept policy into its directory: the f32 weight file, and the int8 one
/// calibrated on the f32 policy's own validation episodes of the run's training world
/// ([`calibrated_int8_of`]).
pub fn export_both(f32_file: &[u8], cfg: &RunConfig, dir: &RunDir) -> Result<(), RunError> {
    write_atomic(&dir.weights(Encoding::F32), f32_file)?;
    write_atomic(
        &dir.weights(Encoding::Int8),
        &calibrated_int8_of(f32_file, cfg)?,
    )
}

/// The int8 file of a run's f32 weight file, its rounding fitted to the f32 policy's
/// observations over the first [`quantize::CALIBRATION_EPISODES`] validation episodes of the
/// run's training world (`docs/design.md` §5).
pub fn calibrated_int8_of(f32_file: &[u8], cfg: &RunConfig) -> Result<Vec<u8>, RunError> {
    let observations = quantize::calibration_observations(
        f32_file,
        &cfg.training_world(),
        cfg.train.seed,
        quantize::CALIBRATION_EPISODES,
    )?;
    quantize::calibrated_int8(f32_file, &observations)
}

/// The observation dimension of a world.
pub fn obs_dim(world: &WorldConfig) -> usize {
    world.obs_spec().obs_dim()
}

/// Makes `dir` (and `plots/`), refusing an existing run.
pub fn create_run_dir(dir: &Path) -> Result<RunDir, RunError> {
    if dir.join("config.toml").exists() {
        return Err(RunError::Exists(dir.display().to_string()));
    }
    let rd = RunDir(dir.to_path_buf());
    fs::create_dir_all(rd.plots()).map_err(io("cannot create run directory", dir))?;
    Ok(rd)
}

/// Reads a run's `config.toml`.
pub fn read_config(path: &Path) -> Result<RunConfig, RunError> {
    let text = fs::read_to_string(path).map_err(io("cannot read run configuration", path))?;
    let cfg: RunConfig = toml::from_str(&text).map_err(|e| RunError::Format {
        what: "run configuration",
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    cfg.validate().map_err(|e| RunError::Format {
        what: "run configuration",
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    Ok(cfg)
}

/// A run configuration as `config.toml` text (also a checkpoint's copy of it).
fn config_toml(cfg: &RunConfig) -> Result<String, RunError> {
    toml::to_string(cfg).map_err(|e| RunError::Run(format!("cannot encode run configuration: {e}")))
}

/// Writes a run's `config.toml`.
pub fn write_config(path: &Path, cfg: &RunConfig) -> Result<(), RunError> {
    write_atomic(path, config_toml(cfg)?.as_bytes())
}

/// A run of ITD3 small enough for unit tests: 1,200 steps of 16-wide networks on one thread,
/// evaluated every 400 steps on one episode.
#[cfg(test)]
pub(crate) fn tiny_config_for_tests() -> RunConfig {
    let mut cfg = RunConfig::new(Algo::Itd3, PresetName::Compact, WorldConfig::default());
    cfg.threads = 1;
    cfg.agent.td3.hidden = 16;
    cfg.agent.td3.batch_size = 32;
    cfg.agent.latent = 8;
    cfg.train.total_steps = 1_200;
    cfg.train.warmup_steps = 300;
    cfg.train.eval_every = 400;
    cfg.train.eval_episodes = 1;
    cfg.train.final_validation_episodes = 2;
    cfg
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::train::{ActionLog, ResumeError, Trainer};

    #[test]
    fn metrics_read_back_as_written() {
        let eval = |success_rate| EvalReport {
            episodes: 100,
            success_rate,
            collision_rate: 0.1,
            timeout_rate: 0.0,
            collision_or_timeout_rate: 0.1,
            mean_steps_to_goal: None,
            mean_return: -3.0,
        };
        let row = |step, wall_seconds, success| MetricsRow {
            step,
            wall_seconds,
            episodes: 7,
            train_success: 0.5,
            eval: eval(success),
            critic_loss: 1.0,
            actor_loss: -1.0,
            q_mean: 2.0,
            target_q_mean: 2.0,
            q_max: 9.0,
            encoder_loss: 0.0,
            intrinsic_mean: 0.0,
        };
        let dir = std::env::temp_dir().join(format!("itd3-metrics-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let path = dir.join("metrics.csv");
        write_metrics(&path, &[row(10_000, 12.5, 0.25), row(20_000, 30.0, 0.75)]).unwrap();
        let points = read_metrics(&path).unwrap();
        assert_eq!(
            points,
            [
                MetricsPoint {
                    step: 10_000,
                    wall_seconds: 12.5,
                    eval_success: 0.25
                },
                MetricsPoint {
                    step: 20_000,
                    wall_seconds: 30.0,
                    eval_success: 0.75
                },
            ]
        );
        fs::write(&path, "step,wall_seconds\n1,2\n").unwrap();
        let e = read_metrics(&path).unwrap_err().to_string();
        assert!(e.contains("eval_success"), "{e}");
        fs::write(&path, "step,wall_seconds,eval_success\n1,x,0.5\n").unwrap();
        let e = read_metrics(&path).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("wall_seconds"), "{e}");
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn every_preset_and_algorithm_validates() {
        for algo in [
            Algo::Td3,
            Algo::Itd3,
            Algo::Itd3NoIntrinsic,
            Algo::Itd3NoMmd,
            Algo::Itd3RunningMax,
        ] {
            for preset in [PresetName::Paper, PresetName::Compact] {
                RunConfig::new(algo, preset, WorldConfig::default())
                    .validate()
                    .unwrap();
            }
        }
    }

    #[test]
    fn an_out_of_range_field_is_refused_by_name() {
        let base = RunConfig::new(Algo::Itd3, PresetName::Compact, WorldConfig::default());
        type Breaker = Box<dyn Fn(&mut RunConfig)>;
        let cases: Vec<(&str, Breaker)> = vec![
            (
                "train.exploration_noise",
                Box::new(|c| c.train.exploration_noise = -0.1),
            ),
            (
                "agent.td3.policy_delay",
                Box::new(|c| c.agent.td3.policy_delay = 0),
            ),
            ("threads", Box::new(|c| c.threads = 0)),
            ("threads", Box::new(|c| c.threads = 300)),
            ("train.total_steps", Box::new(|c| c.train.total_steps = 0)),
            ("train.eval_every", Box::new(|c| c.train.eval_every = 0)),
            (
                "train.eval_episodes",
                Box::new(|c| c.train.eval_episodes = 0),
            ),
            (
                "train.replay_capacity",
                Box::new(|c| c.train.replay_capacity = 10),
            ),
            (
                "final_eval_episodes",
                Box::new(|c| c.final_eval_episodes = 0),
            ),
            ("agent.td3.gamma", Box::new(|c| c.agent.td3.gamma = 1.0)),
            (
                "agent.td3.gamma",
                Box::new(|c| c.agent.td3.gamma = f32::NAN),
            ),
            ("agent.td3.tau", Box::new(|c| c.agent.td3.tau = 0.0)),
            ("agent.td3.tau", Box::new(|c| c.agent.td3.tau = 1.5)),
            (
                "agent.td3.policy_noise",
                Box::new(|c| c.agent.td3.policy_noise = f32::INFINITY),
            ),
            (
                "agent.td3.noise_clip",
                Box::new(|c| c.agent.td3.noise_clip = -1.0),
            ),
            (
                "agent.td3.actor_lr",
                Box::new(|c| c.agent.td3.actor_lr = 0.0),
            ),
            (
                "agent.td3.critic_lr",
                Box::new(|c| c.agent.td3.critic_lr = -3e-4),
            ),
            (
                "agent.td3.batch_size",
                Box::new(|c| c.agent.td3.batch_size = 0),
            ),
            ("agent.td3.hidden", Box::new(|c| c.agent.td3.hidden = 0)),
            (
                "agent.td3.saturation_penalty",
                Box::new(|c| c.agent.td3.saturation_penalty = -1.0),
            ),
            (
                "agent.td3.policy_average",
                Box::new(|c| c.agent.td3.policy_average = -0.1),
            ),
            (
                "agent.td3.policy_average",
                Box::new(|c| c.agent.td3.policy_average = 1.5),
            ),
            (
                "agent.td3.action_search",
                Box::new(|c| c.agent.td3.action_search = 5000),
            ),
            (
                "agent.td3.search_weight",
                Box::new(|c| c.agent.td3.search_weight = f32::NAN),
            ),
            ("agent.latent", Box::new(|c| c.agent.latent = 5000)),
            (
                "agent.encoder_lr",
                Box::new(|c| c.agent.encoder_lr = f32::NAN),
            ),
            ("agent.beta", Box::new(|c| c.agent.beta = -0.1)),
            (
                "agent.lambda",
                Box::new(|c| c.agent.lambda = f32::NEG_INFINITY),
            ),
        ];
        for (field, break_it) in cases {
            let mut c = base.clone();
            break_it(&mut c);
            match c.validate() {
                Err(RunError::Config { field: f, message }) => {
                    assert_eq!(f, field, "{message}");
                    assert!(!message.is_empty());
                }
                other => panic!("{field}: {other:?}"),
            }
        }
        let mut c = base.clone();
        c.world.episode.max_steps = 0;
        assert!(matches!(c.validate(), Err(RunError::World(_))));
    }

    /// A weight file's bin count decides how any world's scan is binned for it; the rest of
    /// the world stays the world's, and a sensor that cannot feed those bins is refused.
    #[test]
    fn a_world_is_binned_as_the_weight_file_reads_it() {
        let mut cfg = tiny_config_for_tests();
        cfg.world.sensor.beams = 48;
        let agent = AnyAgent::new(&cfg, obs_dim(&cfg.world));
        let bytes = weight_file(&agent, &cfg.world.obs_spec(), Encoding::F32).unwrap();
        let room = WorldConfig::from_path(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/office.toml"),
        )
        .unwrap();
        assert_eq!(room.sensor.beams, 24);
        let (binned, adapted) = world_for_weights(&room, &bytes).unwrap();
        assert_eq!(
            adapted,
            SensorAdapted {
                beams: Some(24),
                max_range: None
            }
        );
        let mut expected = room.clone();
        expected.sensor.beams = 48;
        assert_eq!(binned, expected);
        assert!(RuntimePolicy::load(&bytes, &room.obs_spec()).is_err());
        let r = evaluate_file(&bytes, &binned, 2, 7).unwrap();
        assert_eq!(r.episodes, 2);
        assert_eq!(
            world_for_weights(&binned, &bytes).unwrap(),
            (binned, SensorAdapted::default())
        );
        let mut one_ray_per_bin = room.clone();
        one_ray_per_bin.sensor.rays = 24;
        assert!(matches!(
            world_for_weights(&one_ray_per_bin, &bytes),
            Err(RunError::World(_))
        ));
        assert!(matches!(
            world_for_weights(&room, &bytes[..bytes.len() / 2]),
            Err(RunError::Weights(_))
        ));
    }

    /// A policy trained with the observation's traces reads them in every room: the memory,
    /// like the bin count, comes from the weight file.
    #[test]
    fn a_world_observes_with_the_weight_files_memory() {
        let mut cfg = tiny_config_for_tests();
        cfg.world.sensor.memory = Some(crate::env::world::MemoryConfig::TRACES);
        let agent = AnyAgent::new(&cfg, obs_dim(&cfg.world));
        let bytes = weight_file(&agent, &cfg.world.obs_spec(), Encoding::Int8).unwrap();
        let room = WorldConfig::from_path(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/office.toml"),
        )
        .unwrap();
        assert!(RuntimePolicy::load(&bytes, &room.obs_spec()).is_err());
        let (traced, adapted) = world_for_weights(&room, &bytes).unwrap();
        assert_eq!(adapted, SensorAdapted::default());
        assert_eq!(traced.sensor.memory, cfg.world.sensor.memory);
        assert_eq!(evaluate_file(&bytes, &traced, 2, 7).unwrap().episodes, 2);
        // and a memoryless file takes the memory away from a world file that names one
        let plain = weight_file(&agent_without_memory(), &room.obs_spec(), Encoding::F32).unwrap();
        assert_eq!(world_for_weights(&traced, &plain).unwrap().0, room);
    }

    /// A LiDAR that reaches farther than the weight file's range is simulated at the file's
    /// range, which is what the policy's `bin_scan` makes of it; a shorter one is refused, and
    /// the goal-distance scale is the file's.
    #[test]
    fn a_longer_range_lidar_reads_as_the_weight_files_range() {
        use crate::env::Env;
        let cfg = tiny_config_for_tests();
        let bytes = weight_file(
            &agent_without_memory(),
            &cfg.world.obs_spec(),
            Encoding::F32,
        )
        .unwrap();
        let mut room = WorldConfig::from_path(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/office.toml"),
        )
        .unwrap();
        let policy_range = cfg.world.sensor.max_range;
        room.sensor.max_range = 12.0;
        room.sensor.goal_distance_scale = 30.0;
        let (seen, adapted) = world_for_weights(&room, &bytes).unwrap();
        assert_eq!(adapted.max_range, Some(12.0));
        assert_eq!(seen.sensor.max_range, policy_range);
        assert_eq!(
            seen.sensor.goal_distance_scale,
            cfg.world.sensor.goal_distance_scale
        );
        assert!(RuntimePolicy::load(&bytes, &seen.obs_spec()).is_ok());
        // The scan of the 12 m LiDAR, binned by the policy's spec, is the simulated one's.
        let mut far = NavWorld::new(room.clone()).unwrap();
        let mut near = NavWorld::new(seen).unwrap();
        let (mut a, mut b) = (vec![0.0; obs_dim(&room)], vec![0.0; obs_dim(&room)]);
        for episode in 0..5 {
            near.reset(episode, &mut a);
            far.reset(episode, &mut b);
            let spec = *near.obs_spec();
            let mut binned = vec![0.0; spec.beams];
            spec.bin_scan(&far.scan(), &mut binned).unwrap();
            assert_eq!(&a[..spec.beams], &binned[..], "episode {episode}");
        }
        room.sensor.max_range = policy_range / 2.0;
        let (short, adapted) = world_for_weights(&room, &bytes).unwrap();
        assert_eq!(adapted.max_range, None);
        assert!(RuntimePolicy::load(&bytes, &short.obs_spec()).is_err());
    }

    /// A policy with a learned memory is written as format 4 with the memory's layers; the
    /// trainer's networks rebuilt from the file act as the agent does, bit for bit, step after
    /// step (the state carried) and after a reset, and the runtime within 1e-5 of them (its
    /// cell's σ and tanh are libm's, the trainer's from its vectorised exponential).
    #[test]
    fn a_learned_memory_round_trips_through_its_weight_file() {
        use crate::rl::agent::Policy;
        let mut cfg = tiny_config_for_tests();
        cfg.agent.td3.recurrent_units = 5;
        for algo in [Algo::Td3, Algo::Itd3] {
            cfg.algo = algo;
            let mut agent = AnyAgent::new(&cfg, obs_dim(&cfg.world));
            let bytes = weight_file(&agent, &cfg.world.obs_spec(), Encoding::F32).unwrap();
            assert_eq!(
                bytes[4..6],
                itd3_core::weights::FORMAT_VERSION.to_le_bytes()
            );
            let file = itd3_core::WeightFile::decode(&bytes).unwrap();
            assert_eq!(file.header.model.recurrent, 5);
            assert_eq!(file.header.model.obs_dim, obs_dim(&cfg.world));
            let mut rebuilt = crate::run::export::policy_from_file(&bytes).unwrap();
            let mut runtime = RuntimePolicy::load(&bytes, &cfg.world.obs_spec()).unwrap();
            let n = obs_dim(&cfg.world);
            let (mut a, mut b, mut c) = ([0.0f32; 2], [0.0f32; 2], [0.0f32; 2]);
            for step in 0..12 {
                if step == 8 {
                    agent.reset();
                    rebuilt.reset();
                    runtime.reset();
                }
                let obs: Vec<f32> = (0..n)
                    .map(|j| ((step * n + j) as f32 * 0.37).sin())
                    .collect();
                agent.act(&obs, &mut a);
                rebuilt.act(&obs, &mut b);
                runtime.act(&obs, &mut c);
                assert_eq!(a, b, "{algo:?} step {step}");
                for (x, y) in a.iter().zip(&c) {
                    assert!(
                        (x - y).abs() <= 1e-5,
                        "{algo:?} step {step}: {a:?} against {c:?}"
                    );
                }
            }
        }
    }

    fn agent_without_memory() -> AnyAgent {
        let cfg = tiny_config_for_tests();
        AnyAgent::new(&cfg, obs_dim(&cfg.world))
    }

    /// Training and validation episodes run to `training_episode_steps`; the world, which the
    /// held-out test episodes use, keeps its own limit; a configuration without the field (the
    /// default, and every one written before it) trains with the world's limit.
    #[test]
    fn training_episodes_have_their_own_length() {
        let default = RunConfig::new(Algo::Itd3, PresetName::Compact, WorldConfig::default());
        assert_eq!(default.training_episode_steps, None);
        assert_eq!(default.training_world().episode.max_steps, 500);
        let mut cfg = default.clone();
        cfg.training_episode_steps = Some(1000);
        assert_eq!(cfg.training_world().episode.max_steps, 1000);
        assert_eq!(cfg.world.episode.max_steps, 500);
        let text = toml::to_string(&cfg).unwrap();
        assert!(text.contains("training_episode_steps = 1000"), "{text}");
        let old: RunConfig =
            toml::from_str(&text.replace("training_episode_steps = 1000\n", "")).unwrap();
        assert_eq!(old.training_episode_steps, None);
        assert_eq!(old.training_world().episode.max_steps, 500);
        for n in [0, MAX_TRAINING_EPISODE_STEPS + 1] {
            let mut c = cfg.clone();
            c.training_episode_steps = Some(n);
            match c.validate() {
                Err(RunError::Config { field, .. }) => assert_eq!(field, "training_episode_steps"),
                other => panic!("{n}: {other:?}"),
            }
        }
    }

    #[test]
    fn a_config_file_with_a_bad_field_is_refused_on_reading() {
        let dir = std::env::temp_dir().join(format!("itd3-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("config.toml");
        let mut c = RunConfig::new(Algo::Td3, PresetName::Compact, WorldConfig::default());
        c.train.exploration_noise = -1.0;
        std::fs::write(&path, toml::to_string(&c).unwrap()).unwrap();
        let e = read_config(&path).unwrap_err().to_string();
        assert!(e.contains("train.exploration_noise"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Every network's parameters, targets and optimiser moments, as bits.
    fn agent_bits(agent: &AnyAgent) -> Vec<u32> {
        let s = agent.snapshot();
        let bytes = postcard::to_allocvec(&s).unwrap();
        bytes.iter().map(|&b| b as u32).collect()
    }

    /// Trains `cfg` to the end; if `stop_at` is given, the run is dropped there (as a kill
    /// would leave it, with only its last checkpoint on disk) and resumed from that checkpoint.
    fn train_through(cfg: &RunConfig, mut stop_at: Option<usize>) -> (AnyAgent, usize) {
        let n = obs_dim(&cfg.world);
        let world = NavWorld::new(cfg.world.clone()).unwrap();
        let mut t = Trainer::new(
            cfg.train,
            AnyAgent::new(cfg, n),
            world.clone(),
            None,
            LoopState::default(),
        );
        // one directory per call: tests that train side by side must not share a checkpoint
        static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("itd3-resume-{}-{call}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("checkpoint.bin");
        let mut mid_episode = 0;
        while !t.finished() {
            if t.step().is_some() {
                // a checkpoint after every metrics row, as `train` writes them
                let ck = Checkpoint {
                    config: cfg.clone(),
                    agent: t.agent.snapshot(),
                    state: t.checkpoint_state(),
                    experience: t.experience(),
                    finalists: Finalists::default(),
                };
                write_checkpoint(&path, &ck).unwrap();
            }
            if Some(t.state.step) == stop_at {
                stop_at = None;
                // killed between checkpoints: whatever it did since the last one is lost
                let back = read_checkpoint(&path).unwrap();
                let mut agent = AnyAgent::new(cfg, n);
                agent.restore(back.agent).unwrap();
                let kept_actions = matches!(back.experience, Experience::Actions(_));
                assert_eq!(
                    kept_actions,
                    cfg.train.replay_capacity >= cfg.train.total_steps,
                    "a checkpoint keeps the actions until the buffer wraps"
                );
                t = Trainer::resume(cfg.train, agent, world.clone(), back.experience, back.state)
                    .unwrap();
                mid_episode = t.env.steps();
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
        (t.agent, mid_episode)
    }

    #[test]
    fn a_run_killed_mid_episode_and_resumed_ends_with_the_same_weights_bit_for_bit() {
        // n-step returns: the checkpoint must carry the episode's pending steps too; a buffer
        // of 500 has wrapped by step 800, so that checkpoint keeps the buffer, not the actions
        // a learned memory: its network, the acting policy's state mid-episode and the
        // episode steps the replay draws its windows by must resume too
        for (algo, threads, n_step, capacity, memory) in [
            (Algo::Itd3, 2, 1, 1_000_000, 0),
            (Algo::Itd3, 1, 8, 1_000_000, 0),
            (Algo::Td3, 1, 1, 500, 0),
            (Algo::Td3, 1, 5, 500, 0),
            (Algo::Itd3, 2, 8, 1_000_000, 4),
            (Algo::Td3, 1, 5, 500, 4),
        ] {
            let mut cfg = tiny_config_for_tests();
            cfg.algo = algo;
            cfg.threads = threads;
            cfg.train.n_step = n_step;
            cfg.train.replay_capacity = capacity;
            cfg.agent.td3.recurrent_units = memory;
            cfg.agent.td3.recurrent_burn_in = 6;
            cfg.agent.td3.recurrent_block = 4;
            cfg.world = WorldConfig::generated(); // procedural rooms must replay too
            cfg.world.sensor.noise_std = 0.02; // the noise stream must resume too
            let (straight, _) = train_through(&cfg, None);
            // killed at step 950: the last checkpoint (step 800) was taken mid-episode
            let (resumed, mid_episode) = train_through(&cfg, Some(950));
            assert!(mid_episode > 0, "the checkpoint was taken between episodes");
            assert_eq!(
                agent_bits(&straight),
                agent_bits(&resumed),
                "{algo:?} on {threads} threads, n-step {n_step}, buffer {capacity}, memory {memory}"
            );
        }
    }

    /// An ablation is ITD3 with one hyper-parameter changed and nothing else: the algorithm's
    /// name is a label, so a run of `itd3` with that value is the ablation's run, bit for bit
    /// (the README's final comparison counts the β = 0 runs as `itd3-no-intrinsic`'s).
    #[test]
    fn an_ablation_is_itd3_with_one_hyper_parameter_changed() {
        type Edit = fn(&mut Itd3Config);
        let cases: [(Algo, Edit); 3] = [
            (Algo::Itd3NoIntrinsic, |a| a.beta = 0.0),
            (Algo::Itd3NoMmd, |a| a.lambda = 0.0),
            (Algo::Itd3RunningMax, |a| a.intrinsic_max_decay = 1.0),
        ];
        for (ablation, edit) in cases {
            let mut edited =
                RunConfig::new(Algo::Itd3, PresetName::Compact, WorldConfig::default());
            edit(&mut edited.agent);
            edited.algo = ablation;
            assert_eq!(
                edited,
                RunConfig::new(ablation, PresetName::Compact, WorldConfig::default()),
                "{ablation:?}"
            );
        }
        let mut labelled = tiny_config_for_tests();
        labelled.algo = Algo::Itd3NoIntrinsic;
        labelled.agent.beta = 0.0;
        let mut plain = labelled.clone();
        plain.algo = Algo::Itd3;
        let (a, _) = train_through(&labelled, None);
        let (b, _) = train_through(&plain, None);
        assert_eq!(agent_bits(&a), agent_bits(&b));
    }

    #[test]
    fn configs_with_and_without_generators_round_trip_through_checkpoint_bytes() {
        // postcard is not self-describing: an Option skipped when None would shift every later
        // field, so each optional section must always be written
        let mut a = RunConfig::new(Algo::Itd3, PresetName::Compact, WorldConfig::generated());
        a.train_generator = None;
        let b = RunConfig::new(Algo::Td3, PresetName::Compact, WorldConfig::default());
        for cfg in [a, b] {
            let bytes = postcard::to_allocvec(&cfg).unwrap();
            let back: RunConfig = postcard::from_bytes(&bytes).unwrap();
            assert_eq!(back, cfg);
            let text = toml::to_string(&cfg).unwrap();
            assert_eq!(toml::from_str::<RunConfig>(&text).unwrap(), cfg);
        }
    }

    #[test]
    fn a_checkpoint_round_trip_resumes_where_the_run_stopped() {
        let cfg = tiny_config_for_tests();
        let world = NavWorld::new(cfg.world.clone()).unwrap();
        let n = obs_dim(&cfg.world);
        let mut t = Trainer::new(
            cfg.train,
            AnyAgent::new(&cfg, n),
            world.clone(),
            None,
            LoopState::default(),
        );
        let mut finalists = Finalists::default();
        let obs_spec = cfg.world.obs_spec();
        while t.state.step < 700 {
            if let Some(row) = t.step() {
                let weights = || t.agent.deployed_weight_file(&obs_spec);
                finalists.offer(2, row.step, row.eval, weights).unwrap();
            }
        }
        assert_eq!(
            finalists.0.len(),
            1,
            "an evaluation happened before step 700"
        );
        let ck = Checkpoint {
            config: cfg.clone(),
            agent: t.agent.snapshot(),
            state: t.checkpoint_state(),
            experience: t.experience(),
            finalists: finalists.clone(),
        };
        assert!(
            matches!(ck.experience, Experience::Actions(_)),
            "an unwrapped buffer is kept as actions"
        );
        let dir = std::env::temp_dir().join(format!("itd3-ck-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("checkpoint.bin");
        write_checkpoint(&path, &ck).unwrap();
        assert!(
            !path.with_extension("tmp").exists(),
            "the temporary file was renamed"
        );
        let back = read_checkpoint(&path).unwrap();
        assert_eq!(back.config, cfg);
        assert_eq!(back.finalists, finalists);
        let mut agent = AnyAgent::new(&cfg, n);
        agent.restore(back.agent).unwrap();
        let obs = vec![0.3; n];
        let (mut a1, mut a2) = ([0.0f32; 2], [0.0f32; 2]);
        t.agent.act(&obs, &mut a1);
        agent.act(&obs, &mut a2);
        assert_eq!(a1, a2, "restored agent acts identically");
        let before = back.state.metrics.last().unwrap().wall_seconds;
        let mut resumed =
            Trainer::resume(cfg.train, agent, world.clone(), back.experience, back.state).unwrap();
        assert_eq!(resumed.state.step, 700);
        assert_eq!(resumed.replay, t.replay, "the actions rebuilt the buffer");
        assert!(
            resumed.wall_seconds() >= before,
            "a resumed run counts the time trained before the checkpoint"
        );
        assert_eq!(resumed.replay.len(), t.replay.len());
        while !resumed.finished() {
            resumed.step();
        }
        assert_eq!(resumed.state.metrics.len(), 3);
        // actions that do not replay to the run's experience are refused, not trained on
        let Experience::Actions(log) = &ck.experience else {
            unreachable!("asserted above")
        };
        let resume_with = |log: ActionLog| {
            let mut agent = AnyAgent::new(&cfg, n);
            agent.restore(ck.agent.clone()).unwrap();
            let actions = Experience::Actions(log);
            Trainer::resume(cfg.train, agent, world.clone(), actions, ck.state.clone()).err()
        };
        let mut changed = log.clone();
        changed.actions[100] = -changed.actions[100];
        let e = resume_with(changed).expect("a changed action");
        assert!(matches!(e, ResumeError::Diverged { .. }), "{e}");
        let mut short = log.clone();
        short.actions.truncate(10);
        let e = resume_with(short).expect("too few actions");
        assert_eq!(
            e,
            ResumeError::ActionCount {
                actions: 10,
                steps: 700,
                act_dim: 2
            }
        );
        // a damaged checkpoint is refused with a sentence, not a panic
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.truncate(bytes.len() / 2);
        std::fs::write(&path, &bytes).unwrap();
        let e = read_checkpoint(&path)
            .err()
            .expect("truncated checkpoint")
            .to_string();
        assert!(e.contains("not a valid checkpoint"), "{e}");
        // a checkpoint of another architecture is refused
        let mut td3_cfg = cfg.clone();
        td3_cfg.algo = Algo::Td3;
        let mut td3 = AnyAgent::new(&td3_cfg, n);
        assert!(td3.restore(ck.agent).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn checkpoints_of_the_older_layout_and_older_configurations_still_resume() {
        let cfg = tiny_config_for_tests();
        let n = obs_dim(&cfg.world);
        let agent = AnyAgent::new(&cfg, n);
        let replay = ReplayBuffer::new(16, n, 2);
        let ck = |config: RunConfig| Checkpoint {
            config,
            agent: agent.snapshot(),
            state: LoopState::default(),
            experience: Experience::Buffer(replay.clone()),
            finalists: Finalists::default(),
        };
        let dir = std::env::temp_dir().join(format!("itd3-ck-old-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("checkpoint.bin");
        let buffer_of = |ck: Checkpoint| match ck.experience {
            Experience::Buffer(b) => b,
            Experience::Actions(_) => panic!("an older layout holds the buffer"),
        };
        // the layout before the configuration was TOML: the whole checkpoint in postcard
        let v1 = (
            cfg.clone(),
            agent.snapshot(),
            LoopState::default(),
            &replay,
            None::<BestPolicy>,
        );
        std::fs::write(&path, postcard::to_allocvec(&v1).unwrap()).unwrap();
        let back = read_checkpoint(&path).unwrap();
        assert_eq!(back.config, cfg);
        assert_eq!(buffer_of(back), replay);
        // the layout before the actions: TOML configuration, then the buffer itself
        let text = config_toml(&cfg).unwrap();
        let mut v2 = CHECKPOINT_MAGIC_V2.to_vec();
        let v2_body = (
            &text,
            agent.snapshot(),
            LoopState::default(),
            &replay,
            None::<BestPolicy>,
        );
        postcard::to_io(&v2_body, &mut v2).unwrap();
        std::fs::write(&path, &v2).unwrap();
        let back = read_checkpoint(&path).unwrap();
        assert_eq!(back.config, cfg);
        assert_eq!(buffer_of(back), replay);
        // the layout before the finalists: its best evaluation's agent becomes the one
        // finalist, as the weight file that agent deploys
        let validation = EvalReport {
            episodes: 3,
            success_rate: 2.0 / 3.0,
            collision_rate: 1.0 / 3.0,
            timeout_rate: 0.0,
            collision_or_timeout_rate: 1.0 / 3.0,
            mean_steps_to_goal: Some(12.0),
            mean_return: 4.5,
        };
        let best = BestPolicy {
            step: 70,
            validation,
            agent: agent.snapshot(),
        };
        let mut v3 = CHECKPOINT_MAGIC_V3.to_vec();
        let experience = Experience::Buffer(replay.clone());
        let v3_body = (
            &text,
            agent.snapshot(),
            LoopState::default(),
            &experience,
            Some(best),
        );
        postcard::to_io(&v3_body, &mut v3).unwrap();
        std::fs::write(&path, &v3).unwrap();
        let back = read_checkpoint(&path).unwrap();
        let mut deployed = AnyAgent::new(&cfg, n);
        let weights = deployed
            .deployed_weight_file(&cfg.world.obs_spec())
            .unwrap();
        let one = Finalist {
            step: 70,
            validation,
            weights,
        };
        assert_eq!(back.finalists, Finalists(vec![one]));
        assert!(!is_current_checkpoint(&path).unwrap());
        write_checkpoint(&path, &back).unwrap();
        assert!(is_current_checkpoint(&path).unwrap());
        // a checkpoint written before `train.mirror` existed: the field takes its default for
        // older files (off), the run resumes as it was configured
        let mut old = cfg.clone();
        old.train.mirror = false;
        write_checkpoint(&path, &ck(old.clone())).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let body = &bytes[CHECKPOINT_MAGIC.len()..];
        let (text, a, s, r, b): CheckpointBody = postcard::from_bytes(body).unwrap();
        let without: String = text
            .lines()
            .filter(|l| !l.starts_with("mirror ="))
            .map(|l| format!("{l}\n"))
            .collect();
        assert_ne!(without, text, "the configuration had a `mirror` line");
        let mut older = CHECKPOINT_MAGIC.to_vec();
        postcard::to_io(&(without, a, s, r, b), &mut older).unwrap();
        std::fs::write(&path, &older).unwrap();
        assert_eq!(read_checkpoint(&path).unwrap().config, old);
        // a configuration that is not TOML is refused with a sentence
        let mut broken = CHECKPOINT_MAGIC.to_vec();
        let (_, a, s, r, b): CheckpointBody = postcard::from_bytes(body).unwrap();
        postcard::to_io(&("algo = ".to_string(), a, s, r, b), &mut broken).unwrap();
        std::fs::write(&path, &broken).unwrap();
        let e = read_checkpoint(&path).err().expect("broken").to_string();
        assert!(e.contains("its configuration"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

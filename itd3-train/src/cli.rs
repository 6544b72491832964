//! The `itd3-train` command line: its arguments ([`Cli`]) and the commands they run, which
//! train TD3/ITD3 navigation policies on the CPU, evaluate weight files through the embedded
//! runtime, export weight files, compare algorithms, ship weight files and drive
//! hardware-in-the-loop episodes. With no arguments it trains ITD3 (compact preset) on the
//! built-in world.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crate::env::world::{
    GeneratorConfig, MemoryConfig, NavWorld, ProgressMetric, RewardConfig, WorldConfig,
};
use crate::hil::{self, qemu::Qemu, Board, Input, Spread};
use crate::report::compare::{replace_section, results_section, results_table, RunSummary};
use crate::report::failures::{evaluate_failures, FailureReport};
use crate::report::plot::{draw_curves, draw_run, Curve};
use crate::report::render::{draw_episodes, EpisodeTrace};
use crate::report::ship::{evaluate_rooms, test_rooms, ShippedFile};
use crate::rl::agent::Agent;
use crate::rl::eval::{evaluate, EvalReport};
use crate::rl::seeds::EpisodeSet;
use crate::rl::td3::{DEFAULT_RECURRENT_BLOCK, DEFAULT_RECURRENT_BURN_IN};
use crate::rl::train::{Experience, LoopState, MetricsRow, Trainer};
use crate::run::export::weight_file;
use crate::run::finalists::Finalists;
use crate::run::{
    calibrated_int8_of, create_run_dir, evaluate_file, export_both, io, obs_dim, read_checkpoint,
    read_config, read_metrics, world_for_weights, write_atomic, write_checkpoint, write_config,
    write_metrics, Algo, AnyAgent, Checkpoint, PresetName, RunConfig, RunDir, RunError,
    RuntimePolicy, DEFAULT_ACTION_SEARCH, DEFAULT_DEAD_END_OFFICES, DEFAULT_EXPLORATION_NOISE,
    DEFAULT_FINALISTS, DEFAULT_FINAL_VALIDATION_EPISODES, DEFAULT_GENERATED_SHARE, DEFAULT_MIRROR,
    DEFAULT_N_STEP, DEFAULT_PROGRESS_METRIC, DEFAULT_VALUE_CLIP_EVERY,
};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use itd3_core::Encoding;
use serde::{Deserialize, Serialize};

/// `println!` that ignores a closed stdout (e.g. piped into `head`) instead of panicking.
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout().lock(), $($arg)*);
    }};
}

/// Validation episodes per evaluation unless a run says otherwise (`--eval-episodes`): with
/// 100 the kept policy was often not the best one (docs/design.md §2).
const DEFAULT_EVAL_EPISODES: usize = 500;

/// Environment steps of a run unless `--steps` says otherwise, for `train` and `compare` alike
/// (so a comparison's runs are the default command's recipe). With mirror images, training on
/// from 350,000 to 500,000, 700,000 and 1,000,000 steps raised success over three seeds
/// (README "Training on to 1,000,000 steps"), at three times the training time of 350,000.
const DEFAULT_STEPS: usize = 1_000_000;

#[derive(Parser)]
#[command(
    name = "itd3-train",
    version,
    about = "Train, evaluate and export ITD3/TD3 mapless-navigation policies."
)]
/// The command line's arguments.
pub struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Train a policy (the default command).
    Train(TrainArgs),
    /// Evaluate a weight file through itd3-embedded, the code that runs on the robot.
    Eval(EvalArgs),
    /// Write a weight file from a run's checkpoint.
    Export(ExportArgs),
    /// Write the calibrated int8 file of a run's f32 weight file (its kept policy, say).
    Quantize(QuantizeArgs),
    /// Train several algorithms over several seeds and compare them.
    Compare(CompareArgs),
    /// Copy a finished run's weight files into weights/ with metadata, and regenerate
    /// weights/README.md from all metadata there.
    Ship(ShipArgs),
    /// Pick a finished run's kept policy again among its snapshots (`train --snapshots`), as
    /// `train` picks it now: its best evaluations validated again on unseen validation
    /// episodes; rewrites its weight files, report and configuration (with the finalists'
    /// settings, so that the run resumes as one trained with them).
    Select(SelectArgs),
    /// Evaluate every snapshot of a run (`train --snapshots`) on one world, as `eval` does, and
    /// write the rates by step to `snapshots-WORLD.csv` in the run directory.
    Sweep(SweepArgs),
    /// Rewrite weight files of an older format version in the current one, in place
    /// (atomically; every value unchanged).
    Upgrade(UpgradeArgs),
    /// Hardware in the loop: drive held-out episodes with every action from the `hil` firmware,
    /// under QEMU (`--qemu`) or on a real board (`--port`); reports what `eval` does, plus
    /// per-step round trips, and fails if any action differs from the host runtime's.
    Hil(HilArgs),
}

#[derive(Args)]
#[command(group(clap::ArgGroup::new("board").required(true).args(["qemu", "port"])))]
struct HilArgs {
    /// Run the firmware on QEMU's emulated Cortex-M4F (mps2-an386).
    #[arg(long)]
    qemu: bool,
    /// Serial port of a real board running the hil firmware (e.g. /dev/ttyACM0).
    #[arg(long)]
    port: Option<String>,
    /// Baud rate of --port.
    #[arg(long, default_value_t = 115_200, value_parser = clap::value_parser!(u32).range(1..))]
    baud: u32,
    /// Firmware for --qemu; the one `cd itd3-firmware && cargo build --release --bin hil`
    /// builds if omitted.
    #[arg(long)]
    firmware: Option<PathBuf>,
    /// The weight file the board must carry (it is refused otherwise); also the host's
    /// reference for the bit-for-bit check.
    #[arg(long, default_value = "weights/itd3-compact-f32.itd3")]
    weights: PathBuf,
    /// World file, or `default` / `generated` for a built-in world; `default` if omitted.
    #[arg(long)]
    world: Option<PathBuf>,
    /// Held-out episodes.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..))]
    episodes: u64,
    /// Evaluation seed (selects the held-out episodes, as for `eval`).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// What the board gets each step: the raw scan (it bins it itself) or the observation.
    #[arg(long, value_enum, default_value = "scan")]
    input: Input,
    /// Milliseconds to wait for each reply before re-synchronising with the board.
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..))]
    timeout_ms: u64,
    /// Re-synchronisations one request may take after a lost or damaged frame before the run
    /// stops with an error (0: the first lost frame stops it).
    #[arg(long, default_value_t = hil::DEFAULT_RESYNCS)]
    resyncs: u32,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct UpgradeArgs {
    /// Weight files to rewrite.
    #[arg(required_unless_present = "run")]
    files: Vec<PathBuf>,
    /// A run directory whose checkpoint.bin to rewrite in the current layout: the run's
    /// actions in place of its replay buffer (about 2 % of the bytes), once replaying them has
    /// given back the buffer and the episode in progress bit for bit.
    #[arg(long)]
    run: Option<PathBuf>,
}

#[derive(Args)]
struct ShipArgs {
    /// Finished run directory (holding config.toml, metrics.csv, report.json, policy.itd3 and
    /// policy-int8.itd3; the checkpoint is not needed).
    #[arg(long, required_unless_present = "refresh")]
    run: Option<PathBuf>,
    /// Base name of the shipped files: NAME-f32.itd3, NAME-int8.itd3 (and their .toml).
    #[arg(long, required_unless_present = "refresh")]
    name: Option<String>,
    /// The command that trained the run, as a user would type it (recorded in the metadata).
    #[arg(long, required_unless_present = "refresh")]
    command: Option<String>,
    /// Instead of shipping a run, re-evaluate every file already in the weights directory
    /// (after a change to the worlds) and rewrite its metadata and the README.
    #[arg(long, conflicts_with_all = ["run", "name", "command"])]
    refresh: bool,
    /// Also ship the int8 file.
    #[arg(long)]
    int8: bool,
    /// World file the run trained on, or `default` / `generated`; `default` if omitted.
    #[arg(long)]
    world: Option<PathBuf>,
    /// Held-out test episodes for the recorded figures.
    #[arg(long, default_value_t = 1000, value_parser = count)]
    episodes: usize,
    /// The weights directory.
    #[arg(long, default_value = "weights")]
    dir: PathBuf,
}

#[derive(Args, Clone)]
struct TrainArgs {
    /// Algorithm: td3, itd3, or an ITD3 ablation: itd3-no-intrinsic, itd3-no-mmd,
    /// itd3-running-max (the paper's intrinsic normaliser read literally).
    #[arg(long, value_enum, default_value = "itd3")]
    algo: Algo,
    /// Network widths: compact (hidden 128, latent 64) or paper (256/256).
    #[arg(long, value_enum, default_value = "compact")]
    preset: PresetName,
    /// Hidden width of every hidden layer, instead of the preset's (`agent.td3.hidden`).
    #[arg(long, value_parser = count)]
    hidden: Option<usize>,
    /// Latent width of ITD3's encoder, instead of the preset's (`agent.latent`; TD3 has none).
    #[arg(long, value_parser = count)]
    latent: Option<usize>,
    /// World file (TOML or JSON), or `default` / `generated` for a built-in world; `default`
    /// if omitted.
    #[arg(long)]
    world: Option<PathBuf>,
    /// Environment steps to train for (the default command's run took an hour with two other
    /// runs beside it on 2 cores; the README gives its times).
    #[arg(long, default_value_t = DEFAULT_STEPS, value_parser = count)]
    steps: usize,
    /// Run seed (weights, exploration, training episodes).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Threads for the updates; by default the preset's (`PresetName::default_threads`: 1
    /// for TD3 compact, whose products are too small to split, 2 otherwise). A run is bit for
    /// bit reproducible for a given thread count.
    #[arg(long, value_parser = count)]
    threads: Option<usize>,
    /// Steps between validation evaluations, metrics rows and checkpoints.
    #[arg(long, default_value_t = 10_000, value_parser = count)]
    eval_every: usize,
    /// Validation episodes per evaluation during training (the best evaluation picks the
    /// exported policy; validation episodes are never test episodes).
    #[arg(long, default_value_t = DEFAULT_EVAL_EPISODES, value_parser = count)]
    eval_episodes: usize,
    /// Held-out episodes of the final evaluation.
    #[arg(long, default_value_t = 1000, value_parser = count)]
    final_episodes: usize,
    /// Share of training episodes in procedural rooms (0: the world's own room only, as in the
    /// paper).
    #[arg(long, default_value_t = DEFAULT_GENERATED_SHARE)]
    generated_share: f32,
    /// Draw dead-end offices among the procedural rooms too (ours): offices off a corridor,
    /// each a dead end with one doorway, a fifth kind of room as often as each of the others.
    #[arg(long, default_value_t = DEFAULT_DEAD_END_OFFICES, action = clap::ArgAction::Set)]
    dead_end_offices: bool,
    /// Share of training and validation episodes whose goal is drawn the way round: its free
    /// path at least 1.3 times the straight line (a curriculum, ours; 0: goals as they fall).
    #[arg(long, default_value_t = 0.0)]
    detour_share: f32,
    /// Share of training and validation episodes in rooms of dead-end offices that start in
    /// one office with the goal in the office next door (a curriculum, ours; 0: starts and
    /// goals as they fall).
    #[arg(long, default_value_t = 0.0)]
    neighbour_share: f32,
    /// How the progress reward measures the goal distance during training: `geodesic` (the
    /// shortest free path, ours) or `straight` (the straight line, the paper's reading).
    #[arg(long, value_enum, default_value_t = DEFAULT_PROGRESS_METRIC)]
    progress_metric: ProgressMetric,
    /// Updates between refreshes of the range the TD target's bootstrapped value is clipped
    /// to (TD7's value clipping, an option of ours against a critic feeding its own
    /// extrapolation back into its targets; TD7 uses 250); 0: no clipping, as in the paper.
    #[arg(long, default_value_t = DEFAULT_VALUE_CLIP_EVERY)]
    value_clip_every: usize,
    /// Standard deviation of the Gaussian exploration noise added to the policy's actions
    /// during training (0.1 as in TD3 and the paper; the README measures 0.2).
    #[arg(long, default_value_t = DEFAULT_EXPLORATION_NOISE)]
    exploration_noise: f32,
    /// Rate of the policy average (ours): every actor update, an average of the policy's
    /// parameters moves towards them by this fraction, and validation and the exported weight
    /// file use the average (exploration and learning the online parameters); 0: none, the
    /// paper's deployed actor.
    #[arg(long, default_value_t = 0.0)]
    policy_average: f32,
    /// Candidate actions of the action search (ours): every actor update compares each
    /// sampled state's π(s) by min(Q₁, Q₂) with this many others (half around it, half
    /// uniform) and pulls the actor towards the best where it wins; 0: none, the paper's actor
    /// loss.
    #[arg(long, default_value_t = DEFAULT_ACTION_SEARCH)]
    action_search: usize,
    /// Give the critics, never the actor, privileged features of the training world: the
    /// free-path distance to the goal and its direction (an asymmetric actor-critic, ours;
    /// the policy and its weight file are unchanged).
    #[arg(long)]
    privileged_critic: bool,
    /// Steps per stored transition: n-step returns (ours), the discounted sum of `n` rewards
    /// and a target that bootstraps `n` steps on; 1 is the paper's one-step target.
    #[arg(long, default_value_t = DEFAULT_N_STEP, value_parser = n_step)]
    n_step: usize,
    /// Learn from each sampled transition's mirror image too (ours): half of every batch is
    /// reflected left for right (the scan's bins, the goal's side, every turn), as if it had
    /// happened in the mirrored room; `--mirror false` is the paper's sampling.
    #[arg(long, default_value_t = DEFAULT_MIRROR, action = clap::ArgAction::Set)]
    mirror: bool,
    /// Weight of a floor under the latent's spread (ours, ITD3; docs/design.md §4): VICReg's
    /// variance term in the encoder loss, so that the latent cannot collapse to one point,
    /// which the paper's loss allows; 0 is the paper's encoder loss. By default 1 for the ITD3
    /// algorithms (`DEFAULT_LATENT_VARIANCE_WEIGHT`); TD3 has no latent.
    #[arg(long)]
    latent_variance_weight: Option<f32>,
    /// Updates over which the curiosity bonus's weight β anneals linearly to 0 (ours, ITD3;
    /// docs/design.md §4); 0 keeps β constant, the paper's bonus.
    #[arg(long, default_value_t = 0)]
    beta_anneal: u64,
    /// Best evaluations validated again when the run ends, to pick the policy it keeps (ours,
    /// docs/design.md §2): the best of them on `--final-validation-episodes` unseen
    /// validation episodes is kept; 1 keeps the best evaluation.
    #[arg(long, default_value_t = DEFAULT_FINALISTS, value_parser = finalists)]
    finalists: usize,
    /// Validation episodes of the finalists' second validation.
    #[arg(long, default_value_t = DEFAULT_FINAL_VALIDATION_EPISODES, value_parser = count)]
    final_validation_episodes: usize,
    /// Steps before a training or validation episode is cut short, an option of ours (a long
    /// way round gets finished in training; the README measures 1,000); test episodes keep the
    /// world's own `episode.max_steps`. 0, the default, keeps the world's limit for training
    /// too, as the paper's protocol does.
    #[arg(long, default_value_t = 0, value_parser = episode_steps)]
    training_episode_steps: usize,
    /// Give the observation traces of the recent past, an option of ours (docs/design.md §1):
    /// moving averages of the linear and angular action and the goal distance's fall below its
    /// average (decay 0.98, 2.5 m; `[world.sensor.memory]` in `config.toml` sets others). The
    /// weight file carries it, and a robot's controller computes it as the trainer does.
    #[arg(long)]
    memory: bool,
    /// State features of a learned memory (ours; docs/design.md §3): a GRU cell reads every
    /// observation of the episode, and the actor and critics read its state beside the
    /// observation; the actor's loss trains it through time on windows of the episode. 0:
    /// none, the paper's memoryless actor.
    #[arg(long, default_value_t = 0)]
    recurrent_units: usize,
    /// Steps of the episode before a block of sampled rows that the memory's window starts
    /// with (how far back training sees).
    #[arg(long, default_value_t = DEFAULT_RECURRENT_BURN_IN)]
    recurrent_burn_in: usize,
    /// Consecutive rows of one episode that share a window of the memory, at most.
    #[arg(long, default_value_t = DEFAULT_RECURRENT_BLOCK)]
    recurrent_block: usize,
    /// Run directory (default: runs/<algo>-<preset>-seed<seed>, numbered -2, -3, … if taken);
    /// an existing run directory is never overwritten.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write the policy of every evaluation, `policies/step-NNNNNNN.itd3` (f32), to
    /// study or pick checkpoints yourself (the kept one is `policy.itd3`); applies with
    /// --resume and --config too.
    #[arg(long)]
    snapshots: bool,
    /// Continue the run in this directory from its checkpoint (other flags but --snapshots and
    /// --quiet are ignored).
    #[arg(long, conflicts_with = "config")]
    resume: Option<PathBuf>,
    /// With --resume: first raise the run's total steps to this many (a finished run then
    /// trains on; its config.toml is rewritten to say so).
    #[arg(long, requires = "resume")]
    extend_to: Option<usize>,
    /// Train the run this configuration file describes (a run directory's config.toml, to
    /// rerun it exactly or with edited hyper-parameters); only --out, --snapshots and --quiet
    /// still apply.
    #[arg(long)]
    config: Option<PathBuf>,
    /// No progress bar (for logs).
    #[arg(long)]
    quiet: bool,
}

impl Default for TrainArgs {
    fn default() -> Self {
        let Cli {
            command: Some(Command::Train(a)),
        } = Cli::parse_from(["itd3-train", "train"])
        else {
            unreachable!("clap parses the default train command")
        };
        a
    }
}

#[derive(Args)]
struct EvalArgs {
    /// Weight file to evaluate.
    #[arg(long)]
    weights: PathBuf,
    /// World file, or `default` / `generated` for a built-in world, or `all` for the default
    /// world, the generated test set and every example world in `itd3-train/worlds/`;
    /// `default` if omitted.
    #[arg(long)]
    world: Option<PathBuf>,
    #[command(flatten)]
    held_out: HeldOutArgs,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Also write a picture of each failed episode, a table of their causes (`causes.csv`)
    /// and the outcomes by detour, free path over straight line (`detours.csv`), and a row per
    /// episode with its start, goal, end and outcome (`episodes.csv`), into this directory
    /// (with `--world all`, one subdirectory per world).
    #[arg(long)]
    failures: Option<PathBuf>,
    /// With --failures: draw at most this many episodes.
    #[arg(long, default_value_t = 200, requires = "failures")]
    pictures: usize,
    /// Also measure how much an ITD3 file's latent varies from state to state over the first
    /// 20 episodes: the share of its energy that is variance across states (0: the latent has
    /// collapsed to one point; docs/design.md §4).
    #[arg(long)]
    latent: bool,
}

#[derive(Args)]
struct SelectArgs {
    /// Finished run directory trained with `--snapshots`.
    #[arg(long)]
    run: PathBuf,
    /// Best evaluations to validate again (as `train --finalists`).
    #[arg(long, default_value_t = 5, value_parser = finalists)]
    finalists: usize,
    /// Validation episodes of their second validation.
    #[arg(long, default_value_t = DEFAULT_FINAL_VALIDATION_EPISODES, value_parser = count)]
    final_validation_episodes: usize,
}

/// The held-out test episodes `eval` and `sweep` run a policy on.
#[derive(Args)]
struct HeldOutArgs {
    /// Held-out episodes (per weight file).
    #[arg(long, default_value_t = 1000, value_parser = count)]
    episodes: usize,
    /// Evaluation seed (selects the held-out episodes).
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(Args)]
struct SweepArgs {
    /// Run directory trained with `--snapshots` (finished or not: its `metrics.csv` lists the
    /// snapshots).
    #[arg(long)]
    run: PathBuf,
    /// World file, or `default` / `generated` for a built-in world; `default` if omitted.
    #[arg(long)]
    world: Option<PathBuf>,
    #[command(flatten)]
    held_out: HeldOutArgs,
    /// Also measure each ITD3 snapshot's latent spread, as `eval --latent` does.
    #[arg(long)]
    latent: bool,
}

#[derive(Args)]
struct QuantizeArgs {
    /// The f32 weight file (`policy.itd3` of a run directory, say).
    #[arg(long)]
    weights: PathBuf,
    /// Run directory whose `config.toml` gives the training world and validation episodes
    /// the rounding is calibrated on (`docs/design.md` §5).
    #[arg(long)]
    run: PathBuf,
    /// Output int8 weight file.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args)]
struct ExportArgs {
    /// Run directory holding checkpoint.bin.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Write int8 weights with per-row scales instead of f32, their rounding calibrated on the
    /// run's validation episodes (`docs/design.md` §5).
    #[arg(long)]
    int8: bool,
    /// Output weight file.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args)]
struct CompareArgs {
    /// Algorithms to compare.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "td3,itd3")]
    algos: Vec<Algo>,
    /// Seeds per algorithm (0, 1, …).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..))]
    seeds: u64,
    /// Network widths.
    #[arg(long, value_enum, default_value = "compact")]
    preset: PresetName,
    /// World file, or `default` / `generated` for a built-in world; `default` if omitted.
    #[arg(long)]
    world: Option<PathBuf>,
    /// Environment steps per run (as `train`'s default).
    #[arg(long, default_value_t = DEFAULT_STEPS, value_parser = count)]
    steps: usize,
    /// Held-out episodes of each final evaluation.
    #[arg(long, default_value_t = 1000, value_parser = count)]
    final_episodes: usize,
    /// Validation episodes per evaluation during training (as `train --eval-episodes`).
    #[arg(long, default_value_t = DEFAULT_EVAL_EPISODES, value_parser = count)]
    eval_episodes: usize,
    /// Threads per run; by default the preset's (as `train --threads`).
    #[arg(long, value_parser = count)]
    threads: Option<usize>,
    /// Hidden width of every run, instead of the preset's (as `train --hidden`).
    #[arg(long, value_parser = count)]
    hidden: Option<usize>,
    /// Latent width of every ITD3 run, instead of the preset's (as `train --latent`).
    #[arg(long, value_parser = count)]
    latent: Option<usize>,
    /// Output directory (one run directory per algorithm and seed, plus the comparison).
    #[arg(long, default_value = "runs/compare")]
    out: PathBuf,
    /// Share of training episodes in procedural rooms (0: the world's own room only).
    #[arg(long, default_value_t = DEFAULT_GENERATED_SHARE)]
    generated_share: f32,
    /// Draw dead-end offices among every run's procedural rooms (as `train
    /// --dead-end-offices`).
    #[arg(long, default_value_t = DEFAULT_DEAD_END_OFFICES, action = clap::ArgAction::Set)]
    dead_end_offices: bool,
    /// Share of training and validation episodes whose goal is drawn the way round: its free
    /// path at least 1.3 times the straight line (a curriculum, ours; 0: goals as they fall).
    #[arg(long, default_value_t = 0.0)]
    detour_share: f32,
    /// Share of training and validation episodes in rooms of dead-end offices that start in
    /// one office with the goal in the office next door (a curriculum, ours; 0: starts and
    /// goals as they fall).
    #[arg(long, default_value_t = 0.0)]
    neighbour_share: f32,
    /// How the progress reward measures the goal distance during training: `geodesic` (the
    /// shortest free path, ours) or `straight` (the straight line, the paper's reading).
    #[arg(long, value_enum, default_value_t = DEFAULT_PROGRESS_METRIC)]
    progress_metric: ProgressMetric,
    /// Updates between refreshes of the range the TD target's bootstrapped value is clipped
    /// to (TD7's value clipping, an option of ours against a critic feeding its own
    /// extrapolation back into its targets; TD7 uses 250); 0: no clipping, as in the paper.
    #[arg(long, default_value_t = DEFAULT_VALUE_CLIP_EVERY)]
    value_clip_every: usize,
    /// Standard deviation of the Gaussian exploration noise added to the policy's actions
    /// during training (0.1 as in TD3 and the paper; the README measures 0.2).
    #[arg(long, default_value_t = DEFAULT_EXPLORATION_NOISE)]
    exploration_noise: f32,
    /// Rate of the policy average (ours): every actor update, an average of the policy's
    /// parameters moves towards them by this fraction, and validation and the exported weight
    /// file use the average (exploration and learning the online parameters); 0: none, the
    /// paper's deployed actor.
    #[arg(long, default_value_t = 0.0)]
    policy_average: f32,
    /// Candidate actions of the action search (ours): every actor update compares each
    /// sampled state's π(s) by min(Q₁, Q₂) with this many others (half around it, half
    /// uniform) and pulls the actor towards the best where it wins; 0: none, the paper's actor
    /// loss.
    #[arg(long, default_value_t = DEFAULT_ACTION_SEARCH)]
    action_search: usize,
    /// Train every run with a privileged critic (as `train --privileged-critic`).
    #[arg(long)]
    privileged_critic: bool,
    /// Steps per stored transition (as `train --n-step`; 1 for the runs trained before 8 was
    /// the default).
    #[arg(long, default_value_t = DEFAULT_N_STEP, value_parser = n_step)]
    n_step: usize,
    /// Learn from mirror images in every run (as `train --mirror`; false for the runs trained
    /// before it was the default).
    #[arg(long, default_value_t = DEFAULT_MIRROR, action = clap::ArgAction::Set)]
    mirror: bool,
    /// Weight of the latent's variance floor in every ITD3 run (as `train
    /// --latent-variance-weight`; 0 for the runs trained before 1 was the default).
    #[arg(long)]
    latent_variance_weight: Option<f32>,
    /// Updates over which β anneals to 0 in every ITD3 run (as `train --beta-anneal`).
    #[arg(long, default_value_t = 0)]
    beta_anneal: u64,
    /// Finalists of every run (as `train --finalists`).
    #[arg(long, default_value_t = DEFAULT_FINALISTS, value_parser = finalists)]
    finalists: usize,
    /// Training and validation episode length of every run (as `train
    /// --training-episode-steps`; 0, the default, is the world's own).
    #[arg(long, default_value_t = 0, value_parser = episode_steps)]
    training_episode_steps: usize,
    /// Train every run with the observation's traces (as `train --memory`).
    #[arg(long)]
    memory: bool,
    /// A learned memory of this many state features in every run (as `train
    /// --recurrent-units`).
    #[arg(long, default_value_t = 0)]
    recurrent_units: usize,
    /// The memory's burn-in in every run (as `train --recurrent-burn-in`).
    #[arg(long, default_value_t = DEFAULT_RECURRENT_BURN_IN)]
    recurrent_burn_in: usize,
    /// The memory's block in every run (as `train --recurrent-block`).
    #[arg(long, default_value_t = DEFAULT_RECURRENT_BLOCK)]
    recurrent_block: usize,
    /// Name of the README section to write (default: WORLD-PRESET, with `-share<S>` for a
    /// non-default training mix).
    #[arg(long, requires = "readme")]
    section: Option<String>,
    /// Runs trained at the same time (each on --threads threads).
    #[arg(long, default_value_t = 1, value_parser = count)]
    jobs: usize,
    /// Also write the results into this README, between the markers
    /// `<!-- results:WORLD-PRESET:begin -->` and `…:end -->` (appended if missing), with the
    /// plot copied to docs/results/ beside it.
    #[arg(long)]
    readme: Option<PathBuf>,
}

/// The JSON `eval --world all --json` prints for each world.
#[derive(Serialize)]
struct WorldEvalJson {
    world: String,
    #[serde(flatten)]
    eval: EvalJson,
}

/// The JSON `eval --json` prints.
#[derive(Serialize)]
struct EvalJson {
    success_rate: f64,
    collision_rate: f64,
    timeout_rate: f64,
    mean_steps_to_goal: Option<f64>,
    episodes: usize,
}

/// `report.json` of a run.
#[derive(Serialize)]
struct Report {
    algo: &'static str,
    preset: PresetName,
    seed: u64,
    steps: usize,
    /// Step of the exported policy: the evaluation with the best validation result.
    kept_step: usize,
    wall_seconds: f64,
    world: String,
    /// Final evaluation of the f32 weight file through itd3-embedded.
    f32: EvalReport,
    /// The same for the int8 file.
    int8: EvalReport,
}

/// What `ship` reads of a finished run's `report.json`.
#[derive(Deserialize)]
struct Finished {
    steps: usize,
    kept_step: usize,
}

/// The steps and kept step of a finished run (its `report.json`, written last): a run
/// directory without one has not finished, and is refused.
fn read_finished(run: &RunDir) -> Result<Finished, RunError> {
    let path = run.report();
    let text = std::fs::read_to_string(&path).map_err(|source| RunError::Io {
        what: "cannot read (has the run finished?)",
        path: path.display().to_string(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| RunError::Format {
        what: "run report",
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

/// A count of at least one, for clap: `--steps 0` and friends are refused with a message.
fn count(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(e.to_string()),
    }
}

/// A training episode length: 0 (the world's own) or `1..=MAX_TRAINING_EPISODE_STEPS`.
fn episode_steps(s: &str) -> Result<usize, String> {
    match s.parse::<usize>().map_err(|e| e.to_string())? {
        n if n <= crate::run::MAX_TRAINING_EPISODE_STEPS => Ok(n),
        n => Err(format!(
            "must be at most {}, got {n}",
            crate::run::MAX_TRAINING_EPISODE_STEPS
        )),
    }
}

/// A count of at most `max`: `1..=max`.
fn count_at_most(s: &str, max: usize) -> Result<usize, String> {
    match count(s)? {
        n if n <= max => Ok(n),
        n => Err(format!("must be at most {max}, got {n}")),
    }
}

/// A number of finalists: `1..=MAX_FINALISTS`.
fn finalists(s: &str) -> Result<usize, String> {
    count_at_most(s, crate::run::MAX_FINALISTS)
}

/// An n-step horizon: `1..=MAX_N_STEP`.
fn n_step(s: &str) -> Result<usize, String> {
    count_at_most(s, crate::run::MAX_N_STEP)
}

/// A world file, or a built-in world by name (`default`, `generated`); the default world if
/// none is given.
fn load_world(path: &Option<PathBuf>) -> Result<WorldConfig, RunError> {
    Ok(match path {
        None => WorldConfig::default(),
        Some(p) => WorldConfig::from_name_or_path(p)?,
    })
}

/// `world` with its scan binned as the weight file's policy reads it, saying so on stderr when
/// that differs from the world file's own `sensor.beams` or `sensor.max_range`.
fn binned_for(world: &WorldConfig, weights: &[u8]) -> Result<WorldConfig, RunError> {
    let (binned, adapted) = world_for_weights(world, weights)?;
    if let Some(own) = adapted.beams {
        eprintln!(
            "note: world `{}` says {own} observation bins; its scan is binned into the weight \
             file's {} (as the robot's runtime bins its scan)",
            world.name, binned.sensor.beams
        );
    }
    if let Some(own) = adapted.max_range {
        eprintln!(
            "note: world `{}` has a {own} m LiDAR; the weight file's policy clips every return \
             to its {} m, so the world is simulated at that",
            world.name, binned.sensor.max_range
        );
    }
    Ok(binned)
}

/// Runs the command `cli` names; errors are printed and give a failing exit code.
pub fn run(cli: Cli) -> ExitCode {
    let result = match cli.command {
        None => train(TrainArgs::default()).map(|_| ()),
        Some(Command::Train(a)) => train(a).map(|_| ()),
        Some(Command::Eval(a)) => eval(a),
        Some(Command::Export(a)) => export(a),
        Some(Command::Quantize(a)) => quantize(a),
        Some(Command::Select(a)) => select(a),
        Some(Command::Sweep(a)) => sweep(a),
        Some(Command::Compare(a)) => compare(a),
        Some(Command::Ship(a)) => ship(a),
        Some(Command::Upgrade(a)) => upgrade(a),
        Some(Command::Hil(a)) => hil(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The preset's name, and the widths where the run sets its own (`--hidden`, `--latent`).
fn widths_label(cfg: &RunConfig) -> String {
    let p = cfg.preset.preset();
    let (hidden, latent) = (cfg.agent.td3.hidden, cfg.agent.latent);
    let latent_differs = cfg.algo != Algo::Td3 && latent != p.latent();
    if hidden == p.hidden() && !latent_differs {
        p.name().to_string()
    } else if cfg.algo == Algo::Td3 {
        format!("{}, hidden {hidden}", p.name())
    } else {
        format!("{}, hidden {hidden}, latent {latent}", p.name())
    }
}

fn percent(x: f64) -> String {
    format!("{:.1} %", 100.0 * x)
}

/// The run configuration `train`'s flags describe (without `--config` or `--resume`).
fn run_config(args: &TrainArgs) -> Result<RunConfig, RunError> {
    let world = load_world(&args.world)?;
    let mut cfg = RunConfig::new(args.algo, args.preset, world);
    cfg.agent.td3.hidden = args.hidden.unwrap_or(cfg.agent.td3.hidden);
    cfg.agent.latent = args.latent.unwrap_or(cfg.agent.latent);
    cfg.threads = args.threads.unwrap_or(cfg.threads);
    cfg.final_eval_episodes = args.final_episodes;
    cfg.train.total_steps = args.steps;
    cfg.train.seed = args.seed;
    cfg.train.eval_every = args.eval_every;
    cfg.train.eval_episodes = args.eval_episodes;
    cfg.world.reward.progress_metric = args.progress_metric;
    cfg.agent.td3.value_clip_every = args.value_clip_every;
    cfg.train.exploration_noise = args.exploration_noise;
    cfg.agent.td3.policy_average = args.policy_average;
    cfg.agent.td3.action_search = args.action_search;
    cfg.agent.td3.privileged_critic = args.privileged_critic;
    cfg.agent.td3.recurrent_units = args.recurrent_units;
    cfg.agent.td3.recurrent_burn_in = args.recurrent_burn_in;
    cfg.agent.td3.recurrent_block = args.recurrent_block;
    cfg.train.n_step = args.n_step;
    cfg.train.mirror = args.mirror;
    cfg.agent.latent_variance_weight = args
        .latent_variance_weight
        .unwrap_or(cfg.agent.latent_variance_weight);
    cfg.agent.beta_anneal = args.beta_anneal;
    cfg.train.finalists = args.finalists;
    // one finalist is the best evaluation, validated no further
    cfg.train.final_validation_episodes = if args.finalists > 1 {
        args.final_validation_episodes
    } else {
        0
    };
    cfg.training_episode_steps =
        (args.training_episode_steps != 0).then_some(args.training_episode_steps);
    if args.memory {
        cfg.world.sensor.memory = Some(MemoryConfig::TRACES);
    }
    cfg.train_generator =
        (args.generated_share != 0.0 || args.detour_share != 0.0).then_some(GeneratorConfig {
            share: args.generated_share,
            dead_end_offices: args.dead_end_offices,
            detour_share: args.detour_share,
            neighbour_share: args.neighbour_share,
            ..GeneratorConfig::default()
        });
    Ok(cfg)
}

/// Trains (or resumes) a run; returns its directory and final report.
fn train(args: TrainArgs) -> Result<(RunDir, EvalReport), RunError> {
    let (dir, cfg, checkpoint) = match &args.resume {
        Some(d) => {
            let dir = RunDir(d.clone());
            let mut cfg = read_config(&dir.config())?;
            let mut ck = read_checkpoint(&dir.checkpoint())?;
            if ck.config != cfg {
                return Err(RunError::Run(format!(
                    "{} does not match the checkpoint's configuration",
                    dir.config().display()
                )));
            }
            if let Some(total) = args.extend_to {
                if total < ck.state.step {
                    return Err(RunError::Run(format!(
                        "--extend-to {total} is below the {} steps already trained",
                        ck.state.step
                    )));
                }
                cfg.train.total_steps = total;
                ck.config.train.total_steps = total;
                write_config(&dir.config(), &cfg)?;
            }
            (dir, cfg, Some(ck))
        }
        None => {
            let cfg = match &args.config {
                Some(path) => read_config(path)?,
                None => run_config(&args)?,
            };
            // without --out: runs/<algo>-<preset>-seed<seed>, or -2, -3, … if that run exists
            let out = args.out.clone().unwrap_or_else(|| {
                let base = format!(
                    "runs/{}-{}-seed{}",
                    cfg.algo.name(),
                    cfg.preset.preset().name(),
                    cfg.train.seed
                );
                (1..)
                    .map(|k| {
                        if k == 1 {
                            PathBuf::from(&base)
                        } else {
                            PathBuf::from(format!("{base}-{k}"))
                        }
                    })
                    .find(|p| !p.join("config.toml").exists())
                    .unwrap_or_else(|| PathBuf::from(&base))
            });
            cfg.validate()?;
            let dir = create_run_dir(&out)?;
            write_config(&dir.config(), &cfg)?;
            (dir, cfg, None)
        }
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.threads)
        .build()
        .map_err(|e| RunError::Run(format!("cannot start {} threads: {e}", cfg.threads)))?;
    let output = Output {
        quiet: args.quiet,
        snapshots: args.snapshots,
    };
    pool.install(|| run_training(&dir, &cfg, checkpoint, output))
        .map(|report| (dir, report))
}

/// What a training run writes besides its run directory's usual files.
#[derive(Clone, Copy)]
struct Output {
    /// No progress bar; a log line per evaluation instead.
    quiet: bool,
    /// The policy of every evaluation as a weight file (`train --snapshots`).
    snapshots: bool,
}

fn run_training(
    dir: &RunDir,
    cfg: &RunConfig,
    checkpoint: Option<Checkpoint>,
    Output { quiet, snapshots }: Output,
) -> Result<EvalReport, RunError> {
    let (mut trainer, mut finalists) = match checkpoint {
        Some(ck) => resumed_trainer(cfg, ck)?,
        None => {
            let world = NavWorld::new(cfg.training_world())?
                .with_privileged(cfg.agent.td3.privileged_critic);
            let agent = AnyAgent::new(cfg, obs_dim(&cfg.world));
            let t = Trainer::new(cfg.train, agent, world, None, LoopState::default());
            (t, Finalists::default())
        }
    };
    if snapshots {
        let policies = dir.policies();
        std::fs::create_dir_all(&policies).map_err(io("cannot create", &policies))?;
    }
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(cfg.train.total_steps as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} steps  {per_sec}  ETA {eta}  {msg}")
            .expect("valid template"),
    );
    bar.set_position(trainer.state.step as u64);
    out!(
        "training {} ({}) for {} steps on world `{}` → {}",
        cfg.algo.name(),
        widths_label(cfg),
        cfg.train.total_steps,
        cfg.world.name,
        dir.0.display()
    );
    let obs = cfg.world.obs_spec();
    while !trainer.finished() {
        let row = trainer.step();
        if trainer.state.step % 100 == 0 {
            bar.set_position(trainer.state.step as u64);
        }
        if let Some(row) = row {
            bar.set_message(format!(
                "validation success {}",
                percent(row.eval.success_rate)
            ));
            if quiet {
                log_row(dir, &row);
            }
            let snapshot = if snapshots {
                let bytes = trainer.agent.deployed_weight_file(&obs)?;
                crate::run::write_atomic(&dir.snapshot(row.step), &bytes)?;
                Some(bytes)
            } else {
                None
            };
            finalists.offer(cfg.train.finalists, row.step, row.eval, || match snapshot {
                Some(bytes) => Ok(bytes),
                None => trainer.agent.deployed_weight_file(&obs),
            })?;
            write_metrics(&dir.metrics(), &trainer.state.metrics)?;
            let ck = Checkpoint {
                config: cfg.clone(),
                agent: trainer.agent.snapshot(),
                state: trainer.checkpoint_state(),
                experience: trainer.experience(),
                finalists: finalists.clone(),
            };
            write_checkpoint(&dir.checkpoint(), &ck)?;
        }
    }
    bar.finish_and_clear();
    let wall = trainer.wall_seconds();
    let (kept, kept_step) = match pick_finalist(dir, cfg, &finalists)? {
        Some(picked) => picked,
        None => (
            trainer.agent.deployed_weight_file(&obs)?,
            trainer.state.step,
        ),
    };
    finish_run(dir, cfg, &kept, kept_step, &trainer.state.metrics, wall)
}

/// The policy a run keeps among its finalists and its step ([`Finalists::pick`]); writes
/// `finalists.csv` and prints the finalists' second validation when there was one.
fn pick_finalist(
    dir: &RunDir,
    cfg: &RunConfig,
    finalists: &Finalists,
) -> Result<Option<(Vec<u8>, usize)>, RunError> {
    let Some((kept, scores)) = finalists.pick(cfg)? else {
        return Ok(None);
    };
    if !scores.is_empty() {
        let mut csv = String::from(
            "step,validation_success,validation_collision,final_validation_success,final_validation_collision,kept\n",
        );
        out!(
            "finalists, validated again on {} unseen validation episodes:",
            cfg.train.final_validation_episodes
        );
        for s in &scores {
            let (v, f) = (s.validation, s.final_validation);
            csv.push_str(&format!(
                "{},{:.4},{:.4},{:.4},{:.4},{}\n",
                s.step,
                v.success_rate,
                v.collision_rate,
                f.success_rate,
                f.collision_rate,
                s.step == kept.step
            ));
            out!(
                "  step {:>8}: validation {} / {}, then {} / {}{}",
                s.step,
                percent(v.success_rate),
                percent(v.collision_rate),
                percent(f.success_rate),
                percent(f.collision_rate),
                if s.step == kept.step { "  (kept)" } else { "" }
            );
        }
        crate::run::write_atomic(&dir.finalists(), csv.as_bytes())?;
    }
    Ok(Some((kept.weights.clone(), kept.step)))
}

fn log_row(dir: &RunDir, r: &MetricsRow) {
    out!(
        "{}: step {:>8}  validation success {:>6}  collision {:>6}  timeout {:>6}  return {:>8.1}  critic loss {:.3}  Q {:.2}  {:.0} s",
        dir.0.display(),
        r.step,
        percent(r.eval.success_rate),
        percent(r.eval.collision_rate),
        percent(r.eval.timeout_rate),
        r.eval.mean_return,
        r.critic_loss,
        r.q_mean,
        r.wall_seconds
    );
}

/// Exports, evaluates through the runtime, draws and reports.
fn finish_run(
    dir: &RunDir,
    cfg: &RunConfig,
    kept: &[u8],
    kept_step: usize,
    rows: &[MetricsRow],
    wall: f64,
) -> Result<EvalReport, RunError> {
    let obs = cfg.world.obs_spec();
    export_both(kept, cfg, dir)?;
    let n = cfg.final_eval_episodes;
    let read = |e| {
        std::fs::read(dir.weights(e)).map_err(|source| RunError::Io {
            what: "cannot read",
            path: dir.weights(e).display().to_string(),
            source,
        })
    };
    let f32_report = evaluate_file(&read(Encoding::F32)?, &cfg.world, n, 0)?;
    let int8_report = evaluate_file(&read(Encoding::Int8)?, &cfg.world, n, 0)?;
    let mut plots = draw_run(&dir.plots(), rows).unwrap_or_else(|e| {
        eprintln!("warning: plots not drawn: {e}");
        Vec::new()
    });
    // trajectories of six held-out episodes, through the runtime
    let mut env = NavWorld::new(cfg.world.clone())?;
    let bytes = read(Encoding::F32)?;
    let mut policy = crate::run::RuntimePolicy::load(&bytes, &obs)?;
    let mut traces: Vec<EpisodeTrace> = Vec::new();
    evaluate(
        &mut policy,
        &mut env,
        6,
        EpisodeSet::Test(0),
        |k, w, outcome| {
            if traces.len() <= k {
                traces.push(EpisodeTrace::begin(w));
            } else {
                traces[k].record(w);
                traces[k].outcome = outcome;
            }
        },
    );
    let traj = dir.plots().join("trajectories.png");
    match draw_episodes(&traces, &traj) {
        Ok(()) => plots.push(traj),
        Err(e) => eprintln!("warning: {e}"),
    }
    let report = Report {
        algo: cfg.algo.name(),
        preset: cfg.preset,
        seed: cfg.train.seed,
        steps: cfg.train.total_steps,
        kept_step,
        wall_seconds: wall,
        world: cfg.world.name.clone(),
        f32: f32_report,
        int8: int8_report,
    };
    let json = serde_json::to_string_pretty(&report).unwrap_or_default();
    crate::run::write_atomic(&dir.report(), json.as_bytes())?;
    let md = format!(
        "# {} ({}) on `{}`, seed {}\n\n{} steps in {:.0} s of training; the policy kept is the one from step {} (best on the validation episodes).\n\nHeld-out test evaluation over {} episodes, through itd3-embedded:\n\n\
| encoding | success | collision | timeout | collision + timeout | mean steps to goal |\n|---|---:|---:|---:|---:|---:|\n\
| f32 | {} | {} | {} | {} | {} |\n| int8 | {} | {} | {} | {} | {} |\n\nPaper (ROS2/Gazebo, 100 episodes): 93.14 % success, 6.84 % collision incl. timeouts, 12.91 steps.\n",
        report.algo, cfg.preset.preset().name(), report.world, report.seed, report.steps, wall, kept_step, n,
        percent(f32_report.success_rate), percent(f32_report.collision_rate), percent(f32_report.timeout_rate),
        percent(f32_report.collision_or_timeout_rate), steps_str(f32_report.mean_steps_to_goal),
        percent(int8_report.success_rate), percent(int8_report.collision_rate), percent(int8_report.timeout_rate),
        percent(int8_report.collision_or_timeout_rate), steps_str(int8_report.mean_steps_to_goal),
    );
    crate::run::write_atomic(&dir.report_md(), md.as_bytes())?;
    out!("\n{md}");
    out!("run directory: {}", dir.0.display());
    out!(
        "  weights: {} and {}",
        dir.weights(Encoding::F32).display(),
        dir.weights(Encoding::Int8).display()
    );
    out!(
        "  metrics: {}; report: report.json, report.md",
        dir.metrics().display()
    );
    for p in &plots {
        out!("  plot: {}", p.display());
    }
    Ok(f32_report)
}

/// The rates of a report, as `eval` and `hil` print them.
fn rates(r: &EvalReport) -> String {
    format!(
        "success {}, collision {}, timeout {} (collision + timeout {}), mean steps to goal {}",
        percent(r.success_rate),
        percent(r.collision_rate),
        percent(r.timeout_rate),
        percent(r.collision_or_timeout_rate),
        steps_str(r.mean_steps_to_goal)
    )
}

fn steps_str(s: Option<f64>) -> String {
    s.map(|v| format!("{v:.1}")).unwrap_or_else(|| "–".into())
}

/// `eval --failures`: the evaluation with a picture per failed episode and the causes table.
fn evaluate_failures_file(
    bytes: &[u8],
    world: &WorldConfig,
    args: &EvalArgs,
    dir: &Path,
) -> Result<FailureReport, RunError> {
    std::fs::create_dir_all(dir).map_err(|source| RunError::Io {
        what: "cannot create failures directory",
        path: dir.display().to_string(),
        source,
    })?;
    let mut env = NavWorld::new(world.clone())?;
    let mut policy = RuntimePolicy::load(bytes, env.obs_spec())?;
    let set = EpisodeSet::Test(args.held_out.seed);
    evaluate_failures(
        &mut policy,
        &mut env,
        args.held_out.episodes,
        set,
        dir,
        args.pictures,
    )
    .map_err(|e| RunError::Run(e.to_string()))
}

fn eval(args: EvalArgs) -> Result<(), RunError> {
    let all = args.world.as_deref().and_then(|p| p.to_str()) == Some("all");
    let worlds = if all {
        let mut w = vec![WorldConfig::default()];
        w.extend(test_rooms()?);
        w
    } else {
        vec![load_world(&args.world)?]
    };
    let bytes = std::fs::read(&args.weights).map_err(|source| RunError::Io {
        what: "cannot read weight file",
        path: args.weights.display().to_string(),
        source,
    })?;
    let mut results = Vec::with_capacity(worlds.len());
    for world in &worlds {
        let world = &binned_for(world, &bytes)?;
        let r = match &args.failures {
            None => evaluate_file(&bytes, world, args.held_out.episodes, args.held_out.seed)?,
            Some(dir) => {
                let dir = if all {
                    dir.join(&world.name)
                } else {
                    dir.clone()
                };
                let report = evaluate_failures_file(&bytes, world, &args, &dir)?;
                out!("{}", report.table_text().trim_end());
                out!("{}", report.detour_text().trim_end());
                report.eval
            }
        };
        if !args.json {
            out!(
                "{} held-out episodes on `{}`: {}",
                r.episodes,
                world.name,
                rates(&r)
            );
        }
        if args.latent {
            match crate::report::latent::latent_spread(&bytes, world, 20, args.held_out.seed)? {
                Some(s) => out!(
                    "latent on `{}`: {:.2} % of its energy varies across {} states; {} features of {} are flat (std below 0.1)",
                    world.name,
                    100.0 * s.share,
                    s.states,
                    s.flat_features,
                    s.latent
                ),
                None => out!("a TD3 file has no latent"),
            }
        }
        results.push((world.name.clone(), r));
    }
    if args.json {
        let json = if all {
            let rows: Vec<WorldEvalJson> = results
                .iter()
                .map(|(world, r)| WorldEvalJson {
                    world: world.clone(),
                    eval: eval_json(r),
                })
                .collect();
            serde_json::to_string(&rows)
        } else {
            serde_json::to_string(&eval_json(&results[0].1))
        };
        out!("{}", json.unwrap_or_default());
    } else if all {
        out!("\n| world | success | collision | timeout |\n|---|---:|---:|---:|");
        for (world, r) in &results {
            out!(
                "| {world} | {} | {} | {} |",
                percent(r.success_rate),
                percent(r.collision_rate),
                percent(r.timeout_rate)
            );
        }
    }
    Ok(())
}

/// The JSON `hil --json` prints: `eval`'s, plus the board and its timings.
#[derive(Serialize)]
struct HilJson {
    #[serde(flatten)]
    eval: EvalJson,
    hil: HilFigures,
}

#[derive(Serialize)]
struct HilFigures {
    board: &'static str,
    input: Input,
    steps: usize,
    /// Steps whose action (or learned memory's next state) differed from the host runtime's
    /// in any bit.
    action_mismatches: usize,
    /// Features of the learned memory whose state the host kept (0 without one).
    memory_features: usize,
    round_trip_us: Option<Spread>,
    act_cycles: Option<Spread>,
    /// Recoveries from lost or damaged frames.
    resyncs: Vec<hil::Resync>,
}

fn eval_json(r: &EvalReport) -> EvalJson {
    EvalJson {
        success_rate: r.success_rate,
        collision_rate: r.collision_rate,
        timeout_rate: r.timeout_rate,
        mean_steps_to_goal: r.mean_steps_to_goal,
        episodes: r.episodes,
    }
}

/// Set by Ctrl-C during `hil`: the run stops at the next wait and QEMU is stopped.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

fn hil(args: HilArgs) -> Result<(), RunError> {
    let weights = std::fs::read(&args.weights).map_err(|source| RunError::Io {
        what: "cannot read weight file",
        path: args.weights.display().to_string(),
        source,
    })?;
    let world = binned_for(&load_world(&args.world)?, &weights)?;
    let _ = ctrlc::set_handler(|| INTERRUPTED.store(true, Ordering::Relaxed));
    let limits = hil::LinkLimits {
        timeout: Duration::from_millis(args.timeout_ms),
        resyncs: args.resyncs,
    };
    let episodes = args.episodes as usize;
    let (report, board) = if let Some(port) = &args.port {
        let link = hil::open_serial(port, args.baud)?;
        let mut board = Board::connect(link, limits, Some(&INTERRUPTED))?;
        let r = hil::run_episodes(
            &mut board, &weights, &world, episodes, args.seed, args.input,
        )?;
        (r, "serial")
    } else {
        let firmware = args
            .firmware
            .clone()
            .unwrap_or_else(|| PathBuf::from(hil::qemu::DEFAULT_FIRMWARE));
        let (_qemu, link) = Qemu::start(&firmware)?;
        let mut board = Board::connect(link, limits, Some(&INTERRUPTED))?;
        let r = hil::run_episodes(
            &mut board, &weights, &world, episodes, args.seed, args.input,
        )?;
        (r, "qemu mps2-an386 (Cortex-M4F)")
    };
    let r = &report.eval;
    if args.json {
        let j = HilJson {
            eval: eval_json(r),
            hil: HilFigures {
                board,
                input: args.input,
                steps: report.steps,
                action_mismatches: report.mismatches,
                memory_features: report.memory_features,
                round_trip_us: report.round_trip_us,
                act_cycles: report.act_cycles,
                resyncs: report.resyncs.clone(),
            },
        };
        out!("{}", serde_json::to_string(&j).unwrap_or_default());
    } else {
        out!(
            "{} held-out episodes on `{}`, every action from the board ({board}): {}",
            r.episodes,
            world.name,
            rates(r)
        );
        if let Some(t) = report.round_trip_us {
            out!(
                "round trip per step: median {:.0} µs, p99 {:.0} µs, max {:.0} µs over {} steps",
                t.median,
                t.p99,
                t.max,
                report.steps
            );
        }
        if let Some(c) = report.act_cycles {
            out!("cycles per act: median {:.0}, max {:.0}", c.median, c.max);
        }
        let what = match report.memory_features {
            0 => "actions".to_string(),
            n => {
                format!("actions and the learned memory's states ({n} features, kept by the host)")
            }
        };
        out!(
            "{what} bit-identical to the host runtime: {} of {} steps",
            report.steps - report.mismatches,
            report.steps
        );
        for r in &report.resyncs {
            out!(
                "re-synchronised after request {}: {}{}",
                r.seq,
                r.cause,
                if r.held_partial_frame {
                    " (the board held the start of a frame whose end never arrived)"
                } else {
                    ""
                }
            );
        }
    }
    if report.mismatches > 0 {
        return Err(RunError::Run(format!(
            "{} of {} board actions differ from the host runtime's",
            report.mismatches, report.steps
        )));
    }
    Ok(())
}

fn export(args: ExportArgs) -> Result<(), RunError> {
    let dir = RunDir(args.checkpoint.clone());
    let ck = read_checkpoint(&dir.checkpoint())?;
    let mut agent = AnyAgent::new(&ck.config, obs_dim(&ck.config.world));
    agent.restore(ck.agent).map_err(RunError::Run)?;
    agent.swap_deployed();
    let f32_file = weight_file(&agent, &ck.config.world.obs_spec(), Encoding::F32)
        .map_err(|e| RunError::Weights(e.to_string()))?;
    let (enc, bytes) = if args.int8 {
        (Encoding::Int8, calibrated_int8_of(&f32_file, &ck.config)?)
    } else {
        (Encoding::F32, f32_file)
    };
    crate::run::write_atomic(&args.out, &bytes)?;
    out!(
        "wrote {} ({} bytes, {:?})",
        args.out.display(),
        bytes.len(),
        enc
    );
    Ok(())
}

fn quantize(args: QuantizeArgs) -> Result<(), RunError> {
    let cfg = read_config(&RunDir(args.run.clone()).config())?;
    let f32_file = std::fs::read(&args.weights).map_err(io("cannot read", &args.weights))?;
    let bytes = calibrated_int8_of(&f32_file, &cfg)?;
    crate::run::write_atomic(&args.out, &bytes)?;
    out!("wrote {} ({} bytes, Int8)", args.out.display(), bytes.len());
    Ok(())
}

fn sweep(args: SweepArgs) -> Result<(), RunError> {
    let dir = RunDir(args.run.clone());
    let world = load_world(&args.world)?;
    let metrics = read_metrics(&dir.metrics())?;
    let mut csv = String::from("step,episodes,success,collision,timeout,latent_share\n");
    for (i, row) in metrics.iter().enumerate() {
        let path = dir.snapshot(row.step);
        let bytes = std::fs::read(&path).map_err(|source| RunError::Io {
            what: "cannot read the snapshot (was the run trained with --snapshots?)",
            path: path.display().to_string(),
            source,
        })?;
        // every snapshot of a run bins its scan alike: say how once
        let world = if i == 0 {
            binned_for(&world, &bytes)?
        } else {
            world_for_weights(&world, &bytes)?.0
        };
        let r = evaluate_file(&bytes, &world, args.held_out.episodes, args.held_out.seed)?;
        let share = if args.latent {
            crate::report::latent::latent_spread(&bytes, &world, 20, args.held_out.seed)?
                .map(|s| s.share)
        } else {
            None
        };
        let share_text = share.map_or(String::new(), |s| format!("{s:.6}"));
        out!(
            "step {:>8}: {}{}",
            row.step,
            rates(&r),
            share.map_or(String::new(), |s| format!(
                ", latent varies in {:.2} %",
                100.0 * s
            ))
        );
        csv.push_str(&format!(
            "{},{},{:.4},{:.4},{:.4},{share_text}\n",
            row.step, r.episodes, r.success_rate, r.collision_rate, r.timeout_rate
        ));
    }
    let path = dir.sweep(&world.name);
    write_atomic(&path, csv.as_bytes())?;
    out!(
        "{} snapshots on `{}` → {}",
        metrics.len(),
        world.name,
        path.display()
    );
    Ok(())
}

fn select(args: SelectArgs) -> Result<(), RunError> {
    let dir = RunDir(args.run.clone());
    let mut ck = read_checkpoint(&dir.checkpoint())?;
    let mut cfg = read_config(&dir.config())?;
    if ck.config != cfg {
        return Err(RunError::Run(format!(
            "{} does not match the checkpoint's configuration",
            dir.config().display()
        )));
    }
    if ck.state.step < cfg.train.total_steps {
        return Err(RunError::Run(format!(
            "{} has trained {} of its {} steps: finish it first (`train --resume`)",
            dir.0.display(),
            ck.state.step,
            cfg.train.total_steps
        )));
    }
    cfg.train.finalists = args.finalists;
    cfg.train.final_validation_episodes = if args.finalists > 1 {
        args.final_validation_episodes
    } else {
        0
    };
    cfg.validate()?;
    let mut finalists = Finalists::default();
    for row in &ck.state.metrics {
        finalists.offer(cfg.train.finalists, row.step, row.eval, || {
            let path = dir.snapshot(row.step);
            std::fs::read(&path).map_err(|source| RunError::Io {
                what: "cannot read the snapshot (was the run trained with --snapshots?)",
                path: path.display().to_string(),
                source,
            })
        })?;
    }
    let Some((kept, kept_step)) = pick_finalist(&dir, &cfg, &finalists)? else {
        return Err(RunError::Run(format!(
            "{} has no evaluations",
            dir.0.display()
        )));
    };
    ck.config = cfg.clone();
    ck.finalists = finalists;
    write_checkpoint(&dir.checkpoint(), &ck)?;
    write_config(&dir.config(), &cfg)?;
    let wall = ck.state.metrics.last().map_or(0.0, |r| r.wall_seconds);
    finish_run(&dir, &cfg, &kept, kept_step, &ck.state.metrics, wall)?;
    Ok(())
}

fn upgrade(args: UpgradeArgs) -> Result<(), RunError> {
    if let Some(run) = &args.run {
        upgrade_checkpoint(&RunDir(run.clone()))?;
    }
    for path in &args.files {
        let bytes = std::fs::read(path).map_err(|source| RunError::Io {
            what: "cannot read weight file",
            path: path.display().to_string(),
            source,
        })?;
        let current = itd3_core::weights::upgrade(&bytes)
            .map_err(|e| RunError::Weights(format!("{}: {e}", path.display())))?;
        // memoryless files stay format 2, files with an observation memory are format 3
        let version = u16::from_le_bytes([current[4], current[5]]);
        if current == bytes {
            out!("{}: already format version {version}", path.display());
        } else {
            crate::run::write_atomic(path, &current)?;
            out!("{}: rewritten in format version {version}", path.display());
        }
    }
    Ok(())
}

/// Rewrites a run's checkpoint with its actions in place of its replay buffer, after
/// rebuilding the buffer from them and finding it equal bit for bit.
fn upgrade_checkpoint(dir: &RunDir) -> Result<(), RunError> {
    let path = dir.checkpoint();
    let size = |p: &Path| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
    let before = size(&path);
    let ck = read_checkpoint(&path)?;
    if matches!(ck.experience, Experience::Actions(_)) {
        if crate::run::is_current_checkpoint(&path)? {
            out!("{}: already keeps the run's actions", path.display());
        } else {
            write_checkpoint(&path, &ck)?;
            out!(
                "{}: rewritten in the current layout, its best evaluation's policy as its one \
                 finalist ({} → {} bytes)",
                path.display(),
                before,
                size(&path)
            );
        }
        return Ok(());
    }
    let (config, agent) = (ck.config.clone(), ck.agent.clone());
    let (stored, finalists) = resumed_trainer(&config, ck)?;
    let log = stored.action_log().ok_or_else(|| {
        RunError::Run(format!(
            "{}: its replay buffer has overwritten transitions, so the actions no longer \
             rebuild it; the checkpoint stays as it is",
            path.display()
        ))
    })?;
    let state = stored.checkpoint_state();
    let actions = Checkpoint {
        config: config.clone(),
        agent,
        state: state.clone(),
        experience: Experience::Actions(log),
        finalists: Finalists::default(),
    };
    let (rebuilt, _) = resumed_trainer(&config, actions)?;
    if rebuilt.replay != stored.replay || rebuilt.checkpoint_state().pending != state.pending {
        return Err(RunError::Run(format!(
            "{}: replaying the run's actions does not rebuild its replay buffer; the \
             checkpoint stays as it is",
            path.display()
        )));
    }
    let ck = Checkpoint {
        config,
        agent: rebuilt.agent.snapshot(),
        state,
        experience: rebuilt.experience(),
        finalists,
    };
    write_checkpoint(&path, &ck)?;
    out!(
        "{}: rewritten with the run's {} actions in place of its replay buffer ({} → {} bytes)",
        path.display(),
        ck.state.step,
        before,
        size(&path)
    );
    Ok(())
}

/// The trainer that continues a checkpoint: the run's training world, its agent restored, its
/// experience and loop state; and its finalists so far.
fn resumed_trainer(
    cfg: &RunConfig,
    ck: Checkpoint,
) -> Result<(Trainer<AnyAgent, NavWorld>, Finalists), RunError> {
    let world =
        NavWorld::new(cfg.training_world())?.with_privileged(cfg.agent.td3.privileged_critic);
    let mut agent = AnyAgent::new(cfg, obs_dim(&cfg.world));
    agent.restore(ck.agent).map_err(RunError::Run)?;
    let t = Trainer::resume(cfg.train, agent, world, ck.experience, ck.state)?;
    Ok((t, ck.finalists))
}

/// Trains (or resumes, or reuses when finished) the run of `algo` and `seed` in a comparison.
fn compare_run(args: &CompareArgs, algo: Algo, seed: u64) -> Result<RunSummary, RunError> {
    let out = args.out.join(format!("{}-seed{seed}", algo.name()));
    let t = TrainArgs {
        algo,
        preset: args.preset,
        hidden: args.hidden,
        latent: args.latent,
        world: args.world.clone(),
        steps: args.steps,
        seed,
        threads: args.threads,
        final_episodes: args.final_episodes,
        eval_episodes: args.eval_episodes,
        generated_share: args.generated_share,
        dead_end_offices: args.dead_end_offices,
        detour_share: args.detour_share,
        neighbour_share: args.neighbour_share,
        progress_metric: args.progress_metric,
        value_clip_every: args.value_clip_every,
        exploration_noise: args.exploration_noise,
        policy_average: args.policy_average,
        action_search: args.action_search,
        privileged_critic: args.privileged_critic,
        n_step: args.n_step,
        mirror: args.mirror,
        latent_variance_weight: args.latent_variance_weight,
        beta_anneal: args.beta_anneal,
        finalists: args.finalists,
        training_episode_steps: args.training_episode_steps,
        memory: args.memory,
        recurrent_units: args.recurrent_units,
        recurrent_burn_in: args.recurrent_burn_in,
        recurrent_block: args.recurrent_block,
        out: Some(out.clone()),
        quiet: true,
        ..TrainArgs::default()
    };
    let stored = read_config(&out.join("config.toml"));
    if let Ok(stored) = &stored {
        // a run this comparison did not ask for must not be reported as one of its runs; the
        // world may differ (a finished run is re-evaluated on the `--world` given)
        let mut want = run_config(&t)?;
        want.world = WorldConfig {
            reward: RewardConfig {
                progress_metric: want.world.reward.progress_metric,
                ..stored.world.reward
            },
            ..stored.world.clone()
        };
        if *stored != want {
            return Err(RunError::Run(format!(
                "{} holds a run with another configuration than this comparison asks for \
                 (steps, seed, threads, training mix, reward, exploration noise or \
                 hyper-parameters); move it away, or compare with the arguments it was trained \
                 with",
                out.display()
            )));
        }
    }
    let (dir, report) = match stored {
        Ok(_) if RunDir(out.clone()).report().exists() => {
            // a finished run from an earlier compare: re-evaluate its weight file
            let dir = RunDir(out.clone());
            let path = dir.weights(Encoding::F32);
            let bytes = std::fs::read(&path).map_err(|source| RunError::Io {
                what: "cannot read",
                path: path.display().to_string(),
                source,
            })?;
            let world = load_world(&args.world)?;
            let r = evaluate_file(&bytes, &world, args.final_episodes, 0)?;
            (dir, r)
        }
        Ok(_) => train(TrainArgs {
            resume: Some(out.clone()),
            ..t
        })?,
        Err(_) => train(t)?,
    };
    let metrics = read_metrics(&dir.metrics())?;
    out!(
        "{}: success {}, collision {}, timeout {}",
        out.display(),
        percent(report.success_rate),
        percent(report.collision_rate),
        percent(report.timeout_rate)
    );
    Ok(RunSummary {
        report,
        steps: metrics.last().map_or(0, |r| r.step),
        wall_seconds: metrics.last().map_or(0.0, |r| r.wall_seconds),
        curve: metrics
            .iter()
            .map(|r| (r.step as f64, r.eval_success))
            .collect(),
    })
}

/// The README section of a comparison: `WORLD-PRESET`, with `-share<S>` when the training mix
/// is not the default, `-deadends` / `-nodeadends` when its dead-end offices are not,
/// `-<metric>` when the progress metric is not, `-clip<N>` when the value clipping's period is
/// not, `-noise<σ>` when the exploration noise is not, `-privileged` with a privileged
/// critic and `-gru<H>` with a learned memory of `H` features.
fn section_label(world: &str, preset: &str, args: &CompareArgs) -> String {
    let mut label = format!("{world}-{preset}");
    if let Some(h) = args.hidden {
        label += &format!("-h{h}");
    }
    if let Some(l) = args.latent {
        label += &format!("-z{l}");
    }
    if args.generated_share != DEFAULT_GENERATED_SHARE {
        label += &format!("-share{}", args.generated_share);
    }
    if args.dead_end_offices != DEFAULT_DEAD_END_OFFICES {
        label += if args.dead_end_offices {
            "-deadends"
        } else {
            "-nodeadends"
        };
    }
    if args.progress_metric != DEFAULT_PROGRESS_METRIC {
        label += &format!("-{:?}", args.progress_metric).to_lowercase();
    }
    if args.value_clip_every != DEFAULT_VALUE_CLIP_EVERY {
        label += &format!("-clip{}", args.value_clip_every);
    }
    if args.exploration_noise != DEFAULT_EXPLORATION_NOISE {
        label += &format!("-noise{}", args.exploration_noise);
    }
    if args.privileged_critic {
        label += "-privileged";
    }
    if args.recurrent_units > 0 {
        label += &format!("-gru{}", args.recurrent_units);
    }
    label
}

fn compare(args: CompareArgs) -> Result<(), RunError> {
    let world = load_world(&args.world)?;
    std::fs::create_dir_all(&args.out).map_err(|source| RunError::Io {
        what: "cannot create",
        path: args.out.display().to_string(),
        source,
    })?;
    // every (algorithm, seed), run `jobs` at a time
    let work: Vec<(Algo, u64)> = args
        .algos
        .iter()
        .flat_map(|&a| (0..args.seeds).map(move |s| (a, s)))
        .collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let done: Vec<std::sync::Mutex<Option<Result<RunSummary, RunError>>>> =
        work.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..args.jobs.clamp(1, work.len().max(1)) {
            scope.spawn(|| loop {
                let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(&(algo, seed)) = work.get(k) else {
                    break;
                };
                let r = compare_run(&args, algo, seed);
                if let Ok(mut slot) = done[k].lock() {
                    *slot = Some(r);
                }
            });
        }
    });
    let mut rows: Vec<(Algo, Vec<RunSummary>)> = Vec::new();
    for (&(algo, _), slot) in work.iter().zip(done) {
        let summary = slot
            .into_inner()
            .ok()
            .flatten()
            .unwrap_or_else(|| Err(RunError::Run("a comparison run did not finish".into())))?;
        match rows.last_mut() {
            Some((a, runs)) if *a == algo => runs.push(summary),
            _ => rows.push((algo, vec![summary])),
        }
    }
    let curves: Vec<Curve<'_>> = rows
        .iter()
        .map(|(a, runs)| Curve {
            label: a.name(),
            runs: runs.iter().map(|r| r.curve.clone()).collect(),
        })
        .collect();
    let plot = draw_curves(
        &args.out,
        "success_curves",
        // the runs' own validation episodes (their training mix), whatever room they are
        // tested in here
        "Validation success rate over training (mean, min-max over seeds)",
        &curves,
    )
    .map_err(RunError::Run)?;
    let preset = args.preset.preset().name();
    let table = results_table(&rows);
    crate::run::write_atomic(&args.out.join("comparison.md"), table.as_bytes())?;
    out!("{table}\nplot: {}", plot.display());
    if let Some(readme) = &args.readme {
        // the plot goes next to the README, under docs/results/
        let base = readme.parent().unwrap_or(std::path::Path::new(""));
        let label = args
            .section
            .clone()
            .unwrap_or_else(|| section_label(&world.name, preset, &args));
        let rel = format!("docs/results/{label}-success.png");
        let target = base.join(&rel);
        if let Some(d) = target.parent() {
            std::fs::create_dir_all(d).map_err(io("cannot create", d))?;
        }
        std::fs::copy(&plot, &target).map_err(io("cannot copy the plot to", &target))?;
        let doc = std::fs::read_to_string(readme).map_err(io("cannot read", readme))?;
        let body = results_section(&world.name, preset, args.final_episodes, &rows, &rel);
        crate::run::write_atomic(readme, replace_section(&doc, &label, &body).as_bytes())?;
        out!("updated {} (section {label})", readme.display());
    }
    Ok(())
}

/// Writes a shipped file's metadata (and the weight file itself when given).
fn write_shipped(dir: &Path, meta: &ShippedFile, bytes: Option<&[u8]>) -> Result<(), RunError> {
    let text =
        toml::to_string(meta).map_err(|e| RunError::Run(format!("cannot encode metadata: {e}")))?;
    let path = dir.join(&meta.file);
    if let Some(bytes) = bytes {
        crate::run::write_atomic(&path, bytes)?;
    }
    crate::run::write_atomic(&path.with_extension("toml"), text.as_bytes())?;
    let h = &meta.held_out;
    out!(
        "shipped {}: success {}, collision {}, timeout {}",
        path.display(),
        percent(h.success_rate),
        percent(h.collision_rate),
        percent(h.timeout_rate)
    );
    Ok(())
}

/// `ship --refresh`: re-evaluates every shipped file in place.
fn refresh_shipped(args: &ShipArgs, world: &WorldConfig) -> Result<(), RunError> {
    for meta_path in shipped_metadata(&args.dir)? {
        let text = std::fs::read_to_string(&meta_path).map_err(|source| RunError::Io {
            what: "cannot read",
            path: meta_path.display().to_string(),
            source,
        })?;
        let mut meta: ShippedFile = toml::from_str(&text).map_err(|e| RunError::Format {
            what: "weight metadata",
            path: meta_path.display().to_string(),
            message: e.to_string(),
        })?;
        let weights = args.dir.join(&meta.file);
        let bytes = std::fs::read(&weights).map_err(|source| RunError::Io {
            what: "cannot read",
            path: weights.display().to_string(),
            source,
        })?;
        meta.held_out = evaluate_file(&bytes, world, args.episodes, 0)?;
        meta.rooms = evaluate_rooms(&bytes, args.episodes)?;
        write_shipped(&args.dir, &meta, None)?;
    }
    Ok(())
}

/// The `.toml` metadata files of a weights directory.
fn shipped_metadata(dir: &Path) -> Result<Vec<PathBuf>, RunError> {
    let list = |source| RunError::Io {
        what: "cannot list",
        path: dir.display().to_string(),
        source,
    };
    let mut v = Vec::new();
    for e in std::fs::read_dir(dir).map_err(list)? {
        let p = e.map_err(list)?.path();
        if p.extension().is_some_and(|x| x == "toml") {
            v.push(p);
        }
    }
    v.sort();
    Ok(v)
}

fn ship(args: ShipArgs) -> Result<(), RunError> {
    let io = |what: &'static str, p: &std::path::Path| {
        let path = p.display().to_string();
        move |source| RunError::Io { what, path, source }
    };
    let world = load_world(&args.world)?;
    if args.refresh {
        refresh_shipped(&args, &world)?;
    } else if let (Some(run), Some(name), Some(command)) = (&args.run, &args.name, &args.command) {
        let run = RunDir(run.clone());
        let config = read_config(&run.config())?;
        let finished = read_finished(&run)?;
        let metrics = read_metrics(&run.metrics())?;
        if world.name != config.world.name {
            return Err(RunError::Run(format!(
                "the run trained on world `{}`, not `{}`",
                config.world.name, world.name
            )));
        }
        let mut encodings = vec![Encoding::F32];
        if args.int8 {
            encodings.push(Encoding::Int8);
        }
        for enc in encodings {
            let tag = match enc {
                Encoding::F32 => "f32",
                Encoding::Int8 => "int8",
            };
            let file = format!("{name}-{tag}.itd3");
            let src = run.weights(enc);
            let bytes = std::fs::read(&src).map_err(io("cannot read", &src))?;
            let held_out = evaluate_file(&bytes, &world, args.episodes, 0)?;
            let meta = ShippedFile {
                file: file.clone(),
                algorithm: config.algo.name().into(),
                preset: config.preset.preset().name().into(),
                encoding: tag.into(),
                seed: config.train.seed,
                training_steps: finished.steps,
                kept_step: finished.kept_step,
                wall_seconds: metrics.last().map_or(0.0, |r| r.wall_seconds),
                threads: config.threads,
                world: world.name.clone(),
                command: command.clone(),
                eval_seed: 0,
                held_out,
                rooms: evaluate_rooms(&bytes, args.episodes)?,
            };
            write_shipped(&args.dir, &meta, Some(&bytes))?;
        }
    }
    // weights/README.md from every metadata file there
    let mut all = Vec::new();
    for p in shipped_metadata(&args.dir)? {
        let text = std::fs::read_to_string(&p).map_err(io("cannot read", &p))?;
        let meta: ShippedFile = toml::from_str(&text).map_err(|e| RunError::Format {
            what: "weight metadata",
            path: p.display().to_string(),
            message: e.to_string(),
        })?;
        all.push(meta);
    }
    all.sort_by(|a, b| a.file.cmp(&b.file));
    let readme = args.dir.join("README.md");
    crate::run::write_atomic(&readme, crate::report::ship::readme(&all).as_bytes())?;
    out!(
        "wrote {}; now refresh the golden vectors: ITD3_BLESS=1 cargo test -p itd3-tests --test golden",
        readme.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::DEFAULT_LATENT_VARIANCE_WEIGHT;

    /// The run configuration of a `train` command line.
    fn train_config(cmd: &[&str]) -> RunConfig {
        match Cli::try_parse_from(cmd).expect("parses").command {
            Some(Command::Train(t)) => run_config(&t).expect("config"),
            _ => panic!("not a train command"),
        }
    }

    #[test]
    fn zero_counts_are_refused_on_the_command_line() {
        for args in [
            &["itd3-train", "train", "--threads", "0"][..],
            &["itd3-train", "train", "--steps", "0"],
            &["itd3-train", "train", "--eval-every", "0"],
            &["itd3-train", "train", "--eval-episodes", "0"],
            &[
                "itd3-train",
                "eval",
                "--weights",
                "w.itd3",
                "--episodes",
                "0",
            ],
            &["itd3-train", "compare", "--seeds", "0"],
            &["itd3-train", "compare", "--jobs", "0"],
            &["itd3-train", "hil", "--qemu", "--episodes", "0"],
        ] {
            let e = Cli::try_parse_from(args)
                .err()
                .unwrap_or_else(|| panic!("{args:?} accepted"));
            assert_eq!(
                e.kind(),
                clap::error::ErrorKind::ValueValidation,
                "{args:?}"
            );
        }
        assert!(Cli::try_parse_from(["itd3-train", "train", "--threads", "1"]).is_ok());
    }

    /// `--exploration-noise` reaches the run's configuration, and a negative one is refused
    /// before any run directory exists, by the configuration file's field name.
    #[test]
    fn exploration_noise_is_passed_on_and_a_negative_one_refused() {
        let out = std::env::temp_dir().join(format!("itd3-noise-{}", std::process::id()));
        let args = TrainArgs {
            exploration_noise: 0.2,
            ..TrainArgs::default()
        };
        assert_eq!(run_config(&args).unwrap().train.exploration_noise, 0.2);
        let e = train(TrainArgs {
            exploration_noise: -0.5,
            out: Some(out.clone()),
            quiet: true,
            ..TrainArgs::default()
        })
        .err()
        .expect("a negative noise is refused");
        assert!(e.to_string().contains("train.exploration_noise"), "{e}");
        assert!(!out.exists(), "nothing written");
    }

    /// `--n-step` reaches the run's configuration and is range-checked on the command line and
    /// in `config.toml`.
    #[test]
    fn n_step_is_passed_on_and_checked() {
        let cli = Cli::try_parse_from(["itd3-train", "train", "--n-step", "8"]).unwrap();
        let Some(Command::Train(args)) = cli.command else {
            panic!("not a train command");
        };
        let cfg = run_config(&args).unwrap();
        assert_eq!(cfg.train.n_step, 8);
        assert_eq!(
            run_config(&TrainArgs::default()).unwrap().train.n_step,
            DEFAULT_N_STEP
        );
        for bad in ["0", "501", "x"] {
            assert!(Cli::try_parse_from(["itd3-train", "train", "--n-step", bad]).is_err());
        }
        let mut c = cfg.clone();
        c.train.n_step = 0;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("train.n_step"), "{e}");
    }

    /// Every ITD3 run has the latent's variance floor unless `--latent-variance-weight` says
    /// otherwise (0 is the paper's encoder loss); TD3, which has no latent, keeps 0.
    #[test]
    fn itd3_runs_have_the_variance_floor_by_default() {
        let weight = |cmd: &[&str]| train_config(cmd).agent.latent_variance_weight;
        assert_eq!(
            weight(&["itd3-train", "train"]),
            DEFAULT_LATENT_VARIANCE_WEIGHT
        );
        for algo in ["itd3-no-intrinsic", "itd3-no-mmd", "itd3-running-max"] {
            let w = weight(&["itd3-train", "train", "--algo", algo]);
            assert_eq!(w, DEFAULT_LATENT_VARIANCE_WEIGHT, "{algo}");
        }
        assert_eq!(weight(&["itd3-train", "train", "--algo", "td3"]), 0.0);
        let paper = ["itd3-train", "train", "--latent-variance-weight", "0"];
        assert_eq!(weight(&paper), 0.0);
        let e = train_config(&["itd3-train", "train", "--latent-variance-weight=-1"])
            .validate()
            .unwrap_err();
        assert!(
            e.to_string().contains("agent.latent_variance_weight"),
            "{e}"
        );
    }

    /// The bonus keeps the paper's constant β unless `--beta-anneal` gives the updates over
    /// which it anneals to 0.
    #[test]
    fn beta_anneals_only_when_asked() {
        let anneal = |cmd: &[&str]| train_config(cmd).agent.beta_anneal;
        assert_eq!(anneal(&["itd3-train", "train"]), 0);
        let cmd = ["itd3-train", "train", "--beta-anneal", "500000"];
        assert_eq!(anneal(&cmd), 500_000);
        assert!(Cli::try_parse_from(["itd3-train", "train", "--beta-anneal", "-1"]).is_err());
    }

    /// The preset gives the widths unless `--hidden` or `--latent` says otherwise; a width past
    /// what the weight file can hold is refused by name.
    #[test]
    fn widths_follow_the_preset_unless_asked() {
        let widths = |cmd: &[&str]| {
            let c = train_config(cmd);
            (c.agent.td3.hidden, c.agent.latent)
        };
        assert_eq!(widths(&["itd3-train", "train"]), (128, 64));
        assert_eq!(
            widths(&["itd3-train", "train", "--preset", "paper"]),
            (256, 256)
        );
        assert_eq!(
            widths(&["itd3-train", "train", "--hidden", "256"]),
            (256, 64)
        );
        let cmd = ["itd3-train", "train", "--preset", "paper", "--latent", "32"];
        assert_eq!(widths(&cmd), (256, 32));
        assert!(Cli::try_parse_from(["itd3-train", "train", "--hidden", "0"]).is_err());
        let e = train_config(&["itd3-train", "train", "--hidden", "100000"])
            .validate()
            .unwrap_err();
        assert!(e.to_string().contains("agent.td3.hidden"), "{e}");
        // a comparison at other widths is labelled apart
        let cmd = ["itd3-train", "compare", "--hidden", "256", "--latent", "32"];
        let Some(Command::Compare(c)) = Cli::try_parse_from(cmd).expect("parses").command else {
            panic!("not a compare command");
        };
        assert_eq!(
            section_label("office", "compact", &c),
            "office-compact-h256-z32"
        );
    }

    /// A run updates on its preset's thread count for its algorithm unless `--threads` says
    /// otherwise: one for TD3 compact, two otherwise.
    #[test]
    fn threads_default_to_the_presets() {
        let threads = |cmd: &[&str]| train_config(cmd).threads;
        assert_eq!(threads(&["itd3-train", "train"]), 2);
        assert_eq!(threads(&["itd3-train", "train", "--algo", "td3"]), 1);
        assert_eq!(
            threads(&["itd3-train", "train", "--algo", "itd3-no-mmd"]),
            2
        );
        assert_eq!(threads(&["itd3-train", "train", "--preset", "paper"]), 2);
        assert_eq!(
            threads(&["itd3-train", "train", "--preset", "paper", "--algo", "td3"]),
            2
        );
        assert_eq!(threads(&["itd3-train", "train", "--threads", "2"]), 2);
        assert_eq!(
            threads(&["itd3-train", "train", "--preset", "paper", "--threads", "1"]),
            1
        );
    }

    /// The mirror is on by default, `--mirror false` turns it off, and a configuration
    /// written before it existed reads as without it (so older runs rerun as they were).
    #[test]
    fn mirror_is_on_by_default_and_off_for_older_files() {
        let parse = train_config;
        assert!(parse(&["itd3-train", "train"]).train.mirror);
        assert!(
            !parse(&["itd3-train", "train", "--mirror", "false"])
                .train
                .mirror
        );
        assert!(Cli::try_parse_from(["itd3-train", "train", "--mirror", "maybe"]).is_err());
        let text = toml::to_string(&parse(&["itd3-train", "train"])).unwrap();
        let older = text.replace("mirror = true\n", "");
        assert_ne!(older, text);
        let cfg: RunConfig = toml::from_str(&older).unwrap();
        assert!(!cfg.train.mirror);
    }

    /// `--privileged-critic` reaches the run's configuration, and a run with it is labelled
    /// apart in a comparison.
    #[test]
    fn privileged_critic_is_passed_on_and_labelled() {
        let parse = |cmd: &[&str]| Cli::try_parse_from(cmd).expect("parses").command;
        let Some(Command::Train(t)) = parse(&["itd3-train", "train", "--privileged-critic"]) else {
            panic!("not a train command");
        };
        assert!(run_config(&t).unwrap().agent.td3.privileged_critic);
        assert!(
            !run_config(&TrainArgs::default())
                .unwrap()
                .agent
                .td3
                .privileged_critic
        );
        let label = |extra: &[&str]| {
            let cmd = [&["itd3-train", "compare"], extra].concat();
            let Some(Command::Compare(c)) = parse(&cmd) else {
                panic!("not a compare command");
            };
            section_label("office", "compact", &c)
        };
        assert_eq!(label(&["--privileged-critic"]), "office-compact-privileged");
        assert_eq!(label(&[]), "office-compact");
    }

    /// `--dead-end-offices` reaches the run's training mix (and only its training mix: the
    /// generated test set's generator is not the run's), and a comparison with the other value
    /// than the default is labelled apart.
    #[test]
    fn dead_end_offices_are_passed_on_and_labelled() {
        let parse = |cmd: &[&str]| Cli::try_parse_from(cmd).expect("parses").command;
        let mix = |value: &str| {
            let Some(Command::Train(t)) =
                parse(&["itd3-train", "train", "--dead-end-offices", value])
            else {
                panic!("not a train command");
            };
            let cfg = run_config(&t).unwrap();
            cfg.train_generator
                .expect("a procedural share")
                .dead_end_offices
        };
        assert!(mix("true"));
        assert!(!mix("false"));
        let default = run_config(&TrainArgs::default()).unwrap();
        assert_eq!(
            default.train_generator.map(|g| g.dead_end_offices),
            Some(DEFAULT_DEAD_END_OFFICES)
        );
        assert_eq!(
            RunConfig::new(Algo::Itd3, PresetName::Compact, WorldConfig::default())
                .train_generator
                .map(|g| g.dead_end_offices),
            Some(DEFAULT_DEAD_END_OFFICES)
        );
        assert!(!GeneratorConfig::default().dead_end_offices);
        assert!(
            Cli::try_parse_from(["itd3-train", "train", "--dead-end-offices", "maybe"]).is_err()
        );
        let other = (!DEFAULT_DEAD_END_OFFICES).to_string();
        let Some(Command::Compare(c)) =
            parse(&["itd3-train", "compare", "--dead-end-offices", &other])
        else {
            panic!("not a compare command");
        };
        let want = if DEFAULT_DEAD_END_OFFICES {
            "-nodeadends"
        } else {
            "-deadends"
        };
        assert_eq!(
            section_label("office", "compact", &c),
            format!("office-compact{want}")
        );
    }

    /// A directory holding a run of another recipe is refused, not reported as this
    /// comparison's run; a run of the same recipe passes the check.
    #[test]
    fn compare_refuses_a_run_of_another_recipe() {
        let out = std::env::temp_dir().join(format!("itd3-compare-reuse-{}", std::process::id()));
        let parse = |extra: &[&str]| {
            let mut args = vec!["itd3-train", "compare", "--algos", "td3", "--seeds", "1"];
            args.extend_from_slice(extra);
            let out = out.to_str().expect("a UTF-8 temporary path");
            args.extend_from_slice(&["--out", out]);
            match Cli::try_parse_from(args).expect("parses").command {
                Some(Command::Compare(c)) => c,
                _ => panic!("not a compare command"),
            }
        };
        let ours = parse(&["--steps", "1000"]);
        let t = TrainArgs {
            algo: Algo::Td3,
            steps: 1000,
            ..TrainArgs::default()
        };
        let run = out.join("td3-seed0");
        std::fs::create_dir_all(&run).expect("run directory");
        write_config(&run.join("config.toml"), &run_config(&t).expect("config")).expect("write");
        let other = parse(&["--steps", "2000"]);
        let err = compare_run(&other, Algo::Td3, 0).expect_err("another recipe is refused");
        assert!(err.to_string().contains("another configuration"), "{err}");
        // the same recipe is taken as this comparison's run (and, unfinished, resumed: it has
        // no checkpoint here, so that fails on reading it, after the configuration check)
        let err = compare_run(&ours, Algo::Td3, 0).expect_err("no checkpoint to resume");
        assert!(!err.to_string().contains("another configuration"), "{err}");
        let _ = std::fs::remove_dir_all(&out);
    }

    /// The default command, and `train --algo td3`, are the runs the shipped compact files came
    /// from (README "What the main command does"): their configurations equal the kept run
    /// directories', field for field (so a change of default that would break that claim fails
    /// here), and `weights/` holds those runs' weight files, byte for byte, the int8 one calibrated
    /// from the f32 one as the export does.
    #[test]
    fn the_default_commands_are_the_shipped_files_runs() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let itd3 = TrainArgs::default();
        let td3 = TrainArgs {
            algo: Algo::Td3,
            ..TrainArgs::default()
        };
        for (args, run, name) in [
            (itd3, "runs-h128-vf/itd3-seed0", "itd3-compact"),
            (td3, "runs-h128-td3/td3-seed0", "td3-compact"),
        ] {
            let dir = root.join("docs/results").join(run);
            let kept = read_config(&dir.join("config.toml")).expect(run);
            assert_eq!(run_config(&args).unwrap(), kept, "{run}");
            let read = |p: PathBuf| std::fs::read(&p).unwrap_or_else(|e| panic!("{p:?}: {e}"));
            for (ours, shipped) in [("policy.itd3", "f32"), ("policy-int8.itd3", "int8")] {
                let file = root.join(format!("weights/{name}-{shipped}.itd3"));
                assert!(read(dir.join(ours)) == read(file), "{run}/{ours}");
            }
            // and the int8 file is what the run's export makes of its f32 file
            let int8 = calibrated_int8_of(&read(dir.join("policy.itd3")), &kept).unwrap();
            assert!(
                int8 == read(dir.join("policy-int8.itd3")),
                "{run}: calibrated int8"
            );
        }
    }

    /// A comparison's runs are, by default, the default command's: same steps, same mix.
    #[test]
    fn compare_defaults_to_the_train_recipe() {
        let parse = |cmd: &str| Cli::try_parse_from(["itd3-train", cmd]).expect("parses");
        let (Some(Command::Train(t)), Some(Command::Compare(c))) =
            (parse("train").command, parse("compare").command)
        else {
            panic!("not a train and a compare command");
        };
        assert_eq!(c.steps, t.steps);
        assert_eq!(c.generated_share, t.generated_share);
        assert_eq!(c.dead_end_offices, t.dead_end_offices);
        assert_eq!(c.detour_share, t.detour_share);
        assert_eq!(c.neighbour_share, t.neighbour_share);
        assert_eq!(c.progress_metric, t.progress_metric);
        assert_eq!(c.value_clip_every, t.value_clip_every);
        assert_eq!(c.exploration_noise, t.exploration_noise);
        assert_eq!(c.policy_average, t.policy_average);
        assert_eq!(c.action_search, t.action_search);
        assert_eq!(c.privileged_critic, t.privileged_critic);
        assert_eq!(c.n_step, t.n_step);
        assert_eq!(c.latent_variance_weight, t.latent_variance_weight);
        assert_eq!(c.beta_anneal, t.beta_anneal);
        assert_eq!((c.hidden, c.latent), (t.hidden, t.latent));
        assert_eq!(c.training_episode_steps, t.training_episode_steps);
        assert_eq!(c.memory, t.memory);
        assert_eq!(
            (c.recurrent_units, c.recurrent_burn_in, c.recurrent_block),
            (t.recurrent_units, t.recurrent_burn_in, t.recurrent_block)
        );
        let memory = |args: &[&str]| train_config(args).world.sensor.memory;
        assert_eq!(memory(&["itd3-train", "train"]), None);
        assert_eq!(
            memory(&["itd3-train", "train", "--memory"]),
            Some(MemoryConfig::TRACES)
        );
    }

    /// `train --config CONFIG --out RUN --quiet EXTRA…`, through the command line's parser.
    fn train_from_file(config: &Path, run: &Path, extra: &[&str]) {
        let mut cmd: Vec<&std::ffi::OsStr> = vec![
            "itd3-train".as_ref(),
            "train".as_ref(),
            "--config".as_ref(),
            config.as_os_str(),
            "--out".as_ref(),
            run.as_os_str(),
            "--quiet".as_ref(),
        ];
        cmd.extend(extra.iter().map(std::ffi::OsStr::new));
        let Some(Command::Train(args)) = Cli::try_parse_from(cmd).expect("arguments parse").command
        else {
            panic!("not a train command");
        };
        train(args).expect("tiny run");
    }

    /// `upgrade --run D` rewrites a checkpoint that holds the replay buffer with the run's
    /// actions, and the actions rebuild that buffer; a buffer that has wrapped stays as it is.
    #[test]
    fn upgrade_rewrites_a_checkpoints_buffer_as_the_runs_actions() {
        let dir = std::env::temp_dir().join(format!("itd3-upgrade-ck-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for capacity in [1_000_000, 300] {
            let mut cfg = crate::run::tiny_config_for_tests();
            cfg.train.total_steps = 800;
            cfg.train.replay_capacity = capacity;
            cfg.final_eval_episodes = 1;
            let config = dir.join("tiny.toml");
            std::fs::write(&config, toml::to_string(&cfg).unwrap()).unwrap();
            let run = dir.join(format!("run-{capacity}"));
            train_from_file(&config, &run, &[]);
            let rd = RunDir(run.clone());
            let ck = read_checkpoint(&rd.checkpoint()).unwrap();
            let (t, finalists) = resumed_trainer(&cfg, ck).unwrap();
            // as an older version wrote it: the buffer itself
            let older = Checkpoint {
                config: cfg.clone(),
                agent: t.agent.snapshot(),
                state: t.checkpoint_state(),
                experience: Experience::Buffer(t.replay.clone()),
                finalists,
            };
            write_checkpoint(&rd.checkpoint(), &older).unwrap();
            let size = || std::fs::metadata(rd.checkpoint()).unwrap().len();
            let before = size();
            let upgraded = upgrade_checkpoint(&rd);
            if capacity < 800 {
                let e = upgraded.expect_err("a wrapped buffer").to_string();
                assert!(e.contains("overwritten"), "{e}");
                assert_eq!(size(), before, "the checkpoint stays as it is");
                continue;
            }
            upgraded.unwrap();
            assert!(size() * 2 < before, "{} → {} bytes", before, size());
            let back = read_checkpoint(&rd.checkpoint()).unwrap();
            assert!(matches!(back.experience, Experience::Actions(_)));
            assert_eq!(back.finalists, older.finalists);
            let (rebuilt, _) = resumed_trainer(&cfg, back).unwrap();
            assert_eq!(rebuilt.replay, t.replay);
            assert_eq!(
                rebuilt.checkpoint_state().pending,
                t.checkpoint_state().pending
            );
            // a second upgrade has nothing to do
            upgrade_checkpoint(&rd).unwrap();
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// `train --snapshots` writes the policy of every evaluation, and the kept `policy.itd3` is
    /// the snapshot of its step, byte for byte; `ship` takes the finished run without its
    /// checkpoint.
    #[test]
    fn snapshots_hold_every_evaluated_policy_and_the_kept_one() {
        let dir = std::env::temp_dir().join(format!("itd3-snapshots-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut cfg = crate::run::tiny_config_for_tests();
        cfg.train.eval_episodes = 2;
        cfg.final_eval_episodes = 2;
        cfg.train.finalists = 5;
        let config = dir.join("tiny.toml");
        std::fs::write(&config, toml::to_string(&cfg).unwrap()).unwrap();
        let run = dir.join("run");
        train_from_file(&config, &run, &["--snapshots"]);
        let rd = RunDir(run);
        let steps: Vec<usize> = read_metrics(&rd.metrics())
            .unwrap()
            .iter()
            .map(|p| p.step)
            .collect();
        assert_eq!(steps, [400, 800, 1_200]);
        let read =
            |p: PathBuf| std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        for &step in &steps {
            let bytes = read(rd.snapshot(step));
            itd3_core::WeightFile::decode(&bytes).expect("a snapshot is a weight file");
        }
        assert_eq!(
            std::fs::read_dir(rd.policies()).unwrap().count(),
            steps.len()
        );
        assert_ne!(
            read(rd.snapshot(400)),
            read(rd.snapshot(1_200)),
            "learning moved the policy"
        );
        let kept_step = || {
            let report: serde_json::Value =
                serde_json::from_slice(&read(rd.report())).expect("report.json");
            report["kept_step"].as_u64().expect("kept_step") as usize
        };
        assert_eq!(
            read(rd.weights(Encoding::F32)),
            read(rd.snapshot(kept_step()))
        );
        // the finalists are the snapshots of their steps, byte for byte, and the kept policy
        // is one of them, as finalists.csv says
        let ck = read_checkpoint(&rd.checkpoint()).unwrap();
        assert_eq!(ck.finalists.0.len(), cfg.train.finalists.min(steps.len()));
        for f in &ck.finalists.0 {
            assert_eq!(f.weights, read(rd.snapshot(f.step)));
        }
        let kept_rows = |csv: String| -> Vec<usize> {
            csv.lines()
                .skip(1)
                .filter(|l| l.ends_with(",true"))
                .map(|l| l.split(',').next().unwrap().parse().unwrap())
                .collect()
        };
        let csv = String::from_utf8(read(rd.finalists())).unwrap();
        assert_eq!(csv.lines().count(), 1 + ck.finalists.0.len());
        assert_eq!(kept_rows(csv), [kept_step()]);

        // `select` picks among a finished run's snapshots as train does, and records the
        // finalists' settings in the configuration and checkpoint
        let run_str = rd.0.display().to_string();
        let select = |extra: &[&str]| {
            let mut cmd = vec!["itd3-train", "select", "--run", run_str.as_str()];
            cmd.extend(extra);
            let Some(Command::Select(args)) = Cli::try_parse_from(cmd).unwrap().command else {
                panic!("not a select command");
            };
            super::select(args)
        };
        select(&["--finalists", "1"]).unwrap();
        assert_eq!(read_config(&rd.config()).unwrap().train.finalists, 1);
        assert_eq!(
            read_checkpoint(&rd.checkpoint()).unwrap().finalists.0.len(),
            1
        );
        let best_evaluation = ck.finalists.0[0].step;
        assert_eq!(kept_step(), best_evaluation);
        assert_eq!(
            read(rd.weights(Encoding::F32)),
            read(rd.snapshot(best_evaluation))
        );
        select(&["--finalists", "3", "--final-validation-episodes", "2"]).unwrap();
        let back = read_checkpoint(&rd.checkpoint()).unwrap();
        assert_eq!(back.config, read_config(&rd.config()).unwrap());
        assert_eq!(
            back.finalists, ck.finalists,
            "the same finalists as train kept"
        );
        let csv = String::from_utf8(read(rd.finalists())).unwrap();
        assert_eq!(kept_rows(csv), [kept_step()]);
        assert_eq!(
            read(rd.weights(Encoding::F32)),
            read(rd.snapshot(kept_step()))
        );
        // a snapshot that is missing is named
        std::fs::remove_file(rd.snapshot(best_evaluation)).unwrap();
        let e = select(&[]).expect_err("a missing snapshot").to_string();
        assert!(e.contains("--snapshots"), "{e}");
        std::fs::write(rd.snapshot(best_evaluation), &ck.finalists.0[0].weights).unwrap();

        // `sweep` evaluates every snapshot as `eval` does: one row per evaluation, the kept
        // step's row holds eval's figures for policy.itd3, every row's rates add up, and each
        // ITD3 snapshot has its latent share
        let sweep = |extra: &[&str]| {
            let mut cmd = vec!["itd3-train", "sweep", "--run", run_str.as_str()];
            cmd.extend(extra);
            let Some(Command::Sweep(args)) = Cli::try_parse_from(cmd).unwrap().command else {
                panic!("not a sweep command");
            };
            super::sweep(args)
        };
        sweep(&["--episodes", "3", "--latent"]).unwrap();
        let csv = String::from_utf8(read(rd.sweep("default"))).unwrap();
        let rows: Vec<Vec<&str>> = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').collect())
            .collect();
        let swept: Vec<usize> = rows.iter().map(|r| r[0].parse().unwrap()).collect();
        assert_eq!(swept, steps);
        for r in &rows {
            let rate = |i: usize| r[i].parse::<f64>().unwrap();
            assert_eq!(r[1], "3");
            assert!((rate(2) + rate(3) + rate(4) - 1.0).abs() < 1e-3, "{r:?}");
            assert!((0.0..=1.0).contains(&rate(5)), "{r:?}");
        }
        let kept_bytes = read(rd.weights(Encoding::F32));
        let world = world_for_weights(&WorldConfig::default(), &kept_bytes)
            .unwrap()
            .0;
        let kept = evaluate_file(&kept_bytes, &world, 3, 0).unwrap();
        let kept_row = rows
            .iter()
            .find(|r| r[0] == kept_step().to_string())
            .unwrap();
        assert_eq!(
            kept_row[2..5],
            [
                format!("{:.4}", kept.success_rate),
                format!("{:.4}", kept.collision_rate),
                format!("{:.4}", kept.timeout_rate)
            ]
        );
        assert_eq!(rd.sweep("my lab/2"), rd.0.join("snapshots-my_lab_2.csv"));
        let middle = read(rd.snapshot(steps[1]));
        std::fs::remove_file(rd.snapshot(steps[1])).unwrap();
        let e = sweep(&["--episodes", "1"])
            .expect_err("a missing snapshot")
            .to_string();
        assert!(e.contains("--snapshots"), "{e}");
        assert_eq!(
            String::from_utf8(read(rd.sweep("default"))).unwrap(),
            csv,
            "a failed sweep leaves the last one's file"
        );
        std::fs::write(rd.snapshot(steps[1]), middle).unwrap();

        // `ship` needs the finished run's files, not its checkpoint; a run without its
        // report.json has not finished and is refused
        std::fs::remove_file(rd.checkpoint()).unwrap();
        let weights = dir.join("weights");
        std::fs::create_dir_all(&weights).unwrap();
        let ship_it = || {
            let cli = Cli::try_parse_from([
                "itd3-train".as_ref(),
                "ship".as_ref(),
                "--run".as_ref(),
                rd.0.as_os_str(),
                "--name".as_ref(),
                "tiny".as_ref(),
                "--command".as_ref(),
                "train --config tiny.toml".as_ref(),
                "--episodes".as_ref(),
                "2".as_ref(),
                "--dir".as_ref(),
                weights.as_os_str(),
            ] as [&std::ffi::OsStr; 12])
            .expect("arguments parse");
            let Some(Command::Ship(args)) = cli.command else {
                panic!("not a ship command");
            };
            ship(args)
        };
        ship_it().expect("ships without a checkpoint");
        assert_eq!(
            read(weights.join("tiny-f32.itd3")),
            read(rd.weights(Encoding::F32))
        );
        let meta: crate::report::ship::ShippedFile =
            toml::from_str(&std::fs::read_to_string(weights.join("tiny-f32.toml")).unwrap())
                .unwrap();
        assert_eq!((meta.training_steps, meta.kept_step), (1_200, kept_step()));
        std::fs::remove_file(rd.report()).unwrap();
        let err = ship_it().expect_err("an unfinished run").to_string();
        assert!(err.contains("report.json"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// `eval --world all` tests on the default world, the generated test set and every example
    /// world, and with `--failures` gives each its own table of causes and of outcomes by
    /// detour.
    #[test]
    fn eval_on_all_worlds_covers_every_test_room() {
        let dir = std::env::temp_dir().join(format!("itd3-eval-all-{}", std::process::id()));
        let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights/td3-compact-f32.itd3");
        let cli = Cli::try_parse_from([
            "itd3-train".as_ref(),
            "eval".as_ref(),
            "--weights".as_ref(),
            weights.as_os_str(),
            "--world".as_ref(),
            "all".as_ref(),
            "--episodes".as_ref(),
            "4".as_ref(),
            "--failures".as_ref(),
            dir.as_os_str(),
            "--pictures".as_ref(),
            "1".as_ref(),
        ] as [&std::ffi::OsStr; 12])
        .expect("arguments parse");
        let Some(Command::Eval(args)) = cli.command else {
            panic!("not an eval command");
        };
        eval(args).expect("eval on every world");
        let mut names = vec!["default".to_string()];
        names.extend(
            test_rooms()
                .expect("example worlds")
                .into_iter()
                .map(|w| w.name),
        );
        assert!(names.len() >= 6, "{names:?}");
        for name in &names {
            assert!(dir.join(name).join("causes.csv").is_file(), "{name}");
            let detours =
                std::fs::read_to_string(dir.join(name).join("detours.csv")).expect("detours.csv");
            // a header, a line per band, and every episode in one of them
            assert_eq!(detours.lines().count(), 6, "{name}: {detours}");
            let counted: usize = detours
                .lines()
                .skip(1)
                .map(|l| l.split(',').nth(2).unwrap().parse::<usize>().unwrap())
                .sum();
            assert_eq!(counted, 4, "{name}: {detours}");
            let rows =
                std::fs::read_to_string(dir.join(name).join("episodes.csv")).expect("episodes.csv");
            // a header and a row per episode, each ended by one outcome
            assert_eq!(rows.lines().count(), 5, "{name}: {rows}");
            assert!(
                rows.lines()
                    .skip(1)
                    .all(|l| ["goal", "collision", "timeout"]
                        .contains(&l.split(',').nth(8).unwrap())),
                "{name}: {rows}"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

//! `itd3-train`: trains TD3/ITD3 navigation policies on the CPU, evaluates weight files through
//! the embedded runtime, exports weight files and compares algorithms.
//!
//! With no arguments it trains ITD3 (compact preset) on the built-in world.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use itd3_core::Encoding;
use itd3_train::eval::{evaluate, EvalReport};
use itd3_train::export::weight_file;
use itd3_train::plot::{draw_curves, draw_run, Curve};
use itd3_train::render::{draw_episodes, EpisodeTrace};
use itd3_train::run::{
    create_run_dir, evaluate_file, export_both, obs_dim, read_checkpoint, read_config,
    write_checkpoint, write_config, write_metrics, Algo, AnyAgent, Checkpoint, PresetName,
    RunConfig, RunDir, RunError,
};
use itd3_train::train::{LoopState, MetricsRow, Trainer};
use itd3_train::world::{NavWorld, WorldConfig};
use serde::Serialize;

#[derive(Parser)]
#[command(
    name = "itd3-train",
    version,
    about = "Train, evaluate and export ITD3/TD3 mapless-navigation policies."
)]
struct Cli {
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
    /// Train several algorithms over several seeds and compare them.
    Compare(CompareArgs),
}

#[derive(Args, Clone)]
struct TrainArgs {
    /// Algorithm: td3, itd3, itd3-no-intrinsic, itd3-no-mmd.
    #[arg(long, value_enum, default_value = "itd3")]
    algo: Algo,
    /// Network widths: compact (64/64) or paper (256/256).
    #[arg(long, value_enum, default_value = "compact")]
    preset: PresetName,
    /// World file (TOML or JSON); the built-in world if omitted.
    #[arg(long)]
    world: Option<PathBuf>,
    /// Environment steps to train for (the default fits in about 15 minutes on 2 cores).
    #[arg(long, default_value_t = 150_000)]
    steps: usize,
    /// Run seed (weights, exploration, training episodes).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Threads for the updates.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Steps between held-out evaluations, metrics rows and checkpoints.
    #[arg(long, default_value_t = 10_000)]
    eval_every: usize,
    /// Held-out episodes per evaluation during training.
    #[arg(long, default_value_t = 50)]
    eval_episodes: usize,
    /// Held-out episodes of the final evaluation.
    #[arg(long, default_value_t = 1000)]
    final_episodes: usize,
    /// Run directory (default: runs/<algo>-<preset>-seed<seed>, numbered -2, -3, … if taken);
    /// an existing run directory is never overwritten.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in this directory from its checkpoint (other flags are ignored).
    #[arg(long)]
    resume: Option<PathBuf>,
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
    /// World file; the built-in world if omitted.
    #[arg(long)]
    world: Option<PathBuf>,
    /// Held-out episodes.
    #[arg(long, default_value_t = 1000)]
    episodes: usize,
    /// Evaluation seed (selects the held-out episodes).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct ExportArgs {
    /// Run directory holding checkpoint.bin.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Write int8 weights with per-row scales instead of f32.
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
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Network widths.
    #[arg(long, value_enum, default_value = "compact")]
    preset: PresetName,
    /// World file; the built-in world if omitted.
    #[arg(long)]
    world: Option<PathBuf>,
    /// Environment steps per run.
    #[arg(long, default_value_t = 300_000)]
    steps: usize,
    /// Held-out episodes of each final evaluation.
    #[arg(long, default_value_t = 1000)]
    final_episodes: usize,
    /// Threads per run.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Output directory (one run directory per algorithm and seed, plus the comparison).
    #[arg(long, default_value = "runs/compare")]
    out: PathBuf,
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
    wall_seconds: f64,
    world: String,
    /// Final evaluation of the f32 weight file through itd3-embedded.
    f32: EvalReport,
    /// The same for the int8 file.
    int8: EvalReport,
}

fn load_world(path: &Option<PathBuf>) -> Result<WorldConfig, RunError> {
    Ok(match path {
        Some(p) => WorldConfig::from_path(p)?,
        None => WorldConfig::default(),
    })
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        None => train(TrainArgs::default()).map(|_| ()),
        Some(Command::Train(a)) => train(a).map(|_| ()),
        Some(Command::Eval(a)) => eval(a),
        Some(Command::Export(a)) => export(a),
        Some(Command::Compare(a)) => compare(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn percent(x: f64) -> String {
    format!("{:.1} %", 100.0 * x)
}

/// Trains (or resumes) a run; returns its directory and final report.
fn train(args: TrainArgs) -> Result<(RunDir, EvalReport), RunError> {
    let (dir, cfg, checkpoint) = match &args.resume {
        Some(d) => {
            let dir = RunDir(d.clone());
            let cfg = read_config(&dir.config())?;
            let ck = read_checkpoint(&dir.checkpoint())?;
            if ck.config != cfg {
                return Err(RunError::Run(format!(
                    "{} does not match the checkpoint's configuration",
                    dir.config().display()
                )));
            }
            (dir, cfg, Some(ck))
        }
        None => {
            let world = load_world(&args.world)?;
            let mut cfg = RunConfig::new(args.algo, args.preset, world);
            cfg.threads = args.threads.max(1);
            cfg.final_eval_episodes = args.final_episodes;
            cfg.train.total_steps = args.steps;
            cfg.train.seed = args.seed;
            cfg.train.eval_every = args.eval_every.max(1);
            cfg.train.eval_episodes = args.eval_episodes;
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
            let dir = create_run_dir(&out)?;
            write_config(&dir.config(), &cfg)?;
            (dir, cfg, None)
        }
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.threads)
        .build()
        .map_err(|e| RunError::Run(format!("cannot start {} threads: {e}", cfg.threads)))?;
    pool.install(|| run_training(&dir, &cfg, checkpoint, args.quiet))
        .map(|report| (dir, report))
}

fn run_training(
    dir: &RunDir,
    cfg: &RunConfig,
    checkpoint: Option<Checkpoint>,
    quiet: bool,
) -> Result<EvalReport, RunError> {
    let world = NavWorld::new(cfg.world.clone())?;
    let mut agent = AnyAgent::new(cfg, obs_dim(&cfg.world));
    let (replay, state) = match checkpoint {
        Some(ck) => {
            agent.restore(ck.agent).map_err(RunError::Run)?;
            (Some(ck.replay), ck.state)
        }
        None => (None, LoopState::default()),
    };
    let mut trainer = Trainer::new(cfg.train, agent, world, replay, state);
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
    println!(
        "training {} ({}) for {} steps on world `{}` → {}",
        cfg.algo.name(),
        cfg.preset.preset().name(),
        cfg.train.total_steps,
        cfg.world.name,
        dir.0.display()
    );
    while !trainer.finished() {
        let row = trainer.step();
        if trainer.state.step % 100 == 0 {
            bar.set_position(trainer.state.step as u64);
        }
        if let Some(row) = row {
            bar.set_message(format!(
                "held-out success {}",
                percent(row.eval.success_rate)
            ));
            if quiet {
                log_row(&row);
            }
            write_metrics(&dir.metrics(), &trainer.state.metrics)?;
            let ck = Checkpoint {
                config: cfg.clone(),
                agent: trainer.agent.snapshot(),
                state: trainer.state.clone(),
                replay: trainer.replay.clone(),
            };
            write_checkpoint(&dir.checkpoint(), &ck)?;
        }
    }
    bar.finish_and_clear();
    let wall = trainer.wall_seconds();
    finish_run(dir, cfg, &trainer.agent, &trainer.state.metrics, wall)
}

fn log_row(r: &MetricsRow) {
    println!(
        "step {:>8}  success {:>6}  collision {:>6}  timeout {:>6}  return {:>8.1}  critic loss {:.3}  Q {:.2}  {:.0} s",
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
    agent: &AnyAgent,
    rows: &[MetricsRow],
    wall: f64,
) -> Result<EvalReport, RunError> {
    let obs = cfg.world.obs_spec();
    export_both(agent, &obs, dir)?;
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
    let mut policy = itd3_train::run::RuntimePolicy::load(&bytes, &obs)?;
    let mut traces: Vec<EpisodeTrace> = Vec::new();
    evaluate(&mut policy, &mut env, 6, 0, |k, w, outcome| {
        if traces.len() <= k {
            traces.push(EpisodeTrace::begin(w));
        } else {
            traces[k].record(w);
            traces[k].outcome = outcome;
        }
    });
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
        wall_seconds: wall,
        world: cfg.world.name.clone(),
        f32: f32_report,
        int8: int8_report,
    };
    let json = serde_json::to_string_pretty(&report).unwrap_or_default();
    itd3_train::run::write_atomic(&dir.0.join("report.json"), json.as_bytes())?;
    let md = format!(
        "# {} ({}) on `{}`, seed {}\n\n{} steps in {:.0} s of training.\n\nHeld-out evaluation over {} episodes, through itd3-embedded:\n\n\
| encoding | success | collision | timeout | collision + timeout | mean steps to goal |\n|---|---:|---:|---:|---:|---:|\n\
| f32 | {} | {} | {} | {} | {} |\n| int8 | {} | {} | {} | {} | {} |\n\nPaper (ROS2/Gazebo, 100 episodes): 93.14 % success, 6.84 % collision incl. timeouts, 12.91 steps.\n",
        report.algo, cfg.preset.preset().name(), report.world, report.seed, report.steps, wall, n,
        percent(f32_report.success_rate), percent(f32_report.collision_rate), percent(f32_report.timeout_rate),
        percent(f32_report.collision_or_timeout_rate), steps_str(f32_report.mean_steps_to_goal),
        percent(int8_report.success_rate), percent(int8_report.collision_rate), percent(int8_report.timeout_rate),
        percent(int8_report.collision_or_timeout_rate), steps_str(int8_report.mean_steps_to_goal),
    );
    itd3_train::run::write_atomic(&dir.0.join("report.md"), md.as_bytes())?;
    println!("\n{md}");
    println!("run directory: {}", dir.0.display());
    println!(
        "  weights: {} and {}",
        dir.weights(Encoding::F32).display(),
        dir.weights(Encoding::Int8).display()
    );
    println!(
        "  metrics: {}; report: report.json, report.md",
        dir.metrics().display()
    );
    for p in &plots {
        println!("  plot: {}", p.display());
    }
    Ok(f32_report)
}

fn steps_str(s: Option<f64>) -> String {
    s.map(|v| format!("{v:.1}")).unwrap_or_else(|| "–".into())
}

fn eval(args: EvalArgs) -> Result<(), RunError> {
    let world = load_world(&args.world)?;
    let bytes = std::fs::read(&args.weights).map_err(|source| RunError::Io {
        what: "cannot read weight file",
        path: args.weights.display().to_string(),
        source,
    })?;
    let r = evaluate_file(&bytes, &world, args.episodes, args.seed)?;
    if args.json {
        let j = EvalJson {
            success_rate: r.success_rate,
            collision_rate: r.collision_rate,
            timeout_rate: r.timeout_rate,
            mean_steps_to_goal: r.mean_steps_to_goal,
            episodes: r.episodes,
        };
        println!("{}", serde_json::to_string(&j).unwrap_or_default());
    } else {
        println!(
            "{} held-out episodes on `{}`: success {}, collision {}, timeout {} (collision + timeout {}), mean steps to goal {}",
            r.episodes,
            world.name,
            percent(r.success_rate),
            percent(r.collision_rate),
            percent(r.timeout_rate),
            percent(r.collision_or_timeout_rate),
            steps_str(r.mean_steps_to_goal)
        );
    }
    Ok(())
}

fn export(args: ExportArgs) -> Result<(), RunError> {
    let dir = RunDir(args.checkpoint.clone());
    let ck = read_checkpoint(&dir.checkpoint())?;
    let mut agent = AnyAgent::new(&ck.config, obs_dim(&ck.config.world));
    agent.restore(ck.agent).map_err(RunError::Run)?;
    let enc = if args.int8 {
        Encoding::Int8
    } else {
        Encoding::F32
    };
    let bytes = weight_file(&agent, &ck.config.world.obs_spec(), enc)
        .map_err(|e| RunError::Weights(e.to_string()))?;
    itd3_train::run::write_atomic(&args.out, &bytes)?;
    println!(
        "wrote {} ({} bytes, {:?})",
        args.out.display(),
        bytes.len(),
        enc
    );
    Ok(())
}

fn compare(args: CompareArgs) -> Result<(), RunError> {
    let started = Instant::now();
    let mut table = String::from(
        "| algorithm | seeds | success | collision | timeout | mean steps to goal |\n|---|---:|---:|---:|---:|---:|\n",
    );
    // per algorithm, per seed: (step, held-out success) points
    type SeedCurves = Vec<Vec<(f64, f64)>>;
    let mut curves_data: Vec<(Algo, SeedCurves)> = Vec::new();
    for &algo in &args.algos {
        let mut reports = Vec::new();
        let mut runs = Vec::new();
        for seed in 0..args.seeds {
            let out = args.out.join(format!("{}-seed{seed}", algo.name()));
            let t = TrainArgs {
                algo,
                preset: args.preset,
                world: args.world.clone(),
                steps: args.steps,
                seed,
                threads: args.threads,
                final_episodes: args.final_episodes,
                out: Some(out.clone()),
                quiet: true,
                ..TrainArgs::default()
            };
            let (dir, report) = match read_config(&out.join("config.toml")) {
                Ok(_) if out.join("report.json").exists() => {
                    // a finished run from an earlier compare: reuse it
                    let dir = RunDir(out.clone());
                    let bytes = std::fs::read(dir.weights(Encoding::F32)).map_err(|source| {
                        RunError::Io {
                            what: "cannot read",
                            path: out.display().to_string(),
                            source,
                        }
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
            let ck = read_checkpoint(&dir.checkpoint())?;
            runs.push(
                ck.state
                    .metrics
                    .iter()
                    .map(|r| (r.step as f64, r.eval.success_rate))
                    .collect(),
            );
            reports.push(report);
        }
        let stat = |f: fn(&EvalReport) -> f64| {
            let v: Vec<f64> = reports.iter().map(f).collect();
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>()
                / (v.len().max(2) - 1) as f64)
                .sqrt();
            format!("{:.1} ± {:.1} %", 100.0 * mean, 100.0 * sd)
        };
        let steps: Vec<f64> = reports
            .iter()
            .filter_map(|r| r.mean_steps_to_goal)
            .collect();
        let mean_steps = if steps.is_empty() {
            "–".into()
        } else {
            format!("{:.1}", steps.iter().sum::<f64>() / steps.len() as f64)
        };
        table.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            algo.name(),
            reports.len(),
            stat(|r| r.success_rate),
            stat(|r| r.collision_rate),
            stat(|r| r.timeout_rate),
            mean_steps
        ));
        curves_data.push((algo, runs));
    }
    let curves: Vec<Curve<'_>> = curves_data
        .iter()
        .map(|(a, runs)| Curve {
            label: a.name(),
            runs: runs.clone(),
        })
        .collect();
    std::fs::create_dir_all(&args.out).map_err(|source| RunError::Io {
        what: "cannot create",
        path: args.out.display().to_string(),
        source,
    })?;
    let plot = draw_curves(
        &args.out,
        "success_curves",
        "Held-out success rate (mean, min-max over seeds)",
        &curves,
    )
    .map_err(RunError::Run)?;
    let md = format!(
        "{table}\n{} steps per run, {} held-out episodes each; {:.0} s in all.\n",
        args.steps,
        args.final_episodes,
        started.elapsed().as_secs_f64()
    );
    itd3_train::run::write_atomic(&args.out.join("comparison.md"), md.as_bytes())?;
    println!("{md}\nplot: {}", plot.display());
    Ok(())
}

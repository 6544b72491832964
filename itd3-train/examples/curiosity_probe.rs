//! Which transitions does ITD3's curiosity bonus pay for? Loads a run's checkpoint, drives
//! its current policy (no exploration noise) through held-out episodes of a world, and puts
//! every transition `(s, a, s')` through the checkpoint's encoder and predictor: the
//! prediction error `e = ‖P(E(s), a) − E(s')‖²` and the bonus `β e / (M + 1e-8)` it would earn
//! with the checkpoint's normaliser `M` (docs/design.md §4). Prints both by turn rate `|ω|` and
//! by forward speed, and the share of all bonus each bin collects:
//! `cargo run -p itd3-train --release --example curiosity_probe -- RUN_DIR [WORLD] [episodes]`
//! (`WORLD` a world file or `default`, the run's own world if omitted).
use itd3_train::env::world::{NavWorld, WorldConfig};
use itd3_train::env::{Env, Outcome};
use itd3_train::rl::agent::Policy;
use itd3_train::rl::core::{Networks, Weights, INTRINSIC_EPS};
use itd3_train::rl::replay::Batch;
use itd3_train::rl::seeds::eval_episode;
use itd3_train::run::{read_checkpoint, AnyAgent};

/// Bins of an action component's magnitude in `[0, 1]`.
const BINS: [f32; 5] = [0.0, 0.25, 0.5, 0.75, 1.0001];

fn main() {
    let mut args = std::env::args().skip(1);
    let run = std::path::PathBuf::from(args.next().expect("run directory"));
    let world_arg = args.next();
    let episodes: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(100);
    let ck = read_checkpoint(&run.join("checkpoint.bin")).expect("checkpoint");
    let world_cfg = match world_arg.as_deref() {
        None => ck.config.world.clone(),
        Some(p) => WorldConfig::from_name_or_path(std::path::Path::new(p)).expect("world"),
    };
    let mut world = NavWorld::new(world_cfg).expect("world");
    let (n, m) = (world.obs_dim(), 2);
    let mut agent = AnyAgent::new(&ck.config, n);
    let beta = ck.config.agent.beta;
    agent.restore(ck.agent).expect("restore");
    let AnyAgent::Itd3(mut itd3) = agent else {
        panic!("a TD3 run has no curiosity bonus");
    };

    // every transition of the held-out episodes, as the policy drives them
    let (mut s, mut a, mut s2) = (Vec::new(), Vec::new(), Vec::new());
    let mut obs = vec![0.0; n];
    let mut act = [0.0f32; 2];
    let mut outcomes = [0usize; 3];
    // each transition's forward speed and turn rate as shares of the robot's largest, through
    // the scaling the world steps with
    let bounds = world.obs_spec().bounds;
    let mut speeds: Vec<[f32; 2]> = Vec::new();
    for k in 0..episodes {
        world.reset(eval_episode(0, k), &mut obs);
        loop {
            itd3.act(&obs, &mut act);
            s.extend_from_slice(&obs);
            a.extend_from_slice(&act);
            let v = bounds.scale(act);
            speeds.push([
                v.linear.abs() / bounds.max_linear,
                v.angular.abs() / bounds.max_angular,
            ]);
            let step = world.step(&act, &mut obs);
            s2.extend_from_slice(&obs);
            match step.outcome {
                Outcome::Running => continue,
                Outcome::Goal => outcomes[0] += 1,
                Outcome::Collision => outcomes[1] += 1,
                Outcome::Timeout => outcomes[2] += 1,
            }
            break;
        }
    }
    let total = a.len() / m;

    // the prediction error of each, in batches of 256 (column-major, as the replay samples)
    let rows = 256;
    let nets = &itd3.nets;
    let mut tapes = nets.tapes(rows);
    let latent = &itd3
        .latent
        .as_ref()
        .expect("ITD3 has latent networks")
        .params;
    let w = Weights {
        latent,
        actor: &itd3.actor.params,
        critics: [&itd3.critics[0].params, &itd3.critics[1].params],
    };
    let mut batch = Batch::new(rows, n, m);
    let mut err = vec![0.0f32; rows];
    let mut errors = Vec::with_capacity(total);
    for start in (0..total).step_by(rows) {
        for b in 0..rows {
            // the last batch repeats its final transition to fill up; only `total` are kept
            let i = (start + b).min(total - 1);
            for j in 0..n {
                batch.obs[j * rows + b] = s[i * n + j];
                batch.next_obs[j * rows + b] = s2[i * n + j];
            }
            for j in 0..m {
                batch.act[j * rows + b] = a[i * m + j];
            }
        }
        nets.latents(&w, &batch, &mut tapes, &mut err);
        errors.extend_from_slice(&err[..rows.min(total - start)]);
    }
    // the update's own bonus: β e / (M + ε)
    let denom = itd3.intrinsic_max + INTRINSIC_EPS;
    let bonus: Vec<f32> = errors.iter().map(|&e| beta * (e / denom)).collect();
    let all: f64 = bonus.iter().map(|&b| b as f64).sum();
    println!(
        "{} episodes, {total} transitions (goal {}, collision {}, timeout {}); normaliser M {:.3e}, β {beta}; mean error {:.3e}, mean bonus {:.3e}, largest {:.3e}",
        episodes,
        outcomes[0],
        outcomes[1],
        outcomes[2],
        itd3.intrinsic_max,
        errors.iter().map(|&e| e as f64).sum::<f64>() / total as f64,
        all / total as f64,
        bonus.iter().fold(0.0f32, |x, &b| x.max(b)),
    );
    for (name, col) in [("|ω| (turn rate)", 1), ("|v| (forward)", 0)] {
        println!("{name:<16} transitions   mean error   mean bonus   share of bonus");
        for k in 0..BINS.len() - 1 {
            let (lo, hi) = (BINS[k], BINS[k + 1]);
            let picked: Vec<usize> = (0..total)
                .filter(|&i| (lo..hi).contains(&speeds[i][col]))
                .collect();
            let c = picked.len().max(1) as f64;
            let e: f64 = picked.iter().map(|&i| errors[i] as f64).sum::<f64>() / c;
            let b: f64 = picked.iter().map(|&i| bonus[i] as f64).sum::<f64>();
            println!(
                "  {lo:.2}–{:.2}      {:>7} {:>5.1} %  {e:>10.3e}   {:>10.3e}   {:>6.1} %",
                hi.min(1.0),
                picked.len(),
                100.0 * picked.len() as f64 / total as f64,
                b / c,
                100.0 * b / all.max(1e-30),
            );
        }
    }
}

//! Host-side inference parity: the trainer's own forward pass (faer) and the no_std runtime
//! (`itd3-embedded`, reading the exported weight file in place) compute the same actions.

use itd3_core::{Encoding, History, LidarScan, ObsSpec, Pose2};
use itd3_embedded::Policy as Runtime;
use itd3_train::env::world::NavWorld;
use itd3_train::env::Env;
use itd3_train::rl::agent::{Agent, Policy};
use itd3_train::rl::itd3::{Itd3, Itd3Config};
use itd3_train::rl::replay::Batch;
use itd3_train::rl::td3::{Td3, Td3Config};
use itd3_train::run::export::{weight_file, Exportable};
use nalgebra::Point2;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// Largest |action difference| accepted between trainer and runtime for f32 files: the same
/// maths summed in another order (faer's blocked products against the runtime's dot products),
/// so the gap is rounding amplified by the network's gain. On the shipped ITD3 compact file the
/// median is 6e-8 (about one ulp of the action) and the largest 1.03e-5, over 10,000 states;
/// 2e-5 is 1e-5 rad/s of turn rate on a robot, far below anything its motors resolve.
const F32_TOLERANCE: f32 = 2e-5;
/// Scratch big enough for any preset.
type AnyRuntime = Runtime<'static, 8192>;

fn compact_td3() -> Td3Config {
    Td3Config {
        hidden: 64,
        batch_size: 64,
        ..Td3Config::default()
    }
}

/// Moves an agent's weights away from their initialisation with a few random-batch updates.
fn train_a_little(agent: &mut impl Agent, obs_dim: usize) {
    let mut rng = StdRng::seed_from_u64(5);
    let mut b = Batch::new(agent.batch_size(), obs_dim, 2);
    for _ in 0..30 {
        for v in [&mut b.obs, &mut b.act, &mut b.rew, &mut b.next_obs] {
            v.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
        }
        agent.update(&b);
    }
}

/// 10,000 observations from real episodes (a wandering policy in the default world) plus
/// adversarial sensor readings pushed through the `itd3-core` pipeline.
fn observations(spec: &ObsSpec) -> Vec<Vec<f32>> {
    let mut world = NavWorld::default_world();
    let mut obs = vec![0.0; world.obs_dim()];
    let mut rng = StdRng::seed_from_u64(1);
    let mut out = Vec::new();
    let mut seed = 0;
    world.reset(seed, &mut obs);
    while out.len() < 10_000 {
        out.push(obs.clone());
        let a = [rng.random_range(-0.2..1.0), rng.random_range(-1.0..1.0)];
        if world.step(&a, &mut obs).done() {
            seed += 1;
            world.reset(seed, &mut obs);
        }
    }
    let pose = Pose2::new(1.0, 1.0, 0.3);
    let scans: [Vec<f32>; 5] = [
        vec![f32::INFINITY; 360],
        vec![f32::NAN; 360],
        (0..720)
            .map(|i| if i % 3 == 0 { f32::NAN } else { -1.0 })
            .collect(),
        vec![0.0; 24],
        vec![],
    ];
    for ranges in &scans {
        let scan = LidarScan {
            ranges,
            angle_min: -1.0,
            angle_increment: std::f32::consts::TAU / ranges.len().max(1) as f32,
        };
        for goal in [
            pose.position,
            Point2::new(f32::NAN, 0.0),
            Point2::new(30.0, -40.0),
        ] {
            for prev in [[0.0, 0.0], [f32::INFINITY, -7.0]] {
                let mut o = vec![0.0; spec.obs_dim()];
                spec.observe(&scan, &pose, goal, &History::with_prev_action(prev), &mut o)
                    .unwrap();
                out.push(o);
            }
        }
    }
    out
}

fn max_action_error(agent: &mut dyn Policy, runtime: &mut AnyRuntime, obs: &[Vec<f32>]) -> f32 {
    let mut worst = 0.0f32;
    let mut a = [0.0f32; 2];
    for o in obs {
        agent.act(o, &mut a);
        let r = runtime.act(o);
        for (x, y) in a.iter().zip(r.normalized) {
            assert!(y.is_finite() && y.abs() <= 1.0);
            worst = worst.max((x - y).abs());
        }
    }
    worst
}

fn check<A: Agent + Exportable>(mut agent: A, name: &str) {
    let spec = ObsSpec::DEFAULT;
    train_a_little(&mut agent, spec.obs_dim());
    let obs = observations(&spec);
    let f32_file: &'static [u8] = Box::leak(
        weight_file(&agent, &spec, Encoding::F32)
            .unwrap()
            .into_boxed_slice(),
    );
    let mut runtime = AnyRuntime::new_expecting(f32_file, &agent.model_spec(), &spec).unwrap();
    let err = max_action_error(&mut agent, &mut runtime, &obs);
    println!(
        "{name}: f32 max |Δaction| over {} observations = {err:e}",
        obs.len()
    );
    assert!(err <= F32_TOLERANCE, "{name}: f32 parity {err}");
    let i8_file: &'static [u8] = Box::leak(
        weight_file(&agent, &spec, Encoding::Int8)
            .unwrap()
            .into_boxed_slice(),
    );
    let mut runtime = AnyRuntime::new(i8_file).unwrap();
    let err = max_action_error(&mut agent, &mut runtime, &obs);
    println!("{name}: int8 max |Δaction| = {err:e}");
    assert!(err < 0.2, "{name}: int8 error {err}");
}

#[test]
fn td3_compact_parity() {
    check(Td3::new(29, 2, compact_td3(), 3, 1), "td3 compact");
}

#[test]
fn itd3_compact_parity() {
    let cfg = Itd3Config {
        td3: compact_td3(),
        latent: 64,
        ..Itd3Config::default()
    };
    check(Itd3::new(29, 2, cfg, 4, 1), "itd3 compact");
}

#[test]
fn itd3_paper_parity() {
    let cfg = Itd3Config {
        td3: Td3Config {
            batch_size: 32,
            ..Td3Config::default()
        },
        ..Itd3Config::default()
    };
    check(Itd3::new(29, 2, cfg, 6, 1), "itd3 paper");
}

#[test]
fn runtime_refuses_another_sensor_setup_and_too_little_scratch() {
    let agent = Td3::new(29, 2, compact_td3(), 3, 1);
    let spec = ObsSpec::DEFAULT;
    let file: &'static [u8] = Box::leak(
        weight_file(&agent, &spec, Encoding::F32)
            .unwrap()
            .into_boxed_slice(),
    );
    let other = ObsSpec {
        max_range: 12.0,
        ..spec
    };
    assert!(matches!(
        AnyRuntime::new_expecting(file, &agent.model_spec(), &other),
        Err(itd3_embedded::Error::Weights(
            itd3_core::WeightError::ObsSpecMismatch
        ))
    ));
    assert!(matches!(
        Runtime::<'static, 16>::new(file),
        Err(itd3_embedded::Error::ScratchTooSmall { .. })
    ));
}

/// Largest |action difference| accepted for int8 files between the runtime's int8 kernel and
/// the trainer's forward pass on the dequantised weights (same maths, other rounding order).
const INT8_REFERENCE_TOLERANCE: f32 = 1e-4;

/// Every file in `weights/`: the trainer's networks rebuilt from the file, against the runtime
/// reading it in place, on the same 10,030 observations.
#[test]
fn every_shipped_weight_file_matches_the_trainer() {
    let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../weights");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "itd3"))
        .collect();
    files.sort();
    assert!(
        files.len() >= 4,
        "shipped weight files in {}",
        dir.display()
    );
    for path in files {
        let bytes: &'static [u8] = Box::leak(std::fs::read(&path).unwrap().into_boxed_slice());
        let header = itd3_core::WeightFile::decode(bytes).unwrap().header;
        let mut reference = itd3_train::run::export::policy_from_file(bytes).unwrap();
        let mut runtime = AnyRuntime::new(bytes).unwrap();
        let err = max_action_error(&mut *reference, &mut runtime, &observations(&header.obs));
        let tolerance = match header.encoding {
            Encoding::F32 => F32_TOLERANCE,
            Encoding::Int8 => INT8_REFERENCE_TOLERANCE,
        };
        println!("{}: max |Δaction| = {err:e}", path.display());
        assert!(err <= tolerance, "{}: {err} > {tolerance}", path.display());
    }
}

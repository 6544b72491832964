//! Every weight file in `weights/` has golden vectors next to it, and the runtime reproduces
//! them bit for bit. `ITD3_BLESS=1 cargo test -p itd3-tests --test golden` rewrites them.

use std::path::PathBuf;

use itd3_core::{History, LidarScan, ObsSpec, Pose2};
use itd3_embedded::Policy;
use itd3_tests::Golden;
use itd3_train::env::world::NavWorld;
use itd3_train::env::Env;
use nalgebra::Point2;

fn weights_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../weights")
}

/// 48 observations from default-world episodes and 16 adversarial ones.
fn observations(spec: &ObsSpec) -> Vec<Vec<f32>> {
    let mut world = NavWorld::default_world();
    let mut obs = vec![0.0; world.obs_dim()];
    let mut out = Vec::new();
    for seed in 0..8u64 {
        world.reset(seed, &mut obs);
        for k in 0..6 {
            out.push(obs.clone());
            world.step(&[0.5, (k as f32 * 0.3).sin()], &mut obs);
        }
    }
    let pose = Pose2::new(2.0, 3.0, 1.0);
    for (i, ranges) in [
        vec![f32::INFINITY; 360],
        vec![f32::NAN; 720],
        vec![-1.0; 24],
        vec![0.05; 360],
    ]
    .iter()
    .enumerate()
    {
        let scan = LidarScan {
            ranges,
            angle_min: 0.0,
            angle_increment: std::f32::consts::TAU / ranges.len() as f32,
        };
        for goal in [
            pose.position,
            Point2::new(9.0, 9.0),
            Point2::new(f32::NAN, 1.0),
            Point2::new(2.5, 3.0 + i as f32),
        ] {
            let mut o = vec![0.0; spec.obs_dim()];
            spec.observe(
                &scan,
                &pose,
                goal,
                &History::with_prev_action([0.3, -0.2]),
                &mut o,
            )
            .unwrap();
            out.push(o);
        }
    }
    out
}

#[test]
fn runtime_reproduces_the_golden_vectors_of_every_shipped_file() {
    let bless = std::env::var("ITD3_BLESS").is_ok();
    let mut files = 0;
    for entry in std::fs::read_dir(weights_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("itd3") {
            continue;
        }
        files += 1;
        let bytes = std::fs::read(&path).unwrap();
        let mut policy =
            Policy::<'_, 8192>::new(&bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let golden_path = path.with_extension("golden");
        if bless {
            let spec = *policy.obs_spec();
            let vectors = observations(&spec).into_iter().map(|o| {
                let a = policy.act(&o).normalized;
                (o, a)
            });
            let g = Golden {
                obs_dim: spec.obs_dim(),
                vectors: vectors.collect(),
            };
            std::fs::write(&golden_path, g.to_bytes()).unwrap();
        }
        let g = Golden::from_bytes(&std::fs::read(&golden_path).unwrap()).expect("golden file");
        assert_eq!(g.vectors.len(), 64);
        for (o, a) in &g.vectors {
            let got = policy.act(o).normalized;
            assert_eq!(
                got.map(f32::to_bits),
                a.map(f32::to_bits),
                "{}",
                path.display()
            );
        }
    }
    assert!(files >= 1, "weights/ holds no weight file");
}

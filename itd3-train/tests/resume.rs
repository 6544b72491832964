//! `kill -9` in the middle of a training run, then `--resume`: the run ends with the same weight
//! files, byte for byte, as the same run left alone.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use itd3_train::env::world::WorldConfig;
use itd3_train::run::{read_checkpoint, Algo, PresetName, RunConfig};

fn itd3_train(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_itd3-train"));
    c.args(args).stdout(Stdio::null());
    c
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("itd3-kill-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn bytes(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn a_run_killed_with_sigkill_and_resumed_ends_with_the_same_weights() {
    let root = scratch("runs");
    let mut cfg = RunConfig::new(Algo::Itd3, PresetName::Compact, WorldConfig::default());
    cfg.threads = 2;
    cfg.final_eval_episodes = 5;
    cfg.agent.td3.hidden = 16;
    cfg.agent.td3.batch_size = 32;
    cfg.agent.latent = 8;
    cfg.train.total_steps = 20_000;
    cfg.train.warmup_steps = 300;
    cfg.train.eval_every = 1_000;
    cfg.train.eval_episodes = 2;
    let config = root.join("config.toml");
    std::fs::write(&config, toml::to_string(&cfg).unwrap()).unwrap();
    let config = config.to_str().unwrap();

    let straight = root.join("straight");
    let s = straight.to_str().unwrap();
    assert!(
        itd3_train(&["train", "--config", config, "--out", s, "--quiet"])
            .status()
            .unwrap()
            .success()
    );

    // the same run, killed a moment after its first checkpoint
    let killed = root.join("killed");
    let k = killed.to_str().unwrap();
    let mut child = itd3_train(&["train", "--config", config, "--out", k, "--quiet"])
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !killed.join("checkpoint.bin").exists() {
        assert!(start.elapsed() < Duration::from_secs(120), "no checkpoint");
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(50));
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert!(
        !killed.join("report.json").exists(),
        "the run finished before it could be killed"
    );
    let at = read_checkpoint(&killed.join("checkpoint.bin"))
        .unwrap()
        .state
        .step;
    assert!(
        at < cfg.train.total_steps,
        "killed at a checkpoint of step {at}"
    );
    assert!(itd3_train(&["train", "--resume", k, "--quiet"])
        .status()
        .unwrap()
        .success());

    for file in ["policy.itd3", "policy-int8.itd3"] {
        assert!(
            bytes(&straight.join(file)) == bytes(&killed.join(file)),
            "{file} differs after a kill past step {at} and a resume"
        );
    }
    let a = read_checkpoint(&straight.join("checkpoint.bin")).unwrap();
    let b = read_checkpoint(&killed.join("checkpoint.bin")).unwrap();
    assert_eq!(
        postcard::to_allocvec(&a.agent).unwrap(),
        postcard::to_allocvec(&b.agent).unwrap(),
        "final networks and optimiser states differ"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

//! What the probe examples share: their command line.

/// The command line's arguments without `--episodes N`, and `N` (1,000 if not given).
pub fn args_and_episodes() -> (Vec<String>, usize) {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut episodes = 1000;
    if let Some(i) = args.iter().position(|a| a == "--episodes") {
        episodes = args
            .get(i + 1)
            .and_then(|s| s.parse().ok())
            .expect("--episodes N");
        args.drain(i..i + 2);
    }
    (args, episodes)
}

//! Times TD3 or ITD3 updates at batch 256 without criterion's overhead:
//! `cargo run -p itd3-train --release --example update_probe -- [itd3|td3] [paper|compact] [threads] [gap_us] [search]`;
//! `gap_us` spins that long on the calling thread between updates (as the training loop's step
//! does), and only the updates are timed; `search` is the action search's number of candidates
//! (`train --action-search`, 0 unless given; the default command's is 8).
use itd3_train::rl::agent::Agent;
use itd3_train::rl::itd3::{Itd3, Itd3Config};
use itd3_train::rl::replay::Batch;
use itd3_train::rl::td3::Td3;
use std::time::Instant;

fn main() {
    let mut args = std::env::args().skip(1);
    let algo = args.next().unwrap_or_else(|| "itd3".into());
    let preset = args.next().unwrap_or_else(|| "compact".into());
    let threads: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(2);
    let gap =
        std::time::Duration::from_micros(args.next().and_then(|s| s.parse().ok()).unwrap_or(0));
    let search: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(0);
    let mut cfg = Itd3Config::default();
    cfg.td3.action_search = search;
    if preset == "compact" {
        cfg.td3.hidden = itd3_core::Preset::Compact.hidden();
        cfg.latent = itd3_core::Preset::Compact.latent();
    }
    let mut b = Batch::new(256, 29, 2);
    for (i, v) in b.obs.iter_mut().enumerate() {
        *v = ((i * 7) % 13) as f32 * 0.1 - 0.6;
    }
    b.next_obs.clone_from(&b.obs);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    pool.install(|| {
        let mut agent: Box<dyn Agent> = if algo == "td3" {
            Box::new(Td3::new(29, 2, cfg.td3, 0, threads))
        } else {
            Box::new(Itd3::new(29, 2, cfg, 0, threads))
        };
        let n = if preset == "compact" { 2000 } else { 200 };
        let mut timed = std::time::Duration::ZERO;
        for _ in 0..n {
            let t = Instant::now();
            agent.update(&b);
            timed += t.elapsed();
            let g = Instant::now();
            while g.elapsed() < gap {
                std::hint::spin_loop();
            }
        }
        let dt = timed.as_secs_f64() / n as f64;
        println!(
            "{algo} {preset}, action search {search}: {:.2} ms/update, {:.0} updates/s on {threads} thread(s)",
            dt * 1e3,
            1.0 / dt
        );
    });
}

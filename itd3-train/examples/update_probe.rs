//! Times TD3 updates at the paper's widths without criterion's overhead:
//! `cargo run -p itd3-train --release --example update_probe -- [threads]`.
use itd3_train::agent::Agent;
use itd3_train::replay::Batch;
use itd3_train::td3::{Td3, Td3Config};
use std::time::Instant;

fn main() {
    let threads = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let mut b = Batch::new(256, 29, 2);
    for (i, v) in b.obs.iter_mut().enumerate() {
        *v = ((i * 7) % 13) as f32 * 0.1 - 0.6;
    }
    b.next_obs.clone_from(&b.obs);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    pool.install(|| {
        let mut agent = Td3::new(29, 2, Td3Config::default(), 0, threads);
        let t = Instant::now();
        for _ in 0..500 {
            agent.update(&b);
        }
        println!(
            "{:.2} ms/update on {threads} thread(s)",
            t.elapsed().as_secs_f64() / 500.0 * 1e3
        );
    });
}

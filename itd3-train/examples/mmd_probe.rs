use faer::Par;
use itd3_train::nn::{mean_bandwidth, mmd2_backward, mmd2_forward, MmdTape};
use std::time::Instant;
fn main() {
    let (b, d) = (256, 64);
    let x: Vec<f32> = (0..b * d).map(|i| ((i * 7) % 13) as f32 * 0.1).collect();
    let y: Vec<f32> = (0..b * d).map(|i| ((i * 5) % 11) as f32 * 0.1).collect();
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let par = if threads == 1 {
            Par::Seq
        } else {
            Par::rayon(threads)
        };
        pool.install(|| {
            let mut t = MmdTape::new(b);
            let (mut dx, mut dy) = (vec![0.0; b * d], vec![0.0; b * d]);
            let n = 2000;
            let (mut tf, mut tb) = (0.0, 0.0);
            for _ in 0..n {
                let s = Instant::now();
                let h = mean_bandwidth(&x, &y, b);
                mmd2_forward(&x, &y, d, h, &mut t, par);
                let m = Instant::now();
                mmd2_backward(&x, &y, d, &mut t, 1.0, &mut dx, &mut dy, par);
                let e = Instant::now();
                tf += (m - s).as_secs_f64();
                tb += (e - m).as_secs_f64();
            }
            println!(
                "threads {threads}: forward {:.0} µs backward {:.0} µs",
                tf / n as f64 * 1e6,
                tb / n as f64 * 1e6
            );
        });
    }
}

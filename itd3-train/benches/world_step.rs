//! Throughput of one `step` of the built-in worlds (ray casts, collision, reward, observation
//! through `bin_scan`), with the default 360-ray LiDAR and with one ray per bin (24), and of
//! the LiDAR cast alone, culled against brute force, and of an episode's reset with the
//! straight-line and the geodesic progress reward (the latter marches a distance field).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use itd3_core::Pose2;
use itd3_train::env::world::{Lidar, NavWorld, ProgressMetric, WorldConfig};
use itd3_train::env::Env;
use std::hint::black_box;

fn bench_world(c: &mut Criterion, name: &str, config: WorldConfig) {
    let mut world = NavWorld::new(config).expect("a built-in world is valid");
    let mut obs = vec![0.0; world.obs_dim()];
    let mut seed = 0;
    world.reset(seed, &mut obs);
    let mut k = 0u32;
    let mut group = c.benchmark_group("world");
    group.throughput(Throughput::Elements(1));
    group.bench_function(name, |b| {
        b.iter(|| {
            k = k.wrapping_add(1);
            // a wandering action so episodes end in all three ways
            let action = [0.8, ((k % 17) as f32 / 8.0) - 1.0];
            let step = world.step(black_box(&action), &mut obs);
            if step.done() {
                seed += 1;
                world.reset(seed, &mut obs);
            }
            black_box(step.reward)
        })
    });
    group.finish();
}

fn bench_step(c: &mut Criterion) {
    bench_world(c, "step_default_360_rays", WorldConfig::default());
    let mut sparse = WorldConfig::default();
    sparse.sensor.rays = sparse.sensor.beams;
    bench_world(c, "step_default_24_rays", sparse);
    bench_world(c, "step_generated_360_rays", WorldConfig::generated());
    let mut geodesic = WorldConfig::generated();
    geodesic.reward.progress_metric = ProgressMetric::Geodesic;
    bench_world(c, "step_generated_geodesic", geodesic);
}

/// One episode reset (layout, reachability, start and goal; the distance field with the
/// geodesic reward) on the default world and in generated rooms.
fn bench_reset(c: &mut Criterion) {
    let mut group = c.benchmark_group("reset");
    for (name, config) in [
        ("default", WorldConfig::default()),
        ("generated", WorldConfig::generated()),
    ] {
        for metric in [ProgressMetric::Straight, ProgressMetric::Geodesic] {
            let mut config = config.clone();
            config.reward.progress_metric = metric;
            let mut world = NavWorld::new(config).expect("a built-in world is valid");
            let mut obs = vec![0.0; world.obs_dim()];
            let mut seed = 0;
            group.bench_function(format!("{name}_{metric:?}").to_lowercase(), |b| {
                b.iter(|| {
                    seed += 1;
                    world.reset(black_box(seed), &mut obs)
                })
            });
        }
    }
    group.finish();
}

fn bench_cast(c: &mut Criterion) {
    let mut world = NavWorld::default_world();
    let mut obs = vec![0.0; world.obs_dim()];
    world.reset(5, &mut obs);
    let (walls, circles) = (world.walls().to_vec(), world.obstacles().to_vec());
    let pose = Pose2::new(3.0, 5.0, 0.4);
    let mut lidar = Lidar::new(360);
    let mut ranges = vec![0.0; 360];
    let mut group = c.benchmark_group("lidar_360");
    group.bench_function("culled", |b| {
        b.iter(|| lidar.cast(black_box(pose), &walls, &circles, 3.5, &mut ranges))
    });
    group.bench_function("brute_force", |b| {
        b.iter(|| lidar.cast_all(black_box(pose), &walls, &circles, 3.5, &mut ranges))
    });
    group.finish();
}

criterion_group!(benches, bench_step, bench_cast, bench_reset);
criterion_main!(benches);

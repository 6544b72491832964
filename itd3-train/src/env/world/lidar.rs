//! The simulated 2D LiDAR: `rays` returns per turn, evenly spaced counter-clockwise from straight
//! ahead, as a robot's driver hands them to `itd3_core::ObsSpec::bin_scan` (docs/design.md §1).
//!
//! Casting every ray against every shape costs `rays × shapes` intersection tests. Each shape is
//! instead tested only against the rays inside the angle it subtends from the sensor (plus one
//! ray of margin on each side), and shapes out of reach are skipped: the returns are the same,
//! bit for bit, as the brute-force cast ([`Lidar::cast_all`], checked in the tests).

use std::f32::consts::{PI, TAU};

use itd3_core::Pose2;
use nalgebra::{Point2, Vector2};

use super::shapes::{Circle, Segment};

/// Ray directions of one sensor and the scan they produce.
#[derive(Clone, Debug)]
pub struct Lidar {
    /// Unit directions in the robot frame, ray `k` at bearing `k · increment`.
    dirs: Vec<Vector2<f32>>,
    /// The same directions rotated to the world frame for the current pose.
    world_dirs: Vec<Vector2<f32>>,
    /// Bearing step between rays (rad).
    increment: f32,
}

impl Lidar {
    /// A sensor with `rays ≥ 1` returns per turn.
    pub fn new(rays: usize) -> Self {
        let increment = TAU / rays as f32;
        let dirs: Vec<_> = (0..rays)
            .map(|k| {
                let a = k as f32 * increment;
                Vector2::new(a.cos(), a.sin())
            })
            .collect();
        Self {
            world_dirs: dirs.clone(),
            dirs,
            increment,
        }
    }

    /// Bearing step between consecutive rays (rad); ray 0 points straight ahead.
    pub fn increment(&self) -> f32 {
        self.increment
    }

    fn aim(&mut self, heading: f32) {
        let (s, c) = heading.sin_cos();
        for (w, d) in self.world_dirs.iter_mut().zip(&self.dirs) {
            *w = Vector2::new(c * d.x - s * d.y, s * d.x + c * d.y);
        }
    }

    /// Casts every ray from `pose`: `ranges[k]` is the distance to the nearest surface along
    /// ray `k`, or `+∞` if nothing lies within `reach`.
    pub fn cast(
        &mut self,
        pose: Pose2,
        walls: &[Segment],
        circles: &[Circle],
        reach: f32,
        ranges: &mut [f32],
    ) {
        self.aim(pose.heading);
        ranges.fill(f32::INFINITY);
        let o = pose.position;
        for w in walls {
            let d = w.distance_to(o);
            if d > reach {
                continue;
            }
            let span = segment_span(w, o, d, pose.heading);
            self.sweep(span, reach, ranges, |dir| w.ray_hit(o, dir));
        }
        for c in circles {
            let v = c.center - o;
            let d = v.norm();
            if d - c.radius > reach {
                continue;
            }
            let span = circle_span(c, v, d, pose.heading);
            self.sweep(span, reach, ranges, |dir| c.ray_hit(o, dir));
        }
    }

    /// The reference cast: every ray against every shape (tests and benches compare with it).
    pub fn cast_all(
        &mut self,
        pose: Pose2,
        walls: &[Segment],
        circles: &[Circle],
        reach: f32,
        ranges: &mut [f32],
    ) {
        self.aim(pose.heading);
        let o = pose.position;
        for (r, &dir) in ranges.iter_mut().zip(&self.world_dirs) {
            let w = walls.iter().filter_map(|w| w.ray_hit(o, dir));
            let c = circles.iter().filter_map(|c| c.ray_hit(o, dir));
            let best = w.chain(c).fold(f32::INFINITY, f32::min);
            *r = if best <= reach { best } else { f32::INFINITY };
        }
    }

    /// Tests the rays of `span` (all rays for `None`) with `hit` and keeps each ray's nearest
    /// return within `reach`.
    fn sweep(
        &self,
        span: Option<(f32, f32)>,
        reach: f32,
        ranges: &mut [f32],
        hit: impl Fn(Vector2<f32>) -> Option<f32>,
    ) {
        let n = self.dirs.len();
        let (first, count) = match span {
            // one ray of margin each side: the exact test decides, the span only narrows it
            Some((start, width)) => {
                let first = (start / self.increment).floor() as i64 - 1;
                let last = ((start + width) / self.increment).ceil() as i64 + 1;
                (first, ((last - first + 1) as usize).min(n))
            }
            None => (0, n),
        };
        for j in 0..count {
            let k = (first + j as i64).rem_euclid(n as i64) as usize;
            if let Some(t) = hit(self.world_dirs[k]) {
                if t <= reach && t < ranges[k] {
                    ranges[k] = t;
                }
            }
        }
    }
}

/// Angle in `[0, 2π)` (`rem_euclid` can round up to 2π itself).
fn wrap_positive(a: f32) -> f32 {
    let a = a.rem_euclid(TAU);
    if a >= TAU {
        0.0
    } else {
        a
    }
}

/// The bearings (robot frame) a segment `distance` away subtends from `o`: `(start, width)`
/// counter-clockwise, or `None` when `o` is on it (every ray may hit).
fn segment_span(w: &Segment, o: Point2<f32>, distance: f32, heading: f32) -> Option<(f32, f32)> {
    if distance < 1e-4 {
        return None;
    }
    let (a, b) = (w.from - o, w.to - o);
    let ta = a.y.atan2(a.x) - heading;
    let tb = b.y.atan2(b.x) - heading;
    let delta = (tb - ta + PI).rem_euclid(TAU) - PI; // in [-π, π)
    let (start, width) = if delta >= 0.0 {
        (ta, delta)
    } else {
        (tb, -delta)
    };
    Some((wrap_positive(start), width))
}

/// The bearings (robot frame) a circle subtends from a point at offset `v = centre − point`,
/// `d = |v|`, or `None` when the point is inside it.
fn circle_span(c: &Circle, v: Vector2<f32>, d: f32, heading: f32) -> Option<(f32, f32)> {
    if d <= c.radius * 1.0001 + 1e-4 {
        return None;
    }
    let half = (c.radius / d).min(1.0).asin();
    let centre = v.y.atan2(v.x) - heading;
    Some((wrap_positive(centre - half), 2.0 * half))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    fn random_scene(rng: &mut StdRng) -> (Vec<Segment>, Vec<Circle>) {
        let walls = (0..8)
            .map(|_| {
                let a = [rng.random_range(0.0..10.0), rng.random_range(0.0..10.0)];
                let b = [rng.random_range(0.0..10.0), rng.random_range(0.0..10.0)];
                Segment::new(a, b)
            })
            .collect();
        let circles = (0..10)
            .map(|_| Circle {
                center: Point2::new(rng.random_range(0.0..10.0), rng.random_range(0.0..10.0)),
                radius: rng.random_range(0.02..0.6),
            })
            .collect();
        (walls, circles)
    }

    #[test]
    fn the_culled_cast_equals_the_brute_force_cast_bit_for_bit() {
        let mut rng = StdRng::seed_from_u64(3);
        for rays in [24, 360, 1000] {
            let mut lidar = Lidar::new(rays);
            let (mut fast, mut slow) = (vec![0.0; rays], vec![0.0; rays]);
            for _ in 0..300 {
                let (walls, circles) = random_scene(&mut rng);
                let pose = Pose2::new(
                    rng.random_range(0.0..10.0),
                    rng.random_range(0.0..10.0),
                    rng.random_range(-PI..PI),
                );
                let reach = rng.random_range(1.0..20.0);
                lidar.cast(pose, &walls, &circles, reach, &mut fast);
                lidar.cast_all(pose, &walls, &circles, reach, &mut slow);
                for (k, (f, s)) in fast.iter().zip(&slow).enumerate() {
                    assert_eq!(f.to_bits(), s.to_bits(), "ray {k} of {rays} at {pose:?}");
                }
            }
        }
    }

    #[test]
    fn a_ray_straight_ahead_sees_a_wall_at_its_distance() {
        let mut lidar = Lidar::new(360);
        let wall = [Segment::new([2.0, -1.0], [2.0, 1.0])];
        let mut r = vec![0.0; 360];
        lidar.cast(Pose2::new(0.0, 0.0, 0.0), &wall, &[], 10.0, &mut r);
        assert!((r[0] - 2.0).abs() < 1e-6);
        assert!(r[180].is_infinite());
        // turned left by 90°, the wall is to the right: ray 270
        lidar.cast(Pose2::new(0.0, 0.0, PI / 2.0), &wall, &[], 10.0, &mut r);
        assert!((r[270] - 2.0).abs() < 1e-5, "{}", r[270]);
    }
}

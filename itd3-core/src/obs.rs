//! The observation layout and the one pipeline that builds it, used by the simulator and by a
//! robot's firmware alike.
//!
//! Layout of the `beams + 5` floats, `beams + 8` with [`Memory::Traces`] (offsets given by
//! [`ObsSpec`]'s methods):
//!
//! | index        | content                                                         |
//! |--------------|-----------------------------------------------------------------|
//! | `0..B`       | LiDAR bins, range / `max_range`, in `[0, 1]`                    |
//! | `B`          | goal distance / `goal_distance_scale`, clipped to `[0, 1]`      |
//! | `B+1`, `B+2` | cos and sin of the goal bearing in the robot frame              |
//! | `B+3`, `B+4` | previous normalised action (linear, angular), in `[-1, 1]`      |
//! | `B+5`, `B+6` | with traces: moving averages of the linear and angular action   |
//! | `B+7`        | with traces: the goal distance's fall below its moving average  |
//!
//! Everything the observation remembers of earlier steps lives in one [`History`], which the
//! caller keeps from step to step and records each action into (docs/design.md §1).
//!
//! Bin `i` is centred on bearing `i · 2π/B` (counter-clockwise, bin 0 straight ahead) and takes
//! the **minimum** of the raw readings whose bearing rounds to it, so a 360- or 720-beam scan
//! reduces to `B` bins without losing the nearest obstacle.
//!
//! ## Sanitising rule (per raw reading, then per bin)
//! - NaN: an invalid return, ignored;
//! - negative or `-inf`: "too close to measure" (REP 117), reads as 0;
//! - beyond `max_range` or `+inf`: "nothing in range", reads as `max_range`;
//! - a reading whose bearing is not finite is ignored;
//! - a bin with no valid reading at all reads as 0: an unknown sector counts as blocked, the
//!   conservative choice for a robot.
//!
//! Non-finite goal coordinates read as "far away, straight ahead" (distance 1, bearing 0); a
//! goal at the robot's centre has bearing 0; a non-finite previous action reads as 0.

use core::f32::consts::TAU;

use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};

use crate::action::{clamp_unit, ActionBounds};
use crate::geometry::Pose2;

/// Observation settings; written into every weight file so that a robot with another sensor
/// setup is refused at load time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObsSpec {
    /// Number of LiDAR bins `B` the model sees (360° around the robot).
    pub beams: usize,
    /// LiDAR range (m): readings are truncated to it and divided by it.
    pub max_range: f32,
    /// Goal distances (m) are divided by this and clipped to 1.
    pub goal_distance_scale: f32,
    /// Velocity bounds the policy's normalised actions are scaled to.
    pub bounds: ActionBounds,
    /// The traces of the recent past the observation carries after its base features.
    pub memory: Memory,
}

/// Slow traces of the robot's recent past in the observation (docs/design.md §1): what a
/// policy without a map needs to tell that it has been turning on the spot, or making no
/// headway, for a while. Every trace is computed from what a robot already has (its own
/// actions and the goal distance), one update per control step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Memory {
    /// No traces: `beams + 5` features.
    None,
    /// Three traces after the base features: the exponential moving averages (factor `decay`
    /// per step) of the linear and of the angular action, and the fall of the goal distance
    /// below its own moving average, over `progress_scale` metres, clipped to `[-1, 1]`.
    Traces {
        /// Weight of the old average at each step, in `(0, 1)`: the time constant is
        /// `1 / (1 − decay)` control steps.
        decay: f32,
        /// Metres of fall below the average that read as 1.
        progress_scale: f32,
    },
}

impl Memory {
    /// The traces our runs train with: a time constant of 50 steps (5 s at 10 Hz) and 2.5 m,
    /// about the lag of the average behind a robot driving straight at 0.5 m/s.
    pub const TRACES: Self = Self::Traces {
        decay: 0.98,
        progress_scale: 2.5,
    };

    /// Number of observation features the traces take.
    pub const fn features(&self) -> usize {
        match self {
            Memory::None => 0,
            Memory::Traces { .. } => MEMORY_FEATURES,
        }
    }

    /// True if the parameters are usable: `0 < decay < 1`, `progress_scale` positive finite.
    pub fn is_valid(&self) -> bool {
        match *self {
            Memory::None => true,
            Memory::Traces {
                decay,
                progress_scale,
            } => decay > 0.0 && decay < 1.0 && progress_scale.is_finite() && progress_scale > 0.0,
        }
    }
}

/// Number of features [`Memory::Traces`] adds.
pub const MEMORY_FEATURES: usize = 3;

/// What the observation remembers of earlier steps: the previous action and the traces of
/// [`Memory`]. A controller keeps one, calls [`History::record`] with every action it sends,
/// and [`History::reset`] when a new goal begins an episode. Readings that are not finite
/// never enter it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct History {
    prev_action: [f32; 2],
    action_trace: [f32; 2],
    /// Moving average of the goal distance (m); meaningful once `recorded`.
    distance_trace: f32,
    recorded: bool,
}

impl History {
    /// The start of an episode: no previous action, no traces.
    pub const NEW: Self = Self {
        prev_action: [0.0; 2],
        action_trace: [0.0; 2],
        distance_trace: 0.0,
        recorded: false,
    };

    /// A history whose only content is a previous action (a memoryless policy's whole history).
    pub fn with_prev_action(prev_action: [f32; 2]) -> Self {
        Self {
            prev_action: [clamp_unit(prev_action[0]), clamp_unit(prev_action[1])],
            ..Self::NEW
        }
    }

    /// Forgets everything: a new episode (a new goal) begins.
    pub fn reset(&mut self) {
        *self = Self::NEW;
    }

    /// The previous normalised action, as the observation carries it.
    pub fn prev_action(&self) -> [f32; 2] {
        self.prev_action
    }

    /// Records the action sent at this step, with the goal (robot frame) of the observation
    /// it answered. Non-finite actions read as 0; a non-finite goal leaves the distance trace
    /// as it was.
    pub fn record(&mut self, spec: &ObsSpec, goal_in_robot: Vector2<f32>, action: [f32; 2]) {
        let action = [clamp_unit(action[0]), clamp_unit(action[1])];
        self.prev_action = action;
        let Memory::Traces { decay, .. } = spec.memory else {
            return;
        };
        for (t, a) in self.action_trace.iter_mut().zip(action) {
            *t = decay * *t + (1.0 - decay) * a;
        }
        let d = goal_distance(goal_in_robot);
        if d.is_finite() {
            self.distance_trace = if self.recorded {
                decay * self.distance_trace + (1.0 - decay) * d
            } else {
                d
            };
            self.recorded = true;
        }
    }

    /// The trace features for an observation whose goal is `goal_in_robot`: zeros before the
    /// first record, and for a goal that is not finite.
    pub fn trace_features(&self, spec: &ObsSpec, goal_in_robot: Vector2<f32>) -> [f32; 3] {
        let Memory::Traces { progress_scale, .. } = spec.memory else {
            return [0.0; 3];
        };
        let d = goal_distance(goal_in_robot);
        let progress = if self.recorded && d.is_finite() {
            clamp_unit((self.distance_trace - d) / progress_scale)
        } else {
            0.0
        };
        [
            clamp_unit(self.action_trace[0]),
            clamp_unit(self.action_trace[1]),
            progress,
        ]
    }
}

/// Straight-line distance (m) of a goal given in the robot frame; NaN or infinite if it is not
/// finite.
fn goal_distance(goal_in_robot: Vector2<f32>) -> f32 {
    let (x, y) = (goal_in_robot.x, goal_in_robot.y);
    libm::sqrtf(x * x + y * y)
}

/// A raw LiDAR scan in the robot frame, as a ROS `LaserScan` carries it.
#[derive(Clone, Copy, Debug)]
pub struct LidarScan<'a> {
    /// Ranges (m), one per beam; any value is accepted (see the module's sanitising rule).
    pub ranges: &'a [f32],
    /// Bearing of `ranges[0]` (rad, counter-clockwise, 0 straight ahead).
    pub angle_min: f32,
    /// Bearing step between consecutive beams (rad).
    pub angle_increment: f32,
}

/// Why an observation could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ObsError {
    /// The output buffer is not `beams + 5` long.
    OutputLength {
        /// Length the spec requires.
        expected: usize,
        /// Length given.
        found: usize,
    },
}

impl core::fmt::Display for ObsError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ObsError::OutputLength { expected, found } => write!(
                f,
                "observation buffer holds {found} floats but the spec needs {expected}"
            ),
        }
    }
}

impl core::error::Error for ObsError {}

/// Number of non-LiDAR features (goal distance, cos, sin, previous linear and angular action).
pub const EXTRA_FEATURES: usize = 5;

impl ObsSpec {
    /// Our default sensor: 24 bins over 360°, 3.5 m range, goal distance over 15 m (the default
    /// room's diagonal is about 14 m), forward-only action bounds (the built-in world's robot).
    pub const DEFAULT: Self = Self {
        beams: 24,
        max_range: 3.5,
        goal_distance_scale: 15.0,
        bounds: ActionBounds::FORWARD_ONLY,
        memory: Memory::None,
    };

    /// Length of the observation vector: `beams + 5`, plus the memory's traces.
    pub const fn obs_dim(&self) -> usize {
        self.beams + EXTRA_FEATURES + self.memory.features()
    }

    /// Index of the normalised goal distance.
    pub const fn goal_distance_index(&self) -> usize {
        self.beams
    }

    /// Index of the previous linear action (the angular one follows it).
    pub const fn prev_action_index(&self) -> usize {
        self.beams + 3
    }

    /// Where feature `j` of the left-right mirror image of an observation comes from: the
    /// index of the original feature and the sign to take it with. Reflecting the world in
    /// the robot's heading turns a bearing θ into −θ, so bin `i` reads bin `(beams − i) mod
    /// beams`, and the goal bearing's sine, the previous angular action and the angular
    /// action's trace change sign; every other feature (and any index past [`Self::obs_dim`])
    /// is its own image. A trainer uses it to augment experience with the mirrored world
    /// (docs/design.md §3); applied twice it is the identity.
    pub const fn mirror_source(&self, j: usize) -> (usize, f32) {
        let b = self.beams;
        if j < b {
            ((b - j) % b, 1.0)
        } else if j == b + 2
            || j == b + 4
            || (j == b + EXTRA_FEATURES + 1 && self.memory.features() > 0)
        {
            (j, -1.0)
        } else {
            (j, 1.0)
        }
    }

    /// Rewrites `obs` (exactly [`Self::obs_dim`] floats) as its left-right mirror image
    /// ([`Self::mirror_source`]).
    pub fn mirror(&self, obs: &mut [f32]) -> Result<(), ObsError> {
        if obs.len() != self.obs_dim() {
            return Err(ObsError::OutputLength {
                expected: self.obs_dim(),
                found: obs.len(),
            });
        }
        // the bins swap in pairs; the signed features change in place
        for i in 1..self.beams.div_ceil(2) {
            obs.swap(i, self.beams - i);
        }
        for j in self.beams..obs.len() {
            let (_, sign) = self.mirror_source(j);
            if let Some(v) = obs.get_mut(j) {
                *v *= sign;
            }
        }
        Ok(())
    }

    /// Bearing (rad, robot frame) of bin `i`'s centre.
    pub fn bin_bearing(&self, i: usize) -> f32 {
        i as f32 * (TAU / self.beams as f32)
    }

    /// True if the spec is usable: `1..=4088` beams, positive finite ranges and bounds, a
    /// valid memory.
    pub fn is_valid(&self) -> bool {
        self.beams >= 1
            && self.beams <= crate::spec::MAX_WIDTH - EXTRA_FEATURES - MEMORY_FEATURES
            && self.memory.is_valid()
            && self.max_range.is_finite()
            && self.max_range > 0.0
            && self.goal_distance_scale.is_finite()
            && self.goal_distance_scale > 0.0
            && self.bounds.is_valid()
    }

    /// Sanitises one raw range reading; `None` for an invalid (NaN) return.
    #[inline]
    pub fn sanitize_range(&self, r: f32) -> Option<f32> {
        if r.is_nan() {
            None
        } else if r < 0.0 {
            Some(0.0)
        } else if r > self.max_range {
            Some(self.max_range)
        } else {
            Some(r)
        }
    }

    /// Reduces a raw scan of any beam count to `beams` normalised bins (minimum per sector).
    /// `out` must hold exactly `beams` floats.
    pub fn bin_scan(&self, scan: &LidarScan<'_>, out: &mut [f32]) -> Result<(), ObsError> {
        if out.len() != self.beams {
            return Err(ObsError::OutputLength {
                expected: self.beams,
                found: out.len(),
            });
        }
        // Start above any valid reading; bins still above max_range afterwards saw nothing.
        let empty = f32::INFINITY;
        out.fill(empty);
        let per_bin = self.beams as f32 / TAU;
        for (k, &r) in scan.ranges.iter().enumerate() {
            let bearing = scan.angle_min + k as f32 * scan.angle_increment;
            let Some(r) = self.sanitize_range(r) else {
                continue;
            };
            if !bearing.is_finite() {
                continue;
            }
            // `out.len() == beams >= 1` here; the checked forms keep this free of panic paths
            // (the firmware's link-time proof covers this function).
            let Some(bin) =
                (libm::roundf(bearing * per_bin) as i64).checked_rem_euclid(out.len() as i64)
            else {
                continue;
            };
            if let Some(slot) = out.get_mut(bin as usize) {
                if r < *slot {
                    *slot = r;
                }
            }
        }
        let inv = 1.0 / self.max_range;
        for v in out.iter_mut() {
            *v = if *v == empty { 0.0 } else { *v * inv };
        }
        Ok(())
    }

    /// Writes the goal features (normalised distance, cos, sin of the bearing) for a goal given
    /// in the robot frame (+x forward, +y left, metres).
    pub fn goal_features(&self, goal_in_robot: Vector2<f32>) -> [f32; 3] {
        let (x, y) = (goal_in_robot.x, goal_in_robot.y);
        if !(x.is_finite() && y.is_finite()) {
            return [1.0, 1.0, 0.0];
        }
        let dist = libm::sqrtf(x * x + y * y);
        let norm = (dist / self.goal_distance_scale).min(1.0);
        if dist > 1e-6 {
            [norm, x / dist, y / dist]
        } else {
            [norm, 1.0, 0.0]
        }
    }

    /// Builds the observation from a raw scan, the goal in the robot frame and the history of
    /// earlier steps. `out` must hold exactly [`Self::obs_dim`] floats.
    pub fn observe_relative(
        &self,
        scan: &LidarScan<'_>,
        goal_in_robot: Vector2<f32>,
        history: &History,
        out: &mut [f32],
    ) -> Result<(), ObsError> {
        if out.len() != self.obs_dim() {
            return Err(ObsError::OutputLength {
                expected: self.obs_dim(),
                found: out.len(),
            });
        }
        let length_error = ObsError::OutputLength {
            expected: self.obs_dim(),
            found: out.len(),
        };
        let Some((lidar, rest)) = out.split_at_mut_checked(self.beams) else {
            return Err(length_error);
        };
        self.bin_scan(scan, lidar)?;
        let Some((base, traces)) = rest.split_at_mut_checked(EXTRA_FEATURES) else {
            return Err(length_error);
        };
        let [dist, cos, sin, lin, ang] = base else {
            return Err(length_error);
        };
        [*dist, *cos, *sin] = self.goal_features(goal_in_robot);
        let prev_action = history.prev_action();
        *lin = clamp_unit(prev_action[0]);
        *ang = clamp_unit(prev_action[1]);
        match traces {
            [] => {}
            [a, b, c] => [*a, *b, *c] = history.trace_features(self, goal_in_robot),
            _ => return Err(length_error),
        }
        Ok(())
    }

    /// Builds the observation from a raw scan, the robot's pose and the goal in the world frame
    /// (e.g. from odometry), and the history of earlier steps.
    pub fn observe(
        &self,
        scan: &LidarScan<'_>,
        pose: &Pose2,
        goal: Point2<f32>,
        history: &History,
        out: &mut [f32],
    ) -> Result<(), ObsError> {
        self.observe_relative(scan, pose.to_robot_frame(goal), history, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f32::consts::{FRAC_PI_2, PI};

    fn spec4() -> ObsSpec {
        ObsSpec {
            beams: 4,
            max_range: 2.0,
            goal_distance_scale: 10.0,
            bounds: ActionBounds::PAPER,
            memory: Memory::None,
        }
    }

    #[test]
    fn the_mirror_of_an_observation_is_the_observation_of_the_mirrored_scene() {
        // A 360-return scan, a goal and a history of actions, and the same reflected in the
        // robot's heading: ray k reads what ray −k read, the goal and every turn change side.
        let spec = ObsSpec {
            memory: Memory::TRACES,
            ..ObsSpec::DEFAULT
        };
        let ranges: [f32; 360] = core::array::from_fn(|k| 0.3 + (k * 37 % 101) as f32 * 0.03);
        let mirrored: [f32; 360] = core::array::from_fn(|k| ranges[(360 - k) % 360]);
        let scan = |r| LidarScan {
            ranges: r,
            angle_min: 0.0,
            angle_increment: core::f32::consts::TAU / 360.0,
        };
        let (goal, goal_m) = (Vector2::new(2.0, 1.5), Vector2::new(2.0, -1.5));
        let (mut h, mut h_m) = (History::NEW, History::NEW);
        for (k, a) in [[0.3, 0.8], [-0.2, -0.4], [0.9, 0.1]].iter().enumerate() {
            let g = Vector2::new(2.0 + k as f32, 1.5 - k as f32);
            h.record(&spec, g, *a);
            h_m.record(&spec, Vector2::new(g.x, -g.y), [a[0], -a[1]]);
        }
        let mut obs = [0.0; 32];
        let mut obs_m = [0.0; 32];
        spec.observe_relative(&scan(&ranges), goal, &h, &mut obs)
            .unwrap();
        spec.observe_relative(&scan(&mirrored), goal_m, &h_m, &mut obs_m)
            .unwrap();
        assert_ne!(obs, obs_m);
        let original = obs;
        spec.mirror(&mut obs).unwrap();
        assert_eq!(obs, obs_m);
        for (j, v) in obs.iter().enumerate() {
            let (src, sign) = spec.mirror_source(j);
            assert_eq!(*v, sign * original[src], "feature {j}");
        }
        spec.mirror(&mut obs).unwrap();
        assert_eq!(obs, original, "a mirror applied twice is the identity");
        assert!(spec.mirror(&mut obs[..31]).is_err());
    }

    #[test]
    fn binning_a_hand_computed_scan() {
        // 8 beams at 0°, 45°, …, 315° into 4 bins centred on 0°, 90°, 180°, 270°. Bearings round
        // half away from zero: bin 0 ← 0°, 315° (3.5 → 4 ≡ 0); bin 1 ← 45° (0.5 → 1), 90°;
        // bin 2 ← 135°, 180°; bin 3 ← 225°, 270°.
        let ranges = [1.0, 0.5, 1.5, 1.2, 0.8, 1.9, 0.3, 1.6];
        let scan = LidarScan {
            ranges: &ranges,
            angle_min: 0.0,
            angle_increment: PI / 4.0,
        };
        let mut out = [9.0; 4];
        spec4().bin_scan(&scan, &mut out).unwrap();
        assert_eq!(out, [1.0 / 2.0, 0.5 / 2.0, 0.8 / 2.0, 0.3 / 2.0]);
    }

    #[test]
    fn binning_is_identity_for_one_ray_per_bin() {
        let spec = ObsSpec::DEFAULT;
        let ranges: [f32; 24] = core::array::from_fn(|i| 0.1 + 0.1 * i as f32);
        let scan = LidarScan {
            ranges: &ranges,
            angle_min: 0.0,
            angle_increment: TAU / 24.0,
        };
        let mut out = [0.0; 24];
        spec.bin_scan(&scan, &mut out).unwrap();
        for (o, r) in out.iter().zip(ranges) {
            assert!((o - r / 3.5).abs() < 1e-7);
        }
    }

    #[test]
    fn binning_with_negative_angle_min_wraps() {
        // A scan from −90° to +90° in 90° steps: bins 3, 0, 1; bin 2 (behind) sees nothing.
        let ranges = [1.0, 2.0, 0.4];
        let scan = LidarScan {
            ranges: &ranges,
            angle_min: -FRAC_PI_2,
            angle_increment: FRAC_PI_2,
        };
        let mut out = [0.0; 4];
        spec4().bin_scan(&scan, &mut out).unwrap();
        assert_eq!(out, [1.0, 0.2, 0.0, 0.5]);
    }

    #[test]
    fn every_sanitising_rule() {
        let s = spec4();
        assert_eq!(s.sanitize_range(f32::NAN), None);
        assert_eq!(s.sanitize_range(-0.1), Some(0.0));
        assert_eq!(s.sanitize_range(f32::NEG_INFINITY), Some(0.0));
        assert_eq!(s.sanitize_range(f32::INFINITY), Some(2.0));
        assert_eq!(s.sanitize_range(7.0), Some(2.0));
        assert_eq!(s.sanitize_range(1.5), Some(1.5));
        // Beams at 0°, 45°, …, 315° (bins as in the test above):
        // bin 0 {NaN, 1.0} → 1.0 (NaN ignored); bin 1 {+inf, 7.0} → max range;
        // bin 2 {−3.0, 1.5} → 0 (too close); bin 3 {NaN, NaN} → unknown, reads as blocked.
        let ranges = [
            f32::NAN,
            f32::INFINITY,
            7.0,
            -3.0,
            1.5,
            f32::NAN,
            f32::NAN,
            1.0,
        ];
        let scan = LidarScan {
            ranges: &ranges,
            angle_min: 0.0,
            angle_increment: PI / 4.0,
        };
        let mut out = [0.5; 4];
        s.bin_scan(&scan, &mut out).unwrap();
        assert_eq!(out, [0.5, 1.0, 0.0, 0.0]);
        // non-finite bearings are ignored
        let scan = LidarScan {
            ranges: &[1.0, 1.0],
            angle_min: f32::NAN,
            angle_increment: 0.1,
        };
        s.bin_scan(&scan, &mut out).unwrap();
        assert_eq!(out, [0.0; 4]);
        // an empty scan is all unknown
        let scan = LidarScan {
            ranges: &[],
            angle_min: 0.0,
            angle_increment: 0.1,
        };
        s.bin_scan(&scan, &mut out).unwrap();
        assert_eq!(out, [0.0; 4]);
        // wrong output length
        let mut three = [0.0; 3];
        assert_eq!(
            s.bin_scan(&scan, &mut three),
            Err(ObsError::OutputLength {
                expected: 4,
                found: 3
            })
        );
    }

    #[test]
    fn goal_features_rules() {
        let s = spec4();
        let [d, c, sn] = s.goal_features(Vector2::new(3.0, 4.0));
        assert_eq!((d, c, sn), (0.5, 0.6, 0.8));
        assert_eq!(s.goal_features(Vector2::new(30.0, 40.0))[0], 1.0);
        assert_eq!(s.goal_features(Vector2::new(0.0, 0.0)), [0.0, 1.0, 0.0]);
        assert_eq!(
            s.goal_features(Vector2::new(f32::NAN, 1.0)),
            [1.0, 1.0, 0.0]
        );
        assert_eq!(
            s.goal_features(Vector2::new(1.0, f32::INFINITY)),
            [1.0, 1.0, 0.0]
        );
    }

    #[test]
    fn observe_layout_and_errors() {
        let s = spec4();
        let ranges = [2.0, 1.0, 0.5, 4.0];
        let scan = LidarScan {
            ranges: &ranges,
            angle_min: 0.0,
            angle_increment: FRAC_PI_2,
        };
        let pose = Pose2::new(1.0, 1.0, FRAC_PI_2);
        let mut out = [0.0; 9];
        s.observe(
            &scan,
            &pose,
            Point2::new(1.0, 6.0),
            &History::with_prev_action([2.0, f32::NAN]),
            &mut out,
        )
        .unwrap();
        let expect = [1.0, 0.5, 0.25, 1.0, 0.5, 1.0, 0.0, 1.0, 0.0];
        for (o, e) in out.iter().zip(expect) {
            assert!((o - e).abs() < 1e-6, "{out:?}");
        }
        let mut short = [0.0; 8];
        assert_eq!(
            s.observe(
                &scan,
                &pose,
                Point2::new(0.0, 0.0),
                &History::NEW,
                &mut short
            ),
            Err(ObsError::OutputLength {
                expected: 9,
                found: 8
            })
        );
        assert_eq!(s.obs_dim(), 9);
        assert_eq!(ObsSpec::DEFAULT.obs_dim(), 29);
    }

    #[test]
    fn validity() {
        assert!(ObsSpec::DEFAULT.is_valid());
        let mut s = ObsSpec::DEFAULT;
        s.max_range = f32::NAN;
        assert!(!s.is_valid());
        s = ObsSpec::DEFAULT;
        s.beams = 0;
        assert!(!s.is_valid());
        for (decay, scale) in [
            (0.0, 1.0),
            (1.0, 1.0),
            (f32::NAN, 1.0),
            (0.9, 0.0),
            (0.9, f32::INFINITY),
        ] {
            s = ObsSpec::DEFAULT;
            s.memory = Memory::Traces {
                decay,
                progress_scale: scale,
            };
            assert!(!s.is_valid(), "{decay} {scale}");
        }
        s.memory = Memory::TRACES;
        assert!(s.is_valid());
        assert_eq!(s.obs_dim(), 32);
    }

    #[test]
    fn traces_by_hand() {
        let s = ObsSpec {
            memory: Memory::Traces {
                decay: 0.5,
                progress_scale: 2.0,
            },
            ..spec4()
        };
        let mut h = History::NEW;
        // before any record: zeros
        assert_eq!(h.trace_features(&s, Vector2::new(3.0, 4.0)), [0.0; 3]);
        // first record: the distance trace starts at the goal distance (5 m)
        h.record(&s, Vector2::new(3.0, 4.0), [1.0, -1.0]);
        assert_eq!(h.prev_action(), [1.0, -1.0]);
        assert_eq!(
            h.trace_features(&s, Vector2::new(3.0, 4.0)),
            [0.5, -0.5, 0.0]
        );
        // one metre closer: (5 − 4) / 2
        assert_eq!(
            h.trace_features(&s, Vector2::new(0.0, 4.0)),
            [0.5, -0.5, 0.5]
        );
        // second record at 4 m: trace 4.5, actions halve toward the new ones
        h.record(&s, Vector2::new(0.0, 4.0), [f32::NAN, 3.0]);
        assert_eq!(h.prev_action(), [0.0, 1.0]);
        assert_eq!(
            h.trace_features(&s, Vector2::new(0.0, 2.0)),
            [0.25, 0.25, 1.0]
        );
        // farther away than the average: negative, clipped
        assert_eq!(h.trace_features(&s, Vector2::new(0.0, 9.0))[2], -1.0);
        // a non-finite goal reads 0 and leaves the distance trace alone
        assert_eq!(h.trace_features(&s, Vector2::new(f32::NAN, 1.0))[2], 0.0);
        h.record(&s, Vector2::new(f32::INFINITY, 1.0), [0.0, 0.0]);
        assert_eq!(h.trace_features(&s, Vector2::new(0.0, 4.5))[2], 0.0);
        // the features sit after the base ones
        let ranges = [1.0; 4];
        let scan = LidarScan {
            ranges: &ranges,
            angle_min: 0.0,
            angle_increment: FRAC_PI_2,
        };
        let mut out = [9.0; 12];
        s.observe_relative(&scan, Vector2::new(0.0, 2.5), &h, &mut out)
            .unwrap();
        assert_eq!(&out[4..], &[0.25, 0.0, 1.0, 0.0, 0.0, 0.125, 0.125, 1.0]);
        // a memoryless spec keeps only the previous action
        let mut plain = History::NEW;
        plain.record(&spec4(), Vector2::new(3.0, 4.0), [0.5, 0.5]);
        assert_eq!(plain, History::with_prev_action([0.5, 0.5]));
        h.reset();
        assert_eq!(h, History::NEW);
    }
}

//! `sensor_msgs/LaserScan` → the raw scan `itd3-core`'s observation pipeline bins, with the
//! conventions of REP 117 and of the message itself made explicit:
//!
//! | reading | meaning | becomes |
//! |---|---|---|
//! | NaN | an erroneous return | ignored |
//! | −inf | an object too close to measure | 0 m |
//! | +inf | no return within the sensor's range | `range_max` (a shorter sensor range than the policy's is not read as free space beyond it) |
//! | finite, outside `[range_min, range_max]` | invalid, as the message says such readings are to be discarded | ignored |
//! | finite, inside | a range | itself (the pipeline truncates it to the policy's range) |
//!
//! Bearings are taken from `angle_min` and `angle_increment` (any start, either direction) and
//! turned into the robot frame by the LiDAR's mounting yaw. A sector with no valid reading at
//! all reads as blocked (see `itd3_core::obs`).

use itd3_core::LidarScan;

use crate::msgs::LaserScan;

/// Why a scan cannot be used; the node stops the robot and logs it.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ScanError {
    /// No returns at all.
    #[error("the scan has no returns")]
    Empty,
    /// `angle_min` or `angle_increment` is not finite, or the increment is 0 with several
    /// returns.
    #[error("the scan's bearings are unusable (angle_min {angle_min}, angle_increment {angle_increment})")]
    Bearings {
        /// The message's `angle_min`.
        angle_min: f32,
        /// The message's `angle_increment`.
        angle_increment: f32,
    },
    /// `range_min`/`range_max` are not finite with `0 <= range_min < range_max`.
    #[error("the scan's valid range [{range_min}, {range_max}] is unusable")]
    Limits {
        /// The message's `range_min`.
        range_min: f32,
        /// The message's `range_max`.
        range_max: f32,
    },
}

/// Converts `msg` into `ranges` (cleared first) and returns the scan in the robot frame for a
/// LiDAR mounted `lidar_yaw` rad counter-clockwise from the robot's forward axis.
pub fn robot_scan<'a>(
    msg: &LaserScan,
    lidar_yaw: f32,
    ranges: &'a mut Vec<f32>,
) -> Result<LidarScan<'a>, ScanError> {
    if msg.ranges.is_empty() {
        return Err(ScanError::Empty);
    }
    let (angle_min, angle_increment) = (msg.angle_min, msg.angle_increment);
    if !angle_min.is_finite()
        || !angle_increment.is_finite()
        || (angle_increment == 0.0 && msg.ranges.len() > 1)
    {
        return Err(ScanError::Bearings {
            angle_min,
            angle_increment,
        });
    }
    let (lo, hi) = (msg.range_min, msg.range_max);
    if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && lo < hi) {
        return Err(ScanError::Limits {
            range_min: lo,
            range_max: hi,
        });
    }
    ranges.clear();
    ranges.extend(msg.ranges.iter().map(|&r| match r {
        r if r.is_nan() => f32::NAN,
        f32::NEG_INFINITY => 0.0,
        f32::INFINITY => hi,
        r if r < lo || r > hi => f32::NAN,
        r => r,
    }));
    Ok(LidarScan {
        ranges,
        angle_min: angle_min + lidar_yaw,
        angle_increment,
    })
}

#[cfg(test)]
mod tests {
    use std::f32::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    use itd3_core::{ActionBounds, ObsSpec};

    use super::*;

    /// 4 bins centred on 0°, 90°, 180°, 270°; policy range 2 m.
    fn spec() -> ObsSpec {
        ObsSpec {
            beams: 4,
            max_range: 2.0,
            goal_distance_scale: 10.0,
            bounds: ActionBounds::PAPER,
            memory: itd3_core::Memory::None,
        }
    }

    fn bins(msg: &LaserScan, yaw: f32) -> Result<[f32; 4], ScanError> {
        let mut ranges = Vec::new();
        let scan = robot_scan(msg, yaw, &mut ranges)?;
        let mut out = [9.0; 4];
        spec().bin_scan(&scan, &mut out).unwrap();
        Ok(out)
    }

    fn scan(angle_min: f32, angle_increment: f32, ranges: &[f32]) -> LaserScan {
        LaserScan {
            angle_min,
            angle_max: angle_min + angle_increment * (ranges.len() as f32 - 1.0),
            angle_increment,
            range_min: 0.1,
            range_max: 3.0,
            ranges: ranges.to_vec(),
            ..LaserScan::default()
        }
    }

    #[test]
    fn a_scan_starting_behind_the_robot() {
        // 8 returns from −180° in 45° steps; by hand, bearing/90° rounded half away from zero,
        // modulo 4:
        // −180 → −2 ≡ 2; −135 → −1.5 → −2 ≡ 2; −90 → −1 ≡ 3; −45 → −0.5 → −1 ≡ 3;
        // 0 → 0; 45 → 0.5 → 1; 90 → 1; 135 → 1.5 → 2.
        let r = [1.0, 0.8, 1.2, 0.6, 1.4, 1.6, 1.8, 1.9];
        let got = bins(&scan(-PI, FRAC_PI_4, &r), 0.0).unwrap();
        assert_eq!(got, [1.4 / 2.0, 1.6 / 2.0, 0.8 / 2.0, 0.6 / 2.0]);
    }

    #[test]
    fn a_clockwise_scan() {
        // from 0° down in −45° steps: 0 → 0; −45 → 3; −90 → 3; −135 → 2; −180 → 2;
        // −225 → −2.5 → −3 ≡ 1; −270 → −3 ≡ 1; −315 → −3.5 → −4 ≡ 0.
        let r = [1.0, 0.8, 1.2, 0.6, 1.4, 1.6, 1.8, 0.5];
        let got = bins(&scan(0.0, -FRAC_PI_4, &r), 0.0).unwrap();
        assert_eq!(got, [0.5 / 2.0, 1.6 / 2.0, 0.6 / 2.0, 0.8 / 2.0]);
    }

    #[test]
    fn rep_117_values_and_the_valid_interval() {
        // one return per bin, at 0°, 90°, 180°, 270°
        let cases: [(f32, f32); 6] = [
            (f32::NEG_INFINITY, 0.0), // too close: 0 m
            (f32::INFINITY, 1.0),     // no return: range_max 3 m, truncated to the policy's 2 m
            (f32::NAN, 0.0),          // invalid: the bin has no reading, reads as blocked
            (0.05, 0.0),              // below range_min 0.1: discarded, likewise
            (3.5, 0.0),               // above range_max 3.0: discarded
            (0.5, 0.25),
        ];
        for (reading, want) in cases {
            let got = bins(&scan(0.0, FRAC_PI_2, &[reading, 1.0, 1.0, 1.0]), 0.0).unwrap();
            assert_eq!(got, [want, 0.5, 0.5, 0.5], "reading {reading}");
        }
        // an invalid reading next to a valid one in the same sector: the valid one counts
        let got = bins(&scan(-0.1, 0.1, &[f32::NAN, 0.9, 0.05]), 0.0).unwrap();
        assert_eq!(got[0], 0.45);
    }

    #[test]
    fn sensor_range_shorter_or_longer_than_the_policys() {
        let mut short = scan(0.0, FRAC_PI_2, &[f32::INFINITY, 0.7, 1.0, 1.0]);
        short.range_max = 1.0;
        // no return from a 1 m sensor is "free for 1 m", not "free for the policy's 2 m"
        assert_eq!(bins(&short, 0.0).unwrap(), [0.5, 0.35, 0.5, 0.5]);
        let mut long = scan(0.0, FRAC_PI_2, &[f32::INFINITY, 7.5, 2.5, 1.0]);
        long.range_max = 10.0;
        assert_eq!(bins(&long, 0.0).unwrap(), [1.0, 1.0, 1.0, 0.5]);
    }

    #[test]
    fn a_lidar_mounted_with_a_yaw_offset() {
        // mounted facing left (+90°): its 0° return is the robot's 90° bin
        let r = [0.2, 0.4, 0.6, 0.8];
        let got = bins(&scan(0.0, FRAC_PI_2, &r), FRAC_PI_2).unwrap();
        assert_eq!(got, [0.8 / 2.0, 0.2 / 2.0, 0.4 / 2.0, 0.6 / 2.0]);
    }

    #[test]
    fn a_360_return_scan_keeps_the_nearest_return_of_each_sector() {
        let mut r = vec![2.5f32; 360];
        r[100] = 0.4; // 100° is in bin 1 (45°..135°)
        let mut msg = scan(0.0, std::f32::consts::TAU / 360.0, &r);
        msg.range_max = 3.0;
        assert_eq!(bins(&msg, 0.0).unwrap(), [1.0, 0.2, 1.0, 1.0]);
    }

    #[test]
    fn unusable_scans_are_refused() {
        assert_eq!(bins(&scan(0.0, 0.1, &[]), 0.0), Err(ScanError::Empty));
        assert!(matches!(
            bins(&scan(f32::NAN, 0.1, &[1.0]), 0.0),
            Err(ScanError::Bearings { .. })
        ));
        assert!(matches!(
            bins(&scan(0.0, 0.0, &[1.0, 1.0]), 0.0),
            Err(ScanError::Bearings { .. })
        ));
        let mut bad = scan(0.0, 0.1, &[1.0]);
        bad.range_max = 0.05;
        assert!(matches!(bins(&bad, 0.0), Err(ScanError::Limits { .. })));
    }
}

//! Scaling of the policy's `[-1, 1]^2` output to linear and angular velocity.

use serde::{Deserialize, Serialize};

/// Velocity bounds the policy's normalised actions are scaled to: the linear action maps
/// `[-1, 1]` affinely onto `[min_linear, max_linear]`, the angular one onto `±max_angular`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionBounds {
    /// Speed at linear action −1 (m/s): `-max_linear` for the paper's symmetric range, 0 for a
    /// forward-only robot.
    pub min_linear: f32,
    /// Speed at linear action +1 (m/s); the paper uses 1.0.
    pub max_linear: f32,
    /// Largest turn rate (rad/s); the paper uses 1.0.
    pub max_angular: f32,
}

/// A velocity command for a differential-drive base.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Velocity {
    /// Linear velocity along the heading (m/s).
    pub linear: f32,
    /// Angular velocity, counter-clockwise positive (rad/s).
    pub angular: f32,
}

impl ActionBounds {
    /// The paper's bounds: ±1 m/s and ±1 rad/s.
    pub const PAPER: Self = Self {
        min_linear: -1.0,
        max_linear: 1.0,
        max_angular: 1.0,
    };

    /// Our default: forward only, up to 1 m/s, and ±1 rad/s (see `itd3_train`'s default world
    /// for why).
    pub const FORWARD_ONLY: Self = Self {
        min_linear: 0.0,
        max_linear: 1.0,
        max_angular: 1.0,
    };

    /// True if the bounds are finite, `min_linear < max_linear`, `max_linear > 0` and
    /// `max_angular > 0`.
    pub fn is_valid(&self) -> bool {
        self.min_linear.is_finite()
            && self.max_linear.is_finite()
            && self.max_angular.is_finite()
            && self.min_linear < self.max_linear
            && self.max_linear > 0.0
            && self.max_angular > 0.0
    }

    /// Scales a normalised action; components are first clamped to `[-1, 1]` (NaN reads as 0),
    /// so the result is always finite and within the bounds.
    pub fn scale(&self, action: [f32; 2]) -> Velocity {
        let half_span = 0.5 * (self.max_linear - self.min_linear);
        let mid = 0.5 * (self.max_linear + self.min_linear);
        Velocity {
            linear: mid + clamp_unit(action[0]) * half_span,
            angular: clamp_unit(action[1]) * self.max_angular,
        }
    }
}

/// Clamps to `[-1, 1]`, mapping NaN to 0.
#[inline]
pub fn clamp_unit(x: f32) -> f32 {
    if x.is_nan() {
        0.0
    } else {
        x.clamp(-1.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scaling_at_the_bounds() {
        let b = ActionBounds {
            min_linear: -0.26,
            max_linear: 0.26,
            max_angular: 1.82,
        };
        assert_eq!(
            b.scale([1.0, -1.0]),
            Velocity {
                linear: 0.26,
                angular: -1.82
            }
        );
        assert_eq!(
            b.scale([-1.0, 1.0]),
            Velocity {
                linear: -0.26,
                angular: 1.82
            }
        );
        assert_eq!(b.scale([0.0, 0.0]), Velocity::default());
        assert_eq!(b.scale([0.5, 0.25]).linear, 0.13);
        // forward-only: −1 stops, 0 is half speed, +1 full speed
        let f = ActionBounds {
            min_linear: 0.0,
            max_linear: 0.8,
            max_angular: 1.0,
        };
        assert_eq!(f.scale([-1.0, 0.0]).linear, 0.0);
        assert_eq!(f.scale([0.0, 0.0]).linear, 0.4);
        assert_eq!(f.scale([1.0, 0.0]).linear, 0.8);
        assert_eq!(f.scale([f32::NAN, 0.0]).linear, 0.4);
    }

    #[test]
    fn scaling_clamps_out_of_range_and_nan() {
        let b = ActionBounds::PAPER;
        assert_eq!(
            b.scale([7.0, -3.0]),
            Velocity {
                linear: 1.0,
                angular: -1.0
            }
        );
        assert_eq!(
            b.scale([f32::NAN, f32::INFINITY]),
            Velocity {
                linear: 0.0,
                angular: 1.0
            }
        );
        assert_eq!(b.scale([f32::NEG_INFINITY, f32::NAN]).linear, -1.0);
    }

    #[test]
    fn validity() {
        assert!(ActionBounds::PAPER.is_valid());
        let b = ActionBounds::PAPER;
        assert!(!ActionBounds {
            max_linear: 0.0,
            ..b
        }
        .is_valid());
        assert!(!ActionBounds {
            max_angular: f32::NAN,
            ..b
        }
        .is_valid());
        assert!(!ActionBounds {
            min_linear: 1.0,
            ..b
        }
        .is_valid());
        assert!(ActionBounds {
            min_linear: 0.0,
            ..b
        }
        .is_valid());
    }
}

//! 2D geometry shared by the simulator and a robot's firmware (nalgebra, `no_std`, libm).

use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};

/// A vector in the robot frame (+x forward, +y left), metres.
pub type RobotFrameVector = Vector2<f32>;

/// A planar robot pose: position in metres, heading in radians (counter-clockwise from +x).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose2 {
    /// Position in the world frame (m).
    pub position: Point2<f32>,
    /// Heading (rad), counter-clockwise from the world's +x axis.
    pub heading: f32,
}

impl Pose2 {
    /// A pose from coordinates and heading.
    pub fn new(x: f32, y: f32, heading: f32) -> Self {
        Self {
            position: Point2::new(x, y),
            heading,
        }
    }

    /// Unit vector of the heading.
    pub fn forward(&self) -> Vector2<f32> {
        Vector2::new(libm::cosf(self.heading), libm::sinf(self.heading))
    }

    /// A world-frame point expressed in the robot frame (+x forward, +y left).
    pub fn to_robot_frame(&self, world: Point2<f32>) -> Vector2<f32> {
        let d = world - self.position;
        let (s, c) = (libm::sinf(self.heading), libm::cosf(self.heading));
        Vector2::new(c * d.x + s * d.y, -s * d.x + c * d.y)
    }
}

/// Wraps an angle to `(-π, π]`.
pub fn wrap_angle(a: f32) -> f32 {
    use core::f32::consts::PI;
    let mut r = libm::fmodf(a + PI, 2.0 * PI);
    if r < 0.0 {
        r += 2.0 * PI;
    }
    let w = r - PI;
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f32::consts::{FRAC_PI_2, PI};

    #[test]
    fn robot_frame_of_a_point_ahead_and_left() {
        let pose = Pose2::new(1.0, 1.0, FRAC_PI_2);
        let v = pose.to_robot_frame(Point2::new(1.0, 3.0));
        assert!((v.x - 2.0).abs() < 1e-6 && v.y.abs() < 1e-6);
        let v = pose.to_robot_frame(Point2::new(0.0, 1.0));
        assert!(v.x.abs() < 1e-6 && (v.y - 1.0).abs() < 1e-6);
    }

    #[test]
    fn wrap_angle_range() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-5);
        assert!((wrap_angle(-FRAC_PI_2) + FRAC_PI_2).abs() < 1e-6);
        assert!((wrap_angle(2.0 * PI + 0.1) - 0.1).abs() < 1e-5);
        for i in -100..100 {
            let w = wrap_angle(i as f32 * 0.37);
            assert!(w > -PI - 1e-6 && w <= PI + 1e-6);
        }
    }
}

//! The world's shapes: wall segments and circular obstacles, with exact ray casts and disc
//! collision tests.

use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};

/// A wall: a line segment of zero thickness.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// One end (m).
    pub from: Point2<f32>,
    /// The other end (m).
    pub to: Point2<f32>,
}

/// A circular obstacle (a pillar, a bin, a person seen from above).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Circle {
    /// Centre (m).
    pub center: Point2<f32>,
    /// Radius (m).
    pub radius: f32,
}

/// 2D cross product `a × b`.
#[inline]
fn cross(a: Vector2<f32>, b: Vector2<f32>) -> f32 {
    a.x * b.y - a.y * b.x
}

impl Segment {
    /// A segment between two points.
    pub fn new(from: [f32; 2], to: [f32; 2]) -> Self {
        Self {
            from: Point2::from(from),
            to: Point2::from(to),
        }
    }

    /// Distance along the unit ray `origin + t·dir` to the segment, if it is hit at `t ≥ 0`.
    #[inline]
    pub fn ray_hit(&self, origin: Point2<f32>, dir: Vector2<f32>) -> Option<f32> {
        // origin + t·dir = from + s·e, solved with cross products.
        let e = self.to - self.from;
        let denom = cross(dir, e);
        if denom == 0.0 {
            return None; // parallel (a grazing collinear ray sees the end points as no hit)
        }
        let w = self.from - origin;
        let t = cross(w, e) / denom;
        let s = cross(w, dir) / denom;
        (t >= 0.0 && (0.0..=1.0).contains(&s)).then_some(t)
    }

    /// The point of the segment closest to `p`.
    #[inline]
    pub fn closest_point(&self, p: Point2<f32>) -> Point2<f32> {
        let e = self.to - self.from;
        let len2 = e.norm_squared();
        let s = if len2 > 0.0 {
            ((p - self.from).dot(&e) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.from + e * s
    }

    /// Distance from a point to the closest point of the segment.
    #[inline]
    pub fn distance_to(&self, p: Point2<f32>) -> f32 {
        (p - self.closest_point(p)).norm()
    }

    /// Length (m).
    pub fn length(&self) -> f32 {
        (self.to - self.from).norm()
    }
}

impl Circle {
    /// Distance along the unit ray `origin + t·dir` to the circle, if it is hit at `t ≥ 0`;
    /// 0 for an origin inside the circle.
    #[inline]
    pub fn ray_hit(&self, origin: Point2<f32>, dir: Vector2<f32>) -> Option<f32> {
        // |origin + t·dir − c|² = r²  ⇔  t² + 2bt + c = 0
        let oc = origin - self.center;
        let c = oc.norm_squared() - self.radius * self.radius;
        if c <= 0.0 {
            return Some(0.0);
        }
        let b = oc.dot(&dir);
        if b > 0.0 {
            return None; // outside and pointing away
        }
        let disc = b * b - c;
        if disc < 0.0 {
            return None;
        }
        Some(-b - disc.sqrt())
    }

    /// Distance from a point to the circle's edge (negative inside).
    #[inline]
    pub fn distance_to(&self, p: Point2<f32>) -> f32 {
        (p - self.center).norm() - self.radius
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Option<f32>, b: f32) -> bool {
        a.is_some_and(|a| (a - b).abs() < 1e-5)
    }

    #[test]
    fn ray_against_axis_aligned_wall() {
        let wall = Segment::new([5.0, -1.0], [5.0, 3.0]);
        let o = Point2::new(1.0, 0.0);
        assert!(close(wall.ray_hit(o, Vector2::new(1.0, 0.0)), 4.0));
        // 45° up: hits at y = 4 > 3, misses the segment's end
        let d = Vector2::new(1.0, 1.0).normalize();
        assert_eq!(wall.ray_hit(o, d), None);
        // 30° up: hits at y = 4·tan30° ≈ 2.309, distance 4 / cos30°
        let a = 30f32.to_radians();
        assert!(close(
            wall.ray_hit(o, Vector2::new(a.cos(), a.sin())),
            4.0 / a.cos()
        ));
        // pointing away and parallel
        assert_eq!(wall.ray_hit(o, Vector2::new(-1.0, 0.0)), None);
        assert_eq!(wall.ray_hit(o, Vector2::new(0.0, 1.0)), None);
    }

    #[test]
    fn ray_against_circles_hit_tangent_missed() {
        let c = Circle {
            center: Point2::new(4.0, 0.0),
            radius: 1.0,
        };
        let o = Point2::new(0.0, 0.0);
        assert!(close(c.ray_hit(o, Vector2::new(1.0, 0.0)), 3.0));
        // tangent: a ray along y = 1 touches the top at x = 4
        assert!(close(
            c.ray_hit(Point2::new(0.0, 1.0), Vector2::new(1.0, 0.0)),
            4.0
        ));
        // just above the tangent: missed
        assert_eq!(
            c.ray_hit(Point2::new(0.0, 1.001), Vector2::new(1.0, 0.0)),
            None
        );
        // behind the origin
        assert_eq!(c.ray_hit(o, Vector2::new(-1.0, 0.0)), None);
        // origin inside
        assert_eq!(
            c.ray_hit(Point2::new(4.5, 0.0), Vector2::new(1.0, 0.0)),
            Some(0.0)
        );
        // an oblique hit: from (0, 0) at angle θ with sin θ = 0.5/4 the chord is at distance 0.5
        let s: f32 = 0.5 / 4.0;
        let d = Vector2::new((1.0 - s * s).sqrt(), s);
        let expect = 4.0 * (1.0 - s * s).sqrt() - (1.0f32 - 0.25).sqrt();
        assert!(close(c.ray_hit(o, d), expect));
    }

    #[test]
    fn distances() {
        let wall = Segment::new([0.0, 0.0], [2.0, 0.0]);
        assert!((wall.distance_to(Point2::new(1.0, 0.5)) - 0.5).abs() < 1e-6);
        assert!((wall.distance_to(Point2::new(3.0, 0.0)) - 1.0).abs() < 1e-6);
        assert!((wall.distance_to(Point2::new(-3.0, 4.0)) - 5.0).abs() < 1e-6);
        let dot = Segment::new([1.0, 1.0], [1.0, 1.0]);
        assert!((dot.distance_to(Point2::new(1.0, 2.0)) - 1.0).abs() < 1e-6);
        let c = Circle {
            center: Point2::new(0.0, 0.0),
            radius: 1.0,
        };
        assert!((c.distance_to(Point2::new(3.0, 0.0)) - 2.0).abs() < 1e-6);
        assert!(c.distance_to(Point2::new(0.5, 0.0)) < 0.0);
    }
}

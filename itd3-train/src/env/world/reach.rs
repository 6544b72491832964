//! Reachability: a flood fill over a grid of the room, so that no episode's goal is walled off
//! from its start (docs/design.md §1).

use nalgebra::{Point2, Vector2};

use super::config::Room;
use super::shapes::{Circle, Segment};

/// Grid cell side (m).
const CELL: f32 = 0.1;

/// The cells of a room the robot's centre can reach from a start point.
#[derive(Clone, Debug)]
pub struct ReachGrid {
    nx: usize,
    ny: usize,
    reached: Vec<bool>,
}

impl ReachGrid {
    /// Floods from `from` over the cells whose centre has more than `need` of clearance to
    /// every wall and circle. Two neighbouring free centres are 0.1 m apart, so every point
    /// between them has more than `need − 0.05` of clearance: with `need > radius + 0.05`, a
    /// reached cell is one the robot's disc can drive to without touching anything.
    pub fn flood(
        room: &Room,
        walls: &[Segment],
        circles: &[Circle],
        need: f32,
        from: Point2<f32>,
    ) -> Self {
        let (nx, ny, free) = free_cells(room, walls, circles, need);
        let mut reached = vec![false; nx * ny];
        let mut stack = Vec::new();
        if let Some(k) = index(nx, ny, from) {
            if free[k] {
                reached[k] = true;
                stack.push(k);
            }
        }
        while let Some(k) = stack.pop() {
            let (i, j) = (k % nx, k / nx);
            let neighbours = [
                (i > 0).then(|| k - 1),
                (i + 1 < nx).then(|| k + 1),
                (j > 0).then(|| k - nx),
                (j + 1 < ny).then(|| k + nx),
            ];
            for n in neighbours.into_iter().flatten() {
                if free[n] && !reached[n] {
                    reached[n] = true;
                    stack.push(n);
                }
            }
        }
        Self { nx, ny, reached }
    }

    /// True if the cell holding `p` was reached.
    pub fn reaches(&self, p: Point2<f32>) -> bool {
        index(self.nx, self.ny, p).is_some_and(|k| self.reached[k])
    }

    /// Number of reached cells (tests, reports).
    pub fn reached_cells(&self) -> usize {
        self.reached.iter().filter(|r| **r).count()
    }
}

/// The grid's size and which cells' centres have more than `need` of clearance. Each shape
/// blocks the cells of its bounding box, grown by `need`, that lie within `need` of it: far
/// cheaper than every cell's distance to every shape.
fn free_cells(
    room: &Room,
    walls: &[Segment],
    circles: &[Circle],
    need: f32,
) -> (usize, usize, Vec<bool>) {
    let nx = ((room.width / CELL).ceil() as usize).max(1);
    let ny = ((room.height / CELL).ceil() as usize).max(1);
    let mut free = vec![true; nx * ny];
    let mut block = |lo: Point2<f32>, hi: Point2<f32>, dist: &dyn Fn(Point2<f32>) -> f32| {
        let cell = |v: f32, n: usize| ((v / CELL - 0.5).floor().max(0.0) as usize).min(n);
        let (i0, j0) = (cell(lo.x - need, nx), cell(lo.y - need, ny));
        let (i1, j1) = (cell(hi.x + need + CELL, nx), cell(hi.y + need + CELL, ny));
        for j in j0..j1.min(ny) {
            for i in i0..i1.min(nx) {
                let k = j * nx + i;
                if free[k] && dist(centre(i, j)) <= need {
                    free[k] = false;
                }
            }
        }
    };
    for w in walls {
        let lo = Point2::new(w.from.x.min(w.to.x), w.from.y.min(w.to.y));
        let hi = Point2::new(w.from.x.max(w.to.x), w.from.y.max(w.to.y));
        block(lo, hi, &|p| w.distance_to(p));
    }
    for c in circles {
        let r = Vector2::new(c.radius, c.radius);
        block(c.center - r, c.center + r, &|p| c.distance_to(p));
    }
    (nx, ny, free)
}

fn centre(i: usize, j: usize) -> Point2<f32> {
    Point2::new((i as f32 + 0.5) * CELL, (j as f32 + 0.5) * CELL)
}

fn index(nx: usize, ny: usize, p: Point2<f32>) -> Option<usize> {
    if !(p.x >= 0.0 && p.y >= 0.0) {
        return None;
    }
    let (i, j) = ((p.x / CELL) as usize, (p.y / CELL) as usize);
    (i < nx && j < ny).then_some(j * nx + i)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The grid's free cells equal those of the plain rule: clearance to every shape.
    #[test]
    fn rasterised_blocking_equals_the_distance_rule() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        let room = Room {
            width: 7.3,
            height: 5.1,
        };
        for _ in 0..20 {
            let walls: Vec<_> = (0..5)
                .map(|_| {
                    let mut p = || [rng.random_range(0.0..7.3), rng.random_range(0.0..5.1)];
                    Segment::new(p(), p())
                })
                .collect();
            let circles: Vec<_> = (0..6)
                .map(|_| Circle {
                    center: Point2::new(rng.random_range(0.0..7.3), rng.random_range(0.0..5.1)),
                    radius: rng.random_range(0.02..0.5),
                })
                .collect();
            let need = 0.26;
            let (nx, ny, free) = free_cells(&room, &walls, &circles, need);
            let clear = |p: Point2<f32>| {
                let w = walls.iter().map(|s| s.distance_to(p));
                let c = circles.iter().map(|c| c.distance_to(p));
                w.chain(c).fold(f32::INFINITY, f32::min)
            };
            for j in 0..ny {
                for i in 0..nx {
                    let by_rule = clear(centre(i, j)) > need;
                    assert_eq!(free[j * nx + i], by_rule, "cell ({i}, {j})");
                }
            }
        }
    }

    #[test]
    fn a_wall_across_the_room_cuts_it_in_two_and_a_doorway_joins_it() {
        let room = Room {
            width: 6.0,
            height: 4.0,
        };
        let mut walls = vec![
            Segment::new([0.0, 0.0], [6.0, 0.0]),
            Segment::new([6.0, 0.0], [6.0, 4.0]),
            Segment::new([6.0, 4.0], [0.0, 4.0]),
            Segment::new([0.0, 4.0], [0.0, 0.0]),
            Segment::new([3.0, 0.0], [3.0, 4.0]),
        ];
        let (a, b) = (Point2::new(1.0, 2.0), Point2::new(5.0, 2.0));
        let g = ReachGrid::flood(&room, &walls, &[], 0.26, a);
        assert!(g.reaches(a) && !g.reaches(b));
        // a 1 m doorway: passable for a 0.2 m robot
        walls[4] = Segment::new([3.0, 0.0], [3.0, 1.5]);
        walls.push(Segment::new([3.0, 2.5], [3.0, 4.0]));
        let g = ReachGrid::flood(&room, &walls, &[], 0.26, a);
        assert!(g.reaches(b));
        // a 0.45 m gap is not (it needs more than 2 × 0.26 m)
        walls[4] = Segment::new([3.0, 0.0], [3.0, 1.8]);
        walls[5] = Segment::new([3.0, 2.25], [3.0, 4.0]);
        let g = ReachGrid::flood(&room, &walls, &[], 0.26, a);
        assert!(!g.reaches(b));
        assert!(g.reached_cells() > 0);
    }
}

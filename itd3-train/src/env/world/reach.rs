//! Reachability and path lengths over a grid of the room: a flood fill, so that no episode's
//! goal is walled off from its start, and the free-space distance to the goal behind the
//! geodesic progress reward (docs/design.md §1).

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
        Self::from_cells(&FreeCells::new(room, walls, circles, need), from)
    }

    /// Floods from `from` over the free cells of `cells`.
    pub fn from_cells(cells: &FreeCells, from: Point2<f32>) -> Self {
        let (nx, ny, free) = (cells.nx, cells.ny, &cells.free);
        let mut reached = vec![false; nx * ny];
        let mut stack = Vec::new();
        if let Some(k) = index(nx, ny, from) {
            if free[k] {
                reached[k] = true;
                stack.push(k);
            }
        }
        while let Some(k) = stack.pop() {
            for n in sides(nx, ny, k).into_iter().flatten() {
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

/// The grid's size and which cells' centres have more than `need` of clearance.
#[derive(Clone, Debug)]
pub struct FreeCells {
    nx: usize,
    ny: usize,
    free: Vec<bool>,
}

impl FreeCells {
    /// Each shape blocks the cells of its bounding box, grown by `need`, that lie within
    /// `need` of it: far cheaper than every cell's distance to every shape.
    pub fn new(room: &Room, walls: &[Segment], circles: &[Circle], need: f32) -> Self {
        let nx = ((room.width / CELL).ceil() as usize).max(1);
        let ny = ((room.height / CELL).ceil() as usize).max(1);
        let mut free = vec![true; nx * ny];
        for_cells_near(nx, ny, walls, circles, need, |k, p, dist| {
            if free[k] && dist(p) <= need {
                free[k] = false;
            }
        });
        Self { nx, ny, free }
    }

    /// Number of free cells.
    pub fn count(&self) -> usize {
        self.free.iter().filter(|f| **f).count()
    }

    /// The centre of some free cell, if any.
    pub fn first_free(&self) -> Option<Point2<f32>> {
        let k = self.free.iter().position(|f| *f)?;
        Some(centre(k % self.nx, k / self.nx))
    }
}

/// What a metre of free path costs near walls and obstacles (docs/design.md §1): 1 where a
/// cell's centre has `need + band` or more of clearance, rising linearly to `1 + extra` at
/// the grid's own clearance `need`. A [`DistanceField`] over these costs is the length of the
/// path that keeps its distance from corners and posts, not the one that grazes them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClearanceCost {
    /// The clearance every free cell has (m): the reachability grid's `need`.
    pub need: f32,
    /// Width of the band beyond `need` in which a metre costs more (m); 0 turns it off.
    pub band: f32,
    /// The extra cost per metre at the band's inner edge.
    pub extra: f32,
}

impl ClearanceCost {
    /// True if every metre costs 1 (the plain free path).
    pub fn is_flat(&self) -> bool {
        !(self.band > 0.0 && self.extra > 0.0)
    }

    /// The cost per metre of every cell of `cells` (blocked cells too, which no path uses):
    /// each shape lowers the clearance of the cells in its bounding box, grown by
    /// `need + band`, as in [`FreeCells::new`].
    pub fn per_cell(&self, cells: &FreeCells, walls: &[Segment], circles: &[Circle]) -> Vec<f32> {
        let (nx, ny) = (cells.nx, cells.ny);
        if self.is_flat() {
            return vec![1.0; nx * ny];
        }
        let reach = self.need + self.band;
        let mut clear = vec![reach; nx * ny];
        for_cells_near(nx, ny, walls, circles, reach, |k, p, dist| {
            clear[k] = clear[k].min(dist(p));
        });
        clear
            .into_iter()
            .map(|c| {
                let depth = ((reach - c) / self.band).clamp(0.0, 1.0);
                1.0 + self.extra * depth
            })
            .collect()
    }
}

/// The length of the shortest free path from every cell centre to one point (m): `+∞` for the
/// cells that cannot reach it. Paths run through free cells ([`FreeCells`]).
#[derive(Clone, Debug)]
pub struct DistanceField {
    nx: usize,
    ny: usize,
    dist: Vec<f32>,
    /// Cost per metre of each cell (1 for the plain free path).
    cost: Vec<f32>,
}

impl DistanceField {
    /// The fast marching method (Sethian's first-order upwind scheme for `|∇D| = 1`) from
    /// `to` over `cells`: like Dijkstra's search, but each cell's distance solves the eikonal
    /// equation from its two nearest neighbours, so straight paths in any direction come out
    /// within 2.7 % and half a cell of their true length (the open-room test), where a 4- or
    /// 8-neighbour graph overstates diagonal ones by up to 41 % or 8 %. The march starts from the free cells of the 3 × 3
    /// block around `to`, each at its straight-line distance from `to`.
    pub fn new(cells: &FreeCells, to: Point2<f32>) -> Self {
        Self::weighted(cells, to, vec![1.0; cells.nx * cells.ny])
    }

    /// The march of [`DistanceField::new`] with a cost per metre for every cell
    /// ([`ClearanceCost::per_cell`]): each update solves `|∇D| = cost` (`CELL · cost` in place
    /// of `CELL`), and [`DistanceField::distance`]'s last straight stretch costs its cell's
    /// cost per metre. [`DistanceField::new`] is this with every cost 1, which multiplies
    /// exactly: the plain march, bit for bit.
    pub fn weighted(cells: &FreeCells, to: Point2<f32>, cost: Vec<f32>) -> Self {
        use std::cmp::Reverse;
        use std::collections::BinaryHeap;
        let (nx, ny) = (cells.nx, cells.ny);
        let mut dist = vec![f32::INFINITY; nx * ny];
        let mut done = vec![false; nx * ny];
        // non-negative f32s order like their bit patterns
        let mut heap = BinaryHeap::new();
        for k in neighbourhood(nx, ny, to, 1) {
            if cells.free[k] {
                let d = cost[k] * (centre(k % nx, k / nx) - to).norm();
                dist[k] = d;
                heap.push(Reverse((d.to_bits(), k)));
            }
        }
        // a cell's smallest entry pops first; later, stale entries find it done
        while let Some(Reverse((_, k))) = heap.pop() {
            if done[k] {
                continue;
            }
            done[k] = true;
            for t in sides(nx, ny, k).into_iter().flatten() {
                if !cells.free[t] || done[t] {
                    continue;
                }
                let d = eikonal(&dist, nx, ny, t, CELL * cost[t]);
                if d < dist[t] {
                    dist[t] = d;
                    heap.push(Reverse((d.to_bits(), t)));
                }
            }
        }
        Self { nx, ny, dist, cost }
    }

    /// The free-space distance from `p` to the field's point: the least, over the cells of
    /// the 5 × 5 block around `p` (7 × 7 if none of those reaches it), of the cell's distance
    /// plus the straight line from `p` to its centre. Where the robot can be (0.2 m or more
    /// from a wall), no such line crosses a wall: a free cell is 0.26 m or more from it, and
    /// the block's cells are within 0.36 m of `p` (the 7 × 7 fallback's reach 0.5 m, and
    /// only serves where the 5 × 5 block has no reaching cell). `None` where no nearby cell
    /// reaches the point.
    pub fn distance(&self, p: Point2<f32>) -> Option<f32> {
        (2..=3).find_map(|reach| {
            let best = neighbourhood(self.nx, self.ny, p, reach)
                .filter(|&k| self.dist[k].is_finite())
                .map(|k| {
                    self.dist[k] + self.cost[k] * (centre(k % self.nx, k / self.nx) - p).norm()
                })
                .fold(f32::INFINITY, f32::min);
            best.is_finite().then_some(best)
        })
    }
}

/// The cells of the `(2 reach + 1)²` block centred on the cell holding `p` (clipped to the
/// grid; empty if `p` is not a finite point).
fn neighbourhood(
    nx: usize,
    ny: usize,
    p: Point2<f32>,
    reach: usize,
) -> impl Iterator<Item = usize> {
    let ok = p.x.is_finite() && p.y.is_finite();
    let cell = |v: f32, n: usize| ((v / CELL).floor().max(0.0) as usize).min(n - 1);
    let (ci, cj) = if ok {
        (cell(p.x, nx), cell(p.y, ny))
    } else {
        (0, 0)
    };
    let (i0, i1) = (ci.saturating_sub(reach), (ci + reach).min(nx - 1));
    let (j0, j1) = (cj.saturating_sub(reach), (cj + reach).min(ny - 1));
    let rows = if ok { j0..j1 + 1 } else { 0..0 };
    rows.flat_map(move |j| (i0..=i1).map(move |i| j * nx + i))
}

/// The upwind update of cell `k`: `D` with `(D − a)² + (D − b)² = h²` from the nearest
/// neighbour along x (`a`) and along y (`b`), or `min(a, b) + h` when only one of them is
/// near enough to matter; `h` is the cost of crossing the cell (`CELL` times its cost per
/// metre).
fn eikonal(dist: &[f32], nx: usize, ny: usize, k: usize, h: f32) -> f32 {
    let [left, right, below, above] = sides(nx, ny, k);
    let at = |t: Option<usize>| t.map_or(f32::INFINITY, |t| dist[t]);
    let (a, b) = (at(left).min(at(right)), at(below).min(at(above)));
    let (lo, hi) = (a.min(b), a.max(b));
    if hi - lo >= h {
        lo + h
    } else {
        0.5 * (lo + hi + (2.0 * h * h - (hi - lo) * (hi - lo)).sqrt())
    }
}

/// The cells beside cell `k` (left, right, below, above) that lie in the grid.
fn sides(nx: usize, ny: usize, k: usize) -> [Option<usize>; 4] {
    let (i, j) = (k % nx, k / nx);
    [
        (i > 0).then(|| k - 1),
        (i + 1 < nx).then(|| k + 1),
        (j > 0).then(|| k - nx),
        (j + 1 < ny).then(|| k + nx),
    ]
}
/// Calls `visit(cell, its centre, the shape's distance)` for every cell of every shape's
/// bounding box grown by `reach` (a cell is visited once per shape near it).
fn for_cells_near(
    nx: usize,
    ny: usize,
    walls: &[Segment],
    circles: &[Circle],
    reach: f32,
    mut visit: impl FnMut(usize, Point2<f32>, &dyn Fn(Point2<f32>) -> f32),
) {
    let mut boxed = |lo: Point2<f32>, hi: Point2<f32>, dist: &dyn Fn(Point2<f32>) -> f32| {
        let cell = |v: f32, n: usize| ((v / CELL - 0.5).floor().max(0.0) as usize).min(n);
        let (i0, j0) = (cell(lo.x - reach, nx), cell(lo.y - reach, ny));
        let (i1, j1) = (cell(hi.x + reach + CELL, nx), cell(hi.y + reach + CELL, ny));
        for j in j0..j1.min(ny) {
            for i in i0..i1.min(nx) {
                visit(j * nx + i, centre(i, j), dist);
            }
        }
    };
    for w in walls {
        let lo = Point2::new(w.from.x.min(w.to.x), w.from.y.min(w.to.y));
        let hi = Point2::new(w.from.x.max(w.to.x), w.from.y.max(w.to.y));
        boxed(lo, hi, &|p| w.distance_to(p));
    }
    for c in circles {
        let r = Vector2::new(c.radius, c.radius);
        boxed(c.center - r, c.center + r, &|p| c.distance_to(p));
    }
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
            let FreeCells { nx, ny, free } = FreeCells::new(&room, &walls, &circles, need);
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

    fn walled(width: f32, height: f32) -> (Room, Vec<Segment>) {
        let room = Room { width, height };
        let walls = vec![
            Segment::new([0.0, 0.0], [width, 0.0]),
            Segment::new([width, 0.0], [width, height]),
            Segment::new([width, height], [0.0, height]),
            Segment::new([0.0, height], [0.0, 0.0]),
        ];
        (room, walls)
    }

    /// In an open room the free-path distance is the straight line, within the grid's 2.7 %
    /// and a cell.
    #[test]
    fn the_distance_in_an_open_room_is_the_straight_line() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(2);
        let (room, walls) = walled(8.0, 6.0);
        let goal = Point2::new(5.3, 2.2);
        let cells = FreeCells::new(&room, &walls, &[], 0.26);
        let field = DistanceField::new(&cells, goal);
        for _ in 0..500 {
            let p = Point2::new(rng.random_range(0.4..7.6), rng.random_range(0.4..5.6));
            let (d, straight) = (field.distance(p).unwrap(), (p - goal).norm());
            assert!(d >= straight - 1e-4, "{d} < {straight} at {p}");
            assert!(d <= 1.027 * straight + 0.05, "{d} ≫ {straight} at {p}");
        }
    }

    /// Behind a wall the distance goes through the doorway: at least the path around the
    /// doorway's edge at the grid's clearance, and within 10 % and a cell of it (a
    /// first-order march overstates the path around a corner by a few per cent).
    #[test]
    fn behind_a_wall_the_distance_goes_through_the_doorway() {
        let (room, mut walls) = walled(6.0, 4.0);
        // a wall at x = 3 up to y = 3, leaving a 1 m doorway at the top
        walls.push(Segment::new([3.0, 0.0], [3.0, 3.0]));
        let (p, goal) = (Point2::new(1.0, 0.5), Point2::new(5.0, 0.5));
        let need = 0.26;
        let field = DistanceField::new(&FreeCells::new(&room, &walls, &[], need), goal);
        let d = field.distance(p).unwrap();
        let edge = Point2::new(3.0, 3.0 + need);
        let around = (edge - p).norm() + (goal - edge).norm();
        assert!(
            d >= around - 0.02 && d <= 1.1 * around + 0.1,
            "{d} vs {around}"
        );
        // with the doorway closed, the goal's side is cut off
        walls.push(Segment::new([3.0, 3.0], [3.0, 4.0]));
        let field = DistanceField::new(&FreeCells::new(&room, &walls, &[], need), goal);
        assert_eq!(field.distance(p), None);
        assert!(field.distance(Point2::new(4.0, 2.0)).is_some());
    }

    /// A 6 m × 4 m room cut by a wall with a doorway at its top, a post on the start's side,
    /// and a goal on the other side: `(room, walls, circles, goal)`.
    fn wall_and_post() -> (Room, Vec<Segment>, [Circle; 1], Point2<f32>) {
        let (room, mut walls) = walled(6.0, 4.0);
        walls.push(Segment::new([3.0, 0.0], [3.0, 3.0]));
        let circles = [Circle {
            center: Point2::new(1.5, 2.0),
            radius: 0.3,
        }];
        (room, walls, circles, Point2::new(5.0, 0.5))
    }

    /// Along a drive in 1 cm steps, past an obstacle, the distance changes by about the step
    /// at most (it is a path length). Beside an obstacle the march's cells disagree by a few
    /// centimetres (the cells next to blocked ones are updated from one side only), which
    /// bounds how far the progress reward can jump: the reward is a difference of potentials,
    /// so such a jump shifts one step's reward and not the sum over an episode.
    #[test]
    fn the_distance_changes_no_faster_than_the_robot_moves() {
        let (room, walls, circles, goal) = wall_and_post();
        let field = DistanceField::new(&FreeCells::new(&room, &walls, &circles, 0.26), goal);
        let step = 0.01;
        let mut prev = None;
        for k in 0..300 {
            let p = Point2::new(0.5 + k as f32 * step * 0.8, 0.6 + k as f32 * step * 0.6);
            let d = field.distance(p).unwrap();
            if let Some(q) = prev {
                let change: f32 = d - q;
                assert!(change.abs() <= step + 0.05, "jump of {change} at {p}");
            }
            prev = Some(d);
        }
    }

    /// A flat cost is the plain free path, bit for bit; a cost of 2 everywhere doubles it.
    #[test]
    fn a_flat_cost_is_the_plain_field_and_a_uniform_one_scales_it() {
        let (room, walls, circles, goal) = wall_and_post();
        let cells = FreeCells::new(&room, &walls, &circles, 0.26);
        let plain = DistanceField::new(&cells, goal);
        for band in [0.0, 0.5] {
            let flat = ClearanceCost {
                need: 0.26,
                band,
                extra: if band > 0.0 { 0.0 } else { 3.0 },
            };
            assert!(flat.is_flat());
            let field =
                DistanceField::weighted(&cells, goal, flat.per_cell(&cells, &walls, &circles));
            assert_eq!(field.dist, plain.dist);
        }
        let doubled = DistanceField::weighted(&cells, goal, vec![2.0; cells.nx * cells.ny]);
        for (d2, d) in doubled.dist.iter().zip(&plain.dist) {
            assert!(d2.is_finite() == d.is_finite());
            if d.is_finite() {
                assert!((d2 - 2.0 * d).abs() <= 1e-4 * d.max(1.0), "{d2} vs 2 × {d}");
            }
        }
    }

    /// The cost is 1 beyond the band, `1 + extra` at the grid's clearance, linear between.
    #[test]
    fn the_cost_rises_linearly_across_the_band() {
        let (room, walls) = walled(4.0, 4.0);
        let cells = FreeCells::new(&room, &walls, &[], 0.26);
        let cost = ClearanceCost {
            need: 0.26,
            band: 0.5,
            extra: 2.0,
        };
        let per_cell = cost.per_cell(&cells, &walls, &[]);
        // cells on the row through y = 2.05, at x = 0.05, 0.15, …: clearance x to the left wall
        let row = 20 * cells.nx;
        for i in 0..20 {
            let x = (i as f32 + 0.5) * CELL;
            let want = 1.0 + 2.0 * ((0.76 - x) / 0.5).clamp(0.0, 1.0);
            assert!((per_cell[row + i] - want).abs() < 1e-5, "x {x}");
        }
    }

    /// Descending the field from one side of a post to the other: the plain free path grazes
    /// the post at the grid's clearance, the one with a clearance cost passes it wide.
    #[test]
    fn a_clearance_cost_keeps_the_path_off_a_post() {
        let (room, walls) = walled(8.0, 6.0);
        let post = Circle {
            center: Point2::new(4.0, 3.0),
            radius: 0.3,
        };
        let (start, goal) = (Point2::new(1.5, 3.05), Point2::new(6.5, 3.05));
        let cells = FreeCells::new(&room, &walls, &[post], 0.26);
        let cost = ClearanceCost {
            need: 0.26,
            band: 0.5,
            extra: 2.0,
        };
        let per_cell = cost.per_cell(&cells, &walls, &[post]);
        let nearest = |field: &DistanceField| {
            let mut p = start;
            let mut closest = f32::INFINITY;
            for _ in 0..400 {
                if (p - goal).norm() < 0.2 {
                    return closest;
                }
                p = (0..64)
                    .map(|k| {
                        let a = k as f32 * std::f32::consts::TAU / 64.0;
                        p + 0.05 * Vector2::new(a.cos(), a.sin())
                    })
                    .filter_map(|q| field.distance(q).map(|d| (d, q)))
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .expect("a neighbour with a distance")
                    .1;
                closest = closest.min(post.distance_to(p));
            }
            panic!("the descent did not reach the goal");
        };
        let plain = nearest(&DistanceField::new(&cells, goal));
        let wide = nearest(&DistanceField::weighted(&cells, goal, per_cell));
        assert!(plain < 0.4, "plain path's nearest approach {plain}");
        assert!(wide > 0.6, "clearance-cost path's nearest approach {wide}");
    }
}

//! Procedural rooms (docs/design.md §1): every episode a new room of the kinds users build —
//! offices joined by doorways, a corridor with rooms off it, warehouse shelving rows, an open
//! hall with free-standing walls, and on request offices that are dead ends off a corridor —
//! furnished with chairs and tables (thin legs) and 0–15 obstacles of 5–40 cm, all drawn from
//! the episode's seed.

use rand::rngs::StdRng;
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::config::{ObstacleRule, Region, Room, WorldError};
use super::shapes::{Circle, Segment};

/// How procedural rooms are drawn (a world file's `[generator]` section; every field has a
/// default).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeneratorConfig {
    /// Probability that an episode's room is generated rather than the file's own (1: always).
    pub share: f32,
    /// Range of each side of the room (m), drawn independently.
    pub size: [f32; 2],
    /// Range of doorway and gap widths (m).
    pub doorway: [f32; 2],
    /// Range of the number of random obstacles.
    pub clutter: [usize; 2],
    /// Range of their radii (m).
    pub radius: [f32; 2],
    /// Largest number of chairs and tables (four thin legs each).
    pub furniture: usize,
    /// Adds a fifth kind of room, drawn as often as each of the four others: offices off a
    /// corridor, each a dead end with one doorway. Off by default, so the generated test set
    /// (`--world generated`) stays the rooms it has always been.
    pub dead_end_offices: bool,
    /// Range of the width (m) of a dead-end office along its corridor (see
    /// `dead_end_offices`); the last office on each side also takes what is left of the
    /// corridor when that is narrower than the low end.
    pub office_width: [f32; 2],
    /// Probability that an episode's goal is drawn where the free path to it is at least
    /// [`Self::min_detour`] times the straight line (ours, a curriculum towards the rooms where
    /// the way round matters; docs/design.md §1), in the file's own room and in generated ones.
    /// Where no such goal turns up, the episode keeps an ordinary one. 0, the default: goals as
    /// they fall.
    pub detour_share: f32,
    /// The least ratio of free path to straight line of a detour episode (see
    /// [`Self::detour_share`]).
    pub min_detour: f32,
    /// Probability that an episode in a room of dead-end offices starts in one office with
    /// its goal in the office next door, behind the wall they share (ours, a curriculum for
    /// leaving a dead end the way it came in; docs/design.md §1). Where a draw finds no start
    /// or goal in the pair, the layout is drawn again (after the usual number of tries, an
    /// ordinary episode). 0, the default: starts and goals as they fall.
    pub neighbour_share: f32,
}

impl Default for GeneratorConfig {
    fn default() -> Self {
        Self {
            share: 1.0,
            size: [6.0, 14.0],
            doorway: [1.0, 1.5],
            clutter: [0, 15],
            radius: [0.05, 0.4],
            furniture: 3,
            dead_end_offices: false,
            office_width: [2.5, 4.5],
            detour_share: 0.0,
            min_detour: 1.3,
            neighbour_share: 0.0,
        }
    }
}

/// One episode's room: everything a world file's layout sections give, generated.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// The walled room.
    pub room: Room,
    /// The room's walls then the internal ones.
    pub walls: Vec<Segment>,
    /// Obstacles placed with the room (furniture legs, a file's fixed obstacles).
    pub fixed: Vec<Circle>,
    /// How the random obstacles are drawn.
    pub obstacles: ObstacleRule,
    /// Where starts are drawn.
    pub start: Region,
    /// Where goals are drawn.
    pub goal: Region,
    /// Pairs of dead-end offices side by side, sharing a wall (empty in other rooms): where
    /// [`GeneratorConfig::neighbour_share`] draws its starts and goals.
    pub neighbours: Vec<[Region; 2]>,
}

impl Layout {
    /// The index in [`Layout::walls`] of the first internal wall (the room's four come first).
    const FIRST_INTERNAL_WALL: usize = 4;

    /// Adds a fixed post of `radius` at both ends of every internal wall (none for 0): what
    /// [`WorldConfig::wall_end_radius`](super::WorldConfig::wall_end_radius) asks for.
    pub fn add_wall_end_posts(&mut self, radius: f32) {
        if radius <= 0.0 {
            return;
        }
        let internal = &self.walls[Self::FIRST_INTERNAL_WALL.min(self.walls.len())..];
        let ends = internal.iter().flat_map(|w| [w.from, w.to]);
        self.fixed
            .extend(ends.map(|center| Circle { center, radius }));
    }
}

/// Gap (m) kept between the generated structure and the room's walls, so it never seals a part
/// of the room off by itself.
const END_GAP: f32 = 1.0;

fn invalid(field: &str, problem: String) -> WorldError {
    WorldError::Invalid {
        field: format!("generator.{field}"),
        problem,
    }
}

impl GeneratorConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), WorldError> {
        let range = |field: &str, [lo, hi]: [f32; 2], min: f32, max: f32| {
            let ok = lo.is_finite() && hi.is_finite() && min <= lo && lo <= hi && hi <= max;
            if ok {
                Ok(())
            } else {
                Err(invalid(
                    field,
                    format!(
                        "must be [low, high] with {min} ≤ low ≤ high ≤ {max}, got [{lo}, {hi}]"
                    ),
                ))
            }
        };
        for (field, v, min, max) in [
            ("share", self.share, 0.0, 1.0),
            ("detour_share", self.detour_share, 0.0, 1.0),
            ("min_detour", self.min_detour, 1.0, 10.0),
            ("neighbour_share", self.neighbour_share, 0.0, 1.0),
        ] {
            if !(min..=max).contains(&v) {
                return Err(invalid(
                    field,
                    format!("must be in [{min}, {max}], got {v}"),
                ));
            }
        }
        range("size", self.size, 4.0, 40.0)?;
        range("doorway", self.doorway, 0.5, 5.0)?;
        range("radius", self.radius, 0.01, 1.0)?;
        range("office_width", self.office_width, 2.0, 14.0)?;
        let [lo, hi] = self.clutter;
        if lo > hi || hi > 64 {
            return Err(invalid(
                "clutter",
                format!("must be [low, high] with low ≤ high ≤ 64, got [{lo}, {hi}]"),
            ));
        }
        if self.furniture > 16 {
            return Err(invalid(
                "furniture",
                format!("at most 16, got {}", self.furniture),
            ));
        }
        Ok(())
    }

    /// Draws a room. The robot's `radius` sets how far clutter keeps from walls and from each
    /// other, so that most gaps stay passable (reachability is still checked per episode).
    pub fn generate(&self, rng: &mut StdRng, robot_radius: f32) -> Layout {
        let w = rng.random_range(self.size[0]..=self.size[1]);
        let h = rng.random_range(self.size[0]..=self.size[1]);
        let room = Room {
            width: w,
            height: h,
        };
        let mut walls = room_walls(w, h);
        let mut neighbours = Vec::new();
        let kinds = if self.dead_end_offices { 5 } else { 4 };
        match rng.random_range(0..kinds) {
            0 => self.offices(rng, w, h, &mut walls),
            1 => self.corridor(rng, w, h, &mut walls),
            2 => shelves(rng, w, h, &mut walls),
            3 => open_hall(rng, w, h, &mut walls),
            _ => self.dead_end_offices(rng, w, h, &mut walls, &mut neighbours),
        }
        let mut fixed = Vec::new();
        for _ in 0..rng.random_range(0..=self.furniture) {
            furniture(rng, w, h, &walls, &mut fixed);
        }
        let (lo, hi) = (self.radius[0], self.radius[1]);
        let margin = robot_radius + 0.05;
        let region = Region {
            min: [margin + 0.1, margin + 0.1],
            max: [w - margin - 0.1, h - margin - 0.1],
        };
        Layout {
            room,
            walls,
            fixed,
            obstacles: ObstacleRule {
                count: rng.random_range(self.clutter[0]..=self.clutter[1]),
                radius_min: lo,
                radius_max: hi,
                clearance: 2.0 * robot_radius + 0.1,
            },
            start: region,
            goal: region,
            neighbours,
        }
    }

    fn door_width(&self, rng: &mut StdRng) -> f32 {
        rng.random_range(self.doorway[0]..=self.doorway[1])
    }

    /// One to three partitions across the room, each with one or two doorways.
    fn offices(&self, rng: &mut StdRng, w: f32, h: f32, walls: &mut Vec<Segment>) {
        let vertical = rng.random_bool(0.5);
        let (long, across) = if vertical { (w, h) } else { (h, w) };
        let parts = rng
            .random_range(1..=3usize)
            .min((long / 3.0) as usize)
            .max(1);
        for i in 0..parts {
            let at = long * (i as f32 + 1.0) / (parts as f32 + 1.0) + rng.random_range(-0.5..=0.5);
            let doors = rng.random_range(1..=2usize);
            let line = self.pieces_with_doors(rng, (0.0, across), doors);
            for (a, b) in line {
                walls.push(if vertical {
                    Segment::new([at, a], [at, b])
                } else {
                    Segment::new([a, at], [b, at])
                });
            }
        }
    }

    /// A corridor 1.2–2 m wide along the room's long side, its two walls pierced by doorways
    /// and stopping short of the end walls.
    fn corridor(&self, rng: &mut StdRng, w: f32, h: f32, walls: &mut Vec<Segment>) {
        let along_x = w >= h;
        let (long, across) = if along_x { (w, h) } else { (h, w) };
        let width = rng.random_range(1.2..=2.0);
        let centre = rng.random_range(across * 0.35..=across * 0.65);
        for side in [centre - width / 2.0, centre + width / 2.0] {
            let doors = rng.random_range(1..=2usize);
            let span = (END_GAP, long - END_GAP);
            for (a, b) in self.pieces_with_doors(rng, span, doors) {
                walls.push(if along_x {
                    Segment::new([a, side], [b, side])
                } else {
                    Segment::new([side, a], [side, b])
                });
            }
        }
    }

    /// Offices off a corridor, as in an office building: a corridor 1.2–2 m wide along the
    /// room's long side, wall to wall, and on each side of it offices
    /// [`Self::office_width`] wide (2.5–4.5 m by default), each
    /// with one doorway onto the corridor and no other way out. Every office is reachable and
    /// a dead end: a robot that enters the wrong one has to leave the way it came. Each pair
    /// of offices side by side goes to `neighbours`.
    fn dead_end_offices(
        &self,
        rng: &mut StdRng,
        w: f32,
        h: f32,
        walls: &mut Vec<Segment>,
        neighbours: &mut Vec<[Region; 2]>,
    ) {
        let along_x = w >= h;
        let (long, across) = if along_x { (w, h) } else { (h, w) };
        let point = |[a, c]: [f32; 2]| if along_x { [a, c] } else { [c, a] };
        let segment = |a: [f32; 2], b: [f32; 2]| Segment::new(point(a), point(b));
        // the office between `along` ends `a0`, `a1` and `across` ends `c0`, `c1`
        let office = |a0: f32, a1: f32, c0: f32, c1: f32| {
            let (p, q) = (point([a0, c0]), point([a1, c1]));
            Region {
                min: [p[0].min(q[0]), p[1].min(q[1])],
                max: [p[0].max(q[0]), p[1].max(q[1])],
            }
        };
        // Both sides at least 2 m deep (rooms are at least 6 m across).
        let width = rng.random_range(1.2..=2.0f32);
        let centre = rng
            .random_range(2.0 + width / 2.0..=(across - 2.0 - width / 2.0).max(2.0 + width / 2.0));
        let [narrowest, widest] = self.office_width;
        for (side, outer) in [(centre - width / 2.0, 0.0), (centre + width / 2.0, across)] {
            let mut at = 0.0;
            let mut previous: Option<Region> = None;
            while at < long {
                let mut next = at + rng.random_range(narrowest..=widest);
                if long - next < narrowest {
                    next = long;
                }
                for (a, b) in self.pieces_with_doors(rng, (at, next), 1) {
                    walls.push(segment([a, side], [b, side]));
                }
                if next < long {
                    walls.push(segment([next, side], [next, outer]));
                }
                let this = office(at, next, side, outer);
                if let Some(before) = previous {
                    neighbours.push([before, this]);
                }
                previous = Some(this);
                at = next;
            }
        }
    }

    /// Splits `span` into wall pieces around `doors` doorways placed at random, none closer
    /// than 0.3 m to an end.
    fn pieces_with_doors(
        &self,
        rng: &mut StdRng,
        (start, end): (f32, f32),
        doors: usize,
    ) -> Vec<(f32, f32)> {
        let len = end - start;
        let mut pieces = Vec::new();
        let slot = len / doors as f32;
        let mut cursor = start;
        for d in 0..doors {
            let width = self.door_width(rng).min(slot - 0.6);
            if width <= 0.0 {
                continue;
            }
            let lo = start + slot * d as f32 + 0.3;
            let hi = start + slot * (d as f32 + 1.0) - 0.3 - width;
            let at = if hi > lo {
                rng.random_range(lo..=hi)
            } else {
                lo
            };
            if at - cursor > 0.05 {
                pieces.push((cursor, at));
            }
            cursor = at + width;
        }
        if end - cursor > 0.05 {
            pieces.push((cursor, end));
        }
        pieces
    }
}

fn room_walls(w: f32, h: f32) -> Vec<Segment> {
    vec![
        Segment::new([0.0, 0.0], [w, 0.0]),
        Segment::new([w, 0.0], [w, h]),
        Segment::new([w, h], [0.0, h]),
        Segment::new([0.0, h], [0.0, 0.0]),
    ]
}

/// An axis-aligned box as four walls.
fn push_box(walls: &mut Vec<Segment>, lo: [f32; 2], hi: [f32; 2]) {
    walls.push(Segment::new([lo[0], lo[1]], [hi[0], lo[1]]));
    walls.push(Segment::new([hi[0], lo[1]], [hi[0], hi[1]]));
    walls.push(Segment::new([hi[0], hi[1]], [lo[0], hi[1]]));
    walls.push(Segment::new([lo[0], hi[1]], [lo[0], lo[1]]));
}

/// Warehouse shelving: parallel rows 0.4–0.8 m deep with aisles 1.2–2.2 m wide between
/// them, a cross aisle at each end, and sometimes a row split in two by a gap.
fn shelves(rng: &mut StdRng, w: f32, h: f32, walls: &mut Vec<Segment>) {
    let along_x = rng.random_bool(0.5);
    let (long, across) = if along_x { (w, h) } else { (h, w) };
    let depth = rng.random_range(0.4..=0.8);
    let aisle = rng.random_range(1.2..=2.2);
    let end_gap = rng.random_range(END_GAP..=2.0f32.min(long / 4.0).max(END_GAP));
    let mut at = aisle;
    while at + depth + aisle <= across {
        let mut pieces = vec![(end_gap, long - end_gap)];
        if long > 8.0 && rng.random_bool(0.4) {
            let mid = rng.random_range(long * 0.35..=long * 0.65);
            let gap = rng.random_range(1.0..=1.6);
            pieces = vec![
                (end_gap, mid - gap / 2.0),
                (mid + gap / 2.0, long - end_gap),
            ];
        }
        for (a, b) in pieces {
            if b - a < 0.5 {
                continue;
            }
            let (lo, hi) = if along_x {
                ([a, at], [b, at + depth])
            } else {
                ([at, a], [at + depth, b])
            };
            push_box(walls, lo, hi);
        }
        at += depth + aisle;
    }
}

/// An open hall with up to three free-standing walls 1–4 m long at any angle, and pillars of
/// the clutter.
fn open_hall(rng: &mut StdRng, w: f32, h: f32, walls: &mut Vec<Segment>) {
    for _ in 0..rng.random_range(0..=3) {
        let len = rng.random_range(1.0..=4.0f32);
        let angle = rng.random_range(0.0..std::f32::consts::PI);
        let (dx, dy) = (len * angle.cos() / 2.0, len * angle.sin() / 2.0);
        let cx =
            rng.random_range(END_GAP + dx.abs()..=(w - END_GAP - dx.abs()).max(END_GAP + dx.abs()));
        let cy =
            rng.random_range(END_GAP + dy.abs()..=(h - END_GAP - dy.abs()).max(END_GAP + dy.abs()));
        walls.push(Segment::new([cx - dx, cy - dy], [cx + dx, cy + dy]));
    }
}

/// A chair or table: four legs 2–4 cm thick at the corners of a 0.45–1.2 m square, placed
/// away from walls and other furniture when a spot turns up.
fn furniture(rng: &mut StdRng, w: f32, h: f32, walls: &[Segment], fixed: &mut Vec<Circle>) {
    let side = rng.random_range(0.45..=1.2f32);
    let leg = rng.random_range(0.02..=0.04);
    for _ in 0..50 {
        let x = rng.random_range(0.3..=(w - side - 0.3));
        let y = rng.random_range(0.3..=(h - side - 0.3));
        let legs =
            [[x, y], [x + side, y], [x, y + side], [x + side, y + side]].map(|[x, y]| Circle {
                center: nalgebra::Point2::new(x, y),
                radius: leg,
            });
        let free = legs.iter().all(|l| {
            walls.iter().all(|s| s.distance_to(l.center) > 0.5)
                && fixed.iter().all(|o| o.distance_to(l.center) > 0.5)
        });
        if free {
            fixed.extend_from_slice(&legs);
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn generated_rooms_are_seeded_sized_and_walled_inside() {
        let g = GeneratorConfig::default();
        for seed in 0..300 {
            let a = g.generate(&mut StdRng::seed_from_u64(seed), 0.2);
            let b = g.generate(&mut StdRng::seed_from_u64(seed), 0.2);
            assert_eq!(a, b, "seed {seed}");
            let Room { width, height } = a.room;
            assert!((6.0..=14.0).contains(&width) && (6.0..=14.0).contains(&height));
            let inside = |p: nalgebra::Point2<f32>| {
                (-1e-4..=width + 1e-4).contains(&p.x) && (-1e-4..=height + 1e-4).contains(&p.y)
            };
            for s in &a.walls {
                assert!(inside(s.from) && inside(s.to), "seed {seed}: {s:?}");
            }
            assert!(a.obstacles.count <= 15);
            assert!(a.fixed.len() <= 12 && a.fixed.len() % 4 == 0);
        }
    }

    /// A fingerprint of the walls, furniture and clutter rule of the rooms of seeds 0–99.
    fn fingerprint(g: &GeneratorConfig) -> u64 {
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        let mut mix = |v: u32| {
            h ^= u64::from(v);
            h = h.wrapping_mul(0x0100_0000_01b3);
        };
        for seed in 0..100 {
            let l = g.generate(&mut StdRng::seed_from_u64(seed), 0.2);
            mix(l.room.width.to_bits());
            mix(l.room.height.to_bits());
            for s in &l.walls {
                [s.from.x, s.from.y, s.to.x, s.to.y]
                    .iter()
                    .for_each(|v| mix(v.to_bits()));
            }
            for c in &l.fixed {
                [c.center.x, c.center.y, c.radius]
                    .iter()
                    .for_each(|v| mix(v.to_bits()));
            }
            mix(l.obstacles.count as u32);
        }
        h
    }

    /// The generated test set is `--world generated`'s test seeds: a change to the default
    /// generator would silently change every figure measured on it. This pins its rooms.
    #[test]
    fn the_default_generator_draws_the_rooms_it_always_has() {
        assert_eq!(
            fingerprint(&GeneratorConfig::default()),
            8_078_832_737_831_241_105
        );
    }

    /// Generators of dead-end offices at the default widths and at wider ones.
    fn dead_end_generators() -> impl Iterator<Item = GeneratorConfig> {
        [[2.5, 4.5], [4.0, 6.5]]
            .into_iter()
            .map(|office_width| GeneratorConfig {
                dead_end_offices: true,
                office_width,
                ..GeneratorConfig::default()
            })
    }

    /// Seed `seed`'s room of 6–14 m a side with `g`'s dead-end offices: its sides and walls.
    fn dead_end_room(g: &GeneratorConfig, seed: u64) -> (f32, f32, Vec<Segment>) {
        let rng = &mut StdRng::seed_from_u64(seed);
        let (w, h) = (rng.random_range(6.0..=14.0), rng.random_range(6.0..=14.0));
        let mut walls = room_walls(w, h);
        g.dead_end_offices(rng, w, h, &mut walls, &mut Vec::new());
        (w, h, walls)
    }

    #[test]
    fn dead_end_offices_leave_no_part_of_a_room_sealed_off() {
        for g in dead_end_generators() {
            assert_ne!(fingerprint(&g), fingerprint(&GeneratorConfig::default()));
            for seed in 0..200 {
                let (w, h, walls) = dead_end_room(&g, seed);
                // The room's four, and at least one office a side: two wall pieces round its door.
                assert!(walls.len() >= 8, "seed {seed}: {} walls", walls.len());
                let room = Room {
                    width: w,
                    height: h,
                };
                // The robot's disc (0.2 m) with the reachability check's margin.
                let cells = super::super::FreeCells::new(&room, &walls, &[], 0.26);
                let from = cells.first_free().expect("a room has free space");
                let reached = super::super::ReachGrid::from_cells(&cells, from).reached_cells();
                assert_eq!(reached, cells.count(), "seed {seed}: an office sealed off");
            }
        }
    }

    /// Every dead-end office is at least `office_width`'s low end wide and at most both ends
    /// together (the last one on a side takes the remainder).
    #[test]
    fn dead_end_offices_are_as_wide_as_asked() {
        for g in dead_end_generators() {
            let office_width = g.office_width;
            let [narrowest, widest] = office_width;
            for seed in 0..200 {
                let (w, h, walls) = dead_end_room(&g, seed);
                let (long, across) = if w >= h { (w, h) } else { (h, w) };
                // In the long side's frame: (along, across) of each end.
                let frame = |p: nalgebra::Point2<f32>| if w >= h { (p.x, p.y) } else { (p.y, p.x) };
                for outer in [0.0, across] {
                    let mut cuts: Vec<f32> = walls[4..]
                        .iter()
                        .map(|s| (frame(s.from), frame(s.to)))
                        .filter(|&((a0, _), (a1, c1))| a0 == a1 && c1 == outer)
                        .map(|((a0, _), _)| a0)
                        .collect();
                    if long >= narrowest + widest {
                        assert!(
                            !cuts.is_empty(),
                            "{office_width:?}, seed {seed}: no partition"
                        );
                    }
                    cuts.extend([0.0, long]);
                    cuts.sort_by(f32::total_cmp);
                    for pair in cuts.windows(2) {
                        let width = pair[1] - pair[0];
                        assert!(
                            width >= narrowest.min(long) - 1e-4
                                && width <= narrowest + widest + 1e-4,
                            "{office_width:?}, seed {seed}: an office {width} m wide"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn a_bad_generator_field_is_refused_by_name() {
        let refused = |g: GeneratorConfig| g.validate().unwrap_err().to_string();
        let d = GeneratorConfig::default;
        let bad_size = refused(GeneratorConfig {
            size: [10.0, 6.0],
            ..d()
        });
        assert!(bad_size.contains("generator.size"), "{bad_size}");
        let bad_clutter = refused(GeneratorConfig {
            clutter: [3, 100],
            ..d()
        });
        assert!(bad_clutter.contains("generator.clutter"), "{bad_clutter}");
        let bad_share = refused(GeneratorConfig {
            share: f32::NAN,
            ..d()
        });
        assert!(bad_share.contains("generator.share"), "{bad_share}");
        let bad_office = refused(GeneratorConfig {
            office_width: [1.0, 3.0],
            ..d()
        });
        assert!(
            bad_office.contains("generator.office_width"),
            "{bad_office}"
        );
    }
}

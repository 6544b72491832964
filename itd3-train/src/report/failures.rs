//! Why episodes fail: each failed episode gets a cause and a picture (the room, the path, the
//! last LiDAR scan), and the causes are counted — the tool for finding the next thing to fix.
//!
//! Causes, decided from the final state:
//! - a collision is **clipped while turning** when the robot was turning hard (`|angular
//!   action| > 0.3`) and what it touched lies more than 60° off its heading (a side swipe);
//!   otherwise it is named by what was hit: a **wall face**, a **wall end** (within 5 cm of an
//!   end that no other wall continues), a **thin post** (radius below 6 cm) or an **obstacle**;
//! - a timeout is **standing** when the robot covered under 0.5 m in its last 100 steps,
//!   **circling** when it moved but ended within 1 m of where it was 100 steps before, and
//!   **wandering** otherwise.
//!
//! Every episode, failed or not, is also filed by its **detour**: the free path from the start
//! to the goal over the straight line ([`DETOUR_BANDS`]). A mapless policy steers by the
//! straight-line bearing and what its LiDAR shows, so the outcome by detour says how much of
//! what fails is the way round walls it cannot see past.
//!
//! Every episode is also one row of `episodes.csv` (start, goal, where it ended, how, after
//! how many steps): the table to find *where* in a room episodes fail.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use nalgebra::{Point2, Vector2};
use serde::Serialize;

use crate::env::world::NavWorld;
use crate::env::Outcome;
use crate::report::render::{draw_episodes, EpisodeTrace, RenderError};
use crate::rl::agent::Policy;
use crate::rl::eval::{evaluate, EvalReport};
use crate::rl::seeds::EpisodeSet;

/// Why an episode failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Cause {
    /// Drove into the face of a wall.
    WallFace,
    /// Drove into the free end of a wall.
    WallEnd,
    /// Hit a circular obstacle of 6 cm radius or more.
    Obstacle,
    /// Hit a thin post (a chair or table leg).
    ThinPost,
    /// Swiped something with its side while turning hard.
    ClippedTurning,
    /// Timed out having nearly stopped.
    Standing,
    /// Timed out moving in circles on the spot.
    Circling,
    /// Timed out while still moving about.
    Wandering,
}

impl Cause {
    /// Every cause, in table order.
    pub const ALL: [Cause; 8] = [
        Cause::WallFace,
        Cause::WallEnd,
        Cause::Obstacle,
        Cause::ThinPost,
        Cause::ClippedTurning,
        Cause::Standing,
        Cause::Circling,
        Cause::Wandering,
    ];

    /// The cause's name in tables and file names.
    pub fn name(self) -> &'static str {
        match self {
            Cause::WallFace => "wall-face",
            Cause::WallEnd => "wall-end",
            Cause::Obstacle => "obstacle",
            Cause::ThinPost => "thin-post",
            Cause::ClippedTurning => "clipped-turning",
            Cause::Standing => "standing",
            Cause::Circling => "circling",
            Cause::Wandering => "wandering",
        }
    }

    /// True for the collision causes.
    pub fn is_collision(self) -> bool {
        !matches!(self, Cause::Standing | Cause::Circling | Cause::Wandering)
    }
}

impl fmt::Display for Cause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Angular action above which a robot counts as turning hard.
const HARD_TURN: f32 = 0.3;
/// Contact bearing (rad) beyond which a hit is on the robot's side.
const SIDE_BEARING: f32 = std::f32::consts::FRAC_PI_3;
/// Radius (m) below which an obstacle is a thin post.
const THIN_POST: f32 = 0.06;
/// Steps a timeout looks back over.
const TIMEOUT_WINDOW: usize = 100;

/// Names the collision of a robot at `world`'s current (colliding) pose.
pub fn collision_cause(world: &NavWorld) -> Cause {
    let pose = world.pose();
    let p = pose.position;
    // the nearest surface point and what it belongs to
    let mut best = (f32::INFINITY, p, Cause::WallFace);
    let walls = world.walls();
    for (i, w) in walls.iter().enumerate() {
        let c = w.closest_point(p);
        let d = (p - c).norm();
        if d < best.0 {
            let free_end = |end: Point2<f32>| {
                (end - c).norm() < 0.05
                    && walls
                        .iter()
                        .enumerate()
                        .all(|(j, o)| j == i || o.distance_to(end) > 1e-3)
            };
            let kind = if free_end(w.from) || free_end(w.to) {
                Cause::WallEnd
            } else {
                Cause::WallFace
            };
            best = (d, c, kind);
        }
    }
    for o in world.obstacles() {
        let d = o.distance_to(p);
        if d < best.0 {
            let dir = (p - o.center).try_normalize(1e-9).unwrap_or(Vector2::x());
            let at_wall_end = walls
                .iter()
                .any(|w| (w.from - o.center).norm() < 1e-3 || (w.to - o.center).norm() < 1e-3);
            // a post at a wall's end (`wall_end_radius`) is that wall's end
            let kind = if at_wall_end {
                Cause::WallEnd
            } else if o.radius < THIN_POST {
                Cause::ThinPost
            } else {
                Cause::Obstacle
            };
            best = (d, o.center + dir * o.radius, kind);
        }
    }
    let (_, contact, kind) = best;
    let to_contact = contact - p;
    let bearing = itd3_core::geometry::wrap_angle(to_contact.y.atan2(to_contact.x) - pose.heading);
    if world.prev_action()[1].abs() > HARD_TURN && bearing.abs() > SIDE_BEARING {
        Cause::ClippedTurning
    } else {
        kind
    }
}

/// Names a timeout from the robot's path (start first).
pub fn timeout_cause(path: &[Point2<f32>]) -> Cause {
    let tail = &path[path.len().saturating_sub(TIMEOUT_WINDOW + 1)..];
    let travelled: f32 = tail.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    let net = match (tail.first(), tail.last()) {
        (Some(a), Some(b)) => (b - a).norm(),
        _ => 0.0,
    };
    if travelled < 0.5 {
        Cause::Standing
    } else if net < 1.0 {
        Cause::Circling
    } else {
        Cause::Wandering
    }
}

/// Lower edges of the detour bands outcomes are counted in (free path / straight line); the
/// last band is open-ended.
pub const DETOUR_BANDS: [f32; 5] = [1.0, 1.1, 1.3, 1.6, 2.0];

/// How one episode began and ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeRecord {
    /// Where the robot started (world frame, m).
    pub start: Point2<f32>,
    /// Where the goal was.
    pub goal: Point2<f32>,
    /// Where the robot was when the episode ended.
    pub end: Point2<f32>,
    /// Steps it lasted.
    pub steps: usize,
    /// Free path from the start to the goal over the straight line (`None` if the grid finds
    /// no path, which a generated room never has).
    pub detour: Option<f32>,
    /// How it ended.
    pub outcome: Outcome,
}

/// Success, collision and timeout counts of the episodes of one detour band.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BandCounts {
    /// Episodes that reached the goal.
    pub goals: usize,
    /// Episodes that collided.
    pub collisions: usize,
    /// Episodes that timed out.
    pub timeouts: usize,
}

impl BandCounts {
    /// Episodes in the band.
    pub fn episodes(&self) -> usize {
        self.goals + self.collisions + self.timeouts
    }
}

/// The band of [`DETOUR_BANDS`] a detour falls in (the first for `None` or below 1, which
/// the grid's rounding can give a straight path).
pub fn detour_band(detour: Option<f32>) -> usize {
    let d = detour.unwrap_or(1.0);
    DETOUR_BANDS.iter().rposition(|lo| d >= *lo).unwrap_or(0)
}

/// One failed episode.
#[derive(Clone, Debug, Serialize)]
pub struct Failure {
    /// Index of the episode in the evaluated set.
    pub episode: usize,
    /// Why it failed.
    pub cause: Cause,
    /// Steps it lasted.
    pub steps: usize,
}

/// The failures of an evaluation and their counts by cause.
#[derive(Clone, Debug)]
pub struct FailureReport {
    /// The evaluation's rates.
    pub eval: EvalReport,
    /// Every failed episode, in order.
    pub failures: Vec<Failure>,
    /// Every episode's record, in order.
    pub episodes: Vec<EpisodeRecord>,
}

impl FailureReport {
    /// Failed episodes per cause (every cause listed, zeros included).
    pub fn counts(&self) -> BTreeMap<Cause, usize> {
        let mut m: BTreeMap<Cause, usize> = Cause::ALL.iter().map(|c| (*c, 0)).collect();
        for f in &self.failures {
            *m.entry(f.cause).or_default() += 1;
        }
        m
    }

    /// One row per episode as CSV:
    /// `episode,start_x,start_y,goal_x,goal_y,end_x,end_y,detour,outcome,cause,steps` (metres
    /// in the world frame; `detour` empty where the grid found no path, `cause` empty for a
    /// success).
    pub fn episodes_csv(&self) -> String {
        let mut s = String::from(
            "episode,start_x,start_y,goal_x,goal_y,end_x,end_y,detour,outcome,cause,steps\n",
        );
        let mut failures = self.failures.iter().peekable();
        for (k, e) in self.episodes.iter().enumerate() {
            let cause = match failures.next_if(|f| f.episode == k) {
                Some(f) => f.cause.to_string(),
                None => String::new(),
            };
            let detour = e.detour.map_or(String::new(), |d| format!("{d:.3}"));
            let outcome = match e.outcome {
                Outcome::Running => "running",
                Outcome::Goal => "goal",
                Outcome::Collision => "collision",
                Outcome::Timeout => "timeout",
            };
            s.push_str(&format!(
                "{k},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{detour},{outcome},{cause},{}\n",
                e.start.x, e.start.y, e.goal.x, e.goal.y, e.end.x, e.end.y, e.steps
            ));
        }
        s
    }

    /// The table of causes as CSV: `cause,kind,episodes,share` (share of all episodes).
    pub fn table_csv(&self) -> String {
        let n = self.eval.episodes.max(1) as f64;
        let mut s = String::from("cause,kind,episodes,share\n");
        for (c, k) in self.counts() {
            let kind = if c.is_collision() {
                "collision"
            } else {
                "timeout"
            };
            s.push_str(&format!("{c},{kind},{k},{:.4}\n", k as f64 / n));
        }
        s
    }

    /// Outcomes per detour band, one entry per band of [`DETOUR_BANDS`].
    pub fn by_detour(&self) -> [BandCounts; DETOUR_BANDS.len()] {
        let mut bands = [BandCounts::default(); DETOUR_BANDS.len()];
        for e in &self.episodes {
            let b = &mut bands[detour_band(e.detour)];
            match e.outcome {
                Outcome::Goal => b.goals += 1,
                Outcome::Collision => b.collisions += 1,
                Outcome::Timeout | Outcome::Running => b.timeouts += 1,
            }
        }
        bands
    }

    /// The outcomes by detour as CSV: `detour_from,detour_to,episodes,success,collision,timeout`
    /// (rates within the band; the last band's upper edge is `inf`).
    pub fn detour_csv(&self) -> String {
        let mut s = String::from("detour_from,detour_to,episodes,success,collision,timeout\n");
        for (i, b) in self.by_detour().iter().enumerate() {
            let n = b.episodes().max(1) as f64;
            s.push_str(&format!(
                "{},{},{},{:.4},{:.4},{:.4}\n",
                DETOUR_BANDS[i],
                band_end(i).map_or("inf".to_string(), |e| e.to_string()),
                b.episodes(),
                b.goals as f64 / n,
                b.collisions as f64 / n,
                b.timeouts as f64 / n
            ));
        }
        s
    }

    /// The outcomes by detour as aligned text.
    pub fn detour_text(&self) -> String {
        let mut s = String::from(
            "by detour (free path / straight line): episodes, success / collision / timeout\n",
        );
        for (i, b) in self.by_detour().iter().enumerate() {
            let n = b.episodes().max(1) as f64;
            let band = match band_end(i) {
                Some(e) => format!("{:.1}–{:.1}", DETOUR_BANDS[i], e),
                None => format!("≥ {:.1}", DETOUR_BANDS[i]),
            };
            s.push_str(&format!(
                "  {band:<9} {:>5}  {:>5.1} / {:>5.1} / {:>5.1} %\n",
                b.episodes(),
                100.0 * b.goals as f64 / n,
                100.0 * b.collisions as f64 / n,
                100.0 * b.timeouts as f64 / n
            ));
        }
        s
    }

    /// The table of causes as aligned text.
    pub fn table_text(&self) -> String {
        let n = self.eval.episodes.max(1) as f64;
        let mut s = format!(
            "{} failures in {} episodes\n",
            self.failures.len(),
            self.eval.episodes
        );
        for (c, k) in self.counts() {
            s.push_str(&format!(
                "  {:<16} {:>5}  {:>5.1} %\n",
                c.name(),
                k,
                100.0 * k as f64 / n
            ));
        }
        s
    }
}

/// The upper edge of detour band `i` (`None` for the last).
fn band_end(i: usize) -> Option<f32> {
    DETOUR_BANDS.get(i + 1).copied()
}

/// Evaluates `policy` on the first `episodes` of `set` and writes, into `dir`, a picture of
/// each of the first `max_pictures` failures (`failure-<episode>-<cause>.png`), the table of
/// causes (`causes.csv`), the outcomes by detour (`detours.csv`) and one row per episode
/// (`episodes.csv`).
pub fn evaluate_failures(
    policy: &mut dyn Policy,
    world: &mut NavWorld,
    episodes: usize,
    set: EpisodeSet,
    dir: &Path,
    max_pictures: usize,
) -> Result<FailureReport, RenderError> {
    let mut failures = Vec::new();
    let mut records = Vec::with_capacity(episodes);
    let mut trace: Option<(usize, EpisodeTrace)> = None;
    let mut drawn = Ok(());
    let eval = evaluate(policy, world, episodes, set, |k, w, outcome| {
        // the first call of an episode comes right after its reset
        if trace.as_ref().is_none_or(|(e, _)| *e != k) {
            trace = Some((k, EpisodeTrace::begin(w)));
            let straight = (w.goal() - w.pose().position).norm();
            let detour = w.free_path_distance().map(|d| d / straight.max(1e-6));
            let start = w.pose().position;
            records.push(EpisodeRecord {
                start,
                goal: w.goal(),
                end: start,
                steps: 0,
                detour,
                outcome: Outcome::Running,
            });
            return;
        }
        let Some((_, t)) = trace.as_mut() else {
            return;
        };
        t.record(w);
        if outcome == Outcome::Running {
            return;
        }
        let steps = t.path.len() - 1;
        if let Some(last) = records.last_mut() {
            last.end = w.pose().position;
            last.steps = steps;
            last.outcome = outcome;
        }
        if matches!(outcome, Outcome::Collision | Outcome::Timeout) {
            let cause = if outcome == Outcome::Collision {
                collision_cause(w)
            } else {
                timeout_cause(&t.path)
            };
            failures.push(Failure {
                episode: k,
                cause,
                steps,
            });
            if failures.len() <= max_pictures && drawn.is_ok() {
                t.outcome = outcome;
                t.scan = scan_points(w);
                t.caption = format!("episode {k}: {cause} after {steps} steps");
                let file = dir.join(format!("failure-{k:04}-{cause}.png"));
                drawn = draw_episodes(std::slice::from_ref(t), &file);
            }
        }
    });
    drawn?;
    let report = FailureReport {
        eval,
        failures,
        episodes: records,
    };
    for (name, text) in [
        ("causes.csv", report.table_csv()),
        ("detours.csv", report.detour_csv()),
        ("episodes.csv", report.episodes_csv()),
    ] {
        let file = dir.join(name);
        std::fs::write(&file, text).map_err(|e| RenderError::new(&file, e.to_string()))?;
    }
    Ok(report)
}

/// End points (world frame) of the latest scan's rays, each at its return or at the sensor's
/// range when nothing was in range.
pub fn scan_points(world: &NavWorld) -> Vec<Point2<f32>> {
    let scan = world.scan();
    let pose = world.pose();
    let range = world.config().sensor.max_range;
    scan.ranges
        .iter()
        .enumerate()
        .map(|(k, &r)| {
            let r = if r.is_finite() { r.min(range) } else { range };
            let a = pose.heading + scan.angle_min + k as f32 * scan.angle_increment;
            pose.position + Vector2::new(a.cos(), a.sin()) * r
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::world::{Circle, WorldConfig};
    use crate::env::Env;
    use itd3_core::Pose2;

    fn empty() -> NavWorld {
        let mut c = WorldConfig::default();
        c.obstacles.count = 0;
        NavWorld::new(c).unwrap()
    }

    /// Drives straight from `pose` until the episode ends; the world at that moment.
    fn drive(mut w: NavWorld, pose: Pose2, turn: f32) -> NavWorld {
        let mut obs = vec![0.0; w.obs_dim()];
        w.set_scene(pose, Point2::new(9.5, 9.5), &mut obs);
        for _ in 0..200 {
            if w.step(&[1.0, turn], &mut obs).done() {
                break;
            }
        }
        w
    }

    #[test]
    fn collisions_are_named_by_what_was_hit() {
        // the default world's internal wall y = 3.3 runs from x = 2 to 6
        let face = drive(
            empty(),
            Pose2::new(4.0, 1.5, std::f32::consts::FRAC_PI_2),
            0.0,
        );
        assert_eq!(collision_cause(&face), Cause::WallFace);
        let end = drive(empty(), Pose2::new(0.5, 3.3, 0.0), 0.0);
        assert_eq!(collision_cause(&end), Cause::WallEnd);
        let mut w = empty();
        w.set_obstacles(&[Circle {
            center: Point2::new(8.0, 1.0),
            radius: 0.03,
        }]);
        let post = drive(w, Pose2::new(7.0, 1.0, 0.0), 0.0);
        assert_eq!(collision_cause(&post), Cause::ThinPost);
        // a post at a wall's end (`wall_end_radius`) is the wall's end
        let mut c = WorldConfig::default();
        c.obstacles.count = 0;
        c.wall_end_radius = 0.05;
        let capped = drive(NavWorld::new(c).unwrap(), Pose2::new(0.5, 3.3, 0.0), 0.0);
        assert_eq!(collision_cause(&capped), Cause::WallEnd);
        // a room corner is two faces meeting, not a free end
        let corner = drive(
            empty(),
            Pose2::new(8.0, 8.0, std::f32::consts::FRAC_PI_4),
            0.0,
        );
        assert_eq!(collision_cause(&corner), Cause::WallFace);
    }

    #[test]
    fn timeouts_are_standing_circling_or_wandering() {
        let still = vec![Point2::new(1.0, 1.0); 200];
        assert_eq!(timeout_cause(&still), Cause::Standing);
        let circle: Vec<_> = (0..200)
            .map(|k| {
                let a = k as f32 * 0.1;
                Point2::new(5.0 + 0.5 * a.cos(), 5.0 + 0.5 * a.sin())
            })
            .collect();
        assert_eq!(timeout_cause(&circle), Cause::Circling);
        let line: Vec<_> = (0..200)
            .map(|k| Point2::new(k as f32 * 0.05, 1.0))
            .collect();
        assert_eq!(timeout_cause(&line), Cause::Wandering);
    }

    /// Behind the default world's internal wall the free path is longer than the straight
    /// line; in the open it is the straight line.
    #[test]
    fn the_detour_is_the_free_path_over_the_straight_line() {
        let mut w = empty();
        let mut obs = vec![0.0; w.obs_dim()];
        // the wall y = 3.3 runs from x = 2 to 6: from (4, 2) to (4, 4.6) the way is round it
        w.set_scene(Pose2::new(4.0, 2.0, 0.0), Point2::new(4.0, 4.6), &mut obs);
        let behind = w.free_path_distance().unwrap() / 2.6;
        w.set_scene(Pose2::new(1.0, 8.5, 0.0), Point2::new(9.0, 8.5), &mut obs);
        let open = w.free_path_distance().unwrap() / 8.0;
        assert!((1.0..1.03).contains(&open), "{open}");
        // round the wall's nearer end, x = 2 or 6, at the grid's clearance: 5.04 m, which the
        // first-order march overstates for diagonal paths round a corner (here by 15 %)
        assert!((5.0 / 2.6..1.2 * 5.04 / 2.6).contains(&behind), "{behind}");
        assert_eq!(detour_band(Some(open)), 0);
        assert_eq!(detour_band(Some(behind)), 4);
    }

    /// Each episode is counted once, in its band, by its outcome.
    #[test]
    fn outcomes_are_counted_by_detour_band() {
        let eval = EvalReport {
            episodes: 6,
            success_rate: 0.5,
            collision_rate: 1.0 / 6.0,
            timeout_rate: 2.0 / 6.0,
            collision_or_timeout_rate: 0.5,
            mean_steps_to_goal: Some(10.0),
            mean_return: 0.0,
        };
        let e = |detour, outcome| EpisodeRecord {
            start: Point2::new(1.0, 2.0),
            goal: Point2::new(4.0, 6.0),
            end: Point2::new(3.0, 5.0),
            steps: 7,
            detour,
            outcome,
        };
        let report = FailureReport {
            eval,
            failures: Vec::new(),
            episodes: vec![
                e(Some(0.99), Outcome::Goal),
                e(Some(1.05), Outcome::Goal),
                e(None, Outcome::Collision),
                e(Some(1.2), Outcome::Timeout),
                e(Some(2.0), Outcome::Goal),
                e(Some(7.5), Outcome::Timeout),
            ],
        };
        let bands = report.by_detour();
        let c = |goals, collisions, timeouts| BandCounts {
            goals,
            collisions,
            timeouts,
        };
        assert_eq!(
            bands,
            [c(2, 1, 0), c(0, 0, 1), c(0, 0, 0), c(0, 0, 0), c(1, 0, 1)]
        );
        let csv = report.detour_csv();
        assert!(csv.starts_with("detour_from,detour_to,episodes,success,collision,timeout\n1,1.1,3,0.6667,0.3333,0.0000\n"), "{csv}");
        // one row per episode, the failures' causes on their own rows
        let failed = |episode, cause| Failure {
            episode,
            cause,
            steps: 7,
        };
        let report = FailureReport {
            failures: vec![failed(2, Cause::WallFace), failed(3, Cause::Circling)],
            ..report
        };
        let rows = report.episodes_csv();
        let rows: Vec<&str> = rows.lines().collect();
        assert_eq!(rows.len(), 7, "{rows:?}");
        assert_eq!(
            rows[0],
            "episode,start_x,start_y,goal_x,goal_y,end_x,end_y,detour,outcome,cause,steps"
        );
        assert_eq!(
            rows[1],
            "0,1.000,2.000,4.000,6.000,3.000,5.000,0.990,goal,,7"
        );
        assert_eq!(
            rows[3],
            "2,1.000,2.000,4.000,6.000,3.000,5.000,,collision,wall-face,7"
        );
        assert_eq!(
            rows[4],
            "3,1.000,2.000,4.000,6.000,3.000,5.000,1.200,timeout,circling,7"
        );
        assert!(rows[6].ends_with(",7.500,timeout,,7"), "{}", rows[6]);
        assert!(
            csv.trim_end().ends_with("2,inf,2,0.5000,0.0000,0.5000"),
            "{csv}"
        );
    }
}

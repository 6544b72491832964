//! World descriptions: the built-in default and files (TOML or JSON) users write for their own
//! rooms, validated with errors that name the field and the problem.

use std::path::Path;

use itd3_core::{ActionBounds, Memory, ObsSpec};
use nalgebra::Point2;
use serde::{Deserialize, Serialize};

use super::generator::{GeneratorConfig, Layout};
use super::shapes::{Circle, Segment};

/// A walled rectangular room with its lower-left corner at the origin.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Room {
    /// Extent along x (m).
    pub width: f32,
    /// Extent along y (m).
    pub height: f32,
}

/// How the circular obstacles re-placed at random every episode are drawn. A field a world
/// file leaves out takes [`ObstacleRule::default`]'s value.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObstacleRule {
    /// Obstacles per episode.
    pub count: usize,
    /// Smallest radius (m).
    pub radius_min: f32,
    /// Largest radius (m).
    pub radius_max: f32,
    /// Minimum free gap between an obstacle and any wall or other obstacle (m).
    pub clearance: f32,
}

impl Default for ObstacleRule {
    /// None, and when a count is given, the built-in world's sizes: radii 0.15–0.4 m, 0.6 m
    /// apart.
    fn default() -> Self {
        Self {
            count: 0,
            radius_min: 0.15,
            radius_max: 0.4,
            clearance: 0.6,
        }
    }
}

/// An axis-aligned region where starts or goals are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    /// Lower-left corner (m).
    pub min: [f32; 2],
    /// Upper-right corner (m).
    pub max: [f32; 2],
}

/// How far in from the room's walls a start or goal region a world file leaves out begins (m),
/// the built-in world's margin.
pub const DEFAULT_REGION_MARGIN: f32 = 0.5;

impl Region {
    /// The whole room, [`DEFAULT_REGION_MARGIN`] in from its walls (at most half the room):
    /// where starts and goals are drawn when a world file gives no region.
    pub fn whole_room(room: Room) -> Self {
        let margin = DEFAULT_REGION_MARGIN
            .min(room.width / 2.0)
            .min(room.height / 2.0);
        Self {
            min: [margin, margin],
            max: [room.width - margin, room.height - margin],
        }
    }
}

/// The robot's body and velocity limits; a field a world file leaves out takes
/// [`RobotConfig::default`]'s value.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// Body radius (m).
    pub radius: f32,
    /// Control period (s).
    pub dt: f32,
    /// Linear speed at the policy's action −1 (m/s): `-max_linear` for the paper's symmetric
    /// range, 0 for a forward-only robot (the built-in world's choice, see `Default`).
    pub min_linear: f32,
    /// Largest linear speed (m/s): the policy's action 1.0.
    pub max_linear: f32,
    /// Largest turn rate (rad/s): the policy's action 1.0.
    pub max_angular: f32,
}

impl Default for RobotConfig {
    /// The built-in world's robot, the one our policies drive: 0.2 m radius, 10 Hz, forward
    /// only up to 1 m/s, turning up to 1 rad/s.
    fn default() -> Self {
        Self {
            radius: 0.2,
            dt: 0.1,
            min_linear: 0.0,
            max_linear: 1.0,
            max_angular: 1.0,
        }
    }
}

/// The LiDAR; a field a world file leaves out takes [`SensorConfig::default`]'s value.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Observation bins over 360° (the model's LiDAR input): each takes the nearest return
    /// of its sector (`itd3_core::ObsSpec::bin_scan`, as on the robot).
    pub beams: usize,
    /// Returns per turn, evenly spaced from straight ahead counter-clockwise, like a 2D LiDAR
    /// (default 360). `rays = beams` is one ray per bin at its centre, the old sensor.
    pub rays: usize,
    /// Range (m).
    pub max_range: f32,
    /// Standard deviation of additive Gaussian range noise (m); 0 for none.
    pub noise_std: f32,
    /// Probability that a return is invalid (reads NaN, as a LiDAR reports a missed echo);
    /// default 0.
    pub dropout: f32,
    /// Goal distances are divided by this (m) and clipped to 1 in the observation.
    pub goal_distance_scale: f32,
    /// Traces of the recent past after the observation's base features (`[sensor.memory]`,
    /// docs/design.md §1); absent, the default, for none. Like `beams`, it belongs to the
    /// policy: `eval` and `hil` take it from the weight file.
    pub memory: Option<MemoryConfig>,
}

impl Default for SensorConfig {
    /// The built-in world's LiDAR, the one our policies see through: 360 returns per turn in
    /// 24 bins, 3.5 m range, no noise, no dropped returns, goal distances over 15 m.
    fn default() -> Self {
        Self {
            beams: 24,
            rays: DEFAULT_RAYS,
            max_range: 3.5,
            noise_std: 0.0,
            dropout: 0.0,
            goal_distance_scale: 15.0,
            memory: None,
        }
    }
}

/// The observation's traces (`itd3_core::obs::Memory::Traces`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MemoryConfig {
    /// Weight of the old average per step, in `(0, 1)` (0.98: a time constant of 50 steps).
    pub decay: f32,
    /// Metres of fall of the goal distance below its average that read as 1.
    pub progress_scale: f32,
}

impl MemoryConfig {
    /// The traces our runs use, [`itd3_core::obs::Memory::TRACES`]'s settings.
    pub const TRACES: Self = Self::of(Memory::TRACES).unwrap();

    /// The observation memory these settings describe.
    pub fn memory(self) -> Memory {
        Memory::Traces {
            decay: self.decay,
            progress_scale: self.progress_scale,
        }
    }

    /// The settings of an observation memory; `None` for none.
    pub const fn of(memory: Memory) -> Option<Self> {
        match memory {
            Memory::None => None,
            Memory::Traces {
                decay,
                progress_scale,
            } => Some(Self {
                decay,
                progress_scale,
            }),
        }
    }
}

/// Returns per turn of the simulated LiDAR unless a world file says otherwise.
pub const DEFAULT_RAYS: usize = 360;

/// Episode limits; a field a world file leaves out takes [`EpisodeConfig::default`]'s value.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EpisodeConfig {
    /// Steps before a timeout (a truncation, not a terminal state).
    pub max_steps: usize,
    /// Distance from the robot's centre to the goal that counts as reached (m).
    pub goal_tolerance: f32,
    /// Smallest start-to-goal distance (m).
    pub min_goal_distance: f32,
}

impl Default for EpisodeConfig {
    /// The built-in world's: 500 steps, goals reached within 0.3 m, at least 1.5 m away.
    fn default() -> Self {
        Self {
            max_steps: 500,
            goal_tolerance: 0.3,
            min_goal_distance: 1.5,
        }
    }
}

/// How the progress reward measures the distance to the goal.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ProgressMetric {
    /// The straight line to the goal (the paper's reading). Behind a wall, progress then means
    /// driving at the wall.
    #[default]
    Straight,
    /// The shortest free path to the goal, around walls and obstacles, on the reachability
    /// grid (ours, docs/design.md §1). A training signal only: the observation still gives the
    /// straight-line distance and bearing, which is all a robot knows.
    Geodesic,
}

/// Reward weights (docs/design.md §1). Per step, unless the episode ends:
/// `progress · (d_prev − d) − proximity · max(0, proximity_distance − clearance)
///  − turn · |angular action| − step`,
/// where `d` is the goal distance measured by `progress_metric` and `clearance` the LiDAR's
/// nearest reading minus the robot radius. Reaching the goal gives `goal`, a collision gives
/// `collision`, both terminal. A field a world file leaves out takes
/// [`RewardConfig::default`]'s value.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// Terminal reward for reaching the goal.
    pub goal: f32,
    /// Terminal reward for a collision (negative).
    pub collision: f32,
    /// Reward per metre of progress toward the goal.
    pub progress: f32,
    /// Penalty per metre of intrusion into the safety margin.
    pub proximity: f32,
    /// Safety margin from the robot's surface to the nearest obstacle (m).
    pub proximity_distance: f32,
    /// Penalty per unit of normalised angular action.
    pub turn: f32,
    /// Cost of every step (encourages short paths).
    pub step: f32,
    /// How `d` is measured; default `straight`.
    pub progress_metric: ProgressMetric,
    /// With `geodesic` progress: the width (m) of a band beside walls and obstacles, beyond
    /// the reachability grid's clearance, in which a metre of the free path costs more, so
    /// that `d` is the length of the path that gives corners and posts a wide berth. Default
    /// 0: the plain free path.
    pub clearance_band: f32,
    /// With `clearance_band > 0`: the extra cost of a metre of path at the band's inner edge,
    /// falling linearly to none at its outer edge (default 0).
    pub clearance_cost: f32,
}

impl Default for RewardConfig {
    /// The built-in world's weights (docs/design.md §1), with the paper's straight-line
    /// progress.
    fn default() -> Self {
        Self {
            goal: 100.0,
            collision: -100.0,
            progress: 25.0,
            proximity: 2.0,
            proximity_distance: 0.3,
            turn: 0.05,
            step: 0.1,
            progress_metric: ProgressMetric::Straight,
            clearance_band: 0.0,
            clearance_cost: 0.0,
        }
    }
}

/// A whole world: room, walls, obstacle rules, start and goal regions, robot, sensor, episode
/// limits and reward. [`WorldConfig::default`] is the built-in world. A world file
/// ([`WorldConfig::from_path`]) needs only `[room]`: every other field has a default, given on
/// the field (docs/design.md §1). Deserialised directly (a run's `[world]`, a checkpoint), it
/// needs `name`, `room`, `start`, `goal` and every section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    /// A name for reports (default: the file's name without its extension).
    pub name: String,
    /// The walled room.
    pub room: Room,
    /// Internal wall segments (m); default none.
    #[serde(default)]
    pub walls: Vec<Segment>,
    /// Obstacles that never move; default none.
    #[serde(default)]
    pub fixed_obstacles: Vec<Circle>,
    /// Radius (m) of a round post at both ends of every internal wall, generated rooms' walls
    /// included: a real wall's end, which the LiDAR sees and the robot can hit, where a
    /// zero-thickness segment's end is invisible to a ray that meets it end-on. 0 (the
    /// default) adds none; at most 0.25 m.
    #[serde(default)]
    pub wall_end_radius: f32,
    /// Obstacles re-placed at random every episode; default none ([`ObstacleRule::default`]).
    pub obstacles: ObstacleRule,
    /// Where the robot starts; default the whole room ([`Region::whole_room`]).
    pub start: Region,
    /// Where goals are placed; default the whole room ([`Region::whole_room`]).
    pub goal: Region,
    /// Body and limits; default [`RobotConfig::default`].
    pub robot: RobotConfig,
    /// The LiDAR; default [`SensorConfig::default`].
    pub sensor: SensorConfig,
    /// Episode limits; default [`EpisodeConfig::default`].
    pub episode: EpisodeConfig,
    /// Reward weights; default [`RewardConfig::default`].
    pub reward: RewardConfig,
    /// Procedural rooms: with probability `generator.share` an episode's room is generated
    /// instead of the one above (absent: never).
    #[serde(default)]
    pub generator: Option<GeneratorConfig>,
}

/// A world as a file may write it: [`WorldConfig`] with every field but `room` optional.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WorldFile {
    name: Option<String>,
    room: Room,
    #[serde(default)]
    walls: Vec<Segment>,
    #[serde(default)]
    fixed_obstacles: Vec<Circle>,
    #[serde(default)]
    wall_end_radius: f32,
    #[serde(default)]
    obstacles: ObstacleRule,
    start: Option<Region>,
    goal: Option<Region>,
    #[serde(default)]
    robot: RobotConfig,
    #[serde(default)]
    sensor: SensorConfig,
    #[serde(default)]
    episode: EpisodeConfig,
    #[serde(default)]
    reward: RewardConfig,
    #[serde(default)]
    generator: Option<GeneratorConfig>,
}

impl WorldFile {
    /// The world this file describes, named `fallback_name` if it gives no name.
    fn into_world(self, fallback_name: &str) -> WorldConfig {
        let whole_room = Region::whole_room(self.room);
        WorldConfig {
            name: self.name.unwrap_or_else(|| fallback_name.to_owned()),
            room: self.room,
            walls: self.walls,
            fixed_obstacles: self.fixed_obstacles,
            wall_end_radius: self.wall_end_radius,
            obstacles: self.obstacles,
            start: self.start.unwrap_or(whole_room),
            goal: self.goal.unwrap_or(whole_room),
            robot: self.robot,
            sensor: self.sensor,
            episode: self.episode,
            reward: self.reward,
            generator: self.generator,
        }
    }
}

/// Why a world description was refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WorldError {
    /// The file could not be read.
    #[error("cannot read world file {path}: {source}")]
    Io {
        /// File path.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not valid TOML/JSON for a world.
    #[error("world file {path} is not a valid world description: {message}")]
    Parse {
        /// File path.
        path: String,
        /// The parser's message (names the field).
        message: String,
    },
    /// A field has an impossible value.
    #[error("world field `{field}`: {problem}")]
    Invalid {
        /// Dotted path of the field, e.g. `obstacles.radius_min`.
        field: String,
        /// What is wrong with it.
        problem: String,
    },
}

/// The largest [`WorldConfig::wall_end_radius`] (m): a post that wide is a thick pillar, not a
/// wall's end.
pub(crate) const MAX_WALL_END_RADIUS: f32 = 0.25;

/// Gap (m) beyond the robot's radius that a start or goal region must offer somewhere.
pub(crate) const REGION_CLEARANCE: f32 = 0.05;

fn invalid(field: impl Into<String>, problem: impl Into<String>) -> WorldError {
    WorldError::Invalid {
        field: field.into(),
        problem: problem.into(),
    }
}

/// Requires a finite value above `min` (strictly, or allowing equality).
fn check(field: &str, v: f32, min: f32, allow_equal: bool) -> Result<(), WorldError> {
    let ok = v.is_finite() && (v > min || (allow_equal && v == min));
    if ok {
        Ok(())
    } else {
        let rel = if allow_equal {
            "at least"
        } else {
            "greater than"
        };
        Err(invalid(
            field,
            format!("must be a finite number {rel} {min}, got {v}"),
        ))
    }
}

impl Default for WorldConfig {
    /// The built-in world. Its robot drives forward only (`min_linear = 0`): with the paper's
    /// symmetric ±1 m/s the action 0 means standing still, and our policies kept settling into
    /// that fixed point (the observation holds the previous action, so a stopped robot sees an
    /// unchanging state); set `min_linear = -1` in a world file for the paper's range.
    /// A 10 m × 10 m room, two offset 4 m internal walls forming a corridor
    /// between them (after the paper's figure 5), 6 random circular obstacles, starts and goals
    /// anywhere free. Each wall can be passed on either side, so a memoryless policy that only
    /// sees 3.5 m around it is not trapped behind one.
    fn default() -> Self {
        let room = Room {
            width: 10.0,
            height: 10.0,
        };
        Self {
            name: "default".into(),
            room,
            walls: vec![
                Segment::new([2.0, 3.3], [6.0, 3.3]),
                Segment::new([4.0, 6.7], [8.0, 6.7]),
            ],
            fixed_obstacles: Vec::new(),
            wall_end_radius: 0.0,
            obstacles: ObstacleRule {
                count: 6,
                ..ObstacleRule::default()
            },
            start: Region::whole_room(room),
            goal: Region::whole_room(room),
            robot: RobotConfig::default(),
            sensor: SensorConfig::default(),
            episode: EpisodeConfig::default(),
            reward: RewardConfig::default(),
            generator: None,
        }
    }
}

impl WorldConfig {
    /// Reads a world from a `.toml` or `.json` file and validates it.
    pub fn from_path(path: &Path) -> Result<Self, WorldError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| WorldError::Io {
            path: shown.clone(),
            source,
        })?;
        let is_json = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("json"));
        let file: WorldFile = if is_json {
            serde_json::from_str(&text).map_err(|e| WorldError::Parse {
                path: shown,
                message: e.to_string(),
            })?
        } else {
            toml::from_str(&text).map_err(|e| WorldError::Parse {
                path: shown,
                message: e.to_string(),
            })?
        };
        let stem = path.file_stem().and_then(|s| s.to_str());
        let config = file.into_world(stem.unwrap_or("world"));
        config.validate()?;
        Ok(config)
    }

    /// A built-in world by name (`default`, `generated`), or else a world file as
    /// [`Self::from_path`] reads it: what `--world` takes.
    pub fn from_name_or_path(path: &Path) -> Result<Self, WorldError> {
        match path.to_str() {
            Some("default") => Ok(Self::default()),
            Some("generated") => Ok(Self::generated()),
            _ => Self::from_path(path),
        }
    }

    /// The world as TOML (what `from_path` reads back).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// The observation spec this world's robot produces.
    pub fn obs_spec(&self) -> ObsSpec {
        ObsSpec {
            beams: self.sensor.beams,
            max_range: self.sensor.max_range,
            goal_distance_scale: self.sensor.goal_distance_scale,
            bounds: ActionBounds {
                min_linear: self.robot.min_linear,
                max_linear: self.robot.max_linear,
                max_angular: self.robot.max_angular,
            },
            memory: self
                .sensor
                .memory
                .map_or(Memory::None, MemoryConfig::memory),
        }
    }

    /// The built-in generated world (`--world generated`): every episode a new procedural room
    /// ([`GeneratorConfig::default`]) with the default world's robot, sensor, episode limits and
    /// reward.
    pub fn generated() -> Self {
        Self {
            name: "generated".into(),
            walls: Vec::new(),
            obstacles: ObstacleRule {
                count: 0,
                ..Self::default().obstacles
            },
            generator: Some(GeneratorConfig::default()),
            ..Self::default()
        }
    }

    /// The file's own room as a layout, with its wall-end posts.
    pub fn layout(&self) -> Layout {
        let mut layout = Layout {
            room: self.room,
            walls: self.all_walls(),
            fixed: self.fixed_obstacles.clone(),
            obstacles: self.obstacles,
            start: self.start,
            goal: self.goal,
            neighbours: Vec::new(),
        };
        layout.add_wall_end_posts(self.wall_end_radius);
        layout
    }

    /// The four walls of the room followed by the internal walls.
    pub fn all_walls(&self) -> Vec<Segment> {
        let (w, h) = (self.room.width, self.room.height);
        let mut walls = vec![
            Segment::new([0.0, 0.0], [w, 0.0]),
            Segment::new([w, 0.0], [w, h]),
            Segment::new([w, h], [0.0, h]),
            Segment::new([0.0, h], [0.0, 0.0]),
        ];
        walls.extend_from_slice(&self.walls);
        walls
    }

    fn inside_room(&self, p: [f32; 2]) -> bool {
        p[0] >= 0.0 && p[1] >= 0.0 && p[0] <= self.room.width && p[1] <= self.room.height
    }

    /// Distance from `p` to the nearest wall or fixed obstacle.
    pub(crate) fn static_clearance(&self, walls: &[Segment], p: Point2<f32>) -> f32 {
        let w = walls.iter().map(|s| s.distance_to(p));
        let c = self.fixed_obstacles.iter().map(|c| c.distance_to(p));
        w.chain(c).fold(f32::INFINITY, f32::min)
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), WorldError> {
        check("room.width", self.room.width, 0.0, false)?;
        check("room.height", self.room.height, 0.0, false)?;
        for (i, wall) in self.walls.iter().enumerate() {
            for (end, p) in [("from", wall.from), ("to", wall.to)] {
                if !(p.x.is_finite() && p.y.is_finite() && self.inside_room([p.x, p.y])) {
                    return Err(invalid(
                        format!("walls[{i}].{end}"),
                        format!("point ({}, {}) is outside the room", p.x, p.y),
                    ));
                }
            }
        }
        check("wall_end_radius", self.wall_end_radius, 0.0, true)?;
        if self.wall_end_radius > MAX_WALL_END_RADIUS {
            return Err(invalid(
                "wall_end_radius",
                format!(
                    "at most {MAX_WALL_END_RADIUS} m, got {}",
                    self.wall_end_radius
                ),
            ));
        }
        for (i, c) in self.fixed_obstacles.iter().enumerate() {
            check(
                &format!("fixed_obstacles[{i}].radius"),
                c.radius,
                0.0,
                false,
            )?;
            let p = c.center;
            let inside = p.x - c.radius >= 0.0
                && p.y - c.radius >= 0.0
                && p.x + c.radius <= self.room.width
                && p.y + c.radius <= self.room.height;
            if !inside {
                return Err(invalid(
                    format!("fixed_obstacles[{i}]"),
                    format!(
                        "obstacle at ({}, {}) with radius {} is outside the room",
                        p.x, p.y, c.radius
                    ),
                ));
            }
        }
        let o = &self.obstacles;
        if o.count > 64 {
            return Err(invalid(
                "obstacles.count",
                format!("at most 64, got {}", o.count),
            ));
        }
        check("obstacles.radius_min", o.radius_min, 0.0, false)?;
        check("obstacles.radius_max", o.radius_max, o.radius_min, true)?;
        check("obstacles.clearance", o.clearance, 0.0, true)?;
        if o.count > 0
            && 2.0 * (o.radius_max + o.clearance) >= self.room.width.min(self.room.height)
        {
            return Err(invalid(
                "obstacles.radius_max",
                "obstacles do not fit in the room",
            ));
        }
        check("robot.radius", self.robot.radius, 0.0, false)?;
        check("robot.dt", self.robot.dt, 0.0, false)?;
        check("robot.max_linear", self.robot.max_linear, 0.0, false)?;
        let min_lin = self.robot.min_linear;
        if !(min_lin.is_finite() && min_lin < self.robot.max_linear) {
            return Err(invalid(
                "robot.min_linear",
                format!("must be finite and below max_linear, got {min_lin}"),
            ));
        }
        check("robot.max_angular", self.robot.max_angular, 0.0, false)?;
        if self.sensor.beams == 0 || self.sensor.beams > 1024 {
            return Err(invalid(
                "sensor.beams",
                format!("must be 1..=1024, got {}", self.sensor.beams),
            ));
        }
        let (beams, rays) = (self.sensor.beams, self.sensor.rays);
        if rays < beams || rays > 4096 {
            return Err(invalid(
                "sensor.rays",
                format!("must be between sensor.beams ({beams}) and 4096, got {rays}"),
            ));
        }
        check("sensor.max_range", self.sensor.max_range, 0.0, false)?;
        check("sensor.noise_std", self.sensor.noise_std, 0.0, true)?;
        let dropout = self.sensor.dropout;
        if !(0.0..1.0).contains(&dropout) {
            return Err(invalid(
                "sensor.dropout",
                format!("must be in [0, 1), got {dropout}"),
            ));
        }
        check(
            "sensor.goal_distance_scale",
            self.sensor.goal_distance_scale,
            0.0,
            false,
        )?;
        if let Some(m) = self.sensor.memory {
            if !(m.decay > 0.0 && m.decay < 1.0) {
                return Err(invalid(
                    "sensor.memory.decay",
                    format!("must be in (0, 1), got {}", m.decay),
                ));
            }
            check("sensor.memory.progress_scale", m.progress_scale, 0.0, false)?;
        }
        if self.episode.max_steps == 0 {
            return Err(invalid("episode.max_steps", "must be at least 1"));
        }
        check(
            "episode.goal_tolerance",
            self.episode.goal_tolerance,
            0.0,
            false,
        )?;
        check(
            "episode.min_goal_distance",
            self.episode.min_goal_distance,
            0.0,
            true,
        )?;
        let r = &self.reward;
        for (field, v) in [
            ("reward.goal", r.goal),
            ("reward.collision", r.collision),
            ("reward.progress", r.progress),
            ("reward.proximity", r.proximity),
            ("reward.proximity_distance", r.proximity_distance),
            ("reward.turn", r.turn),
            ("reward.step", r.step),
        ] {
            if !v.is_finite() {
                return Err(invalid(field, format!("must be finite, got {v}")));
            }
        }
        check("reward.clearance_band", r.clearance_band, 0.0, true)?;
        check("reward.clearance_cost", r.clearance_cost, 0.0, true)?;
        if let Some(g) = &self.generator {
            g.validate()?;
        }
        let walls = self.all_walls();
        for (field, region) in [("start", &self.start), ("goal", &self.goal)] {
            self.check_region(field, region, &walls)?;
        }
        Ok(())
    }

    /// A region must lie in the room, be non-empty, and hold a point where the robot fits.
    fn check_region(
        &self,
        field: &str,
        region: &Region,
        walls: &[Segment],
    ) -> Result<(), WorldError> {
        let (lo, hi) = (region.min, region.max);
        let finite = lo.iter().chain(hi.iter()).all(|v| v.is_finite());
        if !finite || lo[0] > hi[0] || lo[1] > hi[1] {
            return Err(invalid(
                format!("{field}.min"),
                "must be finite and below-left of max",
            ));
        }
        if !self.inside_room(lo) || !self.inside_room(hi) {
            return Err(invalid(field, "region reaches outside the room"));
        }
        const GRID: usize = 40;
        let need = self.robot.radius + REGION_CLEARANCE;
        let free = (0..=GRID).any(|i| {
            (0..=GRID).any(|j| {
                let x = lo[0] + (hi[0] - lo[0]) * i as f32 / GRID as f32;
                let y = lo[1] + (hi[1] - lo[1]) * j as f32 / GRID as f32;
                self.static_clearance(walls, Point2::new(x, y)) > need
            })
        });
        if free {
            Ok(())
        } else {
            Err(invalid(field, "region has no free space for the robot"))
        }
    }
}

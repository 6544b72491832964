//! The built-in navigation world: a differential-drive robot with a 360° LiDAR in a walled room
//! with internal walls and random circular obstacles (docs/design.md §1).

mod config;
mod generator;
mod lidar;
mod reach;
mod shapes;

pub use config::{
    EpisodeConfig, MemoryConfig, ObstacleRule, ProgressMetric, Region, RewardConfig, RobotConfig,
    Room, SensorConfig, WorldConfig, WorldError, DEFAULT_RAYS, DEFAULT_REGION_MARGIN,
};
pub use generator::{GeneratorConfig, Layout};
pub use lidar::Lidar;
pub use reach::{ClearanceCost, DistanceField, FreeCells, ReachGrid};
pub use shapes::{Circle, Segment};

use std::f32::consts::PI;

use itd3_core::action::clamp_unit;
use itd3_core::{History, LidarScan, ObsSpec, Pose2};
use nalgebra::{Point2, Vector2};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};

use crate::env::{Env, Mirror, Outcome, Step};

/// Extra gap (m) between the robot's body and anything at its start pose.
const START_CLEARANCE: f32 = 0.25;
/// Extra gap (m) between the robot's body and anything at the goal.
const GOAL_CLEARANCE: f32 = 0.1;
/// Layout attempts before falling back to a room without random obstacles.
const LAYOUT_TRIES: usize = 64;
/// Samples per start or goal draw.
const POINT_TRIES: usize = 1000;
/// Clearance (m) beyond the robot's radius that the reachability grid's cells need (more than
/// half the grid's 0.1 m cell, see [`ReachGrid::flood`]).
const REACH_MARGIN: f32 = 0.06;

/// Width of the privileged tail [`NavWorld::with_privileged`] appends to the observation.
pub const PRIVILEGED_DIM: usize = 3;

/// Unicycle kinematics integrated exactly over `dt` (an arc for `ω ≠ 0`).
pub fn integrate(pose: Pose2, linear: f32, angular: f32, dt: f32) -> Pose2 {
    let th = pose.heading;
    let th1 = th + angular * dt;
    let (dx, dy) = if angular.abs() > 1e-6 {
        let r = linear / angular;
        (r * (th1.sin() - th.sin()), -r * (th1.cos() - th.cos()))
    } else {
        (linear * dt * th.cos(), linear * dt * th.sin())
    };
    Pose2::new(
        pose.position.x + dx,
        pose.position.y + dy,
        itd3_core::geometry::wrap_angle(th1),
    )
}

/// The built-in world as an [`Env`].
#[derive(Clone, Debug)]
pub struct NavWorld {
    config: WorldConfig,
    obs_spec: ObsSpec,
    /// The file's own room, walls and obstacle rule.
    base: Layout,
    /// This episode's room: the file's, or a generated one.
    layout: Layout,
    /// Fixed obstacles then this episode's random ones.
    obstacles: Vec<Circle>,
    /// The LiDAR: `sensor.rays` returns per turn.
    lidar: Lidar,
    /// Raw ranges of the latest scan (m), one per ray.
    ranges: Vec<f32>,
    pose: Pose2,
    goal: Point2<f32>,
    /// The previous action and the observation's traces, as a robot's controller keeps them.
    history: History,
    /// The goal distance the last progress reward measured to (`reward.progress_metric`).
    prev_distance: f32,
    /// Free-path distances to this episode's goal, with `progress_metric = geodesic`.
    field: Option<DistanceField>,
    steps: usize,
    /// Seed of the episode in progress: its layout, and (with `steps`) its sensor noise.
    episode_seed: u64,
    rng: StdRng,
    /// Appends the privileged tail to every observation ([`NavWorld::with_privileged`]).
    privileged: bool,
}

/// What [`NavWorld::save_episode`] keeps: the seed regenerates the layout; the rest is the
/// robot's state within the episode.
#[derive(serde::Serialize, serde::Deserialize)]
struct SavedEpisode {
    seed: u64,
    pose: [f32; 3],
    goal: [f32; 2],
    history: History,
    prev_distance: f32,
    steps: usize,
}

impl NavWorld {
    /// A world from a validated configuration.
    pub fn new(config: WorldConfig) -> Result<Self, WorldError> {
        config.validate()?;
        let obs_spec = config.obs_spec();
        let rays = config.sensor.rays;
        let base = config.layout();
        Ok(Self {
            obstacles: base.fixed.clone(),
            layout: base.clone(),
            base,
            ranges: vec![0.0; rays],
            lidar: Lidar::new(rays),
            obs_spec,
            pose: Pose2::new(0.0, 0.0, 0.0),
            goal: Point2::new(0.0, 0.0),
            history: History::NEW,
            prev_distance: 0.0,
            field: None,
            steps: 0,
            episode_seed: 0,
            rng: StdRng::seed_from_u64(0),
            privileged: false,
            config,
        })
    }

    /// The built-in default world.
    pub fn default_world() -> Self {
        Self::new(WorldConfig::default()).expect("the default world is valid")
    }

    /// This world with (`on`) or without a privileged tail of [`PRIVILEGED_DIM`] features
    /// after the robot's observation, for a privileged critic (docs/design.md §3): the
    /// free-path distance to the goal (over the goal-distance scale, clipped to 1) and the
    /// cosine and sine, in the robot's frame, of the direction in which that distance falls
    /// fastest. What a map would tell; a robot has no such thing, so the policy never sees
    /// them. Without a free-path field (the straight-line progress reward) they are the
    /// straight-line distance and bearing.
    pub fn with_privileged(mut self, on: bool) -> Self {
        self.privileged = on;
        self
    }

    /// The configuration.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// The observation spec of this world's robot.
    pub fn obs_spec(&self) -> &ObsSpec {
        &self.obs_spec
    }

    /// The robot's pose.
    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// The current goal.
    pub fn goal(&self) -> Point2<f32> {
        self.goal
    }

    /// This episode's room.
    pub fn room(&self) -> Room {
        self.layout.room
    }

    /// This episode's walls, the room's included.
    pub fn walls(&self) -> &[Segment] {
        &self.layout.walls
    }

    /// This episode's obstacles (fixed and random).
    pub fn obstacles(&self) -> &[Circle] {
        &self.obstacles
    }

    /// Raw ranges of the latest scan, one per ray (m).
    pub fn ranges(&self) -> &[f32] {
        &self.ranges
    }

    /// The latest scan as a LiDAR driver hands it over (raw ranges and their bearings): what a
    /// robot's controller bins itself (`Policy::act_from_sensors`).
    pub fn scan(&self) -> LidarScan<'_> {
        LidarScan {
            ranges: &self.ranges,
            angle_min: 0.0,
            angle_increment: self.lidar.increment(),
        }
    }

    /// The previous normalised action, as the observation carries it.
    pub fn prev_action(&self) -> [f32; 2] {
        self.history.prev_action()
    }

    /// What the observation remembers of earlier steps (the previous action, the traces).
    pub fn history(&self) -> &History {
        &self.history
    }

    /// Steps taken this episode.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Places the robot and goal by hand (tests, scripted scenes); clears the step count.
    pub fn set_scene(&mut self, pose: Pose2, goal: Point2<f32>, obs: &mut [f32]) {
        self.pose = pose;
        self.goal = goal;
        self.begin_episode(None, obs);
    }

    /// Clears the step count and the previous action, measures the start's goal distance and
    /// observes. `cells` are this layout's free cells if the caller has them (a reset's
    /// reachability check), so they are not rasterised twice.
    fn begin_episode(&mut self, cells: Option<FreeCells>, obs: &mut [f32]) {
        self.history.reset();
        self.steps = 0;
        self.measure_from_start(cells);
        self.observe(obs);
    }

    /// The length (m) of the shortest free path from the robot to the goal on the
    /// reachability grid, whatever `reward.progress_metric` is; `None` where the grid has no
    /// path from the robot's cell. It marches over the whole room: for reports, not for
    /// every step.
    pub fn free_path_distance(&self) -> Option<f32> {
        DistanceField::new(&self.free_cells(), self.goal).distance(self.pose.position)
    }

    /// The free cells of this episode's room and obstacles, at the reachability grid's
    /// clearance.
    fn free_cells(&self) -> FreeCells {
        FreeCells::new(
            &self.layout.room,
            &self.layout.walls,
            &self.obstacles,
            self.config.robot.radius + REACH_MARGIN,
        )
    }

    /// Rebuilds the free-path distances to the goal (geodesic progress only; from `cells`
    /// when given, else from the layout) and measures the start's distance.
    fn measure_from_start(&mut self, cells: Option<FreeCells>) {
        self.field = (self.config.reward.progress_metric == ProgressMetric::Geodesic).then(|| {
            let cells = cells.unwrap_or_else(|| self.free_cells());
            let rw = &self.config.reward;
            let cost = ClearanceCost {
                need: self.config.robot.radius + REACH_MARGIN,
                band: rw.clearance_band,
                extra: rw.clearance_cost,
            };
            let per_cell = cost.per_cell(&cells, &self.layout.walls, &self.obstacles);
            DistanceField::weighted(&cells, self.goal, per_cell)
        });
        self.prev_distance = self.progress_distance().unwrap_or(0.0);
    }

    /// The goal distance the progress reward uses, by `reward.progress_metric`; `None` where the
    /// free-path distance is unknown (the robot's centre is in a gap the grid cannot pass).
    pub fn progress_distance(&self) -> Option<f32> {
        let p = self.pose.position;
        match &self.field {
            Some(field) => field.distance(p),
            None => Some((self.goal - p).norm()),
        }
    }

    /// Replaces this episode's random obstacles (tests, scripted scenes).
    pub fn set_obstacles(&mut self, obstacles: &[Circle]) {
        self.obstacles.clear();
        self.obstacles.extend_from_slice(&self.layout.fixed);
        self.obstacles.extend_from_slice(obstacles);
        self.measure_from_start(None);
    }

    /// Distance along a world-frame unit ray to the nearest shape (∞ if none).
    pub fn cast(&self, origin: Point2<f32>, dir: Vector2<f32>) -> f32 {
        let mut best = f32::INFINITY;
        for w in &self.layout.walls {
            if let Some(t) = w.ray_hit(origin, dir) {
                best = best.min(t);
            }
        }
        for c in &self.obstacles {
            if let Some(t) = c.ray_hit(origin, dir) {
                best = best.min(t);
            }
        }
        best
    }

    /// Distance from a point to the nearest wall or obstacle surface.
    pub fn clearance(&self, p: Point2<f32>) -> f32 {
        let w = self.layout.walls.iter().map(|s| s.distance_to(p));
        let c = self.obstacles.iter().map(|c| c.distance_to(p));
        w.chain(c).fold(f32::INFINITY, f32::min)
    }

    /// True if the robot's disc at `p` touches a wall or an obstacle.
    pub fn collides(&self, p: Point2<f32>) -> bool {
        self.clearance(p) <= self.config.robot.radius
    }

    /// How far the LiDAR looks for surfaces (m): its range, plus room for noise to pull a
    /// farther return into it (5 σ). Beyond it a ray returns `+∞`, "nothing in range".
    fn reach(&self) -> f32 {
        self.config.sensor.max_range + 5.0 * self.config.sensor.noise_std + 1e-3
    }

    /// Casts every ray from the current pose, adds noise and dropouts, and writes the
    /// observation through `bin_scan`, as a robot's controller builds it.
    fn observe(&mut self, obs: &mut [f32]) {
        let reach = self.reach();
        self.lidar.cast(
            self.pose,
            &self.layout.walls,
            &self.obstacles,
            reach,
            &mut self.ranges,
        );
        let sensor = self.config.sensor;
        if sensor.noise_std > 0.0 || sensor.dropout > 0.0 {
            // The noise of each scan has its own stream, (episode, step), so an episode
            // continued from a checkpoint sees the same noise.
            let seed = crate::rl::seeds::derive(self.episode_seed, self.steps as u64);
            let mut rng = StdRng::seed_from_u64(seed);
            for r in &mut self.ranges {
                if sensor.dropout > 0.0 && rng.random::<f32>() < sensor.dropout {
                    *r = f32::NAN;
                } else if sensor.noise_std > 0.0 && r.is_finite() {
                    let n: f32 = StandardNormal.sample(&mut rng);
                    *r += sensor.noise_std * n;
                }
            }
        }
        let n = self.obs_spec.obs_dim();
        self.obs_spec
            .observe(
                &self.scan(),
                &self.pose,
                self.goal,
                &self.history,
                &mut obs[..n],
            )
            .expect("observation buffer has obs_dim floats");
        if self.privileged {
            let tail = self.privileged_features();
            obs[n..n + PRIVILEGED_DIM].copy_from_slice(&tail);
        }
    }

    /// The privileged tail ([`NavWorld::with_privileged`]): the free-path distance, and the
    /// direction of steepest descent of the free-path field by central differences 0.1 m
    /// apart (the grid's cell), in the robot's frame. Where the field is unknown or flat, the
    /// straight line stands in for it.
    fn privileged_features(&self) -> [f32; PRIVILEGED_DIM] {
        let p = self.pose.position;
        let straight = self.goal - p;
        let distance = self.progress_distance().unwrap_or(straight.norm());
        let descent = self.field.as_ref().and_then(|f| {
            let h = 0.05;
            let d = |dx: f32, dy: f32| f.distance(p + Vector2::new(dx, dy));
            let gx = d(h, 0.0)? - d(-h, 0.0)?;
            let gy = d(0.0, h)? - d(0.0, -h)?;
            let g = Vector2::new(-gx, -gy);
            (g.norm() > 1e-6).then(|| g / g.norm())
        });
        let dir = descent.unwrap_or_else(|| straight / straight.norm().max(1e-6));
        let (s, c) = self.pose.heading.sin_cos();
        let scale = self.obs_spec.goal_distance_scale;
        [
            (distance / scale).min(1.0),
            dir.x * c + dir.y * s,
            -dir.x * s + dir.y * c,
        ]
    }

    fn sample_in(rng: &mut StdRng, region: &Region) -> Point2<f32> {
        let x = rng.random_range(region.min[0]..=region.max[0]);
        let y = rng.random_range(region.min[1]..=region.max[1]);
        Point2::new(x, y)
    }

    /// Draws a point of `region` with more than `gap` clearance that `accept`s, if one turns up.
    fn draw_free(
        &mut self,
        region: &Region,
        gap: f32,
        accept: impl Fn(Point2<f32>) -> bool,
    ) -> Option<Point2<f32>> {
        for _ in 0..POINT_TRIES {
            let p = Self::sample_in(&mut self.rng, region);
            if self.clearance(p) > gap && accept(p) {
                return Some(p);
            }
        }
        None
    }

    /// Draws obstacles, start and goal; on success returns the layout's free cells (which the
    /// reachability check rasterised), `None` if this attempt found no valid layout. The goal
    /// must be reachable from the start ([`ReachGrid`]). A `relaxed` attempt places no random
    /// obstacles and drops the extra clearances and the minimum goal distance, down to what
    /// [`WorldConfig::validate`] guarantees exists.
    fn try_layout(&mut self, relaxed: bool) -> Option<FreeCells> {
        let rule = self.layout.obstacles;
        self.obstacles.clear();
        self.obstacles.extend_from_slice(&self.layout.fixed);
        let room = Region {
            min: [0.0, 0.0],
            max: [self.layout.room.width, self.layout.room.height],
        };
        if !relaxed {
            for _ in 0..rule.count {
                for _ in 0..200 {
                    let r = self.rng.random_range(rule.radius_min..=rule.radius_max);
                    let p = Self::sample_in(&mut self.rng, &room);
                    let gap_walls = self
                        .layout
                        .walls
                        .iter()
                        .all(|w| w.distance_to(p) >= r + rule.clearance);
                    let gap_others = self
                        .obstacles
                        .iter()
                        .all(|o| o.distance_to(p) >= r + rule.clearance);
                    if gap_walls && gap_others {
                        self.obstacles.push(Circle {
                            center: p,
                            radius: r,
                        });
                        break;
                    }
                }
            }
        }
        let body = self.config.robot.radius;
        // the curricula's coins are drawn only when they are on, so that without them every
        // episode is the one it always was
        let next_door = match self.config.generator {
            Some(g)
                if !relaxed && g.neighbour_share > 0.0 && !self.layout.neighbours.is_empty() =>
            {
                (self.rng.random::<f32>() < g.neighbour_share).then(|| {
                    let pairs = &self.layout.neighbours;
                    let [a, b] = pairs[self.rng.random_range(0..pairs.len())];
                    if self.rng.random_bool(0.5) {
                        (a, b)
                    } else {
                        (b, a)
                    }
                })
            }
            _ => None,
        };
        let (start_region, goal_region) =
            next_door.unwrap_or((self.layout.start, self.layout.goal));
        let (start_gap, goal_gap, min_goal) = if relaxed {
            (config::REGION_CLEARANCE, config::REGION_CLEARANCE, 0.0)
        } else {
            (
                START_CLEARANCE,
                GOAL_CLEARANCE,
                self.config.episode.min_goal_distance,
            )
        };
        let start = self.draw_free(&start_region, body + start_gap, |_| true)?;
        let cells = self.free_cells();
        let grid = ReachGrid::from_cells(&cells, start);
        let detour = match self.config.generator {
            Some(g) if !relaxed && next_door.is_none() && g.detour_share > 0.0 => {
                (self.rng.random::<f32>() < g.detour_share).then_some(g.min_detour)
            }
            _ => None,
        };
        let around = detour.and_then(|ratio| {
            let field = DistanceField::new(&cells, start);
            self.draw_free(&goal_region, body + goal_gap, |p| {
                let straight = (p - start).norm();
                straight >= min_goal
                    && field
                        .distance(p)
                        .is_some_and(|free| free >= ratio * straight)
            })
        });
        let goal = match around {
            Some(goal) => goal,
            None => self.draw_free(&goal_region, body + goal_gap, |p| {
                (p - start).norm() >= min_goal && grid.reaches(p)
            })?,
        };
        let heading = self.rng.random_range(-PI..PI);
        self.pose = Pose2::new(start.x, start.y, heading);
        self.goal = goal;
        Some(cells)
    }
}

impl Env for NavWorld {
    fn obs_dim(&self) -> usize {
        self.obs_spec.obs_dim() + if self.privileged { PRIVILEGED_DIM } else { 0 }
    }

    fn act_dim(&self) -> usize {
        2
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) {
        self.episode_seed = seed;
        self.rng = StdRng::seed_from_u64(seed);
        self.layout = match self.config.generator {
            Some(g) if self.rng.random::<f32>() < g.share => {
                let mut room = g.generate(&mut self.rng, self.config.robot.radius);
                room.add_wall_end_posts(self.config.wall_end_radius);
                room
            }
            _ => self.base.clone(),
        };
        // A validated world always has free space, so the relaxed attempts succeed unless the
        // free space is a sliver the sampler keeps missing; then the previous episode's start
        // and goal are kept (try_layout only sets them on success).
        let cells = (0..LAYOUT_TRIES)
            .find_map(|_| self.try_layout(false))
            .or_else(|| (0..LAYOUT_TRIES).find_map(|_| self.try_layout(true)));
        self.begin_episode(cells, obs);
    }

    fn save_episode(&self) -> Vec<u8> {
        let p = self.pose;
        let saved = SavedEpisode {
            seed: self.episode_seed,
            pose: [p.position.x, p.position.y, p.heading],
            goal: [self.goal.x, self.goal.y],
            history: self.history,
            prev_distance: self.prev_distance,
            steps: self.steps,
        };
        postcard::to_allocvec(&saved).unwrap_or_default()
    }

    fn load_episode(&mut self, bytes: &[u8], obs: &mut [f32]) -> Result<(), String> {
        let s: SavedEpisode =
            postcard::from_bytes(bytes).map_err(|e| format!("saved episode: {e}"))?;
        self.reset(s.seed, obs);
        self.pose = Pose2::new(s.pose[0], s.pose[1], s.pose[2]);
        let goal = Point2::new(s.goal[0], s.goal[1]);
        if goal != self.goal {
            // the seed's layout gives the saved goal; this only guards against it not doing so
            self.goal = goal;
            self.measure_from_start(None);
        }
        self.history = s.history;
        self.prev_distance = s.prev_distance;
        self.steps = s.steps;
        self.observe(obs);
        Ok(())
    }

    /// The reflection in the robot's heading (`ObsSpec::mirror_source`): a room and its
    /// mirror image are equally likely rooms, and the robot turns the other way in it. The
    /// privileged tail's direction changes side too; the angular action changes sign.
    fn mirror(&self) -> Option<Mirror> {
        let n = self.obs_spec.obs_dim();
        let mut obs: Vec<_> = (0..n).map(|j| self.obs_spec.mirror_source(j)).collect();
        if self.privileged {
            obs.extend([(n, 1.0), (n + 1, 1.0), (n + 2, -1.0)]);
        }
        Some(Mirror {
            obs,
            act: vec![(0, 1.0), (1, -1.0)],
        })
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Step {
        let a = [clamp_unit(action[0]), clamp_unit(action[1])];
        let v = self.obs_spec.bounds.scale(a);
        self.step_velocity(v, a, obs)
    }
}

impl NavWorld {
    /// One step driven by a velocity command, as a robot's base takes `/cmd_vel`; `a` is the
    /// normalised action the observation reports as the previous one (and the turn penalty
    /// uses). [`Env::step`] is this with `v` scaled from `a`.
    pub fn step_velocity(&mut self, v: itd3_core::Velocity, a: [f32; 2], obs: &mut [f32]) -> Step {
        let robot = self.config.robot;
        // the action answers the observation of the pose it was chosen at
        let goal_seen = self.pose.to_robot_frame(self.goal);
        self.history.record(&self.obs_spec, goal_seen, a);
        self.pose = integrate(self.pose, v.linear, v.angular, robot.dt);
        self.steps += 1;
        self.observe(obs);

        let rw = self.config.reward;
        let distance = (self.goal - self.pose.position).norm();
        // where the free-path distance is unknown, the step earns no progress
        let progress_to = self.progress_distance().unwrap_or(self.prev_distance);
        let (reward, outcome) = if self.collides(self.pose.position) {
            (rw.collision, Outcome::Collision)
        } else if distance <= self.config.episode.goal_tolerance {
            (rw.goal, Outcome::Goal)
        } else {
            // the nearest valid return (a dropped one is NaN, which `min` skips)
            let nearest = self.ranges.iter().fold(f32::INFINITY, |m, r| m.min(*r));
            let clearance = nearest - robot.radius;
            let r = rw.progress * (self.prev_distance - progress_to)
                - rw.proximity * (rw.proximity_distance - clearance).max(0.0)
                - rw.turn * a[1].abs()
                - rw.step;
            let outcome = if self.steps >= self.config.episode.max_steps {
                Outcome::Timeout
            } else {
                Outcome::Running
            };
            (r, outcome)
        };
        self.prev_distance = progress_to;
        Step {
            reward,
            terminated: matches!(outcome, Outcome::Goal | Outcome::Collision),
            truncated: outcome == Outcome::Timeout,
            outcome,
        }
    }
}

#[cfg(test)]
mod tests;

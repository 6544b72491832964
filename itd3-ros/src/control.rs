//! The node's decisions, apart from any DDS plumbing so that they can be tested with made-up
//! clocks: what to send on `/cmd_vel` given the latest scan, odometry and goal.
//!
//! The robot moves only when all of these hold; otherwise it gets a zero velocity and the log
//! says why ([`Stop`]):
//! - a goal has arrived, in the odometry's frame, and is farther than the goal tolerance;
//! - the latest odometry and the latest scan arrived less than the stale time ago;
//! - the latest scan is usable (`crate::scan`).
//!
//! One command is computed per new scan, and at most one per control period. A new goal, and any
//! stop, resets the previous action the policy sees to zero (and a learned memory's state), as
//! at the start of an episode.

use std::time::{Duration, Instant};

use itd3_core::geometry::{Pose2, RobotFrameVector};
use itd3_core::{History, ObsSpec};
use itd3_embedded::Policy;
use nalgebra::Point2;

use crate::msgs::{LaserScan, Odometry, PoseStamped, Twist};
use crate::scan::{robot_scan, ScanError};

/// Floats of runtime scratch: any model up to widths of about 1,000.
pub const SCRATCH: usize = 8192;

/// How the node decides; every field is a command-line flag.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlConfig {
    /// Shortest time between two commands (the policy's control period).
    pub period: Duration,
    /// A scan or odometry older than this stops the robot.
    pub stale: Duration,
    /// The goal counts as reached within this distance (m).
    pub goal_tolerance: f32,
    /// The LiDAR's mounting yaw, counter-clockwise from the robot's forward axis (rad).
    pub lidar_yaw: f32,
}

/// Why the robot is stopped.
#[derive(Clone, Debug, PartialEq)]
pub enum Stop {
    /// No goal has arrived yet.
    NoGoal,
    /// The goal is reached.
    GoalReached {
        /// Distance left (m).
        distance: f32,
    },
    /// The goal's frame is not the odometry's, and the node has no transforms.
    GoalFrame {
        /// The goal's `header.frame_id`.
        goal: String,
        /// The odometry's `header.frame_id`.
        odom: String,
    },
    /// No odometry yet.
    NoOdometry,
    /// No scan yet.
    NoScan,
    /// The odometry is older than the stale time.
    StaleOdometry(Duration),
    /// The scan is older than the stale time.
    StaleScan(Duration),
    /// The scan cannot be used.
    BadScan(ScanError),
    /// The node is shutting down.
    Shutdown,
}

impl std::fmt::Display for Stop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Stop::NoGoal => write!(f, "no goal yet (send one on the goal topic)"),
            Stop::GoalReached { distance } => write!(f, "goal reached ({distance:.2} m away)"),
            Stop::GoalFrame { goal, odom } => write!(
                f,
                "the goal is in frame `{goal}` but odometry is in `{odom}`; send goals in `{odom}`"
            ),
            Stop::NoOdometry => write!(f, "no odometry yet"),
            Stop::NoScan => write!(f, "no scan yet"),
            Stop::StaleOdometry(age) => write!(f, "odometry is stale ({} ms old)", age.as_millis()),
            Stop::StaleScan(age) => write!(f, "scan is stale ({} ms old)", age.as_millis()),
            Stop::BadScan(e) => write!(f, "unusable scan: {e}"),
            Stop::Shutdown => write!(f, "shutting down"),
        }
    }
}

/// What to publish.
#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    /// The policy's velocity for the latest scan.
    Drive {
        /// The velocity command.
        twist: Twist,
        /// The policy's normalised action.
        normalized: [f32; 2],
    },
    /// Zero velocity, and why.
    Stop(Stop),
}

impl Command {
    /// The message for `/cmd_vel`.
    pub fn twist(&self) -> Twist {
        match self {
            Command::Drive { twist, .. } => *twist,
            Command::Stop(_) => Twist::default(),
        }
    }
}

/// The latest inputs and the policy.
pub struct Controller<'a> {
    policy: Policy<'a, SCRATCH>,
    config: ControlConfig,
    scan: Option<(Instant, LaserScan)>,
    /// Whether the latest scan has been acted on.
    scan_used: bool,
    odom: Option<(Instant, Odometry)>,
    goal: Option<PoseStamped>,
    /// The previous action and the observation's traces; reset by a new goal and by every
    /// stop (the policy then starts again as at an episode's first step).
    history: History,
    last_drive: Option<Instant>,
    ranges: Vec<f32>,
}

impl<'a> Controller<'a> {
    /// A controller for a loaded policy.
    pub fn new(policy: Policy<'a, SCRATCH>, config: ControlConfig) -> Self {
        Self {
            policy,
            config,
            scan: None,
            scan_used: false,
            odom: None,
            goal: None,
            history: History::NEW,
            last_drive: None,
            ranges: Vec::new(),
        }
    }

    /// The observation spec of the policy.
    pub fn obs_spec(&self) -> &ObsSpec {
        self.policy.obs_spec()
    }

    /// A scan arrived at `now`.
    pub fn on_scan(&mut self, scan: LaserScan, now: Instant) {
        self.scan = Some((now, scan));
        self.scan_used = false;
    }

    /// Odometry arrived at `now`.
    pub fn on_odometry(&mut self, odom: Odometry, now: Instant) {
        self.odom = Some((now, odom));
    }

    /// A goal arrived: the next command starts a new episode.
    pub fn on_goal(&mut self, goal: PoseStamped) {
        self.goal = Some(goal);
        self.forget();
    }

    /// Forgets the episode so far: the previous action, the observation's traces and a
    /// learned memory's state, as at the start of an episode.
    fn forget(&mut self) {
        self.history.reset();
        self.policy.reset();
    }

    /// Why the robot must stand still at `now`, if it must.
    pub fn stop_reason(&self, now: Instant) -> Option<Stop> {
        let Some(goal) = &self.goal else {
            return Some(Stop::NoGoal);
        };
        let Some((odom_at, odom)) = &self.odom else {
            return Some(Stop::NoOdometry);
        };
        let frame = &goal.header.frame_id;
        if !frame.is_empty() && *frame != odom.header.frame_id {
            return Some(Stop::GoalFrame {
                goal: frame.clone(),
                odom: odom.header.frame_id.clone(),
            });
        }
        let odom_age = now.saturating_duration_since(*odom_at);
        if odom_age > self.config.stale {
            return Some(Stop::StaleOdometry(odom_age));
        }
        let Some((scan_at, _)) = &self.scan else {
            return Some(Stop::NoScan);
        };
        let scan_age = now.saturating_duration_since(*scan_at);
        if scan_age > self.config.stale {
            return Some(Stop::StaleScan(scan_age));
        }
        let distance = self.goal_in_robot().norm();
        if distance <= self.config.goal_tolerance {
            return Some(Stop::GoalReached { distance });
        }
        None
    }

    /// The goal in the robot frame, from the latest odometry (zero without one).
    fn goal_in_robot(&self) -> RobotFrameVector {
        match (&self.goal, &self.odom) {
            (Some(goal), Some((_, odom))) => {
                let p = &odom.pose.pose;
                let pose = Pose2::new(
                    p.position.x as f32,
                    p.position.y as f32,
                    p.orientation.yaw() as f32,
                );
                let g = &goal.pose.position;
                pose.to_robot_frame(Point2::new(g.x as f32, g.y as f32))
            }
            _ => RobotFrameVector::zeros(),
        }
    }

    /// The command at `now`: a stop if the robot must stand still, the policy's velocity for a
    /// scan not yet acted on once the control period since the last one is (nearly) over, and
    /// `None` otherwise (the base keeps the last command).
    pub fn decide(&mut self, now: Instant) -> Option<Command> {
        if let Some(stop) = self.stop_reason(now) {
            self.forget();
            self.last_drive = None;
            return Some(Command::Stop(stop));
        }
        let due = self
            .last_drive
            .is_none_or(|t| now.saturating_duration_since(t) >= self.min_spacing());
        if self.scan_used || !due {
            return None;
        }
        let goal = self.goal_in_robot();
        let (_, msg) = self.scan.as_ref()?;
        let scan = match robot_scan(msg, self.config.lidar_yaw, &mut self.ranges) {
            Ok(scan) => scan,
            Err(e) => {
                self.scan_used = true;
                self.forget();
                return Some(Command::Stop(Stop::BadScan(e)));
            }
        };
        let action = self.policy.act_from_sensors(&scan, goal, &self.history);
        self.scan_used = true;
        self.history
            .record(self.policy.obs_spec(), goal, action.normalized);
        self.last_drive = Some(now);
        Some(Command::Drive {
            twist: Twist::planar(
                action.velocity.linear as f64,
                action.velocity.angular as f64,
            ),
            normalized: action.normalized,
        })
    }

    /// The shortest time between two drive commands: 90 % of the control period, so that a
    /// scan arriving a little early (LiDAR jitter) is not held back a whole period.
    fn min_spacing(&self) -> Duration {
        self.config.period * 9 / 10
    }

    /// When [`Self::decide`] should next be asked without a new message: the next control
    /// period boundary, for a scan that came early.
    pub fn next_due(&self) -> Option<Instant> {
        match (self.scan_used, self.last_drive) {
            (false, Some(t)) => Some(t + self.min_spacing()),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests;

use std::f32::consts::TAU;

use super::*;
use crate::msgs::{Header, Pose, Quaternion};

static WEIGHTS: &[u8] = itd3_embedded::include_weights!("../../../weights/itd3-compact-f32.itd3");

fn config() -> ControlConfig {
    ControlConfig {
        period: Duration::from_millis(100),
        stale: Duration::from_millis(500),
        goal_tolerance: 0.3,
        lidar_yaw: 0.0,
    }
}

fn controller() -> Controller<'static> {
    Controller::new(Policy::new(WEIGHTS).unwrap(), config())
}

/// A controller with a goal at (4, 1), the robot at (1, 2) heading 0.5 rad and `laser(0)`, all
/// arrived at `t0`.
fn ready(t0: Instant) -> Controller<'static> {
    let mut c = controller();
    c.on_goal(goal(4.0, 1.0, "odom"));
    c.on_odometry(odom(1.0, 2.0, 0.5), t0);
    c.on_scan(laser(0), t0);
    c
}

fn reference() -> Policy<'static, SCRATCH> {
    Policy::new(WEIGHTS).unwrap()
}

fn odom(x: f64, y: f64, yaw: f64) -> Odometry {
    let mut o = Odometry {
        header: Header {
            frame_id: "odom".into(),
            ..Header::default()
        },
        ..Odometry::default()
    };
    o.pose.pose = Pose {
        position: crate::msgs::Point { x, y, z: 0.0 },
        orientation: Quaternion::from_yaw(yaw),
    };
    o
}

fn goal(x: f64, y: f64, frame: &str) -> PoseStamped {
    let mut g = PoseStamped {
        header: Header {
            frame_id: frame.into(),
            ..Header::default()
        },
        ..PoseStamped::default()
    };
    g.pose.position.x = x;
    g.pose.position.y = y;
    g
}

fn laser(k: usize) -> LaserScan {
    LaserScan {
        angle_min: 0.0,
        angle_increment: TAU / 360.0,
        range_min: 0.05,
        range_max: 3.5,
        ranges: (0..360)
            .map(|i| 0.5 + ((i * 7 + k) % 30) as f32 * 0.1)
            .collect(),
        ..LaserScan::default()
    }
}

/// The policy's action for `laser(k)` with the robot at (1, 2) heading 0.5 rad, goal at (4, 1).
fn expected(
    policy: &mut Policy<'static, SCRATCH>,
    k: usize,
    prev: [f32; 2],
) -> itd3_embedded::Action {
    let msg = laser(k);
    let scan = LidarScan {
        ranges: &msg.ranges,
        angle_min: 0.0,
        angle_increment: msg.angle_increment,
    };
    let pose = Pose2::new(1.0, 2.0, 0.5f64 as f32);
    policy.act_from_sensors(
        &scan,
        pose.to_robot_frame(Point2::new(4.0, 1.0)),
        &History::with_prev_action(prev),
    )
}

use itd3_core::LidarScan;

#[test]
fn it_stops_until_goal_odometry_and_scan_are_in_and_then_drives_as_the_runtime_does() {
    let t0 = Instant::now();
    let mut c = controller();
    assert_eq!(c.decide(t0), Some(Command::Stop(Stop::NoGoal)));
    c.on_goal(goal(4.0, 1.0, "odom"));
    assert_eq!(c.decide(t0), Some(Command::Stop(Stop::NoOdometry)));
    c.on_odometry(odom(1.0, 2.0, 0.5), t0);
    assert_eq!(c.decide(t0), Some(Command::Stop(Stop::NoScan)));
    c.on_scan(laser(0), t0);
    let mut reference = reference();
    let want = expected(&mut reference, 0, [0.0; 2]);
    let Some(Command::Drive { twist, normalized }) = c.decide(t0) else {
        panic!("no drive")
    };
    assert_eq!(normalized, want.normalized);
    assert_eq!(twist.linear.x, want.velocity.linear as f64);
    assert_eq!(twist.angular.z, want.velocity.angular as f64);
    // the same scan is not acted on twice
    assert_eq!(c.decide(t0 + Duration::from_millis(150)), None);
    // the next scan uses the previous action
    let t1 = t0 + Duration::from_millis(100);
    c.on_odometry(odom(1.0, 2.0, 0.5), t1);
    c.on_scan(laser(1), t1);
    let want1 = expected(&mut reference, 1, want.normalized);
    assert!(
        matches!(c.decide(t1), Some(Command::Drive { normalized, .. }) if normalized == want1.normalized)
    );
    // a new goal starts an episode: previous action zero again
    c.on_goal(goal(4.0, 1.0, ""));
    let t2 = t1 + Duration::from_millis(100);
    c.on_scan(laser(2), t2);
    let want2 = expected(&mut reference, 2, [0.0; 2]);
    assert!(
        matches!(c.decide(t2), Some(Command::Drive { normalized, .. }) if normalized == want2.normalized)
    );
}

#[test]
fn stale_scan_or_odometry_stops_the_robot() {
    let t0 = Instant::now();
    let mut c = ready(t0);
    assert!(matches!(c.decide(t0), Some(Command::Drive { .. })));
    let late = t0 + Duration::from_millis(600);
    assert!(matches!(
        c.decide(late),
        Some(Command::Stop(Stop::StaleOdometry(_)))
    ));
    c.on_odometry(odom(1.0, 2.0, 0.5), late);
    assert!(
        matches!(c.decide(late), Some(Command::Stop(Stop::StaleScan(age))) if age >= Duration::from_millis(600))
    );
    assert_eq!(c.decide(late).unwrap().twist(), Twist::default());
    // fresh data again: it drives, with the previous action reset by the stop
    c.on_scan(laser(3), late);
    let want = expected(&mut reference(), 3, [0.0; 2]);
    assert!(
        matches!(c.decide(late), Some(Command::Drive { normalized, .. }) if normalized == want.normalized)
    );
}

#[test]
fn the_goal_reached_and_a_goal_in_another_frame_stop_the_robot() {
    let t0 = Instant::now();
    let mut c = controller();
    c.on_odometry(odom(1.0, 2.0, 0.5), t0);
    c.on_scan(laser(0), t0);
    c.on_goal(goal(1.2, 2.1, "odom"));
    assert!(
        matches!(c.decide(t0), Some(Command::Stop(Stop::GoalReached { distance })) if distance < 0.3)
    );
    c.on_goal(goal(4.0, 1.0, "map"));
    let stop = c.decide(t0);
    assert_eq!(
        stop,
        Some(Command::Stop(Stop::GoalFrame {
            goal: "map".into(),
            odom: "odom".into()
        }))
    );
    assert!(stop
        .unwrap()
        .to_string_lossy()
        .contains("send goals in `odom`"));
}

#[test]
fn at_most_one_command_per_control_period() {
    let t0 = Instant::now();
    let mut c = ready(t0);
    assert!(matches!(c.decide(t0), Some(Command::Drive { .. })));
    let early = t0 + Duration::from_millis(30);
    c.on_odometry(odom(1.0, 2.0, 0.5), early);
    c.on_scan(laser(1), early);
    assert_eq!(c.decide(early), None);
    let due = c.next_due().unwrap();
    assert_eq!(due, t0 + Duration::from_millis(90));
    assert!(matches!(c.decide(due), Some(Command::Drive { .. })));
    assert_eq!(c.next_due(), None);
}

#[test]
fn an_unusable_scan_stops_the_robot() {
    let t0 = Instant::now();
    let mut c = controller();
    c.on_goal(goal(4.0, 1.0, "odom"));
    c.on_odometry(odom(1.0, 2.0, 0.5), t0);
    c.on_scan(LaserScan::default(), t0);
    assert_eq!(
        c.decide(t0),
        Some(Command::Stop(Stop::BadScan(ScanError::Empty)))
    );
    assert_eq!(c.decide(t0), None, "reported once per scan");
}

trait Lossy {
    fn to_string_lossy(&self) -> String;
}

impl Lossy for Command {
    fn to_string_lossy(&self) -> String {
        match self {
            Command::Stop(s) => s.to_string(),
            Command::Drive { .. } => String::new(),
        }
    }
}

/// A policy with the observation's traces: the controller keeps the history a robot's loop
/// must, recording each action against the goal it answered, and a new goal clears it.
#[test]
fn a_policy_with_memory_drives_with_the_history_it_records() {
    use itd3_core::{Arch, Encoding, Memory, ModelSpec, Preset};
    let obs = ObsSpec {
        memory: Memory::TRACES,
        ..ObsSpec::DEFAULT
    };
    let model = ModelSpec::new(Arch::Itd3, Preset::Compact, obs.obs_dim());
    let bytes = itd3_core::weights::synthetic(&model, &obs, Encoding::F32, 11, 1.0).unwrap();
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    let mut c = Controller::new(Policy::new(bytes).unwrap(), config());
    let mut reference = Policy::<'static, SCRATCH>::new(bytes).unwrap();
    let t0 = Instant::now();
    c.on_goal(goal(4.0, 1.0, "odom"));
    let mut history = History::NEW;
    for k in 0..8 {
        let t = t0 + Duration::from_millis(100 * k as u64);
        let pose = Pose2::new(1.0 + 0.2 * k as f32, 2.0, 0.5);
        c.on_odometry(odom(pose.position.x as f64, 2.0, 0.5), t);
        c.on_scan(laser(k), t);
        let msg = laser(k);
        let scan = LidarScan {
            ranges: &msg.ranges,
            angle_min: 0.0,
            angle_increment: msg.angle_increment,
        };
        let g = pose.to_robot_frame(Point2::new(4.0, 1.0));
        let want = reference.act_from_sensors(&scan, g, &history);
        history.record(&obs, g, want.normalized);
        let Some(Command::Drive { normalized, .. }) = c.decide(t) else {
            panic!("no drive at step {k}")
        };
        assert_eq!(normalized, want.normalized, "step {k}");
    }
    assert_ne!(history, History::NEW);
    // a new goal: the next action is a first step's again
    c.on_goal(goal(4.0, 1.0, "odom"));
    let t = t0 + Duration::from_millis(900);
    c.on_scan(laser(3), t);
    let msg = laser(3);
    let scan = LidarScan {
        ranges: &msg.ranges,
        angle_min: 0.0,
        angle_increment: msg.angle_increment,
    };
    let g = Pose2::new(1.0 + 0.2 * 7.0, 2.0, 0.5).to_robot_frame(Point2::new(4.0, 1.0));
    let fresh = reference.act_from_sensors(&scan, g, &History::NEW);
    assert!(
        matches!(c.decide(t), Some(Command::Drive { normalized, .. }) if normalized == fresh.normalized)
    );
}

//! `itd3-ros`: the ROS 2 node. `itd3-ros --weights weights/itd3-compact-f32.itd3` subscribes to
//! `/scan`, `/odom` and `/goal_pose` and publishes `/cmd_vel`; `--help` lists every parameter.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use clap::Parser;
use itd3_ros::control::ControlConfig;
use itd3_ros::node::{run, NodeConfig};

/// Drive a robot with an itd3 policy: LaserScan + Odometry + goal in, Twist out.
#[derive(Parser)]
#[command(name = "itd3-ros", version)]
struct Args {
    /// The weight file (f32 or int8) to run.
    #[arg(long)]
    weights: PathBuf,
    /// LaserScan topic.
    #[arg(long, default_value = "/scan")]
    scan_topic: String,
    /// Odometry topic; goals must be given in its frame (`header.frame_id`).
    #[arg(long, default_value = "/odom")]
    odom_topic: String,
    /// Goal topic (PoseStamped, as RViz's 2D Goal Pose tool sends).
    #[arg(long, default_value = "/goal_pose")]
    goal_topic: String,
    /// Velocity command topic.
    #[arg(long, default_value = "/cmd_vel")]
    cmd_topic: String,
    /// Most commands per second: the policy's control rate (the built-in world steps at
    /// 10 Hz). One command per new scan, at most this often.
    #[arg(long, default_value_t = 10.0, value_parser = positive)]
    rate_hz: f64,
    /// A scan or odometry older than this (ms) stops the robot.
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..))]
    stale_ms: u64,
    /// Distance to the goal (m) at which it counts as reached and the robot stops.
    #[arg(long, default_value_t = 0.3, value_parser = positive)]
    goal_tolerance: f64,
    /// Mounting yaw of the LiDAR, counter-clockwise from the robot's forward axis (rad).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true, value_parser = finite)]
    lidar_yaw: f64,
    /// DDS domain (as ROS_DOMAIN_ID).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u16).range(0..=232))]
    domain_id: u16,
    /// Node name.
    #[arg(long, default_value = "itd3_navigator")]
    name: String,
    /// Node namespace.
    #[arg(long, default_value = "/")]
    namespace: String,
}

fn finite(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("`{s}` is not a finite number")),
    }
}

fn positive(s: &str) -> Result<f64, String> {
    match finite(s)? {
        v if v > 0.0 => Ok(v),
        _ => Err(format!("`{s}` is not a positive number")),
    }
}

static SHUTDOWN: AtomicBool = AtomicBool::new(false);

fn main() -> ExitCode {
    let a = Args::parse();
    let cfg = NodeConfig {
        weights: a.weights,
        name: a.name,
        namespace: a.namespace,
        domain_id: a.domain_id,
        scan_topic: a.scan_topic,
        odom_topic: a.odom_topic,
        goal_topic: a.goal_topic,
        cmd_topic: a.cmd_topic,
        control: ControlConfig {
            period: Duration::from_secs_f64(1.0 / a.rate_hz),
            stale: Duration::from_millis(a.stale_ms),
            goal_tolerance: a.goal_tolerance as f32,
            lidar_yaw: a.lidar_yaw as f32,
        },
    };
    if let Err(e) = ctrlc::set_handler(|| SHUTDOWN.store(true, Ordering::Relaxed)) {
        eprintln!("[itd3-ros] error: cannot handle Ctrl-C: {e}");
        return ExitCode::FAILURE;
    }
    match run(&cfg, &SHUTDOWN, |line| eprintln!("[itd3-ros] {line}")) {
        Ok(figures) => {
            eprintln!("[itd3-ros] {}", figures.summary());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("[itd3-ros] error: {e}");
            ExitCode::FAILURE
        }
    }
}

//! A ROS 2 node that drives a robot with an itd3 policy: `sensor_msgs/LaserScan` on `/scan`,
//! `nav_msgs/Odometry` on `/odom` and `geometry_msgs/PoseStamped` on `/goal_pose` in,
//! `geometry_msgs/Twist` on `/cmd_vel` out, each command computed by `itd3-embedded`'s
//! `Policy::act_from_sensors`, the code that runs on a microcontroller. Built on `ros2-client`
//! (pure Rust, over RustDDS), so no ROS installation is needed to build or run it.
//!
//! - [`msgs`]: the ROS 2 message types, field for field;
//! - [`scan`]: LaserScan conventions (REP 117, bearings, mounting yaw) → the raw scan;
//! - [`control`]: the decisions: when to drive, when and why to stop;
//! - [`node`]: the DDS side: topics, QoS, the event loop, latency and CPU figures.
#![warn(missing_docs)]

pub mod control;
pub mod msgs;
pub mod node;
pub mod scan;

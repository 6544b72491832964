//! The node on a simulated robot: this test plays the robot. It publishes scans, odometry and
//! goals from the built-in world, integrates the `/cmd_vel` it gets back, and checks that the
//! episodes end as `eval` says they do; then that stale data, a refused weight file and Ctrl-C
//! all stop the robot.
//!
//! DDS discovers by multicast, so the test runs in a network namespace of its own (`unshare -n`,
//! as root) with only `lo` up: no packet can leave the machine. Where that is not allowed the
//! test says so and passes, unless `ITD3_ROS_REQUIRE_NETNS=1` (set by CI) makes it fail.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

use itd3_core::{ObsSpec, Velocity};
use itd3_ros::msgs::{Header, LaserScan, Odometry, Point, Pose, PoseStamped, Quaternion, Twist};
use itd3_train::env::world::{NavWorld, WorldConfig};
use itd3_train::env::{Env, Outcome};
use itd3_train::hil::Spread;
use itd3_train::rl::eval::evaluate;
use itd3_train::rl::seeds::EpisodeSet;
use itd3_train::run::RuntimePolicy;
use ros2_client::{
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile,
    Subscription,
};

const EPISODES: usize = 12;
const SEED: u64 = 7;
const WEIGHTS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../weights/itd3-compact-f32.itd3"
);

/// Runs the calling test again inside a private network namespace; true when this process is
/// the one inside (and should do the work).
fn in_private_netns(test: &str) -> bool {
    if std::env::var_os("ITD3_ROS_NETNS").is_some() {
        for args in [
            &["link", "set", "lo", "up"][..],
            &["link", "set", "lo", "multicast", "on"],
            &["route", "add", "224.0.0.0/4", "dev", "lo"],
        ] {
            let ok = Command::new("ip")
                .args(args)
                .status()
                .is_ok_and(|s| s.success());
            assert!(ok, "ip {args:?} failed inside the namespace");
        }
        return true;
    }
    let allowed = Command::new("unshare")
        .args(["-n", "true"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !allowed {
        let msg = "cannot make a private network namespace (`unshare -n` needs root)";
        assert!(
            std::env::var_os("ITD3_ROS_REQUIRE_NETNS").is_none(),
            "{msg}, and ITD3_ROS_REQUIRE_NETNS is set"
        );
        eprintln!("skipped: {msg}");
        return false;
    }
    let status = Command::new("unshare")
        .arg("-n")
        .arg("--")
        .arg(std::env::current_exe().unwrap())
        .args([test, "--exact", "--nocapture", "--test-threads=1"])
        .env("ITD3_ROS_NETNS", "1")
        .status()
        .unwrap();
    assert!(status.success(), "the test failed inside its namespace");
    false
}

/// The node under test, its log lines on a channel.
struct NodeProcess {
    child: Child,
    log: Receiver<String>,
    lines: Vec<String>,
}

impl NodeProcess {
    fn start(args: &[&str]) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_itd3-ros"))
            .args(args)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let (tx, log) = channel();
        let err = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                eprintln!("{line}");
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            child,
            log,
            lines: Vec::new(),
        }
    }

    /// Waits until a log line contains `text`.
    fn wait_log(&mut self, text: &str, within: Duration) -> bool {
        let end = Instant::now() + within;
        loop {
            if self.lines.iter().any(|l| l.contains(text)) {
                return true;
            }
            match self
                .log
                .recv_timeout(end.saturating_duration_since(Instant::now()))
            {
                Ok(line) => self.lines.push(line),
                Err(_) => return false,
            }
        }
    }

    fn interrupt(&self) {
        let ok = Command::new("kill")
            .args(["-INT", &self.child.id().to_string()])
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok);
    }

    /// CPU time of the process so far (its threads' run time).
    fn cpu(&self) -> Duration {
        let mut ns = 0u64;
        let dir = format!("/proc/{}/task", self.child.id());
        for task in std::fs::read_dir(dir).unwrap().flatten() {
            if let Ok(s) = std::fs::read_to_string(task.path().join("schedstat")) {
                ns += s.split_whitespace().next().unwrap().parse::<u64>().unwrap();
            }
        }
        Duration::from_nanos(ns)
    }
}

impl Drop for NodeProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The robot: publishers of what its sensors see, a subscription to what it is told.
struct Robot {
    _node: Node,
    scan: Publisher<LaserScan>,
    odom: Publisher<Odometry>,
    goal: Publisher<PoseStamped>,
    cmd: Subscription<Twist>,
}

impl Robot {
    fn new() -> Self {
        let context = Context::new().unwrap();
        let mut node = context
            .new_node(NodeName::new("/", "sim_robot").unwrap(), NodeOptions::new())
            .unwrap();
        let qos = QosProfile::publisher_default()
            .history(ros2_client::qos::History::KeepLast { depth: 16 });
        let topic = |node: &Node, name: &str, pkg: &str, ty: &str| {
            node.create_topic(
                &Name::parse(name).unwrap(),
                MessageTypeName::new(pkg, ty),
                &qos,
            )
            .unwrap()
        };
        let t_scan = topic(&node, "/scan", "sensor_msgs", "LaserScan");
        let t_odom = topic(&node, "/odom", "nav_msgs", "Odometry");
        let t_goal = topic(&node, "/goal_pose", "geometry_msgs", "PoseStamped");
        let t_cmd = topic(&node, "/cmd_vel", "geometry_msgs", "Twist");
        Self {
            scan: node.create_publisher(&t_scan, Some(qos.clone())).unwrap(),
            odom: node.create_publisher(&t_odom, Some(qos.clone())).unwrap(),
            goal: node.create_publisher(&t_goal, Some(qos.clone())).unwrap(),
            cmd: node.create_subscription(&t_cmd, Some(qos.clone())).unwrap(),
            _node: node,
        }
    }

    fn drain(&self) {
        while let Ok(Some(_)) = self.cmd.take() {}
    }

    fn next_cmd(&self, within: Duration) -> Option<Twist> {
        let end = Instant::now() + within;
        while Instant::now() < end {
            if let Ok(Some((t, _))) = self.cmd.take() {
                return Some(t);
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        None
    }

    fn publish_goal(&self, world: &NavWorld) {
        let g = world.goal();
        self.goal
            .publish(PoseStamped {
                header: header("odom"),
                pose: Pose {
                    position: Point {
                        x: g.x as f64,
                        y: g.y as f64,
                        z: 0.0,
                    },
                    orientation: Quaternion::default(),
                },
            })
            .unwrap();
    }

    /// Odometry, then (a moment later, so that it is the newer one at the node) the scan, as a
    /// LiDAR driver reports it: no return beyond the range is +inf, a negative reading −inf.
    /// Returns when the scan was published.
    fn publish_sensors(&self, world: &NavWorld, spec: &ObsSpec) -> Instant {
        let p = world.pose();
        let mut odom = Odometry {
            header: header("odom"),
            child_frame_id: "base_link".into(),
            ..Odometry::default()
        };
        odom.pose.pose = Pose {
            position: Point {
                x: p.position.x as f64,
                y: p.position.y as f64,
                z: 0.0,
            },
            orientation: Quaternion::from_yaw(p.heading as f64),
        };
        self.odom.publish(odom).unwrap();
        std::thread::sleep(Duration::from_millis(2));
        let s = world.scan();
        let ranges = s
            .ranges
            .iter()
            .map(|&r| {
                if r > spec.max_range {
                    f32::INFINITY
                } else if r < 0.0 {
                    f32::NEG_INFINITY
                } else {
                    r
                }
            })
            .collect::<Vec<_>>();
        let at = Instant::now();
        self.scan
            .publish(LaserScan {
                header: header("base_scan"),
                angle_min: s.angle_min,
                angle_max: s.angle_min + s.angle_increment * (ranges.len() as f32 - 1.0),
                angle_increment: s.angle_increment,
                time_increment: 0.0,
                scan_time: 0.1,
                range_min: 0.0,
                range_max: spec.max_range,
                ranges,
                intensities: Vec::new(),
            })
            .unwrap();
        at
    }
}

fn header(frame: &str) -> Header {
    Header {
        frame_id: frame.into(),
        ..Header::default()
    }
}

/// Outcome of each held-out episode as `eval` runs them.
fn eval_outcomes(world: &WorldConfig) -> Vec<(Outcome, usize)> {
    let bytes = std::fs::read(WEIGHTS).unwrap();
    let mut env = NavWorld::new(world.clone()).unwrap();
    let mut policy = RuntimePolicy::load(&bytes, env.obs_spec()).unwrap();
    let mut outcomes = Vec::new();
    evaluate(
        &mut policy,
        &mut env,
        EPISODES,
        EpisodeSet::Test(SEED),
        |_, env, o| {
            if o != Outcome::Running {
                outcomes.push((o, env.steps()));
            }
        },
    );
    outcomes
}

#[test]
fn the_node_drives_a_simulated_robot_as_eval_does_and_stops_it_safely() {
    if !in_private_netns("the_node_drives_a_simulated_robot_as_eval_does_and_stops_it_safely") {
        return;
    }
    let config = WorldConfig::default();
    let want = eval_outcomes(&config);
    let tolerance = config.episode.goal_tolerance.to_string();
    let mut node = NodeProcess::start(&[
        "--weights",
        WEIGHTS,
        "--rate-hz",
        "1000",
        "--goal-tolerance",
        &tolerance,
    ]);
    let robot = Robot::new();
    let mut world = NavWorld::new(config.clone()).unwrap();
    let spec = *world.obs_spec();
    let mut obs = vec![0.0; world.obs_dim()];

    // Discovery: repeat a scene until the node answers it with a drive command.
    world.reset(EpisodeSet::Validation(0).episode(0), &mut obs);
    let start = Instant::now();
    loop {
        robot.publish_goal(&world);
        robot.publish_sensors(&world, &spec);
        if let Some(t) = robot.next_cmd(Duration::from_millis(200)) {
            if t != Twist::default() {
                break;
            }
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "the node never drove"
        );
    }
    eprintln!("discovery took {:?}", start.elapsed());

    // Episodes: one command per scan, integrated by the world.
    let mut got = Vec::new();
    let mut round_trips = Vec::new();
    for k in 0..EPISODES {
        world.reset(EpisodeSet::Test(SEED).episode(k as u64), &mut obs);
        robot.publish_goal(&world);
        std::thread::sleep(Duration::from_millis(30));
        loop {
            robot.drain();
            let sent = robot.publish_sensors(&world, &spec);
            let twist = robot
                .next_cmd(Duration::from_secs(5))
                .expect("no /cmd_vel for a scan");
            round_trips.push(sent.elapsed());
            let v = Velocity {
                linear: twist.linear.x as f32,
                angular: twist.angular.z as f32,
            };
            let a = [0.0, v.angular / spec.bounds.max_angular];
            let step = world.step_velocity(v, a, &mut obs);
            if step.done() {
                got.push((step.outcome, world.steps()));
                break;
            }
        }
    }
    let mut micros: Vec<f64> = round_trips.iter().map(|d| d.as_secs_f64() * 1e6).collect();
    let spread = Spread::of(&mut micros).expect("steps were driven");
    eprintln!(
        "{} steps; robot side, scan published to its /cmd_vel received: median {:.0} µs, p99 {:.0} µs",
        round_trips.len(),
        spread.median,
        spread.p99
    );
    let outcomes = |v: &[(Outcome, usize)]| v.iter().map(|(o, _)| *o).collect::<Vec<_>>();
    assert_eq!(
        outcomes(&got),
        outcomes(&want),
        "episode outcomes differ from eval's"
    );
    for ((_, a), (_, b)) in got.iter().zip(&want) {
        assert!(a.abs_diff(*b) <= 2, "steps {a} vs eval's {b}");
    }
    eprintln!("outcomes and step counts as eval: {got:?}");

    // CPU at 10 Hz: a scan (and odometry) every 100 ms for 5 s.
    world.reset(EpisodeSet::Validation(0).episode(1), &mut obs);
    robot.publish_goal(&world);
    let (cpu0, t0) = (node.cpu(), Instant::now());
    for _ in 0..50 {
        robot.publish_sensors(&world, &spec);
        std::thread::sleep(Duration::from_millis(98));
    }
    let cpu = node.cpu() - cpu0;
    eprintln!(
        "node CPU at 10 Hz: {:.2} % of one core over {:.1} s",
        100.0 * cpu.as_secs_f64() / t0.elapsed().as_secs_f64(),
        t0.elapsed().as_secs_f64()
    );

    // Stale data: no more scans or odometry → zero velocity within the stale time (500 ms).
    robot.drain();
    let quiet = Instant::now();
    let mut stopped = false;
    while quiet.elapsed() < Duration::from_secs(2) {
        if robot.next_cmd(Duration::from_millis(50)) == Some(Twist::default()) {
            stopped = true;
            break;
        }
    }
    assert!(stopped, "no zero velocity after the data went stale");
    assert!(
        quiet.elapsed() >= Duration::from_millis(400),
        "stopped too early"
    );
    assert!(node.wait_log("is stale", Duration::from_secs(1)));

    // Ctrl-C: a zero velocity, a clean exit and the node's figures.
    robot.publish_sensors(&world, &spec);
    std::thread::sleep(Duration::from_millis(100));
    robot.drain();
    node.interrupt();
    assert_eq!(
        robot.next_cmd(Duration::from_secs(2)),
        Some(Twist::default())
    );
    assert!(node.wait_log("shutting down", Duration::from_secs(2)));
    assert!(node.wait_log("scan to /cmd_vel median", Duration::from_secs(2)));
    let status = node.child.wait().unwrap();
    assert!(status.success(), "{status}");

    // A refused weight file: zero velocity, a failure exit and the reason.
    let bad = std::env::temp_dir().join(format!("itd3-ros-bad-{}.itd3", std::process::id()));
    let mut bytes = std::fs::read(WEIGHTS).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0xFF;
    std::fs::write(&bad, &bytes).unwrap();
    robot.drain();
    let mut refused = NodeProcess::start(&["--weights", bad.to_str().unwrap()]);
    assert_eq!(
        robot.next_cmd(Duration::from_secs(5)),
        Some(Twist::default())
    );
    assert!(refused.wait_log("refused", Duration::from_secs(2)));
    assert!(!refused.child.wait().unwrap().success());
    let _ = std::fs::remove_file(bad);
}

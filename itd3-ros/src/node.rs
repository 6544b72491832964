//! The DDS side of the node: topics and QoS, the event loop that feeds [`Controller`] and
//! publishes its commands, and the node's own latency and CPU figures.
//!
//! QoS: scans and odometry are taken best-effort (they match best-effort and reliable
//! publishers alike, and a late sample is worth nothing), goals reliably (RViz sends them once,
//! reliably), and `/cmd_vel` is published reliably.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use itd3_embedded::Policy;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    QosProfile, Subscription,
};

use crate::control::{Command, ControlConfig, Controller, Stop};
use crate::msgs::{LaserScan, Odometry, PoseStamped, Twist};

/// Zero velocities sent on shutdown, `SHUTDOWN_STOP_GAP` apart, before the node exits.
const SHUTDOWN_STOPS: usize = 3;
/// The gap between the shutdown's zero velocities (150 ms in all).
const SHUTDOWN_STOP_GAP: Duration = Duration::from_millis(50);

/// How often a stopped robot is sent zero velocity again (bases often stop by themselves when
/// `/cmd_vel` goes quiet, but not all do).
pub const STOP_REPEAT: Duration = Duration::from_millis(100);
/// Longest wait of the event loop (Ctrl-C is noticed within it).
const POLL_CAP: Duration = Duration::from_millis(50);

/// Everything the node is configured with; each field is a command-line flag.
#[derive(Clone, Debug)]
pub struct NodeConfig {
    /// The weight file.
    pub weights: PathBuf,
    /// Node name.
    pub name: String,
    /// Node namespace.
    pub namespace: String,
    /// DDS domain (`ROS_DOMAIN_ID`).
    pub domain_id: u16,
    /// LaserScan topic.
    pub scan_topic: String,
    /// Odometry topic.
    pub odom_topic: String,
    /// Goal topic.
    pub goal_topic: String,
    /// Velocity command topic.
    pub cmd_topic: String,
    /// The decisions.
    pub control: ControlConfig,
}

/// Why the node stopped or could not start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NodeError {
    /// The weight file could not be read or was refused.
    #[error("weight file {path}: {message}")]
    Weights {
        /// The file.
        path: String,
        /// Why.
        message: String,
    },
    /// A topic name is not a valid ROS 2 name.
    #[error("`{name}` is not a valid ROS 2 name: {message}")]
    Name {
        /// The name.
        name: String,
        /// Why.
        message: String,
    },
    /// DDS could not be set up or used.
    #[error("ROS 2: {0}")]
    Ros(String),
}

/// What the node measured over its run.
#[derive(Clone, Debug, Default)]
pub struct Figures {
    /// Scan arrival to its `/cmd_vel` being published, per command.
    pub latency: Vec<Duration>,
    /// CPU time the process used (all threads, DDS included).
    pub cpu: Duration,
    /// Wall time of the run.
    pub wall: Duration,
}

impl Figures {
    /// Median and 99th percentile (nearest rank) of the latency.
    pub fn latency_median_p99(&self) -> Option<(Duration, Duration)> {
        let mut v = self.latency.clone();
        if v.is_empty() {
            return None;
        }
        v.sort();
        let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
        Some((rank(0.5), rank(0.99)))
    }

    /// A line for the log.
    pub fn summary(&self) -> String {
        let cpu = 100.0 * self.cpu.as_secs_f64() / self.wall.as_secs_f64().max(1e-9);
        let latency = match self.latency_median_p99() {
            Some((m, p)) => format!(
                "scan to /cmd_vel median {} µs, p99 {} µs over {} commands",
                m.as_micros(),
                p.as_micros(),
                self.latency.len()
            ),
            None => "no commands".into(),
        };
        format!(
            "{latency}; CPU {cpu:.1} % of one core over {:.1} s",
            self.wall.as_secs_f64()
        )
    }
}

/// CPU time of this process so far (Linux `/proc/self/schedstat` sums the threads' run time
/// only for the calling thread, so sum the tasks).
fn process_cpu() -> Duration {
    let mut total = 0u64;
    if let Ok(tasks) = std::fs::read_dir("/proc/self/task") {
        for task in tasks.flatten() {
            if let Ok(s) = std::fs::read_to_string(task.path().join("schedstat")) {
                total += s
                    .split_whitespace()
                    .next()
                    .and_then(|v| v.parse::<u64>().ok())
                    .unwrap_or(0);
            }
        }
    }
    Duration::from_nanos(total)
}

/// A weight file in 4-byte aligned memory, as the runtime requires.
pub struct AlignedFile {
    words: Vec<u32>,
    len: usize,
}

impl AlignedFile {
    /// Reads `path`.
    pub fn read(path: &std::path::Path) -> Result<Self, NodeError> {
        let bytes = std::fs::read(path).map_err(|e| NodeError::Weights {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        let mut words = vec![0u32; bytes.len().div_ceil(4)];
        bytemuck::cast_slice_mut::<u32, u8>(&mut words)[..bytes.len()].copy_from_slice(&bytes);
        Ok(Self {
            words,
            len: bytes.len(),
        })
    }

    /// The file's bytes.
    pub fn bytes(&self) -> &[u8] {
        &bytemuck::cast_slice(&self.words)[..self.len]
    }
}

fn name(full: &str) -> Result<Name, NodeError> {
    Name::parse(full).map_err(|e| NodeError::Name {
        name: full.to_string(),
        message: format!("{e:?}"),
    })
}

fn ros<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> NodeError {
    move |e| NodeError::Ros(format!("{what}: {e:?}"))
}

/// The node's DDS entities.
struct Topics {
    // The node owns the DDS participant the entities below live in.
    _node: Node,
    scan: Subscription<LaserScan>,
    odom: Subscription<Odometry>,
    goal: Subscription<PoseStamped>,
    cmd: Publisher<Twist>,
}

impl Topics {
    fn open(cfg: &NodeConfig) -> Result<Self, NodeError> {
        let context = Context::with_options(ContextOptions::new().domain_id(cfg.domain_id))
            .map_err(ros("cannot create the DDS participant"))?;
        let node_name = NodeName::new(&cfg.namespace, &cfg.name).map_err(|e| NodeError::Name {
            name: format!("{}/{}", cfg.namespace, cfg.name),
            message: format!("{e:?}"),
        })?;
        let mut node = context
            .new_node(node_name, NodeOptions::new().enable_rosout(false))
            .map_err(ros("cannot create the node"))?;
        let sensor = QosProfile::subscription_default();
        let reliable = QosProfile::publisher_default();
        let topic = |node: &Node, topic: &str, pkg: &str, ty: &str, qos: &QosProfile| {
            node.create_topic(&name(topic)?, MessageTypeName::new(pkg, ty), qos)
                .map_err(ros("cannot create a topic"))
        };
        let t_scan = topic(&node, &cfg.scan_topic, "sensor_msgs", "LaserScan", &sensor)?;
        let t_odom = topic(&node, &cfg.odom_topic, "nav_msgs", "Odometry", &sensor)?;
        let t_goal = topic(
            &node,
            &cfg.goal_topic,
            "geometry_msgs",
            "PoseStamped",
            &reliable,
        )?;
        let t_cmd = topic(&node, &cfg.cmd_topic, "geometry_msgs", "Twist", &reliable)?;
        let scan = node
            .create_subscription(&t_scan, Some(sensor.clone()))
            .map_err(ros("cannot subscribe"))?;
        let odom = node
            .create_subscription(&t_odom, Some(sensor.clone()))
            .map_err(ros("cannot subscribe"))?;
        let goal = node
            .create_subscription(&t_goal, Some(reliable.clone()))
            .map_err(ros("cannot subscribe"))?;
        let cmd = node
            .create_publisher(&t_cmd, Some(reliable))
            .map_err(ros("cannot publish"))?;
        Ok(Self {
            _node: node,
            scan,
            odom,
            goal,
            cmd,
        })
    }

    fn publish(&self, twist: Twist) -> Result<(), NodeError> {
        self.cmd
            .publish(twist)
            .map_err(|e| NodeError::Ros(format!("cannot publish on /cmd_vel: {e:?}")))
    }
}

/// Runs the node until `shutdown` is set; the robot is sent zero velocity on a refused weight
/// file, on every stop and on shutdown. `log` gets a line per change of state.
pub fn run(
    cfg: &NodeConfig,
    shutdown: &AtomicBool,
    mut log: impl FnMut(&str),
) -> Result<Figures, NodeError> {
    let started = (Instant::now(), process_cpu());
    let mut topics = Topics::open(cfg)?;
    let file = AlignedFile::read(&cfg.weights);
    let policy = match &file {
        Ok(f) => Policy::new(f.bytes()).map_err(|e| format!("refused: {e}")),
        Err(NodeError::Weights { message, .. }) => Err(message.clone()),
        Err(e) => Err(e.to_string()),
    };
    let policy = match policy {
        Ok(p) => p,
        Err(message) => {
            // Repeated for a second, so that subscribers still being discovered get it too.
            log(&format!(
                "weight file {}: {message}; sending zero velocity for 1 s, then exiting",
                cfg.weights.display()
            ));
            for _ in 0..10 {
                topics.publish(Twist::default())?;
                std::thread::sleep(STOP_REPEAT);
            }
            return Err(NodeError::Weights {
                path: cfg.weights.display().to_string(),
                message,
            });
        }
    };
    let obs = *policy.obs_spec();
    log(&format!(
        "policy {:?} {}/{} from {}: {} bins, range {} m; {} → {}, goals on {}",
        policy.model().arch,
        policy.model().hidden,
        policy.model().latent,
        cfg.weights.display(),
        obs.beams,
        obs.max_range,
        cfg.scan_topic,
        cfg.cmd_topic,
        cfg.goal_topic
    ));
    let mut controller = Controller::new(policy, cfg.control.clone());

    // Every wake-up drains all three subscriptions, so one token each is only for waking.
    let mut poll = Poll::new().map_err(ros("cannot poll"))?;
    let registry = poll.registry();
    registry
        .register(&mut topics.scan, Token(1), Interest::READABLE)
        .and_then(|()| registry.register(&mut topics.odom, Token(2), Interest::READABLE))
        .and_then(|()| registry.register(&mut topics.goal, Token(3), Interest::READABLE))
        .map_err(ros("cannot poll"))?;
    let mut events = Events::with_capacity(16);
    let mut figures = Figures::default();
    let mut scan_arrival = None;
    let mut last_stop: Option<(String, Instant)> = None;
    loop {
        if shutdown.load(Ordering::Relaxed) {
            // Repeated for a moment: a write still in flight when the participant closes is
            // lost, reliable or not, and the last command a robot gets must be the stop.
            for _ in 0..SHUTDOWN_STOPS {
                topics.publish(Twist::default())?;
                std::thread::sleep(SHUTDOWN_STOP_GAP);
            }
            log(&format!("{}: sent zero velocity", Stop::Shutdown));
            break;
        }
        let now = Instant::now();
        let mut wait = POLL_CAP;
        if let Some(due) = controller.next_due() {
            wait = wait.min(due.saturating_duration_since(now));
        }
        match poll.poll(&mut events, Some(wait)) {
            // a signal (Ctrl-C) woke the wait: the loop's top notices it
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            result => result.map_err(ros("poll failed"))?,
        }
        let now = Instant::now();
        while let Ok(Some((goal, _))) = topics.goal.take() {
            log(&format!(
                "new goal ({:.2}, {:.2}) in frame `{}`",
                goal.pose.position.x, goal.pose.position.y, goal.header.frame_id
            ));
            controller.on_goal(goal);
        }
        while let Ok(Some((odom, _))) = topics.odom.take() {
            controller.on_odometry(odom, now);
        }
        while let Ok(Some((scan, _))) = topics.scan.take() {
            controller.on_scan(scan, now);
            scan_arrival = Some(now);
        }
        match controller.decide(Instant::now()) {
            None => {}
            Some(Command::Drive { twist, .. }) => {
                topics.publish(twist)?;
                if let Some(at) = scan_arrival.take() {
                    figures.latency.push(at.elapsed());
                }
                if let Some((why, _)) = last_stop.take() {
                    log(&format!("driving (was stopped: {why})"));
                }
            }
            Some(Command::Stop(stop)) => {
                let why = stop.to_string();
                let changed = last_stop.as_ref().is_none_or(|(w, _)| *w != why);
                let repeat = last_stop
                    .as_ref()
                    .is_none_or(|(_, at)| at.elapsed() >= STOP_REPEAT);
                if changed {
                    log(&format!("stopped: {why}"));
                }
                if changed || repeat {
                    topics.publish(Twist::default())?;
                    last_stop = Some((why, Instant::now()));
                }
            }
        }
    }
    figures.wall = started.0.elapsed();
    figures.cpu = process_cpu().saturating_sub(started.1);
    Ok(figures)
}

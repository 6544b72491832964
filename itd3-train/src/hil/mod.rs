//! Hardware in the loop: whole episodes of the built-in world with every action computed by a
//! controller running the `hil` firmware, over the wire protocol of `itd3_core::wire` (design
//! notes in `docs/hil.md`). The controller is QEMU's emulated Cortex-M4F ([`qemu`]) or a real
//! board on a serial port.
//!
//! Each step is also computed by the host's runtime on the same input, so a run reports how
//! many actions differ from the host's, bit for bit (none, on a correct toolchain and board).
//! The host keeps the episode's state: the observation history, and a learned memory's state,
//! which it sends with every request and takes back from every action.

pub mod qemu;

use std::io::{ErrorKind, Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use itd3_core::weights::crc32;
use itd3_core::wire::{
    encode_frame, BoardInfo, ErrorCode, FrameReader, MemoryState, Message, ObsFloats, ScanRanges,
    MAX_FRAME, MAX_MEMORY_FLOATS, MAX_PAYLOAD, MAX_SCAN_BEAMS, PROTOCOL_VERSION,
};
use serde::Serialize;

use crate::env::world::{NavWorld, WorldConfig};
use crate::rl::agent::Policy;
use crate::rl::eval::{try_evaluate, EvalReport};
use crate::rl::seeds::EpisodeSet;
use crate::run::RuntimePolicy;

/// Why a hardware-in-the-loop run stopped; every message is a sentence for the user.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HilError {
    /// Reading or writing the link failed.
    #[error("link to the board: {0}")]
    Io(#[from] std::io::Error),
    /// The serial port could not be opened.
    #[error("serial port {port}: {message}")]
    Port {
        /// The port.
        port: String,
        /// The driver's message.
        message: String,
    },
    /// The board sent nothing complete within the time-out.
    #[error("the board did not answer within {0:?} (is it running the hil firmware, at this baud rate?)")]
    Timeout(Duration),
    /// The board refused a frame.
    #[error("the board refused frame {seq}: {code} (detail {detail})")]
    Refused {
        /// Sequence number of the refused frame.
        seq: u32,
        /// Why.
        code: ErrorCode,
        /// The code's number.
        detail: u32,
    },
    /// A frame from the board was damaged.
    #[error("a frame from the board was damaged: {0}")]
    Damaged(ErrorCode),
    /// The board answered with the wrong sequence number or message.
    #[error("the board answered request {sent} with {got}")]
    Protocol {
        /// The request's sequence number.
        sent: u32,
        /// What came back.
        got: String,
    },
    /// The board runs other weights or specs than the host was given.
    #[error("the board does not run this weight file: {0}")]
    Mismatch(String),
    /// The host's weight file or world cannot be used.
    #[error("{0}")]
    Setup(String),
    /// QEMU could not be started or stopped early.
    #[error("QEMU: {0}")]
    Qemu(String),
    /// Ctrl-C.
    #[error("interrupted")]
    Interrupted,
}

impl HilError {
    /// A fault of the link rather than of the board or the request: a frame lost or damaged
    /// on the way, in either direction. [`Board`] recovers from these by re-synchronising.
    pub fn is_link_fault(&self) -> bool {
        match self {
            HilError::Timeout(_) | HilError::Damaged(_) => true,
            HilError::Refused { code, .. } => matches!(
                code,
                ErrorCode::BadFraming
                    | ErrorCode::Truncated
                    | ErrorCode::Oversized
                    | ErrorCode::BadCrc
            ),
            _ => false,
        }
    }
}

/// A byte stream to a board: reads return within a short time-out (`TimedOut`/`WouldBlock`
/// when nothing arrived), so that a silent board or Ctrl-C is noticed.
pub trait Link: Read + Write {}

impl<T: Read + Write> Link for T {}

/// How long a single read of the link may block before the deadline and Ctrl-C are checked.
pub const POLL: Duration = Duration::from_millis(20);

/// Re-synchronisations one request may take by default before its loss is an error.
pub const DEFAULT_RESYNCS: u32 = 3;

/// While re-synchronising, the link counts as drained after this long without a byte.
const DRAIN_QUIET: Duration = Duration::from_millis(100);

/// How long the host waits for a board, and how often it recovers from a lost frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LinkLimits {
    /// How long to wait for each reply.
    pub timeout: Duration,
    /// Re-synchronisations one request may take before its loss is an error (0: none).
    pub resyncs: u32,
}

impl LinkLimits {
    /// `timeout` per reply and [`DEFAULT_RESYNCS`] re-synchronisations per request.
    pub const fn new(timeout: Duration) -> Self {
        Self {
            timeout,
            resyncs: DEFAULT_RESYNCS,
        }
    }
}

/// One recovery from a lost or damaged frame (see [`Board::request`]).
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Resync {
    /// Sequence number of the request whose frame, or whose reply, was lost or damaged.
    pub seq: u32,
    /// What went wrong, as the error would have said.
    pub cause: String,
    /// The board answered the flushing delimiter with an error frame: it was holding the
    /// start of a request whose end (its delimiter among it) never arrived.
    pub held_partial_frame: bool,
}

/// One action of the board and what it cost.
#[derive(Clone, Debug, PartialEq)]
pub struct BoardAction {
    /// The normalised action.
    pub normalized: [f32; 2],
    /// The learned memory's state after this step, to send with the episode's next request
    /// (empty without a memory).
    pub memory: MemoryState,
    /// Cycles the board spent in `act`, if it counts them.
    pub cycles: Option<u32>,
    /// From the request's first byte written to the reply's last byte read, any
    /// re-synchronisation on the way included.
    pub round_trip: Duration,
}

/// The framed request/reply line to a board: sequence numbers, the frame reader and buffers.
struct Line<L: Link> {
    link: L,
    timeout: Duration,
    seq: u32,
    reader: Box<FrameReader<MAX_FRAME>>,
    /// Received bytes not yet fed to the reader.
    pending: Vec<u8>,
    scratch: Vec<u8>,
    frame: Vec<u8>,
    interrupted: Option<&'static AtomicBool>,
}

/// A session with a board that has answered the hello.
pub struct Board<L: Link> {
    line: Line<L>,
    info: BoardInfo,
    /// Re-synchronisations one request may take.
    resync_budget: u32,
    log: Vec<Resync>,
}

impl<L: Link> Board<L> {
    /// Opens a session: flushes any half-sent frame, says hello and reads the board's specs.
    /// A hello lost on the link is sent again, up to `limits.resyncs` times. `interrupted`,
    /// when set (by a Ctrl-C handler), stops any wait.
    pub fn connect(
        link: L,
        limits: LinkLimits,
        interrupted: Option<&'static AtomicBool>,
    ) -> Result<Self, HilError> {
        let mut line = Line {
            link,
            timeout: limits.timeout,
            seq: 0,
            reader: Box::new(FrameReader::new()),
            pending: Vec::new(),
            scratch: vec![0; MAX_PAYLOAD],
            frame: vec![0; MAX_FRAME],
            interrupted,
        };
        line.link.write_all(&[0])?;
        let mut log = Vec::new();
        let info = loop {
            let seq = line.seq;
            match line.hello() {
                Ok(info) => break info,
                Err(e) if e.is_link_fault() && (log.len() as u32) < limits.resyncs => {
                    log.push(line.flush_after(seq, &e)?);
                }
                Err(e) => return Err(e),
            }
        };
        Ok(Self {
            line,
            info,
            resync_budget: limits.resyncs,
            log,
        })
    }

    /// What the board reported in its hello.
    pub fn info(&self) -> &BoardInfo {
        &self.info
    }

    /// Every re-synchronisation of this session so far.
    pub fn resyncs(&self) -> &[Resync] {
        &self.log
    }

    /// Sends one request and waits for its reply (see [`HilError::Refused`] for error
    /// replies), with the time from its first byte sent to its reply's last byte read.
    ///
    /// A frame lost or damaged in either direction ([`HilError::is_link_fault`]) is recovered
    /// from, up to the session's budget per request: the host sends a lone delimiter, which
    /// ends whatever part of a frame the board holds, drains what the board sends back, opens
    /// a new session with a hello (refusing a board whose report changed) and sends the
    /// request again. The board keeps no state between requests but the sequence number, so
    /// a request answered twice is answered the same way.
    pub fn request(&mut self, msg: &Message) -> Result<(Message, Duration), HilError> {
        let start = Instant::now();
        let mut left = self.resync_budget;
        loop {
            let seq = self.line.seq;
            // a request sent again skips late replies to its lost predecessors
            let retried = left < self.resync_budget;
            let mut fault = match self.line.request(msg, retried) {
                Ok(reply) => return Ok((reply, start.elapsed())),
                Err(e) if e.is_link_fault() && left > 0 => e,
                Err(e) => return Err(e),
            };
            loop {
                left -= 1;
                match self.resync(seq, &fault) {
                    Ok(()) => break,
                    Err(e) if e.is_link_fault() && left > 0 => fault = e,
                    Err(e) => return Err(e),
                }
            }
        }
    }

    /// Flushes the link and opens a new session after `fault` lost request `seq`.
    fn resync(&mut self, seq: u32, fault: &HilError) -> Result<(), HilError> {
        let resync = self.line.flush_after(seq, fault)?;
        self.log.push(resync);
        let info = self.line.hello()?;
        if info != self.info {
            return Err(HilError::Mismatch(format!(
                "it reported {info:?} after a lost frame, {:?} before",
                self.info
            )));
        }
        Ok(())
    }

    /// Refuses a board that does not run exactly `weights` (by length and CRC).
    pub fn expect_weights(&self, weights: &[u8]) -> Result<(), HilError> {
        let (len, crc) = (weights.len() as u32, crc32(weights));
        let b = &self.info;
        if b.weights_len != len || b.weights_crc != crc {
            return Err(HilError::Mismatch(format!(
                "it carries {} bytes with CRC {:08x}, the host's file {} bytes with CRC {:08x}; \
                 rebuild the firmware with ITD3_WEIGHTS set to the host's file (and flash it)",
                b.weights_len, b.weights_crc, len, crc
            )));
        }
        Ok(())
    }

    /// The action for a binned observation, given the learned memory's state before this
    /// step (zeros at an episode's first, then the last action's; empty without a memory).
    pub fn act_observation(
        &mut self,
        obs: &[f32],
        memory: &[f32],
    ) -> Result<BoardAction, HilError> {
        let obs: ObsFloats = ObsFloats::from_slice(obs).map_err(|_| {
            HilError::Setup(format!(
                "an observation of {} floats is too long",
                obs.len()
            ))
        })?;
        let memory = memory_state(memory)?;
        self.action(&Message::Observation { obs, memory })
    }

    /// The action for a raw scan, the goal in the robot frame, the history of earlier steps
    /// and the learned memory's state (both of which the host keeps, as in
    /// [`Self::act_observation`]): the board bins the scan itself.
    pub fn act_scan(
        &mut self,
        scan: &itd3_core::LidarScan<'_>,
        goal_in_robot: [f32; 2],
        history: &itd3_core::History,
        memory: &[f32],
    ) -> Result<BoardAction, HilError> {
        let ranges = ScanRanges::from_slice(scan.ranges).map_err(|_| {
            HilError::Setup(format!(
                "a scan of {} returns is more than the protocol's {MAX_SCAN_BEAMS}",
                scan.ranges.len()
            ))
        })?;
        self.action(&Message::Scan {
            ranges,
            angle_min: scan.angle_min,
            angle_increment: scan.angle_increment,
            goal_in_robot,
            history: *history,
            memory: memory_state(memory)?,
        })
    }

    fn action(&mut self, msg: &Message) -> Result<BoardAction, HilError> {
        let (reply, round_trip) = self.request(msg)?;
        match reply {
            Message::Action {
                normalized,
                cycles,
                memory,
                ..
            } => Ok(BoardAction {
                normalized,
                memory,
                cycles,
                round_trip,
            }),
            other => Err(HilError::Protocol {
                sent: self.line.seq.wrapping_sub(1),
                got: format!("{other:?}"),
            }),
        }
    }
}

/// A learned memory's state as the protocol carries it.
fn memory_state(memory: &[f32]) -> Result<MemoryState, HilError> {
    MemoryState::from_slice(memory).map_err(|_| {
        HilError::Setup(format!(
            "a learned memory of {} features is wider than the protocol's {MAX_MEMORY_FLOATS}",
            memory.len()
        ))
    })
}

impl<L: Link> Line<L> {
    /// Sends one request and waits for its reply; error replies become [`HilError::Refused`].
    /// With `skip_stale`, frames numbered otherwise (late replies to lost requests) are
    /// skipped; without, they are a [`HilError::Protocol`] error.
    fn request(&mut self, msg: &Message, skip_stale: bool) -> Result<Message, HilError> {
        let seq = self.seq;
        self.seq = self.seq.wrapping_add(1);
        let n = encode_frame(seq, msg, &mut self.scratch, &mut self.frame)
            .map_err(|code| HilError::Setup(format!("cannot encode a request: {code}")))?;
        let deadline = Instant::now() + self.timeout;
        self.link.write_all(&self.frame[..n])?;
        self.link.flush()?;
        let (got, reply) = loop {
            let (got, reply) = self.receive(deadline)?;
            if got == seq || !skip_stale {
                break (got, reply);
            }
        };
        match reply {
            Message::Error { code, detail } => Err(HilError::Refused {
                seq: got,
                code,
                detail,
            }),
            reply if got == seq => Ok(reply),
            reply => Err(HilError::Protocol {
                sent: seq,
                got: format!("frame {got}: {reply:?}"),
            }),
        }
    }

    /// Says hello (a new session at the next sequence number) and returns the board's report.
    fn hello(&mut self) -> Result<BoardInfo, HilError> {
        let hello = Message::Hello {
            protocol: PROTOCOL_VERSION,
        };
        let sent = self.seq;
        match self.request(&hello, true)? {
            Message::Board(info) => Ok(info),
            other => Err(HilError::Protocol {
                sent,
                got: format!("{other:?}"),
            }),
        }
    }

    /// After `fault` lost request `seq`: ends whatever part of a frame either side holds and
    /// drains the link (until it has been quiet for [`DRAIN_QUIET`], or for at most the
    /// time-out). The record says whether the board answered with an error frame, i.e. held
    /// the start of a request.
    fn flush_after(&mut self, seq: u32, fault: &HilError) -> Result<Resync, HilError> {
        self.link.write_all(&[0])?;
        self.link.flush()?;
        let start = Instant::now();
        let mut held = false;
        while start.elapsed() < self.timeout {
            match self.receive(Instant::now() + DRAIN_QUIET) {
                Ok((_, Message::Error { .. })) => held = true,
                Ok(_) | Err(HilError::Damaged(_)) => {}
                Err(HilError::Timeout(_)) => break,
                Err(e) => return Err(e),
            }
        }
        // a reply cut short stays in the host's reader until a delimiter ends it
        let _ = self.reader.push(0);
        Ok(Resync {
            seq,
            cause: fault.to_string(),
            held_partial_frame: held,
        })
    }

    /// The next complete frame from the board, before `deadline`.
    fn receive(&mut self, deadline: Instant) -> Result<(u32, Message), HilError> {
        let mut buf = [0u8; 4096];
        loop {
            let mut used = 0;
            let mut found = None;
            for &b in &self.pending {
                used += 1;
                if let Some(frame) = self.reader.push(b) {
                    found = Some(frame);
                    break;
                }
            }
            self.pending.drain(..used);
            if let Some(frame) = found {
                return frame.map_err(|e| HilError::Damaged(e.code));
            }
            if self
                .interrupted
                .is_some_and(|flag| flag.load(Ordering::Relaxed))
            {
                return Err(HilError::Interrupted);
            }
            if Instant::now() >= deadline {
                return Err(HilError::Timeout(self.timeout));
            }
            match self.link.read(&mut buf) {
                Ok(0) => {
                    return Err(HilError::Io(std::io::Error::new(
                        ErrorKind::UnexpectedEof,
                        "the board closed the link",
                    )))
                }
                Ok(k) => self.pending.extend_from_slice(&buf[..k]),
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                    ) => {}
                Err(e) => return Err(e.into()),
            }
        }
    }
}

/// What the board gets each step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Input {
    /// The raw scan, goal and previous action: the board runs the observation pipeline too,
    /// as on a robot whose LiDAR is wired to the controller.
    Scan,
    /// The binned observation built on the host.
    Observation,
}

/// Median, 99th percentile and maximum of a set of measurements.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Spread {
    /// Median.
    pub median: f64,
    /// 99th percentile (nearest rank).
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

impl Spread {
    /// The spread of `values` (`None` if empty).
    pub fn of(values: &mut [f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        values.sort_by(f64::total_cmp);
        let rank =
            |q: f64| values[((q * values.len() as f64).ceil() as usize).clamp(1, values.len()) - 1];
        Some(Self {
            median: rank(0.5),
            p99: rank(0.99),
            max: values[values.len() - 1],
        })
    }
}

/// The outcome of a hardware-in-the-loop run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HilReport {
    /// The same figures `eval` reports.
    pub eval: EvalReport,
    /// Steps driven by the board.
    pub steps: usize,
    /// Steps whose action, or learned memory's next state, differed from the host runtime's
    /// in any bit.
    pub mismatches: usize,
    /// Features of the learned memory whose state the host kept and sent (0 without one).
    pub memory_features: usize,
    /// Round trip per step (µs).
    pub round_trip_us: Option<Spread>,
    /// Cycles per `act` on the board, if it counts them.
    pub act_cycles: Option<Spread>,
    /// Recoveries from lost or damaged frames, the session's opening included.
    pub resyncs: Vec<Resync>,
}

/// Drives `episodes` held-out episodes (evaluation seed `seed`, the episodes `eval` runs) of
/// `world` with every action from `board`, which must run exactly `weights`.
pub fn run_episodes<L: Link>(
    board: &mut Board<L>,
    weights: &[u8],
    world: &WorldConfig,
    episodes: usize,
    seed: u64,
    input: Input,
) -> Result<HilReport, HilError> {
    board.expect_weights(weights)?;
    let model = itd3_core::WeightFile::decode(weights)
        .map_err(|e| HilError::Setup(e.to_string()))?
        .header
        .model;
    if model.recurrent > MAX_MEMORY_FLOATS {
        return Err(HilError::Setup(format!(
            "the policy's learned memory has {} features; the wire protocol carries at most \
             {MAX_MEMORY_FLOATS}",
            model.recurrent
        )));
    }
    let mut env = NavWorld::new(world.clone()).map_err(|e| HilError::Setup(e.to_string()))?;
    if board.info().obs != *env.obs_spec() {
        return Err(HilError::Mismatch(format!(
            "its observation spec {:?} is not the world's {:?}",
            board.info().obs,
            env.obs_spec()
        )));
    }
    let mut host =
        RuntimePolicy::load(weights, env.obs_spec()).map_err(|e| HilError::Setup(e.to_string()))?;
    let (mut round_trips, mut cycles, mut mismatches) = (Vec::new(), Vec::new(), 0usize);
    let mut host_action = [0.0f32; 2];
    // the learned memory's state, kept here between requests (empty without a memory)
    let mut memory = vec![0.0f32; model.recurrent];
    let decide = |env: &NavWorld, obs: &[f32], action: &mut [f32], step: usize| {
        if step == 0 {
            memory.fill(0.0);
            host.reset();
        }
        let got = match input {
            Input::Observation => board.act_observation(obs, &memory)?,
            Input::Scan => {
                let goal = env.pose().to_robot_frame(env.goal());
                board.act_scan(&env.scan(), [goal.x, goal.y], env.history(), &memory)?
            }
        };
        if got.memory.len() != memory.len() {
            return Err(HilError::Protocol {
                sent: board.line.seq.wrapping_sub(1),
                got: format!(
                    "a memory state of {} features for a model of {}",
                    got.memory.len(),
                    memory.len()
                ),
            });
        }
        host.act(obs, &mut host_action);
        let same_state = got
            .memory
            .iter()
            .zip(host.memory_state())
            .all(|(a, b)| a.to_bits() == b.to_bits());
        if got.normalized.map(f32::to_bits) != host_action.map(f32::to_bits) || !same_state {
            mismatches += 1;
        }
        // the board's state, not the host's: what a robot with only the board would carry
        memory.copy_from_slice(&got.memory);
        round_trips.push(got.round_trip.as_secs_f64() * 1e6);
        cycles.extend(got.cycles.map(f64::from));
        action[..2].copy_from_slice(&got.normalized);
        Ok::<(), HilError>(())
    };
    let eval = try_evaluate(
        &mut env,
        episodes,
        EpisodeSet::Test(seed),
        decide,
        |_, _, _| {},
    )?;
    Ok(HilReport {
        eval,
        steps: round_trips.len(),
        mismatches,
        memory_features: model.recurrent,
        round_trip_us: Spread::of(&mut round_trips),
        act_cycles: Spread::of(&mut cycles),
        resyncs: board.resyncs().to_vec(),
    })
}

/// Opens a real board's serial port (8N1, no flow control) with the link's short read
/// time-out.
pub fn open_serial(port: &str, baud: u32) -> Result<Box<dyn serialport::SerialPort>, HilError> {
    serialport::new(port, baud)
        .timeout(POLL)
        .open()
        .map_err(|e| HilError::Port {
            port: port.to_string(),
            message: e.to_string(),
        })
}

#[cfg(test)]
mod tests;

//! The controller's side of the wire protocol (`itd3_core::wire`): a [`Server`] takes the bytes
//! a UART receives and hands back the reply frame to transmit. It owns every buffer (its size
//! is fixed by the type), never allocates, never panics and answers every frame, good or bad.
//!
//! ```
//! use itd3_embedded::itd3_core::{Arch, ModelSpec, ObsSpec, Preset};
//! use itd3_embedded::serve::{NoCycleCounter, Server};
//! use itd3_embedded::scratch_floats;
//!
//! const MODEL: ModelSpec = ModelSpec::new(Arch::Itd3, Preset::Compact, ObsSpec::DEFAULT.obs_dim());
//! /// A UART's blocking byte read and write, and the weight file in flash.
//! fn serve(weights: &'static [u8], rx: impl FnMut() -> u8, tx: impl FnMut(&[u8])) -> ! {
//!     let mut server = Server::<{ scratch_floats(&MODEL) }>::new(weights);
//!     server.serve_forever(&mut NoCycleCounter, rx, tx)
//! }
//! ```

use itd3_core::geometry::RobotFrameVector;
use itd3_core::weights::crc32;
use itd3_core::wire::{
    encode_frame, BoardInfo, ErrorCode, FrameError, FrameReader, MemoryState, Message, MAX_FRAME,
    MAX_REPLY_FRAME, MAX_REPLY_PAYLOAD, MAX_SCAN_BEAMS, PROTOCOL_VERSION,
};
use itd3_core::LidarScan;

use crate::{Error, Policy};

/// A free-running cycle counter (e.g. the Cortex-M DWT's `CYCCNT`).
pub trait CycleCounter {
    /// The current count (wrapping), or `None` if this controller has none.
    fn now(&mut self) -> Option<u32>;
}

/// For controllers without a cycle counter: replies carry no cycle counts.
pub struct NoCycleCounter;

impl CycleCounter for NoCycleCounter {
    fn now(&mut self) -> Option<u32> {
        None
    }
}

/// The Cortex-M DWT cycle counter (`CYCCNT`), where the core has one.
#[cfg(feature = "cortex-m")]
pub struct DwtCycleCounter {
    running: bool,
}

#[cfg(feature = "cortex-m")]
impl DwtCycleCounter {
    /// Starts the counter; if it does not count (a core without one, or an emulator that
    /// does not model it), [`CycleCounter::now`] returns `None`.
    pub fn start(dcb: &mut cortex_m::peripheral::DCB, dwt: &mut cortex_m::peripheral::DWT) -> Self {
        dcb.enable_trace();
        let running = cortex_m::peripheral::DWT::has_cycle_counter() && {
            dwt.enable_cycle_counter();
            let a = cortex_m::peripheral::DWT::cycle_count();
            cortex_m::asm::delay(100);
            cortex_m::peripheral::DWT::cycle_count() != a
        };
        Self { running }
    }
}

#[cfg(feature = "cortex-m")]
impl CycleCounter for DwtCycleCounter {
    fn now(&mut self) -> Option<u32> {
        self.running.then(cortex_m::peripheral::DWT::cycle_count)
    }
}

/// Serves `weights` forever on a Cortex-M controller: `receive` blocks until a byte arrives,
/// `transmit` sends bytes; replies carry DWT cycle counts where the core counts cycles. What
/// the `hil` firmwares run after setting up their UART.
#[cfg(feature = "cortex-m")]
pub fn serve_cortex_m<const N: usize>(
    weights: &[u8],
    receive: impl FnMut() -> u8,
    transmit: impl FnMut(&[u8]),
) -> ! {
    let mut server = Server::<N>::new(weights);
    match cortex_m::Peripherals::take() {
        Some(mut p) => {
            let mut clock = DwtCycleCounter::start(&mut p.DCB, &mut p.DWT);
            server.serve_forever(&mut clock, receive, transmit)
        }
        None => server.serve_forever(&mut NoCycleCounter, receive, transmit),
    }
}

/// The serving state: the policy (or why its weight file was refused), the frame being
/// received and the session's next sequence number. RAM: `size_of::<Server<N>>()`, about
/// 5.3 KB plus the policy's scratch; decoding a frame takes about 4.7 KB of stack more.
pub struct Server<'a, const N: usize> {
    policy: Result<Policy<'a, N>, Error>,
    info: Option<BoardInfo>,
    reader: FrameReader<MAX_FRAME>,
    /// Sequence number the next request must carry; `None` before the first hello.
    expected: Option<u32>,
    scratch: [u8; MAX_REPLY_PAYLOAD],
}

impl<'a, const N: usize> Server<'a, N> {
    /// Validates the weight file once; a refused file still gives a server, which answers
    /// every request with [`ErrorCode::NoPolicy`] (see [`Self::policy_error`]).
    pub fn new(weights: &'a [u8]) -> Self {
        let policy = Policy::new(weights);
        let info = match &policy {
            Ok(p) => Some(BoardInfo {
                protocol: PROTOCOL_VERSION,
                model: *p.model(),
                obs: *p.obs_spec(),
                encoding: p.encoding(),
                weights_len: weights.len() as u32,
                weights_crc: crc32(weights),
                max_scan_beams: MAX_SCAN_BEAMS as u32,
                cycle_counter: false,
            }),
            Err(_) => None,
        };
        Self {
            policy,
            info,
            reader: FrameReader::new(),
            expected: None,
            scratch: [0; MAX_REPLY_PAYLOAD],
        }
    }

    /// Why the weight file was refused, if it was.
    pub fn policy_error(&self) -> Option<&Error> {
        self.policy.as_ref().err()
    }

    /// What the board reports in answer to a hello (`None` if its weight file was refused).
    pub fn info(&self) -> Option<&BoardInfo> {
        self.info.as_ref()
    }

    /// Takes one received byte. When it ends a frame, writes the reply frame into `reply` and
    /// returns its length (transmit `reply[..n]`); otherwise returns 0.
    pub fn push<C: CycleCounter>(
        &mut self,
        byte: u8,
        clock: &mut C,
        reply: &mut [u8; MAX_REPLY_FRAME],
    ) -> usize {
        let (seq, answer) = match self.reader.push(byte) {
            None => return 0,
            Some(Ok((seq, msg))) => (seq, self.handle(seq, &msg, clock)),
            Some(Err(FrameError { code, seq })) => (
                seq,
                Message::Error {
                    code,
                    detail: if code == ErrorCode::Oversized {
                        MAX_FRAME as u32
                    } else {
                        0
                    },
                },
            ),
        };
        // Every reply fits MAX_REPLY_FRAME (tested); were one not to, nothing is sent and the
        // host times out.
        encode_frame(seq, &answer, &mut self.scratch, reply).unwrap_or(0)
    }

    /// Serves forever: `receive` blocks until a byte arrives, `transmit` sends bytes.
    pub fn serve_forever<C: CycleCounter>(
        &mut self,
        clock: &mut C,
        mut receive: impl FnMut() -> u8,
        mut transmit: impl FnMut(&[u8]),
    ) -> ! {
        let mut reply = [0u8; MAX_REPLY_FRAME];
        loop {
            let n = self.push(receive(), clock, &mut reply);
            if let Some(frame) = reply.get(..n) {
                transmit(frame);
            }
        }
    }

    /// The answer to one well-formed request.
    pub fn handle<C: CycleCounter>(&mut self, seq: u32, msg: &Message, clock: &mut C) -> Message {
        let error = |code, detail| Message::Error { code, detail };
        if let Message::Hello { protocol } = msg {
            if *protocol != PROTOCOL_VERSION {
                return error(ErrorCode::WrongProtocol, PROTOCOL_VERSION as u32);
            }
            let Some(mut info) = self.info else {
                return error(ErrorCode::NoPolicy, 0);
            };
            self.expected = Some(seq.wrapping_add(1));
            info.cycle_counter = clock.now().is_some();
            return Message::Board(info);
        }
        let (Message::Observation { memory, .. } | Message::Scan { memory, .. }) = msg else {
            return error(ErrorCode::Unexpected, 0);
        };
        let Some(expected) = self.expected else {
            return error(ErrorCode::NoSession, 0);
        };
        if seq != expected {
            return error(ErrorCode::OutOfOrder, expected);
        }
        self.expected = Some(seq.wrapping_add(1));
        let Ok(policy) = self.policy.as_mut() else {
            return error(ErrorCode::NoPolicy, 0);
        };
        // the host keeps the memory's state: the request's state in, the next one out
        if !policy.set_memory_state(memory) {
            return error(ErrorCode::WrongMemory, policy.model().recurrent as u32);
        }
        let start = clock.now();
        let action = match msg {
            Message::Observation { obs, .. } => {
                let n = policy.model().obs_dim;
                if obs.len() != n {
                    return error(ErrorCode::WrongLength, n as u32);
                }
                policy.act(obs)
            }
            Message::Scan {
                ranges,
                angle_min,
                angle_increment,
                goal_in_robot,
                history,
                ..
            } => {
                let scan = LidarScan {
                    ranges,
                    angle_min: *angle_min,
                    angle_increment: *angle_increment,
                };
                let goal = RobotFrameVector::new(goal_in_robot[0], goal_in_robot[1]);
                policy.act_from_sensors(&scan, goal, history)
            }
            _ => return error(ErrorCode::Unexpected, 0),
        };
        let cycles = match (start, clock.now()) {
            (Some(a), Some(b)) => Some(b.wrapping_sub(a)),
            _ => None,
        };
        // set_memory_state took the state, so it fits the protocol's bound
        let memory = MemoryState::from_slice(policy.memory_state()).unwrap_or_default();
        Message::Action {
            normalized: action.normalized,
            velocity: [action.velocity.linear, action.velocity.angular],
            cycles,
            memory,
        }
    }
}

#[cfg(test)]
mod tests;

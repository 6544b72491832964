//! The wire protocol between a host and a controller running the policy (hardware in the loop;
//! design notes in `docs/hil.md`).
//!
//! Every frame on the line is
//!
//! ```text
//! COBS( postcard(seq: u32, message: Message) ‖ CRC-32 (IEEE) of those bytes, u32 LE ) ‖ 0x00
//! ```
//!
//! so `0x00` only ever ends a frame, and a receiver that joins mid-stream or sees a corrupted
//! frame resynchronises at the next `0x00`. The message kind is postcard's enum tag.
//!
//! A session: the host sends [`Message::Hello`]; the controller answers [`Message::Board`] with
//! its specs and the CRC of the weight file it carries, so the host can refuse a board that
//! runs other weights before it drives anything. Then every [`Message::Observation`] or
//! [`Message::Scan`] is answered by one [`Message::Action`] with the same sequence number, and
//! sequence numbers go up by one per request. The host keeps all of an episode's state (the
//! observation history, a learned memory's state) and sends it with each request; the
//! controller returns the memory's next state with the action, so a request sent twice is
//! answered twice the same way. Anything else gets a [`Message::Error`]: a
//! malformed, truncated, oversized or out-of-order frame never goes unanswered and never
//! stops the controller.

mod cobs;

pub use cobs::{decode_in_place as cobs_decode_in_place, encode as cobs_encode, max_encoded_len};

use heapless::Vec;
use serde::{Deserialize, Serialize};

use crate::weights::crc32;
use crate::{Encoding, History, ModelSpec, ObsSpec};

/// Version of this protocol, exchanged in [`Message::Hello`] and [`BoardInfo`]: 4 since
/// requests and actions carry a learned memory's state, 3 since the model spec in
/// [`BoardInfo`] carries that memory's width (`ModelSpec::recurrent`), 2 since
/// [`Message::Scan`] carries the history.
pub const PROTOCOL_VERSION: u16 = 4;
/// Most raw LiDAR returns one [`Message::Scan`] carries (e.g. a 0.5° LiDAR: 720; 1024 leaves
/// room for 0.36° ones).
pub const MAX_SCAN_BEAMS: usize = 1024;
/// Most floats one [`Message::Observation`] carries.
pub const MAX_OBS_FLOATS: usize = 256;
/// Widest learned memory (`ModelSpec::recurrent`) whose state a request and an action carry;
/// a wider model cannot be served.
pub const MAX_MEMORY_FLOATS: usize = 128;
/// Sequence number of an error reply to a frame whose own number could not be read.
pub const NO_SEQ: u32 = u32::MAX;
/// Bytes of the CRC at the end of a decoded frame.
pub const CRC_LEN: usize = 4;
/// Longest decoded frame (postcard bytes + CRC) of any message: a full [`Message::Scan`].
pub const MAX_PAYLOAD: usize =
    5 + 1 + 3 + 4 * MAX_SCAN_BEAMS + 4 * 9 + 1 + 2 + 4 * MAX_MEMORY_FLOATS + CRC_LEN + 16;
/// Longest encoded frame on the line, delimiter included.
pub const MAX_FRAME: usize = max_encoded_len(MAX_PAYLOAD) + 1;
/// Longest decoded frame of a controller's reply: a [`Message::Action`] with a full memory
/// state (sequence number, tag, action, velocity, cycles, state, CRC; [`Message::Board`] is
/// shorter).
pub const MAX_REPLY_PAYLOAD: usize = 5 + 1 + 8 + 8 + 5 + 2 + 4 * MAX_MEMORY_FLOATS + CRC_LEN + 16;
/// Longest encoded reply frame, delimiter included.
pub const MAX_REPLY_FRAME: usize = max_encoded_len(MAX_REPLY_PAYLOAD) + 1;

/// The floats of a [`Message::Observation`].
pub type ObsFloats = Vec<f32, MAX_OBS_FLOATS>;
/// The returns of a [`Message::Scan`].
pub type ScanRanges = Vec<f32, MAX_SCAN_BEAMS>;
/// A learned memory's state, as requests and actions carry it (empty for a model without one).
pub type MemoryState = Vec<f32, MAX_MEMORY_FLOATS>;

/// One message; the host sends the first three, the controller the last three.
// A fixed-size value (4 KB, the scan's returns inline): without an allocator there is nothing
// to box into, and a controller decodes one message at a time.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// Host → controller: start a session; answered by [`Message::Board`].
    Hello {
        /// The host's [`PROTOCOL_VERSION`].
        protocol: u16,
    },
    /// Host → controller: an observation built by `ObsSpec::observe` (the binned floats).
    Observation {
        /// Exactly the model's `obs_dim` floats.
        obs: ObsFloats,
        /// The learned memory's state before this step: zeros at an episode's first step,
        /// then the state the last [`Message::Action`] returned; exactly
        /// `ModelSpec::recurrent` floats (none without a memory).
        memory: MemoryState,
    },
    /// Host → controller: a raw LiDAR scan plus the goal and the history of earlier steps;
    /// the controller bins it itself (`Policy::act_from_sensors`), as on a robot whose LiDAR
    /// is wired to the controller.
    Scan {
        /// Raw ranges (m), any count up to [`MAX_SCAN_BEAMS`], any values (REP 117).
        ranges: ScanRanges,
        /// Bearing of `ranges[0]` (rad, counter-clockwise, 0 straight ahead).
        angle_min: f32,
        /// Bearing step between returns (rad).
        angle_increment: f32,
        /// The goal in the robot frame (m; +x forward, +y left).
        goal_in_robot: [f32; 2],
        /// The previous action and the traces (`itd3_core::obs::History`), which the host
        /// keeps, so the controller holds no state between requests.
        history: History,
        /// The learned memory's state before this step, as in [`Message::Observation`].
        memory: MemoryState,
    },
    /// Controller → host: the answer to [`Message::Hello`].
    Board(BoardInfo),
    /// Controller → host: the answer to an observation or a scan.
    Action {
        /// The policy's normalised action (linear, angular) in `[-1, 1]`.
        normalized: [f32; 2],
        /// The velocity command it scales to: linear (m/s), angular (rad/s).
        velocity: [f32; 2],
        /// CPU cycles the controller spent in `act`, where it has a cycle counter.
        cycles: Option<u32>,
        /// The learned memory's state after this step, for the host to send with the next
        /// request of the episode (empty without a memory).
        memory: MemoryState,
    },
    /// Either way: the frame with this sequence number (or [`NO_SEQ`]) was refused.
    Error {
        /// Why.
        code: ErrorCode,
        /// A number that goes with the code (see [`ErrorCode`]); 0 otherwise.
        detail: u32,
    },
}

/// What a controller tells about itself in answer to [`Message::Hello`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoardInfo {
    /// The controller's [`PROTOCOL_VERSION`].
    pub protocol: u16,
    /// The model of the weight file it runs.
    pub model: ModelSpec,
    /// The observation spec of that file.
    pub obs: ObsSpec,
    /// Its encoding.
    pub encoding: Encoding,
    /// Length of the whole weight file (bytes).
    pub weights_len: u32,
    /// CRC-32 (IEEE) of the whole weight file, as `crc32` of the file's bytes on the host.
    pub weights_crc: u32,
    /// Most returns a [`Message::Scan`] may carry.
    pub max_scan_beams: u32,
    /// Whether [`Message::Action`] carries cycle counts.
    pub cycle_counter: bool,
}

/// Why a frame was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum ErrorCode {
    /// The bytes between two delimiters are not a COBS encoding.
    BadFraming,
    /// The frame is shorter than a sequence number, a message tag and a CRC.
    Truncated,
    /// The frame is longer than [`MAX_FRAME`] (or the receiver's buffer); `detail` is the limit.
    Oversized,
    /// The CRC does not match the frame's bytes.
    BadCrc,
    /// The CRC matches but the bytes are not a message of this protocol.
    Malformed,
    /// The sequence number is not the one expected; `detail` is the expected one.
    OutOfOrder,
    /// An observation or scan before any [`Message::Hello`].
    NoSession,
    /// A message the receiver never takes (e.g. an action sent to the controller).
    Unexpected,
    /// The observation does not have the model's length; `detail` is that length.
    WrongLength,
    /// The host speaks another protocol version; `detail` is the controller's.
    WrongProtocol,
    /// The controller's weight file was refused at start-up; it cannot act.
    NoPolicy,
    /// The memory state does not have the model's width, or is not finite; `detail` is the
    /// width.
    WrongMemory,
}

impl ErrorCode {
    /// A sentence for logs.
    pub fn describe(self) -> &'static str {
        match self {
            ErrorCode::BadFraming => "not a COBS frame",
            ErrorCode::Truncated => "frame too short",
            ErrorCode::Oversized => "frame too long",
            ErrorCode::BadCrc => "CRC mismatch",
            ErrorCode::Malformed => "not a message of this protocol",
            ErrorCode::OutOfOrder => "sequence number out of order",
            ErrorCode::NoSession => "no hello before the first request",
            ErrorCode::Unexpected => "a message this side never takes",
            ErrorCode::WrongLength => "observation of the wrong length",
            ErrorCode::WrongProtocol => "another protocol version",
            ErrorCode::NoPolicy => "the controller's weight file was refused at start-up",
            ErrorCode::WrongMemory => "memory state of the wrong width, or not finite",
        }
    }
}

impl core::fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.describe())
    }
}

/// A frame that could not be read: why, and its sequence number if that much was readable.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameError {
    /// Why.
    pub code: ErrorCode,
    /// The frame's sequence number, or [`NO_SEQ`].
    pub seq: u32,
}

/// Encodes one frame, delimiter included, into `out`, using `scratch` for the postcard bytes;
/// returns the frame's length, or [`ErrorCode::Oversized`] if either buffer is too short.
pub fn encode_frame(
    seq: u32,
    msg: &Message,
    scratch: &mut [u8],
    out: &mut [u8],
) -> Result<usize, ErrorCode> {
    let n = match postcard::to_slice(&(seq, msg), scratch) {
        Ok(used) => used.len(),
        Err(_) => return Err(ErrorCode::Oversized),
    };
    let crc = crc32(scratch.get(..n).ok_or(ErrorCode::Oversized)?);
    scratch
        .get_mut(n..n + CRC_LEN)
        .ok_or(ErrorCode::Oversized)?
        .copy_from_slice(&crc.to_le_bytes());
    let payload = scratch.get(..n + CRC_LEN).ok_or(ErrorCode::Oversized)?;
    let len = cobs_encode(payload, out).ok_or(ErrorCode::Oversized)?;
    *out.get_mut(len).ok_or(ErrorCode::Oversized)? = 0;
    Ok(len + 1)
}

/// [`encode_frame`] into a new vector, for hosts and tests.
#[cfg(any(feature = "alloc", test))]
pub fn frame_to_vec(seq: u32, msg: &Message) -> Result<alloc::vec::Vec<u8>, ErrorCode> {
    let mut scratch = alloc::vec![0u8; MAX_PAYLOAD];
    let mut out = alloc::vec![0u8; MAX_FRAME];
    let n = encode_frame(seq, msg, &mut scratch, &mut out)?;
    out.truncate(n);
    Ok(out)
}

/// Decodes one COBS-decoded frame (postcard bytes + CRC) into its sequence number and message.
pub fn decode_payload(payload: &[u8]) -> Result<(u32, Message), FrameError> {
    let no_seq = |code| FrameError { code, seq: NO_SEQ };
    if payload.len() < 2 + CRC_LEN {
        return Err(no_seq(ErrorCode::Truncated));
    }
    let (body, crc) = payload.split_at(payload.len() - CRC_LEN);
    let stored = match crc {
        [a, b, c, d] => u32::from_le_bytes([*a, *b, *c, *d]),
        _ => return Err(no_seq(ErrorCode::Truncated)),
    };
    if crc32(body) != stored {
        return Err(no_seq(ErrorCode::BadCrc));
    }
    match postcard::take_from_bytes::<(u32, Message)>(body) {
        Ok((frame, [])) => Ok(frame),
        _ => {
            // Still report the sequence number when the frame starts with one.
            let seq = postcard::take_from_bytes::<u32>(body).map_or(NO_SEQ, |(s, _)| s);
            Err(FrameError {
                code: ErrorCode::Malformed,
                seq,
            })
        }
    }
}

/// Collects bytes from the line into frames: feed it every received byte with
/// [`FrameReader::push`]. `N` is the longest encoded frame it accepts (without the delimiter).
pub struct FrameReader<const N: usize> {
    buf: [u8; N],
    len: usize,
    overflow: bool,
}

impl<const N: usize> Default for FrameReader<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> FrameReader<N> {
    /// An empty reader.
    pub const fn new() -> Self {
        Self {
            buf: [0; N],
            len: 0,
            overflow: false,
        }
    }

    /// Takes one byte; at a delimiter that ends a non-empty frame, returns the frame or why it
    /// was refused. Empty frames (two delimiters in a row) are skipped: a sender may send a
    /// lone `0x00` to flush a receiver's half-read frame.
    pub fn push(&mut self, byte: u8) -> Option<Result<(u32, Message), FrameError>> {
        if byte != 0 {
            match self.buf.get_mut(self.len) {
                Some(slot) => {
                    *slot = byte;
                    self.len += 1;
                }
                None => self.overflow = true,
            }
            return None;
        }
        let (len, overflow) = (self.len, self.overflow);
        self.len = 0;
        self.overflow = false;
        if overflow {
            return Some(Err(FrameError {
                code: ErrorCode::Oversized,
                seq: NO_SEQ,
            }));
        }
        if len == 0 {
            return None;
        }
        let frame = self.buf.get_mut(..len)?;
        Some(match cobs_decode_in_place(frame) {
            Some(n) => decode_payload(frame.get(..n).unwrap_or(&[])),
            None => Err(FrameError {
                code: ErrorCode::BadFraming,
                seq: NO_SEQ,
            }),
        })
    }
}

#[cfg(test)]
mod tests;

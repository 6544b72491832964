use super::*;
use crate::{ActionBounds, Arch, Preset};
use alloc::vec;
use alloc::vec::Vec;
use proptest::prelude::*;

fn frame(seq: u32, msg: &Message) -> Vec<u8> {
    frame_to_vec(seq, msg).unwrap()
}

fn read_all(bytes: &[u8]) -> Vec<Result<(u32, Message), FrameError>> {
    let mut reader = FrameReader::<MAX_FRAME>::new();
    bytes.iter().filter_map(|&b| reader.push(b)).collect()
}

/// An observation spec with the memory, the longest a board reports.
fn traced() -> ObsSpec {
    ObsSpec {
        memory: crate::obs::Memory::TRACES,
        ..ObsSpec::DEFAULT
    }
}

fn board() -> BoardInfo {
    let obs = traced();
    BoardInfo {
        protocol: PROTOCOL_VERSION,
        model: ModelSpec::new(Arch::Itd3, Preset::Compact, obs.obs_dim()),
        obs,
        encoding: Encoding::Int8,
        weights_len: 27_500,
        weights_crc: 0xDEAD_BEEF,
        max_scan_beams: MAX_SCAN_BEAMS as u32,
        cycle_counter: true,
    }
}

fn full_scan() -> Message {
    Message::Scan {
        ranges: (0..MAX_SCAN_BEAMS).map(|i| i as f32 * 0.01).collect(),
        angle_min: -3.1,
        angle_increment: 0.006,
        goal_in_robot: [f32::NAN, -2.0],
        history: {
            let mut h = History::NEW;
            h.record(&traced(), nalgebra::Vector2::new(3.0, 4.0), [1.0, -1.0]);
            h
        },
        memory: full_memory(),
    }
}

/// A learned memory's state as wide as the protocol carries.
fn full_memory() -> MemoryState {
    (0..MAX_MEMORY_FLOATS)
        .map(|i| -0.5 + i as f32 / 97.0)
        .collect()
}

fn full_action() -> Message {
    Message::Action {
        normalized: [0.5, -0.25],
        velocity: [0.4, -0.5],
        cycles: Some(u32::MAX),
        memory: full_memory(),
    }
}

fn examples() -> Vec<Message> {
    vec![
        Message::Hello {
            protocol: PROTOCOL_VERSION,
        },
        Message::Observation {
            obs: (0..29).map(|i| i as f32 / 29.0).collect(),
            memory: (0..32).map(|i| i as f32 / 32.0).collect(),
        },
        full_scan(),
        Message::Board(board()),
        Message::Action {
            normalized: [0.5, -0.25],
            velocity: [0.4, -0.5],
            cycles: Some(123_456),
            memory: MemoryState::new(),
        },
        full_action(),
        Message::Error {
            code: ErrorCode::OutOfOrder,
            detail: 7,
        },
    ]
}

#[test]
fn every_message_round_trips_and_fits_its_bound() {
    for (k, msg) in examples().into_iter().enumerate() {
        let seq = [0, 1, 300, u32::MAX - 1, 9, 10, 11][k];
        let bytes = frame(seq, &msg);
        assert_eq!(bytes.last(), Some(&0));
        assert!(!bytes[..bytes.len() - 1].contains(&0));
        let got = read_all(&bytes);
        // NaN != NaN: compare the re-encoded bytes instead of the values.
        let (s, back) = got[0].clone().unwrap();
        assert_eq!(s, seq);
        assert_eq!(frame(s, &back), bytes);
        if matches!(
            msg,
            Message::Board(_) | Message::Action { .. } | Message::Error { .. }
        ) {
            assert!(bytes.len() <= MAX_REPLY_FRAME, "{msg:?}: {}", bytes.len());
        }
    }
}

#[test]
fn a_full_scan_is_the_longest_frame() {
    let n = frame(u32::MAX - 1, &full_scan()).len();
    assert!(n <= MAX_FRAME, "{n} > {MAX_FRAME}");
    assert!(MAX_FRAME - n < 64, "the bound is loose: {n} of {MAX_FRAME}");
}

#[test]
fn an_action_with_a_full_memory_is_the_longest_reply() {
    let n = frame(u32::MAX - 1, &full_action()).len();
    assert!(n <= MAX_REPLY_FRAME, "{n} > {MAX_REPLY_FRAME}");
    assert!(
        MAX_REPLY_FRAME - n < 64,
        "the bound is loose: {n} of {MAX_REPLY_FRAME}"
    );
    let board = frame(u32::MAX - 1, &Message::Board(board())).len();
    assert!(board < n, "the board's report ({board} bytes) is longer");
}

#[test]
fn frames_are_separated_and_empty_ones_skipped() {
    let mut bytes = vec![0, 0];
    for (k, m) in examples().iter().enumerate() {
        bytes.extend(frame(k as u32, m));
        bytes.push(0);
    }
    let got = read_all(&bytes);
    assert_eq!(got.len(), examples().len());
    for (k, r) in got.iter().enumerate() {
        assert_eq!(r.as_ref().unwrap().0, k as u32);
    }
}

#[test]
fn a_corrupted_byte_is_a_crc_error_and_the_next_frame_still_reads() {
    let good = frame(4, &examples()[1]);
    // the same frame with one bit of its message flipped after the CRC was computed
    let mut payload = good[..good.len() - 1].to_vec();
    let n = cobs_decode_in_place(&mut payload).unwrap();
    payload.truncate(n);
    payload[3] ^= 0x10;
    let mut bad = vec![0u8; MAX_FRAME];
    let m = cobs_encode(&payload, &mut bad).unwrap();
    bad.truncate(m);
    bad.push(0);
    let got = read_all(&[bad, good].concat());
    assert_eq!(
        got[0],
        Err(FrameError {
            code: ErrorCode::BadCrc,
            seq: NO_SEQ
        })
    );
    assert_eq!(got[1].as_ref().unwrap().0, 4);
}

#[test]
fn a_frame_cut_short_is_truncated() {
    let mut reader = FrameReader::<MAX_FRAME>::new();
    for b in [0x02u8, 0x05, 0x00] {
        if let Some(r) = reader.push(b) {
            assert_eq!(r.unwrap_err().code, ErrorCode::Truncated);
            return;
        }
    }
    panic!("no frame");
}

#[test]
fn an_oversized_frame_is_refused_and_the_reader_recovers() {
    let mut reader = FrameReader::<64>::new();
    let mut results = Vec::new();
    for b in core::iter::repeat_n(7u8, 200)
        .chain([0])
        .chain(frame(1, &examples()[0]))
    {
        results.extend(reader.push(b));
    }
    assert_eq!(results[0].as_ref().unwrap_err().code, ErrorCode::Oversized);
    assert_eq!(results[1].as_ref().unwrap().0, 1);
}

#[test]
fn bad_cobs_is_a_framing_error() {
    // Code byte 9 promises 8 data bytes; only 2 follow.
    assert_eq!(
        read_all(&[9, 1, 2, 0])[0].as_ref().unwrap_err().code,
        ErrorCode::BadFraming
    );
}

/// A frame with a valid CRC around `body`.
fn framed(body: &[u8]) -> Vec<u8> {
    let mut payload = body.to_vec();
    payload.extend(crc32(body).to_le_bytes());
    let mut out = vec![0u8; max_encoded_len(payload.len()) + 1];
    let n = cobs_encode(&payload, &mut out).unwrap();
    out.truncate(n);
    out.push(0);
    out
}

#[test]
fn valid_crc_around_junk_is_malformed_with_its_sequence_number() {
    // seq 5, then a message tag that does not exist
    let got = read_all(&framed(&[5, 42, 1, 2, 3]));
    assert_eq!(
        got[0],
        Err(FrameError {
            code: ErrorCode::Malformed,
            seq: 5
        })
    );
    // a message followed by trailing bytes
    let mut body = postcard::to_allocvec(&(6u32, &examples()[0])).unwrap();
    body.push(0x11);
    assert_eq!(
        read_all(&framed(&body))[0],
        Err(FrameError {
            code: ErrorCode::Malformed,
            seq: 6
        })
    );
    // a scan one return longer than the limit
    let mut long = postcard::to_allocvec(&(7u32, &full_scan())).unwrap();
    // the length varint of `ranges` follows seq (1 byte) and the tag (1 byte): 1024 = [0x80, 0x08]
    assert_eq!(&long[2..4], &[0x80, 0x08]);
    long[2] = 0x81;
    long.splice(4..4, [0u8; 4]);
    assert_eq!(
        read_all(&framed(&long))[0].as_ref().unwrap_err().code,
        ErrorCode::Malformed
    );
}

#[test]
fn encoding_into_short_buffers_is_refused() {
    let mut scratch = [0u8; 16];
    let mut out = [0u8; 4096];
    assert_eq!(
        encode_frame(0, &full_scan(), &mut scratch, &mut out),
        Err(ErrorCode::Oversized)
    );
    let mut scratch = vec![0u8; MAX_PAYLOAD];
    let mut out = [0u8; 8];
    assert_eq!(
        encode_frame(0, &full_scan(), &mut scratch, &mut out),
        Err(ErrorCode::Oversized)
    );
}

#[test]
fn every_error_code_has_a_description() {
    let _ = ActionBounds::PAPER;
    for c in [
        ErrorCode::BadFraming,
        ErrorCode::Truncated,
        ErrorCode::Oversized,
        ErrorCode::BadCrc,
        ErrorCode::Malformed,
        ErrorCode::OutOfOrder,
        ErrorCode::NoSession,
        ErrorCode::Unexpected,
        ErrorCode::WrongLength,
        ErrorCode::WrongProtocol,
        ErrorCode::NoPolicy,
        ErrorCode::WrongMemory,
    ] {
        assert!(!c.describe().is_empty());
    }
}

proptest! {
    #[test]
    fn arbitrary_bytes_never_panic_the_reader(data in proptest::collection::vec(any::<u8>(), 0..3000)) {
        let mut reader = FrameReader::<512>::new();
        for b in data {
            let _ = reader.push(b);
        }
    }

    #[test]
    fn observations_round_trip(values in proptest::collection::vec(-1e6f32..1e6, 0..MAX_OBS_FLOATS), seq in any::<u32>()) {
        let msg = Message::Observation { obs: values.iter().copied().collect(), memory: MemoryState::new() };
        let got = read_all(&frame(seq, &msg));
        prop_assert_eq!(got, vec![Ok((seq, msg))]);
    }
}

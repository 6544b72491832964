use super::*;
use itd3_core::wire::{
    cobs_decode_in_place, cobs_encode, decode_payload, frame_to_vec, max_encoded_len, MemoryState,
    ObsFloats, ScanRanges, NO_SEQ,
};
use itd3_core::{Arch, History, ModelSpec, ObsSpec, Preset};

use crate::scratch_floats;

static F32: &[u8] = crate::include_weights!("../../../weights/itd3-compact-f32.itd3");
const MODEL: ModelSpec = ModelSpec::new(Arch::Itd3, Preset::Compact, ObsSpec::DEFAULT.obs_dim());
type TestServer = Server<'static, { scratch_floats(&MODEL) }>;
type TestPolicy = Policy<'static, { scratch_floats(&MODEL) }>;

/// Counts up by 100 per read, wrapping.
struct Ticks(u32);

impl CycleCounter for Ticks {
    fn now(&mut self) -> Option<u32> {
        self.0 = self.0.wrapping_add(100);
        Some(self.0)
    }
}

fn decode_reply(frame: &[u8]) -> (u32, Message) {
    assert_eq!(frame.last(), Some(&0));
    let mut f = frame[..frame.len() - 1].to_vec();
    let m = cobs_decode_in_place(&mut f).unwrap();
    decode_payload(&f[..m]).unwrap()
}

fn send_bytes_with(
    server: &mut TestServer,
    bytes: &[u8],
    clock: &mut impl CycleCounter,
) -> Vec<(u32, Message)> {
    let mut reply = [0u8; MAX_REPLY_FRAME];
    let mut replies = Vec::new();
    for &b in bytes {
        let n = server.push(b, clock, &mut reply);
        if n > 0 {
            replies.push(decode_reply(&reply[..n]));
        }
    }
    replies
}

fn send_bytes(server: &mut TestServer, bytes: &[u8]) -> Vec<(u32, Message)> {
    send_bytes_with(server, bytes, &mut Ticks(u32::MAX - 10))
}

fn frame(seq: u32, msg: &Message) -> Vec<u8> {
    frame_to_vec(seq, msg).unwrap()
}

fn send(server: &mut TestServer, seq: u32, msg: &Message) -> (u32, Message) {
    let mut replies = send_bytes(server, &frame(seq, msg));
    assert_eq!(replies.len(), 1);
    replies.remove(0)
}

fn hello() -> Message {
    Message::Hello {
        protocol: PROTOCOL_VERSION,
    }
}

fn obs(k: usize) -> ObsFloats {
    (0..MODEL.obs_dim)
        .map(|i| ((i * 7 + k * 3) % 11) as f32 / 11.0)
        .collect()
}

/// An observation request for a model without a learned memory.
fn observation(obs: ObsFloats) -> Message {
    Message::Observation {
        obs,
        memory: MemoryState::new(),
    }
}

fn error(code: ErrorCode, detail: u32) -> Message {
    Message::Error { code, detail }
}

#[test]
fn hello_reports_the_weight_file_and_specs() {
    let mut s = TestServer::new(F32);
    let (seq, reply) = send(&mut s, 41, &hello());
    assert_eq!(seq, 41);
    let Message::Board(info) = reply else {
        panic!("{reply:?}")
    };
    assert_eq!(info.weights_crc, crc32(F32));
    assert_eq!(info.weights_len as usize, F32.len());
    assert_eq!(info.model, MODEL);
    assert_eq!(info.obs, ObsSpec::DEFAULT);
    assert_eq!(info.encoding, itd3_core::Encoding::F32);
    assert!(info.cycle_counter);
}

#[test]
fn observations_and_scans_give_the_runtimes_actions_bit_for_bit() {
    let mut s = TestServer::new(F32);
    let mut reference = TestPolicy::new(F32).unwrap();
    send(&mut s, 0, &hello());
    for k in 0..20u32 {
        let o = obs(k as usize);
        let (seq, reply) = send(&mut s, 2 * k + 1, &observation(o.clone()));
        assert_eq!(seq, 2 * k + 1);
        let want = reference.act(&o);
        let Message::Action {
            normalized,
            velocity,
            cycles,
            memory,
        } = reply
        else {
            panic!("{reply:?}")
        };
        assert_eq!(
            normalized.map(f32::to_bits),
            want.normalized.map(f32::to_bits)
        );
        assert_eq!(velocity, [want.velocity.linear, want.velocity.angular]);
        assert_eq!(cycles, Some(100), "the count wraps around u32::MAX");
        assert!(memory.is_empty(), "no learned memory, no state");

        // a 360-return scan starting behind the robot, binned by the controller
        let ranges: ScanRanges = (0..360)
            .map(|i| 0.3 + ((i * 13 + k as usize) % 97) as f32 * 0.05)
            .collect();
        let (goal, prev) = (
            [3.0, -1.0 + k as f32 * 0.1],
            History::with_prev_action([0.2, -0.4]),
        );
        let scan = LidarScan {
            ranges: &ranges,
            angle_min: -core::f32::consts::PI,
            angle_increment: core::f32::consts::TAU / 360.0,
        };
        let want =
            reference.act_from_sensors(&scan, RobotFrameVector::new(goal[0], goal[1]), &prev);
        let msg = Message::Scan {
            ranges: ranges.clone(),
            angle_min: scan.angle_min,
            angle_increment: scan.angle_increment,
            goal_in_robot: goal,
            history: prev,
            memory: MemoryState::new(),
        };
        let (_, reply) = send(&mut s, 2 * k + 2, &msg);
        let Message::Action { normalized, .. } = reply else {
            panic!("{reply:?}")
        };
        assert_eq!(
            normalized.map(f32::to_bits),
            want.normalized.map(f32::to_bits)
        );
    }
}

#[test]
fn requests_out_of_session_or_order_get_error_frames() {
    let mut s = TestServer::new(F32);
    let o = observation(obs(0));
    assert_eq!(send(&mut s, 0, &o), (0, error(ErrorCode::NoSession, 0)));
    assert_eq!(
        send(&mut s, 5, &Message::Hello { protocol: 99 }),
        (5, error(ErrorCode::WrongProtocol, PROTOCOL_VERSION as u32))
    );
    send(&mut s, 10, &hello());
    assert_eq!(send(&mut s, 12, &o), (12, error(ErrorCode::OutOfOrder, 11)));
    assert_eq!(send(&mut s, 10, &o), (10, error(ErrorCode::OutOfOrder, 11)));
    assert!(matches!(send(&mut s, 11, &o).1, Message::Action { .. }));
    // a hello restarts the session at any number, wrapping included
    send(&mut s, u32::MAX - 1, &hello());
    assert!(matches!(
        send(&mut s, u32::MAX, &o).1,
        Message::Action { .. }
    ));
    assert!(matches!(send(&mut s, 0, &o).1, Message::Action { .. }));
}

#[test]
fn wrong_lengths_and_replies_sent_to_the_board_are_refused() {
    let mut s = TestServer::new(F32);
    send(&mut s, 0, &hello());
    let short = observation(obs(0).into_iter().take(28).collect());
    assert_eq!(
        send(&mut s, 1, &short),
        (1, error(ErrorCode::WrongLength, 29))
    );
    let action = Message::Action {
        normalized: [0.0; 2],
        velocity: [0.0; 2],
        cycles: None,
        memory: MemoryState::new(),
    };
    assert_eq!(
        send(&mut s, 2, &action),
        (2, error(ErrorCode::Unexpected, 0))
    );
    assert_eq!(
        send(&mut s, 3, &error(ErrorCode::BadCrc, 0)),
        (3, error(ErrorCode::Unexpected, 0))
    );
    // the wrong-length request was in order, so the numbering went on past it
    let o = observation(obs(1));
    assert!(matches!(send(&mut s, 2, &o).1, Message::Action { .. }));
}

/// ITD3 compact with a learned memory of 6 features (synthetic weights).
const MEMORY: ModelSpec = ModelSpec {
    recurrent: 6,
    ..MODEL
};

/// The board holds no state between requests: each carries the memory's state and each
/// action returns the next one, the runtime's own step by step; a request sent twice is
/// answered the same; a state of the wrong width or not finite is refused.
#[test]
fn a_learned_memory_is_carried_by_the_host() {
    let bytes =
        itd3_core::weights::synthetic(&MEMORY, &ObsSpec::DEFAULT, itd3_core::Encoding::F32, 3, 1.0)
            .unwrap();
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    let mut s = Server::<'static, { scratch_floats(&MEMORY) }>::new(bytes);
    let mut reference = Policy::<'static, { scratch_floats(&MEMORY) }>::new(bytes).unwrap();
    let mut send = |seq: u32, msg: &Message| {
        let mut reply = [0u8; MAX_REPLY_FRAME];
        let f = frame(seq, msg);
        let n = f
            .iter()
            .map(|&b| s.push(b, &mut NoCycleCounter, &mut reply))
            .sum::<usize>();
        decode_reply(&reply[..n]).1
    };
    send(0, &hello());
    let mut state = MemoryState::from_slice(&[0.0; 6]).unwrap();
    let mut states = Vec::new();
    for k in 0..6u32 {
        let request = Message::Observation {
            obs: obs(k as usize),
            memory: state.clone(),
        };
        let reply = send(k + 1, &request);
        let want = reference.act(&obs(k as usize));
        let Message::Action {
            normalized, memory, ..
        } = reply
        else {
            panic!("{reply:?}")
        };
        assert_eq!(
            normalized.map(f32::to_bits),
            want.normalized.map(f32::to_bits)
        );
        assert_eq!(&memory[..], reference.memory_state(), "step {k}");
        assert!(memory.iter().any(|&v| v != 0.0));
        states.push((request, memory.clone()));
        state = memory;
    }
    // a request sent again (its reply lost) after a new hello: the same answer
    send(7, &hello());
    let (request, after) = &states[2];
    let Message::Action { memory, .. } = send(8, request) else {
        panic!()
    };
    assert_eq!(&memory, after);
    let narrow = Message::Observation {
        obs: obs(0),
        memory: MemoryState::new(),
    };
    assert_eq!(send(9, &narrow), error(ErrorCode::WrongMemory, 6));
    let nan = Message::Observation {
        obs: obs(0),
        memory: MemoryState::from_slice(&[f32::NAN; 6]).unwrap(),
    };
    assert_eq!(send(10, &nan), error(ErrorCode::WrongMemory, 6));
    // and a memoryless board refuses a state
    let mut plain = TestServer::new(F32);
    send_bytes(&mut plain, &frame(0, &hello()));
    let with_state = Message::Observation {
        obs: obs(0),
        memory: MemoryState::from_slice(&[0.0; 6]).unwrap(),
    };
    assert_eq!(
        send_bytes(&mut plain, &frame(1, &with_state)),
        vec![(1, error(ErrorCode::WrongMemory, 0))]
    );
}

#[test]
fn damaged_frames_get_error_frames_and_the_next_frame_is_served() {
    let mut s = TestServer::new(F32);
    // not COBS: a code byte promising more bytes than follow
    assert_eq!(
        send_bytes(&mut s, &[9, 1, 2, 0]),
        vec![(NO_SEQ, error(ErrorCode::BadFraming, 0))]
    );
    // too short to hold a CRC
    assert_eq!(
        send_bytes(&mut s, &[2, 7, 0]),
        vec![(NO_SEQ, error(ErrorCode::Truncated, 0))]
    );
    // a CRC that does not match
    assert_eq!(
        send_bytes(&mut s, &[7, 1, 2, 3, 4, 5, 6, 0]),
        vec![(NO_SEQ, error(ErrorCode::BadCrc, 0))]
    );
    // longer than any frame
    let long = vec![0x55u8; MAX_FRAME + 10];
    assert_eq!(
        send_bytes(&mut s, &[long.as_slice(), &[0]].concat()),
        vec![(NO_SEQ, error(ErrorCode::Oversized, MAX_FRAME as u32))]
    );
    // a valid CRC around bytes that are no message: the sequence number still comes back
    let body = [9u8, 200, 1];
    let mut payload = body.to_vec();
    payload.extend(crc32(&body).to_le_bytes());
    let mut framed = vec![0u8; max_encoded_len(payload.len()) + 1];
    let n = cobs_encode(&payload, &mut framed).unwrap();
    framed.truncate(n);
    framed.push(0);
    assert_eq!(
        send_bytes(&mut s, &framed),
        vec![(9, error(ErrorCode::Malformed, 0))]
    );
    // a frame cut off by a new one: the joined bytes fail the CRC, the next frame is served
    let cut = &frame(1, &hello())[..5];
    let mut joined = cut.to_vec();
    joined.extend(frame(2, &hello()));
    joined.extend(frame(3, &hello()));
    let replies = send_bytes(&mut s, &joined);
    assert_eq!(replies.len(), 2);
    assert!(matches!(replies[1], (3, Message::Board(_))));
}

#[test]
fn a_refused_weight_file_answers_no_policy() {
    let mut bad = F32.to_vec();
    let last = bad.len() - 1;
    bad[last] ^= 1;
    let bad: &'static [u8] = Box::leak(bad.into_boxed_slice());
    let mut s = TestServer::new(bad);
    assert!(s.policy_error().is_some() && s.info().is_none());
    assert_eq!(
        send(&mut s, 0, &hello()),
        (0, error(ErrorCode::NoPolicy, 0))
    );
    let o = observation(obs(0));
    assert_eq!(send(&mut s, 1, &o), (1, error(ErrorCode::NoSession, 0)));
}

#[test]
fn without_a_cycle_counter_replies_carry_none() {
    let mut s = TestServer::new(F32);
    let board = send_bytes_with(&mut s, &frame(0, &hello()), &mut NoCycleCounter);
    assert!(matches!(
        board[0].1,
        Message::Board(BoardInfo {
            cycle_counter: false,
            ..
        })
    ));
    let o = observation(obs(2));
    let action = send_bytes_with(&mut s, &frame(1, &o), &mut NoCycleCounter);
    assert!(matches!(action[0].1, Message::Action { cycles: None, .. }));
}

#[test]
fn the_server_fits_the_ram_its_docs_state() {
    // Server<N> for ITD3 compact: the frame buffer, the reply scratch, the policy.
    let size = core::mem::size_of::<TestServer>();
    let policy = core::mem::size_of::<TestPolicy>();
    assert!(
        size <= MAX_FRAME + MAX_REPLY_PAYLOAD + policy + 256,
        "{size}"
    );
    println!(
        "Server: {size} bytes (policy {policy}); Message: {} bytes",
        core::mem::size_of::<Message>()
    );
}

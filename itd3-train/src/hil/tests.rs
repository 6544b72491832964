//! The host driver against the controller's serving loop (`itd3_embedded::serve`) running in a
//! thread on a socket pair: the whole protocol, without QEMU.

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::thread::JoinHandle;

use itd3_core::{Arch, ModelSpec, ObsSpec, Preset};
use itd3_embedded::serve::{NoCycleCounter, Server};

use super::*;
use crate::run::evaluate_file;

/// The largest model a board serves: ITD3 paper on the default observation with traces.
const LARGEST: ModelSpec = ModelSpec::new(Arch::Itd3, Preset::Paper, TRACED.obs_dim());
const TRACED: ObsSpec = ObsSpec {
    memory: itd3_core::Memory::TRACES,
    ..ObsSpec::DEFAULT
};

fn shipped(name: &str) -> Vec<u8> {
    std::fs::read(format!("{}/../weights/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// A board serving `weights` on one end of a socket pair until the host hangs up.
fn board(weights: Vec<u8>) -> (UnixStream, JoinHandle<()>) {
    let (host, mut device) = UnixStream::pair().unwrap();
    host.set_read_timeout(Some(POLL)).unwrap();
    let thread = std::thread::spawn(move || {
        let weights: &'static [u8] = Box::leak(weights.into_boxed_slice());
        let mut server = Server::<{ itd3_embedded::scratch_floats(&LARGEST) }>::new(weights);
        let mut reply = [0u8; itd3_core::wire::MAX_REPLY_FRAME];
        let mut buf = [0u8; 512];
        while let Ok(n) = device.read(&mut buf) {
            if n == 0 {
                break;
            }
            for &b in &buf[..n] {
                let k = server.push(b, &mut NoCycleCounter, &mut reply);
                if k > 0 && device.write_all(&reply[..k]).is_err() {
                    return;
                }
            }
        }
    });
    (host, thread)
}

const TIMEOUT: LinkLimits = LinkLimits::new(Duration::from_secs(5));

/// `timeout` per reply and no re-synchronisation: the first lost frame is an error.
fn no_resyncs(timeout: Duration) -> LinkLimits {
    LinkLimits {
        timeout,
        resyncs: 0,
    }
}

#[test]
fn episodes_driven_by_the_board_match_eval_for_f32_and_int8_and_both_inputs() {
    let world = WorldConfig::default();
    for name in ["itd3-compact-f32.itd3", "itd3-compact-int8.itd3"] {
        let weights = shipped(name);
        let want = evaluate_file(&weights, &world, 20, 7).unwrap();
        for input in [Input::Scan, Input::Observation] {
            let (link, thread) = board(weights.clone());
            let mut b = Board::connect(link, TIMEOUT, None).unwrap();
            assert!(!b.info().cycle_counter);
            let r = run_episodes(&mut b, &weights, &world, 20, 7, input).unwrap();
            assert_eq!(r.eval, want, "{name} {input:?}");
            assert_eq!(r.mismatches, 0, "{name} {input:?}");
            assert!(r.steps > 20 && r.round_trip_us.is_some() && r.act_cycles.is_none());
            drop(b);
            thread.join().unwrap();
        }
    }
}

/// A policy with an observation memory (format 3): from raw scans the board acts on the
/// history the host keeps and sends, and the episodes are `eval`'s, action for action.
#[test]
fn a_policy_with_memory_is_driven_from_scans_with_the_hosts_history() {
    let path = format!(
        "{}/../docs/results/runs-memory-td3/td3-seed2/policy.itd3",
        env!("CARGO_MANIFEST_DIR")
    );
    let weights = std::fs::read(path).unwrap();
    let (world, _) = crate::run::world_for_weights(&WorldConfig::default(), &weights).unwrap();
    assert_eq!(world.obs_spec().memory, itd3_core::Memory::TRACES);
    let want = evaluate_file(&weights, &world, 10, 7).unwrap();
    for input in [Input::Scan, Input::Observation] {
        let (link, thread) = board(weights.clone());
        let mut b = Board::connect(link, TIMEOUT, None).unwrap();
        let r = run_episodes(&mut b, &weights, &world, 10, 7, input).unwrap();
        assert_eq!(r.eval, want, "{input:?}");
        assert_eq!(r.mismatches, 0, "{input:?}");
        drop(b);
        thread.join().unwrap();
    }
}

#[test]
fn a_board_with_other_weights_is_refused_before_driving() {
    let (link, _thread) = board(shipped("itd3-compact-int8.itd3"));
    let mut b = Board::connect(link, TIMEOUT, None).unwrap();
    let other = shipped("itd3-compact-f32.itd3");
    let e = run_episodes(&mut b, &other, &WorldConfig::default(), 5, 0, Input::Scan);
    assert!(matches!(e, Err(HilError::Mismatch(_))), "{e:?}");
}

/// A policy with a learned memory (format 4): the host keeps the cell's state, sends it with
/// every request and takes the next one from every action, so the episodes are `eval`'s
/// action for action, from scans and from observations, and a reply lost on the link (its
/// request sent again after a resync) changes nothing.
#[test]
fn a_policy_with_a_learned_memory_is_driven_with_the_state_the_host_keeps() {
    let model = ModelSpec {
        recurrent: 8,
        ..ModelSpec::new(Arch::Itd3, Preset::Compact, ObsSpec::DEFAULT.obs_dim())
    };
    let weights =
        itd3_core::weights::synthetic(&model, &ObsSpec::DEFAULT, itd3_core::Encoding::F32, 3, 0.5)
            .unwrap();
    let world = WorldConfig::default();
    let want = evaluate_file(&weights, &world, 5, 7).unwrap();
    for input in [Input::Scan, Input::Observation] {
        let (link, thread) = board(weights.clone());
        let mut b = Board::connect(link, TIMEOUT, None).unwrap();
        assert_eq!(b.info().model, model);
        let r = run_episodes(&mut b, &weights, &world, 5, 7, input).unwrap();
        assert_eq!(r.eval, want, "{input:?}");
        assert_eq!(r.mismatches, 0, "{input:?}");
        assert_eq!(r.memory_features, 8);
        assert!(r.steps > 5);
        drop(b);
        thread.join().unwrap();
    }
    let (link, thread) = board(weights.clone());
    let limits = LinkLimits::new(Duration::from_millis(300));
    let mut b = Board::connect(
        Faulty::new(link, Fault::DropReply { frame: 7 }),
        limits,
        None,
    )
    .unwrap();
    let r = run_episodes(&mut b, &weights, &world, 5, 7, Input::Observation).unwrap();
    assert_eq!((r.eval, r.mismatches, r.resyncs.len()), (want, 0, 1));
    drop(b);
    thread.join().unwrap();
}

/// The state of a learned memory wider than the protocol carries cannot be kept by the host:
/// refused before driving, by name.
#[test]
fn a_memory_wider_than_the_protocol_is_refused_before_driving() {
    let model = ModelSpec {
        recurrent: MAX_MEMORY_FLOATS + 1,
        ..ModelSpec::new(Arch::Td3, Preset::Compact, ObsSpec::DEFAULT.obs_dim())
    };
    let weights =
        itd3_core::weights::synthetic(&model, &ObsSpec::DEFAULT, itd3_core::Encoding::F32, 3, 0.5)
            .unwrap();
    let (link, _thread) = board(weights.clone());
    let mut b = Board::connect(link, TIMEOUT, None).unwrap();
    let e = run_episodes(&mut b, &weights, &WorldConfig::default(), 5, 0, Input::Scan);
    assert!(
        matches!(&e, Err(HilError::Setup(m)) if m.contains("learned memory")),
        "{e:?}"
    );
}

#[test]
fn a_board_with_another_observation_spec_is_refused() {
    let weights = shipped("itd3-compact-f32.itd3");
    let (link, _thread) = board(weights.clone());
    let mut b = Board::connect(link, TIMEOUT, None).unwrap();
    let mut world = WorldConfig::default();
    world.sensor.max_range *= 2.0;
    let e = run_episodes(&mut b, &weights, &world, 5, 0, Input::Scan);
    assert!(matches!(e, Err(HilError::Mismatch(_))), "{e:?}");
}

#[test]
fn a_silent_board_times_out() {
    let (host, _device) = UnixStream::pair().unwrap();
    host.set_read_timeout(Some(POLL)).unwrap();
    let start = Instant::now();
    let e = Board::connect(host, no_resyncs(Duration::from_millis(200)), None);
    assert!(matches!(e, Err(HilError::Timeout(_))));
    assert!(start.elapsed() < Duration::from_secs(2));
}

#[test]
fn a_board_that_hangs_up_is_an_error_not_a_hang() {
    let (host, device) = UnixStream::pair().unwrap();
    host.set_read_timeout(Some(POLL)).unwrap();
    drop(device);
    let e = Board::connect(host, TIMEOUT, None);
    assert!(matches!(e, Err(HilError::Io(_))), "{:?}", e.err());
}

#[test]
fn error_frames_from_the_board_become_refusals() {
    let (link, _thread) = board(shipped("itd3-compact-f32.itd3"));
    let mut b = Board::connect(link, TIMEOUT, None).unwrap();
    let e = b.act_observation(&[0.5; 28], &[]).unwrap_err();
    assert!(
        matches!(
            e,
            HilError::Refused {
                code: ErrorCode::WrongLength,
                detail: 29,
                ..
            }
        ),
        "{e}"
    );
    // the session goes on
    assert!(b.act_observation(&[0.5; 29], &[]).is_ok());
}

#[test]
fn damaged_reply_frames_are_reported() {
    let (host, mut device) = UnixStream::pair().unwrap();
    host.set_read_timeout(Some(POLL)).unwrap();
    // a frame that is no COBS encoding, in answer to the hello
    device.write_all(&[9, 1, 2, 0]).unwrap();
    let e = Board::connect(host, no_resyncs(TIMEOUT.timeout), None);
    assert!(
        matches!(e, Err(HilError::Damaged(ErrorCode::BadFraming))),
        "{:?}",
        e.err()
    );
}

#[test]
fn ctrl_c_stops_a_wait() {
    static FLAG: AtomicBool = AtomicBool::new(true);
    let (host, _device) = UnixStream::pair().unwrap();
    host.set_read_timeout(Some(POLL)).unwrap();
    let e = Board::connect(host, TIMEOUT, Some(&FLAG));
    assert!(matches!(e, Err(HilError::Interrupted)));
}

/// One fault of the link between the host and the board.
#[derive(Clone, Copy, Debug)]
enum Fault {
    /// The `frame`-th request frame (the hello is 0) loses every byte after its first
    /// `keep`, its delimiter with them: the board is left holding the start of a frame.
    CutRequest { frame: usize, keep: usize },
    /// The `frame`-th request frame has byte `at` flipped: the board answers `BadCrc`.
    FlipRequest { frame: usize, at: usize },
    /// The `frame`-th reply frame (the hello's is 0) never arrives.
    DropReply { frame: usize },
}

/// The host's end of a link with one [`Fault`] on it.
struct Faulty {
    inner: UnixStream,
    fault: Fault,
    /// Request frames written so far (writes of more than one byte: a lone delimiter is not
    /// a request).
    frames_sent: usize,
    /// Reply frames read so far (delimiters seen).
    frames_read: usize,
}

impl Faulty {
    fn new(inner: UnixStream, fault: Fault) -> Self {
        Self {
            inner,
            fault,
            frames_sent: 0,
            frames_read: 0,
        }
    }
}

impl Write for Faulty {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if buf.len() <= 1 {
            return self.inner.write(buf);
        }
        let frame = self.frames_sent;
        self.frames_sent += 1;
        match self.fault {
            Fault::CutRequest { frame: f, keep } if f == frame => {
                self.inner.write_all(&buf[..keep.min(buf.len())])?;
            }
            Fault::FlipRequest { frame: f, at } if f == frame => {
                let mut damaged = buf.to_vec();
                damaged[at] ^= 0x10;
                self.inner.write_all(&damaged)?;
            }
            _ => self.inner.write_all(buf)?,
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl Read for Faulty {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        let Fault::DropReply { frame } = self.fault else {
            return Ok(n);
        };
        let mut kept = 0;
        for i in 0..n {
            let b = buf[i];
            if self.frames_read != frame {
                buf[kept] = b;
                kept += 1;
            }
            if b == 0 {
                self.frames_read += 1;
            }
        }
        if kept == 0 && n > 0 {
            // nothing left of this read: look like a quiet link, not a closed one
            return Err(ErrorKind::WouldBlock.into());
        }
        Ok(kept)
    }
}

/// A frame lost or damaged on the link, either way, costs one re-synchronisation and
/// nothing else: the episodes are still `eval`'s, action for action; the log says what
/// happened. Without a budget the same fault stops the run with the link's error.
#[test]
fn a_frame_lost_or_damaged_on_the_link_is_recovered_by_a_resync() {
    let weights = shipped("itd3-compact-f32.itd3");
    let world = WorldConfig::default();
    let want = evaluate_file(&weights, &world, 3, 7).unwrap();
    let limits = LinkLimits::new(Duration::from_millis(300));
    let faults = [
        (
            Fault::CutRequest {
                frame: 5,
                keep: 700,
            },
            true,
            "did not answer",
        ),
        (
            Fault::FlipRequest { frame: 9, at: 40 },
            false,
            "CRC mismatch",
        ),
        (Fault::DropReply { frame: 7 }, false, "did not answer"),
        (
            Fault::CutRequest { frame: 0, keep: 3 },
            true,
            "did not answer",
        ),
    ];
    for (fault, held, cause) in faults {
        let (link, thread) = board(weights.clone());
        let mut b = Board::connect(Faulty::new(link, fault), limits, None).unwrap();
        let r = run_episodes(&mut b, &weights, &world, 3, 7, Input::Scan).unwrap();
        assert_eq!(r.eval, want, "{fault:?}");
        assert_eq!(r.mismatches, 0, "{fault:?}");
        assert_eq!(r.resyncs.len(), 1, "{fault:?}: {:?}", r.resyncs);
        let resync = &r.resyncs[0];
        assert_eq!(resync.held_partial_frame, held, "{fault:?}");
        assert!(resync.cause.contains(cause), "{fault:?}: {}", resync.cause);
        let frame = match fault {
            Fault::CutRequest { frame, .. }
            | Fault::FlipRequest { frame, .. }
            | Fault::DropReply { frame } => frame as u32,
        };
        assert_eq!(resync.seq, frame, "{fault:?}");
        drop(b);
        thread.join().unwrap();

        let (link, _thread) = board(weights.clone());
        let e = Board::connect(Faulty::new(link, fault), no_resyncs(limits.timeout), None)
            .and_then(|mut b| run_episodes(&mut b, &weights, &world, 3, 7, Input::Scan));
        assert!(
            e.as_ref().is_err_and(HilError::is_link_fault),
            "{fault:?}: {e:?}"
        );
    }
}

/// A board that comes back from a lost frame running another weight file (it was reflashed,
/// or another board answers) is refused, not driven on.
#[test]
fn a_board_whose_report_changed_across_a_resync_is_refused() {
    let weights = shipped("itd3-compact-f32.itd3");
    let other: &'static [u8] = Box::leak(shipped("itd3-compact-int8.itd3").into_boxed_slice());
    let (host, mut device) = UnixStream::pair().unwrap();
    host.set_read_timeout(Some(POLL)).unwrap();
    // the f32 board answers six frames (the hello and requests 1–5), then the int8 one
    let thread = std::thread::spawn(move || {
        let first: &'static [u8] = Box::leak(shipped("itd3-compact-f32.itd3").into_boxed_slice());
        let mut server = Server::<{ itd3_embedded::scratch_floats(&LARGEST) }>::new(first);
        let (mut replies, mut reply, mut buf) =
            (0, [0u8; itd3_core::wire::MAX_REPLY_FRAME], [0u8; 512]);
        while let Ok(n) = device.read(&mut buf) {
            if n == 0 {
                break;
            }
            for &b in &buf[..n] {
                let k = server.push(b, &mut NoCycleCounter, &mut reply);
                if k > 0 {
                    replies += 1;
                    if replies == 6 {
                        server = Server::new(other);
                    }
                    if device.write_all(&reply[..k]).is_err() {
                        return;
                    }
                }
            }
        }
    });
    let link = Faulty::new(host, Fault::DropReply { frame: 5 });
    let mut b = Board::connect(link, LinkLimits::new(Duration::from_millis(300)), None).unwrap();
    let e = run_episodes(&mut b, &weights, &WorldConfig::default(), 3, 7, Input::Scan);
    assert!(matches!(e, Err(HilError::Mismatch(_))), "{e:?}");
    assert_eq!(b.resyncs().len(), 1);
    drop(b);
    thread.join().unwrap();
}

/// A board that stops answering for good uses up the budget and the run stops with a
/// time-out, in bounded time.
#[test]
fn a_board_gone_silent_stops_the_run_after_its_resyncs() {
    let (host, mut device) = UnixStream::pair().unwrap();
    host.set_read_timeout(Some(POLL)).unwrap();
    let limits = LinkLimits {
        timeout: Duration::from_millis(100),
        resyncs: 2,
    };
    let start = Instant::now();
    let e = Board::connect(host, limits, None);
    assert!(matches!(e, Err(HilError::Timeout(_))), "{:?}", e.err());
    // the first hello and two more, each after a flush of at most a time-out
    assert!(
        start.elapsed() < Duration::from_secs(2),
        "{:?}",
        start.elapsed()
    );
    let mut sent = vec![0u8; 4096];
    device.set_read_timeout(Some(POLL)).unwrap();
    let n = device.read(&mut sent).unwrap();
    let delimiters = sent[..n].iter().filter(|&&b| b == 0).count();
    // the opening flush, three hellos and two flushing delimiters
    assert_eq!(delimiters, 6, "{:?}", &sent[..n]);
}

#[test]
fn spreads_use_nearest_ranks() {
    let mut v: Vec<f64> = (1..=200).rev().map(f64::from).collect();
    let s = Spread::of(&mut v).unwrap();
    assert_eq!((s.median, s.p99, s.max), (100.0, 198.0, 200.0));
    assert_eq!(Spread::of(&mut []), None);
}

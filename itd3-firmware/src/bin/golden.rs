//! Runs the golden parity vectors of the shipped ITD3 compact int8 weight file on a Cortex-M4F
//! and reports through semihosting; exits with failure if any action differs from the host's.
//!
//! `cargo run --release` (in `itd3-firmware/`) runs it under `qemu-system-arm`.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use itd3_embedded::itd3_core::{Arch, ModelSpec, ObsSpec, Preset};
use itd3_embedded::serve::Server;
use itd3_embedded::{scratch_floats, Policy};

/// The weight file, read in place from flash.
static WEIGHTS: &[u8] = itd3_embedded::include_weights!("../../../weights/itd3-compact-int8.itd3");
/// Its golden vectors: `b"GOLD"`, count, obs width, action width, then (obs, action) pairs.
static GOLDEN: &[u8] = include_bytes!("../../../weights/itd3-compact-int8.golden");

const OBS: ObsSpec = ObsSpec::DEFAULT;
const MODEL: ModelSpec = ModelSpec::new(Arch::Itd3, Preset::Compact, OBS.obs_dim());
/// Largest accepted |action difference| from the host (same IEEE-754 single precision).
const TOLERANCE: f32 = 1e-6;

fn f32_at(b: &[u8], i: usize) -> f32 {
    match b.get(4 * i..4 * i + 4) {
        Some(&[a, b, c, d]) => f32::from_le_bytes([a, b, c, d]),
        _ => f32::NAN,
    }
}

#[entry]
fn main() -> ! {
    let ok = run();
    debug::exit(if ok {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    loop {}
}

fn run() -> bool {
    let mut policy =
        match Policy::<'static, { scratch_floats(&MODEL) }>::new_expecting(WEIGHTS, &MODEL, &OBS) {
            Ok(p) => p,
            Err(e) => {
                hprintln!("weight file refused: {}", e);
                return false;
            }
        };
    let header = |i: usize| {
        GOLDEN
            .get(4 + 4 * i..8 + 4 * i)
            .map(|w| u32::from_le_bytes([w[0], w[1], w[2], w[3]]) as usize)
    };
    let (Some(count), Some(n), Some(m)) = (header(0), header(1), header(2)) else {
        hprintln!("golden file malformed");
        return false;
    };
    let body = GOLDEN.get(16..).unwrap_or(&[]);
    if GOLDEN.get(..4) != Some(b"GOLD".as_slice())
        || n != MODEL.obs_dim
        || m != 2
        || body.len() != 4 * count * (n + m)
    {
        hprintln!("golden file does not match the model");
        return false;
    }
    let mut obs = [0.0f32; 29];
    let mut worst = 0.0f32;
    for k in 0..count {
        let base = k * (n + m);
        for (j, o) in obs.iter_mut().enumerate() {
            *o = f32_at(body, base + j);
        }
        let a = policy.act(&obs).normalized;
        for (j, v) in a.iter().enumerate() {
            let d = (v - f32_at(body, base + n + j)).abs();
            worst = if d > worst || d.is_nan() { d } else { worst };
        }
    }
    hprintln!(
        "itd3 compact int8: {} golden vectors, max |action difference| {:e}, weights {} bytes in flash, policy {} bytes in RAM (a serving Server {} bytes, a decoded wire Message {} bytes)",
        count,
        worst,
        WEIGHTS.len(),
        core::mem::size_of_val(&policy),
        core::mem::size_of::<Server<'static, { scratch_floats(&MODEL) }>>(),
        core::mem::size_of::<itd3_embedded::itd3_core::wire::Message>()
    );
    worst <= TOLERANCE
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    debug::exit(debug::EXIT_FAILURE);
    loop {}
}

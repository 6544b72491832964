//! One `act` call per shipped compact file (int8, then f32) between two calls of the marker
//! function `itd3_mark`, for counting executed instructions in QEMU:
//! `.ci/count-instructions` runs it with one instruction per translation block and counts the
//! trace lines between the markers.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use itd3_embedded::itd3_core::{Arch, ModelSpec, ObsSpec, Preset};
use itd3_embedded::{scratch_floats, Policy};

static INT8: &[u8] = itd3_embedded::include_weights!("../../../weights/itd3-compact-int8.itd3");
static F32: &[u8] = itd3_embedded::include_weights!("../../../weights/itd3-compact-f32.itd3");

const OBS: ObsSpec = ObsSpec::DEFAULT;
const MODEL: ModelSpec = ModelSpec::new(Arch::Itd3, Preset::Compact, OBS.obs_dim());

/// Marks the start and the end of a measured call in the instruction trace.
#[inline(never)]
#[no_mangle]
pub extern "C" fn itd3_mark(tag: u32) -> u32 {
    core::hint::black_box(tag)
}

#[entry]
fn main() -> ! {
    let mut obs = [0.5f32; 29];
    obs[24] = 0.3; // goal distance feature
    let mut ok = true;
    for (name, bytes) in [("int8", INT8), ("f32", F32)] {
        match Policy::<'static, { scratch_floats(&MODEL) }>::new_expecting(bytes, &MODEL, &OBS) {
            Ok(mut p) => {
                let _ = p.act(&obs); // warm: the measured call is the second
                itd3_mark(1);
                let a = core::hint::black_box(p.act(core::hint::black_box(&obs)));
                itd3_mark(2);
                hprintln!("{}: action {:?}", name, a.normalized);
            }
            Err(e) => {
                hprintln!("{} refused: {}", name, e);
                ok = false;
            }
        }
    }
    debug::exit(if ok {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    loop {}
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    debug::exit(debug::EXIT_FAILURE);
    loop {}
}

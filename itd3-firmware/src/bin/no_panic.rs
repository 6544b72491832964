//! Link-time proof that loading a weight file and running `act` cannot panic: this binary's
//! panic handler calls a function that exists nowhere, so a release build links only if the
//! optimiser removed every panic path from `Policy::new_expecting` and `Policy::act` (the
//! technique of the `panic-never` crate). It reports nothing; under QEMU it exits 0 if the
//! action is finite and in bounds.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::debug;
use itd3_embedded::itd3_core::{Arch, ModelSpec, ObsSpec, Preset};
use itd3_embedded::{scratch_floats, Policy};

static WEIGHTS: &[u8] = itd3_embedded::include_weights!("../../../weights/itd3-compact-int8.itd3");

const OBS: ObsSpec = ObsSpec::DEFAULT;
const MODEL: ModelSpec = ModelSpec::new(Arch::Itd3, Preset::Compact, OBS.obs_dim());

#[entry]
fn main() -> ! {
    // An observation the optimiser cannot see through: read back from flash at run time.
    let mut obs = [0.0f32; 29];
    for (o, b) in obs.iter_mut().zip(core::hint::black_box(WEIGHTS).iter()) {
        *o = *b as f32 / 255.0;
    }
    let ok = match Policy::<'static, { scratch_floats(&MODEL) }>::new_expecting(
        core::hint::black_box(WEIGHTS),
        &MODEL,
        &OBS,
    ) {
        Ok(mut p) => p
            .act(&obs)
            .normalized
            .iter()
            .all(|v| v.is_finite() && v.abs() <= 1.0),
        Err(_) => false,
    };
    debug::exit(if ok {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    loop {}
}

itd3_embedded::panic_never!();

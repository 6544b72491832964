//! `no_std`, allocation-free TD3/ITD3 policy inference from a weight file in flash.
//!
//! A [`Policy`] borrows a `&'static [u8]` weight file ([`include_weights!`] in firmware, which
//! is `include_bytes!` at the 4-byte alignment the loader requires) and reads every weight in
//! place; the only RAM it uses is its activation scratch, an array whose length is a
//! const generic, so the memory a model needs is fixed before the firmware is flashed:
//!
//! ```
//! use itd3_embedded::{scratch_floats, Policy};
//! use itd3_embedded::itd3_core::{Arch, ModelSpec, ObsSpec, Preset};
//!
//! const OBS: ObsSpec = ObsSpec::DEFAULT;
//! const MODEL: ModelSpec = ModelSpec::new(Arch::Itd3, Preset::Compact, OBS.obs_dim());
//! type RobotPolicy<'a> = Policy<'a, { scratch_floats(&MODEL) }>;
//! # fn load(bytes: &'static [u8]) -> Result<RobotPolicy<'static>, itd3_embedded::Error> {
//! let policy = RobotPolicy::new_expecting(bytes, &MODEL, &OBS)?; // validates once
//! # Ok(policy) }
//! ```
//!
//! Loading validates everything once (frame, CRC, shapes, finiteness, 4-byte alignment of
//! every f32 tensor, and the specs the firmware was built for); [`Policy::act`] then cannot
//! fail: its input is sanitised (NaN → 0, clamped to `[-1, 1]`) and a non-finite result
//! becomes the stop action, so the output is always finite and inside the velocity bounds.
//!
//! ## Memory per preset (24-beam observation, 29 features)
//!
//! | model | flash: weights f32 / int8 (bytes) | RAM: scratch (bytes) | MACs per `act` |
//! |---|---:|---:|---:|
//! | ITD3 paper (h 256, d 256) | 1,378,312 / 355,344 | 5,244 | 343,040 |
//! | ITD3 compact (h 128, d 64) | 295,688 / 78,864 | 2,172 | 73,216 |
//! | TD3 paper (h 256) | 295,944 / 77,584 | 2,172 | 73,472 |
//! | TD3 compact (h 128) | 82,440 / 22,416 | 1,148 | 20,352 |
//!
//! A policy trained with the observation's traces (`itd3_core::Memory::TRACES`, 32 features)
//! has three more inputs to its first layers: ITD3 compact then takes 298,760 / 79,632 bytes of
//! flash and 2,184 bytes of scratch, and the caller keeps a 24-byte `itd3_core::History`.
//!
//! A policy with a learned memory (weight format 4, `ModelSpec::recurrent`: a GRU cell whose
//! state the actor reads after the observation) carries the cell's state in its scratch from
//! one `act` to the next; call [`Policy::reset`] when a new goal begins. With 32 features ITD3
//! compact takes 336,264 / 90,352 bytes of flash, 3,068 bytes of scratch (the state, and both
//! products of the cell's gates) and 83,168 MACs per `act`.
//!
//! Flash holds the weight file (the tensor bytes above plus a header of a few hundred bytes)
//! and the code; RAM is the `Policy` value: its scratch (`4 · scratch_floats`) plus the
//! layer views (a few hundred bytes). The figures come from `itd3_core::ModelSpec`'s `const`
//! size functions and are checked by this crate's tests.
//!
//! ## Measured on a Cortex-M4F (`itd3-firmware`, QEMU `mps2-an386`, release build)
//!
//! - Code: the whole golden-vector firmware (runtime, semihosting, formatting, startup) is
//!   40,608 bytes of `.text`; the no-panic firmware (load + `act` only) is 20,572 bytes.
//! - RAM: `Policy` for ITD3 compact is 2,524 bytes (on the stack; `.data` 0, `.bss` 8), and a
//!   serving [`serve::Server`] 7,876 bytes; the golden firmware prints both
//!   (`cargo run --release --bin golden`).
//! - Instructions per `act`, ITD3 compact (`itd3-firmware/count-instructions.sh`): 280,486
//!   with f32 weights, 433,965 with int8. The f32 inner loop is two `vldr` and one `vmla` per
//!   weight, the eight sums staying in FPU registers (weights are read as `&[f32]` in place,
//!   which the 4-byte alignment of the format allows); the M4F has no int8-to-float SIMD, so
//!   weight-only int8 adds a sign-extending load, a move and a convert per weight: it saves
//!   flash, not time.
//!
//! ## Serving a host (hardware in the loop)
//!
//! [`serve::Server`] is the controller's side of `itd3_core::wire`: feed it the bytes a UART
//! receives and it hands back the reply frame, with the policy's action or a typed error for a
//! bad frame. Its RAM is fixed by its type: 7,876 bytes for ITD3 compact (a 4,696-byte frame
//! buffer, the reply scratch, the policy); a decoded message (4,656 bytes) lives on the stack
//! while a frame is handled. A learned memory's state comes with each request and goes back
//! with each action, so the board keeps nothing between requests. The `hil` firmwares (`itd3-firmware`, `boards/nrf52840-dk`) are a
//! UART driver around it, and they link only if the serving loop cannot panic.
//!
//! ## Kernels and host speed
//!
//! Every dot product sums in one fixed order on every target (eight strided partial sums,
//! separate multiply and add, never fused), so an action is bit-identical on the robot and on
//! the host. The M4F runs the scalar kernel, one row at a time; on x86-64 a SIMD kernel takes
//! four rows at a time (SSE2 in every build, AVX2 when the build enables it, e.g.
//! `RUSTFLAGS="-C target-cpu=native"`); [`KERNEL`] names the one this build runs. Batch 1,
//! one thread, on the 2-core AMD EPYC development machine (`cargo bench -p itd3-embedded
//! --bench act`, medians): ITD3 paper 33.8 µs f32 / 55.5 µs int8 with SSE2, 22.3 / 22.5 µs
//! with AVX2; ITD3 compact 3.03 / 5.12 µs with SSE2, 2.21 / 2.75 µs with AVX2. Reading the
//! paper f32 file once, with no arithmetic, already takes 16.1 µs there (1.38 MB streams from
//! L3 on every call).
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

mod embed;
mod error;
mod kernels;
mod policy;
pub mod serve;

pub use embed::Aligned;
pub use error::Error;
pub use itd3_core;
pub use kernels::KERNEL;
pub use policy::{scratch_floats, Action, Policy};

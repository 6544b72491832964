//! The contract shared by the ITD3 trainer (`itd3-train`) and the no_std runtime
//! (`itd3-embedded`).
//!
//! Everything both sides must agree on lives here and only here:
//! - [`spec`]: model widths ([`ModelSpec`]) and the sizes derived from them, usable in `const`
//!   contexts so firmware can size its buffers at compile time;
//! - [`obs`]: the observation layout ([`ObsSpec`]) and the one pipeline that turns a raw LiDAR
//!   scan, a pose, a goal and the [`History`] of earlier steps (the previous action, optional
//!   traces) into the network input;
//! - [`action`]: scaling of the policy's `[-1, 1]^2` output to wheel-level velocities;
//! - [`geometry`]: 2D poses on nalgebra's fixed-size types;
//! - [`math`]: the scalar reference maths (ReLU, tanh, AvgL1Norm, int8 quantisation);
//! - [`weights`]: the postcard weight-file format, decoded in place without allocation;
//! - [`wire`]: the framed host ↔ controller protocol of hardware-in-the-loop runs.
//!
//! The crate is `no_std` and allocation-free by default; the `alloc` feature adds the weight-file
//! encoder used by the trainer.
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

// Weight files are little-endian and are read in place as f32.
#[cfg(target_endian = "big")]
compile_error!(
    "itd3-core reads little-endian weight files in place: big-endian targets are not supported"
);

#[cfg(any(feature = "alloc", test))]
extern crate alloc;

pub mod action;
pub mod geometry;
pub mod math;
pub mod obs;
pub mod spec;
pub mod weights;
pub mod wire;

pub use action::{ActionBounds, Velocity};
pub use geometry::Pose2;
pub use obs::{History, LidarScan, Memory, ObsError, ObsSpec};
pub use spec::{Arch, LayerShape, ModelSpec, Preset};
pub use weights::{Encoding, WeightError, WeightFile};

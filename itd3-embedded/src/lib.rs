//! no_std, allocation-free policy inference (in progress; see the runtime issue).
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]

pub use itd3_core;

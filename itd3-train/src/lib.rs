//! The ITD3 trainer as a library: the built-in world, the environment interface, and (as they
//! land) layers, optimisers, TD3 and ITD3. The `itd3-train` binary is its command line.
#![warn(missing_docs)]

pub mod env;
pub mod render;
pub mod world;

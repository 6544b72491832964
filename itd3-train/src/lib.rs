//! The ITD3 trainer as a library: the built-in world, the environment interface, hand-written
//! layers on faer, Adam, the replay buffer, TD3, and evaluation. The `itd3-train` binary is its
//! command line.
#![warn(missing_docs)]

pub mod env;
pub mod nn;
pub mod render;
pub mod world;

//! The ITD3 trainer as a library: the built-in world, the environment interface, hand-written
//! layers on faer, Adam, the replay buffer, TD3, and evaluation. The `itd3-train` binary is its
//! command line.
#![warn(missing_docs)]

pub mod adam;
pub mod agent;
pub mod compare;
pub mod core;
pub mod env;
pub mod eval;
pub mod export;
pub mod failures;
pub mod hil;
pub mod itd3;
pub mod latent;
pub mod nn;
pub mod pendulum;
pub mod plot;
pub mod render;
pub mod replay;
pub mod run;
pub mod seeds;
pub mod ship;
pub mod td3;
pub mod train;
pub mod world;

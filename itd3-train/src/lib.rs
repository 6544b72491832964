//! The ITD3 trainer as a library. The `itd3-train` binary is its command line; every module
//! below is one role:
//!
//! - [`nn`]: hand-written layers on faer (forward and backward), losses, Adam;
//! - [`rl`]: the learners (one actor-critic core for TD3 and ITD3), replay, the training loop,
//!   evaluation and the run's random streams;
//! - [`env`](mod@env): the environment interface, the built-in navigation world and the pendulum;
//! - [`run`]: run configuration, run directories, checkpoints and weight-file export;
//! - [`report`]: plots, episode pictures, failure analysis, comparisons and shipping;
//! - [`hil`]: hardware-in-the-loop episodes against the flashed controller;
//! - [`cli`]: the command line's commands.
#![warn(missing_docs)]

pub mod cli;
pub mod env;
pub mod hil;
pub mod nn;
pub mod report;
pub mod rl;
pub mod run;

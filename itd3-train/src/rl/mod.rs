//! Reinforcement learning: the shared actor-critic core with TD3's and ITD3's networks, the
//! replay buffer, the training loop, evaluation, and the run's random streams.

pub mod agent;
pub mod core;
pub mod eval;
pub mod itd3;
pub mod latent;
pub mod memory;
pub mod replay;
pub mod seeds;
pub mod td3;
pub mod train;

//! What a run is judged by: learning-curve plots, episode pictures, failure analysis, the
//! multi-seed comparison behind the README's results, and shipping weight files.

pub mod compare;
pub mod failures;
pub mod latent;
pub mod plot;
pub mod render;
pub mod ship;

//! Whether an ITD3 policy's latent still says anything about the state (docs/design.md §4).
//!
//! The paper's encoder loss (prediction error plus MMD between latents and predictions) is
//! smallest for an encoder that maps every state to the same point: the prediction is then
//! exact and the two distributions equal. [`latent_spread`] measures how far a weight file's
//! encoder has gone that way: the share of the latent's energy that is variance from state to
//! state, over the states the policy itself visits.

use itd3_core::Arch;

use crate::env::world::{NavWorld, WorldConfig};
use crate::env::{Env, Outcome};
use crate::rl::seeds::EpisodeSet;
use crate::run::{RunError, EVAL_SCRATCH};

/// Index of the actor layer whose input ends with the latent `z_s` (weight-file order: the
/// encoder's three layers, the actor's first, then this one; docs/design.md §5).
const LATENT_READER: usize = 4;

/// How much an encoder's latent varies over a set of states.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LatentSpread {
    /// Latent width `d`.
    pub latent: usize,
    /// States the latent was taken at.
    pub states: usize,
    /// `Σ_j var_j / Σ_j E[z_j²]`: 0 for a latent that is one point whatever the state.
    pub share: f64,
    /// Latent features whose standard deviation over the states is below 0.1 (the latent is
    /// normalised to a mean absolute value of 1).
    pub flat_features: usize,
}

/// The spread of `file`'s latent over the states of the first `episodes` held-out episodes
/// of `world` (evaluation set `seed`), as the policy drives them; `None` for a TD3 file,
/// which has no latent.
pub fn latent_spread(
    file: &[u8],
    world: &WorldConfig,
    episodes: usize,
    seed: u64,
) -> Result<Option<LatentSpread>, RunError> {
    let mut policy = itd3_embedded::Policy::<EVAL_SCRATCH>::new(file)
        .map_err(|e| RunError::Weights(e.to_string()))?;
    let model = *policy.model();
    if model.arch != Arch::Itd3 {
        return Ok(None);
    }
    let d = model.latent;
    let mut env = NavWorld::new(world.clone())?;
    let mut obs = vec![0.0; env.obs_dim()];
    let (mut sum, mut sq) = (vec![0.0f64; d], vec![0.0f64; d]);
    let mut states = 0usize;
    for k in 0..episodes {
        env.reset(EpisodeSet::Test(seed).episode(k as u64), &mut obs);
        policy.reset();
        loop {
            let action = policy
                .act_observing(&obs, |i, x| {
                    if i == LATENT_READER {
                        let z = &x[x.len() - d..];
                        for ((s, q), &v) in sum.iter_mut().zip(&mut sq).zip(z) {
                            *s += v as f64;
                            *q += (v as f64) * (v as f64);
                        }
                    }
                })
                .normalized;
            states += 1;
            if env.step(&action, &mut obs).outcome != Outcome::Running {
                break;
            }
        }
    }
    let n = states.max(1) as f64;
    let (mut var, mut energy, mut flat_features) = (0.0, 0.0, 0);
    for (&s, &q) in sum.iter().zip(&sq) {
        let v = (q / n - (s / n) * (s / n)).max(0.0);
        var += v;
        energy += q / n;
        flat_features += (v.sqrt() < 0.1) as usize;
    }
    Ok(Some(LatentSpread {
        latent: d,
        states,
        share: if energy > 0.0 { var / energy } else { 0.0 },
        flat_features,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::{Algo, AnyAgent, PresetName, RunConfig};

    /// A freshly initialised encoder's latent varies with the state; a TD3 file has none.
    #[test]
    fn a_fresh_latent_spreads_and_td3_has_none() {
        let world = WorldConfig::default();
        let n = world.obs_spec().obs_dim();
        let file = |algo| {
            let mut cfg = RunConfig::new(algo, PresetName::Compact, world.clone());
            cfg.agent.td3.hidden = 16;
            cfg.agent.latent = 8;
            AnyAgent::new(&cfg, n)
                .deployed_weight_file(&world.obs_spec())
                .unwrap()
        };
        let s = latent_spread(&file(Algo::Itd3), &world, 2, 0)
            .unwrap()
            .unwrap();
        assert!(s.states > 2);
        assert!(s.share > 0.0 && s.share < 1.0, "{s:?}");
        assert_eq!(latent_spread(&file(Algo::Td3), &world, 2, 0).unwrap(), None);
    }
}

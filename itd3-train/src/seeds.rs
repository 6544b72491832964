//! Episode seeds, in three disjoint sets whatever the run seed: training episodes below 2⁶²,
//! validation episodes (used during training to pick the policy a run keeps) in [2⁶², 2⁶³),
//! and held-out test episodes (the figures we report) at or above 2⁶³. No reported episode is
//! ever trained on or used to choose a policy.

const EVAL_BIT: u64 = 1 << 63;
const VALIDATION_BIT: u64 = 1 << 62;

/// SplitMix64 of `(a, b)`: a well-mixed 64-bit value. Random streams are derived from
/// counters this way (e.g. `derive(run_seed, step)`), so a run's state is its counters and a
/// resumed run draws exactly what the uninterrupted one would have.
pub fn derive(a: u64, b: u64) -> u64 {
    let mut z = a
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(b)
        .wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Seed of training episode `k` of a run seeded with `run_seed` (always below 2⁶²).
pub fn train_episode(run_seed: u64, k: u64) -> u64 {
    derive(run_seed, k) & !(EVAL_BIT | VALIDATION_BIT)
}

/// Seed of validation episode `k` of a run seeded with `run_seed` (in [2⁶², 2⁶³)).
pub fn validation_episode(run_seed: u64, k: u64) -> u64 {
    (derive(run_seed ^ 0x5A1D, k) & !EVAL_BIT) | VALIDATION_BIT
}

/// Seed of held-out evaluation episode `k` of evaluation set `eval_seed` (always ≥ 2⁶³).
pub fn eval_episode(eval_seed: u64, k: u64) -> u64 {
    derive(eval_seed ^ 0xE7A1, k) | EVAL_BIT
}

/// A set of episodes to evaluate a policy on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EpisodeSet {
    /// Held-out test episodes of evaluation set `eval_seed`: what results report.
    Test(u64),
    /// Validation episodes of the run seeded with `run_seed`: what picks the kept policy.
    Validation(u64),
}

impl EpisodeSet {
    /// Seed of episode `k` of the set.
    pub fn episode(self, k: u64) -> u64 {
        match self {
            EpisodeSet::Test(s) => eval_episode(s, k),
            EpisodeSet::Validation(s) => validation_episode(s, k),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_validation_and_test_seeds_are_disjoint() {
        for run in 0..4 {
            for k in 0..1000 {
                assert!(train_episode(run, k) < VALIDATION_BIT);
                let v = validation_episode(run, k);
                assert!((VALIDATION_BIT..EVAL_BIT).contains(&v));
                assert!(eval_episode(run, k) >= EVAL_BIT);
            }
        }
        assert_ne!(train_episode(0, 1), train_episode(0, 2));
        assert_ne!(eval_episode(0, 1), eval_episode(1, 1));
    }
}

//! Episode seeds, in three disjoint sets whatever the run seed: training episodes below 2⁶²,
//! validation episodes (used during training to pick the policy a run keeps) in [2⁶², 2⁶³),
//! and held-out test episodes (the figures we report) at or above 2⁶³. No reported episode is
//! ever trained on or used to choose a policy. Every other random draw of a run comes from a
//! [`Stream`] of its own.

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

/// The consumers of a run's randomness. Each draws from a stream of its own: the seed of draw
/// `counter` of stream `s` is `derive(derive(run_seed, s.tag()), counter)`, so no two streams
/// share a value (or a scaled copy of one) whatever their counters. This is the one place that
/// lists them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    /// Initial weights of every network (one draw).
    Init,
    /// Exploration: warm-up actions and Gaussian action noise, per environment step.
    Exploration,
    /// Replay sampling, per environment step.
    Replay,
    /// Target-policy noise, per update.
    TargetNoise,
    /// Training episodes (layout, start, goal, sensor noise), per episode.
    TrainEpisodes,
    /// The action search's candidate actions, per update.
    ActionSearch,
}

impl Stream {
    /// The stream's domain tag: random 64-bit constants, distinct by construction.
    pub const fn tag(self) -> u64 {
        match self {
            Stream::Init => 0x1A17_5EED_C0FF_EE01,
            Stream::Exploration => 0xE8F1_0DE5_A11D_0C02,
            Stream::Replay => 0x5E1E_C7B4_7C40_0B03,
            Stream::TargetNoise => 0x7A56_E7D0_15E0_0D04,
            Stream::TrainEpisodes => 0x7EA1_E915_0DE5_0105,
            Stream::ActionSearch => 0xAC71_0A5E_A2C4_0106,
        }
    }
}

/// Seed of draw `counter` of `stream` in the run seeded with `run_seed`.
pub fn stream(run_seed: u64, stream: Stream, counter: u64) -> u64 {
    derive(derive(run_seed, stream.tag()), counter)
}

/// Seed of training episode `k` of a run seeded with `run_seed` (always below 2⁶²).
pub fn train_episode(run_seed: u64, k: u64) -> u64 {
    stream(run_seed, Stream::TrainEpisodes, k) & !(EVAL_BIT | VALIDATION_BIT)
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
    /// Validation episodes of the run seeded with `run_seed`: what every evaluation of the
    /// run scores.
    Validation(u64),
    /// The run's final validation episodes: what picks the kept policy among the run's
    /// finalists. They are validation episodes too, from [`FINAL_VALIDATION_START`] on, so
    /// no evaluation during training has seen them.
    FinalValidation(u64),
}

/// Index of the first validation episode of [`EpisodeSet::FinalValidation`]: far above any
/// run's `train.eval_episodes`.
pub const FINAL_VALIDATION_START: u64 = 1 << 32;

impl EpisodeSet {
    /// Seed of episode `k` of the set.
    pub fn episode(self, k: u64) -> u64 {
        match self {
            EpisodeSet::Test(s) => eval_episode(s, k),
            EpisodeSet::Validation(s) => validation_episode(s, k),
            EpisodeSet::FinalValidation(s) => validation_episode(s, FINAL_VALIDATION_START + k),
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

    /// The final validation episodes are validation episodes, and none of them is one of the
    /// first 100,000 that evaluations during training use.
    #[test]
    fn final_validation_episodes_are_unseen_validation_episodes() {
        let during: std::collections::HashSet<u64> = (0..100_000)
            .map(|k| EpisodeSet::Validation(3).episode(k))
            .collect();
        for k in 0..10_000 {
            let v = EpisodeSet::FinalValidation(3).episode(k);
            assert!((VALIDATION_BIT..EVAL_BIT).contains(&v));
            assert!(!during.contains(&v), "final validation episode {k}");
        }
    }

    /// First `n` uniform draws in `[0, 1)` of the stream seeded by `seed`.
    fn draws(seed: u64, n: usize) -> Vec<f64> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        (0..n).map(|_| rng.random::<f64>()).collect()
    }

    /// Pearson correlation of two equally long samples.
    fn correlation(a: &[f64], b: &[f64]) -> f64 {
        let n = a.len() as f64;
        let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
        let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
        let va: f64 = a.iter().map(|x| (x - ma) * (x - ma)).sum();
        let vb: f64 = b.iter().map(|y| (y - mb) * (y - mb)).sum();
        cov / (va * vb).sqrt()
    }

    #[test]
    fn streams_are_independent_at_equal_counters() {
        let all = [
            Stream::Init,
            Stream::Exploration,
            Stream::Replay,
            Stream::TargetNoise,
            Stream::TrainEpisodes,
            Stream::ActionSearch,
        ];
        // seeds of the first 10,000 draws of each stream: no value shared between streams
        let mut seen = std::collections::HashMap::new();
        for s in all {
            for k in 0..10_000u64 {
                let v = stream(3, s, k);
                assert_eq!(seen.insert(v, (s, k)), None, "{s:?} draw {k}");
            }
        }
        // nor a scaled copy: the random numbers drawn at equal counters are uncorrelated
        // (|r| < 0.05 over 10,000 values: 5 standard errors)
        for (i, &a) in all.iter().enumerate() {
            for &b in &all[i + 1..] {
                for counter in [0, 1, 777] {
                    let x = draws(stream(3, a, counter), 10_000);
                    let y = draws(stream(3, b, counter), 10_000);
                    let r = correlation(&x, &y);
                    assert!(r.abs() < 0.05, "{a:?} vs {b:?} at {counter}: r = {r}");
                    assert!(x != y);
                }
            }
        }
        // the validation and test episode seeds never equal a stream's seeds either
        for k in 0..10_000u64 {
            assert!(!seen.contains_key(&validation_episode(3, k)));
            assert!(!seen.contains_key(&eval_episode(3, k)));
        }
    }
}

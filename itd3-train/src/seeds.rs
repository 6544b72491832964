//! Episode seeds. Training episodes draw seeds below 2⁶³ and evaluation episodes at or above
//! it, so no held-out evaluation episode is ever a training episode, whatever the run seed.

const EVAL_BIT: u64 = 1 << 63;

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

/// Seed of training episode `k` of a run seeded with `run_seed` (always below 2⁶³).
pub fn train_episode(run_seed: u64, k: u64) -> u64 {
    derive(run_seed, k) & !EVAL_BIT
}

/// Seed of held-out evaluation episode `k` of evaluation set `eval_seed` (always ≥ 2⁶³).
pub fn eval_episode(eval_seed: u64, k: u64) -> u64 {
    derive(eval_seed ^ 0xE7A1, k) | EVAL_BIT
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_and_evaluation_seeds_are_disjoint() {
        for run in 0..4 {
            for k in 0..1000 {
                assert!(train_episode(run, k) < EVAL_BIT);
                assert!(eval_episode(run, k) >= EVAL_BIT);
            }
        }
        assert_ne!(train_episode(0, 1), train_episode(0, 2));
        assert_ne!(eval_episode(0, 1), eval_episode(1, 1));
    }
}

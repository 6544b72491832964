//! How a run picks the policy it keeps (docs/design.md §2).
//!
//! Every evaluation scores the policy on the run's validation episodes; the `train.finalists`
//! best of them by that score ([`EvalReport::better_than`]) are kept as f32 weight files. When
//! the run ends, each finalist is validated again, through the runtime, on
//! `train.final_validation_episodes` validation episodes that no evaluation has seen
//! ([`EpisodeSet::FinalValidation`]), and the best of them there is the policy the run keeps.
//! One validation of 500 episodes tells policies a point apart only by luck, and the best of
//! many such scores is the luckiest as much as the best; the second, larger validation of a
//! few finalists undoes most of that. With one finalist the run keeps its best evaluation, as
//! before the finalists.

use serde::{Deserialize, Serialize};

use crate::rl::eval::EvalReport;
use crate::rl::seeds::EpisodeSet;
use crate::run::{evaluate_file_on, RunConfig, RunError};

/// One of a run's best evaluations, with the policy it scored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Finalist {
    /// Step of the evaluation.
    pub step: usize,
    /// Its validation result.
    pub validation: EvalReport,
    /// The policy evaluated, as an f32 weight file.
    pub weights: Vec<u8>,
}

/// A run's best evaluations so far, best first (ties: the earlier evaluation first).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Finalists(pub Vec<Finalist>);

/// A finalist's second validation ([`Finalists::pick`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FinalScore {
    /// Step of the finalist's evaluation.
    pub step: usize,
    /// Its result during training.
    pub validation: EvalReport,
    /// Its result on the final validation episodes.
    pub final_validation: EvalReport,
}

impl Finalists {
    /// Offers the evaluation at `step` that scored `validation`: it becomes a finalist if it
    /// is among the `capacity` best so far, and only then is `weights` called for its policy.
    pub fn offer(
        &mut self,
        capacity: usize,
        step: usize,
        validation: EvalReport,
        weights: impl FnOnce() -> Result<Vec<u8>, RunError>,
    ) -> Result<(), RunError> {
        let at = self
            .0
            .iter()
            .position(|f| validation.better_than(&f.validation))
            .unwrap_or(self.0.len());
        if at < capacity {
            let weights = weights()?;
            self.0.insert(
                at,
                Finalist {
                    step,
                    validation,
                    weights,
                },
            );
            self.0.truncate(capacity);
        }
        Ok(())
    }

    /// The finalist the run keeps, and every finalist's second validation (empty when there
    /// is only one finalist or `cfg.train.final_validation_episodes` is 0: the best
    /// evaluation is kept). `None` before the first evaluation.
    pub fn pick(&self, cfg: &RunConfig) -> Result<Option<(&Finalist, Vec<FinalScore>)>, RunError> {
        let episodes = cfg.train.final_validation_episodes;
        if self.0.len() <= 1 || episodes == 0 {
            return Ok(self.0.first().map(|f| (f, Vec::new())));
        }
        let world = cfg.training_world();
        let set = EpisodeSet::FinalValidation(cfg.train.seed);
        let mut scores: Vec<FinalScore> = Vec::with_capacity(self.0.len());
        let mut best = 0;
        for (i, f) in self.0.iter().enumerate() {
            let final_validation = evaluate_file_on(&f.weights, &world, episodes, set)?;
            if i > 0 && final_validation.better_than(&scores[best].final_validation) {
                best = i;
            }
            scores.push(FinalScore {
                step: f.step,
                validation: f.validation,
                final_validation,
            });
        }
        Ok(Some((&self.0[best], scores)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(success: f64, collision: f64) -> EvalReport {
        EvalReport {
            episodes: 100,
            success_rate: success,
            collision_rate: collision,
            timeout_rate: 1.0 - success - collision,
            collision_or_timeout_rate: 1.0 - success,
            mean_steps_to_goal: None,
            mean_return: 0.0,
        }
    }

    fn offer_all(capacity: usize, scores: &[(f64, f64)]) -> (Vec<usize>, usize) {
        let mut f = Finalists::default();
        let mut exported = 0;
        for (k, &(s, c)) in scores.iter().enumerate() {
            f.offer(capacity, k, report(s, c), || {
                exported += 1;
                Ok(vec![k as u8])
            })
            .unwrap();
        }
        (f.0.iter().map(|f| f.step).collect(), exported)
    }

    /// The finalists are the best evaluations, best first, ties in order of evaluation; a
    /// policy is exported only when it enters.
    #[test]
    fn finalists_are_the_best_evaluations_in_order() {
        let scores = [
            (0.5, 0.1),
            (0.9, 0.05),
            (0.7, 0.0),
            (0.9, 0.02),
            (0.9, 0.05),
            (0.1, 0.0),
            (0.95, 0.0),
        ];
        let (steps, exported) = offer_all(3, &scores);
        assert_eq!(steps, [6, 3, 1]);
        // 0, 1, 2, 3 and 4 enter while there is room or they beat the third; 5 does not; 6 does
        assert_eq!(exported, 6);
    }

    /// With one finalist a run keeps what it kept before the finalists: the first evaluation
    /// that no later one beats.
    #[test]
    fn one_finalist_is_the_best_evaluation() {
        let scores = [(0.5, 0.1), (0.9, 0.05), (0.9, 0.05), (0.8, 0.0)];
        assert_eq!(offer_all(1, &scores).0, [1]);
    }
}

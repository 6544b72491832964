//! Evaluation of a deterministic policy on a set of episodes (validation or held-out test;
//! `crate::rl::seeds`).

use std::convert::Infallible;

use serde::{Deserialize, Serialize};

use crate::env::{Env, Outcome};
use crate::rl::agent::Policy;
use crate::rl::seeds::EpisodeSet;

/// Success, collision and timeout rates and mean steps to goal over a set of episodes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Episodes run.
    pub episodes: usize,
    /// Fraction that reached the goal.
    pub success_rate: f64,
    /// Fraction that collided.
    pub collision_rate: f64,
    /// Fraction that timed out.
    pub timeout_rate: f64,
    /// Collisions and timeouts together, as the paper reports "collisions".
    pub collision_or_timeout_rate: f64,
    /// Mean steps of the successful episodes (`None` if none succeeded).
    pub mean_steps_to_goal: Option<f64>,
    /// Mean undiscounted episode return.
    pub mean_return: f64,
}

impl EvalReport {
    /// True if this report should replace `other` as a run's best: more successes, then fewer
    /// collisions, then a higher return.
    pub fn better_than(&self, other: &EvalReport) -> bool {
        let key = |r: &EvalReport| (r.success_rate, -r.collision_rate, r.mean_return);
        key(self).partial_cmp(&key(other)) == Some(std::cmp::Ordering::Greater)
    }
}

/// Runs the first `episodes` episodes of `set` without noise.
/// `on_step(episode, env)` is called after the reset and after every step (for traces).
pub fn evaluate<E: Env>(
    policy: &mut dyn Policy,
    env: &mut E,
    episodes: usize,
    set: EpisodeSet,
    on_step: impl FnMut(usize, &E, Outcome),
) -> EvalReport {
    let decide = |_: &E, obs: &[f32], action: &mut [f32], step: usize| {
        // a policy with a memory forgets the last episode before the next one's first action
        if step == 0 {
            policy.reset();
        }
        policy.act(obs, action);
        Ok::<(), Infallible>(())
    };
    match try_evaluate(env, episodes, set, decide, on_step) {
        Ok(report) => report,
        Err(never) => match never {},
    }
}

/// [`evaluate`] with a decision that may fail (a board in the loop that stops answering):
/// `decide(env, obs, action, step)` writes the action for the observation at `step` of the
/// episode (0 at its first action, where a policy with a memory starts afresh), or stops the
/// evaluation with its error.
pub fn try_evaluate<E: Env, Err>(
    env: &mut E,
    episodes: usize,
    set: EpisodeSet,
    mut decide: impl FnMut(&E, &[f32], &mut [f32], usize) -> Result<(), Err>,
    mut on_step: impl FnMut(usize, &E, Outcome),
) -> Result<EvalReport, Err> {
    let mut obs = vec![0.0; env.obs_dim()];
    let mut action = vec![0.0; env.act_dim()];
    let (mut goals, mut collisions, mut timeouts) = (0usize, 0usize, 0usize);
    let (mut goal_steps, mut total_return) = (0usize, 0.0f64);
    for k in 0..episodes {
        env.reset(set.episode(k as u64), &mut obs);
        on_step(k, env, Outcome::Running);
        let mut steps = 0usize;
        loop {
            decide(env, &obs, &mut action, steps)?;
            let step = env.step(&action, &mut obs);
            steps += 1;
            total_return += step.reward as f64;
            on_step(k, env, step.outcome);
            match step.outcome {
                Outcome::Running => continue,
                Outcome::Goal => {
                    goals += 1;
                    goal_steps += steps;
                }
                Outcome::Collision => collisions += 1,
                Outcome::Timeout => timeouts += 1,
            }
            break;
        }
    }
    let n = episodes.max(1) as f64;
    Ok(EvalReport {
        episodes,
        success_rate: goals as f64 / n,
        collision_rate: collisions as f64 / n,
        timeout_rate: timeouts as f64 / n,
        collision_or_timeout_rate: (collisions + timeouts) as f64 / n,
        mean_steps_to_goal: (goals > 0).then(|| goal_steps as f64 / goals as f64),
        mean_return: total_return / n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::world::{NavWorld, WorldConfig};

    #[test]
    fn better_means_more_goals_then_fewer_collisions_then_more_return() {
        let r = |success, collision, ret| EvalReport {
            episodes: 10,
            success_rate: success,
            collision_rate: collision,
            timeout_rate: 1.0 - success - collision,
            collision_or_timeout_rate: 1.0 - success,
            mean_steps_to_goal: None,
            mean_return: ret,
        };
        assert!(r(0.6, 0.4, 0.0).better_than(&r(0.5, 0.0, 9.0)));
        assert!(r(0.5, 0.1, 0.0).better_than(&r(0.5, 0.2, 9.0)));
        assert!(r(0.5, 0.1, 2.0).better_than(&r(0.5, 0.1, 1.0)));
        assert!(!r(0.5, 0.1, 1.0).better_than(&r(0.5, 0.1, 1.0)));
    }

    /// Heads for the goal, ignoring obstacles.
    struct GoToGoal {
        beams: usize,
    }

    impl Policy for GoToGoal {
        fn act(&mut self, obs: &[f32], action: &mut [f32]) {
            let (c, s) = (obs[self.beams + 1], obs[self.beams + 2]);
            action[0] = 2.0 * c.max(0.0) - 1.0; // forward-only robot: −1 stops to turn
            action[1] = (2.0 * s.atan2(c)).clamp(-1.0, 1.0);
        }
    }

    #[test]
    fn rates_add_up_and_are_reproducible() {
        let mut world = NavWorld::default_world();
        let mut policy = GoToGoal { beams: 24 };
        let a = evaluate(
            &mut policy,
            &mut world,
            200,
            EpisodeSet::Test(0),
            |_, _, _| {},
        );
        let b = evaluate(
            &mut policy,
            &mut world,
            200,
            EpisodeSet::Test(0),
            |_, _, _| {},
        );
        assert_eq!(a, b);
        assert!((a.success_rate + a.collision_rate + a.timeout_rate - 1.0).abs() < 1e-12);
        assert!(a.success_rate > 0.2 && a.collision_rate > 0.05, "{a:?}");
        assert!(a.mean_steps_to_goal.unwrap() > 10.0);
    }

    #[test]
    fn empty_room_is_all_success() {
        let mut c = WorldConfig::default();
        c.walls.clear();
        c.obstacles.count = 0;
        let mut world = NavWorld::new(c).unwrap();
        let r = evaluate(
            &mut GoToGoal { beams: 24 },
            &mut world,
            50,
            EpisodeSet::Test(3),
            |_, _, _| {},
        );
        assert_eq!(r.success_rate, 1.0);
        assert_eq!(r.collision_or_timeout_rate, 0.0);
    }
}

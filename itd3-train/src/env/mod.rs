//! The interface between the trainer and a simulator, so other simulators can be plugged in, and
//! the two simulators we have: the built-in navigation [`world`] and the [`pendulum`] used to
//! test the learners.

pub mod pendulum;
pub mod world;

/// How an episode ended (or that it goes on).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Outcome {
    /// Still running.
    Running,
    /// The goal was reached (terminal).
    Goal,
    /// The robot hit something (terminal).
    Collision,
    /// The step limit was reached (a truncation: not terminal for the TD target).
    Timeout,
}

/// What one step returns besides the observation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// Reward for the transition.
    pub reward: f32,
    /// The state is terminal: the TD target must not bootstrap from it.
    pub terminated: bool,
    /// The episode was cut off (time limit); bootstrapping from it is still right.
    pub truncated: bool,
    /// Why the episode ended, or [`Outcome::Running`].
    pub outcome: Outcome,
}

impl Step {
    /// True if the episode is over, for either reason.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// A continuous-control environment with actions in `[-1, 1]^act_dim`.
pub trait Env {
    /// Observation length.
    fn obs_dim(&self) -> usize;
    /// Action length.
    fn act_dim(&self) -> usize;
    /// Starts a new episode determined entirely by `seed`; writes the first observation.
    fn reset(&mut self, seed: u64, obs: &mut [f32]);
    /// Applies an action (clamped to `[-1, 1]`); writes the next observation.
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Step;
    /// The episode in progress, as bytes a checkpoint keeps, so that a resumed run continues
    /// it exactly.
    fn save_episode(&self) -> Vec<u8>;
    /// Continues the episode [`Env::save_episode`] saved; writes its current observation.
    fn load_episode(&mut self, bytes: &[u8], obs: &mut [f32]) -> Result<(), String>;
    /// The environment's mirror symmetry, if it has one: how a state and an action read in its
    /// mirror image, which earns the same reward and ends the same way (docs/design.md §3).
    fn mirror(&self) -> Option<Mirror> {
        None
    }
}

/// A mirror symmetry of an environment, as signed permutations of the state's and the
/// action's features: feature `j` of the image is `sign * x[source]` with `(source, sign) =
/// obs[j]` (or `act[j]`). A trainer that stores a transition may also learn from its image.
#[derive(Clone, Debug, PartialEq)]
pub struct Mirror {
    /// `(source, sign)` of each state feature.
    pub obs: Vec<(usize, f32)>,
    /// `(source, sign)` of each action feature.
    pub act: Vec<(usize, f32)>,
}

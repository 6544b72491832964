//! What the training loop needs from an algorithm (TD3, ITD3) and what evaluation needs from
//! a policy.

use crate::rl::replay::{Batch, SequenceSpec};

/// A deterministic policy: observation in, action in `[-1, 1]^m` out.
pub trait Policy {
    /// Writes the action for `obs` into `action`.
    fn act(&mut self, obs: &[f32], action: &mut [f32]);
    /// Forgets the episode so far, before a new one: a policy with a memory clears it
    /// (docs/design.md §3); a memoryless one has nothing to forget.
    fn reset(&mut self) {}
}

/// Losses and Q statistics of one update (the paper's figures 1-4).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// Mean of the two critics' MSE losses.
    pub critic_loss: f32,
    /// Mean Q₁(s, a) over the batch.
    pub q_mean: f32,
    /// Mean TD target y over the batch.
    pub target_q_mean: f32,
    /// Largest Q₁(s, a) in the batch.
    pub q_max: f32,
    /// Actor loss `−mean Q₁(s, π(s))`, on the updates that train the actor.
    pub actor_loss: Option<f32>,
    /// Encoder loss (latent MSE + λ·MMD²), ITD3 only.
    pub encoder_loss: Option<f32>,
    /// Mean intrinsic reward added to the batch, ITD3 only.
    pub intrinsic_mean: Option<f32>,
}

/// An off-policy actor-critic learner.
pub trait Agent: Policy {
    /// One gradient update on a sampled batch.
    fn update(&mut self, batch: &Batch) -> UpdateStats;
    /// Training batch size the agent's buffers are sized for.
    fn batch_size(&self) -> usize;
    /// The discount `γ` its TD target uses (n-step returns sum rewards with it).
    fn gamma(&self) -> f32;
    /// How its batches must be drawn as sequences, with transitions of `n_step` steps: `Some`
    /// for a learner with a memory, whose [`Agent::update`] reads `batch.sequences`.
    fn sequence_spec(&self, _n_step: usize) -> Option<SequenceSpec> {
        None
    }
    /// The memory the acting policy holds of the episode in progress (empty without one).
    fn memory_state(&self) -> Vec<f32> {
        Vec::new()
    }
    /// Puts back a [`Agent::memory_state`] taken before (after validation episodes).
    fn set_memory_state(&mut self, _state: &[f32]) {}
    /// Swaps the parameters of the policy it deploys (validation, export) with the online ones
    /// it explores and learns with; a second call swaps them back. They differ only with a
    /// policy average (`agent.td3.policy_average`; docs/design.md §3); otherwise this does
    /// nothing. Never update while swapped.
    fn swap_deployed(&mut self) {}
    /// Runs `f` on the agent with its deployed parameters swapped in, and swaps them back.
    fn with_deployed<R>(&mut self, f: impl FnOnce(&mut Self) -> R) -> R
    where
        Self: Sized,
    {
        self.swap_deployed();
        let out = f(self);
        self.swap_deployed();
        out
    }
}

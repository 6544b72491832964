//! The policy: a validated weight file plus a fixed activation scratch.

use itd3_core::action::clamp_unit;
use itd3_core::geometry::RobotFrameVector;
use itd3_core::spec::MAX_LAYERS;
use itd3_core::weights::DenseLayer;
use itd3_core::{math, Arch, LidarScan, ModelSpec, ObsSpec, Velocity, WeightFile};

use crate::kernels::{dense, relu, tanh};
use crate::Error;

/// Floats of scratch a model needs: its activations plus one observation.
pub const fn scratch_floats(model: &ModelSpec) -> usize {
    model.activation_floats() + model.obs_dim
}

/// One decision: the policy's normalised output and the velocity command it scales to.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Action {
    /// Normalised action in `[-1, 1]^2` (linear, angular): feed it back as the previous action.
    pub normalized: [f32; 2],
    /// The velocity command, inside the weight file's bounds.
    pub velocity: Velocity,
}

/// A policy that runs from a weight file in place, with `N` floats of scratch.
pub struct Policy<'a, const N: usize> {
    model: ModelSpec,
    obs_spec: ObsSpec,
    layers: [Option<DenseLayer<'a>>; MAX_LAYERS],
    scratch: [f32; N],
}

impl<'a, const N: usize> Policy<'a, N> {
    /// Loads and validates any weight file whose model fits in `N` floats of scratch.
    pub fn new(bytes: &'a [u8]) -> Result<Self, Error> {
        Self::from_file(WeightFile::decode(bytes)?)
    }

    /// Loads a weight file, also requiring the model and observation specs the firmware was
    /// built for (a robot with another sensor setup is refused here).
    pub fn new_expecting(bytes: &'a [u8], model: &ModelSpec, obs: &ObsSpec) -> Result<Self, Error> {
        Self::from_file(WeightFile::decode_expecting(bytes, model, obs)?)
    }

    fn from_file(file: WeightFile<'a>) -> Result<Self, Error> {
        let model = file.header.model;
        let needed = scratch_floats(&model);
        if needed > N {
            return Err(Error::ScratchTooSmall {
                needed,
                available: N,
            });
        }
        let mut layers = [None; MAX_LAYERS];
        for (i, slot) in layers.iter_mut().enumerate() {
            *slot = file.layer(i);
        }
        Ok(Self {
            model,
            obs_spec: file.header.obs,
            layers,
            scratch: [0.0; N],
        })
    }

    /// The model's widths.
    pub fn model(&self) -> &ModelSpec {
        &self.model
    }

    /// The observation spec the model was trained with.
    pub fn obs_spec(&self) -> &ObsSpec {
        &self.obs_spec
    }

    /// Runs the network on an observation built by `itd3_core::ObsSpec::observe`. Missing
    /// features read as 0, extra ones are ignored, NaN reads as 0 and values are clamped to
    /// `[-1, 1]` (the range every feature has).
    pub fn act(&mut self, obs: &[f32]) -> Action {
        let n = self.model.obs_dim;
        let act_floats = self.model.activation_floats();
        if let Some(dst) = self.scratch.get_mut(act_floats..act_floats + n) {
            dst.fill(0.0);
            for (d, &v) in dst.iter_mut().zip(obs) {
                *d = clamp_unit(v);
            }
        }
        self.run()
    }

    /// Builds the observation from raw sensors with the `itd3-core` pipeline (any beam count,
    /// any readings) and acts: all a firmware author needs to hand in.
    pub fn act_from_sensors(
        &mut self,
        scan: &LidarScan<'_>,
        goal_in_robot: RobotFrameVector,
        prev_action: [f32; 2],
    ) -> Action {
        let n = self.model.obs_dim;
        let act_floats = self.model.activation_floats();
        let spec = self.obs_spec;
        let built = match self.scratch.get_mut(act_floats..act_floats + n) {
            Some(dst) => spec
                .observe_relative(scan, goal_in_robot, prev_action, dst)
                .is_ok(),
            None => false,
        };
        if built {
            self.run()
        } else {
            Action::default()
        }
    }

    /// The network on the observation at the end of the scratch.
    fn run(&mut self) -> Action {
        let (h, d, m) = (self.model.hidden, self.model.latent, self.model.act_dim);
        let act_floats = self.model.activation_floats();
        let Some((acts, rest)) = self.scratch.split_at_mut_checked(act_floats) else {
            return Action::default();
        };
        let Some(obs) = rest.get(..self.model.obs_dim) else {
            return Action::default();
        };
        let l = &self.layers;
        let out = match self.model.arch {
            Arch::Td3 => {
                let Some((a, rest)) = acts.split_at_mut_checked(h) else {
                    return Action::default();
                };
                let Some((b, out)) = rest.split_at_mut_checked(h) else {
                    return Action::default();
                };
                layer(&l[0], obs, a);
                relu(a);
                layer(&l[1], a, b);
                relu(b);
                layer(&l[2], b, out);
                out
            }
            Arch::Itd3 => {
                // scratch: z (d) | cat (h + d) | a (h) | b (h) | out (m)
                let Some((z, rest)) = acts.split_at_mut_checked(d) else {
                    return Action::default();
                };
                let Some((cat, rest)) = rest.split_at_mut_checked(h + d) else {
                    return Action::default();
                };
                let Some((a, rest)) = rest.split_at_mut_checked(h) else {
                    return Action::default();
                };
                let Some((b, out)) = rest.split_at_mut_checked(h) else {
                    return Action::default();
                };
                // encoder: z = AvgL1Norm(W3 relu(W2 relu(W1 s)))
                layer(&l[0], obs, a);
                relu(a);
                layer(&l[1], a, b);
                relu(b);
                layer(&l[2], b, z);
                math::avg_l1_norm(z);
                // actor: tanh(A3 relu(A2 relu(A1 [AvgL1Norm(A0 s), z])))
                let Some((head, tail)) = cat.split_at_mut_checked(h) else {
                    return Action::default();
                };
                layer(&l[3], obs, head);
                math::avg_l1_norm(head);
                tail.copy_from_slice_checked(z);
                layer(&l[4], cat, a);
                relu(a);
                layer(&l[5], a, b);
                relu(b);
                layer(&l[6], b, out);
                out
            }
        };
        let out = match out.get_mut(..m) {
            Some(o) => o,
            None => return Action::default(),
        };
        tanh(out);
        let mut normalized = [0.0f32; 2];
        for (n, &o) in normalized.iter_mut().zip(out.iter()) {
            *n = if o.is_finite() { clamp_unit(o) } else { 0.0 };
        }
        if normalized.iter().any(|v| !v.is_finite()) {
            normalized = [0.0; 2];
        }
        Action {
            normalized,
            velocity: self.obs_spec.bounds.scale(normalized),
        }
    }
}

/// A layer if present (always, after validation).
#[inline(always)]
fn layer(l: &Option<DenseLayer<'_>>, x: &[f32], y: &mut [f32]) {
    if let Some(l) = l {
        dense(l, x, y);
    }
}

/// `copy_from_slice` without its length panic.
trait CopyChecked {
    fn copy_from_slice_checked(&mut self, src: &[f32]);
}

impl CopyChecked for [f32] {
    #[inline(always)]
    fn copy_from_slice_checked(&mut self, src: &[f32]) {
        for (d, &s) in self.iter_mut().zip(src) {
            *d = s;
        }
    }
}

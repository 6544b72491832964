//! Export of a trained agent's inference layers (encoder + actor) as a weight file.

use itd3_core::weights::{encode, LayerParams};
use itd3_core::{Arch, Encoding, ModelSpec, ObsSpec, WeightError};

use crate::itd3::Itd3;
use crate::nn::Linear;
use crate::td3::Td3;

/// An agent whose policy can be written as a weight file.
pub trait Exportable {
    /// The inference model's widths.
    fn model_spec(&self) -> ModelSpec;
    /// The inference layers in weight-file order, each with the buffer holding it.
    fn inference_layers(&self) -> Vec<(Linear, &[f32])>;
}

impl Exportable for Td3 {
    fn model_spec(&self) -> ModelSpec {
        let a = self.actor_net();
        let h = self.config().hidden;
        ModelSpec {
            arch: Arch::Td3,
            obs_dim: a.in_dim(),
            act_dim: a.out_dim(),
            hidden: h,
            latent: h,
        }
    }

    fn inference_layers(&self) -> Vec<(Linear, &[f32])> {
        self.actor_net()
            .layers
            .iter()
            .map(|l| (*l, self.actor.params.as_slice()))
            .collect()
    }
}

impl Exportable for Itd3 {
    fn model_spec(&self) -> ModelSpec {
        let c = self.config();
        ModelSpec {
            arch: Arch::Itd3,
            obs_dim: self.actor_net.l0.inp,
            act_dim: self.actor_net.l3.out,
            hidden: c.td3.hidden,
            latent: c.latent,
        }
    }

    fn inference_layers(&self) -> Vec<(Linear, &[f32])> {
        Itd3::inference_layers(self)
    }
}

/// Encodes the agent's policy for `obs` in the given encoding.
pub fn weight_file(
    agent: &impl Exportable,
    obs: &ObsSpec,
    encoding: Encoding,
) -> Result<Vec<u8>, WeightError> {
    let layers = agent.inference_layers();
    let params: Vec<LayerParams<'_>> = layers
        .iter()
        .map(|(l, p)| LayerParams {
            weight: l.weight(p),
            bias: l.bias(p),
        })
        .collect();
    encode(&agent.model_spec(), obs, encoding, &params)
}

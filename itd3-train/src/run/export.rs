//! Export of a trained agent's inference layers (encoder + actor) as a weight file.

use itd3_core::weights::{encode, LayerParams, LayerWeights};
use itd3_core::{Arch, Encoding, ModelSpec, ObsSpec, WeightError, WeightFile};

use crate::nn::Linear;
use crate::rl::agent::Policy;
use crate::rl::core::Recurrence;
use crate::rl::itd3::{Itd3, Itd3Config};
use crate::rl::td3::{Td3, Td3Config};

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
        let (h, r) = (self.config().hidden, self.config().recurrent_units);
        ModelSpec {
            arch: Arch::Td3,
            obs_dim: a.in_dim() - r,
            act_dim: a.out_dim(),
            hidden: h,
            latent: h,
            recurrent: r,
        }
    }

    fn inference_layers(&self) -> Vec<(Linear, &[f32])> {
        let mut layers: Vec<(Linear, &[f32])> = self
            .actor_net()
            .layers
            .iter()
            .map(|l| (*l, self.actor.params.as_slice()))
            .collect();
        layers.extend(memory_layers(self.recurrence.as_ref()));
        layers
    }
}

impl Exportable for Itd3 {
    fn model_spec(&self) -> ModelSpec {
        let c = self.config();
        let r = c.td3.recurrent_units;
        ModelSpec {
            arch: Arch::Itd3,
            obs_dim: self.nets.actor.l0.inp - r,
            act_dim: self.nets.actor.l3.out,
            hidden: c.td3.hidden,
            latent: c.latent,
            recurrent: r,
        }
    }

    fn inference_layers(&self) -> Vec<(Linear, &[f32])> {
        let mut layers = Itd3::inference_layers(self);
        layers.extend(memory_layers(self.recurrence.as_ref()));
        layers
    }
}

/// A learned memory's layers in weight-file order (input, then recurrent; gates z, r, n in
/// that order of rows), after the actor's; none without a memory.
fn memory_layers(r: Option<&Recurrence>) -> Vec<(Linear, &[f32])> {
    r.map_or_else(Vec::new, |r| {
        let (gru, p) = (r.memory.gru, r.net.params.as_slice());
        vec![(gru.input, p), (gru.recurrent, p)]
    })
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

/// The trainer's own networks rebuilt from a weight file (int8 weights dequantised as
/// `q · scale`): the reference the parity tests hold the runtime to, file by file.
pub fn policy_from_file(bytes: &[u8]) -> Result<Box<dyn Policy + Send>, WeightError> {
    let file = WeightFile::decode(bytes)?;
    let m = file.header.model;
    let td3 = Td3Config {
        hidden: m.hidden,
        batch_size: 1,
        recurrent_units: m.recurrent,
        ..Td3Config::default()
    };
    // copies layer `i` of the file into `layer`'s place in `p`
    let fill = |i: usize, layer: &Linear, p: &mut [f32]| -> Result<(), WeightError> {
        let d = file.layer(i).ok_or(WeightError::InvalidSpec)?;
        let (inp, out) = (layer.inp, layer.out);
        let w = &mut p[layer.offset..layer.offset + out * inp];
        match d.weights {
            LayerWeights::F32(src) => w.copy_from_slice(src),
            LayerWeights::Int8 { values, scales } => {
                let rows = values.chunks_exact(inp).zip(scales);
                for (row, (q, &scale)) in w.chunks_exact_mut(inp).zip(rows) {
                    for (dst, &q) in row.iter_mut().zip(q) {
                        *dst = q as f32 * scale;
                    }
                }
            }
        }
        p[layer.offset + out * inp..layer.offset + out * inp + out].copy_from_slice(d.bias);
        Ok(())
    };
    Ok(match m.arch {
        Arch::Td3 => {
            let mut a = Td3::new(m.obs_dim, m.act_dim, td3, 0, 1);
            let layers = a.actor_net().layers.clone();
            for (i, l) in layers.iter().enumerate() {
                fill(i, l, &mut a.actor.params)?;
            }
            fill_memory(&mut a.recurrence, layers.len(), fill)?;
            Box::new(a)
        }
        Arch::Itd3 => {
            let cfg = Itd3Config {
                td3,
                latent: m.latent,
                ..Itd3Config::default()
            };
            let mut a = Itd3::new(m.obs_dim, m.act_dim, cfg, 0, 1);
            let e = a.nets.ep.encoder;
            if let Some(ep) = &mut a.latent {
                for (i, l) in [e.l1, e.l2, e.l3].iter().enumerate() {
                    fill(i, l, &mut ep.params)?;
                }
            }
            for (i, l) in a.nets.actor.layers().iter().enumerate() {
                fill(3 + i, l, &mut a.actor.params)?;
            }
            fill_memory(&mut a.recurrence, 7, fill)?;
            Box::new(a)
        }
    })
}

/// Copies a file's memory layers, from layer `first` on, into a rebuilt learner's memory.
fn fill_memory(
    r: &mut Option<Recurrence>,
    first: usize,
    fill: impl Fn(usize, &Linear, &mut [f32]) -> Result<(), WeightError>,
) -> Result<(), WeightError> {
    if let Some(r) = r {
        let gru = r.memory.gru;
        fill(first, &gru.input, &mut r.net.params)?;
        fill(first + 1, &gru.recurrent, &mut r.net.params)?;
    }
    Ok(())
}

//! Where each layer's parameters live in a network's flat buffer, and their initialisation.

use rand::Rng;

use super::{Linear, Real};

/// Hands out consecutive ranges of one flat parameter buffer to layers.
#[derive(Clone, Debug, Default)]
pub struct ParamLayout {
    len: usize,
}

impl ParamLayout {
    /// An empty layout.
    pub fn new() -> Self {
        Self::default()
    }

    /// Reserves a dense layer `inp → out` (weights then bias).
    pub fn linear(&mut self, inp: usize, out: usize) -> Linear {
        let layer = Linear {
            inp,
            out,
            offset: self.len,
        };
        self.len += out * inp + out;
        layer
    }

    /// Total parameters reserved.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True if nothing was reserved.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// PyTorch's default `nn.Linear` initialisation, as TD3 and TD7 use it: weights and biases
/// uniform in `±1/√in`.
pub fn init_linear<T: Real>(layer: &Linear, params: &mut [T], rng: &mut impl Rng) {
    let bound = 1.0 / (layer.inp as f64).sqrt();
    for p in &mut params[layer.offset..layer.offset + layer.params()] {
        *p = T::of(rng.random_range(-bound..bound));
    }
}

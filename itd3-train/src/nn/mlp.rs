//! A ReLU multilayer perceptron: TD3's actor (tanh output) and critics (linear output).

use faer::Par;
use rand::Rng;

use super::params::init_linear;
use super::{
    relu_backward, relu_forward, tanh_backward, tanh_forward, tanh_saturation_penalty_backward,
    Linear, ParamLayout, Real,
};

/// What the last layer's output goes through.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputActivation {
    /// Nothing (a critic's Q value).
    Identity,
    /// tanh (an actor's action in `[-1, 1]`).
    Tanh,
}

/// Dense layers with ReLU between them.
#[derive(Clone, Debug)]
pub struct Mlp {
    /// The layers, input first.
    pub layers: Vec<Linear>,
    /// The last layer's activation.
    pub output: OutputActivation,
}

/// Activations an [`Mlp`] keeps for its backward pass, and their gradients, for a fixed batch.
#[derive(Clone, Debug)]
pub struct MlpTape<T> {
    rows: usize,
    /// Post-activation output of every layer: `(B, width_l)`.
    acts: Vec<Vec<T>>,
    /// Gradient with respect to every entry of `acts`.
    dacts: Vec<Vec<T>>,
}

impl<T: Real> MlpTape<T> {
    /// Buffers for `rows` samples.
    pub fn new(mlp: &Mlp, rows: usize) -> Self {
        let bufs = || {
            mlp.layers
                .iter()
                .map(|l| vec![T::ZERO; rows * l.out])
                .collect()
        };
        Self {
            rows,
            acts: bufs(),
            dacts: bufs(),
        }
    }

    /// Batch size.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The network's output `(B, out)` from the latest forward pass.
    pub fn output(&self) -> &[T] {
        self.acts.last().map(Vec::as_slice).unwrap_or(&[])
    }
}

impl Mlp {
    /// Reserves `widths[0] → widths[1] → … → widths[last]` in `layout`.
    pub fn new(layout: &mut ParamLayout, widths: &[usize], output: OutputActivation) -> Self {
        let layers = widths
            .windows(2)
            .map(|w| layout.linear(w[0], w[1]))
            .collect();
        Self { layers, output }
    }

    /// Input features.
    pub fn in_dim(&self) -> usize {
        self.layers[0].inp
    }

    /// Output features.
    pub fn out_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].out
    }

    /// PyTorch-default initialisation of every layer.
    pub fn init<T: Real>(&self, p: &mut [T], rng: &mut impl Rng) {
        for l in &self.layers {
            init_linear(l, p, rng);
        }
    }

    /// Forward pass of `x: (B, in)` into the tape.
    pub fn forward<T: Real>(&self, p: &[T], x: &[T], tape: &mut MlpTape<T>, par: Par) {
        let rows = tape.rows;
        let last = self.layers.len() - 1;
        for (l, layer) in self.layers.iter().enumerate() {
            let (before, rest) = tape.acts.split_at_mut(l);
            let input = if l == 0 { x } else { &before[l - 1] };
            let y = &mut rest[0];
            layer.forward(p, input, y, rows, par);
            if l < last {
                relu_forward(y);
            } else if self.output == OutputActivation::Tanh {
                tanh_forward(y);
            }
        }
    }

    /// Backward pass for `dout = ∂L/∂output`: adds parameter gradients into `g` (if given) and
    /// `∂L/∂x` into `dx` (if given). `x` and the tape must be those of the forward pass.
    #[allow(clippy::too_many_arguments)]
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        g: Option<&mut [T]>,
        x: &[T],
        tape: &mut MlpTape<T>,
        dout: &[T],
        dx: Option<&mut [T]>,
        par: Par,
    ) {
        self.backward_with_penalty(p, g, x, tape, dout, T::ZERO, dx, par);
    }

    /// [`Self::backward`] for a loss that also holds the saturation penalty `c Σ u²` on the
    /// pre-tanh outputs `u` (a tanh output only; `c = 0` is the plain backward pass).
    #[allow(clippy::too_many_arguments)]
    pub fn backward_with_penalty<T: Real>(
        &self,
        p: &[T],
        mut g: Option<&mut [T]>,
        x: &[T],
        tape: &mut MlpTape<T>,
        dout: &[T],
        c: T,
        dx: Option<&mut [T]>,
        par: Par,
    ) {
        let rows = tape.rows;
        let last = self.layers.len() - 1;
        // differentiates the output activation
        let dlast = &mut tape.dacts[last];
        let n = dlast.len();
        dlast.copy_from_slice(&dout[..n]);
        if self.output == OutputActivation::Tanh {
            tanh_backward(&tape.acts[last], dlast);
            if c != T::ZERO {
                tanh_saturation_penalty_backward(&tape.acts[last], dlast, c);
            }
        }
        let mut dx = dx;
        for l in (0..self.layers.len()).rev() {
            let layer = &self.layers[l];
            if l == 0 {
                layer.backward(p, g.as_deref_mut(), x, &tape.dacts[0], dx.take(), rows, par);
            } else {
                let (lower, upper) = tape.dacts.split_at_mut(l);
                let dinput = &mut lower[l - 1];
                dinput.fill(T::ZERO);
                layer.backward(
                    p,
                    g.as_deref_mut(),
                    &tape.acts[l - 1],
                    &upper[0],
                    Some(dinput),
                    rows,
                    par,
                );
                // differentiates the ReLU after layer l − 1
                relu_backward(&tape.acts[l - 1], dinput);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::{assert_gradients_close, numeric_gradient, random_vec};
    use rand::rngs::StdRng;
    use rand::SeedableRng;

    fn check_whole_network(output: OutputActivation) {
        let mut rng = StdRng::seed_from_u64(3);
        let mut layout = ParamLayout::new();
        let mlp = Mlp::new(&mut layout, &[6, 16, 12, 3], output);
        let mut p = vec![0.0; layout.len()];
        mlp.init(&mut p, &mut rng);
        let rows = 5;
        let x = random_vec(&mut rng, rows * 6);
        let c = random_vec(&mut rng, rows * 3);
        let loss = |p: &[f64], x: &[f64]| {
            let mut tape = MlpTape::new(&mlp, rows);
            mlp.forward(p, x, &mut tape, Par::Seq);
            tape.output()
                .iter()
                .zip(&c)
                .map(|(a, b)| a * b)
                .sum::<f64>()
        };
        let mut tape = MlpTape::new(&mlp, rows);
        mlp.forward(&p, &x, &mut tape, Par::Seq);
        let mut g = vec![0.0; layout.len()];
        let mut dx = vec![0.0; x.len()];
        mlp.backward(&p, Some(&mut g), &x, &mut tape, &c, Some(&mut dx), Par::Seq);
        assert_gradients_close("mlp params", &g, &numeric_gradient(&p, |p| loss(p, &x)));
        assert_gradients_close("mlp input", &dx, &numeric_gradient(&x, |x| loss(&p, x)));
    }

    #[test]
    fn actor_shaped_network_gradient() {
        check_whole_network(OutputActivation::Tanh);
    }

    #[test]
    fn critic_shaped_network_gradient() {
        check_whole_network(OutputActivation::Identity);
    }
}

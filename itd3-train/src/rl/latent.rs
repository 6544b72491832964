//! ITD3's networks (docs/design.md §4), each an explicit forward/backward pair over a flat parameter
//! buffer, generic over f32/f64 so the whole-network gradients are checked in f64.
//!
//! - [`Encoder`] `E: s → h → h → d`, ReLU, then AvgL1Norm: `z_s`. Layers W1, W2, W3.
//! - [`Predictor`] `P: [z_s ; a] → W4 → ReLU → W2 → ReLU → W5 = ẑ`. W2 (weights and bias) is
//!   the encoder's second layer: the predictor "shares weights with the encoder beyond the first
//!   layer", "shares the encoder's second-layer weights (W2)" and "still has its own final
//!   layer"; this reading satisfies all three. Both uses add into W2's gradient.
//! - [`LatentActor`] `[AvgL1Norm(s → h), z_s] → h → h → m`, tanh.
//! - [`LatentCritic`] `[AvgL1Norm([s, a] → h), z_s, z_sa] → h → h → 1`.
//!
//! Activations are column-major `(B, features)` as everywhere in [`crate::nn`], so the
//! concatenations are contiguous column blocks of one buffer.

use faer::Par;
use rand::Rng;

use crate::nn::{
    init_linear, relu_backward, relu_forward, tanh_backward, tanh_forward,
    tanh_saturation_penalty_backward, AvgL1Norm, Linear, ParamLayout, Real,
};

fn zeros<T: Real>(n: usize) -> Vec<T> {
    vec![T::ZERO; n]
}

/// The encoder `E` (layers W1, W2, W3 of the encoder/predictor buffer).
#[derive(Clone, Copy, Debug)]
pub struct Encoder {
    /// W1: `s → h`.
    pub l1: Linear,
    /// W2: `h → h`, shared with the predictor.
    pub l2: Linear,
    /// W3: `h → d`.
    pub l3: Linear,
}

/// The predictor `P` (W4, the shared W2, W5).
#[derive(Clone, Copy, Debug)]
pub struct Predictor {
    /// W4: `d + m → h`.
    pub l4: Linear,
    /// W2: the encoder's second layer.
    pub l2: Linear,
    /// W5: `h → d`.
    pub l5: Linear,
}

/// The encoder and predictor in one parameter buffer (one optimiser, one target copy).
#[derive(Clone, Copy, Debug)]
pub struct EncoderPredictor {
    /// `E`.
    pub encoder: Encoder,
    /// `P`.
    pub predictor: Predictor,
    /// Parameters in the shared buffer.
    pub params: usize,
}

impl EncoderPredictor {
    /// Lays out W1, W2, W3, W4, W5.
    pub fn new(obs: usize, act: usize, hidden: usize, latent: usize) -> Self {
        let mut l = ParamLayout::new();
        let (l1, l2, l3) = (
            l.linear(obs, hidden),
            l.linear(hidden, hidden),
            l.linear(hidden, latent),
        );
        let (l4, l5) = (l.linear(latent + act, hidden), l.linear(hidden, latent));
        Self {
            encoder: Encoder { l1, l2, l3 },
            predictor: Predictor { l4, l2, l5 },
            params: l.len(),
        }
    }

    /// PyTorch-default initialisation of W1…W5.
    pub fn init<T: Real>(&self, p: &mut [T], rng: &mut impl Rng) {
        let (e, pr) = (&self.encoder, &self.predictor);
        for layer in [&e.l1, &e.l2, &e.l3, &pr.l4, &pr.l5] {
            init_linear(layer, p, rng);
        }
    }
}

/// Activations of one encoder pass.
#[derive(Clone, Debug)]
pub struct EncoderTape<T> {
    rows: usize,
    h1: Vec<T>,
    h2: Vec<T>,
    /// `z_s`: `(B, d)`.
    pub z: Vec<T>,
    den: Vec<T>,
    dh1: Vec<T>,
    dh2: Vec<T>,
    dz: Vec<T>,
    scratch: Vec<T>,
}

impl<T: Real> EncoderTape<T> {
    /// Buffers for `rows` samples.
    pub fn new(e: &Encoder, rows: usize) -> Self {
        let (h, d) = (e.l1.out, e.l3.out);
        Self {
            rows,
            h1: zeros(rows * h),
            h2: zeros(rows * h),
            z: zeros(rows * d),
            den: zeros(rows),
            dh1: zeros(rows * h),
            dh2: zeros(rows * h),
            dz: zeros(rows * d),
            scratch: zeros(rows),
        }
    }
}

impl Encoder {
    /// `z = AvgL1Norm(W3 relu(W2 relu(W1 s)))`.
    // s: (B, n) → tape.z: (B, d)
    pub fn forward<T: Real>(&self, p: &[T], s: &[T], t: &mut EncoderTape<T>, par: Par) {
        let b = t.rows;
        self.l1.forward(p, s, &mut t.h1, b, par);
        relu_forward(&mut t.h1);
        self.l2.forward(p, &t.h1, &mut t.h2, b, par);
        relu_forward(&mut t.h2);
        self.l3.forward(p, &t.h2, &mut t.z, b, par);
        AvgL1Norm::forward(&mut t.z, b, &mut t.den);
    }

    /// Adds parameter gradients for `dz = ∂L/∂z` into `g`.
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        g: &mut [T],
        s: &[T],
        t: &mut EncoderTape<T>,
        dz: &[T],
        par: Par,
    ) {
        let b = t.rows;
        // differentiates z = AvgL1Norm(·)
        t.dz.fill(T::ZERO);
        AvgL1Norm::backward(&t.z, &t.den, dz, &mut t.dz, b, &mut t.scratch);
        // differentiates W3
        t.dh2.fill(T::ZERO);
        self.l3
            .backward(p, Some(g), &t.h2, &t.dz, Some(&mut t.dh2), b, par);
        relu_backward(&t.h2, &mut t.dh2);
        // differentiates W2 (its encoder use)
        t.dh1.fill(T::ZERO);
        self.l2
            .backward(p, Some(g), &t.h1, &t.dh2, Some(&mut t.dh1), b, par);
        relu_backward(&t.h1, &mut t.dh1);
        // differentiates W1
        self.l1.backward(p, Some(g), s, &t.dh1, None, b, par);
    }
}

/// Activations of one predictor pass.
#[derive(Clone, Debug)]
pub struct PredictorTape<T> {
    rows: usize,
    /// `[z ; a]`: `(B, d + m)`.
    input: Vec<T>,
    g1: Vec<T>,
    g2: Vec<T>,
    /// `ẑ`: `(B, d)`.
    pub out: Vec<T>,
    dg1: Vec<T>,
    dg2: Vec<T>,
    /// `∂L/∂[z ; a]` after a backward pass that asked for it.
    pub dinput: Vec<T>,
}

impl<T: Real> PredictorTape<T> {
    /// Buffers for `rows` samples.
    pub fn new(pr: &Predictor, rows: usize) -> Self {
        let (h, d, dm) = (pr.l4.out, pr.l5.out, pr.l4.inp);
        Self {
            rows,
            input: zeros(rows * dm),
            g1: zeros(rows * h),
            g2: zeros(rows * h),
            out: zeros(rows * d),
            dg1: zeros(rows * h),
            dg2: zeros(rows * h),
            dinput: zeros(rows * dm),
        }
    }
}

impl Predictor {
    /// `ẑ = W5 relu(W2 relu(W4 [z ; a]))`.
    // z: (B, d), a: (B, m) → tape.out: (B, d)
    pub fn forward<T: Real>(&self, p: &[T], z: &[T], a: &[T], t: &mut PredictorTape<T>, par: Par) {
        let b = t.rows;
        let (zpart, apart) = t.input.split_at_mut(z.len());
        zpart.copy_from_slice(z);
        apart.copy_from_slice(a);
        self.l4.forward(p, &t.input, &mut t.g1, b, par);
        relu_forward(&mut t.g1);
        self.l2.forward(p, &t.g1, &mut t.g2, b, par);
        relu_forward(&mut t.g2);
        self.l5.forward(p, &t.g2, &mut t.out, b, par);
    }

    /// For `dout = ∂L/∂ẑ`: adds parameter gradients into `g` (if given; W2's add to the
    /// encoder's), and writes `∂L/∂[z ; a]` into `tape.dinput` for the input features
    /// `inputs` (`0..d`: z, `d..d + m`: a), zero elsewhere.
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        mut g: Option<&mut [T]>,
        t: &mut PredictorTape<T>,
        dout: &[T],
        inputs: std::ops::Range<usize>,
        par: Par,
    ) {
        let b = t.rows;
        // differentiates W5
        t.dg2.fill(T::ZERO);
        self.l5
            .backward(p, g.as_deref_mut(), &t.g2, dout, Some(&mut t.dg2), b, par);
        relu_backward(&t.g2, &mut t.dg2);
        // differentiates W2 (its predictor use)
        t.dg1.fill(T::ZERO);
        self.l2
            .backward(p, g.as_deref_mut(), &t.g1, &t.dg2, Some(&mut t.dg1), b, par);
        relu_backward(&t.g1, &mut t.dg1);
        // differentiates W4
        self.l4.backward(p, g, &t.input, &t.dg1, None, b, par);
        t.dinput.fill(T::ZERO);
        self.l4
            .input_gradient(p, &t.dg1, &mut t.dinput, inputs, b, par);
    }
}

/// The actor `[AvgL1Norm(A0 s), z_s] → A1 → A2 → A3`, tanh.
#[derive(Clone, Copy, Debug)]
pub struct LatentActor {
    /// A0: `n → h`.
    pub l0: Linear,
    /// A1: `h + d → h`.
    pub l1: Linear,
    /// A2: `h → h`.
    pub l2: Linear,
    /// A3: `h → m`.
    pub l3: Linear,
    /// Parameters.
    pub params: usize,
}

/// Activations of one actor pass.
#[derive(Clone, Debug)]
pub struct ActorTape<T> {
    rows: usize,
    /// `[AvgL1Norm(A0 s), z]`: `(B, h + d)`.
    cat: Vec<T>,
    den: Vec<T>,
    x1: Vec<T>,
    x2: Vec<T>,
    /// The action `(B, m)`.
    pub out: Vec<T>,
    dcat: Vec<T>,
    dx1: Vec<T>,
    dx2: Vec<T>,
    dout: Vec<T>,
    dhead: Vec<T>,
    scratch: Vec<T>,
}

impl<T: Real> ActorTape<T> {
    /// Buffers for `rows` samples.
    pub fn new(a: &LatentActor, rows: usize) -> Self {
        let (h, hd, m) = (a.l0.out, a.l1.inp, a.l3.out);
        Self {
            rows,
            cat: zeros(rows * hd),
            den: zeros(rows),
            x1: zeros(rows * h),
            x2: zeros(rows * h),
            out: zeros(rows * m),
            dcat: zeros(rows * hd),
            dx1: zeros(rows * h),
            dx2: zeros(rows * h),
            dout: zeros(rows * m),
            dhead: zeros(rows * h),
            scratch: zeros(rows),
        }
    }
}

impl LatentActor {
    /// Lays out A0…A3.
    pub fn new(obs: usize, act: usize, hidden: usize, latent: usize) -> Self {
        let mut l = ParamLayout::new();
        let (l0, l1) = (l.linear(obs, hidden), l.linear(hidden + latent, hidden));
        let (l2, l3) = (l.linear(hidden, hidden), l.linear(hidden, act));
        Self {
            l0,
            l1,
            l2,
            l3,
            params: l.len(),
        }
    }

    /// The layers in weight-file order (`actor.l0` … `actor.l3`).
    pub fn layers(&self) -> [Linear; 4] {
        [self.l0, self.l1, self.l2, self.l3]
    }

    /// PyTorch-default initialisation.
    pub fn init<T: Real>(&self, p: &mut [T], rng: &mut impl Rng) {
        for layer in self.layers() {
            init_linear(&layer, p, rng);
        }
    }

    /// `a = tanh(A3 relu(A2 relu(A1 [AvgL1Norm(A0 s), z])))`.
    // s: (B, n), z: (B, d) → tape.out: (B, m)
    pub fn forward<T: Real>(&self, p: &[T], s: &[T], z: &[T], t: &mut ActorTape<T>, par: Par) {
        let b = t.rows;
        let (head, zpart) = t.cat.split_at_mut(b * self.l0.out);
        self.l0.forward(p, s, head, b, par);
        AvgL1Norm::forward(head, b, &mut t.den);
        zpart.copy_from_slice(z);
        self.l1.forward(p, &t.cat, &mut t.x1, b, par);
        relu_forward(&mut t.x1);
        self.l2.forward(p, &t.x1, &mut t.x2, b, par);
        relu_forward(&mut t.x2);
        self.l3.forward(p, &t.x2, &mut t.out, b, par);
        tanh_forward(&mut t.out);
    }

    /// Adds parameter gradients for `dout = ∂L/∂a`, plus the saturation penalty `c Σ u²` on the
    /// pre-tanh outputs `u` (`c = 0`: none), into `g`, and `∂L/∂s` into `ds` if given (no
    /// gradient reaches `z`: the actor never trains the encoder).
    #[allow(clippy::too_many_arguments)]
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        g: &mut [T],
        s: &[T],
        t: &mut ActorTape<T>,
        dout: &[T],
        c: T,
        ds: Option<&mut [T]>,
        par: Par,
    ) {
        let b = t.rows;
        // differentiates tanh and A3
        t.dout.copy_from_slice(dout);
        tanh_backward(&t.out, &mut t.dout);
        if c != T::ZERO {
            tanh_saturation_penalty_backward(&t.out, &mut t.dout, c);
        }
        t.dx2.fill(T::ZERO);
        self.l3
            .backward(p, Some(g), &t.x2, &t.dout, Some(&mut t.dx2), b, par);
        relu_backward(&t.x2, &mut t.dx2);
        // differentiates A2
        t.dx1.fill(T::ZERO);
        self.l2
            .backward(p, Some(g), &t.x1, &t.dx2, Some(&mut t.dx1), b, par);
        relu_backward(&t.x1, &mut t.dx1);
        // differentiates A1; only the AvgL1Norm head of its input needs a gradient
        let h = self.l0.out;
        t.dcat.fill(T::ZERO);
        self.l1.backward(p, Some(g), &t.cat, &t.dx1, None, b, par);
        self.l1.input_gradient(p, &t.dx1, &mut t.dcat, 0..h, b, par);
        t.dhead.fill(T::ZERO);
        AvgL1Norm::backward(
            &t.cat[..b * h],
            &t.den,
            &t.dcat[..b * h],
            &mut t.dhead,
            b,
            &mut t.scratch,
        );
        // differentiates A0
        self.l0.backward(p, Some(g), s, &t.dhead, ds, b, par);
    }
}

/// A critic `[AvgL1Norm(Q0 [s, a]), z_s, z_sa] → Q1 → Q2 → Q3`.
#[derive(Clone, Copy, Debug)]
pub struct LatentCritic {
    /// Q0: `n + m → h`.
    pub l0: Linear,
    /// Q1: `h + 2d → h`.
    pub l1: Linear,
    /// Q2: `h → h`.
    pub l2: Linear,
    /// Q3: `h → 1`.
    pub l3: Linear,
    /// Parameters.
    pub params: usize,
}

/// Activations of one critic pass.
#[derive(Clone, Debug)]
pub struct CriticTape<T> {
    rows: usize,
    /// `[s, a]`: `(B, n + m)`.
    pub sa: Vec<T>,
    /// `[AvgL1Norm(Q0 sa), z_s, z_sa]`: `(B, h + 2d)`.
    cat: Vec<T>,
    den: Vec<T>,
    x1: Vec<T>,
    x2: Vec<T>,
    /// `Q`: `(B)`.
    pub q: Vec<T>,
    dcat: Vec<T>,
    dx1: Vec<T>,
    dx2: Vec<T>,
    dhead: Vec<T>,
    /// `∂L/∂[s, a]` after a backward pass that asked for input gradients.
    pub dsa: Vec<T>,
    scratch: Vec<T>,
}

impl<T: Real> CriticTape<T> {
    /// Buffers for `rows` samples.
    pub fn new(c: &LatentCritic, rows: usize) -> Self {
        let (h, cat, nm) = (c.l0.out, c.l1.inp, c.l0.inp);
        Self {
            rows,
            sa: zeros(rows * nm),
            cat: zeros(rows * cat),
            den: zeros(rows),
            x1: zeros(rows * h),
            x2: zeros(rows * h),
            q: zeros(rows),
            dcat: zeros(rows * cat),
            dx1: zeros(rows * h),
            dx2: zeros(rows * h),
            dhead: zeros(rows * h),
            dsa: zeros(rows * nm),
            scratch: zeros(rows),
        }
    }

    /// `∂L/∂z_sa` after a backward pass that asked for input gradients: `(B, d)`.
    pub fn dzsa(&self) -> &[T] {
        let d = (self.cat.len() / self.rows - self.dhead.len() / self.rows) / 2;
        &self.dcat[self.dcat.len() - self.rows * d..]
    }
}

impl LatentCritic {
    /// Lays out Q0…Q3.
    pub fn new(obs: usize, act: usize, hidden: usize, latent: usize) -> Self {
        let mut l = ParamLayout::new();
        let (l0, l1) = (
            l.linear(obs + act, hidden),
            l.linear(hidden + 2 * latent, hidden),
        );
        let (l2, l3) = (l.linear(hidden, hidden), l.linear(hidden, 1));
        Self {
            l0,
            l1,
            l2,
            l3,
            params: l.len(),
        }
    }

    /// PyTorch-default initialisation.
    pub fn init<T: Real>(&self, p: &mut [T], rng: &mut impl Rng) {
        for layer in [&self.l0, &self.l1, &self.l2, &self.l3] {
            init_linear(layer, p, rng);
        }
    }

    /// `Q = Q3 relu(Q2 relu(Q1 [AvgL1Norm(Q0 [s, a]), z_s, z_sa]))`.
    // s: (B, n), a: (B, m), zs, zsa: (B, d) → tape.q: (B)
    #[allow(clippy::too_many_arguments)]
    pub fn forward<T: Real>(
        &self,
        p: &[T],
        s: &[T],
        a: &[T],
        zs: &[T],
        zsa: &[T],
        t: &mut CriticTape<T>,
        par: Par,
    ) {
        let b = t.rows;
        let (sp, ap) = t.sa.split_at_mut(s.len());
        sp.copy_from_slice(s);
        ap.copy_from_slice(a);
        let (head, rest) = t.cat.split_at_mut(b * self.l0.out);
        self.l0.forward(p, &t.sa, head, b, par);
        AvgL1Norm::forward(head, b, &mut t.den);
        let (zs_part, zsa_part) = rest.split_at_mut(zs.len());
        zs_part.copy_from_slice(zs);
        zsa_part.copy_from_slice(zsa);
        self.l1.forward(p, &t.cat, &mut t.x1, b, par);
        relu_forward(&mut t.x1);
        self.l2.forward(p, &t.x1, &mut t.x2, b, par);
        relu_forward(&mut t.x2);
        self.l3.forward(p, &t.x2, &mut t.q, b, par);
    }

    /// For `dq = ∂L/∂Q`: adds parameter gradients into `g` (if given) and, if `want_inputs`,
    /// leaves `∂L/∂[s, a]` in `tape.dsa` and `∂L/∂z_sa` in `tape.dzsa()`.
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        mut g: Option<&mut [T]>,
        t: &mut CriticTape<T>,
        dq: &[T],
        want_inputs: bool,
        par: Par,
    ) {
        let b = t.rows;
        // differentiates Q3, Q2
        t.dx2.fill(T::ZERO);
        self.l3
            .backward(p, g.as_deref_mut(), &t.x2, dq, Some(&mut t.dx2), b, par);
        relu_backward(&t.x2, &mut t.dx2);
        t.dx1.fill(T::ZERO);
        self.l2
            .backward(p, g.as_deref_mut(), &t.x1, &t.dx2, Some(&mut t.dx1), b, par);
        relu_backward(&t.x1, &mut t.dx1);
        // differentiates Q1: the head always needs its gradient (Q0 is trained through it),
        // z_sa only for the inputs' gradients, z_s never (the critics do not train E)
        let h = self.l0.out;
        let d = (self.l1.inp - h) / 2;
        t.dcat.fill(T::ZERO);
        self.l1
            .backward(p, g.as_deref_mut(), &t.cat, &t.dx1, None, b, par);
        self.l1.input_gradient(p, &t.dx1, &mut t.dcat, 0..h, b, par);
        if want_inputs {
            let zsa = h + d..h + 2 * d;
            self.l1.input_gradient(p, &t.dx1, &mut t.dcat, zsa, b, par);
        }
        t.dhead.fill(T::ZERO);
        AvgL1Norm::backward(
            &t.cat[..b * h],
            &t.den,
            &t.dcat[..b * h],
            &mut t.dhead,
            b,
            &mut t.scratch,
        );
        // differentiates Q0
        let dsa = if want_inputs {
            t.dsa.fill(T::ZERO);
            Some(t.dsa.as_mut_slice())
        } else {
            None
        };
        self.l0.backward(p, g, &t.sa, &t.dhead, dsa, b, par);
    }
}

#[cfg(test)]
mod tests;

//! A gated recurrent unit (Cho et al., 2014) unrolled over a sequence, and its backward pass
//! through time: the cell a learned memory of the policy is built from (docs/design.md §1).
//!
//! Per step, for a batch of `B` sequences, with PyTorch's gate order and biases:
//!
//! ```text
//! z  = σ(x W_zᵀ + b_z + h U_zᵀ + c_z)          update gate
//! r  = σ(x W_rᵀ + b_r + h U_rᵀ + c_r)          reset gate
//! n  = tanh(x W_nᵀ + b_n + r ⊙ (h U_nᵀ + c_n))  candidate
//! h' = (1 − z) ⊙ n + z ⊙ h
//! ```
//!
//! Layout: the inputs of all `T` steps are one column-major `(T·B, IN)` matrix whose row
//! `t·B + b` is step `t` of sequence `b`, so the input product `x Wᵀ` of the whole sequence is a
//! single matmul; the hidden states are `T` consecutive `(B, H)` blocks, step `t`'s output
//! being block `t`. `W = [W_z; W_r; W_n]` is one [`Linear`] `IN → 3H`, `U` another `H → 3H`.
//! `σ` and `tanh` are computed from `e^(−|a|)` ([`Real::kernel_exp`]), so the gate loops
//! vectorise (`cargo bench -p itd3-train --bench gru`).

use faer::Par;

use super::{Linear, ParamLayout, Real};

/// A GRU cell `IN → H` whose two dense layers sit in its network's flat parameter buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Gru {
    /// `x ↦ x Wᵀ + b`, `IN → 3H` (gates z, r, n in that order).
    pub input: Linear,
    /// `h ↦ h Uᵀ + c`, `H → 3H`.
    pub recurrent: Linear,
}

/// What [`Gru::forward`] keeps for [`Gru::backward`]: the hidden states and the gates of every
/// step. Sized for at most `steps × rows` by [`Gru::tape`].
#[derive(Clone, Debug)]
pub struct GruTape<T> {
    /// Hidden state after each step: `T` blocks of `(B, H)`.
    pub h: Vec<T>,
    /// Input part of every gate's pre-activation, then (after `backward`) its gradient:
    /// `(T·B, 3H)`.
    gx: Vec<T>,
    /// Update gate, reset gate and candidate of each step: `T` blocks of `(B, 3H)`.
    gates: Vec<T>,
    /// `h U_nᵀ + c_n` of each step (the part the reset gate scales): `T` blocks of `(B, H)`.
    hn: Vec<T>,
    /// Scratch `(B, 3H)`: the recurrent product of one step, then its gradient.
    gh: Vec<T>,
}

impl Gru {
    /// Reserves a GRU `inp → hidden` in `layout`.
    pub fn new(layout: &mut ParamLayout, inp: usize, hidden: usize) -> Self {
        Self {
            input: layout.linear(inp, 3 * hidden),
            recurrent: layout.linear(hidden, 3 * hidden),
        }
    }

    /// Input features.
    pub fn inp(&self) -> usize {
        self.input.inp
    }

    /// Hidden features.
    pub fn hidden(&self) -> usize {
        self.recurrent.inp
    }

    /// Parameters of both layers.
    pub fn params(&self) -> usize {
        self.input.params() + self.recurrent.params()
    }

    /// A tape for sequences of up to `steps` steps of `rows` sequences each.
    pub fn tape<T: Real>(&self, steps: usize, rows: usize) -> GruTape<T> {
        let (h, n) = (self.hidden(), steps * rows);
        GruTape {
            h: vec![T::ZERO; n * h],
            gx: vec![T::ZERO; n * 3 * h],
            gates: vec![T::ZERO; n * 3 * h],
            hn: vec![T::ZERO; n * h],
            gh: vec![T::ZERO; rows * 3 * h],
        }
    }

    /// Runs `steps` steps from the hidden state `h0` (`(B, H)`) over the inputs `x`
    /// (`(steps·B, IN)`, see the module's layout); the states land in `tape.h`.
    #[allow(clippy::too_many_arguments)]
    pub fn forward<T: Real>(
        &self,
        p: &[T],
        x: &[T],
        h0: &[T],
        tape: &mut GruTape<T>,
        steps: usize,
        rows: usize,
        par: Par,
    ) {
        let (hid, all) = (self.hidden(), steps * rows);
        self.input.forward(p, x, &mut tape.gx, all, par);
        for t in 0..steps {
            let (before, now) = tape.h.split_at_mut(t * rows * hid);
            let prev = if t == 0 {
                &h0[..rows * hid]
            } else {
                &before[(t - 1) * rows * hid..]
            };
            self.recurrent.forward(p, prev, &mut tape.gh, rows, par);
            let gates = &mut tape.gates[t * rows * 3 * hid..(t + 1) * rows * 3 * hid];
            let (zs, rest) = gates.split_at_mut(hid * rows);
            let (rs, ns) = rest.split_at_mut(hid * rows);
            let hn = &mut tape.hn[t * rows * hid..(t + 1) * rows * hid];
            let out = &mut now[..rows * hid];
            // feature j of gate g: column g·H + j of the step's (B, 3H) blocks, and rows
            // t·B.. of that column of the whole sequence's input part
            for j in 0..hid {
                let col = |g: usize| (g * hid + j) * all + t * rows;
                let (xz, xr, xn) = (
                    &tape.gx[col(0)..][..rows],
                    &tape.gx[col(1)..][..rows],
                    &tape.gx[col(2)..][..rows],
                );
                let at = |g: usize| (g * hid + j) * rows;
                let (hz, hr, hc) = (
                    &tape.gh[at(0)..][..rows],
                    &tape.gh[at(1)..][..rows],
                    &tape.gh[at(2)..][..rows],
                );
                let k = j * rows;
                let (z, r, n) = (
                    &mut zs[k..k + rows],
                    &mut rs[k..k + rows],
                    &mut ns[k..k + rows],
                );
                let (c, o, h) = (
                    &mut hn[k..k + rows],
                    &mut out[k..k + rows],
                    &prev[k..k + rows],
                );
                for b in 0..rows {
                    z[b] = sigmoid(xz[b] + hz[b]);
                    r[b] = sigmoid(xr[b] + hr[b]);
                    c[b] = hc[b];
                    n[b] = tanh(xn[b] + r[b] * hc[b]);
                    o[b] = (T::ONE - z[b]) * n[b] + z[b] * h[b];
                }
            }
        }
    }

    /// Backpropagates through time. `dh` holds `∂L/∂h_t` of every step's output from above
    /// (`T` blocks of `(B, H)`; it is used up as scratch); adds `∂L/∂W`, `∂L/∂U` and the
    /// biases into `g`, `∂L/∂x` into `dx` and `∂L/∂h0` into `dh0` (each if given). `x`, `h0`
    /// and `tape` are what [`Self::forward`] was given and left.
    #[allow(clippy::too_many_arguments)]
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        mut g: Option<&mut [T]>,
        x: &[T],
        h0: &[T],
        tape: &mut GruTape<T>,
        dh: &mut [T],
        dx: Option<&mut [T]>,
        dh0: Option<&mut [T]>,
        steps: usize,
        rows: usize,
        par: Par,
    ) {
        let (hid, all) = (self.hidden(), steps * rows);
        let block = rows * hid;
        for t in (0..steps).rev() {
            let prev = if t == 0 {
                &h0[..block]
            } else {
                &tape.h[(t - 1) * block..t * block]
            };
            let gates = &tape.gates[t * rows * 3 * hid..(t + 1) * rows * 3 * hid];
            let hn = &tape.hn[t * block..(t + 1) * block];
            let (earlier, later) = dh.split_at_mut(t * block);
            let d_out = &mut later[..block];
            for j in 0..hid {
                let k = j * rows;
                let [xz, xr, xn] = gate_columns(&mut tape.gx, all, hid, j, t * rows, rows);
                let [hz, hr, hc] = gate_columns(&mut tape.gh, rows, hid, j, 0, rows);
                let (z, r, n) = (
                    &gates[k..k + rows],
                    &gates[(hid * rows) + k..][..rows],
                    &gates[(2 * hid * rows) + k..][..rows],
                );
                let (c, h, d) = (
                    &hn[k..k + rows],
                    &prev[k..k + rows],
                    &mut d_out[k..k + rows],
                );
                for b in 0..rows {
                    // h' = (1 − z) n + z h
                    let dz = d[b] * (h[b] - n[b]);
                    let dn = d[b] * (T::ONE - z[b]);
                    // n = tanh(a_n), a_n = gx_n + r · hn
                    let da_n = dn * (T::ONE - n[b] * n[b]);
                    let da_z = dz * z[b] * (T::ONE - z[b]);
                    let da_r = da_n * c[b] * r[b] * (T::ONE - r[b]);
                    xz[b] = da_z;
                    xr[b] = da_r;
                    xn[b] = da_n;
                    hz[b] = da_z;
                    hr[b] = da_r;
                    hc[b] = da_n * r[b];
                    // the direct path h → h' through the update gate
                    d[b] *= z[b];
                }
            }
            // through U: into its gradient, and into the previous state's gradient
            let d_prev: &mut [T] = if t == 0 {
                d_out
            } else {
                let prev_block = &mut earlier[(t - 1) * block..];
                for (a, &v) in prev_block.iter_mut().zip(d_out.iter()) {
                    *a += v;
                }
                prev_block
            };
            self.recurrent
                .backward(p, g.as_deref_mut(), prev, &tape.gh, Some(d_prev), rows, par);
        }
        // step 0's block now holds ∂L/∂h0
        if let Some(dh0) = dh0 {
            for (a, &v) in dh0.iter_mut().zip(&dh[..block]) {
                *a += v;
            }
        }
        self.input.backward(p, g, x, &tape.gx, dx, all, par);
    }
}

/// Rows `from..from + rows` of columns `j`, `H + j` and `2H + j` (gates z, r and n of feature
/// `j`) of a column-major matrix whose columns are `len` long.
fn gate_columns<T>(
    m: &mut [T],
    len: usize,
    hid: usize,
    j: usize,
    from: usize,
    rows: usize,
) -> [&mut [T]; 3] {
    let (z, rest) = m[j * len + from..].split_at_mut(hid * len);
    let (r, n) = rest.split_at_mut(hid * len);
    [&mut z[..rows], &mut r[..rows], &mut n[..rows]]
}

/// The logistic function `1 / (1 + e^(−a))`, from `e^(−|a|)` so the exponential never
/// overflows and the loop over a column vectorises ([`Real::kernel_exp`]).
#[inline(always)]
fn sigmoid<T: Real>(a: T) -> T {
    let e = (-a.abs()).kernel_exp();
    let s = T::ONE / (T::ONE + e);
    if a >= T::ZERO {
        s
    } else {
        e * s
    }
}

/// `tanh a = 2 σ(2a) − 1`.
#[inline(always)]
fn tanh<T: Real>(a: T) -> T {
    let two = T::of(2.0);
    two * sigmoid(two * a) - T::ONE
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::{assert_gradients_close, numeric_gradient, random_vec};
    use rand::rngs::StdRng;
    use rand::SeedableRng;

    /// One sequence's states, computed feature by feature from the module's formulas.
    fn naive(cell: &Gru, p: &[f64], x: &[f64], h0: &[f64], steps: usize, rows: usize) -> Vec<f64> {
        let (inp, hid) = (cell.inp(), cell.hidden());
        let (w, bw) = (cell.input.weight(p), cell.input.bias(p));
        let (u, bu) = (cell.recurrent.weight(p), cell.recurrent.bias(p));
        let sig = |a: f64| 1.0 / (1.0 + (-a).exp());
        let mut out = vec![0.0; steps * rows * hid];
        for b in 0..rows {
            let mut h: Vec<f64> = (0..hid).map(|j| h0[j * rows + b]).collect();
            for t in 0..steps {
                let xi = |i: usize| x[i * steps * rows + t * rows + b];
                let wx = |o: usize| bw[o] + (0..inp).map(|i| w[o * inp + i] * xi(i)).sum::<f64>();
                let uh = |o: usize| bu[o] + (0..hid).map(|i| u[o * hid + i] * h[i]).sum::<f64>();
                let next: Vec<f64> = (0..hid)
                    .map(|j| {
                        let z = sig(wx(j) + uh(j));
                        let r = sig(wx(hid + j) + uh(hid + j));
                        let n = (wx(2 * hid + j) + r * uh(2 * hid + j)).tanh();
                        (1.0 - z) * n + z * h[j]
                    })
                    .collect();
                for (j, v) in next.iter().enumerate() {
                    out[t * rows * hid + j * rows + b] = *v;
                }
                h = next;
            }
        }
        out
    }

    fn cell(inp: usize, hid: usize) -> (Gru, usize) {
        let mut layout = ParamLayout::new();
        layout.linear(3, 2); // a layer before, so the offsets are not 0
        let cell = Gru::new(&mut layout, inp, hid);
        (cell, layout.len())
    }

    /// Forward, then backward with `dh = c` into gradients that start at `start`: the
    /// parameters', the inputs' and `h0`'s.
    #[allow(clippy::too_many_arguments)]
    fn gradients(
        cell: &Gru,
        p: &[f64],
        x: &[f64],
        h0: &[f64],
        c: &[f64],
        steps: usize,
        rows: usize,
        start: f64,
    ) -> [Vec<f64>; 3] {
        let mut tape = cell.tape(steps, rows);
        cell.forward(p, x, h0, &mut tape, steps, rows, Par::Seq);
        let (mut g, mut dx, mut dh0) = (
            vec![start; p.len()],
            vec![start; x.len()],
            vec![start; h0.len()],
        );
        let mut dh = c.to_vec();
        cell.backward(
            p,
            Some(&mut g),
            x,
            h0,
            &mut tape,
            &mut dh,
            Some(&mut dx),
            Some(&mut dh0),
            steps,
            rows,
            Par::Seq,
        );
        [g, dx, dh0]
    }

    #[test]
    fn forward_matches_the_formulas() {
        let mut rng = StdRng::seed_from_u64(11);
        for (inp, hid, steps, rows) in [(1, 1, 1, 1), (4, 3, 5, 2), (7, 8, 3, 9)] {
            let (cell, n) = cell(inp, hid);
            let p = random_vec(&mut rng, n);
            let x = random_vec(&mut rng, steps * rows * inp);
            let h0 = random_vec(&mut rng, rows * hid);
            let mut tape = cell.tape(steps, rows);
            cell.forward(&p, &x, &h0, &mut tape, steps, rows, Par::Seq);
            let want = naive(&cell, &p, &x, &h0, steps, rows);
            for (a, b) in tape.h.iter().zip(&want) {
                assert!((a - b).abs() < 1e-12, "{a} against {b}");
            }
        }
    }

    /// A robot runs the cell one step per control period, carrying the state: that must give
    /// the states of the sequence unrolled at once.
    #[test]
    fn one_step_at_a_time_gives_the_unrolled_states() {
        let mut rng = StdRng::seed_from_u64(12);
        let (inp, hid, steps, rows) = (5, 6, 4, 3);
        let (cell, n) = cell(inp, hid);
        let p: Vec<f32> = random_vec(&mut rng, n).iter().map(|&v| v as f32).collect();
        let x: Vec<f32> = random_vec(&mut rng, steps * rows * inp)
            .iter()
            .map(|&v| v as f32)
            .collect();
        let mut whole = cell.tape(steps, rows);
        cell.forward(
            &p,
            &x,
            &vec![0.0; rows * hid],
            &mut whole,
            steps,
            rows,
            Par::Seq,
        );
        let mut h = vec![0.0f32; rows * hid];
        let mut one = cell.tape(1, rows);
        for t in 0..steps {
            // step t's inputs, as a (B, IN) matrix of their own
            let xt: Vec<f32> = (0..inp)
                .flat_map(|i| x[i * steps * rows + t * rows..][..rows].to_vec())
                .collect();
            cell.forward(&p, &xt, &h, &mut one, 1, rows, Par::Seq);
            h.copy_from_slice(&one.h);
            let unrolled = &whole.h[t * rows * hid..(t + 1) * rows * hid];
            for (a, b) in h.iter().zip(unrolled) {
                assert!((a - b).abs() <= 1e-6, "step {t}: {a} against {b}");
            }
        }
    }

    #[test]
    fn gradients_through_time_match_finite_differences() {
        let mut rng = StdRng::seed_from_u64(13);
        let (inp, hid, steps, rows) = (4, 3, 5, 2);
        let (cell, n) = cell(inp, hid);
        let p = random_vec(&mut rng, n);
        let x = random_vec(&mut rng, steps * rows * inp);
        let h0 = random_vec(&mut rng, rows * hid);
        // L = Σ_t c_t ⊙ h_t: every step's output gets a gradient from above
        let c = random_vec(&mut rng, steps * rows * hid);
        let loss = |p: &[f64], x: &[f64], h0: &[f64]| {
            let mut tape = cell.tape(steps, rows);
            cell.forward(p, x, h0, &mut tape, steps, rows, Par::Seq);
            tape.h.iter().zip(&c).map(|(a, b)| a * b).sum::<f64>()
        };
        let [g, dx, dh0] = gradients(&cell, &p, &x, &h0, &c, steps, rows, 0.0);
        let numeric = numeric_gradient(&p, |p| loss(p, &x, &h0));
        assert!(
            g[..cell.input.offset].iter().all(|&v| v == 0.0),
            "other layers untouched"
        );
        assert_gradients_close("parameters", &g, &numeric);
        assert_gradients_close("input", &dx, &numeric_gradient(&x, |x| loss(&p, x, &h0)));
        assert_gradients_close("h0", &dh0, &numeric_gradient(&h0, |h| loss(&p, &x, h)));
    }

    /// Backward adds into the gradients it is given, as every layer's does.
    #[test]
    fn backward_accumulates() {
        let mut rng = StdRng::seed_from_u64(14);
        let (inp, hid, steps, rows) = (3, 2, 3, 2);
        let (cell, n) = cell(inp, hid);
        let p = random_vec(&mut rng, n);
        let x = random_vec(&mut rng, steps * rows * inp);
        let h0 = random_vec(&mut rng, rows * hid);
        let c = random_vec(&mut rng, steps * rows * hid);
        let run = |g0: f64| gradients(&cell, &p, &x, &h0, &c, steps, rows, g0);
        let (from_zero, from_half) = (run(0.0), run(0.5));
        for (a, b) in from_zero.iter().flatten().zip(from_half.iter().flatten()) {
            assert!((b - 0.5 - a).abs() < 1e-12);
        }
    }
}

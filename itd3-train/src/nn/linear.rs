//! The dense layer `y = x Wᵀ + b`.

use faer::linalg::matmul::matmul;
use faer::{Accum, Par};

use super::{view, view_mut, wide_sum, Real};

/// Multiply-accumulates below which a matmul runs on one thread: splitting a small product
/// across threads costs more in synchronisation than it saves (measured: 256×29×256 takes 45 µs
/// on one thread and 250 µs on two).
const PARALLEL_MIN_MACS: usize = 1 << 22;

/// `par` for a product of `m × k × n` multiply-accumulates: sequential if it is small.
fn par_for(par: Par, m: usize, k: usize, n: usize) -> Par {
    if m * k * n >= PARALLEL_MIN_MACS {
        par
    } else {
        Par::Seq
    }
}

/// A dense layer whose weights `(out, inp)` row-major and bias `(out)` sit at `offset` in its
/// network's flat parameter buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Linear {
    /// Input features.
    pub inp: usize,
    /// Output features.
    pub out: usize,
    /// Start of the weights in the parameter buffer.
    pub offset: usize,
}

impl Linear {
    /// Weights plus bias.
    pub fn params(&self) -> usize {
        self.out * self.inp + self.out
    }

    /// The weight slice `(out, inp)` row-major.
    pub fn weight<'a, T>(&self, p: &'a [T]) -> &'a [T] {
        &p[self.offset..self.offset + self.out * self.inp]
    }

    /// The bias slice `(out)`.
    pub fn bias<'a, T>(&self, p: &'a [T]) -> &'a [T] {
        let start = self.offset + self.out * self.inp;
        &p[start..start + self.out]
    }

    /// Splits this layer's part of a gradient buffer into (weight, bias).
    fn grads_mut<'a, T>(&self, g: &'a mut [T]) -> (&'a mut [T], &'a mut [T]) {
        g[self.offset..self.offset + self.params()].split_at_mut(self.out * self.inp)
    }

    /// `y = x Wᵀ + b`.
    // x: (B, IN), W: (OUT, IN) row-major = Wᵀ (IN, OUT) column-major, y: (B, OUT)
    pub fn forward<T: Real>(&self, p: &[T], x: &[T], y: &mut [T], rows: usize, par: Par) {
        let (b, w) = (self.bias(p), self.weight(p));
        for (col, &bj) in y[..rows * self.out].chunks_exact_mut(rows).zip(b) {
            col.fill(bj);
        }
        matmul(
            view_mut(y, rows, self.out),
            Accum::Add,
            view(x, rows, self.inp),
            view(w, self.inp, self.out),
            T::ONE,
            par_for(par, rows, self.inp, self.out),
        );
    }

    /// Adds `∂L/∂W`, `∂L/∂b` into `g` (if given) and `∂L/∂x` into `dx` (if given).
    // x: (B, IN), dy: (B, OUT), dx: (B, IN)
    #[allow(clippy::too_many_arguments)]
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        g: Option<&mut [T]>,
        x: &[T],
        dy: &[T],
        dx: Option<&mut [T]>,
        rows: usize,
        par: Par,
    ) {
        let dy_m = view(dy, rows, self.out);
        let par = par_for(par, rows, self.inp, self.out);
        if let Some(g) = g {
            let (dw, db) = self.grads_mut(g);
            // differentiates `y = x Wᵀ`: dWᵀ (IN, OUT) += xᵀ (IN, B) · dy (B, OUT)
            matmul(
                view_mut(dw, self.inp, self.out),
                Accum::Add,
                view(x, rows, self.inp).transpose(),
                dy_m,
                T::ONE,
                par,
            );
            // differentiates `+ b`: db[j] += Σ_b dy[b, j]
            for (dbj, col) in db.iter_mut().zip(dy.chunks_exact(rows)) {
                *dbj += wide_sum(col);
            }
        }
        if let Some(dx) = dx {
            self.input_gradient(p, dy, dx, 0..self.inp, rows, par);
        }
    }

    /// Adds `∂L/∂x` for the input features `cols` only into those columns of `dx`: the part
    /// of [`Self::backward`]'s input gradient a caller needs when the rest of the layer's
    /// input is a constant (a concatenated latent that gets no gradient), at
    /// `cols.len() / inp` of the cost.
    // dy: (B, OUT), dx: (B, IN)
    pub fn input_gradient<T: Real>(
        &self,
        p: &[T],
        dy: &[T],
        dx: &mut [T],
        cols: std::ops::Range<usize>,
        rows: usize,
        par: Par,
    ) {
        // differentiates `y = x Wᵀ`: dx[:, cols] (B, len) += dy (B, OUT) · W[:, cols] (OUT, len)
        let w = view(self.weight(p), self.inp, self.out);
        let len = cols.len();
        matmul(
            view_mut(&mut dx[cols.start * rows..cols.end * rows], rows, len),
            Accum::Add,
            view(dy, rows, self.out),
            w.subrows(cols.start, len).transpose(),
            T::ONE,
            par_for(par, rows, self.inp, self.out),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::{check_layer, random_vec};
    use crate::nn::ParamLayout;
    use rand::rngs::StdRng;
    use rand::SeedableRng;

    /// The naive triple loop the faer path must match.
    fn naive_forward(l: &Linear, p: &[f64], x: &[f64], rows: usize) -> Vec<f64> {
        let mut y = vec![0.0; rows * l.out];
        for b in 0..rows {
            for o in 0..l.out {
                let mut s = l.bias(p)[o];
                for i in 0..l.inp {
                    s += x[i * rows + b] * l.weight(p)[o * l.inp + i];
                }
                y[o * rows + b] = s;
            }
        }
        y
    }

    #[test]
    fn forward_matches_a_naive_loop() {
        let mut rng = StdRng::seed_from_u64(1);
        for (rows, inp, out) in [(1, 1, 1), (7, 5, 3), (33, 17, 65), (256, 29, 64)] {
            let mut layout = ParamLayout::new();
            let l = layout.linear(inp, out);
            let p = random_vec(&mut rng, layout.len());
            let x = random_vec(&mut rng, rows * inp);
            let mut y = vec![9.0; rows * out];
            l.forward(&p, &x, &mut y, rows, Par::Seq);
            let want = naive_forward(&l, &p, &x, rows);
            for (a, b) in y.iter().zip(&want) {
                assert!((a - b).abs() < 1e-12);
            }
            // and on two threads
            let mut y2 = vec![0.0; rows * out];
            l.forward(&p, &x, &mut y2, rows, Par::rayon(2));
            for (a, b) in y2.iter().zip(&want) {
                assert!((a - b).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn backward_matches_naive_loops_and_accumulates() {
        let mut rng = StdRng::seed_from_u64(2);
        let (rows, inp, out) = (9, 6, 4);
        let mut layout = ParamLayout::new();
        layout.linear(2, 2); // a layer before, so the offset is not 0
        let l = layout.linear(inp, out);
        let p = random_vec(&mut rng, layout.len());
        let x = random_vec(&mut rng, rows * inp);
        let dy = random_vec(&mut rng, rows * out);
        let mut g = vec![0.5; layout.len()];
        let mut dx = vec![0.25; rows * inp];
        l.backward(&p, Some(&mut g), &x, &dy, Some(&mut dx), rows, Par::Seq);
        for o in 0..out {
            for i in 0..inp {
                let want: f64 = (0..rows).map(|b| dy[o * rows + b] * x[i * rows + b]).sum();
                assert!((g[l.offset + o * inp + i] - 0.5 - want).abs() < 1e-12);
            }
            let want: f64 = (0..rows).map(|b| dy[o * rows + b]).sum();
            assert!((l.bias(&g)[o] - 0.5 - want).abs() < 1e-12);
        }
        for b in 0..rows {
            for i in 0..inp {
                let want: f64 = (0..out)
                    .map(|o| dy[o * rows + b] * l.weight(&p)[o * inp + i])
                    .sum();
                assert!((dx[i * rows + b] - 0.25 - want).abs() < 1e-12);
            }
        }
        assert!(
            g[..l.offset].iter().all(|&v| v == 0.5),
            "other layers untouched"
        );
    }

    /// The input gradient of a range of features is those columns of the whole one, and
    /// leaves the other columns alone.
    #[test]
    fn input_gradient_of_some_features_is_those_columns_of_the_whole() {
        let mut rng = StdRng::seed_from_u64(3);
        let (rows, inp, out) = (11, 9, 5);
        let mut layout = ParamLayout::new();
        let l = layout.linear(inp, out);
        let p = random_vec(&mut rng, layout.len());
        let (x, dy) = (
            random_vec(&mut rng, rows * inp),
            random_vec(&mut rng, rows * out),
        );
        let mut whole = vec![0.0; rows * inp];
        l.backward(&p, None, &x, &dy, Some(&mut whole), rows, Par::Seq);
        let mut part = vec![7.0; rows * inp];
        l.input_gradient(&p, &dy, &mut part, 2..6, rows, Par::Seq);
        for (k, (a, b)) in part.iter().zip(&whole).enumerate() {
            if (2 * rows..6 * rows).contains(&k) {
                assert!((a - 7.0 - b).abs() < 1e-12, "feature {}", k / rows);
            } else {
                assert_eq!(*a, 7.0);
            }
        }
    }

    #[test]
    fn gradients_match_finite_differences() {
        let mut layout = ParamLayout::new();
        let l = layout.linear(5, 3);
        check_layer(
            layout.len(),
            5,
            3,
            4,
            |p, x, y, rows| l.forward(p, x, y, rows, Par::Seq),
            |p, g, x, _y, dy, dx, rows| l.backward(p, Some(g), x, dy, Some(dx), rows, Par::Seq),
        );
    }
}

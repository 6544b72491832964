//! AvgL1Norm, `y = x / max(mean|x|, ε)` per sample (TD7's SALE), in the same operation order
//! as `itd3_core::math::avg_l1_norm`, so f32 results agree bit for bit with the runtime.

use super::Real;

/// AvgL1Norm over the features of each sample of a `(B, F)` batch.
pub struct AvgL1Norm;

impl AvgL1Norm {
    /// In place: `x ← x / den`, with `den[b] = max(mean_j |x[b, j]|, ε)` written to `den`.
    // x: (B, F) column-major, den: (B)
    pub fn forward<T: Real>(x: &mut [T], rows: usize, den: &mut [T]) {
        let features = x.len() / rows;
        let eps = T::of(itd3_core::math::AVG_L1_EPS as f64);
        let den = &mut den[..rows];
        den.fill(T::ZERO);
        for col in x.chunks_exact(rows) {
            for (s, &v) in den.iter_mut().zip(col) {
                *s += v.abs();
            }
        }
        let n = T::of(features as f64);
        for s in den.iter_mut() {
            let mean = *s / n;
            *s = if mean > eps { mean } else { eps };
        }
        for col in x.chunks_exact_mut(rows) {
            for (v, &d) in col.iter_mut().zip(den.iter()) {
                *v *= T::ONE / d;
            }
        }
    }

    /// Adds `∂L/∂x` into `dx` given the output `y` and `den` of the forward pass:
    /// `dx_j = (dy_j − sign(y_j)/F · Σ_k dy_k y_k) / den` (just `dy_j / ε` where clamped).
    /// `s` is scratch of `rows` floats.
    // y, dy, dx: (B, F) column-major, den, s: (B)
    pub fn backward<T: Real>(y: &[T], den: &[T], dy: &[T], dx: &mut [T], rows: usize, s: &mut [T]) {
        let features = y.len() / rows;
        let eps = T::of(itd3_core::math::AVG_L1_EPS as f64);
        let inv_f = T::ONE / T::of(features as f64);
        // s[b] = Σ_k dy[b, k] · y[b, k]; zero where den was clamped (the mean is constant there)
        let s = &mut s[..rows];
        s.fill(T::ZERO);
        for (ycol, dcol) in y.chunks_exact(rows).zip(dy.chunks_exact(rows)) {
            for ((acc, &yv), &dv) in s.iter_mut().zip(ycol).zip(dcol) {
                *acc += yv * dv;
            }
        }
        for (acc, &d) in s.iter_mut().zip(den) {
            if d <= eps {
                *acc = T::ZERO;
            }
        }
        for ((ycol, dcol), xcol) in y
            .chunks_exact(rows)
            .zip(dy.chunks_exact(rows))
            .zip(dx.chunks_exact_mut(rows))
        {
            for b in 0..rows {
                let sign = if ycol[b] > T::ZERO {
                    T::ONE
                } else if ycol[b] < T::ZERO {
                    -T::ONE
                } else {
                    T::ZERO
                };
                xcol[b] += (dcol[b] - sign * inv_f * s[b]) / den[b];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::check_layer;

    #[test]
    fn gradient_matches_finite_differences() {
        let rows = 5;
        check_layer(
            0,
            7,
            7,
            rows,
            |_, x, y, rows| {
                y.copy_from_slice(x);
                let mut den = vec![0.0; rows];
                AvgL1Norm::forward(y, rows, &mut den);
            },
            |_, _, x, y, dy, dx, rows| {
                let mut den = vec![0.0; rows];
                let mut y2 = x.to_vec();
                AvgL1Norm::forward(&mut y2, rows, &mut den);
                assert_eq!(y2, y);
                AvgL1Norm::backward(y, &den, dy, dx, rows, &mut vec![0.0; rows]);
            },
        );
    }

    #[test]
    fn f32_matches_the_runtime_bit_for_bit() {
        let rows = 3;
        let f = 11;
        let x: Vec<f32> = (0..rows * f)
            .map(|i| ((i * 37 % 19) as f32 - 9.0) * 0.37)
            .collect();
        let mut y = x.clone();
        let mut den = vec![0.0; rows];
        AvgL1Norm::forward(&mut y, rows, &mut den);
        for b in 0..rows {
            let mut sample: Vec<f32> = (0..f).map(|j| x[j * rows + b]).collect();
            itd3_core::math::avg_l1_norm(&mut sample);
            for j in 0..f {
                assert_eq!(sample[j].to_bits(), y[j * rows + b].to_bits());
            }
        }
    }

    #[test]
    fn an_all_zero_sample_passes_gradient_through_eps() {
        let rows = 1;
        let mut y = vec![0.0f64; 4];
        let mut den = vec![0.0; 1];
        AvgL1Norm::forward(&mut y, rows, &mut den);
        assert_eq!(den[0], itd3_core::math::AVG_L1_EPS as f64);
        let mut dx = vec![0.0; 4];
        AvgL1Norm::backward(&y, &den, &[1.0, 2.0, 3.0, 4.0], &mut dx, rows, &mut [0.0]);
        assert!((dx[1] - 2.0 / den[0]).abs() < 1e-3);
    }
}

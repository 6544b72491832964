//! Scalar reference maths shared bit for bit by trainer and runtime.
//!
//! The trainer's batched layers call these same functions element by element, so a weight file
//! evaluated on either side goes through identical non-linearities.

/// Floor of the AvgL1Norm denominator (TD7: `x / max(mean|x|, 1e-8)`).
pub const AVG_L1_EPS: f32 = 1e-8;

/// Rectified linear unit.
#[inline]
pub fn relu(x: f32) -> f32 {
    if x > 0.0 {
        x
    } else {
        0.0
    }
}

/// Hyperbolic tangent (libm, so host and target round the same way).
#[inline]
pub fn tanh(x: f32) -> f32 {
    libm::tanhf(x)
}

/// The logistic function `1 / (1 + e^(−x))` (libm's `expf`; 0 and 1 at the far ends).
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + libm::expf(-x))
}

/// One step of a GRU cell (PyTorch's, the trainer's `nn::Gru`) on its state `h` (`H`),
/// given each gate's input part `gx = W x + b` and recurrent part `gh = U h + c` (`3H`
/// each, gates z, r, n in that order): `z = σ(gx_z + gh_z)`, `r = σ(gx_r + gh_r)`,
/// `n = tanh(gx_n + r ⊙ gh_n)`, `h ← (1 − z) ⊙ n + z ⊙ h`. Does nothing if the gates are
/// shorter than `3H`.
pub fn gru_update(gx: &[f32], gh: &[f32], h: &mut [f32]) {
    let units = h.len();
    let (xz, xr, xn) = (gate(gx, 0, units), gate(gx, 1, units), gate(gx, 2, units));
    let (hz, hr, hn) = (gate(gh, 0, units), gate(gh, 1, units), gate(gh, 2, units));
    if xn.len() < units || hn.len() < units {
        return;
    }
    let inputs = xz.iter().zip(xr).zip(xn);
    let recurrent = hz.iter().zip(hr).zip(hn);
    for (state, (((xz, xr), xn), ((hz, hr), hn))) in h.iter_mut().zip(inputs.zip(recurrent)) {
        let z = sigmoid(xz + hz);
        let r = sigmoid(xr + hr);
        let n = tanh(xn + r * hn);
        *state = (1.0 - z) * n + z * *state;
    }
}

/// Gate `k` of `units` features of a GRU's `3H` pre-activations (empty past their end).
fn gate(g: &[f32], k: usize, units: usize) -> &[f32] {
    g.get(k * units..(k + 1) * units).unwrap_or(&[])
}

/// The AvgL1Norm denominator `max(mean|x|, eps)` of one feature vector.
#[inline]
pub fn avg_l1_denominator(x: &[f32]) -> f32 {
    let mut sum = 0.0f32;
    for v in x {
        sum += v.abs();
    }
    let mean = if x.is_empty() {
        0.0
    } else {
        sum / x.len() as f32
    };
    if mean > AVG_L1_EPS {
        mean
    } else {
        AVG_L1_EPS
    }
}

/// AvgL1Norm in place: `x / max(mean|x|, 1e-8)` (TD7's SALE normalisation).
#[inline]
pub fn avg_l1_norm(x: &mut [f32]) {
    let inv = 1.0 / avg_l1_denominator(x);
    for v in x.iter_mut() {
        *v *= inv;
    }
}

/// Symmetric per-row int8 quantisation (TFLite style): returns the scale `s` with
/// `row[i] ≈ s * q[i]`, `q[i] ∈ [-127, 127]`, `s = max|row| / 127` (1.0 for an all-zero row).
pub fn quantize_row(row: &[f32], q: &mut [i8]) -> f32 {
    let mut max_abs = 0.0f32;
    for v in row {
        max_abs = max_abs.max(v.abs());
    }
    let scale = if max_abs > 0.0 { max_abs / 127.0 } else { 1.0 };
    for (dst, v) in q.iter_mut().zip(row) {
        let r = libm::roundf(v / scale).clamp(-127.0, 127.0);
        *dst = r as i8;
    }
    scale
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relu_and_tanh() {
        assert_eq!(relu(-1.0), 0.0);
        assert_eq!(relu(2.5), 2.5);
        assert_eq!(tanh(0.0), 0.0);
        assert!((tanh(1.0) - 0.761_594_2).abs() < 1e-6);
        assert_eq!(tanh(100.0), 1.0);
    }

    #[test]
    fn a_gru_step_by_hand() {
        // two units; gates z, r, n of each
        let gx = [0.5, -1.0, 0.2, 0.3, 1.5, -0.4];
        let gh = [0.1, 0.0, -0.3, 0.2, 0.6, 0.8];
        let mut h = [0.25, -0.5];
        let sig = |a: f64| 1.0 / (1.0 + (-a).exp());
        let want: Vec<f64> = (0..2)
            .map(|j| {
                let z = sig(gx[j] as f64 + gh[j] as f64);
                let r = sig(gx[2 + j] as f64 + gh[2 + j] as f64);
                let n = (gx[4 + j] as f64 + r * gh[4 + j] as f64).tanh();
                (1.0 - z) * n + z * h[j] as f64
            })
            .collect();
        gru_update(&gx, &gh, &mut h);
        for (got, want) in h.iter().zip(want) {
            assert!((*got as f64 - want).abs() < 1e-6, "{got} against {want}");
        }
        // gates too short leave the state as it was
        let before = h;
        gru_update(&gx[..5], &gh, &mut h);
        assert_eq!(h, before);
        assert_eq!((sigmoid(-200.0), sigmoid(200.0)), (0.0, 1.0));
    }

    #[test]
    fn avg_l1_norm_has_unit_mean_abs() {
        let mut x = [1.0, -3.0, 2.0, 0.0];
        avg_l1_norm(&mut x);
        let mean: f32 = x.iter().map(|v| v.abs()).sum::<f32>() / 4.0;
        assert!((mean - 1.0).abs() < 1e-6);
        assert_eq!(x[0], 2.0 / 3.0);
    }

    #[test]
    fn avg_l1_norm_of_zero_stays_zero() {
        let mut x = [0.0; 8];
        avg_l1_norm(&mut x);
        assert_eq!(x, [0.0; 8]);
    }

    #[test]
    fn quantize_round_trips_within_half_a_step() {
        let row = [0.5, -1.27, 0.01, 1.0];
        let mut q = [0i8; 4];
        let s = quantize_row(&row, &mut q);
        assert!((s - 0.01).abs() < 1e-7);
        assert_eq!(q[1], -127);
        for (v, q) in row.iter().zip(q) {
            assert!((v - s * q as f32).abs() <= s / 2.0 + 1e-6);
        }
        let mut qz = [5i8; 3];
        assert_eq!(quantize_row(&[0.0; 3], &mut qz), 1.0);
        assert_eq!(qz, [0; 3]);
    }
}

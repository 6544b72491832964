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

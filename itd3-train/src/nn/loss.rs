//! Mean squared error.

use super::Real;

/// `L = mean((q − y)²)` over all entries.
pub fn mse_forward<T: Real>(q: &[T], y: &[T]) -> T {
    let mut s = T::ZERO;
    for (&a, &b) in q.iter().zip(y) {
        let d = a - b;
        s += d * d;
    }
    s / T::of(q.len() as f64)
}

/// Adds `∂L/∂q = 2(q − y)/N` into `dq` (the target `y` gets no gradient).
pub fn mse_backward<T: Real>(q: &[T], y: &[T], dq: &mut [T]) {
    let scale = T::of(2.0 / q.len() as f64);
    for ((d, &a), &b) in dq.iter_mut().zip(q).zip(y) {
        *d += scale * (a - b);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::{assert_gradients_close, numeric_gradient};

    #[test]
    fn mse_value_and_gradient() {
        let q = [1.0, 2.0, -1.0, 0.5];
        let y = [0.0, 2.5, 1.0, 0.5];
        assert!((mse_forward(&q, &y) - (1.0 + 0.25 + 4.0) / 4.0).abs() < 1e-12);
        let mut dq = vec![0.0; 4];
        mse_backward(&q, &y, &mut dq);
        assert_gradients_close("mse", &dq, &numeric_gradient(&q, |q| mse_forward(q, &y)));
    }
}
